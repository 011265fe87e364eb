"""Figures of the toolkit's results (matplotlib, Agg backend; files written atomically)."""

from __future__ import annotations

import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from toolkit.logs import atomic_output  # noqa: E402

__all__ = ["save_figure", "plot_prediction"]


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
