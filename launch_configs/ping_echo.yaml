# Two-node check graph: `ping` sends abot_msgs/LowState at 200 Hz, `echo` sends each one back.
# Run it to see that DDS discovery and delivery work on this host:
#   target/release/abot launch launch_configs/ping_echo.yaml
graph: ping_echo
description: DDS self-check, ping <-> echo on loopback
use_sim_time: false
dds:
  networks: loopback
nodes:
  - name: echo
    exec: [abot, echo]
    params:
      sub_topic: /ping
      pub_topic: /pong
  - name: ping
    exec: [abot, ping]
    params:
      sub_topic: /pong
      pub_topic: /ping
      rate_hz: 200.0
      seconds: 0.0   # until Ctrl-C
