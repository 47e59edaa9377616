"""Frames and transforms for the pure code: 4x4 homogeneous matrices, quaternions, KUKA A/B/C.

Conventions:

* Homogeneous transforms are 4x4 float arrays ``aHb`` mapping coordinates in
  frame ``b`` to frame ``a`` (the paper's notation: ``bHw = bHg @ gHe @ eHw``).
  Translations are in millimetres.
* Quaternions are ``(x, y, z, w)`` (the ROS and scipy order), unit norm.
* KUKA A, B, C are rotations about Z, Y, X in degrees:
  ``R = Rz(A) @ Ry(B) @ Rx(C)`` (intrinsic Z-Y'-X'').

scipy's :class:`~scipy.spatial.transform.Rotation` does the quaternion work;
the KUKA inverse is written out so that the gimbal-lock case (B = +/-90 deg) is
explicit and deterministic (C is set to 0 there and A takes the whole rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from weld_core.errors import GeometryError

# cos(B) below this is treated as gimbal lock (|B| within ~0.0003 deg of 90).
_GIMBAL_COS_EPS = 5e-6


def rotation_x(angle_deg: float) -> np.ndarray:
    """Rotation matrix about X.

    Args:
        angle_deg: Angle in degrees.

    Returns:
        3x3 rotation matrix.
    """
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle_deg: float) -> np.ndarray:
    """Rotation matrix about Y.

    Args:
        angle_deg: Angle in degrees.

    Returns:
        3x3 rotation matrix.
    """
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle_deg: float) -> np.ndarray:
    """Rotation matrix about Z.

    Args:
        angle_deg: Angle in degrees.

    Returns:
        3x3 rotation matrix.
    """
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def kuka_abc_to_matrix(a_deg: float, b_deg: float, c_deg: float) -> np.ndarray:
    """Rotation matrix of KUKA angles, ``Rz(A) @ Ry(B) @ Rx(C)``.

    Args:
        a_deg: A, rotation about Z in degrees.
        b_deg: B, rotation about Y in degrees.
        c_deg: C, rotation about X in degrees.

    Returns:
        3x3 rotation matrix.
    """
    return rotation_z(a_deg) @ rotation_y(b_deg) @ rotation_x(c_deg)


def matrix_to_kuka_abc(rotation: np.ndarray) -> tuple[float, float, float]:
    """KUKA angles of a rotation matrix, the inverse of :func:`kuka_abc_to_matrix`.

    A and C are in (-180, 180], B in [-90, 90]. At gimbal lock (B = +/-90 deg)
    only A - C (B = 90) or A + C (B = -90) is defined; C is then set to 0.

    Args:
        rotation: 3x3 rotation matrix (or the rotation block of a 4x4 transform).

    Returns:
        ``(A, B, C)`` in degrees.
    """
    r = np.asarray(rotation, dtype=float)[:3, :3]
    cos_b = float(np.hypot(r[0, 0], r[1, 0]))
    b = np.arctan2(-r[2, 0], cos_b)
    if cos_b > _GIMBAL_COS_EPS:
        a = np.arctan2(r[1, 0], r[0, 0])
        c = np.arctan2(r[2, 1], r[2, 2])
    else:
        # With C = 0 both B = +90 and B = -90 give r01 = -sin A, r11 = cos A.
        a = np.arctan2(-r[0, 1], r[1, 1])
        c = 0.0
    return float(np.degrees(a)), float(np.degrees(b)), float(np.degrees(c))


def homogeneous(rotation: np.ndarray, translation_mm: np.ndarray) -> np.ndarray:
    """Build a 4x4 homogeneous transform.

    Args:
        rotation: 3x3 rotation matrix.
        translation_mm: Translation (3,) in mm.

    Returns:
        4x4 transform.
    """
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = np.asarray(translation_mm, dtype=float).reshape(3)
    return transform


def invert_homogeneous(transform: np.ndarray) -> np.ndarray:
    """Invert a rigid 4x4 transform without a general matrix inverse.

    Args:
        transform: 4x4 rigid transform ``aHb``.

    Returns:
        ``bHa``.
    """
    rotation = transform[:3, :3]
    inverse = np.eye(4)
    inverse[:3, :3] = rotation.T
    inverse[:3, 3] = -rotation.T @ transform[:3, 3]
    return inverse


def quaternion_to_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion.

    Args:
        quaternion_xyzw: Quaternion ``(x, y, z, w)``; normalised here.

    Returns:
        3x3 rotation matrix.

    Raises:
        GeometryError: The quaternion has (near) zero norm.
    """
    q = np.asarray(quaternion_xyzw, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-12:
        raise GeometryError(f'invalid quaternion {q!r}: need 4 finite values, non-zero norm')
    return Rotation.from_quat(q).as_matrix()


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation matrix, with w >= 0.

    Args:
        rotation: 3x3 rotation matrix.

    Returns:
        Unit quaternion ``(x, y, z, w)``.
    """
    q = Rotation.from_matrix(np.asarray(rotation, dtype=float)[:3, :3]).as_quat()
    return -q if q[3] < 0 else q


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix (geodesic distance to identity).

    Args:
        rotation: 3x3 rotation matrix.

    Returns:
        Angle in degrees, in [0, 180].
    """
    cos_angle = (np.trace(np.asarray(rotation)[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0))))


@dataclass(frozen=True)
class Pose:
    """A rigid pose for the pure code: position in mm and a unit quaternion.

    Attributes:
        position_mm: Position (3,) in mm.
        quaternion_xyzw: Orientation ``(x, y, z, w)``, normalised on creation.
    """

    position_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quaternion_xyzw: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        position = np.asarray(self.position_mm, dtype=float).reshape(3)
        q = np.asarray(self.quaternion_xyzw, dtype=float).reshape(4)
        norm = math.sqrt(math.fsum(v * v for v in q.tolist()))   # np.linalg.norm: 5x slower
        if not np.all(np.isfinite(position)) or not math.isfinite(norm) or norm < 1e-12:
            raise GeometryError(f'invalid pose: position {position}, quaternion {q}')
        position.setflags(write=False)
        q = q / norm
        q.setflags(write=False)
        object.__setattr__(self, 'position_mm', position)
        object.__setattr__(self, 'quaternion_xyzw', q)

    @classmethod
    def from_matrix(cls, transform: np.ndarray) -> Pose:
        """Pose of a 4x4 transform (translation in mm)."""
        return cls(np.asarray(transform)[:3, 3], matrix_to_quaternion(np.asarray(transform)[:3, :3]))

    @classmethod
    def from_kuka(cls, x_mm: float, y_mm: float, z_mm: float,
                  a_deg: float, b_deg: float, c_deg: float) -> Pose:
        """Pose of a KUKA frame X, Y, Z (mm), A, B, C (deg)."""
        return cls(np.array([x_mm, y_mm, z_mm]),
                   matrix_to_quaternion(kuka_abc_to_matrix(a_deg, b_deg, c_deg)))

    @property
    def rotation(self) -> np.ndarray:
        """3x3 rotation matrix."""
        # the quaternion is unit and finite (checked on creation): the closed form, which
        # costs a tenth of a validated scipy conversion on the per-profile hot paths
        x, y, z, w = self.quaternion_xyzw.tolist()
        return np.array([
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)]])

    def to_matrix(self) -> np.ndarray:
        """4x4 homogeneous transform (translation in mm)."""
        return homogeneous(self.rotation, self.position_mm)

    def to_kuka(self) -> tuple[float, float, float, float, float, float]:
        """KUKA frame ``(X, Y, Z, A, B, C)`` in mm and degrees."""
        a, b, c = matrix_to_kuka_abc(self.rotation)
        x, y, z = (float(v) for v in self.position_mm)
        return x, y, z, a, b, c

    def inverse(self) -> Pose:
        """The inverse transform (quaternion with w >= 0, as :meth:`from_matrix` gives)."""
        x, y, z, w = self.quaternion_xyzw.tolist()
        q = [-x, -y, -z, w] if w >= 0.0 else [x, y, z, -w]
        return Pose(-(self.rotation.T @ self.position_mm), np.array(q))

    def __matmul__(self, other: Pose) -> Pose:
        """Compose: ``(aHb @ bHc) -> aHc`` (quaternion with w >= 0, as :meth:`from_matrix`)."""
        ax, ay, az, aw = self.quaternion_xyzw.tolist()
        bx, by, bz, bw = other.quaternion_xyzw.tolist()
        # Hamilton product a * b: the rotation aRb @ bRc
        q = [aw * bx + ax * bw + ay * bz - az * by,
             aw * by - ax * bz + ay * bw + az * bx,
             aw * bz + ax * by - ay * bx + az * bw,
             aw * bw - ax * bx - ay * by - az * bz]
        if q[3] < 0.0:
            q = [-v for v in q]
        return Pose(self.position_mm + self.rotation @ other.position_mm, np.array(q))

    def transform_points(self, points_mm: np.ndarray) -> np.ndarray:
        """Map points (N, 3) from this pose's child frame into its parent frame."""
        points = np.asarray(points_mm, dtype=float).reshape(-1, 3)
        return points @ self.rotation.T + self.position_mm

    def translation_error_mm(self, other: Pose) -> float:
        """Euclidean distance between the two positions, mm."""
        return float(np.linalg.norm(self.position_mm - other.position_mm))

    def rotation_error_deg(self, other: Pose) -> float:
        """Angle of the relative rotation between the two poses, degrees."""
        return rotation_angle_deg(self.rotation.T @ other.rotation)


def slerp_quaternion(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, fraction: float) -> np.ndarray:
    """Spherical linear interpolation between two unit quaternions, on the shorter arc.

    The closed form of scipy's ``Slerp`` for one pair at one fraction: building a
    ``Slerp`` costs ~0.1 ms, paid once per profile on the profilers' pose lookups.

    Args:
        q0_xyzw: Orientation at fraction 0, unit quaternion ``(x, y, z, w)``.
        q1_xyzw: Orientation at fraction 1, unit quaternion ``(x, y, z, w)``.
        fraction: Where between them, 0..1.

    Returns:
        The unit quaternion ``(x, y, z, w)`` at ``fraction``.
    """
    a = q0_xyzw.tolist()
    b = q1_xyzw.tolist()
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if dot < 0.0:                       # q and -q are one rotation: take the shorter arc
        b = [-v for v in b]
        dot = -dot
    if dot > 1.0 - 1e-9:                # nearly equal (< 0.005 deg): linear, normalised
        w0, w1 = 1.0 - fraction, fraction
    else:
        theta = math.acos(dot)
        sin_theta = math.sin(theta)
        w0 = math.sin((1.0 - fraction) * theta) / sin_theta
        w1 = math.sin(fraction * theta) / sin_theta
    q = [w0 * u + w1 * v for u, v in zip(a, b)]
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return np.array([v / norm for v in q])


def kuka_abc_to_quaternion(a_deg: float, b_deg: float, c_deg: float) -> tuple[float, float, float, float]:
    """Quaternion of KUKA angles in closed form, ``qz(A) * qy(B) * qx(C)``, with w >= 0.

    Same rotation as :func:`kuka_abc_to_matrix`, without building matrices:
    for paths that convert a pose every RSI cycle.

    Args:
        a_deg: A, rotation about Z in degrees.
        b_deg: B, rotation about Y in degrees.
        c_deg: C, rotation about X in degrees.

    Returns:
        Unit quaternion ``(x, y, z, w)``.
    """
    ha, hb, hc = (math.radians(v) * 0.5 for v in (a_deg, b_deg, c_deg))
    ca, sa, cb, sb, cc, sc = (math.cos(ha), math.sin(ha), math.cos(hb), math.sin(hb),
                              math.cos(hc), math.sin(hc))
    w = ca * cb * cc + sa * sb * sc
    x = ca * cb * sc - sa * sb * cc
    y = ca * sb * cc + sa * cb * sc
    z = sa * cb * cc - ca * sb * sc
    return (-x, -y, -z, -w) if w < 0 else (x, y, z, w)
