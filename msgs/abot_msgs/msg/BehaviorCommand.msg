# A request to the behavior arbiter: a skill name (stand, lie_down, damp, estop_reset, walk, play, ...)
# with its optional motion clip, free text from a planner, a target point and extra arguments.
std_msgs/Header header
string skill
string motion
string text
bool has_target
geometry_msgs/PointStamped target
KeyValue[] args
