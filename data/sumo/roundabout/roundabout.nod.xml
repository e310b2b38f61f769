<?xml version="1.0" encoding="UTF-8"?>
<!-- A single-lane roundabout of centre-line radius 17.5 m (the simulator's) with four arms
     100 m long; driven counter-clockwise. -->
<nodes>
    <node id="R0" x="17.50" y="0.00" type="priority"/>
    <node id="R1" x="0.00" y="17.50" type="priority"/>
    <node id="R2" x="-17.50" y="0.00" type="priority"/>
    <node id="R3" x="-0.00" y="-17.50" type="priority"/>
    <node id="E" x="100" y="0" type="dead_end"/>
    <node id="N" x="0" y="100" type="dead_end"/>
    <node id="W" x="-100" y="0" type="dead_end"/>
    <node id="S" x="0" y="-100" type="dead_end"/>
</nodes>
