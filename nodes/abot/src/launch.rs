//! `abot launch`: starts every process of a graph from its launch config, prefixes their logs,
//! stops them all on Ctrl-C or when a required node exits, and fails when the graph failed.
//!
//! The launch YAML is the one place where wiring and parameters live. Each node gets a params file
//! (`<run dir>/params/<node>.yaml`) with its name, clock choice, DDS networks and parameters, and is
//! started as `<exec...> --params <file>`.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use abot_runtime::{DdsConfig, NodeFile, MAX_PARTICIPANTS_PER_HOST};
use anyhow::{bail, Context, Result};
use serde::Deserialize;

/// A launch config.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchConfig {
    /// Name of the graph (used for the run folder).
    pub graph: String,
    #[serde(default)]
    pub description: String,
    /// Default clock for every node.
    #[serde(default)]
    pub use_sim_time: bool,
    #[serde(default)]
    pub dds: DdsConfig,
    /// The graph's frame names, for every node (REP 105's `odom` and `base_link` by default).
    #[serde(default)]
    pub frames: abot_robot::tf::Frames,
    /// Seconds a node gets to exit after SIGINT before it is killed.
    #[serde(default = "default_shutdown_timeout")]
    pub shutdown_timeout_s: f64,
    /// Record the graph's topics into `<run dir>/bag` (rosbag2, MCAP).
    #[serde(default)]
    pub record: RecordSection,
    pub nodes: Vec<NodeEntry>,
}

/// The `record:` section of a launch config.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordSection {
    #[serde(default)]
    pub enabled: bool,
    /// Topics to record (regular expression; default all).
    pub include: Option<String>,
    /// Topics not to record.
    pub exclude: Option<String>,
}

fn default_shutdown_timeout() -> f64 {
    5.0
}

fn default_true() -> bool {
    true
}

fn default_participants() -> usize {
    1
}

fn default_backoff() -> f64 {
    0.5
}

fn default_restart_limit() -> u32 {
    5
}

/// What the launcher does when a node exits on its own.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// Leave it (a required node's exit stops the graph).
    #[default]
    Never,
    /// Start it again when it failed (non-zero exit or a signal), after a backoff that doubles
    /// with each recent restart (up to 8 times `restart_backoff_s`), at most `restart_limit` times
    /// within [`RESTART_WINDOW`]; every restart is logged. A clean exit (code 0) is not restarted.
    OnFailure,
}

/// Restarts older than this no longer count against a node's `restart_limit`.
pub const RESTART_WINDOW: Duration = Duration::from_secs(60);

impl Running {
    /// Restarts within the window, forgetting older ones.
    fn recent_restarts(&mut self) -> u32 {
        self.restarted_at.retain(|t| t.elapsed() < RESTART_WINDOW);
        self.restarted_at.len() as u32
    }
}

/// One process of the graph.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeEntry {
    pub name: String,
    #[serde(default)]
    pub namespace: String,
    /// Program and arguments. `abot` is this binary; `python` the project's venv interpreter; a
    /// name found beside this binary (target/release) is used from there; anything else from PATH.
    pub exec: Vec<String>,
    /// When a required node exits, the graph stops (and fails if the node failed).
    #[serde(default = "default_true")]
    pub required: bool,
    /// Overrides the graph's `use_sim_time` for this node.
    pub use_sim_time: Option<bool>,
    /// Real-time settings of the node's tick thread (SCHED_FIFO, memory lock, CPU, timer slack,
    /// spin), applied where the system allows them.
    #[serde(default)]
    pub realtime: Option<abot_runtime::realtime::RealtimeConfig>,
    /// DDS participants the process creates (RustDDS reaches only 12 per host).
    #[serde(default = "default_participants")]
    pub dds_participants: usize,
    #[serde(default)]
    pub restart: Restart,
    #[serde(default = "default_backoff")]
    pub restart_backoff_s: f64,
    #[serde(default = "default_restart_limit")]
    pub restart_limit: u32,
    #[serde(default)]
    pub params: serde_yaml::Value,
}

impl LaunchConfig {
    pub fn load(path: &Path) -> Result<LaunchConfig> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let config: LaunchConfig =
            serde_yaml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        config.validate().with_context(|| format!("checking {}", path.display()))?;
        Ok(config)
    }

    /// Applies `NODE.PARAM=VALUE` (VALUE parsed as YAML: `0.5`, `onnx`, `[1, 2]`) to node NODE's
    /// parameters; a node the graph does not have is an error (the node checks the parameter).
    pub fn set_param(&mut self, assignment: &str) -> Result<()> {
        let (target, value) = assignment.split_once('=').context("expected NODE.PARAM=VALUE")?;
        let (node, param) = target.split_once('.').context("expected NODE.PARAM=VALUE")?;
        let value: serde_yaml::Value = serde_yaml::from_str(value).context("VALUE is not YAML")?;
        let names: Vec<&str> = self.nodes.iter().map(|n| n.name.as_str()).collect();
        let known = names.join(", ");
        let entry = self
            .nodes
            .iter_mut()
            .find(|n| n.name == node)
            .with_context(|| format!("the graph has no node `{node}` (it has {known})"))?;
        if entry.params.is_null() {
            entry.params = serde_yaml::Value::Mapping(Default::default());
        }
        let params =
            entry.params.as_mapping_mut().with_context(|| format!("node `{node}`: `params` is not a mapping"))?;
        params.insert(serde_yaml::Value::from(param), value);
        Ok(())
    }

    fn validate(&self) -> Result<()> {
        self.frames.validate().map_err(anyhow::Error::msg)?;
        if self.nodes.is_empty() {
            bail!("the graph has no nodes");
        }
        let mut names = BTreeSet::new();
        for node in &self.nodes {
            if !names.insert((&node.namespace, &node.name)) {
                bail!("node `{}` appears twice", node.name);
            }
            if let Some(rt) = &node.realtime {
                rt.validate().map_err(|e| anyhow::anyhow!("node `{}`: {e}", node.name))?;
            }
            if node.exec.is_empty() {
                bail!("node `{}`: `exec` is empty", node.name);
            }
            if !node.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                bail!("node `{}`: names are letters, digits and _", node.name);
            }
            if !(node.restart_backoff_s.is_finite() && (0.0..=60.0).contains(&node.restart_backoff_s)) {
                bail!("node `{}`: restart_backoff_s must be in [0, 60] s", node.name);
            }
        }
        let participants: usize = self.nodes.iter().map(|n| n.dds_participants).sum();
        if participants > MAX_PARTICIPANTS_PER_HOST {
            bail!(
                "the graph needs {participants} DDS participants, but RustDDS discovers only {MAX_PARTICIPANTS_PER_HOST} per host"
            );
        }
        self.dds.addresses().map_err(anyhow::Error::from)?;
        Ok(())
    }
}

/// The nearest folder above `path` that holds the project's `launch_configs/`: the project root
/// (nodes find urdf/, motions/ and policies/ relative to it).
pub(crate) fn project_root_above(path: &Path) -> Option<PathBuf> {
    path.ancestors()
        .skip(1)
        .find(|dir| dir.join("launch_configs/cyclonedds-loopback.xml").is_file())
        .map(Path::to_path_buf)
}

/// The project root the nodes run in: the one above the launch file.
fn repo_root(config_path: &Path) -> Result<PathBuf> {
    let absolute = std::fs::canonicalize(config_path).with_context(|| format!("{}", config_path.display()))?;
    project_root_above(&absolute)
        .with_context(|| format!("no folder above {} holds launch_configs/", absolute.display()))
}

fn resolve_program(program: &str, root: &Path) -> Result<PathBuf> {
    let this = std::env::current_exe().context("locating the abot binary")?;
    if program == "abot" {
        return Ok(this);
    }
    if program == "python" {
        let venv = root.join(".venv/bin/python");
        return Ok(if venv.exists() { venv } else { PathBuf::from("python3") });
    }
    if let Some(beside) = this.parent().map(|d| d.join(program)).filter(|p| p.is_file()) {
        return Ok(beside);
    }
    Ok(PathBuf::from(program))
}

struct Running {
    name: String,
    required: bool,
    child: Child,
    status: Option<ExitStatus>,
    /// Index of its entry in the config, its restarts (when), and when the next one is due.
    entry: usize,
    restarts: u32,
    restarted_at: Vec<Instant>,
    restart_at: Option<Instant>,
    /// The threads copying its output; joined at the end so a node's last words are printed.
    output: Vec<std::thread::JoinHandle<()>>,
}

fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        _ => "unknown status".into(),
    }
}

/// A node stopped on request ended well if it exited 0 or by the SIGINT/SIGTERM it was sent.
fn clean_after_stop(status: &ExitStatus) -> bool {
    status.success() || matches!(status.signal(), Some(libc::SIGINT) | Some(libc::SIGTERM))
}

fn forward_lines(
    name: String,
    width: usize,
    stream: impl Read + Send + 'static,
    to_stderr: bool,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            if to_stderr {
                eprintln!("[{name:<width$}] {line}");
            } else {
                println!("[{name:<width$}] {line}");
            }
        }
    })
}

/// What `abot launch` adds to a config from its command line.
#[derive(Default)]
pub struct LaunchOptions {
    /// Where params files and logs go (default runs/<graph>-<time>).
    pub run_dir: Option<PathBuf>,
    /// Record even if the config does not ask for it.
    pub force_record: bool,
    /// Only these topics (a regular expression) when recording.
    pub record_include: Option<String>,
    /// DDS Security with this keystore.
    pub keystore: Option<PathBuf>,
    /// `NODE.PARAM=VALUE` overrides of the config's node parameters (VALUE read as YAML).
    pub set: Vec<String>,
}

pub fn run(
    config_path: &Path,
    LaunchOptions { run_dir, force_record, record_include, keystore, set }: LaunchOptions,
) -> Result<ExitCode> {
    let mut config = LaunchConfig::load(config_path)?;
    for assignment in &set {
        config.set_param(assignment).with_context(|| format!("--set {assignment}"))?;
    }
    if let Some(keystore) = keystore {
        config.dds.security = Some(abot_runtime::dds::DdsSecurity { keystore, enclave: None });
    }
    if record_include.is_some() {
        config.record.include = record_include;
    }
    let root = repo_root(config_path)?;
    if let Some(security) = &mut config.dds.security {
        if security.keystore.is_relative() {
            security.keystore = root.join(&security.keystore);
        }
        if !security.keystore.join("enclaves/governance.p7s").is_file() {
            bail!(
                "dds.security.keystore {}: no keystore there (make it with `abot keystore create {}`)",
                security.keystore.display(),
                security.keystore.display()
            );
        }
        if security.enclave.is_some() {
            bail!("dds.security.enclave: each node's enclave is its name; leave it out of a launch config");
        }
    }
    let run_dir = match run_dir {
        Some(dir) => dir,
        None => {
            let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
            root.join("runs").join(format!("{}-{stamp}", config.graph))
        }
    };
    if config.record.enabled || force_record {
        let bag = run_dir.join("bag");
        println!("[launch] recording the graph into {}", bag.display());
        let mut params = serde_yaml::Mapping::new();
        params.insert("output".into(), bag.display().to_string().into());
        for (key, value) in [("include", &config.record.include), ("exclude", &config.record.exclude)] {
            if let Some(v) = value {
                params.insert(key.into(), v.clone().into());
            }
        }
        config.nodes.push(NodeEntry {
            name: "recorder".into(),
            namespace: String::new(),
            exec: vec!["abot".into(), "record".into()],
            required: false,
            use_sim_time: Some(false),
            realtime: None,
            dds_participants: 1,
            restart: Restart::Never,
            restart_backoff_s: default_backoff(),
            restart_limit: 0,
            params: serde_yaml::Value::Mapping(params),
        });
        config.validate()?;
    }
    let params_dir = run_dir.join("params");
    std::fs::create_dir_all(&params_dir).with_context(|| format!("creating {}", params_dir.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    }
    if !config.description.is_empty() {
        println!("[launch] {}", config.description.trim());
    }
    println!(
        "[launch] graph `{}`: {} nodes, ROS_DOMAIN_ID={}, DDS {}; run folder {}",
        config.graph,
        config.nodes.len(),
        std::env::var("ROS_DOMAIN_ID").unwrap_or_else(|_| "0".into()),
        if config.dds.is_loopback_only() { "on loopback only" } else { "on the configured networks" },
        run_dir.display()
    );
    let width = config.nodes.iter().map(|n| n.name.len()).max().unwrap_or(6).max(6);
    let mut running: Vec<Running> = Vec::new();
    let mut failure: Option<String> = None;
    for (entry, node) in config.nodes.iter().enumerate() {
        match start_node(node, &config, &root, &params_dir, width) {
            Ok((child, output)) => {
                println!("[launch] started {} pid={}", node.name, child.id());
                running.push(Running {
                    name: node.name.clone(),
                    required: node.required,
                    child,
                    status: None,
                    output,
                    entry,
                    restarts: 0,
                    restarted_at: Vec::new(),
                    restart_at: None,
                });
            }
            Err(e) => {
                failure = Some(format!("could not start `{}`: {e:#}", node.name));
                break;
            }
        }
    }
    // Supervise until asked to stop, a required node exits, or everything has exited.
    let mut required_finished_cleanly = false;
    while failure.is_none() && !stop.load(Ordering::SeqCst) {
        for r in running.iter_mut().filter(|r| r.status.is_none()) {
            if let Some(status) = r.child.try_wait()? {
                r.status = Some(status);
                println!("[launch] {} exited ({})", r.name, describe(&status));
                let node = &config.nodes[r.entry];
                let recent = r.recent_restarts();
                if node.restart == Restart::OnFailure && !status.success() && recent < node.restart_limit {
                    let backoff = node.restart_backoff_s * f64::from(1u32 << recent.min(3));
                    r.restart_at = Some(Instant::now() + Duration::from_secs_f64(backoff));
                    eprintln!(
                        "[launch] WARN {} failed ({}): restart {} of {} within {} s, in {backoff:.1} s",
                        r.name,
                        describe(&status),
                        recent + 1,
                        node.restart_limit,
                        RESTART_WINDOW.as_secs()
                    );
                } else if node.restart == Restart::OnFailure && !status.success() {
                    eprintln!(
                        "[launch] ERROR {} failed ({}) after {recent} restarts within {} s: not restarting it",
                        r.name,
                        describe(&status),
                        RESTART_WINDOW.as_secs()
                    );
                    if r.required {
                        failure = Some(format!("required node `{}` failed ({})", r.name, describe(&status)));
                    }
                } else if r.required && !status.success() {
                    failure = Some(format!("required node `{}` failed ({})", r.name, describe(&status)));
                } else if r.required {
                    required_finished_cleanly = true;
                }
            }
        }
        for r in running.iter_mut().filter(|r| r.restart_at.is_some_and(|at| Instant::now() >= at)) {
            r.restart_at = None;
            r.restarts += 1;
            r.restarted_at.push(Instant::now());
            match start_node(&config.nodes[r.entry], &config, &root, &params_dir, width) {
                Ok((child, output)) => {
                    eprintln!("[launch] WARN restarted {} pid={} (restart {})", r.name, child.id(), r.restarts);
                    r.child = child;
                    r.status = None;
                    r.output.extend(output);
                }
                Err(e) if r.required => failure = Some(format!("could not restart `{}`: {e:#}", r.name)),
                Err(e) => eprintln!("[launch] ERROR could not restart {}: {e:#}: leaving it down", r.name),
            }
        }
        let restarting = running.iter().any(|r| r.restart_at.is_some());
        if required_finished_cleanly || (!restarting && running.iter().all(|r| r.status.is_some())) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let stopping_on_request = stop.load(Ordering::SeqCst);
    shutdown(&mut running, Duration::from_secs_f64(config.shutdown_timeout_s));
    for r in &mut running {
        for handle in r.output.drain(..) {
            let _ = handle.join();
        }
    }
    let unclean: Vec<String> = running
        .iter()
        .filter(|r| r.status.is_some_and(|s| !clean_after_stop(&s)))
        .map(|r| format!("{} ({})", r.name, describe(&r.status.unwrap())))
        .collect();
    if let Some(reason) = failure {
        eprintln!("[launch] graph failed: {reason}");
        return Ok(ExitCode::FAILURE);
    }
    if !unclean.is_empty() {
        eprintln!("[launch] graph failed: nodes did not stop cleanly: {}", unclean.join(", "));
        return Ok(ExitCode::FAILURE);
    }
    println!("[launch] graph stopped{}", if stopping_on_request { " on request" } else { "" });
    Ok(ExitCode::SUCCESS)
}

type Output = Vec<std::thread::JoinHandle<()>>;

fn start_node(
    node: &NodeEntry,
    config: &LaunchConfig,
    root: &Path,
    params_dir: &Path,
    width: usize,
) -> Result<(Child, Output)> {
    let file = NodeFile {
        name: node.name.clone(),
        namespace: node.namespace.clone(),
        use_sim_time: node.use_sim_time.unwrap_or(config.use_sim_time),
        dds: config.dds.clone(),
        frames: config.frames.clone(),
        realtime: node.realtime.clone(),
        params: node.params.clone(),
    };
    let params_path = params_dir.join(format!("{}.yaml", node.name));
    std::fs::write(&params_path, serde_yaml::to_string(&file)?)
        .with_context(|| format!("{}", params_path.display()))?;
    let program = resolve_program(&node.exec[0], root)?;
    let mut command = Command::new(&program);
    command.args(&node.exec[1..]).arg("--params").arg(&params_path).current_dir(root);
    command.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    if config.dds.is_loopback_only() {
        // The Python side is pinned to loopback by its DDS stacks' own config files: the sim
        // (rclpy, Fast DDS) by ROS 2's discovery range and a profile, cyclonedds by its URI.
        let configs = root.join("launch_configs");
        command.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
        command.env("FASTDDS_DEFAULT_PROFILES_FILE", configs.join("fastdds-loopback.xml"));
        command.env("CYCLONEDDS_URI", format!("file://{}", configs.join("cyclonedds-loopback.xml").display()));
    }
    command.env("PYTHONUNBUFFERED", "1");
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        command.pre_exec(|| {
            // Own process group, so a terminal's Ctrl-C reaches the launcher, which stops nodes in order.
            libc::setpgid(0, 0);
            // Nodes must not outlive a launcher that was killed.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let mut child = command.spawn().with_context(|| format!("running {}", program.display()))?;
    let output = vec![
        forward_lines(node.name.clone(), width, child.stdout.take().unwrap(), false),
        forward_lines(node.name.clone(), width, child.stderr.take().unwrap(), true),
    ];
    Ok((child, output))
}

/// SIGINT to every live node (its whole process group), then SIGKILL after the timeout.
fn shutdown(running: &mut [Running], timeout: Duration) {
    for r in running.iter().filter(|r| r.status.is_none()) {
        // SAFETY: plain kill(2) on the group we created for this child.
        unsafe { libc::kill(-(r.child.id() as i32), libc::SIGINT) };
    }
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline && running.iter().any(|r| r.status.is_none()) {
        for r in running.iter_mut().filter(|r| r.status.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                println!("[launch] {} stopped ({})", r.name, describe(&status));
                r.status = Some(status);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for r in running.iter_mut().filter(|r| r.status.is_none()) {
        eprintln!("[launch] {} did not stop within {:.1} s: killing it", r.name, timeout.as_secs_f64());
        // SAFETY: as above.
        unsafe { libc::kill(-(r.child.id() as i32), libc::SIGKILL) };
        r.status = r.child.wait().ok();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(node: &str) -> Result<LaunchConfig> {
        let text = format!("graph: g\nnodes:\n  - {{name: a, exec: [a]{node}}}\n");
        let config: LaunchConfig = serde_yaml::from_str(&text)?;
        config.validate()?;
        Ok(config)
    }

    #[test]
    fn set_overrides_a_node_parameter_with_a_yaml_value_and_names_a_missing_node() {
        let mut c = config(", params: {backend: gait}").unwrap();
        c.set_param("a.backend=onnx").unwrap();
        c.set_param("a.speeds=[0.5, 1]").unwrap();
        assert_eq!(c.nodes[0].params["backend"], serde_yaml::Value::from("onnx"));
        assert_eq!(c.nodes[0].params["speeds"][1], serde_yaml::Value::from(1));
        let err = format!("{:#}", c.set_param("b.backend=onnx").unwrap_err());
        assert!(err.contains("no node `b`") && err.contains("it has a"), "{err}");
        assert!(c.set_param("a.backend").is_err() && c.set_param("backend=onnx").is_err());
        let mut bare = config("").unwrap();
        bare.set_param("a.x=1").unwrap();
        assert_eq!(bare.nodes[0].params["x"], serde_yaml::Value::from(1));
    }

    #[test]
    fn the_restart_policy_is_read_and_checked() {
        let never = config("").unwrap();
        assert_eq!(never.nodes[0].restart, Restart::Never);
        let restarted = config(", restart: on-failure, restart_backoff_s: 0.2, restart_limit: 3").unwrap();
        let node = &restarted.nodes[0];
        assert_eq!((node.restart, node.restart_backoff_s, node.restart_limit), (Restart::OnFailure, 0.2, 3));
        assert!(config(", restart: always").is_err(), "an unknown policy");
        let error = config(", restart: on-failure, restart_backoff_s: -1").unwrap_err();
        assert!(error.to_string().contains("restart_backoff_s"), "{error}");
    }

    #[test]
    fn every_shipped_launch_config_loads_and_the_robot_one_runs_the_bridge_at_real_time_priority() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch_configs");
        let mut graphs = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            // Launch configs name their graph and nodes (the state graph and DDS files do not).
            if path.extension().is_some_and(|e| e == "yaml") && text.lines().any(|l| l.starts_with("nodes:")) {
                graphs.push(LaunchConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display())));
            }
        }
        let robot = graphs.iter().find(|g| g.graph == "robot").expect("launch_configs/robot.yaml");
        assert!(!robot.dds.is_loopback_only(), "the robot's network, not loopback");
        assert!(robot.nodes.iter().all(|n| n.name != "mujoco_sim"), "no sim on the robot");
        let bridge = robot.nodes.iter().find(|n| n.name == "motor_bridge").unwrap();
        let rt = bridge.realtime.as_ref().expect("the bridge's real-time settings");
        let others = robot.nodes.iter().filter(|n| n.name != "motor_bridge");
        assert!(others.filter_map(|n| n.realtime.as_ref()?.priority).all(|p| p < rt.priority.unwrap()));
        assert!(rt.lock_memory && rt.cpu.is_some());
        // The sim graphs ask for none.
        assert!(graphs.iter().filter(|g| g.graph != "robot").all(|g| g.nodes.iter().all(|n| n.realtime.is_none())));
        let bad = config(", realtime: {priority: 200}").unwrap_err();
        assert!(format!("{bad:#}").contains("1..=99"), "{bad:#}");
    }
}
