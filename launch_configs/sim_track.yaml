# Motion tracking in lockstep, for tests and `abot eval tracking`: MuJoCo sim (clock master) ->
# motor_bridge (200 Hz) <- behavior_arbiter (50 Hz) <- motion_tracker (50 Hz, motions/). The robot
# boots lying; `stand`, then `play` with a clip name.
graph: sim_track
description: Tutu stand -> play clips of the motion library, lockstep on sim time, loopback only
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
    params:
      graph: launch_configs/behavior_graph.yaml
  - name: motion_tracker
    exec: [motion_tracker]
    # Not required: if the tracker dies the arbiter sees its output go stale and stands the robot
    # (upright) or recovers it (damp, fold).
    required: false
    params:
      backend: reference           # PD on the reference with gravity feedforward (no learned weights)
      motions: motions
  - name: ik_reference
    exec: [ik_reference]
    # Not required: without it a handshake's reference is not made; nothing else depends on it.
    required: false
    restart: on-failure
