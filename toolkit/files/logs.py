"""File formats of slosh-toolkit (see ``docs/formats.md``) and atomic output.

Every writer goes through :func:`slosh_toolkit.files.outputs.atomic_output`: the data are written to a
temporary file in the destination folder and renamed over the destination only when complete,
so a failure leaves nothing behind. Every reader raises :class:`slosh_toolkit.errors.DataError` with a one-line
reason on a missing, empty, garbled or inconsistent file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

from slosh_toolkit.errors import DataError
from slosh_toolkit.files.limits import LIMITS
from slosh_toolkit.files.outputs import atomic_output

__all__ = [
    "atomic_output",
    "write_json",
    "read_container_path",
    "read_json",
    "read_toml",
    "json_number",
    "short_repr",
    "existing_file",
    "error_reason",
    "size_text",
    "h5_call",
    "MAX_TABLE_BYTES",
    "finite_number",
    "write_prediction",
    "open_h5",
    "write_trajectory_log",
    "read_trajectory_log",
    "TRAJECTORY_DATASETS",
]


def write_json(path: str | os.PathLike, obj: dict) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --------------------------------------------------------------------------- limits of the readers (docs/formats.md)
MAX_TABLE_BYTES, MAX_JSON_BYTES = 1 << 30, 1 << 20  # CSV tables; params files (a few hundred bytes)
#: An HDF5 dataset is read only if it declares at most max(H5_SIZE_FACTOR x the file's size, H5_MIN_CAP, or
#: H5_FILTERED_CAP for chunked data with filters such as gzip), and at most H5_MAX_READ in one read.
H5_SIZE_FACTOR, H5_MIN_CAP, H5_FILTERED_CAP, H5_MAX_READ = 64, 64 << 20, 1 << 30, 2 << 30
H5_MAX_ATTR_BYTES, H5_MAX_MEMBERS = 16 << 20, 10_000  # one attribute; members or attributes of a group
# samples, |t| [s], |x|, |y|, |z| [m]: the table of slosh_toolkit.files.limits
MAX_PATH_SAMPLES = int(LIMITS["path_samples"].hi)
MAX_PATH_TIME, MAX_PATH_POSITION = LIMITS["path_time"].hi, LIMITS["path_position"].hi
_PREDICT_MAX_STEP = 0.005  # slosh predict resamples a path at its median step, at most this [s]
#: What h5py raises on a garbled, truncated or hostile file (caught only around h5py calls).
H5_ERRORS = (OSError, LookupError, RuntimeError, TypeError, ValueError, ArithmeticError, MemoryError)
_KINDS = {"b": "boolean", "c": "complex", "S": "string", "U": "string", "O": "variable-length, string or reference",
          "V": "compound, array or opaque", "M": "date", "m": "time-delta"}


def error_reason(e: BaseException) -> str:  # "Class: message", one line of at most ~200 characters
    msg = " ".join(str(e).split())
    msg = msg if len(msg) <= 200 else msg[:197] + "..."
    return f"{e.__class__.__name__}: {msg}" if msg else e.__class__.__name__


def short_repr(value, n: int = 80) -> str:
    """``repr(value)`` as a message shows it: cut to about ``n`` characters; an integer of more than
    40 digits by its number of digits (``repr`` refuses one of more than 4300)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**40:
        return f"an integer of {len(str(abs(value))) if abs(value).bit_length() < 14000 else 'more than 4000'} digits"
    r = repr(value)
    return r if len(r) <= n else r[: n - 3] + "..."



def finite_number(value) -> float | None:
    """``float(value)`` of a finite number read from a file (JSON, TOML); None for anything else: a
    boolean, text, NaN or infinity, an integer too large for a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def size_text(n: int) -> str:
    k = next((k for k in (30, 20, 10) if n >= 1 << k), 0)
    return f"{n / (1 << k):.3g} {({30: 'GiB', 20: 'MiB', 10: 'KiB'})[k]}" if k else f"{n} bytes"


def h5_call(message: str, fn):
    """``fn()``, with h5py's errors raised as ``DataError(f"{message} ({reason})")``."""
    try:
        return fn()
    except DataError:
        raise
    except H5_ERRORS as e:
        err = error_reason(e)
    raise DataError(f"{message} ({err})")


def existing_file(path: str | os.PathLike, what: str) -> Path:
    p = Path(path)
    try:
        problem = ("does not exist" if not p.exists() else "is a directory, not a file" if p.is_dir() else
                   "is not a regular file" if not p.is_file() else "is empty" if p.stat().st_size == 0 else None)
    except (OSError, ValueError) as e:
        problem = f"cannot be accessed ({error_reason(e)})"
    if problem:
        raise DataError(f"{what} {str(p)!r} {problem}")
    return p


def _read_bytes(p: Path, what: str, max_bytes: int) -> bytes:
    """The bytes of a file; one larger than ``max_bytes`` is refused before it is read."""
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            raw = fh.read(max_bytes + 1) if size <= max_bytes else b""
    except (OSError, MemoryError) as e:
        raise DataError(f"{what} {str(p)!r} cannot be read ({error_reason(e)})") from None
    if max(size, len(raw)) > max_bytes:
        raise DataError(f"{what} {str(p)!r} is too large: {size_text(max(size, len(raw)))}, at most {size_text(max_bytes)}")
    return raw


def is_hdf5(path: str | os.PathLike) -> bool:
    """True when the file starts with the HDF5 signature."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError as e:
        raise DataError(f"file {str(path)!r} cannot be read ({error_reason(e)})") from None


@contextlib.contextmanager
def open_h5(path: str | os.PathLike, what: str = "file"):
    """Open an HDF5 file for reading, turning h5py's errors into :class:`DataError`. Read it with
    :func:`h5_dataset`, :func:`h5_read` and :func:`h5_attr`, which check before they read."""
    import h5py

    p = existing_file(path, what)
    f = h5_call(f"{what} {str(p)!r} is not a readable HDF5 file", lambda: h5py.File(p, "r"))
    try:
        yield f
    finally:
        with contextlib.suppress(Exception):
            f.close()


def _h5_label(obj, what: str) -> str:
    try:
        return f"{what} {obj.file.filename!r}"
    except (AttributeError, *H5_ERRORS):
        return what


def h5_names(obj, what: str, attrs: bool = False) -> list[str]:
    """The sorted names of the members (or attributes) of an HDF5 group, at most H5_MAX_MEMBERS."""
    label = _h5_label(obj, what)
    n = h5_call(f"{label}: its members cannot be listed", lambda: len(obj.attrs if attrs else obj))
    if n > H5_MAX_MEMBERS:
        raise DataError(f"{label} has {n} {'attributes' if attrs else 'members'}, more than {H5_MAX_MEMBERS}")
    return h5_call(f"{label}: its members cannot be listed", lambda: sorted((obj.attrs if attrs else obj).keys()))


def h5_get(f, name: str, what: str):
    """The member ``name`` (a top-level name; None if there is none) reached by a hard link: soft
    and external links are refused (an external link would open another file)."""
    import h5py

    label, here = _h5_label(f, what), short_repr(name)
    if not isinstance(name, str) or name in ("", ".", "..") or "/" in name:
        raise DataError(f"{label}: {here} is not a top-level dataset name")
    link = h5_call(f"{label}: {here} cannot be looked up", lambda: f.get(name, getlink=True))
    if link is None:
        return None
    if not isinstance(link, h5py.HardLink):
        kind = {h5py.SoftLink: "a soft link", h5py.ExternalLink: "an external link"}.get(type(link), "a link")
        raise DataError(f"{label}: {here} is {kind}; only plain datasets inside the file are read")
    return h5_call(f"{label}: {here} cannot be opened", lambda: f[name])


def h5_checked(f, name: str, what: str, kinds: str = "iuf", lazy: bool = False):
    """The h5py dataset ``name``, checked before anything is read: no links (:func:`h5_get`),
    external storage or virtual dataset, a dtype kind in ``kinds`` (``b`` bool, ``i``/``u``
    integers, ``f`` floats), a dataspace, and a declared size within the caps above (without
    H5_MAX_READ when ``lazy``: a dataset read piece by piece, e.g. the frames of a depth log)."""
    import h5py

    label = _h5_label(f, what)
    obj = h5_get(f, name, what)
    if obj is None:
        names = h5_names(f, what)
        listed = ", ".join(short_repr(k, 40)[1:-1] for k in names[:20]) + (", ..." if len(names) > 20 else "")
        raise DataError(f"{label} has no dataset {short_repr(name)} (it has: {listed or 'nothing'})")
    if not isinstance(obj, h5py.Dataset):
        kind = "group" if isinstance(obj, h5py.Group) else type(obj).__name__
        raise DataError(f"{label}: {short_repr(name)} is a {kind}, not a dataset")
    ds = f"{label}: dataset {short_repr(name)}"
    dtype, shape, external, virtual, filtered, size = h5_call(f"{ds} cannot be inspected", lambda: (
        obj.dtype, obj.shape, obj.external, obj.is_virtual, obj.id.get_create_plist().get_nfilters() > 0,
        int(f.file.id.get_filesize())))
    if external or virtual:
        where = "keeps its data in external files" if external else "is a virtual dataset (it maps other files)"
        raise DataError(f"{ds} {where}; only data inside the file are read")
    if dtype.kind not in kinds:
        raise DataError(f"dataset {short_repr(name)} of {label} is not numeric (it holds {_KINDS.get(dtype.kind, 'other')} "
                        f"values, dtype {short_repr(str(dtype), 60)})")
    if shape is None:
        raise DataError(f"{ds} holds no data (null dataspace)")
    declared = math.prod(int(s) for s in shape) * int(dtype.itemsize)
    cap = max(H5_SIZE_FACTOR * size, H5_FILTERED_CAP if filtered else H5_MIN_CAP)
    cap = cap if lazy else min(cap, H5_MAX_READ)
    if declared > cap:
        raise DataError(f"{ds} declares shape {shape} of {dtype} ({size_text(declared)}) in a file of {size_text(size)}; "
                        f"at most {size_text(cap)} are read")
    return obj


def h5_read(f, name: str, what: str, kinds: str = "iuf") -> np.ndarray:
    """Dataset ``name`` checked (:func:`h5_checked`) and read whole."""
    dset = h5_checked(f, name, what, kinds)
    return h5_call(f"{_h5_label(f, what)}: dataset {short_repr(name)} cannot be read", lambda: np.asarray(dset[()]))


def h5_dataset(f, name: str, what: str, ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Read dataset ``name`` as float array (:func:`h5_read`) of ``ndim`` dimensions."""
    a = h5_read(f, name, what).astype(float)
    allowed = (ndim,) if isinstance(ndim, int) else ndim
    if allowed is not None and a.ndim not in allowed:
        raise DataError(f"dataset {short_repr(name)} of {_h5_label(f, what)} must have {' or '.join(map(str, allowed))} "
                        f"dimensions, got shape {a.shape}")
    return a


_MISSING = object()


def h5_attr(obj, name: str, what: str, default=_MISSING):
    """Attribute ``name`` (``default`` when absent), checked before it is read: at most
    H5_MAX_ATTR_BYTES, numbers or strings (``str``), the global heap sound for a string."""
    import h5py

    label = f"{_h5_label(obj, what)}: attribute {short_repr(name)}"

    def inspect():
        if name not in obj.attrs:
            return None
        a = obj.attrs.get_id(name)
        n = math.prod(int(s) for s in a.shape) if a.shape is not None else 0
        return a.dtype, max(n * int(a.dtype.itemsize), int(a.get_storage_size()))

    info = h5_call(f"{label} cannot be read", inspect)
    if info is None:
        if default is _MISSING:
            raise DataError(f"{_h5_label(obj, what)} has no attribute {short_repr(name)}")
        return default
    dtype, declared = info
    if declared > H5_MAX_ATTR_BYTES:
        raise DataError(f"{label} declares {size_text(declared)}, more than {size_text(H5_MAX_ATTR_BYTES)}")
    if dtype.kind not in "biufSUO" or (dtype.kind == "O" and h5py.check_string_dtype(dtype) is None):
        raise DataError(f"{label} holds {_KINDS.get(dtype.kind, 'other')} values (dtype {short_repr(str(dtype), 60)})")
    if dtype.kind == "O":  # variable-length strings live in the file's global heap
        bad = h5_call(f"{label}: the file cannot be checked", lambda: _bad_global_heap(obj.file.filename))
        if bad is not None:
            raise DataError(f"{label}: the global heap collection at byte {bad} of the file is corrupted")
    v = h5_call(f"{label} cannot be read", lambda: obj.attrs[name])
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else v


def h5_attr_number(obj, name: str, what: str, default=_MISSING) -> float:
    """A real scalar attribute as float (booleans, strings and arrays refused)."""
    v = h5_attr(obj, name, what, default)
    a = np.asarray(v)
    if v is not default and (a.dtype.kind not in "iuf" or a.size != 1):
        shown = a.item() if a.ndim == 0 and a.dtype.kind != "O" else v
        raise DataError(f"{_h5_label(obj, what)}: attribute {short_repr(name)} must be a number, got {short_repr(shown, 60)}")
    return v if v is default else float(a.reshape(()))


def _bad_global_heap(path: str) -> int | None:
    """Offset of the first inconsistent global heap collection ("GCOL") of an HDF5 file, or None. The
    library walks a collection's objects by their sizes; an object of size 0 makes it loop forever,
    one past the end makes it read outside its buffer. The walk must end at the collection's end."""
    import mmap

    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as m:
        n = len(m)  # the size of lengths is in the superblock (at 0, 512, 1024, ...)
        base = next((b for b in [0] + [512 << i for i in range(48)] if m[b:b + 8] == b"\x89HDF\r\n\x1a\n"), None)
        length = 8 if base is None or base + 16 > n else m[base + 14] if m[base + 8] < 2 else m[base + 10]
        length = length if length in (2, 4, 8, 16) else 8
        hdr = 8 + length  # of the collection and of each object
        pos = m.find(b"GCOL")
        while pos >= 0:
            size = int.from_bytes(m[pos + 8:pos + hdr], "little") if pos + hdr <= n and m[pos + 4] == 1 else 0
            p = hdr if hdr <= size and pos + size <= n else size  # (beyond the file's end the library fails)
            while p + hdr <= size:
                idx = int.from_bytes(m[pos + p:pos + p + 2], "little")
                osize = int.from_bytes(m[pos + p + 8:pos + p + hdr], "little")
                need = (hdr + (osize + 7) // 8 * 8) % (1 << 64) if idx > 0 else osize
                if need == 0 or p + need > size:
                    return pos
                p += need
            pos = m.find(b"GCOL", pos + 1)
    return None


def read_container_path(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a container trajectory: CSV ``t, x, y, z, ...``, HDF5 ``t`` + ``position`` (N, 3), or a
    trajectory log's ``t`` + ``x`` (N, 6: the container frame's origin first): at most
    MAX_PATH_SAMPLES samples (also at the prediction's step), finite, within MAX_PATH_TIME and
    MAX_PATH_POSITION (:func:`slosh_toolkit.liquid.prediction.predict` checks that time increases strictly).

    Returns
    -------
    t : (N,) ndarray [s], pos : (N, 3) ndarray [m]
    """
    p = existing_file(path, "trajectory")
    if is_hdf5(p):
        with open_h5(p, "trajectory") as f:
            t = h5_dataset(f, "t", "trajectory", 1)
            # a trajectory log (slosh simulate, hil, plan): its pose
            log = h5_call(f"trajectory {str(p)!r}: its members cannot be listed",
                          lambda: "position" not in f and "x" in f)
            pos = h5_dataset(f, "x" if log else "position", "trajectory", 2)
        if log:
            if pos.ndim != 2 or pos.shape != (t.size, 6):
                raise DataError(f"trajectory log dataset 'x' must have shape ({t.size}, 6), got {pos.shape}")
            pos = pos[:, :3]
        if pos.shape != (t.size, 3):
            raise DataError(f"trajectory dataset 'position' must have shape ({t.size}, 3), got {pos.shape}")
    else:
        from slosh_toolkit.files.tables import read_table

        _, data = read_table(p, "trajectory")
        if data.shape[1] < 4:
            raise DataError(f"trajectory {str(p)!r} needs at least 4 columns (t, x, y, z), got {data.shape[1]}")
        t, pos = data[:, 0], data[:, 1:4]
    label = f"trajectory {str(p)!r}"
    if not 0 < t.size <= MAX_PATH_SAMPLES:
        raise DataError(f"{label} holds no samples" if t.size == 0 else
                        f"{label} has {t.size} samples, more than {MAX_PATH_SAMPLES}")
    for bad, why in ((~(np.isfinite(t) & np.all(np.isfinite(pos), axis=1)), "holds NaN or infinite values"),
                     (np.abs(t) > MAX_PATH_TIME, f"has |t| beyond {MAX_PATH_TIME:g} s"),
                     (np.any(np.abs(pos) > MAX_PATH_POSITION, axis=1),
                      f"has |x|, |y| or |z| beyond {MAX_PATH_POSITION:g} m")):
        if np.any(bad):
            k = int(np.argmax(bad))
            raise DataError(f"{label}: sample {k + 1} {why} (t = {t[k]:.6g} s, x, y, z = {pos[k, 0]:.6g}, "
                            f"{pos[k, 1]:.6g}, {pos[k, 2]:.6g} m)")
    steps = np.diff(t)
    if steps.size and np.all(steps > 0):  # otherwise predict() names the first step back in time
        h = float(np.median(steps))
        if not LIMITS["path_step"].contains(h):
            lim = LIMITS["path_step"]
            raise DataError(f"{label}: its median time step is {h:.3g} s; a path is sampled at steps in "
                            f"{lim.interval()} s (at most 100 kHz)")
        grid = (float(t[-1]) - float(t[0])) / min(h, _PREDICT_MAX_STEP) + 1
        if grid > MAX_PATH_SAMPLES:
            raise DataError(f"{label} spans {t[-1] - t[0]:.6g} s with a median step of {np.median(steps):.3g} s: "
                            f"{grid:.3g} samples on the uniform grid of the prediction, more than {MAX_PATH_SAMPLES}")
    return t, pos


# --------------------------------------------------------------------------- JSON and params files
def read_text(path: str | os.PathLike, what: str, max_bytes: int = MAX_JSON_BYTES, kind: str = "text") -> str:
    """The UTF-8 text (a BOM allowed) of a small file given by the user: a regular, non-empty file
    of at most ``max_bytes`` (a device, a FIFO or a directory is refused before it is opened);
    :class:`DataError` naming the file and the problem otherwise (``kind``: what it should be)."""
    p = existing_file(path, what)
    try:
        return _read_bytes(p, what, max_bytes).decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise DataError(f"{what} {str(p)!r} is not valid {kind} (byte {e.start} is not UTF-8)") from None


def read_json(path: str | os.PathLike, what: str = "JSON file", max_bytes: int = MAX_JSON_BYTES):
    """Read a JSON file given by the user. Refused: larger than ``max_bytes``, not UTF-8 (a BOM is
    allowed), invalid JSON, nesting too deep, integers of more than 4300 digits. ``NaN`` and
    ``Infinity`` (which Python writes) are accepted: the caller checks the values."""
    text = read_text(path, what, max_bytes, "JSON")
    return parse_json_text(text, f"{what} {str(Path(path))!r}")


def read_toml(path: str | os.PathLike, what: str, max_bytes: int = MAX_JSON_BYTES) -> dict:
    """Read a TOML file given by the user (a task file, a sweep spec). Refused as :class:`DataError`:
    larger than ``max_bytes``, not UTF-8, invalid TOML, nesting too deep, integers of more than 4300
    digits (Python's limit of an integer's conversion, which :mod:`tomllib` meets as a ``ValueError``)."""
    import tomllib

    text = read_text(path, what, max_bytes, "TOML")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        reason = " ".join(str(e).split())
    except RecursionError:
        reason = "nested too deeply"
    except (ValueError, MemoryError) as e:  # an integer of more than 4300 digits
        reason = error_reason(e)
    raise DataError(f"{what} {str(Path(path))!r}: not TOML ({reason})")


def parse_json_text(text: str, label: str):
    """``json.loads`` with every failure as ``DataError("<label> is not valid JSON (<reason>)")``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        reason = f"JSONDecodeError: {e.msg} at line {e.lineno} column {e.colno}"
    except RecursionError:
        reason = "RecursionError: nested too deeply"
    except (ValueError, TypeError, MemoryError) as e:  # e.g. an integer of more than 4300 digits
        reason = error_reason(e)
    raise DataError(f"{label} is not valid JSON ({reason})")


def json_number(d: dict, key: str, label: str, required: bool = True) -> float | None:
    """``d[key]``, a JSON number (not a boolean, string, array, object or null), as float; None
    when the key is optional and absent or null."""
    v = d.get(key)
    if v is None and not required:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        what = (json.dumps(v) if v is None or isinstance(v, bool) else short_repr(v, 60) if isinstance(v, str) else
                f"a JSON {'array' if isinstance(v, list) else 'object'}")
        raise DataError(f"{label}: {key!r} must be a number, got {what}")
    try:
        return float(v)
    except OverflowError:
        raise DataError(f"{label}: {key!r} is too large, an integer of {len(str(v))} digits") from None


# --------------------------------------------------------------------------- predictions
def write_prediction(path: str | os.PathLike, pred) -> None:
    """Write a :class:`slosh_toolkit.liquid.prediction.Prediction` as HDF5: ``t, alpha, theta, phi, acc``
    and, when the radius is known, ``wall_height`` [m]; attributes ``wn, xi, t_end`` and the
    settings as JSON."""
    import h5py

    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("t", data=pred.t)
            f.create_dataset("alpha", data=pred.alpha)
            f.create_dataset("theta", data=pred.theta)
            f.create_dataset("phi", data=pred.phi)
            f.create_dataset("acc", data=pred.acc)
            if pred.radius is not None:
                f.create_dataset("wall_height", data=pred.wall_height)
                f.attrs["radius"] = pred.radius
            f.attrs["wn"] = pred.params.wn
            f.attrs["xi"] = pred.params.xi
            f.attrs["t_end"] = pred.t_end
            f.attrs["model"] = getattr(pred, "model", "pendulum")
            f.attrs["settings"] = json.dumps(pred.settings)
            f.attrs["units"] = "t s, alpha/theta/phi rad, acc m/s^2, wall_height m"


# --------------------------------------------------------------------------- trajectory logs
TRAJECTORY_DATASETS = ("t", "q", "qd", "qdd", "x", "alpha", "theta", "phi", "solve_us", "status")


def write_trajectory_log(path: str | os.PathLike, data: dict, attrs: dict, extra: dict | None = None) -> None:
    """Write the trajectory log of docs/design.md (HDF5), atomically.

    Parameters
    ----------
    data : dict
        The datasets of :data:`TRAJECTORY_DATASETS` (arrays).
    attrs : dict
        ``Ts, qcqp_period, alpha_lim, wn, xi, scenario, solver, x_target, motion_time`` and
        ``config`` (a dict, stored as a JSON string).
    extra : dict, optional
        Further datasets (e.g. ``xref``, ``roundtrip_us``).
    """
    import h5py

    missing = [k for k in TRAJECTORY_DATASETS if k not in data]
    if missing:
        raise ValueError(f"trajectory log lacks {missing}")
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for k in TRAJECTORY_DATASETS:
                f.create_dataset(k, data=np.asarray(data[k]))
            for k, v in (extra or {}).items():
                f.create_dataset(k, data=np.asarray(v))
            for k, v in attrs.items():
                if k == "config":
                    f.attrs[k] = json.dumps(v, default=_json_default)
                elif isinstance(v, str):
                    f.attrs[k] = v
                else:
                    f.attrs[k] = np.asarray(v, dtype=float) if np.ndim(v) else float(v)
            f.attrs["units"] = ("t s; q rad; qd rad/s; qdd rad/s^2; x m and rad (ZYZ); alpha, theta, phi rad; "
                                "solve_us microseconds; status 0 solved, >0 fallback or failure")


def read_trajectory_log(path: str | os.PathLike) -> tuple[dict, dict]:
    """Read a trajectory log: (datasets, attributes with ``config`` parsed). Every member must be a
    plain bool, integer or float dataset (:func:`h5_checked`); attributes: :func:`h5_attr`."""
    what = "trajectory log"
    with open_h5(path, what) as f:
        names, label = h5_names(f, what), _h5_label(f, what)
        missing = [k for k in TRAJECTORY_DATASETS if k not in names]
        if missing:
            raise DataError(f"{str(path)!r} is not a trajectory log: it lacks {', '.join(missing)}")
        data = {k: h5_read(f, k, what, kinds="biuf") for k in names}
        attrs = {k: h5_attr(f, k, what) for k in h5_names(f, what, attrs=True)}
    for k, v in attrs.items():
        attrs[k] = (parse_json_text(str(v), f"{label}: attribute 'config'") if k == "config" else
                    v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v)
    return data, attrs
