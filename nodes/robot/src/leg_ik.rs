//! Closed-form IK of a hip-roll / thigh-pitch / knee-pitch leg (the Go2-class layout of tutu.urdf).
//!
//! With the hip joint at `hip` in the base frame, the foot relative to it is
//! `p = Rx(q1) · [ (0, d, 0) + Ry(q2) · ((0, 0, −l1) + Ry(q3) · (0, 0, −l2)) ]`.
//! The bracket's sagittal part `v = (vx, 0, vz)` is a planar two-link arm, and the hip roll turns
//! `(d, vz)` into `(py, pz)`, so `py² + pz² = d² + vz²`.

use nalgebra::{Isometry3, Vector3};

use crate::ModelError;

const STRUCTURE_TOLERANCE: f64 = 1e-9;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeometry {
    pub leg: &'static str,
    /// Hip joint origin in the base frame.
    pub hip: Vector3<f64>,
    /// Lateral offset of the thigh joint from the hip joint (+ left, − right).
    pub lateral: f64,
    pub thigh_length: f64,
    pub calf_length: f64,
}

impl LegGeometry {
    /// Reads the geometry off the joint chain, refusing chains the closed form does not describe.
    pub fn from_chain(
        leg: &'static str,
        origins: [Isometry3<f64>; 3],
        axes: [Vector3<f64>; 3],
        foot: Isometry3<f64>,
    ) -> Result<Self, ModelError> {
        let bad = |what: &str| ModelError::Urdf(format!("leg {leg}: analytic leg IK needs {what}"));
        let near = |a: &Vector3<f64>, b: Vector3<f64>| (a - b).norm() < STRUCTURE_TOLERANCE;
        if !near(&axes[0], Vector3::x()) || !near(&axes[1], Vector3::y()) || !near(&axes[2], Vector3::y()) {
            return Err(bad("axes hip = x, thigh = y, calf = y"));
        }
        if origins.iter().chain([&foot]).any(|o| o.rotation.angle() > STRUCTURE_TOLERANCE) {
            return Err(bad("joint origins without rotation"));
        }
        let thigh = origins[1].translation.vector;
        let calf = origins[2].translation.vector;
        let toe = foot.translation.vector;
        if thigh.x.abs() + thigh.z.abs() > STRUCTURE_TOLERANCE {
            return Err(bad("the thigh joint offset from the hip along y only"));
        }
        if calf.x.abs() + calf.y.abs() > STRUCTURE_TOLERANCE || toe.x.abs() + toe.y.abs() > STRUCTURE_TOLERANCE {
            return Err(bad("the calf joint and the foot below their parents along z only"));
        }
        if calf.z >= 0.0 || toe.z >= 0.0 {
            return Err(bad("the calf joint and the foot below their parents"));
        }
        Ok(LegGeometry {
            leg,
            hip: origins[0].translation.vector,
            lateral: thigh.y,
            thigh_length: -calf.z,
            calf_length: -toe.z,
        })
    }

    /// Joint angles (hip, thigh, calf) for a foot target in the base frame, knee bent backwards
    /// (calf angle negative).
    pub fn solve(&self, target: &Vector3<f64>) -> Result<[f64; 3], ModelError> {
        if !target.iter().all(|v| v.is_finite()) {
            return Err(ModelError::NonFinite("IK target"));
        }
        let unreachable =
            |why| ModelError::Unreachable { leg: self.leg.to_string(), x: target.x, y: target.y, z: target.z, why };
        let p = target - self.hip;
        let (d, l1, l2) = (self.lateral, self.thigh_length, self.calf_length);
        let yz_squared = p.y * p.y + p.z * p.z;
        if yz_squared <= d * d {
            return Err(unreachable("closer to the hip roll axis than the thigh offset"));
        }
        // Foot below the thigh joint in the rolled frame.
        let vz = -(yz_squared - d * d).sqrt();
        let hip = p.z.atan2(p.y) - vz.atan2(d);
        let vx = p.x;
        let r_squared = vx * vx + vz * vz;
        let cos_knee = (r_squared - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if cos_knee > 1.0 {
            return Err(unreachable("farther than the stretched leg"));
        }
        if cos_knee < -1.0 {
            return Err(unreachable("closer than the folded leg"));
        }
        let knee = -cos_knee.acos();
        let (a, b) = (l1 + l2 * knee.cos(), l2 * knee.sin());
        let thigh = (-vx).atan2(-vz) - b.atan2(a);
        Ok([wrap(hip), wrap(thigh), knee])
    }
}

/// Angle in (−π, π].
fn wrap(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(std::f64::consts::TAU);
    if wrapped > std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}
