//! Coordinate frames as ROS 2 names them, and a small transform buffer: the model of tf2 (REP 105
//! names, a tree of frames each with one parent, static and time-stamped edges, lookups between any
//! two frames of one tree) without its I/O. The node shells feed it `/tf` and `/tf_static`.

use std::collections::{HashMap, VecDeque};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Nanoseconds on the node's clock (as `abot_msgs::time::Nanos`).
pub type Nanos = i64;

/// The graph's frame names (the launch config's `frames`; REP 105's by default).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Frames {
    /// The odometry frame: the estimator's world, continuous, drifting (REP 105 `odom`).
    pub odom: String,
    /// The robot's base (REP 105 `base_link`). When it is not the URDF's root link, `/tf_static`
    /// joins the two with an identity.
    pub base: String,
}

impl Default for Frames {
    fn default() -> Self {
        Frames { odom: "odom".into(), base: "base_link".into() }
    }
}

impl Frames {
    pub fn validate(&self) -> Result<(), String> {
        for (what, name) in [("odom", &self.odom), ("base", &self.base)] {
            check_name(name).map_err(|e| format!("frames.{what}: {e}"))?;
        }
        if self.odom == self.base {
            return Err(format!("frames: odom and base are both `{}`", self.odom));
        }
        Ok(())
    }
}

/// What `/tf_static` holds for the robot: every fixed joint of the URDF (feet, IMU, LiDAR,
/// cameras), and the graph's base frame joined to the URDF's root link by an identity when the
/// two names differ (REP 105's `base_link` over a URDF rooted at `base`). The moving legs are
/// `robot_state_publisher`'s, from `/robot_description` and `/joint_states`.
pub fn static_frames(model: &crate::RobotModel, frames: &Frames) -> Vec<crate::FixedFrame> {
    let root = model.root_link();
    let base = (frames.base != root).then(|| crate::FixedFrame {
        parent: frames.base.clone(),
        child: root.to_string(),
        pose: Isometry3::identity(),
    });
    base.into_iter().chain(model.fixed_frames()).collect()
}

/// A frame name as tf2 takes it: not empty, no leading `/` (tf2 refuses those), no whitespace.
pub fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        Err("an empty frame name".into())
    } else if name.starts_with('/') {
        Err(format!("frame `{name}` starts with `/` (tf2 names have none)"))
    } else if name.chars().any(|c| c.is_whitespace() || c.is_control()) {
        Err(format!("frame `{name:?}` holds whitespace"))
    } else {
        Ok(())
    }
}

/// One edge of the tree: the child frame's pose in its parent.
#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    /// Static: one pose for all time. Otherwise time-ordered samples.
    is_static: bool,
    samples: VecDeque<(Nanos, Isometry3<f64>)>,
}

/// tf2's buffer in miniature.
#[derive(Debug, Clone)]
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
    /// How long a time-stamped edge keeps its samples (tf2's cache time is 10 s).
    history: Nanos,
    /// How far outside an edge's samples a lookup at a time may reach (it then takes the nearest
    /// sample): the newest transform is always a little older than a message stamped now.
    tolerance: Nanos,
}

/// Default sample history, ns (tf2's default cache time).
pub const HISTORY: Nanos = 10_000_000_000;

impl TfBuffer {
    pub fn new(history: Nanos, tolerance: Nanos) -> Self {
        TfBuffer { edges: HashMap::new(), history, tolerance }
    }

    /// Adds `child`'s pose in `parent` at `stamp` (ignored for a static edge). Refused: bad names,
    /// a non-finite pose, a rotation that is not a unit quaternion (tf2's test: |q|² within 1e-5
    /// of 1, then it normalizes), and an edge that would close a loop. A new parent for a child
    /// replaces its edge, as in tf2.
    pub fn set(
        &mut self,
        parent: &str,
        child: &str,
        stamp: Nanos,
        translation: [f64; 3],
        rotation_wxyz: [f64; 4],
        is_static: bool,
    ) -> Result<(), String> {
        check_name(parent)?;
        check_name(child)?;
        if parent == child {
            return Err(format!("transform from `{child}` to itself"));
        }
        if !translation.iter().chain(&rotation_wxyz).all(|v| v.is_finite()) {
            return Err(format!("transform `{parent}` -> `{child}` is not finite"));
        }
        let [w, x, y, z] = rotation_wxyz;
        let norm2 = w * w + x * x + y * y + z * z;
        if (norm2 - 1.0).abs() > 1e-5 {
            return Err(format!(
                "transform `{parent}` -> `{child}`: rotation |q|² = {norm2:.6}, not a unit quaternion"
            ));
        }
        if self.ancestors(parent).any(|a| a == child) {
            return Err(format!(
                "transform `{parent}` -> `{child}` would close a loop (`{child}` is above `{parent}`)"
            ));
        }
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let pose = Isometry3::from_parts(Translation3::new(translation[0], translation[1], translation[2]), q);
        let edge = self.edges.entry(child.to_string()).or_insert_with(|| Edge {
            parent: parent.to_string(),
            is_static,
            samples: VecDeque::new(),
        });
        if edge.parent != parent || edge.is_static != is_static {
            *edge = Edge { parent: parent.to_string(), is_static, samples: VecDeque::new() };
        }
        if is_static {
            edge.samples = VecDeque::from([(0, pose)]);
            return Ok(());
        }
        let at = edge.samples.partition_point(|(t, _)| *t <= stamp);
        if at > 0 && edge.samples[at - 1].0 == stamp {
            edge.samples[at - 1].1 = pose;
        } else {
            edge.samples.insert(at, (stamp, pose));
        }
        let newest = edge.samples.back().map_or(stamp, |(t, _)| *t);
        while edge.samples.front().is_some_and(|(t, _)| *t < newest - self.history) {
            edge.samples.pop_front();
        }
        Ok(())
    }

    /// The frames above `frame`, nearest first.
    fn ancestors<'a>(&'a self, frame: &'a str) -> impl Iterator<Item = &'a str> + 'a {
        let mut at = frame;
        std::iter::from_fn(move || {
            let parent = self.edges.get(at)?.parent.as_str();
            at = parent;
            Some(parent)
        })
        .take(self.edges.len())
    }

    /// Whether the buffer knows `frame` (as a parent or a child).
    pub fn knows(&self, frame: &str) -> bool {
        self.edges.contains_key(frame) || self.edges.values().any(|e| e.parent == frame)
    }

    /// `child`'s pose in its parent at `at` (None: the newest).
    fn edge_pose(&self, child: &str, at: Option<Nanos>) -> Result<Isometry3<f64>, String> {
        let edge = &self.edges[child];
        let (first, last) = (edge.samples.front().unwrap(), edge.samples.back().unwrap());
        let Some(t) = at.filter(|_| !edge.is_static) else { return Ok(last.1) };
        if t <= first.0 || t >= last.0 {
            let (nearest, gap) = if t <= first.0 { (first, first.0 - t) } else { (last, t - last.0) };
            if gap > self.tolerance {
                let side = if t <= first.0 { "before the oldest" } else { "after the newest" };
                return Err(format!(
                    "`{}` -> `{child}` at {t} ns is {:.3} s {side} transform",
                    edge.parent,
                    gap as f64 / 1e9
                ));
            }
            return Ok(nearest.1);
        }
        let i = edge.samples.partition_point(|(s, _)| *s <= t);
        let ((t0, a), (t1, b)) = (edge.samples[i - 1], edge.samples[i]);
        let s = (t - t0) as f64 / (t1 - t0) as f64;
        let translation = a.translation.vector.lerp(&b.translation.vector, s);
        let rotation = a.rotation.slerp(&b.rotation, s);
        Ok(Isometry3::from_parts(translation.into(), rotation))
    }

    /// `source`'s pose in `target` (it maps points given in `source` into `target`) at `at`, or
    /// with the newest transform of each edge when `at` is None (tf2's time zero).
    pub fn lookup(&self, target: &str, source: &str, at: Option<Nanos>) -> Result<Isometry3<f64>, String> {
        if target == source {
            return Ok(Isometry3::identity());
        }
        for frame in [target, source] {
            if !self.knows(frame) {
                return Err(format!("no transform knows frame `{frame}`"));
            }
        }
        let up = |frame: &str| -> Vec<String> {
            std::iter::once(frame.to_string()).chain(self.ancestors(frame).map(str::to_string)).collect()
        };
        let (from_source, from_target) = (up(source), up(target));
        let Some(common) = from_source.iter().find(|f| from_target.contains(f)).cloned() else {
            return Err(format!(
                "`{source}` and `{target}` are in two trees (roots `{}` and `{}`)",
                from_source.last().unwrap(),
                from_target.last().unwrap()
            ));
        };
        // The pose of `frame` in `common`, edge by edge.
        let in_common = |chain: &[String]| -> Result<Isometry3<f64>, String> {
            let mut pose = Isometry3::identity();
            for frame in chain.iter().take_while(|f| **f != common) {
                pose = self.edge_pose(frame, at)? * pose;
            }
            Ok(pose)
        };
        Ok(in_common(&from_target)?.inverse() * in_common(&from_source)?)
    }
}

impl Default for TfBuffer {
    fn default() -> Self {
        TfBuffer::new(HISTORY, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    const S: Nanos = 1_000_000_000;

    fn yaw(angle: f64) -> [f64; 4] {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, angle);
        [q.w, q.i, q.j, q.k]
    }

    #[test]
    fn a_point_goes_through_a_chain_and_back() {
        let mut tf = TfBuffer::new(HISTORY, S / 10);
        tf.set("map", "odom", 0, [10.0, 0.0, 0.0], yaw(std::f64::consts::FRAC_PI_2), false).unwrap();
        tf.set("odom", "base_link", 0, [1.0, 2.0, 0.0], yaw(0.0), false).unwrap();
        tf.set("base_link", "camera", 0, [0.3, 0.0, 0.1], yaw(0.0), true).unwrap();
        // A point 1 m ahead of the camera, in map: camera → base_link → odom (turned 90°) → map.
        let p = tf.lookup("map", "camera", None).unwrap() * Point3::new(1.0, 0.0, 0.0);
        assert!((p.coords - Vector3::new(10.0 - 2.0, 1.0 + 1.3, 0.1)).norm() < 1e-12, "{p}");
        // Between siblings and back down: odom's pose in camera is the inverse of camera's in odom.
        let there = tf.lookup("odom", "camera", None).unwrap();
        let back = tf.lookup("camera", "odom", None).unwrap();
        assert!((there * back).translation.vector.norm() < 1e-12);
        assert_eq!(tf.lookup("map", "map", None).unwrap(), Isometry3::identity());
    }

    #[test]
    fn a_lookup_at_a_time_interpolates_and_does_not_extrapolate_beyond_the_tolerance() {
        let mut tf = TfBuffer::new(HISTORY, S / 10);
        tf.set("odom", "base_link", S, [0.0, 0.0, 0.0], yaw(0.0), false).unwrap();
        tf.set("odom", "base_link", 3 * S, [2.0, 0.0, 0.0], yaw(1.0), false).unwrap();
        let mid = tf.lookup("odom", "base_link", Some(2 * S)).unwrap();
        assert!((mid.translation.x - 1.0).abs() < 1e-12 && (mid.rotation.angle() - 0.5).abs() < 1e-12);
        // Within the tolerance of the ends: the nearest sample; beyond: refused, saying why.
        assert_eq!(tf.lookup("odom", "base_link", Some(3 * S + S / 20)).unwrap().translation.x, 2.0);
        let late = tf.lookup("odom", "base_link", Some(4 * S)).unwrap_err();
        assert!(late.contains("after the newest"), "{late}");
        assert!(tf.lookup("odom", "base_link", Some(0)).unwrap_err().contains("before the oldest"));
        // The newest, whatever the time.
        assert_eq!(tf.lookup("odom", "base_link", None).unwrap().translation.x, 2.0);
    }

    #[test]
    fn old_samples_are_dropped_and_static_edges_hold_for_all_time() {
        let mut tf = TfBuffer::new(2 * S, 0);
        for t in 0..10 {
            tf.set("odom", "base_link", t * S, [t as f64, 0.0, 0.0], yaw(0.0), false).unwrap();
        }
        assert!(tf.lookup("odom", "base_link", Some(6 * S)).is_err(), "kept 2 s only");
        assert_eq!(tf.lookup("odom", "base_link", Some(8 * S)).unwrap().translation.x, 8.0);
        tf.set("base_link", "imu", 0, [0.0, 0.0, 0.05], yaw(0.0), true).unwrap();
        let imu = tf.lookup("odom", "imu", Some(9 * S)).unwrap();
        assert!((imu.translation.vector - Vector3::new(9.0, 0.0, 0.05)).norm() < 1e-12);
    }

    #[test]
    fn bad_transforms_are_refused_with_the_reason() {
        let mut tf = TfBuffer::default();
        let id = yaw(0.0);
        for (parent, child, t, q, why) in [
            ("", "a", [0.0; 3], id, "empty"),
            ("/map", "odom", [0.0; 3], id, "starts with `/`"),
            ("a", "a", [0.0; 3], id, "itself"),
            ("a", "b", [f64::NAN, 0.0, 0.0], id, "not finite"),
            ("a", "b", [0.0; 3], [0.0; 4], "not a unit quaternion"),
            ("a", "b", [0.0; 3], [1.1, 0.0, 0.0, 0.0], "not a unit quaternion"),
        ] {
            let e = tf.set(parent, child, 0, t, q, false).unwrap_err();
            assert!(e.contains(why), "{parent} -> {child}: {e}");
        }
        tf.set("a", "b", 0, [0.0; 3], id, true).unwrap();
        tf.set("b", "c", 0, [0.0; 3], id, true).unwrap();
        assert!(tf.set("c", "a", 0, [0.0; 3], id, true).unwrap_err().contains("loop"));
        // Frames in two trees, or unknown.
        tf.set("x", "y", 0, [0.0; 3], id, true).unwrap();
        assert!(tf.lookup("c", "y", None).unwrap_err().contains("two trees"));
        assert!(tf.lookup("c", "nowhere", None).unwrap_err().contains("`nowhere`"));
    }

    #[test]
    fn the_robot_static_frames_are_the_urdf_fixed_joints_under_the_base_frame() {
        let model = crate::RobotModel::tutu();
        let frames = static_frames(&model, &Frames::default());
        let mut tf = TfBuffer::default();
        for f in &frames {
            let (t, q) = (f.pose.translation.vector, f.pose.rotation.quaternion());
            tf.set(&f.parent, &f.child, 0, [t.x, t.y, t.z], [q.w, q.i, q.j, q.k], true).unwrap();
        }
        assert_eq!((frames[0].parent.as_str(), frames[0].child.as_str()), ("base_link", "base"));
        let q = model.nominal_pose();
        for sensor in ["imu", "lidar", "camera_front", "camera_left", "camera_right"] {
            let fk = model.link_pose(&q, sensor).unwrap();
            let pose = tf.lookup("base_link", sensor, None).unwrap();
            assert!((pose.to_homogeneous() - fk.to_homogeneous()).norm() < 1e-12, "{sensor}");
        }
        // The feet hang from the calves: robot_state_publisher places those.
        assert!(frames.iter().any(|f| f.parent == "FL_calf" && f.child == "FL_foot"));
        // A graph that calls the URDF's root its base frame gets no identity edge.
        let named_base = Frames { base: "base".into(), ..Frames::default() };
        assert_eq!(static_frames(&model, &named_base).len(), frames.len() - 1);
    }

    #[test]
    fn the_default_frames_are_rep_105s_and_bad_ones_are_refused() {
        let frames = Frames::default();
        assert_eq!((frames.odom.as_str(), frames.base.as_str()), ("odom", "base_link"));
        frames.validate().unwrap();
        let same = Frames { odom: "base_link".into(), ..Frames::default() };
        assert!(same.validate().unwrap_err().contains("both"));
        let slash = Frames { base: "/base_link".into(), ..Frames::default() };
        assert!(slash.validate().unwrap_err().contains("frames.base"));
    }
}
