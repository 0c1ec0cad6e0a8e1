//! Every input of every node fuzzed from a foreign participant while the robot stands (the
//! realtime demo, `launch_configs/sim.yaml`, on a domain of its own, loopback only).
//!
//! The topics are the ones the nodes themselves report subscribing to (the `inputs` of their status
//! messages), so a new subscription is fuzzed without a change here. Each gets samples that share
//! its ROS 2 type name but not its layout — truncated, a string or sequence length claiming 4 GB,
//! a bool of 7 — and the command inputs also get well-formed hostile values (NaN, ±Inf, 1e300,
//! empty and 1 MB strings, unknown frames and clips). Every node must stay up and keep talking,
//! count every refusal in its status, not grow its memory by what a length field claims, and the
//! standing robot must stay standing.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use abot_integration::graph::{start_standing, GraphRun, Observer};
use abot_integration::loopback_context;
use abot_msgs::abot_msgs::msg::{BehaviorCommand, HandTarget, InputStats, MotionReference};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::topic::by_name;
use abot_msgs::{topics, type_info};
use abot_runtime::dds::create_node;
use abot_runtime::{qos, Publisher};
use serde::ser::{Serialize, SerializeTuple, Serializer};
use serde_json::Value;

const CONFIG: &str = "launch_configs/sim.yaml";
const WALL: Duration = Duration::from_secs(60);
/// A node may not grow by more than this while fuzzed (a 4 GB length claim must not be allocated).
const RSS_GROWTH_LIMIT_KB: u64 = 32 * 1024;

/// A CDR body written as it is: serialized as a tuple of bytes (no length prefix, no alignment).
#[derive(Debug)]
struct Raw(Vec<u8>);

impl Serialize for Raw {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut tuple = serializer.serialize_tuple(self.0.len())?;
        for byte in &self.0 {
            tuple.serialize_element(byte)?;
        }
        tuple.end()
    }
}

/// The CDR body (no encapsulation header) of `json` as a `ros_type`.
fn body(ros_type: &str, json: &Value) -> Option<Vec<u8>> {
    (type_info(ros_type)?.json_to_cdr)(json).ok().map(|payload| payload[4..].to_vec())
}

/// Paths (JSON pointers) of the sample's strings, sequences and bools, depth first.
fn leaves(value: &Value, path: String, out: &mut Vec<(String, Value)>) {
    match value {
        Value::Object(map) => map.iter().for_each(|(k, v)| leaves(v, format!("{path}/{k}"), out)),
        Value::String(_) | Value::Bool(_) | Value::Array(_) => out.push((path, value.clone())),
        _ => {}
    }
}

/// The first byte at which two encodings differ.
fn first_difference(a: &[u8], b: &[u8]) -> Option<usize> {
    a.iter().zip(b).position(|(x, y)| x != y).or((a.len() != b.len()).then(|| a.len().min(b.len())))
}

/// Samples of `ros_type` that no decoder may accept, each with what is wrong with it. Where a length
/// field or a bool sits is found by encoding the sample with that one field changed.
fn malformed(ros_type: &str) -> Vec<(String, Vec<u8>)> {
    let sample = (type_info(ros_type).unwrap().sample_json)(3);
    let good = body(ros_type, &sample).unwrap();
    let mut out: Vec<(String, Vec<u8>)> = Vec::new();
    // The writer pads a payload to a multiple of 4 with zeros, which can complete a body cut 1 to 3
    // bytes short: every cut leaves at least 4 bytes missing after that padding.
    let mut cuts = vec![0, 3, good.len() / 2, good.len().saturating_sub(5)];
    cuts.retain(|&c| c.div_ceil(4) * 4 + 4 <= good.len());
    cuts.dedup();
    for cut in cuts {
        out.push((format!("truncated to {cut} of {} bytes", good.len()), good[..cut].to_vec()));
    }
    let mut fields = Vec::new();
    leaves(&sample, String::new(), &mut fields);
    let (mut lengths, mut bools) = (0, 0);
    for (path, value) in fields {
        let (changed, is_length) = match &value {
            Value::String(s) if lengths < 2 => (Value::String(format!("{s}x")), true),
            // A sequence (a fixed-size array refuses the longer value and is skipped).
            Value::Array(a) if lengths < 2 && !a.is_empty() => (Value::Array(a[..a.len() - 1].to_vec()), true),
            Value::Bool(b) if bools < 1 => (Value::Bool(!b), false),
            _ => continue,
        };
        let mut variant = sample.clone();
        *variant.pointer_mut(&path).unwrap() = changed;
        let Some(other) = body(ros_type, &variant) else { continue };
        let Some(at) = first_difference(&good, &other) else { continue };
        let mut bad = good.clone();
        if is_length {
            let start = at & !3; // lengths are 4-aligned u32s, little endian
            bad[start..start + 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
            out.push((format!("{path}: length claiming 4 GB"), bad));
            lengths += 1;
        } else {
            bad[at] = 7;
            out.push((format!("{path}: bool of 7"), bad));
            bools += 1;
        }
    }
    out
}

#[test]
fn every_malformed_sample_is_refused_by_the_decoder() {
    let cases = malformed("abot_msgs/msg/BehaviorCommand");
    assert!(cases.iter().any(|(why, _)| why.contains("frame_id: length claiming 4 GB")), "{cases:?}");
    let cases = malformed("std_msgs/msg/Bool");
    assert!(cases.iter().any(|(why, bytes)| why.contains("bool of 7") && bytes == &[7]), "{cases:?}");
    for decl in topics::ALL {
        let info = type_info(decl.ros_type).unwrap();
        for (why, bytes) in malformed(decl.ros_type) {
            let payload = [abot_msgs::CDR_LE.to_vec(), bytes].concat();
            assert!((info.cdr_to_json)(&payload).is_err(), "{} {why}: decoded", decl.name);
        }
    }
}

/// Every node's report of its inputs, by topic: (node, stats).
fn inputs(obs: &Observer) -> BTreeMap<String, Vec<(&'static str, InputStats)>> {
    let mut out: BTreeMap<String, Vec<(&'static str, InputStats)>> = BTreeMap::new();
    let reports: [(&'static str, Option<&Vec<InputStats>>); 5] = [
        ("motor_bridge", obs.status.as_ref().map(|s| &s.inputs)),
        ("behavior_arbiter", obs.states.last().map(|s| &s.inputs)),
        ("perceptive_locomotion", obs.locomotion.as_ref().map(|s| &s.inputs)),
        ("motion_tracker", obs.tracking.last().map(|s| &s.inputs)),
        ("ik_reference", obs.ik.as_ref().map(|s| &s.inputs)),
    ];
    for (node, stats) in reports {
        for s in stats.into_iter().flatten() {
            out.entry(s.topic.clone()).or_default().push((node, s.clone()));
        }
    }
    out
}

/// How many writers each node has matched on each of its inputs: (topic, node) → count.
fn matched_writers(obs: &Observer) -> BTreeMap<(String, &'static str), u32> {
    inputs(obs).into_iter().flat_map(|(t, v)| v.into_iter().map(move |(n, s)| ((t.clone(), n), s.writers))).collect()
}

fn rejected(obs: &Observer, topic: &str) -> u64 {
    inputs(obs).get(topic).map_or(0, |v| v.iter().map(|(_, s)| s.rejected).sum())
}

/// Resident memory of a process, kB.
fn rss_kb(pid: i32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

fn assert_standing(graph: &mut GraphRun, obs: &Observer, what: &str) {
    let state = obs.states.last().map(|s| s.state.as_str());
    let truth = obs.truth.last().unwrap();
    assert!(
        state == Some("stand") && truth.tilt_deg < 5.0 && truth.position.z > 0.3,
        "{what}: not standing ({state:?}, {truth:?})\n{}",
        graph.dump()
    );
}

#[test]
fn every_input_of_every_node_survives_fuzzing_and_the_robot_stands() {
    let started = Instant::now();
    let (mut graph, mut obs) = start_standing(CONFIG);
    let nodes = ["motor_bridge", "behavior_arbiter", "perceptive_locomotion", "motion_tracker", "ik_reference"];
    let pids: Vec<(&str, i32)> = nodes.iter().map(|n| (*n, graph.pid_of(n))).collect();
    let all_report =
        |o: &Observer| o.status.is_some() && o.locomotion.is_some() && !o.tracking.is_empty() && o.ik.is_some();
    assert!(obs.wait_until(WALL, |o| all_report(o) && o.states.last().is_some_and(|s| s.state == "stand")));
    assert_standing(&mut graph, &obs, "before");
    let rss_before: Vec<u64> = pids.iter().map(|(_, pid)| rss_kb(*pid)).collect();

    let context = loopback_context(graph.lease.domain);
    let mut node = create_node(&context, "/", "fuzzer").unwrap();
    let subscribed: Vec<String> = inputs(&obs).into_keys().collect();
    let writers_before = matched_writers(&obs);
    let mut sent: BTreeMap<String, u64> = BTreeMap::new();
    let mut writers = Vec::new();
    for topic in &subscribed {
        let decl = by_name(topic).unwrap_or_else(|| panic!("{topic} is subscribed but not declared"));
        let (package, name) = decl.ros_type.split_once("/msg/").unwrap();
        let profile = qos::preset(decl.qos);
        let dds_topic = node
            .create_topic(
                &ros2_client::Name::parse(topic).unwrap(),
                ros2_client::MessageTypeName::new(package, name),
                &profile,
            )
            .unwrap();
        let writer: ros2_client::Publisher<Raw> = node.create_publisher(&dds_topic, Some(profile)).unwrap();
        writers.push((topic.clone(), decl.ros_type, writer));
    }
    // Discovery: every node's reader has matched the fuzzer's writer before anything is sent (a
    // reliable sample written before the match is not a refusal).
    let matched = |o: &Observer| matched_writers(o).iter().all(|(key, n)| *n > writers_before[key]);
    assert!(obs.wait_until(WALL, matched), "the fuzzer's writers were not matched:\n{:#?}", inputs(&obs));
    let before: BTreeMap<String, u64> = subscribed.iter().map(|t| (t.clone(), rejected(&obs, t))).collect();
    for (topic, ros_type, writer) in &writers {
        for (why, bytes) in malformed(ros_type) {
            writer.publish(Raw(bytes)).unwrap_or_else(|e| panic!("{topic} {why}: {e:?}"));
            *sent.entry(topic.clone()).or_default() += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    // Well-formed, hostile values on the inputs a user or a planner writes.
    let mut cmd_vel = Publisher::<Twist>::on(&mut node, topics::CMD_VEL).unwrap();
    let mut commands = Publisher::<BehaviorCommand>::on(&mut node, topics::BEHAVIOR_COMMAND).unwrap();
    let mut goals = Publisher::<PoseStamped>::on(&mut node, topics::GOAL_POSE).unwrap();
    let mut requests = Publisher::<MotionReference>::on(&mut node, topics::MOTION_REQUEST).unwrap();
    std::thread::sleep(Duration::from_secs(1));
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300] {
        let mut t = Twist::default();
        (t.linear.x, t.angular.z) = (v, v);
        cmd_vel.publish(t);
        *sent.entry(topics::CMD_VEL.name.into()).or_default() += 1;
    }
    for skill in [String::new(), "x".repeat(1 << 20), "fly".into()] {
        commands.publish(BehaviorCommand { skill, ..Default::default() });
        *sent.entry(topics::BEHAVIOR_COMMAND.name.into()).or_default() += 1;
    }
    for (frame, x) in [("nowhere", 1.0), ("odom", f64::NAN), ("base_link", 1e300)] {
        let mut goal = PoseStamped::default();
        (goal.header.frame_id, goal.pose.position.x, goal.pose.orientation.w) = (frame.into(), x, 1.0);
        goals.publish(goal);
        *sent.entry(topics::GOAL_POSE.name.into()).or_default() += 1;
    }
    for name in ["no_such_clip".to_string(), "y".repeat(1 << 20)] {
        requests.publish(MotionReference { name, ..Default::default() });
        *sent.entry(topics::MOTION_REQUEST.name.into()).or_default() += 1;
    }
    // References the library would refuse, hands nobody could shake.
    let mut references = Publisher::<MotionReference>::on(&mut node, topics::BEHAVIOR_REFERENCE).unwrap();
    for (name, frames) in [("empty", 0), ("no_joints", 3), ("z".repeat(1 << 20).as_str(), 2)] {
        let frames = vec![Default::default(); frames];
        references.publish(MotionReference { name: name.into(), fps: 50.0, frames, ..Default::default() });
        *sent.entry(topics::BEHAVIOR_REFERENCE.name.into()).or_default() += 1;
    }
    let mut hands = Publisher::<HandTarget>::on(&mut node, topics::IK_REQUEST).unwrap();
    for (frame, x) in [("base_link", f64::NAN), ("base_link", -0.5), ("odom", 0.4), ("base_link", 1e300)] {
        let mut hand = HandTarget { valid: true, ..Default::default() };
        (hand.header.frame_id, hand.position.x) = (frame.into(), x);
        hands.publish(hand);
        *sent.entry(topics::IK_REQUEST.name.into()).or_default() += 1;
    }

    // Every refusal counted by every node that reads the topic (status at 10 Hz).
    let counted = |o: &Observer| sent.iter().all(|(t, n)| rejected(o, t) >= before[t] + n);
    let all_counted = obs.wait_until(Duration::from_secs(20), counted);
    for topic in &subscribed {
        let readers: Vec<&str> = inputs(&obs)[topic].iter().map(|(n, _)| *n).collect();
        println!(
            "{topic:<28} {:>3} sent, {:>3} refusals counted by {readers:?}",
            sent.get(topic).copied().unwrap_or(0),
            rejected(&obs, topic) - before[topic]
        );
    }
    assert!(all_counted, "not every refusal was counted:\n{:#?}", inputs(&obs));
    // A 1 MB name is not echoed back: the status messages stay small.
    let state = obs.states.last().unwrap();
    let longest = inputs(&obs).values().flatten().map(|(_, s)| s.last_rejection.len()).max().unwrap_or(0);
    assert!(state.last_command.len() <= 64 && state.reason.len() < 1024 && longest < 1024, "{longest} bytes");
    // Still talking, still standing, memory bounded.
    let now = obs.states.len();
    assert!(obs.wait_until(WALL, |o| o.states.len() > now + 5), "the arbiter went quiet");
    for (k, (name, pid)) in pids.iter().enumerate() {
        let after = rss_kb(*pid);
        println!("{name}: RSS {} -> {after} kB", rss_before[k]);
        assert!(after > 0, "{name} is gone\n{}", graph.dump());
        assert!(after < rss_before[k] + RSS_GROWTH_LIMIT_KB, "{name} grew from {} to {after} kB", rss_before[k]);
    }
    assert_standing(&mut graph, &obs, "after the fuzzing");
    println!("fuzzing {} topics took {:.1} s", subscribed.len(), started.elapsed().as_secs_f64());
    graph.stop();
}
