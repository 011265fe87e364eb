"""Motion time against the limit with the container upright and tilted (issue 33, 3): the offline
plan (``slosh plan``, upright and with ``max_tilt``), the shaped controller (upright, its warm
start) and the geometric baseline of the literature, on thesis-sim and the UR5 task.

The geometric baseline tilts the container so that its axis follows the apparent gravity,
``g e_z + a`` (the container's acceleration ``a``), along a smooth upright motion, with no spill
constraint: each leg a straight line from rest to rest under a quintic (minimum-jerk) profile,
the container turning about the pendulum's pivot, predicted by the tilting container's model
(:mod:`slosh_toolkit.liquid.tilt`, the plant's pendulum). Its time at a limit is the shortest
legs (bisection) whose liquid stays within the limit to the axis (+0.05 deg) and whose tilt stays
within ``max_tilt``; the robot's joint limits are not imposed on it (a bound in its favour). (On a
time-optimal, bang-bang motion the rule's axis would jump with the acceleration.)

Targets (issue 33, 2) with ``max_tilt_deg = 20`` at 10 and 5 deg: the tilted plan at least 30 %
faster than the upright plan at the same limit, the angle to the axis within the limit +0.05 deg,
the arrival upright within 0.1 deg and calm. Where the robot's own limits bind (the upright plan
with no limit is the fastest any motion can be), the 30 % cannot be had: the table gives that
bound beside it.

    python -m slosh_toolkit.experiments.tilt_frontier --out out/tilt [--quick]
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["TiltFrontierConfig", "run", "plot", "section", "HEADING", "EXPERIMENT", "main", "rule_angles",
           "rule_time"]

HEADING = "Tilting the container: motion time against the limit"
TOL_DEG = 0.05
TARGET_SPEEDUP = 0.30


@dataclass(frozen=True)
class TiltFrontierConfig:
    """Attributes: the ``cases`` (a scenario name or a shipped task's), the limits ``limits_deg``
    [deg], the tilt allowed ``max_tilt_deg`` [deg], the target limits ``target_deg`` [deg], the
    planner's ``intervals`` per leg and, at the target limits, the plan robust to a pivot known to
    ``robust_pivot_mm`` [mm] (0: none), and at the limits ``stops_deg`` [deg] the tilted plan's
    emergency stops planned ahead every ``stops_every_s`` [s] (``slosh plan --stops``; 0: none) and,
    with ``play``, the plan with its stops played on the HIL target (``slosh hil --plan``)."""

    cases: tuple = ("thesis-sim", "ur5_pick_place")
    limits_deg: tuple = (15.0, 10.0, 7.0, 5.0)
    max_tilt_deg: float = 20.0
    target_deg: tuple = (10.0, 5.0)
    intervals: int = 40
    robust_pivot_mm: float = 10.0
    stops_every_s: float = 0.2
    stops_deg: tuple = (10.0,)
    play: bool = True


def rule_angles(robot, q, qd, qdd, p, g: float) -> tuple[np.ndarray, np.ndarray]:
    """The geometric baseline along a replayed motion (joints ``q``, ``qd``, ``qdd`` (K, n), the
    liquid ``p`` (K, 4)): the liquid's angle to the axis of the apparent gravity and that axis'
    tilt [rad] (K,) each."""
    a = np.array([(robot.jac_np(qk) @ uk + robot.jdot_qd_np(qk, qdk))[:3] for qk, qdk, uk in zip(q, qd, qdd)])
    c = a + np.array([0.0, 0.0, g])
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    st, ct, sp, cp = np.sin(p[:, 0]), np.cos(p[:, 0]), np.sin(p[:, 2]), np.cos(p[:, 2])
    d = -st * sp * c[:, 0] - ct * c[:, 1] + st * cp * c[:, 2]
    return np.arccos(np.clip(d, -1.0, 1.0)), np.arccos(np.clip(c[:, 2], -1.0, 1.0))


def _plan(case: str, deg: float, tilt_deg: float, intervals: int, robust_pivot: float = 0.0):
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.robots.task import load_task, shipped_task

    cfg = PlanConfig(alpha_lim=math.radians(deg) if math.isfinite(deg) else math.inf,
                     max_tilt=math.radians(tilt_deg), intervals=intervals, robust_pivot=robust_pivot)
    if case.startswith("thesis"):
        return plan_motion(scenario=case, cfg=cfg)
    path = shipped_task(case)
    return plan_motion(task=load_task(path), task_path=str(path), cfg=cfg)


def _rule_leg(p0, p1, T: float, params, g: float) -> tuple[float, float]:
    """The geometric rule along a quintic straight line from ``p0`` to ``p1`` [m] in ``T`` [s]: the
    peak angle of the liquid to the axis and the peak tilt [deg] (2 s of free sloshing after)."""
    from slosh_toolkit.liquid.prediction import predict

    dt = 0.002
    t = np.arange(0.0, T + dt / 2, dt)
    tau = t / T
    s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    sdd = (60 * tau - 180 * tau ** 2 + 120 * tau ** 3) / T ** 2
    d = np.asarray(p1, float) - np.asarray(p0, float)
    pos = np.asarray(p0, float) + s[:, None] * d
    c = sdd[:, None] * d + np.array([0.0, 0.0, g])
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    beta = np.arccos(np.clip(c[:, 2], -1.0, 1.0))
    if float(np.max(beta)) > math.radians(44.0):
        return math.inf, math.degrees(float(np.max(beta)))
    k = np.column_stack([-c[:, 1], c[:, 0], np.zeros(t.size)])  # e_z x c
    kn = np.linalg.norm(k, axis=1, keepdims=True)
    k = np.where(kn > 1e-15, k / np.maximum(kn, 1e-300), 0.0)
    quat = np.column_stack([k * np.sin(beta / 2)[:, None], np.cos(beta / 2)])
    p = predict(t, pos, params, quat=quat, settle=2.0)
    return math.degrees(float(np.max(p.alpha))), math.degrees(float(np.max(beta)))


def rule_time(legs, deg: float, max_tilt_deg: float, params, g: float) -> float:
    """The geometric rule's moving time [s] at the limit ``deg`` [deg]: each leg's (``(p0, p1)``)
    shortest duration within the limit to the axis and the tilt (bisection to 4 ms), summed; inf
    where a leg has none up to 10 s."""
    total = 0.0
    for p0, p1 in legs:
        def ok(T, p0=p0, p1=p1):
            peak, tilt = _rule_leg(p0, p1, T, params, g)
            return peak <= deg + TOL_DEG and tilt <= max_tilt_deg + TOL_DEG

        lo, hi = 0.05, 10.0
        if not ok(hi):
            return math.inf
        while hi - lo > 0.004:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        total += hi
    return total


def _legs(mp) -> tuple[list, float]:
    """The straight legs ``(p0, p1)`` [m] of a plan's waypoints and its time at rest between them [s]."""
    x = mp.x()
    idx = [0, *[int(round(a / mp.cfg.Ts)) for a in mp.arrivals]]
    pts = [x[min(k, x.shape[0] - 1), :3] for k in idx]
    return list(zip(pts[:-1], pts[1:])), mp.motion_time - float(sum(lp.T for lp in mp.legs))


def _stops(tp, every: float) -> dict:
    """The tilted plan's stops every ``every`` [s] (:func:`slosh_toolkit.planning.stops.plan_stops`):
    their number (``stops_own`` of them the plan's own way to rest), the longest [s], the farthest
    [mm], the highest peak to the axis [deg] and the median planning time of one solved [s], the
    warnings of those left out (``stops_skipped``); ``stops_failed`` with the reason when none can
    be planned."""
    from slosh_toolkit.planning.planner import PlanError
    from slosh_toolkit.planning.stops import plan_stops

    import warnings

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            st = plan_stops(tp, every)
    except PlanError as e:
        return {"stops_failed": str(e)}
    skipped = [str(w.message) for w in caught if "no stop stored there" in str(w.message)]
    return {"_stops": st, "stops_n": len(st), "stops_skipped": skipped, "stops_longest_T": max(s.T for s in st),
            "stops_farthest_mm": 1e3 * max(s.distance for s in st),
            "stops_peak_deg": math.degrees(max(s.peak for s in st)),
            "stops_end_tilt_deg": math.degrees(max(s.end_tilt for s in st)),
            "stops_own": sum(1 for s in st if s.guess == "plan"),
            "stops_solve_s": float(np.median([s.wall_s for s in st if s.guess != "plan"] or [0.0]))}


def _played(tp, case: str, deg: float, out: Path, progress) -> dict:
    """The tilted plan with its stops played on the HIL target (``slosh hil --plan``): as planned, and
    with an emergency stop asked for at 40 % of its first leg (each run again while it misses deadlines:
    :func:`slosh_toolkit.codegen.hil.session.run_hil_fewest_misses`). Each run's peak angle to the axis [deg],
    rest [s], end tilt [deg] and deadline misses, the stored stop taken, and whether the target's
    stop and rest are the Python player's (``play_match``)."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil_fewest_misses
    from slosh_toolkit.robots.task import shipped_task

    path = Path(out) / f"{case}_{deg:g}deg_tilted.h5"
    tp.write(path)
    stop_at = round(float(tp.starts[0]) + 0.4 * tp.legs[0].T, 3)  # moving: 40 % into the first leg
    events = Path(out) / f"{case}_{deg:g}deg_stop.toml"
    events.write_text("# an emergency stop 40 % into the tilted plan's first leg (tilt_frontier)\n"
                      f"[[events]]\nat = {stop_at!r}\nstop = true\n")
    kw = {"plan": str(path), "controller": "play", "alpha_lim": tp.cfg.alpha_lim}
    row, match = {"play_stop_at_s": stop_at}, True
    for key, ev in (("play", None), ("stopped", str(events))):
        base = HILConfig(scenario=case, **kw) if case.startswith("thesis") else HILConfig.for_task(
            shipped_task(case), **kw)
        res = run_hil_fewest_misses(replace(base, events=ev))[0]  # the code's misses, not the machine's
        s = res.summary()
        p = s["play"]
        match = match and p["target_stop"] == p["stop"] and abs(p["target_rest"] - p["planned_rest"]) < 1e-9
        row.update({f"{key}_peak_deg": s["peak_alpha_deg"], f"{key}_rest_s": p["target_rest"],
                    f"{key}_end_tilt_deg": p["end_tilt_deg"], f"{key}_misses": s["deadline_misses"],
                    f"{key}_stop": p["stop"]})
    row["play_match"] = bool(match)
    progress(f"[tilt] {case} at {deg:g} deg on the HIL target: the plan {row['play_peak_deg']:.3f} deg to the axis, "
             f"at rest {row['play_rest_s']:.3f} s; a stop at {stop_at:g} s: stored stop {row['stopped_stop']}, at rest "
             f"{row['stopped_rest_s']:.3f} s, {row['stopped_peak_deg']:.3f} deg, {row['stopped_end_tilt_deg']:.2f} deg "
             f"tilt at rest ({row['play_misses'] + row['stopped_misses']} deadline misses)")
    return row


def _case(cfg: TiltFrontierConfig, case: str, progress, out: Path) -> dict:
    from slosh_toolkit.planning.planner import amplitude

    free = _plan(case, math.inf, 0.0, cfg.intervals)
    bound = free.motion_time
    legs, dwell = _legs(free)
    progress(f"[tilt] {case}: no limit (the robot's own bound) {bound:.3f} s")
    rows = []
    for deg in cfg.limits_deg:
        up = _plan(case, deg, 0.0, cfg.intervals)
        tp = _plan(case, deg, cfg.max_tilt_deg, cfg.intervals)
        s = tp.summary()
        calm = max(math.degrees(amplitude(tp.p[min(int(round(a / tp.cfg.Ts)), tp.p.shape[0] - 1)], tp.params.wn))
                   for a in tp.arrivals)
        row = {"limit_deg": deg, "upright_T": up.motion_time, "tilted_T": tp.motion_time,
               "speedup": 1.0 - tp.motion_time / up.motion_time, "tilted_peak_deg": s["peak_alpha_deg"],
               "upright_peak_deg": up.summary()["peak_alpha_deg"], "peak_tilt_deg": s["peak_tilt_deg"],
               "arrival_tilt_deg": max(s["arrival_tilt_deg"]), "arrival_residual_deg": calm,
               "shaped_T": float(np.sum(up.shaped_times)) + dwell if np.all(np.isfinite(up.shaped_times)) else math.nan,
               "geometric_T": rule_time(legs, deg, cfg.max_tilt_deg, up.params, up.params.g) + dwell,
               "robot_bound_T": bound, "target": deg in cfg.target_deg, "_tilt": tp.tilt, "_alpha": tp.alpha,
               "_t": tp.t}
        row["pivot_5mm_peak_deg"] = math.degrees(max(tp.pivot_error_peaks((-0.005, 0.005)).values()))
        if cfg.robust_pivot_mm > 0.0 and deg in cfg.target_deg:  # the plan robust to the pivot
            d = 1e-3 * cfg.robust_pivot_mm
            rp = _plan(case, deg, cfg.max_tilt_deg, cfg.intervals, d)
            row.update(robust_T=rp.motion_time,
                       robust_peak_deg=math.degrees(max(rp.pivot_error_peaks((-d, 0.0, d)).values())))
        if cfg.stops_every_s > 0.0 and deg in cfg.stops_deg:  # the tilted plan's stops, planned ahead
            row.update(_stops(tp, cfg.stops_every_s))
            if cfg.play and row.get("_stops"):  # and the plan with them played on the HIL target
                tp.stops, tp.stops_every = row["_stops"], cfg.stops_every_s
                row.update(_played(tp, case, deg, out, progress))
        row["within_limit_upright_calm"] = bool(row["tilted_peak_deg"] <= deg + TOL_DEG and row["arrival_tilt_deg"] <= 0.1
                                                and calm <= 1.0 + 1e-6)
        row["met"] = bool(row["speedup"] >= TARGET_SPEEDUP and row["within_limit_upright_calm"])
        rows.append(row)
        progress(f"[tilt] {case} at {deg:g} deg: upright {up.motion_time:.3f} s, tilted {tp.motion_time:.3f} s "
                 f"({100 * row['speedup']:.1f} % faster), angle to the axis {row['tilted_peak_deg']:.3f} deg, "
                 f"tilt up to {row['peak_tilt_deg']:.1f} deg; the geometric rule {row['geometric_T']:.3f} s")
    return {"rows": rows, "robot_bound_T": bound}


def run(cfg: TiltFrontierConfig, out: Path, progress=print) -> dict:
    Path(out).mkdir(parents=True, exist_ok=True)
    return {"config": asdict(cfg), "cases": {c: _case(cfg, c, progress, Path(out)) for c in cfg.cases}}


def plot(res: dict, path) -> Path:
    from slosh_toolkit.files.plotting import plt, save_figure

    cases = list(res["cases"])
    fig, axes = plt.subplots(2, len(cases), figsize=(5.5 * len(cases), 7), squeeze=False, layout="constrained")
    for j, c in enumerate(cases):
        rows = res["cases"][c]["rows"]
        lim = [r["limit_deg"] for r in rows]
        ax = axes[0, j]
        for key, label, style in (("upright_T", "plan, upright", "o-"), ("tilted_T", "plan, tilted", "s-"),
                                  ("shaped_T", "shaped controller (upright)", "^--"),
                                  ("geometric_T", "geometric rule", "x:")):
            ax.plot(lim, [r[key] for r in rows], style, label=label)
        ax.axhline(res["cases"][c]["robot_bound_T"], color="k", lw=0.8, ls="--", label="the robot's own bound")
        ax.set_xlabel("limit [deg]")
        ax.set_ylabel("motion time [s]")
        ax.set_title(f"{c} (tilt up to {res['config']['max_tilt_deg']:g} deg)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        r10 = min(rows, key=lambda r: abs(r["limit_deg"] - 10.0))
        ax = axes[1, j]
        ax.plot(r10["_t"], np.degrees(r10["_alpha"]), label="liquid to the axis")
        ax.plot(r10["_t"], np.degrees(r10["_tilt"]), label="container's tilt")
        ax.axhline(r10["limit_deg"], color="C3", lw=0.8, ls="--", label="limit")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("[deg]")
        ax.set_title(f"the tilted plan at {r10['limit_deg']:g} deg", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    out = Path(path)
    save_figure(fig, out)
    return out


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    s = Section(HEADING)
    mt = res["config"]["max_tilt_deg"]
    s.text(f"`slosh plan --max-tilt {mt:g}` lets the container lean up to {mt:g} deg on the way; the limit then "
           "bounds the liquid's angle to the container's axis, and each waypoint is reached upright and calm. "
           "The geometric baseline tilts the container along the apparent gravity of an upright plan, with no spill "
           "constraint (module notes). The pendulum's pivot is the container's fill depth up its axis (the "
           "validated tilting model's; a plan for another pivot spills far beyond the limit: docs/plan.md). The "
           "on-line controllers still keep the container upright (two tilting designs measured and not merged: "
           "docs/controller.md); a tilted plan is stopped on-line by the stops planned ahead beside it "
           "(`slosh plan --stops`: the next stored stop, table look-ups at run time), and the HIL and EGM targets "
           "play it with its stops (`slosh hil --plan`, docs/hil.md): the second table.")
    rows = []
    for c, d in res["cases"].items():
        for r in d["rows"]:
            rows.append([c, f"{r['limit_deg']:g}", f"{r['upright_T']:.3f}", f"{r['tilted_T']:.3f}",
                         f"{100 * r['speedup']:.0f} %", f"{r['tilted_peak_deg']:.3f}", f"{r['peak_tilt_deg']:.1f}",
                         f"{r['arrival_tilt_deg']:.3f}", f"{r['shaped_T']:.3f}", f"{r['geometric_T']:.3f}",
                         f"{r['pivot_5mm_peak_deg']:.1f}",
                         f"{r['robust_T']:.3f} ({r['robust_peak_deg']:.2f})" if "robust_T" in r else "",
                         _stops_cell(r),
                         f"{r['robot_bound_T']:.3f}", ("met" if r["met"] else "missed") if r["target"] else ""])
    s.table(["case", "limit [deg]", "upright plan [s]", "tilted plan [s]", "faster by", "angle to the axis [deg]",
             "tilt [deg]", "arrival tilt [deg]", "shaped controller [s]", "geometric rule [s]",
             "pivot 5 mm off [deg]", f"robust to {res['config']['robust_pivot_mm']:g} mm [s] (peak [deg])",
             f"stops every {res['config']['stops_every_s']:g} s: longest [s] (peak [deg])",
             "robot's bound [s]", "target"], rows,
            "The target (issue 33): at 10 and 5 deg, at least 30 % faster than the upright plan, within the limit "
            "+0.05 deg, the arrival upright within 0.1 deg and calm. The robot's bound: the upright plan with no "
            "limit, the fastest the robot moves at all; the geometric rule's time: the shortest quintic straight "
            "legs whose tilted prediction holds the limit and the tilt (module notes; the robot's limits not "
            "imposed on it). Pivot 5 mm off: the tilted plan's largest replayed angle to the axis with the pendulum's "
            "pivot 5 mm below or above the planned one; robust: `slosh plan --robust-pivot`, its time and its largest "
            "angle over the three pivots. Stops: `slosh plan --stops`, the tilted plan's emergency stops planned ahead "
            "from its state every so often (to rest, upright and calm, within the limit to the axis): the longest and "
            "the highest angle over them.")
    played = [[c, f"{r['limit_deg']:g}", f"{r['play_peak_deg']:.3f}", f"{r['play_rest_s']:.3f}",
               f"{r['play_end_tilt_deg']:.3f}", f"{r['play_stop_at_s']:g}", str(r["stopped_stop"]),
               f"{r['stopped_rest_s']:.3f}", f"{r['stopped_peak_deg']:.3f}", f"{r['stopped_end_tilt_deg']:.3f}",
               str(r["play_misses"] + r["stopped_misses"]), "yes" if r["play_match"] else "no"]
              for c, d in res["cases"].items() for r in d["rows"] if "play_peak_deg" in r]
    if played:
        s.table(["case", "limit [deg]", "played: angle to the axis [deg]", "at rest [s]", "tilt at rest [deg]",
                 "stop asked at [s]", "stored stop taken", "at rest [s]", "angle to the axis [deg]",
                 "tilt at rest [deg]", "deadline misses", "the Python player's stop and rest"], played,
                "The tilted plan and its stops on the HIL target (`slosh hil --plan`; C, `slosh_play`: the plan's "
                "rows with a joint PD on the tracking error, no solve), as planned and with an emergency stop asked "
                "for at 40 % of the first leg (an events file): the next stored stop, or the plan's own rest when it "
                "comes first (-1); a run that misses deadlines made again, at most 3 times (the fewest misses shown).")
    s.figure(figure, "Motion time against the limit (top); the tilted plan's angle to the axis and tilt at 10 deg "
                     "(bottom)")
    return s


def _stops_cell(r: dict) -> str:
    if "stops_failed" in r:
        return "failed"
    if "stops_n" not in r:
        return ""
    skipped = f", {len(r['stops_skipped'])} left out" if r.get("stops_skipped") else ""
    own = f" ({r['stops_own']} the plan's own)" if r.get("stops_own") else ""
    return f"{r['stops_longest_T']:.3f} ({r['stops_peak_deg']:.2f}), {r['stops_n']} stops{own}{skipped}"


def _summary(res: dict) -> dict:
    return {"config": res["config"],
            "cases": {c: {"rows": [{k: v for k, v in r.items() if not k.startswith("_")} for r in d["rows"]],
                          "robot_bound_T": d["robot_bound_T"]}
                      for c, d in res["cases"].items()}}


EXPERIMENT = Experiment(
    name="tilt_frontier", title="the container tilted: plan, controllers and the geometric rule", heading=HEADING,
    config=TiltFrontierConfig(), quick=TiltFrontierConfig(cases=("thesis-sim",), limits_deg=(10.0, 5.0), robust_pivot_mm=0.0,
                             stops_every_s=0.4, stops_deg=(10.0,)),
    run=lambda cfg, out, context: run(cfg, out, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "tilt_frontier.png").name],
    section=lambda res, figures: section(res, figures[0]), summary=_summary,
    json=lambda res, cfg: _summary(res))


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out="out/tilt_frontier", show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
