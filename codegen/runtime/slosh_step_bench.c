/* slosh_step_bench: time the whole controller step in a C loop, on the states of a recorded run.
 *
 * One step is what the controller does every cycle (slosh_toolkit.control.controller.ReactiveController.step
 * and ShapedController, the HIL target's control()): the task state (x, v) of the joint state
 * (the CasADi Function task_state, SLOSH_HIL_TASK_FN), oz0 unwrapped next to the target, the
 * reference (slosh_ref_update, reactive or shaped; or slosh_mpc_update, the MPC's; the target at
 * rest when the state is not finite), and the QCQP step (slosh_ctrl_step). Every record is one step, in order, from one
 * reference state at the start: the reference has memory (the mode, the nominal motion, the
 * shaper's buffer), so the sequence is replayed as a whole.
 *
 * usage: slosh_step_bench IN.bin OUT.bin REPEAT
 *
 * IN.bin, little-endian (codegen/step_bench.py write_step_input):
 *   "SLST" (4 bytes), uint32 version = 1, uint32 count, uint32 n_cfg = SLOSH_CTRL_NCFG (44),
 *   uint32 record doubles = REC (2 SLOSH_CTRL_NQ + SLOSH_CTRL_NP = 16);
 *   then the run's configuration, doubles: cfg (n_cfg: slosh_toolkit.control.qcqp.QCQPConfig.vector(), its Ts
 *   is the step period), prm (3: wn, xi, g), target (4: x, y, z, oz0), controller (1: 0 reactive,
 *   1 shaped, 2 mpc), phase (1: nonzero = phase synchronisation), shaping (4: ShapingConfig.vector());
 *   with controller 2 then the MPC's configuration (SLOSH_MPC_NCFG: MPCConfig.c_vector()) and model
 *   (SLOSH_MPC_NMODEL: AxisProblem.c_model());
 *   then count records of REC doubles: q (NQ), qd (NQ), dp (NP: dtheta, dtheta_dot, dphi, dphi_dot).
 * OUT.bin, little-endian: "SLSO" (4 bytes), uint32 version = 1, uint32 count, uint32 record
 *   doubles = OUT (SLOSH_CTRL_NQ + 5 = 11); then count records of OUT doubles: u (NQ), status (slosh_ctrl_step's), reference
 *   return code (SLOSH_REF_*, or SLOSH_MPC_*), reference mode after the step (-1, 0, 1; 2 for the
 *   MPC) + 10 * tail flag,
 *   ns_min, ns_mean: the step's wall time [ns] (CLOCK_MONOTONIC, around the whole step), the
 *   minimum and the mean over the REPEAT replays of the sequence.
 * The sequence is replayed REPEAT times, each from a reset reference; the outputs of every replay
 * must equal the first one's bit for bit (else exit 3: not deterministic). Exits 0 on success,
 * 2 on bad input or configuration, 3 on a replay that differs.
 * The benchmark allocates its buffers at start-up; the timed steps allocate nothing.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "slosh_ctrl.h"
#include "slosh_hil_target_gen.h" /* the task-state Function's name and work sizes */
#include "slosh_ref.h"
#include "slosh_mpc.h"

#define NQ SLOSH_CTRL_NQ
#define MPC 2 /* the controller code of the MPC */
#define REC (2 * SLOSH_CTRL_NQ + SLOSH_CTRL_NP)
#define OUT (SLOSH_CTRL_NQ + 5)
#define PI 3.14159265358979323846
#define SZ_ARG SLOSH_HIL_SZ_ARG
#define SZ_RES SLOSH_HIL_SZ_RES
#define SZ_IW SLOSH_HIL_SZ_IW
#define SZ_W SLOSH_HIL_SZ_W

typedef struct {
    const double *arg[SZ_ARG];
    double *res[SZ_RES];
    long long iw[SZ_IW];
    double w[SZ_W];
} task_work;

static long long now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + (long long)ts.tv_nsec;
}

/* As the HIL target: tiny magnitudes flushed (SLOSH_CTRL_FLUSH_BELOW) before the kinematics. */
static int task_state(task_work *t, const double q[NQ], const double qd[NQ], double x[6], double v[6])
{
    double qf[NQ], qdf[NQ];
    int i;
    for (i = 0; i < NQ; i++) {
        qf[i] = fabs(q[i]) < SLOSH_CTRL_FLUSH_BELOW ? copysign(0.0, q[i]) : q[i];
        qdf[i] = fabs(qd[i]) < SLOSH_CTRL_FLUSH_BELOW ? copysign(0.0, qd[i]) : qd[i];
    }
    t->arg[0] = qf;
    t->arg[1] = qdf;
    t->res[0] = x;
    t->res[1] = v;
    return SLOSH_HIL_TASK_FN(t->arg, t->res, t->iw, t->w, 0);
}

/* One controller step; returns the slosh_ctrl status, writes u and the reference code. */
static int step(task_work *t, slosh_ref *ref, slosh_mpc *mpc, slosh_ctrl_mem *ctrl, const double target[4],
                const double *rec, double u[NQ], int *ref_rc)
{
    double x[6], v[6], x4[4], xref[4], xdref[4];
    const double *q = rec, *qd = rec + NQ, *dp = rec + 2 * NQ;
    int i, finite = task_state(t, q, qd, x, v) == 0;
    for (i = 0; i < 6; i++)
        finite = finite && isfinite(x[i]) && isfinite(v[i]);
    for (i = 0; i < 4; i++)
        x4[i] = x[i];
    x4[3] = target[3] + remainder(x4[3] - target[3], 2 * PI);
    if (finite && mpc) {
        *ref_rc = slosh_mpc_update(mpc, x4, v, dp, ctrl->cfg[SLOSH_CTRL_CFG_ALPHA_LIM], target, xref, xdref);
    } else if (finite) {
        *ref_rc = slosh_ref_update(ref, x4, v, xref, xdref);
    } else { /* as the controllers: the target at rest, the reference not advanced */
        memcpy(xref, target, sizeof xref);
        memset(xdref, 0, sizeof xdref);
        *ref_rc = SLOSH_REF_BAD_INPUT;
    }
    return slosh_ctrl_step(ctrl, q, qd, dp, xref, xdref, u, NULL, NULL);
}

static int read_u32(FILE *f, uint32_t *x)
{
    unsigned char b[4];
    if (fread(b, 1, 4, f) != 4)
        return 0;
    *x = (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
    return 1;
}

static void put_u32(unsigned char *b, uint32_t x)
{
    b[0] = (unsigned char)(x & 0xFF);
    b[1] = (unsigned char)((x >> 8) & 0xFF);
    b[2] = (unsigned char)((x >> 16) & 0xFF);
    b[3] = (unsigned char)((x >> 24) & 0xFF);
}

/* little-endian doubles in place (a no-op on little-endian hosts) */
static void from_le(double *x, size_t n)
{
    const uint32_t one = 1;
    size_t i;
    if (*(const unsigned char *)&one == 1)
        return;
    for (i = 0; i < n; i++) {
        unsigned char *b = (unsigned char *)&x[i], c;
        int k;
        for (k = 0; k < 4; k++) {
            c = b[k];
            b[k] = b[7 - k];
            b[7 - k] = c;
        }
    }
}

int main(int argc, char **argv)
{
    static task_work tw;                 /* the CasADi work arrays */
    static slosh_ctrl_mem ctrl;
    static slosh_ref ref;
    static slosh_mpc mpc;                /* the MPC (controller 2): its DAQP workspace inside */
    double mpc_conf[SLOSH_MPC_NCFG + SLOSH_MPC_NMODEL];
    FILE *in, *out;
    char magic[4];
    uint32_t version, count, n_cfg, n_rec;
    double conf[SLOSH_CTRL_NCFG + 3 + 4 + 2 + 4];
    const double *cfg = conf, *prm = conf + SLOSH_CTRL_NCFG, *target = prm + 3, *shaping = target + 6;
    double *recs, *res, *first, *ns_min, *ns_sum;
    long long sa, sr, si, sw;
    long repeat, rep;
    uint32_t k;
    int controller, phase;
    unsigned char hdr[16];

    if (argc != 4) {
        fprintf(stderr, "usage: %s IN.bin OUT.bin REPEAT\n", argv[0]);
        return 2;
    }
    repeat = strtol(argv[3], NULL, 10);
    if (repeat < 1)
        repeat = 1;
    if (SLOSH_HIL_TASK_WORK(&sa, &sr, &si, &sw) != 0 || sa > SZ_ARG || sr > SZ_RES || si > SZ_IW || sw > SZ_W) {
        fprintf(stderr, "slosh_step_bench: task_state needs more work space than compiled in\n");
        return 2;
    }
    in = fopen(argv[1], "rb");
    if (!in || fread(magic, 1, 4, in) != 4 || memcmp(magic, "SLST", 4) != 0 || !read_u32(in, &version) ||
        !read_u32(in, &count) || !read_u32(in, &n_cfg) || !read_u32(in, &n_rec) || version != 1 ||
        n_cfg != SLOSH_CTRL_NCFG || n_rec != REC || count == 0) {
        fprintf(stderr, "%s: not a slosh step input file (version 1, %d cfg, %d doubles a record)\n", argv[1],
                SLOSH_CTRL_NCFG, REC);
        return 2;
    }
    recs = (double *)malloc(sizeof(double) * REC * (size_t)count);
    res = (double *)malloc(sizeof(double) * OUT * (size_t)count);
    first = (double *)malloc(sizeof(double) * (NQ + 2) * (size_t)count);
    ns_min = (double *)malloc(sizeof(double) * (size_t)count);
    ns_sum = (double *)malloc(sizeof(double) * (size_t)count);
    if (!recs || !res || !first || !ns_min || !ns_sum) {
        fprintf(stderr, "slosh_step_bench: out of memory\n");
        return 2;
    }
    if (fread(conf, sizeof conf, 1, in) != 1) {
        fprintf(stderr, "%s: truncated\n", argv[1]);
        return 2;
    }
    from_le(conf, sizeof conf / sizeof conf[0]);
    /* after the target: controller (0/1/2, anything else is refused), phase */
    controller = target[4] == 0.0 ? SLOSH_REF_REACTIVE : target[4] == 1.0 ? SLOSH_REF_SHAPED : target[4] == 2.0 ? MPC : -1;
    phase = target[5] != 0.0;
    if ((controller == MPC && fread(mpc_conf, sizeof mpc_conf, 1, in) != 1) ||
        fread(recs, sizeof(double) * REC, count, in) != count) {
        fprintf(stderr, "%s: truncated\n", argv[1]);
        return 2;
    }
    fclose(in);
    from_le(recs, (size_t)REC * count);
    if (controller == MPC) {
        from_le(mpc_conf, sizeof mpc_conf / sizeof mpc_conf[0]);
        if (slosh_mpc_init(&mpc, mpc_conf, mpc_conf + SLOSH_MPC_NCFG, cfg[SLOSH_CTRL_CFG_TS], cfg + SLOSH_CTRL_CFG_XD_MAX,
                           cfg + SLOSH_CTRL_CFG_XDD_MAX) != SLOSH_MPC_OK) {
            fprintf(stderr, "%s: the MPC's configuration is not valid (slosh_mpc_init refused it)\n", argv[1]);
            return 2;
        }
    }
    if (slosh_ctrl_init(&ctrl, cfg, prm) != SLOSH_CTRL_SOLVED ||
        slosh_ref_init(&ref, controller == MPC ? SLOSH_REF_REACTIVE : controller, cfg[SLOSH_CTRL_CFG_TS], cfg + SLOSH_CTRL_CFG_XD_MAX,
                       cfg + SLOSH_CTRL_CFG_XDD_MAX, cfg[SLOSH_CTRL_CFG_ALPHA_LIM], prm[SLOSH_CTRL_PRM_WN], prm[SLOSH_CTRL_PRM_XI],
                       prm[SLOSH_CTRL_PRM_G], target,
                       shaping, phase) != SLOSH_REF_OK) {
        fprintf(stderr, "%s: the configuration is not valid (slosh_ctrl_init or slosh_ref_init refused it)\n",
                argv[1]);
        return 2;
    }
    for (k = 0; k < count; k++) {
        ns_min[k] = HUGE_VAL;
        ns_sum[k] = 0.0;
    }
    for (rep = 0; rep < repeat; rep++) {
        slosh_ref_reset(&ref);
        slosh_mpc_reset(&mpc);
        for (k = 0; k < count; k++) {
            double u[NQ], row[NQ + 2];
            int ref_rc, status, i, mode;
            long long t0, t1;
            t0 = now_ns();
            status = step(&tw, &ref, controller == MPC ? &mpc : NULL, &ctrl, target, recs + (size_t)k * REC, u, &ref_rc);
            t1 = now_ns();
            if ((double)(t1 - t0) < ns_min[k])
                ns_min[k] = (double)(t1 - t0);
            ns_sum[k] += (double)(t1 - t0);
            for (i = 0; i < NQ; i++)
                row[i] = u[i];
            row[NQ] = status;
            mode = controller == MPC ? MPC : slosh_ref_mode(&ref);
            row[NQ + 1] = ref_rc + 16 * (mode + 1) + 256 * slosh_ref_tail(&ref); /* replay check */
            if (rep == 0) {
                double *o = res + (size_t)k * OUT;
                memcpy(first + (size_t)k * (NQ + 2), row, sizeof row);
                memcpy(o, u, sizeof u);
                o[NQ] = status;
                o[NQ + 1] = ref_rc;
                o[NQ + 2] = mode + 10 * slosh_ref_tail(&ref);
            } else if (memcmp(first + (size_t)k * (NQ + 2), row, sizeof row) != 0) {
                fprintf(stderr, "slosh_step_bench: replay %ld differs from the first at step %lu\n", rep,
                        (unsigned long)k);
                return 3;
            }
        }
    }
    for (k = 0; k < count; k++) {
        res[(size_t)k * OUT + NQ + 3] = ns_min[k];
        res[(size_t)k * OUT + NQ + 4] = ns_sum[k] / (double)repeat;
    }
    from_le(res, (size_t)OUT * count); /* to little-endian (the same swap) */
    memcpy(hdr, "SLSO", 4);
    put_u32(hdr + 4, 1);
    put_u32(hdr + 8, count);
    put_u32(hdr + 12, OUT);
    out = fopen(argv[2], "wb");
    if (!out || fwrite(hdr, 1, sizeof hdr, out) != sizeof hdr ||
        fwrite(res, sizeof(double) * OUT, count, out) != count) {
        fprintf(stderr, "%s: cannot write\n", argv[2]);
        return 2;
    }
    fclose(out);
    free(recs);
    free(res);
    free(first);
    free(ns_min);
    free(ns_sum);
    return 0;
}
