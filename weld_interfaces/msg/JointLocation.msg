# One joint found by its fiducial: the marker frame {W} in base.
std_msgs/Header header       # frame_id: base; stamp: the image's stamp
uint32 sequence_number       # from the marker payload: the joint's place in the welding sequence
string name                  # optional name from the payload
string marker_type           # "qr", "aruco" or "apriltag"
float64 marker_size          # edge length, m
geometry_msgs/Pose pose      # {W} in base: origin at corner W1, Y along the weld axis, Z out of the plate
float64[8] corners_px        # image corners I1..I4 as u1, v1, ..., u4, v4 (pixels)
float64 reprojection_error_px
