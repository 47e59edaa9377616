"""Cell calibration: the true camera, hand-eye, hand-laser and TCP, and the nominal ones.

The simulator renders with the TRUE values (config/cell/sim_truth/); the
algorithms get the NOMINAL ones (config/cell/*.yaml), which differ by errors of
the size a real cell has after calibration (the paper: hand-eye residual
1.4181 mm / 0.0049 rad, reprojection RMS 0.27 px, TCP 1.03 mm).

Files (all mm and degrees, as a welding engineer writes them):

* ``camera_info.yaml``: the ROS camera_calibration_parsers format (image_width,
  image_height, camera_name, camera_matrix, distortion_model plumb_bob,
  distortion_coefficients k1 k2 p1 p2 k3, rectification_matrix,
  projection_matrix), so a real camera driver can load the same file.
* ``hand_eye.yaml`` (gHe: tcp -> camera optical frame), ``hand_laser.yaml``
  (tcp -> scancontrol): ``parent``, ``child``, ``translation_mm`` [x, y, z] and
  ``rotation_xyzw`` [x, y, z, w]; ``kuka_abc_deg`` [A, B, C] is written beside
  them for people and is read instead when ``rotation_xyzw`` is absent.
* ``tcp.yaml``: ``wire_diameter_mm``, ``stickout_mm`` (contact tip to wire tip,
  which the TCP is calibrated at) and, in the truth only,
  ``wire_tip_offset_mm``: where the real wire tip is in the nominal tcp frame
  (the TCP calibration error).

The true mount (designed, physically sensible for a KR3 torch bracket): the
camera looks along the wire (+X of tcp) from 340 mm up the torch axis, 30 mm
to the side over the marker (-Y of tcp) and 30 mm ahead (+Z of tcp), so that at
the initial pose
(KUKA A 90, B 80, C 0 in {W}, torch at the {W} origin) the 60.1 mm code is
about 340 mm away and fully in view; the profiler's laser plane is 30 mm ahead
of the wire along the travel direction (+Z of tcp), the sensor 250 mm up the
torch axis (the 2910-100 range is 190-455 mm), its x (along the laser line)
along -Y of tcp, i.e. across the seam toward the marker side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from weld_core import yaml_io
from weld_core.frames import Pose, homogeneous, matrix_to_kuka_abc
from weld_sim.errors import CalibrationFileError

PAPER_IMAGE_SIZE = (2448, 2048)
PAPER_INTRINSICS = {'fx': 2359.7, 'fy': 2358.2, 'cx': 1187.1, 'cy': 1031.5}
PAPER_DISTORTION = (-0.0775, 0.0987, 0.0, 0.0, -0.0093)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics with plumb_bob distortion, pixels.

    Attributes:
        width: Image width, px.
        height: Image height, px.
        fx: Focal length in x, px.
        fy: Focal length in y, px.
        cx: Principal point x, px.
        cy: Principal point y, px.
        distortion: (k1, k2, p1, p2, k3), OpenCV order.
        name: Camera name in the calibration file.
    """

    width: int = PAPER_IMAGE_SIZE[0]
    height: int = PAPER_IMAGE_SIZE[1]
    fx: float = PAPER_INTRINSICS['fx']
    fy: float = PAPER_INTRINSICS['fy']
    cx: float = PAPER_INTRINSICS['cx']
    cy: float = PAPER_INTRINSICS['cy']
    distortion: tuple[float, float, float, float, float] = PAPER_DISTORTION
    name: str = 'blackfly_pge50s5c'

    @property
    def camera_matrix(self) -> np.ndarray:
        """K, 3x3, px."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """Distortion (k1, k2, p1, p2, k3) as a float array."""
        return np.asarray(self.distortion, dtype=float)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), px."""
        return self.width, self.height


@dataclass(frozen=True)
class CellCalibration:
    """Everything the cell's geometry calibration gives.

    Attributes:
        camera: Camera intrinsics.
        hand_eye: gHe, the camera optical frame in the tcp frame, mm.
        hand_laser: The scancontrol frame in the tcp frame, mm.
        wire_diameter_mm: Welding wire diameter, mm.
        stickout_mm: Contact tip to wire tip, mm (the TCP is at the wire tip).
        wire_tip_offset_mm: The true wire tip in the nominal tcp frame, mm
            (zero in a nominal calibration).
    """

    camera: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    hand_eye: Pose = field(default_factory=lambda: Pose.from_matrix(homogeneous(
        np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]),
        [-340.0, -30.0, 30.0])))
    hand_laser: Pose = field(default_factory=lambda: Pose.from_matrix(homogeneous(
        np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
        [-250.0, 0.0, 30.0])))
    wire_diameter_mm: float = 1.2
    stickout_mm: float = 15.0
    wire_tip_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CalibrationErrors:
    """Sizes of the nominal-vs-true errors (each drawn with a random direction).

    Attributes:
        hand_eye_translation_mm: |translation error| of gHe, mm (paper 1.4181).
        hand_eye_rotation_deg: |rotation error| of gHe, deg (paper 0.0049 rad).
        hand_laser_translation_mm: |translation error| of the laser mount, mm.
        hand_laser_rotation_deg: |rotation error| of the laser mount, deg.
        focal_px: Standard deviation of the fx, fy errors, px.
        principal_point_px: Standard deviation of the cx, cy errors, px.
        distortion: Standard deviation of the k1, k2 errors.
        tcp_mm: |TCP error| (wire tip vs nominal TCP), mm (paper 1.03).
    """

    hand_eye_translation_mm: float = 1.4181
    hand_eye_rotation_deg: float = math.degrees(0.0049)
    hand_laser_translation_mm: float = 0.3
    hand_laser_rotation_deg: float = 0.1
    focal_px: float = 2.0
    principal_point_px: float = 1.5
    distortion: float = 0.002
    tcp_mm: float = 1.03


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def perturb_pose(pose: Pose, translation_mm: float, rotation_deg: float,
                 rng: np.random.Generator) -> Pose:
    """A pose moved by exactly the given error sizes in random directions.

    Args:
        pose: Pose to perturb (parent -> child, mm).
        translation_mm: Length of the translation error, mm.
        rotation_deg: Angle of the rotation error (about a random axis), deg.
        rng: Random generator.
    """
    rot = Rotation.from_rotvec(_random_unit(rng) * math.radians(rotation_deg)).as_matrix()
    delta = homogeneous(rot, _random_unit(rng) * translation_mm)
    return Pose.from_matrix(pose.to_matrix() @ delta)


def nominal_from_truth(truth: CellCalibration, seed: int,
                       errors: CalibrationErrors | None = None) -> CellCalibration:
    """The calibration the algorithms get: the truth with calibration-sized errors.

    Args:
        truth: The true calibration.
        seed: Seed of the error directions.
        errors: Error sizes; defaults as after a real calibration.
    """
    e = errors or CalibrationErrors()
    rng = np.random.default_rng(seed)
    cam = truth.camera
    k = rng.normal(size=6)
    camera = replace(cam, fx=cam.fx + e.focal_px * k[0], fy=cam.fy + e.focal_px * k[1],
                     cx=cam.cx + e.principal_point_px * k[2],
                     cy=cam.cy + e.principal_point_px * k[3],
                     distortion=(cam.distortion[0] + e.distortion * k[4],
                                 cam.distortion[1] + e.distortion * k[5],
                                 cam.distortion[2], cam.distortion[3], cam.distortion[4]))
    return CellCalibration(
        camera=camera,
        hand_eye=perturb_pose(truth.hand_eye, e.hand_eye_translation_mm,
                              e.hand_eye_rotation_deg, rng),
        hand_laser=perturb_pose(truth.hand_laser, e.hand_laser_translation_mm,
                                e.hand_laser_rotation_deg, rng),
        wire_diameter_mm=truth.wire_diameter_mm, stickout_mm=truth.stickout_mm,
        wire_tip_offset_mm=(0.0, 0.0, 0.0))


def truth_with_tcp_error(truth: CellCalibration, seed: int,
                         errors: CalibrationErrors | None = None) -> CellCalibration:
    """The truth with a TCP calibration error of the given size (random direction).

    Args:
        truth: True calibration (its wire_tip_offset_mm is replaced).
        seed: Seed of the direction.
        errors: Error sizes.
    """
    e = errors or CalibrationErrors()
    offset = _random_unit(np.random.default_rng(seed + 7919)) * e.tcp_mm
    return replace(truth, wire_tip_offset_mm=tuple(float(v) for v in offset))


# --- files ------------------------------------------------------------------------------

def camera_info_dict(camera: CameraIntrinsics) -> dict[str, Any]:
    """Intrinsics as the ROS camera_calibration_parsers YAML structure."""
    k = camera.camera_matrix
    p = np.hstack([k, np.zeros((3, 1))])
    return {
        'image_width': camera.width, 'image_height': camera.height,
        'camera_name': camera.name,
        'camera_matrix': {'rows': 3, 'cols': 3, 'data': [float(v) for v in k.ravel()]},
        'distortion_model': 'plumb_bob',
        'distortion_coefficients': {'rows': 1, 'cols': 5,
                                    'data': [float(v) for v in camera.distortion]},
        'rectification_matrix': {'rows': 3, 'cols': 3,
                                 'data': [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]},
        'projection_matrix': {'rows': 3, 'cols': 4, 'data': [float(v) for v in p.ravel()]},
    }


def camera_from_dict(data: Any, source: str = 'camera_info') -> CameraIntrinsics:
    """Intrinsics from a camera_calibration_parsers YAML structure.

    Raises:
        CalibrationFileError: A field is missing or invalid (named).
    """
    try:
        width, height = int(data['image_width']), int(data['image_height'])
        k = np.array(data['camera_matrix']['data'], dtype=float).reshape(3, 3)
        d = [float(v) for v in data['distortion_coefficients']['data']]
        model = data.get('distortion_model', 'plumb_bob')
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationFileError(f'{source}: missing or invalid field {exc}') from exc
    if model != 'plumb_bob' or len(d) != 5:
        raise CalibrationFileError(f'{source}: distortion_model must be plumb_bob with 5 '
                                   f'coefficients, got {model!r} with {len(d)}')
    if width <= 0 or height <= 0 or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CalibrationFileError(f'{source}: image size and focal lengths must be > 0')
    return CameraIntrinsics(width=width, height=height, fx=float(k[0, 0]), fy=float(k[1, 1]),
                            cx=float(k[0, 2]), cy=float(k[1, 2]),
                            distortion=tuple(d), name=str(data.get('camera_name', 'camera')))


def transform_dict(pose: Pose, parent: str, child: str) -> dict[str, Any]:
    """A mount transform as YAML data: translation mm, quaternion and KUKA ABC."""
    return {'parent': parent, 'child': child,
            'translation_mm': [round(float(v), 6) for v in pose.position_mm],
            'rotation_xyzw': [round(float(v), 9) for v in pose.quaternion_xyzw],
            'kuka_abc_deg': [round(float(v), 6) for v in matrix_to_kuka_abc(pose.rotation)]}


def transform_from_dict(data: Any, source: str) -> Pose:
    """A mount transform from YAML data (quaternion, else KUKA ABC).

    Raises:
        CalibrationFileError: A field is missing or invalid (named).
    """
    try:
        t = [float(v) for v in data['translation_mm']]
        if 'rotation_xyzw' in data:
            q = [float(v) for v in data['rotation_xyzw']]
            if len(t) != 3 or len(q) != 4:
                raise ValueError('translation_mm needs 3 values, rotation_xyzw 4')
            return Pose(np.array(t), np.array(q))
        abc = [float(v) for v in data['kuka_abc_deg']]
        if len(t) != 3 or len(abc) != 3:
            raise ValueError('translation_mm and kuka_abc_deg need 3 values each')
        return Pose.from_kuka(*t, *abc)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationFileError(f'{source}: missing or invalid field: {exc}') from exc
    except Exception as exc:  # GeometryError from a zero quaternion
        raise CalibrationFileError(f'{source}: {exc}') from exc


def read_yaml(path: Path) -> Any:
    """Parse a calibration YAML file.

    Raises:
        CalibrationFileError: Unreadable or not YAML.
    """
    return yaml_io.read_yaml(path, CalibrationFileError, f'calibration file {path}')


def load_cell(directory: str | Path) -> CellCalibration:
    """Load camera_info.yaml, hand_eye.yaml, hand_laser.yaml and tcp.yaml from a folder.

    Raises:
        CalibrationFileError: A file is missing, unreadable or invalid.
    """
    d = Path(directory)
    camera = camera_from_dict(read_yaml(d / 'camera_info.yaml'), str(d / 'camera_info.yaml'))
    hand_eye = transform_from_dict(read_yaml(d / 'hand_eye.yaml'), str(d / 'hand_eye.yaml'))
    hand_laser = transform_from_dict(read_yaml(d / 'hand_laser.yaml'),
                                     str(d / 'hand_laser.yaml'))
    tcp = read_yaml(d / 'tcp.yaml') or {}
    try:
        offset = tuple(float(v) for v in tcp.get('wire_tip_offset_mm', (0.0, 0.0, 0.0)))
        wire = float(tcp.get('wire_diameter_mm', 1.2))
        stickout = float(tcp.get('stickout_mm', 15.0))
    except (TypeError, ValueError, AttributeError) as exc:
        raise CalibrationFileError(f'{d / "tcp.yaml"}: invalid field: {exc}') from exc
    if len(offset) != 3 or not 0.5 <= wire <= 3.0 or not 3.0 <= stickout <= 40.0:
        raise CalibrationFileError(f'{d / "tcp.yaml"}: wire_diameter_mm must be in [0.5, 3], '
                                   f'stickout_mm in [3, 40], wire_tip_offset_mm 3 values')
    return CellCalibration(camera=camera, hand_eye=hand_eye, hand_laser=hand_laser,
                           wire_diameter_mm=wire, stickout_mm=stickout,
                           wire_tip_offset_mm=offset)


def write_cell(calibration: CellCalibration, directory: str | Path, header: str,
               truth: bool = False) -> None:
    """Write the four calibration files into a folder (created if needed).

    Args:
        calibration: What to write.
        directory: Target folder.
        header: Comment written at the top of each file.
        truth: Also write wire_tip_offset_mm (only the simulator's truth has it).
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    comment = ''.join(f'# {line}\n' for line in header.splitlines())
    files = {
        'camera_info.yaml': camera_info_dict(calibration.camera),
        'hand_eye.yaml': transform_dict(calibration.hand_eye, 'tcp', 'camera'),
        'hand_laser.yaml': transform_dict(calibration.hand_laser, 'tcp', 'scancontrol'),
        'tcp.yaml': {'wire_diameter_mm': calibration.wire_diameter_mm,
                     'stickout_mm': calibration.stickout_mm},
    }
    if truth:
        files['tcp.yaml']['wire_tip_offset_mm'] = [round(v, 6)
                                                   for v in calibration.wire_tip_offset_mm]
    for name, data in files.items():
        text = comment + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
        tmp = d / f'.{name}.tmp'
        tmp.write_text(text, encoding='utf-8')
        tmp.replace(d / name)   # never leave a half-written file


def config_dir() -> Path:
    """The project's config/ folder (source tree), else the installed share folder."""
    here = Path(__file__).resolve().parents[1] / 'config'
    if here.is_dir():
        return here
    import sys
    installed = Path(sys.prefix) / 'share' / 'weld_automation' / 'config'
    return installed


def main(argv: list[str] | None = None) -> int:
    """Regenerate config/cell (nominal) and config/cell/sim_truth (truth) from a seed."""
    import argparse
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument('--out', default=str(config_dir() / 'cell'))
    parser.add_argument('--seed', type=int, default=2022)
    args = parser.parse_args(argv)
    truth = truth_with_tcp_error(CellCalibration(), args.seed)
    nominal = nominal_from_truth(truth, args.seed)
    write_cell(nominal, args.out,
               f'NOMINAL cell calibration (what the algorithms get), generated by\n'
               f'python -m weld_sim.calibration --seed {args.seed}. Units mm, deg, px.')
    write_cell(truth, Path(args.out) / 'sim_truth',
               f'TRUE cell calibration used only by the simulator (never by the\n'
               f'algorithms); generated by python -m weld_sim.calibration --seed {args.seed}.',
               truth=True)
    print(f'wrote {args.out} and {Path(args.out) / "sim_truth"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
