# One planned weld pass (SI units; angles in rad).
uint32 index                # 1-based over the whole schedule
uint32 layer                # 1-based
uint32 pass_in_layer        # 1-based
float64 wire_feed_speed     # m/s
float64 travel_speed        # m/s
float64 current             # A
float64 voltage             # V
float64 heat_input          # J/m
float64 lateral_offset      # from the seam middle along seam-frame X, m
float64 height              # torch aim point above the root face, m
float64 work_angle          # tilt toward the side wall, rad (0 = vertical)
float64 weave_width         # m (0 = no weave)
float64 weave_frequency     # Hz
float64 bead_area           # m^2
float64 consumable_mass     # kg
float64 arc_time            # s
geometry_msgs/Pose start_pose  # torch pose in the seam frame at the start
geometry_msgs/Pose end_pose    # torch pose in the seam frame at the end
bool rescan_after           # re-scan and re-plan after this pass
