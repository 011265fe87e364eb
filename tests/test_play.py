"""The C plan player (codegen/runtime/slosh_play.c; issue 33): a tilted plan and its stored stops
played with no solve, against the Python reference (toolkit/planning/stops.stopped_motion) on
every request time; the tracking feedback; the plan read back from its trajectory log; hostile
inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

LIM = math.radians(10.0)
U_ATOL = 1e-9  # [rad/s^2] the C rows against stopped_motion's (the same numbers; round-off of the PD's zero)


@pytest.fixture(scope="module")
def plan():
    """A tilted thesis-sim plan (12 intervals) with synthetic stored stops every 40 ms: each brakes
    every joint at a constant rate to rest over at least 30 periods, within the joints' acceleration
    limits (what the player plays need not be spill-free; the stops' planning is tested in
    test_plan_stops.py)."""
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.stops import StopPlan

    mp = plan_motion(scenario="thesis-sim", warm="guess",
                     cfg=PlanConfig(alpha_lim=LIM, max_tilt=math.radians(20.0), intervals=12))
    stops = []
    for k in range(10, mp.t.size - 1, 10):
        L = max(30, int(math.ceil(np.max(np.abs(mp.qd[k]) / (0.9 * mp.qdd_max)) / mp.cfg.Ts)))
        u = np.tile(-mp.qd[k] / (L * mp.cfg.Ts), (L, 1))
        stops.append(StopPlan(t0=k * mp.cfg.Ts, k0=k, u=u, T=L * mp.cfg.Ts, peak=0.0, residual=0.0, end_tilt=0.0,
                              distance=0.0, iterations=0, wall_s=0.0))
    mp.stops, mp.stops_every = stops, 10 * mp.cfg.Ts
    return mp


def _player(mp, gains=None):
    from slosh_toolkit.codegen.play_binding import PLAY_GAINS, CPlayer
    from slosh_toolkit.planning.playback import play_plan

    return CPlayer(play_plan(mp), mp.qdd_max * 2.0, gains or PLAY_GAINS)


def _play(mp, k_req: int | None, cycles: int):
    """The player on the exact plant (eq. 4.2): commands (cycles, n), modes, joint positions."""
    from slosh_toolkit.control.plant import integrate_joints

    c = _player(mp)
    q, qd = mp.q[0].copy(), np.zeros(mp.q.shape[1])
    U, Q, modes = [], [], []
    for k in range(cycles):
        u, mode, qr, _ = c.step(k, q, qd, stop=k_req is not None and k >= k_req)
        U.append(u)
        Q.append(q.copy())
        modes.append(mode)
        q, qd = integrate_joints(q, qd, u, mp.cfg.Ts)
    return np.array(U), modes, np.array(Q), c


def test_without_a_request_the_player_commands_the_plan_row_by_row_then_rests(plan):
    mp = plan
    U, modes, Q, c = _play(mp, None, mp.t.size + 20)
    np.testing.assert_allclose(U[:mp.t.size], mp.qdd, rtol=0, atol=U_ATOL)
    np.testing.assert_allclose(U[mp.t.size:], 0.0, atol=U_ATOL)
    np.testing.assert_allclose(Q[:mp.t.size], mp.q, rtol=0, atol=1e-12)
    rest = c.rest_sample
    assert 0 < rest < mp.t.size and modes[rest - 1] == "plan" and set(modes[rest:]) == {"rest"}
    assert c.stop_taken == -1


def test_a_stop_requested_at_any_cycle_plays_what_stopped_motion_plays(plan):
    from slosh_toolkit.planning.stops import stopped_motion

    mp = plan
    Ts = mp.cfg.Ts
    rng = np.random.default_rng(33)
    reqs = sorted({0, 1, 9, 10, 11, mp.t.size - 2, mp.t.size - 1, *rng.integers(0, mp.t.size, 12).tolist()})
    taken = 0
    for k_req in reqs:
        m = stopped_motion(mp, mp.stops, k_req * Ts)
        K = m["t"].size
        U, modes, Q, c = _play(mp, k_req, K + 5)
        np.testing.assert_allclose(U[:K], m["qdd"], rtol=0, atol=U_ATOL, err_msg=f"request at sample {k_req}")
        np.testing.assert_allclose(Q[:K], m["q"], rtol=0, atol=1e-11, err_msg=f"request at sample {k_req}")
        np.testing.assert_allclose(U[K:], 0.0, atol=U_ATOL)
        assert c.rest_sample == pytest.approx(m["rest"] / Ts, abs=1e-9)
        if math.isnan(m["switch"]):
            assert c.stop_taken == -1 and "stop" not in modes
        else:
            taken += 1
            s = mp.stops[c.stop_taken]
            assert s.k0 == pytest.approx(m["switch"] / Ts) and s.k0 >= k_req
            assert modes[s.k0] == "stop" and modes[s.k0 - 1] == "plan" and modes[s.k0 + s.u.shape[0]] == "rest"
    assert 3 <= taken < len(reqs)  # both ways: a stored stop, the plan's own rest (at the start, near the end)


def test_the_tracking_feedback_brings_a_disturbed_robot_back_to_the_plan(plan):
    from slosh_toolkit.control.plant import integrate_joints

    mp = plan
    c = _player(mp)
    q, qd = mp.q[0].copy(), np.zeros(mp.q.shape[1])
    err = []
    for k in range(mp.t.size):
        if k == 30:
            q = q + 1e-3  # a jolt of 1 mrad on every joint
        u, _, qr, qdr = c.step(k, q, qd)
        assert np.all(np.abs(u) <= 2.0 * mp.qdd_max + 1e-12) and np.all(np.isfinite(u))
        err.append(np.max(np.abs(qr - q)))
        q, qd = integrate_joints(q, qd, u, mp.cfg.Ts)
    assert err[30] == pytest.approx(1e-3, rel=1e-6)
    assert err[30 + 100] < 1e-5 and err[-1] < 1e-9  # 0.4 s later within 10 urad; back on the plan


def test_a_repeated_or_skipped_cycle_keeps_the_reference_on_the_plans_time(plan):
    mp = plan
    c = _player(mp)
    u0 = c.step(5, mp.q[5], mp.qd[5])[0]  # cycles 0..4 skipped: the reference advanced through them
    np.testing.assert_allclose(u0, mp.qdd[5], atol=U_ATOL)
    again = c.step(5, mp.q[5], mp.qd[5])[0]
    np.testing.assert_array_equal(again, u0)
    # an earlier cycle (answered again after the target's resynchronisation to a late state): the
    # reference back at its sample, as a player that had gone no further, then forward again
    earlier = c.step(3, mp.q[5], mp.qd[5])
    fresh = _player(mp).step(3, mp.q[5], mp.qd[5])
    for x, y in zip(earlier[2:], fresh[2:]):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(earlier[0], fresh[0])
    np.testing.assert_array_equal(c.step(5, mp.q[5], mp.qd[5])[0], u0)
    late = c.step(80, mp.q[80], mp.qd[80])[0]
    np.testing.assert_array_equal(c.step(80 - 64, mp.q[80], mp.qd[80])[0], late)  # beyond its memory: the latest


def test_non_finite_measurements_give_the_row_alone(plan):
    mp = plan
    c = _player(mp)
    q = mp.q[0].copy()
    q[2] = np.nan
    u, mode, _, _ = c.step(0, q, np.zeros(mp.q.shape[1]))
    np.testing.assert_array_equal(u, mp.qdd[0])
    assert mode == "plan"


def test_the_player_refuses_bad_setups(plan):
    from dataclasses import replace
    from types import SimpleNamespace

    from slosh_toolkit.codegen.play_binding import CPlayer
    from slosh_toolkit.errors import DataError, ParameterError
    from slosh_toolkit.planning.playback import play_plan

    pp = play_plan(plan)
    with pytest.raises(ParameterError, match="slosh_play_init"):
        CPlayer(pp, np.zeros(pp.n))  # a zero acceleration limit
    with pytest.raises(ParameterError, match="gains"):
        CPlayer(pp, plan.qdd_max, gains=(-1.0, 0.0))
    k = pp.stop_k0[0]
    with pytest.raises(DataError, match="increasing"):  # checked in Python first
        replace(pp, stop_k0=(k, k), stop_u=pp.stop_u[:2])
    raw = SimpleNamespace(n=pp.n, Ts=pp.Ts, q0=pp.q0, qdd=pp.qdd, stop_k0=(k, k), stop_u=pp.stop_u[:2])
    with pytest.raises(ParameterError, match="stop at sample"):  # and by the C player
        CPlayer(raw, plan.qdd_max)
    with pytest.raises(ParameterError, match="a plan row"):
        CPlayer(SimpleNamespace(**{**vars(raw), "qdd": np.full((3, pp.n), np.inf)}), plan.qdd_max)


def test_the_plan_read_back_from_its_trajectory_log_is_the_plan(plan, tmp_path):
    from slosh_toolkit.planning.playback import play_plan, read_play_plan

    path = tmp_path / "lean.h5"
    plan.write(path)
    a, b = play_plan(plan), read_play_plan(path)
    np.testing.assert_array_equal(b.qdd, a.qdd)
    np.testing.assert_array_equal(b.q0, a.q0)
    assert b.stop_k0 == a.stop_k0 and len(b.stop_u) == len(a.stop_u)
    for x, y in zip(a.stop_u, b.stop_u):
        np.testing.assert_array_equal(x, y)
    assert (b.Ts, b.alpha_lim, b.max_tilt, b.pivot, b.peak) == (a.Ts, a.alpha_lim, a.max_tilt, a.pivot, a.peak)
    assert b.source == {"scenario": "thesis-sim"} and b.tilted and 0.0 < b.peak <= LIM + math.radians(0.05)


@pytest.mark.parametrize("damage, match", [
    (lambda f: f.attrs.__setitem__("solver", "hil-c"), "not a plan"),
    (lambda f: f["stops/periods"].__setitem__(0, 0), "do not match"),
    (lambda f: f.attrs.__setitem__("Ts", 0.0), "command period"),
    (lambda f: f["stops/t0"].__setitem__(0, 0.0411), "not on the command period"),
    (lambda f: f["qdd"].__setitem__((3, 1), np.nan), "finite"),
    (lambda f: f["q"].__setitem__((0, 2), 1e6), "within 1000 rad"),
    (lambda f: f["stops/t0"].__setitem__(0, 1e9), "increasing samples within"),
    (lambda f: f["alpha"].__setitem__(5, np.inf), "angle alpha must be finite"),
])
def test_a_damaged_plan_file_is_refused_with_the_reason(plan, tmp_path, damage, match):
    import h5py

    from slosh_toolkit.errors import DataError
    from slosh_toolkit.planning.playback import read_play_plan

    path = tmp_path / "lean.h5"
    plan.write(path)
    with h5py.File(path, "r+") as f:
        damage(f)
    with pytest.raises(DataError, match=match):
        read_play_plan(path)


@pytest.mark.parametrize("stop_at", [None, 0.3])
def test_the_hil_target_plays_the_plan_and_its_stop_as_the_exact_player(plan, tmp_path, stop_at):
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    path = tmp_path / "lean.h5"
    plan.write(path)
    events = None
    if stop_at is not None:
        events = tmp_path / "stop.toml"
        events.write_text(f"[[events]]\nat = {stop_at}\nstop = true\n")
    res = run_hil(HILConfig(plan=str(path), controller="play", alpha_lim=LIM, t_max=4.0, lockstep=True,
                            events=None if events is None else str(events)))
    s = res.summary()
    p = s["play"]
    assert p["target_stop"] == p["stop"] and p["target_rest"] == pytest.approx(p["planned_rest"])
    assert p["tracking_error_max"] < 1e-6  # the plant runs the target's commands (a late one: repeated, corrected)
    assert s["stopped"] and s["final_error"] < 1e-3 and p["end_tilt_deg"] < 1e-6 + (0.0 if stop_at is None else 90.0)
    if stop_at is None:  # the plan itself: its replayed liquid to the axis, upright at the end
        assert p["stop"] == -1 and p["planned_rest"] == pytest.approx(plan.arrivals[-1], abs=plan.cfg.Ts)
        assert s["peak_alpha"] == pytest.approx(float(np.max(plan.alpha)), abs=1e-6) and p["peak_tilt_deg"] > 15.0
    else:
        k = plan.stops[p["stop"]].k0
        assert k * plan.cfg.Ts >= stop_at - 1e-9 and (k - 10) * plan.cfg.Ts < stop_at
        assert np.all(np.isfinite(res.run.p))


def test_a_late_plant_keeps_the_played_plan_on_its_cycles(plan, tmp_path):
    """A plant the machine holds 3.5 ms (of the 4 ms period) on 40 cycles in a row: the target answers
    them from its prediction, the late states come after their cycles were answered, and it
    resynchronises to them. The plan stays on the plant's cycles (a resynchronisation to an earlier
    cycle once advanced the plan by a row instead: the robot ran up to 5 rows ahead, 0.1-0.4 rad off
    the plan, and the liquid went to 90-105 deg), and the robot runs the plan itself."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil_fewest_misses

    path = tmp_path / "lean.h5"
    plan.write(path)
    res, _ = run_hil_fewest_misses(HILConfig(plan=str(path), controller="play", alpha_lim=LIM, t_max=1.5), tries=3,
                                   stall=lambda k: 0.0035 if 60 <= k < 100 else 0.0)
    s = res.summary()
    assert s["target"]["extrapolated"] > 0  # the burst happened
    assert s["play"]["tracking_error_max"] < 1e-3, s["target"]
    assert s["peak_alpha"] <= float(np.max(plan.alpha)) + math.radians(0.05)


def test_a_played_plan_takes_stops_only(plan):
    from dataclasses import replace

    from slosh_toolkit.codegen.hil.target import TargetConfig
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.errors import ParameterError
    from slosh_toolkit.planning.playback import play_plan
    from slosh_toolkit.robots.registry import get_robot

    base = TargetConfig(cfg=QCQPConfig().vector(), prm=plan.params.vector(), target=np.zeros(4), controller="play",
                        play=play_plan(plan))
    with pytest.raises(ParameterError, match="not new targets"):
        replace(base, events=np.array([[0.5, 0.0, 0.1, 0.2, 0.3, 0.0]]))
    with pytest.raises(ParameterError, match="waypoints"):
        replace(base, waypoints=np.array([[0.1, 0.2, 0.3, 0.0, 1.0]]))
    with pytest.raises(ParameterError, match="7 joints"):  # a plan of 6 joints on a 7-joint target
        replace(base, cfg=QCQPConfig(limits=get_robot("panda").limits, qdd_max=(10.0,) * 7).vector())


def test_slosh_hil_plan_plays_a_plan_file_and_says_what_it_did(plan, tmp_path, capsys, monkeypatch):
    import json

    from clihelp import assert_bad_input, slosh

    monkeypatch.chdir(tmp_path)
    plan.write("lean.h5")
    (tmp_path / "stop.toml").write_text("[[events]]\nat = 0.2\nstop = true\n")
    r = slosh(capsys, "hil", "--scenario", "thesis-sim", "--plan", "lean.h5", "--events", "stop.toml", "--out",
              "played.h5", "--json")
    assert r.code == 0, r.err
    d = json.loads(r.out)
    assert d["play"]["stop"] >= 0 and d["play"]["target_stop"] == d["play"]["stop"]
    assert d["config"]["plan"] == "lean.h5" and d["config"]["controller"] == "play"
    assert d["config"]["alpha_lim_deg"] == pytest.approx(10.0)  # the plan's limit
    r = slosh(capsys, "hil", "--scenario", "thesis-sim", "--plan", "lean.h5", "--out", "played.h5")
    assert r.code == 0 and "peak angle to the container's axis" in r.out
    assert "played the plan (the joints tracked; no stop" in r.out
    assert "the plan peaks at the limit: no room for a fault" in r.out  # the plan rides the run's limit
    assert d["play"]["plan_peak_deg"] == pytest.approx(math.degrees(np.max(plan.alpha)))
    from slosh_toolkit.commands.hil import margin_text

    assert margin_text({"play": {"plan_peak_deg": 9.5}, "config": {"alpha_lim_deg": 10.0}}) \
        == "; the plan peaks 0.50 deg under the limit"
    assert margin_text({"play": {"plan_peak_deg": None}, "config": {"alpha_lim_deg": 10.0}}) == ""
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-exp", "--plan", "lean.h5", "--out", "x.h5"),
                     "is of the scenario 'thesis-sim'")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--plan", "lean.h5", "--controller", "mpc",
                           "--out", "x.h5"), "no --controller")
    (tmp_path / "goal.toml").write_text("[[events]]\nat = 0.2\ntarget = [0.45, 0.0, 0.4]\n")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--plan", "lean.h5", "--events", "goal.toml",
                           "--out", "x.h5"), "not new targets")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--plan", "stop.toml", "--out", "x.h5"),
                     "not a readable HDF5 file")


def test_the_egm_target_plays_the_plan_and_its_stop(plan, tmp_path):
    from slosh_toolkit.codegen.hil.egm_target import nanopb_runtime_missing
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    why = nanopb_runtime_missing()
    if why is not None:
        pytest.skip(why)
    path = tmp_path / "lean.h5"
    plan.write(path)
    (tmp_path / "stop.toml").write_text("[[events]]\nat = 0.3\nstop = true\n")
    res = run_hil(HILConfig(plan=str(path), controller="play", alpha_lim=LIM, t_max=4.0, protocol="egm",
                            lockstep=True, events=str(tmp_path / "stop.toml")))
    p = res.summary()["play"]
    assert p["stop"] >= 0 and p["target_stop"] == p["stop"] and p["target_rest"] == pytest.approx(p["planned_rest"])
    assert p["tracking_error_max"] < 1e-6  # joints in degrees over EGM, speeds the target's own prediction


@pytest.mark.slow
def test_the_tilt_frontier_plays_its_tilted_plan_and_a_stop_on_the_hil_target(tmp_path):
    from slosh_toolkit.experiments.tilt_frontier import TiltFrontierConfig, run, section

    cfg = TiltFrontierConfig(cases=("thesis-sim",), limits_deg=(10.0,), intervals=16, robust_pivot_mm=0.0,
                             stops_every_s=0.2, stops_deg=(10.0,))
    res = run(cfg, tmp_path, progress=lambda m: None)
    (r,) = res["cases"]["thesis-sim"]["rows"]
    assert r["play_match"] and r["play_peak_deg"] == pytest.approx(r["tilted_peak_deg"], abs=1e-3)
    assert r["play_end_tilt_deg"] < 1e-6 and r["stopped_end_tilt_deg"] <= 0.1
    assert r["stopped_peak_deg"] <= 10.0 + 0.05 and r["stopped_rest_s"] < r["play_rest_s"] + 1e-9
    assert (tmp_path / "thesis-sim_10deg_tilted.h5").is_file()
    text = "\n".join(str(b) for b in section(res, "tilt_frontier.png").blocks)
    assert "the Python player's stop and rest" in text and "| yes |" in text


def test_the_player_calls_no_allocator_and_keeps_no_mutable_globals():
    """slosh_play is fixed capacity: no allocator, no I/O, no writable global or static data."""
    import shutil
    import subprocess

    from slosh_toolkit.codegen.play_binding import cached_player

    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not available")
    lib = cached_player()
    undef = {s.split("@")[0] for s in subprocess.run([nm, "-u", str(lib)], capture_output=True, text=True).stdout.split()
             if s != "U"}
    assert not undef & {"malloc", "calloc", "realloc", "free", "printf", "fprintf", "fopen"}
    defined = [ln.split() for ln in subprocess.run([nm, "--defined-only", str(lib)], capture_output=True,
                                                    text=True).stdout.splitlines()]
    writable = {f[2] for f in defined if len(f) == 3 and f[1] in "bBdD"}  # .bss and .data
    crt = {"completed.0", "_DYNAMIC", "_GLOBAL_OFFSET_TABLE_", "__TMC_END__", "__dso_handle",
           "__do_global_dtors_aux_fini_array_entry", "__frame_dummy_init_array_entry"}  # the C runtime's own
    assert writable <= crt, sorted(writable - crt)


@pytest.mark.parametrize("offset", [0.0, 0.05])
def test_the_target_plays_only_from_the_plans_start(plan, tmp_path, offset):
    """A robot 0.05 rad off the plan's start (beyond 0.01) is braked where it is, not pulled to the
    plan; at the start the first command is the plan's first row."""
    from test_hil import TS, Harness

    from slosh_toolkit.codegen.hil.target import TargetConfig, TargetProcess, cached_target, write_config
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.planning.playback import play_plan

    qc = QCQPConfig(Ts=TS)
    conf = write_config(tmp_path / "play.conf", TargetConfig(cfg=qc.vector(), prm=plan.params.vector(),
                                                             target=np.zeros(4), controller="play", play=play_plan(plan),
                                                             grace_us=1e5))
    q = plan.q[0] + np.r_[offset, np.zeros(plan.q.shape[1] - 1)]
    qd = np.full(plan.q.shape[1], 0.01 if offset else 0.0)
    with TargetProcess(cached_target(), conf) as proc:
        h = Harness(proc)
        h.send_state(0, q, qd, np.zeros(4))
        cmd = h.recv()
        h.close()
    assert cmd is not None and cmd.seq == 0
    if offset:
        assert cmd.status == 4  # BAD_DATA: the joint braking
        np.testing.assert_allclose(cmd.u, np.clip(-qd / TS, -np.asarray(qc.qdd_max), qc.qdd_max))
        assert proc.counters["play_off_start_rad"] == pytest.approx(offset)
    else:
        assert cmd.status == 0 and proc.counters["play_off_start_rad"] == 0.0
        np.testing.assert_allclose(cmd.u, plan.qdd[0], atol=U_ATOL)
