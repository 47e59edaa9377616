# The simulated cell in fast mode: `weld up sim` (and weld_bringup/launch/sim.launch.py).
# Format: weld_bringup/graph.py. sim_cell owns the world and the clock (it publishes
# /clock in RSI-cycle steps), every other node runs on sim time.
graph: sim
description: simulated cell (robot over RSI UDP, camera, profiler) and the welding nodes, fast mode
parameters:                       # given to every node; a node's own values win
  use_sim_time: true
  scene_file: $(config)/scenes/paper_three_joints.yaml
  seed: -1                        # -1: the scene file's seed
env:
  RCUTILS_COLORIZED_OUTPUT: '0'
ready:
  topics: [/clock, /rsi/tcp_pose, /scancontrol_pointcloud]
  services: [/localization/localize, /angle_compensation/compensate, /planner/plan,
             /welder/set_arc, /camera/trigger, /scancontrol/profile_transfer]
  actions: [/rsi/move_linear, /touch_sensing/touch_sense, /laser/scan_seam,
            /sequencer/run_job]
nodes:
  # --- the simulated cell: one world, one clock (the RSI cycles)
  - name: sim_cell
    executable: sim_cell
    parameters:
      use_sim_time: false         # it is the clock
      fast_mode: true
      rsi_config: $(config)/rsi/sim/RSI_EthernetConfig_relative.xml
      correction_mode: relative
      max_offset_deg: 180.0       # the torch turns more than 90 deg from the start pose
      max_real_time_factor: 6.0
      rest_real_time_factor: 1.0  # the graph's latencies between motions at real-cell length
      clock_every_n_cycles: 25    # /clock every 100 ms of sim time: each is a callback in every node
      pose_every_n_cycles: 10     # /sim/tcp_pose_true (the record) every 40 ms
      joints_every_n_cycles: 5    # AIPos (IK) every 20 ms: nothing here reads it, RIst is exact
      profiler.rate_hz: 25.0      # 5 profiles per mm at the paper's 5 mm/s scan
      profiler.transfer_on_start: false   # laser_profiler switches the transfer on for each scan
      profiler.lead_s: 1.0        # no profile more than 1 s of sim time ahead of laser_profiler
    required: true

  # --- the welding nodes
  - name: rsi_bridge
    executable: rsi_bridge
    parameters:
      rsi_config: $(config)/rsi/sim/RSI_EthernetConfig_relative.xml
      correction_mode: relative
      use_sim_time: false         # a /clock subscription would starve the RSI thread
      stamp_from_ipoc: true       # sim time from the robot's IPOC instead
      pose_publish_every_n: 10    # /rsi/tcp_pose every 40 ms
      welder_io_file: $(config)/cell/welder_io.yaml   # the welder's signals in the RSI fields
      # sim_cell holds its cycle while a consumer or a slow reply is waited for:
      # a silence of the link in wall time, not a loss
      watchdog_ms: 1000
    required: true
  - name: welder_io                # the welder's interface over the bridge's I/O
    executable: welder_io
    parameters:
      use_sim_time: false         # it times by the I/O's RSI stamps, no /clock needed
    required: true
  - name: qr_localizer
    executable: qr_localizer
    parameters:
      camera_trigger_service: /camera/trigger
    restart: true
  - name: touch_sensing
    executable: touch_sensing
    restart: true
  - name: laser_profiler
    executable: laser_profiler
    parameters:
      transfer_service: /scancontrol/profile_transfer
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
      # two views (camera ~370 mm above the plates) that together see every marker
      capture_poses: [331.0, 119.0, 10.0, 0.0, 89.0, 0.0,
                      331.0, -71.0, 10.0, 0.0, 89.0, 0.0]
    required: true
