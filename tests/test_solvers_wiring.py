"""The solver is passed explicitly; the Python reference checks the data as the C step does;
internal failures exit 1; the command line's product code lives in the library."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from clihelp import slosh

from slosh_toolkit.control import solvers
from slosh_toolkit.errors import InputError, RuntimeFailure
from slosh_toolkit.control.qcqp import QCQPConfig, QCQPData
from slosh_toolkit.control.solvers import PolygonSolver, Status, data_ok, solve_step

ROOT = Path(__file__).resolve().parents[1]


def _flat(ell) -> np.ndarray:
    """A small well-posed problem (63,) with the spill ellipse ``ell``."""
    M = np.zeros((6, 4))
    M[:4, :4] = np.eye(4)
    M[4, 0] = M[5, 1] = 0.5
    return np.concatenate([np.ones(4), -np.ones(4), np.full(4, -10.0), np.full(4, 10.0), M.T.ravel(), np.zeros(6),
                           np.full(6, -100.0), np.full(6, 100.0), np.asarray(ell, float)])


BAD_ELLS = [(0.0, 1.0, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0, 1.0), (-1.0, 1.0, 0.0, 0.0, 1.0),
            (1.0, -2.0, 0.0, 0.0, 1.0), (1.0, 1.0, 0.0, 0.0, -math.inf), (0.0, 1.0, 0.0, 0.0, -1.0)]


@pytest.mark.parametrize("ell", BAD_ELLS)
def test_python_rejects_what_the_c_step_rejects(ell):
    d = QCQPData.from_flat(_flat(ell))
    assert not data_ok(d)
    qd = np.array([0.1, -0.2, 0.0, 0.3, np.nan, 0.0])
    qdd_max = np.full(6, 5.0)
    sol = solve_step(d, PolygonSolver(), PolygonSolver(), qd, qdd_max, 0.004)
    assert sol.status == Status.BAD_DATA
    np.testing.assert_array_equal(sol.u, solvers.braking_command(qd, qdd_max, 0.004))


@pytest.mark.parametrize("ell", [(1.0, 2.0, 0.1, -0.1, 4.0), (0.0, 0.0, 0.0, 0.0, math.inf),
                                 (-1.0, 0.0, 0.0, 0.0, math.inf)])
def test_python_accepts_what_the_c_step_accepts(ell):
    d = QCQPData.from_flat(_flat(ell))
    assert data_ok(d)
    sol = solve_step(d, PolygonSolver(), PolygonSolver(), np.zeros(6), np.full(6, 5.0), 0.004)
    assert sol.status == Status.SOLVED


def test_c_step_agrees_on_the_data_checks(robot):
    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.robots.scenarios import get_container

    cc = c_solver(robot, QCQPConfig(), get_container("mug").params())
    for ell in BAD_ELLS:
        assert cc.solve_vector(_flat(ell))[2] == Status.BAD_DATA, ell
    for ell in [(1.0, 2.0, 0.1, -0.1, 4.0), (0.0, 0.0, 0.0, 0.0, math.inf)]:
        assert cc.solve_vector(_flat(ell))[2] == Status.SOLVED, ell


def test_constants_are_those_the_c_solver_is_built_with():
    from slosh_toolkit.codegen.ctrl_generator import SolverOptions

    o = SolverOptions()
    assert (o.tol, o.feas_tol, o.m_limit, o.calm_eps, o.polish_iterations) == (
        solvers.TOL, solvers.FEAS_TOL, solvers.M_LIMIT, solvers.CALM_EPS, solvers.POLISH_ITERATIONS)


def test_the_controller_takes_its_solver_from_the_caller(robot, scenario):
    from slosh_toolkit.control.controller import ControllerConfig, make_controller

    sc, params, x_target = scenario
    seen = []

    def factory(robot_, qcqp_cfg, params_):
        seen.append((robot_, qcqp_cfg.Ts, params_))
        return PolygonSolver(8)

    cfg = ControllerConfig(qcqp=QCQPConfig(alpha_lim=math.radians(10)), solver="c", controller="shaped")
    ctrl = make_controller(robot, params, cfg, x_target, solver_factory=factory)
    assert seen == [(robot, cfg.qcqp.Ts, params)] and ctrl.primary.sides == 8
    out = ctrl.step(sc.q0_array(), np.zeros(6), np.zeros(4))
    assert np.all(np.isfinite(out.u))


def test_the_c_solver_without_its_factory_is_an_internal_error(robot, scenario):
    from slosh_toolkit.control.controller import ControllerConfig, ReactiveController

    _, params, x_target = scenario
    with pytest.raises(RuntimeFailure, match="solver_factory") as e:
        ReactiveController(robot, params, ControllerConfig(solver="c"), x_target)
    assert not isinstance(e.value, InputError)


def test_a_missing_c_library_exits_1_with_the_reason(capsys, tmp_path, monkeypatch):
    import slosh_toolkit.codegen.ctrl_generator as cg

    import slosh_toolkit.codegen.loop_binding as lb

    monkeypatch.setattr(cg, "cached_controller", lambda robot=None: tmp_path / "libslosh_ctrl.so")
    r = slosh(capsys, "simulate", "--scenario", "thesis-exp", "--alpha-lim", "10", "--solver", "c", "--engine",
              "python", "--t-max", "0.1", "--out", tmp_path / "o.h5")
    assert r.code == 1, r.err
    assert "internal error: RuntimeFailure" in r.err and "libslosh_ctrl.so" in r.err and "Traceback" not in r.err
    assert not (tmp_path / "o.h5").exists()
    # the C engine's library (--engine auto runs it with --solver c)
    import slosh_toolkit.codegen.c_engine as ce

    monkeypatch.setattr(ce, "_LOOPS", {})
    monkeypatch.setattr(lb, "cached_loop", lambda robot=None: tmp_path / "libslosh_loop.so")
    r = slosh(capsys, "simulate", "--scenario", "thesis-exp", "--alpha-lim", "10", "--solver", "c",
              "--t-max", "0.1", "--out", tmp_path / "o.h5")
    assert r.code == 1 and "internal error: RuntimeFailure" in r.err and "libslosh_loop.so" in r.err, r.err
    assert not (tmp_path / "o.h5").exists()


def test_a_casadi_runtime_failure_exits_1(capsys, tmp_path, monkeypatch):
    import slosh_toolkit.control.simulator as sim

    def broken(*args, **kwargs):
        raise RuntimeError("Error in Function::call for 'qcqp_data' [SXFunction]")

    monkeypatch.setattr(sim, "simulate", broken)
    r = slosh(capsys, "simulate", "--scenario", "thesis-exp", "--alpha-lim", "10", "--out", tmp_path / "o.h5")
    assert r.code == 1 and "internal error: RuntimeError" in r.err and "qcqp_data" in r.err, r.err


def test_the_demo_ships_with_the_package(tmp_path):
    """``slosh demo`` imports its steps from the installed package (slosh_toolkit.experiments), in
    any folder: nothing is looked up in a checkout (tests/test_packaging.py runs it from a wheel)."""
    code = ("from slosh_toolkit.experiments.demo_steps import run_demo; import slosh_toolkit.experiments as e; "
            "print(run_demo.__module__, e.__name__)")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["slosh_toolkit.experiments.demo_steps", "slosh_toolkit.experiments"]


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_the_command_line_imports_only_the_library():
    for path in sorted((ROOT / "toolkit" / "commands").glob("*.py")):
        bad = {n for n in _imports(path) if n.startswith("slosh_toolkit.experiments")}
        assert not bad or path.name == "demo.py", f"{path.name} imports {bad}"
    scripts = ("solver_benchmark.py", "step_benchmark.py", "constraint_compare.py", "peers/qocogen_alone.py")
    for path in [ROOT / "experiments" / name for name in scripts]:
        bad = {n for n in _imports(path) if n.startswith(("slosh_toolkit.cli", "slosh_toolkit.commands"))}
        assert not bad, f"{path.relative_to(ROOT)} imports the command line: {bad}"


def test_nothing_registers_solvers_on_the_commands_behalf():
    for path in sorted((ROOT / "toolkit" / "commands").glob("*.py")):
        assert "slosh_toolkit.codegen.ctrl_binding" not in _imports(path), path.name


# A step recorded on the UR5 at 7 deg with camera feedback: the spill ellipse
# (r2 > 0) lies beyond the task box in X, so the QCQP is infeasible, while the joint rows alone
# are not. It used to go to joint braking (BAD_DATA), which made the loop hunt at 26-34 deg.
UR5_SPILL_OUTSIDE_BOX = [
    1.6000063999999998e-05, 1.6000063999999998e-05, 1.6000063999999998e-05, 1.6000063999999998e-05,
    -4.323124697498609e-06, -1.6172096556323406e-05, -1.4564705397554792e-06, -3.80960191464044e-05,
    -1.28, -1.28, -1.28, -3.0, 1.28, 1.28, 1.28, 3.0,
    2.023844609675038, 1.829621073516124, -1.5427554461401563, -0.2868656273756103, 9.903218446446729e-12,
    2.023844609675038, 1.2579451340154453, -1.7397110870551986, 1.466942413986638, 0.2727686730687825,
    6.15545105630674e-12, 1.2579451340154457, 1.1220375838028832e-16, -0.46158986401361723, -2.2052697729030104,
    2.6668596369166275, 2.5365638560816385e-18, 9.157913721064409e-17, 9.602196758629458e-13,
    2.282670168413935e-13, -1.4917399514655665e-13, -2.5561962463225446e-13, -4.893294135620983e-12,
    -0.9999999999990399, 0.5252161242068477, 0.4394310561449854, -0.5472104428671986, 0.10777938671730064,
    2.6930299282134317e-12, 0.5252161242068477, -5.525216124206848, -5.4394310561449855, -4.452789557132801,
    -5.107779386717301, -5.000000000002693, -5.525216124206848, 4.474783875793152, 4.5605689438550145,
    5.547210442867199, 4.892220613282699, 4.999999999997307, 4.474783875793152, 9.020876170550997e-05,
    9.020876170550997e-05, 2.451379716939024, 0.9674989316547953, 0.00010657875964449448]


def test_a_spill_ellipse_outside_the_task_box_gives_the_calmest_command_not_braking():
    d = QCQPData.from_flat(np.array(UR5_SPILL_OUTSIDE_BOX))
    assert data_ok(d) and d.ell[4] > 0
    fb = PolygonSolver()
    qd = np.array([-0.5734, 0.4064, -0.2680, -0.1384, 0.0, 0.1731])
    sol = solve_step(d, fb, fb, qd, np.full(6, 5.0), 0.004)
    assert sol.status == Status.SPILL_INFEASIBLE
    assert np.all(np.isfinite(sol.u)) and np.all(np.isfinite(sol.a))
    assert np.all(d.lb - 1e-9 <= sol.a) and np.all(sol.a <= d.ub + 1e-9)
    assert np.all(d.ulo - 1e-6 <= d.M @ sol.a) and np.all(d.M @ sol.a <= d.uhi + 1e-6)
    # the joint-only calmest command (no task box) is solved too, within the joint rows
    joint = fb.calmest(d, joint_only=True)
    assert np.all(np.isfinite(joint.a))
    assert np.all(d.ulo - 1e-6 <= d.M @ joint.a) and np.all(d.M @ joint.a <= d.uhi + 1e-6)
