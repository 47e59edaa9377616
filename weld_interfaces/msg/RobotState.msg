# State of the RSI link as seen by the PC side.
std_msgs/Header header
uint64 ipoc                    # last IPOC received
uint32 robot_delay             # the controller's late-packet count (Delay D)
uint64 late_replies            # replies known late or missed, total
uint64 malformed_packets
uint64 foreign_packets         # datagrams from any address but the robot's
bool connected                 # robot packets arriving
bool rsi_active                # RSI running (not stopped)
bool moving                    # a move is being executed
string mode                    # "relative" or "absolute"
geometry_msgs/Vector3 correction_translation  # cumulative sensor correction, base, m
geometry_msgs/Vector3 correction_rotation     # cumulative sensor correction about base X, Y, Z, rad
string fault                   # empty when healthy
