//! Hand fusion on synthetic detections: a hand's 21 landmarks projected through the profile's
//! cameras from where the robot is (odometry), with pixel noise, false detections and gaps.

use abot_msgs::abot_msgs::msg::{HandLandmarks, HandTarget};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::time::{to_ros_time, Nanos};
use abot_robot::RobotModel;
use hand_fusion::{FusionConfig, HandFusionCore, LANDMARKS};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

const MS: Nanos = 1_000_000;
const TICK: Nanos = 20 * MS;

/// A hand held up, palm towards the robot (+x away from it): the palm's centre at the origin,
/// wrist 0.072 m below, the four knuckles 0.018 m above, fingertips above them. Wrist to middle
/// knuckle 0.09 m, the fusion's default hand length.
fn hand_points() -> [Vector3<f64>; LANDMARKS] {
    let mut p = [Vector3::zeros(); LANDMARKS];
    p[0] = Vector3::new(0.0, 0.0, -0.072);
    // Thumb 1-4, then each finger's knuckle and three more joints.
    for k in 0..4 {
        p[1 + k] = Vector3::new(0.0, 0.03 + 0.012 * k as f64, -0.05 + 0.02 * k as f64);
    }
    for (f, y) in [0.03, 0.01, -0.01, -0.03].iter().enumerate() {
        for k in 0..4 {
            p[5 + 4 * f + k] = Vector3::new(0.0, *y, 0.018 + 0.025 * k as f64);
        }
    }
    p
}

struct Scene {
    robot: RobotModel,
    rng: StdRng,
    pixel_sigma: f64,
}

impl Scene {
    fn new(seed: u64, pixel_sigma: f64) -> Self {
        Scene { robot: RobotModel::tutu(), rng: StdRng::seed_from_u64(seed), pixel_sigma }
    }

    /// What `camera` detects of a hand at `hand` (odom frame) with the robot at `base` (odom ← base).
    fn detect(&mut self, camera: &str, base: &Isometry3<f64>, hand: &Vector3<f64>, t: Nanos) -> Option<HandLandmarks> {
        let spec = self.robot.profile().cameras[camera].clone();
        let pose = base * self.robot.link_pose(&self.robot.nominal_pose(), &spec.link).unwrap();
        let noise = Normal::new(0.0, self.pixel_sigma.max(1e-12)).unwrap();
        let mut l = HandLandmarks {
            camera: camera.into(),
            image_width: spec.width,
            image_height: spec.height,
            score: 0.9,
            handedness: "right".into(),
            ..Default::default()
        };
        l.header.stamp = to_ros_time(t);
        for (i, p) in hand_points().iter().enumerate() {
            let (u, v) = spec.project(&pose.inverse_transform_point(&Point3::from(hand + p)).coords)?;
            l.u[i] = u + noise.sample(&mut self.rng);
            l.v[i] = v + noise.sample(&mut self.rng);
            l.visibility[i] = 1.0;
        }
        Some(l)
    }
}

fn odometry(base: &Isometry3<f64>, t: Nanos) -> Odometry {
    let mut o = Odometry::default();
    o.header.stamp = to_ros_time(t);
    let (p, q) = (base.translation.vector, base.rotation.quaternion());
    (o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z) = (p.x, p.y, p.z);
    (o.pose.pose.orientation.w, o.pose.pose.orientation.x, o.pose.pose.orientation.y, o.pose.pose.orientation.z) =
        (q.w, q.i, q.j, q.k);
    o
}

fn core() -> HandFusionCore {
    HandFusionCore::new(&RobotModel::tutu(), FusionConfig::default(), "base_link").unwrap()
}

fn position(t: &HandTarget) -> Vector3<f64> {
    Vector3::new(t.position.x, t.position.y, t.position.z)
}

/// Runs `seconds` of 50 Hz ticks with 25 Hz detections from `cameras`, the robot at `base(t)`;
/// returns the last target and the largest error of the valid targets after the first second.
fn run(
    fusion: &mut HandFusionCore,
    scene: &mut Scene,
    cameras: &[&str],
    hand: Vector3<f64>,
    base: impl Fn(Nanos) -> Isometry3<f64>,
    seconds: f64,
) -> (HandTarget, f64) {
    run_scanned(fusion, scene, cameras, hand, base, seconds, None)
}

/// [`run`], with `scan` (points in the LiDAR link's frame) every 100 ms when given.
fn run_scanned(
    fusion: &mut HandFusionCore,
    scene: &mut Scene,
    cameras: &[&str],
    hand: Vector3<f64>,
    base: impl Fn(Nanos) -> Isometry3<f64>,
    seconds: f64,
    scan: Option<&[[f32; 3]]>,
) -> (HandTarget, f64) {
    let mut worst: f64 = 0.0;
    let mut last = HandTarget::default();
    let ticks = (seconds * 50.0) as i64;
    for k in 0..ticks {
        let t = k * TICK;
        fusion.on_odometry(&odometry(&base(t), t)).unwrap();
        if let Some(points) = scan.filter(|_| k % 5 == 0) {
            fusion.on_scan(t, points).unwrap();
        }
        if k % 2 == 0 {
            for camera in cameras {
                if let Some(l) = scene.detect(camera, &base(t), &hand, t) {
                    fusion.on_landmarks(&l).unwrap();
                }
            }
        }
        last = fusion.step(t);
        if t >= 1000 * MS {
            assert!(last.valid, "lost the hand at {t}");
            let truth = base(t).inverse_transform_point(&Point3::from(hand)).coords;
            worst = worst.max((position(&last) - truth).norm());
        }
    }
    (last, worst)
}

#[test]
fn two_cameras_triangulate_the_hand() {
    // At 45° to the right, 1.2 m out: in the front and the right camera.
    let hand = Vector3::new(0.9, -0.8, 0.1);
    let mut scene = Scene::new(1, 2.0);
    let mut fusion = core();
    let (target, worst) = run(&mut fusion, &mut scene, &["front", "right"], hand, |_| Isometry3::identity(), 3.0);
    println!("triangulated at 1.2 m, 2 px noise: worst error {:.1} mm", worst * 1e3);
    assert_eq!(target.num_cameras, 2);
    assert!(fusion.status().triangulated > 50 && fusion.status().from_hand_size == 0);
    assert!(worst < 0.03, "{worst}");
    assert!(target.confidence > 0.5 && target.header.frame_id == "base_link");
}

#[test]
fn one_camera_places_the_hand_from_its_size_with_a_larger_error() {
    let hand = Vector3::new(0.6, 0.0, 0.05);
    let mut scene = Scene::new(2, 1.0);
    let mut fusion = core();
    let (target, worst) = run(&mut fusion, &mut scene, &["front"], hand, |_| Isometry3::identity(), 3.0);
    println!("from the hand's size at 0.6 m, 1 px noise: worst error {:.1} mm", worst * 1e3);
    assert_eq!(target.num_cameras, 1);
    assert!(fusion.status().from_hand_size > 50 && fusion.status().triangulated == 0);
    assert!(worst < 0.02, "{worst}");
}

#[test]
fn the_target_stays_put_in_the_world_while_the_robot_walks() {
    // The robot walks at 0.5 m/s towards a hand 1.5 m ahead, seen by the front camera; the target in
    // the base frame comes closer as the robot does.
    let hand = Vector3::new(1.5, 0.0, 0.05);
    let walk =
        |t: Nanos| Isometry3::from_parts(Translation3::new(0.5 * t as f64 / 1e9, 0.0, 0.0), UnitQuaternion::identity());
    let mut scene = Scene::new(3, 1.0);
    let mut fusion = core();
    let (target, worst) = run(&mut fusion, &mut scene, &["front"], hand, walk, 2.0);
    println!("walking at 0.5 m/s: worst error {:.1} mm, target at x = {:.2} m", worst * 1e3, target.position.x);
    assert!((target.position.x - (1.5 - 0.5 * 1.98)).abs() < 0.08, "{}", target.position.x);
    // The hand itself does not move: its velocity is zero, whatever the robot does.
    assert!(target.velocity.x.abs() < 0.2, "{}", target.velocity.x);
    assert!(worst < 0.05, "{worst}");
}

#[test]
fn false_detections_on_one_camera_do_not_drag_the_target() {
    let hand = Vector3::new(0.9, -0.8, 0.1);
    let mut scene = Scene::new(4, 1.0);
    let mut fusion = core();
    let (before, _) = run(&mut fusion, &mut scene, &["front", "right"], hand, |_| Isometry3::identity(), 2.0);
    let mut rng = StdRng::seed_from_u64(5);
    let mut moved: f64 = 0.0;
    for k in 50..150 {
        let t = k * 2 * TICK;
        fusion.on_odometry(&odometry(&Isometry3::identity(), t)).unwrap();
        for camera in ["front", "right"] {
            if let Some(l) = scene.detect(camera, &Isometry3::identity(), &hand, t) {
                fusion.on_landmarks(&l).unwrap();
            }
        }
        // The left camera "sees" a hand at a random place: a hand-sized blob at the same image
        // time as the others (triangulated together), or alone between them (depth from its size).
        let at = if k % 2 == 0 { t + 10 * MS } else { t + 25 * MS };
        let mut ghost = scene.detect("front", &Isometry3::identity(), &hand, at).unwrap();
        ghost.camera = "left".into();
        let (du, dv) = (rng.random_range(-200.0..200.0), rng.random_range(-150.0..150.0));
        ghost.u.iter_mut().for_each(|u| *u = (*u + du).clamp(0.0, 640.0));
        ghost.v.iter_mut().for_each(|v| *v = (*v + dv).clamp(0.0, 480.0));
        fusion.on_landmarks(&ghost).unwrap();
        let target = fusion.step(t + 30 * MS);
        moved = moved.max((position(&target) - position(&before)).norm());
    }
    println!(
        "100 false detections: {} gated, the target moved at most {:.1} mm",
        fusion.status().outliers,
        moved * 1e3
    );
    assert!(fusion.status().outliers > 80, "{}", fusion.status().outliers);
    assert!(moved < 0.03, "{moved}");
}

#[test]
fn a_hand_not_seen_for_two_and_a_half_seconds_is_lost() {
    let hand = Vector3::new(0.6, 0.0, 0.05);
    let mut scene = Scene::new(6, 1.0);
    let mut fusion = core();
    run(&mut fusion, &mut scene, &["front"], hand, |_| Isometry3::identity(), 1.5);
    let seen = 1480 * MS;
    let held = fusion.step(seen + 2400 * MS);
    assert!(held.valid && (position(&held) - Vector3::new(0.6, 0.0, 0.05)).norm() < 0.03, "held where it was");
    assert!(!fusion.step(seen + 2600 * MS).valid);
    assert!(!fusion.status().tracking);
}

#[test]
fn bad_detections_are_refused_named_and_counted() {
    let mut scene = Scene::new(7, 0.0);
    let mut fusion = core();
    let good = scene.detect("front", &Isometry3::identity(), &Vector3::new(0.6, 0.0, 0.05), 0).unwrap();
    let mut nan = good.clone();
    nan.u[3] = f64::NAN;
    let mut unknown = good.clone();
    unknown.camera = "rear".into();
    let mut size = good.clone();
    size.image_width = 1280;
    let mut weak = good.clone();
    weak.score = 0.1;
    let mut hidden = good.clone();
    hidden.visibility = [0.0; LANDMARKS];
    let cases = [
        (nan, "NaN"),
        (unknown, "unknown camera `rear`"),
        (size, "1280 x 480"),
        (weak, "score 0.10"),
        (hidden, "0 of the 5 palm landmarks"),
    ];
    for (k, (bad, reason)) in cases.iter().enumerate() {
        let error = fusion.on_landmarks(bad).unwrap_err();
        assert!(error.contains(reason), "{error}");
        assert_eq!(fusion.status().rejected, k as u64 + 1);
    }
    // A hand behind the robot, seen by the left camera: refused when fused.
    let mut other = core();
    let back = scene.detect("left", &Isometry3::identity(), &Vector3::new(-0.3, 0.8, 0.05), 0).unwrap();
    other.on_landmarks(&back).unwrap();
    assert!(!other.step(0).valid);
    assert!(other.status().last_rejection.contains("behind the robot"), "{}", other.status().last_rejection);
    // And the good one still goes through.
    fusion.on_landmarks(&good).unwrap();
    assert!(fusion.step(0).valid);
}

/// A scan of the square patch of side `side` (m) facing the robot with its centre at `centre`
/// (odom frame, the robot at the origin), every 1 cm, in the LiDAR link's frame.
fn patch_scan(centre: Vector3<f64>, side: f64) -> Vec<[f32; 3]> {
    let robot = RobotModel::tutu();
    let link = robot.profile().lidar.clone().expect("a LiDAR").link;
    let lidar = robot.link_pose(&robot.nominal_pose(), &link).unwrap();
    let n = (side / 0.01) as i32;
    let mut points = Vec::new();
    for i in -n / 2..=n / 2 {
        for j in -n / 2..=n / 2 {
            let p = centre + Vector3::new(0.0, i as f64 * 0.01, j as f64 * 0.01);
            let q = lidar.inverse_transform_point(&Point3::from(p));
            points.push([q.x as f32, q.y as f32, q.z as f32]);
        }
    }
    points
}

#[test]
fn one_camera_places_the_hand_from_the_lidar_when_a_scan_shows_it() {
    // 1.5 m ahead, where the size prior is tens of mm off; the LiDAR sees the palm's face.
    let hand = Vector3::new(1.5, -0.1, 0.1);
    let mut scene = Scene::new(3, 2.0);
    let mut fusion = core();
    let scan = patch_scan(hand, 0.08);
    let (_, worst) =
        run_scanned(&mut fusion, &mut scene, &["front"], hand, |_| Isometry3::identity(), 3.0, Some(&scan));
    println!("from the LiDAR at 1.5 m, 2 px noise: worst error {:.1} mm", worst * 1e3);
    assert!(fusion.status().from_lidar > 50 && fusion.status().from_hand_size == 0, "{:?}", fusion.status());
    assert!(worst < 0.03, "{worst}");
}

#[test]
fn a_lidar_return_that_disagrees_with_the_hands_size_is_not_its_depth() {
    // The scan shows only a wall 1.5 m behind the hand: the ray hits it, far beyond the size's gate.
    let hand = Vector3::new(1.5, -0.1, 0.1);
    let mut scene = Scene::new(4, 2.0);
    let mut fusion = core();
    let wall = patch_scan(Vector3::new(3.0, -0.2, 0.2), 1.0);
    run_scanned(&mut fusion, &mut scene, &["front"], hand, |_| Isometry3::identity(), 3.0, Some(&wall));
    assert!(fusion.status().from_lidar == 0 && fusion.status().from_hand_size > 50, "{:?}", fusion.status());
    // A scan with no return is refused.
    let mut bare = core();
    assert!(bare.on_scan(0, &[]).is_err());
}
