"""The container's axis along a joint motion, for plans that let the container tilt
(:class:`slosh_toolkit.planning.planner.PlanConfig` ``max_tilt``): the liquid's angle to the axis and
the axis' tilt from the vertical (the axis itself: :func:`slosh_toolkit.robots.container_axis.axis_function`;
:mod:`slosh_toolkit.liquid.tilt` is the model; the pendulum's pivot sits ``pivot_height`` up the
axis, :func:`slosh_toolkit.control.plant.plant_function`)."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from slosh_toolkit.robots.container_axis import axis_function, joint_pivot_acceleration

__all__ = ["axis_function", "axis_angle", "tilt_angle", "pivot_kinematics", "upright_function"]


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


@functools.lru_cache(maxsize=8)
def pivot_kinematics(robot_key: int, robot, pivot: float = 0.0) -> ca.Function:
    """``(q, qd, u, h) -> A (9)``: the acceleration (x, y, z) of the pendulum's pivot, ``pivot`` [m]
    up the container's axis from the task point, at ``tau = 0, h/2, h`` of the exact motion
    ``q + qd tau + u tau^2 / 2`` (the plant's, :mod:`slosh_toolkit.control.plant`)."""
    n = robot.n_joints
    q, qd, u, h = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("u", n), ca.SX.sym("h")

    taus = (0.0, 0.5 * h, h)
    return ca.Function("kin", [q, qd, u, h], [ca.vertcat(*(
        joint_pivot_acceleration(robot, q + qd * t + 0.5 * u * t ** 2, qd + u * t, u, pivot) for t in taus))])


@functools.lru_cache(maxsize=8)
def upright_function(robot_key: int, robot) -> ca.Function:
    """``q -> (cos(oy), sin(oz1))``: zero when the container is upright."""
    q = ca.SX.sym("q", robot.n_joints)
    x = robot.fk(q)
    return ca.Function("upright", [q], [ca.vertcat(ca.cos(x[4]), ca.sin(x[5]))])
