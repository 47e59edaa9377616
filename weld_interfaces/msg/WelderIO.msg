# The welder's signals on the robot's I/O, as the RSI bridge exchanges them
# (the channels of its welder_io_file).
std_msgs/Header header       # stamp: the RSI cycle (IPOC / 1000 s with the bridge's
                             # stamp_from_ipoc, else the bridge's clock when it read it)
# outputs, PC -> robot -> power source: as in the last reply
bool arc_on
bool gas
bool wire_inch
bool touch_sense
float64 wire_feed_speed      # m/s, set-point
float64 current              # A, set-point
float64 voltage              # V, set-point
# inputs, power source -> robot -> PC: from the last datagram
bool arc_established
bool process_ready
bool wire_touch
