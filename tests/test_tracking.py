"""Playing a plan with the loop closed on the liquid (toolkit/planning/tracking.py, the C player's
tracking in codegen/runtime/slosh_play.c; issue 33): the C command against the Python gains on
seeded random states, the plan itself untouched, the liquid brought back where the joint PD lets it
leave the limit (lost commands, a liquid unlike the model), the HIL target with --track liquid,
and the refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

LIM = math.radians(10.0)
U_ATOL = 1e-9  # [rad/s^2] the C command against the Python gains' (the same sums, another order)
SHARE = 0.85  # the plan's share of the joint acceleration limits: the rest is the feedback's


@pytest.fixture(scope="module")
def tracked():
    """A tilted thesis-sim plan (12 intervals) at 85 % of the joint acceleration limits, its play
    plan and its tracking gains."""
    from slosh_toolkit.planning.plan_run import plan_motion
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.playback import play_plan
    from slosh_toolkit.planning.tracking import tracking_gains

    mp = plan_motion(scenario="thesis-sim", warm="guess",
                     cfg=PlanConfig(alpha_lim=LIM, max_tilt=math.radians(20.0), intervals=12, accel_share=SHARE))
    play = play_plan(mp)
    return mp, play, tracking_gains(play, mp.robot, mp.params)


def _limits(mp):
    return np.asarray(mp.qdd_max, float) / SHARE  # the robot's: the plan used SHARE of them


def _run(mp, play, tracking, lost=0.0, wn_scale=1.0, seed=0, after=250):
    """The C player on the simulator's plant (played_on_plant): the angle to the axis, joints, commands."""
    from slosh_toolkit.codegen.play_binding import played_on_plant

    r = played_on_plant(play, mp.robot, mp.params, _limits(mp), tracking, lost, wn_scale, seed, after)
    return r["alpha"], r["q"], r["u"]


def test_the_c_command_is_the_row_minus_the_gain_times_the_state_error(tracked, rng):
    from slosh_toolkit.codegen.play_binding import CPlayer

    mp, play, tr = tracked
    n, Ts = play.n, play.Ts
    c = CPlayer(play, _limits(mp) * 100.0, tracking=tr)  # unclipped: the law itself
    assert c.tracks_liquid
    q_ref, qd_ref = play.q0.copy(), np.zeros(n)
    for k in range(play.qdd.shape[0]):
        dz = rng.normal(0.0, 1e-3, 2 * n + 4) * (k % 7 != 0)  # every 7th cycle exactly on the plan
        u, mode, qr, qdr = c.step(k, q_ref + dz[:n], qd_ref + dz[n:2 * n], liquid=tr.p_ref[k] + dz[2 * n:])
        np.testing.assert_allclose(qr, q_ref, rtol=0, atol=1e-12)
        want = play.qdd[k] - tr.gain(k) @ dz
        np.testing.assert_allclose(u, want, rtol=0, atol=U_ATOL * max(1.0, np.max(np.abs(want))),
                                   err_msg=f"cycle {k}")
        q_ref, qd_ref = q_ref + Ts * qd_ref + 0.5 * Ts * Ts * play.qdd[k], qd_ref + Ts * play.qdd[k]


def test_a_cycle_without_the_liquid_holds_its_last_measured_error(tracked, rng):
    from slosh_toolkit.codegen.play_binding import CPlayer

    mp, play, tr = tracked
    n = play.n
    c = CPlayer(play, _limits(mp) * 100.0, tracking=tr)
    e = rng.normal(0.0, 1e-2, 4)
    c.step(0, play.q0, np.zeros(n), liquid=tr.p_ref[0] + e)
    u, _, qr, qdr = c.step(1, play.q0, np.zeros(n), liquid=None)  # the joints off the plan's sample 1
    dz = np.r_[play.q0 - qr, -qdr, e]
    np.testing.assert_allclose(u, play.qdd[1] - tr.gain(1) @ dz, rtol=0, atol=1e-8)
    u_nan, _, _, _ = c.step(1, play.q0, np.zeros(n), liquid=np.full(4, np.nan))  # not finite: not measured
    np.testing.assert_allclose(u_nan, u, rtol=0, atol=1e-12)


def test_on_the_plan_the_tracking_player_commands_the_plan_itself(tracked):
    mp, play, tr = tracked
    alpha, Q, U = _run(mp, play, tr)
    np.testing.assert_allclose(U[:play.qdd.shape[0]], play.qdd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(Q[:mp.q.shape[0]], mp.q, rtol=0, atol=1e-9)
    assert np.max(alpha) <= np.max(mp.alpha) + 1e-6


@pytest.mark.parametrize("lost, wn_scale", [(0.05, 1.0), (0.0, 0.9), (0.0, 1.1)])
def test_the_liquid_tracking_holds_what_the_joint_pd_lets_go(tracked, lost, wn_scale):
    """Seeded faults on this plan (measured: 5 % lost commands, the PD 9.99-10.01 deg and the tracking
    9.99; the plant's wn at 0.9 and 1.1 times the plan's, the PD 13.9 and 15.2 deg, the tracking 10.5
    and 10.2): never above the PD, within the limit + 0.05 deg when only commands are lost, and
    within 1 deg of it where the PD is 4-5 deg over."""
    mp, play, tr = tracked
    for seed in range(3 if lost else 1):
        pd, _, _ = _run(mp, play, None, lost, wn_scale, seed)
        lq, Q, U = _run(mp, play, tr, lost, wn_scale, seed)
        assert np.all(np.isfinite(lq)) and np.all(np.isfinite(U))
        assert np.all(np.abs(U) <= _limits(mp) + 1e-12)
        msg = f"seed {seed}: tracking {math.degrees(np.max(lq)):.4f} deg, PD {math.degrees(np.max(pd)):.4f}"
        assert np.max(lq) <= np.max(pd) + 1e-9, msg
        if wn_scale == 1.0:
            assert np.max(lq) <= LIM + math.radians(0.05), msg
        else:
            assert np.max(pd) > LIM + math.radians(3.0) and np.max(lq) <= LIM + math.radians(1.0), msg
        np.testing.assert_allclose(Q[-1], mp.q[-1], rtol=0, atol=1e-6)  # back at the arrival, at rest


def test_the_tracking_refuses_bad_weights_gains_and_spacing(tracked):
    from dataclasses import replace

    from slosh_toolkit.codegen.play_binding import CPlayer
    from slosh_toolkit.errors import DataError, ParameterError
    from slosh_toolkit.planning.tracking import TrackingGains, TrackingWeights, tracking_gains

    mp, play, tr = tracked
    with pytest.raises(ParameterError, match="weight liquid"):
        TrackingWeights(liquid=-1.0)
    with pytest.raises(ParameterError, match="weight u"):
        TrackingWeights(u=float("nan"))
    with pytest.raises(DataError, match="p_ref"):
        TrackingGains(every=tr.every, K=tr.K, p_ref=tr.p_ref[:-3])
    with pytest.raises(DataError, match="finite"):
        TrackingGains(every=tr.every, K=np.full_like(tr.K, np.inf), p_ref=tr.p_ref)
    with pytest.raises(ParameterError, match="spacing every"):
        tracking_gains(play, mp.robot, mp.params, every=0)
    short = replace(play, qdd=play.qdd[:-5])
    with pytest.raises(ParameterError, match="rows"):
        CPlayer(short, _limits(mp), tracking=tr)


def test_slosh_hil_track_liquid_plays_the_plan_with_the_tracking(tracked, tmp_path):
    """The HIL target with --track liquid (lockstep): the plan's motion and liquid, the configuration
    carrying the tracking; --track liquid without a plan is refused."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil
    from slosh_toolkit.errors import ParameterError

    mp, play, _ = tracked
    path = tmp_path / "lean.h5"
    mp.write(path)
    res = run_hil(HILConfig(scenario="thesis-sim", alpha_lim=LIM, t_max=2.0, controller="play", plan=str(path),
                            lockstep=True, track="liquid"))
    s = res.summary()
    assert s["config"]["track"] == "liquid" and s["deadline_misses"] == 0
    assert s["peak_alpha_deg"] <= math.degrees(np.max(mp.alpha)) + 1e-6
    assert s["play"]["tracking_error_max"] < 1e-6
    with pytest.raises(ParameterError, match="tracks a played plan"):
        HILConfig(scenario="thesis-sim", alpha_lim=LIM, track="liquid")


@pytest.mark.parametrize("damage, fragment", [
    (lambda ls: [x for x in ls if not x.startswith("play_liquid")][:] + ["play_liquid 1 0 0 0"], "liquid tracking"),
    (lambda ls: [x for i, x in enumerate(ls) if not (x.startswith("play_gain_row") and i == len(ls) - 1)],
     "liquid tracking"),  # the last gain lacks a row
    (lambda ls: [x.replace("play_gain_row 5 ", "play_gain_row 6 ", 1) if x.startswith("play_gain_row") and i % 2
                 else x for i, x in enumerate(ls)], "bad value of play_gain_row"),  # one gain, two spacings
    (lambda ls: [x if not x.startswith("play_gain_row") else x.rsplit(" ", 1)[0] + " nan" for x in ls],
     "bad value of play_gain_row"),
    (lambda ls: [x if not x.startswith("play_liquid") else "play_liquid 1 2 3" for x in ls],
     "bad value of play_liquid"),
])
def test_the_target_refuses_a_damaged_tracking_configuration(tracked, target_exe, tmp_path, damage, fragment):
    import subprocess

    from slosh_toolkit.codegen.hil.target import TargetConfig, write_config
    from slosh_toolkit.control.qcqp import QCQPConfig

    mp, play, tr = tracked
    assert tr.every == 5
    qc = QCQPConfig(Ts=play.Ts, alpha_lim=LIM)
    tc = TargetConfig(cfg=qc.vector(), prm=mp.params.vector(), target=mp.robot.fk_np(mp.q[-1])[:4],
                      controller="play", play=play, play_tracking=tr)
    good = write_config(tmp_path / "good.conf", tc)
    lines = good.read_text().splitlines()
    assert sum(x.startswith("play_gain_row") for x in lines) == tr.K.shape[0] * play.n
    bad = tmp_path / "bad.conf"
    bad.write_text("\n".join(damage(lines)) + "\n")
    p = subprocess.run([str(target_exe), "--config", str(bad)], capture_output=True, text=True, timeout=20)
    assert p.returncode == 2 and fragment in p.stderr, p.stderr


def test_the_track_play_experiment_plays_its_plans_and_writes_its_section(tmp_path):
    from slosh_toolkit.errors import ParameterError
    from slosh_toolkit.experiments.track_play import TrackPlayConfig, plot, run, section

    with pytest.raises(ParameterError, match="margin_deg"):  # refused before any plan is made
        run(TrackPlayConfig(margin_deg=10.0), tmp_path, progress=lambda m: None)
    cfg = TrackPlayConfig(intervals=12, warm="guess", margin_deg=0.5, seeds=(0,), wn_scales=(1.1,), hil=True,
                          hil_seeds=(0,), t_max=1.5)
    res = run(cfg, tmp_path, progress=lambda m: None)
    assert [(p["share"], p["margin_deg"]) for p in res["plans"]] == [(1.0, 0.0), (0.85, 0.0), (0.85, 0.5)]
    assert res["plans"][1]["motion_time"] > res["plans"][0]["motion_time"]  # the room costs time
    assert len(res["rows"]) == 6 and len(res["hil"]) == 6
    for r in res["rows"]:
        assert math.isfinite(r["pd_deg"]) and r["track_deg"] <= r["pd_deg"] + 1e-6
    wn = [r for r in res["rows"] if r["plan"] == "85 %" and r["wn_scale"] == 1.1][0]
    assert wn["track_deg"] < wn["pd_deg"] - 3.0
    margin = res["plans"][2]
    assert margin["peak_deg"] <= 9.5 + 0.05 and margin["label"] == "85 %, 0.5 deg margin"
    lost = [r for r in res["rows"] if r["plan"] == margin["label"] and r["lost"] > 0.0][0]
    assert lost["track_deg"] <= 10.0  # the margin holds the limit where the plan at it could not be held
    assert all(math.isfinite(h["peak_deg"]) and h["track"] in ("joints", "liquid") for h in res["hil"])
    assert (tmp_path / res["plans"][1]["file"]).is_file() and (tmp_path / margin["file"]).is_file()
    fig = plot(res, tmp_path / "track_play.png")
    text = "\n".join(str(b) for b in section(res, fig.name).blocks)
    assert "liquid tracking" in text and "HIL target" in text and "0.5 deg margin" in text and fig.is_file()
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import session_setup

    def setup(name):
        return session_setup(HILConfig(scenario="thesis-sim", alpha_lim=LIM, controller="play", track="liquid",
                                       plan=str(tmp_path / name)))

    with pytest.warns(UserWarning, match="accel-share 0.85"):  # the plan without room
        setup(res["plans"][0]["file"])
    assert setup(res["plans"][1]["file"])[3].play_tracking is not None  # with room: no warning (errors here)
