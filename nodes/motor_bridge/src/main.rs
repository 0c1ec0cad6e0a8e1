//! motor_bridge node: the I/O shell around `BridgeCore`.
//!
//! Wall clock: a loop at the robot's motor rate (its profile; report §4.2: 200 Hz) on absolute
//! deadlines that takes the newest arbiter command without ever blocking. Sim clock (lockstep):
//! one tick per `/tutu/lowstate` from the sim, answered with the `LowCmd` of the same `seq`; on
//! the ticks right after an arbiter tick (the decision period of the profile) it waits (bounded)
//! for the arbiter's command computed from that tick's state, so a lockstep run is deterministic.
//! There the robot-state watchdog never fires: the sim does not advance without the bridge's
//! answer, so its state cannot be late.
//!
//! Backends (`backend`): `tutu`, the robot's own `/tutu/lowstate` and `/tutu/lowcmd`; `go2`,
//! Unitree's low-level interface on `rt/lowstate` and `rt/lowcmd` (`motor_bridge::unitree_go`).

use std::time::Duration;

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BridgeStatus, JointTargets, LowCmd, LowState};
use abot_msgs::geometry_msgs::msg::{Quaternion, Transform, TransformStamped, Vector3};
use abot_msgs::sensor_msgs::msg::JointState;
use abot_msgs::std_msgs::msg::{Bool, Header, String as RosString};
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::time::{from_ros_time, to_ros_time, Nanos};
use abot_msgs::topics;
use abot_msgs::unitree_go::msg as go2;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::rate::{summarize, RateLoop};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::Result;
use motor_bridge::unitree_go::Go2Protocol;
use motor_bridge::{BridgeCore, TickOutput, Watchdog};

struct Io {
    robot: RobotLink,
    command: Subscription<JointTargets>,
    estop: Subscription<Bool>,
    behavior: Subscription<BehaviorCommand>,
    /// Other controllers already reported (each once).
    others_reported: Vec<String>,
    relay: Publisher<LowState>,
    joint_states: Publisher<JointState>,
    tf_static: Publisher<TFMessage>,
    description: Publisher<RosString>,
    status: Publisher<BridgeStatus>,
}

struct Bridge {
    core: BridgeCore,
    io: Io,
    publishing: Publishing,
    motor_hz: f64,
    /// The arbiter's decision period, ns (lockstep sync).
    decision_period: Nanos,
    /// Lockstep: the robot state this tick answers.
    pending: Option<LowState>,
    /// Wall clock: the newest robot state that arrived (and was relayed) between ticks.
    arrived: Option<LowState>,
    /// Lockstep: whether the arbiter answers (waiting for an absent arbiter would only slow the
    /// sim down).
    arbiter_present: bool,
    /// The robot's description (URDF) and fixed frames, published (latched) at the first tick.
    robot: Option<(String, Vec<abot_robot::FixedFrame>)>,
}

struct Config {
    core: BridgeCore,
    /// `None`: the robot's own topics; else Unitree's low-level interface.
    go2: Option<Go2Protocol>,
    motor_hz: f64,
    decision_period: Nanos,
    /// A second writer of commands or robot state is taken up only after the followed one has
    /// been silent this long: for commands, this long after the bridge damped (the damping time
    /// again); for robot state, the debounce.
    command_handover: Duration,
    state_handover: Duration,
    robot: (String, Vec<abot_robot::FixedFrame>),
}

impl NodeMain for Bridge {
    const NAME: &'static str = "motor_bridge";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let model = p.robot()?;
        let config = motor_bridge::params::config(p, &model)?;
        let backend: String = p.get("backend", "tutu".to_string())?;
        let go2 = match backend.as_str() {
            "tutu" => None,
            "go2" => {
                let profile = model.profile();
                let Some(go) = profile.unitree_go else {
                    anyhow::bail!("backend `go2` needs the robot profile's `unitree_go` section")
                };
                Some(Go2Protocol {
                    foot_names: profile.foot_order.clone(),
                    foot_force_n_per_count: go.foot_force_n_per_count,
                })
            }
            other => anyhow::bail!("parameter `backend`: unknown backend `{other}` (tutu, go2)"),
        };
        let rates = model.profile().rates;
        log::info!("backend `{backend}`");
        log::info!(
            "bridging {} joints at {} Hz, robot order {:?}",
            model.num_joints(),
            rates.motor_hz,
            model.motor_order()
        );
        let state_handover = Duration::from_secs_f64(config.lowstate_debounce_ticks as f64 / rates.motor_hz);
        let robot = (model.urdf().to_string(), abot_robot::tf::static_frames(&model, p.frames()));
        let command_handover = Duration::from_nanos(config.damp_after as u64);
        Ok(Config {
            core: BridgeCore::new(&model, config)?,
            go2,
            motor_hz: rates.motor_hz,
            decision_period: rates.decision_period_ns(),
            command_handover,
            state_handover,
            robot,
        })
    }

    fn connect(c: Config, node: &mut DdsNode) -> Result<Self> {
        // The robot's driver, operators' e-stop buttons and their tools: any sensible QoS (their
        // declarations). The e-stop latches here, in the node, not in DDS. Robot state and
        // commands follow one writer each: a second publisher is refused and reported, not obeyed.
        let io = Io {
            robot: RobotLink::connect(node, c.go2, c.state_handover)?,
            command: Subscription::on(node, topics::ARBITER_COMMAND, 10)?.pinned(c.command_handover),
            estop: Subscription::on(node, topics::ESTOP, 10)?,
            behavior: Subscription::on(node, topics::BEHAVIOR_COMMAND, 10)?,
            others_reported: Vec::new(),
            relay: Publisher::on(node, topics::LOWSTATE)?,
            joint_states: Publisher::on(node, topics::JOINT_STATES)?,
            tf_static: Publisher::on(node, topics::TF_STATIC)?,
            description: Publisher::on(node, topics::ROBOT_DESCRIPTION)?,
            status: Publisher::on(node, topics::BRIDGE_STATUS)?,
        };
        let (core, motor_hz, decision_period) = (c.core, c.motor_hz, c.decision_period);
        Ok(Bridge {
            core,
            io,
            publishing: Publishing::new(motor_hz),
            motor_hz,
            decision_period,
            pending: None,
            arrived: None,
            arbiter_present: false,
            robot: Some(c.robot),
        })
    }

    fn schedule(&self, sim_clock: bool) -> Schedule {
        if sim_clock {
            Schedule::Events
        } else {
            Schedule::Rate(self.motor_hz)
        }
    }

    /// Lockstep: the next robot state. The sim does not move on without our answer, so a state
    /// cannot be late: waiting longer only means the sim is starting or has stopped.
    fn next_event(&mut self, timeout: Duration) -> Option<Nanos> {
        let state = self.io.robot.next_within(timeout, StateTime::Robot)?;
        let now = from_ros_time(&state.header.stamp);
        self.pending = Some(state);
        Some(now)
    }

    fn tick(&mut self, tick: &Tick) {
        let now = tick.now;
        if let Some((urdf, frames)) = self.robot.take() {
            self.io.description.publish(RosString { data: urdf });
            self.io.tf_static.publish(static_transforms(&frames, now));
        }
        // The arbiter followed stays followed until this bridge has actually damped for lack of
        // its commands (the handover time runs from then, on any clock).
        if !matches!(self.publishing.last_watchdog, Watchdog::Damping | Watchdog::Passive) {
            self.io.command.keep_pinned();
        }
        let (core, io) = (&mut self.core, &mut self.io);
        let mut newest = take_inputs(core, io, now, &mut self.publishing.estop_sent);
        // Whether this tick relays the state it acts on (not yet relayed on arrival).
        let mut relay = true;
        let state = match self.pending.take() {
            Some(state) => {
                self.arbiter_present |= newest.is_some();
                self.wait_for_arbiter(now, &mut newest, tick.sync_wait);
                Some(state)
            }
            None => {
                // Every robot state reaches the controllers: the robot's clock is not this loop's,
                // so two may arrive within one tick. Those that came while the loop waited were
                // relayed then (`between_ticks`); of those that came since, the older ones are
                // relayed as they are, in order, and the newest is the one this tick acts on
                // (and relays).
                let mut states = self.io.robot.drain();
                let arrived = self.arrived.take();
                match states.pop() {
                    Some(latest) => {
                        for earlier in &states {
                            self.io.relay.publish(self.core.to_urdf_order(earlier));
                        }
                        Some(latest)
                    }
                    None => {
                        relay = arrived.is_none();
                        arrived
                    }
                }
            }
        };
        let out = self.core.tick(now, state.as_ref());
        self.publishing.publish(&self.core, &mut self.io, out, relay, now, tick.rate);
    }

    /// Wall clock: a robot state is relayed to the controllers as it arrives, not at the next
    /// tick, so that its age there is DDS's latency and not the phase between the robot's clock
    /// and this loop's; the tick acts on the newest.
    fn between_ticks(&mut self, budget: Duration) {
        let deadline = std::time::Instant::now() + budget;
        while let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) {
            let Some(state) = self.io.robot.next_within(left, StateTime::Arrival) else { return };
            self.io.relay.publish(self.core.to_urdf_order(&state));
            self.arrived = Some(state);
        }
    }

    fn stopped(&mut self, ticks: u64) {
        log::info!("stopped after {ticks} ticks ({} core ticks)", self.core.counters().ticks);
    }
}

impl Bridge {
    /// Lockstep: the arbiter ticks on multiples of its period from the state of that tick; the
    /// bridge applies that command from the following tick on, so it waits (bounded) for it.
    fn wait_for_arbiter(&mut self, now: Nanos, newest: &mut Option<Nanos>, timeout: Duration) {
        let arbiter_tick = now - (1e9 / self.motor_hz).round() as Nanos;
        if !self.arbiter_present || arbiter_tick < 0 || arbiter_tick % self.decision_period != 0 {
            return;
        }
        let deadline = std::time::Instant::now() + timeout;
        while newest.is_none_or(|stamp| stamp < arbiter_tick) {
            let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) else {
                log::warn!(
                    "no arbiter command for the state at {:.3} s: not waiting for it any more",
                    arbiter_tick as f64 / 1e9
                );
                self.arbiter_present = false;
                return;
            };
            if let Some(command) = self.io.command.next_within(left) {
                *newest = Some(from_ros_time(&command.input_stamp));
                let result = self.core.on_command(&command, now);
                self.io
                    .command
                    .verdict(result.map_err(|reason| format!("command from `{}`: {reason}", command.source)));
            }
        }
    }
}

/// Commands, e-stops and resets that arrived since the last tick.
fn take_inputs(core: &mut BridgeCore, io: &mut Io, now: Nanos, estop_sent: &mut Option<Nanos>) -> Option<Nanos> {
    let mut newest_input_stamp = None;
    for writer in io.robot.other_controllers() {
        let name = format!("{writer:?}");
        if !io.others_reported.contains(&name) {
            log::error!(
                "another controller is publishing {} (writer {name}): not driving the motors while it does",
                io.robot.command_topic()
            );
            io.others_reported.push(name.clone());
        }
        core.on_other_controller(&name, now);
    }
    io.command.for_each(|command| {
        newest_input_stamp = Some(from_ros_time(&command.input_stamp));
        core.on_command(&command, now).map_err(|reason| format!("command from `{}`: {reason}", command.source))
    });
    // Not `for_each`: the sample's source timestamp is read from the subscription.
    while let Some(estop) = io.estop.try_take() {
        if estop.data && !core.estop_latched() {
            log::warn!("e-stop: damping");
            // For the latency report: when its writer sent it (source timestamp), else now.
            *estop_sent = Some(io.estop.last_source_time().unwrap_or_else(wall_ns));
        }
        core.on_estop(estop.data);
    }
    for command in io.behavior.drain() {
        if command.skill == "estop_reset" && core.estop_latched() {
            log::info!("e-stop reset");
            core.on_estop_reset();
        }
    }
    newest_input_stamp
}

/// Unix time, ns (the clock DDS source timestamps use).
fn wall_ns() -> Nanos {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as Nanos)
}

struct Publishing {
    ticks: u64,
    last_watchdog: Watchdog,
    /// When the e-stop now latched was sent (Unix ns), until its damping command has gone out.
    estop_sent: Option<Nanos>,
    /// From the newest e-stop's sending to the first damping command sent, ms.
    estop_latency_ms: f64,
    /// Every how many ticks `/joint_states` and the status go out (their declared rates).
    joint_states_every: u64,
    status_every: u64,
}

impl Publishing {
    fn new(motor_hz: f64) -> Self {
        Publishing {
            ticks: 0,
            last_watchdog: Watchdog::Passive,
            estop_sent: None,
            estop_latency_ms: f64::NAN,
            joint_states_every: every_nth(motor_hz, &topics::JOINT_STATES),
            status_every: every_nth(motor_hz, &topics::BRIDGE_STATUS),
        }
    }

    /// Sends the tick's output; `relay`: whether the tick's robot state is still to be relayed.
    fn publish(
        &mut self,
        core: &BridgeCore,
        io: &mut Io,
        out: TickOutput,
        relay: bool,
        now: Nanos,
        stats: Option<&RateLoop>,
    ) {
        let damping = out.watchdog == Watchdog::Damping;
        if !out.silent {
            io.robot.publish(&out.lowcmd);
        }
        if let Some(sent) = self.estop_sent.filter(|_| damping) {
            self.estop_latency_ms = (wall_ns() - sent) as f64 / 1e6;
            self.estop_sent = None;
            log::warn!("e-stop: damping sent {:.2} ms after the e-stop was sent", self.estop_latency_ms);
        }
        let changed = out.watchdog != self.last_watchdog;
        if changed {
            log::info!("watchdog {:?} -> {:?}: {}", self.last_watchdog, out.watchdog, core.reason());
            self.last_watchdog = out.watchdog;
        }
        if let Some(state) = &out.lowstate_urdf {
            if relay {
                io.relay.publish(state.clone());
            }
            // /joint_states for visualizers, at its declared rate.
            if self.ticks.is_multiple_of(self.joint_states_every) {
                io.joint_states.publish(JointState {
                    header: Header { stamp: state.header.stamp.clone(), frame_id: String::new() },
                    name: core.joint_names().to_vec(),
                    position: state.motor_state.iter().map(|m| m.q).collect(),
                    velocity: state.motor_state.iter().map(|m| m.dq).collect(),
                    effort: state.motor_state.iter().map(|m| m.tau_est).collect(),
                });
            }
        }
        // Status at its declared rate, and on each watchdog change at once (a stalled arbiter
        // resumes from the report of what the bridge did meanwhile).
        if changed || self.ticks.is_multiple_of(self.status_every) {
            let mut message = status(core, out.watchdog, now, stats);
            message.estop_latency_ms = self.estop_latency_ms;
            message.inputs = vec![io.robot.stats(), io.command.stats(), io.estop.stats(), io.behavior.stats()];
            io.status.publish(message);
        }
        self.ticks += 1;
    }
}

/// The time a Go2 state is given (the Tutu's states carry their own stamp).
#[derive(Clone, Copy)]
enum StateTime {
    /// Its `tick` (ms): lockstep, where the sim is the clock.
    Robot,
    /// Its arrival: the wall clock, where `tick` is the robot's own clock, not ours.
    Arrival,
}

impl StateTime {
    /// The stamp of a Go2 state whose `tick` is `tick_ms`.
    fn stamp(self, tick_ms: u32) -> abot_msgs::builtin_interfaces::msg::Time {
        match self {
            StateTime::Robot => to_ros_time(tick_ms as Nanos * 1_000_000),
            StateTime::Arrival => to_ros_time(wall_ns()),
        }
    }
}

/// The robot's side of the bridge: its state in, its commands out, and its command topic as the
/// robot hears it (another controller's commands show there).
enum RobotLink {
    Tutu {
        state: Subscription<LowState>,
        command: Publisher<LowCmd>,
        heard: Subscription<LowCmd>,
    },
    Go2 {
        protocol: Go2Protocol,
        state: Subscription<go2::LowState>,
        command: Publisher<go2::LowCmd>,
        heard: Subscription<go2::LowCmd>,
    },
}

impl RobotLink {
    /// Robot state follows one writer (`handover`: how long it must be silent before another is
    /// taken up). The heard command topic is best effort, which matches writers of every
    /// reliability (another controller may use any profile) and never holds up this bridge's own
    /// reliable writer: a reliable reader here, in the writer's own participant, filled its window
    /// after 8192 commands.
    fn connect(node: &mut DdsNode, go2: Option<Go2Protocol>, handover: Duration) -> Result<Self> {
        let sensor = abot_runtime::qos::sensor;
        Ok(match go2 {
            None => RobotLink::Tutu {
                state: Subscription::on(node, topics::TUTU_LOWSTATE, 10)?.pinned(handover),
                command: Publisher::on(node, topics::TUTU_LOWCMD)?,
                heard: Subscription::new(node, topics::TUTU_LOWCMD.name, sensor())?,
            },
            Some(protocol) => RobotLink::Go2 {
                protocol,
                state: Subscription::on(node, topics::GO2_LOWSTATE, 10)?.pinned(handover),
                command: Publisher::on(node, topics::GO2_LOWCMD)?,
                heard: Subscription::new(node, topics::GO2_LOWCMD.name, sensor())?,
            },
        })
    }

    /// The next robot state within `timeout`; a Go2 state is stamped by `time`.
    fn next_within(&mut self, timeout: Duration, time: StateTime) -> Option<LowState> {
        match self {
            RobotLink::Tutu { state, .. } => {
                let s = state.next_within(timeout)?;
                state.accept();
                Some(s)
            }
            RobotLink::Go2 { protocol, state, .. } => {
                let deadline = std::time::Instant::now() + timeout;
                loop {
                    let raw = state.next_within(deadline.checked_duration_since(std::time::Instant::now())?)?;
                    if let Some(s) = admit(state, protocol.state(&raw, time.stamp(raw.tick))) {
                        return Some(s);
                    }
                }
            }
        }
    }

    /// The robot states that arrived since the last call, oldest first. A Go2 state is stamped
    /// on arrival (its `tick` is the robot's own clock, not ours).
    fn drain(&mut self) -> Vec<LowState> {
        match self {
            RobotLink::Tutu { state, .. } => {
                let states = state.drain();
                if !states.is_empty() {
                    state.accept();
                }
                states
            }
            RobotLink::Go2 { protocol, state, .. } => state
                .drain()
                .into_iter()
                .filter_map(|raw| admit(state, protocol.state(&raw, StateTime::Arrival.stamp(raw.tick))))
                .collect(),
        }
    }

    fn publish(&mut self, lowcmd: &LowCmd) {
        match self {
            RobotLink::Tutu { command, .. } => command.publish(lowcmd.clone()),
            RobotLink::Go2 { protocol, command, .. } => command.publish(protocol.command(lowcmd)),
        };
    }

    /// Writers other than this bridge heard on the robot's command topic since the last call.
    fn other_controllers(&mut self) -> Vec<abot_runtime::Gid> {
        fn others<M: abot_msgs::RosMessage>(
            heard: &mut Subscription<M>,
            ours: abot_runtime::Gid,
        ) -> Vec<abot_runtime::Gid> {
            std::iter::from_fn(|| heard.try_take().map(|_| heard.last_writer()))
                .flatten()
                .filter(|w| *w != ours)
                .collect()
        }
        match self {
            RobotLink::Tutu { command, heard, .. } => others(heard, command.gid()),
            RobotLink::Go2 { command, heard, .. } => others(heard, command.gid()),
        }
    }

    fn command_topic(&self) -> &'static str {
        match self {
            RobotLink::Tutu { .. } => topics::TUTU_LOWCMD.name,
            RobotLink::Go2 { .. } => topics::GO2_LOWCMD.name,
        }
    }

    fn stats(&mut self) -> abot_msgs::abot_msgs::msg::InputStats {
        match self {
            RobotLink::Tutu { state, .. } => state.stats(),
            RobotLink::Go2 { state, .. } => state.stats(),
        }
    }
}

/// The verdict on a converted robot state: followed when good, refused (counted, logged) when not.
fn admit<M: abot_msgs::RosMessage>(from: &mut Subscription<M>, state: Result<LowState, String>) -> Option<LowState> {
    from.verdict(state.as_ref().map(|_| ()).map_err(|reason| format!("robot state refused: {reason}")));
    state.ok()
}

/// `/tf_static`: the robot's fixed frames, one message (as tf2's static broadcaster sends them).
fn static_transforms(frames: &[abot_robot::FixedFrame], now: Nanos) -> TFMessage {
    let transforms = frames
        .iter()
        .map(|f| {
            let (t, q) = (f.pose.translation.vector, f.pose.rotation.quaternion());
            TransformStamped {
                header: Header { stamp: to_ros_time(now), frame_id: f.parent.clone() },
                child_frame_id: f.child.clone(),
                transform: Transform {
                    translation: Vector3 { x: t.x, y: t.y, z: t.z },
                    rotation: Quaternion { x: q.i, y: q.j, z: q.k, w: q.w },
                },
            }
        })
        .collect();
    TFMessage { transforms }
}

fn status(core: &BridgeCore, watchdog: Watchdog, now: Nanos, rate: Option<&RateLoop>) -> BridgeStatus {
    let c = core.counters();
    let (period, jitter, overruns) = match rate {
        Some(r) => (r.stats.periods(), r.stats.jitter(r.period()), r.overruns()),
        None => (summarize(std::iter::empty()), summarize(std::iter::empty()), 0),
    };
    BridgeStatus {
        header: Header { stamp: to_ros_time(now), frame_id: String::new() },
        watchdog: watchdog.code(),
        watchdog_reason: core.reason().to_string(),
        estop_latched: core.estop_latched(),
        ticks: c.ticks,
        overruns,
        period_mean_ms: period.mean / 1e6,
        jitter_p50_us: jitter.p50 as f64 / 1e3,
        jitter_p99_us: jitter.p99 as f64 / 1e3,
        jitter_max_us: jitter.max as f64 / 1e3,
        commands_received: c.commands_received,
        commands_rejected: c.commands_rejected,
        position_clamps: c.position_clamps,
        torque_clamps: c.torque_clamps,
        velocity_guard_trips: c.velocity_guard_trips,
        rate_clamps: c.rate_clamps,
        lowstate_misses: c.lowstate_misses,
        ..Default::default()
    }
}

fn main() -> std::process::ExitCode {
    run_node::<Bridge>()
}
