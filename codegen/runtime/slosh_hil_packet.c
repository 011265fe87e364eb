/* slosh_hil_packet: encoder and decoder of the HIL packets (layout in slosh_hil_packet.h). */
#include "slosh_hil_packet.h"

#include <math.h>
#include <string.h>

/* CRC-32, reflected polynomial 0xEDB88320, four bits per step (a 16-entry table). */
uint32_t slosh_hil_crc32(const unsigned char *buf, size_t n)
{
    static const uint32_t table[16] = {
        0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
        0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu};
    uint32_t crc = 0xFFFFFFFFu;
    size_t i;
    for (i = 0; i < n; i++) {
        crc ^= buf[i];
        crc = (crc >> 4) ^ table[crc & 15u];
        crc = (crc >> 4) ^ table[crc & 15u];
    }
    return crc ^ 0xFFFFFFFFu;
}

static void put_u16(unsigned char *b, uint16_t v) { b[0] = (unsigned char)(v & 0xFFu); b[1] = (unsigned char)(v >> 8); }

static void put_u32(unsigned char *b, uint32_t v)
{
    int i;
    for (i = 0; i < 4; i++)
        b[i] = (unsigned char)((v >> (8 * i)) & 0xFFu);
}

static void put_u64(unsigned char *b, uint64_t v)
{
    int i;
    for (i = 0; i < 8; i++)
        b[i] = (unsigned char)((v >> (8 * i)) & 0xFFu);
}

static void put_f64(unsigned char *b, double x)
{
    uint64_t v;
    memcpy(&v, &x, sizeof v);
    put_u64(b, v);
}

static uint16_t get_u16(const unsigned char *b) { return (uint16_t)(b[0] | (b[1] << 8)); }

static uint32_t get_u32(const unsigned char *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

static uint64_t get_u64(const unsigned char *b)
{
    uint64_t v = 0;
    int i;
    for (i = 7; i >= 0; i--)
        v = (v << 8) | b[i];
    return v;
}

static double get_f64(const unsigned char *b)
{
    uint64_t v = get_u64(b);
    double x;
    memcpy(&x, &v, sizeof x);
    return x;
}

static void put_header(unsigned char *b, uint16_t type, uint16_t length, uint16_t flags, uint32_t seq)
{
    memcpy(b + SLOSH_HIL_HDR_MAGIC, "SLSH", SLOSH_HIL_HDR_MAGIC_LEN);
    put_u16(b + SLOSH_HIL_HDR_VERSION, SLOSH_HIL_VERSION);
    put_u16(b + SLOSH_HIL_HDR_TYPE, type);
    put_u16(b + SLOSH_HIL_HDR_LENGTH, length);
    put_u16(b + SLOSH_HIL_HDR_FLAGS, flags);
    put_u32(b + SLOSH_HIL_HDR_SEQ, seq);
}

static size_t put_vec(unsigned char *b, const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++)
        put_f64(b + 8 * i, x[i]);
    return (size_t)(8 * n);
}

static int get_vec(const unsigned char *b, double *x, int n)
{
    int i, ok = 1;
    for (i = 0; i < n; i++) {
        x[i] = get_f64(b + 8 * i);
        ok = ok && isfinite(x[i]);
    }
    return ok;
}

static int all_finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

static int within(const double *x, int n, int stride, double bound)
{
    int i;
    for (i = 0; i < n; i += stride)
        if (!(fabs(x[i]) <= bound))
            return 0;
    return 1;
}

size_t slosh_hil_state_bytes(int keyed) { return SLOSH_HIL_STATE_BYTES + (keyed ? SLOSH_HIL_TAG_BYTES : 0); }

size_t slosh_hil_command_bytes(int keyed) { return SLOSH_HIL_COMMAND_BYTES + (keyed ? SLOSH_HIL_TAG_BYTES : 0); }

/* base bytes written (the CRC's last one at base - 1): seal with the CRC, and the tag if keyed */
static size_t seal(unsigned char *buf, size_t base, const slosh_hmac_key *key)
{
    put_u32(buf + base - SLOSH_HIL_CRC_BYTES, slosh_hil_crc32(buf, base - SLOSH_HIL_CRC_BYTES));
    if (!key)
        return base;
    slosh_hmac_tag(key, buf, base, buf + base);
    return base + SLOSH_HIL_TAG_BYTES;
}

/* header flags: the type's flags, and KEYED exactly when there is a key */
static uint16_t header_flags(uint16_t flags, const slosh_hmac_key *key)
{
    return (uint16_t)((flags & ~(uint16_t)SLOSH_HIL_KEYED) | (key ? SLOSH_HIL_KEYED : 0u));
}

static int check_header(const unsigned char *buf, size_t n, uint16_t type, size_t base, const slosh_hmac_key *key)
{
    size_t length;
    int keyed;
    if (n < SLOSH_HIL_HEADER_BYTES + SLOSH_HIL_CRC_BYTES)
        return SLOSH_HIL_E_LENGTH;
    if (memcmp(buf + SLOSH_HIL_HDR_MAGIC, "SLSH", SLOSH_HIL_HDR_MAGIC_LEN) != 0)
        return SLOSH_HIL_E_MAGIC;
    if (get_u16(buf + SLOSH_HIL_HDR_VERSION) != SLOSH_HIL_VERSION)
        return SLOSH_HIL_E_VERSION;
    if (get_u16(buf + SLOSH_HIL_HDR_TYPE) != type)
        return SLOSH_HIL_E_TYPE;
    keyed = (get_u16(buf + SLOSH_HIL_HDR_FLAGS) & SLOSH_HIL_KEYED) != 0;
    if (keyed != (key != NULL))
        return SLOSH_HIL_E_KEYING;
    length = base + (keyed ? SLOSH_HIL_TAG_BYTES : 0);
    if (n != length || get_u16(buf + SLOSH_HIL_HDR_LENGTH) != length)
        return SLOSH_HIL_E_LENGTH;
    if (slosh_hil_crc32(buf, base - SLOSH_HIL_CRC_BYTES) != get_u32(buf + base - SLOSH_HIL_CRC_BYTES))
        return SLOSH_HIL_E_CHECKSUM;
    if (keyed) {
        unsigned char tag[SLOSH_HIL_TAG_BYTES];
        slosh_hmac_tag(key, buf, base, tag);
        if (!slosh_hmac_equal(tag, buf + base, SLOSH_HIL_TAG_BYTES))
            return SLOSH_HIL_E_AUTH;
    }
    return SLOSH_HIL_OK;
}

int slosh_hil_command_finite(const slosh_hil_command *c)
{
    return all_finite(c->q_ref, SLOSH_HIL_COMMAND_Q_REF_LEN) && all_finite(c->qd_ref, SLOSH_HIL_COMMAND_QD_REF_LEN) &&
           all_finite(c->u, SLOSH_HIL_COMMAND_U_LEN);
}

int slosh_hil_state_in_range(const slosh_hil_state *s)
{
    return s->t_ns <= SLOSH_HIL_T_NS_MAX && within(s->q, SLOSH_HIL_STATE_Q_LEN, 1, SLOSH_HIL_Q_MAX) &&
           within(s->qd, SLOSH_HIL_STATE_QD_LEN, 1, SLOSH_HIL_QD_MAX) &&
           within(s->liquid, SLOSH_HIL_STATE_LIQUID_LEN, 2, SLOSH_HIL_ANGLE_MAX) &&
           within(s->liquid + 1, SLOSH_HIL_STATE_LIQUID_LEN - 1, 2, SLOSH_HIL_RATE_MAX) &&
           (s->flags != SLOSH_HIL_LIQUID_FRAME || /* a frame: its age and its presence */
            (s->liquid[1] >= 0.0 && s->liquid[1] <= SLOSH_HIL_FRAME_AGE_MAX &&
             (s->liquid[3] == 0.0 || s->liquid[3] == 1.0)));
}

const char *slosh_hil_reason(int code)
{
    static const char *const names[SLOSH_HIL_NREASONS] = {"ok",    "length", "magic", "version", "type",
                                                          "checksum", "value", "range", "keying",  "auth"};
    return code >= 0 && code < SLOSH_HIL_NREASONS ? names[code] : "?";
}

size_t slosh_hil_encode_state_keyed(const slosh_hil_state *s, const slosh_hmac_key *key, unsigned char *buf)
{
    put_header(buf, SLOSH_HIL_STATE, (uint16_t)slosh_hil_state_bytes(key != NULL), header_flags(s->flags, key),
               s->seq);
    put_u64(buf + SLOSH_HIL_STATE_T_NS, s->t_ns);
    put_vec(buf + SLOSH_HIL_STATE_Q, s->q, SLOSH_HIL_STATE_Q_LEN);
    put_vec(buf + SLOSH_HIL_STATE_QD, s->qd, SLOSH_HIL_STATE_QD_LEN);
    put_vec(buf + SLOSH_HIL_STATE_LIQUID, s->liquid, SLOSH_HIL_STATE_LIQUID_LEN);
    return seal(buf, SLOSH_HIL_STATE_BYTES, key);
}

size_t slosh_hil_encode_command_keyed(const slosh_hil_command *c, const slosh_hmac_key *key, unsigned char *buf)
{
    if (!slosh_hil_command_finite(c))
        return 0;
    put_header(buf, SLOSH_HIL_COMMAND, (uint16_t)slosh_hil_command_bytes(key != NULL), header_flags(c->flags, key),
               c->seq);
    put_u64(buf + SLOSH_HIL_COMMAND_T_NS, c->t_ns);
    put_vec(buf + SLOSH_HIL_COMMAND_Q_REF, c->q_ref, SLOSH_HIL_COMMAND_Q_REF_LEN);
    put_vec(buf + SLOSH_HIL_COMMAND_QD_REF, c->qd_ref, SLOSH_HIL_COMMAND_QD_REF_LEN);
    put_vec(buf + SLOSH_HIL_COMMAND_U, c->u, SLOSH_HIL_COMMAND_U_LEN);
    put_u32(buf + SLOSH_HIL_COMMAND_STATUS, (uint32_t)c->status);
    put_u32(buf + SLOSH_HIL_COMMAND_INFO, c->info);
    put_u64(buf + SLOSH_HIL_COMMAND_COMPUTE_NS, c->compute_ns);
    return seal(buf, SLOSH_HIL_COMMAND_BYTES, key);
}

size_t slosh_hil_encode_state(const slosh_hil_state *s, unsigned char *buf)
{
    return slosh_hil_encode_state_keyed(s, NULL, buf);
}

size_t slosh_hil_encode_command(const slosh_hil_command *c, unsigned char *buf)
{
    return slosh_hil_encode_command_keyed(c, NULL, buf);
}

int slosh_hil_decode_state_keyed(const unsigned char *buf, size_t n, const slosh_hmac_key *key, slosh_hil_state *out)
{
    int ok, e = check_header(buf, n, SLOSH_HIL_STATE, SLOSH_HIL_STATE_BYTES, key);
    if (e != SLOSH_HIL_OK)
        return e;
    out->flags = (uint16_t)(get_u16(buf + SLOSH_HIL_HDR_FLAGS) & ~(uint16_t)SLOSH_HIL_KEYED);
    out->seq = get_u32(buf + SLOSH_HIL_HDR_SEQ);
    out->t_ns = get_u64(buf + SLOSH_HIL_STATE_T_NS);
    ok = get_vec(buf + SLOSH_HIL_STATE_Q, out->q, SLOSH_HIL_STATE_Q_LEN);
    ok = get_vec(buf + SLOSH_HIL_STATE_QD, out->qd, SLOSH_HIL_STATE_QD_LEN) && ok;
    ok = get_vec(buf + SLOSH_HIL_STATE_LIQUID, out->liquid, SLOSH_HIL_STATE_LIQUID_LEN) && ok;
    if (!ok || (out->flags != SLOSH_HIL_LIQUID_STATE && out->flags != SLOSH_HIL_LIQUID_ANGLE &&
                out->flags != SLOSH_HIL_LIQUID_FRAME))
        return SLOSH_HIL_E_VALUE;
    if (!slosh_hil_state_in_range(out))
        return SLOSH_HIL_E_RANGE;
    return SLOSH_HIL_OK;
}

int slosh_hil_decode_command_keyed(const unsigned char *buf, size_t n, const slosh_hmac_key *key,
                                   slosh_hil_command *out)
{
    int ok, e = check_header(buf, n, SLOSH_HIL_COMMAND, SLOSH_HIL_COMMAND_BYTES, key);
    if (e != SLOSH_HIL_OK)
        return e;
    out->flags = (uint16_t)(get_u16(buf + SLOSH_HIL_HDR_FLAGS) & ~(uint16_t)SLOSH_HIL_KEYED);
    out->seq = get_u32(buf + SLOSH_HIL_HDR_SEQ);
    out->t_ns = get_u64(buf + SLOSH_HIL_COMMAND_T_NS);
    ok = get_vec(buf + SLOSH_HIL_COMMAND_Q_REF, out->q_ref, SLOSH_HIL_COMMAND_Q_REF_LEN);
    ok = get_vec(buf + SLOSH_HIL_COMMAND_QD_REF, out->qd_ref, SLOSH_HIL_COMMAND_QD_REF_LEN) && ok;
    ok = get_vec(buf + SLOSH_HIL_COMMAND_U, out->u, SLOSH_HIL_COMMAND_U_LEN) && ok;
    out->status = (int32_t)get_u32(buf + SLOSH_HIL_COMMAND_STATUS);
    out->info = get_u32(buf + SLOSH_HIL_COMMAND_INFO);
    out->compute_ns = get_u64(buf + SLOSH_HIL_COMMAND_COMPUTE_NS);
    if (!ok || (out->flags & ~(uint16_t)(SLOSH_HIL_EXTRAPOLATED | SLOSH_HIL_STOPPING)) != 0)
        return SLOSH_HIL_E_VALUE;
    return SLOSH_HIL_OK;
}

int slosh_hil_decode_state(const unsigned char *buf, size_t n, slosh_hil_state *out)
{
    return slosh_hil_decode_state_keyed(buf, n, NULL, out);
}

int slosh_hil_decode_command(const unsigned char *buf, size_t n, slosh_hil_command *out)
{
    return slosh_hil_decode_command_keyed(buf, n, NULL, out);
}
