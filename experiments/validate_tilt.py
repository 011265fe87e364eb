"""The tilting container's liquid model on the ten real tilted recordings (University of Bologna:
lemniscates, RD and TRD paths with the container tilted up to 20 and 30 deg), leave-one-out.

For each case the clock offset between video and trajectory is estimated once, with the tilted
planar pendulum with its pivot at the path's point, and held for every model and choice, so no
choice picks its own alignment (as ``validate_models`` does for the upright recordings). The
models (:mod:`slosh_toolkit.liquid.tilt`, the wall height along the container's axis): the
planar ``pendulum``, ``modal`` and ``nonlinear`` walls of :mod:`slosh_toolkit.liquid.models`, each
with the pendulum's pivot ``h`` up the axis chosen by leave-one-out: each case is predicted with
the grid point that fits the other nine best (the mean squared log peak ratio, four times for an
under-predicted peak, plus ``1 - correlation``). The baseline is today's upright model, which ignores the tilt.

The recordings' frames: the quaternions are the tool's rotation from its orientation at the
start, in that frame. The lemniscate and RD paths start with the tool as the world's axes; the
TRD paths start with it turned 180 deg about the vertical (the source's trajectory generator), so
their tilt axis is mirrored in the world (:data:`START_TURNED`). The table also gives the best
model with every quaternion read as a world orientation, for comparison.

Targets (issue 33, docs/validation.md): median correlation >= 0.85, mean |peak error| <= 15 %,
no case under-predicted by more than 10 %.

Usage: ``python -m slosh_toolkit.experiments.validate_tilt DIR [--out DIR]`` (DIR: the tilted
recordings; the demo takes ``real-bologna-tilt`` beside the upright folder, or
``$SLOSH_REAL_TILT_DATA``). The data are read, never copied.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main
from slosh_toolkit.experiments.validate_models import compare_prediction
from slosh_toolkit.experiments.validate_real import estimate_offset
from slosh_toolkit.files.logs import read_container_path
from slosh_toolkit.identification.recordings import find_cases, load_heights
from slosh_toolkit.liquid.models import MODELS, LiquidModel
from slosh_toolkit.liquid.paths import container_tilt, read_container_orientation
from slosh_toolkit.liquid.pendulum import SloshParams
from slosh_toolkit.liquid.prediction import predict

__all__ = ["TiltConfig", "TARGETS", "START_TURNED", "tilt_data_dir", "world_orientation", "run", "plot", "section",
           "EXPERIMENT", "main"]

#: The targets on the leave-one-out results (issue 33).
TARGETS = {"median_correlation": 0.85, "mean_abs_peak_error": 0.15, "max_under_prediction": 0.10}
#: The cases whose tool starts turned 180 deg about the vertical (name prefixes).
START_TURNED = ("Tilt_TRD",)


@dataclass(frozen=True)
class TiltConfig:
    """Attributes: the tank's ``wn`` [rad/s], ``xi`` [-], ``radius`` [m] and ``fill`` [m] (49 and
    80 mm, as the upright recordings'); ``settle`` [s] of free sloshing compared; the grid of the
    pivot's height ``pivot_grid`` [m] up the container's axis from the path's point."""

    wn: float = 19.05
    xi: float = 0.0067
    radius: float = 0.049
    fill: float = 0.08
    settle: float = 4.0
    pivot_grid: tuple[float, ...] = (0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12)


def tilt_data_dir(real_data) -> Path | None:
    """The tilted recordings' folder: ``$SLOSH_REAL_TILT_DATA``, else ``real_data`` itself when it holds
    them, else ``real-bologna-tilt`` beside the upright recordings' folder ``real_data``; None when
    none exists."""
    env = os.environ.get("SLOSH_REAL_TILT_DATA")
    if env and Path(env).is_dir():
        return Path(env)
    if real_data is None:
        return None
    if any(Path(real_data).glob("Tilt_*_trajectory.csv")):  # the tilted folder itself (the command line's DIR)
        return Path(real_data)
    d = Path(real_data).resolve().parent / "real-bologna-tilt"
    return d if d.is_dir() else None


def world_orientation(case: str, quat: np.ndarray) -> np.ndarray:
    """The container's orientation in the world frame (N, 4) of a recording's quaternions: for a
    case of :data:`START_TURNED` the rotation conjugated by the start's turn of 180 deg about the
    vertical (its axis' x and y mirrored)."""
    q = np.array(quat, float)
    if case.startswith(START_TURNED):
        q[:, :2] *= -1.0
    return q


def _case_data(data_dir: Path, case: str) -> dict:
    t, pos = read_container_path(data_dir / f"{case}_trajectory.csv")
    quat = read_container_orientation(data_dir / f"{case}_trajectory.csv", t.size)
    tv, hv = load_heights(data_dir / f"{case}_heights.mat")
    moving = np.flatnonzero(np.any(np.abs(np.diff(pos, axis=0)) > 1e-9, axis=1)
                            | np.any(np.abs(np.diff(quat, axis=0)) > 1e-9, axis=1))
    t_start = float(t[moving[0]]) if moving.size else float(t[0])
    return {"t": t, "pos": pos, "quat": quat, "tv": tv, "hv": hv, "t_start": t_start,
            "max_tilt_deg": math.degrees(float(np.max(container_tilt(quat))))}


#: The leave-one-out loss weighs an under-predicted peak this many times an over-predicted one: a spill
#: check that under-predicts calls a spilling motion safe (the targets are asymmetric too).
UNDER_WEIGHT = 4.0


def _loss(rows: list[dict]) -> float:
    return float(np.mean([math.log1p(r["peak_error"]) ** 2 * (UNDER_WEIGHT if r["peak_error"] < 0.0 else 1.0)
                          + (1.0 - r["correlation"]) for r in rows]))


def _summary(rows: list[dict]) -> dict:
    pe = np.array([r["peak_error"] for r in rows])
    s = {"median_correlation": float(np.median([r["correlation"] for r in rows])),
         "mean_abs_peak_error": float(np.mean(np.abs(pe))), "max_abs_peak_error": float(np.max(np.abs(pe))),
         "max_under_prediction": float(max(0.0, -pe.min())), "median_peak_error": float(np.median(pe))}
    s["targets_met"] = bool(s["median_correlation"] >= TARGETS["median_correlation"]
                            and s["mean_abs_peak_error"] <= TARGETS["mean_abs_peak_error"]
                            and s["max_under_prediction"] <= TARGETS["max_under_prediction"])
    return s


MODEL_NAMES = ("pendulum", "modal", "nonlinear")


def run(data_dir: str | Path, cfg: TiltConfig = TiltConfig(), progress=print) -> dict:
    """Every model on every case, the pivot by leave-one-out (module docstring)."""
    data_dir = Path(data_dir)
    cases = find_cases(data_dir)
    params = SloshParams(cfg.wn, cfg.xi, source="validate_tilt")
    data = {c: _case_data(data_dir, c) for c in cases}

    def pred(c, model, h, frames="world"):
        d = data[c]
        q = world_orientation(c, d["quat"]) if frames == "world" else d["quat"]
        return predict(d["t"], d["pos"], params, radius=cfg.radius, settle=cfg.settle, model=model, fill=cfg.fill,
                       quat=q, pivot_height=h)

    offsets, res = {}, {}
    base = MODELS["pendulum"]
    for c in cases:
        p = pred(c, base, 0.0)
        keep = p.t >= data[c]["t_start"] - 0.2
        offsets[c], _ = estimate_offset(p.t[keep], p.wall_height[keep], data[c]["tv"], data[c]["hv"])
    d0 = {c: data[c] for c in cases}
    res["upright model (tilt ignored)"] = {
        c: compare_prediction(d0[c], predict(d0[c]["t"], d0[c]["pos"], params, radius=cfg.radius, settle=cfg.settle),
                    offsets[c]) for c in cases}
    fits, chosen = {}, {}
    for name in MODEL_NAMES:
        m = MODELS[name]
        fits[name] = {h: {c: compare_prediction(data[c], pred(c, m, h), offsets[c]) for c in cases}
                      for h in cfg.pivot_grid}
        progress(f"[tilt] {name}: " + "; ".join(
            f"h {h:.2f} m: {100 * np.mean([abs(r['peak_error']) for r in fits[name][h].values()]):.0f} %"
            for h in cfg.pivot_grid))
        loo, ch = {}, {}
        for c in cases:
            others = [o for o in cases if o != c]
            best = min(cfg.pivot_grid, key=lambda h: _loss([fits[name][h][o] for o in others]))
            ch[c], loo[c] = best, fits[name][best][c]
        res[f"{name} (leave-one-out)"], chosen[name] = loo, ch
    summaries = {n: _summary(list(r.values())) for n, r in res.items()}
    best_name = min((n for n in res if n.endswith("(leave-one-out)")), key=lambda n: _loss(list(res[n].values())))
    best_model = best_name.split(" ")[0]
    h_all = {n: min(cfg.pivot_grid, key=lambda h: _loss(list(fits[n][h].values()))) for n in MODEL_NAMES}
    raw = {c: compare_prediction(data[c], pred(c, MODELS[best_model], h_all[best_model], frames="recorded"), offsets[c])
           for c in cases}
    res[f"{best_model}, quaternions read as world"] = raw
    summaries[f"{best_model}, quaternions read as world"] = _summary(list(raw.values()))
    for c in cases:
        progress(f"[tilt] {c}: offset {offsets[c]:.3f} s, upright "
                 f"{100 * res['upright model (tilt ignored)'][c]['peak_error']:+.0f} %, {best_name} "
                 f"{100 * res[best_name][c]['peak_error']:+.0f} % (h {chosen[best_model][c]:.2f} m)")
    return {"config": asdict(cfg), "cases": cases, "offsets": offsets,
            "max_tilt_deg": {c: data[c]["max_tilt_deg"] for c in cases},
            "results": {n: {c: {k: v for k, v in r.items() if not isinstance(v, np.ndarray)} for c, r in rr.items()}
                        for n, rr in res.items()},
            "curves": res, "summaries": summaries, "loo_pivot": chosen, "pivot_all_cases": h_all,
            "best": best_name, "targets": TARGETS}


def plot(res: dict, path: Path) -> Path:
    from slosh_toolkit.files.plotting import plt, save_figure

    cases = res["cases"]
    fig, axes = plt.subplots((len(cases) + 1) // 2, 2, figsize=(13, 1.25 * len(cases) + 1), squeeze=False,
                             layout="constrained")
    best = res["best"]
    for ax, c in zip(axes.ravel(), cases):
        up, r = res["curves"]["upright model (tilt ignored)"][c], res["curves"][best][c]
        ax.plot(r["t"], r["measured"] * 1e3, color="k", lw=1.0, label="filmed")
        ax.plot(up["t"], up["predicted"] * 1e3, color="C7", lw=0.9, ls="--",
                label=f"upright model {100 * up['peak_error']:+.0f} %")
        ax.plot(r["t"], r["predicted"] * 1e3, color="C3", lw=1.0, label=f"tilted {100 * r['peak_error']:+.0f} %")
        ax.set_title(f"{c} (tilt up to {res['max_tilt_deg'][c]:.0f} deg)", fontsize=8)
        ax.set_ylabel("wall [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="upper right")
    for ax in axes.ravel()[len(cases):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("trajectory time [s]")
    save_figure(fig, path)
    return Path(path)


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section("The tilting container on real tilted recordings, leave-one-out")
    best = res["best"]
    s.text("Ten Bologna cases with the container tilted up to 20 and 30 deg (lemniscates, RD and TRD paths; "
           "`python -m slosh_toolkit.experiments.validate_tilt DIR`). The tilting container's model "
           "(`slosh_toolkit.liquid.tilt`): the pendulum driven by its pivot's acceleration, a point on the "
           "container's axis, and the wall height along that axis. The clock offset is estimated once per case and "
           "held for every model; the pivot's height is chosen by leave-one-out (each case predicted with the "
           "height that fits the other nine best; an under-predicted peak weighs four times an over-predicted one). "
           "The TRD paths start with the tool turned 180 deg about the "
           "vertical, so their quaternions' tilt axis is mirrored in the world.")
    rows = []
    for c in res["cases"]:
        row = [c, f"{res['max_tilt_deg'][c]:.0f}", f"{res['offsets'][c]:.2f}"]
        for name in res["results"]:
            r = res["results"][name][c]
            row.append(f"{r['correlation']:.3f} / {100 * r['peak_error']:+.0f} %")
        row.append(f"{res['loo_pivot'][best.split(' ')[0]][c]:.2f}")
        rows.append(row)
    s.table(["case", "tilt [deg]", "offset [s]", *[f"{n}: corr / peak" for n in res["results"]],
             f"pivot h [m] ({best.split(' ')[0]})"], rows)
    t = res["targets"]
    s.table(["model", "median correlation", "mean |peak error|", "largest under-prediction", "targets"],
            [[n, f"{v['median_correlation']:.3f}", f"{100 * v['mean_abs_peak_error']:.0f} %",
              f"{100 * v['max_under_prediction']:.0f} %", "met" if v["targets_met"] else "missed"]
             for n, v in res["summaries"].items()],
            f"Targets (issue 33): median correlation >= {t['median_correlation']:g}, mean |peak error| <= "
            f"{100 * t['mean_abs_peak_error']:g} %, none under-predicted by more than "
            f"{100 * t['max_under_prediction']:g} %. Best by the leave-one-out loss: {best}; the pivot fitted on all "
            f"cases: " + ", ".join(f"{n} {h:.2f} m" for n, h in res["pivot_all_cases"].items()) + ".")
    s.figure(figure, "Filmed wall height, today's upright model and the tilted one (leave-one-out)")
    return s


def _adapt(cfg: TiltConfig, context: dict) -> TiltConfig | None:
    """The demo runs the step where the tilted recordings are found (else it is skipped, said)."""
    if tilt_data_dir(context.get("real_data")) is None:
        context["log"]("the tilted recordings are not beside the upright ones (real-bologna-tilt) and "
                       "SLOSH_REAL_TILT_DATA is not set: the tilt validation is skipped")
        return None
    return cfg


def _run(cfg: TiltConfig, out: Path, context: dict) -> dict:
    d = tilt_data_dir(context.get("real_data"))
    if d is None:
        from slosh_toolkit.errors import InputError

        raise InputError("the tilted recordings are not beside the upright ones (real-bologna-tilt) and "
                         "SLOSH_REAL_TILT_DATA is not set")
    return run(d, cfg, progress=context["log"])


EXPERIMENT = Experiment(
    name="validate_tilt", title="the tilting container's model on the real tilted recordings, leave-one-out",
    config=TiltConfig(), run=_run, adapt=_adapt,
    figures=lambda res, out: [plot(res, Path(out) / "validate_tilt.png").name],
    section=lambda res, figures: section(res, figures[0]), needs_real_data=True,
    json=lambda res, cfg: {k: v for k, v in res.items() if k != "curves"},
    summary=lambda res: {k: v for k, v in res.items() if k not in ("curves", "config")})


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out="out/validate_tilt", real_data="required",
                           show=lambda res: json.dumps({"summaries": res["summaries"], "best": res["best"],
                                                        "loo_pivot": res["loo_pivot"]}, indent=1))


if __name__ == "__main__":
    sys.exit(main())
