//! The LiDAR memory (report §3.2.3): each scan voxelized into an occupancy grid in the robot's
//! heading frame, the newest `frames` kept, older ones re-expressed in the current frame from the
//! odometry (ego-motion compensation), and from the memory a 2.5-D height map around the robot
//! (per cell: elevation, confidence, age) and the voxel tensor a learned encoder takes.
//!
//! The pure core: no I/O, no clock. The shell (`main.rs`) feeds it odometry and scans and
//! publishes what it makes.
//!
//! Frames. The *heading frame* of an instant is the base's position and yaw with z up (roll and
//! pitch removed): the grid and the height map are laid out in it, so they stay level while the
//! trunk pitches on stairs. Points arrive in the LiDAR link's frame; the URDF's fixed joint puts
//! them in the base frame, and the odometry pose at the scan's capture time (interpolated) in the
//! odometry frame, where each frame of the memory is kept. Deskewed (`deskew`, the default), each
//! point is placed by the pose at its own instant of the sweep (its azimuth says when), so a scan
//! waits for the odometry to reach the end of its sweep (`can_place`): `take_scan` holds it (a
//! copy, at most `MAX_HELD`) until `place_held` finds the odometry there. Without ego-motion
//! compensation (the ablation of Table 12) a frame is kept in the heading frame it was captured in
//! and reused as if the robot had not moved since.

pub mod cloud;
pub mod grid;
pub mod layout;
pub mod naive;
#[cfg(feature = "node")]
pub mod params;

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

pub use grid::{Grid, HeightMap};

/// The memory's settings (`params.memory` of the node).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MemoryConfig {
    /// Voxel and height-map cell size, m.
    pub resolution_m: f64,
    /// The grid's extent in the heading frame, m: [min, max] along x (ahead), y (left), z (up
    /// from the base).
    pub x_m: [f64; 2],
    pub y_m: [f64; 2],
    pub z_m: [f64; 2],
    /// Scans kept (report §3.2.3: an 8-frame memory). 1: no memory (the ablation of Table 12).
    pub frames: usize,
    /// Re-express older frames by odometry; false: the ablation of Table 12.
    pub ego_motion: bool,
    /// Deskew each scan: every point placed by the odometry at the instant of the sweep it was
    /// measured in (the LiDAR spins through one scan period), not all by the pose at its middle.
    /// The trunk pitches by degrees within a sweep on stairs, which moves the ground ahead by
    /// centimetres. A scan is then placed once the odometry reaches the end of its sweep.
    pub deskew: bool,
    /// A scan older than this (capture time, against the newest odometry) is refused, s.
    pub max_scan_age_s: f64,
    /// Odometry kept for interpolating the pose at a scan's capture time, s.
    pub odometry_window_s: f64,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        MemoryConfig {
            resolution_m: 0.05,
            x_m: [-1.0, 1.6],
            y_m: [-0.8, 0.8],
            z_m: [-1.2, 1.2],
            frames: 8,
            ego_motion: true,
            deskew: true,
            max_scan_age_s: 0.5,
            odometry_window_s: 1.0,
        }
    }
}

impl MemoryConfig {
    fn validate(&self) -> Result<(), String> {
        let r = self.resolution_m;
        if !(r.is_finite() && (0.01..=0.5).contains(&r)) {
            return Err(format!("resolution_m must be in [0.01, 0.5], got {r}"));
        }
        for (name, [lo, hi]) in [("x_m", self.x_m), ("y_m", self.y_m), ("z_m", self.z_m)] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi && hi - lo <= 20.0) {
                return Err(format!("{name} must be [min, max] with min < max, at most 20 m apart, got [{lo}, {hi}]"));
            }
            let cells = (hi - lo) / r;
            if (cells - cells.round()).abs() > 1e-6 {
                return Err(format!("{name}: [{lo}, {hi}] is not a whole number of {r} m cells"));
            }
        }
        if !(1..=32).contains(&self.frames) {
            return Err(format!("frames must be in 1..=32, got {}", self.frames));
        }
        for (name, v) in [("max_scan_age_s", self.max_scan_age_s), ("odometry_window_s", self.odometry_window_s)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Why a scan was refused (counted by kind in the node's status).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("a scan with {0} non-finite (NaN or infinite) points")]
    NonFinite(usize),
    #[error("an empty scan")]
    Empty,
    #[error("a scan of {points} points, more than the {max} the LiDAR makes")]
    Oversized { points: usize, max: usize },
    #[error("a scan in frame `{got}`, not the LiDAR's `{want}`")]
    WrongFrame { got: String, want: String },
    #[error("no odometry yet to place the scan")]
    NoOdometry,
    #[error("a scan captured {0:.3} s before the newest odometry (stale)")]
    Stale(f64),
    #[error("a scan at {0:.3} s, not after the newest one kept")]
    OutOfOrder(f64),
}

/// Scans held for the odometry of their whole sweep (deskewing): beyond this many the oldest is
/// placed with the odometry there is (it stopped, or lags).
pub const MAX_HELD: usize = 2;

/// A scan copied out of its transport until the odometry covers its sweep.
#[derive(Debug, Clone)]
struct Held {
    stamp_ns: i64,
    t: f64,
    points: Vec<[f32; 3]>,
}

/// One pose of the odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomPose {
    pub t: f64,
    pub pose: Isometry3<f64>,
}

/// One kept scan: its occupied voxels, each as its centre (x, y) and the highest point in it (z),
/// in the frame it is kept in (the odometry frame; the capture heading frame without ego-motion
/// compensation).
#[derive(Debug, Clone)]
struct Frame {
    t: f64,
    voxels: Vec<[f32; 3]>,
}

/// A scan taken: its capture time (the middle of its sweep; its stamp, ns, and in s) and points.
#[derive(Debug, Clone, Copy)]
pub struct Scan<'a> {
    pub stamp_ns: i64,
    pub t: f64,
    pub points: &'a [[f32; 3]],
}

/// A scan placed in the memory, or why it was refused.
pub type Placed = Result<ScanStats, Rejection>;

/// What the memory made of the newest scan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScanStats {
    pub points: usize,
    pub in_grid: usize,
    pub voxels: usize,
}

/// The memory: odometry history, the kept frames, and the scratch grid a scan is voxelized in.
#[derive(Debug, Clone)]
pub struct LidarMemory {
    cfg: MemoryConfig,
    lidar_in_base: Isometry3<f64>,
    frame_id: String,
    max_points: usize,
    /// One sweep, s (the scan period).
    sweep_s: f64,
    odometry: VecDeque<OdomPose>,
    frames: VecDeque<Frame>,
    scratch: Grid,
    /// The heading frame of the newest scan, in the odometry frame.
    heading: Option<(f64, Isometry3<f64>)>,
    /// Scans taken, waiting for the odometry of their whole sweep, oldest first.
    held: VecDeque<Held>,
}

impl LidarMemory {
    /// `lidar`: the robot's LiDAR (the profile: its link names the scans' frame, a bigger scan
    /// than it makes is refused, it sweeps once a scan period); `lidar_in_base`: its link in the
    /// base frame (the URDF).
    pub fn new(
        cfg: MemoryConfig,
        lidar_in_base: Isometry3<f64>,
        lidar: &abot_robot::profile::Lidar,
    ) -> Result<Self, String> {
        cfg.validate()?;
        let scratch = Grid::new(&cfg);
        Ok(LidarMemory {
            cfg,
            lidar_in_base,
            frame_id: lidar.link.clone(),
            max_points: lidar.points_per_scan(),
            sweep_s: lidar.sweep_s(),
            odometry: VecDeque::new(),
            frames: VecDeque::new(),
            scratch,
            heading: None,
            held: VecDeque::new(),
        })
    }

    pub fn config(&self) -> &MemoryConfig {
        &self.cfg
    }

    /// The frame the LiDAR's scans come in (its link).
    pub fn frame_id(&self) -> &str {
        &self.frame_id
    }

    /// Frames now in the memory.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Capture time of the newest frame kept.
    pub fn newest_scan(&self) -> Option<f64> {
        self.frames.back().map(|f| f.t)
    }

    /// Takes one odometry pose (base in the odometry frame at time t). Non-finite poses and ones
    /// not after the newest are ignored (returns false).
    pub fn on_odometry(&mut self, t: f64, pose: Isometry3<f64>) -> bool {
        let finite =
            pose.translation.vector.iter().all(|v| v.is_finite()) && pose.rotation.coords.iter().all(|v| v.is_finite());
        if !finite || !t.is_finite() || self.odometry.back().is_some_and(|o| t <= o.t) {
            return false;
        }
        self.odometry.push_back(OdomPose { t, pose });
        while self.odometry.front().is_some_and(|o| o.t < t - self.cfg.odometry_window_s) {
            self.odometry.pop_front();
        }
        true
    }

    /// The base pose at time t: interpolated between the odometry poses around it, the nearest
    /// end one outside them (scans come at most a few tens of ms after the odometry).
    pub fn pose_at(&self, t: f64) -> Option<Isometry3<f64>> {
        let after = self.odometry.iter().position(|o| o.t >= t);
        match after {
            None => self.odometry.back().map(|o| o.pose),
            Some(0) => self.odometry.front().map(|o| o.pose),
            Some(i) => {
                let (a, b) = (&self.odometry[i - 1], &self.odometry[i]);
                let s = (t - a.t) / (b.t - a.t);
                let translation = a.pose.translation.vector.lerp(&b.pose.translation.vector, s);
                let rotation = a.pose.rotation.slerp(&b.pose.rotation, s);
                Some(Isometry3::from_parts(Translation3::from(translation), rotation))
            }
        }
    }

    /// The odometry a scan captured at `t` (its sweep's middle) is placed by reaches this time:
    /// the end of its sweep when deskewing, else `t`.
    pub fn placed_by(&self, t: f64) -> f64 {
        if self.cfg.deskew {
            t + self.sweep_s / 2.0
        } else {
            t
        }
    }

    /// Whether the odometry has come as far as a scan captured at `t` needs (`placed_by`): a
    /// scan taken before that is placed with the newest pose for the rest of its sweep.
    pub fn can_place(&self, t: f64) -> bool {
        self.odometry.back().is_some_and(|o| o.t >= self.placed_by(t))
    }

    /// Takes one scan as it comes (a transport's buffer, borrowed): refused at once if it is bad
    /// ([`LidarMemory::on_scan`]'s checks), placed now if the odometry covers its sweep and no
    /// scan is held before it, else copied and held until [`LidarMemory::place_held`] finds the
    /// odometry there. `done` gets each scan placed or refused, in order (its time and points),
    /// with the memory just after it.
    pub fn take_scan(
        &mut self,
        stamp_ns: i64,
        frame_id: &str,
        points: &[[f32; 3]],
        mut done: impl FnMut(&Self, Scan, Placed),
    ) {
        let t = stamp_ns as f64 * 1e-9;
        if let Err(why) = self.check(frame_id, points) {
            return done(self, Scan { stamp_ns, t, points }, Err(why));
        }
        if self.held.is_empty() && self.can_place(t) {
            let placed = self.place(t, points);
            return done(self, Scan { stamp_ns, t, points }, placed);
        }
        self.held.push_back(Held { stamp_ns, t, points: points.to_vec() });
        self.place_held(done);
    }

    /// Places the held scans the odometry now covers, oldest first, and beyond [`MAX_HELD`] the
    /// oldest with the odometry there is; `done` as for [`LidarMemory::take_scan`].
    pub fn place_held(&mut self, mut done: impl FnMut(&Self, Scan, Placed)) {
        while let Some(held) = self.held.front() {
            if !(self.can_place(held.t) || self.held.len() > MAX_HELD) {
                break;
            }
            let held = self.held.pop_front().expect("a held scan");
            let placed = self.place(held.t, &held.points);
            done(self, Scan { stamp_ns: held.stamp_ns, t: held.t, points: &held.points }, placed);
        }
    }

    /// Scans held for the odometry.
    pub fn held(&self) -> usize {
        self.held.len()
    }

    /// Takes one scan now: `points` (x, y, z) in the LiDAR link's frame, captured at time t (the
    /// middle of its sweep), with the odometry there is for the rest of its sweep.
    pub fn on_scan(&mut self, t: f64, frame_id: &str, points: &[[f32; 3]]) -> Placed {
        self.check(frame_id, points)?;
        self.place(t, points)
    }

    /// What can be told of a scan without the odometry.
    fn check(&self, frame_id: &str, points: &[[f32; 3]]) -> Result<(), Rejection> {
        if frame_id != self.frame_id {
            return Err(Rejection::WrongFrame { got: frame_id.to_string(), want: self.frame_id.clone() });
        }
        if points.is_empty() {
            return Err(Rejection::Empty);
        }
        if points.len() > self.max_points {
            return Err(Rejection::Oversized { points: points.len(), max: self.max_points });
        }
        let bad = points.iter().filter(|p| !p.iter().all(|v| v.is_finite())).count();
        if bad > 0 {
            return Err(Rejection::NonFinite(bad));
        }
        Ok(())
    }

    /// Places a checked scan by the odometry.
    fn place(&mut self, t: f64, points: &[[f32; 3]]) -> Placed {
        let newest_odom = self.odometry.back().ok_or(Rejection::NoOdometry)?.t;
        if t < newest_odom - self.cfg.max_scan_age_s {
            return Err(Rejection::Stale(newest_odom - t));
        }
        if self.newest_scan().is_some_and(|last| t <= last) {
            return Err(Rejection::OutOfOrder(t));
        }
        let base = self.pose_at(t).ok_or(Rejection::NoOdometry)?;
        let heading = heading_of(&base);
        // LiDAR -> heading frame of the capture instant; deskewed, at the sweep's start, middle
        // and end.
        let in_grid = if self.cfg.deskew {
            let from = heading.inverse();
            let at = |f: f64| from * self.pose_at(t + self.sweep_s * (f - 0.5)).unwrap_or(base) * self.lidar_in_base;
            self.scratch.voxelize_swept(&at(0.0), &at(0.5), &at(1.0), points)
        } else {
            self.scratch.voxelize(&(heading.inverse() * base * self.lidar_in_base), points)
        };
        let mut voxels = self.scratch.occupied_voxels();
        if self.cfg.ego_motion {
            // Kept in the odometry frame, so any later heading frame can re-express it.
            let h = heading.cast::<f32>();
            for v in &mut voxels {
                let p = h * Point3::new(v[0], v[1], v[2]);
                *v = [p.x, p.y, p.z];
            }
        }
        let stats = ScanStats { points: points.len(), in_grid, voxels: voxels.len() };
        self.frames.push_back(Frame { t, voxels });
        while self.frames.len() > self.cfg.frames {
            self.frames.pop_front();
        }
        self.heading = Some((t, heading));
        Ok(stats)
    }

    /// The heading frame the outputs are laid out in (that of the newest scan), in the odometry
    /// frame, and its time.
    pub fn heading(&self) -> Option<(f64, Isometry3<f64>)> {
        self.heading
    }

    /// Every kept frame, newest first, as (capture time, voxels in the newest heading frame).
    fn frames_in_heading(&self) -> Vec<(f64, Vec<[f32; 3]>)> {
        let to_heading = self.heading.map(|(_, h)| h.inverse().cast::<f32>()).unwrap_or_else(Isometry3::identity);
        self.frames
            .iter()
            .rev()
            .map(|f| {
                if !self.cfg.ego_motion {
                    return (f.t, f.voxels.clone());
                }
                let voxels = f
                    .voxels
                    .iter()
                    .map(|v| {
                        let p = to_heading * Point3::new(v[0], v[1], v[2]);
                        [p.x, p.y, p.z]
                    })
                    .collect();
                (f.t, voxels)
            })
            .collect()
    }

    /// The height map of the memory at time `now` (ages are counted to it), in the newest scan's
    /// heading frame: per cell the highest voxel of the newest frame that saw it, the share of the
    /// kept frames that saw it, and the age of that frame. None before the first scan.
    pub fn height_map(&self, now: f64) -> Option<HeightMap> {
        let (_, heading) = self.heading?;
        Some(self.map_of(&self.frames_in_heading(), heading, now))
    }

    /// The height map (as [`LidarMemory::height_map`]) and the voxel tensor of the memory for a
    /// learned encoder, from one re-expression of the kept frames: `frames` occupancy grids (newest
    /// first; a missing frame is all zeros), each [nz][ny][nx] in the newest heading frame, and the
    /// age of each frame at `now` (s; -1 for a missing frame). None before the first scan.
    pub fn height_map_and_tensor(&self, now: f64, occupancy: &mut Vec<f32>, ages: &mut Vec<f32>) -> Option<HeightMap> {
        let (_, heading) = self.heading?;
        let frames = self.frames_in_heading();
        let cells = self.scratch.cells();
        occupancy.clear();
        occupancy.resize(self.cfg.frames * cells, 0.0);
        ages.clear();
        ages.resize(self.cfg.frames, -1.0);
        for (k, (t, voxels)) in frames.iter().enumerate() {
            ages[k] = (now - t) as f32;
            let slab = &mut occupancy[k * cells..(k + 1) * cells];
            for v in voxels {
                if let Some(i) = self.scratch.index(v) {
                    slab[i] = 1.0;
                }
            }
        }
        Some(self.map_of(&frames, heading, now))
    }

    fn map_of(&self, frames: &[(f64, Vec<[f32; 3]>)], heading: Isometry3<f64>, now: f64) -> HeightMap {
        let mut map = HeightMap::new(&self.cfg, heading);
        for (t, voxels) in frames {
            map.add_frame(voxels, now - t);
        }
        map.finish(heading.translation.z as f32);
        map
    }

    /// The grid's shape (nx, ny, nz).
    pub fn shape(&self) -> (usize, usize, usize) {
        self.scratch.shape()
    }
}

/// The heading frame of a base pose: its position and yaw, z up.
pub fn heading_of(base: &Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = base.rotation.euler_angles();
    Isometry3::from_parts(base.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
}

#[cfg(test)]
mod tests;
