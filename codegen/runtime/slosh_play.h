/* slosh_play: a stored plan and its stored emergency stops, played on a real-time target, in C99.
 *
 * The C twin of toolkit/planning/stops.py's stopped_motion (issue 33; docs/hil.md, "Playing a
 * plan"). An offline plan (slosh plan, upright or tilted) is a joint-acceleration command per
 * period Ts from rest at q0; its stops (slosh plan --stops S) are each a command sequence from the
 * plan's state at their start sample k0. A target runs it with no solve:
 *
 *   - without a stop request, cycle k commands the plan's row k (after the last row: 0, at rest);
 *   - the first cycle k_req with a stop request picks the way to rest as stopped_motion does: the
 *     first stored stop s with s.k0 >= k_req, unless the plan comes to rest on its own (its first
 *     sample at rest from k_req on, k_at) no later than s.k0 + len(s), or there is none; then the
 *     plan is followed to k_at and held there. Otherwise the plan is followed to s.k0 and the
 *     stop's rows are commanded from there; after them, rest;
 *   - the reference (q_ref, qd_ref) is the exact integration of the commanded rows (eq. 4.2, as
 *     the simulator's plant), and the command is the row plus a joint PD on the tracking error,
 *         u = u_row + kp (q_ref - q) + kd (qd_ref - qd),  clipped to +-qdd_max,
 *     which is the row itself when the robot follows (the error corrects a late plant's repeated
 *     command or a disturbance). Non-finite measurements give the row alone.
 *
 * Optionally the loop is closed on the liquid too (slosh_toolkit/planning/tracking.py; slosh hil --track
 * liquid): given the plan's liquid p_ref at its samples and time-varying LQR gains K_g every gain_every
 * rows, a plan row is commanded as
 *     u = u_row - K_g (z - z_ref),  z = (q, qd, p),  z_ref = (q_ref, qd_ref, p_ref[k]),  g = k / gain_every,
 * clipped to +-qdd_max (p the pendulum's (theta, dtheta, phi, dphi) of plant_step). A cycle without a
 * measured liquid holds the last measured error p - p_ref; a stop's rows and the rest after the plan
 * keep the joint PD.
 *
 * A sample is at rest when every joint is slower than SLOSH_PLAY_MOVING [rad/s]
 * (toolkit/planning/replay.py's MOVING_SPEED). Fixed capacity (SLOSH_PLAY_MAX_ROWS rows of the
 * plan and as many of the stops, SLOSH_PLAY_MAX_STOPS stops): no allocation, no global or static
 * state, no I/O. Rows are added once (slosh_play_add_row, slosh_play_add_stop,
 * slosh_play_add_stop_row) and closed by slosh_play_finish before the first step.
 */
#ifndef SLOSH_PLAY_H
#define SLOSH_PLAY_H

#ifdef __cplusplus
extern "C" {
#endif

#define SLOSH_PLAY_MAX_JOINTS 12
#define SLOSH_PLAY_MAX_ROWS 8192  /* 32.8 s of plan at 4 ms, and as many rows of stops */
#define SLOSH_PLAY_MAX_STOPS 1024
#define SLOSH_PLAY_MAX_GAINS 512 /* tracking gains (slosh_toolkit.planning.tracking.MAX_GAINS) */
#define SLOSH_PLAY_NZ (2 * SLOSH_PLAY_MAX_JOINTS + 4) /* the tracking's state (q, qd, p), at most */
#define SLOSH_PLAY_MOVING 1e-6    /* [rad/s] a sample with every joint slower is at rest */
#define SLOSH_PLAY_BACK 64        /* samples of the reference kept for a cycle answered again, later */

/* modes (slosh_play_step's return value) */
#define SLOSH_PLAY_PLAN 0 /* commanding the plan's rows */
#define SLOSH_PLAY_STOP 1 /* commanding a stored stop's rows */
#define SLOSH_PLAY_REST 2 /* at rest: the plan's end, a stop's end, or the plan's own rest after a request */
#define SLOSH_PLAY_ERROR -1 /* NULL argument, or the player is not finished */

/* slosh_play_add_* and slosh_play_finish return codes */
#define SLOSH_PLAY_OK 0
#define SLOSH_PLAY_FULL 1     /* beyond the fixed capacity */
#define SLOSH_PLAY_BAD 2      /* non-finite or out-of-range numbers, rows out of order, a stop before its rows */

typedef struct {
    /* set up */
    int n;                                          /* joints */
    double Ts;                                      /* [s] command period */
    double kp, kd;                                  /* [1/s^2], [1/s] tracking gains */
    double qdd_max[SLOSH_PLAY_MAX_JOINTS];          /* [rad/s^2] */
    double q0[SLOSH_PLAY_MAX_JOINTS];               /* [rad] the plan's start, at rest */
    long rows;                                      /* plan rows */
    double u[SLOSH_PLAY_MAX_ROWS][SLOSH_PLAY_MAX_JOINTS];
    unsigned char moving[SLOSH_PLAY_MAX_ROWS + 1];  /* the plan's sample k moves (k = 0..rows) */
    long n_stops, stop_rows;
    long stop_k0[SLOSH_PLAY_MAX_STOPS], stop_len[SLOSH_PLAY_MAX_STOPS], stop_off[SLOSH_PLAY_MAX_STOPS];
    double su[SLOSH_PLAY_MAX_ROWS][SLOSH_PLAY_MAX_JOINTS];
    long rest0;                                     /* the sample from which the plan rests to its end */
    long liquid_rows;                               /* samples of p_ref given (0: the joint PD alone) */
    double p_ref[SLOSH_PLAY_MAX_ROWS + 1][4];       /* the plan's liquid at its samples [rad, rad/s] */
    long gain_every, n_gains;                       /* rows per gain; gains given */
    double gain[SLOSH_PLAY_MAX_GAINS][SLOSH_PLAY_MAX_JOINTS * SLOSH_PLAY_NZ]; /* n x (2n+4), row-major */
    int finished;
    /* run */
    long k;                                        /* the reference's sample */
    double q_ref[SLOSH_PLAY_MAX_JOINTS], qd_ref[SLOSH_PLAY_MAX_JOINTS];
    int requested;                                 /* a stop was requested */
    long k_request;                                /* at this cycle */
    long hold_at;                                  /* the plan is followed to this sample, then rest (-1: its end) */
    long stop;                                     /* the stop taken (-1: none) */
    double liquid_err[4];                          /* the last measured liquid's error to the plan's */
    /* the reference at the last SLOSH_PLAY_BACK samples (back_tag: the sample + 1, 0 empty) */
    long back_tag[SLOSH_PLAY_BACK];
    double back_q[SLOSH_PLAY_BACK][SLOSH_PLAY_MAX_JOINTS], back_qd[SLOSH_PLAY_BACK][SLOSH_PLAY_MAX_JOINTS];
} slosh_play;

/* Set up an empty player: n joints (1..SLOSH_PLAY_MAX_JOINTS), period Ts > 0, gains kp, kd >= 0,
 * joint acceleration limits qdd_max (n, > 0) and the plan's start q0 (n). */
int slosh_play_init(slosh_play *p, int n, double Ts, double kp, double kd, const double *qdd_max, const double *q0);
/* The plan's next command row u (n) [rad/s^2]. */
int slosh_play_add_row(slosh_play *p, const double *u);
/* A stored stop from the plan's sample k0, len rows long (its rows follow: slosh_play_add_stop_row);
 * stops by increasing k0. */
int slosh_play_add_stop(slosh_play *p, long k0, long len);
int slosh_play_add_stop_row(slosh_play *p, const double *u);
/* Liquid tracking (optional): after the plan's rows, the plan's liquid p_ref (4) at its next sample
 * (rows + 1 samples in all), and its next gain K (n x (2n + 4), row-major) for every `every` rows
 * (ceil(rows / every) gains in all, every the same each time). */
int slosh_play_add_liquid(slosh_play *p, const double *p_ref);
int slosh_play_add_gain(slosh_play *p, long every, const double *K);
/* Close the setup: every stop has its rows and starts within the plan; the plan's motion is
 * integrated once for its samples at rest. */
int slosh_play_finish(slosh_play *p);
/* Cycle k (0, 1, ...; a cycle again: the same answer; a skipped cycle: the reference advanced
 * through it; an earlier cycle within the last SLOSH_PLAY_BACK samples, answered again after a
 * target's resynchronisation: the reference back at that sample, earlier still: the latest sample)
 * from the measured q, qd (n): the command u (n), and optionally the reference q_ref, qd_ref (n)
 * at sample k. stop != 0: an emergency stop is requested (the first request
 * counts). Returns the mode. */
int slosh_play_step(slosh_play *p, long k, int stop, const double *q, const double *qd, double *u, double *q_ref,
                    double *qd_ref);
/* slosh_play_step with the measured liquid liq (4, as p_ref; NULL or not finite: not measured this
 * cycle, the last measured error held) for a tracking player; the same as slosh_play_step without
 * tracking. */
int slosh_play_step_liquid(slosh_play *p, long k, int stop, const double *q, const double *qd, const double *liq,
                           double *u, double *q_ref, double *qd_ref);
/* Whether the player tracks the liquid (1) or the joints alone (0). */
int slosh_play_tracks_liquid(const slosh_play *p);
/* The sample the run comes to rest at (the plan's end, or after a request the stop's end or the
 * plan's own rest), and the stop taken (-1: none) */
long slosh_play_rest_sample(const slosh_play *p);
long slosh_play_stop_taken(const slosh_play *p);
/* sizeof(slosh_play), for callers that allocate it (ctypes) */
long slosh_play_mem_size(void);

#ifdef __cplusplus
}
#endif

#endif
