//! What a node binary gets at start: its name, clock choice, DDS networks and parameters, from the
//! params file that `abot launch` writes (`--params FILE`), and the DDS shell built from them.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use abot_msgs::rosgraph_msgs::msg::Clock as ClockMsg;
use abot_robot::tf::Frames;
use ros2_client::{Context, Node};
use serde::{Deserialize, Serialize};

use crate::dds::{create_context, create_node_with, domain_id_from_env, DdsConfig};
use crate::params::Parameters;
use crate::pubsub::Subscription;
use crate::realtime::RealtimeConfig;
use crate::time::{from_ros_time, Clock};
use crate::RuntimeError;

/// The per-node file written by the launcher.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeFile {
    pub name: String,
    #[serde(default)]
    pub namespace: String,
    #[serde(default)]
    pub use_sim_time: bool,
    #[serde(default)]
    pub dds: DdsConfig,
    /// The graph's frame names (REP 105's unless the launch config says otherwise).
    #[serde(default)]
    pub frames: Frames,
    /// Real-time settings of the node's tick thread (robot configs; none in the sim graphs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeConfig>,
    #[serde(default)]
    pub params: serde_yaml::Value,
}

impl NodeFile {
    /// A node run by hand or by a tool: wall clock, loopback, no parameters.
    pub fn loopback(name: &str) -> NodeFile {
        NodeFile {
            name: name.into(),
            namespace: String::new(),
            use_sim_time: false,
            dds: DdsConfig::loopback(),
            frames: Frames::default(),
            realtime: None,
            params: serde_yaml::Value::Null,
        }
    }
}

/// A node's start-up settings.
pub struct NodeSetup {
    pub name: String,
    pub namespace: String,
    pub use_sim_time: bool,
    pub dds: DdsConfig,
    pub domain: u16,
    pub realtime: Option<RealtimeConfig>,
    /// Declare each parameter from here, then call `finish()`.
    pub params: Parameters,
}

impl NodeSetup {
    /// From the process arguments: `--params FILE` (written by `abot launch`), or defaults when
    /// run by hand without one. `default_name` names the node when no file is given.
    pub fn from_args(default_name: &str) -> Result<NodeSetup, RuntimeError> {
        let args: Vec<String> = std::env::args().skip(1).collect();
        let file = match args.as_slice() {
            [] => None,
            [flag, path] if flag == "--params" => Some(path.clone()),
            _ => return Err(RuntimeError::Config(format!("usage: {default_name} [--params FILE], got {args:?}"))),
        };
        let node_file = match file {
            Some(path) => Self::read_file(Path::new(&path))?,
            None => NodeFile::loopback(default_name),
        };
        Self::from_node_file(node_file)
    }

    pub fn read_file(path: &Path) -> Result<NodeFile, RuntimeError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| RuntimeError::Config(format!("{}: {e}", path.display())))?;
        serde_yaml::from_str(&text).map_err(|e| RuntimeError::Config(format!("{}: {e}", path.display())))
    }

    pub fn from_node_file(file: NodeFile) -> Result<NodeSetup, RuntimeError> {
        crate::logging::init(&file.name);
        file.frames.validate().map_err(RuntimeError::Config)?;
        if let Some(rt) = &file.realtime {
            rt.validate().map_err(RuntimeError::Config)?;
        }
        Ok(NodeSetup {
            params: Parameters::new(&file.name, &file.params)?.with_frames(file.frames),
            name: file.name,
            namespace: if file.namespace.is_empty() { "/".into() } else { file.namespace },
            use_sim_time: file.use_sim_time,
            dds: file.dds,
            domain: domain_id_from_env()?,
            realtime: file.realtime,
        })
    }
}

/// The I/O shell of a running node: DDS context, ROS node, clock, and the shutdown flag that
/// SIGINT/SIGTERM set.
pub struct Shell {
    pub context: Context,
    pub node: Node,
    pub clock: Clock,
    shutdown: Arc<AtomicBool>,
    /// Ends the QoS-watch thread when the shell is dropped (the spinner, which holds the
    /// participant, ends with the node).
    watch_stop: Arc<AtomicBool>,
}

impl Shell {
    pub fn start(setup: &NodeSetup) -> Result<Shell, RuntimeError> {
        let enclave = format!("{}/{}", setup.namespace.trim_end_matches('/'), setup.name);
        let context = create_context(&setup.dds, setup.domain, &enclave)?;
        let started = Arc::new(AtomicBool::new(false));
        let options = crate::ros_params::read_only_parameters(
            crate::dds::node_options(),
            crate::ros_params::ros_parameters(setup.params.in_force()),
            setup.use_sim_time,
            started.clone(),
        );
        let mut node = create_node_with(&context, &setup.namespace, &setup.name, options)?;
        started.store(true, Ordering::Relaxed);
        let clock = if setup.use_sim_time {
            let clock = Clock::sim();
            let mut sub = Subscription::<ClockMsg>::on(&mut node, abot_msgs::topics::CLOCK, 1)?;
            let feed = clock.clone();
            std::thread::Builder::new()
                .name("sim-clock".into())
                .spawn(move || {
                    smol::block_on(async {
                        while let Ok(message) = sub.next().await {
                            feed.set_sim_time(from_ros_time(&message.clock));
                        }
                    })
                })
                .map_err(|e| RuntimeError::Config(format!("clock thread: {e}")))?;
            clock
        } else {
            Clock::wall()
        };
        // ros2-client's spinner: the parameter services (`ros2 param list/get`) and the discovery
        // events that `Publisher::wait_for_readers` waits on. It ends when the node is dropped.
        // (It reads /clock as rosgraph_msgs/Clock with tools/patches/ros2-client-*-clock-type.patch;
        // unpatched it asked for builtin_interfaces/Time and clashed with the sim's /clock.)
        let spinner = node.spinner().map_err(|e| RuntimeError::Dds(format!("the ROS spinner: {e:?}")))?;
        // Writers that no reader of ours can match are reported once, by name (inputs.rs), from
        // the participant's status events that the spinner relays.
        let events = node.status_receiver().ok_or_else(|| RuntimeError::Dds("no spinner status events".into()))?;
        let watch_stop = Arc::new(AtomicBool::new(false));
        crate::inputs::QosWatch::follow(move || events.try_recv().ok(), watch_stop.clone())
            .map_err(|e| RuntimeError::Config(format!("qos-watch thread: {e}")))?;
        let spawned = std::thread::Builder::new().name("ros-spinner".into()).spawn(move || {
            // It ends without error only when the node is dropped; otherwise the node has lost its
            // parameter services and discovery events, and its loop exits non-zero.
            if let Err(e) = smol::block_on(spinner.spin()) {
                crate::logging::report_dds_failure(format!("the ROS spinner stopped: {e:?}"));
            }
        });
        if let Err(e) = spawned {
            watch_stop.store(true, Ordering::Relaxed);
            return Err(RuntimeError::Config(format!("spinner thread: {e}")));
        }
        // A pause longer than DDS survives (SIGSTOP beyond the lease), or its participant unheard
        // as long by a discovery held up, ends the node, non-zero.
        let announcements = context.domain_participant().announcement_clock();
        if let Err(e) = crate::dds::PauseWatch::follow(watch_stop.clone(), announcements) {
            watch_stop.store(true, Ordering::Relaxed);
            return Err(RuntimeError::Config(format!("pause-watch thread: {e}")));
        }
        let shutdown = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook_consts::SIGINT, signal_hook_consts::SIGTERM] {
            install_flag(signal, shutdown.clone());
        }
        log::info!(
            "started on ROS_DOMAIN_ID {} ({}), {} clock",
            setup.domain,
            if setup.dds.is_loopback_only() { "loopback only" } else { "robot networks" },
            if setup.use_sim_time { "sim" } else { "wall" }
        );
        Ok(Shell { context, node, clock, shutdown, watch_stop })
    }

    /// True once SIGINT or SIGTERM arrived.
    pub fn should_stop(&self) -> bool {
        self.shutdown.load(Ordering::Relaxed)
    }

    /// The flag [`Shell::should_stop`] reads, for a loop that no longer holds the shell.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.shutdown.clone()
    }
}

mod signal_hook_consts {
    pub const SIGINT: i32 = libc::SIGINT;
    pub const SIGTERM: i32 = libc::SIGTERM;
}

static FLAGS: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
static DROPPED: AtomicBool = AtomicBool::new(false);

/// True once this process was asked to stop or its shell was dropped (DDS teardown noise is not
/// worth logging then).
pub fn shutting_down() -> bool {
    DROPPED.load(Ordering::Relaxed) || FLAGS.get().is_some_and(|f| f.load(Ordering::Relaxed))
}

impl Drop for Shell {
    fn drop(&mut self) {
        DROPPED.store(true, Ordering::Relaxed);
        self.watch_stop.store(true, Ordering::Relaxed);
    }
}

extern "C" fn on_signal(_: libc::c_int) {
    if let Some(flag) = FLAGS.get() {
        flag.store(true, Ordering::Relaxed);
    }
}

fn install_flag(signal: i32, flag: Arc<AtomicBool>) {
    let flag = FLAGS.get_or_init(|| flag);
    let _ = flag;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(signal, on_signal as *const () as libc::sighandler_t);
    }
}
