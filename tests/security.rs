//! DDS Security on the graph (`abot keystore create`, launch_configs/security_policy.yaml, `abot
//! launch --keystore`): the authenticated graph stands and walks; a participant without an identity
//! of the keystore's CA, or with one of another CA, can neither command the robot nor read its
//! graph; and an authenticated operator may publish only what its permissions allow.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use abot_integration::graph::{abot_binary, stand_up, walk_on, GraphRun, Observer, Truth};
use abot_integration::peer::{self, PeerLink};
use abot_integration::{loopback_context, secure_context, DomainLease};
use abot_metrics::mean;
use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, JointTargets, LowState};
use abot_msgs::geometry_msgs::msg::{Twist, Vector3};
use abot_msgs::std_msgs::msg::Bool;
use abot_msgs::topics;
use abot_runtime::dds::create_node;
use abot_runtime::time::Nanos;
use abot_runtime::{Publisher, Subscription};

const CONFIG: &str = "launch_configs/sim_walk.yaml";
const SEC: Nanos = 1_000_000_000;

/// A keystore made by `abot keystore create` from the repository's policy, once per test binary.
fn keystore(name: &str) -> PathBuf {
    static MADE: OnceLock<std::sync::Mutex<Vec<String>>> = OnceLock::new();
    let dir = std::env::temp_dir().join(format!("abot-keystore-{}-{name}", std::process::id()));
    let mut made = MADE.get_or_init(Default::default).lock().unwrap();
    if !made.iter().any(|m| m == name) {
        let _ = std::fs::remove_dir_all(&dir);
        let out = std::process::Command::new(abot_binary())
            .args(["keystore", "create"])
            .arg(&dir)
            .current_dir(abot_integration::root())
            .output()
            .unwrap();
        assert!(out.status.success(), "abot keystore create: {}", String::from_utf8_lossy(&out.stderr));
        made.push(name.into());
    }
    dir
}

/// A participant of `context` that sends the robot what a stranger would, and listens.
struct Stranger {
    _context: ros2_client::Context,
    _node: ros2_client::Node,
    cmd_vel: Publisher<Twist>,
    estop: Publisher<Bool>,
    command: Publisher<BehaviorCommand>,
    lowstate: Subscription<LowState>,
    state: Subscription<BehaviorState>,
    robot_state: Subscription<LowState>,
}

impl Stranger {
    fn new(context: ros2_client::Context) -> Stranger {
        let mut node = create_node(&context, "/", "stranger").unwrap();
        Stranger {
            cmd_vel: Publisher::on(&mut node, topics::CMD_VEL).unwrap(),
            estop: Publisher::on(&mut node, topics::ESTOP).unwrap(),
            command: Publisher::on(&mut node, topics::BEHAVIOR_COMMAND).unwrap(),
            lowstate: Subscription::on(&mut node, topics::LOWSTATE, 100).unwrap(),
            state: Subscription::on(&mut node, topics::BEHAVIOR_STATE, 10).unwrap(),
            robot_state: Subscription::on(&mut node, topics::TUTU_LOWSTATE, 100).unwrap(),
            _context: context,
            _node: node,
        }
    }

    /// Spin the robot round, e-stop it and tell it to damp, for `seconds` of wall time; returns
    /// how many samples of the graph's relayed state, its behavior state and the robot's own state
    /// it heard meanwhile.
    fn attack(&mut self, obs: &mut Observer, seconds: f64) -> (usize, usize, usize) {
        let (mut relayed, mut states, mut robot) = (0, 0, 0);
        let start = std::time::Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            self.cmd_vel.publish(Twist {
                linear: Vector3 { x: -0.6, ..Default::default() },
                angular: Vector3 { z: 1.0, ..Default::default() },
            });
            self.estop.publish(Bool { data: true });
            self.command.publish(BehaviorCommand { skill: "damp".into(), ..Default::default() });
            relayed += self.lowstate.drain().len();
            states += self.state.drain().len();
            robot += self.robot_state.drain().len();
            obs.poll();
            std::thread::sleep(Duration::from_millis(20));
        }
        (relayed, states, robot)
    }
}

/// Drives at (0.5, 0, 0) m/s for 6 s of sim time while `stranger` attacks, and grades the walk.
fn walk_under_attack(graph: &mut GraphRun, obs: &mut Observer, stranger: &mut Stranger, who: &str) {
    let start = obs.sim_time();
    let until = start + 6 * SEC;
    let mut heard = (0, 0, 0);
    while obs.sim_time() < until {
        obs.cmd_vel(0.5, 0.0, 0.0);
        let (a, b, c) = stranger.attack(obs, 0.05);
        heard = (heard.0 + a, heard.1 + b, heard.2 + c);
    }
    let window: Vec<Truth> = obs.truth.iter().filter(|t| t.time >= start + 2 * SEC).copied().collect();
    let vx = mean(window.iter().map(|t| t.velocity_body.x));
    let yaw_rate = mean(window.iter().map(|t| t.yaw_rate));
    let state = obs.state().to_string();
    let status = obs.status.clone().expect("bridge status");
    println!(
        "{who}: the robot walked at {vx:.3} m/s, yaw rate {yaw_rate:.3} rad/s, state `{state}`, bridge estop {}; \
         the stranger heard {} relayed states, {} behavior states, {} robot states",
        status.estop_latched, heard.0, heard.1, heard.2
    );
    assert!((vx - 0.5).abs() < 0.05, "{who}: forward speed {vx:.3} for 0.5\n{}", graph.dump());
    assert!(yaw_rate.abs() < 0.1, "{who}: the stranger turned the robot: {yaw_rate:.3} rad/s");
    assert_eq!(state, "locomotion", "{who}: the stranger changed the behavior");
    assert!(!status.estop_latched, "{who}: the stranger's e-stop reached the bridge");
    assert_eq!((heard.0, heard.1), (0, 0), "{who}: the stranger read the protected graph");
    // The robot's own interface stays open (launch_configs/security_policy.yaml): the robot's
    // firmware holds no identity.
    assert!(heard.2 > 0, "{who}: the robot's open state topic was not heard");
}

// Ignored in CI: a key exchange between two of the graph's nodes sometimes never completes (a
// RustDDS race, not understood: README, "DDS Security"). Seen once in CI: the arbiter never got the
// runner's targets and refused `walk`. Passes when it completes (3 of 3 runs here):
// `cargo test --release -p abot-integration --test security -- --ignored`.
#[test]
#[ignore = "DDS Security key exchange sometimes never completes between two nodes (README, DDS Security)"]
fn the_secured_graph_walks_and_a_stranger_without_an_identity_can_neither_command_nor_read_it() {
    let keys = keystore("graph");
    let keys_arg = keys.to_string_lossy().to_string();
    let graph = GraphRun::start_with(&abot_binary(), CONFIG, &["--keystore", &keys_arg]);
    let obs = Observer::secure(graph.lease.domain, &keys, "/operator");
    let (graph, obs) = stand_up(graph, obs);
    let (mut graph, mut obs) = walk_on(graph, obs);
    let mut stranger = Stranger::new(loopback_context(graph.lease.domain));
    walk_under_attack(&mut graph, &mut obs, &mut stranger, "no identity");
    // An identity and permissions of another keystore's CA: authenticated by no one here.
    let other = keystore("other");
    let mut impostor = Stranger::new(secure_context(graph.lease.domain, &other, "/operator"));
    walk_under_attack(&mut graph, &mut obs, &mut impostor, "another CA's operator");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn an_authenticated_operator_may_command_the_behavior_but_not_the_joints() {
    let keys = keystore("graph");
    let lease = DomainLease::acquire().unwrap();
    let context = secure_context(lease.domain, &keys, "/operator");
    let mut node = create_node(&context, "/", "operator").unwrap();
    for topic in [topics::CMD_VEL.name, topics::GOAL_POSE.name] {
        assert!(Publisher::<Twist>::new(&mut node, topic, abot_runtime::qos::ros_default()).is_ok(), "{topic} refused");
    }
    for topic in [topics::ARBITER_COMMAND, topics::JOINT_TARGETS_LOCOMOTION, topics::JOINT_TARGETS_TRACKING] {
        let refused = Publisher::<JointTargets>::on(&mut node, topic).err().map(|e| e.to_string());
        println!("the operator's writer on {}: {refused:?}", topic.name);
        assert!(
            refused.as_deref().is_some_and(|e| e.contains("security")),
            "the operator may write {}: {refused:?}",
            topic.name
        );
    }
}

#[test]
fn a_launch_with_a_missing_keystore_is_refused_naming_it() {
    let missing: &Path = Path::new("/nonexistent/abot-keystore");
    let out = std::process::Command::new(abot_binary())
        .args(["launch", CONFIG, "--keystore"])
        .arg(missing)
        .current_dir(abot_integration::root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("/nonexistent/abot-keystore") && err.contains("abot keystore create"), "{err}");
}

#[test]
fn authenticated_participants_exchange_protected_data() {
    let keys = keystore("graph");
    let lease = DomainLease::acquire().unwrap();
    let a = secure_context(lease.domain, &keys, "/operator");
    let b = secure_context(lease.domain, &keys, "/behavior_arbiter");
    let c = secure_context(lease.domain, &keys, "/perceptive_locomotion");
    let mut na = create_node(&a, "/", "operator").unwrap();
    let mut nb = create_node(&b, "/", "behavior_arbiter").unwrap();
    let mut nc = create_node(&c, "/", "perceptive_locomotion").unwrap();
    let mut publisher = Publisher::on(&mut na, topics::CMD_VEL).unwrap();
    let mut sub = Subscription::on(&mut nb, topics::CMD_VEL, 10).unwrap();
    let mut sub_c = Subscription::on(&mut nc, topics::CMD_VEL, 10).unwrap();
    let start = std::time::Instant::now();
    let mut got = 0;
    while start.elapsed() < Duration::from_secs(15) && got == 0 {
        publisher.publish(Twist::default());
        std::thread::sleep(Duration::from_millis(50));
        got += sub.drain().len();
    }
    println!("first sample after {:?}", start.elapsed());
    let mut got_c = 0;
    while start.elapsed() < Duration::from_secs(15) && got_c == 0 {
        publisher.publish(Twist::default());
        std::thread::sleep(Duration::from_millis(50));
        got_c += sub_c.drain().len();
    }
    println!("third participant: first sample after {:?}", start.elapsed());
    assert!(got_c > 0, "no protected sample at the third participant");
    assert!(got > 0, "no protected sample between two authenticated participants");
}

#[test]
fn the_robot_open_interface_links_an_authenticated_bridge_and_an_unauthenticated_robot() {
    let keys = keystore("graph");
    let lease = DomainLease::acquire().unwrap();
    let bridge = secure_context(lease.domain, &keys, "/motor_bridge");
    let robot = loopback_context(lease.domain);
    let mut nb = create_node(&bridge, "/", "motor_bridge").unwrap();
    let mut nr = create_node(&robot, "/", "robot").unwrap();
    let mut state_pub = Publisher::on(&mut nr, topics::TUTU_LOWSTATE).unwrap();
    let mut state_sub = Subscription::on(&mut nb, topics::TUTU_LOWSTATE, 10).unwrap();
    let start = std::time::Instant::now();
    let mut got = 0;
    while start.elapsed() < Duration::from_secs(10) && got == 0 {
        state_pub.publish(LowState::default());
        std::thread::sleep(Duration::from_millis(50));
        got += state_sub.drain().len();
    }
    println!("robot -> bridge: first state after {:?}", start.elapsed());
    assert!(got > 0, "the authenticated bridge heard no state from the unauthenticated robot");
}

/// A 200 Hz stream of the bridge's relayed state (553-byte samples, whose encrypted payload the DATA
/// submessage pads: tools/patches/rustdds-0.15.1-security-payload-padding.patch) arrives whole.
#[test]
fn the_relayed_robot_state_arrives_encrypted_at_200_hz() {
    let keys = keystore("graph");
    let lease = DomainLease::acquire().unwrap();
    let bridge = secure_context(lease.domain, &keys, "/motor_bridge");
    let arbiter = secure_context(lease.domain, &keys, "/behavior_arbiter");
    let mut nb = create_node(&bridge, "/", "motor_bridge").unwrap();
    let mut na = create_node(&arbiter, "/", "behavior_arbiter").unwrap();
    let mut publisher = Publisher::on(&mut nb, topics::LOWSTATE).unwrap();
    let mut sub = Subscription::on(&mut na, topics::LOWSTATE, 1000).unwrap();
    let size = abot_msgs::encode(&LowState::default()).unwrap().len();
    // Until the keys are exchanged, then 2 s at 200 Hz.
    let start = std::time::Instant::now();
    while sub.drain().is_empty() {
        assert!(start.elapsed() < Duration::from_secs(15), "no state within 15 s");
        publisher.publish(LowState::default());
        std::thread::sleep(Duration::from_millis(5));
    }
    // The stream's samples are numbered from 1; warm-up samples (seq 0) still in flight when the
    // first one arrived are not part of it.
    let sent = 400u32;
    let mut got = std::collections::BTreeSet::new();
    let mut keep = |states: Vec<LowState>| got.extend(states.iter().map(|s| s.seq).filter(|&s| s > 0));
    for seq in 1..=sent {
        publisher.publish(LowState { seq, ..Default::default() });
        std::thread::sleep(Duration::from_millis(5));
        keep(sub.drain());
    }
    std::thread::sleep(Duration::from_millis(200));
    keep(sub.drain());
    println!("{size}-byte states: {} of {sent} arrived encrypted", got.len());
    assert_eq!(got, (1..=sent).collect(), "encrypted states lost");
}

/// An authenticated participant stopped (SIGSTOP) for as long as the node shell lets a node live
/// through (`abot_runtime::dds::LONGEST_PAUSE`) keeps its session: its encrypted samples reach us and
/// ours reach it at once when it is continued.
#[test]
fn an_authenticated_participant_stopped_for_the_longest_pause_it_survives_is_heard_again_at_once() {
    let keys = keystore("graph");
    let lease = DomainLease::acquire().unwrap();
    let ours = secure_context(lease.domain, &keys, "/behavior_arbiter");
    let link = PeerLink::start(Path::new(env!("CARGO_BIN_EXE_dds_peer")), lease.domain, Some(&keys), ours);
    peer::stopped_and_continued(link, abot_runtime::dds::LONGEST_PAUSE, 3, Duration::from_millis(500));
}
