"""Bag replay regression, the pure part: expected-output files, tolerant comparison, motion gates.

``bags/<name>/`` is a small rosbag2 MCAP recording made by the graph;
``bags/<name>.expected.yaml`` beside it says what the nodes must make of it::

    name: seam_scan
    kind: seam_scan               # which replay runs it (weld_bringup.replay)
    description: ...
    inputs:                       # what the replay sends besides the bag
      goal: {...}                 #   e.g. the ScanSeam goal
      parameters: {...}           #   node parameters of the replayed node
    tolerances:                   # flattened key (fnmatch pattern) -> absolute tolerance
      'features.*.value': 0.05
    expected: {...}               # the node's outputs when last accepted (`weld regress update`)
    recorded: {...}               # what the live graph returned while recording (reference)

:func:`compare` flattens ``expected`` and the replay's output to dotted keys
(``features.thickness_mm.value``, ``joints.0.position_mm.1``) and checks each
number within the tolerance of the most specific matching pattern (exact
when none matches); strings, booleans and list lengths must be equal, and a
key on one side only is a difference. So a change in a node shows up as a
named failure, and ``git diff`` of an updated file shows what moved. Keys
named ``message`` (the nodes' human-readable answers) are kept in the files
but not compared.

Also here: :func:`motion_segments`, which splits a recorded TCP pose stream
into the robot's moves (the replayed robot plays one per MoveLinear goal).

Pure module: no rclpy, no messages.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from weld_core.errors import WeldError
from weld_core.files import write_text_atomic

REPO_ROOT = Path(__file__).resolve().parents[1]
#: The committed recordings and their expected outputs.
BAGS_DIR = REPO_ROOT / 'bags'
#: The bags in the order they are recorded and checked.
BAG_NAMES = ('seam_scan', 'localization', 'short_job')
#: Kinds of replay (``kind`` of an expected file).
KINDS = ('seam_scan', 'localization', 'job')
EXPECTED_SUFFIX = '.expected.yaml'
#: Decimals kept in the readable files (0.1 um, 1e-4 deg: far below every tolerance).
DECIMALS = 4


class RegressError(WeldError):
    """A regression bag or its expected file is missing, malformed, or cannot be replayed."""


# --- expected files ---------------------------------------------------------------------------

def expected_path(name: str, bags_dir: Path = BAGS_DIR) -> Path:
    """``bags/<name>.expected.yaml``."""
    return Path(bags_dir) / f'{name}{EXPECTED_SUFFIX}'


def bag_path(name: str, bags_dir: Path = BAGS_DIR) -> Path:
    """``bags/<name>/`` (the rosbag2 folder)."""
    return Path(bags_dir) / name


def load_expected(path: Path | str) -> dict:
    """Read and check an expected-output file.

    Raises:
        RegressError: Missing file, bad YAML, or a missing/unknown section.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise RegressError(f'{path}: no expected-output file (record it: weld regress record)'
                           ) from None
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as error:
        raise RegressError(f'{path}: cannot read ({error})') from None
    if not isinstance(data, dict):
        raise RegressError(f'{path}: not a mapping')
    if data.get('kind') not in KINDS:
        raise RegressError(f'{path}: kind {data.get("kind")!r} is not one of {", ".join(KINDS)}')
    for key in ('inputs', 'tolerances', 'expected'):
        if not isinstance(data.get(key), dict):
            raise RegressError(f'{path}: section {key!r} missing or not a mapping')
    for pattern, tolerance in data['tolerances'].items():
        if not isinstance(tolerance, (int, float)) or isinstance(tolerance, bool) \
                or not tolerance >= 0:
            raise RegressError(f'{path}: tolerance {pattern!r}: {tolerance!r} is not a number >= 0')
    return data


def rounded(value: Any, decimals: int = DECIMALS) -> Any:
    """``value`` with every float rounded (NaN/inf -> None) and tuples/arrays as lists."""
    if isinstance(value, Mapping):
        return {str(k): rounded(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [rounded(v, decimals) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            return None
        value = round(value, decimals)
        return 0.0 if value == 0 else value   # no "-0.0" churn in diffs
    return value


def write_expected(path: Path | str, data: Mapping[str, Any]) -> None:
    """Write an expected-output file atomically, keys in a stable order for readable diffs."""
    order = ('name', 'kind', 'description', 'bag', 'inputs', 'tolerances', 'expected',
             'recorded')
    ordered = {key: data[key] for key in order if key in data}
    ordered.update({k: v for k, v in data.items() if k not in ordered})
    text = ('# Expected outputs of a replay of the bag beside this file (weld_bringup/regress.py).\n'
            '# Regenerate: weld regress record --only NAME; accept a change: weld regress update.\n'
            + yaml.safe_dump(rounded(ordered), sort_keys=False, default_flow_style=None,
                             width=100))
    write_text_atomic(Path(path), text)


# --- comparison -------------------------------------------------------------------------------

def flatten(value: Any, prefix: str = '') -> dict[str, Any]:
    """Dotted keys of nested mappings and lists: ``{'a': [1, {'b': 2}]}`` -> ``a.0``, ``a.1.b``.

    A list also yields ``<key>.#`` with its length, so a lost element is one
    clear difference.
    """
    out: dict[str, Any] = {}
    if isinstance(value, Mapping):
        for key, item in value.items():
            out.update(flatten(item, f'{prefix}{key}.'))
    elif isinstance(value, (list, tuple)):
        out[f'{prefix}#'] = len(value)
        for index, item in enumerate(value):
            out.update(flatten(item, f'{prefix}{index}.'))
    else:
        out[prefix[:-1]] = value
    return out


@dataclass(frozen=True)
class Difference:
    """One output outside its tolerance.

    Attributes:
        key: Dotted key of the value (``features.thickness_mm.value``).
        expected: The expected value (None: missing there).
        actual: The replay's value (None: missing there).
        tolerance: The absolute tolerance applied (None: exact).
        why: What is wrong, in words.
    """

    key: str
    expected: Any
    actual: Any
    tolerance: float | None
    why: str

    def describe(self) -> str:
        """One line for the test output and the CLI."""
        return f'{self.key}: {self.why}'


@dataclass(frozen=True)
class Comparison:
    """Result of comparing a replay with its expected outputs.

    Attributes:
        name: The bag's name.
        differences: Everything out of tolerance (empty: the replay passes).
        checked: Number of values compared.
    """

    name: str
    differences: tuple[Difference, ...]
    checked: int

    @property
    def ok(self) -> bool:
        """No difference beyond tolerance."""
        return not self.differences

    def report(self) -> str:
        """Several lines: PASS/FAIL and every difference."""
        head = (f'{self.name}: {"PASS" if self.ok else "FAIL"} '
                f'({self.checked} values, {len(self.differences)} out of tolerance)')
        return '\n'.join([head] + [f'  {d.describe()}' for d in self.differences])


def tolerance_for(key: str, tolerances: Mapping[str, float]) -> float | None:
    """The tolerance of the most specific pattern matching ``key`` (fewest wildcards, longest)."""
    matches = [(pattern.count('*') + pattern.count('?'), -len(pattern), float(tol))
               for pattern, tol in tolerances.items() if fnmatch.fnmatchcase(key, pattern)]
    return min(matches)[2] if matches else None


#: Last key parts kept in the files for people but not compared.
IGNORED_KEYS = ('message',)


def _ignored(key: str) -> bool:
    return key.rsplit('.', 1)[-1] in IGNORED_KEYS


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def compare(name: str, expected: Mapping[str, Any], actual: Mapping[str, Any],
            tolerances: Mapping[str, float]) -> Comparison:
    """Compare a replay's outputs with the expected ones.

    Args:
        name: The bag's name (for the report).
        expected: The ``expected`` section of the expected file.
        actual: The replay's outputs (same structure).
        tolerances: Dotted-key patterns -> absolute tolerance (units of the value).

    Returns:
        Every difference beyond tolerance.
    """
    want = {k: v for k, v in flatten(rounded(expected)).items() if not _ignored(k)}
    got = {k: v for k, v in flatten(rounded(actual)).items() if not _ignored(k)}
    differences = []
    for key in sorted(set(want) | set(got)):
        if key not in got:
            differences.append(Difference(key, want[key], None, None, 'missing in the replay'))
            continue
        if key not in want:
            differences.append(Difference(key, None, got[key], None,
                                          'not in the expected file (new output?)'))
            continue
        a, b = want[key], got[key]
        tolerance = tolerance_for(key, tolerances)
        if key.endswith('#'):
            tolerance = None     # list lengths are exact
        if _is_number(a) and _is_number(b):
            limit = 1e-9 if tolerance is None else tolerance
            if abs(b - a) > limit + 1e-12:
                differences.append(Difference(
                    key, a, b, tolerance,
                    f'{b} vs expected {a} (off by {b - a:+.4g}; '
                    + ('exact' if tolerance is None else f'tolerance {tolerance:g}') + ')'))
        elif a != b:
            differences.append(Difference(key, a, b, tolerance, f'{b!r} vs expected {a!r}'))
    return Comparison(name, tuple(differences), len(set(want) | set(got)))


# --- motion segments of a recorded TCP stream -------------------------------------------------

@dataclass(frozen=True)
class MotionSegment:
    """One move of the recorded robot.

    Attributes:
        start_s: Stamp of the last pose at rest before the move, s.
        end_s: Stamp of the first pose at rest after it, s.
        end_position_mm: Where the TCP came to rest, base, mm.
        end_quat_xyzw: Its orientation at rest.
    """

    start_s: float
    end_s: float
    end_position_mm: tuple[float, float, float]
    end_quat_xyzw: tuple[float, float, float, float]


def motion_segments(stamps_s: Sequence[float], positions_mm: np.ndarray,
                    quats_xyzw: np.ndarray, rest_speed_mm_s: float = 0.5,
                    rest_rate_deg_s: float = 0.5, min_rest_s: float = 0.0,
                    corner_deg: float = 45.0) -> list[MotionSegment]:
    """Split a recorded TCP pose stream into moves.

    The TCP moves between two samples when it translates faster than
    ``rest_speed_mm_s`` or turns faster than ``rest_rate_deg_s``. A move ends
    where the TCP rests (moves closer than ``min_rest_s`` at rest are
    joined) or where its travel turns back (a scan's forward and back legs
    may meet without a sampled rest), or where its direction turns by more
    than ``corner_deg`` from one sample to the next (linear moves keep their
    direction; a move that begins in the cycle the last one ended shows no
    rest, only the corner). Weaving moves are therefore not segmentable;
    the replayed moves are scans and positioning moves. A single sample at
    rest splits: a node's next goal follows within a few cycles.

    Args:
        stamps_s: Pose stamps, s, increasing.
        positions_mm: (N, 3) TCP positions, base, mm.
        quats_xyzw: (N, 4) TCP orientations.
        rest_speed_mm_s: Translation speed below which the TCP is at rest, mm/s.
        rest_rate_deg_s: Rotation rate below which it is at rest, deg/s.
        min_rest_s: Shortest rest that separates two moves, s.

    Returns:
        The moves in time order.

    Raises:
        RegressError: Shapes disagree or stamps do not increase.
    """
    t = np.asarray(stamps_s, dtype=float)
    p = np.asarray(positions_mm, dtype=float).reshape(-1, 3)
    q = np.asarray(quats_xyzw, dtype=float).reshape(-1, 4)
    if not (len(t) == len(p) == len(q)):
        raise RegressError('motion_segments: stamps, positions and orientations differ in length')
    if len(t) < 2:
        return []
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise RegressError('motion_segments: pose stamps do not increase')
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    dots = np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0.0, 1.0)
    rate = np.degrees(2.0 * np.arccos(dots)) / dt
    moving = (speed > rest_speed_mm_s) | (rate > rest_rate_deg_s)
    steps = np.diff(p, axis=0)
    runs: list[list[int]] = []     # [first moving interval, last moving interval]
    for i in np.flatnonzero(moving):
        if runs and i == runs[-1][1] + 1 and _corner(steps[i - 1], steps[i], corner_deg):
            runs.append([int(i), int(i)])     # the next move began without a sampled rest
        elif runs and t[i] - t[runs[-1][1] + 1] <= min_rest_s:
            runs[-1][1] = int(i)
        else:
            runs.append([int(i), int(i)])
    return [MotionSegment(float(t[a]), float(t[b + 1]), tuple(float(v) for v in p[b + 1]),
                          tuple(float(v) for v in q[b + 1])) for a, b in runs]


def _corner(step_a: np.ndarray, step_b: np.ndarray, corner_deg: float) -> bool:
    norm = float(np.linalg.norm(step_a) * np.linalg.norm(step_b))
    if norm <= 0.0:
        return False
    return float(np.dot(step_a, step_b)) / norm < math.cos(math.radians(corner_deg))


def pose_distance(position_a_mm: Sequence[float], quat_a: Sequence[float],
                  position_b_mm: Sequence[float], quat_b: Sequence[float]) -> tuple[float, float]:
    """(translation mm, rotation deg) between two poses."""
    d = float(np.linalg.norm(np.subtract(position_a_mm, position_b_mm)))
    dot = min(1.0, abs(float(np.dot(np.asarray(quat_a, float) / np.linalg.norm(quat_a),
                                    np.asarray(quat_b, float) / np.linalg.norm(quat_b)))))
    return d, math.degrees(2.0 * math.acos(dot))
