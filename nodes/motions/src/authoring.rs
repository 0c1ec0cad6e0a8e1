//! The project's own clip authoring: base-pose keyframes and, for a lifted leg, foot keyframes,
//! eased with min-jerk; whole-body IK from the robot crate puts every planted foot back on its spot
//! on the ground at every frame (floating base given, analytic leg IK per foot). Each clip is
//! checked for static feasibility: the CoM stays over the support polygon of the planted feet.

use abot_robot::{min_jerk, support_margin, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};

use crate::library::Frame;

/// The base relative to standing: shift (m) and roll, pitch, yaw (rad).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BasePose {
    pub shift: [f64; 3],
    pub rpy: [f64; 3],
}

/// One keyframe: the base pose and, per leg (model order FL, FR, RL, RR), the foot's offset from
/// its planted spot in the world (None: planted).
#[derive(Debug, Clone, PartialEq)]
pub struct Key {
    pub t: f64,
    pub base: BasePose,
    pub feet: [Option<[f64; 3]>; 4],
}

#[derive(Debug, Clone)]
pub struct ClipSpec {
    pub name: String,
    /// The language annotation (what a `text` command is matched against).
    pub text: String,
    pub tags: Vec<String>,
    pub keys: Vec<Key>,
}

fn spec(name: &str, text: &str, tags: &[&str], keys: Vec<Key>) -> ClipSpec {
    ClipSpec { name: name.into(), text: text.into(), tags: tags.iter().map(|t| t.to_string()).collect(), keys }
}

/// Smallest distance the CoM must keep inside the support polygon, m.
pub const SUPPORT_MARGIN: f64 = 0.01;

fn lerp3(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * s)
}

/// The eased key at time t.
fn key_at(keys: &[Key], t: f64) -> (BasePose, [[f64; 3]; 4], [bool; 4]) {
    let k = keys.iter().rposition(|k| k.t <= t).unwrap_or(0);
    let (a, b) = (&keys[k], &keys[(k + 1).min(keys.len() - 1)]);
    let s = if b.t > a.t { min_jerk((t - a.t) / (b.t - a.t)).0 } else { 0.0 };
    let base = BasePose { shift: lerp3(a.base.shift, b.base.shift, s), rpy: lerp3(a.base.rpy, b.base.rpy, s) };
    let feet = std::array::from_fn(|leg| lerp3(a.feet[leg].unwrap_or_default(), b.feet[leg].unwrap_or_default(), s));
    // A foot carries weight only when it is planted at both ends of the segment.
    let planted = std::array::from_fn(|leg| a.feet[leg].is_none() && b.feet[leg].is_none());
    (base, feet, planted)
}

/// Whether `p` is inside the convex polygon `poly` by at least `margin`.
fn inside(poly: &[Vector2<f64>], p: Vector2<f64>, margin: f64) -> bool {
    support_margin(poly, p) >= margin
}

/// Builds a clip's frames at `fps`, with IK and the static-feasibility check.
pub fn build(spec: &ClipSpec, robot: &RobotModel, fps: f64) -> Result<Vec<Frame>, String> {
    let (height, planted) = robot.standing();
    let end = spec.keys.last().map_or(0.0, |k| k.t);
    let frames = (end * fps).round() as usize;
    let mut out = Vec::with_capacity(frames + 1);
    for k in 0..=frames {
        let t = k as f64 / fps;
        let (base, feet, stance) = key_at(&spec.keys, t);
        let rotation = UnitQuaternion::from_euler_angles(base.rpy[0], base.rpy[1], base.rpy[2]);
        let root =
            Isometry3::from_parts(Translation3::new(base.shift[0], base.shift[1], height + base.shift[2]), rotation);
        let mut q = robot.nominal_pose();
        let mut support = Vec::new();
        for (leg_index, leg) in robot.legs().iter().enumerate() {
            let target = planted[leg_index] + Vector3::from(feet[leg_index]);
            // The leg IK works on foot centres; the planted spot is the centre a radius up.
            let in_base = root.inverse_transform_point(&target.into()).coords;
            let angles = robot.leg_ik(leg_index, &in_base).map_err(|e| format!("`{}` at {t:.2} s: {e}", spec.name))?;
            for (i, &j) in leg.joints.iter().enumerate() {
                q[j] = angles[i];
            }
            if stance[leg_index] {
                support.push(target.xy());
            }
        }
        let com = root.transform_point(&robot.center_of_mass(&q).map_err(|e| e.to_string())?.into()).coords;
        if !inside(&support, com.xy(), SUPPORT_MARGIN) {
            return Err(format!(
                "`{}` at {t:.2} s: the CoM ({:.3}, {:.3}) is not {SUPPORT_MARGIN} m inside the support of {} planted feet",
                spec.name,
                com.x,
                com.y,
                support.len()
            ));
        }
        out.push(Frame { root, q });
    }
    Ok(out)
}

pub(crate) fn key(t: f64, shift: [f64; 3], rpy: [f64; 3]) -> Key {
    Key { t, base: BasePose { shift, rpy }, feet: [None; 4] }
}

pub(crate) fn with_foot(mut k: Key, leg: usize, offset: [f64; 3]) -> Key {
    k.feet[leg] = Some(offset);
    k
}

pub(crate) const STAND: [f64; 3] = [0.0; 3];
pub(crate) const FL: usize = 0;
pub(crate) const FR: usize = 1;

/// A front leg lifted and waved (or held out for a handshake), weight shifted onto the other three.
fn front_leg_clip(leg: usize, shake: bool) -> Vec<Key> {
    let side = if leg == FL { 1.0 } else { -1.0 };
    // Shift back and away from the lifted foot so the CoM sits inside the other three.
    let shifted = [-0.045, -0.035 * side, -0.02];
    let lean = [-0.08 * side, -0.05, 0.0];
    let mut keys = vec![key(0.0, STAND, STAND), key(1.0, shifted, lean)];
    let up = if shake { [0.13, 0.0, 0.12] } else { [0.08, 0.02 * side, 0.16] };
    keys.push(with_foot(key(1.8, shifted, lean), leg, up));
    let mut t = 1.8;
    for i in 0..if shake { 4 } else { 3 } {
        t += if shake { 0.4 } else { 0.5 };
        let swing = if shake {
            [up[0], up[1], up[2] + if i % 2 == 0 { -0.03 } else { 0.0 }]
        } else {
            [up[0], up[1] + if i % 2 == 0 { 0.06 * side } else { 0.0 }, up[2]]
        };
        keys.push(with_foot(key(t, shifted, lean), leg, swing));
    }
    keys.push(with_foot(key(t + 0.5, shifted, lean), leg, up));
    keys.push(key(t + 1.3, shifted, lean));
    keys.push(key(t + 2.3, STAND, STAND));
    keys
}

/// The starter library (12 clips), all starting and ending in the standing pose.
pub fn starter_library() -> Vec<ClipSpec> {
    let sit_pose = ([-0.05, 0.0, -0.07], [0.0, -0.32, 0.0]);
    vec![
        spec(
            "sit",
            "sits down on its haunches, front legs straight, stays a moment, and stands back up",
            &["posture", "slow"],
            vec![
                key(0.0, STAND, STAND),
                key(2.0, sit_pose.0, sit_pose.1),
                key(3.5, sit_pose.0, sit_pose.1),
                key(5.5, STAND, STAND),
            ],
        ),
        spec(
            "nod",
            "nods twice",
            &["greeting", "expressive"],
            vec![
                key(0.0, STAND, STAND),
                key(0.5, [0.0, 0.0, -0.01], [0.0, 0.15, 0.0]),
                key(1.0, STAND, [0.0, -0.05, 0.0]),
                key(1.5, [0.0, 0.0, -0.01], [0.0, 0.15, 0.0]),
                key(2.2, STAND, STAND),
            ],
        ),
        spec(
            "lie_down",
            "lowers its body close to the ground and rests, then gets up",
            &["posture", "slow"],
            vec![
                key(0.0, STAND, STAND),
                key(2.0, [0.0, 0.0, -0.12], STAND),
                key(3.0, [0.0, 0.0, -0.12], STAND),
                key(5.0, STAND, STAND),
            ],
        ),
        spec(
            "bow",
            "bows: chest down and forward, then back up",
            &["greeting", "expressive"],
            vec![
                key(0.0, STAND, STAND),
                key(1.2, [-0.02, 0.0, -0.04], [0.0, 0.3, 0.0]),
                key(2.0, [-0.02, 0.0, -0.04], [0.0, 0.3, 0.0]),
                key(3.2, STAND, STAND),
            ],
        ),
        spec(
            "stretch",
            "stretches: pushes its chest down and back like a play bow, then shifts forward",
            &["expressive", "slow"],
            vec![
                key(0.0, STAND, STAND),
                key(1.5, [-0.06, 0.0, -0.06], [0.0, 0.32, 0.0]),
                key(2.5, [-0.06, 0.0, -0.06], [0.0, 0.32, 0.0]),
                key(3.5, [0.04, 0.0, -0.02], [0.0, -0.1, 0.0]),
                key(4.5, STAND, STAND),
            ],
        ),
        spec(
            "look_around",
            "looks left, right and up with its body, feet fixed",
            &["expressive", "body_pose"],
            vec![
                key(0.0, STAND, STAND),
                key(1.0, STAND, [0.0, 0.0, 0.3]),
                key(2.2, STAND, [0.0, 0.0, -0.3]),
                key(3.2, STAND, [0.0, -0.2, 0.0]),
                key(4.2, STAND, STAND),
            ],
        ),
        spec(
            "sway",
            "sways its body side to side",
            &["expressive", "rhythmic"],
            vec![
                key(0.0, STAND, STAND),
                key(0.8, [0.0, 0.04, 0.0], [0.12, 0.0, 0.0]),
                key(1.6, [0.0, -0.04, 0.0], [-0.12, 0.0, 0.0]),
                key(2.4, [0.0, 0.04, 0.0], [0.12, 0.0, 0.0]),
                key(3.2, [0.0, -0.04, 0.0], [-0.12, 0.0, 0.0]),
                key(4.0, STAND, STAND),
            ],
        ),
        spec(
            "wave_front_left",
            "lifts its front-left paw and waves",
            &["greeting", "three_legs"],
            front_leg_clip(FL, false),
        ),
        spec(
            "wave_front_right",
            "lifts its front-right paw and waves",
            &["greeting", "three_legs"],
            front_leg_clip(FR, false),
        ),
        spec(
            "shake_hand",
            "holds out its front-right paw for a handshake, shakes, and puts it back",
            &["interaction", "three_legs"],
            front_leg_clip(FR, true),
        ),
        spec(
            "push_up",
            "does three push-ups with its front legs",
            &["exercise", "rhythmic"],
            vec![
                key(0.0, STAND, STAND),
                key(0.8, [0.0, 0.0, -0.05], [0.0, 0.15, 0.0]),
                key(1.5, STAND, STAND),
                key(2.3, [0.0, 0.0, -0.05], [0.0, 0.15, 0.0]),
                key(3.0, STAND, STAND),
                key(3.8, [0.0, 0.0, -0.05], [0.0, 0.15, 0.0]),
                key(4.5, STAND, STAND),
            ],
        ),
        spec("tail_wag", "wags its rear like a happy dog", &["expressive", "rhythmic"], {
            let mut keys = vec![key(0.0, STAND, STAND)];
            for i in 0..6 {
                let side = if i % 2 == 0 { 1.0 } else { -1.0 };
                keys.push(key(0.6 + 0.35 * i as f64, [0.0, 0.02 * side, 0.0], [0.0, 0.0, 0.12 * side]));
            }
            keys.push(key(0.6 + 0.35 * 6.0, STAND, STAND));
            keys
        }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_support_polygon_test_knows_inside_from_outside() {
        let square =
            [Vector2::new(1.0, 1.0), Vector2::new(-1.0, 1.0), Vector2::new(-1.0, -1.0), Vector2::new(1.0, -1.0)];
        assert!(inside(&square, Vector2::new(0.5, -0.5), 0.1));
        assert!(!inside(&square, Vector2::new(0.95, 0.0), 0.1));
        let triangle = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0)];
        assert!(inside(&triangle, Vector2::new(0.2, 0.2), 0.05));
        assert!(!inside(&triangle, Vector2::new(0.6, 0.6), 0.0));
    }

    #[test]
    fn every_starter_clip_keeps_planted_feet_on_their_spots_and_the_com_over_them() {
        let robot = RobotModel::tutu();
        let (_, planted) = robot.standing();
        for spec in starter_library() {
            let frames = build(&spec, &robot, 50.0).unwrap();
            for (k, frame) in frames.iter().enumerate() {
                let t = k as f64 / 50.0;
                let (_, _, stance) = key_at(&spec.keys, t);
                let feet = crate::library::feet_in_world(&robot, frame);
                for leg in 0..4 {
                    if stance[leg] {
                        assert!((feet[leg] - planted[leg]).norm() < 1e-9, "{} leg {leg} slid at {t}", spec.name);
                    }
                }
            }
            // Starts and ends standing.
            assert!(
                (frames[0].q.iter().zip(robot.nominal_pose()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)) < 1e-6
            );
            let last = frames.last().unwrap();
            assert!(last.q.iter().zip(robot.nominal_pose()).all(|(a, b)| (a - b).abs() < 1e-6), "{}", spec.name);
        }
    }

    #[test]
    fn an_infeasible_pose_is_refused_naming_the_clip_and_time() {
        let robot = RobotModel::tutu();
        // The front-left paw lifted without shifting the weight first.
        let spec = spec(
            "bad_wave",
            "",
            &[],
            vec![key(0.0, STAND, STAND), with_foot(key(1.0, STAND, STAND), FL, [0.0, 0.0, 0.1])],
        );
        let error = build(&spec, &robot, 50.0).unwrap_err();
        assert!(error.contains("`bad_wave`") && error.contains("support of 3 planted feet"), "{error}");
    }
}
