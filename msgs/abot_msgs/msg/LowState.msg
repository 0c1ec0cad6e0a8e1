# Robot state at the motor-loop rate. Motors are listed by position in the robot's own order; the
# names of that order come from the robot profile (`motor_order` in urdf/tutu.yaml), and /lowstate
# carries the same message re-ordered into the URDF's joint order.
std_msgs/Header header
uint32 seq
MotorState[12] motor_state
geometry_msgs/Quaternion imu_orientation       # base orientation, world <- imu
geometry_msgs/Vector3 imu_angular_velocity     # rad/s, imu frame
geometry_msgs/Vector3 imu_linear_acceleration  # m/s^2 specific force, imu frame
float64[4] foot_force                          # N, normal contact force, in foot_names order
string[4] foot_names
