"""The offline planner (toolkit/planning/planner.py, toolkit/planning/plan_run.py, ``slosh plan``): a minimum-time
plan whose replay through the simulator's plant holds the limit, arrives exactly and calm, beats
the shaped controller, and refuses what cannot be planned with a reason."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest

from slosh_toolkit.cli import main
from slosh_toolkit.errors import InputError
from slosh_toolkit.planning.planner import ACCEPT_DEG, PlanConfig, PlanInfeasible, plan_leg, replay
from slosh_toolkit.planning.plan_run import plan_motion
from slosh_toolkit.control.qcqp import QCQPConfig
from slosh_toolkit.robots.irb140 import IRB140
from slosh_toolkit.robots.scenarios import scenario_liquid
from slosh_toolkit.liquid.pendulum import rest_state, sloshing_angle


def _check_leg(lp, robot, q0, qT, params, cfg, deg):
    Q, QD, P = replay(robot, q0, rest_state(), lp.u, params, cfg.Ts)
    alpha = np.degrees(sloshing_angle(P[:, 0], P[:, 2]))
    assert alpha.max() <= deg + ACCEPT_DEG
    assert abs(alpha.max() - math.degrees(lp.peak)) < 1e-9  # the reported peak is the replay's
    assert np.linalg.norm(robot.fk_np(Q[-1])[:3] - robot.fk_np(qT)[:3]) <= 1e-6
    assert np.max(np.abs(QD[-1])) <= 1e-9 and alpha[-1] <= math.degrees(cfg.residual)
    assert abs(lp.T / cfg.Ts - round(lp.T / cfg.Ts)) < 1e-9 and lp.u.shape[0] == round(lp.T / cfg.Ts)
    assert np.all(np.abs(lp.u) <= np.asarray(QCQPConfig().qdd_max) + 1e-12)
    assert np.all(QD <= np.asarray(robot.limits.qd_max) + 1e-9)
    x = robot.fk_batch(Q)
    assert np.max(np.abs(np.cos(x[:, 4]))) < 2e-3  # upright (1e-3 at the checked points)


def test_a_leg_from_the_smooth_guess_holds_the_limit_at_15_deg():
    deg = 15.0
    robot = IRB140()
    sc, params = scenario_liquid("thesis-sim")
    cfg = PlanConfig(alpha_lim=math.radians(deg))
    lp = plan_leg(robot, sc.q0_array(), sc.qT_array(), rest_state(), params, QCQPConfig().qdd_max, cfg)
    _check_leg(lp, robot, sc.q0_array(), sc.qT_array(), params, cfg, deg)
    assert lp.T < 1.1  # the unconstrained motion takes about 0.9 s, the shaped controller 1.44 s


def test_without_a_limit_the_plan_stays_in_the_model_domain():
    from slosh_toolkit.planning.planner import MODEL_MAX

    robot = IRB140()
    sc, params = scenario_liquid("thesis-exp")
    cfg = PlanConfig(alpha_lim=math.inf)
    lp = plan_leg(robot, sc.q0_array(), sc.qT_array(), rest_state(), params, QCQPConfig().qdd_max, cfg)
    assert lp.peak <= MODEL_MAX + math.radians(ACCEPT_DEG) and lp.T < 0.6  # the controllers: 1.02 s
    assert lp.residual <= cfg.residual


@pytest.mark.slow  # about 10 s
def test_thesis_sim_plan_holds_the_limit_and_beats_the_shaped_controller(tmp_path):
    out, csv = tmp_path / "p.h5", tmp_path / "p.csv"
    assert main(["plan", "--scenario", "thesis-sim", "--alpha-lim", "5", "--out", str(out), "--export", str(csv),
                 "--json"]) == 0
    with h5py.File(out) as f:
        t, q, qd, qdd, alpha = (f[k][()] for k in ("t", "q", "qd", "qdd", "alpha"))
        Ts, mt = f.attrs["Ts"], f.attrs["motion_time"]
        assert f.attrs["solver"] == "plan" and f.attrs["shaped_leg_times"][0] > mt
    np.testing.assert_allclose(q[1:], q[:-1] + Ts * qd[:-1] + 0.5 * Ts * Ts * qdd[:-1], atol=1e-12)
    np.testing.assert_allclose(qd[1:], qd[:-1] + Ts * qdd[:-1], atol=1e-12)
    assert np.degrees(alpha.max()) <= 5.0 + ACCEPT_DEG and t[-1] >= mt + 2.0 - 1e-9
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 1:], q[:rows.shape[0]], atol=1e-12)


def test_plan_refuses_an_end_outside_the_joint_range_and_a_liquid_above_the_limit():
    robot = IRB140()
    sc, params = scenario_liquid("thesis-sim")
    cfg = PlanConfig(alpha_lim=math.radians(5.0))
    qT = sc.qT_array().copy()
    qT[1] = math.radians(170.0)
    with pytest.raises(InputError, match="joint 2"):
        plan_leg(robot, sc.q0_array(), qT, rest_state(), params, QCQPConfig().qdd_max, cfg)
    p0 = np.array([math.pi / 2 - math.radians(8.0), 0.0, 0.0, 0.0])
    with pytest.raises(PlanInfeasible, match="starts at 8.000 deg"):
        plan_leg(robot, sc.q0_array(), sc.qT_array(), p0, params, QCQPConfig().qdd_max, cfg)


@pytest.mark.parametrize("argv", [["--scenario", "thesis-sim"], ["--scenario", "nope", "--alpha-lim", "5"],
                                  ["--scenario", "thesis-sim", "--alpha-lim", "5", "--residual-deg", "0"],
                                  ["--scenario", "thesis-sim", "--alpha-lim", "5", "--robust-wn", "0.9"],
                                  ["--scenario", "thesis-sim", "--alpha-lim", "5", "--intervals", "3"],
                                  ["--scenario", "thesis-sim", "--alpha-lim", "5", "--container", "glass"],
                                  ["--scenario", "thesis-sim", "--alpha-lim", "5", "--margin", "5"],
                                  ["--scenario", "thesis-sim", "--alpha-lim", "10", "--margin", "6"]])
def test_plan_cli_refuses_bad_options(argv, tmp_path, capsys):
    try:
        code = main(["plan", *argv, "--out", str(tmp_path / "p.h5")])
    except SystemExit as e:  # argparse's refusal of an option's value
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert "error:" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p.h5").exists()


@pytest.mark.slow  # about 20 s: two legs of a UR5 task
def test_a_task_plan_carries_the_liquid_and_dwells(tmp_path):
    from importlib.resources import files

    from slosh_toolkit.robots.task import load_task

    path = files("slosh_toolkit.robots") / "tasks" / "ur5_pick_place.toml"
    task = load_task(path)
    mp = plan_motion(task=task, task_path=str(path), cfg=PlanConfig(alpha_lim=task.alpha_lim))
    s = mp.summary()
    assert len(mp.legs) == len(task.waypoints) - 1
    assert s["peak_alpha_deg"] <= math.degrees(task.alpha_lim) + ACCEPT_DEG
    assert s["moving_time"] <= s["shaped_moving_time"]
    for a, q in zip(mp.arrivals, task.joint_waypoints()[1:]):
        k = int(round(a / mp.cfg.Ts))
        np.testing.assert_allclose(mp.q[k], q, atol=1e-9)
        assert np.all(mp.qd[k] == pytest.approx(0.0, abs=1e-9))
    mp.write(tmp_path / "t.h5")
    with h5py.File(tmp_path / "t.h5") as f:
        assert json.loads(f.attrs["config"])["task"] == task.name


def test_toppra_baseline_arrives_exactly_and_breaks_the_rule_of_thumb_limit():
    from slosh_toolkit.planning.topp_baseline import straight_path, toppra_leg

    robot = IRB140()
    sc, params = scenario_liquid("thesis-sim")
    q0, qT = sc.q0_array(), sc.qT_array()
    Qp = straight_path(robot, q0, qT)
    X = robot.fk_batch(Qp)
    d = (X[:, :3] - X[0, :3]) @ (X[-1, :3] - X[0, :3]) / np.linalg.norm(X[-1, :3] - X[0, :3]) ** 2
    line = X[0, :3] + d[:, None] * (X[-1, :3] - X[0, :3])
    assert np.max(np.linalg.norm(X[:, :3] - line, axis=1)) < 1e-9  # a straight line, upright
    assert np.max(np.abs(np.cos(X[:, 4]))) < 1e-9
    tp = toppra_leg(robot, q0, qT, QCQPConfig().qdd_max, math.radians(10.0), params.g, 0.004)
    Q, QD, P = replay(robot, q0, rest_state(), tp.u, params, 0.004)
    assert np.linalg.norm(robot.fk_np(Q[-1])[:3] - robot.fk_np(qT)[:3]) <= 1e-9 and np.max(np.abs(QD[-1])) <= 1e-9
    assert 0 <= tp.T - tp.T_topp < 0.004
    assert np.degrees(np.max(sloshing_angle(P[:, 0], P[:, 2]))) > 15.0  # the quasi-static bound ignores the overshoot
