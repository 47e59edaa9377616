"""weld_core.pose_buffer: the pose at a stamp, bounded memory."""
import numpy as np
import pytest

from weld_core.frames import Pose
from weld_core.pose_buffer import PoseBuffer, PoseInterpolationError


def test_interpolates_within_and_holds_just_outside_the_span():
    buffer = PoseBuffer(max_extrapolation_s=0.01)
    with pytest.raises(PoseInterpolationError, match='no robot pose'):
        buffer.at(1.0)
    buffer.add(1.0, Pose.from_kuka(0, 0, 0, 0, 0, 0))
    buffer.add(2.0, Pose.from_kuka(10, 20, 30, 40, 0, 0))
    mid = buffer.at(1.25)
    np.testing.assert_allclose(mid.position_mm, [2.5, 5.0, 7.5])
    assert mid.to_kuka()[3] == pytest.approx(10.0)
    assert buffer.at(2.005).position_mm[0] == pytest.approx(10.0)
    with pytest.raises(PoseInterpolationError, match='outside'):
        buffer.at(2.5)
    assert buffer.at(2.5, tolerance_s=1.0).position_mm[0] == pytest.approx(10.0)


def test_capacity_and_discard_keep_what_later_stamps_need():
    buffer = PoseBuffer(capacity=3)
    for k in range(5):
        buffer.add(float(k), Pose(np.array([float(k), 0.0, 0.0])))
    assert len(buffer) == 3 and buffer.earliest_stamp_s == 2.0 and buffer.latest_stamp_s == 4.0
    buffer.discard_before(3.5)
    assert buffer.earliest_stamp_s == 3.0          # the pose before 3.5 stays
    assert buffer.at(3.5).position_mm[0] == pytest.approx(3.5)
    buffer.add(3.2, Pose(np.array([100.0, 0.0, 0.0])))     # late: sorted in
    assert buffer.at(3.2).position_mm[0] == pytest.approx(100.0)
    buffer.clear()
    assert len(buffer) == 0 and buffer.latest_stamp_s == -np.inf
