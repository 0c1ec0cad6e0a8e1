//! Structured logs: one line per record, `time level node target: message`, to stderr.
//! `ABOT_LOG` sets the level (error, warn, info, debug, trace); DDS internals log errors only.

use std::io::Write;
use std::sync::OnceLock;

struct Logger {
    node: String,
    level: log::LevelFilter,
}

impl log::Log for Logger {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        let target = metadata.target();
        let quiet_dependency =
            target.starts_with("rustdds") || target.starts_with("ros2_client") || target.starts_with("mio");
        // Tearing down DDS after a stop request makes RustDDS report every socket it closes.
        if quiet_dependency && crate::node::shutting_down() {
            return false;
        }
        // RustDDS warns on every send to a peer that has just left: errors only from it.
        let limit = if quiet_dependency { self.level.min(log::LevelFilter::Error) } else { self.level };
        metadata.level() <= limit
    }

    fn log(&self, record: &log::Record) {
        if record.level() == log::Level::Error && record.target().starts_with("rustdds") {
            note_dds_failure(&record.args().to_string());
        }
        if !self.enabled(record.metadata()) {
            return;
        }
        let now = crate::time::to_ros_time(
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64),
        );
        let line = format!(
            "{}.{:06} {:<5} {} {}: {}\n",
            now.sec,
            now.nanosec / 1000,
            record.level(),
            self.node,
            record.target(),
            record.args()
        );
        let _ = std::io::stderr().lock().write_all(line.as_bytes());
    }

    fn flush(&self) {}
}

static LOGGER: OnceLock<Logger> = OnceLock::new();

/// What RustDDS 0.15 logs as its participant event loop or its discovery loop ends (the process
/// would go on deaf and mute): the node loop sees it and exits non-zero, so the launcher notices.
const DDS_LOOP_ENDED: [&str; 2] = ["dp_event_loop poll failed", "Failed in waiting of poll in discovery"];

static DDS_FAILURE: OnceLock<String> = OnceLock::new();

fn note_dds_failure(message: &str) {
    if DDS_LOOP_ENDED.iter().any(|m| message.contains(m)) {
        let _ = DDS_FAILURE.set(message.to_string());
    }
}

/// Records that a part of this process's DDS stopped working (the ROS spinner ended), so that the
/// node loop exits non-zero as for a dead event loop.
pub(crate) fn report_dds_failure(why: String) {
    log::error!("{why}");
    let _ = DDS_FAILURE.set(why);
}

/// Why this process's DDS stopped working, once it has.
pub fn dds_failure() -> Option<&'static str> {
    DDS_FAILURE.get().map(String::as_str)
}

/// Installs the logger for this process (once; later calls are ignored).
pub fn init(node: &str) {
    let level = std::env::var("ABOT_LOG").ok().and_then(|l| l.parse().ok()).unwrap_or(log::LevelFilter::Info);
    let logger = LOGGER.get_or_init(|| Logger { node: node.to_string(), level });
    if log::set_logger(logger).is_ok() {
        // Errors always reach the logger (it watches DDS's for a dead event loop), shown or not.
        log::set_max_level(logger.level.max(log::LevelFilter::Error));
    }
}
