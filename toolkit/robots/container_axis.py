"""The container's axis on any robot, from the task vector's ZYZ angles: the axis as a CasADi
Function of the joints and its second time derivative along a joint motion (a tilting container:
:mod:`slosh_toolkit.liquid.tilt` is the model; the plan's rows, :mod:`slosh_toolkit.planning.axis`;
the pendulum's pivot up the axis, :mod:`slosh_toolkit.control.plant`)."""

from __future__ import annotations

import functools

import casadi as ca

__all__ = ["axis_function", "axis_acceleration"]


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


def axis_acceleration(robot, q, qd, u):
    """The second time derivative (3,) [1/s^2] of the container's unit axis along the motion
    ``(q, qd, u)`` (SX): ``J_c u + (d/dt J_c) qd`` with ``J_c`` the axis' Jacobian in the joints
    (:func:`axis_function`, the task vector's ZYZ angles)."""
    n = q.numel()
    qs, qds = ca.SX.sym("qs", n), ca.SX.sym("qds", n)
    Jc = ca.jacobian(axis_function(id(robot), robot)(qs), qs)
    f = ca.Function("axis_acc", [qs, qds], [Jc, ca.mtimes(ca.jacobian(ca.mtimes(Jc, qds), qs), qds)])
    J, b = f(q, qd)
    return ca.mtimes(J, u) + b
