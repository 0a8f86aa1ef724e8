/* STM32F405 board, hal/imu.h: the IMU on SPI1, whichever of the chips in imu_drivers[] answers first
 * (imu_icm42688.c, imu_bmi088.c), and the checks that turn a misbehaving chip into a fault
 * (hal_imu_fault) instead of samples: consecutive bus errors, no data-ready, the same raw sample
 * over and over (a live MEMS sensor is never exactly still), an axis pinned at full scale (the
 * ICM-42688-P also reads -32768 from a sensor that is off). Mounting: chip x forward, y left,
 * z up, so body FRD = (x, -y, -z). In HIL mode (modules/hil.h) the samples come from HIL_SENSOR. */
#include "hal/imu.h"

#include <string.h>

#include "hal/clock.h"
#include "imu_driver.h"
#include "modules/hil.h"

#define IMU_BUS_ERRORS 5u           /* consecutive failed reads -> NO_ANSWER / BUS_TIMEOUT */
#define IMU_DATA_TIMEOUT_US 50000u  /* no data-ready this long (50 ODR periods) -> NO_DATA */
#define IMU_STUCK_SAMPLES 50u       /* identical raw samples in a row -> STUCK */
#define IMU_RANGE_SAMPLES 10u       /* samples in a row with an axis at full scale -> OUT_OF_RANGE */

static const imu_driver_t *const imu_drivers[] = {&imu_icm42688, &imu_bmi088};

static struct {
    const imu_driver_t *drv;     /* the chip found, or NULL */
    hal_sensor_fault_t init_fault;
    uint32_t bus_errors, same[2], saturated;   /* same[0] accelerometer, same[1] gyroscope */
    board_bus_t last_error;
    int16_t last_raw[6];
    uint64_t last_data_us;
    bool waiting;                 /* reads have found no new data since wait_since_us */
    uint64_t wait_since_us;
} imu;

void board_imu_init(void)
{
    memset(&imu, 0, sizeof imu);
    board_spi_init();
    imu.init_fault = HAL_SENSOR_NO_ANSWER;
    for (size_t k = 0; k < sizeof imu_drivers / sizeof imu_drivers[0]; k++) {
        hal_sensor_fault_t f = imu_drivers[k]->init();
        if (f == HAL_SENSOR_OK) { imu.drv = imu_drivers[k]; break; }
        /* keep the most telling reason: a chip that answered beats a bus with nobody on it */
        if (imu.init_fault == HAL_SENSOR_NO_ANSWER) imu.init_fault = f;
    }
    imu.init_fault = imu.drv ? HAL_SENSOR_OK : imu.init_fault;
    imu.last_data_us = hal_time_us();
}

hal_sensor_fault_t hal_imu_fault(void)
{
    if (hil_active()) return HAL_SENSOR_OK;
    if (!imu.drv) return imu.init_fault;
    if (imu.bus_errors >= IMU_BUS_ERRORS)
        return imu.last_error == BOARD_BUS_NACK ? HAL_SENSOR_NO_ANSWER : HAL_SENSOR_BUS_TIMEOUT;
    if (imu.waiting && hal_time_us() - imu.wait_since_us > IMU_DATA_TIMEOUT_US) return HAL_SENSOR_NO_DATA;
    if (imu.same[0] >= IMU_STUCK_SAMPLES || imu.same[1] >= IMU_STUCK_SAMPLES) return HAL_SENSOR_STUCK;
    if (imu.saturated >= IMU_RANGE_SAMPLES) return HAL_SENSOR_OUT_OF_RANGE;
    return HAL_SENSOR_OK;
}

static bool at_full_scale(const int16_t raw[6])
{
    for (int k = 0; k < 6; k++) if (raw[k] == INT16_MIN || raw[k] == INT16_MAX) return true;
    return false;
}

bool hal_imu_read(hal_imu_sample_t *out)
{
    if (hil_active()) return hil_imu_read(out);
    if (!imu.drv) return false;
    bool ready = false;
    int16_t raw[6];
    board_bus_t r = imu.drv->read(&ready, raw);
    if (r != BOARD_BUS_OK) {
        if (imu.bus_errors < UINT32_MAX) imu.bus_errors++;
        imu.last_error = r;
        return false;
    }
    imu.bus_errors = 0;
    if (!ready) {
        if (!imu.waiting) { imu.waiting = true; imu.wait_since_us = hal_time_us(); }
        return false;
    }
    imu.waiting = false;
    imu.last_data_us = hal_time_us();
    bool stuck = false;
    for (int k = 0; k < 2; k++) {   /* each sensor apart: a frozen gyro beside a live accelerometer */
        bool same = memcmp(&raw[3 * k], &imu.last_raw[3 * k], 3 * sizeof raw[0]) == 0;
        imu.same[k] = same ? (imu.same[k] < UINT32_MAX ? imu.same[k] + 1u : imu.same[k]) : 0u;
        stuck = stuck || imu.same[k] >= IMU_STUCK_SAMPLES;
    }
    memcpy(imu.last_raw, raw, sizeof raw);
    imu.saturated = at_full_scale(raw) ? (imu.saturated < UINT32_MAX ? imu.saturated + 1u : imu.saturated) : 0u;
    /* a clipped sample or a frozen chip gives no sample at all: the attitude filter coasts */
    if (imu.saturated > 0u || stuck) return false;
    float a = imu.drv->accel_m_s2_per_count, g = imu.drv->gyro_rad_s_per_count;
    out->accel_m_s2[0] = (float)raw[0] * a;
    out->accel_m_s2[1] = -(float)raw[1] * a;
    out->accel_m_s2[2] = -(float)raw[2] * a;
    out->gyro_rad_s[0] = (float)raw[3] * g;
    out->gyro_rad_s[1] = -(float)raw[4] * g;
    out->gyro_rad_s[2] = -(float)raw[5] * g;
    out->time_us = imu.last_data_us;
    return true;
}
