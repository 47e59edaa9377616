"""The QoS profiles of the graph, named once.

* :data:`SENSOR_QOS`: laser profiles and their features: reliable, keep last
  100 (50 ms of a 2 kHz profiler, so that a subscriber's executor busy for a
  moment loses none). Best effort drops profiles on a loaded machine, and a
  scan that misses one measures another groove. The profile topic's publishers
  and subscribers take ``QoSOverridingOptions.with_default_policies()``, so a
  driver that only offers best effort is matched with
  ``qos_overrides./scancontrol_pointcloud.subscription.reliability:=best_effort``.
* :data:`IMAGE_QOS`: camera frames: reliable, keep last 2. A 5 MP mono8 frame is
  5 MB, about 80 UDP fragments; with best effort one lost fragment loses the
  frame. Publishers and subscribers of images take
  ``QoSOverridingOptions.with_default_policies()``, so a camera driver that
  only offers best effort is matched with the ROS 2 parameter
  ``qos_overrides./camera/image_raw.subscription.reliability:=best_effort``.
* :data:`LATCHED_QOS`: latched state (calibration, joints, schedules, ground
  truth): reliable, transient local, depth 1, so a late subscriber still gets it.
* :data:`COMMAND_QOS`: commands and sensor corrections: reliable, keep last 100,
  so none is dropped.
* :data:`STATE_QOS`: high-rate state (TCP pose, robot state, job status):
  reliable, keep last 100, so a subscriber busy for a moment loses no TCP pose
  (a scan interpolates its profiles' poses between them).
* :data:`RECORD_QOS`: a latched history (one record per joint of a job):
  reliable, transient local, keep last 100.
* :data:`CLOCK_QOS`: the simulated ``/clock`` (keep last 1, best effort, as
  rclpy's TimeSource subscribes).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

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

IMAGE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=2,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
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
