"""Supervise a graph: one process per node, prefixed output, crash reports, clean stop.

What ``ros2 launch`` does for the package, without launch_ros::

    with Supervisor('config/graphs/sim.yaml', log_dir='runs/x/logs') as graph:
        graph.wait_until_ready(timeout_s=30)
        ...
        for event in graph.poll():     # crashed / restarted nodes
            print(event)

Every node runs in its own process group, so the supervisor alone decides
how it stops: SIGINT (rclpy's clean shutdown), then SIGTERM, then SIGKILL
after timeouts. A node that exits is reported with its exit code and last
stderr lines; ``required`` nodes stop the graph, others may be restarted.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from weld_bringup.graph import (GraphError, GraphSpec, NodeSpec, apply_overrides, load_graph,
                                node_arguments)
from weld_core.errors import WeldError

#: stderr lines kept per node for crash reports.
TAIL_LINES = 20


class SupervisorError(WeldError):
    """The graph could not be started or did not come up."""


@dataclass(frozen=True)
class NodeExit:
    """A node's process ended while the graph was running.

    Attributes:
        name: Node name.
        returncode: Exit code (negative: killed by that signal).
        stderr_tail: Its last stderr lines.
        action: What the supervisor does: ``stop-graph`` (required node),
            ``restart``, or ``none``.
        restarts: Restarts so far.
    """

    name: str
    returncode: int
    stderr_tail: tuple[str, ...]
    action: str
    restarts: int = 0

    def describe(self) -> str:
        """One report, several lines: what died, how, and its last words."""
        code = (f'signal {signal.Signals(-self.returncode).name}' if self.returncode < 0
                else f'exit code {self.returncode}')
        then = {'stop-graph': 'required node: stopping the graph',
                'restart': f'restarting it (restart {self.restarts + 1})',
                'none': 'not restarted'}[self.action]
        lines = [f'node {self.name} exited with {code}; {then}']
        if self.stderr_tail:
            lines.append('  last stderr lines:')
            lines += [f'    {line}' for line in self.stderr_tail]
        return '\n'.join(lines)


_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: get SIGINT when the supervisor dies, even by SIGKILL.

    Without it a killed supervisor would leave the whole graph running (a
    simulated robot still streaming, a bridge still answering). Linux only; a
    no-op elsewhere.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGINT)
    except (OSError, AttributeError):
        pass


class _Process:
    def __init__(self, spec: NodeSpec, command: list[str], env: dict[str, str],
                 log_path: Path | None, emit: Callable[[str, str], None]) -> None:
        self.spec = spec
        self.command = command
        self.env = env
        self.log_path = log_path
        self.emit = emit
        self.tail: deque[str] = deque(maxlen=TAIL_LINES)
        self.restarts = 0
        self.restart_at: float | None = None
        self.popen: subprocess.Popen | None = None
        self.threads: list[threading.Thread] = []
        self.reported = False
        self._log: TextIO | None = None

    def start(self) -> None:
        if self.log_path is not None:
            self._log = open(self.log_path, 'a', encoding='utf-8', buffering=1)
        self.popen = subprocess.Popen(self.command, env=self.env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                      start_new_session=True, preexec_fn=_die_with_parent)
        self.reported = False
        self.threads = [threading.Thread(target=self._pump, args=(self.popen.stdout, False),
                                         daemon=True),
                        threading.Thread(target=self._pump, args=(self.popen.stderr, True),
                                         daemon=True)]
        for thread in self.threads:
            thread.start()

    def _pump(self, stream, is_stderr: bool) -> None:
        for raw in iter(stream.readline, b''):
            line = raw.decode('utf-8', errors='replace').rstrip('\n')
            if is_stderr:
                self.tail.append(line)
            if self._log is not None:
                try:
                    self._log.write(line + '\n')
                except ValueError:
                    pass  # log closed during shutdown
            self.emit(self.spec.name, line)
        stream.close()

    def finish_output(self) -> None:
        for thread in self.threads:
            thread.join(timeout=2.0)
        if self._log is not None:
            self._log.close()
            self._log = None

    @property
    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def signal(self, signum: int) -> None:
        if self.running:
            try:
                os.killpg(self.popen.pid, signum)
            except ProcessLookupError:
                pass


class Supervisor:
    """Starts a graph's nodes, each in its own process, and watches them.

    Thread-safety: call its methods from one thread.
    """

    def __init__(self, graph_description: GraphSpec | Path | str,
                 overrides: Mapping[str, Any] | None = None, log_dir: Path | str | None = None,
                 skip: Collection[str] = (), output: TextIO | None = sys.stdout,
                 stop_timeout_s: float = 10.0, env: Mapping[str, str] | None = None,
                 executables: Collection[str] | None = None) -> None:
        """Prepare (not start) a graph.

        Args:
            graph_description: A parsed graph, or the path of its YAML file.
            overrides: Parameter overrides, ``{'param': v}`` or ``{'node.param': v}``.
            log_dir: Folder for one ``<node>.log`` per node and the generated
                parameter files (default: a temporary folder).
            skip: Nodes of the graph not to start.
            output: Where prefixed node output goes (None: only the logs).
            stop_timeout_s: How long ``stop`` waits after SIGINT before SIGTERM, s.
            env: Base environment of the nodes (default: this process's).
            executables: Known executables (default: the package's console scripts).

        Raises:
            GraphError: Invalid description or overrides.
        """
        from weld_bringup.cli import package_nodes

        known = set(executables) if executables is not None else set(package_nodes())
        if isinstance(graph_description, GraphSpec):
            graph = graph_description
            unknown = [n.executable for n in graph.nodes if n.executable not in known]
            if unknown:
                raise GraphError(f'unknown executable(s) {", ".join(unknown)} '
                                 f'(known: {", ".join(sorted(known))})')
        else:
            graph = load_graph(graph_description, executables=known)
        self.graph = apply_overrides(graph, overrides, skip)
        if log_dir is None:
            import tempfile
            log_dir = tempfile.mkdtemp(prefix=f'weld_up_{self.graph.name}_')
        self.log_dir = Path(log_dir)
        self._output = output
        self._output_lock = threading.Lock()
        self._stop_timeout = stop_timeout_s
        self._base_env = dict(os.environ if env is None else env)
        self._processes: dict[str, _Process] = {}
        self._events: list[NodeExit] = []
        self.failed: NodeExit | None = None
        self._started = False
        self._interrupt = threading.Event()

    # -- output
    def _emit(self, name: str, line: str) -> None:
        if self._output is None:
            return
        with self._output_lock:
            try:
                self._output.write(f'[{name}] {line}\n')
                self._output.flush()
            except (ValueError, OSError):
                pass

    def _say(self, text: str) -> None:
        self._emit('weld up', text)

    # -- lifecycle
    def commands(self) -> dict[str, list[str]]:
        """The command line of every node (what ``weld up --dry-run`` prints)."""
        from weld_bringup.cli import node_command

        return {spec.name: node_command(spec.executable,
                                        node_arguments(self.graph, spec, self.log_dir / 'params'))
                for spec in self.graph.nodes}

    def start(self) -> None:
        """Start every node, in the order of the description.

        Raises:
            SupervisorError: A node's process could not be started.
        """
        if self._started:
            return
        self._started = True
        self.log_dir.mkdir(parents=True, exist_ok=True)
        commands = self.commands()
        for spec in self.graph.nodes:
            env = dict(self._base_env)
            env.update(self.graph.env)
            env.update(spec.env)
            env.setdefault('PYTHONUNBUFFERED', '1')
            env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
            process = _Process(spec, commands[spec.name], env,
                               self.log_dir / f'{spec.name}.log', self._emit)
            try:
                process.start()
            except OSError as error:
                self.stop()
                raise SupervisorError(f'cannot start node {spec.name}: {error}') from None
            self._processes[spec.name] = process
            self._say(f'started {spec.name} ({spec.executable}, pid {process.popen.pid})')

    def __enter__(self) -> Supervisor:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def pids(self) -> dict[str, int]:
        """Process id of every running node."""
        return {name: p.popen.pid for name, p in self._processes.items() if p.running}

    def running(self) -> list[str]:
        """Names of the nodes whose process is alive."""
        return [name for name, p in self._processes.items() if p.running]

    def poll(self) -> list[NodeExit]:
        """Check the processes: report exits, restart by policy. Returns the new events.

        After a required node exits, :attr:`failed` is set; the caller stops the graph.
        """
        events = []
        now = time.monotonic()
        for name, process in self._processes.items():
            if process.restart_at is not None and now >= process.restart_at:
                process.restart_at = None
                process.restarts += 1
                process.start()
                self._say(f'restarted {name} (pid {process.popen.pid})')
                continue
            if process.popen is None or process.reported or process.popen.poll() is None:
                continue
            process.reported = True
            process.finish_output()
            spec = process.spec
            if spec.required:
                action = 'stop-graph'
            elif spec.restart and process.restarts < spec.max_restarts:
                action = 'restart'
                process.restart_at = now + spec.restart_delay_s
            else:
                action = 'none'
            event = NodeExit(name, process.popen.returncode, tuple(process.tail), action,
                             process.restarts)
            events.append(event)
            self._say(event.describe())
            if action == 'stop-graph' and self.failed is None:
                self.failed = event
        self._events += events
        return events

    @property
    def events(self) -> list[NodeExit]:
        """Every exit reported so far."""
        return list(self._events)

    def wait_until_ready(self, topics: Collection[str] | None = None,
                         services: Collection[str] | None = None,
                         actions: Collection[str] | None = None,
                         timeout_s: float = 30.0) -> None:
        """Wait until every node is in the ROS graph and the named interfaces exist.

        Defaults to the description's ``ready`` section. Uses a short-lived
        rclpy context of its own on this process's domain.

        Raises:
            SupervisorError: Timeout (naming what is missing) or a required node died.
        """
        import rclpy
        from rclpy.context import Context

        ready = self.graph.ready
        topics = list(ready.topics if topics is None else topics)
        services = list(ready.services if services is None else services)
        actions = list(ready.actions if actions is None else actions)
        context = Context()
        rclpy.init(context=context)
        node = rclpy.create_node(f'weld_up_probe_{os.getpid()}', context=context,
                                 enable_rosout=False, start_parameter_services=False)
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                self.poll()
                if self._interrupt.is_set():
                    raise SupervisorError('interrupted while waiting for the graph')
                if self.failed is not None:
                    raise SupervisorError(f'node {self.failed.name} died while the graph '
                                          f'was coming up:\n{self.failed.describe()}')
                missing = self._missing(node, topics, services, actions)
                if not missing:
                    return
                if time.monotonic() >= deadline:
                    raise SupervisorError(f'graph {self.graph.name} not ready after '
                                          f'{timeout_s:.0f} s; missing: {", ".join(missing)}')
                time.sleep(0.2)
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)

    def _missing(self, node, topics, services, actions) -> list[str]:
        names = {f'{ns.rstrip("/")}/{name}' for name, ns in node.get_node_names_and_namespaces()}
        missing = [f'node {spec.fqn}' for spec in self.graph.nodes if spec.fqn not in names]
        published = {name for name, _ in node.get_topic_names_and_types()
                     if node.count_publishers(name) > 0}
        missing += [f'topic {t}' for t in topics if t not in published]
        served = {name for name, _ in node.get_service_names_and_types()}
        missing += [f'service {s}' for s in services if s not in served]
        missing += [f'action {a}' for a in actions if f'{a}/_action/send_goal' not in served]
        return missing

    def stop(self, timeout_s: float | None = None) -> dict[str, int]:
        """Stop every node: SIGINT, wait, SIGTERM, wait, SIGKILL. Returns exit codes.

        Nodes stop in reverse start order (consumers before the cell they use).
        """
        timeout = self._stop_timeout if timeout_s is None else timeout_s
        processes = list(reversed(list(self._processes.values())))
        for process in processes:
            process.restart_at = None
            process.signal(signal.SIGINT)
        for signum, wait_s in ((signal.SIGTERM, timeout), (signal.SIGKILL, 3.0)):
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and any(p.running for p in processes):
                time.sleep(0.05)
            stubborn = [p for p in processes if p.running]
            for process in stubborn:
                self._say(f'{process.spec.name} did not stop; sending {signum.name}')
                process.signal(signum)
        codes = {}
        for process in processes:
            if process.popen is not None:
                try:
                    process.popen.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass
                process.finish_output()
                codes[process.spec.name] = process.popen.returncode
        return codes

    def run(self, ready_timeout_s: float | None = None) -> int:
        """Start, supervise until Ctrl-C/SIGTERM or a required node's exit, stop.

        Returns:
            0 after a requested stop, 1 if a required node ended the graph.
        """
        stop_requested = self._interrupt

        def on_signal(_signum, _frame) -> None:
            stop_requested.set()
        previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.start()
            if ready_timeout_s:
                try:
                    self.wait_until_ready(timeout_s=ready_timeout_s)
                    self._say(f'graph {self.graph.name} is up')
                except SupervisorError as error:
                    self._say(str(error))
                    return 1
            while not stop_requested.is_set():
                self.poll()
                if self.failed is not None:
                    break
                if not self.running() and not any(p.restart_at for p in
                                                  self._processes.values()):
                    self._say('every node has exited')
                    break
                stop_requested.wait(0.2)
            return 1 if self.failed is not None else 0
        finally:
            self._say('stopping the graph')
            codes = self.stop()
            self._say('stopped: ' + ', '.join(f'{n} ({c})' for n, c in codes.items()))
            for signum, handler in previous.items():
                signal.signal(signum, handler)
