"""``slosh hil``: the generated controller as a real-time C process, fed over UDP by a
real-time simulated plant (hardware in the loop, docs/hil.md)."""

from __future__ import annotations

import argparse
import math

from slosh_toolkit.commands.common import (CommandResult, add_camera_options, add_controller_option, add_plan_option,
                                           add_events_option, add_json_flag, add_run_options, arg_float, arg_int,
                                           camera_from_args, check_events, declare_extra, declare_io, events_text,
                                           plan_args, run_config)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "hil",
        help="hardware-in-the-loop run: slosh-hil-target (C) against a real-time plant over UDP",
        description="Start slosh-hil-target (the generated controller step, the C trajectory generator and a UDP "
                    "loop; built once and cached, or --target from 'slosh codegen') on a loopback port, and run "
                    "the simulated robot and the nonlinear liquid in real time against it: a state packet every "
                    "command period (perf_counter schedule), the command back within the period or it is a "
                    "deadline miss. Faults: --drop-rate drops packets in both directions, --delay-ms delays "
                    "them; the target answers missing states from its prediction and, after --stop-after cycles "
                    "without data, stops the robot within the spill constraint; the plant reuses the last "
                    "command it got. Writes the trajectory log (HDF5) with per-cycle round-trip time [us], "
                    "target compute time [us], deadline flags and command sources.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_run_options(p, tasks=True)
    add_controller_option(p, "the target's reference", tasks=True, mpc=True)
    p.add_argument("--drop-rate", type=arg_float("drop_rate"), default=0.0, metavar="P",
                   help="probability of dropping each packet, in both directions [0, 1)")
    p.add_argument("--delay-ms", type=arg_float("delay_ms"), default=0.0, metavar="D",
                   help="extra one-way delay of every packet [ms], at most 1000")
    p.add_argument("--lag", type=arg_float("lag"), default=0.0, metavar="S",
                   help="first-order axis lag time constant of the simulated robot [s], at most 10 (0: exact tracking)")
    p.add_argument("--feedback", choices=("state", "angle", "camera"), default="state",
                   help="send the pendulum state, only the measured angles (the target differentiates), or the "
                        "frames of a simulated camera (the options below), which the target's Kalman filter fuses "
                        "(slosh_est; the robot is held at rest until the estimate has settled, and the spill limit "
                        "is lowered by the estimate's uncertainty)")
    add_camera_options(p.add_argument_group("camera (--feedback camera)"), preroll=False)
    p.add_argument("--initial-alpha-deg", type=arg_float("initial_alpha_deg"), default=0.0, metavar="DEG",
                   help="the plant's liquid starts at dtheta = DEG [deg], at rest, unknown to the target's model, in "
                        "[-45, 45]")
    p.add_argument("--stop-after", type=arg_int("stop_after"), default=25, metavar="N",
                   help="target cycles without a state before its spill-safe stop")
    p.add_argument("--grace-us", type=arg_float("grace_us"), default=1000.0, metavar="US",
                   help="target's wait past a state's expected arrival before it extrapolates [us]")
    p.add_argument("--seed", type=arg_int("seed"), default=0, help="seed of the packet drops")
    p.add_argument("--lockstep", action="store_true",
                   help="pace the loop by the packets, not the clock: the plant waits for each command and the "
                        "target for each state (up to 1 s), so a loaded machine cannot make the run miss deadlines; "
                        "checks the generated code against 'slosh simulate' to the cycle (docs/hil.md); no "
                        "--drop-rate or --delay-ms")
    p.add_argument("--t-max", type=arg_float("t_max"), default=None, metavar="S",
                   help="longest run [s] (real time), at most 600 (default 20; with --task the file's t_max per leg)")
    p.add_argument("--target", metavar="EXE", help="a slosh-hil-target built by 'slosh codegen' "
                                                   "(default: build once into the cache)")
    p.add_argument("--peer", metavar="ADDR:PORT",
                   help="the plant's UDP address: the plant binds it, the target accepts packets from it only "
                        "(default: an ephemeral loopback port; the target binds to the first sender)")
    p.add_argument("--key-file", metavar="FILE",
                   help="shared key (every byte of FILE, 16 to 1024): all packets carry an HMAC-SHA256 tag "
                        "(docs/hil.md)")
    p.add_argument("--protocol", choices=("native", "egm"), default="native",
                   help="the wire: the HIL packets (docs/hil.md), or ABB's EGM: the plant is a simulated ABB robot "
                        "sending EgmRobot datagrams (joints in degrees) to 'slosh-egm', which answers EgmSensor "
                        "with the planned joints and speeds (docs/egm.md)")
    add_events_option(p)
    add_plan_option(p, "an emergency stop (--events, or the spill-safe stop on lost states)")
    p.add_argument("--out", required=True, metavar="FILE.h5", help="trajectory log")
    p.add_argument("--plot", metavar="DIR", help="write the latency figure and the run's figures")
    add_json_flag(p)
    declare_io(p, inputs=("params", "target", "task", "key_file", "events", "plan"), files=("out",), dirs=("plot",))
    declare_extra(p, "egm", "slosh hil --protocol egm", when=_speaks_egm)
    p.set_defaults(run=run)


def _speaks_egm(args) -> bool:
    """The run speaks EGM: its plant is a simulated ABB robot (abb-robot-client's messages)."""
    return args.protocol == "egm"


def run(args) -> CommandResult:
    import sys
    from pathlib import Path

    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil
    from slosh_toolkit.errors import InputError

    if args.target and not Path(args.target).is_file():
        raise InputError(f"--target {args.target!r} is not a file (build it with 'slosh codegen')")
    if not 1 <= args.stop_after <= 10**6:
        raise InputError(f"--stop-after must be 1..1000000 cycles, got {args.stop_after}")
    params = None
    if args.params:
        from slosh_toolkit.liquid.params_file import load_params

        params, _ = load_params(args.params)
    check_events(args)
    if args.plan:
        plan_args(args)
    common = {"drop_rate": args.drop_rate, "delay_ms": args.delay_ms, "lag": args.lag, "feedback": args.feedback,
              "stop_after": args.stop_after, "grace_us": args.grace_us, "seed": args.seed, "peer": args.peer,
              "camera": camera_from_args(args), "initial_alpha_deg": args.initial_alpha_deg,
              "protocol": getattr(args, "protocol", "native"), "events": args.events, "plan": args.plan,
              "lockstep": args.lockstep, "track": args.track}
    cfg = run_config(HILConfig, args, common)
    res = run_hil(cfg, params=params, exe=args.target, progress=sys.stderr.isatty(), key_file=args.key_file)
    res.write(args.out)
    data = res.summary()
    data["out"] = args.out
    if args.plot:
        from slosh_toolkit.codegen.hil.figures import plot_latency
        from slosh_toolkit.files.plotting import plot_simulation

        figs = [plot_latency(res, Path(args.plot) / "hil_latency.png")]
        figs += plot_simulation(res.sim_result(), args.plot)
        data["figures"] = [str(f) for f in figs]
    lim = "no limit" if not math.isfinite(cfg.alpha_lim) else f"alpha_lim {math.degrees(cfg.alpha_lim):g} deg"
    mt = data["motion_time"]
    what = args.scenario if args.task is None else f"task {Path(args.task).stem}"
    text = (f"{what}, {lim}, HIL: {data['cycles']} cycles, {data['deadline_misses']} deadline misses, "
            f"{data['lost_packets']} lost packets; compute {data['compute_us']['median']:.1f} us median "
            f"(max {data['compute_us']['max']:.1f}), round trip {data['roundtrip_us']['median']:.0f} us median "
            f"(p99 {data['roundtrip_us']['p99']:.0f}, max {data['roundtrip_us']['max']:.0f}); "
            + ("peak angle to the container's axis" if data.get("play", {}).get("max_tilt_deg", 0.0) > 0.0
               else "peak alpha") + f" {data['peak_alpha_deg']:.2f} deg, "
            + (f"motion time {mt:.3f} s" if math.isfinite(mt) else "the robot did not stop at the target")
            + events_text(data) + _play_text(data) + f"\nwritten {args.out}")
    return CommandResult(data, text)


#: [deg] a plan peaking closer than this to the run's limit is said to leave no room for a fault.
ROOM_DEG = 0.1


def _play_text(data: dict) -> str:
    p = data.get("play")
    if not p:
        return ""
    if p.get("off_start_rad", 0.0) > 0.0:
        return (f"; the plan was NOT played: the robot was {p['off_start_rad']:.3g} rad from its start (at most 0.01); "
                "it was braked to rest")
    stop = "no stop" if p["stop"] < 0 else f"stored stop {p['stop']}"
    liquid = data.get("config", {}).get("track") == "liquid"
    track = "the joints and the liquid tracked" if liquid else "the joints tracked"
    return (f"; played the plan ({track}; {stop}, at rest {p['target_rest']:.3f} s, planned {p['planned_rest']:.3f} s; "
            f"{1e3 * p['tracking_error_max']:.3g} mrad from the exact player's joints; tilt up to "
            f"{p['peak_tilt_deg']:.1f} deg, {p['end_tilt_deg']:.2f} deg at the end{margin_text(data)})")


def margin_text(data: dict) -> str:
    """The plan's own peak against the run's limit: a plan at the limit leaves the liquid no room for a
    fault (docs/hil.md, "Plan under the limit for a bound")."""
    peak, lim = data["play"].get("plan_peak_deg"), data.get("config", {}).get("alpha_lim_deg")
    if peak is None or lim is None or not math.isfinite(lim):
        return ""
    if lim - peak >= ROOM_DEG:
        return f"; the plan peaks {lim - peak:.2f} deg under the limit"
    return "; the plan peaks at the limit: no room for a fault (slosh plan --margin, docs/hil.md)"
