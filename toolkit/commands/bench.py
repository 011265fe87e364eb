"""``slosh bench``: the generated C QCQP solver against its peers on recorded instances."""

from __future__ import annotations

import argparse

from slosh_toolkit.commands.common import CommandResult, add_json_flag, arg_int, declare_extra, declare_io

#: The peers of the ``bench`` extra (Clarabel, QOCOGEN); the others come with the core install.
EXTRA_PEERS = ("clarabel", "qocogen")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="benchmark the generated C solver against ipopt, Clarabel, PIQP and QOCOGEN on recorded instances",
        description="Record QCQP instances from closed-loop runs of the thesis scenarios (alpha_lim 15, 10, 7 deg), "
                    "compute an exact reference for each (ipopt, then the active set solved exactly), and time on "
                    "the same instances: the generated C solver in a C loop and through its Python binding, CasADi's "
                    "ipopt, Clarabel (SOCP), the PIQP polygon fallback and QOCOGEN's generated C in a C loop. Times "
                    "in microseconds per solve (median, p99, max); failures; max |u - u_ref| [rad/s^2].",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--instances", type=arg_int("instances"), default=10000,
                   help="number of instances, 100..1e6 (with --task at most this many: the task's runs give what "
                        "they give)")
    p.add_argument("--repeat", type=arg_int("repeat"), default=20, help="solves per instance in the C loops, 1..10000")
    p.add_argument("--skip", nargs="*", default=[], metavar="PEER",
                   choices=("python_binding", "ipopt", "clarabel", "piqp_fallback", "qocogen"),
                   help="peers to leave out (clarabel and qocogen come with the extra 'bench': without it, "
                        "--skip clarabel qocogen)")
    p.add_argument("--controller", choices=("reactive", "shaped", "mpc"), default="shaped",
                   help="also time the whole controller step in C (task state, reference, QCQP step) for this "
                        "controller, replaying recorded runs (thesis-sim 15/10/7/5 deg, thesis-exp 7 deg); mpc: "
                        "the MPC's reference in C on DAQP (docs/mpc.md)")
    p.add_argument("--step-repeat", type=arg_int("step_repeat"), default=50, metavar="N",
                   help="replays per run in the step benchmark, 0..100000 (0: skip it)")
    p.add_argument("--task", metavar="FILE.toml",
                   help="record the instances from a task file's closed loop (its robot and container, at "
                        "alpha_lim 15, 10, 7 deg; docs/tasks.md) instead of the thesis scenarios; the step "
                        "benchmark then is skipped (it replays the thesis cell)")
    p.add_argument("--estimator-periods", type=arg_int("estimator_periods"), default=50000, metavar="N",
                   help="also time the generated C estimator (slosh_est) over N periods of a driven liquid with a "
                        "frame every 8 periods delivered 12 periods late, 0..100000 (0: skip it)")
    p.add_argument("--plot", metavar="PNG", help="write the distribution figure")
    add_json_flag(p)
    declare_io(p, inputs=("task",), files=("plot",))
    declare_extra(p, "bench", "slosh bench (its peers clarabel and qocogen)", when=_runs_extra_peers,
                  hint="or leave them out: --skip clarabel qocogen")
    p.set_defaults(run=run)


def _runs_extra_peers(args) -> bool:
    """The run times a peer of the ``bench`` extra (the default run does)."""
    return any(peer not in args.skip for peer in EXTRA_PEERS)


def run(args) -> CommandResult:
    import sys

    from slosh_toolkit.codegen.benchmark import BenchConfig, plot, public
    from slosh_toolkit.codegen.benchmark import run as run_bench

    peers = tuple(p for p in BenchConfig.peers if p not in args.skip)
    if args.task is not None:
        from slosh_toolkit.robots.task import load_task

        load_task(args.task).joint_waypoints()  # a bad task file exits 2 before anything runs
    res = run_bench(BenchConfig(instances=args.instances, repeat=args.repeat, peers=peers, task=args.task),
                    progress=sys.stderr.isatty())
    data = public(res)
    if args.plot:
        data["plot"] = str(plot(res, args.plot))
    if args.step_repeat > 0 and args.task is None:
        from slosh_toolkit.codegen.benchmark import StepBenchConfig, run_steps

        steps = run_steps(StepBenchConfig(controllers=(args.controller,), repeat=args.step_repeat),
                          progress=sys.stderr.isatty())
        data["step"] = {"controller": args.controller, **steps["controllers"][args.controller],
                        "runs": steps["runs"]}
    if args.estimator_periods > 0:
        from slosh_toolkit.codegen.est_generator import estimator_figures

        data["estimator"] = estimator_figures(max(args.estimator_periods, 100))
    lines = [f"{data['instances']} instances ({data['spill_active']} with the spill constraint active)",
             f"{'solver':16s} {'median us':>10s} {'p99 us':>10s} {'max us':>10s} {'failures':>9s} {'max|du|':>9s}"]
    for k, v in data["solvers"].items():
        if "median_us" in v:
            lines.append(f"{k:16s} {v['median_us']:10.3f} {v['p99_us']:10.3f} {v['max_us']:10.3f} {v['failures']:9d} "
                         f"{v['max_abs_diff']:9.1e}")
        else:
            lines.append(f"{k:16s} unavailable: {v.get('error', '')}")
    if "step" in data:
        st = data["step"]
        lines.append(f"whole step in C, {st['controller']} controller ({st['steps']} steps of "
                     f"{len(st['runs'])} runs): median {st['median']:.2f} us, p99 {st['p99']:.2f} us, "
                     f"max {st['max']:.2f} us; during the motions median {st['motion']['median']:.2f} us, max "
                     f"{st['motion']['max']:.2f} us")
    for mode, v in data.get("estimator", {}).items():
        lines.append(f"estimator in C, {mode}: predict median {v['predict']['median_ns'] / 1000:.2f} us (max "
                     f"{v['predict']['max_ns'] / 1000:.2f}), a frame 12 periods late median "
                     f"{v['measure']['median_ns'] / 1000:.2f} us (max {v['measure']['max_ns'] / 1000:.2f})")
    return CommandResult(data, "\n".join(lines))
