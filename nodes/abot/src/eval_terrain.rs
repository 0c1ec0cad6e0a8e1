//! `abot eval terrain`: the all-terrain curriculum of report §5.2.3 (Table 12) on the lockstep
//! terrain graph (launch_configs/sim_terrain.yaml), for four methods:
//!
//! - `blind`: the graph without `lidar_memory` (the gait's proprioceptive trot; Table 12's
//!   "Proprioception-only" row);
//! - `full`: the LiDAR memory (8 frames, ego-motion compensated) feeding perceptive stepping;
//! - `no-memory`: the memory cut to one frame (Table 12's "w/o Memory");
//! - `no-ego`: the memory without ego-motion compensation ("w/o Ego-motion Compensation").
//!
//! Protocol (ours where the report gives none): boot, `stand` at 0.5 s, `walk` at 4 s, `/cmd_vel`
//! 0.5 m/s forward at 20 Hz of sim time. A rollout succeeds when the base passes the scene's goal
//! (the sim's `goal_x`: 0.5 m beyond the feature's end) without a fall; it fails on a fall (tilt
//! over 45° or the base under 0.15 m above the true terrain below it), on a stall (no 5 cm of
//! progress in 6 s) or at the time limit (the goal at 0.2 m/s plus 5 s). Bad impulse, unsafe
//! footholds and energy are graded by the sim from ground truth (nodes/mujoco_sim/mujoco_sim/
//! grading.py, defined in the README) from the walk's start. Each terrain's levels are climbed as
//! a curriculum: a method goes on to the next level while at least half its repeats succeed, so
//! its max level is the last level it passed. Rollouts run in parallel, one lockstep graph per
//! worker, each on its own DDS domain and shared-memory service.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use abot_metrics::GroundTruth;
use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, HeightMap};
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::topics;
use abot_runtime::qos;
use abot_runtime::time::Nanos;
use abot_runtime::{Publisher, Subscription};
use anyhow::{bail, Context, Result};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_yaml::Value;

use crate::eval::{repo_root, skill_at, start_script, EvalDomain, LaunchConfig, SEC};

const CONFIG: &str = "launch_configs/sim_terrain.yaml";
const STAND_AT: Nanos = SEC / 2;
const WALK_AT: Nanos = 4 * SEC;
const SPEED: f64 = 0.5;
/// A stall: less than this progress along x in STALL_WINDOW of sim time.
const STALL_M: f64 = 0.05;
const STALL_WINDOW: Nanos = 6 * SEC;
/// Time limit: the goal at this average speed, plus TIME_SLACK.
const LIMIT_SPEED: f64 = 0.2;
const TIME_SLACK: Nanos = 5 * SEC;
/// A level is passed when at least this share of its repeats succeed.
const PASS_RATE: f64 = 0.5;
/// Each seeded repeat boots this far at most from the scene's start: x and y (m), yaw (rad). Ours
/// (the report does not say how its repeats differ): without it every repeat of a deterministic
/// scene started at the same spot and ended alike, while the stepping onto stairs hinges on
/// millimetres of phase at the first riser (`tools/terrain_probe.py --start-x`).
const BOOT_SPREAD: [f64; 3] = [0.10, 0.05, 0.035];

/// The terrains of report Table `tab:parkour_terrains` as the sim builds them (slope and platform
/// scenes go up and down in one rollout); flat has level 0 only.
pub const TERRAINS: [&str; 8] = ["flat", "rough", "obstacles", "slope", "stairs_up", "stairs_down", "platform", "gap"];

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    Blind,
    Full,
    NoMemory,
    NoEgo,
}

impl Method {
    pub const ALL: [Method; 4] = [Method::Blind, Method::Full, Method::NoMemory, Method::NoEgo];

    pub fn name(self) -> &'static str {
        match self {
            Method::Blind => "blind",
            Method::Full => "full",
            Method::NoMemory => "no-memory",
            Method::NoEgo => "no-ego",
        }
    }

    fn parse(name: &str) -> Result<Method> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .with_context(|| format!("unknown method `{name}`: one of {:?}", Method::ALL.map(Method::name)))
    }

    /// Table 12's row: success %, max level, bad impulse N·s, unsafe foothold %, energy J.
    fn report(self) -> (&'static str, [f64; 5]) {
        // Report §5.2.3, Table `tab:terrain`.
        match self {
            Method::Blind => ("Proprioception-only", [28.0, 2.2, 90.0, 31.0, 760.0]),
            Method::Full => ("Ours (full)", [83.2, 7.8, 18.5, 14.0, 895.0]),
            Method::NoMemory => ("w/o Memory", [72.4, 6.4, 30.0, 20.0, 930.0]),
            Method::NoEgo => ("w/o Ego-motion Compensation", [65.8, 5.6, 43.0, 18.0, 915.0]),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Options {
    pub methods: Vec<String>,
    pub terrains: Vec<String>,
    pub repeats: usize,
    pub max_level: u32,
    pub jobs: usize,
    pub seed: u64,
    pub out: Option<PathBuf>,
}

impl Options {
    /// The CI form: two methods, two terrains, levels 0-1, one repeat each.
    pub fn quick(jobs: usize, seed: u64, out: Option<PathBuf>) -> Options {
        Options {
            methods: vec!["blind".into(), "full".into()],
            terrains: vec!["flat".into(), "stairs_up".into()],
            repeats: 1,
            max_level: 1,
            jobs,
            seed,
            out,
        }
    }
}

/// One rollout to run.
#[derive(Debug, Clone)]
struct Job {
    method: Method,
    terrain: &'static str,
    level: u32,
    repeat: usize,
    seed: u64,
}

/// What one rollout gave.
#[derive(Debug, Clone, Default)]
struct Outcome {
    /// `reached` (a success), `fell: ...`, `stalled`, `time limit`, or the error that ended it.
    end: String,
    progress_m: f64,
    goal_m: f64,
    sim_s: f64,
    wall_s: f64,
    touchdowns: u64,
    unsafe_footholds: u64,
    bad_impulse_ns: f64,
    energy_j: f64,
    /// The first map published once half-way to the goal, for the picture (full method only).
    height_map: Option<HeightMap>,
}

/// The curriculum of one (method, terrain): its current level and what that level's repeats gave.
struct Cell {
    method: Method,
    terrain: &'static str,
    top_level: u32,
    level: u32,
    issued: usize,
    results: Vec<Outcome>,
    /// The last level passed; None before level 0 is passed.
    passed: Option<u32>,
    finished: bool,
}

struct Schedule {
    cells: Vec<Cell>,
    repeats: usize,
    seed: u64,
    in_flight: usize,
    done: Vec<(Job, Outcome)>,
}

impl Schedule {
    /// The next rollout to start, if any cell has one to issue at its current level.
    fn next_job(&mut self) -> Option<Job> {
        let (repeats, seed) = (self.repeats, self.seed);
        let cell = self.cells.iter_mut().find(|c| !c.finished && c.issued < repeats)?;
        let repeat = cell.issued;
        cell.issued += 1;
        self.in_flight += 1;
        Some(Job {
            method: cell.method,
            terrain: cell.terrain,
            level: cell.level,
            repeat,
            // The same scene and noise for every method: seed by terrain, level and repeat only.
            seed: seed * 1000 + cell.level as u64 * 100 + repeat as u64,
        })
    }

    /// Books a finished rollout; a cell whose level is complete moves on or stops.
    fn finish(&mut self, job: Job, outcome: Outcome) {
        self.in_flight -= 1;
        let repeats = self.repeats;
        let cell = self
            .cells
            .iter_mut()
            .find(|c| c.method == job.method && c.terrain == job.terrain)
            .expect("a job of a known cell");
        cell.results.push(outcome.clone());
        if cell.results.len() == repeats {
            let rate = cell.results.iter().filter(|o| o.success()).count() as f64 / repeats as f64;
            if rate >= PASS_RATE {
                cell.passed = Some(cell.level);
            }
            if rate < PASS_RATE || cell.level == cell.top_level {
                cell.finished = true;
            } else {
                cell.level += 1;
                cell.issued = 0;
                cell.results.clear();
            }
        }
        self.done.push((job, outcome));
    }

    /// The last level `method` passed on `terrain`; None before level 0 is passed.
    fn passed(&self, method: Method, terrain: &str) -> Option<u32> {
        self.cells.iter().find(|c| c.method == method && c.terrain == terrain).and_then(|c| c.passed)
    }

    fn all_finished(&self) -> bool {
        self.in_flight == 0 && self.cells.iter().all(|c| c.finished)
    }

    /// Rollouts still possible at most (for the progress line).
    fn upper_bound(&self) -> usize {
        self.done.len()
            + self.in_flight
            + self
                .cells
                .iter()
                .filter(|c| !c.finished)
                .map(|c| (c.top_level - c.level) as usize * self.repeats + (self.repeats - c.issued))
                .sum::<usize>()
    }
}

/// Where a rollout's robot boots ([`BOOT_SPREAD`]): drawn from its seed, so every method meets
/// the same starts.
fn boot_at(seed: u64) -> [f64; 3] {
    let mut rng = StdRng::seed_from_u64(seed);
    BOOT_SPREAD.map(|spread| rng.random_range(-spread..=spread))
}

/// The launch config of one rollout, written into its folder.
fn rollout_config(job: &Job, dir: &Path) -> Result<PathBuf> {
    let mut config = LaunchConfig::load(CONFIG)?;
    let grading = dir.join("grading.json");
    let lidar = serde_json::json!({"enabled": job.method != Method::Blind, "seed": job.seed});
    config.set(
        "mujoco_sim",
        &[
            ("scene", Value::from(job.terrain)),
            ("scene_level", Value::from(job.level)),
            ("scene_seed", Value::from(job.seed)),
            ("boot_at", serde_yaml::to_value(boot_at(job.seed))?),
            ("grading_out", Value::from(grading.to_str().context("a non-UTF-8 run folder")?)),
            ("grading_from_s", Value::from(WALK_AT as f64 / 1e9)),
            ("lidar", serde_yaml::to_value(lidar)?),
        ],
    )?;
    match job.method {
        Method::Blind => config.remove_node("lidar_memory")?,
        Method::Full => {}
        Method::NoMemory => {
            let memory = config.params_mut("lidar_memory")?;
            memory.insert(Value::from("memory"), serde_yaml::to_value(serde_json::json!({"frames": 1}))?);
            // The encoder is made for the 8-frame memory (its contract says so, and the node
            // refuses it for any other); the gait does not read the latent.
            memory.remove("encoder");
        }
        Method::NoEgo => {
            let memory = serde_yaml::to_value(serde_json::json!({"ego_motion": false}))?;
            config.set("lidar_memory", &[("memory", memory)])?;
        }
    }
    config.write(dir.join("config.yaml"))
}

/// The sim's grading record (grading.py), once it has been written with `final` as asked.
fn read_grading(path: &Path, final_: bool, wait: Duration) -> Result<serde_json::Value> {
    let started = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(path) {
            let record: serde_json::Value = serde_json::from_str(&text).context("the sim's grading file")?;
            if !final_ || record["final"].as_bool() == Some(true) {
                return Ok(record);
            }
        }
        if started.elapsed() > wait {
            bail!("no {} grading from the sim in {}", if final_ { "final" } else { "initial" }, path.display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run_rollout(job: &Job, dir: &Path, keep_map: bool) -> Result<Outcome> {
    std::fs::create_dir_all(dir)?;
    let config = rollout_config(job, dir)?;
    let started = Instant::now();
    let mut domain = EvalDomain::open()?;
    let node = &mut domain.shell.node;
    let mut truth = Subscription::<Odometry>::new(node, topics::GROUND_TRUTH.name, qos::sensor())?;
    let mut terrain_sub = Subscription::<HeightMap>::new(node, topics::SIM_TERRAIN.name, qos::latched())?;
    let mut maps = Subscription::<HeightMap>::new(node, topics::HEIGHT_MAP.name, qos::ros_default())?;
    let mut states = Subscription::<BehaviorState>::new(node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut skills = Publisher::<BehaviorCommand>::new(node, topics::BEHAVIOR_COMMAND.name, qos::ros_default())?;
    let mut cmd_vel = Publisher::<Twist>::new(node, topics::CMD_VEL.name, qos::ros_default())?;
    let mut graph = domain.launch(&config, dir)?;
    let grading_path = dir.join("grading.json");
    let result = (|| -> Result<Outcome> {
        let script = [skill_at("stand", STAND_AT), skill_at("walk", WALK_AT)];
        start_script(&mut graph, &mut states, &mut skills, script)?;
        let goal_x = read_grading(&grading_path, false, Duration::from_secs(10))?["goal_x"]
            .as_f64()
            .context("grading without goal_x")?;
        let limit = WALK_AT + (goal_x / LIMIT_SPEED * 1e9) as Nanos + TIME_SLACK;
        // The true terrain (latched, published before tick 0): falls are judged over it.
        let terrain = terrain_sub
            .next_within(Duration::from_secs(20))
            .with_context(|| format!("no {} from the sim", topics::SIM_TERRAIN.name))?;
        let (mut now, mut next_cmd) = (0, WALK_AT);
        let (mut start_x, mut best_x, mut best_at) = (None::<f64>, f64::NEG_INFINITY, WALK_AT);
        let mut last_progress = Instant::now();
        let mut height_map = None;
        let mut maps_seen = 0;
        let mut trajectory = vec!["t,x,y,z,roll,pitch,yaw".to_string()];
        let end = loop {
            let mut ended = None;
            for o in truth.drain() {
                let g = GroundTruth::from_odometry(&o);
                now = g.time;
                last_progress = Instant::now();
                if now < WALK_AT {
                    continue;
                }
                let (roll, pitch, yaw) = g.orientation.euler_angles();
                let p = g.position;
                trajectory.push(format!(
                    "{:.3},{:.4},{:.4},{:.4},{roll:.4},{pitch:.4},{yaw:.4}",
                    now as f64 / 1e9,
                    p.x,
                    p.y,
                    p.z
                ));
                let x = g.position.x;
                start_x.get_or_insert(x);
                // Off the truth's grid (or over nothing): the ground plane.
                let ground = lidar_memory::layout::elevation_at(&terrain, x, g.position.y).unwrap_or(0.0);
                if abot_metrics::is_fall_on(&g, ground) {
                    ended = Some(format!(
                        "fell: tilt {:.0} deg, base {:.2} m over the ground",
                        g.tilt_deg,
                        g.position.z - ground
                    ));
                } else if x >= goal_x {
                    ended = Some("reached".to_string());
                } else if x > best_x + STALL_M {
                    (best_x, best_at) = (x, now);
                } else if now - best_at > STALL_WINDOW {
                    ended = Some("stalled".to_string());
                } else if now > limit {
                    ended = Some("time limit".to_string());
                }
                if ended.is_some() {
                    best_x = best_x.max(x);
                    break;
                }
            }
            let latest_map = maps.take_latest();
            maps_seen += usize::from(latest_map.is_some());
            if keep_map && height_map.is_none() && best_x >= goal_x / 2.0 {
                height_map = latest_map;
            }
            if let Some(end) = ended.take() {
                break end;
            }
            crate::eval::pace_walk(&mut cmd_vel, SPEED, now, &mut next_cmd, last_progress)?;
        };
        std::fs::write(dir.join("trajectory.csv"), trajectory.join("\n") + "\n")?;
        // A perceptive method whose memory never spoke would be graded as the blind gait.
        if job.method != Method::Blind && maps_seen == 0 {
            bail!("no {} during the rollout: is lidar_memory running? (see launch.log)", topics::HEIGHT_MAP.name);
        }
        Ok(Outcome {
            end,
            progress_m: best_x - start_x.unwrap_or(0.0),
            goal_m: goal_x - start_x.unwrap_or(0.0),
            sim_s: (now - WALK_AT) as f64 / 1e9,
            height_map,
            ..Default::default()
        })
    })();
    crate::eval::stop_graph(&mut graph);
    let mut outcome = result?;
    let graded = read_grading(&grading_path, true, Duration::from_secs(5))?;
    let number = |key: &str| graded[key].as_f64().with_context(|| format!("grading without {key}"));
    outcome.touchdowns = number("touchdowns")? as u64;
    outcome.unsafe_footholds = number("unsafe_footholds")? as u64;
    outcome.bad_impulse_ns = number("bad_impulse_ns")?;
    outcome.energy_j = number("energy_j")?;
    outcome.wall_s = started.elapsed().as_secs_f64();
    Ok(outcome)
}

impl Outcome {
    fn success(&self) -> bool {
        self.end == "reached"
    }
}

/// Totals over a set of rollouts: success %, bad impulse (mean per rollout), unsafe foothold %,
/// energy (mean per rollout).
fn totals<'a>(outcomes: impl Iterator<Item = &'a Outcome>) -> (usize, [f64; 4]) {
    let all: Vec<&Outcome> = outcomes.collect();
    let n = all.len().max(1) as f64;
    let touchdowns: u64 = all.iter().map(|o| o.touchdowns).sum();
    let unsafe_: u64 = all.iter().map(|o| o.unsafe_footholds).sum();
    (
        all.len(),
        [
            100.0 * all.iter().filter(|o| o.success()).count() as f64 / n,
            all.iter().map(|o| o.bad_impulse_ns).sum::<f64>() / n,
            100.0 * unsafe_ as f64 / touchdowns.max(1) as f64,
            all.iter().map(|o| o.energy_j).sum::<f64>() / n,
        ],
    )
}

pub fn terrain(options: Options) -> Result<ExitCode> {
    let methods: Vec<Method> = options.methods.iter().map(|m| Method::parse(m)).collect::<Result<_>>()?;
    let mut terrains = Vec::new();
    for t in &options.terrains {
        terrains.push(
            *TERRAINS
                .iter()
                .find(|k| *k == t)
                .with_context(|| format!("unknown terrain `{t}`: one of {TERRAINS:?}"))?,
        );
    }
    if options.repeats == 0 || options.jobs == 0 || options.max_level > 9 {
        bail!("--repeats and --jobs must be at least 1, --max-level at most 9");
    }
    // Rollouts (their configs, logs and grading) under runs/, where the launcher finds the project;
    // the results in `out`.
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let work = repo_root().join(format!("runs/eval-terrain-{stamp}-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    let work = work.canonicalize()?;
    let out = options.out.clone().unwrap_or_else(|| work.clone());
    std::fs::create_dir_all(&out)?;
    let out = out.canonicalize()?;
    let cells = methods
        .iter()
        .flat_map(|&method| {
            terrains.iter().map(move |&terrain| Cell {
                method,
                terrain,
                top_level: if terrain == "flat" { 0 } else { options.max_level },
                level: 0,
                issued: 0,
                results: Vec::new(),
                passed: None,
                finished: false,
            })
        })
        .collect();
    let schedule =
        Mutex::new(Schedule { cells, repeats: options.repeats, seed: options.seed, in_flight: 0, done: Vec::new() });
    let wake = Condvar::new();
    println!(
        "abot eval terrain: {} x {} on {CONFIG}, levels 0-{} as a curriculum (on while >= {:.0} % of {} repeats succeed), \
         {} parallel graphs; walking {SPEED} m/s",
        methods.iter().map(|m| m.name()).collect::<Vec<_>>().join(","),
        terrains.join(","),
        options.max_level,
        PASS_RATE * 100.0,
        options.repeats,
        options.jobs
    );
    let started = Instant::now();
    let failures = Mutex::new(Vec::<String>::new());
    std::thread::scope(|scope| {
        for worker in 0..options.jobs {
            let (schedule, wake, failures, work) = (&schedule, &wake, &failures, &work);
            scope.spawn(move || loop {
                let job = {
                    let mut s = schedule.lock().unwrap();
                    loop {
                        if let Some(job) = s.next_job() {
                            break job;
                        }
                        if s.all_finished() {
                            return;
                        }
                        s = wake.wait(s).unwrap();
                    }
                };
                let dir = work.join(format!("{}/{}-L{}-{}", job.method.name(), job.terrain, job.level, job.repeat));
                let keep_map = job.method == Method::Full && job.repeat == 0;
                let outcome = run_rollout(&job, &dir, keep_map).unwrap_or_else(|e| {
                    failures.lock().unwrap().push(format!("{}: {e:#}", dir.display()));
                    Outcome { end: format!("error: {e:#}"), ..Default::default() }
                });
                let mut s = schedule.lock().unwrap();
                let minutes = started.elapsed().as_secs_f64() / 60.0;
                println!(
                    "  [{:>4}/<={:<4}] w{worker} {:<9} {:<11} L{} #{}: {:<10} {:>5.2}/{:.2} m in {:>5.1} s sim, {:>5.1} s wall  ({:.1} rollouts/min)",
                    s.done.len() + 1,
                    s.upper_bound(),
                    job.method.name(),
                    job.terrain,
                    job.level,
                    job.repeat,
                    outcome.end.split(':').next().unwrap_or(""),
                    outcome.progress_m,
                    outcome.goal_m,
                    outcome.sim_s,
                    outcome.wall_s,
                    (s.done.len() + 1) as f64 / minutes.max(1e-9)
                );
                s.finish(job, outcome);
                wake.notify_all();
            });
        }
    });
    let wall_min = started.elapsed().as_secs_f64() / 60.0;
    println!("rollouts' configs, logs and grading: {}", work.display());
    let schedule = schedule.into_inner().unwrap();
    let failures = failures.into_inner().unwrap();
    write_outputs(&out, &schedule, &methods, &terrains, wall_min, options.jobs)?;
    for f in &failures {
        eprintln!("rollout failed to run: {f}");
    }
    Ok(if failures.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

fn write_outputs(
    out: &Path,
    schedule: &Schedule,
    methods: &[Method],
    terrains: &[&str],
    wall_min: f64,
    jobs: usize,
) -> Result<()> {
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("rollouts.csv"))?);
    writeln!(csv, "method,terrain,level,repeat,seed,success,end,progress_m,goal_m,sim_s,wall_s,touchdowns,unsafe_footholds,bad_impulse_ns,energy_j")?;
    for (j, o) in &schedule.done {
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{:.3},{:.3},{:.2},{:.2},{},{},{:.3},{:.2}",
            j.method.name(),
            j.terrain,
            j.level,
            j.repeat,
            j.seed,
            o.success(),
            o.end.replace(',', ";"),
            o.progress_m,
            o.goal_m,
            o.sim_s,
            o.wall_s,
            o.touchdowns,
            o.unsafe_footholds,
            o.bad_impulse_ns,
            o.energy_j
        )?;
    }
    drop(csv);
    let n = schedule.done.len();
    println!();
    println!(
        "{n} rollouts in {wall_min:.1} min on {jobs} parallel graphs: {:.1} rollouts/min ({:.0} s of sim per wall minute)",
        n as f64 / wall_min.max(1e-9),
        schedule.done.iter().map(|(_, o)| o.sim_s).sum::<f64>() / wall_min.max(1e-9)
    );
    println!();
    println!("Max level passed per terrain (- : level 0 not passed):");
    print!("  {:<10}", "");
    for t in terrains {
        print!(" {t:>11}");
    }
    println!();
    for &m in methods {
        print!("  {:<10}", m.name());
        for t in terrains {
            print!(" {:>11}", schedule.passed(m, t).map(|l| l.to_string()).unwrap_or_else(|| "-".into()));
        }
        println!();
    }
    println!();
    println!("Table 12 (report §5.2.3): ours | report. Ours over every rollout the curriculum ran; max level: mean over terrains");
    println!(
        "of the last level passed (0 where none); the report's 10 repeats x levels 0-9 and learned policy, our gait."
    );
    println!(
        "  {:<30} {:>5} | {:>15} | {:>13} | {:>19} | {:>19} | {:>15}",
        "method", "runs", "success %", "max level", "bad impulse N s", "unsafe foothold %", "energy J"
    );
    for &m in methods {
        let (runs, [success, impulse, unsafe_, energy]) =
            totals(schedule.done.iter().filter(|(j, _)| j.method == m).map(|(_, o)| o));
        let levels: Vec<f64> = terrains.iter().map(|t| schedule.passed(m, t).unwrap_or(0) as f64).collect();
        let level = levels.iter().sum::<f64>() / levels.len().max(1) as f64;
        let (label, r) = m.report();
        println!(
            "  {:<30} {runs:>5} | {success:>6.1} | {:>6.1} | {level:>5.1} | {:>5.1} | {impulse:>8.1} | {:>8.1} | {unsafe_:>8.1} | {:>8.1} | {energy:>6.0} | {:>6.0}",
            format!("{} ({label})", m.name()),
            r[0],
            r[1],
            r[2],
            r[3],
            r[4]
        );
    }
    // Success against level, per terrain and method; one height map under the robot.
    let mut per_level = std::io::BufWriter::new(std::fs::File::create(out.join("success_by_level.csv"))?);
    writeln!(per_level, "method,terrain,level,runs,success_pct")?;
    for &m in methods {
        for t in terrains {
            for level in 0..=9u32 {
                let (runs, [success, ..]) = totals(
                    schedule
                        .done
                        .iter()
                        .filter(|(j, _)| j.method == m && j.terrain == *t && j.level == level)
                        .map(|(_, o)| o),
                );
                if runs > 0 {
                    writeln!(per_level, "{},{t},{level},{runs},{success:.1}", m.name())?;
                }
            }
        }
    }
    drop(per_level);
    // The picture: a map from the most step-like terrain a `full` rollout kept one on.
    let map = TERRAINS.iter().rev().find_map(|t| {
        schedule.done.iter().filter(|(j, _)| j.terrain == *t).find_map(|(j, o)| o.height_map.as_ref().map(|m| (j, m)))
    });
    if let Some((job, map)) = map {
        let mut file = std::io::BufWriter::new(std::fs::File::create(out.join("height_map.csv"))?);
        writeln!(
            file,
            "# {} {} level {}: resolution {} m, {} x {} cells, in the robot's heading frame",
            job.method.name(),
            job.terrain,
            job.level,
            map.resolution,
            map.size_x,
            map.size_y
        )?;
        writeln!(file, "i,j,elevation_m,confidence")?;
        for j in 0..map.size_y as usize {
            for i in 0..map.size_x as usize {
                let k = i + j * map.size_x as usize;
                writeln!(file, "{i},{j},{},{}", map.elevation[k], map.confidence.get(k).copied().unwrap_or(f32::NAN))?;
            }
        }
    }
    let python = repo_root().join(".venv/bin/python");
    let plotted = Command::new(&python)
        .arg(repo_root().join("tools/plot_terrain.py"))
        .arg(out)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    println!();
    println!(
        "results: {}/rollouts.csv, success_by_level.csv{}",
        out.display(),
        if plotted { ", success_by_level.png, height_map.png" } else { " (plot failed)" }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schedule(repeats: usize, top_level: u32) -> Schedule {
        let cell = Cell {
            method: Method::Full,
            terrain: "stairs_up",
            top_level,
            level: 0,
            issued: 0,
            results: Vec::new(),
            passed: None,
            finished: false,
        };
        Schedule { cells: vec![cell], repeats, seed: 1, in_flight: 0, done: Vec::new() }
    }

    fn outcome(success: bool) -> Outcome {
        Outcome { end: if success { "reached" } else { "fell" }.into(), ..Default::default() }
    }

    #[test]
    fn the_curriculum_climbs_while_half_succeed_and_stops_at_the_failed_level() {
        let mut s = schedule(2, 9);
        // Level 0: one of two succeeds (50 %): passed, on to level 1.
        let (a, b) = (s.next_job().unwrap(), s.next_job().unwrap());
        assert!(s.next_job().is_none(), "a level's repeats are all issued before the next level");
        assert_eq!((a.level, b.level, a.repeat, b.repeat), (0, 0, 0, 1));
        s.finish(a, outcome(true));
        assert!(s.next_job().is_none(), "the next level waits for this one's results");
        s.finish(b, outcome(false));
        assert_eq!(s.cells[0].passed, Some(0));
        // Level 1: both fail: the cell stops with level 0 as its max.
        let (c, d) = (s.next_job().unwrap(), s.next_job().unwrap());
        assert_eq!(c.level, 1);
        s.finish(c, outcome(false));
        s.finish(d, outcome(false));
        assert!(s.next_job().is_none() && s.all_finished());
        assert_eq!(s.cells[0].passed, Some(0));
        assert_eq!(s.done.len(), 4);
    }

    #[test]
    fn every_method_meets_the_same_scenes_and_a_cell_ends_at_its_top_level() {
        let mut s = schedule(1, 1);
        let first = s.next_job().unwrap();
        assert_eq!(first.seed, 1000, "seeded by level and repeat, not by method");
        s.finish(first, outcome(true));
        let second = s.next_job().unwrap();
        assert_eq!((second.level, second.seed), (1, 1100));
        s.finish(second, outcome(true));
        assert!(s.all_finished());
        assert_eq!(s.cells[0].passed, Some(1));
        assert_eq!(s.upper_bound(), 2);
    }

    #[test]
    fn each_repeat_boots_elsewhere_within_the_spread_and_the_same_for_every_method() {
        let starts: Vec<[f64; 3]> = (0..10).map(|repeat| boot_at(1000 + repeat)).collect();
        for start in &starts {
            assert!(start.iter().zip(BOOT_SPREAD).all(|(v, spread)| v.abs() <= spread), "{start:?}");
        }
        let xs: Vec<f64> = starts.iter().map(|s| s[0]).collect();
        let spread = xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > BOOT_SPREAD[0], "ten repeats cover the phase at the first riser: {xs:?}");
        assert_eq!(boot_at(1003), starts[3], "drawn from the seed alone");
    }
}
