<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for every GLAMR-ROS process (set through FASTRTPS_DEFAULT_PROFILES_FILE by
  glamr_ros.rosenv). Why: the default shared-memory segment is smaller than one 640x480 rgb8
  image, so best-effort image streams lost 60-70 % of frames between processes. A 32 MB SHM
  segment carries full-size images; UDPv4 stays as the fallback transport but only on the
  loopback interface (discovery is localhost-only too, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
  Measured facts: /work/shared/notes/ros2-from-pip.md ("Transport").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>glamr_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>glamr_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="glamr_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>glamr_shm</transport_id>
        <transport_id>glamr_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <!-- Discovery of processes that start at the same moment: with the defaults (5 initial
           announcements 100 ms apart, then one every 3 s) a participant whose first
           announcements were sent before the other's receiver was up stayed unmatched for up to
           3 s; measured, a recorder started right after a /diagnostics listener never matched it
           in 1 of 3 manual runs and 5 of 6 test runs. 20 x 100 ms, then every 1 s. -->
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>1</sec>
          </leaseAnnouncement>
          <initialAnnouncements>
            <count>20</count>
            <period>
              <nanosec>100000000</nanosec>
            </period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
