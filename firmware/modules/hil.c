/* Hardware-in-the-loop (see hil.h): HIL_SENSOR (MAVLink common.xml id 107: accelerometer [m/s^2] and
 * gyro [rad/s] in the body FRD frame, as HAL imu.h wants) and DISTANCE_SENSOR (id 132: current
 * distance [cm], signal_quality 1 = invalid) in; HIL_ACTUATOR_CONTROLS (id 93: controls[0..3] = the
 * four rotor commands in [-1, 1], mode = MAV_MODE_FLAG_HIL_ENABLED | armed) out. */
#include "hil.h"

#include <string.h>

#include "commander_state.h"
#include "hal/serial.h"
#include "params.h"

#define MAVLINK_COMM_NUM_BUFFERS HAL_SERIAL_PORTS
#include <blimp/mavlink.h>

static struct {
    bool active;
    uint8_t port;
    hal_imu_sample_t imu;
    bool imu_new;
    hal_altimeter_sample_t alt;
    bool alt_new;
    bool output_due;
    hil_stats_t stats;
} H;

void hil_reset(void) { memset(&H, 0, sizeof H); }

static void take_sensor(uint8_t port, const mavlink_message_t *msg, uint64_t now_us)
{
    if (!H.active) {
        if (commander_state()->armed) {   /* never switch the sensors under a flying blimp */
            H.stats.refused++;
            return;
        }
        H.active = true;
        H.port = port;
    }
    mavlink_hil_sensor_t s;
    mavlink_msg_hil_sensor_decode(msg, &s);
    H.imu.gyro_rad_s[0] = s.xgyro;
    H.imu.gyro_rad_s[1] = s.ygyro;
    H.imu.gyro_rad_s[2] = s.zgyro;
    H.imu.accel_m_s2[0] = s.xacc;
    H.imu.accel_m_s2[1] = s.yacc;
    H.imu.accel_m_s2[2] = s.zacc;
    H.imu.time_us = now_us;
    H.imu_new = true;
    H.output_due = true;
    H.stats.sensors++;
}

static void take_range(const mavlink_message_t *msg, uint64_t now_us)
{
    mavlink_distance_sensor_t d;
    mavlink_msg_distance_sensor_decode(msg, &d);
    H.alt.range_m = (float)d.current_distance * 0.01f;
    H.alt.valid = d.signal_quality != 1u && d.current_distance >= d.min_distance &&
                  d.current_distance <= d.max_distance;
    H.alt.time_us = now_us;
    H.alt_new = true;
    H.stats.ranges++;
}

bool hil_handle_message(uint8_t port, const struct __mavlink_message *msg, uint64_t now_us)
{
    if (msg->msgid == MAVLINK_MSG_ID_HIL_SENSOR) {
        take_sensor(port, msg, now_us);
        return true;
    }
    if (msg->msgid == MAVLINK_MSG_ID_DISTANCE_SENSOR && H.active) {
        take_range(msg, now_us);
        return true;
    }
    return false;
}

bool hil_active(void) { return H.active; }

bool hil_imu_read(hal_imu_sample_t *out)
{
    if (!H.imu_new) return false;
    H.imu_new = false;
    *out = H.imu;
    return true;
}

bool hil_altimeter_read(hal_altimeter_sample_t *out)
{
    if (!H.alt_new) return false;
    H.alt_new = false;
    *out = H.alt;
    return true;
}

void hil_rotors_output(const float cmd[HAL_ROTOR_COUNT], uint64_t now_us)
{
    if (!H.active || !H.output_due) return;
    H.output_due = false;
    float controls[16] = {0};
    for (int i = 0; i < HAL_ROTOR_COUNT; i++) controls[i] = cmd[i];
    bool armed = commander_state()->armed;
    uint8_t mode = MAV_MODE_FLAG_HIL_ENABLED | (armed ? MAV_MODE_FLAG_SAFETY_ARMED : 0u);
    mavlink_message_t msg;
    /* This translation unit's channel status is not the link's: HIL output is its own stream
     * (its own sequence numbers, unsigned), so it goes out as component MAV_COMP_ID_AUTOPILOT1 + 1. */
    mavlink_msg_hil_actuator_controls_pack_chan((uint8_t)param_get_i(PARAM_SYSID), MAV_COMP_ID_AUTOPILOT1 + 1,
                                                H.port, &msg, now_us, controls, mode, 0);
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    uint16_t len = mavlink_msg_to_send_buffer(buf, &msg);
    if (hal_serial_write(H.port, buf, len) == len) H.stats.actuators++;
}

const hil_stats_t *hil_stats(void) { return &H.stats; }
