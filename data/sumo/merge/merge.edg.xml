<?xml version="1.0" encoding="UTF-8"?>
<!-- One lane each, 40 km/h; the main road has priority over the ramp. -->
<edges>
    <edge id="main_in" from="M0" to="J" priority="2" numLanes="1" speed="11.11"/>
    <edge id="main_out" from="J" to="M1" priority="2" numLanes="1" speed="11.11"/>
    <edge id="ramp" from="R0" to="J" priority="1" numLanes="1" speed="11.11"
          shape="40.00,-12.00 70.00,-12.00 80.00,-10.50 90.00,-4.00 100.00,0.00"/>
</edges>
