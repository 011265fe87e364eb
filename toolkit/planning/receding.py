"""The MPC's optimal control problem: the offline planner's minimum-time leg (:mod:`slosh_toolkit.
planning.planner`) from a *measured, moving* state, to be re-solved on-line (the MPC; the
controller that re-solves it each period is not part of the toolkit yet: docs/controller.md).

The problem is the planner's stage 1: direct multiple shooting on ``N`` intervals of ``h = T / N``
with a free final time ``T``, constant joint accelerations, the exact joint kinematics and the
nonlinear pendulum driven by the container's acceleration, the joint ranges, speed and
acceleration limits, the container upright, ``alpha <= alpha_lim - margin`` at every check, and a
calm arrival at rest:

.. math::
    \\min_{T, u_0 \\ldots u_{N-1}}\\ T + \\frac{\\epsilon}{N} \\sum_k \\lVert u_k \\rVert^2
    \\quad \\text{s.t.}\\quad z_0 = \\hat z,\\ z_{k+1} = F(z_k, u_k, T / N),\\ \\ldots

and one more bound, the spill QCQP's own (:meth:`slosh_toolkit.planning.planner.LegProblem.
envelope_sq`): the envelope of the free response at every RK4 step stays below the limit, so that
the QCQP that every command passes through (the last line) does not cut into the plan. A plan
that only keeps ``alpha <= alpha_lim`` rides the limit with a free-response envelope of up to
twice it (20.2 deg at 10 deg on thesis-sim), which the QCQP refuses; with the envelope bound the
minimum time grows by 0.4 to 3.1 % (thesis-sim and thesis-exp at 15, 10, 7, 5 deg, measured).

What changes against the planner is the start: ``z_0 = (q, qd, p)`` is the measured state (fixed
by the bounds), not a rest; the goal is a joint configuration or, for an emergency stop, any
configuration at rest (:func:`slosh_toolkit.planning.planner.var_bounds` with ``qT = None``). The
horizon shrinks: after one interval the problem on ``N - 1`` intervals starts from the previous
plan's exact tail (:meth:`RecedingPlan.shifted` by ``h``) with its multipliers (the first block's
dropped), which ipopt finishes in 2 iterations when the state is the plan's (measured).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import ParameterError, raise_if_interrupted
from slosh_toolkit.planning.axis import upright_function
from slosh_toolkit.planning.plan_nlp import Block, BlockNLP
from slosh_toolkit.planning.planner import (IPOPT_OPTIONS, MODEL_MAX, UPRIGHT_TOL, WARM_OPTIONS, LegProblem,
                                            initial_guess, pack_guess, unpack_solution, var_bounds)

__all__ = ["RecedingPlan", "RecedingPlanner"]


@dataclass(frozen=True)
class RecedingPlan:
    """One solve: duration ``T`` [s], nodes ``Z`` (N+1, nz) ``(q, qd, p)``, controls ``U`` (N, n)
    [rad/s^2], ipopt's multipliers, whether it converged, its iterations and wall time [s]."""

    T: float
    Z: np.ndarray
    U: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    ok: bool
    iterations: int
    wall_s: float

    @property
    def N(self) -> int:
        return self.U.shape[0]

    def at(self, tau: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Joint position and velocity (n,) ``tau`` [s] into the plan (eq. 4.2 within an interval;
        the end at rest after ``T``)."""
        if not tau < self.T:
            return self.Z[-1, :n].copy(), np.zeros(n)
        h = self.T / self.N
        k = min(int(max(tau, 0.0) / h), self.N - 1)
        s = max(tau, 0.0) - k * h
        q, qd, u = self.Z[k, :n], self.Z[k, n:2 * n], self.U[k]
        return q + qd * s + 0.5 * u * s * s, qd + u * s

    def shifted(self, dt: float, n: int, N: int | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        """The warm start ``(T, Z, U)`` for a re-solve ``dt`` [s] later: the remaining plan on ``N``
        intervals (this plan's number by default; nodes and controls interpolated)."""
        T1 = max(self.T - dt, 1e-3)
        N = self.N if N is None else int(N)
        t_old = np.linspace(0.0, self.T, self.N + 1)
        t_new = dt + np.linspace(0.0, T1, N + 1)
        Z = np.column_stack([np.interp(t_new, t_old, self.Z[:, i]) for i in range(self.Z.shape[1])])
        for j, tj in enumerate(t_new):  # the joints exactly, where the plan is piecewise quadratic
            Z[j, :n], Z[j, n:2 * n] = self.at(tj, n)
        mid = 0.5 * (t_new[1:] + t_new[:-1])
        k = np.minimum((mid / (self.T / self.N)).astype(int), self.N - 1)
        return T1, Z, self.U[k].copy()


class RecedingPlanner:
    """The MPC's minimum-time problem (module notes), built once and re-solved.

    Parameters
    ----------
    robot : robot model
    params : SloshParams
        The liquid model [rad/s, -, m/s^2].
    qdd_max : array (n,)
        Joint acceleration limits [rad/s^2].
    alpha_lim : float
        Sloshing limit [rad] or ``inf``.
    N : int
        Shooting intervals [-] (8..200).
    T_ref : float
        A typical plan duration [s]: the pendulum's RK4 steps per interval are chosen for it.
    residual : float
        Calm arrival: the oscillation left at the end [rad].
    margin : float
        Planned this far below the limit [rad] (the QCQP's sampled constraint and the plan's
        interpolation need room).
    max_iter : int
        ipopt iterations of a warm re-solve [-].
    """

    def __init__(self, robot, params, qdd_max, alpha_lim: float, N: int = 20, T_ref: float = 1.5,
                 residual: float = math.radians(1.0), margin: float = math.radians(0.2), max_iter: int = 30,
                 step: float = 0.015, check: float = 0.004) -> None:
        if not 8 <= N <= 200:
            raise ParameterError(f"the MPC's intervals must be 8..200, got {N!r}")
        if not (0.05 <= T_ref <= 60.0):
            raise ParameterError(f"T_ref must be in [0.05, 60] s, got {T_ref!r}")
        if not 1 <= max_iter <= 1000:
            raise ParameterError(f"max_iter must be 1..1000, got {max_iter!r}")
        self.robot, self.params, self.N = robot, params, N
        self.n = n = robot.n_joints
        lim = robot.limits
        self.qmin, self.qmax = np.asarray(lim.q_min, float), np.asarray(lim.q_max, float)
        self.qdmax, self.amax = np.asarray(lim.qd_max, float), np.asarray(qdd_max, float)
        self.alpha_lim, self.margin, self.residual = alpha_lim, margin, residual
        self.max_iter = max_iter
        self.steps = max(1, int(math.ceil(T_ref / N / step - 1e-9)))
        self.checks = max(1, int(math.ceil(T_ref / N / self.steps / check - 1e-9)))
        self._problems: dict[int, tuple] = {}
        self.T_min = 1e-3
        self.problem(N)

    def problem(self, N: int) -> tuple:
        """``(pb, nlp, lbg, ubg, cold, warm)`` of ``N`` intervals, built once (a shrinking horizon
        re-solves on one interval fewer each time an interval has passed)."""
        if N in self._problems:
            return self._problems[N]
        params, alpha_lim, margin = self.params, self.alpha_lim, self.margin
        limited = math.isfinite(alpha_lim)
        pb = LegProblem(self.robot, ((params.wn, params.xi, params.g),), self.n,
                        alpha_lim if limited else MODEL_MAX, 1e-6, N, envelope=limited)
        fn, lbc, ubc, labels = pb.interval(self.steps, self.checks, 1.0 / N, UPRIGHT_TOL)
        ff, lbf, ubf, flabels = pb.final(params.wn, 0.9 * self.residual, UPRIGHT_TOL)
        nlp = BlockNLP([Block(N, fn, lbc, ubc, labels)], ff, lbf, ubf, pb.nz, pb.nw, final_labels=flabels)
        lbg, ubg = nlp.lbg.copy(), nlp.ubg.copy()
        ubg[nlp.rows("limit")] = pb.limit_bound(margin if limited else 0.0)
        if limited:  # the QCQP's own bound, so that the last line does not cut into the plan
            ubg[nlp.rows("envelope")] = ((alpha_lim - margin) / alpha_lim) ** 2
        cold = nlp.solver(f"mpc_cold_{N}", dict(IPOPT_OPTIONS, **{"ipopt.max_iter": 500}))
        warm = nlp.solver(f"mpc_warm_{N}", dict(IPOPT_OPTIONS, **WARM_OPTIONS, **{"ipopt.max_iter": self.max_iter}))
        self._problems[N] = (pb, nlp, lbg, ubg, cold, warm)
        return self._problems[N]

    def solve(self, z0, qT, previous: RecedingPlan | None = None, dt: float = 0.0,
              N: int | None = None) -> RecedingPlan:
        """The plan on ``N`` intervals (the planner's by default) from the state ``z0 = (q, qd, p)``
        (nz,) to rest at ``qT`` (n,) (None: anywhere at rest, an emergency stop), warm-started from
        ``previous`` shifted by ``dt`` [s] (cold from a smooth guess when None)."""
        N = self.N if N is None else int(N)
        pb, nlp, lbg0, ubg0, cold, warm_solver = self.problem(N)
        n = self.n
        z0 = np.asarray(z0, float)
        q0 = z0[:n]
        lbx, ubx = var_bounds(pb, N, z0, None if qT is None else np.asarray(qT, float), self.qmin, self.qmax,
                              self.qdmax, self.amax)
        lbx = np.concatenate([[self.T_min], lbx])
        ubx = np.concatenate([[60.0], ubx])
        # the node state is held, even when the start is outside a bound (tracking error)
        lbx[1:1 + pb.nz] = np.minimum(lbx[1:1 + pb.nz], z0)
        ubx[1:1 + pb.nz] = np.maximum(ubx[1:1 + pb.nz], z0)
        lbg, ubg = lbg0.copy(), ubg0.copy()
        tilt = float(np.max(np.abs(np.asarray(upright_function(id(self.robot), self.robot)(q0)))))  # the start's
        if tilt > UPRIGHT_TOL:
            up = nlp.rows("upright")
            lbg[up], ubg[up] = -1.01 * tilt, 1.01 * tilt
        if previous is None:
            goal = q0 if qT is None else np.asarray(qT, float)
            Z, U, T = initial_guess(None, q0, goal, z0, pb, N)
            Z[0] = z0
            solver, kw = cold, {}
        else:
            T, Z, U = previous.shifted(dt, n, N)
            Z[0] = z0
            solver, kw = warm_solver, {}
            if previous.N == N:
                kw = {"lam_x0": previous.lam_x, "lam_g0": previous.lam_g}
            elif previous.N == N + 1:  # one interval has passed: its block's multipliers go
                nc = self.problem(N + 1)[1].ng - nlp.ng
                kw = {"lam_x0": np.concatenate([previous.lam_x[:1], previous.lam_x[1 + pb.nw:]]),
                      "lam_g0": previous.lam_g[nc:]}
        x0 = np.concatenate([[T], pack_guess(pb, Z, U, pb.accelerations(Z, U, np.full(N, T / N)))])
        x0 = np.clip(x0, lbx, ubx)
        t = time.perf_counter()
        r = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **kw)
        wall = time.perf_counter() - t
        raise_if_interrupted()
        st = solver.stats()
        sol = np.asarray(r["x"]).ravel()
        Zs, Us = unpack_solution(pb, sol[1:], N)
        ok = bool(st["success"]) or st.get("return_status") == "Maximum_Iterations_Exceeded" and \
            max(nlp.violations(sol).values(), default=0.0) <= 1e-6
        return RecedingPlan(float(sol[0]), Zs, Us, np.asarray(r["lam_x"]).ravel(), np.asarray(r["lam_g"]).ravel(),
                            ok, int(st.get("iter_count", 0)), wall)

