"""Message conversions of the RSI bridge (SI on the ROS side, mm/deg in the pure code).

Built on :mod:`weld_core.conversions`; the only place in the package that
touches message types besides the node.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped

from weld_core.conversions import msg_to_vector, vector_to_msg
from weld_core.frames import kuka_abc_to_quaternion
from weld_core.units import MM_PER_M
from weld_interfaces.msg import PoseCorrection, RobotState, WelderIO
from weld_rsi_bridge.controller import ControllerSnapshot
from weld_rsi_bridge.errors import LimitError, MoveRejected
from weld_rsi_bridge.trajectory import WeaveSpec
from weld_rsi_bridge.welder_channels import WelderInputs, WelderOutputs


def frame_to_stamped(frame: tuple[float, ...], stamp: Time, frame_id: str = 'base') -> PoseStamped:
    """A KUKA frame (X, Y, Z mm, A, B, C deg) to PoseStamped (m, quaternion).

    Closed form (no matrices): it runs every RSI cycle.
    """
    qx, qy, qz, qw = kuka_abc_to_quaternion(frame[3], frame[4], frame[5])
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    position = msg.pose.position
    position.x, position.y, position.z = (frame[0] / MM_PER_M, frame[1] / MM_PER_M,
                                          frame[2] / MM_PER_M)
    orientation = msg.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = qx, qy, qz, qw
    return msg


def correction_from_msg(msg: PoseCorrection) -> tuple[np.ndarray, np.ndarray]:
    """PoseCorrection (m, rad about base X, Y, Z) to (translation mm, rotation vector deg)."""
    return (msg_to_vector(msg.translation, MM_PER_M),
            np.degrees(msg_to_vector(msg.rotation)))


def weave_from_goal(width_m: float, frequency_hz: float, pattern: str,
                    axis: np.ndarray) -> WeaveSpec | None:
    """MoveLinear weave fields (m, Hz, pattern, axis in base) to a WeaveSpec, None when width is 0."""
    if width_m == 0.0:
        return None
    norm = float(np.linalg.norm(axis))
    return WeaveSpec(width_mm=width_m * MM_PER_M, frequency_hz=frequency_hz,
                     pattern=pattern or 'sine',
                     axis=None if norm < 1e-12 else tuple(float(v) for v in axis))


def arc_from_goal(wire_feed_m_s: float, current_a: float, voltage_v: float) -> WelderOutputs:
    """MoveLinear arc fields (m/s, A, V) to the welder's outputs while the move welds.

    Raises:
        MoveRejected: A set-point that is not finite, or no wire feed.
    """
    _checked_setpoints(wire_feed_m_s, current_a, voltage_v, MoveRejected)
    if wire_feed_m_s <= 0.0:
        raise MoveRejected(f'arc set-points: a wire feed of {wire_feed_m_s} m/s: a move that '
                           'welds needs one > 0')
    return WelderOutputs(arc_on=True, gas=True, wire_feed_m_min=wire_feed_m_s * 60.0,
                         current_a=float(current_a), voltage_v=float(voltage_v))


def _checked_setpoints(wire_feed_m_s: float, current_a: float, voltage_v: float,
                       error: type[LimitError]) -> tuple[float, float, float]:
    values = (wire_feed_m_s, current_a, voltage_v)
    if not all(math.isfinite(v) and v >= 0.0 for v in values):
        raise error(f'welder set-points {values} (wire feed m/s, A, V) must be finite and '
                    'not negative')
    return values


def welder_outputs_from_request(request) -> WelderOutputs:
    """A SetWelderIO request (m/s, A, V) to the welder's outputs (wire feed in m/min).

    Raises:
        LimitError: A set-point that is not finite or negative.
    """
    wire_feed_m_s, current_a, voltage_v = _checked_setpoints(
        request.wire_feed_speed, request.current, request.voltage, LimitError)
    if request.arc_on and not (wire_feed_m_s > 0.0 and request.gas):
        raise LimitError('arc on needs gas and a wire feed > 0 (an arc without wire burns '
                         'the tip back)')
    return WelderOutputs(arc_on=bool(request.arc_on), gas=bool(request.gas),
                         wire_inch=bool(request.wire_inch), touch_sense=bool(request.touch_sense),
                         wire_feed_m_min=wire_feed_m_s * 60.0, current_a=float(current_a),
                         voltage_v=float(voltage_v))


def welder_io_to_msg(outputs: WelderOutputs, inputs: WelderInputs, stamp: Time) -> WelderIO:
    """The welder's outputs and inputs of a cycle to WelderIO (wire feed in m/s)."""
    msg = WelderIO(arc_on=outputs.arc_on, gas=outputs.gas, wire_inch=outputs.wire_inch,
                   touch_sense=outputs.touch_sense,
                   wire_feed_speed=outputs.wire_feed_m_min / 60.0, current=outputs.current_a,
                   voltage=outputs.voltage_v, arc_established=inputs.arc_established,
                   process_ready=inputs.process_ready, wire_touch=inputs.wire_touch)
    msg.header.stamp = stamp
    return msg


def state_to_msg(snapshot: ControllerSnapshot, stamp: Time, *, connected: bool, mode: str,
                 late_replies: int, malformed: int, foreign: int, fault: str) -> RobotState:
    """The controller snapshot and server counters to RobotState (m, rad)."""
    msg = RobotState(ipoc=snapshot.ipoc, robot_delay=max(0, snapshot.robot_delay),
                     late_replies=late_replies, malformed_packets=malformed,
                     foreign_packets=foreign, connected=connected,
                     rsi_active=connected and not snapshot.stopped, moving=snapshot.moving,
                     mode=mode, fault=fault)
    msg.header.stamp = stamp
    msg.header.frame_id = 'base'
    msg.correction_translation = vector_to_msg(np.array(snapshot.correction_mm), 1.0 / MM_PER_M)
    msg.correction_rotation = vector_to_msg(np.radians(snapshot.correction_rotvec_deg))
    return msg


def finite(value: float) -> float:
    """NaN-safe float for result fields (NaN stays NaN; kept for symmetry with the message)."""
    return float(value) if math.isfinite(value) else float('nan')
