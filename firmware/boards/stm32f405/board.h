/* The STM32F405 flight board: every pin and peripheral choice in one place, and the few register
 * blocks the drivers use (addresses and bits from ST RM0090 "STM32F405/407 reference manual",
 * sections 2.3 memory map, 6 RCC, 3 flash, 8 GPIO, 28 SPI, 27 I2C, 30 USART, 13 ADC, 18 TIM3/4,
 * 21 IWDG; the core's SysTick/SCB/NVIC from the ARMv7-M ARM B3). No vendor headers: our own code. */
#pragma once
#include <stdbool.h>
#include <stdint.h>

/* ---- clocks: HSE 8 MHz crystal -> PLL (M 8, N 336, P 2, Q 7) -> SYSCLK 168 MHz, USB 48 MHz ---- */
#define BOARD_HSE_HZ 8000000u
#define BOARD_SYSCLK_HZ 168000000u
#define BOARD_APB1_HZ 42000000u     /* AHB / 4; its timers run at 84 MHz */
#define BOARD_APB2_HZ 84000000u     /* AHB / 2 */
#define BOARD_TIM_APB1_HZ 84000000u
#define BOARD_CLOCK_WAIT 100000u    /* bounded ready-bit polls (QEMU's RCC is a stub: never hang) */

/* ---- pins (all on the LQFP64 package) ----
 *   USART1  PA9 TX, PA10 RX (AF7)   port 0: telemetry radio, 115200 8N1, untrusted
 *   USART2  PA2 TX, PA3 RX (AF7)    port 1: wired link (USB-UART on the bench), 115200 8N1, trusted
 *   SPI1    PA5 SCK, PA6 MISO, PA7 MOSI (AF5), mode 3; chip selects (GPIO): PA4 the IMU
 *           (ICM-42688-P, or a BMI088's accelerometer CSB1), PC4 a BMI088's gyroscope CSB2
 *   I2C1    PB8 SCL, PB9 SDA (AF4), 400 kHz: VL53L1X laser altimeter at 0x29, looking down
 *   TIM3    PC6 CH1 left, PC7 CH2 right, PC8 CH3 front, PC9 CH4 rear (AF2): rotor PWM
 *   ADC1    PC0 = IN10: battery through a 10k/3.3k divider (x 4.03)
 *   LED     PB5 (high = on): heartbeat blink
 * In QEMU (-M netduinoplus2) the first -serial is USART1 and the second USART2. */
#define BOARD_UART_BAUD 115200u
#define BOARD_RADIO_USART USART1
#define BOARD_WIRED_USART USART2
#define BOARD_SPI_CS_PIN 4u                 /* PA4: BOARD_SPI_IMU */
#define BOARD_SPI_CS2_PIN 4u                /* PC4: BOARD_SPI_IMU_GYRO */
#define BOARD_VL53_ADDR 0x29u               /* 7-bit I2C address */
#define BOARD_PWM_MIN_US 1000u              /* ESC pulse at command -1 */
#define BOARD_PWM_MID_US 1500u              /* stopped (bidirectional ESC) */
#define BOARD_PWM_MAX_US 2000u              /* at command +1 */
#define BOARD_PWM_PERIOD_US 2500u           /* 400 Hz frame */
#define BOARD_ADC_BATTERY_CHANNEL 10u
#define BOARD_BATTERY_SCALE (3.3f / 4095.0f * 4.03f)  /* [V per count] */
#define BOARD_LED_PIN 5u                    /* PB5 */
#define BOARD_IWDG_TIMEOUT_MS 1000u         /* longer than a 16 KiB sector erase (max 500 ms) */

/* ---- flash map: 1 MiB, sectors 0-3 16 KiB, 4 64 KiB, 5-11 128 KiB (RM0090 3.3) ----
 * Sector 0: vectors, image header, start-up code; sectors 1 and 2: storage (used in turn);
 * sector 3 on: the rest of the image. A flasher skips the blank storage sectors (image header). */
#define BOARD_FLASH_BASE 0x08000000u
#define BOARD_STORAGE_A 0x08004000u         /* sector 1 */
#define BOARD_STORAGE_B 0x08008000u         /* sector 2 */
#define BOARD_STORAGE_SECTOR_A 1u
#define BOARD_STORAGE_SECTOR_B 2u
#define BOARD_STORAGE_SECTOR_BYTES 0x4000u
#define BOARD_IMAGE_HEADER_OFFSET 0x200u    /* after the 98-entry vector table */
#define BOARD_ID 0x0405u                    /* image header board id: "stm32f405 blimp board v1" */
#define BOARD_CHIP_ID 0x413u                /* DBGMCU_IDCODE DEV_ID of the STM32F405/407 */

/* ---- registers ---- */
#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

typedef struct { volatile uint32_t CR, PLLCFGR, CFGR, CIR, AHB1RSTR, AHB2RSTR, AHB3RSTR, r0, APB1RSTR,
                 APB2RSTR, r1[2], AHB1ENR, AHB2ENR, AHB3ENR, r2, APB1ENR, APB2ENR, r3[2], AHB1LPENR,
                 AHB2LPENR, AHB3LPENR, r4, APB1LPENR, APB2LPENR, r5[2], BDCR, CSR; } rcc_t;
#define RCC ((rcc_t *)0x40023800u)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_CSR_LSION (1u << 0)
#define RCC_AHB1_GPIOA (1u << 0)
#define RCC_AHB1_GPIOB (1u << 1)
#define RCC_AHB1_GPIOC (1u << 2)
#define RCC_APB1_TIM3 (1u << 1)
#define RCC_APB1_USART2 (1u << 17)
#define RCC_APB1_I2C1 (1u << 21)
#define RCC_APB1_PWR (1u << 28)
#define RCC_APB2_USART1 (1u << 4)
#define RCC_APB2_ADC1 (1u << 8)
#define RCC_APB2_SPI1 (1u << 12)

typedef struct { volatile uint32_t ACR, KEYR, OPTKEYR, SR, CR, OPTCR; } flash_t;
#define FLASH ((flash_t *)0x40023C00u)
#define FLASH_KEY1 0x45670123u
#define FLASH_KEY2 0xCDEF89ABu
#define FLASH_SR_BSY (1u << 16)
#define FLASH_SR_ERRORS 0xF2u              /* OPERR, WRPERR, PGAERR, PGPERR, PGSERR */
#define FLASH_CR_PG (1u << 0)
#define FLASH_CR_SER (1u << 1)
#define FLASH_CR_SNB_SHIFT 3u
#define FLASH_CR_PSIZE_X32 (2u << 8)
#define FLASH_CR_STRT (1u << 16)
#define FLASH_CR_LOCK (1u << 31)

typedef struct { volatile uint32_t MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFR[2]; } gpio_t;
#define GPIOA ((gpio_t *)0x40020000u)
#define GPIOB ((gpio_t *)0x40020400u)
#define GPIOC ((gpio_t *)0x40020800u)

typedef struct { volatile uint32_t SR, DR, BRR, CR1, CR2, CR3, GTPR; } usart_t;
#define USART1 ((usart_t *)0x40011000u)
#define USART2 ((usart_t *)0x40004400u)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_UE (1u << 13)
#define IRQ_USART1 37u
#define IRQ_USART2 38u

typedef struct { volatile uint32_t CR1, CR2, SR, DR, CRCPR, RXCRCR, TXCRCR, I2SCFGR, I2SPR; } spi_t;
#define SPI1 ((spi_t *)0x40013000u)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)

typedef struct { volatile uint32_t CR1, CR2, OAR1, OAR2, DR, SR1, SR2, CCR, TRISE, FLTR; } i2c_t;
#define I2C1 ((i2c_t *)0x40005400u)
#define I2C_CR1_PE (1u << 0)
#define I2C_CR1_START (1u << 8)
#define I2C_CR1_STOP (1u << 9)
#define I2C_CR1_ACK (1u << 10)
#define I2C_CR1_SWRST (1u << 15)
#define I2C_SR1_SB (1u << 0)
#define I2C_SR1_ADDR (1u << 1)
#define I2C_SR1_BTF (1u << 2)
#define I2C_SR1_RXNE (1u << 6)
#define I2C_SR1_TXE (1u << 7)
#define I2C_SR1_AF (1u << 10)

typedef struct { volatile uint32_t CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR,
                 CCR[4], BDTR, DCR, DMAR; } tim_t;
#define TIM3 ((tim_t *)0x40000400u)

typedef struct { volatile uint32_t SR, CR1, CR2, SMPR1, SMPR2, JOFR[4], HTR, LTR, SQR1, SQR2, SQR3, JSQR,
                 JDR[4], DR; } adc_t;
#define ADC1 ((adc_t *)0x40012000u)
#define ADC_COMMON_CCR REG32(0x40012304u)
#define ADC_SR_EOC (1u << 1)
#define ADC_CR2_ADON (1u << 0)
#define ADC_CR2_SWSTART (1u << 30)

#define IWDG_KR REG32(0x40003000u)
#define IWDG_PR REG32(0x40003004u)
#define IWDG_RLR REG32(0x40003008u)

#define DBGMCU_IDCODE REG32(0xE0042000u)
#define SYST_CSR REG32(0xE000E010u)
#define SYST_RVR REG32(0xE000E014u)
#define SYST_CVR REG32(0xE000E018u)
#define SCB_VTOR REG32(0xE000ED08u)
#define SCB_AIRCR REG32(0xE000ED0Cu)
#define SCB_CPACR REG32(0xE000ED88u)
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n))
#define NVIC_IPR8(irq) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (irq)))

/* ---- board-internal API between the board's files (not the HAL) ----
 * The sensor drivers (imu*.c, altimeter.c) and the storage records (storage.c) reach the hardware
 * only through the bus and flash functions below: spi.c, i2c.c and flash.c implement them on the
 * STM32F405, firmware/boards/hostbus/ on the host over datasheet models of the chips (tests). */
typedef enum {
    BOARD_BUS_OK = 0,
    BOARD_BUS_NACK,       /* I2C: address or data byte not acknowledged */
    BOARD_BUS_TIMEOUT,    /* the transfer did not complete within its bounded wait */
} board_bus_t;

/* SPI1 devices (one chip select each). */
#define BOARD_SPI_IMU 0u        /* PA4 */
#define BOARD_SPI_IMU_GYRO 1u   /* PC4 */
void board_spi_init(void);
/* Select dev, clock n bytes out of tx (0: zeros) while reading n into rx (0: dropped), deselect. */
board_bus_t board_spi_xfer(uint8_t dev, const uint8_t *tx, uint8_t *rx, uint32_t n);

void board_i2c_init(void);
/* 16-bit register index (big-endian on the wire) then len data bytes. */
board_bus_t board_i2c_write(uint8_t addr7, uint16_t reg, const uint8_t *data, uint32_t len);
/* Register index, repeated START, len bytes (1 or 2: RM0090 27.3.3's procedures). */
board_bus_t board_i2c_read(uint8_t addr7, uint16_t reg, uint8_t *buf, uint32_t len);

/* Busy-wait at least us microseconds on hal_time_us (bounded: needs the SysTick running). */
void board_delay_us(uint32_t us);

/* The two storage sectors (0: sector 1, 1: sector 2), RM0090 3.6: erase sets every byte to 0xFF,
 * programming only clears bits (32-bit words, offset a multiple of 4). */
const uint8_t *board_flash_storage(int s);                 /* read view of sector s */
void board_flash_begin(void);                              /* unlock */
bool board_flash_erase_storage(int s);
bool board_flash_program_storage(int s, uint32_t offset, const uint8_t *src, uint32_t n);
void board_flash_end(void);                                /* lock, flush the data cache */

void board_clock_init(void);       /* clock.c: PLL, flash wait states, SysTick at 1 kHz */
uint32_t board_cycles(void);       /* clock.c: [SYSCLK cycles] free-running, wraps (for loop timing) */
void board_serial_init(void);      /* serial.c */
void board_imu_init(void);         /* imu.c: SPI1 + ICM-42688-P or BMI088 (probed) */
void board_altimeter_init(void);   /* altimeter.c: I2C1 + VL53L1X */
void board_rotors_init(void);      /* rotors.c: TIM3 PWM, outputs at the stop pulse */
void board_battery_init(void);     /* battery.c: ADC1 */
void board_watchdog_start(void);   /* system.c: IWDG */
void board_watchdog_kick(void);    /* system.c */
void board_gpio_af(gpio_t *port, uint32_t pin, uint32_t af);   /* system.c: pin to alternate function */
void board_gpio_output(gpio_t *port, uint32_t pin);            /* system.c */
static inline void board_irq_enable(uint32_t irq, uint8_t prio)
{
    NVIC_IPR8(irq) = (uint8_t)(prio << 4);
    NVIC_ISER(irq >> 5) = 1u << (irq & 31u);
}
