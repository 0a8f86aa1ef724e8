/* A byte FIFO for the host test boards' serial ports (boards/host, and boards/hostbus which
 * includes it): push takes what fits, pop hands out the oldest bytes. Host-only, not firmware. */
#ifndef BOARDS_HOST_BYTE_FIFO_H
#define BOARDS_HOST_BYTE_FIFO_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define BYTE_FIFO_SIZE 8192u

typedef struct {
    uint8_t buf[BYTE_FIFO_SIZE];
    size_t len;
} byte_fifo_t;

static inline size_t byte_fifo_push(byte_fifo_t *f, const uint8_t *buf, size_t len)
{
    size_t n = len < BYTE_FIFO_SIZE - f->len ? len : BYTE_FIFO_SIZE - f->len;
    memcpy(f->buf + f->len, buf, n);
    f->len += n;
    return n;
}

static inline size_t byte_fifo_pop(byte_fifo_t *f, uint8_t *buf, size_t max)
{
    if (f->len == 0) return 0; /* the common case: every port is polled every iteration */
    size_t n = max < f->len ? max : f->len;
    memcpy(buf, f->buf, n);
    memmove(f->buf, f->buf + n, f->len - n);
    f->len -= n;
    return n;
}

#endif
