"""Closed-loop simulation: the reactive controller drives the simulated robot, whose container
carries the nonlinear liquid (thesis Sec. 5.2.2); the liquid's state feeds the spill constraint
every step (the virtual loop of Fig. 4.5). The loop itself (plant step, recorder, stop rule,
log writer) is :mod:`slosh_toolkit.control.closed_loop`, shared with the HIL plant.

Scenarios: ``thesis-sim`` (Table 5.3, the mug) and ``thesis-exp`` (Table 5.4, the glass), with
the identified parameters of Sec. 5.2.1 by default. Task limits (our choice; the thesis does
not print them; :class:`slosh_toolkit.control.qcqp.QCQPConfig` ``xd_max``, ``xdd_max``): 0.82 m/s and
1.28 m/s^2 per Cartesian axis, 1.5 rad/s and 3 rad/s^2 for oz0, which make the unconstrained
thesis-sim run peak between 15 and 20 deg like Fig. 5.14 (15.6 deg).

A run lasts until the container has stayed within 1 mm of the target at rest for 2 s (the
free sloshing after the stop), or ``t_max``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from slosh_toolkit.control.closed_loop import (FREE_AFTER, STOP_TOL, Plant, Recorder, config_dict, liquid_deviation,
                                       progress_bar, run_loop, stats, write_log)
from slosh_toolkit.control.controller import CONTROLLERS, ControllerConfig, make_controller
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.control.feedback import FEEDBACKS, CameraConfig, LiquidFeedback
from slosh_toolkit.control.plant import plant_function
from slosh_toolkit.control.qcqp import QCQPConfig
from slosh_toolkit.robots.irb140 import IRB140
from slosh_toolkit.robots.scenarios import check_names, scenario_liquid
from slosh_toolkit.liquid.pendulum import SloshParams, sloshing_angle

__all__ = ["SimConfig", "SimResult", "simulate", "motion_time", "residual_slosh_time", "TASK_ATTRS"]

TASK_ATTRS = ("robot", "tool", "waypoint_positions", "waypoint_times", "task")  # a task run's log attributes


@dataclass(frozen=True)
class SimConfig:
    """A closed-loop run.

    Attributes
    ----------
    scenario : str
        ``thesis-sim`` or ``thesis-exp``.
    alpha_lim : float
        Sloshing limit [rad] or ``inf``.
    solver : str
        ``casadi``, ``piqp`` or ``c``.
    qcqp_period : float
        [s], a multiple of ``Ts``.
    Ts : float
        Command period [s].
    container : str or None
        Container name (the scenario's by default).
    param_set : str
        ``identified`` or ``theory`` parameters of the container.
    t_max : float
        Longest run [s].
    polygon_sides : int
        Sides of the PIQP fallback's polygon.
    orientation : str
        ``deadbeat`` or ``thesis`` orientation law.
    controller : str
        ``shaped`` (the default, :mod:`slosh_toolkit.control.shaping`: the reactive controller whenever the
        limit is not tight) or ``reactive`` (the thesis's, which reproduces its figures).
    task : str or None
        A task file (:mod:`slosh_toolkit.robots.task`): its robot, container, limit and waypoints replace
        the scenario's (``alpha_lim`` and ``controller`` then come from the file unless
        :func:`simulate` is told otherwise by the caller, as ``slosh simulate`` does for options
        given on its command line).
    free_after : float
        The free sloshing logged after the stop [s] (2 s: the log's contract; the offline
        planner's warm start needs none).
    feedback : str
        What the controller knows of the liquid (:mod:`slosh_toolkit.control.feedback`): ``plant``, the
        plant's state (the thesis's virtual loop), ``model``, its model's open-loop prediction, or
        ``camera``, the estimate from a simulated camera.
    initial_alpha_deg : float
        The plant's liquid starts at ``dtheta`` = this [deg], at rest (unknown to the model).
    camera : CameraConfig
        The simulated camera of ``feedback = "camera"``.
    events : str or None
        An events file (:mod:`slosh_toolkit.control.events`): new targets and emergency stops the
        controller learns only when they happen.
    """

    scenario: str = "thesis-sim"
    alpha_lim: float = math.radians(15.0)
    solver: str = "casadi"
    qcqp_period: float = 0.004
    Ts: float = 0.004
    container: str | None = None
    param_set: str = "identified"
    t_max: float = 20.0
    polygon_sides: int = 16
    orientation: str = "deadbeat"
    controller: str = "shaped"
    task: str | None = None
    free_after: float = FREE_AFTER
    feedback: str = "plant"
    initial_alpha_deg: float = 0.0
    camera: CameraConfig = field(default_factory=CameraConfig)
    events: str | None = None

    def __post_init__(self) -> None:
        if self.feedback not in FEEDBACKS:
            raise ParameterError(f"feedback must be one of {', '.join(FEEDBACKS)}, got {self.feedback!r}")
        check_names(self.scenario, self.container)
        if not (0.0 <= self.free_after <= 60.0):
            raise ParameterError(f"free_after must be in [0, 60] s, got {self.free_after!r}")
        if self.controller not in CONTROLLERS:
            raise ParameterError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        from slosh_toolkit.files.limits import check

        check("t_max", self.t_max, name="t_max")
        check("initial_alpha_deg", self.initial_alpha_deg, name="initial_alpha_deg")  # the CLI's bound

    @classmethod
    def for_task(cls, path, **overrides) -> "SimConfig":
        """The run of the task file ``path``: its limit and controller, unless ``overrides``
        (any field) say otherwise."""
        from slosh_toolkit.robots.task import load_task

        task = load_task(path)
        kw = {"alpha_lim": task.alpha_lim, "controller": task.controller, "t_max": task.t_max, **overrides}
        return cls(task=str(path), **kw)

    def controller_config(self) -> ControllerConfig:
        return ControllerConfig(Ts=self.Ts, qcqp_period=self.qcqp_period,
                                qcqp=QCQPConfig(Ts=self.qcqp_period, alpha_lim=self.alpha_lim,
                                                orientation=self.orientation),
                                solver=self.solver, polygon_sides=self.polygon_sides, controller=self.controller)

    def to_dict(self) -> dict:
        """The configuration with ``alpha_lim_deg`` (:func:`slosh_toolkit.control.closed_loop.config_dict`)."""
        return config_dict(self)


@dataclass
class SimResult:
    """The trajectory log of docs/formats.md plus the run's summary."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    x: np.ndarray
    alpha: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    solve_us: np.ndarray
    status: np.ndarray
    xref: np.ndarray
    config: SimConfig
    params: SloshParams
    x_target: np.ndarray
    a_demand: np.ndarray | None = None  # (N, 4) the QCQP's unconstrained optimum (the OTG's demand)
    a: np.ndarray | None = None  # (N, 4) the task acceleration commanded
    spill: np.ndarray | None = None  # (N,) spill constraint value at the command [rad^2] (0: active)
    p: np.ndarray | None = None  # (N, 4) pendulum state [theta, theta_dot, phi, phi_dot] at t_k
    liquid_seen: np.ndarray | None = None  # (N, 4) the liquid deviation the controller used at t_k
    attrs: dict = field(default_factory=dict)

    @property
    def Ts(self) -> float:
        return self.config.Ts

    def motion_time(self) -> float:
        return motion_time(self.t, self.x, self.x_target)

    def summary(self) -> dict:
        """Peak alpha, motion time, final error, upright error, solve times, statuses (SI)."""
        mt = self.motion_time()
        solved = self.solve_us[np.isfinite(self.solve_us)]
        st, counts = np.unique(self.status, return_counts=True)
        up = np.max(np.abs(np.column_stack([self.x[:, 4] - math.pi / 2,
                                            np.arctan2(np.sin(self.x[:, 5] - math.pi), np.cos(self.x[:, 5] - math.pi))])))
        final = float(np.linalg.norm(self.x[-1, :3] - self.x_target[:3]))
        lim = self.config.alpha_lim
        return {
            "scenario": self.config.scenario if self.config.task is None else None, "task": self.attrs.get("task"),
            "robot": self.attrs.get("robot", "irb140"),
            "solver": self.config.solver, "controller": self.config.controller,
            "alpha_lim": lim,
            "alpha_lim_deg": math.degrees(lim) if math.isfinite(lim) else math.inf,
            "qcqp_period": self.config.qcqp_period,
            "peak_alpha": float(np.max(self.alpha)), "peak_alpha_deg": math.degrees(float(np.max(self.alpha))),
            "limit_excess_deg": (math.degrees(float(np.max(self.alpha)) - lim) if math.isfinite(lim) else None),
            "motion_time": mt, "stopped": math.isfinite(mt), "final_error": final,
            "max_upright_error": float(up), "duration": float(self.t[-1]),
            "solve_us": {**stats(solved), "solves": int(solved.size)},
            "status_counts": {str(int(s)): int(c) for s, c in zip(st, counts)},
            "fallbacks": int(np.sum(self.status != 0)),
            "wn": self.params.wn, "xi": self.params.xi,
            **({"events": self.attrs["events"]} if "events" in self.attrs else {}),
        }


    def write(self, path) -> None:
        """Write the trajectory log of docs/formats.md (:func:`slosh_toolkit.control.closed_loop.write_log`)."""
        extra = {"xref": self.xref}
        if self.a is not None:
            extra.update({"a_demand": self.a_demand, "a": self.a, "spill": self.spill})
        if self.liquid_seen is not None:
            extra["liquid_seen"] = self.liquid_seen
        task = {k: self.attrs[k] for k in TASK_ATTRS if k in self.attrs}
        if "events" in self.attrs:
            import json

            task["events"] = json.dumps(self.attrs["events"])
        write_log(path, self, extra, more_attrs=task)


def motion_time(t: np.ndarray, x: np.ndarray, target: np.ndarray, tol: float = STOP_TOL) -> float:
    """Time after which the position stays within ``tol`` of the target (inf if it never does)."""
    err = np.linalg.norm(x[:, :3] - target[:3], axis=1)
    out = np.flatnonzero(err > tol)
    if out.size == 0:
        return float(t[0])
    if out[-1] == t.size - 1:
        return math.inf
    return float(t[out[-1] + 1])


SIM_FIELDS = {"solve_us": (0, float, math.nan), "status": (0, int, 0), "xref": (4, float, math.nan),
               "a_demand": (4, float, math.nan), "a": (4, float, math.nan), "spill": (0, float, math.nan),
               "liquid_seen": (4, float, math.nan)}


def make_feedback(cfg: SimConfig, robot, params: SloshParams, plant_params, plant: Plant,
                  controller_factory=None) -> LiquidFeedback:
    """The run's :class:`slosh_toolkit.control.feedback.LiquidFeedback`; puts the initial sloshing into
    ``plant``. ``model`` feedback while the plant is the model and starts at rest is the plant's
    own state (the model's prediction is exactly that), computed once. The camera's filter is
    the ``c_filter`` the ``controller_factory`` carries, if any (the generated C one with the C
    solver: :func:`slosh_toolkit.codegen.c_solver.c_controller_factory`)."""
    if cfg.initial_alpha_deg:
        plant.p = plant.p + np.array([math.radians(cfg.initial_alpha_deg), 0.0, 0.0, 0.0])
    mode = cfg.feedback
    if mode == "model" and plant_params is None and not cfg.initial_alpha_deg:
        mode = "plant"
    fb = LiquidFeedback(mode, robot, params, cfg.Ts, cfg.camera,
                        c_filter=getattr(controller_factory, "c_filter", None))
    fb.observe_before(plant)
    return fb


def simulate(cfg: SimConfig, params: SloshParams | None = None, robot: IRB140 | None = None,
             progress: bool = False, record_qp: bool = False, controller_factory=None,
             plant_params: SloshParams | None = None) -> SimResult:
    """Run the closed loop of one scenario (:func:`slosh_toolkit.control.closed_loop.run_loop`).

    Parameters
    ----------
    cfg : SimConfig
    params : SloshParams, optional
        The liquid (plant and constraint); the container's ``param_set`` by default.
    robot : IRB140, optional
    progress : bool
        Show a progress bar (stderr).
    record_qp : bool
        Keep each solved step's QCQP (:meth:`slosh_toolkit.control.qcqp.QCQPData.flat`) and joint velocity
        in ``attrs["qp"]`` (N, 63) and ``attrs["qp_qd"]`` (N, 6), for benchmarks.
    plant_params : SloshParams, optional
        The liquid of the plant when it differs from the controller's model ``params`` (model
        error); the log's angles are the plant's.
    controller_factory : callable, optional
        ``(robot, params, ControllerConfig, x_target) -> controller`` for experimental
        controllers (default: :func:`slosh_toolkit.control.controller.make_controller`).
    """
    if cfg.task is not None:
        from slosh_toolkit.robots.task import load_task
        from slosh_toolkit.control.task_run import simulate_task

        return simulate_task(cfg, load_task(cfg.task), params, progress, controller_factory, record_qp, plant_params)
    robot = robot or IRB140()
    sc, params = scenario_liquid(cfg.scenario, cfg.container, cfg.param_set, params)
    x_target = sc.target_pose(robot)
    ctrl = (controller_factory or make_controller)(robot, params, cfg.controller_config(), x_target)
    plant = Plant(robot, (plant_params or params).vector(), cfg.Ts, sc.q0_array())
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1
    rec = Recorder(n_max, SIM_FIELDS)
    qps, qp_qd = [], []
    fb = make_feedback(cfg, robot, params, plant_params, plant, controller_factory)
    cycle = controller_cycle(ctrl, plant, rec, qps if record_qp else None, qp_qd, fb)
    schedule = event_schedule(cfg, robot, sc.q0_array())
    events = None if schedule is None else (lambda t, x: schedule.deliver(t, ctrl, plant.q, plant.qd, x))

    bar = progress_bar(cfg.t_max, progress, "s sim")
    t_wall = time.perf_counter()
    try:
        n = run_loop(plant, x_target, n_max, cycle, rec, bar, hold=max(cfg.free_after, cfg.Ts), events=events)
    finally:
        bar.close()
    if schedule is not None:
        x_target = schedule.final_target(x_target)
    res = sim_result(cfg, rec.arrays(n), params, x_target)
    res.attrs.update({"wall_time_s": time.perf_counter() - t_wall, "mode": getattr(ctrl, "mode", "reactive"),
                      "plant_prm": plant.prm})
    add_event_metrics(res, schedule)
    add_mpc_metrics(res, ctrl)
    if record_qp:
        res.attrs["qp"] = np.asarray(qps).reshape(-1, 63)
        res.attrs["qp_qd"] = np.asarray(qp_qd).reshape(-1, 6)
    return res


def add_mpc_metrics(res: "SimResult", ctrl) -> None:
    """The MPC's compute time per period (median, max [ms], in Python) and its failed solves in
    ``res.attrs`` (``mpc_solve_ms``, ``mpc_failures``), for the ``mpc`` controller."""
    ms = getattr(ctrl, "solve_ms", None)
    if not ms:
        return
    res.attrs["mpc_solve_ms"] = {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                                 "max": float(np.max(ms)), "periods": len(ms)}
    res.attrs["mpc_failures"] = int(ctrl.failures)


def event_schedule(cfg: SimConfig, robot, q_start):
    """The run's :class:`slosh_toolkit.control.events.EventSchedule` (None without an events file)."""
    if cfg.events is None:
        return None
    from slosh_toolkit.control.events import EventSchedule, load_events

    return EventSchedule(load_events(cfg.events), robot, q_start)


def add_event_metrics(res: "SimResult", schedule) -> None:
    """Put the delivered events' metrics (:func:`slosh_toolkit.control.events.event_metrics`) in
    ``res.attrs["events"]``."""
    if schedule is None:
        return
    from slosh_toolkit.control.events import event_metrics

    res.attrs["events"] = event_metrics(res.t, res.x, schedule.fired)


def controller_cycle(ctrl, plant: Plant, rec: Recorder, qps: list | None, qp_qd: list,
                     feedback: LiquidFeedback | None = None):
    """The simulator's ``cycle`` of :func:`slosh_toolkit.control.closed_loop.run_loop`: the controller's
    step on the plant's joints and the liquid ``feedback`` gives (the plant's own by default),
    recorded in ``rec`` (and each solved QCQP in ``qps`` with its joint velocity in ``qp_qd``,
    unless ``qps`` is None)."""

    if feedback is not None and feedback.mode != "plant" and getattr(ctrl, "mode_oracle", None) is not None:
        ctrl.mode_oracle = None  # the shaped controller's oracle only on the plant's own liquid (docs/controller.md)

    def cycle(k: int, x: np.ndarray) -> np.ndarray:
        seen = feedback.seen(plant) if feedback is not None else liquid_deviation(plant.p)
        if feedback is not None and feedback.mode == "camera":
            m = feedback.margin()
            if feedback.camera.adapt_wn:  # the constraint predicts with the estimated frequency
                ctrl.adapt_wn(feedback.wn_for_control(ctrl.params.wn))
            if k == 0:  # the reference is planned for the limit the constraint enforces
                ctrl.plan_for_back_off(m)
            ctrl.back_off(m)
        out = ctrl.step(plant.q, plant.qd, seen)
        if feedback is not None:
            feedback.advance(plant.q, plant.qd, out.u)
        d, sol = out.data, out.solution
        if qps is not None and out.solved and d is not None:
            qps.append(d.flat())
            qp_qd.append(plant.qd)
        ok = d is not None and sol is not None and np.all(np.isfinite(sol.a))
        rec.put(k, solve_us=out.solve_us, status=out.status, xref=out.xref,
                a_demand=d.unconstrained() if d is not None else None, a=sol.a if ok else None,
                spill=d.spill_value(sol.a) if ok and d.spill_active else None, liquid_seen=seen)
        return out.u

    return cycle


def sim_result(cfg: SimConfig, r: dict, params: SloshParams, x_target: np.ndarray) -> SimResult:
    """The :class:`SimResult` of the records ``r`` (:meth:`Recorder.arrays`)."""
    P = r["p"]
    return SimResult(t=r["t"], q=r["q"], qd=r["qd"], qdd=r["qdd"], x=r["x"], alpha=sloshing_angle(P[:, 0], P[:, 2]),
                     theta=P[:, 0], phi=P[:, 2], solve_us=r["solve_us"], status=r["status"], xref=r["xref"],
                     config=cfg, params=params, x_target=x_target, a_demand=r["a_demand"], a=r["a"],
                     spill=r["spill"], p=P, liquid_seen=r.get("liquid_seen"))


def residual_slosh_time(res: SimResult, threshold: float = math.radians(1.0), extra: float = 20.0,
                        robot: IRB140 | None = None) -> float:
    """Time [s] from the stop (the motion time) until the sloshing angle stays below
    ``threshold`` [rad]: the run's log, continued by the free decay with the robot held at its
    final pose for up to ``extra`` s. NaN when the robot did not stop; inf when the liquid is
    still above the threshold at the end."""
    mt = res.motion_time()
    if not math.isfinite(mt):
        return math.nan
    robot = robot or IRB140()
    plant = plant_function(robot)
    prm = res.attrs.get("plant_prm", res.params.vector())
    Ts = res.config.Ts
    t, alpha = res.t, res.alpha
    above = np.flatnonzero(alpha > threshold)
    if above.size and above[-1] == alpha.size - 1:  # still above at the end of the log: continue it
        if res.p is None:
            return math.inf
        p = np.asarray(res.p[-1], float)
        q, z = res.q[-1], np.zeros(res.q.shape[1])
        for j in range(int(round(extra / Ts))):
            p = np.asarray(plant(p, q, z, z, prm, Ts)[0]).ravel()
            if sloshing_angle(p[0], p[2]) <= threshold:
                return max(float(t[-1]) + (j + 1) * Ts - mt, 0.0)
        return math.inf
    return max(float(t[above[-1] + 1]) - mt, 0.0) if above.size else 0.0
