//! `abot eval ik`: the report's Table 11a (§5.3) — IK reference planning accuracy over sampled hand
//! targets — for the `ik_reference` core, with the solve time per target, beside the report.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use abot_robot::tf::Frames;
use abot_robot::RobotModel;
use anyhow::Result;
use ik_reference::{IkConfig, IkReferenceCore};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use abot_metrics::{spread, Spread};

use crate::eval::progress;

/// The sampled region, base frame of the standing robot (m): in front of the front hips, to either
/// side (the paw on that side reaches), from 0.15 m to 0.41 m above the ground (a hand held out to
/// a dog of this size).
pub const REGION_X: (f64, f64) = (0.28, 0.46);
pub const REGION_ABS_Y: (f64, f64) = (0.04, 0.22);
pub const REGION_Z: (f64, f64) = (-0.18, 0.08);

/// Report Table 11a: reference segments, mean, median, P90 and max error (mm).
const REPORT: (usize, f64, f64, f64, f64) = (2048, 11.83, 9.83, 24.55, 59.56);
/// What this issue asks of ours on reachable targets: mean and P90 (mm), solve time (ms).
const GOAL_MEAN_MM: f64 = 1.0;
const GOAL_P90_MM: f64 = 2.0;
const GOAL_SOLVE_MS: f64 = 1.0;

struct Row {
    target: Vector3<f64>,
    leg: String,
    error_mm: f64,
    com_margin_mm: f64,
    iterations: usize,
    solve_ms: f64,
    plan_ms: f64,
    refused: String,
}

pub fn ik(samples: usize, seed: u64, out: Option<PathBuf>) -> Result<ExitCode> {
    let core =
        IkReferenceCore::new(RobotModel::tutu(), IkConfig::default(), Frames::default()).map_err(anyhow::Error::msg)?;
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let out = out.unwrap_or_else(|| crate::eval::repo_root().join(format!("runs/eval-ik-{stamp}")));
    std::fs::create_dir_all(&out)?;
    println!(
        "abot eval ik: {samples} hand targets (seed {seed}), uniform in x {:?} m, |y| {:?} m, z {:?} m \
         (base frame of the standing robot), one core",
        REGION_X, REGION_ABS_Y, REGION_Z
    );
    let mut rng = StdRng::seed_from_u64(seed);
    let mut rows = Vec::with_capacity(samples);
    for k in 0..samples {
        if k % 64 == 0 {
            progress(k, samples, "ik: solving");
        }
        let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let target = Vector3::new(
            rng.random_range(REGION_X.0..REGION_X.1),
            side * rng.random_range(REGION_ABS_Y.0..REGION_ABS_Y.1),
            rng.random_range(REGION_Z.0..REGION_Z.1),
        );
        // The solve alone (what Table 11a's accuracy is about), then the whole request: the solve
        // again and the reference's frames.
        let leg = core.leg_for(&target);
        let world = core.ik().standing_root().transform_point(&target.into()).coords;
        let started = Instant::now();
        let solution = core.ik().solve(leg, &world, None).map_err(anyhow::Error::msg)?;
        let solve_ms = started.elapsed().as_secs_f64() * 1e3;
        let started = Instant::now();
        let plan = core.plan(&target);
        let plan_ms = started.elapsed().as_secs_f64() * 1e3;
        rows.push(Row {
            target,
            leg: core.ik().robot().legs()[leg].name.to_string(),
            error_mm: solution.residual * 1e3,
            com_margin_mm: solution.com_margin * 1e3,
            iterations: solution.iterations,
            solve_ms,
            plan_ms,
            refused: plan.err().unwrap_or_default(),
        });
    }
    progress(samples, samples, "ik: done");
    let of = |f: fn(&Row) -> f64| spread(&rows.iter().map(f).collect::<Vec<f64>>());
    let Spread { mean, median, p90, max } = of(|r| r.error_mm);
    let solve = of(|r| r.solve_ms);
    let (solve_mean, solve_median, solve_p90, solve_max) = (solve.mean, solve.median, solve.p90, solve.max);
    let plan = of(|r| r.plan_ms);
    let (plan_mean, plan_p90) = (plan.mean, plan.p90);
    let iterations = of(|r| r.iterations as f64);
    let (it_mean, it_max) = (iterations.mean, iterations.max);
    let refused: Vec<&Row> = rows.iter().filter(|r| !r.refused.is_empty()).collect();
    let within_1mm = rows.iter().filter(|r| r.error_mm <= 1.0).count();

    println!();
    println!("IK reference planning accuracy (report Table 11a, §5.3): active front paw to the sampled target");
    println!("  {:<44} {:>9} {:>16} {:>9} {:>9}", "", "segments", "mean / median", "P90", "max");
    println!(
        "  {:<44} {:>9} {:>7.3} / {:<6.3} {:>9.3} {:>9.3}   mm",
        "Ours: whole-body LM (ik_reference)",
        rows.len(),
        mean,
        median,
        p90,
        max
    );
    println!(
        "  {:<44} {:>9} {:>7.2} / {:<6.2} {:>9.2} {:>9.2}   mm",
        "Report", REPORT.0, REPORT.1, REPORT.2, REPORT.3, REPORT.4
    );
    println!("  within 1 mm: {within_1mm} of {}; LM iterations mean {it_mean:.1}, max {it_max:.0}", rows.len());
    println!(
        "  solve time per target (one core): mean {solve_mean:.3} ms, median {solve_median:.3}, P90 {solve_p90:.3}, \
         max {solve_max:.3}; with the reference's frames: mean {plan_mean:.3} ms, P90 {plan_p90:.3}"
    );
    println!(
        "  requests the node would refuse: {} (out of reach beyond {:.0} mm, or the CoM off its support)",
        refused.len(),
        IkConfig::default().max_residual_m * 1e3
    );
    for r in refused.iter().take(5) {
        println!("    ({:.3}, {:.3}, {:.3}) {}: {}", r.target.x, r.target.y, r.target.z, r.leg, r.refused);
    }
    println!(
        "  (protocols differ: the report does not give its target distribution; ours is the region above, \
         solved to convergence with analytic Jacobians and the feet held planted; the report's error \
         is that of its IK references before tracking, as here)"
    );
    let mut file = std::io::BufWriter::new(std::fs::File::create(out.join("ik.csv"))?);
    writeln!(file, "x,y,z,leg,error_mm,com_margin_mm,iterations,solve_ms,plan_ms,refused")?;
    for r in &rows {
        writeln!(
            file,
            "{:.4},{:.4},{:.4},{},{:.6},{:.2},{},{:.4},{:.4},\"{}\"",
            r.target.x,
            r.target.y,
            r.target.z,
            r.leg,
            r.error_mm,
            r.com_margin_mm,
            r.iterations,
            r.solve_ms,
            r.plan_ms,
            r.refused.replace('"', "'")
        )?;
    }
    file.flush()?;
    println!("per-target results: {}", std::fs::canonicalize(&out)?.join("ik.csv").display());
    let met = mean <= GOAL_MEAN_MM && p90 <= GOAL_P90_MM && solve_median <= GOAL_SOLVE_MS && refused.is_empty();
    println!(
        "goals (mean ≤ {GOAL_MEAN_MM} mm, P90 ≤ {GOAL_P90_MM} mm, median solve ≤ {GOAL_SOLVE_MS} ms, none refused): {}",
        if met { "met" } else { "NOT met" }
    );
    Ok(if met { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
