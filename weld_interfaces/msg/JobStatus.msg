# Progress of a welding job.
std_msgs/Header header
string state              # IDLE, LOCALIZING, TOUCH_SENSING, COMPENSATING, SCANNING, PLANNING, WELDING, RETRACTING, DONE, FAULT, ABORTED
uint32 joint_sequence     # current joint (0: none)
uint32 joint_count
uint32 pass_index         # current pass (0: none)
uint32 pass_count
float64 progress          # 0..1 over the whole job
string message
string[] errors
