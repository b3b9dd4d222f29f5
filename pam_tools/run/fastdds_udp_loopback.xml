<?xml version="1.0" encoding="UTF-8"?>
<!-- pam-rigs, pam-run's transport `udp` on one host (the default `auto` takes it where the kernel allows 4 MiB socket buffers): UDP over the loopback alone.
     rmw_fastrtps gives ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST its own transports (shared memory +
     UDP) and ignores FASTDDS_BUILTIN_TRANSPORTS there, so pam-run starts its nodes with the range
     SUBNET (rmw then leaves the transports to this default profile) and this profile confines them
     to the host, as LOCALHOST does and more strictly (rmw's LOCALHOST UDP listens on 0.0.0.0): UDPv4
     on 127.0.0.1 only, no multicast, localhost as the initial peer, 32 participants per host (rmw's
     LOCALHOST figure). Each element is needed: without the allowlist the sockets bind 0.0.0.0, without
     the unicast metatraffic locator Fast DDS adds multicast discovery (239.255.0.1), without the
     initial peer nothing is found. See pam_tools/run/transport.py. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>pam_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <!-- 4 MiB socket buffers (the kernel caps them at net.core.wmem_max / rmem_max): with the
             default 208 KiB a burst (a 1 MB string, 5 in a row) dropped 98-144 datagrams, and a
             reliable writer repairs a loss only at its next heartbeat, 3 s later -->
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaces>
          <allowlist>
            <interface name="127.0.0.1"/>
          </allowlist>
        </interfaces>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="pam_udp_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>pam_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <!-- a unicast locator and no multicast one: no multicast discovery (as rmw's LOCALHOST) -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4/></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
    <!-- every writer's heartbeat every 50 ms instead of Fast DDS's 3 s: the readers' acknowledgements
         (the regulator/emergency_stop service's confirmation waits for them: it always timed out) and
         the repair of a lost datagram come within about that. The same block as fastdds_writers.xml -->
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
