"""The offline frontier: for each sloshing limit, the motion time and the replayed peak angle of
the offline minimum-time plan (``slosh plan``), of TOPP-RA along the straight task-space path with
the rule of thumb ``|a_h| <= g tan(alpha_lim)`` (toolkit/planning/topp_baseline.py), and of the on-line
shaped and reactive controllers, on the thesis scenarios and a UR5 task's first leg. Every
trajectory is replayed through the same nonlinear plant; the plan's planning time is measured.

    python -m slosh_toolkit.experiments.offline_frontier --out out/offline_frontier [--quick]

(``--quick``: the quick demo's thesis-sim at 10 and 5 deg). TOPP-RA is in the extra 'bench'.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["FrontierConfig", "run", "section", "plot", "HEADING", "EXPERIMENT", "main"]

#: The title of its report section.
HEADING = "Offline minimum-time plans against TOPP-RA and the on-line controllers"


@dataclass(frozen=True)
class FrontierConfig:
    """Attributes: ``cases``: scenario names or shipped task names (a task: its first leg);
    ``limits_deg`` [deg] (inf: none); ``warm``: the planner's warm start; ``wn_error``: the
    plant's wn off the model's by this fraction in the model-error replays [-]; ``robust``:
    (case, limit [deg]) also planned robustly for wn within +-``wn_error``."""

    cases: tuple = ("thesis-sim", "thesis-exp", "ur5_pick_place")
    limits_deg: tuple = (math.inf, 15.0, 10.0, 7.0, 5.0)
    warm: str = "shaped"
    wn_error: float = 0.1
    robust: tuple = (("thesis-sim", 10.0), ("thesis-sim", 5.0))


def _case(name: str):
    """(robot, q0, qT, params, qdd_max, scenario or task path) of a case's first leg."""
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import SCENARIOS, scenario_liquid

    if name in SCENARIOS:
        sc, params = scenario_liquid(name)
        return IRB140(), sc.q0_array(), sc.qT_array(), params, np.asarray(QCQPConfig().qdd_max), None
    from slosh_toolkit.robots.task import load_task, shipped_task

    path = shipped_task(name)
    task = load_task(path)
    Q = task.joint_waypoints()
    return task.robot_model(), Q[0], Q[1], task.params(), np.asarray(task.qdd_max(), float), path


def _controller(name, params, lim, controller, task_path):
    """Motion time and peak of an on-line controller's run of the first leg, and the run (PIQP; the
    shaped controller with its mode oracle, as the command line runs it)."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import SimConfig, simulate

    f = c_controller_factory(None)
    if task_path is None:
        res = simulate(SimConfig(scenario=name, alpha_lim=lim, controller=controller, solver="piqp"), params=params,
                       controller_factory=f)
        return res.motion_time(), float(np.max(res.alpha)), res
    res = simulate(SimConfig.for_task(task_path, alpha_lim=lim, controller=controller, solver="piqp"), params=params,
                   controller_factory=f)
    t1 = res.attrs["waypoint_times"][1]
    k = int(np.searchsorted(res.t, t1 - 1e-9)) if np.isfinite(t1) else res.t.size - 1
    return float(t1), float(np.max(res.alpha[:k + 1])), res


def _model_error(robot, q0, u, params, Ts, e, key) -> dict:
    """The replayed peaks [deg] with the plant's wn at (1 - e) and (1 + e) times the model's."""
    from slosh_toolkit.planning.planner import replay_peak

    return {f"{key}_peak_wn_{tag}_deg": math.degrees(replay_peak(robot, q0, u, params, Ts, s, rest=250))
            for tag, s in (("lo", 1 - e), ("hi", 1 + e))}


def run(cfg: FrontierConfig, progress=print) -> dict:
    """One row per case and limit; the plans' replays for the figure (``_alpha``)."""
    from slosh_toolkit.planning.planner import PlanConfig, PlanError, PlanInfeasible, plan_leg, replay_peak, warm_from_run
    from slosh_toolkit.liquid.pendulum import rest_state, sloshing_angle
    from slosh_toolkit.planning.topp_baseline import toppra_leg

    rows, curves = [], {}
    for name in cfg.cases:
        robot, q0, qT, params, qdd_max, task_path = _case(name)
        for deg in cfg.limits_deg:
            lim = math.radians(deg)
            pcfg = PlanConfig(alpha_lim=lim)
            row = {"case": name, "robot": getattr(robot, "name", "robot"), "alpha_lim_deg": deg}
            sh_t, sh_peak, sh_run = _controller(name, params, lim, "shaped", task_path)
            re_t, re_peak, _ = _controller(name, params, lim, "reactive", task_path)
            mp_t, mp_peak, _ = _controller(name, params, lim, "mpc", task_path)
            warm = None
            if cfg.warm == "shaped" and math.isfinite(sh_t):
                warm = warm_from_run(sh_run, 0.0, sh_t, pcfg.intervals)
            try:
                lp = plan_leg(robot, q0, qT, rest_state(), params, qdd_max, pcfg, warm)
                row.update(plan_T=lp.T, plan_peak_deg=math.degrees(lp.peak), plan_s=lp.wall_s,
                           plan_iterations=lp.iterations)
                row.update(_model_error(robot, q0, lp.u, params, pcfg.Ts, cfg.wn_error, "plan"))
                if (name, deg) in cfg.robust:
                    e = cfg.wn_error
                    rp = plan_leg(robot, q0, qT, rest_state(), params, qdd_max,
                                  PlanConfig(alpha_lim=lim, wn_scales=(1 - e, 1.0, 1 + e)), warm)
                    row.update(robust_T=rp.T, robust_peak_deg=math.degrees(rp.peak), robust_s=rp.wall_s)
                    row.update(_model_error(robot, q0, rp.u, params, pcfg.Ts, e, "robust"))
                curves[(name, deg)] = (np.arange(lp.p.shape[0]) * pcfg.Ts, np.degrees(sloshing_angle(lp.p[:, 0], lp.p[:, 2])))
            except (PlanError, PlanInfeasible) as e:
                row.update(plan_T=math.nan, plan_peak_deg=math.nan, plan_s=math.nan, plan_error=str(e))
            tp = toppra_leg(robot, q0, qT, qdd_max, lim, params.g, pcfg.Ts)
            row.update(topp_T=tp.T, topp_peak_deg=math.degrees(replay_peak(robot, q0, tp.u, params, pcfg.Ts)),
                       shaped_T=sh_t, shaped_peak_deg=math.degrees(sh_peak),
                       reactive_T=re_t, reactive_peak_deg=math.degrees(re_peak),
                       mpc_T=mp_t, mpc_peak_deg=math.degrees(mp_peak))
            rows.append(row)
            progress(f"[frontier] {name} {deg:g} deg: plan {row['plan_T']:.3f} s ({row['plan_peak_deg']:.2f} deg, "
                     f"{row['plan_s']:.1f} s to plan), TOPP-RA {row['topp_T']:.3f} s ({row['topp_peak_deg']:.1f} deg), "
                     f"shaped {sh_t:.3f} s, reactive {re_t:.3f} s, mpc {mp_t:.3f} s")
    return {"config": asdict(cfg), "rows": rows, "_alpha": curves}


def plot(res: dict, path) -> Path:
    """Motion time against the limit for each method and case (left); the plans' replayed angle
    at each limit for the first case (right)."""
    from slosh_toolkit.files.plotting import plt, save_figure

    rows = res["rows"]
    cases = list(dict.fromkeys(r["case"] for r in rows))
    fig, axes = plt.subplots(1, len(cases) + 1, figsize=(4.2 * (len(cases) + 1), 3.6), layout="constrained")
    for ax, case in zip(axes, cases):
        rs = [r for r in rows if r["case"] == case and math.isfinite(r["alpha_lim_deg"])]
        x = [r["alpha_lim_deg"] for r in rs]
        for key, lab, st in (("plan_T", "offline plan", "o-"), ("mpc_T", "mpc (on-line)", "d-"),
                             ("shaped_T", "shaped (on-line)", "s--"),
                             ("reactive_T", "reactive (on-line)", "^:"), ("topp_T", "TOPP-RA, g tan(alpha)", "x-.")):
            ax.plot(x, [r.get(key, math.nan) for r in rs], st, label=lab, ms=4)
        ax.set_yscale("log")  # the reactive controller's hunting takes many times longer
        ax.set_xlabel("alpha_lim [deg]")
        ax.set_ylabel("motion time [s] (log)")
        ax.set_title(case, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    ax = axes[-1]
    for (case, deg), (t, a) in res["_alpha"].items():
        if case == cases[0] and math.isfinite(deg):
            ax.plot(t, a, lw=1, label=f"{deg:g} deg")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("alpha [deg] (replayed plan)")
    ax.set_title(f"{cases[0]}: the plans ride the limit", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    out = Path(path)
    save_figure(fig, out)
    return out


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section(HEADING)
    s.text("`slosh plan` solves the minimum-time motion with the nonlinear pendulum, the limit throughout and a "
           "calm arrival (1 deg), warm-started from the shaped controller's run, and replays it through the "
           "simulator's plant. TOPP-RA (the `toppra` package) gives the time-optimal motion along the straight "
           "task-space path with the engineers' rule of thumb, the container's horizontal acceleration at most "
           "g tan(alpha_lim): it ignores the liquid's dynamics, so its replay overshoots the limit (a step of "
           "acceleration tilts the pendulum up to twice the quasi-static angle, and the oscillation at the stop is "
           "free). The on-line controllers react to the liquid; the reactive and shaped ones plan one cycle ahead, the MPC "
           "(docs/mpc.md) a 1.6 s horizon of the linear pendulum every cycle. Peaks are the nonlinear "
           "plant's; time of the first leg for the task.")
    rows = []
    for r in res["rows"]:
        lim = "none" if not math.isfinite(r["alpha_lim_deg"]) else f"{r['alpha_lim_deg']:g}"

        def cell(key, digits=2):
            v, peak = r.get(key + "_T", math.nan), r.get(key + "_peak_deg", math.nan)
            if math.isnan(v):
                return "no plan" if key == "plan" else "-"
            if math.isinf(v):
                return f"never stops ({peak:.{digits}f})"
            pct = f" {100 * (v / r['plan_T'] - 1):+.0f} %" if key != "plan" and math.isfinite(r["plan_T"]) else ""
            return f"{v:.3f} ({peak:.{digits}f}){pct}"

        rows.append([r["case"], lim, cell("plan"), f"{r['plan_s']:.1f}", cell("topp", 1), cell("mpc"), cell("shaped"),
                     cell("reactive")])
    s.table(["case", "alpha_lim [deg]", "plan: time [s] (peak [deg])", "planning [s]", "TOPP-RA rule of thumb",
             "mpc (on-line)", "shaped (on-line)", "reactive (on-line)"], rows,
            "Motion time [s], replayed peak angle [deg] in parentheses, and the time against the plan's")
    e = res["config"]["wn_error"]
    mrows = []
    for r in res["rows"]:
        if "plan_peak_wn_lo_deg" not in r or not math.isfinite(r["alpha_lim_deg"]):
            continue
        rob = (f"{r['robust_T']:.3f} s ({100 * (r['robust_T'] / r['plan_T'] - 1):+.1f} %): "
               f"{r['robust_peak_wn_lo_deg']:.2f} / {r['robust_peak_deg']:.2f} / {r['robust_peak_wn_hi_deg']:.2f}"
               if "robust_T" in r else "-")
        mrows.append([r["case"], f"{r['alpha_lim_deg']:g}", f"{r['plan_T']:.3f}",
                      f"{r['plan_peak_wn_lo_deg']:.2f} / {r['plan_peak_deg']:.2f} / {r['plan_peak_wn_hi_deg']:.2f}", rob])
    s.table(["case", "alpha_lim [deg]", "plan time [s]", f"plan's peak [deg], plant wn x{1 - e:g} / x1 / x{1 + e:g}",
             "robust plan (--robust-wn): time (vs plan), peaks [deg]"], mrows,
            "Model error: the same joint motion replayed with the plant's natural frequency off the model's, and the "
            "robust plan that imposes the limit for the three liquids at once")
    s.figure(figure, "Motion time against the limit (left panels); the plans' replayed angle (right)")
    return s


EXPERIMENT = Experiment(
    name="offline_frontier", title="offline minimum-time plans against TOPP-RA and the on-line controllers",
    heading=HEADING, config=FrontierConfig(),
    quick=FrontierConfig(cases=("thesis-sim",), limits_deg=(10.0, 5.0), robust=()),
    run=lambda cfg, out, context: run(cfg, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "offline_frontier.png").name],
    section=lambda res, figures: section(res, figures[0]), summary=lambda res: res["rows"], extras=("bench",))


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out_required=True, show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
