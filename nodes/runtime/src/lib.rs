//! The node shell every ABot-C0 node stands on: a DDS context pinned to the configured networks,
//! QoS presets, typed publishers and subscriptions that survive bad input, validated parameters,
//! wall or sim clock, a rate loop on absolute deadlines, and structured logs.
//!
//! Node logic lives in pure cores elsewhere; this crate is the I/O around them.

pub mod cmd_vel;
pub mod dds;
pub mod inputs;
pub mod logging;
pub mod malloc;
pub mod node;
pub mod node_main;
pub mod params;
pub mod pubsub;
pub mod qos;
pub mod rate;
pub mod realtime;
pub mod ros_params;
pub mod shm;
pub mod time;

pub use dds::{DdsConfig, MAX_PARTICIPANTS_PER_HOST};
pub use node::{NodeFile, NodeSetup, Shell};
pub use node_main::{run_node, NodeMain, Schedule};
pub use params::Parameters;
pub use pubsub::{Publisher, Subscription};
pub use rate::{RateLoop, Tick};
/// A DDS writer's GUID, as `Subscription::last_writer` and `Publisher::gid` give it.
pub use ros2_client::Gid;
/// The ROS node a shell declares its topics on.
pub use ros2_client::Node as DdsNode;
pub use time::{Clock, Nanos};

/// Why the shell could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("parameter: {0}")]
    Parameter(String),
    #[error("DDS: {0}")]
    Dds(String),
}
