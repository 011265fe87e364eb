"""``slosh predict``: the sloshing a given container path will cause."""

from __future__ import annotations

import argparse
import math

from slosh_toolkit.commands.common import (CommandResult, add_json_flag, add_params_options, arg_float, declare_io,
                                     params_from_args)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "predict",
        help="predict the sloshing a container path will cause (check a robot program for spills)",
        description="Differentiate a container path twice (Savitzky-Golay, window --smooth), integrate the "
                    "nonlinear spherical-pendulum model through it and on after it ends with the container "
                    "at rest, and write t [s], alpha, theta, phi [rad] and, with a radius, wall_height "
                    "= R tan(alpha) [m] to an HDF5 file. TRAJECTORY is a CSV whose first four columns are "
                    "t [s], x, y, z [m] (header optional, ',' or ';'), or an HDF5 file with 't' and "
                    "'position' (N, 3).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("trajectory", metavar="TRAJECTORY", help="container path (CSV or HDF5)")
    add_params_options(p)
    p.add_argument("--radius", type=arg_float("radius"), metavar="R",
                   help="container radius [m] in [1e-4, 10] for the wall height (default: the params file's radius)")
    p.add_argument("--settle", type=arg_float("settle"), metavar="S",
                   help="seconds of free sloshing after the path ends, at most 600 (default: until the amplitude is "
                        "below 1%% of its peak, at most 30 s)")
    p.add_argument("--smooth", type=arg_float("smooth"), default=0.02, metavar="S",
                   help="differentiation window [s], in [1e-4, 10]")
    p.add_argument("--out", required=True, metavar="OUT.h5", help="output HDF5 file")
    p.add_argument("--plot", metavar="PNG", help="also draw the path's acceleration and the angle")
    add_json_flag(p)
    declare_io(p, inputs=("trajectory", "params"), files=("out", "plot"))
    p.set_defaults(run=run)


def run(args) -> CommandResult:
    from slosh_toolkit.logs import read_container_path, write_prediction
    from slosh_toolkit.predict import predict

    params, extra = params_from_args(args)
    radius = args.radius if args.radius is not None else extra.get("radius")
    t, pos = read_container_path(args.trajectory)
    pred = predict(t, pos, params, radius=radius, settle=args.settle, smooth=args.smooth)
    write_prediction(args.out, pred)
    data = pred.summary()
    data["out"] = args.out
    if args.plot:
        from slosh_toolkit.plotting import plot_prediction

        plot_prediction(pred, args.plot, title=str(args.trajectory))
        data["plot"] = args.plot
    lines = [f"peak sloshing angle {math.degrees(data['peak_alpha']):.2f} deg at t = {data['t_peak_alpha']:.3f} s "
             f"(path ends at {data['t_end_of_motion']:.3f} s)"]
    if radius is not None:
        lines.append(f"peak wall height {data['peak_wall_height'] * 1e3:.1f} mm above rest (R = {radius * 1e3:.1f} mm)")
    lines.append(f"written {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return CommandResult(data, "\n".join(lines))
