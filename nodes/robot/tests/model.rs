//! Kinematics and statics of the Tutu model, checked against themselves (IK against FK, Jacobians
//! against finite differences, gravity torques against the potential energy). The comparison with
//! MuJoCo's kinematics of the same URDF lives in tests/robot_vs_mujoco.rs.

use abot_robot::{ModelError, RobotModel, GRAVITY};
use nalgebra::{UnitQuaternion, Vector3};

fn model() -> RobotModel {
    RobotModel::tutu()
}

#[test]
fn joint_table_is_by_name_with_urdf_limits() {
    let m = model();
    assert_eq!(m.num_joints(), 12);
    for leg in ["FL", "FR", "RL", "RR"] {
        for (part, effort) in [("hip", 23.7), ("thigh", 23.7), ("calf", 45.4)] {
            let index = m.joint_index(&format!("{leg}_{part}_joint")).unwrap();
            let limits = m.limits(index);
            assert_eq!(limits.effort, effort, "{leg}_{part}");
            assert!(limits.lower < limits.upper && limits.velocity > 0.0);
        }
    }
    assert!(matches!(m.joint_index("FL_knee_joint"), Err(ModelError::UnknownJoint(_))));
    assert!((14.0..16.0).contains(&m.total_mass()), "{}", m.total_mass());
}

#[test]
fn reorder_matches_by_name_and_rejects_missing_or_unknown_joints() {
    let m = model();
    let mut names: Vec<String> = m.joint_names().to_vec();
    names.reverse();
    let values: Vec<f64> = (0..12).map(|i| i as f64).collect();
    let reordered = m.reorder_from(&names, &values).unwrap();
    assert_eq!(reordered[0], 11.0);
    assert_eq!(reordered[11], 0.0);
    names[0] = "bogus_joint".into();
    assert!(m.reorder_from(&names, &values).is_err());
    assert!(m.reorder_from(&names[..11], &values[..11]).is_err());
}

#[test]
fn nominal_pose_stands_level_with_feet_under_the_hips() {
    let m = model();
    let q = m.nominal_pose();
    let feet: Vec<Vector3<f64>> = (0..4).map(|leg| m.foot_position(&q, leg).unwrap()).collect();
    for f in &feet {
        assert!((f.z - feet[0].z).abs() < 1e-12);
        assert!((-0.34..-0.28).contains(&f.z), "foot height {}", f.z);
    }
    // Left/right mirror images.
    assert!((feet[0].y + feet[1].y).abs() < 1e-12 && (feet[0].x - feet[1].x).abs() < 1e-12);
}

#[test]
fn leg_ik_round_trips_fk_over_a_grid_of_reachable_points() {
    let m = model();
    let q0 = m.nominal_pose();
    let mut solved = 0;
    let mut tried = 0;
    for leg in 0..4 {
        let centre = m.foot_position(&q0, leg).unwrap();
        for ix in -4..=4 {
            for iy in -4..=4 {
                for iz in -4..=4 {
                    let target = centre + Vector3::new(ix as f64 * 0.03, iy as f64 * 0.02, iz as f64 * 0.02);
                    tried += 1;
                    let angles = match m.leg_ik(leg, &target) {
                        Ok(angles) => angles,
                        Err(ModelError::Unreachable { .. } | ModelError::OutsideLimits { .. }) => continue,
                        Err(other) => panic!("{other}"),
                    };
                    let mut q = q0.clone();
                    for (k, &j) in m.legs()[leg].joints.iter().enumerate() {
                        q[j] = angles[k];
                    }
                    let reached = m.foot_position(&q, leg).unwrap();
                    assert!((reached - target).norm() < 1e-9, "leg {leg}: {target:?} -> {reached:?}");
                    solved += 1;
                }
            }
        }
    }
    // The grid spans ±12 cm × ±8 cm × ±8 cm around the standing foot: most of it is reachable
    // (the rest stretches the knee past its limit).
    assert!(solved as f64 > 0.8 * tried as f64, "{solved}/{tried} solved");
}

#[test]
fn leg_ik_recovers_joint_angles_across_the_workspace() {
    let m = model();
    let mut q = m.nominal_pose();
    for hip in [-0.6, -0.2, 0.0, 0.3, 0.7] {
        for thigh in [-0.4, 0.3, 0.8, 1.5, 2.2] {
            for calf in [-2.6, -2.0, -1.5, -1.0] {
                // The closed form returns the branch with the foot below the thigh joint.
                let (l1, l2) = (0.213, 0.213);
                if -l1 * f64::cos(thigh) - l2 * f64::cos(thigh + calf) > -0.02 {
                    continue;
                }
                for leg in 0..4 {
                    let joints = m.legs()[leg].joints;
                    q[joints[0]] = hip;
                    q[joints[1]] = thigh;
                    q[joints[2]] = calf;
                    let foot = m.foot_position(&q, leg).unwrap();
                    let angles = m.leg_ik(leg, &foot).unwrap();
                    for (k, expected) in [hip, thigh, calf].iter().enumerate() {
                        assert!((angles[k] - expected).abs() < 1e-9, "leg {leg} joint {k}: {angles:?}");
                    }
                }
            }
        }
    }
}

#[test]
fn unreachable_targets_are_errors_not_nan() {
    let m = model();
    let hip = m.legs()[0].geometry.hip;
    for target in [hip + Vector3::new(0.0, 0.0, -1.0), hip, hip + Vector3::new(0.0, 0.0, -0.01)] {
        match m.leg_ik(0, &target) {
            Err(ModelError::Unreachable { .. }) | Err(ModelError::OutsideLimits { .. }) => {}
            other => panic!("{target:?}: expected an error, got {other:?}"),
        }
    }
    assert!(matches!(m.leg_ik(0, &Vector3::new(f64::NAN, 0.0, -0.3)), Err(ModelError::NonFinite(_))));
    // Reachable geometrically but beyond the hip limit: a foot far out to the side, above the hip.
    let error = m.leg_ik(0, &(hip + Vector3::new(0.0, 0.3, 0.05))).unwrap_err();
    assert!(matches!(error, ModelError::OutsideLimits { .. }), "{error}");
    assert!(error.to_string().contains("FL_hip_joint"), "{error}");
}

#[test]
fn foot_jacobian_matches_finite_differences() {
    let m = model();
    let mut q = m.nominal_pose();
    q[1] = 1.1;
    q[0] = 0.2;
    let h = 1e-6;
    for leg in 0..4 {
        let jacobian = m.foot_jacobian(&q, leg).unwrap();
        for (column, &joint) in m.legs()[leg].joints.iter().enumerate() {
            let (mut plus, mut minus) = (q.clone(), q.clone());
            plus[joint] += h;
            minus[joint] -= h;
            let numeric = (m.foot_position(&plus, leg).unwrap() - m.foot_position(&minus, leg).unwrap()) / (2.0 * h);
            assert!((numeric - jacobian.column(column)).norm() < 1e-8, "leg {leg} col {column}");
        }
    }
}

#[test]
fn com_and_point_jacobians_match_finite_differences() {
    let m = model();
    let q: Vec<f64> = m.nominal_pose().iter().enumerate().map(|(j, v)| v + 0.05 * (j as f64 - 5.0)).collect();
    let poses = m.forward_kinematics(&q).unwrap();
    let com = m.com_jacobian(&poses);
    let calf = m.link_index("FR_calf").unwrap();
    let on_calf = poses.get(calf).transform_point(&nalgebra::Point3::new(0.01, -0.02, -0.1)).coords;
    let point = m.point_jacobian(&poses, calf, &on_calf);
    let local = poses.get(calf).inverse_transform_point(&on_calf.into());
    let h = 1e-6;
    for joint in 0..m.num_joints() {
        let (mut plus, mut minus) = (q.clone(), q.clone());
        plus[joint] += h;
        minus[joint] -= h;
        let numeric = (m.center_of_mass(&plus).unwrap() - m.center_of_mass(&minus).unwrap()) / (2.0 * h);
        assert!((numeric - com.column(joint)).norm() < 1e-8, "CoM column {joint}");
        let at = |q: &[f64]| m.forward_kinematics(q).unwrap().get(calf).transform_point(&local).coords;
        let numeric = (at(&plus) - at(&minus)) / (2.0 * h);
        assert!((numeric - point.column(joint)).norm() < 1e-8, "calf point column {joint}");
    }
}

/// Potential energy of the links below (and including) one leg's hip, base fixed and level.
fn leg_potential(m: &RobotModel, q: &[f64]) -> f64 {
    // The whole robot's potential with the base fixed: only leg links move, so its gradient is the
    // gravity torque on the leg joints.
    m.center_of_mass(q).unwrap().z * m.total_mass() * GRAVITY
}

#[test]
fn swing_leg_torques_balance_gravity() {
    let m = model();
    let mut q = m.nominal_pose();
    q[0] = 0.3;
    q[4] = 1.3;
    let (tau, forces) = m.gravity_compensation(&q, &UnitQuaternion::identity(), [false; 4]).unwrap();
    assert_eq!(forces, [0.0; 4]);
    let h = 1e-6;
    for joint in 0..12 {
        let (mut plus, mut minus) = (q.clone(), q.clone());
        plus[joint] += h;
        minus[joint] -= h;
        // Holding still needs τ = ∂V/∂q.
        let dv = (leg_potential(&m, &plus) - leg_potential(&m, &minus)) / (2.0 * h);
        assert!((tau[joint] - dv).abs() < 1e-6, "joint {joint}: {} vs {dv}", tau[joint]);
    }
}

#[test]
fn standing_weight_is_shared_by_the_stance_feet() {
    let m = model();
    let q = m.nominal_pose();
    let weight = m.total_mass() * GRAVITY;
    let (tau, forces) = m.gravity_compensation(&q, &UnitQuaternion::identity(), [true; 4]).unwrap();
    assert!((forces.iter().sum::<f64>() - weight).abs() < 1e-9);
    assert!(forces.iter().all(|&f| f > 0.0));
    // Left and right legs mirror each other: same pitch torques.
    let idx = |n: &str| m.joint_index(n).unwrap();
    assert!((tau[idx("FL_calf_joint")] - tau[idx("FR_calf_joint")]).abs() < 1e-9);
    // Knees work against the weight: for a backward-bent knee that is a negative calf torque on
    // a straightening moment... either way it must be substantial and below the motor's limit.
    for leg in ["FL", "FR", "RL", "RR"] {
        let t = tau[idx(&format!("{leg}_calf_joint"))].abs();
        assert!(t > 1.0 && t < 45.4, "{leg} calf torque {t}");
    }
    // Diagonal pair: the two feet carry everything, moments about the CoM still balance.
    let (_, pair) = m.gravity_compensation(&q, &UnitQuaternion::identity(), [true, false, false, true]).unwrap();
    assert!((pair[0] + pair[3] - weight).abs() < 1e-6 && pair[1] == 0.0 && pair[2] == 0.0);
}

#[test]
fn tilted_base_turns_gravity_in_the_base_frame() {
    let m = model();
    let q = m.nominal_pose();
    let level = m.gravity_compensation(&q, &UnitQuaternion::identity(), [false; 4]).unwrap().0;
    let pitched = m.gravity_compensation(&q, &UnitQuaternion::from_euler_angles(0.0, 0.3, 0.0), [false; 4]).unwrap().0;
    let thigh = m.joint_index("FL_thigh_joint").unwrap();
    assert!((level[thigh] - pitched[thigh]).abs() > 1e-3);
}

#[test]
fn bad_joint_vectors_are_rejected() {
    let m = model();
    assert!(matches!(m.forward_kinematics(&[0.0; 11]), Err(ModelError::WrongLength { expected: 12, got: 11 })));
    let mut q = m.nominal_pose();
    q[3] = f64::INFINITY;
    assert!(matches!(m.forward_kinematics(&q), Err(ModelError::NonFinite(_))));
}
