<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile that modular-vtol run and demo give their nodes when no profile is
     set (FASTRTPS_DEFAULT_PROFILES_FILE, FASTDDS_DEFAULT_PROFILES_FILE): the writers of
     fastdds_loopback.xml, Fast DDS's own transports. Reliable writers announce what
     they hold every 50 ms instead of every 3 s, so a sample a reader missed is resent
     at once and the recorder's bag is whole at the end of a run. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="prompt_repair_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
