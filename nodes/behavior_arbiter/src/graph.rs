//! The arbiter's state graph as data, read from the launch YAML: states with the behaviour each
//! runs, the skills that move between them (with the states they are allowed from), where a
//! finished behaviour goes next, and where an e-stop leads. Code holds only the behaviours.

use std::collections::BTreeMap;

use serde::Deserialize;

use abot_robot::profile::LegPose;

/// What a state does with the motors.
#[derive(Debug, Clone, PartialEq)]
pub enum Behavior {
    /// No stiffness, damping only: the safe way down and the rest state (optionally for
    /// `duration_s`, then `next`).
    Damping,
    /// Min-jerk from wherever the robot is to `pose` over `duration_s`, gravity feedforward
    /// blended in (towards the standing pose) or out (towards any other).
    MoveTo { pose: String, duration_s: f64 },
    /// Hold `pose` with gravity feedforward.
    Hold { pose: String },
    /// Forward the targets of a runner node (`/joint_targets/<runner>`).
    Runner { runner: String },
    /// Hold pose `low` on the legs of the side the robot tipped towards when the state was
    /// entered and `high` on the others (no gravity feedforward: the robot is falling).
    Sided { low: String, high: String },
    /// Step a walking robot to a stop with the arbiter's own trot (the locomotion `gait`, zero
    /// command, on the arbiter's estimate of the base), from the footprint and speed it has; then
    /// `next`, or after `duration_s` at the latest.
    Brake,
}

/// Entry guard: the state may be entered only with every joint within `tolerance_rad` of `pose`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NearPose {
    pub pose: String,
    pub tolerance_rad: f64,
}

/// Entry guard: the state may be entered only once the base has been still for `for_s`: its IMU
/// rate at most `max_rate_rad_s` and every joint slower than `max_joint_velocity` over that window.
/// (`play` 1.1 s after a stand from a 0.8 m/s walk, the robot still rocking, tipped it to 36° in
/// `abot soak`.)
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Still {
    pub max_rate_rad_s: f64,
    pub max_joint_velocity: f64,
    pub for_s: f64,
}

/// How long the arbiter keeps the robot's motion (IMU rate, fastest joint) for `Still`, s.
pub const STILL_HISTORY_S: f64 = 2.0;

/// One state as written in the YAML: `{behavior: move_to, pose: nominal, duration_s: 2.0, next: stand}`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpec {
    /// `damping`, `move_to` or `hold`.
    pub behavior: String,
    #[serde(default)]
    pub pose: Option<String>,
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Where to go when the behaviour is done (move_to, or damping or hold with a duration).
    #[serde(default)]
    pub next: Option<String>,
    /// The runner whose targets a `runner` state forwards.
    #[serde(default)]
    pub runner: Option<String>,
    /// Blend from the previous output into this state's over this window (min-jerk), s.
    #[serde(default)]
    pub blend_s: Option<f64>,
    /// Entry guard on the measured joints.
    #[serde(default)]
    pub enter_near: Option<NearPose>,
    /// Entry guard on the base's and the joints' motion.
    #[serde(default)]
    pub enter_still: Option<Still>,
    /// Safety gating while in the state: base tilt beyond this, or the runner's output older
    /// than `runner_stale_ms`, sends the robot to `on_fault`.
    #[serde(default)]
    pub max_tilt_deg: Option<f64>,
    #[serde(default)]
    pub runner_stale_ms: Option<f64>,
    #[serde(default)]
    pub on_fault: Option<String>,
    /// Where a sideways tilt beyond `max_tilt_deg` goes instead of `on_fault` (a robot tipping
    /// over is not helped by damping: see `abot eval locomotion --part faults`). A forward or
    /// backward tip (roll under `SIDEWAYS_MIN`), a NaN tilt and a stale runner with the robot not
    /// upright still go to `on_fault`.
    #[serde(default)]
    pub on_tilt: Option<String>,
    /// Where a runner state goes when only its runner's output went stale while the robot is
    /// upright (tilt under `upright_deg`, robot state fresh): e.g. `stand`, blended from the last
    /// output, or a `brake` that steps a walking robot to a stop first. A tilt fault, or a stale
    /// runner with the robot not upright, still goes to `on_fault`.
    #[serde(default)]
    pub on_stale: Option<String>,
    #[serde(default)]
    pub upright_deg: Option<f64>,
    /// A runner state's successor when its runner reports the requested motion done.
    #[serde(default)]
    pub next_when_done: Option<String>,
    /// Gravity feedforward of posture behaviours (off for folding a robot that may have fallen).
    #[serde(default = "yes")]
    pub feedforward: bool,
    /// `sided`: the poses of the low and the high side's legs.
    #[serde(default)]
    pub low: Option<String>,
    #[serde(default)]
    pub high: Option<String>,
}

fn yes() -> bool {
    true
}

impl StateSpec {
    /// The behaviour with its arguments, or what is wrong with them.
    pub fn behavior(&self) -> Result<Behavior, String> {
        let pose = || self.pose.clone().ok_or_else(|| format!("`{}` needs a `pose`", self.behavior));
        let no_extra = |allowed: &[&str]| {
            for (name, given) in [
                ("pose", self.pose.is_some()),
                ("duration_s", self.duration_s.is_some()),
                ("next", self.next.is_some()),
                ("runner", self.runner.is_some()),
            ] {
                if given && !allowed.contains(&name) {
                    return Err(format!("`{}` takes no `{name}`", self.behavior));
                }
            }
            Ok(())
        };
        match self.behavior.as_str() {
            "damping" => {
                no_extra(&["duration_s", "next"])?;
                if self.duration_s.is_some() != self.next.is_some() {
                    return Err("`damping` takes `duration_s` and `next` together".into());
                }
                Ok(Behavior::Damping)
            }
            "hold" => {
                no_extra(&["pose", "duration_s", "next"])?;
                if self.duration_s.is_some() != self.next.is_some() {
                    return Err("`hold` takes `duration_s` and `next` together".into());
                }
                Ok(Behavior::Hold { pose: pose()? })
            }
            "move_to" => {
                no_extra(&["pose", "duration_s", "next"])?;
                let duration_s = self.duration_s.ok_or("`move_to` needs `duration_s`")?;
                Ok(Behavior::MoveTo { pose: pose()?, duration_s })
            }
            "runner" => {
                no_extra(&["runner"])?;
                let runner = self.runner.clone().ok_or("`runner` needs a `runner`")?;
                Ok(Behavior::Runner { runner })
            }
            "sided" => {
                no_extra(&["duration_s", "next"])?;
                if self.duration_s.is_some() != self.next.is_some() {
                    return Err("`sided` takes `duration_s` and `next` together".into());
                }
                match (&self.low, &self.high) {
                    (Some(low), Some(high)) => Ok(Behavior::Sided { low: low.clone(), high: high.clone() }),
                    _ => Err("`sided` needs `low` and `high` poses".into()),
                }
            }
            "brake" => {
                no_extra(&["duration_s", "next"])?;
                if self.duration_s.is_none() || self.next.is_none() {
                    return Err("`brake` needs `duration_s` and `next`".into());
                }
                Ok(Behavior::Brake)
            }
            other => Err(format!("unknown behavior `{other}` (damping, move_to, hold, runner, sided, brake)")),
        }
    }
}

/// A skill of `/behavior/command`: the state it leads to and the states it may start from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillSpec {
    pub to: String,
    /// States the skill is accepted in; `[any]` for all (except the e-stop state).
    pub from: Vec<String>,
    /// Per starting state, a different target: `{tracking: stand}` blends straight to standing
    /// mid-clip instead of running the stand-up move, `{locomotion: brake}` steps to a stop first.
    #[serde(default)]
    pub routes: BTreeMap<String, String>,
    /// The skill plays a motion: the command's `motion` must name a clip of the library.
    #[serde(default)]
    pub motion: bool,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSpec {
    pub initial: String,
    /// The state `/estop` forces; only `estop_reset_skill` leaves it.
    pub estop_state: String,
    pub estop_reset_skill: String,
    /// Named poses beyond the robot profile's (`nominal`, `lying`, ...), which the arbiter adds.
    #[serde(default)]
    pub poses: BTreeMap<String, LegPose>,
    pub states: BTreeMap<String, StateSpec>,
    pub skills: BTreeMap<String, SkillSpec>,
    /// Nav2's contract: a fresh non-zero `/cmd_vel` applies this skill wherever the skill is
    /// allowed (e.g. `walk` from `stand`), as if it had been commanded. Absent: `/cmd_vel` never
    /// changes the state (robots that must not walk unasked).
    #[serde(default)]
    pub cmd_vel_skill: Option<String>,
    /// Where a restarted arbiter starts, from what the bridge reports it is doing (it has driven
    /// the motors before): still holding the last targets with the robot upright → `holding`;
    /// damping (or not upright) → `damping`. Absent, or on a fresh boot: `initial`.
    #[serde(default)]
    pub resume: Option<ResumeSpec>,
    /// The handshake (report §3.3.2): the skill that starts it and the states it runs in.
    #[serde(default)]
    pub interaction: Option<InteractionSpec>,
}

/// The states the handshake runs in (the graph's `interaction` section): walking up to the hand,
/// standing, and playing the reach.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InteractionSpec {
    /// The skill of `/behavior/command` that starts it.
    pub skill: String,
    pub approach: String,
    pub stand: String,
    pub track: String,
}

/// The states a restarted arbiter resumes in (see [`GraphSpec::resume`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResumeSpec {
    pub holding: String,
    pub damping: String,
}

impl GraphSpec {
    /// Every name the graph uses must exist; returns the first problem, naming it.
    pub fn validate(&self) -> Result<(), String> {
        let state = |name: &str, context: &str| {
            if self.states.contains_key(name) {
                Ok(())
            } else {
                Err(format!("{context} names unknown state `{name}`"))
            }
        };
        state(&self.initial, "initial")?;
        state(&self.estop_state, "estop_state")?;
        let Some(reset) = self.skills.get(&self.estop_reset_skill) else {
            return Err(format!("estop_reset_skill `{}` is not a skill", self.estop_reset_skill));
        };
        // The e-stop state damps, at once and for good: nothing may lead out of it but the reset.
        let estop = &self.states[&self.estop_state];
        if estop.behavior().ok() != Some(Behavior::Damping)
            || estop.blend_s.is_some()
            || estop.next.is_some()
            || estop.on_fault.is_some()
        {
            return Err(format!(
                "estop_state `{}` must be plain damping (no blend_s, next, duration_s or on_fault)",
                self.estop_state
            ));
        }
        if !reset.from.contains(&self.estop_state) {
            return Err(format!(
                "estop_reset_skill `{}` must be allowed from `{}`",
                self.estop_reset_skill, self.estop_state
            ));
        }
        // States entered without a command (start, end of a move, faults, the reset) are entered
        // without the entry checks, so they must not need them.
        let unguarded = |name: &str, context: &str| {
            let spec = &self.states[name];
            if spec.runner.is_some() || spec.enter_near.is_some() {
                return Err(format!("{context} `{name}` must not be a runner state or have enter_near"));
            }
            Ok(())
        };
        unguarded(&self.initial, "initial")?;
        state(&reset.to, "estop reset target")?;
        unguarded(&reset.to, "estop reset target")?;
        for (name, spec) in &self.states {
            if let Some(next) = &spec.next {
                state(next, &format!("state `{name}`.next"))?;
                unguarded(next, &format!("state `{name}`.next"))?;
            }
            if let Some(done) = &spec.next_when_done {
                state(done, &format!("state `{name}`.next_when_done"))?;
                unguarded(done, &format!("state `{name}`.next_when_done"))?;
                if spec.runner.is_none() {
                    return Err(format!("state `{name}`: next_when_done is for runner states"));
                }
            }
            if let Some(fault) = &spec.on_fault {
                state(fault, &format!("state `{name}`.on_fault"))?;
                unguarded(fault, &format!("state `{name}`.on_fault"))?;
                if fault == name {
                    return Err(format!("state `{name}`: on_fault must lead elsewhere"));
                }
            }
            if let Some(tilt) = &spec.on_tilt {
                state(tilt, &format!("state `{name}`.on_tilt"))?;
                unguarded(tilt, &format!("state `{name}`.on_tilt"))?;
                if tilt == name || spec.max_tilt_deg.is_none() {
                    return Err(format!("state `{name}`: on_tilt needs max_tilt_deg and must lead elsewhere"));
                }
            }
            if spec.on_stale.is_some() != spec.upright_deg.is_some() {
                return Err(format!("state `{name}`: on_stale and upright_deg go together"));
            }
            if let Some(target) = &spec.on_stale {
                state(target, &format!("state `{name}`.on_stale"))?;
                unguarded(target, &format!("state `{name}`.on_stale"))?;
                if target == name {
                    return Err(format!("state `{name}`: on_stale must lead elsewhere"));
                }
                if spec.runner_stale_ms.is_none() {
                    return Err(format!("state `{name}`: on_stale needs runner_stale_ms"));
                }
                if spec.upright_deg.zip(spec.max_tilt_deg).is_some_and(|(u, m)| u > m) {
                    return Err(format!("state `{name}`: upright_deg must not exceed max_tilt_deg"));
                }
            }
            let gated = spec.max_tilt_deg.is_some() || spec.runner_stale_ms.is_some();
            if gated != spec.on_fault.is_some() {
                return Err(format!("state `{name}`: max_tilt_deg / runner_stale_ms need on_fault, and the reverse"));
            }
            for (key, value) in [
                ("blend_s", spec.blend_s),
                ("max_tilt_deg", spec.max_tilt_deg),
                ("runner_stale_ms", spec.runner_stale_ms),
                ("upright_deg", spec.upright_deg),
                ("duration_s", spec.duration_s),
            ] {
                if value.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                    return Err(format!("state `{name}`: {key} must be > 0"));
                }
            }
            if let Some(still) = &spec.enter_still {
                let values = [still.max_rate_rad_s, still.max_joint_velocity, still.for_s];
                if !values.iter().all(|v| v.is_finite() && *v > 0.0) || still.for_s > STILL_HISTORY_S {
                    return Err(format!(
                        "state `{name}`: enter_still needs max_rate_rad_s, max_joint_velocity > 0 and 0 < for_s <= {STILL_HISTORY_S}"
                    ));
                }
            }
            if let Some(near) = &spec.enter_near {
                self.pose_exists(&near.pose, name)?;
                if !(near.tolerance_rad.is_finite() && near.tolerance_rad > 0.0) {
                    return Err(format!("state `{name}`: enter_near.tolerance_rad must be > 0"));
                }
            }
            match spec.behavior().map_err(|e| format!("state `{name}`: {e}"))? {
                Behavior::MoveTo { pose, .. } | Behavior::Hold { pose } => self.pose_exists(&pose, name)?,
                Behavior::Runner { runner } => {
                    if runner.is_empty() || !runner.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                        return Err(format!("state `{name}`: runner `{runner}` must be a plain name (a topic part)"));
                    }
                    if spec.runner_stale_ms.is_none() {
                        return Err(format!("state `{name}`: a runner state needs runner_stale_ms and on_fault"));
                    }
                }
                Behavior::Damping => {}
                Behavior::Brake => {
                    if spec.max_tilt_deg.is_none() || spec.on_fault.is_none() {
                        return Err(format!(
                            "state `{name}`: a brake (a walking robot) needs max_tilt_deg and on_fault"
                        ));
                    }
                }
                Behavior::Sided { low, high } => {
                    self.pose_exists(&low, name)?;
                    self.pose_exists(&high, name)?;
                }
            }
        }
        if let Some(resume) = &self.resume {
            for (key, name) in [("holding", &resume.holding), ("damping", &resume.damping)] {
                state(name, &format!("resume.{key}"))?;
                unguarded(name, &format!("resume.{key}"))?;
            }
        }
        if let Some(i) = &self.interaction {
            let Some(skill) = self.skills.get(&i.skill) else {
                return Err(format!("interaction.skill `{}` is not a skill", i.skill));
            };
            if skill.to != i.approach || skill.motion {
                return Err(format!(
                    "interaction.skill `{}` must lead to interaction.approach and play no motion",
                    i.skill
                ));
            }
            for (key, name, runner) in
                [("approach", &i.approach, true), ("stand", &i.stand, false), ("track", &i.track, true)]
            {
                state(name, &format!("interaction.{key}"))?;
                if self.states[name].runner.is_some() != runner {
                    let want = if runner { "a runner state" } else { "not a runner state" };
                    return Err(format!("interaction.{key} `{name}` must be {want}"));
                }
            }
        }
        if let Some(skill) = &self.cmd_vel_skill {
            let Some(spec) = self.skills.get(skill) else {
                return Err(format!("cmd_vel_skill `{skill}` is not a skill"));
            };
            if spec.motion || self.states[&spec.to].runner.is_none() {
                return Err(format!("cmd_vel_skill `{skill}` must lead to a runner state and play no motion"));
            }
        }
        for (name, skill) in &self.skills {
            state(&skill.to, &format!("skill `{name}`.to"))?;
            for from in &skill.from {
                if from != "any" {
                    state(from, &format!("skill `{name}`.from"))?;
                }
            }
            for (from, to) in &skill.routes {
                state(from, &format!("skill `{name}`.routes"))?;
                state(to, &format!("skill `{name}`.routes.{from}"))?;
                if !skill.from.iter().any(|f| f == from || f == "any") {
                    return Err(format!("skill `{name}`: routes.{from} but `{from}` is not in `from`"));
                }
            }
        }
        Ok(())
    }

    /// The runners the graph forwards, each once.
    pub fn runners(&self) -> Vec<String> {
        let mut out: Vec<String> = self.states.values().filter_map(|s| s.runner.clone()).collect();
        out.sort();
        out.dedup();
        out
    }

    fn pose_exists(&self, pose: &str, state: &str) -> Result<(), String> {
        if self.poses.contains_key(pose) {
            Ok(())
        } else {
            Err(format!("state `{state}` uses unknown pose `{pose}`"))
        }
    }
}
