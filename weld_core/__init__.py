"""Shared pure code of the welding cell: frames, KUKA A/B/C, groove geometry, units.

Every module here is pure (numpy/scipy only) except :mod:`weld_core.conversions`,
:mod:`weld_core.qos` and :mod:`weld_core.node_runner`, which are the single place
where ROS messages, QoS profiles and the node entry-point idiom live.
"""
