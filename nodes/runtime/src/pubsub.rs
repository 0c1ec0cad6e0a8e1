//! Typed publishers and subscriptions. A subscription survives malformed samples: each one is
//! counted (and logged by the rules of `inputs`), and reading goes on with the next sample.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use abot_msgs::abot_msgs::msg::InputStats;
use abot_msgs::topic::{QosPreset, Topic};
use abot_msgs::RosMessage;
use ros2_client::{Gid, MessageInfo, Name, Node, QosProfile};

use crate::inputs::{emit, QosWatch, RejectLog, SourcePin, TopicHealth};
use crate::{qos, RuntimeError};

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

    /// A publisher on a declared topic, with its declared QoS.
    pub fn on(node: &mut Node, topic: Topic<M>) -> Result<Self, RuntimeError> {
        Self::new(node, topic.name, qos::preset(topic.qos))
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

    /// This writer's DDS identity (as readers see it in their samples).
    pub fn gid(&self) -> ros2_client::Gid {
        self.inner.gid()
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The remote readers matched to this writer now (from the participant's discovery events).
    pub fn matched_readers(&self) -> Vec<rustdds::GUID> {
        crate::inputs::QosWatch::global().readers_of(self.inner.guid())
    }

    /// Waits, up to `timeout`, for discovery to match this writer with the readers of the
    /// participant of the entity `of` (any participant's when `None`): until one has matched and no
    /// further reader has for [`SETTLE`] (a participant announces its readers together). True when
    /// one did. What a one-shot tool does before it publishes a volatile sample, which a reader not
    /// yet matched would never get.
    pub fn wait_for_readers(&self, of: Option<rustdds::GUID>, timeout: std::time::Duration) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        let (mut count, mut since) = (0, std::time::Instant::now());
        loop {
            let readers = self.matched_readers();
            let now = readers.iter().filter(|r| of.is_none_or(|e| r.prefix == e.prefix)).count();
            if now != count {
                (count, since) = (now, std::time::Instant::now());
            }
            if count > 0 && since.elapsed() >= SETTLE {
                return true;
            }
            if std::time::Instant::now() >= deadline {
                return count > 0;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }
}

/// How long a writer's matched-reader count must hold still before [`Publisher::wait_for_readers`]
/// takes it as complete.
pub const SETTLE: std::time::Duration = std::time::Duration::from_millis(50);

/// A subscription to one message type on one topic: one DDS reader with a fixed QoS (`new`, for
/// the graph's own links), or a pair that matches every sensible publisher (`from_any`, for topics a
/// foreign ROS 2 tool may write). Every sample is counted; refusals are logged by [`RejectLog`]'s
/// rules and counted per topic ([`Subscription::stats`]).
pub struct Subscription<M: RosMessage> {
    readers: Vec<ros2_client::Subscription<M>>,
    topic: String,
    /// Per writer, the newest sequence number delivered: with two readers a reliable writer's
    /// sample arrives twice, and per writer samples go out in order.
    newest: HashMap<Gid, i64>,
    last_writer: Option<Gid>,
    /// The writer of the sample handed out last (a refused foreign sample may have come after it).
    taken_from: Option<Gid>,
    /// The writer's source timestamp of the sample taken last (Unix ns), when it sent one.
    last_source_time: Option<crate::Nanos>,
    received: u64,
    malformed: u64,
    rejections: RejectLog,
    health: Arc<TopicHealth>,
    /// With [`Subscription::pinned`]: the writer followed.
    pin: Option<SourcePin<Gid>>,
}

/// Writers the duplicate filter remembers; past this, the oldest entries are forgotten (a writer
/// forgotten and heard again is taken as new).
const MAX_WRITERS: usize = 256;

impl<M: RosMessage> Subscription<M> {
    /// One reader with `qos` (the graph's internal topics, whose writers are ours).
    pub fn new(node: &mut Node, topic: &str, qos: QosProfile) -> Result<Self, RuntimeError> {
        Self::with_readers(node, topic, &[qos])
    }

    /// A subscription on a declared topic: any sensible QoS if outside writers are expected
    /// (`from_any`, keeping `depth` samples between takes), else the declared QoS.
    pub fn on(node: &mut Node, topic: Topic<M>, depth: usize) -> Result<Self, RuntimeError> {
        if topic.foreign && topic.qos == QosPreset::Latched {
            // A latched topic's writers hold its current value: a reader that asks for it gets
            // that (and only that) when it joins late, e.g. the e-stop held by an operator's tool.
            Self::with_readers(
                node,
                topic.name,
                &[qos::reliable_reader(depth), qos::best_effort_reader(depth), qos::latched_reader(depth)],
            )
        } else if topic.foreign {
            Self::from_any(node, topic.name, depth)
        } else {
            Self::new(node, topic.name, qos::preset(topic.qos))
        }
    }

    /// A subscription that accepts writers of ROS 2's default profile (reliable, volatile), the
    /// sensor-data profile (best effort) and latched ones (transient local): a reliable volatile
    /// reader, which gets reliable delivery from reliable writers, beside a best-effort volatile
    /// one, which matches every writer (a best-effort reader accepts reliable writers, a volatile
    /// reader accepts transient-local writers). Duplicates are dropped by writer and sequence
    /// number. A declared latched topic also gets a transient-local reader (`Subscription::on`): a late
    /// joiner then receives the current value the writer holds.
    pub fn from_any(node: &mut Node, topic: &str, depth: usize) -> Result<Self, RuntimeError> {
        Self::with_readers(node, topic, &[qos::reliable_reader(depth), qos::best_effort_reader(depth)])
    }

    fn with_readers(node: &mut Node, topic: &str, profiles: &[QosProfile]) -> Result<Self, RuntimeError> {
        let health = TopicHealth::new(topic, profiles.len());
        let mut readers = Vec::new();
        for qos in profiles {
            let dds_topic = node
                .create_topic(&topic_name(topic)?, M::message_type_name(), qos)
                .map_err(|e| RuntimeError::Dds(format!("topic {topic}: {e:?}")))?;
            let reader = node
                .create_subscription(&dds_topic, Some(qos.clone()))
                .map_err(|e| RuntimeError::Dds(format!("subscription to {topic}: {e:?}")))?;
            QosWatch::global().register(reader.guid(), health.clone());
            readers.push(reader);
        }
        Ok(Subscription {
            readers,
            topic: topic.to_string(),
            newest: HashMap::new(),
            last_writer: None,
            taken_from: None,
            last_source_time: None,
            received: 0,
            malformed: 0,
            rejections: RejectLog::new(topic),
            health,
            pin: None,
        })
    }

    /// Follows one writer ([`SourcePin`]): once the node [`accept`](Self::accept)s a sample, other
    /// writers' samples are refused (counted, logged by writer) until the followed writer has been
    /// silent for `handover`. For the graph's command and state links, where a second publisher
    /// must not take over.
    pub fn pinned(mut self, handover: std::time::Duration) -> Self {
        self.pin = Some(SourcePin::new(handover));
        self
    }

    /// The node accepted the sample taken last: on a pinned subscription its writer is followed.
    pub fn accept(&mut self) {
        if let (Some(pin), Some(writer)) = (&mut self.pin, self.taken_from) {
            pin.accepted(writer, Instant::now());
        }
    }

    /// The node's verdict on the sample taken last: followed if accepted (when pinned), counted
    /// and logged against its writer if refused.
    pub fn verdict(&mut self, result: Result<(), String>) {
        match result {
            Ok(()) => self.accept(),
            Err(reason) => self.refuse(&reason),
        }
    }

    /// The followed writer is still wanted (its node is still acting on it, e.g. the bridge's
    /// watchdog has not damped yet): it cannot lapse now, whatever the handover time.
    pub fn keep_pinned(&mut self) {
        if let Some(pin) = &mut self.pin {
            pin.refresh(Instant::now());
        }
    }

    /// A pinned subscription's verdict on the sample taken last: refused (and counted) when another
    /// writer is followed.
    fn admitted(&mut self) -> bool {
        let Some(writer) = self.last_writer else { return true };
        let Some(pin) = &self.pin else {
            self.taken_from = Some(writer);
            return true;
        };
        let now = Instant::now();
        if pin.admits(writer, now) {
            self.taken_from = Some(writer);
            return true;
        }
        let followed = pin.source(now).map_or_else(String::new, |w| format!("{w:?}"));
        let reason = format!(
            "another writer: following {followed} (a new writer is taken up only after it has been silent for {} ms)",
            pin.handover().as_millis()
        );
        emit(self.rejections.note(&format!("{writer:?}"), &reason, Instant::now()));
        false
    }

    /// Whether this sample is new: not a copy through the other reader, not older than one taken.
    fn fresh(&mut self, info: &MessageInfo) -> bool {
        let writer = info.publisher_gid();
        let seq = info.sequence_number();
        match self.newest.get(&writer) {
            Some(&newest) if seq <= newest => return false,
            _ => {}
        }
        if self.newest.len() >= MAX_WRITERS && !self.newest.contains_key(&writer) {
            self.newest.clear();
        }
        self.newest.insert(writer, seq);
        self.last_writer = Some(writer);
        self.last_source_time = info.source_timestamp().map(|t| t.to_nanos());
        true
    }

    /// The next well-formed sample, if one is waiting. Malformed ones are skipped and counted.
    pub fn try_take(&mut self) -> Option<M> {
        for k in 0..self.readers.len() {
            loop {
                match self.readers[k].take() {
                    Ok(Some((message, info))) => {
                        if self.fresh(&info) {
                            self.received += 1;
                            if self.admitted() {
                                return Some(message);
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => self.on_malformed(&e),
                }
            }
        }
        None
    }

    /// Every waiting well-formed sample, oldest first (per reader).
    pub fn drain(&mut self) -> Vec<M> {
        std::iter::from_fn(|| self.try_take()).collect()
    }

    /// The newest waiting sample, dropping older ones.
    pub fn take_latest(&mut self) -> Option<M> {
        std::iter::from_fn(|| self.try_take()).last()
    }

    /// Hands every waiting sample to `check`, which refuses one by returning why: the refusal is
    /// counted and logged (first per writer, then summaries) against the sample's writer.
    /// A pinned subscription follows the writer of the samples `check` accepts.
    pub fn for_each(&mut self, mut check: impl FnMut(M) -> Result<(), String>) {
        while let Some(sample) = self.try_take() {
            let result = check(sample);
            self.verdict(result);
        }
    }

    /// Counts a refusal of the sample taken last (its writer is named in the log).
    pub fn refuse(&mut self, reason: &str) {
        let writer = self.taken_from.map_or_else(|| "unknown".to_string(), |g| format!("{g:?}"));
        emit(self.rejections.note(&writer, reason, Instant::now()));
    }

    /// Waits for the next well-formed sample (on any reader).
    pub async fn next(&mut self) -> Result<M, RuntimeError> {
        loop {
            if let Some(sample) = self.try_take() {
                return Ok(sample);
            }
            // Wait until any reader has something, then take it through `try_take` (which also
            // drops duplicates and counts malformed samples).
            let ready = self.readers.iter().map(|r| Box::pin(r.async_take())).collect::<Vec<_>>();
            let (result, _, pending) = futures::future::select_all(ready).await;
            drop(pending);
            match result {
                Ok((message, info)) => {
                    if self.fresh(&info) {
                        self.received += 1;
                        if self.admitted() {
                            return Ok(message);
                        }
                    }
                }
                Err(ros2_client::ReadError::Closed) => return Err(RuntimeError::Dds(format!("{} closed", self.topic))),
                Err(e) => {
                    self.on_malformed(&e);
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
    /// wall time) until one stamped at or after `instant` has come. Returns whether it came. A
    /// sample `feed` refuses is counted and logged; an accepted one is followed if pinned.
    pub fn feed_until(
        &mut self,
        instant: crate::Nanos,
        timeout: std::time::Duration,
        stamp: impl Fn(&M) -> crate::Nanos,
        mut feed: impl FnMut(M) -> Result<(), String>,
    ) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        let mut reached = false;
        let mut take = |me: &mut Self, sample: M, reached: &mut bool| {
            *reached |= stamp(&sample) >= instant;
            let result = feed(sample);
            me.verdict(result);
        };
        loop {
            while let Some(sample) = self.try_take() {
                take(self, sample, &mut reached);
            }
            if reached {
                return true;
            }
            let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) else { return false };
            match self.next_within(left) {
                Some(sample) => take(self, sample, &mut reached),
                None => return false,
            }
        }
    }

    fn on_malformed(&mut self, error: &ros2_client::ReadError) {
        self.malformed += 1;
        // A sample that did not decode carries no writer we can read here.
        let reason = format!("malformed {}: {error}", M::ros_type_name());
        emit(self.rejections.note("unknown", &reason, Instant::now()));
    }

    /// When the writer sent the sample taken last (its DDS source timestamp, Unix ns), if it said.
    pub fn last_source_time(&self) -> Option<crate::Nanos> {
        self.last_source_time
    }

    /// Samples that did not decode, since start.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// Samples refused since start: malformed on the wire, or refused by the node.
    pub fn rejected(&self) -> u64 {
        self.rejections.total()
    }

    /// Well-formed samples received since start.
    /// The writer of the sample taken last.
    pub fn last_writer(&self) -> Option<ros2_client::Gid> {
        self.last_writer
    }

    pub fn received(&self) -> u64 {
        self.received
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The status entry: counts, writers, QoS mismatches. Also flushes a due rejection summary.
    pub fn stats(&mut self) -> InputStats {
        emit(self.rejections.flush(Instant::now()));
        crate::inputs::stats(&self.topic, self.received, &self.rejections, &self.health)
    }
}
