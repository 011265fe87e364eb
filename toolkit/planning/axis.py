"""The container's axis along a joint motion, for plans that let the container tilt
(:class:`slosh_toolkit.planning.planner.PlanConfig` ``max_tilt``): the axis as a CasADi Function of
the joints, the liquid's angle to it and the axis' tilt from the vertical
(:mod:`slosh_toolkit.liquid.tilt` is the model; the pendulum's pivot here is the task point, the
simulator's plant's fulcrum)."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

__all__ = ["axis_function", "axis_angle", "tilt_angle"]


@functools.lru_cache(maxsize=8)
def axis_function(robot_key: int, robot) -> ca.Function:
    """``q -> c (3)``: the container's axis in the world frame, from the task vector's ZYZ angles
    ``(oz0, oy, oz1)`` (``R_z(oz0) R_y(oy) R_z(oz1) e_x``: the task frame's x axis, vertical when
    upright, ``oy = pi/2, oz1 = pi``, on every robot)."""
    q = ca.SX.sym("q", robot.n_joints)
    x = robot.fk(q)
    a, b, c = x[3], x[4], x[5]
    v = ca.vertcat(ca.cos(b) * ca.cos(c), ca.sin(c), -ca.sin(b) * ca.cos(c))
    return ca.Function("axis", [q], [ca.vertcat(ca.cos(a) * v[0] - ca.sin(a) * v[1],
                                                ca.sin(a) * v[0] + ca.cos(a) * v[1], v[2])])


def axis_angle(robot, Q, P) -> np.ndarray:
    """The liquid's angle to the container's axis [rad] (K,) of joint positions ``Q`` (K, n) and
    pendulum states ``P`` (K, 4) (:mod:`slosh_toolkit.liquid.tilt`; upright: the sloshing angle)."""
    C = np.asarray(axis_function(id(robot), robot).map(Q.shape[0])(np.asarray(Q, float).T)).T
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    st, ct, sp, cp = np.sin(P[:, 0]), np.cos(P[:, 0]), np.sin(P[:, 2]), np.cos(P[:, 2])
    d = -st * sp * C[:, 0] - ct * C[:, 1] + st * cp * C[:, 2]
    return np.arccos(np.clip(d, -1.0, 1.0))


def tilt_angle(robot, Q) -> np.ndarray:
    """The container's tilt from the vertical [rad] (K,) of joint positions ``Q`` (K, n)."""
    C = np.asarray(axis_function(id(robot), robot).map(Q.shape[0])(np.asarray(Q, float).T)).T
    return np.arccos(np.clip(C[:, 2] / np.linalg.norm(C, axis=1), -1.0, 1.0))
