"""Container paths: the check every sampled path passes (:func:`check_path`, used by
``slosh predict`` and the forced-response identification), and simple paths for demos and tests:
straight lines under an acceleration-limited (trapezoidal-velocity) profile, the motion the
thesis's Reflexxes Type II generator produces for a point-to-point move from rest to rest."""

from __future__ import annotations

import math
import os

import numpy as np

from slosh_toolkit.errors import DataError, ParameterError, check_positive

__all__ = ["check_path", "trapezoid_profile", "straight_line_path", "read_container_orientation", "container_tilt",
           "read_upright_orientation", "read_orientation", "task_angles_quaternions", "MAX_UPRIGHT_TILT"]

#: The largest tilt of the container's axis from the vertical that a prediction of the upright
#: liquid models [rad]: a path that tilts the container more is refused, not predicted as upright.
MAX_UPRIGHT_TILT = math.radians(1.0)


def check_path(t, pos) -> tuple[np.ndarray, np.ndarray]:
    """A sampled container path as float arrays, or a :class:`DataError` naming what is wrong.

    Parameters
    ----------
    t : (N,) array_like
        Times [s]: finite, strictly increasing, N >= 5.
    pos : (N, 3) array_like
        Container (fulcrum) positions x, y, z [m], finite.

    Returns
    -------
    t : (N,) ndarray, pos : (N, 3) ndarray
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    if t.ndim != 1 or pos.ndim != 2 or pos.shape != (t.size, 3):
        raise DataError(f"positions must have shape ({t.size}, 3), got {pos.shape}")
    if t.size < 5:
        raise DataError(f"a path needs at least 5 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pos))):
        raise DataError("the path contains NaN or infinite samples")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise DataError(f"time is not strictly increasing at sample {k + 1} (t = {t[k + 1]:.6g} s after {t[k]:.6g} s)")
    return t, pos


def trapezoid_profile(distance: float, v_max: float, a_max: float) -> tuple[float, float, float]:
    """Time-optimal rest-to-rest profile of a distance under speed and acceleration limits.

    Parameters
    ----------
    distance : float
        Path length [m], >= 0.
    v_max : float
        Speed limit [m/s], > 0.
    a_max : float
        Acceleration limit [m/s^2], > 0.

    Returns
    -------
    t_acc : float
        Duration of the acceleration (and of the deceleration) phase [s].
    t_cruise : float
        Duration of the constant-speed phase [s] (0 for a triangular profile).
    v_peak : float
        Highest speed reached [m/s].
    """
    if not math.isfinite(distance) or distance < 0:
        raise ParameterError(f"distance must be finite and >= 0, got {distance!r} m")
    check_positive("speed limit", v_max, "m/s")
    check_positive("acceleration limit", a_max, "m/s^2")
    if distance * a_max >= v_max**2:
        return v_max / a_max, distance / v_max - v_max / a_max, v_max
    v = math.sqrt(distance * a_max)
    return v / a_max, 0.0, v


def straight_line_path(p0, p1, v_max: float, a_max: float, dt: float = 0.002,
                       rest_before: float = 0.2, rest_after: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Sampled straight-line path from ``p0`` to ``p1`` (3,) [m] under a trapezoidal profile.

    Returns
    -------
    t : (N,) ndarray [s], pos : (N, 3) ndarray [m]
        Uniform samples, with ``rest_before`` and ``rest_after`` seconds at standstill.
    """
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    check_positive("time step", dt, "s")
    d = float(np.linalg.norm(p1 - p0))
    ta, tc, vp = trapezoid_profile(d, v_max, a_max)
    T = 2 * ta + tc
    t = np.arange(0.0, rest_before + T + rest_after + 0.5 * dt, dt)
    s = np.zeros_like(t)
    tau = t - rest_before
    a = vp / ta if ta > 0 else 0.0
    m1 = (tau > 0) & (tau <= ta)
    s[m1] = 0.5 * a * tau[m1] ** 2
    m2 = (tau > ta) & (tau <= ta + tc)
    s[m2] = 0.5 * a * ta**2 + vp * (tau[m2] - ta)
    m3 = (tau > ta + tc) & (tau <= T)
    r = T - tau[m3]
    s[m3] = d - 0.5 * a * r**2
    s[tau > T] = d
    u = (p1 - p0) / d if d > 0 else np.zeros(3)
    return t, p0[None, :] + s[:, None] * u[None, :]


def read_container_orientation(path: str | os.PathLike, n: int) -> np.ndarray | None:
    """The container's orientation quaternions ``(qx, qy, qz, qw)`` (n, 4) of a trajectory read by
    :func:`slosh_toolkit.files.logs.read_container_path`: CSV columns 5-8 (``t; x; y; z; qx; qy; qz; qw``, as the Bologna
    files) or HDF5 dataset ``orientation`` (n, 4); None when the file has none. The quaternions
    must be finite with norms in [0.9, 1.1]."""
    from slosh_toolkit.files.logs import existing_file, h5_call, h5_dataset, is_hdf5, open_h5
    from slosh_toolkit.files.tables import read_table

    p = existing_file(path, "trajectory")
    if is_hdf5(p):
        with open_h5(p, "trajectory") as f:
            if not h5_call(f"trajectory {str(p)!r}: its members cannot be listed", lambda: "orientation" in f):
                if h5_call(f"trajectory {str(p)!r}: its members cannot be listed",
                           lambda: "position" not in f and "x" in f):  # a trajectory log: its pose's task angles
                    x = h5_dataset(f, "x", "trajectory", 2)
                    if x.shape != (n, 6):
                        raise DataError(f"trajectory log {str(p)!r}: 'x' must have shape ({n}, 6), got {x.shape}")
                    return task_angles_quaternions(x[:, 3:6])
                return None
            q = h5_dataset(f, "orientation", "trajectory", 2)
    else:
        _, data = read_table(p, "trajectory")
        if data.shape[1] < 8:
            return None
        q = data[:, 4:8]
    if q.shape != (n, 4):
        raise DataError(f"trajectory {str(p)!r}: the orientation must have shape ({n}, 4), got {q.shape}")
    norm = np.linalg.norm(q, axis=1)
    bad = ~(np.all(np.isfinite(q), axis=1) & (norm >= 0.9) & (norm <= 1.1))
    if np.any(bad):
        k = int(np.argmax(bad))
        raise DataError(f"trajectory {str(p)!r}: sample {k + 1}'s orientation (columns 5-8, qx qy qz qw) is not a "
                        f"unit quaternion (norm {norm[k]:.6g})")
    return q / norm[:, None]


def task_angles_quaternions(angles: np.ndarray) -> np.ndarray:
    """The container's orientation quaternions ``(qx, qy, qz, qw)`` (N, 4), their frame's z axis the
    container's, of the task angles ``(oz0, oy, oz1)`` (N, 3) [rad] of a trajectory log's pose
    (``R_z(oz0) R_y(oy) R_z(oz1)``, whose x axis is the container's axis: upright at ``oy = pi/2,
    oz1 = pi``), turned by 90 deg about its y axis so that z is the axis."""
    a = np.asarray(angles, float)
    if a.ndim != 2 or a.shape[1] != 3 or not np.all(np.isfinite(a)):
        raise DataError(f"the task angles must be finite (N, 3), got shape {a.shape}")

    def qz(t):
        return np.column_stack([0 * t, 0 * t, np.sin(t / 2), np.cos(t / 2)])

    def qy(t):
        return np.column_stack([0 * t, np.sin(t / 2), 0 * t, np.cos(t / 2)])

    def mul(p, q):  # Hamilton product of (x, y, z, w) rows
        pv, pw, qv, qw = p[:, :3], p[:, 3:], q[:, :3], q[:, 3:]
        return np.column_stack([pw * qv + qw * pv + np.cross(pv, qv), pw * qw - np.sum(pv * qv, axis=1, keepdims=True)])

    n = a.shape[0]
    q = mul(mul(mul(qz(a[:, 0]), qy(a[:, 1])), qz(a[:, 2])), qy(np.full(n, np.pi / 2)))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def container_tilt(quat: np.ndarray) -> np.ndarray:
    """The angle [rad] between the container's axis (the z axis of its frame) and the world
    vertical, of orientation quaternions ``(qx, qy, qz, qw)`` (N, 4), unit norm:

    .. math:: \\beta = \\arccos\\left(1 - 2 (q_x^2 + q_y^2)\\right)
    """
    q = np.asarray(quat, float)
    return np.arccos(np.clip(1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2), -1.0, 1.0))


def read_orientation(path: str | os.PathLike, t: np.ndarray, required: bool = False) -> np.ndarray | None:
    """The orientation of a path (:func:`read_container_orientation`) for ``slosh predict``: upright or
    tilted (the tilting container's model, :mod:`slosh_toolkit.liquid.tilt`, checks the tilt); None
    when the path carries none. Columns 5-8 of a CSV that are no orientation (not unit quaternions)
    are other data, ignored, unless the orientation is ``required`` (then their :class:`DataError`)."""
    try:
        return read_container_orientation(path, t.size)
    except DataError:
        if required:
            raise
        return None


def read_upright_orientation(path: str | os.PathLike, t: np.ndarray, required: bool = False) -> np.ndarray | None:
    """The orientation of a path (:func:`read_container_orientation`) that keeps the container
    upright, within :data:`MAX_UPRIGHT_TILT`; None when the path carries none. A path that tilts the
    container more is refused (:class:`DataError` naming the largest tilt and its time): the
    upright liquid's prediction would under-predict its wall height. Columns 5-8 of a CSV that are
    no orientation (not unit quaternions) are other data, ignored, unless the orientation is
    ``required`` (then their :class:`DataError`)."""
    try:
        quat = read_container_orientation(path, t.size)
    except DataError:
        if required:
            raise
        return None
    if quat is None:
        return None
    tilt = container_tilt(quat)
    k = int(np.argmax(tilt))
    if tilt[k] > MAX_UPRIGHT_TILT:
        raise DataError(f"trajectory {str(path)!r} tilts the container by {math.degrees(tilt[k]):.3g} deg (at t = "
                        f"{t[k]:.6g} s); a prediction holds for a container within "
                        f"{math.degrees(MAX_UPRIGHT_TILT):g} deg of upright")
    return quat
