# The walking graph of sim_walk.yaml against "a Go2": the sim speaks Unitree's low-level interface
# (unitree_go LowState on rt/lowstate, LowCmd on rt/lowcmd, the command's CRC checked as the robot
# checks it) and the bridge drives it through its `go2` backend. Lockstep on sim time, loopback.
# On a real Go2: the bridge's `backend: go2` in robot.yaml, the robot's network in `dds.networks`,
# and the robot's own sport mode off (the bridge refuses to drive while another controller
# publishes rt/lowcmd).
graph: sim_go2
description: a Go2 (the sim on Unitree's low-level DDS interface) stand -> walk on /cmd_vel, lockstep, loopback only
use_sim_time: true
dds:
  networks: loopback
nodes:
  - name: mujoco_sim
    exec: [python, nodes/mujoco_sim/run.py]
    params:
      mode: lockstep
      backend: go2                 # rt/lowstate, rt/lowcmd (unitree_go)
      lockstep_timeout_s: 1.0
      wait_for_peer_s: 20.0
  - name: motor_bridge
    exec: [motor_bridge]
    params:
      backend: go2                 # Unitree's low-level interface
      position_margin: 0.02        # rad inside the URDF limits
      hold_after_ms: 50.0          # stale command -> hold last targets
      damp_after_ms: 200.0         # lost command -> damping
      lowstate_debounce_ticks: 10  # 50 ms without robot state -> passive
  - name: behavior_arbiter
    exec: [behavior_arbiter]
    required: false
    restart: on-failure
    params:
      graph: launch_configs/behavior_graph.yaml
  - name: perceptive_locomotion
    exec: [perceptive_locomotion]
    required: false
    restart: on-failure
    params:
      backend: gait
      gait_period_s: 0.4
      swing_height: 0.07
      cmd_vel_timeout_ms: 500.0
