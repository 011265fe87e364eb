/* slosh_hmac: SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), for the keyed HIL packets
 * (docs/hil.md).
 *
 * Plain C99, no allocation, no global state, no I/O: every state lives in a caller-owned
 * struct. Messages are byte strings (no bit-level lengths); the hash works on hosts of either
 * endianness. slosh_hmac_key holds the hash states after the padded key (K ^ ipad, K ^ opad),
 * so a tag costs the message's blocks plus two: the key is processed once, at init.
 */
#ifndef SLOSH_HMAC_H
#define SLOSH_HMAC_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SLOSH_SHA256_BYTES 32 /* digest */
#define SLOSH_SHA256_BLOCK 64 /* block */

typedef struct {
    uint32_t h[8];                        /* the chaining value H(i) */
    uint64_t n;                           /* bytes hashed so far */
    unsigned char buf[SLOSH_SHA256_BLOCK]; /* the partial block */
    size_t fill;                          /* bytes in buf */
} slosh_sha256_ctx;

void slosh_sha256_init(slosh_sha256_ctx *s);
void slosh_sha256_update(slosh_sha256_ctx *s, const unsigned char *data, size_t n);
/* Pads, writes the 32-byte digest and leaves *s finished (init it again to reuse it). */
void slosh_sha256_final(slosh_sha256_ctx *s, unsigned char out[SLOSH_SHA256_BYTES]);
/* SHA-256 of n bytes in one call. */
void slosh_sha256(const unsigned char *data, size_t n, unsigned char out[SLOSH_SHA256_BYTES]);

typedef struct {
    slosh_sha256_ctx inner; /* after K0 ^ ipad */
    slosh_sha256_ctx outer; /* after K0 ^ opad */
} slosh_hmac_key;

/* Prepare a key of any length (keys longer than a block are hashed first, RFC 2104). */
void slosh_hmac_init(slosh_hmac_key *k, const unsigned char *key, size_t n);
/* The 32-byte tag HMAC-SHA256(key, msg). *k is not modified. */
void slosh_hmac_tag(const slosh_hmac_key *k, const unsigned char *msg, size_t n,
                    unsigned char out[SLOSH_SHA256_BYTES]);
/* HMAC-SHA256 in one call. */
void slosh_hmac_sha256(const unsigned char *key, size_t key_n, const unsigned char *msg, size_t n,
                       unsigned char out[SLOSH_SHA256_BYTES]);
/* 1 when the n bytes of a and b are equal, else 0; the time does not depend on where they differ. */
int slosh_hmac_equal(const unsigned char *a, const unsigned char *b, size_t n);

#ifdef __cplusplus
}
#endif

#endif /* SLOSH_HMAC_H */
