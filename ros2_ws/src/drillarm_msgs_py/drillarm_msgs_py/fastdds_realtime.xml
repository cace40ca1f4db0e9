<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile of drillarm's realtime node processes (docs/SPEC.md 9.1,
     "Peer loss"). A participant that dies without saying goodbye (SIGKILL, a crash, a pulled cable)
     stays matched until its lease runs out; meanwhile every reliable writer of the survivors keeps
     sending to it, and in a realtime process that writer thread runs at SCHED_FIFO. With Fast DDS's
     default lease of 20 s a killed controller made the plant's writer thread take 50-90 % of a core
     for 20 s (README, Known limitations). Each participant announces its own lease, so this
     profile bounds how long the others keep it after it dies. Set by the launcher and the test
     harness through FASTRTPS_DEFAULT_PROFILES_FILE unless the environment names a profile already;
     rmw_fastrtps still applies ROS_AUTOMATIC_DISCOVERY_RANGE on top of it. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="drillarm_realtime" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
