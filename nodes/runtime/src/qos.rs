//! QoS presets. ros2-client's own defaults are not ROS 2's, so every topic names one of these.

use std::time::Duration;

use abot_msgs::topic::QosPreset;
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};

/// How long a reliable publish may wait for send-window space before it fails: short, because a
/// control loop must never stall on a slow subscriber.
const PUBLISH_WAIT: Duration = Duration::from_millis(2);

fn reliable() -> Reliability {
    Reliability::Reliable { when_full: WhenFull::Wait(PUBLISH_WAIT) }
}

/// ROS 2's default profile: reliable, volatile, keep last 10.
pub fn ros_default() -> QosProfile {
    QosProfile::publisher_default()
        .reliability(reliable())
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// Sensor data (ROS 2 `SensorDataQoS`, depth 1): best effort, volatile, keep last 1.
pub fn sensor() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
}

/// Control commands: reliable, volatile, keep last 1 (only the newest command matters).
pub fn command() -> QosProfile {
    ros_default().history(History::KeepLast { depth: 1 })
}

/// Latched state (e-stop, behavior state): reliable, transient local, keep last 1, so a late
/// subscriber sees the current value.
pub fn latched() -> QosProfile {
    command().durability(Durability::TransientLocal)
}

/// The reliable half of `Subscription::from_any`: reliable, volatile, keep last `depth`.
pub fn reliable_reader(depth: usize) -> QosProfile {
    ros_default().history(History::KeepLast { depth })
}

/// The best-effort half of `Subscription::from_any`: best effort, volatile, keep last `depth`.
pub fn best_effort_reader(depth: usize) -> QosProfile {
    sensor().history(History::KeepLast { depth })
}

/// The latched third of a foreign latched topic's subscription: reliable, transient local, keep
/// last `depth` (as deep as the others, so that none of the three runs ahead and hides a sample).
pub fn latched_reader(depth: usize) -> QosProfile {
    latched().history(History::KeepLast { depth })
}

/// A declared topic's preset (`msgs/topics.yaml`).
pub fn preset(preset: QosPreset) -> QosProfile {
    match preset {
        QosPreset::Default => ros_default(),
        QosPreset::Sensor => sensor(),
        QosPreset::Command => command(),
        QosPreset::Latched => latched(),
    }
}

/// A preset by its launch-config name.
pub fn by_name(name: &str) -> Option<QosProfile> {
    Some(match name {
        "default" => ros_default(),
        "sensor" => sensor(),
        "command" => command(),
        "latched" => latched(),
        _ => return None,
    })
}
