<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant defaults for hdb_collab on one machine (FASTRTPS_DEFAULT_PROFILES_FILE).

  A restarted node is found by the others when they next announce themselves: with Fast DDS's
  default announcement period (3 s) a node killed and restarted could wait up to 3 s to be matched
  again. Announcing every 0.1 s, and a new participant ten times at 50 ms as it starts, brings that
  well under a second (at 0.25 s and Fast DDS's 5 initial announcements at 0.1 s, a synthesiser,
  which must find three peers, took up to 1.5 s); a 5 s lease forgets a killed node's endpoints
  after 5 s instead of 20 s. The extra traffic is one small message per participant per 0.1 s.

  A reliable writer tells a reader that joins late, in a heartbeat, where its samples start; when
  the first heartbeat races the reader's discovery of the writer, the reader can hold the
  writer's samples until the next one (Fast DDS pull request 532 describes the race). A restarted
  synthesiser waited so for its first path: over 12 runs of the restart test (test_faults) its
  first trajectory came a median 0.32 s after it was ready (at most 0.64 s) with Fast DDS's
  default heartbeat period, 0.17 s (at most 0.43 s) with 0.1 s. A writer sends a heartbeat only
  while a reader has not acknowledged all of its samples.

  hdb_collab's process helper (live.processes) sets this file for every node it starts.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="hdb_collab_localhost" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>5</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>100000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="hdb_collab_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
