"""Playing a tilted plan with the loop closed on the liquid (issue 33; ``slosh hil --plan P --track
liquid``, docs/hil.md "Closing the loop on the liquid").

The tilted plan of a scenario at a limit is made twice: with all of the joint acceleration limits
and with a share of them (``slosh plan --accel-share``), the rest left to the feedback. Each is
played by the C player (``codegen/runtime/slosh_play.c``) on the simulator's plant with the joint PD
alone and with the liquid tracking (:mod:`slosh_toolkit.planning.tracking`), under faults: lost
commands (the plant repeats the last one; seeded) and a liquid whose natural frequency is off the
model's. With ``hil`` the same plans are played on the HIL target with packets dropped. With a
``margin_deg``, one more plan at the smallest share is made that far under the limit
(``slosh plan --margin``), and its play is judged against the limit: the tracking lowers the
excess of a plan at its limit but cannot bound it (the joints' room cannot undo in time what a
lost command at one of the plan's switches starts), and the margin does.

    python -m slosh_toolkit.experiments.track_play --out out/track_play [--quick]
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.errors import ParameterError
from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["TrackPlayConfig", "plan_label", "run", "plot", "section", "EXPERIMENT", "main", "HEADING"]

HEADING = "Playing a tilted plan with the loop closed on the liquid"
TOL_DEG = 0.05


@dataclass(frozen=True)
class TrackPlayConfig:
    """Attributes: the ``scenario``, its limit ``alpha_lim_deg`` [deg] and tilt ``max_tilt_deg``
    [deg]; the plans' ``shares`` of the joint acceleration limits [-] and their ``intervals`` and
    ``warm`` start (``slosh plan``); ``margin_deg`` [deg] the margin of one more plan at the
    smallest share, planned that far under the limit (``slosh plan --margin``; 0: none); the share
    ``lost`` [-] of commands lost on the plant for each of ``seeds``; the plant's ``wn_scales`` [-];
    with ``hil`` the HIL runs with ``drop_rate`` [-] of the packets dropped for each of
    ``hil_seeds``, ``t_max`` [s] long."""

    scenario: str = "thesis-sim"
    alpha_lim_deg: float = 10.0
    max_tilt_deg: float = 20.0
    shares: tuple = (1.0, 0.85)
    intervals: int = 40
    warm: str = "shaped"
    margin_deg: float = 0.5
    lost: float = 0.05
    seeds: tuple = (0, 1, 2, 3, 4, 5)
    wn_scales: tuple = (0.9, 1.1)
    hil: bool = True
    drop_rate: float = 0.05
    hil_seeds: tuple = (0, 1, 2, 3, 4, 5)
    t_max: float = 3.0


def _cases(cfg: TrackPlayConfig) -> list[tuple[str, float, float, int]]:
    """(label, lost, wn_scale, seed) of the plant's fault cases."""
    return ([(f"lost {100 * cfg.lost:g} %, seed {s}", cfg.lost, 1.0, int(s)) for s in cfg.seeds]
            + [(f"wn x {w:g}", 0.0, float(w), 0) for w in cfg.wn_scales])


def _plans(cfg: TrackPlayConfig) -> list[tuple[float, float]]:
    """(share [-], margin [deg]) of each plan: every share at the limit, then the margin's plan."""
    plans = [(float(s), 0.0) for s in cfg.shares]
    if cfg.margin_deg > 0.0:
        if not 0.0 < cfg.margin_deg < cfg.alpha_lim_deg:
            raise ParameterError(f"the margin margin_deg must be in (0, alpha_lim_deg = {cfg.alpha_lim_deg:g}) deg, "
                                 f"got {cfg.margin_deg!r}")
        plans.append((min(plans)[0], float(cfg.margin_deg)))
    return plans


def plan_label(share: float, margin_deg: float) -> str:
    """A plan's name in the tables: its share of the limits and its margin."""
    return f"{100 * share:g} %" + (f", {margin_deg:g} deg margin" if margin_deg > 0.0 else "")


def run(cfg: TrackPlayConfig, out_dir, progress=print) -> dict:
    """Plan, compute the gains, play (module docstring). Returns ``config``, ``plans`` (per plan:
    ``label``, ``share``, ``margin_deg``, motion time, peak, plan file), ``rows`` (plan, case, PD and
    tracking peaks [deg]), and ``hil`` rows (plan, track, seed, peak [deg], deadline misses)."""
    from slosh_toolkit.codegen.play_binding import played_on_plant
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.playback import play_plan
    from slosh_toolkit.planning.tracking import tracking_gains

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = {"config": asdict(cfg), "plans": [], "rows": [], "hil": []}
    for share, margin in _plans(cfg):
        label = plan_label(share, margin)
        progress(f"plan at {100 * share:g} % of the joint acceleration limits"
                 + (f", {margin:g} deg below the limit" if margin else ""))
        mp = plan_motion(scenario=cfg.scenario, warm=cfg.warm,
                         cfg=PlanConfig(alpha_lim=math.radians(cfg.alpha_lim_deg),
                                        max_tilt=math.radians(cfg.max_tilt_deg), intervals=cfg.intervals,
                                        accel_share=share,
                                        margin=math.radians(margin) if margin else None))
        path = out / (f"{cfg.scenario}_{cfg.alpha_lim_deg:g}deg_share{round(100 * share)}"
                      + (f"_margin{margin:g}" if margin else "") + ".h5")
        mp.write(path)
        play = play_plan(mp)
        limits = np.asarray(QCQPConfig().qdd_max, float)
        tr = tracking_gains(play, mp.robot, mp.params)
        res["plans"].append({"label": label, "share": share, "margin_deg": margin,
                             "motion_time": float(mp.motion_time), "peak_deg": math.degrees(float(np.max(mp.alpha))),
                             "file": path.name, "gains": int(tr.K.shape[0]), "gain_every": tr.every})
        for case, lost, wn, seed in _cases(cfg):
            peaks = [math.degrees(float(np.max(played_on_plant(play, mp.robot, mp.params, limits, t, lost, wn,
                                                                seed)["alpha"]))) for t in (None, tr)]
            res["rows"].append({"plan": label, "share": share, "margin_deg": margin, "case": case, "lost": lost,
                                "wn_scale": wn, "seed": seed, "pd_deg": peaks[0], "track_deg": peaks[1]})
        if cfg.hil:
            res["hil"] += _hil_rows(cfg, path, label, progress)
    return res


def _hil_rows(cfg: TrackPlayConfig, path: Path, label: str, progress) -> list[dict]:
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil
    from slosh_toolkit.planning.tracking import TRACK_MODES

    rows = []
    for track in TRACK_MODES:
        progress(f"HIL, the plan at {label}: --track {track}, {len(cfg.hil_seeds)} seeds")
        for seed in cfg.hil_seeds:
            with warnings.catch_warnings():  # the plan without room is played with the tracking on purpose
                warnings.filterwarnings("ignore", message="the plan uses", category=UserWarning)
                s = run_hil(HILConfig(scenario=cfg.scenario, alpha_lim=math.radians(cfg.alpha_lim_deg),
                                      t_max=cfg.t_max, controller="play", plan=str(path), drop_rate=cfg.drop_rate,
                                      seed=int(seed), track=track)).summary()
            rows.append({"plan": label, "track": track, "seed": int(seed), "peak_deg": s["peak_alpha_deg"],
                         "deadline_misses": int(s["deadline_misses"]), "lost_packets": int(s["lost_packets"])})
    return rows


def plot(res: dict, path) -> Path:
    from slosh_toolkit.files.plotting import plt, save_figure

    plans = res["plans"]
    fig, axes = plt.subplots(1, len(plans), figsize=(5.5 * len(plans), 4), squeeze=False, layout="constrained",
                             sharey=True)
    lim = res["config"]["alpha_lim_deg"]
    for ax, p in zip(axes[0], plans):
        rows = [r for r in res["rows"] if r["plan"] == p["label"]]
        x = np.arange(len(rows))
        ax.plot(x, [r["pd_deg"] for r in rows], "o", label="joint PD")
        ax.plot(x, [r["track_deg"] for r in rows], "s", label="liquid tracking")
        ax.axhline(lim, color="k", lw=0.8, ls="--", label="the limit")
        if p["margin_deg"]:
            ax.axhline(lim - p["margin_deg"], color="k", lw=0.6, ls=":", label="the plan's limit")
        ax.set_xticks(x, [r["case"].replace(", seed ", "\nseed ") for r in rows], fontsize=7)
        ax.set_title(f"plan at {p['label']} ({p['motion_time']:.3f} s)", fontsize=10)
        ax.set_ylabel("peak angle to the axis [deg]")
        ax.grid(True, alpha=0.3)
        if ax is axes[0, 0] or p["margin_deg"]:
            ax.legend(fontsize=8)
    save_figure(fig, path)
    return Path(path)


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    c = res["config"]
    shares = " and with ".join(f"{100 * s:g} %" for s in c["shares"])
    s = Section(HEADING)
    s.text(f"The tilted {c['scenario']} plan at {c['alpha_lim_deg']:g} deg (tilt up to {c['max_tilt_deg']:g} deg), "
           f"made with {shares} of the joint acceleration limits (`slosh plan --accel-share`), played by the C "
           f"player on the simulator's plant with the joint PD alone and with the liquid tracking "
           f"(`slosh hil --track liquid`: time-varying LQR gains along the plan). Faults: {100 * c['lost']:g} % of "
           f"the commands lost (the plant repeats the last one), and the liquid's natural frequency off the "
           f"model's. Peak angle of the liquid to the container's axis [deg]"
           + (f"; the plan with a margin is made {c['margin_deg']:g} deg under the limit (`slosh plan --margin`) and "
              f"judged against it." if c["margin_deg"] else "."))
    s.table(["plan (share of the limits, margin)", "motion time [s]", "plan's peak [deg]", "gains (every rows)"],
            [[p["label"], p["motion_time"], p["peak_deg"], f"{p['gains']} ({p['gain_every']})"]
             for p in res["plans"]])
    s.table(["plan", "fault", "joint PD [deg]", "liquid tracking [deg]"],
            [[r["plan"], r["case"], r["pd_deg"], r["track_deg"]] for r in res["rows"]])
    if res["hil"]:
        s.text(f"On the HIL target (real time, {100 * c['drop_rate']:g} % of the packets dropped both ways):")
        s.table(["plan", "--track", "seed", "peak [deg]", "deadline misses", "lost packets"],
                [[r["plan"], r["track"], r["seed"], r["peak_deg"], r["deadline_misses"], r["lost_packets"]]
                 for r in res["hil"]])

    def over(margin):
        return [r for r in res["rows"] if r["margin_deg"] == margin and r["wn_scale"] == 1.0
                and r["track_deg"] > c["alpha_lim_deg"] + TOL_DEG]

    s.text(f"The tracking needs room beside the plan: at all of the limits its corrections are clipped away. It "
           f"lowers the excess over the limit; it does not bound it ({len(over(0.0))} lost-command case(s) of the "
           f"plans at the limit above it + {TOL_DEG} deg here): a command lost at one of the plan's switches starts "
           f"an error that the room left cannot undo before the liquid, riding the limit, goes over."
           + (f" The plan {c['margin_deg']:g} deg below the limit: {len(over(c['margin_deg']))} such case(s)."
              if c["margin_deg"] else ""))
    s.figure(figure, "Peak angle to the axis per fault: the joint PD and the liquid tracking, per plan")
    return s


EXPERIMENT = Experiment(
    name="track_play", title="a tilted plan played with the loop closed on the liquid", heading=HEADING,
    config=TrackPlayConfig(),
    quick=TrackPlayConfig(shares=(0.85,), intervals=12, warm="guess", seeds=(0, 1), hil=False),
    run=lambda cfg, out, context: run(cfg, out, progress=context["log"]),
    figures=lambda res, out: [plot(res, Path(out) / "track_play.png").name],
    section=lambda res, figures: section(res, figures[0]))


def main(argv=None) -> int:
    return experiment_main(EXPERIMENT, argv, doc=__doc__, out="out/track_play", show=lambda res: "")


if __name__ == "__main__":
    raise SystemExit(main())
