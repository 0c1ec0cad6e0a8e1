//! The runner's launch parameters (the node's `params`): the one reading of them, for the node
//! and for anything else that must run the very core the node runs (the training bindings).

use std::path::Path;

use abot_estimator::EstimatorConfig;
use abot_msgs::time::Nanos;
use abot_robot::profile::CommandEnvelope;
use abot_runtime::Parameters;
use anyhow::{bail, Result};

use crate::{CommandLimits, GaitConfig, LocomotionBackend, LocomotionCore, OnnxLocomotion, TrotGait};

/// The runner's core as the launch parameters `p` configure it, and its rate (Hz).
pub fn core(p: &mut Parameters) -> Result<(LocomotionCore, f64)> {
    let model = p.robot()?;
    let rate_hz = model.profile().rates.decision_hz;
    let backend_name: String = p.get("backend", "gait".to_string())?;
    // The learned policy of the `onnx` backend, its contract in the model's metadata: by default
    // the student trained in the project (policies/locomotion_student).
    let policy: String = p.get("policy", "policies/locomotion_student/policy.onnx".to_string())?;
    // Its engine: `tract` (pure Rust) or `onnxruntime` (the library loaded at run time).
    let engine: String = p.get("engine", "tract".to_string())?;
    let onnxruntime_library: Option<String> = p.get("onnxruntime_library", None)?;
    let state_stale = p.millis("state_stale_ms", 100.0, 1.0, 10_000.0)?;
    // A height map older than this is not stepped on (blind stepping instead).
    let height_map_max_age = p.millis("height_map_max_age_ms", 500.0, 50.0, 5_000.0)?;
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
            let clock = TrotGait::new(model.clone(), gait).map_err(anyhow::Error::msg)?;
            Box::new(
                OnnxLocomotion::load_with(Path::new(&policy), &model, rate_hz, &engine, Some(clock))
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
    Ok((core, rate_hz))
}

fn gait_config(p: &mut Parameters) -> Result<GaitConfig> {
    let d = GaitConfig::default();
    Ok(GaitConfig {
        period_s: p.get_in_range("gait_period_s", d.period_s, 0.2, 1.0)?,
        duty: p.get_in_range("gait_duty", d.duty, 0.5, 0.75)?,
        swing_height: p.get_in_range("swing_height", d.swing_height, 0.02, 0.15)?,
        step_up_clearance: p.get_in_range("step_up_clearance", d.step_up_clearance, 0.0, 0.15)?,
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
        max_pitch: p.get_in_range("terrain_max_pitch", d.max_pitch, 0.0, 0.8)?,
        height_rate: p.get_in_range("terrain_height_rate", d.height_rate, 0.01, 2.0)?,
        pitch_rate: p.get_in_range("terrain_pitch_rate", d.pitch_rate, 0.01, 5.0)?,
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
