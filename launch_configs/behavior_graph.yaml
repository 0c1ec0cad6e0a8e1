# The behavior arbiter's state graph, shared by the sim and robot graphs (report §4.2: "the state
# machine is used mainly for arbitration, smooth transition, and safety gating").
# States name a behaviour (damping, move_to a pose over a duration, hold a pose, sided: one pose
# on the legs of the side the robot tips towards and another on the rest, forward a runner's
# /joint_targets/<runner>, or brake: the arbiter's own trot steps a walking robot to a stop, then
# `next`, within `duration_s`); `blend_s` blends the previous output into the state's own (min-jerk);
# `enter_near` guards entry on the measured joints, `enter_still` on the robot having stopped moving;
# `max_tilt_deg` / `runner_stale_ms` send the robot to `on_fault` (a tilt to `on_tilt` where given); `on_stale` (with `upright_deg`) is where a
# runner state goes when only its runner went quiet while the robot is upright ("safely recovering
# to a stable standing state", report §6.1), lost robot state still going to `on_fault`. Skills of
# /behavior/command move between states and are accepted only from the states listed in `from`
# (`routes` picks another target per starting state).
# /estop forces `estop_state`, which only `estop_reset_skill` leaves. `cmd_vel_skill`: a fresh
# non-zero /cmd_vel applies that skill where it is allowed (Nav2 and VLN planners send nothing but
# /cmd_vel); remove it for a robot that must not walk unasked.
initial: passive
cmd_vel_skill: walk
estop_state: estop
estop_reset_skill: estop_reset
# A restarted arbiter (the bridge has been driving the motors): where the bridge still holds the
# last targets with the robot upright, stand (blended from the measured joints); where it damps,
# the rest of the recovery (damp, fold, passive): the fold leaves the robot in the pose `stand`
# gets up from (left as it collapsed, it can lie tilted beyond stand-up's 45 deg guard). With the
# shipped restart backoff (0.5 s) and damping time (200 ms) a restarted arbiter always finds the
# bridge damping. An e-stop the bridge has latched stays latched.
resume: {holding: stand, damping: recovery}
# Poses: the robot profile's (urdf/tutu.yaml: nominal, lying); a `poses:` mapping here adds more.
poses:
  # A falling robot's legs on the side it falls towards, raised above the body: as it rolls past
  # its side they meet the ground first and roll it back onto its belly.
  prop: {hip: 0.0, thigh: 3.0, calf: -1.0}
  # The fold of a recovery: `lying`, with the calf 0.22 rad inside its stop instead of at it. The
  # fold drives the legs under a collapsed body (in a 45-minute `abot soak` a calf read up to
  # 0.085 rad past its limit in a fold to `lying`); here the PD takes that load before the stop does.
  # The sim boots, and `lie_down` ends, in `lying` (a robot at rest on its calf stops).
  fold: {hip: 0.0, thigh: 1.2, calf: -2.5}
states:
  passive:  {behavior: damping}
  # A robot on its side must not be pushed up: stand-up gives up beyond 45 deg of tilt.
  stand_up: {behavior: move_to, pose: nominal, duration_s: 2.0, next: stand, max_tilt_deg: 45.0, on_fault: damp}
  stand:    {behavior: hold, pose: nominal, blend_s: 0.5}
  lie_down: {behavior: move_to, pose: lying, duration_s: 2.0, next: passive}
  # `lie_down` while tracking: settle on four feet first (the blend `stand` uses), then down.
  settle:   {behavior: hold, pose: nominal, blend_s: 0.5, duration_s: 1.0, next: lie_down}
  damp:     {behavior: damping}
  estop:    {behavior: damping}
  locomotion:
    behavior: runner
    runner: locomotion
    blend_s: 0.5
    enter_near: {pose: nominal, tolerance_rad: 0.25}
    max_tilt_deg: 30.0
    runner_stale_ms: 100.0
    on_fault: recovery
    on_tilt: fall
    # Only the runner went quiet and the robot is upright: step to a stop, then stand.
    on_stale: brake
    upright_deg: 20.0
  # The arbiter's own trot (the locomotion gait on its own base estimate, zero command) takes the
  # robot over mid-stride and steps it to a stop at the envelope's deceleration: blending a trot at
  # speed straight to the stand pose let it tip over (6 falls in 6 stale runners at 0.8 m/s, and a
  # `stand` from a fast walk in `abot soak`). For a stale runner and for `stand` from a walk.
  brake:
    behavior: brake
    duration_s: 3.0
    next: stand
    max_tilt_deg: 30.0
    on_fault: recovery
    on_tilt: fall
  # `lie_down` while walking: step to a stop, settle on four feet, then down.
  brake_to_settle: {behavior: brake, duration_s: 3.0, next: settle, max_tilt_deg: 30.0, on_fault: recovery, on_tilt: fall}
  tracking:
    behavior: runner
    runner: tracking
    blend_s: 0.5
    enter_near: {pose: nominal, tolerance_rad: 0.25}
    # Only once the robot has stopped rocking: `play` 1.1 s after a stand from a 0.8 m/s walk
    # tipped it to 36 deg (abot soak). After such a stand the IMU rate stays above 0.2 rad/s for
    # about 1.5 s and the joints above 0.5 rad/s for about 0.75 s (tests/locomotion.rs).
    enter_still: {max_rate_rad_s: 0.2, max_joint_velocity: 0.5, for_s: 0.25}
    max_tilt_deg: 35.0
    runner_stale_ms: 100.0
    on_fault: recovery
    on_stale: stand
    upright_deg: 20.0
    next_when_done: stand      # the tracker reports the clip done: blend back to standing
  # Tipping over while walking: damping lets a robot tipped past 30 deg roll on onto its back (12 of
  # 14 shoves that tripped the guard, `abot eval locomotion --part faults`). Instead the legs of the
  # low side go up (`prop`), the others stand, for the fall and the roll back; then recovery.
  fall:              {behavior: sided, low: prop, high: nominal, duration_s: 2.0, next: recovery}
  # Recovery after a fault: damp (the safe way down), fold the legs, then wait for `stand`.
  recovery:          {behavior: damping, duration_s: 0.5, next: recovery_fold}
  recovery_fold:     {behavior: move_to, pose: fold, duration_s: 2.0, next: passive, feedforward: false}
# The handshake (report §3.3.2; `handshake` parameters of the arbiter): `skill` walks up to the hand
# in `approach` (the approach law on /hand/target), stands in `stand`, asks ik_reference for the
# reach and plays it in `track`, the active thigh and calf soft during the hold, and stands again
# once the person has shaken the paw and let go (or withdrawn). Every state keeps its guards; any
# command ends it.
interaction: {skill: handshake, approach: locomotion, stand: stand, track: tracking}
skills:
  stand:       {to: stand_up, from: [passive, damp, lie_down, locomotion, tracking, recovery_fold], routes: {locomotion: brake, tracking: stand}}
  walk:        {to: locomotion, from: [stand]}
  play:        {to: tracking, from: [stand], motion: true}   # /behavior/command `motion` names the clip
  handshake:   {to: locomotion, from: [stand, locomotion]}
  lie_down:    {to: lie_down, from: [stand, stand_up, locomotion, tracking], routes: {locomotion: brake_to_settle, tracking: settle}}
  damp:        {to: damp, from: [any]}
  estop_reset: {to: passive, from: [estop]}
