"""File formats of slosh-toolkit (see ``docs/formats.md``) and atomic output.

Every writer goes through :func:`toolkit.outputs.atomic_output`: the data are written to a
temporary file in the destination folder and renamed over the destination only when complete,
so a failure leaves nothing behind. Every reader raises :class:`toolkit.errors.DataError` with a one-line
reason on a missing, empty, garbled or inconsistent file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

from toolkit.errors import DataError
from toolkit.outputs import atomic_output
from toolkit.slosh import SloshParams

__all__ = [
    "atomic_output",
    "write_json",
    "read_table",
    "read_container_path",
    "load_params",
    "save_params",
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


def _existing(path: str | os.PathLike, what: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise DataError(f"{what} {str(p)!r} does not exist")
    if p.is_dir():
        raise DataError(f"{what} {str(p)!r} is a directory, not a file")
    if p.stat().st_size == 0:
        raise DataError(f"{what} {str(p)!r} is empty")
    return p


def is_hdf5(path: str | os.PathLike) -> bool:
    """True when the file starts with the HDF5 signature."""
    with open(path, "rb") as f:
        return f.read(8) == b"\x89HDF\r\n\x1a\n"


@contextlib.contextmanager
def open_h5(path: str | os.PathLike, what: str = "file"):
    """Open an HDF5 file for reading, turning h5py's errors into :class:`DataError`."""
    import h5py

    p = _existing(path, what)
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        raise DataError(f"{what} {str(p)!r} is not a readable HDF5 file ({e.__class__.__name__})") from None
    try:
        yield f
    finally:
        f.close()


def h5_dataset(f, name: str, what: str, ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Read dataset ``name`` as float array, with a clear error when it is missing or mis-shaped."""
    if name not in f:
        raise DataError(f"{what} has no dataset {name!r} (it has: {', '.join(sorted(f.keys())) or 'nothing'})")
    try:
        a = np.asarray(f[name][()], dtype=float)
    except (TypeError, ValueError) as e:
        raise DataError(f"dataset {name!r} of {what} is not numeric ({e})") from None
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if a.ndim not in allowed:
            raise DataError(f"dataset {name!r} of {what} must have {' or '.join(map(str, allowed))} dimensions, got shape {a.shape}")
    return a


# --------------------------------------------------------------------------- text tables
def read_table(path: str | os.PathLike, what: str = "table") -> tuple[list[str] | None, np.ndarray]:
    """Read a numeric CSV table with ',' or ';' separators and an optional header line.

    Returns
    -------
    header : list of str or None
    data : (N, K) ndarray of float; empty fields are NaN.
    """
    p = _existing(path, what)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise DataError(f"{what} {str(p)!r} is not a text file") from None
    if "\x00" in text:
        raise DataError(f"{what} {str(p)!r} is not a text file (it holds NUL bytes)")
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if not lines:
        raise DataError(f"{what} {str(p)!r} holds no data")
    delim = ";" if lines[0].count(";") > lines[0].count(",") else ","
    header = None
    first = [c.strip() for c in lines[0].split(delim)]
    if not all(_is_number(c) for c in first):
        header = [c.strip().strip('"') for c in first]
        lines = lines[1:]
    if not lines:
        raise DataError(f"{what} {str(p)!r} has a header but no data rows")
    ncol = len(lines[0].split(delim))
    rows = []
    for k, ln in enumerate(lines):
        cells = ln.split(delim)
        if len(cells) != ncol:
            raise DataError(f"{what} {str(p)!r}: data row {k + 1} has {len(cells)} fields, expected {ncol}")
        try:
            rows.append([float(c) if c.strip() else math.nan for c in cells])
        except ValueError:
            raise DataError(f"{what} {str(p)!r}: data row {k + 1} is not numeric: {ln[:60]!r}") from None
    if header is not None and len(header) != ncol:
        raise DataError(f"{what} {str(p)!r}: header has {len(header)} names for {ncol} columns")
    return header, np.asarray(rows, dtype=float)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_container_path(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a container trajectory: CSV ``t, x, y, z, ...`` or HDF5 ``t`` + ``position`` (N, 3).

    Returns
    -------
    t : (N,) ndarray [s], pos : (N, 3) ndarray [m]
    """
    p = _existing(path, "trajectory")
    if is_hdf5(p):
        with open_h5(p, "trajectory") as f:
            t = h5_dataset(f, "t", "trajectory", 1)
            pos = h5_dataset(f, "position", "trajectory", 2)
        if pos.shape != (t.size, 3):
            raise DataError(f"trajectory dataset 'position' must have shape ({t.size}, 3), got {pos.shape}")
    else:
        _, data = read_table(p, "trajectory")
        if data.shape[1] < 4:
            raise DataError(f"trajectory {str(p)!r} needs at least 4 columns (t, x, y, z), got {data.shape[1]}")
        t, pos = data[:, 0], data[:, 1:4]
    if t.size == 0:
        raise DataError(f"trajectory {str(p)!r} holds no samples")
    return t, pos


# --------------------------------------------------------------------------- params files
def load_params(path: str | os.PathLike) -> tuple[SloshParams, dict]:
    """Read a params file ``{"wn": rad/s, "xi": -, "radius": m?, "fill": m?, "source": ...}``.

    Returns
    -------
    params : SloshParams
    extra : dict with the optional geometry keys that were present (``radius``, ``fill``)
    """
    p = _existing(path, "params file")
    try:
        d = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"params file {str(p)!r} is not valid JSON ({e.__class__.__name__})") from None
    if not isinstance(d, dict):
        raise DataError(f"params file {str(p)!r} must hold a JSON object")
    missing = [k for k in ("wn", "xi") if k not in d]
    if missing:
        raise DataError(f"params file {str(p)!r} lacks {', '.join(missing)}")
    mass = d.get("M", d.get("mass"))
    params = SloshParams(wn=d["wn"], xi=d["xi"], mass=mass, source=str(d.get("source", p.name)))
    extra = {k: float(d[k]) for k in ("radius", "fill") if d.get(k) is not None}
    return params, extra


def save_params(path: str | os.PathLike, params: SloshParams, **extra) -> dict:
    """Write a params file (atomically) and return the dict written."""
    d = {"wn": params.wn, "xi": params.xi}
    d.update({k: v for k, v in extra.items() if v is not None})
    if params.mass is not None:
        d["M"] = params.mass
    d["source"] = params.source or "slosh-toolkit"
    write_json(path, d)
    return d


# --------------------------------------------------------------------------- predictions
def write_prediction(path: str | os.PathLike, pred) -> None:
    """Write a :class:`toolkit.predict.Prediction` as HDF5: ``t, alpha, theta, phi, acc``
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
            f.attrs["settings"] = json.dumps(pred.settings)
            f.attrs["units"] = "t s, alpha/theta/phi rad, acc m/s^2, wall_height m"


# --------------------------------------------------------------------------- trajectory logs
TRAJECTORY_DATASETS = ("t", "q", "qd", "qdd", "x", "alpha", "theta", "phi", "solve_us", "status")


def write_trajectory_log(path: str | os.PathLike, data: dict, attrs: dict, extra: dict | None = None) -> None:
    """Write the trajectory log of DESIGN.md (HDF5), atomically.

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
    """Read a trajectory log: (datasets, attributes with ``config`` parsed)."""
    with open_h5(path, "trajectory log") as f:
        data = {k: np.asarray(f[k][()]) for k in f.keys()}
        attrs = {k: (json.loads(v) if k == "config" else (v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v))
                 for k, v in f.attrs.items()}
    missing = [k for k in TRAJECTORY_DATASETS if k not in data]
    if missing:
        raise DataError(f"{path} is not a trajectory log: it lacks {', '.join(missing)}")
    return data, attrs
