"""The liquid models of ``slosh predict --model`` on every real Bologna recording, leave-one-out.

For each case the clock offset between video and trajectory is estimated once, with the thesis's
pendulum (:func:`experiments.validate_real.estimate_offset`), and then held for every model, so no
model gets to pick its own alignment. The models (:mod:`slosh_toolkit.liquid.models`):
``pendulum`` (the thesis's), ``modal`` (the first mode's wall height, the rest quasi-static),
``rotating`` (modal plus the yaw rate's paraboloid) and ``nonlinear`` (modal with amplitude-
dependent damping ``xi2`` and softening ``soft``, fitted). The fitted coefficients are chosen by
leave-one-out: for each case, the grid point that fits the other seven best (the mean squared log
peak ratio plus ``1 - correlation``) predicts it. Reported: the leave-one-out correlation, peak
error and RMS error per case and model, the targets of docs/validation.md (median correlation >= 0.92,
every peak within +-15 %, none under-predicted by more than 5 %), and the hydrostatic bound: the
wall height of the plane the container's acceleration alone would give (``R |a_h| / (g + a_z)``),
which no liquid model falls below on a slow motion.

Usage: ``python -m slosh_toolkit.experiments.validate_models DIR [--out DIR]``. The data are read, never copied.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main
from slosh_toolkit.experiments.validate_real import estimate_offset
from slosh_toolkit.identification.recordings import find_cases, load_heights
from slosh_toolkit.liquid.models import LiquidModel
from slosh_toolkit.files.logs import read_container_path
from slosh_toolkit.liquid.paths import read_container_orientation
from slosh_toolkit.liquid.prediction import predict
from slosh_toolkit.liquid.pendulum import SloshParams

__all__ = ["ModelsConfig", "TARGETS", "compare_prediction", "run", "plot", "section", "EXPERIMENT", "main"]

#: The targets on the leave-one-out results (docs/validation.md).
TARGETS = {"median_correlation": 0.92, "max_abs_peak_error": 0.15, "max_under_prediction": 0.05}


@dataclass(frozen=True)
class ModelsConfig:
    """Attributes: the tank's ``wn`` [rad/s], ``xi`` [-], ``radius`` [m] and ``fill`` [m] (49 and
    80 mm); ``settle`` [s] of free sloshing compared; the grid of ``xi2`` and ``soft`` [1/rad^2]."""

    wn: float = 19.05
    xi: float = 0.0067
    radius: float = 0.049
    fill: float = 0.08
    settle: float = 4.0
    xi2_grid: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
    soft_grid: tuple[float, ...] = (-0.3, 0.0, 0.3)


FIXED = (LiquidModel("pendulum"), LiquidModel("modal", wall="modal"),
         LiquidModel("rotating", wall="modal", rotation=True))


def _case_data(data_dir: Path, case: str, cfg: ModelsConfig) -> dict:
    t, pos = read_container_path(data_dir / f"{case}_trajectory.csv")
    quat = read_container_orientation(data_dir / f"{case}_trajectory.csv", t.size)
    tv, hv = load_heights(data_dir / f"{case}_heights.mat")
    moving = np.flatnonzero(np.any(np.abs(np.diff(pos, axis=0)) > 1e-9, axis=1))
    t_start = float(t[moving[0]]) if moving.size else float(t[0])
    return {"t": t, "pos": pos, "quat": quat, "tv": tv, "hv": hv, "t_start": t_start}


def compare_prediction(d: dict, pred, offset: float) -> dict:
    """A prediction against the filmed heights of a case ``d`` (its ``t_start``, ``tv``, ``hv``) at the
    clock ``offset`` [s]: correlation, peaks, relative peak error, RMS error, and the curves."""
    keep = (pred.t >= d["t_start"] - 0.2) & (pred.t + offset >= d["tv"][0]) & (pred.t + offset <= d["tv"][-1])
    hp = pred.wall_height[keep]
    meas = np.interp(pred.t[keep] + offset, d["tv"], d["hv"])
    return {"correlation": float(np.corrcoef(hp, meas)[0, 1]), "peak_predicted": float(hp.max()),
            "peak_measured": float(meas.max()), "peak_error": float((hp.max() - meas.max()) / meas.max()),
            "rms_error": float(np.sqrt(np.mean((hp - meas) ** 2))), "t": pred.t[keep], "predicted": hp,
            "measured": meas}


def _loss(rows: list[dict]) -> float:
    return float(np.mean([math.log1p(r["peak_error"]) ** 2 + (1.0 - r["correlation"]) for r in rows]))


def _summary(rows: list[dict]) -> dict:
    pe = np.array([r["peak_error"] for r in rows])
    s = {"median_correlation": float(np.median([r["correlation"] for r in rows])),
         "max_abs_peak_error": float(np.max(np.abs(pe))), "max_under_prediction": float(max(0.0, -pe.min())),
         "median_peak_error": float(np.median(pe))}
    s["targets_met"] = bool(s["median_correlation"] >= TARGETS["median_correlation"]
                            and s["max_abs_peak_error"] <= TARGETS["max_abs_peak_error"]
                            and s["max_under_prediction"] <= TARGETS["max_under_prediction"])
    return s


def run(data_dir: str | Path, cfg: ModelsConfig = ModelsConfig(), progress=print) -> dict:
    """Every model on every case; the fitted model by leave-one-out (module docstring)."""
    data_dir = Path(data_dir)
    cases = find_cases(data_dir)
    params = SloshParams(cfg.wn, cfg.xi, source="validate_models")
    data = {c: _case_data(data_dir, c, cfg) for c in cases}

    def pred(c, model):
        d = data[c]
        return predict(d["t"], d["pos"], params, radius=cfg.radius, settle=cfg.settle, model=model, fill=cfg.fill,
                       quat=d["quat"])

    offsets, hydro = {}, {}
    res = {m.name: {} for m in FIXED}
    for c in cases:
        p = pred(c, FIXED[0])
        keep = p.t >= data[c]["t_start"] - 0.2
        offsets[c], _ = estimate_offset(p.t[keep], p.wall_height[keep], data[c]["tv"], data[c]["hv"])
        for m in FIXED:
            res[m.name][c] = compare_prediction(data[c], p if m is FIXED[0] else pred(c, m), offsets[c])
        a, o, d = p.acc, offsets[c], data[c]
        hq = cfg.radius * np.hypot(a[:, 0], a[:, 1]) / (params.g + a[:, 2])
        w = (p.t >= d["t_start"] - 0.2) & (p.t + o >= d["tv"][0]) & (p.t + o <= d["tv"][-1])
        hydro[c] = float(hq[w].max() / res["pendulum"][c]["peak_measured"])
        progress(f"[models] {c}: offset {offsets[c]:.3f} s, " + ", ".join(
            f"{m.name} {100 * res[m.name][c]['peak_error']:+.0f} %" for m in FIXED))
    grid = list(itertools.product(cfg.xi2_grid, cfg.soft_grid))
    fits = {}
    for xi2, soft in grid:
        m = LiquidModel("nonlinear", wall="modal", xi2=xi2, soft=soft)
        fits[(xi2, soft)] = {c: compare_prediction(data[c], pred(c, m), offsets[c]) for c in cases}
        progress(f"[models] nonlinear xi2 {xi2:g}, soft {soft:g}: " + ", ".join(
            f"{100 * fits[(xi2, soft)][c]['peak_error']:+.0f}" for c in cases) + " %")
    loo, chosen = {}, {}
    for c in cases:
        others = [o for o in cases if o != c]
        best = min(grid, key=lambda g: _loss([fits[g][o] for o in others]))
        chosen[c] = {"xi2": best[0], "soft": best[1]}
        loo[c] = fits[best][c]
    res["nonlinear (leave-one-out)"] = loo
    all_fit = min(grid, key=lambda g: _loss([fits[g][o] for o in cases]))
    summaries = {name: _summary(list(r.values())) for name, r in res.items()}
    best_name = min(summaries, key=lambda n: _loss(list(res[n].values())))
    return {"config": asdict(cfg), "cases": cases, "offsets": offsets, "hydrostatic_over_measured": hydro,
            "results": {n: {c: {k: v for k, v in r.items() if not isinstance(v, np.ndarray)} for c, r in rr.items()}
                        for n, rr in res.items()},
            "curves": res, "summaries": summaries, "loo_choices": chosen,
            "fit_all_cases": {"xi2": all_fit[0], "soft": all_fit[1]}, "best": best_name, "targets": TARGETS}


def plot(res: dict, path: Path) -> Path:
    from slosh_toolkit.files.plotting import plt, save_figure

    cases = res["cases"]
    fig, axes = plt.subplots(len(cases), 1, figsize=(9, 2.3 * len(cases)), squeeze=False, layout="constrained")
    for ax, c in zip(axes[:, 0], cases):
        base = res["curves"]["pendulum"][c]
        ax.plot(base["t"], base["measured"] * 1e3, color="k", lw=1.0, label="filmed")
        for name, color in (("pendulum", "C3"), ("modal", "C0"), ("nonlinear (leave-one-out)", "C2")):
            r = res["curves"][name][c]
            ax.plot(r["t"], r["predicted"] * 1e3, color=color, lw=0.9,
                    label=f"{name} {100 * r['peak_error']:+.0f} %")
        ax.set_title(c, fontsize=9)
        ax.set_ylabel("wall [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("trajectory time [s]")
    save_figure(fig, path)
    return Path(path)


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section("Liquid models on the real recordings, leave-one-out")
    s.text("Every Bologna case (four lemniscates, two RD, two TRD), the clock offset estimated once per case "
           "with the pendulum and held for every model (`python -m slosh_toolkit.experiments.validate_models DIR`). The "
           "nonlinear model's coefficients are chosen by leave-one-out: each case is predicted with the grid "
           "point that fits the other seven best.")
    rows = []
    for c in res["cases"]:
        row = [c, f"{res['offsets'][c]:.2f}", f"{res['hydrostatic_over_measured'][c]:.2f}"]
        for name in res["results"]:
            r = res["results"][name][c]
            row.append(f"{r['correlation']:.3f} / {100 * r['peak_error']:+.0f} %")
        rows.append(row)
    s.table(["case", "offset [s]", "hydrostatic / filmed peak", *[f"{n}: corr / peak" for n in res["results"]]],
            rows, "Hydrostatic / filmed: the peak wall height of the plane the acceleration alone gives, over the "
                  "filmed peak; above 1, no liquid model that is hydrostatic at rest can meet the filmed peak on a "
                  "slow motion.")
    t = res["targets"]
    s.table(["model", "median correlation", "largest |peak error|", "largest under-prediction", "targets"],
            [[n, f"{v['median_correlation']:.3f}", f"{100 * v['max_abs_peak_error']:.0f} %",
              f"{100 * v['max_under_prediction']:.0f} %", "met" if v["targets_met"] else "missed"]
             for n, v in res["summaries"].items()],
            f"Targets (docs/validation.md): median correlation >= {t['median_correlation']:g}, every peak within "
            f"+-{100 * t['max_abs_peak_error']:g} %, none under-predicted by more than "
            f"{100 * t['max_under_prediction']:g} %. Best by the leave-one-out loss: {res['best']}.")
    s.figure(figure, "Filmed wall height and the models' (leave-one-out for the nonlinear one)")
    return s


EXPERIMENT = Experiment(
    name="validate_models", title="every liquid model on the real recordings, leave-one-out", config=ModelsConfig(),
    run=lambda cfg, out, context: run(context["real_data"], cfg, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "validate_models.png").name],
    section=lambda res, figures: section(res, figures[0]), needs_real_data=True,
    json=lambda res, cfg: {k: v for k, v in res.items() if k != "curves"},
    summary=lambda res: {k: v for k, v in res.items() if k not in ("curves", "config")})


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out="out/validate_models", real_data="required",
                           show=lambda res: json.dumps({"summaries": res["summaries"], "best": res["best"],
                                                        "loo_choices": res["loo_choices"]}, indent=1))


if __name__ == "__main__":
    sys.exit(main())
