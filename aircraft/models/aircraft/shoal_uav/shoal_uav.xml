<?xml version="1.0"?>
<!--
  shoal_uav: small electric fixed-wing UAV of the SIG Rascal 110 class
  (2.79 m span high wing, 0.98 m^2, 6.6 kg, 2.2 kW electric motor, 20x10 prop,
  taildragger).  Written for the shoal project.

  Every number below is either a published fact about the Rascal 110 class
  or an estimate made for this model with textbook formulas; the list, with
  sources and the formulas used, is in aircraft/models/README.md.
  This is a simulation model, not a validated replica of any real aircraft.

  Frames and conventions (JSBSim structural frame):
    x aft from the tip of the spinner, y towards the right wing, z up; metres.
    Aerodynamic coefficients are body moments about the CG (AERORP = CG) and
    wind-axis forces, nondimensionalised with S, b, cbar and qbar.
    Surfaces (radians, JSBSim sign convention):
      left-aileron-pos-rad > 0  : right wing down rolling moment
      elevator-pos-rad     > 0  : trailing edge down, nose-down moment
      rudder-pos-rad       > 0  : trailing edge left, nose-left moment
-->
<fdm_config name="shoal_uav" version="2.0" release="ALPHA">

  <fileheader>
    <author> shoal project </author>
    <filecreationdate> 2024-01-01 </filecreationdate>
    <version> 1.0 </version>
    <description> Rascal-110-class electric UAV for swarm guidance studies </description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.982 </wingarea>
    <wingspan unit="M"> 2.79 </wingspan>
    <chord unit="M"> 0.352 </chord>
    <htailarea unit="M2"> 0.180 </htailarea>
    <htailarm unit="M"> 0.95 </htailarm>
    <vtailarea unit="M2"> 0.090 </vtailarea>
    <vtailarm unit="M"> 1.00 </vtailarm>
    <!-- aerodynamic reference point at the CG: the moment coefficients below
         are about the CG (30 % MAC) -->
    <location name="AERORP" unit="M">
      <x> 0.506 </x>
      <y> 0.0 </y>
      <z> 0.0 </z>
    </location>
    <location name="EYEPOINT" unit="M">
      <x> 0.30 </x>
      <y> 0.0 </y>
      <z> 0.05 </z>
    </location>
    <location name="VRP" unit="M">
      <x> 0.506 </x>
      <y> 0.0 </y>
      <z> 0.0 </z>
    </location>
  </metrics>

  <mass_balance>
    <!-- radii of gyration method (Roskam-style nondimensional radii):
         Ixx = m (0.25 b/2)^2, Iyy = m (0.38 L/2)^2, Izz = m (0.39 (b+L)/4)^2
         with m = 6.6 kg, b = 2.79 m, L = 1.92 m.  Ixz neglected. -->
    <ixx unit="KG*M2"> 0.80 </ixx>
    <iyy unit="KG*M2"> 0.88 </iyy>
    <izz unit="KG*M2"> 1.39 </izz>
    <ixz unit="KG*M2"> 0.0 </ixz>
    <!-- ready to fly, battery included -->
    <emptywt unit="KG"> 6.6 </emptywt>
    <location name="CG" unit="M">
      <x> 0.506 </x>
      <y> 0.0 </y>
      <z> 0.0 </z>
    </location>
  </mass_balance>

  <ground_reactions>
    <!-- taildragger: spring rates for about 1.5 cm static deflection under
         the 64.7 N weight, damping near critical -->
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="M">
        <x> 0.40 </x>
        <y> -0.20 </y>
        <z> -0.30 </z>
      </location>
      <static_friction> 0.80 </static_friction>
      <dynamic_friction> 0.50 </dynamic_friction>
      <rolling_friction> 0.03 </rolling_friction>
      <spring_coeff unit="N/M"> 1900.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 120.0 </damping_coeff>
      <max_steer unit="DEG"> 0.0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="M">
        <x> 0.40 </x>
        <y> 0.20 </y>
        <z> -0.30 </z>
      </location>
      <static_friction> 0.80 </static_friction>
      <dynamic_friction> 0.50 </dynamic_friction>
      <rolling_friction> 0.03 </rolling_friction>
      <spring_coeff unit="N/M"> 1900.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 120.0 </damping_coeff>
      <max_steer unit="DEG"> 0.0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="TAIL_WHEEL">
      <location unit="M">
        <x> 1.80 </x>
        <y> 0.0 </y>
        <z> -0.12 </z>
      </location>
      <static_friction> 0.80 </static_friction>
      <dynamic_friction> 0.50 </dynamic_friction>
      <rolling_friction> 0.03 </rolling_friction>
      <spring_coeff unit="N/M"> 600.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 40.0 </damping_coeff>
      <max_steer unit="DEG"> 20.0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="STRUCTURE" name="LEFT_WING_TIP">
      <location unit="M">
        <x> 0.55 </x>
        <y> -1.395 </y>
        <z> 0.10 </z>
      </location>
      <static_friction> 1.0 </static_friction>
      <dynamic_friction> 1.0 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_WING_TIP">
      <location unit="M">
        <x> 0.55 </x>
        <y> 1.395 </y>
        <z> 0.10 </z>
      </location>
      <static_friction> 1.0 </static_friction>
      <dynamic_friction> 1.0 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="NOSE">
      <location unit="M">
        <x> 0.0 </x>
        <y> 0.0 </y>
        <z> 0.0 </z>
      </location>
      <static_friction> 1.0 </static_friction>
      <dynamic_friction> 1.0 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 300.0 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="shoal_motor_2200w">
      <thruster file="shoal_prop_20x10">
        <!-- prop disc just ahead of the spinner, thrust line through the CG
             height -->
        <location unit="M">
          <x> -0.02 </x>
          <y> 0.0 </y>
          <z> 0.0 </z>
        </location>
        <orient unit="DEG">
          <roll> 0.0 </roll>
          <pitch> 0.0 </pitch>
          <yaw> 0.0 </yaw>
        </orient>
        <sense> 1 </sense>
        <p_factor> 0.0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <!--
    The autopilot (bank, altitude and airspeed hold, turn coordination, modes) runs
    inside JSBSim: Systems/shoal_autopilot.xml, loaded before the servo channels
    below so that its commands reach the servos in the same frame. It stays off
    (ap/engaged = 0) until fdm/flight_controller.py engages it after the trim.
  -->
  <system file="shoal_autopilot"/>

  <!--
    Servos: command (norm, -1..1) + trim -> first-order lag (hobby servo,
    about 30 rad/s bandwidth) with a rate limit -> surface angle.
    Rate limit 6 norm/s = 120 deg/s of aileron (20 deg per norm), close to a
    0.12 s / 60 deg servo through a typical linkage.
  -->
  <flight_control name="shoal_uav servos">

    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input> fcs/aileron-cmd-norm </input>
        <input> fcs/roll-trim-cmd-norm </input>
        <clipto>
          <min> -1.0 </min>
          <max> 1.0 </max>
        </clipto>
      </summer>
      <actuator name="fcs/aileron-servo">
        <input> fcs/roll-trim-sum </input>
        <lag> 30.0 </lag>
        <rate_limit> 6.0 </rate_limit>
        <clipto>
          <min> -1.0 </min>
          <max> 1.0 </max>
        </clipto>
        <output> fcs/aileron-pos-norm </output>
      </actuator>
      <pure_gain name="fcs/left-aileron-control">
        <!-- 20 deg full throw -->
        <input> fcs/aileron-pos-norm </input>
        <gain> 0.3491 </gain>
        <output> fcs/left-aileron-pos-rad </output>
      </pure_gain>
      <pure_gain name="fcs/right-aileron-control">
        <input> fcs/aileron-pos-norm </input>
        <gain> -0.3491 </gain>
        <output> fcs/right-aileron-pos-rad </output>
      </pure_gain>
    </channel>

    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input> fcs/elevator-cmd-norm </input>
        <input> fcs/pitch-trim-cmd-norm </input>
        <clipto>
          <min> -1.0 </min>
          <max> 1.0 </max>
        </clipto>
      </summer>
      <actuator name="fcs/elevator-servo">
        <input> fcs/pitch-trim-sum </input>
        <lag> 30.0 </lag>
        <rate_limit> 5.0 </rate_limit>
        <clipto>
          <min> -1.0 </min>
          <max> 1.0 </max>
        </clipto>
        <output> fcs/elevator-pos-norm </output>
      </actuator>
      <pure_gain name="fcs/elevator-control">
        <!-- 25 deg full throw -->
        <input> fcs/elevator-pos-norm </input>
        <gain> 0.4363 </gain>
        <output> fcs/elevator-pos-rad </output>
      </pure_gain>
    </channel>

    <channel name="Yaw">
      <summer name="fcs/rudder-command-sum">
        <input> fcs/rudder-cmd-norm </input>
        <input> fcs/yaw-trim-cmd-norm </input>
        <clipto>
          <min> -1.0 </min>
          <max> 1.0 </max>
        </clipto>
      </summer>
      <actuator name="fcs/rudder-servo">
        <input> fcs/rudder-command-sum </input>
        <lag> 30.0 </lag>
        <rate_limit> 5.0 </rate_limit>
        <clipto>
          <min> -1.0 </min>
          <max> 1.0 </max>
        </clipto>
        <output> fcs/rudder-pos-norm </output>
      </actuator>
      <pure_gain name="fcs/rudder-control">
        <!-- 25 deg full throw -->
        <input> fcs/rudder-pos-norm </input>
        <gain> 0.4363 </gain>
        <output> fcs/rudder-pos-rad </output>
      </pure_gain>
    </channel>

  </flight_control>

  <aerodynamics>

    <!-- angle of attack at CL min / CL max: bounds JSBSim's trim search for alpha -->
    <alphalimits unit="DEG">
      <min> -11.5 </min>
      <max> 12.0 </max>
    </alphalimits>

    <axis name="LIFT">
      <function name="aero/force/CL_alpha">
        <description> Lift from angle of attack (includes wing incidence and
          camber: CL = 0.25 at alpha = 0, slope 5.0 /rad, CLmax 1.30 at 12 deg,
          gentle drop after the stall, flat-plate-like beyond) </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -1.5700   0.0000
              -0.7800  -0.7000
              -0.3500  -0.7000
              -0.2000  -0.7500
              -0.1000  -0.2500
               0.0000   0.2500
               0.1000   0.7500
               0.2100   1.3000
               0.2600   1.1500
               0.3500   0.9500
               0.7800   0.9000
               1.5700   0.0000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/CL_q">
        <description> Lift from pitch rate, CLq = 3.1 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> 3.1 </value>
        </product>
      </function>
      <function name="aero/force/CL_alphadot">
        <description> Lift from alpha rate (downwash lag), CLadot = 1.2 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property>
          <property> aero/alphadot-rad_sec </property>
          <value> 1.2 </value>
        </product>
      </function>
      <function name="aero/force/CL_de">
        <description> Lift from elevator, CLde = 0.29 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> 0.29 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/CD_basic">
        <description> Parasite and profile drag versus alpha, CD0 = 0.035 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -1.5700   1.2500
              -0.6000   0.4500
              -0.3000   0.1200
              -0.2000   0.0450
               0.0000   0.0350
               0.2000   0.0450
               0.2600   0.0900
               0.3500   0.1700
               0.6000   0.4500
               1.0000   0.9500
               1.5700   1.2500
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/CD_induced">
        <description> Induced drag K CL^2, K = 1/(pi e A), e = 0.75, A = 7.93 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/cl-squared </property>
          <value> 0.0535 </value>
        </product>
      </function>
      <function name="aero/force/CD_beta">
        <description> Drag from sideslip </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/beta-rad </independentVar>
            <tableData>
              -1.5700   0.9000
              -0.2600   0.0300
               0.0000   0.0000
               0.2600   0.0300
               1.5700   0.9000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/CD_de">
        <description> Drag from elevator deflection </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <abs><property> fcs/elevator-pos-rad </property></abs>
          <value> 0.03 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/CY_beta">
        <description> Side force from sideslip, CYb = -0.40 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property>
          <value> -0.40 </value>
        </product>
      </function>
      <function name="aero/force/CY_p">
        <description> Side force from roll rate, CYp = -0.03 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.03 </value>
        </product>
      </function>
      <function name="aero/force/CY_r">
        <description> Side force from yaw rate, CYr = 0.21 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> 0.21 </value>
        </product>
      </function>
      <function name="aero/force/CY_dr">
        <description> Side force from rudder, CYdr = 0.124 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> 0.124 </value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/Cl_beta">
        <description> Dihedral effect, Clb = -0.09 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> -0.09 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_p">
        <description> Roll damping, Clp = -0.50 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.50 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_r">
        <description> Roll from yaw rate, Clr = 0.12 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> 0.12 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_da">
        <description> Roll from aileron, Clda = 0.20 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <value> 0.20 </value>
        </product>
      </function>
      <function name="aero/moment/Cl_dr">
        <description> Roll from rudder (fin above the roll axis), Cldr = 0.0067 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> 0.0067 </value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/Cm_alpha">
        <description> Static stability about the CG, Cma = -0.68 /rad
          (static margin 0.135 cbar); Cm0 = 0 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/alpha-rad </property>
          <value> -0.68 </value>
        </product>
      </function>
      <function name="aero/moment/Cm_q">
        <description> Pitch damping, Cmq = -8.3 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> -8.3 </value>
        </product>
      </function>
      <function name="aero/moment/Cm_alphadot">
        <description> Pitch moment from alpha rate, Cmadot = -3.3 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> aero/ci2vel </property>
          <property> aero/alphadot-rad_sec </property>
          <value> -3.3 </value>
        </product>
      </function>
      <function name="aero/moment/Cm_de">
        <description> Pitch moment from elevator, Cmde = -0.77 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <property> fcs/elevator-pos-rad </property>
          <value> -0.77 </value>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/Cn_beta">
        <description> Weathercock stability, Cnb = 0.075 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/beta-rad </property>
          <value> 0.075 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_p">
        <description> Yaw from roll rate, Cnp = -0.04 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.04 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_r">
        <description> Yaw damping, Cnr = -0.09 </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> -0.09 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_da">
        <description> Adverse yaw from aileron, Cnda = -0.015 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/left-aileron-pos-rad </property>
          <value> -0.015 </value>
        </product>
      </function>
      <function name="aero/moment/Cn_dr">
        <description> Yaw from rudder, Cndr = -0.044 /rad </description>
        <product>
          <property> aero/qbar-psf </property>
          <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property>
          <property> fcs/rudder-pos-rad </property>
          <value> -0.044 </value>
        </product>
      </function>
    </axis>

  </aerodynamics>

</fdm_config>
