//! DDS context creation pinned by configuration.
//!
//! RustDDS sends discovery to every interface unless told otherwise, and this machine's `lo` has no
//! multicast, so the network is always chosen explicitly: loopback unless a robot config names its
//! interfaces (docs/ARCHITECTURE.md, "Decisions").

use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::{Context, Node, NodeName, NodeOptions};
use rustdds::{DomainParticipantBuilder, DomainParticipantSecurityConfigFiles};
use serde::{Deserialize, Serialize};

use crate::RuntimeError;

/// RustDDS announces itself by unicast only to participant indices 0..=11 on a host, so a graph on
/// one host can hold at most this many DDS participants.
pub const MAX_PARTICIPANTS_PER_HOST: usize = 12;

/// How often RustDDS, as built here, announces each participant, and the lease it announces (five
/// periods): a peer that hears nothing from a participant for a lease drops it
/// (tools/patches/rustdds-0.15.1-short-lease.patch).
pub const ANNOUNCE_PERIOD: Duration = Duration::from_millis(500);
pub const PARTICIPANT_LEASE: Duration = Duration::from_millis(2500);

/// The longest pause of this process (SIGSTOP, a frozen machine) its DDS is known to survive. A
/// participant silent for a lease is dropped by its peers and drops them, and RustDDS 0.15 matches
/// none of the endpoints of a participant heard from again after that: the node would go on deaf
/// and mute. Its last announcement may be a period older than the pause; 200 ms more is margin.
pub const LONGEST_PAUSE: Duration =
    PARTICIPANT_LEASE.saturating_sub(ANNOUNCE_PERIOD).saturating_sub(Duration::from_millis(200));

/// The longest time this participant may go without announcing itself (a pause of
/// [`LONGEST_PAUSE`] after an announcement a period old): beyond it a peer may have dropped it.
/// It catches what a pause of the whole process does not: RustDDS's discovery thread or event
/// loop held up while the process runs on (seen once in CI: the arbiter went unheard for 3.9 s
/// at start-up under load, was dropped by every peer and stayed deaf; its pause watch saw nothing).
pub const LONGEST_SILENCE: Duration = LONGEST_PAUSE.saturating_add(ANNOUNCE_PERIOD);

/// Notices that this process did not run for longer than [`LONGEST_PAUSE`], from the monotonic
/// clock (which runs on while a process is stopped), read by a thread that wakes often; and that
/// its participant went unannounced for longer than [`LONGEST_SILENCE`], from RustDDS's
/// [`rustdds::AnnouncementClock`] (tools/patches/rustdds-0.15.1-announcement-clock.patch).
#[derive(Debug, Clone)]
pub struct PauseWatch {
    last: Instant,
    limit: Duration,
}

impl PauseWatch {
    pub fn new(now: Instant, limit: Duration) -> PauseWatch {
        PauseWatch { last: now, limit }
    }

    /// The pause since the last look, if it was longer than the limit.
    pub fn look(&mut self, now: Instant) -> Option<Duration> {
        let pause = now.saturating_duration_since(self.last);
        self.last = now;
        (pause > self.limit).then_some(pause)
    }

    /// Looks every 100 ms on a thread of its own until `stop`; a pause beyond the limit, or a
    /// participant unannounced for longer than [`LONGEST_SILENCE`], is reported as DDS gone
    /// ([`crate::logging::dds_failure`]), so the node loop exits non-zero and the launcher's
    /// restart policy brings the node back as a new participant, which its peers match afresh.
    pub fn follow(stop: Arc<AtomicBool>, announcements: Arc<rustdds::AnnouncementClock>) -> std::io::Result<()> {
        let mut watch = PauseWatch::new(Instant::now(), LONGEST_PAUSE);
        std::thread::Builder::new().name("pause-watch".into()).spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let now = Instant::now();
                let why = if let Some(pause) = watch.look(now) {
                    format!(
                        "this process did not run for {:.1} s, longer than the {:.1} s its DDS survives",
                        pause.as_secs_f64(),
                        LONGEST_PAUSE.as_secs_f64()
                    )
                } else if let Some(silence) = unannounced(announcements.last_announced(), now) {
                    format!(
                        "this participant has not announced itself for {:.1} s (DDS discovery held up), longer \
                         than the {:.1} s its peers are known to wait",
                        silence.as_secs_f64(),
                        LONGEST_SILENCE.as_secs_f64()
                    )
                } else {
                    continue;
                };
                crate::logging::report_dds_failure(format!(
                    "{why} (peers drop a participant silent for its {:.1} s lease and RustDDS does not match it again)",
                    PARTICIPANT_LEASE.as_secs_f64()
                ));
                // The node loop exits on it at its next tick; one held up in DDS itself (or a DDS
                // teardown that hangs) would not, and a process still here after the grace ends.
                std::thread::sleep(NODE_LOOP_GRACE);
                log::error!("the node did not exit within {NODE_LOOP_GRACE:?} of losing its DDS: ending the process");
                std::process::exit(1);
            }
        })?;
        Ok(())
    }
}

/// How long the node has to exit after its DDS was reported gone, before its process is ended.
const NODE_LOOP_GRACE: Duration = Duration::from_secs(3);

/// How long the participant has gone unannounced at `now`, when that is beyond
/// [`LONGEST_SILENCE`] (nothing before its first announcement: no peer knows it yet).
pub fn unannounced(last: Option<Instant>, now: Instant) -> Option<Duration> {
    let silence = now.saturating_duration_since(last?);
    (silence > LONGEST_SILENCE).then_some(silence)
}

/// Which networks DDS may use: from the launch config's `dds:` section.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdsConfig {
    /// `loopback` (default: nothing leaves the machine) or a list of interface addresses.
    #[serde(default)]
    pub networks: Networks,
    /// DDS Security (authentication, access control, encryption) from an SROS2-layout keystore
    /// made by `abot keystore create`; off when absent, unless the environment asks for it the
    /// SROS2 way ([`DdsSecurity::from_env`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub security: Option<DdsSecurity>,
}

/// Where a participant's identity and permissions are: `<keystore>/enclaves/<enclave>/` holds the
/// files DDS Security's builtin plugins read under ROS 2's names (`cert.pem`, `key.pem`,
/// `identity_ca.cert.pem`, `permissions_ca.cert.pem`, `governance.p7s`, `permissions.p7s`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdsSecurity {
    /// The keystore's root (a relative path is taken from the launch config's directory's parent,
    /// the repository, by the launcher).
    pub keystore: PathBuf,
    /// The enclave this process uses; a launched node's is `/<its name>` unless given here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enclave: Option<String>,
}

/// The SROS2 environment: `ROS_SECURITY_ENABLE=true` with `ROS_SECURITY_KEYSTORE`, and
/// `ROS_SECURITY_ENCLAVE_OVERRIDE` for the enclave. The strategy is always ROS 2's `Enforce`: a
/// participant asked to be secure that cannot be is an error, never a quiet plain one.
const ENV_ENABLE: &str = "ROS_SECURITY_ENABLE";
const ENV_KEYSTORE: &str = "ROS_SECURITY_KEYSTORE";
const ENV_ENCLAVE: &str = "ROS_SECURITY_ENCLAVE_OVERRIDE";
const ENV_STRATEGY: &str = "ROS_SECURITY_STRATEGY";

impl DdsSecurity {
    /// Security as the SROS2 environment variables ask for it, if they do.
    pub fn from_env() -> Result<Option<DdsSecurity>, RuntimeError> {
        let enabled = std::env::var(ENV_ENABLE).unwrap_or_default();
        match enabled.trim() {
            "" | "false" => return Ok(None),
            "true" => {}
            other => {
                return Err(RuntimeError::Config(format!("{ENV_ENABLE}=`{other}`: expected `true` or `false`")));
            }
        }
        if let Ok(strategy) = std::env::var(ENV_STRATEGY) {
            if !strategy.trim().is_empty() && strategy.trim() != "Enforce" {
                return Err(RuntimeError::Config(format!(
                    "{ENV_STRATEGY}=`{strategy}`: only `Enforce` is supported (a robot's graph never falls back \
                     to plain DDS)"
                )));
            }
        }
        let keystore = std::env::var(ENV_KEYSTORE)
            .ok()
            .filter(|k| !k.trim().is_empty())
            .ok_or_else(|| RuntimeError::Config(format!("{ENV_ENABLE}=true without {ENV_KEYSTORE}")))?;
        let enclave = std::env::var(ENV_ENCLAVE).ok().filter(|e| !e.trim().is_empty());
        Ok(Some(DdsSecurity { keystore: keystore.into(), enclave }))
    }

    /// The enclave's directory for a participant whose default enclave is `default_enclave`.
    pub fn enclave_dir(&self, default_enclave: &str) -> Result<PathBuf, RuntimeError> {
        let enclave = self.enclave.as_deref().unwrap_or(default_enclave);
        let relative = enclave_path(enclave)?;
        Ok(self.keystore.join("enclaves").join(relative))
    }
}

/// An enclave name (`/motor_bridge`, `/operator`) as a path under `enclaves/`; refused unless it
/// is absolute and made of plain names.
pub fn enclave_path(enclave: &str) -> Result<PathBuf, RuntimeError> {
    let parts: Vec<&str> = enclave.strip_prefix('/').unwrap_or("").split('/').collect();
    let plain = |p: &&str| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !enclave.starts_with('/') || !parts.iter().all(plain) {
        return Err(RuntimeError::Config(format!(
            "enclave `{enclave}`: expected an absolute name of letters, digits and `_` (e.g. `/motor_bridge`)"
        )));
    }
    Ok(parts.iter().collect())
}

/// The files the builtin plugins read, each checked to exist so that a missing one is named.
fn security_files(dir: &Path) -> Result<DomainParticipantSecurityConfigFiles, RuntimeError> {
    for name in
        ["identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"]
    {
        if !dir.join(name).is_file() {
            return Err(RuntimeError::Config(format!(
                "DDS Security: {} is missing (make the keystore with `abot keystore create`)",
                dir.join(name).display()
            )));
        }
    }
    // The keys are written unencrypted, as SROS2 writes them: file permissions guard them.
    Ok(DomainParticipantSecurityConfigFiles::with_ros_default_names(dir, String::new()))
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

/// A ros2-client context on `domain` that uses only the configured networks, secured with the
/// keystore's `default_enclave` (or the one configured) when security is on in `config` or in the
/// environment.
pub fn create_context(config: &DdsConfig, domain: u16, default_enclave: &str) -> Result<Context, RuntimeError> {
    let mut builder = DomainParticipantBuilder::new(domain).with_only_networks(config.addresses()?);
    let security = match &config.security {
        Some(security) => Some(security.clone()),
        None => DdsSecurity::from_env()?,
    };
    if let Some(security) = security {
        let dir = security.enclave_dir(default_enclave)?;
        log::info!("DDS Security on: enclave {}", dir.display());
        builder = builder.builtin_security(security_files(&dir)?);
    }
    let participant = builder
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pause_is_noticed_only_beyond_what_the_lease_survives() {
        assert_eq!(LONGEST_PAUSE, Duration::from_millis(1800));
        let start = Instant::now();
        let mut watch = PauseWatch::new(start, LONGEST_PAUSE);
        // Woken late under load, and the chaos test's stops of up to 1.5 s: no pause.
        assert_eq!(watch.look(start + Duration::from_millis(300)), None);
        assert_eq!(watch.look(start + Duration::from_millis(1800)), None);
        // Stopped for 3 s: noticed once, measured from the last look.
        let resumed = start + Duration::from_millis(4800);
        assert_eq!(watch.look(resumed), Some(Duration::from_millis(3000)));
        assert_eq!(watch.look(resumed + Duration::from_millis(100)), None);
        // A clock read out of order is no pause.
        assert_eq!(watch.look(resumed), None);
    }

    #[test]
    fn a_participant_unannounced_beyond_what_its_peers_wait_is_noticed() {
        assert_eq!(LONGEST_SILENCE, Duration::from_millis(2300));
        let at = Instant::now();
        // Not announced yet: no peer can have dropped it.
        assert_eq!(unannounced(None, at + Duration::from_secs(10)), None);
        // The chaos test's longest stop (1.5 s) after an announcement 0.5 s old: still heard.
        assert_eq!(unannounced(Some(at), at + Duration::from_millis(2000)), None);
        assert_eq!(unannounced(Some(at), at + Duration::from_millis(2300)), None);
        // The arbiter unheard for 3.9 s at start-up in CI: noticed.
        assert_eq!(unannounced(Some(at), at + Duration::from_millis(3900)), Some(Duration::from_millis(3900)));
        // A clock read out of order is no silence.
        assert_eq!(unannounced(Some(at + Duration::from_secs(1)), at), None);
    }

    #[test]
    fn an_enclave_is_an_absolute_name_of_plain_parts() {
        assert_eq!(enclave_path("/motor_bridge").unwrap(), PathBuf::from("motor_bridge"));
        assert_eq!(enclave_path("/robot/arm_1").unwrap(), PathBuf::from("robot/arm_1"));
        for bad in ["motor_bridge", "/", "/../private", "/a//b", "/a b"] {
            assert!(enclave_path(bad).is_err(), "{bad} accepted");
        }
    }

    #[test]
    fn a_secured_participant_without_its_files_is_refused_naming_the_missing_one() {
        let config = DdsConfig {
            security: Some(DdsSecurity { keystore: "/nonexistent/keystore".into(), enclave: None }),
            ..DdsConfig::loopback()
        };
        let error = create_context(&config, 0, "/motor_bridge").err().unwrap().to_string();
        assert!(error.contains("/nonexistent/keystore/enclaves/motor_bridge/"), "{error}");
        assert!(error.contains("abot keystore create"), "{error}");
    }
}
