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

  Discovery: a participant announces itself 10 times 100 ms apart when it starts, then every
  1 s (Fast DDS's default: 5 times, then every 3 s). A participant that missed another's first
  announcements finds it at its next periodic one: with the default, the nodes of a run
  (started within a second of one another) often waited 3 s for each other, and a node that
  joins a running loop (a second controller, a recorder, a viewer) was seen up to 3 s late. A
  short `pitch-sim run pd` took 3 s longer in 6 runs of 8 with the default, 0 of 8 with this
  profile (mean wall 4.27 s against 2.11 s, CPU 1.88 s against 1.58 s: bench/discovery.py,
  bench/results/discovery.md).

  Applies to every participant and data writer of the process (the default profiles), whatever
  its topic or namespace. Why, and what it costs: doc/nodes.md "Over a network"; bench/results/network.md.
  Every pitch_sim process loads it, however started (pitch_sim/dds.py; PITCH_SIM_DDS_PROFILE=none
  gives Fast DDS's defaults). Your own controller process on another computer loads it with
      export FASTRTPS_DEFAULT_PROFILES_FILE=<share/pitch_sim>/config/fastdds.xml
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="pitch_sim_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>1</sec><nanosec>0</nanosec></leaseAnnouncement>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="pitch_sim_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
      </times>
    </data_writer>
  </profiles>
</dds>
