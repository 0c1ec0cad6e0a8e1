//! Input health: what each subscription received and refused, from whom, and which writers it could
//! not match at all.
//!
//! Two rules keep a node honest with foreign publishers without flooding its log:
//! - **Rejected input is counted, not shouted** ([`RejectLog`]): the first refusal per writer of a
//!   topic is logged with its reason, later ones go into a summary at most every
//!   [`SUMMARY_EVERY`], and every count reaches the node's status message ([`InputStats`]).
//! - **An incompatible writer is reported once, by name** ([`QosWatch`]): RustDDS reports each
//!   requested-incompatible-QoS match attempt; a writer that *none* of a subscription's readers can
//!   match is logged once, naming the topic, the writer and the policy, and counted.
//!
//! And one rule keeps a second publisher from taking over a link of the graph ([`SourcePin`]): a
//! pinned subscription follows the writer whose sample its node accepted, and refuses every other
//! writer's samples until that one has been silent for a handover time.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::InputStats;
use rustdds::{DomainParticipantStatusEvent, QosPolicies, GUID};

/// At most one summary line of rejections per topic in this interval.
pub const SUMMARY_EVERY: Duration = Duration::from_secs(10);

/// Which writer a subscription follows: the one whose sample the node last accepted, for as long
/// as it keeps sending accepted samples. Another writer's samples are refused while the followed
/// one is alive; once it has been silent for `handover`, the next writer whose sample the node
/// accepts is followed instead (a restarted node's new writer). Pure: the caller passes the time.
#[derive(Debug, Clone)]
pub struct SourcePin<W> {
    handover: Duration,
    source: Option<(W, Instant)>,
}

impl<W: PartialEq + Copy> SourcePin<W> {
    pub fn new(handover: Duration) -> Self {
        SourcePin { handover, source: None }
    }

    /// The writer followed now, if any (None before the first accepted sample, or once the
    /// followed writer has been silent for the handover time).
    pub fn source(&self, now: Instant) -> Option<W> {
        self.source.filter(|(_, last)| now.duration_since(*last) < self.handover).map(|(w, _)| w)
    }

    /// Whether a sample of `writer` may go to the node: it is the followed writer, or none is.
    pub fn admits(&self, writer: W, now: Instant) -> bool {
        self.source(now).is_none_or(|w| w == writer)
    }

    /// The node accepted a sample of `writer`: follow it (on).
    pub fn accepted(&mut self, writer: W, now: Instant) {
        self.source = Some((writer, now));
    }

    /// The followed writer counts as heard from now (its node still relies on it).
    pub fn refresh(&mut self, now: Instant) {
        if let Some((_, last)) = &mut self.source {
            *last = now;
        }
    }

    pub fn handover(&self) -> Duration {
        self.handover
    }
}

/// Rate-limited logging of refused samples of one topic: the first per writer, then summaries.
#[derive(Debug)]
pub struct RejectLog {
    topic: String,
    writers_logged: HashSet<String>,
    unlogged: u64,
    last_summary: Option<Instant>,
    total: u64,
    last_reason: String,
}

/// The longest refusal reason kept, in bytes.
pub const MAX_REASON_BYTES: usize = 240;

/// `text` cut to at most `max` bytes on a character boundary, saying how much was cut.
pub fn bounded(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_string();
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} bytes more)", &text[..end], text.len() - end)
}

/// What [`RejectLog::note`] decided to print, if anything (returned so it can be tested).
#[derive(Debug, Clone, PartialEq)]
pub enum LogLine {
    /// The first refusal from this writer: logged in full.
    First(String),
    /// Refusals since the last line, summarized.
    Summary(String),
}

impl RejectLog {
    pub fn new(topic: &str) -> Self {
        RejectLog {
            topic: topic.to_string(),
            writers_logged: HashSet::new(),
            unlogged: 0,
            last_summary: None,
            total: 0,
            last_reason: String::new(),
        }
    }

    /// Counts one refusal from `writer` (a GUID, or `unknown` for samples that did not decode) and
    /// returns the line to log, if any.
    pub fn note(&mut self, writer: &str, reason: &str, now: Instant) -> Option<LogLine> {
        self.total += 1;
        // A hostile sample can make a reason of any size (a 1 MB skill name quoted back): the log
        // and the status message carry a bounded one.
        let reason = &bounded(reason, MAX_REASON_BYTES);
        self.last_reason = format!("from writer {writer}: {reason}");
        // Bounded: a participant that invents writers cannot make the set grow without limit.
        if self.writers_logged.len() < 64 && self.writers_logged.insert(writer.to_string()) {
            self.last_summary.get_or_insert(now);
            return Some(LogLine::First(format!(
                "{}: rejected a sample from writer {writer}: {reason} (further rejections are summarized every {} s)",
                self.topic,
                SUMMARY_EVERY.as_secs()
            )));
        }
        self.unlogged += 1;
        self.flush(now)
    }

    /// The summary line, if refusals went unlogged and the interval has passed.
    pub fn flush(&mut self, now: Instant) -> Option<LogLine> {
        let due = self.last_summary.is_none_or(|t| now.duration_since(t) >= SUMMARY_EVERY);
        if self.unlogged == 0 || !due {
            return None;
        }
        let line = format!(
            "{}: {} more samples rejected ({} in all), last {}",
            self.topic, self.unlogged, self.total, self.last_reason
        );
        self.unlogged = 0;
        self.last_summary = Some(now);
        Some(LogLine::Summary(line))
    }

    pub fn total(&self) -> u64 {
        self.total
    }

    pub fn last_reason(&self) -> &str {
        &self.last_reason
    }
}

/// Logs a line of [`RejectLog`] at WARN.
pub fn emit(line: Option<LogLine>) {
    match line {
        Some(LogLine::First(text) | LogLine::Summary(text)) => log::warn!("{text}"),
        None => {}
    }
}

/// The writers one subscription (one or more DDS readers on a topic) met, as discovery saw them.
#[derive(Debug, Default)]
pub struct TopicHealth {
    inner: Mutex<HealthInner>,
}

#[derive(Debug, Default)]
struct HealthInner {
    topic: String,
    readers: usize,
    matched: HashSet<GUID>,
    /// Per remote writer, which of our readers refused it.
    refused_by: HashMap<GUID, BTreeSet<GUID>>,
    incompatible: HashSet<GUID>,
}

impl TopicHealth {
    pub fn new(topic: &str, readers: usize) -> Arc<Self> {
        Arc::new(TopicHealth {
            inner: Mutex::new(HealthInner { topic: topic.to_string(), readers, ..Default::default() }),
        })
    }

    /// (writers matched, writers no reader could match).
    pub fn writers(&self) -> (u32, u32) {
        let h = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        (h.matched.len() as u32, h.incompatible.len() as u32)
    }

    fn matched(&self, writer: GUID) {
        let mut h = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        h.matched.insert(writer);
    }

    /// Reader `reader` of ours refused `writer`. Returns the log line when that makes the writer
    /// incompatible with every reader of the subscription, the first time only.
    fn refused(&self, reader: GUID, writer: GUID, requested: &QosPolicies, offered: &QosPolicies) -> Option<String> {
        let mut h = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        let readers = h.readers;
        let refusing = h.refused_by.entry(writer).or_default();
        refusing.insert(reader);
        if refusing.len() < readers || h.incompatible.contains(&writer) {
            return None;
        }
        h.incompatible.insert(writer);
        let policy = offered.compliance_failure_wrt(requested).map_or_else(|| "some".to_string(), |p| format!("{p:?}"));
        Some(format!(
            "{}: writer {:?} cannot be received: its {policy} QoS policy is incompatible with every reader \
             here. Any reliability and durability are accepted; leave {policy} at its default.",
            h.topic,
            ros2_client::Gid::from(writer),
        ))
    }
}

/// The subscriptions of this process by DDS reader, and the remote readers each writer of this
/// process has matched, fed by the participant's discovery events.
#[derive(Default)]
pub struct QosWatch {
    readers: Mutex<HashMap<GUID, Arc<TopicHealth>>>,
    writers: Mutex<HashMap<GUID, HashSet<GUID>>>,
}

static WATCH: OnceLock<QosWatch> = OnceLock::new();

impl QosWatch {
    /// The process's watch (one DDS participant per node process).
    pub fn global() -> &'static QosWatch {
        WATCH.get_or_init(QosWatch::default)
    }

    pub fn register(&self, reader: GUID, health: Arc<TopicHealth>) {
        self.readers.lock().unwrap_or_else(|e| e.into_inner()).insert(reader, health);
    }

    fn health(&self, reader: &GUID) -> Option<Arc<TopicHealth>> {
        self.readers.lock().unwrap_or_else(|e| e.into_inner()).get(reader).cloned()
    }

    /// The remote readers matched to the local `writer` now.
    pub fn readers_of(&self, writer: GUID) -> Vec<GUID> {
        let writers = self.writers.lock().unwrap_or_else(|e| e.into_inner());
        writers.get(&writer).map(|r| r.iter().copied().collect()).unwrap_or_default()
    }

    /// Applies one discovery event; returns the line to log for a newly incompatible writer.
    pub fn on_event(&self, event: &DomainParticipantStatusEvent) -> Option<String> {
        match event {
            DomainParticipantStatusEvent::RemoteReaderMatched { local_writer, remote_reader } => {
                let mut writers = self.writers.lock().unwrap_or_else(|e| e.into_inner());
                writers.entry(*local_writer).or_default().insert(*remote_reader);
                None
            }
            DomainParticipantStatusEvent::ReaderLost { guid, .. } => {
                for readers in self.writers.lock().unwrap_or_else(|e| e.into_inner()).values_mut() {
                    readers.remove(guid);
                }
                None
            }
            DomainParticipantStatusEvent::RemoteWriterMatched { local_reader, remote_writer } => {
                self.health(local_reader)?.matched(*remote_writer);
                None
            }
            DomainParticipantStatusEvent::RemoteWriterQosIncompatible {
                local_reader,
                remote_writer,
                requested_qos,
                offered_qos,
            } => self.health(local_reader)?.refused(*local_reader, *remote_writer, requested_qos, offered_qos),
            _ => None,
        }
    }

    /// Follows the participant's status events, as `next` hands them out (the ROS spinner's
    /// [`ros2_client::NodeEvent::Dds`] relay: the spinner holds the participant's one status
    /// channel), on a thread of its own until `stop` is set (the shell sets it when dropped).
    pub fn follow(
        mut next: impl FnMut() -> Option<ros2_client::NodeEvent> + Send + 'static,
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<()> {
        std::thread::Builder::new().name("qos-watch".into()).spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                while let Some(event) = next() {
                    if let ros2_client::NodeEvent::Dds(event) = event {
                        if let Some(line) = QosWatch::global().on_event(&event) {
                            log::warn!("{line}");
                        }
                        if let Some(line) = participant_lost(&event) {
                            log::info!("{line}");
                        }
                    }
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        })?;
        Ok(())
    }
}

/// The line that names a peer this participant dropped, and why: a peer's lease running out is
/// how a killed node leaves the graph, and also how one goes that was alive but unheard (a stopped
/// process, a loaded machine), which RustDDS does not match again (README, DDS notes).
fn participant_lost(event: &DomainParticipantStatusEvent) -> Option<String> {
    let DomainParticipantStatusEvent::ParticipantLost { id, reason } = event else { return None };
    Some(match reason {
        rustdds::LostReason::Disposed => format!("DDS participant {id:?} left the graph"),
        rustdds::LostReason::Timeout { lease, elapsed } => format!(
            "DDS participant {id:?} dropped: not heard from for {:.2} s, beyond its {:.2} s lease",
            elapsed.to_std().as_secs_f64(),
            lease.to_std().as_secs_f64()
        ),
    })
}

/// The status entry of one subscription.
pub fn stats(topic: &str, received: u64, log: &RejectLog, health: &TopicHealth) -> InputStats {
    let (writers, incompatible_writers) = health.writers();
    InputStats {
        topic: topic.to_string(),
        received,
        rejected: log.total(),
        writers,
        incompatible_writers,
        last_rejection: log.last_reason().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pinned_source_keeps_a_second_writer_out_until_it_falls_silent() {
        let t0 = Instant::now();
        let ms = |k: u64| t0 + Duration::from_millis(k);
        let mut pin = SourcePin::new(Duration::from_millis(200));
        // Nobody followed yet: any writer's sample may be tried; the first accepted one is followed.
        assert!(pin.admits('b', ms(0)) && pin.admits('a', ms(0)));
        pin.accepted('a', ms(0));
        assert_eq!(pin.source(ms(10)), Some('a'));
        // While `a` keeps sending, `b` is refused, however often it sends.
        for k in 1..=20 {
            assert!(!pin.admits('b', ms(10 * k)));
            assert!(pin.admits('a', ms(10 * k)));
            pin.accepted('a', ms(10 * k));
        }
        // `a` silent for the handover time (a restart): the next accepted writer is followed.
        assert!(!pin.admits('b', ms(399)));
        assert!(pin.admits('b', ms(400)) && pin.source(ms(400)).is_none());
        pin.accepted('b', ms(400));
        assert!(!pin.admits('a', ms(410)), "the old writer is now the other one");
        // Kept pinned while its node still relies on it: silence alone does not hand it over.
        pin.refresh(ms(900));
        assert!(!pin.admits('a', ms(1000)));
    }

    #[test]
    fn a_huge_reason_is_kept_bounded() {
        let mut log = RejectLog::new("/behavior/command");
        let huge = format!("unknown skill `{}`", "x".repeat(1 << 20));
        let line = log.note("w", &huge, Instant::now());
        assert!(matches!(&line, Some(LogLine::First(l)) if l.len() < 2 * MAX_REASON_BYTES), "{line:?}");
        assert!(log.last_reason().len() < 2 * MAX_REASON_BYTES && log.last_reason().contains("bytes more"));
        assert_eq!(bounded("ü".repeat(10).as_str(), 5), "üü… (16 bytes more)");
    }

    #[test]
    fn a_flood_logs_once_per_writer_then_summaries() {
        let mut log = RejectLog::new("/cmd_vel");
        let t0 = Instant::now();
        let mut lines = Vec::new();
        for k in 0..1000u64 {
            let writer = if k % 2 == 0 { "a" } else { "b" };
            let now = t0 + Duration::from_millis(k * 25); // 25 s of flood
            lines.extend(log.note(writer, "linear.x is NaN", now));
        }
        let firsts = lines.iter().filter(|l| matches!(l, LogLine::First(_))).count();
        let summaries = lines.iter().filter(|l| matches!(l, LogLine::Summary(_))).count();
        assert_eq!(firsts, 2, "one line per writer: {lines:?}");
        assert_eq!(summaries, 2, "a summary per 10 s: {lines:?}");
        assert_eq!(log.total(), 1000);
        assert!(log.last_reason().contains("NaN"));
    }

    #[test]
    fn a_writer_is_incompatible_only_when_every_reader_refuses_it_and_is_reported_once() {
        use rustdds::policy::{LatencyBudget, Reliability};
        let (reliable, best_effort) = (GUID::new_participant_guid(), GUID::new_participant_guid());
        let watch = QosWatch::default();
        let health = TopicHealth::new("/estop", 2);
        watch.register(reliable, health.clone());
        watch.register(best_effort, health.clone());
        let requested = QosPolicies::builder().reliable(rustdds::Duration::ZERO).build();
        let refuse = |reader, writer, offered: &QosPolicies| {
            watch.on_event(&DomainParticipantStatusEvent::RemoteWriterQosIncompatible {
                local_reader: reader,
                remote_writer: writer,
                requested_qos: Box::new(requested.clone()),
                offered_qos: Box::new(offered.clone()),
            })
        };
        // A best-effort writer: the reliable reader refuses it, the best-effort one takes it.
        let sensor = GUID::new_participant_guid();
        let offered = QosPolicies::builder().reliability(Reliability::BestEffort).build();
        assert_eq!(refuse(reliable, sensor, &offered), None);
        watch.on_event(&DomainParticipantStatusEvent::RemoteWriterMatched {
            local_reader: best_effort,
            remote_writer: sensor,
        });
        assert_eq!(health.writers(), (1, 0));
        // A writer both refuse: reported once, naming the topic and the policy, and counted.
        let odd = GUID::new_participant_guid();
        let budget = QosPolicies::builder()
            .latency_budget(LatencyBudget { duration: rustdds::Duration::from_millis(100) })
            .build();
        assert_eq!(refuse(reliable, odd, &budget), None);
        let line = refuse(best_effort, odd, &budget).expect("reported");
        assert!(line.starts_with("/estop: writer ") && line.contains("LatencyBudget"), "{line}");
        assert_eq!(refuse(best_effort, odd, &budget), None, "once");
        assert_eq!(health.writers(), (1, 1));
    }

    #[test]
    fn a_summary_waits_for_the_interval() {
        let mut log = RejectLog::new("/estop");
        let t0 = Instant::now();
        assert!(matches!(log.note("w", "bad", t0), Some(LogLine::First(_))));
        assert_eq!(log.note("w", "bad", t0 + Duration::from_secs(1)), None);
        assert_eq!(log.flush(t0 + Duration::from_secs(2)), None);
        let Some(LogLine::Summary(text)) = log.flush(t0 + SUMMARY_EVERY) else { panic!("no summary") };
        assert!(text.contains("1 more samples rejected (2 in all)"), "{text}");
        assert_eq!(log.flush(t0 + SUMMARY_EVERY * 3), None, "nothing new, nothing said");
    }

    #[test]
    fn a_dropped_peer_is_named_with_how_long_it_was_silent() {
        let id = GUID::new_participant_guid().prefix;
        let lost = |reason| DomainParticipantStatusEvent::ParticipantLost { id, reason };
        let timeout = rustdds::LostReason::Timeout {
            lease: rustdds::Duration::from_millis(2500),
            elapsed: rustdds::Duration::from_millis(3100),
        };
        let line = participant_lost(&lost(timeout)).unwrap();
        assert!(line.contains("3.10 s, beyond its 2.50 s lease"), "{line}");
        assert!(participant_lost(&lost(rustdds::LostReason::Disposed)).unwrap().contains("left the graph"));
        let matched = DomainParticipantStatusEvent::ReaderLost {
            guid: GUID::new_participant_guid(),
            reason: rustdds::LostReason::Disposed,
        };
        assert_eq!(participant_lost(&matched), None);
    }
}
