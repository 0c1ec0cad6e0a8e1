//! `abot`: the one command of the ABot-C0 runtime. `abot launch` runs a node graph from a launch
//! config; `abot echo` / `abot ping` are small DDS nodes for checks; `abot bench latency` measures
//! round trips on loopback.

mod bench;
mod launch;
mod ping;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "abot", version, about = "ABot-C0 runtime: launch the node graph, probe and benchmark it")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start every process of a graph from a launch config; Ctrl-C stops them all.
    Launch {
        /// The launch config, e.g. launch_configs/sim.yaml.
        config: PathBuf,
        /// Where params files and logs of this run go (default: runs/<graph>-<time>).
        #[arg(long)]
        run_dir: Option<PathBuf>,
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
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Launch { config, run_dir } => launch::run(&config, run_dir),
        Command::Echo { params } => ping::echo_main(params),
        Command::Ping { params } => ping::ping_main(params),
        Command::Bench { which: BenchCommand::Latency { seconds, rate } } => bench::latency(seconds, rate),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("abot: {e:#}");
            ExitCode::FAILURE
        }
    }
}
