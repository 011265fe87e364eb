"""The shaped controller (toolkit/control/shaping.py): its pieces, and in closed loop that it stops at
tight limits where the reactive controller cannot, and is the reactive controller at loose ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slosh_toolkit.errors import ParameterError
from slosh_toolkit.control.shaping import ShapedReference, ShapingConfig, nominal_limits, predicted_peak, zv_shaper


def test_zv_shaper_cancels_the_damped_mode():
    wn, xi, Ts = 22.65, 0.012, 0.004
    D, A1, A2 = zv_shaper(wn, xi, Ts)
    wd = wn * math.sqrt(1 - xi * xi)
    assert D == round(math.pi / (wd * Ts)) == 35
    assert A1 + A2 == pytest.approx(1.0, abs=1e-15) and A1 > A2 > 0
    # the residual vibration of the two impulses (continuous delay) is zero
    t2 = math.pi / wd
    re = A1 + A2 * math.exp(xi * wn * t2) * math.cos(wd * t2)
    assert abs(re) < 1e-12


def test_predicted_peak_and_nominal_limits():
    x0, xt = np.zeros(4), np.array([0.3, 0.4, 0.0, 0.0])
    a_max = np.array([1.28, 1.28, 1.28, 3.0])
    # y limits: s = 1.28 / 0.4, a_h = s * 0.5 = 1.6 m/s^2
    assert predicted_peak(x0, xt, a_max, 9.81) == pytest.approx(math.atan2(3.2, 9.81), rel=1e-12)
    lim = nominal_limits(x0, xt, a_max, 1.0)
    assert lim[0] == pytest.approx(0.6) and lim[1] == pytest.approx(0.8) and lim[2] == 1.28 and lim[3] == 3.0
    # the straight line's horizontal acceleration is capped at a_h
    s = min(lim[i] / abs(xt[i]) for i in (0, 1))
    assert s * 0.5 == pytest.approx(1.0)
    assert predicted_peak(x0, x0, a_max, 9.81) == 0.0


@pytest.mark.parametrize("kw, name", [({"rho": 0.5}, "rho"), ({"k_s": math.nan}, "k_s"), ({"k_tail": 0.9}, "k_tail"),
                                      ({"max_delay": 0}, "max_delay")])
def test_shaping_config_validation(kw, name):
    with pytest.raises(ParameterError, match=name):
        ShapingConfig(**kw)


def test_reference_modes_and_bad_delay():
    common = dict(Ts=0.004, xd_max=(0.82,) * 3 + (1.5,), xdd_max=(1.28,) * 3 + (3.0,), wn=22.65, xi=0.012, g=9.81,
                  x_target=np.array([0.0, 0.7, 0.0, 0.0]))
    x0 = np.zeros(4)
    r = ShapedReference(alpha_lim=math.radians(15), **common)
    r.update(x0, np.zeros(4))
    assert r.mode == "reactive"  # predicted 14.6 deg < 1.2 * 15
    r = ShapedReference(alpha_lim=math.radians(7), **common)
    xr, vr = r.update(x0, np.zeros(4))
    assert r.mode == "shaped" and not r.tail and np.all(np.isfinite(xr))
    r = ShapedReference(alpha_lim=math.radians(7), **common)
    r.update(x0, np.array([0.0, 0.1, 0.0, 0.0]))  # not at rest: the reactive reference
    assert r.mode == "reactive"
    with pytest.raises(ParameterError, match="max_delay"):
        ShapedReference(alpha_lim=math.radians(7), **{**common, "wn": 0.5})


def test_shaped_reference_reaches_the_target_with_capped_acceleration():
    """Fed with its own reference (perfect tracking), the shaped reference is a straight line
    whose horizontal acceleration never exceeds the cap and which ends at the target at rest."""
    lim = math.radians(7)
    xt = np.array([0.1, 0.6, -0.2, 0.5])
    r = ShapedReference(0.004, (0.82,) * 3 + (1.5,), (1.28,) * 3 + (3.0,), lim, 22.65, 0.012, 9.81, xt)
    x, v = np.zeros(4), np.zeros(4)
    acc = []
    for _ in range(2000):
        xn, vn = r.update(x, v)
        acc.append(np.hypot(*(vn[:2] - v[:2])) / 0.004)
        x, v = xn, vn
        if r.tail and np.max(np.abs(x - xt)) < 1e-12 and np.max(np.abs(v)) < 1e-12:
            break
    assert r.mode == "shaped" and r.tail
    np.testing.assert_allclose(x, xt, atol=1e-9)
    assert max(acc) <= 9.81 * math.tan(lim) / 1.15 * (1 + 1e-9)


@pytest.fixture(scope="module")
def runs():
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import SimConfig, residual_slosh_time, simulate

    out = {}
    for ctrl, lim in (("shaped", 7.0), ("shaped", 15.0), ("reactive", 15.0)):
        res = simulate(SimConfig(scenario="thesis-sim", alpha_lim=math.radians(lim), solver="c", controller=ctrl,
                                 t_max=10.0), controller_factory=c_controller_factory())
        out[(ctrl, lim)] = (res, residual_slosh_time(res))
    return out


def test_shaped_stops_at_7_deg_with_calm_liquid(runs):
    res, resid = runs[("shaped", 7.0)]
    s = res.summary()
    assert res.attrs["mode"] == "shaped" and s["controller"] == "shaped"
    assert s["stopped"] and s["final_error"] <= 1e-3
    assert s["peak_alpha"] <= math.radians(7.25)
    assert resid < 0.5  # the reactive controller leaves 6-8 s of sloshing above 1 deg
    assert np.all(res.status == 0)


def test_shaped_is_the_reactive_controller_at_loose_limits(runs):
    a, _ = runs[("shaped", 15.0)]
    b, _ = runs[("reactive", 15.0)]
    assert a.attrs["mode"] == "reactive"
    np.testing.assert_array_equal(a.q, b.q)


def test_cli_simulate_controller(capsys, tmp_path):
    from clihelp import assert_bad_input, slosh

    r = slosh(capsys, "simulate", "--scenario", "thesis-exp", "--alpha-lim", "5", "--controller", "shaped", "--solver",
              "c", "--out", tmp_path / "s.h5", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["mode"] == "shaped" and d["stopped"] and d["peak_alpha_deg"] <= 5.25
    assert_bad_input(slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "5", "--controller", "fast",
                           "--out", tmp_path / "x.h5"), "--controller")


def test_shaped_stops_with_a_model_error():
    """The plant's wn 5 % above the model's: still stops within the limit (+0.25 deg)."""
    from dataclasses import replace

    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.robots.scenarios import get_container
    from slosh_toolkit.control.simulator import SimConfig, simulate

    model = get_container("mug").params()
    res = simulate(SimConfig(scenario="thesis-sim", alpha_lim=math.radians(5), solver="c", controller="shaped",
                             t_max=10.0), plant_params=replace(model, wn=1.05 * model.wn),
                   controller_factory=c_controller_factory())
    s = res.summary()
    assert s["stopped"] and s["final_error"] <= 1e-3 and s["peak_alpha"] <= math.radians(5.25)
    assert res.params.wn == model.wn and res.attrs["plant_prm"][0] == pytest.approx(1.05 * model.wn)
