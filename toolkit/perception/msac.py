"""MSAC fits of the container (a vertical cylinder) and the liquid surface (a plane).

MSAC (M-estimator sample consensus) scores a hypothesis by the truncated quadratic loss
``sum(min(d_i^2, thr^2))`` instead of RANSAC's inlier count, so among hypotheses with the same
number of inliers the tighter one wins. All hypotheses of a fit are drawn and scored at once
(numpy broadcasting), from a seeded :class:`numpy.random.Generator`.

(a) The cylinder's axis is constrained to the world vertical: a circle in x-y through three
sampled points, point distance ``| ||p_xy - c|| - r |``; refined by linear least squares (Kasa
fit) on the inliers; rejected when the radius is more than ``radius_tolerance`` off the
container's known radius.

(b) The plane through three sampled points, distance ``|n . (p - p0)|``; refined by the SVD
of the centred inliers. The sloshing angle is the angle between the upward normal and the
world vertical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CircleFit", "PlaneFit", "fit_vertical_cylinder", "fit_plane", "fit_plane_through", "slosh_angle", "kasa_circle"]


@dataclass(frozen=True)
class CircleFit:
    """A vertical cylinder: axis through ``center`` (world x, y) [m], ``radius`` [m].

    ``inliers`` is a boolean mask over the fitted points; ``rms`` the RMS radial distance of the
    inliers [m]."""

    center: np.ndarray
    radius: float
    inliers: np.ndarray
    rms: float


@dataclass(frozen=True)
class PlaneFit:
    """A plane ``normal . (p - point) = 0``, normal of unit length with ``normal[2] >= 0``.

    ``inliers`` is a boolean mask over the fitted points; ``rms`` the RMS distance of the
    inliers to the plane [m]."""

    normal: np.ndarray
    point: np.ndarray
    inliers: np.ndarray
    rms: float


def _triples(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """``k`` triples of distinct indices below ``n`` (rows with a repeat are re-drawn once, then dropped)."""
    idx = rng.integers(0, n, size=(k, 3))
    bad = (idx[:, 0] == idx[:, 1]) | (idx[:, 1] == idx[:, 2]) | (idx[:, 0] == idx[:, 2])
    if bad.any():
        idx[bad] = rng.integers(0, n, size=(int(bad.sum()), 3))
        bad = (idx[:, 0] == idx[:, 1]) | (idx[:, 1] == idx[:, 2]) | (idx[:, 0] == idx[:, 2])
        idx = idx[~bad]
    return idx


def _subsample(rng: np.random.Generator, n: int, max_points: int) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    return rng.choice(n, size=max_points, replace=False)


def kasa_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares circle through 2-D points (algebraic Kasa fit).

    Parameters
    ----------
    xy : (M, 2) array_like, M >= 3
        Points [m].

    Returns
    -------
    center : (2,) ndarray [m]
    radius : float [m] (NaN when degenerate)
    """
    xy = np.asarray(xy, dtype=float)
    m = xy.mean(axis=0)
    q = xy - m  # centring keeps the normal equations well conditioned
    A = np.column_stack([q, np.ones(len(q))])
    b = (q ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:2] / 2.0
    r2 = sol[2] + c @ c
    return c + m, float(math.sqrt(r2)) if r2 > 0 else float("nan")


def fit_vertical_cylinder(points: np.ndarray, rng: np.random.Generator, expected_radius: float,
                          threshold: float = 0.004, iterations: int = 300, radius_tolerance: float = 0.15,
                          max_points: int = 1500, min_inliers: int = 20) -> CircleFit | None:
    """MSAC fit of a cylinder with a vertical (world z) axis.

    Parameters
    ----------
    points : (M, 3) array_like
        World points of the wall and rim [m] (only x, y are used).
    rng : numpy.random.Generator
        Seeded source of the samples.
    expected_radius : float
        The container's radius [m]; hypotheses and the final fit more than
        ``radius_tolerance`` (relative) off are rejected.
    threshold : float
        Truncation of the MSAC loss and inlier distance [m].
    iterations : int
        Number of 3-point hypotheses.
    max_points : int
        Hypotheses are scored on a random subset of at most this many points.
    min_inliers : int
        Fewer inliers than this: no fit.

    Returns
    -------
    CircleFit or None
        None when no acceptable cylinder was found.
    """
    xy = np.asarray(points, dtype=float)[:, :2]
    if len(xy) < max(3, min_inliers):
        return None
    idx = _triples(rng, len(xy), iterations)
    a, b, c = xy[idx[:, 0]], xy[idx[:, 1]], xy[idx[:, 2]]
    d = 2.0 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    ok = np.abs(d) > 1e-12
    a, b, c, d = a[ok], b[ok], c[ok], d[ok]
    a2, b2, c2 = (a ** 2).sum(1), (b ** 2).sum(1), (c ** 2).sum(1)
    ux = (a2 * (b[:, 1] - c[:, 1]) + b2 * (c[:, 1] - a[:, 1]) + c2 * (a[:, 1] - b[:, 1])) / d
    uy = (a2 * (c[:, 0] - b[:, 0]) + b2 * (a[:, 0] - c[:, 0]) + c2 * (b[:, 0] - a[:, 0])) / d
    centers = np.column_stack([ux, uy])
    radii = np.hypot(a[:, 0] - ux, a[:, 1] - uy)
    keep = np.abs(radii / expected_radius - 1.0) <= radius_tolerance
    if not keep.any():
        return None
    centers, radii = centers[keep], radii[keep]
    sub = xy[_subsample(rng, len(xy), max_points)]
    dist = np.abs(np.hypot(sub[None, :, 0] - centers[:, None, 0], sub[None, :, 1] - centers[:, None, 1])
                  - radii[:, None])
    cost = np.minimum(dist, threshold) ** 2
    best = int(np.argmin(cost.sum(axis=1)))
    center, radius = centers[best], radii[best]
    for _ in range(3):  # refine on the inliers of all points, re-select, refine again
        res = np.abs(np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1]) - radius)
        inl = res < threshold
        if inl.sum() < max(3, min_inliers):
            return None
        center, radius = kasa_circle(xy[inl])
        if not math.isfinite(radius):
            return None
    res = np.abs(np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1]) - radius)
    inl = res < threshold
    if inl.sum() < min_inliers or abs(radius / expected_radius - 1.0) > radius_tolerance:
        return None
    return CircleFit(np.asarray(center, dtype=float), float(radius), inl, float(np.sqrt(np.mean(res[inl] ** 2))))


def _refine_plane(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - m, full_matrices=False)
    n = vt[2]
    return (n if n[2] >= 0 else -n), m


def fit_plane(points: np.ndarray, rng: np.random.Generator, threshold: float = 0.005, iterations: int = 200,
              max_points: int = 2000, min_inliers: int = 20) -> PlaneFit | None:
    """MSAC fit of a plane, refined by SVD (total least squares) on the inliers.

    Parameters
    ----------
    points : (M, 3) array_like
        World points of the liquid surface [m].
    rng : numpy.random.Generator
        Seeded source of the samples.
    threshold : float
        Truncation of the MSAC loss and inlier distance [m].
    iterations : int
        Number of 3-point hypotheses.
    max_points : int
        Hypotheses are scored on a random subset of at most this many points.
    min_inliers : int
        Fewer inliers than this: no fit.

    Returns
    -------
    PlaneFit or None
    """
    p = np.asarray(points, dtype=float)
    if len(p) < max(3, min_inliers):
        return None
    idx = _triples(rng, len(p), iterations)
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    if not ok.any():
        return None
    n, a = n[ok] / norm[ok, None], a[ok]
    sub = p[_subsample(rng, len(p), max_points)]
    dist = np.abs(sub @ n.T - (n * a).sum(axis=1)[None, :])  # (S, K)
    cost = (np.minimum(dist, threshold) ** 2).sum(axis=0)
    best = int(np.argmin(cost))
    normal, point = n[best], a[best]
    for _ in range(2):
        inl = np.abs((p - point) @ normal) < threshold
        if inl.sum() < max(3, min_inliers):
            return None
        normal, point = _refine_plane(p[inl])
    res = np.abs((p - point) @ normal)
    inl = res < threshold
    if inl.sum() < min_inliers:
        return None
    return PlaneFit(normal, point, inl, float(np.sqrt(np.mean(res[inl] ** 2))))


def fit_plane_through(points: np.ndarray, anchor, rng: np.random.Generator, threshold: float = 0.005,
                      iterations: int = 150, min_inliers: int = 20) -> PlaneFit | None:
    """MSAC fit of a plane through the fixed point ``anchor``, refined by least squares of its two
    slopes on the inliers: for a liquid in a cylinder, whose tilted surface keeps the rest level
    on the axis (volume conservation), the surface seen from an oblique camera (a band along the
    far wall) is then fixed across the band by its lever arm about the axis.

    .. math:: z - z_a = s \\cdot (x - x_a,\\ y - y_a), \\qquad n \\propto (-s, 1)

    Parameters
    ----------
    points : (M, 3) array_like
        World points of the liquid surface [m].
    anchor : (3,) array_like
        A point of the plane [m] (the axis at the rest level).
    rng, threshold, iterations, min_inliers
        As :func:`fit_plane` (hypotheses from 2 sampled points and the anchor).

    Returns
    -------
    PlaneFit or None (``point`` is the anchor)
    """
    p = np.asarray(points, dtype=float)
    a = np.asarray(anchor, dtype=float)
    if len(p) < max(2, min_inliers) or a.shape != (3,) or not np.all(np.isfinite(a)):
        return None
    d = p - a
    idx = np.column_stack([rng.integers(0, len(p), iterations), rng.integers(0, len(p), iterations)])
    n = np.cross(d[idx[:, 0]], d[idx[:, 1]])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    if not ok.any():
        return None
    n = n[ok] / norm[ok, None]
    cost = (np.minimum(np.abs(d @ n.T), threshold) ** 2).sum(axis=0)
    normal = n[int(np.argmin(cost))]
    for _ in range(2):
        inl = np.abs(d @ normal) < threshold
        if inl.sum() < max(2, min_inliers):
            return None
        X = d[inl, :2]
        if not (np.linalg.cond(X.T @ X) < 1e12):
            return None
        slope = np.linalg.lstsq(X, d[inl, 2], rcond=None)[0]
        normal = np.r_[-slope, 1.0] / math.sqrt(1.0 + float(slope @ slope))
    res = np.abs(d @ normal)
    inl = res < threshold
    if inl.sum() < min_inliers:
        return None
    return PlaneFit(normal, a.copy(), inl, float(np.sqrt(np.mean(res[inl] ** 2))))


def slosh_angle(normal: np.ndarray) -> tuple[float, float]:
    """Sloshing angle and its azimuth from a plane normal.

    Parameters
    ----------
    normal : (3,) array_like
        Normal of the liquid surface in the world (either orientation).

    Returns
    -------
    alpha : float
        Angle between the upward normal and the world vertical [rad], in [0, pi/2].
    azimuth : float
        ``atan2(n_y, n_x)`` of the upward normal [rad], in (-pi, pi]: the horizontal direction
        the normal leans to; the surface is lowest on that side of the container.
    """
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    if n[2] < 0:
        n = -n
    alpha = math.atan2(math.hypot(n[0], n[1]), n[2])
    return alpha, math.atan2(n[1], n[0])
