"""Multi-pass weld planning: bead model, welding procedure (WPS), planner, cost function.

Pure modules: :mod:`bead_model`, :mod:`wps`, :mod:`planner`, :mod:`schedule_io`,
:mod:`plotting`. ROS side: :mod:`conversions` and :mod:`multipass_planner_node`.
CLI: :mod:`cli` (``weld plan``).
"""
