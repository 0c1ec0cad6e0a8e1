//! behavior_arbiter node: the I/O shell around `ArbiterCore`, ticking at the decision rate (report
//! §4.2: "the decision tick ... run[s] at 50 Hz"). On sim time each tick waits (bounded) for the
//! robot state of that instant, so lockstep runs are deterministic.

use abot_msgs::abot_msgs::msg::{
    BehaviorCommand, BehaviorState, BridgeStatus, HandTarget, JointTargets, LowState, MotionReference, TrackingStatus,
};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Bool;
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::time::{from_ros_time, Nanos};
use abot_msgs::topic::Topic;
use abot_msgs::topics;
use abot_runtime::cmd_vel::CmdVelSubscription;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::{Context, Result};
use behavior_arbiter::motions::MotionCatalog;
use behavior_arbiter::{ApproachConfig, ArbiterConfig, ArbiterCore, GraphSpec};

struct Arbiter {
    core: ArbiterCore,
    rate_hz: f64,
    newest_state: Nanos,
    lowstate: Subscription<LowState>,
    commands: Subscription<BehaviorCommand>,
    estop: Subscription<Bool>,
    cmd_vel: CmdVelSubscription,
    odometry: Subscription<Odometry>,
    goals: Subscription<PoseStamped>,
    /// Where goals in other frames are placed from (a nav stack's map → odom, the robot's own).
    tf: Subscription<TFMessage>,
    tf_static: Subscription<TFMessage>,
    tracker_status: Subscription<TrackingStatus>,
    /// Generated references to play by name (`ik_reference`, an outside text-to-motion model).
    references: Subscription<MotionReference>,
    /// The hand (hand_fusion's), for the handshake.
    hand: Subscription<HandTarget>,
    ik_requests: Publisher<HandTarget>,
    /// The bridge's report (a restarted or stalled arbiter resumes from it), the newest kept.
    bridge_status: Subscription<BridgeStatus>,
    bridge_report: Option<BridgeStatus>,
    /// No targets go out before the bridge's report has come, or until this (wall) instant.
    resume_deadline: Option<std::time::Instant>,
    /// One per runner the graph forwards: `/joint_targets/<runner>`.
    runners: Vec<(String, Subscription<JointTargets>)>,
    targets: Publisher<JointTargets>,
    state: Publisher<BehaviorState>,
    goal_velocity: Publisher<Twist>,
    motion_requests: Publisher<MotionReference>,
}

struct Config {
    core: ArbiterCore,
    rate_hz: f64,
    cmd_vel_stamped: bool,
    cmd_vel_frames: Vec<String>,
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

/// §3.3.2's approach law, parameters `approach_*`.
fn approach_config(p: &mut Parameters) -> Result<ApproachConfig> {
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

impl NodeMain for Arbiter {
    const NAME: &'static str = "behavior_arbiter";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let model = p.robot()?;
        let defaults = ArbiterConfig::default();
        let config = ArbiterConfig {
            state_stale_after: p.millis("state_stale_ms", 100.0, 1.0, 10_000.0)?.as_nanos() as Nanos,
            limit_margin: p.get_in_range("limit_margin", defaults.limit_margin, 0.0, 0.5)?,
            goal_skill: p.get("goal_skill", defaults.goal_skill.clone())?,
            approach: approach_config(p)?,
            frames: p.frames().clone(),
            handshake: p.get("handshake", defaults.handshake)?,
            brake_period_s: p.get_in_range("brake_period_s", defaults.brake_period_s, 0.2, 1.0)?,
        };
        // The state graph: inline in the launch config, or the path of a YAML file holding it.
        let graph = load_graph(p.require("graph")?)?;
        // The motion library's folder: `play` commands are checked against its index, and free
        // text is matched to its clips' annotations.
        let folder: String = p.get("motions", "motions".to_string())?;
        let index = abot_motions::library::read_index(std::path::Path::new(&folder))
            .with_context(|| format!("parameter `motions`: {folder}"))?;
        let text_threshold = p.get_in_range("text_threshold", 0.5, 0.01, 1.0)?;
        let motions = MotionCatalog::new(index.clips, text_threshold).map_err(anyhow::Error::msg)?;
        // `/cmd_vel` as geometry_msgs/TwistStamped instead of Twist (Nav2 on Jazzy can send either).
        let cmd_vel_stamped: bool = p.get("cmd_vel_stamped", false)?;
        let cmd_vel_frames = abot_runtime::cmd_vel::base_frames(p.frames(), &model);
        let rate_hz = model.profile().rates.decision_hz;
        let mut core = ArbiterCore::new(model, graph, config)?;
        core.set_motions(motions);
        Ok(Config { core, rate_hz, cmd_vel_stamped, cmd_vel_frames })
    }

    fn connect(c: Config, node: &mut DdsNode) -> Result<Self> {
        let mut runners = Vec::new();
        // A runner's new writer (a restarted runner) is followed once the old one has been silent
        // for longer than any state waits for it: the state has gone to its fault first.
        let handover = std::time::Duration::from_nanos(c.core.longest_stale() as u64) + RUNNER_HANDOVER_MARGIN;
        for runner in c.core.runners() {
            let topic =
                Topic::<JointTargets>::lookup(&format!("/joint_targets/{runner}")).map_err(anyhow::Error::msg)?;
            // One writer followed per runner: a second publisher on its topic is refused and reported.
            runners.push((runner, Subscription::on(node, topic, 10)?.pinned(handover)));
        }
        log::info!("state graph ready, starting in `{}`", c.core.state());
        // Topics a foreign ROS 2 tool may write accept every sensible QoS (their declaration).
        Ok(Arbiter {
            lowstate: Subscription::on(node, topics::LOWSTATE, 10)?,
            commands: Subscription::on(node, topics::BEHAVIOR_COMMAND, 10)?,
            estop: Subscription::on(node, topics::ESTOP, 10)?,
            cmd_vel: CmdVelSubscription::new(node, topics::CMD_VEL.name, c.cmd_vel_stamped, c.cmd_vel_frames)?,
            odometry: Subscription::on(node, topics::ODOM, 10)?,
            goals: Subscription::on(node, topics::GOAL_POSE, 10)?,
            tf: Subscription::on(node, topics::TF, 100)?,
            tf_static: Subscription::on(node, topics::TF_STATIC, 10)?,
            tracker_status: Subscription::on(node, topics::TRACKING_STATUS, 10)?,
            references: Subscription::on(node, topics::BEHAVIOR_REFERENCE, 10)?,
            hand: Subscription::on(node, topics::HAND_TARGET, 10)?,
            ik_requests: Publisher::on(node, topics::IK_REQUEST)?,
            bridge_status: Subscription::on(node, topics::BRIDGE_STATUS, 10)?,
            bridge_report: None,
            resume_deadline: None,
            runners,
            targets: Publisher::on(node, topics::ARBITER_COMMAND)?,
            state: Publisher::on(node, topics::BEHAVIOR_STATE)?,
            goal_velocity: Publisher::on(node, topics::BEHAVIOR_CMD_VEL)?,
            motion_requests: Publisher::on(node, topics::MOTION_REQUEST)?,
            core: c.core,
            rate_hz: c.rate_hz,
            newest_state: Nanos::MIN,
        })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        Schedule::Rate(self.rate_hz)
    }

    fn tick(&mut self, tick: &Tick) {
        let now = tick.now;
        self.take_inputs(now, tick.sync_wait);
        if let Some(report) = self.bridge_status.take_latest() {
            self.bridge_report = Some(report);
        }
        let let_go = self.bridge_report.as_ref().is_some_and(|report| self.core.bridge_let_go(report, now));
        if self.core.stalled(now) {
            log::warn!(
                "stalled (no tick for more than {} ms): asking the bridge what it did meanwhile",
                behavior_arbiter::STALL / 1_000_000
            );
            self.resume_deadline = None;
        } else if let_go {
            log::warn!("the bridge damped the motors meanwhile for want of our commands: resuming from its report");
            self.resume_deadline = None;
        }
        if !self.core.resumed() && !self.take_bridge_report(now) {
            return;
        }
        let core = &mut self.core;
        let before = core.state().to_string();
        let out = core.step(now);
        if let Some((skill, accepted, reason)) = &out.answer {
            if *accepted {
                log::info!("command `{skill}` accepted");
            } else if skill == "goal_pose" {
                // Counted and rate-limited like any refused input (a flood must not hide the log).
                self.goals.refuse(&format!("goal rejected: {reason}"));
            } else {
                self.commands.refuse(&format!("`{skill}` rejected: {reason}"));
            }
        }
        if core.state() != before {
            log::info!("{before} -> {}: {}", core.state(), core.behavior_state(now).reason);
        }
        if let Some(t) = out.targets {
            self.targets.publish(t);
        }
        if let Some(u) = out.goal_velocity {
            self.goal_velocity.publish(u);
        }
        if let Some(request) = out.ik_request {
            log::info!(
                "handshake: asking ik_reference for a reach to ({:.2}, {:.2}, {:.2})",
                request.position.x,
                request.position.y,
                request.position.z
            );
            self.ik_requests.publish(request);
        }
        if let Some(request) = out.motion_request {
            log::info!("asking the tracker for `{}`", request.name);
            self.motion_requests.publish(request);
        }
        if out.changed || tick.every(every_nth(self.rate_hz, &topics::BEHAVIOR_STATE)) {
            let mut state = self.core.behavior_state(now);
            state.inputs = vec![self.lowstate.stats(), self.commands.stats(), self.estop.stats(), self.cmd_vel.stats()];
            state.inputs.extend([self.odometry.stats(), self.goals.stats(), self.tracker_status.stats()]);
            state.inputs.extend([self.tf.stats(), self.tf_static.stats(), self.references.stats(), self.hand.stats()]);
            state.inputs.extend(self.runners.iter_mut().map(|(_, sub)| sub.stats()));
            self.state.publish(state);
        }
    }
}

impl Arbiter {
    /// Before the first targets: the bridge's report (a restarted arbiter must not damp a robot the
    /// bridge still holds, nor start passive over one it is damping). Waits at most
    /// `RESUME_WAIT`; returns whether the arbiter may go on.
    fn take_bridge_report(&mut self, now: Nanos) -> bool {
        let deadline = *self.resume_deadline.get_or_insert_with(|| std::time::Instant::now() + RESUME_WAIT);
        if let Some(status) = self.bridge_report.take().filter(|r| self.core.is_current(r)) {
            self.core.on_bridge_status(&status, now);
            if status.commands_received > 0 {
                log::warn!("the bridge reports `{}`: going on in `{}`", status.watchdog_reason, self.core.state());
            }
            return true;
        }
        if std::time::Instant::now() >= deadline {
            log::warn!(
                "no {} within {} ms: starting in `{}`",
                topics::BRIDGE_STATUS.name,
                RESUME_WAIT.as_millis(),
                self.core.state()
            );
            self.core.resume_without_bridge();
            return true;
        }
        false
    }

    /// Lockstep: decide on the state of this very instant, and on the active runner's output
    /// computed from it (bounded waits); otherwise on the newest state and the runners' frames in
    /// the order they came, one per tick.
    fn take_inputs(&mut self, now: Nanos, wait: std::time::Duration) {
        self.core.forward_in_order(wait.is_zero());
        let (core, newest_state) = (&mut self.core, &mut self.newest_state);
        self.lowstate.feed_until(
            now,
            wait,
            |s| from_ros_time(&s.header.stamp),
            |s| {
                *newest_state = (*newest_state).max(from_ros_time(&s.header.stamp));
                core.on_lowstate(s, now);
                Ok(())
            },
        );
        let in_use = core.runners_in_use();
        for (runner, sub) in &mut self.runners {
            let wait = if in_use.contains(runner) { wait } else { std::time::Duration::ZERO };
            sub.feed_until(
                *newest_state,
                wait,
                |t| from_ros_time(&t.input_stamp),
                |t| core.on_runner_targets(runner, t, now),
            );
        }
        for status in self.tracker_status.drain() {
            if status.done {
                core.on_runner_done("tracking", &status.motion);
            }
        }
        for odom in self.odometry.drain() {
            core.on_odometry(odom);
        }
        // Transforms before goals: a goal may come with the transform that places it.
        self.tf_static.for_each(|m| core.on_tf(&m, true));
        self.tf.for_each(|m| core.on_tf(&m, false));
        self.goals.for_each(|goal| {
            log::info!("goal ({:.2}, {:.2}) in `{}`", goal.pose.position.x, goal.pose.position.y, goal.header.frame_id);
            core.on_goal(goal)
        });
        self.hand.for_each(|target| core.on_hand_target(target, now));
        self.references.for_each(|reference| {
            let name = reference.name.clone();
            core.on_reference(reference).map_err(|e| format!("reference refused: {e}"))?;
            log::info!("reference `{name}` ready to play");
            Ok(())
        });
        self.estop.for_each(|stop| {
            core.on_estop(stop.data);
            Ok(())
        });
        self.cmd_vel.for_each(|twist| core.on_cmd_vel(&twist));
        self.commands.for_each(|command| {
            core.check_command(&command)?;
            core.on_command(command);
            Ok(())
        });
    }
}

/// How long a starting arbiter waits for the bridge's report (latched, so it comes as soon as
/// discovery has matched the two; 0.5 s was too short for that on a busy 2-core host:
/// `tests/chaos.rs` once started passive over a damping robot). The bridge damps meanwhile.
const RESUME_WAIT: std::time::Duration = std::time::Duration::from_millis(2000);

/// How much longer than the longest `runner_stale_ms` a runner's writer stays followed.
const RUNNER_HANDOVER_MARGIN: std::time::Duration = std::time::Duration::from_millis(100);

fn main() -> std::process::ExitCode {
    run_node::<Arbiter>()
}
