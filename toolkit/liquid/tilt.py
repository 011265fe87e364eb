"""The liquid in a container that tilts (issue 33): the pendulum's pivot fixed in the container,
driven by the container's whole motion, and the sloshing angle and the wall height measured from
the container's own axis.

The model
---------
The spherical pendulum of eq. 4.9 stands for the first sloshing mode, as in the upright
container; an inviscid liquid does not turn with its container, so the pendulum stays a
pendulum in the world frame (its angles :math:`\\vartheta, \\varphi` as in
:mod:`slosh_toolkit.liquid.pendulum`). What the container's rotation changes:

- the pendulum is driven by the acceleration of its pivot, a point fixed in the container on its
  axis, ``h`` above the path's point (``pivot_height``):

  .. math:: a_p = \\ddot x + \\dot\\omega \\times r + \\omega \\times (\\omega \\times r),
      \\qquad r = h\\, c,

  with :math:`c = R e_z` the container's axis, :math:`\\omega, \\dot\\omega` its angular velocity
  and acceleration in the world frame (from the path's orientation quaternions, differentiated as
  the positions are: :func:`angular_rates`);
- the surface's normal is the pendulum's rod: :math:`n = (-u_x, -u_y, u_z)` with the rod
  direction :math:`u = (\\sin\\vartheta\\sin\\varphi, \\cos\\vartheta, \\sin\\vartheta\\cos\\varphi)` of
  eq. 4.7 (the static equilibrium :math:`u_h = -a_h/g` is the surface's slope). Seen from the
  container, :math:`n_c = R^T n`: the sloshing angle is the angle to the axis,
  :math:`\\alpha_c = \\operatorname{atan2}(\\lVert n_{c,xy} \\rVert, n_{c,z})`, and the slope vector
  is :math:`s_p = -n_{c,xy} / n_{c,z}`;
- the wall height along the axis is the models' (:mod:`slosh_toolkit.liquid.models`) in the
  container's frame: :math:`h_{wall} = R \\lVert K s_p + (1 - K) s_{qs} \\rVert`, the quasi-static
  share from the apparent gravity :math:`m = a_p + g e_z` seen from the container,
  :math:`s_{qs} = -m_{c,xy} / m_{c,z}` (``K = 1``: the planar ``R tan(alpha_c)``). A steady tilt
  :math:`\\beta` gives :math:`R \\tan\\beta`: the liquid stays level while the container leans;
- the yaw paraboloid of ``rotation`` takes the spin about the container's own axis,
  :math:`\\omega \\cdot c`.

Upright (the axis vertical throughout) the model is today's, and :func:`slosh_toolkit.liquid.
prediction.predict` then takes today's code: the same numbers bit for bit.

The model's domain: the container within :data:`MAX_TILT` of upright. Beyond it a steady tilt
alone lifts the liquid by ``R tan(beta)``, more than the radius, and the planar first-mode surface
the pendulum stands for meets the bottom or the rim in the tanks it is used for; such a path is
refused with the tilt and its time.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from slosh_toolkit.errors import DataError

__all__ = ["MAX_TILT", "rotation_matrices", "continuous_quaternions", "angular_rates", "pivot_acceleration",
           "tilted_wall", "check_tilt"]

#: The largest tilt of the container's axis from the vertical the tilted model predicts [rad].
MAX_TILT = math.radians(45.0)


def check_tilt(t: np.ndarray, tilt: np.ndarray, where: str = "the path") -> None:
    """:class:`DataError` when the tilt (N,) [rad] at the times ``t`` [s] leaves the model's domain
    (:data:`MAX_TILT`), naming the largest tilt and its time."""
    k = int(np.argmax(tilt))
    if tilt[k] > MAX_TILT:
        raise DataError(f"{where} tilts the container by {math.degrees(float(tilt[k])):.3g} deg (at t = {t[k]:.6g} s); "
                        f"the tilting liquid's model holds within {math.degrees(MAX_TILT):g} deg of upright "
                        f"(beyond it a steady tilt alone lifts the liquid by more than the radius)")


def continuous_quaternions(quat: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(qx, qy, qz, qw)`` (N, 4) with each sign chosen next to the previous one's
    (``q`` and ``-q`` are one orientation), so that they can be interpolated and differentiated."""
    q = np.array(quat, float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    flip = np.cumsum(np.r_[0, np.sum(q[1:] * q[:-1], axis=1) < 0.0]) % 2 == 1
    q[flip] *= -1.0
    return q


def rotation_matrices(quat: np.ndarray) -> np.ndarray:
    """The container-to-world rotations (N, 3, 3) of unit quaternions ``(qx, qy, qz, qw)`` (N, 4)."""
    x, y, z, w = np.asarray(quat, float).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)], axis=1)


def angular_rates(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The angular velocity and acceleration (N, 3) [rad/s, rad/s^2] in the world frame of the unit
    quaternions ``q`` (N, 4) ``(qx, qy, qz, qw)`` with their first and second time derivatives:

    .. math:: \\omega = 2\\,\\mathrm{vec}(\\dot q \\otimes q^*) = 2 (w \\dot v - \\dot w v + v \\times
        \\dot v), \\qquad \\dot\\omega = 2 (w \\ddot v - \\ddot w v + v \\times \\ddot v)

    (:math:`\\dot q \\otimes \\dot q^*` is a scalar)."""
    v, w = q[:, :3], q[:, 3:4]
    dv, dw = dq[:, :3], dq[:, 3:4]
    ddv, ddw = ddq[:, :3], ddq[:, 3:4]
    return 2.0 * (w * dv - dw * v + np.cross(v, dv)), 2.0 * (w * ddv - ddw * v + np.cross(v, ddv))


def pivot_acceleration(acc: np.ndarray, Rm: np.ndarray, omega: np.ndarray, omega_dot: np.ndarray,
                       h: float) -> np.ndarray:
    """The acceleration (N, 3) [m/s^2] of the point ``h`` [m] up the container's axis from the path's
    point, whose acceleration is ``acc`` (N, 3): :math:`a + \\dot\\omega \\times r + \\omega \\times
    (\\omega \\times r)`, :math:`r = h R e_z` (``Rm`` (N, 3, 3) container to world)."""
    if h == 0.0:
        return np.asarray(acc, float).copy()
    r = h * Rm[:, :, 2]
    return acc + np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))


@functools.lru_cache(maxsize=None)
def _tilted_function() -> ca.Function:
    """``(p[4], a[3], Rm[9] row-major, spin, cfg[4] = [R, K, rotation (0/1), g]) -> (wall [m],
    alpha_c [rad])``: the module's wall height and the sloshing angle from the container's axis."""
    p, a, Rm, spin, cfg = ca.SX.sym("p", 4), ca.SX.sym("a", 3), ca.SX.sym("Rm", 9), ca.SX.sym("spin"), ca.SX.sym("cfg", 4)
    R, K, rot, g = cfg[0], cfg[1], cfg[2], cfg[3]
    st, ct, sp, cp = ca.sin(p[0]), ca.cos(p[0]), ca.sin(p[2]), ca.cos(p[2])
    n = ca.vertcat(-st * sp, -ct, st * cp)  # the surface's normal in the world frame
    M = ca.reshape(Rm, 3, 3).T  # row-major -> the matrix
    nc = ca.mtimes(M.T, n)
    mc = ca.mtimes(M.T, a + ca.vertcat(0, 0, g))  # the apparent gravity's normal, seen from the container
    sx, sy = -nc[0] / ca.fmax(nc[2], 0.02), -nc[1] / ca.fmax(nc[2], 0.02)
    qx, qy = -mc[0] / mc[2], -mc[1] / mc[2]
    hx, hy = K * sx + (1 - K) * qx, K * sy + (1 - K) * qy
    h = R * ca.sqrt(hx ** 2 + hy ** 2) + rot * R ** 2 * spin ** 2 / (4 * g)
    alpha = ca.atan2(ca.sqrt(nc[0] ** 2 + nc[1] ** 2), nc[2])
    return ca.Function("tilted_wall", [p, a, Rm, spin, cfg], [h, alpha])


@functools.lru_cache(maxsize=8)
def _tilted_map(n: int) -> ca.Function:
    return _tilted_function().map(n)


_BLOCK = 1 << 16  # rows of one evaluation


def tilted_wall(P: np.ndarray, acc: np.ndarray, Rm: np.ndarray, spin: np.ndarray | None, K: float,
                radius: float, rotation: bool, g: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """The wall height along the container's axis [m] and the sloshing angle from it [rad], (N,)
    each, of the pendulum states ``P`` (N, 4) driven by the pivot's acceleration ``acc`` (N, 3)
    in the container of orientations ``Rm`` (N, 3, 3) (module notes; ``radius`` [m], the modal gain
    ``K`` [-] (1: planar), the paraboloid of the axial ``spin`` (N,) [rad/s] with ``rotation``)."""
    n = P.shape[0]
    cfg = np.array([radius, K, 1.0 if rotation else 0.0, g])
    wall, alpha = np.empty(n), np.empty(n)
    for s in range(0, n, _BLOCK):
        e = min(s + _BLOCK, n)
        w = np.zeros((1, e - s)) if spin is None else np.asarray(spin[s:e], float)[None, :]
        h, a = _tilted_map(e - s)(P[s:e].T, np.asarray(acc[s:e], float).T, Rm[s:e].reshape(e - s, 9).T, w, cfg)
        wall[s:e], alpha[s:e] = np.asarray(h).ravel(), np.asarray(a).ravel()
    return wall, alpha
