"""A deterministic test motion shared by the forced-response tests: two smooth rest-to-rest moves
(quintic bumps) in x and y, out and back, 4 s sampled at 2 ms."""

from __future__ import annotations

import numpy as np


def bump(t: np.ndarray, t0: float, T: float, A: float) -> np.ndarray:
    """A quintic rest-to-rest move of amplitude ``A`` [m] from ``t0`` over ``T`` [s]."""
    u = np.clip((t - t0) / T, 0, 1)
    return A * (10 * u**3 - 15 * u**4 + 6 * u**5)


def two_moves(ax: float, ay: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) [s] and positions (N, 3) [m]: out and back by ``ax`` in x and ``ay`` in y."""
    t = np.arange(0, 4.0, 0.002)
    x = bump(t, 0.5, 0.6, ax) - bump(t, 2.0, 0.5, ax)
    y = bump(t, 1.0, 0.4, ay) - bump(t, 2.6, 0.7, ay)
    return t, np.column_stack([x, y, 0 * t])
