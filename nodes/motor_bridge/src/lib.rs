//! The motor bridge's core: the last line of safety between the graph and the motors (report §4.2:
//! "the latest runner outputs are consumed by the high-rate command loop without blocking command
//! publication"). Every tick it turns the newest arbiter command into a `LowCmd` for the robot:
//!
//! - joints are matched by **name** between the command, the URDF order and the robot's order;
//! - targets are clamped inside the joint limits with a margin, and moved so the PD torque estimate
//!   `kp(q* − q) + kd(dq* − dq) + τ_ff` stays inside the URDF effort limit;
//! - a position target moves no faster than a fraction of the joint's velocity limit (a runner's
//!   50 Hz steps become ramps at the motor rate) and a velocity target is cut to it;
//! - a joint faster than its velocity limit gets no stiffness that tick (damping only);
//! - a command with NaN/Inf, unknown or missing joints, ragged arrays or negative/excessive gains is
//!   rejected and counted, and changes nothing: the last good command goes on under the watchdogs
//!   below, so one bad sample (from anyone) cannot collapse a standing robot, and a stream of them
//!   damps it within `damp_after`;
//! - watchdogs: command older than `hold_after` → hold the last targets; older than `damp_after` →
//!   damping; robot state missing for `lowstate_debounce_ticks` consecutive ticks → passive;
//!   e-stop → damping on the next tick, latched until reset.
//!
//! No I/O here: the binary feeds it messages and the time.

#[cfg(feature = "node")]
pub mod params;
pub mod unitree_go;

use abot_msgs::abot_msgs::msg::{BridgeStatus, JointTargets, LowCmd, LowState, MotorCmd};
use abot_msgs::time::{to_ros_time, Nanos};
use abot_robot::{JointCommand, JointLimits, NamedTargets, RobotModel};

/// Watchdog states, as published in `BridgeStatus.watchdog`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watchdog {
    Ok,
    Hold,
    Damping,
    Passive,
}

impl Watchdog {
    pub fn code(self) -> u8 {
        match self {
            Watchdog::Ok => BridgeStatus::WATCHDOG_OK,
            Watchdog::Hold => BridgeStatus::WATCHDOG_HOLD,
            Watchdog::Damping => BridgeStatus::WATCHDOG_DAMPING,
            Watchdog::Passive => BridgeStatus::WATCHDOG_PASSIVE,
        }
    }
}

/// A posture command for the bridge: every named joint to `q` with the same gains, no feedforward.
pub fn posture_command(joint_names: &[String], q: &[f64], kp: f64, kd: f64, source: &str) -> JointTargets {
    let n = joint_names.len();
    JointTargets {
        joint_names: joint_names.to_vec(),
        q: q.to_vec(),
        dq: vec![0.0; n],
        kp: vec![kp; n],
        kd: vec![kd; n],
        tau_ff: vec![0.0; n],
        source: source.into(),
        ..Default::default()
    }
}

/// Bridge settings: the robot's facts from its profile, the watchdog timing from the launch config.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Joint names of the robot's motor slots, in LowState/LowCmd order.
    pub robot_joint_order: Vec<String>,
    /// Targets stay this far inside the URDF position limits, rad.
    pub position_margin: f64,
    /// A joint faster than this fraction of its URDF velocity limit loses its stiffness.
    pub velocity_guard_factor: f64,
    /// Position targets move at most at this fraction of the URDF velocity limit, and velocity
    /// targets are cut to it. A 50 Hz runner holds each target for a decision period, so its plan
    /// reaches a swing leg as steps, and a PD answers a step with a velocity spike: steps of
    /// 0.3-0.5 rad late in a swing drove a calf to 1.02-1.12 times its limit in the soak. Ramped,
    /// the joint follows a target whose speed is bounded. A position-only policy carries its torque
    /// in the target's offset from the measured pose, so the ramp also delays its torque: the
    /// graphs that run the locomotion student set 1.2 (policies/locomotion_student/README.md).
    pub target_rate_factor: f64,
    /// How much rate a tick may save up: one motor tick, so that a position target never jumps
    /// (a late tick moves it no further than an on-time one).
    pub rate_window: Nanos,
    /// Damping gain of the damping mode, Nm·s/rad.
    pub damping_kd: f64,
    /// Command age after which the last targets are held.
    pub hold_after: Nanos,
    /// Command age after which the robot damps.
    pub damp_after: Nanos,
    /// Consecutive ticks without robot state before the motors go passive.
    pub lowstate_debounce_ticks: u32,
}

impl BridgeConfig {
    /// The robot's motor order and damping (its profile), and the defaults of the
    /// hardware-loop design: hold after 50 ms, damp after 200 ms, passive after 10 missed ticks.
    pub fn for_robot(model: &RobotModel) -> Self {
        let gains = model.profile().gains;
        BridgeConfig {
            robot_joint_order: model.motor_order().to_vec(),
            position_margin: 0.02,
            velocity_guard_factor: 1.0,
            target_rate_factor: 0.8,
            rate_window: (1e9 / model.profile().rates.motor_hz).round() as Nanos,
            damping_kd: gains.damping_kd,
            hold_after: 50_000_000,
            damp_after: 200_000_000,
            lowstate_debounce_ticks: 10,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("motor order (robot profile `motor_order`): {0}")]
    JointOrder(String),
}

/// Counters reported in `/motor_bridge/status`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counters {
    pub ticks: u64,
    pub commands_received: u64,
    pub commands_rejected: u64,
    pub position_clamps: u64,
    pub torque_clamps: u64,
    pub velocity_guard_trips: u64,
    /// Joint-ticks whose position target was slowed or velocity target cut to the rate limit.
    pub rate_clamps: u64,
    pub lowstate_misses: u64,
}

/// One joint's position target under the rate limit: what was sent last tick (`None` after a
/// tick without stiffness: the next target starts from the measured position) and how far it
/// may move now (refilled at the rate by the time since the last tick, holding one window).
#[derive(Debug, Clone, Copy, Default)]
struct RateLimit {
    sent: Option<f64>,
    allowance: f64,
}

/// Joint targets in URDF order.
type Targets = JointCommand;

/// What one tick produced.
#[derive(Debug, Clone)]
pub struct TickOutput {
    /// The command for the robot, motors in the robot's order.
    pub lowcmd: LowCmd,
    /// The newest robot state re-ordered into URDF joint order, when one arrived this tick.
    pub lowstate_urdf: Option<LowState>,
    pub watchdog: Watchdog,
    /// Send nothing: another controller is publishing low-level commands (two streams of motor
    /// commands fighting is how robots get flipped), so this bridge stays off the motors.
    pub silent: bool,
}

/// How long another controller's low-level commands must have stopped before this bridge drives
/// the motors (at start, and whenever one appears).
pub const OTHER_CONTROLLER_QUIET: Nanos = 500_000_000;

#[derive(Debug)]
pub struct BridgeCore {
    config: BridgeConfig,
    model: RobotModel,
    /// URDF limits, in URDF order.
    limits: Vec<JointLimits>,
    joint_names: Vec<String>,
    /// For each robot slot, its URDF joint index.
    slot_to_urdf: Vec<usize>,
    command: Option<(Targets, Nanos)>,
    estop_latched: bool,
    /// Newest robot state, URDF order.
    state: Option<LowState>,
    consecutive_misses: u32,
    /// Passive because robot state was lost; cleared by a command that arrives after it is back.
    state_lost: bool,
    last_seq: u32,
    counters: Counters,
    reason: String,
    /// The newest low-level command from another controller: when, and its writer.
    other_controller: Option<(Nanos, String)>,
    /// Per URDF joint, the rate limit's state.
    rate: Vec<RateLimit>,
    last_tick: Option<Nanos>,
}

impl BridgeCore {
    pub fn new(model: &RobotModel, config: BridgeConfig) -> Result<Self, BridgeError> {
        let n = model.num_joints();
        if config.robot_joint_order.len() != n {
            return Err(BridgeError::JointOrder(format!(
                "{} names given, the robot has {n} joints",
                config.robot_joint_order.len()
            )));
        }
        let mut slot_to_urdf = Vec::with_capacity(n);
        for name in &config.robot_joint_order {
            let index = model.joint_index(name).map_err(|e| BridgeError::JointOrder(e.to_string()))?;
            if slot_to_urdf.contains(&index) {
                return Err(BridgeError::JointOrder(format!("`{name}` appears twice")));
            }
            slot_to_urdf.push(index);
        }
        Ok(BridgeCore {
            limits: (0..n).map(|j| *model.limits(j)).collect(),
            joint_names: model.joint_names().to_vec(),
            model: model.clone(),
            slot_to_urdf,
            config,
            command: None,
            estop_latched: false,
            state: None,
            consecutive_misses: 0,
            state_lost: false,
            last_seq: 0,
            counters: Counters::default(),
            reason: "no command yet".into(),
            other_controller: None,
            rate: vec![RateLimit::default(); n],
            last_tick: None,
        })
    }

    /// Joint names in URDF order (the order of `/motor_bridge/lowstate` and of `/joint_states`).
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Takes a command from the arbiter. A bad command is rejected with the reason and counted;
    /// the last good one goes on, aging under the hold and damping watchdogs.
    pub fn on_command(&mut self, command: &JointTargets, now: Nanos) -> Result<(), String> {
        self.counters.commands_received += 1;
        match self.validate(command) {
            Ok(targets) => {
                self.command = Some((targets, now));
                self.state_lost = false;
                Ok(())
            }
            Err(reason) => {
                self.counters.commands_rejected += 1;
                Err(reason)
            }
        }
    }

    /// The robot's input check (names, finite values, the profile's gain limits).
    fn validate(&self, c: &JointTargets) -> Result<Targets, String> {
        self.model.joint_command(NamedTargets {
            joint_names: &c.joint_names,
            q: &c.q,
            dq: &c.dq,
            kp: &c.kp,
            kd: &c.kd,
            tau_ff: &c.tau_ff,
        })
    }

    /// A low-level command on the robot's command topic from a writer that is not this bridge:
    /// the bridge sends nothing until that controller has been quiet for [`OTHER_CONTROLLER_QUIET`].
    pub fn on_other_controller(&mut self, writer: &str, now: Nanos) {
        self.other_controller = Some((now, writer.to_string()));
    }

    /// `/estop` true latches damping from the next tick; false does not release it.
    pub fn on_estop(&mut self, stop: bool) {
        if stop && !self.estop_latched {
            self.estop_latched = true;
        }
    }

    /// Releases the e-stop latch (`estop_reset` on `/behavior/command`).
    pub fn on_estop_reset(&mut self) {
        self.estop_latched = false;
    }

    pub fn estop_latched(&self) -> bool {
        self.estop_latched
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Why the watchdog is where it is.
    pub fn reason(&self) -> &str {
        &self.reason
    }

    /// One motor-loop tick at `now` with the robot state that arrived since the last tick.
    pub fn tick(&mut self, now: Nanos, new_state: Option<&LowState>) -> TickOutput {
        self.counters.ticks += 1;
        let lowstate_urdf = new_state.map(|s| self.to_urdf_order(s));
        match &lowstate_urdf {
            Some(state) => {
                self.last_seq = state.seq;
                self.state = Some(state.clone());
                self.consecutive_misses = 0;
            }
            None => {
                self.counters.lowstate_misses += 1;
                self.consecutive_misses += 1;
                if self.consecutive_misses >= self.config.lowstate_debounce_ticks {
                    self.state_lost = true;
                }
            }
        }
        let since_last = self.last_tick.map_or(0, |t| (now - t).max(0));
        self.last_tick = Some(now);
        let (watchdog, motors) = self.decide(now, since_last);
        let lowcmd = LowCmd {
            header: abot_msgs::std_msgs::msg::Header { stamp: to_ros_time(now), frame_id: String::new() },
            seq: self.last_seq,
            mode: if watchdog == Watchdog::Passive { LowCmd::MODE_PASSIVE } else { LowCmd::MODE_SERVO },
            motor_cmd: std::array::from_fn(|slot| motors[self.slot_to_urdf[slot]].clone()),
        };
        let other = self.other_controller.as_ref().filter(|(at, _)| now - at < OTHER_CONTROLLER_QUIET);
        let silent = other.is_some();
        if silent || !matches!(watchdog, Watchdog::Ok | Watchdog::Hold) {
            // Nothing of ours drives the motors: the next targets start from the measured state.
            self.rate.fill(RateLimit::default());
        }
        let watchdog = if let Some((_, writer)) = other {
            self.reason = format!(
                "another controller is publishing low-level commands (writer {writer}): not driving the motors until it has been quiet for {} ms",
                OTHER_CONTROLLER_QUIET / 1_000_000
            );
            Watchdog::Passive
        } else {
            watchdog
        };
        TickOutput { lowcmd, lowstate_urdf, watchdog, silent }
    }

    fn decide(&mut self, now: Nanos, since_last: Nanos) -> (Watchdog, Vec<MotorCmd>) {
        let passive = || vec![MotorCmd::default(); 12];
        let Some(state) = self.state.clone() else {
            self.reason = "no robot state yet".into();
            return (Watchdog::Passive, passive());
        };
        if self.state_lost {
            self.reason = format!(
                "robot state missing for {} ticks",
                self.consecutive_misses.max(self.config.lowstate_debounce_ticks)
            );
            return (Watchdog::Passive, passive());
        }
        let damping = |reason: String, me: &mut Self| {
            me.reason = reason;
            (Watchdog::Damping, me.damping(&state))
        };
        if self.estop_latched {
            return damping("e-stop latched".into(), self);
        }
        let Some((targets, received)) = self.command.clone() else {
            return damping("no command yet".into(), self);
        };
        let age = now - received;
        if age >= self.config.damp_after {
            return damping(format!("no command for {} ms", age / 1_000_000), self);
        }
        let watchdog = if age >= self.config.hold_after {
            self.reason = format!("holding: no command for {} ms", age / 1_000_000);
            Watchdog::Hold
        } else {
            self.reason = "ok".into();
            Watchdog::Ok
        };
        (watchdog, self.apply_limits(&targets, &state, since_last))
    }

    fn damping(&self, state: &LowState) -> Vec<MotorCmd> {
        state
            .motor_state
            .iter()
            .map(|m| MotorCmd { q: m.q, dq: 0.0, kp: 0.0, kd: self.config.damping_kd, tau_ff: 0.0 })
            .collect()
    }

    /// The final clamps, per joint, against the measured state; `since_last` is the time since
    /// the previous tick (the rate limit's refill).
    fn apply_limits(&mut self, t: &Targets, state: &LowState, since_last: Nanos) -> Vec<MotorCmd> {
        (0..self.joint_names.len())
            .map(|j| {
                let lim = self.limits[j];
                let (q, dq) = (state.motor_state[j].q, state.motor_state[j].dq);
                let mut cmd = MotorCmd { q: t.q[j], dq: t.dq[j], kp: t.kp[j], kd: t.kd[j], tau_ff: t.tau_ff[j] };
                if cmd.kp == 0.0 {
                    // Without stiffness the position target does nothing: send the measured one, so
                    // every damping command looks the same whoever asked for it.
                    cmd.q = q;
                }
                let (lower, upper) = (lim.lower + self.config.position_margin, lim.upper - self.config.position_margin);
                if cmd.kp > 0.0 && (cmd.q < lower || cmd.q > upper) {
                    cmd.q = cmd.q.clamp(lower, upper);
                    self.counters.position_clamps += 1;
                }
                self.limit_rate(j, &mut cmd, q, since_last);
                if dq.abs() > lim.velocity * self.config.velocity_guard_factor {
                    self.counters.velocity_guard_trips += 1;
                    self.rate[j] = RateLimit::default();
                    return MotorCmd { q, dq: 0.0, kp: 0.0, kd: self.config.damping_kd.max(cmd.kd), tau_ff: 0.0 };
                }
                let tau = cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq) + cmd.tau_ff;
                if tau.abs() > lim.effort {
                    self.counters.torque_clamps += 1;
                    let wanted = tau.clamp(-lim.effort, lim.effort);
                    let rest = cmd.kd * (cmd.dq - dq) + cmd.tau_ff;
                    if cmd.kp > 1e-9 {
                        // Move q* so that the stiffness term supplies exactly what is left.
                        cmd.q = q + (wanted - rest) / cmd.kp;
                    } else {
                        cmd.tau_ff -= tau - wanted;
                    }
                }
                cmd
            })
            .collect()
    }

    /// Joint `j`'s targets under the rate limit: the position target moves from the one sent
    /// last tick (the measured position after a tick without stiffness) by at most what the
    /// bucket holds, and the velocity target is cut to the rate. The torque clamp acts after, on
    /// what is sent, and does not move the rate limit's reference.
    fn limit_rate(&mut self, j: usize, cmd: &mut MotorCmd, measured: f64, since_last: Nanos) {
        let rate = self.config.target_rate_factor * self.limits[j].velocity;
        let full = rate * self.config.rate_window as f64 * 1e-9;
        let r = &mut self.rate[j];
        if cmd.kp == 0.0 {
            *r = RateLimit::default();
            return;
        }
        let (reference, allowance) = match r.sent {
            Some(sent) => (sent, (r.allowance + rate * since_last as f64 * 1e-9).min(full)),
            None => (measured, full),
        };
        let wanted = cmd.q - reference;
        let moved = wanted.clamp(-allowance, allowance);
        let mut clamped = moved != wanted;
        cmd.q = reference + moved;
        *r = RateLimit { sent: Some(cmd.q), allowance: allowance - moved.abs() };
        if cmd.dq.abs() > rate {
            cmd.dq = cmd.dq.clamp(-rate, rate);
            clamped = true;
        }
        self.counters.rate_clamps += u64::from(clamped);
    }

    /// A robot state (the robot's motor order) in URDF joint order, as `/motor_bridge/lowstate` carries it.
    pub fn to_urdf_order(&self, robot: &LowState) -> LowState {
        let mut urdf = robot.clone();
        for (slot, &j) in self.slot_to_urdf.iter().enumerate() {
            urdf.motor_state[j] = robot.motor_state[slot].clone();
        }
        urdf
    }
}
