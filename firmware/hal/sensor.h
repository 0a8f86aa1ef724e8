/* HAL: why a sensor gives no trustworthy data, one value per sensor (hal_imu_fault,
 * hal_altimeter_fault). A board whose sensors cannot fail this way (host, SITL) reports OK; the
 * STM32F405 drivers detect each of these on the bus (docs/board.md "Sensor faults"). */
#pragma once

typedef enum {
    HAL_SENSOR_OK = 0,
    HAL_SENSOR_NO_ANSWER,     /* I2C address NACKed, or SPI reads all ones/zeros: absent or cut off */
    HAL_SENSOR_WRONG_ID,      /* answers, but WHO_AM_I / model id is not the expected chip */
    HAL_SENSOR_BUS_TIMEOUT,   /* a bus transfer never completed (bus held, peripheral stuck) */
    HAL_SENSOR_NO_DATA,       /* data-ready did not come within its timeout */
    HAL_SENSOR_STUCK,         /* the same raw sample over and over: frozen data */
    HAL_SENSOR_OUT_OF_RANGE,  /* readings saturated or outside the sensor's range, sustained */
    HAL_SENSOR_FAULT_COUNT
} hal_sensor_fault_t;
