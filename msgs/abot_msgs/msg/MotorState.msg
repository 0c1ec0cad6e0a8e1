# State of one motor as the robot reports it.
float64 q            # joint position, rad
float64 dq           # joint velocity, rad/s
float64 tau_est      # estimated joint torque, Nm
float64 temperature  # winding temperature, degC
