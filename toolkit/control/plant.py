"""The simulated plant of the closed loop: the robot integrates the commanded joint
acceleration exactly (eq. 4.2), and the nonlinear liquid is driven by the container's
acceleration along that exact, piecewise-quadratic joint motion (the thesis's virtual loop,
Fig. 4.5).

Over a step ``[t_k, t_k + Ts)`` with joint acceleration ``u``:
``q(tau) = q_k + qd_k tau + u tau^2 / 2``, ``qd(tau) = qd_k + u tau``, and the fulcrum
acceleration is ``J(q(tau)) u + Jdot(q(tau), qd(tau)) qd(tau)`` (rows x, y, z), evaluated at
every Runge-Kutta stage: the liquid sees the true, continuously varying container
acceleration, not a sampled one.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from slosh_toolkit.robots.container_axis import joint_pivot_acceleration
from slosh_toolkit.robots.irb140 import IRB140
from slosh_toolkit.liquid.pendulum import pendulum_rhs

__all__ = ["plant_function", "integrate_joints"]


@functools.lru_cache(maxsize=8)
def _plant(robot_key: int, robot: IRB140, substeps: int, pivot: float = 0.0) -> ca.Function:
    n = getattr(robot, "n_joints", 6)
    p = ca.SX.sym("p", 4)
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    u = ca.SX.sym("u", n)
    prm = ca.SX.sym("prm", 3)
    Ts = ca.SX.sym("Ts")
    f = pendulum_rhs()

    def acc(tau):
        qt = q + qd * tau + 0.5 * u * tau**2
        return joint_pivot_acceleration(robot, qt, qd + u * tau, u, pivot)  # up the axis when tilting

    h = Ts / substeps
    x = p
    for i in range(substeps):
        t0 = i * h
        a0, am, a1 = acc(t0), acc(t0 + 0.5 * h), acc(t0 + h)
        k1 = f(x, a0, prm)
        k2 = f(x + 0.5 * h * k1, am, prm)
        k3 = f(x + 0.5 * h * k2, am, prm)
        k4 = f(x + h * k3, a1, prm)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    xdd0 = ca.mtimes(robot.jac(q), u) + robot.jdot_qd(q, qd)
    return ca.Function("plant_step", [p, q, qd, u, prm, Ts], [x, xdd0],
                       ["p", "q", "qd", "u", "prm", "Ts"], ["p_next", "xdd"])


def plant_function(robot: IRB140, substeps: int = 4, pivot: float = 0.0) -> ca.Function:
    """``plant_step(p[4], q[n], qd[n], u[n], prm[3], Ts) -> p_next[4], xdd[6]``: the pendulum
    state after one step (RK4 with ``substeps`` sub-steps) and the task acceleration at its
    start. ``pivot`` [m]: the pendulum's pivot that far up the container's axis from the task
    point, driven by its acceleration ``a + pivot c''`` (:mod:`slosh_toolkit.liquid.tilt`; 0, the
    default, the task point: the thesis's, and the same for an upright container)."""
    return _plant(id(robot), robot, substeps, float(pivot))


def integrate_joints(q: np.ndarray, qd: np.ndarray, u: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4.2: ``q + Ts qd + Ts^2 u / 2`` and ``qd + Ts u`` (exact for a constant ``u``)."""
    return q + Ts * qd + 0.5 * Ts * Ts * u, qd + Ts * u
