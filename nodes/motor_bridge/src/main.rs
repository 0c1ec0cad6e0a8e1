//! motor_bridge node: the I/O shell around `BridgeCore`.
//!
//! Wall clock: a 200 Hz loop on absolute deadlines (report §4.2) that takes the newest arbiter
//! command without ever blocking. Sim clock (lockstep): one tick per `/tutu/lowstate` from the sim,
//! answered with the `LowCmd` of the same `seq`; on the ticks right after an arbiter tick it waits
//! (bounded) for the arbiter's command computed from that tick's state, so a lockstep run is
//! deterministic. There the robot-state watchdog never fires: the sim does not advance without the
//! bridge's answer, so its state cannot be late.

use std::time::Duration;

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BridgeStatus, JointTargets, LowCmd, LowState};
use abot_msgs::sensor_msgs::msg::JointState;
use abot_msgs::std_msgs::msg::{Bool, Header};
use abot_robot::RobotModel;
use abot_runtime::rate::{summarize, RateLoop};
use abot_runtime::time::{from_ros_time, to_ros_time, Nanos};
use abot_runtime::{qos, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{Context, Result};
use motor_bridge::{BridgeConfig, BridgeCore, TickOutput, Watchdog};

const UNITREE_ORDER: [&str; 4] = ["FR", "FL", "RR", "RL"];

struct Io {
    lowstate: Subscription<LowState>,
    command: Subscription<JointTargets>,
    estop: Subscription<Bool>,
    behavior: Subscription<BehaviorCommand>,
    lowcmd: Publisher<LowCmd>,
    relay: Publisher<LowState>,
    joint_states: Publisher<JointState>,
    status: Publisher<BridgeStatus>,
}

struct Settings {
    rate_hz: f64,
    sync_period: Nanos,
    sync_timeout: Duration,
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            log::error!("{e:#}");
            eprintln!("motor_bridge: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let mut setup = NodeSetup::from_args("motor_bridge")?;
    let p = &mut setup.params;
    let default_order: Vec<String> =
        UNITREE_ORDER.iter().flat_map(|leg| ["hip", "thigh", "calf"].map(|j| format!("{leg}_{j}_joint"))).collect();
    let urdf: String = p.get("urdf", "urdf/tutu.urdf".to_string())?;
    let mut config = BridgeConfig::with_joint_order(p.get("robot_joint_order", default_order)?);
    config.position_margin = p.get_in_range("position_margin", config.position_margin, 0.0, 0.5)?;
    config.velocity_guard_factor = p.get_in_range("velocity_guard_factor", config.velocity_guard_factor, 0.1, 2.0)?;
    config.damping_kd = p.get_in_range("damping_kd", config.damping_kd, 0.0, 20.0)?;
    config.max_kp = p.get_in_range("max_kp", config.max_kp, 0.0, 1000.0)?;
    config.max_kd = p.get_in_range("max_kd", config.max_kd, 0.0, 100.0)?;
    config.hold_after = (p.get_in_range("hold_after_ms", 50.0, 1.0, 1000.0)? * 1e6) as Nanos;
    config.damp_after = (p.get_in_range("damp_after_ms", 200.0, 1.0, 5000.0)? * 1e6) as Nanos;
    config.lowstate_debounce_ticks = p.get_in_range("lowstate_debounce_ticks", 10.0, 1.0, 1000.0)? as u32;
    let settings = Settings {
        rate_hz: p.get_in_range("rate_hz", 200.0, 1.0, 2000.0)?,
        sync_period: (p.get_in_range("sync_period_ms", 20.0, 0.0, 1000.0)? * 1e6) as Nanos,
        sync_timeout: Duration::from_secs_f64(p.get_in_range("sync_timeout_ms", 100.0, 1.0, 10_000.0)? / 1e3),
    };
    setup.params.clone().finish()?;
    let model = RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading {urdf}"))?;
    let mut core = BridgeCore::new(&model, config)?;

    let mut shell = Shell::start(&setup)?;
    let node = &mut shell.node;
    let mut io = Io {
        // The robot's driver, operators' e-stop buttons and their tools: any sensible QoS
        // (Subscription::from_any). The e-stop latches here, in the node, not in DDS.
        lowstate: Subscription::from_any(node, "/tutu/lowstate", 10)?,
        command: Subscription::new(node, "/arbiter/command", qos::command())?,
        estop: Subscription::from_any(node, "/estop", 10)?,
        behavior: Subscription::from_any(node, "/behavior/command", 10)?,
        lowcmd: Publisher::new(node, "/tutu/lowcmd", qos::ros_default())?,
        relay: Publisher::new(node, "/lowstate", qos::ros_default())?,
        joint_states: Publisher::new(node, "/joint_states", qos::ros_default())?,
        status: Publisher::new(node, "/motor_bridge/status", qos::ros_default())?,
    };
    log::info!("bridging {} joints at {} Hz, robot order {:?}", model.num_joints(), settings.rate_hz, UNITREE_ORDER);
    if shell.clock.is_sim() {
        run_lockstep(&shell, &mut core, &mut io, &settings)
    } else {
        run_wall(&shell, &mut core, &mut io, &settings)
    }
}

/// Commands, e-stops and resets that arrived since the last tick.
fn take_inputs(core: &mut BridgeCore, io: &mut Io, now: Nanos, estop_sent: &mut Option<Nanos>) -> Option<Nanos> {
    let mut newest_input_stamp = None;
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
}

impl Publishing {
    fn new() -> Self {
        Publishing { ticks: 0, last_watchdog: Watchdog::Passive, estop_sent: None, estop_latency_ms: f64::NAN }
    }

    fn publish(&mut self, core: &BridgeCore, io: &mut Io, out: TickOutput, now: Nanos, stats: Option<&RateLoop>) {
        let damping = out.watchdog == Watchdog::Damping;
        io.lowcmd.publish(out.lowcmd);
        if let Some(sent) = self.estop_sent.filter(|_| damping) {
            self.estop_latency_ms = (wall_ns() - sent) as f64 / 1e6;
            self.estop_sent = None;
            log::warn!("e-stop: damping sent {:.2} ms after the e-stop was sent", self.estop_latency_ms);
        }
        if out.watchdog != self.last_watchdog {
            log::info!("watchdog {:?} -> {:?}: {}", self.last_watchdog, out.watchdog, core.reason());
            self.last_watchdog = out.watchdog;
        }
        if let Some(state) = &out.lowstate_urdf {
            io.relay.publish(state.clone());
            // /joint_states at 50 Hz for visualizers.
            if self.ticks.is_multiple_of(4) {
                io.joint_states.publish(JointState {
                    header: Header { stamp: state.header.stamp.clone(), frame_id: String::new() },
                    name: core.joint_names().to_vec(),
                    position: state.motor_state.iter().map(|m| m.q).collect(),
                    velocity: state.motor_state.iter().map(|m| m.dq).collect(),
                    effort: state.motor_state.iter().map(|m| m.tau_est).collect(),
                });
            }
        }
        // Status at 10 Hz.
        if self.ticks.is_multiple_of(20) {
            let mut message = status(core, out.watchdog, now, stats);
            message.estop_latency_ms = self.estop_latency_ms;
            message.inputs = vec![io.lowstate.stats(), io.command.stats(), io.estop.stats(), io.behavior.stats()];
            io.status.publish(message);
        }
        self.ticks += 1;
    }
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
        lowstate_misses: c.lowstate_misses,
        ..Default::default()
    }
}

fn run_wall(shell: &Shell, core: &mut BridgeCore, io: &mut Io, settings: &Settings) -> Result<()> {
    let mut rate = RateLoop::new(shell.clock.clone(), settings.rate_hz);
    let mut publishing = Publishing::new();
    while !shell.should_stop() {
        let Some(_tick) = rate.wait() else { continue };
        let now = shell.clock.now().unwrap_or(0);
        take_inputs(core, io, now, &mut publishing.estop_sent);
        let state = io.lowstate.take_latest();
        let out = core.tick(now, state.as_ref());
        publishing.publish(core, io, out, now, Some(&rate));
    }
    log::info!("stopped after {} ticks, {} overruns", core.counters().ticks, rate.overruns());
    Ok(())
}

fn run_lockstep(shell: &Shell, core: &mut BridgeCore, io: &mut Io, settings: &Settings) -> Result<()> {
    let mut publishing = Publishing::new();
    let tick_period = (1e9 / settings.rate_hz).round() as Nanos;
    // Whether the arbiter answers: waiting for an absent arbiter would only slow the sim down.
    let mut arbiter_present = false;
    while !shell.should_stop() {
        // In lockstep the sim does not move on without our answer, so a state cannot be late:
        // waiting longer only means the sim is starting or has stopped.
        let Some(state) = io.lowstate.next_within(Duration::from_millis(50)) else { continue };
        let now = from_ros_time(&state.header.stamp);
        let mut newest = take_inputs(core, io, now, &mut publishing.estop_sent);
        arbiter_present |= newest.is_some();
        // The arbiter ticks on multiples of its period from the state of that tick; the bridge
        // applies that command from the following tick on.
        let arbiter_tick = now - tick_period;
        if arbiter_present && settings.sync_period > 0 && arbiter_tick >= 0 && arbiter_tick % settings.sync_period == 0
        {
            let deadline = std::time::Instant::now() + settings.sync_timeout;
            while newest.is_none_or(|stamp| stamp < arbiter_tick) {
                let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) else {
                    log::warn!(
                        "no arbiter command for the state at {:.3} s: not waiting for it any more",
                        arbiter_tick as f64 / 1e9
                    );
                    arbiter_present = false;
                    break;
                };
                if let Some(command) = io.command.next_within(left) {
                    newest = Some(from_ros_time(&command.input_stamp));
                    if let Err(reason) = core.on_command(&command, now) {
                        io.command.refuse(&format!("command from `{}`: {reason}", command.source));
                    }
                }
            }
        }
        let out = core.tick(now, Some(&state));
        publishing.publish(core, io, out, now, None);
    }
    log::info!("stopped after {} ticks", core.counters().ticks);
    Ok(())
}
