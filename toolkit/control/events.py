"""On-line events: what the controller learns only when it happens (``--events FILE.toml``).

An events file lists ``[[events]]`` tables, each ``at`` a time [s] after the start of the run
and with exactly one of

- ``target = [x, y, z]`` [m]: a new goal for the container, reached at rest and upright (the
  configuration by inverse kinematics from the previous goal, as a task file's position
  waypoint, so an unreachable goal is refused before any work);
- ``q_deg = [...]`` [deg]: a new goal as joint positions (one per joint);
- ``stop = true``: an emergency stop, to rest as fast as the liquid limit allows.

The controller learns an event at the first control cycle at or after its time. A new goal
replaces the controller's target (:meth:`slosh_toolkit.control.controller.ReactiveController.
retarget`: the trajectory generator plans to it from the actual state; the shaped reference
replans, with the liquid-capped acceleration of its tail when it is moving). A stop brakes
along the current velocity at the largest deceleration the robot and the liquid allow
(:func:`braking_limits`: per axis within the task limits, horizontally within
:math:`g \\tan(\\alpha_{lim}) / k_{tail}`, the step of deceleration that swings the linear
pendulum from rest to :math:`\\alpha_{lim}` at ``k_tail = 2``) to the point where that
braking ends (:func:`braking_point`), and stays there. The spill-constraint QCQP runs every
cycle as always, so an event never breaks the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import InputError, ParameterError

__all__ = ["Event", "load_events", "EventSchedule", "braking_limits", "braking_point", "stop_goal", "GoalFollower",
           "braking_acceleration", "task_state", "event_metrics", "MAX_EVENTS", "EVENT_KEYS"]

MAX_EVENTS = 100  # a run of at most 600 s with an event every few seconds
MAX_EVENTS_BYTES = 1 << 18
EVENT_KEYS = frozenset({"at", "target", "q_deg", "stop"})
MOVING = 1e-6  # relative: an axis moves when its speed exceeds this times the largest
BRAKE_MARGIN = 1e-3  # the braking distance is planned for this fraction less deceleration


@dataclass(frozen=True)
class Event:
    """One on-line event.

    Attributes
    ----------
    at : float
        [s] time after the start of the run.
    kind : str
        ``target`` or ``stop``.
    position : tuple of 3 float or None
        [m] the new goal's position (a ``target = [...]`` event).
    q : tuple of float or None
        [rad] the new goal's joint positions (a ``q_deg = [...]`` event).
    """

    at: float
    kind: str
    position: tuple[float, ...] | None = None
    q: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.at) and 0.0 <= self.at <= 600.0):
            raise ParameterError(f"event time at must lie in [0, 600] s, got {self.at!r}")
        if self.kind not in ("target", "stop"):
            raise ParameterError(f"event kind must be target or stop, got {self.kind!r}")
        if self.kind == "target" and (self.position is None) == (self.q is None):
            raise ParameterError("a target event needs either a position or joint positions")

    def describe(self) -> str:
        if self.kind == "stop":
            return f"stop at {self.at:g} s"
        if self.position is not None:
            return f"target [{', '.join(f'{v:g}' for v in self.position)}] m at {self.at:g} s"
        return f"target q = [{', '.join(f'{math.degrees(v):.4g}' for v in self.q)}] deg at {self.at:g} s"


def _event(d, k: int, where: str) -> Event:
    from slosh_toolkit.robots.task import read_number, read_vector

    here = f"{where} event {k + 1}"
    if not isinstance(d, dict):
        raise InputError(f"{here}: not a table")
    unknown = set(d) - EVENT_KEYS
    if unknown:
        raise InputError(f"{here}: unknown field {sorted(unknown)[0]!r} (known: {', '.join(sorted(EVENT_KEYS))})")
    at = read_number(d, "at", here, 0.0, 600.0)
    given = [key for key in ("target", "q_deg", "stop") if key in d]
    if len(given) != 1:
        raise InputError(f"{here}: give exactly one of target, q_deg or stop, got {', '.join(given) or 'none'}")
    if "stop" in d:
        if d["stop"] is not True:
            raise InputError(f"{here}: stop must be true, got {d['stop']!r}")
        return Event(at, "stop")
    if "target" in d:
        return Event(at, "target", position=read_vector(d, "target", here, 3, bound=10.0))
    return Event(at, "target", q=tuple(math.radians(v) for v in read_vector(d, "q_deg", here, bound=3600.0)))


def load_events(path) -> tuple[Event, ...]:
    """Read and check the events file ``path`` (module docstring), sorted by time; InputError
    naming the file, the event and the bad field."""
    from slosh_toolkit.files.logs import read_toml

    where = f"events file {str(path)!r}"
    d = read_toml(path, "events file", MAX_EVENTS_BYTES)
    unknown = set(d) - {"events"}
    if unknown:
        raise InputError(f"{where}: unknown field {sorted(unknown)[0]!r} (the file lists [[events]] tables)")
    evs = d.get("events")
    if not isinstance(evs, list) or not evs:
        raise InputError(f"{where}: no [[events]] tables")
    if len(evs) > MAX_EVENTS:
        raise InputError(f"{where}: {len(evs)} events, at most {MAX_EVENTS}")
    out = [_event(e, k, where) for k, e in enumerate(evs)]
    return tuple(sorted(out, key=lambda e: e.at))


class EventSchedule:
    """The events of a run, their goals resolved to task coordinates before the run.

    Parameters
    ----------
    events : sequence of Event
    robot : robot model
        With ``fk_np`` and ``limits`` (the run's robot).
    q_start : numpy.ndarray, shape (n,)
        The run's start [rad]: the inverse kinematics of the first position goal starts there.

    Attributes
    ----------
    goals : list of numpy.ndarray or None
        Each event's goal (4,) [m, rad] (None for a stop).
    fired : list of tuple
        ``(event, t, x_pose (6,), goal (4,))`` of each event delivered so far, ``t`` [s] the cycle
        it was delivered at and ``goal`` the target it set (the braking point for a stop).
    """

    def __init__(self, events, robot, q_start) -> None:
        from slosh_toolkit.robots.task import Waypoint, solve_waypoints

        self.events = tuple(events)
        self.goals: list[np.ndarray | None] = []
        q_prev = np.asarray(q_start, float)
        for k, ev in enumerate(self.events):
            if ev.kind == "stop":
                self.goals.append(None)
                continue
            wp = Waypoint(q=ev.q) if ev.q is not None else Waypoint(position=ev.position)
            start = Waypoint(q=tuple(q_prev))
            q_prev = solve_waypoints(robot, [start, wp], f"events: event {k + 1}")[1]
            self.goals.append(robot.fk_np(q_prev)[:4])
        self._next = 0
        self.fired: list[tuple] = []

    def next_at(self) -> float | None:
        """The time [s] of the first event not delivered yet, or None."""
        return self.events[self._next].at if self._next < len(self.events) else None

    def due(self, t: float) -> list[tuple[Event, np.ndarray | None]]:
        """The events whose time has come at ``t`` [s] and were not delivered yet, with their goals."""
        out = []
        while self._next < len(self.events) and self.events[self._next].at <= t + 1e-9:
            out.append((self.events[self._next], self.goals[self._next]))
            self._next += 1
        return out

    def deliver(self, t: float, ctrl, q, qd, x_pose) -> np.ndarray | None:
        """Deliver the events due at ``t`` to the controller ``ctrl`` at the joint state
        ``(q, qd)``; the new target (4,) of the last one, or None when none was due."""
        new = None
        for ev, goal in self.due(t):
            if ev.kind == "stop":
                new = ctrl.stop(q, qd)
            else:
                ctrl.retarget(goal)
                new = np.asarray(goal, float)
            self.fired.append((ev, t, np.asarray(x_pose, float).copy(), new.copy()))
        return new

    def final_target(self, x_target) -> np.ndarray:
        """The run's last target: the goal of the last event delivered, else ``x_target``."""
        return np.asarray(self.fired[-1][3] if self.fired else x_target, float)


def braking_limits(v4, a_max, a_h: float) -> np.ndarray:
    """Per-axis acceleration limits (4,) of a straight braking from the task velocity ``v4``:
    the largest deceleration along ``v4`` within ``a_max`` (4,) per axis and within ``a_h``
    [m/s^2] horizontally (``inf``: no cap).

    .. math::
        s = \\min\\Big(\\min_{i\\ \\mathrm{moving}} \\frac{a_{max,i}}{|\\hat v_i|},\\
        \\frac{a_h}{\\sqrt{\\hat v_x^2 + \\hat v_y^2}}\\Big),\\qquad a_i = s\\,|\\hat v_i|

    with :math:`\\hat v = v / \\lVert v \\rVert`; axes that do not move keep ``a_max``."""
    v = np.abs(np.asarray(v4, float))
    a_max = np.asarray(a_max, float)
    big = float(np.max(v))
    if not big > 0.0:
        return a_max.copy()
    u = v / float(np.linalg.norm(v))
    moving = v > MOVING * big
    s = float(np.min(a_max[moving] / u[moving]))
    h = math.hypot(u[0], u[1])
    if h > 0.0 and math.isfinite(a_h):
        s = min(s, a_h / h)
    return np.where(moving, s * u, a_max)


def braking_point(x4, v4, a_lim) -> np.ndarray:
    """Where braking from ``(x4, v4)`` (4,) at the per-axis decelerations ``a_lim`` (4,)
    (:func:`braking_limits`) ends: :math:`x_i + v_i |v_i| / (2 a_i)`, planned for
    ``BRAKE_MARGIN`` less deceleration so that the trajectory generator never needs more."""
    x = np.asarray(x4, float)
    v = np.asarray(v4, float)
    a = np.asarray(a_lim, float) * (1.0 - BRAKE_MARGIN)
    return x + v * np.abs(v) / (2.0 * a)


def task_state(robot, q, qd, oz0_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """The task position (4,) of the joint state ``(q, qd)``, its ``oz0`` unwrapped next to
    ``oz0_ref`` [rad], and the task velocity (4,)."""
    # the robot's task_state Function (fk and J qd): the expressions the generated C evaluates (the HIL
    # target, the C engine), so that the engines see the same state bit for bit
    x, v = robot.task_state(np.asarray(q, dtype=float), np.asarray(qd, dtype=float))
    x, v = np.asarray(x).ravel(), np.asarray(v).ravel()
    x4 = x[:4].copy()
    x4[3] = oz0_ref + math.remainder(x4[3] - oz0_ref, 2 * math.pi)
    return x4, v[:4]


def braking_acceleration(alpha_lim: float, g: float, k_tail: float) -> float:
    """The horizontal deceleration [m/s^2] of an emergency stop,
    :math:`g \\tan(\\alpha_{lim}) / k_{tail}` (inf without a limit)."""
    if not (math.isfinite(alpha_lim) and alpha_lim < math.pi / 2):
        return math.inf
    return g * math.tan(alpha_lim) / k_tail


def stop_goal(x4, v4, xdd_max, a_h: float) -> tuple[np.ndarray, np.ndarray]:
    """An emergency stop from the task state ``(x4, v4)`` (4,): the braking point (4,) and the
    per-axis braking limits (4,) (:func:`braking_limits` within ``xdd_max`` and ``a_h``
    [m/s^2], :func:`braking_point`)."""
    a_lim = braking_limits(v4, xdd_max, a_h)
    return braking_point(x4, v4, a_lim), a_lim


class GoalFollower:
    """The goals of a run whose controller runs elsewhere (the HIL target): the stop rule's
    target after each event, computed as the controller computes it
    (:meth:`slosh_toolkit.control.controller.ReactiveController.stop`). Has the controller's
    ``retarget`` and ``stop`` for :meth:`EventSchedule.deliver`.

    Parameters
    ----------
    robot : robot model
    x_target : numpy.ndarray, shape (4,)
        The first target [m, rad].
    xdd_max : sequence of 4 float
        Task acceleration limits [m/s^2, rad/s^2].
    a_h : float
        The stop's horizontal deceleration [m/s^2] (:func:`braking_acceleration`).
    """

    def __init__(self, robot, x_target, xdd_max, a_h: float) -> None:
        self.robot = robot
        self.x_target = np.asarray(x_target, float)[:4].copy()
        self.xdd_max = np.asarray(xdd_max, float)
        self.a_h = float(a_h)

    def retarget(self, goal) -> None:
        self.x_target = np.asarray(goal, float)[:4].copy()

    def stop(self, q, qd) -> np.ndarray:
        x4, v4 = task_state(self.robot, q, qd, float(self.x_target[3]))
        self.x_target, _ = stop_goal(x4, v4, self.xdd_max, self.a_h)
        return self.x_target.copy()


def event_metrics(t: np.ndarray, x: np.ndarray, fired, tol: float = 1e-3) -> list[dict]:
    """Per delivered event: ``kind``, ``at`` [s] (the cycle it was delivered), ``goal`` (3,) [m],
    ``reached_after`` [s] (from the event to the start of the last stay within ``tol`` [m] of
    its goal before the next event; inf if it never settles there) and, for a stop,
    ``distance`` [m] from the position at the event to the rest point."""
    from slosh_toolkit.control.simulator import motion_time

    out = []
    for i, (ev, te, xe, goal) in enumerate(fired):
        t_end = fired[i + 1][1] if i + 1 < len(fired) else math.inf
        sel = (t >= te - 1e-9) & (t < t_end - 1e-9)
        if not np.any(sel):
            continue
        mt = motion_time(t[sel], x[sel], goal, tol)
        d = {"kind": ev.kind, "at": float(te), "goal": [float(v) for v in goal[:3]],
             "reached_after": mt - te if math.isfinite(mt) else math.inf}
        if ev.kind == "stop":
            d["distance"] = float(np.linalg.norm(x[sel][-1, :3] - xe[:3]))
        out.append(d)
    return out
