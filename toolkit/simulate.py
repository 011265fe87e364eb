"""Closed-loop simulation: the reactive controller drives the simulated robot, whose container
carries the nonlinear liquid (thesis Sec. 5.2.2); the liquid's state feeds the spill constraint
every step (the virtual loop of Fig. 4.5).

Scenarios: ``thesis-sim`` (Table 5.3, the mug) and ``thesis-exp`` (Table 5.4, the glass), with
the identified parameters of Sec. 5.2.1 by default. Task limits (our choice; the thesis does
not print them): 0.8 m/s and 1.5 m/s^2 per Cartesian axis, 1.5 rad/s and 3 rad/s^2 for oz0,
which make the unconstrained thesis-sim run peak between 15 and 20 deg like Fig. 5.14.

A run lasts until the container has stayed within 1 mm of the target at rest for 2 s (the
free sloshing after the stop), or ``t_max``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from slosh_toolkit.controller import CONTROLLERS, ControllerConfig, make_controller
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.plant import integrate_joints, plant_function
from slosh_toolkit.qcqp import QCQPConfig
from slosh_toolkit.robot import IRB140
from slosh_toolkit.scenarios import get_container, get_scenario
from slosh_toolkit.slosh import SloshParams, rest_state, sloshing_angle

__all__ = ["SimConfig", "SimResult", "simulate", "motion_time", "residual_slosh_time", "StopRule", "stats"]

STOP_TOL = 1e-3  # m: "reached" = within 1 mm of the target
STOP_SPEED = 1e-3  # m/s: and slower than this
FREE_AFTER = 2.0  # s of free sloshing logged after the stop


class StopRule:
    """The end of a run: the container has been within ``STOP_TOL`` of the target and slower
    than ``STOP_SPEED`` for ``FREE_AFTER`` s (the free sloshing after the stop is logged).
    Shared by the simulator and the HIL plant."""

    def __init__(self) -> None:
        self.settled_since: float | None = None

    def done(self, t: float, err: float, speed) -> bool:
        """Whether the run ends at ``t`` [s] with position error ``err`` [m]; ``speed()`` [m/s]
        is evaluated only near the target."""
        if err <= STOP_TOL:
            if speed() <= STOP_SPEED:
                self.settled_since = t if self.settled_since is None else self.settled_since
                return t - self.settled_since >= FREE_AFTER - 1e-9
        else:
            self.settled_since = None
        return False


def stats(v) -> dict:
    """``{"median", "p99", "max"}`` of the finite entries of ``v`` (NaN when there are none)."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    return {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(np.max(v))}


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
        ``reactive`` (the thesis's) or ``shaped`` (:mod:`slosh_toolkit.shaping`).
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
    controller: str = "reactive"

    def __post_init__(self) -> None:
        get_scenario(self.scenario)
        if self.controller not in CONTROLLERS:
            raise ParameterError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if self.container is not None:
            get_container(self.container)
        from slosh_toolkit.limits import check

        check("t_max", self.t_max, name="t_max")

    def controller_config(self) -> ControllerConfig:
        return ControllerConfig(Ts=self.Ts, qcqp_period=self.qcqp_period,
                                qcqp=QCQPConfig(Ts=self.qcqp_period, alpha_lim=self.alpha_lim,
                                                orientation=self.orientation),
                                solver=self.solver, polygon_sides=self.polygon_sides, controller=self.controller)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["alpha_lim_deg"] = math.degrees(self.alpha_lim) if math.isfinite(self.alpha_lim) else math.inf
        return d


@dataclass
class SimResult:
    """The trajectory log of DESIGN.md plus the run's summary."""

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
            "scenario": self.config.scenario, "solver": self.config.solver, "controller": self.config.controller,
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
        }


    def write(self, path) -> None:
        """Write the trajectory log of DESIGN.md."""
        from slosh_toolkit.logs import write_trajectory_log

        data = {"t": self.t, "q": self.q, "qd": self.qd, "qdd": self.qdd, "x": self.x, "alpha": self.alpha,
                "theta": self.theta, "phi": self.phi, "solve_us": self.solve_us, "status": self.status}
        c = self.config
        attrs = {"Ts": c.Ts, "qcqp_period": c.qcqp_period, "alpha_lim": c.alpha_lim, "wn": self.params.wn,
                 "xi": self.params.xi, "scenario": c.scenario, "solver": c.solver, "x_target": self.x_target,
                 "motion_time": self.motion_time(), "config": c.to_dict()}
        extra = {"xref": self.xref}
        if self.a is not None:
            extra.update({"a_demand": self.a_demand, "a": self.a, "spill": self.spill})
        write_trajectory_log(path, data, attrs, extra=extra)


def motion_time(t: np.ndarray, x: np.ndarray, target: np.ndarray, tol: float = STOP_TOL) -> float:
    """Time after which the position stays within ``tol`` of the target (inf if it never does)."""
    err = np.linalg.norm(x[:, :3] - target[:3], axis=1)
    out = np.flatnonzero(err > tol)
    if out.size == 0:
        return float(t[0])
    if out[-1] == t.size - 1:
        return math.inf
    return float(t[out[-1] + 1])


def simulate(cfg: SimConfig, params: SloshParams | None = None, robot: IRB140 | None = None,
             progress: bool = False, record_qp: bool = False, controller_factory=None,
             plant_params: SloshParams | None = None) -> SimResult:
    """Run the closed loop of one scenario.

    Parameters
    ----------
    cfg : SimConfig
    params : SloshParams, optional
        The liquid (plant and constraint); the container's ``param_set`` by default.
    robot : IRB140, optional
    progress : bool
        Show a progress bar (stderr).
    record_qp : bool
        Keep each solved step's QCQP (:meth:`slosh_toolkit.qcqp.QCQPData.flat`) and joint velocity
        in ``attrs["qp"]`` (N, 63) and ``attrs["qp_qd"]`` (N, 6), for benchmarks.
    plant_params : SloshParams, optional
        The liquid of the plant when it differs from the controller's model ``params`` (model
        error); the log's angles are the plant's.
    controller_factory : callable, optional
        ``(robot, params, ControllerConfig, x_target) -> controller`` for experimental
        controllers (default: :func:`slosh_toolkit.controller.make_controller`).
    """
    from tqdm import tqdm

    robot = robot or IRB140()
    sc = get_scenario(cfg.scenario)
    cont = get_container(cfg.container or sc.container)
    params = params or cont.params(cfg.param_set)
    x_target = robot.fk_np(sc.qT_array())[:4]
    ctrl = (controller_factory or make_controller)(robot, params, cfg.controller_config(), x_target)
    plant = plant_function(robot)
    prm = (plant_params or params).vector()
    Ts = cfg.Ts
    n_max = int(math.ceil(cfg.t_max / Ts)) + 1
    q, qd = sc.q0_array(), np.zeros(6)
    p = rest_state()
    rows = {k: [] for k in ("t", "q", "qd", "qdd", "x", "p", "solve_us", "status", "xref", "a_demand", "a", "spill")}
    qps, qp_qd = [], []
    stop = StopRule()
    bar = tqdm(total=cfg.t_max, unit="s sim", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s [{elapsed}<{remaining}]")
    t_wall = time.perf_counter()
    for k in range(n_max):
        t = k * Ts
        dp = np.array([p[0] - math.pi / 2, p[1], p[2], p[3]])
        out = ctrl.step(q, qd, dp)
        u = out.u
        x = robot.fk_np(q)
        rows["t"].append(t)
        rows["q"].append(q)
        rows["qd"].append(qd)
        rows["qdd"].append(u)
        rows["x"].append(x)
        rows["p"].append(p)
        rows["solve_us"].append(out.solve_us)
        rows["status"].append(out.status)
        rows["xref"].append(out.xref)
        d, sol = out.data, out.solution
        if record_qp and out.solved and d is not None:
            qps.append(d.flat())
            qp_qd.append(qd)
        ok = d is not None and sol is not None and np.all(np.isfinite(sol.a))
        rows["a_demand"].append(d.unconstrained() if d is not None else np.full(4, np.nan))
        rows["a"].append(sol.a if ok else np.full(4, np.nan))
        rows["spill"].append(d.spill_value(sol.a) if ok and d.spill_active else np.nan)
        if stop.done(t, float(np.linalg.norm(x[:3] - x_target[:3])),
                     lambda: float(np.linalg.norm(np.asarray(robot.jac(q)) @ qd))):
            break
        p_next, _ = plant(p, q, qd, u, prm, Ts)
        p = np.asarray(p_next).ravel()
        q, qd = integrate_joints(q, qd, u, Ts)
        if k % 25 == 0:
            bar.update(min(25 * Ts, cfg.t_max - bar.n))
    bar.close()
    P = np.asarray(rows["p"])
    res = SimResult(t=np.asarray(rows["t"]), q=np.asarray(rows["q"]), qd=np.asarray(rows["qd"]),
                    qdd=np.asarray(rows["qdd"]), x=np.asarray(rows["x"]),
                    alpha=sloshing_angle(P[:, 0], P[:, 2]), theta=P[:, 0], phi=P[:, 2],
                    solve_us=np.asarray(rows["solve_us"], dtype=float), status=np.asarray(rows["status"], dtype=int),
                    xref=np.asarray(rows["xref"]), config=cfg, params=params, x_target=x_target,
                    a_demand=np.asarray(rows["a_demand"]), a=np.asarray(rows["a"]), spill=np.asarray(rows["spill"]),
                    p=P,
                    attrs={"wall_time_s": time.perf_counter() - t_wall,
                           "mode": getattr(ctrl, "mode", "reactive"), "plant_prm": prm})
    if record_qp:
        res.attrs["qp"] = np.asarray(qps).reshape(-1, 63)
        res.attrs["qp_qd"] = np.asarray(qp_qd).reshape(-1, 6)
    return res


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
        q, z = res.q[-1], np.zeros(6)
        for j in range(int(round(extra / Ts))):
            p = np.asarray(plant(p, q, z, z, prm, Ts)[0]).ravel()
            if sloshing_angle(p[0], p[2]) <= threshold:
                return max(float(t[-1]) + (j + 1) * Ts - mt, 0.0)
        return math.inf
    return max(float(t[above[-1] + 1]) - mt, 0.0) if above.size else 0.0
