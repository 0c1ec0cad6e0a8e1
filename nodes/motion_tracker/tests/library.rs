//! The shipped motion library loads, and every kind of broken clip is refused naming the clip and
//! the frame.

use std::path::{Path, PathBuf};

use abot_robot::RobotModel;
use motion_tracker::library::{check_joint_order, parse_clip, read_index, ClipFile, LibraryError};
use motion_tracker::Library;

fn motions() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../motions")
}

#[test]
fn the_starter_library_loads_with_at_least_12_clips_all_from_standing() {
    let robot = RobotModel::tutu();
    let library = Library::load(&motions(), &robot).unwrap();
    assert!(library.clips.len() >= 12, "{} clips", library.clips.len());
    for clip in library.clips.values() {
        for frame in [&clip.frames[0], clip.frames.last().unwrap()] {
            let worst = frame.q.iter().zip(robot.nominal_pose()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-5, "{} does not start and end standing ({worst})", clip.name);
        }
        assert!(!clip.text.is_empty() && !clip.tags.is_empty());
    }
    // Sampling interpolates between frames and holds the end.
    let bow = &library.clips["bow"];
    let mid = bow.sample(0.5 * bow.frame_duration);
    for j in 0..12 {
        let expected = 0.5 * (bow.frames[0].q[j] + bow.frames[1].q[j]);
        assert!((mid.q[j] - expected).abs() < 1e-12);
    }
    assert_eq!(bow.sample(100.0).q, bow.frames.last().unwrap().q);
}

/// The `bow` clip's file with `edit` applied, parsed against the robot.
fn broken(edit: impl Fn(&mut ClipFile)) -> LibraryError {
    let robot = RobotModel::tutu();
    let index = read_index(&motions()).unwrap();
    let entry = index.clips.iter().find(|c| c.name == "bow").unwrap().clone();
    let text = std::fs::read_to_string(motions().join(&entry.file)).unwrap();
    let mut file: ClipFile = serde_json::from_str(&text).unwrap();
    edit(&mut file);
    parse_clip(&entry, &serde_json::to_string(&file).unwrap(), &index.joint_order, &robot).unwrap_err()
}

fn frame_error(error: LibraryError, frame: usize, needle: &str) {
    match &error {
        LibraryError::Frame { clip, frame: f, message } => {
            assert_eq!((clip.as_str(), *f), ("bow", frame), "{error}");
            assert!(message.contains(needle), "{error}");
        }
        other => panic!("expected a frame error, got {other}"),
    }
}

#[test]
fn nan_is_refused_at_its_frame() {
    // JSON has no NaN: the parser refuses the token, naming the clip.
    let robot = RobotModel::tutu();
    let index = read_index(&motions()).unwrap();
    let entry = index.clips.iter().find(|c| c.name == "bow").unwrap();
    let text = std::fs::read_to_string(motions().join(&entry.file)).unwrap();
    let broken_text = text.replacen("[0.0,0.0,", "[NaN,0.0,", 1);
    let error = parse_clip(entry, &broken_text, &index.joint_order, &robot).unwrap_err();
    assert!(error.to_string().contains("clip `bow`"), "{error}");
    // JSON has no Inf either: an overflowing number is refused as such.
    let inf_text = text.replacen("[0.0,0.0,", "[1e999,0.0,", 1);
    let error = parse_clip(entry, &inf_text, &index.joint_order, &robot).unwrap_err();
    assert!(error.to_string().contains("clip `bow`") && error.to_string().contains("out of range"), "{error}");
}

#[test]
fn a_joint_beyond_its_limit_is_refused_naming_the_joint() {
    frame_error(broken(|f| f.frames[40][7 + 2] = -2.9), 40, "FR_calf_joint");
}

#[test]
fn a_root_quaternion_that_is_not_unit_is_refused() {
    frame_error(broken(|f| f.frames[7][6] = 0.8), 7, "quaternion norm");
}

#[test]
fn a_foot_through_the_floor_is_refused() {
    frame_error(broken(|f| f.frames[12][2] -= 0.05), 12, "into the ground");
}

#[test]
fn a_wrong_frame_size_or_rate_is_refused() {
    frame_error(broken(|f| f.frames[3].pop().map(|_| ()).unwrap()), 3, "18 values");
    let error = broken(|f| f.frame_duration = 0.5);
    assert!(matches!(&error, LibraryError::Clip { message, .. } if message.contains("FrameDuration")), "{error}");
    let error = broken(|f| f.loop_mode = "Bounce".into());
    assert!(error.to_string().contains("LoopMode"), "{error}");
    let error = broken(|f| f.frames.truncate(100));
    assert!(error.to_string().contains("the index says"), "{error}");
}

#[test]
fn an_index_naming_joints_the_robot_lacks_is_refused() {
    let robot = RobotModel::tutu();
    let mut order = read_index(&motions()).unwrap().joint_order;
    order[4] = "FL_knee_joint".into();
    let error = check_joint_order(&order, &robot).unwrap_err();
    assert!(error.to_string().contains("joint_order[4]: `FL_knee_joint`"), "{error}");
    order[4] = order[0].clone();
    assert!(check_joint_order(&order, &robot).unwrap_err().to_string().contains("twice"));
}
