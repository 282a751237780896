<?xml version="1.0" encoding="UTF-8" ?>
<!--
  pitch_sim's Fast DDS profile: a lost sample on a reliable topic is repaired within
  milliseconds instead of seconds.

  In lockstep one state or command is in flight at a time, so nothing that follows reveals a
  lost sample: it is repaired only when the writer's periodic heartbeat tells the reader what
  it should have, the reader answers with a NACK and the writer resends. Fast DDS's default
  heartbeat period is 3 s (longer than the plant's command_timeout); here it is 10 ms, and the
  writer resends at once on a NACK (default: after 5 ms). A writer sends periodic heartbeats
  only while a reader has not acknowledged everything, so an idle topic costs nothing. Readers
  keep Fast DDS's 5 ms heartbeat response delay (answering at once measured no better). Measured
  against 2 ms and 40 ms periods and Fast DDS's defaults in bench/results/network.md.

  Applies to every data writer of the process (the default profile), whatever its topic or
  namespace. Why, and what it costs: doc/nodes.md "Over a network"; bench/results/network.md.
  Every pitch_sim process loads it, however started (pitch_sim/dds.py; PITCH_SIM_DDS_PROFILE=none
  gives Fast DDS's defaults). Your own controller process on another computer loads it with
      export FASTRTPS_DEFAULT_PROFILES_FILE=<share/pitch_sim>/config/fastdds.xml
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="pitch_sim_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
      </times>
    </data_writer>
  </profiles>
</dds>
