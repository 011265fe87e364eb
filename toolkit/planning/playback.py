"""A plan as a target plays it (issue 33): the joint accelerations of a plan (``slosh plan``, upright
or tilted) and of its stored emergency stops (``slosh plan --stops``), from a
:class:`slosh_toolkit.planning.plan_run.MotionPlan` or read back from its trajectory log, checked for a
real-time player (:mod:`slosh_toolkit.codegen.play_binding`, ``codegen/runtime/slosh_play.c``).

The player needs no solve: every cycle it commands the plan's row, and on an emergency stop it
follows the plan to the next stored stop and commands that stop's rows, as
:func:`slosh_toolkit.planning.stops.stopped_motion` does (docs/hil.md, "Playing a plan").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import DataError, ParameterError

__all__ = ["PlayPlan", "play_plan", "read_play_plan", "MAX_ROWS", "MAX_STOPS"]

#: The C player's capacity (``slosh_play.h``): plan rows, and as many rows of stops; stops.
MAX_ROWS = 8192
MAX_STOPS = 1024
#: The largest joint acceleration a row may carry [rad/s^2], and joint position at the start [rad]
#: (the player's checks).
MAX_ROW = 1e6
MAX_Q = 1e3


@dataclass(frozen=True)
class PlayPlan:
    """What a player needs of a plan.

    Attributes
    ----------
    Ts : float
        The command period [s].
    q0 : numpy.ndarray, shape (n,)
        The plan's start at rest [rad].
    qdd : numpy.ndarray, shape (N, n)
        The plan's joint accelerations [rad/s^2], row k applied over ``[k Ts, (k+1) Ts)``
        from sample k (the last row 0: at rest).
    stop_k0 : tuple of int
        Each stored stop's start sample (increasing).
    stop_u : tuple of numpy.ndarray, each (K_m, n)
        Each stop's joint accelerations [rad/s^2] from the plan's state at its start.
    alpha_lim : float
        The plan's limit [rad] (inf: none); to the container's axis when ``max_tilt > 0``.
    max_tilt : float
        The tilt the plan was allowed [rad] (0: upright).
    pivot : float
        The pendulum's pivot up the container's axis [m] the plan was made for (0 upright).
    robot : str
        The robot's name; ``n_joints`` its joints.
    peak : float
        The plan's own peak angle [rad] (its replay through the plant; to the container's axis when
        tilted); NaN: not known. How far under the limit the plan keeps the liquid is the room a
        player has for a fault (docs/hil.md, "Plan under the limit for a bound").
    source : dict
        The plan's scenario or task (``{"scenario": ...}`` or ``{"task": path}``).
    """

    Ts: float
    q0: np.ndarray
    qdd: np.ndarray
    stop_k0: tuple = ()
    stop_u: tuple = ()
    alpha_lim: float = math.inf
    max_tilt: float = 0.0
    pivot: float = 0.0
    robot: str = "irb140"
    source: dict | None = None
    peak: float = math.nan

    def __post_init__(self) -> None:
        q0 = np.asarray(self.q0, float)
        qdd = np.asarray(self.qdd, float)
        if not (math.isfinite(self.Ts) and 0.0 < self.Ts <= 0.1):
            raise ParameterError(f"the plan's command period Ts must be in (0, 0.1] s, got {self.Ts!r}")
        if q0.ndim != 1 or not 1 <= q0.size <= 12 or not np.all(np.isfinite(q0)) or np.max(np.abs(q0)) > MAX_Q:
            raise DataError(f"the plan's start q0 must be 1..12 finite joint positions within {MAX_Q:g} rad, got "
                            f"shape {q0.shape}" + (f", largest {np.max(np.abs(q0))!r}" if q0.size else ""))
        n = q0.size
        if qdd.ndim != 2 or qdd.shape[1] != n or not 1 <= qdd.shape[0] <= MAX_ROWS:
            raise DataError(f"the plan's joint accelerations qdd must be (1..{MAX_ROWS}, {n}), got shape {qdd.shape}")
        if not np.all(np.isfinite(qdd)) or np.max(np.abs(qdd)) > MAX_ROW:
            raise DataError(f"the plan's joint accelerations qdd must be finite and within {MAX_ROW:g} rad/s^2")
        if len(self.stop_k0) != len(self.stop_u) or len(self.stop_k0) > MAX_STOPS:
            raise DataError(f"the plan's stops: {len(self.stop_k0)} starts and {len(self.stop_u)} command "
                            f"sequences (at most {MAX_STOPS})")
        k0 = np.asarray(self.stop_k0, int)
        if k0.size and (np.any(np.diff(k0) <= 0) or k0[0] < 0 or k0[-1] >= qdd.shape[0]):
            raise DataError(f"the plan's stops must start at increasing samples within its {qdd.shape[0]}, got "
                            f"{k0.tolist()[:8]}")
        rows = 0
        for m, u in enumerate(self.stop_u):
            u = np.asarray(u, float)
            if u.ndim != 2 or u.shape[1] != n or u.shape[0] < 1 or not np.all(np.isfinite(u)) \
                    or np.max(np.abs(u)) > MAX_ROW:
                raise DataError(f"the plan's stop {m} must be finite (K >= 1, {n}) joint accelerations within "
                                f"{MAX_ROW:g} rad/s^2, got shape {u.shape}")
            rows += u.shape[0]
        if rows > MAX_ROWS:
            raise DataError(f"the plan's stops have {rows} rows, beyond the player's {MAX_ROWS}")
        if not (self.alpha_lim > 0.0) or not (0.0 <= self.max_tilt <= math.radians(45.0)) \
                or not (math.isfinite(self.pivot) and abs(self.pivot) <= 1.0):
            raise DataError(f"the plan's limit {self.alpha_lim!r} rad, tilt {self.max_tilt!r} rad or pivot "
                            f"{self.pivot!r} m is out of range")
        if not (math.isnan(self.peak) or 0.0 <= self.peak <= math.pi):
            raise DataError(f"the plan's peak angle must be in [0, pi] rad (or NaN: unknown), got {self.peak!r}")

    @property
    def n(self) -> int:
        return int(np.asarray(self.q0).size)

    @property
    def tilted(self) -> bool:
        return self.max_tilt > 0.0


def play_plan(mp) -> PlayPlan:
    """The :class:`PlayPlan` of a :class:`slosh_toolkit.planning.plan_run.MotionPlan` (with its stops)."""
    src = {k: v for k, v in mp.source.items() if k in ("scenario", "task") and v}
    return PlayPlan(Ts=mp.cfg.Ts, q0=np.asarray(mp.q[0], float), qdd=np.asarray(mp.qdd, float),
                    stop_k0=tuple(int(s.k0) for s in mp.stops), stop_u=tuple(np.asarray(s.u, float) for s in mp.stops),
                    alpha_lim=mp.cfg.alpha_lim, max_tilt=mp.cfg.max_tilt, pivot=mp.cfg.pivot,
                    robot=getattr(mp.robot, "name", "robot"), source=src, peak=float(np.max(mp.alpha)))


def read_play_plan(path) -> PlayPlan:
    """The :class:`PlayPlan` of a plan's trajectory log (docs/formats.md; ``solver = "plan"``), its
    stops from the group ``stops`` when present. Raises :class:`slosh_toolkit.errors.DataError`
    naming what is wrong (not a plan, a missing or malformed member)."""
    import h5py

    from slosh_toolkit.files.logs import h5_attr, h5_attr_number, h5_dataset, h5_get, open_h5, parse_json_text

    what = "plan"
    with open_h5(path, what) as f:
        if str(h5_attr(f, "solver", what, default="")) != "plan":
            raise DataError(f"{str(path)!r} is not a plan's trajectory log (its solver attribute is not 'plan'; "
                            f"write one with slosh plan)")
        Ts = h5_attr_number(f, "Ts", what)
        if not (math.isfinite(Ts) and 0.0 < Ts <= 0.1):
            raise DataError(f"{str(path)!r}: the plan's command period Ts must be in (0, 0.1] s, got {Ts!r}")
        q = h5_dataset(f, "q", what, ndim=2)
        qdd = h5_dataset(f, "qdd", what, ndim=2)
        cfg = parse_json_text(str(h5_attr(f, "config", what, default="{}")), f"{path}: attribute 'config'")
        robot = str(h5_attr(f, "robot", what, default="irb140"))
        peak = math.nan  # the plan's own peak (its replay's alpha), when the log carries it
        if h5_get(f, "alpha", what) is not None:
            alpha = h5_dataset(f, "alpha", what, ndim=1)
            if alpha.size and not (np.all(np.isfinite(alpha)) and np.all(np.abs(alpha) <= math.pi)):
                raise DataError(f"{str(path)!r}: the plan's angle alpha must be finite, within pi rad")
            peak = float(np.max(np.abs(alpha))) if alpha.size else math.nan
        k0, us = (), ()
        g = h5_get(f, "stops", what)
        if g is not None:
            if not isinstance(g, h5py.Group):
                raise DataError(f"{str(path)!r}: 'stops' is not a group (docs/formats.md)")
            t0 = h5_dataset(g, "t0", what, ndim=1)
            periods = h5_dataset(g, "periods", what, ndim=1)
            su = h5_dataset(g, "qdd", what, ndim=2)
            if t0.shape != periods.shape or not np.all(np.isfinite(periods)) or np.any(periods < 1) \
                    or np.any(periods != np.rint(periods)) or int(np.sum(periods)) != su.shape[0] \
                    or not np.all(np.isfinite(t0)):
                raise DataError(f"{str(path)!r}: the stops' t0 ({t0.size}), periods ({periods.size}) and qdd "
                                f"({su.shape[0]} rows) do not match")
            k = np.rint(t0 / Ts)
            if np.any(np.abs(k * Ts - t0) > 1e-6 * Ts):
                raise DataError(f"{str(path)!r}: the stops' starts t0 are not on the command period {Ts:g} s")
            ends = np.cumsum(periods.astype(int))
            k0 = tuple(int(v) for v in k)
            us = tuple(su[e - int(p):e] for e, p in zip(ends, periods))
    if q.shape[0] != qdd.shape[0] or q.shape[0] < 1:
        raise DataError(f"{str(path)!r}: q ({q.shape[0]} rows) and qdd ({qdd.shape[0]}) differ")
    if not isinstance(cfg, dict):
        raise DataError(f"{str(path)!r}: the attribute 'config' is not a JSON object")
    lim = cfg.get("alpha_lim", math.inf)
    tilt, pivot = cfg.get("max_tilt", 0.0), cfg.get("pivot_height", 0.0) if cfg.get("max_tilt", 0.0) else 0.0
    try:
        lim, tilt, pivot = (math.inf if lim is None else float(lim)), float(tilt), float(pivot or 0.0)
    except (TypeError, ValueError) as e:
        raise DataError(f"{str(path)!r}: the plan's configuration alpha_lim, max_tilt or pivot_height is not a "
                        f"number ({e})") from None
    src = {k: cfg[k] for k in ("scenario", "task") if isinstance(cfg.get(k), str) and cfg.get(k)}
    return PlayPlan(Ts=Ts, q0=q[0], qdd=qdd, stop_k0=k0, stop_u=us, alpha_lim=lim, max_tilt=tilt, pivot=pivot,
                    robot=robot, source=src, peak=peak)
