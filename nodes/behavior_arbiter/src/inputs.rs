//! The arbiter's inputs: each checked as it arrives (robot state, runner targets through the
//! robot's own check, goals, velocity commands) and kept or queued for the next tick.

use super::*;

impl ArbiterCore {
    /// Robot state in URDF joint order (`/motor_bridge/lowstate`), received at `now` on the arbiter's clock.
    pub fn on_lowstate(&mut self, state: LowState, now: Nanos) {
        // The estimator's check: every value finite, the attitude a rotation.
        match self.estimator.feed(&state) {
            Fed::Estimate(estimate) => self.estimate = Some((estimate, from_ros_time(&state.header.stamp))),
            Fed::Refused => {
                // Ignored: the previous state ages and goes stale as if this one never came.
                self.rejected_inputs += 1;
                return;
            }
            // Not integrated twice; the estimate no longer matches the newest state.
            Fed::Old => {}
        }
        let g = &state.imu_angular_velocity;
        let rate = (g.x * g.x + g.y * g.y + g.z * g.z).sqrt();
        let fastest = state.motor_state.iter().map(|m| m.dq.abs()).fold(0.0, f64::max);
        self.motion.push_back((now, if rate.is_finite() { rate } else { f64::INFINITY }, fastest));
        let keep_from = now - (graph::STILL_HISTORY_S * 1e9) as Nanos;
        while self.motion.front().is_some_and(|(t, ..)| *t < keep_from) {
            self.motion.pop_front();
        }
        self.latest = Some(state);
        self.latest_received = now;
    }

    /// Whether a `/behavior/command` can be queued at all: names of a sane length (skills and
    /// clips are short words; a 1 MB one would be echoed in every `/behavior/state`), and room in
    /// the queue (commands stamped far ahead wait there).
    pub fn check_command(&self, command: &BehaviorCommand) -> Result<(), String> {
        const MAX_NAME: usize = 64;
        const MAX_TEXT: usize = 512;
        const MAX_PENDING: usize = 32;
        if command.skill.len() > MAX_NAME || command.motion.len() > MAX_NAME {
            return Err(format!(
                "skill or motion name of {} / {} bytes (at most {MAX_NAME})",
                command.skill.len(),
                command.motion.len()
            ));
        }
        if command.text.len() > MAX_TEXT {
            return Err(format!("text of {} bytes (at most {MAX_TEXT})", command.text.len()));
        }
        if self.pending.len() >= MAX_PENDING {
            return Err(format!("{MAX_PENDING} commands already wait for their stamps"));
        }
        Ok(())
    }

    /// Queues a command; it takes effect at the first tick at or after its stamp.
    pub fn on_command(&mut self, command: BehaviorCommand) {
        let at = from_ros_time(&command.header.stamp);
        let index = self.pending.partition_point(|c| from_ros_time(&c.header.stamp) <= at);
        self.pending.insert(index, command);
    }

    /// What the bridge reports it is doing (`BridgeStatus`), taken before this arbiter's first
    /// targets and after a stall (the caller passes a report that [`Self::is_current`]): an arbiter
    /// restarted over a robot the bridge has been driving starts where the graph's `resume` says;
    /// after a stall it goes on unless the bridge damped meanwhile (then `resume.damping`); either
    /// way it keeps an e-stop the bridge has latched. An arbiter already stopping (e-stop latched)
    /// or already damping has nothing to resume.
    pub fn on_bridge_status(&mut self, status: &BridgeStatus, now: Nanos) {
        let after_stall = self.stall.take().is_some();
        if std::mem::replace(&mut self.resumed, true) || status.commands_received == 0 {
            return; // a fresh boot: the bridge has never been commanded
        }
        if status.estop_latched {
            self.on_estop(true);
        }
        let damping_already = self.damping();
        if self.estop_latched || status.estop_latched || (after_stall && damping_already) {
            return;
        }
        let Some(resume) = self.graph.resume.clone() else { return };
        let tilt = self.tilt();
        let holding = [BridgeStatus::WATCHDOG_OK, BridgeStatus::WATCHDOG_HOLD].contains(&status.watchdog);
        let upright = tilt.is_some_and(|t| t < RESUME_UPRIGHT_DEG) && self.state_fresh(now);
        if holding && after_stall {
            return; // the bridge never let go: carry on where the arbiter was
        }
        let (target, why) = if holding && upright {
            // Blend from where the joints are, with the posture gains, into the target's own.
            if let Some(q) = self.measured_q() {
                let n = q.len();
                let gains = self.model.profile().gains;
                self.last_output = Some(JointTargets {
                    joint_names: self.model.joint_names().to_vec(),
                    q,
                    dq: vec![0.0; n],
                    kp: vec![gains.stand.kp; n],
                    kd: vec![gains.stand.kd; n],
                    tau_ff: vec![0.0; n],
                    ..Default::default()
                });
            }
            (resume.holding, "the bridge still holds the last targets with the robot upright")
        } else {
            (resume.damping, "the bridge is damping, or the robot is not upright")
        };
        let what = if after_stall { "stalled" } else { "restarted" };
        self.enter(&target, now, format!("{what}: {why} (bridge: {})", status.watchdog_reason));
    }

    /// Whether the bridge's report has been taken (or given up on).
    pub fn resumed(&self) -> bool {
        self.resumed
    }

    /// Starts from `initial` without the bridge's report (none came).
    pub fn resume_without_bridge(&mut self) {
        self.resumed = true;
    }

    pub fn on_estop(&mut self, stop: bool) {
        if stop {
            self.estop_requested = true;
            // Nothing queued before the stop may act after it (a reset must come after it).
            self.pending.clear();
            self.pending_goal = None;
        }
    }

    /// A runner's targets (`/joint_targets/<runner>`), matched to the robot's joints by name. A
    /// malformed one is rejected and counted; the runner's previous output ages as usual.
    pub fn on_runner_targets(&mut self, runner: &str, targets: JointTargets, now: Nanos) -> Result<(), String> {
        let checked = self.checked_runner_targets(targets);
        let feed = self.runners.entry(runner.to_string()).or_default();
        match checked {
            Ok(targets) => {
                feed.push(targets, now);
                Ok(())
            }
            Err(e) => {
                feed.rejected += 1;
                feed.last_error = format!("runner `{runner}`: {e}");
                Err(feed.last_error.clone())
            }
        }
    }

    pub fn runner_feed(&self, runner: &str) -> Option<&RunnerFeed> {
        self.runners.get(runner)
    }

    /// The robot's input check (names, finite values, the profile's gain limits), shared with the
    /// bridge; the targets come back in URDF order.
    pub(crate) fn checked_runner_targets(&self, t: JointTargets) -> Result<JointTargets, String> {
        let c = self.model.joint_command(NamedTargets {
            joint_names: &t.joint_names,
            q: &t.q,
            dq: &t.dq,
            kp: &t.kp,
            kd: &t.kd,
            tau_ff: &t.tau_ff,
        })?;
        let joint_names = self.model.joint_names().to_vec();
        Ok(JointTargets { q: c.q, dq: c.dq, kp: c.kp, kd: c.kd, tau_ff: c.tau_ff, joint_names, ..t })
    }

    /// The motion library's clips (its index), for checking `play` commands.
    pub fn set_motions(&mut self, catalog: motions::MotionCatalog) {
        self.motions = Some(catalog);
    }

    /// A generated reference (`/behavior/reference`): kept for `play` once it passes the library's
    /// checks.
    pub fn on_reference(&mut self, reference: MotionReference) -> Result<(), String> {
        let Some(catalog) = self.motions.as_mut() else {
            return Err("no motion library configured: nothing is played".into());
        };
        catalog.add_generated(reference, &self.model)
    }

    /// A runner reports the motion it was asked for finished (the tracker's `done`).
    pub fn on_runner_done(&mut self, runner: &str, motion: &str) {
        self.done_signals.push((runner.to_string(), motion.to_string()));
    }

    /// Transforms (`/tf`, or `/tf_static` when `is_static`), each checked as tf2 checks them; a bad
    /// one is refused and counted, the others of its message are kept.
    pub fn on_tf(&mut self, message: &TFMessage, is_static: bool) -> Result<(), String> {
        let mut refused = Vec::new();
        for t in &message.transforms {
            let (p, q) = (&t.transform.translation, &t.transform.rotation);
            let stamp = from_ros_time(&t.header.stamp);
            if let Err(e) = self.tf.set(
                &t.header.frame_id,
                &t.child_frame_id,
                stamp,
                [p.x, p.y, p.z],
                [q.w, q.x, q.y, q.z],
                is_static,
            ) {
                self.tf_rejected += 1;
                self.tf_last_error.clone_from(&e);
                refused.push(e);
            }
        }
        if refused.is_empty() {
            Ok(())
        } else {
            Err(refused.join("; "))
        }
    }

    /// The estimator's odometry (`/odom`), for goal approach.
    pub fn on_odometry(&mut self, odometry: Odometry) {
        let (p, o) = (&odometry.pose.pose.position, &odometry.pose.pose.orientation);
        if [p.x, p.y, p.z, o.w, o.x, o.y, o.z].iter().all(|v| v.is_finite()) {
            self.odometry = Some(odometry);
        } else {
            self.rejected_inputs += 1;
        }
    }

    /// A spatial goal (`/goal_pose`, frame `base` or `odom`); applied at the next tick. A goal
    /// whose pose is not a pose (non-finite position, zero or non-finite orientation) is refused
    /// at once, answered on `/behavior/state` (`reason`), and its reason returned for the shell to count.
    pub fn on_goal(&mut self, goal: PoseStamped) -> Result<(), String> {
        match approach::check_pose(&goal) {
            Ok(()) => {
                self.pending_goal = Some(goal);
                Ok(())
            }
            Err(reason) => {
                self.last_command = "goal_pose".into();
                self.commands_applied = self.commands_applied.wrapping_add(1);
                self.last_accepted = false;
                self.reason = reason.clone();
                self.changed = true;
                Err(reason)
            }
        }
    }

    /// A velocity command (`/cmd_vel`) as the runner will see it. With the graph's
    /// `cmd_vel_skill`, a fresh non-zero one applies that skill at the next tick where the skill
    /// is allowed (Nav2 sends nothing but `/cmd_vel`); a non-finite or absurd one (the robot's
    /// command envelope decides, as it does for the runner) is refused and starts nothing.
    pub fn on_cmd_vel(&mut self, twist: &Twist) -> Result<(), String> {
        let (l, a) = (&twist.linear, &twist.angular);
        let values = [l.x, l.y, l.z, a.x, a.y, a.z];
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(format!("/cmd_vel holds {v}"));
        }
        let planar = nalgebra::Vector3::new(l.x, l.y, a.z);
        self.model.profile().command_envelope.check(&planar).map_err(|e| format!("/cmd_vel: {e}"))?;
        // Below this a command is "stop": it must not start a walk.
        const STILL: f64 = 1e-3;
        if [l.x, l.y, a.z].iter().any(|v| v.abs() > STILL) {
            self.cmd_vel_request = true;
            // The planner has taken over: a goal being approached gives way.
            self.drop_goal();
        }
        Ok(())
    }
}
