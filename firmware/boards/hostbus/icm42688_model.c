/* Model of the TDK ICM-42688-P on SPI (DS-000347 rev 1.x). 14.1: the first byte is the register
 * address, bit 7 set for a read; reads and writes auto-increment. 15, bank 0: DEVICE_CONFIG 0x11
 * bit 0 soft reset (no access answered for 1 ms; INT_STATUS RESET_DONE bit 4 after it),
 * INT_STATUS 0x2D (DATA_RDY bit 3, cleared on read), ACCEL_DATA_X1 0x1F .. GYRO_DATA_Z0 0x2A
 * big-endian, -32768 while a sensor is off or starting, PWR_MGMT0 0x4E (gyro mode bits 3:2, accel
 * mode bits 1:0, 3 = low noise; reset 0x00 = off), GYRO_CONFIG0 0x4F (FS_SEL bits 7:5: 2000 dps >>
 * FS_SEL; ODR bits 3:0, 6 = 1 kHz; reset 0x06), ACCEL_CONFIG0 0x50 (FS_SEL: 16 g >> FS_SEL; reset
 * 0x06), WHO_AM_I 0x75 = 0x47. Start-up from sleep (tables 1, 2): gyro 30 ms, accel 10 ms. */
#include <string.h>

#include "models.h"

#define REG_DEVICE_CONFIG 0x11u
#define REG_INT_STATUS 0x2Du
#define REG_DATA 0x1Fu
#define REG_PWR_MGMT0 0x4Eu
#define REG_GYRO_CONFIG0 0x4Fu
#define REG_ACCEL_CONFIG0 0x50u
#define REG_WHO_AM_I 0x75u
#define RESET_US 1000u
#define GYRO_STARTUP_US 30000u
#define ACCEL_STARTUP_US 10000u

static const uint32_t odr_hz[16] = {0, 32000, 16000, 8000, 4000, 2000, 1000, 200, 100, 50, 25, 12, 500, 0, 0, 0};

static struct {
    bool powered;
    uint8_t reg[128];
    uint64_t reset_until_us, gyro_on_us, accel_on_us, drdy_seen_us;
    hostbus_fault_t fault;
    uint32_t fault_arg;
    uint8_t frozen[12];
    bool have_frozen;
} m;

static void reset_registers(void)
{
    memset(m.reg, 0, sizeof m.reg);
    m.reg[REG_GYRO_CONFIG0] = 0x06u;
    m.reg[REG_ACCEL_CONFIG0] = 0x06u;
    m.reg[REG_WHO_AM_I] = 0x47u;
    m.reg[REG_INT_STATUS] = 0x10u;   /* RESET_DONE */
}

void icm42688_model_reset(bool powered)
{
    memset(&m, 0, sizeof m);
    m.powered = powered;
    reset_registers();
    m.drdy_seen_us = hostbus_now_us();
}

void icm42688_model_fault(hostbus_fault_t f, uint32_t arg)
{
    m.fault = f;
    m.fault_arg = arg;
    m.have_frozen = false;
}

uint8_t icm42688_model_reg(uint8_t reg) { return m.reg[reg & 0x7Fu]; }

/* The 12 data bytes at now: accel x y z then gyro x y z, big-endian counts. */
static void sample(uint8_t out[12], uint64_t now)
{
    uint8_t pm = m.reg[REG_PWR_MGMT0];
    float g_range_dps = 2000.0f / (float)(1u << (m.reg[REG_GYRO_CONFIG0] >> 5));
    float a_range_g = 16.0f / (float)(1u << ((m.reg[REG_ACCEL_CONFIG0] >> 5) & 3u));
    bool accel_on = (pm & 3u) >= 2u && now >= m.accel_on_us + ACCEL_STARTUP_US;
    bool gyro_on = ((pm >> 2) & 3u) == 3u && now >= m.gyro_on_us + GYRO_STARTUP_US;
    for (int k = 0; k < 6; k++) {
        bool is_gyro = k >= 3;
        int16_t v = INT16_MIN;
        if (is_gyro && gyro_on)
            v = hostbus_count(hostbus_world.gyro_rad_s[k - 3] * 57.29577951f, 32768.0f / g_range_dps);
        if (!is_gyro && accel_on)
            v = hostbus_count(hostbus_world.accel_m_s2[k] / 9.80665f, 32768.0f / a_range_g);
        out[2 * k] = (uint8_t)((uint16_t)v >> 8);
        out[2 * k + 1] = (uint8_t)v;
    }
}

static bool data_ready(uint64_t now)
{
    uint8_t pm = m.reg[REG_PWR_MGMT0];
    uint32_t hz = odr_hz[m.reg[REG_ACCEL_CONFIG0] & 15u];
    if (pm == 0 || hz == 0 || m.fault == HOSTBUS_FAULT_NO_DRDY) return false;
    return now - m.drdy_seen_us >= 1000000u / hz;
}

static uint8_t read_reg(uint8_t reg, const uint8_t data[12], uint64_t now)
{
    if (reg >= REG_DATA && reg < REG_DATA + 12u) return data[reg - REG_DATA];
    if (reg == REG_INT_STATUS) {
        uint8_t v = m.reg[REG_INT_STATUS];
        if (data_ready(now)) { v |= 0x08u; m.drdy_seen_us = now; }
        m.reg[REG_INT_STATUS] = 0;   /* every bit clears on read */
        return v;
    }
    if (reg == REG_WHO_AM_I && m.fault == HOSTBUS_FAULT_WRONG_ID) return (uint8_t)m.fault_arg;
    return m.reg[reg];
}

static void write_reg(uint8_t reg, uint8_t v, uint64_t now)
{
    if (reg == REG_DEVICE_CONFIG && (v & 1u)) {
        reset_registers();
        m.reset_until_us = now + RESET_US;
        m.have_frozen = false;
        return;
    }
    if (reg == REG_PWR_MGMT0) {
        if (((m.reg[reg] >> 2) & 3u) != ((v >> 2) & 3u)) m.gyro_on_us = now;
        if ((m.reg[reg] & 3u) != (v & 3u)) m.accel_on_us = now;
    }
    if (reg == REG_INT_STATUS || reg == REG_WHO_AM_I || (reg >= REG_DATA && reg < REG_DATA + 12u)) return;   /* read-only */
    m.reg[reg] = v;
}

void icm42688_model_xfer(const uint8_t *tx, uint8_t *rx, uint32_t n)
{
    uint64_t now = hostbus_now_us();
    memset(rx, 0, n);
    if (!m.powered || n == 0) return;
    if (m.fault == HOSTBUS_FAULT_SILENT) { memset(rx, (int)m.fault_arg, n); return; }
    if (now < m.reset_until_us) return;   /* in reset: nobody answers */
    uint8_t data[12];
    sample(data, now);
    if (m.fault == HOSTBUS_FAULT_FREEZE) {
        if (!m.have_frozen) { memcpy(m.frozen, data, sizeof data); m.have_frozen = true; }
        memcpy(data, m.frozen, sizeof data);
    }
    uint8_t reg = tx[0] & 0x7Fu;
    bool read = (tx[0] & 0x80u) != 0;
    for (uint32_t k = 1; k < n; k++, reg = (uint8_t)((reg + 1u) & 0x7Fu)) {
        if (read) rx[k] = read_reg(reg, data, now);
        else write_reg(reg, tx[k], now);
    }
}
