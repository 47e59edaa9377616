"""The eye-in-hand camera: renders the scene at a true camera pose with the true intrinsics.

Rendering (cv2 only, cheap enough for a 5 MP frame):

1. An ideal pinhole image, larger than the sensor by a margin, is drawn
   plane by plane: the table, each plate's top surface, the bevels, the backing
   seen through the gap, and each QR label. A plane's texture goes in with the
   homography ``K [r1 r2 t]`` of that plane, warped only into the bounding box
   of its projection, and is cut to the plane's polygon.
2. Lens distortion: one remap with maps precomputed at start-up, which give
   for every distorted pixel the ideal pixel it sees
   (``cv2.undistortPoints`` of the pixel grid), so the frame obeys exactly the
   plumb_bob model of the true intrinsics, as ``cv2.projectPoints`` does.
3. Optical blur (Gaussian) and sensor noise (Gaussian, in grey levels).

Pixel convention: OpenCV's, integer coordinates at pixel centres. A texture's
texel (i, j) covers the plane square centred at ((j + 0.5) s, (i + 0.5) s).

Shading is Lambertian under a light along the optical axis (a ring light),
so bevels are darker than the top surfaces. Deposited beads are not drawn
(the camera is used before welding, for localisation).

The QR texture: the symbol from ``segno`` (error correction M), with its
quiet zone of 4 modules on a white label; the symbol's top-left finder corner
is W1, the top-right W2, the bottom-right W3, the bottom-left W4 (the order
``cv2.QRCodeDetector`` reports), so that image columns of the symbol run along
+Y of {W} and rows along +X.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import segno

from weld_core.frames import Pose
from weld_localization.calibration_views import CheckerboardTarget
from weld_sim.calibration import CameraIntrinsics
from weld_sim.scene import Joint, Scene

QUIET_ZONE_MODULES = 4


@dataclass(frozen=True)
class CameraSpec:
    """Render settings.

    Attributes:
        blur_sigma_px: Optical blur, Gaussian sigma, px (0: none).
        noise_sigma: Sensor noise, grey levels (0: none).
        px_per_module: QR texture resolution, texels per module.
        color: Render BGR (True) or mono (False).
        near_mm: Planes with a corner closer than this to the camera are skipped, mm.
    """

    blur_sigma_px: float = 0.8
    noise_sigma: float = 2.0
    px_per_module: int = 12
    color: bool = False
    near_mm: float = 20.0


def qr_texture(payload: str, px_per_module: int) -> tuple[np.ndarray, int]:
    """The QR label image (white quiet zone included) and the symbol's module count.

    Args:
        payload: Text to encode.
        px_per_module: Texels per module.
    """
    code = segno.make_qr(payload, error='m')
    matrix = np.array([[1 if v else 0 for v in row] for row in code.matrix], dtype=np.uint8)
    modules = matrix.shape[0]
    padded = np.pad(matrix, QUIET_ZONE_MODULES, constant_values=0)
    image = np.where(padded > 0, 20, 235).astype(np.uint8)
    image = np.kron(image, np.ones((px_per_module, px_per_module), dtype=np.uint8))
    return image, modules


def _texture(rng: np.random.Generator, size: tuple[int, int], mean: float, sigma: float,
             smooth_px: float) -> np.ndarray:
    noise = rng.normal(0.0, 1.0, size).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), smooth_px)
    noise *= sigma / max(float(noise.std()), 1e-6)
    return np.clip(mean + noise, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class _Plane:
    origin_mm: np.ndarray        # plane point of texel (0, 0)'s corner, base frame
    col_axis: np.ndarray         # unit vector along texture columns (base)
    row_axis: np.ndarray         # unit vector along texture rows (base)
    size_mm: tuple[float, float]   # (along columns, along rows)
    texture: np.ndarray
    normal: np.ndarray


def target_print_plane(target: CheckerboardTarget, px_per_square: int = 24) -> _Plane:
    """The printed face of a checkerboard as a textured plane (its pose in base)."""
    pose = target.pose_in_base
    edge = target.square_mm + target.margin_mm
    size = ((target.columns + 1) * target.square_mm + 2 * target.margin_mm,
            (target.rows + 1) * target.square_mm + 2 * target.margin_mm)
    return _Plane(pose.transform_points(np.array([[-edge, -edge, 0.0]]))[0],
                  pose.rotation[:, 0], pose.rotation[:, 1], size, target.texture(px_per_square),
                  pose.rotation[:, 2])


class CameraRenderer:
    """Renders frames of one scene with one camera's true intrinsics.

    Args:
        scene: The simulated scene (truth).
        intrinsics: TRUE camera intrinsics.
        spec: Render settings.
        seed: Seed of the textures (the per-frame noise takes an rng in render()).
    """

    def __init__(self, scene: Scene, intrinsics: CameraIntrinsics,
                 spec: CameraSpec | None = None, seed: int = 0) -> None:
        self.scene = scene
        self.intrinsics = intrinsics
        self.spec = spec or CameraSpec()
        rng = np.random.default_rng(seed)
        self._build_maps()
        self._planes = self._build_planes(rng)

    # --- set-up --------------------------------------------------------------------

    def _build_maps(self) -> None:
        cam = self.intrinsics
        w, h = cam.width, cam.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pts, cam.camera_matrix, cam.dist_coeffs,
                                    P=cam.camera_matrix).reshape(h, w, 2)
        margin_x = int(math.ceil(max(0.0, -ideal[..., 0].min(), ideal[..., 0].max() - w))) + 4
        margin_y = int(math.ceil(max(0.0, -ideal[..., 1].min(), ideal[..., 1].max() - h))) + 4
        self._margin = (margin_x, margin_y)
        self._ideal_size = (w + 2 * margin_x, h + 2 * margin_y)
        k = cam.camera_matrix.copy()
        k[0, 2] += margin_x
        k[1, 2] += margin_y
        self._k_ideal = k
        self._map_x = (ideal[..., 0] + margin_x).astype(np.float32)
        self._map_y = (ideal[..., 1] + margin_y).astype(np.float32)

    def _build_planes(self, rng: np.random.Generator) -> list[_Plane]:
        planes: list[_Plane] = []
        # table: a large plane under everything
        centre = np.mean([j.seam_pose.position_mm for j in self.scene.joints], axis=0)
        side = 1500.0
        origin = np.array([centre[0] - side / 2, centre[1] - side / 2, self.scene.table_z_mm])
        planes.append(_Plane(origin, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]),
                             (side, side), _texture(rng, (1500, 1500), 60, 12, 2.0),
                             np.array([0.0, 0.0, 1.0])))
        for joint in self.scene.joints:
            planes.extend(self._joint_planes(joint, rng))
        if self.scene.calibration_target is not None:
            # lying on the table (painter's order: after it)
            planes.append(target_print_plane(self.scene.calibration_target))
        return planes

    def _joint_planes(self, joint: Joint, rng: np.random.Generator) -> list[_Plane]:
        g = joint.groove
        pose = joint.seam_pose
        r = pose.rotation
        t, m, w, length = g.thickness_mm, g.misalignment_mm, joint.plate_width_mm, g.length_mm
        out = []

        def plane_from(p0_s, col_s, row_vec_s, col_len, row_len, mean, tex_px_per_mm=2.0):
            col = np.asarray(col_s, dtype=float)
            row = np.asarray(row_vec_s, dtype=float)
            col_base, row_base = r @ col, r @ row
            normal = np.cross(row_base, col_base)
            normal = -normal if normal[2] < 0 else normal
            tex = _texture(rng, (max(2, int(row_len * tex_px_per_mm)),
                                 max(2, int(col_len * tex_px_per_mm))), mean, 10, 1.2)
            return _Plane(pose.transform_points(np.asarray(p0_s)[None])[0], col_base, row_base,
                          (col_len, row_len), tex, normal)

        # the gap taper is drawn with the mean gap (sub-pixel at this distance)
        gap = (g.root_gap_mm + (g.root_gap_end_mm if g.root_gap_end_mm is not None
                                else g.root_gap_mm)) / 2.0
        half = gap / 2.0
        left_edge = -half - (t - g.root_face_mm) * g.bevel_slope
        right_edge = half + (t - g.root_face_mm) * g.bevel_slope
        # plate tops: columns along the seam (+Y of S), rows across (+X of S)
        out.append(plane_from([-w, 0, t], [0, 1, 0], [1, 0, 0], length, left_edge + w, 150))
        out.append(plane_from([right_edge, 0, t + m], [0, 1, 0], [1, 0, 0], length,
                              w - right_edge, 150))
        # bevels
        bevel = math.hypot(t - g.root_face_mm, (t - g.root_face_mm) * g.bevel_slope)
        d_left = np.array([-half - left_edge, 0.0, g.root_face_mm - t]) / bevel
        out.append(plane_from([left_edge, 0, t], [0, 1, 0], d_left, length, bevel, 150))
        d_right = np.array([right_edge - half, 0.0, t + m - (m + g.root_face_mm)]) / bevel
        out.append(plane_from([half, 0, m + g.root_face_mm], [0, 1, 0], d_right, length,
                              bevel, 150))
        # the backing seen through the gap (dark)
        if gap > 0.05:
            out.append(plane_from([-half, 0, 0], [0, 1, 0], [1, 0, 0], length, gap, 35))
        # the QR label (with quiet zone) on {W}
        image, modules = qr_texture(joint.qr_payload, self.spec.px_per_module)
        module_mm = joint.qr_edge_mm / modules
        quiet = QUIET_ZONE_MODULES * module_mm
        w_pose = joint.qr_pose()
        wr = w_pose.rotation
        label_origin = w_pose.transform_points(np.array([[-quiet, -quiet, 0.02]]))[0]
        label = joint.qr_edge_mm + 2 * quiet
        # symbol columns along +Y of {W}, rows along +X of {W}
        out.append(_Plane(label_origin, wr[:, 1], wr[:, 0], (label, label), image, wr[:, 2]))
        return out

    # --- rendering -------------------------------------------------------------------

    def render(self, camera_pose: Pose, rng: np.random.Generator | None = None) -> np.ndarray:
        """One frame at a true camera pose.

        Args:
            camera_pose: Camera optical frame in base (mm): z forward, x right, y down.
            rng: Noise generator (None: no sensor noise).

        Returns:
            (H, W) uint8 mono, or (H, W, 3) BGR when ``spec.color``.
        """
        e_h_b = camera_pose.inverse().to_matrix()
        ideal = np.zeros((self._ideal_size[1], self._ideal_size[0]), dtype=np.uint8)
        view = e_h_b[:3, :3].T @ np.array([0.0, 0.0, 1.0])       # optical axis in base
        for plane in self._planes:
            self._draw_plane(ideal, plane, e_h_b, view)
        frame = cv2.remap(ideal, self._map_x, self._map_y, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if self.spec.blur_sigma_px > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), self.spec.blur_sigma_px)
        if rng is not None and self.spec.noise_sigma > 0:
            noise = rng.normal(0.0, self.spec.noise_sigma, frame.shape).astype(np.float32)
            frame = np.clip(frame.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        if self.spec.color:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        return frame

    def _draw_plane(self, image: np.ndarray, plane: _Plane, e_h_b: np.ndarray,
                    view: np.ndarray) -> None:
        rot, trans = e_h_b[:3, :3], e_h_b[:3, 3]
        o = rot @ plane.origin_mm + trans
        c = rot @ plane.col_axis
        r = rot @ plane.row_axis
        corners = np.array([o, o + c * plane.size_mm[0], o + c * plane.size_mm[0]
                            + r * plane.size_mm[1], o + r * plane.size_mm[1]])
        if np.any(corners[:, 2] < self.spec.near_mm):
            return
        k = self._k_ideal
        proj = corners @ k.T
        px = proj[:, :2] / proj[:, 2:3]
        h_img, w_img = image.shape
        x0, y0 = np.floor(px.min(axis=0)).astype(int)
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 1
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, w_img), min(y1, h_img)
        if x1 <= x0 or y1 <= y0:
            return
        tex = plane.texture
        rows, cols = tex.shape
        sc = plane.size_mm[0] / cols
        sr = plane.size_mm[1] / rows
        # texel (col j, row i) centre -> plane point -> ideal pixel
        tex_to_plane = np.array([[sc, 0.0, 0.5 * sc], [0.0, sr, 0.5 * sr], [0.0, 0.0, 1.0]])
        plane_to_img = k @ np.stack([c, r, o], axis=1)
        homography = plane_to_img @ tex_to_plane
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        warped = cv2.warpPerspective(tex, shift @ homography, (x1 - x0, y1 - y0),
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        shade = float(np.clip(abs(plane.normal @ view), 0.15, 1.0))
        if shade < 0.999:
            warped = cv2.convertScaleAbs(warped, alpha=shade)
        mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
        poly = np.round((px - [x0, y0]) * 16).astype(np.int32)
        # sub-pixel polygon, hard edge: the blur of the optics softens it later
        cv2.fillConvexPoly(mask, poly, 1, lineType=cv2.LINE_8, shift=4)
        np.copyto(image[y0:y1, x0:x1], warped, where=mask.view(bool))

    def project_points(self, camera_pose: Pose, points_base_mm: np.ndarray) -> np.ndarray:
        """Where points appear in a frame (true pinhole + distortion, cv2.projectPoints).

        Args:
            camera_pose: Camera optical frame in base, mm.
            points_base_mm: (N, 3) points in base, mm.

        Returns:
            (N, 2) pixel coordinates.
        """
        e_h_b = camera_pose.inverse().to_matrix()
        rvec, _ = cv2.Rodrigues(e_h_b[:3, :3])
        pix, _ = cv2.projectPoints(np.asarray(points_base_mm, dtype=np.float64).reshape(-1, 1, 3),
                                   rvec, e_h_b[:3, 3], self.intrinsics.camera_matrix,
                                   self.intrinsics.dist_coeffs)
        return pix.reshape(-1, 2)
