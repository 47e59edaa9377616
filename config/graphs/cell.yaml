# The real cell: `weld up cell`. Device drivers that are not this package's nodes
# run beside it: the camera driver (publishing /camera/image_raw, /camera/camera_info),
# and the scanCONTROL ROS 2 driver (/scancontrol_pointcloud, frame scancontrol). The
# KUKA controller talks RSI to rsi_bridge over UDP (config/rsi/controller/
# RSI_EthernetConfig_*.xml); the power source is wired to its I/O, which the RSI
# signal flow maps into the datagrams (config/cell/welder_io.yaml), and welder_io
# serves the welder's interface over them.
graph: cell
description: real cell (KUKA over RSI, camera and scanCONTROL drivers), wall-clock time
parameters:
  use_sim_time: false
env:
  RCUTILS_COLORIZED_OUTPUT: '0'
ready:
  topics: [/rsi/state]
  services: [/localization/localize, /angle_compensation/compensate, /planner/plan,
             /welder/set_arc]
  actions: [/rsi/move_linear, /touch_sensing/touch_sense, /sequencer/run_job]
nodes:
  - name: rsi_bridge
    executable: rsi_bridge
    parameters:
      rsi_config: $(config)/rsi/controller/RSI_EthernetConfig_relative.xml
      correction_mode: relative
      robot_ip: ''               # set to the controller's address: -p rsi_bridge.robot_ip:=...
      welder_io_file: $(config)/cell/welder_io.yaml   # the welder's signals in the RSI fields
    required: true
  - name: welder_io                # the welder's interface over the bridge's I/O
    executable: welder_io
    required: true
  - name: qr_localizer
    executable: qr_localizer
    parameters:
      hand_eye_file: $(config)/cell/hand_eye.yaml
    restart: true
  - name: touch_sensing
    executable: touch_sensing
    restart: true
  - name: laser_profiler
    executable: laser_profiler
    # profiles are taken reliably (weld_core.qos.SENSOR_QOS); a driver that offers only
    # best effort: qos_overrides./scancontrol_pointcloud.subscription.reliability: best_effort
    restart: true
  - name: angle_compensation
    executable: angle_compensation
    restart: true
  - name: multipass_planner
    executable: multipass_planner
    parameters:
      procedure_file: $(config)/wps/paper_table_3_8.yaml
    restart: true
  - name: sequencer
    executable: sequencer
    parameters:
      procedure_file: $(config)/wps/paper_table_3_8.yaml
    required: true
