//! What `play` may ask for: a library clip by name or by free text, and a generated reference
//! (`/behavior/reference`) checked like a library clip before it is kept.

mod common;

use common::{catalog, runner_targets, standing_state};

use abot_msgs::abot_msgs::msg::{BehaviorCommand, HandTarget, MotionReference};
use abot_msgs::time::{to_ros_time, Nanos};
use abot_robot::tf::Frames;
use abot_robot::RobotModel;
use behavior_arbiter::{ArbiterConfig, ArbiterCore, GraphSpec};
use ik_reference::{IkConfig, IkReferenceCore};

const MS: Nanos = 1_000_000;
const SHIPPED: &str = include_str!("../../../launch_configs/behavior_graph.yaml");

fn tick(a: &mut ArbiterCore, t: Nanos) -> behavior_arbiter::StepOutput {
    a.on_lowstate(standing_state(t, &[0.0; 12]), t);
    for runner in ["locomotion", "tracking"] {
        a.on_runner_targets(runner, runner_targets(t), t).unwrap();
    }
    a.step(t)
}

/// The shipped graph with the library, standing at t = 3 s.
fn standing() -> (ArbiterCore, Nanos) {
    let graph: GraphSpec = serde_yaml::from_str(SHIPPED).unwrap();
    let mut a = ArbiterCore::new(RobotModel::tutu(), graph, ArbiterConfig::default()).unwrap();
    a.set_motions(catalog());
    a.on_command(BehaviorCommand { skill: "stand".into(), ..Default::default() });
    let mut t = 0;
    while t <= 3000 * MS {
        tick(&mut a, t);
        t += 20 * MS;
    }
    assert_eq!(a.state(), "stand");
    (a, t)
}

fn play(a: &mut ArbiterCore, t: Nanos, motion: &str, text: &str) -> behavior_arbiter::StepOutput {
    let mut c =
        BehaviorCommand { skill: "play".into(), motion: motion.into(), text: text.into(), ..Default::default() };
    c.header.stamp = to_ros_time(t);
    a.on_command(c);
    tick(a, t)
}

#[test]
fn free_text_picks_the_clip_its_words_name_and_is_refused_when_vague_or_unknown() {
    let c = catalog();
    assert_eq!(c.pick_by_text("wave your left paw").unwrap(), "wave_front_left");
    assert_eq!(c.pick_by_text("Give me a handshake... shake hands!").unwrap(), "shake_hand");
    assert_eq!(c.pick_by_text("please bow").unwrap(), "bow");
    let vague = c.pick_by_text("wave your paw").unwrap_err();
    assert!(vague.contains("wave_front_left") && vague.contains("wave_front_right"), "{vague}");
    let unknown = c.pick_by_text("do a backflip").unwrap_err();
    assert!(unknown.contains("no clip matches well enough"), "{unknown}");
    assert!(c.pick_by_text("the, and!").unwrap_err().contains("names no motion"));
}

#[test]
fn play_with_text_sends_the_picked_clip_and_a_vague_text_changes_nothing() {
    let (mut a, t) = standing();
    let out = play(&mut a, t, "", "wave your paw");
    let (_, accepted, reason) = out.answer.unwrap();
    assert!(!accepted && reason.contains("equally"), "{reason}");
    assert_eq!(a.state(), "stand");
    let out = play(&mut a, t + 20 * MS, "", "nod twice");
    assert!(out.answer.unwrap().1);
    assert_eq!(a.state(), "tracking");
    let request = out.motion_request.unwrap();
    assert_eq!(request.name, "nod");
    assert!(request.frames.is_empty(), "a library clip goes by name");
}

fn ik_reference() -> MotionReference {
    let mut core = IkReferenceCore::new(RobotModel::tutu(), IkConfig::default(), Frames::default()).unwrap();
    let mut target = HandTarget { valid: true, ..Default::default() };
    target.header.frame_id = "base_link".into();
    (target.position.x, target.position.y, target.position.z) = (0.36, -0.12, -0.05);
    core.on_request(&target, 0).unwrap()
}

#[test]
fn a_generated_reference_is_kept_and_played_whole() {
    let (mut a, t) = standing();
    let reference = ik_reference();
    a.on_reference(reference.clone()).unwrap();
    let out = play(&mut a, t, &reference.name, "");
    assert!(out.answer.as_ref().unwrap().1, "{:?}", out.answer);
    assert_eq!(a.state(), "tracking");
    let request = out.motion_request.unwrap();
    assert_eq!(request.frames.len(), reference.frames.len());
    assert_eq!(request, reference);
}

#[test]
fn a_generated_reference_the_library_would_refuse_is_refused_and_not_playable() {
    let (mut a, t) = standing();
    let good = ik_reference();
    let mut renamed_joint = good.clone();
    renamed_joint.joint_names[3] = "FR_knee".into();
    let mut nan = good.clone();
    nan.frames[10].joint_positions[2] = f64::NAN;
    let mut beyond_limit = good.clone();
    beyond_limit.frames[30].joint_positions[1] = 9.0;
    let mut library_name = good.clone();
    library_name.name = "bow".into();
    let mut no_fps = good.clone();
    no_fps.fps = 0.0;
    let cases = [
        (renamed_joint, "FR_knee"),
        (nan, "NaN"),
        (beyond_limit, "outside its limits"),
        (library_name, "the name of a library clip"),
        (no_fps, "not a frame rate"),
    ];
    for (bad, reason) in cases {
        let name = bad.name.clone();
        let error = a.on_reference(bad).unwrap_err();
        assert!(error.contains(reason), "{error}");
        if name != "bow" {
            let out = play(&mut a, t, &name, "");
            let (_, accepted, why) = out.answer.unwrap();
            assert!(!accepted && why.contains("unknown motion"), "{why}");
            assert_eq!(a.state(), "stand");
        }
    }
}
