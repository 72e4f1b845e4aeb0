<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile for camera-sized messages on one machine.
     Jazzy's default shared-memory segment (512 KB) is smaller than one 1280x960 rgb8
     image (3.7 MB), so images fall back to UDP fragments, and with best-effort
     (sensor-data) QoS most frames are lost (measured: 0-2 of 10 arrive). A 32 MB
     segment carries them over shared memory: 10 of 10 arrive. UDP stays for
     discovery and for peers on other hosts. scripts/setup_env.sh exports
     FASTRTPS_DEFAULT_PROFILES_FILE to this file unless you set your own. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>16777216</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="grasp_fce_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
