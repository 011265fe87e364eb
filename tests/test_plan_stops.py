"""Emergency stops planned ahead (toolkit/planning/stops.py, slosh plan --stops; issue 33): from a
tilted plan's moving, tilted states, each stored stop comes to rest within the limit to the axis,
upright and calm; a stop requested at any time takes the next stored one; the receding planner
with the tilt; the stops in the trajectory log; the checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clihelp import slosh

LIM = math.radians(10.0)
EVERY = 0.2


@pytest.fixture(scope="module")
def tilted():
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.stops import plan_stops

    mp = plan_motion(scenario="thesis-sim", cfg=PlanConfig(alpha_lim=LIM, max_tilt=math.radians(20.0), intervals=16))
    mp.stops, mp.stops_every = plan_stops(mp, EVERY), EVERY
    return mp


def test_every_stored_stop_comes_to_rest_upright_and_calm_within_the_limit_to_the_axis(tilted):
    from slosh_toolkit.planning.axis import tilt_angle
    from slosh_toolkit.planning.stops import stopped_motion

    mp = tilted
    moving_until = mp.arrivals[-1]
    assert [s.t0 for s in mp.stops] == pytest.approx([k * EVERY for k in range(1, int(moving_until / EVERY) + 1)])
    leaning = [s for s in mp.stops if tilt_angle(mp.robot, mp.q[s.k0][None])[0] > math.radians(15.0)]
    assert leaning  # stops from a container leaning more than 15 deg, moving
    for s in mp.stops:
        assert s.peak <= LIM + math.radians(0.05)
        assert s.residual <= math.radians(1.0) * (1 + 1e-6) and s.end_tilt <= math.radians(0.1)
        assert 0.0 < s.T <= 1.0 and s.distance < 0.6
        m = stopped_motion(mp, mp.stops, s.t0)
        on_its_own = mp.arrivals[-1]  # the plan's own rest
        if s.t0 + s.T < on_its_own - 1e-9:  # the stop is the faster way to rest
            assert m["switch"] == pytest.approx(s.t0) and m["rest"] == pytest.approx(s.t0 + s.T)
        else:  # near the arrival the plan's own braking is
            assert math.isnan(m["switch"]) and m["rest"] == pytest.approx(on_its_own, abs=mp.cfg.Ts)
        np.testing.assert_allclose(m["qd"][-1], 0.0, atol=1e-9)  # at rest, exactly (the command grid's arrival)
        assert np.max(m["alpha"]) <= LIM + math.radians(0.05) and np.all(np.isfinite(m["p"]))
        lo, hi = np.asarray(mp.robot.limits.q_min), np.asarray(mp.robot.limits.q_max)
        assert np.all(m["q"] >= lo - 1e-9) and np.all(m["q"] <= hi + 1e-9)
        assert np.all(np.abs(s.u) <= np.asarray(mp.qdd_max) * (1 + 1e-6))


def test_a_stop_requested_at_any_time_takes_the_next_stored_one(tilted):
    from slosh_toolkit.planning.stops import stopped_motion

    mp = tilted
    rng = np.random.default_rng(33)
    for t in rng.uniform(0.0, mp.arrivals[-1], 5):
        m = stopped_motion(mp, mp.stops, t)
        k = m["t"].size
        assert m["rest"] <= mp.arrivals[-1] + mp.cfg.Ts  # never later than the plan's own rest
        if math.isfinite(m["switch"]):
            assert 0.0 <= m["switch"] - t < EVERY + 1e-9
            ks = int(round(m["switch"] / mp.cfg.Ts))
            np.testing.assert_array_equal(m["q"][:ks + 1], mp.q[:ks + 1])  # the plan up to the switch
        else:  # the plan comes to rest on its own first
            assert m["rest"] == pytest.approx(mp.arrivals[-1], abs=mp.cfg.Ts)
        assert k == m["q"].shape[0] == m["p"].shape[0] == m["qdd"].shape[0]
    held = stopped_motion(mp, mp.stops, 0.0)  # not moving yet: it stays
    assert held["t"].size == 1 and math.isnan(held["switch"])
    late = stopped_motion(mp, mp.stops, mp.t[-1] + 1.0)
    assert math.isnan(late["switch"]) and late["rest"] == pytest.approx(mp.arrivals[-1], abs=mp.cfg.Ts)


def test_the_stops_are_stored_in_the_trajectory_log_and_summarised(tilted, tmp_path):
    import h5py

    mp = tilted
    mp.write(tmp_path / "p.h5")
    with h5py.File(tmp_path / "p.h5") as f:
        assert float(f.attrs["stops_every"]) == EVERY
        periods = f["stops/periods"][:]
        assert f["stops/qdd"].shape == (int(periods.sum()), 6)
        np.testing.assert_allclose(f["stops/t0"][:], [s.t0 for s in mp.stops])
        np.testing.assert_allclose(f["stops/qdd"][:periods[0]], mp.stops[0].u)
    sd = mp.summary()["stops"]
    assert sd["count"] == len(mp.stops) and sd["peak_deg"] <= 10.05 and sd["longest_s"] == max(s.T for s in mp.stops)
    assert sd["plans_own"] == sum(1 for s in mp.stops if s.guess == "plan")
    assert sd["longest_wait_s"] == pytest.approx(EVERY)  # every sample has its stop: the spacing


def test_an_upright_plans_stops_are_planned_the_same_way():
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.stops import plan_stops

    mp = plan_motion(scenario="thesis-exp", cfg=PlanConfig(alpha_lim=math.radians(15.0), intervals=12))
    stops = plan_stops(mp, 0.4, intervals=12)
    assert stops and all(s.peak <= math.radians(15.05) and s.end_tilt <= math.radians(0.1) for s in stops)


def test_the_receding_planner_refuses_a_bad_tilt_or_pivot_by_name(robot):
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.errors import ParameterError
    from slosh_toolkit.planning.receding import RecedingPlanner
    from slosh_toolkit.robots.scenarios import scenario_liquid

    _, params = scenario_liquid("thesis-sim")
    for kw, word in (({"max_tilt": math.radians(50.0)}, "max_tilt"), ({"max_tilt": 0.3, "pivot": math.inf}, "pivot")):
        with pytest.raises(ParameterError, match=word):
            RecedingPlanner(robot, params, QCQPConfig().qdd_max, LIM, **kw)


@pytest.mark.parametrize("every, word", [(0.003, "multiple"), (0.0041, "multiple"), (20.0, "stored stops")])
def test_plan_refuses_a_bad_stop_spacing_before_any_work(capsys, tmp_path, monkeypatch, every, word):
    monkeypatch.chdir(tmp_path)
    r = slosh(capsys, "plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--stops", str(every), "--out", "p.h5")
    assert r.code == 2 and word in r.err and "planned" not in r.err, r.err
    assert not (tmp_path / "p.h5").exists()


def test_the_stops_export_starts_on_the_plan_and_ends_where_the_stop_rests(tilted, tmp_path):
    from slosh_toolkit.planning.stops import export_stops_csv, stopped_motion

    mp = tilted
    rows = export_stops_csv(mp, tmp_path / "s.csv", period=0.002, degrees=True)
    table = np.loadtxt(tmp_path / "s.csv", delimiter=",", skiprows=1)
    assert table.shape == (rows, 2 + 6)
    assert open(tmp_path / "s.csv").readline().strip().startswith("stop,t_s,q1_deg")
    for m, s in enumerate(mp.stops):
        part = table[table[:, 0] == m]
        np.testing.assert_allclose(part[0, 1], s.t0)
        np.testing.assert_allclose(part[0, 2:], np.degrees(mp.q[s.k0]), atol=1e-9)
        np.testing.assert_allclose(part[-1, 1], s.t0 + s.T, atol=1e-9)
        rest = stopped_motion(mp, [s], s.t0)  # this stop alone
        if math.isfinite(rest["switch"]):
            np.testing.assert_allclose(part[-1, 2:], np.degrees(rest["q"][-1]), atol=1e-7)
        assert np.all(np.diff(part[:, 1]) > 0)


def test_export_stops_needs_the_stops(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = slosh(capsys, "plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--export-stops", "s.csv",
              "--out", "p.h5")
    assert r.code == 2 and "--stops" in r.err, r.err


@pytest.mark.slow  # a robust tilted plan and its stops: about a minute
def test_a_robust_plans_stops_hold_the_limit_for_every_pivot_of_its_spread():
    from slosh_toolkit.liquid.pendulum import rest_state
    from slosh_toolkit.planning.axis import axis_angle
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig, replay
    from slosh_toolkit.planning.stops import plan_stops

    cfg = PlanConfig(alpha_lim=LIM, max_tilt=math.radians(20.0), intervals=16, robust_pivot=0.01)
    mp = plan_motion(scenario="thesis-sim", cfg=cfg)
    stops = plan_stops(mp, 0.3)
    h = mp.cfg.pivot
    assert len(mp.cfg.members) == 3 and stops
    for d in (-0.01, 0.0, 0.01):  # each pivot's liquid along the plan, then through each stop
        P = replay(mp.robot, mp.q[0], rest_state(), mp.qdd[:-1], mp.params, mp.cfg.Ts, h + d)[2]
        for s in stops:
            Q, _, Ps = replay(mp.robot, mp.q[s.k0], P[s.k0], s.u, mp.params, mp.cfg.Ts, h + d, mp.qd[s.k0])
            assert np.max(axis_angle(mp.robot, Q, Ps)) <= LIM + math.radians(0.05), (d, s.t0)


def _fail_one_stop(mp, monkeypatch) -> int:
    """Make plan_stops find the plan's stored stops again, but none from the second one's sample
    (returned): the stop problem fails there."""
    from slosh_toolkit.planning import stops as stops_mod

    by_k = {s.k0: s for s in mp.stops}
    bad = mp.stops[1].k0

    def fake(mp_, planner, T_ref, k, liquids, progress):
        if k == bad:
            raise stops_mod.StopFailure(f"the stop at {k * mp.cfg.Ts:.3f} s: ipopt found no stop")
        return by_k[k]

    monkeypatch.setattr(stops_mod, "_plan_stop", fake)
    return bad


def test_a_stop_ipopt_cannot_find_is_the_plans_own_way_to_rest(tilted, monkeypatch):
    """Where no stop is found, the plan's own way to rest (to the leg's arrival) is stored there,
    accepted as any other: the plan's accelerations, within the limit, calm and upright."""
    from slosh_toolkit.planning import stops as stops_mod

    mp = tilted
    bad = _fail_one_stop(mp, monkeypatch)
    said = []
    st = stops_mod.plan_stops(mp, EVERY, progress=said.append)
    assert [s.k0 for s in st] == [s.k0 for s in mp.stops]
    own = st[1]
    j = int(round(mp.arrivals[0] / mp.cfg.Ts))
    assert own.guess == "plan" and own.T == pytest.approx(mp.arrivals[0] - own.t0, abs=mp.cfg.Ts)
    np.testing.assert_array_equal(own.u, mp.qdd[bad:j])
    assert own.peak <= LIM + math.radians(0.05) and own.end_tilt <= math.radians(0.1)
    assert own.residual <= math.radians(1.0) * (1 + 1e-6)
    assert any("the plan's own way to rest is stored" in m for m in said)


def test_a_stop_that_cannot_be_planned_is_left_out_with_a_warning(tilted, monkeypatch):
    from slosh_toolkit.planning import stops as stops_mod

    mp = tilted
    bad = _fail_one_stop(mp, monkeypatch)
    def no_own(mp_, k, liquids, *spent):
        raise stops_mod.StopFailure("the plan's own way to rest: not accepted")

    monkeypatch.setattr(stops_mod, "own_rest", no_own)
    with pytest.warns(UserWarning, match="no stop stored there"):
        st = stops_mod.plan_stops(mp, EVERY)
    assert [s.k0 for s in st] == [s.k0 for s in mp.stops if s.k0 != bad]
    saved = mp.stops
    try:
        mp.stops = st
        assert mp.summary()["stops"]["longest_wait_s"] == pytest.approx(2 * EVERY)
        m = stops_mod.stopped_motion(mp, mp.stops, bad * mp.cfg.Ts - 0.01)  # waits past the missing one
        assert m["switch"] == pytest.approx(bad * mp.cfg.Ts + EVERY) or math.isnan(m["switch"])
    finally:
        mp.stops = saved
    monkeypatch.setattr(stops_mod, "_plan_stop", lambda *a: (_ for _ in ()).throw(stops_mod.StopFailure("none")))
    with pytest.raises(stops_mod.PlanError, match="no stop could be planned"), pytest.warns(UserWarning):
        stops_mod.plan_stops(mp, EVERY)



def test_the_plans_own_way_to_rest_is_a_guess_from_which_ipopt_finds_a_stop(tilted):
    """remainder_guess: the plan's rest of the leg on the stop's nodes, starting at the plan's
    state and at rest at its end; the receding planner solved cold from it finds a stop no slower
    than that rest of the leg."""
    from slosh_toolkit.errors import ParameterError
    from slosh_toolkit.planning.receding import RecedingPlanner
    from slosh_toolkit.planning.stops import STOP_INTERVALS, remainder_guess

    mp = tilted
    n, Ts = mp.robot.n_joints, mp.cfg.Ts
    k = int(round(0.6 / Ts))
    liquids = {(1.0, 0.0): (mp.p, mp.params, mp.cfg.pivot)}
    Z, U, T = remainder_guess(mp, k, liquids, STOP_INTERVALS)
    assert T == pytest.approx(mp.arrivals[0] - k * Ts, abs=Ts)
    assert Z.shape == (STOP_INTERVALS + 1, 2 * n + 4) and U.shape == (STOP_INTERVALS, n)
    np.testing.assert_allclose(Z[0], np.concatenate([mp.q[k], mp.qd[k], mp.p[k]]), atol=1e-12)
    np.testing.assert_allclose(Z[-1, n:2 * n], 0.0, atol=1e-12)
    np.testing.assert_allclose(Z[:-1, n:2 * n] + U * (T / STOP_INTERVALS), Z[1:, n:2 * n], atol=1e-12)
    pl = RecedingPlanner(mp.robot, mp.params, np.asarray(mp.qdd_max), mp.cfg.alpha_lim, N=STOP_INTERVALS,
                         T_ref=T, residual=mp.cfg.residual, max_tilt=mp.cfg.max_tilt, pivot=mp.cfg.pivot,
                         envelope=False)
    sol = pl.solve(Z[0], None, None, guess=(Z, U, T))
    assert sol.ok and 0.0 < sol.T <= T + 1e-6
    np.testing.assert_allclose(sol.Z[-1, n:2 * n], 0.0, atol=1e-6)
    with pytest.raises(ParameterError, match="the guess must be Z"):
        pl.solve(Z[0], None, None, guess=(Z[1:], U, T))
    with pytest.raises(ParameterError, match="either previous or guess"):
        pl.solve(Z[0], None, sol, guess=(Z, U, T))
    with pytest.raises(ParameterError, match="a sample 0 <= k"):
        remainder_guess(mp, mp.t.size - 1, liquids, STOP_INTERVALS)


def test_a_stop_braking_cannot_find_is_solved_from_the_plans_own_way_to_rest(tilted, monkeypatch):
    """When ipopt finds no stop from the braking guess (here: made to fail), the stop is solved
    again from the plan's own way to rest, and accepted as any other."""
    from slosh_toolkit.planning import receding
    from slosh_toolkit.planning.stops import plan_stops

    mp = tilted
    solve = receding.RecedingPlanner.solve
    tried = []

    def braking_fails(self, z0, qT, previous=None, guess=None, **kw):
        tried.append(guess is not None)
        if guess is None:
            n = self.N
            return receding.RecedingPlan(1.0, np.zeros((n + 1, z0.size)), np.zeros((n, self.n)), np.zeros(1),
                                         np.zeros(1), False, 500, 0.0)
        return solve(self, z0, qT, previous, guess=guess, **kw)

    monkeypatch.setattr(receding.RecedingPlanner, "solve", braking_fails)
    st = plan_stops(mp, 0.8)
    assert any(s.guess == "remainder" for s in st) and all(s.guess in ("remainder", "plan") for s in st)
    assert any(tried) and not all(tried)
    for s in st:
        assert s.peak <= LIM + math.radians(0.05) and s.end_tilt <= math.radians(0.1)
        assert s.residual <= math.radians(1.0) * (1 + 1e-6)
        on_its_own = next(a for a in mp.arrivals if a > s.t0)
        assert s.T <= on_its_own - s.t0 + 2 * mp.cfg.Ts  # no slower than the plan's own rest
    assert all(s.guess == "braking" for s in mp.stops)  # the fixture's: braking found them all


def test_the_stops_peaks_with_a_liquid_not_the_models(tilted):
    """stops_error_peaks: at the model's own wn it is the stored stops' peak; off it, finite and of
    the same order; no stops, nothing."""
    from slosh_toolkit.planning.stops import stops_error_peaks

    mp = tilted
    at = stops_error_peaks(mp, mp.stops, (1.0, 0.9, 1.1))
    assert at[1.0] == pytest.approx(max(s.peak for s in mp.stops), abs=1e-9)
    for sc in (0.9, 1.1):
        assert math.isfinite(at[sc]) and 0.5 * LIM < at[sc] < 3.0 * LIM  # measured: up to 21 deg at x1.1
    assert stops_error_peaks(mp, [], (0.9,)) == {}


def test_plan_with_stops_reports_them_and_their_model_error(capsys, tmp_path, monkeypatch):
    """slosh plan --stops end to end: the stops stored in the log, and the text's stops with their
    peaks with wn 10 % off."""
    import re

    import h5py

    monkeypatch.chdir(tmp_path)
    r = slosh(capsys, "plan", "--scenario", "thesis-sim", "--alpha-lim", "10", "--max-tilt", "20", "--intervals", "16",
              "--stops", "0.8", "--out", "p.h5")
    assert r.code == 0, r.err
    m = re.search(r"1 stop stored \(every 0.8 s.*peak ([0-9.]+) deg \(wn x0.9: ([0-9.]+) deg, x1.1: ([0-9.]+) deg\)",
                  r.out)
    assert m, r.out
    peak, low, high = map(float, m.groups())
    assert peak <= 10.05 and all(math.isfinite(v) and v > 0.0 for v in (low, high))
    with h5py.File(tmp_path / "p.h5") as f:
        assert float(f.attrs["stops_every"]) == 0.8 and f["stops/t0"].shape == (1,)
