<?xml version="1.0"?>
<!--
  mavplan_uav: a small electric fixed-wing UAV for JSBSim, written for the mavplan project (issue 23)
  so that a mission can be flown before it flies. It is an estimate from textbook methods, not a
  model of any aircraft that exists; every number below says where it comes from.

  Frame: JSBSim's structural frame, metres: x aft from the spinner, y right, z up. The aerodynamic
  reference point is the CG, so every moment coefficient below is about the CG.

  Geometry (a pod-and-boom high-wing UAV)
    wing      span b = 2.60 m, chord c = 0.32 m (rectangular, taper 1), area S = 0.832 m2,
              aspect ratio A = b^2 / S = 8.1, dihedral 3 deg; leading edge at x = 0.35 m
    h. tail   0.16 m2 (0.80 x 0.20 m, A = 4), arm lt = 1.05 m from the CG: volume VH = 0.63
    v. tail   0.075 m2 (0.30 m high), arm lv = 1.05 m: volume VV = 0.036; effective A = 1.9
              (the fuselage and tailplane end-plate it, Raymer's 1.55 x geometric)
    motor     tractor, thrust line through the CG; 1.2 kW electric (Engines/mavplan_motor.xml),
              18 x 10 in two-blade propeller (Engines/mavplan_prop.xml)

  Mass: 8.5 kg all up (airframe, 6S battery, payload); CG at 33 % of the chord (x = 0.456 m).
  Inertia from Roskam's radii of gyration (Airplane Design V, single-engine propeller aircraft):
    Ixx = m (b Rx / 2)^2, Rx = 0.25: 0.90 kg m2;  Iyy = m (L Ry / 2)^2, L = 1.7 m, Ry = 0.38: 0.89;
    Izz = m ((b + L) / 2 Rz / 2)^2, Rz = 0.39: 1.49; Ixz = 0.

  Wing loading W/S = 100 N/m2: stall (CLmax 1.25) at 11.4 m/s EAS, cruise 22 m/s EAS at CL 0.34.

  Aerodynamics (per radian; rates made non-dimensional with c/2V and b/2V, as JSBSim's ci2vel/bi2vel)
    lift      wing CLa = 2 pi A / (2 + sqrt(A^2 + 4)) = 4.92 (Helmbold's lifting-surface formula);
              tail CLa_t = 3.88 (same, A = 4), downwash de/da = 2 CLa / (pi A) = 0.39, tail
              efficiency eta = 0.9: airplane CLa = 4.92 + eta (St/S) CLa_t (1 - de/da) = 5.3.
              CL0 = 0.25 (a cambered low-Reynolds section, SD7062-like, at 2 deg incidence).
              CLmax = 1.25 at 13 deg (the section's 1.4 times 0.9 for the finite wing), a rounded
              stall, then a drop to 0.85 at 20 deg and a flat plate's 0.9 sin 2a beyond 30 deg.
              CLq = 2 eta VH CLa_t = 4.4; CLde = eta (St/S) CLa_t tau_e = 0.34 (elevator
              effectiveness tau_e = 0.5 for a 35 % chord elevator)
    drag      CD = CD0 + K CL^2 + stall drag + 0.15 beta^2.
              CD0 = 0.035: the equivalent skin-friction method (Raymer), Cfe 0.0065 x Swet/Sref
              4.3 = 0.028, plus 25 % for the payload pod, antennas, skid and interference (small
              UAVs of this class measure 0.03 to 0.04).
              K = 1 / (pi e A) = 0.0486 with Oswald's e = 1.78 (1 - 0.045 A^0.68) - 0.64 = 0.81
              (Raymer's straight-wing estimate). Stall drag rises from 0 at 10 deg to 1.3 at 90 deg.
    pitch     static margin 12 % of c (neutral point at 45 % of c: the wing's 25 % plus the tail's
              eta VH (CLa_t / CLa)(1 - de/da) = 25 %, less 5 % for the fuselage):
              Cma = -CLa x 0.12 = -0.64. Cm0 = 0.011, so that the cruise trims with the elevator
              near neutral (the model as rigged). Cmq = -2 eta VH CLa_t lt/c = -15 (the tail's;
              Etkin); Cmadot = Cmq de/da = -5.6; Cmde = -eta VH CLa_t tau_e = -1.10.
    lateral   CYb = -(Sv/S) CLa_v - fuselage = -0.27 (CLa_v = 2.47);
              Clb = -0.08: dihedral, strip theory -CLa G (1 + 2 lambda) / (6 (1 + lambda)) = -0.065,
              plus the fin above the CG -0.017;
              Clp = -0.55: strip theory's -CLa (1 + 3 lambda) / (12 (1 + lambda)) = -0.82, reduced
              by about a third for the tip losses of lifting-line theory at A = 8;
              Clr = CL / 4 (strip theory, rectangular wing); Cnp = -CL / 8;
              Cnb = VV CLa_v - fuselage = 0.090 - 0.020 = 0.070;
              Cnr = -2 eta VV CLa_v lv/b - CD0 / 4 = -0.082.
    controls  ailerons 25 % chord from 55 to 95 % of the semispan, tau_a = 0.45, +-15 deg:
              Clda = 2 CLa tau_a c (y2^2 - y1^2) / (2 S b) = 0.33 by strip theory, 0.30 taken;
              adverse yaw Cnda = -0.2 CL Clda (Roskam's estimate) = -0.06 CL;
              rudder tau_r = 0.5, +-25 deg: Cndr = VV CLa_v tau_r = 0.045, CYdr = -0.11,
              Cldr = CYdr zv / b = -0.0085; elevator +-20 deg.
  Sign conventions of the surfaces, as mavplan.sim.state.Controls: elevator positive is trailing edge
  down (nose down), aileron positive rolls right, rudder positive yaws the nose right.

  Servos: a first-order lag of 1/30 s and 8 full-throws per second, as a digital servo.
  Ground: a belly skid (nose skid, two main skids just aft of the CG, a tail skid) and wing tips; no
  wheels: it is launched by hand or catapult and lands on its belly.
-->
<fdm_config name="mavplan_uav" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author> mavplan project </author>
    <filecreationdate> 2025-01-01 </filecreationdate>
    <version> 1.0 </version>
    <description> Small electric fixed-wing UAV, 2.6 m span, 8.5 kg, cruise 22 m/s EAS (mavplan) </description>
    <reference refID="Raymer" author="D. P. Raymer" title="Aircraft Design: A Conceptual Approach" date="2012"/>
    <reference refID="Etkin" author="B. Etkin, L. D. Reid" title="Dynamics of Flight: Stability and Control" date="1996"/>
    <reference refID="Roskam" author="J. Roskam" title="Airplane Design, Parts V and VI" date="1985"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.832 </wingarea>
    <wingspan unit="M"> 2.60 </wingspan>
    <chord unit="M"> 0.32 </chord>
    <htailarea unit="M2"> 0.16 </htailarea>
    <htailarm unit="M"> 1.05 </htailarm>
    <vtailarea unit="M2"> 0.075 </vtailarea>
    <vtailarm unit="M"> 1.05 </vtailarm>
    <location name="AERORP" unit="M">
      <x> 0.456 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
    <location name="EYEPOINT" unit="M">
      <x> 0.20 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
    <location name="VRP" unit="M">
      <x> 0.456 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.90 </ixx>
    <iyy unit="KG*M2"> 0.89 </iyy>
    <izz unit="KG*M2"> 1.49 </izz>
    <ixz unit="KG*M2"> 0.0 </ixz>
    <emptywt unit="KG"> 8.5 </emptywt>
    <location name="CG" unit="M">
      <x> 0.456 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </mass_balance>

  <ground_reactions>
    <!-- skids: no rolling, so the rolling friction is a sliding one (grass) -->
    <contact type="BOGEY" name="NOSE_SKID">
      <location unit="M"> <x> 0.15 </x> <y> 0.0 </y> <z> -0.12 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.45 </dynamic_friction>
      <rolling_friction> 0.45 </rolling_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_SKID">
      <location unit="M"> <x> 0.52 </x> <y> -0.12 </y> <z> -0.14 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.45 </dynamic_friction>
      <rolling_friction> 0.45 </rolling_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_SKID">
      <location unit="M"> <x> 0.52 </x> <y> 0.12 </y> <z> -0.14 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.45 </dynamic_friction>
      <rolling_friction> 0.45 </rolling_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="TAIL_SKID">
      <location unit="M"> <x> 1.62 </x> <y> 0.0 </y> <z> -0.04 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.45 </dynamic_friction>
      <rolling_friction> 0.45 </rolling_friction>
      <spring_coeff unit="N/M"> 1000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 80 </damping_coeff>
      <max_steer unit="DEG"> 0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="STRUCTURE" name="LEFT_WINGTIP">
      <location unit="M"> <x> 0.51 </x> <y> -1.30 </y> <z> 0.05 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_WINGTIP">
      <location unit="M"> <x> 0.51 </x> <y> 1.30 </y> <z> 0.05 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.6 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 150 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="mavplan_motor">
      <thruster file="mavplan_prop">
        <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <flight_control name="mavplan_uav FCS">
    <!-- JSBSim's trim moves the pitch trim; mavplan's autopilot commands the surfaces themselves -->
    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input> fcs/elevator-cmd-norm </input>
        <input> fcs/pitch-trim-cmd-norm </input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <actuator name="fcs/elevator-actuator">
        <input> fcs/pitch-trim-sum </input>
        <lag> 30 </lag>
        <rate_limit> 8 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output> fcs/elevator-pos-norm </output>
      </actuator>
      <aerosurface_scale name="fcs/elevator-pos-rad">
        <input> fcs/elevator-pos-norm </input>
        <range> <min> -0.349 </min> <max> 0.349 </max> </range>
      </aerosurface_scale>
    </channel>

    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input> fcs/aileron-cmd-norm </input>
        <input> fcs/roll-trim-cmd-norm </input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <actuator name="fcs/aileron-actuator">
        <input> fcs/roll-trim-sum </input>
        <lag> 30 </lag>
        <rate_limit> 8 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output> fcs/aileron-pos-norm </output>
      </actuator>
      <aerosurface_scale name="fcs/aileron-pos-rad">
        <input> fcs/aileron-pos-norm </input>
        <range> <min> -0.262 </min> <max> 0.262 </max> </range>
      </aerosurface_scale>
    </channel>

    <channel name="Yaw">
      <summer name="fcs/yaw-trim-sum">
        <input> fcs/rudder-cmd-norm </input>
        <input> fcs/yaw-trim-cmd-norm </input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <actuator name="fcs/rudder-actuator">
        <input> fcs/yaw-trim-sum </input>
        <lag> 30 </lag>
        <rate_limit> 8 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output> fcs/rudder-pos-norm </output>
      </actuator>
      <aerosurface_scale name="fcs/rudder-pos-rad">
        <input> fcs/rudder-pos-norm </input>
        <range> <min> -0.436 </min> <max> 0.436 </max> </range>
      </aerosurface_scale>
    </channel>
  </flight_control>

  <aerodynamics>

    <function name="aero/mavplan/CL-alpha">
      <description> Lift coefficient of the airplane against alpha: CL0 0.25, CLa 5.3, CLmax 1.25 at 13 deg </description>
      <table>
        <independentVar lookup="row"> aero/alpha-rad </independentVar>
        <tableData>
          -1.571   0.000
          -0.785  -0.900
          -0.524  -0.780
          -0.349  -0.600
          -0.262  -0.620
          -0.209  -0.690
          -0.175  -0.660
          -0.131  -0.445
           0.000   0.250
           0.131   0.945
           0.157   1.070
           0.183   1.170
           0.209   1.230
           0.227   1.250
           0.244   1.220
           0.279   1.050
           0.314   0.920
           0.349   0.850
           0.436   0.800
           0.524   0.780
           0.785   0.900
           1.047   0.780
           1.571   0.000
        </tableData>
      </table>
    </function>

    <axis name="LIFT">
      <function name="aero/force/Lift_alpha">
        <description> Lift due to alpha </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/mavplan/CL-alpha </property>
        </product>
      </function>
      <function name="aero/force/Lift_q">
        <description> Lift due to pitch rate </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> 4.4 </value>
        </product>
      </function>
      <function name="aero/force/Lift_elevator">
        <description> Lift due to the elevator </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> 0.34 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/Drag_basic">
        <description> Parasite drag, CD0 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <value> 0.035 </value>
        </product>
      </function>
      <function name="aero/force/Drag_induced">
        <description> Induced drag, K CL^2 with K = 1 / (pi e A) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/mavplan/CL-alpha </property>
          <property> aero/mavplan/CL-alpha </property>
          <value> 0.0486 </value>
        </product>
      </function>
      <function name="aero/force/Drag_stall">
        <description> Drag of the separated flow past the stall </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -1.571   1.300
              -0.785   0.900
              -0.524   0.450
              -0.349   0.200
              -0.279   0.100
              -0.244   0.040
              -0.209   0.010
              -0.175   0.000
               0.175   0.000
               0.209   0.010
               0.244   0.040
               0.279   0.100
               0.349   0.200
               0.524   0.450
               0.785   0.900
               1.047   1.200
               1.571   1.300
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/Drag_beta">
        <description> Drag due to sideslip </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property>
          <property> aero/beta-rad </property>
          <value> 0.15 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/Side_beta">
        <description> Side force due to sideslip </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property>
          <value> -0.27 </value>
        </product>
      </function>
      <function name="aero/force/Side_rudder">
        <description> Side force due to the rudder </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> -0.11 </value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/Roll_beta">
        <description> Dihedral effect </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> -0.08 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_p">
        <description> Roll damping </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.55 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_r">
        <description> Roll due to yaw rate, CL / 4 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <property> aero/mavplan/CL-alpha </property>
          <value> 0.25 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_aileron">
        <description> Roll due to the ailerons </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/aileron-pos-rad </property>
          <value> 0.30 </value>
        </product>
      </function>
      <function name="aero/moment/Roll_rudder">
        <description> Roll due to the rudder </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> -0.0085 </value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/Pitch_zero">
        <description> Pitching moment at zero alpha (the rigging) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <value> 0.011 </value>
        </product>
      </function>
      <function name="aero/moment/Pitch_alpha">
        <description> Static stability, 12 % static margin </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/alpha-rad </property>
          <value> -0.64 </value>
        </product>
      </function>
      <function name="aero/moment/Pitch_q">
        <description> Pitch damping </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> -15.0 </value>
        </product>
      </function>
      <function name="aero/moment/Pitch_alphadot">
        <description> Pitch due to alpha rate (downwash lag) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> aero/alphadot-rad_sec </property>
          <value> -5.6 </value>
        </product>
      </function>
      <function name="aero/moment/Pitch_elevator">
        <description> Pitch due to the elevator </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> -1.10 </value>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/Yaw_beta">
        <description> Weathercock stability </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> 0.070 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_r">
        <description> Yaw damping </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> -0.082 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_p">
        <description> Yaw due to roll rate, -CL / 8 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <property> aero/mavplan/CL-alpha </property>
          <value> -0.125 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_aileron">
        <description> Adverse yaw of the ailerons, -0.2 CL Clda </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/aileron-pos-rad </property>
          <property> aero/mavplan/CL-alpha </property>
          <value> -0.06 </value>
        </product>
      </function>
      <function name="aero/moment/Yaw_rudder">
        <description> Yaw due to the rudder </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> 0.045 </value>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
