/* slosh-hil-target: the generated controller as a real-time process fed over UDP (docs/hil.md).
 *
 * Plain C99 around the generated step (slosh_ctrl.h), the trajectory generator (slosh_otg.h),
 * the packet codec (slosh_hil_packet.h) and the CasADi Functions task_state and plant_step,
 * whose names and work sizes come from the generated header slosh_hil_target_gen.h.
 *
 * usage: slosh-hil-target --config FILE [--bind ADDR] [--port N] [--peer ADDR:PORT] [--key-file FILE]
 *                         [--die-with-parent PID] [--log FILE]
 *
 * Each valid state packet (cycle k: q, qd, liquid) gets one command packet (cycle k: q_ref,
 * qd_ref, u, status, compute time): the reference (slosh_ref.h: the reactive controller's
 * trajectory generation from the task state to the target, or the shaped one; or slosh_mpc.h: the
 * MPC's, controller 2), then slosh_ctrl_step, then eq. 4.2 (q_ref = q + Ts qd + Ts^2 u / 2, qd_ref =
 * qd + Ts u). Controller 3 plays a stored plan and its stored stops instead (slosh_play.h: no
 * solve; an emergency stop event or the spill-safe stop takes the next stored stop).
 * Faults (docs/hil.md):
 *   - the session belongs to one peer: --peer, or the sender of the first valid state packet;
 *     datagrams from any other address are counted as foreign and ignored;
 *   - a datagram that fails to decode (length, magic, version, type, keying, checksum, HMAC tag,
 *     non-finite numbers, unknown flags, numbers beyond the bounds of slosh_hil_packet.h) is
 *     counted as malformed, by reason, and ignored;
 *   - a packet whose cycle was already answered is stale (late) or out of order: counted, not
 *     answered; RESYNC_AFTER such packets in a row with consecutive cycle numbers restart the cycle
 *     count at the last of them (a sequence jump or a restarted plant does not lock the target out).
 *     What it measured is still used (not a duplicate's): the prediction is re-based on a stale
 *     state (its joints advanced by the commands sent since), its camera frame is fused at its own
 *     time, and its joints tell the acceleration the robot really ran;
 *   - no state by grace_us after its expected arrival: the target answers the cycle from its
 *     own prediction (the last state advanced by its last command: eq. 4.2 for the joints, the
 *     plant_step Function for the liquid), flagged EXTRAPOLATED;
 *   - after stop_after such cycles in a row it replaces the target by the braking point of the
 *     predicted motion, so the trajectory generator brings the container to rest while the
 *     spill constraint of every step still holds (flag STOPPING); a fresh state resumes the
 *     motion to the real target;
 *   - when 24 of the last 32 cycles ran open loop (first answered from the prediction, unless the
 *     state then proved it right and there is no camera feedback; or the robot repeated its last
 *     command because the next came too late), or 8
 *     repeated a command, the spill-safe stop begins and holds the robot at rest until at most 8
 *     and 2 of the last 32 did and it is at rest (late_stops);
 *   - a step with no command within the task and joint limits that follows the orientation law
 *     (a container tilted by commands run from another state) is tried again with the law eased
 *     (ease_orientation), not answered by braking every joint at its limit;
 *   - with camera feedback the filter's clock is the plant's cycle count (a cycle answered twice is
 *     one period), and its input the acceleration the robot ran where the measured joints show it;
 *   - no command with a non-finite number is ever sent: such a command (and the prediction it
 *     would make) is replaced by joint braking, or by holding the last measured position, and
 *     the spill-safe stop begins (counted as guarded).
 * SIGINT or SIGTERM ends the loop; the counters go to stdout as one JSON line. With
 * --die-with-parent PID the target also ends when its parent PID does (prctl(PR_SET_PDEATHSIG)
 * on Linux, and getppid() polled in the loop everywhere).
 * The only allocation is the C library's stdio buffer at start-up; the loop allocates nothing.
 */
#define _POSIX_C_SOURCE 200809L

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif

#include "slosh_ctrl.h"
#include "slosh_ctrl_config.h"
#include "slosh_est.h"
#include "slosh_hil_packet.h"
#ifdef SLOSH_EGM /* slosh-egm: the same target speaking ABB's EGM (slosh_egm_codec.h, docs/egm.md) */
#include "slosh_egm_codec.h"
#define PROG "slosh-egm"
#define NREASONS SLOSH_EGM_NREASONS
#define REASON(i) slosh_egm_reason(i)
#define RX_BYTES SLOSH_EGM_MAX_BYTES
#else
#define PROG "slosh-hil-target"
#define NREASONS SLOSH_HIL_NREASONS
#define REASON(i) slosh_hil_reason(i)
#define RX_BYTES SLOSH_HIL_MAX_BYTES
#endif
#include "slosh_hmac.h"
#include "slosh_otg.h"
#include "slosh_ref.h"
#include "slosh_mpc.h"
#include "slosh_play.h"
#include "slosh_hil_target_gen.h"

#define NQ SLOSH_CTRL_NQ
#define SZ_ARG SLOSH_HIL_SZ_ARG
#define SZ_RES SLOSH_HIL_SZ_RES
#define SZ_IW SLOSH_HIL_SZ_IW
#define SZ_W SLOSH_HIL_SZ_W
#define PI 3.14159265358979323846
#define WN_ADAPT_LO 0.5 /* the adapted natural frequency's range, times the model's */
#define WN_ADAPT_HI 2.0
#define STOP_MARGIN 2.0 /* the stop decelerates at most at half the liquid's static limit g tan(alpha_lim) */
#define RESYNC_AFTER 3  /* rejected packets with consecutive cycle numbers that restart the cycle count */
#define EST_SETTLED 0.0087266462599716478 /* rad (0.5 deg): camera feedback holds the robot until the
                                            estimated amplitude's deviation is below this */
#define EST_GAP_MAX 25 /* cycles: a state this far ahead of the filter's cycle continues its timeline (the
                        * periods between are predicted); farther ahead or behind its history, a new one */
#define REF_RING 64    /* the references of the last cycles, reused when a cycle is answered again */
#define CMD_RING 64    /* the commands of the last cycles (the first sent for each), the measured joint states
                        * and the filter's inputs, for late states */
#define INPUT_TOL 1e-6 /* m/s^2: a container acceleration this close to the filter's input is the same */
#define LATE_ON 24     /* of the last 32 cycles, so many run open loop (first answered from the prediction, or
                        * the robot repeated its last command): the spill-safe stop begins */
#define LATE_OFF 8     /* ... and at most this many: it ends (with a state answered as it came) */
#define REPEAT_ON 8    /* of the last 32 cycles, so many commands the robot did not run (it repeated its last
                        * one): the spill-safe stop begins too; it ends with at most REPEAT_OFF */
#define REPEAT_OFF 2
#define REPEAT_TOL 1e-9 /* rad/s^2: a joint acceleration this close to the robot's previous one is a repeat */
#define PRED_TOL 1e-9   /* rad, rad/s: a measured joint state this close to the prediction was predicted right */
#define EASE_STEPS 3   /* the orientation law's gains eased 4x, 16x, then off, when the joints cannot follow it */

static volatile sig_atomic_t g_quit = 0;

static void on_signal(int sig)
{
    (void)sig;
    g_quit = 1;
}

#define HIL_MAX_WAYPOINTS 64 /* a task's goals after the first (config lines "waypoint") */
#define WP_TOL 1e-3            /* m: a waypoint is reached within this (slosh_toolkit.control.closed_loop.STOP_TOL) */
#define WP_SPEED 1e-3          /* m/s: at rest below this (STOP_SPEED) */
#define HIL_MAX_EVENTS 100     /* on-line events (config lines "event"; slosh_toolkit.control.events.MAX_EVENTS) */
#define EV_TARGET 0            /* an event's kind: a new target, */
#define EV_STOP 1              /* or an emergency stop */
#define EV_MOVING 1e-6         /* relative: an axis brakes when its speed exceeds this times the largest */
#define EV_BRAKE_MARGIN 1e-3   /* the braking point is planned for this fraction less deceleration */
#define HIL_MPC 2              /* the controller: the MPC's reference (slosh_mpc.h; config lines mpc, mpc_model) */
#define HIL_PLAY 3             /* or a stored plan and its stops, played (slosh_play.h; config lines play_*) */
#define PLAY_START_TOL 0.01    /* rad: a plan is played only from within this of its start on every joint */

typedef struct {
    double cfg[SLOSH_CTRL_NCFG];
    double prm[SLOSH_CTRL_NPRM];
    double target[4];
    long stop_after;     /* extrapolated cycles in a row before the stop */
    double grace_us;     /* wait beyond a state's expected arrival before extrapolating [us] */
    long long max_cycles; /* commands before exiting (0: until a signal) */
    int controller;      /* SLOSH_REF_REACTIVE, SLOSH_REF_SHAPED or HIL_MPC */
    double shaping[4];   /* rho, k_s, k_tail, max_delay (slosh_toolkit.control.shaping.ShapingConfig) */
    /* the MPC (HIL_MPC): MPCConfig.c_vector and AxisProblem.c_model */
    double mpc_cfg[SLOSH_MPC_NCFG], mpc_model[SLOSH_MPC_NMODEL];
    int have_mpc[2];
    int keep_reactive; /* the first motion's reference reactive whatever the shaping rule says */
    int have[3];
    /* a task's further goals: after wait s at rest at the current target, go to (x, y, z, oz0) */
    double waypoints[HIL_MAX_WAYPOINTS][5];
    int n_waypoints;
    /* on-line events (slosh_toolkit.control.events), by time: at [s], kind (EV_TARGET, EV_STOP), goal (4) */
    double events[HIL_MAX_EVENTS][6];
    int n_events;
    /* camera feedback: the filter's setup (slosh_est_init) and the limit's back-off */
    int camera;
    double est_setup[SLOSH_EST_NSETUP];
    double kappa;
    /* a played plan (HIL_PLAY): play_setup (kp, kd, q0), then play_row, play_stop and play_stop_row lines */
    int play_ready; /* play_setup came */
    int play_bad;   /* a play line the player refused (its line number) */
    double play_gain[NQ * (2 * NQ + 4)]; /* the tracking gain being read (play_gain_row lines) */
    int play_gain_rows;
    double play_gain_every;
    slosh_play play;
} hil_config;

typedef struct {
    unsigned long long received, accepted, malformed, stale, out_of_order, lost, extrapolated, stopping,
        resyncs, sent, send_errors, foreign, seq_resyncs, guarded, frames_applied, frames_refused, frames_unused,
        camera_datagrams, /* slosh-egm: the camera's frame datagrams */
        frames_late,      /* frames applied from states of cycles already answered (stale, out of order) */
        rebased,          /* stale states the prediction was re-based on */
        reinputs,         /* filter periods predicted again with the acceleration the robot really ran */
        late_stops,       /* spill-safe stops begun because the states came late (LATE_ON) */
        eased;            /* steps whose orientation law was eased so that the joints could follow it */
    long long est_settled_seq; /* camera feedback: the cycle the motion started at (-1: not yet) */
    unsigned long long malformed_by[NREASONS];
    long long compute_max_ns;
} hil_counters;

typedef struct {
    slosh_ctrl_mem ctrl;
    slosh_ref ref;      /* the controller's reference: reactive or shaped (slosh_ref.h) */
    slosh_mpc mpc;      /* or the MPC's (HIL_MPC; slosh_mpc.h): its DAQP workspace in the struct */
    slosh_otg otg_stop; /* the stop's gentler generator: a_stop = min(a_max, g tan(alpha_lim) / STOP_MARGIN) */
    hil_config cfg;
    double Ts;
    /* the state of the next cycle to answer: measured, or predicted */
    int have_state;
    unsigned long long next_seq;  /* cycle of (q, qd, dp) below */
    long long last_rx_seq;        /* highest cycle received (-1: none) */
    double q[NQ], qd[NQ], dp[4];
    double last_q[NQ];            /* joint positions of the last accepted state (the guard's hold) */
    double prev_angle[2];
    long long prev_angle_seq;
    unsigned long long t_ns;      /* plant time of the state */
    long missed;                  /* extrapolated cycles in a row */
    int stopping;
    uint32_t late_bits;           /* of the 32 cycles up to late_head, those the robot ran open loop, */
    uint32_t rep_bits;            /* and those it ran its previous command again */
    unsigned long long late_head;
    int late;                     /* the states come late: the stop holds until they come in time */
    double stop_goal[4];
    /* a task's waypoints: the next one to go to, and the cycles at rest at the current target */
    int wp_next;
    long settled_cycles;
    /* on-line events: the next one due, and the emergency stop's braking generator once one came */
    int ev_next;
    int ev_braking;
    slosh_otg otg_brake;
    /* the run of rejected packets with consecutive cycle numbers (sequence resynchronisation) */
    int run_len;
    uint32_t run_seq;
    uint64_t rx_bits; /* the cycles received: bit i is cycle last_rx_seq - i */
    double run_angle[2], run_prev_angle[2]; /* measured angles of the run's last two packets */
    int run_angle_ok, run_prev_ok;
    /* camera feedback: the target's filter, holding still until it has settled, the limit */
    slosh_est_mem est;
    int est_on, est_hold;
    double alpha_lim0, ref_lim;
    /* the filter's clock: its period k is the plant's cycle est_seq (once est_anchored); est_a the
     * container acceleration at the end of its last period (the input of periods nobody answered) */
    int est_anchored;
    unsigned long long est_seq;
    double est_a[3];
    /* the reference of the last REF_RING cycles (ref_tag: the cycle + 1, 0 empty); ref_next: the cycle
     * after the newest one made; a cycle answered again (resynchronisation) keeps its reference */
    unsigned long long ref_tag[REF_RING], ref_next;
    double ref_x[REF_RING][4], ref_v[REF_RING][4];
    /* the first command sent for each of the last CMD_RING cycles (cmd_tag: the cycle + 1, 0 empty) */
    unsigned long long cmd_tag[CMD_RING];
    double cmd_u[CMD_RING][NQ];
    /* the measured joint states of the last cycles (meas_tag: the cycle + 1), and the container
     * acceleration the filter predicted each cycle with (est_tag, est_in: start, end) */
    unsigned long long meas_tag[CMD_RING], est_tag[CMD_RING];
    double meas_q[CMD_RING][NQ], meas_qd[CMD_RING][NQ], est_in[CMD_RING][6];
    /* the predicted joint state each of the last cycles was first answered from (pred_tag: the cycle + 1) */
    unsigned long long pred_tag[CMD_RING];
    double pred_q[CMD_RING][NQ], pred_qd[CMD_RING][NQ];
    /* a played plan: its cycle (the cycles since the first state, through renumberings) */
    long play_k;
    long long play_seq;           /* the cycle number play_k was for (-1: none yet) */
    int play_stop;                /* an emergency stop was asked for (an event, or the spill-safe stop) */
    int play_liquid_fresh;        /* the liquid of (q, qd, dp) was measured: a state or angles, not a prediction */
    double play_off;              /* rad: the first state's largest joint distance from the plan's start, when
                                   * beyond PLAY_START_TOL (the plan is then not played: the robot is braked) */
    /* the shared key (--key-file) */
    int keyed;
    /* --log FILE: one record of LOG_DOUBLES doubles per answered cycle (docs/egm.md) */
    FILE *log;
    slosh_hmac_key key;
    /* CasADi work */
    const double *arg[SZ_ARG];
    double *res[SZ_RES];
    long long iw[SZ_IW];
    double w[SZ_W];
} hil_target;

static long long now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000000LL + (long long)ts.tv_nsec;
}

/* ---------------------------------------------------------------- configuration file */

static int read_numbers(char *s, double *x, int n)
{
    int i;
    char *end;
    for (i = 0; i < n; i++) {
        x[i] = strtod(s, &end);
        if (end == s)
            return 0;
        s = end;
    }
    while (*s == ' ' || *s == '\t' || *s == '\r' || *s == '\n')
        s++;
    return *s == '\0';
}

/* Lines "key numbers...": cfg (SLOSH_CTRL_NCFG), prm (3), target (4), stop_after, grace_us,
 * max_cycles; '#' starts a comment. A played plan (controller 3): play_setup (kp, kd, q0: 2 + NQ)
 * after cfg, its play_row lines (NQ each), then per stored stop play_stop (k0, rows) and its rows
 * play_stop_row (NQ each); with liquid tracking then play_liquid (4 each, rows + 1 of them) and per
 * gain its NQ rows play_gain_row (every, then 2 NQ + 4 numbers). Returns 0, or 2 with a message on
 * stderr. */
static int load_config(const char *path, hil_config *c)
{
    char line[4096];
    int lineno = 0;
    FILE *f = fopen(path, "r");
    memset(c, 0, sizeof *c);
    c->stop_after = 25;
    c->grace_us = 1000.0;
    c->kappa = 2.0;
    c->controller = SLOSH_CTRL_DEFAULT_CONTROLLER; /* slosh codegen --controller */
    {
        const double shaping[4] = SLOSH_CTRL_DEFAULT_SHAPING;
        memcpy(c->shaping, shaping, sizeof shaping);
    }
    if (!f) {
        fprintf(stderr, PROG ": cannot open config %s: %s\n", path, strerror(errno));
        return 2;
    }
    while (fgets(line, sizeof line, f)) {
        char key[32];
        int used = 0, ok = 1;
        double v;
        lineno++;
        if (line[0] == '#' || line[0] == '\n' || line[0] == '\0')
            continue;
        if (sscanf(line, "%31s%n", key, &used) != 1)
            continue;
        if (strcmp(key, "cfg") == 0) {
            ok = read_numbers(line + used, c->cfg, SLOSH_CTRL_NCFG);
            c->have[0] = ok;
        } else if (strcmp(key, "prm") == 0) {
            ok = read_numbers(line + used, c->prm, SLOSH_CTRL_NPRM);
            c->have[1] = ok;
        } else if (strcmp(key, "target") == 0) {
            ok = read_numbers(line + used, c->target, 4);
            c->have[2] = ok;
        } else if (strcmp(key, "stop_after") == 0) {
            ok = read_numbers(line + used, &v, 1) && v >= 1 && v <= 1e6;
            c->stop_after = (long)v;
        } else if (strcmp(key, "grace_us") == 0) {
            ok = read_numbers(line + used, &v, 1) && v >= 0 && v <= 1e6;
            c->grace_us = v;
        } else if (strcmp(key, "controller") == 0) {
            ok = read_numbers(line + used, &v, 1) &&
                 (v == SLOSH_REF_REACTIVE || v == SLOSH_REF_SHAPED || v == HIL_MPC || v == HIL_PLAY);
            c->controller = (int)v;
        } else if (strcmp(key, "keep_reactive") == 0) {
            ok = read_numbers(line + used, &v, 1) && (v == 0 || v == 1);
            c->keep_reactive = (int)v;
        } else if (strcmp(key, "mpc") == 0) {
            ok = read_numbers(line + used, c->mpc_cfg, SLOSH_MPC_NCFG);
            c->have_mpc[0] = ok;
        } else if (strcmp(key, "mpc_model") == 0) {
            ok = read_numbers(line + used, c->mpc_model, SLOSH_MPC_NMODEL);
            c->have_mpc[1] = ok;
        } else if (strcmp(key, "shaping") == 0) {
            ok = read_numbers(line + used, c->shaping, 4);
        } else if (strcmp(key, "waypoint") == 0) {
            ok = c->n_waypoints < HIL_MAX_WAYPOINTS && read_numbers(line + used, c->waypoints[c->n_waypoints], 5) &&
                 c->waypoints[c->n_waypoints][4] >= 0 && c->waypoints[c->n_waypoints][4] <= 3600;
            c->n_waypoints += ok;
        } else if (strcmp(key, "event") == 0) {
            double *e = c->events[c->n_events < HIL_MAX_EVENTS ? c->n_events : 0];
            ok = c->n_events < HIL_MAX_EVENTS && read_numbers(line + used, e, 6) && e[0] >= 0 && e[0] <= 3600 &&
                 (e[1] == EV_TARGET || e[1] == EV_STOP) && isfinite(e[2]) && isfinite(e[3]) && isfinite(e[4]) &&
                 isfinite(e[5]) && (c->n_events == 0 || e[0] >= c->events[c->n_events - 1][0]);
            c->n_events += ok;
        } else if (strcmp(key, "estimator") == 0) {
            ok = read_numbers(line + used, c->est_setup, SLOSH_EST_NSETUP);
            c->camera = ok;
        } else if (strcmp(key, "kappa") == 0) {
            ok = read_numbers(line + used, &v, 1) && v >= 0 && v <= 10;
            c->kappa = v;
        } else if (strcmp(key, "play_setup") == 0) {
            double g[2 + NQ], qdd[NQ];
            int i;
            ok = c->have[0] && read_numbers(line + used, g, 2 + NQ);
            for (i = 0; ok && i < NQ; i++)
                qdd[i] = c->cfg[SLOSH_CTRL_CFG_QDD_MAX + i];
            ok = ok && slosh_play_init(&c->play, NQ, c->cfg[SLOSH_CTRL_CFG_TS], g[0], g[1], qdd, g + 2) == SLOSH_PLAY_OK;
            c->play_ready = ok;
        } else if (strcmp(key, "play_row") == 0 || strcmp(key, "play_stop_row") == 0) {
            double u[NQ];
            ok = c->play_ready && read_numbers(line + used, u, NQ) &&
                 (key[5] == 'r' ? slosh_play_add_row(&c->play, u) : slosh_play_add_stop_row(&c->play, u)) == SLOSH_PLAY_OK;
        } else if (strcmp(key, "play_liquid") == 0) {
            double a[4];
            ok = c->play_ready && read_numbers(line + used, a, 4) && slosh_play_add_liquid(&c->play, a) == SLOSH_PLAY_OK;
        } else if (strcmp(key, "play_gain_row") == 0) {
            double a[1 + 2 * NQ + 4];
            ok = c->play_ready && read_numbers(line + used, a, 1 + 2 * NQ + 4) && a[0] >= 1 && a[0] < 1e9 &&
                 a[0] == floor(a[0]) && (c->play_gain_rows == 0 || a[0] == c->play_gain_every);
            if (ok) {
                c->play_gain_every = a[0]; /* every row of one gain gives the same spacing */
                memcpy(c->play_gain + c->play_gain_rows * (2 * NQ + 4), a + 1, (2 * NQ + 4) * sizeof a[0]);
                if (++c->play_gain_rows == NQ) {
                    c->play_gain_rows = 0;
                    ok = slosh_play_add_gain(&c->play, (long)a[0], c->play_gain) == SLOSH_PLAY_OK;
                }
            }
        } else if (strcmp(key, "play_stop") == 0) {
            double a[2];
            ok = c->play_ready && read_numbers(line + used, a, 2) && a[0] >= 0 && a[0] < 1e9 && a[1] >= 1 && a[1] < 1e9 &&
                 a[0] == floor(a[0]) && a[1] == floor(a[1]) &&
                 slosh_play_add_stop(&c->play, (long)a[0], (long)a[1]) == SLOSH_PLAY_OK;
        } else if (strcmp(key, "max_cycles") == 0) {
            ok = read_numbers(line + used, &v, 1) && v >= 0 && v <= 1e12;
            c->max_cycles = (long long)v;
        } else {
            fprintf(stderr, PROG ": %s:%d: unknown key %s\n", path, lineno, key);
            fclose(f);
            return 2;
        }
        if (!ok) {
            fprintf(stderr, PROG ": %s:%d: bad value of %s\n", path, lineno, key);
            fclose(f);
            return 2;
        }
    }
    fclose(f);
    if (!c->have[0] || !c->have[1] || !c->have[2]) {
        fprintf(stderr, PROG ": %s: needs the lines cfg (%d numbers), prm (%d) and target (4)\n", path,
                SLOSH_CTRL_NCFG, SLOSH_CTRL_NPRM);
        return 2;
    }
    if (c->controller == HIL_PLAY) {
        int i;
        if (!c->play_ready || c->play_gain_rows != 0 || slosh_play_finish(&c->play) != SLOSH_PLAY_OK) {
            fprintf(stderr, PROG ": %s: the play controller needs play_setup after cfg, the plan's play_row lines, "
                            "each play_stop followed by its play_stop_row lines, and for liquid tracking a "
                            "play_liquid line per sample and every gain's play_gain_row lines\n", path);
            return 2;
        }
        for (i = 0; i < c->n_events; i++)
            if ((int)c->events[i][1] != EV_STOP) {
                fprintf(stderr, PROG ": %s: a played plan takes emergency stops, not new targets (event %d)\n", path,
                        i + 1);
                return 2;
            }
        if (c->n_waypoints > 0) {
            fprintf(stderr, PROG ": %s: a played plan has its waypoints in it (no waypoint lines)\n", path);
            return 2;
        }
    }
    if (c->controller == HIL_MPC && !(c->have_mpc[0] && c->have_mpc[1])) {
        fprintf(stderr, PROG ": %s: the mpc controller needs the lines mpc (%d numbers) and mpc_model (%d)\n", path,
                SLOSH_MPC_NCFG, SLOSH_MPC_NMODEL);
        return 2;
    }
    return 0;
}

/* ---------------------------------------------------------------- the control step */

/* The joint state with tiny magnitudes flushed (SLOSH_CTRL_FLUSH_BELOW, as the step does), so that
 * subnormal inputs cannot slow the kinematics down. */
static int task_state(hil_target *h, const double q[NQ], const double qd[NQ], double x[6], double v[6])
{
    double qf[NQ], qdf[NQ];
    int i;
    for (i = 0; i < NQ; i++) {
        qf[i] = fabs(q[i]) < SLOSH_CTRL_FLUSH_BELOW ? copysign(0.0, q[i]) : q[i];
        qdf[i] = fabs(qd[i]) < SLOSH_CTRL_FLUSH_BELOW ? copysign(0.0, qd[i]) : qd[i];
    }
    h->arg[0] = qf;
    h->arg[1] = qdf;
    h->res[0] = x;
    h->res[1] = v;
    return SLOSH_HIL_TASK_FN(h->arg, h->res, h->iw, h->w, 0);
}

/* Camera feedback: the filter's period of the plant's cycle seq (its clock: period est.k is cycle
 * est_seq): the current one, or an earlier one still in its history; -1 for any other cycle, and
 * before the clock is anchored. */
static long est_period(const hil_target *h, unsigned long long seq)
{
    long long back = (long long)h->est_seq - (long long)seq;
    if (!h->est_on || !h->est_anchored || back < 0 || back >= (long long)h->est.count)
        return -1;
    return h->est.k - (long)back;
}

/* Camera feedback: the filter's clock follows the plant's cycles, not the target's answers (a cycle
 * answered twice, after a sequence resynchronisation, is one period of the liquid). A cycle up to
 * EST_GAP_MAX ahead of est_seq (states lost before the target answered them) is reached by predicting
 * the periods between with the last input (the robot repeats its last command); a cycle farther
 * ahead, or older than the history, starts a new timeline at the current period; a cycle within the
 * history is left alone (its estimate is that period's). */
static void est_follow(hil_target *h, unsigned long long seq)
{
    long long ahead = (long long)seq - (long long)h->est_seq;
    if (!h->est_on)
        return;
    if (!h->est_anchored || ahead > EST_GAP_MAX || -ahead >= (long long)h->est.count) {
        h->est_seq = seq;
        h->est_anchored = 1;
        return;
    }
    for (; ahead > 0; ahead--) {
        slosh_est_predict(&h->est, h->est_a, h->est_a);
        h->est_seq++;
    }
}

/* Camera feedback: the liquid the step uses is the filter's estimate for the cycle it answers. */
static void est_to_dp(hil_target *h)
{
    double x[SLOSH_EST_NX];
    long k = est_period(h, h->next_seq);
    if (k < 0 || !slosh_est_state_at(&h->est, k, x))
        slosh_est_state(&h->est, x, NULL);
    memcpy(h->dp, x, sizeof h->dp);
}

/* Camera feedback: the limit lowered by kappa standard deviations of the estimated amplitude
 * (slosh_toolkit.control.feedback.LiquidFeedback.margin), at least 0 (then only the calmest command). */
static double backed_off_limit(const hil_target *h)
{
    double lim = h->alpha_lim0 - h->cfg.kappa * slosh_est_amplitude_std(&h->est);
    return lim > 0.0 ? lim : 0.0;
}

/* Camera feedback with the frequency estimated: the step predicts with the model's natural frequency
 * moved towards the estimate as far as its deviation says it differs (positive-part shrinkage at two
 * deviations, slosh_toolkit.control.feedback.LiquidFeedback.wn_for_control), held within WN_ADAPT_LO..HI
 * times the model's (slosh_toolkit.control.controller.WN_ADAPT_RANGE). */
static void adapt_wn(hil_target *h)
{
    const int n = h->est.nx;
    double w0 = h->cfg.prm[SLOSH_CTRL_PRM_WN], d, sw2, w;
    if (n < 5)
        return;
    d = h->est.x[4] - w0;
    sw2 = h->est.P[4 * n + 4] > 0.0 ? h->est.P[4 * n + 4] : 0.0;
    w = (d != 0.0 && isfinite(d) && d * d > 4.0 * sw2) ? w0 + d * (1.0 - 4.0 * sw2 / (d * d)) : w0;
    if (!(w >= WN_ADAPT_LO * w0))
        w = WN_ADAPT_LO * w0;
    if (w > WN_ADAPT_HI * w0)
        w = WN_ADAPT_HI * w0;
    h->ctrl.prm[SLOSH_CTRL_PRM_WN] = w;
}

/* The liquid's deviation dp (4) one cycle on from the joint state (q, qd) under the joint acceleration u
 * (plant_step), into dp_next (may be dp; left as it is unless the step is finite: returns 1 then), and
 * the container acceleration at the start, xdd (6). */
static int liquid_step(hil_target *h, const double dp[4], const double q[NQ], const double qd[NQ],
                       const double u[NQ], double dp_next[4], double xdd[6])
{
    double p[4], p_next[4];
    p[0] = dp[0] + PI / 2;
    p[1] = dp[1];
    p[2] = dp[2];
    p[3] = dp[3];
    h->arg[0] = p;
    h->arg[1] = q;
    h->arg[2] = qd;
    h->arg[3] = u;
    h->arg[4] = h->cfg.prm;
    h->arg[5] = &h->Ts;
    h->res[0] = p_next;
    h->res[1] = xdd;
    if (SLOSH_HIL_PLANT_FN(h->arg, h->res, h->iw, h->w, 0) != 0 || !isfinite(p_next[0]) || !isfinite(p_next[1]) ||
        !isfinite(p_next[2]) || !isfinite(p_next[3]))
        return 0;
    dp_next[0] = p_next[0] - PI / 2;
    dp_next[1] = p_next[1];
    dp_next[2] = p_next[2];
    dp_next[3] = p_next[3];
    return 1;
}

/* Advance the prediction by the command: eq. 4.2 for the joints, plant_step for the liquid; and with
 * camera feedback the filter, if the cycle answered is its current period (est_seq: not a cycle
 * answered again, whose period the filter has predicted with the command the robot got first). */
static void predict(hil_target *h, const double u[NQ], const double q_ref[NQ], const double qd_ref[NQ])
{
    double xdd[6], dp0[4];
    int i;
    memcpy(dp0, h->dp, sizeof dp0);
    (void)liquid_step(h, dp0, h->q, h->qd, u, h->dp, xdd);
    if (h->est_on && h->est_anchored && h->est_seq == h->next_seq) {
        /* the filter's prediction: the container acceleration from the cycle's start to its end, as the
         * simulator's (slosh_toolkit.control.feedback.LiquidFeedback.advance) */
        double p[4], p_end[4], xdd_end[6];
        p[0] = dp0[0] + PI / 2;
        p[1] = dp0[1];
        p[2] = dp0[2];
        p[3] = dp0[3];
        h->arg[0] = p;
        h->arg[1] = q_ref;
        h->arg[2] = qd_ref;
        h->arg[3] = u;
        h->arg[4] = h->cfg.prm;
        h->arg[5] = &h->Ts;
        h->res[0] = p_end;
        h->res[1] = xdd_end;
        if (SLOSH_HIL_PLANT_FN(h->arg, h->res, h->iw, h->w, 0) != 0)
            memcpy(xdd_end, xdd, sizeof xdd_end);
        slosh_est_predict(&h->est, xdd, xdd_end);
        memcpy(h->est_a, xdd_end, sizeof h->est_a);
        {
            int slot = (int)(h->next_seq % CMD_RING);
            h->est_tag[slot] = h->next_seq + 1;
            memcpy(h->est_in[slot], xdd, 3 * sizeof(double));
            memcpy(h->est_in[slot] + 3, xdd_end, 3 * sizeof(double));
        }
        h->est_seq++;
    }
    for (i = 0; i < NQ; i++) {
        h->q[i] = q_ref[i];
        h->qd[i] = qd_ref[i];
    }
}

/* The braking point of the predicted motion at the stop's deceleration: x + v |v| / (2 a_stop) per
 * task axis, renewed every cycle of the stop, so that the stop's plan is always to brake at
 * once, no harder than the liquid tolerates with a margin. (A fixed point, or a time-optimal
 * plan to a nearer one, demands braking the spill constraint cannot always follow while the
 * liquid swings; the robot then overshoots and has to come back.) */
static void set_stop_goal(hil_target *h)
{
    double x[6], v[6];
    int i;
    if (task_state(h, h->q, h->qd, x, v) != 0)
        return;
    for (i = 0; i < 4; i++) {
        double g = x[i] + v[i] * fabs(v[i]) / (2 * h->otg_stop.a_max[i]);
        h->stop_goal[i] = isfinite(g) ? g : h->cfg.target[i];
    }
    h->stop_goal[3] = h->cfg.target[3] + remainder(h->stop_goal[3] - h->cfg.target[3], 2 * PI);
}

/* The reference generator towards h->cfg.target (slosh_ref.h), shaped for the natural frequency
 * the step predicts with (adapt_wn); 0 or SLOSH_REF_* of the init. With the MPC, a new goal for it
 * (slosh_mpc_retarget; its generator set up as the reactive one, unused). */
static int init_reference(hil_target *h)
{
    const double *c = h->cfg.cfg, *p = h->ctrl.prm;
    if (h->cfg.controller == HIL_MPC)
        slosh_mpc_retarget(&h->mpc);
    return slosh_ref_init(&h->ref, h->cfg.controller >= HIL_MPC ? SLOSH_REF_REACTIVE : h->cfg.controller, h->Ts, c + SLOSH_CTRL_CFG_XD_MAX, c + SLOSH_CTRL_CFG_XDD_MAX,
                          h->ref_lim, p[SLOSH_CTRL_PRM_WN], p[SLOSH_CTRL_PRM_XI], p[SLOSH_CTRL_PRM_G],
                          h->cfg.target, h->cfg.shaping, 1);
}

/* The references kept for cycles answered again are forgotten (a new plan starts). */
static void forget_references(hil_target *h)
{
    memset(h->ref_tag, 0, sizeof h->ref_tag);
    h->ref_next = 0;
}

/* The reference of the cycle next_seq: the one made for it before, if it is answered again (after a
 * sequence resynchronisation: the shaped reference advances one sample per cycle, not per answer),
 * else the generator's next (slosh_ref_update), kept for the cycle. */
static void reference(hil_target *h, const double x4[4], const double v[4], double xref[4], double xdref[4])
{
    unsigned long long c = h->next_seq;
    int slot = (int)(c % REF_RING);
    if (c < h->ref_next && h->ref_next - c <= REF_RING && h->ref_tag[slot] == c + 1) {
        memcpy(xref, h->ref_x[slot], 4 * sizeof(double));
        memcpy(xdref, h->ref_v[slot], 4 * sizeof(double));
        return;
    }
    if (h->cfg.controller == HIL_MPC) /* the limit the step holds (backed off with camera feedback) */
        (void)slosh_mpc_update(&h->mpc, x4, v, h->dp, h->ctrl.cfg[SLOSH_CTRL_CFG_ALPHA_LIM], h->cfg.target, xref,
                               xdref); /* finite: the target at rest on bad input */
    else
        slosh_ref_update(&h->ref, x4, v, xref, xdref); /* finite: the target at rest on bad input */
    h->ref_tag[slot] = c + 1;
    memcpy(h->ref_x[slot], xref, 4 * sizeof(double));
    memcpy(h->ref_v[slot], xdref, 4 * sizeof(double));
    h->ref_next = c + 1;
}

/* The reference from here on (a motion starts): with camera feedback planned for the lowered limit
 * (the full one where that leaves nothing, or where the generator refuses it: the start-up's). */
static void restart_reference(hil_target *h)
{
    forget_references(h);
    if (h->est_on) {
        double lim = backed_off_limit(h);
        h->ref_lim = lim > 0.0 ? lim : h->alpha_lim0;
    }
    if (init_reference(h) != SLOSH_REF_OK) {
        h->ref_lim = h->alpha_lim0;
        (void)init_reference(h); /* the same settings were accepted at start-up */
    }
}

/* An emergency stop (slosh_toolkit.control.controller.ReactiveController.stop): brake along the velocity v
 * (4) at the largest deceleration within the task limits and, horizontally, g tan(alpha_lim) / k_tail
 * (events.braking_limits), to where that braking ends (events.braking_point); a stop ends a task. */
static void event_stop(hil_target *h, const double x4[4], const double v[4])
{
    const double *c = h->cfg.cfg;
    const double lim = h->alpha_lim0, g = h->cfg.prm[SLOSH_CTRL_PRM_G];
    const double a_h = (isfinite(lim) && lim < PI / 2) ? g * tan(lim) / h->cfg.shaping[2] : (double)INFINITY;
    double a[4], big = 0.0, nrm = 0.0, s = (double)INFINITY, hh;
    int i;
    for (i = 0; i < 4; i++) {
        a[i] = c[SLOSH_CTRL_CFG_XDD_MAX + i];
        big = fabs(v[i]) > big ? fabs(v[i]) : big;
        nrm += v[i] * v[i];
    }
    nrm = sqrt(nrm);
    if (big > 0.0 && nrm > 0.0) {
        for (i = 0; i < 4; i++)
            if (fabs(v[i]) > EV_MOVING * big && a[i] / (fabs(v[i]) / nrm) < s)
                s = a[i] / (fabs(v[i]) / nrm);
        hh = hypot(fabs(v[0]) / nrm, fabs(v[1]) / nrm);
        if (hh > 0.0 && isfinite(a_h) && a_h / hh < s)
            s = a_h / hh;
        for (i = 0; i < 4; i++)
            if (fabs(v[i]) > EV_MOVING * big)
                a[i] = s * (fabs(v[i]) / nrm);
    }
    for (i = 0; i < 4; i++) {
        double goal = x4[i] + v[i] * fabs(v[i]) / (2.0 * (a[i] * (1.0 - EV_BRAKE_MARGIN)));
        h->cfg.target[i] = isfinite(goal) ? goal : x4[i];
    }
    if (slosh_otg_init(&h->otg_brake, h->Ts, c + SLOSH_CTRL_CFG_XD_MAX, a, 1) != 0)
        (void)slosh_otg_init(&h->otg_brake, h->Ts, c + SLOSH_CTRL_CFG_XD_MAX, c + SLOSH_CTRL_CFG_XDD_MAX, 1);
    h->ev_braking = h->cfg.controller != HIL_MPC; /* the MPC replans to the braking point itself */
    if (h->cfg.controller == HIL_MPC)
        slosh_mpc_retarget(&h->mpc);
    h->wp_next = h->cfg.n_waypoints;
    h->settled_cycles = -1;
    forget_references(h);
}

/* The on-line events due at the cycle answered (next_seq Ts >= at): a new target (the reference
 * replans from the actual state, with the shaped reference's tail while moving) or a stop.
 * Returns 1 if the target changed. */
static int apply_events(hil_target *h, const double x4[4], const double v[4])
{
    const double t = (double)h->next_seq * h->Ts;
    int changed = 0;
    while (h->ev_next < h->cfg.n_events && h->cfg.events[h->ev_next][0] <= t + 1e-9) {
        const double *e = h->cfg.events[h->ev_next++];
        changed = 1;
        if ((int)e[1] == EV_STOP) {
            event_stop(h, x4, v);
            continue;
        }
        memcpy(h->cfg.target, e + 2, 4 * sizeof(double));
        h->ev_braking = 0;
        restart_reference(h);
        slosh_ref_set_moving_start(&h->ref, 1);
    }
    return changed;
}

/* A task's waypoints: within WP_TOL of the target and slower than WP_SPEED for the next
 * waypoint's wait (at least one cycle more), the target becomes that waypoint. */
static void next_waypoint(hil_target *h, const double *x4, const double *v)
{
    double err = 0.0, speed = 0.0, wait;
    int i;
    if (h->stopping || h->wp_next >= h->cfg.n_waypoints)
        return;
    for (i = 0; i < 3; i++) {
        err += (x4[i] - h->cfg.target[i]) * (x4[i] - h->cfg.target[i]);
        speed += v[i] * v[i];
    }
    if (!(sqrt(err) <= WP_TOL && sqrt(speed) <= WP_SPEED)) {
        h->settled_cycles = -1;
        return;
    }
    h->settled_cycles++;
    wait = h->cfg.waypoints[h->wp_next][4];
    if ((double)h->settled_cycles * h->Ts < (wait > h->Ts ? wait : h->Ts) - 1e-9)
        return;
    memcpy(h->cfg.target, h->cfg.waypoints[h->wp_next], 4 * sizeof(double));
    h->wp_next++;
    h->settled_cycles = -1;
    restart_reference(h);
}

/* How far a step's status is from a command that keeps every limit and the spill constraint: 0 solved
 * or the calmest command (spill-infeasible), 1 the calmest within the joint limits only, 2 none. */
static int status_rank(int status)
{
    return status == SLOSH_CTRL_SOLVED || status == SLOSH_CTRL_SPILL_INFEASIBLE ? 0
           : status == SLOSH_CTRL_INFEASIBLE                                   ? 1
                                                                               : 2;
}

/* The step found no command within the task and joint limits that follows the orientation law from
 * this state (status INFEASIBLE, or BAD_DATA: not even within the joint limits). The robot has run
 * commands the target did not make for it (a late plant repeats its last one, or runs one answered
 * for the predicted state), and the container has tilted a little: the deadbeat law (kp = 1/Ts^2)
 * corrects any tilt within two cycles, which then asks more than the joints can. The step's answers,
 * braking every joint at its limit or the calmest command within the joint limits alone, tilt the
 * container further and shake the liquid, and once the robot is at rest tilted no step is feasible
 * again. So the step is tried with the law's gains eased, kp f^2 and kd f for f = 1/4, 1/16 and 0 (the
 * orientation's rate held for a cycle), each try the QCQP with the spill constraint, until one keeps
 * every limit; the least eased of the best tries is the command (the full law again next cycle). */
static void ease_orientation(hil_target *h, const double xref[4], const double xdref[4], slosh_hil_command *cmd,
                             slosh_ctrl_info *info, hil_counters *cnt)
{
    const double kp = h->ctrl.cfg[SLOSH_CTRL_CFG_KP_O], kd = h->ctrl.cfg[SLOSH_CTRL_CFG_KD_O];
    double f = 1.0, u[NQ], a[4];
    slosh_ctrl_info inf;
    int i, st, best = status_rank(cmd->status);
    for (i = 0; i < EASE_STEPS && best > 0; i++) {
        f = i + 1 < EASE_STEPS ? 0.25 * f : 0.0;
        h->ctrl.cfg[SLOSH_CTRL_CFG_KP_O] = kp * f * f;
        h->ctrl.cfg[SLOSH_CTRL_CFG_KD_O] = kd * f;
        st = slosh_ctrl_step(&h->ctrl, h->q, h->qd, h->dp, xref, xdref, u, a, &inf);
        if (status_rank(st) < best) {
            best = status_rank(st);
            cmd->status = st;
            memcpy(cmd->u, u, sizeof u);
            *info = inf;
        }
    }
    h->ctrl.cfg[SLOSH_CTRL_CFG_KP_O] = kp;
    h->ctrl.cfg[SLOSH_CTRL_CFG_KD_O] = kd;
    if (best == 0)
        cnt->eased++;
}

/* The joint braking of the step's BAD_DATA from h->qd: clip(-qd / Ts, -qdd_max, qdd_max), 0 where
 * -qd / Ts is not finite. */
static void joint_braking(const hil_target *h, double u[NQ])
{
    int i;
    for (i = 0; i < NQ; i++) {
        double a = h->cfg.cfg[SLOSH_CTRL_CFG_QDD_MAX + i], v = -h->qd[i] / h->Ts;
        if (!isfinite(v))
            v = 0.0;
        if (v > a)
            v = a;
        if (v < -a)
            v = -a;
        u[i] = v;
    }
}

/* A played plan's step (HIL_PLAY) from (h->q, h->qd): the plan's row, or its stop's, with the tracking
 * feedback (slosh_play.h). The player's cycle counts the cycles since the first state (a renumbering
 * of the plant's cycles is one more cycle). An emergency stop event due, or the spill-safe stop
 * (states missing or late, a command guarded), asks for the stop: the next stored stop (or the plan's
 * own rest), played to its end even when the states come back. A first state farther than
 * PLAY_START_TOL from the plan's start on some joint (or not finite) is not played from: the robot is
 * braked to rest where it is, for the whole session, and the distance reported (play_off_start_rad, and
 * one line on stderr). */
static void play_control(hil_target *h, slosh_hil_command *cmd)
{
    int i, mode;
    const long long seq = (long long)h->next_seq;
    if (h->play_seq < 0) {
        double off = 0.0;
        h->play_k = 0;
        for (i = 0; i < NQ; i++) {
            double d = fabs(h->q[i] - h->cfg.play.q0[i]);
            off = (d > off || !isfinite(d)) ? (isfinite(d) ? d : (double)INFINITY) : off;
        }
        if (!(off <= PLAY_START_TOL)) {
            h->play_off = off;
            fprintf(stderr, PROG ": the robot is %.3g rad from the plan's start (at most %g): not playing it, "
                            "braking to rest\n", off, PLAY_START_TOL);
        }
    } else if (seq > h->play_seq)
        h->play_k += (long)(seq - h->play_seq);
    else if (seq < h->play_seq && h->play_seq - seq < SLOSH_PLAY_BACK && h->play_k >= h->play_seq - seq)
        h->play_k -= (long)(h->play_seq - seq); /* a cycle of this timeline answered again (a resynchronisation
                                                 * to a late state): the plan's row of that cycle, not the next */
    else if (seq < h->play_seq)
        h->play_k += 1; /* a new timeline (the numbering restarted): the next row */
    h->play_seq = seq;
    while (h->ev_next < h->cfg.n_events && h->cfg.events[h->ev_next][0] <= (double)h->play_k * h->Ts + 1e-9) {
        h->ev_next++; /* every event of a played plan is a stop (load_config) */
        h->play_stop = 1;
    }
    if (h->stopping)
        h->play_stop = 1;
    if (h->play_off > 0.0) { /* off the plan's start: the joint braking of BAD_DATA */
        joint_braking(h, cmd->u);
        cmd->status = SLOSH_CTRL_BAD_DATA;
        cmd->info = (uint32_t)SLOSH_CTRL_PATH_SAFE;
    } else {
        double p[4];
        const double *liq = NULL;
        if (h->play_liquid_fresh) { /* the liquid the state measured (the pendulum's state of plant_step) */
            p[0] = h->dp[0] + PI / 2;
            p[1] = h->dp[1];
            p[2] = h->dp[2];
            p[3] = h->dp[3];
            liq = p;
        }
        mode = slosh_play_step_liquid(&h->cfg.play, h->play_k, h->play_stop, h->q, h->qd, liq, cmd->u, NULL, NULL);
        cmd->status = SLOSH_CTRL_SOLVED;
        cmd->info = (uint32_t)(mode < 0 ? 0xFF : mode);
    }
    for (i = 0; i < NQ; i++) {
        cmd->q_ref[i] = h->q[i] + h->Ts * h->qd[i] + 0.5 * h->Ts * h->Ts * cmd->u[i];
        cmd->qd_ref[i] = h->qd[i] + h->Ts * cmd->u[i];
    }
}

/* One step from (h->q, h->qd, h->dp): fills the command's references, u and status. */
static void control(hil_target *h, slosh_hil_command *cmd, hil_counters *cnt)
{
    double x[6], v[6], x4[4], xref[4], xdref[4], a[4];
    const double *goal = h->stopping ? h->stop_goal : h->cfg.target;
    slosh_otg_out ref;
    slosh_ctrl_info info;
    int i, finite;
    if (h->cfg.controller == HIL_PLAY) {
        play_control(h, cmd);
        return;
    }
    finite = task_state(h, h->q, h->qd, x, v) == 0;
    if (h->stopping)
        set_stop_goal(h);
    for (i = 0; i < 4; i++) {
        x4[i] = x[i];
        finite = finite && isfinite(x[i]) && isfinite(v[i]);
    }
    x4[3] = h->cfg.target[3] + remainder(x4[3] - h->cfg.target[3], 2 * PI);
    if (finite) {
        if (apply_events(h, x4, v))
            x4[3] = h->cfg.target[3] + remainder(x4[3] - h->cfg.target[3], 2 * PI);
        next_waypoint(h, x4, v);
        x4[3] = h->cfg.target[3] + remainder(x4[3] - h->cfg.target[3], 2 * PI);
    }
    if (h->est_on) { /* camera feedback: hold still until the estimate has settled, then back off */
        adapt_wn(h);
        if (h->est_hold && slosh_est_amplitude_std(&h->est) <= EST_SETTLED) {
            h->est_hold = 0;
            cnt->est_settled_seq = (long long)h->next_seq;
            restart_reference(h);
        }
        /* the step reads its limit from its configuration each call */
        h->ctrl.cfg[SLOSH_CTRL_CFG_ALPHA_LIM] = h->est_hold ? h->alpha_lim0 : backed_off_limit(h);
    }
    if (finite && h->est_hold && !h->stopping) { /* at rest where it is */
        memcpy(xref, x4, sizeof xref);
        memset(xdref, 0, sizeof xdref);
    } else if (finite && !h->stopping && h->ev_braking &&
               slosh_otg_update(&h->otg_brake, x4, v, h->cfg.target, &ref) != SLOSH_OTG_BAD_INPUT) {
        memcpy(xref, ref.position, sizeof xref); /* an emergency stop's braking */
        memcpy(xdref, ref.velocity, sizeof xdref);
    } else if (finite && !h->stopping) {
        reference(h, x4, v, xref, xdref);
    } else if (finite && slosh_otg_update(&h->otg_stop, x4, v, goal, &ref) != SLOSH_OTG_BAD_INPUT) {
        memcpy(xref, ref.position, sizeof xref);
        memcpy(xdref, ref.velocity, sizeof xdref);
    } else {
        memcpy(xref, goal, sizeof xref);
        memset(xdref, 0, sizeof xdref);
    }
    cmd->status = slosh_ctrl_step(&h->ctrl, h->q, h->qd, h->dp, xref, xdref, cmd->u, a, &info);
    if (finite && (cmd->status == SLOSH_CTRL_INFEASIBLE || cmd->status == SLOSH_CTRL_BAD_DATA))
        ease_orientation(h, xref, xdref, cmd, &info, cnt);
    cmd->info = (uint32_t)(info.path & 0xFF) | ((uint32_t)(info.iterations & 0xFF) << 8);
    for (i = 0; i < NQ; i++) {
        cmd->q_ref[i] = h->q[i] + h->Ts * h->qd[i] + 0.5 * h->Ts * h->Ts * cmd->u[i];
        cmd->qd_ref[i] = h->qd[i] + h->Ts * cmd->u[i];
    }
}

/* The guard: a command with a non-finite number is never sent (nor made the prediction). It
 * becomes the joint braking of the step's BAD_DATA, clip(-qd / Ts, -qdd_max, qdd_max), from
 * (h->q, h->qd); if even that is not finite, holding the last measured position at rest. The
 * spill-safe stop begins, and a fresh state ends it. */
static void guard(hil_target *h, slosh_hil_command *cmd)
{
    int i, ok;
    joint_braking(h, cmd->u);
    for (i = 0; i < NQ; i++) {
        cmd->q_ref[i] = h->q[i] + h->Ts * h->qd[i] + 0.5 * h->Ts * h->Ts * cmd->u[i];
        cmd->qd_ref[i] = h->qd[i] + h->Ts * cmd->u[i];
    }
    ok = slosh_hil_command_finite(cmd);
    for (i = 0; i < NQ && !ok; i++) {
        cmd->u[i] = 0.0;
        cmd->q_ref[i] = h->last_q[i];
        cmd->qd_ref[i] = 0.0;
    }
    cmd->status = SLOSH_CTRL_BAD_DATA;
    cmd->info = (uint32_t)SLOSH_CTRL_PATH_SAFE;
    cmd->flags = (uint16_t)(cmd->flags | SLOSH_HIL_STOPPING);
    h->stopping = 1;
}

static void send_command(int sock, const struct sockaddr_in *to, const slosh_hmac_key *key, slosh_hil_command *cmd,
                         hil_counters *cnt)
{
#ifdef SLOSH_EGM
    unsigned char buf[SLOSH_EGM_MAX_BYTES];
    size_t n = slosh_egm_encode_sensor(cmd, (uint32_t)(cmd->t_ns / UINT64_C(1000000)), buf, sizeof buf);
    (void)key;
#else
    unsigned char buf[SLOSH_HIL_COMMAND_BYTES + SLOSH_HIL_TAG_BYTES];
    size_t n = slosh_hil_encode_command_keyed(cmd, key, buf); /* 0: not finite (the guard prevents it) */
#endif
    if (n > 0 && sendto(sock, buf, n, 0, (const struct sockaddr *)to, sizeof *to) == (ssize_t)n)
        cnt->sent++;
    else
        cnt->send_errors++;
}

/* A camera frame [dtheta, age s, dphi, present] for the filter, taken age s before the filter's period
 * k_state (the period of the state that carries it; -1: none, the frame is refused). Returns 1 if the
 * filter applied it. */
static int take_frame(hil_target *h, const double liquid[4], long k_state, hil_counters *cnt)
{
    const double z[2] = {liquid[0], liquid[2]};
    int applied = 0;
    if (liquid[3] != 1.0) {
        /* no frame this cycle */
    } else if (!h->est_on) {
        cnt->frames_unused++; /* no filter configured: the target's own prediction goes on */
    } else if (k_state >= 0 && slosh_est_measure(&h->est, (double)k_state * h->Ts - liquid[1], z)) {
        cnt->frames_applied++;
        applied = 1;
    } else {
        cnt->frames_refused++;
    }
    if (h->est_on)
        est_to_dp(h);
    return applied;
}

/* The cycles received (rx_bits, bit i: cycle last_rx_seq - i) after a packet of cycle seq (before
 * last_rx_seq moves up to it); returns RX_NEW, RX_AGAIN (a duplicate) or RX_FAR (more than 63 cycles
 * older than the newest: not known; a frame in it is not used unless it starts a new timeline). */
#define RX_NEW 0
#define RX_AGAIN 1
#define RX_FAR 2
static int mark_received(hil_target *h, uint32_t seq)
{
    long long back = h->last_rx_seq - (long long)seq;
    uint64_t bit;
    if (h->last_rx_seq < 0 || back < 0) { /* newer than any */
        h->rx_bits = (h->last_rx_seq < 0 || -back >= 64) ? 0 : h->rx_bits << (int)-back;
        h->rx_bits |= 1u;
        return RX_NEW;
    }
    if (back >= 64)
        return RX_FAR;
    bit = (uint64_t)1 << (int)back;
    if (h->rx_bits & bit)
        return RX_AGAIN;
    h->rx_bits |= bit;
    return RX_NEW;
}

#ifdef SLOSH_EGM
/* Over EGM the robot sends no liquid: a camera sends its frames to the same port as the HIL state
 * packets of docs/hil.md with flags 4 (their joints are not used), from any sender (docs/egm.md).
 * Returns 1 when the datagram was such a frame. */
static int camera_datagram(hil_target *h, const unsigned char *buf, size_t n, hil_counters *cnt)
{
    slosh_hil_state st;
    if (slosh_hil_decode_state(buf, n, &st) != SLOSH_HIL_OK || st.flags != SLOSH_HIL_LIQUID_FRAME)
        return 0;
    cnt->camera_datagrams++;
    take_frame(h, st.liquid, h->est_on ? h->est.k : -1, cnt); /* the camera's numbering is its own: now */
    return 1;
}
#endif

/* Camera feedback: the container acceleration the robot really had over cycle c, from its measured
 * joint states at c and c + 1 (the robot runs one joint acceleration per cycle, u = (qd_c+1 - qd_c) /
 * Ts, from (q_c, qd_c)), replaces the one the filter predicted that period with (from the command sent
 * for c at the state the target had then) where they differ: a late robot that repeats its last
 * command, or runs one answered for a predicted state, moves the liquid otherwise than the filter
 * thinks, and its frames alone do not undo that. Returns 1 if the filter's input changed. */
static int est_actual_input(hil_target *h, unsigned long long c)
{
    const int s0 = (int)(c % CMD_RING), s1 = (int)((c + 1) % CMD_RING);
    long k = est_period(h, c);
    double u[NQ], q1[NQ], a[6], xdd[6], xdd_end[6], dp[4];
    int i, differs;
    if (k < 0 || k >= h->est.k || h->meas_tag[s0] != c + 1 || h->meas_tag[s1] != c + 2 || h->est_tag[s0] != c + 1)
        return 0;
    for (i = 0; i < NQ; i++) {
        u[i] = (h->meas_qd[s1][i] - h->meas_qd[s0][i]) / h->Ts;
        q1[i] = h->meas_q[s0][i] + h->Ts * h->meas_qd[s0][i] + 0.5 * h->Ts * h->Ts * u[i];
    }
    memcpy(dp, h->dp, sizeof dp);
    if (!liquid_step(h, dp, h->meas_q[s0], h->meas_qd[s0], u, dp, xdd))
        return 0;
    memcpy(dp, h->dp, sizeof dp);
    if (!liquid_step(h, dp, q1, h->meas_qd[s1], u, dp, xdd_end))
        return 0;
    for (i = 0, differs = 0; i < 3; i++) {
        a[i] = xdd[i];
        a[3 + i] = xdd_end[i];
        differs |= !(fabs(a[i] - h->est_in[s0][i]) <= INPUT_TOL && fabs(a[3 + i] - h->est_in[s0][3 + i]) <= INPUT_TOL);
    }
    if (!differs || !slosh_est_reinput(&h->est, k, a, a + 3))
        return 0;
    memcpy(h->est_in[s0], a, sizeof a);
    return 1;
}

/* The joint acceleration the robot ran over cycle c, from its measured states at c and c + 1; 0 if
 * they are not both known. */
static int ran(const hil_target *h, unsigned long long c, double u[NQ])
{
    const int s0 = (int)(c % CMD_RING), s1 = (int)((c + 1) % CMD_RING);
    int i;
    if (h->meas_tag[s0] != c + 1 || h->meas_tag[s1] != c + 2)
        return 0;
    for (i = 0; i < NQ; i++)
        u[i] = (h->meas_qd[s1][i] - h->meas_qd[s0][i]) / h->Ts;
    return 1;
}

/* A command that came too late for the robot's cycle c: the robot ran its previous acceleration again
 * (to REPEAT_TOL), not the one first sent for c. Marked in late_bits. */
static void mark_repeat(hil_target *h, unsigned long long c)
{
    double u0[NQ], u1[NQ];
    const int slot = (int)(c % CMD_RING);
    long long back = (long long)h->late_head - (long long)c;
    int i, same = 1, told = 0;
    if (c == 0 || back < 0 || back >= 32 || h->cmd_tag[slot] != c + 1 || !ran(h, c - 1, u0) || !ran(h, c, u1))
        return;
    for (i = 0; i < NQ; i++) {
        same = same && fabs(u1[i] - u0[i]) <= REPEAT_TOL;
        told = told || fabs(h->cmd_u[slot][i] - u0[i]) > REPEAT_TOL;
    }
    if (same && told) {
        h->late_bits |= (uint32_t)1u << (int)back;
        h->rep_bits |= (uint32_t)1u << (int)back;
    }
}

/* A cycle first answered from the prediction ran closed loop after all when its measured state is the
 * predicted one (the robot had run every command as sent): its mark in late_bits is cleared. Not with
 * camera feedback: there the liquid the answer used was the filter's prediction without the frames
 * still on their way with the late states, whatever the joints did (measured: with the marks cleared,
 * 9 of 20 heavily overloaded runs at 7 deg went 0.1-1.9 deg beyond the limit). */
static void predicted_right(hil_target *h, const slosh_hil_state *s)
{
    const int slot = (int)(s->seq % CMD_RING);
    long long back = (long long)h->late_head - (long long)s->seq;
    int i;
    if (h->est_on || back < 0 || back >= 32 || h->pred_tag[slot] != (unsigned long long)s->seq + 1)
        return;
    for (i = 0; i < NQ; i++)
        if (!(fabs(s->q[i] - h->pred_q[slot][i]) <= PRED_TOL && fabs(s->qd[i] - h->pred_qd[slot][i]) <= PRED_TOL))
            return;
    h->late_bits &= ~((uint32_t)1u << (int)back);
}

/* A measured joint state of cycle seq (fresh or late): kept; its cycle checked against the prediction
 * it was answered from, the cycles before and after it for a repeated command, and with camera
 * feedback the filter's inputs corrected where the robot ran something else. */
static void measured(hil_target *h, const slosh_hil_state *s, hil_counters *cnt)
{
    const int slot = (int)(s->seq % CMD_RING);
    int i;
    for (i = 0; i < NQ; i++)
        if (!isfinite(s->qd[i]))
            return; /* no joint speed (EGM) */
    h->meas_tag[slot] = (unsigned long long)s->seq + 1;
    memcpy(h->meas_q[slot], s->q, sizeof h->meas_q[slot]);
    memcpy(h->meas_qd[slot], s->qd, sizeof h->meas_qd[slot]);
    predicted_right(h, s);
    if (s->seq > 0)
        mark_repeat(h, (unsigned long long)s->seq - 1);
    mark_repeat(h, s->seq);
    if (!h->est_on)
        return;
    if (s->seq > 0)
        cnt->reinputs += (unsigned long long)est_actual_input(h, (unsigned long long)s->seq - 1);
    cnt->reinputs += (unsigned long long)est_actual_input(h, s->seq);
}

/* The robot's predicted state is at rest (the container slower than WP_SPEED, its yaw than WP_SPEED rad/s). */
static int at_rest(hil_target *h)
{
    double x[6], v[6];
    if (task_state(h, h->q, h->qd, x, v) != 0)
        return 0;
    return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) <= WP_SPEED && fabs(v[3]) <= WP_SPEED;
}

/* The spill-safe stop ends: the motion starts again from here, the reference decides afresh (with
 * camera feedback planned again for the limit lowered as the estimate now says, as at the start). */
static void resume(hil_target *h, hil_counters *cnt)
{
    cnt->resyncs++;
    if (h->est_on && !h->est_hold)
        restart_reference(h);
    else
        slosh_ref_reset(&h->ref);
    forget_references(h);
    h->stopping = 0;
}

/* A stale state (its cycle s was answered from the prediction before it came): the robot's measured
 * state then, advanced by the commands sent for s, s+1, ..., next_seq - 1 (the first of each: the one
 * a late robot ran), replaces the prediction of cycle next_seq, which a robot that missed a command
 * (and repeated its last one) has left. The liquid too where the state carries it (flags 1); a camera
 * frame goes to the filter. Returns 1 if it did. */
static int rebase(hil_target *h, const slosh_hil_state *s)
{
    double q[NQ], qd[NQ], dp[4], xdd[6];
    unsigned long long c;
    int i, liquid = s->flags == SLOSH_HIL_LIQUID_STATE;
    if (!h->have_state || (unsigned long long)s->seq >= h->next_seq || h->next_seq - s->seq > CMD_RING)
        return 0;
    for (c = s->seq; c < h->next_seq; c++)
        if (h->cmd_tag[c % CMD_RING] != c + 1)
            return 0;
    for (i = 0; i < NQ; i++) {
        if (!isfinite(s->qd[i]))
            return 0; /* no joint speed (EGM): nothing to start from */
        q[i] = s->q[i];
        qd[i] = s->qd[i];
    }
    memcpy(dp, liquid ? s->liquid : h->dp, sizeof dp);
    for (c = s->seq; c < h->next_seq; c++) {
        const double *u = h->cmd_u[c % CMD_RING];
        if (liquid && !liquid_step(h, dp, q, qd, u, dp, xdd))
            return 0;
        for (i = 0; i < NQ; i++) {
            q[i] += h->Ts * qd[i] + 0.5 * h->Ts * h->Ts * u[i];
            qd[i] += h->Ts * u[i];
        }
    }
    for (i = 0; i < NQ; i++)
        if (!isfinite(q[i]) || !isfinite(qd[i]))
            return 0;
    memcpy(h->q, q, sizeof q);
    memcpy(h->qd, qd, sizeof qd);
    memcpy(h->last_q, s->q, sizeof h->last_q);
    if (liquid)
        memcpy(h->dp, dp, sizeof dp);
    return 1;
}

/* A state packet from the peer arrived: accept it, or count it as stale or out of order.
 * Sequence resynchronisation: a packet not newer than the newest received (out of order), or of
 * a cycle already answered from the prediction (stale), is rejected; RESYNC_AFTER rejected
 * packets in a row whose cycle numbers are consecutive among themselves (k, k+1, k+2 modulo
 * 2^32, no accepted packet between them) restart the cycle count: the last of them is accepted
 * as the first state of a new timeline (counted in seq_resyncs, not in lost) and answered. Only
 * the numbering restarts: the motion goes on (the reference keeps its plan; the robot is the
 * same). So a jump of the numbering (seq = 0xFFFFFFFF, a restarted plant, the wrap-around, a
 * plant whose states keep arriving after their cycle was answered from the prediction, e.g.
 * after its latency grew by more than grace_us) costs RESYNC_AFTER - 1 cycles, not the session. */
static int on_state(hil_target *h, const slosh_hil_state *s, hil_counters *cnt)
{
    int i, resync = 0;
    int behind = h->last_rx_seq >= 0 && (long long)s->seq <= h->last_rx_seq;
    int stale = !behind && h->have_state && (unsigned long long)s->seq < h->next_seq;
    int seen = mark_received(h, s->seq);
    if (!behind) {
        if (h->last_rx_seq >= 0)
            cnt->lost += (unsigned long long)((long long)s->seq - h->last_rx_seq - 1);
        h->last_rx_seq = (long long)s->seq;
    }
    if (behind || stale) {
        int follows = h->run_len > 0 && s->seq == (uint32_t)(h->run_seq + 1u);
        h->run_len = follows ? h->run_len + 1 : 1;
        h->run_seq = s->seq;
        h->run_prev_ok = follows && h->run_angle_ok;
        h->run_prev_angle[0] = h->run_angle[0];
        h->run_prev_angle[1] = h->run_angle[1];
        h->run_angle_ok = s->flags == SLOSH_HIL_LIQUID_ANGLE;
        h->run_angle[0] = s->liquid[0];
        h->run_angle[1] = s->liquid[2];
        if (h->run_len < RESYNC_AFTER) {
            if (behind)
                cnt->out_of_order++;
            else
                cnt->stale++; /* its cycle was answered from the prediction */
            /* still a measurement of the robot and the liquid at its time (unless a duplicate): its joint
             * state, its camera frame, and the prediction re-based on it */
            if (seen == RX_NEW)
                measured(h, s, cnt);
            if (s->flags == SLOSH_HIL_LIQUID_FRAME && seen == RX_NEW &&
                take_frame(h, s->liquid, est_period(h, s->seq), cnt))
                cnt->frames_late++;
            if (stale && rebase(h, s))
                cnt->rebased++;
            return 0;
        }
        resync = 1;
        cnt->seq_resyncs++;
        h->last_rx_seq = (long long)s->seq;
        h->rx_bits = 1u;
        if (!((unsigned long long)s->seq < h->next_seq && h->next_seq - s->seq <= CMD_RING)) {
            /* a new timeline: its cycles were never answered nor measured */
            memset(h->cmd_tag, 0, sizeof h->cmd_tag);
            memset(h->meas_tag, 0, sizeof h->meas_tag);
            memset(h->est_tag, 0, sizeof h->est_tag);
            memset(h->pred_tag, 0, sizeof h->pred_tag);
        }
    }
    h->run_len = 0;
    for (i = 0; i < NQ; i++) {
        h->q[i] = s->q[i];
        /* no joint speed in the state (EGM): the target's own, the prediction of its last command */
        h->qd[i] = isnan(s->qd[i]) ? (h->have_state ? h->qd[i] : 0.0) : s->qd[i];
        h->last_q[i] = s->q[i];
    }
    if (seen != RX_AGAIN) { /* the filter's clock to this cycle, then what the robot ran */
        est_follow(h, s->seq);
        measured(h, s, cnt);
    }
    h->play_liquid_fresh = s->flags == SLOSH_HIL_LIQUID_STATE || s->flags == SLOSH_HIL_LIQUID_ANGLE;
    if (s->flags == SLOSH_HIL_LIQUID_NONE) {
        /* no liquid in the state (EGM): the target's model, advanced by its commands from the measured joints */
    } else if (s->flags == SLOSH_HIL_LIQUID_STATE) {
        memcpy(h->dp, s->liquid, sizeof h->dp);
    } else if (s->flags == SLOSH_HIL_LIQUID_FRAME) { /* a frame for the filter (taken age s before its state) */
        if (seen != RX_AGAIN)
            take_frame(h, s->liquid, est_period(h, s->seq), cnt);
    } else { /* measured angles: rates by backward difference (after a resync: to the run's previous packet) */
        const double *prev = resync ? h->run_prev_angle : h->prev_angle;
        double dt = resync ? h->Ts : h->Ts * (double)((long long)s->seq - h->prev_angle_seq);
        int first = resync ? !h->run_prev_ok : h->prev_angle_seq < 0;
        h->dp[0] = s->liquid[0];
        h->dp[2] = s->liquid[2];
        h->dp[1] = first ? 0.0 : (s->liquid[0] - prev[0]) / dt;
        h->dp[3] = first ? 0.0 : (s->liquid[2] - prev[1]) / dt;
        h->prev_angle[0] = s->liquid[0];
        h->prev_angle[1] = s->liquid[2];
        h->prev_angle_seq = (long long)s->seq;
    }
    if (h->stopping && !h->late)
        resume(h, cnt);
    h->missed = 0;
    h->next_seq = s->seq;
    h->t_ns = s->t_ns;
    h->have_state = 1;
    cnt->accepted++;
    return 1;
}

/* Answer cycle next_seq from (q, qd, dp), then advance them by the command: afterwards they are
 * the prediction of cycle next_seq + 1, used if its state does not come. */
/* The cycle's record: seq, t [s], flags, status, compute [us], q, qd, u, q_ref, qd_ref, the liquid the
 * step used (dtheta, dtheta_dot, dphi, dphi_dot), native-endian doubles. */
#define LOG_DOUBLES (9 + 5 * NQ)
static void log_cycle(hil_target *h, const slosh_hil_command *cmd)
{
    double r[LOG_DOUBLES];
    int i, k = 0;
    r[k++] = (double)cmd->seq;
    r[k++] = (double)cmd->t_ns * 1e-9;
    r[k++] = (double)cmd->flags;
    r[k++] = (double)cmd->status;
    r[k++] = (double)cmd->compute_ns * 1e-3;
    for (i = 0; i < NQ; i++) {
        r[k + i] = h->q[i];
        r[k + NQ + i] = h->qd[i];
        r[k + 2 * NQ + i] = cmd->u[i];
        r[k + 3 * NQ + i] = cmd->q_ref[i];
        r[k + 4 * NQ + i] = cmd->qd_ref[i];
    }
    k += 5 * NQ;
    for (i = 0; i < 4; i++)
        r[k++] = h->dp[i];
    (void)fwrite(r, sizeof r, 1, h->log);
}

static void answer(hil_target *h, int sock, const struct sockaddr_in *peer, uint16_t flags, long long t_in,
                   hil_counters *cnt)
{
    slosh_hil_command cmd;
    const int slot = (int)(h->next_seq % CMD_RING);
    const int first = h->cmd_tag[slot] != h->next_seq + 1; /* not a cycle answered again */
    memset(&cmd, 0, sizeof cmd);
    cmd.seq = (uint32_t)h->next_seq;
    cmd.t_ns = h->t_ns;
    if (first) {
        /* States that keep coming after their cycles were answered from the prediction (unless they
         * prove it right: predicted_right), and commands that come too late for the robot's cycle (it repeats
         * its last one: mark_repeat), leave the robot running commands made for another state or for
         * another cycle: the loop runs open, and the liquid can leave the limit however the commands
         * are made. When LATE_ON of the last 32 cycles ran so (each counted until its state shows
         * otherwise), or REPEAT_ON repeated a command (each can add a degree of sloshing where the
         * spill constraint changes the command quickly), the target stops the robot, spill-safe, and
         * holds it at rest (where a repeated command is a command to stay) until at most LATE_OFF
         * and REPEAT_OFF did and it is at rest: the motion starts again from rest, shaped. */
        uint32_t b;
        int n = 0, r = 0;
        long long ahead = (long long)h->next_seq - (long long)h->late_head;
        h->late_bits = (ahead > 0 && ahead < 32) ? h->late_bits << (int)ahead : (ahead == 0 ? h->late_bits : 0u);
        h->rep_bits = (ahead > 0 && ahead < 32) ? h->rep_bits << (int)ahead : (ahead == 0 ? h->rep_bits : 0u);
        h->late_bits |= (flags & SLOSH_HIL_EXTRAPOLATED) ? 1u : 0u;
        h->late_head = h->next_seq;
        if (flags & SLOSH_HIL_EXTRAPOLATED) { /* its prediction, to check against the state when it comes */
            h->pred_tag[slot] = h->next_seq + 1;
            memcpy(h->pred_q[slot], h->q, sizeof h->pred_q[slot]);
            memcpy(h->pred_qd[slot], h->qd, sizeof h->pred_qd[slot]);
        }
        for (b = h->late_bits; b; b >>= 1)
            n += (int)(b & 1u);
        for (b = h->rep_bits; b; b >>= 1)
            r += (int)(b & 1u);
        if (!h->late && (n >= LATE_ON || r >= REPEAT_ON)) {
            h->late = 1;
            h->stopping = 1;
            cnt->late_stops++;
        } else if (h->late && n <= LATE_OFF && r <= REPEAT_OFF && at_rest(h)) {
            h->late = 0;
            if (h->stopping && h->missed == 0)
                resume(h, cnt);
        }
    }
    cmd.flags = (uint16_t)(flags | (h->stopping ? SLOSH_HIL_STOPPING : 0));
    if (h->est_on) { /* the filter's estimate for this cycle */
        est_follow(h, h->next_seq);
        est_to_dp(h);
    }
    control(h, &cmd, cnt);
    if (!slosh_hil_command_finite(&cmd)) {
        guard(h, &cmd);
        cnt->guarded++;
    }
    if (first) { /* the first command of the cycle: the one a late robot ran */
        h->cmd_tag[slot] = h->next_seq + 1;
        memcpy(h->cmd_u[slot], cmd.u, sizeof cmd.u);
    }
    cmd.compute_ns = (uint64_t)(now_ns() - t_in);
    if ((long long)cmd.compute_ns > cnt->compute_max_ns)
        cnt->compute_max_ns = (long long)cmd.compute_ns;
    send_command(sock, peer, h->keyed ? &h->key : NULL, &cmd, cnt);
    if (h->log)
        log_cycle(h, &cmd);
    predict(h, cmd.u, cmd.q_ref, cmd.qd_ref);
    h->next_seq++;
    h->t_ns += (uint64_t)(h->Ts * 1e9 + 0.5);
    if (h->est_on)
        est_to_dp(h);
}

static void print_counters(const hil_counters *c, const hil_target *h, int have_peer, const struct sockaddr_in *peer,
                           FILE *out)
{
    char addr[INET_ADDRSTRLEN] = "";
    int i;
    fprintf(out,
            "{\"received\": %llu, \"accepted\": %llu, \"malformed\": %llu, \"foreign\": %llu, \"stale\": %llu, "
            "\"out_of_order\": %llu, \"lost\": %llu, \"seq_resyncs\": %llu, \"extrapolated\": %llu, "
            "\"stopping\": %llu, \"resyncs\": %llu, \"guarded\": %llu, \"sent\": %llu, \"send_errors\": %llu, "
            "\"compute_max_ns\": %lld, \"frames_applied\": %llu, \"frames_refused\": %llu, "
            "\"frames_unused\": %llu, \"frames_late\": %llu, \"camera_datagrams\": %llu, \"est_settled_seq\": %lld, "
            "\"eased\": %llu, \"rebased\": %llu, \"reinputs\": %llu, \"late_stops\": %llu, \"mpc_failures\": %ld, "
            "\"mpc_cold_retries\": %ld, \"play_stop\": %ld, \"play_rest_cycle\": %ld, \"play_off_start_rad\": %.17g, "
            "\"keyed\": %s, "
            "\"peer\": ",
            c->received, c->accepted, c->malformed, c->foreign, c->stale, c->out_of_order, c->lost, c->seq_resyncs,
            c->extrapolated, c->stopping, c->resyncs, c->guarded, c->sent, c->send_errors, c->compute_max_ns,
            c->frames_applied, c->frames_refused, c->frames_unused, c->frames_late, c->camera_datagrams,
            c->est_settled_seq, c->eased, c->rebased, c->reinputs, c->late_stops, h->mpc.failures,
            h->mpc.cold_retries, h->cfg.controller == HIL_PLAY ? slosh_play_stop_taken(&h->cfg.play) : -1L,
            h->cfg.controller == HIL_PLAY ? slosh_play_rest_sample(&h->cfg.play) : -1L,
            isfinite(h->play_off) ? h->play_off : 1e300, h->keyed ? "true" : "false");
    if (have_peer && inet_ntop(AF_INET, &peer->sin_addr, addr, sizeof addr))
        fprintf(out, "\"%s:%u\"", addr, (unsigned)ntohs(peer->sin_port));
    else
        fprintf(out, "null");
    fprintf(out, ", \"malformed_by\": {");
    for (i = 1; i < NREASONS; i++)
        fprintf(out, "%s\"%s\": %llu", i > 1 ? ", " : "", REASON(i), c->malformed_by[i]);
    fprintf(out, "} }\n"); /* the space: two closing braces in a row would be a template placeholder */
    fflush(out);
}

static int usage(const char *prog)
{
    fprintf(stderr, "usage: %s --config FILE [--bind ADDR] [--port N] [--peer ADDR:PORT] [--key-file FILE] "
                    "[--die-with-parent PID] [--log FILE]\n"
                    "  the HIL target of slosh-toolkit: answers state packets with commands (docs/hil.md)\n"
                    "  --peer ADDR:PORT   accept packets from this address only (default: the first sender)\n"
                    "  --key-file FILE    shared key (every byte of FILE, %d to %d): HMAC-SHA256 keyed packets\n"
                    "  --die-with-parent PID  end when the parent process PID ends\n"
                    "  --log FILE         one record of doubles per answered cycle (docs/egm.md)\n",
            prog, SLOSH_HIL_KEY_MIN_BYTES, SLOSH_HIL_KEY_MAX_BYTES);
    return 2;
}

/* The shared key: every byte of the file, SLOSH_HIL_KEY_MIN_BYTES to SLOSH_HIL_KEY_MAX_BYTES. */
static int load_key(const char *path, slosh_hmac_key *key)
{
    unsigned char buf[SLOSH_HIL_KEY_MAX_BYTES + 1];
    size_t n;
    int bad;
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, PROG ": cannot open key file %s: %s\n", path, strerror(errno));
        return 2;
    }
    n = fread(buf, 1, sizeof buf, f);
    bad = ferror(f);
    fclose(f);
    if (bad || n < SLOSH_HIL_KEY_MIN_BYTES || n > SLOSH_HIL_KEY_MAX_BYTES) {
        fprintf(stderr, PROG ": key file %s: the key must have %d to %d bytes%s\n", path,
                SLOSH_HIL_KEY_MIN_BYTES, SLOSH_HIL_KEY_MAX_BYTES, bad ? " (read error)" : "");
        return 2;
    }
    slosh_hmac_init(key, buf, n);
    memset(buf, 0, sizeof buf);
    return 0;
}

/* "ADDR:PORT" (IPv4, port 1..65535) into *out; 0 or 2 with a message. */
static int parse_peer(const char *s, struct sockaddr_in *out)
{
    char host[INET_ADDRSTRLEN + 1];
    const char *colon = strrchr(s, ':');
    char *end;
    long port;
    size_t n = colon ? (size_t)(colon - s) : 0;
    memset(out, 0, sizeof *out);
    out->sin_family = AF_INET;
    if (!colon || n == 0 || n >= sizeof host)
        goto bad;
    memcpy(host, s, n);
    host[n] = '\0';
    port = strtol(colon + 1, &end, 10);
    if (colon[1] == '\0' || *end != '\0' || port < 1 || port > 65535 || inet_pton(AF_INET, host, &out->sin_addr) != 1)
        goto bad;
    out->sin_port = htons((unsigned short)port);
    return 0;
bad:
    fprintf(stderr, PROG ": --peer needs IPV4ADDR:PORT (port 1..65535), got %s\n", s);
    return 2;
}

static int same_peer(const struct sockaddr_in *a, const struct sockaddr_in *b)
{
    return a->sin_addr.s_addr == b->sin_addr.s_addr && a->sin_port == b->sin_port;
}

static hil_target g_target; /* one instance per process, the only global besides the signal flag */

int main(int argc, char **argv)
{
    const char *config = NULL, *bind_addr = "127.0.0.1", *key_file = NULL, *log_file = NULL;
    static char log_buf[1 << 16]; /* the log's stdio buffer: no allocation in the loop */
    long port = 0, parent = 0;
    int i, sock;
    struct sockaddr_in addr, peer;
    socklen_t alen = sizeof addr;
    int have_peer = 0;
    long long expected = 0; /* monotonic time the next state is due [ns] */
    hil_counters cnt;
    hil_target *h = &g_target;
    struct sigaction sa;

    memset(&peer, 0, sizeof peer);
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--config") == 0 && i + 1 < argc)
            config = argv[++i];
        else if (strcmp(argv[i], "--bind") == 0 && i + 1 < argc)
            bind_addr = argv[++i];
        else if (strcmp(argv[i], "--port") == 0 && i + 1 < argc) {
            char *end;
            port = strtol(argv[++i], &end, 10);
            if (argv[i][0] == '\0' || *end != '\0' || port < 0 || port > 65535) {
                fprintf(stderr, PROG ": --port must be 0..65535, got %s\n", argv[i]);
                return 2;
            }
        } else if (strcmp(argv[i], "--peer") == 0 && i + 1 < argc) {
            if (parse_peer(argv[++i], &peer) != 0)
                return 2;
            have_peer = 1;
        } else if (strcmp(argv[i], "--key-file") == 0 && i + 1 < argc)
            key_file = argv[++i];
        else if (strcmp(argv[i], "--log") == 0 && i + 1 < argc)
            log_file = argv[++i];
        else if (strcmp(argv[i], "--die-with-parent") == 0 && i + 1 < argc) {
            char *end;
            parent = strtol(argv[++i], &end, 10);
            if (argv[i][0] == '\0' || *end != '\0' || parent < 1) {
                fprintf(stderr, PROG ": --die-with-parent needs the parent's process id, got %s\n", argv[i]);
                return 2;
            }
        } else
            return usage(argv[0]);
    }
    if (!config)
        return usage(argv[0]);
    memset(h, 0, sizeof *h);
    memset(&cnt, 0, sizeof cnt);
    if (load_config(config, &h->cfg) != 0)
        return 2;
    if (log_file) {
        h->log = fopen(log_file, "wb");
        if (!h->log) {
            fprintf(stderr, PROG ": cannot write the log %s: %s\n", log_file, strerror(errno));
            return 2;
        }
        setvbuf(h->log, log_buf, _IOFBF, sizeof log_buf);
    }
#ifdef SLOSH_EGM
    if (key_file) {
        fprintf(stderr, PROG ": EGM datagrams are not keyed (no --key-file)\n");
        return 2;
    }
#endif
    if (key_file) {
        if (load_key(key_file, &h->key) != 0)
            return 2;
        h->keyed = 1;
    }
    h->Ts = h->cfg.cfg[SLOSH_CTRL_CFG_TS];
    h->alpha_lim0 = h->ref_lim = h->cfg.cfg[SLOSH_CTRL_CFG_ALPHA_LIM];
    if (!(h->Ts > 0 && h->Ts <= 1.0)) {
        fprintf(stderr, PROG ": %s: the cycle time (the first number of cfg) must be in (0, 1] s\n", config);
        return 2;
    }
    {
        /* a_liquid: no limit, the plain generator */
        double a_stop[4], lim = h->cfg.cfg[SLOSH_CTRL_CFG_ALPHA_LIM], a_liquid = HUGE_VAL;
        if (isfinite(lim) && lim > 0 && lim < PI / 2)
            a_liquid = h->cfg.prm[SLOSH_CTRL_PRM_G] * tan(lim) / STOP_MARGIN;
        for (i = 0; i < 4; i++)
            a_stop[i] = (i < 3 && a_liquid < h->cfg.cfg[SLOSH_CTRL_CFG_XDD_MAX + i]) ? a_liquid
                                                                            : h->cfg.cfg[SLOSH_CTRL_CFG_XDD_MAX + i];
        if ((h->cfg.controller == HIL_MPC &&
             slosh_mpc_init(&h->mpc, h->cfg.mpc_cfg, h->cfg.mpc_model, h->Ts, h->cfg.cfg + SLOSH_CTRL_CFG_XD_MAX,
                            h->cfg.cfg + SLOSH_CTRL_CFG_XDD_MAX) != SLOSH_MPC_OK) ||
            slosh_ctrl_init(&h->ctrl, h->cfg.cfg, h->cfg.prm) != SLOSH_CTRL_SOLVED ||
            slosh_otg_init(&h->otg_stop, h->Ts, h->cfg.cfg + SLOSH_CTRL_CFG_XD_MAX, a_stop, 1) != 0 ||
            init_reference(h) != SLOSH_REF_OK) {
            fprintf(stderr, PROG ": %s: the configuration or the parameters are not valid\n", config);
            return 2;
        }
        slosh_ref_keep_reactive(&h->ref, h->cfg.keep_reactive); /* the first motion (restarts follow the rule) */
    }
    h->last_rx_seq = -1;
    h->play_seq = -1;
    h->prev_angle_seq = -1;
    h->settled_cycles = -1;
    cnt.est_settled_seq = -1;
    if (h->cfg.camera) {
        if (slosh_est_init(&h->est, h->cfg.est_setup, SLOSH_EST_NSETUP) != 0) {
            fprintf(stderr, PROG ": %s: the estimator's setup is not valid\n", config);
            return 2;
        }
        h->est_on = 1;
        h->est_hold = 1;
        est_to_dp(h);
    }

    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons((unsigned short)port);
    if (inet_pton(AF_INET, bind_addr, &addr.sin_addr) != 1) {
        fprintf(stderr, PROG ": --bind needs an IPv4 address, got %s\n", bind_addr);
        return 2;
    }
    sock = socket(AF_INET, SOCK_DGRAM, 0);
    if (sock < 0 || bind(sock, (struct sockaddr *)&addr, sizeof addr) != 0 ||
        getsockname(sock, (struct sockaddr *)&addr, &alen) != 0) {
        fprintf(stderr, PROG ": cannot bind %s:%ld: %s\n", bind_addr, port, strerror(errno));
        return 1;
    }
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    if (parent > 0) {
#ifdef __linux__
        /* SIGTERM when the parent ends; then the parent is checked, for it may have ended before */
        if (prctl(PR_SET_PDEATHSIG, SIGTERM) != 0) {
            fprintf(stderr, PROG ": prctl(PR_SET_PDEATHSIG): %s\n", strerror(errno));
            return 1;
        }
#endif
        if ((long)getppid() != parent) {
            fprintf(stderr, PROG ": the parent process %ld is gone\n", parent);
            return 1;
        }
    }
    printf(PROG " listening on %s:%u\n", bind_addr, (unsigned)ntohs(addr.sin_port));
    fflush(stdout);

    while (!g_quit && (h->cfg.max_cycles == 0 || (long long)(cnt.sent + cnt.send_errors) < h->cfg.max_cycles)) {
        unsigned char buf[RX_BYTES + 1]; /* one more: a longer datagram shows as too long */
        slosh_hil_state st;
        fd_set rd;
        struct timeval tv;
        long long wait_ns = 100000000LL, t_in;
        int ready;
        if (parent > 0 && (long)getppid() != parent)
            break; /* the parent ended (where PR_SET_PDEATHSIG is not available, or it raced) */
        if (h->have_state && have_peer) {
            wait_ns = expected + (long long)(h->cfg.grace_us * 1e3) - now_ns();
            if (wait_ns < 0)
                wait_ns = 0;
        }
        FD_ZERO(&rd);
        FD_SET(sock, &rd);
        tv.tv_sec = (time_t)(wait_ns / 1000000000LL);
        tv.tv_usec = (suseconds_t)((wait_ns % 1000000000LL) / 1000);
        ready = select(sock + 1, &rd, NULL, NULL, &tv);
        if (ready < 0) {
            if (errno == EINTR)
                continue;
            fprintf(stderr, PROG ": select: %s\n", strerror(errno));
            break;
        }
        if (ready > 0) {
            socklen_t plen = sizeof(struct sockaddr_in);
            struct sockaddr_in from;
            ssize_t n;
            int e;
            memset(&from, 0, sizeof from);
            n = recvfrom(sock, buf, sizeof buf, 0, (struct sockaddr *)&from, &plen);
            t_in = now_ns();
            if (n < 0)
                continue;
            cnt.received++;
#ifdef SLOSH_EGM
            if (camera_datagram(h, buf, (size_t)n, &cnt))
                continue;
#endif
            if (have_peer && !same_peer(&from, &peer)) {
                cnt.foreign++; /* the session belongs to its peer */
                continue;
            }
#ifdef SLOSH_EGM
            e = slosh_egm_decode_robot(buf, (size_t)n, &st);
#else
            e = slosh_hil_decode_state_keyed(buf, (size_t)n, h->keyed ? &h->key : NULL, &st);
#endif
            if (e != SLOSH_HIL_OK) {
                cnt.malformed++;
                cnt.malformed_by[e]++;
                continue;
            }
            if (!have_peer) { /* the first valid state packet binds the session to its sender */
                peer = from;
                have_peer = 1;
            }
            if (!on_state(h, &st, &cnt))
                continue;
            answer(h, sock, &peer, 0, t_in, &cnt);
            expected = t_in + (long long)(h->Ts * 1e9);
        } else if (h->have_state && have_peer) {
            /* the state of cycle next_seq is late or lost: answer it from the prediction */
            h->missed++;
            cnt.extrapolated++;
            h->play_liquid_fresh = 0; /* the liquid is the prediction's (a tracking player holds its last error) */
            if (h->missed >= h->cfg.stop_after) {
                h->stopping = 1;
                cnt.stopping++;
            }
            answer(h, sock, &peer, (uint16_t)(SLOSH_HIL_EXTRAPOLATED | (h->stopping ? SLOSH_HIL_STOPPING : 0)),
                   now_ns(), &cnt);
            expected += (long long)(h->Ts * 1e9);
        }
    }
    close(sock);
    if (h->log && fclose(h->log) != 0)
        fprintf(stderr, PROG ": the log could not be written completely: %s\n", strerror(errno));
    print_counters(&cnt, h, have_peer, &peer, stdout);
    return 0;
}
