//! Goals (`/goal_pose`, report §3.3.2's approach law) and `/cmd_vel` taking the robot walking
//! (the graph's `cmd_vel_skill`).

use super::*;

impl ArbiterCore {
    pub fn goal(&self) -> Option<&Goal> {
        self.goal.as_ref()
    }

    pub(crate) fn drop_goal(&mut self) {
        if self.goal.take().is_some() {
            self.goal_dropped = true;
        }
    }

    /// Takes a new goal: converts it to the odometry frame and starts walking towards it.
    pub(crate) fn apply_goal(&mut self, goal: PoseStamped, now: Nanos) {
        self.last_command = "goal_pose".into();
        self.commands_applied = self.commands_applied.wrapping_add(1);
        self.changed = true;
        let walk = self.config.goal_skill.clone();
        let frames = GoalFrames { frames: &self.config.frames, root: self.model.root_link(), tf: &self.tf };
        let verdict = Goal::from_pose(&goal, self.odometry.as_ref(), &frames, &self.config.approach).and_then(|g| {
            let walking_to = self.graph.skills.get(&walk).map(|s| s.to.clone());
            if self.runner_of(&self.state).is_some() && walking_to.as_deref() == Some(self.state.as_str()) {
                return Ok(g);
            }
            // Not walking yet: walk first, by the graph's own rules.
            let command = BehaviorCommand { skill: walk.clone(), ..Default::default() };
            self.apply(&command, now);
            self.last_command = "goal_pose".into();
            if self.last_accepted {
                Ok(g)
            } else {
                Err(format!("cannot walk to the goal: {}", self.reason))
            }
        });
        match verdict {
            Ok(goal) => {
                self.last_accepted = true;
                self.reason = format!("approaching goal ({:.2}, {:.2}) in `odom`", goal.x, goal.y);
                self.goal = Some(goal);
            }
            Err(reason) => {
                self.last_accepted = false;
                self.reason = reason;
            }
        }
        self.answer = Some(("goal_pose".into(), self.last_accepted, self.reason.clone()));
    }

    /// Nav2's contract: a fresh `/cmd_vel` applies `cmd_vel_skill` where it is allowed. Not an
    /// operator command: elsewhere it is ignored silently (a planner streams at 10-20 Hz), and a
    /// refused entry is reported once per reason, not every tick.
    pub(crate) fn apply_cmd_vel(&mut self, now: Nanos) {
        let Some(skill) = self.graph.cmd_vel_skill.clone() else { return };
        let Some(spec) = self.graph.skills.get(&skill) else { return };
        // Only from a settled state: not while blending into it (e.g. the last 0.5 s of a stand-up).
        if self.estop_latched || self.blend.is_some() || !spec.from.iter().any(|f| f == &self.state) {
            return;
        }
        let to = spec.routes.get(&self.state).unwrap_or(&spec.to).clone();
        if to == self.state {
            return;
        }
        match self.entry_guard(&to, now) {
            Ok(()) => {
                self.last_command = "cmd_vel".into();
                self.last_accepted = true;
                self.enter(&to, now, format!("`/cmd_vel` applied `{skill}` (cmd_vel_skill)"));
            }
            Err(reason) => {
                let reason = format!("`/cmd_vel` cannot apply `{skill}`: {reason}");
                if reason != self.reason {
                    self.reason = reason;
                    self.changed = true;
                }
            }
        }
    }

    /// The approach velocity towards the active goal, or None (and the goal done) once reached.
    pub(crate) fn goal_velocity(&mut self) -> Option<Twist> {
        if std::mem::take(&mut self.goal_dropped) && self.goal.is_none() {
            return Some(Twist::default());
        }
        let goal = self.goal.as_ref()?;
        let odometry = self.odometry.as_ref()?;
        match goal.approach(odometry, &self.config.approach) {
            Some(u) => Some(u),
            None => {
                self.goal = None;
                self.goal_dropped = false;
                self.reason = "goal reached".into();
                self.changed = true;
                // One zero command so the runner stops at once instead of coasting on the last one.
                Some(Twist::default())
            }
        }
    }
}
