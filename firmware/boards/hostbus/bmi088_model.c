/* Model of the Bosch BMI088 on SPI (BST-BMI088-DS001). Two chips in one package:
 * accelerometer (CSB1): starts in I2C mode and ignores SPI until the first rising edge of CSB1
 * (6.1.1), answers a read with one dummy byte before the data (6.1.2); ACC_CHIP_ID 0x00 = 0x1E,
 * ACC_STATUS 0x03 (drdy bit 7, cleared when the data is read), ACC_X_LSB 0x12 .. ACC_Z_MSB 0x17
 * little-endian, ACC_CONF 0x40 (ODR bits 3:0, 0x0C = 1600 Hz; reset 0xA8), ACC_RANGE 0x41
 * (3 g << range; reset 0x01), ACC_PWR_CONF 0x7C (0x00 active, reset 0x03 suspend), ACC_PWR_CTRL
 * 0x7D (0x04 on, reset 0x00 off), ACC_SOFTRESET 0x7E = 0xB6 (1 ms; back to I2C mode). While off
 * or suspended no data-ready and the data reads 0.
 * gyroscope (CSB2): no dummy byte; GYRO_CHIP_ID 0x00 = 0x0F, RATE_X_LSB 0x02 .. RATE_Z_MSB 0x07
 * little-endian, GYRO_RANGE 0x0F (2000 dps >> range; reset 0x00), GYRO_BANDWIDTH 0x10 (bit 7 reads
 * 1; reset 0x80), GYRO_SOFTRESET 0x14 = 0xB6 (30 ms). */
#include <string.h>

#include "models.h"

#define ACC_STATUS 0x03u
#define ACC_DATA 0x12u
#define ACC_CONF 0x40u
#define ACC_RANGE 0x41u
#define ACC_PWR_CONF 0x7Cu
#define ACC_PWR_CTRL 0x7Du
#define ACC_SOFTRESET 0x7Eu
#define GYRO_DATA 0x02u
#define GYRO_RANGE 0x0Fu
#define GYRO_BANDWIDTH 0x10u
#define GYRO_SOFTRESET 0x14u

static const uint32_t acc_odr_hz[16] = {0, 0, 0, 0, 0, 12, 25, 50, 100, 200, 400, 800, 1600, 0, 0, 0};

typedef struct {
    uint8_t reg[128];
    uint64_t reset_until_us;
    hostbus_fault_t fault;
    uint32_t fault_arg;
    uint8_t frozen[6];
    bool have_frozen;
} chip_t;

static struct {
    bool powered;
    bool acc_spi;           /* the accelerometer saw a rising CSB1 edge since power-up / reset */
    uint64_t acc_on_us, drdy_seen_us;
    chip_t acc, gyro;
} m;

static void reset_acc(void)
{
    memset(m.acc.reg, 0, sizeof m.acc.reg);
    m.acc.reg[0x00] = 0x1Eu;
    m.acc.reg[ACC_CONF] = 0xA8u;
    m.acc.reg[ACC_RANGE] = 0x01u;
    m.acc.reg[ACC_PWR_CONF] = 0x03u;
    m.acc_spi = false;
}

static void reset_gyro(void)
{
    memset(m.gyro.reg, 0, sizeof m.gyro.reg);
    m.gyro.reg[0x00] = 0x0Fu;
    m.gyro.reg[GYRO_BANDWIDTH] = 0x80u;
}

void bmi088_model_reset(bool powered)
{
    memset(&m, 0, sizeof m);
    m.powered = powered;
    reset_acc();
    reset_gyro();
}

void bmi088_model_fault(bool gyro, hostbus_fault_t f, uint32_t arg)
{
    chip_t *c = gyro ? &m.gyro : &m.acc;
    c->fault = f;
    c->fault_arg = arg;
    c->have_frozen = false;
}

uint8_t bmi088_model_reg(bool gyro, uint8_t reg) { return (gyro ? m.gyro.reg : m.acc.reg)[reg & 0x7Fu]; }

static bool acc_active(uint64_t now)
{
    return m.acc.reg[ACC_PWR_CTRL] == 0x04u && m.acc.reg[ACC_PWR_CONF] == 0x00u && now >= m.acc_on_us + 1000u;
}

static void acc_sample(uint8_t out[6], uint64_t now)
{
    float range_g = 3.0f * (float)(1u << (m.acc.reg[ACC_RANGE] & 3u));
    for (int k = 0; k < 3; k++) {
        int16_t v = acc_active(now) ? hostbus_count(hostbus_world.accel_m_s2[k] / 9.80665f, 32768.0f / range_g) : 0;
        out[2 * k] = (uint8_t)v;
        out[2 * k + 1] = (uint8_t)((uint16_t)v >> 8);
    }
}

static void gyro_sample(uint8_t out[6])
{
    uint8_t r = m.gyro.reg[GYRO_RANGE];
    float range_dps = 2000.0f / (float)(1u << (r <= 4u ? r : 0u));
    for (int k = 0; k < 3; k++) {
        int16_t v = hostbus_count(hostbus_world.gyro_rad_s[k] * 57.29577951f, 32768.0f / range_dps);
        out[2 * k] = (uint8_t)v;
        out[2 * k + 1] = (uint8_t)((uint16_t)v >> 8);
    }
}

static void freeze(chip_t *c, uint8_t data[6])
{
    if (c->fault != HOSTBUS_FAULT_FREEZE) return;
    if (!c->have_frozen) { memcpy(c->frozen, data, 6); c->have_frozen = true; }
    memcpy(data, c->frozen, 6);
}

static uint8_t acc_read(uint8_t reg, const uint8_t data[6], uint64_t now)
{
    if (reg >= ACC_DATA && reg < ACC_DATA + 6u) { m.drdy_seen_us = now; return data[reg - ACC_DATA]; }
    if (reg == ACC_STATUS) {
        uint32_t hz = acc_odr_hz[m.acc.reg[ACC_CONF] & 15u];
        bool drdy = acc_active(now) && hz && m.acc.fault != HOSTBUS_FAULT_NO_DRDY && now - m.drdy_seen_us >= 1000000u / hz;
        return drdy ? 0x80u : 0x00u;
    }
    if (reg == 0x00u && m.acc.fault == HOSTBUS_FAULT_WRONG_ID) return (uint8_t)m.acc.fault_arg;
    return m.acc.reg[reg];
}

static void acc_write(uint8_t reg, uint8_t v, uint64_t now)
{
    if (reg == ACC_SOFTRESET) {
        if (v == 0xB6u) { reset_acc(); m.acc.reset_until_us = now + 1000u; }
        return;
    }
    if (reg == ACC_PWR_CTRL && v != m.acc.reg[reg]) m.acc_on_us = now;
    if (reg == 0x00u || reg == ACC_STATUS || (reg >= ACC_DATA && reg < ACC_DATA + 6u)) return;
    m.acc.reg[reg] = v;
}

static uint8_t gyro_read(uint8_t reg, const uint8_t data[6])
{
    if (reg >= GYRO_DATA && reg < GYRO_DATA + 6u) return data[reg - GYRO_DATA];
    if (reg == 0x00u && m.gyro.fault == HOSTBUS_FAULT_WRONG_ID) return (uint8_t)m.gyro.fault_arg;
    if (reg == GYRO_BANDWIDTH) return (uint8_t)(m.gyro.reg[reg] | 0x80u);
    return m.gyro.reg[reg];
}

static void gyro_write(uint8_t reg, uint8_t v, uint64_t now)
{
    if (reg == GYRO_SOFTRESET) {
        if (v == 0xB6u) { reset_gyro(); m.gyro.reset_until_us = now + 30000u; }
        return;
    }
    if (reg == 0x00u || (reg >= GYRO_DATA && reg < GYRO_DATA + 6u)) return;
    m.gyro.reg[reg] = v;
}

void bmi088_model_xfer(bool gyro, const uint8_t *tx, uint8_t *rx, uint32_t n)
{
    uint64_t now = hostbus_now_us();
    chip_t *c = gyro ? &m.gyro : &m.acc;
    memset(rx, 0, n);
    if (!m.powered || n == 0) return;
    if (c->fault == HOSTBUS_FAULT_SILENT) { memset(rx, (int)c->fault_arg, n); return; }
    if (now < c->reset_until_us) return;
    if (!gyro && !m.acc_spi) { m.acc_spi = true; return; }   /* this transaction's CSB1 edge selects SPI */
    uint8_t data[6];
    if (gyro) gyro_sample(data); else acc_sample(data, now);
    freeze(c, data);
    uint8_t reg = tx[0] & 0x7Fu;
    bool read = (tx[0] & 0x80u) != 0;
    uint32_t k = 1;
    if (read && !gyro) k = 2;   /* the accelerometer's dummy byte */
    for (; k < n; k++, reg = (uint8_t)((reg + 1u) & 0x7Fu)) {
        if (read) rx[k] = gyro ? gyro_read(reg, data) : acc_read(reg, data, now);
        else if (gyro) gyro_write(reg, tx[k], now);
        else acc_write(reg, tx[k], now);
    }
}
