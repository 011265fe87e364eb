"""The HIL packet codec: the C codec (runtime/slosh_hil_packet.c) and its Python twin produce
and accept the same bytes; garbage is rejected with the same reason and never crashes."""

from __future__ import annotations

import ctypes
import zlib
from pathlib import Path

import numpy as np
import pytest

from codegen.hil import packets as pk

RUNTIME = Path(__file__).resolve().parents[1] / "codegen" / "runtime"


class CState(ctypes.Structure):
    _fields_ = [("seq", ctypes.c_uint32), ("flags", ctypes.c_uint16), ("t_ns", ctypes.c_uint64),
                ("q", ctypes.c_double * 6), ("qd", ctypes.c_double * 6), ("liquid", ctypes.c_double * 4)]


class CCommand(ctypes.Structure):
    _fields_ = [("seq", ctypes.c_uint32), ("flags", ctypes.c_uint16), ("t_ns", ctypes.c_uint64),
                ("q_ref", ctypes.c_double * 6), ("qd_ref", ctypes.c_double * 6), ("u", ctypes.c_double * 6),
                ("status", ctypes.c_int32), ("info", ctypes.c_uint32), ("compute_ns", ctypes.c_uint64)]


@pytest.fixture(scope="module")
def clib(tmp_path_factory):
    from codegen.build import compile_libraries

    folder = tmp_path_factory.mktemp("hilpk")
    libs = compile_libraries([RUNTIME / "slosh_hil_packet.c"], folder, "slosh_hil_packet")
    lib = ctypes.CDLL(str(libs.shared))
    buf = ctypes.c_char_p
    lib.slosh_hil_crc32.argtypes = [buf, ctypes.c_size_t]
    lib.slosh_hil_crc32.restype = ctypes.c_uint32
    lib.slosh_hil_encode_state.argtypes = [ctypes.POINTER(CState), ctypes.c_char_p]
    lib.slosh_hil_encode_state.restype = ctypes.c_size_t
    lib.slosh_hil_encode_command.argtypes = [ctypes.POINTER(CCommand), ctypes.c_char_p]
    lib.slosh_hil_encode_command.restype = ctypes.c_size_t
    lib.slosh_hil_decode_state.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(CState)]
    lib.slosh_hil_decode_command.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(CCommand)]
    return lib


def random_state(rng, seq=None) -> pk.State:
    return pk.State(int(rng.integers(0, 2**32)) if seq is None else seq, int(rng.integers(0, 2**63)),
                    rng.normal(size=6), rng.normal(size=6), rng.normal(size=4),
                    int(rng.choice([pk.LIQUID_STATE, pk.LIQUID_ANGLE])))


def random_command(rng) -> pk.Command:
    return pk.Command(int(rng.integers(0, 2**32)), int(rng.integers(0, 2**63)), rng.normal(size=6),
                      rng.normal(size=6), rng.normal(size=6), int(rng.integers(-5, 11)), int(rng.integers(0, 2**16)),
                      int(rng.integers(0, 2**40)), int(rng.integers(0, 4)))


def c_decode_state(lib, data: bytes):
    out = CState()
    return lib.slosh_hil_decode_state(data, len(data), ctypes.byref(out)), out


def c_decode_command(lib, data: bytes):
    out = CCommand()
    return lib.slosh_hil_decode_command(data, len(data), ctypes.byref(out)), out


def test_sizes_and_crc_match_zlib(clib):
    rng = np.random.default_rng(1)
    assert (pk.STATE_BYTES, pk.COMMAND_BYTES) == (156, 188)
    for n in (0, 1, 7, 156, 1000):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert clib.slosh_hil_crc32(data, n) == zlib.crc32(data) & 0xFFFFFFFF


def test_state_round_trip_c_and_python(clib):
    rng = np.random.default_rng(2)
    for _ in range(200):
        s = random_state(rng)
        data = pk.encode_state(s)
        assert len(data) == pk.STATE_BYTES
        cs = CState(s.seq, s.flags, s.t_ns, (ctypes.c_double * 6)(*s.q), (ctypes.c_double * 6)(*s.qd),
                    (ctypes.c_double * 4)(*s.liquid))
        buf = ctypes.create_string_buffer(pk.STATE_BYTES)
        n = clib.slosh_hil_encode_state(ctypes.byref(cs), buf)
        assert n == pk.STATE_BYTES and buf.raw == data  # the same bytes
        rc, out = c_decode_state(clib, data)
        assert rc == 0 and out.seq == s.seq and out.t_ns == s.t_ns and out.flags == s.flags
        assert list(out.q) == s.q.tolist() and list(out.liquid) == s.liquid.tolist()  # bit-exact
        back, code = pk.decode_state(data)
        assert code == 0 and back.seq == s.seq and np.array_equal(back.qd, s.qd)


def test_command_round_trip_c_and_python(clib):
    rng = np.random.default_rng(3)
    for _ in range(200):
        c = random_command(rng)
        data = pk.encode_command(c)
        cc = CCommand(c.seq, c.flags, c.t_ns, (ctypes.c_double * 6)(*c.q_ref), (ctypes.c_double * 6)(*c.qd_ref),
                      (ctypes.c_double * 6)(*c.u), c.status, c.info, c.compute_ns)
        buf = ctypes.create_string_buffer(pk.COMMAND_BYTES)
        assert clib.slosh_hil_encode_command(ctypes.byref(cc), buf) == pk.COMMAND_BYTES
        assert buf.raw == data
        rc, out = c_decode_command(clib, data)
        assert rc == 0 and out.status == c.status and out.compute_ns == c.compute_ns and list(out.u) == c.u.tolist()
        back, code = pk.decode_command(data)
        assert code == 0 and back.status == c.status and back.extrapolated == bool(c.flags & 1)
        assert np.array_equal(back.qd_ref, c.qd_ref)


def _corruptions(data: bytes, rng):
    """(bytes, expected reason) pairs: every way a packet can be wrong."""
    b = bytearray(data)
    yield data[:-1], 1
    yield data + b"\0", 1
    yield b"", 1
    yield b"SLSH", 1
    yield b"XLSH" + data[4:], 2
    v = bytearray(b)
    v[4] = 9
    yield bytes(v), 3
    t = bytearray(b)
    t[6] = 7
    yield bytes(t), 4
    for _ in range(20):  # one flipped bit anywhere after the header's fixed fields: the checksum
        f = bytearray(b)
        i = int(rng.integers(16, len(f)))
        f[i] ^= 1 << int(rng.integers(0, 8))
        yield bytes(f), 5


def test_garbage_is_rejected_with_the_same_reason(clib):
    rng = np.random.default_rng(4)
    for _ in range(20):
        data = pk.encode_state(random_state(rng))
        for bad, reason in _corruptions(data, rng):
            rc, _ = c_decode_state(clib, bad)
            assert rc == reason
            back, code = pk.decode_state(bad)
            assert back is None and code == reason
        cmd = pk.encode_command(random_command(rng))
        for bad, reason in _corruptions(cmd, rng):
            assert c_decode_command(clib, bad)[0] == reason
            assert pk.decode_command(bad) == (None, reason)
    # a state is not a command and vice versa
    assert c_decode_command(clib, data)[0] != 0 and pk.decode_command(data)[0] is None
    assert c_decode_state(clib, cmd)[0] != 0 and pk.decode_state(cmd)[0] is None


def test_random_bytes_never_decode(clib):
    rng = np.random.default_rng(5)
    for n in list(range(0, 40)) + [155, 156, 157, 187, 188, 189, 512]:
        for _ in range(20):
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            assert c_decode_state(clib, data)[0] != 0
            assert c_decode_command(clib, data)[0] != 0
            assert pk.decode_state(data)[0] is None and pk.decode_command(data)[0] is None


def test_non_finite_values_and_unknown_flags_are_rejected(clib):
    rng = np.random.default_rng(6)
    s = random_state(rng)
    q = s.q.copy()
    q[2] = np.nan
    nan_state = pk.encode_state(pk.State(s.seq, s.t_ns, q, s.qd, s.liquid, s.flags))
    assert c_decode_state(clib, nan_state)[0] == 6 and pk.decode_state(nan_state) == (None, 6)
    bad_flags = pk.encode_state(pk.State(s.seq, s.t_ns, s.q, s.qd, s.liquid, 0x4))
    assert c_decode_state(clib, bad_flags)[0] == 6 and pk.decode_state(bad_flags) == (None, 6)
    c = random_command(rng)
    inf_cmd = pk.encode_command(pk.Command(c.seq, c.t_ns, c.q_ref, c.qd_ref, np.full(6, np.inf), c.status, c.info,
                                           c.compute_ns, 0))
    assert c_decode_command(clib, inf_cmd)[0] == 6 and pk.decode_command(inf_cmd) == (None, 6)


def test_encode_state_checks_its_sizes():
    with pytest.raises(ValueError, match="q \\(6\\), qd \\(6\\) and liquid \\(4\\)"):
        pk.encode_state(pk.State(0, 0, np.zeros(5), np.zeros(6), np.zeros(4)))
