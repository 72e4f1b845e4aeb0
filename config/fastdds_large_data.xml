<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile for camera-sized messages on one machine.
     Jazzy's default shared-memory segment (512 KB) is smaller than one 1280x960 rgb8
     image (3.7 MB), so images fall back to UDP fragments, and with best-effort
     (sensor-data) QoS most frames are lost (measured: 0-2 of 10 arrive). A 32 MB
     segment carries them over shared memory: 10 of 10 arrive. UDP stays for
     discovery and for peers on other hosts. scripts/setup_env.sh exports
     FASTRTPS_DEFAULT_PROFILES_FILE to this file unless you set your own.
     Between hosts the images go as UDP fragments (about 57 per image); with the
     system's default socket buffers (212 KB: three fragments) a busy receiver drops
     most of them and the reliable repair can take longer than a frame's 10 s target
     timeout (seen once in test/test_two_hosts.py on a slow VM: no complete stereo set
     in 2 minutes). 4 MB socket buffers hold a whole image; Linux caps them at
     net.core.rmem_max / wmem_max (raise those on the hosts for more). -->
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
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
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
