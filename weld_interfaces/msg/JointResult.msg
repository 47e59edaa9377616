# What the job found and did for one joint (published by the sequencer when the joint ends).
std_msgs/Header header             # frame_id: base
uint32 joint_sequence
bool success
string message
geometry_msgs/Pose marker_pose     # {W} from the fiducial (vision only)
geometry_msgs/Pose touch_point_pose  # TCP pose at the last touch (in the groove)
geometry_msgs/Pose seam_frame      # {S} after angle compensation and the seam scan
float64 error_about_x              # compensation terms, rad
float64 error_about_y
float64 error_about_z
GrooveFeatures groove              # measured by the seam scan
uint32 passes_planned
uint32 passes_completed
float64 arc_time                   # s
