<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile of node_host processes (cm_base/rosenv.py): the
     package's profile (per-sample DYNAMIC buffers, see fastdds_profiles.xml) with
     SYNCHRONOUS publication. A host of 16 gearbox + diagnostics pairs publishes ~350
     samples/s; asynchronously each one woke Fast DDS's publication thread, which cost
     0.14 core of the host's 0.50 (bench: 0.35-0.42 core synchronous). The write then
     happens in the publishing thread. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <publisher profile_name="cm_sim_host_publisher" is_default_profile="true">
      <qos><publishMode><kind>SYNCHRONOUS</kind></publishMode></qos>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </publisher>
    <subscriber profile_name="cm_sim_host_subscriber" is_default_profile="true">
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </subscriber>
  </profiles>
</dds>
