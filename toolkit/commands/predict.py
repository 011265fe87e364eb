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
                    "'position' (N, 3); columns 5-8 (or dataset 'orientation') may hold the container's "
                    "orientation quaternion qx, qy, qz, qw in the world frame: the yaw rate of --model rotating, and "
                    "where the container tilts, the tilting container's model (the pendulum's pivot on the container's "
                    "axis, --pivot-height; alpha and the wall height from the container's axis; refused beyond 45 deg "
                    "of tilt; docs/validation.md). "
                    "--model selects the liquid model: pendulum (the thesis's: linear damping, a planar surface, "
                    "wall height R tan(alpha)), modal (the wall height from the first mode's shape with the "
                    "quasi-static rest planar; needs --fill), rotating (modal plus the yaw rate's paraboloid), nonlinear (modal "
                    "with amplitude-dependent damping). See docs/validation.md for which to use when.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("trajectory", metavar="TRAJECTORY", help="container path (CSV or HDF5)")
    add_params_options(p)
    p.add_argument("--radius", type=arg_float("radius"), metavar="R",
                   help="container radius [m] in [1e-4, 10] for the wall height (default: the params file's radius)")
    p.add_argument("--settle", type=arg_float("settle"), metavar="S",
                   help="free sloshing after the path ends [s], at most 600 (default: until the amplitude is "
                        "below 1%% of its peak, at most 30 s)")
    p.add_argument("--smooth", type=arg_float("smooth"), default=0.02, metavar="S",
                   help="differentiation window [s], in [1e-4, 10]")
    p.add_argument("--model", default=None, metavar="NAME",
                   help="liquid model: pendulum, modal, rotating or nonlinear (default: %s)" % _default_model())
    p.add_argument("--fill", type=arg_float("fill"), metavar="M",
                   help="fill depth [m] (modal wall height; default: the params file's fill)")
    p.add_argument("--freeboard", type=arg_float("freeboard"), metavar="M",
                   help="height of the wall above the rest level [m] (default: the params file's freeboard): the "
                        "report says whether the predicted wall height spills over it")
    p.add_argument("--pivot-height", type=arg_float("pivot_height"), metavar="M",
                   help="a tilting container: the pendulum's pivot on the container's axis, M [m] above the path's "
                        "point (default: the fill depth when known, the pivot at the free surface with the path's "
                        "point at the bottom, as validated on the real tilted recordings; else 0)")
    p.add_argument("--out", required=True, metavar="OUT.h5", help="output HDF5 file")
    p.add_argument("--plot", metavar="PNG", help="also draw the path's acceleration and the angle")
    add_json_flag(p)
    declare_io(p, inputs=("trajectory", "params"), files=("out", "plot"))
    p.set_defaults(run=run)


def _default_model() -> str:
    from slosh_toolkit.liquid.models import DEFAULT_MODEL

    return DEFAULT_MODEL


def run(args) -> CommandResult:
    from slosh_toolkit.errors import ParameterError
    from slosh_toolkit.liquid.models import get_model
    from slosh_toolkit.files.logs import read_container_path, write_prediction
    from slosh_toolkit.liquid.paths import read_orientation
    from slosh_toolkit.liquid.prediction import predict

    params, extra = params_from_args(args)
    model = get_model(getattr(args, "model", None) or _default_model())
    radius = args.radius if args.radius is not None else extra.get("radius")
    fill = getattr(args, "fill", None)
    fill = fill if fill is not None else extra.get("fill")
    freeboard = getattr(args, "freeboard", None)
    freeboard = freeboard if freeboard is not None else extra.get("freeboard")
    if model.wall == "modal" and radius is not None and fill is None:
        raise ParameterError(f"the {model.name!r} model's wall height needs the fill depth: give --fill M "
                             "(or a params file with 'fill')")
    if freeboard is not None and radius is None:
        raise ParameterError("--freeboard needs the container radius (--radius or a params file with 'radius')")
    t, pos = read_container_path(args.trajectory)
    quat = read_orientation(args.trajectory, t, required=model.rotation)
    pivot = args.pivot_height if args.pivot_height is not None else (fill if fill is not None else 0.0)
    pred = predict(t, pos, params, radius=radius, settle=args.settle, smooth=args.smooth, model=model, fill=fill,
                   quat=quat, pivot_height=pivot)
    write_prediction(args.out, pred)
    data = pred.summary()
    data["out"] = args.out
    data["rotation_used"] = quat is not None and model.rotation
    tilted = "max_tilt" in pred.settings
    data["tilt_used"] = tilted
    if tilted:
        data["max_tilt_deg"] = math.degrees(pred.settings["max_tilt"])
        data["pivot_height"] = float(pivot)
    if freeboard is not None:
        data["freeboard"] = float(freeboard)
        data["spills"] = bool(data["peak_wall_height"] > freeboard)
        data["wall_margin"] = float(freeboard - data["peak_wall_height"])
    if args.plot:
        from slosh_toolkit.files.plotting import plot_prediction

        plot_prediction(pred, args.plot, title=str(args.trajectory))
        data["plot"] = args.plot
    lines = [f"peak sloshing angle {math.degrees(data['peak_alpha']):.2f} deg at t = {data['t_peak_alpha']:.3f} s "
             f"(path ends at {data['t_end_of_motion']:.3f} s)"
             + (f"; from the container's axis, which tilts up to {data['max_tilt_deg']:.1f} deg (pivot "
                f"{1e3 * pivot:.0f} mm up the axis)" if tilted else "")]
    if radius is not None:
        lines.append(f"peak wall height {data['peak_wall_height'] * 1e3:.1f} mm above rest at t = "
                     f"{data['t_peak_wall_height']:.3f} s (R = {radius * 1e3:.1f} mm, model {model.name})")
    if freeboard is not None:
        lines.append(("SPILLS: " if data["spills"] else "no spill: ")
                     + f"{abs(data['wall_margin']) * 1e3:.1f} mm {'above' if data['spills'] else 'below'} the "
                       f"{freeboard * 1e3:.1f} mm freeboard")
    lines.append(f"written {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return CommandResult(data, "\n".join(lines))
