//! The heuristic trot (report §3.2's locomotion without learned weights) and the terrain view it
//! steps on. Two users: the locomotion runner's `gait` backend, and the arbiter's `brake`, which
//! steps a walking robot to a stop when its runner goes quiet. No I/O.

pub mod gait;
pub mod terrain;

pub use gait::{GaitConfig, GaitInput, GaitMode, JointCommand, TrotGait};
pub use terrain::{TerrainMemory, TerrainView};
