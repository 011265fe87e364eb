r"""Playing a plan with the loop closed on the liquid (issue 33): time-varying LQR gains along a
plan (upright or tilted), for the player of :mod:`slosh_toolkit.planning.playback` and its C twin
``codegen/runtime/slosh_play.c`` (``slosh hil --plan P --track liquid``).

A played plan's joint PD brings the robot back to the plan, but not the liquid: the plan keeps
the liquid at its limit, so a repeated command or a liquid off the model (its frequency 10 % off)
pushes it over (measured on the tilted thesis-sim plan at 10 deg: 10.03-19.64 deg on the HIL
target with 5 % of the packets dropped, seeds 0-5; 15.4 and 18.7 deg with the plant's ``wn`` at
0.9 and 1.1 times the plan's).

The tracker linearises the plant's step (:func:`slosh_toolkit.control.plant.plant_function`, the
pendulum pivoting at the plan's pivot up the container's axis) along the plan's own motion: the
state :math:`z = (q, \dot q, p)` (``2 n + 4``: joints [rad], their rates [rad/s], the pendulum's
:math:`(\vartheta, \dot\vartheta, \varphi, \dot\varphi)` of eq. 4.9), the input the joint
acceleration :math:`u` (eq. 4.2, exact over a period),

.. math:: \delta z_{k+1} = A_k\, \delta z_k + B_k\, \delta u_k, \qquad
    A_k = \partial f / \partial z, \quad B_k = \partial f / \partial u \ \text{at}\ (z_k, u_k),

and the backward Riccati recursion of the cost
:math:`\sum_k \delta z_k^T W \delta z_k + \delta u_k^T R\, \delta u_k` (:class:`TrackingWeights`)
from the rest at the plan's end (the last period's model iterated ``tail`` times) gives

.. math:: K_k = (R + B_k^T P_{k+1} B_k)^{-1} B_k^T P_{k+1} A_k, \qquad
    P_k = W + A_k^T P_{k+1} (A_k - B_k K_k),

the command :math:`u = u_k - K_k (z - z_k)`, clipped to the joint limits. On the plan (``z =
z_k``) it is the row itself; the gains are kept every ``every`` rows (held between: the gains
change slowly, measured within 0.02 deg of the peak of gains on every row).

The corrections need room beside the plan's rows: a plan at all of the joint limits (a
time-optimal one rides them) clips them away, and clipped corrections can make the liquid worse;
plan with :attr:`slosh_toolkit.planning.planner.PlanConfig.accel_share` below 1 (``slosh plan
--accel-share 0.85``).

The gains are computed offline, once per plan (a few seconds; :func:`tracking_gains`); on-line the
player multiplies one ``n x (2 n + 4)`` matrix per cycle: no solve, real time on any target. The
stored stops are played with the joint PD (their own plan); after the plan's last row the robot
holds its arrival (PD).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import DataError, ParameterError, check_positive

__all__ = ["TrackingWeights", "TrackingGains", "tracking_gains", "reference_motion", "MAX_GAINS", "GAIN_EVERY",
           "TRACK_MODES"]

#: The C player's capacity of gain matrices (``slosh_play.h``).
MAX_GAINS = 512
#: The rows between two stored gains, at the least [-] (20 ms at 4 ms).
GAIN_EVERY = 5
#: ``slosh hil --track``: the joint PD alone (the default: the plan's rows), or the liquid too.
TRACK_MODES = ("joints", "liquid")


@dataclass(frozen=True)
class TrackingWeights:
    """The tracking's quadratic cost per period (:mod:`slosh_toolkit.planning.tracking`).

    Attributes
    ----------
    q : float
        Joint position error [1/rad^2].
    qd : float
        Joint rate error [s^2/rad^2].
    liquid : float
        The pendulum's angles' error :math:`\\vartheta, \\varphi` [1/rad^2].
    liquid_rate : float
        Their rates' error [s^2/rad^2].
    u : float
        The joint acceleration's departure from the row [s^4/rad^2].

    The defaults, measured on the tilted thesis-sim plan at 10 deg planned at 85 % of the joint
    acceleration limits (``accel_share``) and played within all of them, on the simulator's plant:
    the peak 9.995-10.45 deg with 5 % of the commands lost, seeds 0-5 (the PD alone: 10.00-10.58),
    10.6 and 10.3 deg with the plant's ``wn`` at 0.9 and 1.1 times the plan's (the PD alone: 15.0
    and 16.0).
    """

    q: float = 1e4
    qd: float = 1e2
    liquid: float = 1e3
    liquid_rate: float = 10.0
    u: float = 1e-4

    def __post_init__(self) -> None:
        for name, unit in (("q", "1/rad^2"), ("qd", "s^2/rad^2"), ("liquid", "1/rad^2"),
                           ("liquid_rate", "s^2/rad^2"), ("u", "s^4/rad^2")):
            check_positive(f"the tracking weight {name}", getattr(self, name), unit)

    def matrices(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``W`` (2n+4, 2n+4) and ``R`` (n, n), diagonal."""
        w = [self.q] * n + [self.qd] * n + [self.liquid, self.liquid_rate, self.liquid, self.liquid_rate]
        return np.diag(w), self.u * np.eye(n)


@dataclass(frozen=True)
class TrackingGains:
    """The gains of a plan's tracking.

    Attributes
    ----------
    every : int
        Rows between two gains: gain ``g`` serves the rows ``g every .. (g+1) every - 1``.
    K : numpy.ndarray, shape (M, n, 2n+4)
        The gains [rad/s^2 per unit of each state], ``M = ceil(N / every)`` for the plan's N rows.
    p_ref : numpy.ndarray, shape (N+1, 4)
        The plan's liquid at its samples [rad, rad/s] (its replay through the plant).
    """

    every: int
    K: np.ndarray
    p_ref: np.ndarray

    def __post_init__(self) -> None:
        K, p = np.asarray(self.K, float), np.asarray(self.p_ref, float)
        if not (isinstance(self.every, int) and self.every >= 1):
            raise ParameterError(f"the gains' spacing every must be a positive number of rows, got {self.every!r}")
        if K.ndim != 3 or K.shape[2] != 2 * K.shape[1] + 4 or not 1 <= K.shape[0] <= MAX_GAINS:
            raise DataError(f"the tracking gains K must be (1..{MAX_GAINS}, n, 2n+4), got shape {K.shape}")
        if p.ndim != 2 or p.shape[1] != 4 or K.shape[0] != -(-(p.shape[0] - 1) // self.every):
            raise DataError(f"the plan's liquid p_ref must be (N+1, 4) with ceil(N / {self.every}) = {K.shape[0]} "
                            f"gains, got shape {p.shape}")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(p))):
            raise DataError("the tracking gains and the plan's liquid must be finite")

    @property
    def n(self) -> int:
        return int(np.asarray(self.K).shape[1])

    def gain(self, k: int) -> np.ndarray:
        """The gain (n, 2n+4) of row ``k``."""
        return np.asarray(self.K)[min(int(k) // self.every, np.asarray(self.K).shape[0] - 1)]


def reference_motion(play, robot, params):
    """The plan's motion on the exact plant: ``(Q, QD, P)`` (N+1 rows each) from rest at its start,
    the liquid at rest, the pendulum at the plan's pivot (:func:`slosh_toolkit.planning.replay.replay`)."""
    from slosh_toolkit.liquid.pendulum import rest_state
    from slosh_toolkit.planning.replay import replay

    return replay(robot, play.q0, rest_state(), play.qdd, params, play.Ts, play.pivot)


def _jacobians(robot, pivot: float, n: int):
    import casadi as ca

    from slosh_toolkit.control.plant import plant_function

    F = plant_function(robot, pivot=pivot)
    z, u, prm, Ts = ca.SX.sym("z", 2 * n + 4), ca.SX.sym("u", n), ca.SX.sym("prm", 3), ca.SX.sym("Ts")
    q, qd, p = z[:n], z[n:2 * n], z[2 * n:]
    p_next, _ = F(p, q, qd, u, prm, Ts)
    z_next = ca.vertcat(q + Ts * qd + 0.5 * Ts ** 2 * u, qd + Ts * u, p_next)
    return ca.Function("track_ab", [z, u, prm, Ts], [ca.jacobian(z_next, z), ca.jacobian(z_next, u)])


def tracking_gains(play, robot, params, weights: TrackingWeights | None = None, every: int | None = None,
                   tail: int = 250, progress=None) -> TrackingGains:
    """The time-varying LQR gains of ``play`` (a :class:`slosh_toolkit.planning.playback.PlayPlan`) on
    ``robot`` with the liquid ``params`` (module docstring).

    Parameters
    ----------
    weights : TrackingWeights, optional
        The cost (default :class:`TrackingWeights`).
    every : int, optional
        Rows between stored gains (default: :data:`GAIN_EVERY`, more when the plan has more than
        ``MAX_GAINS * GAIN_EVERY`` rows).
    tail : int
        Periods of the rest model iterated before the plan's last row (the cost to go at rest).
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    TrackingGains
    """
    weights = weights or TrackingWeights()
    N, n = play.qdd.shape
    if every is None:
        every = max(GAIN_EVERY, -(-N // MAX_GAINS))
    if not (isinstance(every, int) and every >= 1 and -(-N // every) <= MAX_GAINS):
        raise ParameterError(f"the gains' spacing every must be a number of rows >= {-(-N // MAX_GAINS)} for the "
                             f"plan's {N} rows (at most {MAX_GAINS} gains), got {every!r}")
    if not (isinstance(tail, int) and 0 <= tail <= 100000):
        raise ParameterError(f"the rest periods tail must be an integer in [0, 100000], got {tail!r}")
    Q, QD, P = reference_motion(play, robot, params)
    Z = np.hstack([Q, QD, P])
    ab = _jacobians(robot, float(play.pivot), n)
    prm = params.vector()
    W, R = weights.matrices(n)

    def lqr_step(A, B, S):
        G = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
        return G, W + A.T @ S @ (A - B @ G)

    A, B = (np.asarray(m) for m in ab(Z[N], np.zeros(n), prm, play.Ts))
    S = W.copy()
    for _ in range(tail):
        _, S = lqr_step(A, B, S)
    K = np.zeros((-(-N // every), n, 2 * n + 4))
    for k in range(N - 1, -1, -1):
        A, B = (np.asarray(m) for m in ab(Z[k], play.qdd[k], prm, play.Ts))
        G, S = lqr_step(A, B, S)
        if k % every == 0:
            K[k // every] = G
        if progress is not None and (N - k) % 100 == 0:
            progress(N - k, N)
    if not np.all(np.isfinite(K)):
        raise DataError("the tracking gains are not finite (the Riccati recursion diverged on this plan)")
    return TrackingGains(every=int(every), K=K, p_ref=P)
