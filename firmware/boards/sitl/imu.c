/* SITL board, hal/imu.h: the simulator's latest IMU sample, reported once as new. */
#include "hal/imu.h"

#include "sitl_state.h"

bool hal_imu_read(hal_imu_sample_t *out)
{
    if (!sitl.imu_new) return false;
    sitl.imu_new = false;
    *out = sitl.imu;
    return true;
}

/* The simulated IMU never fails on a bus (sensor faults are the stm32f405 drivers'). */
hal_sensor_fault_t hal_imu_fault(void) { return HAL_SENSOR_OK; }
