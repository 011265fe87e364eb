"""The closed loop in C against the Python loop (``slosh simulate --engine c``, docs/c_engine.md):
the wall time of one run per controller on thesis-sim (median of repeats, the ratio in the same
process), and a sweep of many runs over the limit, the fill level, the plant's wn and xi and the
initial sloshing on two local Dask workers and serially, its rows checked identical to each other
and, on a seeded sample, to the Python engine's (the generated C solver in both).

    python -m slosh_toolkit.experiments.engine_benchmark --out out/engine [--quick]
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["EngineBenchConfig", "run", "section", "plot", "HEADING", "EXPERIMENT", "main"]

HEADING = "The closed loop in C: runs at the speed of the C step"
KEYS = ("run", "status", "peak_alpha_deg", "motion_time", "stopped", "within_limit", "final_error")


@dataclass(frozen=True)
class EngineBenchConfig:
    """Attributes: ``repeats`` of the single runs; the sweep's axes ``limits_deg`` [deg], ``fills``
    [m], ``wn_scales``, ``xi_scales`` [-], ``initial_deg`` [deg] (their product is the sweep);
    ``workers`` of the local Dask run; ``python_sample``: rows also run on the Python engine
    (seeded); ``seed``."""

    repeats: int = 5
    limits_deg: tuple = (20.0, 17.0, 15.0, 13.0, 12.0, 10.0, 9.0, 8.0, 7.0, 5.0)
    fills: tuple = (0.03, 0.035, 0.04, 0.045, 0.05, 0.055, 0.06, 0.065, 0.07, 0.075)
    wn_scales: tuple = (0.8, 0.9, 1.0, 1.1, 1.2)
    xi_scales: tuple = (0.5, 1.0, 2.0, 4.0)
    initial_deg: tuple = (0.0, 2.0, 4.0, 6.0, 8.0)
    workers: int = 2
    python_sample: int = 100
    seed: int = 0


#: An emergency stop and a new goal while moving (thesis-sim's target is (0.6, -0.3, 0.45) m).
EVENTS = "[[events]]\nat = 0.5\nstop = true\n[[events]]\nat = 1.5\ntarget = [0.55, -0.2, 0.5]\n"


def _cases(out: Path) -> list[tuple[str, object]]:
    """The single runs: each controller; the shaped one with the camera, and with on-line events."""
    from slosh_toolkit.control.simulator import SimConfig

    ev = out / "engine_events.toml"
    ev.write_text(EVENTS)
    base = {"alpha_lim": math.radians(10.0), "solver": "c"}
    return [*((c, SimConfig(controller=c, **base)) for c in ("reactive", "shaped", "mpc")),
            ("shaped, camera", SimConfig(controller="shaped", feedback="camera", **base)),
            ("shaped, events", SimConfig(controller="shaped", events=str(ev), **base))]


def _single(cfg: EngineBenchConfig, out: Path, progress) -> list[dict]:
    from slosh_toolkit.codegen.c_engine import simulate_c, simulate_python_c

    rows = []
    for ctrl, sc in _cases(out):
        simulate_c(sc), simulate_python_c(sc)  # built, loaded and warm
        tc, tp = [], []
        for _ in range(cfg.repeats):
            t = time.perf_counter()
            rc = simulate_c(sc)
            tc.append(time.perf_counter() - t)
            t = time.perf_counter()
            rp = simulate_python_c(sc)
            tp.append(time.perf_counter() - t)
        row = {"controller": ctrl, "cycles": int(rc.t.size), "c_ms": 1e3 * float(np.median(tc)),
               "python_ms": 1e3 * float(np.median(tp)), "ratio": float(np.median(tp) / np.median(tc)),
               "simulated_s": float(rc.t[-1]), "same": bool(np.array_equal(rc.q, rp.q) and np.array_equal(rc.alpha, rp.alpha))}
        row["real_time_factor"] = row["simulated_s"] / (row["c_ms"] * 1e-3)
        rows.append(row)
        progress(f"[engine] thesis-sim 10 deg {ctrl}: C {row['c_ms']:.1f} ms, Python {row['python_ms']:.0f} ms "
                 f"({row['ratio']:.0f} x; {row['real_time_factor']:.0f} x real time)")
    return rows


def _spec(cfg: EngineBenchConfig, engine: dict):
    from slosh_toolkit.sweeps.spec import parse_spec

    return parse_spec({"job": "simulate", "task": "thesis-sim", "base": {**engine, "t_max": 8.0},
                       "axes": {"alpha_lim_deg": list(cfg.limits_deg), "fill": list(cfg.fills),
                                "wn_scale": list(cfg.wn_scales), "xi_scale": list(cfg.xi_scales),
                                "initial_alpha_deg": list(cfg.initial_deg)}})


def _sweep(cfg: EngineBenchConfig, out: Path, progress) -> dict:
    import pyarrow.parquet as pq

    from slosh_toolkit.codegen.c_engine import SWEEP_SIMULATORS
    from slosh_toolkit.sweeps.engine import run_sweep
    from slosh_toolkit.sweeps.jobs import run_one

    spec = _spec(cfg, {"engine": "c"})
    res = {}
    rows = {}
    for name, sched in (("local", "local"), ("serial", "serial")):
        path = out / f"engine_sweep_{name}.parquet"
        for p in (path, Path(f"{path}.meta.json")):
            p.unlink(missing_ok=True)
        r = run_sweep(spec, path, scheduler=sched, workers=cfg.workers, progress=False, sims=SWEEP_SIMULATORS)
        res[name] = {"wall_s": r["wall_s"], "runs_per_s": r["runs_per_s"], "errors": r["errors"]}
        rows[name] = [{k: row[k] for k in KEYS} for row in pq.read_table(path).to_pylist()]
        progress(f"[engine] sweep of {spec.n_runs} runs, {name}"
                 f"{f' ({cfg.workers} workers)' if sched == 'local' else ''}: {r['wall_s']:.1f} s, "
                 f"{r['runs_per_s']:.0f} runs/s")
    same = json.dumps(rows["local"], sort_keys=True) == json.dumps(rows["serial"], sort_keys=True)
    rng = np.random.default_rng(cfg.seed)
    pts = list(spec.points())
    pick = sorted(rng.choice(len(pts), size=min(cfg.python_sample, len(pts)), replace=False).tolist())
    t = time.perf_counter()
    py_same = True
    for k in pick:
        _, _, opts = pts[k]
        r = run_one("simulate", spec.task, {**opts, "engine": "python", "solver": "c"}, spec.folder, SWEEP_SIMULATORS)
        mine = rows["serial"][k]
        py_same &= all(json.dumps(r[key]) == json.dumps(mine[key]) for key in KEYS if key != "run")
    py_s = time.perf_counter() - t
    progress(f"[engine] {len(pick)} of the rows on the Python engine: {'identical' if py_same else 'DIFFERENT'} "
             f"({py_s:.0f} s, {py_s / max(len(pick), 1):.2f} s a run)")
    return {"runs": spec.n_runs, **{f"{k}_{m}": v[m] for k, v in res.items() for m in v},
            "rows_identical": bool(same), "python_sample": len(pick), "python_identical": bool(py_same),
            "python_s_per_run": py_s / max(len(pick), 1),
            "within_limit": int(sum(bool(r["within_limit"]) for r in rows["serial"])),
            "_peak": [r["peak_alpha_deg"] for r in rows["serial"]], "_pts": [p[2] for p in pts]}


def run(cfg: EngineBenchConfig, out: Path, progress=print) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return {"config": asdict(cfg), "single": _single(cfg, out, progress), "sweep": _sweep(cfg, out, progress)}


def plot(res: dict, path) -> Path:
    """Wall time per run, C and Python (left); the sweep's true peak against the limit (right)."""
    from slosh_toolkit.files.plotting import plt, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    s = res["single"]
    y = np.arange(len(s))
    axes[0].barh(y - 0.2, [r["c_ms"] for r in s], 0.4, label="C engine")
    axes[0].barh(y + 0.2, [r["python_ms"] for r in s], 0.4, label="Python engine")
    axes[0].set_yticks(y, [f"{r['controller']} ({r['ratio']:.0f} x)" for r in s])
    axes[0].set_xscale("log")
    axes[0].set_xlabel("wall time of one thesis-sim run at 10 deg [ms]")
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3, which="both", axis="x")
    sw = res["sweep"]
    lim = np.array([p["alpha_lim_deg"] for p in sw["_pts"]])
    peak = np.array(sw["_peak"], float)
    wn = np.array([p["wn_scale"] for p in sw["_pts"]])
    sc = axes[1].scatter(lim + 0.15 * (wn - 1.0) / 0.2, peak, c=wn, s=3, cmap="coolwarm")
    axes[1].plot([lim.min(), lim.max()], [lim.min(), lim.max()], "k--", lw=1, label="the limit")
    axes[1].set_xlabel("alpha_lim [deg]")
    axes[1].set_ylabel("true peak [deg]")
    axes[1].set_title(f"{sw['runs']} runs (fill, wn, xi, initial sloshing)", fontsize=9)
    fig.colorbar(sc, ax=axes[1], label="plant wn / model wn")
    axes[1].legend(fontsize=8)
    axes[1].grid(alpha=0.3)
    out = Path(path)
    save_figure(fig, out)
    return out


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section(HEADING)
    s.text("`slosh simulate --engine c` runs the whole closed loop in C (`codegen/runtime/slosh_loop.c`): the plant "
           "(the joints' exact integration, the pendulum's RK4 along the joint motion), the reference (`slosh_ref`, "
           "`slosh_mpc`), the generated step and the records, over preallocated memory, one C call a motion. With "
           "the generated C solver in both, its runs equal the Python engine's bit for bit on every case tested, "
           "camera feedback and on-line events included (tests/test_c_engine.py asserts 1e-9 rad). Wall times in this process, medians of "
           f"{res['config']['repeats']} runs:")
    s.table(["controller (feedback, events)", "cycles", "C engine [ms]", "Python engine [ms]", "ratio", "times real time (C)",
             "same run"],
            [[r["controller"], str(r["cycles"]), f"{r['c_ms']:.1f}", f"{r['python_ms']:.0f}", f"{r['ratio']:.0f}",
              f"{r['real_time_factor']:.0f}", "yes" if r["same"] else "no"] for r in res["single"]],
            "One thesis-sim run at 10 deg (3.4-4.5 s simulated); the camera's defaults; the events: a stop at "
            "0.5 s, a new goal at 1.5 s")
    sw = res["sweep"]
    s.text(f"A sweep of {sw['runs']} runs of thesis-sim (limit, fill level, the plant's wn and xi, initial sloshing; "
           f"`engine = \"c\"`): {sw['local_wall_s']:.1f} s on {res['config']['workers']} local Dask workers "
           f"({sw['local_runs_per_s']:.0f} runs/s; each worker takes chunks of runs), {sw['serial_wall_s']:.1f} s "
           f"serially. Rows identical serially and on the workers: {'yes' if sw['rows_identical'] else 'no'}; "
           f"{sw['python_sample']} seeded rows on the Python engine identical: "
           f"{'yes' if sw['python_identical'] else 'no'} ({sw['python_s_per_run']:.2f} s a run there). "
           f"{sw['within_limit']} of the runs held the limit within 0.05 deg.")
    s.figure(figure, "Wall time per run (left); the sweep's true peaks against the limit, coloured by the plant's "
                     "wn error (right)")
    return s


EXPERIMENT = Experiment(
    name="engine_benchmark", title="the closed loop in C against the Python loop", heading=HEADING,
    config=EngineBenchConfig(),
    quick=EngineBenchConfig(repeats=3, limits_deg=(15.0, 7.0), fills=(0.04, 0.06), wn_scales=(0.9, 1.1),
                            xi_scales=(1.0, 2.0), initial_deg=(0.0, 4.0, 8.0), python_sample=8),
    run=lambda cfg, out, context: run(cfg, out, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "engine_benchmark.png").name],
    section=lambda res, figures: section(res, figures[0]),
    summary=lambda res: {"single": res["single"], **{k: v for k, v in res["sweep"].items() if not k.startswith("_")}},
    extras=("sweep",))


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out_required=True, show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
