//! Topics of any known type, as raw payloads: a subscription that hands out each sample's CDR
//! bytes and a publisher that takes them, chosen at run time by type name.

use abot_msgs::{decode, encode, CodecError, RosMessage, Sample, TypeVisitor};
use abot_runtime::{Publisher, RuntimeError, Subscription};
use ros2_client::{Node, QosProfile};

/// A subscription that yields serialized samples.
pub trait RawSubscription: Send {
    /// Every waiting well-formed sample, serialized (encapsulation header included).
    fn drain(&mut self) -> Vec<Vec<u8>>;
    fn malformed(&self) -> u64;
}

/// A publisher that takes serialized samples.
pub trait RawPublisher: Send {
    fn publish(&mut self, payload: &[u8]) -> Result<(), CodecError>;
}

impl<M: RosMessage> RawSubscription for Subscription<M> {
    fn drain(&mut self) -> Vec<Vec<u8>> {
        Subscription::drain(self).iter().filter_map(|m| encode(m).ok()).collect()
    }

    fn malformed(&self) -> u64 {
        Subscription::malformed(self)
    }
}

impl<M: RosMessage> RawPublisher for Publisher<M> {
    fn publish(&mut self, payload: &[u8]) -> Result<(), CodecError> {
        let message: M = decode(payload)?;
        Publisher::publish(self, message);
        Ok(())
    }
}

struct Subscribe<'a> {
    node: &'a mut Node,
    topic: &'a str,
    qos: QosProfile,
}

impl TypeVisitor for Subscribe<'_> {
    type Output = Result<Box<dyn RawSubscription>, RuntimeError>;
    fn visit<M: RosMessage + Sample>(self) -> Self::Output {
        Ok(Box::new(Subscription::<M>::new(self.node, self.topic, self.qos)?))
    }
}

struct Advertise<'a> {
    node: &'a mut Node,
    topic: &'a str,
    qos: QosProfile,
}

impl TypeVisitor for Advertise<'_> {
    type Output = Result<Box<dyn RawPublisher>, RuntimeError>;
    fn visit<M: RosMessage + Sample>(self) -> Self::Output {
        Ok(Box::new(Publisher::<M>::new(self.node, self.topic, self.qos)?))
    }
}

/// Subscribes to `topic` of type `ros_type_name` (`pkg/msg/Name`); None for a type we do not know.
pub fn subscribe(
    node: &mut Node,
    topic: &str,
    ros_type_name: &str,
    qos: QosProfile,
) -> Option<Result<Box<dyn RawSubscription>, RuntimeError>> {
    abot_msgs::visit_type(ros_type_name, Subscribe { node, topic, qos })
}

/// Advertises `topic` of type `ros_type_name`; None for a type we do not know.
pub fn advertise(
    node: &mut Node,
    topic: &str,
    ros_type_name: &str,
    qos: QosProfile,
) -> Option<Result<Box<dyn RawPublisher>, RuntimeError>> {
    abot_msgs::visit_type(ros_type_name, Advertise { node, topic, qos })
}
