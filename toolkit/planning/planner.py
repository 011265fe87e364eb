"""Offline minimum-time planning with the spill constraint: one leg (``slosh plan``, docs/plan.md).

For a leg (a scenario's start to its target, or a task's waypoint to the next), the joint
trajectory of least duration ``T``, at rest at both ends, subject to

- the joint ranges, speed and acceleration limits (the controller's: the robot's ``limits`` and
  ``QCQPConfig.qdd_max``), and the container upright (``oy = pi/2``, ``oz1 = pi``);
- the nonlinear pendulum (eq. 4.9, :func:`slosh_toolkit.liquid.pendulum.pendulum_rhs`, the model of the
  simulator's plant) driven by the container's acceleration along the exact joint motion, with
  ``alpha <= alpha_lim`` throughout: ``sin(theta) cos(phi) >= cos(alpha_lim)`` (eq. 4.7, smooth;
  imposed as ``(1 - sin(theta) cos(phi)) / (1 - cos(alpha_lim)) <= 1``, rows of order one);
- a calm arrival: the free oscillation left at the end,
  ``dtheta^2 + (dtheta_dot / wn)^2 + dphi^2 + (dphi_dot / wn)^2 <= residual^2``, so that
  ``|alpha| <= residual`` from the arrival on.

Direct multiple shooting on ``N`` intervals with a constant joint acceleration ``u_k`` each
(the joints integrate exactly: eq. 4.2). The container's acceleration at the start, middle and
end of each interval, ``J(q) u + Jdot(q, qd) qd`` at the exact ``q(tau)``, is a variable ``A_k``
tied to the kinematics by an equality (lifting: the kinematics is differentiated once per
interval, not through the pendulum's integrator); inside the interval the pendulum sees its
quadratic interpolation and is integrated by RK4 steps of at most ``cfg.step``; the limit is
checked every ``cfg.check`` (inside a step on its cubic Hermite). The derivatives are assembled
from the interval blocks (:mod:`slosh_toolkit.planning.plan_nlp`).

1. Free final time ``T``, ``h = T / N``, solved by ipopt, warm-started from a controller's run
   (:func:`warm_from_run`) or a smooth joint-space guess.
2. The command grid (:func:`slosh_toolkit.planning.replay.command_grid`): ``K = ceil(T / Ts)``
   periods, each with the plan's average acceleration over it, the arrival corrected exactly (the
   joints are linear in the accelerations). The averaging moves the acceleration's jumps inside a period, which the liquid
   feels (about 0.3 % of the limit on the thesis scenarios): the plan is therefore solved
   ``margin`` below the limit, replayed through the simulator's plant (:func:`replay`), and solved
   again from its own optimum with the margin grown by the replay's excess when it still exceeds
   the limit (at most twice); it is accepted only when the replay holds the limit within
   ``ACCEPT_DEG`` and arrives calm.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from slosh_toolkit.errors import InputError, ParameterError, RuntimeFailure, raise_if_interrupted
from slosh_toolkit.planning.axis import axis_angle, axis_function, pivot_kinematics, tilt_angle, upright_function
from slosh_toolkit.planning.replay import command_grid, grid_accelerations, replay, replay_peak, warm_from_run
from slosh_toolkit.planning.plan_nlp import Block, BlockNLP
from slosh_toolkit.robots.container_axis import axis_acceleration
from slosh_toolkit.liquid.pendulum import pendulum_rhs

__all__ = ["PlanConfig", "LegPlan", "PlanError", "PlanInfeasible", "plan_leg", "replay", "replay_peak",
           "warm_from_run", "grid_accelerations", "axis_angle", "tilt_angle", "ACCEPT_DEG", "MAX_PLAN_TILT"]

ACCEPT_DEG = 0.05  # a plan's replay may exceed the limit by at most this [deg]
UPRIGHT_TOL = 1e-3  # |cos(oy)|, |sin(oz1)| along the plan [-] (0.06 deg), or the ends' own tilt if larger
MAX_END_TILT = math.sin(math.radians(1.0))  # an end may be tilted this much (task files: 1 deg) [-]
HEADROOM = 1e-3  # stage 1 plans within (1 - HEADROOM) of the speed and acceleration limits [-]
MODEL_MAX = math.radians(60.0)  # with no limit, alpha stays in the pendulum model's domain [rad]
ABS_A = 1e3  # bound of the lifted container accelerations [m/s^2] (never active)
MAX_PLAN_TILT = math.radians(45.0)  # the tilting liquid's domain (slosh_toolkit.liquid.tilt.MAX_TILT)
TILT_MARGIN = math.radians(0.02)  # the tilt is planned this far within max_tilt at the nodes and midpoints


class PlanInfeasible(InputError):
    """No plan can meet the constraints (ipopt proved them locally infeasible); the message names
    the constraint. The CLI exits 2."""


class PlanError(RuntimeFailure):
    """The planner found no plan although none was proved impossible (ipopt stopped, or the replay
    broke the limit). The CLI exits 1."""


@dataclass(frozen=True)
class PlanConfig:
    """A leg's planning problem and its numerics.

    Attributes
    ----------
    alpha_lim : float
        Sloshing limit [rad], or ``inf`` for none (alpha then stays below ``MODEL_MAX``, 60 deg:
        the spherical pendulum is singular at 90 deg and a poor model of the liquid long before).
    residual : float
        Calm arrival: the free oscillation left at the end [rad].
    Ts : float
        Command period [s].
    intervals : int
        Shooting intervals ``N`` [-].
    step : float
        Longest RK4 step of the pendulum [s].
    check : float
        Longest time between two checks of the limit [s] (inside a step: cubic Hermite).
    max_iter : int
        ipopt iterations per stage [-].
    margin : float or None
        Planned below the limit [rad]; None: ``0.004 alpha_lim + 0.005 deg``, the command grid's
        typical error (the plan is re-solved with a larger margin when its replay still exceeds
        the limit).
    wn_scales : tuple of float
        The constraint imposed for the liquid's ``wn`` at each of these multiples of the model's
        at once (the robust option); ``(1.0,)`` is the nominal plan [-].
    max_tilt : float
        [rad] how far the container's axis may lean from the vertical along the way (0: upright,
        the thesis's). With a tilt the limit bounds the liquid's angle to the container's axis
        (:mod:`slosh_toolkit.liquid.tilt`); the ends stay upright.
    pivot_height : float or None
        [m] with a tilt: the pendulum's pivot this far up the container's axis from the task
        point, driven by the container's rotation too (``a + h c''``); None: the container's fill
        depth where known (the free surface of a container held at its bottom, where the real
        tilted recordings put it: docs/validation.md), else 0 (the task point). Upright it does
        not matter.
    robust_pivot : float
        [m] with a tilt: the limit held for the pivot at ``pivot_height - robust_pivot``, at it
        and at ``+ robust_pivot`` at once (the robust option for a pivot known to that much; 0: the
        nominal plan).
    accel_share : float
        [-] the share of each joint's acceleration limit the plan may use, in [0.5, 1] (1: all of
        it). Below 1 the rest is left to the player's feedback (``slosh hil --plan P --track
        liquid``, :mod:`slosh_toolkit.planning.tracking`): a time-optimal plan rides the limits, and a
        correction clipped to them cannot act.
    """

    alpha_lim: float = math.radians(10.0)
    residual: float = math.radians(1.0)
    Ts: float = 0.004
    intervals: int = 40
    step: float = 0.015
    check: float = 0.004
    max_iter: int = 300
    margin: float | None = None
    wn_scales: tuple = (1.0,)
    max_tilt: float = 0.0
    pivot_height: float | None = None
    robust_pivot: float = 0.0
    accel_share: float = 1.0

    @property
    def pivot(self) -> float:
        """The pendulum's pivot up the container's axis [m] the plan uses: ``pivot_height`` with a
        tilt; 0 upright (where it does not matter) and until
        :func:`slosh_toolkit.planning.plan_run.plan_motion` resolves ``pivot_height``."""
        return 0.0 if self.pivot_height is None or self.max_tilt == 0.0 else float(self.pivot_height)

    @property
    def members(self) -> tuple:
        """The liquids the limit is held for, ``((wn_scale, pivot_offset [m]), ...)``: each of
        ``wn_scales`` with each pivot of the robust spread (``-robust_pivot, 0, +robust_pivot``
        with a tilt, else 0), in the planner's order."""
        offs = (0.0,) if self.max_tilt == 0.0 or self.robust_pivot == 0.0 else (-self.robust_pivot, 0.0,
                                                                                 self.robust_pivot)
        return tuple((s, d) for s in self.wn_scales for d in offs)

    @property
    def first_margin(self) -> float:
        """The margin [rad] a plan is first solved with below the limit: ``margin``, or
        ``0.004 alpha_lim + 0.005 deg`` (0 without a limit); its stored stops start from it too."""
        if self.margin is not None:
            return float(self.margin)
        return 0.004 * self.alpha_lim + math.radians(0.005) if math.isfinite(self.alpha_lim) else 0.0

    def __post_init__(self) -> None:
        from slosh_toolkit.files.limits import check

        if self.pivot_height is not None:
            check("pivot_height", self.pivot_height, name="pivot_height")
        check("robust_pivot", self.robust_pivot, name="robust_pivot")
        check("accel_share", self.accel_share, name="accel_share")
        if not (0.0 <= self.max_tilt <= MAX_PLAN_TILT):
            raise ParameterError(f"max_tilt must be in [0, {math.degrees(MAX_PLAN_TILT):g}] deg, got "
                                 f"{math.degrees(self.max_tilt)!r} deg")
        if not (self.alpha_lim > 0):
            raise ParameterError(f"alpha_lim must be positive or inf, got {self.alpha_lim!r} rad")
        if math.isfinite(self.alpha_lim) and not self.alpha_lim < math.pi / 2:
            raise ParameterError(f"alpha_lim must be below pi/2 rad, got {self.alpha_lim!r}")
        if not (0 < self.residual < math.pi / 2):
            raise ParameterError(f"residual must be in (0, pi/2) rad, got {self.residual!r}")
        if not (1e-4 <= self.Ts <= 0.1):
            raise ParameterError(f"Ts must be in [1e-4, 0.1] s, got {self.Ts!r}")
        if not 8 <= self.intervals <= 400:
            raise ParameterError(f"intervals must be 8..400, got {self.intervals}")
        if not (1e-3 <= self.step <= 0.05):
            raise ParameterError(f"step must be in [1e-3, 0.05] s, got {self.step!r}")
        if not (1e-3 <= self.check <= self.step):
            raise ParameterError(f"check must be in [1e-3 s, step], got {self.check!r} s")
        if not 1 <= self.max_iter <= 10000:
            raise ParameterError(f"max_iter must be 1..10000, got {self.max_iter}")
        if self.margin is not None and not (0 <= self.margin < 0.1):
            raise ParameterError(f"margin must be in [0, 0.1) rad, got {self.margin!r}")
        if not self.wn_scales or not all(0.5 <= s <= 2.0 for s in self.wn_scales):
            raise ParameterError(f"wn_scales must be multiples in [0.5, 2], got {self.wn_scales}")


@dataclass
class LegPlan:
    """One leg: ``u`` (K, n) joint accelerations per command period [rad/s^2], its duration
    ``T = K Ts`` [s], the free-time optimum ``T_free`` [s], ipopt's iterations, the wall time [s];
    its replay through the simulator's plant ``q``, ``qd`` (K+1, n) [rad, rad/s] and ``p``
    (K+1, 4), the replay's ``peak`` angle [rad], the oscillation ``residual`` left at the
    arrival [rad], and the ``margin`` planned below the limit [rad]; with ``robust_pivot`` the
    liquid's state at the arrival for each pivot offset of the spread [m] (``p_spread``)."""

    u: np.ndarray
    T: float
    T_free: float
    iterations: int
    wall_s: float
    q: np.ndarray
    qd: np.ndarray
    p: np.ndarray
    peak: float
    residual: float
    margin: float
    p_spread: dict = field(default_factory=dict)


# ------------------------------------------------------------------ the blocks' SX functions
def _pendulum_steps(p, A, h, prm, steps: int, checks: int, ends: list | None = None, C=None):
    """RK4 ``steps`` of the pendulum over an interval of length ``h`` whose container acceleration
    is the quadratic through ``A = (a(0), a(h/2), a(h))``. Returns the end state and
    ``sin(theta) cos(phi)`` at ``checks`` evenly spaced points of each step (the last at its
    end; inside it, the cubic Hermite of the step's ends and slopes), where the limit holds;
    each step's end state is appended to ``ends`` when given. With the container's axis ``C`` at
    the interval's start, middle and end (9; a tilting container) the rows are ``1 - n . c`` of the
    surface's normal ``n`` and the axis (quadratic in time): the angle to the axis."""
    f = pendulum_rhs()
    a0, am, a1 = A[0:3], A[3:6], A[6:9]

    def a_at(s):
        return a0 * ((2 * s - 3) * s + 1) + am * (4 * s * (1 - s)) + a1 * (s * (2 * s - 1))

    def row(x, s):
        if C is None:
            return 1.0 - ca.sin(x[0]) * ca.cos(x[2])
        c = C[0:3] * ((2 * s - 3) * s + 1) + C[3:6] * (4 * s * (1 - s)) + C[6:9] * (s * (2 * s - 1))
        n = ca.vertcat(-ca.sin(x[0]) * ca.sin(x[2]), -ca.cos(x[0]), ca.sin(x[0]) * ca.cos(x[2]))
        return 1.0 - ca.dot(n, c) / ca.norm_2(c)

    dt, x, cs = h / steps, p, []
    for j in range(steps):
        s0 = j / steps
        b0, bm, b1 = a_at(s0), a_at(s0 + 0.5 / steps), a_at(s0 + 1.0 / steps)
        k1 = f(x, b0, prm)
        k2 = f(x + 0.5 * dt * k1, bm, prm)
        k3 = f(x + 0.5 * dt * k2, bm, prm)
        k4 = f(x + dt * k3, b1, prm)
        xn = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        f1 = f(xn, b1, prm) if checks > 1 else None
        for i in range(1, checks):
            s = i / checks
            xs = ((1 + 2 * s) * (1 - s) ** 2) * x + (s * (1 - s) ** 2 * dt) * k1 \
                + (s * s * (3 - 2 * s)) * xn - (s * s * (1 - s) * dt) * f1
            cs.append(row(xs, s0 + s / steps))
        cs.append(row(xn, s0 + 1.0 / steps))
        if ends is not None:
            ends.append(xn)
        x = xn
    return x, cs


@dataclass(frozen=True)
class LegProblem:
    """One leg's NLP blocks. An interval's variables ``w = (q (n), qd (n), p (4 nl), u (n),
    A (9))`` [rad, rad/s, pendulum states of the ``nl`` liquids, rad/s^2, m/s^2]; a node's state
    ``z = (q, qd, p)``."""

    robot: object
    prms: tuple  # ((wn, xi, g), ...) one per liquid [rad/s, -, m/s^2]
    n: int
    alpha_lim: float  # [rad] or inf
    reg: float  # weight of sum |u|^2 / N in the objective
    N: int
    envelope: bool = False  # also the spill QCQP's bound: the free response's envelope <= alpha_lim
    max_tilt: float = 0.0  # [rad] the container may lean this far; the limit then bounds the angle to its axis
    pivot: float = 0.0  # [m] the pendulum's pivot up the container's axis (a tilting container)
    offsets: tuple = ()  # [m] per liquid, its pivot this far above ``pivot`` (the robust-pivot plan; () none)

    @staticmethod
    def envelope_sq(d, wn: float, xi: float):
        """The squared envelope amplitude of the free linear response from the pendulum state ``d``
        (4,) (the spill QCQP's quantity after its pulse, :mod:`slosh_toolkit.liquid.spill_constraint`):
        :math:`\\sum_{axis} \\delta^2 + ((\\dot\\delta + \\sigma \\delta) / \\omega_d)^2` with
        :math:`\\sigma = \\xi\\omega_n`, :math:`\\omega_d = \\omega_n \\sqrt{1 - \\xi^2}` [rad^2]."""
        sigma, wd = xi * wn, wn * math.sqrt(1.0 - xi * xi)
        dth = d[0] - math.pi / 2
        return dth ** 2 + ((d[1] + sigma * dth) / wd) ** 2 + d[2] ** 2 + ((d[3] + sigma * d[2]) / wd) ** 2

    def limit_bound(self, margin: float) -> float:
        """Upper bound of the limit rows ``(1 - sin(theta) cos(phi)) / (1 - cos(alpha_lim))`` for
        ``alpha <= alpha_lim - margin`` (rows of order one: ipopt sees them well scaled)."""
        return (1.0 - math.cos(self.alpha_lim - margin)) / (1.0 - math.cos(self.alpha_lim))

    @property
    def nl(self) -> int:
        return len(self.prms)

    @property
    def nz(self) -> int:
        return 2 * self.n + 4 * self.nl

    @property
    def nw(self) -> int:
        return self.nz + self.n + 9

    def interval(self, steps: int, checks: int, share: float, node_tol: float):
        """The function ``(w, zn, T) -> (c, fo)`` of ``steps`` RK4 steps over ``h = share T``, the
        bounds of ``c`` and the kind of each row."""
        n, nz = self.n, self.nz
        w, zn, T = ca.SX.sym("w", self.nw), ca.SX.sym("zn", nz), ca.SX.sym("T")
        q, qd, p, u, A = w[:n], w[n:2 * n], w[2 * n:nz], w[nz:nz + n], w[nz + n:]
        h = share * T
        kin = pivot_kinematics(id(self.robot), self.robot, self.pivot)
        up = upright_function(id(self.robot), self.robot)
        ends, cs, env = [], [], []
        tilt = self.max_tilt > 0.0
        C = None
        if tilt:
            ax = axis_function(id(self.robot), self.robot)
            C = ca.vertcat(*(ax(q + qd * tau + 0.5 * u * tau ** 2) for tau in (0.0, 0.5 * h, h)))
        C2 = None
        if any(self.offsets):  # each liquid's pivot acceleration: A + offset c'' (the axis' at the 3 times)
            C2 = ca.vertcat(*(axis_acceleration(self.robot, q + qd * tau + 0.5 * u * tau ** 2, qd + u * tau, u)
                              for tau in (0.0, 0.5 * h, h)))
        for k, prm in enumerate(self.prms):
            states = [] if self.envelope else None
            Ak = A if C2 is None or self.offsets[k] == 0.0 else A + self.offsets[k] * C2
            e, c = _pendulum_steps(p[4 * k:4 * k + 4], Ak, h, ca.DM(prm), steps, checks, states, C)
            ends.append(e)
            cs += c
            env += [self.envelope_sq(x, prm[0], prm[1]) / self.alpha_lim ** 2 for x in (states or [])]
        cont = ca.vertcat(q + h * qd + 0.5 * h * h * u, qd + h * u, *ends) - zn
        if C2 is None:
            A_kin = kin(q, qd, u, h)
        else:  # c'' built once: the nominal pivot's row from the task point's, as each offset's
            A_kin = pivot_kinematics(id(self.robot), self.robot, 0.0)(q, qd, u, h) + self.pivot * C2
        rows = [cont, A - A_kin]
        lb, ub = [np.zeros(nz + 9)], [np.zeros(nz + 9)]
        labels = ["dynamics"] * (nz + 9)
        if math.isfinite(self.alpha_lim):
            rows.append(ca.vertcat(*cs) / (1.0 - math.cos(self.alpha_lim)))
            lb.append(np.full(len(cs), -np.inf))
            ub.append(np.full(len(cs), self.limit_bound(0.0)))
            labels += ["limit"] * len(cs)
            if env:
                rows.append(ca.vertcat(*env))
                lb.append(np.full(len(env), -np.inf))
                ub.append(np.ones(len(env)))
                labels += ["envelope"] * len(env)
        if tilt:  # the axis within max_tilt of the vertical at the node and the interval's middle
            scale = 1.0 - math.cos(self.max_tilt)
            rows += [ca.vertcat(1.0 - C[2] / ca.norm_2(C[0:3]), 1.0 - C[5] / ca.norm_2(C[3:6])) / scale]
            lb.append(np.full(2, -np.inf))
            ub.append(np.full(2, (1.0 - math.cos(self.max_tilt - TILT_MARGIN)) / scale))  # room between nodes
            labels += ["tilt"] * 2
        else:
            rows += [up(q), up(q + 0.5 * h * qd + 0.125 * h * h * u)]
            lb += [np.full(2, -node_tol), np.full(2, -node_tol)]
            ub += [np.full(2, node_tol), np.full(2, node_tol)]
            labels += ["upright"] * 4
        fn = ca.Function(f"interval{steps}", [w, zn, T], [ca.vertcat(*rows), self.reg * ca.sumsqr(u) / self.N])
        return fn, np.concatenate(lb), np.concatenate(ub), tuple(labels)

    def final(self, wn: float, residual: float, node_tol: float):
        z = ca.SX.sym("z", self.nz)
        rows = [upright_function(id(self.robot), self.robot)(z[:self.n])]
        for k in range(self.nl):
            d = z[2 * self.n + 4 * k:2 * self.n + 4 * k + 4]
            rows.append((d[0] - math.pi / 2) ** 2 + (d[1] / wn) ** 2 + d[2] ** 2 + (d[3] / wn) ** 2)
        lb = np.concatenate([np.full(2, -node_tol), np.full(self.nl, -np.inf)])
        ub = np.concatenate([np.full(2, node_tol), np.full(self.nl, residual ** 2)])
        return ca.Function("final", [z], [ca.vertcat(*rows)]), lb, ub, ("upright",) * 2 + ("calm arrival",) * self.nl

    def accelerations(self, Z, U, h):
        """Lifted ``A`` (N, 9) consistent with nodes ``Z`` (N+1, nz), controls ``U`` (N, n) and
        interval lengths ``h`` (N,)."""
        kin = pivot_kinematics(id(self.robot), self.robot, self.pivot)
        n, N = self.n, U.shape[0]
        return np.asarray(kin.map(N)(Z[:-1, :n].T, Z[:-1, n:2 * n].T, U.T, ca.DM(np.asarray(h, float)).T)).T


# the adaptive barrier without its monotone fallback: about half the iterations of the monotone
# default on the thesis scenarios at 10-15 deg, the same at 5 deg (measured). No CasADi warning for
# a NaN at a trial point (ipopt cuts the step back; a NaN at the answer still fails the solve).
IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "show_eval_warnings": False, "ipopt.sb": "yes",
          "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-6, "ipopt.mu_init": 1e-2, "ipopt.mu_strategy": "adaptive",
          "ipopt.adaptive_mu_globalization": "never-monotone-mode"}
WARM_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-5, "ipopt.warm_start_bound_push": 1e-9,
         "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.warm_start_slack_bound_push": 1e-9}
_PROBLEMS = ("Infeasible_Problem_Detected", "Restoration_Failed", "Local_Infeasibility")


def var_bounds(pb: LegProblem, N, z0, qT, qmin, qmax, qdmax, amax):
    """Bounds ``(lbx, ubx)`` of the decision vector without ``T``: the start fixed at ``z0``, the
    joint ranges, speeds and accelerations, and the end at rest at ``qT`` (``None``: anywhere in
    the joint range, an emergency stop's)."""
    lbw = np.concatenate([qmin, -qdmax, np.full(4 * pb.nl, -np.inf), -amax, np.full(9, -ABS_A)])
    ubw = np.concatenate([qmax, qdmax, np.full(4 * pb.nl, np.inf), amax, np.full(9, ABS_A)])
    LB, UB = np.tile(lbw, (N, 1)), np.tile(ubw, (N, 1))
    LB[0, :pb.nz] = UB[0, :pb.nz] = z0
    zl = np.concatenate([qmin if qT is None else qT, np.zeros(pb.n), np.full(4 * pb.nl, -np.inf)])
    zu = np.concatenate([qmax if qT is None else qT, np.zeros(pb.n), np.full(4 * pb.nl, np.inf)])
    return np.concatenate([LB.ravel(), zl]), np.concatenate([UB.ravel(), zu])


def pack_guess(pb: LegProblem, Z, U, A):
    """The decision vector (without ``T``) of nodes ``Z`` (N+1, nz), controls ``U`` (N, n) and lifted
    accelerations ``A`` (N, 9)."""
    W = np.hstack([Z[:-1], U, A])
    return np.concatenate([W.ravel(), Z[-1]])


def unpack_solution(pb: LegProblem, x, N):
    """Nodes ``Z`` (N+1, nz) and controls ``U`` (N, n) of a decision vector (without ``T``)."""
    W = x[:N * pb.nw].reshape(N, pb.nw)
    Z = np.vstack([W[:, :pb.nz], x[N * pb.nw:]])
    return Z, W[:, pb.nz:pb.nz + pb.n]


def check_leg(robot, q0, qT, qmin, qmax, label):
    """Reasons a leg cannot be planned before any work: an end outside the joint range or not upright.
    Returns the leg's upright tolerance: ``UPRIGHT_TOL``, or an end's own tilt if larger."""
    tol = UPRIGHT_TOL
    for name, q in (("start", q0), ("end", qT)):
        if not np.all(np.isfinite(q)):
            raise InputError(f"{label}: the {name} joint position is not finite: {q.tolist()}")
        bad = np.flatnonzero((q < qmin - 1e-9) | (q > qmax + 1e-9))
        if bad.size:
            j = int(bad[0])
            raise InputError(f"{label}: the {name} is outside the range of joint {j + 1}: "
                             f"{math.degrees(q[j]):.3f} deg not in [{math.degrees(qmin[j]):.3f}, "
                             f"{math.degrees(qmax[j]):.3f}] deg")
        up = np.abs(np.asarray(upright_function(id(robot), robot)(q)).ravel())
        if up.max() > MAX_END_TILT:
            raise InputError(f"{label}: the container is not upright at the {name}: |cos(oy)|, |sin(oz1)| = "
                             f"{up[0]:.3g}, {up[1]:.3g} > {MAX_END_TILT:.3g} (1 deg)")
        tol = max(tol, 1.01 * float(up.max()))
    return tol


def _failure(nlp: BlockNLP, x, status: str, label: str, cfg: PlanConfig) -> Exception:
    """A PlanError that names the constraint ipopt could not meet (the largest violation at its last
    iterate, by kind)."""
    worst = nlp.violations(x)
    kind, v = max(worst.items(), key=lambda kv: kv[1]) if worst else ("none", 0.0)
    lim = "no limit" if not math.isfinite(cfg.alpha_lim) else f"the limit {math.degrees(cfg.alpha_lim):.3g} deg"
    if status in _PROBLEMS:
        why = f"infeasible: the {kind} constraint cannot be met (violated by {v:.3g})"
    else:
        why = f"ipopt stopped ({status}) with the {kind} constraint violated by {v:.3g}"
    cls = PlanInfeasible if status in _PROBLEMS else PlanError
    return cls(f"{label}: no plan with {lim}, a calm arrival within {math.degrees(cfg.residual):.3g} deg "
               f"and the joint limits: {why}")


def plan_leg(robot, q0, qT, p0, params, qdd_max, cfg: PlanConfig, warm=None, label: str = "leg",
             progress=None, p_spread=None) -> LegPlan:
    """The minimum-time leg from rest at ``q0`` (liquid state ``p0``) to rest at ``qT`` (module
    docstring), replayed and accepted.

    Parameters
    ----------
    robot : IRB140 or SerialRobot
    q0, qT : array (n,)
        Start and end joint positions [rad].
    p0 : array (4,)
        The liquid's pendulum state at the start [rad, rad/s].
    p_spread : dict, optional
        With ``cfg.robust_pivot``: the start state (4,) of the liquid of each pivot offset [m] of the
        spread (the previous leg's :attr:`LegPlan.p_spread` after the stay); ``p0`` where missing.
    params : SloshParams
        The liquid model.
    qdd_max : array (n,)
        Joint acceleration limits [rad/s^2].
    warm : tuple or None
        ``(T, Q (N+1, n), QD, P (N+1, 4), U (N, n))`` on ``cfg.intervals`` intervals (a
        controller's run, :func:`warm_from_run`), or None for a smooth joint-space guess.
    progress : callable or None
        Called with a one-line message after each solve.

    Raises
    ------
    InputError
        An end outside the joint range or not upright.
    PlanError
        No plan: the message names the constraint that cannot be met.
    """
    t_wall = time.perf_counter()
    n, N = robot.n_joints, cfg.intervals
    q0, qT = np.asarray(q0, float), np.asarray(qT, float)
    lim = robot.limits
    qmin, qmax, qdmax = np.asarray(lim.q_min), np.asarray(lim.q_max), np.asarray(lim.qd_max)
    amax = np.asarray(qdd_max, float)
    up_tol = check_leg(robot, q0, qT, qmin, qmax, label)
    limited = math.isfinite(cfg.alpha_lim)
    a0 = float(_alpha(np.asarray(p0, float)[None, :])[0])
    if limited and a0 > cfg.alpha_lim:
        raise PlanInfeasible(f"{label}: the liquid starts at {math.degrees(a0):.3f} deg, above the limit "
                             f"{math.degrees(cfg.alpha_lim):.3g} deg")
    pivot = cfg.pivot
    members = cfg.members
    offs = tuple(dict.fromkeys(d for _, d in members))
    prms = tuple((params.wn * s, params.xi, params.g) for s, _ in members)
    offsets = tuple(d for _, d in members) if len(offs) > 1 else ()
    pb = LegProblem(robot, prms, n, cfg.alpha_lim if limited else MODEL_MAX, 1e-6, N, max_tilt=cfg.max_tilt, pivot=pivot,
                    offsets=offsets)
    starts = {d: np.asarray((p_spread or {}).get(d, p0) if d != 0.0 else p0, float) for d in offs}
    z0 = np.concatenate([q0, np.zeros(n), *[starts[d] for _, d in members]])
    Z, U, T = initial_guess(warm, q0, qT, z0, pb, N)
    steps = max(1, int(math.ceil(T / N / cfg.step - 1e-9)))
    checks = max(1, int(math.ceil(T / N / steps / cfg.check - 1e-9)))
    fn, lbc, ubc, labels = pb.interval(steps, checks, 1.0 / N, up_tol)
    ff, lbf, ubf, flabels = pb.final(params.wn, 0.9 * cfg.residual, up_tol)  # 0.9: room for stage 2
    nlp = BlockNLP([Block(N, fn, lbc, ubc, labels)], ff, lbf, ubf, pb.nz, pb.nw, final_labels=flabels)
    head = 1.0 - HEADROOM  # room for the command grid's arrival correction
    lbx, ubx = var_bounds(pb, N, z0, qT, qmin, qmax, head * qdmax, head * amax)
    lbx = np.concatenate([[max(cfg.Ts, 2.0 * cfg.Ts * N / 10)], lbx])
    ubx = np.concatenate([[60.0], ubx])
    x0 = np.concatenate([[T], pack_guess(pb, Z, U, pb.accelerations(Z, U, np.full(N, T / N)))])
    margin = cfg.first_margin
    rows = nlp.rows("limit")
    ubg = nlp.ubg.copy()
    ubg[rows] = pb.limit_bound(margin)
    solver = nlp.solver("plan", dict(IPOPT_OPTIONS, **{"ipopt.max_iter": cfg.max_iter}))
    r = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=ubg)
    raise_if_interrupted()  # ipopt stops at a signal and reports a failure: the signal wins
    st = solver.stats()
    iters = int(st.get("iter_count", 0))
    if not st["success"]:
        raise _failure(nlp, np.asarray(r["x"]).ravel(), st.get("return_status"), label, cfg)
    for attempt in range(3):
        sol = np.asarray(r["x"]).ravel()
        T1 = float(sol[0])
        _, U1 = unpack_solution(pb, sol[1:], N)
        u, T2 = command_grid(T1, U1, q0, qT, cfg.Ts)
        Q, QD, P = replay(robot, q0, p0, u, params, cfg.Ts, pivot)
        peak = float(np.max(_alpha(P) if cfg.max_tilt == 0.0 else axis_angle(robot, Q, P)))
        ends = {}
        for d in offs if len(offs) > 1 else ():  # the robust pivot: the limit at every pivot of the spread
            Qd, _, Pd = replay(robot, q0, starts[d], u, params, cfg.Ts, pivot + d)
            peak = max(peak, float(np.max(axis_angle(robot, Qd, Pd))))
            ends[d] = Pd[-1]
        if progress is not None:
            progress(f"{label}: T = {T2:.3f} s ({u.shape[0]} periods of {cfg.Ts * 1e3:g} ms), replayed peak "
                     f"{math.degrees(peak):.3f} deg, {iters} iterations, {time.perf_counter() - t_wall:.2f} s")
        if not limited or peak <= cfg.alpha_lim or attempt == 2:
            break
        margin += peak - cfg.alpha_lim + math.radians(0.005)  # the command grid's own error, measured
        ubg[rows] = pb.limit_bound(margin)
        if attempt == 0:
            solver = nlp.solver("plan_warm", dict(IPOPT_OPTIONS, **WARM_OPTIONS, **{"ipopt.max_iter": cfg.max_iter}))
        r = solver(x0=r["x"], lam_x0=r["lam_x"], lam_g0=r["lam_g"], lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=ubg)
        raise_if_interrupted()
        st = solver.stats()
        iters += int(st.get("iter_count", 0))
        if not st["success"]:
            raise _failure(nlp, np.asarray(r["x"]).ravel(), st.get("return_status"), label, cfg)
    if np.any(np.abs(u) > amax):
        raise PlanError(f"{label}: the command-grid plan exceeds the joint acceleration limits by "
                        f"{np.max(np.abs(u) - amax):.3g} rad/s^2")
    if limited and peak > cfg.alpha_lim + math.radians(ACCEPT_DEG):
        raise PlanError(f"{label}: the replay breaks the limit: peak {math.degrees(peak):.3f} deg > "
                        f"{math.degrees(cfg.alpha_lim):.3g} + {ACCEPT_DEG} deg")
    calm = amplitude(P[-1], params.wn)
    if calm > cfg.residual * (1 + 1e-6):
        raise PlanError(f"{label}: the replay does not arrive calm: {math.degrees(calm):.3f} deg left > "
                        f"{math.degrees(cfg.residual):.3g} deg")
    return LegPlan(u=u, T=T2, T_free=T1, iterations=iters, wall_s=time.perf_counter() - t_wall, q=Q, qd=QD, p=P,
                   peak=peak, residual=calm, margin=margin, p_spread=ends)


def _alpha(P):
    from slosh_toolkit.liquid.pendulum import sloshing_angle

    return sloshing_angle(P[:, 0], P[:, 2])


def amplitude(p, wn: float) -> float:
    """The free oscillation's amplitude of the pendulum state ``p`` (4,) [rad] (module docstring)."""
    return float(math.sqrt((p[0] - math.pi / 2) ** 2 + (p[1] / wn) ** 2 + p[2] ** 2 + (p[3] / wn) ** 2))


def initial_guess(warm, q0, qT, z0, pb: LegProblem, N):
    """``(Z (N+1, nz), U (N, n), T)`` from a warm start or a smooth joint-space guess."""
    n = pb.n
    if warm is not None:
        T, Q, QD, P, U = warm
        return np.hstack([Q, QD, *[P] * pb.nl]), np.asarray(U, float), float(T)
    dq = np.abs(qT - q0)
    T = max(0.5, float(np.max(np.sqrt(6.0 * dq / np.maximum(1e-9, 1.0)))))  # a slow guess: 1 rad/s^2 peak
    s = np.linspace(0.0, 1.0, N + 1)
    Z = np.tile(z0, (N + 1, 1))
    Z[:, :n] = q0 + (3 * s ** 2 - 2 * s ** 3)[:, None] * (qT - q0)
    Z[:, n:2 * n] = ((6 * s - 6 * s ** 2) / T)[:, None] * (qT - q0)
    sm = 0.5 * (s[1:] + s[:-1])
    U = ((6 - 12 * sm) / T ** 2)[:, None] * (qT - q0)
    return Z, U, T
