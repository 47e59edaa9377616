"""KUKA RSI bridge: the PC side of the RobotSensorInterface UDP exchange.

Pure modules: :mod:`protocol` (RSI_EthernetConfig.xml and the <Rob>/<Sen>
datagrams, shared with ``weld_sim.rsi_robot``), :mod:`trajectory` (linear
acceleration-cruise-deceleration moves, orientation slerp, weaving),
:mod:`safety` (limits and watchdog), :mod:`controller` (the per-cycle logic)
and :mod:`udp_server` (the answering thread). The node is
:mod:`rsi_bridge_node`.
"""
