"""On-line events: what each controller does when the goal changes while moving, or the robot
must stop (``--events``, docs/events.md). For each motion (thesis-sim; the UR5 task's first leg),
limit and controller: the motion without events, then a stop at ``stop_fraction`` of that
motion's time (the stop time and braking distance) and a new goal at the same time (the time to
the new goal), each with its true peak angle, for the reactive, shaped and MPC controllers (the
MPC's compute time per period beside; docs/mpc.md). The offline frontier of plan,
shaped and reactive is the offline_frontier section.

    python -m slosh_toolkit.experiments.online_frontier --out out/online_frontier [--quick]

(``--quick``: the quick demo's thesis-sim at 10 deg.)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["EventsConfig", "first_leg", "run", "section", "plot", "HEADING", "EXPERIMENT", "main"]

HEADING = "On-line events: a new goal while moving, an emergency stop"

#: A new goal [m] per motion, reachable upright from where the motion is at the event.
GOALS = {"thesis-sim": (0.45, 0.0, 0.40), "ur5_pick_place": (0.40, 0.0, 0.35)}


@dataclass(frozen=True)
class EventsConfig:
    """Attributes: ``cases`` (a scenario, or ``ur5_pick_place``: its first leg); ``limits_deg``
    [deg]; ``controllers``; ``stop_fraction`` [-]: the event's time as a fraction of the
    controller's own motion time without events; ``t_max`` [s] per run."""

    cases: tuple = ("thesis-sim", "ur5_pick_place")
    limits_deg: tuple = (10.0, 5.0)
    controllers: tuple = ("reactive", "shaped", "mpc")
    stop_fraction: float = 0.4
    t_max: float = 12.0


def first_leg(out: Path) -> Path:
    """The UR5 task's first leg as a task file of its own (pick pose to the via point)."""
    from slosh_toolkit.robots.task import shipped_task

    lines = shipped_task("ur5_pick_place").read_text().splitlines()
    head = lines[:lines.index("[[waypoints]]        # the pick pose, at rest")]
    text = "\n".join(head) + ("\n[[waypoints]]\nq_deg = [0, -90, 90, -90, -90, 0]\n"
                              "\n[[waypoints]]\nposition = [0.45, 0.20, 0.30]\n")
    path = Path(out) / "ur5_first_leg.toml"
    path.write_text(text)
    return path


def _simulate(case: str, leg: Path | None, deg: float, controller: str, t_max: float, events: Path | None = None):
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import SimConfig, simulate

    kw = {"alpha_lim": math.radians(deg), "controller": controller, "solver": "c", "t_max": t_max,
          "events": None if events is None else str(events)}
    cfg = SimConfig(scenario=case, **kw) if leg is None else SimConfig.for_task(leg, **kw)
    return simulate(cfg, controller_factory=c_controller_factory())


def run(cfg: EventsConfig, out: Path, progress=print) -> dict:
    """One row per case, limit and controller (module notes); the stop runs for the figure."""
    out = Path(out)
    rows, curves = [], {}
    for case in cfg.cases:
        leg = None if case == "thesis-sim" or case == "thesis-exp" else first_leg(out)
        for deg in cfg.limits_deg:
            for ctrl in cfg.controllers:
                base = _simulate(case, leg, deg, ctrl, cfg.t_max)
                T0 = base.motion_time()
                row = {"case": case, "alpha_lim_deg": deg, "controller": ctrl, "motion_time": T0,
                       "peak_deg": math.degrees(float(np.max(base.alpha)))}
                if "mpc_solve_ms" in base.attrs:
                    row.update(mpc_ms_median=base.attrs["mpc_solve_ms"]["median"],
                               mpc_ms_max=base.attrs["mpc_solve_ms"]["max"])
                if not math.isfinite(T0):
                    rows.append(row)
                    continue
                at = round(cfg.stop_fraction * T0, 3)
                for kind, body in (("stop", "stop = true"),
                                   ("target", f"target = [{', '.join(f'{v:g}' for v in GOALS[case])}]")):
                    ev = out / f"events_{case}_{deg:g}_{ctrl}_{kind}.toml"
                    ev.write_text(f"[[events]]\nat = {at:g}\n{body}\n")
                    res = _simulate(case, leg, deg, ctrl, cfg.t_max, ev)
                    (m,) = res.attrs["events"]
                    row.update({f"{kind}_at": m["at"], f"{kind}_after": m["reached_after"],
                                f"{kind}_peak_deg": math.degrees(float(np.max(res.alpha)))})
                    if kind == "stop":
                        row["stop_distance"] = m["distance"]
                        curves[(case, deg, ctrl)] = (res.t, np.linalg.norm(res.x[:, :3] - res.x[0, :3], axis=1),
                                                     np.degrees(res.alpha), m["at"])
                rows.append(row)
                progress(f"[events] {case} {deg:g} deg {ctrl}: motion {T0:.3f} s; stop at {at:g} s: at rest "
                         f"{row['stop_after']:.3f} s later, {1e3 * row['stop_distance']:.0f} mm; new goal reached "
                         f"{row['target_after']:.3f} s later")
    return {"config": asdict(cfg), "rows": rows, "_curves": curves}


def plot(res: dict, path) -> Path:
    """The stop runs: the distance travelled and the sloshing angle against time, per case."""
    import matplotlib.pyplot as plt

    from slosh_toolkit.files.plotting import save_figure

    C = res["_curves"]
    cases = list(dict.fromkeys(k[0] for k in C)) or ["none"]
    fig, axes = plt.subplots(2, len(cases), figsize=(5.5 * len(cases), 6), squeeze=False, sharex="col")
    for j, case in enumerate(cases):
        for (c, deg, ctrl), (t, dist, alpha, at) in C.items():
            if c != case:
                continue
            style = {"shaped": "-", "reactive": "--"}.get(ctrl, ":")
            axes[0, j].plot(t, 1e3 * dist, style, label=f"{ctrl}, {deg:g} deg")
            axes[1, j].plot(t, alpha, style, label=f"{ctrl}, {deg:g} deg")
            axes[0, j].axvline(at, color="0.6", lw=0.8)
        axes[0, j].set_title(f"{case}: an emergency stop", fontsize=9)
        axes[0, j].set_ylabel("distance from the start [mm]")
        axes[1, j].set_ylabel("sloshing angle [deg]")
        axes[1, j].set_xlabel("time [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    out = Path(path)
    save_figure(fig, out)
    return out


def _s(v: float) -> str:
    return f"{v:.3f}" if math.isfinite(v) else "not settled"


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section(HEADING)
    s.text("The controllers learn each event only when it happens (`slosh simulate --events`, docs/events.md): "
           f"a stop, or a new goal, at {res['config']['stop_fraction']:g} of the controller's own motion time. "
           "A stop brakes along the velocity at the deceleration the task limits and the liquid allow to where that "
           "braking ends; a new goal is planned from the moving state (the shaped reference with its tail's "
           "liquid-capped acceleration; the MPC replans to the new goal or to the braking point). The spill QCQP "
           "holds the limit in every run. Times from the event. The MPC's compute time per period is its two axis "
           "QPs on the C MPC's solver (called from Python); the section on the MPC in real time has CasADi's and the "
           "HIL target's (docs/mpc.md).")
    rows = []
    for r in res["rows"]:
        if "stop_after" not in r:
            rows.append([r["case"], f"{r['alpha_lim_deg']:g}", r["controller"], "does not stop", "-", "-", "-"])
            continue
        ctrl = r["controller"] + (f" ({r['mpc_ms_median']:.2f} ms median)" if "mpc_ms_median" in r else "")
        rows.append([r["case"], f"{r['alpha_lim_deg']:g}", ctrl, f"{r['motion_time']:.3f}",
                     f"{_s(r['stop_after'])} ({1e3 * r['stop_distance']:.0f} mm, {r['stop_peak_deg']:.2f} deg)",
                     f"{_s(r['target_after'])} ({r['target_peak_deg']:.2f} deg)", f"{r['stop_at']:.3f}"])
    s.table(["motion", "alpha_lim [deg]", "controller", "motion time [s]", "stop: at rest after [s] (braking, peak)",
             "new goal: reached after [s] (peak)", "event at [s]"], rows,
            "On-line events per controller (UR5: its task's first leg)")
    s.figure(figure, "The emergency stops: distance travelled (top) and sloshing angle (bottom); the event in grey")
    return s


EXPERIMENT = Experiment(
    name="online_frontier", title="on-line events: new goals and emergency stops", heading=HEADING,
    config=EventsConfig(), quick=EventsConfig(cases=("thesis-sim",), limits_deg=(10.0,)),
    run=lambda cfg, out, context: run(cfg, out, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "online_events.png").name],
    section=lambda res, figures: section(res, figures[0]), summary=lambda res: res["rows"])


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out_required=True, show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
