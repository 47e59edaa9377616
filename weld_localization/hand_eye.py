"""Eye-in-hand calibration, AX = XB: the camera frame {E} in the TCP frame {G} (gHe).

Input: pairs of the robot's TCP pose in base (bHg, from the controller) and the
calibration target's pose in the camera (eHt, from checkerboard images through
solvePnP, or from a file). ``cv2.calibrateHandEye`` solves for gHe with the
chosen method (Tsai, Park, Horaud, Andreff, Daniilidis).

Residuals are reported the way the paper reports them: the target is fixed in
base, so every pose gives an estimate bHt_i = bHg_i . gHe . eHt_i; the mean
translation (mm) and rotation (rad) difference over all pairs of poses measures
the calibration's consistency.

Degenerate motion sets (fewer than 3 poses, no rotation, all rotation axes
parallel) cannot determine gHe and raise :class:`DegenerateMotionError`; weak
ones (few poses, little rotation, nearly parallel axes) give warnings.

File of poses (YAML)::

    poses:
      - tcp: [x_mm, y_mm, z_mm, a_deg, b_deg, c_deg]     # bHg, KUKA X Y Z A B C
        target: [x_mm, y_mm, z_mm, a_deg, b_deg, c_deg]  # eHt, or instead:
        image: img_01.png                                # checkerboard image

or CSV with the header ``tcp_x_mm,tcp_y_mm,tcp_z_mm,tcp_a_deg,tcp_b_deg,tcp_c_deg``
followed by ``target_x_mm,...,target_c_deg`` or ``image``.
"""

from __future__ import annotations

import csv
import itertools
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from weld_core.frames import Pose, homogeneous, invert_homogeneous, rotation_angle_deg
from weld_core.yaml_io import read_yaml, read_yaml_mapping
from weld_localization.camera_calibration import (CameraCalibration, board_object_points,
                                                  find_board_corners, write_text_atomically)
from weld_localization.errors import CalibrationError, DegenerateMotionError, ImageReadError

# above this gHe rotation angle a Tsai result gets a conditioning warning, deg
TSAI_MAX_ROTATION_DEG = 150.0

METHODS = {
    'tsai': cv2.CALIB_HAND_EYE_TSAI,
    'park': cv2.CALIB_HAND_EYE_PARK,
    'horaud': cv2.CALIB_HAND_EYE_HORAUD,
    'andreff': cv2.CALIB_HAND_EYE_ANDREFF,
    'daniilidis': cv2.CALIB_HAND_EYE_DANIILIDIS,
}


@dataclass(frozen=True)
class MotionQuality:
    """How well a set of TCP poses excites the hand-eye problem.

    Attributes:
        poses: Number of poses.
        max_rotation_deg: Largest relative rotation between two poses, deg.
        max_axis_angle_deg: Largest angle between the rotation axes of two relative motions, deg.
        warnings: Weak-motion warnings (empty when the set is good).
    """

    poses: int
    max_rotation_deg: float
    max_axis_angle_deg: float
    warnings: list[str] = field(default_factory=list)


def assess_motion(tcp_in_base: list[np.ndarray], min_poses: int = 10,
                  min_rotation_deg: float = 15.0, min_axis_angle_deg: float = 20.0,
                  ) -> MotionQuality:
    """Check a motion set for degeneracy.

    Args:
        tcp_in_base: bHg poses, 4x4 (mm).
        min_poses: Fewer poses give a warning.
        min_rotation_deg: A smaller largest relative rotation gives a warning.
        min_axis_angle_deg: A smaller spread of the motion rotation axes gives a warning.

    Returns:
        The figures and warnings.

    Raises:
        DegenerateMotionError: Fewer than 3 poses, (almost) no rotation between any
            two poses, or all motion rotation axes parallel.
    """
    n = len(tcp_in_base)
    if n < 3:
        raise DegenerateMotionError(f'{n} pose(s): hand-eye calibration needs at least 3 '
                                    f'(10 or more recommended)')
    axes, max_rotation = [], 0.0
    for i, j in itertools.combinations(range(n), 2):
        motion = invert_homogeneous(tcp_in_base[i]) @ tcp_in_base[j]
        angle = rotation_angle_deg(motion[:3, :3])
        max_rotation = max(max_rotation, angle)
        if angle > 2.0:
            rvec, _ = cv2.Rodrigues(motion[:3, :3])
            axes.append(rvec.reshape(3) / np.linalg.norm(rvec))
    if max_rotation < 2.0:
        raise DegenerateMotionError(
            f'the TCP poses differ by at most {max_rotation:.2f} deg of rotation: the '
            f'hand-eye rotation is not observable; rotate the tool between poses')
    axes = np.array(axes)
    cosines = np.abs(np.clip(axes @ axes.T, -1.0, 1.0))
    max_axis_angle = float(np.degrees(np.arccos(cosines.min())))
    if max_axis_angle < 3.0:
        raise DegenerateMotionError(
            f'all relative rotations are about (nearly) one axis (spread {max_axis_angle:.1f} '
            f'deg): the translation along it is not observable; rotate about other axes too')
    warnings = []
    if n < min_poses:
        warnings.append(f'only {n} poses; {min_poses} or more give a reliable calibration')
    if max_rotation < min_rotation_deg:
        warnings.append(f'little rotation between poses (at most {max_rotation:.1f} deg, '
                        f'want {min_rotation_deg:g} deg or more)')
    if max_axis_angle < min_axis_angle_deg:
        warnings.append(f'rotation axes nearly parallel (spread {max_axis_angle:.1f} deg, '
                        f'want {min_axis_angle_deg:g} deg or more)')
    return MotionQuality(n, max_rotation, max_axis_angle, warnings)


@dataclass(frozen=True)
class HandEyeResult:
    """An eye-in-hand calibration.

    Attributes:
        camera_in_tcp: gHe (mm).
        method: OpenCV method name.
        translation_error_mm: Mean translation difference of bHt over all pose pairs, mm.
        rotation_error_rad: Mean rotation difference of bHt over all pose pairs, rad.
        per_pose_translation_mm: Distance of each pose's bHt from their mean, mm.
        motion: The motion-set figures and warnings.
    """

    camera_in_tcp: Pose
    method: str
    translation_error_mm: float
    rotation_error_rad: float
    per_pose_translation_mm: list[float]
    motion: MotionQuality

    def to_dict(self) -> dict:
        """A YAML/JSON-friendly dict (the hand-eye file format)."""
        x, y, z, a, b, c = self.camera_in_tcp.to_kuka()
        return {
            'parent': 'tcp', 'child': 'camera',
            'translation_mm': [x, y, z],
            'rotation_xyzw': [float(v) for v in self.camera_in_tcp.quaternion_xyzw],
            'kuka_abc_deg': [a, b, c],
            'method': self.method,
            'residual_translation_mm': self.translation_error_mm,
            'residual_rotation_rad': self.rotation_error_rad,
            'poses': self.motion.poses,
            'warnings': list(self.motion.warnings),
        }


def target_consistency(tcp_in_base: list[np.ndarray], target_in_camera: list[np.ndarray],
                       camera_in_tcp: np.ndarray) -> tuple[float, float, list[float]]:
    """Mean pairwise translation (mm) and rotation (rad) difference of bHt_i, and per-pose spread.

    Args:
        tcp_in_base: bHg_i (4x4, mm).
        target_in_camera: eHt_i (4x4, mm).
        camera_in_tcp: gHe (4x4, mm).
    """
    targets = [g @ camera_in_tcp @ t for g, t in zip(tcp_in_base, target_in_camera)]
    translations, rotations = [], []
    for a, b in itertools.combinations(targets, 2):
        translations.append(float(np.linalg.norm(a[:3, 3] - b[:3, 3])))
        rotations.append(np.radians(rotation_angle_deg(a[:3, :3].T @ b[:3, :3])))
    centre = np.mean([t[:3, 3] for t in targets], axis=0)
    spread = [float(np.linalg.norm(t[:3, 3] - centre)) for t in targets]
    return float(np.mean(translations)), float(np.mean(rotations)), spread


def calibrate_hand_eye(tcp_in_base: list[np.ndarray], target_in_camera: list[np.ndarray],
                       method: str = 'tsai', **motion_limits: float) -> HandEyeResult:
    """Solve AX = XB for the camera in the TCP frame.

    Args:
        tcp_in_base: bHg_i, 4x4 (mm).
        target_in_camera: eHt_i, 4x4 (mm), same order.
        method: ``'tsai'``, ``'park'``, ``'horaud'``, ``'andreff'`` or ``'daniilidis'``.
        **motion_limits: Passed to :func:`assess_motion`.

    Returns:
        gHe with residuals and motion warnings.

    Raises:
        CalibrationError: Unknown method or mismatched lists.
        DegenerateMotionError: See :func:`assess_motion`.
    """
    key = method.lower()
    if key not in METHODS:
        raise CalibrationError(f'unknown hand-eye method {method!r}; one of {sorted(METHODS)}')
    if len(tcp_in_base) != len(target_in_camera):
        raise CalibrationError(f'{len(tcp_in_base)} TCP poses but {len(target_in_camera)} '
                               f'target poses')
    gripper = [np.asarray(g, float) for g in tcp_in_base]
    target = [np.asarray(t, float) for t in target_in_camera]
    motion = assess_motion(gripper, **motion_limits)
    rotation, translation = cv2.calibrateHandEye(
        [g[:3, :3] for g in gripper], [g[:3, 3] for g in gripper],
        [t[:3, :3] for t in target], [t[:3, 3] for t in target], method=METHODS[key])
    if not np.all(np.isfinite(rotation)) or not np.all(np.isfinite(translation)):
        raise CalibrationError(f'{method} gave no finite solution for this motion set')
    camera_in_tcp = homogeneous(rotation, np.asarray(translation).reshape(3))
    t_err, r_err, spread = target_consistency(gripper, target, camera_in_tcp)
    angle = rotation_angle_deg(camera_in_tcp[:3, :3])
    if key == 'tsai' and angle > TSAI_MAX_ROTATION_DEG:
        # Tsai-Lenz solves for tan(angle/2) of gHe's rotation: ill-conditioned near 180 deg
        motion = replace(motion, warnings=[*motion.warnings, (
            f'the camera is turned {angle:.1f} deg from the TCP frame, where Tsai\'s '
            f'parametrisation is singular (180 deg): prefer park, horaud or daniilidis')])
    return HandEyeResult(Pose.from_matrix(camera_in_tcp), key, t_err, r_err, spread, motion)


# --- files ------------------------------------------------------------------------

def _kuka(values: object, what: str) -> np.ndarray:
    try:
        v = [float(x) for x in values]  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f'{what}: {values!r} is not 6 numbers X Y Z A B C') from exc
    if len(v) != 6 or not np.all(np.isfinite(v)):
        raise CalibrationError(f'{what}: need 6 finite numbers X Y Z A B C (mm, deg)')
    return Pose.from_kuka(*v).to_matrix()


@dataclass(frozen=True)
class PoseRecord:
    """One row of a poses file: bHg and either eHt or an image to measure it from."""

    tcp_in_base: np.ndarray
    target_in_camera: np.ndarray | None
    image: str | None


def read_pose_file(path: str | os.PathLike) -> list[PoseRecord]:
    """Read a YAML or CSV file of TCP and target poses (format in the module docstring).

    Image paths are made absolute relative to the file's folder.

    Raises:
        CalibrationError: Missing file or a malformed row (the row is named).
    """
    file = Path(path)
    if not file.is_file():
        raise CalibrationError(f'poses file {str(file)!r} does not exist')
    rows: list[dict] = []
    if file.suffix.lower() == '.csv':
        with file.open(newline='') as stream:
            for row in csv.DictReader(stream):
                entry: dict = {'tcp': [row.get(f'tcp_{k}') for k in
                                       ('x_mm', 'y_mm', 'z_mm', 'a_deg', 'b_deg', 'c_deg')]}
                if row.get('image'):
                    entry['image'] = row['image']
                elif row.get('target_x_mm'):
                    entry['target'] = [row.get(f'target_{k}') for k in
                                       ('x_mm', 'y_mm', 'z_mm', 'a_deg', 'b_deg', 'c_deg')]
                rows.append(entry)
    else:
        document = read_yaml(file, CalibrationError, f'poses file {str(file)!r}')
        if not isinstance(document, dict) or not isinstance(document.get('poses'), list):
            raise CalibrationError(f'poses file {str(file)!r} needs a top-level "poses" list')
        rows = document['poses']
    records = []
    for index, row in enumerate(rows, start=1):
        what = f'{file.name} pose {index}'
        if not isinstance(row, dict) or 'tcp' not in row:
            raise CalibrationError(f'{what}: needs "tcp" (X Y Z A B C)')
        tcp = _kuka(row['tcp'], f'{what} tcp')
        if row.get('image'):
            image = Path(str(row['image']))
            records.append(PoseRecord(tcp, None, str(image if image.is_absolute()
                                                     else file.parent / image)))
        elif row.get('target') is not None:
            records.append(PoseRecord(tcp, _kuka(row['target'], f'{what} target'), None))
        else:
            raise CalibrationError(f'{what}: needs "target" (X Y Z A B C) or "image"')
    return records


def board_is_symmetric(board: tuple[int, int]) -> bool:
    """True when the board looks the same turned 180 deg (both outer corner squares one colour).

    Its corner order then flips between views, which calibrateCamera tolerates but a
    hand-eye calibration does not (the target frame must be the same in every image).
    """
    cols, rows = board
    return (cols + rows) % 2 == 0


def orient_board_corners(gray: np.ndarray, corners: np.ndarray,
                         board: tuple[int, int]) -> np.ndarray:
    """Put the first corner at the board's black outer corner square.

    Samples the outer squares beyond the first and the last inner corner (one is
    black, one white on a board with one even and one odd inner-corner count) and
    reverses the order (the board turned 180 deg) when the last one is darker.

    Args:
        gray: 8-bit grey image.
        corners: (cols*rows, 1, 2) inner corners in OpenCV's order, px.
        board: ``(cols, rows)`` inner corners.

    Returns:
        The corners, reversed if needed (same shape).
    """
    cols, _ = board
    points = corners.reshape(-1, 2).astype(float)

    def outer_square_level(first: int, along_row: int, along_column: int) -> float:
        # centre of the square diagonally outside corner `first`, half a square out each way
        corner = points[first]
        centre = corner - 0.5 * ((points[along_row] - corner) + (points[along_column] - corner))
        radius = max(1, int(0.15 * np.linalg.norm(points[along_row] - corner)))
        x, y = int(round(centre[0])), int(round(centre[1]))
        h, w = gray.shape
        patch = gray[max(0, y - radius):min(h, y + radius + 1),
                     max(0, x - radius):min(w, x + radius + 1)]
        return float(patch.mean()) if patch.size else 128.0

    last = len(points) - 1
    first_level = outer_square_level(0, 1, cols)
    last_level = outer_square_level(last, last - 1, last - cols)
    return corners[::-1].copy() if last_level < first_level else corners


@dataclass(frozen=True)
class BoardView:
    """A checkerboard measured in one image.

    Attributes:
        target_in_camera: eHt, 4x4 (mm).
        reprojection_rms_px: RMS reprojection error of the corners for that pose, px.
    """

    target_in_camera: np.ndarray
    reprojection_rms_px: float


def board_pose_from_image(image: np.ndarray, board: tuple[int, int], square_mm: float,
                          camera: CameraCalibration) -> BoardView | None:
    """eHt of a checkerboard in an image by solvePnP; None if the board is not found.

    The first inner corner is put at the black outer corner square
    (:func:`orient_board_corners`), so {T} is the same board frame in every view.

    Args:
        image: 8-bit grey or BGR image (undistorted by nothing: ``camera`` has the distortion).
        board: ``(cols, rows)`` inner corners.
        square_mm: Square edge, mm.
        camera: Intrinsics and distortion of the camera that took it.

    Returns:
        The board pose in the camera optical frame with its reprojection error.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners = find_board_corners(gray, board)
    if corners is None:
        return None
    corners = orient_board_corners(gray, corners, board)
    objects = board_object_points(board, square_mm)
    ok, rvec, tvec = cv2.solvePnP(objects, corners, camera.camera_matrix, camera.distortion,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    projected, _ = cv2.projectPoints(objects, rvec, tvec, camera.camera_matrix, camera.distortion)
    residual = projected.reshape(-1, 2) - corners.reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))
    rotation, _ = cv2.Rodrigues(rvec)
    return BoardView(homogeneous(rotation, tvec.reshape(3)), rms)


def resolve_records(records: list[PoseRecord], board: tuple[int, int] | None = None,
                    square_mm: float | None = None, camera: CameraCalibration | None = None,
                    max_reprojection_px: float = 2.0,
                    ) -> tuple[list[np.ndarray], list[np.ndarray], dict[str, str]]:
    """Target poses for every record (from the file, or measured in its image).

    An image is skipped, and named with the reason, when it is missing or
    unreadable, its size is not the camera calibration's, the board is not found,
    or the board pose fits its corners worse than ``max_reprojection_px`` RMS
    (a bent board, motion blur, a wrong camera file).

    Args:
        records: Rows of a poses file.
        board: ``(cols, rows)`` inner corners (poses given by image).
        square_mm: Square edge, mm (poses given by image).
        camera: Camera calibration (poses given by image).
        max_reprojection_px: Largest accepted per-image RMS reprojection error, px.

    Returns:
        ``(bHg list, eHt list, rejected)``: rejected names an image and why it was skipped.

    Raises:
        CalibrationError: Images are used but the board, square or camera is missing,
            or the board is symmetric (its orientation is ambiguous).
    """
    gripper, target, rejected = [], [], {}
    for record in records:
        if record.target_in_camera is not None:
            gripper.append(record.tcp_in_base)
            target.append(record.target_in_camera)
            continue
        if board is None or square_mm is None or camera is None:
            raise CalibrationError('poses given by image need --board, --square and --camera')
        if not square_mm > 0:
            raise CalibrationError(f'square size {square_mm!r} mm must be > 0')
        if board_is_symmetric(board):
            raise CalibrationError(
                f'a {board[0]}x{board[1]} board looks the same turned 180 deg, so its corner '
                f'order can flip between images; hand-eye calibration needs one even and one '
                f'odd inner-corner count (e.g. 9x6)')
        if not os.path.isfile(record.image):
            rejected[record.image] = 'image does not exist'
            continue
        image = cv2.imread(record.image, cv2.IMREAD_GRAYSCALE)
        if image is None:
            rejected[record.image] = 'unreadable image'
            continue
        size = (image.shape[1], image.shape[0])
        if size != tuple(camera.image_size):
            rejected[record.image] = (f"image size {size[0]}x{size[1]} is not the camera "
                                      f"calibration's {camera.image_size[0]}x"
                                      f"{camera.image_size[1]}")
            continue
        view = board_pose_from_image(image, board, square_mm, camera)
        if view is None:
            rejected[record.image] = f'{board[0]}x{board[1]} board not found'
            continue
        if view.reprojection_rms_px > max_reprojection_px:
            rejected[record.image] = (f'board pose fits badly: RMS {view.reprojection_rms_px:.2f}'
                                      f' px > {max_reprojection_px:g} px')
            continue
        gripper.append(record.tcp_in_base)
        target.append(view.target_in_camera)
    return gripper, target, rejected


def write_pose_file(path: str | os.PathLike, rows: list[tuple[Pose, str]]) -> Path:
    """Write a poses file of TCP poses and the images taken there (what :func:`read_pose_file`
    reads): ``poses: [{tcp: [X, Y, Z, A, B, C], image: NAME}, ...]``, atomically.

    Args:
        path: The file.
        rows: (bHg in base, mm; the image's name relative to the file's folder).
    """
    entries = [{'tcp': [round(float(v), 6) for v in pose.to_kuka()], 'image': name}
               for pose, name in rows]
    write_text_atomically(path, '# TCP poses (bHg, KUKA X Y Z mm, A B C deg) and the images '
                          'taken there\n' + yaml.safe_dump({'poses': entries}, sort_keys=False,
                                                          default_flow_style=None))
    return Path(path)


def write_hand_eye(path: str | os.PathLike, result: HandEyeResult) -> None:
    """Write the hand-eye YAML atomically: the cell's format (config/cell/hand_eye.yaml:
    parent, child, translation_mm, rotation_xyzw, kuka_abc_deg) plus method and residuals."""
    write_text_atomically(path, yaml.safe_dump(result.to_dict(), sort_keys=False))


def read_hand_eye(path: str | os.PathLike) -> Pose:
    """Read gHe from a hand-eye YAML.

    Accepts the cell's format (top-level or under ``hand_eye``): ``translation_mm``
    with ``rotation_xyzw`` (or ``quaternion_xyzw``) or ``kuka_abc_deg``, or a 4x4
    ``matrix`` (mm).

    Raises:
        CalibrationError: Missing file or fields.
    """
    document = read_yaml_mapping(path, CalibrationError, f'hand-eye file {str(path)!r}')
    if isinstance(document.get('hand_eye'), dict):
        document = document['hand_eye']
    try:
        if 'matrix' in document:
            matrix = np.asarray(document['matrix'], dtype=float).reshape(4, 4)
            return Pose.from_matrix(matrix)
        translation = np.asarray(document['translation_mm'], dtype=float).reshape(3)
        for key in ('rotation_xyzw', 'quaternion_xyzw'):
            if key in document:
                return Pose(translation, np.asarray(document[key], dtype=float))
        a, b, c = (float(v) for v in document['kuka_abc_deg'])
        return Pose.from_kuka(*translation, a, b, c)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(
            f'hand-eye file {str(path)!r}: need translation_mm with quaternion_xyzw or '
            f'kuka_abc_deg, or a 4x4 matrix ({exc})') from exc


#: Residuals over pose pairs above which a hand-eye result is warned about, and refused:
#: (mm, rad). A good eye-in-hand calibration stays well under a millimetre.
HAND_EYE_WARN = (2.0, 0.01)
HAND_EYE_REFUSE = (10.0, 0.05)


def hand_eye_verdict(result: HandEyeResult) -> tuple[list[str], str | None]:
    """What the residuals say of the data: (warnings, the reason to refuse it or None)."""
    figure = (f'residual over pose pairs {result.translation_error_mm:.2f} mm, '
              f'{result.rotation_error_rad:.4f} rad')
    if result.translation_error_mm > HAND_EYE_REFUSE[0] or \
            result.rotation_error_rad > HAND_EYE_REFUSE[1]:
        return [], (f'{figure}: over {HAND_EYE_REFUSE[0]:g} mm / {HAND_EYE_REFUSE[1]:g} rad, '
                    'the data does not fit one camera mount (too little rotation between '
                    'the poses, a TCP pose not taken at its image, another board, a moving '
                    'camera mount)')
    if result.translation_error_mm > HAND_EYE_WARN[0] or \
            result.rotation_error_rad > HAND_EYE_WARN[1]:
        return [f'{figure}: over {HAND_EYE_WARN[0]:g} mm / {HAND_EYE_WARN[1]:g} rad, check the '
                'data before using it'], None
    return [], None
