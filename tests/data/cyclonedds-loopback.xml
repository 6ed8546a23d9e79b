<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration for tests: loopback only, unicast discovery, so tests neither
     leave the machine nor depend on multicast (often off in containers and CI). Use with
     CYCLONEDDS_URI=file://<this file>, set before the first participant is created.
     ParticipantIndex auto gives each participant its own unicast port; the peer 127.0.0.1
     (without a port) makes discovery probe the ports of the first indices on loopback, which is
     how two processes find each other without multicast. -->
<CycloneDDS>
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <Peers>
        <Peer Address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
