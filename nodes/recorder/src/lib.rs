//! Record and replay: rosbag2-compatible MCAP bags of the graph's topics (`bag`), topics of any
//! known type as raw payloads (`dds`), and which topics to take (`TopicFilter`).

pub mod bag;
pub mod dds;

pub use bag::{read, BagWriter, Damage, RecordedQos, Recording};

/// Include/exclude regular expressions over ROS topic names.
#[derive(Debug, Clone, Default)]
pub struct TopicFilter {
    include: Option<regex::Regex>,
    exclude: Option<regex::Regex>,
}

impl TopicFilter {
    pub fn new(include: Option<&str>, exclude: Option<&str>) -> Result<TopicFilter, regex::Error> {
        Ok(TopicFilter {
            include: include.map(regex::Regex::new).transpose()?,
            exclude: exclude.map(regex::Regex::new).transpose()?,
        })
    }

    pub fn accepts(&self, topic: &str) -> bool {
        self.include.as_ref().is_none_or(|r| r.is_match(topic))
            && !self.exclude.as_ref().is_some_and(|r| r.is_match(topic))
    }
}

/// The ROS topic name of a DDS topic name (`rt/tutu/lowstate` -> `/tutu/lowstate`); None for DDS
/// topics that are not ROS topics (services, discovery).
pub fn ros_topic_of_dds(dds_topic: &str) -> Option<String> {
    dds_topic.strip_prefix("rt/").map(|t| format!("/{t}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_include_then_exclude() {
        let f = TopicFilter::new(Some("^/tutu/"), Some("lowcmd")).unwrap();
        assert!(f.accepts("/tutu/lowstate"));
        assert!(!f.accepts("/tutu/lowcmd"));
        assert!(!f.accepts("/clock"));
        assert!(TopicFilter::default().accepts("/anything"));
        assert!(TopicFilter::new(Some("("), None).is_err());
    }

    #[test]
    fn dds_names_map_to_ros_names() {
        assert_eq!(ros_topic_of_dds("rt/tutu/lowstate").as_deref(), Some("/tutu/lowstate"));
        assert_eq!(ros_topic_of_dds("ros_discovery_info"), None);
        assert_eq!(
            abot_msgs::ros_name_of_dds("abot_msgs::msg::dds_::LowState_").as_deref(),
            Some("abot_msgs/msg/LowState")
        );
    }
}
