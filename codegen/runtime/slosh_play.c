/* slosh_play: a stored plan and its stored emergency stops, played on a real-time target (slosh_play.h). */
#include "slosh_play.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

long slosh_play_mem_size(void)
{
    return (long)sizeof(slosh_play);
}

static int finite_rows(const double *x, int n, double bound)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i]) || fabs(x[i]) > bound)
            return 0;
    return 1;
}

int slosh_play_init(slosh_play *p, int n, double Ts, double kp, double kd, const double *qdd_max, const double *q0)
{
    int i;
    if (!p || !qdd_max || !q0)
        return SLOSH_PLAY_BAD;
    p->finished = 0;
    p->rows = 0;
    p->n_stops = 0;
    p->stop_rows = 0;
    p->liquid_rows = 0;
    p->n_gains = 0;
    p->gain_every = 0;
    if (n < 1 || n > SLOSH_PLAY_MAX_JOINTS || !(isfinite(Ts) && Ts > 0.0) || !(isfinite(kp) && kp >= 0.0) ||
        !(isfinite(kd) && kd >= 0.0) || !finite_rows(q0, n, 1e3))
        return SLOSH_PLAY_BAD;
    for (i = 0; i < n; i++)
        if (!(isfinite(qdd_max[i]) && qdd_max[i] > 0.0))
            return SLOSH_PLAY_BAD;
    p->n = n;
    p->Ts = Ts;
    p->kp = kp;
    p->kd = kd;
    memset(p->qdd_max, 0, sizeof p->qdd_max);
    memset(p->q0, 0, sizeof p->q0);
    memcpy(p->qdd_max, qdd_max, (size_t)n * sizeof *qdd_max);
    memcpy(p->q0, q0, (size_t)n * sizeof *q0);
    return SLOSH_PLAY_OK;
}

int slosh_play_add_row(slosh_play *p, const double *u)
{
    if (!p || !u || p->finished || p->n < 1 || p->n_stops > 0 || p->liquid_rows > 0 || p->n_gains > 0)
        return SLOSH_PLAY_BAD; /* the plan's rows come before the stops and the tracking */
    if (p->rows >= SLOSH_PLAY_MAX_ROWS)
        return SLOSH_PLAY_FULL;
    if (!finite_rows(u, p->n, 1e6))
        return SLOSH_PLAY_BAD;
    memset(p->u[p->rows], 0, sizeof p->u[0]);
    memcpy(p->u[p->rows], u, (size_t)p->n * sizeof *u);
    p->rows++;
    return SLOSH_PLAY_OK;
}

int slosh_play_add_stop(slosh_play *p, long k0, long len)
{
    long m;
    if (!p || p->finished || p->n < 1 || p->rows < 1 || k0 < 0 || k0 >= p->rows || len < 1)
        return SLOSH_PLAY_BAD;
    m = p->n_stops;
    if (m > 0 && (k0 <= p->stop_k0[m - 1] || p->stop_rows != p->stop_off[m - 1] + p->stop_len[m - 1]))
        return SLOSH_PLAY_BAD; /* by increasing start, each after the previous one's rows */
    if (m >= SLOSH_PLAY_MAX_STOPS || p->stop_rows + len > SLOSH_PLAY_MAX_ROWS)
        return SLOSH_PLAY_FULL;
    p->stop_k0[m] = k0;
    p->stop_len[m] = len;
    p->stop_off[m] = p->stop_rows;
    p->n_stops = m + 1;
    return SLOSH_PLAY_OK;
}

int slosh_play_add_stop_row(slosh_play *p, const double *u)
{
    long m;
    if (!p || !u || p->finished || p->n_stops < 1)
        return SLOSH_PLAY_BAD;
    m = p->n_stops - 1;
    if (p->stop_rows >= p->stop_off[m] + p->stop_len[m])
        return SLOSH_PLAY_BAD; /* more rows than the stop's length */
    if (!finite_rows(u, p->n, 1e6))
        return SLOSH_PLAY_BAD;
    memset(p->su[p->stop_rows], 0, sizeof p->su[0]);
    memcpy(p->su[p->stop_rows], u, (size_t)p->n * sizeof *u);
    p->stop_rows++;
    return SLOSH_PLAY_OK;
}

int slosh_play_add_liquid(slosh_play *p, const double *p_ref)
{
    if (!p || !p_ref || p->finished || p->rows < 1)
        return SLOSH_PLAY_BAD;
    if (p->liquid_rows > p->rows)
        return SLOSH_PLAY_FULL;
    if (!finite_rows(p_ref, 4, 1e3))
        return SLOSH_PLAY_BAD;
    memcpy(p->p_ref[p->liquid_rows], p_ref, sizeof p->p_ref[0]);
    p->liquid_rows++;
    return SLOSH_PLAY_OK;
}

int slosh_play_add_gain(slosh_play *p, long every, const double *K)
{
    int nz;
    if (!p || !K || p->finished || p->rows < 1 || every < 1 || (p->n_gains > 0 && every != p->gain_every))
        return SLOSH_PLAY_BAD;
    nz = 2 * p->n + 4;
    if (p->n_gains >= SLOSH_PLAY_MAX_GAINS || p->n_gains >= (p->rows + every - 1) / every)
        return SLOSH_PLAY_FULL;
    if (!finite_rows(K, p->n * nz, 1e9))
        return SLOSH_PLAY_BAD;
    memset(p->gain[p->n_gains], 0, sizeof p->gain[0]);
    memcpy(p->gain[p->n_gains], K, (size_t)(p->n * nz) * sizeof *K);
    p->gain_every = every;
    p->n_gains++;
    return SLOSH_PLAY_OK;
}

int slosh_play_tracks_liquid(const slosh_play *p)
{
    return p && p->n_gains > 0;
}

/* eq. 4.2 over one period (toolkit/control/plant.py's integrate_joints, the same operations) */
static void advance(const slosh_play *p, double *q, double *qd, const double *u)
{
    int i;
    const double Ts = p->Ts;
    for (i = 0; i < p->n; i++) {
        q[i] = q[i] + Ts * qd[i] + 0.5 * Ts * Ts * u[i];
        qd[i] = qd[i] + Ts * u[i];
    }
}

/* The reference at sample p->k, kept for a cycle answered again later. */
static void keep_back(slosh_play *p)
{
    const int slot = (int)(p->k % SLOSH_PLAY_BACK);
    p->back_tag[slot] = p->k + 1;
    memcpy(p->back_q[slot], p->q_ref, sizeof p->back_q[slot]);
    memcpy(p->back_qd[slot], p->qd_ref, sizeof p->back_qd[slot]);
}

static int moves(const slosh_play *p, const double *qd)
{
    int i;
    for (i = 0; i < p->n; i++)
        if (fabs(qd[i]) > SLOSH_PLAY_MOVING)
            return 1;
    return 0;
}

/* the sample from which the plan rests to its end */
static long plan_rest(const slosh_play *p)
{
    long j = p->rows - 1;
    while (j > 0 && !p->moving[j])
        j--;
    return p->moving[j] ? j + 1 : j;
}

int slosh_play_finish(slosh_play *p)
{
    double q[SLOSH_PLAY_MAX_JOINTS], qd[SLOSH_PLAY_MAX_JOINTS];
    long k, m;
    if (!p || p->finished || p->rows < 1)
        return SLOSH_PLAY_BAD;
    m = p->n_stops;
    if (m > 0 && p->stop_rows != p->stop_off[m - 1] + p->stop_len[m - 1])
        return SLOSH_PLAY_BAD; /* the last stop lacks rows */
    if (!((p->liquid_rows == 0 && p->n_gains == 0) ||
          (p->liquid_rows == p->rows + 1 && p->n_gains == (p->rows + p->gain_every - 1) / p->gain_every)))
        return SLOSH_PLAY_BAD; /* tracking needs the liquid at every sample and every gain */
    memcpy(q, p->q0, sizeof q);
    memset(qd, 0, sizeof qd);
    p->moving[0] = 0;
    for (k = 0; k + 1 < p->rows; k++) { /* the plan's samples 0 .. rows - 1 */
        advance(p, q, qd, p->u[k]);
        p->moving[k + 1] = (unsigned char)moves(p, qd);
    }
    p->finished = 1;
    p->rest0 = plan_rest(p);
    p->k = 0;
    memcpy(p->q_ref, p->q0, sizeof p->q_ref);
    memset(p->qd_ref, 0, sizeof p->qd_ref);
    p->requested = 0;
    p->k_request = -1;
    p->hold_at = -1;
    p->stop = -1;
    memset(p->liquid_err, 0, sizeof p->liquid_err);
    memset(p->back_tag, 0, sizeof p->back_tag);
    keep_back(p);
    return SLOSH_PLAY_OK;
}

/* the plan's first sample at rest after k (its last if none): stops.py's _rest_after */
static long rest_after(const slosh_play *p, long k)
{
    long i;
    for (i = k + 1; i < p->rows; i++)
        if (!p->moving[i])
            return i;
    return p->rows - 1;
}

long slosh_play_rest_sample(const slosh_play *p)
{
    long j;
    if (!p || !p->finished)
        return -1;
    if (p->stop >= 0)
        return p->stop_k0[p->stop] + p->stop_len[p->stop];
    if (p->hold_at < 0)
        return p->rest0;
    for (j = p->hold_at; j > 0 && !p->moving[j - 1]; j--)
        ; /* the start of that rest */
    return j;
}

long slosh_play_stop_taken(const slosh_play *p)
{
    return p && p->finished ? p->stop : -1;
}

/* The row commanded at sample j (NULL: at rest, 0) and the mode there. */
static const double *row(const slosh_play *p, long j, int *mode)
{
    if (p->stop >= 0) {
        long k0 = p->stop_k0[p->stop], len = p->stop_len[p->stop];
        if (j >= k0 && j < k0 + len) {
            *mode = SLOSH_PLAY_STOP;
            return p->su[p->stop_off[p->stop] + (j - k0)];
        }
        if (j >= k0) {
            *mode = SLOSH_PLAY_REST;
            return NULL;
        }
    } else if (p->hold_at >= 0 && j >= p->hold_at) {
        *mode = SLOSH_PLAY_REST;
        return NULL;
    }
    if (j >= p->rows) {
        *mode = SLOSH_PLAY_REST;
        return NULL;
    }
    *mode = p->hold_at < 0 && p->stop < 0 && j >= p->rest0 ? SLOSH_PLAY_REST : SLOSH_PLAY_PLAN;
    return p->u[j];
}

/* stopped_motion's choice at the request's sample k_req */
static void choose_stop(slosh_play *p, long k_req)
{
    long m, k_at;
    if (k_req > p->rows - 1)
        k_req = p->rows - 1;
    k_at = rest_after(p, k_req - 1);
    for (m = 0; m < p->n_stops && p->stop_k0[m] < k_req; m++)
        ;
    if (m >= p->n_stops || k_at <= p->stop_k0[m] + p->stop_len[m])
        p->hold_at = k_at; /* the plan comes to rest first: follow it, hold */
    else
        p->stop = m;
    p->requested = 1;
    p->k_request = k_req;
}

int slosh_play_step(slosh_play *p, long k, int stop, const double *q, const double *qd, double *u, double *q_ref,
                    double *qd_ref)
{
    return slosh_play_step_liquid(p, k, stop, q, qd, NULL, u, q_ref, qd_ref);
}

/* The tracking's correction -K_g (z - z_ref) of the plan's sample j into du (n). */
static void liquid_correction(slosh_play *p, long j, const double *q, const double *qd, const double *liq, double *du)
{
    double dz[SLOSH_PLAY_NZ];
    const int n = p->n, nz = 2 * n + 4;
    const double *K = p->gain[j / p->gain_every < p->n_gains ? j / p->gain_every : p->n_gains - 1];
    int i, c, measured = liq != NULL;
    for (i = 0; measured && i < 4; i++)
        measured = isfinite(liq[i]);
    if (measured)
        for (i = 0; i < 4; i++)
            p->liquid_err[i] = liq[i] - p->p_ref[j][i];
    for (i = 0; i < n; i++) {
        dz[i] = q[i] - p->q_ref[i];
        dz[n + i] = qd[i] - p->qd_ref[i];
    }
    for (i = 0; i < 4; i++)
        dz[2 * n + i] = p->liquid_err[i];
    for (i = 0; i < n; i++) {
        double s = 0.0;
        for (c = 0; c < nz; c++)
            s += K[i * nz + c] * dz[c];
        du[i] = -s;
    }
}

int slosh_play_step_liquid(slosh_play *p, long k, int stop, const double *q, const double *qd, const double *liq,
                           double *u, double *q_ref, double *qd_ref)
{
    static const double zero[SLOSH_PLAY_MAX_JOINTS] = {0};
    double du[SLOSH_PLAY_MAX_JOINTS];
    const double *r;
    int i, mode, track, ok = q != NULL && qd != NULL;
    if (!p || !u || !p->finished)
        return SLOSH_PLAY_ERROR;
    while (p->k < k) { /* the reference through the cycles since the last call */
        r = row(p, p->k, &mode);
        advance(p, p->q_ref, p->qd_ref, r ? r : zero);
        p->k++;
        keep_back(p);
    }
    if (k >= 0 && k < p->k && p->k - k < SLOSH_PLAY_BACK && p->back_tag[k % SLOSH_PLAY_BACK] == k + 1) {
        p->k = k; /* a cycle answered again: the reference back at its sample */
        memcpy(p->q_ref, p->back_q[k % SLOSH_PLAY_BACK], sizeof p->q_ref);
        memcpy(p->qd_ref, p->back_qd[k % SLOSH_PLAY_BACK], sizeof p->qd_ref);
    }
    if (stop && !p->requested)
        choose_stop(p, p->k);
    r = row(p, p->k, &mode);
    track = r != NULL && p->n_gains > 0 && p->k < p->rows && r == p->u[p->k]; /* a plan row */
    if (!r)
        r = zero;
    for (i = 0; ok && i < p->n; i++)
        ok = isfinite(q[i]) && isfinite(qd[i]);
    if (ok && track)
        liquid_correction(p, p->k, q, qd, liq, du);
    for (i = 0; i < p->n; i++) {
        double v = r[i];
        if (ok)
            v += track ? du[i] : p->kp * (p->q_ref[i] - q[i]) + p->kd * (p->qd_ref[i] - qd[i]);
        if (v > p->qdd_max[i])
            v = p->qdd_max[i];
        if (v < -p->qdd_max[i])
            v = -p->qdd_max[i];
        u[i] = v;
    }
    if (q_ref)
        memcpy(q_ref, p->q_ref, (size_t)p->n * sizeof *q_ref);
    if (qd_ref)
        memcpy(qd_ref, p->qd_ref, (size_t)p->n * sizeof *qd_ref);
    return mode;
}
