"""The simulated scene: V-groove joints with a true pose, true geometry and a QR code each.

Frames (all mm; docs/ARCHITECTURE.md, "Groove model and the seam frame"):

* ``seam_pose`` is the true seam frame {S} of a joint in the robot base {B}:
  origin at the root middle on the back surface at the joint start, Y along the
  seam, Z up out of the plates, X across toward the second (right) plate. The
  cross-section is :class:`weld_core.groove.VGroove`; the plates rest on a flat
  backing plate of the same footprint below z = 0.
* The QR frame {W} (``joint_<n>``): origin at the code's first corner W1, Y
  along the weld axis, Z out of the top surface, corners W1 (0, 0), W2 (0, m),
  W3 (m, m), W4 (m, 0) with m the edge length (the paper's Eq. 2.3).

Where the ideal marker sits (the convention the "human" follows, then misses by
the placement error): flat on the top surface of the second plate (+x of the
seam), axes parallel to {S}, its W1 corner ``qr_edge_gap_mm`` (default 3 mm)
outside the groove's top edge and centred along the joint
(``y = (length - m) / 2``). The code therefore lies beside the seam on +X of
{W}, and stepping from W1 in -X of {W} (the paper's Algorithm 1, -5 mm per
touch) crosses the top edge within one step and drops into the groove.

The placement error: the true {W} is the ideal one rotated about its Z axis by
an angle in ``[-max_angle_deg, max_angle_deg]`` and shifted in the plate plane
by up to ``max_offset_mm`` (uniform direction and radius), drawn from the scene
seed unless the scene file gives the error of a joint explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from weld_core.errors import ConfigError, GeometryError
from weld_core.frames import Pose, homogeneous, rotation_z
from weld_core.groove import VGroove
from weld_core.marker_payload import MarkerPayloadError, format_joint_payload
from weld_localization.calibration_views import CheckerboardTarget, target_from_dict
from weld_core.yaml_io import read_yaml
from weld_sim.errors import SceneError

# Ranges of the issue (groove) and of a KR3 R540-sized cell.
GROOVE_RANGES = {
    'thickness_mm': (8.0, 20.0),
    'groove_angle_deg': (60.0, 120.0),
    'root_gap_mm': (0.0, 3.0),
    'root_face_mm': (0.5, 3.0),
    'length_mm': (100.0, 500.0),
    'root_gap_end_mm': (0.0, 3.0),
    'misalignment_mm': (-1.0, 1.0),
}
TILT_LIMIT_DEG = 10.0          # |B|, |C| of a joint in base: the plates lie roughly flat
REACH_MM = 541.0               # KR3 R540 maximum reach (paper: 54.1 cm)
QR_EDGE_RANGE_MM = (20.0, 120.0)
PAPER_QR_EDGE_MM = 60.1


@dataclass(frozen=True)
class QrPlacementError:
    """How far the human's marker is off the ideal placement.

    Attributes:
        offset_x_mm: Shift along X of the ideal {W} (across the seam), mm.
        offset_y_mm: Shift along Y of the ideal {W} (along the seam), mm.
        angle_deg: Rotation about Z of the ideal {W}, degrees.
    """

    offset_x_mm: float = 0.0
    offset_y_mm: float = 0.0
    angle_deg: float = 0.0


@dataclass(frozen=True)
class Joint:
    """One single-sided V-groove butt joint of the scene (ground truth).

    Attributes:
        sequence: Place in the welding sequence (the QR payload), 1-based.
        name: Joint name (frames ``joint_<sequence>`` and ``seam_<sequence>``).
        groove: True groove geometry in the seam frame.
        seam_pose: True seam frame {S} in base, mm.
        plate_width_mm: Width of each plate from the seam middle, mm.
        backing_thickness_mm: Thickness of the backing plate below z = 0 of {S}, mm.
        qr_edge_mm: Edge length of the QR symbol (without quiet zone), mm.
        qr_edge_gap_mm: Ideal distance of W1 from the groove's top edge, mm.
        qr_error: The human's placement error.
        qr_payload: Text encoded in the code.
    """

    sequence: int
    name: str
    groove: VGroove
    seam_pose: Pose
    plate_width_mm: float = 80.0
    backing_thickness_mm: float = 6.0
    qr_edge_mm: float = PAPER_QR_EDGE_MM
    qr_edge_gap_mm: float = 3.0
    qr_error: QrPlacementError = field(default_factory=QrPlacementError)
    qr_payload: str = ''

    # --- marker ---------------------------------------------------------------

    def ideal_qr_in_seam(self) -> Pose:
        """Ideal marker frame {W} in the seam frame {S} (no human error), mm."""
        y_mm = (self.groove.length_mm - self.qr_edge_mm) / 2.0
        local = self.groove.at(y_mm)
        top_mm = local.thickness_mm + local.misalignment_mm
        x_mm = float(local.wall_x_mm(top_mm, +1)) + self.qr_edge_gap_mm
        return Pose(np.array([x_mm, y_mm, top_mm]))

    def qr_in_seam(self) -> Pose:
        """True marker frame {W} in {S}: the ideal one moved by the placement error, mm."""
        ideal = self.ideal_qr_in_seam().to_matrix()
        err = homogeneous(rotation_z(self.qr_error.angle_deg),
                          [self.qr_error.offset_x_mm, self.qr_error.offset_y_mm, 0.0])
        return Pose.from_matrix(ideal @ err)

    def qr_pose(self) -> Pose:
        """True marker frame {W} in base, mm (bHw, what localisation should find)."""
        return self.seam_pose @ self.qr_in_seam()

    def qr_corners_base_mm(self) -> np.ndarray:
        """True corners W1..W4 of the QR symbol in base, (4, 3) mm."""
        m = self.qr_edge_mm
        corners_w = np.array([[0.0, 0.0, 0.0], [0.0, m, 0.0], [m, m, 0.0], [m, 0.0, 0.0]])
        return self.qr_pose().transform_points(corners_w)

    # --- seam -------------------------------------------------------------------

    def seam_line_base_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and end of the seam line (root middle on the back surface) in base, mm."""
        ends = np.array([[0.0, 0.0, 0.0], [0.0, self.groove.length_mm, 0.0]])
        points = self.seam_pose.transform_points(ends)
        return points[0], points[1]

    def root_line_base_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and end of the root-face top line (where a root pass aims) in base, mm."""
        ends = np.array([[0.0, 0.0, self.groove.root_face_mm],
                         [0.0, self.groove.length_mm, self.groove.root_face_mm]])
        points = self.seam_pose.transform_points(ends)
        return points[0], points[1]

    def footprint_base_xy_mm(self) -> np.ndarray:
        """Corners of the joint's footprint (both plates) projected on base XY, (4, 2) mm."""
        w, length = self.plate_width_mm, self.groove.length_mm
        corners = np.array([[-w, 0.0, 0.0], [w, 0.0, 0.0], [w, length, 0.0], [-w, length, 0.0]])
        return self.seam_pose.transform_points(corners)[:, :2]

    def lowest_z_mm(self) -> float:
        """Base z of the lowest corner of the backing's bottom, mm (the table is below)."""
        w, length, bt = self.plate_width_mm, self.groove.length_mm, self.backing_thickness_mm
        corners = np.array([[x, y, -bt] for x in (-w, w) for y in (0.0, length)])
        return float(self.seam_pose.transform_points(corners)[:, 2].min())

    def bounds_in_seam_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box of the solid in {S}: (min xyz, max xyz), mm (room for a cap above)."""
        top = self.groove.thickness_mm + max(self.groove.misalignment_mm, 0.0)
        return (np.array([-self.plate_width_mm, 0.0, -self.backing_thickness_mm]),
                np.array([self.plate_width_mm, self.groove.length_mm, top + 6.0]))


@dataclass(frozen=True)
class Scene:
    """A simulated cell's workpieces (ground truth) and the seed of its noise.

    Attributes:
        name: Scene name.
        seed: Seed of the QR placement errors (when not given) and of sensor noise.
        joints: The joints, in file order.
        table_z_mm: Height of the table top in base (the backing rests on it), mm.
        calibration_target: A checkerboard lying in the cell for commissioning's
            camera and hand-eye calibration (None: none).
    """

    name: str
    seed: int
    joints: tuple[Joint, ...]
    table_z_mm: float
    calibration_target: CheckerboardTarget | None = None

    def joint(self, sequence: int) -> Joint:
        """The joint with a sequence number.

        Raises:
            SceneError: No such joint.
        """
        for joint in self.joints:
            if joint.sequence == sequence:
                return joint
        raise SceneError(f'scene {self.name!r} has no joint with sequence {sequence}')

    def ground_truth(self) -> dict[str, Any]:
        """Scene truth as plain data (JSON-ready), mm and degrees: poses, seams, grooves, QRs."""
        joints = []
        for joint in self.joints:
            g = joint.groove
            start, end = joint.seam_line_base_mm()
            joints.append({
                'sequence': joint.sequence,
                'name': joint.name,
                'seam_frame': f'seam_{joint.sequence}',
                'seam_pose_kuka': list(joint.seam_pose.to_kuka()),
                'seam_pose_position_mm': joint.seam_pose.position_mm.tolist(),
                'seam_pose_quaternion_xyzw': joint.seam_pose.quaternion_xyzw.tolist(),
                'seam_start_mm': start.tolist(),
                'seam_end_mm': end.tolist(),
                'groove': {
                    'thickness_mm': g.thickness_mm, 'groove_angle_deg': g.groove_angle_deg,
                    'root_gap_mm': g.root_gap_mm, 'root_face_mm': g.root_face_mm,
                    'length_mm': g.length_mm, 'root_gap_end_mm': g.root_gap_end_mm,
                    'misalignment_mm': g.misalignment_mm, 'bevel_height_mm': g.bevel_height_mm,
                    'area_mm2': g.area_mm2(),
                },
                'plate_width_mm': joint.plate_width_mm,
                'backing_thickness_mm': joint.backing_thickness_mm,
                'qr': {
                    'payload': joint.qr_payload,
                    'edge_mm': joint.qr_edge_mm,
                    'pose_kuka': list(joint.qr_pose().to_kuka()),
                    'pose_position_mm': joint.qr_pose().position_mm.tolist(),
                    'pose_quaternion_xyzw': joint.qr_pose().quaternion_xyzw.tolist(),
                    'corners_mm': joint.qr_corners_base_mm().tolist(),
                    'placement_error': {'offset_x_mm': joint.qr_error.offset_x_mm,
                                        'offset_y_mm': joint.qr_error.offset_y_mm,
                                        'angle_deg': joint.qr_error.angle_deg},
                },
            })
        truth = {'scene': self.name, 'seed': self.seed, 'table_z_mm': self.table_z_mm,
                 'joints': joints}
        target = self.calibration_target
        if target is not None:
            truth['calibration_target'] = {
                'columns': target.columns, 'rows': target.rows, 'square_mm': target.square_mm,
                'pose_kuka': list(target.pose_in_base.to_kuka())}
        return truth


# --- validation helpers --------------------------------------------------------------

def _number(data: dict, key: str, path: str, default: float | None = None,
            low: float | None = None, high: float | None = None) -> float:
    if key not in data or data[key] is None:
        if default is None:
            raise SceneError(f'{path}.{key}: missing (required)')
        return float(default)
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f'{path}.{key}={value!r}: must be a number')
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(f'{path}.{key}={value!r}: must be finite')
    if (low is not None and value < low) or (high is not None and value > high):
        raise SceneError(f'{path}.{key}={value!r}: out of range [{low}, {high}]')
    return value


def _mapping(data: Any, path: str, allowed: set[str]) -> dict:
    if not isinstance(data, dict):
        raise SceneError(f'{path}: must be a mapping, got {type(data).__name__}')
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise SceneError(f'{path}: unknown field(s) {unknown} (allowed: {sorted(allowed)})')
    return data


def _obb_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals in the plane."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


def draw_qr_error(rng: np.random.Generator, max_offset_mm: float,
                  max_angle_deg: float) -> QrPlacementError:
    """A random human placement error (uniform direction, radius and angle).

    Args:
        rng: Random generator.
        max_offset_mm: Largest in-plane shift, mm.
        max_angle_deg: Largest rotation about the plate normal, degrees.
    """
    direction = rng.uniform(0.0, 2.0 * math.pi)
    radius = rng.uniform(0.0, max_offset_mm)
    return QrPlacementError(offset_x_mm=float(radius * math.cos(direction)),
                            offset_y_mm=float(radius * math.sin(direction)),
                            angle_deg=float(rng.uniform(-max_angle_deg, max_angle_deg)))


def validate_scene(scene: Scene, reach_mm: float = REACH_MM) -> None:
    """Check a scene's joints against the cell: tilt, reach, plate room, overlaps.

    Args:
        scene: Scene to check.
        reach_mm: Robot reach from the base origin, mm.

    Raises:
        SceneError: The first problem found, naming the joint and field.
    """
    seqs = [j.sequence for j in scene.joints]
    if len(set(seqs)) != len(seqs):
        raise SceneError(f'joints: duplicate sequence numbers {seqs}')
    for index, joint in enumerate(scene.joints):
        path = f'joints[{index}]'
        _, b_deg, c_deg = joint.seam_pose.to_kuka()[3:]
        if abs(b_deg) > TILT_LIMIT_DEG + 1e-9 or abs(c_deg) > TILT_LIMIT_DEG + 1e-9:
            raise SceneError(f'{path}.pose: tilt B={b_deg:.2f}, C={c_deg:.2f} deg exceeds '
                             f'+/-{TILT_LIMIT_DEG} deg')
        for end in joint.seam_line_base_mm():
            if np.linalg.norm(end) > reach_mm:
                raise SceneError(f'{path}.pose: seam end {np.round(end, 1).tolist()} is '
                                 f'{np.linalg.norm(end):.0f} mm from the base, beyond the '
                                 f'reach {reach_mm:.0f} mm')
        need = (float(joint.groove.wall_x_mm(joint.groove.thickness_mm + 1.0, +1))
                + joint.qr_edge_gap_mm + joint.qr_edge_mm + 2.0)
        if joint.plate_width_mm < need:
            raise SceneError(f'{path}.plate_width_mm={joint.plate_width_mm}: too narrow for '
                             f'the groove and the QR code, need >= {need:.1f} mm')
    for i, a in enumerate(scene.joints):
        for j in range(i + 1, len(scene.joints)):
            b = scene.joints[j]
            if _obb_overlap(a.footprint_base_xy_mm(), b.footprint_base_xy_mm()):
                raise SceneError(f'joints[{i}] ({a.name}) and joints[{j}] ({b.name}) overlap '
                                 f'(their plates share floor area)')


# --- loading ----------------------------------------------------------------------------

_TOP_KEYS = {'scene', 'joints', 'calibration_target'}
_SCENE_KEYS = {'name', 'seed', 'qr_max_offset_mm', 'qr_max_angle_deg', 'table_z_mm',
               'reach_mm'}
_JOINT_KEYS = {'sequence', 'name', 'pose', 'groove', 'plate_width_mm', 'backing_thickness_mm',
               'qr'}
_POSE_KEYS = {'x_mm', 'y_mm', 'z_mm', 'a_deg', 'b_deg', 'c_deg'}
_QR_KEYS = {'edge_mm', 'edge_gap_mm', 'offset_x_mm', 'offset_y_mm', 'angle_deg'}


def scene_from_dict(data: Any, seed: int | None = None, source: str = '<dict>') -> Scene:
    """Build and validate a scene from its YAML structure (see config/scenes/*.yaml).

    Args:
        data: Parsed YAML.
        seed: Overrides ``scene.seed`` when given.
        source: Where the data came from, for messages.

    Raises:
        SceneError: A field is missing, of the wrong type or out of range, or the
            joints overlap; the message names the field.
    """
    data = _mapping(data, source, _TOP_KEYS)
    header = _mapping(data.get('scene') or {}, 'scene', _SCENE_KEYS)
    name = str(header.get('name', Path(source).stem))
    file_seed = header.get('seed', 0)
    if isinstance(file_seed, bool) or not isinstance(file_seed, int) or file_seed < 0:
        raise SceneError(f'scene.seed={file_seed!r}: must be a non-negative integer')
    seed = file_seed if seed is None else int(seed)
    max_offset = _number(header, 'qr_max_offset_mm', 'scene', 3.0, 0.0, 10.0)
    max_angle = _number(header, 'qr_max_angle_deg', 'scene', 3.0, 0.0, 10.0)
    reach = _number(header, 'reach_mm', 'scene', REACH_MM, 100.0, 3000.0)
    raw_joints = data.get('joints')
    if not isinstance(raw_joints, list) or not raw_joints:
        raise SceneError('joints: must be a non-empty list')
    rng = np.random.default_rng(seed)
    joints = []
    for index, raw in enumerate(raw_joints):
        path = f'joints[{index}]'
        raw = _mapping(raw, path, _JOINT_KEYS)
        sequence = raw.get('sequence', index + 1)
        if isinstance(sequence, bool) or not isinstance(sequence, int) or sequence < 1:
            raise SceneError(f'{path}.sequence={sequence!r}: must be a positive integer')
        jname = raw.get('name', f'joint_{sequence}')
        pose = _mapping(raw.get('pose'), f'{path}.pose', _POSE_KEYS)
        values = [_number(pose, k, f'{path}.pose', None if k.endswith('_mm') else 0.0,
                          -3000.0 if k.endswith('_mm') else -180.0,
                          3000.0 if k.endswith('_mm') else 180.0)
                  for k in ('x_mm', 'y_mm', 'z_mm', 'a_deg', 'b_deg', 'c_deg')]
        groove_raw = _mapping(raw.get('groove'), f'{path}.groove', set(GROOVE_RANGES))
        gvals = {}
        for key, (low, high) in GROOVE_RANGES.items():
            if key == 'root_gap_end_mm' and groove_raw.get(key) is None:
                gvals[key] = None
                continue
            default = {'length_mm': 300.0, 'misalignment_mm': 0.0}.get(key)
            gvals[key] = _number(groove_raw, key, f'{path}.groove', default, low, high)
        if gvals['root_face_mm'] >= gvals['thickness_mm']:
            raise SceneError(f'{path}.groove.root_face_mm={gvals["root_face_mm"]}: must be '
                             f'below thickness_mm={gvals["thickness_mm"]}')
        try:
            groove = VGroove(**gvals)
        except GeometryError as exc:
            raise SceneError(f'{path}.groove: {exc}') from exc
        qr_raw = _mapping(raw.get('qr') or {}, f'{path}.qr', _QR_KEYS)
        drawn = draw_qr_error(rng, max_offset, max_angle)   # drawn always: keeps the stream stable
        qr_error = QrPlacementError(
            offset_x_mm=_number(qr_raw, 'offset_x_mm', f'{path}.qr', drawn.offset_x_mm, -10, 10),
            offset_y_mm=_number(qr_raw, 'offset_y_mm', f'{path}.qr', drawn.offset_y_mm, -10, 10),
            angle_deg=_number(qr_raw, 'angle_deg', f'{path}.qr', drawn.angle_deg, -10, 10))
        try:
            payload = format_joint_payload(sequence, jname)
        except MarkerPayloadError as exc:
            raise SceneError(f'{path}.name: {exc}') from exc
        joints.append(Joint(
            sequence=sequence, name=str(jname), groove=groove,
            seam_pose=Pose.from_kuka(*values),
            plate_width_mm=_number(raw, 'plate_width_mm', path, 80.0, 20.0, 400.0),
            backing_thickness_mm=_number(raw, 'backing_thickness_mm', path, 6.0, 0.5, 50.0),
            qr_edge_mm=_number(qr_raw, 'edge_mm', f'{path}.qr', PAPER_QR_EDGE_MM,
                               *QR_EDGE_RANGE_MM),
            qr_edge_gap_mm=_number(qr_raw, 'edge_gap_mm', f'{path}.qr', 3.0, 0.0, 20.0),
            qr_error=qr_error, qr_payload=payload))
    lowest = min(j.lowest_z_mm() for j in joints)
    table = _number(header, 'table_z_mm', 'scene', lowest - 5.0, -3000.0, 3000.0)
    if table > lowest + 1e-9:
        raise SceneError(f'scene.table_z_mm={table}: above the lowest backing corner '
                         f'z = {lowest:.1f} mm')
    target = None
    if data.get('calibration_target') is not None:
        try:
            target = target_from_dict(data['calibration_target'], 'calibration_target')
        except ConfigError as exc:
            raise SceneError(str(exc)) from None
    scene = Scene(name=name, seed=seed, joints=tuple(joints), table_z_mm=table,
                  calibration_target=target)
    validate_scene(scene, reach)
    return scene


def load_scene(path: str | Path, seed: int | None = None) -> Scene:
    """Load and validate a scene YAML file.

    Args:
        path: Scene file.
        seed: Overrides the file's seed when given (and >= 0).

    Raises:
        SceneError: The file is missing or unreadable, is not YAML, or a field
            is invalid (the message names the file and the field).
    """
    path = Path(path)
    data = read_yaml(path, SceneError, f'scene file {path}')
    if data is None:
        raise SceneError(f'scene file {path} is empty')
    try:
        return scene_from_dict(data, None if seed is None or seed < 0 else seed, str(path))
    except SceneError as exc:
        raise SceneError(f'{path}: {exc}') from exc


# --- random scenes for benchmarks -------------------------------------------------------------

def random_groove(rng: np.random.Generator, taper: bool = False,
                  misalignment: bool = False) -> VGroove:
    """A groove drawn uniformly within the issue's ranges.

    Args:
        rng: Random generator.
        taper: Draw a different root gap at the seam end.
        misalignment: Draw a high-low misalignment up to 1 mm.
    """
    thickness = rng.uniform(8.0, 20.0)
    return VGroove(
        thickness_mm=float(thickness),
        groove_angle_deg=float(rng.uniform(60.0, 120.0)),
        root_gap_mm=float(rng.uniform(0.0, 3.0)),
        root_face_mm=float(rng.uniform(0.5, min(3.0, thickness - 1.0))),
        length_mm=float(rng.uniform(100.0, 500.0)),
        root_gap_end_mm=float(rng.uniform(0.0, 3.0)) if taper else None,
        misalignment_mm=float(rng.uniform(-1.0, 1.0)) if misalignment else 0.0)


def random_scene(seed: int, n_joints: int = 1, max_angle_deg: float = 10.0,
                 qr_max_offset_mm: float = 3.0, qr_max_angle_deg: float = 3.0,
                 taper: bool = False, misalignment: bool = False,
                 max_tries: int = 2000) -> Scene:
    """A random, valid scene: grooves within range, placements within +/-max_angle_deg.

    Seams run roughly along base +Y (like the paper's placements, KUKA A near 0)
    in front of the robot at x 250-420 mm, each angle uniform in
    ``[-max_angle_deg, max_angle_deg]``, top surface around z = -20 mm.

    Args:
        seed: Seed of everything drawn.
        n_joints: Number of joints (1-3 fit the KR3's reach).
        max_angle_deg: Largest |A|, |B|, |C| of a seam frame, degrees.
        qr_max_offset_mm: Largest QR placement shift, mm.
        qr_max_angle_deg: Largest QR placement rotation, degrees.
        taper: Give the grooves a gap taper.
        misalignment: Give the grooves high-low misalignment.
        max_tries: Placement attempts before giving up.

    Raises:
        SceneError: No non-overlapping placement found.
    """
    rng = np.random.default_rng(seed)
    joints: list[Joint] = []
    tries = 0
    while len(joints) < n_joints:
        tries += 1
        if tries > max_tries:
            raise SceneError(f'random_scene: could not place {n_joints} joints without overlap')
        groove = random_groove(rng, taper, misalignment)
        if groove.length_mm > 330.0:
            groove = replace(groove, length_mm=float(rng.uniform(100.0, 330.0)))
        a, b, c = (float(rng.uniform(-max_angle_deg, max_angle_deg)) for _ in range(3))
        x0 = float(rng.uniform(150.0, 400.0))
        y0 = float(rng.uniform(-330.0, 330.0 - groove.length_mm))
        z0 = -20.0 - groove.thickness_mm + float(rng.uniform(-10.0, 10.0))
        sequence = len(joints) + 1
        half_top = float(groove.wall_x_mm(groove.thickness_mm + 1.0, +1))
        joint = Joint(sequence=sequence, name=f'joint_{sequence}', groove=groove,
                      seam_pose=Pose.from_kuka(x0, y0, z0, a, b, c),
                      plate_width_mm=max(85.0, math.ceil(half_top + 3.0 + PAPER_QR_EDGE_MM + 2.0)),
                      qr_error=draw_qr_error(rng, qr_max_offset_mm, qr_max_angle_deg),
                      qr_payload=format_joint_payload(sequence, f'joint_{sequence}'))
        candidate = Scene('random', seed, tuple(joints + [joint]), 0.0)
        try:
            validate_scene(candidate)
        except SceneError:
            continue
        joints.append(joint)
    lowest = min(j.lowest_z_mm() for j in joints)
    return Scene(f'random_{seed}', seed, tuple(joints), lowest - 5.0)
