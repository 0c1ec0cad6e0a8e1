//! The tracking observation of report §3.1.3: 69 values = a 45-d proprioceptive block
//! [q − q0 (12), q̇ (12), base angular velocity (3), 6-D torso orientation difference to the
//! reference (6), last action (12)] and a 24-d reference command [reference joint positions
//! relative to q0 (12), reference joint velocities (12)]. Joint values are in the policy's joint
//! order. The flow student adds a 10-frame history of past 45-d blocks and the 32-d VAE latent of
//! the 20-frame lookahead window (69 + 32 = 101, §3.1.3).

use std::ops::Range;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

pub const PROPRIO_DIM: usize = 45;
pub const REFERENCE_DIM: usize = 24;
pub const OBSERVATION_DIM: usize = PROPRIO_DIM + REFERENCE_DIM;
/// Past proprioceptive frames the student sees (§3.1.3).
pub const HISTORY: usize = 10;
/// Frames of the lookahead reference window the VAE encodes, and its latent size (§3.1.3).
pub const LOOKAHEAD: usize = 20;
pub const LATENT_DIM: usize = 32;
pub const STUDENT_DIM: usize = OBSERVATION_DIM + LATENT_DIM;

/// Every term's slice of the 69-d observation: the one table the code and the tests use.
pub const OBSERVATION_TERMS: [(&str, Range<usize>); 7] = [
    ("joint_position", 0..12),
    ("joint_velocity", 12..24),
    ("base_angular_velocity", 24..27),
    ("orientation_error_6d", 27..33),
    ("last_action", 33..45),
    ("reference_joint_position", 45..57),
    ("reference_joint_velocity", 57..69),
];

/// The slice of a named term.
pub fn term(name: &str) -> Range<usize> {
    OBSERVATION_TERMS.iter().find(|(n, _)| *n == name).map(|(_, r)| r.clone()).expect("a term of the table")
}

/// What one tick of the tracker knows, joint values in the policy's order.
#[derive(Debug, Clone)]
pub struct TrackingInputs<'a> {
    pub q: &'a [f64],
    pub dq: &'a [f64],
    pub default_pose: &'a [f64],
    /// Base angular velocity, base frame.
    pub angular_velocity: Vector3<f64>,
    /// world ← base of the robot (IMU) and of the reference (heading-aligned to the robot's at the
    /// start of the clip).
    pub orientation: UnitQuaternion<f64>,
    pub reference_orientation: UnitQuaternion<f64>,
    pub last_action: &'a [f64],
    pub reference_q: &'a [f64],
    pub reference_dq: &'a [f64],
}

/// The torso orientation difference R_robotᵀ·R_ref as its first two columns (the 6-D rotation
/// representation; identity is [1, 0, 0, 0, 1, 0]).
pub fn orientation_error_6d(robot: &UnitQuaternion<f64>, reference: &UnitQuaternion<f64>) -> [f64; 6] {
    let m: Matrix3<f64> = (robot.inverse() * reference).to_rotation_matrix().into_inner();
    [m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)]]
}

/// The 69-d observation.
pub fn observation(x: &TrackingInputs) -> [f64; OBSERVATION_DIM] {
    let mut o = [0.0; OBSERVATION_DIM];
    let mut put = |name: &str, values: &mut dyn Iterator<Item = f64>| {
        let range = term(name);
        let len = range.len();
        let mut n = 0;
        for (slot, v) in o[range].iter_mut().zip(values) {
            *slot = v;
            n += 1;
        }
        assert_eq!(n, len, "term `{name}` has {len} values");
    };
    put("joint_position", &mut x.q.iter().zip(x.default_pose).map(|(q, q0)| q - q0));
    put("joint_velocity", &mut x.dq.iter().copied());
    put("base_angular_velocity", &mut x.angular_velocity.iter().copied());
    put("orientation_error_6d", &mut orientation_error_6d(&x.orientation, &x.reference_orientation).into_iter());
    put("last_action", &mut x.last_action.iter().copied());
    put("reference_joint_position", &mut x.reference_q.iter().zip(x.default_pose).map(|(q, q0)| q - q0));
    put("reference_joint_velocity", &mut x.reference_dq.iter().copied());
    o
}

/// One frame of the lookahead window: [reference q − q0 (12), reference q̇ (12)], normalized by
/// the contract's per-feature mean and std.
pub fn window_frame(
    reference_q: &[f64],
    reference_dq: &[f64],
    default_pose: &[f64],
    mean: &[f64],
    std: &[f64],
) -> Vec<f64> {
    let raw = reference_q.iter().zip(default_pose).map(|(q, q0)| q - q0).chain(reference_dq.iter().copied());
    raw.zip(mean.iter().zip(std)).map(|(v, (m, s))| (v - m) / s).collect()
}
