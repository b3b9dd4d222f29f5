<?xml version="1.0" encoding="UTF-8"?>
<!-- pam-rigs, `pam-run --transport udp` (not the default: shm) on one host: UDP over the loopback alone.
     rmw_fastrtps gives ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST its own transports (shared memory +
     UDP) and ignores FASTDDS_BUILTIN_TRANSPORTS there, so pam-run starts its nodes with the range
     SUBNET (rmw then leaves the transports to this default profile) and this profile confines them
     to the host as LOCALHOST does: UDPv4 on 127.0.0.1 only, no multicast, localhost as the initial
     peer, 32 participants per host (rmw's LOCALHOST figure). See pam_tools/transport.py. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>pam_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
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
  </profiles>
</dds>
