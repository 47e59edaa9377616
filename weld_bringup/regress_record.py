"""Record the regression bags of ``bags/`` from the simulated graph (``weld regress record``).

Each recording brings up the part of ``config/graphs/sim.yaml`` it needs
(every node in its own process, fast mode, the short-joint scene), records
only the topics a replay needs, zstd-compressed MCAP chunks, into a
temporary folder, and swaps it in for ``bags/<name>/`` only when complete
(an interrupted recording leaves the old bag in place). The expected file is
then made by replaying the new bag (:mod:`weld_bringup.replay`), with the
live graph's own answer kept under ``recorded`` for reference.

* ``seam_scan``: ``laser_profiler``'s ScanSeam along the true seam of
  short_joint (15 mm overscan each end), 20 mm/s both ways, profiles at
  20 Hz (1 mm apart): ``/clock``, ``/rsi/tcp_pose``, ``/scancontrol_pointcloud``.
* ``localization``: the camera at the job's capture pose, one triggered
  frame with 2x2 binning (1224 x 1024 px: the Blackfly's own binning mode,
  a quarter of the 5 MB frame), ``qr_localizer``'s Localize: ``/clock``,
  ``/rsi/tcp_pose``, ``/camera/camera_info``, ``/camera/image_raw``.
* ``short_job``: the whole short-joint job exactly as
  ``test_weld_bringup_job_e2e.py`` runs it (``weld_bringup.demo.run_job``),
  filtered to the job's record topics: ``/clock``, ``/job/status``,
  ``/job/joint_results``, ``/planner/schedule``, ``/localization/joints``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import yaml

from weld_bringup.bag import bag_info, bag_topics, read_bag, write_messages
from weld_bringup.replay import wait_future
from weld_bringup.regress import (BAGS_DIR, REPO_ROOT, RegressError, bag_path, expected_path,
                                  write_expected)

CONFIG_DIR = REPO_ROOT / 'config'
GRAPH = CONFIG_DIR / 'graphs' / 'sim.yaml'
SCENE = CONFIG_DIR / 'scenes' / 'short_joint.yaml'
PROCEDURE = 'config/wps/paper_table_3_8.yaml'
#: The job's capture pose in test_weld_bringup_job_e2e.py (TCP, KUKA X Y Z A B C in base).
CAPTURE_POSE = [361.0, 149.0, 10.0, 0.0, 89.0, 0.0]
COMPRESSION = 'zstd'
_WRITER = {'compression': COMPRESSION, 'split_s': 1e6, 'chunk_bytes': 4 * 2**20}
_ALL_NODES = ('sim_cell', 'rsi_bridge', 'qr_localizer', 'touch_sensing', 'laser_profiler',
              'angle_compensation', 'multipass_planner', 'sequencer')

SEAM_SCAN_TOPICS = ['/clock', '/rsi/tcp_pose', '/scancontrol_pointcloud']
LOCALIZATION_TOPICS = ['/clock', '/rsi/tcp_pose', '/camera/camera_info', '/camera/image_raw']
JOB_TOPICS = ['/clock', '/job/status', '/job/joint_results', '/planner/schedule',
              '/localization/joints']

#: Tolerances written into new expected files (absolute, units of the value).
SEAM_SCAN_TOLERANCES = {
    'features.*_mm.value': 0.05, 'features.*_deg.value': 0.2, 'features.*.spread': 0.05,
    # counts vary run to run (a profile whose TCP pose is not in yet is dropped):
    # 72-80 of 80 seen in repeated replays of bags/seam_scan; the values are the check
    'features.groove_angle_deg.spread': 0.2, 'features.*.samples': 15,
    'features.length_mm': 0.5, 'features.start_point_mm.*': 0.5, 'features.end_point_mm.*': 0.5,
    'features.top_tilt_deg': 0.1, 'features.confidence': 0.05, 'profiles': 15, 'stalls': 1e9,
}
LOCALIZATION_TOLERANCES = {
    'joints.*.position_mm.*': 0.05, 'joints.*.kuka_abc_deg.*': 0.05,
    'joints.*.reprojection_error_px': 0.02,
}
JOB_TOLERANCES = {
    'joints.*.schedule.passes.*_mm_s': 0.01, 'joints.*.schedule.passes.*_mm': 0.01,
    'joints.*.schedule.passes.*_deg': 0.01, 'joints.*.schedule.passes.*_mm2': 0.01,
    'joints.*.schedule.passes.*_g': 0.01, 'joints.*.schedule.passes.*_s': 0.01,
    'joints.*.schedule.passes.current_a': 0.1, 'joints.*.schedule.passes.voltage_v': 0.01,
    'joints.*.schedule.total_*': 0.05,
}


def _free_port() -> int:
    from weld_bringup.demo import free_udp_port
    return free_udp_port()


def _commit() -> str:
    try:
        return subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO_ROOT, text=True,
                              capture_output=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ''


def _provenance(command: str) -> dict[str, str]:
    return {'date': datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'commit': _commit(), 'command': command}


def swap_in(new: Path, final: Path) -> None:
    """Replace the bag folder ``final`` by ``new`` (renames; the old one is removed last)."""
    old = final.with_name(f'.{final.name}.old')
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        os.replace(final, old)
    os.replace(new, final)
    if old.exists():
        shutil.rmtree(old)


class _LiveGraph:
    """A part of the sim graph under the supervisor plus a recording client node."""

    def __init__(self, keep: tuple[str, ...], overrides: dict[str, Any], log_dir: Path,
                 say: Callable[[str], None]) -> None:
        from weld_bringup.supervisor import Supervisor

        port = _free_port()
        values = {'scene_file': str(SCENE), 'rsi_bridge.port': port, 'sim_cell.pc_port': port}
        values.update(overrides)
        self.supervisor = Supervisor(GRAPH, overrides=values, log_dir=log_dir,
                                     skip=[n for n in _ALL_NODES if n not in keep], output=None)
        self._say = say
        self.context = None
        self.node = None
        self.executor = None

    def __enter__(self) -> _LiveGraph:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.parameter import Parameter

        self.supervisor.start()
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('weld_regress_recorder', context=self.context,
                                      parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.executor = MultiThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()
        return self

    def wait_ready(self, topics=(), services=(), actions=(), timeout_s: float = 180.0) -> None:
        from weld_bringup.supervisor import SupervisorError
        try:
            self.supervisor.wait_until_ready(topics=topics, services=services, actions=actions,
                                             timeout_s=timeout_s)
        except SupervisorError as error:
            raise RegressError(f'the recording graph did not come up: {error}') from None

    def __exit__(self, *exc) -> None:
        import rclpy
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=5.0)
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
        self.supervisor.stop()


def _record(graph: _LiveGraph, folder: Path, topics: list[str], body: Callable[[], Any]) -> Any:
    """Record ``topics`` into ``folder`` while ``body`` runs; returns its result."""
    from weld_bringup.recorder import BagRecorder

    recorder = BagRecorder(graph.node, folder, topics=topics, writer_options=dict(_WRITER))
    recorder.start()
    deadline = time.monotonic() + 20.0
    # images and profiles flow only once triggered; the others must be subscribed first
    while not set(recorder.recorded_topics) >= set(topics) - {'/camera/image_raw',
                                                              '/scancontrol_pointcloud'}:
        if time.monotonic() > deadline:
            break
        time.sleep(0.2)
    time.sleep(1.0)
    try:
        return body()
    finally:
        time.sleep(1.0)   # the last messages of the move reach the bag
        recorder.stop()


def record_seam_scan(bags_dir: Path, work: Path, say: Callable[[str], None]) -> dict[str, Any]:
    """Record ``seam_scan`` (see the module docstring); returns the expected-file data."""
    from weld_core.action_client import ThreadSafeActionClient
    from weld_core.conversions import pose_to_msg
    from weld_core.frames import Pose
    from weld_interfaces.action import ScanSeam
    from weld_sim.scene import load_scene

    from weld_bringup.replay import groove_features_dict

    joint = load_scene(SCENE).joints[0]
    overscan_mm = 15.0
    origin = joint.seam_pose @ Pose([0.0, -overscan_mm, 0.0])
    goal_in = {'joint_sequence': joint.sequence,
               'seam_frame_kuka': list(origin.to_kuka()),
               'scan_length_mm': joint.groove.length_mm + 2 * overscan_mm,
               'speed_mm_s': 20.0, 'profile_spacing_mm': 1.0, 'single_pass': False}
    goal = ScanSeam.Goal(joint_sequence=joint.sequence, seam_frame=pose_to_msg(origin),
                         scan_length=goal_in['scan_length_mm'] * 1e-3,
                         speed=goal_in['speed_mm_s'] * 1e-3, profile_spacing=1e-3)
    keep = ('sim_cell', 'rsi_bridge', 'laser_profiler')
    with _LiveGraph(keep, {'sim_cell.profiler.rate_hz': 20.0}, work / 'logs_seam_scan',
                    say) as graph:
        graph.wait_ready(topics=['/clock', '/rsi/tcp_pose'], actions=['/laser/scan_seam'])
        # park the torch 20 mm above the scan start first, so the recording holds the
        # scan and a short approach, not a long turn of the wrist
        _move(graph, _scan_start(origin) @ Pose([-20.0, 0.0, 0.0]))
        client = ThreadSafeActionClient(graph.node, ScanSeam, '/laser/scan_seam')
        client.wait_for_server(timeout_sec=30.0)

        def scan():
            handle = wait_future(client.send_goal_async(goal), 30.0, 'laser_profiler')
            return wait_future(handle.get_result_async(), 600.0, 'the seam scan').result

        say('weld regress: recording seam_scan (laser_profiler scanning short_joint)')
        result = _record(graph, work / 'seam_scan', SEAM_SCAN_TOPICS, scan)
    if not result.success:
        raise RegressError(f'the live seam scan failed: {result.message}')
    return {'name': 'seam_scan', 'kind': 'seam_scan',
            'description': 'laser_profiler ScanSeam over config/scenes/short_joint.yaml joint 1: '
                           f'true seam, {overscan_mm:g} mm overscan, 20 mm/s both ways, profiles '
                           'at 20 Hz; replayed through laser_profiler with a replayed robot',
            'bag': 'seam_scan',
            'inputs': {'goal': goal_in, 'parameters': {}},
            'tolerances': dict(SEAM_SCAN_TOLERANCES), 'expected': {},
            'recorded': {'live_result': {'message': result.message,
                                         'features': groove_features_dict(result.features)},
                         'truth': {'thickness_mm': joint.groove.thickness_mm,
                                   'groove_angle_deg': joint.groove.groove_angle_deg,
                                   'root_gap_mm': joint.groove.root_gap_mm,
                                   'root_face_mm': joint.groove.root_face_mm,
                                   'length_mm': joint.groove.length_mm},
                         **_provenance('weld regress record --only seam_scan')}}


def _scan_start(origin):
    """Where laser_profiler starts a scan of ``origin`` with its default TCP pose and mount."""
    from weld_core.frames import Pose
    from weld_laser.laser_profiler_node import DEFAULT_TCP_IN_SEAM, laser_lead_mm

    hand_laser = yaml.safe_load((CONFIG_DIR / 'cell' / 'hand_laser.yaml').read_text())
    mount = Pose(hand_laser['translation_mm'], hand_laser['rotation_xyzw'])
    tcp_in_seam = Pose.from_kuka(*DEFAULT_TCP_IN_SEAM)
    lead = laser_lead_mm(tcp_in_seam, mount)
    return origin @ Pose([0.0, -lead, 0.0]) @ tcp_in_seam


def _move(graph: _LiveGraph, target) -> None:
    """Move the TCP to ``target`` (base) through the bridge before recording."""
    from weld_core.action_client import ThreadSafeActionClient
    from weld_core.conversions import pose_to_stamped
    from weld_interfaces.action import MoveLinear

    mover = ThreadSafeActionClient(graph.node, MoveLinear, '/rsi/move_linear')
    if not mover.wait_for_server(timeout_sec=30.0):
        raise RegressError('rsi_bridge does not serve /rsi/move_linear')
    goal = MoveLinear.Goal(target=pose_to_stamped(target, 'base',
                                                  graph.node.get_clock().now().to_msg()),
                           speed=0.1, acceleration=0.5)
    handle = wait_future(mover.send_goal_async(goal), 30.0, 'rsi_bridge')
    moved = wait_future(handle.get_result_async(), 300.0, 'the move before recording').result
    if not moved.success:
        raise RegressError(f'the move before recording failed: {moved.message}')


def binned_camera(work: Path, factor: int = 2) -> tuple[Path, Path]:
    """Truth and nominal cell folders whose camera bins ``factor`` x ``factor`` pixels.

    Binning divides the image size and the focal lengths by ``factor`` and
    maps the principal point as pixel centres do: ``(c + 0.5) / f - 0.5``.

    Returns:
        (truth dir for sim_cell's cell_truth_dir, nominal camera_info.yaml).
    """
    def scaled(path: Path) -> dict:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
        data['image_width'] //= factor
        data['image_height'] //= factor
        k = data['camera_matrix']['data']
        k[0], k[4] = k[0] / factor, k[4] / factor
        k[2], k[5] = (k[2] + 0.5) / factor - 0.5, (k[5] + 0.5) / factor - 0.5
        p = data['projection_matrix']['data']
        p[0], p[5] = p[0] / factor, p[5] / factor
        p[2], p[6] = (p[2] + 0.5) / factor - 0.5, (p[6] + 0.5) / factor - 0.5
        return data

    truth = work / 'cell_binned' / 'sim_truth'
    shutil.copytree(CONFIG_DIR / 'cell' / 'sim_truth', truth, dirs_exist_ok=True)
    (truth / 'camera_info.yaml').write_text(
        yaml.safe_dump(scaled(CONFIG_DIR / 'cell' / 'sim_truth' / 'camera_info.yaml'),
                       sort_keys=False), encoding='utf-8')
    nominal = work / 'cell_binned' / 'camera_info.yaml'
    nominal.write_text(yaml.safe_dump(scaled(CONFIG_DIR / 'cell' / 'camera_info.yaml'),
                                      sort_keys=False), encoding='utf-8')
    return truth, nominal


def record_localization(bags_dir: Path, work: Path,
                        say: Callable[[str], None]) -> dict[str, Any]:
    """Record ``localization`` (see the module docstring); returns the expected-file data."""
    from weld_core.frames import Pose
    from weld_interfaces.srv import Localize
    from weld_sim.scene import load_scene

    from weld_bringup.replay import joint_location_dict

    truth_dir, nominal = binned_camera(work)
    keep = ('sim_cell', 'rsi_bridge', 'qr_localizer')
    # the whole cell renders from the binned truth (a copy of sim_truth but for the camera)
    overrides = {'sim_cell.cell_truth_dir': str(truth_dir),
                 'sim_cell.camera.camera_info_file': str(nominal)}
    with _LiveGraph(keep, overrides, work / 'logs_localization', say) as graph:
        graph.wait_ready(topics=['/clock', '/rsi/tcp_pose'], services=['/localization/localize'],
                         actions=['/rsi/move_linear'])
        _move(graph, Pose.from_kuka(*CAPTURE_POSE))
        client = graph.node.create_client(Localize, '/localization/localize')
        client.wait_for_service(timeout_sec=30.0)
        say('weld regress: recording localization (one binned frame at the capture pose)')
        response = _record(graph, work / 'localization', LOCALIZATION_TOPICS, lambda: wait_future(
            client.call_async(Localize.Request(timeout=10.0)), 120.0, 'qr_localizer'))
    if not response.success:
        raise RegressError(f'the live localisation failed: {response.message}')
    joint = load_scene(SCENE).joints[0]
    x, y, z, a, b, c = joint.qr_pose().to_kuka()
    return {'name': 'localization', 'kind': 'localization',
            'description': 'qr_localizer Localize from one frame of the sim camera at the job\'s '
                           'capture pose over config/scenes/short_joint.yaml, 2x2 binning '
                           '(1224 x 1024 px)',
            'bag': 'localization',
            'inputs': {'parameters': {}, 'localize_timeout_s': 0.5,
                       'capture_pose_kuka': CAPTURE_POSE, 'camera_binning': 2},
            'tolerances': dict(LOCALIZATION_TOLERANCES), 'expected': {},
            'recorded': {'live_result': {'joints': [joint_location_dict(j)
                                                    for j in response.joints]},
                         'truth': {'joints': [{'sequence': joint.sequence,
                                               'position_mm': [x, y, z],
                                               'kuka_abc_deg': [a, b, c]}]},
                         **_provenance('weld regress record --only localization')}}


def record_job(bags_dir: Path, work: Path, say: Callable[[str], None],
               run_dir: Path | None = None) -> dict[str, Any]:
    """Record ``short_job`` (see the module docstring); returns the expected-file data.

    Args:
        bags_dir: Where the bags go.
        work: Scratch folder.
        say: Progress output.
        run_dir: A finished run folder of the short job (``weld demo --scene
            config/scenes/short_joint.yaml ...``) to take the bag from instead
            of running the job again.
    """
    from rclpy.serialization import deserialize_message

    from weld_bringup.demo import DemoOptions, run_job
    from weld_bringup.replay import schedule_dict
    from weld_interfaces.msg import WeldSchedule

    options = DemoOptions(
        scene_file=SCENE, runs_dir=work / 'runs', job_timeout_s=1500.0,
        overrides=(('sequencer.capture_poses', CAPTURE_POSE),
                   ('sequencer.max_joint_length_mm', 220.0),
                   ('sequencer.inspection_back_mm', 80.0)))
    if run_dir is None:
        say('weld regress: recording short_job (the whole short-joint job; minutes)')
        code, run_dir = run_job(options, say=lambda line: None)
        if code != 0:
            raise RegressError(f'the short job did not end well (exit {code}); see {run_dir}')
    run_dir = Path(run_dir)
    if not (run_dir / 'summary.json').is_file():
        # a run whose outputs were not written yet: write them from its bag
        from weld_bringup.demo import write_outputs
        write_outputs(run_dir, options, None, say=lambda line: None)
    filter_bag(run_dir / 'bag', work / 'short_job', JOB_TOPICS)
    schedules = [schedule_dict(deserialize_message(m.data, WeldSchedule))
                 for m in read_bag(work / 'short_job', topics=['/planner/schedule'])]
    summary = yaml.safe_load((run_dir / 'summary.json').read_text(encoding='utf-8'))
    return {'name': 'short_job', 'kind': 'job',
            'description': 'the whole short-joint job (config/scenes/short_joint.yaml) as '
                           'test_weld_bringup_job_e2e.py runs it; replayed: the groove the job '
                           'measured into multipass_planner on the job\'s /clock',
            'bag': 'short_job',
            'inputs': {'parameters': {}, 'procedure_file': PROCEDURE, 'joints': [1]},
            'tolerances': dict(JOB_TOLERANCES), 'expected': {},
            'recorded': {'first_schedule_passes': len(schedules[0]['passes']) if schedules
                         else None,
                         'schedules_published': len(schedules),
                         'job_passes_planned': [j.get('passes_planned')
                                                for j in summary.get('joints', [])],
                         **_provenance('weld regress record --only short_job')}}


def filter_bag(source: Path, target: Path, topics: list[str]) -> None:
    """Copy ``topics`` of a bag into a new zstd-compressed bag (QoS and order kept).

    Raises:
        RegressError: A topic is not in the source bag.
    """
    offered = bag_topics(source)
    missing = [t for t in topics if t not in offered]
    if missing:
        raise RegressError(f'{source}: no topic {", ".join(missing)} to keep')
    write_messages(target, read_bag(source, topics=topics),
                   qos={t: offered[t][1] for t in topics}, **_WRITER)


RECORDERS = {'seam_scan': record_seam_scan, 'localization': record_localization,
             'short_job': record_job}


def record(name: str, bags_dir: Path = BAGS_DIR, say: Callable[[str], None] = print,
           job_run: Path | None = None) -> dict:
    """Record one bag and write it and its expected file into ``bags_dir`` (atomically).

    Returns:
        The expected-file data (its ``expected`` section from a replay of the new bag).

    Raises:
        RegressError: Unknown name, or the graph or a replay failed.
    """
    from weld_bringup.replay import run_replay

    if name not in RECORDERS:
        raise RegressError(f'no bag {name!r} (known: {", ".join(RECORDERS)})')
    bags_dir = Path(bags_dir)
    bags_dir.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f'.record_{name}_', dir=bags_dir))
    try:
        extra = {'run_dir': job_run} if name == 'short_job' and job_run else {}
        data = RECORDERS[name](bags_dir, work, say, **extra)
        new_bag = work / name
        info = bag_info(new_bag)
        say(f'weld regress: {name}: {info.message_count} messages, '
            f'{info.size_bytes / 2**20:.2f} MiB; replaying it for the expected outputs')
        data['expected'] = run_replay(data['kind'], new_bag, data['inputs'])
        swap_in(new_bag, bag_path(name, bags_dir))
        write_expected(expected_path(name, bags_dir), data)
        return data
    finally:
        shutil.rmtree(work, ignore_errors=True)
