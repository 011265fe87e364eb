"""Figures of the toolkit's results (matplotlib, Agg backend; files written atomically)."""

from __future__ import annotations

import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from slosh_toolkit.files.logs import atomic_output  # noqa: E402

__all__ = ["save_figure", "plot_prediction", "plot_simulation"]


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> None:
    """Save ``fig`` as PNG atomically and close it."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight")
    plt.close(fig)


def plot_prediction(pred, path: str | os.PathLike, title: str = "") -> None:
    """Fulcrum acceleration, predicted sloshing angle and (with a radius) wall height over time."""
    n = 3 if pred.radius is not None else 2
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n + 0.5), sharex=True)
    ax = axes[0]
    for i, lab in enumerate(("x", "y", "z")):
        ax.plot(pred.t, pred.acc[:, i], lw=1, label=f"$a_{lab}$")
    ax.set_ylabel("acceleration [m/s$^2$]")
    ax.legend(loc="upper right", ncol=3, fontsize=8)
    ax.set_title(title or "predicted sloshing")
    ax = axes[1]
    ax.plot(pred.t, np.degrees(pred.alpha), color="C3", lw=1.2, label=r"$\alpha$")
    ax.plot(pred.t, np.degrees(pred.theta - math.pi / 2), lw=0.8, alpha=0.7, label=r"$\delta\vartheta$")
    ax.plot(pred.t, np.degrees(pred.phi), lw=0.8, alpha=0.7, label=r"$\delta\varphi$")
    ax.set_ylabel("angle [deg]")
    ax.legend(loc="upper right", ncol=3, fontsize=8)
    if pred.radius is not None:
        axes[2].plot(pred.t, pred.wall_height * 1e3, color="C3", lw=1.0)
        axes[2].set_ylabel(r"wall height $R\tan\alpha$ [mm]")
    axes[-1].set_xlabel("t [s]")
    for a in axes:
        a.axvline(pred.t_end, color="k", ls="--", lw=0.8)
        a.grid(alpha=0.3)
    save_figure(fig, path)


def plot_simulation(res, folder: str | os.PathLike, tag: str = "") -> list:
    """Task trajectories (Fig. 5.12), joints (Fig. 5.13) and angles (Figs. 5.14-5.16) of a run."""
    from pathlib import Path

    out = Path(folder)
    lim = res.config.alpha_lim
    run = res.attrs.get("task") or res.config.scenario
    name = tag or f"{run}_{'inf' if not math.isfinite(lim) else f'{math.degrees(lim):g}'}"
    arrivals = np.asarray(res.attrs.get("waypoint_times", []), float)[1:]  # a task's waypoints after the start
    files = []
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, layout="constrained")
    for i, lab in enumerate(("x", "y", "z")):
        axes[0].plot(res.t, res.x[:, i], label=lab)
    for k, tk in enumerate(arrivals[np.isfinite(arrivals)]):
        for a in axes:
            a.axvline(tk, color="0.6", ls=":", lw=0.8, label="waypoint reached" if (k == 0 and a is axes[0]) else None)
    axes[0].set_ylabel("position [m]")
    axes[0].legend(fontsize=8)
    for i, lab in enumerate(("oz0", "oy", "oz1")):
        axes[1].plot(res.t, np.degrees(np.unwrap(res.x[:, 3 + i])), label=lab)
    axes[1].set_ylabel("ZYZ angles [deg]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    f = out / f"{name}_task.png"
    save_figure(fig, f)
    files.append(f)
    fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
    for j in range(res.q.shape[1]):
        ax.plot(res.t, np.degrees(res.q[:, j]), label=f"q{j + 1}")
    ax.set_ylabel("joint [deg]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8, ncol=res.q.shape[1])
    ax.grid(alpha=0.3)
    f = out / f"{name}_joints.png"
    save_figure(fig, f)
    files.append(f)
    fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
    ax.plot(res.t, np.degrees(res.theta - math.pi / 2), lw=0.8, label=r"$\delta\vartheta$")
    ax.plot(res.t, np.degrees(res.phi), lw=0.8, label=r"$\delta\varphi$")
    ax.plot(res.t, np.degrees(res.alpha), color="k", lw=1.2, label=r"$\alpha$")
    if math.isfinite(lim):
        ax.axhline(math.degrees(lim), color="C3", ls="--", lw=0.8, label=r"$\alpha_{lim}$")
    mt = res.motion_time()
    for tk in arrivals[np.isfinite(arrivals)][:-1]:
        ax.axvline(tk, color="0.7", ls=":", lw=0.8)
    if math.isfinite(mt):
        ax.axvline(mt, color="0.5", ls=":", lw=0.8, label="stop")
    ax.set_ylabel("angle [deg]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8, ncol=5)
    ax.grid(alpha=0.3)
    f = out / f"{name}_angles.png"
    save_figure(fig, f)
    files.append(f)
    return files


def plot_plan(mp, folder: str | os.PathLike) -> list:
    """An offline plan (:class:`slosh_toolkit.planning.plan_run.MotionPlan`): the replayed sloshing angle
    against the limit, with the arrivals, and the joint accelerations."""
    from pathlib import Path

    lim = mp.cfg.alpha_lim
    name = f"plan_{mp.source.get('scenario') or mp.source.get('task')}_{'inf' if not math.isfinite(lim) else f'{math.degrees(lim):g}'}"
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, layout="constrained")
    axes[0].plot(mp.t, np.degrees(mp.alpha), label="alpha (replayed plan)")
    if math.isfinite(lim):
        axes[0].axhline(math.degrees(lim), color="C3", ls="--", lw=1, label="limit")
    for k, a in enumerate(mp.arrivals):
        for ax in axes:
            ax.axvline(a, color="0.6", ls=":", lw=0.8, label="arrival" if (k == 0 and ax is axes[0]) else None)
    axes[0].set_ylabel("alpha [deg]")
    axes[0].legend(fontsize=8)
    for j in range(mp.qdd.shape[1]):
        axes[1].step(mp.t, mp.qdd[:, j], where="post", lw=0.9, label=f"q{j + 1}")
    axes[1].set_ylabel("joint acceleration [rad/s^2]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=8, ncol=4)
    for ax in axes:
        ax.grid(alpha=0.3)
    f = Path(folder) / f"{name}.png"
    save_figure(fig, f)
    return [f]


def plot_stops(mp, motions: list, folder: str | os.PathLike):
    """A plan's stored stops (``slosh plan --stops``): for each stop the angle [deg] (to the axis
    when tilted) and the container's tilt [deg] of the stopped motion (``motions``, the dicts of
    :func:`slosh_toolkit.planning.stops.stopped_motion`) over the plan's own. Returns the file."""
    from pathlib import Path

    lim = mp.cfg.alpha_lim
    name = f"stops_{mp.source.get('scenario') or mp.source.get('task')}_{'inf' if not math.isfinite(lim) else f'{math.degrees(lim):g}'}"
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, layout="constrained")
    axes[0].plot(mp.t, np.degrees(mp.alpha), color="k", lw=1.6, label="the plan")
    axes[1].plot(mp.t, np.degrees(mp.tilt), color="k", lw=1.6, label="the plan")
    for k, m in enumerate(motions):
        if not math.isfinite(m["switch"]):
            continue
        sel = m["t"] >= m["switch"]
        lab = "stopped at a stored stop" if k == 0 else None
        axes[0].plot(m["t"][sel], np.degrees(m["alpha"][sel]), lw=0.9, label=lab)
        axes[1].plot(m["t"][sel], np.degrees(m["tilt"][sel]), lw=0.9, label=lab)
    if math.isfinite(lim):
        axes[0].axhline(math.degrees(lim), color="C3", ls="--", lw=1, label="limit")
    axes[0].set_ylabel("alpha to the axis [deg]" if mp.cfg.max_tilt > 0.0 else "alpha [deg]")
    axes[1].set_ylabel("container tilt [deg]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    f = Path(folder) / f"{name}.png"
    save_figure(fig, f)
    return f
