"""A checkerboard calibration target as the simulated eye-in-hand camera sees it.

Camera and hand-eye calibration are commissioned from checkerboard images; to
test them end to end the simulator renders such images with the TRUE camera
(``weld_sim.calibration``) through the same pipeline as the scene camera
(``weld_sim.camera_model``: ideal pinhole canvas, one remap through the
plumb_bob maps, Lambertian shading, blur, noise), and writes them with the TCP
poses they were taken at in the layout ``weld calibrate hand-eye`` reads. The
board and the views are :mod:`weld_localization.calibration_views`'s (the real
cell's); a scene's ``calibration_target`` puts the same board into the
simulated cell's own camera.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from weld_core.frames import Pose
from weld_localization.calibration_views import (BLACK, WHITE, CheckerboardTarget, look_at,
                                                viewing_camera_poses)
from weld_localization.hand_eye import write_pose_file
from weld_sim.calibration import CameraIntrinsics
from weld_sim.camera_model import CameraRenderer, CameraSpec, _Plane, target_print_plane

__all__ = ['BLACK', 'WHITE', 'CheckerboardTarget', 'TargetCamera', 'binned_camera', 'look_at',
           'viewing_camera_poses', 'write_hand_eye_dataset']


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
        # table 2 mm behind the print (along +Z of {T})
        side = 560.0   # small enough that no corner is behind a tilted camera (plane culled)
        centre = t.centre_in_base_mm() + 2.0 * normal
        table_origin = centre - side / 2 * (x_axis + y_axis)
        noise = rng.normal(0.0, 1.0, (600, 600)).astype(np.float32)
        noise = cv2.GaussianBlur(noise, (0, 0), 2.0)
        table = np.clip(70 + noise * (12 / max(float(noise.std()), 1e-6)), 0, 255).astype(np.uint8)
        return [_Plane(table_origin, x_axis, y_axis, (side, side), table, normal),
                target_print_plane(t, px_per_square)]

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
        rows.append((told_pose, name))
    return write_pose_file(folder / 'poses.yaml', rows)
