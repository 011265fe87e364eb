"""Offline minimum-time planning with the spill constraint: the core of the planned ``slosh plan``
(issue 16; no command yet: the planner takes about a minute per leg here, the target is 5 s).

For each leg of a motion (a scenario's start to its target, or a task's waypoint to the next),
the joint trajectory of least duration ``T``, at rest at both ends, subject to

- the joint ranges, speed and acceleration limits (the controller's: ``QCQPConfig.limits`` and
  ``qdd_max``), and the container upright (``oy = pi/2``, ``oz1 = pi`` at every node);
- the nonlinear pendulum of the plant (:func:`slosh_toolkit.plant.plant_function`, the same
  CasADi model the simulator integrates) with ``alpha <= alpha_lim`` at every command period:
  ``sin(theta) cos(phi) >= cos(alpha_lim)`` (eq. 4.7, smooth);
- a calm arrival: the free oscillation left at the end, ``dtheta^2 + (dtheta_dot / wn)^2 +
  dphi^2 + (dphi_dot / wn)^2 <= residual^2``, so that ``|alpha| <= residual`` from the arrival on.

Direct multiple shooting, ipopt, in two stages:

1. free final time on ``intervals`` intervals of length ``h = T / N`` (one RK4 step of the
   plant's pendulum per interval), warm-started from the shaped controller's run of the same leg;
2. the plan on the command grid: intervals of ``m`` command periods (``m Ts >= h``, so
   ``T2 = N2 m Ts >= T``, at most one interval longer), each command period one RK4 step (the
   simulator's plant takes four: the replay differs by about 1e-5 deg), the limit imposed at
   every one and the container upright to ``UPRIGHT_TOL``; warm-started from stage 1.

The result is piecewise-constant joint accelerations at the command period: replayed through the
simulator's plant (:func:`replay`) it gives the same q, qd and liquid; a plan is accepted only
when the replay's peak is within ``ACCEPT_DEG`` of the limit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from slosh_toolkit.errors import InputError, ParameterError, SloshError

__all__ = ["PlanConfig", "LegPlan", "PlanError", "plan_leg", "replay", "ACCEPT_DEG"]

ACCEPT_DEG = 0.05  # a plan's replay may exceed the limit by at most this [deg]
UPRIGHT_TOL = 1e-3  # |cos(oy)|, |sin(oz1)| at every command period of the command-grid plan [-] (0.06 deg)


class PlanError(SloshError):
    """The planner found no plan (ipopt did not converge, or the replay broke the limit)."""


@dataclass(frozen=True)
class PlanConfig:
    """Attributes: ``alpha_lim`` [rad] (inf: none); ``residual`` [rad] of the calm arrival;
    ``Ts`` [s] command period; ``intervals`` of stage 1; ``max_iter`` of ipopt per stage;
    ``margin`` [rad] planned below the limit; ``wn_scales``: the constraint imposed for the
    plant's wn at each of these multiples of the model's at once (robust option; (1.0,): nominal)."""

    alpha_lim: float = math.radians(10.0)
    residual: float = math.radians(1.0)
    Ts: float = 0.004
    intervals: int = 40
    max_iter: int = 400
    margin: float = math.radians(0.01)
    wn_scales: tuple = (1.0,)

    def __post_init__(self) -> None:
        if not (self.alpha_lim > 0):
            raise ParameterError(f"alpha_lim must be positive or inf, got {self.alpha_lim!r} rad")
        if not (0 < self.residual < math.pi / 2):
            raise ParameterError(f"residual must be in (0, pi/2) rad, got {self.residual!r}")
        if not 8 <= self.intervals <= 400:
            raise ParameterError(f"intervals must be 8..400, got {self.intervals}")
        if not self.wn_scales or not all(0.5 <= s <= 2.0 for s in self.wn_scales):
            raise ParameterError(f"wn_scales must be multiples in [0.5, 2], got {self.wn_scales}")


@dataclass
class LegPlan:
    """One leg: ``u`` (K, n) joint accelerations per command period [rad/s^2], its duration
    ``T = K Ts`` [s], the stage-1 optimum ``T_free`` [s], ipopt's iterations and the wall time."""

    u: np.ndarray
    T: float
    T_free: float
    iterations: int
    wall_s: float


def _step(robot, prm) -> ca.Function:
    """``(z, u, h) -> z_next``: exact joints, each liquid of ``prm`` by one RK4 step of the plant's
    pendulum (:func:`slosh_toolkit.plant.plant_function`)."""
    from slosh_toolkit.plant import plant_function

    n = robot.n_joints
    z, u, h = ca.SX.sym("z", 2 * n + 4 * len(prm)), ca.SX.sym("u", n), ca.SX.sym("h")
    q, qd = z[:n], z[n:2 * n]
    f = plant_function(robot, substeps=1)  # one RK4 step per interval (the plant: 4 per period)
    ps = []
    for k, pr in enumerate(prm):
        p_next, _ = f(z[2 * n + 4 * k:2 * n + 4 * k + 4], q, qd, u, pr, h)
        ps.append(p_next)
    zn = ca.vertcat(q + h * qd + 0.5 * h * h * u, qd + h * u, *ps)
    return ca.Function("step", [z, u, h], [zn])


def _bounds(robot, qdd_max):
    lim = robot.limits
    return (np.asarray(lim.q_min), np.asarray(lim.q_max), np.asarray(lim.qd_max), np.asarray(qdd_max, float))


def _path_constraints(robot, z, n, n_liq, cos_lim):
    """Upright container and the limit at state ``z`` (SX or MX)."""
    x = robot.fk(z[:n])
    g = [ca.cos(x[4]), ca.sin(x[5])]
    if cos_lim is not None:
        for k in range(n_liq):
            th, ph = z[2 * n + 4 * k], z[2 * n + 4 * k + 2]
            g.append(ca.sin(th) * ca.cos(ph) - cos_lim)
    return g


def _solve(nlp_x, nlp_f, g_list, lbx, ubx, x0, max_iter, label):
    g = ca.vertcat(*[e[0] for e in g_list])
    lbg = np.concatenate([np.full(e[0].numel(), e[1]) for e in g_list])
    ubg = np.concatenate([np.full(e[0].numel(), e[2]) for e in g_list])
    solver = ca.nlpsol(label, "ipopt", {"x": nlp_x, "f": nlp_f, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
                        "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-6})
    r = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    st = solver.stats()
    return np.asarray(r["x"]).ravel(), bool(st["success"]), int(st.get("iter_count", 0)), st.get("return_status")


def plan_leg(robot, q0, qT, p0, params, qdd_max, cfg: PlanConfig, warm=None, label: str = "leg") -> LegPlan:
    """The minimum-time leg from rest at ``q0`` (liquid state ``p0``) to rest at ``qT`` (module
    docstring). ``warm``: ``(T, Q (N+1, n), QD, P (N+1, 4), U (N, n))`` on ``cfg.intervals``
    intervals (a controller's run), or None (a straight joint-space guess)."""
    t_wall = time.perf_counter()
    n, N = robot.n_joints, cfg.intervals
    prms = [np.array([params.wn * s, params.xi, params.g]) for s in cfg.wn_scales]
    nl = len(prms)
    nz = 2 * n + 4 * nl
    q0, qT = np.asarray(q0, float), np.asarray(qT, float)
    qmin, qmax, qdmax, amax = _bounds(robot, qdd_max)
    lim = cfg.alpha_lim - cfg.margin if math.isfinite(cfg.alpha_lim) else math.inf
    cos_lim = math.cos(lim) if math.isfinite(lim) else None
    z0 = np.concatenate([q0, np.zeros(n), *[np.asarray(p0, float)] * nl])
    wn = params.wn
    # stage 1: free final time
    step = _step(robot, prms)
    T = ca.MX.sym("T")
    Z = ca.MX.sym("Z", nz, N + 1)
    U = ca.MX.sym("U", n, N)
    h = T / N
    F = step.map(N)
    Zn = F(Z[:, :N], U, ca.repmat(h, 1, N))
    g = [(ca.vec(Zn - Z[:, 1:]), 0.0, 0.0), (Z[:, 0] - z0, 0.0, 0.0), (Z[:n, N] - qT, 0.0, 0.0),
         (Z[n:2 * n, N], 0.0, 0.0)]
    zs = ca.SX.sym("z", nz)
    pcf = ca.Function("pc", [zs], [ca.vertcat(*_path_constraints(robot, zs, n, nl, cos_lim))])
    PC = pcf.map(N + 1)(Z)
    g.append((ca.vec(PC[0:2, :]), 0.0, 0.0))
    if cos_lim is not None:
        g.append((ca.vec(PC[2:, :]), 0.0, math.inf))
    for k in range(nl):
        d = Z[2 * n + 4 * k:2 * n + 4 * k + 4, N]
        e = (d[0] - math.pi / 2) ** 2 + (d[1] / wn) ** 2 + d[2] ** 2 + (d[3] / wn) ** 2
        g.append((e, -math.inf, cfg.residual ** 2 * 0.81))  # 0.9 residual: the stage-2 end is a bit later
    x = ca.vertcat(T, ca.vec(Z), ca.vec(U))
    reg = 1e-6 * ca.sumsqr(U) / N
    lbz = np.concatenate([qmin, -qdmax, np.full(4 * nl, -math.inf)])
    ubz = np.concatenate([qmax, qdmax, np.full(4 * nl, math.inf)])
    T_lo = 2.0 * cfg.Ts * N / 10
    lbx = np.concatenate([[T_lo], np.tile(lbz, N + 1), np.tile(-amax, N)])
    ubx = np.concatenate([[60.0], np.tile(ubz, N + 1), np.tile(amax, N)])
    x0 = _initial_guess(warm, q0, qT, z0, n, nl, N)
    sol, ok, it1, status = _solve(x, T + reg, g, lbx, ubx, x0, cfg.max_iter, f"plan1_{label}")
    if not ok:
        raise PlanError(f"{label}: no plan within the limits (stage 1: ipopt {status}); the limit "
                        f"{math.degrees(cfg.alpha_lim):.3g} deg or the calm arrival may be unreachable")
    T1 = float(sol[0])
    Z1 = sol[1:1 + nz * (N + 1)].reshape(N + 1, nz).T
    U1 = sol[1 + nz * (N + 1):].reshape(N, n).T
    plan2 = _stage2(robot, step, prms, z0, qT, T1, Z1, U1, cfg, cos_lim, lbz, ubz, amax, wn, label)
    u, T2, it2 = plan2
    return LegPlan(u=u, T=T2, T_free=T1, iterations=it1 + it2, wall_s=time.perf_counter() - t_wall)


def _initial_guess(warm, q0, qT, z0, n, nl, N):
    if warm is not None:
        T, Q, QD, P, U = warm
        Z = np.vstack([Q.T, QD.T, *[P.T] * nl])
        return np.concatenate([[T], Z.T.ravel(), U.ravel()])
    s = np.linspace(0.0, 1.0, N + 1)
    blend = 3 * s**2 - 2 * s**3
    Q = q0[None, :] + blend[:, None] * (qT - q0)[None, :]
    Z = np.tile(z0, (N + 1, 1))
    Z[:, :n] = Q
    return np.concatenate([[1.0], Z.ravel(), np.zeros(N * n)])


def _stage2(robot, step, prms, z0, qT, T1, Z1, U1, cfg, cos_lim, lbz, ubz, amax, wn, label):
    """The plan on the command grid (module docstring), warm-started from stage 1."""
    n, nl = robot.n_joints, len(prms)
    nz = z0.size
    N1 = U1.shape[1]
    m = max(1, int(math.ceil(T1 / (N1 * cfg.Ts) - 1e-9)))
    N = int(math.ceil(T1 / (m * cfg.Ts) - 1e-9))
    T2 = N * m * cfg.Ts
    zs, us = ca.SX.sym("z", nz), ca.SX.sym("u", n)
    acc, zk = [], zs
    for _ in range(m):  # the interval's command periods, each state checked
        zk = step(zk, us, cfg.Ts)
        acc.append(zk)
    pcf = ca.Function("pc", [zs], [ca.vertcat(*_path_constraints(robot, zs, n, nl, cos_lim))])
    inner = ca.Function("inner", [zs, us], [zk, ca.horzcat(*[pcf(a) for a in acc])])
    Z = ca.MX.sym("Z", nz, N + 1)
    U = ca.MX.sym("U", n, N)
    Zn, PC = inner.map(N)(Z[:, :N], U)
    g = [(ca.vec(Zn - Z[:, 1:]), 0.0, 0.0), (Z[:, 0] - z0, 0.0, 0.0), (Z[:n, N] - qT, 0.0, 0.0),
         (Z[n:2 * n, N], 0.0, 0.0)]
    PCm = ca.reshape(PC, pcf.size1_out(0), N * m)  # (rows, N m): every command period's
    g.append((ca.vec(PCm[0:2, :]), -UPRIGHT_TOL, UPRIGHT_TOL))  # u is held m periods: upright to a tolerance
    if cos_lim is not None:
        g.append((ca.vec(PCm[2:, :]), 0.0, math.inf))
    for k in range(nl):
        d = Z[2 * n + 4 * k:2 * n + 4 * k + 4, N]
        e = (d[0] - math.pi / 2) ** 2 + (d[1] / wn) ** 2 + d[2] ** 2 + (d[3] / wn) ** 2
        g.append((e, -math.inf, cfg.residual ** 2))
    x = ca.vertcat(ca.vec(Z), ca.vec(U))
    lbx = np.concatenate([np.tile(lbz, N + 1), np.tile(-amax, N)])
    ubx = np.concatenate([np.tile(ubz, N + 1), np.tile(amax, N)])
    t1 = np.linspace(0.0, T1, N1 + 1)
    t2 = np.linspace(0.0, T2, N + 1)
    Zg = np.array([np.interp(np.minimum(t2, T1), t1, Z1[i]) for i in range(nz)])
    Ug = np.array([np.interp(np.minimum(t2[:-1] + 0.5 * m * cfg.Ts, T1), 0.5 * (t1[1:] + t1[:-1]), U1[i])
                   for i in range(n)])
    x0 = np.concatenate([Zg.T.ravel(), Ug.T.ravel()])
    sol, ok, it, status = _solve(x, 1e-3 * ca.sumsqr(U) / N, g, lbx, ubx, x0, cfg.max_iter, f"plan2_{label}")
    if not ok:
        raise PlanError(f"{label}: no plan on the {cfg.Ts * 1e3:g} ms command grid (stage 2: ipopt {status})")
    Uc = np.clip(sol[nz * (N + 1):].reshape(N, n), -amax, amax)  # ipopt's bounds hold to 1e-8 relative
    return np.repeat(Uc, m, axis=0), T2, it


def replay(robot, q0, p0, u, params, Ts: float):
    """Integrate the piecewise-constant joint accelerations ``u`` (K, n) through the simulator's
    plant (:class:`slosh_toolkit.closed_loop.Plant`) from rest at ``q0`` with the liquid at ``p0``;
    returns ``(q, qd, p)`` (K+1 rows each)."""
    from slosh_toolkit.closed_loop import Plant

    plant = Plant(robot, params.vector(), Ts, q0)
    plant.p = np.asarray(p0, float).copy()
    Q, QD, P = [plant.q.copy()], [plant.qd.copy()], [plant.p.copy()]
    for uk in np.asarray(u, float):
        plant.step(uk)
        Q.append(plant.q.copy())
        QD.append(plant.qd.copy())
        P.append(plant.p.copy())
    return np.array(Q), np.array(QD), np.array(P)


def warm_from_run(res, t0: float, t1: float, N: int):
    """A stage-1 warm start from a closed-loop run's samples between ``t0`` and ``t1`` [s]:
    ``(T, Q, QD, P, U)`` on ``N`` intervals."""
    if not (t1 > t0):
        raise InputError(f"the warm start needs a leg of positive duration, got {t0} .. {t1} s")
    tn = np.linspace(t0, t1, N + 1)
    tm = 0.5 * (tn[1:] + tn[:-1])

    def at(a, tt):
        return np.array([np.interp(tt, res.t, a[:, i]) for i in range(a.shape[1])]).T

    return t1 - t0, at(res.q, tn), at(res.qd, tn), at(res.p, tn), at(res.qdd, tm)
