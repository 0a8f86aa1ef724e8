/* The SITL board's harness API (sitl_board.h): state, FIFOs, the per-tick exchange with the
 * simulator. The HAL functions themselves are in the files named after firmware/hal/. */
#include "sitl_board.h"

#include <string.h>

#include "modules/fw.h"
#include "sitl_state.h"

sitl_state_t sitl;

size_t sitl_fifo_push(sitl_fifo_t *f, const uint8_t *buf, size_t len)
{
    size_t n = len < SITL_SERIAL_BUF - f->len ? len : SITL_SERIAL_BUF - f->len;
    for (size_t i = 0; i < n; i++) f->buf[(f->head + f->len + i) % SITL_SERIAL_BUF] = buf[i];
    f->len += n;
    return n;
}

size_t sitl_fifo_pop(sitl_fifo_t *f, uint8_t *buf, size_t max)
{
    size_t n = max < f->len ? max : f->len;
    for (size_t i = 0; i < n; i++) buf[i] = f->buf[(f->head + i) % SITL_SERIAL_BUF];
    f->head = (f->head + n) % SITL_SERIAL_BUF;
    f->len -= n;
    return n;
}

void sitl_board_reset(void)
{
    char dir[sizeof sitl.storage_dir];
    memcpy(dir, sitl.storage_dir, sizeof dir);
    memset(&sitl, 0, sizeof sitl);
    memcpy(sitl.storage_dir, dir, sizeof dir);
    sitl.battery_v = -1.0f;
}

void sitl_reboot(uint64_t now_us)
{
    static uint8_t keep[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];
    size_t keep_len[HAL_STORAGE_SLOTS];
    uint32_t reboots = sitl.reboots;
    memcpy(keep, sitl.storage, sizeof keep);
    memcpy(keep_len, sitl.storage_len, sizeof keep_len);
    sitl_board_reset();
    memcpy(sitl.storage, keep, sizeof keep);
    memcpy(sitl.storage_len, keep_len, sizeof keep_len);
    sitl.reboots = reboots;
    sitl_boot(now_us);
}

int sitl_storage_dir(const char *dir)
{
    if (dir == NULL) dir = "";
    size_t n = strlen(dir);
    if (n + 16 >= sizeof sitl.storage_dir) return -1;
    memcpy(sitl.storage_dir, dir, n + 1);
    return 0;
}

void sitl_boot(uint64_t now_us)
{
    sitl.boot_us = now_us;
    sitl.now_us = 0;
    fw_init(0);
}

static uint64_t since_boot(uint64_t sim_us) { return sim_us > sitl.boot_us ? sim_us - sitl.boot_us : 0; }

void sitl_step(uint64_t now_us, const float in[SITL_IN_COUNT], uint64_t imu_time_us,
               uint64_t alt_time_us, float out[SITL_OUT_COUNT])
{
    sitl.now_us = since_boot(now_us);
    if (in[SITL_IN_IMU_NEW] != 0.0f) {
        memcpy(sitl.imu.gyro_rad_s, &in[SITL_IN_GYRO], sizeof sitl.imu.gyro_rad_s);
        memcpy(sitl.imu.accel_m_s2, &in[SITL_IN_ACCEL], sizeof sitl.imu.accel_m_s2);
        sitl.imu.time_us = since_boot(imu_time_us);
        sitl.imu_new = true;
    }
    if (in[SITL_IN_ALT_NEW] != 0.0f) {
        sitl.alt.range_m = in[SITL_IN_RANGE];
        sitl.alt.valid = in[SITL_IN_ALT_VALID] != 0.0f;
        sitl.alt.time_us = since_boot(alt_time_us);
        sitl.alt_new = true;
    }
    sitl.battery_v = in[SITL_IN_BATTERY];
    fw_step(sitl.now_us);
    memcpy(&out[SITL_OUT_ROTOR], sitl.rotors, sizeof sitl.rotors);
    out[SITL_OUT_TX_RADIO] = (float)sitl.tx[HAL_SERIAL_RADIO].len;
    out[SITL_OUT_TX_WIRED] = (float)sitl.tx[HAL_SERIAL_WIRED].len;
    out[SITL_OUT_REBOOTS] = (float)sitl.reboots;
}

size_t sitl_serial_inject(uint8_t port, const uint8_t *buf, size_t len)
{
    return port < HAL_SERIAL_PORTS ? sitl_fifo_push(&sitl.rx[port], buf, len) : 0;
}

size_t sitl_serial_take(uint8_t port, uint8_t *buf, size_t max)
{
    return port < HAL_SERIAL_PORTS ? sitl_fifo_pop(&sitl.tx[port], buf, max) : 0;
}

uint32_t sitl_loop_period_us(void) { return fw_loop_period_us(); }
