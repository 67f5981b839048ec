<?xml version="1.0"?>
<!--
  mavplan_motor: the mavplan UAV's brushless outrunner, written for the mavplan project.

  JSBSim's electric engine gives the shaft a power in proportion to the throttle, whatever the
  air's density: an electric motor fed by a battery through its ESC does not lapse with altitude
  as a piston engine does (the propeller's thrust still falls with density). 1,200 W is a
  "sport" motor for an 8.5 kg airframe (about 140 W/kg): the full-throttle climb at 22 m/s EAS
  is then about 7 m/s at sea level, with a margin above ArduPlane's TECS_CLMB_MAX (5 m/s).
-->
<electric_engine name="mavplan_motor">
  <power unit="WATTS"> 1200.0 </power>
</electric_engine>
