/* slosh_ctrl_dual.h: the dual active-set method of Goldfarb and Idnani (Math. Programming 27,
 * 1983) for the small QPs of slosh_ctrl.c, private to it (included once, static functions).
 *
 *     min 1/2 sum_i H_i a_i^2 + G_i a_i   s.t.   A_j . a <= b_j   (j < nl, rows of unit norm)
 *
 * with a positive diagonal H and NA = 4 variables. It starts at the unconstrained minimiser and
 * adds the most violated row, one at a time, keeping every active multiplier non-negative (a
 * row whose multiplier would turn negative is dropped first). Each step solves the active
 * set's equality-constrained problem afresh (the Schur complement S = N^T H^-1 N, at most 4x4,
 * by Cholesky): no factorisation updates to drift. The result is exact: the optimum with its
 * active rows met to rounding, or a proof of infeasibility (a violated row that no
 * non-negative combination of the active ones can relieve: the dual is unbounded).
 *
 * Used where the spill constraint is absent: the calmest command (joint rows, with or without
 * the boxes) and the linear relaxation of the QCQP (boxes and joint rows), whose optimum is the
 * QCQP's when it meets the spill constraint. Allocation-free; at most DUAL_MAX_ITER steps.
 */
#ifndef SLOSH_CTRL_DUAL_H
#define SLOSH_CTRL_DUAL_H

#define DUAL_MAX_ITER 60    /* steps (each adds or drops one row); finite in exact arithmetic */
#define DUAL_VIOLATION 1e-12 /* a row counts as violated beyond DUAL_VIOLATION max(1, |b_j|) */
#define DUAL_DEPENDENT 1e-13 /* a row within the active rows' span: n^T P n <= this n^T H^-1 n */
#define DUAL_WAIVE SLOSH_CTRL_TOL /* a dependent row violated by at most this (relative, as
                                      DUAL_VIOLATION) is waived, not proof of infeasibility: the
                                      interior point's tolerance on the same rows */

enum { DUAL_OPTIMAL = 0, DUAL_INFEASIBLE = 1, DUAL_UNDECIDED = 2 };

/* S = N^T H^-1 N of the active rows and w = N^T H^-1 n; r = S^-1 w. Returns 1 when S is not
 * positive definite (it is by construction: rows are added only when independent). */
static int dual_multiplier_step(const ipm_problem *P, const double *Hinv, const int *act, int na,
                                const double *n, double *r)
{
    double S[NA][NA], L[NA][NA], w[NA];
    int i, j, k;
    for (i = 0; i < na; i++) {
        w[i] = 0.0;
        for (k = 0; k < NA; k++)
            w[i] += P->A[act[i]][k] * Hinv[k] * n[k];
        for (j = 0; j <= i; j++) {
            double v = 0.0;
            for (k = 0; k < NA; k++)
                v += P->A[act[i]][k] * Hinv[k] * P->A[act[j]][k];
            S[i][j] = v;
        }
    }
    if (choln(na, S, L))
        return 1;
    choln_solve(na, L, w, r);
    return 0;
}

/* row j's violation, relative to max(1, |b_j|) (rows have unit norm) */
static double dual_row_violation(const ipm_problem *P, int j, const double *a)
{
    const double *r = P->A[j];
    return (r[0] * a[0] + r[1] * a[1] + r[2] * a[2] + r[3] * a[3] - P->b[j]) / dmax(1.0, fabs(P->b[j]));
}

/* the most violated row neither active nor waived (-1 if none) */
static int dual_most_violated(const ipm_problem *P, const int *is_act, const double *a)
{
    double worst = 0.0;
    int j, p = -1;
    for (j = 0; j < P->nl; j++) {
        double v;
        if (is_act[j])
            continue;
        v = dual_row_violation(P, j, a);
        if (v > DUAL_VIOLATION && v > worst) {
            worst = v;
            p = j;
        }
    }
    return p;
}

/* Adds row p: steps along the primal direction z and the dual direction r until p is met (then
 * p joins the active set) or an active multiplier reaches zero (that row leaves, and the step
 * goes on). Returns 0 when p was added, 1 when infeasible, 2 on a numerical failure. */
static int dual_add(const ipm_problem *P, const double *Hinv, int *act, int *na, double *lam,
                    int *is_act, int p, double *a, int *steps)
{
    double lam_p = 0.0;
    while (*steps < DUAL_MAX_ITER) {
        double r[NA], z[NA], q = 0.0, nhn = 0.0, t1 = INFINITY, t2 = INFINITY, t;
        int i, k, drop = -1;
        ++*steps;
        if (dual_multiplier_step(P, Hinv, act, *na, P->A[p], r))
            return DUAL_UNDECIDED;
        for (k = 0; k < NA; k++) { /* z = -H^-1 (n - N r) */
            double v = P->A[p][k];
            for (i = 0; i < *na; i++)
                v -= P->A[act[i]][k] * r[i];
            z[k] = -Hinv[k] * v;
            q -= P->A[p][k] * z[k];
            nhn += P->A[p][k] * Hinv[k] * P->A[p][k];
        }
        for (i = 0; i < *na; i++)
            if (r[i] > 0.0 && lam[i] / r[i] < t1) {
                t1 = lam[i] / r[i];
                drop = i;
            }
        if (*na < NA && q > DUAL_DEPENDENT * nhn) { /* with NA active rows p depends on them */
            double s = P->A[p][0] * a[0] + P->A[p][1] * a[1] + P->A[p][2] * a[2] + P->A[p][3] * a[3] - P->b[p];
            t2 = dmax(s, 0.0) / q;
        } else if (drop < 0) { /* p depends on the active rows and no multiplier can give way */
            if (dual_row_violation(P, p, a) > DUAL_WAIVE)
                return DUAL_INFEASIBLE;
            is_act[p] = 2; /* within the interior point's tolerance of a degenerate set: waived */
            return DUAL_OPTIMAL;
        }
        t = dmin(t1, t2);
        if (!is_finite(t))
            return DUAL_UNDECIDED;
        if (t2 < INFINITY)
            for (k = 0; k < NA; k++)
                a[k] += t * z[k];
        for (i = 0; i < *na; i++)
            lam[i] -= t * r[i];
        lam_p += t;
        if (t2 <= t1) { /* full step: p is met */
            act[*na] = p;
            lam[*na] = lam_p;
            ++*na;
            is_act[p] = 1;
            return DUAL_OPTIMAL;
        }
        is_act[act[drop]] = 0; /* partial step: the blocking row leaves */
        for (i = drop; i + 1 < *na; i++) {
            act[i] = act[i + 1];
            lam[i] = lam[i + 1];
        }
        --*na;
    }
    return DUAL_UNDECIDED;
}

/* Solves the QP (P's rows, the cost H, G) from the unconstrained minimiser. Returns DUAL_OPTIMAL (a is the optimum),
 * DUAL_INFEASIBLE or DUAL_UNDECIDED (a is then unspecified); *steps counts the steps. */
static int dual_solve(const ipm_problem *P, const double *H, const double *G, double *a, int *steps)
{
    double Hinv[NA], lam[NA];
    int act[NA], is_act[NL], na = 0, i;
    *steps = 0;
    for (i = 0; i < NA; i++) {
        Hinv[i] = 1.0 / H[i];
        a[i] = -G[i] * Hinv[i];
    }
    for (i = 0; i < P->nl; i++)
        is_act[i] = 0;
    for (;;) {
        int p = dual_most_violated(P, is_act, a), rc;
        if (p < 0)
            break;
        rc = dual_add(P, Hinv, act, &na, lam, is_act, p, a, steps);
        if (rc != DUAL_OPTIMAL)
            return rc;
    }
    for (i = 0; i < NA; i++)
        if (!is_finite(a[i]))
            return DUAL_UNDECIDED;
    for (i = 0; i < P->nl; i++)
        if (is_act[i] == 2 && dual_row_violation(P, i, a) > DUAL_WAIVE)
            return DUAL_UNDECIDED; /* a waived row moved away since */
    return DUAL_OPTIMAL;
}

/* The QP with the spill constraint e(a0, a1) <= r2 binding (the linear relaxation's optimum
 * violates it; the problem is convex, so at its optimum the constraint is active). For a
 * multiplier mu >= 0 of the normalised constraint e / r2 - 1 <= 0, the Lagrangian's minimiser
 * a(mu) within the rows is a QP of the same form (the Hessian's first two entries raised by
 * 2 mu p2 / r2 and 2 mu t2 / r2), solved by dual_solve; v(mu) = e(a(mu)) / r2 does not increase
 * with mu, and the optimum is a(mu*) with v(mu*) = 1. The root is found on
 * psi(mu) = 1 / sqrt(v(mu)) - 1, nearly linear in mu (as the secular equation of trust regions):
 * a growing search for a bracket, then the Illinois variant of regula falsi, to
 * |psi| <= DUAL_PSI_TOL. The answer is the bracket's feasible end (v <= 1). Returns DUAL_OPTIMAL,
 * DUAL_INFEASIBLE (no point of the rows meets the spill constraint: v stays above 1 up to
 * DUAL_MU_MAX), or DUAL_UNDECIDED; *evals counts the QP solves. */
#define DUAL_PSI_TOL 1e-13
#define DUAL_MU_MAX 1e16
#define DUAL_MAX_EVALS 60

static int dual_at(const ipm_problem *P, double mu, double *a, double *psi)
{
    double H[NA], G[NA], k0 = 2.0 * mu * P->e[0] / P->e[4], k1 = 2.0 * mu * P->e[1] / P->e[4], v;
    int i, steps;
    for (i = 0; i < NA; i++) {
        H[i] = P->H[i];
        G[i] = P->G[i];
    }
    H[0] += k0;
    H[1] += k1;
    G[0] -= k0 * P->e[2];
    G[1] -= k1 * P->e[3];
    if (dual_solve(P, H, G, a, &steps) != DUAL_OPTIMAL)
        return DUAL_UNDECIDED; /* the rows are feasible (mu = 0 was solved): only numerics */
    v = (P->e[0] * (a[0] - P->e[2]) * (a[0] - P->e[2]) + P->e[1] * (a[1] - P->e[3]) * (a[1] - P->e[3])) / P->e[4];
    *psi = 1.0 / sqrt(dmax(v, 1e-300)) - 1.0;
    return is_finite(*psi) ? DUAL_OPTIMAL : DUAL_UNDECIDED;
}

static int dual_spill_solve(const ipm_problem *P, double *a, int *evals)
{
    double lo = 0.0, hi = 1.0, plo, phi, best[NA], mu, pm;
    int i, side = 0;
    *evals = 1;
    if (dual_at(P, lo, a, &plo) != DUAL_OPTIMAL)
        return DUAL_UNDECIDED;
    if (plo >= 0.0)
        return DUAL_OPTIMAL; /* the relaxation meets it after all */
    for (;;) { /* bracket: psi(lo) < 0 <= psi(hi) */
        ++*evals;
        if (dual_at(P, hi, best, &phi) != DUAL_OPTIMAL)
            return DUAL_UNDECIDED;
        if (phi >= 0.0)
            break;
        lo = hi;
        plo = phi;
        hi *= 16.0;
        if (hi > DUAL_MU_MAX)
            return DUAL_INFEASIBLE;
    }
    while (phi > DUAL_PSI_TOL && *evals < DUAL_MAX_EVALS && hi - lo > 1e-15 * hi) {
        mu = hi - phi * (hi - lo) / (phi - plo);
        if (!(mu > lo && mu < hi))
            mu = 0.5 * (lo + hi);
        ++*evals;
        if (dual_at(P, mu, a, &pm) != DUAL_OPTIMAL)
            return DUAL_UNDECIDED;
        if (pm >= 0.0) {
            hi = mu;
            phi = pm;
            for (i = 0; i < NA; i++)
                best[i] = a[i];
            if (side == 1)
                plo *= 0.5; /* Illinois: the same end twice, halve the other's value */
            side = 1;
        } else {
            lo = mu;
            plo = pm;
            if (side == -1)
                phi *= 0.5;
            side = -1;
        }
    }
    if (phi > 1e3 * DUAL_PSI_TOL && hi - lo > 1e-15 * hi)
        return DUAL_UNDECIDED;
    for (i = 0; i < NA; i++)
        a[i] = best[i];
    return DUAL_OPTIMAL;
}

#endif /* SLOSH_CTRL_DUAL_H */
