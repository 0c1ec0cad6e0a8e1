//! The whole-body IK and the references it makes: on target, feet planted, balanced, inside the
//! limits, playable by the motion tracker; bad requests refused and counted.

use std::path::Path;

use abot_msgs::abot_msgs::msg::HandTarget;
use abot_msgs::geometry_msgs::msg::Point;
use abot_robot::tf::Frames;
use abot_robot::RobotModel;
use ik_reference::{IkConfig, IkReferenceCore};
use nalgebra::Vector3;

fn core() -> IkReferenceCore {
    IkReferenceCore::new(RobotModel::tutu(), IkConfig::default(), Frames::default()).unwrap()
}

fn request(x: f64, y: f64, z: f64) -> HandTarget {
    let mut r = HandTarget { valid: true, position: Point { x, y, z }, confidence: 1.0, ..Default::default() };
    r.header.frame_id = "base_link".into();
    r
}

/// A grid over the region `abot eval ik` samples (in front of a front paw, hand height).
fn region() -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    for x in [0.30, 0.36, 0.42] {
        for y in [-0.20, -0.13, -0.06, 0.06, 0.13, 0.20] {
            for z in [-0.15, -0.05, 0.05] {
                out.push(Vector3::new(x, y, z));
            }
        }
    }
    out
}

#[test]
fn reachable_targets_are_met_with_feet_planted_and_the_com_over_the_support() {
    let core = core();
    let robot = core.ik().robot();
    for target in region() {
        let plan = core.plan(&target).unwrap_or_else(|e| panic!("{target:?}: {e}"));
        let s = &plan.solution;
        assert!(s.residual < 1e-3, "{target:?}: {:.2} mm off", s.residual * 1e3);
        assert!(s.support_slip < 1e-3, "{target:?}: a support foot slid {:.2} mm", s.support_slip * 1e3);
        assert!(s.com_margin >= ik_reference::reference::SUPPORT_MARGIN, "{target:?}: CoM margin {}", s.com_margin);
        for (j, v) in s.q.iter().enumerate() {
            let l = robot.limits(j);
            assert!((l.lower..=l.upper).contains(v), "{target:?}: {} = {v}", robot.joint_names()[j]);
        }
        let side = if target.y >= 0.0 { "FL" } else { "FR" };
        assert_eq!(robot.legs()[plan.leg].name, side);
    }
}

#[test]
fn the_reference_goes_from_standing_to_the_hand_and_back_with_the_support_feet_on_their_spots() {
    let core = core();
    let robot = core.ik().robot();
    let plan = core.plan(&Vector3::new(0.38, -0.12, 0.0)).unwrap();
    let planted = core.ik().planted();
    let timing = IkConfig::default().timing;
    let fps = robot.profile().rates.decision_hz;
    assert_eq!(plan.frames.len(), (timing.duration() * fps).round() as usize + 1);
    let q0 = robot.nominal_pose();
    for end in [&plan.frames[0], plan.frames.last().unwrap()] {
        assert!(end.q.iter().zip(&q0).all(|(a, b)| (a - b).abs() < 1e-6), "ends standing");
        assert!((end.root.translation.vector - core.ik().standing_root().translation.vector).norm() < 1e-9);
    }
    for (k, frame) in plan.frames.iter().enumerate() {
        let t = k as f64 / fps;
        let poses = robot.forward_kinematics(&frame.q).unwrap();
        for (l, leg) in robot.legs().iter().enumerate() {
            let foot = frame.root.transform_point(&poses.get(leg.foot_link).translation.vector.into()).coords;
            if l == plan.leg {
                assert!(foot.z >= planted[l].z - 1e-9, "the paw goes into the ground at {t:.2} s");
                if (timing.hold_start()..=timing.hold_end()).contains(&t) {
                    assert!((foot - plan.target).norm() < 1e-3, "off the hand during the hold at {t:.2} s");
                }
            } else {
                assert!((foot - planted[l]).norm() < 1e-6, "{} slid at {t:.2} s", leg.name);
            }
        }
    }
}

#[test]
fn the_motion_tracker_accepts_the_generated_reference() {
    let mut core = core();
    let reference = core.on_request(&request(0.36, 0.1, -0.05), 0).unwrap();
    let robot = RobotModel::tutu();
    let motions = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../motions");
    let library = motion_tracker::Library::load(&motions, &robot).unwrap();
    let backend = motion_tracker::tracker::Backend::Reference { kp: 40.0, kd: 1.0 };
    let mut tracker = motion_tracker::tracker::TrackerCore::new(robot, library, backend, 50.0);
    tracker.on_request(reference.clone(), 0).unwrap();
    assert!(reference.name.starts_with("ik_reach_FL"), "{}", reference.name);
    let status = core.status();
    assert_eq!((status.requests, status.generated, status.rejected), (1, 1, 0));
    assert_eq!(status.leg, "FL");
    assert!(status.residual_m < 1e-3 && status.hold_end_s > status.hold_start_s);
}

#[test]
fn a_target_out_of_reach_is_moved_into_reach_and_refused_beyond_the_limit() {
    let core = core();
    let ik = core.ik();
    // 0.55 m ahead at hand height: a little beyond the leg; 1.2 m: far beyond.
    for (x, refused) in [(0.55, false), (1.2, true)] {
        let target = ik.standing_root().transform_point(&Vector3::new(x, -0.1, 0.0).into()).coords;
        let s = ik.solve(1, &target, None).unwrap();
        assert!(s.residual.is_finite() && s.residual > 1e-3, "x = {x}: residual {}", s.residual);
        assert!(s.q.iter().all(|v| v.is_finite()));
        let standing_foot = ik.planted()[1];
        assert!((s.foot - target).norm() < (standing_foot - target).norm(), "the paw moved towards it");
        let plan = core.plan(&Vector3::new(x, -0.1, 0.0));
        assert_eq!(plan.is_err(), refused, "x = {x}: {:?}", plan.as_ref().err());
        if let Err(e) = plan {
            assert!(e.contains("out of reach"), "{e}");
        }
    }
}

#[test]
fn bad_requests_are_refused_named_and_counted() {
    let mut core = core();
    let mut not_valid = request(0.36, 0.1, 0.0);
    not_valid.valid = false;
    let mut wrong_frame = request(0.36, 0.1, 0.0);
    wrong_frame.header.frame_id = "odom".into();
    let cases = [
        (request(f64::NAN, 0.1, 0.0), "not finite"),
        (request(0.36, f64::INFINITY, 0.0), "not finite"),
        (request(-0.3, 0.1, 0.0), "behind the front hips"),
        (not_valid, "not valid"),
        (wrong_frame, "frame_id `odom`"),
        (request(1e300, 0.0, 0.0), "walk up to it first"),
    ];
    for (k, (bad, reason)) in cases.iter().enumerate() {
        let error = core.on_request(bad, 0).unwrap_err();
        assert!(error.contains(reason), "{error}");
        assert_eq!(core.status().rejected, k as u64 + 1);
        assert_eq!(core.status().last_rejection, error);
    }
    // And it keeps answering.
    core.on_request(&request(0.36, -0.1, 0.0), 0).unwrap();
    assert_eq!(core.status().generated, 1);
}

#[test]
fn the_hold_found_in_a_generated_reference_is_its_own_hold_and_leg() {
    let mut core = core();
    let reference = core.on_request(&request(0.38, -0.12, 0.0), 0).unwrap();
    let robot = RobotModel::tutu();
    let hold = motion_tracker::library::hold_of(&reference, &robot).unwrap();
    let (start, end) = hold.seconds(reference.fps);
    let status = core.status();
    assert!((start - status.hold_start_s).abs() < 1e-9 && (end - status.hold_end_s).abs() < 1e-9, "{start} {end}");
    assert_eq!(robot.legs()[hold.leg].name, "FR");
}
