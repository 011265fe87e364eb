"""Plans that let the container tilt (issue 33, 2: PlanConfig.max_tilt, slosh plan --max-tilt, task
files' max_tilt_deg): the limit holds on the liquid's angle to the container's axis, the tilt
within its bound, the arrival upright and calm, and the motion faster than upright; the option's
checks; the geometric baseline's rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clihelp import slosh


@pytest.fixture(scope="module")
def plans():
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig

    lim = math.radians(10.0)
    return (plan_motion(scenario="thesis-sim", cfg=PlanConfig(alpha_lim=lim)),
            plan_motion(scenario="thesis-sim", cfg=PlanConfig(alpha_lim=lim, max_tilt=math.radians(20.0))))


def test_a_tilted_plan_holds_the_limit_to_the_axis_arrives_upright_and_calm_and_is_faster(plans):
    from slosh_toolkit.planning.planner import amplitude

    up, tp = plans
    s = tp.summary()
    assert s["peak_alpha_deg"] <= 10.0 + 0.05  # the angle to the container's axis
    assert s["peak_tilt_deg"] <= 20.0 + 0.05 and s["peak_tilt_deg"] > 10.0  # it does lean
    assert max(s["arrival_tilt_deg"]) <= 0.1
    assert math.degrees(amplitude(tp.p[int(round(tp.arrivals[-1] / tp.cfg.Ts))], tp.params.wn)) <= 1.0 + 1e-6
    assert tp.motion_time <= 0.75 * up.motion_time  # measured: 0.824 against 1.172 s (30 % faster)
    # upright, the angle to the axis is the sloshing angle; tilted, the world angle is not what is bounded
    np.testing.assert_allclose(up.alpha, np.arctan2(np.sqrt(np.cos(up.p[:, 0]) ** 2 + (np.sin(up.p[:, 0]) * np.sin(up.p[:, 2])) ** 2),
                                                    np.sin(up.p[:, 0]) * np.cos(up.p[:, 2])), atol=1e-12)
    assert "peak_tilt_deg" not in up.summary()


def test_the_tilted_plans_log_carries_the_angle_to_the_axis(plans, tmp_path):
    import h5py

    _, tp = plans
    tp.write(tmp_path / "t.h5")
    with h5py.File(tmp_path / "t.h5") as f:
        np.testing.assert_allclose(f["alpha"][()], tp.alpha)


@pytest.mark.parametrize("argv, words", [
    (["plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--max-tilt", "50", "--out", "p.h5"], ("container tilt", "45")),
    (["plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--max-tilt", "-1", "--out", "p.h5"], ("container tilt",)),
])
def test_plan_refuses_a_tilt_beyond_the_models_domain(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    r = slosh(capsys, *argv)
    assert r.code == 2 and all(w in r.err for w in words), r.err


def test_task_files_take_max_tilt_deg_and_refuse_a_bad_one(tmp_path):
    from slosh_toolkit.errors import InputError
    from slosh_toolkit.robots.task import load_task, shipped_task

    text = shipped_task("ur5_pick_place").read_text()
    assert load_task(shipped_task("ur5_pick_place")).max_tilt == 0.0
    for value, ok in (("20", True), ("0", True), ("46", False), ("\"x\"", False)):
        p = tmp_path / f"t{value.strip(chr(34))}.toml"
        p.write_text(f"max_tilt_deg = {value}\n" + text)
        if ok:
            assert load_task(p).max_tilt == pytest.approx(math.radians(float(value)))
        else:
            with pytest.raises(InputError, match="max_tilt_deg"):
                load_task(p)


def test_the_geometric_rule_levels_a_steady_acceleration():
    """Along a steady acceleration the apparent gravity's axis is the liquid's normal: the angle to
    it vanishes, the tilt is atan(a / g)."""
    from slosh_toolkit.experiments.tilt_frontier import rule_angles
    from slosh_toolkit.liquid.pendulum import rest_state

    class Robot:
        def jac_np(self, q):
            return np.eye(6)

        def jdot_qd_np(self, q, qd):
            return np.zeros(6)

    a, g = 2.0, 9.81
    qdd = np.tile([a, 0, 0, 0, 0, 0], (5, 1))
    p = np.tile(rest_state(), (5, 1))
    p[:, 2] = -math.atan(a / g)  # the pendulum's steady deflection under a_x (eq. 4.9's equilibrium)
    rel, tilt = rule_angles(Robot(), np.zeros((5, 6)), np.zeros((5, 6)), qdd, p, g)
    np.testing.assert_allclose(rel, 0.0, atol=1e-9)
    np.testing.assert_allclose(tilt, math.atan(a / g), atol=1e-12)
