"""Instance files of the C-loop benchmark ``slosh_ctrl_bench`` (see its source for the format)."""

from __future__ import annotations

import struct
import subprocess
from pathlib import Path

import numpy as np

from slosh_toolkit.layouts import BENCH_IN, BENCH_OUT, NQ, QP

__all__ = ["write_instances", "read_results", "run_bench"]

REC, OUT = BENCH_IN.size, BENCH_OUT.size


def write_instances(path: str | Path, qp: np.ndarray, qd: np.ndarray, qdd_max: np.ndarray) -> None:
    """Write N instances (layout :data:`slosh_toolkit.layouts.BENCH_IN`): ``qp`` (N, 63), ``qd`` (N, 6),
    ``qdd_max`` (6,) or (N, 6)."""
    qp = np.asarray(qp, dtype="<f8").reshape(-1, QP.size)
    n = qp.shape[0]
    qd = np.broadcast_to(np.asarray(qd, dtype="<f8"), (n, NQ))
    qm = np.broadcast_to(np.asarray(qdd_max, dtype="<f8"), (n, NQ))
    with open(path, "wb") as f:
        f.write(b"SLQP" + struct.pack("<III", 1, n, REC))
        cols = {"qp": qp, "qd": qd, "qdd_max": qm}
        f.write(np.ascontiguousarray(np.hstack([cols[c.name] for c in BENCH_IN.fields]), dtype="<f8").tobytes())


def read_results(path: str | Path, n: int) -> dict:
    """Results of ``slosh_ctrl_bench``: a (N, 4), u (N, 6), status, path, iterations, ns (N,)."""
    r = np.fromfile(path, dtype="<f8").reshape(n, OUT)
    cols = {f.name: r[:, BENCH_OUT.slice(f.name)] for f in BENCH_OUT.fields}
    out = {k: (v if BENCH_OUT.field(k).length > 1 else v[:, 0]) for k, v in cols.items()}
    for k in ("status", "path", "iterations"):
        out[k] = out[k].astype(int)
    return out


def run_bench(exe: str | Path, qp: np.ndarray, qd: np.ndarray, qdd_max: np.ndarray, workdir: str | Path,
              repeat: int = 20, timeout: float = 600.0) -> tuple[dict, subprocess.CompletedProcess]:
    """Write the instances, run the benchmark executable, read its results."""
    w = Path(workdir)
    inp, out = w / "instances.bin", w / "results.bin"
    write_instances(inp, qp, qd, qdd_max)
    p = subprocess.run([str(exe), str(inp), str(out), str(repeat)], capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError(f"{exe} failed ({p.returncode}): {p.stderr.strip()[:2000]}")
    return read_results(out, np.asarray(qp).reshape(-1, QP.size).shape[0]), p
