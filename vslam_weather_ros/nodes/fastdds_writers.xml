<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings that vslam_weather_ros nodes load when the user has none
  (nodes/dds_profile.py).  Only the reliable writers' heartbeat period changes: a 1.4 MB
  image travels as ~23 UDP fragments, a subscriber busy for a moment drops one, and the
  writer repairs it only after its next heartbeat (default every 3 s): the live sim then
  stalled for 2.2-2.3 s in about one run of three (bench_sim, 6 s runs).  Every 50 ms
  costs a few small packets per writer and bounds such a stall to ~50 ms.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="vslam_weather_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
