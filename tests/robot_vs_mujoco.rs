//! Forward kinematics of every link of urdf/tutu.urdf agrees with MuJoCo's kinematics of the same
//! file to 1e-6 m (and the same rotation), across random and limit configurations.

use std::io::Write;
use std::process::Stdio;

use abot_integration::{python_script, root};
use abot_robot::RobotModel;
use nalgebra::{Quaternion, UnitQuaternion};
use serde_json::{json, Value};

/// A small deterministic generator (no test depends on a random seed).
fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn fk_of_every_link_matches_mujoco() {
    let model = RobotModel::tutu();
    let mut configs: Vec<Vec<f64>> = vec![vec![0.0; 12], model.nominal_pose()];
    let mut state = 42;
    for _ in 0..20 {
        configs.push(
            (0..12)
                .map(|j| {
                    let l = model.limits(j);
                    l.lower + (l.upper - l.lower) * lcg(&mut state)
                })
                .collect(),
        );
    }
    configs.push((0..12).map(|j| model.limits(j).lower).collect());
    configs.push((0..12).map(|j| model.limits(j).upper).collect());
    // Configurations go to MuJoCo by joint name, never by position.
    let named: Vec<Value> = configs
        .iter()
        .map(|q| Value::Object(model.joint_names().iter().cloned().zip(q.iter().map(|v| json!(v))).collect()))
        .collect();
    let mut child =
        python_script("tests/python/mujoco_fk.py").stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    let request = json!({"urdf": root().join("urdf/tutu.urdf"), "configs": named});
    child.stdin.take().unwrap().write_all(request.to_string().as_bytes()).unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "mujoco_fk.py failed");
    let reply: Value = serde_json::from_slice(&output.stdout).unwrap();
    let bodies = reply["bodies"].as_array().unwrap();
    assert_eq!(bodies.len(), configs.len());
    let mut worst_position = 0.0f64;
    let mut worst_angle = 0.0f64;
    for (q, mujoco) in configs.iter().zip(bodies) {
        let poses = model.forward_kinematics(q).unwrap();
        for link in model.link_names() {
            let ours = poses.get(model.link_index(link).unwrap());
            let theirs = &mujoco[link];
            assert!(!theirs.is_null(), "MuJoCo has no body `{link}`");
            let p: Vec<f64> = theirs["pos"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let w: Vec<f64> = theirs["quat_wxyz"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let position_error = (ours.translation.vector - nalgebra::Vector3::new(p[0], p[1], p[2])).norm();
            let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w[0], w[1], w[2], w[3]));
            let angle_error = ours.rotation.angle_to(&rotation);
            worst_position = worst_position.max(position_error);
            worst_angle = worst_angle.max(angle_error);
            assert!(position_error < 1e-6, "{link} at {q:?}: {position_error} m off");
            assert!(angle_error < 1e-6, "{link} at {q:?}: {angle_error} rad off");
        }
    }
    println!(
        "{} links x {} configurations: worst position error {worst_position:.2e} m, rotation {worst_angle:.2e} rad",
        model.link_names().count(),
        configs.len()
    );
}
