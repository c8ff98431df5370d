<?xml version="1.0"?>
<!--
  shoal_prop_20x10: fixed-pitch two-blade 20 x 10 in propeller
  (pitch/diameter 0.5) for the shoal_uav model.

  The coefficient tables are NOT measured data: they are two analytic curves
  chosen for this project (see ../README.md):
      C_THRUST(J) = 0.092 * (1 - (J / 0.66)^1.25)
      C_POWER(J)  = 0.040 - 0.084 * J^2
  giving zero thrust at J = 0.66 (slightly above P/D, as for thin fixed-pitch
  props) and a peak efficiency J*Ct/Cp of about 0.71 near J = 0.5.
  Beyond J = 0.66 the prop windmills (negative thrust and power).

  ixx: 90 g blade pair treated as a uniform rod of length D:
       (1/12) * 0.090 kg * (0.508 m)^2 = 1.94e-3 kg m^2
-->
<propeller name="shoal_prop_20x10">
  <ixx unit="KG*M2"> 0.006 </ixx>
  <diameter unit="IN"> 20.0 </diameter>
  <numblades> 2 </numblades>
  <constspeed> 0 </constspeed>

  <table name="C_THRUST" type="internal">
    <tableData>
        0.00    0.0920
        0.05    0.0883
        0.10    0.0833
        0.15    0.0776
        0.20    0.0713
        0.25    0.0647
        0.30    0.0577
        0.35    0.0504
        0.40    0.0428
        0.45    0.0350
        0.50    0.0270
        0.55    0.0187
        0.60    0.0103
        0.65    0.0017
        0.70   -0.0070
        0.75   -0.0159
        0.80   -0.0250
        0.85   -0.0342
        0.90   -0.0436
        0.95   -0.0530
        1.00   -0.0627
        1.05   -0.0724
        1.10   -0.0822
        1.15   -0.0922
        1.20   -0.1022
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
        0.00    0.0400
        0.05    0.0398
        0.10    0.0392
        0.15    0.0381
        0.20    0.0366
        0.25    0.0348
        0.30    0.0324
        0.35    0.0297
        0.40    0.0266
        0.45    0.0230
        0.50    0.0190
        0.55    0.0146
        0.60    0.0098
        0.65    0.0045
        0.70   -0.0012
        0.75   -0.0072
        0.80   -0.0138
        0.85   -0.0207
        0.90   -0.0280
        0.95   -0.0358
        1.00   -0.0440
        1.05   -0.0526
        1.10   -0.0616
        1.15   -0.0711
        1.20   -0.0810
    </tableData>
  </table>
</propeller>
