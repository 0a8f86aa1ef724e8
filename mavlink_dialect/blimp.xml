<?xml version="1.0"?>
<!--
  The blimp swarm dialect: every custom message and enum of the flight stack (DESIGN.md, contract 1).
  C headers and the Python module are generated from this file by pymavlink's mavgen at build time.
  Message ids: the block 42600-42649 is ours (free of the public dialects shipped with pymavlink).
  Units are SI, angles in radians; world frame NED, body frame FRD, as MAVLink (contract 7).
-->
<mavlink>
  <include>common.xml</include>
  <version>1</version>
  <dialect>42</dialect>
  <enums>
    <enum name="BLIMP_SETPOINT_MODE">
      <description>How the blimp uses a BLIMP_SETPOINT.</description>
      <entry value="0" name="BLIMP_SETPOINT_MODE_HOLD">
        <description>Hold the current height, zero forward force and yaw torque. Also what the failsafe commands.</description>
      </entry>
      <entry value="1" name="BLIMP_SETPOINT_MODE_OPERATOR">
        <description>Leader flown by the operator: force_x_n, force_z_n and torque_z_nm are applied directly (pitch kept level, swing damped onboard).</description>
      </entry>
      <entry value="2" name="BLIMP_SETPOINT_MODE_FOLLOWER">
        <description>Follower whose outer loops run on the ground station (paper eqs 5-8): pitch_rad and height_m are tracked onboard, torque_z_nm is applied, force_x_n is a feed-forward.</description>
      </entry>
    </enum>
    <enum name="BLIMP_ROLE">
      <description>Role of one blimp in the swarm.</description>
      <entry value="0" name="BLIMP_ROLE_IDLE">
        <description>Not part of the formation (on the ground, disarmed or not yet assigned).</description>
      </entry>
      <entry value="1" name="BLIMP_ROLE_LEADER">
        <description>Flown by the operator; the others follow it.</description>
      </entry>
      <entry value="2" name="BLIMP_ROLE_FOLLOWER">
        <description>Keeps formation on the blimp named in follows by its own camera.</description>
      </entry>
      <entry value="3" name="BLIMP_ROLE_SEARCHING">
        <description>Rotates in place until its camera sees the blimp named in follows.</description>
      </entry>
    </enum>
    <enum name="BLIMP_FAILSAFE" bitmask="true">
      <description>Failsafe conditions active on a blimp.</description>
      <entry value="1" name="BLIMP_FAILSAFE_SETPOINT_TIMEOUT">
        <description>No valid setpoint within the timeout: holding height with zero forward force.</description>
      </entry>
      <entry value="2" name="BLIMP_FAILSAFE_LINK_LOST">
        <description>No message from the ground station within the link timeout: slow descent, then disarm.</description>
      </entry>
      <entry value="4" name="BLIMP_FAILSAFE_LOW_BATTERY">
        <description>Battery voltage below the low-battery threshold.</description>
      </entry>
      <entry value="8" name="BLIMP_FAILSAFE_LOOP_OVERRUN">
        <description>The main loop overran its period recently.</description>
      </entry>
      <entry value="16" name="BLIMP_FAILSAFE_ESTIMATOR">
        <description>The height estimate is unhealthy (altimeter lost or rejected for too long).</description>
      </entry>
    </enum>
    <enum name="BLIMP_ESTIMATOR_HEALTH" bitmask="true">
      <description>Health flags of the onboard estimators.</description>
      <entry value="1" name="BLIMP_ESTIMATOR_ATTITUDE_OK">
        <description>The attitude filter is initialised and its accelerometer correction is in use.</description>
      </entry>
      <entry value="2" name="BLIMP_ESTIMATOR_HEIGHT_OK">
        <description>The altitude Kalman filter has recent accepted altimeter readings.</description>
      </entry>
      <entry value="4" name="BLIMP_ESTIMATOR_ALTIMETER_OUT_OF_RANGE">
        <description>The latest altimeter reading was outside its valid range.</description>
      </entry>
      <entry value="8" name="BLIMP_ESTIMATOR_ALTIMETER_REJECTED">
        <description>The latest altimeter reading failed the innovation gate.</description>
      </entry>
      <entry value="16" name="BLIMP_ESTIMATOR_ALTIMETER_STUCK">
        <description>The altimeter has reported the same value for too long while the blimp moves.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="42600" name="BLIMP_SETPOINT">
      <description>Ground station to blimp: what to do now. Sent at a fixed rate; a blimp that gets none for its setpoint timeout holds height. Fields that the mode does not use are ignored but must still be finite.</description>
      <field type="uint32_t" name="time_ms" units="ms">Sender's time since its start, for logs and latency measurement.</field>
      <field type="uint8_t" name="target_system">System id of the blimp this setpoint is for.</field>
      <field type="uint8_t" name="target_component">Component id of the target (MAV_COMP_ID_AUTOPILOT1).</field>
      <field type="uint8_t" name="mode" enum="BLIMP_SETPOINT_MODE">How the fields below are used.</field>
      <field type="float" name="force_x_n" units="N">Forward force along body x (FRD), positive forward. Operator mode: applied; follower mode: feed-forward.</field>
      <field type="float" name="force_z_n" units="N">Vertical force along body z (FRD), positive down (negative climbs). Operator mode only.</field>
      <field type="float" name="torque_z_nm" units="N.m">Yaw torque about body z (FRD), positive turns the nose right. Operator and follower modes.</field>
      <field type="float" name="pitch_rad" units="rad">Pitch target, positive nose up. Follower mode (output of paper eq 6).</field>
      <field type="float" name="height_m" units="m">Height target above the floor, positive up. Follower mode (setpoint of paper eq 7).</field>
      <extensions/>
      <field type="uint16_t" name="seq">Setpoint sequence number, incremented by the sender for each setpoint to this blimp (wraps), so that the blimp can count lost setpoints.</field>
    </message>
    <message id="42601" name="BLIMP_STATE">
      <description>Blimp to ground station: the onboard estimator's outputs, the rotor commands, mode and failsafe flags, and main-loop statistics.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since the firmware started.</field>
      <field type="float" name="roll_rad" units="rad">Roll angle estimate (body FRD relative to world NED).</field>
      <field type="float" name="pitch_rad" units="rad">Pitch angle estimate, positive nose up.</field>
      <field type="float" name="yaw_rad" units="rad">Yaw angle estimate from integrated gyro (drifts; no magnetometer), positive nose right.</field>
      <field type="float" name="roll_rate_rad_s" units="rad/s">Bias-corrected roll rate (body FRD x).</field>
      <field type="float" name="pitch_rate_rad_s" units="rad/s">Bias-corrected pitch rate (body FRD y).</field>
      <field type="float" name="yaw_rate_rad_s" units="rad/s">Bias-corrected yaw rate (body FRD z).</field>
      <field type="float" name="height_m" units="m">Height above the floor from the altitude Kalman filter, positive up.</field>
      <field type="float" name="climb_rate_m_s" units="m/s">Vertical speed from the altitude Kalman filter, positive up.</field>
      <field type="float" name="accel_bias_m_s2" units="m/s/s">Estimated vertical accelerometer bias.</field>
      <field type="float[4]" name="rotor">Rotor commands after the mixer, each in [-1, 1] of full thrust: left, right, front vertical, rear vertical.</field>
      <field type="uint16_t" name="failsafe" enum="BLIMP_FAILSAFE" display="bitmask">Active failsafe conditions.</field>
      <field type="uint16_t" name="loop_time_max_us" units="us">Longest main-loop iteration since the previous BLIMP_STATE.</field>
      <field type="uint16_t" name="loop_overruns">Main-loop iterations that overran their period since boot (saturates).</field>
      <field type="uint16_t" name="setpoints_rejected">Setpoints refused since boot (NaN/Inf, out of range, unsigned on a keyed link; saturates).</field>
      <field type="uint8_t" name="mode" enum="BLIMP_SETPOINT_MODE">Setpoint mode in force (HOLD while a failsafe holds).</field>
      <field type="uint8_t" name="armed">1 when the rotors are armed, else 0.</field>
      <field type="uint8_t" name="estimator_health" enum="BLIMP_ESTIMATOR_HEALTH" display="bitmask">Health of the onboard estimators.</field>
      <extensions/>
      <field type="uint16_t" name="loop_rate_hz" units="Hz">Configured main-loop rate.</field>
    </message>
    <message id="42602" name="BLIMP_SWARM_ROLE">
      <description>Ground station to every blimp (broadcast, target 0): who leads and who follows whom. Index k of the arrays describes the blimp with system id sysid[k]; count entries are valid.</description>
      <field type="uint32_t" name="time_ms" units="ms">Sender's time since its start.</field>
      <field type="uint16_t" name="epoch">Incremented by the ground station at every change of roles (a leader switch starts a new epoch).</field>
      <field type="uint8_t" name="leader_sysid">System id of the current leader, 0 when there is none.</field>
      <field type="uint8_t" name="count">Number of valid entries in the arrays below (at most 16).</field>
      <field type="uint8_t[16]" name="sysid">System id of each blimp in the swarm.</field>
      <field type="uint8_t[16]" name="role" enum="BLIMP_ROLE">Role of each blimp.</field>
      <field type="uint8_t[16]" name="follows">System id of the blimp that each one follows or searches for, 0 for the leader and idle blimps.</field>
      <extensions/>
      <field type="uint8_t" name="pending_leader_sysid">System id of a requested new leader while the switch waits for mutual visibility, else 0.</field>
    </message>
    <!-- Standard messages, copied word for word from upstream MAVLink because the pinned pymavlink's
         XML lacks them (PROTOCOL_VERSION from common.xml, AVAILABLE_MODES and CURRENT_MODE from
         development.xml): same ids, names and fields, so the same CRC extra and the same frames as
         QGroundControl's. mavlink_dialect.UPSTREAM_COPIES lists them; tests/dialect checks the CRC
         extras. Remove a copy when the pinned pymavlink's common.xml has the message. -->
    <message id="300" name="PROTOCOL_VERSION">
      <description>Version and capability of protocol version. This message can be requested with MAV_CMD_REQUEST_MESSAGE and is used as part of the handshaking to establish which MAVLink version should be used on the network. Every node should respond to a request for PROTOCOL_VERSION to enable the handshaking. Library implementers should consider adding this into the default decoding state machine to allow the protocol core to respond directly.</description>
      <field type="uint16_t" name="version">Currently active MAVLink version number * 100: v1.0 is 100, v2.0 is 200, etc.</field>
      <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
      <field type="uint16_t" name="max_version">Maximum MAVLink version supported (set to the same value as version by default)</field>
      <field type="uint8_t[8]" name="spec_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
      <field type="uint8_t[8]" name="library_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
    </message>
    <message id="435" name="AVAILABLE_MODES">
      <description>Information about a flight mode. The message can be enumerated to get information for all modes, or requested for a particular mode, using MAV_CMD_REQUEST_MESSAGE. Specify 0 in param2 to request that the message is emitted for all available modes or the specific index for just one mode. The modes must be available/settable for the current vehicle/frame type. Each mode should only be emitted once (even if it is both standard and custom).</description>
      <field type="uint8_t" name="number_modes">The total number of available modes for the current vehicle type.</field>
      <field type="uint8_t" name="mode_index">The current mode index within number_modes, indexed from 1.</field>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="properties">Mode properties (MAV_MODE_PROPERTY bits: 1 advanced, 2 not user selectable).</field>
      <field type="char[35]" name="mode_name">Name of custom mode, with null termination character. Should be omitted for standard modes.</field>
    </message>
    <message id="436" name="CURRENT_MODE">
      <description>Get the current mode. This should be emitted on any mode change, and broadcast at low rate (nominally 0.5 Hz). It may be requested using MAV_CMD_REQUEST_MESSAGE.</description>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="intended_custom_mode" invalid="0">The custom_mode of the mode that was last commanded by the user (for example, with MAV_CMD_DO_SET_STANDARD_MODE, MAV_CMD_DO_SET_MODE or via RC). This should usually be the same as custom_mode. It will be different if the vehicle is unable to enter the intended mode, or has left that mode due to a failsafe condition. 0 indicates the intended custom mode is unknown/not supplied</field>
    </message>
  </messages>
</mavlink>
