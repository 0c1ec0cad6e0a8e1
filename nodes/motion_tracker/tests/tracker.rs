//! The tracker core on scripted inputs: requests by name or by reference, playback, the end of a
//! clip, and staying warm on the standing pose while idle.

use std::path::Path;

use abot_msgs::abot_msgs::msg::{BehaviorState, LowState, MotionFrame, MotionReference};
use abot_msgs::time::to_ros_time;
use abot_msgs::time::Nanos;
use abot_robot::RobotModel;
use motion_tracker::flow::FlowPolicy;
use motion_tracker::tracker::{Backend, FlowState, TrackerCore};
use motion_tracker::Library;

const MS: Nanos = 1_000_000;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn standing_state(t: Nanos) -> LowState {
    let mut s = LowState::default();
    s.header.stamp = to_ros_time(t);
    for (j, q) in RobotModel::tutu().nominal_pose().iter().enumerate() {
        s.motor_state[j].q = *q;
    }
    s.imu_orientation.w = 1.0;
    s
}

/// The reference backend with the robot's stand gains (its profile), as the node builds it.
fn stand_gains() -> Backend {
    let stand = RobotModel::tutu().profile().gains.stand;
    Backend::Reference { kp: stand.kp, kd: stand.kd }
}

fn tracker(backend: Backend) -> TrackerCore {
    let robot = RobotModel::tutu();
    let library = Library::load(&root().join("motions"), &robot).unwrap();
    TrackerCore::new(robot, library, backend, 50.0)
}

fn active(core: &mut TrackerCore, yes: bool) {
    let state = BehaviorState { active_runner: if yes { "tracking" } else { "arbiter" }.into(), ..Default::default() };
    core.on_behavior_state(&state);
}

#[test]
fn idle_it_tracks_the_standing_pose_and_unknown_clips_are_refused() {
    let mut core = tracker(stand_gains());
    core.on_lowstate(standing_state(0), 0);
    let out = core.step(0).unwrap();
    let q0 = RobotModel::tutu().nominal_pose();
    assert!(out.q.iter().zip(&q0).all(|(a, b)| (a - b).abs() < 1e-12));
    let error = core.on_request(MotionReference { name: "moonwalk".into(), ..Default::default() }, 0).unwrap_err();
    assert!(error.contains("unknown clip `moonwalk`") && error.contains("bow"), "{error}");
    assert_eq!(core.requests_rejected, 1);
}

#[test]
fn a_clip_plays_to_its_end_reports_done_and_stops_when_handed_back() {
    let mut core = tracker(stand_gains());
    active(&mut core, true);
    core.on_lowstate(standing_state(0), 0);
    core.on_request(MotionReference { name: "nod".into(), ..Default::default() }, 0).unwrap();
    let library = Library::load(&root().join("motions"), &RobotModel::tutu()).unwrap();
    let nod = &library.clips["nod"];
    let mut t = 0;
    while !core.status().done {
        core.on_lowstate(standing_state(t), t);
        let out = core.step(t).unwrap();
        let reference = nod.sample(t as f64 / 1e9);
        assert!(out.q.iter().zip(&reference.q).all(|(a, b)| (a - b).abs() < 1e-12), "targets are the reference");
        assert_eq!(out.kp, vec![RobotModel::tutu().profile().gains.stand.kp; 12]);
        t += 20 * MS;
        assert!(t < 5000 * MS, "never done");
    }
    let duration = (t - 20 * MS) as f64 / 1e9;
    assert!((duration - nod.duration()).abs() < 0.021, "done after {duration} s for a {} s clip", nod.duration());
    assert_eq!(core.status().motion, "nod");
    // Handed back: idle again, done cleared.
    active(&mut core, false);
    core.on_lowstate(standing_state(t), t);
    core.step(t).unwrap();
    assert!(!core.status().done && core.status().motion.is_empty());
}

#[test]
fn a_reference_from_ik_is_validated_like_a_library_clip() {
    let mut core = tracker(stand_gains());
    core.on_lowstate(standing_state(0), 0);
    let robot = RobotModel::tutu();
    let frame = |calf: f64| {
        let mut f = MotionFrame { joint_positions: robot.nominal_pose(), ..Default::default() };
        f.joint_positions[2] = calf;
        f.root_position.z = 0.333;
        f.root_orientation.w = 1.0;
        f
    };
    let mut reference = MotionReference {
        name: "ik_reach".into(),
        fps: 50.0,
        joint_names: robot.joint_names().to_vec(),
        frames: vec![frame(-1.5), frame(-1.6)],
        ..Default::default()
    };
    core.on_request(reference.clone(), 0).unwrap();
    reference.frames[1] = frame(-3.5);
    let error = core.on_request(reference.clone(), 0).unwrap_err();
    assert!(error.contains("frame 1") && error.contains("FL_calf_joint"), "{error}");
    reference.joint_names[0] = "FL_knee_joint".into();
    assert!(core.on_request(reference, 0).unwrap_err().contains("FL_knee_joint"));
}

#[test]
fn the_flow_backend_stays_warm_and_its_lockstep_runs_repeat() {
    let run = || {
        let policy = FlowPolicy::load(&root().join("policies/tracking_random"), &RobotModel::tutu(), 7).unwrap();
        let mut core = tracker(Backend::Flow(Box::new(FlowState::new(policy))));
        core.on_lowstate(standing_state(0), 0);
        core.on_request(MotionReference { name: "bow".into(), ..Default::default() }, 0).unwrap();
        (0..10)
            .map(|k| {
                let t = k * 20 * MS;
                core.on_lowstate(standing_state(t), t);
                core.step(t).unwrap().q
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b, "same seed, same inputs: same targets");
    assert!(a.iter().flatten().all(|v| v.is_finite()));
}
