# Every joint found, ordered by sequence number.
std_msgs/Header header
JointLocation[] joints
