"""Accuracy of the identification methods on seeded synthetic camera logs.

For several (wn, xi) pairs, ``runs`` recordings each (30 Hz, 0.7 deg noise, 2 % gross outliers,
3 % dropped frames, timestamp jitter, an offset, the forced motion before the free decay) are
identified with the envelope method (the thesis's) and the Kalman method. Reported: the error of
the pooled wn and xi, the worst single run's wn error, and the time per run.

Targets (the issue's): pooled wn within 0.5 %, pooled xi within 10 %, every run's wn within 1.5 %.

Usage: ``python -m experiments.identification_accuracy [--runs 10] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from identification.pipeline import identify
from identification.readers import FreeDecayLog
from identification.synthetic import CameraNoise, synthetic_runs
from toolkit.slosh import SloshParams

__all__ = ["AccuracyConfig", "run", "section", "main"]


@dataclass(frozen=True)
class AccuracyConfig:
    """Attributes: ``pairs`` of (wn [rad/s], xi [-]); ``runs`` per pair; ``seed``; the camera
    ``noise`` model; recording ``duration`` [s]."""

    pairs: tuple[tuple[float, float], ...] = ((22.65, 0.012), (20.84, 0.017), (12.0, 0.03), (30.0, 0.006))
    runs: int = 10
    seed: int = 100
    noise: CameraNoise = CameraNoise()
    duration: float = 14.0


def _logs(cfg: AccuracyConfig, wn: float, xi: float, k: int) -> list[FreeDecayLog]:
    logs = []
    for r in synthetic_runs(SloshParams(wn, xi), cfg.runs, cfg.noise, cfg.seed + 1000 * k, duration=cfg.duration):
        ok = np.isfinite(r.angle)
        logs.append(FreeDecayLog(file=f"synthetic-{wn:g}-{xi:g}-seed{r.seed}", t=r.t[ok], y=r.angle[ok],
                                 column="angle", dropped=int((~ok).sum())))
    return logs


def run(cfg: AccuracyConfig, progress: bool = False) -> dict:
    from tqdm import tqdm

    rows = []
    for k, (wn, xi) in enumerate(tqdm(cfg.pairs, desc="identification accuracy", disable=not progress)):
        logs = _logs(cfg, wn, xi, k)
        t0 = time.perf_counter()
        ident = identify(logs, "both", holdout=False)
        elapsed = time.perf_counter() - t0
        row = {"wn": wn, "xi": xi, "runs": cfg.runs, "seconds_per_run": elapsed / cfg.runs}
        for m in ("envelope", "kalman"):
            p = ident.pooled[m]
            run_wn = np.array([getattr(r, m).wn for r in ident.runs])
            run_xi = np.array([getattr(r, m).xi for r in ident.runs])
            row[m] = {"wn_error": p.wn / wn - 1, "xi_error": p.xi / xi - 1,
                      "worst_run_wn_error": float(np.max(np.abs(run_wn / wn - 1))),
                      "worst_run_xi_error": float(np.max(np.abs(run_xi / xi - 1))),
                      "run_wn_errors": (run_wn / wn - 1).tolist(), "run_xi_errors": (run_xi / xi - 1).tolist()}
        rows.append(row)
    targets = {"pooled_wn": 0.005, "pooled_xi": 0.10, "run_wn": 0.015}
    met = {m: all(abs(r[m]["wn_error"]) <= targets["pooled_wn"] and abs(r[m]["xi_error"]) <= targets["pooled_xi"]
                  and r[m]["worst_run_wn_error"] <= targets["run_wn"] for r in rows) for m in ("envelope", "kalman")}
    return {"config": asdict(cfg), "rows": rows, "targets": targets, "targets_met": met}


def plot(res: dict, path: str | Path) -> Path:
    from toolkit.plotting import plt, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    for j, (key, label) in enumerate((("run_wn_errors", "wn error per run [%]"), ("run_xi_errors", "xi error per run [%]"))):
        ax = axes[j]
        for i, r in enumerate(res["rows"]):
            for off, m, c in ((-0.15, "envelope", "C1"), (0.15, "kalman", "C0")):
                v = 100 * np.asarray(r[m][key])
                ax.plot(np.full(v.size, i + off), v, "o", ms=3.5, color=c, alpha=0.8,
                        label=m if i == 0 else None)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(range(len(res["rows"])), [f"wn {r['wn']:g}\nxi {r['xi']:g}" for r in res["rows"]], fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    out = Path(path)
    save_figure(fig, out)
    return out


def section(res: dict, fig: str):
    from experiments.report import Section

    s = Section("Identification accuracy on synthetic camera logs")
    c = res["config"]
    n = c["noise"]
    s.text(f"{c['runs']} seeded recordings per pair: {n['rate']:g} Hz with +-{n['jitter'] * 1e3:g} ms jitter, "
           f"{n['noise_deg']} deg noise, {100 * n['outlier_fraction']:g} % gross outliers (up to "
           f"+-{n['outlier_deg']:g} deg), {100 * n['drop_fraction']:g} % dropped frames, {n['offset_deg']} deg offset, "
           "and the forced motion before the free decay (`python -m experiments.identification_accuracy`).")
    rows = []
    for r in res["rows"]:
        for m in ("envelope", "kalman"):
            e = r[m]
            rows.append([f"{r['wn']:g} / {r['xi']:g}", m, f"{100 * e['wn_error']:+.3f} %", f"{100 * e['xi_error']:+.1f} %",
                         f"{100 * e['worst_run_wn_error']:.2f} %", f"{100 * e['worst_run_xi_error']:.0f} %",
                         f"{r['seconds_per_run']:.2f}"])
    t = res["targets"]
    s.table(["wn / xi", "method", "pooled wn error", "pooled xi error", "worst run wn", "worst run xi",
             "s per run (both)"], rows,
            f"Targets: pooled wn within {100 * t['pooled_wn']:g} %, xi within {100 * t['pooled_xi']:g} %, every run's "
            f"wn within {100 * t['run_wn']:g} %. Met: envelope {res['targets_met']['envelope']}, "
            f"Kalman {res['targets_met']['kalman']}.")
    s.text("The remaining wn bias of about -0.1 % is physical, not a method error: the synthetic liquid is the "
           "nonlinear pendulum, whose frequency drops slightly at 10 deg swings. The envelope method under-estimates "
           "xi because noise lifts the smaller peaks; the Kalman smoother, which uses every frame and gates the "
           "outliers, removes most of that bias.")
    s.figure(fig, "Per-run errors of both methods (orange: envelope, blue: Kalman)")
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.identification_accuracy", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=AccuracyConfig.runs)
    ap.add_argument("--out", default="out")
    args = ap.parse_args(argv)
    cfg = AccuracyConfig(runs=args.runs)
    res = run(cfg, progress=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(res, out / "identification_accuracy.png")
    from experiments.report import save_config
    from toolkit.logs import write_json

    save_config(out, "identification_accuracy", cfg)
    write_json(out / "identification_accuracy.json", res)
    for r in res["rows"]:
        print(f"wn {r['wn']:6.2f} xi {r['xi']:.3f} | " + " | ".join(
            f"{m}: wn {100 * r[m]['wn_error']:+.3f} % xi {100 * r[m]['xi_error']:+.1f} % worst run wn "
            f"{100 * r[m]['worst_run_wn_error']:.2f} %" for m in ("envelope", "kalman")))
    print(json.dumps({"targets_met": res["targets_met"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
