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

/* plant_step(p, q, qd, u, prm, Ts) -> p_next (the liquid after one step along the joint motion). */
static void liquid_step(slosh_loop_mem *m, double p[4], const double q[NQ], const double qd[NQ], const double u[NQ],
                        const double prm[SLOSH_CTRL_NPRM], double Ts)
{
    double p_next[4], xdd[6];
    m->arg[0] = p;
    m->arg[1] = q;
    m->arg[2] = qd;
    m->arg[3] = u;
    m->arg[4] = prm;
    m->arg[5] = &Ts;
    m->res[0] = p_next;
    m->res[1] = xdd;
    if (SLOSH_HIL_PLANT_FN(m->arg, m->res, m->iw, m->w, 0) != 0) {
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

static int setup(slosh_loop_mem *m, const slosh_loop_cfg *c)
{
    const double *cfg = c->cfg;
    if (slosh_ctrl_init(&m->ctrl, cfg, c->prm) != SLOSH_CTRL_SOLVED)
        return SLOSH_LOOP_BAD_INPUT;
    if (c->controller == SLOSH_LOOP_MPC)
        return slosh_mpc_init(&m->mpc, c->mpc_cfg, c->mpc_model, c->Ts, cfg + SLOSH_CTRL_CFG_XD_MAX,
                              cfg + SLOSH_CTRL_CFG_XDD_MAX) == SLOSH_MPC_OK ? SLOSH_LOOP_OK : SLOSH_LOOP_BAD_INPUT;
    if (c->controller != SLOSH_LOOP_REACTIVE && c->controller != SLOSH_LOOP_SHAPED)
        return SLOSH_LOOP_BAD_INPUT;
    if (slosh_ref_init(&m->ref, c->controller, c->Ts, cfg + SLOSH_CTRL_CFG_XD_MAX, cfg + SLOSH_CTRL_CFG_XDD_MAX,
                       cfg[SLOSH_CTRL_CFG_ALPHA_LIM], c->prm[SLOSH_CTRL_PRM_WN], c->prm[SLOSH_CTRL_PRM_XI],
                       c->prm[SLOSH_CTRL_PRM_G], c->target, c->shaping, c->phase) != SLOSH_REF_OK)
        return SLOSH_LOOP_BAD_INPUT;
    slosh_ref_keep_reactive(&m->ref, c->keep_reactive);
    return SLOSH_LOOP_OK;
}

int slosh_loop_run(slosh_loop_mem *m, const slosh_loop_cfg *c, const slosh_loop_log *log, slosh_loop_out *out)
{
    double q[NQ], qd[NQ], p[4], mp[4], x[6], v[6], x4[4], v4[4], seen[4], xref[4], xdref[4], u[NQ], a[4], dem[4];
    double settled = -1.0, t_step, t_ref;
    const double Ts = c ? c->Ts : 0.0;
    long k, n;
    int i, st;
    slosh_ctrl_info info;
    if (!m || !c || !log || !out || !(Ts > 0.0) || !isfinite(Ts) || c->n_max < 1 ||
        !(c->feedback == SLOSH_LOOP_FEEDBACK_PLANT || c->feedback == SLOSH_LOOP_FEEDBACK_MODEL))
        return SLOSH_LOOP_BAD_INPUT;
    if (setup(m, c) != SLOSH_LOOP_OK)
        return SLOSH_LOOP_BAD_INPUT;
    memcpy(q, c->q0, sizeof q);
    memcpy(qd, c->qd0, sizeof qd);
    memcpy(p, c->p0, sizeof p);
    memcpy(mp, c->model_p0, sizeof mp);
    n = c->n_max;
    for (k = 0; k < c->n_max; k++) {
        const double *pl = c->feedback == SLOSH_LOOP_FEEDBACK_MODEL ? mp : p;
        double err = 0.0;
        if (task_state(m, q, qd, x, v) != 0)
            for (i = 0; i < 6; i++)
                x[i] = v[i] = (double)NAN;
        seen[0] = pl[0] - PI / 2;
        seen[1] = pl[1];
        seen[2] = pl[2];
        seen[3] = pl[3];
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
        put1(log->solve_us, k, now_us() - t_step);
        put1(log->ref_us, k, t_ref);
        if (log->status)
            log->status[k] = st;
        /* the record (controller_cycle and run_loop) */
        put1(log->t, k, c->t0 + (double)k * Ts);
        put(log->q, k, NQ, q);
        put(log->qd, k, NQ, qd);
        put(log->qdd, k, NQ, u);
        put(log->x, k, 6, x);
        put(log->p, k, 4, p);
        put(log->xref, k, 4, xref);
        put(log->seen, k, 4, seen);
        for (i = 0; i < 4; i++)
            dem[i] = -m->ctrl.qp.g[i] / m->ctrl.qp.h[i];
        put(log->a_demand, k, 4, dem);
        if (all_finite(a, 4)) {
            const double *e = m->ctrl.qp.ell;
            put(log->a, k, 4, a);
            put1(log->spill, k, isfinite(e[4]) ? e[0] * (a[0] - e[2]) * (a[0] - e[2]) +
                                                     e[1] * (a[1] - e[3]) * (a[1] - e[3]) - e[4]
                                               : (double)NAN);
        } else {
            double nan4[4] = {(double)NAN, (double)NAN, (double)NAN, (double)NAN};
            put(log->a, k, 4, nan4);
            put1(log->spill, k, (double)NAN);
        }
        if (c->feedback == SLOSH_LOOP_FEEDBACK_MODEL) /* LiquidFeedback.advance: the model's liquid */
            liquid_step(m, mp, q, qd, u, c->prm, Ts);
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
