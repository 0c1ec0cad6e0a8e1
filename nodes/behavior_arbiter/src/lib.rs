//! The behavior arbiter's core (report §4.2: "the state machine is used mainly for arbitration,
//! smooth transition, and safety gating"). It walks the state graph given in the launch YAML on
//! skills from `/behavior/command` and on `/estop`, and turns the current state's behaviour into
//! joint targets for the motor bridge. No I/O: the binary feeds it messages and the time.
//!
//! Commands are applied at the first tick at or after their header stamp, so a scripted scenario is
//! deterministic in lockstep whatever the delivery delay.

pub mod graph;

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, JointTargets, LowState};
use abot_msgs::std_msgs::msg::Header;
use abot_robot::RobotModel;
use abot_runtime::time::{from_ros_time, to_ros_time, Nanos};
use nalgebra::{Quaternion, UnitQuaternion};

pub use graph::{Behavior, GraphSpec, LegPose, SkillSpec, StateSpec};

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
}

impl Default for ArbiterConfig {
    fn default() -> Self {
        ArbiterConfig {
            posture_kp: 40.0,
            posture_kd: 1.0,
            damping_kd: 2.0,
            state_stale_after: 100_000_000,
            limit_margin: 0.03,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ArbiterError {
    #[error("state graph: {0}")]
    Graph(String),
}

/// Min-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1], and ds/dτ.
pub fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    (10.0 * t3 - 15.0 * t3 * t + 6.0 * t3 * t2, 30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2)
}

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
}

impl ArbiterCore {
    pub fn new(model: RobotModel, graph: GraphSpec, config: ArbiterConfig) -> Result<Self, ArbiterError> {
        graph.validate().map_err(ArbiterError::Graph)?;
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
        })
    }

    pub fn state(&self) -> &str {
        &self.state
    }

    /// Robot state in URDF joint order (`/lowstate`), received at `now` on the arbiter's clock.
    pub fn on_lowstate(&mut self, state: LowState, now: Nanos) {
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
        }
    }

    /// Joint positions of the newest robot state (URDF order).
    fn measured_q(&self) -> Option<Vec<f64>> {
        self.latest.as_ref().map(|s| s.motor_state.iter().map(|m| m.q).collect())
    }

    fn enter(&mut self, next: &str, now: Nanos, reason: String) {
        if next != self.state {
            self.previous = std::mem::replace(&mut self.state, next.to_string());
        }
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
            Some(skill) => Ok(skill.to.clone()),
        };
        match verdict {
            Ok(next) => {
                if command.skill == self.graph.estop_reset_skill {
                    self.estop_latched = false;
                }
                self.last_accepted = true;
                self.enter(&next, now, format!("command `{}`", command.skill));
            }
            Err(reason) => {
                self.last_accepted = false;
                self.reason = reason;
            }
        }
        self.answer = Some((command.skill.clone(), self.last_accepted, self.reason.clone()));
    }

    /// One decision tick at `now`.
    pub fn step(&mut self, now: Nanos) -> StepOutput {
        if std::mem::take(&mut self.estop_requested) && !self.estop_latched {
            self.estop_latched = true;
            let estop = self.graph.estop_state.clone();
            self.enter(&estop, now, "e-stop".into());
        }
        let due = self.pending.partition_point(|c| from_ros_time(&c.header.stamp) <= now);
        for command in self.pending.drain(..due).collect::<Vec<_>>() {
            self.apply(&command, now);
        }
        if self.start_q.is_none() && self.latest.is_some() {
            // Entered before any robot state arrived: the behaviour starts now, from the first one
            // (a move must not run its clock, or jump, without knowing where the robot is).
            self.start_q = self.measured_q();
            self.entered_at = now;
        }
        let spec = self.graph.states[&self.state].clone();
        if let (Ok(Behavior::MoveTo { duration_s, .. }), Some(next)) = (spec.behavior(), &spec.next) {
            if self.start_q.is_some() && (now - self.entered_at) as f64 / 1e9 >= duration_s {
                let next = next.clone();
                self.enter(&next, now, format!("`{}` done", self.state));
            }
        }
        let targets = self.targets(now);
        StepOutput { targets, changed: std::mem::take(&mut self.changed), answer: self.answer.take() }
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
        let state = self.latest.as_ref()?;
        if now - self.latest_received > self.config.state_stale_after {
            return None;
        }
        let measured: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let o = &state.imu_orientation;
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z));
        let n = self.model.num_joints();
        // Validated at start: every state's behaviour is well formed.
        let behavior = self.graph.states[&self.state].behavior().ok()?;
        let (q, dq, kp, kd, support) = match &behavior {
            Behavior::Damping => (measured.clone(), vec![0.0; n], 0.0, self.config.damping_kd, 0.0),
            Behavior::Hold { pose } => {
                (self.pose(pose), vec![0.0; n], self.config.posture_kp, self.config.posture_kd, 1.0)
            }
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
        let q: Vec<f64> = q
            .iter()
            .enumerate()
            .map(|(j, v)| {
                let l = self.model.limits(j);
                v.clamp(l.lower + self.config.limit_margin, l.upper - self.config.limit_margin)
            })
            .collect();
        let tau_ff = if support > 0.0 {
            match self.model.gravity_compensation(&q, &orientation, [true; 4]) {
                Ok((tau, _)) => tau.iter().map(|t| t * support).collect(),
                Err(_) => vec![0.0; n],
            }
        } else {
            vec![0.0; n]
        };
        Some(JointTargets {
            header: Header { stamp: to_ros_time(now), frame_id: String::new() },
            input_stamp: state.header.stamp.clone(),
            source: self.state.clone(),
            joint_names: self.model.joint_names().to_vec(),
            q,
            dq,
            kp: vec![kp; n],
            kd: vec![kd; n],
            tau_ff,
        })
    }

    /// The `/behavior/state` message for `now`.
    pub fn behavior_state(&self, now: Nanos) -> BehaviorState {
        BehaviorState {
            header: Header { stamp: to_ros_time(now), frame_id: String::new() },
            state: self.state.clone(),
            previous_state: self.previous.clone(),
            active_runner: "arbiter".into(),
            time_in_state: (now - self.entered_at) as f64 / 1e9,
            estop_latched: self.estop_latched,
            last_command: self.last_command.clone(),
            commands_received: self.commands_applied,
            last_command_accepted: self.last_accepted,
            reason: self.reason.clone(),
        }
    }
}
