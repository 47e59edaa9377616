"""The simulated welding cell: one world (scene, deposits, true TCP) and one clock.

Pure modules (no rclpy): :mod:`scene`, :mod:`calibration`, :mod:`workpiece`,
:mod:`welder_model`, :mod:`profiler_model`, :mod:`camera_model`,
:mod:`rsi_robot` (the controller's RSI side), :mod:`pacing` and
:mod:`cell_world` (the world every device model samples). One node,
``sim_cell_node``. Ground truth is for the record, tests and benchmarks, never
for the algorithms.
"""
