# The demo graph (README's main command): the MuJoCo stand-in for Tutu in realtime, on loopback.
# The robot boots lying on the floor with its motors off, as the real robot does. The motor bridge
# and behavior arbiter that stand it up join this graph with the hardware-loop issue.
graph: sim
description: Tutu in MuJoCo, realtime, loopback only
use_sim_time: false
dds:
  networks: loopback
nodes:
  - name: mujoco_sim
    exec: [python, nodes/mujoco_sim/run.py]
    params:
      mode: realtime
      watchdog_s: 0.1      # firmware watchdog: no LowCmd for 100 ms -> damping
      damping_kd: 1.0
