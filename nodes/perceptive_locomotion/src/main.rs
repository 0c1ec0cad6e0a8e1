//! perceptive_locomotion node: the I/O shell around `LocomotionCore`, ticking at the decision rate
//! (§4.2: 50 Hz). The estimator sees every `/motor_bridge/lowstate`; on sim time each tick waits (bounded) for
//! the robot state of that instant, so lockstep runs are deterministic.

use abot_msgs::abot_msgs::msg::{BehaviorState, HeightMap, JointTargets, LocomotionStatus, LowState};
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::time::from_ros_time;
use abot_msgs::topics;
use abot_runtime::cmd_vel::CmdVelSubscription;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::Result;
use perceptive_locomotion::LocomotionCore;

struct Locomotion {
    core: LocomotionCore,
    rate_hz: f64,
    lowstate: Subscription<LowState>,
    cmd_vel: CmdVelSubscription,
    goal_vel: Subscription<Twist>,
    behavior: Subscription<BehaviorState>,
    height_map: Subscription<HeightMap>,
    targets: Publisher<JointTargets>,
    odom: Publisher<Odometry>,
    tf: Publisher<TFMessage>,
    status: Publisher<LocomotionStatus>,
}

/// The core, and how `/cmd_vel` arrives.
struct Config {
    core: LocomotionCore,
    rate_hz: f64,
    cmd_vel_stamped: bool,
    cmd_vel_frames: Vec<String>,
}

impl NodeMain for Locomotion {
    const NAME: &'static str = "perceptive_locomotion";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let (core, rate_hz) = perceptive_locomotion::params::core(p)?;
        // `/cmd_vel` as geometry_msgs/TwistStamped instead of Twist (Nav2 on Jazzy can send either).
        let cmd_vel_stamped: bool = p.get("cmd_vel_stamped", false)?;
        let cmd_vel_frames = abot_runtime::cmd_vel::base_frames(p.frames(), core.model());
        Ok(Config { core, rate_hz, cmd_vel_stamped, cmd_vel_frames })
    }

    fn connect(c: Config, node: &mut DdsNode) -> Result<Self> {
        Ok(Locomotion {
            lowstate: Subscription::on(node, topics::LOWSTATE, 10)?,
            // Written by nav stacks, teleop and `ros2 topic pub`: any sensible QoS.
            cmd_vel: CmdVelSubscription::new(node, topics::CMD_VEL.name, c.cmd_vel_stamped, c.cmd_vel_frames)?,
            goal_vel: Subscription::on(node, topics::BEHAVIOR_CMD_VEL, 10)?,
            behavior: Subscription::on(node, topics::BEHAVIOR_STATE, 10)?,
            height_map: Subscription::on(node, topics::HEIGHT_MAP, 2)?,
            targets: Publisher::on(node, topics::JOINT_TARGETS_LOCOMOTION)?,
            odom: Publisher::on(node, topics::ODOM)?,
            tf: Publisher::on(node, topics::TF)?,
            status: Publisher::on(node, topics::LOCOMOTION_STATUS)?,
            core: c.core,
            rate_hz: c.rate_hz,
        })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        Schedule::Rate(self.rate_hz)
    }

    fn tick(&mut self, tick: &Tick) {
        let (now, core) = (tick.now, &mut self.core);
        // Lockstep: act on the state of this very instant (bounded wait); otherwise on the newest.
        self.lowstate.feed_until(
            now,
            tick.sync_wait,
            |s| from_ros_time(&s.header.stamp),
            |s| {
                core.on_lowstate(s, now);
                Ok(())
            },
        );
        self.behavior.drain().iter().for_each(|state| core.on_behavior_state(state));
        self.cmd_vel.for_each(|twist| core.on_cmd_vel(&twist, now));
        self.goal_vel.for_each(|twist| core.on_goal_velocity(&twist, now));
        self.height_map.for_each(|map| core.on_height_map(map));
        if let Some(out) = core.step(now) {
            self.targets.publish(out.targets);
            self.odom.publish(out.odometry);
            self.tf.publish(out.transform);
        }
        if tick.every(every_nth(self.rate_hz, &topics::LOCOMOTION_STATUS)) {
            let mut out = core.status(now);
            out.inputs = vec![
                self.lowstate.stats(),
                self.cmd_vel.stats(),
                self.goal_vel.stats(),
                self.behavior.stats(),
                self.height_map.stats(),
            ];
            self.status.publish(out);
        }
    }
}

fn main() -> std::process::ExitCode {
    run_node::<Locomotion>()
}
