//! Benchmarks: `abot bench latency` (DDS round trips Rust->Rust and Rust->Python->Rust at 200 Hz),
//! `abot bench bridge` (the motor loop's timing beside a naive sleep loop), `abot bench lockstep`
//! (real-time factor of the lockstep sim graph).

use abot_msgs::topics;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::Duration;

use abot_runtime::dds::{DdsSecurity, DomainLease};
use abot_runtime::rate::summarize;
use abot_runtime::{NodeFile, NodeSetup, Shell};
use anyhow::{Context, Result};

use crate::eval::repo_root;
use crate::keystore::{write_keystore, Grant, Policy, Protection};

/// A tool node on the benchmark's own domain.
pub(crate) fn bench_shell(name: &str, domain: u16) -> Result<Shell> {
    secure_bench_shell(name, domain, None)
}

/// [`bench_shell`], secured with `keystore` when given (its enclave is the node's name).
fn secure_bench_shell(name: &str, domain: u16, keystore: Option<&Path>) -> Result<Shell> {
    let mut setup = NodeSetup::from_node_file(NodeFile::loopback(name))?;
    setup.domain = domain;
    setup.dds.security = keystore.map(|k| DdsSecurity { keystore: k.into(), enclave: None });
    Ok(Shell::start(&setup)?)
}

/// The paths `abot bench latency` times: the echo's language, and DDS Security's protection.
#[derive(Debug, Clone, Copy, PartialEq)]
enum EchoPath {
    Rust,
    Python,
    Secure(Protection),
}

/// A keystore for the benchmark's two Rust nodes, with the graph's governance
/// (launch_configs/security_policy.yaml) at `protection`.
fn bench_keystore(dir: &Path, protection: Protection) -> Result<PathBuf> {
    let mut policy = Policy::read(&repo_root().join("launch_configs/security_policy.yaml"))?;
    policy.data_protection = protection;
    let grant = |publish: &str, subscribe: &str| Grant {
        publish: vec![publish.into()],
        subscribe: vec![subscribe.into()],
        parameter_client: false,
    };
    policy.enclaves = [
        ("/bench_echo".to_string(), grant("/bench/pong", "/bench/ping")),
        ("/bench_ping_secure".to_string(), grant("/bench/ping", "/bench/pong")),
    ]
    .into();
    let keystore = dir.join(format!("keystore-{protection:?}"));
    write_keystore(&keystore, &policy)?;
    Ok(keystore)
}

fn spawn_echo(kind: EchoPath, domain: u16, dir: &std::path::Path, keystore: Option<&Path>) -> Result<Child> {
    let root = repo_root();
    let mut command = match kind {
        EchoPath::Rust | EchoPath::Secure(_) => {
            let mut file = NodeFile {
                params: serde_yaml::from_str("{sub_topic: /bench/ping, pub_topic: /bench/pong}")?,
                ..NodeFile::loopback("bench_echo")
            };
            file.dds.security = keystore.map(|k| DdsSecurity { keystore: k.into(), enclave: None });
            let path = dir.join("bench_echo.yaml");
            std::fs::write(&path, serde_yaml::to_string(&file)?)?;
            let mut c = Command::new(std::env::current_exe()?);
            c.arg("echo").arg("--params").arg(path);
            c
        }
        EchoPath::Python => {
            let python = root.join(".venv/bin/python");
            let mut c = Command::new(&python);
            c.arg(root.join("tests/python/dds_echo.py"))
                .args(["--type", "abot_msgs/LowState", "--sub", "/bench/ping", "--pub", "/bench/pong"])
                .env(
                    "CYCLONEDDS_URI",
                    format!("file://{}", root.join("launch_configs/cyclonedds-loopback.xml").display()),
                );
            c
        }
    };
    command.env("ROS_DOMAIN_ID", domain.to_string()).stdin(Stdio::null()).stdout(Stdio::null());
    command
        .spawn()
        .with_context(|| format!("starting the {kind:?} echo (run tools/setup-python.sh for the Python one)"))
}

pub fn latency(seconds: f64, rate: f64) -> Result<ExitCode> {
    let lease = DomainLease::acquire()?;
    let dir = std::env::temp_dir().join(format!("abot-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    println!(
        "round trip of abot_msgs/LowState ({} B payload) on loopback, ROS_DOMAIN_ID {}, {rate} Hz for {seconds} s each",
        abot_msgs::encode(&abot_msgs::abot_msgs::msg::LowState::default())?.len(),
        lease.domain
    );
    println!(
        "{:<30} {:>8} {:>8} {:>12} {:>12} {:>12}",
        "path", "sent", "echoed", "median (us)", "p99 (us)", "max (us)"
    );
    let paths = [
        (EchoPath::Rust, "Rust -> Rust -> Rust"),
        (EchoPath::Python, "Rust -> Python -> Rust"),
        (EchoPath::Secure(Protection::Sign), "Rust -> Rust, DDS Sec sign"),
        (EchoPath::Secure(Protection::Encrypt), "Rust -> Rust, DDS Sec encrypt"),
    ];
    for (kind, label) in paths {
        let keystore = match kind {
            EchoPath::Secure(protection) => Some(bench_keystore(&dir, protection)?),
            _ => None,
        };
        let mut echo = spawn_echo(kind, lease.domain, &dir, keystore.as_deref())?;
        let name = match kind {
            EchoPath::Rust => "bench_ping_rust",
            EchoPath::Python => "bench_ping_python",
            EchoPath::Secure(_) => "bench_ping_secure",
        };
        let mut shell = secure_bench_shell(name, lease.domain, keystore.as_deref())?;
        let result = crate::ping::run_pinger(&mut shell, "/bench/pong", "/bench/ping", rate, seconds);
        drop(shell);
        let _ = echo.kill();
        let _ = echo.wait();
        let result = result?;
        let s = summarize(result.rtts_ns.iter().copied());
        println!(
            "{label:<30} {:>8} {:>8} {:>12.1} {:>12.1} {:>12.1}",
            result.sent,
            result.rtts_ns.len(),
            s.p50 as f64 / 1e3,
            s.p99 as f64 / 1e3,
            s.max as f64 / 1e3
        );
    }
    println!(
        "reference (docs/ARCHITECTURE.md, these VMs): Rust->Rust ~150 us median, Rust->Python->Rust ~350 us median"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(ExitCode::SUCCESS)
}

/// Period statistics of one timing loop.
fn report(label: &str, periods: &[i64], period: i64, missed: u64) {
    let jitter = summarize(periods.iter().map(|p| (p - period).abs()));
    println!(
        "{label:<46} {:>7} {:>10.1} {:>10.1} {:>10.1} {:>8}",
        periods.len(),
        jitter.p50 as f64 / 1e3,
        jitter.p99 as f64 / 1e3,
        jitter.max as f64 / 1e3,
        missed
    );
}

/// `abot bench bridge`: the motor bridge's 200 Hz loop on absolute deadlines (with its real per-tick
/// work: core tick, CDR encoding, DDS publish) beside a naive `sleep(period)` loop doing the same,
/// then under each real-time setting a robot config can ask for (`realtime:` of a launch config
/// node), side by side in one run. A setting the system refuses is said, and its row runs without it.
pub fn bridge(seconds: f64) -> Result<ExitCode> {
    use abot_msgs::abot_msgs::msg::{LowCmd, LowState};
    use abot_robot::RobotModel;
    use abot_runtime::realtime::RealtimeConfig;
    use abot_runtime::time::monotonic_ns;
    use abot_runtime::{qos, Publisher, RateLoop};
    use motor_bridge::{BridgeConfig, BridgeCore};

    let lease = DomainLease::acquire()?;
    let mut shell = bench_shell("bench_bridge", lease.domain)?;
    let mut lowcmd = Publisher::<LowCmd>::new(&mut shell.node, "/bench/lowcmd", qos::ros_default())?;
    let model = RobotModel::tutu();
    let mut core = BridgeCore::new(&model, BridgeConfig::for_robot(&model))?;
    let stand = model.profile().gains.stand;
    let command =
        motor_bridge::posture_command(model.joint_names(), &model.nominal_pose(), stand.kp, stand.kd, "bench");
    let motor_hz = model.profile().rates.motor_hz;
    let period = (1e9 / motor_hz).round() as i64;
    let ticks = (seconds * motor_hz) as usize;
    let mut work = |core: &mut BridgeCore| {
        let now = monotonic_ns();
        core.on_command(&command, now).ok();
        let out = core.tick(now, Some(&LowState::default()));
        lowcmd.publish(out.lowcmd);
    };
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("motor bridge loop, 200 Hz wall clock, {seconds} s each, {cpus} CPUs (period jitter = |actual - 5 ms|)");
    println!("{:<46} {:>7} {:>10} {:>10} {:>10} {:>8}", "loop", "ticks", "p50 (us)", "p99 (us)", "max (us)", "missed");
    // Naive: sleep a period after each tick's work, so work time and oversleep accumulate.
    let mut wakes = Vec::with_capacity(ticks);
    for _ in 0..ticks {
        work(&mut core);
        std::thread::sleep(Duration::from_nanos(period as u64));
        wakes.push(monotonic_ns());
    }
    let naive: Vec<i64> = wakes.windows(2).map(|w| w[1] - w[0]).collect();
    let naive_missed = ((wakes.last().unwrap() - wakes[0]) / period) as u64 + 1 - wakes.len() as u64;
    report("naive sleep(period)", &naive, period, naive_missed);
    // The bridge's loop: absolute deadlines with clock_nanosleep, under each setting, each on a
    // thread of its own so that one row's scheduling does not leak into the next.
    let last_cpu = cpus.saturating_sub(1);
    let fifo = RealtimeConfig {
        priority: Some(80),
        lock_memory: true,
        cpu: Some(last_cpu),
        timer_slack_ns: Some(1),
        spin_us: 0.0,
    };
    let settings = [
        ("absolute deadlines (motor_bridge default)", RealtimeConfig::default()),
        ("+ timer slack 1 ns", RealtimeConfig { timer_slack_ns: Some(1), ..Default::default() }),
        ("+ SCHED_FIFO 80, mlockall, pinned CPU", fifo.clone()),
        ("+ spin 200 us before each deadline", RealtimeConfig { spin_us: 200.0, ..fifo }),
    ];
    let mut refused = Vec::new();
    let mut mean_errors = Vec::new();
    for (label, rt) in settings {
        let (periods, skipped, applied) = std::thread::scope(|scope| {
            scope
                .spawn(|| {
                    let applied = rt.apply();
                    let mut rate = RateLoop::new(abot_runtime::Clock::wall(), motor_hz).with_spin(rt.spin());
                    let mut wakes = Vec::with_capacity(ticks);
                    for _ in 0..ticks {
                        rate.wait();
                        wakes.push(monotonic_ns());
                        work(&mut core);
                    }
                    let periods: Vec<i64> = wakes.windows(2).map(|w| w[1] - w[0]).collect();
                    (periods, rate.skipped(), applied)
                })
                .join()
                .expect("the bench thread")
        });
        let mark = if applied.iter().all(|a| a.result.is_ok()) { "" } else { " *" };
        report(&format!("{label}{mark}"), &periods, period, skipped);
        refused.extend(
            applied.into_iter().filter_map(|a| a.result.err().map(|e| format!("{label}: {} refused: {e}", a.what))),
        );
        mean_errors.push(periods.iter().sum::<i64>() as f64 / periods.len() as f64 - period as f64);
    }
    for line in refused.iter().collect::<std::collections::BTreeSet<_>>() {
        println!("* {line}");
    }
    let drift_naive = naive.iter().sum::<i64>() as f64 / naive.len() as f64 - period as f64;
    println!(
        "mean period error: naive {:+.1} us, absolute deadlines {:+.3} us (drift accumulates only in the naive loop)",
        drift_naive / 1e3,
        mean_errors[0] / 1e3
    );
    Ok(ExitCode::SUCCESS)
}

/// `abot launch CONFIG` in the background on `domain`, its output in `<run_dir>/launch.log`.
pub(crate) fn launch_quietly(
    config: impl AsRef<std::path::Path>,
    run_dir: &std::path::Path,
    domain: u16,
) -> Result<Child> {
    std::fs::create_dir_all(run_dir)?;
    let log = std::fs::File::create(run_dir.join("launch.log"))?;
    Ok(Command::new(std::env::current_exe()?)
        .arg("launch")
        .arg(config.as_ref())
        .arg("--run-dir")
        .arg(run_dir)
        .current_dir(repo_root())
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()?)
}

/// `abot bench relay`: the realtime demo (`sim.yaml`) with a reader of `/tutu/lowstate` (the
/// robot's states) and one of `/motor_bridge/lowstate` (the bridge's relay, as the controllers read it) in one
/// participant: which robot states reach the controllers, by sequence number, and how long after
/// the robot's own sample each arrives (the bridge's part of a state's age; both arrive here over
/// the same loopback DDS). The goal (issue 17): no state lost, at most one 5 ms motor tick.
pub fn relay(seconds: f64) -> Result<ExitCode> {
    use abot_msgs::abot_msgs::msg::LowState;
    use abot_runtime::time::monotonic_ns;
    use abot_runtime::Subscription;
    use std::collections::HashMap;

    let lease = DomainLease::acquire()?;
    let run_dir = std::env::temp_dir().join(format!("abot-bench-relay-{}", std::process::id()));
    let mut graph = launch_quietly("launch_configs/sim.yaml", &run_dir, lease.domain)?;
    let mut shell = bench_shell("bench_relay", lease.domain)?;
    let mut robot = Subscription::on(&mut shell.node, topics::TUTU_LOWSTATE, 512)?;
    let mut relayed = Subscription::<LowState>::on(&mut shell.node, topics::LOWSTATE, 512)?;
    let mut bridge = Subscription::on(&mut shell.node, topics::BRIDGE_STATUS, 16)?;
    relayed.next_within(Duration::from_secs(60)).context("the bridge never relayed a robot state")?;
    let mut status = None;
    let (mut from_robot, mut at_controllers) = (HashMap::new(), HashMap::new());
    let start = std::time::Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        for s in robot.drain() {
            from_robot.entry(s.seq).or_insert_with(monotonic_ns);
        }
        for s in relayed.drain() {
            at_controllers.entry(s.seq).or_insert_with(monotonic_ns);
        }
        status = bridge.take_latest().or(status);
        std::thread::sleep(Duration::from_micros(200));
    }
    // SAFETY: SIGINT to the launcher we started.
    unsafe { libc::kill(graph.id() as i32, libc::SIGINT) };
    let _ = graph.wait();
    // The robot's states of the run's middle: those seen at both ends had time to arrive.
    let (first, last) = (from_robot.keys().min().copied().unwrap_or(0), from_robot.keys().max().copied().unwrap_or(0));
    let counted: Vec<u32> = from_robot.keys().copied().filter(|&s| s > first + 200 && s + 200 < last).collect();
    let lost = counted.iter().filter(|s| !at_controllers.contains_key(s)).count();
    let ages = summarize(counted.iter().filter_map(|s| Some(at_controllers.get(s)? - from_robot[s])));
    println!(
        "realtime demo, {seconds} s: robot states (/tutu/lowstate) and the bridge's relay (/motor_bridge/lowstate) at one reader"
    );
    println!(
        "  robot states: {}; not relayed: {lost} ({:.2} %)",
        counted.len(),
        100.0 * lost as f64 / counted.len().max(1) as f64
    );
    println!(
        "  relayed later than the robot's sample by: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (goal: every state, within one 5 ms tick)",
        ages.p50 as f64 / 1e6,
        ages.p99 as f64 / 1e6,
        ages.max as f64 / 1e6
    );
    if let Some(b) = status {
        println!(
            "  the bridge's 200 Hz loop (its last status, over its last 2000 ticks): jitter p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {} overruns in {} ticks",
            b.jitter_p50_us, b.jitter_p99_us, b.jitter_max_us, b.overruns, b.ticks
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `abot bench lockstep`: real-time factor of the lockstep stand graph (sim + bridge + arbiter).
pub fn lockstep(seconds: f64) -> Result<ExitCode> {
    use abot_msgs::rosgraph_msgs::msg::Clock as ClockMsg;
    use abot_runtime::time::from_ros_time;
    use abot_runtime::{qos, Subscription};

    let lease = DomainLease::acquire()?;
    let run_dir = std::env::temp_dir().join(format!("abot-bench-lockstep-{}", std::process::id()));
    let mut graph = launch_quietly("launch_configs/sim_stand.yaml", &run_dir, lease.domain)?;
    let mut shell = bench_shell("bench_clock", lease.domain)?;
    let mut clock = Subscription::<ClockMsg>::new(&mut shell.node, topics::CLOCK.name, qos::sensor())?;
    let first = clock.next_within(Duration::from_secs(30)).context("the lockstep graph never started its clock")?;
    let (t0, w0) = (from_ros_time(&first.clock), std::time::Instant::now());
    let mut last = t0;
    while w0.elapsed().as_secs_f64() < seconds {
        if let Some(c) = clock.next_within(Duration::from_millis(100)) {
            last = from_ros_time(&c.clock);
        }
    }
    let wall = w0.elapsed().as_secs_f64();
    // SAFETY: SIGINT to the launcher we started.
    unsafe { libc::kill(graph.id() as i32, libc::SIGINT) };
    let _ = graph.wait();
    let sim = (last - t0) as f64 / 1e9;
    println!("lockstep sim_stand graph (mujoco_sim + motor_bridge + behavior_arbiter, 3 processes over DDS):");
    println!(
        "  {sim:.2} s of sim time in {wall:.2} s of wall time: real-time factor {:.2} ({:.0} ticks/s)",
        sim / wall,
        sim / wall * abot_robot::RobotModel::tutu().profile().rates.motor_hz
    );
    Ok(ExitCode::SUCCESS)
}

/// Decodes a payload into its static type (and drops it).
struct Decode<'a>(&'a [u8]);

impl abot_msgs::TypeVisitor for Decode<'_> {
    type Output = Result<(), abot_msgs::CodecError>;
    fn visit<M: abot_msgs::RosMessage + abot_msgs::Sample>(self) -> Self::Output {
        abot_msgs::decode::<M>(self.0).map(drop)
    }
}

/// CPU seconds (user + system) of a process so far, from /proc.
pub(crate) fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    Some(ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64)
}

/// The graph's processes: those started with a params file inside `run_dir`.
pub(crate) fn graph_processes(run_dir: &std::path::Path) -> Vec<(String, u32)> {
    let needle = run_dir.join("params").display().to_string();
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else { continue };
        let args: Vec<String> = cmdline.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if let Some(params) = args.iter().find(|a| a.starts_with(&needle)) {
            let name =
                std::path::Path::new(params).file_stem().map_or("?".into(), |s| s.to_string_lossy().into_owned());
            out.push((name, pid));
        }
    }
    out.sort();
    out
}

/// `abot bench record`: the demo graph (sim.yaml, real time, recording on) standing for `seconds`:
/// the recorder's CPU beside the other nodes', then the bag read, decoded and replayed as fast as
/// possible, as a multiple of real time.
pub fn record(seconds: f64) -> Result<ExitCode> {
    let lease = DomainLease::acquire()?;
    // The operator commands below use this process's domain: the graph's.
    std::env::set_var("ROS_DOMAIN_ID", lease.domain.to_string());
    let run_dir = std::env::temp_dir().join(format!("abot-bench-record-{}", std::process::id()));
    let mut graph = launch_quietly("launch_configs/sim.yaml", &run_dir, lease.domain)?;
    crate::command::command("stand", None, None, Duration::from_secs(30))?;
    std::thread::sleep(Duration::from_secs(3));
    let processes = graph_processes(&run_dir);
    let before: Vec<f64> = processes.iter().map(|(_, pid)| cpu_seconds(*pid).unwrap_or(0.0)).collect();
    let t0 = std::time::Instant::now();
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let wall = t0.elapsed().as_secs_f64();
    let after: Vec<f64> = processes.iter().map(|(_, pid)| cpu_seconds(*pid).unwrap_or(0.0)).collect();
    // SAFETY: SIGINT to the launcher we started.
    unsafe { libc::kill(graph.id() as i32, libc::SIGINT) };
    graph.wait()?;
    println!("demo graph (sim.yaml, real time, robot standing) for {wall:.1} s, CPU per process (100% = one core):");
    let mut total = 0.0;
    for ((name, _), (b, a)) in processes.iter().zip(before.iter().zip(&after)) {
        let share = (a - b) / wall * 100.0;
        total += share;
        println!("  {name:<18} {share:6.1} %");
    }
    println!("  {:<18} {total:6.1} %", "all");
    let bag = run_dir.join("bag");
    // Read + decode every message, no DDS.
    let t = std::time::Instant::now();
    let recording = abot_recorder::read(&bag)?;
    let mut decoded = 0usize;
    for m in &recording.messages {
        abot_msgs::visit_type(&recording.channel(m).type_name, Decode(&m.data)).context("known type")??;
        decoded += 1;
    }
    let read_s = t.elapsed().as_secs_f64();
    let span = recording.messages.last().map_or(0, |l| l.log_time - recording.messages[0].log_time) as f64 / 1e9;
    println!("read and decoded {decoded} messages ({span:.1} s of recording) in {read_s:.3} s: {:.0}x real time (target >= 100x)", span / read_s);
    println!("replay as fast as possible, publishing on DDS:");
    crate::bag::replay(
        &bag,
        crate::bag::ReplayOptions {
            rate: 1.0,
            fast: true,
            include: None,
            exclude: None,
            remap: Vec::new(),
            looping: false,
            clock: true,
            wait_s: 0.0,
        },
    )?;
    let _ = std::fs::remove_dir_all(&run_dir);
    Ok(ExitCode::SUCCESS)
}

/// `abot bench tracker`: one motion-tracker tick with the flow backend (observation, VAE, encoder,
/// 5 Euler steps of the velocity head, residual, targets) in Rust/tract, beside the same models run
/// per tick by Python onnxruntime in the same run.
pub fn tracker(iterations: usize, policy: &Path) -> Result<ExitCode> {
    use abot_msgs::abot_msgs::msg::{LowState, MotionReference};
    use abot_policy::Engine;
    use abot_robot::RobotModel;
    use motion_tracker::flow::FlowPolicy;
    use motion_tracker::tracker::{Backend, FlowState, TrackerCore};

    let root = repo_root();
    let model = RobotModel::from_urdf_file(root.join("urdf/tutu.urdf"))?;
    let library = abot_policy::find_onnxruntime_in(&root).context("no libonnxruntime (tools/setup-python.sh)")?;
    // The tracker's step on each engine, one after the other, then Python onnxruntime on the models.
    let mut rows = Vec::new();
    for engine in [Engine::Tract, Engine::Onnxruntime { library }] {
        let motions = motion_tracker::Library::load(&root.join("motions"), &model)?;
        let loaded = FlowPolicy::load_with(&root.join(policy), &model, 0, &engine).map_err(anyhow::Error::msg)?;
        let flow = Backend::Flow(Box::new(FlowState::new(loaded)));
        let mut core = TrackerCore::new(model.clone(), motions, flow, 50.0);
        let mut state = LowState::default();
        for (j, q) in model.nominal_pose().iter().enumerate() {
            state.motor_state[j].q = *q;
        }
        state.imu_orientation.w = 1.0;
        core.on_lowstate(state.clone(), 0);
        core.on_request(MotionReference { name: "bow".into(), ..Default::default() }, 0).map_err(anyhow::Error::msg)?;
        let mut times = Vec::with_capacity(iterations);
        for k in 0..iterations + 20 {
            let now = k as i64 * 20_000_000;
            state.header.stamp = abot_runtime::time::to_ros_time(now);
            core.on_lowstate(state.clone(), now);
            let start = std::time::Instant::now();
            core.step(now).context("the tracker produced no targets")?;
            if k >= 20 {
                times.push(start.elapsed().as_nanos() as i64);
            }
        }
        let s = summarize(times.into_iter());
        rows.push((format!("Rust, {} (the tracker's step)", engine.name()), s.p50 as f64 / 1e3, s.p99 as f64 / 1e3));
    }
    let python = Command::new(root.join(".venv/bin/python"))
        .arg(root.join("policies/ort_tick_bench.py"))
        .args(["--iterations", &iterations.to_string(), "--tracking"])
        .arg(root.join(policy))
        .output()
        .context("running policies/ort_tick_bench.py")?;
    let report: serde_json::Value = serde_json::from_slice(&python.stdout)
        .with_context(|| format!("ort_tick_bench.py: {}", String::from_utf8_lossy(&python.stderr)))?;
    let ort_median = report["median_us"].as_f64().unwrap_or(f64::NAN);
    let ort_p99 = report["p99_us"].as_f64().unwrap_or(f64::NAN);
    println!(
        "motion tracker tick, flow backend (obs + VAE + encoder + 5 velocity-head steps + residual), {}, {iterations} ticks:",
        policy.display()
    );
    println!("  {:<42} {:>10} {:>10} {:>18}", "", "median", "p99", "median / Python");
    for (label, median, p99) in &rows {
        println!("  {label:<42} {median:>7.0} us {p99:>7.0} us {:>17.2}x", median / ort_median);
    }
    println!(
        "  {:<42} {ort_median:>7.0} us {ort_p99:>7.0} us {:>17.2}x",
        "Python onnxruntime 1 thread (models only)", 1.0
    );
    println!("  goal: ours <= 0.5x Python onnxruntime's median; <= 1 ms median");
    Ok(ExitCode::SUCCESS)
}
