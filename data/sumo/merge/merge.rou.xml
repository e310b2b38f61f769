<?xml version="1.0" encoding="UTF-8"?>
<!-- The AV drives the main road; one human comes up the ramp and must merge. -->
<routes>
    <route id="av_route" edges="main_in main_out"/>
    <route id="human_route" edges="ramp main_out"/>
    <vehicle id="AV" type="av" route="av_route" depart="0" departSpeed="8"/>
    <vehicle id="h1" type="humans" route="human_route" depart="3" departSpeed="max"/>
</routes>
