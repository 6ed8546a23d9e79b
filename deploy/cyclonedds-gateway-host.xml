<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration of the gateway host when the bridges run on other machines of
     the farm LAN (each with deploy/cyclonedds-bridge-host.xml). Install as
     /etc/feeder/cyclonedds.xml on the gateway host.

     - Interfaces: the LAN interface only (here eth0).
     - AllowMulticast false, unicast discovery: see cyclonedds-bridge-host.xml for why.
     - Peers: every bridge host, one line each. A new bridge host is added here and its own file
       names this host; nothing else changes (the bus names in farm.json say which line is
       whose). A bridge host that is down costs only discovery packets to its address.
     - ParticipantIndex auto: the gateway is one process; a bridge that also runs on this host
       takes the next index, and finds the gateway when this host's own LAN address is a Peer too.
     Open UDP 7400-7450 (domain 0) from the bridge hosts only. -->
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
        <!-- the bridge hosts -->
        <Peer Address="10.20.0.11"/>
        <Peer Address="10.20.0.12"/>
      </Peers>
    </Discovery>
    <Tracing>
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
