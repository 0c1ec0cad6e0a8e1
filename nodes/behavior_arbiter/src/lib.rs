//! The behavior arbiter's core (report §4.2: "the state machine is used mainly for arbitration,
//! smooth transition, and safety gating"). It walks the state graph given in the launch YAML on
//! skills from `/behavior/command` and on `/estop`, and turns the current state's behaviour into
//! joint targets for the motor bridge. No I/O: the binary feeds it messages and the time.
//!
//! Commands are applied at the first tick at or after their header stamp, so a scripted scenario is
//! deterministic in lockstep whatever the delivery delay.

pub mod graph;

pub mod approach;

use std::collections::BTreeMap;

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, JointTargets, LowState, MotionReference};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Header;
use abot_robot::RobotModel;
use abot_runtime::time::{from_ros_time, to_ros_time, Nanos};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

pub use approach::{ApproachConfig, Goal};
pub use graph::{Behavior, GraphSpec, LegPose, NearPose, SkillSpec, StateSpec};

/// Gains and timeouts (launch-config parameters).
#[derive(Debug, Clone)]
pub struct ArbiterConfig {
    /// Stiffness and damping of posture behaviours (stand-up, stand, lie-down).
    pub posture_kp: f64,
    pub posture_kd: f64,
    /// Damping gain of the damping behaviour.
    pub damping_kd: f64,
    /// Robot state older than this produces no targets (the bridge's watchdog takes over).
    pub state_stale_after: Nanos,
    /// Position references stay this far inside the URDF limits (more than the bridge's margin, so
    /// a well-formed command is never clamped there).
    pub limit_margin: f64,
    /// `/goal_pose` is executed by taking this skill (the YAML decides where walking goes), with
    /// the approach law of §3.3.2.
    pub goal_skill: String,
    pub approach: ApproachConfig,
    /// Runner gains beyond these are refused here, before the bridge would refuse them (same
    /// defaults as the bridge's `max_kp` / `max_kd`).
    pub max_kp: f64,
    pub max_kd: f64,
}

impl Default for ArbiterConfig {
    fn default() -> Self {
        ArbiterConfig {
            posture_kp: 40.0,
            posture_kd: 1.0,
            damping_kd: 2.0,
            state_stale_after: 100_000_000,
            limit_margin: 0.03,
            goal_skill: "walk".into(),
            approach: ApproachConfig::default(),
            max_kp: 200.0,
            max_kd: 20.0,
        }
    }
}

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
    pending: Vec<BehaviorCommand>,
    latest: Option<LowState>,
    /// When the newest state arrived, on the arbiter's clock (the robot stamps with its own).
    latest_received: Nanos,
    estop_latched: bool,
    estop_requested: bool,
    last_command: String,
    last_accepted: bool,
    commands_applied: u32,
    /// The answer to a command applied this tick, for the log.
    answer: Option<(String, bool, String)>,
    reason: String,
    changed: bool,
    /// The newest valid output of each runner (URDF order) and when it arrived.
    runners: BTreeMap<String, RunnerFeed>,
    /// What was sent last, the start of any blend.
    last_output: Option<JointTargets>,
    blend: Option<Blend>,
    odometry: Option<Odometry>,
    pending_goal: Option<PoseStamped>,
    goal: Option<Goal>,
    /// A goal was dropped: send the runner one zero velocity so it does not coast on the last.
    goal_dropped: bool,
    /// Robot states and odometry refused as non-finite.
    pub rejected_inputs: u64,
    /// Clip names `play`-like skills may ask for (None: no library configured).
    known_motions: Option<Vec<String>>,
    /// The motion asked of the runner of the current state, and the request to send this tick.
    requested_motion: Option<String>,
    motion_request: Option<MotionReference>,
    /// (runner, motion) reported done since the last tick.
    done_signals: Vec<(String, String)>,
    /// A fresh non-zero `/cmd_vel` arrived since the last tick (the graph's `cmd_vel_skill`).
    cmd_vel_request: bool,
}

/// A runner's newest targets.
#[derive(Debug, Clone, Default)]
pub struct RunnerFeed {
    pub targets: Option<JointTargets>,
    pub received: Nanos,
    pub rejected: u64,
    pub last_error: String,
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
}

impl ArbiterCore {
    pub fn new(model: RobotModel, graph: GraphSpec, config: ArbiterConfig) -> Result<Self, ArbiterError> {
        graph.validate().map_err(ArbiterError::Graph)?;
        config.approach.validate().map_err(ArbiterError::Graph)?;
        if !graph.runners().is_empty() && !graph.skills.contains_key(&config.goal_skill) {
            return Err(ArbiterError::Graph(format!("goal_skill `{}` is not a skill of the graph", config.goal_skill)));
        }
        let initial = graph.initial.clone();
        Ok(ArbiterCore {
            graph,
            model,
            config,
            previous: initial.clone(),
            state: initial,
            entered_at: 0,
            start_q: None,
            pending: Vec::new(),
            latest: None,
            latest_received: 0,
            estop_latched: false,
            estop_requested: false,
            last_command: String::new(),
            last_accepted: true,
            commands_applied: 0,
            answer: None,
            reason: "start".into(),
            changed: true,
            runners: BTreeMap::new(),
            last_output: None,
            blend: None,
            odometry: None,
            pending_goal: None,
            goal: None,
            goal_dropped: false,
            rejected_inputs: 0,
            known_motions: None,
            requested_motion: None,
            motion_request: None,
            done_signals: Vec::new(),
            cmd_vel_request: false,
        })
    }

    pub fn state(&self) -> &str {
        &self.state
    }

    /// Robot state in URDF joint order (`/lowstate`), received at `now` on the arbiter's clock.
    pub fn on_lowstate(&mut self, state: LowState, now: Nanos) {
        let o = &state.imu_orientation;
        let finite = state.motor_state.iter().all(|m| m.q.is_finite() && m.dq.is_finite())
            && [o.w, o.x, o.y, o.z].iter().all(|v| v.is_finite())
            && (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z) > 0.5;
        if !finite {
            // Ignored: the previous state ages and goes stale as if this one never came.
            self.rejected_inputs += 1;
            return;
        }
        self.latest = Some(state);
        self.latest_received = now;
    }

    /// Queues a command; it takes effect at the first tick at or after its stamp.
    pub fn on_command(&mut self, command: BehaviorCommand) {
        let at = from_ros_time(&command.header.stamp);
        let index = self.pending.partition_point(|c| from_ros_time(&c.header.stamp) <= at);
        self.pending.insert(index, command);
    }

    pub fn on_estop(&mut self, stop: bool) {
        if stop {
            self.estop_requested = true;
            // Nothing queued before the stop may act after it (a reset must come after it).
            self.pending.clear();
            self.pending_goal = None;
        }
    }

    /// A runner's targets (`/joint_targets/<runner>`), matched to the robot's joints by name. A
    /// malformed one is rejected and counted; the runner's previous output ages as usual.
    pub fn on_runner_targets(&mut self, runner: &str, targets: JointTargets, now: Nanos) -> Result<(), String> {
        let checked = self.checked_runner_targets(targets);
        let feed = self.runners.entry(runner.to_string()).or_default();
        match checked {
            Ok(targets) => {
                feed.targets = Some(targets);
                feed.received = now;
                Ok(())
            }
            Err(e) => {
                feed.rejected += 1;
                feed.last_error = format!("runner `{runner}`: {e}");
                Err(feed.last_error.clone())
            }
        }
    }

    pub fn runner_feed(&self, runner: &str) -> Option<&RunnerFeed> {
        self.runners.get(runner)
    }

    fn checked_runner_targets(&self, t: JointTargets) -> Result<JointTargets, String> {
        let n = t.joint_names.len();
        for (name, values) in [("q", &t.q), ("dq", &t.dq), ("kp", &t.kp), ("kd", &t.kd), ("tau_ff", &t.tau_ff)] {
            if values.len() != n {
                return Err(format!("{name} has {} values for {n} joints", values.len()));
            }
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(format!("{name} holds {v}"));
            }
        }
        if t.kp.iter().any(|g| !(0.0..=self.config.max_kp).contains(g))
            || t.kd.iter().any(|g| !(0.0..=self.config.max_kd).contains(g))
        {
            return Err(format!("gains outside kp [0, {}], kd [0, {}]", self.config.max_kp, self.config.max_kd));
        }
        let reorder = |values: &[f64]| self.model.reorder_from(&t.joint_names, values).map_err(|e| e.to_string());
        Ok(JointTargets {
            q: reorder(&t.q)?,
            dq: reorder(&t.dq)?,
            kp: reorder(&t.kp)?,
            kd: reorder(&t.kd)?,
            tau_ff: reorder(&t.tau_ff)?,
            joint_names: self.model.joint_names().to_vec(),
            ..t
        })
    }

    /// The clips of the motion library (names from its index), for checking `play` commands.
    pub fn set_motions(&mut self, names: Vec<String>) {
        self.known_motions = Some(names);
    }

    /// A runner reports the motion it was asked for finished (the tracker's `done`).
    pub fn on_runner_done(&mut self, runner: &str, motion: &str) {
        self.done_signals.push((runner.to_string(), motion.to_string()));
    }

    /// The estimator's odometry (`/odom`), for goal approach.
    pub fn on_odometry(&mut self, odometry: Odometry) {
        let (p, o) = (&odometry.pose.pose.position, &odometry.pose.pose.orientation);
        if [p.x, p.y, p.z, o.w, o.x, o.y, o.z].iter().all(|v| v.is_finite()) {
            self.odometry = Some(odometry);
        } else {
            self.rejected_inputs += 1;
        }
    }

    /// A spatial goal (`/goal_pose`, frame `base` or `odom`); applied at the next tick. A goal
    /// whose pose is not a pose (non-finite position, zero or non-finite orientation) is refused
    /// at once, answered on `/behavior/state` (`reason`), and its reason returned for the shell to count.
    pub fn on_goal(&mut self, goal: PoseStamped) -> Result<(), String> {
        match approach::check_pose(&goal) {
            Ok(()) => {
                self.pending_goal = Some(goal);
                Ok(())
            }
            Err(reason) => {
                self.last_command = "goal_pose".into();
                self.commands_applied = self.commands_applied.wrapping_add(1);
                self.last_accepted = false;
                self.reason = reason.clone();
                self.changed = true;
                Err(reason)
            }
        }
    }

    /// A velocity command (`/cmd_vel`) as the runner will see it. With the graph's
    /// `cmd_vel_skill`, a fresh non-zero one applies that skill at the next tick where the skill
    /// is allowed (Nav2 sends nothing but `/cmd_vel`); a non-finite one is refused.
    pub fn on_cmd_vel(&mut self, twist: &Twist) -> Result<(), String> {
        let (l, a) = (&twist.linear, &twist.angular);
        let values = [l.x, l.y, l.z, a.x, a.y, a.z];
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(format!("/cmd_vel holds {v}"));
        }
        // Below this a command is "stop": it must not start a walk.
        const STILL: f64 = 1e-3;
        if [l.x, l.y, a.z].iter().any(|v| v.abs() > STILL) {
            self.cmd_vel_request = true;
            // The planner has taken over: a goal being approached gives way.
            self.drop_goal();
        }
        Ok(())
    }

    pub fn goal(&self) -> Option<&Goal> {
        self.goal.as_ref()
    }

    /// Joint positions of the newest robot state (URDF order).
    fn measured_q(&self) -> Option<Vec<f64>> {
        self.latest.as_ref().map(|s| s.motor_state.iter().map(|m| m.q).collect())
    }

    fn enter(&mut self, next: &str, now: Nanos, reason: String) {
        let from_runner = self.runner_of(&self.state).map(|r| (r, self.stale_after(&self.state)));
        if next != self.state {
            self.previous = std::mem::replace(&mut self.state, next.to_string());
            // A goal, and a requested motion, belong to the state they were given in.
            self.drop_goal();
            self.requested_motion = None;
        }
        self.blend = match (self.graph.states[next].blend_s, &self.last_output) {
            (Some(duration_s), Some(from)) => Some(Blend { from: from.clone(), from_runner, start: now, duration_s }),
            _ => None,
        };

        self.entered_at = now;
        self.start_q = self.measured_q();
        self.reason = reason;
        self.changed = true;
    }

    fn apply(&mut self, command: &BehaviorCommand, now: Nanos) {
        self.last_command = command.skill.clone();
        self.commands_applied = self.commands_applied.wrapping_add(1);
        self.changed = true;
        let verdict = match self.graph.skills.get(&command.skill) {
            None => Err(format!(
                "unknown skill `{}` (known: {})",
                command.skill,
                self.graph.skills.keys().cloned().collect::<Vec<_>>().join(", ")
            )),
            Some(_) if self.estop_latched && command.skill != self.graph.estop_reset_skill => {
                Err(format!("e-stop latched: only `{}` is accepted", self.graph.estop_reset_skill))
            }
            Some(skill)
                if !skill
                    .from
                    .iter()
                    .any(|f| f == &self.state || (f == "any" && self.state != self.graph.estop_state)) =>
            {
                Err(format!("`{}` is not allowed in state `{}`", command.skill, self.state))
            }
            Some(skill) if skill.motion && !self.motion_known(&command.motion) => Err(match &self.known_motions {
                _ if command.motion.is_empty() => format!("`{}` needs a motion name", command.skill),
                Some(names) => format!("unknown motion `{}` (library: {})", command.motion, names.join(", ")),
                None => format!("`{}`: no motion library configured", command.skill),
            }),
            Some(skill) => {
                let to = skill.routes.get(&self.state).unwrap_or(&skill.to).clone();
                self.entry_guard(&to, now).map(|_| to)
            }
        };
        let plays = self.graph.skills.get(&command.skill).is_some_and(|s| s.motion);
        match verdict {
            Ok(next) => {
                if command.skill == self.graph.estop_reset_skill {
                    self.estop_latched = false;
                }
                self.last_accepted = true;
                // Any new command interrupts a goal being approached.
                self.drop_goal();
                self.enter(&next, now, format!("command `{}`", command.skill));
                if plays {
                    self.requested_motion = Some(command.motion.clone());
                    self.motion_request = Some(MotionReference { name: command.motion.clone(), ..Default::default() });
                    self.reason = format!("command `{}` `{}`", command.skill, command.motion);
                }
            }
            Err(reason) => {
                self.last_accepted = false;
                self.reason = reason;
            }
        }
        self.answer = Some((command.skill.clone(), self.last_accepted, self.reason.clone()));
    }

    fn motion_known(&self, name: &str) -> bool {
        !name.is_empty() && self.known_motions.as_ref().is_some_and(|names| names.iter().any(|n| n == name))
    }

    /// Ends a runner state whose runner reported the requested motion done.
    fn check_done(&mut self, now: Nanos) {
        let signals = std::mem::take(&mut self.done_signals);
        let spec = self.graph.states[&self.state].clone();
        let (Some(next), Some(runner), Some(motion)) =
            (&spec.next_when_done, self.runner_of(&self.state), self.requested_motion.clone())
        else {
            return;
        };
        if signals.iter().any(|(r, m)| *r == runner && *m == motion) {
            self.enter(next, now, format!("`{motion}` done"));
        }
    }

    /// The runner a state forwards, if it is a runner state.
    fn runner_of(&self, state: &str) -> Option<String> {
        match self.graph.states.get(state)?.behavior() {
            Ok(Behavior::Runner { runner }) => Some(runner),
            _ => None,
        }
    }

    /// The runner's targets if they arrived within `stale` of `now` and were computed from a
    /// robot state no more than `stale` older than the newest one here (a runner cut off from the
    /// robot state must not pass for alive).
    fn fresh_runner_targets(&self, runner: &str, now: Nanos, stale: Nanos) -> Option<&JointTargets> {
        let feed = self.runners.get(runner)?;
        let newest_state = self.latest.as_ref().map_or(Nanos::MIN, |s| from_ros_time(&s.header.stamp));
        feed.targets
            .as_ref()
            .filter(|t| now - feed.received <= stale && newest_state - from_ros_time(&t.input_stamp) <= stale)
    }

    /// The runners whose output this tick will use: the active one and one being blended out.
    pub fn runners_in_use(&self) -> Vec<String> {
        let blended = self.blend.as_ref().and_then(|b| b.from_runner.as_ref().map(|(r, _)| r.clone()));
        self.runner_of(&self.state).into_iter().chain(blended).collect()
    }

    fn drop_goal(&mut self) {
        if self.goal.take().is_some() {
            self.goal_dropped = true;
        }
    }

    fn stale_after(&self, state: &str) -> Nanos {
        let ms = self.graph.states[state].runner_stale_ms.unwrap_or(100.0);
        (ms * 1e6) as Nanos
    }

    /// Whether `state` may be entered now: its `enter_near` pose, and a live runner.
    fn entry_guard(&self, state: &str, now: Nanos) -> Result<(), String> {
        let spec = &self.graph.states[state];
        if let Some(near) = &spec.enter_near {
            let fresh = self.latest.is_some() && now - self.latest_received <= self.config.state_stale_after;
            let Some(q) = self.measured_q().filter(|_| fresh) else {
                return Err(format!("`{state}` needs fresh robot state"));
            };
            let pose = self.pose(&near.pose);
            let (worst, joint) = q
                .iter()
                .zip(&pose)
                .enumerate()
                .map(|(j, (a, b))| ((a - b).abs(), j))
                .fold((0.0, 0), |best, x| if x.0 > best.0 || x.0.is_nan() { x } else { best });
            if worst.is_nan() || worst > near.tolerance_rad {
                return Err(format!(
                    "`{state}` needs every joint within {} rad of `{}`: {} is {worst:.3} rad away",
                    near.tolerance_rad,
                    near.pose,
                    self.model.joint_names()[joint]
                ));
            }
        }
        if let Some(runner) = self.runner_of(state) {
            if self.fresh_runner_targets(&runner, now, self.stale_after(state)).is_none() {
                return Err(format!("runner `{runner}` has no fresh output"));
            }
        }
        Ok(())
    }

    /// Safety gating of the current state: tilt and the runner's liveness.
    fn check_faults(&mut self, now: Nanos) {
        let spec = self.graph.states[&self.state].clone();
        let Some(on_fault) = spec.on_fault.clone() else { return };
        let tilt = self.latest.as_ref().map(|s| {
            let o = &s.imu_orientation;
            let up = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)) * Vector3::z();
            up.z.clamp(-1.0, 1.0).acos().to_degrees()
        });
        let fault = if let (Some(limit), Some(tilt)) = (spec.max_tilt_deg, tilt) {
            // Written so that a NaN tilt is a fault too.
            (tilt.is_nan() || tilt > limit).then(|| format!("tilt {tilt:.1} deg beyond {limit} deg"))
        } else {
            None
        };
        let fault = fault.or_else(|| {
            let runner = self.runner_of(&self.state)?;
            let stale = self.stale_after(&self.state);
            self.fresh_runner_targets(&runner, now, stale)
                .is_none()
                .then(|| format!("runner `{runner}` output stale (> {} ms)", stale / 1_000_000))
        });
        if let Some(reason) = fault {
            self.enter(&on_fault, now, format!("fault in `{}`: {reason}", self.state));
        }
    }

    /// Takes a new goal: converts it to the odometry frame and starts walking towards it.
    fn apply_goal(&mut self, goal: PoseStamped, now: Nanos) {
        self.last_command = "goal_pose".into();
        self.commands_applied = self.commands_applied.wrapping_add(1);
        self.changed = true;
        let walk = self.config.goal_skill.clone();
        let verdict = Goal::from_pose(&goal, self.odometry.as_ref(), &self.config.approach).and_then(|g| {
            let walking_to = self.graph.skills.get(&walk).map(|s| s.to.clone());
            if self.runner_of(&self.state).is_some() && walking_to.as_deref() == Some(self.state.as_str()) {
                return Ok(g);
            }
            // Not walking yet: walk first, by the graph's own rules.
            let command = BehaviorCommand { skill: walk.clone(), ..Default::default() };
            self.apply(&command, now);
            self.last_command = "goal_pose".into();
            if self.last_accepted {
                Ok(g)
            } else {
                Err(format!("cannot walk to the goal: {}", self.reason))
            }
        });
        match verdict {
            Ok(goal) => {
                self.last_accepted = true;
                self.reason = format!("approaching goal ({:.2}, {:.2}) in `odom`", goal.x, goal.y);
                self.goal = Some(goal);
            }
            Err(reason) => {
                self.last_accepted = false;
                self.reason = reason;
            }
        }
        self.answer = Some(("goal_pose".into(), self.last_accepted, self.reason.clone()));
    }

    /// Nav2's contract: a fresh `/cmd_vel` applies `cmd_vel_skill` where it is allowed. Not an
    /// operator command: elsewhere it is ignored silently (a planner streams at 10-20 Hz), and a
    /// refused entry is reported once per reason, not every tick.
    fn apply_cmd_vel(&mut self, now: Nanos) {
        let Some(skill) = self.graph.cmd_vel_skill.clone() else { return };
        let Some(spec) = self.graph.skills.get(&skill) else { return };
        // Only from a settled state: not while blending into it (e.g. the last 0.5 s of a stand-up).
        if self.estop_latched || self.blend.is_some() || !spec.from.iter().any(|f| f == &self.state) {
            return;
        }
        let to = spec.routes.get(&self.state).unwrap_or(&spec.to).clone();
        if to == self.state {
            return;
        }
        match self.entry_guard(&to, now) {
            Ok(()) => {
                self.last_command = "cmd_vel".into();
                self.last_accepted = true;
                self.enter(&to, now, format!("`/cmd_vel` applied `{skill}` (cmd_vel_skill)"));
            }
            Err(reason) => {
                let reason = format!("`/cmd_vel` cannot apply `{skill}`: {reason}");
                if reason != self.reason {
                    self.reason = reason;
                    self.changed = true;
                }
            }
        }
    }

    /// The approach velocity towards the active goal, or None (and the goal done) once reached.
    fn goal_velocity(&mut self) -> Option<Twist> {
        if std::mem::take(&mut self.goal_dropped) && self.goal.is_none() {
            return Some(Twist::default());
        }
        let goal = self.goal.as_ref()?;
        let odometry = self.odometry.as_ref()?;
        match goal.approach(odometry, &self.config.approach) {
            Some(u) => Some(u),
            None => {
                self.goal = None;
                self.goal_dropped = false;
                self.reason = "goal reached".into();
                self.changed = true;
                // One zero command so the runner stops at once instead of coasting on the last one.
                Some(Twist::default())
            }
        }
    }

    /// One decision tick at `now`.
    pub fn step(&mut self, now: Nanos) -> StepOutput {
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
        if self.start_q.is_none() && self.latest.is_some() {
            // Entered before any robot state arrived: the behaviour starts now, from the first one
            // (a move must not run its clock, or jump, without knowing where the robot is).
            self.start_q = self.measured_q();
            self.entered_at = now;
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
        let goal_velocity = self.goal_velocity();
        StepOutput {
            targets,
            changed: std::mem::take(&mut self.changed),
            answer: self.answer.take(),
            goal_velocity,
            motion_request: self.motion_request.take(),
        }
    }

    fn pose(&self, name: &str) -> Vec<f64> {
        if name == "nominal" {
            return self.model.nominal_pose();
        }
        let pose = &self.graph.poses[name];
        let mut q = vec![0.0; self.model.num_joints()];
        for leg in self.model.legs() {
            q[leg.joints[0]] = pose.hip;
            q[leg.joints[1]] = pose.thigh;
            q[leg.joints[2]] = pose.calf;
        }
        q
    }

    fn targets(&mut self, now: Nanos) -> Option<JointTargets> {
        let state = self.latest.clone()?;
        let state = &state;
        if now - self.latest_received > self.config.state_stale_after {
            return None;
        }
        let measured: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let o = &state.imu_orientation;
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z));
        let n = self.model.num_joints();
        // Validated at start: every state's behaviour is well formed.
        let behavior = self.graph.states[&self.state].behavior().ok()?;
        if let Behavior::Runner { runner } = &behavior {
            let own = self.fresh_runner_targets(runner, now, self.stale_after(&self.state))?.clone();
            let own = JointTargets { q: self.inside_limits(&own.q), ..own };
            return Some(self.blended(own, state, now));
        }
        let (q, dq, kp, kd, support) = match &behavior {
            Behavior::Damping => (measured.clone(), vec![0.0; n], 0.0, self.config.damping_kd, 0.0),
            Behavior::Hold { pose } => {
                (self.pose(pose), vec![0.0; n], self.config.posture_kp, self.config.posture_kd, 1.0)
            }
            Behavior::Runner { .. } => unreachable!("handled above"),
            Behavior::MoveTo { pose, duration_s } => {
                let target = self.pose(pose);
                let start = self.start_q.clone().unwrap_or_else(|| measured.clone());
                let (s, ds) = min_jerk((now - self.entered_at) as f64 / 1e9 / duration_s);
                let q = start.iter().zip(&target).map(|(a, b)| a + (b - a) * s).collect();
                let dq = start.iter().zip(&target).map(|(a, b)| (b - a) * ds / duration_s).collect();
                // Weight moves onto the feet towards a standing pose, off them towards any other.
                let support = if pose == "nominal" { s } else { 1.0 - s };
                (q, dq, self.config.posture_kp, self.config.posture_kd, support)
            }
        };
        let q = self.inside_limits(&q);
        let feedforward = self.graph.states[&self.state].feedforward;
        let tau_ff = if feedforward && support > 0.0 {
            match self.model.gravity_compensation(&q, &orientation, [true; 4]) {
                Ok((tau, _)) => tau.iter().map(|t| t * support).collect(),
                Err(_) => vec![0.0; n],
            }
        } else {
            vec![0.0; n]
        };
        let own = JointTargets {
            header: Header::default(),
            input_stamp: Default::default(),
            source: String::new(),
            joint_names: self.model.joint_names().to_vec(),
            q,
            dq,
            kp: vec![kp; n],
            kd: vec![kd; n],
            tau_ff,
        };
        Some(self.blended(own, state, now))
    }

    fn inside_limits(&self, q: &[f64]) -> Vec<f64> {
        q.iter()
            .enumerate()
            .map(|(j, v)| {
                let l = self.model.limits(j);
                v.clamp(l.lower + self.config.limit_margin, l.upper - self.config.limit_margin)
            })
            .collect()
    }

    /// Mixes this state's own targets with the blend source (min-jerk weight), and stamps them.
    fn blended(&mut self, own: JointTargets, state: &LowState, now: Nanos) -> JointTargets {
        let mut out = own;
        if let Some(blend) = &self.blend {
            let (w, _) = min_jerk((now - blend.start) as f64 / 1e9 / blend.duration_s);
            // A runner being blended out keeps running: mix with its live output while it lasts,
            // and with the last of it if it goes quiet.
            let live = blend.from_runner.as_ref().and_then(|(r, stale)| self.fresh_runner_targets(r, now, *stale));
            let from = live.cloned().unwrap_or_else(|| blend.from.clone());
            if let Some(blend) = &mut self.blend {
                blend.from = from.clone();
            }
            let mix = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a + (b - a) * w).collect::<Vec<f64>>();
            out = JointTargets {
                q: mix(&from.q, &out.q),
                dq: mix(&from.dq, &out.dq),
                kp: mix(&from.kp, &out.kp),
                kd: mix(&from.kd, &out.kd),
                tau_ff: mix(&from.tau_ff, &out.tau_ff),
                ..out
            };
            if w >= 1.0 {
                self.blend = None;
            }
        }
        out.header = Header { stamp: to_ros_time(now), frame_id: String::new() };
        out.input_stamp = state.header.stamp.clone();
        out.source = self.state.clone();
        out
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
            inputs: Vec::new(), // the shell's subscriptions
        }
    }
}
