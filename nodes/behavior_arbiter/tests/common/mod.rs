//! What the play and handshake tests feed the arbiter: the robot standing, runners alive, the
//! motion library.

use std::path::Path;

use abot_msgs::abot_msgs::msg::{JointTargets, LowState};
use abot_msgs::time::{to_ros_time, Nanos};
use abot_robot::RobotModel;
use behavior_arbiter::motions::MotionCatalog;

/// The shipped library's clips, text matched at half the words.
pub fn catalog() -> MotionCatalog {
    let motions = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../motions");
    let index = abot_motions::library::read_index(&motions).unwrap();
    MotionCatalog::new(index.clips, 0.5).unwrap()
}

/// The robot standing in the nominal pose (URDF order), level, with these joint velocities.
pub fn standing_state(t: Nanos, dq: &[f64]) -> LowState {
    let model = RobotModel::tutu();
    let mut s = LowState::default();
    s.header.stamp = to_ros_time(t);
    for (j, q) in model.nominal_pose().iter().enumerate() {
        s.motor_state[j].q = *q;
        s.motor_state[j].dq = dq[j];
    }
    s.imu_orientation.w = 1.0;
    s
}

/// A runner holding the nominal pose, computed from the state stamped `input`.
pub fn runner_targets(input: Nanos) -> JointTargets {
    let model = RobotModel::tutu();
    let mut t = JointTargets {
        joint_names: model.joint_names().to_vec(),
        q: model.nominal_pose(),
        dq: vec![0.0; 12],
        kp: vec![40.0; 12],
        kd: vec![1.0; 12],
        tau_ff: vec![0.0; 12],
        ..Default::default()
    };
    t.input_stamp = to_ros_time(input);
    t
}
