//! The motion library (`motions/`): one clip per file in the quadruped motion-imitation JSON format
//! of AMP-style pipelines (`LoopMode`, `FrameDuration`, `Frames` = root position xyz, root
//! quaternion xyzw, 12 joint angles), with the joint order stated by name in `motions/index.yaml`.
//! The loader checks every clip against the robot and names the clip and frame of each problem.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use abot_msgs::abot_msgs::msg::MotionReference;
use abot_robot::RobotModel;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Values per frame: root position (3), root quaternion xyzw (4), 12 joint angles.
pub const FRAME_VALUES: usize = 19;
/// Frame rates a clip may have (FrameDuration from 2 ms to 100 ms).
pub const MIN_FRAME_DURATION: f64 = 0.002;
pub const MAX_FRAME_DURATION: f64 = 0.1;
/// A root quaternion this far from unit norm is not a rotation.
pub const QUATERNION_TOLERANCE: f64 = 1e-3;
/// A foot sphere this deep below the ground is a broken clip, m.
pub const PENETRATION_TOLERANCE: f64 = 0.005;

/// A clip file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipFile {
    #[serde(rename = "LoopMode")]
    pub loop_mode: String,
    #[serde(rename = "FrameDuration")]
    pub frame_duration: f64,
    #[serde(rename = "EnableCycleOffsetPosition", default, skip_serializing_if = "Option::is_none")]
    pub enable_cycle_offset_position: Option<bool>,
    #[serde(rename = "EnableCycleOffsetRotation", default, skip_serializing_if = "Option::is_none")]
    pub enable_cycle_offset_rotation: Option<bool>,
    #[serde(rename = "Frames")]
    pub frames: Vec<Vec<f64>>,
}

/// Where a clip came from (the report's data pyramid, §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    Teleop,
    Artist,
    Mocap,
    Video,
    Ik,
    Procedural,
    /// Made at run time and sent to the robot (`ik_reference`, a text-to-motion model).
    Generated,
}

/// One entry of `motions/index.yaml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexEntry {
    pub name: String,
    pub file: String,
    pub source: Source,
    /// Language annotation.
    pub text: String,
    pub tags: Vec<String>,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Index {
    /// The joint order of every clip's 12 angles, by URDF joint name.
    pub joint_order: Vec<String>,
    pub clips: Vec<IndexEntry>,
}

/// A validated clip: frames with joint angles in URDF order.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub name: String,
    pub text: String,
    pub tags: Vec<String>,
    pub looping: bool,
    pub frame_duration: f64,
    pub frames: Vec<Frame>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// world ← base.
    pub root: Isometry3<f64>,
    /// Joint angles, URDF order.
    pub q: Vec<f64>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LibraryError {
    #[error("motions/index.yaml: {0}")]
    Index(String),
    #[error("clip `{clip}`: {message}")]
    Clip { clip: String, message: String },
    #[error("clip `{clip}` frame {frame}: {message}")]
    Frame { clip: String, frame: usize, message: String },
}

fn clip_error(clip: &str, message: impl Into<String>) -> LibraryError {
    LibraryError::Clip { clip: clip.into(), message: message.into() }
}

fn frame_error(clip: &str, frame: usize, message: impl Into<String>) -> LibraryError {
    LibraryError::Frame { clip: clip.into(), frame, message: message.into() }
}

impl Clip {
    pub fn duration(&self) -> f64 {
        (self.frames.len() - 1) as f64 * self.frame_duration
    }

    /// The reference at time `t` (s from the start): linear in joints and position, slerp in
    /// orientation; held at the last frame (or wrapped, for a looping clip).
    pub fn sample(&self, t: f64) -> Frame {
        let duration = self.duration();
        let t = if self.looping && duration > 0.0 { t.rem_euclid(duration) } else { t.clamp(0.0, duration) };
        let x = t / self.frame_duration;
        let k = (x.floor() as usize).min(self.frames.len() - 1);
        let next = (k + 1).min(self.frames.len() - 1);
        let w = (x - k as f64).clamp(0.0, 1.0);
        let (a, b) = (&self.frames[k], &self.frames[next]);
        let q = a.q.iter().zip(&b.q).map(|(x, y)| x + (y - x) * w).collect();
        let translation = a.root.translation.vector.lerp(&b.root.translation.vector, w);
        let rotation = a.root.rotation.slerp(&b.root.rotation, w);
        Frame { root: Isometry3::from_parts(Translation3::from(translation), rotation), q }
    }

    /// Joint velocities of the reference at `t` (central difference over one frame), URDF order.
    pub fn velocity(&self, t: f64) -> Vec<f64> {
        let h = self.frame_duration / 2.0;
        let (a, b) = (self.sample(t - h), self.sample(t + h));
        let span = if !self.looping { (t + h).min(self.duration()) - (t - h).max(0.0) } else { 2.0 * h };
        if span <= 0.0 {
            return vec![0.0; a.q.len()];
        }
        a.q.iter().zip(&b.q).map(|(x, y)| (y - x) / span).collect()
    }
}

/// Parses and validates one clip file against the robot and the index's joint order.
pub fn parse_clip(
    entry: &IndexEntry,
    text: &str,
    joint_order: &[String],
    robot: &RobotModel,
) -> Result<Clip, LibraryError> {
    let file: ClipFile =
        serde_json::from_str(text).map_err(|e| clip_error(&entry.name, format!("not a clip file: {e}")))?;
    check_clip(entry, &file, joint_order, robot)
}

/// A reference made at run time (`ik_reference`, an outside text-to-motion model), checked by the
/// rules of a library clip: joints by name, frame rate, limits, unit quaternions, feet above ground.
pub fn from_reference(r: &MotionReference, robot: &RobotModel) -> Result<Clip, String> {
    if r.name.is_empty() {
        return Err("a reference needs a name".into());
    }
    if !(r.fps.is_finite() && r.fps > 0.0) {
        return Err(format!("reference `{}`: fps {} is not a frame rate", r.name, r.fps));
    }
    check_joint_order(&r.joint_names, robot).map_err(|e| format!("reference `{}`: {e}", r.name))?;
    let file = ClipFile {
        loop_mode: if r.r#loop { "Wrap".into() } else { "Clamp".into() },
        frame_duration: 1.0 / r.fps,
        enable_cycle_offset_position: None,
        enable_cycle_offset_rotation: None,
        frames: r
            .frames
            .iter()
            .map(|f| {
                let (p, o) = (&f.root_position, &f.root_orientation);
                let mut v = vec![p.x, p.y, p.z, o.x, o.y, o.z, o.w];
                v.extend(&f.joint_positions);
                v
            })
            .collect(),
    };
    let entry = IndexEntry {
        name: r.name.clone(),
        file: String::new(),
        source: Source::Generated,
        text: String::new(),
        tags: Vec::new(),
        duration_s: (r.frames.len().max(1) - 1) as f64 / r.fps,
    };
    check_clip(&entry, &file, &r.joint_names, robot).map_err(|e| e.to_string())
}

/// A reach's hold in a reference: the longest run of frames whose joints do not move (the first
/// and last frame of it), and the leg whose foot is highest there (the reaching leg, model order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    pub first: usize,
    pub last: usize,
    pub leg: usize,
}

impl Hold {
    /// The hold's start and end in the reference's time, s.
    pub fn seconds(&self, fps: f64) -> (f64, f64) {
        (self.first as f64 / fps, self.last as f64 / fps)
    }
}

/// The hold of `r` (joints matched by name), if it has one.
pub fn hold_of(r: &MotionReference, robot: &RobotModel) -> Option<Hold> {
    let still = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
    let (mut best, mut run_start) = ((0, 0), 0);
    for k in 1..r.frames.len() {
        if !still(&r.frames[k - 1].joint_positions, &r.frames[k].joint_positions) {
            run_start = k;
        } else if k - run_start > best.1 - best.0 {
            best = (run_start, k);
        }
    }
    if best.1 == best.0 {
        return None;
    }
    let q = robot.reorder_from(&r.joint_names, &r.frames[best.0].joint_positions).ok()?;
    let poses = robot.forward_kinematics(&q).ok()?;
    let height = |leg: usize| poses.get(robot.legs()[leg].foot_link).translation.vector.z;
    let leg = (0..robot.legs().len()).max_by(|&a, &b| height(a).total_cmp(&height(b)))?;
    Some(Hold { first: best.0, last: best.1, leg })
}

fn check_clip(
    entry: &IndexEntry,
    file: &ClipFile,
    joint_order: &[String],
    robot: &RobotModel,
) -> Result<Clip, LibraryError> {
    let name = entry.name.as_str();
    let looping = match file.loop_mode.as_str() {
        "Wrap" => true,
        "Clamp" => false,
        other => return Err(clip_error(name, format!("LoopMode `{other}` (Wrap or Clamp)"))),
    };
    if !(file.frame_duration.is_finite() && (MIN_FRAME_DURATION..=MAX_FRAME_DURATION).contains(&file.frame_duration)) {
        return Err(clip_error(
            name,
            format!("FrameDuration {} s is outside [{MIN_FRAME_DURATION}, {MAX_FRAME_DURATION}]", file.frame_duration),
        ));
    }
    if file.frames.len() < 2 {
        return Err(clip_error(name, format!("{} frames; a clip needs at least 2", file.frames.len())));
    }
    let urdf_index: Vec<usize> = joint_order.iter().map(|n| robot.joint_index(n).expect("index validated")).collect();
    let mut frames = Vec::with_capacity(file.frames.len());
    for (k, values) in file.frames.iter().enumerate() {
        if values.len() != FRAME_VALUES {
            return Err(frame_error(name, k, format!("{} values, expected {FRAME_VALUES}", values.len())));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(frame_error(name, k, format!("value {i} is {}", values[i])));
        }
        let (x, y, z, w) = (values[3], values[4], values[5], values[6]);
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        if (norm - 1.0).abs() > QUATERNION_TOLERANCE {
            return Err(frame_error(name, k, format!("root quaternion norm {norm:.4}, not 1")));
        }
        let mut q = vec![0.0; robot.num_joints()];
        for (i, &j) in urdf_index.iter().enumerate() {
            let value = values[7 + i];
            let l = robot.limits(j);
            if value < l.lower || value > l.upper {
                return Err(frame_error(
                    name,
                    k,
                    format!(
                        "{} = {value:.4} rad is outside its limits [{}, {}]",
                        robot.joint_names()[j],
                        l.lower,
                        l.upper
                    ),
                ));
            }
            q[j] = value;
        }
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let root = Isometry3::from_parts(Translation3::new(values[0], values[1], values[2]), rotation);
        let poses = robot.forward_kinematics(&q).map_err(|e| frame_error(name, k, e.to_string()))?;
        for leg in robot.legs() {
            let foot = root.transform_point(&poses.get(leg.foot_link).translation.vector.into());
            let depth = leg.foot_radius - foot.z;
            if depth > PENETRATION_TOLERANCE {
                return Err(frame_error(
                    name,
                    k,
                    format!("{} foot is {:.1} mm into the ground", leg.name, depth * 1e3),
                ));
            }
        }
        frames.push(Frame { root, q });
    }
    let duration = (frames.len() - 1) as f64 * file.frame_duration;
    if (duration - entry.duration_s).abs() > file.frame_duration {
        return Err(clip_error(name, format!("lasts {duration:.2} s, the index says {} s", entry.duration_s)));
    }
    Ok(Clip {
        name: name.into(),
        text: entry.text.clone(),
        tags: entry.tags.clone(),
        looping,
        frame_duration: file.frame_duration,
        frames,
    })
}

/// Checks the index's joint order against the robot: every URDF joint exactly once, by name.
pub fn check_joint_order(order: &[String], robot: &RobotModel) -> Result<(), LibraryError> {
    if order.len() != robot.num_joints() {
        return Err(LibraryError::Index(format!(
            "joint_order has {} names for {} joints",
            order.len(),
            robot.num_joints()
        )));
    }
    for (k, name) in order.iter().enumerate() {
        if robot.joint_index(name).is_err() {
            return Err(LibraryError::Index(format!("joint_order[{k}]: `{name}` is not a joint of {}", robot.name())));
        }
        if order[..k].contains(name) {
            return Err(LibraryError::Index(format!("joint_order[{k}]: `{name}` appears twice")));
        }
    }
    Ok(())
}

/// The whole library, every clip validated.
#[derive(Debug, Clone)]
pub struct Library {
    pub folder: PathBuf,
    pub index: Index,
    pub clips: BTreeMap<String, Clip>,
}

impl Library {
    pub fn load(folder: &Path, robot: &RobotModel) -> Result<Library, LibraryError> {
        let index = read_index(folder)?;
        check_joint_order(&index.joint_order, robot)?;
        let mut clips = BTreeMap::new();
        for entry in &index.clips {
            let path = folder.join(&entry.file);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| clip_error(&entry.name, format!("{}: {e}", path.display())))?;
            let clip = parse_clip(entry, &text, &index.joint_order, robot)?;
            if clips.insert(entry.name.clone(), clip).is_some() {
                return Err(LibraryError::Index(format!("clip `{}` listed twice", entry.name)));
            }
        }
        Ok(Library { folder: folder.to_path_buf(), index, clips })
    }

    pub fn names(&self) -> Vec<String> {
        self.clips.keys().cloned().collect()
    }
}

/// Reads `index.yaml` only (the arbiter needs the names, not the frames).
pub fn read_index(folder: &Path) -> Result<Index, LibraryError> {
    let path = folder.join("index.yaml");
    let text = std::fs::read_to_string(&path).map_err(|e| LibraryError::Index(format!("{}: {e}", path.display())))?;
    serde_yaml::from_str(&text).map_err(|e| LibraryError::Index(e.to_string()))
}

/// A clip's frame as the file stores it (for writing clips).
pub fn frame_values(frame: &Frame, joint_order: &[usize]) -> Vec<f64> {
    let p = frame.root.translation.vector;
    let r = frame.root.rotation.quaternion();
    let mut out = vec![p.x, p.y, p.z, r.i, r.j, r.k, r.w];
    out.extend(joint_order.iter().map(|&j| frame.q[j]));
    out
}

/// Foot positions of a frame in the world, model leg order.
pub fn feet_in_world(robot: &RobotModel, frame: &Frame) -> [Vector3<f64>; 4] {
    let poses = robot.forward_kinematics(&frame.q).expect("validated frame");
    std::array::from_fn(|leg| {
        frame.root.transform_point(&poses.get(robot.legs()[leg].foot_link).translation.vector.into()).coords
    })
}
