//! The behavior arbiter's core (report §4.2: "the state machine is used mainly for arbitration,
//! smooth transition, and safety gating"). It walks the state graph given in the launch YAML on
//! skills from `/behavior/command` and on `/estop`, and turns the current state's behaviour into
//! joint targets for the motor bridge. No I/O: the binary feeds it messages and the time.
//!
//! Commands are applied at the first tick at or after their header stamp, so a scripted scenario is
//! deterministic in lockstep whatever the delivery delay.

pub mod approach;
mod goals;
pub mod graph;
mod handshake;
mod inputs;
pub mod motions;
mod targets;
mod walker;

use std::collections::{BTreeMap, VecDeque};

use abot_estimator::{BaseEstimate, BaseEstimator, EstimatorConfig, Fed};
use abot_gait::{GaitConfig, GaitInput, GaitMode, TrotGait};
use abot_msgs::abot_msgs::msg::{
    BehaviorCommand, BehaviorState, BridgeStatus, HandTarget, JointTargets, LowState, MotionReference,
};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Header;
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::time::{from_ros_time, to_ros_time, Nanos};
use abot_robot::tf::{Frames, TfBuffer};
use abot_robot::{NamedTargets, RobotModel};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

pub use abot_robot::profile::LegPose;
pub use approach::{ApproachConfig, Goal, GoalFrames};
pub use graph::{Behavior, GraphSpec, InteractionSpec, NearPose, ResumeSpec, SkillSpec, StateSpec};
pub use handshake::HandshakeConfig;

/// A restarted arbiter resumes holding only with the robot within this tilt (deg).
pub const RESUME_UPRIGHT_DEG: f64 = 20.0;

/// A tilt fault goes to `on_tilt` only when the robot tips sideways: its base y axis at least this
/// high or low in the world (sin of the roll: 0.25 ≈ 14.5° of roll; at the 30° guard a pure roll
/// reads 0.5, a pure pitch 0).
pub const SIDEWAYS_MIN: f64 = 0.25;

/// A gap between ticks beyond this is a stall: longer than the bridge's hold time (50 ms), so its
/// watchdog may have acted.
pub const STALL: Nanos = 100_000_000;

/// Timeouts and the approach law (launch-config parameters). The gains are the robot's (its
/// profile): posture behaviours use the stand gains, damping the damping kd, and runner targets
/// beyond the gain limits are refused here, before the bridge would refuse them.
#[derive(Debug, Clone)]
pub struct ArbiterConfig {
    /// Robot state older than this produces no targets (the bridge's watchdog takes over).
    pub state_stale_after: Nanos,
    /// Position references stay this far inside the URDF limits (more than the bridge's margin, so
    /// a well-formed command is never clamped there).
    pub limit_margin: f64,
    /// `/goal_pose` is executed by taking this skill (the YAML decides where walking goes), with
    /// the approach law of §3.3.2.
    pub goal_skill: String,
    pub approach: ApproachConfig,
    /// The graph's frames: goals come in these, or in any frame `/tf` links to `odom`.
    pub frames: Frames,
    /// The handshake's approach, hold and completion (the graph's `interaction` runs it).
    pub handshake: HandshakeConfig,
    /// The trot cycle of a `brake` state, s. Quicker steps than the walk's 0.4 s: stopped at
    /// 0.8 m/s in the real-time demo, the robot's worst tilt was 17° in 36 stops with 0.3 s, 21.5°
    /// in 16 with 0.4 s (`stale_sweep` in tests/locomotion.rs).
    pub brake_period_s: f64,
}

impl Default for ArbiterConfig {
    fn default() -> Self {
        ArbiterConfig {
            state_stale_after: 100_000_000,
            limit_margin: 0.03,
            goal_skill: "walk".into(),
            approach: ApproachConfig::default(),
            frames: Frames::default(),
            handshake: HandshakeConfig::default(),
            brake_period_s: 0.3,
        }
    }
}

/// How far a goal's stamp may lie outside the transforms `/tf` holds for it (then the nearest is
/// used): a localization publishing map → odom at 1 Hz, or a goal stamped just after the newest
/// odom → base (50 Hz), still places it.
pub const GOAL_TF_TOLERANCE: Nanos = 1_000_000_000;

#[derive(Debug, thiserror::Error)]
pub enum ArbiterError {
    #[error("state graph: {0}")]
    Graph(String),
}

pub use abot_robot::min_jerk;

#[derive(Debug)]
pub struct ArbiterCore {
    graph: GraphSpec,
    model: RobotModel,
    config: ArbiterConfig,
    state: String,
    previous: String,
    entered_at: Nanos,
    /// Measured joint positions when the state was entered (URDF order).
    start_q: Option<Vec<f64>>,
    /// The side the robot tipped towards when the state was entered: +1 left, −1 right.
    low_side: f64,
    /// The bridge's report has been taken (see `on_bridge_status`).
    resumed: bool,
    /// The previous tick's time: a gap beyond [`STALL`] (the process was stopped, or starved) means
    /// the bridge may have damped meanwhile, so the arbiter resumes from its report again.
    last_step: Option<Nanos>,
    /// The last stall: its last tick before the gap, and the tick that noticed it.
    stall: Option<(Nanos, Nanos)>,
    /// The newest bridge report `bridge_let_go` has seen: its stamp, and whether it was damping.
    bridge_seen: Option<(Nanos, bool)>,
    pending: Vec<BehaviorCommand>,
    latest: Option<LowState>,
    /// When the newest state arrived, on the arbiter's clock (the robot stamps with its own).
    latest_received: Nanos,
    /// Recent robot motion for `enter_still`: (received, IMU rate, fastest joint), the last
    /// `graph::STILL_HISTORY_S`.
    motion: std::collections::VecDeque<(Nanos, f64, f64)>,
    estop_latched: bool,
    estop_requested: bool,
    last_command: String,
    last_accepted: bool,
    commands_applied: u32,
    /// The answer to a command applied this tick, for the log.
    answer: Option<(String, bool, String)>,
    reason: String,
    changed: bool,
    /// Each runner's valid output (URDF order) as it is forwarded, and when it arrived.
    runners: BTreeMap<String, RunnerFeed>,
    /// Runner frames go out one per tick in the order they came (real time), or the newest
    /// (lockstep, where the shell waits for the frame of this tick's state).
    in_order: bool,
    /// What was sent last, the start of any blend.
    last_output: Option<JointTargets>,
    blend: Option<Blend>,
    odometry: Option<Odometry>,
    /// `/tf` and `/tf_static`: where goals in other frames are placed from.
    tf: TfBuffer,
    /// Transforms refused (malformed, a loop), and the newest reason.
    pub tf_rejected: u64,
    pub tf_last_error: String,
    pending_goal: Option<PoseStamped>,
    goal: Option<Goal>,
    /// A goal was dropped: send the runner one zero velocity so it does not coast on the last.
    goal_dropped: bool,
    /// Robot states and odometry refused as non-finite.
    pub rejected_inputs: u64,
    /// What `play`-like skills may ask for (None: no library configured).
    motions: Option<motions::MotionCatalog>,
    /// The motion asked of the runner of the current state, and the request to send this tick.
    requested_motion: Option<String>,
    motion_request: Option<MotionReference>,
    /// (runner, motion) reported done since the last tick.
    done_signals: Vec<(String, String)>,
    /// A fresh non-zero `/cmd_vel` arrived since the last tick (the graph's `cmd_vel_skill`).
    cmd_vel_request: bool,
    /// The handshake under way, and the hand it goes to.
    handshake: Option<handshake::Handshake>,
    hand: handshake::HandFeed,
    /// The base estimate from every robot state (for the brake), with the stamp of the state it
    /// came from; the brake's trot while a `brake` state runs, with its last tick, or why there is
    /// none.
    estimator: BaseEstimator,
    estimate: Option<(BaseEstimate, Nanos)>,
    brake: Result<(TrotGait, Nanos), String>,
}

/// A runner's output as the arbiter forwards it: one frame per tick, in the order they came.
///
/// The runner and the arbiter tick at the same rate on their own clocks, nearly in phase: a frame
/// usually arrives just after an arbiter tick and goes out on the next one, but now and then one
/// arrives just before. Forwarding the newest would then skip a frame and send the next tick's
/// again, a double step in the targets followed by a 40 ms hold; in a fast swing that drove a calf
/// past its velocity limit (`abot soak`, 8 times in 19 k swings). So frames queue and move up one
/// per tick; at most [`RUNNER_QUEUE`] wait, the oldest dropped beyond that. In lockstep the shell
/// has waited for the frame computed from this tick's robot state: the newest goes out
/// ([`ArbiterCore::forward_in_order`] off), as before.
#[derive(Debug, Clone, Default)]
pub struct RunnerFeed {
    /// The frame forwarded now, and when it arrived.
    pub targets: Option<JointTargets>,
    pub received: Nanos,
    /// Checked frames not yet forwarded, oldest first, with their arrival times.
    queued: VecDeque<(JointTargets, Nanos)>,
    pub rejected: u64,
    pub last_error: String,
}

/// How many of a runner's frames may wait for a tick: two absorb a frame arriving on either side
/// of the tick; more would only add latency.
pub const RUNNER_QUEUE: usize = 2;

impl RunnerFeed {
    fn push(&mut self, targets: JointTargets, now: Nanos) {
        self.queued.push_back((targets, now));
        while self.queued.len() > RUNNER_QUEUE {
            self.queued.pop_front();
        }
    }

    /// A tick: the oldest waiting frame goes out, or the newest (`in_order` off), the others
    /// dropped; the last one stays out when none waits.
    fn advance(&mut self, in_order: bool) {
        let next = if in_order { self.queued.pop_front() } else { self.queued.drain(..).next_back() };
        if let Some((targets, at)) = next {
            self.targets = Some(targets);
            self.received = at;
        }
    }
}

/// A blend into the current state: from a frozen output, or from a runner that keeps running.
#[derive(Debug, Clone)]
struct Blend {
    /// The outgoing output: refreshed every tick from a live runner, else frozen at the switch.
    from: JointTargets,
    from_runner: Option<(String, Nanos)>,
    start: Nanos,
    duration_s: f64,
}

/// What one tick produced.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// Targets for `/arbiter/command`; None when there is no fresh robot state to act on.
    pub targets: Option<JointTargets>,
    /// The state or the answer to a command changed this tick (publish `/behavior/state` now).
    pub changed: bool,
    /// (skill, accepted, reason) of the last command applied this tick.
    pub answer: Option<(String, bool, String)>,
    /// For `/behavior/cmd_vel`: the goal-approach velocity, while a goal is being approached.
    pub goal_velocity: Option<Twist>,
    /// For `/motion_tracker/request`: the clip a `play` command asked for.
    pub motion_request: Option<MotionReference>,
    /// For `/ik_reference/request`: the handshake's stabilised hand target.
    pub ik_request: Option<HandTarget>,
}

impl ArbiterCore {
    pub fn new(model: RobotModel, mut graph: GraphSpec, config: ArbiterConfig) -> Result<Self, ArbiterError> {
        // The graph's own poses must fit the robot; the robot's named poses (its profile) join them.
        for (name, pose) in &graph.poses {
            model.check_pose(name, pose).map_err(ArbiterError::Graph)?;
        }
        for (name, pose) in &model.profile().poses {
            if graph.poses.insert(name.clone(), *pose).is_some() {
                return Err(ArbiterError::Graph(format!(
                    "pose `{name}` is the robot profile's; the graph may not redefine it"
                )));
            }
        }
        graph.validate().map_err(ArbiterError::Graph)?;
        config.approach.validate().map_err(ArbiterError::Graph)?;
        config.handshake.validate().map_err(ArbiterError::Graph)?;
        if !graph.runners().is_empty() && !graph.skills.contains_key(&config.goal_skill) {
            return Err(ArbiterError::Graph(format!("goal_skill `{}` is not a skill of the graph", config.goal_skill)));
        }
        let initial = graph.initial.clone();
        let estimator = BaseEstimator::new(model.clone(), EstimatorConfig::default());
        Ok(ArbiterCore {
            graph,
            model,
            config,
            previous: initial.clone(),
            state: initial,
            entered_at: 0,
            start_q: None,
            low_side: 1.0,
            resumed: false,
            last_step: None,
            bridge_seen: None,
            stall: None,
            pending: Vec::new(),
            latest: None,
            latest_received: 0,
            motion: std::collections::VecDeque::new(),
            estop_latched: false,
            estop_requested: false,
            last_command: String::new(),
            last_accepted: true,
            commands_applied: 0,
            answer: None,
            reason: "start".into(),
            changed: true,
            runners: BTreeMap::new(),
            in_order: true,
            last_output: None,
            blend: None,
            odometry: None,
            tf: TfBuffer::new(abot_robot::tf::HISTORY, GOAL_TF_TOLERANCE),
            tf_rejected: 0,
            tf_last_error: String::new(),
            pending_goal: None,
            goal: None,
            goal_dropped: false,
            rejected_inputs: 0,
            motions: None,
            requested_motion: None,
            motion_request: None,
            done_signals: Vec::new(),
            cmd_vel_request: false,
            handshake: None,
            hand: Default::default(),
            estimator,
            estimate: None,
            brake: Err("not braking".into()),
        })
    }

    pub fn state(&self) -> &str {
        &self.state
    }

    /// Whether the current state's behaviour is plain damping (the recovery's first part, passive,
    /// the e-stop): the arbiter itself is letting the motors go.
    fn damping(&self) -> bool {
        self.graph.states[&self.state].behavior().ok() == Some(Behavior::Damping)
    }

    /// Whether the newest robot state arrived within `state_stale_after` of `now`.
    fn state_fresh(&self, now: Nanos) -> bool {
        now - self.latest_received <= self.config.state_stale_after
    }

    /// The newest robot state's IMU attitude (world ← base).
    fn imu_orientation(&self) -> Option<UnitQuaternion<f64>> {
        let o = &self.latest.as_ref()?.imu_orientation;
        Some(UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)))
    }

    /// The newest robot state's tilt from upright (deg; NaN for a malformed attitude).
    fn tilt(&self) -> Option<f64> {
        self.imu_orientation().map(|o| abot_robot::tilt_deg(&o))
    }

    /// The longest a runner state waits for its runner before it counts as stale.
    pub fn longest_stale(&self) -> Nanos {
        self.graph.states.keys().filter(|s| self.runner_of(s).is_some()).map(|s| self.stale_after(s)).max().unwrap_or(0)
    }

    /// The base estimate, if it came from the newest robot state (not one refused, or older).
    fn current_estimate(&self) -> Option<&BaseEstimate> {
        let newest = from_ros_time(&self.latest.as_ref()?.header.stamp);
        self.estimate.as_ref().filter(|(_, stamp)| *stamp == newest).map(|(e, _)| e)
    }

    fn measured_q(&self) -> Option<Vec<f64>> {
        self.latest.as_ref().map(|s| s.motor_state.iter().map(|m| m.q).collect())
    }

    /// Every runner the graph forwards.
    pub fn runners(&self) -> Vec<String> {
        self.graph.runners()
    }

    /// The runners whose output this tick will use: the active one and one being blended out.
    pub fn runners_in_use(&self) -> Vec<String> {
        let blended = self.blend.as_ref().and_then(|b| b.from_runner.as_ref().map(|(r, _)| r.clone()));
        self.runner_of(&self.state).into_iter().chain(blended).collect()
    }

    /// Whether the previous tick was more than [`STALL`] ago (then the bridge's report is taken
    /// again before any targets go out: `on_bridge_status`).
    pub fn stalled(&mut self, now: Nanos) -> bool {
        let began = self.last_step.filter(|last| now - last > STALL);
        if let Some(began) = began {
            self.resumed = false;
            self.stall = Some((began, now));
        }
        self.last_step = Some(now);
        began.is_some()
    }

    /// Whether the bridge reports that it has just begun to damp the motors for want of good
    /// commands (not an e-stop) while this arbiter was not damping: its commands stopped reaching
    /// the bridge without a gap in its own ticks (on sim time a stopped arbiter catches up on the
    /// clock tick by tick once continued, so no gap need show). Fed every tick with the newest
    /// report; each damping the bridge begins counts once. Like a stall, the report is then taken
    /// again before any targets go out (`on_bridge_status`): a robot the bridge let go of goes
    /// through the recovery.
    pub fn bridge_let_go(&mut self, status: &BridgeStatus, now: Nanos) -> bool {
        let made = from_ros_time(&status.header.stamp);
        let damping = status.watchdog == BridgeStatus::WATCHDOG_DAMPING;
        let began_damping = match self.bridge_seen {
            Some((seen, _)) if made <= seen => return false,
            Some((_, was_damping)) => damping && !was_damping,
            None => damping,
        };
        self.bridge_seen = Some((made, damping));
        let let_go =
            began_damping && self.resumed && !status.estop_latched && status.commands_received > 0 && !self.damping();
        if let_go {
            self.resumed = false;
            self.stall = Some((self.last_step.unwrap_or(made).min(made - 1), now));
        }
        let_go
    }

    /// Whether a bridge report tells what the bridge is doing now, so the arbiter may resume from
    /// it. Before any stall every report does (a restarted arbiter takes the latched one). After a
    /// stall: one made at or after the tick that noticed it, or one made during the stall saying
    /// the bridge damps (damping lasts until the next command, and none has gone out since; the
    /// bridge reports each watchdog change at once, so such a report comes within a tick).
    pub fn is_current(&self, status: &BridgeStatus) -> bool {
        let made = from_ros_time(&status.header.stamp);
        self.stall.is_none_or(|(began, noticed)| {
            made >= noticed || (made > began && status.watchdog == BridgeStatus::WATCHDOG_DAMPING)
        })
    }

    /// How runner frames are forwarded: one per tick in the order they came (`true`, the default:
    /// real time), or the newest each tick (lockstep, whose shell waits for the frame computed
    /// from the tick's robot state).
    pub fn forward_in_order(&mut self, in_order: bool) {
        self.in_order = in_order;
    }

    /// One decision tick at `now`.
    pub fn step(&mut self, now: Nanos) -> StepOutput {
        for feed in self.runners.values_mut() {
            feed.advance(self.in_order);
        }
        if std::mem::take(&mut self.estop_requested) && !self.estop_latched {
            self.estop_latched = true;
            let estop = self.graph.estop_state.clone();
            self.enter(&estop, now, "e-stop".into());
        }
        // A goal first, so that a command of the same tick overrides it.
        if let Some(goal) = self.pending_goal.take() {
            self.apply_goal(goal, now);
        }
        let due = self.pending.partition_point(|c| from_ros_time(&c.header.stamp) <= now);
        for command in self.pending.drain(..due).collect::<Vec<_>>() {
            self.apply(&command, now);
        }
        if std::mem::take(&mut self.cmd_vel_request) {
            self.apply_cmd_vel(now);
        }
        self.check_faults(now);
        self.check_done(now);
        let (handshake_velocity, ik_request) = self.handshake_tick(now);
        if self.start_q.is_none() && self.latest.is_some() {
            // Entered before any robot state arrived: the behaviour starts now, from the first one
            // (a move must not run its clock, or jump, without knowing where the robot is).
            self.start_q = self.measured_q();
            self.entered_at = now;
        }
        let spec = self.graph.states[&self.state].clone();
        if let (Ok(Behavior::Brake), Some(next)) = (spec.behavior(), spec.next.clone()) {
            // Stood (or never had anything to step from): on to `next`, the stand.
            let done = match &self.brake {
                Ok((gait, _)) => (gait.mode() == GaitMode::Standing).then(|| "stepped to a stop".to_string()),
                Err(e) => Some(format!("no trot ({e}), standing at once")),
            };
            if let Some(why) = done {
                self.enter(&next, now, format!("`{}`: {why}", self.state));
            }
        }
        let spec = self.graph.states[&self.state].clone();
        if let (Some(duration_s), Some(next)) = (spec.duration_s, &spec.next) {
            if self.start_q.is_some() && (now - self.entered_at) as f64 / 1e9 >= duration_s {
                let next = next.clone();
                self.enter(&next, now, format!("`{}` done", self.state));
            }
        }
        let targets = self.targets(now);
        if targets.is_some() {
            self.last_output = targets.clone();
        }
        let goal_velocity = self.goal_velocity().or(handshake_velocity);
        StepOutput {
            targets,
            changed: std::mem::take(&mut self.changed),
            answer: self.answer.take(),
            goal_velocity,
            motion_request: self.motion_request.take(),
            ik_request,
        }
    }

    /// The `/behavior/state` message for `now`.
    pub fn behavior_state(&self, now: Nanos) -> BehaviorState {
        BehaviorState {
            header: Header { stamp: to_ros_time(now), frame_id: String::new() },
            state: self.state.clone(),
            previous_state: self.previous.clone(),
            active_runner: self.runner_of(&self.state).unwrap_or_else(|| "arbiter".into()),
            time_in_state: (now - self.entered_at) as f64 / 1e9,
            estop_latched: self.estop_latched,
            last_command: self.last_command.clone(),
            commands_received: self.commands_applied,
            last_command_accepted: self.last_accepted,
            reason: self.reason.clone(),
            blend_s: self.graph.states[&self.state].blend_s.unwrap_or(0.0),
            inputs: Vec::new(), // the shell's subscriptions
        }
    }
}
