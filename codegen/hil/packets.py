"""The UDP packets of the HIL loop: the Python twin of ``codegen/runtime/slosh_hil_packet.c``.

Layout (little-endian; ``docs/hil.md``): a 16-byte header ``magic "SLSH", version u16, type
u16, length u16, flags u16, seq u32``, the payload, and a CRC-32 (zlib's) of every byte before
it. A state packet (plant -> target, 156 bytes) carries ``t_ns u64, q f64[6], qd f64[6],
liquid f64[4]``; a command packet (target -> plant, 188 bytes) carries ``t_ns u64, q_ref
f64[6], qd_ref f64[6], u f64[6], status i32, info u32, compute_ns u64``.

Decoding never raises on bad bytes: it returns ``None`` and the reason, so that the caller can
count and ignore garbage.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

__all__ = ["VERSION", "STATE", "COMMAND", "STATE_BYTES", "COMMAND_BYTES", "LIQUID_STATE", "LIQUID_ANGLE",
           "EXTRAPOLATED", "STOPPING", "State", "Command", "encode_state", "encode_command", "decode_state",
           "decode_command", "DecodeError", "REASONS"]

VERSION = 1
STATE, COMMAND = 1, 2
MAGIC = b"SLSH"
LIQUID_STATE, LIQUID_ANGLE = 0x1, 0x2
EXTRAPOLATED, STOPPING = 0x1, 0x2

_HEADER = struct.Struct("<4sHHHHI")
_STATE = struct.Struct("<Q16d")
_COMMAND = struct.Struct("<Q18diIQ")
_CRC = struct.Struct("<I")
STATE_BYTES = _HEADER.size + _STATE.size + _CRC.size
COMMAND_BYTES = _HEADER.size + _COMMAND.size + _CRC.size
if (STATE_BYTES, COMMAND_BYTES) != (156, 188):  # the layout is fixed by docs/hil.md
    raise RuntimeError(f"HIL packet layout changed: {STATE_BYTES}, {COMMAND_BYTES} bytes")

# the decode results of slosh_hil_packet.h
REASONS = {0: "ok", 1: "length", 2: "magic", 3: "version", 4: "type", 5: "checksum", 6: "value"}


class DecodeError(ValueError):
    """Not a valid packet (used by :func:`decode_state`/:func:`decode_command` with ``strict=True``)."""


@dataclass(frozen=True)
class State:
    """A state packet: cycle ``seq``, plant time ``t_ns`` [ns], ``q`` (6,) [rad], ``qd`` (6,)
    [rad/s], ``liquid`` (4,) (the pendulum deviation [rad, rad/s] or measured angles, per
    ``flags``)."""

    seq: int
    t_ns: int
    q: np.ndarray
    qd: np.ndarray
    liquid: np.ndarray
    flags: int = LIQUID_STATE


@dataclass(frozen=True)
class Command:
    """A command packet: ``q_ref``, ``qd_ref`` at the next sample, ``u`` over the cycle,
    the step ``status``, ``info`` (path | iterations << 8), ``compute_ns``, ``flags``."""

    seq: int
    t_ns: int
    q_ref: np.ndarray
    qd_ref: np.ndarray
    u: np.ndarray
    status: int
    info: int
    compute_ns: int
    flags: int = 0

    @property
    def extrapolated(self) -> bool:
        return bool(self.flags & EXTRAPOLATED)

    @property
    def stopping(self) -> bool:
        return bool(self.flags & STOPPING)


def _seal(body: bytearray) -> bytes:
    body += _CRC.pack(zlib.crc32(body) & 0xFFFFFFFF)
    return bytes(body)


def encode_state(s: State) -> bytes:
    """The 156 bytes of a state packet."""
    vals = np.concatenate([np.asarray(s.q, float).ravel(), np.asarray(s.qd, float).ravel(),
                           np.asarray(s.liquid, float).ravel()])
    if vals.size != 16:
        raise ValueError(f"state packet needs q (6), qd (6) and liquid (4), got {vals.size} numbers")
    body = bytearray(_HEADER.pack(MAGIC, VERSION, STATE, STATE_BYTES, s.flags, s.seq & 0xFFFFFFFF))
    body += _STATE.pack(int(s.t_ns), *vals.tolist())
    return _seal(body)


def encode_command(c: Command) -> bytes:
    """The 188 bytes of a command packet (the target's side; used by tests)."""
    vals = np.concatenate([np.asarray(c.q_ref, float), np.asarray(c.qd_ref, float), np.asarray(c.u, float)])
    body = bytearray(_HEADER.pack(MAGIC, VERSION, COMMAND, COMMAND_BYTES, c.flags, c.seq & 0xFFFFFFFF))
    body += _COMMAND.pack(int(c.t_ns), *vals.tolist(), int(c.status), int(c.info), int(c.compute_ns))
    return _seal(body)


def _check(buf: bytes, kind: int, length: int) -> int:
    if len(buf) < _HEADER.size + _CRC.size:
        return 1
    magic, version, typ, n, _flags, _seq = _HEADER.unpack_from(buf)
    if magic != MAGIC:
        return 2
    if version != VERSION:
        return 3
    if typ != kind:
        return 4
    if len(buf) != length or n != length:
        return 1
    if zlib.crc32(buf[:-4]) & 0xFFFFFFFF != _CRC.unpack_from(buf, len(buf) - 4)[0]:
        return 5
    return 0


def decode_state(buf: bytes) -> tuple[State | None, int]:
    """``(State, 0)`` or ``(None, code)`` with a code of :data:`REASONS`."""
    e = _check(buf, STATE, STATE_BYTES)
    if e:
        return None, e
    _, _, _, _, flags, seq = _HEADER.unpack_from(buf)
    t_ns, *v = _STATE.unpack_from(buf, _HEADER.size)
    if not all(math.isfinite(x) for x in v) or flags not in (LIQUID_STATE, LIQUID_ANGLE):
        return None, 6
    a = np.array(v)
    return State(seq, t_ns, a[0:6], a[6:12], a[12:16], flags), 0


def decode_command(buf: bytes) -> tuple[Command | None, int]:
    """``(Command, 0)`` or ``(None, code)`` with a code of :data:`REASONS`."""
    e = _check(buf, COMMAND, COMMAND_BYTES)
    if e:
        return None, e
    _, _, _, _, flags, seq = _HEADER.unpack_from(buf)
    t_ns, *rest = _COMMAND.unpack_from(buf, _HEADER.size)
    v, status, info, compute_ns = rest[:18], rest[18], rest[19], rest[20]
    if not all(math.isfinite(x) for x in v) or flags & ~(EXTRAPOLATED | STOPPING):
        return None, 6
    a = np.array(v)
    return Command(seq, t_ns, a[0:6], a[6:12], a[12:18], status, info, compute_ns, flags), 0
