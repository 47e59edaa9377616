# Which RSI field carries which welder signal (format: weld_rsi_bridge.welder_channels).
# The robot's RSI signal flow must wire the same fields to the power source's I/O:
# see config/rsi/README.md. Set-points are engineering units; the signal flow scales them.
outputs:                          # PC -> robot, RECEIVE fields of the reply
  arc_on:      {field: DiO, bit: 0}
  gas:         {field: DiO, bit: 1}
  wire_inch:   {field: DiO, bit: 2}
  touch_sense: {field: DiO, bit: 3}
setpoints:                        # PC -> robot, RECEIVE DOUBLE fields
  wire_feed_m_min: Weld.WFS
  current_a: Weld.I
  voltage_v: Weld.U
inputs:                           # robot -> PC, SEND fields of the robot's datagram
  arc_established: {field: Digin.i1}
  process_ready:   {field: Digin.i2}
  wire_touch:      {field: Digin.i3}
