"""The real-time MPC's problem and solver (``--controller mpc``, docs/mpc.md): a receding-horizon
optimal control problem in task space, re-solved every control period from the measured state,
whose first move is the reference of the thesis's spill QCQP (the last line, unchanged).

Model: the linear pendulum of eq. 4.10 (docs/errata.md 4) decouples into one planar pendulum
per horizontal axis, and is invariant under rotations about the vertical. The MPC works in the
motion's frame (``p`` along the horizontal direction from the start to the goal, ``q`` across
it, fixed per goal): the state of an axis is ``(e, v, s, s_dot)``, the position error to the
goal [m], the velocity [m/s] and the pendulum's deviation along the axis [rad, rad/s] (the
world's ``(-dphi, dtheta)`` rotated into the frame), driven by ``s_ddot = -wn^2 s - 2 xi wn
s_dot + a / L``. The input ``a`` is the container's acceleration along the axis [m/s^2], held
over each of the ``N`` nodes of ``h`` seconds (exact zero-order hold). Both axes have the same
constant condensed problem (one factorisation), only its vectors change each period; the
vertical axis and ``oz0`` follow the trajectory generator (no linear coupling with the liquid).

.. math::
    \\min_{u}\\ \\sum_{k=1}^{N} c_k (w_p e_k^2 + w_v v_k^2 + w_s E_k) + w_a u_{k-1}^2
    \\quad\\text{s.t.}\\quad |u_k| \\le \\bar a,\\ |v_k| \\le \\bar v,\\
    \\sqrt{E_k} \\le r

with :math:`E_k = s_k^2 + ((\\dot s_k + \\sigma s_k)/\\omega_d)^2` the axis's squared envelope of
the free response (the quantity the spill QCQP bounds after its pulse, :mod:`slosh_toolkit.liquid.
spill_constraint`; the planner's ``envelope`` rows), :math:`c_N = w_T` and :math:`c_k = 1` before.
The limit is shared between the axes, :math:`r_p = \\alpha_{lim}\\sqrt{1 - \\beta^2}`,
:math:`r_q = \\beta\\alpha_{lim}` (``cross_share`` beta), so that the sum of the squares stays
within the limit; each axis's disc of radius r is the circumscribed polygon of ``sides`` faces
(at most ``1/cos(pi/sides)`` above r at its corners; the spill QCQP, last line, holds the exact
limit).

Solver: DAQP (the dual active-set QP solver for embedded MPC, shipped with CasADi as
``conic("daqp")`` and as a C library in CasADi's wheel), given the previous solution as its
initial guess (CasADi's interface sets DAQP up on every call and starts it from an empty working
set). The C twin, ``codegen/runtime/slosh_mpc.c`` (:mod:`slosh_toolkit.codegen.mpc_binding`; the
HIL target's MPC), condenses the same problem once and changes only the vectors each period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from slosh_toolkit.errors import ParameterError, check_positive

__all__ = ["MPCConfig", "AxisProblem", "axis_problem", "MPCSolver", "MPCSolution", "NXA"]

BIG = 1e30  # an absent row bound
NXA = 4  # states of an axis: error, velocity, pendulum deviation and its rate


@dataclass(frozen=True)
class MPCConfig:
    """The MPC's horizon, weights, bounds and polygon.

    Attributes
    ----------
    h : float
        Node duration [s].
    N : int
        Nodes of the horizon [-] (horizon ``N h``).
    w_pos : float
        Position-error weight [1/m^2].
    w_vel : float
        Velocity weight [s^2/m^2].
    w_slosh : float
        Envelope weight [1/rad^2].
    w_acc : float
        Acceleration weight [s^4/m^2].
    w_terminal : float
        Factor of the last node's state weights [-].
    a_max : float
        Horizontal acceleration bound per axis [m/s^2] (the spill QCQP's joint bounds stay the
        robot's limits).
    v_max : float
        Horizontal speed bound per axis [m/s].
    a_max_z, v_max_z : float
        Vertical acceleration [m/s^2] and speed [m/s] bounds (the trajectory generator's).
    sides : int
        Faces of the polygon of each envelope disc [-].
    cross_share : float
        The share beta of the limit across the motion [-], in [0, 1).
    overshoot : float
        How far the motion may pass the goal [m] (a quadratic cost alone passes it to arrive
        sooner on average); where that is infeasible (a stop, a new goal behind) it is dropped.
    """

    h: float = 0.04
    N: int = 40
    w_pos: float = 1.0e3
    w_vel: float = 10.0
    w_slosh: float = 1.0
    w_acc: float = 1.0e-3
    w_terminal: float = 10.0
    a_max: float = 4.0
    v_max: float = 2.0
    a_max_z: float = 3.0
    v_max_z: float = 0.6
    sides: int = 16
    cross_share: float = 0.2
    overshoot: float = 5e-4

    def __post_init__(self) -> None:
        check_positive("MPC node duration h", self.h, "s")
        if not (isinstance(self.N, int) and 2 <= self.N <= 100):
            raise ParameterError(f"MPC nodes N must be an integer in [2, 100], got {self.N!r}")
        if not (isinstance(self.sides, int) and 4 <= self.sides <= 64):
            raise ParameterError(f"MPC polygon sides must be an integer in [4, 64], got {self.sides!r}")
        for name, unit in (("w_pos", "1/m^2"), ("w_vel", "s^2/m^2"), ("w_acc", "s^4/m^2"), ("w_terminal", ""),
                           ("a_max", "m/s^2"), ("v_max", "m/s"), ("a_max_z", "m/s^2"), ("v_max_z", "m/s")):
            check_positive(f"MPC {name}", getattr(self, name), unit)
        if not (self.w_slosh >= 0.0 and math.isfinite(self.w_slosh)):
            raise ParameterError(f"MPC w_slosh must be >= 0 1/rad^2, got {self.w_slosh!r}")
        check_positive("MPC overshoot", self.overshoot, "m", allow_inf=True)
        if not (0.0 <= self.cross_share < 1.0):
            raise ParameterError(f"MPC cross_share must be in [0, 1), got {self.cross_share!r}")

    def c_vector(self) -> np.ndarray:
        """The C MPC's configuration vector (``SLOSH_MPC_CFG_*`` of ``codegen/runtime/slosh_mpc.h``):
        N, sides, the weights, a_max, v_max, cross_share, overshoot (11,)."""
        return np.array([self.N, self.sides, self.w_pos, self.w_vel, self.w_slosh, self.w_acc, self.w_terminal,
                         self.a_max, self.v_max, self.cross_share, self.overshoot], dtype=float)

    def radii(self, alpha_lim: float) -> tuple[float, float]:
        """The envelope radii (along, across) [rad] of the limit ``alpha_lim`` [rad]."""
        b = self.cross_share
        return alpha_lim * math.sqrt(1.0 - b * b), alpha_lim * b


def axis_matrices(wn: float, xi: float, L: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact zero-order-hold step ``x+ = Ad x + Bd u`` of one axis ``(e, v, s, s_dot)``
    (module notes). Returns ``Ad (4, 4), Bd (4,)``."""
    Ac = np.zeros((5, 5))
    Ac[0, 1] = 1.0
    Ac[1, 4] = 1.0
    Ac[2, 3] = 1.0
    Ac[3, 2], Ac[3, 3], Ac[3, 4] = -wn * wn, -2.0 * xi * wn, 1.0 / L
    E = scipy.linalg.expm(Ac * h)
    return E[:4, :4], E[:4, 4]


@dataclass(frozen=True)
class AxisProblem:
    """The condensed problem of one axis (:func:`axis_problem`), constant for a liquid.

    ``X = Phi x0 + G u`` stacks the predicted states ``x_1..x_N`` (4N,); the cost is
    ``1/2 u^T H u + (F x0)^T u``; the rows ``R u + R0 x0 <= r b`` are the polygon faces of every
    node's envelope disc (``sides`` rows per node, ``b = 1``) and ``-v_max <= S u + S0 x0 <=
    v_max`` the speeds (N rows)."""

    cfg: MPCConfig
    wn: float
    xi: float
    Ad: np.ndarray
    Bd: np.ndarray
    Phi: np.ndarray
    G: np.ndarray
    H: np.ndarray
    F: np.ndarray
    R: np.ndarray
    R0: np.ndarray
    S: np.ndarray
    S0: np.ndarray
    E: np.ndarray
    E0: np.ndarray

    @property
    def n(self) -> int:
        return self.cfg.N

    def envelope(self, x0: np.ndarray) -> float:
        """The free-response envelope [rad] of the axis state ``x0`` (4,) (module notes)."""
        wn, xi = self.wn, self.xi
        sigma, wd = xi * wn, wn * math.sqrt(1.0 - xi * xi)
        return float(np.hypot(x0[2], (x0[3] + sigma * x0[2]) / wd))  # the C library's hypot, as slosh_mpc.c

    def c_model(self) -> np.ndarray:
        """The C MPC's model vector (22,): ``Ad`` row-major, ``Bd``, wn, xi."""
        return np.concatenate([self.Ad.ravel(), self.Bd, [self.wn, self.xi]])

    def rows(self) -> np.ndarray:
        """The constraint matrix ``[R; S; E]`` ((sides + 2) N, N)."""
        return np.vstack([self.R, self.S, self.E])

    def bounds(self, x0: np.ndarray, r: float, v_max: float, overshoot: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """The row bounds ``(lo, hi)`` of the state ``x0`` (4,), the envelope radius r [rad] and
        the error's upper bound ``overshoot`` [m] (``inf``: none)."""
        c_r = self.R0 @ x0
        c_s = self.S0 @ x0
        c_e = self.E0 @ x0
        big = np.full(c_r.size, -BIG)
        e_hi = np.full(c_e.size, BIG) if not math.isfinite(overshoot) else overshoot - c_e
        lo = np.concatenate([big, -v_max - c_s, np.full(c_e.size, -BIG)])
        hi = np.concatenate([r - c_r, v_max - c_s, e_hi])
        return lo, hi


def axis_problem(wn: float, xi: float, L: float, cfg: MPCConfig) -> AxisProblem:
    """The condensed problem of an axis for the liquid ``(wn [rad/s], xi [-], L [m])`` (the
    pendulum length, :attr:`slosh_toolkit.liquid.pendulum.SloshParams.L`)."""
    check_positive("wn", wn, "rad/s")
    check_positive("pendulum length L", L, "m")
    if not (0.0 <= xi < 1.0):
        raise ParameterError(f"damping ratio xi must be in [0, 1), got {xi!r}")
    N, M = cfg.N, cfg.sides
    Ad, Bd = axis_matrices(wn, xi, L, cfg.h)
    Phi = np.zeros((N * NXA, NXA))
    G = np.zeros((N * NXA, N))
    powers = [np.eye(NXA)]
    for _ in range(N):
        powers.append(Ad @ powers[-1])
    for k in range(N):  # x_{k+1} = Ad^{k+1} x0 + sum_j Ad^{k-j} Bd u_j
        Phi[k * NXA:(k + 1) * NXA] = powers[k + 1]
        for j in range(k + 1):
            G[k * NXA:(k + 1) * NXA, j] = powers[k - j] @ Bd
    sigma, wd = xi * wn, wn * math.sqrt(1.0 - xi * xi)
    T = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, sigma / wd, 1.0 / wd]])  # envelope components
    Qx = np.diag([cfg.w_pos, cfg.w_vel, 0.0, 0.0]) + cfg.w_slosh * T.T @ T
    Q = np.kron(np.eye(N), Qx)
    Q[-NXA:, -NXA:] *= cfg.w_terminal
    H = 2.0 * (G.T @ Q @ G + cfg.w_acc * np.eye(N))
    H = 0.5 * (H + H.T)
    F = 2.0 * G.T @ Q @ Phi
    ang = 2.0 * math.pi * np.arange(M) / M
    faces = np.stack([np.cos(ang), np.sin(ang)], axis=1) @ T  # (M, 4)
    R = np.vstack([faces @ G[k * NXA:(k + 1) * NXA] for k in range(N)])
    R0 = np.vstack([faces @ Phi[k * NXA:(k + 1) * NXA] for k in range(N)])
    S, S0 = G[1::NXA], Phi[1::NXA]
    E, E0 = G[0::NXA], Phi[0::NXA]
    return AxisProblem(cfg, float(wn), float(xi), Ad, Bd, Phi, G, H, F, R, R0, S, S0, E, E0)


@dataclass
class MPCSolution:
    """A period's solution of one axis: ``u`` (N,) accelerations [m/s^2], the solver's
    ``status`` (DAQP's exit flag: 1 optimal, 2 soft optimal, below 0 a failure) and ``iterations``."""

    u: np.ndarray
    status: int
    iterations: int

    @property
    def ok(self) -> bool:
        return self.status > 0 and bool(np.all(np.isfinite(self.u)))


class MPCSolver:
    """DAQP through CasADi on an :class:`AxisProblem`: :meth:`solve` takes an axis's state
    ``x0`` (4,), the envelope radius ``r`` [rad], and returns the optimum (:class:`MPCSolution`);
    on a failure ``u`` holds the shifted last solution."""

    def __init__(self, prob: AxisProblem) -> None:
        import casadi as ca

        self.prob = prob
        n = prob.n
        A = prob.rows()
        self._A = A
        self._qp = ca.conic("mpc_axis", "daqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(*A.shape)},
                            {"error_on_fail": False})
        self._last = np.zeros(n)

    def reset(self) -> None:
        self._last[:] = 0.0

    def solve(self, x0: np.ndarray, r: float, overshoot: float = math.inf) -> MPCSolution:
        p, cfg = self.prob, self.prob.cfg
        lo, hi = p.bounds(np.asarray(x0, float), r, cfg.v_max, overshoot)
        res = self._qp(h=p.H, g=p.F @ x0, a=self._A, lba=lo, uba=hi, lbx=-cfg.a_max, ubx=cfg.a_max,
                       x0=self._last)
        st = self._qp.stats()
        u = np.asarray(res["x"], float).ravel()
        status = 1 if st.get("success", False) else -1
        sol = MPCSolution(u, status, int(st.get("iter_count", 0)))
        if sol.ok:
            self._last = u.copy()
        else:
            sol.u = np.concatenate([self._last[1:], [0.0]])
        return sol
