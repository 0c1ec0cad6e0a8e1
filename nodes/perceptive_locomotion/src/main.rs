//! perceptive_locomotion node: the I/O shell around `LocomotionCore`, ticking at the decision rate
//! (§4.2: 50 Hz). The estimator sees every `/motor_bridge/lowstate`; on sim time each tick waits (bounded) for
//! the robot state of that instant, so lockstep runs are deterministic.

use std::path::Path;

use abot_estimator::EstimatorConfig;
use abot_msgs::abot_msgs::msg::{BehaviorState, HeightMap, JointTargets, LocomotionStatus, LowState};
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::time::{from_ros_time, Nanos};
use abot_msgs::topics;
use abot_robot::profile::CommandEnvelope;
use abot_runtime::cmd_vel::CmdVelSubscription;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::{bail, Result};
use perceptive_locomotion::{CommandLimits, GaitConfig, LocomotionBackend, LocomotionCore, OnnxLocomotion, TrotGait};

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

fn gait_config(p: &mut Parameters) -> Result<GaitConfig> {
    let d = GaitConfig::default();
    Ok(GaitConfig {
        period_s: p.get_in_range("gait_period_s", d.period_s, 0.2, 1.0)?,
        duty: p.get_in_range("gait_duty", d.duty, 0.5, 0.75)?,
        swing_height: p.get_in_range("swing_height", d.swing_height, 0.02, 0.15)?,
        stance_kp: p.get_in_range("stance_kp", d.stance_kp, 1.0, 100.0)?,
        stance_kd: p.get_in_range("stance_kd", d.stance_kd, 0.0, 10.0)?,
        swing_kp: p.get_in_range("swing_kp", d.swing_kp, 1.0, 100.0)?,
        swing_kd: p.get_in_range("swing_kd", d.swing_kd, 0.0, 10.0)?,
        raibert_gain: p.get_in_range("raibert_gain", d.raibert_gain, 0.0, 0.5)?,
        velocity_gain: p.get_in_range("velocity_gain", d.velocity_gain, 0.0, 5.0)?,
        velocity_correction_limit: p.get_in_range(
            "velocity_correction_limit",
            d.velocity_correction_limit,
            0.0,
            1.0,
        )?,
        integral_gain: p.get_in_range("velocity_integral_gain", d.integral_gain, 0.0, 10.0)?,
        integral_limit: p.get_in_range("velocity_integral_limit", d.integral_limit, 0.0, 1.0)?,
        standstill_threshold: p.get_in_range("standstill_threshold", d.standstill_threshold, 0.0, 0.3)?,
        max_step: p.get_in_range("max_step", d.max_step, 0.02, 0.3)?,
        attitude_gain: p.get_in_range("attitude_gain", d.attitude_gain, 0.0, 2.0)?,
        foothold_search_m: p.get_in_range("foothold_search_m", d.foothold_search_m, 0.0, 0.3)?,
        rough_above_m: p.get_in_range("rough_above_m", d.rough_above_m, 0.0, 1.0)?,
        terrain_speed: p.get_in_range("terrain_speed", d.terrain_speed, 0.05, 2.0)?,
        blind_speed: p.get_in_range("blind_speed", d.blind_speed, 0.05, 2.0)?,
        ..d
    })
}

fn limits(p: &mut Parameters, envelope: CommandEnvelope) -> Result<CommandLimits> {
    let d = CommandLimits::new(envelope);
    Ok(CommandLimits {
        cmd_vel_timeout: p.millis("cmd_vel_timeout_ms", 500.0, 10.0, 10_000.0)?.as_nanos() as Nanos,
        goal_timeout: p.millis("goal_timeout_ms", 200.0, 10.0, 10_000.0)?.as_nanos() as Nanos,
        ..d
    })
}

impl NodeMain for Locomotion {
    const NAME: &'static str = "perceptive_locomotion";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let model = p.robot()?;
        let rate_hz = model.profile().rates.decision_hz;
        let backend_name: String = p.get("backend", "gait".to_string())?;
        // The learned policy of the `onnx` backend, its contract in the model's metadata.
        let policy: String = p.get("policy", "policies/locomotion_test/policy.onnx".to_string())?;
        // Its engine: `tract` (pure Rust) or `onnxruntime` (the library loaded at run time).
        let engine: String = p.get("engine", "tract".to_string())?;
        let onnxruntime_library: Option<String> = p.get("onnxruntime_library", None)?;
        let state_stale = p.millis("state_stale_ms", 100.0, 1.0, 10_000.0)?;
        // A height map older than this is not stepped on (blind stepping instead).
        let height_map_max_age = p.millis("height_map_max_age_ms", 500.0, 50.0, 5_000.0)?;
        // `/cmd_vel` as geometry_msgs/TwistStamped instead of Twist (Nav2 on Jazzy can send either).
        let cmd_vel_stamped: bool = p.get("cmd_vel_stamped", false)?;
        let cmd_vel_frames = abot_runtime::cmd_vel::base_frames(p.frames(), &model);
        // The robot's command envelope (its profile): the limits and accelerations the gait supports.
        let envelope = model.profile().command_envelope.clone();
        let limits = limits(p, envelope.clone())?;
        let gait = gait_config(p)?.with_envelope(&envelope);
        let d = EstimatorConfig::default();
        let estimator = EstimatorConfig {
            contact_force: p.get_in_range("contact_force", d.contact_force, 0.0, 500.0)?,
            accel_noise: p.get_in_range("accel_noise", d.accel_noise, 1e-6, 100.0)?,
            leg_velocity_noise: p.get_in_range("leg_velocity_noise", d.leg_velocity_noise, 1e-6, 10.0)?,
        };
        let backend: Box<dyn LocomotionBackend> = match backend_name.as_str() {
            "gait" => Box::new(TrotGait::new(model.clone(), gait).map_err(anyhow::Error::msg)?),
            "onnx" => {
                let engine = abot_policy::Engine::parse(&engine, onnxruntime_library.as_deref().map(Path::new))
                    .map_err(|e| anyhow::anyhow!("parameter `engine`: {e}"))?;
                log::info!("locomotion policy on {}", engine.name());
                Box::new(
                    OnnxLocomotion::load_with(Path::new(&policy), &model, rate_hz, &engine)
                        .map_err(anyhow::Error::msg)?,
                )
            }
            other => bail!("parameter `backend`: unknown backend `{other}` (gait, onnx)"),
        };
        log::info!("locomotion runner: backend `{backend_name}`");
        let mut core = LocomotionCore::new(model, backend, limits, estimator);
        core.state_stale_after = state_stale.as_nanos() as Nanos;
        core.height_map_max_age = height_map_max_age.as_nanos() as Nanos;
        core.frames = p.frames().clone();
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
