<?xml version="1.0" encoding="UTF-8"?>
<!-- The AV enters from the west and leaves east, passing the south entry on the ring; one
     human enters from the south (yielding to the ring) and leaves north. -->
<routes>
    <route id="av_route" edges="w_in r23 r30 e_out"/>
    <route id="human_route" edges="s_in r30 r01 n_out"/>
    <vehicle id="AV" type="av" route="av_route" depart="0" departSpeed="8"/>
    <vehicle id="h1" type="humans" route="human_route" depart="2" departSpeed="max"/>
</routes>
