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

/// The shipped flow-matching student (policies/tracking_student, trained by policies/train) tracks
/// through the graph, chosen at launch with `--set`: it loads under its contract, takes over on
/// `play`, plays two clips without a fall and hands the robot back standing. Its Table 2 figures
/// are printed by `abot eval tracking --backend flow` (README, Learned policies).
#[test]
fn the_learned_flow_tracker_plays_bow_and_shake_hand_without_a_fall() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let args = ["--set", "motion_tracker.backend=flow"];
    let graph = GraphRun::start_with(&abot_integration::graph::abot_binary(), CONFIG, &args);
    let obs = abot_integration::graph::Observer::new(graph.lease.domain);
    let (mut graph, mut obs) = abot_integration::graph::stand_up(graph, obs);
    let log = graph.dump();
    assert!(log.contains("flow policy policies/tracking_student on tract"), "not the trained student:\n{log}");
    for clip in ["bow", "shake_hand"] {
        let (mpjpe, tilt) = play(&mut graph, &mut obs, clip);
        println!(
            "`{clip}` (flow backend, trained student): MPJPE {mpjpe:.1} mm over the bodies, worst tilt {tilt:.1} deg"
        );
        assert!(obs.tracking.iter().any(|s| s.motion == clip && s.active), "the tracker never played `{clip}`");
        assert!(tilt < 25.0, "`{clip}` tipped to {tilt:.1} deg");
        assert!(mpjpe < LEARNED_MPJPE_MM, "`{clip}` MPJPE {mpjpe:.1} mm");
        assert!(obs.truth.last().unwrap().position.z > 0.25, "not standing after `{clip}`");
    }
    assert!(graph.stop(), "{}", graph.dump());
}

/// The student's bound here (mm): its per-clip figures are `abot eval tracking --backend flow`'s.
const LEARNED_MPJPE_MM: f64 = 30.0;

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

/// A hand target in the base frame of the standing robot, answered by `ik_reference`; the arbiter
/// plays the generated reference by name. Graded on the ground truth: the paw (FK of the measured
/// joints on the true base pose) against the target placed from the base pose at the request, on
/// the hold frames (report §5.3's e_exec).
#[test]
fn an_ik_reference_puts_the_paw_on_a_hand_target_and_the_robot_stands_again() {
    use abot_msgs::abot_msgs::msg::{HandTarget, IkStatus};
    use abot_msgs::topics;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    let mut requests = obs.publisher(topics::IK_REQUEST);
    let mut status = obs.subscription(topics::IK_STATUS);
    let target_base = nalgebra::Vector3::new(0.36, -0.12, -0.05);
    let mut request = HandTarget { valid: true, confidence: 1.0, num_cameras: 2, ..Default::default() };
    request.header.frame_id = "base_link".into();
    (request.position.x, request.position.y, request.position.z) = (target_base.x, target_base.y, target_base.z);
    // ik_reference answers every request it receives: send until it has answered one.
    let mut answer: Option<IkStatus> = None;
    let mut asked_at = obs.sim_time();
    for _ in 0..20 {
        asked_at = obs.sim_time();
        requests.publish(request.clone());
        let deadline = std::time::Instant::now() + Duration::from_secs(1);
        while answer.is_none() && std::time::Instant::now() < deadline {
            answer = status.drain().into_iter().find(|s| s.generated > 0);
            obs.poll();
            std::thread::sleep(Duration::from_millis(5));
        }
        if answer.is_some() {
            break;
        }
    }
    let answer = answer.unwrap_or_else(|| panic!("no reference from ik_reference\n{}", graph.dump()));
    println!(
        "ik_reference: `{}` for the {} paw, residual {:.2} mm, {:.2} ms, CoM {:.0} mm inside the support",
        answer.reference,
        answer.leg,
        answer.residual_m * 1e3,
        answer.solve_time_ms,
        answer.com_margin_m * 1e3
    );
    assert_eq!(answer.leg, "FR");
    assert!(answer.residual_m < 1e-3, "residual {} m", answer.residual_m);
    let stand_pose = root_at(&obs, asked_at).or_else(|| root_at(&obs, obs.sim_time())).unwrap();
    let target = stand_pose.transform_point(&target_base.into()).coords;
    // The arbiter has the reference once its /behavior/reference input counts it.
    let received = |o: &Observer| {
        o.states.last().is_some_and(|s| s.inputs.iter().any(|i| i.topic == "/behavior/reference" && i.received > 0))
    };
    assert!(obs.wait_until(WALL, received), "the arbiter never received the reference: {:?}", obs.states.last());
    obs.play(&answer.reference);
    assert!(
        obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "tracking")),
        "`play {}` not accepted: {:?}",
        answer.reference,
        obs.states.last()
    );
    let done =
        obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "stand" && s.reason.contains("done")));
    assert!(done, "the reach never finished: {:?}", obs.states.last());
    obs.wait_sim_time(obs.sim_time() + SEC, WALL);
    let playing: Vec<_> = obs.tracking.iter().filter(|s| s.motion == answer.reference && s.active).collect();
    let start = from_ros_time(&playing.first().expect("tracker status while playing").header.stamp);
    let hold = (start + (answer.hold_start_s * 1e9) as Nanos)..=(start + (answer.hold_end_s * 1e9) as Nanos);
    let robot = RobotModel::tutu();
    let foot_link = robot.legs().iter().find(|l| l.name == "FR").unwrap().foot_link;
    let mut errors = Vec::new();
    for state in obs.lowstates.iter().filter(|s| hold.contains(&from_ros_time(&s.header.stamp))) {
        let Some(root) = root_at(&obs, from_ros_time(&state.header.stamp)) else { continue };
        let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let poses = robot.forward_kinematics(&q).unwrap();
        let paw = root.transform_point(&poses.get(foot_link).translation.vector.into()).coords;
        errors.push((paw - target).norm());
    }
    assert!(errors.len() > 100, "only {} hold instants graded", errors.len());
    errors.sort_by(f64::total_cmp);
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let tilt = obs.truth.iter().filter(|s| s.time >= start).map(|s| s.tilt_deg).fold(0.0, f64::max);
    println!(
        "e_exec on {} hold instants: mean {:.1} mm, median {:.1}, P90 {:.1}; worst tilt {tilt:.1} deg; back to `stand`",
        errors.len(),
        mean * 1e3,
        errors[errors.len() / 2] * 1e3,
        errors[errors.len() * 9 / 10] * 1e3
    );
    assert!(mean < 0.05, "the paw missed the hand by {:.1} mm on average", mean * 1e3);
    assert!(tilt < 25.0, "tipped to {tilt:.1} deg");
    assert!(obs.truth.last().unwrap().position.z > 0.25, "not standing afterwards");
    assert!(graph.stop(), "{}", graph.dump());
}
