"""The real-time plant of the HIL loop (``slosh hil``): a simulated IRB 140 carrying the
nonlinear liquid, exchanging UDP packets with ``slosh-hil-target`` every command period.

Each cycle k (``t_k = t_0 + k Ts`` on ``time.perf_counter``, so the schedule does not drift;
the slot runs ``Ts`` from the send, ``[s_k, s_k + Ts)``, ``s_k >= t_k``):

1. at ``t_k`` (or as soon as the machine lets the plant: ``send_lateness_us``) the state packet
   of cycle k (``q``, ``qd``, and the liquid: the pendulum deviation, or with
   ``feedback="angle"`` only the angles) is sent;
2. the plant waits for the command of cycle k until the slot ends
   (:class:`slosh_toolkit.codegen.hil.link.Link`; a command the target answered ahead, from its
   prediction, before the late plant sent the state, is kept for its cycle); a command that
   arrives after its slot is a *deadline miss* (counted, not used);
3. the robot executes the command's joint acceleration over the slot (eq. 4.2; the target's
   ``q_ref, qd_ref`` are this motion's end), optionally through a first-order axis lag
   ``u_act <- b u_act + (1 - b) u_cmd``, ``b = exp(-Ts / lag)``; without a command it reuses the
   last one it got; the liquid is integrated along the same joint motion
   (:func:`slosh_toolkit.control.plant.plant_function`).

Faults: ``drop_rate`` drops each packet, in both directions, with that probability
(seeded); ``delay_ms`` holds each packet that long in both directions. With a shared ``key``
every packet is keyed (HMAC-SHA256, docs/hil.md); ``peer`` is the plant's own UDP address (the
one the target is bound to). The loop, the plant step and the stop rule are those of
:func:`slosh_toolkit.control.simulator.simulate` (:mod:`slosh_toolkit.control.closed_loop`): the run ends 2 s after
the container is within 1 mm of the target at rest, or at ``t_max``.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from slosh_toolkit.control.closed_loop import Plant, Recorder, config_dict, liquid_deviation, progress_bar, run_loop
from slosh_toolkit.codegen.hil import packets as pk
from slosh_toolkit.codegen.hil.link import Link, parse_peer, sleep_until
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.control.feedback import CameraConfig, CameraFrames
from slosh_toolkit.robots.scenarios import check_names

FEEDBACKS = ("state", "angle", "camera")  # what the plant's state packets carry of the liquid
PROTOCOLS = ("native", "egm")  # the wire: docs/hil.md's packets, or ABB's EGM (docs/egm.md)
__all__ = ["HILConfig", "HILRun", "run_plant", "parse_peer", "SOURCE_FRESH", "SOURCE_EXTRAPOLATED", "SOURCE_REUSED",
           "STATUS_NO_COMMAND"]

SOURCE_FRESH, SOURCE_EXTRAPOLATED, SOURCE_REUSED = 0, 1, 2
STATUS_NO_COMMAND = 10  # status of a slot without a command (the plant reused the last one)
LOCKSTEP_WAIT_S = 1.0  # a lockstep run's wait for a packet [s] (the target's grace_us bound)


@dataclass(frozen=True)
class HILConfig:
    """A HIL run.

    Attributes
    ----------
    scenario, alpha_lim : str, float
        The motion and the sloshing limit [rad] (``inf``: none), as in
        :class:`slosh_toolkit.control.simulator.SimConfig`.
    Ts : float
        Command period [s] (the target's cycle).
    container, param_set : str
        The liquid (the scenario's container by default; ``identified`` or ``theory``).
    t_max : float
        Longest run [s].
    drop_rate : float
        Probability that a packet is dropped, each direction [-], in [0, 1).
    delay_ms : float
        Extra one-way delay of every packet [ms].
    lag : float
        Time constant of the first-order axis lag [s] (0: the robot follows exactly).
    feedback : str
        ``state`` (the pendulum deviation), ``angle`` (measured angles only) or ``camera`` (the
        frames of a simulated camera, :class:`slosh_toolkit.control.feedback.CameraFrames`, which the
        target's filter fuses: ``slosh_est``).
    camera : CameraConfig
        The simulated camera and the target filter's settings of ``feedback = "camera"``.
    initial_alpha_deg : float
        The plant's liquid starts at ``dtheta`` = this [deg], at rest (unknown to the target's
        model; its filter sees it with ``feedback = "camera"``).
    stop_after : int
        Target cycles without a state before its spill-safe stop [cycles].
    grace_us : float
        Target's wait past a state's expected arrival before it extrapolates [us].
    seed : int
        Seed of the packet drops.
    orientation : str
        ``deadbeat`` or ``thesis`` orientation law.
    controller : str
        ``shaped`` or ``reactive`` (the target's reference, :mod:`slosh_toolkit.control.shaping`).
    task : str or None
        A task file (docs/tasks.md): its robot, container and waypoints replace the scenario's
        (the target switches to each next waypoint itself); ``alpha_lim`` and ``controller`` as
        given (:meth:`for_task` takes them from the file).
    peer : str or None
        The plant's UDP address ``ADDR:PORT``: the plant binds it and the target accepts
        packets from it only (None: an ephemeral loopback port, the target binds to the first
        sender).
    events : str or None
        An events file (:mod:`slosh_toolkit.control.events`): new targets and emergency stops the
        target applies at their times.
    plan : str or None
        A plan's trajectory log (``slosh plan``, with ``--stops`` its stored stops): the target plays
        it (``controller = "play"``, :mod:`slosh_toolkit.planning.playback`) instead of controlling;
        the events may then only be emergency stops.
    track : str
        With ``plan``: ``"joints"`` (the player's joint PD) or ``"liquid"`` (the loop closed on the
        liquid too: :mod:`slosh_toolkit.planning.tracking`).
    lockstep : bool
        Paced by the packets, not by the clock (docs/hil.md "Lockstep"): the plant sends each state as
        soon as it has the last command and waits up to ``LOCKSTEP_WAIT_S`` for the next one; the
        target waits as long for each state before it extrapolates. The same generated code and the
        same packets, free of the machine's timing: the run checks the code against the simulation,
        to the cycle, on a loaded machine. No drops or delays (faults of a real-time link).
    """

    scenario: str = "thesis-sim"
    alpha_lim: float = math.radians(15.0)
    Ts: float = 0.004
    container: str | None = None
    param_set: str = "identified"
    t_max: float = 20.0
    drop_rate: float = 0.0
    delay_ms: float = 0.0
    lag: float = 0.0
    feedback: str = "state"
    stop_after: int = 25
    grace_us: float = 1000.0
    seed: int = 0
    orientation: str = "deadbeat"
    controller: str = "shaped"
    peer: str | None = None
    task: str | None = None
    camera: CameraConfig = field(default_factory=CameraConfig)
    initial_alpha_deg: float = 0.0
    protocol: str = "native"
    events: str | None = None
    plan: str | None = None
    lockstep: bool = False
    track: str = "joints"

    def __post_init__(self) -> None:
        from slosh_toolkit.files.limits import check

        check("initial_alpha_deg", self.initial_alpha_deg, name="initial sloshing")
        check_names(self.scenario, self.container)
        checks = [("Ts", self.Ts, "s", 0 < self.Ts <= 1), ("t_max", self.t_max, "s", 0 < self.t_max <= 3600),
                  ("drop_rate", self.drop_rate, "", 0 <= self.drop_rate < 1),
                  ("delay_ms", self.delay_ms, "ms", 0 <= self.delay_ms <= 1000),
                  ("lag", self.lag, "s", 0 <= self.lag <= 10)]
        for name, v, unit, ok in checks:
            if not (math.isfinite(v) and ok):
                raise ParameterError(f"HIL {name} out of range: {v!r} {unit}".rstrip())
        if not (self.alpha_lim > 0):
            raise ParameterError(f"alpha_lim must be positive or inf, got {self.alpha_lim!r} rad")
        if self.controller not in ("reactive", "shaped", "mpc", "play"):
            raise ParameterError(f"controller must be 'reactive', 'shaped', 'mpc' or 'play', got {self.controller!r}")
        if (self.controller == "play") != (self.plan is not None):
            raise ParameterError("the play controller plays a plan: give both controller 'play' and the plan "
                                 f"(got controller {self.controller!r}, plan {self.plan!r})")
        from slosh_toolkit.planning.tracking import TRACK_MODES

        if self.track not in TRACK_MODES:
            raise ParameterError(f"track must be one of {', '.join(TRACK_MODES)}, got {self.track!r}")
        if self.track != "joints" and self.plan is None:
            raise ParameterError(f"track {self.track!r} tracks a played plan: give the plan")
        if self.feedback not in FEEDBACKS:
            raise ParameterError(f"feedback must be one of {', '.join(FEEDBACKS)}, got {self.feedback!r}")
        if self.protocol not in PROTOCOLS:
            raise ParameterError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}")
        if self.protocol == "egm" and self.feedback == "angle":
            raise ParameterError("over EGM the robot sends joints only: the liquid is the target's own model "
                                 "(--feedback state) or its filter fed by a camera's frames (--feedback camera)")
        if self.peer is not None:
            parse_peer(self.peer)
        if not isinstance(self.lockstep, bool):
            raise ParameterError(f"lockstep must be True or False, got {self.lockstep!r}")
        if self.lockstep and (self.drop_rate > 0 or self.delay_ms > 0):
            raise ParameterError("a lockstep run waits for every packet: drops and delays are faults of a real-time "
                                 f"link (got drop_rate {self.drop_rate!r}, delay_ms {self.delay_ms!r} ms)")

    @property
    def target_grace_us(self) -> float:
        """The target's wait past a state's expected arrival [us]: ``grace_us``, or in lockstep
        ``LOCKSTEP_WAIT_S``."""
        return LOCKSTEP_WAIT_S * 1e6 if self.lockstep else self.grace_us

    def to_dict(self) -> dict:
        """The configuration with ``alpha_lim_deg`` (:func:`slosh_toolkit.control.closed_loop.config_dict`)."""
        return config_dict(self)

    @classmethod
    def for_task(cls, path, **overrides) -> "HILConfig":
        """The HIL run of the task file ``path``: its limit and controller unless ``overrides`` say
        otherwise; ``t_max`` covers every leg (the file's ``t_max`` per leg)."""
        from slosh_toolkit.robots.task import load_task

        task = load_task(path)
        kw = {"alpha_lim": task.alpha_lim, "controller": task.controller,
              "t_max": min(task.t_max * (len(task.waypoints) - 1), 3600.0), **overrides}
        return cls(task=str(path), **kw)

    def sim_config(self):
        """The :class:`slosh_toolkit.control.simulator.SimConfig` of the same run (for the log and the summary)."""
        from slosh_toolkit.control.simulator import SimConfig

        return SimConfig(scenario=self.scenario, alpha_lim=self.alpha_lim, solver="c", qcqp_period=self.Ts,
                         Ts=self.Ts, container=self.container, param_set=self.param_set,
                         t_max=min(self.t_max, 600.0), orientation=self.orientation,
                         controller="shaped" if self.controller == "play" else self.controller, task=self.task)


@dataclass
class HILRun:
    """Per-cycle records of a run (N cycles) and the plant's counters."""

    t: np.ndarray  # (N,) s
    q: np.ndarray  # (N, 6)
    qd: np.ndarray  # (N, 6)
    qdd: np.ndarray  # (N, 6) applied joint acceleration
    p: np.ndarray  # (N, 4) pendulum state
    x: np.ndarray  # (N, 6)
    status: np.ndarray  # (N,) int
    compute_us: np.ndarray  # (N,) target compute time (NaN without a command)
    roundtrip_us: np.ndarray  # (N,) state sent -> command used (NaN without one)
    deadline_miss: np.ndarray  # (N,) bool: the slot's command arrived after the slot
    source: np.ndarray  # (N,) SOURCE_*
    send_lateness_us: np.ndarray  # (N,) state sent this late after t_k
    counters: dict


_HIL_FIELDS = {"status": (0, int, STATUS_NO_COMMAND), "compute_us": (0, float, math.nan),
               "source": (0, int, SOURCE_REUSED)}


def run_plant(cfg: HILConfig, address: tuple[str, int], params, robot, x_target: np.ndarray, q0: np.ndarray,
              progress: bool = False, key: bytes | None = None,
              stall: Callable[[int], float] | None = None, events=None, pivot: float = 0.0) -> HILRun:
    """The real-time loop against a running target at ``address``.

    Parameters
    ----------
    cfg : HILConfig
    address : (str, int)
        The target's UDP address.
    params : SloshParams
        The plant's liquid.
    robot : IRB140
    x_target : numpy.ndarray, shape (4,)
        The target's task pose [m, rad] (the stop rule's).
    q0 : numpy.ndarray, shape (6,)
        Initial joint position [rad].
    progress : bool
        A progress bar on stderr.
    key : bytes, optional
        Keyed packets (HMAC-SHA256).
    stall : callable, optional
        ``k -> seconds`` the plant sleeps before it sends cycle ``k``'s state: a machine that
        delays the plant, injected (tests).
    events : (EventSchedule, GoalFollower), optional
        The session's on-line events (:mod:`slosh_toolkit.control.events`), which the target
        applies itself: the plant follows their goals for its stop rule.
    pivot : float
        The plant's pendulum pivots this far up the container's axis [m] (a tilted plan's,
        :func:`slosh_toolkit.control.plant.plant_function`; 0 upright).
    """
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1
    plant = Plant(robot, params.vector(), cfg.Ts, q0, pivot=pivot)
    plant.warm_up()
    if cfg.initial_alpha_deg:
        plant.p = plant.p + np.array([math.radians(cfg.initial_alpha_deg), 0.0, 0.0, 0.0])
    n_q = plant.q.size
    rec = Recorder(n_max, _HIL_FIELDS, n_q)
    link = Link(cfg, address, n_max, key, n_q, egm=cfg.protocol == "egm")
    bar = progress_bar(cfg.t_max, progress, "s", "real time ")
    gc_was = gc.isenabled()
    gc.disable()
    try:
        cycle = _cycle(cfg, plant, link, rec, key, time.perf_counter() + 0.02, stall)
        on_event = None
        if events is not None:
            schedule, follower = events

            def on_event(t: float, x: np.ndarray):
                return schedule.deliver(t, follower, plant.q, plant.qd, x)
        n = run_loop(plant, x_target, n_max, cycle, rec, bar, events=on_event)
        link.drain(n)  # late commands still on their way are counted, not used
    finally:
        if gc_was:
            gc.enable()
        link.close()
        bar.close()
    r = rec.arrays(n)
    return HILRun(t=np.arange(n) * cfg.Ts, q=r["q"], qd=r["qd"], qdd=r["qdd"], p=r["p"], x=r["x"], status=r["status"],
                  compute_us=r["compute_us"], roundtrip_us=link.roundtrip_us[:n], deadline_miss=link.deadline_miss[:n],
                  source=r["source"], send_lateness_us=link.send_lateness_us[:n], counters=link.final_counters(n))


def _cycle(cfg: HILConfig, plant: Plant, link: Link, rec: Recorder, key: bytes | None, t0: float,
           stall: Callable[[int], float] | None):
    """The HIL cycle of :func:`slosh_toolkit.control.closed_loop.run_loop`: send the state at
    ``t0 + k Ts`` [s, perf_counter], wait for the command, and return the applied joint
    acceleration (the command's, or the last one; through the axis lag)."""
    Ts = cfg.Ts
    beta = math.exp(-Ts / cfg.lag) if cfg.lag > 0 else 0.0
    flags = {"state": pk.LIQUID_STATE, "angle": pk.LIQUID_ANGLE, "camera": pk.LIQUID_FRAME}[cfg.feedback]
    u = {"act": np.zeros(plant.q.size), "last": np.zeros(plant.q.size)}
    camera = CameraFrames(cfg.camera, Ts) if flags == pk.LIQUID_FRAME else None

    egm = cfg.protocol == "egm"
    if egm:
        from slosh_toolkit.codegen.hil.egm_wire import encode_robot

    def frame(k: int) -> np.ndarray:
        """The newest camera frame delivered now, with its age: ``[dtheta, age, dphi, 1]`` (none: zeros)."""
        due = camera.step(plant.p)
        if not due:
            return np.zeros(4)
        tf, z = due[-1]
        return np.array([z[0], min(max(k * Ts - tf, 0.0), pk.FRAME_AGE_MAX), z[1], 1.0])

    def cycle(k: int, x: np.ndarray) -> np.ndarray:
        t_ns = int(round(k * Ts * 1e9))
        if egm:  # an ABB controller: joints in degrees, nothing of the liquid
            if camera is not None:  # a camera beside it sends its frames to the same port (docs/egm.md)
                f = frame(k)
                if f[3] == 1.0:
                    zero = np.zeros(plant.q.size)
                    link.send_side(pk.encode_state(pk.State(k, t_ns, zero, zero, f, pk.LIQUID_FRAME)))
            return _exchange(k, encode_robot(k, t_ns, plant.q))
        liquid = liquid_deviation(plant.p)
        if flags == pk.LIQUID_ANGLE:
            liquid[[1, 3]] = 0.0
        elif camera is not None:
            liquid = frame(k)
        return _exchange(k, pk.encode_state(pk.State(k, t_ns, plant.q, plant.qd, liquid, flags), key))

    def _exchange(k: int, pkt: bytes) -> np.ndarray:
        t_k = time.perf_counter() if cfg.lockstep else t0 + k * Ts
        if stall is not None:
            sleep_until(t_k)
            time.sleep(stall(k))
        link.send_state(k, t_k, pkt)
        cmd = link.wait_command(k)
        if cmd is not None:
            # EGM's speed reference at the next sample: the acceleration that reaches it (eq. 4.2)
            u["last"] = (cmd.qd_ref - plant.qd) / Ts if egm else cmd.u
            rec.put(k, status=cmd.status, compute_us=cmd.compute_ns * 1e-3,
                    source=SOURCE_EXTRAPOLATED if cmd.extrapolated else SOURCE_FRESH)
        u_cmd = u["last"]
        u["act"] = beta * u["act"] + (1.0 - beta) * u_cmd if beta > 0 else u_cmd
        return u["act"]

    return cycle
