"""The simulated welding cell: scene, calibration truth, camera, profiler and welder.

Pure modules (no rclpy): :mod:`scene`, :mod:`calibration`, :mod:`workpiece`,
:mod:`welder_model`, :mod:`profiler_model`, :mod:`camera_model`. One node per
device: ``sim_camera_node``, ``sim_profiler_node``, ``sim_welder_node``
(``sim_robot_node`` and ``rsi_robot`` are the RSI side). Ground truth is for
tests and benchmarks only, never for the algorithms.
"""
