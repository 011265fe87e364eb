/* slosh_loop: the closed-loop simulation of one motion in C99 (`slosh simulate --engine c`).
 *
 * The twin of slosh_toolkit.control.closed_loop.run_loop with the simulator's controller cycle
 * (slosh_toolkit.control.simulator.controller_cycle): each cycle k (t = t0 + k Ts)
 *   1. the pose x = task_state(q, qd).x of the plant's joints;
 *   2. the liquid the controller sees: the plant's own pendulum state (SLOSH_LOOP_FEEDBACK_PLANT), or
 *      the controller's model driven by the same commands (SLOSH_LOOP_FEEDBACK_MODEL: the model's
 *      pendulum, its own parameters, from its own start), or the estimate of the camera's filter
 *      (SLOSH_LOOP_FEEDBACK_CAMERA: slosh_toolkit.control.feedback.LiquidFeedback with the generated C
 *      filter slosh_est: the frames of the plant's angles taken and delivered on the caller's
 *      schedule, the limit backed off by kappa deviations of the estimated amplitude, the
 *      estimated natural frequency in the step, the filter predicted with the commanded container
 *      acceleration; the camera's preroll before the first cycle);
 *   3. the controller's step, as the Python controllers with the generated C solver: the task state
 *      (x4 with oz0 unwrapped next to the target, v4), the reference (slosh_ref: reactive or shaped;
 *      slosh_mpc: the MPC's; the target at rest when the state is not finite), slosh_ctrl_step;
 *   4. the record of the cycle (t, q, qd, the command u, x, the pendulum state p, and the step's
 *      status, time, reference, unconstrained optimum, task acceleration, spill value, the liquid
 *      seen), then the stop rule (within SLOSH_LOOP_STOP_TOL of the target and slower than
 *      SLOSH_LOOP_STOP_SPEED, |J qd| over the six task rates, for hold s), then
 *   5. the plant's step: the joints exactly (eq. 4.2), the liquid by plant_step (the simulator's RK4
 *      along the exact joint motion) with the plant's parameters.
 * The HIL target (slosh_hil_target.c) runs the same task_state, plant_step, reference and step.
 *
 * Caller-owned memory (slosh_loop_mem, about 2.2 MB with the MPC's workspace; reused run after
 * run), caller-owned records; no allocation, no global or static state, no I/O.
 */
#ifndef SLOSH_LOOP_H
#define SLOSH_LOOP_H

#include "slosh_ctrl.h"
#include "slosh_est.h"
#include "slosh_hil_target_gen.h"
#include "slosh_mpc.h"
#include "slosh_ref.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SLOSH_LOOP_STOP_TOL 1e-3   /* m (closed_loop.STOP_TOL) */
#define SLOSH_LOOP_STOP_SPEED 1e-3 /* m/s (closed_loop.STOP_SPEED) */

#define SLOSH_LOOP_REACTIVE 0
#define SLOSH_LOOP_SHAPED 1
#define SLOSH_LOOP_MPC 2

#define SLOSH_LOOP_FEEDBACK_PLANT 0
#define SLOSH_LOOP_FEEDBACK_MODEL 1
#define SLOSH_LOOP_FEEDBACK_CAMERA 2

/* how a run (a segment of one, between on-line events) starts its reference (slosh_loop_cfg.ref_start) */
#define SLOSH_LOOP_REF_FRESH 0    /* the controller's own, to target (a motion's start) */
#define SLOSH_LOOP_REF_RETARGET 1 /* a new goal while moving (ReactiveController.retarget): the shaped
                                   * reference replans with the moving start of its tail, for ref_lim
                                   * and ref_wn; the MPC keeps its state and takes the new goal */
#define SLOSH_LOOP_REF_BRAKE 2    /* an emergency stop (ReactiveController.stop): the generator to target
                                   * (the braking point) within brake_xdd; the MPC takes it as its goal */

/* return codes */
#define SLOSH_LOOP_OK 0
#define SLOSH_LOOP_BAD_INPUT 1 /* NULL, invalid configuration (the controller, the reference, the MPC refused it) */

typedef struct {
    double cfg[SLOSH_CTRL_NCFG];   /* QCQPConfig.vector() (the MPC's task boxes with the MPC) */
    double prm[SLOSH_CTRL_NPRM];   /* the controller's liquid model [wn, xi, g] */
    double plant_prm[SLOSH_CTRL_NPRM]; /* the plant's liquid */
    double target[4];              /* (x, y, z, oz0) [m, rad] */
    double q0[SLOSH_CTRL_NQ], qd0[SLOSH_CTRL_NQ]; /* the start [rad, rad/s] */
    double p0[4];                  /* the plant's pendulum state at the start [rad, rad/s] */
    double model_p0[4];            /* the model's (SLOSH_LOOP_FEEDBACK_MODEL) */
    double Ts;                     /* period [s] (the QCQP's: one step a cycle) */
    double t0;                     /* time of the first cycle [s] */
    double hold;                   /* s at rest within the tolerance that end the run */
    long n_max;                    /* the cycle before which the run ends at the latest */
    long k0;                       /* the first cycle (0; a segment after an on-line event goes on from
                                    * it: t = t0 + k Ts, the stop rule's clock k Ts; records from row 0) */
    int ref_start;                 /* SLOSH_LOOP_REF_* */
    double ref_lim, ref_wn;        /* SLOSH_LOOP_REF_RETARGET: the shaped reference's limit [rad] and wn [rad/s] */
    double brake_xdd[4];           /* SLOSH_LOOP_REF_BRAKE: the braking's acceleration limits */
    int controller;                /* SLOSH_LOOP_REACTIVE, _SHAPED or _MPC */
    int feedback;                  /* SLOSH_LOOP_FEEDBACK_PLANT or _MODEL */
    int phase;                     /* phase synchronisation of the trajectory generators */
    double shaping[4];             /* ShapingConfig.vector() */
    int keep_reactive;             /* the shaped controller's reference reactive whatever the rule says
                                    * (slosh_ref_keep_reactive; codegen/c_engine.keep_reactive) */
    double mpc_cfg[SLOSH_MPC_NCFG], mpc_model[SLOSH_MPC_NMODEL]; /* with SLOSH_LOOP_MPC */
    /* SLOSH_LOOP_FEEDBACK_CAMERA (slosh_toolkit.control.feedback.CameraConfig, CameraFrames) */
    double est_setup[SLOSH_EST_NSETUP]; /* the filter's setup (SloshEstimator.setup_vector) */
    double kappa;                  /* the limit's back-off in deviations of the estimated amplitude [-] */
    int adapt_wn;                  /* the step predicts with the estimated natural frequency */
    double wn_range[2];            /* ... held within these factors of the model's (WN_ADAPT_RANGE) */
    int camera_start;              /* 1: the filter set up and the preroll watched (a run, a task's first
                                    * leg); 0: the filter and the camera's clock go on (a task's next leg) */
    long preroll;                  /* periods the camera watches the liquid before the motion */
    long latency;                  /* periods from a frame's taking to its delivery */
    long n_frames;                 /* the frames not lost, over the whole run (all legs) */
    const long *frame_k;           /* (n_frames) the camera period each is taken at, ascending */
    const double *frame_noise;     /* (n_frames, 2) the noise added to its angles [rad] */
    double *frame_z;               /* (n_frames, 2) work: the angles taken [rad] */
    double *preroll_p;             /* (preroll, 4) work: the liquid's states before the start */
} slosh_loop_cfg;

/* The records, n_max - k0 rows each (row-major), caller-owned; any pointer may be NULL (not recorded). */
typedef struct {
    double *t, *q, *qd, *qdd, *x, *p;  /* (n), (n, NQ) x 3, (n, 6), (n, 4) */
    double *solve_us;                  /* (n) the step's wall time [us] (reference and QCQP) */
    int *status;                       /* (n) slosh_ctrl_step's status */
    double *xref;                      /* (n, 4) the reference */
    double *a_demand;                  /* (n, 4) the QCQP's unconstrained optimum -g / h */
    double *a;                         /* (n, 4) the task acceleration commanded (NaN if not finite) */
    double *spill;                     /* (n) the spill value at a [rad^2] (NaN without the constraint) */
    double *seen;                      /* (n, 4) the liquid deviation the controller used */
    double *ref_us;                    /* (n) the reference's wall time [us] (the MPC's compute time) */
} slosh_loop_log;

typedef struct {
    long n;                        /* the cycle after the last one run (n - k0 recorded) */
    int stopped;                   /* the stop rule ended the run */
    double back_off;               /* the last cycle's back-off of the limit [rad] (camera feedback; else 0) */
    double wn;                     /* the natural frequency of the last cycle's step [rad/s] */
    int mode;                      /* the reference's: 0 reactive, 1 shaped (decided at the first step), 2 mpc */
    long mpc_failures;             /* periods whose along-axis MPC solve failed */
    double q[SLOSH_CTRL_NQ], qd[SLOSH_CTRL_NQ], p[4], model_p[4]; /* the state after the last cycle's step */
} slosh_loop_out;

typedef struct {
    slosh_ctrl_mem ctrl;
    slosh_est_mem est;             /* camera feedback: the filter, its camera's clock and frame cursors */
    long cam_k, cam_taken, cam_delivered;
    slosh_ref ref;
    slosh_mpc mpc;
    const double *arg[SLOSH_HIL_SZ_ARG];
    double *res[SLOSH_HIL_SZ_RES];
    long long iw[SLOSH_HIL_SZ_IW];
    double w[SLOSH_HIL_SZ_W];
} slosh_loop_mem;

/* Run one motion (module notes). Returns SLOSH_LOOP_OK (out filled) or SLOSH_LOOP_BAD_INPUT. */
int slosh_loop_run(slosh_loop_mem *mem, const slosh_loop_cfg *cfg, const slosh_loop_log *log, slosh_loop_out *out);

unsigned long slosh_loop_mem_size(void);
unsigned long slosh_loop_cfg_size(void);

#ifdef __cplusplus
}
#endif

#endif /* SLOSH_LOOP_H */
