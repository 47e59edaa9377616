# Features of one laser profile of a single-sided V-groove.
# header.frame_id is the profiler frame (scancontrol); header.stamp the profile's stamp.
std_msgs/Header header
bool valid                  # false: no groove in this profile (see failure_reason)
string failure_reason
float64 thickness           # bevel height, m
float64 groove_angle        # included groove angle, rad
float64 root_gap            # m
float64 root_face           # m
float64 root_offset         # fill height above the root (0 for an empty groove), m
float64 remaining_area      # open cross-section left to fill, m^2
float64 seam_x              # root middle across the laser line, profiler frame, m
float64 seam_z              # root middle distance from the sensor, profiler frame, m
float64 top_tilt            # top-surface tilt about the seam axis, rad
float64 confidence          # 0..1
geometry_msgs/Pose tcp_pose # TCP pose in base at header.stamp
geometry_msgs/Point seam_point  # root middle in base, m
