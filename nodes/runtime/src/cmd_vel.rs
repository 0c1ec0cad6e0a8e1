//! `/cmd_vel` as a nav stack sends it: `geometry_msgs/Twist`, or `geometry_msgs/TwistStamped`
//! (Nav2 on Jazzy can publish stamped velocities), chosen by the node's `cmd_vel_stamped`
//! parameter. Either way the node sees a `Twist` in the robot's base frame.

use abot_msgs::abot_msgs::msg::InputStats;
use abot_msgs::geometry_msgs::msg::{Twist, TwistStamped};
use abot_robot::tf::Frames;
use abot_robot::RobotModel;
use ros2_client::Node;

use crate::{RuntimeError, Subscription};

/// Samples each reader keeps between two 50 Hz ticks: a planner sends one per tick at most, but a
/// burst (or a flood to be counted) must not be dropped unseen while the node is busy.
const DEPTH: usize = 32;

/// A velocity-command subscription that accepts every sensible publisher (`Subscription::from_any`).
pub enum CmdVelSubscription {
    Plain(Subscription<Twist>),
    /// With the frames a velocity may be given in.
    Stamped(Subscription<TwistStamped>, Vec<String>),
}

/// Frames a stamped velocity may be given in: the graph's base frame (REP 105 `base_link`), the
/// URDF's root link (the same body), or none.
pub fn base_frames(frames: &Frames, model: &RobotModel) -> Vec<String> {
    vec![String::new(), frames.base.clone(), model.root_link().to_string()]
}

impl CmdVelSubscription {
    /// `base_frames`: see [`base_frames`]; used when `stamped`.
    pub fn new(node: &mut Node, topic: &str, stamped: bool, base_frames: Vec<String>) -> Result<Self, RuntimeError> {
        Ok(if stamped {
            CmdVelSubscription::Stamped(Subscription::from_any(node, topic, DEPTH)?, base_frames)
        } else {
            CmdVelSubscription::Plain(Subscription::from_any(node, topic, DEPTH)?)
        })
    }

    /// Hands every waiting command to `check` (which may refuse it, see `Subscription::for_each`).
    /// A stamped command in another frame is refused here.
    pub fn for_each(&mut self, mut check: impl FnMut(Twist) -> Result<(), String>) {
        match self {
            CmdVelSubscription::Plain(sub) => sub.for_each(check),
            CmdVelSubscription::Stamped(sub, frames) => sub.for_each(|m| {
                if !frames.contains(&m.header.frame_id) {
                    return Err(format!(
                        "TwistStamped in frame `{}`: velocities must be in the robot's base frame ({})",
                        m.header.frame_id, frames[1]
                    ));
                }
                check(m.twist)
            }),
        }
    }

    pub fn stats(&mut self) -> InputStats {
        match self {
            CmdVelSubscription::Plain(sub) => sub.stats(),
            CmdVelSubscription::Stamped(sub, _) => sub.stats(),
        }
    }
}
