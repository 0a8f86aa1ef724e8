/* The hostbus board (hostbus.h): the HAL pieces that are not under test here (clock, serial,
 * rotors, battery, reboot) over plain memory, the harness calls, and the world the chip models
 * see. The sensor and storage HAL comes from boards/stm32f405 itself, over spi.c, i2c.c, flash.c. */
#include <string.h>

#include "../host/byte_fifo.h"
#include "../stm32f405/board.h"
#include "hal/battery.h"
#include "hal/clock.h"
#include "hal/rotors.h"
#include "hal/serial.h"
#include "hal/system.h"
#include "models.h"

hostbus_world_t hostbus_world;

static struct {
    uint64_t now_us;
    uint32_t noise_state;
    byte_fifo_t rx[HAL_SERIAL_PORTS], tx[HAL_SERIAL_PORTS];
    float rotors[HAL_ROTOR_COUNT];
    float battery_v;
    uint32_t reboots;
} hb;

void hostbus_reset(void)
{
    memset(&hb, 0, sizeof hb);
    memset(&hostbus_world, 0, sizeof hostbus_world);
    hb.now_us = 1000000u;
    hb.noise_state = 1u;
    hb.battery_v = 4.0f;
    hostbus_world.accel_m_s2[2] = 9.80665f;   /* level, at rest: +1 g on the chip's z (up) */
    hostbus_world.noise = 2;
    hostbus_world.range_m = 1.0f;
    icm42688_model_reset(false);
    bmi088_model_reset(false);
    vl53l1x_model_reset(false);
    hostbus_spi_reset();
    hostbus_i2c_reset();
    hostbus_flash_reset();
}

void hostbus_attach(uint32_t chips)
{
    icm42688_model_reset((chips & HOSTBUS_ICM42688) != 0);
    bmi088_model_reset((chips & HOSTBUS_BMI088) != 0);
    vl53l1x_model_reset((chips & HOSTBUS_VL53L1X) != 0);
}

void hostbus_boot(void)
{
    board_imu_init();
    board_altimeter_init();
}

void hostbus_set_time_us(uint64_t now_us) { hb.now_us = now_us; }
uint64_t hostbus_now_us(void) { return hb.now_us; }

void hostbus_imu_set(const float accel_m_s2[3], const float gyro_rad_s[3])
{
    memcpy(hostbus_world.accel_m_s2, accel_m_s2, sizeof hostbus_world.accel_m_s2);
    memcpy(hostbus_world.gyro_rad_s, gyro_rad_s, sizeof hostbus_world.gyro_rad_s);
}

void hostbus_imu_noise(uint32_t counts) { hostbus_world.noise = (int32_t)counts; }
void hostbus_range_set(float distance_m) { hostbus_world.range_m = distance_m; }

uint32_t hostbus_noise(void)
{
    if (hostbus_world.noise <= 0) return 0;
    hb.noise_state = hb.noise_state * 1103515245u + 12345u;
    int32_t span = 2 * hostbus_world.noise + 1;
    return (uint32_t)((int32_t)((hb.noise_state >> 8) % (uint32_t)span) - hostbus_world.noise);
}

int16_t hostbus_count(float value, float counts_per_unit)
{
    float c = value * counts_per_unit;
    int32_t n = (int32_t)(c >= 0.0f ? c + 0.5f : c - 0.5f);
    if (c > 40000.0f) n = 40000;
    if (c < -40000.0f) n = -40000;
    n += (int32_t)hostbus_noise();
    return (int16_t)(n > INT16_MAX ? INT16_MAX : (n < INT16_MIN ? INT16_MIN : n));
}

void hostbus_fault(hostbus_dev_t dev, hostbus_fault_t fault, uint32_t arg)
{
    hostbus_bus_fault(dev, fault, arg);
    if (dev == HOSTBUS_DEV_IMU) { icm42688_model_fault(fault, arg); bmi088_model_fault(false, fault, arg); }
    if (dev == HOSTBUS_DEV_IMU_GYRO) bmi088_model_fault(true, fault, arg);
    if (dev == HOSTBUS_DEV_ALT) vl53l1x_model_fault(fault, arg);
}

uint8_t hostbus_icm_reg(uint8_t reg) { return icm42688_model_reg(reg); }
uint8_t hostbus_bmi_acc_reg(uint8_t reg) { return bmi088_model_reg(false, reg); }
uint8_t hostbus_bmi_gyro_reg(uint8_t reg) { return bmi088_model_reg(true, reg); }
uint8_t hostbus_vl53_reg(uint16_t reg) { return vl53l1x_model_reg(reg); }

/* ---- board-internal services the STM32 files call ---- */

void board_delay_us(uint32_t us) { hb.now_us += us; }   /* time passes for the models too */
void board_watchdog_kick(void) { }

/* ---- the HAL pieces not under test ---- */

uint64_t hal_time_us(void) { return hb.now_us; }

size_t hostbus_serial_inject(uint8_t port, const uint8_t *buf, size_t len)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_push(&hb.rx[port], buf, len) : 0;
}

size_t hostbus_serial_take(uint8_t port, uint8_t *buf, size_t max)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_pop(&hb.tx[port], buf, max) : 0;
}

size_t hal_serial_read(uint8_t port, uint8_t *buf, size_t max)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_pop(&hb.rx[port], buf, max) : 0;
}

size_t hal_serial_write(uint8_t port, const uint8_t *buf, size_t len)
{
    return port < HAL_SERIAL_PORTS ? byte_fifo_push(&hb.tx[port], buf, len) : 0;
}

bool hal_serial_is_trusted(uint8_t port) { return port == HAL_SERIAL_WIRED; }

void hal_rotors_write(const float cmd[HAL_ROTOR_COUNT])
{
    for (int i = 0; i < HAL_ROTOR_COUNT; i++) {
        float c = cmd[i];
        hb.rotors[i] = c > 1.0f ? 1.0f : (c < -1.0f ? -1.0f : (c == c ? c : 0.0f));
    }
}

void hostbus_rotors_get(float out[4]) { memcpy(out, hb.rotors, sizeof hb.rotors); }
void hostbus_set_battery_v(float volts) { hb.battery_v = volts; }
float hal_battery_voltage_v(void) { return hb.battery_v; }
void hal_system_reboot(void) { hb.reboots++; }
