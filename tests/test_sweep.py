"""``slosh sweep`` (docs/sweep.md): the spec, the engine (serial, local Dask, a real scheduler on
loopback), resume, failure isolation, the summary."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from clihelp import assert_bad_input, slosh
from slosh_toolkit.errors import InputError
from slosh_toolkit.liquid.paths import straight_line_path
from slosh_toolkit.sweeps.spec import load_spec, parse_spec


def _paths(folder: Path) -> list[str]:
    names = []
    for k, (x, v) in enumerate(((0.3, 0.6), (0.5, 0.9))):
        t, pos = straight_line_path([0, 0, 0], [x, 0.1, 0], v, 1.0)
        np.savetxt(folder / f"p{k}.csv", np.column_stack([t, pos]), delimiter=",")
        names.append(f"p{k}.csv")
    (folder / "bad.csv").write_text("t,x,y,z\n0,0,0,0\n1,nan,0,0\n")
    return names


SPEC = """job = "predict"
paths = [{paths}]
[base]
xi = 0.01
radius = 0.04
freeboard = 0.004
settle = 1.0
[axes]
wn = [18.0, 24.0]
model = ["pendulum", "modal"]
fill = [0.05]
"""


def _spec(folder: Path, with_bad: bool = False) -> Path:
    names = _paths(folder) + (["bad.csv"] if with_bad else [])
    p = folder / "spec.toml"
    p.write_text(SPEC.format(paths=", ".join(f'"{n}"' for n in names)))
    return p


def _rows(path) -> list[dict]:
    return pq.read_table(path).to_pylist()


def _same(a: list[dict], b: list[dict]) -> bool:
    """Equal rows, NaN equal to NaN (exact floats otherwise)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_the_spec_expands_in_order_and_names_every_bad_value(tmp_path):
    spec = load_spec(_spec(tmp_path))
    assert spec.n_runs == 8
    pts = list(spec.points())
    assert [k for k, _, _ in pts] == list(range(8))
    assert pts[0][2] == {"xi": 0.01, "radius": 0.04, "freeboard": 0.004, "settle": 1.0, "path": "p0.csv",
                         "wn": 18.0, "model": "pendulum", "fill": 0.05}
    assert pts[1][2]["model"] == "modal" and pts[2][2]["wn"] == 24.0  # the last axis varies fastest
    assert len({rid for _, rid, _ in pts}) == 8 and load_spec(tmp_path / "spec.toml").digest() == spec.digest()
    good = {"job": "simulate", "task": "thesis-sim", "axes": {"alpha_lim_deg": [10, 5]}}
    assert parse_spec(good).n_runs == 2
    for bad, match in (({**good, "job": "cfd"}, "job"), ({**good, "axes": {"alpha_lim_deg": [100]}}, "alpha_lim_deg"),
                       ({**good, "axes": {"speed": [1]}}, "no option 'speed'"),
                       ({**good, "axes": {"wn_scale": [1.0, 1.0]}}, "twice"),
                       ({**good, "axes": {"controller": ["fuzzy"]}}, "controller"),
                       ({"job": "simulate"}, "task"), ({"job": "predict", "base": {"wn": 20.0}}, "paths"),
                       ({**good, "colour": 1}, "unknown key"), ({**good, "axes": {"fill": []}}, "non-empty")):
        with pytest.raises(InputError, match=match):
            parse_spec(bad)


def test_rows_do_not_depend_on_the_engine_and_a_failed_run_is_its_row(tmp_path):
    """Serial, one and two local Dask workers give identical rows; a bad path fails its runs only."""
    from slosh_toolkit.sweeps.engine import run_sweep

    spec = load_spec(_spec(tmp_path, with_bad=True))
    out = {}
    for name, sched, w in (("serial", "serial", 1), ("one", "local", 1), ("two", "local", 2)):
        res = run_sweep(spec, tmp_path / f"{name}.parquet", scheduler=sched, workers=w, progress=False)
        assert res["rows"] == 12 and res["errors"] == 4
        out[name] = _rows(tmp_path / f"{name}.parquet")
        assert not (tmp_path / f"{name}.parquet.parts").exists()
    assert _same(out["serial"], out["one"]) and _same(out["serial"], out["two"])
    rows = out["serial"]
    assert [r["run"] for r in rows] == list(range(12))
    bad = [r for r in rows if r["path"] == "bad.csv"]
    assert all(r["status"] == "error" and "DataError" in r["error"] and "NaN" in r["error"] for r in bad)
    ok = [r for r in rows if r["status"] == "ok"]
    assert all(np.isfinite(r["peak_wall_height"]) and r["spills"] == (r["peak_wall_height"] > 0.004) for r in ok)
    modal = {(r["path"], r["wn"]): r["peak_wall_height"] for r in ok if r["model"] == "modal"}
    plain = {(r["path"], r["wn"]): r["peak_wall_height"] for r in ok if r["model"] == "pendulum"}
    assert len(modal) == 4 and all(modal[k] != plain[k] for k in modal)  # the model axis is applied


def test_an_interrupted_sweep_resumes_without_redoing_finished_rows(tmp_path, monkeypatch):
    from slosh_toolkit.sweeps import engine as sweep_engine
    from slosh_toolkit.sweeps.jobs import run_one

    spec = load_spec(_spec(tmp_path))
    calls = []

    def flaky(*a):
        if len(calls) == 5:
            raise KeyboardInterrupt
        calls.append(a)
        return run_one(*a)

    monkeypatch.setattr(sweep_engine, "run_one", flaky)
    monkeypatch.setattr(sweep_engine, "FLUSH_ROWS", 2)
    out = tmp_path / "r.parquet"
    with pytest.raises(KeyboardInterrupt):
        sweep_engine.run_sweep(spec, out, scheduler="serial", progress=False)
    assert not out.exists() and len(list((tmp_path / "r.parquet.parts").glob("part-*.parquet"))) >= 2
    with pytest.raises(InputError, match="--resume"):
        sweep_engine.run_sweep(spec, out, scheduler="serial", progress=False)
    calls.clear()
    monkeypatch.setattr(sweep_engine, "run_one", lambda *a: calls.append(a) or run_one(*a))
    res = sweep_engine.run_sweep(spec, out, scheduler="serial", resume=True, progress=False)
    assert res["resumed_rows"] == 5 and res["new_rows"] == 3 and len(calls) == 3 and res["rows"] == 8
    fresh = tmp_path / "fresh.parquet"
    sweep_engine.run_sweep(spec, fresh, scheduler="serial", progress=False)
    assert _same(_rows(out), _rows(fresh))
    other = parse_spec({"job": "predict", "paths": ["p0.csv"], "base": {"wn": 20.0}}, tmp_path)
    with pytest.raises(InputError, match="another spec"):
        sweep_engine.run_sweep(other, out, scheduler="serial", resume=True, progress=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_sweep_on_a_real_scheduler_with_two_workers(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on loopback, as on a cluster."""
    from dask.distributed import Client

    from slosh_toolkit.sweeps.engine import run_sweep

    dask = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          env=env, cwd=tmp_path))
        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(addr, timeout="5s") as c:
                    if len(c.scheduler_info()["workers"]) == 2:
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline, "the scheduler and its two workers did not come up"
            time.sleep(0.5)
        spec = load_spec(_spec(tmp_path))
        res = run_sweep(spec, tmp_path / "c.parquet", scheduler=addr, progress=False)
        assert res["rows"] == 8 and res["errors"] == 0 and res["scheduler"] == addr
        run_sweep(spec, tmp_path / "s.parquet", scheduler="serial", progress=False)
        assert _same(_rows(tmp_path / "c.parquet"), _rows(tmp_path / "s.parquet"))
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_cli_sweep_summary_plot_and_bad_input(capsys, tmp_path):
    spec = _spec(tmp_path)
    r = slosh(capsys, "sweep", spec, "--out", tmp_path / "r.parquet", "--scheduler", "serial", "--json")
    assert r.code == 0, r.err
    assert r.json()["rows"] == 8 and (tmp_path / "r.parquet.meta.json").is_file()
    r = slosh(capsys, "sweep", "--summary", tmp_path / "r.parquet", "--plot", tmp_path / "maps", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["all"]["runs"] == 8 and set(d["axis_names"]) == {"path", "wn", "model"}
    assert d["axes"]["wn"]["18.0"]["runs"] == 4 and 0.0 <= d["all"]["spill_share"] <= 1.0
    assert (tmp_path / "maps" / "sweep_maps.png").stat().st_size > 5_000
    before = (tmp_path / "r.parquet").read_bytes()
    assert_bad_input(slosh(capsys, "sweep", spec, "--out", tmp_path / "r.parquet", "--scheduler", "serial"),
                     "--resume")
    assert (tmp_path / "r.parquet").read_bytes() == before
    assert_bad_input(slosh(capsys, "sweep", spec), "--out")
    assert_bad_input(slosh(capsys, "sweep", spec, "--out", tmp_path / "x.parquet", "--scheduler", "udp://x"),
                     "scheduler")
    assert_bad_input(slosh(capsys, "sweep", "--summary", tmp_path / "none.parquet"), "do not exist")
    (tmp_path / "bad.toml").write_text("job = 'predict'\n[axes\n")
    assert_bad_input(slosh(capsys, "sweep", tmp_path / "bad.toml", "--out", tmp_path / "y.parquet"), "TOML")


def test_a_plan_sweep_replays_each_plan_on_the_plants_liquid(tmp_path):
    """job = plan: the plan holds its limit on the model's liquid; the wn_scale row replays the same
    plan on a liquid 10 % slower, which breaks it (the robust option is the cure, docs/plan.md)."""
    from slosh_toolkit.sweeps.engine import run_sweep

    spec = parse_spec({"job": "plan", "task": "thesis-sim", "axes": {"alpha_lim_deg": [10], "wn_scale": [1.0, 0.9]}},
                      tmp_path)
    res = run_sweep(spec, tmp_path / "p.parquet", scheduler="serial", progress=False)
    nominal, slow = _rows(tmp_path / "p.parquet")
    assert res["errors"] == 0 and nominal["within_limit"] and nominal["peak_alpha_deg"] <= 10.05
    assert slow["motion_time"] == nominal["motion_time"] and slow["peak_alpha_deg"] > 10.5


def test_the_c_engine_sweeps_in_chunks_with_the_python_engines_rows(tmp_path):
    """engine = "c": the workers take chunks of runs; serial and two workers give the rows of the
    Python engine with the generated C solver; without the C simulators the rows say why."""
    from slosh_toolkit.codegen.c_engine import SWEEP_SIMULATORS
    from slosh_toolkit.sweeps.engine import chunks, run_sweep

    axes = {"alpha_lim_deg": [10.0], "wn_scale": [0.9, 1.1], "controller": ["shaped", "mpc"],
            "initial_alpha_deg": [0.0, 3.0]}
    c = parse_spec({"job": "simulate", "task": "thesis-sim", "base": {"engine": "c", "t_max": 4.0}, "axes": axes})
    py = parse_spec({"job": "simulate", "task": "thesis-sim", "base": {"solver": "c", "engine": "python", "t_max": 4.0},
                     "axes": axes})
    assert [len(ch) for ch in chunks(list(c.points()) * 100, c, 2)] == [50] * 16  # 800 runs, 2 workers
    keys = ("run", "status", "peak_alpha_deg", "motion_time", "stopped", "within_limit", "final_error")
    out = {}
    for name, spec, sched in (("c2", c, "local"), ("cs", c, "serial"), ("py", py, "serial")):
        res = run_sweep(spec, tmp_path / f"{name}.parquet", scheduler=sched, workers=2, progress=False,
                        sims=SWEEP_SIMULATORS)
        assert res["rows"] == 8 and res["errors"] == 0
        out[name] = [{k: r[k] for k in keys} for r in _rows(tmp_path / f"{name}.parquet")]
    assert _same(out["c2"], out["cs"]) and _same(out["cs"], out["py"])
    res = run_sweep(c, tmp_path / "none.parquet", scheduler="serial", progress=False)
    rows = _rows(tmp_path / "none.parquet")
    assert res["errors"] == 8 and all("generated C code" in r["error"] for r in rows)
