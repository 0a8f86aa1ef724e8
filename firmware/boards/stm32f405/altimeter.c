/* STM32F405 board, hal/altimeter.h: VL53L1X time-of-flight ranger on I2C1 (i2c.c) at 0x29 (ST
 * VL53L1X datasheet DS12385 and UM2510 ultra-lite driver register sequence: model id 0x010F =
 * 0xEACC, boot state 0x00E5, default configuration 0x2D..0x87, data ready in 0x0031, range status
 * 0x0089, range [mm] 0x0096, interrupt clear 0x0086, mode start 0x0087). Every wait is bounded
 * (QEMU's I2C is a stub): a sensor that does not answer is reported absent, and a working one
 * that goes bad turns into a fault (hal_altimeter_fault): consecutive NACKs or bus timeouts, no
 * data-ready, the same reading over and over, readings outside its range. */
#include "hal/altimeter.h"

#include "board.h"
#include "hal/clock.h"
#include "modules/hil.h"

#define VL53_MODEL_ID 0x010Fu
#define VL53_BOOT_STATE 0x00E5u
#define VL53_GPIO_STATUS 0x0031u
#define VL53_RANGE_STATUS 0x0089u
#define VL53_RANGE_MM 0x0096u
#define VL53_INT_CLEAR 0x0086u
#define VL53_MODE_START 0x0087u
#define VL53_RAW_STATUS_VALID 9u     /* raw range status "range valid" */
#define VL53_RANGE_MAX_MM 4000u      /* long distance mode, DS12385 table 8 */
#define ALT_BUS_ERRORS 3u            /* consecutive failed reads -> NO_ANSWER / BUS_TIMEOUT */
#define ALT_DATA_TIMEOUT_US 500000u  /* no data-ready this long (5 measurements) -> NO_DATA */
#define ALT_STUCK_READINGS 20u       /* identical readings in a row -> STUCK */
#define ALT_RANGE_READINGS 10u       /* invalid readings in a row -> OUT_OF_RANGE */

/* The sensor's default configuration for registers 0x2D..0x87 (UM2510 ultra-lite driver), long
 * distance mode, interrupt on new sample; the last byte (0x87 = 0x40) starts ranging. */
static const uint8_t vl53_default_config[91] = {
    0x00, 0x00, 0x00, 0x01, 0x02, 0x00, 0x02, 0x08, 0x00, 0x08, 0x10, 0x01, 0x01, 0x00, 0x00, 0x00,
    0x00, 0xff, 0x00, 0x0F, 0x00, 0x00, 0x00, 0x00, 0x00, 0x20, 0x0b, 0x00, 0x00, 0x02, 0x0a, 0x21,
    0x00, 0x00, 0x05, 0x00, 0x00, 0x00, 0x00, 0xc8, 0x00, 0x00, 0x38, 0xff, 0x01, 0x00, 0x08, 0x00,
    0x00, 0x01, 0xdb, 0x0f, 0x01, 0xf1, 0x0d, 0x01, 0x68, 0x00, 0x80, 0x08, 0xb8, 0x00, 0x00, 0x00,
    0x00, 0x0f, 0x89, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x01, 0x0f, 0x0d, 0x0e, 0x0e, 0x00,
    0x00, 0x02, 0xc7, 0xff, 0x9B, 0x00, 0x00, 0x00, 0x01, 0x01, 0x40,
};

static struct {
    bool ok;                      /* found and ranging */
    hal_sensor_fault_t init_fault;
    uint32_t bus_errors, same, invalid;
    board_bus_t last_error;
    uint8_t last[3];              /* status, range [mm] big-endian */
    uint64_t last_data_us;
    bool waiting;                 /* reads have found no new data since wait_since_us */
    uint64_t wait_since_us;
} alt;

static hal_sensor_fault_t bus_fault(board_bus_t r)
{
    return r == BOARD_BUS_NACK ? HAL_SENSOR_NO_ANSWER : HAL_SENSOR_BUS_TIMEOUT;
}

static board_bus_t vl53_read(uint16_t reg, uint8_t *buf, uint32_t len) { return board_i2c_read(BOARD_VL53_ADDR, reg, buf, len); }
static board_bus_t vl53_write8(uint16_t reg, uint8_t v) { return board_i2c_write(BOARD_VL53_ADDR, reg, &v, 1); }

static board_bus_t vl53_data_ready(bool *ready)
{
    uint8_t s = 0;
    board_bus_t r = vl53_read(VL53_GPIO_STATUS, &s, 1);
    *ready = r == BOARD_BUS_OK && (s & 1u) != 0;   /* active-high interrupt (0x30 bit 4 = 0 in the configuration) */
    return r;
}

static hal_sensor_fault_t vl53_init(void)
{
    uint8_t id[2] = {0};
    board_bus_t r = vl53_read(VL53_MODEL_ID, id, 2);
    if (r != BOARD_BUS_OK) return bus_fault(r);
    if (id[0] != 0xEAu || id[1] != 0xCCu) return HAL_SENSOR_WRONG_ID;
    uint8_t booted = 0;
    for (int i = 0; i < 100 && !(booted & 1u); i++) {
        if ((r = vl53_read(VL53_BOOT_STATE, &booted, 1)) != BOARD_BUS_OK) return bus_fault(r);
        if (!(booted & 1u)) board_delay_us(1000);
    }
    if (!(booted & 1u)) return HAL_SENSOR_NO_DATA;
    if ((r = board_i2c_write(BOARD_VL53_ADDR, 0x2Du, vl53_default_config, sizeof vl53_default_config)) != BOARD_BUS_OK)
        return bus_fault(r);
    /* the first measurement calibrates the VHV; then stop, fix the VHV loop bound, start again */
    bool ready = false;
    for (int i = 0; i < 200 && !ready; i++) {
        if ((r = vl53_data_ready(&ready)) != BOARD_BUS_OK) return bus_fault(r);
        if (!ready) board_delay_us(1000);
    }
    if (!ready) return HAL_SENSOR_NO_DATA;
    if ((r = vl53_write8(VL53_INT_CLEAR, 1)) != BOARD_BUS_OK || (r = vl53_write8(VL53_MODE_START, 0)) != BOARD_BUS_OK ||
        (r = vl53_write8(0x0008u, 0x09u)) != BOARD_BUS_OK || (r = vl53_write8(0x000Bu, 0x00u)) != BOARD_BUS_OK ||
        (r = vl53_write8(VL53_MODE_START, 0x40u)) != BOARD_BUS_OK)
        return bus_fault(r);
    return HAL_SENSOR_OK;
}

void board_altimeter_init(void)
{
    board_i2c_init();
    alt.bus_errors = alt.same = alt.invalid = 0;
    alt.waiting = false;
    alt.init_fault = vl53_init();
    alt.ok = alt.init_fault == HAL_SENSOR_OK;
    alt.last_data_us = hal_time_us();
}

hal_sensor_fault_t hal_altimeter_fault(void)
{
    if (hil_active()) return HAL_SENSOR_OK;
    if (!alt.ok) return alt.init_fault;
    if (alt.bus_errors >= ALT_BUS_ERRORS) return bus_fault(alt.last_error);
    if (alt.waiting && hal_time_us() - alt.wait_since_us > ALT_DATA_TIMEOUT_US) return HAL_SENSOR_NO_DATA;
    if (alt.same >= ALT_STUCK_READINGS) return HAL_SENSOR_STUCK;
    if (alt.invalid >= ALT_RANGE_READINGS) return HAL_SENSOR_OUT_OF_RANGE;
    return HAL_SENSOR_OK;
}

static uint32_t bump(uint32_t n) { return n < UINT32_MAX ? n + 1u : n; }

bool hal_altimeter_read(hal_altimeter_sample_t *out)
{
    if (hil_active()) return hil_altimeter_read(out);
    if (!alt.ok) return false;
    bool ready = false;
    uint8_t status = 0, mm[2] = {0};
    board_bus_t r = vl53_data_ready(&ready);
    if (r == BOARD_BUS_OK && !ready) {
        if (!alt.waiting) { alt.waiting = true; alt.wait_since_us = hal_time_us(); }
        return false;
    }
    if (r == BOARD_BUS_OK) r = vl53_read(VL53_RANGE_STATUS, &status, 1);
    if (r == BOARD_BUS_OK) r = vl53_read(VL53_RANGE_MM, mm, 2);
    if (r == BOARD_BUS_OK) r = vl53_write8(VL53_INT_CLEAR, 1);
    if (r != BOARD_BUS_OK) {
        alt.bus_errors = bump(alt.bus_errors);
        alt.last_error = r;
        return false;
    }
    alt.bus_errors = 0;
    alt.waiting = false;
    alt.last_data_us = hal_time_us();
    uint16_t range_mm = (uint16_t)((uint16_t)(mm[0] << 8) | mm[1]);
    bool same = alt.last[0] == status && alt.last[1] == mm[0] && alt.last[2] == mm[1];
    alt.last[0] = status;
    alt.last[1] = mm[0];
    alt.last[2] = mm[1];
    bool valid = (status & 0x1Fu) == VL53_RAW_STATUS_VALID && range_mm <= VL53_RANGE_MAX_MM;
    alt.same = same && valid ? bump(alt.same) : 0u;   /* "no target" repeats honestly: not frozen */
    alt.invalid = valid ? 0u : bump(alt.invalid);
    out->range_m = (float)range_mm * 0.001f;
    out->valid = valid && alt.same < ALT_STUCK_READINGS;   /* a frozen reading is no reading */
    out->time_us = alt.last_data_us;
    return true;
}
