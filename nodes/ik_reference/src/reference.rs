//! From a solved reach pose to a playable reference (report §3.3.2: "a front-leg reaching trajectory
//! from the standing pose to the hand-shaking pose and back"): shift the weight onto the support
//! feet (to a pose solved with all four feet down and the CoM over the three), reach while the base
//! moves on to the reach pose, hold, retract, shift back — min-jerk in time, every support foot
//! planted on its spot at every frame by the analytic leg IK, the CoM over the support throughout.

use abot_robot::{min_jerk, support_margin};
use nalgebra::{Isometry3, Translation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::solver::{Solution, WholeBodyIk};

/// The smallest distance the CoM keeps inside the support polygon on every frame, m (the clip
/// authoring's margin).
pub const SUPPORT_MARGIN: f64 = 0.01;

/// Durations of the segments, s, and the foot's lift off the ground on its way to the hand, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    pub shift_s: f64,
    pub reach_s: f64,
    pub hold_s: f64,
    pub lift_m: f64,
}

impl Default for Timing {
    fn default() -> Self {
        // The starter library's shake_hand: 1 s weight shift, 0.8 s to lift the paw.
        Timing { shift_s: 1.0, reach_s: 1.0, hold_s: 3.0, lift_m: 0.04 }
    }
}

impl Timing {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v, least) in
            [("shift_s", self.shift_s, 0.2), ("reach_s", self.reach_s, 0.2), ("hold_s", self.hold_s, 0.0)]
        {
            if !(v.is_finite() && v >= least) {
                return Err(format!("timing.{name}: {v} s (at least {least} s)"));
            }
        }
        if !(self.lift_m.is_finite() && (0.0..=0.2).contains(&self.lift_m)) {
            return Err(format!("timing.lift_m: {} m (0 to 0.2 m)", self.lift_m));
        }
        Ok(())
    }

    pub fn hold_start(&self) -> f64 {
        self.shift_s + self.reach_s
    }

    pub fn hold_end(&self) -> f64 {
        self.hold_start() + self.hold_s
    }

    pub fn duration(&self) -> f64 {
        self.hold_end() + self.reach_s + self.shift_s
    }
}

/// One frame of a reference: world ← base and the joint angles (URDF order).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub root: Isometry3<f64>,
    pub q: Vec<f64>,
}

fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(a.translation.vector.lerp(&b.translation.vector, s)),
        a.rotation.slerp(&b.rotation, s),
    )
}

/// Where the reach is at time `t`: the fraction of the weight shift, and of the way out to the hand
/// (None: the active foot planted, 0 planted, 1 at the hand).
fn phase(timing: &Timing, t: f64) -> (f64, Option<f64>) {
    let out = timing.hold_end() + timing.reach_s;
    if t < timing.shift_s {
        (min_jerk(t / timing.shift_s).0, None)
    } else if t < timing.hold_start() {
        (1.0, Some(min_jerk((t - timing.shift_s) / timing.reach_s).0))
    } else if t <= timing.hold_end() {
        (1.0, Some(1.0))
    } else if t < out {
        (1.0, Some(1.0 - min_jerk((t - timing.hold_end()) / timing.reach_s).0))
    } else {
        (1.0 - min_jerk((t - out) / timing.shift_s).0, None)
    }
}

/// The reference for `solution` (the active `leg` at the hand) at `fps`: frames from standing to
/// standing, through `shifted` (the weight on the support feet, the active foot still down). Fails,
/// naming the time, if a frame would leave a joint limit or put the CoM off its support.
pub fn reach_reference(
    ik: &WholeBodyIk,
    leg: usize,
    shifted: &Solution,
    solution: &Solution,
    timing: &Timing,
    fps: f64,
) -> Result<Vec<Frame>, String> {
    let hold = solution.com_margin;
    if hold < SUPPORT_MARGIN {
        return Err(format!(
            "the CoM is {:.1} mm inside the support triangle at the hold, less than {:.0} mm",
            hold * 1e3,
            SUPPORT_MARGIN * 1e3
        ));
    }
    let robot = ik.robot();
    let planted = ik.planted();
    let frames = (timing.duration() * fps).round() as usize;
    let mut out = Vec::with_capacity(frames + 1);
    for k in 0..=frames {
        let t = k as f64 / fps;
        let (shift, reach) = phase(timing, t);
        let root = match reach {
            None => interpolate(ik.standing_root(), &shifted.root, shift),
            Some(s) => interpolate(&shifted.root, &solution.root, s),
        };
        let mut q = solution.q.clone();
        if reach == Some(1.0) {
            out.push(Frame { root, q });
            continue;
        }
        let mut support = Vec::with_capacity(4);
        for (l, spot) in planted.iter().enumerate() {
            let foot = match reach {
                Some(s) if l == leg => {
                    // Out along the line to the hand, lifted off the ground on the way.
                    let lift = timing.lift_m * (std::f64::consts::PI * s).sin();
                    spot + (solution.foot - spot) * s + Vector3::z() * lift
                }
                _ => {
                    support.push(spot.xy());
                    *spot
                }
            };
            let in_base = root.inverse_transform_point(&foot.into()).coords;
            let angles = robot.leg_ik(l, &in_base).map_err(|e| format!("at {t:.2} s: {e}"))?;
            for (i, &j) in robot.legs()[l].joints.iter().enumerate() {
                q[j] = angles[i];
            }
        }
        let com = root.transform_point(&robot.center_of_mass(&q).map_err(|e| e.to_string())?.into()).coords;
        check_support(&support, com.xy(), t)?;
        out.push(Frame { root, q });
    }
    Ok(out)
}

fn check_support(support: &[Vector2<f64>], com: Vector2<f64>, t: f64) -> Result<(), String> {
    let margin = support_margin(support, com);
    if margin < SUPPORT_MARGIN {
        return Err(format!(
            "at {t:.2} s the CoM is {:.1} mm inside the support of {} planted feet, less than {:.0} mm",
            margin * 1e3,
            support.len(),
            SUPPORT_MARGIN * 1e3
        ));
    }
    Ok(())
}
