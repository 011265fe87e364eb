"""``slosh plan``: the offline minimum-time trajectory of a scenario or a task file with the spill
constraint, written as a trajectory log a robot can replay (and a CSV of joint positions)."""

from __future__ import annotations

import argparse
import math

from slosh_toolkit.commands.common import CommandResult, add_json_flag, add_run_options, declare_io
from slosh_toolkit.files.limits import arg_float, arg_int


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plan",
        help="offline minimum-time plan with the spill constraint (a trajectory any robot can replay)",
        description="Plan offline the fastest joint trajectory of a thesis scenario or of a task file (through "
                    "its waypoints, at rest at each) that keeps the nonlinear liquid's sloshing angle below "
                    "--alpha-lim and arrives calm (|alpha| <= --residual-deg from the arrival on), within the "
                    "joint position, speed and acceleration limits and with the container upright. ipopt on a "
                    "multiple-shooting problem of the plant's pendulum (docs/plan.md), warm-started from the "
                    "shaped controller's run. The plan is replayed through the simulator's plant and accepted "
                    "only if the replay holds the limit within 0.05 deg. Writes the trajectory log (HDF5, "
                    "docs/formats.md: piecewise-constant joint accelerations at the command period) and, with "
                    "--export, the joint positions at the robot's period (CSV).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_run_options(p, tasks=True)
    p.add_argument("--max-tilt", type=arg_float("max_tilt_deg"), default=None, metavar="DEG",
                   help="let the container lean up to DEG [deg] from upright on the way, in [0, 45] (default: the "
                        "task file's max_tilt_deg, else 0: upright); the limit then bounds the liquid's angle to "
                        "the container's axis, and every waypoint is reached upright and calm")
    p.add_argument("--pivot-height", type=arg_float("pivot_height"), default=None, metavar="M",
                   help="with --max-tilt: the pendulum's pivot M [m] up the container's axis from the task point, "
                        "driven by the container's rotation too (default: the container's fill depth, the free "
                        "surface of a container held at its bottom, where the real tilted recordings put it; "
                        "docs/validation.md). The tilted plan depends on it: plan for your container's")
    p.add_argument("--robust-pivot", type=arg_float("robust_pivot"), default=0.0, metavar="M",
                   help="with --max-tilt: the limit held for the pivot M [m] below and above --pivot-height at once, "
                        "M in [0, 0.1] (a pivot known to M; 0: the nominal plan)")
    p.add_argument("--stops", type=arg_float("stops"), default=0.0, metavar="S",
                   help="also plan emergency stops ahead: every S [s] of the motion (a multiple of the 4 ms command "
                        "period, at most 10 s) the fastest motion to rest from the plan's state there, within the "
                        "limit, upright and calm, stored in --out (group stops, docs/formats.md). A stop requested "
                        "on-line follows the plan to the next stored one (at most S later), then it: the way to stop "
                        "a tilted plan, which the on-line controllers cannot take over (docs/plan.md). Each stop "
                        "takes a few seconds to plan; 0: none")
    p.add_argument("--accel-share", type=arg_float("accel_share"), default=1.0, metavar="F",
                   help="plan with the share F in [0.5, 1] of each joint's acceleration limit, leaving the rest to "
                        "the player's feedback: a plan to be played with slosh hil --track liquid needs it (a "
                        "time-optimal plan rides the limits, where a correction is clipped away; docs/hil.md)")
    p.add_argument("--margin", type=arg_float("margin_deg"), default=None, metavar="DEG",
                   help="plan DEG [deg] under the limit, in [0, 5] (default: the command grid's own error, 0.045 "
                        "deg at 10 deg); the plan keeps the limit itself, which slosh hil --plan judges against. "
                        "Room for faults in play: with --accel-share 0.85 and slosh hil --track liquid, 0.5 deg "
                        "kept every run with lost packets within the limit (docs/hil.md)")
    p.add_argument("--residual-deg", type=arg_float("residual_deg"), default=1.0, metavar="DEG",
                   help="calm arrival: the sloshing left at each arrival [deg], in (0, 90)")
    p.add_argument("--robust-wn", type=arg_float("robust_wn"), default=0.0, metavar="FRAC",
                   help="robust plan: the limit held for the liquid's wn at (1 - FRAC, 1, 1 + FRAC) times the "
                        "model's at once, FRAC in [0, 0.5] (0: the nominal plan)")
    p.add_argument("--intervals", type=arg_int("intervals"), default=40, metavar="N",
                   help="shooting intervals per leg, 8..400 (more: closer to the continuous optimum, slower)")
    p.add_argument("--warm", choices=("shaped", "guess"), default="shaped",
                   help="warm start: the shaped controller's run (also reported as the on-line baseline) or a "
                        "smooth joint-space guess")
    p.add_argument("--out", required=True, metavar="FILE.h5", help="trajectory log of the plan")
    p.add_argument("--export", metavar="FILE.csv", help="joint positions for upload: t [s], q1..qn")
    p.add_argument("--export-period", type=arg_float("export_period"), default=None, metavar="S",
                   help="period of the exported positions [s] in [1e-4, 1] (default: the 4 ms command period)")
    p.add_argument("--export-deg", action="store_true", help="export the joint positions in degrees (default rad)")
    p.add_argument("--export-stops", metavar="FILE.csv",
                   help="with --stops: the stops' joint positions for upload: stop, t [s] on the plan's time, q1..qn, "
                        "at --export-period from each stop's start to its rest (docs/formats.md)")
    p.add_argument("--plot", metavar="DIR",
                   help="write a figure of the plan (angle, joint accelerations), and one of its stops with --stops")
    add_json_flag(p)
    declare_io(p, inputs=("params", "task"), files=("out", "export", "export_stops"), dirs=("plot",))
    p.set_defaults(run=run)


def run(args) -> CommandResult:
    import sys

    from slosh_toolkit.errors import InputError
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.plan_run import export_csv, plan_motion
    from slosh_toolkit.robots.scenarios import get_scenario

    if args.scenario is not None:
        get_scenario(args.scenario)
        if args.alpha_lim is None:
            raise InputError("--alpha-lim is required with --scenario")
    if args.container:
        raise InputError("slosh plan takes the scenario's container (or the task file's); --container is not used")
    task = None
    if args.task is not None:
        from slosh_toolkit.robots.task import load_task

        task = load_task(args.task)
    alpha_lim = args.alpha_lim if args.alpha_lim is not None else task.alpha_lim
    margin = None if args.margin is None else math.radians(args.margin)
    if margin is not None and not margin < alpha_lim:
        raise InputError(f"--margin {args.margin:g} deg leaves no limit under the limit of "
                         f"{math.degrees(alpha_lim):g} deg: give a margin below it")
    scales = (1.0,) if args.robust_wn == 0 else (1.0 - args.robust_wn, 1.0, 1.0 + args.robust_wn)
    tilt = args.max_tilt if args.max_tilt is not None else (math.degrees(task.max_tilt) if task is not None else 0.0)
    cfg = PlanConfig(alpha_lim=alpha_lim, residual=math.radians(args.residual_deg), intervals=args.intervals,
                     wn_scales=scales, max_tilt=math.radians(tilt), pivot_height=args.pivot_height,
                     robust_pivot=args.robust_pivot, accel_share=args.accel_share, margin=margin)
    params = None
    if args.params:
        from slosh_toolkit.liquid.params_file import load_params

        params, _ = load_params(args.params)

    def progress(msg: str) -> None:
        print(f"slosh plan: {msg}", file=sys.stderr, flush=True)

    if args.export_stops and not args.stops > 0.0:
        raise InputError("--export-stops needs the stops: give --stops S too")
    if args.stops > 0.0:
        from slosh_toolkit.planning.stops import check_spacing

        check_spacing(args.stops, cfg.Ts)  # before any work
    mp = plan_motion(scenario=args.scenario, task=task, task_path=args.task, cfg=cfg, params=params, warm=args.warm,
                     progress=progress)
    if args.stops > 0.0:
        from slosh_toolkit.planning.stops import plan_stops, stops_error_peaks

        mp.stops, mp.stops_every = plan_stops(mp, args.stops, progress=progress), args.stops
        mp.attrs["stops_model_error_peak_deg"] = {f"{s:g}": math.degrees(v)
                                                  for s, v in stops_error_peaks(mp, mp.stops).items()}
    mp.attrs["model_error_peak_deg"] = {f"{s:g}": math.degrees(v) for s, v in mp.model_error_peaks().items()}
    if tilt > 0.0:  # the peak with the pivot off by the robust spread, or 5 mm
        dp = args.robust_pivot if args.robust_pivot > 0.0 else 0.005
        mp.attrs["pivot_error_peak_deg"] = {f"{1e3 * d:+g} mm": math.degrees(v)
                                            for d, v in mp.pivot_error_peaks((-dp, dp)).items()}
    mp.write(args.out)
    data = mp.summary()
    data["out"] = args.out
    if args.export:
        data["export_rows"] = export_csv(mp, args.export, args.export_period, args.export_deg)
        data["export"] = args.export
    if args.export_stops:
        from slosh_toolkit.planning.stops import export_stops_csv

        data["export_stops_rows"] = export_stops_csv(mp, args.export_stops, args.export_period, args.export_deg)
        data["export_stops"] = args.export_stops
    if args.plot:
        from slosh_toolkit.files.plotting import plot_plan

        data["figures"] = [str(f) for f in plot_plan(mp, args.plot)]
        if mp.stops:
            from slosh_toolkit.files.plotting import plot_stops
            from slosh_toolkit.planning.stops import stopped_motion

            data["figures"] += [str(plot_stops(mp, [stopped_motion(mp, mp.stops, s.t0) for s in mp.stops],
                                               args.plot))]
    what = args.scenario if task is None else f"task {task.name}"
    lim = "no limit" if not math.isfinite(alpha_lim) else f"alpha_lim {math.degrees(alpha_lim):g} deg"
    text = (f"{what}, {lim}: motion time {data['motion_time']:.3f} s, replayed peak {data['peak_alpha_deg']:.3f} deg "
            f"(wn x0.9: {data['model_error_peak_deg']['0.9']:.2f} deg, x1.1: {data['model_error_peak_deg']['1.1']:.2f} "
            f"deg), planned in {data['planning_s']:.1f} s")
    if math.isfinite(data["shaped_moving_time"]):
        text += (f"; moving {data['moving_time']:.3f} s where the shaped controller moves "
                 f"{data['shaped_moving_time']:.3f} s")
    if tilt > 0.0:
        pe = ", ".join(f"{k}: {v:.2f} deg" for k, v in data["pivot_error_peak_deg"].items())
        text += (f"; the container leans up to {data['peak_tilt_deg']:.1f} deg (of {tilt:g}), the angle is the "
                 f"liquid's to its axis (the pendulum's pivot {1e3 * data['pivot_height']:.0f} mm up it; the pivot "
                 f"{pe}), upright within {max(data['arrival_tilt_deg']):.2f} deg at the arrivals")
    if "stops" in data:
        sd = data["stops"]
        own = f", {sd['plans_own']} of them the plan's own way to rest" if sd["plans_own"] else ""
        text += (f"; {sd['count']} stop{'' if sd['count'] == 1 else 's'} stored (every {sd['every_s']:g} s{own}, "
                 f"the longest wait "
                 f"{sd['longest_wait_s']:g} s): to rest within {sd['longest_s']:.3f} s and "
                 f"{1e3 * sd['farthest_m']:.0f} mm, peak {sd['peak_deg']:.3f} deg")
        se = data.get("stops_model_error_peak_deg") or {}
        if se:
            text += f" (wn x0.9: {se['0.9']:.2f} deg, x1.1: {se['1.1']:.2f} deg)"
        text += f", planned in {sd['planning_s']:.1f} s"
    text += f"\nwritten {args.out}" + "".join(f", {f}" for f in (args.export, args.export_stops) if f)
    return CommandResult(data, text)
