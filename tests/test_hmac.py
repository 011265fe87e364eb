"""SHA-256 and HMAC-SHA256 in C (runtime/slosh_hmac.c, written from FIPS 180-4 and RFC 2104)
against Python's hashlib and hmac: seeded random messages and keys, every block boundary,
incremental updates, the FIPS 180-4 examples and the RFC 4231 test vectors."""

from __future__ import annotations

import ctypes
import hashlib
import hmac
from pathlib import Path

import numpy as np
import pytest

RUNTIME = Path(__file__).resolve().parents[1] / "codegen" / "runtime"

# RFC 4231 Sec. 4.2-4.8: (key, data, HMAC-SHA-256); test case 5 is truncated to 128 bits
RFC4231 = [
    (b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (b"Jefe", b"what do ya want for nothing?", "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"),
    (b"\xaa" * 20, b"\xdd" * 50, "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (bytes(range(1, 26)), b"\xcd" * 50, "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"),
    (b"\x0c" * 20, b"Test With Truncation", "a3b6167473100ee06e0c796c2955552b"),
    (b"\xaa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First",
     "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"),
    (b"\xaa" * 131, b"This is a test using a larger than block-size key and a larger than block-size data. The key "
                    b"needs to be hashed before being used by the HMAC algorithm.",
     "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"),
]

# FIPS 180-4 examples (NIST's SHA256.pdf): "abc" and the two-block 448-bit message
FIPS = [
    (b"", "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"),
    (b"abc", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"),
    (b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq",
     "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"),
]


class CSha(ctypes.Structure):
    _fields_ = [("h", ctypes.c_uint32 * 8), ("n", ctypes.c_uint64), ("buf", ctypes.c_ubyte * 64),
                ("fill", ctypes.c_size_t)]


class CKey(ctypes.Structure):
    _fields_ = [("inner", CSha), ("outer", CSha)]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    from slosh_toolkit.codegen.build import compile_libraries

    folder = tmp_path_factory.mktemp("hmac")
    libs = compile_libraries([RUNTIME / "slosh_hmac.c"], folder, "slosh_hmac")
    lib = ctypes.CDLL(str(libs.shared))
    b = ctypes.c_char_p
    lib.slosh_sha256.argtypes = [b, ctypes.c_size_t, b]
    lib.slosh_sha256_init.argtypes = [ctypes.POINTER(CSha)]
    lib.slosh_sha256_update.argtypes = [ctypes.POINTER(CSha), b, ctypes.c_size_t]
    lib.slosh_sha256_final.argtypes = [ctypes.POINTER(CSha), b]
    lib.slosh_hmac_sha256.argtypes = [b, ctypes.c_size_t, b, ctypes.c_size_t, b]
    lib.slosh_hmac_init.argtypes = [ctypes.POINTER(CKey), b, ctypes.c_size_t]
    lib.slosh_hmac_tag.argtypes = [ctypes.POINTER(CKey), b, ctypes.c_size_t, b]
    lib.slosh_hmac_equal.argtypes = [b, b, ctypes.c_size_t]
    return lib


def c_sha(lib, data: bytes) -> bytes:
    out = ctypes.create_string_buffer(32)
    lib.slosh_sha256(data, len(data), out)
    return out.raw


def c_hmac(lib, key: bytes, msg: bytes) -> bytes:
    out = ctypes.create_string_buffer(32)
    lib.slosh_hmac_sha256(key, len(key), msg, len(msg), out)
    return out.raw


def test_fips_180_4_examples(lib):
    for msg, digest in FIPS:
        assert c_sha(lib, msg).hex() == digest == hashlib.sha256(msg).hexdigest()
    million = b"a" * 1_000_000
    assert c_sha(lib, million).hex() == "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"


def test_sha256_matches_hashlib_on_random_messages(lib):
    rng = np.random.default_rng(31)
    lengths = sorted({*range(0, 130), 183, 184, 191, 192, 193, 255, 256, 1000, 4096, 4097})
    for n in lengths:
        for _ in range(3):
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            assert c_sha(lib, data) == hashlib.sha256(data).digest(), n


def test_sha256_incremental_updates(lib):
    """Any split of the message into updates gives the one-shot digest."""
    rng = np.random.default_rng(32)
    for _ in range(200):
        n = int(rng.integers(0, 600))
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        cuts = sorted(int(c) for c in rng.integers(0, n + 1, int(rng.integers(0, 6))))
        s = CSha()
        lib.slosh_sha256_init(ctypes.byref(s))
        prev = 0
        for c in [*cuts, n]:
            lib.slosh_sha256_update(ctypes.byref(s), data[prev:c], c - prev)
            prev = c
        out = ctypes.create_string_buffer(32)
        lib.slosh_sha256_final(ctypes.byref(s), out)
        assert out.raw == hashlib.sha256(data).digest()


def test_rfc_4231_vectors(lib):
    for key, data, tag in RFC4231:
        assert c_hmac(lib, key, data).hex().startswith(tag)
        assert hmac.new(key, data, hashlib.sha256).hexdigest().startswith(tag)


def test_hmac_matches_python_on_random_keys_and_messages(lib):
    rng = np.random.default_rng(33)
    for _ in range(300):
        key = rng.integers(0, 256, int(rng.choice([0, 1, 16, 32, 63, 64, 65, 100, 131, 1024])),
                           dtype=np.uint8).tobytes()
        msg = rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8).tobytes()
        want = hmac.new(key, msg, hashlib.sha256).digest()
        assert c_hmac(lib, key, msg) == want
        k = CKey()  # the prepared key gives the same tag, and can be used again
        lib.slosh_hmac_init(ctypes.byref(k), key, len(key))
        for _ in range(2):
            out = ctypes.create_string_buffer(32)
            lib.slosh_hmac_tag(ctypes.byref(k), msg, len(msg), out)
            assert out.raw == want


def test_equal(lib):
    a = bytes(range(32))
    assert lib.slosh_hmac_equal(a, a, 32) == 1
    for i in (0, 17, 31):
        b = bytearray(a)
        b[i] ^= 0x40
        assert lib.slosh_hmac_equal(a, bytes(b), 32) == 0
    assert lib.slosh_hmac_equal(b"", b"", 0) == 1
