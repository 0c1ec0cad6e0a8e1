//! Grading of simulated runs, shared by `abot eval` and the tests: one ground-truth sample type
//! (from the sim's `/sim/ground_truth`, which only evaluation reads, never the control path), one
//! tilt, one mean, one fall predicate. Pure: no DDS, no files.

use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::time::{from_ros_time, Nanos};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

pub use abot_robot::tilt_deg;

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

/// Tipped over or down on the ground.
pub fn is_fall(s: &GroundTruth) -> bool {
    s.tilt_deg > FALL_TILT_DEG || s.position.z < FALL_HEIGHT_M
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

/// The largest tilt of the samples, deg (0 for none).
pub fn worst_tilt<'a>(samples: impl IntoIterator<Item = &'a GroundTruth>) -> f64 {
    samples.into_iter().map(|s| s.tilt_deg).fold(0.0, f64::max)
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
}
