//! Motion tracking through DDS in lockstep (launch_configs/sim_track.yaml): clips of `motions/`
//! played on request with the `reference` backend, graded on `/sim/ground_truth` (MPJPE over the
//! bodies, report §5.1.1), which no node of the graph reads.

use std::sync::Mutex;
use std::time::Duration;

use abot_integration::graph::{start_standing, GraphRun, Observer};
use abot_robot::RobotModel;
use abot_runtime::time::{from_ros_time, Nanos};
use motion_tracker::metrics::{align, body_error};
use motion_tracker::Library;
use nalgebra::{Isometry3, Translation3};

const CONFIG: &str = "launch_configs/sim_track.yaml";
const SEC: Nanos = 1_000_000_000;
const WALL: Duration = Duration::from_secs(180);

static SERIAL: Mutex<()> = Mutex::new(());

fn standing() -> (GraphRun, Observer) {
    start_standing(CONFIG)
}

fn library() -> Library {
    Library::load(&abot_integration::root().join("motions"), &RobotModel::tutu()).unwrap()
}

/// The base pose of the ground truth at `t`, if there is a sample then.
fn root_at(obs: &Observer, t: Nanos) -> Option<Isometry3<f64>> {
    let s = obs.truth.iter().find(|s| s.time == t)?;
    Some(Isometry3::from_parts(Translation3::from(s.position), s.orientation))
}

/// Plays `clip` and grades it: (MPJPE mm, worst tilt deg, the arbiter's state afterwards).
fn play(graph: &mut GraphRun, obs: &mut Observer, clip: &str) -> (f64, f64) {
    let library = library();
    let reference = &library.clips[clip];
    obs.play(clip);
    assert!(
        obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "tracking")),
        "`play {clip}` not accepted: {:?}\n{}",
        obs.states.last(),
        graph.dump()
    );
    let done =
        obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "stand" && s.reason.contains("done")));
    assert!(done, "`{clip}` never finished: {:?}", obs.states.last());
    obs.wait_sim_time(obs.sim_time() + SEC, WALL);
    let robot = RobotModel::tutu();
    let playing: Vec<_> = obs.tracking.iter().filter(|s| s.motion == clip && s.active).collect();
    let start = from_ros_time(&playing.first().expect("tracker status while playing").header.stamp);
    let start_pose = root_at(obs, start).expect("ground truth at the clip's start");
    let mut errors = Vec::new();
    for status in &playing {
        let t = from_ros_time(&status.header.stamp);
        let (Some(root), Some(state)) =
            (root_at(obs, t), obs.lowstates.iter().find(|s| from_ros_time(&s.header.stamp) == t))
        else {
            continue;
        };
        let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let frame = reference.sample((t - start) as f64 / 1e9);
        errors.push(body_error(&robot, &root, &q, &align(&start_pose, &frame.root), &frame.q));
    }
    assert!(errors.len() > 50, "only {} graded instants", errors.len());
    let mpjpe = errors.iter().sum::<f64>() / errors.len() as f64 * 1e3;
    let tilt = obs.truth.iter().filter(|s| s.time >= start).map(|s| s.tilt_deg).fold(0.0, f64::max);
    (mpjpe, tilt)
}

#[test]
fn the_reference_backend_plays_bow_and_shake_hand_without_a_fall() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    for clip in ["bow", "shake_hand"] {
        let (mpjpe, tilt) = play(&mut graph, &mut obs, clip);
        println!("`{clip}` (reference backend): MPJPE {mpjpe:.1} mm over the bodies, worst tilt {tilt:.1} deg; back to `stand`");
        assert!(tilt < 25.0, "`{clip}` tipped to {tilt:.1} deg");
        assert!(mpjpe < 60.0, "`{clip}` MPJPE {mpjpe:.1} mm");
        assert!(obs.truth.last().unwrap().position.z > 0.25, "not standing after `{clip}`");
    }
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn an_unknown_clip_is_rejected_and_nothing_moves() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    let before = *obs.truth.last().unwrap();
    obs.play("moonwalk");
    assert!(obs.wait_until(WALL, |o| o.answer_to("play").is_some()), "no answer to `play moonwalk`");
    let answer = obs.answer_to("play").unwrap().clone();
    println!("`play moonwalk`: {}", answer.reason);
    assert!(!answer.last_command_accepted && answer.reason.contains("unknown motion `moonwalk`"), "{}", answer.reason);
    obs.wait_sim_time(obs.sim_time() + SEC, WALL);
    let after = *obs.truth.last().unwrap();
    assert_eq!(obs.states.last().unwrap().state, "stand");
    assert!((after.position - before.position).norm() < 0.01, "the robot moved");
    assert!(graph.stop(), "{}", graph.dump());
}

/// Standing, then `wave_front_left` played until the paw is in the air; and when that was.
fn mid_wave() -> (GraphRun, Observer, Nanos) {
    let (graph, mut obs) = standing();
    obs.play("wave_front_left");
    assert!(obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "tracking")));
    let lifted = obs.sim_time() + 2 * SEC;
    obs.wait_sim_time(lifted, WALL);
    (graph, obs, lifted)
}

#[test]
fn stand_interrupts_a_clip_and_blends_out_without_a_fall() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs, lifted) = mid_wave();
    obs.command("stand", 0);
    assert!(obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "stand")));
    obs.wait_sim_time(obs.sim_time() + 2 * SEC, WALL);
    let tilt = obs.truth.iter().filter(|s| s.time >= lifted).map(|s| s.tilt_deg).fold(0.0, f64::max);
    let last = *obs.truth.last().unwrap();
    println!(
        "interrupted `wave_front_left` mid-wave: back to `stand`, worst tilt {tilt:.1} deg, base at {:.3} m",
        last.position.z
    );
    assert!(tilt < 20.0 && last.position.z > 0.28, "did not blend back to standing safely");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn a_tracker_killed_mid_clip_leaves_the_robot_standing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs, _) = mid_wave();
    graph.kill_node("motion_tracker");
    let killed_at = obs.sim_time();
    let stood = |o: &Observer| o.state_since(killed_at, "stand").is_some();
    assert!(obs.wait_until(WALL, stood), "not back to standing\n{}", graph.dump());
    let reason = obs.state_since(killed_at, "stand").unwrap().reason.clone();
    obs.wait_sim_time(obs.sim_time() + 2 * SEC, WALL);
    let tilt = obs.truth.iter().filter(|s| s.time >= killed_at).map(|s| s.tilt_deg).fold(0.0, f64::max);
    let last = *obs.truth.last().unwrap();
    let down = obs
        .states
        .iter()
        .any(|s| from_ros_time(&s.header.stamp) >= killed_at && ["recovery", "passive"].contains(&s.state.as_str()));
    println!("tracker killed mid-wave: `stand` ({reason}), worst tilt {tilt:.1} deg, base at {:.3} m", last.position.z);
    assert!(!down && reason.contains("upright"), "went down or for another reason: {reason}");
    assert!(tilt < 20.0 && last.tilt_deg < 5.0 && last.position.z > 0.28, "not standing: {last:?}");
    graph.stop(); // the launcher reports the killed node: not a clean exit, by design
}
