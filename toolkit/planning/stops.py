"""Emergency stops of a planned motion, planned ahead (``slosh plan --stops``; issue 33).

A tilted plan leans the container into its acceleration; none of the on-line controllers can
take over from a tilted, moving state (they keep the container upright: docs/controller.md,
"Tilting on-line"). And the stop itself is an optimal control problem: from a state moving at
up to 1.6 m/s with the container 20 deg over, the fastest motion to rest that keeps the liquid's
angle to the axis within the limit and arrives upright and calm. Solved on-line it takes seconds
(ipopt, 26-248 iterations, 4-58 s measured on thesis-sim and the UR5 task), far beyond a command
period.

So the stops are planned *ahead*, offline, beside the plan: every ``every`` seconds of the
motion a stop from the plan's state there (:class:`slosh_toolkit.planning.receding.RecedingPlanner`
with the plan's tilt and pivot, to rest anywhere: ``qT = None``), put on the command grid
(:func:`slosh_toolkit.planning.replay.command_grid` from the moving start) and replayed through
the simulator's plant from that state. At run time a stop requested at ``t`` follows the plan to
the next stored stop (at most ``every`` later) and then that stop: table look-ups, real time on
any target (:func:`stopped_motion`). Samples at rest (the dwells, the end) need no stop: the
robot holds still.

A stop is accepted only when its replay holds the limit within ``ACCEPT_DEG``, arrives calm
(``residual``) and upright within 0.1 deg; otherwise
:class:`slosh_toolkit.planning.planner.PlanError` names the stop and what it broke.

A stop is planned from the plan's own margin below the limit
(:attr:`slosh_toolkit.planning.planner.PlanConfig.first_margin`) and no slower than the plan's own
way to rest from its start (the rest of the leg), so that way is always within its problem. Each
stop is solved from a guess that brakes every joint along its velocity
(:meth:`slosh_toolkit.planning.receding.RecedingPlanner.braking_guess`). Where ipopt finds no stop
from it, the stop is solved again from the plan's own way to rest (:func:`remainder_guess`: the
rest of the leg, to its arrival), a point that already holds the limit and arrives upright and
calm, so ipopt starts inside the feasible set.

A stop is the *fastest* to rest, not the shortest: its travel (``distance``) is reported, and where
the plan itself comes to rest no later (near an arrival), :func:`stopped_motion` follows the plan.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import ParameterError, raise_if_interrupted
from slosh_toolkit.planning.axis import axis_angle, tilt_angle
from slosh_toolkit.planning.planner import ACCEPT_DEG, PlanError, amplitude
from slosh_toolkit.planning.replay import MOVING_SPEED, command_grid, moving, replay

__all__ = ["StopPlan", "StopFailure", "check_spacing", "plan_stops", "stopped_motion", "export_stops_csv",
           "remainder_guess", "own_rest", "stops_error_peaks", "STOP_INTERVALS", "STOP_HEADROOM", "STOP_ATTEMPTS",
           "STOP_STEP", "STOP_MAX_ITER", "MOVING_SPEED",
           "UPRIGHT_ARRIVAL"]

STOP_INTERVALS = 20  # shooting intervals of a stop [-]
STOP_HEADROOM = 2e-3  # a stop is planned within (1 - this) of the acceleration limits [-], then more if needed
STOP_ATTEMPTS = 5  # solves of one stop, each with the room its command grid's replay asked for (one more from
# the plan's own way to rest when braking finds none)
STOP_STEP = 0.015  # [s] the longest RK4 step of a stop's liquid (the planner's ``step``)
STOP_MAX_ITER = 150  # ipopt iterations of one stop's solve: those found took 26-130 each (measured)
UPRIGHT_ARRIVAL = math.radians(0.1)  # [rad] a stop ends upright within this (issue 33's arrival)


@dataclass(frozen=True)
class StopPlan:
    """One stored stop: it starts at the plan's time ``t0`` [s] (a command period, sample ``k0``)
    with the joint accelerations ``u`` (K, n) [rad/s^2] at the command period, ``T = K Ts`` [s]
    long; its replayed peak angle ``peak`` [rad] (to the container's axis for a tilted plan), the
    sloshing ``residual`` [rad] and the tilt ``end_tilt`` [rad] at rest, the task point's travel
    ``distance`` [m], and ipopt's ``iterations`` and ``wall_s`` [s]."""

    t0: float
    k0: int
    u: np.ndarray
    T: float
    peak: float
    residual: float
    end_tilt: float
    distance: float
    iterations: int
    wall_s: float
    guess: str = "braking"  # ipopt's guess, "braking" or "remainder" (remainder_guess); "plan": own_rest


def _angle(mp, Q, P) -> np.ndarray:
    from slosh_toolkit.liquid.pendulum import sloshing_angle

    return axis_angle(mp.robot, Q, P) if mp.cfg.max_tilt > 0.0 else sloshing_angle(P[:, 0], P[:, 2])


def check_spacing(every: float, Ts: float) -> int:
    """The stops' spacing ``every`` [s] in command periods of ``Ts`` [s]; ParameterError unless it
    is a multiple of ``Ts`` in [Ts, 10 s]."""
    m = every / Ts
    if not (math.isfinite(every) and 1.0 - 1e-9 <= m <= 10.0 / Ts + 1e-9 and abs(m - round(m)) < 1e-6):
        raise ParameterError(f"the stops' spacing must be a multiple of the command period {Ts:g} s in "
                             f"[{Ts:g}, 10] s, got {every!r} s")
    return int(round(m))


def _member(mp, member):
    """``(P (K, 4), params, pivot [m])`` of one liquid of a robust plan's spread along the plan:
    ``wn`` scaled by ``member[0]``, the pivot ``member[1]`` [m] above the plan's (the nominal one:
    the plan's own replay)."""
    from slosh_toolkit.liquid.pendulum import SloshParams, rest_state

    s, d = member
    h = mp.cfg.pivot + d
    if member == (1.0, 0.0):
        return mp.p, mp.params, h
    prm = SloshParams(wn=mp.params.wn * s, xi=mp.params.xi, g=mp.params.g)
    return replay(mp.robot, mp.q[0], rest_state(), mp.qdd[:-1], prm, mp.cfg.Ts, h)[2], prm, h


def plan_stops(mp, every: float, intervals: int = STOP_INTERVALS, progress=None) -> list[StopPlan]:
    """The stops of the planned motion ``mp`` (:class:`slosh_toolkit.planning.plan_run.MotionPlan`)
    from every ``every`` [s] of it (module notes), in time order.

    Parameters
    ----------
    mp : MotionPlan
        The plan: its robot, liquid, limit, tilt and pivot are the stops'.
    every : float
        [s] the stops' spacing, a multiple of the command period in [Ts, 10 s]: the longest a stop
        waits for its start.
    intervals : int
        Shooting intervals of each stop (8..200).
    progress : callable or None
        Called with a one-line message after each stop.

    Returns
    -------
    list of StopPlan
        A robust plan's stops hold the limit for the same liquids
        (:attr:`slosh_toolkit.planning.planner.PlanConfig.members`: ``wn`` and the pivot of its
        spread), each from its own liquid along the plan; their ``peak`` is the highest over them.

    Raises
    ------
    ParameterError
        ``every`` out of range.
    PlanError
        No stop at all could be planned. A single stop that cannot be planned, or whose replay
        breaks the limit, is not calm or not upright, is left out with a warning that names it
        (a stop asked for before it takes the next one: the summary's ``longest_wait_s``).
    """
    from slosh_toolkit.planning.receding import RecedingPlanner

    cfg = mp.cfg
    Ts = cfg.Ts
    step = check_spacing(every, Ts)
    robot, params, lim = mp.robot, mp.params, cfg.alpha_lim
    T_ref = max(0.2, min(float(mp.motion_time), 5.0) / 2.0)  # a first guess of a stop's length
    if mp.qdd_max is None:
        raise ParameterError("the plan does not say its joint acceleration limits (MotionPlan.qdd_max)")
    amax = np.asarray(mp.qdd_max, float)
    members = cfg.members  # a robust plan's stops hold the limit for the same liquids
    built: dict = {}

    def planner(T: float):
        """The stop problem whose RK4 steps suit a stop of ``T`` [s] (built once per step count)."""
        steps = max(1, int(math.ceil(T / intervals / STOP_STEP - 1e-9)))
        if steps not in built:
            built[steps] = RecedingPlanner(robot, params, amax, lim, N=intervals, T_ref=steps * intervals * STOP_STEP,
                                           residual=cfg.residual, max_tilt=cfg.max_tilt, pivot=cfg.pivot,
                                           members=members, step=STOP_STEP, cold_iter=STOP_MAX_ITER,
                                           envelope=False)  # replayed as planned: no QCQP's envelope to respect
        return built[steps]

    liquids = {m: _member(mp, m) for m in members}  # each member's liquid along the plan
    stops = []
    ks = [k for k in range(0, mp.t.size - 1, step) if moving(mp.qd[k])]
    for k in ks:
        try:
            stops.append(_plan_stop(mp, planner, T_ref, k, liquids, progress))
        except StopFailure as e:
            try:  # the plan's own way to rest is a stop too (near an arrival often the only one)
                stops.append(own_rest(mp, k, liquids, e.iterations, e.wall_s))
            except StopFailure as e_own:  # this sample goes without: a stop there waits for the next one
                warnings.warn(f"{e}; {e_own}; no stop stored there (a stop asked for before it takes the next one)",
                              stacklevel=2)
                continue
            if progress is not None:
                progress(f"{e}; the plan's own way to rest is stored there: {stops[-1].T:.3f} s to rest, peak "
                         f"{math.degrees(stops[-1].peak):.3f} deg")
    if ks and not stops:
        raise PlanError(f"no stop could be planned from any of the {len(ks)} samples (every {every:g} s)")
    return stops


def remainder_guess(mp, k: int, liquids: dict, N: int):
    """The plan's own way to rest from its sample ``k`` as a stop's guess ``(Z, U, T)``.

    The plan from ``k`` to its first sample at rest after it (the leg's arrival), ``T`` [s] long,
    on ``N`` equal intervals: the nodes ``Z`` (N+1, nz) are the plan's joint positions and velocities
    and each of its liquids' states (``liquids``: :func:`plan_stops`'s, in the order of
    ``mp.cfg.members``), linearly interpolated on the command grid; the controls ``U`` (N, n)
    [rad/s^2] are the velocity changes of the intervals over their length. The plan holds the limit
    and arrives upright and calm, so the guess is (up to the interpolation) a feasible stop.

    Raises
    ------
    ParameterError
        ``k`` is not a sample of the plan before its last, or ``N < 1``.
    """
    last = mp.t.size - 1
    if not 0 <= k < last or N < 1:
        raise ParameterError(f"a stop's guess needs a sample 0 <= k < {last} and N >= 1, got k = {k}, N = {N}")
    Ts = mp.cfg.Ts
    j = _rest_after(mp, k)
    T = (j - k) * Ts
    tn = np.linspace(0.0, T, N + 1) / Ts + k  # the nodes in command periods
    cols = [mp.q, mp.qd, *[liquids[m][0] for m in mp.cfg.members]]
    grid = np.arange(mp.t.size, dtype=float)
    Z = np.column_stack([np.interp(tn, grid, c[:, i]) for c in cols for i in range(c.shape[1])])
    n = mp.q.shape[1]
    U = np.diff(Z[:, n:2 * n], axis=0) / (T / N)
    return Z, U, T


class StopFailure(PlanError):
    """One stop could not be planned or accepted (:func:`plan_stops` then stores the plan's own
    way to rest, or skips the sample with a warning); ``iterations`` and ``wall_s`` [s]: ipopt's
    spent on it."""

    def __init__(self, message: str, iterations: int = 0, wall_s: float = 0.0) -> None:
        super().__init__(message)
        self.iterations, self.wall_s = int(iterations), float(wall_s)


def _plan_stop(mp, planner, T_ref: float, k: int, liquids: dict, progress) -> StopPlan:
    """The stop from the plan's sample ``k`` (:func:`plan_stops`): ``planner(T)`` gives the
    problem for a stop of about ``T`` [s], ``T_ref`` the first guess. A stop whose replay is not
    accepted is solved again: on finer RK4 steps when it is longer than its problem's steps suit
    (the liquid's integration error shows in the replay), else with the room the replay asked for
    (the margin below the limit, the calm arrival's bound)."""
    cfg, n = mp.cfg, mp.robot.n_joints
    Ts, lim, members = cfg.Ts, cfg.alpha_lim, cfg.members
    amax = np.asarray(mp.qdd_max, float)
    z0 = np.concatenate([mp.q[k], mp.qd[k], *[liquids[m][0][k] for m in members]])
    label = f"the stop at {k * Ts:.3f} s"
    T_own = (_rest_after(mp, k) - k) * Ts  # no slower than the plan's own way to rest
    pl = planner(min(T_ref, T_own))
    head, margin, calm_to, iters, wall = STOP_HEADROOM, cfg.first_margin, 0.9 * cfg.residual, 0, 0.0
    excess, P, peak, calm, guess = 0.0, None, math.inf, math.inf, None
    for _ in range(STOP_ATTEMPTS + 1):  # the command grid's own error, measured, gives room
        sol = pl.solve(z0, None, None, qdd_max=(1.0 - head) * amax, margin=margin, residual=calm_to, guess=guess,
                       T_max=T_own)
        raise_if_interrupted()
        iters += sol.iterations
        wall += sol.wall_s
        if not sol.ok:
            if P is not None and excess <= 0.0 and calm <= cfg.residual and \
                    (not math.isfinite(lim) or peak <= lim + math.radians(ACCEPT_DEG)):
                break  # the last replayed stop is within the acceptance: keep it
            if guess is None and P is None:  # none from braking: from the plan's own way to rest
                guess = remainder_guess(mp, k, liquids, pl.N)
                pl = planner(guess[2])
                continue
            raise StopFailure(f"{label}: ipopt found no stop within the limits, from braking nor from the plan's "
                              f"own way to rest ({sol.iterations} iterations)", iters, wall)
        u, T = command_grid(sol.T, sol.U, mp.q[k], sol.Z[-1, :n], Ts, qd0=mp.qd[k])
        excess = float(np.max(np.abs(u) / amax)) - 1.0
        if excess > 0.0:
            head += 2.0 * excess
            continue
        Q, P, peak, calm = _judge(mp, k, u, liquids)
        if (not math.isfinite(lim) or peak <= lim) and calm <= cfg.residual:
            break
        if planner(sol.T).steps > pl.steps:  # longer than its steps suit: first the steps for its length
            pl = planner(sol.T)
            continue
        if math.isfinite(lim) and peak > lim:
            margin += peak - lim + math.radians(0.005)
        if calm > cfg.residual:
            calm_to *= 0.95 * cfg.residual / calm
    if P is None:
        raise StopFailure(f"{label}: no stop within the joint limits in {STOP_ATTEMPTS + 1} solves", iters, wall)
    if excess > 0.0:
        raise StopFailure(f"{label}: the command-grid stop exceeds the joint acceleration limits by "
                          f"{100 * excess:.3g} %", iters, wall)
    try:
        stop = _accepted(mp, k, u, Q, P, peak, calm, iters, wall, "braking" if guess is None else "remainder", label)
    except StopFailure as e:
        raise StopFailure(str(e), iters, wall) from None
    if progress is not None:
        progress(f"{label}: {T:.3f} s to rest, {stop.distance * 1e3:.0f} mm on, peak "
                 f"{math.degrees(peak):.3f} deg, {iters} iterations, {wall:.2f} s"
                 + (" (from the plan's own way to rest)" if guess is not None else ""))
    return stop


def _rest_after(mp, k: int) -> int:
    """The plan's first sample at rest after ``k`` (its last if none)."""
    last = mp.t.size - 1
    return next((i for i in range(k + 1, last + 1) if not moving(mp.qd[i])), last)


def _judge(mp, k: int, u, liquids: dict):
    """The commands ``u`` (K, n) from the plan's sample ``k`` replayed through the plant:
    ``(Q, P, peak, calm)``, the peak [rad] the highest over the plan's liquids
    (:attr:`slosh_toolkit.planning.planner.PlanConfig.members`), the sloshing left [rad] the
    model's."""
    cfg, robot, Ts = mp.cfg, mp.robot, mp.cfg.Ts
    Q, _, P = replay(robot, mp.q[k], mp.p[k], u, mp.params, Ts, cfg.pivot, mp.qd[k])
    peak = float(np.max(_angle(mp, Q, P)))
    for m in cfg.members:  # the robust plan's other liquids
        if m != (1.0, 0.0):
            prm, h = liquids[m][1:]
            Pm = replay(robot, mp.q[k], liquids[m][0][k], u, prm, Ts, h, mp.qd[k])[2]
            peak = max(peak, float(np.max(_angle(mp, Q, Pm))))
    return Q, P, peak, amplitude(P[-1], mp.params.wn)


def _accepted(mp, k, u, Q, P, peak, calm, iters, wall, guess, label) -> StopPlan:
    """The stop from sample ``k`` once its replay is within the acceptance (the module notes),
    else :class:`StopFailure` naming what it broke."""
    cfg, robot, lim = mp.cfg, mp.robot, mp.cfg.alpha_lim
    end_tilt = float(tilt_angle(robot, Q[-1:])[0])
    if math.isfinite(lim) and peak > lim + math.radians(ACCEPT_DEG):
        raise StopFailure(f"{label}: the replay breaks the limit: peak {math.degrees(peak):.3f} deg > "
                          f"{math.degrees(lim):.3g} + {ACCEPT_DEG} deg")
    if calm > cfg.residual * (1 + 1e-6) or end_tilt > UPRIGHT_ARRIVAL:
        raise StopFailure(f"{label}: the replay does not end calm and upright: {math.degrees(calm):.3f} deg of "
                          f"sloshing (at most {math.degrees(cfg.residual):.3g}), tilt {math.degrees(end_tilt):.3f} "
                          f"deg (at most {math.degrees(UPRIGHT_ARRIVAL):.3g})")
    x = robot.fk_batch(np.vstack([mp.q[k], Q[-1]]))
    return StopPlan(t0=k * cfg.Ts, k0=k, u=np.asarray(u, float), T=u.shape[0] * cfg.Ts, peak=peak, residual=calm,
                    end_tilt=end_tilt, distance=float(np.linalg.norm(x[1, :3] - x[0, :3])), iterations=iters,
                    wall_s=wall, guess=guess)


def own_rest(mp, k: int, liquids: dict, iterations: int = 0, wall_s: float = 0.0) -> StopPlan:
    """The plan's own way to rest from its sample ``k`` (the rest of the leg, to its arrival) as a
    stored stop (``guess = "plan"``), accepted as any other: :func:`plan_stops` stores it where
    ipopt finds no faster stop (near an arrival, the only one). ``liquids`` as in
    :func:`remainder_guess`; ``iterations`` and ``wall_s`` [s]: ipopt's spent on the stop it
    replaces. Raises :class:`StopFailure` when its replay is not accepted."""
    j = _rest_after(mp, k)
    u = mp.qdd[k:j]
    Q, P, peak, calm = _judge(mp, k, u, liquids)
    return _accepted(mp, k, u, Q, P, peak, calm, iterations, wall_s, "plan",
                     f"the plan's own way to rest from {k * mp.cfg.Ts:.3f} s")


def stopped_motion(mp, stops, t_stop: float):
    """The motion when a stop is requested at ``t_stop`` [s]: the plan up to the first stored stop
    at or after ``t_stop``, then that stop, replayed through the plant; or the plan up to its
    first sample at rest, held there, when the plan comes to rest (a dwell, the end) no later than
    that stop would (near an arrival the plan's own braking is the faster stop: measured on
    thesis-sim, the stored stop takes about as long as the rest of the plan at the median, and
    up to 5 times as long near the arrival).

    Returns
    -------
    dict
        ``t`` (K,) [s], ``q``, ``qd`` (K, n), ``qdd`` (K, n) (the last row 0), ``p`` (K, 4), ``alpha``
        (K,) [rad] (to the axis when tilted), ``tilt`` (K,) [rad] the container's, ``switch`` [s]
        (the stop's start; NaN: no stop was needed), ``rest`` [s] (the time the robot came to rest).
    """
    Ts = mp.cfg.Ts
    last = mp.t.size - 1
    k_req = min(int(math.ceil(max(float(t_stop), 0.0) / Ts - 1e-9)), last)
    k_at = _rest_after(mp, k_req - 1)  # the plan at rest on its own, from the request's sample on
    after = [s for s in stops if s.k0 >= k_req]
    if not after or k_at <= after[0].k0 + after[0].u.shape[0]:  # the plan at rest first: follow it, hold
        j = k_at
        while j > 0 and not moving(mp.qd[j - 1]):  # the start of that rest
            j -= 1
        q, qd, p = mp.q[:k_at + 1], mp.qd[:k_at + 1], mp.p[:k_at + 1]
        qdd = np.vstack([mp.qdd[:k_at], np.zeros((1, q.shape[1]))])
        return {"t": np.arange(q.shape[0]) * Ts, "q": q, "qd": qd, "qdd": qdd, "p": p,
                "alpha": _angle(mp, q, p), "tilt": tilt_angle(mp.robot, q), "switch": math.nan, "rest": j * Ts}
    s = after[0]
    k = s.k0
    Q, QD, P = replay(mp.robot, mp.q[k], mp.p[k], s.u, mp.params, Ts, mp.cfg.pivot, mp.qd[k])
    q = np.vstack([mp.q[:k], Q])
    qd = np.vstack([mp.qd[:k], QD])
    p = np.vstack([mp.p[:k], P])
    qdd = np.vstack([mp.qdd[:k], s.u, np.zeros((1, q.shape[1]))])
    return {"t": np.arange(q.shape[0]) * Ts, "q": q, "qd": qd, "qdd": qdd, "p": p, "alpha": _angle(mp, q, p),
            "tilt": tilt_angle(mp.robot, q), "switch": k * Ts, "rest": (k + s.u.shape[0]) * Ts}


def stops_error_peaks(mp, stops, scales=(0.9, 1.1)) -> dict:
    """The stops with a liquid that is not the model's: for each of ``scales``, the highest angle
    [rad] over ``stops`` (to the axis when tilted) with the plant's ``wn`` that many times the
    model's, the liquid driven along the plan to each stop's start and then through the stop (the
    same joint motion: :meth:`slosh_toolkit.planning.plan_run.MotionPlan.model_error_peaks` for
    the stops). {} without stops."""
    if not stops:
        return {}
    Ts, out = mp.cfg.Ts, {}
    for sc in scales:
        P_plan, prm, h = _member(mp, (float(sc), 0.0))
        peak = 0.0
        for st in stops:
            Q, _, P = replay(mp.robot, mp.q[st.k0], P_plan[st.k0], st.u, prm, Ts, h, mp.qd[st.k0])
            peak = max(peak, float(np.max(_angle(mp, Q, P))))
        out[float(sc)] = peak
    return out


def export_stops_csv(mp, path, period: float | None = None, degrees: bool = False) -> int:
    """Write the stored stops' joint positions (``slosh plan --export-stops``): a header
    ``stop,t_s,q1_rad,...`` (``_deg`` with ``degrees``), then for each stop m (0, 1, ...) a row
    every ``period`` [s] (the command period by default) from its start ``t0`` (the plan's state
    there: where the robot leaves the plan) to its rest, ``t_s`` on the plan's time; exact (the
    joints are piecewise quadratic), ``%.17g``. Returns the number of rows."""
    from slosh_toolkit.errors import InputError
    from slosh_toolkit.files.outputs import atomic_output

    Ts = mp.cfg.Ts
    period = Ts if period is None else float(period)
    if not (1e-4 <= period <= 1.0):
        raise InputError(f"the export period must be in [1e-4, 1] s, got {period!r}")
    rows = []
    for m, st in enumerate(mp.stops):
        K = st.u.shape[0]
        q = [mp.q[st.k0]]
        qd = [mp.qd[st.k0]]
        for uk in st.u:  # eq. 4.2, the plant's joints
            q.append(q[-1] + Ts * qd[-1] + 0.5 * Ts * Ts * uk)
            qd.append(qd[-1] + Ts * uk)
        q, qd = np.array(q), np.array(qd)
        u = np.vstack([st.u, np.zeros((1, q.shape[1]))])
        tau = np.arange(0.0, K * Ts + 1e-12, period)
        k = np.minimum((tau / Ts + 1e-9).astype(int), K)
        d = tau - k * Ts
        Q = q[k] + qd[k] * d[:, None] + 0.5 * u[k] * (d ** 2)[:, None]
        rows.append(np.column_stack([np.full(tau.size, m), st.t0 + tau, np.degrees(Q) if degrees else Q]))
    n = mp.robot.n_joints
    unit = "deg" if degrees else "rad"
    header = "stop,t_s," + ",".join(f"q{j + 1}_{unit}" for j in range(n))
    table = np.vstack(rows) if rows else np.zeros((0, n + 2))
    with atomic_output(path) as tmp:
        np.savetxt(tmp, table, delimiter=",", header=header, comments="", fmt=["%d", "%.17g"] + ["%.17g"] * n)
    return int(table.shape[0])
