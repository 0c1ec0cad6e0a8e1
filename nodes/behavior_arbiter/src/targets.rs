//! Target generation: the current state's behaviour as joint targets (poses, min-jerk moves,
//! damping, runner output kept inside the limits) and the blend from the previous output.

use super::*;

impl ArbiterCore {
    /// The runner's targets if they arrived within `stale` of `now` and were computed from a
    /// robot state no more than `stale` older than the newest one here (a runner cut off from the
    /// robot state must not pass for alive).
    pub(crate) fn fresh_runner_targets(&self, runner: &str, now: Nanos, stale: Nanos) -> Option<&JointTargets> {
        let feed = self.runners.get(runner)?;
        let newest_state = self.latest.as_ref().map_or(Nanos::MIN, |s| from_ros_time(&s.header.stamp));
        feed.targets
            .as_ref()
            .filter(|t| now - feed.received <= stale && newest_state - from_ros_time(&t.input_stamp) <= stale)
    }

    pub(crate) fn pose(&self, name: &str) -> Vec<f64> {
        self.model.leg_pose(&self.graph.poses[name])
    }

    pub(crate) fn targets(&mut self, now: Nanos) -> Option<JointTargets> {
        let state = self.latest.clone()?;
        let state = &state;
        if !self.state_fresh(now) {
            return None;
        }
        let measured: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let o = &state.imu_orientation;
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z));
        let n = self.model.num_joints();
        let gains = self.model.profile().gains;
        // Validated at start: every state's behaviour is well formed.
        let behavior = self.graph.states[&self.state].behavior().ok()?;
        if let Behavior::Runner { runner } = &behavior {
            let own = self.fresh_runner_targets(runner, now, self.stale_after(&self.state))?.clone();
            let mut own = JointTargets { q: self.inside_limits(&own.q), ..own };
            self.soften_for_hold(&mut own, now);
            return Some(self.blended(own, state, now));
        }
        if behavior == Behavior::Brake {
            return match self.brake_targets(&measured, now) {
                Ok(own) => Some(self.blended(own, state, now)),
                Err(e) => {
                    // None this tick (the bridge holds); `step` stands the robot on the next.
                    self.brake = Err(e);
                    None
                }
            };
        }
        let (q, dq, kp, kd, support) = match &behavior {
            Behavior::Damping => (measured.clone(), vec![0.0; n], 0.0, gains.damping_kd, 0.0),
            Behavior::Hold { pose } => (self.pose(pose), vec![0.0; n], gains.stand.kp, gains.stand.kd, 1.0),
            Behavior::Sided { low, high } => (self.sided(low, high), vec![0.0; n], gains.stand.kp, gains.stand.kd, 0.0),
            Behavior::Runner { .. } | Behavior::Brake => unreachable!("handled above"),
            Behavior::MoveTo { pose, duration_s } => {
                let target = self.pose(pose);
                let start = self.start_q.clone().unwrap_or_else(|| measured.clone());
                let (s, ds) = min_jerk((now - self.entered_at) as f64 / 1e9 / duration_s);
                let q = start.iter().zip(&target).map(|(a, b)| a + (b - a) * s).collect();
                let dq = start.iter().zip(&target).map(|(a, b)| (b - a) * ds / duration_s).collect();
                // Weight moves onto the feet towards a standing pose, off them towards any other.
                let support = if pose == "nominal" { s } else { 1.0 - s };
                (q, dq, gains.stand.kp, gains.stand.kd, support)
            }
        };
        let q = self.inside_limits(&q);
        let feedforward = self.graph.states[&self.state].feedforward;
        let tau_ff = if feedforward && support > 0.0 {
            match self.model.gravity_compensation(&q, &orientation, [true; 4]) {
                Ok((tau, _)) => tau.iter().map(|t| t * support).collect(),
                Err(_) => vec![0.0; n],
            }
        } else {
            vec![0.0; n]
        };
        let own = self.own_targets(q, dq, vec![kp; n], vec![kd; n], tau_ff);
        Some(self.blended(own, state, now))
    }

    /// Targets of the arbiter's own (URDF order), unstamped.
    fn own_targets(&self, q: Vec<f64>, dq: Vec<f64>, kp: Vec<f64>, kd: Vec<f64>, tau_ff: Vec<f64>) -> JointTargets {
        JointTargets {
            header: Header::default(),
            input_stamp: Default::default(),
            source: String::new(),
            joint_names: self.model.joint_names().to_vec(),
            q,
            dq,
            kp,
            kd,
            tau_ff,
        }
    }

    /// One tick of the brake's trot, through the robot's input check as a runner's targets go. A
    /// gap of more than two ticks (a stall) takes the robot over again from where it is: the old
    /// plan is that far behind it.
    fn brake_targets(&mut self, measured: &[f64], now: Nanos) -> Result<JointTargets, String> {
        let period = (1e9 / self.model.profile().rates.decision_hz) as Nanos;
        if self.brake.as_ref().is_ok_and(|(_, last)| now - last > 2 * period) {
            self.brake = self.catch().map(|gait| (gait, now));
        }
        let estimate = self.current_estimate().cloned().ok_or("the base estimate went stale")?;
        let (gait, last) = self.brake.as_mut().map_err(|e| e.clone())?;
        let dt = (now - *last) as f64 / 1e9;
        *last = now;
        let input =
            GaitInput { q: measured, estimate: &estimate, command: Vector3::zeros(), settle: false, dt, terrain: None };
        let step = gait.step(&input);
        let own = self.own_targets(self.inside_limits(&step.q), step.dq, step.kp, step.kd, step.tau_ff);
        self.checked_runner_targets(own).map_err(|e| format!("its targets were refused: {e}"))
    }

    /// `low` on the legs of the side the robot tipped towards at the state's entry, `high` on
    /// the others.
    fn sided(&self, low: &str, high: &str) -> Vec<f64> {
        let (low, high) = (self.pose(low), self.pose(high));
        let mut q = high;
        for leg in self.model.legs() {
            if leg.geometry.lateral.signum() == self.low_side {
                for &j in &leg.joints {
                    q[j] = low[j];
                }
            }
        }
        q
    }

    pub(crate) fn inside_limits(&self, q: &[f64]) -> Vec<f64> {
        q.iter()
            .enumerate()
            .map(|(j, v)| {
                let l = self.model.limits(j);
                v.clamp(l.lower + self.config.limit_margin, l.upper - self.config.limit_margin)
            })
            .collect()
    }

    /// Mixes this state's own targets with the blend source (min-jerk weight), and stamps them.
    pub(crate) fn blended(&mut self, own: JointTargets, state: &LowState, now: Nanos) -> JointTargets {
        let mut out = own;
        if let Some(blend) = &self.blend {
            let (w, _) = min_jerk((now - blend.start) as f64 / 1e9 / blend.duration_s);
            // A runner being blended out keeps running: mix with its live output while it lasts,
            // and with the last of it if it goes quiet.
            let live = blend.from_runner.as_ref().and_then(|(r, stale)| self.fresh_runner_targets(r, now, *stale));
            let from = live.cloned().unwrap_or_else(|| blend.from.clone());
            if let Some(blend) = &mut self.blend {
                blend.from = from.clone();
            }
            let mix = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a + (b - a) * w).collect::<Vec<f64>>();
            out = JointTargets {
                q: mix(&from.q, &out.q),
                dq: mix(&from.dq, &out.dq),
                kp: mix(&from.kp, &out.kp),
                kd: mix(&from.kd, &out.kd),
                tau_ff: mix(&from.tau_ff, &out.tau_ff),
                ..out
            };
            if w >= 1.0 {
                self.blend = None;
            }
        }
        out.header = Header { stamp: to_ros_time(now), frame_id: String::new() };
        out.input_stamp = state.header.stamp.clone();
        out.source = self.state.clone();
        out
    }
}
