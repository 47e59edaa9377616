"""A checkerboard calibration target and the camera views that see it (pure).

Camera and hand-eye calibration are commissioned from checkerboard images
taken over a set of robot poses; this module holds the board (its geometry,
its print and its pose in the cell) and plans the views: camera poses on the
board's face side that see the whole board from varied directions.

Board frame {T} (OpenCV's object points): origin at the first inner corner,
X along a row of inner corners (``columns`` of them), Y down the rows, Z = X x Y
into the board (the printed face looks along -Z). The outer square at the first
inner corner is black; with one even and one odd inner-corner count the
opposite outer square is white, which fixes the board's orientation in an image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from weld_core.errors import ConfigError
from weld_core.frames import Pose, homogeneous
from weld_core.yaml_io import read_yaml_mapping

BLACK, WHITE = 20, 235      # print grey levels, as the QR labels


@dataclass(frozen=True)
class CheckerboardTarget:
    """A printed checkerboard lying in the cell.

    Attributes:
        columns: Inner corners along a row (OpenCV's pattern width).
        rows: Inner corners down a column (OpenCV's pattern height).
        square_mm: Square edge, mm.
        pose_in_base: {T} in base, mm (default: on the table 600 mm ahead, face up).
        margin_mm: White border around the squares, mm.
    """

    columns: int = 9
    rows: int = 6
    square_mm: float = 20.0
    pose_in_base: Pose = field(default_factory=lambda: Pose.from_matrix(homogeneous(
        np.diag([1.0, -1.0, -1.0]), [520.0, 60.0, 0.0])))
    margin_mm: float = 15.0

    @property
    def board(self) -> tuple[int, int]:
        """``(columns, rows)`` inner corners, OpenCV's pattern size."""
        return self.columns, self.rows

    def corners_in_target_mm(self) -> np.ndarray:
        """Inner corners in {T}, (columns*rows, 3) mm, in OpenCV's order (row by row)."""
        grid = np.zeros((self.rows * self.columns, 3))
        grid[:, :2] = np.mgrid[0:self.columns, 0:self.rows].T.reshape(-1, 2) * self.square_mm
        return grid

    def corners_in_base_mm(self) -> np.ndarray:
        """Inner corners in base, (N, 3) mm, OpenCV's order."""
        return self.pose_in_base.transform_points(self.corners_in_target_mm())

    def centre_in_base_mm(self) -> np.ndarray:
        """Centre of the inner-corner grid in base, mm."""
        return self.corners_in_base_mm().mean(axis=0)

    def texture(self, px_per_square: int = 24) -> np.ndarray:
        """The print: (columns+1) x (rows+1) squares, black at the first corner, white margin."""
        squares = np.indices((self.rows + 1, self.columns + 1)).sum(axis=0) % 2
        image = np.where(squares == 0, BLACK, WHITE).astype(np.uint8)
        image = np.kron(image, np.ones((px_per_square, px_per_square), np.uint8))
        margin_px = int(round(self.margin_mm / self.square_mm * px_per_square))
        return np.pad(image, margin_px, constant_values=WHITE)


def look_at(camera_position_mm: np.ndarray, point_mm: np.ndarray, roll_deg: float) -> Pose:
    """Optical frame at a position looking at a point, rolled about its axis.

    Args:
        camera_position_mm: Optical centre in base, mm.
        point_mm: Point on the optical axis, base, mm.
        roll_deg: Rotation about the optical axis, deg.
    """
    z = np.asarray(point_mm, float) - np.asarray(camera_position_mm, float)
    z /= np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rotation = np.column_stack([x, np.cross(z, x), z])
    rotation = rotation @ Rotation.from_euler('z', roll_deg, degrees=True).as_matrix()
    return Pose.from_matrix(homogeneous(rotation, camera_position_mm))


def viewing_camera_poses(target: CheckerboardTarget, count: int, rng: np.random.Generator,
                         distance_mm: tuple[float, float] = (300.0, 420.0),
                         max_tilt_deg: float = 30.0, max_roll_deg: float = 180.0,
                         aim_spread_mm: float = 15.0, camera=None,
                         margin_px: float = 10.0) -> list[Pose]:
    """Camera poses that see the whole board from varied directions.

    Each camera sits on the board's face side, within ``max_tilt_deg`` of its
    normal, aims near the board centre and is rolled about its axis by up to
    ``max_roll_deg`` (a hand-eye data set needs rotations about several axes).
    With ``camera`` given, a pose is drawn again until the whole board (its outer
    squares) lies ``margin_px`` inside that camera's image.

    Args:
        target: The board.
        count: Number of poses.
        rng: Random generator.
        distance_mm: Range of camera-to-centre distances, mm.
        max_tilt_deg: Largest angle between the view direction and the board normal, deg.
        max_roll_deg: Largest roll about the optical axis, deg.
        aim_spread_mm: Aim point scatter around the board centre, mm.
        camera: Intrinsics whose image must hold the board (anything with
            ``camera_matrix``, ``dist_coeffs``, ``width`` and ``height``; None: no check).
        margin_px: Margin of the board inside the image, px.

    Returns:
        Camera optical frames in base.

    Raises:
        ValueError: The board cannot be seen whole at those distances.
    """
    pose = target.pose_in_base
    centre = target.centre_in_base_mm()
    c, r = target.columns, target.rows
    extent = np.array([[-1.0, -1.0], [c, -1.0], [c, r], [-1.0, r]])   # outer square corners
    outline = target.pose_in_base.transform_points(
        np.column_stack([extent * target.square_mm, np.zeros(4)]))
    poses: list[Pose] = []
    for _ in range(1000 * max(count, 1)):
        if len(poses) >= count:
            return poses
        tilt = math.radians(max_tilt_deg) * math.sqrt(rng.uniform())
        azimuth = rng.uniform(0.0, 2 * math.pi)
        direction = pose.rotation @ np.array([math.sin(tilt) * math.cos(azimuth),
                                              math.sin(tilt) * math.sin(azimuth),
                                              -math.cos(tilt)])
        position = centre + direction * rng.uniform(*distance_mm)
        aim = centre + pose.rotation[:, :2] @ rng.uniform(-aim_spread_mm, aim_spread_mm, 2)
        candidate = look_at(position, aim, rng.uniform(-max_roll_deg, max_roll_deg))
        if camera is None or _inside(camera, candidate, outline, margin_px):
            poses.append(candidate)
    if len(poses) >= count:
        return poses
    raise ValueError(f'no view {distance_mm[0]:g}-{distance_mm[1]:g} mm from the board holds it '
                     f'{margin_px:g} px inside the image: the board too large for the camera')


def _inside(camera, camera_pose: Pose, points_base_mm: np.ndarray,
            margin_px: float) -> bool:
    """True when all points are in front of the camera and project inside its image."""
    e_h_b = camera_pose.inverse().to_matrix()
    local = points_base_mm @ e_h_b[:3, :3].T + e_h_b[:3, 3]
    if np.any(local[:, 2] <= 0):
        return False
    pixels, _ = cv2.projectPoints(local.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                  camera.camera_matrix, camera.dist_coeffs)
    pixels = pixels.reshape(-1, 2)
    high = np.array([camera.width, camera.height]) - 1 - margin_px
    return bool(np.all(pixels >= margin_px) and np.all(pixels <= high))




_TARGET_KEYS = {'columns', 'rows', 'square_mm', 'margin_mm', 'pose_kuka'}


def target_from_dict(data, source: str) -> CheckerboardTarget:
    """A board from its mapping: ``columns``, ``rows`` (inner corners), ``square_mm``,
    ``margin_mm`` and ``pose_kuka`` ({T} in base: X, Y, Z mm, A, B, C deg).

    Raises:
        ConfigError: A key unknown, missing or out of range (the message names it).
    """
    if not isinstance(data, dict):
        raise ConfigError(f'{source}: expected a mapping of {sorted(_TARGET_KEYS)}')
    unknown = set(data) - _TARGET_KEYS
    if unknown:
        raise ConfigError(f'{source}: unknown key(s) {sorted(unknown)}')
    try:
        columns, rows = int(data['columns']), int(data['rows'])
        square_mm = float(data.get('square_mm', 20.0))
        margin_mm = float(data.get('margin_mm', 15.0))
        pose = [float(v) for v in data['pose_kuka']]
    except KeyError as exc:
        raise ConfigError(f'{source}: missing {exc.args[0]!r}') from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{source}: {exc}') from None
    if not (2 <= columns <= 50 and 2 <= rows <= 50) or (columns + rows) % 2 == 0:
        raise ConfigError(f'{source}: columns={columns}, rows={rows}: 2..50 inner corners '
                          'each, one count even and one odd (else the board has no '
                          'orientation in an image)')
    if not (1.0 <= square_mm <= 200.0 and 0.0 <= margin_mm <= 200.0):
        raise ConfigError(f'{source}: square_mm={square_mm} (1..200), margin_mm={margin_mm} '
                          '(0..200)')
    if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
        raise ConfigError(f'{source}: pose_kuka needs 6 finite numbers (X, Y, Z mm, A, B, C deg)')
    return CheckerboardTarget(columns, rows, square_mm, Pose.from_kuka(*pose), margin_mm)


def load_target(path: str | Path) -> CheckerboardTarget:
    """A board from a YAML file (format: :func:`target_from_dict`).

    Raises:
        ConfigError: Unreadable or invalid (the message names the file and the key).
    """
    return target_from_dict(read_yaml_mapping(path, ConfigError, f'calibration target {path}'),
                            f'calibration target {path}')
