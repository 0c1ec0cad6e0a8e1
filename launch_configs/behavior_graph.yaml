# The behavior arbiter's state graph (hardware-loop states), shared by the sim and robot graphs.
# States name a behaviour (damping, move_to a pose over a duration, hold a pose); skills of
# /behavior/command move between states and are accepted only from the states listed in `from`.
# /estop forces `estop_state`, which only `estop_reset_skill` leaves.
initial: passive
estop_state: estop
estop_reset_skill: estop_reset
poses:
  lying: {hip: 0.0, thigh: 1.2, calf: -2.7}   # the folded pose the robot boots in
states:
  passive:  {behavior: damping}
  stand_up: {behavior: move_to, pose: nominal, duration_s: 2.0, next: stand}
  stand:    {behavior: hold, pose: nominal}
  lie_down: {behavior: move_to, pose: lying, duration_s: 2.0, next: passive}
  damp:     {behavior: damping}
  estop:    {behavior: damping}
skills:
  stand:       {to: stand_up, from: [passive, damp, lie_down]}
  lie_down:    {to: lie_down, from: [stand, stand_up]}
  damp:        {to: damp, from: [any]}
  estop_reset: {to: passive, from: [estop]}
