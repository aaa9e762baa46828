<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS defaults for the friction_arm nodes (nodes/common.py: FAST_DDS_PROFILE).

  A reliable writer learns what its readers miss only from their replies to its
  heartbeats. Fast DDS sends one every 3 s by default: a datagram lost at the end of a
  stream was repaired up to 3 s later, and a node stopping waited that long for the
  acknowledgements of its last messages. Every 50 ms costs next to nothing at 5 kHz.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="friction_arm_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
