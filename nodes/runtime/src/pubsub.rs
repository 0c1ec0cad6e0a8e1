//! Typed publishers and subscriptions. A subscription survives malformed samples: each one is
//! logged with its reason and counted, and reading goes on with the next sample.

use abot_msgs::RosMessage;
use ros2_client::{Name, Node, QosProfile};

use crate::RuntimeError;

fn topic_name(topic: &str) -> Result<Name, RuntimeError> {
    Name::parse(topic).map_err(|e| RuntimeError::Config(format!("topic name `{topic}`: {e:?}")))
}

/// A publisher of one message type on one topic.
pub struct Publisher<M: RosMessage> {
    inner: ros2_client::Publisher<M>,
    topic: String,
    failures: u64,
}

impl<M: RosMessage> Publisher<M> {
    pub fn new(node: &mut Node, topic: &str, qos: QosProfile) -> Result<Self, RuntimeError> {
        let dds_topic = node
            .create_topic(&topic_name(topic)?, M::message_type_name(), &qos)
            .map_err(|e| RuntimeError::Dds(format!("topic {topic}: {e:?}")))?;
        let inner = node
            .create_publisher(&dds_topic, Some(qos))
            .map_err(|e| RuntimeError::Dds(format!("publisher on {topic}: {e:?}")))?;
        Ok(Publisher { inner, topic: topic.to_string(), failures: 0 })
    }

    /// Publishes; a failure (e.g. a full reliable window) is logged and counted, never blocking
    /// the caller for longer than the QoS's short wait.
    pub fn publish(&mut self, message: M) -> bool {
        match self.inner.publish(message) {
            Ok(()) => true,
            Err(e) => {
                self.failures += 1;
                if self.failures.is_power_of_two() {
                    log::warn!("publish on {} failed ({} so far): {e:?}", self.topic, self.failures);
                }
                false
            }
        }
    }

    pub fn failures(&self) -> u64 {
        self.failures
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }
}

/// A subscription to one message type on one topic.
pub struct Subscription<M: RosMessage> {
    inner: ros2_client::Subscription<M>,
    topic: String,
    malformed: u64,
    received: u64,
}

impl<M: RosMessage> Subscription<M> {
    pub fn new(node: &mut Node, topic: &str, qos: QosProfile) -> Result<Self, RuntimeError> {
        let dds_topic = node
            .create_topic(&topic_name(topic)?, M::message_type_name(), &qos)
            .map_err(|e| RuntimeError::Dds(format!("topic {topic}: {e:?}")))?;
        let inner = node
            .create_subscription(&dds_topic, Some(qos))
            .map_err(|e| RuntimeError::Dds(format!("subscription to {topic}: {e:?}")))?;
        Ok(Subscription { inner, topic: topic.to_string(), malformed: 0, received: 0 })
    }

    /// The next well-formed sample, if one is waiting. Malformed ones are skipped and counted.
    pub fn try_take(&mut self) -> Option<M> {
        loop {
            match self.inner.take() {
                Ok(Some((message, _info))) => {
                    self.received += 1;
                    return Some(message);
                }
                Ok(None) => return None,
                Err(e) => self.reject(&e),
            }
        }
    }

    /// Every waiting well-formed sample, oldest first.
    pub fn drain(&mut self) -> Vec<M> {
        std::iter::from_fn(|| self.try_take()).collect()
    }

    /// The newest waiting sample, dropping older ones.
    pub fn take_latest(&mut self) -> Option<M> {
        std::iter::from_fn(|| self.try_take()).last()
    }

    /// Waits for the next well-formed sample.
    pub async fn next(&mut self) -> Result<M, RuntimeError> {
        loop {
            match self.inner.async_take().await {
                Ok((message, _info)) => {
                    self.received += 1;
                    return Ok(message);
                }
                Err(ros2_client::ReadError::Closed) => return Err(RuntimeError::Dds(format!("{} closed", self.topic))),
                Err(e) => {
                    self.reject(&e);
                    // A flood of malformed samples must not starve a caller's timeout.
                    smol::future::yield_now().await;
                }
            }
        }
    }

    /// Waits up to `timeout` for the next well-formed sample (so a loop can check for shutdown).
    pub fn next_within(&mut self, timeout: std::time::Duration) -> Option<M> {
        smol::block_on(smol::future::or(async { self.next().await.ok() }, async {
            smol::Timer::after(timeout).await;
            None
        }))
    }

    /// Lockstep helper: hands every waiting sample to `feed`, and keeps waiting (up to `timeout` of
    /// wall time) until one stamped at or after `instant` has come. Returns whether it came.
    pub fn feed_until(
        &mut self,
        instant: crate::Nanos,
        timeout: std::time::Duration,
        stamp: impl Fn(&M) -> crate::Nanos,
        mut feed: impl FnMut(M),
    ) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        let mut reached = false;
        loop {
            for sample in self.drain() {
                reached |= stamp(&sample) >= instant;
                feed(sample);
            }
            if reached {
                return true;
            }
            let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) else { return false };
            match self.next_within(left) {
                Some(sample) => {
                    reached |= stamp(&sample) >= instant;
                    feed(sample);
                }
                None => return false,
            }
        }
    }

    fn reject(&mut self, error: &ros2_client::ReadError) {
        self.malformed += 1;
        log::warn!(
            "rejected a malformed {} sample on {} ({} so far): {error}",
            M::ros_type_name(),
            self.topic,
            self.malformed
        );
    }

    /// Samples rejected as malformed since start.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// Well-formed samples received since start.
    pub fn received(&self) -> u64 {
        self.received
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }
}
