//! IK reference generator (report §3.3.2): a hand target in the base frame of the standing robot
//! becomes a playable `MotionReference` — weight shift, reach with the front paw on the hand's
//! side, hold, retract, back to standing — from the whole-body IK of [`solver`] and the trajectory
//! of [`reference`]. The core is deterministic and does no I/O; the node shell (`main.rs`) feeds
//! it `/ik_reference/request` and publishes what it returns.

pub mod reference;
pub mod solver;

use abot_msgs::abot_msgs::msg::{HandTarget, IkStatus, MotionFrame, MotionReference};
use abot_msgs::geometry_msgs::msg::{Point, Quaternion};
use abot_msgs::time::{to_ros_time, Nanos};
use abot_robot::tf::Frames;
use abot_robot::RobotModel;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

pub use reference::{reach_reference, Frame, Timing};
pub use solver::{Solution, SolverConfig, Weights, WholeBodyIk};

/// Targets farther from the base than this are not reaches, m (the leg is 0.43 m long).
pub const MAX_TARGET_DISTANCE_M: f64 = 1.5;

/// The node's settings (its params file's `ik` section).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkConfig {
    pub solver: SolverConfig,
    pub timing: Timing,
    /// A target out of reach is moved to the nearest point the paw reaches; beyond this distance
    /// from the target the request is refused (a paw that far from the hand is no handshake), m.
    pub max_residual_m: f64,
    /// Targets nearer than this above the ground are raised to it (the paw's sphere on the floor
    /// is a step, not a reach), m.
    pub min_height_m: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        IkConfig {
            solver: SolverConfig::default(),
            timing: Timing::default(),
            max_residual_m: 0.10,
            min_height_m: 0.05,
        }
    }
}

impl IkConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.solver.validate()?;
        self.timing.validate()?;
        if !(self.max_residual_m.is_finite() && self.max_residual_m > 0.0) {
            return Err(format!("max_residual_m: {} is not a positive distance", self.max_residual_m));
        }
        if !(self.min_height_m.is_finite() && self.min_height_m >= 0.0) {
            return Err(format!("min_height_m: {} is not a height", self.min_height_m));
        }
        Ok(())
    }
}

/// A solved request: the active leg, the pose at the hand and the frames.
#[derive(Debug, Clone)]
pub struct Plan {
    pub leg: usize,
    /// The target the solver was given, world frame (raised to `min_height_m` if lower).
    pub target: Vector3<f64>,
    /// The weight on the support feet, the active foot still on its spot.
    pub shifted: Solution,
    pub solution: Solution,
    pub frames: Vec<Frame>,
}

pub struct IkReferenceCore {
    ik: WholeBodyIk,
    config: IkConfig,
    frames: Frames,
    fps: f64,
    status: IkStatus,
}

impl IkReferenceCore {
    pub fn new(robot: RobotModel, config: IkConfig, frames: Frames) -> Result<Self, String> {
        config.validate()?;
        frames.validate()?;
        let fps = robot.profile().rates.decision_hz;
        let ik = WholeBodyIk::new(robot, config.solver)?;
        Ok(IkReferenceCore { ik, config, frames, fps, status: IkStatus::default() })
    }

    pub fn ik(&self) -> &WholeBodyIk {
        &self.ik
    }

    pub fn status(&self) -> &IkStatus {
        &self.status
    }

    /// The references' frame rate: the robot profile's decision rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.fps
    }

    /// The front leg on the target's side (left for y ≥ 0).
    pub fn leg_for(&self, target_base: &Vector3<f64>) -> usize {
        let name = if target_base.y >= 0.0 { "FL" } else { "FR" };
        self.ik.robot().legs().iter().position(|l| l.name == name).expect("the model has legs FL and FR")
    }

    /// Solves a target given in the base frame of the standing robot, and builds the reference.
    pub fn plan(&self, target_base: &Vector3<f64>) -> Result<Plan, String> {
        if target_base.iter().any(|v| !v.is_finite()) {
            return Err(format!("target ({}, {}, {}) is not finite", target_base.x, target_base.y, target_base.z));
        }
        if target_base.norm() > MAX_TARGET_DISTANCE_M {
            return Err(format!(
                "target {:.1} m from the base: a hand to reach is within {MAX_TARGET_DISTANCE_M} m (walk up to it first)",
                target_base.norm()
            ));
        }
        let leg = self.leg_for(target_base);
        let hip = self.ik.robot().legs()[leg].geometry.hip;
        if target_base.x < hip.x {
            return Err(format!(
                "target x = {:.3} m is behind the front hips (x = {:.3} m): face the hand first",
                target_base.x, hip.x
            ));
        }
        let mut target = self.ik.standing_root().transform_point(&(*target_base).into()).coords;
        target.z = target.z.max(self.config.min_height_m);
        let solution = self.ik.solve(leg, &target, None)?;
        if solution.residual > self.config.max_residual_m {
            return Err(format!(
                "target out of reach: the {} paw gets within {:.0} mm of it, the limit is {:.0} mm",
                self.ik.robot().legs()[leg].name,
                solution.residual * 1e3,
                self.config.max_residual_m * 1e3
            ));
        }
        // The same objective with the active foot held on its own spot: the weight shifted.
        let shifted = self.ik.solve(leg, &self.ik.planted()[leg], None)?;
        let frames = reach_reference(&self.ik, leg, &shifted, &solution, &self.config.timing, self.fps)?;
        Ok(Plan { leg, target, shifted, solution, frames })
    }

    /// One request at `now`: the reference to publish, or why not (counted in the status).
    pub fn on_request(&mut self, request: &HandTarget, now: Nanos) -> Result<MotionReference, String> {
        self.status.requests += 1;
        self.status.header.stamp = to_ros_time(now);
        match self.answer(request, now) {
            Ok(reference) => {
                self.status.generated += 1;
                Ok(reference)
            }
            Err(e) => {
                self.status.rejected += 1;
                self.status.last_rejection = e.clone();
                Err(e)
            }
        }
    }

    fn answer(&mut self, request: &HandTarget, now: Nanos) -> Result<MotionReference, String> {
        if !request.valid {
            return Err("the target is marked not valid".into());
        }
        let frame = request.header.frame_id.as_str();
        if frame != self.frames.base && frame != self.ik.robot().root_link() {
            return Err(format!(
                "frame_id `{frame}`: targets are in the base frame (`{}` or `{}`)",
                self.frames.base,
                self.ik.robot().root_link()
            ));
        }
        let p = &request.position;
        let target_base = Vector3::new(p.x, p.y, p.z);
        let plan = self.plan(&target_base)?;
        let standing = self.ik.standing_root();
        let reached = standing.inverse_transform_point(&plan.solution.foot.into()).coords;
        let name = format!("ik_reach_{}_{}", self.ik.robot().legs()[plan.leg].name, self.status.requests);
        let timing = &self.config.timing;
        self.status.reference = name.clone();
        self.status.leg = self.ik.robot().legs()[plan.leg].name.into();
        self.status.target = Point { x: p.x, y: p.y, z: p.z };
        self.status.reached = Point { x: reached.x, y: reached.y, z: reached.z };
        self.status.residual_m = (plan.solution.foot - plan.target).norm();
        self.status.com_margin_m = plan.solution.com_margin;
        self.status.hold_start_s = timing.hold_start();
        self.status.hold_end_s = timing.hold_end();
        Ok(self.message(name, &plan.frames, now))
    }

    fn message(&self, name: String, frames: &[Frame], now: Nanos) -> MotionReference {
        let mut out = MotionReference {
            name,
            fps: self.fps,
            r#loop: false,
            joint_names: self.ik.robot().joint_names().to_vec(),
            frames: frames
                .iter()
                .map(|f| {
                    let (p, r) = (f.root.translation.vector, f.root.rotation.quaternion());
                    MotionFrame {
                        root_position: Point { x: p.x, y: p.y, z: p.z },
                        root_orientation: Quaternion { x: r.i, y: r.j, z: r.k, w: r.w },
                        joint_positions: f.q.clone(),
                    }
                })
                .collect(),
            ..Default::default()
        };
        out.header.stamp = to_ros_time(now);
        out
    }
}
