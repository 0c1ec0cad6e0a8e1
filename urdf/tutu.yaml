# Tutu's robot profile: facts about the robot that the URDF cannot hold, read with urdf/tutu.urdf
# by `abot_robot::profile`. A second robot is a second URDF and profile.

# The velocity commands the locomotion runner accepts (report §3.2.2: omnidirectional locomotion).
# The region is the ellipsoid (v_x/a_x)² + (v_y/a_y)² + (ω_z/a_ω)² ≤ 1 whose semi-axes are the
# per-axis limits (a_x the forward or backward limit by the sign of v_x): combined commands get less
# of each axis, e.g. less speed while turning. A command outside is scaled back onto the surface
# (direction kept), counted and reported in /locomotion/status; it never reaches the gait as sent.
# `abot eval locomotion` drives the whole region (grid and random sequences).
command_envelope:
  max_forward: 1.0            # m/s
  max_backward: 0.7           # m/s (at 1.0 with 0.45 m/s lateral it fell: abot eval locomotion)
  max_lateral: 0.5            # m/s
  max_yaw_rate: 1.0           # rad/s
  # How fast the executed command may follow the request. Speeding up from a stand into a fast
  # combined walk at 2 m/s² (under one 0.4 s trot cycle) tipped the robot over in the realtime demo
  # (0.46, 0.39, 0.29); at 1 m/s² it walks with ≤ 13° of tilt (README, Evaluation).
  max_acceleration: 1.0       # m/s², planar, speeding up
  max_deceleration: 2.0       # m/s², planar, slowing down
  max_yaw_acceleration: 2.0   # rad/s², speeding up
  max_yaw_deceleration: 4.0   # rad/s², slowing down
