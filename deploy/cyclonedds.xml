<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration of an installed gateway: installed as /etc/feeder/cyclonedds.xml
     and given to feeder-gateway and every feeder-bridge@ instance by their units
     (Environment=CYCLONEDDS_URI=file:///etc/feeder/cyclonedds.xml).

     The gateway and its bridges run on one machine, so DDS stays on the loopback interface:
     nothing of the dose traffic leaves the machine, and it does not depend on multicast
     (which lo does not do, and many farm switches and Wi-Fi bridges drop).
     ParticipantIndex auto gives each process its own unicast port; the peer 127.0.0.1 without
     a port makes discovery send to the discovery ports of the first MaxAutoParticipantIndex
     indices on loopback (19 here: UDP 7410, 7412 ... 7446 for domain 0), which is how the
     processes find each other without multicast. One index per process: the gateway, each
     bridge and any tool with a DDS participant; 19 leaves room for a gateway and well over a
     dozen RS-485 lines.

     Bridges on another machine (e.g. a dispenser shed on the LAN): on both machines replace
     "lo" by the LAN interface (or its address) and list the other machine as a Peer, keep
     AllowMulticast false, and open UDP 7400-7450 between them only (domain 0; see
     docs/deploy.md). The bridge unit then also needs its IPAddressAllow= widened. -->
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
      <MaxAutoParticipantIndex>19</MaxAutoParticipantIndex>
      <Peers>
        <Peer Address="127.0.0.1"/>
      </Peers>
    </Discovery>
    <Tracing>
      <!-- warnings and errors to stderr, i.e. the journal; never a log file in the working directory -->
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
