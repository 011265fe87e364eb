"""Identify (wn, xi) from the real Bologna forced responses and cross-validate (issue 13, section 3).

For each case ``<case>_trajectory.csv`` + ``<case>_heights.mat`` in DIR, the forced-response fit of
:mod:`identification.forced` (output error, the commanded path as the known input) estimates wn,
xi and the video clock offset from the filmed wall heights, with the model's wall height
``k R tan(alpha)`` (R = 49 mm), ``k = 1`` fixed or fitted. Each case's parameters then predict every
other case (offset re-estimated, wn, xi and k held), and the errors are set beside those of the
free-decay identification of the same tank (wn 19.02 rad/s, xi 0.0066).

Rotation of the container (yaw) is not modelled: the RD and TRD cases turn by 720 and 270 deg
about an axis 0.3 m away, which raises the liquid at the wall by itself, so expect worse fits there.

Usage::

    python -m experiments.identify_forced_real DIR [--out out/identify_forced_real]

Writes ``config.json`` and ``results.json`` to OUT and prints Markdown tables. The data carry no
licence: they are read from DIR and never copied.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from experiments.validate_real import find_cases, load_heights
from identification.forced import ForcedSettings, fit_forced
from toolkit.errors import InputError
from toolkit.logs import read_container_path, write_json
from toolkit.slosh import SloshParams

__all__ = ["ForcedRealConfig", "run", "main"]


@dataclass(frozen=True)
class ForcedRealConfig:
    """Configuration.

    Attributes
    ----------
    radius : float
        Container radius R [m].
    wn_free_decay, xi_free_decay : float
        The free-decay identification of the same tank [rad/s], [-].
    wn_range : (float, float)
        Natural frequencies searched [rad/s] (a prior: tank theory gives 19.2 rad/s).
    settle : float
        Free sloshing after the path compared [s].
    gains : tuple of str
        ``"fixed"`` (k = 1) and/or ``"free"``.
    """

    radius: float = 0.049
    wn_free_decay: float = 19.02
    xi_free_decay: float = 0.0066
    wn_range: tuple[float, float] = (10.0, 30.0)
    settle: float = 6.0
    gains: tuple[str, ...] = ("fixed", "free")


def _metrics(f) -> dict:
    return {"correlation": f.correlation, "peak_error": f.peak_error, "rms": f.rms, "offset": f.offset}


def run(data_dir: str | Path, cfg: ForcedRealConfig, out_dir: str | Path) -> dict:
    """Fit every case, cross-predict, write ``config.json`` and ``results.json``; return the results."""
    d = Path(data_dir)
    cases = find_cases(d)
    data = {}
    for c in cases:
        t, pos = read_container_path(d / f"{c}_trajectory.csv")
        data[c] = (t, pos, *load_heights(d / f"{c}_heights.mat"))
    fd = SloshParams(cfg.wn_free_decay, cfg.xi_free_decay, source="free decay")
    results = {"cases": cases, "fits": {}, "cross": {}, "free_decay": {}}
    base = ForcedSettings(kind="height", radius=cfg.radius, gain=1.0, wn_range=cfg.wn_range, settle=cfg.settle)
    for c in cases:
        results["free_decay"][c] = _metrics(fit_forced(*data[c], settings=base, params=fd))
    for mode in cfg.gains:
        s = ForcedSettings(kind="height", radius=cfg.radius, gain=1.0 if mode == "fixed" else None,
                           wn_range=cfg.wn_range, settle=cfg.settle)
        fits, cross = {}, {}
        for c in cases:
            f = fit_forced(*data[c], settings=s)
            fits[c] = {**f.to_dict(), "k": f.gains.get("k", 1.0)}
            p = SloshParams(f.wn, f.xi, source=c)
            cross[c] = {o: _metrics(fit_forced(*data[o], settings=s, params=p, gains={"k": fits[c]["k"]}))
                        for o in cases if o != c}
        results["fits"][mode], results["cross"][mode] = fits, cross
    out = Path(out_dir)
    write_json(out / "config.json", asdict(cfg))
    write_json(out / "results.json", results)
    return results


def markdown(results: dict, cfg: ForcedRealConfig) -> str:
    """Markdown tables: fitted parameters per case and the cross-prediction errors."""
    cases = results["cases"]
    fdr = results["free_decay"]
    lines = []
    for mode, fits in results["fits"].items():
        cross = results["cross"][mode]
        lines += [f"\n### Gain {'fixed (k = 1)' if mode == 'fixed' else 'free'}\n",
                  "| fitted on | wn [rad/s] | xi [-] | k | offset [s] | corr (own) | peak err (own) | "
                  "median corr others | median abs peak err others | median RMS others [mm] |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for c in cases:
            f = fits[c]
            o = cross[c].values()
            lines.append(f"| {c} | {f['wn']:.3f} +- {f['se'].get('wn', 0):.2g} | {f['xi']:.4f} | {f['k']:.3f} | "
                         f"{f['offset']:.3f} | {f['correlation']:.3f} | {100 * f['peak_error']:+.0f} % | "
                         f"{np.median([m['correlation'] for m in o]):.3f} | "
                         f"{100 * np.median([abs(m['peak_error']) for m in o]):.0f} % | "
                         f"{1e3 * np.median([m['rms'] for m in o]):.2f} |")
    lines += ["\n### Free-decay parameters (wn %.2f rad/s, xi %.4f, k = 1) on each case\n"
              % (cfg.wn_free_decay, cfg.xi_free_decay),
              "| case | offset [s] | corr | peak err | RMS [mm] |", "|---|---|---|---|---|"]
    for c in cases:
        m = fdr[c]
        lines.append(f"| {c} | {m['offset']:.3f} | {m['correlation']:.3f} | {100 * m['peak_error']:+.0f} % | "
                     f"{1e3 * m['rms']:.2f} |")
    lines.append(f"\nmedian over cases: corr {np.median([m['correlation'] for m in fdr.values()]):.3f}, "
                 f"abs peak err {100 * np.median([abs(m['peak_error']) for m in fdr.values()]):.0f} %, "
                 f"RMS {1e3 * np.median([m['rms'] for m in fdr.values()]):.2f} mm")
    lines.append("\nYaw is not modelled: RD/TRD turn 720/270 deg about an axis 0.3 m away (expect worse fits).")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.identify_forced_real",
                                 description="Fit wn, xi and the clock offset on each real Bologna case and "
                                             "cross-predict the others (folder DIR).")
    ap.add_argument("data_dir", metavar="DIR")
    ap.add_argument("--out", default="out/identify_forced_real", help="output folder")
    ap.add_argument("--gain", choices=("fixed", "free", "both"), default="both", help="wall-height gain k")
    ap.add_argument("--wn-range", type=float, nargs=2, default=ForcedRealConfig.wn_range, metavar=("LO", "HI"),
                    help="wn searched [rad/s]")
    args = ap.parse_args(argv)
    cfg = ForcedRealConfig(wn_range=tuple(args.wn_range),
                           gains=("fixed", "free") if args.gain == "both" else (args.gain,))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            results = run(args.data_dir, cfg, args.out)
    except InputError as e:
        print(f"identify_forced_real: error: {e}", file=sys.stderr)
        return 2
    print(markdown(results, cfg))
    print(json.dumps({"results": str(Path(args.out) / "results.json")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
