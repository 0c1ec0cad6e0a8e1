//! `abot record`, `abot replay`, `abot info`: rosbag2-compatible MCAP bags of the graph.

use abot_msgs::topics;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use abot_msgs::rosgraph_msgs::msg::Clock as ClockMsg;
use abot_recorder::bag::Recording;
use abot_recorder::dds::{advertise, subscribe, RawPublisher, RawSubscription};
use abot_recorder::{ros_topic_of_dds, BagWriter, RecordedQos, TopicFilter};
use abot_runtime::time::{monotonic_ns, to_ros_time};
use abot_runtime::{qos, NodeFile, NodeSetup, Publisher, Shell};
use anyhow::{bail, Context, Result};
use ros2_client::qos::{Durability, History, QosProfile};
use rustdds::policy;

/// What to record, from the command line or a launch config's params.
pub struct RecordOptions {
    pub output: Option<PathBuf>,
    pub include: Option<String>,
    pub exclude: Option<String>,
    pub duration_s: f64,
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

fn reader_qos(recorded: &RecordedQos) -> QosProfile {
    let base = if recorded.reliable { qos::ros_default() } else { qos::sensor() };
    base.durability(if recorded.transient_local { Durability::TransientLocal } else { Durability::Volatile })
        .history(History::KeepLast { depth: 1000 })
}

fn writer_qos(recorded: &RecordedQos) -> QosProfile {
    let base = if recorded.reliable { qos::ros_default() } else { qos::sensor() };
    base.durability(if recorded.transient_local { Durability::TransientLocal } else { Durability::Volatile })
        // Deep enough that a fast replay never overwrites samples a reliable reader still needs.
        .history(History::KeepLast { depth: recorded.depth.max(1000) })
}

/// Records every discovered topic of a known type that passes the filter, until Ctrl-C or the
/// duration. A launch config runs it as `exec: [abot, record]` with params `output`, `include`,
/// `exclude`, `duration_s`.
pub fn record(mut options: RecordOptions, params: Option<PathBuf>) -> Result<ExitCode> {
    let file = match &params {
        Some(path) => NodeSetup::read_file(path)?,
        None => NodeFile::loopback("recorder"),
    };
    let mut setup = NodeSetup::from_node_file(file)?;
    if params.is_some() {
        let p = &mut setup.params;
        options.output = p.get::<Option<PathBuf>>("output", None)?.or(options.output);
        options.include = p.get::<Option<String>>("include", None)?.or(options.include);
        options.exclude = p.get::<Option<String>>("exclude", None)?.or(options.exclude);
        options.duration_s = p.get_in_range("duration_s", options.duration_s, 0.0, 1e7)?;
        setup.params.clone().finish()?;
    }
    let filter = TopicFilter::new(options.include.as_deref(), options.exclude.as_deref()).context("topic filter")?;
    let output = options.output.unwrap_or_else(|| {
        PathBuf::from(format!(
            "runs/bag-{}",
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
        ))
    });
    let mut bag = BagWriter::create(&output)?;
    let mut shell = Shell::start(&setup)?;
    println!("recording into {}", output.display());
    let participant = shell.context.domain_participant();
    let mut topics: BTreeMap<String, Box<dyn RawSubscription>> = BTreeMap::new();
    let mut unknown: BTreeMap<String, String> = BTreeMap::new();
    let end = (options.duration_s > 0.0).then(|| Instant::now() + Duration::from_secs_f64(options.duration_s));
    let mut next_discovery = Instant::now();
    while !shell.should_stop() && end.is_none_or(|e| Instant::now() < e) {
        if Instant::now() >= next_discovery {
            next_discovery = Instant::now() + Duration::from_millis(200);
            for writer in participant.discovered_writers() {
                let data = &writer.publication_topic_data;
                let Some(topic) = ros_topic_of_dds(&data.topic_name) else { continue };
                if topics.contains_key(&topic) || unknown.contains_key(&topic) || !filter.accepts(&topic) {
                    continue;
                }
                let Some(type_name) = abot_msgs::ros_name_of_dds(&data.type_name) else { continue };
                let Some(info) = abot_msgs::type_info(&type_name) else {
                    log::warn!("not recording {topic}: unknown type {type_name}");
                    unknown.insert(topic, type_name);
                    continue;
                };
                let recorded = RecordedQos {
                    reliable: !matches!(data.reliability, Some(policy::Reliability::BestEffort)),
                    transient_local: matches!(data.durability, Some(policy::Durability::TransientLocal)),
                    depth: 10,
                };
                let sub = subscribe(&mut shell.node, &topic, &type_name, reader_qos(&recorded)).expect("known type")?;
                bag.add_topic(&topic, info, recorded)?;
                log::info!("recording {topic} ({type_name})");
                topics.insert(topic, sub);
            }
        }
        for (topic, sub) in topics.iter_mut() {
            for payload in sub.drain() {
                let now = wall_ns();
                bag.write(topic, now, now, &payload)?;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let count = bag.message_count();
    let dir = bag.finish()?;
    println!("recorded {count} messages on {} topics into {}", topics.len(), dir.display());
    Ok(ExitCode::SUCCESS)
}

/// How to replay.
pub struct ReplayOptions {
    pub rate: f64,
    pub fast: bool,
    pub include: Option<String>,
    pub exclude: Option<String>,
    pub remap: Vec<String>,
    pub looping: bool,
    pub clock: bool,
    pub wait_s: f64,
}

fn remap_table(remap: &[String]) -> Result<BTreeMap<String, String>> {
    remap
        .iter()
        .map(|r| match r.split_once(":=") {
            Some((from, to)) if from.starts_with('/') && to.starts_with('/') => Ok((from.to_string(), to.to_string())),
            _ => bail!("remap `{r}`: expected /from:=/to"),
        })
        .collect()
}

fn report_damage(recording: &Recording, bag: &Path) {
    if let Some(d) = &recording.damage {
        eprintln!(
            "warning: {}: readable up to offset {} ({} messages); there: {}",
            bag.display(),
            d.offset,
            recording.messages.len(),
            d.what
        );
    }
}

/// Publishes a bag back into DDS at ×rate (or as fast as possible), with `/clock` from the
/// recorded times.
pub fn replay(bag: &Path, options: ReplayOptions) -> Result<ExitCode> {
    let recording = abot_recorder::read(bag)?;
    report_damage(&recording, bag);
    let filter = TopicFilter::new(options.include.as_deref(), options.exclude.as_deref()).context("topic filter")?;
    let remap = remap_table(&options.remap)?;
    let mut shell = Shell::start(&NodeSetup::from_node_file(NodeFile::loopback("replay"))?)?;
    let mut publishers: BTreeMap<u16, Box<dyn RawPublisher>> = BTreeMap::new();
    for (&id, channel) in &recording.channels {
        // With --clock the replay is the clock: the recorded one would contradict it.
        if !filter.accepts(&channel.topic) || (options.clock && channel.topic == topics::CLOCK.name) {
            continue;
        }
        let topic = remap.get(&channel.topic).cloned().unwrap_or_else(|| channel.topic.clone());
        match advertise(&mut shell.node, &topic, &channel.type_name, writer_qos(&channel.qos)) {
            Some(publisher) => {
                publishers.insert(id, publisher?);
            }
            None => log::warn!("not replaying {}: unknown type {}", channel.topic, channel.type_name),
        }
    }
    let mut clock = if options.clock {
        Some(Publisher::<ClockMsg>::new(&mut shell.node, topics::CLOCK.name, qos::sensor())?)
    } else {
        None
    };
    // Let subscribers discover the new writers before the first sample (volatile topics).
    std::thread::sleep(Duration::from_secs_f64(options.wait_s));
    let Some(first) = recording.messages.first().map(|m| m.log_time) else {
        println!("nothing to replay");
        return Ok(ExitCode::SUCCESS);
    };
    let span = recording.messages.last().map_or(0, |m| m.log_time - first);
    loop {
        let start = monotonic_ns();
        let mut published = 0u64;
        for message in &recording.messages {
            if shell.should_stop() {
                return Ok(ExitCode::SUCCESS);
            }
            let Some(publisher) = publishers.get_mut(&message.channel) else { continue };
            if !options.fast {
                let due = start + ((message.log_time - first) as f64 / options.rate) as i64;
                abot_runtime::time::sleep_until_monotonic(due);
            }
            if let Some(clock) = clock.as_mut() {
                clock.publish(ClockMsg { clock: to_ros_time(message.log_time as i64) });
            }
            if let Err(e) = publisher.publish(&message.data) {
                log::warn!("skipping a sample on {}: {e}", recording.channel(message).topic);
                continue;
            }
            published += 1;
        }
        let wall = (monotonic_ns() - start) as f64 / 1e9;
        println!(
            "replayed {published} messages ({:.2} s of recording) in {wall:.2} s: {:.1}x real time",
            span as f64 / 1e9,
            span as f64 / 1e9 / wall.max(1e-9)
        );
        if !options.looping {
            // Reliable samples still in flight would die with the process: let them land.
            std::thread::sleep(Duration::from_secs_f64(options.wait_s));
            return Ok(ExitCode::SUCCESS);
        }
    }
}

/// Like `ros2 bag info`: topics, types, counts, rates and duration; the valid prefix of a damaged file.
pub fn info(bag: &Path) -> Result<ExitCode> {
    let recording = abot_recorder::read(bag)?;
    let (first, last) = match (recording.messages.first(), recording.messages.iter().map(|m| m.log_time).max()) {
        (Some(f), Some(l)) => (f.log_time, l),
        _ => (0, 0),
    };
    let duration = (last - first) as f64 / 1e9;
    println!("Files:        {}", abot_recorder::bag::mcap_path(bag)?.display());
    println!("Profile:      {}", recording.profile);
    println!("Duration:     {duration:.3} s");
    println!("Start:        {:.3} s since the epoch", first as f64 / 1e9);
    println!("Messages:     {}", recording.messages.len());
    let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
    for m in &recording.messages {
        *counts.entry(m.channel).or_default() += 1;
    }
    println!("Topic information:");
    for (id, channel) in &recording.channels {
        let count = counts.get(id).copied().unwrap_or(0);
        let rate = if duration > 0.0 { count as f64 / duration } else { 0.0 };
        println!(
            "  Topic: {:<24} | Type: {:<30} | Count: {count:>7} | Rate: {rate:>7.1} Hz | Serialization: {} | QoS: {}",
            channel.topic,
            channel.type_name,
            channel.encoding,
            if channel.qos.reliable { "reliable" } else { "best effort" }
        );
    }
    match &recording.damage {
        None => Ok(ExitCode::SUCCESS),
        Some(d) => {
            println!(
                "Damaged:      valid up to offset {} ({} messages); there: {}",
                d.offset,
                recording.messages.len(),
                d.what
            );
            Ok(ExitCode::FAILURE)
        }
    }
}
