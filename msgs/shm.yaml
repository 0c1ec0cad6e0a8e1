# The graph's shared-memory channels (iceoryx2 publish-subscribe), declared once: data too big for
# DDS (RustDDS takes tens of ms for a LiDAR scan; docs/ARCHITECTURE.md). Rust reads this file at
# build time (`abot_msgs::shm`), Python at import (`abot_msgs_py.shm`).
#
# A channel's iceoryx2 service is `abot/domain<ROS_DOMAIN_ID>/<name>`, so graphs on different DDS
# domains (tests, parallel evaluations) never share one. `element` is the payload's element type
# (a slice of them), `header` the sample's user header: iceoryx2 refuses a peer whose type name or
# layout differs. The layouts: `abot_runtime::shm` (Rust), `abot_msgs_py.shm` (Python ctypes).
- {key: lidar_scan, name: lidar/scan, element: abot::LidarPoint, header: abot::ScanHeader, rate_hz: 10}
