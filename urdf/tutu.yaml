# Tutu's robot profile: facts about the robot that the URDF cannot hold, read with urdf/tutu.urdf
# by `abot_robot::profile`. A second robot is a second URDF and profile.

# The driver's motor order (Unitree's FR, FL, RR, RL): index i of LowState.motor_state and
# LowCmd.motor_cmd is this joint. The URDF's own order (FL, FR, RL, RR) differs, so every node maps
# joints by name (RobotModel::reorder_from); the policies and the motion library name theirs too.
motor_order:
  - FR_hip_joint
  - FR_thigh_joint
  - FR_calf_joint
  - FL_hip_joint
  - FL_thigh_joint
  - FL_calf_joint
  - RR_hip_joint
  - RR_thigh_joint
  - RR_calf_joint
  - RL_hip_joint
  - RL_thigh_joint
  - RL_calf_joint
# The driver's foot order in LowState.foot_force and foot_names: URDF links.
foot_order: [FR_foot, FL_foot, RR_foot, RL_foot]

# Named joint configurations per joint kind, the same on every leg (rad). Every value must lie
# inside the URDF limits of every joint of that kind.
poses:
  # Standing: a configuration choice for a Go2-class leg (the report gives none), about 0.33 m of
  # base height on flat ground (urdf/README.md).
  nominal: {hip: 0.0, thigh: 0.8, calf: -1.5}
  # Folded, the pose the robot boots in and lies down to (calf against its limit).
  lying: {hip: 0.0, thigh: 1.2, calf: -2.7}

# PD gains (Nm/rad, Nm s/rad).
gains:
  # Posture holding and moves, the reference tracker and the policies' PD (report §3.1.3).
  stand: {kp: 40.0, kd: 1.0}
  # No command above these reaches a motor: the bridge refuses it, the arbiter and the policy
  # contract check too.
  max: {kp: 200.0, kd: 20.0}
  # Damping (watchdog, e-stop, fault): kp 0, this kd. The sim's firmware watchdog uses it too.
  damping_kd: 2.0

# Loop rates (report §4.2: motor loop 200 Hz, decision tick 50 Hz).
rates:
  motor_hz: 200.0
  decision_hz: 50.0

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
  # Slowing down (and a reversal, through zero) at 2 m/s² tipped the robot over on a lateral and
  # yaw reversal inside the envelope, (-0.18, -0.41, 0.31) -> (-0.39, 0.10, -0.76): 7 of 8
  # lockstep runs; 0 of 8 at 1 m/s² (`abot soak`, tests/locomotion.rs).
  max_deceleration: 1.0       # m/s², planar, slowing down
  max_yaw_acceleration: 2.0   # rad/s², speeding up
  max_yaw_deceleration: 4.0   # rad/s², slowing down
  # A component beyond this many times its limit is garbage (e.g. 1e300), not a command: refused,
  # never projected, and it does not start a walk.
  reject_beyond: 10.0

# The cameras (report §3.3: hand landmarks from the robot's cameras): each on its URDF link, which
# looks along its x axis (y left, z up, like every link here), with a pinhole image of this size and
# field of view. Three 120° x 90° cameras: front, left and right.
cameras:
  front: {link: camera_front, width: 640, height: 480, hfov_deg: 120.0, vfov_deg: 90.0}
  left: {link: camera_left, width: 640, height: 480, hfov_deg: 120.0, vfov_deg: 90.0}
  right: {link: camera_right, width: 640, height: 480, hfov_deg: 120.0, vfov_deg: 90.0}

# The LiDAR (report §4: a 96-channel RoboSense Airy, 360° x 90°): a hemispherical pattern about its
# URDF link's x axis, so the dome looks ahead and, by the mount's pitch, a little down to the ground
# in front of the feet. `channels` rings at even angles from the dome's rim (90° off the axis) to
# its axis, each swept through 360° in `horizontal_steps` steps per scan: 96 x 900 = 86,400 points.
lidar: {link: lidar, channels: 96, horizontal_steps: 900, rate_hz: 10.0, fov_deg: 90.0, range_m: [0.1, 30.0]}

# Unitree's low-level interface (unitree_go LowCmd/LowState: the bridge's `go2` backend, a Go2 or
# the sim speaking its protocol). Motors and feet are in `motor_order` and `foot_order` above,
# which are Unitree's. The robot's foot sensors report int16 counts: this scale is not measured
# here on a Go2 (1.0 takes counts for N, as the sim writes them); calibrate it with a known load
# per foot before the estimator's contact threshold means anything on a real robot.
unitree_go: {foot_force_n_per_count: 1.0}
