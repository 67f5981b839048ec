<?xml version="1.0"?>
<!--
  mavplan_prop: a two-blade 18 x 10 in fixed-pitch propeller, written for the mavplan project.

  The coefficients are a model, not a measurement (J = V / (n D), n in rev/s):
    thrust  CT(J) = CT0 (1 - a x - (1 - a) x^2), x = J / J0, with CT0 = 0.10 (static), zero thrust at
            J0 = 0.74 (about 1.3 x pitch/diameter, as thin-electric props show) and a = 0.35;
    power   CP(J) = CT (J + k vi) + CPp: the useful power CT J, the induced power of actuator-disc
            momentum theory (vi = -J/2 + sqrt(J^2/4 + 2 CT / pi), the induced velocity over n D)
            with k = 1.2 for non-uniform inflow and tip losses, and a profile power CPp = 0.0065.
  The efficiency J CT / CP peaks at 0.71 at J = 0.53 (22 m/s at about 5,500 rpm) and falls to about
  0.6 at the full-throttle climb's J; CT0 and CP0 = 0.037 are of the order the UIUC propeller
  database shows for 18 in thin-electric props. Beyond J0 the prop windmills (negative CT and CP).
  Inertia: two 35 g blades as a rod, (1/12) m D^2 = 1.2e-3 kg m^2.
-->
<propeller name="mavplan_prop">
  <ixx unit="KG*M2"> 1.2e-3 </ixx>
  <diameter unit="IN"> 18 </diameter>
  <numblades> 2 </numblades>
  <gearratio> 1.0 </gearratio>
  <constspeed> 0 </constspeed>

  <table name="C_THRUST" type="internal">
    <tableData>
      0.00   0.1000
      0.05   0.0973
      0.10   0.0941
      0.15   0.0902
      0.20   0.0858
      0.25   0.0808
      0.30   0.0751
      0.35   0.0689
      0.40   0.0621
      0.45   0.0547
      0.50   0.0467
      0.55   0.0381
      0.60   0.0289
      0.65   0.0191
      0.70   0.0087
      0.75  -0.0022
      0.80  -0.0138
      0.85  -0.0260
      0.90  -0.0387
      0.95  -0.0521
      1.00  -0.0660
      1.10  -0.0957
      1.20  -0.1277
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
      0.00   0.0368
      0.05   0.0377
      0.10   0.0385
      0.15   0.0391
      0.20   0.0395
      0.25   0.0397
      0.30   0.0394
      0.35   0.0387
      0.40   0.0374
      0.45   0.0355
      0.50   0.0328
      0.55   0.0293
      0.60   0.0248
      0.65   0.0193
      0.70   0.0127
      0.75   0.0048
      0.80  -0.0045
      0.85  -0.0156
      0.90  -0.0283
      0.95  -0.0430
      1.00  -0.0595
      1.10  -0.0987
      1.20  -0.1467
    </tableData>
  </table>
</propeller>
