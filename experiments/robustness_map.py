"""The robustness map of the shipped tasks: the true peak and the motion time over the fill level
and the plant's wn error, per task, limit and controller, thousands of closed loops on the C
engine (``engine = "c"``, docs/c_engine.md).

Each point is a sweep run (:func:`slosh_toolkit.sweeps.jobs.run_one`): the model's liquid at the
fill (tank theory's ratio to the container's own fill, on the identified parameters), the
plant's natural frequency the model's times ``wn_scale``; the controller keeps the model. The
runs go to two processes in chunks (no Dask needed); the figures are heat maps of the peak's
excess over the limit and of the motion time.

    python -m slosh_toolkit.experiments.robustness_map --out out/robustness [--quick]
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["MapConfig", "run", "section", "plot", "HEADING", "EXPERIMENT", "main"]

HEADING = "Robustness map: the shipped tasks over fill level and wn error (C engine)"


@dataclass(frozen=True)
class MapConfig:
    """Attributes: ``tasks`` (shipped task names); ``fill_ratios``: fill levels as fractions of
    each container's own fill [-]; ``wn_scales``: the plant's wn over the model's [-];
    ``limits_deg`` [deg]; ``controllers``; ``processes`` running the chunks."""

    tasks: tuple = ("thesis-sim", "thesis-exp", "ur5_pick_place", "panda_pick_place")
    fill_ratios: tuple = tuple(float(x) for x in np.round(np.linspace(0.6, 1.4, 25), 4))
    wn_scales: tuple = tuple(float(x) for x in np.round(np.linspace(0.8, 1.2, 25), 4))
    limits_deg: tuple = (10.0, 5.0)
    controllers: tuple = ("shaped", "reactive")
    processes: int = 2

    @property
    def n_runs(self) -> int:
        return len(self.tasks) * len(self.fill_ratios) * len(self.wn_scales) * len(self.limits_deg) * len(self.controllers)


def _own_fill(task: str) -> float:
    from slosh_toolkit.robots.scenarios import get_container
    from slosh_toolkit.sweeps.jobs import resolve_task

    scenario, _, t = resolve_task(task, ".")
    if scenario is not None:
        from slosh_toolkit.robots.scenarios import get_scenario

        return float(get_container(get_scenario(scenario).container).fill)
    c = t.container
    return float(get_container(c["name"]).fill if "name" in c else c["fill"])


def _chunk(args) -> list[dict]:
    from slosh_toolkit.codegen.c_engine import SWEEP_SIMULATORS
    from slosh_toolkit.sweeps.jobs import run_chunk

    task, opts = args
    return run_chunk("simulate", task, opts, ".", SWEEP_SIMULATORS)


def run(cfg: MapConfig, out: Path, progress=print) -> dict:
    """Every point (module notes); rows with the options and the outputs."""
    jobs = []
    for task in cfg.tasks:
        f0 = _own_fill(task)
        for deg in cfg.limits_deg:
            for ctrl in cfg.controllers:
                opts = [{"engine": "c", "alpha_lim_deg": deg, "controller": ctrl, "fill": round(f0 * fr, 6),
                         "wn_scale": ws} for fr in cfg.fill_ratios for ws in cfg.wn_scales]
                jobs.append((task, opts))
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=cfg.processes) as pool:
        for (task, opts), res in zip(jobs, pool.map(_chunk, jobs)):
            f0 = _own_fill(task)
            for o, r in zip(opts, res):
                rows.append({"task": task, "fill_ratio": o["fill"] / f0, **o, **{k: r[k] for k in (
                    "status", "error", "peak_alpha_deg", "motion_time", "stopped", "within_limit")}})
            progress(f"[robustness] {task} {opts[0]['alpha_lim_deg']:g} deg {opts[0]['controller']}: {len(opts)} runs, "
                     f"{sum(bool(r['within_limit']) for r in res)} within the limit")
    wall = time.perf_counter() - t0
    bad = [r for r in rows if r["status"] != "ok"]
    return {"config": {**asdict(cfg), "n_runs": cfg.n_runs}, "rows": rows, "wall_s": wall,
            "runs_per_s": len(rows) / wall if wall > 0 else math.nan, "errors": len(bad),
            "error_examples": sorted({r["error"] for r in bad})[:3]}


def _grid(rows, cfg, task, deg, ctrl, key):
    sel = {(round(r["fill_ratio"], 4), r["wn_scale"]): r for r in rows
           if r["task"] == task and r["alpha_lim_deg"] == deg and r["controller"] == ctrl}
    return np.array([[sel.get((round(fr, 4), ws), {}).get(key, math.nan) for ws in cfg["wn_scales"]]
                     for fr in cfg["fill_ratios"]], float)


def plot(res: dict, folder) -> list[Path]:
    """Two figures: the peak's excess over the limit [deg] and the motion time [s], one heat map
    per task (rows) and limit and controller (columns), fill ratio against wn error."""
    from slosh_toolkit.files.plotting import plt, save_figure

    cfg, rows = res["config"], res["rows"]
    combos = [(d, c) for d in cfg["limits_deg"] for c in cfg["controllers"]]
    outs = []
    for key, label, cmap, name in (("excess", "true peak - limit [deg]", "RdBu_r", "robustness_peak.png"),
                                    ("motion_time", "motion time [s] (white: does not stop)", "viridis",
                                     "robustness_time.png")):
        fig, axes = plt.subplots(len(cfg["tasks"]), len(combos), figsize=(3.0 * len(combos), 2.5 * len(cfg["tasks"])),
                                 squeeze=False, layout="constrained")
        for i, task in enumerate(cfg["tasks"]):
            for j, (deg, ctrl) in enumerate(combos):
                ax = axes[i, j]
                if key == "excess":
                    z = _grid(rows, cfg, task, deg, ctrl, "peak_alpha_deg") - deg
                    im = ax.imshow(z, origin="lower", aspect="auto", cmap=cmap, vmin=-3, vmax=3,
                                   extent=[cfg["wn_scales"][0], cfg["wn_scales"][-1], cfg["fill_ratios"][0],
                                           cfg["fill_ratios"][-1]])
                else:
                    z = _grid(rows, cfg, task, deg, ctrl, "motion_time")
                    z[~np.isfinite(z)] = np.nan
                    im = ax.imshow(z, origin="lower", aspect="auto", cmap=cmap,
                                   extent=[cfg["wn_scales"][0], cfg["wn_scales"][-1], cfg["fill_ratios"][0],
                                           cfg["fill_ratios"][-1]])
                fig.colorbar(im, ax=ax, shrink=0.8)
                ax.set_title(f"{task}: {ctrl}, {deg:g} deg", fontsize=8)
                if i == len(cfg["tasks"]) - 1:
                    ax.set_xlabel("plant wn / model wn")
                if j == 0:
                    ax.set_ylabel("fill / own fill")
        fig.suptitle(label, fontsize=10)
        out = Path(folder) / name
        save_figure(fig, out)
        outs.append(out)
    return outs


def section(res: dict, figures: list[str]):
    from slosh_toolkit.experiments.report import Section

    cfg, rows = res["config"], res["rows"]
    s = Section(HEADING)
    s.text(f"{len(rows)} closed loops on the C engine in {res['wall_s']:.0f} s ({res['runs_per_s']:.0f} runs/s on "
           f"{cfg['processes']} processes): every shipped task, at {len(cfg['fill_ratios'])} fill levels "
           f"({cfg['fill_ratios'][0]:g}-{cfg['fill_ratios'][-1]:g} times the container's own) and "
           f"{len(cfg['wn_scales'])} plant wn errors ({cfg['wn_scales'][0]:g}-{cfg['wn_scales'][-1]:g}), for each "
           "limit and controller. The controller's model is the liquid at that fill (tank theory's ratio on the "
           "identified parameters); the plant's wn is off it by the error. Failed runs: "
           f"{res['errors']}.")
    table = []
    for task in cfg["tasks"]:
        for deg in cfg["limits_deg"]:
            for ctrl in cfg["controllers"]:
                sel = [r for r in rows if r["task"] == task and r["alpha_lim_deg"] == deg and r["controller"] == ctrl
                       and r["status"] == "ok"]
                if not sel:
                    continue
                held = sum(bool(r["within_limit"]) for r in sel)
                stopped = [r["motion_time"] for r in sel if math.isfinite(r["motion_time"])]
                worst = max(r["peak_alpha_deg"] for r in sel) - deg
                table.append([task, f"{deg:g}", ctrl, f"{held}/{len(sel)}", f"{worst:+.2f}",
                              f"{len(stopped)}/{len(sel)}",
                              f"{np.median(stopped):.3f}" if stopped else "-"])
    s.table(["task", "alpha_lim [deg]", "controller", "limit held", "worst excess [deg]", "stopped",
             "median motion time [s]"], table, "Over the fill levels and the wn errors of the map")
    s.figure(figures[0], "The true peak's excess over the limit (blue: within, red: above)")
    s.figure(figures[1], "The motion time (white where the robot does not stop)")
    return s


EXPERIMENT = Experiment(
    name="robustness_map", title="the robustness map of the shipped tasks on the C engine", heading=HEADING,
    config=MapConfig(),
    quick=MapConfig(tasks=("thesis-sim",), fill_ratios=(0.7, 0.85, 1.0, 1.15, 1.3),
                    wn_scales=(0.85, 0.95, 1.05, 1.15), limits_deg=(10.0,), controllers=("shaped",)),
    run=lambda cfg, out, context: run(cfg, out, progress=context["log"]),
    figures=lambda res, out: [p.name for p in plot(res, Path(out))],
    section=lambda res, figures: section(res, figures),
    summary=lambda res: {"runs": len(res["rows"]), "wall_s": res["wall_s"], "runs_per_s": res["runs_per_s"],
                         "errors": res["errors"]})


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out_required=True, show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
