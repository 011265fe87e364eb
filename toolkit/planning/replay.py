"""A plan's joint motion through the simulator's plant, and the joint-space pieces the planners
share: the replay (:func:`replay`, :func:`replay_peak`), the command grid's accelerations
(:func:`grid_accelerations`), the warm start from a closed-loop run (:func:`warm_from_run`) and
the rule of a sample at rest (:func:`moving`)."""

from __future__ import annotations

import math

import numpy as np

from slosh_toolkit.errors import InputError
from slosh_toolkit.planning.axis import axis_angle

__all__ = ["command_grid", "grid_accelerations", "replay", "replay_peak", "warm_from_run", "moving", "MOVING_SPEED"]

MOVING_SPEED = 1e-6  # [rad/s] a sample with every joint slower than this is at rest


def moving(qd):
    """Whether the robot moves: some joint faster than :data:`MOVING_SPEED` [rad/s].

    Parameters
    ----------
    qd : array_like, shape (n,) or (K, n)
        Joint velocities [rad/s] of one sample or of K.

    Returns
    -------
    bool or numpy.ndarray of bool, shape (K,)
    """
    qd = np.abs(np.asarray(qd, float))
    if qd.ndim == 1:
        return bool(np.max(qd) > MOVING_SPEED)
    return np.max(qd, axis=1) > MOVING_SPEED


def _alpha(P):
    from slosh_toolkit.liquid.pendulum import sloshing_angle

    return sloshing_angle(P[:, 0], P[:, 2])


def grid_accelerations(dqd, q0, qT, Ts: float, qd0=None) -> np.ndarray:
    """Piecewise-constant joint accelerations ``u (K, n)`` [rad/s^2] of a motion from rest at
    ``q0`` whose velocity change at the period boundaries ``k Ts`` is ``dqd (K+1, n)`` [rad/s]
    (``dqd[0] = 0``), with the arrival at ``qT`` at rest made exact by the least-norm change of
    the accelerations (the joints are linear in them: ``q_K = q0 + K Ts qd0 + sum_j (K - j - 1/2)
    Ts^2 u_j``, ``qd_K = qd0 + Ts sum_j u_j``; the change is of the order of the velocity samples'
    own error). ``qd0`` (n,) [rad/s]: a moving start's joint velocity (an emergency stop's,
    :mod:`slosh_toolkit.planning.stops`; None: from rest)."""
    u = np.diff(np.asarray(dqd, float), axis=0) / Ts
    K = u.shape[0]
    a = np.full(K, Ts)
    b = (K - np.arange(K) - 0.5) * Ts ** 2
    M = np.vstack([a, b])  # (2, K)
    dq = np.asarray(qT, float) - np.asarray(q0, float)
    if qd0 is None:
        rhs = np.vstack([-(a @ u), dq - (b @ u)])  # (2, n)
    else:
        v0 = np.asarray(qd0, float)
        rhs = np.vstack([-v0 - (a @ u), dq - K * Ts * v0 - (b @ u)])
    return u + M.T @ np.linalg.solve(M @ M.T, rhs)


def command_grid(T1, U1, q0, qT, Ts: float, qd0=None):
    """Stage 2: the stage-1 plan on the command grid of ``K = ceil(T1 / Ts)`` periods. Each
    period's acceleration is the stage-1 plan's average over it (zero after ``T1``), so the joint
    velocity at every period boundary is the stage-1 plan's (:func:`grid_accelerations`; ``qd0``
    (n,) [rad/s], a moving start's). Returns ``u (K, n)`` and ``K Ts``."""
    N, n = U1.shape
    K = max(1, int(math.ceil(T1 / Ts - 1e-9)))
    edges = np.linspace(0.0, T1, N + 1)
    Icum = np.vstack([np.zeros((1, n)), np.cumsum(U1 * (T1 / N), axis=0)])  # integral of u at the edges
    tk = np.arange(K + 1) * Ts
    dqd = np.column_stack([np.interp(tk, edges, Icum[:, i]) for i in range(n)])
    return grid_accelerations(dqd, q0, qT, Ts, qd0), K * Ts


def replay(robot, q0, p0, u, params, Ts: float, pivot: float = 0.0, qd0=None):
    """Integrate the piecewise-constant joint accelerations ``u`` (K, n) through the simulator's
    plant (:class:`slosh_toolkit.control.closed_loop.Plant`, its pendulum's pivot ``pivot`` [m] up the
    container's axis) from rest at ``q0`` (moving at ``qd0`` (n,) [rad/s] when given: an emergency
    stop's start) with the liquid at ``p0``; returns ``(q, qd, p)`` (K+1 rows each)."""
    from slosh_toolkit.control.closed_loop import Plant

    plant = Plant(robot, params.vector(), Ts, q0, pivot=pivot)
    plant.p = np.asarray(p0, float).copy()
    if qd0 is not None:
        plant.qd = np.asarray(qd0, float).copy()
    Q, QD, P = [plant.q.copy()], [plant.qd.copy()], [plant.p.copy()]
    for uk in np.asarray(u, float):
        plant.step(uk)
        Q.append(plant.q.copy())
        QD.append(plant.qd.copy())
        P.append(plant.p.copy())
    return np.array(Q), np.array(QD), np.array(P)


def replay_peak(robot, q0, u, params, Ts: float, wn_scale: float = 1.0, rest: int = 0, tilted: bool = False,
                pivot: float = 0.0) -> float:
    """The peak sloshing angle [rad] of :func:`replay` from rest with the liquid at rest, the
    plant's ``wn`` at ``wn_scale`` times ``params``' (model error) and ``rest`` periods at rest
    after ``u``; ``tilted``: the angle to the container's axis (:func:`axis_angle`), the pendulum's
    pivot ``pivot`` [m] up the axis."""
    from slosh_toolkit.liquid.pendulum import SloshParams, rest_state

    u = np.asarray(u, float)
    if rest:
        u = np.vstack([u, np.zeros((int(rest), u.shape[1]))])
    prm = params if wn_scale == 1.0 else SloshParams(wn=params.wn * wn_scale, xi=params.xi, g=params.g)
    Q, _, P = replay(robot, q0, rest_state(), u, prm, Ts, pivot)
    return float(np.max(axis_angle(robot, Q, P) if tilted else _alpha(P)))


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
