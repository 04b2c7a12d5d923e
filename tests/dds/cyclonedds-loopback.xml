<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on loopback only, with unicast discovery to 127.0.0.1: the interop test's
     peer must not reach or be reached from any other machine. (The recipe of
     shared/reference/ros2.md, section C.3.) -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo" multicast="false"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
