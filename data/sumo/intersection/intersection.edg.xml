<?xml version="1.0" encoding="UTF-8"?>
<!-- One lane each way, 40 km/h; the west-east road is the main road (priority 2). -->
<edges>
    <edge id="w_in" from="W" to="C" priority="2" numLanes="1" speed="11.11"/>
    <edge id="e_out" from="C" to="E" priority="2" numLanes="1" speed="11.11"/>
    <edge id="e_in" from="E" to="C" priority="2" numLanes="1" speed="11.11"/>
    <edge id="w_out" from="C" to="W" priority="2" numLanes="1" speed="11.11"/>
    <edge id="s_in" from="S" to="C" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n_out" from="C" to="N" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n_in" from="N" to="C" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s_out" from="C" to="S" priority="1" numLanes="1" speed="11.11"/>
</edges>
