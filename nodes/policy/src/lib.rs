//! Learned-policy runtime shared by the locomotion runner and the motion tracker (docs/ARCHITECTURE.md
//! `policy`): ONNX inference through tract or ONNX Runtime behind a policy contract held in the model's own
//! metadata and checked against the URDF at load; observation history; action → joint targets.

pub mod contract;
pub mod history;
pub mod onnx;

pub use contract::{ContractError, JointMapping, MemorySpec, PolicyContract, TensorSpec, TermSpec};
pub use history::FrameHistory;
pub use onnx::{find_onnxruntime, find_onnxruntime_in, read_contract, Engine, OnnxModel, PolicyError};

/// q* = q0 + scale · a (report §3.1.3: "joint-position offsets from the nominal standing pose",
/// α = 0.25), in the policy's joint order.
pub fn action_to_targets(default_pose: &[f64], scale: f64, action: &[f32]) -> Vec<f64> {
    default_pose.iter().zip(action).map(|(q0, a)| q0 + scale * f64::from(*a)).collect()
}
