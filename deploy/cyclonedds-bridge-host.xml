<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration of a bridge host: a small computer near a group of dispensers,
     running one feeder-bridge per RS-485 line, its gateway on another machine of the farm LAN.
     Install as /etc/feeder/cyclonedds.xml on the bridge host (the units read it through
     CYCLONEDDS_URI); the gateway host gets deploy/cyclonedds-gateway-host.xml.

     - Interfaces: the LAN interface only (here eth0; a name or address="10.20.0.11"). DDS then
       never speaks on another network of the host (a modem, a VPN).
     - AllowMulticast false: farm LANs are unmanaged switches, Wi-Fi bridges and long cable runs;
       multicast there is dropped, flooded or filtered by IGMP snooping depending on the box, so
       discovery would work on one site and not the next. Unicast discovery to listed peers works
       wherever UDP between the two addresses does, and keeps DDS traffic to the hosts listed.
     - Peers: the gateway host's address. A bridge needs no other bridge. A peer without a port is
       probed on the discovery ports of participant indices 0..MaxAutoParticipantIndex.
     - ParticipantIndex auto: each process (each bridge on this host) takes the next free index, so
       its own unicast ports (domain 0: 7410 + 2 x index for discovery, 7411 + 2 x index for data);
       9 leaves room for 10 lines on one bridge host.
     Open UDP 7400-7450 between this host and the gateway host only (domain 0), and widen the
     bridge unit's IPAddressAllow= to the gateway's address (docs/deploy.md).
     tests/functional/test_netns_farm.cpp runs this layout in network namespaces. -->
<CycloneDDS>
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="eth0"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>9</MaxAutoParticipantIndex>
      <Peers>
        <!-- the gateway host -->
        <Peer Address="10.20.0.1"/>
      </Peers>
    </Discovery>
    <Tracing>
      <!-- warnings and errors to stderr, i.e. the journal -->
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
