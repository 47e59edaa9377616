# The simulated cell in fast mode: `weld up sim` (and weld_bringup/launch/sim.launch.py).
# Format: weld_bringup/graph.py. sim_robot owns the clock (it publishes /clock in
# RSI-cycle steps), every other node runs on sim time.
graph: sim
description: simulated cell (robot over RSI UDP, camera, profiler) and the welding nodes, fast mode
parameters:                       # given to every node; a node's own values win
  use_sim_time: true
  scene_file: $(config)/scenes/paper_three_joints.yaml
  seed: -1                        # -1: the scene file's seed
env:
  RCUTILS_COLORIZED_OUTPUT: '0'
ready:
  topics: [/clock, /rsi/tcp_pose, /camera/image_raw, /scancontrol_pointcloud]
  services: [/localization/localize, /angle_compensation/compensate, /planner/plan]
  actions: [/rsi/move_linear, /touch_sensing/touch_sense, /sequencer/run_job]
nodes:
  # --- the simulated cell
  - name: sim_robot
    executable: sim_robot
    parameters:
      use_sim_time: false         # it is the clock
      fast_mode: true
      rsi_config: $(config)/rsi/sim/RSI_EthernetConfig_relative.xml
      correction_mode: relative
    required: true
  - name: sim_camera
    executable: sim_camera
    restart: true
  - name: sim_profiler
    executable: sim_profiler
    restart: true
  # sim_welder: not written yet (weld_sim/sim_welder_node.py); add it here when it exists:
  # - {name: sim_welder, executable: sim_welder, required: true}

  # --- the welding nodes
  - name: rsi_bridge
    executable: rsi_bridge
    parameters:
      rsi_config: $(config)/rsi/sim/RSI_EthernetConfig_relative.xml
      correction_mode: relative
    required: true
  - name: qr_localizer
    executable: qr_localizer
    restart: true
  - name: touch_sensing
    executable: touch_sensing
    restart: true
  # laser_profiler: not written yet (weld_laser/laser_profiler_node.py):
  # - {name: laser_profiler, executable: laser_profiler, restart: true}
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
