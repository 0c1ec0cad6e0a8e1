//! The LiDAR memory through the graph in lockstep (launch_configs/sim_terrain.yaml): the sim's LiDAR
//! sends its scans over iceoryx2 shared memory, `lidar_memory` makes the height map. Graded
//! against `/sim/terrain` (the scene's true heights) and `/sim/ground_truth`, which no node of the
//! graph reads.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use abot_integration::graph::{start_standing, GraphRun, Observer};
use abot_msgs::abot_msgs::msg::{HeightMap, LidarLatent, LidarMemoryStatus};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::sensor_msgs::msg::PointCloud2;
use abot_msgs::topics;
use abot_runtime::time::{from_ros_time, Nanos};
use nalgebra::{Isometry3, Translation3};

const SEC: Nanos = 1_000_000_000;
const WALL: Duration = Duration::from_secs(240);

static SERIAL: Mutex<()> = Mutex::new(());

/// sim_terrain.yaml with `sim` merged into the sim's params and `memory` into lidar_memory's,
/// under runs/ where the launcher finds the project.
fn config(tag: &str, sim: serde_json::Value, memory: serde_json::Value) -> String {
    let root = abot_integration::root();
    let text = std::fs::read_to_string(root.join("launch_configs/sim_terrain.yaml")).unwrap();
    let mut config: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
    for (node, extra) in [("mujoco_sim", sim), ("lidar_memory", memory)] {
        let entry = config["nodes"].as_sequence_mut().unwrap().iter_mut().find(|n| n["name"] == node).unwrap();
        for (key, value) in extra.as_object().unwrap() {
            entry["params"][key.as_str()] = serde_yaml::to_value(value).unwrap();
        }
    }
    std::fs::create_dir_all(root.join("runs")).unwrap();
    let path = root.join(format!("runs/test-lidar-{}-{tag}.yaml", std::process::id()));
    std::fs::write(&path, serde_yaml::to_string(&config).unwrap()).unwrap();
    path.display().to_string()
}

/// Height errors of a map (every seen cell, those under the robot), m, through the odometry and
/// the true pose nearest the map's stamp.
fn grade(map: &HeightMap, terrain: &HeightMap, odom: &[Odometry], obs: &Observer) -> Option<(Vec<f64>, Vec<f64>)> {
    let t = from_ros_time(&map.header.stamp);
    let odom = odom.iter().min_by_key(|o| (from_ros_time(&o.header.stamp) - t).abs())?;
    let truth = obs.truth.iter().min_by_key(|s| (s.time - t).abs())?;
    if (from_ros_time(&odom.header.stamp) - t).abs() > 30_000_000 || (truth.time - t).abs() > 10_000_000 {
        return None;
    }
    let true_base = Isometry3::from_parts(Translation3::from(truth.position), truth.orientation);
    let errors = abot_metrics::terrain::height_map_errors(map, terrain, &abot_robot::pose_of(odom)?, &true_base);
    Some((errors.all, errors.under))
}

fn spread(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
    (mean, v.get(v.len() * 9 / 10).copied().unwrap_or(f64::NAN))
}

struct Walk {
    maps: Vec<HeightMap>,
    status: Option<LidarMemoryStatus>,
    latents: Vec<LidarLatent>,
    clouds: Vec<PointCloud2>,
    terrain: HeightMap,
    odom: Vec<Odometry>,
}

/// Stands, then walks `seconds` at `vx` (0: keeps standing), collecting the LiDAR memory's output.
fn walk(graph: &mut GraphRun, obs: &mut Observer, vx: f64, seconds: f64) -> Walk {
    let mut maps_sub = obs.subscription(topics::HEIGHT_MAP);
    let mut status_sub = obs.subscription(topics::LIDAR_MEMORY_STATUS);
    let mut latent_sub = obs.subscription(topics::LIDAR_LATENT);
    let mut cloud_sub = obs.subscription(topics::LIDAR_POINTS);
    let mut terrain_sub = obs.subscription(topics::SIM_TERRAIN);
    let (subscribed, mut arrived) = (Instant::now(), None);
    if vx != 0.0 {
        obs.command("walk", 0);
    }
    let end = obs.sim_time() + (seconds * 1e9) as Nanos;
    let mut out = Walk {
        maps: Vec::new(),
        status: None,
        latents: Vec::new(),
        clouds: Vec::new(),
        terrain: HeightMap::default(),
        odom: Vec::new(),
    };
    while obs.sim_time() < end {
        let until = (obs.sim_time() + SEC / 5).min(end);
        obs.drive(vx, 0.0, 0.0, until, WALL);
        out.maps.extend(maps_sub.drain());
        out.latents.extend(latent_sub.drain());
        out.clouds.extend(cloud_sub.drain());
        if let Some(s) = status_sub.take_latest() {
            out.status = Some(s);
        }
        if let Some(t) = terrain_sub.take_latest() {
            out.terrain = t;
            arrived.get_or_insert(subscribed.elapsed());
        }
    }
    obs.poll();
    out.odom = obs.odometry.clone();
    // The latched map (384 kB, published before tick 0) reaches a reader that joins late only after
    // discovery and its fragments' repair; in lockstep the walk can be over sooner than that.
    if out.terrain.size_x == 0 {
        out.terrain = terrain_sub.next_within(Duration::from_secs(30)).unwrap_or_default();
        arrived = Some(subscribed.elapsed());
    }
    println!("/sim/terrain came {:.2} s after subscribing", arrived.unwrap_or_default().as_secs_f64());
    assert!(out.terrain.size_x > 0, "no /sim/terrain within 30 s of the walk\n{}", graph.dump());
    out
}

#[test]
fn the_height_map_shows_the_stairs_ahead_within_centimetres() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = start_standing(&config("stairs", serde_json::json!({}), serde_json::json!({})));
    let w = walk(&mut graph, &mut obs, 0.0, 2.0);
    let status = w.status.clone().expect("a /lidar_memory/status");
    assert!(status.source_connected && status.scans >= 15 && status.rejected == 0, "{status:?}");
    assert_eq!(status.frames, 8, "{status:?}");
    let (mut all, mut under) = (Vec::new(), Vec::new());
    for map in w.maps.iter().skip(8) {
        let (a, u) = grade(map, &w.terrain, &w.odom, &obs).expect("odometry and truth at the map's stamp");
        all.extend(a);
        under.extend(u);
    }
    let seen = w.maps.last().unwrap().elevation.iter().filter(|e| !e.is_nan()).count();
    let ((mean, p90), (mean_under, p90_under)) = (spread(&mut all), spread(&mut under));
    println!(
        "standing 1 m before stairs_up level 3: {} maps, {seen} cells seen; error mean {:.1} mm, P90 {:.1} mm; under the robot {} cells, mean {:.1} mm, P90 {:.1} mm; update {:.2} ms, encoder {:.2} ms",
        w.maps.len(),
        mean * 1e3,
        p90 * 1e3,
        under.len(),
        mean_under * 1e3,
        p90_under * 1e3,
        status.update_ms_last,
        status.encoder_ms_last
    );
    assert!(w.maps.len() >= 15, "{} maps", w.maps.len());
    assert!(p90 < 0.03, "P90 {p90}");
    // The stairs: some cell ahead is at least two steps up.
    let last = w.maps.last().unwrap();
    // The stairs, in the odometry frame's heights: two steps up (0.33 m) above the ground in view.
    let seen = last.elevation.iter().filter(|e| !e.is_nan());
    let (lowest, highest) = seen.fold((f32::MAX, f32::MIN), |(lo, hi), &e| (lo.min(e), hi.max(e)));
    assert!(highest - lowest > 0.3, "cells from {lowest} to {highest}");
    assert!(!w.latents.is_empty() && w.latents[0].latent.len() == 64, "{} latents", w.latents.len());
    assert!(!w.clouds.is_empty() && w.clouds[0].width > 1000, "{} clouds", w.clouds.len());
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn bad_scans_are_refused_and_counted_and_a_stopped_lidar_ages_the_memory() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Each fault once, after the robot stands (about 3.5 s); the LiDAR off from 5.5 s to 7 s.
    let lidar = serde_json::json!({"enabled": true, "nan_at_s": 4.0, "empty_at_s": 4.5, "oversized_at_s": 5.0, "stop": [5.5, 7.0]});
    let (mut graph, mut obs) =
        start_standing(&config("faults", serde_json::json!({"lidar": lidar}), serde_json::json!({})));
    let start = obs.sim_time();
    let mut status_sub = obs.subscription(topics::LIDAR_MEMORY_STATUS);
    let mut during_stop = None;
    let mut last = None;
    assert!(obs.wait_until(WALL, |o| {
        if let Some(s) = status_sub.take_latest() {
            let t = o.sim_time();
            if (6_800_000_000..7_000_000_000).contains(&t) {
                during_stop = Some(s.clone());
            }
            last = Some(s);
        }
        o.sim_time() > 8 * SEC
    }));
    let last = last.expect("a status");
    let stopped = during_stop.expect("a status while the LiDAR was off");
    println!("after the faults: {last:?}\nwhile stopped: scan age {:.2} s", stopped.scan_age_s);
    assert_eq!(last.rejected, 3, "NaN, empty and oversized scans: {last:?}");
    assert!(stopped.scan_age_s > 1.0, "the newest scan ages while the LiDAR is off: {stopped:?}");
    assert!(last.scan_age_s < 0.3, "scans again after: {last:?}");
    // The robot kept standing through it all.
    let fell = obs.truth.iter().filter(|s| s.time > start).any(abot_metrics::is_fall);
    assert!(!fell);
    graph.collect_output();
    for what in ["non-finite", "an empty scan", "more than the"] {
        assert!(graph.output.iter().any(|l| l.contains(what)), "no log line naming `{what}`\n{}", graph.dump());
    }
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn a_missing_scan_service_is_named() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // No LiDAR in the sim: nobody creates the shared-memory service.
    let mut graph =
        GraphRun::start(&config("missing", serde_json::json!({"lidar": {"enabled": false}}), serde_json::json!({})));
    let domain = graph.lease.domain;
    let line = graph.wait_for("no LiDAR scans", Duration::from_secs(60));
    assert!(line.contains(&format!("abot/domain{domain}/lidar/scan")), "{line}");
    let mut obs = Observer::new(domain);
    let mut status_sub = obs.subscription(topics::LIDAR_MEMORY_STATUS);
    let mut status = None;
    assert!(obs.wait_until(Duration::from_secs(30), |_| {
        status = status_sub.take_latest().or(status.take());
        status.is_some()
    }));
    let status = status.unwrap();
    assert!(!status.source_connected && status.scans == 0, "{status:?}");
    assert!(graph.stop(), "{}", graph.dump());
}

/// The recorded messages of one topic, decoded, with their position in the recording.
fn recorded<M: abot_msgs::RosMessage>(recording: &abot_recorder::Recording, name: &str) -> Vec<(usize, M)> {
    let channel = |m| recording.channel(m).topic == name;
    let messages = recording.messages.iter().enumerate().filter(|(_, m)| channel(m));
    messages.map(|(i, m)| (i, abot_msgs::decode::<M>(&m.data).unwrap_or_else(|e| panic!("{name}: {e}")))).collect()
}

#[test]
fn the_memory_core_replayed_from_the_bag_makes_the_recorded_height_maps() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Every scan whole on /lidar/points (the bag keeps the DDS copy), no encoder.
    let memory = serde_json::json!({"points_rate_hz": 10.0, "points_max": 86400, "encoder": ""});
    let config = config("replay", serde_json::json!({}), memory);
    let mut graph = GraphRun::start_recorded_with(&config, "^/(odom|lidar/points|lidar/height_map)$");
    let mut obs = Observer::new(graph.lease.domain);
    assert!(obs.wait_until(Duration::from_secs(60), |o| !o.states.is_empty() && o.sim_time() > 0), "{}", graph.dump());
    std::thread::sleep(Duration::from_millis(300));
    obs.poll();
    let at = obs.sim_time() + SEC / 10;
    obs.command("stand", at);
    obs.wait_sim_time(at + 4 * SEC, WALL);
    assert!(graph.stop(), "{}", graph.dump());
    let recording = abot_recorder::read(&graph.run_dir.join("bag")).unwrap();
    let odom: Vec<(usize, Odometry)> = recorded(&recording, topics::ODOM.name);
    let clouds: Vec<(usize, PointCloud2)> = recorded(&recording, topics::LIDAR_POINTS.name);
    let maps: Vec<(usize, HeightMap)> = recorded(&recording, topics::HEIGHT_MAP.name);
    assert!(clouds.len() >= 30 && maps.len() >= 30, "{} clouds, {} maps", clouds.len(), maps.len());

    let model = abot_robot::RobotModel::tutu();
    let lidar = model.profile().lidar.clone().unwrap();
    let mount = model.link_pose(&model.nominal_pose(), &lidar.link).unwrap();
    let mut core = lidar_memory::LidarMemory::new(Default::default(), mount, &lidar).unwrap();
    let (mut next_odom, mut compared) = (0, 0);
    for (_, cloud) in &clouds {
        let t = from_ros_time(&cloud.header.stamp);
        // The odometry the node placed the scan by: up to the first at or after the end of its
        // sweep (it waits for that one to deskew the scan).
        while next_odom < odom.len() && !core.can_place(t as f64 * 1e-9) {
            let o = &odom[next_odom].1;
            core.on_odometry(from_ros_time(&o.header.stamp) as f64 * 1e-9, abot_robot::pose_of(o).unwrap());
            next_odom += 1;
        }
        let points = lidar_memory::cloud::points_of(cloud).unwrap();
        // Taken as the node takes it (placed now: the odometry covers its sweep).
        let mut mine = None;
        core.take_scan(t, &cloud.header.frame_id, &points, |core, scan, placed| {
            placed.unwrap();
            mine = core.height_map(scan.t);
        });
        let mine = mine.expect("the scan placed at once");
        let Some((_, theirs)) = maps.iter().find(|(_, m)| m.header.stamp == cloud.header.stamp) else { continue };
        let same = |a: &[f32], b: &[f32]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y || (x.is_nan() && y.is_nan()))
        };
        assert!(same(&mine.elevation, &theirs.elevation), "elevation differs at {t}");
        assert!(same(&mine.confidence, &theirs.confidence) && same(&mine.age, &theirs.age), "layers differ at {t}");
        compared += 1;
    }
    println!("replayed {} scans from the bag: {compared} height maps identical to the recorded ones", clouds.len());
    assert!(compared >= 30, "{compared}");
}

#[test]
fn a_lidar_that_stops_mid_walk_leaves_the_runner_blind_and_slower_and_the_robot_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Flat ground; the LiDAR off from 7 s (the walk starts at about 3.5 s) to the end.
    let sim = serde_json::json!({"scene": "flat", "scene_level": 0, "lidar": {"enabled": true, "stop": [7.0, 60.0]}});
    let (mut graph, mut obs) = start_standing(&config("stop", sim, serde_json::json!({"encoder": ""})));
    let start = obs.sim_time();
    obs.command("walk", 0);
    let mut modes = Vec::new();
    while obs.sim_time() < 10 * SEC {
        let until = (obs.sim_time() + SEC / 5).min(10 * SEC);
        obs.drive(0.6, 0.0, 0.0, until, WALL);
        if let Some(l) = &obs.locomotion {
            modes.push((obs.sim_time(), l.terrain.clone(), l.command.x, l.height_map_age_s));
        }
    }
    let fell = obs.truth.iter().filter(|s| s.time > start).any(abot_metrics::is_fall);
    let before: Vec<_> = modes.iter().filter(|(t, ..)| (5 * SEC..7 * SEC).contains(t)).collect();
    let after: Vec<_> = modes.iter().filter(|(t, ..)| *t > 8 * SEC).collect();
    println!("before the stop: {:?}\nafter: {:?}", before.last(), after.last());
    assert!(!fell);
    assert!(before.iter().any(|(_, m, ..)| m == "perceptive"), "{before:?}");
    let (_, mode, _, age) = after.last().expect("statuses after the stop");
    assert_eq!(mode, "blind: height map lost");
    assert!(*age > 0.5, "the newest map is {age} s old");
    // Slowed to the blind speed (0.3 m/s), not the 0.6 m/s asked.
    let v: Vec<f64> = obs.truth.iter().filter(|s| s.time > 9 * SEC).map(|s| s.velocity_body.x).collect();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean < 0.4, "walking {mean} m/s blind");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn abot_eval_terrain_quick_prints_table_12_and_the_robot_crosses_flat_ground() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = std::env::temp_dir().join(format!("abot-eval-terrain-{}", std::process::id()));
    let result = std::process::Command::new(abot_integration::root().join("target/release/abot"))
        .args(["eval", "terrain", "--quick", "--out"])
        .arg(&out)
        .current_dir(abot_integration::root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout).to_string();
    println!("{stdout}{}", String::from_utf8_lossy(&result.stderr));
    assert!(result.status.success(), "a rollout failed to run");
    for line in ["Table 12", "Proprioception-only", "83.2", "rollouts/min", "Max level passed"] {
        assert!(stdout.contains(line), "no `{line}` in the report");
    }
    let csv = std::fs::read_to_string(out.join("rollouts.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    // Both methods cross flat ground (level 0) at the commanded pace, and every rollout is graded.
    for method in ["blind", "full"] {
        let flat = rows.iter().find(|r| r[0] == method && r[1] == "flat").expect("a flat rollout");
        assert_eq!(flat[6], "reached", "{method} on flat: {flat:?}");
        let sim_s: f64 = flat[9].parse().unwrap();
        assert!(sim_s < 16.0, "{method} took {sim_s} s for 5.5 m");
        let (touchdowns, energy): (u64, f64) = (flat[11].parse().unwrap(), flat[14].parse().unwrap());
        assert!(touchdowns > 40 && energy > 50.0, "{method} on flat: {touchdowns} touchdowns, {energy} J");
    }
    assert!(rows.iter().any(|r| r[1] == "stairs_up"), "no stairs rollout");
    assert!(out.join("success_by_level.csv").exists());
}
