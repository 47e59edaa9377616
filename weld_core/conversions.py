"""Message <-> numpy conversions shared by every node: the one place they live.

Messages are SI (m, rad, REP-103); the pure code is in mm and degrees. Each
function says which side it converts to. Package-specific messages (schedules,
groove features) convert in that package's own ``conversions`` module, built
on these.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose as PoseMsg, PoseStamped, Quaternion, Vector3
from sensor_msgs.msg import CameraInfo, Image, PointField, PointCloud2

from weld_core.errors import WeldError  # noqa: F401  (re-exported for callers)
from weld_core.frames import Pose
from weld_core.pointcloud import ConversionError, parse_profile_bytes
from weld_core.units import MM_PER_M




# --- time -----------------------------------------------------------------------

def stamp_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    """Seconds to builtin_interfaces/Time."""
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


# --- poses ----------------------------------------------------------------------

def pose_to_msg(pose: Pose) -> PoseMsg:
    """Pure Pose (mm) to geometry_msgs/Pose (m)."""
    p = pose.position_mm / MM_PER_M
    q = pose.quaternion_xyzw
    return PoseMsg(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                   orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                          w=float(q[3])))


def msg_to_pose(msg: PoseMsg) -> Pose:
    """geometry_msgs/Pose (m) to pure Pose (mm).

    Raises:
        ConversionError: The orientation is not a valid quaternion.
    """
    q = np.array([msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w])
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ConversionError(f'pose orientation {q.tolist()} is not a valid quaternion')
    position = np.array([msg.position.x, msg.position.y, msg.position.z]) * MM_PER_M
    return Pose(position, q)


def pose_to_stamped(pose: Pose, frame_id: str, stamp: Time) -> PoseStamped:
    """Pure Pose (mm) to geometry_msgs/PoseStamped (m)."""
    msg = PoseStamped(pose=pose_to_msg(pose))
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    return msg


def point_to_msg(point_mm: np.ndarray) -> Point:
    """A point in mm to geometry_msgs/Point (m)."""
    p = np.asarray(point_mm, dtype=float).reshape(3) / MM_PER_M
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def msg_to_point(msg: Point) -> np.ndarray:
    """geometry_msgs/Point (m) to a point in mm."""
    return np.array([msg.x, msg.y, msg.z]) * MM_PER_M


def vector_to_msg(vector: np.ndarray, scale: float = 1.0) -> Vector3:
    """A 3-vector to geometry_msgs/Vector3, multiplied by ``scale`` (e.g. 1e-3 for mm->m)."""
    v = np.asarray(vector, dtype=float).reshape(3) * scale
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def msg_to_vector(msg: Vector3, scale: float = 1.0) -> np.ndarray:
    """geometry_msgs/Vector3 to a 3-vector, multiplied by ``scale`` (e.g. 1e3 for m->mm)."""
    return np.array([msg.x, msg.y, msg.z]) * scale


# --- laser profiles -------------------------------------------------------------

_FLOAT32 = PointField.FLOAT32
# The scanCONTROL driver fills a pcl::PointXYZI cloud: x, y, z at 0/4/8,
# intensity at 16, 32 bytes per point (PCL's SSE padding).
_SCANCONTROL_FIELDS = (('x', 0), ('y', 4), ('z', 8), ('intensity', 16))
_SCANCONTROL_POINT_STEP = 32


def profile_to_pointcloud2(x_mm: np.ndarray, z_mm: np.ndarray, stamp: Time,
                           frame_id: str = 'scancontrol',
                           intensity: np.ndarray | None = None) -> PointCloud2:
    """A laser profile (mm) to PointCloud2 exactly as the scanCONTROL driver publishes it.

    Metres, float32 x/y/z/intensity, y = 0, height 1, width = points. As the
    public driver (sam-xl/scancontrol, ros2-devel, ``Profile2PointCloud``) does,
    an invalid point (NaN or inf in the input) gets z = +inf and keeps its x
    (+inf when x itself is not finite); y is always 0; ``is_dense`` is True,
    the default of the pcl::PointCloud the driver converts.

    Args:
        x_mm: Position across the laser line, mm (N,).
        z_mm: Distance from the sensor, mm (N,).
        stamp: Profile stamp.
        frame_id: Profiler frame.
        intensity: Optional intensities (N,); zeros by default.
    """
    x = np.asarray(x_mm, dtype=np.float64)
    z = np.asarray(z_mm, dtype=np.float64)
    if x.shape != z.shape or x.ndim != 1:
        raise ConversionError(f'profile x {x.shape} and z {z.shape} must be equal 1-D shapes')
    n = x.size
    invalid = ~(np.isfinite(x) & np.isfinite(z))
    buffer = np.zeros((n, _SCANCONTROL_POINT_STEP // 4), dtype=np.float32)
    buffer[:, 0] = np.where(np.isfinite(x), x / MM_PER_M, np.inf)
    buffer[:, 1] = 0.0
    buffer[:, 2] = np.where(invalid, np.inf, z / MM_PER_M)
    buffer[:, 4] = 0.0 if intensity is None else np.asarray(intensity, dtype=np.float32)
    msg = PointCloud2(height=1, width=n, is_bigendian=False, point_step=_SCANCONTROL_POINT_STEP,
                      row_step=_SCANCONTROL_POINT_STEP * n, is_dense=True)
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.fields = [PointField(name=name, offset=offset, datatype=_FLOAT32, count=1)
                  for name, offset in _SCANCONTROL_FIELDS]
    msg.data = buffer.tobytes()
    return msg


def pointcloud2_to_profile(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    """A profiler PointCloud2 (m) to profile arrays x and z in mm, NaN where invalid.

    Reads any float32 x/z layout by the field offsets (the driver's 32-byte
    PCL layout, or a packed 12/16-byte one).

    Raises:
        ConversionError: Missing x/z fields, a non-float32 type, or a data size
            that does not match width*height*point_step.
    """
    fields = {f.name: (f.offset, f.datatype) for f in msg.fields}
    return parse_profile_bytes(msg.data, fields, msg.width, msg.height, msg.point_step,
                               bool(msg.is_bigendian))


# --- camera ---------------------------------------------------------------------

_ENCODINGS = {'mono8': (np.uint8, 1), 'bgr8': (np.uint8, 3), 'rgb8': (np.uint8, 3),
              'mono16': (np.uint16, 1)}


def image_to_array(msg: Image) -> np.ndarray:
    """sensor_msgs/Image to a numpy array (H, W) or (H, W, 3); rgb8 is returned as BGR.

    Raises:
        ConversionError: Unsupported encoding or inconsistent size.
    """
    if msg.encoding not in _ENCODINGS:
        raise ConversionError(f'unsupported image encoding {msg.encoding!r} '
                              f'(supported: {sorted(_ENCODINGS)})')
    dtype, channels = _ENCODINGS[msg.encoding]
    itemsize = np.dtype(dtype).itemsize
    if msg.step < msg.width * channels * itemsize or len(msg.data) != msg.step * msg.height:
        raise ConversionError(f'image data {len(msg.data)} bytes does not match '
                              f'{msg.height} rows x step {msg.step}')
    rows = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)
    pixels = rows[:, :msg.width * channels * itemsize].copy().view(dtype)
    array = pixels.reshape(msg.height, msg.width, channels) if channels > 1 else \
        pixels.reshape(msg.height, msg.width)
    if msg.encoding == 'rgb8':
        array = array[:, :, ::-1].copy()
    return array


def array_to_image(array: np.ndarray, stamp: Time, frame_id: str = 'camera') -> Image:
    """A numpy image (H, W) mono8 or (H, W, 3) BGR to sensor_msgs/Image."""
    a = np.ascontiguousarray(array)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise ConversionError(f'image array {a.shape} {a.dtype}: need uint8 (H, W) or (H, W, 3)')
    msg = Image(height=a.shape[0], width=a.shape[1], encoding='mono8' if a.ndim == 2 else 'bgr8',
                is_bigendian=0, step=a.shape[1] * (1 if a.ndim == 2 else 3))
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.data = a.tobytes()
    return msg


def camera_info_to_intrinsics(msg: CameraInfo) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """sensor_msgs/CameraInfo to (K 3x3, distortion (k1, k2, p1, p2, k3), (width, height))."""
    k = np.array(msg.k, dtype=float).reshape(3, 3)
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ConversionError('camera_info has no calibration (fx or fy <= 0)')
    d = np.zeros(5)
    d[:min(5, len(msg.d))] = np.array(msg.d, dtype=float)[:5]
    return k, d, (int(msg.width), int(msg.height))


def intrinsics_to_camera_info(camera_matrix: np.ndarray, distortion: np.ndarray,
                              size: tuple[int, int], stamp: Time,
                              frame_id: str = 'camera') -> CameraInfo:
    """Intrinsics to sensor_msgs/CameraInfo (plumb_bob model)."""
    k = np.asarray(camera_matrix, dtype=float).reshape(3, 3)
    msg = CameraInfo(width=int(size[0]), height=int(size[1]), distortion_model='plumb_bob')
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.k = [float(v) for v in k.ravel()]
    msg.d = [float(v) for v in np.asarray(distortion, dtype=float).ravel()[:5]]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    p = np.zeros((3, 4))
    p[:3, :3] = k
    msg.p = [float(v) for v in p.ravel()]
    return msg
