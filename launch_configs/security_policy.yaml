# DDS Security for the graph: what `abot keystore create` writes into the governance and
# permissions documents of an SROS2-layout keystore, and what a launch config's
# `dds.security.keystore` then enforces (README, "DDS Security").
#
# Topics are the keys of msgs/topics.yaml. A launched node's enclave is `/<node name>`; tools and
# people join as `/operator` (ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE=<keystore>,
# ROS_SECURITY_ENCLAVE_OVERRIDE=/operator, the SROS2 variables, which an rclpy node reads too).

# The robot's own interface: its low-level state and commands, its sensors' detections and the
# sim's clock and ground truth. The robot's firmware and sensors hold no DDS identity (a Go2's
# rt/lowcmd cannot be authenticated), so these topics stay open to unauthenticated participants
# (the bridge's writer pinning guards them instead); every other topic is protected.
open_topics: [tutu_lowstate, tutu_lowcmd, go2_lowstate, go2_lowcmd, hand_landmarks, clock, sim_hand, sim_terrain, sim_right, ground_truth]

# How the protected topics' samples travel: encrypt | sign (DDS Security's data_protection_kind).
data_protection: encrypt

# Every enclave may also publish and subscribe ros_discovery_info and parameter_events, publish
# rosout (ROS 2's context makes the topic, though our nodes log to the terminal), answer its
# own parameter services (rq/<enclave>/*, rr/<enclave>/*), and, with `parameter_client`, call
# anyone's (and answer its own under any node name, as a tool run with the enclave override does).
enclaves:
  /motor_bridge:
    publish: [lowstate, joint_states, bridge_status, tf_static, robot_description]
    subscribe: [arbiter_command, estop, behavior_command]
  /behavior_arbiter:
    publish: [arbiter_command, behavior_state, behavior_cmd_vel, motion_request, ik_request]
    subscribe: [lowstate, bridge_status, behavior_command, estop, cmd_vel, goal_pose, odom, tf, tf_static,
                behavior_reference, hand_target, joint_targets_locomotion, joint_targets_tracking,
                locomotion_status, tracking_status]
  /perceptive_locomotion:
    publish: [joint_targets_locomotion, odom, tf, locomotion_status]
    subscribe: [lowstate, cmd_vel, behavior_cmd_vel, behavior_state, height_map]
  /motion_tracker:
    publish: [joint_targets_tracking, tracking_status]
    subscribe: [lowstate, behavior_state, motion_request]
  /ik_reference:
    publish: [behavior_reference, ik_status]
    subscribe: [ik_request]
  /hand_fusion:
    publish: [hand_target, hand_fusion_status]
    subscribe: [odom]
  /lidar_memory:
    publish: [height_map, lidar_latent, lidar_memory_status, lidar_points]
    subscribe: [odom]
  /recorder:
    publish: []
    subscribe: ["*"]
  # launch_configs/ping_echo.yaml, the DDS self-check.
  /ping:
    publish: [ping]
    subscribe: [pong]
  /echo:
    publish: [pong]
    subscribe: [ping]
  # People and their tools: `abot command`, teleop, a nav stack, a VLN planner. They command the
  # robot only through the foreign inputs, never its joints.
  /operator:
    publish: [cmd_vel, goal_pose, behavior_command, estop, behavior_reference, motion_request, ik_request, tf, tf_static]
    subscribe: ["*"]
    parameter_client: true
