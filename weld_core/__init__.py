"""Shared pure code of the welding cell: frames, KUKA A/B/C, groove geometry, units.

Every module here is pure (numpy/scipy only) except :mod:`weld_core.conversions`,
:mod:`weld_core.qos`, :mod:`weld_core.node_runner`, :mod:`weld_core.parameters` and
:mod:`weld_core.action_client`,
the single place where ROS messages, QoS profiles, the node entry-point idiom and
the thread-safe action client live.
"""
