<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile for tests, demos and benchmarks (scripts/netns-run sets it):
     UDP on 127.0.0.1 only, plus shared memory between processes of this host; and
     reliable writers that announce what they hold every 50 ms instead of every 3 s, so
     a sample a reader missed (a discovery race at start-up, a full shared-memory queue
     while the recorder is starved) is resent within about 50 ms. With 3 s, a writer
     that publishes a few times a second (diagnostics) can have its later samples held
     back that long, past the end of a short recorded run. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>host_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loopback_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>loopback_udp</transport_id>
        <transport_id>host_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="prompt_repair_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
