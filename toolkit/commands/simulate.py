"""``slosh simulate``: the closed loop of a thesis scenario or of a task file."""

from __future__ import annotations

import argparse
import math

from slosh_toolkit.commands.common import (CommandResult, add_camera_options, add_controller_option,
                                           add_events_option, add_json_flag, add_run_options, arg_float, arg_int,
                                           camera_from_args, check_events, declare_io, events_text, run_config)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="closed-loop simulation of the controller carrying the liquid (thesis Sec. 5.2, or your task)",
        description="Simulate the controller (trajectory generation or the shaped reference -> QCQP -> joint "
                    "accelerations; the shaped controller by default, --controller reactive for the thesis's) "
                    "moving the container of a thesis scenario, or of a task file (your robot, container and "
                    "waypoints: docs/tasks.md), with the nonlinear liquid as the plant. Writes the trajectory "
                    "log (HDF5, docs/formats.md): joint state, commands, task pose, sloshing angle [rad], solve "
                    "times [us], statuses. The run lasts until the container has been within 1 mm of the "
                    "target for 2 s, or --t-max; a task stops at each waypoint for its dwell and goes on.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_run_options(p, tasks=True)
    p.add_argument("--solver", choices=("casadi", "piqp", "c"), default=None,
                   help="exact QCQP by ipopt, PIQP with the inscribed polygon, or the generated C solver (default: "
                        "casadi; c with --engine c)")
    p.add_argument("--engine", choices=("auto", "python", "c"), default="auto",
                   help="python: the closed loop in Python; c: the whole loop in C (plant, reference, generated "
                        "step, records: about 75 times faster, the same log bit for bit as the Python loop with "
                        "--solver c, with the camera's filter and on-line events; not with a slower --qcqp-period; "
                        "docs/c_engine.md); auto: c with --solver c wherever it runs the case, else python")
    add_controller_option(p, tasks=True, mpc=True)
    p.add_argument("--qcqp-period", type=arg_float("qcqp_period"), default=0.004, metavar="S",
                   help="period of the QCQP [s] in [1e-4, 0.1], a multiple of the 4 ms command period (0.012: the thesis's)")
    p.add_argument("--polygon-sides", type=arg_int("polygon_sides"), default=16,
                   help="sides of the PIQP fallback's polygon, 3..1024")
    p.add_argument("--t-max", type=arg_float("t_max"), default=None, metavar="S",
                   help="longest run [s], at most 600 (per leg with --task; default 20, or the task file's t_max)")
    g = p.add_argument_group("the liquid the controller sees (docs/controller.md)")
    g.add_argument("--plant-params", metavar="FILE",
                   help="the plant's true liquid (params file), when it differs from the model's --params")
    g.add_argument("--initial-alpha-deg", type=arg_float("initial_alpha_deg"), default=0.0, metavar="DEG",
                   help="the liquid starts at dtheta = DEG [deg], at rest, unknown to the model, in [-45, 45]")
    g.add_argument("--feedback", choices=("plant", "model", "camera"), default="plant",
                   help="plant: the plant's own state, a perfect sensor (the thesis's virtual loop); model: the "
                        "model's open-loop prediction, blind to --plant-params and --initial-alpha-deg; camera: a "
                        "Kalman filter on frames of a simulated camera (the options below)")
    add_camera_options(g)
    add_events_option(p)
    p.add_argument("--out", required=True, metavar="FILE.h5", help="trajectory log")
    p.add_argument("--plot", metavar="DIR", help="write figures (task, joints, angles)")
    add_json_flag(p)
    declare_io(p, inputs=("params", "task", "plant_params", "events"), files=("out",), dirs=("plot",))
    p.set_defaults(run=run)


def run(args) -> CommandResult:
    import sys

    from slosh_toolkit.errors import InputError
    from slosh_toolkit.robots.scenarios import get_container, get_scenario
    from slosh_toolkit.control.simulator import SimConfig, simulate

    if args.scenario is not None:
        get_scenario(args.scenario)
    if args.container:
        get_container(args.container)
    if args.polygon_sides < 3:
        raise InputError(f"--polygon-sides must be at least 3, got {args.polygon_sides}")
    if args.solver is None:
        args.solver = "c" if args.engine == "c" else "casadi"
    if args.engine == "c" and args.solver != "c":
        raise InputError(f"--engine c runs the generated C solver (--solver c), got --solver {args.solver}")
    engine = args.engine
    from slosh_toolkit.codegen.c_solver import c_controller_factory, solver_factory

    # the generated C solver passed explicitly (--solver c), and with every solver the shaped
    # controller's mode oracle (its model simulated in C: the reactive reference where as fast)
    factory = c_controller_factory(solver_factory(args.solver))
    params = None
    if args.params:
        from slosh_toolkit.liquid.params_file import load_params

        params, _ = load_params(args.params)
    plant_params = None
    if args.plant_params:
        from slosh_toolkit.liquid.params_file import load_params

        plant_params, _ = load_params(args.plant_params)
    camera = camera_from_args(args)
    check_events(args)
    common = {"solver": args.solver, "qcqp_period": args.qcqp_period, "polygon_sides": args.polygon_sides,
              "feedback": args.feedback, "initial_alpha_deg": args.initial_alpha_deg, "camera": camera,
              "events": args.events}
    cfg = run_config(SimConfig, args, common)
    cfg.controller_config()  # validates the periods before the run
    if engine == "auto":  # the same run bit for bit, about 75 times faster
        from slosh_toolkit.codegen.c_engine import unsupported

        engine = "c" if args.solver == "c" and unsupported(cfg) is None else "python"
    if engine == "c":
        from slosh_toolkit.codegen.c_engine import simulate_c

        res = simulate_c(cfg, params=params, plant_params=plant_params)
    else:
        res = simulate(cfg, params=params, progress=sys.stderr.isatty(), controller_factory=factory,
                       plant_params=plant_params)
    res.write(args.out)
    data = res.summary()
    data["out"] = args.out
    data["mode"] = res.attrs["mode"]
    data["engine"], data["wall_time_s"] = engine, res.attrs["wall_time_s"]
    if "mpc_solve_ms" in res.attrs:
        data["mpc_solve_ms"], data["mpc_failures"] = res.attrs["mpc_solve_ms"], res.attrs["mpc_failures"]
    if args.plot:
        from slosh_toolkit.files.plotting import plot_simulation

        data["figures"] = [str(f) for f in plot_simulation(res, args.plot)]
    lim = "no limit" if not math.isfinite(cfg.alpha_lim) else f"alpha_lim {math.degrees(cfg.alpha_lim):g} deg"
    mt = data["motion_time"]
    lim += f", {cfg.controller} controller" + (f" ({res.attrs['mode']} mode)" if cfg.controller == "shaped" else "")
    what = args.scenario if args.task is None else f"task {res.attrs['task']} ({res.attrs['robot']})"
    text = (f"{what}, {lim}, solver {args.solver}: peak alpha {data['peak_alpha_deg']:.2f} deg, "
            f"motion time {mt:.3f} s" if math.isfinite(mt) else
            f"{what}, {lim}, solver {args.solver}: peak alpha {data['peak_alpha_deg']:.2f} deg, "
            f"the robot did not stop within 1 mm of the target in {data['duration']:.1f} s")
    text += (f"; final error {1e3 * data['final_error']:.3f} mm; solve {data['solve_us']['median']:.0f} us median, "
             f"{data['fallbacks']} steps with a non-zero status")
    if "mpc_solve_ms" in data:
        m = data["mpc_solve_ms"]
        where = "in C" if engine == "c" or args.solver == "c" else "in Python"
        text += (f"; MPC {m['median']:.2f} ms median, {m['max']:.2f} ms max per period {where}, "
                 f"{data['mpc_failures']} failed solves")
    if engine == "c":
        text += f"; the C engine ran it in {1e3 * res.attrs['wall_time_s']:.1f} ms"
    if args.task is not None:
        from slosh_toolkit.robots.task import load_task

        tilt = load_task(args.task).max_tilt
        if tilt > 0.0:  # the on-line controllers keep the container upright (issue 33: the plan tilts)
            data["max_tilt_ignored_deg"] = math.degrees(tilt)
            text += (f"\nnote: the task allows a tilt of {math.degrees(tilt):g} deg; the on-line controllers keep "
                     f"the container upright (slosh plan --task tilts it)")
    text += events_text(data) + f"\nwritten {args.out}"
    return CommandResult(data, text)
