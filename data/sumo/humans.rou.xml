<?xml version="1.0" encoding="UTF-8"?>
<!-- The AV's vehicle type and the three human styles of the shipped SUMO scenarios
     (docs/COSIM.md gives the reasons for each number). Every vehicle is 4 m x 2 m, the
     simulator's footprint, so that SUMO's collisions and ours are of the same shapes. -->
<routes>
    <!-- Our policy drives it (speed mode 0); these limits only matter before it departs. -->
    <vType id="av" length="4" width="2" minGap="2" accel="2" decel="4" emergencyDecel="4"
           maxSpeed="8" sigma="0" color="1,1,1"/>
    <vTypeDistribution id="humans">
        <!-- Pulls out in front of a vehicle with the right of way one time in three when that
             vehicle is slower than 8.5 m/s (the AV always is), keeps short gaps, speeds. -->
        <vType id="aggressive" probability="1" length="4" width="2" minGap="1.5" accel="3.0"
               decel="4.5" emergencyDecel="7" sigma="0.6" tau="0.8" impatience="1.0"
               speedFactor="normc(1.15,0.1,0.9,1.4)" jmTimegapMinor="0.5"
               jmIgnoreFoeProb="0.3" jmIgnoreFoeSpeed="8.5" color="1,0,0"/>
        <vType id="general" probability="1" length="4" width="2" minGap="2.5" accel="2.6"
               decel="4.5" emergencyDecel="7" sigma="0.5" tau="1.0" impatience="0.3"
               speedFactor="normc(1.0,0.1,0.8,1.2)" jmTimegapMinor="1.0" color="1,1,0"/>
        <vType id="conservative" probability="1" length="4" width="2" minGap="3.0" accel="1.8"
               decel="3.5" emergencyDecel="7" sigma="0.3" tau="1.5" impatience="0.0"
               speedFactor="normc(0.9,0.08,0.7,1.1)" jmTimegapMinor="2.0" color="0,1,0"/>
    </vTypeDistribution>
</routes>
