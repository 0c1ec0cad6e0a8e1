//! The arbiter's state graph as data, read from the launch YAML: states with the behaviour each
//! runs, the skills that move between them (with the states they are allowed from), where a
//! finished behaviour goes next, and where an e-stop leads. Code holds only the behaviours.

use std::collections::BTreeMap;

use serde::Deserialize;

/// A joint configuration given per joint kind, the same on every leg.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegPose {
    pub hip: f64,
    pub thigh: f64,
    pub calf: f64,
}

/// What a state does with the motors.
#[derive(Debug, Clone, PartialEq)]
pub enum Behavior {
    /// No stiffness, damping only: the safe way down and the rest state.
    Damping,
    /// Min-jerk from wherever the robot is to `pose` over `duration_s`, gravity feedforward
    /// blended in (towards the standing pose) or out (towards any other).
    MoveTo { pose: String, duration_s: f64 },
    /// Hold `pose` with gravity feedforward.
    Hold { pose: String },
}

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
    /// Where to go when the behaviour is done (move_to only).
    #[serde(default)]
    pub next: Option<String>,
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
            ] {
                if given && !allowed.contains(&name) {
                    return Err(format!("`{}` takes no `{name}`", self.behavior));
                }
            }
            Ok(())
        };
        match self.behavior.as_str() {
            "damping" => no_extra(&[]).map(|_| Behavior::Damping),
            "hold" => no_extra(&["pose"]).and_then(|_| Ok(Behavior::Hold { pose: pose()? })),
            "move_to" => {
                no_extra(&["pose", "duration_s", "next"])?;
                let duration_s = self.duration_s.ok_or("`move_to` needs `duration_s`")?;
                Ok(Behavior::MoveTo { pose: pose()?, duration_s })
            }
            other => Err(format!("unknown behavior `{other}` (damping, move_to, hold)")),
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
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSpec {
    pub initial: String,
    /// The state `/estop` forces; only `estop_reset_skill` leaves it.
    pub estop_state: String,
    pub estop_reset_skill: String,
    /// Named poses; `nominal` is the robot model's standing pose and need not be listed.
    #[serde(default)]
    pub poses: BTreeMap<String, LegPose>,
    pub states: BTreeMap<String, StateSpec>,
    pub skills: BTreeMap<String, SkillSpec>,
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
        if !self.skills.contains_key(&self.estop_reset_skill) {
            return Err(format!("estop_reset_skill `{}` is not a skill", self.estop_reset_skill));
        }
        for (name, spec) in &self.states {
            if let Some(next) = &spec.next {
                state(next, &format!("state `{name}`.next"))?;
            }
            match spec.behavior().map_err(|e| format!("state `{name}`: {e}"))? {
                Behavior::MoveTo { pose, duration_s } => {
                    self.pose_exists(&pose, name)?;
                    if !(duration_s.is_finite() && duration_s > 0.0) {
                        return Err(format!("state `{name}`: duration_s must be > 0"));
                    }
                }
                Behavior::Hold { pose } => self.pose_exists(&pose, name)?,
                Behavior::Damping => {}
            }
        }
        for (name, skill) in &self.skills {
            state(&skill.to, &format!("skill `{name}`.to"))?;
            for from in &skill.from {
                if from != "any" {
                    state(from, &format!("skill `{name}`.from"))?;
                }
            }
        }
        Ok(())
    }

    fn pose_exists(&self, pose: &str, state: &str) -> Result<(), String> {
        if pose == "nominal" || self.poses.contains_key(pose) {
            Ok(())
        } else {
            Err(format!("state `{state}` uses unknown pose `{pose}`"))
        }
    }
}
