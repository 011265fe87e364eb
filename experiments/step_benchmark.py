"""The report's section on the time per controller step in C, reactive and shaped.

The benchmark is library code (:func:`slosh_toolkit.codegen.benchmark.run_steps`, ``slosh bench
--controller``); this script writes the report's section and reproduces its table::

    python -m experiments.step_benchmark --controller shaped
"""

from __future__ import annotations

import argparse
from pathlib import Path

from slosh_toolkit.codegen.benchmark import StepBenchConfig, run_steps

__all__ = ["StepBenchConfig", "run", "section", "main"]


def run(cfg: StepBenchConfig, workdir: str | Path | None = None, progress: bool = False) -> dict:
    """:func:`slosh_toolkit.codegen.benchmark.run_steps`."""
    return run_steps(cfg, workdir=workdir, progress=progress)


def section(res: dict):
    from experiments.report import Section

    s = Section("Time per controller step in C: reactive and shaped")
    s.text("The whole real-time step as the HIL target runs it (task state from the generated CasADi Function, "
           "the reference of `slosh_ref.c`, `slosh_ctrl_step`), replayed in C on the joint states of recorded "
           f"closed-loop runs, {res['config']['repeat']} replays; per step the minimum over the replays "
           "(`python -m experiments.step_benchmark`, `slosh bench --controller`). The command equals the recorded "
           "run's (max |du| column).")
    rows = [[r["controller"], r["scenario"], f"{r['alpha_lim_deg']:g}", r["mode"], r["steps"],
             f"{r['median']:.2f}", f"{r['p99']:.2f}", f"{r['max']:.2f}", f"{r['max_abs_du']:.1e}"]
            for r in res["runs"]]
    s.table(["controller", "scenario", "alpha_lim [deg]", "mode", "steps", "median [us]", "p99 [us]", "max [us]",
             "max abs du [rad/s^2]"], rows)
    c = res["controllers"]
    s.text("All steps: " + "; ".join(f"{k} {v['median']:.2f} us median, {v['p99']:.2f} us p99, {v['max']:.2f} us max"
                                     for k, v in c.items())
           + ". The 4 ms period leaves more than 99 % of the cycle free; the slow runs are those whose spill "
             "constraint is infeasible for long (the reactive controller hunting at 7 deg: interior-point solves).")
    return s


def main(argv=None) -> int:
    import json
    import sys

    ap = argparse.ArgumentParser(prog="python -m experiments.step_benchmark", description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=("reactive", "shaped", "both"), default="both")
    ap.add_argument("--repeat", type=int, default=StepBenchConfig.repeat)
    a = ap.parse_args(argv)
    ctrls = ("reactive", "shaped") if a.controller == "both" else (a.controller,)
    res = run(StepBenchConfig(controllers=ctrls, repeat=a.repeat), progress=sys.stderr.isatty())
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
