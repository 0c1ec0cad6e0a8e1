//! The `onnx` backend on the shipped test policy (random weights, policies/locomotion_test): the
//! observation layout term by term, the 10-frame history, and action → targets by joint name; and
//! on the trained student, the teacher's clock.

use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

use abot_estimator::BaseEstimate;
use abot_msgs::abot_msgs::msg::LowState;
use abot_policy::{Engine, OnnxModel};
use abot_robot::RobotModel;
use nalgebra::{UnitQuaternion, Vector3};
use perceptive_locomotion::{GaitConfig, GaitMode, LocomotionBackend, OnnxLocomotion, TrotGait};

fn policy(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/locomotion_test").join(file)
}

/// A state whose every value says where it came from: q = q0 + 0.01·(j+1), dq = 0.1·(j+1) in
/// URDF order.
fn state() -> (LowState, BaseEstimate) {
    let robot = RobotModel::tutu();
    let mut s = LowState::default();
    for (j, q0) in robot.nominal_pose().iter().enumerate() {
        s.motor_state[j].q = q0 + 0.01 * (j + 1) as f64;
        s.motor_state[j].dq = 0.1 * (j + 1) as f64;
    }
    let estimate = BaseEstimate {
        orientation: UnitQuaternion::identity(),
        angular_velocity: Vector3::new(1.0, 2.0, 3.0),
        linear_velocity_world: Vector3::zeros(),
        linear_velocity_body: Vector3::zeros(),
        position: Vector3::zeros(),
        contacts: [true; 4],
    };
    (s, estimate)
}

fn close(a: f32, b: f64) -> bool {
    (f64::from(a) - b).abs() < 1e-6
}

#[test]
fn the_observation_frame_follows_the_contract_term_by_term() {
    let robot = RobotModel::tutu();
    let backend = OnnxLocomotion::load(&policy("policy.onnx"), &robot, 50.0).unwrap();
    let (s, estimate) = state();
    let frame = backend.frame(&s, &estimate, Vector3::new(0.5, 0.2, 0.3));
    assert_eq!(frame.len(), 45);
    // base_angular_velocity × 0.25
    assert!(close(frame[0], 0.25) && close(frame[1], 0.5) && close(frame[2], 0.75), "{:?}", &frame[0..3]);
    // projected_gravity: level → (0, 0, −1)
    assert!(close(frame[3], 0.0) && close(frame[4], 0.0) && close(frame[5], -1.0));
    // velocity_command × (2, 2, 0.25)
    assert!(close(frame[6], 1.0) && close(frame[7], 0.4) && close(frame[8], 0.075));
    // joint_position (q − q0) and joint_velocity × 0.05, in the POLICY's order (FR, FL, RR, RL).
    // The test policy lists its joints in the robot's motor order (policies/make_policies.py).
    for (k, name) in robot.motor_order().iter().enumerate() {
        let j = robot.joint_index(name).unwrap() as f64;
        assert!(close(frame[9 + k], 0.01 * (j + 1.0)), "joint_position[{k}] ({name}) = {}", frame[9 + k]);
        assert!(close(frame[21 + k], 0.05 * 0.1 * (j + 1.0)), "joint_velocity[{k}] ({name}) = {}", frame[21 + k]);
    }
    // last_action: none yet
    assert!(frame[33..45].iter().all(|a| *a == 0.0));
}

#[test]
fn a_step_feeds_ten_frames_and_turns_the_action_into_targets_by_joint_name() {
    let robot = RobotModel::tutu();
    let mut backend = OnnxLocomotion::load(&policy("policy.onnx"), &robot, 50.0).unwrap();
    let (s, estimate) = state();
    let command = Vector3::new(0.5, 0.0, 0.0);
    let frame = backend.frame(&s, &estimate, command);
    let out = backend.step(&s, &estimate, command, false, 0.02, None).unwrap();
    // The first frame fills the whole history (oldest first, 10 × 45).
    let stacked = backend.stacked_history();
    assert_eq!(stacked.len(), 450);
    assert!(stacked.chunks(45).all(|f| f == frame.as_slice()));
    // The same network run directly gives the action; q* = q0 + 0.25 a, matched by name.
    let mut direct = OnnxModel::load(&policy("policy.onnx")).unwrap();
    let action = direct.run(&[("obs", &stacked)]).unwrap()["action"].clone();
    for (k, name) in direct.contract.joint_names.iter().enumerate() {
        let j = robot.joint_index(name).unwrap();
        let expected = robot.nominal_pose()[j] + 0.25 * f64::from(action[k]);
        assert!((out.q[j] - expected).abs() < 1e-12, "{name}: {} vs {expected}", out.q[j]);
    }
    assert_eq!(out.kp, vec![40.0; 12]);
    // The next frame carries this action as last_action.
    let next = backend.frame(&s, &estimate, command);
    assert!(next[33..45].iter().zip(&action).all(|(a, b)| a == b));
}

#[test]
fn a_policy_that_does_not_fit_refuses_to_start_naming_the_field() {
    let robot = RobotModel::tutu();
    let error = OnnxLocomotion::load(&policy("policy_wrong_joint.onnx"), &robot, 50.0).err().unwrap();
    assert!(error.contains("field `joint_names`") && error.contains("FR_knee_joint"), "{error}");
    let error = OnnxLocomotion::load(&policy("policy.onnx"), &robot, 200.0).err().unwrap();
    assert!(error.contains("field `rate_hz`"), "{error}");
}

/// The trained student (policies/locomotion_student) observes its teacher's clock.
fn student() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/locomotion_student/policy.onnx")
}

#[test]
fn a_policy_that_observes_the_gait_clock_is_refused_without_a_trot() {
    let error = OnnxLocomotion::load(&student(), &RobotModel::tutu(), 50.0).err().unwrap();
    assert!(error.contains("`gait_clock`") && error.contains("no trot was given"), "{error}");
}

#[test]
fn the_trot_terms_are_the_state_of_a_trot_stepped_on_the_same_inputs() {
    let robot = RobotModel::tutu();
    let config = GaitConfig::default().with_envelope(&robot.profile().command_envelope);
    let trot = || TrotGait::new(robot.clone(), config.clone()).unwrap();
    let mut backend = OnnxLocomotion::load_with(&student(), &robot, 50.0, &Engine::Tract, Some(trot())).unwrap();
    let mut teacher = trot();
    let model = OnnxModel::load(&student()).unwrap();
    let terms = &model.contract.observation.as_ref().unwrap().terms;
    let offset = |name: &str| terms.iter().take_while(|t| t.name != name).map(|t| t.dim).sum::<usize>();
    let scale = |name: &str| terms.iter().find(|t| t.name == name).unwrap().scale.clone().unwrap();
    let (clock_at, integral_at, integral_scale) =
        (offset("gait_clock"), offset("gait_integral"), scale("gait_integral"));
    let (s, estimate) = state();
    let frame = backend.frame(&s, &estimate, Vector3::zeros()).len();
    let (mut phases, mut integrals) = (Vec::new(), Vec::new());
    for tick in 0..40 {
        let command = if tick < 30 { Vector3::new(0.5, 0.0, 0.3) } else { Vector3::zeros() };
        backend.step(&s, &estimate, command, true, 0.02, None).unwrap();
        LocomotionBackend::step(&mut teacher, &s, &estimate, command, true, 0.02, None).unwrap();
        let obs = backend.stacked_history();
        let newest = &obs[obs.len() - frame..];
        let clock = match teacher.mode() {
            GaitMode::Standing => [0.0, 0.0],
            _ => [(TAU * teacher.phase()).sin(), (TAU * teacher.phase()).cos()],
        };
        for (k, want) in clock.iter().enumerate() {
            assert!(
                close(newest[clock_at + k], *want),
                "tick {tick}: gait_clock[{k}] {} vs {want}",
                newest[clock_at + k]
            );
        }
        for k in 0..3 {
            let want = teacher.integral()[k] * integral_scale[k];
            let got = newest[integral_at + k];
            assert!(close(got, want), "tick {tick}: gait_integral[{k}] {got} vs {want}");
        }
        phases.push(teacher.phase());
        integrals.push(teacher.integral().norm());
    }
    // The trot did step (its phase went round at 0.02 s a tick) and its integral wound up on a
    // robot that does not move.
    assert!(phases.iter().any(|p| *p > 0.25) && phases.iter().any(|p| *p > 0.75), "{phases:?}");
    assert!(integrals.iter().any(|i| *i > 0.1), "{integrals:?}");
}
