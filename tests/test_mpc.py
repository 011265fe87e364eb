"""The ``mpc`` controller (docs/mpc.md): its condensed problem against the model stepped
directly, its solutions' constraints on seeded random states, and closed loops that hold the
limit, stop calm and are faster than the thesis's reactive controller where the MPC is."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clihelp import slosh
from slosh_toolkit.control.mpc import MPCConfig, MPCSolver, axis_matrices, axis_problem
from slosh_toolkit.control.mpc_controller import axis_states, motion_frame
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.liquid.pendulum import SloshParams

LIMIT_TOL_DEG = 0.05  # the margin on the true peak
PRM = SloshParams(wn=20.84, xi=0.017, mass=0.0546)


@pytest.mark.parametrize("kw, fragment", [
    ({"h": 0.0}, "node duration"), ({"N": 1}, "nodes N"), ({"N": 2.5}, "nodes N"), ({"sides": 3}, "sides"),
    ({"w_pos": -1.0}, "w_pos"), ({"a_max": math.inf}, "a_max"), ({"cross_share": 1.0}, "cross_share"),
    ({"w_slosh": math.nan}, "w_slosh"), ({"v_max_z": 0.0}, "v_max_z"),
])
def test_bad_configurations_name_the_quantity(kw, fragment):
    with pytest.raises(ParameterError, match=fragment):
        MPCConfig(**kw)


def test_condensed_predictions_match_the_stepped_model():
    cfg = MPCConfig(N=12)
    p = axis_problem(PRM.wn, PRM.xi, PRM.L, cfg)
    Ad, Bd = axis_matrices(PRM.wn, PRM.xi, PRM.L, cfg.h)
    rng = np.random.default_rng(7)
    for _ in range(20):
        x0, u = rng.normal(size=4), rng.normal(size=cfg.N)
        X = (p.Phi @ x0 + p.G @ u).reshape(cfg.N, 4)
        x = x0
        for k in range(cfg.N):
            x = Ad @ x + Bd * u[k]
            np.testing.assert_allclose(X[k], x, rtol=1e-10, atol=1e-12)


def test_the_discrete_model_is_the_linear_pendulum():
    """A constant acceleration a settles the deviation at a / (L wn^2) = a / g (eq. 4.10)."""
    Ad, Bd = axis_matrices(PRM.wn, PRM.xi, PRM.L, 0.04)
    x = np.zeros(4)
    for _ in range(3000):
        x = Ad @ x + Bd * 1.0
    assert x[2] == pytest.approx(1.0 / PRM.g, rel=1e-6)


def test_solutions_hold_their_constraints_on_random_states():
    """On seeded random reachable states (error up to 0.8 m, speeds up to 1 m/s, liquid within
    the limit): no NaN, the bounds, the speeds and every node's envelope polygon hold."""
    cfg = MPCConfig()
    p = axis_problem(PRM.wn, PRM.xi, PRM.L, cfg)
    s = MPCSolver(p)
    rng = np.random.default_rng(11)
    r = math.radians(10.0)
    A = p.rows()
    solved = 0
    for _ in range(40):
        x0 = np.array([rng.uniform(-0.8, 0.0), rng.uniform(-0.3, 1.0), rng.uniform(-0.3, 0.3) * r, 0.0])
        sol = s.solve(x0, r)
        assert np.all(np.isfinite(sol.u))
        if not sol.ok:
            continue
        solved += 1
        lo, hi = p.bounds(x0, r, cfg.v_max)
        rows = A @ sol.u
        assert np.all(rows <= hi + 1e-6) and np.all(rows >= lo - 1e-6)
        assert np.all(np.abs(sol.u) <= cfg.a_max + 1e-9)
    assert solved >= 36


def test_motion_frame_and_axis_states():
    f = motion_frame([0.0, 0.0], [0.0, 2.0])
    np.testing.assert_allclose(f, [0.0, 1.0])
    assert np.allclose(motion_frame([1.0, 1.0], [1.0, 1.0 + 1e-5], previous=f), f)
    # along +y: the y error and dtheta are the along-axis states; x and -dphi the across ones
    xp, xq = axis_states([0.0, -1.0, 0, 0], [0.1, 0.2, 0, 0], [0.0, 0.0, 0, 0], [0.01, 0.02, 0.03, 0.04], f)
    np.testing.assert_allclose(xp, [-1.0, 0.2, 0.01, 0.02])
    np.testing.assert_allclose(xq, [0.0, -0.1, 0.03, 0.04])


@pytest.mark.parametrize("deg", [10.0, 15.0])
def test_the_mpc_is_faster_than_reactive_and_holds_the_limit(deg):
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import SimConfig, simulate

    runs = {c: simulate(SimConfig(alpha_lim=math.radians(deg), controller=c, solver="c", t_max=6.0),
                        controller_factory=c_controller_factory()) for c in ("mpc", "reactive")}
    m = runs["mpc"]
    assert math.degrees(float(np.max(m.alpha))) <= deg + LIMIT_TOL_DEG
    assert math.isfinite(m.motion_time()) and m.motion_time() < runs["reactive"].motion_time()
    assert math.degrees(float(np.max(m.alpha[-100:]))) <= 1.0  # calm at rest
    assert m.attrs["mode"] == "mpc" and m.attrs["mpc_solve_ms"]["periods"] > 100


def test_slosh_simulate_takes_the_mpc(tmp_path, capsys):
    out = tmp_path / "r.h5"
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--controller", "mpc", "--alpha-lim", "10", "--solver", "c", "--t-max", "4",
              "--out", str(out))
    assert r.code == 0, r.err
    assert "mpc controller" in r.out and "MPC" in r.out and out.exists()
