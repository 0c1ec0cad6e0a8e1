//! The data engine in miniature (report §2): a seeded procedural generator of clips for training
//! and testing the learned tracker, beyond the twelve of the curated library. A clip is one to
//! three segments — a held body pose, a rhythmic one, or a front paw lifted and waved or held out —
//! of random base shifts and rotations, each from standing back to standing, built by the same
//! keyframe + whole-body IK authoring and static-feasibility check as the library
//! ([`crate::authoring::build`]). Its language annotation is made from the parameters that made it
//! ("crouches low, then turns its body left and right 3 times"). What the physics says of a clip
//! (the report's physical-validation filter: kept only if the teacher completes it in the sim) is
//! the training side's to decide (`policies/train/data_engine.py`).

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::authoring::{key, with_foot, ClipSpec, Key, FL, FR, STAND};

/// One part of a body pose: a base shift (m) and rotation (roll, pitch, yaw; rad) off standing,
/// with the words that say it, and whether its mirror image (the sign flipped) says the opposite.
#[derive(Debug, Clone)]
struct Part {
    shift: [f64; 3],
    rpy: [f64; 3],
    words: String,
    mirror: Option<String>,
    kind: &'static str,
}

fn sign(rng: &mut StdRng) -> f64 {
    if rng.random_bool(0.5) {
        1.0
    } else {
        -1.0
    }
}

fn side(s: f64, positive: &str, negative: &str) -> String {
    (if s > 0.0 { positive } else { negative }).to_string()
}

/// A random part of kind `k` (0..7).
fn part(rng: &mut StdRng, k: usize) -> Part {
    let s = sign(rng);
    let (mut shift, mut rpy) = ([0.0; 3], [0.0; 3]);
    let (words, mirror, kind) = match k {
        0 => {
            shift[0] = s * rng.random_range(0.02..0.05);
            let w = |s: f64| format!("shifts its weight {}", side(s, "forward", "back"));
            (w(s), Some(w(-s)), "shift")
        }
        1 => {
            shift[1] = s * rng.random_range(0.02..0.04);
            let w = |s: f64| format!("shifts its weight to the {}", side(s, "left", "right"));
            (w(s), Some(w(-s)), "shift")
        }
        2 => {
            shift[2] = -rng.random_range(0.03..0.11);
            let low = shift[2] < -0.07;
            ((if low { "crouches low" } else { "crouches a little" }).to_string(), None, "crouch")
        }
        3 => {
            rpy[0] = s * rng.random_range(0.06..0.18);
            shift[1] = -s * rng.random_range(0.0..0.02);
            // Positive roll lowers the right side.
            let w = |s: f64| format!("tilts its body to the {}", side(s, "right", "left"));
            (w(s), Some(w(-s)), "roll")
        }
        4 => {
            rpy[1] = s * rng.random_range(0.08..0.3);
            shift[2] = -rng.random_range(0.0..0.04);
            // Positive pitch lowers the chest.
            let w = |s: f64| side(s, "dips its chest", "raises its chest");
            (w(s), Some(w(-s)), "pitch")
        }
        5 => {
            rpy[2] = s * rng.random_range(0.1..0.35);
            let w = |s: f64| format!("turns its body {}", side(s, "left", "right"));
            (w(s), Some(w(-s)), "yaw")
        }
        _ => {
            rpy[1] = -s.abs() * rng.random_range(0.08..0.2);
            rpy[2] = s * rng.random_range(0.1..0.25);
            let w = |s: f64| format!("looks up to the {}", side(s, "left", "right"));
            (w(s), Some(w(-s)), "look")
        }
    };
    Part { shift, rpy, words, mirror, kind }
}

/// One or two parts of different kinds, added.
fn pose(rng: &mut StdRng) -> Part {
    let first = rng.random_range(0..7);
    let mut p = part(rng, first);
    if rng.random_bool(0.4) {
        let second = (first + rng.random_range(1..7)) % 7;
        let q = part(rng, second);
        for i in 0..3 {
            p.shift[i] += q.shift[i];
            p.rpy[i] += q.rpy[i];
        }
        p.words = format!("{} and {}", p.words, q.words);
        p.mirror = p.mirror.zip(q.mirror).map(|(a, b)| format!("{a} and {b}"));
        p.kind = if p.kind == q.kind { p.kind } else { "combined" };
    }
    p
}

fn neg(v: [f64; 3]) -> [f64; 3] {
    v.map(|x| -x)
}

/// A front paw lifted, waved or held out, on the weight shifted over the other three feet (the
/// library's wave and handshake, with random reach and swings); from standing back to standing.
fn paw(rng: &mut StdRng, keys: &mut Vec<Key>, mut t: f64) -> (f64, String) {
    let leg = if rng.random_bool(0.5) { FL } else { FR };
    let s = if leg == FL { 1.0 } else { -1.0 };
    let shifted = [-rng.random_range(0.04..0.05), -s * rng.random_range(0.03..0.04), -rng.random_range(0.01..0.03)];
    let lean = [-s * rng.random_range(0.06..0.09), -rng.random_range(0.03..0.06), 0.0];
    let up = [rng.random_range(0.05..0.13), s * rng.random_range(0.0..0.03), rng.random_range(0.09..0.16)];
    t += rng.random_range(0.9..1.2);
    keys.push(key(t, shifted, lean));
    t += rng.random_range(0.6..0.9);
    keys.push(with_foot(key(t, shifted, lean), leg, up));
    let swings: u32 = rng.random_range(0..4);
    let (axis, amplitude) = if rng.random_bool(0.5) { (1, s * 0.06) } else { (2, -0.03) };
    let amplitude = amplitude * rng.random_range(0.5..1.0);
    let half = rng.random_range(0.35..0.55);
    for i in 0..swings {
        t += half;
        let mut foot = up;
        if i % 2 == 0 {
            foot[axis] += amplitude;
        }
        keys.push(with_foot(key(t, shifted, lean), leg, foot));
    }
    if swings % 2 == 1 {
        t += half;
        keys.push(with_foot(key(t, shifted, lean), leg, up));
    }
    t += rng.random_range(0.5..0.8);
    keys.push(key(t, shifted, lean));
    t += rng.random_range(0.9..1.2);
    keys.push(key(t, STAND, STAND));
    let name = if leg == FL { "front-left" } else { "front-right" };
    let what = match (swings, axis) {
        (0, _) => format!("holds out its {name} paw"),
        (_, 1) => format!("lifts its {name} paw and waves it {}", times(swings)),
        _ => format!("lifts its {name} paw and shakes it {}", times(swings)),
    };
    (t, what)
}

fn times(n: u32) -> String {
    match n {
        1 => "once".into(),
        2 => "twice".into(),
        _ => format!("{n} times"),
    }
}

/// Candidate `index` of the generator seeded with `seed`: deterministic, each from its own stream.
pub fn candidate(seed: u64, index: u64) -> ClipSpec {
    let mut rng = StdRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index);
    let mut keys = vec![key(0.0, STAND, STAND)];
    let mut t = 0.0;
    let mut said = Vec::new();
    let mut tags = vec!["procedural".to_string()];
    let mut pawed = false;
    let segments = rng.random_range(1..=3);
    for _ in 0..segments {
        let choice = rng.random_range(0..10);
        if choice < 2 && !pawed {
            // A paw starts and ends standing.
            if keys.last().is_some_and(|k| k.base.shift != STAND || k.base.rpy != STAND) {
                t += rng.random_range(0.8..1.2);
                keys.push(key(t, STAND, STAND));
            }
            let (end, words) = paw(&mut rng, &mut keys, t);
            t = end;
            said.push(words);
            tags.push("three_legs".into());
            pawed = true;
        } else if choice < 6 {
            let p = pose(&mut rng);
            t += rng.random_range(0.7..1.4);
            keys.push(key(t, p.shift, p.rpy));
            t += rng.random_range(0.2..0.8);
            keys.push(key(t, p.shift, p.rpy));
            said.push(p.words);
            tags.push(p.kind.into());
        } else {
            let p = pose(&mut rng);
            let beats: u32 = rng.random_range(2..=4);
            let half = rng.random_range(0.4..0.7);
            for beat in 0..beats {
                t += if beat == 0 { rng.random_range(0.6..1.0) } else { half };
                let (shift, rpy) = match (&p.mirror, beat % 2) {
                    (_, 0) => (p.shift, p.rpy),
                    (Some(_), _) => (neg(p.shift), neg(p.rpy)),
                    (None, _) => (STAND, STAND),
                };
                keys.push(key(t, shift, rpy));
            }
            said.push(match &p.mirror {
                Some(m) => format!("{} and then {}, {} in all", p.words, m, times(beats)),
                None => format!("{} and comes back up, {} in all", p.words, times(beats)),
            });
            tags.push("rhythmic".into());
            tags.push(p.kind.into());
        }
    }
    if keys.last().is_some_and(|k| k.base.shift != STAND || k.base.rpy != STAND) {
        t += rng.random_range(0.8..1.4);
        keys.push(key(t, STAND, STAND));
    }
    tags.dedup();
    ClipSpec { name: format!("proc_{seed}_{index:04}"), text: said.join(", then "), tags, keys }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::authoring::build;
    use abot_robot::RobotModel;

    #[test]
    fn candidates_are_reproducible_start_and_end_standing_and_most_are_feasible() {
        let robot = RobotModel::tutu();
        let mut feasible = 0;
        for index in 0..40 {
            let (a, b) = (candidate(7, index), candidate(7, index));
            assert_eq!(a.keys, b.keys, "not reproducible");
            assert_eq!(a.text, b.text);
            assert!(!a.text.is_empty() && a.tags[0] == "procedural");
            let (first, last) = (&a.keys[0], a.keys.last().unwrap());
            assert_eq!((first.t, first.base.shift, first.base.rpy), (0.0, STAND, STAND));
            assert_eq!((last.base.shift, last.base.rpy, last.feet), (STAND, STAND, [None; 4]));
            assert!(a.keys.windows(2).all(|w| w[1].t > w[0].t), "{}: keys out of order", a.name);
            if build(&a, &robot, 50.0).is_ok() {
                feasible += 1;
            }
        }
        assert_ne!(candidate(7, 0).keys, candidate(8, 0).keys, "the seed changes nothing");
        assert!(feasible >= 28, "only {feasible} of 40 candidates are feasible");
    }
}
