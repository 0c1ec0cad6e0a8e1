# The real robot: the graph of sim.yaml without the sim, on the robot's internal network, with the
# motor bridge's loop at real-time priority. The robot's driver publishes /tutu/lowstate and takes
# /tutu/lowcmd (the profile's motor order, urdf/tutu.yaml).
#   target/release/abot launch launch_configs/robot.yaml
# Before the first run: set `dds.networks` to this computer's address on the robot's network, and
# check `abot bench bridge` (the jitter under each real-time setting; a setting the system refuses is
# logged at start and the bridge runs without it). The bridge refuses to drive the motors while
# another controller is publishing /tutu/lowcmd (the robot's own sport mode, a second stack).
graph: robot
description: Tutu on its own computer, real-time motor bridge, arbiter, locomotion and tracker
use_sim_time: false
frames: {odom: odom, base: base_link}
dds:
  # This computer's address on the robot's internal network (Unitree-style 192.168.123.0/24):
  # DDS binds and announces there only. Edit for your robot.
  networks: [192.168.123.18]
  # DDS Security (README, "DDS Security"): every node authenticated, its topics access-controlled
  # and encrypted, by the keystore that `abot keystore create keystore` makes from
  # launch_configs/security_policy.yaml. The robot's own low-level interface stays open (its
  # firmware holds no identity). Uncomment once the keystore exists (`abot launch --keystore DIR`
  # does the same for one run):
  # security: {keystore: keystore}
record:
  enabled: true
  exclude: ^/joint_states$
nodes:
  - name: motor_bridge
    exec: [motor_bridge]
    restart: never
    # The 200 Hz loop's thread: SCHED_FIFO above everything else of the graph, memory locked,
    # pinned to the last core, 1 ns timer slack, a 100 us spin before each deadline.
    realtime: {priority: 80, lock_memory: true, cpu: 3, timer_slack_ns: 1, spin_us: 100.0}
    params:
      # The robot's low-level interface: tutu (/tutu/lowstate, /tutu/lowcmd) or go2 (a Unitree
      # Go2's rt/lowstate, rt/lowcmd; its sport mode off first: the bridge does not drive while
      # another controller publishes rt/lowcmd).
      backend: tutu
      hold_after_ms: 50.0
      damp_after_ms: 200.0
      lowstate_debounce_ticks: 10
  - name: behavior_arbiter
    exec: [behavior_arbiter]
    required: false
    restart: on-failure
    realtime: {priority: 60, timer_slack_ns: 1}
    params:
      graph: launch_configs/behavior_graph.yaml
  - name: perceptive_locomotion
    exec: [perceptive_locomotion]
    required: false
    restart: on-failure
    realtime: {priority: 50, timer_slack_ns: 1}
    params:
      backend: gait
  - name: motion_tracker
    exec: [motion_tracker]
    required: false
    restart: on-failure
    realtime: {priority: 50, timer_slack_ns: 1}
    params:
      backend: reference
      motions: motions
