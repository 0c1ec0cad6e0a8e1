//! Grading of simulated runs, shared by `abot eval` and the tests: one ground-truth sample type
//! (from the sim's `/sim/ground_truth`, which only evaluation reads, never the control path), one
//! tilt, one mean, one fall predicate. Pure: no DDS, no files.

use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::time::{from_ros_time, Nanos};
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};

pub use abot_robot::tilt_deg;

pub mod terrain;

/// One ground-truth sample of the base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    pub time: Nanos,
    /// World frame, m.
    pub position: Vector3<f64>,
    /// world ← base.
    pub orientation: UnitQuaternion<f64>,
    /// Angle between the base's up axis and the world's, deg.
    pub tilt_deg: f64,
    /// Heading, rad.
    pub yaw: f64,
    /// Yaw rate, rad/s (the world z component of the angular velocity).
    pub yaw_rate: f64,
    /// Base linear velocity in the base frame, m/s.
    pub velocity_body: Vector3<f64>,
}

impl GroundTruth {
    /// From the sim's odometry message (frame `world`, child `base`, twist in `base`).
    pub fn from_odometry(odom: &Odometry) -> GroundTruth {
        let o = &odom.pose.pose.orientation;
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z));
        let (p, v) = (&odom.pose.pose.position, &odom.twist.twist.linear);
        GroundTruth {
            time: from_ros_time(&odom.header.stamp),
            position: Vector3::new(p.x, p.y, p.z),
            orientation,
            tilt_deg: tilt_deg(&orientation),
            yaw: orientation.euler_angles().2,
            yaw_rate: odom.twist.twist.angular.z,
            velocity_body: Vector3::new(v.x, v.y, v.z),
        }
    }
}

/// A fall: tipped beyond this, or the base this low.
pub const FALL_TILT_DEG: f64 = 45.0;
pub const FALL_HEIGHT_M: f64 = 0.15;

/// Joint positions may pass a URDF limit by this much before it counts as a violation (MuJoCo's
/// joint limits are soft constraints: a hard landing presses a joint a little beyond its range).
pub const POSITION_SLACK_RAD: f64 = 0.05;

/// Tipped over or down on the ground.
pub fn is_fall(s: &GroundTruth) -> bool {
    is_fall_on(s, 0.0)
}

/// Tipped over or down on a ground at height `ground_z` (raised terrain, the floor of a gap).
pub fn is_fall_on(s: &GroundTruth, ground_z: f64) -> bool {
    s.tilt_deg > FALL_TILT_DEG || s.position.z - ground_z < FALL_HEIGHT_M
}

/// The mean; NaN for no values (so an empty window never passes for a good one).
pub fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Mean, median, P90 and max of a set of values (NaN for none): an evaluation's summary row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub mean: f64,
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

/// The [`Spread`] of `values` (percentiles by the nearest rank).
pub fn spread(values: &[f64]) -> Spread {
    if values.is_empty() {
        return Spread { mean: f64::NAN, median: f64::NAN, p90: f64::NAN, max: f64::NAN };
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Spread { mean: mean(v.iter().copied()), median: at(0.5), p90: at(0.9), max: v[v.len() - 1] }
}

/// The largest tilt of the samples, deg (0 for none).
pub fn worst_tilt<'a>(samples: impl IntoIterator<Item = &'a GroundTruth>) -> f64 {
    samples.into_iter().map(|s| s.tilt_deg).fold(0.0, f64::max)
}

/// How a disturbed walk counts as recovered: the planar velocity averaged over `window` within
/// `tolerance` of the command and the tilt under `max_tilt_deg`, held for `hold`.
#[derive(Debug, Clone, Copy)]
pub struct Recovery {
    pub window: Nanos,
    /// m/s
    pub tolerance: f64,
    pub max_tilt_deg: f64,
    pub hold: Nanos,
}

impl Recovery {
    /// Seconds from `from` (the end of the disturbance) until the walk is recovered; None if it
    /// never is within the samples.
    pub fn time(&self, samples: &[GroundTruth], from: Nanos, command: Vector2<f64>) -> Option<f64> {
        let window_mean = |t: Nanos| {
            let v: Vec<Vector2<f64>> = samples
                .iter()
                .filter(|u| u.time > t - self.window && u.time <= t)
                .map(|u| u.velocity_body.xy())
                .collect();
            v.iter().sum::<Vector2<f64>>() / v.len().max(1) as f64
        };
        let ok =
            |s: &GroundTruth| (window_mean(s.time) - command).norm() < self.tolerance && s.tilt_deg < self.max_tilt_deg;
        let after: Vec<&GroundTruth> = samples.iter().filter(|s| s.time >= from).collect();
        for (k, s) in after.iter().enumerate() {
            let held: Vec<&&GroundTruth> = after[k..].iter().take_while(|u| u.time <= s.time + self.hold).collect();
            // The whole hold must be in the samples (10 ms of slack for the sample period).
            if held.last().is_some_and(|u| u.time >= s.time + self.hold - 10_000_000) && held.iter().all(|u| ok(u)) {
                return Some((s.time - from) as f64 / 1e9);
            }
        }
        None
    }
}

/// How straight a walk went (report Table 9's omnidirectional tracking).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineTracking {
    /// Distance from the commanded line where the robot had covered the distance (or at the end), m.
    pub deviation: f64,
    /// How far the heading turned, rad.
    pub heading_drift: f64,
    /// How far it went along the commanded direction, m.
    pub covered: f64,
}

/// `walking`: the samples from the start of the walk; `direction`: the commanded direction in the
/// body frame at the start; graded where `distance` along it was covered, or at the last sample.
pub fn line_tracking(walking: &[GroundTruth], direction: Vector2<f64>, distance: f64) -> LineTracking {
    let (Some(start), Some(last)) = (walking.first(), walking.last()) else {
        return LineTracking { deviation: f64::NAN, heading_drift: f64::NAN, covered: 0.0 };
    };
    let (sin, cos) = start.yaw.sin_cos();
    // The commanded direction in the world, from the heading at the start.
    let axis = Vector2::new(cos * direction.x - sin * direction.y, sin * direction.x + cos * direction.y);
    let along = |s: &GroundTruth| (s.position.xy() - start.position.xy()).dot(&axis);
    let end = walking.iter().find(|s| along(s) >= distance).unwrap_or(last);
    let offset = end.position.xy() - start.position.xy();
    let drift = (end.yaw - start.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    LineTracking {
        deviation: (offset - axis * offset.dot(&axis)).norm(),
        heading_drift: drift.abs(),
        covered: along(end),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_from_odometry_and_the_grades_of_a_run() {
        let mut odom = Odometry::default();
        odom.header.stamp.sec = 2;
        odom.pose.pose.position.z = 0.33;
        // Rolled 30 degrees about x, yawed 90 degrees.
        let q = UnitQuaternion::from_euler_angles(30f64.to_radians(), 0.0, std::f64::consts::FRAC_PI_2);
        let o = &mut odom.pose.pose.orientation;
        (o.w, o.x, o.y, o.z) = (q.w, q.i, q.j, q.k);
        let s = GroundTruth::from_odometry(&odom);
        assert_eq!(s.time, 2_000_000_000);
        assert!((s.tilt_deg - 30.0).abs() < 1e-9 && (s.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!(!is_fall(&s));
        assert!(is_fall(&GroundTruth { position: Vector3::new(0.0, 0.0, 0.1), ..s }));
        assert!(is_fall(&GroundTruth { tilt_deg: 50.0, ..s }));
        assert!(mean(std::iter::empty()).is_nan());
        assert_eq!(mean([1.0, 2.0, 6.0].into_iter()), 3.0);
        assert_eq!(worst_tilt(&[s, GroundTruth { tilt_deg: 40.0, ..s }]), 40.0);
    }

    /// A walk at 0.5 m/s along x from (0, 0) heading +y (yaw 90 deg), sampled at 100 Hz.
    fn walk(seconds: f64, sideways: f64) -> Vec<GroundTruth> {
        let yaw = std::f64::consts::FRAC_PI_2;
        let orientation = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        (0..(seconds * 100.0) as i64)
            .map(|k| {
                let t = k as f64 / 100.0;
                GroundTruth {
                    time: k * 10_000_000,
                    position: Vector3::new(-sideways * t, 0.5 * t, 0.33),
                    orientation,
                    tilt_deg: 1.0,
                    yaw,
                    yaw_rate: 0.0,
                    velocity_body: Vector3::new(0.5, sideways, 0.0),
                }
            })
            .collect()
    }

    #[test]
    fn a_straight_walk_tracks_its_line_and_a_drifting_one_deviates() {
        let t = line_tracking(&walk(5.0, 0.0), Vector2::new(1.0, 0.0), 2.0);
        assert!(t.deviation < 1e-9 && t.heading_drift < 1e-9 && (t.covered - 2.0).abs() < 0.01, "{t:?}");
        let t = line_tracking(&walk(5.0, 0.1), Vector2::new(1.0, 0.0), 2.0);
        assert!((t.deviation - 0.4).abs() < 0.01, "{t:?}");
        assert!(line_tracking(&[], Vector2::new(1.0, 0.0), 2.0).deviation.is_nan());
    }

    #[test]
    fn recovery_is_the_first_moment_the_walk_holds_its_command() {
        let mut samples = walk(4.0, 0.0);
        for s in samples.iter_mut().filter(|s| s.time < 1_000_000_000) {
            s.velocity_body.y = 0.6; // shoved sideways for the first second
        }
        let r = Recovery { window: 100_000_000, tolerance: 0.15, max_tilt_deg: 10.0, hold: 500_000_000 };
        let t = r.time(&samples, 0, Vector2::new(0.5, 0.0)).unwrap();
        assert!((1.0..1.2).contains(&t), "{t}");
        assert_eq!(r.time(&samples, 0, Vector2::new(1.5, 0.0)), None);
    }
}
