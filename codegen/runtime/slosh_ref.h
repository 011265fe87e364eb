/* slosh_ref: the reference generator of the reactive and the shaped controllers, in C99.
 *
 * The twin of slosh_toolkit.control.shaping.ShapedReference (and, with SLOSH_REF_REACTIVE, of the reactive
 * controller's trajectory generation, slosh_toolkit.control.controller.ReactiveController.reference), on the
 * trajectory generator slosh_otg (the C twin of slosh_toolkit.control.otg.OTG).
 *
 * Every update returns the reference (xref, xdref) at the next sample from the task state
 * (x4, v4) = (x, y, z, oz0) and its rate (oz0 unwrapped next to the target by the caller, as
 * the controllers do). The mode is decided at the first update:
 *   - reactive: the time-optimal trajectory generator from the actual state to the target,
 *     every cycle (always, with controller == SLOSH_REF_REACTIVE; with SLOSH_REF_SHAPED when
 *     alpha_lim is inf or >= pi/2, the start is not at rest (max |v4| > 1e-6), or the predicted
 *     unshaped peak atan2(2 s d_h, g - s |d_z|) does not exceed rho alpha_lim);
 *   - shaped: a nominal straight-line motion from the start at rest, the trajectory generator
 *     run open loop on its own output with the x/y accelerations capped so that the horizontal
 *     acceleration is g tan(alpha_lim) / k_s; a ZV shaper at the liquid's damped frequency
 *     (xref = A1 xn_k + A2 xn_{k-D}, the same for the velocity, from a ring buffer of the last
 *     D + 1 nominal samples); and, from the cycle in which the delayed nominal sample is at the
 *     target at rest (within 1e-6), the tail: the trajectory generator from the actual state
 *     with the x/y accelerations capped at g tan(alpha_lim) / k_tail / sqrt(2).
 * See the notes of toolkit/control/shaping.py for the reasons.
 *
 * Every formula is evaluated in the order of toolkit/control/shaping.py, so that the outputs equal the
 * Python ones bit for bit wherever slosh_otg equals slosh_toolkit.control.otg.OTG (see slosh_otg.h for the two
 * exceptions: ruckig's continuation of its previous plan, and its jerk-limited fallback):
 *   - math.hypot is not C's hypot (CPython computes a correctly rounded norm of its own; glibc's
 *     hypot differs in the last bit on ~0.3% of arguments): slosh_ref_hypot is CPython 3.11's
 *     algorithm (vector_norm, two coordinates), equal to math.hypot bit for bit;
 *   - D = round(pi / (wn sqrt(1 - xi^2) Ts)) rounds exact .5 ties to even, as Python's round,
 *     independently of the floating-point rounding mode (then D = max(D, 1));
 *   - math.tan, math.atan2, math.exp and math.sqrt are the C library's functions in CPython.
 * No fused multiply-adds (GCC's default with -std=c99).
 *
 * Caller-owned struct, no allocation, no global or static state, no I/O: deterministic and
 * re-entrant. xref and xdref are always finite.
 *
 * Differences from the Python class, all on inputs the Python refuses or never gets:
 *   - init checks everything the Python checks when it constructs or first updates (it raises
 *     ParameterError there), and also alpha_lim > 0 (not NaN) and g > 0 finite (the Python fails
 *     later, in the trajectory generator, with such values in shaped mode). With
 *     SLOSH_REF_REACTIVE, wn, xi and shaping are not used and not checked (shaping may be NULL);
 *   - a non-finite state is refused (xref = target, xdref = 0, SLOSH_REF_BAD_INPUT) without
 *     touching the state: the nominal motion does not advance, the mode is not decided (the
 *     Python controller does not call the reference then either);
 *   - where slosh_toolkit.control.otg.OTG raises (no profile), slosh_otg brakes and slosh_ref_update returns
 *     that braking reference with SLOSH_REF_OTG_FAILED;
 *   - inputs (the state x4, v4; the target; Ts and the limits through slosh_otg_init) with
 *     0 < |x| < SLOSH_OTG_FLUSH_BELOW (1e-100) are taken as the zero of their sign, as in
 *     slosh_otg (subnormals cost ~100x per operation); the Python takes them as they are;
 *   - where the nominal limits fall below SLOSH_OTG_FLUSH_BELOW (alpha_lim ~ 1e-100), the mode
 *     is reactive.
 */
#ifndef SLOSH_REF_H
#define SLOSH_REF_H

#include "slosh_otg.h"

#ifdef __cplusplus
extern "C" {
#endif

/* controller / mode */
#define SLOSH_REF_UNDECIDED (-1)
#define SLOSH_REF_REACTIVE 0
#define SLOSH_REF_SHAPED 1

#define SLOSH_REF_MAX_DELAY 255 /* longest shaper delay [samples]: ring buffer of SLOSH_REF_MAX_DELAY + 1 */
#define SLOSH_REF_AT_REST 1e-6  /* [m, m/s] the start counts as at rest, the shaped reference as arrived */
#define SLOSH_REF_MOVING 1e-6   /* relative: an axis moves when its displacement exceeds this times the largest */

/* return codes */
#define SLOSH_REF_OK 0
#define SLOSH_REF_BAD_INPUT 1   /* invalid configuration, uninitialised struct, NULL or non-finite input */
#define SLOSH_REF_OTG_FAILED 2  /* the trajectory generator found no profile: its braking reference */

typedef struct {
    /* configuration */
    int controller;                          /* SLOSH_REF_REACTIVE or SLOSH_REF_SHAPED */
    int phase;                               /* phase synchronisation of the generators */
    double Ts;                               /* period [s] */
    double xd_max[SLOSH_OTG_NAX];            /* task speed limits */
    double xdd_max[SLOSH_OTG_NAX];           /* task acceleration limits */
    double alpha_lim, wn, xi, g;             /* [rad], [rad/s], [-], [m/s^2] */
    double target[SLOSH_OTG_NAX];
    double rho, k_s, k_tail;                 /* ShapingConfig */
    int max_delay;
    int D;                                   /* shaper delay [samples] (0 with SLOSH_REF_REACTIVE) */
    double A1, A2;                           /* shaper impulses */
    int initialised;
    int moving_tail;                         /* a start that is not at rest: the tail where tight (1) or the
                                              * reactive reference (0, after init) */
    int keep_reactive;                       /* 1: the reactive reference whatever the rule says (the
                                              * controller's model found it as fast, within the limit) */
    /* generators: reactive (the axes' limits), nominal and tail (set up at the first update) */
    slosh_otg otg, otg_nominal, otg_tail;
    /* state */
    int mode;                                /* SLOSH_REF_UNDECIDED, _REACTIVE or _SHAPED */
    int tail;                                /* 1 once the shaped reference has arrived */
    double predicted_peak;                   /* [rad], NaN until the first update */
    double xs[SLOSH_OTG_NAX], vs[SLOSH_OTG_NAX]; /* the nominal state */
    int head;                                /* ring buffer slot of the newest nominal sample */
    double buf_x[SLOSH_REF_MAX_DELAY + 1][SLOSH_OTG_NAX]; /* nominal positions, D + 1 slots used */
    double buf_v[SLOSH_REF_MAX_DELAY + 1][SLOSH_OTG_NAX]; /* nominal velocities */
} slosh_ref;

/* Check and store the configuration; the state is "undecided".
 * controller: SLOSH_REF_REACTIVE or SLOSH_REF_SHAPED; Ts [s]; xd_max, xdd_max (4): task limits;
 * alpha_lim [rad] (> 0, inf allowed); wn [rad/s], xi [-] in [0, 1), g [m/s^2]: liquid model;
 * target (4); shaping = {rho, k_s, k_tail, max_delay} (slosh_toolkit.control.shaping.ShapingConfig.vector():
 * rho, k_s, k_tail finite >= 1, max_delay a whole number 1..4096); phase: nonzero for phase
 * synchronisation. Returns SLOSH_REF_OK, or SLOSH_REF_BAD_INPUT (then r is unusable: update
 * refuses it) on invalid values, including a shaper delay D > max_delay or > SLOSH_REF_MAX_DELAY
 * (wn too low for Ts). */
int slosh_ref_init(slosh_ref *r, int controller, double Ts, const double xd_max[4], const double xdd_max[4],
                   double alpha_lim, double wn, double xi, double g, const double target[4],
                   const double shaping[4], int phase);

/* The reference (xref, xdref) (4) at the next sample from the task state (x4, v4) (4).
 * Returns SLOSH_REF_OK; SLOSH_REF_BAD_INPUT (xref or xdref NULL: nothing written; r NULL or
 * uninitialised, x4/v4 NULL or non-finite: xref = the target where finite, else x4 where
 * finite, else 0, xdref = 0, the state untouched); or SLOSH_REF_OTG_FAILED. Outputs always
 * finite. */
int slosh_ref_update(slosh_ref *r, const double x4[4], const double v4[4], double xref[4], double xdref[4]);

/* What a start that is not at rest plans (ShapedReference's moving_start): nonzero, where the limit is
 * tight, the tail's liquid-capped generator from the actual state (a new target while moving,
 * slosh_toolkit.control.events); 0 (init's), the reactive reference. Kept by reset. */
void slosh_ref_set_moving_start(slosh_ref *r, int tail);

/* Nonzero: the reference is the reactive one whatever the shaping rule says (ShapedReference's
 * keep_reactive: the controller's model found the reactive motion at least as fast and within the limit,
 * codegen/c_engine.shaped_mode_oracle); 0 (init's): the rule. Kept by reset. */
void slosh_ref_keep_reactive(slosh_ref *r, int on);

/* Back to "undecided", as just after init (the configuration is kept). */
void slosh_ref_reset(slosh_ref *r);

/* SLOSH_REF_UNDECIDED (-1), SLOSH_REF_REACTIVE (0) or SLOSH_REF_SHAPED (1); -1 for NULL. */
int slosh_ref_mode(const slosh_ref *r);

/* 1 once the shaped reference has arrived and the tail generator runs, else 0. */
int slosh_ref_tail(const slosh_ref *r);

/* The predicted unshaped peak [rad] computed at the first update (NaN before, and for NULL). */
double slosh_ref_predicted_peak(const slosh_ref *r);

/* The shaper: returns D [samples] and writes A1, A2 (if not NULL); D = 0 with SLOSH_REF_REACTIVE. */
int slosh_ref_shaper(const slosh_ref *r, double *A1, double *A2);

/* sizeof(slosh_ref), for bindings that allocate the struct themselves. */
unsigned long slosh_ref_size(void);

/* Python's math.hypot(a, b) bit for bit (CPython 3.11's algorithm); exposed for the tests. */
double slosh_ref_hypot(double a, double b);

#ifdef __cplusplus
}
#endif

#endif /* SLOSH_REF_H */
