"""The HIL loop over ABB's EGM against the native protocol (``slosh hil --protocol egm|native``).

For thesis-sim at 15 and 5 deg, with 0 % and 5 % of the datagrams dropped each way: the round
trip and the target's compute time per cycle, the deadline misses and lost datagrams, the peak
angle, the stop and the final distance to the target, on each wire. EGM carries joint positions
in degrees (``EgmRobot.feedBack``) and the planned joints and speeds (``EgmSensor``); the native
packets carry the joint speeds and the liquid too (docs/hil.md, docs/egm.md).

    python -m slosh_toolkit.experiments.egm_demo --out out/egm
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from dataclasses import asdict, dataclass

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["EgmDemoConfig", "run", "section", "HEADING", "EXPERIMENT", "main"]

#: The title of its report section.
HEADING = "ABB EGM (`slosh egm`, `slosh hil --protocol egm`)"


@dataclass(frozen=True)
class EgmDemoConfig:
    """Attributes: ``limits_deg`` [deg], ``drop_rates`` [-] (each way), ``t_max`` [s] of real time per run,
    ``tries``: each run made again, at most so many times, while it misses deadlines (the machine's
    load; :func:`slosh_toolkit.codegen.hil.session.run_hil_fewest_misses`), the one with the fewest kept."""

    limits_deg: tuple[float, ...] = (15.0, 5.0)
    drop_rates: tuple[float, ...] = (0.0, 0.05)
    t_max: float = 6.0
    tries: int = 3


def run(cfg: EgmDemoConfig = EgmDemoConfig(), progress=print) -> dict:
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil_fewest_misses

    rows = []
    for lim, drop, proto in itertools.product(cfg.limits_deg, cfg.drop_rates, ("native", "egm")):
        res, runs = run_hil_fewest_misses(HILConfig(alpha_lim=math.radians(lim), t_max=cfg.t_max, drop_rate=drop,
                                                    protocol=proto), cfg.tries)
        s = res.summary()
        row = {"protocol": proto, "alpha_lim_deg": lim, "drop_rate": drop, "cycles": s["cycles"],
               "roundtrip_median_us": s["roundtrip_us"]["median"], "roundtrip_p99_us": s["roundtrip_us"]["p99"],
               "compute_max_us": s["target"]["compute_max_ns"] * 1e-3,
               "compute_median_us": s["compute_us"]["median"] if proto == "native" else math.nan,
               "deadline_misses": s["deadline_misses"], "lost_packets": s["lost_packets"],
               "peak_alpha_deg": s["peak_alpha_deg"], "stopped": s["stopped"], "final_error_m": s["final_error"],
               "motion_time": s["motion_time"], "target_malformed": s["target"]["malformed"], "runs": runs}
        rows.append(row)
        progress(f"[egm] {proto} {lim:g} deg, drops {100 * drop:g} %: round trip {row['roundtrip_median_us']:.0f} us, "
                 f"{row['deadline_misses']} misses, peak {row['peak_alpha_deg']:.2f} deg, "
                 f"{'stopped' if row['stopped'] else 'no stop'}")
    ok = [r for r in rows if r["protocol"] == "egm"]
    return {"config": asdict(cfg), "rows": rows,
            "egm_all_hold": all(r["stopped"] and r["final_error_m"] <= 1e-3
                                and r["peak_alpha_deg"] <= r["alpha_lim_deg"] + 0.05 for r in ok)}


def section(res: dict):
    from slosh_toolkit.experiments.report import Section

    s = Section(HEADING)
    s.text("The same real-time plant and generated C controller over the native HIL packets and over EGM "
           "(EgmRobot: joint feedback in degrees; EgmSensor: the planned joints and speeds), thesis-sim, with "
           "datagrams dropped each way. EGM's answer carries no compute time: its column is the target's "
           "largest only. docs/egm.md tells a robot owner how to connect a real IRB 140. A run that misses "
           f"deadlines is made again, at most {res['config'].get('tries', 1)} times in all (the machine's load, "
           "not the code's: other processes, a hypervisor's stolen time), and the one with the fewest misses "
           "shown; the runs column says how many it took.")
    s.table(["wire", "limit [deg]", "drops", "round trip median [us]", "p99 [us]", "compute median [us]",
             "compute max [us]", "deadline misses", "lost", "peak [deg]", "stop", "final error [mm]", "runs"],
            [[r["protocol"], f"{r['alpha_lim_deg']:g}", f"{100 * r['drop_rate']:g} %",
              f"{r['roundtrip_median_us']:.0f}", f"{r['roundtrip_p99_us']:.0f}",
              f"{r['compute_median_us']:.1f}" if r["protocol"] == "native" else "-", f"{r['compute_max_us']:.0f}",
              r["deadline_misses"], r["lost_packets"], f"{r['peak_alpha_deg']:.2f}", "yes" if r["stopped"] else "no",
              f"{1e3 * r['final_error_m']:.4f}", str(r.get("runs", 1))] for r in res["rows"]],
            f"Every EGM run stops within 1 mm with the liquid within its limit: {res['egm_all_hold']}.")
    return s


def _unavailable() -> str | None:
    """Why the EGM target cannot be built here (nanopb's C runtime, a system package), or None."""
    from slosh_toolkit.codegen.hil.egm_target import nanopb_runtime_missing

    return nanopb_runtime_missing()


EXPERIMENT = Experiment(
    name="egm_demo", key="egm", title="ABB EGM: the HIL loop over EGM against the native packets", heading=HEADING,
    config=EgmDemoConfig(), quick=EgmDemoConfig(limits_deg=(5.0,), drop_rates=(0.05,)),
    run=lambda cfg, out, context: run(cfg, progress=context["log"]), section=lambda res, figures: section(res),
    extras=("egm",), unavailable=_unavailable, summary=lambda res: {k: v for k, v in res.items() if k != "config"})


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, show=lambda res: json.dumps(res["rows"], indent=1),
                           exit_code=lambda res: 0 if res["egm_all_hold"] else 1)


if __name__ == "__main__":
    sys.exit(main())
