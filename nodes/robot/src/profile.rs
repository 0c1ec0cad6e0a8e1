//! The robot profile (`urdf/<robot>.yaml`, read with the URDF beside it): the robot facts the URDF
//! cannot hold — the driver's motor and foot order, named poses, gains and gain limits, loop rates,
//! and the velocity command envelope of the locomotion runner. `RobotModel::from_urdf_file` loads
//! both and validates one against the other.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

/// The file, section by section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotProfile {
    /// The driver's motor order: index i of `LowState.motor_state` / `LowCmd.motor_cmd` is this
    /// joint. A permutation of the URDF's actuated joints.
    pub motor_order: Vec<String>,
    /// The driver's foot order in `LowState.foot_force`: URDF links.
    pub foot_order: Vec<String>,
    /// Named poses per joint kind; `nominal` (standing) and `lying` must be there.
    pub poses: BTreeMap<String, LegPose>,
    pub gains: Gains,
    pub rates: Rates,
    pub command_envelope: CommandEnvelope,
    /// The cameras by name (`HandLandmarks.camera`); none when the section is absent.
    #[serde(default)]
    pub cameras: BTreeMap<String, Camera>,
    /// The LiDAR; none when the section is absent.
    #[serde(default)]
    pub lidar: Option<Lidar>,
    /// Unitree's low-level interface (the bridge's `go2` backend); none when the section is absent.
    #[serde(default)]
    pub unitree_go: Option<UnitreeGo>,
}

/// What Unitree's low-level interface (`unitree_go/LowState`) leaves to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitreeGo {
    /// N per count of `LowState.foot_force` (int16).
    pub foot_force_n_per_count: f64,
}

/// A spinning LiDAR on a URDF link: `channels` rings about the link's x axis, from `fov_deg` off
/// the axis (the rim) to the axis, each swept through 360° in `horizontal_steps` steps per scan,
/// `rate_hz` scans a second. Points are reported in the link's frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lidar {
    pub link: String,
    pub channels: u32,
    pub horizontal_steps: u32,
    pub rate_hz: f64,
    pub fov_deg: f64,
    /// [min, max] range of a return, m.
    pub range_m: [f64; 2],
}

impl Lidar {
    /// Points in a full scan.
    pub fn points_per_scan(&self) -> usize {
        self.channels as usize * self.horizontal_steps as usize
    }

    /// Unit ray directions of a full scan in the link's frame, column by column: column j at
    /// azimuth 2π j / horizontal_steps from +y towards +z, ring k at fov_deg · (1 − k / (channels
    /// − 1)) off the x axis (the sim casts the same pattern: `mujoco_sim/lidar.py`'s `directions`).
    pub fn directions(&self) -> Vec<Vector3<f64>> {
        let mut out = Vec::with_capacity(self.points_per_scan());
        for j in 0..self.horizontal_steps {
            let az = std::f64::consts::TAU * j as f64 / self.horizontal_steps as f64;
            for k in 0..self.channels {
                let off = self.fov_deg.to_radians() * (1.0 - k as f64 / (self.channels.max(2) - 1) as f64);
                out.push(Vector3::new(off.cos(), off.sin() * az.cos(), off.sin() * az.sin()));
            }
        }
        out
    }

    /// The seconds one sweep takes (a scan period).
    pub fn sweep_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// When in its sweep the LiDAR measured a point of the link's frame, as a fraction of the
    /// sweep in [0, 1): its azimuth about the x axis from +y towards +z, over a full turn (the
    /// order `directions` casts the columns in, one sweep a scan period). Fast: an arctangent
    /// within 0.3° (under a thousandth of a sweep); a point on the axis is at 0.
    #[inline]
    pub fn sweep_fraction(p: [f32; 3]) -> f32 {
        // Without branches, so that a scan's points go through it in vector registers.
        let (y, z) = (p[1], p[2]);
        let (ay, az) = (y.abs(), z.abs());
        let r = ay.min(az) / ay.max(az).max(f32::MIN_POSITIVE);
        // atan(r) on [0, 1] in quarter turns: (π/4 r + 0.273 r (1 − r)) / (π/2).
        let octant = r * (0.5 + 0.173_803 * (1.0 - r));
        let from_y = if ay < az { 1.0 - octant } else { octant }; // from the ±y axis, quarter turns
        let upper = if y >= 0.0 { from_y } else { 2.0 - from_y }; // from +y, on the z >= 0 side
        let turns = if z >= 0.0 { upper } else { 4.0 - upper } * 0.25;
        if turns >= 1.0 {
            0.0
        } else {
            turns
        }
    }

    fn validate(&self) -> Result<(), String> {
        if self.channels == 0 || self.horizontal_steps == 0 {
            return Err(format!("{} channels x {} steps", self.channels, self.horizontal_steps));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(format!("rate_hz must be > 0, got {}", self.rate_hz));
        }
        if !(self.fov_deg.is_finite() && self.fov_deg > 0.0 && self.fov_deg <= 180.0) {
            return Err(format!("fov_deg must be in (0, 180], got {}", self.fov_deg));
        }
        let [lo, hi] = self.range_m;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi) {
            return Err(format!("range_m must be [min, max] with 0 <= min < max, got {:?}", self.range_m));
        }
        Ok(())
    }
}

/// A pinhole camera on a URDF link that looks along its x axis (y left, z up). Pixels: u to the
/// right from the left edge, v down from the top; the principal point in the image centre.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub link: String,
    pub width: u32,
    pub height: u32,
    pub hfov_deg: f64,
    pub vfov_deg: f64,
}

impl Camera {
    fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("an image of {} x {} pixels", self.width, self.height));
        }
        for (name, v) in [("hfov_deg", self.hfov_deg), ("vfov_deg", self.vfov_deg)] {
            if !(v.is_finite() && v > 0.0 && v < 180.0) {
                return Err(format!("{name} must be in (0, 180), got {v}"));
            }
        }
        Ok(())
    }

    /// Focal lengths (fx, fy) and principal point (cx, cy), pixels.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        let (w, h) = (self.width as f64, self.height as f64);
        let fx = w / 2.0 / (self.hfov_deg.to_radians() / 2.0).tan();
        let fy = h / 2.0 / (self.vfov_deg.to_radians() / 2.0).tan();
        (fx, fy, w / 2.0, h / 2.0)
    }

    /// The pixel (u, v) of a point in the camera link's frame; None behind the camera or off the image.
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        if p.x <= 0.0 {
            return None;
        }
        let (fx, fy, cx, cy) = self.intrinsics();
        let (u, v) = (cx - fx * p.y / p.x, cy - fy * p.z / p.x);
        ((0.0..=self.width as f64).contains(&u) && (0.0..=self.height as f64).contains(&v)).then_some((u, v))
    }

    /// The unit ray through pixel (u, v), in the camera link's frame.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let (fx, fy, cx, cy) = self.intrinsics();
        Vector3::new(1.0, -(u - cx) / fx, -(v - cy) / fy).normalize()
    }
}

/// A joint configuration given per joint kind, the same on every leg (rad).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegPose {
    pub hip: f64,
    pub thigh: f64,
    pub calf: f64,
}

impl LegPose {
    /// hip, thigh, calf.
    pub fn values(&self) -> [f64; 3] {
        [self.hip, self.thigh, self.calf]
    }
}

/// Proportional and derivative gains (Nm/rad, Nm s/rad).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pd {
    pub kp: f64,
    pub kd: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Posture holding and moves, the reference tracker, the policies' PD.
    pub stand: Pd,
    /// No command above these reaches a motor.
    pub max: Pd,
    /// Damping (watchdog, e-stop, fault): kp 0 and this kd.
    pub damping_kd: f64,
}

/// Loop rates, Hz.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rates {
    /// The motor loop (bridge, robot driver, sim).
    pub motor_hz: f64,
    /// The decision tick (arbiter, runners, policies).
    pub decision_hz: f64,
}

impl Rates {
    /// The decision period, ns.
    pub fn decision_period_ns(&self) -> i64 {
        (1e9 / self.decision_hz).round() as i64
    }
}

impl RobotProfile {
    /// Reads and checks a profile on its own (`RobotModel::from_urdf_file` also checks it against
    /// the URDF); every error names the file and the field.
    pub fn from_file(path: impl AsRef<Path>) -> Result<RobotProfile, String> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn parse(text: &str) -> Result<RobotProfile, String> {
        let profile: RobotProfile = serde_yaml::from_str(text).map_err(|e| e.to_string())?;
        profile.validate()?;
        Ok(profile)
    }

    fn validate(&self) -> Result<(), String> {
        self.command_envelope.validate().map_err(|e| format!("command_envelope.{e}"))?;
        for (name, camera) in &self.cameras {
            camera.validate().map_err(|e| format!("cameras.{name}: {e}"))?;
        }
        if let Some(lidar) = &self.lidar {
            lidar.validate().map_err(|e| format!("lidar: {e}"))?;
        }
        if let Some(go) =
            self.unitree_go.filter(|g| !(g.foot_force_n_per_count.is_finite() && g.foot_force_n_per_count > 0.0))
        {
            return Err(format!("unitree_go.foot_force_n_per_count must be > 0, got {}", go.foot_force_n_per_count));
        }
        for name in ["nominal", "lying"] {
            if !self.poses.contains_key(name) {
                return Err(format!("poses: `{name}` is missing"));
            }
        }
        let g = &self.gains;
        for (name, v, max) in [
            ("gains.stand.kp", g.stand.kp, g.max.kp),
            ("gains.stand.kd", g.stand.kd, g.max.kd),
            ("gains.damping_kd", g.damping_kd, g.max.kd),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(format!("{name} must be in (0, gains.max], got {v}"));
            }
        }
        for (name, v) in [("rates.motor_hz", self.rates.motor_hz), ("rates.decision_hz", self.rates.decision_hz)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0, got {v}"));
            }
        }
        let ratio = self.rates.motor_hz / self.rates.decision_hz;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
            return Err(format!("rates: motor_hz must be a multiple of decision_hz, got {ratio}x"));
        }
        Ok(())
    }

    /// The stand gains as the arbiter and runners send them, and their bounds.
    pub fn stand(&self) -> Pd {
        self.gains.stand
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
    /// A component beyond this many times its axis limit is garbage, not a command: refused (by
    /// the locomotion runner, and by the arbiter before it would start a walk on it).
    pub reject_beyond: f64,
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
            ("reject_beyond", self.reject_beyond - 1.0),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0, got {v}"));
            }
        }
        Ok(())
    }

    /// Whether (v_x, v_y, ω_z) is a command at all: finite, and no component beyond
    /// `reject_beyond` times its axis limit. The error names the component.
    pub fn check(&self, v: &Vector3<f64>) -> Result<(), String> {
        let parts = [
            ("linear.x", v.x, -self.max_backward, self.max_forward),
            ("linear.y", v.y, -self.max_lateral, self.max_lateral),
            ("angular.z", v.z, -self.max_yaw_rate, self.max_yaw_rate),
        ];
        for (name, value, lower, upper) in parts {
            if !value.is_finite() {
                return Err(format!("{name} is {value}"));
            }
            if value.abs() > self.reject_beyond * upper.max(-lower) {
                return Err(format!("{name} = {value} is far beyond its limit [{lower}, {upper}]"));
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
    fn the_lidar_pattern_is_a_dome_of_unit_rays_from_the_fov_edge_to_the_link_axis() {
        let profile = RobotProfile::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml")).unwrap();
        let lidar = profile.lidar.unwrap();
        let rays = lidar.directions();
        assert_eq!(rays.len(), lidar.points_per_scan());
        assert!(rays.iter().all(|r| (r.norm() - 1.0).abs() < 1e-12));
        let off_axis = |r: &Vector3<f64>| r.x.clamp(-1.0, 1.0).acos().to_degrees();
        // Column 0: ring 0 at the field of view's edge (towards +y at azimuth 0), the last on x.
        assert!((off_axis(&rays[0]) - lidar.fov_deg).abs() < 1e-9 && rays[0].y > 0.0);
        assert!(off_axis(&rays[lidar.channels as usize - 1]) < 1e-6);
        assert!(rays.iter().all(|r| off_axis(r) <= lidar.fov_deg + 1e-9));
    }

    #[test]
    fn a_rays_place_in_the_sweep_is_its_column_over_the_columns() {
        let lidar = RobotProfile::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml"))
            .unwrap()
            .lidar
            .unwrap();
        let (steps, channels) = (lidar.horizontal_steps as usize, lidar.channels as usize);
        for (i, r) in lidar.directions().iter().enumerate() {
            if r.y.hypot(r.z) < 1e-6 {
                continue; // the ring on the axis has no azimuth
            }
            let f = Lidar::sweep_fraction([r.x as f32, r.y as f32, r.z as f32]) as f64;
            let want = (i / channels) as f64 / steps as f64;
            // Within a thousandth of a turn, around the wrap at 0 included.
            let off = (f - want + 0.5).rem_euclid(1.0) - 0.5;
            assert!(off.abs() < 1e-3 && (0.0..1.0).contains(&f), "ray {i}: {f} against {want}");
        }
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
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml")).unwrap();
        let error = RobotProfile::parse(&text.replace("damping_kd: 2.0", "damping_kd: 50.0")).unwrap_err();
        assert!(error.contains("gains.damping_kd"), "{error}");
        let error = RobotProfile::parse(&text.replace("  lying:", "  folded:")).unwrap_err();
        assert!(error.contains("`lying` is missing"), "{error}");
        let error = RobotProfile::parse(&text.replace("decision_hz: 50.0", "decision_hz: 60.0")).unwrap_err();
        assert!(error.contains("multiple"), "{error}");
        let error = RobotProfile::parse(&text.replace("hfov_deg: 120.0", "hfov_deg: 190.0")).unwrap_err();
        assert!(error.contains("cameras.front: hfov_deg"), "{error}");
    }

    #[test]
    fn a_camera_projects_and_unprojects_the_same_ray() {
        let profile = RobotProfile::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml")).unwrap();
        let camera = &profile.cameras["front"];
        // Straight ahead is the image centre; up and left are up and left in the image.
        assert_eq!(camera.project(&Vector3::new(2.0, 0.0, 0.0)), Some((320.0, 240.0)));
        let (u, v) = camera.project(&Vector3::new(1.0, 0.3, 0.2)).unwrap();
        assert!(u < 320.0 && v < 240.0);
        let ray = camera.ray(u, v);
        assert!((ray - Vector3::new(1.0, 0.3, 0.2).normalize()).norm() < 1e-12);
        // The image's edge is at half the field of view; behind the camera is nothing.
        let edge = (60f64).to_radians().tan();
        assert!((camera.project(&Vector3::new(1.0, edge * 0.999, 0.0)).unwrap().0).abs() < 1.0);
        assert_eq!(camera.project(&Vector3::new(1.0, edge * 1.01, 0.0)), None);
        assert_eq!(camera.project(&Vector3::new(-1.0, 0.0, 0.0)), None);
    }
}
