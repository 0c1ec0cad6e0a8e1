//! Writes the starter motion library into `motions/` (or the folder given): keyframes + whole-body
//! IK from the robot crate, every clip checked for static feasibility and then loaded back through
//! the library's own validation. With `--generate N`, writes N procedural clips instead (the data
//! engine in miniature, `abot_motions::procedural`): candidates of the seeded generator that pass
//! the same authoring and checks, the others counted by reason.
//!
//! `cargo run --release -p motion-tracker --bin make_motions [-- FOLDER]`
//! `target/release/make_motions --generate N [--seed S] FOLDER`

use std::path::{Path, PathBuf};

use abot_robot::RobotModel;
use anyhow::{bail, Context, Result};
use motion_tracker::authoring::{build, starter_library, ClipSpec};
use motion_tracker::library::{frame_values, parse_clip, ClipFile, Index, IndexEntry, Library, Source};

/// Candidates tried per clip asked for, at most, before giving up.
const MAX_TRIES_PER_CLIP: u64 = 4;

struct Writer {
    robot: RobotModel,
    fps: f64,
    joint_order: Vec<String>,
    urdf_index: Vec<usize>,
}

impl Writer {
    fn new(root: &Path) -> Result<Writer> {
        let robot = RobotModel::from_urdf_file(root.join("urdf/tutu.urdf"))?;
        // Frames per second of the clips: the tracker's own decision rate (§4.2: 50 Hz).
        let fps = robot.profile().rates.decision_hz;
        // The clips store joints in the robot's motor order (FR, FL, RR, RL), as AMP-style
        // quadruped datasets do; index.yaml names them, and the loader matches by name.
        let joint_order = robot.motor_order().to_vec();
        let urdf_index = joint_order.iter().map(|n| robot.joint_index(n)).collect::<Result<_, _>>()?;
        Ok(Writer { robot, fps, joint_order, urdf_index })
    }

    /// The clip's file and index entry, checked by the library's own rules; a refusal says which
    /// check refused it, and why.
    fn clip(&self, spec: &ClipSpec, source: Source) -> Result<(String, IndexEntry), (&'static str, String)> {
        let frames = build(spec, &self.robot, self.fps).map_err(|e| {
            // (`build`'s own words for the static-feasibility check.)
            (if e.contains("support of") { "the CoM leaves the support" } else { "the leg IK (reach, limits)" }, e)
        })?;
        let file = ClipFile {
            loop_mode: "Clamp".into(),
            frame_duration: 1.0 / self.fps,
            enable_cycle_offset_position: None,
            enable_cycle_offset_rotation: None,
            frames: frames
                .iter()
                .map(|f| frame_values(f, &self.urdf_index).iter().map(|v| round(*v)).collect())
                .collect(),
        };
        let entry = IndexEntry {
            name: spec.name.clone(),
            file: format!("{}.json", spec.name),
            source,
            text: spec.text.clone(),
            tags: spec.tags.clone(),
            duration_s: (frames.len() - 1) as f64 / self.fps,
        };
        let text = serde_json::to_string(&file).map_err(|e| ("writing", e.to_string()))? + "\n";
        parse_clip(&entry, &text, &self.joint_order, &self.robot)
            .map_err(|e| ("the library's checks", e.to_string()))?;
        Ok((text, entry))
    }

    fn write(&self, folder: &Path, clips: Vec<(String, IndexEntry)>, header: &str) -> Result<()> {
        std::fs::create_dir_all(folder)?;
        let mut entries = Vec::new();
        for (text, entry) in clips {
            std::fs::write(folder.join(&entry.file), text)?;
            entries.push(entry);
        }
        let index = Index { joint_order: self.joint_order.clone(), clips: entries };
        std::fs::write(folder.join("index.yaml"), format!("{header}{}", serde_yaml::to_string(&index)?))?;
        let library = Library::load(folder, &self.robot).context("loading back what was written")?;
        for clip in library.clips.values() {
            println!("{:<20} {:>5.2} s {:>4} frames  {}", clip.name, clip.duration(), clip.frames.len(), clip.text);
        }
        println!("{} clips in {}", library.clips.len(), folder.display());
        Ok(())
    }
}

fn main() -> Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let writer = Writer::new(&root)?;
    let mut args = std::env::args().skip(1);
    let (mut generate, mut seed, mut folder) = (None, 1_u64, None);
    while let Some(arg) = args.next() {
        let mut value = |name: &str| args.next().with_context(|| format!("{name} needs a value"));
        match arg.as_str() {
            "--generate" => generate = Some(value("--generate")?.parse::<u64>().context("--generate N")?),
            "--seed" => seed = value("--seed")?.parse().context("--seed S")?,
            _ if arg.starts_with("--") => bail!("unknown option `{arg}` (--generate N, --seed S)"),
            _ => folder = Some(PathBuf::from(arg)),
        }
    }
    let Some(count) = generate else {
        let clips = starter_library()
            .iter()
            .map(|spec| writer.clip(spec, Source::Ik).map_err(|(_, e)| e))
            .collect::<Result<Vec<_>, _>>();
        let header = "# The motion library's index, written by `cargo run --release -p motion-tracker --bin make_motions`.\n\
                      # Every clip: keyframes + whole-body IK (source `ik`), 50 fps, joints in `joint_order` by name.\n";
        return writer.write(
            &folder.unwrap_or_else(|| root.join("motions")),
            clips.map_err(anyhow::Error::msg)?,
            header,
        );
    };
    let folder = folder.context("--generate needs the folder to write")?;
    let (mut kept, mut refused) = (Vec::new(), std::collections::BTreeMap::<&str, usize>::new());
    let mut index = 0;
    while (kept.len() as u64) < count && index < count * MAX_TRIES_PER_CLIP {
        let spec = motion_tracker::procedural::candidate(seed, index);
        index += 1;
        match writer.clip(&spec, Source::Procedural) {
            Ok(clip) => kept.push(clip),
            Err((why, _)) => *refused.entry(why).or_default() += 1,
        }
    }
    println!("{index} candidates of seed {seed}: {} kept; refused: {refused:?}", kept.len());
    if (kept.len() as u64) < count {
        bail!("only {} of {count} clips after {index} candidates", kept.len());
    }
    let header = format!(
        "# Procedural clips (the data engine, abot_motions::procedural), written by\n\
         # `make_motions --generate {count} --seed {seed}`: keyframes + whole-body IK, 50 fps, joints by name.\n"
    );
    writer.write(&folder, kept, &header)
}

/// 6 decimals (µrad, µm): exact enough, and the files stay small and diffable.
fn round(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}
