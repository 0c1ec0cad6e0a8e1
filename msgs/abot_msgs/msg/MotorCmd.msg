# Command of one motor. The drive computes tau = kp*(q - q_meas) + kd*(dq - dq_meas) + tau_ff.
float64 q       # target position, rad
float64 dq      # target velocity, rad/s
float64 kp      # stiffness, Nm/rad
float64 kd      # damping, Nm s/rad
float64 tau_ff  # feedforward torque, Nm
