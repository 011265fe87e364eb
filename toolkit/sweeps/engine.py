"""Running a sweep (``slosh sweep``): serially, on a local Dask cluster, or on a cluster by address.

Each run is :func:`slosh_toolkit.sweeps.jobs.run_one` on one point of the spec. Rows stream to
disk as they complete: batches of rows are written as Parquet files (pyarrow) into
``OUT.parts/`` beside the output, each file written atomically, so an interrupted sweep (Ctrl-C,
a killed process, a lost cluster) loses at most the rows not yet flushed. When every run has a
row, the parts are merged into ``OUT`` (sorted by ``run``, written atomically) and removed;
``OUT.meta.json`` holds the spec and the throughput. ``--resume`` reads ``OUT`` and the parts,
skips every run already there (failed runs included: their row is their result) and runs the
rest; it refuses a spec that is not the one the rows came from.

The rows do not depend on the engine: a row holds the run's inputs and outputs only (no times,
no worker names), and the file is sorted by ``run``. The throughput goes to the meta file.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import statistics
import time
from pathlib import Path

from slosh_toolkit.errors import InputError
from slosh_toolkit.extras import require
from slosh_toolkit.sweeps.jobs import OUTPUTS, run_chunk, run_one
from slosh_toolkit.sweeps.spec import OPTIONS, SweepSpec

__all__ = ["SweepResult", "run_sweep", "read_rows", "parts_dir", "chunks", "CHUNK_MAX"]

#: Rows are flushed to a part file at least this often [s], or every FLUSH_ROWS rows.
FLUSH_SECONDS = 2.0
FLUSH_ROWS = 64
#: The most runs of the C engine in one worker task.
CHUNK_MAX = 250


class SweepResult(dict):
    """The figures of a finished (or interrupted) sweep, JSON-ready."""


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _schema(spec: SweepSpec):
    import pyarrow as pa

    types = {"float": pa.float64(), "int": pa.int64(), "str": pa.string(), "bool": pa.bool_()}
    fields = [pa.field("run", pa.int64()), pa.field("run_id", pa.string())]
    for name in sorted(set(spec.base) | set(spec.axes)):
        fields.append(pa.field(name, types[OPTIONS[spec.job][name][0]]))
    for name, (kind, _) in OUTPUTS.items():
        fields.append(pa.field(name, types[kind]))
    return pa.schema(fields, metadata={"spec_digest": spec.digest(), "job": spec.job})


def _write_part(folder: Path, seq: int, rows: list[dict], schema) -> None:
    """One part file, written beside itself and renamed (atomic). Not through the command's
    transaction: the parts outlive a failed or interrupted command, for ``--resume``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    dest = folder / f"part-{seq:06d}.parquet"
    tmp = folder / f".tmp-{os.getpid()}-{seq:06d}.parquet"
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), tmp)
    os.replace(tmp, dest)


def read_rows(out: Path, spec: SweepSpec | None = None) -> list[dict]:
    """The rows already written for ``out`` (the merged file and the parts), without duplicates."""
    import pyarrow.parquet as pq

    files = []
    if out.is_file():
        files.append(out)
    pd = parts_dir(out)
    if pd.is_dir():
        files.extend(sorted(pd.glob("part-*.parquet")))
    rows: dict[str, dict] = {}
    for f in files:
        try:
            t = pq.read_table(f)
        except Exception as e:  # noqa: BLE001 - pyarrow raises several kinds for a damaged file
            raise InputError(f"sweep results {str(f)!r} cannot be read ({type(e).__name__}: {e})") from None
        meta = t.schema.metadata or {}
        if spec is not None and meta.get(b"spec_digest", b"").decode() != spec.digest():
            raise InputError(f"sweep results {str(f)!r} come from another spec (its axes, base, job or task "
                             "differ): resume with the spec that made them, or write to a new file")
        for r in t.to_pylist():
            rows.setdefault(r["run_id"], r)
    return sorted(rows.values(), key=lambda r: r["run"])


def _client(scheduler: str, workers: int):
    from dask.distributed import Client, LocalCluster

    if scheduler == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout="10s"), None
    except (OSError, TimeoutError) as e:
        raise InputError(f"no Dask scheduler answers at {scheduler!r} ({e})") from None


def chunks(todo: list, spec: SweepSpec, workers: int) -> list[list]:
    """The runs grouped for the workers: one a task, or, for the C engine (runs of milliseconds), chunks
    of up to CHUNK_MAX runs, several per worker (for the balance and the progress bar)."""
    fast = spec.job == "simulate" and any(opts.get("engine") == "c" or (opts.get("engine", "auto") == "auto" and
                                                                       opts.get("solver") == "c") for _, _, opts in todo)
    size = max(1, min(CHUNK_MAX, -(-len(todo) // (8 * max(workers, 1))))) if fast else 1
    return [todo[i:i + size] for i in range(0, len(todo), size)]


def run_sweep(spec: SweepSpec, out: str | os.PathLike, scheduler: str = "local", workers: int = 2,
              resume: bool = False, progress: bool = True, sims: dict | None = None) -> SweepResult:
    """Run every point of ``spec`` not yet in ``out`` (module docstring).

    Parameters
    ----------
    spec : SweepSpec
    out : path-like
        The Parquet file of the rows.
    scheduler : str
        ``local`` (a LocalCluster of ``workers`` processes), ``serial`` (this process, no Dask) or
        a scheduler's address ``tcp://HOST:PORT``.
    workers : int
        Worker processes of the local cluster, in [1, 256].
    resume : bool
        Continue the sweep whose rows are in ``out``; without it an existing ``out`` is refused.
    progress : bool
        A progress bar on stderr.
    sims : dict, optional
        The simulators of the generated C code (:func:`slosh_toolkit.sweeps.jobs.run_one`), for specs with
        ``solver = "c"`` or ``engine = "c"``; with the C engine each worker takes chunks of runs.

    An interruption (KeyboardInterrupt) or a lost scheduler flushes the rows so far to the parts
    and propagates; ``resume=True`` then runs the rest.

    Needs the ``sweep`` extra (:class:`slosh_toolkit.extras.MissingExtra` without it).
    """
    from tqdm import tqdm

    require("sweep", "a sweep")
    out = Path(out)
    if scheduler not in ("local", "serial") and not scheduler.startswith("tcp://"):
        raise InputError(f"the scheduler must be 'local', 'serial' or an address tcp://HOST:PORT, got {scheduler!r}")
    if scheduler == "local" and not (isinstance(workers, int) and 1 <= workers <= 256):
        raise InputError(f"workers must be an integer in [1, 256], got {workers!r}")
    pd = parts_dir(out)
    if not resume and (out.exists() or pd.exists()):
        raise InputError(f"{str(out)!r} already holds sweep results: --resume continues that sweep; "
                         "give another --out for a new one (nothing was overwritten)")
    done = read_rows(out, spec) if resume else []
    have = {r["run_id"] for r in done}
    todo = [(k, rid, opts) for k, rid, opts in spec.points() if rid not in have]
    schema = _schema(spec)
    pd.mkdir(parents=True, exist_ok=True)
    seq = len(list(pd.glob("part-*.parquet")))
    t0 = time.perf_counter()
    buf: list[dict] = []
    last = time.perf_counter()
    n_new = n_err = 0
    elapsed = []

    def row_of(k, rid, opts, res):
        r = {"run": k, "run_id": rid, **{n: opts.get(n) for n in schema.names if n in opts}}
        r.update({n: res.get(n) for n in OUTPUTS})
        return r

    def flush():
        nonlocal seq, buf, last
        if buf:
            _write_part(pd, seq, buf, schema)
            seq += 1
            buf = []
        last = time.perf_counter()

    def take(k, rid, opts, res):
        nonlocal n_new, n_err
        buf.append(row_of(k, rid, opts, res))
        elapsed.append(res.get("elapsed_s", math.nan))
        n_new += 1
        n_err += res.get("status") != "ok"
        if len(buf) >= FLUSH_ROWS or time.perf_counter() - last >= FLUSH_SECONDS:
            flush()

    bar = tqdm(total=len(todo), desc=f"sweep {spec.job}", unit="run", disable=not progress or not todo,
               dynamic_ncols=True)
    client = cluster = None
    try:
        if scheduler == "serial" or not todo:
            for k, rid, opts in todo:
                take(k, rid, opts, run_one(spec.job, spec.task, opts, spec.folder, sims))
                bar.update()
        else:
            from dask.distributed import as_completed

            client, cluster = _client(scheduler, workers)
            futs = {client.submit(run_chunk, spec.job, spec.task, [o for _, _, o in chunk], spec.folder, sims,
                                  key=f"slosh-runs-{chunk[0][1]}-{len(chunk)}", pure=False): chunk
                    for chunk in chunks(todo, spec, workers)}
            for f in as_completed(list(futs)):
                chunk = futs[f]
                try:
                    results = f.result()
                except Exception as e:  # noqa: BLE001 - a worker that died: the runs' rows say so
                    results = [{"status": "error", "error": f"{type(e).__name__}: {e}"[:2000]}] * len(chunk)
                for (k, rid, opts), res in zip(chunk, results):
                    take(k, rid, opts, res)
                    bar.update()
    finally:
        bar.close()
        flush()
        if not any(pd.glob("part-*.parquet")):  # nothing to resume: no journal left behind
            shutil.rmtree(pd, ignore_errors=True)
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - t0
    result = SweepResult(out=str(out), job=spec.job, runs=spec.n_runs, new_rows=n_new, errors_new=n_err,
                         resumed_rows=len(done), wall_s=wall, runs_per_s=n_new / wall if wall > 0 else math.nan,
                         scheduler=scheduler, workers=workers if scheduler == "local" else None,
                         median_run_s=_median(elapsed))
    _merge(out, read_rows(out, spec), schema, spec, result)
    return result


def _median(xs) -> float:
    v = [x for x in xs if isinstance(x, float) and math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def _merge(out: Path, rows: list[dict], schema, spec: SweepSpec, result: SweepResult) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from slosh_toolkit.files.logs import write_json
    from slosh_toolkit.files.outputs import atomic_output

    with atomic_output(out) as tmp:
        pq.write_table(pa.Table.from_pylist(rows, schema=schema), tmp)
    shutil.rmtree(parts_dir(out), ignore_errors=True)
    result["rows"] = len(rows)
    result["errors"] = sum(r["status"] != "ok" for r in rows)
    write_json(out.with_name(out.name + ".meta.json"),
               {"spec": {"job": spec.job, "task": spec.task, "base": spec.base,
                         "axes": {k: list(v) for k, v in spec.axes.items()}, "digest": spec.digest()},
                "throughput": dict(result)})
    result["meta"] = str(out.with_name(out.name + ".meta.json"))
