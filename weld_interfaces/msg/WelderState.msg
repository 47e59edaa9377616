# State of the welding power source and its wire-touch input.
std_msgs/Header header
bool touching           # wire touches the workpiece (touch-sense voltage collapsed)
bool arc_on
float64 wire_feed_speed # m/s
float64 current         # A
float64 voltage         # V
