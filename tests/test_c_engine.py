"""The closed loop in C (``slosh simulate --engine c``, codegen/c_engine.py, runtime/slosh_loop.c)
against the Python engine with the generated C solver: the same log fields, the joints and the
sloshing angle within 1e-9 rad over whole runs on seeded random cases (controllers, limits,
initial sloshing, model errors, scenarios and a task's robot; seeded cameras; seeded on-line
events); batches; what it refuses; no
allocator."""

from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest

from clihelp import slosh

TOL_RAD = 1e-9  # the issue's: joints and sloshing angle, every cycle of the run


def _pair(cfg, plant_scale=None):
    from dataclasses import replace

    from slosh_toolkit.codegen.c_engine import simulate_c
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import simulate
    from slosh_toolkit.robots.scenarios import scenario_liquid

    plant = None
    if plant_scale is not None:
        if cfg.task is None:
            _, params = scenario_liquid(cfg.scenario)
        else:
            from slosh_toolkit.robots.task import load_task

            params = load_task(cfg.task).params()
        plant = replace(params, wn=params.wn * plant_scale[0], xi=params.xi * plant_scale[1])
    py = simulate(cfg, controller_factory=c_controller_factory(), plant_params=plant)
    c = simulate_c(cfg, plant_params=plant)
    return py, c


def _cases(n: int, seed: int):
    from slosh_toolkit.control.simulator import SimConfig
    from slosh_toolkit.robots.task import shipped_task

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ctrl = ("reactive", "shaped", "mpc")[i % 3]
        deg = float(rng.uniform(5.0, 20.0))
        init = float(rng.choice([0.0, rng.uniform(-6.0, 6.0)]))
        err = None if rng.random() < 0.5 else (float(rng.uniform(0.9, 1.1)), float(rng.uniform(0.5, 2.0)))
        feedback = "model" if err is not None and rng.random() < 0.5 else "plant"
        kw = {"alpha_lim": math.radians(deg), "controller": ctrl, "solver": "c", "t_max": 5.0,
              "initial_alpha_deg": init, "feedback": feedback}
        where = rng.choice(["thesis-sim", "thesis-exp", "ur5"], p=[0.45, 0.35, 0.2])
        cfg = SimConfig.for_task(shipped_task("ur5_pick_place"), **kw) if where == "ur5" else \
            SimConfig(scenario=str(where), **kw)
        out.append((cfg, err))
    return out


def _camera_cases(n: int, seed: int):
    """Camera feedback: seeded cameras (rate, latency, noise, drops, wn estimated or not, preroll)
    on the scenarios and both shipped arms' tasks, every controller."""
    from slosh_toolkit.control.feedback import CameraConfig
    from slosh_toolkit.control.simulator import SimConfig
    from slosh_toolkit.robots.task import shipped_task

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        cam = CameraConfig(rate=float(rng.choice([15.0, 30.0, 60.0])), latency=float(rng.uniform(0.0, 0.1)),
                           noise_deg=float(rng.uniform(0.2, 1.5)), drop=float(rng.uniform(0.0, 0.3)),
                           seed=int(rng.integers(1000)), adapt_wn=bool(i % 2), preroll=float(rng.choice([0.0, 1.0])))
        kw = {"alpha_lim": math.radians(float(rng.uniform(5.0, 15.0))), "controller": ("shaped", "reactive", "mpc")[i % 3],
              "solver": "c", "t_max": 5.0, "feedback": "camera", "camera": cam,
              "initial_alpha_deg": float(rng.choice([0.0, 4.0]))}
        where = ("thesis-sim", "thesis-exp", "ur5_pick_place", "panda_pick_place")[i % 4]
        cfg = SimConfig.for_task(shipped_task(where), **kw) if "_" in where else SimConfig(scenario=where, **kw)
        err = None if i % 3 else (float(rng.uniform(0.9, 1.1)), 1.0)
        out.append((cfg, err))
    return out


def _event_cases(n: int, seed: int, folder):
    """On-line events: seeded files of new goals (near the first goal), stops, and both, at seeded
    times (the first cycle included), on the scenarios and the UR5 task, every controller, with
    the plant's liquid or a camera."""
    from slosh_toolkit.control.simulator import SimConfig
    from slosh_toolkit.robots.scenarios import scenario_liquid
    from slosh_toolkit.robots.task import load_task, shipped_task

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        where = ("thesis-sim", "thesis-exp", "ur5_pick_place")[i % 3]
        if where == "ur5_pick_place":
            task = load_task(shipped_task(where))
            goal = task.robot_model().fk_np(task.joint_waypoints()[1])[:3]
        else:
            from slosh_toolkit.robots.irb140 import IRB140

            goal = np.asarray(scenario_liquid(where)[0].target_pose(IRB140()), float)[:3]
        lines, t = [], float(rng.choice([0.0, rng.uniform(0.1, 0.8)]))
        for j in range(int(rng.integers(1, 4))):
            if rng.random() < 0.4:
                lines.append(f"[[events]]\nat = {t:.3f}\nstop = true\n")
            else:
                g = goal + rng.uniform(-0.06, 0.06, 3)
                lines.append(f"[[events]]\nat = {t:.3f}\ntarget = [{g[0]:.4f}, {g[1]:.4f}, {g[2]:.4f}]\n")
            t += float(rng.uniform(0.2, 1.0))
        path = folder / f"events{i}.toml"
        path.write_text("".join(lines))
        kw = {"alpha_lim": math.radians(float(rng.uniform(6.0, 15.0))), "controller": ("shaped", "reactive", "mpc")[i % 3],
              "solver": "c", "t_max": 5.0, "events": str(path), "feedback": "camera" if i % 4 == 3 else "plant"}
        cfg = SimConfig.for_task(shipped_task(where), **kw) if "_" in where else SimConfig(scenario=where, **kw)
        out.append((cfg, None))
    return out


@pytest.mark.parametrize("i", range(6))
def test_on_line_events_in_the_c_engine_give_the_python_engines_run(i, tmp_path):
    cfg, _ = _event_cases(6, seed=34, folder=tmp_path)[i]
    py, c = _pair(cfg)
    assert c.attrs["engine"] == "c" and c.attrs["mode"] == py.attrs["mode"]
    np.testing.assert_array_equal(c.t, py.t)
    assert float(np.max(np.abs(c.q - py.q))) <= TOL_RAD
    assert float(np.max(np.abs(c.alpha - py.alpha))) <= TOL_RAD
    np.testing.assert_array_equal(c.status, py.status)
    assert c.summary()["events"] == py.summary()["events"] and py.summary()["events"]
    np.testing.assert_array_equal(c.x_target, py.x_target)


@pytest.mark.parametrize("i, case", list(enumerate(_cases(9, seed=32) + _camera_cases(6, seed=33))))
def test_the_c_engine_gives_the_python_engines_run(i, case):
    cfg, err = case
    py, c = _pair(cfg, err)
    assert c.attrs["engine"] == "c" and c.attrs["mode"] == py.attrs["mode"]
    assert c.t.shape == py.t.shape, (cfg, err)
    np.testing.assert_array_equal(c.t, py.t)
    assert float(np.max(np.abs(c.q - py.q))) <= TOL_RAD
    assert float(np.max(np.abs(c.qd - py.qd))) <= TOL_RAD
    assert float(np.max(np.abs(c.alpha - py.alpha))) <= TOL_RAD
    np.testing.assert_array_equal(c.status, py.status)
    for name in ("x", "xref", "a_demand", "a", "spill", "liquid_seen", "qdd"):
        a, b = getattr(c, name), getattr(py, name)
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-7, equal_nan=True, err_msg=name)
    assert c.summary().keys() == py.summary().keys()
    if cfg.task is not None:
        np.testing.assert_allclose(c.attrs["waypoint_times"], py.attrs["waypoint_times"], equal_nan=True)


def test_a_batch_gives_the_single_runs_rows():
    from slosh_toolkit.codegen.c_engine import simulate_batch, simulate_c
    from slosh_toolkit.control.simulator import SimConfig

    cfgs = [SimConfig(alpha_lim=math.radians(d), controller=c, solver="c", t_max=4.0)
            for d in (15.0, 7.0) for c in ("reactive", "shaped")]
    rows = simulate_batch(cfgs)
    assert len(rows) == 4 and all("wall_time_s" in r for r in rows)
    for cfg, r in zip(cfgs, rows):
        s = simulate_c(cfg).summary()
        assert r["peak_alpha"] == s["peak_alpha"] and r["motion_time"] == s["motion_time"]
    logs = simulate_batch(cfgs[:1], keep_logs=True)
    assert logs[0].q.shape[1] == 6


def test_what_the_c_engine_does_not_run_is_refused_with_the_reason():
    from slosh_toolkit.codegen.c_engine import EngineUnsupported, simulate_c
    from slosh_toolkit.control.simulator import SimConfig

    with pytest.raises(EngineUnsupported, match="qcqp_period"):
        simulate_c(SimConfig(solver="c", qcqp_period=0.012))


def test_slosh_simulate_engine_c(tmp_path, capsys):
    out = tmp_path / "r.h5"
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--engine", "c", "--out", out, "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["engine"] == "c" and d["solver"] == "c" and out.exists() and math.isfinite(d["motion_time"])
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--engine", "c", "--solver", "piqp",
              "--out", out)
    assert r.code == 2 and "--solver c" in r.err
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--engine", "c", "--feedback",
              "camera", "--out", out, "--json")
    assert r.code == 0, r.err
    assert r.json()["engine"] == "c"
    ev = tmp_path / "e.toml"
    ev.write_text("[[events]]\nat = 0.5\nstop = true\n")
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--engine", "c", "--events", ev,
              "--out", out, "--json")
    assert r.code == 0, r.err
    assert r.json()["engine"] == "c" and r.json()["events"][0]["kind"] == "stop"
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--engine", "c", "--qcqp-period",
              "0.012", "--out", out)
    assert r.code == 2 and "qcqp_period" in r.err and "--engine python" in r.err


def test_the_c_loop_calls_no_allocator():
    from slosh_toolkit.codegen.loop_binding import cached_loop
    from slosh_toolkit.codegen.mpc_binding import DAQP_CALLS

    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not available")
    undef = {s.split("@")[0] for s in subprocess.run([nm, "-u", str(cached_loop())], capture_output=True,
                                                     text=True).stdout.split() if s not in ("U", "w")}
    assert undef and not undef & {"malloc", "calloc", "realloc", "free"}
    assert {s for s in undef if "daqp" in s or s in {"update_ldp", "activate_constraints"}} <= DAQP_CALLS


@pytest.mark.parametrize("scenario, deg", [("thesis-sim", 15.0), ("thesis-sim", 12.0), ("thesis-sim", 10.0),
                                           ("thesis-sim", 7.0), ("thesis-exp", 10.0), ("thesis-exp", 7.0)])
def test_the_default_is_never_slower_than_reactive_where_that_stops(scenario, deg):
    """Issue 31, 3: the shaped controller's mode oracle keeps the reactive reference where it
    stops within the limit no later; where it does not stop the shaped one stays."""
    from slosh_toolkit.codegen.c_engine import simulate_c
    from slosh_toolkit.control.simulator import SimConfig

    runs = {c: simulate_c(SimConfig(scenario=scenario, alpha_lim=math.radians(deg), controller=c, solver="c"))
            for c in ("shaped", "reactive")}
    d, r = runs["shaped"], runs["reactive"]
    assert math.degrees(float(np.max(d.alpha))) <= deg + 0.05 and math.isfinite(d.motion_time())
    if math.isfinite(r.motion_time()) and math.degrees(float(np.max(r.alpha))) <= deg + 0.05:
        assert d.motion_time() <= r.motion_time()
    if (scenario, deg) == ("thesis-sim", 10.0):
        assert d.attrs["mode"] == "reactive"  # the shaping rule alone would shape (1.516 s against 1.468)
    if deg == 7.0:
        assert d.attrs["mode"] == "shaped"  # the reactive controller does not stop there


def test_the_hil_targets_first_motion_takes_the_oracles_mode(target_exe):
    """slosh hil's session asks the same oracle and tells the target (keep_reactive): thesis-sim at
    10 deg moves as the simulator's default, the reactive reference."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil, session_setup

    cfg = HILConfig(alpha_lim=math.radians(10), t_max=2.5, lockstep=True)  # to the cycle (test_mpc_c._hil_lockstep)
    assert session_setup(cfg)[3].keep_reactive
    res = run_hil(cfg, exe=target_exe)
    assert res.summary()["motion_time"] == pytest.approx(1.468, abs=0.0045)
    assert not session_setup(HILConfig(alpha_lim=math.radians(7), t_max=2.5))[3].keep_reactive
