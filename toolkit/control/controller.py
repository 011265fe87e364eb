"""One control step of the reactive controller (thesis Sec. 4.1, Fig. 4.5): trajectory
generation -> QCQP -> joint acceleration, with the multi-rate option of Sec. 4.4.

Multi-rate: with ``qcqp_period = m Ts`` the QCQP is solved every m command periods with the
longer period in its predictions and its spill pulse, and its joint acceleration is held over
the m command periods (the thesis: 12 ms QCQP, 4 ms commands). The joint bounds computed for
the longer period keep the joints invariant over the whole hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slosh_toolkit.errors import ParameterError, RuntimeFailure, check_positive
from slosh_toolkit.files.layouts import for_joints
from slosh_toolkit.control.events import braking_acceleration, stop_goal, task_state
from slosh_toolkit.control.otg import OTG
from slosh_toolkit.control.qcqp import QCQPConfig, QCQPData, data_function
from slosh_toolkit.robots.irb140 import IRB140
from slosh_toolkit.control.shaping import ShapedReference, ShapingConfig
from slosh_toolkit.liquid.pendulum import SloshParams
from slosh_toolkit.control.solvers import SOLVERS, IpoptSolver, PolygonSolver, Solution, Status, solve_step

__all__ = ["ControllerConfig", "StepOutput", "ReactiveController", "ShapedController", "make_controller",
           "CONTROLLERS"]

CONTROLLERS = ("reactive", "shaped", "mpc")
#: :meth:`ReactiveController.adapt_wn` holds an estimated natural frequency within these factors
#: of the model's [-].
WN_ADAPT_RANGE = (0.5, 2.0)


@dataclass(frozen=True)
class ControllerConfig:
    """Configuration of the reactive controller.

    Attributes
    ----------
    Ts : float
        Command period [s] (4 ms: the IRC5's external-control rate).
    qcqp_period : float
        Period of the QCQP [s], a whole multiple of ``Ts`` (12 ms in the thesis's experiments).
    qcqp : QCQPConfig
        Task limits, weights and alpha_lim; its ``Ts`` is set to ``qcqp_period``.
    solver : str
        ``"casadi"`` (exact, ipopt), ``"piqp"`` (inscribed polygon) or ``"c"`` (generated C:
        the caller passes it, ``solver_factory`` of :class:`ReactiveController`).
    polygon_sides : int
        Sides of the polygon of the PIQP fallback.
    phase_sync : bool
        Straight-line trajectory generation when the state allows it.
    controller : str
        ``"reactive"`` (the thesis's), ``"shaped"`` (input-shaped reference for tight limits,
        :mod:`slosh_toolkit.control.shaping`) or ``"mpc"`` (the receding-horizon reference,
        :mod:`slosh_toolkit.control.mpc_controller`).
    shaping : ShapingConfig
        Parameters of the shaped reference.
    """

    Ts: float = 0.004
    qcqp_period: float = 0.004
    qcqp: QCQPConfig = field(default_factory=QCQPConfig)
    solver: str = "casadi"
    polygon_sides: int = 16
    phase_sync: bool = True
    controller: str = "shaped"
    shaping: ShapingConfig = field(default_factory=ShapingConfig)

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ParameterError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        check_positive("command period Ts", self.Ts, "s")
        check_positive("QCQP period", self.qcqp_period, "s")
        m = self.qcqp_period / self.Ts
        if abs(m - round(m)) > 1e-9 or round(m) < 1:
            raise ParameterError(f"the QCQP period ({self.qcqp_period:g} s) must be a whole multiple of the command "
                                 f"period ({self.Ts:g} s)")
        if self.solver not in SOLVERS:
            raise ParameterError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if abs(self.qcqp.Ts - self.qcqp_period) > 1e-12:
            object.__setattr__(self, "qcqp", self.qcqp.replace(Ts=self.qcqp_period))

    @property
    def hold(self) -> int:
        """Command periods per QCQP solve."""
        return int(round(self.qcqp_period / self.Ts))


@dataclass
class StepOutput:
    """A step's result: joint acceleration ``u`` (6,) held over the next command period, status
    (:class:`slosh_toolkit.control.solvers.Status`), solve time [us] (NaN on steps without a solve), the
    reference, and the problem data of the last solve."""

    u: np.ndarray
    status: int
    solve_us: float
    xref: np.ndarray
    xdref: np.ndarray
    solved: bool
    data: QCQPData | None = None
    solution: Solution | None = None


class ReactiveController:
    """The thesis's reactive controller for one point-to-point motion.

    Parameters
    ----------
    robot : IRB140
    params : SloshParams
        The liquid model used by the spill constraint.
    cfg : ControllerConfig
    x_target : (4,) array
        Target task coordinates (x, y, z, oz0) [m, rad], reached at rest.
    solver_factory : callable, optional
        ``solver_factory(robot, qcqp_cfg, params) -> solver``: the primary solver, passed by the
        caller (the generated C solver for ``cfg.solver == "c"``:
        :func:`slosh_toolkit.codegen.c_solver.c_solver`; the toolkit never imports codegen).
        Default: the Python solver ``cfg.solver`` names (``"c"`` needs the factory).
    """

    def __init__(self, robot: IRB140, params: SloshParams, cfg: ControllerConfig, x_target,
                 solver_factory=None) -> None:
        self.robot = robot
        self.params = params
        self.cfg = cfg
        self.x_target = np.asarray(x_target, dtype=float)
        if self.x_target.shape != (4,):
            raise ParameterError(f"the target must have 4 task coordinates, got shape {self.x_target.shape}")
        qc = cfg.qcqp
        self._cfg_vec = qc.vector()
        self._i_lim = for_joints(qc.limits.n).CFG.offset("alpha_lim")
        self._back_off = 0.0
        self._prm = params.vector()
        self._tuned = False  # back_off or adapt_wn called: the generated C step needs them (tune)
        self._data = data_function(robot)
        self._qdd_max = np.asarray(qc.qdd_max)
        self.otg = OTG(cfg.qcqp_period, qc.xd_max, qc.xdd_max, phase=cfg.phase_sync)
        self.fallback = PolygonSolver(cfg.polygon_sides)
        self.primary = self._primary(solver_factory)
        self._k = 0
        self._held: StepOutput | None = None

    def _primary(self, solver_factory):
        """The primary solver: the caller's factory, else the one ``cfg.solver`` names."""
        if solver_factory is not None:
            return solver_factory(self.robot, self.cfg.qcqp, self.params)
        if self.cfg.solver == "casadi":
            return IpoptSolver()
        if self.cfg.solver == "piqp":
            return self.fallback
        raise RuntimeFailure("solver 'c' needs the generated C solver passed explicitly: "
                             "solver_factory=slosh_toolkit.codegen.c_solver.c_solver")

    def reset(self) -> None:
        self._k = 0
        self._held = None

    def problem(self, q: np.ndarray, qd: np.ndarray, dp: np.ndarray, xref: np.ndarray, xdref: np.ndarray) -> QCQPData:
        """The QCQP data of a state and a reference (the spill limit lowered by :meth:`back_off`)."""
        cfg = self._cfg_vec
        if self._back_off > 0.0:
            cfg = cfg.copy()
            cfg[self._i_lim] = max(cfg[self._i_lim] - self._back_off, 0.0)
        return QCQPData.from_outputs(self._data(q, qd, dp, xref, xdref, self._prm, cfg))

    def back_off(self, margin: float) -> None:
        """Lower the spill constraint's limit by ``margin`` [rad] (>= 0; 0 restores it) from the
        next step on: the uncertainty of an estimated liquid (:meth:`slosh_toolkit.control.feedback.
        LiquidFeedback.margin`). A limit lowered to 0 or below leaves only the calmest command."""
        m = float(margin)
        if not m >= 0.0:
            raise ParameterError(f"the spill limit's back-off must be >= 0 rad, got {margin!r}")
        self._back_off = m
        self._tuned = True

    def plan_for_back_off(self, margin: float) -> None:
        """Before the first step: plan the reference for the limit lowered by ``margin`` [rad]
        (the reactive controller's reference does not depend on the limit: nothing to do)."""

    def adapt_wn(self, wn: float) -> None:
        """Use the natural frequency ``wn`` [rad/s] (an estimate of the liquid's,
        :attr:`slosh_toolkit.control.estimator.SloshEstimator.wn`) in the spill constraint from the next
        step on, and in the shaped reference planned before the first step. Held within
        ``WN_ADAPT_RANGE`` times the model's."""
        w = float(wn)
        if not (math.isfinite(w) and w > 0.0):
            raise ParameterError(f"the adapted natural frequency must be a positive number of rad/s, got {wn!r}")
        lo, hi = WN_ADAPT_RANGE
        self._prm[0] = min(max(w, lo * self.params.wn), hi * self.params.wn)
        self._tuned = True

    def _set_target(self, x_target, a_max) -> None:
        """The target (4,) [m, rad] and a trajectory generator to it within the task speed limits
        and the accelerations ``a_max`` (4,), from the next solve on."""
        x = np.asarray(x_target, dtype=float)
        if x.shape != (4,) or not np.all(np.isfinite(x)):
            raise ParameterError(f"the new target must be 4 finite task coordinates, got {x_target!r}")
        self.x_target = x.copy()
        self.otg = OTG(self.cfg.qcqp_period, self.cfg.qcqp.xd_max, a_max, phase=self.cfg.phase_sync)
        self._held = None

    def retarget(self, x_target) -> None:
        """A new target (4,) [m, rad] from the next solve on (an on-line event,
        :mod:`slosh_toolkit.control.events`): the trajectory generator plans to it from the actual
        state, with the task limits."""
        self._set_target(x_target, self.cfg.qcqp.xdd_max)

    def task_state(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        """The task position (4,) (``oz0`` unwrapped next to the target's) and velocity (4,) of a
        joint state (:func:`slosh_toolkit.control.events.task_state`)."""
        return task_state(self.robot, q, qd, float(self.x_target[3]))

    def braking_acceleration(self) -> float:
        """The horizontal deceleration [m/s^2] of an emergency stop
        (:func:`slosh_toolkit.control.events.braking_acceleration`)."""
        return braking_acceleration(self.cfg.qcqp.alpha_lim, self.params.g, self.cfg.shaping.k_tail)

    def stop(self, q, qd) -> np.ndarray:
        """An emergency stop at the joint state ``(q, qd)``: brake along the current velocity at
        the largest deceleration the task limits and the liquid allow to where that braking ends
        (:func:`slosh_toolkit.control.events.stop_goal`), and stay there. Returns that point (4,)."""
        x4, v4 = self.task_state(q, qd)
        goal, a_lim = stop_goal(x4, v4, self.cfg.qcqp.xdd_max, self.braking_acceleration())
        self._set_target(goal, a_lim)  # the braking generator, not a replan
        return self.x_target.copy()

    def step(self, q: np.ndarray, qd: np.ndarray, dp: np.ndarray) -> StepOutput:
        """The joint acceleration for the next command period from the joint state and the
        pendulum deviation ``dp = [dtheta, dtheta_dot, dphi, dphi_dot]``."""
        k = self._k
        self._k += 1
        if self._held is not None and k % self.cfg.hold != 0:
            h = self._held
            return StepOutput(h.u, h.status, math.nan, h.xref, h.xdref, False, h.data, h.solution)
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        dp = np.asarray(dp, dtype=float)
        x4, v4 = self.task_state(q, qd)
        if np.all(np.isfinite(x4)) and np.all(np.isfinite(v4)):
            xref, xdref = self.reference(x4, v4)
        else:
            xref, xdref = self.x_target.copy(), np.zeros(4)
        if getattr(self.primary, "full_step", False):  # the generated C step: data and solve in C
            if self._tuned:  # the backed-off limit and the adapted wn, as problem() has them
                lim = self._cfg_vec[self._i_lim]
                self.primary.tune(max(lim - self._back_off, 0.0) if self._back_off > 0.0 else lim, self._prm)
            sol, d = self.primary.full(q, qd, dp, xref, xdref)
        else:
            d = self.problem(q, qd, dp, xref, xdref)
            sol = solve_step(d, self.primary, self.fallback, qd, self._qdd_max, self.cfg.qcqp_period)
        out = StepOutput(sol.u, sol.status, sol.solve_us, xref, xdref, True, d, sol)
        self._held = out
        return out

    def reference(self, x4: np.ndarray, v4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reference (position, velocity) (4,) at the next sample: trajectory generation
        from the actual task state to the target (thesis Sec. 4.1.1)."""
        ref = self.otg.update(x4, v4, self.x_target)
        return ref.position, ref.velocity

    @property
    def status_names(self) -> dict[int, str]:
        return Status.NAMES


class ShapedController(ReactiveController):
    """The reactive controller with the input-shaped reference of :mod:`slosh_toolkit.control.shaping`: it
    stops at the target under tight limits (7 and 5 deg) and leaves the liquid calm; under
    loose ones it is the reactive controller. Same parameters, and ``mode_oracle``: ``(controller, q,
    qd, dp) -> bool``, asked before the first step whether the reactive reference is at least as fast
    and within the limit on the controller's model (then the reference is the reactive one whatever
    the shaping rule says; :func:`slosh_toolkit.codegen.c_engine.shaped_mode_oracle` simulates both on the
    model in C). Without it, the rule decides (:class:`slosh_toolkit.control.shaping.ShapedReference`)."""

    def __init__(self, robot: IRB140, params: SloshParams, cfg: ControllerConfig, x_target,
                 solver_factory=None, mode_oracle=None) -> None:
        super().__init__(robot, params, cfg, x_target, solver_factory)
        self.shaped = self._new_reference()
        self._braking = False  # after an emergency stop: the braking generator of ReactiveController.stop
        self.mode_oracle = mode_oracle

    def _new_reference(self, margin: float = 0.0, moving_start: str = "reactive") -> ShapedReference:
        cfg, qc, prm = self.cfg, self.cfg.qcqp, self.params
        lim = qc.alpha_lim - margin if margin > 0.0 and qc.alpha_lim - margin > 0.0 else qc.alpha_lim
        return ShapedReference(cfg.qcqp_period, qc.xd_max, qc.xdd_max, lim, float(self._prm[0]), prm.xi, prm.g,
                               self.x_target, cfg.shaping, phase=cfg.phase_sync, moving_start=moving_start)

    def plan_for_back_off(self, margin: float) -> None:
        """Before the first step: shape the reference for the limit lowered by ``margin`` [rad]
        (:meth:`back_off`), so that the spill constraint does not cut into a motion planned for
        the full limit (which leaves the liquid sloshing at the target). Ignored after the first
        step and where the lowered limit would not be positive."""
        m = float(margin)
        if not m >= 0.0:
            raise ParameterError(f"the reference's back-off must be >= 0 rad, got {margin!r}")
        if self._k == 0:
            self.shaped = self._new_reference(m)

    def reset(self) -> None:
        super().reset()
        self.shaped = self._new_reference()
        self._braking = False

    def retarget(self, x_target) -> None:
        """A new target (an on-line event): the shaped reference replans from the actual state
        (from rest as at the start; while moving, with the liquid-capped acceleration of its
        tail where the limit is tight, :meth:`slosh_toolkit.control.shaping.ShapedReference.update`)."""
        super().retarget(x_target)
        self.shaped = self._new_reference(self._back_off, moving_start="tail")
        self._braking = False

    def stop(self, q, qd) -> np.ndarray:
        x = super().stop(q, qd)
        self._braking = True
        return x

    def step(self, q, qd, dp):
        # not on an estimated liquid (a back-off: camera feedback), where the reactive motion rides the limit
        # on the estimate and breaks it (measured: 10.52 deg at 10)
        if self._k == 0 and self.mode_oracle is not None and self.shaped.mode is None and self._back_off == 0.0:
            self.shaped.keep_reactive = bool(self.mode_oracle(self, q, qd, dp))
        return super().step(q, qd, dp)

    def reference(self, x4: np.ndarray, v4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._braking:
            return super().reference(x4, v4)
        return self.shaped.update(x4, v4)

    @property
    def mode(self) -> str | None:
        """``reactive`` or ``shaped`` (decided at the first step)."""
        return self.shaped.mode


def make_controller(robot: IRB140, params: SloshParams, cfg: ControllerConfig, x_target,
                    solver_factory=None, mpc_solvers=None, mode_oracle=None) -> ReactiveController:
    """The controller ``cfg.controller`` names, with the primary solver of ``solver_factory``
    (see :class:`ReactiveController`), for the MPC its axes' QP solvers ``mpc_solvers``
    (:class:`slosh_toolkit.control.mpc_controller.MPCController`'s ``axis_solvers``) and for the shaped
    controller its ``mode_oracle`` (:class:`ShapedController`)."""
    if cfg.controller == "mpc":
        from slosh_toolkit.control.mpc_controller import MPCController

        return MPCController(robot, params, cfg, x_target, solver_factory, axis_solvers=mpc_solvers)
    if cfg.controller == "shaped":
        return ShapedController(robot, params, cfg, x_target, solver_factory, mode_oracle=mode_oracle)
    cls = ShapedController if cfg.controller == "shaped" else ReactiveController
    return cls(robot, params, cfg, x_target, solver_factory)
