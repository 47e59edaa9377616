# A sensor correction: an instantaneous increment added once to the commanded path.
std_msgs/Header header               # frame_id: base
geometry_msgs/Vector3 translation    # m
geometry_msgs/Vector3 rotation       # about base X, Y, Z, rad
