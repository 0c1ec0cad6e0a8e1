//! Goal-directed locomotion (report §3.3.2): a spatial goal, held in the odometry frame so it stays
//! put while the robot moves, becomes the velocity command
//! u = [k_xy (x − d_x), k_xy y, k_ψ atan2(y, max(x, ε))], clipped, with (x, y) the goal in the base
//! frame, until the robot is within tolerance of it.

use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::time::from_ros_time;
use abot_robot::tf::{Frames, TfBuffer};
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};

/// Gains and limits of the approach law (launch-config parameters).
#[derive(Debug, Clone)]
pub struct ApproachConfig {
    /// §3.3.2's k_xy (1/s), k_ψ (1/s), forward standoff d_x (m) and ε (m).
    pub k_xy: f64,
    pub k_yaw: f64,
    pub standoff: f64,
    pub epsilon: f64,
    /// Goal reached within this distance, m.
    pub tolerance: f64,
    /// Clip limits of the command, m/s and rad/s.
    pub max_forward: f64,
    pub max_lateral: f64,
    pub max_yaw_rate: f64,
    /// The gait cannot creep slower than this: the planar command is raised to it until reached.
    pub min_speed: f64,
    /// Goals farther than this are refused (a typo in a frame, not a walk), m.
    pub max_distance: f64,
}

impl Default for ApproachConfig {
    fn default() -> Self {
        ApproachConfig {
            k_xy: 1.0,
            k_yaw: 1.0,
            standoff: 0.0,
            epsilon: 0.1,
            tolerance: 0.05,
            max_forward: 0.5,
            max_lateral: 0.3,
            max_yaw_rate: 0.8,
            min_speed: 0.1,
            max_distance: 50.0,
        }
    }
}

impl ApproachConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("k_xy", self.k_xy),
            ("k_yaw", self.k_yaw),
            ("epsilon", self.epsilon),
            ("tolerance", self.tolerance),
            ("max_forward", self.max_forward),
            ("max_lateral", self.max_lateral),
            ("max_yaw_rate", self.max_yaw_rate),
            ("max_distance", self.max_distance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("approach.{name} must be > 0, got {v}"));
            }
        }
        if !(self.standoff.is_finite() && self.min_speed.is_finite() && self.min_speed >= 0.0) {
            return Err("approach.standoff and approach.min_speed must be finite (min_speed >= 0)".into());
        }
        Ok(())
    }
}

/// A goal position in the odometry frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    pub x: f64,
    pub y: f64,
}

/// Planar base pose (x, y, yaw) from odometry.
pub(crate) fn base_pose(odometry: &Odometry) -> (Vector2<f64>, f64) {
    let p = &odometry.pose.pose.position;
    let o = &odometry.pose.pose.orientation;
    let (_, _, yaw) = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)).euler_angles();
    (Vector2::new(p.x, p.y), yaw)
}

pub(crate) fn rotate(v: Vector2<f64>, angle: f64) -> Vector2<f64> {
    let (s, c) = angle.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// A goal's pose must be a pose: finite position, and an orientation that is a rotation (finite,
/// not the zero quaternion). The approach uses only x and y, but a malformed pose says the sender
/// is broken, so the goal is refused rather than half used.
pub fn check_pose(pose: &PoseStamped) -> Result<(), String> {
    let (p, o) = (&pose.pose.position, &pose.pose.orientation);
    if ![p.x, p.y, p.z].iter().all(|v| v.is_finite()) {
        return Err(format!("goal position ({}, {}, {}) is not finite", p.x, p.y, p.z));
    }
    let norm = (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z).sqrt();
    // ROS tools send unit quaternions; allow rounding, refuse zero, NaN and garbage.
    if !(norm.is_finite() && (0.9..=1.1).contains(&norm)) {
        return Err(format!(
            "goal orientation (x {}, y {}, z {}, w {}) is not a rotation (norm {norm:.3}, want 1)",
            o.x, o.y, o.z, o.w
        ));
    }
    Ok(())
}

/// Where a goal's frame is: the graph's base and odom frames, or `/tf`.
pub struct GoalFrames<'a> {
    pub frames: &'a Frames,
    /// The URDF's root link (the same rigid body as `frames.base`).
    pub root: &'a str,
    pub tf: &'a TfBuffer,
}

impl Goal {
    /// The goal of a `/goal_pose` message in the odometry frame. Goals in the base frame (or the
    /// URDF's root) are placed with `/odom`; in any other frame, with the transform from it to
    /// odom that `/tf` gives at the goal's stamp (the newest for stamp zero, tf2's convention), e.g.
    /// a nav stack's `map` through its map → odom, or a camera's frame.
    pub fn from_pose(
        pose: &PoseStamped,
        odometry: Option<&Odometry>,
        frames: &GoalFrames,
        config: &ApproachConfig,
    ) -> Result<Goal, String> {
        check_pose(pose)?;
        let p = &pose.pose.position;
        let local = Vector2::new(p.x, p.y);
        let odometry = odometry.ok_or("a goal needs odometry (/odom), none yet")?;
        let (position, yaw) = base_pose(odometry);
        let odom = &frames.frames.odom;
        let goal = match pose.header.frame_id.as_str() {
            f if f == frames.frames.base || f == frames.root => position + rotate(local, yaw),
            f if f == odom => local,
            other => {
                let stamp = from_ros_time(&pose.header.stamp);
                let at = (stamp != 0).then_some(stamp);
                let placed = frames.tf.lookup(odom, other, at).map_err(|e| {
                    format!("goal frame `{other}`: {e} (without /tf: `{}` or `{odom}`)", frames.frames.base)
                })?;
                (placed * nalgebra::Point3::new(p.x, p.y, p.z)).coords.xy()
            }
        };
        let distance = (goal - position).norm();
        if distance.is_nan() || distance > config.max_distance {
            return Err(format!("goal is {distance:.1} m away, more than {} m", config.max_distance));
        }
        Ok(Goal { x: goal.x, y: goal.y })
    }

    /// The goal in the base frame.
    pub fn in_base(&self, odometry: &Odometry) -> Vector2<f64> {
        let (position, yaw) = base_pose(odometry);
        rotate(Vector2::new(self.x, self.y) - position, -yaw)
    }

    /// §3.3.2's command towards the goal, or None once within tolerance.
    pub fn approach(&self, odometry: &Odometry, c: &ApproachConfig) -> Option<Twist> {
        approach_command(self.in_base(odometry), c)
    }
}

/// §3.3.2's command towards a point `g` in the base frame (a goal, a hand), clipped; None once
/// within tolerance of the standoff.
pub fn approach_command(g: Vector2<f64>, c: &ApproachConfig) -> Option<Twist> {
    let offset = Vector2::new(g.x - c.standoff, g.y);
    if offset.norm() <= c.tolerance {
        return None;
    }
    let mut u = Vector3::new(c.k_xy * offset.x, c.k_xy * offset.y, c.k_yaw * g.y.atan2(g.x.max(c.epsilon)));
    let planar = u.xy().norm();
    if planar > 0.0 && planar < c.min_speed {
        u.x *= c.min_speed / planar;
        u.y *= c.min_speed / planar;
    }
    let mut twist = Twist::default();
    twist.linear.x = u.x.clamp(-c.max_forward, c.max_forward);
    twist.linear.y = u.y.clamp(-c.max_lateral, c.max_lateral);
    twist.angular.z = u.z.clamp(-c.max_yaw_rate, c.max_yaw_rate);
    Some(twist)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odometry_at(x: f64, y: f64, yaw: f64) -> Odometry {
        let mut o = Odometry::default();
        (o.pose.pose.position.x, o.pose.pose.position.y) = (x, y);
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let q = q.quaternion();
        let r = &mut o.pose.pose.orientation;
        (r.w, r.x, r.y, r.z) = (q.w, q.i, q.j, q.k);
        o
    }

    fn no_tf() -> GoalFrames<'static> {
        static FRAMES: std::sync::LazyLock<Frames> = std::sync::LazyLock::new(Frames::default);
        static TF: std::sync::LazyLock<TfBuffer> = std::sync::LazyLock::new(TfBuffer::default);
        GoalFrames { frames: &FRAMES, root: "base", tf: &TF }
    }

    fn goal_msg(frame: &str, x: f64, y: f64) -> PoseStamped {
        let mut g = PoseStamped::default();
        g.header.frame_id = frame.into();
        (g.pose.position.x, g.pose.position.y) = (x, y);
        g
    }

    #[test]
    fn the_command_follows_the_reports_law_and_is_clipped() {
        let c = ApproachConfig { k_xy: 0.5, k_yaw: 2.0, standoff: 0.3, ..Default::default() };
        let goal = Goal { x: 0.8, y: 0.2 };
        let u = goal.approach(&odometry_at(0.0, 0.0, 0.0), &c).unwrap();
        assert!((u.linear.x - 0.5 * (0.8 - 0.3)).abs() < 1e-12);
        assert!((u.linear.y - 0.5 * 0.2).abs() < 1e-12);
        assert!((u.angular.z - (2.0 * 0.2f64.atan2(0.8)).min(0.8)).abs() < 1e-12);
        let far = Goal { x: 10.0, y: -10.0 }.approach(&odometry_at(0.0, 0.0, 0.0), &c).unwrap();
        assert_eq!((far.linear.x, far.linear.y, far.angular.z), (0.5, -0.3, -0.8));
    }

    #[test]
    fn a_goal_behind_turns_the_robot_through_epsilon() {
        let c = ApproachConfig::default();
        let u = Goal { x: -1.0, y: 0.5 }.approach(&odometry_at(0.0, 0.0, 0.0), &c).unwrap();
        assert!((u.angular.z - (0.5f64.atan2(c.epsilon)).min(c.max_yaw_rate)).abs() < 1e-12);
    }

    #[test]
    fn base_goals_are_held_in_odom_so_they_stay_put_as_the_robot_moves() {
        let c = ApproachConfig::default();
        let start = odometry_at(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let goal = Goal::from_pose(&goal_msg("base", 2.0, 0.0), Some(&start), &no_tf(), &c).unwrap();
        assert!((goal.x - 1.0).abs() < 1e-12 && (goal.y - 4.0).abs() < 1e-12, "{goal:?}");
        let halfway = odometry_at(1.0, 3.0, std::f64::consts::FRAC_PI_2);
        let g = goal.in_base(&halfway);
        assert!((g.x - 1.0).abs() < 1e-12 && g.y.abs() < 1e-12, "{g:?}");
        assert!(goal.approach(&odometry_at(1.0, 3.95, 0.0), &c).is_none(), "within tolerance");
    }

    #[test]
    fn bad_goals_are_refused_with_reasons() {
        let c = ApproachConfig::default();
        let here = odometry_at(0.0, 0.0, 0.0);
        assert!(Goal::from_pose(&goal_msg("map", 1.0, 0.0), Some(&here), &no_tf(), &c).unwrap_err().contains("map"));
        assert!(Goal::from_pose(&goal_msg("base", 1.0, 0.0), None, &no_tf(), &c).unwrap_err().contains("odometry"));
        assert!(Goal::from_pose(&goal_msg("odom", f64::NAN, 0.0), Some(&here), &no_tf(), &c)
            .unwrap_err()
            .contains("finite"));
        assert!(Goal::from_pose(&goal_msg("odom", 1e6, 0.0), Some(&here), &no_tf(), &c).unwrap_err().contains("away"));
    }

    #[test]
    fn near_the_goal_the_command_does_not_fall_below_what_the_gait_can_do() {
        let c = ApproachConfig::default();
        let u = Goal { x: 0.1, y: 0.0 }.approach(&odometry_at(0.0, 0.0, 0.0), &c).unwrap();
        assert!((u.linear.x - c.min_speed).abs() < 1e-12);
    }
}
