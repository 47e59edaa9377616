"""Shared test support: ROS 2 domain isolation.

Every test runs on a ROS domain of its own with localhost-only discovery, so
that tests, parallel test runs and demos on this machine never see each
other's nodes (DESIGN section 7).

What is here, for every test file:

``isolated_ros_env(env=None) -> dict``
    Picks a ROS_DOMAIN_ID in 1..101 (never 0, the default every untouched
    process uses) that no other process on this machine holds through this
    helper (an ``flock`` on ``$TMPDIR/weld_ros_domains/<id>.lock``; the start
    of the search comes from the pid), and sets ``ROS_DOMAIN_ID``,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and an empty
    ``ROS_STATIC_PEERS`` (dropping the deprecated ``ROS_LOCALHOST_ONLY``) in
    ``env`` (default: ``os.environ``). Returns that mapping. Call it *before*
    ``rclpy.init``: rcl reads these variables when a context is initialised.
    A process holds one domain at a time: the next call releases the
    previous lock. Use it in module- or session-scoped fixtures that create
    nodes; function-scoped tests get it for free (below).

``ros_domain_id`` (fixture, autouse for every test)
    Calls ``isolated_ros_env()`` before each test (through monkeypatch, so
    the environment is restored afterwards) and gives the domain id. Child
    processes started with ``subprocess`` inherit ``os.environ`` and so the
    domain; start them with ``sys.executable`` (the ros_wheels_bootstrapper
    re-executes every interpreter once; a child inherits its guard).

``ros_context`` (fixture)
    A fresh ``rclpy.context.Context`` initialised on the test's domain and
    shut down after the test. Pass it on: ``Node('n', context=ros_context)``,
    ``SingleThreadedExecutor(context=ros_context)``. Tests that use the
    global default context instead must call ``rclpy.init()`` after the
    autouse fixture ran (inside the test) and ``rclpy.try_shutdown()`` at
    the end.

``child_env(**extra) -> dict``
    A copy of ``os.environ`` (already isolated) for ``subprocess`` children,
    with ``PYTHONUNBUFFERED=1`` and the repository root on ``PYTHONPATH``.

``wait_for(predicate, timeout_s=60.0) -> bool``
    Polls ``predicate`` every 20 ms until it is true (True) or the wall-clock
    timeout passed (False): ``assert wait_for(lambda: got, 10.0)``.

Markers: ``slow`` for tests that take more than a few seconds (they stay in
the test command; deselect them locally with ``-m "not slow"``).
"""
from __future__ import annotations

import errno
import fcntl
import os
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

DOMAIN_MIN = 1
DOMAIN_MAX = 101          # highest id whose DDS ports stay below Linux's ephemeral range
_LOCK_DIR = Path(tempfile.gettempdir()) / 'weld_ros_domains'

_held: dict[str, object] = {}    # 'fd' -> open lock file, 'id' -> domain id
_calls = [0]


def _try_lock(domain_id: int):
    _LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
    path = _LOCK_DIR / f'{domain_id}.lock'
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            return None
        raise
    os.ftruncate(fd, 0)
    os.write(fd, f'{os.getpid()}\n'.encode())
    return fd


def _release() -> None:
    fd = _held.pop('fd', None)
    _held.pop('id', None)
    if fd is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


def pick_domain_id() -> int:
    """Lock and return a domain id in DOMAIN_MIN..DOMAIN_MAX that is free here.

    Releases the domain this process held before. The search starts at a
    point derived from the pid and a per-process counter, so consecutive
    tests move to fresh domains (no late discovery traffic of a previous
    test's processes reaches the next one).
    """
    _release()
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    start = (os.getpid() * 7 + _calls[0] * 13) % span
    _calls[0] += 1
    for k in range(span):
        domain_id = DOMAIN_MIN + (start + k) % span
        fd = _try_lock(domain_id)
        if fd is not None:
            _held['fd'] = fd
            _held['id'] = domain_id
            return domain_id
    # Every id is held by a live process: share one rather than fail.
    return DOMAIN_MIN + start


def isolated_ros_env(env=None):
    """Put this process (or ``env``) on a free ROS domain, localhost only.

    Returns the mapping it changed (``os.environ`` unless ``env`` is given).
    """
    target = os.environ if env is None else env
    domain_id = pick_domain_id()
    target['ROS_DOMAIN_ID'] = str(domain_id)
    target['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    target['ROS_STATIC_PEERS'] = ''
    target.pop('ROS_LOCALHOST_ONLY', None)
    return target


def child_env(**extra) -> dict:
    """Environment for a child process: the test's domain, unbuffered output."""
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    env['PYTHONPATH'] = os.pathsep.join(
        p for p in (str(REPO_ROOT), env.get('PYTHONPATH', '')) if p)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def wait_for(predicate, timeout_s: float = 60.0) -> bool:
    """Poll ``predicate`` until it is true (True) or ``timeout_s`` of wall time passed (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def stop_spinning(executor, thread, nodes=(), timeout_s: float = 10.0) -> None:
    """Stop an executor that spins in ``thread``, wait for the thread, then destroy ``nodes``.

    The join comes before the destruction: a node destroyed while the thread
    still adds its entities to a wait set raises InvalidHandle in that thread.
    """
    executor.shutdown()
    if thread.ident is not None:        # started
        thread.join(timeout=timeout_s)
    for node in nodes:
        node.destroy_node()


def run_demo_job(runs_dir: Path, scene: str, overrides: tuple, job_timeout_s: float):
    """The main job (``weld demo``'s) on a scene of config/scenes: (exit code, run folder, lines)."""
    from weld_bringup.demo import CONFIG_DIR, DemoOptions, run_job
    options = DemoOptions(scene_file=CONFIG_DIR / 'scenes' / scene, runs_dir=runs_dir,
                          job_timeout_s=job_timeout_s, overrides=overrides)
    lines: list[str] = []
    code, run_dir = run_job(options, say=lines.append)
    return code, run_dir, lines


def pytest_configure(config):
    # A baseline for anything that initialises rclpy outside a test
    # (module-level code, session fixtures that forget the helper).
    isolated_ros_env()


@pytest.fixture(autouse=True)
def ros_domain_id(monkeypatch):
    """The ROS_DOMAIN_ID of this test (set in os.environ, localhost only)."""
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                'ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY'):
        monkeypatch.delenv(key, raising=False)
    env = isolated_ros_env({})
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    return int(env['ROS_DOMAIN_ID'])


@pytest.fixture
def ros_context(ros_domain_id):
    """An initialised rclpy Context of its own on the test's domain."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


__all__ = ['REPO_ROOT', 'child_env', 'isolated_ros_env', 'pick_domain_id']

if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
