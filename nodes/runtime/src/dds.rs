//! DDS context creation pinned by configuration.
//!
//! RustDDS sends discovery to every interface unless told otherwise, and this machine's `lo` has no
//! multicast, so the network is always chosen explicitly: loopback unless a robot config names its
//! interfaces (docs/ARCHITECTURE.md, "Decisions").

use std::net::{IpAddr, Ipv4Addr};

use ros2_client::{Context, Node, NodeName, NodeOptions};
use rustdds::DomainParticipantBuilder;
use serde::{Deserialize, Serialize};

use crate::RuntimeError;

/// RustDDS announces itself by unicast only to participant indices 0..=11 on a host, so a graph on
/// one host can hold at most this many DDS participants.
pub const MAX_PARTICIPANTS_PER_HOST: usize = 12;

/// Which networks DDS may use: from the launch config's `dds:` section.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdsConfig {
    /// `loopback` (default: nothing leaves the machine) or a list of interface addresses.
    #[serde(default)]
    pub networks: Networks,
}

/// `loopback`, or the list of interface addresses of a robot's internal network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Networks {
    Named(String),
    Addresses(Vec<IpAddr>),
}

impl Default for Networks {
    fn default() -> Self {
        Networks::Named("loopback".into())
    }
}

impl DdsConfig {
    pub fn loopback() -> Self {
        Self::default()
    }

    /// The addresses DDS binds and announces on.
    pub fn addresses(&self) -> Result<Vec<IpAddr>, RuntimeError> {
        match &self.networks {
            Networks::Named(name) if name == "loopback" => Ok(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]),
            Networks::Named(other) => Err(RuntimeError::Config(format!(
                "dds.networks: `{other}` is not `loopback` or a list of interface addresses"
            ))),
            Networks::Addresses(list) if list.is_empty() => {
                Err(RuntimeError::Config("dds.networks: the address list is empty".into()))
            }
            Networks::Addresses(list) => Ok(list.clone()),
        }
    }

    pub fn is_loopback_only(&self) -> bool {
        self.addresses().is_ok_and(|a| a.iter().all(|ip| ip.is_loopback()))
    }
}

/// The DDS domain: `ROS_DOMAIN_ID` (ros2-client does not read it itself), 0 when unset.
pub fn domain_id_from_env() -> Result<u16, RuntimeError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(text) if text.trim().is_empty() => Ok(0),
        Ok(text) => match text.trim().parse::<u16>() {
            Ok(id) if id <= 232 => Ok(id),
            _ => Err(RuntimeError::Config(format!("ROS_DOMAIN_ID=`{text}` is not a domain id in 0..=232"))),
        },
    }
}

/// A ros2-client context on `domain` that uses only the configured networks.
pub fn create_context(config: &DdsConfig, domain: u16) -> Result<Context, RuntimeError> {
    let participant = DomainParticipantBuilder::new(domain)
        .with_only_networks(config.addresses()?)
        .build()
        .map_err(|e| RuntimeError::Dds(format!("creating the DDS participant on domain {domain}: {e}")))?;
    Context::from_domain_participant(participant)
        .map_err(|e| RuntimeError::Dds(format!("creating the ROS context: {e}")))
}

/// A ROS node named `name` (optionally under `/namespace`) in a pinned context.
pub fn create_node(context: &Context, namespace: &str, name: &str) -> Result<Node, RuntimeError> {
    create_node_with(context, namespace, name, node_options())
}

/// The options every node of ours starts from (no rosout: our logs go to the terminal).
pub fn node_options() -> NodeOptions {
    NodeOptions::new().enable_rosout(false)
}

/// [`create_node`] with `options` (declared parameters, say).
pub fn create_node_with(
    context: &Context,
    namespace: &str,
    name: &str,
    options: NodeOptions,
) -> Result<Node, RuntimeError> {
    let node_name =
        NodeName::new(namespace, name).map_err(|e| RuntimeError::Config(format!("node name `{name}`: {e:?}")))?;
    context.new_node(node_name, options).map_err(|e| RuntimeError::Dds(format!("creating node `{name}`: {e:?}")))
}

/// An exclusive claim on a DDS domain id on this host, for tests and benchmarks that must not meet
/// each other's traffic (or depend on fixed ports being free). Held until dropped.
pub struct DomainLease {
    pub domain: u16,
    _lock: std::fs::File,
}

impl DomainLease {
    /// Claims a free domain in 1..=101, starting from a point derived from the process id and
    /// moved on at each claim (consecutive tests of one process seldom reuse a domain whose last
    /// participants may not have timed out yet).
    ///
    /// Domain 0 and this environment's `ROS_DOMAIN_ID` are left to the user's own graph. Above 101
    /// a domain's ports (7400 + 250 * domain + ...) fall into Linux's ephemeral range
    /// (32768..60999), where any process's outgoing socket can hold a participant's port and push
    /// it to an index its peers never announce to (ROS 2's "About Domain ID": 0..=101 is the safe
    /// range on Linux).
    pub fn acquire() -> Result<DomainLease, RuntimeError> {
        const FIRST: u16 = 1;
        const COUNT: u16 = 101;
        static CLAIMS: std::sync::atomic::AtomicU16 = std::sync::atomic::AtomicU16::new(0);
        let users = std::env::var("ROS_DOMAIN_ID").ok().and_then(|d| d.trim().parse::<u16>().ok());
        let claim = CLAIMS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let start = ((std::process::id() % COUNT as u32) as u16 + claim.wrapping_mul(37)) % COUNT;
        for k in 0..COUNT {
            let domain = FIRST + (start + k) % COUNT;
            if Some(domain) == users {
                continue;
            }
            let path = std::env::temp_dir().join(format!("abot-ros-domain-{domain}.lock"));
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .map_err(|e| RuntimeError::Config(format!("{}: {e}", path.display())))?;
            // SAFETY: flock on a descriptor we own; the lock goes when the file is closed.
            if unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&file), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
                return Ok(DomainLease { domain, _lock: file });
            }
        }
        Err(RuntimeError::Config("no free DDS domain id in 1..=101".into()))
    }
}
