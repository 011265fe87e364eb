"""The offline planner's core (toolkit/plan.py): a minimum-time leg whose replay through the
simulator's plant holds the limit, arrives exactly and calm, and beats the shaped controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slosh_toolkit.plan import ACCEPT_DEG, PlanConfig, plan_leg, replay, warm_from_run
from slosh_toolkit.qcqp import QCQPConfig
from slosh_toolkit.robot import IRB140
from slosh_toolkit.scenarios import scenario_liquid
from slosh_toolkit.simulate import SimConfig, simulate
from slosh_toolkit.slosh import rest_state, sloshing_angle


@pytest.mark.slow  # about a minute: the planner's speed is issue 16's open part
def test_thesis_sim_plan_holds_the_limit_and_beats_the_shaped_controller():
    deg = 10.0
    robot = IRB140()
    sc, params = scenario_liquid("thesis-sim")
    shaped = simulate(SimConfig(scenario="thesis-sim", alpha_lim=math.radians(deg), controller="shaped"))
    cfg = PlanConfig(alpha_lim=math.radians(deg))
    lp = plan_leg(robot, sc.q0_array(), sc.qT_array(), rest_state(), params, QCQPConfig().qdd_max, cfg,
                  warm_from_run(shaped, 0.0, shaped.motion_time(), cfg.intervals))
    Q, QD, P = replay(robot, sc.q0_array(), rest_state(), lp.u, params, cfg.Ts)
    alpha = np.degrees(sloshing_angle(P[:, 0], P[:, 2]))
    assert alpha.max() <= deg + ACCEPT_DEG
    assert np.linalg.norm(robot.fk_np(Q[-1])[:3] - robot.fk_np(sc.qT_array())[:3]) <= 1e-6
    assert np.max(np.abs(QD[-1])) <= 1e-9 and alpha[-1] <= 1.0
    assert lp.T < shaped.motion_time() and abs(lp.T / cfg.Ts - round(lp.T / cfg.Ts)) < 1e-9
    assert np.all(np.abs(lp.u) <= np.asarray(QCQPConfig().qdd_max) + 1e-9)
