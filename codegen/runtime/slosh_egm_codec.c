/* ABB EGM datagrams <-> the target's state and command (slosh_egm_codec.h). */
#include "slosh_egm_codec.h"

#include <math.h>
#include <string.h>

#include <pb_decode.h>
#include <pb_encode.h>

#include "egm.pb.h"

#define DEG (180.0 / 3.14159265358979323846)

const char *slosh_egm_reason(int code)
{
    static const char *names[SLOSH_EGM_NREASONS] = {"ok", "length", "protobuf", "header", "joints", "value", "range"};
    return (code >= 0 && code < SLOSH_EGM_NREASONS) ? names[code] : "unknown";
}

int slosh_egm_decode_robot(const unsigned char *buf, size_t n, slosh_hil_state *out)
{
    abb_egm_EgmRobot m;
    pb_istream_t s;
    int i;
    if (!buf || !out || n == 0 || n > SLOSH_EGM_MAX_BYTES)
        return SLOSH_EGM_E_LENGTH;
    memset(&m, 0, sizeof m);
    s = pb_istream_from_buffer(buf, n);
    if (!pb_decode(&s, abb_egm_EgmRobot_fields, &m))
        return SLOSH_EGM_E_PROTOBUF;
    if (!m.has_header || !m.header.has_seqno ||
        (m.header.has_mtype && m.header.mtype != abb_egm_EgmHeader_MessageType_MSGTYPE_DATA &&
         m.header.mtype != abb_egm_EgmHeader_MessageType_MSGTYPE_UNDEFINED))
        return SLOSH_EGM_E_HEADER;
    if (!m.has_feedBack || !m.feedBack.has_joints || m.feedBack.joints.joints_count != SLOSH_HIL_STATE_Q_LEN)
        return SLOSH_EGM_E_JOINTS;
    for (i = 0; i < SLOSH_HIL_STATE_Q_LEN; i++) {
        double v = m.feedBack.joints.joints[i];
        if (!isfinite(v))
            return SLOSH_EGM_E_VALUE;
        if (fabs(v / DEG) > SLOSH_HIL_Q_MAX)
            return SLOSH_EGM_E_RANGE;
    }
    memset(out, 0, sizeof *out);
    out->seq = m.header.seqno;
    out->t_ns = m.header.has_tm ? (uint64_t)m.header.tm * UINT64_C(1000000) : 0;
    out->flags = SLOSH_HIL_LIQUID_NONE;
    for (i = 0; i < SLOSH_HIL_STATE_Q_LEN; i++) {
        out->q[i] = m.feedBack.joints.joints[i] / DEG;
        out->qd[i] = NAN;
    }
    return SLOSH_EGM_OK;
}

size_t slosh_egm_encode_sensor(const slosh_hil_command *c, uint32_t tm_ms, unsigned char *buf, size_t cap)
{
    abb_egm_EgmSensor m;
    pb_ostream_t s;
    int i;
    if (!c || !buf || !slosh_hil_command_finite(c))
        return 0;
    memset(&m, 0, sizeof m);
    m.has_header = true;
    m.header.has_seqno = true;
    m.header.seqno = c->seq;
    m.header.has_tm = true;
    m.header.tm = tm_ms;
    m.header.has_mtype = true;
    m.header.mtype = abb_egm_EgmHeader_MessageType_MSGTYPE_CORRECTION;
    m.has_planned = true;
    m.planned.has_joints = true;
    m.planned.joints.joints_count = SLOSH_HIL_COMMAND_Q_REF_LEN;
    m.has_speedRef = true;
    m.speedRef.has_joints = true;
    m.speedRef.joints.joints_count = SLOSH_HIL_COMMAND_QD_REF_LEN;
    for (i = 0; i < SLOSH_HIL_COMMAND_Q_REF_LEN; i++) {
        m.planned.joints.joints[i] = c->q_ref[i] * DEG;
        m.speedRef.joints.joints[i] = c->qd_ref[i] * DEG;
    }
    s = pb_ostream_from_buffer(buf, cap);
    if (!pb_encode(&s, abb_egm_EgmSensor_fields, &m))
        return 0;
    return s.bytes_written;
}
