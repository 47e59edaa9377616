"""Synthetic camera images with known truth: markers and checkerboards on a plane.

A pinhole camera with plumb_bob distortion renders planar textures (a QR code,
an ArUco marker, a checkerboard) placed by a pose in the optical frame. Tests
and benchmarks use it to know the true corners and poses; the algorithms never
see the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from weld_localization.fiducials import aruco_dictionary, make_payload


@dataclass(frozen=True)
class PlanarTexture:
    """A flat printed texture and where its pixels lie on the plane.

    Attributes:
        image: (H, W) uint8 texture.
        mm_per_px: Size of one texture pixel on the plane, mm.
        origin_px: Texture coordinates (col, row, pixel-centre convention) of the
            plane frame's origin.
        x_axis: Texture direction of +X of the plane frame: ``'down'`` (the
            marker convention: X down the code's left edge, Y along its top
            edge) or ``'right'`` (X right, Y down, the checkerboard convention).
    """

    image: np.ndarray
    mm_per_px: float
    origin_px: tuple[float, float]
    x_axis: str = 'down'

    def plane_from_texture(self) -> np.ndarray:
        """3x3 affine map from texture pixel (col, row, 1) to plane (x_mm, y_mm, 1)."""
        s, (c0, r0) = self.mm_per_px, self.origin_px
        if self.x_axis == 'down':
            return np.array([[0, s, -s * r0], [s, 0, -s * c0], [0, 0, 1]], dtype=float)
        return np.array([[s, 0, -s * c0], [0, s, -s * r0], [0, 0, 1]], dtype=float)


def qr_texture(sequence_number: int, name: str = '', marker_size_mm: float = 60.1,
               module_px: int = 16, quiet_modules: int = 4,
               payload: str | None = None) -> PlanarTexture:
    """A QR code with a joint payload; the plane origin is its top-left corner (W1).

    Args:
        sequence_number: Joint sequence number for the payload.
        name: Optional joint name.
        marker_size_mm: Edge of the dark symbol, mm.
        module_px: Texture pixels per module.
        quiet_modules: White border width in modules.
        payload: Raw payload text instead of the joint payload.
    """
    code = cv2.QRCodeEncoder.create().encode(payload if payload is not None
                                             else make_payload(sequence_number, name))
    dark_rows = np.nonzero((code == 0).any(axis=1))[0]
    symbol = code[dark_rows[0]:dark_rows[-1] + 1, dark_rows[0]:dark_rows[-1] + 1]
    modules = symbol.shape[0]
    symbol = np.pad(symbol, quiet_modules, constant_values=255)
    image = cv2.resize(symbol, None, fx=module_px, fy=module_px, interpolation=cv2.INTER_NEAREST)
    edge = quiet_modules * module_px - 0.5  # pixel edge of the first dark pixel
    return PlanarTexture(image=image, mm_per_px=marker_size_mm / (modules * module_px),
                         origin_px=(edge, edge))


def aruco_texture(marker_id: int, marker_size_mm: float = 60.1, dictionary: str = 'DICT_4X4_50',
                  px: int = 240, quiet_fraction: float = 0.25) -> PlanarTexture:
    """An ArUco/AprilTag marker; the plane origin is its top-left outer corner (W1)."""
    marker = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), marker_id, px)
    pad = int(round(quiet_fraction * px))
    image = np.pad(marker, pad, constant_values=255)
    return PlanarTexture(image=image, mm_per_px=marker_size_mm / px,
                         origin_px=(pad - 0.5, pad - 0.5))


def checkerboard_texture(columns: int, rows: int, square_mm: float,
                         square_px: int = 40) -> PlanarTexture:
    """A checkerboard with ``columns x rows`` inner corners (OpenCV's count).

    The plane origin is the first inner corner; X runs right, Y down (the
    order of OpenCV's object points ``(i*square, j*square, 0)``).
    """
    squares = np.indices((rows + 1, columns + 1)).sum(axis=0) % 2
    board = np.where(squares == 0, 0, 255).astype(np.uint8)
    board = cv2.resize(board, None, fx=square_px, fy=square_px, interpolation=cv2.INTER_NEAREST)
    margin = square_px
    image = np.pad(board, margin, constant_values=255)
    corner = margin + square_px - 0.5
    return PlanarTexture(image=image, mm_per_px=square_mm / square_px,
                         origin_px=(corner, corner), x_axis='right')


class PinholeRenderer:
    """Renders planar textures into a camera image (pinhole + plumb_bob distortion).

    Args:
        camera_matrix: 3x3 intrinsics K.
        distortion: (k1, k2, p1, p2, k3).
        size: Image ``(width, height)`` in px.
    """

    def __init__(self, camera_matrix: np.ndarray, distortion: np.ndarray,
                 size: tuple[int, int]) -> None:
        self.camera_matrix = np.asarray(camera_matrix, dtype=float)
        self.distortion = np.asarray(distortion, dtype=float).reshape(-1)
        self.size = (int(size[0]), int(size[1]))
        self._ideal: np.ndarray | None = None

    def _ideal_pixels(self) -> np.ndarray | None:
        """For each distorted image pixel, the ideal (undistorted) pixel; None without distortion."""
        if not np.any(self.distortion):
            return None
        if self._ideal is None:
            w, h = self.size
            grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float32),
                                        np.arange(h, dtype=np.float32)), axis=-1)
            ideal = cv2.undistortPoints(
                grid.reshape(-1, 1, 2), self.camera_matrix, self.distortion, R=np.eye(3),
                P=self.camera_matrix,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-6))
            self._ideal = ideal.reshape(h, w, 2)
        return self._ideal

    def render(self, placements: list[tuple[PlanarTexture, np.ndarray]],
               background: int = 120, noise_sigma: float = 2.0, blur_sigma_px: float = 0.7,
               seed: int | None = 0) -> np.ndarray:
        """Render textures placed by plane poses into an 8-bit grey image.

        Args:
            placements: ``(texture, eHp)`` pairs, eHp the 4x4 pose of the
                texture's plane frame in the optical frame (mm).
            background: Grey level of the scene behind the textures.
            noise_sigma: Gaussian pixel noise, grey levels.
            blur_sigma_px: Optical blur, px (0: none).
            seed: Noise seed.

        Returns:
            (H, W) uint8 image.
        """
        w, h = self.size
        image = np.full((h, w), float(background), dtype=np.float32)
        ideal = self._ideal_pixels()
        for texture, pose in placements:
            pose = np.asarray(pose, dtype=float)
            plane_to_image = self.camera_matrix @ pose[:3][:, [0, 1, 3]]
            texture_to_image = plane_to_image @ texture.plane_from_texture()
            image_to_texture = np.linalg.inv(texture_to_image)
            if ideal is None:
                grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float64),
                                            np.arange(h, dtype=np.float64)), axis=-1)
            else:
                grid = ideal.astype(np.float64)
            homogeneous_px = grid @ image_to_texture[:, :2].T + image_to_texture[:, 2]
            in_front = homogeneous_px[..., 2] > 0
            with np.errstate(divide='ignore', invalid='ignore'):
                map_x = np.where(in_front, homogeneous_px[..., 0] / homogeneous_px[..., 2], -1e6)
                map_y = np.where(in_front, homogeneous_px[..., 1] / homogeneous_px[..., 2], -1e6)
            texture_f = texture.image.astype(np.float32)
            mask_src = np.ones_like(texture_f)
            sampled = cv2.remap(texture_f, map_x.astype(np.float32), map_y.astype(np.float32),
                                cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            coverage = cv2.remap(mask_src, map_x.astype(np.float32), map_y.astype(np.float32),
                                 cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            image = image * (1.0 - coverage) + sampled
        if blur_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), blur_sigma_px)
        if noise_sigma > 0:
            rng = np.random.default_rng(seed)
            image = image + rng.normal(0.0, noise_sigma, image.shape).astype(np.float32)
        return np.clip(np.round(image), 0, 255).astype(np.uint8)

    def project(self, points_mm: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Project plane-frame points (N, 3) placed by eHp into distorted pixels (N, 2)."""
        pose = np.asarray(pose, dtype=float)
        rvec, _ = cv2.Rodrigues(pose[:3, :3])
        pixels, _ = cv2.projectPoints(np.asarray(points_mm, dtype=float).reshape(-1, 1, 3),
                                      rvec, pose[:3, 3], self.camera_matrix, self.distortion)
        return pixels.reshape(-1, 2)


def look_at_marker(distance_mm: float, tilt_x_deg: float = 0.0, tilt_y_deg: float = 0.0,
                   spin_deg: float = 0.0, offset_mm: tuple[float, float] = (0.0, 0.0),
                   marker_size_mm: float = 60.1) -> np.ndarray:
    """eHw for a marker facing the camera: its centre on the optical axis (plus offset).

    The marker's Z points back toward the camera; ``spin_deg`` turns it about
    its normal, the tilts lean it about its own X and Y.

    Returns:
        4x4 eHw (mm).
    """
    from weld_core.frames import homogeneous, rotation_x, rotation_y, rotation_z
    # facing the camera: marker Z = -camera Z
    facing = rotation_x(180.0)
    rotation = facing @ rotation_z(spin_deg) @ rotation_x(tilt_x_deg) @ rotation_y(tilt_y_deg)
    half = marker_size_mm / 2.0
    centre = np.array([offset_mm[0], offset_mm[1], distance_mm])
    origin = centre - rotation @ np.array([half, half, 0.0])
    return homogeneous(rotation, origin)
