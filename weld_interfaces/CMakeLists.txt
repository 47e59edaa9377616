cmake_minimum_required(VERSION 3.16)
project(weld_interfaces)

# Builds the same way on a full ROS 2 Jazzy install (colcon) and from the
# pip ROS wheels into a virtual environment prefix (../tools/build_interfaces.sh):
# see docs/SETUP.md.

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)

# The pip ROS wheels export *_rosidl_generator_py targets whose
# INTERFACE_INCLUDE_DIRECTORIES name the wheels' own build interpreter
# (/opt/python/cp311-cp311/...). Replace the entries that do not exist here
# with this interpreter's Python and NumPy include directories. On a full ROS
# install every entry exists and this changes nothing.
include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/fix_pip_wheel_python_targets.cmake")

set(msg_files
  "msg/FeatureStatistic.msg"
  "msg/GrooveFeatures.msg"
  "msg/GrooveProfile.msg"
  "msg/JobStatus.msg"
  "msg/JointLocation.msg"
  "msg/JointLocationArray.msg"
  "msg/JointResult.msg"
  "msg/PoseCorrection.msg"
  "msg/RobotState.msg"
  "msg/WeldPass.msg"
  "msg/WeldSchedule.msg"
  "msg/WelderIO.msg"
  "msg/WelderState.msg"
)
set(srv_files
  "srv/Compensate.srv"
  "srv/Localize.srv"
  "srv/PlanSchedule.srv"
  "srv/SetArc.srv"
  "srv/SetWelderIO.srv"
)
set(action_files
  "action/ExecutePass.action"
  "action/MoveLinear.action"
  "action/RunJob.action"
  "action/ScanSeam.action"
  "action/TouchSense.action"
)

# Every definition in msg/, srv/ and action/ must be listed above.
file(GLOB _on_disk RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS
  "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg"
  "${CMAKE_CURRENT_SOURCE_DIR}/srv/*.srv"
  "${CMAKE_CURRENT_SOURCE_DIR}/action/*.action")
set(_unlisted ${_on_disk})
list(REMOVE_ITEM _unlisted ${msg_files} ${srv_files} ${action_files})
if(_unlisted)
  message(FATAL_ERROR "weld_interfaces: not listed in CMakeLists.txt: ${_unlisted}")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  ${action_files}
  DEPENDENCIES std_msgs geometry_msgs nav_msgs builtin_interfaces action_msgs
)

weld_fix_pip_wheel_python_targets()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
