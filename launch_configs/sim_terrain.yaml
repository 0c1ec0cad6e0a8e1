# Terrain in lockstep, for tests and the terrain evaluation: the MuJoCo sim with a scene of the
# curriculum and the robot's LiDAR (scans over iceoryx2 shared memory) -> lidar_memory (height map,
# memory encoder) beside the standing and walking graph: motor_bridge <- behavior_arbiter <-
# perceptive_locomotion. The robot boots lying; `stand` first.
graph: sim_terrain
description: Tutu on the terrain curriculum with its LiDAR, lockstep on sim time, loopback only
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
      scene: stairs_up
      scene_level: 3
      lidar: {enabled: true}
  - name: motor_bridge
    exec: [motor_bridge]
    params:
      position_margin: 0.02
      hold_after_ms: 50.0
      damp_after_ms: 200.0
      lowstate_debounce_ticks: 10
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
  - name: lidar_memory
    exec: [lidar_memory]
    required: false        # without it locomotion walks blind (and says so)
    restart: on-failure
    params:
      encoder: policies/lidar_random/encoder.onnx   # RANDOM weights: a test fixture, no capability
