//! Every message type: a sample encoded in Rust decodes in Python to equal values, Python encodes
//! the same values to identical bytes, and Python's bytes decode in Rust to the same values.
//! Malformed samples are rejected on both sides.

use std::io::{BufRead, BufReader, Write};
use std::process::Stdio;

use abot_integration::python_script;
use abot_msgs::{abot_msgs::msg::LowState, decode, encode, Sample, ALL_TYPES};
use serde_json::{json, Value};

struct Checker {
    child: std::process::Child,
    replies: BufReader<std::process::ChildStdout>,
}

impl Checker {
    fn start() -> Checker {
        let mut child = python_script("tests/python/cdr_check.py")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start cdr_check.py");
        let replies = BufReader::new(child.stdout.take().unwrap());
        Checker { child, replies }
    }

    fn ask(&mut self, request: Value) -> Value {
        let stdin = self.child.stdin.as_mut().unwrap();
        writeln!(stdin, "{request}").unwrap();
        stdin.flush().unwrap();
        let mut line = String::new();
        self.replies.read_line(&mut line).unwrap();
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("bad reply {line:?}: {e}"))
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(text: &str) -> Vec<u8> {
    (0..text.len()).step_by(2).map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap()).collect()
}

#[test]
fn every_message_type_is_byte_identical_in_rust_and_python() {
    let mut checker = Checker::start();
    assert!(ALL_TYPES.len() >= 30, "{} types", ALL_TYPES.len());
    for info in ALL_TYPES {
        let name = (info.ros_type_name)();
        for seed in [0u64, 1, 7] {
            let value = (info.sample_json)(seed);
            let rust_bytes = (info.json_to_cdr)(&value).unwrap();
            let reply = checker.ask(json!({"type": name, "value": value, "cdr_hex": hex(&rust_bytes)}));
            assert_eq!(reply["error"], Value::Null, "{name} seed {seed}: {reply}");
            assert_eq!(reply["decoded_equal"], true, "{name} seed {seed}: Python decoded other values: {reply}");
            assert_eq!(reply["bytes_equal"], true, "{name} seed {seed}: encodings differ: {reply}");
            // And Python -> Rust: Python's own bytes decode to the same values here.
            let python_bytes = unhex(reply["python_cdr_hex"].as_str().unwrap());
            assert_eq!((info.cdr_to_json)(&python_bytes).unwrap(), value, "{name} seed {seed}");
        }
    }
}

#[test]
fn truncated_and_wrong_length_samples_are_rejected_on_both_sides() {
    let mut checker = Checker::start();
    let good = encode(&LowState::sample(3)).unwrap();
    // Truncated: cut in the middle of the motor array.
    let truncated = &good[..good.len() / 2];
    assert!(decode::<LowState>(truncated).is_err());
    let reply = checker.ask(json!({"type": "abot_msgs/LowState", "cdr_hex": hex(truncated), "expect_error": true}));
    assert_eq!(reply["rejected"], true, "{reply}");
    // A sequence whose length prefix promises more elements than the payload holds. MotionFrame's
    // body is Point (24 B), Quaternion (32 B), then the joint_positions length at body offset 56.
    let frame = abot_msgs::abot_msgs::msg::MotionFrame { joint_positions: vec![1.0, 2.0], ..Default::default() };
    let mut bytes = encode(&frame).unwrap();
    assert_eq!(bytes[60..64], 2u32.to_le_bytes());
    bytes[60..64].copy_from_slice(&1000u32.to_le_bytes());
    let error = decode::<abot_msgs::abot_msgs::msg::MotionFrame>(&bytes).unwrap_err();
    assert!(error.to_string().contains("abot_msgs/msg/MotionFrame"), "{error}");
    let reply = checker.ask(json!({"type": "abot_msgs/MotionFrame", "cdr_hex": hex(&bytes), "expect_error": true}));
    assert_eq!(reply["rejected"], true, "{reply}");
    // A fixed array given with the wrong length in the values (11 motors instead of 12).
    let mut value = serde_json::to_value(LowState::sample(2)).unwrap();
    value["motor_state"].as_array_mut().unwrap().pop();
    let error = (abot_msgs::type_info("abot_msgs/LowState").unwrap().json_to_cdr)(&value).unwrap_err();
    assert!(error.to_string().contains("12"), "{error}");
    // Unknown encapsulation.
    let mut xcdr2 = good.clone();
    xcdr2[1] = 0x07;
    assert!(decode::<LowState>(&xcdr2).unwrap_err().to_string().contains("encapsulation"));
    let reply = checker.ask(json!({"type": "abot_msgs/LowState", "cdr_hex": hex(&xcdr2), "expect_error": true}));
    assert_eq!(reply["rejected"], true, "{reply}");
}
