"""``weld doctor``: the checks a commissioning engineer runs on a cell before a job.

Pure part (no rclpy, no messages): every check takes what was found (a file,
a set of running node names, counted topic arrivals, RobotState samples, RSI
datagrams) and returns :class:`Check` results that name the problem and a
hint. ``weld_bringup/doctor_cli.py`` gathers the live facts over DDS and UDP.

Checks:

* nodes: every node the graph description declares is in the ROS graph;
* topics: each topic the graph's nodes publish is alive at the rate their
  parameters imply (:data:`PUBLISHED_TOPICS`; a ``--rates`` table adds or
  overrides entries, e.g. for the real cell's device drivers); a latched
  topic only needs a message, an on-demand one (profiles outside scans,
  software-triggered frames) only a publisher;
* calibration files: camera_info YAML (readable, size and intrinsics
  plausible, distortion finite and not folding inside the image), hand-eye
  and hand-laser transforms (proper rotation, plausible mount distance),
  RSI_EthernetConfig.xml (parses, its PORT is where the bridge listens and
  where the controller sends);
* the RSI link: RobotState samples (connected, RSI active, no fault, IPOC
  advancing, late count not growing) or, with no bridge running, a UDP probe
  that plays the robot for a few cycles and checks the ``<Sen>`` answers.
  The probe never commands motion: it only sends ``<Rob>`` state datagrams
  and reads the replies; their corrections are discarded.

Units: Hz, s, mm, deg, px.
"""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from weld_bringup.graph import GraphSpec, config_root
from weld_core.errors import ConfigError, WeldError
from weld_core.frames import kuka_abc_to_matrix, quaternion_to_matrix, rotation_angle_deg
from weld_core.yaml_io import read_yaml

OK, WARN, FAIL, SKIP = 'ok', 'warn', 'fail', 'skip'

#: Clocks a rate can be measured in: the graph's ROS time (sim time with
#: use_sim_time), or the wall clock (steady timers, e.g. /rsi/state).
ROS_CLOCK, WALL_CLOCK = 'ros', 'wall'

#: Kinds of topic expectation.
RATE, LATCHED, ON_DEMAND = 'rate', 'latched', 'on-demand'


class DoctorError(ConfigError):
    """Bad usage of ``weld doctor`` (an invalid rates table or option); exit code 2."""


@dataclass(frozen=True)
class Check:
    """One result line of ``weld doctor``.

    Attributes:
        category: ``node``, ``topic``, ``calibration`` or ``rsi``.
        name: What was checked (``/sim_cell``, ``/rsi/tcp_pose``, a file name).
        status: ``ok``, ``warn``, ``fail`` or ``skip``.
        detail: What was found (the problem when not ok).
        hint: What to do about it (empty when ok).
    """

    category: str
    name: str
    status: str
    detail: str
    hint: str = ''


@dataclass(frozen=True)
class Report:
    """Every check of one ``weld doctor`` run.

    Attributes:
        graph: Name of the graph description checked.
        checks: The results, in the order they were made.
    """

    graph: str
    checks: tuple[Check, ...]

    @property
    def failures(self) -> tuple[Check, ...]:
        """The failed checks."""
        return tuple(c for c in self.checks if c.status == FAIL)

    @property
    def exit_code(self) -> int:
        """0 when nothing failed, 1 otherwise (warnings do not fail)."""
        return 1 if self.failures else 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form: graph, ok, counts per status, and every check."""
        counts = {s: sum(c.status == s for c in self.checks) for s in (OK, WARN, FAIL, SKIP)}
        return {'graph': self.graph, 'ok': not self.failures, 'counts': counts,
                'checks': [asdict(c) for c in self.checks]}


def format_table(report: Report) -> str:
    """The report as a fixed-width table: status, category, name, detail; hints under problems."""
    rows = [('STATUS', 'CHECK', 'NAME', 'DETAIL')]
    for check in report.checks:
        rows.append((check.status.upper(), check.category, check.name, check.detail))
        if check.hint and check.status in (WARN, FAIL):
            rows.append(('', '', '', f'hint: {check.hint}'))
    status_w = max(len(r[0]) for r in rows)
    cat_w = max(len(r[1]) for r in rows)
    name_w = min(max(len(r[2]) for r in rows), 40)
    lines = []
    for status, category, name, detail in rows:
        lead = f'{status:<{status_w}}  {category:<{cat_w}}  {name:<{name_w}}  '
        lines.append((lead + detail).rstrip())
    counts = report.to_dict()['counts']
    verdict = 'no problems found' if not report.failures else \
        f'{counts[FAIL]} problem(s): not ready for a job'
    lines.append('')
    lines.append(f'graph {report.graph}: {counts[OK]} ok, {counts[WARN]} warning(s), '
                 f'{counts[FAIL]} failed, {counts[SKIP]} skipped -> {verdict}')
    return '\n'.join(lines)


def report_json(report: Report) -> str:
    """The report as indented JSON."""
    return json.dumps(report.to_dict(), indent=2)


# --- nodes -------------------------------------------------------------------------

def check_nodes(graph: GraphSpec, running: Iterable[str]) -> list[Check]:
    """Every node of the description in the ROS graph.

    Args:
        graph: The graph description.
        running: Fully qualified names of the nodes seen (``/sim_cell``).
    """
    seen = set(running)
    checks = []
    for spec in graph.nodes:
        if spec.fqn in seen:
            checks.append(Check('node', spec.fqn, OK, f'running ({spec.executable})'))
        else:
            role = 'required' if spec.required else 'optional'
            checks.append(Check(
                'node', spec.fqn, FAIL, f'not running ({role} node, executable {spec.executable})',
                f'start the graph (weld up {graph.name}) or this node '
                f'(weld run {spec.executable}); '
                f'its log is <log_dir>/{spec.name}.log'))
    return checks


# --- topic expectations ------------------------------------------------------------

@dataclass(frozen=True)
class TopicExpectation:
    """What one topic should do while the cell is idle before a job.

    Attributes:
        topic: Topic name (after the node's remappings).
        kind: ``rate`` (alive at ``rate_hz``), ``latched`` (one message is
            enough) or ``on-demand`` (a publisher is enough: it publishes
            only when asked, e.g. during a scan).
        rate_hz: Expected rate for ``rate``, Hz.
        clock: Clock of the rate: ``ros`` (graph time) or ``wall``.
        node: The graph node that publishes it ('' for a device driver
            outside the graph).
        why: Where the expectation comes from (``sim_cell: profiler.rate_hz = 25``).
    """

    topic: str
    kind: str
    rate_hz: float | None = None
    clock: str = ROS_CLOCK
    node: str = ''
    why: str = ''


def _rsi_cycle_ms(params: Mapping[str, Any]) -> float:
    return float(params.get('cycle_ms') or 4)


# Each rule: (topic, parameters it needs, function(params) -> (kind, rate_hz, clock, why)).
_Rule = tuple[str, tuple[str, ...],
              Callable[[Mapping[str, Any]], tuple[str | None, float | None, str, str]]]


def _rate_param(name: str, clock: str = ROS_CLOCK, on_demand_if: str | None = None,
                on_demand_when: bool = True, zero_on_demand: bool = False):
    """A rate given by parameter ``name``, Hz; on demand while ``on_demand_if`` is
    ``on_demand_when``, or (``zero_on_demand``) while the rate is 0 or unset."""
    def rule(p: Mapping[str, Any]):
        if on_demand_if is not None and bool(p.get(on_demand_if)) == on_demand_when:
            return ON_DEMAND, None, clock, f'{on_demand_if} = {p.get(on_demand_if)}'
        if zero_on_demand and not p.get(name):
            return ON_DEMAND, None, clock, f'{name} = {p.get(name, 0)}'
        if p.get(name) is None:
            return ON_DEMAND, None, clock, f'{name} unknown'
        return RATE, float(p[name]), clock, f'{name} = {p[name]:g}'
    return rule


def _per_cycles(name: str, clock: str = ROS_CLOCK, only_if: str | None = None,
                default: int = 1):
    """Every ``name`` RSI cycles (``default`` where the parameter is unset)."""
    def rule(p: Mapping[str, Any]):
        if only_if is not None and not p.get(only_if):
            return None, None, clock, f'{only_if} = {p.get(only_if)}'   # not published
        every = int(p.get(name) or default)
        cycle = _rsi_cycle_ms(p)
        return RATE, 1000.0 / (cycle * every), clock, f'{cycle:g} ms cycle / {name} = {every}'
    return rule


def _fixed(kind: str, rate_hz: float | None = None, clock: str = ROS_CLOCK, why: str = ''):
    return lambda _p: (kind, rate_hz, clock, why)


#: The topics each executable of the package publishes, and how their rates
#: follow from its parameters. RSI-cycle topics run on the robot's cycles:
#: graph time (IPOC / sim time in fast mode, wall clock on a real cell); so do
#: sim_cell's devices, which sample its world at the cycles' instants.
PUBLISHED_TOPICS: dict[str, tuple[_Rule, ...]] = {
    'sim_cell': (
        ('/clock', ('fast_mode', 'cycle_ms', 'clock_every_n_cycles'),
         _per_cycles('clock_every_n_cycles', only_if='fast_mode')),
        ('/sim/tcp_pose_true', ('cycle_ms', 'pose_every_n_cycles'),
         _per_cycles('pose_every_n_cycles', default=10)),
        ('/sim/rsi_status', (), _fixed(LATCHED, why='latched, 5 Hz')),
        ('/camera/image_raw', ('camera.rate_hz',),
         _rate_param('camera.rate_hz', zero_on_demand=True)),
        ('/camera/camera_info', ('camera.rate_hz',),
         _rate_param('camera.rate_hz', zero_on_demand=True)),
        ('/scancontrol_pointcloud', ('profiler.rate_hz', 'profiler.transfer_on_start'),
         _rate_param('profiler.rate_hz', on_demand_if='profiler.transfer_on_start',
                     on_demand_when=False)),
        ('/sim/ground_truth', (), _fixed(LATCHED, why='latched scene truth')),
        ('/sim/deposits', (), _fixed(LATCHED, why='latched deposits')),
    ),
    'rsi_bridge': (
        ('/rsi/tcp_pose', ('cycle_ms', 'pose_publish_every_n'),
         _per_cycles('pose_publish_every_n')),
        ('/rsi/state', ('state_rate_hz',), _rate_param('state_rate_hz', clock=WALL_CLOCK)),
        ('/rsi/welder_io', ('cycle_ms', 'pose_publish_every_n', 'welder_io_file'),
         _per_cycles('pose_publish_every_n', only_if='welder_io_file')),
    ),
    'welder_io': (
        ('/welder/state', (), _fixed(ON_DEMAND, why='with each /rsi/welder_io')),
    ),
    'qr_localizer': (
        ('/localization/joints', (), _fixed(ON_DEMAND, why='after a localisation')),
    ),
    'laser_profiler': (
        ('/laser/profile_features', (), _fixed(ON_DEMAND, why='during scans')),
    ),
    'multipass_planner': (
        ('/planner/schedule', (), _fixed(ON_DEMAND, why='after a plan')),
    ),
    'sequencer': (
        ('/job/status', (), _fixed(RATE, 2.0, why='status every 0.5 s')),
    ),
    'talker': (
        ('/chatter', ('rate_hz',), _rate_param('rate_hz')),
    ),
}


def parameters_needed(graph: GraphSpec) -> dict[str, tuple[str, ...]]:
    """Per node, the parameters the topic rules and the file checks read."""
    needed = {}
    for spec in graph.nodes:
        names = {n for _, params, _ in PUBLISHED_TOPICS.get(spec.executable, ()) for n in params}
        names |= set(CALIBRATION_PARAMETERS.get(spec.executable, {}))
        if spec.executable == 'rsi_bridge':
            names |= {'port', 'correction_mode'}
        if spec.executable == 'sim_cell':
            names |= {'pc_port', 'correction_mode'}
        if names:
            needed[spec.name] = tuple(sorted(names))
    return needed


def described_parameters(graph: GraphSpec) -> dict[str, dict[str, Any]]:
    """Each node's parameters as the description sets them: graph-wide, files, inline.

    Parameter files count for entries under the node's name, ``/<name>`` or
    ``/**``; unreadable files are left out (``weld up`` reports them).
    """
    out = {}
    for spec in graph.nodes:
        values = dict(graph.parameters)
        for path in spec.parameter_files:
            try:
                document = yaml.safe_load(Path(path).read_text(encoding='utf-8')) or {}
            except (OSError, yaml.YAMLError):
                continue
            for key in ('/**', spec.name, spec.fqn, spec.fqn.lstrip('/')):
                entry = document.get(key) if isinstance(document, dict) else None
                if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict):
                    values.update(entry['ros__parameters'])
        values.update(spec.parameters)
        out[spec.name] = values
    return out


def expected_topics(graph: GraphSpec, parameters: Mapping[str, Mapping[str, Any]],
                    table: Sequence[TopicExpectation] = ()) -> list[TopicExpectation]:
    """The topics of a graph and what each should do.

    Args:
        graph: The graph description.
        parameters: Per node name, its parameter values (live ones, else the
            description's); a missing value makes a rate unknown (on demand).
        table: Entries from a rates table; they replace derived ones per topic.
    """
    derived: dict[str, TopicExpectation] = {}
    for spec in graph.nodes:
        remap = dict(spec.remappings)
        values = parameters.get(spec.name, {})
        for topic, _names, rule in PUBLISHED_TOPICS.get(spec.executable, ()):
            kind, rate, clock, why = rule(values)
            if kind is None:
                continue
            name = remap.get(topic, topic)
            derived[name] = TopicExpectation(name, kind, rate, clock, spec.fqn,
                                             f'{spec.name}: {why}' if why else spec.name)
    for entry in table:
        derived[entry.topic] = entry
    return list(derived.values())


def parse_rates_table(data: Any, source: str = 'rates table') -> list[TopicExpectation]:
    """Topic expectations from YAML data.

    Format::

        rates:
          /camera/image_raw: {rate_hz: 10.0, clock: wall}   # or just: 10.0
          /scancontrol_pointcloud: 300.0
          /welder/state: {rate_hz: 50}
          /robot_description: latched
          /laser/profile_features: on-demand

    Raises:
        DoctorError: Not of that form (the entry is named).
    """
    if not isinstance(data, dict) or not isinstance(data.get('rates'), dict):
        raise DoctorError(f'{source}: expected a mapping "rates: {{topic: rate_hz | '
                          f'{{rate_hz, clock}} | latched | on-demand}}"')
    out = []
    for topic, value in data['rates'].items():
        where = f'{source}: rates.{topic}'
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise DoctorError(f'{where}: topic names must be absolute (/name)')
        clock = ROS_CLOCK
        if isinstance(value, dict):
            unknown = set(value) - {'rate_hz', 'clock'}
            if unknown:
                raise DoctorError(f'{where}: unknown field(s) {", ".join(sorted(unknown))} '
                                  f'(fields: rate_hz, clock)')
            clock = value.get('clock', ROS_CLOCK)
            value = value.get('rate_hz')
        if clock not in (ROS_CLOCK, WALL_CLOCK):
            raise DoctorError(f'{where}: clock must be ros or wall, got {clock!r}')
        if value in (LATCHED, ON_DEMAND):
            out.append(TopicExpectation(topic, value, None, clock, '', source))
        elif isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0 \
                and math.isfinite(value):
            out.append(TopicExpectation(topic, RATE, float(value), clock, '', source))
        else:
            raise DoctorError(f'{where}: expected a rate in Hz > 0, latched or on-demand, '
                              f'got {value!r}')
    return out


def load_rates_table(path: str | Path) -> list[TopicExpectation]:
    """Read a rates table file (:func:`parse_rates_table`).

    Raises:
        DoctorError: Missing file, bad YAML or a bad entry.
    """
    path = Path(path)
    return parse_rates_table(read_yaml(path, DoctorError, f'rates table {path}'), str(path))


# --- topic checks ------------------------------------------------------------------

@dataclass(frozen=True)
class TopicObservation:
    """What was seen of one topic during the measurement.

    Attributes:
        topic: Topic name.
        publishers: Publishers in the graph.
        messages: Messages received.
        rate_ros_hz: Messages per second of graph time over the window (None:
            graph time did not advance).
        rate_wall_hz: Messages per wall-clock second over the window.
        window_s: Wall-clock length of the measurement, s.
        sim_time: The graph runs on sim time (/clock).
    """

    topic: str
    publishers: int
    messages: int
    rate_ros_hz: float | None
    rate_wall_hz: float | None
    window_s: float
    sim_time: bool = False


def check_topic(expectation: TopicExpectation, observation: TopicObservation,
                min_rate_fraction: float = 0.8) -> Check:
    """Judge one topic.

    Args:
        expectation: What it should do.
        observation: What it did.
        min_rate_fraction: Below this fraction of the expected rate it is slow.
    """
    e, o = expectation, observation
    publisher = f'published by {e.node}' if e.node else 'published by a driver outside the graph'
    if o.publishers == 0:
        return Check('topic', e.topic, FAIL, 'no publisher',
                     f'it is {publisher}: is that node up? (weld node list)')
    if e.kind == ON_DEMAND:
        extra = f', {o.messages} message(s)' if o.messages else ''
        return Check('topic', e.topic, OK,
                     f'{o.publishers} publisher(s){extra}; publishes on demand ({e.why})')
    if e.kind == LATCHED:
        if o.messages:
            return Check('topic', e.topic, OK, f'latched message received ({e.why})')
        return Check('topic', e.topic, FAIL, f'silent: no latched message in {o.window_s:.1f} s',
                     f'{publisher}; it publishes once at start with transient-local QoS: '
                     'restart the node if it never did')
    if o.messages == 0:
        return Check('topic', e.topic, FAIL,
                     f'silent: no message in {o.window_s:.1f} s ({e.rate_hz:g} Hz expected)',
                     f'{publisher}; ' + _silent_hint(e))
    rate = o.rate_wall_hz if e.clock == WALL_CLOCK else o.rate_ros_hz
    if rate is not None and not math.isfinite(rate):
        rate = None
    unit = 'Hz sim time' if e.clock == ROS_CLOCK and o.sim_time else 'Hz'
    if rate is None:
        if e.clock == ROS_CLOCK and o.rate_wall_hz is not None:
            return Check('topic', e.topic, FAIL,
                         f'graph time not advancing: {o.messages} message(s) while /clock '
                         'stood still',
                         'with use_sim_time the graph needs /clock (sim_cell in fast mode)')
        return Check('topic', e.topic, FAIL,
                     f'slow: {o.messages} message in {o.window_s:.1f} s ({e.rate_hz:g} Hz '
                     f'expected)', f'{publisher}; ' + _silent_hint(e))
    if rate < min_rate_fraction * e.rate_hz:
        return Check('topic', e.topic, FAIL,
                     f'slow: {_hz(rate)} {unit} of {e.rate_hz:g} expected ({e.why})',
                     f'{publisher}; an overloaded machine or a stalled node '
                     '(check its log; weld topic hz ' + e.topic + ')')
    if rate > e.rate_hz / min_rate_fraction:
        return Check('topic', e.topic, WARN,
                     f'fast: {_hz(rate)} {unit} of {e.rate_hz:g} expected ({e.why})',
                     'a second publisher, or a parameter that differs from the description')
    return Check('topic', e.topic, OK, f'{_hz(rate)} {unit} ({e.rate_hz:g} expected)')


def _hz(rate: float) -> str:
    return f'{rate:.3g}' if rate < 100 else f'{rate:.0f}'


def _silent_hint(e: TopicExpectation) -> str:
    if e.topic in ('/rsi/tcp_pose', '/sim/tcp_pose_true', '/clock'):
        return 'it publishes on RSI cycles: is the robot sending (see the RSI link check)?'
    return 'its node is up but publishes nothing: check its log and parameters'


# --- calibration files -------------------------------------------------------------

#: File parameters of the package's nodes and the kind of file each names.
CALIBRATION_PARAMETERS: dict[str, dict[str, str]] = {
    'sim_cell': {'camera.camera_info_file': 'camera_info', 'rsi_config': 'rsi_config'},
    'qr_localizer': {'hand_eye_file': 'hand_eye'},
    'laser_profiler': {'hand_laser_file': 'hand_laser'},
    'rsi_bridge': {'rsi_config': 'rsi_config'},
}

#: The nodes' documented defaults, relative to the config folder.
DEFAULT_FILES = {'camera_info': 'cell/camera_info.yaml', 'hand_eye': 'cell/hand_eye.yaml',
                 'hand_laser': 'cell/hand_laser.yaml',
                 'rsi_config': 'rsi/sim/RSI_EthernetConfig_relative.xml'}

#: The frames each mount transform must connect.
TRANSFORM_FRAMES = {'hand_eye': ('tcp', 'camera'), 'hand_laser': ('tcp', 'scancontrol')}


@dataclass(frozen=True)
class CalibrationLimits:
    """What counts as plausible in a calibration file.

    Attributes:
        min_image_px: Smallest image side, px.
        max_image_px: Largest image side, px.
        fov_range_deg: Horizontal field of view allowed, deg (a pinhole lens).
        max_aspect_deviation: Largest |fx / fy - 1| (square pixels).
        max_principal_offset: Largest offset of (cx, cy) from the image centre,
            as a fraction of the image size (beyond: warning).
        max_tangential: Largest |p1|, |p2| before a warning.
        mount_distance_mm: (min, max) distance of a torch-mounted device from
            the TCP, mm: not at the wire tip, not beyond the arm's reach.
        orthonormal_tolerance: Largest |R^T R - I| entry of a rotation matrix.
        quaternion_norm_tolerance: Largest | |q| - 1 | of a stored quaternion.
        abc_agreement_deg: Largest angle between rotation_xyzw and kuka_abc_deg.
    """

    min_image_px: int = 64
    max_image_px: int = 20000
    fov_range_deg: tuple[float, float] = (2.0, 150.0)
    max_aspect_deviation: float = 0.1
    max_principal_offset: float = 0.15
    max_tangential: float = 0.05
    mount_distance_mm: tuple[float, float] = (20.0, 1000.0)
    orthonormal_tolerance: float = 1e-3
    quaternion_norm_tolerance: float = 1e-3
    abc_agreement_deg: float = 0.05


def _calibration_check(name: str, problems: list[str], warnings: list[str], summary: str,
                       hint: str) -> Check:
    if problems:
        return Check('calibration', name, FAIL, '; '.join(problems + warnings), hint)
    if warnings:
        return Check('calibration', name, WARN, '; '.join(warnings), hint)
    return Check('calibration', name, OK, summary)


def _read_mapping(path: Path, what: str) -> tuple[dict | None, Check | None]:
    """The YAML mapping in a file, or a failed check saying why not."""
    if not path.is_file():
        return None, Check('calibration', str(path), FAIL, f'{what} file missing',
                           f'calibrate (weld calibrate ...) or point the node\'s parameter '
                           f'at the cell\'s file')
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError) as exc:
        return None, Check('calibration', str(path), FAIL, f'{what} file unreadable: {exc}',
                           'check its permissions and encoding')
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark else ''
        return None, Check('calibration', str(path), FAIL,
                           f'{what} file is not valid YAML{where}: '
                           f'{getattr(exc, "problem", None) or exc}',
                           'fix the file or write it again with the calibration CLI')
    if not isinstance(data, dict):
        return None, Check('calibration', str(path), FAIL,
                           f'{what} file is not a YAML mapping', 'wrong file?')
    return data, None


def check_camera_info(path: str | Path,
                      limits: CalibrationLimits = CalibrationLimits()) -> Check:
    """A camera_info YAML (camera_calibration_parsers format): readable and plausible.

    Fails on: a missing or unreadable file, missing fields, an image size
    outside ``limits``, non-positive or non-finite intrinsics, a principal
    point outside the image, a field of view outside ``fov_range_deg``,
    pixels far from square, non-finite distortion, or radial distortion that
    folds back (is not monotonic) inside the image.
    """
    path = Path(path)
    data, failed = _read_mapping(path, 'camera_info')
    if failed:
        return failed
    from weld_localization.camera_calibration import read_camera_info
    from weld_localization.errors import CalibrationError
    try:
        calibration = read_camera_info(path)
    except CalibrationError as exc:
        return Check('calibration', str(path), FAIL, str(exc).replace(f"'{path}': ", ''),
                     'write it again with weld calibrate camera')
    except (TypeError, ValueError) as exc:
        return Check('calibration', str(path), FAIL, f'a matrix holds a non-number: {exc}',
                     'write it again with weld calibrate camera')
    k, (width, height) = calibration.camera_matrix, calibration.image_size
    raw_d = np.asarray((data.get('distortion_coefficients') or {}).get('data', []), dtype=float)
    problems: list[str] = []
    warnings: list[str] = []
    if not (limits.min_image_px <= width <= limits.max_image_px
            and limits.min_image_px <= height <= limits.max_image_px):
        problems.append(f'image size {width}x{height} px is implausible '
                        f'({limits.min_image_px}..{limits.max_image_px} px per side)')
    if not np.all(np.isfinite(k)):
        problems.append('camera_matrix holds NaN or inf')
        return _calibration_check(str(path), problems, warnings, '', 'recalibrate the camera')
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if abs(fx / fy - 1.0) > limits.max_aspect_deviation:
        problems.append(f'fx {fx:.0f} and fy {fy:.0f} px differ by {abs(fx / fy - 1):.0%} '
                        '(pixels are square on industrial cameras)')
    if not (0 < cx < width and 0 < cy < height):
        problems.append(f'principal point ({cx:.0f}, {cy:.0f}) px lies outside the '
                        f'{width}x{height} image')
    elif max(abs(cx / width - 0.5), abs(cy / height - 0.5)) > limits.max_principal_offset:
        warnings.append(f'principal point ({cx:.0f}, {cy:.0f}) px is far from the image centre')
    if np.any(np.abs(k[[0, 1, 2, 2, 2], [1, 0, 0, 1, 2]] - [0, 0, 0, 0, 1]) > 1e-9 *
              max(fx, 1.0)) and abs(k[2, 2] - 1.0) > 1e-9:
        problems.append('camera_matrix last row is not [0, 0, 1]')
    elif abs(k[0, 1]) > 1e-3 * fx:
        warnings.append(f'camera_matrix has skew {k[0, 1]:.3g} px')
    fov_deg = math.degrees(2.0 * math.atan2(width / 2.0, fx))
    low, high = limits.fov_range_deg
    if not low <= fov_deg <= high:
        problems.append(f'fx {fx:.0f} px gives a {fov_deg:.1f} deg horizontal field of view '
                        f'({low:g}..{high:g} deg plausible): wrong units or image size?')
    if raw_d.size and not np.all(np.isfinite(raw_d)):
        problems.append(f'distortion holds NaN or inf: {raw_d.tolist()}')
    else:
        k1, k2, p1, p2, k3 = calibration.distortion
        corners = np.array([[0, 0], [width, 0], [0, height], [width, height]], dtype=float)
        r_max = float(np.max(np.hypot((corners[:, 0] - cx) / fx, (corners[:, 1] - cy) / fy)))
        r = np.linspace(0.0, r_max, 400)
        factor = 1.0 + k1 * r ** 2 + k2 * r ** 4 + k3 * r ** 6
        distorted = r * factor
        if np.any(factor <= 0) or np.any(np.diff(distorted) <= 0):
            problems.append(f'radial distortion (k1 {k1:.3g}, k2 {k2:.3g}, k3 {k3:.3g}) folds '
                            f'back inside the image (not monotonic up to r = {r_max:.2f})')
        if max(abs(p1), abs(p2)) > limits.max_tangential:
            warnings.append(f'tangential distortion p1 {p1:.3g}, p2 {p2:.3g} is large')
    summary = (f'{width}x{height} px, fx {fx:.0f} fy {fy:.0f} px, c ({cx:.0f}, {cy:.0f}), '
               f'FOV {fov_deg:.1f} deg, distortion finite')
    return _calibration_check(str(path), problems, warnings, summary,
                              'recalibrate the camera (weld calibrate camera) or use the '
                              "camera's own file")


def check_transform(path: str | Path, kind: str,
                    limits: CalibrationLimits = CalibrationLimits()) -> Check:
    """A mount transform YAML (hand_eye or hand_laser): frames, proper rotation, distance.

    Accepts the cell's format (``translation_mm`` with ``rotation_xyzw``
    and/or ``kuka_abc_deg``; optional ``parent``/``child``; optionally under
    ``hand_eye``) or a 4x4 ``matrix`` (mm). Fails on: a missing or
    unreadable file, missing or non-finite fields, a matrix that is not a
    rotation (orthonormal with det +1), a quaternion far from unit norm, a
    quaternion and ABC angles that disagree, wrong frames, or a device
    closer to or farther from the TCP than ``limits.mount_distance_mm``.
    """
    path = Path(path)
    data, failed = _read_mapping(path, kind)
    if failed:
        return failed
    if isinstance(data.get('hand_eye'), dict):
        data = data['hand_eye']
    problems: list[str] = []
    warnings: list[str] = []
    rotation = translation = None
    try:
        if 'matrix' in data:
            matrix = np.asarray(data['matrix'], dtype=float)
            if matrix.shape != (4, 4):
                raise ValueError(f'matrix is {matrix.shape}, expected 4x4')
            rotation, translation = matrix[:3, :3], matrix[:3, 3]
            if not np.allclose(matrix[3], [0, 0, 0, 1]):
                problems.append('matrix last row is not [0, 0, 0, 1]')
        else:
            translation = np.asarray(data['translation_mm'], dtype=float).reshape(3)
            if 'rotation_xyzw' in data or 'quaternion_xyzw' in data:
                q = np.asarray(data.get('rotation_xyzw', data.get('quaternion_xyzw')),
                               dtype=float).reshape(4)
                norm = float(np.linalg.norm(q))
                if not np.isfinite(norm) or abs(norm - 1.0) > limits.quaternion_norm_tolerance:
                    problems.append(f'rotation_xyzw {q.tolist()} is not a unit quaternion '
                                    f'(norm {norm:.4f})')
                if np.isfinite(norm) and norm > 1e-9:
                    rotation = quaternion_to_matrix(q / norm)
            if 'kuka_abc_deg' in data:
                abc = np.asarray(data['kuka_abc_deg'], dtype=float).reshape(3)
                if not np.all(np.isfinite(abc)):
                    raise ValueError(f'kuka_abc_deg {abc.tolist()} is not finite')
                from_abc = kuka_abc_to_matrix(*abc)
                if rotation is not None and not problems:
                    disagreement = rotation_angle_deg(rotation.T @ from_abc)
                    if disagreement > limits.abc_agreement_deg:
                        problems.append(f'rotation_xyzw and kuka_abc_deg disagree by '
                                        f'{disagreement:.2f} deg (the nodes use the quaternion)')
                rotation = from_abc if rotation is None else rotation
            if rotation is None and not problems:
                raise KeyError('rotation_xyzw or kuka_abc_deg')
    except KeyError as exc:
        problems.append(f'missing field {exc.args[0]} (need translation_mm with rotation_xyzw '
                        'or kuka_abc_deg, or a 4x4 matrix)')
    except (TypeError, ValueError) as exc:
        problems.append(f'invalid values: {exc}')
    if translation is not None and not np.all(np.isfinite(translation)):
        problems.append(f'translation {translation.tolist()} is not finite')
    elif translation is not None:
        distance = float(np.linalg.norm(translation))
        low, high = limits.mount_distance_mm
        if not low <= distance <= high:
            problems.append(f'the device is {distance:.1f} mm from the TCP ({low:g}..{high:g} mm '
                            'plausible for a torch-mounted device): metres instead of mm?')
    if rotation is not None and np.all(np.isfinite(rotation)):
        error = float(np.max(np.abs(rotation.T @ rotation - np.eye(3))))
        det = float(np.linalg.det(rotation))
        if error > limits.orthonormal_tolerance:
            problems.append(f'rotation is not orthonormal (|R^T R - I| up to {error:.3g})')
        elif det < 0:
            problems.append(f'rotation has det {det:.3f}: a reflection, not a rotation')
    elif rotation is not None:
        problems.append('rotation holds NaN or inf')
    parent, child = TRANSFORM_FRAMES.get(kind, (None, None))
    for key, want in (('parent', parent), ('child', child)):
        if want is not None and key in data and data[key] != want:
            problems.append(f'{key} is {data[key]!r}, expected {want!r} (the wrong file?)')
    summary = ''
    if not problems:
        from weld_core.frames import matrix_to_kuka_abc
        x, y, z = (float(v) for v in translation)
        a, b, c = matrix_to_kuka_abc(rotation)
        summary = (f'{parent or "?"} -> {child or "?"}: X {x:.1f} Y {y:.1f} Z {z:.1f} mm '
                   f'({np.linalg.norm(translation):.0f} mm from the TCP), '
                   f'A {a:.1f} B {b:.1f} C {c:.1f} deg, proper rotation')
    how = 'weld calibrate hand-eye' if kind == 'hand_eye' else 'the laser mount'
    return _calibration_check(str(path), problems, warnings, summary,
                              f'recalibrate ({how}) or restore the file from the cell\'s records')


# --- RSI configuration and link ----------------------------------------------------

def check_rsi_config(path: str | Path, bridge_port: int | None = None,
                     controller_port: int | None = None, mode: str = 'relative',
                     controller_what: str = 'the controller') -> Check:
    """An RSI_EthernetConfig.xml: parses, and its PORT is where the bridge listens.

    Args:
        path: The file the bridge reads (``rsi_bridge.rsi_config``).
        bridge_port: The bridge's ``port`` parameter (-1 or None: the file's PORT).
        controller_port: Where the controller sends (its own config's PORT, or
            ``sim_cell.pc_port``); None: the file's PORT (the same file is
            installed on the controller).
        mode: The bridge's ``correction_mode`` (for the HOLDON warnings).
        controller_what: How to name the controller side in messages.
    """
    from weld_rsi_bridge.cli import config_warnings
    from weld_rsi_bridge.protocol import load_rsi_config
    path = Path(path)
    if not path.is_file():
        return Check('rsi', str(path), FAIL, 'RSI_EthernetConfig.xml missing',
                     'set rsi_bridge.rsi_config to the file installed on the controller')
    try:
        config = load_rsi_config(path)
    except WeldError as exc:
        return Check('rsi', str(path), FAIL, str(exc).replace(f'{path}: ', ''),
                     'check it with weld rsi-config FILE')
    listen = config.port if bridge_port is None or bridge_port < 0 else bridge_port
    target = config.port if controller_port is None or controller_port <= 0 else controller_port
    hint = ('make rsi_bridge.port (-1: the file\'s PORT) and the controller\'s PORT the same')
    if listen == 0:
        return Check('rsi', str(path), FAIL,
                     f'rsi_bridge.port is 0 (any free port): {controller_what} sends to {target}',
                     hint)
    if listen != target:
        return Check('rsi', str(path), FAIL,
                     f'port mismatch: {controller_what} sends to {target}, rsi_bridge listens on '
                     f'{listen}', hint)
    warnings = config_warnings(config, mode)
    detail = (f'PORT {config.port}, SENTYPE {config.sentype}; rsi_bridge listens on {listen}, '
              f'{controller_what} sends to {target}')
    if warnings:
        return Check('rsi', str(path), WARN, detail + '; ' + '; '.join(warnings),
                     'see weld rsi-config FILE --mode ' + mode)
    return Check('rsi', str(path), OK, detail)


@dataclass(frozen=True)
class RsiSample:
    """One RobotState as received (the bridge's view of the link).

    Attributes:
        ipoc: Last IPOC received.
        robot_delay: The controller's late count (Delay D).
        late_replies: Replies known late or missed, total.
        malformed_packets: Malformed datagrams, total.
        foreign_packets: Datagrams from other addresses, total.
        connected: Robot packets arriving.
        rsi_active: RSI running.
        fault: Empty when healthy.
    """

    ipoc: int
    robot_delay: int
    late_replies: int
    malformed_packets: int
    foreign_packets: int
    connected: bool
    rsi_active: bool
    fault: str = ''


def check_rsi_link(samples: Sequence[RsiSample], window_s: float, cycle_ms: float = 4.0,
                   max_late_fraction: float = 0.01, port: int | None = None) -> Check:
    """Judge the RSI link from the RobotState samples of the measurement window.

    Fails when no state arrived, the robot is not connected, RSI is stopped
    or faulted, the IPOC does not advance, or more than ``max_late_fraction``
    of the cycles were answered late; a few late replies are a warning
    (RSI stops only after ``Timeout`` late cycles in a row).

    Args:
        samples: RobotState samples in arrival order.
        window_s: Length of the measurement, s.
        cycle_ms: RSI cycle (IPOC step), ms.
        max_late_fraction: Share of late cycles that fails the link.
        port: The bridge's UDP port, for the hint.
    """
    where = f'UDP port {port}' if port else 'the configured PORT'
    if not samples:
        return Check('rsi', 'RSI link', FAIL, f'no RobotState on /rsi/state in {window_s:.1f} s',
                     'is rsi_bridge running? (weld node list)')
    first, last = samples[0], samples[-1]
    if not last.connected:
        fault = f'; fault: {last.fault}' if last.fault else ''
        return Check('rsi', 'RSI link', FAIL, f'robot not connected (no <Rob> packets; last '
                     f'IPOC {last.ipoc}){fault}',
                     f'is the KRL program in RSI_ON / RSI_MOVECORR, and does the controller '
                     f'send to this PC on {where}? (IP_NUMBER, firewall)')
    if last.fault:
        return Check('rsi', 'RSI link', FAIL, f'fault: {last.fault}',
                     'clear it with /rsi/reset once the cause is fixed')
    if not last.rsi_active:
        return Check('rsi', 'RSI link', FAIL, 'RSI stopped (the bridge sent Stop)',
                     'call /rsi/reset, then restart RSI in the KRL program')
    if len(samples) < 2 or last.ipoc <= first.ipoc:
        return Check('rsi', 'RSI link', FAIL,
                     f'IPOC not advancing ({first.ipoc} -> {last.ipoc} in {len(samples)} states)',
                     'the controller stopped sending: check the KRL program and KSS messages')
    cycles = max(1.0, (last.ipoc - first.ipoc) / cycle_ms)
    late = last.late_replies - first.late_replies
    delay = last.robot_delay - first.robot_delay
    junk = (last.malformed_packets - first.malformed_packets,
            last.foreign_packets - first.foreign_packets)
    detail = (f'connected, IPOC {first.ipoc} -> {last.ipoc} ({cycles:.0f} cycles), '
              f'{late} late, robot Delay +{delay}')
    worst = max(late, delay)
    if worst > max_late_fraction * cycles:
        return Check('rsi', 'RSI link', FAIL, detail + f': late count growing '
                     f'({worst / cycles:.1%} of cycles)',
                     'the PC answers too slowly: an overloaded machine, another process on '
                     'the port, or a network problem; RSI stops after Timeout late in a row')
    if worst or any(junk):
        extra = f', {junk[0]} malformed, {junk[1]} foreign datagrams' if any(junk) else ''
        return Check('rsi', 'RSI link', WARN, detail + extra,
                     'a few late replies are tolerated; foreign datagrams mean another sender '
                     'on the port')
    return Check('rsi', 'RSI link', OK, detail)


def probe_rsi(host: str, port: int, config_path: str | Path, count: int = 5,
              timeout_s: float = 0.5, start_ipoc: int = 1000) -> Check:
    """Play the robot for ``count`` cycles and check the answers are well-formed ``<Sen>``.

    Sends ``<Rob>`` datagrams in the layout of the config's SEND section (a
    standing robot: zero pose, no motion) and expects, for each, a ``<Sen>``
    of the config's SENTYPE echoing its IPOC. The answers' corrections are
    read and discarded: nothing moves. Use it only when no bridge is in the
    ROS graph (a bridge with ``robot_ip`` empty locks onto its first sender).

    Args:
        host: Where the bridge runs (usually this PC, 127.0.0.1).
        port: Its UDP port.
        config_path: The RSI_EthernetConfig.xml of the link.
        count: Datagrams to send.
        timeout_s: Wait for each answer, s.
        start_ipoc: IPOC of the first datagram.
    """
    from weld_rsi_bridge.errors import MalformedDatagram
    from weld_rsi_bridge.protocol import load_rsi_config, parse_datagram, rob_format
    name = f'RSI probe {host}:{port}'
    try:
        config = load_rsi_config(config_path)
    except WeldError as exc:
        return Check('rsi', name, FAIL, f'cannot probe: {exc}', 'fix the RSI config first')
    rob = rob_format(config)
    answered, latencies_ms, errors = 0, [], []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(timeout_s)
        for i in range(count):
            ipoc = start_ipoc + 4 * i
            sent = time.monotonic()
            try:
                sock.sendto(rob.format(tuple(0 for _ in rob.keys), ipoc), (host, port))
                deadline = sent + timeout_s
                while True:
                    sock.settimeout(max(1e-3, deadline - time.monotonic()))
                    data, _address = sock.recvfrom(8192)
                    reply = parse_datagram(data, expect_root='Sen')
                    if reply.ipoc == ipoc:
                        break   # an answer to an earlier datagram: keep waiting
            except socket.timeout:
                errors.append(f'no answer to IPOC {ipoc} within {timeout_s * 1000:.0f} ms')
                continue
            except ConnectionRefusedError:
                errors.append('connection refused (nothing listens on the port)')
                break
            except MalformedDatagram as exc:
                errors.append(f'malformed answer: {exc}')
                continue
            except OSError as exc:
                errors.append(f'{exc.strerror or exc}')
                break
            if reply.type != config.sentype:
                errors.append(f'answer Type {reply.type!r}, config SENTYPE {config.sentype!r}')
                continue
            answered += 1
            latencies_ms.append((time.monotonic() - sent) * 1000.0)
    if answered == count:
        return Check('rsi', name, OK, f'{count}/{count} <Rob> answered with <Sen '
                     f'Type="{config.sentype}"> echoing the IPOC, slowest '
                     f'{max(latencies_ms):.1f} ms')
    first = errors[0] if errors else 'no answer'
    return Check('rsi', name, FAIL, f'{answered}/{count} answered: {first}',
                 f'is rsi_bridge running on {host} with port {port}? '
                 '(weld run rsi_bridge --ros-args -p rsi_config:=FILE)')


# --- which files a graph uses --------------------------------------------------------

@dataclass(frozen=True)
class CalibrationFile:
    """A calibration file a node of the graph reads.

    Attributes:
        kind: ``camera_info``, ``hand_eye``, ``hand_laser`` or ``rsi_config``.
        path: The file.
        node: The node reading it.
        parameter: The node's parameter naming it.
    """

    kind: str
    path: Path
    node: str
    parameter: str


def calibration_files(graph: GraphSpec, parameters: Mapping[str, Mapping[str, Any]]
                      ) -> list[CalibrationFile]:
    """The calibration files the graph's nodes read.

    A node's file parameter (live value, else the description's) names the
    file; unset, the node's default in the graph's config folder. An empty
    value means the node uses inline parameters instead (not listed). On a
    real cell the camera driver is outside the graph: when ``qr_localizer``
    runs without ``sim_cell`` (whose camera publishes the intrinsics),
    ``<config>/cell/camera_info.yaml`` (the file given to the driver) is
    checked too.
    """
    config = config_root(graph.source) if graph.source else Path.cwd()
    files: dict[tuple[str, Path, str], CalibrationFile] = {}
    executables = {n.executable for n in graph.nodes}
    for spec in graph.nodes:
        for parameter, kind in CALIBRATION_PARAMETERS.get(spec.executable, {}).items():
            value = parameters.get(spec.name, {}).get(parameter)
            if value == '':
                continue
            path = Path(value) if value is not None else config / DEFAULT_FILES[kind]
            if not path.is_absolute() and graph.source is not None:
                path = graph.source.resolve().parent / path
            key = (kind, path, spec.name if kind == 'rsi_config' else '')
            files.setdefault(key, CalibrationFile(kind, path, spec.name, parameter))
    if 'qr_localizer' in executables and 'sim_cell' not in executables:
        path = config / DEFAULT_FILES['camera_info']
        files.setdefault(('camera_info', path, ''),
                         CalibrationFile('camera_info', path, 'camera driver', 'camera_info_url'))
    return list(files.values())


def check_calibration_files(files: Sequence[CalibrationFile],
                            parameters: Mapping[str, Mapping[str, Any]], graph: GraphSpec,
                            limits: CalibrationLimits = CalibrationLimits(),
                            controller_config: str | Path | None = None) -> list[Check]:
    """Check every calibration file of the graph.

    RSI configs are checked against the bridge's ``port`` and the controller
    side: ``controller_config`` (a copy of the controller's own file) when
    given, else ``sim_cell``'s ``pc_port`` / config in a simulated graph,
    else the bridge's file itself (it is installed on the controller).
    """
    bridge = next((n for n in graph.nodes if n.executable == 'rsi_bridge'), None)
    robot = next((n for n in graph.nodes if n.executable == 'sim_cell'), None)
    bridge_params = parameters.get(bridge.name, {}) if bridge else {}
    robot_params = parameters.get(robot.name, {}) if robot else {}
    checks = []
    for item in files:
        if item.kind == 'camera_info':
            check = check_camera_info(item.path, limits)
        elif item.kind in TRANSFORM_FRAMES:
            check = check_transform(item.path, item.kind, limits)
        elif robot is not None and item.node == robot.name:
            check = _check_controller_config(item.path, robot.name, robot_params)
        else:
            controller_port, what = _controller_port(robot, robot_params, controller_config)
            check = check_rsi_config(item.path, _as_int(bridge_params.get('port')),
                                     controller_port,
                                     str(bridge_params.get('correction_mode') or 'relative'),
                                     what)
        checks.append(Check(check.category, short_path(item.path), check.status,
                            f'{item.node}.{item.parameter}: {check.detail}', check.hint))
    return checks


def _check_controller_config(path: Path, node: str, params: Mapping[str, Any]) -> Check:
    """The simulated controller's own RSI config: it parses; where it sends."""
    from weld_rsi_bridge.protocol import load_rsi_config
    try:
        config = load_rsi_config(path)
    except WeldError as exc:
        return Check('rsi', str(path), FAIL, str(exc).replace(f'{path}: ', ''),
                     'check it with weld rsi-config FILE')
    port = _as_int(params.get('pc_port')) or config.port
    return Check('rsi', str(path), OK, f'PORT {config.port}, SENTYPE {config.sentype}; '
                 f'{node} sends to {port}')


def short_path(path: Path) -> str:
    """A path as shown in the table: relative to the working folder when under it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _as_int(value: Any) -> int | None:
    return int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _controller_port(robot, robot_params: Mapping[str, Any],
                     controller_config: str | Path | None) -> tuple[int | None, str]:
    from weld_rsi_bridge.protocol import load_rsi_config
    if controller_config is not None:
        try:
            return load_rsi_config(controller_config).port, f'the controller ({controller_config})'
        except WeldError:
            return None, 'the controller (its config is unreadable)'
    if robot is None:
        return None, 'the controller'
    port = _as_int(robot_params.get('pc_port')) or 0
    if port <= 0 and robot_params.get('rsi_config'):
        try:
            port = load_rsi_config(robot_params['rsi_config']).port
        except WeldError:
            return None, f'{robot.name} (its rsi_config is unreadable)'
    return (port or None), robot.name

