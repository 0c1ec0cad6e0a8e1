# The demo graph (README's main command): Tutu in MuJoCo in real time with the motor bridge and
# the behavior arbiter, on loopback. The robot boots lying with its motors off, as the real robot
# does. In another terminal (same ROS_DOMAIN_ID):
#   target/release/abot command stand       # stand up (2 s), then hold
#   target/release/abot command walk        # hand over to the locomotion runner (from `stand`)
#   target/release/abot drive 0.5 0 0       # /cmd_vel for 5 s, as nav would; `abot goal 2 0` walks to a goal
#   target/release/abot command stand       # blend back to standing
#   target/release/abot command play --motion bow   # play a clip of motions/ (from `stand`)
#   target/release/abot command lie_down    # back down, motors damped
#   target/release/abot estop               # damp now, latched; `abot command estop_reset` clears it
graph: sim
description: Tutu in MuJoCo, realtime, with motor bridge, behavior arbiter and locomotion (loopback only)
use_sim_time: false
dds:
  networks: loopback
record:
  enabled: true            # into runs/sim-<time>/bag (printed at start); `abot info` reads it
  exclude: ^/joint_states$ # a visualizer copy of /motor_bridge/lowstate
nodes:
  - name: mujoco_sim
    exec: [python, nodes/mujoco_sim/run.py]
    params:
      mode: realtime
      watchdog_s: 0.1      # firmware watchdog: no LowCmd for 100 ms -> damping
  - name: motor_bridge
    exec: [motor_bridge]
    # Required, never restarted: without the bridge nothing reaches the motors and the robot's own
    # firmware watchdog damps them; a bridge coming back on its own over a robot would be a surprise.
    restart: never
    params:
      hold_after_ms: 50.0
      damp_after_ms: 200.0
      lowstate_debounce_ticks: 10
  - name: behavior_arbiter
    exec: [behavior_arbiter]
    required: false        # its death is the bridge watchdog's to handle: hold, then damp
    restart: on-failure    # back in 0.5 s (doubling), starting from what the bridge reports
    params:
      graph: launch_configs/behavior_graph.yaml
  - name: perceptive_locomotion
    exec: [perceptive_locomotion]
    required: false        # its death is the arbiter's to handle: stand if upright, else recovery
    restart: on-failure    # resident again after a restart: `walk` works once it is back
    params:
      backend: gait
  - name: motion_tracker
    exec: [motion_tracker]
    required: false        # its death is the arbiter's to handle: stand if upright, else recovery
    restart: on-failure
    params:
      backend: reference
      motions: motions
  - name: ik_reference
    exec: [ik_reference]
    # Not required: without it a handshake's reference is not made; nothing else depends on it.
    required: false
    restart: on-failure
