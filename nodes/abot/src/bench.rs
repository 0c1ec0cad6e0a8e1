//! `abot bench latency`: round trips of an abot_msgs/LowState on loopback at the motor-loop rate,
//! through a Rust echo node and through a Python (cyclonedds) echo node, in one run.

use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};

use abot_runtime::dds::DomainLease;
use abot_runtime::rate::summarize;
use abot_runtime::{NodeFile, NodeSetup, Shell};
use anyhow::{Context, Result};

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn spawn_echo(kind: &str, domain: u16, dir: &std::path::Path) -> Result<Child> {
    let root = repo_root();
    let mut command = match kind {
        "rust" => {
            let file = NodeFile {
                name: "bench_echo".into(),
                namespace: String::new(),
                use_sim_time: false,
                dds: Default::default(),
                params: serde_yaml::from_str("{sub_topic: /bench/ping, pub_topic: /bench/pong}")?,
            };
            let path = dir.join("bench_echo.yaml");
            std::fs::write(&path, serde_yaml::to_string(&file)?)?;
            let mut c = Command::new(std::env::current_exe()?);
            c.arg("echo").arg("--params").arg(path);
            c
        }
        _ => {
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
    command.spawn().with_context(|| format!("starting the {kind} echo (run tools/setup-python.sh for the Python one)"))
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
        "{:<24} {:>8} {:>8} {:>12} {:>12} {:>12}",
        "path", "sent", "echoed", "median (us)", "p99 (us)", "max (us)"
    );
    for kind in ["rust", "python"] {
        let mut echo = spawn_echo(kind, lease.domain, &dir)?;
        let file = NodeFile {
            name: format!("bench_ping_{kind}"),
            namespace: String::new(),
            use_sim_time: false,
            dds: Default::default(),
            params: serde_yaml::Value::Null,
        };
        let mut setup = NodeSetup::from_node_file(file)?;
        setup.domain = lease.domain;
        let mut shell = Shell::start(&setup)?;
        let result = crate::ping::run_pinger(&mut shell, "/bench/pong", "/bench/ping", rate, seconds);
        drop(shell);
        let _ = echo.kill();
        let _ = echo.wait();
        let result = result?;
        let s = summarize(result.rtts_ns.iter().copied());
        let label = if kind == "rust" { "Rust -> Rust -> Rust" } else { "Rust -> Python -> Rust" };
        println!(
            "{label:<24} {:>8} {:>8} {:>12.1} {:>12.1} {:>12.1}",
            result.sent,
            result.rtts_ns.len(),
            s.p50 as f64 / 1e3,
            s.p99 as f64 / 1e3,
            s.max as f64 / 1e3
        );
    }
    println!("reference (ARCHITECTURE.md, these VMs): Rust->Rust ~150 us median, Rust->Python->Rust ~350 us median");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(ExitCode::SUCCESS)
}
