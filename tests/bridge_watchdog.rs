//! The motor bridge on the wall clock with the test playing the robot: single lost robot states are
//! ridden out, a stopped `/tutu/lowstate` turns the motors passive after the debounce.

use abot_msgs::topics;
use std::time::{Duration, Instant};

use abot_integration::graph::GraphRun;
use abot_integration::loopback_context;
use abot_msgs::abot_msgs::msg::{JointTargets, LowCmd, LowState};
use abot_robot::RobotModel;
use abot_runtime::dds::create_node;
use abot_runtime::time::{monotonic_ns, to_ros_time};
use abot_runtime::{qos, Publisher, Subscription};
use ros2_client::qos::History;

#[test]
fn stopped_robot_state_turns_the_motors_passive_after_the_debounce() {
    let mut graph = GraphRun::start("tests/fixtures/launch/bridge_only.yaml");
    let context = loopback_context(graph.lease.domain);
    let mut node = create_node(&context, "/", "fake_robot").unwrap();
    let mut lowstate = Publisher::<LowState>::new(&mut node, topics::TUTU_LOWSTATE.name, qos::ros_default()).unwrap();
    let mut command = Publisher::<JointTargets>::new(&mut node, topics::ARBITER_COMMAND.name, qos::command()).unwrap();
    let record = qos::ros_default().history(History::KeepLast { depth: 5000 });
    let mut lowcmd = Subscription::<LowCmd>::new(&mut node, topics::TUTU_LOWCMD.name, record).unwrap();

    let model = RobotModel::tutu();
    let stand = motor_bridge::posture_command(model.joint_names(), &model.nominal_pose(), 40.0, 1.0, "test");
    // The robot: state at 200 Hz, dropping every third one (single misses must be ridden out),
    // with a standing command at 50 Hz; for 3 s, then the robot goes silent.
    let mut received: Vec<(i64, LowCmd)> = Vec::new();
    let start = Instant::now();
    let mut seq = 0u32;
    let mut next = monotonic_ns();
    let mut last_state_sent = 0;
    while start.elapsed() < Duration::from_secs(3) {
        abot_runtime::time::sleep_until_monotonic(next);
        next += 5_000_000;
        seq += 1;
        if !seq.is_multiple_of(3) {
            let mut s = LowState { seq, ..Default::default() };
            s.header.stamp = to_ros_time(monotonic_ns());
            lowstate.publish(s);
            last_state_sent = monotonic_ns();
        }
        if seq.is_multiple_of(4) {
            command.publish(stand.clone());
        }
        received.extend(lowcmd.drain().into_iter().map(|c| (monotonic_ns(), c)));
    }
    let silent_from = last_state_sent;
    // Keep commanding, but no more robot state.
    while Instant::now() < start + Duration::from_secs(4) {
        abot_runtime::time::sleep_until_monotonic(next);
        next += 20_000_000;
        command.publish(stand.clone());
        received.extend(lowcmd.drain().into_iter().map(|c| (monotonic_ns(), c)));
    }
    graph.stop();
    let servo_while_alive = received
        .iter()
        .filter(|(t, c)| *t > silent_from - 2_000_000_000 && *t < silent_from && c.mode == LowCmd::MODE_SERVO);
    let alive: Vec<_> = received.iter().filter(|(t, _)| *t > silent_from - 2_000_000_000 && *t < silent_from).collect();
    assert!(alive.len() > 300, "the bridge ticked at 200 Hz: {} commands in 2 s\n{}", alive.len(), graph.dump());
    assert_eq!(servo_while_alive.count(), alive.len(), "a single lost state must not drop the motors");
    let passive_at = received
        .iter()
        .find(|(t, c)| *t > silent_from && c.mode == LowCmd::MODE_PASSIVE)
        .map(|(t, _)| *t)
        .expect("passive after the robot went silent");
    let delay_ms = (passive_at - silent_from) as f64 / 1e6;
    println!("robot silent -> motors passive after {delay_ms:.1} ms (debounce 10 ticks = 50 ms)");
    assert!((45.0..150.0).contains(&delay_ms), "passive after {delay_ms} ms");
    assert!(received.iter().filter(|(t, _)| *t > passive_at).all(|(_, c)| c.mode == LowCmd::MODE_PASSIVE));
}

#[test]
fn the_bridge_stays_off_the_motors_while_another_controller_publishes_low_level_commands() {
    let mut graph = GraphRun::start("tests/fixtures/launch/bridge_only.yaml");
    let context = loopback_context(graph.lease.domain);
    let mut node = create_node(&context, "/", "fake_robot").unwrap();
    let mut lowstate = Publisher::<LowState>::new(&mut node, topics::TUTU_LOWSTATE.name, qos::ros_default()).unwrap();
    let mut command = Publisher::<JointTargets>::new(&mut node, topics::ARBITER_COMMAND.name, qos::command()).unwrap();
    // The robot's own sport mode, or a second stack: it writes the robot's command topic too.
    let mut other = Publisher::<LowCmd>::new(&mut node, topics::TUTU_LOWCMD.name, qos::ros_default()).unwrap();
    let record = qos::ros_default().history(History::KeepLast { depth: 5000 });
    let mut lowcmd = Subscription::<LowCmd>::new(&mut node, topics::TUTU_LOWCMD.name, record).unwrap();
    let ours = other.gid();
    let model = RobotModel::tutu();
    let stand = motor_bridge::posture_command(model.joint_names(), &model.nominal_pose(), 40.0, 1.0, "test");
    // The bridge's commands (not the other controller's) with the time they arrived.
    let mut bridge: Vec<i64> = Vec::new();
    let (start, mut next, mut seq) = (Instant::now(), monotonic_ns(), 0u32);
    let (other_from, other_until) = (Duration::from_secs(2), Duration::from_secs(4));
    while start.elapsed() < Duration::from_secs(6) {
        abot_runtime::time::sleep_until_monotonic(next);
        next += 5_000_000;
        seq += 1;
        let mut s = LowState { seq, ..Default::default() };
        s.header.stamp = to_ros_time(monotonic_ns());
        lowstate.publish(s);
        if seq.is_multiple_of(4) {
            command.publish(stand.clone());
        }
        if (other_from..other_until).contains(&start.elapsed()) {
            other.publish(LowCmd { mode: LowCmd::MODE_SERVO, ..Default::default() });
        }
        while lowcmd.try_take().is_some() {
            if lowcmd.last_writer() != Some(ours) {
                bridge.push(start.elapsed().as_nanos() as i64);
            }
        }
    }
    graph.stop();
    let between = |a: f64, b: f64| bridge.iter().filter(|&&t| t as f64 / 1e9 >= a && (t as f64) / 1e9 < b).count();
    let (before, during, after) = (between(1.0, 2.0), between(2.2, 4.0), between(4.7, 6.0));
    println!("bridge commands per second: before {before}, while another controller publishes {during}, after {after}");
    assert!(before > 150, "the bridge drove the motors before: {before}\n{}", graph.dump());
    assert_eq!(during, 0, "the bridge sent {during} commands beside another controller\n{}", graph.dump());
    assert!(after as f64 > 150.0 * 1.3, "the bridge took over again once it was quiet: {after}");
    assert!(graph.dump().contains("another controller is publishing"), "reported by name");
}
