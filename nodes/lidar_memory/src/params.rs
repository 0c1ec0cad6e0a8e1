//! The memory's launch parameters (the node's `params`): the one reading of its core's, for the
//! node and for anything else that must run the very core the node runs (the training bindings).

use abot_robot::RobotModel;
use abot_runtime::Parameters;
use anyhow::{Context, Result};

use crate::{LidarMemory, MemoryConfig};

/// The memory core for `model`'s LiDAR (the profile's `lidar`, mounted where the URDF puts its
/// link) as the launch parameters `p` set it (`memory`).
pub fn core(p: &mut Parameters, model: &RobotModel) -> Result<LidarMemory> {
    let memory: MemoryConfig = p.get("memory", MemoryConfig::default())?;
    let lidar = model.profile().lidar.clone().context("the robot profile has no `lidar` section")?;
    let mount = model.link_pose(&model.nominal_pose(), &lidar.link)?;
    // A scan of more points than the LiDAR makes is not one of its scans.
    LidarMemory::new(memory, mount, &lidar).map_err(|e| anyhow::anyhow!("parameter `memory`: {e}"))
}
