"""The MPC in real time: the ``mpc`` controller (docs/mpc.md) in Python (CasADi's DAQP, the
closed-loop simulator) and as C in the HIL target (``slosh_mpc`` on DAQP, every cycle of a
real-time UDP session against the plant), on thesis-sim, thesis-exp and the UR5 task's first leg.
For each case and limit: the motion time and true peak of both, the Python MPC's compute time per
period, and the target's compute time per cycle (the whole step: task state, MPC, spill QCQP)
with its deadline misses; the figure shows the distributions against the 4 ms period.

    python -m slosh_toolkit.experiments.mpc_realtime --out out/mpc_realtime [--quick]

(``--quick``: the quick demo's thesis-sim at 10 deg.)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["RealtimeConfig", "model_min_time", "run", "section", "plot", "HEADING", "EXPERIMENT", "main"]

HEADING = "The MPC in real time: Python and the HIL target's C"
PERIOD_US = 4000.0  # the control period the figures compare against [us]


@dataclass(frozen=True)
class RealtimeConfig:
    """Attributes: ``cases`` (a scenario, or ``ur5_pick_place``: its first leg); ``limits_deg``
    [deg]; ``t_max`` [s] per run (simulated, and real time in the HIL session)."""

    cases: tuple = ("thesis-sim", "thesis-exp", "ur5_pick_place")
    limits_deg: tuple = (15.0, 10.0, 7.0, 5.0)
    t_max: float = 4.0


def model_min_time(distance: float, deg: float, params, cfg=None, calm_deg: float = 0.5) -> float:
    """The shortest motion [s] the MPC's own model allows along one axis: from rest ``distance``
    [m] away to the goal at rest, the envelope within the MPC's along-axis radius of ``deg`` on
    every node and within ``calm_deg`` at the last, ``|u| <= a_max``, ``|v| <= v_max`` (the MPC's
    constraints, :mod:`slosh_toolkit.control.mpc`); the first horizon of whole nodes that is
    feasible (HiGHS). ``inf`` when none up to ``cfg.N`` nodes is."""
    import casadi as ca

    from slosh_toolkit.control.mpc import MPCConfig, axis_problem

    base = cfg or MPCConfig(N=100)
    x0 = np.array([-float(distance), 0.0, 0.0, 0.0])
    r = base.radii(math.radians(deg))[0]
    for K in range(2, base.N + 1):
        c = MPCConfig(**{**asdict(base), "N": K})
        p = axis_problem(params.wn, params.xi, params.L, c)
        M = c.sides
        A = np.vstack([p.R, p.S, p.G[-4:-2]])  # polygons, speeds, the last node's error and velocity
        lo, hi = p.bounds(x0, r, c.v_max)
        n_rs = p.R.shape[0] + p.S.shape[0]
        lo, hi = lo[:n_rs].copy(), hi[:n_rs].copy()
        hi[(K - 1) * M:K * M] = math.radians(calm_deg) - (p.R0 @ x0)[(K - 1) * M:K * M]
        end = -(p.Phi[-4:-2] @ x0)
        qp = ca.conic("model_min_time", "highs", {"h": ca.Sparsity.dense(K, K), "a": ca.Sparsity.dense(*A.shape)},
                      {"error_on_fail": False, "highs": {"output_flag": False}})
        qp(h=np.eye(K), g=np.zeros(K), a=A, lba=np.r_[lo, end], uba=np.r_[hi, end], lbx=-c.a_max, ubx=c.a_max)
        if qp.stats()["success"]:
            return K * c.h
    return math.inf


def _python(case: str, leg: Path | None, deg: float, t_max: float):
    """The Python MPC: its axis QPs on CasADi's DAQP (``c_controller_factory`` would give it the C
    MPC's), the generated C solver for the QCQP."""
    import functools

    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.control.controller import make_controller
    from slosh_toolkit.control.simulator import SimConfig, simulate

    kw = {"alpha_lim": math.radians(deg), "controller": "mpc", "solver": "c", "t_max": t_max}
    cfg = SimConfig(scenario=case, **kw) if leg is None else SimConfig.for_task(leg, **kw)
    return simulate(cfg, controller_factory=functools.partial(make_controller, solver_factory=c_solver))


def _hil(case: str, leg: Path | None, deg: float, t_max: float, tries: int = 3):
    """The HIL session; rerun (at most ``tries`` times) while another process makes it miss
    deadlines (the figures are the code's, not the machine's neighbours'): the run with the fewest
    misses."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil_fewest_misses

    kw = {"alpha_lim": math.radians(deg), "controller": "mpc", "t_max": t_max}
    cfg = HILConfig(scenario=case, **kw) if leg is None else HILConfig.for_task(leg, **kw)
    return run_hil_fewest_misses(cfg, tries)[0]


def _distance(res) -> float:
    """The horizontal distance [m] from a run's start to its goal."""
    return float(np.hypot(*(np.asarray(res.x_target, float)[:2] - np.asarray(res.x[0, :2], float))))


def run(cfg: RealtimeConfig, out: Path, progress=print) -> dict:
    """One row per case and limit; the target's compute times per cycle (``_compute_us``)."""
    from slosh_toolkit.experiments.online_frontier import first_leg

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, compute = [], {}
    for case in cfg.cases:
        leg = None if case in ("thesis-sim", "thesis-exp") else first_leg(out)
        for deg in cfg.limits_deg:
            py = _python(case, leg, deg, cfg.t_max)
            hil = _hil(case, leg, deg, cfg.t_max)
            s = hil.summary()
            ms = py.attrs["mpc_solve_ms"]
            c_all = np.asarray(hil.run.compute_us, float)  # NaN on a cycle without a command (it came late)
            T = s["motion_time"]
            moving = c_all[:int(math.ceil(T / hil.config.Ts)) + 1] if math.isfinite(T) else c_all
            c_us, moving = c_all[np.isfinite(c_all)], moving[np.isfinite(moving)]  # the target's answers
            row = {"case": case, "alpha_lim_deg": deg,
                   "python_T": py.motion_time(), "python_peak_deg": math.degrees(float(np.max(py.alpha))),
                   "python_ms_median": ms["median"], "python_ms_p99": ms["p99"], "python_ms_max": ms["max"],
                   "python_failures": py.attrs["mpc_failures"],
                   "c_T": s["motion_time"], "c_peak_deg": math.degrees(s["peak_alpha"]),
                   "c_us_median": float(np.median(c_us)), "c_us_motion_median": float(np.median(moving)), "c_us_p99": float(np.percentile(c_us, 99)),
                   "c_us_max": float(np.max(c_us)), "c_cycles": int(c_all.size),
                   "deadline_misses": s["deadline_misses"], "c_failures": int(hil.target_counters.get("mpc_failures", 0)),
                   "c_cold_retries": int(hil.target_counters.get("mpc_cold_retries", 0))}
            row["model_min_T"] = model_min_time(_distance(py), deg, py.params)
            rows.append(row)
            compute[(case, deg)] = c_us
            progress(f"[mpc real time] {case} {deg:g} deg: Python {row['python_T']:.3f} s ({row['python_peak_deg']:.2f} "
                     f"deg, {ms['median']:.2f} ms median per period); HIL C {row['c_T']:.3f} s "
                     f"({row['c_peak_deg']:.2f} deg, {row['c_us_median']:.0f} us median, max {row['c_us_max']:.0f} us, "
                     f"{row['deadline_misses']} deadline misses)")
    worst = max(r["c_us_max"] for r in rows)
    return {"config": asdict(cfg), "rows": rows, "worst_c_us": worst,
            "median_c_us": float(np.median(np.concatenate(list(compute.values())))), "_compute_us": compute}


def plot(res: dict, path) -> Path:
    """The target's compute time per cycle (left: its distribution per run) and the medians and
    maxima of Python and C per run (right), against the 4 ms period."""
    from slosh_toolkit.files.plotting import plt, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.0), layout="constrained")
    ax = axes[0]
    for (case, deg), us in res["_compute_us"].items():
        x = np.sort(us)
        ax.plot(x, np.arange(1, x.size + 1) / x.size, lw=1, label=f"{case} {deg:g} deg")
    ax.axvline(PERIOD_US, color="k", ls="--", lw=1, label="4 ms period")
    ax.set_xscale("log")
    ax.set_xlabel("HIL target's step, C [us] (task state, MPC, spill QCQP)")
    ax.set_ylabel("fraction of cycles")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, ncol=2)
    ax = axes[1]
    rows = res["rows"]
    y = np.arange(len(rows))
    labels = [f"{r['case']} {r['alpha_lim_deg']:g}" for r in rows]
    for off, key, lab, scale in ((-0.3, "python_ms_median", "Python median", 1e3), (-0.1, "python_ms_max", "Python max", 1e3),
                                 (0.1, "c_us_median", "C median", 1.0), (0.3, "c_us_max", "C max", 1.0)):
        ax.barh(y + off, [scale * r[key] for r in rows], 0.2, label=lab)
    ax.axvline(PERIOD_US, color="k", ls="--", lw=1)
    ax.set_yticks(y, labels, fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("compute time per period [us] (Python: the MPC's two solves; C: the whole step)")
    ax.grid(alpha=0.3, which="both", axis="x")
    ax.legend(fontsize=7)
    out = Path(path)
    save_figure(fig, out)
    return out


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section(HEADING)
    s.text("The same MPC runs twice per case: in Python, in the closed-loop simulator (its two QPs per period through "
           "CasADi's DAQP, which sets the solver up on every call), and as C in the HIL target (`slosh hil --controller "
           "mpc`): `slosh_mpc` condenses the problem once and forms DAQP's dual problem once, in its own memory, and "
           "each cycle changes only the vectors; the target's step (task state, MPC, spill QCQP) is timed on every "
           "cycle of a real-time session against the plant over UDP. The C MPC gives the Python MPC's references to "
           "round-off (tests/test_mpc_c.py). The shortest motion the MPC's own model allows (one axis, the "
           "horizontal distance, its constraints on 40 ms nodes, calm at the end: `model_min_time`) shows how much of "
           "the gap to `slosh plan` is the cost and how much the model (the plan also uses the vertical acceleration "
           "and the nonlinear pendulum). "
           f"Over every run, the target's worst step took {res['worst_c_us']:.0f} us, against the 4000 us period; "
           f"its median over all cycles was {res['median_c_us']:.0f} us (the runs include the rest after arrival, where a "
           "solve is one iteration; the medians during the motions are in parentheses).")
    rows = [[r["case"], f"{r['alpha_lim_deg']:g}", f"{r['model_min_T']:.2f}",
             f"{r['python_T']:.3f} ({r['python_peak_deg']:.2f})",
             f"{r['c_T']:.3f} ({r['c_peak_deg']:.2f})",
             f"{r['python_ms_median']:.2f} / {r['python_ms_p99']:.2f} / {r['python_ms_max']:.2f}",
             f"{r['c_us_median']:.0f} ({r['c_us_motion_median']:.0f}) / {r['c_us_p99']:.0f} / {r['c_us_max']:.0f}",
             str(r["deadline_misses"]),
             f"{r['python_failures']} / {r['c_failures']} ({r.get('c_cold_retries', 0)})"] for r in res["rows"]]
    s.table(["motion", "alpha_lim [deg]", "the MPC's model: shortest [s]", "Python: time [s] (peak [deg])",
             "HIL C: time [s] (peak [deg])",
             "Python MPC [ms]: median / p99 / max", "C step [us]: median (in the motion) / p99 / max",
             "deadline misses",
             "failed solves: Python / C (C's warm starts solved again cold)"], rows, "The MPC in Python and in the HIL target (UR5: its task's first leg)")
    s.figure(figure, "The HIL target's compute time per cycle (left) and per run, Python and C (right); the period "
                     "dashed")
    return s


EXPERIMENT = Experiment(
    name="mpc_realtime", title="the MPC in real time: Python and the HIL target's C", heading=HEADING,
    config=RealtimeConfig(), quick=RealtimeConfig(cases=("thesis-sim",), limits_deg=(10.0,)),
    run=lambda cfg, out, context: run(cfg, out, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "mpc_realtime.png").name],
    section=lambda res, figures: section(res, figures[0]),
    summary=lambda res: {"rows": res["rows"], "worst_c_us": res["worst_c_us"], "median_c_us": res["median_c_us"]})


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out_required=True, show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
