"""The closed-loop core shared by ``slosh simulate`` (:func:`slosh_toolkit.control.simulator.simulate`)
and the hardware-in-the-loop plant (:func:`slosh_toolkit.codegen.hil.rt_plant.run_plant`).

One cycle k (``t_k = k Ts``) of both loops:

1. the plant's state (``q``, ``qd`` and the pendulum state ``p``) and the container pose ``x``
   are recorded;
2. the caller's ``cycle`` turns them into the joint acceleration ``u`` applied over the step
   (the controller in the simulator, the UDP link to ``slosh-hil-target`` in the HIL run);
3. the run ends when :class:`StopRule` says so: the container has been within ``STOP_TOL`` of
   the target and slower than ``STOP_SPEED`` for ``FREE_AFTER`` s, or after ``n_max`` cycles;
4. otherwise :class:`Plant` integrates the robot exactly (eq. 4.2) and the liquid along the
   same joint motion (:func:`slosh_toolkit.control.plant.plant_function`).

:func:`write_log` writes the trajectory log of docs/formats.md (datasets and attributes) of either
loop; :func:`stats` is the median / p99 / max summary of per-cycle times.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from slosh_toolkit.files.stats import stats
from slosh_toolkit.errors import ParameterError, raise_if_interrupted
from slosh_toolkit.control.plant import integrate_joints, plant_function
from slosh_toolkit.liquid.pendulum import rest_state

__all__ = ["STOP_TOL", "STOP_SPEED", "FREE_AFTER", "StopRule", "stats", "liquid_deviation", "Plant", "Recorder",
           "run_loop", "progress_bar", "write_log", "config_dict"]

STOP_TOL = 1e-3  # m: "reached" = within 1 mm of the target
STOP_SPEED = 1e-3  # m/s: and slower than this
FREE_AFTER = 2.0  # s of free sloshing logged after the stop
BAR_EVERY = 25  # cycles between progress-bar updates


class StopRule:
    """The end of a run: the container has been within ``STOP_TOL`` of the target and slower
    than ``STOP_SPEED`` for ``hold`` s (default ``FREE_AFTER``: the free sloshing after the stop
    is logged; a waypoint's dwell between the legs of a task)."""

    def __init__(self, hold: float = FREE_AFTER) -> None:
        self.settled_since: float | None = None
        self.hold = hold

    def done(self, t: float, err: float, speed: Callable[[], float]) -> bool:
        """Whether the run ends at ``t`` [s] with position error ``err`` [m]; ``speed()`` [m/s]
        is evaluated only near the target."""
        if err <= STOP_TOL:
            if speed() <= STOP_SPEED:
                self.settled_since = t if self.settled_since is None else self.settled_since
                return t - self.settled_since >= self.hold - 1e-9
        else:
            self.settled_since = None
        return False


def config_dict(cfg) -> dict:
    """A run configuration (a dataclass with ``alpha_lim`` [rad]) as a dict, with
    ``alpha_lim_deg`` [deg] (inf for no limit): the ``config`` attribute of the log."""
    from dataclasses import asdict

    d = asdict(cfg)
    d["alpha_lim_deg"] = math.degrees(cfg.alpha_lim) if math.isfinite(cfg.alpha_lim) else math.inf
    return d


def liquid_deviation(p: np.ndarray) -> np.ndarray:
    """The controller's liquid input, shape (4,): the pendulum state ``p = [theta, theta_dot,
    phi, phi_dot]`` [rad, rad/s] as its deviation from rest (``theta - pi/2``)."""
    return np.array([p[0] - math.pi / 2, p[1], p[2], p[3]])


class Plant:
    """The simulated IRB 140 carrying the nonlinear liquid.

    Parameters
    ----------
    robot : slosh_toolkit.robots.irb140.IRB140
    prm : numpy.ndarray, shape (3,)
        The liquid's parameter vector (:meth:`slosh_toolkit.liquid.pendulum.SloshParams.vector`).
    Ts : float
        Step [s].
    q0 : numpy.ndarray, shape (6,)
        Initial joint position [rad]; the robot starts at rest and the liquid at rest.
    pivot : float
        The pendulum's pivot this far up the container's axis [m] (:func:`slosh_toolkit.control.
        plant.plant_function`; 0: the task point).

    Attributes
    ----------
    q, qd : numpy.ndarray, shape (6,)
        Joint position [rad] and velocity [rad/s].
    p : numpy.ndarray, shape (4,)
        Pendulum state [rad, rad/s, rad, rad/s].
    """

    def __init__(self, robot, prm: np.ndarray, Ts: float, q0: np.ndarray, pivot: float = 0.0) -> None:
        if not (math.isfinite(Ts) and Ts > 0):
            raise ParameterError(f"plant step Ts must be positive and finite, got {Ts!r} s")
        self.robot, self.prm, self.Ts = robot, prm, Ts
        self._f = plant_function(robot, pivot=pivot)
        self.q = np.asarray(q0, float).copy()
        self.qd = np.zeros(self.q.size)
        self.p = rest_state()

    def warm_up(self) -> None:
        """Evaluate the liquid's step once (the first call of a CasADi function is slower)."""
        self._f(self.p, self.q, self.qd, np.zeros(self.q.size), self.prm, self.Ts)

    def pose(self) -> np.ndarray:
        """The container's task pose, shape (6,) [m, rad]."""
        return self.robot.fk_np(self.q)

    def speed(self) -> float:
        """The container's task speed [m/s] (norm of the Jacobian times ``qd``)."""
        return float(np.linalg.norm(np.asarray(self.robot.jac(self.q)) @ self.qd))

    def step(self, u: np.ndarray) -> None:
        """Apply the joint acceleration ``u`` (6,) [rad/s^2] over one step."""
        p_next, _ = self._f(self.p, self.q, self.qd, u, self.prm, self.Ts)
        self.p = np.asarray(p_next).ravel()
        self.q, self.qd = integrate_joints(self.q, self.qd, u, self.Ts)


class Recorder:
    """Per-cycle records of at most ``n_max`` cycles, preallocated.

    Parameters
    ----------
    n_max : int
        Most cycles.
    fields : dict
        ``name -> (width, dtype, fill)``: ``width`` 0 for a scalar per cycle, else the row
        length; unwritten entries keep ``fill``.
    """

    BASE = {"t": (0, float, math.nan), "q": (6, float, math.nan), "qd": (6, float, math.nan),
            "qdd": (6, float, math.nan), "x": (6, float, math.nan), "p": (4, float, math.nan)}

    def __init__(self, n_max: int, fields: dict | None = None, n_joints: int = 6) -> None:
        if n_max < 1:
            raise ParameterError(f"recorder needs at least one cycle, got n_max={n_max!r}")
        self.n_max = int(n_max)
        base = {k: ((n_joints if k in ("q", "qd", "qdd") else w), dt, fill) for k, (w, dt, fill) in self.BASE.items()}
        self.data = {name: np.full((self.n_max, w) if w else self.n_max, fill, dtype=dt)
                     for name, (w, dt, fill) in {**base, **(fields or {})}.items()}

    def put(self, k: int, **values) -> None:
        """Record cycle ``k``'s ``values`` (None: left at the fill value)."""
        for name, v in values.items():
            if v is not None:
                self.data[name][k] = v

    def arrays(self, n: int) -> dict:
        """The first ``n`` cycles of every record."""
        return {name: a[:n] for name, a in self.data.items()}


def run_loop(plant: Plant, x_target: np.ndarray, n_max: int, cycle: Callable[[int, np.ndarray], np.ndarray],
             rec: Recorder, bar=None, hold: float = FREE_AFTER, t0: float = 0.0,
             events: Callable[[float, np.ndarray], np.ndarray | None] | None = None) -> int:
    """The closed loop: at most ``n_max`` cycles of record, ``u = cycle(k, x)``, stop rule and
    plant step (module docstring). Returns the number of cycles run (recorded in ``rec``).

    Parameters
    ----------
    plant : Plant
    x_target : numpy.ndarray, shape (>= 3,)
        The target's task position [m] (first three entries used).
    n_max : int
    cycle : callable
        ``(k, x) -> u``: the joint acceleration (6,) [rad/s^2] applied over cycle ``k``, given
        the pose ``x`` (6,); it reads ``plant.q``, ``plant.qd``, ``plant.p`` and may record more.
    rec : Recorder
    bar : tqdm progress bar, optional
        Advanced by the simulated time [s].
    hold : float
        Seconds at rest within the tolerance that end the run (:class:`StopRule`).
    t0 : float
        Time of the first cycle [s] (a task's later legs).
    events : callable, optional
        ``(t, x) -> new target or None``, called before each cycle's ``cycle`` with its time [s]
        and pose: on-line events (:class:`slosh_toolkit.control.events.EventSchedule`) delivered
        to the controller; a new target restarts the stop rule on it.
    """
    Ts = plant.Ts
    stop = StopRule(hold)
    for k in range(n_max):
        raise_if_interrupted()  # a signal that arrived inside a CasADi call, which swallows it
        x = plant.pose()
        if events is not None:
            new = events(t0 + k * Ts, x)
            if new is not None:
                x_target, stop = np.asarray(new, float), StopRule(hold)
        u = cycle(k, x)
        rec.put(k, t=t0 + k * Ts, q=plant.q, qd=plant.qd, qdd=u, x=x, p=plant.p)
        if stop.done(k * Ts, float(np.linalg.norm(x[:3] - x_target[:3])), plant.speed):
            return k + 1
        plant.step(u)
        if bar is not None and k % BAR_EVERY == 0:
            bar.update(min(BAR_EVERY * Ts, bar.total - bar.n))
    return n_max


def progress_bar(t_max: float, enabled: bool, unit: str, clock: str = ""):
    """A tqdm bar on stderr over ``t_max`` [s] of the run (``clock``: e.g. ``"real time "``)."""
    from tqdm import tqdm

    return tqdm(total=t_max, unit=unit, disable=not enabled, leave=False,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s " + clock + "[{elapsed}<{remaining}]")


def write_log(path, res, extra: dict, solver: str | None = None, config: dict | None = None,
              more_attrs: dict | None = None) -> None:
    """Write the trajectory log of docs/formats.md of a run.

    Parameters
    ----------
    path : path of the HDF5 file
    res : slosh_toolkit.control.simulator.SimResult
        The run (datasets ``t``, ``q``, ``qd``, ``qdd``, ``x``, ``alpha``, ``theta``, ``phi``,
        ``solve_us``, ``status``; its ``config``, ``params`` and ``x_target``).
    extra : dict
        Further per-cycle datasets (name -> array with N rows).
    solver : str, optional
        The ``solver`` attribute (the run's configured solver by default).
    config : dict, optional
        The ``config`` attribute (the run configuration's ``to_dict()`` by default).
    more_attrs : dict, optional
        Further attributes (a task's ``robot``, ``tool``, ``waypoint_positions``, ``waypoint_times``).
    """
    from slosh_toolkit.files.logs import write_trajectory_log

    c = res.config
    data = {"t": res.t, "q": res.q, "qd": res.qd, "qdd": res.qdd, "x": res.x, "alpha": res.alpha,
            "theta": res.theta, "phi": res.phi, "solve_us": res.solve_us, "status": res.status}
    attrs = {"Ts": c.Ts, "qcqp_period": c.qcqp_period, "alpha_lim": c.alpha_lim, "wn": res.params.wn,
             "xi": res.params.xi, "scenario": c.scenario, "solver": c.solver if solver is None else solver,
             "x_target": res.x_target, "motion_time": res.motion_time(),
             "config": c.to_dict() if config is None else config, **(more_attrs or {})}
    write_trajectory_log(path, data, attrs, extra=extra)
