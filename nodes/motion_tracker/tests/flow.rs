//! The tracking observation's layout, the flow-matching integrator, and the whole ONNX tick
//! against Python onnxruntime (policies/tracking_random, random weights).

use std::path::{Path, PathBuf};

use abot_robot::RobotModel;
use motion_tracker::flow::{compose_residual, reverse_euler, FlowPolicy};
use motion_tracker::observation::{
    observation, orientation_error_6d, term, TrackingInputs, OBSERVATION_DIM, OBSERVATION_TERMS, STUDENT_DIM,
};
use nalgebra::{UnitQuaternion, Vector3};
use serde_json::Value;

#[test]
fn the_observation_table_pins_every_term() {
    let expected = [
        ("joint_position", 0, 12),
        ("joint_velocity", 12, 24),
        ("base_angular_velocity", 24, 27),
        ("orientation_error_6d", 27, 33),
        ("last_action", 33, 45),
        ("reference_joint_position", 45, 57),
        ("reference_joint_velocity", 57, 69),
    ];
    for ((name, range), (want, start, end)) in OBSERVATION_TERMS.iter().zip(expected) {
        assert_eq!((*name, range.start, range.end), (want, start, end));
    }
    assert_eq!(OBSERVATION_DIM, 69);
    assert_eq!(STUDENT_DIM, 101);
    // Distinct inputs land in their slices.
    let q0 = [0.0, 0.8, -1.5].repeat(4);
    let q: Vec<f64> = q0.iter().enumerate().map(|(i, v)| v + 0.01 * (i + 1) as f64).collect();
    let dq: Vec<f64> = (0..12).map(|i| 1.0 + i as f64).collect();
    let last: Vec<f64> = (0..12).map(|i| -0.1 * i as f64).collect();
    let rq: Vec<f64> = q0.iter().map(|v| v + 0.5).collect();
    let rdq: Vec<f64> = (0..12).map(|i| 100.0 + i as f64).collect();
    let o = observation(&TrackingInputs {
        q: &q,
        dq: &dq,
        default_pose: &q0,
        angular_velocity: Vector3::new(7.0, 8.0, 9.0),
        orientation: UnitQuaternion::identity(),
        reference_orientation: UnitQuaternion::identity(),
        last_action: &last,
        reference_q: &rq,
        reference_dq: &rdq,
    });
    assert!((o[term("joint_position")][3] - 0.04).abs() < 1e-12);
    assert_eq!(o[term("joint_velocity")][11], 12.0);
    assert_eq!(&o[term("base_angular_velocity")], &[7.0, 8.0, 9.0]);
    assert_eq!(&o[term("orientation_error_6d")], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    assert_eq!(o[term("last_action")][5], -0.5);
    assert!(o[term("reference_joint_position")].iter().all(|v| (v - 0.5).abs() < 1e-12));
    assert_eq!(o[term("reference_joint_velocity")][0], 100.0);
}

#[test]
fn the_orientation_error_is_the_reference_seen_from_the_robot() {
    let robot = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3);
    let reference = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5);
    let e = orientation_error_6d(&robot, &reference);
    let (s, c) = 0.2f64.sin_cos();
    let expected = [c, s, 0.0, -s, c, 0.0];
    for (a, b) in e.iter().zip(expected) {
        assert!((a - b).abs() < 1e-12, "{e:?}");
    }
}

#[test]
fn reverse_euler_matches_the_analytic_results() {
    // v = λ·a: each step multiplies by (1 − λ/D), so D steps give a₁·(1 − λ/D)^D exactly.
    let (lambda, steps) = (0.7, 5);
    let a = reverse_euler(vec![1.0, -2.0], steps, |a, _| a.iter().map(|x| lambda * x).collect());
    let factor = (1.0f64 - lambda / steps as f64).powi(steps as i32);
    assert!((a[0] - factor).abs() < 1e-12 && (a[1] + 2.0 * factor).abs() < 1e-12, "{a:?}");
    // v = c constant: the exact flow a(0) = a(1) − c.
    let a = reverse_euler(vec![0.25], 5, |_, _| vec![1.5]);
    assert!((a[0] - (0.25 - 1.5)).abs() < 1e-12);
    // v = 2t, evaluated at t = 1, 0.8, …, 0.2 (the report's schedule): a − 0.2·2·(1+0.8+0.6+0.4+0.2).
    let mut times = Vec::new();
    let a = reverse_euler(vec![0.0], 5, |_, t| {
        times.push(t);
        vec![2.0 * t]
    });
    assert_eq!(times.len(), 5);
    for (t, want) in times.iter().zip([1.0, 0.8, 0.6, 0.4, 0.2]) {
        assert!((t - want).abs() < 1e-12, "{times:?}");
    }
    assert!((a[0] + 1.2).abs() < 1e-9, "{a:?}");
}

#[test]
fn the_residual_is_clipped_and_scaled() {
    let total = compose_residual(&[1.0, 1.0, 1.0], &[0.3, 2.0, -9.0], 0.2, 0.5);
    let expected = [1.06, 1.1, 0.9];
    for (a, b) in total.iter().zip(expected) {
        assert!((a - b).abs() < 1e-12, "{total:?}");
    }
}

fn policies() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/tracking_random")
}

fn tensor(v: &Value) -> Vec<f32> {
    v["data"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect()
}

#[test]
fn a_whole_flow_tick_equals_python_onnxruntime_within_1e_5() {
    let text = std::fs::read_to_string(policies().join("reference.json")).unwrap();
    let reference: Value = serde_json::from_str(&text).unwrap();
    let mut policy = FlowPolicy::load(&policies(), &RobotModel::tutu(), 0).unwrap();
    let cases = reference["tick"]["cases"].as_array().unwrap();
    let mut worst: f64 = 0.0;
    for case in cases {
        let i = &case["inputs"];
        let eps: Vec<f64> = tensor(&i["eps"]).iter().map(|x| f64::from(*x)).collect();
        let out = policy
            .tick(&tensor(&i["window"]), &tensor(&i["history"]), &tensor(&i["proprio"]), &tensor(&i["reference"]), &eps)
            .unwrap();
        let o = &case["outputs"];
        let pairs: [(Vec<f64>, Vec<f32>); 4] = [
            (out.mu.iter().map(|x| f64::from(*x)).collect(), tensor(&o["mu"])),
            (out.a_flow.clone(), tensor(&o["a_flow"])),
            (out.delta.clone(), tensor(&o["delta"])),
            (out.a_total.clone(), tensor(&o["a_total"])),
        ];
        for (ours, theirs) in pairs {
            assert_eq!(ours.len(), theirs.len());
            for (a, b) in ours.iter().zip(theirs) {
                worst = worst.max((a - f64::from(b)).abs());
            }
        }
    }
    println!("{} whole ticks (VAE + encoder + 5 Euler steps + residual): largest difference {worst:.2e}", cases.len());
    assert!(worst < 1e-5, "{worst}");
}

#[test]
fn the_seeded_noise_repeats_run_to_run() {
    let mut a = FlowPolicy::load(&policies(), &RobotModel::tutu(), 42).unwrap();
    let mut b = FlowPolicy::load(&policies(), &RobotModel::tutu(), 42).unwrap();
    assert_eq!(a.noise(), b.noise());
    assert_ne!(a.noise(), FlowPolicy::load(&policies(), &RobotModel::tutu(), 43).unwrap().noise());
}
