/* slosh_loop: the closed-loop simulation of one motion in C99 (see slosh_loop.h). */
#define _POSIX_C_SOURCE 199309L
#include "slosh_loop.h"

#include <math.h>
#include <string.h>
#include <time.h>

#define NQ SLOSH_CTRL_NQ
#define PI 3.14159265358979323846

static double now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int all_finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

/* task_state(q, qd) -> x (6), v (6) (the generated Function; the HIL target flushes tiny inputs, the
 * Python does not: the loop takes the state as it is, as the Python simulator does). */
static int task_state(slosh_loop_mem *m, const double q[NQ], const double qd[NQ], double x[6], double v[6])
{
    m->arg[0] = q;
    m->arg[1] = qd;
    m->res[0] = x;
    m->res[1] = v;
    return SLOSH_HIL_TASK_FN(m->arg, m->res, m->iw, m->w, 0);
}

/* plant_step(p, q, qd, u, prm, Ts) -> (p_next, xdd): the liquid after one step along the joint motion
 * and the container acceleration at its start; 0 when the Function succeeded. */
static int plant_call(slosh_loop_mem *m, const double p[4], const double q[NQ], const double qd[NQ],
                      const double u[NQ], const double prm[SLOSH_CTRL_NPRM], double Ts, double p_next[4], double xdd[6])
{
    m->arg[0] = p;
    m->arg[1] = q;
    m->arg[2] = qd;
    m->arg[3] = u;
    m->arg[4] = prm;
    m->arg[5] = &Ts;
    m->res[0] = p_next;
    m->res[1] = xdd;
    return SLOSH_HIL_PLANT_FN(m->arg, m->res, m->iw, m->w, 0);
}

/* The liquid p (4) one step on along the joint motion (NaN where plant_step fails). */
static void liquid_step(slosh_loop_mem *m, double p[4], const double q[NQ], const double qd[NQ], const double u[NQ],
                        const double prm[SLOSH_CTRL_NPRM], double Ts)
{
    double p_next[4], xdd[6];
    if (plant_call(m, p, q, qd, u, prm, Ts, p_next, xdd) != 0) {
        p_next[0] = p_next[1] = p_next[2] = p_next[3] = (double)NAN;
    }
    memcpy(p, p_next, sizeof p_next);
}

static void put(double *rows, long k, int width, const double *v)
{
    if (rows)
        memcpy(rows + (size_t)k * (size_t)width, v, (size_t)width * sizeof(double));
}

static void put1(double *rows, long k, double v)
{
    if (rows)
        rows[k] = v;
}

/* The container acceleration (3) of the joint state (q, qd) under u: plant_step's xdd (the liquid's state
 * and parameters do not enter it). */
static void container_accel(slosh_loop_mem *m, const double q[NQ], const double qd[NQ], const double u[NQ],
                            const double prm[SLOSH_CTRL_NPRM], double Ts, double a[3])
{
    const double p[4] = {PI / 2, 0.0, 0.0, 0.0};
    double p_next[4], xdd[6];
    if (plant_call(m, p, q, qd, u, prm, Ts, p_next, xdd) != 0)
        xdd[0] = xdd[1] = xdd[2] = (double)NAN; /* unknown: the filter predicts without it */
    memcpy(a, xdd, 3 * sizeof(double));
}

/* The camera at its period cam_k sees the plant's pendulum state p: the frames taken now get their
 * angles, the frames due now go to the filter (CameraFrames.step and LiquidFeedback._fuse). */
static void camera_fuse(slosh_loop_mem *m, const slosh_loop_cfg *c, const double p[4])
{
    const long k = m->cam_k;
    while (m->cam_taken < c->n_frames && c->frame_k[m->cam_taken] <= k) {
        double *z = c->frame_z + 2 * m->cam_taken;
        const double *e = c->frame_noise + 2 * m->cam_taken;
        z[0] = (p[0] - PI / 2) + e[0];
        z[1] = p[2] + e[1];
        m->cam_taken++;
    }
    while (m->cam_delivered < m->cam_taken && c->frame_k[m->cam_delivered] + c->latency <= k) {
        (void)slosh_est_measure(&m->est, (double)c->frame_k[m->cam_delivered] * c->Ts,
                                c->frame_z + 2 * m->cam_delivered);
        m->cam_delivered++;
    }
}

/* The camera feedback's start: the filter set up, and the preroll (LiquidFeedback.observe_before): the
 * frames of the liquid's free motion that ends in p0, the robot at rest at q0 (integrated backwards with
 * the plant's parameters), each period predicted with no acceleration. */
static int camera_start(slosh_loop_mem *m, const slosh_loop_cfg *c)
{
    const double Ts = c->Ts;
    double zero[NQ], a0[3] = {0.0, 0.0, 0.0};
    double *st = c->preroll_p;
    long j;
    if ((c->n_frames > 0 && (!c->frame_k || !c->frame_noise || !c->frame_z)) || (c->preroll > 0 && !st) ||
        c->n_frames < 0 || c->preroll < 0 || c->latency < 0 || slosh_est_init(&m->est, c->est_setup, SLOSH_EST_NSETUP) != 0)
        return SLOSH_LOOP_BAD_INPUT;
    m->cam_k = m->cam_taken = m->cam_delivered = 0;
    memset(zero, 0, sizeof zero);
    for (j = 0; j < c->preroll; j++) { /* st[j]: the state j + 1 periods before the start */
        memcpy(st + 4 * j, j ? st + 4 * (j - 1) : c->p0, 4 * sizeof(double));
        liquid_step(m, st + 4 * j, c->q0, zero, zero, c->plant_prm, -Ts);
    }
    for (j = c->preroll - 1; j >= 0; j--) { /* from -preroll Ts to -Ts */
        camera_fuse(m, c, st + 4 * j);
        slosh_est_predict(&m->est, a0, NULL);
        m->cam_k++;
    }
    return SLOSH_LOOP_OK;
}

/* Camera feedback, each cycle before the step: the limit backed off by kappa deviations of the estimated
 * amplitude (LiquidFeedback.margin, ReactiveController.back_off), the step's natural frequency moved
 * towards the estimate (LiquidFeedback.wn_for_control, ReactiveController.adapt_wn); returns the margin. */
static double camera_tune(slosh_loop_mem *m, const slosh_loop_cfg *c)
{
    const double margin = c->kappa * slosh_est_amplitude_std(&m->est);
    const double lim0 = c->cfg[SLOSH_CTRL_CFG_ALPHA_LIM], w0 = c->prm[SLOSH_CTRL_PRM_WN];
    double lim = lim0 - margin, w = w0;
    memcpy(m->ctrl.prm, c->prm, sizeof m->ctrl.prm);
    if (c->adapt_wn && m->est.nx == 5) {
        double x[SLOSH_EST_NX], P[SLOSH_EST_NX * SLOSH_EST_NX], d, sw;
        slosh_est_state(&m->est, x, P);
        d = x[4] - w0;
        sw = sqrt(P[4 * SLOSH_EST_NX + 4] > 0.0 ? P[4 * SLOSH_EST_NX + 4] : 0.0);
        if (d != 0.0) {
            double f = 1.0 - pow(2.0 * sw, 2.0) / (d * d);
            w = w0 + d * (f > 0.0 ? f : 0.0);
        }
        if (!(w >= c->wn_range[0] * w0))
            w = c->wn_range[0] * w0;
        if (!(w <= c->wn_range[1] * w0))
            w = c->wn_range[1] * w0;
    }
    if (c->adapt_wn)
        m->ctrl.prm[SLOSH_CTRL_PRM_WN] = w;
    m->ctrl.cfg[SLOSH_CTRL_CFG_ALPHA_LIM] = margin > 0.0 ? (lim >= 0.0 || lim != lim ? lim : 0.0) : lim0;
    return margin;
}

static int setup(slosh_loop_mem *m, const slosh_loop_cfg *c)
{
    const double *cfg = c->cfg;
    const int fresh = c->ref_start == SLOSH_LOOP_REF_FRESH, brake = c->ref_start == SLOSH_LOOP_REF_BRAKE;
    const int retarget = c->ref_start == SLOSH_LOOP_REF_RETARGET, shaped = c->controller == SLOSH_LOOP_SHAPED;
    if (!(fresh || brake || retarget) || slosh_ctrl_init(&m->ctrl, cfg, c->prm) != SLOSH_CTRL_SOLVED)
        return SLOSH_LOOP_BAD_INPUT;
    if (c->controller == SLOSH_LOOP_MPC) {
        if (!fresh) { /* an event: the MPC goes on to the new goal (MPCController._set_target) */
            slosh_mpc_retarget(&m->mpc);
            return SLOSH_LOOP_OK;
        }
        return slosh_mpc_init(&m->mpc, c->mpc_cfg, c->mpc_model, c->Ts, cfg + SLOSH_CTRL_CFG_XD_MAX,
                              cfg + SLOSH_CTRL_CFG_XDD_MAX) == SLOSH_MPC_OK ? SLOSH_LOOP_OK : SLOSH_LOOP_BAD_INPUT;
    }
    if (c->controller != SLOSH_LOOP_REACTIVE && !shaped)
        return SLOSH_LOOP_BAD_INPUT;
    if (slosh_ref_init(&m->ref, brake ? SLOSH_LOOP_REACTIVE : c->controller, c->Ts, cfg + SLOSH_CTRL_CFG_XD_MAX,
                       brake ? c->brake_xdd : cfg + SLOSH_CTRL_CFG_XDD_MAX,
                       retarget && shaped ? c->ref_lim : cfg[SLOSH_CTRL_CFG_ALPHA_LIM],
                       retarget && shaped ? c->ref_wn : c->prm[SLOSH_CTRL_PRM_WN], c->prm[SLOSH_CTRL_PRM_XI],
                       c->prm[SLOSH_CTRL_PRM_G], c->target, c->shaping, c->phase) != SLOSH_REF_OK)
        return SLOSH_LOOP_BAD_INPUT;
    if (retarget && shaped) /* ShapedController.retarget: the moving start of the tail */
        slosh_ref_set_moving_start(&m->ref, 1);
    slosh_ref_keep_reactive(&m->ref, c->keep_reactive);
    return SLOSH_LOOP_OK;
}

int slosh_loop_run(slosh_loop_mem *m, const slosh_loop_cfg *c, const slosh_loop_log *log, slosh_loop_out *out)
{
    double q[NQ], qd[NQ], p[4], mp[4], x[6], v[6], x4[4], v4[4], seen[4], xref[4], xdref[4], u[NQ], a[4], dem[4];
    double settled = -1.0, t_step, t_ref, back_off = 0.0;
    const double Ts = c ? c->Ts : 0.0;
    long k, n;
    int i, st;
    slosh_ctrl_info info;
    const int camera = c && c->feedback == SLOSH_LOOP_FEEDBACK_CAMERA;
    if (!m || !c || !log || !out || !(Ts > 0.0) || !isfinite(Ts) || c->k0 < 0 || c->n_max <= c->k0 ||
        !(c->feedback == SLOSH_LOOP_FEEDBACK_PLANT || c->feedback == SLOSH_LOOP_FEEDBACK_MODEL || camera))
        return SLOSH_LOOP_BAD_INPUT;
    if (setup(m, c) != SLOSH_LOOP_OK)
        return SLOSH_LOOP_BAD_INPUT;
    if (camera && c->camera_start && camera_start(m, c) != SLOSH_LOOP_OK)
        return SLOSH_LOOP_BAD_INPUT;
    memcpy(q, c->q0, sizeof q);
    memcpy(qd, c->qd0, sizeof qd);
    memcpy(p, c->p0, sizeof p);
    memcpy(mp, c->model_p0, sizeof mp);
    n = c->n_max;
    out->stopped = 0;
    for (k = c->k0; k < c->n_max; k++) {
        const long row = k - c->k0;
        const double *pl = c->feedback == SLOSH_LOOP_FEEDBACK_MODEL ? mp : p;
        double err = 0.0;
        if (task_state(m, q, qd, x, v) != 0)
            for (i = 0; i < 6; i++)
                x[i] = v[i] = (double)NAN;
        if (camera) { /* the frames of this period into the filter; its estimate */
            double xe[SLOSH_EST_NX];
            camera_fuse(m, c, p);
            slosh_est_state(&m->est, xe, NULL);
            memcpy(seen, xe, sizeof seen);
        } else {
            seen[0] = pl[0] - PI / 2;
            seen[1] = pl[1];
            seen[2] = pl[2];
            seen[3] = pl[3];
        }
        if (camera) {
            const double margin = camera_tune(m, c);
            back_off = margin;
            if (k == 0 && c->controller == SLOSH_LOOP_SHAPED && c->ref_start != SLOSH_LOOP_REF_BRAKE) { /* plan_for_back_off: the reference shaped for
                                                                 * the lowered limit, the step's wn */
                const double l0 = c->cfg[SLOSH_CTRL_CFG_ALPHA_LIM];
                if (slosh_ref_init(&m->ref, c->controller, Ts, c->cfg + SLOSH_CTRL_CFG_XD_MAX,
                                   c->cfg + SLOSH_CTRL_CFG_XDD_MAX, margin > 0.0 && l0 - margin > 0.0 ? l0 - margin : l0,
                                   m->ctrl.prm[SLOSH_CTRL_PRM_WN], c->prm[SLOSH_CTRL_PRM_XI], c->prm[SLOSH_CTRL_PRM_G],
                                   c->target, c->shaping, c->phase) != SLOSH_REF_OK)
                    return SLOSH_LOOP_BAD_INPUT;
            }
        }
        /* the controller's step (ReactiveController.step with the generated C solver) */
        for (i = 0; i < 4; i++) {
            x4[i] = x[i];
            v4[i] = v[i];
        }
        x4[3] = c->target[3] + remainder(x4[3] - c->target[3], 2 * PI);
        t_step = now_us();
        t_ref = 0.0;
        if (all_finite(x4, 4) && all_finite(v4, 4)) {
            if (c->controller == SLOSH_LOOP_MPC)
                (void)slosh_mpc_update(&m->mpc, x4, v4, seen, m->ctrl.cfg[SLOSH_CTRL_CFG_ALPHA_LIM], c->target, xref,
                                       xdref);
            else
                (void)slosh_ref_update(&m->ref, x4, v4, xref, xdref);
            t_ref = now_us() - t_step;
        } else {
            memcpy(xref, c->target, sizeof xref);
            memset(xdref, 0, sizeof xdref);
        }
        st = slosh_ctrl_step(&m->ctrl, q, qd, seen, xref, xdref, u, a, &info);
        put1(log->solve_us, row, now_us() - t_step);
        put1(log->ref_us, row, t_ref);
        if (log->status)
            log->status[row] = st;
        /* the record (controller_cycle and run_loop) */
        put1(log->t, row, c->t0 + (double)k * Ts);
        put(log->q, row, NQ, q);
        put(log->qd, row, NQ, qd);
        put(log->qdd, row, NQ, u);
        put(log->x, row, 6, x);
        put(log->p, row, 4, p);
        put(log->xref, row, 4, xref);
        put(log->seen, row, 4, seen);
        for (i = 0; i < 4; i++)
            dem[i] = -m->ctrl.qp.g[i] / m->ctrl.qp.h[i];
        put(log->a_demand, row, 4, dem);
        if (all_finite(a, 4)) {
            const double *e = m->ctrl.qp.ell;
            put(log->a, row, 4, a);
            put1(log->spill, row, isfinite(e[4]) ? e[0] * ((a[0] - e[2]) * (a[0] - e[2])) +
                                                     e[1] * ((a[1] - e[3]) * (a[1] - e[3])) - e[4]
                                               : (double)NAN); /* QCQPData.spill_value's order */
        } else {
            double nan4[4] = {(double)NAN, (double)NAN, (double)NAN, (double)NAN};
            put(log->a, row, 4, nan4);
            put1(log->spill, row, (double)NAN);
        }
        if (c->feedback == SLOSH_LOOP_FEEDBACK_MODEL) /* LiquidFeedback.advance: the model's liquid */
            liquid_step(m, mp, q, qd, u, c->prm, Ts);
        if (camera) { /* LiquidFeedback.advance: the filter over the period, the acceleration from its start
                       * to its end */
            double q1[NQ], qd1[NQ], a0[3], a1[3];
            for (i = 0; i < NQ; i++) {
                q1[i] = q[i] + Ts * qd[i] + 0.5 * Ts * Ts * u[i];
                qd1[i] = qd[i] + Ts * u[i];
            }
            container_accel(m, q, qd, u, c->prm, Ts, a0);
            container_accel(m, q1, qd1, u, c->prm, Ts, a1);
            slosh_est_predict(&m->est, a0, a1);
            m->cam_k++;
        }
        /* the stop rule (StopRule.done at k Ts) */
        for (i = 0; i < 3; i++)
            err += (x[i] - c->target[i]) * (x[i] - c->target[i]);
        if (sqrt(err) <= SLOSH_LOOP_STOP_TOL) {
            double sp = 0.0;
            for (i = 0; i < 6; i++)
                sp += v[i] * v[i];
            if (sqrt(sp) <= SLOSH_LOOP_STOP_SPEED) {
                if (settled < 0.0)
                    settled = (double)k * Ts;
                if ((double)k * Ts - settled >= c->hold - 1e-9) {
                    n = k + 1;
                    out->stopped = 1;
                    break;
                }
            }
        } else {
            settled = -1.0;
        }
        /* the plant's step (Plant.step) */
        liquid_step(m, p, q, qd, u, c->plant_prm, Ts);
        for (i = 0; i < NQ; i++) {
            q[i] = q[i] + Ts * qd[i] + 0.5 * Ts * Ts * u[i];
            qd[i] = qd[i] + Ts * u[i];
        }
    }
    out->n = n;
    out->back_off = back_off;
    out->wn = m->ctrl.prm[SLOSH_CTRL_PRM_WN];
    out->mode = c->controller == SLOSH_LOOP_MPC ? SLOSH_LOOP_MPC : slosh_ref_mode(&m->ref);
    out->mpc_failures = c->controller == SLOSH_LOOP_MPC ? m->mpc.failures : 0;
    memcpy(out->q, q, sizeof q);
    memcpy(out->qd, qd, sizeof qd);
    memcpy(out->p, p, sizeof p);
    memcpy(out->model_p, mp, sizeof mp);
    return SLOSH_LOOP_OK;
}

unsigned long slosh_loop_mem_size(void) { return (unsigned long)sizeof(slosh_loop_mem); }

unsigned long slosh_loop_cfg_size(void) { return (unsigned long)sizeof(slosh_loop_cfg); }
