"""Message <-> numpy conversions: round trips and clear errors on bad messages."""

import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2, PointField

from weld_core.conversions import (ConversionError, array_to_image, camera_info_to_intrinsics,
                                   image_to_array, intrinsics_to_camera_info, msg_to_point,
                                   msg_to_pose, point_to_msg, pointcloud2_to_profile,
                                   pose_to_msg, profile_to_pointcloud2, seconds_to_stamp,
                                   stamp_to_seconds)
from weld_core.frames import Pose


def test_pose_round_trip_converts_mm_to_m():
    pose = Pose.from_kuka(370.05, 218.8, -21.65, -1.24, 2.39, -1.78)
    msg = pose_to_msg(pose)
    assert msg.position.x == pytest.approx(0.37005)
    back = msg_to_pose(msg)
    np.testing.assert_allclose(back.to_matrix(), pose.to_matrix(), atol=1e-9)
    np.testing.assert_allclose(msg_to_point(point_to_msg(np.array([1.0, 2.0, 3.0]))), [1, 2, 3])


def test_invalid_quaternion_is_a_conversion_error():
    msg = pose_to_msg(Pose())
    msg.orientation.w = 0.0
    with pytest.raises(ConversionError, match='quaternion'):
        msg_to_pose(msg)


def test_stamp_round_trip():
    assert stamp_to_seconds(seconds_to_stamp(12.345678901)) == pytest.approx(12.345678901,
                                                                             abs=1e-9)


def test_profile_round_trip_in_the_driver_layout():
    x = np.linspace(-40.0, 40.0, 1280)
    z = 250.0 + 0.1 * np.sin(x)
    z[10] = np.nan
    x[20] = np.inf
    msg = profile_to_pointcloud2(x, z, seconds_to_stamp(1.0))
    assert (msg.height, msg.width, msg.point_step, msg.header.frame_id) == \
        (1, 1280, 32, 'scancontrol')
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'intensity']
    raw = np.frombuffer(bytes(msg.data), dtype=np.float32).reshape(1280, 8)
    # the driver's invalid point: z = +inf, x kept (inf only if not finite), y = 0
    assert np.isposinf(raw[10, 2]) and np.isposinf(raw[20, 0]) and np.isposinf(raw[20, 2])
    assert raw[10, 0] == np.float32(x[10] / 1000.0)
    assert (raw[:, 1] == 0.0).all() and msg.is_dense
    x2, z2 = pointcloud2_to_profile(msg)
    valid = np.isfinite(x) & np.isfinite(z)
    np.testing.assert_allclose(x2[valid], x[valid], atol=1e-4)
    np.testing.assert_allclose(z2[valid], z[valid], atol=1e-3)
    assert np.isnan(x2[~valid]).all() and np.isnan(z2[~valid]).all()


def test_packed_cloud_layout_is_read_by_offsets():
    points = np.array([[0.001, 0.0, 0.25], [0.002, 0.0, 0.26]], dtype=np.float32)
    msg = PointCloud2(height=1, width=2, point_step=12, row_step=24, is_dense=True)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, n in enumerate('xyz')]
    msg.data = points.tobytes()
    x, z = pointcloud2_to_profile(msg)
    np.testing.assert_allclose(x, [1.0, 2.0], atol=1e-4)
    np.testing.assert_allclose(z, [250.0, 260.0], atol=1e-3)


def test_bad_clouds_are_conversion_errors():
    msg = profile_to_pointcloud2(np.zeros(4), np.zeros(4), seconds_to_stamp(0.0))
    msg.data = msg.data[:-1]
    with pytest.raises(ConversionError, match='bytes'):
        pointcloud2_to_profile(msg)
    msg = profile_to_pointcloud2(np.zeros(4), np.zeros(4), seconds_to_stamp(0.0))
    msg.fields = msg.fields[:1]
    with pytest.raises(ConversionError, match="'z'"):
        pointcloud2_to_profile(msg)


def test_image_and_camera_info_round_trip():
    image = (np.arange(12 * 7 * 3) % 251).astype(np.uint8).reshape(12, 7, 3)
    msg = array_to_image(image, seconds_to_stamp(0.5))
    np.testing.assert_array_equal(image_to_array(msg), image)
    mono = image[:, :, 0].copy()
    np.testing.assert_array_equal(image_to_array(array_to_image(mono, seconds_to_stamp(0))), mono)
    msg.encoding = 'yuv422'
    with pytest.raises(ConversionError, match='encoding'):
        image_to_array(msg)
    k = np.array([[2359.7, 0, 1187.1], [0, 2358.2, 1031.5], [0, 0, 1]])
    d = np.array([-0.0775, 0.0987, 0.0, 0.0, -0.0093])
    info = intrinsics_to_camera_info(k, d, (2448, 2048), seconds_to_stamp(0))
    k2, d2, size = camera_info_to_intrinsics(info)
    np.testing.assert_allclose(k2, k)
    np.testing.assert_allclose(d2, d)
    assert size == (2448, 2048)
