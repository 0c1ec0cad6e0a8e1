//! The robot profile (`urdf/<robot>.yaml`): robot facts the URDF cannot hold. Today: the velocity
//! command envelope of the locomotion runner.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

/// The file, section by section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotProfile {
    pub command_envelope: CommandEnvelope,
}

impl RobotProfile {
    /// Reads and validates a profile; every error names the file and the field.
    pub fn from_file(path: impl AsRef<Path>) -> Result<RobotProfile, String> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let profile: RobotProfile = serde_yaml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        profile.command_envelope.validate().map_err(|e| format!("{}: command_envelope.{e}", path.display()))?;
        Ok(profile)
    }
}

/// Velocity commands (v_x, v_y, ω_z) the gait supports: the ellipsoid whose semi-axes are the
/// per-axis limits, and how fast the executed command may change.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandEnvelope {
    pub max_forward: f64,
    pub max_backward: f64,
    pub max_lateral: f64,
    pub max_yaw_rate: f64,
    pub max_acceleration: f64,
    pub max_deceleration: f64,
    pub max_yaw_acceleration: f64,
    pub max_yaw_deceleration: f64,
}

impl CommandEnvelope {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_forward", self.max_forward),
            ("max_backward", self.max_backward),
            ("max_lateral", self.max_lateral),
            ("max_yaw_rate", self.max_yaw_rate),
            ("max_acceleration", self.max_acceleration),
            ("max_deceleration", self.max_deceleration),
            ("max_yaw_acceleration", self.max_yaw_acceleration),
            ("max_yaw_deceleration", self.max_yaw_deceleration),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0, got {v}"));
            }
        }
        Ok(())
    }

    /// The ellipsoid's semi-axes for a command in this direction.
    fn semi_axes(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(if v.x >= 0.0 { self.max_forward } else { self.max_backward }, self.max_lateral, self.max_yaw_rate)
    }

    /// How far out `v` is: ≤ 1 inside the envelope, 1 on its surface.
    pub fn extent(&self, v: &Vector3<f64>) -> f64 {
        v.component_div(&self.semi_axes(v)).norm()
    }

    /// `v` if inside, else scaled back onto the surface along its own direction; and whether it
    /// was outside.
    pub fn project(&self, v: &Vector3<f64>) -> (Vector3<f64>, bool) {
        let extent = self.extent(v);
        if extent <= 1.0 {
            (*v, false)
        } else {
            (v / extent, true)
        }
    }

    /// The point of the surface in the direction of `direction` (any non-zero vector).
    pub fn edge(&self, direction: &Vector3<f64>) -> Vector3<f64> {
        direction / self.extent(direction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tutu() -> CommandEnvelope {
        RobotProfile::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml")).unwrap().command_envelope
    }

    #[test]
    fn inside_passes_outside_is_scaled_onto_the_surface_keeping_its_direction() {
        let e = tutu();
        let inside = Vector3::new(0.46, 0.39, 0.29); // the command: inside, passed as is
        assert_eq!(e.project(&inside), (inside, false));
        let corner = Vector3::new(1.0, 0.5, 1.0); // every axis at its limit: too much together
        let (p, outside) = e.project(&corner);
        assert!(outside && (e.extent(&p) - 1.0).abs() < 1e-12);
        assert!((p.normalize() - corner.normalize()).norm() < 1e-12);
        assert!((e.project(&Vector3::new(-3.0, 0.0, 0.0)).0.x + e.max_backward).abs() < 1e-12);
        assert!((e.edge(&Vector3::new(0.0, 1.0, 0.0)).y - e.max_lateral).abs() < 1e-12);
    }

    #[test]
    fn a_bad_profile_is_refused_naming_the_field() {
        let mut e = tutu();
        e.max_lateral = 0.0;
        assert!(e.validate().unwrap_err().contains("max_lateral"));
    }
}
