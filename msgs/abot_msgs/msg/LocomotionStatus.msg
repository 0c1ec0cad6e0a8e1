# The locomotion runner's state, published at 10 Hz: what it was asked to do, what it does, and
# what it refused.
std_msgs/Header header
string backend                  # gait | onnx
bool active                     # the arbiter forwards this runner's targets
string gait                     # standing | trotting (gait backend) or policy (onnx backend)
string command_source           # cmd_vel | goal | none (stale or inactive: zero velocity)
geometry_msgs/Vector3 command   # the velocity being executed: v_x, v_y (m/s), yaw rate (rad/s) in z
geometry_msgs/Vector3 estimated_velocity  # base linear velocity in the base frame, m/s
uint64 cmd_vel_received
uint64 cmd_vel_rejected         # NaN/Inf or absurd components: ignored, the runner keeps the last good one
uint64 cmd_vel_projected       # commands outside the robot profile's envelope, scaled back onto it (direction kept)
uint64 goal_velocity_rejected   # /behavior/cmd_vel samples refused
uint64 lowstate_rejected        # robot states with NaN/Inf, ignored (the runner goes quiet when none is fresh)
string last_rejection
InputStats[] inputs        # every subscription of the node: received, rejected, writers, QoS mismatches
string terrain                  # blind (no height map) | perceptive (stepping on /lidar/height_map) | blind: height map lost (slowed down)
float64 height_map_age_s        # age of the newest height map, s; -1 without one
uint64 height_maps_rejected     # malformed or in another frame than the odometry's
