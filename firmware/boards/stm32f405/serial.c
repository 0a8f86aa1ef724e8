/* STM32F405 board, hal/serial.h: USART1 (port 0, radio) and USART2 (port 1, wired), 115200 8N1
 * (RM0090 30.6). Receive is interrupt-driven (RXNE) into a ring per port. Transmit goes through a
 * ring drained by polling TXE whenever the firmware writes, and by the TXE interrupt where the
 * hardware has one (QEMU 7.2's USART raises none: there the polled drain sends everything). */
#include "hal/serial.h"

#include "board.h"

#define RX_RING 1024u   /* power of two; 89 ms of bytes at 115200 */
#define TX_RING 2048u

typedef struct {
    volatile uint8_t rx[RX_RING];
    volatile uint32_t rx_head, rx_tail;   /* head: ISR writes; tail: main reads */
    uint8_t tx[TX_RING];
    volatile uint32_t tx_head, tx_tail;   /* head: main writes; tail: drained under a masked IRQ */
    volatile uint32_t rx_overruns;
} port_t;

static port_t ports[HAL_SERIAL_PORTS];   /* .bss: no 6 KiB of zeros copied from flash */
static usart_t *const usarts[HAL_SERIAL_PORTS] = {BOARD_RADIO_USART, BOARD_WIRED_USART};

static void usart_setup(usart_t *u, uint32_t pclk_hz)
{
    u->CR1 = 0;
    u->BRR = (pclk_hz + BOARD_UART_BAUD / 2u) / BOARD_UART_BAUD;   /* oversampling by 16 */
    u->CR2 = 0;
    u->CR3 = 0;
    u->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
}

void board_serial_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1_GPIOA;
    RCC->APB2ENR |= RCC_APB2_USART1;
    RCC->APB1ENR |= RCC_APB1_USART2;
    board_gpio_af(GPIOA, 9, 7);
    board_gpio_af(GPIOA, 10, 7);
    board_gpio_af(GPIOA, 2, 7);
    board_gpio_af(GPIOA, 3, 7);
    usart_setup(USART1, BOARD_APB2_HZ);
    usart_setup(USART2, BOARD_APB1_HZ);
    board_irq_enable(IRQ_USART1, 5);
    board_irq_enable(IRQ_USART2, 5);
}

/* Moves queued bytes into the data register while it is empty; arms TXEIE while bytes remain. */
static void tx_drain(port_t *p)
{
    usart_t *u = usarts[p - ports];
    while (p->tx_tail != p->tx_head && (u->SR & USART_SR_TXE)) {
        u->DR = p->tx[p->tx_tail & (TX_RING - 1u)];
        p->tx_tail++;
    }
    if (p->tx_tail != p->tx_head) u->CR1 |= USART_CR1_TXEIE;
    else u->CR1 &= ~USART_CR1_TXEIE;
}

static void usart_isr(port_t *p)
{
    usart_t *u = usarts[p - ports];
    uint32_t sr = u->SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t byte = (uint8_t)u->DR;   /* reading DR clears RXNE and ORE */
        if (sr & USART_SR_ORE) p->rx_overruns++;
        if (p->rx_head - p->rx_tail < RX_RING) {
            p->rx[p->rx_head & (RX_RING - 1u)] = byte;
            p->rx_head++;
        } else {
            p->rx_overruns++;
        }
    }
    if ((u->CR1 & USART_CR1_TXEIE) && (sr & USART_SR_TXE)) tx_drain(p);
}

void USART1_IRQHandler(void);
void USART2_IRQHandler(void);
void USART1_IRQHandler(void) { usart_isr(&ports[0]); }
void USART2_IRQHandler(void) { usart_isr(&ports[1]); }

size_t hal_serial_read(uint8_t port, uint8_t *buf, size_t max)
{
    if (port >= HAL_SERIAL_PORTS) return 0;
    port_t *p = &ports[port];
    size_t n = 0;
    while (n < max && p->rx_tail != p->rx_head) {
        buf[n++] = p->rx[p->rx_tail & (RX_RING - 1u)];
        p->rx_tail++;
    }
    return n;
}

size_t hal_serial_write(uint8_t port, const uint8_t *buf, size_t len)
{
    if (port >= HAL_SERIAL_PORTS) return 0;
    port_t *p = &ports[port];
    if (len > TX_RING - (p->tx_head - p->tx_tail)) return 0;   /* whole frames or nothing */
    size_t n = 0;
    while (n < len) {
        p->tx[p->tx_head & (TX_RING - 1u)] = buf[n++];
        p->tx_head++;
    }
    __asm volatile("cpsid i" ::: "memory");
    tx_drain(p);
    __asm volatile("cpsie i" ::: "memory");
    return n;
}

bool hal_serial_is_trusted(uint8_t port) { return port == HAL_SERIAL_WIRED; }
