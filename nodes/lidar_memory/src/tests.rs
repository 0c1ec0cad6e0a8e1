use super::*;

/// The LiDAR 0.2 m ahead of and 0.1 m above the base, pitched down 0.2 rad (as Tutu's URDF).
fn mount() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.2, 0.0, 0.1), Vector3::new(0.0, 0.2, 0.0))
}

fn base_at(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::new(Vector3::new(x, y, z), Vector3::new(0.0, 0.0, yaw))
}

/// Points of the surface z = h(x, y) on a 2 cm world grid over [x0, x1] x [y0, y1], in the LiDAR
/// frame of a base at `base`.
fn surface(base: &Isometry3<f64>, x: [f64; 2], y: [f64; 2], h: impl Fn(f64, f64) -> f64) -> Vec<[f32; 3]> {
    let to_lidar = (base * mount()).inverse();
    let mut out = Vec::new();
    let step = 0.02;
    let mut px = x[0];
    while px < x[1] {
        let mut py = y[0];
        while py < y[1] {
            let p = to_lidar * Point3::new(px, py, h(px, py));
            out.push([p.x as f32, p.y as f32, p.z as f32]);
            py += step;
        }
        px += step;
    }
    out
}

/// A LiDAR of 200,000 points a scan at 10 Hz on the link `lidar`.
fn lidar() -> abot_robot::profile::Lidar {
    abot_robot::profile::Lidar {
        link: "lidar".into(),
        channels: 200,
        horizontal_steps: 1000,
        rate_hz: 10.0,
        fov_deg: 90.0,
        range_m: [0.1, 30.0],
    }
}

/// A memory for the scans of `surface`: all points of a scan from one instant (a snapshot, so
/// nothing to deskew).
fn memory(cfg: MemoryConfig) -> LidarMemory {
    LidarMemory::new(MemoryConfig { deskew: false, ..cfg }, mount(), &lidar()).unwrap()
}

/// A step up of 0.15 m at x = 1.0 (world).
fn step_up(x: f64, _y: f64) -> f64 {
    if x >= 1.0 {
        0.15
    } else {
        0.0
    }
}

#[test]
fn flat_ground_gives_its_height_and_full_confidence_where_seen() {
    let mut m = memory(MemoryConfig::default());
    let base = base_at(0.0, 0.0, 0.33, 0.0);
    m.on_odometry(0.0, base);
    let scan = surface(&base, [-0.5, 1.5], [-0.7, 0.7], |_, _| 0.0);
    let stats = m.on_scan(0.0, "lidar", &scan).unwrap();
    assert!(stats.voxels > 100 && stats.in_grid == stats.points, "{stats:?}");
    let map = m.height_map(0.05).unwrap();
    let seen = map.seen_cells();
    assert!(seen > 500, "{seen} cells seen");
    for c in 0..map.elevation.len() {
        if !map.elevation[c].is_nan() {
            assert!(map.elevation[c].abs() < 0.01, "cell {c}: {}", map.elevation[c]);
            assert_eq!(map.confidence[c], 1.0);
            assert!((map.age[c] - 0.05).abs() < 1e-6);
        }
    }
    assert_eq!(map.elevation_at(0.5, 0.0).map(|e| e.abs() < 0.01), Some(true));
    assert_eq!(map.elevation_at(1.55, 0.75), None, "beyond the scanned patch");
}

#[test]
fn a_step_is_placed_where_it_is_in_a_turned_heading_frame() {
    let mut m = memory(MemoryConfig::default());
    // Facing world +y from (0, -1): heading x is world +y, heading y is world -x, so world
    // (x, y) = (-y_h, -1 + x_h). A step up 0.15 m where world x >= 0.5 is at y_h <= -0.5.
    let base = base_at(0.0, -1.0, 0.33, std::f64::consts::FRAC_PI_2);
    m.on_odometry(0.0, base);
    let step = |x: f64, _: f64| if x >= 0.5 { 0.15 } else { 0.0 };
    m.on_scan(0.0, "lidar", &surface(&base, [-0.7, 0.7], [-0.7, 0.5], step)).unwrap();
    let map = m.height_map(0.0).unwrap();
    for (y_h, want) in [(0.2, 0.0), (-0.4, 0.0), (-0.6, 0.15), (-0.7, 0.15)] {
        let e = map.elevation_at(0.5, y_h).unwrap();
        assert!((e - want).abs() < 0.01, "y_h {y_h}: {e}, want {want}");
    }
}

#[test]
fn ego_motion_compensation_keeps_what_is_no_longer_seen_in_place() {
    // A block 0.1 m high at world x in [0.9, 1.1]; the robot walks 0.5 m forward; the second scan
    // no longer sees the block (it is under the robot's nose, out of the LiDAR's view).
    let block = |x: f64, _: f64| if (0.9..1.1).contains(&x) { 0.1 } else { 0.0 };
    for (ego, expect_block_at) in [(true, 0.5_f32), (false, 1.0_f32)] {
        let cfg = MemoryConfig { ego_motion: ego, ..MemoryConfig::default() };
        let mut m = memory(cfg);
        let b0 = base_at(0.0, 0.0, 0.33, 0.0);
        let b1 = base_at(0.5, 0.0, 0.33, 0.0);
        m.on_odometry(0.0, b0);
        m.on_scan(0.0, "lidar", &surface(&b0, [0.5, 1.5], [-0.3, 0.3], block)).unwrap();
        m.on_odometry(1.0, b1);
        m.on_scan(1.0, "lidar", &surface(&b1, [1.7, 2.0], [-0.3, 0.3], block)).unwrap();
        let map = m.height_map(1.0).unwrap();
        // The block's top, looked up in the current heading frame (robot at world x 0.5).
        let at = map.elevation_at(expect_block_at, 0.0).unwrap();
        assert!((at - 0.1).abs() < 0.01, "ego {ego}: block top at x_h {expect_block_at}: {at}");
        let age = map.age[map.cell(expect_block_at, 0.0).unwrap()];
        assert!((age - 1.0).abs() < 1e-6, "the block was seen by the first scan only: age {age}");
    }
}

#[test]
fn the_memory_keeps_its_frames_and_one_frame_forgets() {
    let flat = |_: f64, _: f64| 0.0;
    for frames in [1, 8] {
        let mut m = memory(MemoryConfig { frames, ..MemoryConfig::default() });
        for k in 0..10 {
            let t = k as f64 * 0.1;
            let b = base_at(0.05 * k as f64, 0.0, 0.33, 0.0);
            m.on_odometry(t, b);
            // Each scan sees only a 10 cm strip 1 m ahead of the robot.
            let x0 = b.translation.x + 1.0;
            m.on_scan(t, "lidar", &surface(&b, [x0, x0 + 0.1], [-0.2, 0.2], flat)).unwrap();
        }
        assert_eq!(m.len(), frames);
        let map = m.height_map(0.9).unwrap();
        // Strips of the kept frames: 5 cm apart, 10 cm wide: 2 + (frames - 1) columns of cells.
        let ahead = (0..map.nx).filter(|&i| map.elevation_at(map.centre(i, 0).x, 0.0).is_some()).count();
        assert!((frames + 1..=frames + 2).contains(&ahead), "frames {frames}: {ahead} columns seen");
        let mut occupancy = Vec::new();
        let mut ages = Vec::new();
        let same = m.height_map_and_tensor(0.9, &mut occupancy, &mut ages).unwrap();
        assert_eq!(
            same.elevation.iter().map(|e| e.to_bits()).collect::<Vec<_>>(),
            map.elevation.iter().map(|e| e.to_bits()).collect::<Vec<_>>()
        );
        let (nx, ny, nz) = m.shape();
        assert_eq!(occupancy.len(), frames * nx * ny * nz);
        assert_eq!(ages.len(), frames);
        assert!(
            (ages[0] - 0.0).abs() < 1e-6 && (ages[frames - 1] - 0.1 * (frames - 1) as f32).abs() < 1e-5,
            "{ages:?}"
        );
        for k in 0..frames {
            let ones = occupancy[k * nx * ny * nz..(k + 1) * nx * ny * nz].iter().filter(|&&v| v == 1.0).count();
            assert!(ones > 10, "frame {k}: {ones} voxels");
        }
    }
}

#[test]
fn bad_scans_are_refused_by_name() {
    let mut m = memory(MemoryConfig::default());
    let base = base_at(0.0, 0.0, 0.33, 0.0);
    let good = surface(&base, [0.5, 1.0], [-0.2, 0.2], |_, _| 0.0);
    assert_eq!(m.on_scan(0.0, "lidar", &good), Err(Rejection::NoOdometry));
    m.on_odometry(1.0, base);
    let mut nan = good.clone();
    nan[3] = [f32::NAN, 0.0, 0.0];
    nan[7] = [0.0, f32::INFINITY, 0.0];
    assert_eq!(m.on_scan(1.0, "lidar", &nan), Err(Rejection::NonFinite(2)));
    assert_eq!(m.on_scan(1.0, "lidar", &[]), Err(Rejection::Empty));
    let huge = vec![[1.0, 0.0, 0.0]; 200_001];
    assert_eq!(m.on_scan(1.0, "lidar", &huge), Err(Rejection::Oversized { points: 200_001, max: 200_000 }));
    let wrong = m.on_scan(1.0, "camera_front", &good);
    assert!(matches!(wrong, Err(Rejection::WrongFrame { .. })), "{wrong:?}");
    assert!(matches!(m.on_scan(0.2, "lidar", &good), Err(Rejection::Stale(_))));
    m.on_scan(1.0, "lidar", &good).unwrap();
    assert_eq!(m.on_scan(1.0, "lidar", &good), Err(Rejection::OutOfOrder(1.0)));
    assert_eq!(m.len(), 1, "only the good scan is kept");
    assert!(!m.on_odometry(f64::NAN, base) && !m.on_odometry(0.5, base), "bad or old odometry is ignored");
}

#[test]
fn the_pose_at_a_scan_is_interpolated() {
    let mut m = memory(MemoryConfig::default());
    m.on_odometry(0.0, base_at(0.0, 0.0, 0.3, 0.0));
    m.on_odometry(0.1, base_at(0.1, 0.0, 0.3, 0.2));
    let p = m.pose_at(0.025).unwrap();
    assert!((p.translation.x - 0.025).abs() < 1e-12);
    assert!((p.rotation.euler_angles().2 - 0.05).abs() < 1e-9);
    assert_eq!(m.pose_at(0.5).unwrap().translation.x, 0.1, "after the newest: the newest");
}

#[test]
fn configs_are_checked() {
    let bad = [
        MemoryConfig { resolution_m: 0.0, ..MemoryConfig::default() },
        MemoryConfig { frames: 0, ..MemoryConfig::default() },
        MemoryConfig { x_m: [1.0, -1.0], ..MemoryConfig::default() },
        MemoryConfig { y_m: [-0.81, 0.8], ..MemoryConfig::default() },
        MemoryConfig { max_scan_age_s: f64::NAN, ..MemoryConfig::default() },
    ];
    for cfg in bad {
        assert!(LidarMemory::new(cfg.clone(), mount(), &lidar()).is_err(), "{cfg:?}");
    }
}

#[test]
fn the_naive_memory_agrees_with_the_memory() {
    let cfg = MemoryConfig::default();
    let mut fast = memory(cfg.clone());
    let mut naive = naive::NaiveMemory::new(cfg, mount());
    let mut map = None;
    let mut cells = Default::default();
    for k in 0..4 {
        let t = k as f64 * 0.1;
        let b = base_at(0.05 * k as f64, 0.0, 0.33, 0.02 * k as f64);
        fast.on_odometry(t, b);
        let scan = surface(&b, [0.3, 1.6], [-0.6, 0.6], step_up);
        fast.on_scan(t, "lidar", &scan).unwrap();
        map = fast.height_map(t);
        cells = naive.update(&b, &scan);
    }
    let map = map.unwrap();
    let r = map.resolution as f64;
    let (mut compared, mut agree) = (0, 0);
    for ((i, j), z) in cells {
        let (x, y) = ((i as f64 + 0.5) * r, (j as f64 + 0.5) * r);
        if let Some(e) = map.elevation_at(x as f32, y as f32) {
            let e_heading = e - map.heading.translation.z as f32;
            compared += 1;
            // The memory takes a cell's height from the newest frame that saw it, the naive one the
            // highest point of any frame: they differ only on the step's edge.
            agree += usize::from((e_heading as f64 - z).abs() <= 1e-3);
        }
    }
    assert!(compared > 300, "{compared} cells compared");
    assert!(agree * 100 >= compared * 95, "{agree} of {compared} cells agree");
}

/// One sweep of a 32 x 360 dome over flat ground (z = 0), each column cast from the base's pose at
/// its own instant (`base_at_time`), over the sweep [t − 0.05, t + 0.05] s: the points in the
/// LiDAR's frame, as a spinning LiDAR reports them.
fn swept_scan(t: f64, base_at_time: impl Fn(f64) -> Isometry3<f64>) -> Vec<[f32; 3]> {
    let pattern = abot_robot::profile::Lidar { channels: 32, horizontal_steps: 360, ..lidar() };
    let rays = pattern.directions();
    let mut out = Vec::new();
    for (i, r) in rays.iter().enumerate() {
        let column = i / pattern.channels as usize;
        let at = t + pattern.sweep_s() * (column as f64 / pattern.horizontal_steps as f64 - 0.5);
        let sensor = base_at_time(at) * mount();
        let (origin, down) = (sensor.translation.vector.z, (sensor.rotation * r).z);
        if down < -1e-3 {
            let range = -origin / down;
            if range < 3.0 {
                out.push([(r.x * range) as f32, (r.y * range) as f32, (r.z * range) as f32]);
            }
        }
    }
    out
}

#[test]
fn a_sweep_taken_while_the_trunk_pitches_is_deskewed_onto_the_ground() {
    // Walking at 0.5 m/s with the trunk pitching nose-down at 1 rad/s (6° over the sweep), as on
    // a stair; the odometry at 100 Hz.
    let base = |t: f64| Isometry3::new(Vector3::new(0.5 * t, 0.0, 0.33), Vector3::new(0.0, -0.1 + 1.0 * t, 0.0));
    let worst = |deskew: bool| {
        let mut m = LidarMemory::new(MemoryConfig { deskew, ..MemoryConfig::default() }, mount(), &lidar()).unwrap();
        for k in 0..=20 {
            m.on_odometry(k as f64 * 0.01, base(k as f64 * 0.01));
        }
        assert!(m.can_place(0.1) && (!deskew || !m.can_place(0.16)), "deskew {deskew}");
        m.on_scan(0.1, "lidar", &swept_scan(0.1, base)).unwrap();
        let map = m.height_map(0.1).unwrap();
        assert!(map.seen_cells() > 300, "{} cells", map.seen_cells());
        map.elevation.iter().filter(|e| !e.is_nan()).fold(0.0f32, |w, e| w.max(e.abs()))
    };
    let (with, without) = (worst(true), worst(false));
    assert!(with < 0.01, "deskewed: the ground within 1 cm, worst {with} m");
    assert!(without > 0.03, "the pitch during the sweep moves the ground by centimetres: {without} m");
}

#[test]
fn a_scan_is_held_until_the_odometry_covers_its_sweep_and_placed_in_order() {
    // Deskewed: a scan captured at t (the middle of its 0.1 s sweep) needs the odometry to t + 0.05.
    let mut m = LidarMemory::new(MemoryConfig::default(), mount(), &lidar()).unwrap();
    let base = base_at(0.0, 0.0, 0.33, 0.0);
    let scan = surface(&base, [0.5, 1.0], [-0.2, 0.2], |_, _| 0.0);
    let ms = |t: f64| (t * 1e3).round() as i64 * 1_000_000;
    let mut log: Vec<(i64, Result<usize, Rejection>)> = Vec::new();
    let record = |log: &mut Vec<_>, m: &LidarMemory, s: Scan, r: Placed| {
        assert_eq!(s.points.len(), scan.len(), "the scan's own points come back");
        if r.is_ok() {
            assert_eq!(m.newest_scan(), Some(s.t), "the memory just after the scan");
        }
        log.push((s.stamp_ns, r.map(|st| st.points)));
    };
    m.on_odometry(0.0, base);
    m.on_odometry(0.12, base);
    // Covered: placed at once, nothing held.
    m.take_scan(ms(0.05), "lidar", &scan, |m, s, r| record(&mut log, m, s, r));
    assert_eq!((log.len(), m.held()), (1, 0));
    // Not yet covered: held (a copy), then placed when the odometry gets there.
    m.take_scan(ms(0.15), "lidar", &scan, |m, s, r| record(&mut log, m, s, r));
    assert_eq!((log.len(), m.held()), (1, 1));
    m.on_odometry(0.19, base);
    m.place_held(|m, s, r| record(&mut log, m, s, r));
    assert_eq!((log.len(), m.held()), (1, 1), "0.19 s is short of the sweep's end, 0.2 s");
    m.on_odometry(0.21, base);
    m.place_held(|m, s, r| record(&mut log, m, s, r));
    assert_eq!((log.len(), m.held()), (2, 0));
    // Odometry stopped: a third held scan places the oldest with the odometry there is.
    for t in [0.25, 0.35, 0.45] {
        m.take_scan(ms(t), "lidar", &scan, |m, s, r| record(&mut log, m, s, r));
    }
    assert_eq!((log.len(), m.held()), (3, 2));
    // A bad scan is refused at once; the held ones stay held.
    m.take_scan(ms(0.55), "lidar", &[], |m, s, r| record_any(&mut log, m, s, r));
    assert_eq!((log.len(), m.held()), (4, 2));
    let stamps: Vec<i64> = log.iter().map(|(s, _)| *s).collect();
    assert_eq!(stamps, [ms(0.05), ms(0.15), ms(0.25), ms(0.55)]);
    assert!(log[..3].iter().all(|(_, r)| r == &Ok(scan.len())), "{log:?}");
    assert_eq!(log[3].1, Err(Rejection::Empty));
}

/// Records an outcome without looking at the points (a refused scan's may be empty).
fn record_any(log: &mut Vec<(i64, Result<usize, Rejection>)>, _m: &LidarMemory, s: Scan, r: Placed) {
    log.push((s.stamp_ns, r.map(|st| st.points)));
}
