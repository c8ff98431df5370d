<?xml version="1.0"?>
<!--
  shoal_motor_2200w: brushless outrunner of the kind fitted to 110-inch
  electric conversions, modelled with JSBSim's simple <electric_engine>:
  shaft power = throttle-pos-norm * 2200 W, whatever the RPM.  The RPM then
  comes from the torque balance with the propeller (see shoal_prop_20x10.xml).
  Written for the shoal project; see ../README.md for the assumptions.
-->
<electric_engine name="shoal_motor_2200w">
  <power unit="WATTS"> 2200.0 </power>
</electric_engine>
