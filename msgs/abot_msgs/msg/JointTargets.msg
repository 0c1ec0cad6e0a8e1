# Joint targets from a runner (/joint_targets/*) or from the arbiter (/arbiter/command).
# Joints are matched by name; every array has the length of joint_names.
std_msgs/Header header
builtin_interfaces/Time input_stamp  # stamp of the robot state this output was computed from
string source                        # runner or arbiter state that produced it
string[] joint_names
float64[] q
float64[] dq
float64[] kp
float64[] kd
float64[] tau_ff
