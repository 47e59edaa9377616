# Groove features of one joint, aggregated along a seam scan (SI: m, rad).
std_msgs/Header header          # frame_id: base
uint32 joint_sequence
FeatureStatistic thickness
FeatureStatistic groove_angle
FeatureStatistic root_gap
FeatureStatistic root_face
FeatureStatistic root_offset    # fill height above the root after earlier passes
float64 remaining_area          # open cross-section left to fill, m^2
float64 length                  # start to end of the specimen, m
geometry_msgs/Point start_point # seam start (root middle) in base
geometry_msgs/Point end_point   # seam end (root middle) in base
float64 top_tilt                # mean top-surface tilt about the seam axis, rad
float64 confidence              # 0..1
