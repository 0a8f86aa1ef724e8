/* Model of the ST VL53L1X on I2C (DS12385; register indexes of ST's ultra-lite driver, UM2510):
 * 16-bit big-endian register index, auto-increment. IDENTIFICATION__MODEL_ID 0x010F = 0xEA,
 * module type 0x0110 = 0xCC; FIRMWARE__SYSTEM_STATUS 0x00E5 bit 0 = booted (1.2 ms after power-up);
 * GPIO_HV_MUX__CTRL 0x0030 bit 4 = interrupt polarity (0: active high); GPIO__TIO_HV_STATUS 0x0031
 * bit 0 = new measurement (at the polarity); SYSTEM__INTERRUPT_CLEAR 0x0086 (write 1);
 * SYSTEM__MODE_START 0x0087 (0x40 start ranging, 0x00 stop); RESULT__RANGE_STATUS 0x0089 (bits 4:0:
 * 9 valid, 4 signal fail = no target within range); RESULT__FINAL_CROSSTALK_CORRECTED_RANGE_MM_SD0
 * 0x0096 big-endian [mm]; PHASECAL_CONFIG__TIMEOUT_MACROP 0x004B (0x0A long distance mode, 0x14
 * short). Long mode reaches 4 m (DS12385 table 8). One measurement per MEASURE_US while ranging
 * (the model's choice: the ULD's default 100 ms timing budget). */
#include <string.h>

#include "models.h"

#define REG_BOOT 0x00E5u
#define REG_GPIO_MUX 0x0030u
#define REG_GPIO_STATUS 0x0031u
#define REG_INT_CLEAR 0x0086u
#define REG_MODE_START 0x0087u
#define REG_RANGE_STATUS 0x0089u
#define REG_RANGE_MM 0x0096u
#define BOOT_US 1200u
#define MEASURE_US 100000u
#define RANGE_MAX_M 4.0f

static struct {
    bool powered;
    uint8_t reg[0x10000];
    uint64_t power_on_us, last_measure_us;
    bool ranging, irq;
    hostbus_fault_t fault;
    uint32_t fault_arg;
} m;

void vl53l1x_model_reset(bool powered)
{
    memset(&m, 0, sizeof m);
    m.powered = powered;
    m.power_on_us = hostbus_now_us();
    m.reg[0x010F] = 0xEAu;
    m.reg[0x0110] = 0xCCu;
    m.reg[REG_GPIO_MUX] = 0x11u;   /* reset: active low */
}

void vl53l1x_model_fault(hostbus_fault_t f, uint32_t arg)
{
    m.fault = f;
    m.fault_arg = arg;
}

uint8_t vl53l1x_model_reg(uint16_t reg) { return m.reg[reg]; }
uint8_t hostbus_vl53_powered(void) { return m.powered ? 1u : 0u; }

/* Measurements due up to now. */
static void advance(uint64_t now)
{
    if (!m.ranging || m.fault == HOSTBUS_FAULT_NO_DRDY) return;
    while (now - m.last_measure_us >= MEASURE_US) {
        m.last_measure_us += MEASURE_US;
        m.irq = true;
        if (m.fault == HOSTBUS_FAULT_FREEZE) continue;   /* the result registers stop updating */
        float d = hostbus_world.range_m;
        uint16_t mm = 0;
        uint8_t status = 4u;   /* signal fail: no target within range */
        if (d > 0.0f && d <= RANGE_MAX_M) {
            int32_t n = (int32_t)(d * 1000.0f + 0.5f) + (int32_t)hostbus_noise();
            mm = (uint16_t)(n < 0 ? 0 : n);
            status = 9u;
        }
        m.reg[REG_RANGE_STATUS] = status;
        m.reg[REG_RANGE_MM] = (uint8_t)(mm >> 8);
        m.reg[REG_RANGE_MM + 1u] = (uint8_t)mm;
    }
}

static uint8_t read_reg(uint16_t reg, uint64_t now)
{
    if (reg == REG_BOOT) return (m.fault != HOSTBUS_FAULT_NO_BOOT && now >= m.power_on_us + BOOT_US) ? 1u : 0u;
    if (reg == REG_GPIO_STATUS) {
        bool active_high = (m.reg[REG_GPIO_MUX] & 0x10u) == 0;
        return (uint8_t)((m.irq == active_high) ? 1u : 0u);
    }
    if (m.fault == HOSTBUS_FAULT_WRONG_ID && (reg == 0x010Fu || reg == 0x0110u))
        return (uint8_t)(reg == 0x010Fu ? m.fault_arg >> 8 : m.fault_arg);
    return m.reg[reg];
}

static void write_reg(uint16_t reg, uint8_t v, uint64_t now)
{
    if (reg == REG_INT_CLEAR) { if (v & 1u) m.irq = false; return; }
    if (reg == REG_MODE_START) {
        bool start = v == 0x40u;
        if (start && !m.ranging) m.last_measure_us = now;
        m.ranging = start;
        m.reg[reg] = v;
        return;
    }
    if (reg == REG_BOOT || reg == 0x010Fu || reg == 0x0110u || reg == REG_GPIO_STATUS) return;
    m.reg[reg] = v;
}

void vl53l1x_model_write(uint16_t reg, const uint8_t *data, uint32_t len)
{
    uint64_t now = hostbus_now_us();
    advance(now);
    for (uint32_t k = 0; k < len; k++) write_reg((uint16_t)(reg + k), data[k], now);
}

void vl53l1x_model_read(uint16_t reg, uint8_t *buf, uint32_t len)
{
    uint64_t now = hostbus_now_us();
    advance(now);
    for (uint32_t k = 0; k < len; k++) buf[k] = read_reg((uint16_t)(reg + k), now);
}
