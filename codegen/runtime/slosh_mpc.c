/* slosh_mpc: the real-time MPC's reference in C99 on DAQP (see slosh_mpc.h). */
#include "slosh_mpc.h"

#include <math.h>
#include <string.h>

#include "daqp/utils.h"

#define NXA SLOSH_MPC_NX
#define PI 3.14159265358979323846

static int finite_n(const double *x, int n)
{
    int i;
    if (!x)
        return 0;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

static int positive(double x) { return x > 0.0 && isfinite(x); }

/* DAQP's workspace on the struct's arrays: what setup_daqp and setup_daqp_ldp (DAQP 0.5) allocate and
 * set, for a QP with n variables, n simple bounds and nrows rows, no soft or binary constraint. */
static void point_workspace(slosh_mpc *m)
{
    DAQPWorkspace *w = &m->work;
    const int n = m->N, mm = m->N + m->nrows;
    int i;
    memset(w, 0, sizeof *w);
    m->qp.n = n;
    m->qp.m = mm;
    m->qp.ms = n;
    m->qp.H = m->H;
    m->qp.f = m->f;
    m->qp.A = m->A;
    m->qp.bupper = m->bupper;
    m->qp.blower = m->blower;
    m->qp.sense = m->qp_sense;
    for (i = 0; i < mm; i++)
        m->qp_sense[i] = 0;
    daqp_default_settings(&m->settings);
    w->settings = &m->settings;
    /* allocate_daqp_workspace */
    w->n = n;
    w->lam = m->lam;
    w->lam_star = m->lam_star;
    w->WS = m->WS;
    w->D = m->D;
    w->xldl = m->xldl;
    w->zldl = m->zldl;
    w->L = m->L;
    w->u = m->u;
    w->x = m->u;
    w->xold = m->xold;
    w->bnb = NULL;
    reset_daqp_workspace(w);
    /* setup_daqp_ldp */
    w->m = mm;
    w->ms = n;
    w->qp = &m->qp;
    w->scaling = m->scaling;
    for (i = 0; i < n; i++)
        w->scaling[i] = 1;
    w->M = m->M;
    w->dupper = m->dupper;
    w->dlower = m->dlower;
    w->sense = m->sense;
    w->RinvD = NULL;
    w->Rinv = m->Rinv;
    w->v = m->v;
    m->res.x = m->x;
    m->res.lam = NULL;
}

/* The row bounds of the state x0 (AxisProblem.bounds), with the simple bounds |u| <= a_max first. */
static void fill_bounds(slosh_mpc *m, const double x0[4], double r, double overshoot)
{
    const int n = m->N, M = m->sides;
    int k, i;
    for (i = 0; i < n; i++) {
        m->blower[i] = -m->a_max;
        m->bupper[i] = m->a_max;
    }
    for (k = 0; k < m->nrows; k++) {
        const double *a0 = m->A0 + k * NXA;
        double c = a0[0] * x0[0] + a0[1] * x0[1] + a0[2] * x0[2] + a0[3] * x0[3];
        double lo, hi;
        if (k < M * n) { /* the envelope polygons */
            lo = -SLOSH_MPC_BIG;
            hi = r - c;
        } else if (k < (M + 1) * n) { /* the speeds */
            lo = -m->v_max - c;
            hi = m->v_max - c;
        } else { /* the error's upper bound */
            lo = -SLOSH_MPC_BIG;
            hi = isfinite(overshoot) ? overshoot - c : SLOSH_MPC_BIG;
        }
        m->blower[n + k] = lo;
        m->bupper[n + k] = hi;
    }
    for (i = 0; i < n; i++) {
        const double *fi = m->F + i * NXA;
        m->f[i] = fi[0] * x0[0] + fi[1] * x0[1] + fi[2] * x0[2] + fi[3] * x0[3];
    }
}

/* Condense the problem (slosh_toolkit.control.mpc.axis_problem) into H, F, A, A0. */
static void condense(slosh_mpc *m, double *G, double *Phi)
{
    const int N = m->N, M = m->sides;
    double P[SLOSH_MPC_MAX_N + 1][NXA * NXA], PB[SLOSH_MPC_MAX_N + 1][NXA];
    double T[2][NXA], Qx[NXA][NXA], faces[SLOSH_MPC_MAX_SIDES][NXA];
    int k, j, a, b, c, i;
    /* powers of Ad and Ad^k Bd */
    memset(P[0], 0, sizeof P[0]);
    for (a = 0; a < NXA; a++)
        P[0][a * NXA + a] = 1.0;
    for (k = 1; k <= N; k++)
        for (a = 0; a < NXA; a++)
            for (b = 0; b < NXA; b++) {
                double s = 0.0;
                for (c = 0; c < NXA; c++)
                    s += m->Ad[a * NXA + c] * P[k - 1][c * NXA + b];
                P[k][a * NXA + b] = s;
            }
    for (k = 0; k <= N; k++)
        for (a = 0; a < NXA; a++) {
            double s = 0.0;
            for (c = 0; c < NXA; c++)
                s += P[k][a * NXA + c] * m->Bd[c];
            PB[k][a] = s;
        }
    /* Phi (4N x 4), G (4N x N): x_{k+1} = Ad^{k+1} x0 + sum_j Ad^{k-j} Bd u_j */
    for (k = 0; k < N; k++)
        for (a = 0; a < NXA; a++) {
            for (b = 0; b < NXA; b++)
                Phi[(k * NXA + a) * NXA + b] = P[k + 1][a * NXA + b];
            for (j = 0; j < N; j++)
                G[(k * NXA + a) * N + j] = j <= k ? PB[k - j][a] : 0.0;
        }
    /* the envelope's components and the state weight */
    memset(T, 0, sizeof T);
    T[0][2] = 1.0;
    T[1][2] = m->sigma / m->wd;
    T[1][3] = 1.0 / m->wd;
    for (a = 0; a < NXA; a++)
        for (b = 0; b < NXA; b++)
            Qx[a][b] = m->w_slosh * (T[0][a] * T[0][b] + T[1][a] * T[1][b]);
    Qx[0][0] += m->w_pos;
    Qx[1][1] += m->w_vel;
    /* H = 2 (G' Q G + w_acc I), F = 2 G' Q Phi, Q block diagonal (the last block times w_terminal) */
    memset(m->H, 0, (size_t)N * N * sizeof(double));
    memset(m->F, 0, (size_t)N * NXA * sizeof(double));
    for (k = 0; k < N; k++) {
        const double wk = k == N - 1 ? m->w_terminal : 1.0;
        double QG[NXA][SLOSH_MPC_MAX_N], QP[NXA][NXA];
        for (a = 0; a < NXA; a++) {
            for (j = 0; j < N; j++) {
                double s = 0.0;
                for (c = 0; c < NXA; c++)
                    s += Qx[a][c] * G[(k * NXA + c) * N + j];
                QG[a][j] = wk * s;
            }
            for (b = 0; b < NXA; b++) {
                double s = 0.0;
                for (c = 0; c < NXA; c++)
                    s += Qx[a][c] * Phi[(k * NXA + c) * NXA + b];
                QP[a][b] = wk * s;
            }
        }
        for (i = 0; i <= k; i++) { /* G's block k is zero beyond column k */
            for (j = 0; j <= k; j++) {
                double s = 0.0;
                for (a = 0; a < NXA; a++)
                    s += G[(k * NXA + a) * N + i] * QG[a][j];
                m->H[i * N + j] += 2.0 * s;
            }
            for (b = 0; b < NXA; b++) {
                double s = 0.0;
                for (a = 0; a < NXA; a++)
                    s += G[(k * NXA + a) * N + i] * QP[a][b];
                m->F[i * NXA + b] += 2.0 * s;
            }
        }
    }
    for (i = 0; i < N; i++) {
        m->H[i * N + i] += 2.0 * m->w_acc;
        for (j = 0; j < i; j++) {
            double s = 0.5 * (m->H[i * N + j] + m->H[j * N + i]);
            m->H[i * N + j] = s;
            m->H[j * N + i] = s;
        }
    }
    /* the rows: the polygon faces of every node's envelope, the speeds, the errors */
    for (i = 0; i < M; i++) {
        const double ang = 2.0 * PI * (double)i / (double)M, ca = cos(ang), sa = sin(ang);
        for (a = 0; a < NXA; a++)
            faces[i][a] = ca * T[0][a] + sa * T[1][a];
    }
    for (k = 0; k < N; k++)
        for (i = 0; i < M; i++) {
            double *row = m->A + (size_t)(k * M + i) * N, *row0 = m->A0 + (k * M + i) * NXA;
            for (j = 0; j < N; j++) {
                double s = 0.0;
                for (a = 0; a < NXA; a++)
                    s += faces[i][a] * G[(k * NXA + a) * N + j];
                row[j] = s;
            }
            for (b = 0; b < NXA; b++) {
                double s = 0.0;
                for (a = 0; a < NXA; a++)
                    s += faces[i][a] * Phi[(k * NXA + a) * NXA + b];
                row0[b] = s;
            }
        }
    for (k = 0; k < N; k++)
        for (c = 0; c < 2; c++) { /* speeds (c = 0: state 1), errors (c = 1: state 0) */
            const int st = c == 0 ? 1 : 0, r = (M + c) * N + k;
            for (j = 0; j < N; j++)
                m->A[(size_t)r * N + j] = G[(k * NXA + st) * N + j];
            for (b = 0; b < NXA; b++)
                m->A0[r * NXA + b] = Phi[(k * NXA + st) * NXA + b];
        }
}

int slosh_mpc_init(slosh_mpc *m, const double cfg[SLOSH_MPC_NCFG], const double model[SLOSH_MPC_NMODEL], double Ts,
                   const double xd_max[4], const double xdd_max[4])
{
    double G[SLOSH_MPC_NX * SLOSH_MPC_MAX_N * SLOSH_MPC_MAX_N], Phi[SLOSH_MPC_NX * SLOSH_MPC_MAX_N * SLOSH_MPC_NX];
    double x0[NXA] = {0.0, 0.0, 0.0, 0.0};
    double N, S;
    if (!m)
        return SLOSH_MPC_BAD_INPUT;
    m->initialised = 0;
    if (!cfg || !model || !finite_n(model, SLOSH_MPC_NMODEL) || !positive(Ts))
        return SLOSH_MPC_BAD_INPUT;
    N = cfg[SLOSH_MPC_CFG_N];
    S = cfg[SLOSH_MPC_CFG_SIDES];
    if (!(N >= 2 && N <= SLOSH_MPC_MAX_N && N == floor(N)) || !(S >= 4 && S <= SLOSH_MPC_MAX_SIDES && S == floor(S)))
        return SLOSH_MPC_BAD_INPUT;
    if (!positive(cfg[SLOSH_MPC_CFG_W_POS]) || !positive(cfg[SLOSH_MPC_CFG_W_VEL]) ||
        !(cfg[SLOSH_MPC_CFG_W_SLOSH] >= 0 && isfinite(cfg[SLOSH_MPC_CFG_W_SLOSH])) ||
        !positive(cfg[SLOSH_MPC_CFG_W_ACC]) || !positive(cfg[SLOSH_MPC_CFG_W_TERMINAL]) ||
        !positive(cfg[SLOSH_MPC_CFG_A_MAX]) || !positive(cfg[SLOSH_MPC_CFG_V_MAX]) ||
        !(cfg[SLOSH_MPC_CFG_CROSS_SHARE] >= 0 && cfg[SLOSH_MPC_CFG_CROSS_SHARE] < 1) ||
        !(cfg[SLOSH_MPC_CFG_OVERSHOOT] > 0) || !positive(model[20]) || !(model[21] >= 0 && model[21] < 1))
        return SLOSH_MPC_BAD_INPUT;
    if (slosh_otg_init(&m->otg, Ts, xd_max, xdd_max, 0) != 0)
        return SLOSH_MPC_BAD_INPUT;
    m->N = (int)N;
    m->sides = (int)S;
    m->nrows = (m->sides + 2) * m->N;
    m->w_pos = cfg[SLOSH_MPC_CFG_W_POS];
    m->w_vel = cfg[SLOSH_MPC_CFG_W_VEL];
    m->w_slosh = cfg[SLOSH_MPC_CFG_W_SLOSH];
    m->w_acc = cfg[SLOSH_MPC_CFG_W_ACC];
    m->w_terminal = cfg[SLOSH_MPC_CFG_W_TERMINAL];
    m->a_max = cfg[SLOSH_MPC_CFG_A_MAX];
    m->v_max = cfg[SLOSH_MPC_CFG_V_MAX];
    m->cross_share = cfg[SLOSH_MPC_CFG_CROSS_SHARE];
    m->overshoot = cfg[SLOSH_MPC_CFG_OVERSHOOT];
    memcpy(m->Ad, model, sizeof m->Ad);
    memcpy(m->Bd, model + 16, sizeof m->Bd);
    m->wn = model[20];
    m->xi = model[21];
    m->sigma = m->xi * m->wn;
    m->wd = m->wn * sqrt(1.0 - m->xi * m->xi);
    m->Ts = Ts;
    condense(m, G, Phi);
    if (!finite_n(m->H, m->N * m->N) || !finite_n(m->A, m->nrows * m->N))
        return SLOSH_MPC_BAD_INPUT;
    point_workspace(m);
    fill_bounds(m, x0, 1.0, (double)INFINITY);
    /* setup_daqp_ldp's update, then setup_daqp's activation (nothing is active) */
    if (update_ldp(UPDATE_M + UPDATE_d + UPDATE_sense + UPDATE_Rinv + UPDATE_v, &m->work) < 0)
        return SLOSH_MPC_BAD_INPUT;
    if (activate_constraints(&m->work) < 0)
        return SLOSH_MPC_BAD_INPUT;
    m->initialised = 1;
    slosh_mpc_reset(m);
    return SLOSH_MPC_OK;
}

/* The working set `sense` (ACTIVE and LOWER bits) less its rows active on a side the bounds in place
 * leave open (beyond SLOSH_MPC_BIG / 2), in m->warm_try. */
static const int *warm_set(slosh_mpc *m, const int *sense)
{
    int i;
    for (i = 0; i < m->qp.m; i++) {
        int s = sense[i];
        if ((s & ACTIVE) && ((s & LOWER) ? m->blower[i] <= -0.5 * SLOSH_MPC_BIG : m->bupper[i] >= 0.5 * SLOSH_MPC_BIG))
            s = 0;
        m->warm_try[i] = s;
    }
    return m->warm_try;
}

/* One DAQP solve of the vectors in place, from the working set `warm` (DAQP's sense; NULL: none);
 * returns its iterations (the exit flag in m->res). */
static int solve_from(slosh_mpc *m, const int *warm)
{
    int i;
    reset_daqp_workspace(&m->work);
    for (i = 0; i < m->qp.m; i++)
        m->qp_sense[i] = warm ? warm[i] : 0;
    if (update_ldp(UPDATE_v + UPDATE_d + UPDATE_sense, &m->work) < 0 || activate_constraints(&m->work) < 0) {
        if (!warm) {
            m->res.exitflag = EXIT_INFEASIBLE;
            m->res.iter = 0;
            return 0;
        }
        return solve_from(m, NULL); /* the working set does not fit these bounds: cold */
    }
    daqp_solve(&m->res, &m->work);
    return m->res.iter;
}

int slosh_mpc_solve_axis(slosh_mpc *m, int axis, const double x0[4], double r, double overshoot, double *u)
{
    int i, ok, n, kind, from, iter;
    const int *warm;
    if (!m || !m->initialised || (axis != 0 && axis != 1) || !u)
        return EXIT_INFEASIBLE;
    n = m->N;
    if (!finite_n(x0, NXA) || !(r >= 0.0) || !isfinite(r) || isnan(overshoot)) {
        for (i = 0; i < n; i++)
            u[i] = i + 1 < n ? m->last[axis][i + 1] : 0.0;
        return EXIT_INFEASIBLE;
    }
    fill_bounds(m, x0, r, overshoot);
    kind = axis == 1 ? SLOSH_MPC_WARM_ACROSS : (isfinite(overshoot) ? SLOSH_MPC_WARM_BOUNDED : SLOSH_MPC_WARM_ALONG);
    /* warm: from the working set of the axis's last optimum (along the motion: of either kind, the
     * newer), less the rows whose active side these bounds leave open. The QP is strictly convex and
     * only its vectors change: the optimum (or an infeasibility) is the cold start's (CasADi's setup on
     * every call) within DAQP's tolerances, in a few iterations instead of a hundred. Anything else (a
     * cycle, the iteration limit) is solved again cold. */
    from = kind;
    if (axis == 0 && m->warm_ok[1 - kind] && (!m->warm_ok[kind] || m->warm_age[1 - kind] > m->warm_age[kind]))
        from = 1 - kind;
    warm = m->warm_ok[from] ? warm_set(m, m->warm_sense[from]) : NULL;
    iter = solve_from(m, warm);
    if (warm && m->res.exitflag != EXIT_OPTIMAL && m->res.exitflag != EXIT_INFEASIBLE) {
        m->cold_retries++;
        iter += solve_from(m, NULL);
    }
    m->res.iter = iter;
    ok = m->res.exitflag == EXIT_OPTIMAL && finite_n(m->x, n);
    if (ok) {
        for (i = 0; i < m->qp.m; i++)
            m->warm_sense[kind][i] = m->work.sense[i] & (ACTIVE | LOWER);
        m->warm_ok[kind] = 1;
        m->warm_age[kind] = ++m->warm_clock;
    }
    for (i = 0; i < n; i++) {
        u[i] = ok ? m->x[i] : (i + 1 < n ? m->last[axis][i + 1] : 0.0);
        if (ok)
            m->last[axis][i] = m->x[i];
    }
    m->iterations[axis] = m->res.iter;
    return ok ? EXIT_OPTIMAL : (m->res.exitflag == EXIT_OPTIMAL ? EXIT_INFEASIBLE : m->res.exitflag);
}

double slosh_mpc_envelope(const slosh_mpc *m, const double x0[4])
{
    return hypot(x0[2], (x0[3] + m->sigma * x0[2]) / m->wd);
}

/* mpc_controller.axis_states: the states of the axes along (xp) and across (xq) the frame. */
static void axis_states(const slosh_mpc *m, const double x4[4], const double v4[4], const double dp[4],
                        const double target[4], double xp[4], double xq[4])
{
    const double c = m->frame[0], s = m->frame[1];
    const double e[2] = {x4[0] - target[0], x4[1] - target[1]}, v[2] = {v4[0], v4[1]};
    const double w[2] = {-dp[2], dp[0]}, wd[2] = {-dp[3], dp[1]};
    xp[0] = c * e[0] + s * e[1];
    xq[0] = -s * e[0] + c * e[1];
    xp[1] = c * v[0] + s * v[1];
    xq[1] = -s * v[0] + c * v[1];
    xp[2] = c * w[0] + s * w[1];
    xq[2] = -s * w[0] + c * w[1];
    xp[3] = c * wd[0] + s * wd[1];
    xq[3] = -s * wd[0] + c * wd[1];
}

int slosh_mpc_horizontal(slosh_mpc *m, const double x4[4], const double v4[4], const double dp[4], double alpha_lim,
                         const double target[4], double a[2])
{
    double xp[NXA], xq[NXA], u[SLOSH_MPC_MAX_N], lim, rp, rq, ap, aq;
    int st;
    if (!a)
        return SLOSH_MPC_BAD_INPUT;
    a[0] = a[1] = 0.0;
    if (!m || !m->initialised || !finite_n(x4, 4) || !finite_n(v4, 4) || !finite_n(dp, 4) ||
        !finite_n(target, 4) || isnan(alpha_lim))
        return SLOSH_MPC_BAD_INPUT;
    if (!m->have_frame) { /* mpc_controller.motion_frame */
        const double dx = target[0] - x4[0], dy = target[1] - x4[1], n = hypot(dx, dy);
        if (n < SLOSH_MPC_FRAME_MIN) {
            m->frame[0] = 1.0;
            m->frame[1] = 0.0;
        } else {
            m->frame[0] = dx / n;
            m->frame[1] = dy / n;
        }
        m->have_frame = 1;
    }
    axis_states(m, x4, v4, dp, target, xp, xq);
    lim = alpha_lim > 0.0 ? alpha_lim : 0.0;
    lim = lim < 1.0 ? lim : 1.0;
    rp = lim * sqrt(1.0 - m->cross_share * m->cross_share);
    rq = lim * m->cross_share;
    st = slosh_mpc_solve_axis(m, 0, xp, rp, m->overshoot, u);
    if (st != EXIT_OPTIMAL) /* the goal cannot be reached without passing it: passing allowed */
        st = slosh_mpc_solve_axis(m, 0, xp, rp, (double)INFINITY, u);
    if (st != EXIT_OPTIMAL) { /* the liquid already beyond the radius: the radius grown to its envelope */
        double re = SLOSH_MPC_RELAX * slosh_mpc_envelope(m, xp);
        st = slosh_mpc_solve_axis(m, 0, xp, rp > re ? rp : re, (double)INFINITY, u);
    }
    m->status[0] = st;
    ap = u[0];
    m->status[1] = slosh_mpc_solve_axis(m, 1, xq, rq, (double)INFINITY, u);
    if (m->status[1] != EXIT_OPTIMAL) {
        double re = SLOSH_MPC_RELAX * slosh_mpc_envelope(m, xq);
        m->status[1] = slosh_mpc_solve_axis(m, 1, xq, rq > re ? rq : re, (double)INFINITY, u);
    }
    aq = u[0];
    a[0] = m->frame[0] * ap - m->frame[1] * aq;
    a[1] = m->frame[1] * ap + m->frame[0] * aq;
    if (st != EXIT_OPTIMAL) {
        m->failures++;
        return SLOSH_MPC_FAILED;
    }
    return SLOSH_MPC_OK;
}

int slosh_mpc_update(slosh_mpc *m, const double x4[4], const double v4[4], const double dp[4], double alpha_lim,
                     const double target[4], double xref[4], double xdref[4])
{
    double a[2], p[4], v[4];
    slosh_otg_out o;
    int st, i, ax;
    if (!xref || !xdref)
        return SLOSH_MPC_BAD_INPUT;
    st = slosh_mpc_horizontal(m, x4, v4, dp, alpha_lim, target, a);
    if (st == SLOSH_MPC_BAD_INPUT) {
        for (i = 0; i < 4; i++) {
            xref[i] = target && isfinite(target[i]) ? target[i] : (x4 && isfinite(x4[i]) ? x4[i] : 0.0);
            xdref[i] = 0.0;
        }
        return st;
    }
    /* z and oz0, each on its own: the other axes at their target, at rest */
    for (ax = 2; ax < 4; ax++) {
        for (i = 0; i < 4; i++) {
            p[i] = i == ax ? x4[i] : target[i];
            v[i] = i == ax ? v4[i] : 0.0;
        }
        (void)slosh_otg_update(&m->otg, p, v, target, &o); /* finite: its braking reference on a failure */
        xref[ax] = o.position[ax];
        xdref[ax] = o.velocity[ax];
    }
    for (i = 0; i < 2; i++) {
        xref[i] = x4[i] + m->Ts * v4[i] + 0.5 * m->Ts * m->Ts * a[i];
        xdref[i] = v4[i] + m->Ts * a[i];
    }
    return st;
}

void slosh_mpc_retarget(slosh_mpc *m)
{
    if (m)
        m->have_frame = 0;
}

void slosh_mpc_reset(slosh_mpc *m)
{
    if (!m)
        return;
    memset(m->last, 0, sizeof m->last);
    m->have_frame = 0;
    m->failures = 0;
    m->status[0] = m->status[1] = 0;
    m->iterations[0] = m->iterations[1] = 0;
    memset(m->warm_ok, 0, sizeof m->warm_ok);
    memset(m->warm_age, 0, sizeof m->warm_age);
    m->warm_clock = 0;
    m->cold_retries = 0;
}

int slosh_mpc_matrices(const slosh_mpc *m, const double **H, const double **F, const double **A, const double **A0,
                       int *nrows)
{
    if (!m || !m->initialised)
        return 0;
    if (H)
        *H = m->H;
    if (F)
        *F = m->F;
    if (A)
        *A = m->A;
    if (A0)
        *A0 = m->A0;
    if (nrows)
        *nrows = m->nrows;
    return m->N;
}

int slosh_mpc_iterations(const slosh_mpc *m, int axis)
{
    return (m && (axis == 0 || axis == 1)) ? m->iterations[axis] : 0;
}

unsigned long slosh_mpc_size(void) { return (unsigned long)sizeof(slosh_mpc); }
