//! `abot eval locomotion`, the command envelope: every kind of velocity command the robot
//! profile's envelope allows, the way a local planner sends them.
//!
//! - **Grid**: the axes, the diagonals and combinations with turning, each at the envelope's edge
//!   and at half of it; one lockstep run per cell: falls, recoveries, worst tilt, tracking error.
//! - **Random sequences**: seeded commands inside the envelope with random switches, stops and
//!   silences, for minutes of simulated driving: falls, worst tilt, tracking error per command.

use std::io::Write;
use std::path::Path;

use abot_robot::profile::{CommandEnvelope, RobotProfile};
use abot_runtime::time::Nanos;
use anyhow::Result;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::eval::{config_with_params, mean, progress, repo_root, run_schedule, Run, SEC, SETTLED_AT, WALK_AT};

/// Tilt a walk must stay under (well below the arbiter's 30° guard).
pub const TILT_BOUND_DEG: f64 = 15.0;
/// How long each grid cell drives its command.
const CELL_DRIVE: Nanos = 8 * SEC;

/// Grid directions (v_x, v_y, ω_z), scaled onto the envelope's edge or half of it.
const DIRECTIONS: [(&str, [f64; 3]); 16] = [
    ("forward", [1.0, 0.0, 0.0]),
    ("backward", [-1.0, 0.0, 0.0]),
    ("left", [0.0, 1.0, 0.0]),
    ("right", [0.0, -1.0, 0.0]),
    ("turn left", [0.0, 0.0, 1.0]),
    ("turn right", [0.0, 0.0, -1.0]),
    ("forward-left", [1.0, 1.0, 0.0]),
    ("forward-right", [1.0, -1.0, 0.0]),
    ("backward-left", [-1.0, 1.0, 0.0]),
    ("backward-right", [-1.0, -1.0, 0.0]),
    ("forward + turn left", [1.0, 0.0, 1.0]),
    ("backward + turn right", [-1.0, 0.0, -1.0]),
    ("left + turn right", [0.0, 1.0, -1.0]),
    ("forward-left + turn left", [1.0, 1.0, 1.0]),
    ("forward-right + turn left", [1.0, -1.0, 1.0]),
    ("backward-left + turn right", [-1.0, 1.0, -1.0]),
];

/// Directions the CI's `--quick` run drives, at the edge only.
const QUICK: [&str; 3] = ["forward-left", "forward-left + turn left", "left"];

/// Grading of one stretch of driving.
#[derive(Debug, Clone)]
pub struct Graded {
    pub fell: bool,
    pub recovered: bool,
    pub worst_tilt_deg: f64,
    /// Mean planar |v − v_cmd|, m/s, and mean |ω_z − ω_cmd|, rad/s.
    pub velocity_error: f64,
    pub yaw_rate_error: f64,
    /// Mean achieved (v_x, v_y, ω_z) over the settled part, for the commanded-vs-achieved plot.
    pub achieved: Vector3<f64>,
}

/// Grades `run` between `from` and `to` against `command` (tracking measured from `settle_from`).
fn grade(run: &Run, command: &Vector3<f64>, from: Nanos, settle_from: Nanos, to: Nanos) -> Graded {
    let during = || run.samples.iter().filter(|s| s.time >= from && s.time < to);
    let settled = || run.samples.iter().filter(|s| s.time >= settle_from && s.time < to);
    Graded {
        fell: run.fell(),
        recovered: run.recovered_by_arbiter,
        worst_tilt_deg: during().map(|s| s.tilt_deg).fold(0.0, f64::max),
        velocity_error: mean(settled().map(|s| (s.velocity_body.xy() - command.xy()).norm())),
        yaw_rate_error: mean(settled().map(|s| (s.yaw_rate - command.z).abs())),
        achieved: Vector3::new(
            mean(settled().map(|s| s.velocity_body.x)),
            mean(settled().map(|s| s.velocity_body.y)),
            mean(settled().map(|s| s.yaw_rate)),
        ),
    }
}

fn envelope() -> Result<CommandEnvelope> {
    let profile = RobotProfile::from_file(repo_root().join("urdf/tutu.yaml")).map_err(anyhow::Error::msg)?;
    Ok(profile.command_envelope)
}

/// One grid cell's result.
pub struct Cell {
    pub label: String,
    pub command: Vector3<f64>,
    pub graded: Graded,
}

/// The grid; each cell a lockstep run of its own.
pub fn grid(base: &str, quick: bool, configs: &Path, work: &Path) -> Result<Vec<Cell>> {
    let envelope = envelope()?;
    let mut cells = Vec::new();
    for (label, d) in DIRECTIONS {
        for (scale, name) in [(1.0, "edge"), (0.5, "half")] {
            if quick && (scale < 1.0 || !QUICK.contains(&label)) {
                continue;
            }
            let command = envelope.edge(&Vector3::from(d)) * scale;
            cells.push((format!("{label} ({name})"), command));
        }
    }
    let mut out = Vec::new();
    for (k, (label, command)) in cells.iter().enumerate() {
        progress(k, cells.len(), &format!("envelope: {label}"));
        let name = format!("envelope_{k}");
        let config = config_with_params(base, "mujoco_sim", configs.join(format!("{name}.yaml")), &[])?;
        let end = WALK_AT + CELL_DRIVE;
        let command = *command;
        let run = run_schedule(&config, &work.join(&name), &move |_| Some(command), end)?;
        // Tracking from 2 s into the walk (the 0.5 s blend, then the acceleration ramp).
        let graded = grade(&run, &command, WALK_AT, SETTLED_AT, end);
        out.push(Cell { label: label.clone(), command, graded });
    }
    progress(cells.len(), cells.len(), "envelope: done");
    Ok(out)
}

/// One command of a random sequence: what was asked, from when to when.
#[derive(Debug, Clone)]
pub struct Segment {
    pub command: Option<Vector3<f64>>,
    pub from: Nanos,
    pub to: Nanos,
}

/// A command uniform in the envelope: uniform in its bounding box, rejecting the outside.
pub fn uniform_in(envelope: &CommandEnvelope, rng: &mut StdRng) -> Vector3<f64> {
    loop {
        let u = Vector3::new(
            rng.random_range(-envelope.max_backward..envelope.max_forward),
            rng.random_range(-envelope.max_lateral..envelope.max_lateral),
            rng.random_range(-envelope.max_yaw_rate..envelope.max_yaw_rate),
        );
        if envelope.extent(&u) <= 1.0 {
            return u;
        }
    }
}

/// A planner's traffic: commands uniform inside the envelope, held 1–5 s; one in eight a stop,
/// one in twelve a silence (no /cmd_vel: the runner's timeout stops the robot).
pub fn random_sequence(envelope: &CommandEnvelope, seed: u64, start: Nanos, length: Nanos) -> Vec<Segment> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut segments = Vec::new();
    let mut t = start;
    while t < start + length {
        let hold = (rng.random_range(1.0..5.0) * 1e9) as Nanos;
        let roll: f64 = rng.random();
        let command = if roll < 1.0 / 12.0 {
            None
        } else if roll < 1.0 / 12.0 + 1.0 / 8.0 {
            Some(Vector3::zeros())
        } else {
            Some(uniform_in(envelope, &mut rng))
        };
        segments.push(Segment { command, from: t, to: (t + hold).min(start + length) });
        t += hold;
    }
    segments
}

/// A random sequence's results: per segment, and the whole.
pub struct Sequence {
    pub seed: u64,
    pub driven_s: f64,
    pub segments: Vec<(Segment, Graded)>,
    pub fell: bool,
    pub worst_tilt_deg: f64,
}

/// Drives seeded random sequences of `length` each, one lockstep graph per seed.
pub fn sequences(base: &str, seeds: &[u64], length: Nanos, configs: &Path, work: &Path) -> Result<Vec<Sequence>> {
    let envelope = envelope()?;
    let mut out = Vec::new();
    for (k, &seed) in seeds.iter().enumerate() {
        progress(k, seeds.len(), &format!("random sequence: seed {seed}, {:.0} s", length as f64 / 1e9));
        let segments = random_sequence(&envelope, seed, WALK_AT, length);
        let name = format!("sequence_{seed}");
        let config = config_with_params(base, "mujoco_sim", configs.join(format!("{name}.yaml")), &[])?;
        let schedule = {
            let segments = segments.clone();
            move |t: Nanos| segments.iter().find(|s| s.from <= t && t < s.to).and_then(|s| s.command)
        };
        let run = run_schedule(&config, &work.join(&name), &schedule, WALK_AT + length)?;
        let last = run.samples.last().map_or(WALK_AT, |s| s.time);
        let graded: Vec<(Segment, Graded)> = segments
            .into_iter()
            .filter(|s| s.from < last)
            .map(|s| {
                let command = s.command.unwrap_or_else(Vector3::zeros);
                // Tracking judged over the segment's second half (after the ramp to it).
                let g = grade(&run, &command, s.from, s.from + (s.to - s.from) / 2, s.to);
                (s, g)
            })
            .collect();
        let worst_tilt_deg = run.samples.iter().filter(|s| s.time >= WALK_AT).map(|s| s.tilt_deg).fold(0.0, f64::max);
        out.push(Sequence {
            seed,
            driven_s: (last - WALK_AT) as f64 / 1e9,
            fell: run.fell(),
            worst_tilt_deg,
            segments: graded,
        });
    }
    progress(seeds.len(), seeds.len(), "random sequences: done");
    Ok(out)
}

/// Prints both, writes `envelope.csv` (one row per cell and segment), and says whether every cell
/// and sequence stayed up and under the tilt bound.
pub fn report(cells: &[Cell], sequences: &[Sequence], out: &Path) -> Result<bool> {
    println!();
    println!(
        "Command envelope (urdf/tutu.yaml; report §3.2.2 omnidirectional): {} cells, {:.0} s each, tilt bound {TILT_BOUND_DEG} deg",
        cells.len(),
        CELL_DRIVE as f64 / 1e9
    );
    println!(
        "  {:<34} {:>20} | {:>5} {:>8} {:>9} {:>11} {:>11}",
        "cell", "command (vx vy wz)", "fall", "recovery", "tilt deg", "v err m/s", "wz err r/s"
    );
    let yes = |b: bool| if b { "yes" } else { "no" };
    for c in cells {
        let g = &c.graded;
        println!(
            "  {:<34} {:>6.2} {:>6.2} {:>6.2} | {:>5} {:>8} {:>9.1} {:>11.3} {:>11.3}",
            c.label,
            c.command.x,
            c.command.y,
            c.command.z,
            yes(g.fell),
            yes(g.recovered),
            g.worst_tilt_deg,
            g.velocity_error,
            g.yaw_rate_error
        );
    }
    let falls = cells.iter().filter(|c| c.graded.fell).count();
    let recoveries = cells.iter().filter(|c| c.graded.recovered).count();
    let worst = cells.iter().map(|c| c.graded.worst_tilt_deg).fold(0.0, f64::max);
    println!("  {} cells: {falls} falls, {recoveries} recoveries, worst tilt {worst:.1} deg", cells.len());

    println!();
    let driven: f64 = sequences.iter().map(|s| s.driven_s).sum();
    println!(
        "Random command sequences (seeded; 1-5 s per command, stops and silences): {} sequences, {:.1} min of simulated driving",
        sequences.len(),
        driven / 60.0
    );
    println!(
        "  {:<8} {:>9} {:>9} {:>5} {:>9} {:>16} {:>16}",
        "seed", "driven s", "commands", "fall", "tilt deg", "v err mean m/s", "v err P90 m/s"
    );
    for s in sequences {
        let mut errors: Vec<f64> = s.segments.iter().map(|(_, g)| g.velocity_error).filter(|e| e.is_finite()).collect();
        errors.sort_by(f64::total_cmp);
        let p90 = errors.get(((errors.len() as f64 * 0.9) as usize).min(errors.len().saturating_sub(1))).copied();
        println!(
            "  {:<8} {:>9.1} {:>9} {:>5} {:>9.1} {:>16.3} {:>16.3}",
            s.seed,
            s.driven_s,
            s.segments.len(),
            yes(s.fell),
            s.worst_tilt_deg,
            mean(errors.iter().copied()),
            p90.unwrap_or(f64::NAN)
        );
    }
    println!(
        "  (tracking error: mean planar |v - v_cmd| over each command's second half; the report has no such table)"
    );

    let mut file = std::io::BufWriter::new(std::fs::File::create(out.join("envelope.csv"))?);
    writeln!(file, "kind,label,t_from,t_to,cmd_vx,cmd_vy,cmd_wz,vx,vy,wz,fell,worst_tilt_deg,v_err,wz_err")?;
    let achieved = |g: &Graded| format!("{:.4},{:.4},{:.4}", g.achieved.x, g.achieved.y, g.achieved.z);
    for c in cells {
        let g = &c.graded;
        let (x, y, z) = (c.command.x, c.command.y, c.command.z);
        let row = format!(
            "cell,{},,,{x},{y},{z},{},{},{:.2},{:.4},{:.4}",
            c.label,
            achieved(g),
            g.fell,
            g.worst_tilt_deg,
            g.velocity_error,
            g.yaw_rate_error
        );
        writeln!(file, "{row}")?;
    }
    for s in sequences {
        for (segment, g) in &s.segments {
            let c = segment.command.unwrap_or_else(Vector3::zeros);
            let label = format!("seed {}{}", s.seed, if segment.command.is_none() { " (silence)" } else { "" });
            writeln!(
                file,
                "segment,{label},{:.2},{:.2},{},{},{},{},{},{:.2},{:.4},{:.4}",
                segment.from as f64 / 1e9,
                segment.to as f64 / 1e9,
                c.x,
                c.y,
                c.z,
                achieved(g),
                g.fell,
                g.worst_tilt_deg,
                g.velocity_error,
                g.yaw_rate_error
            )?;
        }
    }
    drop(file);
    let png = out.join("envelope.png");
    let plotted = std::process::Command::new(repo_root().join(".venv/bin/python"))
        .arg(repo_root().join("tools/plot_envelope.py"))
        .arg(out.join("envelope.csv"))
        .arg(&png)
        .status()
        .is_ok_and(|s| s.success());
    println!(
        "  commanded vs achieved, every cell and command: {}",
        if plotted { png.display().to_string() } else { "(plot failed)".into() }
    );
    let all_up = falls == 0
        && recoveries == 0
        && worst <= TILT_BOUND_DEG
        && sequences.iter().all(|s| !s.fell && s.worst_tilt_deg <= TILT_BOUND_DEG);
    Ok(all_up)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_sequences_repeat_by_seed_and_stay_inside_the_envelope() {
        let e = envelope().unwrap();
        let a = random_sequence(&e, 7, 0, 600 * SEC);
        let b = random_sequence(&e, 7, 0, 600 * SEC);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).all(|(x, y)| x.command == y.command && x.from == y.from));
        assert!(a.iter().filter_map(|s| s.command).all(|c| e.extent(&c) <= 1.0));
        assert!(a.iter().any(|s| s.command.is_none()) && a.iter().any(|s| s.command == Some(Vector3::zeros())));
        assert_eq!(a.last().unwrap().to, 600 * SEC);
    }
}
