//! Node cores replayed against a recorded lockstep run (tests/fixtures/stand_lockstep): fed their
//! recorded inputs in recorded order, the motor bridge's and the arbiter's cores must produce
//! exactly the outputs that were recorded. A change in either core's behaviour shows up here as
//! the first differing message.
//!
//! Regenerate the fixture (after changing a core's behaviour on purpose, a message layout, the
//! sim or the stand graph) with `tools/make-fixtures.sh`.

use abot_msgs::topics;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use abot_integration::graph::{GraphRun, Observer, TICK};
use abot_integration::root;
use abot_msgs::abot_msgs::msg::{BehaviorCommand, JointTargets, LowCmd, LowState};
use abot_msgs::std_msgs::msg::Bool;
use abot_msgs::{decode, RosMessage};
use abot_recorder::Recording;
use abot_robot::RobotModel;
use abot_runtime::time::{from_ros_time, Nanos};
use behavior_arbiter::{ArbiterConfig, ArbiterCore, GraphSpec};
use motor_bridge::{BridgeConfig, BridgeCore};

const SEC: Nanos = 1_000_000_000;

fn fixture() -> PathBuf {
    root().join("tests/fixtures/stand_lockstep")
}

/// The recorded messages of one topic, decoded, in recorded order.
fn topic<M: RosMessage>(recording: &Recording, name: &str) -> Vec<M> {
    recording
        .messages
        .iter()
        .filter(|m| recording.channel(m).topic == name)
        .map(|m| decode::<M>(&m.data).unwrap_or_else(|e| panic!("{name}: {e}")))
        .collect()
}

fn load() -> Recording {
    let recording = abot_recorder::read(&fixture()).expect("fixture readable: run tools/make-fixtures.sh");
    assert!(recording.damage.is_none(), "{:?}", recording.damage);
    recording
}

#[test]
fn the_bridge_core_reproduces_the_recorded_motor_commands() {
    let recording = load();
    let states: Vec<LowState> = topic(&recording, topics::TUTU_LOWSTATE.name);
    let commands: Vec<JointTargets> = topic(&recording, topics::ARBITER_COMMAND.name);
    let recorded: BTreeMap<u32, LowCmd> =
        topic::<LowCmd>(&recording, topics::TUTU_LOWCMD.name).into_iter().map(|c| (c.seq, c)).collect();
    assert!(
        states.len() > 400 && commands.len() > 100,
        "fixture too small: {} states, {} commands",
        states.len(),
        commands.len()
    );

    let model = RobotModel::from_urdf_file(root().join("urdf/tutu.urdf")).unwrap();
    let mut core = BridgeCore::new(&model, BridgeConfig::for_robot(&model)).unwrap();
    // The lockstep rule of the bridge: the command computed from the state at t is applied from
    // the tick at t + 5 ms on.
    let mut pending = commands.iter().peekable();
    let mut compared = 0;
    for state in &states {
        let now = from_ros_time(&state.header.stamp);
        while let Some(c) = pending.next_if(|c| from_ros_time(&c.input_stamp) + TICK <= now) {
            core.on_command(c, now).unwrap();
        }
        let out = core.tick(now, Some(state));
        if let Some(expected) = recorded.get(&state.seq) {
            assert_eq!(&out.lowcmd, expected, "LowCmd for state seq {} differs from the recording", state.seq);
            compared += 1;
        }
    }
    assert!(compared > 400, "only {compared} commands compared");
    println!("bridge core: {compared} LowCmds identical to the recording");
}

#[test]
fn the_arbiter_core_reproduces_the_recorded_targets() {
    let recording = load();
    let states: Vec<LowState> = topic(&recording, topics::LOWSTATE.name);
    let commands: Vec<BehaviorCommand> = topic(&recording, topics::BEHAVIOR_COMMAND.name);
    let estops: Vec<Bool> = topic(&recording, topics::ESTOP.name);
    let recorded: Vec<JointTargets> = topic(&recording, topics::ARBITER_COMMAND.name);
    assert!(!commands.is_empty(), "the fixture holds the `stand` command");

    let text = std::fs::read_to_string(root().join("launch_configs/behavior_graph.yaml")).unwrap();
    let graph: GraphSpec = serde_yaml::from_str(&text).unwrap();
    let model = RobotModel::from_urdf_file(root().join("urdf/tutu.urdf")).unwrap();
    let mut core = ArbiterCore::new(model, graph, ArbiterConfig::default()).unwrap();
    for c in commands {
        core.on_command(c);
    }
    for e in estops {
        core.on_estop(e.data);
    }
    let by_time: BTreeMap<Nanos, &LowState> = states.iter().map(|s| (from_ros_time(&s.header.stamp), s)).collect();
    // The arbiter ticks on the sim's 20 ms grid from the state of that instant; compare every
    // recorded decision from the first one on.
    let first = from_ros_time(&recorded[0].input_stamp);
    let mut compared = 0;
    let mut t = first;
    for expected in &recorded {
        let due = from_ros_time(&expected.input_stamp);
        while t <= due {
            if let Some(state) = by_time.get(&t) {
                core.on_lowstate((*state).clone(), t);
            }
            let out = core.step(t);
            if t == due {
                let mut targets = out.targets.expect("targets at a recorded tick");
                targets.header = expected.header.clone();
                assert_eq!(&targets, expected, "arbiter targets at {:.3} s differ from the recording", t as f64 / 1e9);
                compared += 1;
            }
            t += 4 * TICK;
        }
    }
    assert!(compared > 100, "only {compared} decisions compared");
    println!("arbiter core: {compared} decisions identical to the recording (stand-up included)");
}

/// Makes tests/fixtures/stand_lockstep from the sim: `tools/make-fixtures.sh`.
#[test]
#[ignore = "regenerates the fixture; run by tools/make-fixtures.sh"]
fn regenerate_stand_fixture() {
    let mut graph = GraphRun::start_recorded_with(
        "launch_configs/sim_stand.yaml",
        "^/(tutu/.*|motor_bridge/lowstate|arbiter/command|behavior/command|estop)$",
    );
    let mut obs = Observer::new(graph.lease.domain);
    assert!(obs.wait_until(Duration::from_secs(30), |o| !o.states.is_empty()), "{}", graph.dump());
    obs.command("stand", 1_500_000_000);
    obs.wait_sim_time(4 * SEC, Duration::from_secs(120));
    assert!(graph.stop(), "{}", graph.dump());
    let target = fixture();
    let _ = std::fs::remove_dir_all(&target);
    std::fs::create_dir_all(&target).unwrap();
    for entry in std::fs::read_dir(graph.run_dir.join("bag")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().replace("bag", "stand_lockstep");
        std::fs::copy(&path, target.join(&name)).unwrap();
    }
    // metadata.yaml names the MCAP file it belongs to.
    let meta = target.join("metadata.yaml");
    let text = std::fs::read_to_string(&meta).unwrap().replace("bag_0.mcap", "stand_lockstep_0.mcap");
    std::fs::write(&meta, text).unwrap();
    println!("wrote {}", target.display());
}
