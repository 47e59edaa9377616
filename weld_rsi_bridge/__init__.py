"""KUKA RSI bridge: the PC side of the RobotSensorInterface UDP exchange.

Pure modules: :mod:`protocol` (RSI_EthernetConfig.xml and the <Rob>/<Sen>
datagrams, shared with ``weld_sim.rsi_robot``), :mod:`trajectory` (linear
acceleration-cruise-deceleration moves, orientation slerp, weaving),
:mod:`safety` (limits and watchdog), :mod:`controller` (the per-cycle logic,
replies prepared ahead), :mod:`udp_server` (the answering loop) and
:mod:`loop_process` (that loop in a process of its own, and the node's handle
on it). The node is :mod:`rsi_bridge_node`.
"""
