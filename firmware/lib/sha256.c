/* SHA-256, FIPS 180-4 section 6.2 (see sha256.h). Checked against Python's hashlib and pymavlink's
 * signatures by tests/firmware/test_sha256.py and tests/firmware/test_link_signing.py. */
#include "sha256.h"

#include <string.h>

static const uint32_t K[64] = { /* section 4.2.2 */
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u,
};

static inline uint32_t ror(uint32_t x, unsigned n) { return (x >> n) | (x << (32u - n)); }

/* Section 4.1.2, in the forms OpenSSL's sha256 uses: the rotations nested, so that each Sigma costs
 * three rotations and two XORs on one register (ror(ror(ror(x,14)^x,5)^x,6) = ror(x,6)^ror(x,11)^
 * ror(x,25); on the Cortex-M4 a rotation folds into the XOR), and Ch with one operation fewer. */
#define CH(x, y, z) ((z) ^ ((x) & ((y) ^ (z))))
#define BSIG0(x) ror(ror(ror((x), 9) ^ (x), 11) ^ (x), 2)
#define BSIG1(x) ror(ror(ror((x), 14) ^ (x), 5) ^ (x), 6)
#define SSIG0(x) (ror(ror((x), 11) ^ (x), 7) ^ ((x) >> 3))
#define SSIG1(x) (ror(ror((x), 2) ^ (x), 17) ^ ((x) >> 10))

/* The message schedule (section 6.2.2 step 1) in a window of 16 words, computed in the round that
 * uses it: W[t] for t >= 16 takes the place of W[t - 16] in x. The index t mod 16 of each use is a
 * constant (the rounds are unrolled by 16), so x lives in registers and stack slots, not in an
 * indexed array. */
#define WIN(t) x[(t) & 15]
#define SCHED(t) (x[(t) & 15] += SSIG1(x[((t) + 14) & 15]) + x[((t) + 9) & 15] + SSIG0(x[((t) + 1) & 15]))

/* One round t (section 6.2.2 step 3) with the word wt, the eight working variables named by their
 * position. Maj(a,b,c) = b ^ ((a ^ b) & (b ^ c)), and this round's a ^ b is the next round's b ^ c
 * (OpenSSL's trick): ab is computed here, bc was computed by the previous round. */
#define ROUND(a, b, c, d, e, f, g, h, t, wt, ab, bc)                      \
    do {                                                                  \
        uint32_t t1 = (h) + BSIG1(e) + CH((e), (f), (g)) + K[t] + (wt);   \
        (ab) = (a) ^ (b);                                                 \
        (d) += t1;                                                        \
        (h) = t1 + BSIG0(a) + ((b) ^ ((ab) & (bc)));                      \
    } while (0)
/* Rounds t..t+7, their words from W(t). */
#define EIGHT(t, W)                                                       \
    do {                                                                  \
        ROUND(a, b, c, d, e, f, g, hh, (t) + 0, W((t) + 0), s, y);        \
        ROUND(hh, a, b, c, d, e, f, g, (t) + 1, W((t) + 1), y, s);        \
        ROUND(g, hh, a, b, c, d, e, f, (t) + 2, W((t) + 2), s, y);        \
        ROUND(f, g, hh, a, b, c, d, e, (t) + 3, W((t) + 3), y, s);        \
        ROUND(e, f, g, hh, a, b, c, d, (t) + 4, W((t) + 4), s, y);        \
        ROUND(d, e, f, g, hh, a, b, c, (t) + 5, W((t) + 5), y, s);        \
        ROUND(c, d, e, f, g, hh, a, b, (t) + 6, W((t) + 6), s, y);        \
        ROUND(b, c, d, e, f, g, hh, a, (t) + 7, W((t) + 7), y, s);        \
    } while (0)

static inline uint32_t load_be32(const uint8_t *p)
{
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | (uint32_t)p[3];
}

static inline void store_be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

/* Rounds t0..63 of one block (t0 = 0, or 8 after a prefix) from the working variables v (H itself
 * when t0 = 0), then H += them. head: the block's first eight words when already known (a prefix),
 * else NULL. */
static void compress_from(uint32_t h[8], const uint32_t v[8], const uint32_t *head, const uint8_t block[64],
                          int t0)
{
    uint32_t x[16];
    for (int t = 0; t < 8; t++) x[t] = head ? head[t] : load_be32(block + 4 * t);
    for (int t = 8; t < 16; t++) x[t] = load_be32(block + 4 * t);
    uint32_t a = v[0], b = v[1], c = v[2], d = v[3], e = v[4], f = v[5], g = v[6], hh = v[7];
    uint32_t s, y = b ^ c;
    if (t0 == 0) EIGHT(0, WIN);
    EIGHT(8, WIN);
    for (int t = 16; t < 64; t += 16) { /* t mod 16 = 0: every window index below is a constant */
        EIGHT(t, SCHED);
        EIGHT(t + 8, SCHED);
    }
    h[0] += a;
    h[1] += b;
    h[2] += c;
    h[3] += d;
    h[4] += e;
    h[5] += f;
    h[6] += g;
    h[7] += hh;
}

void sha256_compress(uint32_t h[8], const uint8_t block[64]) { compress_from(h, h, NULL, block, 0); }

static const uint32_t H0[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                               0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u}; /* section 5.3.3 */

void sha256_prefix32(sha256_prefix32_t *p, const uint8_t prefix[32])
{
    memcpy(p->bytes, prefix, 32);
    uint32_t *w = p->w;
#define W0(t) w[t]
    for (int t = 0; t < 8; t++) w[t] = load_be32(prefix + 4 * t);
    uint32_t a = H0[0], b = H0[1], c = H0[2], d = H0[3], e = H0[4], f = H0[5], g = H0[6], hh = H0[7];
    uint32_t s, y = b ^ c;
    EIGHT(0, W0);
    const uint32_t v[8] = {a, b, c, d, e, f, g, hh};
    memcpy(p->v, v, sizeof v);
}

void sha256_init_prefix32(sha256_ctx_t *c, const sha256_prefix32_t *p)
{
    memcpy(c->h, H0, sizeof H0);
    c->len = 32; /* block[0..31] stay unwritten: the first compression takes p->w instead */
    c->prefix = p;
}

void sha256_init(sha256_ctx_t *c)
{
    memcpy(c->h, H0, sizeof H0);
    c->len = 0;
    c->prefix = NULL;
}

/* The first block: from round 8 when it starts with a prefix whose rounds 0-7 are precomputed. */
static void compress_block(sha256_ctx_t *c, const uint8_t block[64])
{
    if (c->prefix) compress_from(c->h, c->prefix->v, c->prefix->w, block, 8); /* block = prefix + ... */
    else sha256_compress(c->h, block);
    c->prefix = NULL;
}

void sha256_update(sha256_ctx_t *c, const void *data, size_t len)
{
    const uint8_t *p = (const uint8_t *)data;
    size_t used = (size_t)(c->len % 64u);
    c->len += len;
    if (used) {
        size_t take = 64u - used < len ? 64u - used : len;
        memcpy(c->block + used, p, take);
        p += take;
        len -= take;
        if (used + take < 64u) return;
        compress_block(c, c->block);
    }
    for (; len >= 64u; p += 64, len -= 64u) compress_block(c, p);
    memcpy(c->block, p, len);
}

void sha256_final(sha256_ctx_t *c, uint8_t *out, size_t n)
{
    size_t used = (size_t)(c->len % 64u);
    uint64_t bits = c->len * 8u;
    c->block[used++] = 0x80u;
    if (used > 56u) {
        memset(c->block + used, 0, 64u - used);
        compress_block(c, c->block);
        used = 0;
    }
    memset(c->block + used, 0, 56u - used);
    store_be32(c->block + 56, (uint32_t)(bits >> 32));
    store_be32(c->block + 60, (uint32_t)bits);
    compress_block(c, c->block);
    for (size_t k = 0; k < n && k < 32u; k++) out[k] = (uint8_t)(c->h[k / 4u] >> (24u - 8u * (k % 4u)));
}
