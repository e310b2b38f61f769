<?xml version="1.0" encoding="UTF-8"?>
<!-- The ring (priority 3, 30 km/h) and the arms (priority 1, 40 km/h), one lane each. -->
<edges>
    <edge id="r01" from="R0" to="R1" priority="3" numLanes="1" speed="8.33" shape="17.50,0.00 17.23,3.04 16.44,5.99 15.16,8.75 13.41,11.25 11.25,13.41 8.75,15.16 5.99,16.44 3.04,17.23 0.00,17.50"/>
    <edge id="r12" from="R1" to="R2" priority="3" numLanes="1" speed="8.33" shape="0.00,17.50 -3.04,17.23 -5.99,16.44 -8.75,15.16 -11.25,13.41 -13.41,11.25 -15.16,8.75 -16.44,5.99 -17.23,3.04 -17.50,0.00"/>
    <edge id="r23" from="R2" to="R3" priority="3" numLanes="1" speed="8.33" shape="-17.50,0.00 -17.23,-3.04 -16.44,-5.99 -15.16,-8.75 -13.41,-11.25 -11.25,-13.41 -8.75,-15.16 -5.99,-16.44 -3.04,-17.23 -0.00,-17.50"/>
    <edge id="r30" from="R3" to="R0" priority="3" numLanes="1" speed="8.33" shape="-0.00,-17.50 3.04,-17.23 5.99,-16.44 8.75,-15.16 11.25,-13.41 13.41,-11.25 15.16,-8.75 16.44,-5.99 17.23,-3.04 17.50,-0.00"/>
    <edge id="e_in" from="E" to="R0" priority="1" numLanes="1" speed="11.11"/>
    <edge id="e_out" from="R0" to="E" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n_in" from="N" to="R1" priority="1" numLanes="1" speed="11.11"/>
    <edge id="n_out" from="R1" to="N" priority="1" numLanes="1" speed="11.11"/>
    <edge id="w_in" from="W" to="R2" priority="1" numLanes="1" speed="11.11"/>
    <edge id="w_out" from="R2" to="W" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s_in" from="S" to="R3" priority="1" numLanes="1" speed="11.11"/>
    <edge id="s_out" from="R3" to="S" priority="1" numLanes="1" speed="11.11"/>
    <roundabout nodes="R0 R1 R2 R3" edges="r01 r12 r23 r30"/>
</edges>
