# Fused, stabilized hand position for interaction, in the base frame.
std_msgs/Header header       # frame_id = base
bool valid
geometry_msgs/Point position         # m
geometry_msgs/Vector3 velocity       # the hand's own velocity in the world, in the base axes, m/s
float64 confidence                   # 0..1
uint32 num_cameras                   # cameras that saw the hand in this fusion
