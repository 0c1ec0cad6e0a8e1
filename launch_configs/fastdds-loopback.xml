<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS (real ROS 2 rclpy, rmw_fastrtps) pinned to loopback for the tests' foreign ROS 2
     client: UDPv4 on 127.0.0.1 only, no shared memory, initial peers on localhost. Used as
     FASTDDS_DEFAULT_PROFILES_FILE together with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <!-- Announce to the ports of participant indices 0..11, every index a participant of the
             graph can take (RustDDS's MAX_PARTICIPANTS_PER_HOST). With Fast DDS's default of 4
             only the graph's first four participants heard rclpy; the others had to find it by
             their own announcements. -->
        <maxInitialPeersRange>12</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="loopback" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>loopback_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
