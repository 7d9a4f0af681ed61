<?xml version="1.0" encoding="UTF-8"?>
<!-- The CTAMD suite's Fast DDS profile: DDS traffic never leaves this machine.
     UDPv4 only on 127.0.0.1 (interfaceWhiteList) plus shared memory; the builtin
     transports (UDPv4 on every interface) are off.  Loaded through
     FASTRTPS_DEFAULT_PROFILES_FILE (scripts/env.sh, ctamd_testing.process.ros_env,
     the launch file); ctamd_runtime.network refuses to start a node without it.
     Use it with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT: with LOCALHOST,
     rmw_fastrtps adds its own locators and opens sockets on 0.0.0.0 again. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ctamd_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ctamd_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ctamd_loopback" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ctamd_udp_loopback</transport_id>
        <transport_id>ctamd_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
