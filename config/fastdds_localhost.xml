<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant defaults for hdb_collab on one machine (FASTRTPS_DEFAULT_PROFILES_FILE).

  A restarted node is found by the others when they next announce themselves: with Fast DDS's
  default announcement period (3 s) a node killed and restarted could wait up to 3 s to be matched
  again. Announcing every 0.25 s brings that under a second; a 5 s lease forgets a killed node's
  endpoints after 5 s instead of 20 s. The extra traffic is one small message per participant per
  0.25 s. hdb_collab's process helper (live.processes) sets this file for every node it starts.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="hdb_collab_localhost" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>5</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
