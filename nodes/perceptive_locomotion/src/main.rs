//! perceptive_locomotion node: the I/O shell around `LocomotionCore`, ticking at 50 Hz (§4.2).
//! The estimator sees every `/lowstate`; on sim time each tick waits (bounded) for the robot state
//! of that instant, so lockstep runs are deterministic.

use std::path::Path;
use std::time::Duration;

use abot_estimator::EstimatorConfig;
use abot_msgs::abot_msgs::msg::{BehaviorState, JointTargets, LocomotionStatus, LowState};
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_robot::profile::{CommandEnvelope, RobotProfile};
use abot_robot::RobotModel;
use abot_runtime::cmd_vel::CmdVelSubscription;
use abot_runtime::rate::RateLoop;
use abot_runtime::time::{from_ros_time, Nanos};
use abot_runtime::{qos, NodeSetup, Parameters, Publisher, Shell, Subscription};
use anyhow::{bail, Context, Result};
use perceptive_locomotion::{CommandLimits, GaitConfig, LocomotionBackend, LocomotionCore, OnnxLocomotion, TrotGait};

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("perceptive_locomotion: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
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
        ..d
    })
}

fn limits(p: &mut Parameters, envelope: CommandEnvelope) -> Result<CommandLimits> {
    let d = CommandLimits::new(envelope);
    Ok(CommandLimits {
        reject_factor: p.get_in_range("reject_factor", d.reject_factor, 1.0, 1000.0)?,
        cmd_vel_timeout: (p.get_in_range("cmd_vel_timeout_ms", 500.0, 10.0, 10_000.0)? * 1e6) as Nanos,
        goal_timeout: (p.get_in_range("goal_timeout_ms", 200.0, 10.0, 10_000.0)? * 1e6) as Nanos,
        ..d
    })
}

fn run() -> Result<()> {
    let mut setup = NodeSetup::from_args("perceptive_locomotion")?;
    let p = &mut setup.params;
    let urdf: String = p.get("urdf", "urdf/tutu.urdf".to_string())?;
    let backend_name: String = p.get("backend", "gait".to_string())?;
    // The learned policy of the `onnx` backend, its contract in the model's metadata.
    let policy: String = p.get("policy", "policies/locomotion_test/policy.onnx".to_string())?;
    let rate_hz = p.get_in_range("rate_hz", 50.0, 1.0, 1000.0)?;
    let sync_timeout = Duration::from_secs_f64(p.get_in_range("sync_timeout_ms", 100.0, 1.0, 10_000.0)? / 1e3);
    let state_stale_ms = p.get_in_range("state_stale_ms", 100.0, 1.0, 10_000.0)?;
    // The arbiter's blend into locomotion (behavior_graph.yaml `blend_s`): commands wait for it.
    let engage_after = p.get_in_range("engage_after_s", 0.5, 0.0, 5.0)?;
    // `/cmd_vel` as geometry_msgs/TwistStamped instead of Twist (Nav2 on Jazzy can send either).
    let cmd_vel_stamped: bool = p.get("cmd_vel_stamped", false)?;
    // The robot profile: the command envelope (limits and acceleration) the gait supports.
    let profile_path: String = p.get("profile", "urdf/tutu.yaml".to_string())?;
    let profile = RobotProfile::from_file(&profile_path).map_err(anyhow::Error::msg)?;
    let envelope = profile.command_envelope;
    let limits = limits(p, envelope.clone())?;
    let gait = gait_config(p)?.with_envelope(&envelope);
    let defaults = EstimatorConfig::default();
    let estimator = EstimatorConfig {
        contact_force: p.get_in_range("contact_force", defaults.contact_force, 0.0, 500.0)?,
        accel_noise: p.get_in_range("accel_noise", defaults.accel_noise, 1e-6, 100.0)?,
        leg_velocity_noise: p.get_in_range("leg_velocity_noise", defaults.leg_velocity_noise, 1e-6, 10.0)?,
    };
    setup.params.clone().finish()?;
    let model = RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading {urdf}"))?;
    let backend: Box<dyn LocomotionBackend> = match backend_name.as_str() {
        "gait" => Box::new(TrotGait::new(model.clone(), gait).map_err(anyhow::Error::msg)?),
        "onnx" => Box::new(OnnxLocomotion::load(Path::new(&policy), &model, rate_hz).map_err(anyhow::Error::msg)?),
        other => bail!("parameter `backend`: unknown backend `{other}` (gait, onnx)"),
    };
    let mut core = LocomotionCore::new(model, backend, limits, estimator);
    core.state_stale_after = (state_stale_ms * 1e6) as Nanos;
    core.engage_after = engage_after;

    let mut shell = Shell::start(&setup)?;
    let node = &mut shell.node;
    let mut lowstate = Subscription::<LowState>::new(node, "/lowstate", qos::ros_default())?;
    // Written by nav stacks, teleop and `ros2 topic pub`: any sensible QoS (Subscription::from_any).
    let mut cmd_vel = CmdVelSubscription::new(node, "/cmd_vel", cmd_vel_stamped)?;
    let mut goal_vel = Subscription::<Twist>::new(node, "/behavior/cmd_vel", qos::ros_default())?;
    let mut behavior = Subscription::<BehaviorState>::new(node, "/behavior/state", qos::latched())?;
    let mut targets = Publisher::<JointTargets>::new(node, "/joint_targets/locomotion", qos::command())?;
    let mut odom = Publisher::<Odometry>::new(node, "/odom", qos::ros_default())?;
    let mut status = Publisher::<LocomotionStatus>::new(node, "/locomotion/status", qos::ros_default())?;
    log::info!("locomotion runner ready, backend `{backend_name}`");

    let mut rate = RateLoop::new(shell.clock.clone(), rate_hz);
    let mut ticks: u64 = 0;
    while !shell.should_stop() {
        let Some(tick) = rate.wait() else { continue };
        let now = if shell.clock.is_sim() { tick.deadline } else { shell.clock.now().unwrap_or(tick.deadline) };
        // Lockstep: act on the state of this very instant (bounded wait); otherwise on the newest.
        let wait = if shell.clock.is_sim() { sync_timeout } else { Duration::ZERO };
        lowstate.feed_until(now, wait, |s| from_ros_time(&s.header.stamp), |s| core.on_lowstate(s, now));
        for state in behavior.drain() {
            core.on_behavior_state(&state);
        }
        cmd_vel.for_each(|twist| core.on_cmd_vel(&twist, now));
        goal_vel.for_each(|twist| core.on_goal_velocity(&twist, now));
        if let Some(out) = core.step(now) {
            targets.publish(out.targets);
            odom.publish(out.odometry);
        }
        if ticks.is_multiple_of(5) {
            let mut out = core.status(now);
            out.inputs = vec![lowstate.stats(), cmd_vel.stats(), goal_vel.stats(), behavior.stats()];
            status.publish(out);
        }
        ticks += 1;
    }
    Ok(())
}
