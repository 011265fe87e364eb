"""The container's axis on any robot, from the task vector's ZYZ angles: the axis as a CasADi
Function of the joints and its second time derivative along a joint motion (a tilting container:
:mod:`slosh_toolkit.liquid.tilt` is the model; the plan's rows, :mod:`slosh_toolkit.planning.axis`;
the pendulum's pivot up the axis, :mod:`slosh_toolkit.control.plant`)."""

from __future__ import annotations

import functools

import casadi as ca

__all__ = ["axis_function", "axis_acceleration", "joint_pivot_acceleration"]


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


def joint_pivot_acceleration(robot, q, qd, u, pivot: float = 0.0, axis_acc=None):
    r"""The acceleration (3,) [m/s^2] of the pendulum's pivot ``pivot`` [m] up the container's axis
    from the task point, along the motion ``(q, qd, u)`` (SX):

    .. math:: a_p = J(q)_{xyz}\, u + \dot J(q, \dot q)_{xyz}\, \dot q + h\, \ddot c

    (:mod:`slosh_toolkit.liquid.tilt`; ``pivot`` 0, the task point, gives the thesis's ``J u +
    Jdot qd`` without building ``c''``). ``axis_acc``: ``c''`` when the caller has it already. The
    one formula of the plant (:mod:`slosh_toolkit.control.plant`) and the planner
    (:func:`slosh_toolkit.planning.axis.pivot_kinematics`); the joint-space form of
    :func:`slosh_toolkit.liquid.tilt.pivot_acceleration`."""
    a = (ca.mtimes(robot.jac(q), u) + robot.jdot_qd(q, qd))[0:3]
    if pivot == 0.0:
        return a
    return a + pivot * (axis_acceleration(robot, q, qd, u) if axis_acc is None else axis_acc)
