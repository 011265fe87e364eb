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


def test_the_tilted_plans_pendulum_pivots_at_the_fill_depth_and_the_pivot_matters(plans):
    """The pivot of the validated tilting model (the free surface: the mug's 50 mm fill) is the plan's;
    a plan for the pivot at the task point spills far beyond the limit with the true pivot."""
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig, replay_peak

    _, tp = plans
    assert tp.summary()["pivot_height"] == pytest.approx(0.050, abs=1e-12)
    u = tp.qdd[:-1]
    assert math.degrees(replay_peak(tp.robot, tp.q[0], u, tp.params, tp.cfg.Ts, tilted=True, pivot=0.05)) <= 10.05
    naive = plan_motion(scenario="thesis-sim", cfg=PlanConfig(alpha_lim=math.radians(10.0), max_tilt=math.radians(20.0),
                                                             pivot_height=0.0))
    assert naive.summary()["pivot_height"] == 0.0 and naive.summary()["peak_alpha_deg"] <= 10.05
    wrong = replay_peak(naive.robot, naive.q[0], naive.qdd[:-1], naive.params, naive.cfg.Ts, tilted=True, pivot=0.05)
    assert math.degrees(wrong) > 20.0  # measured: 36 deg
    assert tp.motion_time <= naive.motion_time + 0.02  # the right pivot costs little time (measured: 8 ms)


def test_the_robust_pivot_plan_holds_the_limit_for_every_pivot_of_its_spread(plans):
    """``--robust-pivot``: the limit for the pivot 10 mm below, at and above the planned one at once;
    the nominal plan breaks it there (measured at 40 intervals: 0.864 s against 0.832 s)."""
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig

    _, tp = plans
    assert math.degrees(max(tp.pivot_error_peaks((-0.01, 0.01)).values())) > 15.0  # measured: 17-19 deg
    rp = plan_motion(scenario="thesis-sim", cfg=PlanConfig(alpha_lim=math.radians(10.0), max_tilt=math.radians(20.0),
                                                          robust_pivot=0.01, intervals=24))
    peaks = rp.pivot_error_peaks((-0.01, -0.005, 0.0, 0.005, 0.01))
    assert max(math.degrees(v) for v in peaks.values()) <= 10.05, peaks
    assert rp.summary()["pivot_height"] == pytest.approx(0.05) and max(rp.summary()["arrival_tilt_deg"]) <= 0.1
    assert rp.motion_time >= tp.motion_time - 0.02 and rp.motion_time <= 1.15 * tp.motion_time
    with pytest.raises(Exception, match="robust_pivot"):
        PlanConfig(max_tilt=0.1, robust_pivot=0.5)


def test_the_axis_acceleration_is_the_second_derivative_of_the_axis():
    import casadi as ca

    from slosh_toolkit.robots.container_axis import axis_acceleration
    from slosh_toolkit.planning.axis import axis_function
    from slosh_toolkit.robots.irb140 import IRB140

    robot = IRB140()
    ax = axis_function(id(robot), robot)
    q, qd, u = ca.SX.sym("q", 6), ca.SX.sym("qd", 6), ca.SX.sym("u", 6)
    f = ca.Function("f", [q, qd, u], [axis_acceleration(robot, q, qd, u)])
    rng = np.random.default_rng(11)
    h = 1e-4
    for _ in range(20):
        q0, qd0, u0 = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), rng.uniform(-5, 5, 6)
        c = [np.asarray(ax(q0 + qd0 * t + 0.5 * u0 * t * t)).ravel() for t in (-h, 0.0, h)]
        fd = (c[0] - 2 * c[1] + c[2]) / h ** 2
        np.testing.assert_allclose(np.asarray(f(q0, qd0, u0)).ravel(), fd, atol=1e-5)


def test_the_plants_pivot_moves_only_with_the_containers_axis():
    from slosh_toolkit.control.plant import plant_function
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import get_scenario

    robot = IRB140()
    q = get_scenario("thesis-sim").q0_array()  # upright
    p = np.array([math.pi / 2 + 0.05, 0.1, -0.02, 0.0])
    prm = np.array([22.65, 0.012, 9.81])

    def step(u, pivot):
        return np.asarray(plant_function(robot, pivot=pivot)(p, q, np.zeros(6), u, prm, 0.004)[0]).ravel()

    about_vertical = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # the base turns: the axis stays vertical
    np.testing.assert_allclose(step(about_vertical, 0.05), step(about_vertical, 0.0), rtol=0, atol=1e-12)
    wrist = np.array([0.0, 0.0, 0.0, 0.0, 5.0, 0.0])  # the wrist tilts the axis: the pivot swings
    assert np.max(np.abs(step(wrist, 0.05) - step(wrist, 0.0))) > 1e-5
    with pytest.raises(Exception, match="pivot_height"):
        from slosh_toolkit.planning.planner import PlanConfig

        PlanConfig(max_tilt=0.1, pivot_height=20.0)


def test_a_tilted_plan_holds_the_limit_to_the_axis_arrives_upright_and_calm_and_is_faster(plans):
    from slosh_toolkit.planning.planner import amplitude

    up, tp = plans
    s = tp.summary()
    assert s["peak_alpha_deg"] <= 10.0 + 0.05  # the angle to the container's axis
    assert s["peak_tilt_deg"] <= 20.0 + 0.05 and s["peak_tilt_deg"] > 10.0  # it does lean
    assert max(s["arrival_tilt_deg"]) <= 0.1
    assert math.degrees(amplitude(tp.p[int(round(tp.arrivals[-1] / tp.cfg.Ts))], tp.params.wn)) <= 1.0 + 1e-6
    assert tp.motion_time <= 0.75 * up.motion_time  # measured: 0.832 against 1.172 s (29 % faster)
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
    (["plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--max-tilt", "20", "--pivot-height", "20", "--out",
      "p.h5"], ("pivot", "10")),
    (["plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--max-tilt", "20", "--robust-pivot", "0.2", "--out",
      "p.h5"], ("pivot uncertainty", "0.1")),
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


def test_slosh_predict_reads_a_trajectory_logs_pose_and_its_tilt(plans, tmp_path, capsys):
    """A log of slosh plan (or simulate) is a path: its pose's origin and, from its task angles, the
    container's orientation; the tilted plan's log is predicted with the tilting container's model,
    the upright one as a path without orientation, bit for bit."""
    import h5py

    up, tp = plans
    up.write(tmp_path / "up.h5")
    tp.write(tmp_path / "tp.h5")
    args = ["--wn", f"{up.params.wn!r}", "--xi", f"{up.params.xi!r}", "--json"]
    r = slosh(capsys, "predict", str(tmp_path / "tp.h5"), "--out", str(tmp_path / "p1.h5"), *args)
    assert r.code == 0, r.err
    d = r.json()
    assert d["tilt_used"] and abs(d["max_tilt_deg"] - tp.summary()["peak_tilt_deg"]) < 1e-6
    r = slosh(capsys, "predict", str(tmp_path / "up.h5"), "--out", str(tmp_path / "p2.h5"), *args)
    assert r.code == 0 and not r.json()["tilt_used"], r.err
    with h5py.File(tmp_path / "up.h5") as f:
        t, x = f["t"][()], f["x"][()]
    np.savetxt(tmp_path / "up.csv", np.column_stack([t, x[:, :3]]), delimiter=",", fmt="%.17g")
    r = slosh(capsys, "predict", str(tmp_path / "up.csv"), "--out", str(tmp_path / "p3.h5"), *args)
    assert r.code == 0, r.err
    with h5py.File(tmp_path / "p2.h5") as a, h5py.File(tmp_path / "p3.h5") as b:
        np.testing.assert_array_equal(a["alpha"][()], b["alpha"][()])


def test_the_task_angles_give_the_containers_axis():
    from slosh_toolkit.liquid.paths import container_tilt, task_angles_quaternions
    from slosh_toolkit.liquid.tilt import rotation_matrices
    from slosh_toolkit.planning.axis import axis_function
    from slosh_toolkit.robots.irb140 import IRB140

    robot = IRB140()
    rng = np.random.default_rng(5)
    Q = rng.uniform(-1.0, 1.0, (50, 6))
    x = robot.fk_batch(Q)
    axes = np.asarray(axis_function(id(robot), robot).map(50)(Q.T)).T
    Rm = rotation_matrices(task_angles_quaternions(x[:, 3:6]))
    np.testing.assert_allclose(Rm[:, :, 2], axes, atol=1e-12)
    up = task_angles_quaternions(np.tile([0.3, math.pi / 2, math.pi], (3, 1)))
    np.testing.assert_allclose(container_tilt(up), 0.0, atol=1e-7)


def test_slosh_simulate_says_the_on_line_controllers_keep_the_container_upright(tmp_path, capsys):
    from slosh_toolkit.robots.task import shipped_task

    t = tmp_path / "t.toml"
    t.write_text("max_tilt_deg = 20\n" + shipped_task("ur5_pick_place").read_text())
    r = slosh(capsys, "simulate", "--task", str(t), "--solver", "c", "--out", str(tmp_path / "o.h5"), "--json")
    assert r.code == 0, r.err
    assert r.json()["max_tilt_ignored_deg"] == 20.0


def test_a_tilted_plan_without_a_known_fill_warns_that_its_pivot_is_the_task_point(monkeypatch):
    from slosh_toolkit.planning import plan_run
    from slosh_toolkit.planning.planner import PlanConfig

    monkeypatch.setattr(plan_run, "container_fill", lambda task=None, scenario=None: None)
    with pytest.warns(UserWarning, match="--pivot-height"):
        mp = plan_run.plan_motion(scenario="thesis-sim", cfg=PlanConfig(alpha_lim=math.radians(15.0),
                                                                       max_tilt=math.radians(10.0), intervals=8),
                                  warm="guess")
    assert mp.summary()["pivot_height"] == 0.0
