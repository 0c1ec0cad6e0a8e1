//! Writes the starter motion library into `motions/` (or the folder given): keyframes + whole-body
//! IK from the robot crate, every clip checked for static feasibility and then loaded back through
//! the library's own validation.
//!
//! `cargo run --release -p motion-tracker --bin make_motions [-- FOLDER]`

use std::path::PathBuf;

use abot_robot::RobotModel;
use anyhow::{Context, Result};
use motion_tracker::authoring::{build, starter_library};
use motion_tracker::library::{frame_values, ClipFile, Index, IndexEntry, Library, Source};

fn main() -> Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let folder = std::env::args().nth(1).map(PathBuf::from).unwrap_or_else(|| root.join("motions"));
    let robot = RobotModel::from_urdf_file(root.join("urdf/tutu.urdf"))?;
    // Frames per second of the clips: the tracker's own decision rate (§4.2: 50 Hz).
    let fps = robot.profile().rates.decision_hz;
    // The clips store joints in the robot's motor order (FR, FL, RR, RL), as AMP-style quadruped
    // datasets do; index.yaml names them, and the loader matches by name.
    let joint_order = robot.motor_order().to_vec();
    let urdf_index: Vec<usize> = joint_order.iter().map(|n| robot.joint_index(n)).collect::<Result<_, _>>()?;
    std::fs::create_dir_all(&folder)?;
    let mut entries = Vec::new();
    for spec in starter_library() {
        let frames = build(&spec, &robot, fps).map_err(anyhow::Error::msg)?;
        let file = ClipFile {
            loop_mode: "Clamp".into(),
            frame_duration: 1.0 / fps,
            enable_cycle_offset_position: None,
            enable_cycle_offset_rotation: None,
            frames: frames.iter().map(|f| frame_values(f, &urdf_index).iter().map(|v| round(*v)).collect()).collect(),
        };
        let name = format!("{}.json", spec.name);
        std::fs::write(folder.join(&name), serde_json::to_string(&file)? + "\n")?;
        entries.push(IndexEntry {
            name: spec.name.into(),
            file: name,
            source: Source::Ik,
            text: spec.text.into(),
            tags: spec.tags.iter().map(|t| t.to_string()).collect(),
            duration_s: (frames.len() - 1) as f64 / fps,
        });
    }
    let index = Index { joint_order, clips: entries };
    let header =
        "# The motion library's index, written by `cargo run --release -p motion-tracker --bin make_motions`.\n\
                  # Every clip: keyframes + whole-body IK (source `ik`), 50 fps, joints in `joint_order` by name.\n";
    std::fs::write(folder.join("index.yaml"), format!("{header}{}", serde_yaml::to_string(&index)?))?;
    let library = Library::load(&folder, &robot).context("loading back what was written")?;
    for clip in library.clips.values() {
        println!("{:<20} {:>5.2} s {:>4} frames  {}", clip.name, clip.duration(), clip.frames.len(), clip.text);
    }
    println!("{} clips in {}", library.clips.len(), folder.display());
    Ok(())
}

/// 6 decimals (µrad, µm): exact enough, and the files stay small and diffable.
fn round(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}
