//! `abot eval locomotion --part faults`: what the arbiter's tilt guard does to a robot that a
//! shove has tipped while walking. Seeded lateral shoves, strong enough to trip the guard in
//! most runs, are replayed against each fault response of the state graph on the same seeds; each
//! run goes on after the trip, so where the robot ends up (right side up, on its side, on its back) is
//! seen, not only that it tripped.

use std::io::Write;
use std::path::{Path, PathBuf};

use abot_runtime::time::Nanos;
use anyhow::{Context, Result};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_yaml::Value;

use crate::eval::{config_with_params, progress, repo_root, run_schedule_until, Run, SEC, WALK_AT};

const GRAPH: &str = "launch_configs/behavior_graph.yaml";
/// The walk the shove meets: forward at half a metre per second.
const WALK: Vector3<f64> = Vector3::new(0.5, 0.0, 0.0);
/// Each run goes on this long after the shove starts.
const AFTER_SHOVE: Nanos = 6 * SEC;

/// One seeded shove: world-frame lateral force (N, sign = direction), from `at` for `duration_s`.
#[derive(Debug, Clone, Copy)]
pub struct Shove {
    pub seed: u64,
    pub force_n: f64,
    pub duration_s: f64,
    pub at: Nanos,
}

/// Shoves of 110–170 N for 0.15–0.2 s (17–34 N·s: about 1.1–2.3 m/s of sideways velocity for
/// Tutu's 15 kg) to either side, 3–5 s into the walk; most trip the 30° guard.
pub fn shove(seed: u64) -> Shove {
    let mut rng = StdRng::seed_from_u64(seed);
    let magnitude = rng.random_range(110.0..170.0);
    let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
    let duration_s = rng.random_range(0.15..0.2);
    let at = WALK_AT + (rng.random_range(3.0..5.0) * 1e9) as Nanos;
    Shove { seed, force_n: side * magnitude, duration_s, at }
}

/// Where the robot ended: the tilt of its last second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Upright,
    OnItsSide,
    OnItsBack,
}

impl Outcome {
    fn of(tilt_deg: f64) -> Outcome {
        if tilt_deg < 45.0 {
            Outcome::Upright
        } else if tilt_deg < 135.0 {
            Outcome::OnItsSide
        } else {
            Outcome::OnItsBack
        }
    }

    fn name(self) -> &'static str {
        match self {
            Outcome::Upright => "right side up",
            Outcome::OnItsSide => "on its side",
            Outcome::OnItsBack => "on its back",
        }
    }
}

/// A fault response: the shipped graph with some states changed.
pub struct Response {
    pub name: &'static str,
    pub what: &'static str,
    pub edit: fn(&mut Value),
}

/// One run's result.
pub struct Trial {
    pub shove: Shove,
    pub tripped: bool,
    pub worst_tilt_deg: f64,
    pub outcome: Outcome,
    /// The arbiter's states after the shove.
    pub states: Vec<String>,
}

fn grade(run: &Run, shove: &Shove) -> Trial {
    let after: Vec<_> = run.samples.iter().filter(|s| s.time >= shove.at).collect();
    let end = after.last().map_or(0, |s| s.time);
    let last_second = after.iter().filter(|s| s.time >= end - SEC).map(|s| s.tilt_deg);
    let final_tilt = last_second.fold(0.0, f64::max);
    let mut states = Vec::new();
    for (t, state, _) in &run.transitions {
        if *t >= shove.at && states.last() != Some(state) {
            states.push(state.clone());
        }
    }
    Trial {
        shove: *shove,
        tripped: run.transitions.iter().any(|(t, _, reason)| *t >= shove.at && reason.contains("tilt")),
        worst_tilt_deg: after.iter().map(|s| s.tilt_deg).fold(0.0, f64::max),
        outcome: Outcome::of(final_tilt),
        states,
    }
}

/// The run's ground truth from the shove on, for a look at how the robot went over.
fn write_truth(run: &Run, path: &Path) -> Result<()> {
    let mut file = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(file, "t,tilt_deg,z,vy_body")?;
    for s in &run.samples {
        writeln!(file, "{:.3},{:.2},{:.3},{:.3}", s.time as f64 / 1e9, s.tilt_deg, s.position.z, s.velocity_body.y)?;
    }
    Ok(())
}

/// The shipped state graph with `edit` applied, written beside the scenario configs.
fn graph_variant(response: &Response, configs: &Path) -> Result<PathBuf> {
    let text = std::fs::read_to_string(repo_root().join(GRAPH)).context(GRAPH)?;
    let mut graph: Value = serde_yaml::from_str(&text)?;
    (response.edit)(&mut graph);
    let path = std::fs::canonicalize(configs)?.join(format!("graph_{}.yaml", response.name));
    std::fs::write(&path, serde_yaml::to_string(&graph)?)?;
    Ok(path)
}

/// Runs every seed against every response.
pub fn compare(
    base: &str,
    responses: &[Response],
    seeds: &[u64],
    configs: &Path,
    work: &Path,
) -> Result<Vec<(usize, Trial)>> {
    let total = responses.len() * seeds.len();
    let mut out = Vec::new();
    for (r, response) in responses.iter().enumerate() {
        let graph = graph_variant(response, configs)?;
        for &seed in seeds {
            progress(out.len(), total, &format!("faults: {}, seed {seed}", response.name));
            let shove = shove(seed);
            let name = format!("faults_{}_{seed}", response.name);
            let push = serde_yaml::from_str::<Value>(&format!(
                "[{{t: {}, force: [0.0, {}, 0.0], duration: {}}}]",
                shove.at as f64 / 1e9,
                shove.force_n,
                shove.duration_s
            ))?;
            let sim =
                config_with_params(base, "mujoco_sim", configs.join(format!("{name}_sim.yaml")), &[("pushes", push)])?;
            let config = config_with_params(
                sim.to_str().context("config path")?,
                "behavior_arbiter",
                configs.join(format!("{name}.yaml")),
                &[("graph", Value::from(graph.to_string_lossy().to_string()))],
            )?;
            let run = run_schedule_until(&config, &work.join(&name), &|_| Some(WALK), shove.at + AFTER_SHOVE, false)?;
            write_truth(&run, &work.join(&name).join("truth.csv"))?;
            out.push((r, grade(&run, &shove)));
        }
    }
    progress(total, total, "faults: done");
    Ok(out)
}

/// Prints each trial and the counts per response; writes `faults.csv`. True when the shipped
/// response (the last) ends on its back no more often than any other.
pub fn report(responses: &[Response], trials: &[(usize, Trial)], out: &Path) -> Result<bool> {
    println!();
    println!(
        "Fault response (tilt guard tripped by a shove while walking at {} m/s; same seeds for every response)",
        WALK.x
    );
    for (r, response) in responses.iter().enumerate() {
        println!("  {}: {}", response.name, response.what);
        println!(
            "    {:<5} {:>8} {:>7} | {:>7} {:>9} {:<13} states",
            "seed", "force N", "dur s", "tripped", "tilt deg", "ended"
        );
        for (_, t) in trials.iter().filter(|(k, _)| *k == r) {
            println!(
                "    {:<5} {:>8.0} {:>7.2} | {:>7} {:>9.1} {:<14} {}",
                t.shove.seed,
                t.shove.force_n,
                t.shove.duration_s,
                if t.tripped { "yes" } else { "no" },
                t.worst_tilt_deg,
                t.outcome.name(),
                t.states.join(" > ")
            );
        }
    }
    println!();
    println!("  {:<12} {:>7} {:>8} {:>12} {:>12}", "response", "trials", "tripped", "on its side", "on its back");
    for (r, response) in responses.iter().enumerate() {
        let mine: Vec<&Trial> = trials.iter().filter(|(k, _)| *k == r).map(|(_, t)| t).collect();
        let count = |o: Outcome| mine.iter().filter(|t| t.outcome == o).count();
        println!(
            "  {:<12} {:>7} {:>8} {:>12} {:>12}",
            response.name,
            mine.len(),
            mine.iter().filter(|t| t.tripped).count(),
            count(Outcome::OnItsSide),
            count(Outcome::OnItsBack)
        );
    }
    println!(
        "  (the report has no such table; ended: the worst tilt of the run's last second: right side up < 45 deg \
         < on its side < 135 deg < on its back)"
    );
    let mut file = std::io::BufWriter::new(std::fs::File::create(out.join("faults.csv"))?);
    writeln!(file, "response,seed,force_n,duration_s,at_s,tripped,worst_tilt_deg,ended,states")?;
    for (r, t) in trials {
        writeln!(
            file,
            "{},{},{:.1},{:.3},{:.2},{},{:.1},{},{}",
            responses[*r].name,
            t.shove.seed,
            t.shove.force_n,
            t.shove.duration_s,
            t.shove.at as f64 / 1e9,
            t.tripped,
            t.worst_tilt_deg,
            t.outcome.name(),
            t.states.join(" > ")
        )?;
    }
    let on_back = |r: usize| trials.iter().filter(|(k, t)| *k == r && t.outcome == Outcome::OnItsBack).count();
    let shipped = responses.len() - 1;
    Ok((0..responses.len()).all(|r| on_back(shipped) <= on_back(r)))
}

fn state_mut<'a>(graph: &'a mut Value, state: &str) -> &'a mut serde_yaml::Mapping {
    graph["states"][state].as_mapping_mut().expect("the shipped graph has the state")
}

/// The responses compared.
pub fn responses() -> Vec<Response> {
    vec![
        Response {
            name: "damp",
            what: "damp, then fold (the graph without `on_tilt`: the response before `fall`)",
            edit: |g| {
                state_mut(g, "locomotion").remove("on_tilt");
            },
        },
        Response {
            name: "fall",
            what: "the shipped graph: `fall` (low side's legs up, stand gains), then damp, fold",
            edit: |_| {},
        },
    ]
}
