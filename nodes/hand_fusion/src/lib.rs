//! Hand-detection fusion (report §3.3.2: "the perception module estimates the hand position from
//! camera hand landmarks and LiDAR depth, while odometry helps maintain a stable robot-relative
//! target during approach"). Each camera's 21 landmarks become a ray through the palm in the base
//! frame at the image's time; two cameras at one image time give the depth by triangulation; for a
//! hand one camera sees, the ray is cast (parry3d) against the newest LiDAR scan, voxelized in the
//! odometry frame, and the first voxel it hits gives the depth when it agrees with the hand's
//! apparent size; else the size gives it (a prior with a larger variance). A constant-velocity
//! Kalman filter in the odometry frame keeps the target still while the robot walks, gates outliers
//! and forgets a hand not seen for a while. The core is deterministic and does no I/O; `main.rs` is
//! the DDS shell.

use std::collections::VecDeque;

use abot_msgs::abot_msgs::msg::{HandFusionStatus, HandLandmarks, HandTarget};
use abot_msgs::geometry_msgs::msg::{Point, Vector3 as RosVector3};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::time::{from_ros_time, to_ros_time, Nanos};
use abot_robot::profile::Camera;
use abot_robot::RobotModel;
use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, Vector3, Vector6};
use parry3d::math::Vec3;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::Voxels;
use serde::{Deserialize, Serialize};

/// MediaPipe's hand landmarks: the wrist and the four knuckles (MCP joints) span the palm.
pub const LANDMARKS: usize = 21;
pub const WRIST: usize = 0;
pub const PALM: [usize; 5] = [0, 5, 9, 13, 17];
/// The middle finger's knuckle: wrist to it is the hand length the size prior uses.
pub const MIDDLE_MCP: usize = 9;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Detections below this score are refused.
    pub min_score: f64,
    /// A landmark counts when its visibility reaches this.
    pub min_visibility: f64,
    /// Detections of several cameras this close in image time are one view, ms.
    pub sync_window_ms: f64,
    /// Wrist to middle knuckle of the hand the size prior assumes (an adult's), m.
    pub hand_length_m: f64,
    /// The size prior's depth σ as a share of the depth.
    pub size_depth_sigma: f64,
    /// A detector's pixel noise, σ.
    pub pixel_sigma: f64,
    /// Two rays closer than this in angle do not triangulate, deg.
    pub min_ray_angle_deg: f64,
    /// Hands farther than this are refused, m.
    pub max_range_m: f64,
    /// The filter's gate: squared Mahalanobis distance (χ², 3 dof; 16.3 is 99.9 %).
    pub gate: f64,
    /// How fast a hand may change its velocity, σ of the acceleration, m/s².
    pub accel_sigma: f64,
    /// Without an accepted measurement for this long the target is lost, ms.
    pub lost_after_ms: f64,
    /// LiDAR depth: the scan's voxels (m), the depth's σ (m), how far a scan may be from the
    /// image in time (ms), and how many of the size prior's σ the LiDAR depth may differ from it.
    pub lidar_voxel_m: f64,
    pub lidar_depth_sigma_m: f64,
    pub lidar_max_age_ms: f64,
    pub lidar_size_gate: f64,
    /// Nearer than this (by the hand's size) the size gives the depth, not the LiDAR, m.
    pub lidar_min_depth_m: f64,
    /// A scan taken while the robot moved faster than this is not used, m/s: its points are not
    /// deskewed (one pose, at the sweep's middle, for the whole 100 ms sweep).
    pub lidar_max_speed_m_s: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        FusionConfig {
            min_score: 0.5,
            min_visibility: 0.5,
            sync_window_ms: 20.0,
            hand_length_m: 0.09,
            size_depth_sigma: 0.15,
            pixel_sigma: 3.0,
            min_ray_angle_deg: 2.0,
            max_range_m: 4.0,
            gate: 16.3,
            accel_sigma: 2.0,
            // Close to the robot a hand leaves the cameras' view (the front camera sits on the nose);
            // the filter holds it in the odometry frame meanwhile.
            lost_after_ms: 2500.0,
            // The LiDAR's rings are 0.95° apart: 2.5 cm at 1.5 m. A 3 cm voxel closes the gaps
            // between the returns on a hand there, and its half is most of the depth's error.
            lidar_voxel_m: 0.03,
            lidar_depth_sigma_m: 0.02,
            // A scan takes 100 ms: the one before an image, or the one being swept.
            lidar_max_age_ms: 150.0,
            lidar_size_gate: 3.0,
            // Close up the size prior's error is a few cm already (15 % of the depth), and the
            // LiDAR, above the cameras, sees the hand from another side.
            lidar_min_depth_m: 0.8,
            // Half a sweep (50 ms) at 0.15 m/s: under a quarter of a voxel of smear.
            lidar_max_speed_m_s: 0.15,
        }
    }
}

impl FusionConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("min_score", self.min_score),
            ("min_visibility", self.min_visibility),
            ("sync_window_ms", self.sync_window_ms),
            ("hand_length_m", self.hand_length_m),
            ("size_depth_sigma", self.size_depth_sigma),
            ("pixel_sigma", self.pixel_sigma),
            ("min_ray_angle_deg", self.min_ray_angle_deg),
            ("max_range_m", self.max_range_m),
            ("gate", self.gate),
            ("accel_sigma", self.accel_sigma),
            ("lost_after_ms", self.lost_after_ms),
            ("lidar_voxel_m", self.lidar_voxel_m),
            ("lidar_depth_sigma_m", self.lidar_depth_sigma_m),
            ("lidar_max_age_ms", self.lidar_max_age_ms),
            ("lidar_size_gate", self.lidar_size_gate),
            ("lidar_min_depth_m", self.lidar_min_depth_m),
            ("lidar_max_speed_m_s", self.lidar_max_speed_m_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name}: {v} (finite, ≥ 0)"));
            }
        }
        for (name, v) in [
            ("hand_length_m", self.hand_length_m),
            ("pixel_sigma", self.pixel_sigma),
            ("max_range_m", self.max_range_m),
            ("gate", self.gate),
            ("lost_after_ms", self.lost_after_ms),
            ("lidar_voxel_m", self.lidar_voxel_m),
            ("lidar_depth_sigma_m", self.lidar_depth_sigma_m),
        ] {
            if v <= 0.0 {
                return Err(format!("{name} must be positive"));
            }
        }
        Ok(())
    }
}

/// One camera's view of the palm: a ray in the base frame at the image time.
#[derive(Debug, Clone, PartialEq)]
struct View {
    camera: String,
    stamp: Nanos,
    origin: Vector3<f64>,
    direction: Vector3<f64>,
    /// Depth along the ray from the hand's apparent size, if the wrist and middle knuckle were seen.
    size_depth: Option<f64>,
    /// Pixels per radian at the palm (for the ray's angular σ).
    focal: f64,
}

struct CameraRig {
    name: String,
    camera: Camera,
    /// base ← camera link.
    pose: Isometry3<f64>,
}

/// A constant-velocity track in the odometry frame: position and velocity, covariance.
#[derive(Debug, Clone)]
struct Track {
    x: Vector6<f64>,
    p: Matrix6<f64>,
    stamp: Nanos,
    updated: Nanos,
    cameras: u32,
}

pub struct HandFusionCore {
    config: FusionConfig,
    cameras: Vec<CameraRig>,
    base_frame: String,
    /// (stamp, odom ← base), oldest first, two seconds kept.
    odometry: VecDeque<(Nanos, Isometry3<f64>)>,
    pending: Vec<View>,
    track: Option<Track>,
    /// Measurements refused by the gate in a row: this many mean the track itself is wrong (it
    /// started on a false detection, or the hand jumped), and the next one starts it anew.
    outliers_in_a_row: u32,
    status: HandFusionStatus,
    /// base ← LiDAR link (fixed), when the robot has a LiDAR.
    lidar: Option<Isometry3<f64>>,
    /// The newest scan: its time and its returns as voxels in the odometry frame.
    scan: Option<(Nanos, Voxels)>,
}

/// How a measurement's depth was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Depth {
    Triangulated(u32),
    Lidar,
    HandSize,
}

const RESTART_AFTER_OUTLIERS: u32 = 5;
/// How far past its last measurement a track's velocity carries it, ns.
const EXTRAPOLATE: Nanos = 250_000_000;
/// A ray this many pixel σ off the point the other rays agree on is not the same hand.
pub const RAY_GATE: f64 = 8.0;
const ODOM_HISTORY: Nanos = 2_000_000_000;

impl HandFusionCore {
    pub fn new(robot: &RobotModel, config: FusionConfig, base_frame: &str) -> Result<Self, String> {
        config.validate()?;
        let q0 = robot.nominal_pose();
        let mut cameras = Vec::new();
        for (name, camera) in &robot.profile().cameras {
            // The cameras sit on the trunk (fixed joints): their pose in the base does not depend on q.
            let pose = robot.link_pose(&q0, &camera.link).map_err(|e| format!("camera `{name}`: {e}"))?;
            cameras.push(CameraRig { name: name.clone(), camera: camera.clone(), pose });
        }
        if cameras.is_empty() {
            return Err(format!("the profile of {} has no cameras", robot.name()));
        }
        let lidar = match &robot.profile().lidar {
            Some(l) => Some(robot.link_pose(&q0, &l.link).map_err(|e| format!("LiDAR: {e}"))?),
            None => None,
        };
        Ok(HandFusionCore {
            config,
            cameras,
            base_frame: base_frame.to_string(),
            odometry: VecDeque::new(),
            pending: Vec::new(),
            track: None,
            outliers_in_a_row: 0,
            status: HandFusionStatus::default(),
            lidar,
            scan: None,
        })
    }

    pub fn status(&self) -> &HandFusionStatus {
        &self.status
    }

    fn refuse(&mut self, reason: String) -> Result<(), String> {
        self.status.rejected += 1;
        self.status.last_rejection = reason.clone();
        Err(reason)
    }

    /// The robot's pose (`/odom`); refused when not finite.
    pub fn on_odometry(&mut self, odom: &Odometry) -> Result<(), String> {
        let Some(pose) = abot_robot::pose_of(odom) else {
            return Err("odometry pose is not finite".into());
        };
        let stamp = from_ros_time(&odom.header.stamp);
        if self.odometry.back().is_some_and(|(t, _)| *t >= stamp) {
            return Ok(()); // not newer: the history is already past it
        }
        self.odometry.push_back((stamp, pose));
        while self.odometry.front().is_some_and(|(t, _)| stamp - t > ODOM_HISTORY) {
            self.odometry.pop_front();
        }
        Ok(())
    }

    /// odom ← base at `t`: interpolated in the history, else the nearest end; identity before any
    /// odometry (the robot taken as standing still).
    fn odom_at(&self, t: Nanos) -> Isometry3<f64> {
        let Some(&(last_t, last)) = self.odometry.back() else { return Isometry3::identity() };
        if t >= last_t {
            return last;
        }
        let k = self.odometry.partition_point(|(s, _)| *s <= t);
        if k == 0 {
            return self.odometry[0].1;
        }
        let ((t0, a), (t1, b)) = (self.odometry[k - 1], self.odometry[k]);
        let w = (t - t0) as f64 / (t1 - t0).max(1) as f64;
        Isometry3::from_parts(
            Translation3::from(a.translation.vector.lerp(&b.translation.vector, w)),
            a.rotation.slerp(&b.rotation, w),
        )
    }

    /// A LiDAR scan captured at `stamp`, points in the LiDAR link's frame: kept (the newest) as
    /// voxels in the odometry frame. Returns within the range a hand is taken at count; others
    /// (and non-finite ones) are left out.
    pub fn on_scan(&mut self, stamp: Nanos, points: &[[f32; 3]]) -> Result<(), String> {
        let Some(base_lidar) = self.lidar else { return Err("the robot profile has no LiDAR".into()) };
        if self.scan.as_ref().is_some_and(|(t, _)| *t >= stamp) {
            return Ok(()); // not newer
        }
        // The robot's speed over the sweep (half a scan period either side of its middle).
        const HALF_SWEEP: Nanos = 50_000_000;
        let (before, after) = (self.odom_at(stamp - HALF_SWEEP), self.odom_at(stamp + HALF_SWEEP));
        let speed = (after.translation.vector - before.translation.vector).norm() / (2.0 * HALF_SWEEP as f64 * 1e-9);
        if speed > self.config.lidar_max_speed_m_s {
            self.scan = None;
            return Ok(()); // smeared: no depth from it
        }
        let odom_lidar = self.odom_at(stamp) * base_lidar;
        let range = self.config.max_range_m as f32;
        let kept: Vec<Vec3> = points
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()) && p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= range * range)
            .map(|p| {
                let q = odom_lidar * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                Vec3::new(q.x as f32, q.y as f32, q.z as f32)
            })
            .collect();
        if kept.is_empty() {
            self.scan = None;
            return Err("a LiDAR scan with no return within range".into());
        }
        let voxel = self.config.lidar_voxel_m as f32;
        self.scan = Some((stamp, Voxels::from_points(Vec3::splat(voxel), &kept)));
        Ok(())
    }

    /// The depth along a ray (odometry frame) from the scan: to the middle of the first voxel it
    /// hits, within `max_depth`. None without a scan near `stamp` in time, or no hit.
    fn lidar_depth(
        &self,
        origin: &Vector3<f64>,
        direction: &Vector3<f64>,
        stamp: Nanos,
        max_depth: f64,
    ) -> Option<f64> {
        let (scanned, voxels) = self.scan.as_ref()?;
        if ((stamp - scanned).abs() as f64) > self.config.lidar_max_age_ms * 1e6 {
            return None;
        }
        let f = |v: &Vector3<f64>| Vec3::new(v.x as f32, v.y as f32, v.z as f32);
        let ray = Ray::new(f(origin), f(&direction.normalize()));
        let hit = voxels.cast_local_ray(&ray, max_depth as f32, true)?;
        Some(hit as f64 + self.config.lidar_voxel_m / 2.0)
    }

    /// One camera's detection: checked, then kept for the next step as a ray.
    pub fn on_landmarks(&mut self, l: &HandLandmarks) -> Result<(), String> {
        self.status.detections += 1;
        let Some(rig) = self.cameras.iter().find(|c| c.name == l.camera) else {
            let known: Vec<&str> = self.cameras.iter().map(|c| c.name.as_str()).collect();
            return self.refuse(format!("unknown camera `{}` (known: {})", l.camera, known.join(", ")));
        };
        if (l.image_width, l.image_height) != (rig.camera.width, rig.camera.height) {
            let reason = format!(
                "camera `{}`: a {} x {} image, the profile says {} x {}",
                l.camera, l.image_width, l.image_height, rig.camera.width, rig.camera.height
            );
            return self.refuse(reason);
        }
        let values = l.u.iter().chain(&l.v).chain(&l.visibility).chain([&l.score]);
        if values.clone().any(|v| !v.is_finite()) {
            return self.refuse(format!("camera `{}`: landmarks with NaN or Inf", l.camera));
        }
        if l.score < self.config.min_score {
            return self.refuse(format!("camera `{}`: score {:.2} below {}", l.camera, l.score, self.config.min_score));
        }
        let seen = |i: usize| l.visibility[i] >= self.config.min_visibility;
        let palm: Vec<usize> = PALM.iter().copied().filter(|&i| seen(i)).collect();
        if palm.len() < 3 {
            return self.refuse(format!("camera `{}`: {} of the 5 palm landmarks visible", l.camera, palm.len()));
        }
        let (w, h) = (rig.camera.width as f64, rig.camera.height as f64);
        if palm.iter().any(|&i| !(0.0..=w).contains(&l.u[i]) || !(0.0..=h).contains(&l.v[i])) {
            return self.refuse(format!("camera `{}`: palm landmarks off the image", l.camera));
        }
        let u = palm.iter().map(|&i| l.u[i]).sum::<f64>() / palm.len() as f64;
        let v = palm.iter().map(|&i| l.v[i]).sum::<f64>() / palm.len() as f64;
        let (fx, fy, _, _) = rig.camera.intrinsics();
        let focal = (fx + fy) / 2.0;
        let ray_camera = rig.camera.ray(u, v);
        // Depth from size: the wrist-to-knuckle length in pixels, on the ray through the palm.
        let size_depth = (seen(WRIST) && seen(MIDDLE_MCP)).then(|| {
            // The length in normalised image coordinates (each axis by its own focal length).
            let du = (l.u[WRIST] - l.u[MIDDLE_MCP]) / fx;
            let dv = (l.v[WRIST] - l.v[MIDDLE_MCP]) / fy;
            let angle = (du * du + dv * dv).sqrt().max(1.0 / focal);
            // Along the optical axis, then along the ray.
            self.config.hand_length_m / angle / ray_camera.x
        });
        let view = View {
            camera: l.camera.clone(),
            stamp: from_ros_time(&l.header.stamp),
            origin: rig.pose.translation.vector,
            direction: rig.pose.rotation * ray_camera,
            size_depth,
            focal,
        };
        self.pending.push(view);
        Ok(())
    }

    /// A measurement from one view group: (position in the odom frame, covariance, cameras, stamp).
    fn measure(&self, views: &[View]) -> Result<(Vector3<f64>, Matrix3<f64>, Depth, Nanos), String> {
        let stamp = views.iter().map(|v| v.stamp).max().expect("a group has views");
        let rays: Vec<(Vector3<f64>, Vector3<f64>, &View)> = views
            .iter()
            .map(|v| {
                let odom = self.odom_at(v.stamp);
                ((odom * nalgebra::Point3::from(v.origin)).coords, odom.rotation * v.direction, v)
            })
            .collect();
        let pixel_angle = self.config.pixel_sigma / rays[0].2.focal;
        let (point, cov, depth) = match self.triangulate(&rays, pixel_angle)? {
            Some((point, cov, cameras)) => (point, cov, Depth::Triangulated(cameras)),
            None => {
                // One camera: the LiDAR's depth where it agrees with the hand's size, else the size.
                let c = &self.config;
                let lidar = rays.iter().find_map(|(o, d, v)| {
                    let size = v.size_depth;
                    if size.is_some_and(|s| s < c.lidar_min_depth_m) {
                        return None;
                    }
                    let max = size.map_or(c.max_range_m, |s| s * (1.0 + c.lidar_size_gate * c.size_depth_sigma));
                    let depth = self.lidar_depth(o, d, v.stamp, max)?;
                    let agrees = size.is_none_or(|s| (depth - s).abs() <= c.lidar_size_gate * c.size_depth_sigma * s);
                    agrees.then_some((o, d, depth, c.lidar_depth_sigma_m, Depth::Lidar))
                });
                let sized = || {
                    let (o, d, view) = rays.iter().find(|(_, _, v)| v.size_depth.is_some())?;
                    let depth = view.size_depth.expect("found with a size");
                    Some((o, d, depth, depth * c.size_depth_sigma, Depth::HandSize))
                };
                let (o, d, depth, along, how) = lidar.or_else(sized).ok_or_else(|| {
                    format!(
                        "no depth: camera `{}` alone, no LiDAR return on its ray, the hand's size not seen",
                        rays[0].2.camera
                    )
                })?;
                let across = depth * pixel_angle;
                let cov = Matrix3::identity() * across * across + d * d.transpose() * (along * along - across * across);
                (o + d * depth, cov, how)
            }
        };
        let base = self.odom_at(stamp).inverse() * nalgebra::Point3::from(point);
        if base.x < 0.0 {
            return Err(format!("a hand behind the robot (x = {:.2} m in the base frame)", base.x));
        }
        if base.coords.norm() > self.config.max_range_m {
            return Err(format!("a hand {:.1} m away (at most {} m)", base.coords.norm(), self.config.max_range_m));
        }
        Ok((point, cov, depth, stamp))
    }

    /// The point nearest the rays, Σ (I − d dᵀ) p = Σ (I − d dᵀ) o, with its covariance: of the
    /// largest set of at least two rays, wide enough apart, that all pass within [`RAY_GATE`] pixel
    /// σ of their point (a false detection in one camera is left out). None when no two rays are
    /// wide enough apart; an error when such rays do not agree.
    #[allow(clippy::type_complexity)]
    fn triangulate(
        &self,
        rays: &[(Vector3<f64>, Vector3<f64>, &View)],
        pixel_angle: f64,
    ) -> Result<Option<(Vector3<f64>, Matrix3<f64>, u32)>, String> {
        let n = rays.len();
        let mut best: Option<(usize, f64, Vector3<f64>, f64)> = None; // (rays, worst miss, point, widest)
        let mut wide_pairs = false;
        // Every subset of two or more rays (three cameras: four subsets).
        for mask in 1u32..(1 << n) {
            let used: Vec<usize> = (0..n).filter(|k| mask & (1 << k) != 0).collect();
            if used.len() < 2 {
                continue;
            }
            let widest =
                used.iter().flat_map(|&a| used.iter().map(move |&b| rays[a].1.angle(&rays[b].1))).fold(0.0, f64::max);
            if widest.to_degrees() < self.config.min_ray_angle_deg {
                continue;
            }
            wide_pairs = true;
            let mut a = Matrix3::zeros();
            let mut b = Vector3::zeros();
            for &k in &used {
                let (o, d, _) = &rays[k];
                let m = Matrix3::identity() - d * d.transpose();
                a += m;
                b += m * o;
            }
            let Some(inverse) = a.try_inverse() else { continue };
            let point = inverse * b;
            // How far each ray points from the point, in pixel σ.
            let worst = used.iter().map(|&k| (point - rays[k].0).angle(&rays[k].1) / pixel_angle).fold(0.0, f64::max);
            let better =
                best.is_none_or(|(count, miss, _, _)| used.len() > count || (used.len() == count && worst < miss));
            if worst <= RAY_GATE && better {
                best = Some((used.len(), worst, point, widest));
            }
        }
        match best {
            Some((count, _, point, widest)) => {
                let depth = rays.iter().map(|r| (point - r.0).norm()).fold(0.0, f64::max);
                let sigma = depth * pixel_angle / widest.sin().max(0.05);
                Ok(Some((point, Matrix3::identity() * sigma * sigma, count as u32)))
            }
            None if wide_pairs => {
                let names: Vec<&str> = rays.iter().map(|r| r.2.camera.as_str()).collect();
                Err(format!("cameras {} disagree on where the hand is", names.join(", ")))
            }
            None => Ok(None),
        }
    }

    fn predict(&self, track: &Track, to: Nanos) -> (Vector6<f64>, Matrix6<f64>) {
        let dt = ((to - track.stamp) as f64 / 1e9).max(0.0);
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3).copy_from(&(Matrix3::identity() * dt));
        // White acceleration noise (σ_a), per axis: [dt⁴/4, dt³/2; dt³/2, dt²] σ_a².
        let q = self.config.accel_sigma.powi(2);
        let mut noise = Matrix6::zeros();
        noise.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * (dt.powi(4) / 4.0 * q)));
        noise.fixed_view_mut::<3, 3>(0, 3).copy_from(&(Matrix3::identity() * (dt.powi(3) / 2.0 * q)));
        noise.fixed_view_mut::<3, 3>(3, 0).copy_from(&(Matrix3::identity() * (dt.powi(3) / 2.0 * q)));
        noise.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * (dt * dt * q)));
        (f * track.x, f * track.p * f.transpose() + noise)
    }

    /// Folds in a measurement; false when the gate refuses it.
    fn update(&mut self, z: Vector3<f64>, r: Matrix3<f64>, cameras: u32, stamp: Nanos) -> bool {
        let lost = self.config.lost_after_ms * 1e6;
        let restart = self.outliers_in_a_row >= RESTART_AFTER_OUTLIERS;
        let fresh = self.track.as_ref().filter(|t| ((stamp - t.updated) as f64) < lost && !restart);
        let Some(track) = fresh else {
            self.outliers_in_a_row = 0;
            let mut p = Matrix6::identity() * 0.25; // velocity unknown: ±0.5 m/s
            p.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
            let mut x = Vector6::zeros();
            x.fixed_rows_mut::<3>(0).copy_from(&z);
            self.track = Some(Track { x, p, stamp, updated: stamp, cameras });
            return true;
        };
        let (x, p) = self.predict(track, stamp);
        let innovation = z - x.fixed_rows::<3>(0);
        let s = p.fixed_view::<3, 3>(0, 0) + r;
        let Some(s_inv) = s.try_inverse() else { return false };
        if (innovation.transpose() * s_inv * innovation)[0] > self.config.gate {
            self.outliers_in_a_row += 1;
            return false;
        }
        self.outliers_in_a_row = 0;
        let k = p.fixed_view::<6, 3>(0, 0) * s_inv;
        let x = x + k * innovation;
        let mut h = nalgebra::Matrix3x6::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
        let p = (Matrix6::identity() - k * h) * p;
        self.track =
            Some(Track { x, p: (p + p.transpose()) / 2.0, stamp: stamp.max(track.stamp), updated: stamp, cameras });
        true
    }

    /// One decision tick at `now`: fuses the views that arrived, and the target in the base frame.
    pub fn step(&mut self, now: Nanos) -> HandTarget {
        let mut views = std::mem::take(&mut self.pending);
        views.sort_by_key(|v| v.stamp);
        let window = (self.config.sync_window_ms * 1e6) as Nanos;
        let mut start = 0;
        while start < views.len() {
            // One image time: the views within the window of the first, one per camera.
            let mut end = start + 1;
            while end < views.len()
                && views[end].stamp - views[start].stamp <= window
                && !views[start..end].iter().any(|v| v.camera == views[end].camera)
            {
                end += 1;
            }
            match self.measure(&views[start..end]) {
                Ok((z, r, depth, stamp)) => {
                    let cameras = match depth {
                        Depth::Triangulated(n) => n,
                        Depth::Lidar | Depth::HandSize => 1,
                    };
                    // Rays the triangulation left out disagreed with the others: outliers too.
                    if cameras >= 2 {
                        self.status.outliers += (end - start) as u64 - cameras as u64;
                    }
                    if self.update(z, r, cameras, stamp) {
                        match depth {
                            Depth::Triangulated(_) => self.status.triangulated += 1,
                            Depth::Lidar => self.status.from_lidar += 1,
                            Depth::HandSize => self.status.from_hand_size += 1,
                        }
                    } else {
                        self.status.outliers += 1;
                    }
                }
                Err(reason) => {
                    let _ = self.refuse(reason);
                }
            }
            start = end;
        }
        self.target(now)
    }

    fn target(&mut self, now: Nanos) -> HandTarget {
        let mut out = HandTarget::default();
        out.header.stamp = to_ros_time(now);
        out.header.frame_id = self.base_frame.clone();
        let lost = self.config.lost_after_ms * 1e6;
        let track = self.track.clone().filter(|t| ((now - t.updated) as f64) < lost);
        self.status.tracking = track.is_some();
        self.status.header.stamp = to_ros_time(now);
        let Some(track) = track else {
            self.status.position_sigma_m = 0.0;
            return out;
        };
        // Through a gap in the detections the hand is held where it was heading, not extrapolated
        // on and on: the velocity counts for `EXTRAPOLATE` at most.
        // (The uncertainty still grows with the whole gap.)
        let (x, _) = self.predict(&track, now.min(track.stamp + EXTRAPOLATE));
        let (_, p) = self.predict(&track, now);
        let base = self.odom_at(now).inverse();
        let position = base * nalgebra::Point3::from(x.fixed_rows::<3>(0).into_owned());
        // The hand's own motion in the world (a person moving it), in the base frame's axes.
        let velocity = base.rotation * x.fixed_rows::<3>(3).into_owned();
        let sigma = (p.fixed_view::<3, 3>(0, 0).trace() / 3.0).sqrt();
        self.status.position_sigma_m = sigma;
        out.valid = true;
        out.position = Point { x: position.x, y: position.y, z: position.z };
        out.velocity = RosVector3 { x: velocity.x, y: velocity.y, z: velocity.z };
        // 1 for a centimetre-sure track, falling to 0 at 10 cm of σ.
        out.confidence = (1.0 - (sigma - 0.01).max(0.0) / 0.09).clamp(0.0, 1.0);
        out.num_cameras = track.cameras;
        out
    }
}
