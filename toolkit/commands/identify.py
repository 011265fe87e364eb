"""``slosh identify``: (wn, xi) from recorded free oscillations."""

from __future__ import annotations

import argparse
import math

from toolkit.commands.common import CommandResult, add_json_flag, arg_float, declare_io


def add_parser(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="identify the natural frequency and damping ratio from free-oscillation logs",
        description="Identify the sloshing model's natural frequency wn [rad/s] and damping ratio xi [-] from "
                    "recorded free oscillations (one run per file): the thesis's envelope method (peaks of |y|, "
                    "least squares on log(peaks)) and a Kalman filter + RTS smoother of the damped oscillator "
                    "(maximum likelihood, outliers rejected by innovation gating, gaps bridged). The start of "
                    "the free decay is found in each file unless --start is given. With 3 or more files the "
                    "last one is held out to validate the model identified on the others.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="free-oscillation logs (CSV with a header, or HDF5)")
    p.add_argument("--column", default="angle", help="signal column/dataset (an angle in rad, or any signal "
                                                      "proportional to it, e.g. a force)")
    p.add_argument("--time-column", default=None, help="time column [s] (CSV; default: the first column)")
    p.add_argument("--start", type=arg_float("crop_time"), metavar="S", help="crop: the free decay starts here [s] (turns off the "
                                                          "automatic detection of the free decay)")
    p.add_argument("--end", type=arg_float("crop_time"), metavar="S", help="crop: end of the window [s]")
    p.add_argument("--method", choices=("envelope", "kalman", "both"), default="both",
                   help="identification method; with 'both' the Kalman values are the result")
    p.add_argument("--holdout", action=argparse.BooleanOptionalAction, default=None,
                   help="hold the last run out for validation (default: with 3 or more runs)")
    p.add_argument("--radius", type=arg_float("radius"), metavar="R", help="tank radius [m] in [1e-4, 10]: compare with tank theory "
                                                                      "and store in the params file")
    p.add_argument("--fill", type=arg_float("fill"), metavar="D", help="liquid depth [m] in [1e-4, 100] (with --radius)")
    p.add_argument("--out", metavar="PARAMS.json", help="write the params file read by --params elsewhere")
    p.add_argument("--plot", metavar="DIR", help="write the figures (peaks and envelope; held-out validation)")
    add_json_flag(p)
    declare_io(p, inputs=("logs",), files=("out",), dirs=("plot",))
    p.set_defaults(run=run)


def run(args) -> CommandResult:
    from pathlib import Path

    from identification.pipeline import identify
    from identification.readers import read_free_decay
    from toolkit.errors import InputError
    from toolkit.logs import save_params

    if args.start is not None and args.end is not None and args.end <= args.start:
        raise InputError(f"--end ({args.end:g} s) must be after --start ({args.start:g} s)")
    if (args.fill is None) != (args.radius is None):
        raise InputError("--radius and --fill go together")
    logs = [read_free_decay(f, args.column, args.time_column, args.start, args.end) for f in args.logs]
    ident = identify(logs, args.method, holdout=args.holdout, auto_start=args.start is None)
    data = ident.to_dict()
    lines = []
    for r in data["runs"]:
        lines.append(f"{Path(r['file']).name}: wn = {r['wn']:.4f} rad/s (+-{r['wn_se']:.2g}), xi = {r['xi']:.5f} "
                     f"(+-{r['xi_se']:.2g}); free decay from {r['start']:.2f} s"
                     + (f"; envelope method: {r['envelope']['wn']:.4f}, {r['envelope']['xi']:.5f}"
                        if args.method == "both" else ""))
    what = "spread across runs" if ident.main.runs >= 2 else "standard error"
    lines.append(f"pooled ({data['method']}, {ident.main.runs} run{'s' if ident.main.runs > 1 else ''}): "
                 f"wn = {data['wn']:.4f} rad/s ({what} {data['wn_std']:.2g}), xi = {data['xi']:.5f} "
                 f"({what} {data['xi_std']:.2g})")
    if args.radius is not None:
        from toolkit.slosh import WATER, tank_theory

        th = tank_theory(args.radius, args.fill, WATER)
        data["theory"] = {"wn": th.wn, "xi": th.xi, "radius": th.radius, "fill": th.fill,
                          "wn_difference": (data["wn"] - th.wn) / th.wn, "xi_ratio": data["xi"] / th.xi}
        lines.append(f"tank theory (water, R = {args.radius * 1e3:g} mm, d = {args.fill * 1e3:g} mm): "
                     f"wn = {th.wn:.4f} rad/s ({100 * data['theory']['wn_difference']:+.2f} %), xi = {th.xi:.5f} "
                     f"(identified / theory = {data['theory']['xi_ratio']:.2f})")
    if ident.validation is not None:
        v = ident.validation
        lines.append(f"held-out {Path(v['file']).name}: RMS error {v['rms_error']:.3g} "
                     f"({100 * v['rms_relative_to_amplitude']:.1f} % of the amplitude), correlation {v['correlation']:.3f}")
    if args.out:
        params = ident.params()
        save_params(args.out, params, radius=args.radius, fill=args.fill,
                    wn_std=data["wn_std"], xi_std=data["xi_std"], runs=ident.main.runs)
        data["out"] = args.out
        lines.append(f"params written to {args.out}")
    if args.plot:
        from identification.plots import plot_runs, plot_validation

        folder = Path(args.plot)
        figs = [plot_runs(ident, folder / "identify_runs.png")]
        if ident.validation is not None:
            figs.append(plot_validation(ident, folder / "identify_validation.png"))
        data["figures"] = [str(f) for f in figs]
        lines.append("figures: " + ", ".join(str(f) for f in figs))
    return CommandResult(data, "\n".join(lines))
