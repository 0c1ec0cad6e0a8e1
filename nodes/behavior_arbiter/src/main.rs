//! behavior_arbiter node: the I/O shell around `ArbiterCore`, ticking at 50 Hz (report §4.2:
//! "the decision tick ... run[s] at 50 Hz"). On sim time each tick waits (bounded) for the robot
//! state of that instant, so lockstep runs are deterministic.

use std::time::Duration;

use abot_msgs::abot_msgs::msg::{
    BehaviorCommand, BehaviorState, JointTargets, LowState, MotionReference, TrackingStatus,
};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Bool;
use abot_robot::RobotModel;
use abot_runtime::cmd_vel::CmdVelSubscription;
use abot_runtime::rate::RateLoop;
use abot_runtime::time::{from_ros_time, Nanos};
use abot_runtime::{qos, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{Context, Result};
use behavior_arbiter::{ApproachConfig, ArbiterConfig, ArbiterCore, GraphSpec};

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

/// §3.3.2's approach law, parameters `approach_*`.
fn approach_config(p: &mut abot_runtime::Parameters) -> Result<ApproachConfig> {
    let d = ApproachConfig::default();
    Ok(ApproachConfig {
        k_xy: p.get_in_range("approach_k_xy", d.k_xy, 0.01, 10.0)?,
        k_yaw: p.get_in_range("approach_k_yaw", d.k_yaw, 0.01, 10.0)?,
        standoff: p.get_in_range("approach_standoff", d.standoff, 0.0, 5.0)?,
        epsilon: p.get_in_range("approach_epsilon", d.epsilon, 0.001, 1.0)?,
        tolerance: p.get_in_range("approach_tolerance", d.tolerance, 0.01, 1.0)?,
        max_forward: p.get_in_range("approach_max_forward", d.max_forward, 0.01, 3.0)?,
        max_lateral: p.get_in_range("approach_max_lateral", d.max_lateral, 0.01, 3.0)?,
        max_yaw_rate: p.get_in_range("approach_max_yaw_rate", d.max_yaw_rate, 0.01, 5.0)?,
        min_speed: p.get_in_range("approach_min_speed", d.min_speed, 0.0, 1.0)?,
        max_distance: p.get_in_range("approach_max_distance", d.max_distance, 0.1, 1000.0)?,
    })
}

/// The clip names of the library's `index.yaml` (`clips[].name`).
fn motion_names(folder: &str) -> Result<Vec<String>> {
    let path = std::path::Path::new(folder).join("index.yaml");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("parameter `motions`: reading {}", path.display()))?;
    let index: serde_yaml::Value = serde_yaml::from_str(&text).with_context(|| path.display().to_string())?;
    let clips =
        index.get("clips").and_then(|c| c.as_sequence()).with_context(|| format!("{}: no `clips`", path.display()))?;
    clips
        .iter()
        .map(|c| c.get("name").and_then(|n| n.as_str()).map(str::to_string))
        .collect::<Option<Vec<_>>>()
        .with_context(|| format!("{}: a clip without a name", path.display()))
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
        goal_skill: p.get("goal_skill", defaults.goal_skill.clone())?,
        approach: approach_config(p)?,
        max_kp: p.get_in_range("max_kp", defaults.max_kp, 0.0, 1000.0)?,
        max_kd: p.get_in_range("max_kd", defaults.max_kd, 0.0, 100.0)?,
    };
    let rate_hz = p.get_in_range("rate_hz", 50.0, 1.0, 1000.0)?;
    let sync_timeout = Duration::from_secs_f64(p.get_in_range("sync_timeout_ms", 100.0, 1.0, 10_000.0)? / 1e3);
    // The state graph: inline in the launch config, or the path of a YAML file holding it.
    let graph_param: serde_yaml::Value = p.require("graph")?;
    // The motion library's folder: `play` commands are checked against its index.
    let motions: String = p.get("motions", "motions".to_string())?;
    // `/cmd_vel` as geometry_msgs/TwistStamped instead of Twist (Nav2 on Jazzy can send either).
    let cmd_vel_stamped: bool = p.get("cmd_vel_stamped", false)?;
    setup.params.clone().finish()?;
    let graph = load_graph(graph_param)?;
    let model = RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading {urdf}"))?;
    let core_runners = graph.runners();
    let mut core = ArbiterCore::new(model, graph, config)?;
    core.set_motions(motion_names(&motions)?);

    let mut shell = Shell::start(&setup)?;
    let node = &mut shell.node;
    // Topics a foreign ROS 2 tool may write accept every sensible QoS (Subscription::from_any).
    let mut lowstate = Subscription::<LowState>::new(node, "/lowstate", qos::ros_default())?;
    let mut commands = Subscription::<BehaviorCommand>::from_any(node, "/behavior/command", 10)?;
    let mut estop = Subscription::<Bool>::from_any(node, "/estop", 10)?;
    let mut cmd_vel = CmdVelSubscription::new(node, "/cmd_vel", cmd_vel_stamped)?;
    let mut targets = Publisher::<JointTargets>::new(node, "/arbiter/command", qos::command())?;
    let mut state_pub = Publisher::<BehaviorState>::new(node, "/behavior/state", qos::latched())?;
    let mut odometry = Subscription::<Odometry>::new(node, "/odom", qos::ros_default())?;
    let mut goals = Subscription::<PoseStamped>::from_any(node, "/goal_pose", 10)?;
    let mut goal_velocity = Publisher::<Twist>::new(node, "/behavior/cmd_vel", qos::ros_default())?;
    let mut motion_requests = Publisher::<MotionReference>::new(node, "/motion_tracker/request", qos::ros_default())?;
    let mut tracker_status = Subscription::<TrackingStatus>::new(node, "/motion_tracker/status", qos::ros_default())?;
    // One subscription per runner the graph forwards: /joint_targets/<runner>.
    let mut runners = Vec::new();
    for runner in core_runners {
        let topic = format!("/joint_targets/{runner}");
        runners.push((runner, Subscription::<JointTargets>::new(node, &topic, qos::command())?));
    }
    log::info!("state graph ready, starting in `{}`", core.state());

    let mut rate = RateLoop::new(shell.clock.clone(), rate_hz);
    let mut ticks: u64 = 0;
    let mut newest_state: Nanos = Nanos::MIN;
    while !shell.should_stop() {
        let Some(tick) = rate.wait() else { continue };
        let now = if shell.clock.is_sim() { tick.deadline } else { shell.clock.now().unwrap_or(tick.deadline) };
        // Lockstep: decide on the state of this very instant, and on the active runner's output
        // computed from it (bounded waits); otherwise on the newest of each.
        let wait = if shell.clock.is_sim() { sync_timeout } else { Duration::ZERO };
        lowstate.feed_until(
            now,
            wait,
            |s| from_ros_time(&s.header.stamp),
            |s| {
                newest_state = newest_state.max(from_ros_time(&s.header.stamp));
                core.on_lowstate(s, now)
            },
        );
        let in_use = core.runners_in_use();
        for (runner, sub) in &mut runners {
            let wait = if in_use.contains(runner) { wait } else { Duration::ZERO };
            let mut refused = Vec::new();
            sub.feed_until(
                newest_state,
                wait,
                |t| from_ros_time(&t.input_stamp),
                |t| {
                    if let Err(e) = core.on_runner_targets(runner, t, now) {
                        refused.push(e);
                    }
                },
            );
            for reason in refused {
                sub.refuse(&reason);
            }
        }
        for status in tracker_status.drain() {
            if status.done {
                core.on_runner_done("tracking", &status.motion);
            }
        }
        for odom in odometry.drain() {
            core.on_odometry(odom);
        }
        goals.for_each(|goal| {
            log::info!("goal ({:.2}, {:.2}) in `{}`", goal.pose.position.x, goal.pose.position.y, goal.header.frame_id);
            core.on_goal(goal)
        });
        estop.for_each(|stop| {
            core.on_estop(stop.data);
            Ok(())
        });
        cmd_vel.for_each(|twist| core.on_cmd_vel(&twist));
        for command in commands.drain() {
            core.on_command(command);
        }
        let before = core.state().to_string();
        let out = core.step(now);
        if let Some((skill, accepted, reason)) = &out.answer {
            if *accepted {
                log::info!("command `{skill}` accepted");
            } else {
                // Counted and rate-limited like any refused input (a flood must not hide the log).
                if skill == "goal_pose" {
                    goals.refuse(&format!("goal rejected: {reason}"));
                } else {
                    commands.refuse(&format!("`{skill}` rejected: {reason}"));
                }
            }
        }
        if core.state() != before {
            log::info!("{before} -> {}: {}", core.state(), core.behavior_state(now).reason);
        }
        if let Some(t) = out.targets {
            targets.publish(t);
        }
        if let Some(u) = out.goal_velocity {
            goal_velocity.publish(u);
        }
        if let Some(request) = out.motion_request {
            log::info!("asking the tracker for `{}`", request.name);
            motion_requests.publish(request);
        }
        if out.changed || ticks.is_multiple_of(5) {
            let mut state = core.behavior_state(now);
            state.inputs = vec![lowstate.stats(), commands.stats(), estop.stats(), cmd_vel.stats(), odometry.stats()];
            state.inputs.extend([goals.stats(), tracker_status.stats()]);
            state.inputs.extend(runners.iter_mut().map(|(_, sub)| sub.stats()));
            state_pub.publish(state);
        }
        ticks += 1;
    }
    Ok(())
}
