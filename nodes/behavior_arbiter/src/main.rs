//! behavior_arbiter node: the I/O shell around `ArbiterCore`, ticking at 50 Hz (report §4.2:
//! "the decision tick ... run[s] at 50 Hz"). On sim time each tick waits (bounded) for the robot
//! state of that instant, so lockstep runs are deterministic.

use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, JointTargets, LowState};
use abot_msgs::std_msgs::msg::Bool;
use abot_robot::RobotModel;
use abot_runtime::rate::RateLoop;
use abot_runtime::time::{from_ros_time, Nanos};
use abot_runtime::{qos, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{Context, Result};
use behavior_arbiter::{ArbiterConfig, ArbiterCore, GraphSpec};

/// Feeds every waiting robot state to the core (waiting up to `timeout` for the first), keeping the
/// newest stamp.
fn take_states(
    sub: &mut Subscription<LowState>,
    core: &mut ArbiterCore,
    newest: &mut Nanos,
    now: Nanos,
    timeout: Duration,
) {
    let first = if timeout.is_zero() { sub.try_take() } else { sub.next_within(timeout) };
    for s in first.into_iter().chain(sub.drain()) {
        *newest = from_ros_time(&s.header.stamp);
        core.on_lowstate(s, now);
    }
}

fn load_graph(param: serde_yaml::Value) -> Result<GraphSpec> {
    let (value, origin) = match param {
        serde_yaml::Value::String(path) => {
            let text = std::fs::read_to_string(&path).with_context(|| format!("parameter `graph`: reading {path}"))?;
            (serde_yaml::from_str(&text).with_context(|| format!("parameter `graph`: {path}"))?, path)
        }
        inline => (inline, "the launch config".to_string()),
    };
    serde_yaml::from_value(value).with_context(|| format!("parameter `graph` ({origin})"))
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("behavior_arbiter: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let mut setup = NodeSetup::from_args("behavior_arbiter")?;
    let p = &mut setup.params;
    let urdf: String = p.get("urdf", "urdf/tutu.urdf".to_string())?;
    let defaults = ArbiterConfig::default();
    let config = ArbiterConfig {
        posture_kp: p.get_in_range("posture_kp", defaults.posture_kp, 0.0, 200.0)?,
        posture_kd: p.get_in_range("posture_kd", defaults.posture_kd, 0.0, 20.0)?,
        damping_kd: p.get_in_range("damping_kd", defaults.damping_kd, 0.0, 20.0)?,
        state_stale_after: (p.get_in_range("state_stale_ms", 100.0, 1.0, 10_000.0)? * 1e6) as Nanos,
        limit_margin: p.get_in_range("limit_margin", defaults.limit_margin, 0.0, 0.5)?,
    };
    let rate_hz = p.get_in_range("rate_hz", 50.0, 1.0, 1000.0)?;
    let sync_timeout = Duration::from_secs_f64(p.get_in_range("sync_timeout_ms", 100.0, 1.0, 10_000.0)? / 1e3);
    // The state graph: inline in the launch config, or the path of a YAML file holding it.
    let graph_param: serde_yaml::Value = p.require("graph")?;
    setup.params.clone().finish()?;
    let graph = load_graph(graph_param)?;
    let model = RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading {urdf}"))?;
    let mut core = ArbiterCore::new(model, graph, config)?;

    let mut shell = Shell::start(&setup)?;
    let node = &mut shell.node;
    let mut lowstate = Subscription::<LowState>::new(node, "/lowstate", qos::ros_default())?;
    let mut commands = Subscription::<BehaviorCommand>::new(node, "/behavior/command", qos::ros_default())?;
    let mut estop = Subscription::<Bool>::new(node, "/estop", qos::latched())?;
    let mut targets = Publisher::<JointTargets>::new(node, "/arbiter/command", qos::command())?;
    let mut state_pub = Publisher::<BehaviorState>::new(node, "/behavior/state", qos::latched())?;
    log::info!("state graph ready, starting in `{}`", core.state());

    let mut rate = RateLoop::new(shell.clock.clone(), rate_hz);
    let mut ticks: u64 = 0;
    let mut newest_state: Nanos = Nanos::MIN;
    while !shell.should_stop() {
        let Some(tick) = rate.wait() else { continue };
        let now = if shell.clock.is_sim() { tick.deadline } else { shell.clock.now().unwrap_or(tick.deadline) };
        take_states(&mut lowstate, &mut core, &mut newest_state, now, Duration::ZERO);
        if shell.clock.is_sim() {
            // Lockstep: decide on the state of this very instant.
            let deadline = Instant::now() + sync_timeout;
            while newest_state < now {
                let Some(left) = deadline.checked_duration_since(Instant::now()) else { break };
                take_states(&mut lowstate, &mut core, &mut newest_state, now, left);
            }
        }
        for stop in estop.drain() {
            core.on_estop(stop.data);
        }
        for command in commands.drain() {
            log::info!("command `{}`", command.skill);
            core.on_command(command);
        }
        let before = core.state().to_string();
        let out = core.step(now);
        if let Some((skill, accepted, reason)) = &out.answer {
            if !accepted {
                log::warn!("rejected `{skill}`: {reason}");
            }
        }
        if core.state() != before {
            log::info!("{before} -> {}: {}", core.state(), core.behavior_state(now).reason);
        }
        if let Some(t) = out.targets {
            targets.publish(t);
        }
        if out.changed || ticks.is_multiple_of(5) {
            state_pub.publish(core.behavior_state(now));
        }
        ticks += 1;
    }
    Ok(())
}
