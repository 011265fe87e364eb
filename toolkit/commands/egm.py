"""``slosh egm``: the generated C controller serving ABB's EGM on UDP (docs/egm.md)."""

from __future__ import annotations

import argparse

from slosh_toolkit.commands.common import (CommandResult, add_controller_option, add_json_flag, add_run_options,
                                           declare_io)
from slosh_toolkit.limits import arg_float, arg_int


def add_parser(sub) -> None:
    p = sub.add_parser(
        "egm",
        help="serve ABB's EGM from the generated C controller (a real or simulated IRB 140 connects to it)",
        description="Run the generated C controller as a process that serves EGM on UDP --port (bound to --bind, "
                    "loopback by default): each EgmRobot datagram (joint feedback in degrees, sequence number, "
                    "time) is answered to its sender with an EgmSensor (MSGTYPE_CORRECTION) carrying the next "
                    "planned joint positions [deg] and speeds [deg/s] of the controller's step, towards the "
                    "scenario's or the task's target under the spill constraint. The liquid is the target's own "
                    "model, driven by its commands from the measured joints. Malformed datagrams, out-of-order or "
                    "repeated sequence numbers, NaN or absurd joints are counted and ignored; missing feedback is "
                    "bridged by the prediction and then the spill-safe stop (docs/hil.md's rules). SIGINT or "
                    "SIGTERM prints the counters as JSON and exits 0. Units, joint order, signs and the RAPID side: "
                    "docs/egm.md.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_run_options(p, tasks=True)
    add_controller_option(p, tasks=True)
    p.add_argument("--port", type=arg_int("port"), required=True, metavar="PORT",
                   help="UDP port to serve (the robot's UCdevice remote port), 1..65535; 0 picks a free one")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="IPv4 address to bind (0.0.0.0 for every interface: the robot's network)")
    p.add_argument("--max-cycles", type=arg_int("max_cycles"), default=0, metavar="N",
                   help="stop after answering N datagrams (0: until SIGINT or SIGTERM)")
    p.add_argument("--stop-after", type=arg_int("stop_after"), default=25, metavar="N",
                   help="cycles without feedback before the spill-safe stop, 1..1000000")
    p.add_argument("--grace-us", type=arg_float("grace_us"), default=1000.0, metavar="US",
                   help="wait beyond a cycle for the robot's datagram before answering from the prediction [us]")
    p.add_argument("--feedback", choices=("model", "camera"), default="model",
                   help="the liquid the step uses: the target's own model, or its filter (docs/controller.md) fed "
                        "by a camera that sends its frames to --port as docs/hil.md's state packets with flags 4")
    from slosh_toolkit.feedback import CameraConfig

    d = CameraConfig()
    p.add_argument("--camera-noise-deg", type=arg_float("camera_noise_deg"), default=d.noise_deg, metavar="DEG",
                   help="the camera's noise per angle [deg] (the filter's measurement noise)")
    p.add_argument("--camera-kappa", type=arg_float("camera_kappa"), default=d.kappa, metavar="K",
                   help="the spill limit is lowered by K standard deviations of the estimated amplitude")
    p.add_argument("--camera-fixed-wn", action="store_true", help="the filter keeps the model's natural frequency")
    p.add_argument("--target", metavar="EXE", help="a slosh-egm built before (default: the cached build)")
    p.add_argument("--log", metavar="RUN.h5",
                   help="write every answered cycle (seq, t, the measured joints, the commanded ones, the liquid the "
                        "step used, status, compute time) to this HDF5 file at the end (docs/egm.md)")
    add_json_flag(p)
    declare_io(p, inputs=("params", "target", "task"), files=("log",))
    p.set_defaults(run=run, t_max=None)


def run(args) -> CommandResult:
    import ipaddress
    import signal
    import sys
    import tempfile
    from dataclasses import replace
    from pathlib import Path

    from slosh_toolkit.codegen.hil.egm import EGM_TARGET, cached_egm
    from slosh_toolkit.codegen.hil.plant import HILConfig
    from slosh_toolkit.codegen.hil.session import session_setup
    from slosh_toolkit.codegen.hil.target import TargetError, TargetProcess, write_config
    from slosh_toolkit.commands.common import run_config
    from slosh_toolkit.errors import InputError
    from slosh_toolkit.feedback import CameraConfig

    if args.target and not Path(args.target).is_file():
        raise InputError(f"--target {args.target!r} is not a file")
    try:
        ipaddress.IPv4Address(args.bind)
    except ValueError:
        raise InputError(f"--bind needs an IPv4 address, got {args.bind!r}") from None
    params = None
    if args.params:
        from slosh_toolkit.logs import load_params

        params, _ = load_params(args.params)
    camera = CameraConfig(noise_deg=args.camera_noise_deg, kappa=args.camera_kappa, adapt_wn=not args.camera_fixed_wn)
    feedback = "camera" if args.feedback == "camera" else "state"
    cfg = run_config(HILConfig, args, {"stop_after": args.stop_after, "grace_us": args.grace_us, "protocol": "egm",
                                       "feedback": feedback, "camera": camera})
    robot, params, _, tcfg, _, _, _ = session_setup(cfg, params)
    tcfg = replace(tcfg, max_cycles=args.max_cycles)
    exe = Path(args.target) if args.target else cached_egm(robot)
    with tempfile.TemporaryDirectory(prefix="slosh-egm-") as tmp:
        conf = write_config(Path(tmp) / "egm.conf", tcfg)
        raw = Path(tmp) / "cycles.bin"
        proc = TargetProcess(exe, conf, bind=args.bind, port=args.port, log=raw if args.log else None)
        try:
            with proc:
                listening = f"{proc.address[0]}:{proc.address[1]}"
                print(f"{EGM_TARGET} listening on {listening}", file=sys.stderr, flush=True)
                # SIGINT and SIGTERM end the target, which prints its counters (TargetProcess.stop reads them)
                previous = {sig: signal.signal(sig, lambda n, f: proc.proc.send_signal(n))
                            for sig in (signal.SIGINT, signal.SIGTERM)}
                try:
                    proc.proc.wait()
                finally:
                    for sig, handler in previous.items():
                        signal.signal(sig, handler)
        except TargetError as e:  # it did not start: the port is taken, the address is not this machine's, ...
            raise InputError(str(e)) from None
        if proc.returncode != 0 or proc.counters is None:
            raise InputError(f"{EGM_TARGET} stopped with exit {proc.returncode}: {proc.stderr.strip()[-300:]}")
        counters = proc.counters
        if args.log:
            n_cycles = write_cycle_log(raw, args.log, getattr(robot, "n_joints", 6), tcfg)
    data = {"listening": listening, **counters}
    if args.log:
        data["log"], data["log_cycles"] = args.log, n_cycles
    text = (f"{EGM_TARGET} on {data['listening']}: {counters['received']} datagrams, {counters['accepted']} accepted, "
            f"{counters['malformed']} malformed, {counters['out_of_order']} out of order, {counters['sent']} answers")
    return CommandResult(data, text)


#: The target's cycle record (slosh_hil_target.c log_cycle): name, width (n: the joints).
LOG_COLUMNS = (("seq", 1), ("t", 1), ("flags", 1), ("status", 1), ("compute_us", 1), ("q", "n"), ("qd", "n"),
               ("u", "n"), ("q_ref", "n"), ("qd_ref", "n"), ("liquid", 4))


def write_cycle_log(raw, path, n: int, tcfg) -> int:
    """The target's binary cycle records as an HDF5 file (datasets per :data:`LOG_COLUMNS`, SI units
    and radians; attributes: the configuration); returns the number of cycles."""
    import json

    import h5py
    import numpy as np

    from slosh_toolkit.layouts import for_joints
    from slosh_toolkit.outputs import atomic_output

    widths = [n if w == "n" else w for _, w in LOG_COLUMNS]
    data = np.fromfile(raw, dtype=np.float64) if raw.is_file() else np.zeros(0)
    rows = data.reshape(-1, sum(widths)) if data.size else np.zeros((0, sum(widths)))
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w") as f:
            k = 0
            for (name, _), w in zip(LOG_COLUMNS, widths):
                col = rows[:, k:k + w]
                f.create_dataset(name, data=col[:, 0] if w == 1 else col)
                k += w
            f.attrs["units"] = ("t s, q/q_ref rad, qd/qd_ref rad/s, u rad/s^2, liquid [dtheta rad, dtheta_dot rad/s, "
                                "dphi rad, dphi_dot rad/s] (the target's model), compute_us us")
            f.attrs["alpha_lim"] = float(tcfg.cfg[for_joints(n).CFG.offset("alpha_lim")])
            f.attrs["target"] = np.asarray(tcfg.target, float)
            f.attrs["config"] = json.dumps({"cfg": [float(x) for x in tcfg.cfg], "prm": [float(x) for x in tcfg.prm]})
    return int(rows.shape[0])
