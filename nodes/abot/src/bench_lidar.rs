//! `abot bench lidar`: the LiDAR memory's per-scan cost (voxelize + memory update + height map) on
//! full 86,400-point scans beside the naive memory (`lidar_memory::naive`), and one scan's trip
//! through iceoryx2 shared memory beside the same scan as a `sensor_msgs/PointCloud2` over DDS.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use abot_msgs::sensor_msgs::msg::PointCloud2;
use abot_runtime::dds::DomainLease;
use abot_runtime::qos;
use abot_runtime::shm::{LidarPoint, ScanHeader, ScanPublisher, ScanSubscriber};
use abot_runtime::{Publisher, Subscription};
use anyhow::{Context, Result};
use lidar_memory::naive::NaiveMemory;
use lidar_memory::{LidarMemory, MemoryConfig};
use nalgebra::{Isometry3, Vector3};

/// The robot walks through a 10 m x 8 m room, 2.5 m high, at 0.5 m/s (10 Hz scans: 5 cm apart).
const ROOM: [[f64; 2]; 3] = [[-3.0, 7.0], [-4.0, 4.0], [0.0, 2.5]];
const STEP_M: f64 = 0.05;
const BASE_HEIGHT_M: f64 = 0.33;

/// Every ray of the pattern from the LiDAR at `sensor` (world) to the room's walls, floor or
/// ceiling: a full scan, in the LiDAR's frame.
fn room_scan(sensor: &Isometry3<f64>, rays: &[Vector3<f64>]) -> Vec<[f32; 3]> {
    rays.iter()
        .map(|d| {
            let (o, w) = (sensor.translation.vector, sensor.rotation * d);
            let t = (0..3)
                .filter(|&a| w[a].abs() > 1e-12)
                .map(|a| ((if w[a] > 0.0 { ROOM[a][1] } else { ROOM[a][0] }) - o[a]) / w[a])
                .fold(f64::INFINITY, f64::min);
            let p = d * t;
            [p.x as f32, p.y as f32, p.z as f32]
        })
        .collect()
}

fn stats(mut ms: Vec<f64>) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[ms.len() * 9 / 10], ms[ms.len() - 1])
}

pub fn lidar(scans: usize) -> Result<ExitCode> {
    let model = abot_robot::RobotModel::tutu();
    let lidar = model.profile().lidar.clone().context("the robot profile has no `lidar` section")?;
    let mount = model.link_pose(&model.nominal_pose(), &lidar.link)?;
    let rays = lidar.directions();
    let cfg = MemoryConfig::default();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    println!(
        "LiDAR memory per scan: {} points ({} channels x {} steps), {} frames of {} m voxels over x {:?}, y {:?}, z {:?} m; \
         walking 0.5 m/s through a room; {scans} scans; one core of {cpu}",
        rays.len(),
        lidar.channels,
        lidar.horizontal_steps,
        cfg.frames,
        cfg.resolution_m,
        cfg.x_m,
        cfg.y_m,
        cfg.z_m
    );
    let mut memory = LidarMemory::new(cfg.clone(), mount, &lidar).map_err(anyhow::Error::msg)?;
    let plain_cfg = MemoryConfig { deskew: false, ..cfg.clone() };
    let mut plain = LidarMemory::new(plain_cfg, mount, &lidar).map_err(anyhow::Error::msg)?;
    let mut naive = NaiveMemory::new(cfg.clone(), mount);
    let (mut fast_ms, mut plain_ms, mut naive_ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut voxels = 0;
    // The base at time t: along x at STEP_M a scan, turning 0.01 rad a scan.
    let base_at = |t: f64| {
        let k = t * lidar.rate_hz;
        Isometry3::new(Vector3::new(STEP_M * k, 0.0, BASE_HEIGHT_M), Vector3::new(0.0, 0.0, 0.01 * k))
    };
    let odometry_dt = 0.01;
    let mut odometry_t = 0.0;
    for k in 0..scans + cfg.frames {
        let t = k as f64 / lidar.rate_hz;
        let base = base_at(t);
        let scan = room_scan(&(base * mount), &rays);
        // The odometry to the end of the sweep (the deskewed memory waits for it).
        while odometry_t <= memory.placed_by(t) + 1e-9 {
            memory.on_odometry(odometry_t, base_at(odometry_t));
            plain.on_odometry(odometry_t, base_at(odometry_t));
            odometry_t += odometry_dt;
        }
        let start = Instant::now();
        let stats = memory.on_scan(t, &lidar.link, &scan).map_err(|e| anyhow::anyhow!("{e}"))?;
        let map = memory.height_map(t).expect("a scan was taken");
        let fast = start.elapsed().as_secs_f64() * 1e3;
        std::hint::black_box(&map);
        let start = Instant::now();
        plain.on_scan(t, &lidar.link, &scan).map_err(|e| anyhow::anyhow!("{e}"))?;
        std::hint::black_box(plain.height_map(t));
        let unswept = start.elapsed().as_secs_f64() * 1e3;
        let start = Instant::now();
        std::hint::black_box(naive.update(&base, &scan));
        let slow = start.elapsed().as_secs_f64() * 1e3;
        // The first frames fill the memory: time the steady state only.
        if k >= cfg.frames {
            fast_ms.push(fast);
            plain_ms.push(unswept);
            naive_ms.push(slow);
            voxels = stats.voxels;
        }
    }
    let (f50, f90, fmax) = stats(fast_ms);
    let (p50, p90, pmax) = stats(plain_ms);
    let (n50, n90, nmax) = stats(naive_ms);
    println!("{:<58} {:>10} {:>10} {:>10}", "per scan (ms)", "median", "P90", "max");
    println!(
        "{:<58} {f50:>10.2} {f90:>10.2} {fmax:>10.2}",
        format!("lidar_memory (deskewed, voxel tops kept, {voxels} voxels/scan)")
    );
    println!("{:<58} {p50:>10.2} {p90:>10.2} {pmax:>10.2}", "lidar_memory without deskewing (`deskew: false`)");
    println!("{:<58} {n50:>10.2} {n90:>10.2} {nmax:>10.2}", "naive (every point of 8 frames re-binned, hash maps)");
    println!("goal (issue 14): <= 2 ms per 86k-point scan on one core: {}", if f50 <= 2.0 { "met" } else { "NOT met" });
    transport(&lidar, &rays, mount)?;
    Ok(ExitCode::SUCCESS)
}

/// One full scan from send to receipt: iceoryx2 (loan, copy in, send; receive) beside a
/// PointCloud2 of the same points over DDS (reliable, loopback), one after the other in one thread.
fn transport(lidar: &abot_robot::profile::Lidar, rays: &[Vector3<f64>], mount: Isometry3<f64>) -> Result<()> {
    const N: usize = 50;
    let lease = DomainLease::acquire()?;
    let base = Isometry3::new(Vector3::new(0.0, 0.0, BASE_HEIGHT_M), Vector3::zeros());
    let scan = room_scan(&(base * mount), rays);
    let points: Vec<LidarPoint> = scan.iter().map(|p| LidarPoint { x: p[0], y: p[1], z: p[2] }).collect();
    let channel = abot_msgs::shm::LIDAR_SCAN;
    let publisher = ScanPublisher::new(&channel, lease.domain, "bench_lidar_pub", points.len())?;
    let mut subscriber = ScanSubscriber::new(&channel, lease.domain, "bench_lidar_sub")?;
    subscriber.poll(|_, _| ())?;
    let mut shm_ms = Vec::new();
    for seq in 0..N as u64 {
        let start = Instant::now();
        publisher.send(ScanHeader::new(0, seq, &lidar.link), &points)?;
        let mut got = 0;
        while got == 0 {
            got = subscriber.poll(|h, p| assert!(h.seq == seq && p.len() == points.len()))?;
        }
        shm_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    let mut cloud = PointCloud2 { height: 1, width: scan.len() as u32, point_step: 12, ..Default::default() };
    cloud.row_step = 12 * cloud.width;
    cloud.data = scan.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect();
    let mut tx = crate::bench::bench_shell("bench_lidar_dds_pub", lease.domain)?;
    let mut rx = crate::bench::bench_shell("bench_lidar_dds_sub", lease.domain)?;
    let mut dds_pub: Publisher<PointCloud2> = Publisher::new(&mut tx.node, "/bench/points", qos::ros_default())?;
    let mut dds_sub: Subscription<PointCloud2> = Subscription::new(&mut rx.node, "/bench/points", qos::ros_default())?;
    // Discovery first.
    let deadline = Instant::now() + Duration::from_secs(10);
    while dds_pub.matched_readers().is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let (mut dds_ms, mut lost) = (Vec::new(), 0);
    for _ in 0..N {
        let start = Instant::now();
        dds_pub.publish(cloud.clone());
        match dds_sub.next_within(Duration::from_secs(2)) {
            Some(m) if m.data.len() == cloud.data.len() => dds_ms.push(start.elapsed().as_secs_f64() * 1e3),
            _ => lost += 1,
        }
    }
    let bytes = cloud.data.len();
    println!(
        "one scan ({} points, {:.2} MB) from send to receipt, {N} times, one thread (ms):",
        scan.len(),
        bytes as f64 / 1e6
    );
    let (s50, s90, smax) = stats(shm_ms);
    println!("{:<58} {s50:>10.3} {s90:>10.3} {smax:>10.3}", "iceoryx2 shared memory (loan, copy in, send; receive)");
    if dds_ms.is_empty() {
        println!("{:<58} all {N} lost", "PointCloud2 over DDS (RustDDS, reliable, loopback)");
    } else {
        let (d50, d90, dmax) = stats(dds_ms);
        println!(
            "{:<58} {d50:>10.3} {d90:>10.3} {dmax:>10.3}{}",
            "PointCloud2 over DDS (RustDDS, reliable, loopback)",
            if lost > 0 { format!("  ({lost} lost)") } else { String::new() }
        );
    }
    Ok(())
}
