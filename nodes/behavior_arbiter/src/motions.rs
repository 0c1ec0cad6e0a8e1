//! What `play`-like skills may ask for: the library's clips by name or by their language annotation
//! (the on-robot half of the report's text-to-motion path, §2), and references generated at run
//! time (`ik_reference`, an outside text-to-motion model), each checked by the library's rules
//! before it is kept.

use std::collections::VecDeque;

use abot_motions::library::{from_reference, IndexEntry};
use abot_msgs::abot_msgs::msg::MotionReference;
use abot_robot::RobotModel;

/// Generated references kept for `play` (the newest; a new one of the same name replaces it).
pub const MAX_GENERATED: usize = 8;
/// A reference's name is a short word, as a command's (`play --motion <name>`).
pub const MAX_NAME: usize = 64;
/// Frames a generated reference may have: 5 min at the 50 Hz decision rate.
pub const MAX_FRAMES: usize = 15_000;
/// Words that say nothing about which clip is meant.
const STOP_WORDS: &[&str] = &[
    "a", "an", "and", "the", "your", "its", "it", "his", "her", "my", "me", "to", "of", "with", "please", "do", "some",
    "then", "for", "at", "on", "in", "up", "back", "like", "robot", "dog",
];

#[derive(Debug, Clone)]
pub struct MotionCatalog {
    library: Vec<IndexEntry>,
    generated: VecDeque<MotionReference>,
    /// Generated references kept so far (the newest is the last of `generated`).
    added: u64,
    /// The share of a text's words a clip's annotation must hold to be picked (0..1].
    text_threshold: f64,
}

/// Lower-case word stems: alphanumeric runs, a plural or verb `s` dropped ("waves" → "wave").
fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(|w| {
            let w = w.to_lowercase();
            match w.strip_suffix('s') {
                Some(stem) if stem.len() >= 3 && !stem.ends_with('s') => stem.to_string(),
                _ => w,
            }
        })
        .collect()
}

impl MotionCatalog {
    pub fn new(library: Vec<IndexEntry>, text_threshold: f64) -> Result<Self, String> {
        if !(text_threshold.is_finite() && text_threshold > 0.0 && text_threshold <= 1.0) {
            return Err(format!("text_threshold: {text_threshold} (0 < t ≤ 1)"));
        }
        Ok(MotionCatalog { library, generated: VecDeque::new(), added: 0, text_threshold })
    }

    /// The library's clip names, then the generated references' names.
    pub fn names(&self) -> Vec<String> {
        self.library.iter().map(|e| e.name.clone()).chain(self.generated.iter().map(|r| r.name.clone())).collect()
    }

    pub fn knows(&self, name: &str) -> bool {
        !name.is_empty()
            && (self.library.iter().any(|e| e.name == name) || self.generated.iter().any(|r| r.name == name))
    }

    /// What to send the tracker for `name`: the whole generated reference, or a library clip's name.
    pub fn request(&self, name: &str) -> MotionReference {
        self.generated
            .iter()
            .find(|r| r.name == name)
            .cloned()
            .unwrap_or_else(|| MotionReference { name: name.to_string(), ..Default::default() })
    }

    /// Keeps a generated reference once it passes the library's checks; a library clip's name is
    /// not taken over.
    pub fn add_generated(&mut self, reference: MotionReference, robot: &RobotModel) -> Result<(), String> {
        if reference.name.is_empty() || reference.name.len() > MAX_NAME {
            return Err(format!("a reference name of {} bytes (1 to {MAX_NAME})", reference.name.len()));
        }
        if self.library.iter().any(|e| e.name == reference.name) {
            return Err(format!("reference `{}`: the name of a library clip", reference.name));
        }
        if reference.frames.len() > MAX_FRAMES {
            return Err(format!(
                "reference `{}`: {} frames (at most {MAX_FRAMES})",
                reference.name,
                reference.frames.len()
            ));
        }
        from_reference(&reference, robot)?;
        self.generated.retain(|r| r.name != reference.name);
        if self.generated.len() == MAX_GENERATED {
            self.generated.pop_front();
        }
        self.generated.push_back(reference);
        self.added += 1;
        Ok(())
    }

    /// How many generated references have been kept so far, and the newest.
    pub fn newest_generated(&self) -> (u64, Option<&MotionReference>) {
        (self.added, self.generated.back())
    }

    /// The library clip a free text asks for: the one whose name, annotation and tags hold the
    /// largest share of the text's words (words of its name break a tie), if that share reaches the
    /// threshold and no other clip holds as much.
    pub fn pick_by_text(&self, text: &str) -> Result<String, String> {
        let asked: Vec<String> = words(text).into_iter().filter(|w| !STOP_WORDS.contains(&w.as_str())).collect();
        if asked.is_empty() {
            return Err(format!("text `{text}` names no motion"));
        }
        let share = |known: &[String]| asked.iter().filter(|w| known.contains(w)).count() as f64 / asked.len() as f64;
        let mut scored: Vec<((f64, f64), &str)> = self
            .library
            .iter()
            .map(|e| {
                let all = words(&format!("{} {} {}", e.name, e.text, e.tags.join(" ")));
                ((share(&all), share(&words(&e.name))), e.name.as_str())
            })
            .collect();
        scored.sort_by(|a, b| b.0 .0.total_cmp(&a.0 .0).then(b.0 .1.total_cmp(&a.0 .1)));
        let Some(&(best, name)) = scored.first() else {
            return Err("no motion library configured".into());
        };
        if best.0 < self.text_threshold {
            return Err(format!(
                "text `{text}`: no clip matches well enough (best `{name}`, {:.0} % of the words, needs {:.0} %)",
                best.0 * 100.0,
                self.text_threshold * 100.0
            ));
        }
        let tied: Vec<&str> = scored.iter().filter(|(s, _)| *s == best).map(|(_, n)| *n).collect();
        if tied.len() > 1 {
            return Err(format!("text `{text}` matches {} equally: say which", tied.join(", ")));
        }
        Ok(name.to_string())
    }
}
