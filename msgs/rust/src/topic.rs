//! A declared topic (`msgs/topics.yaml`): its name, type, QoS preset and rate, typed by its message
//! so a node cannot publish or subscribe with the wrong type.

use std::marker::PhantomData;

use crate::RosMessage;

/// The QoS presets a declaration can name (`abot_runtime::qos` turns them into DDS profiles).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QosPreset {
    /// ROS 2's default: reliable, volatile, keep last 10.
    Default,
    /// ROS 2's sensor data: best effort, volatile, keep last 1.
    Sensor,
    /// Reliable, volatile, keep last 1: only the newest command matters.
    Command,
    /// Reliable, transient local, keep last 1: a late subscriber sees the current value.
    Latched,
}

/// One declaration, untyped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopicDecl {
    /// The constant's name in lower case (`tutu_lowstate`).
    pub key: &'static str,
    pub name: &'static str,
    /// `pkg/msg/Name`.
    pub ros_type: &'static str,
    /// What the graph's writers use.
    pub qos: QosPreset,
    /// Writers from outside the graph are expected (ROS 2 tools, nav stacks, the robot's driver):
    /// our subscriptions then accept any sensible QoS.
    pub foreign: bool,
    /// The writer's nominal rate; None when on demand.
    pub rate_hz: Option<f64>,
}

/// A declaration with its message type.
pub struct Topic<M> {
    pub decl: TopicDecl,
    message: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M> std::fmt::Debug for Topic<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        self.decl.fmt(f)
    }
}

impl<M> Topic<M> {
    pub const fn new(decl: TopicDecl) -> Self {
        Topic { decl, message: PhantomData }
    }

    pub const fn name(&self) -> &'static str {
        self.decl.name
    }
}

impl<M> std::ops::Deref for Topic<M> {
    type Target = TopicDecl;
    fn deref(&self) -> &TopicDecl {
        &self.decl
    }
}

impl<M: RosMessage> Topic<M> {
    /// The declared topic `name`, which must carry `M` (for names built at run time, like
    /// `/joint_targets/<runner>`).
    pub fn lookup(name: &str) -> Result<Topic<M>, String> {
        let decl = by_name(name).ok_or_else(|| format!("topic `{name}` is not declared in msgs/topics.yaml"))?;
        if decl.ros_type != M::ros_type_name() {
            return Err(format!("topic `{name}` carries {}, not {}", decl.ros_type, M::ros_type_name()));
        }
        Ok(Topic::new(*decl))
    }
}

/// The declaration of `name`.
pub fn by_name(name: &str) -> Option<&'static TopicDecl> {
    crate::topics::ALL.iter().find(|t| t.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::abot_msgs::msg::{JointTargets, LowState};
    use crate::topics;

    #[test]
    fn declarations_are_typed_and_found_by_name() {
        assert_eq!(topics::TUTU_LOWSTATE.name, "/tutu/lowstate");
        assert!(topics::TUTU_LOWSTATE.foreign && topics::ESTOP.qos == QosPreset::Latched);
        let runner = Topic::<JointTargets>::lookup("/joint_targets/locomotion").unwrap();
        assert_eq!(runner.decl, topics::JOINT_TARGETS_LOCOMOTION.decl);
        assert!(Topic::<LowState>::lookup("/joint_targets/locomotion").unwrap_err().contains("carries"));
        assert!(Topic::<JointTargets>::lookup("/joint_targets/dance").unwrap_err().contains("not declared"));
    }
}
