# Locomotion in lockstep, for tests and `abot eval locomotion`: MuJoCo sim (clock master) ->
# motor_bridge (200 Hz) <- behavior_arbiter (50 Hz) <- perceptive_locomotion (50 Hz, /cmd_vel,
# /odom). The robot boots lying; `stand`, then drive it with /cmd_vel (from `stand` it walks on the
# first non-zero command) or /goal_pose.
graph: sim_walk
description: Tutu stand -> walk on /cmd_vel and /goal_pose, lockstep on sim time, loopback only
use_sim_time: true
dds:
  networks: loopback
nodes:
  - name: mujoco_sim
    exec: [python, nodes/mujoco_sim/run.py]
    params:
      mode: lockstep
      lockstep_timeout_s: 1.0
      wait_for_peer_s: 20.0
  - name: motor_bridge
    exec: [motor_bridge]
    params:
      position_margin: 0.02        # rad inside the URDF limits
      hold_after_ms: 50.0          # stale command -> hold last targets
      damp_after_ms: 200.0         # lost command -> damping
      lowstate_debounce_ticks: 10  # 50 ms without robot state -> passive
  - name: behavior_arbiter
    exec: [behavior_arbiter]
    # Not required: if the arbiter dies the graph must go on, so the bridge's watchdog can hold and
    # then damp the motors instead of the whole stack going away under a standing robot.
    required: false
    restart: on-failure            # back in 0.5 s (doubling), starting from what the bridge reports
    params:
      graph: launch_configs/behavior_graph.yaml
  - name: perceptive_locomotion
    exec: [perceptive_locomotion]
    # Not required: if the runner dies the arbiter sees its output go stale and steps the robot to
    # a stop and stands it (upright) or recovers it (damp, fold); the graph must not go away under
    # a walking robot.
    required: false
    restart: on-failure            # resident again after a restart
    params:
      backend: gait
      gait_period_s: 0.4           # one trot cycle
      swing_height: 0.07           # m
      cmd_vel_timeout_ms: 500.0    # no /cmd_vel for 0.5 s -> zero velocity
