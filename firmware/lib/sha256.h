/* SHA-256 (FIPS 180-4 section 6.2), for MAVLink 2 signing (DESIGN.md contract 6): the structure of
 * the compact C implementations (OpenSSL's sha256.c ROUND_16_63, Gladman's): the message schedule
 * in a window of 16 words, computed inside rounds 16-63, which are unrolled sixteen at a time, so no
 * variable is shuffled between rounds and every window index is a constant. The link plugs it into
 * the generated MAVLink library through the library's HAVE_MAVLINK_SHA256 hook (mavlink_sha256.h). */
#pragma once
#include <stddef.h>
#include <stdint.h>

/* A 32-byte prefix (the MAVLink signing key, which starts every signed message) with what of the
 * first block depends on it alone done once: rounds 0-7, and the halves W[t-16] + sigma0(W[t-15])
 * of schedule words W16..W22. A message hashed after it starts from round 8. */
typedef struct {
    uint8_t bytes[32];
    uint32_t w[8];        /* the same as big-endian words W0..W7 */
    uint32_t v[8];        /* working variables a..h after round 7 of the first block */
    uint32_t ws[7];       /* W[t-16] + sigma0(W[t-15]) for t = 16..22 (section 6.2.2 step 1) */
} sha256_prefix32_t;

/* A message whose length mod 64 is 56..63 ends in a block of padding only (zeros and the length in
 * bits, section 5.1.1), whose schedule therefore depends on the length alone. The cache keeps that
 * schedule, each word with its round constant added, for the last two lengths padded so: a message
 * length hashed again (a telemetry message) skips the schedule. Zero it before first use. */
typedef struct {
    uint64_t bits[2];     /* [bit] the message length of each entry; 0: empty */
    uint32_t kw[2][64];   /* K[t] + W[t] of the padding block, per entry */
    uint8_t next;         /* the entry a new length replaces */
} sha256_pad_cache_t;

typedef struct {
    uint32_t h[8];        /* chaining state H(i) */
    uint8_t block[64];    /* bytes not yet compressed */
    uint64_t len;         /* [bytes] hashed so far */
    const sha256_prefix32_t *prefix; /* the first block starts with it (sha256_init_prefix32) */
    sha256_pad_cache_t *pad;         /* NULL, or the cache for a padding-only last block */
} sha256_ctx_t;

void sha256_init(sha256_ctx_t *c);
void sha256_prefix32(sha256_prefix32_t *p, const uint8_t prefix[32]);
/* = sha256_init then sha256_update with the prefix's 32 bytes; p must outlive c's first block. */
void sha256_init_prefix32(sha256_ctx_t *c, const sha256_prefix32_t *p);
/* After an init: sha256_final may use (and fill) the cache; it must outlive c. */
void sha256_use_pad_cache(sha256_ctx_t *c, sha256_pad_cache_t *pad);
void sha256_update(sha256_ctx_t *c, const void *data, size_t len);
/* Padding and length (section 5.1.1), then the first n <= 32 bytes of the digest. */
void sha256_final(sha256_ctx_t *c, uint8_t *out, size_t n);
/* One compression: h = H(h, block) (section 6.2.2). */
void sha256_compress(uint32_t h[8], const uint8_t block[64]);
