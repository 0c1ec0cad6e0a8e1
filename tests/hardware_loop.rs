//! The closed loop through DDS in lockstep (launch_configs/sim_stand.yaml): the simulated Tutu
//! boots lying, stands on command, holds, and goes limp safely when anything upstream fails.
//! Graded on the sim's ground truth, which no node of the graph reads.

use std::sync::Mutex;
use std::time::Duration;

use abot_integration::graph::{stand_scenario_lowcmds, start_standing, stream_hash, GraphRun, Observer, TICK};
use abot_msgs::abot_msgs::msg::LowCmd;
use abot_robot::RobotModel;
use abot_runtime::time::Nanos;

const CONFIG: &str = "launch_configs/sim_stand.yaml";
const SEC: Nanos = 1_000_000_000;
/// Foot sphere radius in urdf/tutu.urdf: the base stands this much higher than FK's foot centres.
const FOOT_RADIUS: f64 = 0.022;

/// Graphs run one at a time: two lockstep sims on two cores would only slow each other down.
static SERIAL: Mutex<()> = Mutex::new(());

fn nominal_height() -> f64 {
    let model = RobotModel::tutu();
    -model.foot_position(&model.nominal_pose(), 0).unwrap().z + FOOT_RADIUS
}

fn is_damping(cmd: &LowCmd) -> bool {
    cmd.mode == LowCmd::MODE_SERVO && cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd > 0.0)
}

/// Starts the lockstep graph and stands the robot up; returns when it has stood for 1 s.
fn standing() -> (GraphRun, Observer) {
    standing_on(CONFIG)
}

/// Starts `config` and stands the robot up; returns when it has stood for 1 s.
fn standing_on(config: &str) -> (GraphRun, Observer) {
    let (mut graph, obs) = start_standing(config);
    let h = nominal_height();
    let last = *obs.truth.last().unwrap();
    assert!((last.position.z - h).abs() < 0.02 && last.tilt_deg < 3.0, "not standing: {last:?}\n{}", graph.dump());
    (graph, obs)
}

/// After a fault the robot must come down without tipping and without pressing a joint past its
/// limit by more than the soft limits allow.
fn assert_came_down_safely(obs: &Observer, since: Nanos) {
    let model = RobotModel::tutu();
    let worst_tilt = obs.truth.iter().filter(|t| t.time >= since).map(|t| t.tilt_deg).fold(0.0, f64::max);
    assert!(worst_tilt < 30.0, "tipped to {worst_tilt:.1} deg");
    // MuJoCo's limits are soft: a damped collapse presses a calf a little past its stop.
    let mut worst = f64::NEG_INFINITY;
    for state in &obs.lowstates {
        for (j, m) in state.motor_state.iter().enumerate() {
            let excess = model.limits(j).position_excess(m.q);
            assert!(excess <= abot_metrics::POSITION_SLACK_RAD, "{} at {:.3} rad", model.joint_names()[j], m.q);
            worst = worst.max(excess);
        }
    }
    println!("came down safely: worst tilt {worst_tilt:.1} deg, joints at most {worst:+.3} rad past their limits");
}

#[test]
fn boots_lying_stands_within_3_s_and_holds_for_10_s() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut graph = GraphRun::start(CONFIG);
    let mut obs = Observer::new(graph.lease.domain);
    obs.wait_sim_time(500_000_000, Duration::from_secs(60));
    let lying = *obs.truth.last().unwrap();
    assert!(lying.position.z < 0.15, "boots lying, not at {:.3} m", lying.position.z);
    assert!(obs.lowcmds.iter().all(|c| c.mode == LowCmd::MODE_PASSIVE || is_damping(c)), "no stiffness before `stand`");

    let at = obs.sim_time() + 100_000_000;
    obs.command("stand", at);
    let h = nominal_height();
    let stood = obs.wait_until(Duration::from_secs(60), |o| {
        o.truth.last().is_some_and(|t| t.time <= at + 3 * SEC && (t.position.z - h).abs() < 0.02 && t.tilt_deg < 3.0)
            || o.sim_time() > at + 3 * SEC
    });
    let first_up =
        obs.truth.iter().find(|t| t.time >= at && (t.position.z - h).abs() < 0.02 && t.tilt_deg < 3.0).copied();
    assert!(stood && first_up.is_some_and(|t| t.time <= at + 3 * SEC), "not standing within 3 s\n{}", graph.dump());
    let stand_time = (first_up.unwrap().time - at) as f64 / 1e9;

    let hold_from = obs.sim_time().max(at + 3 * SEC);
    obs.wait_sim_time(hold_from + 10 * SEC, Duration::from_secs(120));
    let held: Vec<_> = obs.truth.iter().filter(|t| t.time >= hold_from).collect();
    assert!(held.len() > 100, "too few ground-truth samples: {}", held.len());
    let worst_height = held.iter().map(|t| (t.position.z - h).abs()).fold(0.0, f64::max);
    let worst_tilt = held.iter().map(|t| t.tilt_deg).fold(0.0, f64::max);
    println!(
        "stood in {stand_time:.2} s (limit 3 s); held 10 s: height error <= {:.1} mm (limit 20), tilt <= {worst_tilt:.2} deg (limit 3)",
        worst_height * 1e3
    );
    assert!(worst_height < 0.02 && worst_tilt < 3.0);
    obs.wait_until(Duration::from_secs(2), |o| o.status.is_some());
    let status = obs.status.clone().expect("bridge status");
    println!(
        "bridge: {} commands, {} rejected, {} position clamps, {} torque clamps, {} rate clamps, {} velocity trips",
        status.commands_received,
        status.commands_rejected,
        status.position_clamps,
        status.torque_clamps,
        status.rate_clamps,
        status.velocity_guard_trips
    );
    assert_eq!((status.commands_rejected, status.position_clamps, status.torque_clamps), (0, 0, 0));
    assert!(graph.stop(), "graph did not stop cleanly\n{}", graph.dump());
}

#[test]
fn killed_arbiter_leads_to_hold_then_damping_within_200_ms_not_a_fall() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    obs.poll();
    graph.kill_node("behavior_arbiter");
    let killed_at = obs.sim_time();
    assert!(obs.wait_until(Duration::from_secs(60), |o| o
        .lowcmds
        .iter()
        .any(|c| is_damping(c) && c.seq as Nanos * TICK > killed_at)));
    obs.wait_sim_time(killed_at + 2 * SEC, Duration::from_secs(60));
    // The bridge takes an arbiter command at the tick after the state it was computed from.
    let last_command =
        obs.arbiter_commands.last().map(|c| abot_runtime::time::from_ros_time(&c.input_stamp) + TICK).unwrap();
    let first_damped = obs.lowcmds.iter().find(|c| c.seq as Nanos * TICK > last_command && is_damping(c)).unwrap();
    let delay = first_damped.seq as Nanos * TICK - last_command;
    // Between the last command and damping the bridge held the last targets.
    let held = obs.lowcmds.iter().filter(|c| {
        let t = c.seq as Nanos * TICK;
        t > last_command + 50_000_000 && t < last_command + 200_000_000
    });
    assert!(held.clone().count() > 0 && held.clone().all(|c| c.motor_cmd.iter().all(|m| m.kp > 0.0)), "no hold phase");
    println!("damping {:.0} ms after the last arbiter command reached the bridge (limit 200 ms)", delay as f64 / 1e6);
    assert!(delay <= 200_000_000, "damping after {} ms", delay / 1_000_000);
    assert_came_down_safely(&obs, killed_at);
}

/// In real time the robot's states come on the robot's clock, not the bridge's: each one must
/// reach the controllers, once and in order, whatever the phase between the two (the bridge relays
/// a state as it arrives, between its ticks, and a tick relays only what it has not).
#[test]
fn in_real_time_every_robot_state_reaches_the_controllers_once_and_in_order() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing_on("launch_configs/sim.yaml");
    let mut robot = obs.subscription_keeping(abot_msgs::topics::TUTU_LOWSTATE, 5000);
    // Counted from the first state this new reader hears: its discovery is not what is measured.
    let matched = std::time::Instant::now() + Duration::from_secs(10);
    while robot.drain().is_empty() {
        assert!(std::time::Instant::now() < matched, "never heard {}", abot_msgs::topics::TUTU_LOWSTATE.name);
        std::thread::sleep(Duration::from_millis(10));
    }
    obs.poll();
    obs.lowstates.clear();
    let mut from_robot = Vec::new();
    let until = std::time::Instant::now() + Duration::from_secs(5);
    while std::time::Instant::now() < until {
        from_robot.extend(robot.drain().iter().map(|s| s.seq));
        obs.poll();
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    obs.poll();
    graph.stop();
    let relayed: Vec<u32> = obs.lowstates.iter().map(|s| s.seq).collect();
    assert!(relayed.windows(2).all(|w| w[1] > w[0]), "a state relayed twice or out of order: {relayed:?}");
    // The states this observer heard from the robot after the relay's first and before its last.
    let (first, last) = (relayed[0], *relayed.last().unwrap());
    let heard: Vec<u32> = from_robot.into_iter().filter(|&s| s > first && s < last).collect();
    let missing: Vec<u32> = heard.iter().copied().filter(|s| relayed.binary_search(s).is_err()).collect();
    println!(
        "{} robot states heard, {} relayed, {} of those heard not relayed",
        heard.len(),
        relayed.len(),
        missing.len()
    );
    // At 200 Hz a 5 s window holds 1,000; the Python sim keeps real time only roughly on 2 busy
    // cores (805–932 heard here): the relay is under test, not the sim's rate.
    assert!(heard.len() > 500, "heard only {} robot states in 5 s", heard.len());
    assert!(missing.is_empty(), "robot states never relayed: {missing:?}");
}

#[test]
fn estop_damps_within_a_tick_and_latches_until_reset() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // In real time (the demo graph), where a tick is 5 ms of wall time: in lockstep the sim runs
    // several ticks ahead of what any observer has seen, so ticks could not be counted.
    let (mut graph, mut obs) = standing_on("launch_configs/sim.yaml");
    obs.poll();
    let last_before = obs.lowcmds.last().unwrap().seq;
    obs.estop();
    assert!(obs.wait_until(Duration::from_secs(30), |o| o.lowcmds.iter().any(|c| c.seq > last_before && is_damping(c))));
    let first = obs.lowcmds.iter().find(|c| c.seq > last_before && is_damping(c)).unwrap().seq;
    println!("e-stop: damping {} tick(s) after the last command sent before it", first - last_before);
    // The count starts at the newest command this observer had seen, which can be a tick behind
    // the bridge's own, and includes the e-stop's delivery: 1–2 ticks here, 3 once in a loaded CI
    // run. More than 15 ms would be a bridge that waited.
    assert!(first - last_before <= 3, "damping only {} ticks later", first - last_before);
    let stop_time = first as Nanos * TICK;
    // `stand` is refused while latched, and the robot stays damped.
    obs.command("stand", 0);
    obs.wait_sim_time(stop_time + 2 * SEC, Duration::from_secs(60));
    let answer = obs.answer_to("stand").expect("an answer to stand");
    assert!(!answer.last_command_accepted && answer.reason.contains("e-stop"), "{answer:?}");
    assert!(obs.lowcmds.iter().filter(|c| c.seq > first).all(is_damping), "motors stiffened while latched");
    assert_came_down_safely(&obs, stop_time);
    // Reset, then the robot can stand again.
    obs.command("estop_reset", 0);
    assert!(obs
        .wait_until(Duration::from_secs(10), |o| o.answer_to("estop_reset").is_some_and(|s| s.last_command_accepted)));
    let at = obs.sim_time() + 100_000_000;
    obs.command("stand", at);
    obs.wait_sim_time(at + 3 * SEC, Duration::from_secs(60));
    let last = *obs.truth.last().unwrap();
    assert!((last.position.z - nominal_height()).abs() < 0.02, "did not stand after reset: {last:?}\n{}", graph.dump());
    graph.stop();
}

#[test]
fn after_the_arbiter_dies_a_second_writers_nan_command_is_rejected_and_the_robot_damps_safely() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    let model = RobotModel::tutu();
    let mut bad =
        motor_bridge::posture_command(model.joint_names(), &model.nominal_pose(), 40.0, 1.0, "fault_injection");
    bad.q[4] = f64::NAN;
    let mut rogue = obs.publisher(abot_msgs::topics::ARBITER_COMMAND);
    obs.poll();
    let before = obs.lowcmds.last().unwrap().seq;
    // Kill the arbiter: while it lives, the bridge follows it and refuses our writer outright.
    // Once it has been silent for the damping time, our NaN is the next command tried: refused.
    graph.kill_node("behavior_arbiter");
    let started = std::time::Instant::now();
    while obs.status.as_ref().is_none_or(|s| s.commands_rejected == 0) {
        assert!(started.elapsed() < Duration::from_secs(30), "the bridge never tried our command");
        rogue.publish(bad.clone());
        std::thread::sleep(Duration::from_millis(20));
        obs.poll();
    }
    assert!(obs.wait_until(Duration::from_secs(30), |o| o.lowcmds.iter().any(|c| c.seq > before && is_damping(c))));
    // The damping is the watchdog's (no good command), the NaN never took effect.
    let reason = obs.status.as_ref().unwrap().watchdog_reason.clone();
    assert!(reason.contains("no command for"), "{reason}");
    let nan_sent = obs.lowcmds.iter().any(|c| c.motor_cmd.iter().any(|m| !m.q.is_finite() || !m.tau_ff.is_finite()));
    assert!(!nan_sent, "a non-finite value reached the motors");
    let since = obs.sim_time();
    obs.wait_sim_time(since + 2 * SEC, Duration::from_secs(60));
    assert_came_down_safely(&obs, since);
    graph.stop();
}

#[test]
fn a_second_publisher_of_commands_or_robot_state_is_refused_and_reported_and_the_robot_stands_on() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    let model = RobotModel::tutu();
    // A second controller beside the arbiter: valid commands to fold the legs, and one NaN.
    let lie = model.pose("lying").unwrap();
    let fold = motor_bridge::posture_command(model.joint_names(), &lie, 40.0, 1.0, "second_controller");
    let mut nan = fold.clone();
    nan.q[4] = f64::NAN;
    // A second robot driver: the robot tipped 40 deg, its joints folded.
    let mut tipped = abot_msgs::abot_msgs::msg::LowState::default();
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.7, 0.0, 0.0);
    (tipped.imu_orientation.w, tipped.imu_orientation.x) = (q.w, q.i);
    for (j, name) in model.motor_order().iter().enumerate() {
        tipped.motor_state[j].q = lie[model.joint_index(name).unwrap()];
    }
    let mut rogue_state = obs.publisher(abot_msgs::topics::TUTU_LOWSTATE);
    let mut rogue_command = obs.publisher(abot_msgs::topics::ARBITER_COMMAND);
    let since = obs.sim_time();
    let started = std::time::Instant::now();
    let mut k = 0u32;
    while started.elapsed() < Duration::from_secs(3) {
        rogue_command.publish(if k == 50 { nan.clone() } else { fold.clone() });
        tipped.header.stamp = abot_runtime::time::to_ros_time(obs.sim_time() + 2_500_000);
        rogue_state.publish(tipped.clone());
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
        obs.poll();
    }
    obs.wait_sim_time(obs.sim_time() + SEC, Duration::from_secs(30));
    let status = obs.status.clone().unwrap();
    let input = |topic: &str| status.inputs.iter().find(|i| i.topic == topic).unwrap().clone();
    let (command, state) =
        (input(abot_msgs::topics::ARBITER_COMMAND.name), input(abot_msgs::topics::TUTU_LOWSTATE.name));
    println!(
        "{k} foreign commands and states: refused {} commands ({}), {} states ({})",
        command.rejected, command.last_rejection, state.rejected, state.last_rejection
    );
    assert!(command.rejected >= u64::from(k) / 2 && command.last_rejection.contains("another writer"), "{command:?}");
    assert!(state.rejected >= u64::from(k) / 2 && state.last_rejection.contains("another writer"), "{state:?}");
    let after: Vec<_> = obs.lowcmds.iter().filter(|c| c.seq as Nanos * TICK >= since).collect();
    assert!(!after.is_empty() && !after.iter().any(|c| is_damping(c)), "the bridge damped");
    let h = nominal_height();
    let worst = obs.truth.iter().filter(|t| t.time >= since).fold(0.0_f64, |w, t| w.max((t.position.z - h).abs()));
    assert!(worst < 0.02, "the robot moved {worst:.3} m off its standing height");
    assert_eq!(obs.states.last().unwrap().state, "stand", "the arbiter saw the foreign state");
    graph.stop();
}

#[test]
fn an_unknown_skill_is_rejected_with_a_reason_and_no_motion() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut graph = GraphRun::start(CONFIG);
    let mut obs = Observer::new(graph.lease.domain);
    obs.wait_sim_time(300_000_000, Duration::from_secs(60));
    obs.command("moonwalk", 0);
    assert!(obs.wait_until(Duration::from_secs(10), |o| o.answer_to("moonwalk").is_some()), "{}", graph.dump());
    let answer = obs.answer_to("moonwalk").unwrap().clone();
    assert!(!answer.last_command_accepted && answer.reason.contains("unknown skill `moonwalk`"), "{answer:?}");
    assert_eq!(answer.state, "passive");
    let z0 = obs.truth.last().unwrap().position.z;
    let t0 = obs.sim_time();
    obs.wait_sim_time(t0 + SEC, Duration::from_secs(30));
    assert!((obs.truth.last().unwrap().position.z - z0).abs() < 0.005, "the robot moved");
    assert!(obs.lowcmds.iter().all(|c| c.mode == LowCmd::MODE_PASSIVE || is_damping(c)));
    graph.stop();
}

#[test]
fn the_stand_scenario_twice_gives_identical_lowcmd_streams() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // From 0.5 s (the observer is surely subscribed by then) to 4 s: stand-up at 1.5 s included.
    let window = SEC / 2..=4 * SEC;
    let (first, _) = stand_scenario_lowcmds(window.clone(), false);
    let (second, _) = stand_scenario_lowcmds(window.clone(), false);
    let expected = ((window.end() - window.start()) / TICK + 1) as usize;
    assert_eq!(first.len(), expected, "first run: every tick answered once");
    assert_eq!(second.len(), expected, "second run: every tick answered once");
    println!(
        "LowCmd stream hash: {:016x} and {:016x} ({} ticks each)",
        stream_hash(&first),
        stream_hash(&second),
        first.len()
    );
    if let Some((a, b)) = first.iter().zip(&second).find(|(a, b)| a != b) {
        panic!("streams differ first at seq {}:\n{a:?}\n{b:?}", a.seq);
    }
    assert!(first.iter().any(|c| c.motor_cmd.iter().any(|m| m.kp > 0.0)), "the scenario stood the robot up");
}

#[test]
fn stopped_robot_state_goes_passive_after_the_debounce_and_the_robot_comes_down() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut graph = GraphRun::start("tests/fixtures/launch/sim_lowstate_dropout.yaml");
    let mut obs = Observer::new(graph.lease.domain);
    assert!(obs.wait_until(Duration::from_secs(30), |o| !o.states.is_empty() && o.sim_time() > 0), "{}", graph.dump());
    // The arbiter's reader needs a moment to discover our writer (the command topic is volatile).
    std::thread::sleep(Duration::from_millis(500));
    obs.command("stand", 0);
    obs.wait_sim_time(3_900_000_000, Duration::from_secs(30));
    let standing = *obs.truth.last().unwrap();
    assert!(
        (standing.position.z - nominal_height()).abs() < 0.03,
        "not standing before the dropout: {standing:?}\n{}",
        graph.dump()
    );
    obs.wait_sim_time(6 * SEC, Duration::from_secs(30));
    graph.stop();
    // LowCmd.seq names the robot state it answers: after the link fails it stays at the last one.
    let last_seq = obs.lowstates.last().expect("relayed states").seq;
    let after: Vec<&LowCmd> = obs.lowcmds.iter().filter(|c| c.seq == last_seq).collect();
    let servo_ticks = after.iter().take_while(|c| c.mode == LowCmd::MODE_SERVO).count();
    println!("robot state lost: {servo_ticks} more servo ticks, then passive (debounce 10 ticks)");
    assert!((8..=11).contains(&servo_ticks), "{servo_ticks} ticks before passive");
    assert!(after[servo_ticks..].iter().all(|c| c.mode == LowCmd::MODE_PASSIVE), "stays passive");
    assert_came_down_safely(&obs, 4 * SEC);
    let end = obs.truth.last().unwrap();
    println!("base height {:.3} m -> {:.3} m after going passive", standing.position.z, end.position.z);
    assert!(end.position.z < standing.position.z - 0.1, "the motors let go");
}

#[test]
fn lie_down_brings_the_robot_back_to_the_floor_gently_and_ends_passive() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = standing();
    let at = obs.sim_time() + 100_000_000;
    obs.command("lie_down", at);
    obs.wait_sim_time(at + 3 * SEC, Duration::from_secs(60));
    let answer = obs.answer_to("lie_down").expect("an answer");
    assert!(answer.last_command_accepted, "{answer:?}");
    assert!(obs.wait_until(Duration::from_secs(5), |o| o.states.last().is_some_and(|s| s.state == "passive")));
    let during: Vec<_> = obs.truth.iter().filter(|t| t.time >= at).collect();
    let worst_tilt = during.iter().map(|t| t.tilt_deg).fold(0.0, f64::max);
    let end = during.last().unwrap();
    println!("lay down: base {:.3} m at the end, worst tilt {worst_tilt:.1} deg", end.position.z);
    assert!(worst_tilt < 10.0 && end.position.z < 0.12, "tilt {worst_tilt}, height {}", end.position.z);
    assert_came_down_safely(&obs, at);
    graph.stop();
}
