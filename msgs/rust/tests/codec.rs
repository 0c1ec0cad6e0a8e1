//! The generated types' names, schemas and codec, within Rust (the Python side is checked in
//! tests/msgs_cross_language.rs).

use abot_msgs::abot_msgs::msg::{LowCmd, LowState};
use abot_msgs::geometry_msgs::msg::Quaternion;
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::sensor_msgs::msg::PointField;
use abot_msgs::{decode, encode, CodecError, RosMessage, Sample, ALL_TYPES};

#[test]
fn every_type_round_trips_through_cdr_and_json() {
    for info in ALL_TYPES {
        for seed in 0..4 {
            let value = (info.sample_json)(seed);
            let bytes = (info.json_to_cdr)(&value).unwrap();
            assert_eq!(bytes[..4], [0, 1, 0, 0], "{}", (info.ros_type_name)());
            assert_eq!((info.cdr_to_json)(&bytes).unwrap(), value, "{}", (info.ros_type_name)());
        }
    }
}

#[test]
fn names_follow_ros2_conventions() {
    assert_eq!(LowState::dds_type_name(), "abot_msgs::msg::dds_::LowState_");
    assert_eq!(Odometry::ros_type_name(), "nav_msgs/msg/Odometry");
    assert!(abot_msgs::type_info("geometry_msgs/Twist").is_some());
    assert!(abot_msgs::type_info("geometry_msgs/msg/Twist").is_some());
    assert!(abot_msgs::type_info("geometry_msgs/Nope").is_none());
}

#[test]
fn defaults_and_constants_come_from_the_msg_files() {
    assert_eq!(Quaternion::default().w, 1.0);
    assert_eq!((LowCmd::MODE_PASSIVE, LowCmd::MODE_SERVO), (0, 1));
    assert_eq!(PointField::FLOAT32, 7);
    assert_eq!(LowState::default().motor_state.len(), 12);
}

#[test]
fn schema_carries_every_dependency_once_as_rosbag2_writes_it() {
    let schema = Odometry::SCHEMA;
    assert!(schema.starts_with("std_msgs/Header header\n"));
    for dep in [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: geometry_msgs/PoseWithCovariance",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
        "MSG: geometry_msgs/TwistWithCovariance",
        "MSG: geometry_msgs/Twist",
        "MSG: geometry_msgs/Vector3",
    ] {
        assert_eq!(schema.matches(&format!("{dep}\n")).count(), 1, "{dep} in\n{schema}");
    }
    assert!(schema.contains(&format!("{}\nMSG: ", "=".repeat(80))));
}

#[test]
fn malformed_payloads_are_rejected_with_a_reason() {
    let bytes = encode(&LowState::sample(1)).unwrap();
    assert!(matches!(decode::<LowState>(&bytes[..3]), Err(CodecError::NoHeader { .. })));
    assert!(matches!(decode::<LowState>(&bytes[..bytes.len() - 1]), Err(CodecError::Malformed { .. })));
    let mut long = bytes.clone();
    long.extend_from_slice(&[0; 8]);
    assert!(matches!(decode::<LowState>(&long), Err(CodecError::Trailing { extra: 8, .. })));
    // Up to 3 bytes of alignment padding (cyclonedds pads to 4) are accepted.
    let mut padded = encode(&abot_msgs::std_msgs::msg::Bool { data: true }).unwrap();
    padded.extend_from_slice(&[0; 3]);
    assert!(decode::<abot_msgs::std_msgs::msg::Bool>(&padded).unwrap().data);
    let mut wrong_id = bytes.clone();
    wrong_id[1] = 0x0a;
    let error = decode::<LowState>(&wrong_id).unwrap_err();
    assert!(error.to_string().contains("abot_msgs/msg/LowState") && error.to_string().contains("0x000a"), "{error}");
}
