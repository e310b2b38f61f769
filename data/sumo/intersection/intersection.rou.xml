<?xml version="1.0" encoding="UTF-8"?>
<!-- The AV drives the main road west to east; one human crosses from the south. -->
<routes>
    <route id="av_route" edges="w_in e_out"/>
    <route id="human_route" edges="s_in n_out"/>
    <vehicle id="AV" type="av" route="av_route" depart="0" departSpeed="8"/>
    <vehicle id="h1" type="humans" route="human_route" depart="2" departSpeed="max"/>
</routes>
