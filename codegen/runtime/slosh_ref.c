/* slosh_ref: the reference of the reactive and the shaped controllers (see slosh_ref.h).
 *
 * The functions below follow toolkit/control/shaping.py line by line: zv_shaper, predicted_peak,
 * nominal_limits and ShapedReference (_start, update). The ring buffer replaces the Python deque
 * of D + 1 nominal samples: appendleft moves head one slot back (mod D + 1) and overwrites the
 * oldest sample there, so buf[0] is slot head and buf[D] the slot before it.
 */
#include "slosh_ref.h"

#include <math.h>
#include <stddef.h>

#define NAX SLOSH_OTG_NAX
#define PI 3.14159265358979323846 /* the double nearest pi, as math.pi */
#define NSLOT (SLOSH_REF_MAX_DELAY + 1)

/* ---- CPython 3.11's math.hypot for two coordinates (Modules/mathmodule.c, vector_norm) ----
 * Scale by a power of two, square each coordinate exactly (Dekker's split), sum with
 * compensation, take the square root and correct it by one compensated Newton step. */
static double vector_norm2(const double vec[2], double max)
{
    const double T27 = 134217729.0; /* ldexp(1.0, 27) + 1.0 */
    double x, scale, oldcsum, csum = 1.0, frac1 = 0.0, frac2 = 0.0, frac3 = 0.0;
    double t, hi, lo, h;
    int max_e, i;
    if (isinf(max))
        return max;
    if (max == 0.0)
        return max;
    frexp(max, &max_e);
    if (max_e >= -1023) {
        scale = ldexp(1.0, -max_e);
        for (i = 0; i < 2; i++) {
            x = vec[i];
            x *= scale;
            t = x * T27;
            hi = t - (t - x);
            lo = x - hi;
            x = hi * hi;
            oldcsum = csum;
            csum += x;
            frac1 += (oldcsum - csum) + x;
            x = 2.0 * hi * lo;
            oldcsum = csum;
            csum += x;
            frac2 += (oldcsum - csum) + x;
            frac3 += lo * lo;
        }
        h = sqrt(csum - 1.0 + (frac1 + frac2 + frac3));
        x = h;
        t = x * T27;
        hi = t - (t - x);
        lo = x - hi;
        x = -hi * hi;
        oldcsum = csum;
        csum += x;
        frac1 += (oldcsum - csum) + x;
        x = -2.0 * hi * lo;
        oldcsum = csum;
        csum += x;
        frac2 += (oldcsum - csum) + x;
        x = -lo * lo;
        oldcsum = csum;
        csum += x;
        frac3 += (oldcsum - csum) + x;
        x = csum - 1.0 + (frac1 + frac2 + frac3);
        return (h + x / (2.0 * h)) / scale;
    }
    /* max_e < -1023: ldexp(1.0, -max_e) would overflow; divide by max instead */
    for (i = 0; i < 2; i++) {
        x = vec[i];
        x /= max;
        x = x * x;
        oldcsum = csum;
        csum += x;
        frac1 += (oldcsum - csum) + x;
    }
    return max * sqrt(csum - 1.0 + frac1);
}

double slosh_ref_hypot(double a, double b)
{
    double v[2], max = 0.0;
    int i, found_nan = 0;
    v[0] = fabs(a);
    v[1] = fabs(b);
    for (i = 0; i < 2; i++) {
        found_nan |= isnan(v[i]);
        if (v[i] > max)
            max = v[i];
    }
    if (isinf(max))
        return max;
    if (found_nan)
        return a + b; /* NaN (Python: nan) */
    return vector_norm2(v, max);
}

/* ---- slosh_toolkit.control.shaping helpers ----------------------------------------------------------- */

/* Python's round() of x >= 0 (finite): half to even, independently of the rounding mode. */
static double round_half_even(double x)
{
    const double f = floor(x), r = x - f; /* exact */
    if (r > 0.5)
        return f + 1.0;
    if (r < 0.5)
        return f;
    return fmod(f, 2.0) == 0.0 ? f : f + 1.0;
}

/* zv_shaper: D (as a double, before the max_delay checks), A1, A2. Returns 0 on invalid input. */
static int zv_shaper(double wn, double xi, double Ts, double *D, double *A1, double *A2)
{
    double s, K, ratio;
    if (!(isfinite(wn) && wn > 0.0) || !(isfinite(Ts) && Ts > 0.0) || !(0.0 <= xi && xi < 1.0))
        return 0;
    s = sqrt(1.0 - xi * xi);
    K = exp(-xi * PI / s);
    ratio = PI / (wn * s * Ts);
    if (!(ratio < 1e9))                 /* also NaN/inf: far beyond any max_delay */
        *D = HUGE_VAL;
    else
        *D = round_half_even(ratio);
    if (*D < 1.0)
        *D = 1.0;
    *A1 = 1.0 / (1.0 + K);
    *A2 = K / (1.0 + K);
    return 1;
}

/* np.max over 4 non-negative finite numbers */
static double max4(const double a[NAX])
{
    double m = a[0];
    int i;
    for (i = 1; i < NAX; i++)
        if (a[i] > m)
            m = a[i];
    return m;
}

static double predicted_peak(const double x0[NAX], const double target[NAX], const double a_max[NAX], double g)
{
    double d[NAX], dn[NAX], mx, s = 0.0;
    int i, first = 1;
    for (i = 0; i < NAX; i++) {
        d[i] = target[i] - x0[i];
        dn[i] = fabs(d[i]);
    }
    mx = max4(dn);
    if (mx <= 0)
        return 0.0;
    for (i = 0; i < NAX; i++) {
        if (dn[i] > SLOSH_REF_MOVING * mx) {
            const double t = a_max[i] / dn[i];
            s = (first || t < s) ? t : s;
            first = 0;
        }
    }
    return atan2(2.0 * s * slosh_ref_hypot(d[0], d[1]), g - s * dn[2]);
}

static void nominal_limits(const double x0[NAX], const double target[NAX], const double a_max[NAX], double a_h,
                           double lim[NAX])
{
    double d[NAX], dn[NAX], dh, mx, big;
    int i;
    for (i = 0; i < NAX; i++) {
        d[i] = target[i] - x0[i];
        dn[i] = fabs(d[i]);
        lim[i] = a_max[i];
    }
    dh = slosh_ref_hypot(d[0], d[1]);
    mx = max4(dn);
    big = mx > 0 ? mx : 1.0;
    for (i = 0; i < 2; i++) {
        if (dh > 0 && dn[i] > SLOSH_REF_MOVING * big) {
            const double c = a_h * dn[i] / dh;
            if (c < lim[i]) /* Python's min(lim, c) */
                lim[i] = c;
        }
    }
}

static double tan_lim(const slosh_ref *r)
{
    return (isfinite(r->alpha_lim) && r->alpha_lim < PI / 2) ? tan(r->alpha_lim) : HUGE_VAL;
}

static int positive(double x) { return isfinite(x) && x > 0.0; }

/* Entry guard, as slosh_otg's: |x| < SLOSH_OTG_FLUSH_BELOW -> the zero of its sign (see slosh_ref.h) */
static double flush(double x) { return fabs(x) < SLOSH_OTG_FLUSH_BELOW ? copysign(0.0, x) : x; }

/* ---- the API ---------------------------------------------------------------------------- */

unsigned long slosh_ref_size(void) { return (unsigned long)sizeof(slosh_ref); }

void slosh_ref_reset(slosh_ref *r)
{
    if (r == NULL)
        return;
    r->mode = SLOSH_REF_UNDECIDED;
    r->tail = 0;
    r->predicted_peak = (double)NAN;
    r->head = 0;
}

int slosh_ref_init(slosh_ref *r, int controller, double Ts, const double xd_max[4], const double xdd_max[4],
                   double alpha_lim, double wn, double xi, double g, const double target[4],
                   const double shaping[4], int phase)
{
    int i, ok = 1;
    if (r == NULL)
        return SLOSH_REF_BAD_INPUT;
    r->initialised = 0;
    r->moving_tail = 0;
    r->keep_reactive = 0;
    r->controller = controller;
    r->phase = phase != 0;
    r->Ts = Ts;
    r->alpha_lim = alpha_lim;
    r->wn = wn;
    r->xi = xi;
    r->g = g;
    r->D = 0;
    r->A1 = 1.0;
    r->A2 = 0.0;
    r->rho = r->k_s = r->k_tail = 1.0;
    r->max_delay = 0;
    for (i = 0; i < NAX; i++) {
        r->xd_max[i] = xd_max ? xd_max[i] : 0.0;
        r->xdd_max[i] = xdd_max ? xdd_max[i] : 0.0;
        r->target[i] = target ? flush(target[i]) : 0.0;
        ok = ok && target && isfinite(target[i]);
    }
    slosh_ref_reset(r);
    ok = ok && (controller == SLOSH_REF_REACTIVE || controller == SLOSH_REF_SHAPED);
    ok = ok && slosh_otg_init(&r->otg, Ts, r->xd_max, r->xdd_max, r->phase) == 0; /* Ts and limits */
    ok = ok && !isnan(alpha_lim) && alpha_lim > 0.0 && positive(g);
    r->otg_nominal = r->otg;
    r->otg_tail = r->otg;
    if (ok && controller == SLOSH_REF_SHAPED) {
        double D, md;
        ok = shaping != NULL;
        for (i = 0; ok && i < 3; i++)
            ok = isfinite(shaping[i]) && shaping[i] >= 1.0;
        if (ok) {
            md = shaping[3];
            ok = isfinite(md) && md == floor(md) && md >= 1.0 && md <= 4096.0;
        }
        ok = ok && zv_shaper(wn, xi, Ts, &D, &r->A1, &r->A2);
        ok = ok && D <= shaping[3] && D <= (double)SLOSH_REF_MAX_DELAY;
        if (ok) {
            r->rho = shaping[0];
            r->k_s = shaping[1];
            r->k_tail = shaping[2];
            r->max_delay = (int)shaping[3];
            r->D = (int)D;
        }
    }
    r->initialised = ok;
    return ok ? SLOSH_REF_OK : SLOSH_REF_BAD_INPUT;
}

/* ShapedReference._start */
static void start(slosh_ref *r, const double x4[NAX], const double v4[NAX])
{
    double vmax = 0.0, tl, lim[NAX], a_tail[NAX];
    int i;
    r->predicted_peak = predicted_peak(x4, r->target, r->xdd_max, r->g);
    r->mode = SLOSH_REF_REACTIVE;
    if (r->controller != SLOSH_REF_SHAPED || r->keep_reactive)
        return;
    for (i = 0; i < NAX; i++)
        vmax = i == 0 ? fabs(v4[0]) : (fabs(v4[i]) > vmax ? fabs(v4[i]) : vmax);
    tl = tan_lim(r);
    if (!(isfinite(tl) && r->predicted_peak > r->rho * r->alpha_lim && (vmax <= SLOSH_REF_AT_REST || r->moving_tail)))
        return;
    {
        const double a_h = r->g * tl / r->k_s;
        const double a_t = r->g * tl / r->k_tail / sqrt(2.0);
        for (i = 0; i < NAX; i++)
            a_tail[i] = (i < 2 && a_t < r->xdd_max[i]) ? a_t : r->xdd_max[i];
        if (vmax > SLOSH_REF_AT_REST) { /* a new target while moving: the tail from the actual state */
            if (slosh_otg_init(&r->otg_tail, r->Ts, r->xd_max, a_tail, r->phase) != 0)
                return;
            r->mode = SLOSH_REF_SHAPED;
            r->tail = 1;
            return;
        }
        nominal_limits(x4, r->target, r->xdd_max, a_h, lim);
        if (slosh_otg_init(&r->otg_nominal, r->Ts, r->xd_max, lim, r->phase) != 0 ||
            slosh_otg_init(&r->otg_tail, r->Ts, r->xd_max, a_tail, r->phase) != 0)
            return;                     /* limits underflowed to 0: stay reactive */
    }
    r->mode = SLOSH_REF_SHAPED;
    r->head = 0;
    for (i = 0; i < NAX; i++) {
        int k;
        r->xs[i] = x4[i];
        r->vs[i] = 0.0;
        for (k = 0; k <= r->D; k++) {
            r->buf_x[k][i] = x4[i];
            r->buf_v[k][i] = 0.0;
        }
    }
}

static int from_otg(const slosh_otg *otg, const double x[NAX], const double v[NAX], const double target[NAX],
                    double xref[NAX], double xdref[NAX])
{
    slosh_otg_out o;
    int i, rc = slosh_otg_update(otg, x, v, target, &o);
    for (i = 0; i < NAX; i++) {
        xref[i] = o.position[i];
        xdref[i] = o.velocity[i];
    }
    return (rc == SLOSH_OTG_WORKING || rc == SLOSH_OTG_FINISHED) ? SLOSH_REF_OK
           : rc == SLOSH_OTG_FAILED                               ? SLOSH_REF_OTG_FAILED
                                                                  : SLOSH_REF_BAD_INPUT;
}

int slosh_ref_update(slosh_ref *r, const double x4[4], const double v4[4], double xref[4], double xdref[4])
{
    double xf[NAX], vf[NAX];
    int i, finite = x4 != NULL && v4 != NULL;
    if (xref == NULL || xdref == NULL)
        return SLOSH_REF_BAD_INPUT; /* nothing written */
    for (i = 0; i < NAX; i++) { /* the entry guard: flushed copies */
        xf[i] = x4 ? flush(x4[i]) : 0.0;
        vf[i] = v4 ? flush(v4[i]) : 0.0;
    }
    x4 = x4 ? xf : NULL;
    v4 = v4 ? vf : NULL;
    for (i = 0; finite && i < NAX; i++)
        finite = isfinite(x4[i]) && isfinite(v4[i]);
    if (r == NULL || !r->initialised || !finite) {
        for (i = 0; i < NAX; i++) {     /* the target where finite, else x4 where finite, else 0 */
            const double t = r ? r->target[i] : 0.0;
            xref[i] = (r && isfinite(t)) ? t : (x4 && isfinite(x4[i])) ? x4[i] : 0.0;
            xdref[i] = 0.0;
        }
        return SLOSH_REF_BAD_INPUT;
    }
    if (r->mode == SLOSH_REF_UNDECIDED)
        start(r, x4, v4);
    if (r->mode == SLOSH_REF_REACTIVE)
        return from_otg(&r->otg, x4, v4, r->target, xref, xdref);
    if (!r->tail) {
        slosh_otg_out o;
        const int n = r->D + 1;
        int rc = slosh_otg_update(&r->otg_nominal, r->xs, r->vs, r->target, &o), old, far = 0;
        rc = (rc == SLOSH_OTG_WORKING || rc == SLOSH_OTG_FINISHED) ? SLOSH_REF_OK
             : rc == SLOSH_OTG_FAILED                               ? SLOSH_REF_OTG_FAILED
                                                                    : SLOSH_REF_BAD_INPUT;
        r->head = (r->head + n - 1) % n; /* appendleft: the oldest sample's slot */
        old = (r->head + r->D) % n;      /* buf[D] */
        for (i = 0; i < NAX; i++) {
            r->xs[i] = o.position[i];
            r->vs[i] = o.velocity[i];
            r->buf_x[r->head][i] = o.position[i];
            r->buf_v[r->head][i] = o.velocity[i];
        }
        for (i = 0; i < NAX; i++) {
            const double x1 = r->buf_x[r->head][i], v1 = r->buf_v[r->head][i];
            const double x2 = r->buf_x[old][i], v2 = r->buf_v[old][i];
            xref[i] = r->A1 * x1 + r->A2 * x2;
            xdref[i] = r->A1 * v1 + r->A2 * v2;
            far = far || fabs(x2 - r->target[i]) > SLOSH_REF_AT_REST || fabs(v2) > SLOSH_REF_AT_REST;
        }
        if (far || rc != SLOSH_REF_OK)
            return rc;
        r->tail = 1;
    }
    return from_otg(&r->otg_tail, x4, v4, r->target, xref, xdref);
}

int slosh_ref_mode(const slosh_ref *r) { return r ? r->mode : SLOSH_REF_UNDECIDED; }

void slosh_ref_set_moving_start(slosh_ref *r, int tail)
{
    if (r != NULL)
        r->moving_tail = tail != 0;
}

void slosh_ref_keep_reactive(slosh_ref *r, int on)
{
    if (r != NULL)
        r->keep_reactive = on != 0;
}

int slosh_ref_tail(const slosh_ref *r) { return r ? r->tail : 0; }

double slosh_ref_predicted_peak(const slosh_ref *r) { return r ? r->predicted_peak : (double)NAN; }

int slosh_ref_shaper(const slosh_ref *r, double *A1, double *A2)
{
    if (A1)
        *A1 = r ? r->A1 : 0.0;
    if (A2)
        *A2 = r ? r->A2 : 0.0;
    return r ? r->D : 0;
}
