//! rosbag2 bags with MCAP storage: a folder holding `metadata.yaml` and `<name>_0.mcap`, laid out
//! as rosbag2 writes them — profile `ros2`, one schema per type (encoding `ros2msg`, the `.msg` text
//! with its dependencies), message encoding `cdr` (with the 4-byte encapsulation header), log and
//! publish times in ns, zstd chunks, a summary section, QoS profiles in channel metadata.
//!
//! Reading walks the file record by record so that a file cut off by a kill, or corrupted, still
//! yields every message before the damage, plus the offset and nature of the damage.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use abot_msgs::TypeInfo;

/// Chunks are written when this full: a kill loses at most one chunk of messages.
const CHUNK_BYTES: u64 = 256 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("{0}")]
    Format(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io { path: path.to_path_buf(), source }
}

/// The QoS a topic was recorded with, stored as rosbag2's `offered_qos_profiles`.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedQos {
    pub reliable: bool,
    pub transient_local: bool,
    pub depth: usize,
}

impl RecordedQos {
    /// rosbag2's YAML list of offered profiles (one per publisher; we store the one we used).
    pub fn to_yaml(&self) -> String {
        format!(
            "- history: 1\n  depth: {}\n  reliability: {}\n  durability: {}\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false",
            self.depth,
            if self.reliable { 1 } else { 2 },
            if self.transient_local { 1 } else { 2 },
        )
    }

    pub fn from_yaml(text: &str) -> RecordedQos {
        let field = |name: &str| {
            text.lines()
                .find_map(|l| l.trim().trim_start_matches("- ").strip_prefix(&format!("{name}: ")).map(str::to_string))
        };
        RecordedQos {
            reliable: field("reliability").as_deref() != Some("2"),
            transient_local: field("durability").as_deref() == Some("1"),
            depth: field("depth").and_then(|d| d.parse().ok()).unwrap_or(10),
        }
    }
}

struct TopicEntry {
    channel: u16,
    type_name: String,
    qos: RecordedQos,
    count: u64,
}

/// Writes one bag folder.
pub struct BagWriter {
    dir: PathBuf,
    mcap_name: String,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    schemas: BTreeMap<String, u16>,
    topics: BTreeMap<String, TopicEntry>,
    sequence: u32,
    first: Option<u64>,
    last: u64,
}

impl BagWriter {
    /// Creates `dir` (which must not exist yet) with the MCAP file inside.
    pub fn create(dir: &Path) -> Result<BagWriter, BagError> {
        if dir.exists() {
            return Err(BagError::Format(format!("{} already exists", dir.display())));
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("bag").to_string();
        let mcap_name = format!("{name}_0.mcap");
        let path = dir.join(&mcap_name);
        let file = File::create(&path).map_err(io(&path))?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("abot-recorder ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(file))?;
        Ok(BagWriter {
            dir: dir.to_path_buf(),
            mcap_name,
            writer: Some(writer),
            schemas: BTreeMap::new(),
            topics: BTreeMap::new(),
            sequence: 0,
            first: None,
            last: 0,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Declares a topic (once) with its type and the QoS it was recorded with.
    pub fn add_topic(&mut self, topic: &str, info: &TypeInfo, qos: RecordedQos) -> Result<(), BagError> {
        if self.topics.contains_key(topic) {
            return Ok(());
        }
        let writer = self.writer.as_mut().expect("bag not finished");
        let type_name = (info.ros_type_name)();
        let schema = match self.schemas.get(&type_name) {
            Some(&id) => id,
            None => {
                let id = writer.add_schema(&type_name, "ros2msg", info.schema.as_bytes())?;
                self.schemas.insert(type_name.clone(), id);
                id
            }
        };
        let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), qos.to_yaml())]);
        let channel = writer.add_channel(schema, topic, "cdr", &metadata)?;
        self.topics.insert(topic.to_string(), TopicEntry { channel, type_name, qos, count: 0 });
        Ok(())
    }

    /// Writes one serialized message (encapsulation header included) received at `log_time` ns.
    pub fn write(&mut self, topic: &str, log_time: u64, publish_time: u64, payload: &[u8]) -> Result<(), BagError> {
        let entry =
            self.topics.get_mut(topic).ok_or_else(|| BagError::Format(format!("topic {topic} was not added")))?;
        let header =
            mcap::records::MessageHeader { channel_id: entry.channel, sequence: self.sequence, log_time, publish_time };
        self.writer.as_mut().expect("bag not finished").write_to_known_channel(&header, payload)?;
        entry.count += 1;
        self.sequence = self.sequence.wrapping_add(1);
        self.first = Some(self.first.map_or(log_time, |f| f.min(log_time)));
        self.last = self.last.max(log_time);
        Ok(())
    }

    pub fn message_count(&self) -> u64 {
        self.topics.values().map(|t| t.count).sum()
    }

    /// Writes the summary and `metadata.yaml`.
    pub fn finish(mut self) -> Result<PathBuf, BagError> {
        if let Some(mut writer) = self.writer.take() {
            writer.finish()?;
        }
        let start = self.first.unwrap_or(0);
        let mut yaml = String::from("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n");
        yaml += &format!("  duration:\n    nanoseconds: {}\n", self.last.saturating_sub(start));
        yaml += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
        yaml += &format!("  message_count: {}\n  topics_with_message_count:\n", self.message_count());
        for (topic, entry) in &self.topics {
            yaml += &format!(
                "    - topic_metadata:\n        name: {topic}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles: {:?}\n      message_count: {}\n",
                entry.type_name,
                entry.qos.to_yaml(),
                entry.count
            );
        }
        yaml += "  compression_format: \"\"\n  compression_mode: \"\"\n";
        yaml += &format!("  relative_file_paths:\n    - {}\n", self.mcap_name);
        yaml += &format!(
            "  files:\n    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: {}\n      message_count: {}\n",
            self.mcap_name,
            self.last.saturating_sub(start),
            self.message_count()
        );
        let path = self.dir.join("metadata.yaml");
        std::fs::File::create(&path).and_then(|mut f| f.write_all(yaml.as_bytes())).map_err(io(&path))?;
        Ok(self.dir.clone())
    }
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub topic: String,
    pub type_name: String,
    pub encoding: String,
    pub qos: RecordedQos,
}

/// One recorded message.
#[derive(Debug, Clone)]
pub struct Recorded {
    pub channel: u16,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// Where and why a file stops being readable.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    pub offset: u64,
    pub what: String,
}

/// Everything readable in one MCAP file, in file order.
#[derive(Debug, Default)]
pub struct Recording {
    pub profile: String,
    /// Schema id -> type name (`pkg/msg/Name`).
    pub schemas: BTreeMap<u16, String>,
    pub channels: BTreeMap<u16, Channel>,
    pub messages: Vec<Recorded>,
    /// None for a complete file (footer and end magic present); else where reading had to stop.
    pub damage: Option<Damage>,
}

impl Recording {
    pub fn channel(&self, message: &Recorded) -> &Channel {
        &self.channels[&message.channel]
    }
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// No chunk we write, or would accept, is larger than this uncompressed.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The `.mcap` file of a bag folder (or the path itself when it is a file).
pub fn mcap_path(bag: &Path) -> Result<PathBuf, BagError> {
    if bag.is_file() {
        return Ok(bag.to_path_buf());
    }
    let entries = std::fs::read_dir(bag).map_err(io(bag))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    files.into_iter().next().ok_or_else(|| BagError::Format(format!("{}: no .mcap file", bag.display())))
}

/// Reads a bag folder or an MCAP file.
pub fn read(bag: &Path) -> Result<Recording, BagError> {
    let path = mcap_path(bag)?;
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    read_bytes(&bytes)
}

/// Reads MCAP bytes record by record, stopping at the first damaged record.
pub fn read_bytes(bytes: &[u8]) -> Result<Recording, BagError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(BagError::Format("not an MCAP file (no magic bytes at offset 0)".into()));
    }
    let mut recording = Recording::default();
    let mut offset = MAGIC.len();
    let mut saw_footer = false;
    while offset < bytes.len() {
        if saw_footer {
            if &bytes[offset..] != MAGIC {
                recording.damage =
                    Some(Damage { offset: offset as u64, what: "bytes after the footer are not the end magic".into() });
            }
            return Ok(recording);
        }
        let (opcode, body) = match next_record(bytes, offset) {
            Ok(record) => record,
            Err(what) => {
                recording.damage = Some(Damage { offset: offset as u64, what: format!("{what} (file cut off)") });
                return Ok(recording);
            }
        };
        if let Err(what) = take_record(&mut recording, opcode, body) {
            recording.damage = Some(Damage { offset: offset as u64, what });
            return Ok(recording);
        }
        saw_footer = opcode == 0x02;
        offset += 9 + body.len();
    }
    if !saw_footer {
        recording.damage =
            Some(Damage { offset: offset as u64, what: "file ends without a footer (writer did not finish)".into() });
    }
    Ok(recording)
}

/// The record at `at`: opcode and body, checked to lie inside `bytes`.
fn next_record(bytes: &[u8], at: usize) -> Result<(u8, &[u8]), String> {
    if bytes.len() - at < 9 {
        return Err(format!("truncated record header ({} of 9 bytes)", bytes.len() - at));
    }
    let opcode = bytes[at];
    let length = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
    let available = (bytes.len() - at - 9) as u64;
    if length > available {
        return Err(format!("record 0x{opcode:02x} claims {length} bytes, only {available} left"));
    }
    Ok((opcode, &bytes[at + 9..at + 9 + length as usize]))
}

fn take_record(recording: &mut Recording, opcode: u8, body: &[u8]) -> Result<(), String> {
    use mcap::records::Record;
    let record = mcap::read::parse_record(opcode, body).map_err(|e| format!("record 0x{opcode:02x}: {e}"))?;
    match record {
        Record::Header(h) => recording.profile = h.profile,
        Record::Chunk { header, data } => {
            // A damaged header must not make us allocate what it claims: zstd does not expand
            // data by more than this.
            const MAX_EXPANSION: u64 = 1024;
            if header.uncompressed_size > MAX_CHUNK_BYTES
                || header.uncompressed_size > data.len() as u64 * MAX_EXPANSION + 4096
            {
                return Err(format!(
                    "chunk claims {} uncompressed bytes from {} compressed: implausible",
                    header.uncompressed_size,
                    data.len()
                ));
            }
            // Decompressed here, into at most the size the header states, and walked with the
            // same bounds checks as the file: garbage inside cannot ask for more memory.
            let plain = match header.compression.as_str() {
                "" => data.into_owned(),
                "zstd" => zstd::bulk::decompress(&data, header.uncompressed_size as usize)
                    .map_err(|e| format!("chunk: zstd: {e}"))?,
                other => return Err(format!("chunk: compression `{other}` is not supported")),
            };
            if plain.len() as u64 != header.uncompressed_size {
                return Err(format!(
                    "chunk: {} bytes decompressed, header says {}",
                    plain.len(),
                    header.uncompressed_size
                ));
            }
            let mut at = 0;
            while at < plain.len() {
                let (opcode, body) = next_record(&plain, at).map_err(|e| format!("inside chunk at {at}: {e}"))?;
                let inner = mcap::read::parse_record(opcode, body).map_err(|e| format!("inside chunk at {at}: {e}"))?;
                take_inner(recording, inner)?;
                at += 9 + body.len();
            }
        }
        other => take_inner(recording, other)?,
    }
    Ok(())
}

fn take_inner(recording: &mut Recording, record: mcap::records::Record) -> Result<(), String> {
    use mcap::records::Record;
    match record {
        Record::Schema { header, .. } => {
            recording.schemas.insert(header.id, header.name);
        }
        Record::Channel(c) => {
            let qos = c.metadata.get("offered_qos_profiles").map(|y| RecordedQos::from_yaml(y));
            let type_name = recording
                .schemas
                .get(&c.schema_id)
                .cloned()
                .ok_or_else(|| format!("channel {} ({}) uses unknown schema {}", c.id, c.topic, c.schema_id))?;
            recording.channels.insert(
                c.id,
                Channel {
                    topic: c.topic,
                    type_name,
                    encoding: c.message_encoding,
                    qos: qos.unwrap_or(RecordedQos { reliable: true, transient_local: false, depth: 10 }),
                },
            );
        }
        Record::Message { header, data } => {
            if !recording.channels.contains_key(&header.channel_id) {
                return Err(format!("message on unknown channel {}", header.channel_id));
            }
            recording.messages.push(Recorded {
                channel: header.channel_id,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            });
        }
        _ => {}
    }
    Ok(())
}
