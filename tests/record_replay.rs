//! Record and replay: a recording of the stand scenario is a rosbag2 bag that two independent ROS
//! tools decode to the values that were published; `abot replay` puts the same stream back on DDS;
//! damaged files are reported with the offset and what is wrong; recording changes nothing.

use abot_msgs::topics;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Duration;

use abot_integration::graph::{stand_scenario_lowcmds, stream_hash, Observer, TICK};
use abot_integration::{python_script, root, DomainLease};
use abot_msgs::abot_msgs::msg::LowCmd;
use abot_recorder::bag::read_bytes;
use abot_runtime::time::Nanos;
use serde_json::Value;

const SEC: Nanos = 1_000_000_000;

/// One recorded stand scenario shared by the tests of this file (recording takes a graph run).
static RECORDED: Mutex<Option<(Vec<LowCmd>, std::path::PathBuf)>> = Mutex::new(None);

fn recorded_stand() -> (Vec<LowCmd>, std::path::PathBuf) {
    let mut slot = RECORDED.lock().unwrap_or_else(|e| e.into_inner());
    slot.get_or_insert_with(|| {
        let (cmds, run_dir) = stand_scenario_lowcmds(SEC / 2..=3 * SEC, true);
        (cmds, run_dir.join("bag"))
    })
    .clone()
}

fn abot() -> Command {
    Command::new(root().join("target/release/abot"))
}

/// Recorded /tutu/lowcmd payloads, decoded by our codec, keyed by seq.
fn recorded_lowcmds(bag: &std::path::Path) -> Vec<LowCmd> {
    let recording = abot_recorder::read(bag).unwrap();
    assert!(recording.damage.is_none(), "{:?}", recording.damage);
    recording
        .messages
        .iter()
        .filter(|m| recording.channel(m).topic == topics::TUTU_LOWCMD.name)
        .map(|m| abot_msgs::decode::<LowCmd>(&m.data).unwrap())
        .collect()
}

#[test]
fn the_recording_decodes_in_mcap_ros2_and_rosbags_to_the_published_values() {
    let (published, bag) = recorded_stand();
    let recording = abot_recorder::read(&bag).unwrap();
    assert_eq!(recording.profile, "ros2");
    let topics: Vec<&str> = recording.channels.values().map(|c| c.topic.as_str()).collect();
    for expected in [
        topics::TUTU_LOWSTATE.name,
        topics::TUTU_LOWCMD.name,
        topics::LOWSTATE.name,
        topics::ARBITER_COMMAND.name,
        topics::BEHAVIOR_STATE.name,
        topics::CLOCK.name,
    ] {
        assert!(topics.contains(&expected), "{expected} not recorded: {topics:?}");
    }
    // Everything the observer saw published is in the bag, byte for byte.
    let recorded = recorded_lowcmds(&bag);
    for cmd in &published {
        assert!(recorded.contains(cmd), "LowCmd seq {} missing from the bag", cmd.seq);
    }
    // Both Python readers decode every recorded message of these topics to the values our codec
    // decodes from the same bytes.
    let check =
        [topics::TUTU_LOWCMD.name, topics::ARBITER_COMMAND.name, topics::BEHAVIOR_STATE.name, topics::LOWSTATE.name];
    let mut command = python_script("tests/python/read_bag.py");
    command.arg(&bag);
    for t in check {
        command.args(["--topic", t]);
    }
    let output = command.stdout(Stdio::piped()).output().unwrap();
    assert!(output.status.success(), "read_bag.py failed: {}", String::from_utf8_lossy(&output.stderr));
    let decoded: Value = serde_json::from_slice(&output.stdout).unwrap();
    for topic in check {
        let ours: Vec<Value> = recording
            .messages
            .iter()
            .filter(|m| recording.channel(m).topic == topic)
            .map(|m| (abot_msgs::type_info(&recording.channel(m).type_name).unwrap().cdr_to_json)(&m.data).unwrap())
            .collect();
        assert!(!ours.is_empty(), "{topic}");
        for reader in ["mcap_ros2", "rosbags"] {
            let theirs = decoded[reader][topic].as_array().unwrap();
            assert_eq!(theirs.len(), ours.len(), "{reader} {topic}: message count");
            for (k, (a, b)) in ours.iter().zip(theirs).enumerate() {
                assert_eq!(a, b, "{reader} {topic} message {k}");
            }
        }
        println!("{topic}: {} messages decode identically in Rust, mcap_ros2 and rosbags", ours.len());
    }
}

#[test]
fn replay_puts_the_same_stream_back_on_dds() {
    let (_, bag) = recorded_stand();
    let recorded = recorded_lowcmds(&bag);
    let lease = DomainLease::acquire().unwrap();
    let mut obs = Observer::new_with_lowcmd_topic(lease.domain, "/replayed/lowcmd");
    let mut replay = abot()
        .arg("replay")
        .arg(&bag)
        .args(["--rate", "4", "--include", "^/tutu/lowcmd$", "--remap", "/tutu/lowcmd:=/replayed/lowcmd", "--no-clock"])
        .env("ROS_DOMAIN_ID", lease.domain.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let done = obs.wait_until(Duration::from_secs(120), |o| o.lowcmds.len() >= recorded.len());
    let status = replay.wait().unwrap();
    obs.wait_until(Duration::from_secs(1), |_| false);
    assert!(status.success());
    let missing: Vec<u32> = recorded.iter().filter(|c| !obs.lowcmds.contains(c)).map(|c| c.seq).collect();
    assert!(done, "replayed {} of {} LowCmds; missing seqs {missing:?}", obs.lowcmds.len(), recorded.len());
    assert_eq!(obs.lowcmds.len(), recorded.len(), "count");
    assert_eq!(obs.lowcmds, recorded, "content and order");
    println!("replayed {} LowCmds: same count, content and order", recorded.len());
}

/// Offset of the first chunk record, walking the top-level records (opcode u8, length u64).
fn first_chunk_offset(bytes: &[u8]) -> usize {
    let mut at = 8;
    while bytes[at] != 0x06 {
        at += 9 + u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    at
}

#[test]
fn damaged_files_are_reported_with_the_offset_and_the_valid_prefix_is_kept() {
    let (_, bag) = recorded_stand();
    let path = abot_recorder::bag::mcap_path(&bag).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let complete = read_bytes(&bytes).unwrap();
    assert!(complete.damage.is_none());

    // Cut off as by a kill: every message before the cut is still there.
    let cut = &bytes[..bytes.len() * 2 / 3];
    let truncated = read_bytes(cut).unwrap();
    let damage = truncated.damage.clone().expect("damage reported");
    assert!(damage.offset < cut.len() as u64 && damage.what.contains("cut off"), "{damage:?}");
    assert!(!truncated.messages.is_empty() && truncated.messages.len() < complete.messages.len());
    for (a, b) in truncated.messages.iter().zip(&complete.messages) {
        assert_eq!(a.data, b.data);
    }
    println!(
        "cut at {} of {} bytes: {} of {} messages kept; {damage:?}",
        cut.len(),
        bytes.len(),
        truncated.messages.len(),
        complete.messages.len()
    );

    // Inside the first chunk: its records start after start/end times (16 B), uncompressed size
    // (8), CRC (4), the compression name (4 + len) and the records' length (8).
    let chunk = first_chunk_offset(&bytes);
    let body = chunk + 9;
    let name_len = u32::from_le_bytes(bytes[body + 28..body + 32].try_into().unwrap()) as usize;
    let records = body + 32 + name_len + 8;
    let mut corrupt = bytes.clone();
    for b in &mut corrupt[records + 16..records + 80] {
        *b ^= 0x5a;
    }
    let damage = read_bytes(&corrupt).unwrap().damage.expect("corrupt compressed data reported");
    assert_eq!(damage.offset, chunk as u64, "{damage:?}");
    println!("corrupted compressed data: {damage:?}");
    // A chunk header claiming an absurd size is refused, not allocated.
    let mut absurd = bytes.clone();
    absurd[body + 16..body + 24].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let damage = read_bytes(&absurd).unwrap().damage.expect("absurd size reported");
    assert!(damage.offset == chunk as u64 && damage.what.contains("implausible"), "{damage:?}");
    println!("absurd chunk size: {damage:?}");
    // Damage anywhere never crashes the reader and never costs a message recorded before it: at
    // least what a file cut at the damage keeps comes back, identical. (A garbled length moves
    // the next record boundary, so the damage itself may only be noticed further on.)
    for at in (64..bytes.len()).step_by(997) {
        let mut garbled = bytes.clone();
        for b in &mut garbled[at..(at + 16).min(bytes.len())] {
            *b = b.wrapping_mul(31).wrapping_add(7);
        }
        let before = read_bytes(&bytes[..at]).unwrap().messages;
        let read = read_bytes(&garbled).unwrap().messages;
        assert!(read.len() >= before.len(), "garbled at {at}: {} messages, {} before it", read.len(), before.len());
        for (a, b) in before.iter().zip(&read) {
            assert_eq!(a.data, b.data, "garbled at {at}: a message before it changed");
        }
    }

    // `abot info` reports the valid prefix and fails.
    let dir = std::env::temp_dir().join(format!("abot-cut-{}.mcap", std::process::id()));
    std::fs::write(&dir, cut).unwrap();
    let info = abot().arg("info").arg(&dir).output().unwrap();
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(!info.status.success());
    assert!(text.contains("valid up to offset") && text.contains(topics::TUTU_LOWCMD.name), "{text}");
    std::fs::remove_file(&dir).unwrap();
    // Not an MCAP file at all.
    assert!(read_bytes(b"hello, this is not a bag").is_err());
}

#[test]
fn recording_does_not_change_the_lockstep_lowcmd_stream() {
    let (with_recorder, _) = recorded_stand();
    let (without, _) = stand_scenario_lowcmds(SEC / 2..=3 * SEC, false);
    let expected = ((3 * SEC - SEC / 2) / TICK + 1) as usize;
    assert_eq!(with_recorder.len(), expected);
    assert_eq!(without.len(), expected);
    println!("LowCmd hash with recorder {:016x}, without {:016x}", stream_hash(&with_recorder), stream_hash(&without));
    assert_eq!(stream_hash(&with_recorder), stream_hash(&without));
}
