//! The bridge's launch parameters (the node's `params`): the one reading of them, for the node and
//! for anything else that must run the very core the node runs (the training bindings).

use abot_msgs::time::Nanos;
use abot_robot::RobotModel;
use abot_runtime::Parameters;
use anyhow::Result;

use crate::BridgeConfig;

/// The bridge core's configuration for `model` as the launch parameters `p` set it.
pub fn config(p: &mut Parameters, model: &RobotModel) -> Result<BridgeConfig> {
    // Motor order, damping and gain limits: the robot's profile.
    let mut config = BridgeConfig::for_robot(model);
    config.position_margin = p.get_in_range("position_margin", config.position_margin, 0.0, 0.5)?;
    config.velocity_guard_factor = p.get_in_range("velocity_guard_factor", config.velocity_guard_factor, 0.1, 2.0)?;
    config.target_rate_factor = p.get_in_range("target_rate_factor", config.target_rate_factor, 0.1, 2.0)?;
    config.hold_after = p.millis("hold_after_ms", 50.0, 1.0, 1000.0)?.as_nanos() as Nanos;
    config.damp_after = p.millis("damp_after_ms", 200.0, 1.0, 5000.0)?.as_nanos() as Nanos;
    config.lowstate_debounce_ticks = p.get_in_range("lowstate_debounce_ticks", 10.0, 1.0, 1000.0)? as u32;
    Ok(config)
}
