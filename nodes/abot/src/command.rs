//! `abot command SKILL` and `abot estop`: what an operator types to drive the graph.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, BridgeStatus};
use abot_msgs::std_msgs::msg::Bool;
use abot_runtime::{qos, NodeFile, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{bail, Result};

/// Discovery of a new participant's writer by the graph's readers on loopback takes well under
/// this (RustDDS announces every 100 ms or so).
const DISCOVERY_MARGIN: Duration = Duration::from_millis(300);

fn shell(name: &str) -> Result<Shell> {
    // A command-line tool: only warnings and errors on the terminal unless asked for more.
    if std::env::var_os("ABOT_LOG").is_none() {
        std::env::set_var("ABOT_LOG", "warn");
    }
    let file = NodeFile::loopback(name);
    Ok(Shell::start(&NodeSetup::from_node_file(file)?)?)
}

/// Sends a skill to the arbiter and reports its answer from `/behavior/state`.
pub fn command(skill: &str, motion: Option<String>, timeout: Duration) -> Result<ExitCode> {
    let mut shell = shell("abot_command")?;
    let mut states = Subscription::<BehaviorState>::new(&mut shell.node, "/behavior/state", qos::latched())?;
    let mut publisher = Publisher::<BehaviorCommand>::new(&mut shell.node, "/behavior/command", qos::ros_default())?;
    let deadline = Instant::now() + timeout;
    // The arbiter's latched state tells us it is there; its count of applied commands tells us
    // when ours has been answered.
    let Some(mut before) = states.next_within(timeout) else {
        bail!("no behavior_arbiter answered on /behavior/state within {timeout:?}: is the graph running on this ROS_DOMAIN_ID?");
    };
    // The arbiter has been discovered; give its reader the same time to discover our writer (the
    // command topic is volatile, so a sample sent before matching would be lost).
    std::thread::sleep(DISCOVERY_MARGIN);
    // `before` must be the newest state, not a replayed older sample: take the latest seen.
    for state in states.drain() {
        if state.commands_received.wrapping_sub(before.commands_received) < u32::MAX / 2 {
            before = state;
        }
    }
    publisher.publish(BehaviorCommand {
        skill: skill.into(),
        motion: motion.unwrap_or_default(),
        ..Default::default()
    });
    while Instant::now() < deadline {
        let Some(state) = states.next_within(Duration::from_millis(100)) else { continue };
        let applied_since = state.commands_received.wrapping_sub(before.commands_received);
        if applied_since > 0 && applied_since < u32::MAX / 2 && state.last_command == skill {
            if state.last_command_accepted {
                println!("`{skill}` accepted: state `{}` ({})", state.state, state.reason);
                return Ok(ExitCode::SUCCESS);
            }
            println!("`{skill}` rejected: {}", state.reason);
            return Ok(ExitCode::FAILURE);
        }
    }
    bail!("no answer to `{skill}` within {timeout:?}")
}

/// Latches the e-stop (bridge and arbiter damp until `abot command estop_reset`).
pub fn estop() -> Result<ExitCode> {
    let mut shell = shell("abot_estop")?;
    let mut publisher = Publisher::<Bool>::new(&mut shell.node, "/estop", qos::latched())?;
    // The bridge's latched status shows the graph is there; /estop is latched (transient local),
    // so a subscriber that matches after the write still receives it while we linger.
    let mut status = Subscription::<BridgeStatus>::new(&mut shell.node, "/motor_bridge/status", qos::ros_default())?;
    if status.next_within(Duration::from_secs(5)).is_none() {
        bail!("no motor_bridge on /motor_bridge/status: is the graph running on this ROS_DOMAIN_ID?");
    }
    std::thread::sleep(DISCOVERY_MARGIN);
    publisher.publish(Bool { data: true });
    // Stay a moment so late joiners and retransmits get it.
    std::thread::sleep(Duration::from_millis(500));
    println!("e-stop sent");
    Ok(ExitCode::SUCCESS)
}
