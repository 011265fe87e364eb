/* slosh_hmac: SHA-256 after FIPS 180-4 (Sec. 4.1.2, 4.2.2, 5.1.1, 5.3.3, 6.2) and HMAC after
 * RFC 2104 (layout in slosh_hmac.h). */
#include "slosh_hmac.h"

#include <string.h>

/* FIPS 180-4 Sec. 4.2.2: the first 32 bits of the fractional parts of the cube roots of the
 * first 64 primes. */
static const uint32_t K256[64] = {
    0x428A2F98u, 0x71374491u, 0xB5C0FBCFu, 0xE9B5DBA5u, 0x3956C25Bu, 0x59F111F1u, 0x923F82A4u, 0xAB1C5ED5u,
    0xD807AA98u, 0x12835B01u, 0x243185BEu, 0x550C7DC3u, 0x72BE5D74u, 0x80DEB1FEu, 0x9BDC06A7u, 0xC19BF174u,
    0xE49B69C1u, 0xEFBE4786u, 0x0FC19DC6u, 0x240CA1CCu, 0x2DE92C6Fu, 0x4A7484AAu, 0x5CB0A9DCu, 0x76F988DAu,
    0x983E5152u, 0xA831C66Du, 0xB00327C8u, 0xBF597FC7u, 0xC6E00BF3u, 0xD5A79147u, 0x06CA6351u, 0x14292967u,
    0x27B70A85u, 0x2E1B2138u, 0x4D2C6DFCu, 0x53380D13u, 0x650A7354u, 0x766A0ABBu, 0x81C2C92Eu, 0x92722C85u,
    0xA2BFE8A1u, 0xA81A664Bu, 0xC24B8B70u, 0xC76C51A3u, 0xD192E819u, 0xD6990624u, 0xF40E3585u, 0x106AA070u,
    0x19A4C116u, 0x1E376C08u, 0x2748774Cu, 0x34B0BCB5u, 0x391C0CB3u, 0x4ED8AA4Au, 0x5B9CCA4Fu, 0x682E6FF3u,
    0x748F82EEu, 0x78A5636Fu, 0x84C87814u, 0x8CC70208u, 0x90BEFFFAu, 0xA4506CEBu, 0xBEF9A3F7u, 0xC67178F2u};

/* Sec. 5.3.3: the first 32 bits of the fractional parts of the square roots of the first 8 primes. */
static const uint32_t H0[8] = {0x6A09E667u, 0xBB67AE85u, 0x3C6EF372u, 0xA54FF53Au,
                               0x510E527Fu, 0x9B05688Cu, 0x1F83D9ABu, 0x5BE0CD19u};

static uint32_t rotr(uint32_t x, unsigned n) { return (x >> n) | (x << (32u - n)); }

/* Sec. 4.1.2 */
#define CH(x, y, z) (((x) & (y)) ^ (~(x) & (z)))
#define MAJ(x, y, z) (((x) & (y)) ^ ((x) & (z)) ^ ((y) & (z)))
#define BSIG0(x) (rotr((x), 2) ^ rotr((x), 13) ^ rotr((x), 22))
#define BSIG1(x) (rotr((x), 6) ^ rotr((x), 11) ^ rotr((x), 25))
#define SSIG0(x) (rotr((x), 7) ^ rotr((x), 18) ^ ((x) >> 3))
#define SSIG1(x) (rotr((x), 17) ^ rotr((x), 19) ^ ((x) >> 10))

/* Sec. 6.2.2: one 64-byte block into the chaining value. */
static void compress(uint32_t h[8], const unsigned char *block)
{
    uint32_t w[64], a, b, c, d, e, f, g, hh, t1, t2;
    int t;
    for (t = 0; t < 16; t++)
        w[t] = ((uint32_t)block[4 * t] << 24) | ((uint32_t)block[4 * t + 1] << 16) |
               ((uint32_t)block[4 * t + 2] << 8) | (uint32_t)block[4 * t + 3];
    for (t = 16; t < 64; t++)
        w[t] = SSIG1(w[t - 2]) + w[t - 7] + SSIG0(w[t - 15]) + w[t - 16];
    a = h[0];
    b = h[1];
    c = h[2];
    d = h[3];
    e = h[4];
    f = h[5];
    g = h[6];
    hh = h[7];
    for (t = 0; t < 64; t++) {
        t1 = hh + BSIG1(e) + CH(e, f, g) + K256[t] + w[t];
        t2 = BSIG0(a) + MAJ(a, b, c);
        hh = g;
        g = f;
        f = e;
        e = d + t1;
        d = c;
        c = b;
        b = a;
        a = t1 + t2;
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

void slosh_sha256_init(slosh_sha256_ctx *s)
{
    memcpy(s->h, H0, sizeof H0);
    s->n = 0;
    s->fill = 0;
}

void slosh_sha256_update(slosh_sha256_ctx *s, const unsigned char *data, size_t n)
{
    if (n == 0)
        return;
    s->n += (uint64_t)n;
    if (s->fill > 0) {
        size_t take = SLOSH_SHA256_BLOCK - s->fill;
        if (take > n)
            take = n;
        memcpy(s->buf + s->fill, data, take);
        s->fill += take;
        data += take;
        n -= take;
        if (s->fill < SLOSH_SHA256_BLOCK)
            return;
        compress(s->h, s->buf);
        s->fill = 0;
    }
    while (n >= SLOSH_SHA256_BLOCK) {
        compress(s->h, data);
        data += SLOSH_SHA256_BLOCK;
        n -= SLOSH_SHA256_BLOCK;
    }
    if (n > 0) {
        memcpy(s->buf, data, n);
        s->fill = n;
    }
}

/* Sec. 5.1.1: a 1 bit, zeros up to 56 bytes mod 64, the message length in bits (64-bit big-endian). */
void slosh_sha256_final(slosh_sha256_ctx *s, unsigned char out[SLOSH_SHA256_BYTES])
{
    uint64_t bits = s->n * 8u;
    int i;
    s->buf[s->fill++] = 0x80u;
    if (s->fill > 56) {
        memset(s->buf + s->fill, 0, SLOSH_SHA256_BLOCK - s->fill);
        compress(s->h, s->buf);
        s->fill = 0;
    }
    memset(s->buf + s->fill, 0, 56 - s->fill);
    for (i = 0; i < 8; i++)
        s->buf[56 + i] = (unsigned char)((bits >> (56 - 8 * i)) & 0xFFu);
    compress(s->h, s->buf);
    s->fill = 0;
    for (i = 0; i < 8; i++) {
        out[4 * i] = (unsigned char)(s->h[i] >> 24);
        out[4 * i + 1] = (unsigned char)((s->h[i] >> 16) & 0xFFu);
        out[4 * i + 2] = (unsigned char)((s->h[i] >> 8) & 0xFFu);
        out[4 * i + 3] = (unsigned char)(s->h[i] & 0xFFu);
    }
}

void slosh_sha256(const unsigned char *data, size_t n, unsigned char out[SLOSH_SHA256_BYTES])
{
    slosh_sha256_ctx s;
    slosh_sha256_init(&s);
    slosh_sha256_update(&s, data, n);
    slosh_sha256_final(&s, out);
}

/* RFC 2104: K0 is the key, hashed first if longer than a block, zero-padded to a block;
 * HMAC = H((K0 ^ opad) || H((K0 ^ ipad) || msg)), ipad = 0x36..., opad = 0x5c.... */
void slosh_hmac_init(slosh_hmac_key *k, const unsigned char *key, size_t n)
{
    unsigned char k0[SLOSH_SHA256_BLOCK], pad[SLOSH_SHA256_BLOCK];
    int i;
    memset(k0, 0, sizeof k0);
    if (n > SLOSH_SHA256_BLOCK)
        slosh_sha256(key, n, k0);
    else if (n > 0)
        memcpy(k0, key, n);
    for (i = 0; i < SLOSH_SHA256_BLOCK; i++)
        pad[i] = (unsigned char)(k0[i] ^ 0x36u);
    slosh_sha256_init(&k->inner);
    slosh_sha256_update(&k->inner, pad, sizeof pad);
    for (i = 0; i < SLOSH_SHA256_BLOCK; i++)
        pad[i] = (unsigned char)(k0[i] ^ 0x5Cu);
    slosh_sha256_init(&k->outer);
    slosh_sha256_update(&k->outer, pad, sizeof pad);
    memset(k0, 0, sizeof k0);
    memset(pad, 0, sizeof pad);
}

void slosh_hmac_tag(const slosh_hmac_key *k, const unsigned char *msg, size_t n,
                    unsigned char out[SLOSH_SHA256_BYTES])
{
    slosh_sha256_ctx s = k->inner;
    unsigned char inner[SLOSH_SHA256_BYTES];
    slosh_sha256_update(&s, msg, n);
    slosh_sha256_final(&s, inner);
    s = k->outer;
    slosh_sha256_update(&s, inner, sizeof inner);
    slosh_sha256_final(&s, out);
}

void slosh_hmac_sha256(const unsigned char *key, size_t key_n, const unsigned char *msg, size_t n,
                       unsigned char out[SLOSH_SHA256_BYTES])
{
    slosh_hmac_key k;
    slosh_hmac_init(&k, key, key_n);
    slosh_hmac_tag(&k, msg, n, out);
}

int slosh_hmac_equal(const unsigned char *a, const unsigned char *b, size_t n)
{
    unsigned char d = 0;
    size_t i;
    for (i = 0; i < n; i++)
        d = (unsigned char)(d | (a[i] ^ b[i]));
    return d == 0;
}
