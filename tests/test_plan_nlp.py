"""The block-assembled derivatives of the planner's NLP (toolkit/planning/plan_nlp.py) against CasADi's own
AD of the same NLP, on seeded random points, and the planner's problem blocks."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from slosh_toolkit.planning.planner import PlanConfig, LegProblem
from slosh_toolkit.planning.plan_nlp import Block, BlockNLP
from slosh_toolkit.robots.irb140 import IRB140
from slosh_toolkit.errors import ParameterError


def _toy_nlp(free_time: bool):
    """Two groups of a small nonlinear block (nz=2, nw=3) and a terminal constraint."""
    w, zn, T = ca.SX.sym("w", 3), ca.SX.sym("zn", 2), ca.SX.sym("T")
    blocks = []
    for count, share in ((3, 0.1), (2, 0.2)):
        h = share * T
        c = ca.vertcat(w[0] + h * ca.sin(w[1]) * w[2] - zn[0], w[1] + h * w[2] ** 2 * ca.cos(w[0]) - zn[1],
                       ca.exp(0.1 * w[0] * w[1]) + h * h * w[2])
        fn = ca.Function(f"toy{count}", [w, zn, T], [c, 0.3 * w[2] ** 2 + 0.1 * w[0] * w[2]])
        blocks.append(Block(count, fn, np.full(3, -1.0), np.full(3, 1.0), ("dyn", "dyn", "other")))
    z = ca.SX.sym("z", 2)
    final = ca.Function("final", [z], [ca.vertcat(z[0] ** 2 * z[1], ca.sin(z[0] + z[1]))])
    return BlockNLP(blocks, final, [-1, -1], [1, 1], 2, 3, T=None if free_time else 1.7, final_labels=("end", "end"))


@pytest.mark.parametrize("free_time", [True, False])
def test_block_derivatives_equal_casadi_ad(free_time):
    nlp = _toy_nlp(free_time)
    x, lam_f = nlp.x, ca.MX.sym("lf")
    lam_g = ca.MX.sym("lg", nlp.ng)
    ref_j = ca.Function("j", [x], [ca.jacobian(nlp.g, x)])
    ref_g = ca.Function("g", [x], [ca.gradient(nlp.f, x)])
    ref_h = ca.Function("h", [x, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * nlp.f + ca.dot(lam_g, nlp.g), x)[0])])
    rng = np.random.default_rng(7)
    for _ in range(20):
        xv = rng.normal(size=nlp.nx)
        lf, lg = rng.normal(), rng.normal(size=nlp.ng)
        J = np.asarray(ca.densify(nlp.jac_g(xv, [])[1]))
        G = np.asarray(nlp.grad_f(xv, [])[1]).ravel()
        H = np.asarray(ca.densify(nlp.hess_lag(xv, [], lf, lg)))
        np.testing.assert_allclose(J, np.asarray(ca.densify(ref_j(xv))), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(G, np.asarray(ref_g(xv)).ravel(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(H, np.asarray(ca.densify(ref_h(xv, lf, lg))), rtol=1e-12, atol=1e-12)
        assert np.all(np.tril(H, -1) == 0)  # ipopt's upper triangle


def test_violations_name_the_kind_of_row():
    nlp = _toy_nlp(True)
    v = nlp.violations(np.full(nlp.nx, 3.0))
    assert set(v) == {"dyn", "other", "end"} and all(val >= 0 for val in v.values())
    assert nlp.rows("end").tolist() == [nlp.ng - 2, nlp.ng - 1]


def test_planner_block_derivatives_equal_casadi_ad_on_the_robot():
    """The real interval block (kinematics, pendulum, limit, upright) of a short problem."""
    robot = IRB140()
    pb = LegProblem(robot, ((22.65, 0.012, 9.81),), 6, math.radians(5.0), 1e-6, 3)
    fn, lb, ub, labels = pb.interval(2, 2, 1.0 / 3, 1e-3)
    ff, lbf, ubf, fl = pb.final(22.65, 0.01, 1e-3)
    nlp = BlockNLP([Block(3, fn, lb, ub, labels)], ff, lbf, ubf, pb.nz, pb.nw, final_labels=fl)
    x, lam_g = nlp.x, ca.MX.sym("lg", nlp.ng)
    ref_h = ca.Function("h", [x, lam_g], [ca.triu(ca.hessian(nlp.f + ca.dot(lam_g, nlp.g), x)[0])])
    ref_j = ca.Function("j", [x], [ca.jacobian(nlp.g, x)])
    rng = np.random.default_rng(3)
    for _ in range(3):
        xv = rng.normal(scale=0.3, size=nlp.nx)
        xv[0] = 1.0 + abs(xv[0])
        xv[1 + 12 + pb.nw * np.arange(4)] += math.pi / 2  # theta near the vertical (eq. 4.9 divides by sin)
        lg = rng.normal(size=nlp.ng)
        H = np.asarray(ca.densify(nlp.hess_lag(xv, [], 1.0, lg)))
        Href = np.asarray(ca.densify(ref_h(xv, lg)))
        assert np.abs(Href).max() > 1e-3  # a non-trivial Hessian
        np.testing.assert_allclose(H, Href, rtol=1e-9, atol=1e-12)
        J = np.asarray(ca.densify(nlp.jac_g(xv, [])[1]))
        np.testing.assert_allclose(J, np.asarray(ca.densify(ref_j(xv))), rtol=1e-10, atol=1e-10)
    assert {"dynamics", "limit", "upright", "calm arrival"} == set(nlp.labels)


@pytest.mark.parametrize("kw", [{"alpha_lim": 0.0}, {"alpha_lim": 2.0}, {"residual": 0.0}, {"Ts": 0.0},
                                {"intervals": 4}, {"step": 1.0}, {"check": 1e-4}, {"max_iter": 0},
                                {"margin": -1.0}, {"wn_scales": ()}, {"wn_scales": (0.1,)}])
def test_plan_config_rejects_bad_values(kw):
    with pytest.raises(ParameterError):
        PlanConfig(**kw)


def test_the_planners_ipopt_options_keep_a_nan_trial_point_quiet(capfd):
    """ipopt cuts back a step whose trial point evaluates to NaN (as some emergency-stop solves
    meet): with the planners' options CasADi prints no warning for it, and the solve succeeds."""
    from slosh_toolkit.planning.planner import IPOPT_OPTIONS

    x = ca.MX.sym("x")
    solver = ca.nlpsol("nan_trial", "ipopt", {"x": x, "f": (x + 3) ** 2, "g": ca.log(x)}, dict(IPOPT_OPTIONS))
    res = solver(x0=1.0, lbg=-2.0, ubg=1.0)
    assert solver.stats()["success"] and float(res["x"]) == pytest.approx(math.exp(-2.0), rel=1e-5)
    assert "NaN detected" not in capfd.readouterr().err
