//! `abot command SKILL` and `abot estop`: what an operator types to drive the graph.

use abot_msgs::topics;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, BridgeStatus, LocomotionStatus, LowState};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::std_msgs::msg::Bool;
use abot_runtime::{qos, NodeFile, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{bail, Result};
use nalgebra::{Quaternion, UnitQuaternion};

/// How long a one-shot tool waits for the graph's readers to match its writer (discovery on
/// loopback takes tens of milliseconds; a busy host, more).
const DISCOVERY_TIMEOUT: Duration = Duration::from_secs(5);

/// Waits until the readers of the node that wrote `heard` (its participant: the arbiter that
/// answered on /behavior/state, say) have matched `publisher`: a volatile sample sent before would
/// be lost to them.
fn wait_matched<M: abot_msgs::RosMessage>(publisher: &Publisher<M>, heard: Option<ros2_client::Gid>) -> Result<()> {
    if !publisher.wait_for_readers(heard.map(rustdds::GUID::from), DISCOVERY_TIMEOUT) {
        bail!("the node's reader of {} did not match within {DISCOVERY_TIMEOUT:?}", publisher.topic());
    }
    Ok(())
}

fn shell(name: &str) -> Result<Shell> {
    // A command-line tool: only warnings and errors on the terminal unless asked for more.
    if std::env::var_os("ABOT_LOG").is_none() {
        std::env::set_var("ABOT_LOG", "warn");
    }
    let file = NodeFile::loopback(name);
    Ok(Shell::start(&NodeSetup::from_node_file(file)?)?)
}

/// Sends a skill (with its clip, or free text naming one) to the arbiter and reports its answer
/// from `/behavior/state`.
pub fn command(skill: &str, motion: Option<String>, text: Option<String>, timeout: Duration) -> Result<ExitCode> {
    let mut shell = shell("abot_command")?;
    let mut states = Subscription::<BehaviorState>::new(&mut shell.node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut publisher =
        Publisher::<BehaviorCommand>::new(&mut shell.node, topics::BEHAVIOR_COMMAND.name, qos::ros_default())?;
    let deadline = Instant::now() + timeout;
    // The arbiter's latched state tells us it is there; its count of applied commands tells us
    // when ours has been answered.
    let Some(mut before) = states.next_within(timeout) else {
        bail!("no behavior_arbiter answered on /behavior/state within {timeout:?}: is the graph running on this ROS_DOMAIN_ID?");
    };
    // The arbiter is there; wait until its readers have matched our writer.
    wait_matched(&publisher, states.last_writer())?;
    // `before` must be the newest state, not a replayed older sample: take the latest seen.
    for state in states.drain() {
        if state.commands_received.wrapping_sub(before.commands_received) < u32::MAX / 2 {
            before = state;
        }
    }
    publisher.publish(BehaviorCommand {
        skill: skill.into(),
        motion: motion.unwrap_or_default(),
        text: text.unwrap_or_default(),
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

/// Latches the e-stop (bridge and arbiter damp until `abot command estop_reset`): sent at once, and
/// confirmed by the bridge's status; without that confirmation the tool fails.
pub fn estop() -> Result<ExitCode> {
    let mut shell = shell("abot_estop")?;
    // Latched (transient local): every reader that matches while this writer lives gets it, so it
    // goes out before anything else, without waiting for discovery.
    let mut publisher = Publisher::<Bool>::new(&mut shell.node, topics::ESTOP.name, qos::latched())?;
    publisher.publish(Bool { data: true });
    let mut status =
        Subscription::<BridgeStatus>::new(&mut shell.node, topics::BRIDGE_STATUS.name, qos::ros_default())?;
    let deadline = Instant::now() + ESTOP_CONFIRM;
    while Instant::now() < deadline {
        let Some(bridge) = status.next_within(Duration::from_millis(100)) else { continue };
        if bridge.estop_latched {
            // A moment more for the arbiter's and any other late reader.
            std::thread::sleep(Duration::from_millis(300));
            println!("e-stop latched by motor_bridge: motors damped");
            return Ok(ExitCode::SUCCESS);
        }
    }
    bail!(
        "e-stop sent, but no motor_bridge confirmed it within {ESTOP_CONFIRM:?}: is the graph running on this \
         ROS_DOMAIN_ID?"
    )
}

/// How long `abot estop` waits for the bridge to report the e-stop latched.
const ESTOP_CONFIRM: Duration = Duration::from_secs(5);

/// Publishes `/cmd_vel` at 20 Hz for `seconds`, as a navigation stack would, then stops (the runner
/// brings the robot to a halt when /cmd_vel goes quiet). Reports what the robot did: the worst tilt
/// of its IMU (`/motor_bridge/lowstate`, as the robot itself measures it) and the arbiter's states meanwhile.
pub fn drive(vx: f64, vy: f64, yaw_rate: f64, seconds: f64) -> Result<ExitCode> {
    let mut shell = shell("abot_drive")?;
    let mut status =
        Subscription::<LocomotionStatus>::new(&mut shell.node, topics::LOCOMOTION_STATUS.name, qos::ros_default())?;
    let mut states = Subscription::<BehaviorState>::new(&mut shell.node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut lowstate = Subscription::<LowState>::new(&mut shell.node, topics::LOWSTATE.name, qos::sensor())?;
    let mut publisher = Publisher::<Twist>::new(&mut shell.node, topics::CMD_VEL.name, qos::ros_default())?;
    let Some(first) = status.next_within(Duration::from_secs(5)) else {
        bail!("no perceptive_locomotion on /locomotion/status: is a walking graph running on this ROS_DOMAIN_ID?");
    };
    if !first.active {
        eprintln!(
            "note: the locomotion runner is not active yet: from `stand` the arbiter hands over on /cmd_vel \
             (the graph's cmd_vel_skill); elsewhere stand the robot up first"
        );
    }
    // The runner walks on /cmd_vel: wait for its readers.
    wait_matched(&publisher, status.last_writer())?;
    let mut twist = Twist::default();
    (twist.linear.x, twist.linear.y, twist.angular.z) = (vx, vy, yaw_rate);
    let mut worst_tilt: f64 = 0.0;
    let mut visited: Vec<String> = Vec::new();
    let mut watch = |lowstate: &mut Subscription<LowState>, states: &mut Subscription<BehaviorState>| {
        for s in lowstate.drain() {
            let o = &s.imu_orientation;
            let tilt = abot_robot::tilt_deg(&UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)));
            worst_tilt = worst_tilt.max(tilt);
        }
        for s in states.drain() {
            if visited.last() != Some(&s.state) {
                visited.push(s.state);
            }
        }
    };
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < end {
        publisher.publish(twist.clone());
        watch(&mut lowstate, &mut states);
        std::thread::sleep(Duration::from_millis(50));
    }
    // The runner's state while it was driven; then its quiet timeout (0.5 s) and the stop follow
    // the last command: watch them too.
    let last = status.take_latest().unwrap_or(first);
    let settle = Instant::now() + Duration::from_secs(2);
    while Instant::now() < settle {
        watch(&mut lowstate, &mut states);
        std::thread::sleep(Duration::from_millis(20));
    }
    println!(
        "drove ({vx}, {vy}, {yaw_rate}) for {seconds} s; runner: {} `{}`, estimated velocity ({:.2}, {:.2}) m/s, {} /cmd_vel rejected, {} projected into the envelope",
        last.backend, last.gait, last.estimated_velocity.x, last.estimated_velocity.y, last.cmd_vel_rejected, last.cmd_vel_projected
    );
    println!("worst tilt {worst_tilt:.1} deg (IMU); arbiter states: {}", visited.join(" -> "));
    let fault = visited.iter().any(|s| s.starts_with("recovery") || s == "damp");
    Ok(if fault { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

/// Publishes a `/goal_pose` at (x, y) in `frame` (`base` or `odom`) and reports the arbiter's answer.
pub fn goal(x: f64, y: f64, frame: &str, timeout: Duration) -> Result<ExitCode> {
    let mut shell = shell("abot_goal")?;
    let mut states = Subscription::<BehaviorState>::new(&mut shell.node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut publisher = Publisher::<PoseStamped>::new(&mut shell.node, topics::GOAL_POSE.name, qos::ros_default())?;
    if states.next_within(timeout).is_none() {
        bail!("no behavior_arbiter answered on /behavior/state within {timeout:?}");
    }
    wait_matched(&publisher, states.last_writer())?;
    let mut pose = PoseStamped::default();
    pose.header.frame_id = frame.into();
    (pose.pose.position.x, pose.pose.position.y, pose.pose.orientation.w) = (x, y, 1.0);
    publisher.publish(pose);
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let Some(state) = states.next_within(Duration::from_millis(100)) else { continue };
        if state.last_command == "goal_pose" && (!state.last_command_accepted || state.reason == "goal reached") {
            let verdict = if state.last_command_accepted { "reached" } else { "rejected" };
            println!("goal ({x}, {y}) in `{frame}` {verdict}: {}", state.reason);
            return Ok(if state.last_command_accepted { ExitCode::SUCCESS } else { ExitCode::FAILURE });
        }
    }
    bail!("goal not reached within {timeout:?}")
}
