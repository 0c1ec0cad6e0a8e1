//! The perceptive-locomotion runner's core (report §3.2, deployment §4.2): robot state and a
//! velocity command in, joint targets for the arbiter and odometry out. No I/O.
//!
//! The runner is resident: it estimates the base state from every `/motor_bridge/lowstate` and runs its
//! backend every tick whether or not the arbiter forwards its output, so a switch to locomotion
//! needs no warm-up (§4.2). While inactive it executes a zero command (it stands).

pub mod command;
pub mod onnx_backend;
#[cfg(feature = "node")]
pub mod params;

// The trot and its terrain live in their own crate (the arbiter's brake runs the same trot).
pub use abot_gait::{gait, terrain};

use abot_estimator::{BaseEstimate, BaseEstimator, EstimatorConfig, Fed};
use abot_msgs::abot_msgs::msg::{BehaviorState, JointTargets, LocomotionStatus, LowState};
use abot_msgs::geometry_msgs::msg::{Transform, TransformStamped, Twist, Vector3 as RosVector3};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Header;
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::time::Nanos;
use abot_msgs::time::{from_ros_time, to_ros_time};
use abot_robot::tf::Frames;
use abot_robot::RobotModel;
use nalgebra::Vector3;

use abot_msgs::abot_msgs::msg::HeightMap;
pub use command::{CommandLimits, CommandSource, VelocityInput};
pub use gait::{GaitConfig, GaitMode, JointCommand, TrotGait};
pub use onnx_backend::OnnxLocomotion;
pub use terrain::TerrainView;

/// The name the arbiter gives this runner in `BehaviorState.active_runner`.
pub const RUNNER_NAME: &str = "locomotion";

/// A locomotion controller behind the runner: the heuristic trot, or a learned policy.
pub trait LocomotionBackend: Send {
    fn name(&self) -> &'static str;
    /// What the backend is doing, for `/locomotion/status`.
    fn mode(&self) -> &'static str;
    /// One control tick: measured joints (URDF order), the estimate, the command (v_x, v_y, yaw
    /// rate), whether the arbiter forwards this runner, dt, and the terrain when a fresh height
    /// map is there. Errors are reported and produce no targets.
    fn step(
        &mut self,
        state: &LowState,
        estimate: &BaseEstimate,
        command: Vector3<f64>,
        active: bool,
        dt: f64,
        terrain: Option<&TerrainView>,
    ) -> Result<JointCommand, String>;
    /// How the backend sees the ground, for `/locomotion/status`.
    fn terrain_mode(&self) -> &'static str {
        "blind"
    }
    /// The arbiter starts forwarding this runner (from `stand`): start from standing there. By
    /// default the state is kept (a learned policy's history has followed the robot all along).
    fn take_over(&mut self) {}
    /// The input the last step fed a learned backend's network; None for a model-based one.
    fn observation(&self) -> Option<Vec<f32>> {
        None
    }
}

impl LocomotionBackend for TrotGait {
    fn name(&self) -> &'static str {
        "gait"
    }

    fn mode(&self) -> &'static str {
        TrotGait::mode(self).name()
    }

    fn step(
        &mut self,
        state: &LowState,
        estimate: &BaseEstimate,
        command: Vector3<f64>,
        active: bool,
        dt: f64,
        terrain: Option<&TerrainView>,
    ) -> Result<JointCommand, String> {
        let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        Ok(TrotGait::step(self, &gait::GaitInput { q: &q, estimate, command, settle: !active, dt, terrain }))
    }

    fn terrain_mode(&self) -> &'static str {
        TrotGait::terrain_mode(self).name()
    }

    fn take_over(&mut self) {
        TrotGait::take_over(self);
    }
}

/// What one runner tick produced.
pub struct RunnerOutput {
    pub targets: JointTargets,
    pub odometry: Odometry,
    /// `/tf`: the same pose as `odometry`, odom → base.
    pub transform: TFMessage,
}

pub struct LocomotionCore {
    model: RobotModel,
    estimator: BaseEstimator,
    backend: Box<dyn LocomotionBackend>,
    input: VelocityInput,
    active: bool,
    /// Seconds this runner has been active (from the arbiter's `time_in_state`, then counted).
    active_for: f64,
    /// Commands wait this long after activation: the arbiter's blend into this runner
    /// (`BehaviorState.blend_s`).
    engage_after: f64,
    latest: Option<LowState>,
    latest_received: Nanos,
    /// Robot state older than this (on the runner's clock) produces no targets.
    pub state_stale_after: Nanos,
    /// Robot states refused as non-finite.
    pub rejected_states: u64,
    estimate: Option<BaseEstimate>,
    last_tick: Option<Nanos>,
    executed: (Vector3<f64>, CommandSource),
    /// Backend errors since start, and the newest.
    pub backend_errors: u64,
    pub last_backend_error: String,
    /// The frames of `/odom` and `/tf` (the graph's; REP 105's by default).
    pub frames: Frames,
    /// The newest height map (`/lidar/height_map`), and how old (its scan's stamp against the
    /// runner's clock) it may be to be stepped on.
    height_map: Option<HeightMap>,
    terrain: terrain::TerrainMemory,
    pub height_map_max_age: Nanos,
    pub height_maps_rejected: u64,
}

impl LocomotionCore {
    pub fn new(
        model: RobotModel,
        backend: Box<dyn LocomotionBackend>,
        limits: CommandLimits,
        estimator: EstimatorConfig,
    ) -> Self {
        LocomotionCore {
            estimator: BaseEstimator::new(model.clone(), estimator),
            model,
            backend,
            input: VelocityInput::new(limits),
            active: false,
            active_for: 0.0,
            engage_after: 0.0,
            latest: None,
            latest_received: Nanos::MIN / 2,
            state_stale_after: 100_000_000,
            rejected_states: 0,
            estimate: None,
            last_tick: None,
            executed: (Vector3::zeros(), CommandSource::None),
            backend_errors: 0,
            last_backend_error: String::new(),
            frames: Frames::default(),
            height_map: None,
            terrain: terrain::TerrainMemory::default(),
            height_map_max_age: 500_000_000,
            height_maps_rejected: 0,
        }
    }

    /// The robot this runner drives.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The observation the backend's last step fed its network (a learned backend's input, for
    /// training and checks), or None.
    pub fn observation(&self) -> Option<Vec<f32>> {
        self.backend.observation()
    }

    /// A height map of the LiDAR memory (in the odometry frame this runner publishes); a
    /// malformed one is refused.
    pub fn on_height_map(&mut self, map: HeightMap) -> Result<(), String> {
        if let Err(e) = lidar_memory::layout::check(&map) {
            self.height_maps_rejected += 1;
            return Err(format!("height map: {e}"));
        }
        if map.header.frame_id != self.frames.odom {
            self.height_maps_rejected += 1;
            return Err(format!("height map in frame `{}`, not `{}`", map.header.frame_id, self.frames.odom));
        }
        let robot = self.estimate.as_ref().map_or((0.0, 0.0), |e| (e.position.x, e.position.y));
        self.terrain.update(&map, robot);
        self.height_map = Some(map);
        Ok(())
    }

    /// The newest base estimate (what `/odom` carries), None before the first robot state.
    pub fn estimate(&self) -> Option<&BaseEstimate> {
        self.estimate.as_ref()
    }

    /// Age of the newest height map at `now`, s; None without one.
    pub fn height_map_age(&self, now: Nanos) -> Option<f64> {
        self.height_map.as_ref().map(|m| (now - from_ros_time(&m.header.stamp)) as f64 / 1e9)
    }

    /// Robot state (URDF joint order) received at `now`; the estimator runs on every one, at the
    /// motor rate. Non-finite states are refused: one NaN would poison the filter for good.
    pub fn on_lowstate(&mut self, state: LowState, now: Nanos) {
        match self.estimator.feed(&state) {
            Fed::Estimate(estimate) => self.estimate = Some(estimate),
            Fed::Refused => {
                self.rejected_states += 1;
                return;
            }
            Fed::Old => return,
        }
        self.latest = Some(state);
        self.latest_received = now;
    }

    pub fn on_cmd_vel(&mut self, twist: &Twist, now: Nanos) -> Result<(), String> {
        self.input.on_cmd_vel(twist, now)
    }

    pub fn on_goal_velocity(&mut self, twist: &Twist, now: Nanos) -> Result<(), String> {
        self.input.on_goal_velocity(twist, now)
    }

    /// The arbiter's state: this runner is active when it is the one being forwarded.
    pub fn on_behavior_state(&mut self, state: &BehaviorState) {
        let active = state.active_runner == RUNNER_NAME;
        if active && !self.active {
            self.backend.take_over();
        }
        self.active = active;
        self.active_for = if self.active { state.time_in_state } else { 0.0 };
        self.engage_after = state.blend_s;
    }

    /// One runner tick at `now`; None until robot state has arrived, when it is stale (targets
    /// from a frozen state must not pass for alive) or when the backend fails.
    pub fn step(&mut self, now: Nanos) -> Option<RunnerOutput> {
        let dt = self.last_tick.map_or(0.02, |last| ((now - last) as f64 / 1e9).clamp(0.0, 0.1));
        self.last_tick = Some(now);
        if now - self.latest_received > self.state_stale_after {
            return None;
        }
        let (state, estimate) = (self.latest.as_ref()?, self.estimate.as_ref()?);
        // Velocity commands are executed once the arbiter's blend into this runner is over: a trot
        // started under a half-blended output drags its swing feet.
        let engaged = self.active && self.active_for >= self.engage_after;
        self.executed = if engaged { self.input.current(now) } else { (Vector3::zeros(), CommandSource::None) };
        if self.active {
            self.active_for += dt;
        }
        let fresh =
            self.height_map.as_ref().filter(|m| now - from_ros_time(&m.header.stamp) <= self.height_map_max_age);
        let terrain = &self.terrain;
        let view = fresh.map(|_| TerrainView::new(terrain, &estimate.position, &estimate.orientation));
        let command = match self.backend.step(state, estimate, self.executed.0, self.active, dt, view.as_ref()) {
            Ok(command) => command,
            Err(e) => {
                self.backend_errors += 1;
                self.last_backend_error = e;
                return None;
            }
        };
        let header = Header { stamp: to_ros_time(now), frame_id: String::new() };
        let targets = JointTargets {
            header: header.clone(),
            input_stamp: state.header.stamp.clone(),
            source: format!("{RUNNER_NAME}/{}", self.backend.name()),
            joint_names: self.model.joint_names().to_vec(),
            q: command.q,
            dq: command.dq,
            kp: command.kp,
            kd: command.kd,
            tau_ff: command.tau_ff,
        };
        let odometry = odometry(estimate, header, &self.frames);
        let transform = transform(&odometry);
        Some(RunnerOutput { targets, odometry, transform })
    }

    pub fn status(&self, now: Nanos) -> LocomotionStatus {
        let vector = |v: &Vector3<f64>| RosVector3 { x: v.x, y: v.y, z: v.z };
        let counts = &self.input.counts;
        LocomotionStatus {
            header: Header { stamp: to_ros_time(now), frame_id: String::new() },
            backend: self.backend.name().into(),
            active: self.active,
            gait: self.backend.mode().into(),
            command_source: self.executed.1.name().into(),
            command: vector(&self.executed.0),
            estimated_velocity: self.estimate.as_ref().map(|e| vector(&e.linear_velocity_body)).unwrap_or_default(),
            cmd_vel_received: counts.received,
            cmd_vel_rejected: counts.rejected,
            cmd_vel_projected: counts.projected,
            goal_velocity_rejected: counts.goal_rejected,
            lowstate_rejected: self.rejected_states,
            last_rejection: if self.last_backend_error.is_empty() {
                counts.last_rejection.clone()
            } else {
                format!("{} (backend: {})", counts.last_rejection, self.last_backend_error)
            },
            inputs: Vec::new(), // the shell's subscriptions
            terrain: self.backend.terrain_mode().into(),
            height_map_age_s: self.height_map_age(now).unwrap_or(-1.0),
            height_maps_rejected: self.height_maps_rejected,
        }
    }
}

/// `/odom`: the estimator's dead-reckoned pose and body-frame twist, frame odom → base (the
/// graph's names).
fn odometry(estimate: &BaseEstimate, mut header: Header, frames: &Frames) -> Odometry {
    header.frame_id = frames.odom.clone();
    let mut odom = Odometry { header, child_frame_id: frames.base.clone(), ..Default::default() };
    let (p, o) = (&estimate.position, estimate.orientation.quaternion());
    let pose = &mut odom.pose.pose;
    (pose.position.x, pose.position.y, pose.position.z) = (p.x, p.y, p.z);
    (pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z) = (o.w, o.i, o.j, o.k);
    let twist = &mut odom.twist.twist;
    let (v, w) = (&estimate.linear_velocity_body, &estimate.angular_velocity);
    (twist.linear.x, twist.linear.y, twist.linear.z) = (v.x, v.y, v.z);
    (twist.angular.x, twist.angular.y, twist.angular.z) = (w.x, w.y, w.z);
    odom
}

/// `/tf`'s odom → base: the pose of `/odom`, same stamp and frames (REP 105: the estimator that
/// publishes odometry publishes its transform).
fn transform(odom: &Odometry) -> TFMessage {
    let (p, o) = (&odom.pose.pose.position, &odom.pose.pose.orientation);
    TFMessage {
        transforms: vec![TransformStamped {
            header: odom.header.clone(),
            child_frame_id: odom.child_frame_id.clone(),
            transform: Transform { translation: RosVector3 { x: p.x, y: p.y, z: p.z }, rotation: o.clone() },
        }],
    }
}
