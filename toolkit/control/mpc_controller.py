"""The ``mpc`` controller: the real-time MPC of :mod:`slosh_toolkit.control.mpc` as the reference of
the thesis's spill QCQP (trajectory generation replaced by the receding-horizon optimum; the
QCQP, its joint bounds and its spill constraint unchanged: every command passes through it).

Each period: the measured task state and the liquid's deviation (the plant's, the model's or
the camera's estimate: ``--feedback``) give each horizontal axis's state in the motion's frame;
the two axes' first accelerations ``a0`` give the QCQP's reference at the next sample,
``x + Ts v + Ts^2 a0 / 2`` and ``v + Ts a0``. The vertical axis and the orientation ``oz0``
follow the reactive controller's trajectory generator on their own (time-optimal within the
MPC's vertical bounds: one generator call each, the other axes at their target at rest). A failed solve keeps the shifted previous solution.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from slosh_toolkit.control.controller import ControllerConfig, ReactiveController
from slosh_toolkit.control.mpc import MPCConfig, MPCSolver, axis_problem
from slosh_toolkit.control.otg import OTG

__all__ = ["MPCController", "mpc_qcqp", "motion_frame", "axis_states"]

FRAME_MIN = 1e-3  # m: a goal nearer than this keeps the previous frame
RELAX = 1.05  # an infeasible solve is retried with the radius this factor above the liquid's envelope


def mpc_qcqp(qc, m: MPCConfig):
    """The spill QCQP's configuration under the MPC (:class:`slosh_toolkit.control.qcqp.QCQPConfig`
    ``qc``): its task boxes become the MPC's bounds (``m``); the joint bounds stay the robot's."""
    return qc.replace(xd_max=(m.v_max, m.v_max, m.v_max_z, qc.xd_max[3]),
                      xdd_max=(m.a_max, m.a_max, m.a_max_z, qc.xdd_max[3]))


def motion_frame(x4, goal, previous=None) -> np.ndarray:
    """The unit horizontal direction (2,) from ``x4`` to ``goal`` (``previous``, else x, when the
    goal is nearer than ``FRAME_MIN``)."""
    d = np.asarray(goal[:2], float) - np.asarray(x4[:2], float)
    n = float(np.hypot(d[0], d[1]))
    if n < FRAME_MIN:
        return np.array([1.0, 0.0]) if previous is None else np.asarray(previous, float)
    return d / n


def axis_states(x4, v4, goal, dp, frame) -> tuple[np.ndarray, np.ndarray]:
    """The states (4,) of the axes along and across ``frame`` (module notes of
    :mod:`slosh_toolkit.control.mpc`): error [m], velocity [m/s], pendulum deviation [rad] and
    rate [rad/s]; ``dp = [dtheta, dtheta_dot, dphi, dphi_dot]``."""
    c, s = float(frame[0]), float(frame[1])
    e0, e1 = float(x4[0]) - float(goal[0]), float(x4[1]) - float(goal[1])
    pairs = ((e0, e1), (float(v4[0]), float(v4[1])), (-float(dp[2]), float(dp[0])), (-float(dp[3]), float(dp[1])))
    # scalar arithmetic in slosh_mpc.c's order (no fused multiply-adds): the C MPC's states bit for bit
    along = [c * a + s * b for a, b in pairs]
    across = [-s * a + c * b for a, b in pairs]
    return np.array(along), np.array(across)


class MPCController(ReactiveController):
    """The reactive controller with the MPC's reference (module notes). Parameters as
    :class:`slosh_toolkit.control.controller.ReactiveController`, ``mpc`` (:class:`MPCConfig`) and
    ``axis_solvers`` (``(AxisProblem, QCQPConfig) -> (along, across)``: each with :class:`MPCSolver`'s
    ``solve`` and ``reset``; default two :class:`MPCSolver`).
    The QCQP's task boxes become the MPC's bounds: the robot's joint bounds in the QCQP stay
    the limits, as in ``slosh plan``. A new goal or an emergency stop (the inherited
    :meth:`retarget` and :meth:`stop`: the braking point of
    :func:`slosh_toolkit.control.events.stop_goal`) sets the goal the MPC replans to."""

    def __init__(self, robot, params, cfg: ControllerConfig, x_target, solver_factory=None,
                 mpc: MPCConfig | None = None, axis_solvers=None) -> None:
        self.mpc_cfg = m = mpc or MPCConfig()
        super().__init__(robot, params, replace(cfg, qcqp=mpc_qcqp(cfg.qcqp, m)), x_target, solver_factory)
        self.axis = axis_problem(params.wn, params.xi, params.L, m)
        # the two axes' QP solvers: DAQP through CasADi, or the caller's (the C MPC's:
        # slosh_toolkit.codegen.mpc_binding.c_axis_solvers, with the generated C solver)
        self.solvers = (MPCSolver(self.axis), MPCSolver(self.axis)) if axis_solvers is None else \
            tuple(axis_solvers(self.axis, self.cfg.qcqp))
        self._dp = np.zeros(4)
        self.frame = None
        self.last = None
        self.solve_ms: list[float] = []  # the MPC's compute time per period [ms] (both axes)
        self.failures = 0  # periods whose along-axis solve failed (the shifted solution held)
        self.mode = "mpc"
        self.otg = self._otg()

    def _otg(self) -> OTG:
        return OTG(self.cfg.qcqp_period, self.cfg.qcqp.xd_max, self.cfg.qcqp.xdd_max, phase=False)

    def reset(self) -> None:
        super().reset()
        for s in self.solvers:
            s.reset()
        self.frame = None

    def _set_target(self, x_target, a_max) -> None:
        super()._set_target(x_target, a_max)
        self.otg = self._otg()
        self.frame = None

    def step(self, q, qd, dp):
        self._dp = np.asarray(dp, dtype=float)
        return super().step(q, qd, dp)

    def horizontal(self, x4, v4) -> np.ndarray:
        """The MPC's first horizontal acceleration (2,) [m/s^2] from the task state."""
        t0 = time.perf_counter()
        if self.frame is None:
            self.frame = motion_frame(x4, self.x_target)
        xp, xq = axis_states(x4, v4, self.x_target, self._dp, self.frame)
        lim = max(self.cfg.qcqp.alpha_lim - self._back_off, 0.0)
        rp, rq = self.mpc_cfg.radii(min(lim, 1.0))
        sp = self.solvers[0].solve(xp, rp, self.mpc_cfg.overshoot)
        if not sp.ok:  # the goal cannot be reached without passing it: passing allowed
            sp = self.solvers[0].solve(xp, rp)
        if not sp.ok:  # the liquid already beyond the radius: the radius grown to its envelope
            sp = self.solvers[0].solve(xp, max(rp, RELAX * self.axis.envelope(xp)))
        sq = self.solvers[1].solve(xq, rq)
        if not sq.ok:
            sq = self.solvers[1].solve(xq, max(rq, RELAX * self.axis.envelope(xq)))
        self.last = (sp, sq)
        self.failures += int(not sp.ok)
        self.solve_ms.append(1e3 * (time.perf_counter() - t0))
        c, s = self.frame
        ap, aq = float(sp.u[0]), float(sq.u[0])
        return np.array([c * ap - s * aq, s * ap + c * aq])

    def reference(self, x4: np.ndarray, v4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Ts = self.cfg.qcqp_period
        a = self.horizontal(x4, v4)
        xref, xdref = np.empty(4), np.empty(4)
        for i in (2, 3):  # z and oz0 each on its own: the other axes at their target, at rest (as slosh_mpc.c)
            x, v = self.x_target.copy(), np.zeros(4)
            x[i], v[i] = x4[i], v4[i]
            r = self.otg.update(x, v, self.x_target)
            xref[i], xdref[i] = r.position[i], r.velocity[i]
        xref[:2] = x4[:2] + Ts * v4[:2] + 0.5 * Ts * Ts * a
        xdref[:2] = v4[:2] + Ts * a
        return xref, xdref
