"""Hardware in the loop: ``slosh-hil-target`` (the generated controller as a C process) against
the real-time plant over UDP, nominal and with faults; the table and the latency figures of the
report.

    python -m slosh_toolkit.experiments.hil_demo --out out/hil
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment, Option
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["HILDemoConfig", "run", "section", "public", "EXPERIMENT", "main"]


@dataclass(frozen=True)
class HILDemoConfig:
    """Attributes: ``scenario``; ``cases``: (name, drop rate [-], delay [ms], axis lag [s],
    controller, alpha_lim [deg], liquid feedback, initial sloshing [deg]) of each run (the last two
    may be left out: ``state``, 0); ``t_max`` [s] per run; ``seed`` of the drops; ``lockstep``: the first
    case again in lockstep (``slosh hil --lockstep``, docs/hil.md), compared with its real-time run
    (when that case has no drops or delay)."""

    scenario: str = "thesis-sim"
    cases: tuple = field(default=(("nominal", 0.0, 0.0, 0.0, "reactive", 15.0),
                                  ("5 % drops", 0.05, 0.0, 0.0, "reactive", 15.0),
                                  ("1 ms delay each way", 0.0, 1.0, 0.0, "reactive", 15.0),
                                  ("4 ms axis lag", 0.0, 0.0, 0.004, "reactive", 15.0),
                                  ("shaped controller at 5 deg, 5 % drops", 0.05, 0.0, 0.0, "shaped", 5.0),
                                  ("camera feedback at 7 deg, 6 deg initial sloshing", 0.0, 0.0, 0.0, "shaped", 7.0,
                                   "camera", 6.0)))
    t_max: float = 12.0
    seed: int = 0
    lockstep: bool = True


def _slug(name: str) -> str:
    import re

    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


def run(cfg: HILDemoConfig, out: Path, progress: bool = False) -> dict:
    """Run every case; writes ``hil_<case>.h5`` and ``hil_latency_<case>.png`` into ``out``."""
    from slosh_toolkit.codegen.hil.figures import plot_latency
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, first = [], None
    cases = list(cfg.cases)
    twin = cfg.lockstep and bool(cases) and cases[0][1] == 0 and cases[0][2] == 0  # lockstep takes no drops, delays
    if twin:
        cases.append((f"{cases[0][0]}, lockstep", *cases[0][1:]))
    for i, (name, drop, delay, lag, ctrl, lim, *liquid) in enumerate(cases):
        feedback = liquid[0] if liquid else "state"
        initial = liquid[1] if len(liquid) > 1 else 0.0
        hc = HILConfig(scenario=cfg.scenario, alpha_lim=math.radians(lim), t_max=cfg.t_max, drop_rate=drop,
                       delay_ms=delay, lag=lag, seed=cfg.seed, controller=ctrl, feedback=feedback,
                       initial_alpha_deg=initial, lockstep=twin and i == len(cfg.cases))
        t_wall = time.perf_counter()
        res = run_hil(hc, progress=progress)
        t_wall = time.perf_counter() - t_wall
        first = first or res  # the first case's run, for its lockstep twin
        slug = _slug(name)
        res.write(out / f"hil_{slug}.h5")
        fig = plot_latency(res, out / f"hil_latency_{slug}.png",
                           title=f"HIL {cfg.scenario}, alpha_lim {lim:g} deg: {name}")
        s = res.summary()
        s.pop("config")
        rows.append({"case": name, "controller": ctrl, "alpha_lim_deg": lim, "figure": fig.name, "feedback": feedback,
                     "frames_applied": res.target_counters.get("frames_applied", 0), "wall_s": t_wall, **s})
    out_res = {"config": asdict(cfg), "cases": rows}
    if twin:
        out_res["lockstep"] = _lockstep_twin(first, res, rows[0], rows[-1])
    return out_res


def _lockstep_twin(rt, ls, rt_row: dict, ls_row: dict) -> dict:
    """The first case's real-time run against its lockstep twin: the largest joint difference over
    their common cycles [rad], the real-time run's misses, both wall times [s]."""
    n = min(rt.run.q.shape[0], ls.run.q.shape[0])
    dq = float(np.max(np.abs(rt.run.q[:n] - ls.run.q[:n]))) if n else math.nan
    return {"case": rt_row["case"], "max_dq_rad": dq, "realtime_misses": rt_row["deadline_misses"],
            "lockstep_misses": ls_row["deadline_misses"], "realtime_wall_s": rt_row["wall_s"],
            "lockstep_wall_s": ls_row["wall_s"]}


def public(res: dict) -> dict:
    keep = ("case", "controller", "alpha_lim_deg", "cycles", "deadline_misses", "lost_packets", "compute_us",
            "roundtrip_us", "peak_alpha_deg", "motion_time", "stopped", "within_limit", "extrapolated_commands", "reused_commands")
    d = {"config": res["config"], "cases": [{k: r[k] for k in keep} for r in res["cases"]]}
    if "lockstep" in res:
        d["lockstep"] = res["lockstep"]
    return d


def section(res: dict):
    from slosh_toolkit.experiments.report import Section

    c = res["config"]
    s = Section("Hardware in the loop: the generated controller as a real-time process")
    s.text(f"`slosh hil`: `slosh-hil-target` (C99: the generated step, the C trajectory generator that reproduces "
           f"ruckig bit for bit, UDP on loopback; docs/hil.md) answers a state packet every 4 ms from the Python "
           f"plant, which runs on a `perf_counter` schedule on the other core of this 2-core machine. "
           f"{c['scenario']}. A deadline miss is a command that arrives "
           f"after its 4 ms slot; lost packets count both directions (the injected drops included); the "
           f"target answers a missing state from its own prediction, the plant reuses the last command when "
           f"none arrives.")
    rows = []
    for r in res["cases"]:
        cu, rt = r["compute_us"], r["roundtrip_us"]
        rows.append([r["case"], r["controller"], f"{r['alpha_lim_deg']:g}", r["cycles"], r["deadline_misses"],
                     r["lost_packets"],
                     r["extrapolated_commands"], r["reused_commands"],
                     f"{cu['median']:.1f} / {cu['p99']:.1f} / {cu['max']:.1f}",
                     f"{rt['median']:.0f} / {rt['p99']:.0f} / {rt['max']:.0f}", f"{r['peak_alpha_deg']:.2f}",
                     f"{r['motion_time']:.3f}" if math.isfinite(r["motion_time"]) else "not stopped"])
    s.table(["case", "controller", "alpha_lim [deg]", "cycles", "deadline misses", "lost packets",
             "answered from prediction", "last command reused",
             "compute [us] median / p99 / max", "round trip [us] median / p99 / max", "peak alpha [deg]",
             "motion time [s]"], rows,
            "Each run lasts until the container has been within 1 mm of the target at rest for 2 s.")
    s.text("The round trip includes the injected delay and, for states answered from the prediction, the target's "
           "grace period (1 ms). The controller assumes that the robot executes its commands: with a first-order "
           "axis lag of a few milliseconds it still stops within the limit, at a 10 ms lag it does not (the deadbeat "
           "orientation law and the one-step spill bound act on a motion the robot no longer follows). With camera "
           "feedback the plant sends camera frames (30 Hz, 50 ms old, 0.7 deg noise, 3 % lost) instead of the "
           "liquid's state, and the target's generated Kalman filter (slosh_est) estimates the liquid, which starts "
           "sloshing unknown to its model; the robot waits at rest until the estimate has settled (part of the "
           "motion time) and the spill limit is lowered by the estimate's uncertainty.")
    if "lockstep" in res:
        ls = res["lockstep"]
        s.text(f"The last row is the first case again in lockstep (`slosh hil --lockstep`, docs/hil.md): the loop "
               f"paced by its packets instead of the clock, the plant waiting for each command and the target for "
               f"each state, so a loaded machine cannot make it miss a deadline. It took {ls['lockstep_wall_s']:.2f} s "
               f"of wall time against {ls['realtime_wall_s']:.2f} s in real time, with {ls['lockstep_misses']} "
               f"deadline misses against {ls['realtime_misses']}; its joints differ from the real-time run's by at "
               f"most {ls['max_dq_rad']:.1e} rad. The tests that compare "
               f"the target with the simulation to the cycle run in lockstep.")
    for r in res["cases"]:
        s.figure(r["figure"], f"Latency per cycle and the sloshing angle, {r['case']}")
    return s


EXPERIMENT = Experiment(
    name="hil_demo", key="hil", title="hardware in the loop: slosh-hil-target over UDP, nominal and with faults",
    config=HILDemoConfig(), quick=HILDemoConfig(cases=HILDemoConfig.cases[:2]),
    run=lambda cfg, out, context: run(cfg, out, progress=context.get("options") is None and sys.stderr.isatty()),
    section=lambda res, figures: section(res), summary=public)


def _alpha_lim(cfg: HILDemoConfig, lim: float) -> HILDemoConfig:
    """The limit of the reactive controller's cases [deg]."""
    return replace(cfg, cases=tuple((*c[:5], lim if c[4] == "reactive" else c[5], *c[6:]) for c in cfg.cases))


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out="out/hil", results=None, options=(
        Option("--alpha-lim", "alpha_lim", "limit of the reactive controller's cases [deg] (default: 15)",
               apply=_alpha_lim),
        Option("--scenario", "scenario", "thesis-sim or thesis-exp", str)))


if __name__ == "__main__":
    raise SystemExit(main())
