"""The C MPC ``slosh_mpc`` (codegen/runtime/slosh_mpc.c, the HIL target's MPC) against the Python
one (slosh_toolkit.control.mpc, mpc_controller): the condensed matrices, every solve on seeded
random states, a whole closed loop's references, refused inputs, and no allocator."""

from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest

from slosh_toolkit.control.mpc import MPCConfig, MPCSolver, axis_problem
from slosh_toolkit.liquid.pendulum import SloshParams

PRM = SloshParams(wn=20.84, xi=0.017, mass=0.0546)
XD, XDD = [2.0, 2.0, 0.6, 3.0], [4.0, 4.0, 3.0, 10.0]
MATRIX_RTOL = 1e-12  # relative to the largest entry: the same sums in another order
U_ATOL = 1e-7  # m/s^2: DAQP's solution from round-off-different data (measured: 3e-10)
WARM_ATOL = 2e-6  # m/s^2: a warm start's optimum, another working set within DAQP's primal tolerance 1e-6 (measured: 5e-7)
HORIZON_ATOL = 5e-3  # m/s^2: the horizon's last nodes, warm against cold (measured: 1.1e-3 at the last two, 3e-11 at the 99th percentile)
REF_ATOL = 1e-9  # m, m/s: the reference 4 ms on (Ts^2/2 and Ts times U_ATOL, with margin)


@pytest.fixture(scope="module")
def cmpc_lib():
    from slosh_toolkit.codegen.build import BuildError
    from slosh_toolkit.codegen.mpc_binding import cached_mpc

    try:
        return cached_mpc()
    except BuildError as e:  # no compiler, or no DAQP in CasADi's wheel
        pytest.skip(str(e))


def _pair(lib, cfg=None):
    from slosh_toolkit.codegen.mpc_binding import CMPC

    p = axis_problem(PRM.wn, PRM.xi, PRM.L, cfg or MPCConfig())
    return p, CMPC(p, 0.004, XD, XDD, shared=lib)


@pytest.mark.parametrize("cfg", [MPCConfig(), MPCConfig(N=12, sides=8, w_slosh=0.0), MPCConfig(N=60, sides=32)])
def test_the_condensed_matrices_equal_the_python_ones(cmpc_lib, cfg):
    p, c = _pair(cmpc_lib, cfg)
    m = c.matrices()
    ref = {"H": p.H, "F": p.F, "A": p.rows(), "A0": np.vstack([p.R0, p.S0, p.E0])}
    for k, r in ref.items():
        assert m[k].shape == r.shape
        assert np.max(np.abs(m[k] - r)) <= MATRIX_RTOL * np.max(np.abs(r)), k


def _random_axis_states(seed: int, n: int):
    """``n`` seeded random along-axis problems: (x0, radius, overshoot)."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x0 = np.array([rng.uniform(-0.8, 0.1), rng.uniform(-1.5, 1.5), rng.uniform(-0.15, 0.15), rng.uniform(-2, 2)])
        r = math.radians(float(rng.choice([5.0, 10.0, 15.0])))
        yield x0, r, (5e-4 if rng.random() < 0.5 else math.inf)


@pytest.mark.parametrize("warm", [False, True], ids=["cold", "warm"])
def test_every_solve_equals_casadis_daqp_on_random_states(cmpc_lib, warm):
    """200 seeded random states (error up to 0.8 m, speeds to 1.5 m/s, liquid to 0.15 rad, limits
    5-15 deg, with and without the overshoot row): the same success, the same accelerations. Cold
    (reset before each solve: no working set, as CasADi's setup on every call) to round-off, the
    failures' shifted optimum aside (a reset clears it); warm
    (one after another, each from the last optimum's working set, which here belongs to an unrelated
    state: the hardest start) within DAQP's tolerances."""
    p, c = _pair(cmpc_lib)
    s = MPCSolver(p)
    n_ok = 0
    for x0, r, ov in _random_axis_states(11, 200):
        if not warm:
            c.reset()
        sp = s.solve(x0, r, ov)
        u, st = c.solve_axis(0, x0, r, ov)
        assert (st == 1) == sp.ok
        assert np.all(np.isfinite(u))
        if warm or sp.ok:  # a failure answers the shifted last optimum, which a reset clears
            np.testing.assert_allclose(u, sp.u, rtol=0, atol=WARM_ATOL if warm else U_ATOL)
        n_ok += sp.ok
    assert 50 <= n_ok < 200  # both kinds of answer were compared


def test_warm_starts_take_fewer_iterations_along_a_closed_loop(cmpc_lib):
    """The states of a closed loop (thesis-sim, 5 deg, the Python MPC) replayed through the C MPC
    twice, warm (as the HIL target runs it) and reset before every period (cold): the same first
    acceleration (the one applied) to round-off, the rest of the horizon within DAQP's tolerances
    (its last nodes are loosely determined), and a small share of the cold start's DAQP iterations
    (the real-time path's worst case; measured: the step's worst cycle went from 2.6 to 0.6 ms)."""
    import functools

    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.control.controller import make_controller
    from slosh_toolkit.control.simulator import SimConfig, simulate

    calls = []

    class Recording(MPCSolver):
        def solve(self, x0, r, overshoot=math.inf):
            calls.append((self.axis_index, np.array(x0, float), r, overshoot))
            return super().solve(x0, r, overshoot)

    def solvers(prob, qcqp_cfg):
        a, b = Recording(prob), Recording(prob)
        a.axis_index, b.axis_index = 0, 1
        return a, b

    cfg = SimConfig(alpha_lim=math.radians(5), controller="mpc", solver="c", t_max=2.5)
    res = simulate(cfg, controller_factory=functools.partial(make_controller, solver_factory=c_solver, mpc_solvers=solvers))
    assert math.isfinite(res.motion_time()) and len(calls) > 500
    p, c = _pair(cmpc_lib)
    its = {}
    for warm in (True, False):
        total, us = 0, []
        for axis, x0, r, ov in calls:
            if not warm:
                c.reset()
            u, st = c.solve_axis(axis, x0, r, ov)
            total += c.iterations(axis)
            us.append((st, u))
        its[warm] = (total, us)
    for (sw, uw), (sc, uc) in zip(its[True][1], its[False][1]):
        assert sw == sc
        if sw == 1:  # (a failure answers the shifted last optimum, which the reset clears)
            assert abs(uw[0] - uc[0]) <= U_ATOL  # the acceleration applied (measured: 2e-12)
            np.testing.assert_allclose(uw, uc, rtol=0, atol=HORIZON_ATOL)
    assert its[True][0] < 0.3 * its[False][0], (its[True][0], its[False][0])


def test_a_closed_loops_references_equal_the_python_controllers(cmpc_lib):
    """thesis-sim at 10 deg with the Python MPC: every period's inputs replayed through the C MPC
    give the same reference (and the same failed periods)."""
    import functools

    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.codegen.mpc_binding import CMPC
    from slosh_toolkit.control import mpc_controller
    from slosh_toolkit.control.controller import make_controller
    from slosh_toolkit.control.simulator import SimConfig, simulate

    seen = []
    orig = mpc_controller.MPCController.reference

    def spy(self, x4, v4):
        lim = max(self.cfg.qcqp.alpha_lim - self._back_off, 0.0)
        inp = (np.array(x4), np.array(v4), self._dp.copy(), lim, np.array(self.x_target, float))
        xr, xdr = orig(self, x4, v4)
        seen.append((inp, xr.copy(), xdr.copy(), self))
        return xr, xdr

    mpc_controller.MPCController.reference = spy
    try:  # the Python MPC on CasADi's DAQP (c_controller_factory would give it the C MPC's solvers)
        simulate(SimConfig(alpha_lim=math.radians(10), controller="mpc", solver="c", t_max=2.0),
                 controller_factory=functools.partial(make_controller, solver_factory=c_solver))
    finally:
        mpc_controller.MPCController.reference = orig
    ctrl = seen[0][3]
    qc = ctrl.cfg.qcqp
    c = CMPC(ctrl.axis, qc.Ts, qc.xd_max, qc.xdd_max, shared=cmpc_lib)
    worst = 0.0
    for (x4, v4, dp, lim, tgt), xr, xdr, _ in seen:
        cx, cv, st = c.update(x4, v4, dp, lim, tgt)
        assert st in (0, 2)
        worst = max(worst, float(np.max(np.abs(cx - xr))), float(np.max(np.abs(cv - xdr))))
    assert len(seen) > 400 and worst <= REF_ATOL


def test_non_finite_inputs_are_refused_with_finite_outputs(cmpc_lib):
    _, c = _pair(cmpc_lib)
    tgt = [0.4, -0.3, 0.2, 0.1]
    xr, xdr, st = c.update([math.nan, 0, 0, 0], [0] * 4, [0] * 4, 0.17, tgt)
    assert st == 1 and np.all(np.isfinite(xr)) and np.all(xdr == 0) and list(xr) == tgt
    u, st = c.solve_axis(0, [0, math.inf, 0, 0], 0.1)
    assert st != 1 and np.all(np.isfinite(u))


def test_bad_configurations_are_refused(cmpc_lib):
    from slosh_toolkit.codegen.mpc_binding import CMPC
    from slosh_toolkit.errors import ParameterError

    p = axis_problem(PRM.wn, PRM.xi, PRM.L, MPCConfig(N=61))  # beyond SLOSH_MPC_MAX_N
    with pytest.raises(ParameterError, match="slosh_mpc_init"):
        CMPC(p, 0.004, XD, XDD, shared=cmpc_lib)


def test_the_c_mpc_calls_no_allocator(cmpc_lib):
    """slosh_mpc's own code never allocates, and of DAQP it calls only functions that do not
    (its setup functions allocate; they are not called)."""
    from slosh_toolkit.codegen.mpc_binding import DAQP_CALLS

    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not available")
    undef = {s.split("@")[0] for s in subprocess.run([nm, "-u", str(cmpc_lib)], capture_output=True,
                                                     text=True).stdout.split() if s != "U"}
    assert not undef & {"malloc", "calloc", "realloc", "free"}
    daqp = {s for s in undef if "daqp" in s or s in {"update_ldp", "activate_constraints"}}
    assert daqp and daqp <= DAQP_CALLS
    assert not {"setup_daqp", "setup_daqp_ldp", "allocate_daqp_workspace", "daqp_quadprog"} & undef


def _hil_lockstep(cfg, exe):
    """The run in lockstep (docs/hil.md): a real-time run on a loaded machine misses deadlines for
    reasons outside the code (measured on this 2-core machine: about half the MPC sessions missed
    one of their first cycles, and CI's loaded machine failed this test with eight tries), and the
    test compares the target with the Python MPC to the cycle. ``mpc_realtime`` measures the
    real-time figures."""
    from dataclasses import replace

    from slosh_toolkit.codegen.hil.session import run_hil

    res = run_hil(replace(cfg, lockstep=True), exe=exe)
    assert res.summary()["deadline_misses"] == 0
    return res


def test_the_hil_target_runs_the_mpc_as_the_python_closed_loop(target_exe):
    """thesis-sim at 10 deg: the target's MPC holds the limit, arrives calm, and moves as the
    Python MPC does (the same motion time to a few cycles; its trajectory within 1 mm)."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.control.simulator import SimConfig, simulate

    lim = math.radians(10)
    res = _hil_lockstep(HILConfig(alpha_lim=lim, t_max=3.0, controller="mpc"), target_exe)
    s = res.summary()
    sim = simulate(SimConfig(alpha_lim=lim, controller="mpc", solver="c", t_max=3.0),
                   controller_factory=c_controller_factory())
    assert s["peak_alpha"] <= lim + math.radians(0.05) and s["stopped"]
    assert abs(s["motion_time"] - sim.motion_time()) <= 3 * 0.004
    assert res.target_counters["mpc_failures"] == 0 and isinstance(res.target_counters["mpc_cold_retries"], int)
    x_hil = np.asarray(res.sim_result().x)[:, :3]
    n = min(len(sim.t), len(x_hil))
    x_hil = x_hil[:n]
    assert float(np.max(np.linalg.norm(x_hil - sim.x[:n, :3], axis=1))) <= 1e-3


def test_the_hil_targets_mpc_stops_on_an_event(target_exe, tmp_path, scenario):
    """A stop at 0.5 s: the target's MPC replans to the braking point, as the Python MPC does (at
    rest within 1 mm of where the Python one comes to rest), within the limit."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.control.simulator import SimConfig, simulate

    ev = tmp_path / "stop.toml"
    ev.write_text("[[events]]\nat = 0.5\nstop = true\n")
    lim = math.radians(10)
    res = _hil_lockstep(HILConfig(alpha_lim=lim, t_max=2.5, controller="mpc", events=str(ev)), target_exe)
    s = res.summary()
    sim = simulate(SimConfig(alpha_lim=lim, controller="mpc", solver="c", t_max=2.5, events=str(ev)),
                   controller_factory=c_controller_factory())
    assert s["peak_alpha"] <= lim + math.radians(0.05) and s["stopped"]
    x = np.asarray(res.sim_result().x)[:, :3]
    assert float(np.linalg.norm(x[-1] - sim.x[-1, :3])) <= 1e-3
    goal = np.asarray(scenario[2])[:3]
    assert float(np.linalg.norm(x[-1] - goal)) > 0.2  # short of the goal


def test_the_step_benchmark_replays_the_mpc_in_c(tmp_path):
    """``slosh bench --controller mpc``'s step benchmark: a recorded Python MPC run replayed through
    the whole C step (task state, slosh_mpc, QCQP) gives the Python commands, deterministically."""
    from slosh_toolkit.codegen.benchmark import StepBenchConfig, run_steps

    r = run_steps(StepBenchConfig(controllers=("mpc",), runs=(("thesis-sim", 10.0),), repeat=2, t_max=3.0),
                  workdir=tmp_path)
    (row,) = r["runs"]
    assert row["mode"] == "mpc" and row["max_abs_du"] <= 1e-6
    assert 0 < row["motion"]["median"] <= row["motion"]["max"] and row["motion"]["steps"] > 300
    assert r["controllers"]["mpc"]["steps"] == row["steps"]


def test_the_realtime_experiment_reports_python_and_c(tmp_path):
    from slosh_toolkit.experiments.mpc_realtime import RealtimeConfig, plot, run, section

    res = run(RealtimeConfig(cases=("thesis-sim",), limits_deg=(15.0,), t_max=2.0), tmp_path, progress=lambda m: None)
    (r,) = res["rows"]
    if r["deadline_misses"] == 0:  # a loaded machine's misses are not the code's (lockstep: the tests above)
        assert r["c_peak_deg"] <= 15.05 and abs(r["c_T"] - r["python_T"]) <= 3 * 0.004
    assert 0 < r["c_us_median"] <= r["c_us_p99"] <= r["c_us_max"] == res["worst_c_us"] and r["c_cycles"] > 400
    assert plot(res, tmp_path / "f.png").stat().st_size > 10_000
    text = "\n".join(section(res, "f.png").blocks)
    assert "HIL C" in text and "thesis-sim" in text and "f.png" in text
