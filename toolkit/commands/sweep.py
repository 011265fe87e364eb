"""``slosh sweep``: many runs of one job over the product of axes, local or on a Dask cluster."""

from __future__ import annotations

import argparse

from slosh_toolkit.commands.common import CommandResult, add_json_flag, declare_extra, declare_io
from slosh_toolkit.files.limits import arg_int


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a job over the product of a spec's axes (local processes or a Dask cluster), or summarise one",
        description="Run the job of SPEC.toml (simulate, predict or plan) for every point of the product of its "
                    "axes, one row per run (its inputs; peak angle, peak wall height, motion time, stop, status and "
                    "error text) in a Parquet file, with a progress bar. Rows stream to OUT.parts/ as they "
                    "complete; an interrupted sweep continues with --resume without redoing finished rows; a run "
                    "that fails records its error and the sweep goes on; the rows do not depend on the number or "
                    "order of the workers. With --summary RESULTS.parquet: the tables per axis and, with --plot, "
                    "the maps. Spec format and examples: docs/sweep.md.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("spec", metavar="SPEC.toml", nargs="?", help="the sweep's spec (TOML)")
    p.add_argument("--out", metavar="RESULTS.parquet", help="the rows (Parquet); OUT.meta.json gets the throughput")
    p.add_argument("--scheduler", default="local", metavar="WHERE",
                   help="'local' (a LocalCluster of --workers processes), 'serial' (this process, no Dask) or an "
                        "existing scheduler's address tcp://HOST:PORT")
    p.add_argument("--workers", type=arg_int("workers"), default=2, metavar="N",
                   help="worker processes of the local cluster, 1..256")
    p.add_argument("--resume", action="store_true", help="continue the sweep whose rows are in --out")
    p.add_argument("--summary", metavar="RESULTS.parquet", help="summarise a finished sweep instead of running one")
    p.add_argument("--plot", metavar="DIR", help="with --summary (or after a sweep): write the maps here")
    add_json_flag(p)
    declare_io(p, inputs=("spec", "summary"), files=("out",), dirs=("plot",))
    declare_extra(p, "sweep", "slosh sweep")  # Dask runs it, pyarrow writes and reads the rows (--summary too)
    p.set_defaults(run=run)


def run(args) -> CommandResult:
    from slosh_toolkit.errors import InputError
    from slosh_toolkit.sweeps.summary import load_results, plot_summary, summarize, text_table

    if args.summary is not None:
        if args.spec is not None or args.out is not None:
            raise InputError("--summary reads a finished sweep: give it without SPEC.toml and --out")
        rows = load_results(args.summary)
        data = summarize(rows)
        text = text_table(data)
        if args.plot:
            data["plots"] = plot_summary(rows, args.plot)
            text += "\nwritten " + ", ".join(data["plots"])
        return CommandResult(data, text)
    if args.spec is None or args.out is None:
        raise InputError("give SPEC.toml and --out RESULTS.parquet (or --summary RESULTS.parquet)")
    from slosh_toolkit.sweeps.engine import run_sweep
    from slosh_toolkit.sweeps.spec import load_spec

    spec = load_spec(args.spec)
    try:
        from slosh_toolkit.codegen.c_engine import SWEEP_SIMULATORS  # solver = "c", engine = "c"

        res = run_sweep(spec, args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                        progress=not args.json, sims=SWEEP_SIMULATORS)
    except KeyboardInterrupt:  # SIGINT, SIGTERM: the rows so far stay in the journal, for --resume
        import sys
        from pathlib import Path

        from slosh_toolkit.sweeps.engine import parts_dir

        if parts_dir(Path(args.out)).is_dir():
            print(f"slosh sweep: the rows finished so far are kept in {str(parts_dir(Path(args.out)))!r}: "
                  "--resume continues the sweep", file=sys.stderr)
        raise
    data = dict(res)
    text = (f"{res['rows']} rows in {args.out} ({res['new_rows']} new, {res['resumed_rows']} resumed, "
            f"{res['errors']} failed); {res['runs_per_s']:.3g} runs/s on {args.scheduler}"
            + (f" with {args.workers} workers" if args.scheduler == "local" else ""))
    if args.plot:
        rows = load_results(args.out)
        data["plots"] = plot_summary(rows, args.plot)
        text += "\nwritten " + ", ".join(data["plots"])
    return CommandResult(data, text)
