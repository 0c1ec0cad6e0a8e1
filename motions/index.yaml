# The motion library's index, written by `cargo run --release -p motion-tracker --bin make_motions`.
# Every clip: keyframes + whole-body IK (source `ik`), 50 fps, joints in `joint_order` by name.
joint_order:
- FR_hip_joint
- FR_thigh_joint
- FR_calf_joint
- FL_hip_joint
- FL_thigh_joint
- FL_calf_joint
- RR_hip_joint
- RR_thigh_joint
- RR_calf_joint
- RL_hip_joint
- RL_thigh_joint
- RL_calf_joint
clips:
- name: sit
  file: sit.json
  source: ik
  text: sits down on its haunches, front legs straight, stays a moment, and stands back up
  tags:
  - posture
  - slow
  duration_s: 5.5
- name: nod
  file: nod.json
  source: ik
  text: nods twice
  tags:
  - greeting
  - expressive
  duration_s: 2.2
- name: lie_down
  file: lie_down.json
  source: ik
  text: lowers its body close to the ground and rests, then gets up
  tags:
  - posture
  - slow
  duration_s: 5.0
- name: bow
  file: bow.json
  source: ik
  text: 'bows: chest down and forward, then back up'
  tags:
  - greeting
  - expressive
  duration_s: 3.2
- name: stretch
  file: stretch.json
  source: ik
  text: 'stretches: pushes its chest down and back like a play bow, then shifts forward'
  tags:
  - expressive
  - slow
  duration_s: 4.5
- name: look_around
  file: look_around.json
  source: ik
  text: looks left, right and up with its body, feet fixed
  tags:
  - expressive
  - body_pose
  duration_s: 4.2
- name: sway
  file: sway.json
  source: ik
  text: sways its body side to side
  tags:
  - expressive
  - rhythmic
  duration_s: 4.0
- name: wave_front_left
  file: wave_front_left.json
  source: ik
  text: lifts its front-left paw and waves
  tags:
  - greeting
  - three_legs
  duration_s: 5.6
- name: wave_front_right
  file: wave_front_right.json
  source: ik
  text: lifts its front-right paw and waves
  tags:
  - greeting
  - three_legs
  duration_s: 5.6
- name: shake_hand
  file: shake_hand.json
  source: ik
  text: holds out its front-right paw for a handshake, shakes, and puts it back
  tags:
  - interaction
  - three_legs
  duration_s: 5.7
- name: push_up
  file: push_up.json
  source: ik
  text: does three push-ups with its front legs
  tags:
  - exercise
  - rhythmic
  duration_s: 4.5
- name: tail_wag
  file: tail_wag.json
  source: ik
  text: wags its rear like a happy dog
  tags:
  - expressive
  - rhythmic
  duration_s: 2.7
