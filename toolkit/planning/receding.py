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
from slosh_toolkit.planning.axis import tilt_angle, upright_function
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
    max_tilt : float
        The container may lean this far from upright [rad], in [0, 45 deg] (a tilted plan's, issue
        33; 0, the default, keeps it upright). The limit then bounds the liquid's angle to the
        container's axis, the start may be tilted (a tilted plan's state), and the end is upright
        and calm. No envelope bound: a tilted plan is not tracked through the upright QCQP.
    pivot : float
        With ``max_tilt``: the pendulum's pivot [m] up the container's axis (the tilted plan's
        :attr:`slosh_toolkit.planning.planner.PlanConfig.pivot`), in [-10, 10] m.
    members : tuple
        The liquids the limit is held for, ``((wn_scale, pivot_offset [m]), ...)`` (a robust
        plan's :attr:`slosh_toolkit.planning.planner.PlanConfig.members`; the default: the model
        alone). The state ``z0`` then carries one pendulum state per member, in this order.
    envelope : bool
        Upright: also bound the spill QCQP's envelope (the plan is tracked through the QCQP, the
        MPC's case); False for a motion replayed as planned (a plan's stored stops).
    cold_iter : int
        ipopt iterations of a cold solve (no ``previous``) [-].
    """

    def __init__(self, robot, params, qdd_max, alpha_lim: float, N: int = 20, T_ref: float = 1.5,
                 residual: float = math.radians(1.0), margin: float = math.radians(0.2), max_iter: int = 30,
                 step: float = 0.015, check: float = 0.004, max_tilt: float = 0.0, pivot: float = 0.0,
                 members: tuple = ((1.0, 0.0),), envelope: bool = True, cold_iter: int = 500) -> None:
        from slosh_toolkit.liquid.tilt import MAX_TILT

        if not (0.0 <= max_tilt <= MAX_TILT):
            raise ParameterError(f"max_tilt must be in [0, {math.degrees(MAX_TILT):g}] deg, got "
                                 f"{math.degrees(max_tilt)!r} deg")
        if not (math.isfinite(pivot) and abs(pivot) <= 10.0):
            raise ParameterError(f"pivot must be in [-10, 10] m, got {pivot!r}")
        self.max_tilt, self.pivot = float(max_tilt), float(pivot) if max_tilt > 0.0 else 0.0
        members = tuple((float(s), float(d)) for s, d in members)
        if not members or not all(0.5 <= s <= 2.0 and abs(d) <= 0.1 for s, d in members) or \
                (max_tilt == 0.0 and any(d != 0.0 for _, d in members)):
            raise ParameterError(f"members must be (wn_scale in [0.5, 2], pivot_offset in [-0.1, 0.1] m, 0 upright) "
                                 f"pairs, got {members!r}")
        self.members = members
        self.envelope = bool(envelope)
        if not 8 <= N <= 200:
            raise ParameterError(f"the MPC's intervals must be 8..200, got {N!r}")
        if not (0.05 <= T_ref <= 60.0):
            raise ParameterError(f"T_ref must be in [0.05, 60] s, got {T_ref!r}")
        if not 1 <= max_iter <= 1000:
            raise ParameterError(f"max_iter must be 1..1000, got {max_iter!r}")
        if not 1 <= cold_iter <= 3000:
            raise ParameterError(f"cold_iter must be 1..3000, got {cold_iter!r}")
        self.cold_iter = int(cold_iter)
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
        tilted = self.max_tilt > 0.0
        offsets = tuple(d for _, d in self.members)
        prms = tuple((params.wn * s, params.xi, params.g) for s, _ in self.members)
        pb = LegProblem(self.robot, prms, self.n, alpha_lim if limited else MODEL_MAX, 1e-6, N,
                        envelope=self.envelope and limited and not tilted, max_tilt=self.max_tilt, pivot=self.pivot,
                        offsets=offsets if any(offsets) else ())
        fn, lbc, ubc, labels = pb.interval(self.steps, self.checks, 1.0 / N, UPRIGHT_TOL)
        ff, lbf, ubf, flabels = pb.final(params.wn, 0.9 * self.residual, UPRIGHT_TOL)
        nlp = BlockNLP([Block(N, fn, lbc, ubc, labels)], ff, lbf, ubf, pb.nz, pb.nw, final_labels=flabels)
        lbg, ubg = nlp.lbg.copy(), nlp.ubg.copy()
        ubg[nlp.rows("limit")] = pb.limit_bound(margin if limited else 0.0)
        if self.envelope and limited and not tilted:  # the QCQP's bound, so that the last line does not cut in
            ubg[nlp.rows("envelope")] = ((alpha_lim - margin) / alpha_lim) ** 2
        cold = nlp.solver(f"mpc_cold_{N}", dict(IPOPT_OPTIONS, **{"ipopt.max_iter": self.cold_iter}))
        warm = nlp.solver(f"mpc_warm_{N}", dict(IPOPT_OPTIONS, **WARM_OPTIONS, **{"ipopt.max_iter": self.max_iter}))
        self._problems[N] = (pb, nlp, lbg, ubg, cold, warm)
        return self._problems[N]

    def braking_guess(self, z0, pb, N: int):
        """``(Z, U, T)``: the cold guess of an emergency stop from the moving state ``z0``: every joint
        brakes along its velocity at one constant deceleration, the slowest at half its limit,
        ``T = max_j 2 |qd_j| / qdd_max_j`` (within [0.05, 5] s), held inside the joint range; the
        liquid held at its start."""
        n = self.n
        qd0 = z0[n:2 * n]
        T = float(np.clip(np.max(2.0 * np.abs(qd0) / self.amax), 0.05, 5.0))
        s = np.linspace(0.0, 1.0, N + 1)
        Z = np.tile(z0, (N + 1, 1))
        Z[:, :n] = np.clip(z0[:n] + T * (s - 0.5 * s ** 2)[:, None] * qd0, self.qmin, self.qmax)
        Z[:, n:2 * n] = (1.0 - s)[:, None] * qd0
        Z[0] = z0
        return Z, np.tile(-qd0 / T, (N, 1)), T

    def solve(self, z0, qT, previous: RecedingPlan | None = None, dt: float = 0.0,
              N: int | None = None, qdd_max=None, margin: float | None = None,
              residual: float | None = None, guess=None, T_max: float = 60.0) -> RecedingPlan:
        """The plan on ``N`` intervals (the planner's by default) from the state ``z0 = (q, qd, p)``
        (nz,) to rest at ``qT`` (n,) (None: anywhere at rest, an emergency stop), warm-started from
        ``previous`` shifted by ``dt`` [s] (cold from a smooth guess when None), within the joint
        accelerations ``qdd_max`` (n,) [rad/s^2] (the planner's by default) and ``margin`` [rad] below
        the limit (the planner's by default), arriving with at most ``residual`` [rad] of sloshing
        (0.9 of the planner's by default). ``guess = (Z (N+1, nz), U (N, n), T)``: a cold start from
        this guess instead (``previous`` must then be None), as :meth:`braking_guess` gives.
        ``T_max`` [s]: the longest plan allowed (an emergency stop no slower than the motion's own
        way to rest)."""
        N = self.N if N is None else int(N)
        pb, nlp, lbg0, ubg0, cold, warm_solver = self.problem(N)
        n = self.n
        z0 = np.asarray(z0, float)
        if z0.shape != (pb.nz,):
            raise ParameterError(f"the start state must have {pb.nz} entries (q, qd and {pb.nl} pendulum state(s)), "
                                 f"got shape {z0.shape}")
        q0 = z0[:n]
        lbx, ubx = var_bounds(pb, N, z0, None if qT is None else np.asarray(qT, float), self.qmin, self.qmax,
                              self.qdmax, self.amax if qdd_max is None else np.asarray(qdd_max, float))
        lbx = np.concatenate([[self.T_min], lbx])
        if not (math.isfinite(T_max) and T_max > self.T_min):
            raise ParameterError(f"T_max must be finite and above {self.T_min:g} s, got {T_max!r}")
        ubx = np.concatenate([[min(60.0, float(T_max))], ubx])
        # the node state is held, even when the start is outside a bound (tracking error)
        lbx[1:1 + pb.nz] = np.minimum(lbx[1:1 + pb.nz], z0)
        ubx[1:1 + pb.nz] = np.maximum(ubx[1:1 + pb.nz], z0)
        lbg, ubg = lbg0.copy(), ubg0.copy()
        if margin is not None and math.isfinite(self.alpha_lim):
            ubg[nlp.rows("limit")] = pb.limit_bound(float(margin))
        if residual is not None:
            ubg[nlp.rows("calm arrival")] = float(residual) ** 2
        if self.max_tilt > 0.0:  # a start tilted beyond the plan's bound (tracking error) may come back
            tilt = float(tilt_angle(self.robot, q0[None, :])[0])
            rows = nlp.rows("tilt")
            own = (1.0 - math.cos(min(1.01 * tilt, math.pi / 2))) / (1.0 - math.cos(self.max_tilt))
            ubg[rows] = np.maximum(ubg[rows], own)
        else:
            tilt = float(np.max(np.abs(np.asarray(upright_function(id(self.robot), self.robot)(q0)))))  # the start's
            if tilt > UPRIGHT_TOL:
                up = nlp.rows("upright")
                lbg[up], ubg[up] = -1.01 * tilt, 1.01 * tilt
        if guess is not None:
            if previous is not None:
                raise ParameterError("a guess is a cold start: give either previous or guess, not both")
            Z, U, T = np.array(guess[0], float), np.asarray(guess[1], float), float(guess[2])
            if Z.shape != (N + 1, pb.nz) or U.shape != (N, n) or not (math.isfinite(T) and T > 0.0):
                raise ParameterError(f"the guess must be Z ({N + 1}, {pb.nz}), U ({N}, {n}) and T > 0 [s], got Z "
                                     f"{Z.shape}, U {U.shape}, T {T!r}")
            Z[0] = z0
            solver, kw = cold, {}
        elif previous is None and qT is None and np.any(z0[n:2 * n] != 0.0):
            Z, U, T = self.braking_guess(z0, pb, N)  # a moving start to rest anywhere: brake along qd
            solver, kw = cold, {}
        elif previous is None:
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

