/* Hardware-in-the-loop (HIL): a board whose sensors are replaced by MAVLink. The link hands every
 * HIL_SENSOR and DISTANCE_SENSOR it obeys to hil_handle_message(); the first HIL_SENSOR that arrives
 * while disarmed switches HIL on until reboot (selected at run time: the same image flies for real or
 * in QEMU). The board then reads its IMU and altimeter here and reports its rotor commands back as
 * HIL_ACTUATOR_CONTROLS (MAVLink common.xml: HIL_SENSOR 107, DISTANCE_SENSOR 132, HIL_ACTUATOR_CONTROLS 93). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "hal/altimeter.h"
#include "hal/imu.h"
#include "hal/rotors.h"

struct __mavlink_message;   /* mavlink_message_t, from the generated headers (link.c, hil.c) */

typedef struct {
    uint32_t sensors;       /* HIL_SENSOR taken */
    uint32_t ranges;        /* DISTANCE_SENSOR taken */
    uint32_t refused;       /* HIL_SENSOR refused (armed before HIL was on) */
    uint32_t actuators;     /* HIL_ACTUATOR_CONTROLS sent whole */
} hil_stats_t;

void hil_reset(void);
/* True when the message was a HIL input (taken or refused); false: not ours. */
bool hil_handle_message(uint8_t port, const struct __mavlink_message *msg, uint64_t now_us);
bool hil_active(void);
/* The HAL's semantics: true once per new sample. */
bool hil_imu_read(hal_imu_sample_t *out);
bool hil_altimeter_read(hal_altimeter_sample_t *out);
/* Send the rotor commands as HIL_ACTUATOR_CONTROLS on the port HIL_SENSOR came from, once per
 * HIL_SENSOR taken (so the output rate follows the simulator's sensor rate). */
void hil_rotors_output(const float cmd[HAL_ROTOR_COUNT], uint64_t now_us);
const hil_stats_t *hil_stats(void);
