//! ROS time stamps as nanoseconds: the one time type of the cores and shells.

use crate::builtin_interfaces::msg::Time;

/// Nanoseconds since the epoch (wall) or since the simulation started (sim).
pub type Nanos = i64;

pub fn to_ros_time(ns: Nanos) -> Time {
    Time { sec: ns.div_euclid(1_000_000_000) as i32, nanosec: ns.rem_euclid(1_000_000_000) as u32 }
}

pub fn from_ros_time(t: &Time) -> Nanos {
    t.sec as i64 * 1_000_000_000 + t.nanosec as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_round_trip_including_before_zero() {
        for ns in [0, 1, 999_999_999, 1_000_000_000, -1, -1_500_000_000, 1_765_000_000_123_456_789] {
            assert_eq!(from_ros_time(&to_ros_time(ns)), ns);
        }
        assert_eq!(to_ros_time(-1), Time { sec: -1, nanosec: 999_999_999 });
    }
}
