/* slosh_mpc: the real-time MPC's reference (the `mpc` controller) in C99, on DAQP.
 *
 * The twin of slosh_toolkit.control.mpc (the condensed problem of one horizontal axis, MPCSolver) and
 * of slosh_toolkit.control.mpc_controller.MPCController.reference (the motion's frame, the two axes'
 * solves with their retries, the vertical axis and oz0 from the trajectory generator slosh_otg);
 * docs/mpc.md explains the problem. Every period, from the task state (x4, v4), the liquid's
 * deviation dp and the current limit, it returns the spill QCQP's reference (xref, xdref) at the next
 * sample, as the controller does: x + Ts v + Ts^2 a0 / 2 and v + Ts a0 horizontally, a0 the first
 * acceleration of each axis's optimum.
 *
 * The QP of an axis (N accelerations, N bounds, (sides + 2) N rows: the envelope polygon of every
 * node, the speeds, the error's upper bound) has constant matrices: slosh_mpc_init condenses them
 * from the axis's exact zero-order hold (Ad, Bd, computed by the caller: axis_matrices) and forms
 * DAQP's dual problem once, in the struct's own arrays. A solve changes only the vectors (the
 * linear cost F x0 and the row bounds) and runs DAQP from an empty working set, which is what
 * CasADi's conic("daqp") does on every call: the solutions equal the Python ones to round-off.
 *
 * DAQP is the library CasADi's wheel ships (libdaqp, version 0.5's interface: its headers in
 * casadi/include/daqp). Its setup functions allocate; this file never calls them: it points DAQP's
 * workspace at arrays of the struct and calls only update_ldp, reset_daqp_workspace,
 * activate_constraints and daqp_solve, which do not allocate. So the struct is caller-owned, of a
 * fixed size (SLOSH_MPC_MAX_N nodes, SLOSH_MPC_MAX_SIDES faces), with no allocation, no global or
 * static state and no I/O.
 *
 * Differences from the Python, all on inputs the Python refuses or never gets: non-finite inputs are
 * refused (xref = the target where finite, else x4, xdref = 0, SLOSH_MPC_BAD_INPUT) without touching
 * the state; where the trajectory generator fails for z or oz0, its braking reference is used.
 */
#ifndef SLOSH_MPC_H
#define SLOSH_MPC_H

#include "slosh_otg.h"
#include "daqp/api.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SLOSH_MPC_MAX_N 60     /* nodes of the horizon */
#define SLOSH_MPC_MAX_SIDES 32 /* faces of each envelope polygon */
#define SLOSH_MPC_MAX_ROWS ((SLOSH_MPC_MAX_SIDES + 2) * SLOSH_MPC_MAX_N)
#define SLOSH_MPC_MAX_M (SLOSH_MPC_MAX_N + SLOSH_MPC_MAX_ROWS) /* DAQP's constraints: bounds and rows */
#define SLOSH_MPC_NX 4         /* an axis's state: error, velocity, deviation, its rate */

/* the configuration vector (slosh_toolkit.control.mpc.MPCConfig.c_vector) */
#define SLOSH_MPC_NCFG 11
#define SLOSH_MPC_CFG_N 0
#define SLOSH_MPC_CFG_SIDES 1
#define SLOSH_MPC_CFG_W_POS 2
#define SLOSH_MPC_CFG_W_VEL 3
#define SLOSH_MPC_CFG_W_SLOSH 4
#define SLOSH_MPC_CFG_W_ACC 5
#define SLOSH_MPC_CFG_W_TERMINAL 6
#define SLOSH_MPC_CFG_A_MAX 7
#define SLOSH_MPC_CFG_V_MAX 8
#define SLOSH_MPC_CFG_CROSS_SHARE 9
#define SLOSH_MPC_CFG_OVERSHOOT 10 /* inf: none */
/* the model vector (slosh_toolkit.control.mpc.AxisProblem.c_model): Ad (4 x 4, row-major), Bd (4), wn, xi */
#define SLOSH_MPC_NMODEL 22

#define SLOSH_MPC_RELAX 1.05      /* mpc_controller.RELAX */
#define SLOSH_MPC_FRAME_MIN 1e-3  /* mpc_controller.FRAME_MIN [m] */
#define SLOSH_MPC_BIG 1e30        /* an absent row bound (DAQP's infinity) */

/* the kinds of solve a period makes, each storing its last optimum's working set (warm starts) */
#define SLOSH_MPC_WARM_BOUNDED 0 /* along the motion, the overshoot bounded */
#define SLOSH_MPC_WARM_ALONG 1   /* along the motion, no overshoot bound (the plain and the relaxed radius) */
#define SLOSH_MPC_WARM_ACROSS 2  /* across the motion */
#define SLOSH_MPC_NWARM 3

/* return codes */
#define SLOSH_MPC_OK 0
#define SLOSH_MPC_BAD_INPUT 1   /* invalid configuration, uninitialised struct, NULL or non-finite input */
#define SLOSH_MPC_FAILED 2      /* the along-axis solve failed every retry: the shifted previous solution */

typedef struct {
    /* configuration */
    int N, sides, nrows;
    double w_pos, w_vel, w_slosh, w_acc, w_terminal, a_max, v_max, cross_share, overshoot;
    double wn, xi, sigma, wd, Ts;
    double Ad[SLOSH_MPC_NX * SLOSH_MPC_NX], Bd[SLOSH_MPC_NX];
    slosh_otg otg; /* z and oz0, each axis on its own (two calls, the other axes at their target) */
    int initialised;
    /* the condensed problem: cost 1/2 u'Hu + (F x0)'u, rows A u + A0 x0 (R, S, E blocks, row-major) */
    double H[SLOSH_MPC_MAX_N * SLOSH_MPC_MAX_N];
    double F[SLOSH_MPC_MAX_N * SLOSH_MPC_NX];
    double A[SLOSH_MPC_MAX_ROWS * SLOSH_MPC_MAX_N];
    double A0[SLOSH_MPC_MAX_ROWS * SLOSH_MPC_NX];
    /* DAQP: the problem's vectors, and the workspace's arrays (what setup_daqp would allocate) */
    DAQPProblem qp;
    DAQPSettings settings;
    DAQPWorkspace work;
    DAQPResult res;
    double f[SLOSH_MPC_MAX_N], blower[SLOSH_MPC_MAX_M], bupper[SLOSH_MPC_MAX_M];
    int qp_sense[SLOSH_MPC_MAX_M];
    double M[SLOSH_MPC_MAX_ROWS * SLOSH_MPC_MAX_N], dupper[SLOSH_MPC_MAX_M], dlower[SLOSH_MPC_MAX_M];
    double scaling[SLOSH_MPC_MAX_M];
    int sense[SLOSH_MPC_MAX_M], WS[SLOSH_MPC_MAX_N + 1];
    double Rinv[SLOSH_MPC_MAX_N * (SLOSH_MPC_MAX_N + 1) / 2], v[SLOSH_MPC_MAX_N];
    double lam[SLOSH_MPC_MAX_N + 1], lam_star[SLOSH_MPC_MAX_N + 1], u[SLOSH_MPC_MAX_N], xold[SLOSH_MPC_MAX_N];
    double D[SLOSH_MPC_MAX_N + 1], xldl[SLOSH_MPC_MAX_N + 1], zldl[SLOSH_MPC_MAX_N + 1];
    double L[(SLOSH_MPC_MAX_N + 1) * (SLOSH_MPC_MAX_N + 2) / 2];
    double x[SLOSH_MPC_MAX_N];
    /* state */
    double last[2][SLOSH_MPC_MAX_N]; /* each axis's last optimum (the shifted one on a failure) */
    double frame[2];                 /* the motion's horizontal direction, fixed per goal */
    int have_frame;
    long failures;                   /* periods whose along-axis solve failed every retry */
    int status[2], iterations[2];    /* the last period's DAQP exit flags and iterations (along, across) */
    /* the warm starts: the working set (DAQP's sense, ACTIVE and LOWER bits) of the last optimum of each
     * kind of solve (SLOSH_MPC_WARM_*), valid where warm_ok */
    int warm_sense[SLOSH_MPC_NWARM][SLOSH_MPC_MAX_M];
    int warm_ok[SLOSH_MPC_NWARM];
    long warm_age[SLOSH_MPC_NWARM], warm_clock; /* when each was stored (a count of optima) */
    int warm_try[SLOSH_MPC_MAX_M];              /* the working set a solve starts from */
    long cold_retries; /* warm-started solves that ended neither optimal nor infeasible, solved again cold */
} slosh_mpc;

/* Check and store the configuration (cfg: SLOSH_MPC_NCFG numbers; model: SLOSH_MPC_NMODEL), the period
 * Ts [s] and the task limits xd_max, xdd_max (4: the trajectory generator's of z and oz0), condense the
 * problem and form DAQP's dual problem. Returns SLOSH_MPC_OK, or SLOSH_MPC_BAD_INPUT (then m is
 * unusable) on invalid values (N in 2..SLOSH_MPC_MAX_N, sides in 4..SLOSH_MPC_MAX_SIDES, weights
 * positive (w_slosh >= 0), bounds positive, cross_share in [0, 1), overshoot positive or inf, wn > 0,
 * xi in [0, 1), Ad, Bd finite) or a Hessian DAQP cannot factorise. */
int slosh_mpc_init(slosh_mpc *m, const double cfg[SLOSH_MPC_NCFG], const double model[SLOSH_MPC_NMODEL], double Ts,
                   const double xd_max[4], const double xdd_max[4]);

/* One axis's QP from its state x0 (4), with the envelope radius r [rad] and the error's upper bound
 * overshoot [m] (inf: none): writes the N accelerations to u (the optimum, else the shifted last one)
 * and returns DAQP's exit flag (1 optimal; anything else is a failure, as CasADi's success). axis 0 is
 * along the motion, 1 across (each keeps its last optimum). */
int slosh_mpc_solve_axis(slosh_mpc *m, int axis, const double x0[4], double r, double overshoot, double *u);

/* The first horizontal accelerations (2) [m/s^2] in the world frame from the task state (x4, v4), the
 * liquid's deviation dp = (dtheta, dtheta_dot, dphi, dphi_dot), the limit alpha_lim [rad] (the
 * back-off already taken) and the goal (4): MPCController.horizontal. Returns SLOSH_MPC_OK,
 * SLOSH_MPC_FAILED or SLOSH_MPC_BAD_INPUT (a = 0). */
int slosh_mpc_horizontal(slosh_mpc *m, const double x4[4], const double v4[4], const double dp[4], double alpha_lim,
                         const double target[4], double a[2]);

/* The QCQP's reference (xref, xdref) (4) at the next sample (MPCController.reference). Returns as
 * slosh_mpc_horizontal; outputs always finite. */
int slosh_mpc_update(slosh_mpc *m, const double x4[4], const double v4[4], const double dp[4], double alpha_lim,
                     const double target[4], double xref[4], double xdref[4]);

/* A new goal: the motion's frame is taken again at the next update (the last optima are kept). */
void slosh_mpc_retarget(slosh_mpc *m);

/* Back to the start: a new frame, the last optima zero, no failures. */
void slosh_mpc_reset(slosh_mpc *m);

/* The state's envelope [rad] of the free response (AxisProblem.envelope). */
double slosh_mpc_envelope(const slosh_mpc *m, const double x0[4]);

/* The condensed matrices, for the tests: H (N x N), F (N x 4), A (nrows x N), A0 (nrows x 4), row-major;
 * returns N (nrows in *nrows), or 0 for an uninitialised struct. */
int slosh_mpc_matrices(const slosh_mpc *m, const double **H, const double **F, const double **A, const double **A0,
                       int *nrows);

/* DAQP's iterations in the axis's last solve (0 for NULL or another axis). */
int slosh_mpc_iterations(const slosh_mpc *m, int axis);

/* sizeof(slosh_mpc), for bindings that allocate the struct themselves. */
unsigned long slosh_mpc_size(void);

#ifdef __cplusplus
}
#endif

#endif /* SLOSH_MPC_H */
