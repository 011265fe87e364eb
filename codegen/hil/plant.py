"""The real-time plant of the HIL loop (``slosh hil``): a simulated IRB 140 carrying the
nonlinear liquid, exchanging UDP packets with ``slosh-hil-target`` every command period.

Each cycle k (slot ``[t_k, t_k + Ts)``, ``t_k = t_0 + k Ts`` on ``time.perf_counter``, so the
schedule does not drift):

1. at ``t_k`` the state packet of cycle k (``q``, ``qd``, and the liquid: the pendulum
   deviation, or with ``feedback="angle"`` only the angles) is sent;
2. the plant waits for the command of cycle k until the slot ends; a command that arrives
   after its slot is a *deadline miss* (counted, not used);
3. the robot executes the command's joint acceleration over the slot (eq. 4.2; the target's
   ``q_ref, qd_ref`` are this motion's end), optionally through a first-order axis lag
   ``u_act <- b u_act + (1 - b) u_cmd``, ``b = exp(-Ts / lag)``; without a command it reuses the
   last one it got; the liquid is integrated along the same joint motion
   (:func:`slosh_toolkit.plant.plant_function`).

Faults: ``drop_rate`` drops each packet, in both directions, with that probability
(seeded); ``delay_ms`` holds each packet that long in both directions. With a shared ``key``
every packet is keyed (HMAC-SHA256, docs/hil.md); ``peer`` is the plant's own UDP address (the
one the target is bound to). The run ends like
:func:`slosh_toolkit.simulate.simulate`: 2 s after the container is within 1 mm of the target at
rest, or at ``t_max``.
"""

from __future__ import annotations

import gc
import math
import select
import socket
import time
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from slosh_toolkit.codegen.hil import packets as pk
from slosh_toolkit.errors import ParameterError

__all__ = ["HILConfig", "HILRun", "run_plant", "parse_peer", "SOURCE_FRESH", "SOURCE_EXTRAPOLATED", "SOURCE_REUSED",
           "STATUS_NO_COMMAND"]

SOURCE_FRESH, SOURCE_EXTRAPOLATED, SOURCE_REUSED = 0, 1, 2
STATUS_NO_COMMAND = 10  # status of a slot without a command (the plant reused the last one)
SPIN_S = 2e-4  # the last 0.2 ms before an event are waited actively (select's timer slack)


@dataclass(frozen=True)
class HILConfig:
    """A HIL run.

    Attributes
    ----------
    scenario : str
        ``thesis-sim`` or ``thesis-exp``.
    alpha_lim : float
        Sloshing limit [rad] or ``inf``.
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
        ``state`` (the pendulum deviation) or ``angle`` (measured angles only).
    stop_after : int
        Target cycles without a state before its spill-safe stop [cycles].
    grace_us : float
        Target's wait past a state's expected arrival before it extrapolates [us].
    seed : int
        Seed of the packet drops.
    orientation : str
        ``deadbeat`` or ``thesis`` orientation law.
    controller : str
        ``reactive`` or ``shaped`` (the target's reference, :mod:`slosh_toolkit.shaping`).
    peer : str or None
        The plant's UDP address ``ADDR:PORT``: the plant binds it and the target accepts
        packets from it only (None: an ephemeral loopback port, the target binds to the first
        sender).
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
    controller: str = "reactive"
    peer: str | None = None

    def __post_init__(self) -> None:
        from slosh_toolkit.scenarios import get_container, get_scenario

        get_scenario(self.scenario)
        if self.container is not None:
            get_container(self.container)
        checks = [("Ts", self.Ts, "s", 0 < self.Ts <= 1), ("t_max", self.t_max, "s", 0 < self.t_max <= 3600),
                  ("drop_rate", self.drop_rate, "", 0 <= self.drop_rate < 1),
                  ("delay_ms", self.delay_ms, "ms", 0 <= self.delay_ms <= 1000),
                  ("lag", self.lag, "s", 0 <= self.lag <= 10)]
        for name, v, unit, ok in checks:
            if not (math.isfinite(v) and ok):
                raise ParameterError(f"HIL {name} out of range: {v!r} {unit}".rstrip())
        if not (self.alpha_lim > 0):
            raise ParameterError(f"alpha_lim must be positive or inf, got {self.alpha_lim!r} rad")
        if self.controller not in ("reactive", "shaped"):
            raise ParameterError(f"controller must be 'reactive' or 'shaped', got {self.controller!r}")
        if self.feedback not in ("state", "angle"):
            raise ParameterError(f"feedback must be 'state' or 'angle', got {self.feedback!r}")
        if self.peer is not None:
            parse_peer(self.peer)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["alpha_lim_deg"] = math.degrees(self.alpha_lim) if math.isfinite(self.alpha_lim) else math.inf
        return d

    def sim_config(self):
        """The :class:`slosh_toolkit.simulate.SimConfig` of the same run (for the log and the summary)."""
        from slosh_toolkit.simulate import SimConfig

        return SimConfig(scenario=self.scenario, alpha_lim=self.alpha_lim, solver="c", qcqp_period=self.Ts,
                         Ts=self.Ts, container=self.container, param_set=self.param_set, t_max=self.t_max,
                         orientation=self.orientation, controller=self.controller)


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


def parse_peer(s: str) -> tuple[str, int]:
    """``"ADDR:PORT"`` (IPv4, port 1..65535) as ``(addr, port)``; :class:`ParameterError` otherwise."""
    import ipaddress

    host, sep, port = str(s).rpartition(":")
    try:
        ipaddress.IPv4Address(host)
        p = int(port, 10)
    except ValueError:
        p = 0
    if not sep or not 1 <= p <= 65535:
        raise ParameterError(f"peer must be IPV4ADDR:PORT with a port 1..65535, got {s!r}")
    return host, p


def _sleep_until(t: float) -> None:
    while True:
        dt = t - time.perf_counter()
        if dt <= 0:
            return
        if dt > SPIN_S:
            time.sleep(dt - SPIN_S)


def run_plant(cfg: HILConfig, address: tuple[str, int], params, robot, x_target: np.ndarray, q0: np.ndarray,
              progress: bool = False, key: bytes | None = None) -> HILRun:
    """The real-time loop against a running target at ``address`` (keyed packets with ``key``)."""
    from tqdm import tqdm

    from slosh_toolkit.plant import integrate_joints, plant_function
    from slosh_toolkit.simulate import StopRule
    from slosh_toolkit.slosh import rest_state

    Ts = cfg.Ts
    D = cfg.delay_ms * 1e-3
    n_max = int(math.ceil(cfg.t_max / Ts)) + 1
    plant = plant_function(robot)
    prm = params.vector()
    beta = math.exp(-Ts / cfg.lag) if cfg.lag > 0 else 0.0
    flags = pk.LIQUID_STATE if cfg.feedback == "state" else pk.LIQUID_ANGLE
    rng_out = np.random.default_rng([cfg.seed, 1])
    rng_in = np.random.default_rng([cfg.seed, 2])

    rec = {k: np.full((n_max, n), np.nan) for k, n in (("q", 6), ("qd", 6), ("qdd", 6), ("p", 4), ("x", 6))}
    status = np.full(n_max, STATUS_NO_COMMAND, dtype=int)
    compute = np.full(n_max, np.nan)
    roundtrip = np.full(n_max, np.nan)
    send_late = np.full(n_max, np.nan)
    miss = np.zeros(n_max, dtype=bool)
    source = np.full(n_max, SOURCE_REUSED, dtype=int)
    sent_at = np.full(n_max, np.nan)
    answered = np.zeros(n_max, dtype=bool)  # a command of this cycle came through (on time or late)
    c = {"states_sent": 0, "states_dropped": 0, "commands_received": 0, "commands_dropped": 0, "malformed": 0,
         "late_commands": 0, "unexpected_commands": 0, "reused": 0}

    q, qd = np.asarray(q0, float).copy(), np.zeros(6)
    p = rest_state()
    u_act, u_last = np.zeros(6), np.zeros(6)
    plant(p, q, qd, u_act, prm, Ts)  # warm up
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(parse_peer(cfg.peer) if cfg.peer is not None else (address[0], 0))
    except OSError as e:
        sock.close()
        from slosh_toolkit.errors import InputError

        raise InputError(f"peer {cfg.peer!r}: the plant cannot bind it ({e.strerror or e})") from None
    sock.connect(address)
    sock.setblocking(False)
    out_q: deque = deque()
    in_q: deque = deque()
    bar = tqdm(total=cfg.t_max, unit="s", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s real time [{elapsed}<{remaining}]")
    stop = StopRule()
    n = n_max
    gc_was = gc.isenabled()
    gc.disable()
    t0 = time.perf_counter() + 0.02
    try:
        for k in range(n_max):
            t_k = t0 + k * Ts
            slot_end = t_k + Ts
            x = robot.fk_np(q)
            rec["q"][k], rec["qd"][k], rec["p"][k], rec["x"][k] = q, qd, p, x
            liquid = np.array([p[0] - math.pi / 2, p[1], p[2], p[3]])
            if flags == pk.LIQUID_ANGLE:
                liquid[[1, 3]] = 0.0
            pkt = pk.encode_state(pk.State(k, int(round(k * Ts * 1e9)), q, qd, liquid, flags), key)
            _sleep_until(t_k)
            now = time.perf_counter()
            sent_at[k] = now
            send_late[k] = (now - t_k) * 1e6
            if rng_out.random() < cfg.drop_rate:
                c["states_dropped"] += 1
            else:
                out_q.append((now + D, pkt))
            c["states_sent"] += 1
            cmd = None
            while True:
                now = time.perf_counter()
                while out_q and out_q[0][0] <= now:
                    try:
                        sock.send(out_q.popleft()[1])
                    except OSError:
                        pass  # the target is gone: the loop goes on, reusing the last command
                while True:
                    try:
                        data = sock.recv(pk.COMMAND_BYTES + 64)
                    except (BlockingIOError, ConnectionRefusedError):
                        break
                    # stamped after recv: the target may have run (and answered) while this
                    # process was inside send()
                    t_rx = time.perf_counter()
                    c["commands_received"] += 1
                    if rng_in.random() < cfg.drop_rate:
                        c["commands_dropped"] += 1
                    else:
                        in_q.append((t_rx + D, data))
                now = time.perf_counter()
                while in_q and in_q[0][0] <= now:
                    t_arr, data = in_q.popleft()
                    got, _ = pk.decode_command(data, key)
                    if got is not None and got.seq < n_max:
                        answered[got.seq] = True
                    if got is None:
                        c["malformed"] += 1
                    elif got.seq == k and cmd is None and t_arr < slot_end:
                        cmd = got
                        roundtrip[k] = (t_arr - sent_at[k]) * 1e6
                    elif got.seq < k:
                        c["late_commands"] += 1
                        miss[got.seq] = True
                    else:
                        c["unexpected_commands"] += 1
                if cmd is not None or now >= slot_end:
                    break
                wake = min(slot_end, out_q[0][0] if out_q else slot_end, in_q[0][0] if in_q else slot_end)
                dt = wake - now
                if dt > SPIN_S:
                    select.select([sock], [], [], dt - SPIN_S)
            if cmd is not None:
                u_cmd = cmd.u
                u_last = u_cmd
                status[k] = cmd.status
                compute[k] = cmd.compute_ns * 1e-3
                source[k] = SOURCE_EXTRAPOLATED if cmd.extrapolated else SOURCE_FRESH
            else:
                u_cmd = u_last
                c["reused"] += 1
            u_act = beta * u_act + (1.0 - beta) * u_cmd if beta > 0 else u_cmd
            rec["qdd"][k] = u_act
            if stop.done(k * Ts, float(np.linalg.norm(x[:3] - x_target[:3])),
                         lambda: float(np.linalg.norm(np.asarray(robot.jac(q)) @ qd))):
                n = k + 1
                break
            p_next, _ = plant(p, q, qd, u_act, prm, Ts)
            p = np.asarray(p_next).ravel()
            q, qd = integrate_joints(q, qd, u_act, Ts)
            if k % 25 == 0:
                bar.update(min(25 * Ts, cfg.t_max - bar.n))
        # late commands still on their way are counted, not used
        t_drain = time.perf_counter() + max(2 * D, 0.0) + 0.01
        while time.perf_counter() < t_drain:
            try:
                data = sock.recv(pk.COMMAND_BYTES + 64)
            except (BlockingIOError, ConnectionRefusedError):
                time.sleep(0.001)
                continue
            c["commands_received"] += 1
            got, _ = pk.decode_command(data, key)
            if got is not None and got.seq < n:
                c["late_commands"] += 1
                miss[got.seq] = True
                answered[got.seq] = True
    finally:
        if gc_was:
            gc.enable()
        sock.close()
        bar.close()
    c["states_unsent"] = len(out_q)
    c["commands_missing"] = int(n - np.sum(answered[:n]))  # cycles whose command never came through
    return HILRun(t=np.arange(n) * Ts, q=rec["q"][:n], qd=rec["qd"][:n], qdd=rec["qdd"][:n], p=rec["p"][:n],
                  x=rec["x"][:n], status=status[:n], compute_us=compute[:n], roundtrip_us=roundtrip[:n],
                  deadline_miss=miss[:n], source=source[:n], send_lateness_us=send_late[:n], counters=c)
