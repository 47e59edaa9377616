"""A checkerboard calibration target as the simulated eye-in-hand camera sees it.

Camera and hand-eye calibration are commissioned from checkerboard images; to
test them end to end the simulator renders such images with the TRUE camera
(``weld_sim.calibration``) through the same pipeline as the scene camera
(``weld_sim.camera_model``: ideal pinhole canvas, one remap through the
plumb_bob maps, Lambertian shading, blur, noise), and writes them with the TCP
poses they were taken at in the layout ``weld calibrate hand-eye`` reads.

Board frame {T} (OpenCV's object points): origin at the first inner corner,
X along a row of inner corners (``columns`` of them), Y down the rows, Z = X x Y
into the board (the printed face looks along -Z). The outer square at the first
inner corner is black; with one even and one odd inner-corner count the
opposite outer square is white, which fixes the board's orientation in an image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from weld_core.files import write_text_atomic
from weld_core.frames import Pose, homogeneous
from weld_sim.calibration import CameraIntrinsics
from weld_sim.camera_model import CameraRenderer, CameraSpec, _Plane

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


class TargetCamera(CameraRenderer):
    """The sim camera's renderer with a checkerboard (on a textured table) as its scene.

    Args:
        target: The board.
        intrinsics: TRUE camera intrinsics.
        spec: Render settings (blur, noise).
        seed: Seed of the table texture.
        px_per_square: Texture resolution of the print.
    """

    def __init__(self, target: CheckerboardTarget, intrinsics: CameraIntrinsics,
                 spec: CameraSpec | None = None, seed: int = 0, px_per_square: int = 24) -> None:
        # no scene: only the maps of CameraRenderer and its plane drawing are reused
        self.scene = None
        self.intrinsics = intrinsics
        self.spec = spec or CameraSpec()
        self.target = target
        self._build_maps()
        self._planes = self._target_planes(np.random.default_rng(seed), px_per_square)

    def _target_planes(self, rng: np.random.Generator, px_per_square: int) -> list[_Plane]:
        t = self.target
        pose = t.pose_in_base
        x_axis, y_axis, normal = pose.rotation[:, 0], pose.rotation[:, 1], pose.rotation[:, 2]
        texture = t.texture(px_per_square)
        edge = t.square_mm + t.margin_mm
        size = ((t.columns + 1) * t.square_mm + 2 * t.margin_mm,
                (t.rows + 1) * t.square_mm + 2 * t.margin_mm)
        # table 2 mm behind the print (along +Z of {T})
        side = 560.0   # small enough that no corner is behind a tilted camera (plane culled)
        centre = t.centre_in_base_mm() + 2.0 * normal
        table_origin = centre - side / 2 * (x_axis + y_axis)
        noise = rng.normal(0.0, 1.0, (600, 600)).astype(np.float32)
        noise = cv2.GaussianBlur(noise, (0, 0), 2.0)
        table = np.clip(70 + noise * (12 / max(float(noise.std()), 1e-6)), 0, 255).astype(np.uint8)
        return [_Plane(table_origin, x_axis, y_axis, (side, side), table, normal),
                _Plane(pose.transform_points(np.array([[-edge, -edge, 0.0]]))[0],
                       x_axis, y_axis, size, texture, normal)]

    def render_at_tcp(self, tcp_in_base: Pose, hand_eye: Pose,
                      rng: np.random.Generator | None = None) -> np.ndarray:
        """The frame taken with the TCP at ``tcp_in_base`` (bHg) and the camera at gHe.

        Args:
            tcp_in_base: TRUE TCP pose in base, mm.
            hand_eye: TRUE camera optical frame in the TCP frame (gHe), mm.
            rng: Sensor-noise generator (None: no noise).
        """
        return self.render(tcp_in_base @ hand_eye, rng)

    def render_target_in_camera(self, target_in_camera: Pose,
                                rng: np.random.Generator | None = None) -> np.ndarray:
        """The frame in which the board sits at ``target_in_camera`` (eHt), mm."""
        return self.render(self.target.pose_in_base @ target_in_camera.inverse(), rng)

    def project_corners(self, camera_in_base: Pose) -> np.ndarray:
        """Where the inner corners appear (true model), (N, 2) px, OpenCV's order."""
        return self.project_points(camera_in_base, self.target.corners_in_base_mm())


def binned_camera(camera: CameraIntrinsics, factor: int) -> CameraIntrinsics:
    """The same sensor read out with ``factor`` x ``factor`` binning (fewer, larger pixels).

    Focal lengths scale by 1/factor; the principal point keeps its place on the sensor
    (pixel centres: (c + 0.5) / factor - 0.5); the distortion, a function of the
    normalised image coordinates, stays.

    Args:
        camera: Full-resolution intrinsics.
        factor: Binning factor (1: unchanged).
    """
    f = int(factor)
    return replace(camera, width=camera.width // f, height=camera.height // f,
                   fx=camera.fx / f, fy=camera.fy / f, cx=(camera.cx + 0.5) / f - 0.5,
                   cy=(camera.cy + 0.5) / f - 0.5)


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
                         aim_spread_mm: float = 15.0, camera: CameraIntrinsics | None = None,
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
        camera: Intrinsics whose image must hold the board (None: no check).
        margin_px: Margin of the board inside the image, px.

    Returns:
        Camera optical frames in base.
    """
    pose = target.pose_in_base
    centre = target.centre_in_base_mm()
    c, r = target.columns, target.rows
    extent = np.array([[-1.0, -1.0], [c, -1.0], [c, r], [-1.0, r]])   # outer square corners
    outline = target.pose_in_base.transform_points(
        np.column_stack([extent * target.square_mm, np.zeros(4)]))
    poses: list[Pose] = []
    while len(poses) < count:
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
    return poses


def _inside(camera: CameraIntrinsics, camera_pose: Pose, points_base_mm: np.ndarray,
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


def write_hand_eye_dataset(directory: str | Path, camera: TargetCamera, hand_eye: Pose,
                           tcp_poses: list[Pose], rng: np.random.Generator | None = None,
                           reported_tcp_poses: list[Pose] | None = None) -> Path:
    """Render one image per TCP pose and write them with a poses file.

    Layout (what ``weld calibrate hand-eye --poses DIR/poses.yaml`` reads)::

        DIR/poses.yaml        poses: [{tcp: [X, Y, Z, A, B, C], image: img_000.png}, ...]
        DIR/img_000.png ...

    Args:
        directory: Folder to write (created).
        camera: Renderer with the target.
        hand_eye: TRUE gHe, mm.
        tcp_poses: TRUE TCP poses in base (bHg), mm.
        rng: Sensor-noise generator.
        reported_tcp_poses: The poses the controller reports (with its errors);
            default the true ones.

    Returns:
        Path of the poses file.
    """
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    reported = reported_tcp_poses if reported_tcp_poses is not None else tcp_poses
    rows = []
    for index, (true_pose, told_pose) in enumerate(zip(tcp_poses, reported)):
        name = f'img_{index:03d}.png'
        cv2.imwrite(str(folder / name), camera.render_at_tcp(true_pose, hand_eye, rng))
        rows.append({'tcp': [round(float(v), 6) for v in told_pose.to_kuka()], 'image': name})
    path = folder / 'poses.yaml'
    write_text_atomic(path, '# TCP poses (bHg, KUKA X Y Z mm, A B C deg) and the images taken '
                      'there\n' + yaml.safe_dump({'poses': rows}, sort_keys=False,
                                                 default_flow_style=None))
    return path
