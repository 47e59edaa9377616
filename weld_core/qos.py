"""The QoS profiles of the graph, named once.

* :data:`SENSOR_QOS`: laser profiles and images (best effort, keep last 10).
* :data:`LATCHED_QOS`: latched state (calibration, joints, schedules, ground
  truth): reliable, transient local, depth 1, so a late subscriber still gets it.
* :data:`COMMAND_QOS`: commands and sensor corrections: reliable, keep last 100,
  so none is dropped.
* :data:`STATE_QOS`: high-rate state (TCP pose, robot state, job status):
  reliable, keep last 10.
* :data:`RECORD_QOS`: a latched history (one record per joint of a job):
  reliable, transient local, keep last 100.
* :data:`CLOCK_QOS`: the simulated ``/clock`` (keep last 1, best effort, as
  rclpy's TimeSource subscribes).
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

SENSOR_QOS = qos_profile_sensor_data

LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

RECORD_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# /clock as rclcpp::ClockQoS and rclpy's TimeSource expect it: keep last 1, best effort.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
