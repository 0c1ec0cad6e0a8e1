//! Locomotion through DDS in lockstep (launch_configs/sim_walk.yaml): a navigation stack's view of
//! the robot. `/cmd_vel` and `/goal_pose` in, graded on the sim's ground truth, which no node of
//! the graph reads.

use std::sync::Mutex;
use std::time::Duration;

use abot_integration::graph::{start_walking, GraphRun, Observer, Truth};
use abot_msgs::abot_msgs::msg::LowCmd;
use abot_msgs::geometry_msgs::msg::TransformStamped;
use abot_msgs::tf2_msgs::msg::TFMessage;
use abot_msgs::topics;
use abot_runtime::time::to_ros_time;
use abot_runtime::time::Nanos;

const CONFIG: &str = "launch_configs/sim_walk.yaml";
const SEC: Nanos = 1_000_000_000;
const WALL: Duration = Duration::from_secs(180);

/// Graphs run one at a time: two lockstep sims on two cores would only slow each other down.
static SERIAL: Mutex<()> = Mutex::new(());

/// Starts the walking graph, stands the robot up and switches to locomotion.
fn walking() -> (GraphRun, Observer) {
    start_walking(CONFIG)
}

fn since(obs: &Observer, from: Nanos) -> Vec<Truth> {
    obs.truth.iter().filter(|t| t.time >= from).copied().collect()
}

use abot_metrics::{mean, worst_tilt};

/// Drives `(vx, vy, wz)` for 10 s and grades the last 8 s (the first 2 s are acceleration).
fn grade_velocity(vx: f64, vy: f64, wz: f64) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(vx, vy, wz, start + 10 * SEC, WALL);
    let window = since(&obs, start + 2 * SEC);
    let measured_vx = mean(window.iter().map(|t| t.velocity_body.x));
    let measured_vy = mean(window.iter().map(|t| t.velocity_body.y));
    let measured_wz = mean(window.iter().map(|t| t.yaw_rate));
    // The estimator's error against ground truth, matched by stamp.
    let truth_at = |stamp: Nanos| window.iter().find(|t| t.time == stamp);
    let errors: Vec<f64> = obs
        .odometry
        .iter()
        .filter_map(|o| {
            let t = truth_at(abot_runtime::time::from_ros_time(&o.header.stamp))?;
            let v = &o.twist.twist.linear;
            Some(((v.x - t.velocity_body.x).powi(2) + (v.y - t.velocity_body.y).powi(2)).sqrt())
        })
        .collect();
    let tilt = worst_tilt(&window);
    println!(
        "commanded ({vx:.2}, {vy:.2}, {wz:.2}) -> achieved ({measured_vx:.3}, {measured_vy:.3}, {measured_wz:.3}) \
         [m/s, m/s, rad/s] over 8 s; worst tilt {tilt:.1} deg; estimator |v| error mean {:.3} m/s over {} samples",
        mean(errors.iter().copied()),
        errors.len()
    );
    let status = obs.locomotion.clone().expect("locomotion status");
    println!("runner: {status:?}");
    print_transitions(&obs);
    assert!(!errors.is_empty(), "no /odom matched to ground truth");
    assert!((measured_vx - vx).abs() < 0.05, "forward speed {measured_vx:.3} for {vx}");
    assert!((measured_vy - vy).abs() < 0.05, "lateral speed {measured_vy:.3} for {vy}");
    assert!((measured_wz - wz).abs() < 0.05, "yaw rate {measured_wz:.3} for {wz}");
    assert!(tilt < 15.0, "tilted {tilt:.1} deg");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn walks_forward_at_the_commanded_half_metre_per_second() {
    grade_velocity(0.5, 0.0, 0.0);
}

#[test]
fn walks_sideways_at_the_commanded_speed() {
    grade_velocity(0.0, 0.2, 0.0);
}

#[test]
fn turns_at_the_commanded_yaw_rate() {
    grade_velocity(0.0, 0.0, 0.5);
}

/// The arbiter's state changes, for the log.
fn print_transitions(obs: &Observer) {
    let mut last = String::new();
    for s in &obs.states {
        let line = format!("{} ({})", s.state, s.reason);
        if line != last {
            println!("  t={:.2} {line}", abot_runtime::time::from_ros_time(&s.header.stamp) as f64 / 1e9);
            last = line;
        }
    }
}

fn is_damping(cmd: &LowCmd) -> bool {
    cmd.mode == LowCmd::MODE_SERVO && cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd > 0.0)
}

fn planar_speed(t: &Truth) -> f64 {
    t.velocity_body.xy().norm()
}

#[test]
fn a_zero_command_brings_the_robot_to_a_standstill() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(0.5, 0.0, 0.0, start + 3 * SEC, WALL);
    let stop = obs.sim_time();
    obs.drive(0.0, 0.0, 0.0, stop + 3 * SEC, WALL);
    let last = since(&obs, stop + 2 * SEC);
    let drift = (last.last().unwrap().position - last[0].position).xy().norm();
    let speed = mean(last.iter().map(planar_speed));
    let status = obs.locomotion.clone().expect("locomotion status");
    println!(
        "after 3 s of zero command: mean speed {speed:.3} m/s, moved {:.1} mm in the last second, gait `{}`",
        drift * 1e3,
        status.gait
    );
    assert!(speed < 0.05 && drift < 0.02, "still moving: {speed:.3} m/s, {drift:.3} m");
    assert_eq!(status.gait, "standing", "still stepping");
    assert!(worst_tilt(&since(&obs, start)) < 15.0);
    assert!(graph.stop(), "{}", graph.dump());
}

/// The planner's commands `abot soak` (seed 2) sent when the robot tipped over: a lateral and
/// a yaw reversal at once, from (-0.18, -0.41, 0.31) to (-0.39, 0.10, -0.76), both inside the
/// envelope. It tipped the robot in 7 of 8 lockstep runs while the gait's velocity feedback could
/// carry the executed command outside the envelope and the planar deceleration was 2 m/s²; it is
/// run twice here (the gait phase at the switch varies from run to run).
#[test]
fn a_lateral_and_yaw_reversal_inside_the_envelope_keeps_the_robot_upright() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    let commands = [
        (0.3, 0.0, 0.0, 1.0),
        (-0.04, 0.18, 0.02, 1.4),
        (0.0, 0.0, 0.0, 2.6),
        (-0.18, -0.41, 0.31, 2.9),
        (-0.39, 0.10, -0.76, 1.8),
        (0.0, 0.0, 0.0, 2.0),
    ];
    for _ in 0..2 {
        for (vx, vy, wz, seconds) in commands {
            let until = obs.sim_time() + (seconds * 1e9) as Nanos;
            obs.drive(vx, vy, wz, until, WALL);
        }
    }
    let tilt = worst_tilt(&since(&obs, start));
    println!("worst tilt {tilt:.1} deg");
    print_transitions(&obs);
    assert!(tilt < 30.0, "tipped to {tilt:.1} deg\n{}", graph.dump());
    assert_eq!(obs.states.last().map(|s| s.state.as_str()), Some("locomotion"), "{}", graph.dump());
    assert!(graph.stop(), "{}", graph.dump());
}

/// `stand` mid-stride, then `walk`: the runner's trot settled at its first touchdown with the other
/// pair wherever its stance had carried it, and kept that footprint; the next walk blended the
/// standing robot into it (up to 0.5 rad from the stand, tipped over twice in `abot soak`). The
/// runner taking over from `stand` starts from the stand's footprint.
#[test]
fn a_walk_after_a_stand_mid_stride_starts_from_the_stand_footprint() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    let model = abot_robot::RobotModel::tutu();
    let nominal = model.nominal_pose();
    let mut worst_blend: f64 = 0.0;
    for (vx, vy, wz) in [(0.5, 0.3, 0.7), (-0.4, -0.3, 0.5), (0.6, -0.3, -0.6)] {
        obs.drive(vx, vy, wz, obs.sim_time() + 2 * SEC, WALL);
        obs.command("stand", 0);
        obs.wait_sim_time(obs.sim_time() + 2 * SEC, WALL);
        let from = obs.arbiter_commands.len();
        obs.command("walk", 0);
        obs.drive(0.3, 0.0, 0.2, obs.sim_time() + 2 * SEC, WALL);
        // The blend into the runner (0.5 s: 25 ticks), before it executes the command.
        let blend = obs.arbiter_commands[from..].iter().skip_while(|c| c.source == "stand").take(25);
        for c in blend {
            for (name, q) in c.joint_names.iter().zip(&c.q) {
                let j = model.joint_index(name).expect("a joint of the model");
                worst_blend = worst_blend.max((q - nominal[j]).abs());
            }
        }
    }
    let tilt = worst_tilt(&since(&obs, start));
    println!("blend into the runner: at most {worst_blend:.3} rad from the stand pose; worst tilt {tilt:.1} deg");
    print_transitions(&obs);
    assert!(worst_blend < 0.1, "the blend into the runner went {worst_blend:.3} rad from the stand pose");
    assert!(tilt < 15.0, "tilted {tilt:.1} deg\n{}", graph.dump());
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn when_cmd_vel_goes_quiet_the_robot_stops_within_1_s() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(0.5, 0.0, 0.0, start + 3 * SEC, WALL);
    // The newest /cmd_vel the runner got: drive() publishes every 50 ms of sim time.
    let silent_from = obs.sim_time();
    obs.wait_sim_time(silent_from + 3 * SEC, WALL);
    let after = since(&obs, silent_from);
    // Stopped: from then on the base stays within 5 cm of where it is (stepping in place sways).
    let stopped_at = after
        .iter()
        .enumerate()
        .find(|(k, t)| after[*k..].iter().all(|u| (u.position - t.position).xy().norm() < 0.05))
        .map(|(_, t)| t.time)
        .expect("never stopped");
    let took = (stopped_at - silent_from) as f64 / 1e9;
    if std::env::var("ABOT_DEBUG").is_ok() {
        for t in after.iter().step_by(10) {
            println!(
                "  {:.2} v=({:.3}, {:.3})",
                (t.time - silent_from) as f64 / 1e9,
                t.velocity_body.x,
                t.velocity_body.y
            );
        }
    }
    let coasted = (after.last().unwrap().position - after[0].position).xy().norm();
    println!(
        "last /cmd_vel at {:.2} s; at rest (within 5 cm from then on) {took:.2} s later (limit 1 s); coasted {coasted:.2} m",
        silent_from as f64 / 1e9
    );
    assert!(took <= 1.0, "took {took:.2} s to stop");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn nan_and_absurd_cmd_vel_are_rejected_and_counted_and_the_robot_stays_safe() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(0.3, 0.0, 0.0, start + SEC, WALL);
    for _ in 0..3 {
        obs.cmd_vel(f64::NAN, 0.0, 0.0);
        obs.cmd_vel(0.0, 0.0, 1e9);
        obs.cmd_vel(1e9, f64::INFINITY, 0.0);
    }
    obs.drive(0.3, 0.0, 0.0, obs.sim_time() + 2 * SEC, WALL);
    assert!(obs.wait_until(Duration::from_secs(5), |o| o.locomotion.as_ref().is_some_and(|s| s.cmd_vel_rejected >= 9)));
    let status = obs.locomotion.clone().unwrap();
    let window = since(&obs, start);
    let tilt = worst_tilt(&window);
    let fastest = window.iter().map(planar_speed).fold(0.0, f64::max);
    println!(
        "runner: {} /cmd_vel received, {} rejected (\"{}\"); worst tilt {tilt:.1} deg, top speed {fastest:.2} m/s",
        status.cmd_vel_received, status.cmd_vel_rejected, status.last_rejection
    );
    assert_eq!(status.cmd_vel_rejected, 9);
    assert!(tilt < 15.0 && fastest < 0.8, "unsafe after bad commands");
    let finite = obs.lowcmds.iter().all(|c| c.motor_cmd.iter().all(|m| m.q.is_finite() && m.dq.is_finite()));
    assert!(finite, "a non-finite value reached the motors");
    assert_eq!(obs.states.last().unwrap().state, "locomotion", "kept walking on the last good command");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn twenty_stand_walk_switches_without_a_fall_and_without_jumps() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    let first = obs.arbiter_commands.len();
    let mut switches = 1; // walking() switched once already
    while switches < 20 {
        obs.drive(0.3, 0.0, 0.0, obs.sim_time() + SEC, WALL);
        obs.command("stand", 0);
        obs.drive(0.0, 0.0, 0.0, obs.sim_time() + SEC, WALL);
        obs.command("walk", 0);
        switches += 2;
    }
    obs.drive(0.3, 0.0, 0.0, obs.sim_time() + SEC, WALL);
    obs.poll();
    let commands = &obs.arbiter_commands[first..];
    let mut worst = (0.0, String::new(), 0, 0);
    for (k, pair) in commands.windows(2).enumerate() {
        for (j, (a, b)) in pair[0].q.iter().zip(&pair[1].q).enumerate() {
            if (b - a).abs() > worst.0 {
                let at = format!("{} ({} -> {})", pair[1].joint_names[j], pair[0].source, pair[1].source);
                worst = ((b - a).abs(), at, k, j);
            }
        }
    }
    if std::env::var("ABOT_DEBUG").is_ok() {
        for c in &commands[worst.2.saturating_sub(8)..(worst.2 + 8).min(commands.len())] {
            let t = abot_runtime::time::from_ros_time(&c.header.stamp) as f64 / 1e9;
            println!("  {t:.2} {} q={:.3} kp={:.1}", c.source, c.q[worst.3], c.kp[worst.3]);
        }
    }
    // Jumps at the switches themselves: the tick where the source changes.
    let mut at_switch: f64 = 0.0;
    for pair in commands.windows(2).filter(|p| p[0].source != p[1].source) {
        for (a, b) in pair[0].q.iter().zip(&pair[1].q) {
            at_switch = at_switch.max((b - a).abs());
        }
    }
    let walks = obs.states.windows(2).filter(|w| w[0].state != "locomotion" && w[1].state == "locomotion").count();
    let tilt = worst_tilt(&since(&obs, start));
    println!(
        "{switches} switches ({walks} into locomotion seen); largest per-tick target jump at a switch {at_switch:.3} rad; \
         anywhere {:.3} rad at {} (a swing); worst tilt {tilt:.1} deg",
        worst.0, worst.1
    );
    print_transitions(&obs);
    assert!(walks >= 10, "the arbiter did not switch into locomotion 10 times");
    assert!(tilt < 15.0, "tilted {tilt:.1} deg");
    assert!(at_switch < 0.3, "a target jumped {at_switch:.3} rad in one tick at a switch");
    assert!(worst.0 < 0.35, "a target jumped {:.3} rad in one tick", worst.0);
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn estop_while_walking_damps_and_the_robot_comes_down_without_tipping() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(0.5, 0.0, 0.0, start + 2 * SEC, WALL);
    let stopped_at = obs.sim_time();
    obs.estop();
    assert!(
        obs.wait_until(WALL, |o| o.lowcmds.iter().rev().take(5).filter(|c| is_damping(c)).count() == 5),
        "no damping after /estop\n{}",
        graph.dump()
    );
    obs.wait_sim_time(obs.sim_time() + 2 * SEC, WALL);
    let after = since(&obs, stopped_at);
    let tilt = worst_tilt(&after);
    let height = after.last().unwrap().position.z;
    println!("e-stop while walking at 0.5 m/s: damping, down to {height:.3} m, worst tilt {tilt:.1} deg");
    assert!(tilt < 30.0, "tipped to {tilt:.1} deg");
    assert!(obs.states.last().unwrap().estop_latched);
    assert!(graph.stop(), "{}", graph.dump());
}

/// A nav stack's `map` → `odom` (x, y, yaw) on `/tf`, as its localization publishes it.
fn map_to_odom(at: Nanos, (x, y, yaw): (f64, f64, f64)) -> TFMessage {
    let mut t = TransformStamped::default();
    (t.header.frame_id, t.header.stamp, t.child_frame_id) = ("map".into(), to_ros_time(at), "odom".into());
    (t.transform.translation.x, t.transform.translation.y) = (x, y);
    let (s, c) = (yaw / 2.0).sin_cos();
    (t.transform.rotation.w, t.transform.rotation.z) = (c, s);
    TFMessage { transforms: vec![t] }
}

#[test]
fn a_goal_two_metres_ahead_given_in_a_map_frame_on_tf_is_reached_within_15_cm() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    // From standing: the goal itself switches to locomotion (by the graph's `walk` skill).
    obs.command("stand", 0);
    obs.wait_sim_time(obs.sim_time() + SEC, WALL);
    assert!(obs.wait_until(WALL, |o| !o.odometry.is_empty()));
    let origin = *obs.truth.last().unwrap();
    // The goal 2 m ahead of the robot, given in a `map` where odom sits at (3, -1), turned 0.7 rad:
    // the test is the localization that publishes map → odom on /tf (a few times, 10 Hz).
    let map = (3.0, -1.0, 0.7);
    let here = &obs.odometry.last().unwrap().pose.pose;
    let o = &here.orientation;
    let heading =
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z)).euler_angles().2;
    let ahead = nalgebra::Vector2::new(here.position.x + 2.0 * heading.cos(), here.position.y + 2.0 * heading.sin());
    let in_map = nalgebra::Rotation2::new(map.2) * ahead + nalgebra::Vector2::new(map.0, map.1);
    let mut tf = obs.publisher(topics::TF);
    for _ in 0..3 {
        tf.publish(map_to_odom(obs.sim_time(), map));
        obs.wait_until(Duration::from_millis(100), |_| false);
    }
    obs.goal("map", in_map.x, in_map.y);
    let reached = obs.wait_until(WALL, |o| {
        o.states.last().is_some_and(|s| s.reason == "goal reached") || o.sim_time() > origin.time + 20 * SEC
    });
    obs.wait_sim_time(obs.sim_time() + SEC, WALL);
    let end = *obs.truth.last().unwrap();
    let (s, c) = origin.yaw.sin_cos();
    let goal = origin.position.xy() + nalgebra::Vector2::new(2.0 * c, 2.0 * s);
    let miss = (end.position.xy() - goal).norm();
    let took = obs
        .states
        .iter()
        .find(|s| s.reason == "goal reached")
        .map(|s| (abot_runtime::time::from_ros_time(&s.header.stamp) - origin.time) as f64 / 1e9);
    let odom_travel = {
        let first = obs.odometry.iter().find(|o| abot_runtime::time::from_ros_time(&o.header.stamp) >= origin.time);
        let (a, b) = (&first.unwrap().pose.pose.position, &obs.odometry.last().unwrap().pose.pose.position);
        ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt()
    };
    let true_travel = (end.position - origin.position).xy().norm();
    println!(
        "goal 2 m ahead, given in map: ended {miss:.3} m from it (limit 0.15), reached in {took:?} s; travelled {true_travel:.3} m, \
         odometry says {odom_travel:.3} m"
    );
    print_transitions(&obs);
    assert!(reached && took.is_some(), "goal never reported reached");
    assert!(miss < 0.15, "missed the goal by {miss:.3} m");
    assert!(graph.stop(), "{}", graph.dump());
}

/// Tuning aid, not a check: `ABOT_DRIVE="vx vy wz seconds" cargo test --release -p abot-integration
/// --test locomotion trace -- --ignored --nocapture` prints the ground-truth trajectory.
#[test]
#[ignore]
fn trace() {
    let drive = std::env::var("ABOT_DRIVE").unwrap_or("0.3 0 0 4".into());
    let v: Vec<f64> = drive.split_whitespace().map(|x| x.parse().unwrap()).collect();
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(v[0], v[1], v[2], start + (v[3] * 1e9) as Nanos, WALL);
    for t in since(&obs, start).iter().step_by(10) {
        println!(
            "t={:.2} pos=({:.3},{:.3},{:.3}) tilt={:.1} yaw={:.2} v=({:.2},{:.2}) wz={:.2}",
            t.time as f64 / 1e9,
            t.position.x,
            t.position.y,
            t.position.z,
            t.tilt_deg,
            t.yaw,
            t.velocity_body.x,
            t.velocity_body.y,
            t.yaw_rate
        );
    }
    print_transitions(&obs);
    graph.stop();
}

#[test]
fn a_runner_killed_while_walking_is_stepped_to_a_stop_and_left_standing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(0.5, 0.0, 0.0, start + 2 * SEC, WALL);
    graph.kill_node("perceptive_locomotion");
    let killed_at = obs.sim_time();
    let stood = |o: &Observer| o.state_since(killed_at, "stand").is_some();
    assert!(obs.wait_until(WALL, stood), "not back to standing after the runner died\n{}", graph.dump());
    let brake = obs.state_since(killed_at, "brake").expect("no brake before the stand").clone();
    let stand = obs.state_since(killed_at, "stand").unwrap().clone();
    obs.wait_sim_time(obs.sim_time() + 2 * SEC, WALL);
    let after = since(&obs, killed_at);
    let (tilt, last) = (worst_tilt(&after), *after.last().unwrap());
    let at = |s: &abot_msgs::abot_msgs::msg::BehaviorState| {
        (abot_runtime::time::from_ros_time(&s.header.stamp) - killed_at) as f64 / 1e9
    };
    let (noticed, stopped) = (at(&brake), at(&stand));
    print_transitions(&obs);
    println!(
        "runner killed while walking at 0.5 m/s: braking {noticed:.2} s later ({}), standing at {stopped:.2} s ({}), base at {:.3} m, worst tilt {tilt:.1} deg",
        brake.reason, stand.reason, last.position.z
    );
    let later: Vec<&str> = obs
        .states
        .iter()
        .filter(|s| abot_runtime::time::from_ros_time(&s.header.stamp) >= killed_at)
        .map(|s| s.state.as_str())
        .collect();
    assert!(!later.iter().any(|s| ["recovery", "recovery_fold", "passive"].contains(s)), "went down: {later:?}");
    assert!(brake.reason.contains("stale") && brake.reason.contains("upright"), "{}", brake.reason);
    assert!(stand.reason.contains("stepped to a stop"), "{}", stand.reason);
    assert!(noticed < 0.5, "took {noticed:.2} s to notice");
    assert!(tilt < 20.0 && last.tilt_deg < 5.0 && last.position.z > 0.30, "not standing: {last:?}");
    assert!(last.velocity_body.xy().norm() < 0.05, "still moving: {last:?}");
    graph.stop(); // the launcher reports the killed node: not a clean exit, by design
}

/// The shipped learned student (policies/locomotion_student, trained by policies/train) drives the
/// walking graph through the `onnx` backend, chosen at launch with `--set`: it loads under its
/// contract, stands in after the arbiter's `walk`, walks at the commanded speed, and switches
/// between standing and walking 21 times (issue 12's bar) on `stand` and `walk` without a fall.
#[test]
fn the_learned_locomotion_student_walks_the_graph_and_stops_and_starts_on_command() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let args = [
        "--set",
        "perceptive_locomotion.backend=onnx",
        "--set",
        "perceptive_locomotion.policy=policies/locomotion_student/policy.onnx",
        // The bridge it was trained behind (policies/train/student.py, BRIDGE).
        "--set",
        "motor_bridge.target_rate_factor=1.2",
    ];
    let graph = GraphRun::start_with(&abot_integration::graph::abot_binary(), CONFIG, &args);
    let obs = Observer::new(graph.lease.domain);
    let (graph, obs) = abot_integration::graph::stand_up(graph, obs);
    let (mut graph, mut obs) = abot_integration::graph::walk_on(graph, obs);
    let status = obs.locomotion.clone().expect("locomotion status");
    assert_eq!(status.backend, "onnx", "{status:?}");
    let start = obs.sim_time();
    obs.drive(0.5, 0.0, 0.0, start + 8 * SEC, WALL);
    let window = since(&obs, start + 3 * SEC);
    let vx = mean(window.iter().map(|t| t.velocity_body.x));
    let vy = mean(window.iter().map(|t| t.velocity_body.y));
    for _ in 0..10 {
        obs.command("stand", 0);
        obs.drive(0.0, 0.0, 0.0, obs.sim_time() + 3 * SEC / 2, WALL);
        obs.command("walk", 0);
        obs.drive(0.3, 0.0, 0.0, obs.sim_time() + 2 * SEC, WALL);
    }
    let tilt = worst_tilt(&since(&obs, start));
    let entered = |to: &str| obs.states.windows(2).filter(|w| w[0].state != to && w[1].state == to).count();
    let (walks, stands) = (entered("locomotion"), entered("stand"));
    println!(
        "learned student: 0.5 m/s commanded, ({vx:.3}, {vy:.3}) m/s achieved over 5 s; worst tilt {tilt:.1} deg; \
         {walks} walks, {stands} stands"
    );
    print_transitions(&obs);
    assert!(!since(&obs, start).iter().any(abot_metrics::is_fall), "the student fell");
    // The first stand (from lying) and walk, then ten stops and ten walks: 21 switches after the stand-up.
    assert!(walks >= 11 && stands >= 11, "{walks} walks and {stands} stands: not 21 switches");
    assert!(
        (vx - 0.5).abs() < LEARNED_SPEED_TOLERANCE && vy.abs() < LEARNED_SPEED_TOLERANCE,
        "walked ({vx:.3}, {vy:.3})"
    );
    assert!(tilt < 20.0, "tilted {tilt:.1} deg");
    assert!(graph.stop(), "{}", graph.dump());
}

/// How far the student's mean speed may lie from the command here (m/s): its velocity error on
/// Table 5 is printed by `abot eval locomotion --backend onnx` (README, Learned policies).
const LEARNED_SPEED_TOLERANCE: f64 = 0.15;

#[test]
fn abot_eval_locomotion_quick_prints_ours_beside_the_report() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = std::env::temp_dir().join(format!("abot-eval-test-{}", std::process::id()));
    let result = std::process::Command::new(abot_integration::root().join("target/release/abot"))
        .args(["eval", "locomotion", "--quick", "--out"])
        .arg(&out)
        .current_dir(abot_integration::root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    println!("{stdout}");
    assert!(result.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&result.stderr));
    for line in [
        "velocity error (m/s)",
        "fall rate (%)",
        "recovery time (s)",
        "Pure lateral",
        "Pure backward",
        "Command envelope",
        "forward-left + turn left (edge)",
        "Random command sequences",
        "0 falls, 0 recoveries",
    ] {
        assert!(stdout.contains(line), "no `{line}` in the report");
    }
    assert!(stdout.contains("0.14") && stdout.contains("0.82"), "the report's figures are printed beside ours");
    assert!(
        out.join("velocity.csv").exists() && out.join("velocity.png").exists() && out.join("envelope.csv").exists()
    );
    // The fault response: shoves that tip the walking robot past the tilt guard. The quick run's
    // two seeds both trip it, and with the shipped graph (`fall`) both end right side up (over 16
    // seeds, 1 of 14 trips ended on its back: README); damping alone is printed beside it.
    assert!(stdout.contains("Fault response"), "no fault-response table");
    let faults = std::fs::read_to_string(out.join("faults.csv")).unwrap();
    let tripped: Vec<&str> = faults.lines().filter(|l| l.starts_with("fall,") && l.contains(",true,")).collect();
    assert!(!tripped.is_empty(), "no shove tripped the guard\n{faults}");
    for row in tripped {
        assert!(row.contains("right side up") && row.contains("fall > recovery"), "{row}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// `play` right after a stand from a fast walk, the robot still rocking, tipped it to 36° in
/// `abot soak`: the arbiter enters `tracking` only once the robot has been still for 0.25 s
/// (`enter_still` in launch_configs/behavior_graph.yaml). This graph has no tracker, so a `play`
/// the stillness guard lets through is refused next for the runner's missing output.
#[test]
fn play_waits_until_the_robot_has_stopped_rocking_after_a_stand_from_a_fast_walk() {
    use abot_msgs::abot_msgs::msg::LowState;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let t0 = obs.sim_time();
    obs.drive(0.8, 0.0, 0.0, t0 + 4 * SEC, WALL);
    obs.command("stand", 0);
    // `stand` from a walk steps to a stop first (`brake`); `play` comes as the robot stands.
    assert!(obs.wait_until(WALL, |o| o.states.last().is_some_and(|s| s.state == "stand")), "{}", graph.dump());
    let stand_at = obs.sim_time();
    obs.play("wave_front_left");
    obs.wait_sim_time(stand_at + 2 * SEC + SEC / 2, WALL);
    obs.play("wave_front_left");
    obs.wait_sim_time(stand_at + 4 * SEC, WALL);
    let time = |s: &LowState| abot_runtime::time::from_ros_time(&s.header.stamp);
    let rate = |s: &LowState| {
        let g = &s.imu_angular_velocity;
        (g.x * g.x + g.y * g.y + g.z * g.z).sqrt()
    };
    let fastest = |s: &LowState| s.motor_state.iter().map(|m| m.dq.abs()).fold(0.0, f64::max);
    for k in 0..8 {
        let (a, b) = (stand_at + k * SEC / 2, stand_at + (k + 1) * SEC / 2);
        let w: Vec<&LowState> = obs.lowstates.iter().filter(|s| (a..b).contains(&time(s))).collect();
        println!(
            "{:.1}-{:.1} s after `stand`: IMU rate up to {:.2} rad/s, fastest joint {:.2} rad/s",
            k as f64 / 2.0,
            (k + 1) as f64 / 2.0,
            w.iter().map(|s| rate(s)).fold(0.0, f64::max),
            w.iter().map(|s| fastest(s)).fold(0.0, f64::max)
        );
    }
    // The newest answer in the window: the arbiter's state repeats the last answer's reason until
    // the next, so the first states of the late window may still carry the early one.
    let answer_at = |from: Nanos, to: Nanos| {
        obs.states
            .iter()
            .rev()
            .find(|s| {
                (from..to).contains(&abot_runtime::time::from_ros_time(&s.header.stamp))
                    && s.reason.contains("`tracking`")
            })
            .map(|s| s.reason.clone())
    };
    let early = answer_at(stand_at, stand_at + 2 * SEC).unwrap_or_default();
    assert!(early.contains("needs the robot still"), "the early `play`: {early:?}\n{}", graph.dump());
    let late = answer_at(stand_at + 2 * SEC + SEC / 2, stand_at + 4 * SEC).unwrap_or_default();
    println!("the `play` as the robot stands: {early}\nthe `play` 2.5 s after: {late}");
    assert!(late.contains("no fresh output") && !late.contains("still"), "the late `play`: {late:?}\n{}", graph.dump());
    assert!(obs.states.iter().all(|s| s.state != "tracking"));
    assert!(graph.stop(), "{}", graph.dump());
}

/// Tuning aid, not a check: `ABOT_STALE_SWEEP="vx vy wz"` walks from a stand at that velocity and
/// stops the runner (SIGSTOP) 0.3..1.5 s in (`ABOT_STALE_DELAYS`: other times), printing the worst tilt of the stand that follows.
/// `ABOT_STOP_S` is the stop's length (0.5 s), `ABOT_DRIVE_AFTER_S` how long `/cmd_vel` goes on
/// after it (1 s), `ABOT_STALE_GRAPH` the graph (this file's lockstep one; `launch_configs/sim.yaml`
/// for the real-time demo, where a stop goes stale as on the robot instead of slowing sim time
/// down). Prints the arbiter's states after the stop with their times and tilts; a robot that fell
/// is righted through `/sim/right` and the sweep goes on.
#[test]
#[ignore]
fn stale_sweep() {
    let drive = std::env::var("ABOT_STALE_SWEEP").unwrap_or("0.4 0 0.2".into());
    let v: Vec<f64> = drive.split_whitespace().map(|x| x.parse().unwrap()).collect();
    let config = std::env::var("ABOT_STALE_GRAPH").unwrap_or(CONFIG.into());
    let realtime = config != CONFIG;
    let (mut graph, mut obs) = abot_integration::graph::start_standing(&config);
    let stop_s: f64 = std::env::var("ABOT_STOP_S").map_or(0.5, |s| s.parse().unwrap());
    let drive_after_s: f64 = std::env::var("ABOT_DRIVE_AFTER_S").map_or(1.0, |s| s.parse().unwrap());
    let mut right = obs.publisher(abot_msgs::topics::SIM_RIGHT);
    // `ABOT_STALE_DELAYS`: the stops' times into the walk, s (default 0.3, 0.4, …, 1.5).
    let delays: Vec<f64> = std::env::var("ABOT_STALE_DELAYS").map_or_else(
        |_| (0..13).map(|step| 0.3 + 0.1 * step as f64).collect(),
        |d| d.split_whitespace().map(|x| x.parse().unwrap()).collect(),
    );
    for delay in delays {
        let fresh = |o: &Observer| {
            o.locomotion
                .as_ref()
                .is_some_and(|s| abot_runtime::time::from_ros_time(&s.header.stamp) > o.sim_time() - SEC / 2)
        };
        assert!(obs.wait_until(Duration::from_secs(90), fresh), "{}", graph.dump());
        obs.command("walk", 0);
        assert!(
            obs.wait_until(WALL, |o| o.state() == "locomotion"),
            "{:?}",
            obs.states.last().map(|s| (&s.state, &s.reason))
        );
        let start = obs.sim_time();
        obs.drive(v[0], v[1], v[2], start + (delay * 1e9) as Nanos, WALL);
        graph.signal_node("perceptive_locomotion", libc::SIGSTOP);
        let (stopped, seen, wall_at_stop) = (obs.sim_time(), obs.states.len(), std::time::SystemTime::now());
        let wall = std::time::Instant::now();
        while wall.elapsed().as_secs_f64() < stop_s {
            obs.drive(v[0], v[1], v[2], obs.sim_time() + SEC / 20, WALL);
        }
        graph.signal_node("perceptive_locomotion", libc::SIGCONT);
        obs.drive(v[0], v[1], v[2], obs.sim_time() + (drive_after_s * 1e9) as Nanos, WALL);
        obs.wait_sim_time(obs.sim_time() + 3 * SEC, WALL);
        let after = since(&obs, stopped);
        let worst = after.iter().max_by(|a, b| a.tilt_deg.total_cmp(&b.tilt_deg)).unwrap();
        // States are stamped on the graph's clock: sim time in lockstep, wall time in real time
        // (where sim time keeps to the wall).
        let wall_ns = |t: std::time::SystemTime| t.duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as Nanos;
        let offset = if realtime { wall_ns(wall_at_stop) - stopped } else { 0 };
        let mut path: Vec<String> = Vec::new();
        for s in &obs.states[seen..] {
            if path.last().is_none_or(|p| p.split(' ').next() != Some(s.state.as_str())) {
                let t = abot_runtime::time::from_ros_time(&s.header.stamp) - offset;
                let tilt = obs.truth.iter().find(|g| g.time >= t).map_or(f64::NAN, |g| g.tilt_deg);
                path.push(format!("{} {:+.2} s {tilt:.0} deg", s.state, (t - stopped) as f64 / 1e9));
            }
        }
        println!(
            "stop {delay:.1} s in: worst tilt {:.1} deg {:.2} s after the stop, states {path:?}",
            worst.tilt_deg,
            (worst.time - stopped) as f64 / 1e9
        );
        if std::env::var("ABOT_STALE_TRACE").is_ok() {
            // Every 50 ms of sim time after the stop: roll and pitch (deg), forward speed (m/s).
            let mut next = stopped;
            let mut trace = Vec::new();
            for g in obs.truth.iter().filter(|g| g.time >= stopped && g.time < stopped + 2 * SEC) {
                if g.time >= next {
                    let (roll, pitch, _) = g.orientation.euler_angles();
                    trace.push(format!("{:.0}/{:.0}/{:.2}", roll.to_degrees(), pitch.to_degrees(), g.velocity_body.x));
                    next += SEC / 20;
                }
            }
            println!("  roll/pitch/vx every 50 ms: {}", trace.join(" "));
        }
        if obs.truth.last().unwrap().tilt_deg > 35.0 {
            // Fallen: righted where it lies, as a person would (`abot soak` does the same).
            right.publish(abot_msgs::std_msgs::msg::String { data: "stale_sweep".into() });
            assert!(obs.wait_until(WALL, |o| o.truth.last().unwrap().tilt_deg < 10.0), "not righted");
        }
        abot_integration::graph::stand_again(&mut graph, &mut obs, WALL);
    }
    graph.stop();
}
