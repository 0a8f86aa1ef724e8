/* The host board: every HAL function over plain memory (see host_board.h). Single instance:
 * a process that needs several blimps loads several copies of the library. */
#include "host_board.h"
#include "byte_fifo.h"

#include <string.h>

#include "hal/battery.h"
#include "hal/clock.h"
#include "hal/system.h"

static struct {
    uint64_t now_us;
    hal_imu_sample_t imu;
    bool imu_ok;
    hal_altimeter_sample_t alt;
    bool alt_new;
    float battery_v;
    byte_fifo_t rx[HAL_SERIAL_PORTS];
    byte_fifo_t tx[HAL_SERIAL_PORTS];
    float rotors[HAL_ROTOR_COUNT];
    uint32_t reboots;
    uint8_t storage[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];
    size_t storage_len[HAL_STORAGE_SLOTS];
    bool storage_fail;
} host;

void host_board_reset(void) { memset(&host, 0, sizeof host); host.battery_v = -1.0f; }
void host_set_time_us(uint64_t now_us) { host.now_us = now_us; }

void host_set_imu(const float gyro_rad_s[3], const float accel_m_s2[3], bool ok)
{
    memcpy(host.imu.gyro_rad_s, gyro_rad_s, sizeof host.imu.gyro_rad_s);
    memcpy(host.imu.accel_m_s2, accel_m_s2, sizeof host.imu.accel_m_s2);
    host.imu.time_us = host.now_us;
    host.imu_ok = ok;
}

void host_set_altimeter(float range_m, bool valid)
{
    host.alt.range_m = range_m;
    host.alt.valid = valid;
    host.alt.time_us = host.now_us;
    host.alt_new = true;
}

void host_set_battery_v(float volts) { host.battery_v = volts; }

size_t host_serial_inject(uint8_t port, const uint8_t *buf, size_t len)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_push(&host.rx[port], buf, len) : 0;
}

size_t host_serial_take(uint8_t port, uint8_t *buf, size_t max)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_pop(&host.tx[port], buf, max) : 0;
}

void host_rotors_get(float out[HAL_ROTOR_COUNT]) { memcpy(out, host.rotors, sizeof host.rotors); }
uint32_t host_reboot_requests(void) { return host.reboots; }

size_t host_storage_raw(hal_storage_slot_t slot, uint8_t *buf, size_t max)
{
    if (slot >= HAL_STORAGE_SLOTS) return 0;
    size_t n = max < host.storage_len[slot] ? max : host.storage_len[slot];
    memcpy(buf, host.storage[slot], n);
    return n;
}

void host_storage_corrupt(hal_storage_slot_t slot, size_t offset, uint8_t xor_mask)
{
    if (slot < HAL_STORAGE_SLOTS && offset < host.storage_len[slot]) host.storage[slot][offset] ^= xor_mask;
}

void host_storage_fail_writes(bool fail) { host.storage_fail = fail; }

/* ---- the HAL ---- */

uint64_t hal_time_us(void) { return host.now_us; }

bool hal_imu_read(hal_imu_sample_t *out)
{
    if (!host.imu_ok) return false;
    *out = host.imu;
    return true;
}

bool hal_altimeter_read(hal_altimeter_sample_t *out)
{
    if (!host.alt_new) return false;
    host.alt_new = false;
    *out = host.alt;
    return true;
}

/* The host board's sensors never fail on a bus (tests of those faults: boards/hostbus). */
hal_sensor_fault_t hal_imu_fault(void) { return HAL_SENSOR_OK; }
hal_sensor_fault_t hal_altimeter_fault(void) { return HAL_SENSOR_OK; }

void hal_rotors_write(const float cmd[HAL_ROTOR_COUNT])
{
    for (int i = 0; i < HAL_ROTOR_COUNT; i++) {
        float c = cmd[i];
        host.rotors[i] = c > 1.0f ? 1.0f : (c < -1.0f ? -1.0f : (c == c ? c : 0.0f));
    }
}

float hal_battery_voltage_v(void) { return host.battery_v; }

size_t hal_serial_read(uint8_t port, uint8_t *buf, size_t max)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_pop(&host.rx[port], buf, max) : 0;
}

size_t hal_serial_write(uint8_t port, const uint8_t *buf, size_t len)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_push(&host.tx[port], buf, len) : 0;
}

bool hal_serial_is_trusted(uint8_t port) { return port == HAL_SERIAL_WIRED; }

bool hal_storage_load(hal_storage_slot_t slot, void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || host.storage_len[slot] == 0) return false;
    size_t n = len < host.storage_len[slot] ? len : host.storage_len[slot];
    memset(buf, 0, len);
    memcpy(buf, host.storage[slot], n);
    return true;
}

bool hal_storage_save(hal_storage_slot_t slot, const void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || len > HAL_STORAGE_SLOT_SIZE || host.storage_fail) return false;
    memcpy(host.storage[slot], buf, len);
    host.storage_len[slot] = len;
    return true;
}

void hal_system_reboot(void) { host.reboots++; }
