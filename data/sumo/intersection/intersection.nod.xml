<?xml version="1.0" encoding="UTF-8"?>
<!-- A four-arm unsignalised intersection, arms 100 m long (the simulator's). The junction's
     type comes from each network's netconvert configuration (.netccfg): priority, or
     right_before_left. -->
<nodes>
    <node id="C" x="0" y="0"/>
    <node id="N" x="0" y="100" type="dead_end"/>
    <node id="E" x="100" y="0" type="dead_end"/>
    <node id="S" x="0" y="-100" type="dead_end"/>
    <node id="W" x="-100" y="0" type="dead_end"/>
</nodes>
