<?xml version="1.0" encoding="UTF-8"?>
<!-- pam-rigs, pam-run's Fast DDS profile wherever it does not use fastdds_udp_loopback.xml (transport
     `shm`, or `udp` with the discovery range SUBNET or SYSTEM_DEFAULT) and no profile of the user's own
     is set: the transports stay what rmw_fastrtps and Fast DDS choose, only the writers' heartbeat
     changes. See pam_tools/run/transport.py. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <!-- every writer's heartbeat every 50 ms instead of Fast DDS's 3 s: the readers' acknowledgements
         (the regulator/emergency_stop service's confirmation waits for them: it always timed out) and
         the repair of a lost datagram come within about that. The same block as fastdds_udp_loopback.xml -->
    <data_writer profile_name="pam_writers" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
