/* slosh_hil_packet: the UDP packets between the HIL plant and slosh-hil-target (docs/hil.md).
 *
 * Every packet: a 16-byte header, a payload, and a CRC-32 trailer, all little-endian:
 *   offset 0  magic    4 bytes "SLSH"
 *          4  version  uint16 (SLOSH_HIL_VERSION)
 *          6  type     uint16 (SLOSH_HIL_STATE or SLOSH_HIL_COMMAND)
 *          8  length   uint16, bytes of the whole packet including the trailer
 *         10  flags    uint16 (per type, below)
 *         12  seq      uint32, the plant's cycle number k
 *   payload, then crc32 uint32: CRC-32 (IEEE 802.3, zlib's crc32) of every byte before it.
 * Doubles are IEEE 754 binary64, little-endian. The codec reads and writes bytes explicitly,
 * so it works on hosts of either endianness. No allocation, no global state.
 */
#ifndef SLOSH_HIL_PACKET_H
#define SLOSH_HIL_PACKET_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SLOSH_HIL_VERSION 1
#define SLOSH_HIL_STATE 1
#define SLOSH_HIL_COMMAND 2
#define SLOSH_HIL_HEADER_BYTES 16
#define SLOSH_HIL_STATE_BYTES 156   /* header + t_ns + q, qd (6 each) + liquid (4) + crc */
#define SLOSH_HIL_COMMAND_BYTES 188 /* header + t_ns + q_ref, qd_ref, u (6 each) + status, info, compute_ns + crc */
#define SLOSH_HIL_MAX_BYTES 512     /* receive buffer: longer datagrams are malformed */

/* state flags: what the liquid field holds */
#define SLOSH_HIL_LIQUID_STATE 0x1u /* pendulum deviation [dtheta, dtheta_dot, dphi, dphi_dot] */
#define SLOSH_HIL_LIQUID_ANGLE 0x2u /* measured angles [dtheta, -, dphi, -]: the target differentiates */

/* command flags */
#define SLOSH_HIL_EXTRAPOLATED 0x1u /* computed from the target's prediction: no state arrived in time */
#define SLOSH_HIL_STOPPING 0x2u     /* no state for too long: the spill-safe stop (docs/hil.md) */

/* decode results */
#define SLOSH_HIL_OK 0
#define SLOSH_HIL_E_LENGTH 1   /* datagram length is not the type's length */
#define SLOSH_HIL_E_MAGIC 2
#define SLOSH_HIL_E_VERSION 3
#define SLOSH_HIL_E_TYPE 4
#define SLOSH_HIL_E_CHECKSUM 5
#define SLOSH_HIL_E_VALUE 6    /* non-finite number or unknown flags */

typedef struct {
    uint32_t seq;
    uint16_t flags;
    uint64_t t_ns;     /* plant time of the state [ns] */
    double q[6];       /* joint positions [rad] */
    double qd[6];      /* joint velocities [rad/s] */
    double liquid[4];  /* per flags */
} slosh_hil_state;

typedef struct {
    uint32_t seq;      /* the cycle this command is for */
    uint16_t flags;
    uint64_t t_ns;     /* t_ns of the state it answers (of the last state when extrapolated) */
    double q_ref[6];   /* joint position at the next sample [rad] (eq. 4.2) */
    double qd_ref[6];  /* joint velocity at the next sample [rad/s] */
    double u[6];       /* joint acceleration over the cycle [rad/s^2] */
    int32_t status;    /* slosh_ctrl status of the step */
    uint32_t info;     /* solution path (bits 0-7) and interior-point iterations (bits 8-15) */
    uint64_t compute_ns; /* target time from receipt to reply [ns] */
} slosh_hil_command;

uint32_t slosh_hil_crc32(const unsigned char *buf, size_t n);

/* Encode into buf (at least SLOSH_HIL_*_BYTES); returns the number of bytes written. */
size_t slosh_hil_encode_state(const slosh_hil_state *s, unsigned char *buf);
size_t slosh_hil_encode_command(const slosh_hil_command *c, unsigned char *buf);

/* Decode a datagram of n bytes; SLOSH_HIL_OK or an SLOSH_HIL_E_* code (then *out is unspecified). */
int slosh_hil_decode_state(const unsigned char *buf, size_t n, slosh_hil_state *out);
int slosh_hil_decode_command(const unsigned char *buf, size_t n, slosh_hil_command *out);

#ifdef __cplusplus
}
#endif

#endif /* SLOSH_HIL_PACKET_H */
