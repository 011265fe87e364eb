"""Playing a tilted plan with the loop closed on the liquid (issue 33; ``slosh hil --plan P --track
liquid``, docs/hil.md "Closing the loop on the liquid").

The tilted plan of a scenario at a limit is made twice: with all of the joint acceleration limits
and with a share of them (``slosh plan --accel-share``), the rest left to the feedback. Each is
played by the C player (``codegen/runtime/slosh_play.c``) on the simulator's plant with the joint PD
alone and with the liquid tracking (:mod:`slosh_toolkit.planning.tracking`), under faults: lost
commands (the plant repeats the last one; seeded) and a liquid whose natural frequency is off the
model's. With ``hil`` the same plans are played on the HIL target with packets dropped.

    python -m slosh_toolkit.experiments.track_play --out out/track_play [--quick]
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.experiment import main as experiment_main

__all__ = ["TrackPlayConfig", "run", "plot", "section", "EXPERIMENT", "main", "HEADING"]

HEADING = "Playing a tilted plan with the loop closed on the liquid"
TOL_DEG = 0.05


@dataclass(frozen=True)
class TrackPlayConfig:
    """Attributes: the ``scenario``, its limit ``alpha_lim_deg`` [deg] and tilt ``max_tilt_deg``
    [deg]; the plans' ``shares`` of the joint acceleration limits [-] and their ``intervals`` and
    ``warm`` start (``slosh plan``); the share ``lost`` [-] of commands lost on the plant for each of
    ``seeds``; the plant's ``wn_scales`` [-]; with ``hil`` the HIL runs with ``drop_rate`` [-] of the
    packets dropped for each of ``hil_seeds``, ``t_max`` [s] long."""

    scenario: str = "thesis-sim"
    alpha_lim_deg: float = 10.0
    max_tilt_deg: float = 20.0
    shares: tuple = (1.0, 0.85)
    intervals: int = 40
    warm: str = "shaped"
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


def run(cfg: TrackPlayConfig, out_dir, progress=print) -> dict:
    """Plan, compute the gains, play (module docstring). Returns ``config``, per share ``plans``
    (motion time, peak, plan file) and ``rows`` (share, case, PD and tracking peaks [deg]), and
    ``hil`` rows (share, track, seed, peak [deg], deadline misses)."""
    from slosh_toolkit.codegen.play_binding import played_on_plant
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.playback import play_plan
    from slosh_toolkit.planning.tracking import tracking_gains

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lim = math.radians(cfg.alpha_lim_deg)
    res = {"config": asdict(cfg), "plans": [], "rows": [], "hil": []}
    for share in cfg.shares:
        progress(f"plan at {100 * share:g} % of the joint acceleration limits")
        mp = plan_motion(scenario=cfg.scenario, warm=cfg.warm,
                         cfg=PlanConfig(alpha_lim=lim, max_tilt=math.radians(cfg.max_tilt_deg), intervals=cfg.intervals,
                                        accel_share=float(share)))
        path = out / f"{cfg.scenario}_{cfg.alpha_lim_deg:g}deg_share{round(100 * share)}.h5"
        mp.write(path)
        play = play_plan(mp)
        limits = np.asarray(QCQPConfig().qdd_max, float)
        tr = tracking_gains(play, mp.robot, mp.params)
        res["plans"].append({"share": float(share), "motion_time": float(mp.motion_time),
                             "peak_deg": math.degrees(float(np.max(mp.alpha))), "file": path.name,
                             "gains": int(tr.K.shape[0]), "gain_every": tr.every})
        for label, lost, wn, seed in _cases(cfg):
            peaks = [math.degrees(float(np.max(played_on_plant(play, mp.robot, mp.params, limits, t, lost, wn,
                                                                seed)["alpha"]))) for t in (None, tr)]
            res["rows"].append({"share": float(share), "case": label, "lost": lost, "wn_scale": wn, "seed": seed,
                                "pd_deg": peaks[0], "track_deg": peaks[1]})
        if cfg.hil:
            res["hil"] += _hil_rows(cfg, path, share, progress)
    return res


def _hil_rows(cfg: TrackPlayConfig, path: Path, share: float, progress) -> list[dict]:
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    rows = []
    for track in ("joints", "liquid"):
        progress(f"HIL at {100 * share:g} %: --track {track}, {len(cfg.hil_seeds)} seeds")
        for seed in cfg.hil_seeds:
            with warnings.catch_warnings():  # the plan without room is played with the tracking on purpose
                warnings.filterwarnings("ignore", message="the plan uses", category=UserWarning)
                s = run_hil(HILConfig(scenario=cfg.scenario, alpha_lim=math.radians(cfg.alpha_lim_deg),
                                      t_max=cfg.t_max, controller="play", plan=str(path), drop_rate=cfg.drop_rate,
                                      seed=int(seed), track=track)).summary()
            rows.append({"share": float(share), "track": track, "seed": int(seed), "peak_deg": s["peak_alpha_deg"],
                         "deadline_misses": int(s["deadline_misses"]), "lost_packets": int(s["lost_packets"])})
    return rows


def plot(res: dict, path) -> Path:
    from slosh_toolkit.files.plotting import plt, save_figure

    shares = [p["share"] for p in res["plans"]]
    fig, axes = plt.subplots(1, len(shares), figsize=(6 * len(shares), 4), squeeze=False, layout="constrained",
                             sharey=True)
    lim = res["config"]["alpha_lim_deg"]
    for ax, p in zip(axes[0], res["plans"]):
        rows = [r for r in res["rows"] if r["share"] == p["share"]]
        x = np.arange(len(rows))
        ax.plot(x, [r["pd_deg"] for r in rows], "o", label="joint PD")
        ax.plot(x, [r["track_deg"] for r in rows], "s", label="liquid tracking")
        ax.axhline(lim, color="k", lw=0.8, ls="--", label="the limit")
        ax.set_xticks(x, [r["case"].replace(", seed ", "\nseed ") for r in rows], fontsize=7)
        ax.set_title(f"plan at {100 * p['share']:g} % of the limits ({p['motion_time']:.3f} s)")
        ax.set_ylabel("peak angle to the axis [deg]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend()
    save_figure(fig, path)
    return Path(path)


def section(res: dict, figure: str):
    from slosh_toolkit.experiments.report import Section

    c = res["config"]
    shares = " and with ".join(f"{100 * p['share']:g} %" for p in res["plans"])
    s = Section(HEADING)
    s.text(f"The tilted {c['scenario']} plan at {c['alpha_lim_deg']:g} deg (tilt up to {c['max_tilt_deg']:g} deg), "
           f"made with {shares} of the joint acceleration limits (`slosh plan --accel-share`), played by the C player on the simulator's plant with the joint PD alone and with the liquid tracking "
           f"(`slosh hil --track liquid`: time-varying LQR gains along the plan). Faults: {100 * c['lost']:g} % of "
           f"the commands lost (the plant repeats the last one), and the liquid's natural frequency off the "
           f"model's. Peak angle of the liquid to the container's axis [deg].")
    s.table(["share of the limits", "motion time [s]", "plan's peak [deg]", "gains (every rows)"],
            [[p["share"], p["motion_time"], p["peak_deg"], f"{p['gains']} ({p['gain_every']})"] for p in res["plans"]])
    s.table(["share", "fault", "joint PD [deg]", "liquid tracking [deg]"],
            [[r["share"], r["case"], r["pd_deg"], r["track_deg"]] for r in res["rows"]])
    if res["hil"]:
        s.text(f"On the HIL target (real time, {100 * c['drop_rate']:g} % of the packets dropped both ways):")
        s.table(["share", "--track", "seed", "peak [deg]", "deadline misses", "lost packets"],
                [[r["share"], r["track"], r["seed"], r["peak_deg"], r["deadline_misses"], r["lost_packets"]]
                 for r in res["hil"]])
    over = [r for r in res["rows"] if r["wn_scale"] == 1.0 and r["track_deg"] > c["alpha_lim_deg"] + TOL_DEG]
    s.text(f"The tracking needs room beside the plan: at all of the limits its corrections are clipped away. It "
           f"lowers the excess over the limit; it does not bound it ({len(over)} lost-command case(s) above the "
           f"limit + {TOL_DEG} deg here).")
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
