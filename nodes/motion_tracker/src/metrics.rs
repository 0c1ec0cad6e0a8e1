//! Tracking quality (report §5.1.1): MPJPE, the mean over time and bodies of the distance between
//! the robot's and the reference's Cartesian body positions, in mm; and the early-termination
//! tests of a rollout (fall, root divergence, velocity explosion).

use abot_robot::RobotModel;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// A rollout fails when the base tips beyond this, the root strays this far from the
/// reference's, or a joint or the base moves this fast.
pub const FALL_TILT_DEG: f64 = 45.0;
pub const ROOT_DIVERGENCE_M: f64 = 0.5;
pub const JOINT_SPEED_LIMIT: f64 = 30.0;
pub const BASE_SPEED_LIMIT: f64 = 5.0;

/// The world positions of every link (bodies) of a pose.
pub fn body_positions(robot: &RobotModel, root: &Isometry3<f64>, q: &[f64]) -> Vec<Vector3<f64>> {
    let poses = robot.forward_kinematics(q).expect("a full joint vector");
    (0..robot.link_names().count())
        .map(|l| root.transform_point(&Point3::from(poses.get(l).translation.vector)).coords)
        .collect()
}

/// Places a clip's root (which starts at the origin, heading +x) at the robot's pose when the
/// clip started: its planar position and heading, the clip's own height.
pub fn align(start: &Isometry3<f64>, clip_root: &Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = start.rotation.euler_angles();
    let p = start.translation.vector;
    let anchor = Isometry3::from_parts(
        Translation3::new(p.x, p.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    anchor * clip_root
}

/// Mean body-position error of one instant, m.
pub fn body_error(
    robot: &RobotModel,
    root: &Isometry3<f64>,
    q: &[f64],
    reference_root: &Isometry3<f64>,
    reference_q: &[f64],
) -> f64 {
    let (a, b) = (body_positions(robot, root, q), body_positions(robot, reference_root, reference_q));
    a.iter().zip(&b).map(|(x, y)| (x - y).norm()).sum::<f64>() / a.len() as f64
}

/// Why a rollout ended early, if it did.
pub fn termination(
    root: &Isometry3<f64>,
    reference_root: &Isometry3<f64>,
    joint_speeds: &[f64],
    base_speed: f64,
) -> Option<String> {
    let tilt = (root.rotation * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees();
    if tilt > FALL_TILT_DEG {
        return Some(format!("fell (tilt {tilt:.0} deg)"));
    }
    let divergence = (root.translation.vector - reference_root.translation.vector).norm();
    if divergence > ROOT_DIVERGENCE_M {
        return Some(format!("root diverged by {divergence:.2} m"));
    }
    if let Some(v) = joint_speeds.iter().find(|v| v.abs() > JOINT_SPEED_LIMIT) {
        return Some(format!("joint speed {v:.1} rad/s"));
    }
    if base_speed > BASE_SPEED_LIMIT {
        return Some(format!("base speed {base_speed:.1} m/s"));
    }
    None
}
