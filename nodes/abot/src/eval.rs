//! `abot eval locomotion`: the report's locomotion protocols run on the lockstep sim graph
//! (launch_configs/sim_walk.yaml), graded on `/sim/ground_truth` (which no node of the graph
//! reads), printed beside the report's own numbers.
//!
//! - Robust baseline (report §5.3.1, Table 5): velocity commands × payload 0/2/4 kg × lateral CoM
//!   −5/0/+5 cm, each run with one standardized lateral impulse → velocity error, fall rate,
//!   recovery time.
//! - Omnidirectional tracking (§5.3.2, Table 9): forward 40 m at 1.0 m/s, lateral 5 m, backward
//!   5 m at −1.0 m/s → position deviation and heading drift.

use abot_msgs::topics;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode};
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState};
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_runtime::dds::DomainLease;
use abot_runtime::time::{from_ros_time, to_ros_time, Nanos};
use abot_runtime::{qos, NodeFile, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{bail, Context, Result};
use nalgebra::{Vector2, Vector3};
use serde_yaml::Value;

pub(crate) const SEC: Nanos = 1_000_000_000;
pub(crate) const BASE_CONFIG: &str = "launch_configs/sim_walk.yaml";
/// Scripted by stamp, so every run starts walking at the same sim instant.
const STAND_AT: Nanos = SEC;
pub(crate) const WALK_AT: Nanos = 4 * SEC;
/// Walking is judged from here (the command ramps up and the gait settles first).
pub(crate) const SETTLED_AT: Nanos = 6 * SEC;

/// The standardized lateral impulse: 40 N to the left for 0.2 s (8 N·s, about 0.5 m/s of sideways
/// velocity change for Tutu's 15 kg), at this sim time.
const PUSH_AT: Nanos = 9 * SEC;
const PUSH_FORCE_N: f64 = 40.0;
const PUSH_DURATION_S: f64 = 0.2;
const ROBUST_END: Nanos = 14 * SEC;
/// The motor bridge's `target_rate_factor` in the graphs that run the locomotion student: its
/// position targets carry its torque, which the default ramp delays (policies/locomotion_student).
pub(crate) const STUDENT_TARGET_RATE_FACTOR: f64 = 1.2;
/// The gait's cycle (launch config `gait_period_s`), the window of the averaged velocity.
const GAIT_CYCLE: Nanos = 400_000_000;

/// One ground-truth sample (the grading's own type, shared with the tests).
pub(crate) type Sample = abot_metrics::GroundTruth;

/// What one run recorded.
pub(crate) struct Run {
    pub samples: Vec<Sample>,
    pub recovered_by_arbiter: bool,
    /// The arbiter's state changes: (sim time, state, reason).
    pub transitions: Vec<(Nanos, String, String)>,
}

/// Tipped or down once walking was asked for.
fn is_fall(s: &Sample) -> bool {
    s.time >= WALK_AT && abot_metrics::is_fall(s)
}

impl Run {
    /// A fall: tipped, down, or the arbiter's recovery.
    pub fn fell(&self) -> bool {
        self.recovered_by_arbiter || self.samples.iter().any(is_fall)
    }
}

/// The checkout this `abot` belongs to: the project root above the running binary
/// (`target/<profile>/abot`), so that a checkout moved or copied after its build uses its own
/// configs and sources, not the ones where it was built (cargo does not rebuild a moved checkout);
/// else, with the target folder elsewhere, the one it was built in.
pub(crate) fn repo_root() -> PathBuf {
    static ROOT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    ROOT.get_or_init(|| {
        std::env::current_exe()
            .ok()
            .and_then(|exe| crate::launch::project_root_above(&exe))
            .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."))
    })
    .clone()
}

/// A launch config read for editing (its nodes' params changed, nodes left out), then written
/// under runs/, where `abot launch` finds the project root.
pub(crate) struct LaunchConfig {
    base: String,
    doc: Value,
}

impl LaunchConfig {
    pub fn load(base: &str) -> Result<LaunchConfig> {
        let text = std::fs::read_to_string(repo_root().join(base)).context(base.to_string())?;
        Ok(LaunchConfig { base: base.to_string(), doc: serde_yaml::from_str(&text)? })
    }

    fn nodes(&mut self) -> Result<&mut Vec<Value>> {
        self.doc.get_mut("nodes").and_then(Value::as_sequence_mut).context("config without nodes")
    }

    /// The `params` of node `node`.
    pub fn params_mut(&mut self, node: &str) -> Result<&mut serde_yaml::Mapping> {
        let base = self.base.clone();
        let entry = self
            .nodes()?
            .iter_mut()
            .find(|n| n.get("name").and_then(Value::as_str) == Some(node))
            .with_context(|| format!("{base} has no node {node}"))?;
        entry.get_mut("params").and_then(Value::as_mapping_mut).with_context(|| format!("{node} without params"))
    }

    /// Sets `params` (key, value) of node `node`.
    pub fn set(&mut self, node: &str, params: &[(&str, Value)]) -> Result<&mut LaunchConfig> {
        let map = self.params_mut(node)?;
        for (key, value) in params {
            map.insert(Value::from(*key), value.clone());
        }
        Ok(self)
    }

    /// Leaves node `node` out of the graph.
    pub fn remove_node(&mut self, node: &str) -> Result<()> {
        self.nodes()?.retain(|n| n.get("name").and_then(Value::as_str) != Some(node));
        Ok(())
    }

    pub fn write(&self, path: PathBuf) -> Result<PathBuf> {
        std::fs::write(&path, serde_yaml::to_string(&self.doc)?)?;
        Ok(path)
    }
}

/// `base` (a launch config) with extra parameters for its node `node`, written to `path` (under
/// runs/, where `abot launch` finds the project root).
pub(crate) fn config_with_params(base: &str, node: &str, path: PathBuf, params: &[(&str, Value)]) -> Result<PathBuf> {
    LaunchConfig::load(base)?.set(node, params)?.write(path)
}

pub(crate) fn launch(config: &Path, run_dir: &Path, domain: u16) -> Result<Child> {
    crate::bench::launch_quietly(config, run_dir, domain)
}

/// An evaluation's own DDS participant on a domain of its own, where it launches the graph it
/// grades. The participant comes first, so it has discovered the graph by the time the sim's
/// clock runs.
pub(crate) struct EvalDomain {
    pub shell: Shell,
    lease: DomainLease,
}

impl EvalDomain {
    pub fn open() -> Result<EvalDomain> {
        let lease = DomainLease::acquire()?;
        let mut setup = NodeSetup::from_node_file(NodeFile::loopback("abot_eval"))?;
        setup.domain = lease.domain;
        Ok(EvalDomain { shell: Shell::start(&setup)?, lease })
    }

    /// Launches `config` on this domain, its logs in `run_dir`.
    pub fn launch(&self, config: &Path, run_dir: &Path) -> Result<Child> {
        launch(config, run_dir, self.lease.domain)
    }
}

/// One turn of a scripted forward walk's loop: `/cmd_vel` at `speed` once `now` (sim time)
/// reaches `next_cmd`, then every 50 ms of sim time; an error once the sim has not advanced for
/// 30 s of wall time (`last_progress`: when a sample last came); then a 1 ms nap.
pub(crate) fn pace_walk(
    cmd_vel: &mut Publisher<Twist>,
    speed: f64,
    now: Nanos,
    next_cmd: &mut Nanos,
    last_progress: Instant,
) -> Result<()> {
    if now >= *next_cmd {
        let mut t = Twist::default();
        t.linear.x = speed;
        cmd_vel.publish(t);
        *next_cmd = now + SEC / 20;
    }
    if last_progress.elapsed() > Duration::from_secs(30) {
        bail!("the sim stalled at {:.2} s", now as f64 / 1e9);
    }
    std::thread::sleep(Duration::from_millis(1));
    Ok(())
}

/// A skill request stamped with the sim time it is for.
pub(crate) fn skill_at(skill: &str, at: Nanos) -> BehaviorCommand {
    let mut c = BehaviorCommand { skill: skill.into(), ..Default::default() };
    c.header.stamp = to_ros_time(at);
    c
}

/// Waits for the graph ([`wait_for_graph`]), then sends the stamped script of skill requests.
pub(crate) fn start_script(
    graph: &mut Child,
    states: &mut Subscription<BehaviorState>,
    skills: &mut Publisher<BehaviorCommand>,
    script: impl IntoIterator<Item = BehaviorCommand>,
) -> Result<()> {
    wait_for_graph(graph, states)?;
    for c in script {
        skills.publish(c);
    }
    Ok(())
}

/// Stops a graph started by [`launch`] (SIGINT to its launcher) and waits for it.
pub(crate) fn stop_graph(graph: &mut Child) {
    // SAFETY: SIGINT to the launcher we started.
    unsafe { libc::kill(graph.id() as i32, libc::SIGINT) };
    let _ = graph.wait();
}

/// Waits until the graph's arbiter speaks (its latched state), early enough in sim time for the
/// stamped script to run as written; fails if the graph exits or never comes up.
pub(crate) fn wait_for_graph(graph: &mut Child, states: &mut Subscription<BehaviorState>) -> Result<()> {
    let started = Instant::now();
    loop {
        if let Some(status) = graph.try_wait()? {
            bail!("the graph exited ({status}) before it came up");
        }
        if started.elapsed() > Duration::from_secs(60) {
            bail!("the graph did not come up within 60 s");
        }
        if let Some(first) = states.try_take() {
            let at = from_ros_time(&first.header.stamp);
            if at > STAND_AT / 2 {
                bail!("the sim ran to {:.2} s before the graph was ready to be scripted", at as f64 / 1e9);
            }
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Runs one scenario: stand, walk, `(vx, vy, wz)` on /cmd_vel at 20 Hz of sim time until `end`.
fn run_scenario(config: &Path, run_dir: &Path, command: Vector3<f64>, end: Nanos) -> Result<Run> {
    run_schedule(config, run_dir, &move |_| Some(command), end)
}

/// Like [`run_scenario`] with the command a function of sim time (None: send nothing, as a planner
/// that went quiet); stops early once the robot fell.
pub(crate) fn run_schedule(config: &Path, run_dir: &Path, schedule: &Schedule, end: Nanos) -> Result<Run> {
    run_schedule_until(config, run_dir, schedule, end, true)
}

/// [`run_schedule`], optionally on to `end` after a fall (to see where the robot ends up).
pub(crate) fn run_schedule_until(
    config: &Path,
    run_dir: &Path,
    schedule: &Schedule,
    end: Nanos,
    stop_on_fall: bool,
) -> Result<Run> {
    let mut domain = EvalDomain::open()?;
    let mut graph = domain.launch(config, run_dir)?;
    let result = drive(&mut domain.shell, &mut graph, schedule, end, stop_on_fall);
    stop_graph(&mut graph);
    if let Ok(run) = &result {
        let lines: Vec<String> =
            run.transitions.iter().map(|(t, s, r)| format!("{:.2} {s} ({r})", *t as f64 / 1e9)).collect();
        std::fs::write(run_dir.join("transitions.txt"), lines.join("\n") + "\n")?;
    }
    result
}

/// The /cmd_vel a scenario sends at a sim time, if any.
pub(crate) type Schedule = dyn Fn(Nanos) -> Option<Vector3<f64>>;

fn drive(shell: &mut Shell, graph: &mut Child, schedule: &Schedule, end: Nanos, stop_on_fall: bool) -> Result<Run> {
    let node = &mut shell.node;
    let mut truth = Subscription::<Odometry>::new(node, topics::GROUND_TRUTH.name, qos::sensor())?;
    let mut states = Subscription::<BehaviorState>::new(node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut skills = Publisher::<BehaviorCommand>::new(node, topics::BEHAVIOR_COMMAND.name, qos::ros_default())?;
    let mut cmd_vel = Publisher::<Twist>::new(node, topics::CMD_VEL.name, qos::ros_default())?;

    // Wait for the arbiter (its latched state) and let it discover our writer, then script the
    // stand-up and the switch to walking by stamp.
    start_script(graph, &mut states, &mut skills, [skill_at("stand", STAND_AT), skill_at("walk", WALK_AT)])?;
    let mut run = Run { samples: Vec::new(), recovered_by_arbiter: false, transitions: Vec::new() };
    let mut next_cmd: Nanos = 0;
    let mut last_progress = Instant::now();
    let mut now: Nanos = 0;
    // Run::fell() as the samples come in (checking every sample every loop is quadratic).
    let mut fell = false;
    while now < end {
        for odom in truth.drain() {
            now = from_ros_time(&odom.header.stamp);
            let s = Sample::from_odometry(&odom);
            fell |= is_fall(&s);
            run.samples.push(s);
            last_progress = Instant::now();
        }
        for s in states.drain() {
            run.recovered_by_arbiter |= s.state.starts_with("recovery");
            if run.transitions.last().is_none_or(|(_, state, reason)| *state != s.state || *reason != s.reason) {
                run.transitions.push((from_ros_time(&s.header.stamp), s.state.clone(), s.reason.clone()));
            }
        }
        // Commands from the scripted `walk` on (the graph's cmd_vel_skill would otherwise start the
        // walk on /cmd_vel as soon as the robot stands, before the protocol's instant).
        if now >= next_cmd && now >= WALK_AT {
            if let Some(command) = schedule(now) {
                let mut twist = Twist::default();
                (twist.linear.x, twist.linear.y, twist.angular.z) = (command.x, command.y, command.z);
                cmd_vel.publish(twist);
            }
            next_cmd = now + 50_000_000;
        }
        if stop_on_fall && (fell || run.recovered_by_arbiter) {
            break;
        }
        if last_progress.elapsed() > Duration::from_secs(30) {
            bail!("the sim stalled at {:.2} s", now as f64 / 1e9);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(run)
}

/// A one-line progress bar on stderr.
pub(crate) fn progress(done: usize, total: usize, what: &str) {
    let width = 30;
    let filled = done * width / total.max(1);
    eprint!("\r[{}{}] {done}/{total} {what:<60}", "#".repeat(filled), ".".repeat(width - filled));
    let _ = std::io::stderr().flush();
    if done == total {
        eprintln!();
    }
}

pub(crate) use abot_metrics::mean;

/// Robust-baseline metrics of one run.
struct Robust {
    velocity_error: f64,
    fell: bool,
    recovery_s: Option<f64>,
}

fn grade_robust(run: &Run, command: Vector3<f64>) -> Robust {
    let push_end = PUSH_AT + (PUSH_DURATION_S * 1e9) as Nanos;
    // Velocity error: planar |v − v_cmd| while walking undisturbed (before the push, and from
    // 2 s after it).
    let undisturbed = run
        .samples
        .iter()
        .filter(|s| s.time >= SETTLED_AT && (s.time < PUSH_AT || s.time >= push_end + 2 * SEC) && s.time < ROBUST_END);
    let velocity_error = mean(undisturbed.map(|s| (s.velocity_body.xy() - command.xy()).norm()));
    // Recovery: averaged over one gait cycle (the trot's own sway is not a disturbance), back
    // within 0.15 m/s of the command and 10 deg of level for 0.5 s.
    let recovery = abot_metrics::Recovery { window: GAIT_CYCLE, tolerance: 0.15, max_tilt_deg: 10.0, hold: SEC / 2 };
    let recovery_s = if run.fell() { None } else { recovery.time(&run.samples, push_end, command.xy()) };
    Robust { velocity_error, fell: run.fell(), recovery_s }
}

/// Omnidirectional-tracking metrics of the walk from `WALK_AT` (deviation, heading drift, covered).
fn grade_tracking(run: &Run, direction: Vector2<f64>, distance: f64) -> (f64, f64, f64) {
    let walking: Vec<Sample> = run.samples.iter().filter(|s| s.time >= WALK_AT).copied().collect();
    let t = abot_metrics::line_tracking(&walking, direction, distance);
    (t.deviation, t.heading_drift, t.covered)
}

/// One profile of Table 9 as run.
struct Tracked {
    label: String,
    distance: f64,
    covered: f64,
    deviation: f64,
    drift: f64,
    fell: bool,
    /// The report's (position deviation, heading drift).
    report: (f64, f64),
}

/// Tables 5 and 9 as one backend ran them.
struct Tables {
    /// ((speed, payload, lateral CoM), grades) per Table 5 run.
    robust: Vec<((f64, f64, f64), Robust)>,
    tracking: Vec<Tracked>,
    /// (run, time, command, body velocity) for the velocity plot.
    velocity_rows: Vec<(String, Nanos, Vector3<f64>, Vector3<f64>)>,
}

impl Tables {
    fn velocity_error(&self) -> f64 {
        mean(self.robust.iter().map(|(_, r)| r.velocity_error))
    }
    fn fall_rate(&self) -> f64 {
        100.0 * self.robust.iter().filter(|(_, r)| r.fell).count() as f64 / self.robust.len() as f64
    }
    fn recovery(&self) -> f64 {
        mean(self.robust.iter().filter_map(|(_, r)| r.recovery_s))
    }
    fn fell(&self) -> bool {
        self.robust.iter().any(|(_, r)| r.fell) || self.tracking.iter().any(|t| t.fell)
    }
}

/// Runs Table 5's grid and Table 9's profiles on the graph `base`; `tag` prefixes the run names
/// (and the progress lines) when two backends share a folder.
fn tables(base: &str, tag: &str, quick: bool, configs: &Path, work: &Path) -> Result<Tables> {
    // --- Robust baseline ---
    let speeds: &[f64] = if quick { &[0.5] } else { &[0.3, 0.6] };
    let payloads: &[f64] = if quick { &[0.0, 4.0] } else { &[0.0, 2.0, 4.0] };
    let coms: &[f64] = if quick { &[-0.05, 0.05] } else { &[-0.05, 0.0, 0.05] };
    let mut grid = Vec::new();
    for &v in speeds {
        for &payload in payloads {
            for &com in coms {
                grid.push((v, payload, com));
            }
        }
    }
    let mut robust = Vec::new();
    let mut velocity_rows = Vec::new();
    for (k, &(v, payload, com)) in grid.iter().enumerate() {
        let name = format!("{tag}robust_v{v}_m{payload}_c{com}");
        progress(k, grid.len(), &format!("{tag}robust: v {v} m/s, payload {payload} kg, CoM {:+.0} cm", com * 100.0));
        let push = serde_yaml::from_str::<Value>(&format!(
            "[{{t: {}, force: [0.0, {PUSH_FORCE_N}, 0.0], duration: {PUSH_DURATION_S}}}]",
            PUSH_AT as f64 / 1e9
        ))?;
        let config = config_with_params(
            base,
            "mujoco_sim",
            configs.join(format!("{name}.yaml")),
            &[
                ("payload_kg", Value::from(payload)),
                ("com_offset", serde_yaml::from_str(&format!("[0.0, {com}, 0.0]"))?),
                ("pushes", push),
            ],
        )?;
        let command = Vector3::new(v, 0.0, 0.0);
        let run = run_scenario(&config, &work.join(&name), command, ROBUST_END)?;
        if k == 0 {
            velocity_rows.extend(run.samples.iter().map(|s| (name.clone(), s.time, command, s.velocity_body)));
        }
        robust.push(((v, payload, com), grade_robust(&run, command)));
    }
    progress(grid.len(), grid.len(), &format!("{tag}robust: done"));

    // --- Omnidirectional tracking ---
    // Each profile at the report's speed, or at the robot's envelope limit where that is lower
    // (urdf/tutu.yaml: lateral 0.5 m/s, backward 0.7 m/s, where the report uses 1.0).
    let envelope = abot_robot::profile::RobotProfile::from_file(repo_root().join("urdf/tutu.yaml"))
        .map_err(anyhow::Error::msg)?
        .command_envelope;
    let (forward, lateral, backward) =
        (envelope.max_forward.min(1.0), envelope.max_lateral.min(1.0), envelope.max_backward.min(1.0));
    let label = |axis: &str, v: f64, report: f64| {
        if v == report.abs() {
            format!("{axis} = {report:.1})")
        } else {
            format!("{axis} = {:.1}; report: {report:.1})", v * report.signum())
        }
    };
    let profiles = [
        (
            format!("Forward walk ({}", label("v_x", forward, 1.0)),
            Vector3::new(forward, 0.0, 0.0),
            40.0,
            forward,
            (1.08, 0.13),
        ),
        (
            format!("Pure lateral ({}", label("v_y", lateral, 1.0)),
            Vector3::new(0.0, lateral, 0.0),
            5.0,
            lateral,
            (0.31, 0.04),
        ),
        (
            format!("Pure backward ({}", label("v_x", backward, -1.0)),
            Vector3::new(-backward, 0.0, 0.0),
            5.0,
            backward,
            (0.21, 0.16),
        ),
    ];
    let profiles = if quick { &profiles[1..] } else { &profiles[..] };
    let mut tracking = Vec::new();
    for (k, (label, command, distance, speed, report)) in profiles.iter().enumerate() {
        progress(k, profiles.len(), &format!("{tag}tracking: {label}"));
        let name = format!("{tag}tracking_{k}");
        let config = config_with_params(base, "mujoco_sim", configs.join(format!("{name}.yaml")), &[])?;
        let end = SETTLED_AT + ((distance / speed + 3.0) * 1e9) as Nanos;
        let run = run_scenario(&config, &work.join(&name), *command, end)?;
        velocity_rows.extend(run.samples.iter().map(|s| (label.to_string(), s.time, *command, s.velocity_body)));
        let (deviation, drift, covered) = grade_tracking(&run, command.xy().normalize(), *distance);
        tracking.push(Tracked {
            label: label.clone(),
            distance: *distance,
            covered,
            deviation,
            drift,
            fell: run.fell(),
            report: *report,
        });
    }
    progress(profiles.len(), profiles.len(), &format!("{tag}tracking: done"));

    Ok(Tables { robust, tracking, velocity_rows })
}

pub struct EvalOptions {
    pub quick: bool,
    pub out: Option<PathBuf>,
    /// `all`, `envelope` or `tables`.
    pub part: String,
    pub sequences: u64,
    pub sequence_minutes: f64,
    /// Shoves per fault response (seeds 1..=N).
    pub fault_seeds: u64,
    /// The runner's backend (`gait`, or `onnx` with `policy`).
    pub backend: String,
    pub policy: Option<PathBuf>,
}

pub fn locomotion(options: EvalOptions) -> Result<ExitCode> {
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    // Scenario configs and run folders live under runs/ (where `abot launch` finds the project
    // root); the results go to --out, by default the same folder.
    let work = repo_root().join(format!("runs/eval-locomotion-{stamp}"));
    let configs = work.join("configs");
    std::fs::create_dir_all(&configs)?;
    let out = options.out.unwrap_or_else(|| work.clone());
    std::fs::create_dir_all(&out)?;
    let abs_out = std::fs::canonicalize(&out)?;
    let backend = options.backend.as_str();
    let base = match (backend, &options.policy) {
        ("gait", None) => BASE_CONFIG.to_string(),
        ("onnx", policy) => {
            // Without --policy the runner's own default (the shipped student).
            let mut params = vec![("backend", Value::from("onnx"))];
            if let Some(policy) = policy {
                let path = std::fs::canonicalize(policy).with_context(|| format!("--policy {}", policy.display()))?;
                params.push(("policy", Value::from(path.to_string_lossy().as_ref())));
            }
            let mut config = LaunchConfig::load(BASE_CONFIG)?;
            config.set("perceptive_locomotion", &params)?;
            // The bridge the student was trained behind (policies/train/student.py, BRIDGE).
            config.set("motor_bridge", &[("target_rate_factor", Value::from(STUDENT_TARGET_RATE_FACTOR))])?;
            config.write(configs.join("base.yaml"))?.to_string_lossy().into_owned()
        }
        ("gait", Some(_)) => bail!("--policy is for `--backend onnx`"),
        (other, _) => bail!("--backend `{other}`: one of gait, onnx"),
    };
    let runner = match &options.policy {
        Some(p) => format!("{backend} backend, {}", p.display()),
        None if backend == "onnx" => "onnx backend, its default policy".to_string(),
        None => format!("{backend} backend"),
    };
    println!("abot eval locomotion: lockstep sim, graph {BASE_CONFIG} ({runner}), results in {}", abs_out.display());
    let base = base.as_str();

    let part = options.part.as_str();
    if !["all", "envelope", "tables", "faults"].contains(&part) {
        bail!("--part `{part}`: one of all, envelope, tables, faults");
    }
    let mut held = true;
    // --- Fault response: shoves that trip the tilt guard, every response on the same seeds ---
    if part == "all" || part == "faults" {
        let seeds: Vec<u64> = if options.quick { vec![1, 2] } else { (1..=options.fault_seeds).collect() };
        let responses = crate::eval_faults::responses();
        let trials = crate::eval_faults::compare(base, &responses, &seeds, &configs, &work)?;
        held &= crate::eval_faults::report(&responses, &trials, &abs_out)?;
    }
    if part == "faults" {
        return Ok(if held { ExitCode::SUCCESS } else { ExitCode::FAILURE });
    }
    // --- Command envelope: a grid over it, and random command sequences ---
    if part == "all" || part == "envelope" {
        let cells = crate::eval_envelope::grid(base, options.quick, &configs, &work)?;
        let (seeds, length) = if options.quick {
            (vec![1], 30 * SEC)
        } else {
            ((1..=options.sequences).collect(), (options.sequence_minutes * 60e9) as Nanos)
        };
        let sequences = crate::eval_envelope::sequences(base, &seeds, length, &configs, &work)?;
        held &= crate::eval_envelope::report(&cells, &sequences, &abs_out)?;
    }
    if part != "all" && part != "tables" {
        return Ok(if held { ExitCode::SUCCESS } else { ExitCode::FAILURE });
    }

    let ours = tables(base, "", options.quick, &configs, &work)?;
    // A learned backend is printed beside its teacher, run on the same protocol in the same session.
    let teacher =
        if backend == "gait" { None } else { Some(tables(BASE_CONFIG, "teacher_", options.quick, &configs, &work)?) };

    // --- Report ---
    let teacher_label = "teacher (gait)";
    println!();
    println!(
        "Robust baseline (report Table 5, §5.3.1): {} runs, each with a {PUSH_FORCE_N} N x {PUSH_DURATION_S} s lateral push",
        ours.robust.len()
    );
    let fall = |r: &Robust| if r.fell { "yes" } else { "no" };
    let recovery = |r: &Robust| r.recovery_s.map_or("-".into(), |s| format!("{s:.2}"));
    println!(
        "  {:<8} {:>8} {:>8} | {:>12} {:>6} {:>10}{}",
        "v (m/s)",
        "payload",
        "CoM y",
        "vel err m/s",
        "fall",
        "recovery s",
        if teacher.is_some() { format!(" | {teacher_label}: vel err, fall, recovery") } else { String::new() }
    );
    for (k, ((v, payload, com), r)) in ours.robust.iter().enumerate() {
        let beside = teacher.as_ref().map_or(String::new(), |t| {
            let r = &t.robust[k].1;
            format!(" | {:>12.3} {:>6} {:>10}", r.velocity_error, fall(r), recovery(r))
        });
        println!(
            "  {v:<8.1} {:>6.0}kg {:>6.0}cm | {:>12.3} {:>6} {:>10}{beside}",
            payload,
            com * 100.0,
            r.velocity_error,
            fall(r),
            recovery(r)
        );
    }
    let recovered = ours.robust.iter().filter(|(_, r)| r.recovery_s.is_some()).count();
    let column = |f: &dyn Fn(&Tables) -> String| teacher.as_ref().map_or(String::new(), |t| format!(" {:>22}", f(t)));
    println!();
    println!(
        "  {:<22} {:>22}{} {:>30}",
        "",
        format!("ours ({backend} backend)"),
        column(&|_| teacher_label.to_string()),
        "report (Barlow + explicit)"
    );
    println!(
        "  {:<22} {:>22.3}{} {:>30}",
        "velocity error (m/s)",
        ours.velocity_error(),
        column(&|t| format!("{:.3}", t.velocity_error())),
        "0.14"
    );
    println!(
        "  {:<22} {:>22.1}{} {:>30}",
        "fall rate (%)",
        ours.fall_rate(),
        column(&|t| format!("{:.1}", t.fall_rate())),
        "0"
    );
    println!(
        "  {:<22} {:>22.2}{} {:>30}",
        "recovery time (s)",
        ours.recovery(),
        column(&|t| format!("{:.2}", t.recovery())),
        "0.82"
    );
    println!(
        "  (velocity error: mean planar |v - v_cmd| of the base, undisturbed; recovery: {recovered} of {} runs \
         back within 0.15 m/s (cycle-averaged) and 10 deg within the run)",
        ours.robust.len()
    );
    println!();
    println!("Omnidirectional tracking (report Table 9, §5.3.2): deviation from the commanded line when the distance is covered");
    println!(
        "  {:<40} {:>9} {:>9} | {:>10} {:>11} |{} {:>15} {:>17}",
        "profile",
        "distance",
        "covered",
        "pos dev m",
        "heading rad",
        if teacher.is_some() { format!(" {:>23} |", "teacher pos dev, heading") } else { String::new() },
        "report pos dev",
        "report heading"
    );
    let fell = |t: &Tracked| if t.fell { "  (FELL)" } else { "" };
    for (k, t) in ours.tracking.iter().enumerate() {
        let beside = teacher.as_ref().map_or(String::new(), |teacher| {
            let b = &teacher.tracking[k];
            format!(" {:>14.2} {:>7.2}{} |", b.deviation, b.drift, fell(b))
        });
        println!(
            "  {:<40} {:>8.1}m {:>8.1}m | {:>10.2} {:>11.2} |{beside} {:>15.2} {:>17.2}{}",
            t.label,
            t.distance,
            t.covered,
            t.deviation,
            t.drift,
            t.report.0,
            t.report.1,
            fell(t)
        );
    }

    // Commanded vs achieved velocity: CSV, and a PNG drawn by the plotting script.
    let mut file = std::io::BufWriter::new(std::fs::File::create(abs_out.join("velocity.csv"))?);
    writeln!(file, "run,t,cmd_vx,cmd_vy,vx,vy")?;
    for (run, t, c, v) in &ours.velocity_rows {
        writeln!(file, "{run},{:.3},{},{},{:.4},{:.4}", *t as f64 / 1e9, c.x, c.y, v.x, v.y)?;
    }
    drop(file);
    let png = abs_out.join("velocity.png");
    let csv = abs_out.join("velocity.csv");
    let python = repo_root().join(".venv/bin/python");
    let plotted = Command::new(&python)
        .arg(repo_root().join("tools/plot_velocity.py"))
        .arg(&csv)
        .arg(&png)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    println!();
    println!(
        "commanded vs achieved velocity: {}",
        if plotted { png.display().to_string() } else { format!("{} (plot failed)", csv.display()) }
    );
    Ok(if !held || ours.fell() { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

// ---------------------------------------------------------------------------------------------
// `abot eval tracking`

const TRACK_CONFIG: &str = "launch_configs/sim_track.yaml";

/// One clip's rollout: its MPJPE and whether it completed.
struct ClipResult {
    name: String,
    mpjpe_mm: f64,
    completed: bool,
    why: String,
}

/// Plays `clip` on a fresh lockstep graph and grades it.
fn rollout(clip: &motion_tracker::Clip, run_dir: &Path, options: &TrackingOptions) -> Result<ClipResult> {
    use abot_msgs::abot_msgs::msg::{LowState, TrackingStatus};
    use motion_tracker::metrics::{align, body_error, termination};

    let text = |p: &Path| Value::from(p.to_string_lossy().into_owned());
    let motions = text(&options.motions);
    let mut params = vec![("backend", Value::from(options.backend.as_str())), ("motions", motions.clone())];
    if let Some(policy) = &options.policy {
        params.push(("policy", text(policy)));
    }
    // The arbiter checks `play` against the same library.
    let config = LaunchConfig::load(TRACK_CONFIG)?
        .set("motion_tracker", &params)?
        .set("behavior_arbiter", &[("motions", motions)])?
        .write(run_dir.join("config.yaml"))?;
    let mut domain = EvalDomain::open()?;
    let node = &mut domain.shell.node;
    let record = qos::ros_default().history(ros2_client::qos::History::KeepLast { depth: 5000 });
    let mut truth = Subscription::<Odometry>::new(node, topics::GROUND_TRUTH.name, qos::sensor())?;
    let mut lowstate = Subscription::<LowState>::new(node, topics::LOWSTATE.name, record.clone())?;
    let mut tracking = Subscription::<TrackingStatus>::new(node, topics::TRACKING_STATUS.name, record)?;
    let mut states = Subscription::<BehaviorState>::new(node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut skills = Publisher::<BehaviorCommand>::new(node, topics::BEHAVIOR_COMMAND.name, qos::ros_default())?;
    let mut graph = domain.launch(&config, run_dir)?;

    let result = (|| -> Result<ClipResult> {
        let play = BehaviorCommand { motion: clip.name.clone(), ..skill_at("play", WALK_AT) };
        start_script(&mut graph, &mut states, &mut skills, [skill_at("stand", STAND_AT), play])?;
        let end = WALK_AT + ((clip.duration() + 2.0) * 1e9) as Nanos;
        let (mut poses, mut joints, mut statuses, mut transitions) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut now: Nanos = 0;
        let mut last_progress = Instant::now();
        while now < end {
            for odom in truth.drain() {
                now = from_ros_time(&odom.header.stamp);
                let Some(pose) = abot_robot::pose_of(&odom) else { continue };
                poses.push((now, pose, odom.twist.twist.linear.clone()));
                last_progress = Instant::now();
            }
            joints.extend(lowstate.drain());
            statuses.extend(tracking.drain());
            for s in states.drain() {
                transitions.push((s.state.clone(), s.reason.clone()));
            }
            if last_progress.elapsed() > Duration::from_secs(30) {
                bail!("the sim stalled at {:.2} s", now as f64 / 1e9);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let robot = abot_robot::RobotModel::tutu();
        let playing: Vec<&TrackingStatus> = statuses.iter().filter(|s| s.motion == clip.name && s.active).collect();
        let Some(first) = playing.first() else {
            return Ok(ClipResult {
                name: clip.name.clone(),
                mpjpe_mm: f64::NAN,
                completed: false,
                why: "never played".into(),
            });
        };
        let start = from_ros_time(&first.header.stamp);
        let pose_at = |t: Nanos| poses.iter().find(|(s, _, _)| *s == t);
        let Some((_, start_pose, _)) = pose_at(start) else { bail!("no ground truth at the clip's start") };
        let mut errors = Vec::new();
        let mut why = String::new();
        for status in &playing {
            let t = from_ros_time(&status.header.stamp);
            let (Some((_, root, v)), Some(state)) =
                (pose_at(t), joints.iter().find(|s| from_ros_time(&s.header.stamp) == t))
            else {
                continue;
            };
            let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
            let dq: Vec<f64> = state.motor_state.iter().map(|m| m.dq).collect();
            let frame = clip.sample((t - start) as f64 / 1e9);
            let reference_root = align(start_pose, &frame.root);
            errors.push(body_error(&robot, root, &q, &reference_root, &frame.q));
            if why.is_empty() {
                let speed = (v.x * v.x + v.y * v.y + v.z * v.z).sqrt();
                if let Some(reason) = termination(root, &reference_root, &dq, speed) {
                    why = reason;
                }
            }
        }
        let finished = transitions.iter().any(|(state, reason)| state == "stand" && reason.contains("done"));
        let recovered = transitions.iter().any(|(state, _)| state.starts_with("recovery"));
        if why.is_empty() && recovered {
            why = "the arbiter's recovery".into();
        }
        if why.is_empty() && !finished {
            why = "did not finish".into();
        }
        let mpjpe_mm = errors.iter().sum::<f64>() / errors.len().max(1) as f64 * 1e3;
        Ok(ClipResult { name: clip.name.clone(), mpjpe_mm, completed: why.is_empty(), why })
    })();
    // SAFETY: SIGINT to the launcher we started.
    unsafe { libc::kill(graph.id() as i32, libc::SIGINT) };
    let _ = graph.wait();
    result
}

/// What `abot eval tracking` runs: the backend, its policy, the motion library.
#[derive(Clone)]
pub struct TrackingOptions {
    pub backend: String,
    pub policy: Option<PathBuf>,
    /// The library's folder (`motions/`, or a generated set: policies/train/data_engine.py).
    pub motions: PathBuf,
    /// Only the first this many clips (by name).
    pub limit: Option<usize>,
}

pub fn tracking(options: TrackingOptions, out: Option<PathBuf>) -> Result<ExitCode> {
    let robot = abot_robot::RobotModel::tutu();
    let library = motion_tracker::Library::load(&repo_root().join(&options.motions), &robot)?;
    let backend = &options.backend;
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let work = repo_root().join(format!("runs/eval-tracking-{stamp}"));
    std::fs::create_dir_all(&work)?;
    let out = out.unwrap_or_else(|| work.clone());
    std::fs::create_dir_all(&out)?;
    let clips: Vec<_> = library.clips.values().take(options.limit.unwrap_or(usize::MAX)).collect();
    println!(
        "abot eval tracking: {} of the {} clips of {}, one lockstep rollout each ({TRACK_CONFIG}, `{backend}` backend)",
        clips.len(),
        library.clips.len(),
        options.motions.display()
    );
    // A learned backend is graded beside its teacher, on the same clips in the same session.
    let teacher = (backend != "reference").then(|| TrackingOptions {
        backend: "reference".into(),
        policy: None,
        ..options.clone()
    });
    let mut results = Vec::new();
    let mut taught = Vec::new();
    let total = clips.len();
    for (k, clip) in clips.into_iter().enumerate() {
        progress(k, total, &format!("tracking: {}", clip.name));
        let dir = work.join(&clip.name);
        std::fs::create_dir_all(&dir)?;
        results.push(rollout(clip, &dir, &options)?);
        if let Some(teacher) = &teacher {
            let dir = work.join(format!("teacher_{}", clip.name));
            std::fs::create_dir_all(&dir)?;
            taught.push(rollout(clip, &dir, teacher)?);
        }
    }
    progress(total, total, "tracking: done");
    println!();
    let beside = if taught.is_empty() { "" } else { "  | teacher: MPJPE, success" };
    println!("  {:<20} {:>12} {:>9}{beside}  why not", "clip", "MPJPE (mm)", "success");
    let yes = |r: &ClipResult| if r.completed { "yes" } else { "no" };
    for (k, r) in results.iter().enumerate() {
        let beside = taught.get(k).map_or(String::new(), |t| format!("  | {:>7.1} {:>5}", t.mpjpe_mm, yes(t)));
        println!("  {:<20} {:>12.1} {:>9}{beside}  {}", r.name, r.mpjpe_mm, yes(r), r.why);
    }
    let grade = |results: &[ClipResult]| {
        let mpjpe = mean(results.iter().map(|r| r.mpjpe_mm).filter(|v| v.is_finite()));
        let success = 100.0 * results.iter().filter(|r| r.completed).count() as f64 / results.len().max(1) as f64;
        (mpjpe, success)
    };
    let (mpjpe, success) = grade(&results);
    let set = if options.motions == Path::new("motions") {
        "starter library".to_string()
    } else {
        format!("set {}", options.motions.display())
    };
    let label = format!("Ours: `{backend}` backend, {set} ({} clips)", results.len());
    println!();
    println!("Tracking (report Table 2, §5.2.1; MPJPE over Cartesian body positions, §5.1.1):");
    println!("  {:<52} {:>14} {:>18}", "method", "MPJPE (mm)", "success rate");
    println!("  {label:<52} {mpjpe:>14.2} {:>17.2}%", success);
    if !taught.is_empty() {
        let (m, s) = grade(&taught);
        let teacher = format!("Teacher: `reference` backend, same clips (ratio {:.2})", mpjpe / m);
        println!("  {teacher:<52} {m:>14.2} {s:>17.2}%");
    }
    for (method, m, s) in [
        ("Report: Specialist (seen)", 11.66, 97.34),
        ("Report: Flow policy + Residual (seen)", 11.98, 95.49),
        ("Report: Flow policy + Residual (unseen)", 16.50, 86.43),
    ] {
        println!("  {method:<52} {m:>14.2} {s:>17.2}%");
    }
    println!(
        "  (`reference` is PD on the reference joint angles with gravity feedforward, not a learned policy; \
         `flow` is the flow-matching student distilled from it by DAgger (the shipped one on the library and \
         the generated clips of seed 1: policies/tracking_student/README.md), so a generated set of another \
         seed is unseen by it; the report's rows are learned policies on 1,000 motions)"
    );
    for (file, results) in [("tracking.csv", &results), ("tracking_teacher.csv", &taught)] {
        if results.is_empty() {
            continue;
        }
        let summary: Vec<String> =
            results.iter().map(|r| format!("{},{:.3},{},{}", r.name, r.mpjpe_mm, r.completed, r.why)).collect();
        std::fs::write(out.join(file), format!("clip,mpjpe_mm,completed,why\n{}\n", summary.join("\n")))?;
    }
    println!("per-clip results: {}", std::fs::canonicalize(&out)?.join("tracking.csv").display());
    Ok(if results.iter().all(|r| r.completed) { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
