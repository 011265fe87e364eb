"""A whole motion planned offline (``slosh plan``): a scenario's one leg or a task's legs, each by
:func:`slosh_toolkit.planning.planner.plan_leg`, joined with the dwells at the waypoints and the free
sloshing after the stop, replayed through the simulator's plant, and written as a trajectory log
(docs/formats.md) that any robot can replay, or exported as joint positions (CSV).

The liquid's state is carried from leg to leg: a leg starts with the liquid left by the previous
leg and its dwell. Each leg is warm-started from the shaped controller's run of the same motion
(``warm="shaped"``, which also gives the on-line baseline) or from a smooth joint-space guess
(``warm="guess"``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from slosh_toolkit.control.closed_loop import FREE_AFTER
from slosh_toolkit.errors import InputError
from slosh_toolkit.planning.planner import PlanConfig, plan_leg, replay, replay_peak, warm_from_run
from slosh_toolkit.planning.replay import moving
from slosh_toolkit.liquid.pendulum import SloshParams, rest_state, sloshing_angle

__all__ = ["MotionPlan", "plan_motion", "export_csv", "WARM_STARTS"]

WARM_STARTS = ("shaped", "guess")


@dataclass
class MotionPlan:
    """A planned motion: per command period ``t`` (K,) [s], ``q``, ``qd``, ``qdd`` (K, n), the
    replayed liquid ``p`` (K, 4); the ``legs`` (:class:`slosh_toolkit.planning.planner.LegPlan`), their start
    and arrival times [s]; the robot, liquid and configuration; the shaped controller's motion
    time of each leg (NaN without that warm start), the wall time [s] and the joint acceleration
    limits ``qdd_max`` (n,) [rad/s^2] it was planned for."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    p: np.ndarray
    legs: list
    starts: np.ndarray
    arrivals: np.ndarray
    robot: object
    params: SloshParams
    cfg: PlanConfig
    source: dict
    shaped_times: np.ndarray
    wall_s: float
    attrs: dict = field(default_factory=dict)
    qdd_max: np.ndarray | None = None  # (n,) [rad/s^2] the joint acceleration limits it was planned for
    stops: list = field(default_factory=list)  # its stored emergency stops (slosh_toolkit.planning.stops)
    stops_every: float = 0.0  # [s] their spacing (0: none)

    @property
    def alpha(self) -> np.ndarray:
        """The sloshing angle [rad]; of a plan that tilts the container, the angle to its axis."""
        if self.cfg.max_tilt > 0.0:
            from slosh_toolkit.planning.axis import axis_angle

            return axis_angle(self.robot, self.q, self.p)
        return sloshing_angle(self.p[:, 0], self.p[:, 2])

    @property
    def tilt(self) -> np.ndarray:
        """The container's tilt from the vertical [rad] (K,)."""
        from slosh_toolkit.planning.axis import tilt_angle

        return tilt_angle(self.robot, self.q)

    @property
    def motion_time(self) -> float:
        """The arrival at the last waypoint [s]."""
        return float(self.arrivals[-1])

    def x(self) -> np.ndarray:
        return self.robot.fk_batch(self.q)

    def model_error_peaks(self, scales=(0.9, 1.1)) -> dict:
        """The replayed peak angle [rad] with the plant's ``wn`` at each of ``scales`` times the
        model's (the same joint motion)."""
        return {float(s): replay_peak(self.robot, self.q[0], self.qdd[:-1], self.params, self.cfg.Ts, s,
                                      tilted=self.cfg.max_tilt > 0.0, pivot=self.cfg.pivot) for s in scales}

    def pivot_error_peaks(self, deltas=(-0.005, 0.005)) -> dict:
        """A tilted plan's replayed peak angle to the axis [rad] with the pendulum's pivot ``deltas``
        [m] off the plan's (the same joint motion, 1 s at rest after); {} for an upright plan."""
        if self.cfg.max_tilt == 0.0:
            return {}
        h = self.cfg.pivot
        rest = int(round(1.0 / self.cfg.Ts))
        return {float(d): replay_peak(self.robot, self.q[0], self.qdd[:-1], self.params, self.cfg.Ts, rest=rest,
                                      tilted=True, pivot=h + d) for d in deltas}

    def summary(self) -> dict:
        lim = self.cfg.alpha_lim
        legs = [{"T": lp.T, "T_free": lp.T_free, "peak_alpha_deg": math.degrees(lp.peak),
                 "residual_deg": math.degrees(lp.residual), "margin_deg": math.degrees(lp.margin),
                 "iterations": lp.iterations, "wall_s": lp.wall_s, "shaped_T": float(st)}
                for lp, st in zip(self.legs, self.shaped_times)]
        return {**self.source, "robot": getattr(self.robot, "name", "robot"),
                "alpha_lim_deg": math.degrees(lim) if math.isfinite(lim) else math.inf,
                "motion_time": self.motion_time, "peak_alpha_deg": math.degrees(float(np.max(self.alpha))),
                "max_tilt_deg": math.degrees(self.cfg.max_tilt), **self._tilt_summary(),
                "moving_time": float(sum(lp.T for lp in self.legs)), "planning_s": self.wall_s, "legs": legs,
                "shaped_moving_time": float(np.sum(self.shaped_times)) if np.all(np.isfinite(self.shaped_times))
                else math.nan, **self._stops_summary(), **self.attrs}

    def _stops_summary(self) -> dict:
        """The stored stops (``slosh plan --stops``): their spacing [s], count (``plans_own`` of them the
        plan's own way to rest, where ipopt found no stop), the longest wait for
        one [s] (:meth:`_longest_wait`: the spacing, or more where a sample has no stop), the longest stop [s], the
        farthest [m], the highest peak [deg] and their planning time [s]."""
        if not self.stops_every:
            return {}
        st = self.stops
        return {"stops": {"every_s": self.stops_every, "count": len(st),
                          "plans_own": sum(1 for s in st if s.guess == "plan"),
                          "longest_wait_s": self._longest_wait(),
                          "longest_s": max((s.T for s in st), default=0.0),
                          "farthest_m": max((s.distance for s in st), default=0.0),
                          "peak_deg": math.degrees(max((s.peak for s in st), default=0.0)),
                          "end_tilt_deg": math.degrees(max((s.end_tilt for s in st), default=0.0)),
                          "planning_s": float(sum(s.wall_s for s in st))}}

    def _longest_wait(self) -> float:
        """The longest a stop asked for while the robot moves waits for its start [s]: from just
        after a sample to the next stored stop, or to the plan's own rest where that comes first (a
        dwell, the end: no wait counted while at rest); the spacing when every sample has its stop.
        The rest rule is the stops' (:func:`slosh_toolkit.planning.replay.moving`)."""
        going = moving(self.qd)
        nxt = self.t.size - 1  # the next stop's or rest's sample, from the end backwards
        starts = {s.k0 for s in self.stops}
        wait = 0
        for k in range(self.t.size - 1, -1, -1):
            if k in starts or not going[k]:
                nxt = k
            else:  # asked for just after sample k - 1: learned at k
                wait = max(wait, nxt - k + 1)
        return wait * self.cfg.Ts

    def _tilt_summary(self) -> dict:
        """The tilt a plan used: its largest [deg] and at each arrival (upright within 0.1 deg is the
        target of issue 33)."""
        if self.cfg.max_tilt == 0.0:
            return {}
        tilt = self.tilt
        at = [int(round(a / self.cfg.Ts)) for a in self.arrivals]
        return {"pivot_height": self.cfg.pivot, "peak_tilt_deg": math.degrees(float(np.max(tilt))),
                "arrival_tilt_deg": [math.degrees(float(tilt[min(k, tilt.size - 1)])) for k in at]}

    def write(self, path) -> None:
        """The trajectory log (docs/formats.md): ``solver = "plan"``, ``solve_us`` NaN, ``status``
        0; attributes of a task run (``waypoint_positions``, ``waypoint_times``) and the plan's."""
        from slosh_toolkit.files.logs import write_trajectory_log

        x = self.x()
        n_rows = self.t.size
        data = {"t": self.t, "q": self.q, "qd": self.qd, "qdd": self.qdd, "x": x, "alpha": self.alpha,
                "theta": self.p[:, 0], "phi": self.p[:, 2], "solve_us": np.full(n_rows, np.nan),
                "status": np.zeros(n_rows, int)}
        cfg = {**asdict(self.cfg), **self.source,
               "alpha_lim_deg": math.degrees(self.cfg.alpha_lim) if math.isfinite(self.cfg.alpha_lim) else math.inf}
        wp = np.array([self.robot.fk_np(q)[:3] for q in self.attrs_waypoints()])
        attrs = {"Ts": self.cfg.Ts, "qcqp_period": self.cfg.Ts, "alpha_lim": self.cfg.alpha_lim,
                 "wn": self.params.wn, "xi": self.params.xi,
                 "scenario": self.source.get("scenario") or self.source.get("task", ""), "solver": "plan",
                 "x_target": self.robot.fk_np(self.q[-1])[:4], "motion_time": self.motion_time, "config": cfg,
                 "robot": getattr(self.robot, "name", "robot"), "tool": np.asarray(self.robot.tool),
                 "waypoint_positions": wp, "waypoint_times": np.concatenate([[0.0], self.arrivals]),
                 "n_joints": self.robot.n_joints, "planning_s": self.wall_s,
                 "leg_times": np.array([lp.T for lp in self.legs]),
                 "shaped_leg_times": np.asarray(self.shaped_times, float)}
        if self.source.get("task"):
            attrs["task"] = self.source["task"]
        extra = {}
        if self.stops_every:  # the stored stops: their starts, lengths and accelerations end to end
            st = self.stops
            attrs["stops_every"] = self.stops_every
            extra = {"stops/t0": np.array([s.t0 for s in st], float),
                     "stops/periods": np.array([s.u.shape[0] for s in st], int),
                     "stops/peak": np.array([s.peak for s in st], float),
                     "stops/qdd": np.vstack([s.u for s in st]) if st else np.zeros((0, self.robot.n_joints))}
        write_trajectory_log(path, data, attrs, extra)

    def attrs_waypoints(self):
        return [self.q[0]] + [self.q[int(round(a / self.cfg.Ts))] for a in self.arrivals]


def _shaped_run(source, alpha_lim, robot, params, Ts):
    """The shaped controller's run of the same motion (PIQP, the fast solver): legs' windows and
    motion times."""
    from slosh_toolkit.control.simulator import SimConfig, simulate

    if source["kind"] == "task":
        cfg = SimConfig.for_task(source["path"], alpha_lim=alpha_lim, controller="shaped", solver="piqp", Ts=Ts,
                                 qcqp_period=Ts, free_after=0.0)
    else:
        cfg = SimConfig(scenario=source["scenario"], alpha_lim=alpha_lim, controller="shaped", solver="piqp",
                        Ts=Ts, qcqp_period=Ts, t_max=20.0, free_after=0.0)
    return simulate(cfg, params=params)


def plan_motion(scenario: str | None = None, task=None, task_path: str | None = None, cfg: PlanConfig | None = None,
                params: SloshParams | None = None, warm: str = "shaped", progress=None) -> MotionPlan:
    """Plan a scenario (``scenario``) or a task (``task``, a :class:`slosh_toolkit.robots.task.Task`
    loaded from ``task_path``) under ``cfg`` (module docstring)."""
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.scenarios import scenario_liquid

    if warm not in WARM_STARTS:
        raise InputError(f"warm start must be one of {WARM_STARTS}, got {warm!r}")
    cfg = cfg or PlanConfig()
    t_wall = time.perf_counter()
    if task is not None:
        robot = task.robot_model()
        Q = task.joint_waypoints()
        params = params if params is not None else task.params()
        qdd_max = np.asarray(task.qdd_max(), float)
        dwells = [max(w.dwell, cfg.Ts) for w in task.waypoints[1:]]
        source = {"kind": "task", "task": task.name, "path": str(task_path)}
    else:
        from slosh_toolkit.robots.irb140 import IRB140

        sc, params = scenario_liquid(scenario, None, "identified", params)
        robot = IRB140()
        Q = [sc.q0_array(), sc.qT_array()]
        qdd_max = np.asarray(QCQPConfig().qdd_max, float)
        dwells = [cfg.Ts]
        source = {"kind": "scenario", "scenario": scenario}
    qdd_max = qdd_max * cfg.accel_share  # the rest of the limits left to a tracking player's feedback
    if cfg.max_tilt > 0.0 and cfg.pivot_height is None:  # the pivot at the fill depth where known
        fill = container_fill(task, None if task is not None else sc)
        if fill is None:
            warnings.warn("the container's fill depth is not known (no fill in the task or its params file): the "
                          "tilted plan's pendulum pivots at the task point (0 mm up the axis); a pivot 5 mm off "
                          "spills at 10-18 deg on a 5-10 deg limit (docs/plan.md): give --pivot-height",
                          stacklevel=2)
        cfg = replace(cfg, pivot_height=fill or 0.0)
    shaped = None
    shaped_times = np.full(len(Q) - 1, np.nan)
    if warm == "shaped":
        if progress is not None:
            progress("warm start: the shaped controller's run")
        shaped = _shaped_run(source, cfg.alpha_lim, robot, params, cfg.Ts)
        wt = shaped.attrs.get("waypoint_times", np.array([0.0, shaped.motion_time()]))
        shaped_times = np.array([wt[k + 1] - (wt[k] + (dwells[k - 1] if k else 0.0)) for k in range(len(Q) - 1)])
    legs, starts, arrivals = [], [], []
    pieces = []  # (q, qd, qdd, p) of each leg and each stay, their last row dropped (the next one's first)
    p, t, spread = rest_state(), 0.0, {}
    for k in range(len(Q) - 1):
        label = f"leg {k + 1}/{len(Q) - 1}"
        w = None
        if shaped is not None and np.isfinite(shaped_times[k]) and shaped_times[k] > 0:
            t0 = wt[k] + (dwells[k - 1] if k else 0.0)
            w = warm_from_run(shaped, t0, t0 + shaped_times[k], cfg.intervals)
        lp = plan_leg(robot, Q[k], Q[k + 1], p, params, qdd_max, cfg, w, label, progress, spread)
        if np.isfinite(shaped_times[k]) and lp.T > shaped_times[k] + cfg.Ts / 2:
            warnings.warn(f"{label}: the plan ({lp.T:.3f} s) is slower than the shaped controller "
                          f"({shaped_times[k]:.3f} s): ipopt stopped in a worse local optimum", stacklevel=2)
        legs.append(lp)
        starts.append(t)
        arrivals.append(t + lp.T)
        stay = FREE_AFTER if k == len(Q) - 2 else dwells[k]
        n_stay = max(1, int(round(stay / cfg.Ts)))
        rest = np.zeros((n_stay, robot.n_joints))
        Qs, QDs, Ps = replay(robot, Q[k + 1], lp.p[-1], rest, params, cfg.Ts, cfg.pivot)  # the stay
        pieces += [(lp.q[:-1], lp.qd[:-1], lp.u, lp.p[:-1]), (Qs[:-1], QDs[:-1], rest, Ps[:-1])]
        p = Ps[-1]
        spread = {d: replay(robot, Q[k + 1], pd, rest, params, cfg.Ts, cfg.pivot + d)[2][-1]  # each pivot's liquid
                  for d, pd in lp.p_spread.items()}
        t += lp.T + n_stay * cfg.Ts
    last = (Qs[-1:], QDs[-1:], np.zeros((1, robot.n_joints)), Ps[-1:])
    q, qd, qdd, P = (np.vstack([pc[i] for pc in pieces] + [last[i]]) for i in range(4))
    K = qdd.shape[0]
    mp = MotionPlan(t=np.arange(K) * cfg.Ts, q=q, qd=qd, qdd=qdd, p=P, legs=legs, starts=np.array(starts),
                    arrivals=np.array(arrivals), robot=robot, params=params, cfg=cfg, source=source,
                    shaped_times=shaped_times, wall_s=time.perf_counter() - t_wall, qdd_max=qdd_max)
    return mp


def container_fill(task=None, scenario=None) -> float | None:
    """The fill depth [m] of a task's container (its ``fill``, its params file's, or its named
    container's) or of a scenario's (:class:`slosh_toolkit.robots.scenarios.Scenario`); None
    where unknown."""
    from slosh_toolkit.robots.scenarios import get_container

    if scenario is not None:
        return float(get_container(scenario.container).fill)
    c = task.container
    if "fill" in c:
        return float(c["fill"])
    if "name" in c:
        return float(get_container(c["name"]).fill)
    from slosh_toolkit.liquid.params_file import load_params

    fill = load_params(c["params"])[1].get("fill")
    return None if fill is None else float(fill)


def export_csv(mp: MotionPlan, path, period: float | None = None, degrees: bool = False) -> int:
    """Write ``t`` [s] and the joint positions (rad, or deg with ``degrees``) every ``period`` [s]
    (the command period by default; exact: the joints are piecewise quadratic) from the start to
    the end of the plan; returns the number of rows."""
    from slosh_toolkit.files.outputs import atomic_output

    Ts = mp.cfg.Ts
    period = Ts if period is None else float(period)
    if not (1e-4 <= period <= 1.0):
        raise InputError(f"the export period must be in [1e-4, 1] s, got {period!r}")
    tt = np.arange(0.0, mp.t[-1] + 1e-12, period)
    k = np.minimum((tt / Ts + 1e-9).astype(int), mp.t.size - 1)
    tau = tt - mp.t[k]
    Q = mp.q[k] + mp.qd[k] * tau[:, None] + 0.5 * mp.qdd[k] * (tau ** 2)[:, None]
    if degrees:
        Q = np.degrees(Q)
    n = Q.shape[1]
    unit = "deg" if degrees else "rad"
    header = "t_s," + ",".join(f"q{j + 1}_{unit}" for j in range(n))
    with atomic_output(path) as tmp:
        np.savetxt(tmp, np.column_stack([tt, Q]), delimiter=",", header=header, comments="", fmt="%.17g")
    return int(tt.size)
