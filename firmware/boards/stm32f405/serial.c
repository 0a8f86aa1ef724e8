/* STM32F405 board, hal/serial.h: USART1 (port 0, radio) and USART2 (port 1, wired), 115200 8N1
 * (RM0090 30.6). Receive is interrupt-driven (RXNE) into a ring per port. Transmit goes through a
 * ring drained by polling TXE whenever the firmware writes, and by the TXE interrupt where the
 * hardware has one (QEMU 7.2's USART raises none: there the polled drain sends everything).
 * Each ring has one writer and one reader (ISR and main, or main and the masked drain): a side reads
 * the other's index once, copies the bytes in at most two pieces, then publishes its own index. */
#include "hal/serial.h"

#include <string.h>

#include "board.h"

#define RX_RING 1024u   /* power of two; 89 ms of bytes at 115200 */
#define TX_RING 2048u

typedef struct {
    uint8_t rx[RX_RING];                  /* bytes below rx_head are written before it moves */
    volatile uint32_t rx_head, rx_tail;   /* head: ISR writes; tail: main reads */
    uint8_t tx[TX_RING];
    volatile uint32_t tx_head, tx_tail;   /* head: main writes; tail: drained under a masked IRQ */
    volatile uint32_t rx_overruns;
} port_t;

/* A compiler barrier: the ring's bytes are stored (or copied out) before the index that hands them
 * over moves. One core, so the hardware keeps program order for the ISR. */
#define RING_BARRIER() __asm volatile("" ::: "memory")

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

/* Moves queued bytes into the data register while it is empty; arms TXEIE while bytes remain.
 * Runs with the port's interrupt masked or inside it, so neither index moves meanwhile. */
static void tx_drain(port_t *p, usart_t *u)
{
    uint32_t tail = p->tx_tail;
    const uint32_t head = p->tx_head;
    while (tail != head && (u->SR & USART_SR_TXE)) {
        u->DR = p->tx[tail & (TX_RING - 1u)];
        tail++;
    }
    p->tx_tail = tail;
    if (tail != head) u->CR1 |= USART_CR1_TXEIE;
    else u->CR1 &= ~USART_CR1_TXEIE;
}

static void usart_isr(port_t *p, usart_t *u)
{
    uint32_t sr = u->SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t byte = (uint8_t)u->DR;   /* reading DR clears RXNE and ORE */
        if (sr & USART_SR_ORE) p->rx_overruns++;
        const uint32_t head = p->rx_head;
        if (head - p->rx_tail < RX_RING) {
            p->rx[head & (RX_RING - 1u)] = byte;
            RING_BARRIER();
            p->rx_head = head + 1u;
        } else {
            p->rx_overruns++;
        }
    }
    if ((u->CR1 & USART_CR1_TXEIE) && (sr & USART_SR_TXE)) tx_drain(p, u);
}

void USART1_IRQHandler(void);
void USART2_IRQHandler(void);
void USART1_IRQHandler(void) { usart_isr(&ports[0], BOARD_RADIO_USART); }
void USART2_IRQHandler(void) { usart_isr(&ports[1], BOARD_WIRED_USART); }

size_t hal_serial_read(uint8_t port, uint8_t *buf, size_t max)
{
    if (port >= HAL_SERIAL_PORTS) return 0;
    port_t *p = &ports[port];
    const uint32_t tail = p->rx_tail;
    const uint32_t avail = p->rx_head - tail;   /* what has arrived up to now */
    RING_BARRIER();
    size_t n = avail < max ? avail : max;
    size_t at = tail & (RX_RING - 1u);
    size_t first = RX_RING - at < n ? RX_RING - at : n;   /* up to the ring's end, then from 0 */
    memcpy(buf, &p->rx[at], first);
    memcpy(buf + first, p->rx, n - first);
    RING_BARRIER();
    p->rx_tail = tail + (uint32_t)n;
    return n;
}

size_t hal_serial_write(uint8_t port, const uint8_t *buf, size_t len)
{
    if (port >= HAL_SERIAL_PORTS) return 0;
    port_t *p = &ports[port];
    const uint32_t head = p->tx_head;
    if (len > TX_RING - (head - p->tx_tail)) return 0;   /* whole frames or nothing */
    size_t at = head & (TX_RING - 1u);
    size_t first = TX_RING - at < len ? TX_RING - at : len;
    memcpy(&p->tx[at], buf, first);
    memcpy(p->tx, buf + first, len - first);
    RING_BARRIER();
    p->tx_head = head + (uint32_t)len;
    __asm volatile("cpsid i" ::: "memory");
    tx_drain(p, usarts[port]);
    __asm volatile("cpsie i" ::: "memory");
    return len;
}

bool hal_serial_is_trusted(uint8_t port) { return port == HAL_SERIAL_WIRED; }
