//! The state-graph walker: entering states, applying skills where the graph allows them, entry
//! guards, faults (tilt, stale runners) and finished behaviours.

use super::*;

impl ArbiterCore {
    pub(crate) fn enter(&mut self, next: &str, now: Nanos, reason: String) {
        let from_runner = self.runner_of(&self.state).map(|r| (r, self.stale_after(&self.state)));
        if next != self.state {
            self.previous = std::mem::replace(&mut self.state, next.to_string());
            // A goal, and a requested motion, belong to the state they were given in.
            self.drop_goal();
            self.requested_motion = None;
        }
        self.blend = match (self.graph.states[next].blend_s, &self.last_output) {
            (Some(duration_s), Some(from)) => Some(Blend { from: from.clone(), from_runner, start: now, duration_s }),
            _ => None,
        };

        self.entered_at = now;
        self.start_q = self.measured_q();
        self.low_side = self.tipping_side();
        // A brake's trot takes the robot over now (without one, `step` goes on to `next` at once).
        self.brake = match self.graph.states[next].behavior() {
            Ok(Behavior::Brake) => self.catch().map(|gait| (gait, now)),
            _ => Err("not braking".into()),
        };
        self.reason = reason;
        self.changed = true;
    }

    /// The brake's trot, taking the robot over where it stands and at the speed it has. (It uses
    /// the gait's and the estimator's defaults, not the runner's parameters.)
    pub(crate) fn catch(&self) -> Result<TrotGait, String> {
        let estimate = self.current_estimate().cloned().ok_or("no base estimate from the newest robot state")?;
        let q = self.measured_q().ok_or("no robot state")?;
        let envelope = &self.model.profile().command_envelope;
        let config =
            GaitConfig { period_s: self.config.brake_period_s, ..GaitConfig::default() }.with_envelope(envelope);
        let mut gait = TrotGait::new(self.model.clone(), config)?;
        gait.catch(&q, &estimate)?;
        Ok(gait)
    }

    pub(crate) fn apply(&mut self, command: &BehaviorCommand, now: Nanos) {
        // Any command interrupts a handshake (a new handshake starts afresh).
        self.handshake = None;
        self.last_command = command.skill.clone();
        self.commands_applied = self.commands_applied.wrapping_add(1);
        self.changed = true;
        let plays = self.graph.skills.get(&command.skill).is_some_and(|s| s.motion);
        // A `play` with free text and no clip name: the library clip its words name.
        let motion = match &self.motions {
            Some(catalog) if plays && command.motion.is_empty() && !command.text.is_empty() => {
                catalog.pick_by_text(&command.text)
            }
            _ => Ok(command.motion.clone()),
        };
        let verdict = match self.graph.skills.get(&command.skill) {
            None => Err(format!(
                "unknown skill `{}` (known: {})",
                command.skill,
                self.graph.skills.keys().cloned().collect::<Vec<_>>().join(", ")
            )),
            Some(_) if self.estop_latched && command.skill != self.graph.estop_reset_skill => {
                Err(format!("e-stop latched: only `{}` is accepted", self.graph.estop_reset_skill))
            }
            Some(skill)
                if !skill
                    .from
                    .iter()
                    .any(|f| f == &self.state || (f == "any" && self.state != self.graph.estop_state)) =>
            {
                Err(format!("`{}` is not allowed in state `{}`", command.skill, self.state))
            }
            Some(skill) if skill.motion && motion.is_err() => Err(motion.clone().unwrap_err()),
            Some(skill) if skill.motion && !self.motion_known(motion.as_deref().unwrap_or_default()) => {
                let name = motion.as_deref().unwrap_or_default();
                Err(match &self.motions {
                    _ if name.is_empty() => format!("`{}` needs a motion name or text", command.skill),
                    Some(catalog) => format!("unknown motion `{name}` (known: {})", catalog.names().join(", ")),
                    None => format!("`{}`: no motion library configured", command.skill),
                })
            }
            Some(skill) => {
                let to = skill.routes.get(&self.state).unwrap_or(&skill.to).clone();
                self.entry_guard(&to, now).map(|_| to)
            }
        };
        match verdict {
            Ok(next) => {
                if command.skill == self.graph.estop_reset_skill {
                    self.estop_latched = false;
                }
                self.last_accepted = true;
                // Any new command interrupts a goal being approached.
                self.drop_goal();
                self.enter(&next, now, format!("command `{}`", command.skill));
                if self.graph.interaction.as_ref().is_some_and(|i| i.skill == command.skill) {
                    self.start_handshake(now);
                }
                if let (true, Ok(name), Some(catalog)) = (plays, &motion, &self.motions) {
                    self.requested_motion = Some(name.clone());
                    self.motion_request = Some(catalog.request(name));
                    self.reason = format!("command `{}` `{name}`", command.skill);
                }
            }
            Err(reason) => {
                self.last_accepted = false;
                self.reason = reason;
            }
        }
        self.answer = Some((command.skill.clone(), self.last_accepted, self.reason.clone()));
    }

    pub(crate) fn motion_known(&self, name: &str) -> bool {
        self.motions.as_ref().is_some_and(|catalog| catalog.knows(name))
    }

    /// Ends a runner state whose runner reported the requested motion done.
    pub(crate) fn check_done(&mut self, now: Nanos) {
        let signals = std::mem::take(&mut self.done_signals);
        let spec = self.graph.states[&self.state].clone();
        let (Some(next), Some(runner), Some(motion)) =
            (&spec.next_when_done, self.runner_of(&self.state), self.requested_motion.clone())
        else {
            return;
        };
        if signals.iter().any(|(r, m)| *r == runner && *m == motion) {
            self.enter(next, now, format!("`{motion}` done"));
        }
    }

    /// The runner a state forwards, if it is a runner state.
    pub(crate) fn runner_of(&self, state: &str) -> Option<String> {
        match self.graph.states.get(state)?.behavior() {
            Ok(Behavior::Runner { runner }) => Some(runner),
            _ => None,
        }
    }

    pub(crate) fn stale_after(&self, state: &str) -> Nanos {
        let ms = self.graph.states[state].runner_stale_ms.unwrap_or(100.0);
        (ms * 1e6) as Nanos
    }

    /// Whether `state` may be entered now: robot state not gone stale (for anything that moves the
    /// joints: a move or a hold would run its clock blind and report done), its `enter_near` pose,
    /// and a live runner. Before the first robot state a move waits for it (see `step`).
    pub(crate) fn entry_guard(&self, state: &str, now: Nanos) -> Result<(), String> {
        let spec = &self.graph.states[state];
        let damping = spec.behavior().ok() == Some(Behavior::Damping);
        if !damping && self.latest.is_some() && !self.state_fresh(now) {
            return Err(format!(
                "`{state}` needs fresh robot state: the newest is {} ms old (at most {} ms)",
                (now - self.latest_received) / 1_000_000,
                self.config.state_stale_after / 1_000_000
            ));
        }
        if let Some(near) = &spec.enter_near {
            let fresh = self.latest.is_some() && self.state_fresh(now);
            let Some(q) = self.measured_q().filter(|_| fresh) else {
                return Err(format!("`{state}` needs fresh robot state"));
            };
            let pose = self.pose(&near.pose);
            let (worst, joint) = q
                .iter()
                .zip(&pose)
                .enumerate()
                .map(|(j, (a, b))| ((a - b).abs(), j))
                .fold((0.0, 0), |best, x| if x.0 > best.0 || x.0.is_nan() { x } else { best });
            if worst.is_nan() || worst > near.tolerance_rad {
                return Err(format!(
                    "`{state}` needs every joint within {} rad of `{}`: {} is {worst:.3} rad away",
                    near.tolerance_rad,
                    near.pose,
                    self.model.joint_names()[joint]
                ));
            }
        }
        if let Some(still) = &spec.enter_still {
            self.still_for(still, now).map_err(|e| format!("`{state}` needs the robot still: {e}"))?;
        }
        if let Some(runner) = self.runner_of(state) {
            if self.fresh_runner_targets(&runner, now, self.stale_after(state)).is_none() {
                return Err(format!("runner `{runner}` has no fresh output"));
            }
        }
        Ok(())
    }

    /// Whether the robot has been still (`still`) over the last `for_s` of robot states.
    pub(crate) fn still_for(&self, still: &graph::Still, now: Nanos) -> Result<(), String> {
        let from = now - (still.for_s * 1e9) as Nanos;
        if !self.state_fresh(now) || self.motion.front().is_none_or(|(t, ..)| *t > from) {
            return Err(format!("no {} s of fresh robot state yet", still.for_s));
        }
        let (rate, joints) = self
            .motion
            .iter()
            .filter(|(t, ..)| *t >= from)
            .fold((0.0f64, 0.0f64), |(r, j), (_, rate, fastest)| (r.max(*rate), j.max(*fastest)));
        if rate > still.max_rate_rad_s || joints > still.max_joint_velocity || rate.is_nan() || joints.is_nan() {
            return Err(format!(
                "over the last {} s the base turned at up to {rate:.2} rad/s (at most {}) and a joint moved at up to {joints:.2} rad/s (at most {})",
                still.for_s, still.max_rate_rad_s, still.max_joint_velocity
            ));
        }
        Ok(())
    }

    /// The side the robot tips towards (+1 left, −1 right; left when unknown), and how much: the
    /// height of the base's y axis in the world (sin of the roll; 0 for a pure pitch).
    fn tipping(&self) -> (f64, f64) {
        let Some(orientation) = self.imu_orientation() else { return (1.0, 0.0) };
        let up = (orientation * nalgebra::Vector3::y()).z;
        (if up > 0.0 { -1.0 } else { 1.0 }, up.abs())
    }

    fn tipping_side(&self) -> f64 {
        self.tipping().0
    }

    /// Safety gating of the current state: tilt and the runner's liveness.
    pub(crate) fn check_faults(&mut self, now: Nanos) {
        let spec = self.graph.states[&self.state].clone();
        let Some(on_fault) = spec.on_fault.clone() else { return };
        let tilt = self.tilt();
        let fault = if let (Some(limit), Some(tilt)) = (spec.max_tilt_deg, tilt) {
            // Written so that a NaN tilt is a fault too.
            (tilt.is_nan() || tilt > limit).then(|| format!("tilt {tilt:.1} deg beyond {limit} deg"))
        } else {
            None
        };
        if let Some(reason) = fault {
            // A robot tipping sideways goes to `on_tilt` (a sided response needs a side); one
            // pitching forward or back, to `on_fault` (the sided response is not for it).
            let sideways = self.tipping().1 >= SIDEWAYS_MIN;
            let target = spec.on_tilt.filter(|_| sideways).unwrap_or(on_fault);
            self.enter(&target, now, format!("fault in `{}`: {reason}", self.state));
            return;
        }
        let Some(runner) = self.runner_of(&self.state) else { return };
        let stale = self.stale_after(&self.state);
        if self.fresh_runner_targets(&runner, now, stale).is_some() {
            return;
        }
        let reason = format!("runner `{runner}` output stale (> {} ms)", stale / 1_000_000);
        // Only the runner is gone: an upright robot with fresh state stands instead of going down.
        let upright = spec.upright_deg.zip(tilt).filter(|(limit, tilt)| tilt < limit && self.state_fresh(now));
        match (&spec.on_stale, upright) {
            (Some(target), Some((_, tilt))) => {
                let why = format!("{reason} with the robot upright ({tilt:.1} deg): {target}");
                self.enter(target, now, why);
            }
            _ => self.enter(&on_fault, now, format!("fault in `{}`: {reason}", self.state)),
        }
    }
}
