//! `abot`: the one command of the ABot-C0 runtime. `abot launch` runs a node graph from a launch
//! config; `abot echo` / `abot ping` are small DDS nodes for checks; `abot bench latency` measures
//! round trips on loopback.

mod bag;
mod bench;
mod bench_lidar;
mod command;
mod eval;
mod eval_envelope;
mod eval_faults;
mod eval_handshake;
mod eval_ik;
mod eval_lidar;
mod eval_terrain;
mod keystore;
mod launch;
mod ping;
mod soak;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "abot", version, about = "ABot-C0 runtime: launch the node graph, probe and benchmark it")]
struct Cli {
    #[command(subcommand)]
    command: Verb,
}

#[derive(Subcommand)]
enum Verb {
    /// Start every process of a graph from a launch config; Ctrl-C stops them all.
    Launch {
        /// The launch config, e.g. launch_configs/sim.yaml.
        config: PathBuf,
        /// Where params files and logs of this run go (default: runs/<graph>-<time>).
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// Record the graph into <run dir>/bag even if the config does not ask for it.
        #[arg(long)]
        record: bool,
        /// With --record: only topics matching this regular expression.
        #[arg(long)]
        record_include: Option<String>,
        /// Turn DDS Security on with this keystore (`abot keystore create`), as the config's
        /// `dds.security.keystore` would.
        #[arg(long)]
        keystore: Option<PathBuf>,
        /// Override a node parameter: `--set perceptive_locomotion.backend=onnx` (repeatable;
        /// the value is YAML).
        #[arg(long, value_name = "NODE.PARAM=VALUE")]
        set: Vec<String>,
    },
    /// A node that republishes every abot_msgs/LowState from one topic on another.
    Echo {
        #[arg(long)]
        params: Option<PathBuf>,
    },
    /// A node that sends abot_msgs/LowState at a fixed rate and times the echoes.
    Ping {
        #[arg(long)]
        params: Option<PathBuf>,
    },
    /// Send a skill to the behavior arbiter (stand, lie_down, damp, estop_reset, ...) and print its answer.
    Command {
        skill: String,
        /// Motion clip, for skills that play one: a library clip or a generated reference.
        #[arg(long)]
        motion: Option<String>,
        /// Free text naming a library clip by its annotation, instead of `--motion`
        /// (`abot command play --text "wave your left paw"`).
        #[arg(long)]
        text: Option<String>,
        /// Seconds to wait for the arbiter.
        #[arg(long, default_value_t = 10.0)]
        timeout: f64,
    },
    /// Latch the e-stop: the motors damp until `abot command estop_reset`.
    Estop,
    /// Publish /cmd_vel (v_x m/s, v_y m/s, yaw rate rad/s) at 20 Hz for a while, as nav would.
    Drive {
        #[arg(allow_negative_numbers = true)]
        vx: f64,
        #[arg(allow_negative_numbers = true, default_value_t = 0.0)]
        vy: f64,
        #[arg(allow_negative_numbers = true, default_value_t = 0.0)]
        yaw_rate: f64,
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Send a /goal_pose (x, y in `base` or `odom`) and wait until the arbiter reports it reached.
    Goal {
        #[arg(allow_negative_numbers = true)]
        x: f64,
        #[arg(allow_negative_numbers = true)]
        y: f64,
        #[arg(long, default_value = "base")]
        frame: String,
        #[arg(long, default_value_t = 60.0)]
        timeout: f64,
    },
    /// Record topics into a rosbag2 bag (MCAP storage) until Ctrl-C.
    Record {
        /// The bag folder to create (default: runs/bag-<time>).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Record only topics matching this regular expression.
        #[arg(long)]
        include: Option<String>,
        /// Do not record topics matching this regular expression.
        #[arg(long)]
        exclude: Option<String>,
        /// Stop after this many seconds (0: until Ctrl-C).
        #[arg(long, default_value_t = 0.0)]
        duration: f64,
        /// Params file, when started by `abot launch` (params: output, include, exclude, duration_s).
        #[arg(long)]
        params: Option<PathBuf>,
    },
    /// Publish a bag back into DDS, with /clock from the recorded times.
    Replay {
        bag: PathBuf,
        /// Speed as a multiple of real time.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// As fast as possible.
        #[arg(long)]
        fast: bool,
        #[arg(long)]
        include: Option<String>,
        #[arg(long)]
        exclude: Option<String>,
        /// Rename a topic: /from:=/to (repeatable).
        #[arg(long)]
        remap: Vec<String>,
        /// Start again at the end.
        #[arg(long = "loop")]
        looping: bool,
        /// Do not publish /clock.
        #[arg(long)]
        no_clock: bool,
        /// Seconds to let subscribers discover the replay before the first sample, and to let
        /// the last ones land before exiting.
        #[arg(long, default_value_t = 1.0)]
        wait: f64,
    },
    /// Topics, types, counts, rates and duration of a bag (like `ros2 bag info`).
    Info { bag: PathBuf },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
    /// Random but valid operator and nav traffic (skills, /cmd_vel, goals, clips, e-stop, node
    /// kills and stops) against the realtime demo graph: falls, limit violations, deadline misses,
    /// message loss, per-node RSS and CPU over time (a plot in the output folder).
    Soak {
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Seed of the operator's choices (the same seed, the same sequence of actions).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The graph to soak.
        #[arg(long, default_value = "launch_configs/sim.yaml")]
        config: PathBuf,
        /// Fail when a node's RSS grows more than this within one process life, MB.
        #[arg(long, default_value_t = 32.0)]
        rss_growth_mb: f64,
        /// Operator traffic only: no node kills or stops.
        #[arg(long)]
        no_faults: bool,
        /// Seconds between resource samples.
        #[arg(long, default_value_t = 5.0)]
        sample_s: f64,
        /// Output folder (default runs/soak-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// DDS Security keystores (SROS2 layout).
    Keystore {
        #[command(subcommand)]
        which: KeystoreCommand,
    },
    /// The report's evaluation protocols in the lockstep sim, our numbers beside the report's.
    Eval {
        #[command(subcommand)]
        which: EvalCommand,
    },
}

#[derive(Subcommand)]
enum KeystoreCommand {
    /// Make a keystore (or add the policy's enclaves to one, keeping its CA): a CA, the signed
    /// governance, and per enclave an identity and signed permissions.
    Create {
        /// The keystore's folder (a launch config's `dds.security.keystore`).
        keystore: PathBuf,
        /// Open topics, protection and each enclave's topics.
        #[arg(long, default_value = "launch_configs/security_policy.yaml")]
        policy: PathBuf,
    },
}

#[derive(Subcommand)]
enum EvalCommand {
    /// Robust baseline (Table 5: payload x CoM x lateral push), omnidirectional tracking
    /// (Table 9: 40 m forward, 5 m lateral, 5 m backward), the command envelope (a grid over
    /// it, and seeded random command sequences), and the fault response to shoves.
    Locomotion {
        /// A smaller grid (4 robust runs, 2 tracking profiles, 3 envelope cells, 30 s of random
        /// commands, 2 shoves per fault response) for a quick look.
        #[arg(long)]
        quick: bool,
        /// Which part: `all`, `envelope` (grid and random sequences), `tables` (Tables 5 and 9) or
        /// `faults` (the tilt guard's response to shoves, old and new on the same seeds).
        #[arg(long, default_value = "all")]
        part: String,
        /// Random command sequences: how many (seeds 1..=N) and how long each, in minutes.
        #[arg(long, default_value_t = 2)]
        sequences: u64,
        #[arg(long, default_value_t = 5.0)]
        sequence_minutes: f64,
        /// Fault responses: how many seeded shoves each (seeds 1..=N).
        #[arg(long, default_value_t = 16)]
        fault_seeds: u64,
        /// The locomotion runner's backend: `gait` (the trot) or `onnx` (a learned policy).
        #[arg(long, default_value = "gait")]
        backend: String,
        /// The `onnx` backend's policy (default: the shipped student, policies/locomotion_student).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Output folder (default runs/eval-locomotion-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// IK reference planning accuracy (Table 11a): sampled hand targets in front of the robot,
    /// solved by the ik_reference core; error, solve time and refusals beside the report.
    Ik {
        /// How many targets (the report's 2,048).
        #[arg(long, default_value_t = 2048)]
        samples: usize,
        /// 256 targets, for a quick look (in CI).
        #[arg(long)]
        quick: bool,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (default runs/eval-ik-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Closed-loop handshakes (Table 11b) in the lockstep sim with the person placed at random:
    /// e_IK, e_track,C, e_track,B, e_exec, fusion error, time to the hold, beside the report.
    Handshake {
        #[arg(long, default_value_t = 20)]
        trials: usize,
        /// 3 trials, for a quick look (in CI).
        #[arg(long)]
        quick: bool,
        /// Instead of the trials: this many handshakes in a row on one graph, the person holding
        /// the hand out again after each (the report's 50 without a fall).
        #[arg(long)]
        consecutive: Option<usize>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The person takes the paw once it is this near the palm, m (default: the sim person's
        /// own, 0.10): small enough, the person never takes it and e_exec is the tracker's alone.
        #[arg(long)]
        grab_radius_m: Option<f64>,
        /// Output folder (default runs/eval-handshake-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The LiDAR memory's height map against the true terrain while walking at 0.5 m/s, with and
    /// without ego-motion compensation.
    HeightMap {
        #[arg(long, default_value = "rough")]
        scene: String,
        #[arg(long, default_value_t = 3)]
        level: u32,
        /// Seconds of walking.
        #[arg(long, default_value_t = 6.0)]
        seconds: f64,
        /// Output folder (default runs/eval-height-map-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The all-terrain curriculum (§5.2.3, Table 12): blind, full, no-memory and no-ego methods
    /// over the terrains' levels, in parallel lockstep graphs; success, max level, bad impulse,
    /// unsafe footholds and energy beside the report.
    Terrain {
        /// Two methods (blind, full), two terrains (flat, stairs_up), levels 0-1, one repeat.
        #[arg(long)]
        quick: bool,
        /// Comma-separated: blind, full, no-memory, no-ego.
        #[arg(long, value_delimiter = ',', default_value = "blind,full,no-memory,no-ego")]
        methods: Vec<String>,
        /// Comma-separated terrains (default: all eight).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "flat,rough,obstacles,slope,stairs_up,stairs_down,platform,gap"
        )]
        terrains: Vec<String>,
        /// Rollouts per level (the report's 10).
        #[arg(long, default_value_t = 10)]
        repeats: usize,
        /// The curriculum's top level (0-9).
        #[arg(long, default_value_t = 9)]
        max_level: u32,
        /// Parallel graphs (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (default runs/eval-terrain-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Plays every clip of motions/ in the lockstep sim: MPJPE and success rate (Table 2 layout).
    Tracking {
        /// The tracker backend: `reference` (PD on the reference) or `flow` (the ONNX policy).
        #[arg(long, default_value = "reference")]
        backend: String,
        /// The `flow` backend's policy folder (default: the tracker's, the trained student).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// The motion library to play: `motions` (the curated library) or a generated set
        /// (`policies/train/data_engine.py`).
        #[arg(long, default_value = "motions")]
        motions: PathBuf,
        /// Only the first N clips of the library (by name).
        #[arg(long)]
        limit: Option<usize>,
        /// Output folder (default runs/eval-tracking-<time>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Round-trip latency Rust→Rust and Rust→Python→Rust on loopback, at a fixed send rate.
    Latency {
        /// Seconds per measurement.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Send rate, Hz (the motor loop's 200 Hz by default, §4.2).
        #[arg(long, default_value_t = 200.0)]
        rate: f64,
    },
    /// The motor bridge's 200 Hz loop on absolute deadlines beside a naive sleep loop: jitter, misses.
    Bridge {
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
    },
    /// The realtime demo's robot states on their way to the controllers: how many the bridge
    /// relays on /motor_bridge/lowstate, and how much later than they came from the robot.
    Relay {
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
    },
    /// Real-time factor of the lockstep sim graph with its three nodes.
    Lockstep {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
    },
    /// The recorder's CPU on the running demo graph, and replay throughput of what it recorded.
    Record {
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
    },
    /// One motion-tracker tick (flow backend) in Rust on tract and on onnxruntime, beside Python onnxruntime.
    Tracker {
        #[arg(long, default_value_t = 1000)]
        iterations: usize,
        /// The flow policy's folder (default: the tracker's, the trained student).
        #[arg(long, default_value = motion_tracker::params::DEFAULT_FLOW_POLICY)]
        policy: PathBuf,
    },
    /// The LiDAR memory per 86k-point scan beside a naive memory; a scan over iceoryx2 beside
    /// PointCloud2 over DDS.
    Lidar {
        #[arg(long, default_value_t = 200)]
        scans: usize,
    },
}

fn main() -> ExitCode {
    // The recorder, the launcher and the benchmarks' nodes run for hours too.
    abot_runtime::malloc::bound_retained_memory(true);
    let cli = Cli::parse();
    let result = match cli.command {
        Verb::Launch { config, run_dir, record, record_include, keystore, set } => {
            launch::run(&config, launch::LaunchOptions { run_dir, force_record: record, record_include, keystore, set })
        }
        Verb::Echo { params } => ping::echo_main(params),
        Verb::Ping { params } => ping::ping_main(params),
        Verb::Command { skill, motion, text, timeout } => {
            command::command(&skill, motion, text, std::time::Duration::from_secs_f64(timeout))
        }
        Verb::Estop => command::estop(),
        Verb::Drive { vx, vy, yaw_rate, seconds } => command::drive(vx, vy, yaw_rate, seconds),
        Verb::Goal { x, y, frame, timeout } => command::goal(x, y, &frame, std::time::Duration::from_secs_f64(timeout)),
        Verb::Record { output, include, exclude, duration, params } => {
            bag::record(bag::RecordOptions { output, include, exclude, duration_s: duration }, params)
        }
        Verb::Replay { bag, rate, fast, include, exclude, remap, looping, no_clock, wait } => bag::replay(
            &bag,
            bag::ReplayOptions { rate, fast, include, exclude, remap, looping, clock: !no_clock, wait_s: wait },
        ),
        Verb::Info { bag } => bag::info(&bag),
        Verb::Keystore { which: KeystoreCommand::Create { keystore, policy } } => {
            keystore::create(&keystore, &policy).map(|()| ExitCode::SUCCESS)
        }
        Verb::Bench { which: BenchCommand::Latency { seconds, rate } } => bench::latency(seconds, rate),
        Verb::Bench { which: BenchCommand::Bridge { seconds } } => bench::bridge(seconds),
        Verb::Bench { which: BenchCommand::Lockstep { seconds } } => bench::lockstep(seconds),
        Verb::Bench { which: BenchCommand::Relay { seconds } } => bench::relay(seconds),
        Verb::Bench { which: BenchCommand::Record { seconds } } => bench::record(seconds),
        Verb::Bench { which: BenchCommand::Tracker { iterations, policy } } => bench::tracker(iterations, &policy),
        Verb::Bench { which: BenchCommand::Lidar { scans } } => bench_lidar::lidar(scans),
        Verb::Eval {
            which:
                EvalCommand::Locomotion { quick, out, part, sequences, sequence_minutes, fault_seeds, backend, policy },
        } => eval::locomotion(eval::EvalOptions {
            quick,
            out,
            part,
            sequences,
            sequence_minutes,
            fault_seeds,
            backend,
            policy,
        }),
        Verb::Soak { minutes, seed, config, rss_growth_mb, no_faults, sample_s, out } => {
            soak::soak(soak::SoakOptions { minutes, seed, config, out, rss_growth_mb, faults: !no_faults, sample_s })
        }
        Verb::Eval { which: EvalCommand::Tracking { backend, policy, motions, limit, out } } => {
            eval::tracking(eval::TrackingOptions { backend, policy, motions, limit }, out)
        }
        Verb::Eval { which: EvalCommand::Handshake { consecutive: Some(n), grab_radius_m, out, .. } } => {
            eval_handshake::consecutive(n, grab_radius_m, out)
        }
        Verb::Eval { which: EvalCommand::Handshake { trials, quick, seed, grab_radius_m, out, consecutive: None } } => {
            eval_handshake::handshake(if quick { 3 } else { trials }, seed, grab_radius_m, out)
        }
        Verb::Eval { which: EvalCommand::HeightMap { scene, level, seconds, out } } => {
            eval_lidar::height_map(scene, level, seconds, out)
        }
        Verb::Eval {
            which: EvalCommand::Terrain { quick, methods, terrains, repeats, max_level, jobs, seed, out },
        } => {
            let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            eval_terrain::terrain(if quick {
                eval_terrain::Options::quick(jobs, seed, out)
            } else {
                eval_terrain::Options { methods, terrains, repeats, max_level, jobs, seed, out }
            })
        }
        Verb::Eval { which: EvalCommand::Ik { samples, quick, seed, out } } => {
            eval_ik::ik(if quick { 256 } else { samples }, seed, out)
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("abot: {e:#}");
            ExitCode::FAILURE
        }
    }
}
