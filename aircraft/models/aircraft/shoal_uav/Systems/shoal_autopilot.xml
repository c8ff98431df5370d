<?xml version="1.0"?>
<!--
  shoal_autopilot: the shoal_uav's simulated autopilot, run by JSBSim inside
  FGFDMExec::Run() (FGFCS, before the servo channels of shoal_uav.xml).

  Loops (ArduPlane-like, see fdm/flight_controller.py for the design notes):
    roll   bank demand (mode: GUIDED = ap/bank-cmd-rad, LOITER = ap/loiter-bank-rad,
           WINGS_LEVEL = 0; limited to +-ap/bank-limit-rad) -> roll-rate demand
           (limited) minus the body roll rate of a steady turn -> aileron by rate P +
           feed-forward + an integrator on the rate error
    yaw    yaw damper on r minus the coordinated-turn yaw rate + PI driving the
           body-y specific force accelerations/Ny to zero -> rudder
    height altitude error -> climb-rate demand (limited) -> pitch demand (PI on the
           climb-rate error about the trimmed pitch, limited)
    pitch  pitch error -> pitch-rate demand (limited) + the pitch rate of a level
           banked turn -> elevator by rate P + an integrator
    speed  throttle = trimmed throttle + PI on the true-airspeed error, the
           integrator frozen while the throttle sits on a stop in the direction
           of the error
  Rate-loop terms are multiplied by ap/scaler = scaling_speed / V (limited).

  Interface (every property below is written by fdm/flight_controller.py
  through node handles held once; nothing here is looked up by name per step):
    ap/engaged         0 while loading, spinning up and trimming; 1 afterwards
    ap/every           the loops run on every ap/every-th FDM frame (FDM rate /
                       autopilot rate), servo commands held in between
    ap/phase           frames since the last run of the loops (0 at the start of a
                       frame: the loops run in it)
    ap/run             1 when the loops run in the next frame (set by the clock; by
                       Python at engage time)
    ap/sensor/...      the sensor values the loops read, latched at the end of the
                       frame before they run (by Python at engage time)
    ap/dt-s            the loops' own period (ap/every FDM steps), seconds
    ap/mode            0 GUIDED, 1 WINGS_LEVEL, 2 LOITER
    ap/bank-cmd-rad, ap/loiter-bank-rad, ap/bank-limit-rad, ap/airspeed-sp-mps,
    ap/altitude-sp-m (above mean sea level), ap/theta-trim-rad, ap/throttle-trim-norm
    ap/gain/<field>    one property per fdm.flight_controller.ControllerGains
                       field, same name and unit; the defaults below are that
                       class's defaults (tests/test_jsbsim_model.py checks it)
    ap/roll/i, ap/yaw/i, ap/alt/i, ap/pitch/i, ap/speed/i: integrator states
                       (written once after the trim, then owned by the loops)
-->
<system name="shoal_autopilot">

  <property value="0"> ap/engaged </property>
  <property value="1"> ap/every </property>
  <property value="0"> ap/phase </property>
  <property value="0"> ap/run </property>
  <property value="0.0"> ap/sensor/phi-rad </property>
  <property value="0.0"> ap/sensor/theta-rad </property>
  <property value="0.0"> ap/sensor/p-rad_sec </property>
  <property value="0.0"> ap/sensor/q-rad_sec </property>
  <property value="0.0"> ap/sensor/r-rad_sec </property>
  <property value="0.0"> ap/sensor/h-sl-ft </property>
  <property value="0.0"> ap/sensor/v-down-fps </property>
  <property value="0.008333333333333333"> ap/dt-s </property>
  <property value="0"> ap/mode </property>
  <property value="0.0"> ap/bank-cmd-rad </property>
  <property value="0.3490658503988659"> ap/loiter-bank-rad </property>
  <property value="0.7853981633974483"> ap/bank-limit-rad </property>
  <property value="22.0"> ap/airspeed-sp-mps </property>
  <property value="100.0"> ap/altitude-sp-m </property>
  <property value="0.0"> ap/theta-trim-rad </property>
  <property value="0.0"> ap/throttle-trim-norm </property>
  <property value="0.0"> ap/roll/i </property>
  <property value="0.0"> ap/yaw/i </property>
  <property value="0.0"> ap/alt/i </property>
  <property value="0.0"> ap/pitch/i </property>
  <property value="0.0"> ap/speed/i </property>

  <!-- gains: ControllerGains' defaults -->
  <property value="5.0"> ap/gain/roll_angle_p_1_s </property>
  <property value="1.6"> ap/gain/roll_rate_max_rad_s </property>
  <property value="0.12"> ap/gain/roll_rate_p_norm_per_rad_s </property>
  <property value="0.40"> ap/gain/roll_rate_ff_norm_per_rad_s </property>
  <property value="2.0"> ap/gain/roll_rate_i_norm_per_rad </property>
  <property value="0.2"> ap/gain/roll_i_max_norm </property>
  <property value="0.4"> ap/gain/yaw_rate_p_norm_per_rad_s </property>
  <property value="1.0"> ap/gain/lat_accel_p_norm_per_g </property>
  <property value="3.0"> ap/gain/lat_accel_i_norm_per_g_s </property>
  <property value="0.2"> ap/gain/yaw_i_max_norm </property>
  <property value="0.6"> ap/gain/alt_p_1_s </property>
  <property value="3.0"> ap/gain/climb_rate_max_m_s </property>
  <property value="0.05"> ap/gain/climb_p_rad_per_m_s </property>
  <property value="0.03"> ap/gain/climb_i_rad_per_m </property>
  <property value="0.25"> ap/gain/pitch_i_max_rad </property>
  <property value="0.35"> ap/gain/pitch_max_rad </property>
  <property value="-0.30"> ap/gain/pitch_min_rad </property>
  <property value="4.0"> ap/gain/pitch_angle_p_1_s </property>
  <property value="1.0"> ap/gain/pitch_rate_max_rad_s </property>
  <property value="0.30"> ap/gain/pitch_rate_p_norm_per_rad_s </property>
  <property value="0.8"> ap/gain/pitch_rate_i_norm_per_rad </property>
  <property value="0.5"> ap/gain/elevator_i_max_norm </property>
  <property value="0.08"> ap/gain/speed_p_norm_per_m_s </property>
  <property value="0.04"> ap/gain/speed_i_norm_per_m </property>
  <property value="0.0"> ap/gain/throttle_min_norm </property>
  <property value="1.0"> ap/gain/throttle_max_norm </property>
  <property value="22.0"> ap/gain/scaling_speed_m_s </property>
  <property value="0.5"> ap/gain/scaler_min </property>
  <property value="2.0"> ap/gain/scaler_max </property>

  <!-- The loops, in the frames ap/run selects. Attitude, body rates, height and
       vertical speed are the ap/sensor/ values latched at the end of the previous frame
       (the state the aircraft was in when that frame ended, as a sampling autopilot
       would read it before the step); airspeed and Ny come from FGAuxiliary, which
       runs after the FCS, so they too describe the end of the previous frame. -->
  <channel name="autopilot loops" execute="ap/run">

    <!-- common terms: airspeed (floored at 3 m/s), rate-loop scaler, turn rate -->
    <fcs_function name="ap/v-safe-mps">
      <function>
        <max> <product> <property> velocities/vt-fps </property> <value> 0.3048 </value> </product> <value> 3.0 </value> </max>
      </function>
    </fcs_function>
    <fcs_function name="ap/scaler">
      <function>
        <quotient> <property> ap/gain/scaling_speed_m_s </property> <property> ap/v-safe-mps </property> </quotient>
      </function>
      <clipto> <min> ap/gain/scaler_min </min> <max> ap/gain/scaler_max </max> </clipto>
    </fcs_function>
    <!-- heading rate of a coordinated level turn at this bank, clockwise positive -->
    <fcs_function name="ap/psi-dot-rad_sec">
      <function>
        <quotient>
          <product> <value> 9.80665 </value> <sin> <property> ap/sensor/phi-rad </property> </sin> </product>
          <product>
            <max> <cos> <property> ap/sensor/phi-rad </property> </cos> <value> 0.2 </value> </max>
            <property> ap/v-safe-mps </property>
          </product>
        </quotient>
      </function>
    </fcs_function>

    <!-- roll: mode -> bank demand (limited) -> roll-rate demand (limited), minus the
         body roll rate of a steady turn -> aileron -->
    <switch name="ap/roll/bank-demand-rad">
      <default value="0.0"/>
      <test value="ap/bank-cmd-rad"> ap/mode EQ 0 </test>
      <test value="ap/loiter-bank-rad"> ap/mode EQ 2 </test>
      <clipto> <min> -ap/bank-limit-rad </min> <max> ap/bank-limit-rad </max> </clipto>
    </switch>
    <fcs_function name="ap/roll/rate-cmd-rad_sec">
      <function>
        <difference>
          <max>
            <min>
              <product>
                <property> ap/gain/roll_angle_p_1_s </property>
                <difference> <property> ap/roll/bank-demand-rad </property> <property> ap/sensor/phi-rad </property> </difference>
              </product>
              <property> ap/gain/roll_rate_max_rad_s </property>
            </min>
            <property> -ap/gain/roll_rate_max_rad_s </property>
          </max>
          <product> <property> ap/psi-dot-rad_sec </property> <sin> <property> ap/sensor/theta-rad </property> </sin> </product>
        </difference>
      </function>
    </fcs_function>
    <!-- integrating the rate error (not the bank error) keeps the roll-in from winding it up -->
    <fcs_function name="ap/roll/i-update">
      <function>
        <sum>
          <property> ap/roll/i </property>
          <product>
            <property> ap/gain/roll_rate_i_norm_per_rad </property>
            <difference> <property> ap/roll/rate-cmd-rad_sec </property> <property> ap/sensor/p-rad_sec </property> </difference>
            <property> ap/dt-s </property>
            <property> ap/scaler </property>
          </product>
        </sum>
      </function>
      <clipto> <min> -ap/gain/roll_i_max_norm </min> <max> ap/gain/roll_i_max_norm </max> </clipto>
      <output> ap/roll/i </output>
    </fcs_function>
    <fcs_function name="ap/roll/aileron-norm">
      <function>
        <sum>
          <product>
            <property> ap/scaler </property>
            <sum>
              <product> <property> ap/gain/roll_rate_ff_norm_per_rad_s </property> <property> ap/roll/rate-cmd-rad_sec </property> </product>
              <product>
                <property> ap/gain/roll_rate_p_norm_per_rad_s </property>
                <difference> <property> ap/roll/rate-cmd-rad_sec </property> <property> ap/sensor/p-rad_sec </property> </difference>
              </product>
            </sum>
          </product>
          <property> ap/roll/i </property>
        </sum>
      </function>
      <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      <output> fcs/aileron-cmd-norm </output>
    </fcs_function>

    <!-- turn coordination: yaw damper about the coordinated-turn yaw rate + lateral
         acceleration PI. A positive rudder yaws the nose left, which in the steady state
         pushes the side force (and Ny) negative: drive Ny to zero -->
    <fcs_function name="ap/yaw/i-update">
      <function>
        <sum>
          <property> ap/yaw/i </property>
          <product>
            <property> ap/gain/lat_accel_i_norm_per_g_s </property>
            <property> accelerations/Ny </property>
            <property> ap/dt-s </property>
          </product>
        </sum>
      </function>
      <clipto> <min> -ap/gain/yaw_i_max_norm </min> <max> ap/gain/yaw_i_max_norm </max> </clipto>
      <output> ap/yaw/i </output>
    </fcs_function>
    <fcs_function name="ap/yaw/rudder-norm">
      <function>
        <sum>
          <product>
            <property> ap/scaler </property>
            <sum>
              <product>
                <property> ap/gain/yaw_rate_p_norm_per_rad_s </property>
                <difference>
                  <property> ap/sensor/r-rad_sec </property>
                  <product>
                    <property> ap/psi-dot-rad_sec </property>
                    <cos> <property> ap/sensor/phi-rad </property> </cos>
                    <cos> <property> ap/sensor/theta-rad </property> </cos>
                  </product>
                </difference>
              </product>
              <product> <property> ap/gain/lat_accel_p_norm_per_g </property> <property> accelerations/Ny </property> </product>
            </sum>
          </product>
          <property> ap/yaw/i </property>
        </sum>
      </function>
      <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      <output> fcs/rudder-cmd-norm </output>
    </fcs_function>

    <!-- height: altitude error -> climb-rate demand (limited); its error (climb rate = -v_down) -->
    <fcs_function name="ap/alt/climb-err-mps">
      <function>
        <sum>
          <max>
            <min>
              <product>
                <property> ap/gain/alt_p_1_s </property>
                <difference>
                  <property> ap/altitude-sp-m </property>
                  <product> <property> ap/sensor/h-sl-ft </property> <value> 0.3048 </value> </product>
                </difference>
              </product>
              <property> ap/gain/climb_rate_max_m_s </property>
            </min>
            <property> -ap/gain/climb_rate_max_m_s </property>
          </max>
          <product> <property> ap/sensor/v-down-fps </property> <value> 0.3048 </value> </product>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="ap/alt/i-update">
      <function>
        <sum>
          <property> ap/alt/i </property>
          <product>
            <property> ap/gain/climb_i_rad_per_m </property>
            <property> ap/alt/climb-err-mps </property>
            <property> ap/dt-s </property>
          </product>
        </sum>
      </function>
      <clipto> <min> -ap/gain/pitch_i_max_rad </min> <max> ap/gain/pitch_i_max_rad </max> </clipto>
      <output> ap/alt/i </output>
    </fcs_function>

    <!-- pitch: demand = trimmed pitch + PI on the climb-rate error (limited) -> pitch-rate
         demand (limited) + the pitch rate of a level banked turn; its error -> elevator -->
    <fcs_function name="ap/pitch/rate-err-rad_sec">
      <function>
        <sum>
          <max>
            <min>
              <product>
                <property> ap/gain/pitch_angle_p_1_s </property>
                <difference>
                  <max>
                    <min>
                      <sum>
                        <property> ap/theta-trim-rad </property>
                        <product> <property> ap/gain/climb_p_rad_per_m_s </property> <property> ap/alt/climb-err-mps </property> </product>
                        <property> ap/alt/i </property>
                      </sum>
                      <property> ap/gain/pitch_max_rad </property>
                    </min>
                    <property> ap/gain/pitch_min_rad </property>
                  </max>
                  <property> ap/sensor/theta-rad </property>
                </difference>
              </product>
              <property> ap/gain/pitch_rate_max_rad_s </property>
            </min>
            <property> -ap/gain/pitch_rate_max_rad_s </property>
          </max>
          <product>
            <property> ap/psi-dot-rad_sec </property>
            <sin> <property> ap/sensor/phi-rad </property> </sin>
            <cos> <property> ap/sensor/theta-rad </property> </cos>
          </product>
          <property> -ap/sensor/q-rad_sec </property>
        </sum>
      </function>
    </fcs_function>
    <!-- elevator is trailing-edge-down positive: a nose-up demand needs a negative command -->
    <fcs_function name="ap/pitch/i-update">
      <function>
        <difference>
          <property> ap/pitch/i </property>
          <product>
            <property> ap/gain/pitch_rate_i_norm_per_rad </property>
            <property> ap/pitch/rate-err-rad_sec </property>
            <property> ap/dt-s </property>
            <property> ap/scaler </property>
          </product>
        </difference>
      </function>
      <clipto> <min> -ap/gain/elevator_i_max_norm </min> <max> ap/gain/elevator_i_max_norm </max> </clipto>
      <output> ap/pitch/i </output>
    </fcs_function>
    <fcs_function name="ap/pitch/elevator-norm">
      <function>
        <difference>
          <property> ap/pitch/i </property>
          <product>
            <property> ap/scaler </property>
            <property> ap/gain/pitch_rate_p_norm_per_rad_s </property>
            <property> ap/pitch/rate-err-rad_sec </property>
          </product>
        </difference>
      </function>
      <clipto> <min> -1.0 </min> <max> 1.0 </max> </clipto>
      <output> fcs/elevator-cmd-norm </output>
    </fcs_function>

    <!-- airspeed: throttle PI about the trimmed throttle -->
    <fcs_function name="ap/speed/err-mps">
      <function>
        <difference>
          <property> ap/airspeed-sp-mps </property>
          <product> <property> velocities/vt-fps </property> <value> 0.3048 </value> </product>
        </difference>
      </function>
    </fcs_function>
    <fcs_function name="ap/speed/throttle-unsat-norm">
      <function>
        <sum>
          <property> ap/throttle-trim-norm </property>
          <product> <property> ap/gain/speed_p_norm_per_m_s </property> <property> ap/speed/err-mps </property> </product>
          <property> ap/speed/i </property>
        </sum>
      </function>
    </fcs_function>
    <fcs_function name="ap/speed/throttle-norm">
      <function> <property> ap/speed/throttle-unsat-norm </property> </function>
      <clipto> <min> ap/gain/throttle_min_norm </min> <max> ap/gain/throttle_max_norm </max> </clipto>
      <output> fcs/throttle-cmd-norm </output>
      <!-- FGFCS copies the throttle command to the position before the channels run:
           set the position too, so that the new command acts in this frame like the others -->
      <output> fcs/throttle-pos-norm </output>
    </fcs_function>
    <!-- conditional integration: no wind-up against a throttle stop -->
    <fcs_function name="ap/speed/i-update">
      <function>
        <sum>
          <property> ap/speed/i </property>
          <ifthen>
            <or>
              <and>
                <ge> <property> ap/speed/throttle-unsat-norm </property> <property> ap/gain/throttle_max_norm </property> </ge>
                <gt> <property> ap/speed/err-mps </property> <value> 0.0 </value> </gt>
              </and>
              <and>
                <le> <property> ap/speed/throttle-unsat-norm </property> <property> ap/gain/throttle_min_norm </property> </le>
                <lt> <property> ap/speed/err-mps </property> <value> 0.0 </value> </lt>
              </and>
            </or>
            <value> 0.0 </value>
            <product>
              <property> ap/gain/speed_i_norm_per_m </property>
              <property> ap/speed/err-mps </property>
              <property> ap/dt-s </property>
            </product>
          </ifthen>
        </sum>
      </function>
      <output> ap/speed/i </output>
    </fcs_function>

  </channel>

  <!-- every frame, after the loops: advance the clock; ap/run = 1 when the loops run in
       the next frame (they run when ap/phase is 0 at the start of a frame) -->
  <channel name="autopilot clock" execute="ap/engaged">
    <fcs_function name="ap/clock/advance">
      <function>
        <ifthen>
          <lt> <sum> <property> ap/phase </property> <value> 1 </value> </sum> <property> ap/every </property> </lt>
          <sum> <property> ap/phase </property> <value> 1 </value> </sum>
          <value> 0 </value>
        </ifthen>
      </function>
      <output> ap/phase </output>
    </fcs_function>
    <fcs_function name="ap/clock/run-next">
      <function> <eq> <property> ap/phase </property> <value> 0 </value> </eq> </function>
      <output> ap/run </output>
    </fcs_function>
  </channel>

  <!-- in the frame before the loops run: latch the sensors they will read -->
  <channel name="autopilot sensors" execute="ap/run">
    <fcs_function name="ap/sensor/latch-phi"> <function> <property> attitude/phi-rad </property> </function> <output> ap/sensor/phi-rad </output> </fcs_function>
    <fcs_function name="ap/sensor/latch-theta"> <function> <property> attitude/theta-rad </property> </function> <output> ap/sensor/theta-rad </output> </fcs_function>
    <fcs_function name="ap/sensor/latch-p"> <function> <property> velocities/p-rad_sec </property> </function> <output> ap/sensor/p-rad_sec </output> </fcs_function>
    <fcs_function name="ap/sensor/latch-q"> <function> <property> velocities/q-rad_sec </property> </function> <output> ap/sensor/q-rad_sec </output> </fcs_function>
    <fcs_function name="ap/sensor/latch-r"> <function> <property> velocities/r-rad_sec </property> </function> <output> ap/sensor/r-rad_sec </output> </fcs_function>
    <fcs_function name="ap/sensor/latch-h"> <function> <property> position/h-sl-ft </property> </function> <output> ap/sensor/h-sl-ft </output> </fcs_function>
    <fcs_function name="ap/sensor/latch-vdown"> <function> <property> velocities/v-down-fps </property> </function> <output> ap/sensor/v-down-fps </output> </fcs_function>
  </channel>

</system>
