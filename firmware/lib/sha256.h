/* SHA-256 (FIPS 180-4 section 6.2), for MAVLink 2 signing (DESIGN.md contract 6): the structure of
 * the compact C implementations (OpenSSL's sha256.c ROUND_16_63, Gladman's): the message schedule
 * in a window of 16 words, computed inside rounds 16-63, which are unrolled sixteen at a time, so no
 * variable is shuffled between rounds and every window index is a constant. The link plugs it into
 * the generated MAVLink library through the library's HAVE_MAVLINK_SHA256 hook (mavlink_sha256.h). */
#pragma once
#include <stddef.h>
#include <stdint.h>

/* A 32-byte prefix (the MAVLink signing key, which starts every signed message) with rounds 0-7 of
 * the first block, which depend on it alone, done once: a message hashed after it skips them. */
typedef struct {
    uint8_t bytes[32];
    uint32_t w[8];        /* the same as big-endian words W0..W7 */
    uint32_t v[8];        /* working variables a..h after round 7 of the first block */
} sha256_prefix32_t;

typedef struct {
    uint32_t h[8];        /* chaining state H(i) */
    uint8_t block[64];    /* bytes not yet compressed */
    uint64_t len;         /* [bytes] hashed so far */
    const sha256_prefix32_t *prefix; /* the first block starts with it (sha256_init_prefix32) */
} sha256_ctx_t;

void sha256_init(sha256_ctx_t *c);
void sha256_prefix32(sha256_prefix32_t *p, const uint8_t prefix[32]);
/* = sha256_init then sha256_update with the prefix's 32 bytes; p must outlive c's first block. */
void sha256_init_prefix32(sha256_ctx_t *c, const sha256_prefix32_t *p);
void sha256_update(sha256_ctx_t *c, const void *data, size_t len);
/* Padding and length (section 5.1.1), then the first n <= 32 bytes of the digest. */
void sha256_final(sha256_ctx_t *c, uint8_t *out, size_t n);
/* One compression: h = H(h, block) (section 6.2.2). */
void sha256_compress(uint32_t h[8], const uint8_t block[64]);
