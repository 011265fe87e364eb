"""The plant's end of the HIL link: the UDP socket to ``slosh-hil-target``, the injected faults
(packet drops and delay, both directions) and the per-cycle link records (send time and
lateness, round trip, deadline misses, answered cycles) with their counters.

A cycle k of :class:`Link` (slot from the state's send time ``s_k``, ``s_k >= t_k``, to
``s_k + Ts``):

1. :meth:`Link.send_state` sends the state packet at ``t_k`` (or as soon as the plant can, when
   the machine made it late);
2. :meth:`Link.wait_command` returns the command of cycle k that arrives within the slot, or
   None when none does (the slot's deadline is missed). A command of a later cycle (the target
   answered it from its prediction before the plant could send that cycle's state) is kept for
   its cycle. A command of an earlier cycle is late: counted, not used; it is a deadline miss
   of its cycle unless that cycle had a command (a resynchronised target may answer a cycle
   twice).

The slot is measured from the send time, not from ``t_k``: a plant that the machine delays
(not the target, not the link) still gets the command the target answered for the state it
sent, instead of holding the last acceleration for several cycles while it catches up.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections import deque

import numpy as np

from slosh_toolkit.codegen.hil import packets as pk
from slosh_toolkit.errors import InputError, ParameterError

__all__ = ["Link", "parse_peer", "sleep_until", "SPIN_S"]

SPIN_S = 2e-4  # the last 0.2 ms before an event are waited actively (select's timer slack)
COUNTERS = ("states_sent", "states_dropped", "commands_received", "commands_dropped", "malformed", "late_commands",
            "unexpected_commands", "reused")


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


def sleep_until(t: float) -> None:
    """Wait until ``time.perf_counter() >= t`` [s] (sleeping, the last ``SPIN_S`` actively)."""
    while True:
        dt = t - time.perf_counter()
        if dt <= 0:
            return
        if dt > SPIN_S:
            time.sleep(dt - SPIN_S)


class Link:
    """The UDP link of a HIL run of at most ``n_max`` cycles.

    Parameters
    ----------
    cfg : slosh_toolkit.codegen.hil.rt_plant.HILConfig
        ``Ts`` [s], ``drop_rate`` [-], ``delay_ms`` [ms], ``seed``, ``peer``.
    address : (str, int)
        The target's UDP address.
    n_max : int
        Most cycles.
    key : bytes, optional
        The shared key (every packet keyed with HMAC-SHA256).

    Attributes
    ----------
    counters : dict
        The plant's packet counters (``slosh hil --json``'s ``plant``).
    sent_at, send_lateness_us, roundtrip_us : numpy.ndarray, shape (n_max,)
        Per cycle: send time [s, perf_counter], lateness of the send after ``t_k`` [us], state
        sent -> command used [us] (0 for a command that was there before the send; NaN without
        one).
    deadline_miss, answered, used : numpy.ndarray of bool, shape (n_max,)
        A command of the cycle came after its slot; one came through at all; one was used.
    """

    def __init__(self, cfg, address: tuple[str, int], n_max: int, key: bytes | None = None, n_joints: int = 6,
                 egm: bool = False) -> None:
        self.Ts, self.drop_rate, self.D, self.key, self.n_max = cfg.Ts, cfg.drop_rate, cfg.delay_ms * 1e-3, key, n_max
        # a slot's length: the period, or in lockstep the wait for the command (rt_plant.LOCKSTEP_WAIT_S)
        self.slot_s = cfg.target_grace_us * 1e-6 if cfg.lockstep else cfg.Ts
        self.n_joints = n_joints  # the packets' (docs/hil.md)
        self.egm = egm  # the commands are EGM's EgmSensor (docs/egm.md)
        self.rng_out = np.random.default_rng([cfg.seed, 1])
        self.rng_in = np.random.default_rng([cfg.seed, 2])
        self.counters = {k: 0 for k in COUNTERS}
        self.sent_at, self.send_lateness_us, self.roundtrip_us = (np.full(n_max, np.nan) for _ in range(3))
        self.deadline_miss, self.answered, self.used = (np.zeros(n_max, dtype=bool) for _ in range(3))
        self.out_q: deque = deque()
        self.in_q: deque = deque()
        self.early: dict = {}  # seq -> command answered before the plant sent that cycle's state
        self.slot_end = math.nan
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(parse_peer(cfg.peer) if cfg.peer is not None else (address[0], 0))
        except OSError as e:
            self.sock.close()
            raise InputError(f"peer {cfg.peer!r}: the plant cannot bind it ({e.strerror or e})") from None
        self.sock.connect(address)
        self.sock.setblocking(False)

    def close(self) -> None:
        self.sock.close()

    def send_state(self, k: int, t_k: float, packet: bytes) -> None:
        """Send cycle ``k``'s state ``packet`` at ``t_k`` [s, perf_counter] (dropped with the
        drop rate, held ``delay_ms``)."""
        sleep_until(t_k)
        now = time.perf_counter()
        self.sent_at[k] = now
        self.send_lateness_us[k] = (now - t_k) * 1e6
        self.slot_end = max(t_k, now) + self.slot_s
        if self.rng_out.random() < self.drop_rate:
            self.counters["states_dropped"] += 1
        else:
            self.out_q.append((now + self.D, packet))
        self.counters["states_sent"] += 1

    def send_side(self, packet: bytes) -> None:
        """Send a datagram beside the cycle's state (a camera's frame over EGM): held ``delay_ms``
        like the states, not dropped by the link (the camera drops its own frames), not counted."""
        self.out_q.append((time.perf_counter() + self.D, packet))

    def wait_command(self, k: int):
        """The command (:class:`slosh_toolkit.codegen.hil.packets.Command`) of cycle ``k`` that
        arrives within its slot, or None."""
        cmd = self.early.pop(k, None)
        if cmd is not None:
            self.roundtrip_us[k] = 0.0
        while True:
            now = time.perf_counter()
            self._flush(now)
            self._receive()
            now = time.perf_counter()
            while self.in_q and self.in_q[0][0] <= now:
                t_arr, data = self.in_q.popleft()
                cmd = self._deliver(k, t_arr, data, cmd)
            if cmd is not None or now >= self.slot_end:
                break
            wake = min(self.slot_end, self.out_q[0][0] if self.out_q else self.slot_end,
                       self.in_q[0][0] if self.in_q else self.slot_end)
            if wake - now > SPIN_S:
                select.select([self.sock], [], [], wake - now - SPIN_S)
        if cmd is not None:
            self.used[k] = True
        else:
            self.counters["reused"] += 1
        return cmd

    def _flush(self, now: float) -> None:
        """Send the states whose delay is over."""
        while self.out_q and self.out_q[0][0] <= now:
            try:
                self.sock.send(self.out_q.popleft()[1])
            except OSError:
                pass  # the target is gone: the loop goes on, reusing the last command

    def _receive(self) -> None:
        """Take every command waiting in the socket (dropped with the drop rate, held ``delay_ms``)."""
        while (data := self._recv()) is not None:
            # stamped after recv: the target may have run (and answered) while this process was inside send()
            t_rx = time.perf_counter()
            self.counters["commands_received"] += 1
            if self.rng_in.random() < self.drop_rate:
                self.counters["commands_dropped"] += 1
            else:
                self.in_q.append((t_rx + self.D, data))

    def _recv(self) -> bytes | None:
        """One datagram waiting in the socket, or None."""
        try:
            return self.sock.recv(1400 if self.egm else pk.command_bytes(self.n_joints) + 64)
        except (BlockingIOError, ConnectionRefusedError):
            return None

    def _deliver(self, k: int, t_arr: float, data: bytes, cmd):
        """Sort one arrived command during cycle ``k``; returns the cycle's command so far."""
        got, _ = self._decode(data)
        if got is None:
            self.counters["malformed"] += 1
            return cmd
        if got.seq < self.n_max:
            self.answered[got.seq] = True
        if got.seq == k and cmd is None:
            if t_arr < self.slot_end:
                self.roundtrip_us[k] = (t_arr - self.sent_at[k]) * 1e6
                return got
            self._late(k)
        elif got.seq > k and got.seq < self.n_max and got.seq not in self.early:
            self.early[got.seq] = got
        elif got.seq < k:
            self._late(got.seq)
        else:
            self.counters["unexpected_commands"] += 1
        return cmd

    def _decode(self, data: bytes):
        if self.egm:
            from slosh_toolkit.codegen.hil.egm_wire import decode_sensor

            return decode_sensor(data, self.n_joints)
        return pk.decode_command(data, self.key, self.n_joints)

    def _late(self, seq: int) -> None:
        self.counters["late_commands"] += 1
        if not self.used[seq]:
            self.deadline_miss[seq] = True

    def drain(self, n: int) -> None:
        """After the run's ``n`` cycles: count the late commands still on their way (not used)."""
        t_drain = time.perf_counter() + max(2 * self.D, 0.0) + 0.01
        while time.perf_counter() < t_drain:
            data = self._recv()
            if data is None:
                time.sleep(0.001)
                continue
            self.counters["commands_received"] += 1
            got, _ = self._decode(data)
            if got is not None and got.seq < n:
                self._late(got.seq)
                self.answered[got.seq] = True

    def final_counters(self, n: int) -> dict:
        """The counters after ``n`` cycles, with ``states_unsent`` (held by the delay when the
        run ended) and ``commands_missing`` (cycles whose command never came through)."""
        c = dict(self.counters)
        c["states_unsent"] = len(self.out_q)
        c["commands_missing"] = int(n - np.sum(self.answered[:n]))
        return c
