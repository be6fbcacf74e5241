<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile the package's processes load unless the user sets their own
     (cm_base/rosenv.py). Sample buffers are allocated per sample and
     freed (DYNAMIC) instead of rmw_fastrtps' default pool that grows every buffer to the
     largest sample it ever held (PREALLOCATED_WITH_REALLOC): with that pool a stream
     mixing small and 11 MB blocks grew resident memory by ~11 MB per burst, without
     bound in sight (test_hardening_fuzz). Publication stays asynchronous, as rmw_fastrtps'
     default is. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <publisher profile_name="cm_sim_publisher" is_default_profile="true">
      <qos><publishMode><kind>ASYNCHRONOUS</kind></publishMode></qos>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </publisher>
    <subscriber profile_name="cm_sim_subscriber" is_default_profile="true">
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </subscriber>
  </profiles>
</dds>
