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
 * indexed array; where a word of x is a known zero (a last block's padding) the compiler drops it. */
#define WIN(t) x[(t) & 15]
#define SCHED(t) (x[(t) & 15] += SSIG1(x[((t) + 14) & 15]) + x[((t) + 9) & 15] + SSIG0(x[((t) + 1) & 15]))
/* In the first block after a prefix, W[t-16] + sigma0(W[t-15]) for t <= 22 is the prefix's ws. */
#define SCHED_KEYED(t)                                                                              \
    ((t) <= 22 ? (x[(t) & 15] = ws[(t) <= 22 ? (t) - 16 : 0] + SSIG1(x[((t) + 14) & 15]) + x[((t) + 9) & 15]) \
               : SCHED(t))
/* K[t] + W[t], the word each round adds, from the window, the schedule, or a table of the sums. */
#define KWIN(t) (K[t] + WIN(t))
#define KSCHED(t) (K[t] + SCHED(t))
#define KSCHED_KEYED(t) (K[t] + SCHED_KEYED(t))
#define KTAB(t) kw[t]

/* One round (section 6.2.2 step 3) adding kw = K[t] + W[t], the eight working variables named by
 * their position. Maj(a,b,c) = b ^ ((a ^ b) & (b ^ c)), and this round's a ^ b is the next round's
 * b ^ c (OpenSSL's trick): ab is computed here, bc was computed by the previous round. */
#define ROUND(a, b, c, d, e, f, g, h, kw, ab, bc)                         \
    do {                                                                  \
        uint32_t t1 = (h) + BSIG1(e) + CH((e), (f), (g)) + (kw);          \
        (ab) = (a) ^ (b);                                                 \
        (d) += t1;                                                        \
        (h) = t1 + BSIG0(a) + ((b) ^ ((ab) & (bc)));                      \
    } while (0)
/* Rounds t..t+7, K[t] + W[t] from KW(t); after eight the variables are back in their places. */
#define EIGHT(t, KW)                                                      \
    do {                                                                  \
        ROUND(a, b, c, d, e, f, g, hh, KW((t) + 0), s, y);                \
        ROUND(hh, a, b, c, d, e, f, g, KW((t) + 1), y, s);                \
        ROUND(g, hh, a, b, c, d, e, f, KW((t) + 2), s, y);                \
        ROUND(f, g, hh, a, b, c, d, e, KW((t) + 3), y, s);                \
        ROUND(e, f, g, hh, a, b, c, d, KW((t) + 4), s, y);                \
        ROUND(d, e, f, g, hh, a, b, c, KW((t) + 5), y, s);                \
        ROUND(c, d, e, f, g, hh, a, b, KW((t) + 6), s, y);                \
        ROUND(b, c, d, e, f, g, hh, a, KW((t) + 7), y, s);                \
    } while (0)
#define VARS_FROM(v)                                                                               \
    uint32_t a = (v)[0], b = (v)[1], c = (v)[2], d = (v)[3], e = (v)[4], f = (v)[5], g = (v)[6], \
             hh = (v)[7];                                                                          \
    uint32_t s, y = b ^ c
#define ADD_VARS(h)                                                                                \
    do {                                                                                           \
        (h)[0] += a;                                                                               \
        (h)[1] += b;                                                                               \
        (h)[2] += c;                                                                               \
        (h)[3] += d;                                                                               \
        (h)[4] += e;                                                                               \
        (h)[5] += f;                                                                               \
        (h)[6] += g;                                                                               \
        (h)[7] += hh;                                                                              \
    } while (0)

/* Rounds 32-63 from the message schedule's window (each block but the cached padding one). */
#define ROUNDS_32_TO_63()                                                                          \
    do {                                                                                           \
        for (int t_ = 32; t_ < 64; t_ += 16) { /* t_ mod 16 = 0: constant window indices */      \
            EIGHT(t_, KSCHED);                                                                     \
            EIGHT(t_ + 8, KSCHED);                                                                 \
        }                                                                                          \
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

/* h = H(h, block): all 64 rounds. */
static void compress_full(uint32_t h[8], const uint8_t block[64])
{
    uint32_t x[16];
    for (int t = 0; t < 16; t++) x[t] = load_be32(block + 4 * t);
    VARS_FROM(h);
    EIGHT(0, KWIN);
    EIGHT(8, KWIN);
    for (int t = 16; t < 64; t += 16) { /* t mod 16 = 0: every window index below is a constant */
        EIGHT(t, KSCHED);
        EIGHT(t + 8, KSCHED);
    }
    ADD_VARS(h);
}

/* The first block, which starts with the prefix p (h = H0): rounds 8-63 from p's working
 * variables, and W16..W22 from p's halves ws (so W0..W6 are never needed). */
static void compress_keyed(uint32_t h[8], const sha256_prefix32_t *p, const uint8_t block[64])
{
    uint32_t x[16];
    const uint32_t *ws = p->ws;
    for (int t = 0; t < 7; t++) x[t] = 0u; /* not read: each is written (W16..W22) before use */
    x[7] = p->w[7];
    for (int t = 8; t < 16; t++) x[t] = load_be32(block + 4 * t);
    VARS_FROM(p->v);
    EIGHT(8, KWIN);
    EIGHT(16, KSCHED_KEYED);
    EIGHT(24, KSCHED_KEYED);
    ROUNDS_32_TO_63();
    ADD_VARS(h);
}

/* A last block with its data and the 0x80 byte in bytes 0..19: words 5..14 are zero (word 14 is
 * the length's high half, zero below 512 MiB) and word 15 is the length [bit]; the zeros drop out
 * of rounds 5..14 and of schedule words W16..W29. */
static void compress_short_last(uint32_t h[8], const uint8_t block[64], uint32_t bits)
{
    uint32_t x[16];
    for (int t = 0; t < 5; t++) x[t] = load_be32(block + 4 * t);
    for (int t = 5; t < 15; t++) x[t] = 0u;
    x[15] = bits;
    VARS_FROM(h);
    EIGHT(0, KWIN);
    EIGHT(8, KWIN);
    EIGHT(16, KSCHED);
    EIGHT(24, KSCHED);
    ROUNDS_32_TO_63();
    ADD_VARS(h);
}

/* A block whose K[t] + W[t] are known: the padding-only block from the cache. */
static void compress_table(uint32_t h[8], const uint32_t kw[64])
{
    VARS_FROM(h);
    for (int t = 0; t < 64; t += 8) EIGHT(t, KTAB);
    ADD_VARS(h);
}

void sha256_compress(uint32_t h[8], const uint8_t block[64]) { compress_full(h, block); }

static const uint32_t H0[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                               0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u}; /* section 5.3.3 */

void sha256_prefix32(sha256_prefix32_t *p, const uint8_t prefix[32])
{
    memcpy(p->bytes, prefix, 32);
    uint32_t *w = p->w;
#define KW0(t) (K[t] + w[t])
    for (int t = 0; t < 8; t++) w[t] = load_be32(prefix + 4 * t);
    for (int t = 16; t <= 22; t++) p->ws[t - 16] = w[t - 16] + SSIG0(w[t - 15]);
    VARS_FROM(H0);
    EIGHT(0, KW0);
    const uint32_t v[8] = {a, b, c, d, e, f, g, hh};
    memcpy(p->v, v, sizeof v);
}

void sha256_init_prefix32(sha256_ctx_t *c, const sha256_prefix32_t *p)
{
    memcpy(c->h, H0, sizeof H0);
    c->len = 32; /* block[0..31] stay unwritten: the first compression takes p->w instead */
    c->prefix = p;
    c->pad = NULL;
}

void sha256_init(sha256_ctx_t *c)
{
    memcpy(c->h, H0, sizeof H0);
    c->len = 0;
    c->prefix = NULL;
    c->pad = NULL;
}

void sha256_use_pad_cache(sha256_ctx_t *c, sha256_pad_cache_t *pad) { c->pad = pad; }

/* K[t] + W[t] of the padding-only block of a message of `bits` bits, from the cache or computed
 * into the entry used least recently. */
static const uint32_t *pad_schedule(sha256_pad_cache_t *pc, uint64_t bits)
{
    for (int i = 0; i < 2; i++) {
        if (pc->bits[i] == bits) {
            pc->next = (uint8_t)(1 - i);
            return pc->kw[i];
        }
    }
    int i = pc->next & 1;
    pc->next = (uint8_t)(1 - i);
    pc->bits[i] = bits;
    uint32_t w[64];
    for (int t = 0; t < 14; t++) w[t] = 0u;
    w[14] = (uint32_t)(bits >> 32);
    w[15] = (uint32_t)bits;
    for (int t = 16; t < 64; t++) w[t] = SSIG1(w[t - 2]) + w[t - 7] + SSIG0(w[t - 15]) + w[t - 16];
    for (int t = 0; t < 64; t++) pc->kw[i][t] = K[t] + w[t];
    return pc->kw[i];
}

/* The first block: from round 8 when it starts with a prefix whose rounds 0-7 are precomputed. */
static void compress_block(sha256_ctx_t *c, const uint8_t block[64])
{
    if (c->prefix) compress_keyed(c->h, c->prefix, block); /* block = prefix + ... */
    else compress_full(c->h, block);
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

/* The last block with its bytes from `used` on zero but the length [bit] in its last 8. */
static void compress_last(sha256_ctx_t *c, size_t used, uint64_t bits)
{
    memset(c->block + used, 0, 56u - used);
    store_be32(c->block + 56, (uint32_t)(bits >> 32));
    store_be32(c->block + 60, (uint32_t)bits);
    compress_block(c, c->block);
}

void sha256_final(sha256_ctx_t *c, uint8_t *out, size_t n)
{
    size_t used = (size_t)(c->len % 64u);
    uint64_t bits = c->len * 8u;
    c->block[used++] = 0x80u;
    if (used > 56u) { /* no room for the length: a block of padding only follows */
        memset(c->block + used, 0, 64u - used);
        compress_block(c, c->block);
        if (c->pad) compress_table(c->h, pad_schedule(c->pad, bits));
        else compress_last(c, 0, bits);
    } else if (used <= 20u && !c->prefix && (bits >> 32) == 0u) {
        memset(c->block + used, 0, 20u - used);
        compress_short_last(c->h, c->block, (uint32_t)bits);
    } else {
        compress_last(c, used, bits);
    }
    for (size_t k = 0; k < n && k < 32u; k++) out[k] = (uint8_t)(c->h[k / 4u] >> (24u - 8u * (k % 4u)));
}
