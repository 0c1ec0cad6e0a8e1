//! `abot eval height-map`: the LiDAR memory's height map against the scene's true heights while
//! the robot walks at 0.5 m/s (issue 14's must-show), with ego-motion compensation and without it
//! (the ablation of Table 12), on the lockstep terrain graph (launch_configs/sim_terrain.yaml).
//!
//! Protocol (ours; the report gives no height-map error): boot, `stand` at 0.5 s, `walk` at 4 s,
//! `/cmd_vel` 0.5 m/s forward at 20 Hz of sim time from 4 s for `seconds`; every height map whose
//! scan was taken after 5 s (steady walking) is graded: each seen cell put into the world through
//! the odometry and the true base pose at the map's stamp, against `/sim/terrain` (ground truth,
//! which no node reads). "Under the robot": cells within the 0.7 m x 0.4 m footprint.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use abot_metrics::{spread, Spread};
use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, HeightMap};
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::topics;
use abot_runtime::qos;
use abot_runtime::time::{from_ros_time, Nanos};
use abot_runtime::{Publisher, Subscription};
use anyhow::{Context, Result};
use nalgebra::{Isometry3, Translation3};

use crate::eval::{repo_root, skill_at, LaunchConfig};

const CONFIG: &str = "launch_configs/sim_terrain.yaml";
const SEC: Nanos = 1_000_000_000;
const STAND_AT: Nanos = SEC / 2;
const WALK_AT: Nanos = 4 * SEC;
const GRADE_FROM: Nanos = 5 * SEC;
const SPEED: f64 = 0.5;

struct Run {
    all: Vec<f64>,
    under: Vec<f64>,
    maps: usize,
    fell: bool,
    walked_m: f64,
}

fn run(scene: &str, level: u32, ego_motion: bool, seconds: f64, dir: &std::path::Path) -> Result<Run> {
    let path = dir.join(format!("config-ego-{ego_motion}.yaml"));
    let sim = [("scene", scene.into()), ("scene_level", level.into())];
    let memory = serde_yaml::to_value(serde_json::json!({"ego_motion": ego_motion}))?;
    let config =
        LaunchConfig::load(CONFIG)?.set("mujoco_sim", &sim)?.set("lidar_memory", &[("memory", memory)])?.write(path)?;
    let mut domain = crate::eval::EvalDomain::open()?;
    let node = &mut domain.shell.node;
    let record = qos::ros_default().history(ros2_client::qos::History::KeepLast { depth: 10_000 });
    let sensor = qos::sensor().history(ros2_client::qos::History::KeepLast { depth: 10_000 });
    let mut truth = Subscription::<Odometry>::new(node, topics::GROUND_TRUTH.name, sensor)?;
    let mut odom = Subscription::<Odometry>::new(node, topics::ODOM.name, record.clone())?;
    let mut maps = Subscription::<HeightMap>::new(node, topics::HEIGHT_MAP.name, record)?;
    let mut terrain_sub = Subscription::<HeightMap>::new(node, topics::SIM_TERRAIN.name, qos::latched())?;
    let mut states = Subscription::<BehaviorState>::new(node, topics::BEHAVIOR_STATE.name, qos::latched())?;
    let mut skills = Publisher::<BehaviorCommand>::new(node, topics::BEHAVIOR_COMMAND.name, qos::ros_default())?;
    let mut cmd_vel = Publisher::<Twist>::new(node, topics::CMD_VEL.name, qos::ros_default())?;
    let mut graph = domain.launch(&config, dir)?;
    let result = (|| -> Result<Run> {
        let script = [skill_at("stand", STAND_AT), skill_at("walk", WALK_AT)];
        crate::eval::start_script(&mut graph, &mut states, &mut skills, script)?;
        let end = WALK_AT + (seconds * 1e9) as Nanos;
        let (mut poses, mut odometry, mut got) = (Vec::new(), Vec::new(), Vec::new());
        let mut terrain = None;
        let (mut now, mut next_cmd, mut fell) = (0, WALK_AT, false);
        let mut last_progress = Instant::now();
        while now < end {
            for o in truth.drain() {
                now = from_ros_time(&o.header.stamp);
                let g = abot_metrics::GroundTruth::from_odometry(&o);
                fell |= now > WALK_AT && abot_metrics::is_fall(&g);
                poses.push(g);
                last_progress = Instant::now();
            }
            odometry.extend(odom.drain());
            got.extend(maps.drain());
            if let Some(t) = terrain_sub.take_latest() {
                terrain = Some(t);
            }
            crate::eval::pace_walk(&mut cmd_vel, SPEED, now, &mut next_cmd, last_progress)?;
        }
        // The latched map reaches this late reader after discovery and the repair of its fragments,
        // which a short walk in lockstep can outrun.
        let terrain = terrain
            .or_else(|| terrain_sub.next_within(Duration::from_secs(20)))
            .with_context(|| format!("no {} from the sim within 20 s of the walk", topics::SIM_TERRAIN.name))?;
        // Both poses at the map's stamp exactly (interpolated), as the memory placed its scan.
        let odom_series: Vec<(Nanos, Isometry3<f64>)> =
            odometry.iter().filter_map(|o| Some((from_ros_time(&o.header.stamp), abot_robot::pose_of(o)?))).collect();
        let true_series: Vec<(Nanos, Isometry3<f64>)> = poses
            .iter()
            .map(|g| (g.time, Isometry3::from_parts(Translation3::from(g.position), g.orientation)))
            .collect();
        let (mut all, mut under, mut graded) = (Vec::new(), Vec::new(), 0);
        for map in got.iter().filter(|m| from_ros_time(&m.header.stamp) >= GRADE_FROM) {
            let t = from_ros_time(&map.header.stamp);
            let at = |series: &[(Nanos, Isometry3<f64>)]| abot_metrics::terrain::pose_at(series, t, SEC / 10);
            let (Some(odom_base), Some(true_base)) = (at(&odom_series), at(&true_series)) else { continue };
            let e = abot_metrics::terrain::height_map_errors(map, &terrain, &odom_base, &true_base);
            all.extend(e.all);
            under.extend(e.under);
            graded += 1;
        }
        let walked_m = match (poses.iter().find(|p| p.time >= WALK_AT), poses.last()) {
            (Some(a), Some(b)) => (b.position - a.position).xy().norm(),
            _ => 0.0,
        };
        Ok(Run { all, under, maps: graded, fell, walked_m })
    })();
    crate::eval::stop_graph(&mut graph);
    result
}

pub fn height_map(scene: String, level: u32, seconds: f64, out: Option<PathBuf>) -> Result<ExitCode> {
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs();
    let work = repo_root().join(format!("runs/eval-height-map-{stamp}"));
    std::fs::create_dir_all(&work)?;
    let out = out.unwrap_or_else(|| work.clone());
    std::fs::create_dir_all(&out)?;
    println!(
        "abot eval height-map: {scene} level {level}, walking {SPEED} m/s for {seconds} s (graded from 1 s into the walk) \
         on {CONFIG}; the LiDAR memory with and without ego-motion compensation"
    );
    let mut rows = Vec::new();
    let mut csv =
        String::from("ego_motion,maps,cells,mean_mm,p90_mm,under_cells,under_mean_mm,under_p90_mm,walked_m,fell\n");
    for ego in [true, false] {
        let started = Instant::now();
        let r = run(&scene, level, ego, seconds, &work)?;
        let (a, u) = (spread(&r.all), spread(&r.under));
        csv.push_str(&format!(
            "{ego},{},{},{:.2},{:.2},{},{:.2},{:.2},{:.2},{}\n",
            r.maps,
            r.all.len(),
            a.mean * 1e3,
            a.p90 * 1e3,
            r.under.len(),
            u.mean * 1e3,
            u.p90 * 1e3,
            r.walked_m,
            r.fell
        ));
        println!("  ego-motion {ego}: {} maps graded in {:.0} s", r.maps, started.elapsed().as_secs_f64());
        rows.push((ego, r, a, u));
    }
    std::fs::write(out.join("height_map.csv"), csv)?;
    println!();
    println!("Height-map error against the true terrain (mm; ours, no report figure):");
    println!(
        "  {:<32} {:>8} {:>16} {:>9} {:>16} {:>9} {:>6}",
        "", "maps", "all: mean / P90", "cells", "under: mean / P90", "cells", "fell"
    );
    for (ego, r, a, u) in &rows {
        let Spread { mean, p90, .. } = a;
        let label = if *ego { "with ego-motion compensation" } else { "without (Table 12's ablation)" };
        println!(
            "  {label:<32} {:>8} {:>7.1} / {:>6.1} {:>9} {:>7.1} / {:>6.1} {:>9} {:>6}",
            r.maps,
            mean * 1e3,
            p90 * 1e3,
            r.all.len(),
            u.mean * 1e3,
            u.p90 * 1e3,
            r.under.len(),
            r.fell
        );
    }
    println!("  results: {}", out.join("height_map.csv").display());
    Ok(ExitCode::SUCCESS)
}
