# Motor command at the motor-loop rate, motors in the robot's own order (see LowState).
uint8 MODE_PASSIVE=0  # motors unpowered (no torque)
uint8 MODE_SERVO=1    # per-joint PD of MotorCmd active
std_msgs/Header header
uint32 seq
uint8 mode
MotorCmd[12] motor_cmd
