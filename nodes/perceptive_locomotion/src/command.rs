//! The velocity command the runner executes: `/cmd_vel` from a navigation stack, or the arbiter's
//! goal-approach output (`/behavior/cmd_vel`), validated, projected into the robot's command
//! envelope (the robot profile) and dropped to zero when its source goes quiet.

use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::time::Nanos;
use abot_robot::profile::CommandEnvelope;
use nalgebra::Vector3;

/// The envelope (robot profile) and the input's timeouts (launch-config parameters).
#[derive(Debug, Clone)]
pub struct CommandLimits {
    /// The commands the gait supports; anything outside is projected onto its surface.
    pub envelope: CommandEnvelope,
    /// No `/cmd_vel` for this long → zero velocity (the 0.5 s).
    pub cmd_vel_timeout: Nanos,
    /// The arbiter's goal velocity is published every decision tick; older than this it is gone.
    pub goal_timeout: Nanos,
}

impl CommandLimits {
    /// The envelope of the robot profile (with its garbage bound), and the default timeouts.
    pub fn new(envelope: CommandEnvelope) -> Self {
        CommandLimits { envelope, cmd_vel_timeout: 500_000_000, goal_timeout: 200_000_000 }
    }
}

/// Where the executed velocity comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandSource {
    CmdVel,
    Goal,
    None,
}

impl CommandSource {
    pub fn name(self) -> &'static str {
        match self {
            CommandSource::CmdVel => "cmd_vel",
            CommandSource::Goal => "goal",
            CommandSource::None => "none",
        }
    }
}

/// Counts of what came in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CommandCounts {
    pub received: u64,
    pub rejected: u64,
    /// Commands outside the envelope, projected into it.
    pub projected: u64,
    /// The arbiter's goal velocities refused (it clips them itself, so this should stay 0).
    pub goal_rejected: u64,
    pub last_rejection: String,
}

#[derive(Debug, Clone)]
pub struct VelocityInput {
    limits: CommandLimits,
    cmd_vel: Option<(Vector3<f64>, Nanos)>,
    goal: Option<(Vector3<f64>, Nanos)>,
    pub counts: CommandCounts,
}

impl VelocityInput {
    pub fn new(limits: CommandLimits) -> Self {
        VelocityInput { limits, cmd_vel: None, goal: None, counts: CommandCounts::default() }
    }

    /// (v_x, v_y, yaw rate) of a Twist, checked and projected into the envelope (and whether it
    /// had to be); Err names the bad component.
    fn checked(&self, twist: &Twist) -> Result<(Vector3<f64>, bool), String> {
        let v = Vector3::new(twist.linear.x, twist.linear.y, twist.angular.z);
        self.limits.envelope.check(&v)?;
        Ok(self.limits.envelope.project(&v))
    }

    /// A `/cmd_vel` sample received at `now`. A rejected one is counted and changes nothing (the
    /// previous command still times out as usual).
    pub fn on_cmd_vel(&mut self, twist: &Twist, now: Nanos) -> Result<(), String> {
        self.counts.received += 1;
        match self.checked(twist) {
            Ok((velocity, projected)) => {
                self.counts.projected += projected as u64;
                self.cmd_vel = Some((velocity, now));
                Ok(())
            }
            Err(reason) => {
                self.counts.rejected += 1;
                self.counts.last_rejection = format!("/cmd_vel rejected: {reason}");
                Err(self.counts.last_rejection.clone())
            }
        }
    }

    /// The arbiter's goal-approach velocity (it clips already; checked again all the same).
    pub fn on_goal_velocity(&mut self, twist: &Twist, now: Nanos) -> Result<(), String> {
        match self.checked(twist) {
            Ok((velocity, _)) => {
                self.goal = Some((velocity, now));
                Ok(())
            }
            Err(reason) => {
                self.counts.goal_rejected += 1;
                self.counts.last_rejection = format!("/behavior/cmd_vel rejected: {reason}");
                Err(self.counts.last_rejection.clone())
            }
        }
    }

    /// The velocity to execute at `now`: a fresh goal velocity first, then a fresh `/cmd_vel`,
    /// else zero.
    pub fn current(&self, now: Nanos) -> (Vector3<f64>, CommandSource) {
        let fresh = |entry: &Option<(Vector3<f64>, Nanos)>, timeout: Nanos| {
            entry.filter(|(_, at)| now - at <= timeout).map(|(v, _)| v)
        };
        if let Some(v) = fresh(&self.goal, self.limits.goal_timeout) {
            return (v, CommandSource::Goal);
        }
        if let Some(v) = fresh(&self.cmd_vel, self.limits.cmd_vel_timeout) {
            return (v, CommandSource::CmdVel);
        }
        (Vector3::zeros(), CommandSource::None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> CommandLimits {
        let profile = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml");
        CommandLimits::new(abot_robot::profile::RobotProfile::from_file(profile).unwrap().command_envelope)
    }

    fn twist(x: f64, y: f64, wz: f64) -> Twist {
        let mut t = Twist::default();
        (t.linear.x, t.linear.y, t.angular.z) = (x, y, wz);
        t
    }

    #[test]
    fn nan_and_absurd_commands_are_rejected_counted_and_change_nothing() {
        let mut input = VelocityInput::new(limits());
        input.on_cmd_vel(&twist(0.5, 0.0, 0.0), 0).unwrap();
        let nan = input.on_cmd_vel(&twist(f64::NAN, 0.0, 0.0), 1).unwrap_err();
        assert!(nan.contains("linear.x is NaN"), "{nan}");
        let huge = input.on_cmd_vel(&twist(0.0, 0.0, 1e9), 2).unwrap_err();
        assert!(huge.contains("angular.z"), "{huge}");
        assert_eq!((input.counts.received, input.counts.rejected), (3, 2));
        assert_eq!(input.current(3).0, Vector3::new(0.5, 0.0, 0.0));
    }

    #[test]
    fn commands_outside_the_envelope_are_projected_onto_it_and_counted() {
        let mut input = VelocityInput::new(limits());
        // Every axis beyond its limit: scaled back along its own direction onto the surface.
        input.on_cmd_vel(&twist(3.0, -0.9, 2.0), 0).unwrap();
        let v = input.current(0).0;
        assert!((limits().envelope.extent(&v) - 1.0).abs() < 1e-12, "{v}");
        assert!((v.normalize() - Vector3::new(3.0, -0.9, 2.0).normalize()).norm() < 1e-12);
        assert_eq!(input.counts.projected, 1);
        // Inside (the combination that tipped the robot before the envelope): passed as sent.
        input.on_cmd_vel(&twist(0.46, 0.39, 0.29), 1).unwrap();
        assert_eq!(input.current(1).0, Vector3::new(0.46, 0.39, 0.29));
        assert_eq!(input.counts.projected, 1);
    }

    #[test]
    fn a_quiet_cmd_vel_means_zero_velocity_after_half_a_second() {
        let mut input = VelocityInput::new(limits());
        input.on_cmd_vel(&twist(0.5, 0.0, 0.0), 0).unwrap();
        assert_eq!(input.current(500_000_000).1, CommandSource::CmdVel);
        assert_eq!(input.current(500_000_001), (Vector3::zeros(), CommandSource::None));
    }

    #[test]
    fn a_fresh_goal_velocity_takes_precedence_over_cmd_vel() {
        let mut input = VelocityInput::new(limits());
        input.on_cmd_vel(&twist(0.5, 0.0, 0.0), 0).unwrap();
        input.on_goal_velocity(&twist(0.2, 0.1, 0.0), 0).unwrap();
        assert_eq!(input.current(100_000_000), (Vector3::new(0.2, 0.1, 0.0), CommandSource::Goal));
        assert_eq!(input.current(300_000_000).1, CommandSource::CmdVel);
    }
}
