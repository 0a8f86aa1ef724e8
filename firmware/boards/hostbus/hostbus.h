/* The hostbus board: the STM32F405 board's own sensor drivers and storage code (imu*.c,
 * altimeter.c, storage.c of boards/stm32f405) compiled for the host, with the board's bus and
 * flash API (stm32f405/board.h) implemented over datasheet models of the chips: ICM-42688-P and
 * BMI088 on SPI, VL53L1X on I2C, and the F405's flash (erase to 0xFF, programming only clears
 * bits, power that can fail after any byte). Every function here is for the test harness
 * (tests/board/hostbus.py); the firmware sees only firmware/hal/. Single instance per library. */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Chips on the buses (hostbus_attach). */
#define HOSTBUS_ICM42688 1u   /* SPI1, chip select PA4 */
#define HOSTBUS_BMI088 2u     /* SPI1, accelerometer on PA4, gyroscope on PC4 */
#define HOSTBUS_VL53L1X 4u    /* I2C1 at 0x29 */

/* Where a fault is injected. */
typedef enum { HOSTBUS_DEV_IMU = 0, HOSTBUS_DEV_IMU_GYRO, HOSTBUS_DEV_ALT, HOSTBUS_DEVS } hostbus_dev_t;

typedef enum {
    HOSTBUS_FAULT_NONE = 0,
    HOSTBUS_FAULT_WRONG_ID,   /* the id register answers arg (another chip on the footprint) */
    HOSTBUS_FAULT_SILENT,     /* device gone: SPI MISO reads arg (0xFF or 0x00), I2C NACKs its address */
    HOSTBUS_FAULT_TIMEOUT,    /* the bus transfer never completes (I2C SCL held low, SPI flags stuck) */
    HOSTBUS_FAULT_FREEZE,     /* data-ready keeps coming but the data registers stop updating */
    HOSTBUS_FAULT_NO_DRDY,    /* data-ready never sets again */
    HOSTBUS_FAULT_NO_BOOT,    /* VL53L1X: firmware never reports booted */
} hostbus_fault_t;

void hostbus_reset(void);             /* nothing attached, no faults, flash blank, time 1 s */
void hostbus_attach(uint32_t chips);  /* power the chips on (at the current time) */
void hostbus_boot(void);              /* the board's sensor bring-up: board_imu_init, board_altimeter_init */
void hostbus_set_time_us(uint64_t now_us);
void hostbus_fault(hostbus_dev_t dev, hostbus_fault_t fault, uint32_t arg);

/* Physics seen by the chips, in the chip's own axes (x forward, y left, z up as mounted). */
void hostbus_imu_set(const float accel_m_s2[3], const float gyro_rad_s[3]);
void hostbus_imu_noise(uint32_t counts);      /* +- counts of deterministic noise per axis */
void hostbus_range_set(float distance_m);     /* target along the VL53L1X's axis */
uint8_t hostbus_icm_reg(uint8_t reg);         /* model register contents, for tests */
uint8_t hostbus_bmi_acc_reg(uint8_t reg);
uint8_t hostbus_bmi_gyro_reg(uint8_t reg);
uint8_t hostbus_vl53_reg(uint16_t reg);
uint32_t hostbus_bus_transfers(hostbus_dev_t dev);

/* Serial ports, rotors, reboots: as the host board. */
size_t hostbus_serial_inject(uint8_t port, const uint8_t *buf, size_t len);
size_t hostbus_serial_take(uint8_t port, uint8_t *buf, size_t max);
void hostbus_rotors_get(float out[4]);
void hostbus_set_battery_v(float volts);

/* The flash model: the two storage sectors. */
#define HOSTBUS_FLASH_SECTOR_BYTES 16384u
#define HOSTBUS_FLASH_ERASE_STEPS 1024u   /* an erase clears the sector in these many steps of 4 words */
void hostbus_flash_load(int s, const uint8_t *data);   /* preload a whole sector */
void hostbus_flash_read(int s, uint8_t *out);           /* copy a whole sector out */
/* Power fails after `events` more flash events (one per byte programmed, one per erase chunk);
 * negative: never. After the cut every flash operation fails and changes nothing. */
void hostbus_flash_cut_after(int64_t events);
bool hostbus_flash_cut(void);                           /* the power has been cut */
uint64_t hostbus_flash_events(void);                    /* events since hostbus_reset */
