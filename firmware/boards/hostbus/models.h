/* The chip models of the hostbus board (one file each, register maps and timing from the
 * datasheets named there). Each model answers one SPI transaction (chip select low to high) or
 * one I2C register access at the board's time, hostbus_now_us(). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "hostbus.h"

uint64_t hostbus_now_us(void);
/* Between the board's files (board.c, spi.c, i2c.c, flash.c). */
void hostbus_spi_reset(void);
void hostbus_i2c_reset(void);
void hostbus_flash_reset(void);
void hostbus_bus_fault(hostbus_dev_t d, hostbus_fault_t f, uint32_t a);
void hostbus_i2c_fault(hostbus_fault_t f);
uint32_t hostbus_i2c_transfers(void);
uint8_t hostbus_vl53_powered(void);
uint32_t hostbus_noise(void);   /* deterministic noise in [-amplitude, +amplitude] counts, as uint32 */
int16_t hostbus_count(float value, float counts_per_unit);   /* quantise, + noise, saturate */

typedef struct {
    float accel_m_s2[3], gyro_rad_s[3];   /* chip axes */
    int32_t noise;                        /* +- counts */
    float range_m;
} hostbus_world_t;
extern hostbus_world_t hostbus_world;

void icm42688_model_reset(bool powered);
void icm42688_model_xfer(const uint8_t *tx, uint8_t *rx, uint32_t n);
void icm42688_model_fault(hostbus_fault_t f, uint32_t arg);
uint8_t icm42688_model_reg(uint8_t reg);

void bmi088_model_reset(bool powered);
void bmi088_model_xfer(bool gyro, const uint8_t *tx, uint8_t *rx, uint32_t n);
void bmi088_model_fault(bool gyro, hostbus_fault_t f, uint32_t arg);
uint8_t bmi088_model_reg(bool gyro, uint8_t reg);

void vl53l1x_model_reset(bool powered);
void vl53l1x_model_write(uint16_t reg, const uint8_t *data, uint32_t len);
void vl53l1x_model_read(uint16_t reg, uint8_t *buf, uint32_t len);
void vl53l1x_model_fault(hostbus_fault_t f, uint32_t arg);
uint8_t vl53l1x_model_reg(uint16_t reg);
