"""``slosh egm``: the generated C controller serving ABB's EGM on UDP (docs/egm.md)."""

from __future__ import annotations

import argparse

from slosh_toolkit.commands.common import (CommandResult, add_controller_option, add_json_flag, add_run_options,
                                           declare_io)
from slosh_toolkit.limits import arg_int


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
    p.add_argument("--target", metavar="EXE", help="a slosh-egm built before (default: the cached build)")
    add_json_flag(p)
    declare_io(p, inputs=("params", "target", "task"))
    p.set_defaults(run=run, t_max=None)


def run(args) -> CommandResult:
    import json
    import signal
    import subprocess
    import sys
    import tempfile
    from dataclasses import replace
    from pathlib import Path

    from slosh_toolkit.codegen.hil.egm import EGM_TARGET, cached_egm
    from slosh_toolkit.codegen.hil.plant import HILConfig
    from slosh_toolkit.codegen.hil.session import session_setup
    from slosh_toolkit.codegen.hil.target import write_config
    from slosh_toolkit.errors import InputError

    if args.target and not Path(args.target).is_file():
        raise InputError(f"--target {args.target!r} is not a file")
    params = None
    if args.params:
        from slosh_toolkit.logs import load_params

        params, _ = load_params(args.params)
    from slosh_toolkit.commands.common import run_config

    cfg = run_config(HILConfig, args, {"stop_after": args.stop_after, "protocol": "egm"})
    robot, params, _, tcfg, _, _, _ = session_setup(cfg, params)
    tcfg = replace(tcfg, max_cycles=args.max_cycles)
    exe = Path(args.target) if args.target else cached_egm(robot)
    with tempfile.TemporaryDirectory(prefix="slosh-egm-") as tmp:
        conf = write_config(Path(tmp) / "egm.conf", tcfg)
        proc = subprocess.Popen([str(exe), "--config", str(conf), "--bind", args.bind, "--port", str(args.port)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        previous = {s: signal.signal(s, lambda n, f: proc.send_signal(n)) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            banner = proc.stdout.readline().strip()
            if banner:
                print(banner, file=sys.stderr, flush=True)
            out, err = proc.communicate()
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
    if proc.returncode != 0:
        raise InputError(f"{EGM_TARGET} stopped with exit {proc.returncode}: {(err or out).strip()[-300:]}")
    try:
        counters = json.loads(out.strip().splitlines()[-1])
    except (ValueError, IndexError):
        raise InputError(f"{EGM_TARGET} printed no counters: {(err or out).strip()[-300:]}") from None
    data = {"listening": banner.rsplit(" ", 1)[-1] if banner else None, **counters}
    text = (f"{EGM_TARGET} on {data['listening']}: {counters['received']} datagrams, {counters['accepted']} accepted, "
            f"{counters['malformed']} malformed, {counters['out_of_order']} out of order, {counters['sent']} answers")
    return CommandResult(data, text)
