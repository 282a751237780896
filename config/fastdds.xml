<?xml version="1.0" encoding="UTF-8" ?>
<!--
  pitch_sim's Fast DDS profile: reliable topics repair a lost sample within milliseconds.

  In lockstep one state or command is in flight at a time, so nothing that follows reveals a
  lost sample; it is repaired only when the writer's periodic heartbeat asks the reader what it
  is missing. Fast DDS's default period is 3 s (longer than the plant's command_timeout); here
  it is 10 ms, and readers and writers answer heartbeats and NACKs at once instead of after
  5 ms. A writer sends periodic heartbeats only while a reader has not acknowledged everything,
  so an idle topic costs nothing. Applies to every data writer and reader of the process (the
  default profiles), whatever its topic or namespace. Why and what it costs: doc/nodes.md,
  "Over a network"; bench/results/network.md.

  pitch-sim run loads it; for ros2 run, in every process of the loop (plant, controller,
  recorder; your own controller too):
      export FASTRTPS_DEFAULT_PROFILES_FILE=<share/pitch_sim>/config/fastdds.xml
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="pitch_sim_writer" is_default_profile="true">
      <times>
        <initialHeartbeatDelay><sec>0</sec><nanosec>0</nanosec></initialHeartbeatDelay>
        <heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
        <nackSupressionDuration><sec>0</sec><nanosec>0</nanosec></nackSupressionDuration>
      </times>
    </data_writer>
    <data_reader profile_name="pitch_sim_reader" is_default_profile="true">
      <times>
        <initialAcknackDelay><sec>0</sec><nanosec>0</nanosec></initialAcknackDelay>
        <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
      </times>
    </data_reader>
  </profiles>
</dds>
