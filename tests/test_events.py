"""On-line events (``--events FILE.toml``): new targets and emergency stops, for every controller."""

from __future__ import annotations

import math

import h5py
import json
import numpy as np
import pytest

from clihelp import assert_bad_input, slosh
from slosh_toolkit.control.events import Event, braking_limits, braking_point, load_events
from slosh_toolkit.errors import InputError, ParameterError
from slosh_toolkit.robots.task import shipped_task

LIMIT_TOL_DEG = 0.05  # the margin on the true peak


def _write(tmp_path, text: str, name: str = "ev.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, fragment", [
    ("[[events]]\nat = 1\n", "exactly one of"),
    ("[[events]]\nat = 1\nstop = true\ntarget = [0.4, 0, 0.4]\n", "exactly one of"),
    ("[[events]]\nat = 1\nstop = false\n", "stop must be true"),
    ("[[events]]\nstop = true\n", "missing at"),
    ("[[events]]\nat = -1\nstop = true\n", "at must lie in"),
    ("[[events]]\nat = 1e400\nstop = true\n", "at must"),
    ("[[events]]\nat = 1\ntarget = [0.4, 0]\n", "3 entries"),
    ("[[events]]\nat = 1\ntarget = [0.4, 0, 1e9]\n", "within"),
    ("[[events]]\nat = 1\nspeed = 2\n", "unknown field"),
    ("at = 1\n", "unknown field"),
    ("", "is empty"),
    ("events = []\n", "no [[events]]"),
    ("[[events]]\nat = 1\nstop = true\n" * 101, "at most 100"),
])
def test_a_bad_events_file_is_refused_naming_the_field(tmp_path, text, fragment):
    with pytest.raises(InputError) as e:
        load_events(_write(tmp_path, text))
    assert fragment in str(e.value)


def test_events_are_sorted_by_time_and_described(tmp_path):
    evs = load_events(_write(tmp_path, "[[events]]\nat = 2\nstop = true\n[[events]]\nat = 0.5\nq_deg = [0, 10, 20, 0, 60, 0]\n"))
    assert [e.at for e in evs] == [0.5, 2.0] and evs[0].kind == "target" and evs[1].kind == "stop"
    assert "deg" in evs[0].describe() and "stop" in evs[1].describe()
    with pytest.raises(ParameterError, match="at must lie"):
        Event(at=math.nan, kind="stop")


def test_braking_stays_within_the_limits_and_ends_together_on_seeded_random_states():
    rng = np.random.default_rng(7)
    for _ in range(500):
        v = rng.normal(size=4) * rng.uniform(0.01, 1.0)
        v[rng.uniform(size=4) < 0.2] = 0.0
        a_max = rng.uniform(0.2, 5.0, size=4)
        a_h = rng.uniform(0.1, 3.0) if rng.uniform() < 0.8 else math.inf
        a = braking_limits(v, a_max, a_h)
        assert np.all(np.isfinite(a)) and np.all(a <= a_max * (1 + 1e-12))
        moving = np.abs(v) > 0
        if not moving.any():
            continue
        assert math.hypot(a[0] * moving[0], a[1] * moving[1]) <= a_h * (1 + 1e-9)
        t = np.abs(v[moving]) / a[moving]  # every moving axis stops at the same time: a straight braking
        assert np.ptp(t) <= 1e-9 * max(1.0, float(np.max(t)))
        x = rng.normal(size=4)
        d = braking_point(x, v, a) - x
        assert np.all(np.sign(d[moving]) == np.sign(v[moving])) and np.all(d[~moving] == 0)


def _run(capsys, tmp_path, events: str, *args: str) -> dict:
    ev = _write(tmp_path, events)
    r = slosh(capsys, "simulate", *args, "--solver", "c", "--events", ev, "--out", tmp_path / "run.h5", "--json")
    assert r.code == 0, r.err
    return r.json()


@pytest.mark.parametrize("controller", ["reactive", "shaped"])
@pytest.mark.parametrize("deg", [10.0, 5.0])
def test_an_emergency_stop_brakes_to_rest_within_the_limit(capsys, tmp_path, controller, deg):
    d = _run(capsys, tmp_path, "[[events]]\nat = 0.6\nstop = true\n", "--scenario", "thesis-sim",
             "--alpha-lim", str(deg), "--controller", controller)
    (e,) = d["events"]
    assert e["kind"] == "stop" and abs(e["at"] - 0.6) < 1e-9
    assert math.isfinite(e["reached_after"]) and e["reached_after"] < 3.0  # at rest at the braking point
    assert 0.05 < e["distance"] < 0.5  # it was moving and did not go on to the target (0.75 m away)
    assert d["stopped"] and d["peak_alpha_deg"] <= deg + LIMIT_TOL_DEG
    with h5py.File(tmp_path / "run.h5") as f:
        logged = json.loads(f.attrs["events"])
        assert logged[0]["kind"] == "stop"
        np.testing.assert_allclose(f.attrs["x_target"][:3], e["goal"])


@pytest.mark.parametrize("deg", [10.0, 5.0])
def test_a_new_target_while_moving_is_reached_at_rest_within_the_limit(capsys, tmp_path, deg):
    d = _run(capsys, tmp_path, "[[events]]\nat = 0.6\ntarget = [0.45, 0.0, 0.4]\n", "--scenario", "thesis-sim",
             "--alpha-lim", str(deg), "--controller", "shaped")
    (e,) = d["events"]
    np.testing.assert_allclose(e["goal"], [0.45, 0.0, 0.4], atol=1e-6)
    assert math.isfinite(e["reached_after"]) and d["final_error"] <= 1e-3
    assert d["peak_alpha_deg"] <= deg + LIMIT_TOL_DEG


def test_the_reactive_controller_retargets_at_a_loose_limit(capsys, tmp_path):
    d = _run(capsys, tmp_path, "[[events]]\nat = 0.6\ntarget = [0.45, 0.0, 0.4]\n", "--scenario", "thesis-sim",
             "--alpha-lim", "15", "--controller", "reactive")
    assert math.isfinite(d["events"][0]["reached_after"]) and d["peak_alpha_deg"] <= 15 + LIMIT_TOL_DEG


def test_a_stop_ends_a_task_before_its_later_waypoints(capsys, tmp_path):
    d = _run(capsys, tmp_path, "[[events]]\nat = 0.3\nstop = true\n", "--task", shipped_task("ur5_pick_place"))
    (e,) = d["events"]
    assert math.isfinite(e["reached_after"]) and d["stopped"]
    with h5py.File(tmp_path / "run.h5") as f:
        times = f.attrs["waypoint_times"]
    assert np.isnan(times[-1])  # the place pose was never reached


def test_an_unreachable_or_bad_events_file_exits_2_before_any_work(capsys, tmp_path):
    out = tmp_path / "run.h5"
    far = _write(tmp_path, "[[events]]\nat = 0.5\ntarget = [3.0, 0.0, 0.4]\n", "far.toml")
    bad = _write(tmp_path, "[[events]]\nat = 0.5\n", "bad.toml")
    for ev, fragment in ((far, "event 1"), (bad, "exactly one of"), (tmp_path / "none.toml", "none.toml")):
        r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--solver", "c",
                  "--events", ev, "--out", out)
        assert_bad_input(r, fragment)
        assert not out.exists()


def test_the_events_file_is_an_input_of_the_output_checks(capsys, tmp_path):
    ev = _write(tmp_path, "[[events]]\nat = 0.5\nstop = true\n")
    before = ev.read_bytes()
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--events", ev, "--out", ev)
    assert r.code == 2 and ev.read_bytes() == before


def test_a_sweep_takes_an_events_file_as_an_input_and_reports_the_event(tmp_path):
    from slosh_toolkit.sweeps.jobs import run_one
    from slosh_toolkit.sweeps.spec import load_spec

    _write(tmp_path, "[[events]]\nat = 0.6\nstop = true\n")
    spec = _write(tmp_path, 'job = "simulate"\ntask = "thesis-sim"\n[base]\nevents = "ev.toml"\nalpha_lim_deg = 10\n'
                            '[axes]\ncontroller = ["reactive", "shaped"]\n', "spec.toml")
    assert str(tmp_path / "ev.toml") in load_spec(spec).input_files()
    row = run_one("simulate", "thesis-sim", {"events": "ev.toml", "alpha_lim_deg": 10.0, "controller": "shaped"},
                  str(tmp_path))
    assert row["status"] == "ok", row["error"]
    assert 0.0 < row["event_reached_after"] < 3.0 and row["within_limit"]


def _hil(tmp_path, events: str, controller: str, deg: float, target_exe, **kw):
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    ev = _write(tmp_path, events)
    # in lockstep: compared to the cycle with the simulation, whatever the machine's load (docs/hil.md)
    return run_hil(HILConfig(alpha_lim=math.radians(deg), controller=controller, events=str(ev), t_max=6.0,
                             lockstep=True, **kw), exe=target_exe)


@pytest.mark.parametrize("controller, events", [
    ("shaped", "[[events]]\nat = 0.6\nstop = true\n"),
    ("reactive", "[[events]]\nat = 0.6\nstop = true\n"),
    ("shaped", "[[events]]\nat = 0.6\ntarget = [0.45, 0.0, 0.4]\n"),
])
def test_the_hil_target_applies_the_events_as_the_simulation_does(capsys, tmp_path, target_exe, controller, events):
    """The generated controller in the HIL target against the Python controller with the generated C
    step: the same event, the same braking point, the same motion (to the cycle)."""
    deg = 10.0
    res = _hil(tmp_path, events, controller, deg, target_exe)
    h = res.summary()
    d = _run(capsys, tmp_path, events, "--scenario", "thesis-sim", "--alpha-lim", str(deg), "--controller",
             controller, "--t-max", "6")
    (eh,), (es,) = h["events"], d["events"]
    assert eh["kind"] == es["kind"] and eh["at"] == es["at"]
    np.testing.assert_allclose(eh["goal"], es["goal"], atol=1e-9)
    assert math.isfinite(eh["reached_after"]) and abs(eh["reached_after"] - es["reached_after"]) <= 0.0041
    assert h["stopped"] and h["final_error"] <= 1e-3 and h["peak_alpha_deg"] <= deg + LIMIT_TOL_DEG
    if "distance" in es:
        assert abs(eh["distance"] - es["distance"]) <= 1e-4


def test_a_stop_ends_a_hil_task(tmp_path):
    res = _hil(tmp_path, "[[events]]\nat = 0.3\nstop = true\n", "shaped", 10.0, None,  # the UR5's own target
               task=str(shipped_task("ur5_pick_place")))
    s = res.summary()
    (e,) = s["events"]
    assert e["kind"] == "stop" and math.isfinite(e["reached_after"]) and s["stopped"]
    assert np.isnan(res.attrs["waypoint_times"][-1])


def test_the_events_experiment_reports_each_controller(tmp_path):
    from slosh_toolkit.experiments.online_frontier import EventsConfig, plot, run, section

    res = run(EventsConfig(cases=("thesis-sim",), limits_deg=(10.0,)), tmp_path, progress=lambda s: None)
    assert [r["controller"] for r in res["rows"]] == ["reactive", "shaped", "mpc"]
    for r in res["rows"]:
        assert math.isfinite(r["stop_after"]) and 0.05 < r["stop_distance"] < 0.5
        assert r["stop_peak_deg"] <= 10.0 + LIMIT_TOL_DEG and r["target_peak_deg"] <= 10.0 + LIMIT_TOL_DEG
        assert abs(r["stop_at"] - 0.4 * r["motion_time"]) <= 0.004 + 1e-9
    fig = plot(res, tmp_path / "events.png")
    assert fig.stat().st_size > 5_000
    sec = section(res, fig.name)
    assert sec.figures == [(fig.name, sec.figures[0][1])] and any("| thesis-sim |" in b for b in sec.blocks)


def test_a_sweep_with_a_bad_events_file_is_refused_before_any_run(capsys, tmp_path):
    _write(tmp_path, "[[events]]\nat = 0.6\n")
    spec = _write(tmp_path, 'job = "simulate"\ntask = "thesis-sim"\n[base]\nevents = "ev.toml"\nalpha_lim_deg = 10\n',
                  "spec.toml")
    r = slosh(capsys, "sweep", spec, "--out", tmp_path / "r.parquet")
    assert_bad_input(r, "exactly one of")
    assert not (tmp_path / "r.parquet").exists()
