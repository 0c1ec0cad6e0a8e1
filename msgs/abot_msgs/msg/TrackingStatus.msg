# Motion tracker progress and online tracking quality.
std_msgs/Header header
string motion
bool active
bool done
uint32 frame
uint32 num_frames
float64 progress          # 0..1
float64 joint_error_rad   # RMS of reference minus measured joint angles this tick
InputStats[] inputs        # every subscription of the node: received, rejected, writers, QoS mismatches
