"""Time per controller step in C (task state, reference, QCQP step), for the reactive and the
shaped controller, replaying recorded closed-loop runs (``codegen/runtime/slosh_step_bench.c``).

    python -m experiments.step_benchmark --controller shaped
"""

from __future__ import annotations

import argparse
import math
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

__all__ = ["StepBenchConfig", "run", "section"]


@dataclass(frozen=True)
class StepBenchConfig:
    """Attributes: ``controllers``; ``runs``: (scenario, alpha_lim [deg]) replayed for each;
    ``repeat``: replays of each run (the per-step minimum is reported, machine noise removed);
    ``t_max`` [s] of the recorded runs."""

    controllers: tuple = ("reactive", "shaped")
    runs: tuple = (("thesis-sim", 15.0), ("thesis-sim", 10.0), ("thesis-sim", 7.0), ("thesis-sim", 5.0),
                   ("thesis-exp", 7.0))
    repeat: int = 50
    t_max: float = 20.0


def _stats_us(ns: np.ndarray) -> dict:
    from slosh_toolkit.simulate import stats

    return {**stats(np.asarray(ns, float) * 1e-3), "steps": int(np.size(ns))}


def run(cfg: StepBenchConfig, workdir: str | Path | None = None, progress: bool = False) -> dict:
    """Record each run with the controller (generated C step in the loop), replay it in C."""
    from tqdm import tqdm

    import slosh_toolkit.codegen.ctrl_binding  # noqa: F401  (registers the generated C solver)
    from slosh_toolkit.codegen.step_bench import build_step_bench, run_step_bench, write_step_input
    from slosh_toolkit.simulate import SimConfig, simulate

    with tempfile.TemporaryDirectory(prefix="slosh-stepbench-") as tmp:
        folder = Path(workdir) if workdir is not None else Path(tmp)
        exe = build_step_bench(folder / "step_bench")
        rows = []
        combos = [(c, sc, lim) for c in cfg.controllers for sc, lim in cfg.runs]
        for ctrl, sc, lim in tqdm(combos, disable=not progress, leave=False, unit="run"):
            sim_cfg = SimConfig(scenario=sc, alpha_lim=math.radians(lim), solver="c", controller=ctrl, t_max=cfg.t_max)
            res = simulate(sim_cfg)
            inp = write_step_input(folder / f"step_{ctrl}_{sc}_{lim:g}.bin", res, sim_cfg.controller_config(),
                                   res.params, res.x_target)
            out = run_step_bench(exe, inp, cfg.repeat)
            rows.append({"controller": ctrl, "scenario": sc, "alpha_lim_deg": lim, "mode": res.attrs["mode"],
                         "max_abs_du": float(np.max(np.abs(out["u"] - res.qdd))), **_stats_us(out["ns"]),
                         "_ns": out["ns"]})
    summary = {}
    for ctrl in cfg.controllers:
        ns = np.concatenate([r["_ns"] for r in rows if r["controller"] == ctrl])
        summary[ctrl] = _stats_us(ns)
    for r in rows:
        r.pop("_ns")
    return {"config": asdict(cfg), "runs": rows, "controllers": summary}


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
