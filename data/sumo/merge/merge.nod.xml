<?xml version="1.0" encoding="UTF-8"?>
<!-- A main road 200 m long along y = 0 and an on-ramp from (40, -12) joining it at x = 100 m
     (the simulator's merge, moved to the main road's centre line). -->
<nodes>
    <node id="M0" x="0" y="0" type="dead_end"/>
    <node id="J" x="100" y="0" type="priority"/>
    <node id="M1" x="200" y="0" type="dead_end"/>
    <node id="R0" x="40" y="-12" type="dead_end"/>
</nodes>
