"""The generated C controller: strict C99, no allocation, no globals, deterministic, exact
against the Python reference, and never NaN or Inf in a command, also under ASan/UBSan."""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from slosh_toolkit.codegen.bench_io import run_bench
from slosh_toolkit.codegen.ctrl_generator import RUNTIME, build_bench, generate_controller
from slosh_toolkit.codegen.ctrl_binding import CController
from slosh_toolkit.codegen.templating import check_no_placeholders
from statehelp import reference_ahead, upright_state
from slosh_toolkit.control.qcqp import QCQPConfig, QCQPData, data_function
from slosh_toolkit.liquid.pendulum import SloshParams
from slosh_toolkit.control.solvers import IpoptSolver, Status

PRM = SloshParams(22.65, 0.012)
CFG = QCQPConfig(alpha_lim=math.radians(10))


@pytest.fixture(scope="module")
def gen(tmp_path_factory, robot):
    return generate_controller(tmp_path_factory.mktemp("ctrl"), robot, CFG, PRM)


@pytest.fixture(scope="module")
def ctrl(gen):
    return CController(gen.libraries.shared, CFG.vector(), PRM.vector())


def _instances(robot, rng, n, tight=False):
    """Seeded random QCQPs near the thesis motion; with ``tight`` the joint rows are squeezed
    around a feasible point so that they bind (the interior-point path)."""
    f = data_function(robot)
    out = []
    while len(out) < n:
        q, qd, dp = upright_state(rng)
        xref, xdref = reference_ahead(robot, q, qd, rng)
        d = QCQPData.from_outputs(f(q, qd, dp, xref, xdref, PRM.vector(), CFG.vector()))
        if tight:
            if not d.ell[4] > 0:
                continue
            c = np.clip(np.r_[d.ell[2:4], 0, 0], d.lb, d.ub)
            af = next((c + t * (rng.uniform(d.lb, d.ub) - c) for t in np.linspace(1, 0, 11)
                       if d.spill_value(c + t * (rng.uniform(d.lb, d.ub) - c)) <= 0), None)
            if af is None:
                continue
            uf = d.u_of(af)
            d = replace(d, ulo=uf - d.u0 - rng.uniform(0, 0.5, 6), uhi=uf - d.u0 + rng.uniform(0, 0.5, 6))
        out.append((q, qd, dp, xref, xdref, d))
    return out


def test_no_allocation_no_globals_no_placeholders(gen):
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not available")
    undef = subprocess.run([nm, "-u", str(gen.libraries.shared)], capture_output=True, text=True).stdout.split()
    for bad in ("malloc", "calloc", "realloc", "free"):
        assert not [s for s in undef if s.split("@")[0] == bad], bad
    syms = subprocess.run([nm, "--defined-only", str(gen.libraries.static)], capture_output=True, text=True).stdout
    writable = [ln for ln in syms.splitlines() if len(ln.split()) == 3 and ln.split()[1] in "DdBbCc"]
    assert not writable, writable
    checked = set()
    for p in gen.folder.iterdir():
        if p.suffix in (".c", ".h", ".txt"):
            check_no_placeholders(p.read_text(), p.name)
            checked.add(p.name)
    # the generated headers that carry what the templates used to substitute, and the plain C
    assert {"slosh_ctrl.h", "slosh_ctrl_solver.h", "slosh_ctrl_config.h", "slosh_ctrl.c"} <= checked, checked
    for p in RUNTIME.glob("*.[ch]"):
        check_no_placeholders(p.read_text(), p.name)


def test_runtime_c_is_plain_c_and_templates_only_substitute():
    """Static C lives in codegen/runtime; every template has something to substitute."""
    from slosh_toolkit.codegen.templating import TEMPLATES

    assert (RUNTIME / "slosh_ctrl.c").exists() and (RUNTIME / "slosh_hil_target.c").exists()
    assert not (TEMPLATES / "slosh_ctrl.c.j2").exists() and not (TEMPLATES / "slosh_hil_target.c.j2").exists()
    for t in TEMPLATES.glob("*.j2"):
        assert "{{" in t.read_text(), t.name


def test_generation_is_deterministic(tmp_path, robot, gen):
    again = generate_controller(tmp_path, robot, CFG, PRM, compile_=False)
    for a, b in zip((*gen.sources, gen.header), (*again.sources, again.header)):
        assert a.read_bytes() == b.read_bytes(), a.name
    for h in sorted(gen.folder.glob("*.h")):
        assert h.read_bytes() == (tmp_path / h.name).read_bytes(), h.name


def test_c_data_equals_casadi(ctrl, robot, rng):
    for q, qd, dp, xref, xdref, d in _instances(robot, rng, 200):
        c = ctrl.data(q, qd, dp, xref, xdref)
        ref = d.flat()
        fin = np.isfinite(ref)
        assert np.array_equal(np.isfinite(c), fin)
        np.testing.assert_allclose(c[fin], ref[fin], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("tight", [False, True])
def test_c_solve_equals_the_exact_reference(ctrl, robot, rng, tight):
    ref = IpoptSolver()
    paths = set()
    checked = 0
    for *_, d in _instances(robot, rng, 150, tight=tight):
        sol = ctrl.solve(d)
        r = ref.solve(d)
        paths.add(sol.info["path"])
        if r.status == Status.SOLVED and r.info["polished"]:
            assert sol.status == Status.SOLVED
            np.testing.assert_allclose(sol.u, r.u, atol=1e-6)
            checked += 1
        assert np.all(np.isfinite(sol.u))
    assert checked >= 100
    assert (3 if tight else 0) in paths  # the tight instances exercise the joint rows (dual active set)


def test_interior_point_fallback_equals_the_exact_reference(tmp_path, robot, rng):
    """Built with -DSLOSH_CTRL_FORCE_INTERIOR, the dual active set gives up on every problem, so
    the interior point (its fallback) solves what it would have: the same optimum."""
    from slosh_toolkit.codegen.ctrl_generator import build

    gen_ip = build(generate_controller(tmp_path, robot, CFG, PRM, compile_=False),
                   extra_flags=("-DSLOSH_CTRL_FORCE_INTERIOR",))
    c_ip = CController(gen_ip.libraries.shared, CFG.vector(), PRM.vector())
    ref, paths, checked = IpoptSolver(), set(), 0
    for *_, d in _instances(robot, rng, 60, tight=True):
        sol, r = c_ip.solve(d), ref.solve(d)
        paths.add(sol.info["path"])
        if r.status == Status.SOLVED and r.info["polished"]:
            assert sol.status == Status.SOLVED
            np.testing.assert_allclose(sol.u, r.u, atol=1e-6)
            checked += 1
    assert checked >= 40 and 1 in paths and 3 not in paths, (checked, paths)


def test_statuses_and_safe_commands(ctrl, robot, rng):
    *_, d = _instances(robot, rng, 1)[0]
    bad = replace(d, ell=np.r_[d.ell[:4], -1.0])  # no pulse keeps the liquid within the limit
    s = ctrl.solve(bad)
    assert s.status == Status.SPILL_INFEASIBLE and np.all(np.isfinite(s.u))
    nan = replace(d, g=np.r_[np.nan, d.g[1:]])
    qd = np.array([0.1, -0.2, np.nan, 0.0, 0.3, 0.0])
    s = ctrl.solve(nan, qd=np.nan_to_num(qd))
    assert s.status == Status.BAD_DATA
    np.testing.assert_allclose(s.u, np.clip(-np.nan_to_num(qd) / CFG.Ts, -np.array(CFG.qdd_max), CFG.qdd_max))
    empty = replace(d, lb=d.ub + 1.0)
    assert ctrl.solve(empty).status in (Status.INFEASIBLE, Status.BAD_DATA)


def test_hostile_inputs_never_give_nan(ctrl, robot, rng):
    base = _instances(robot, rng, 20)
    specials = [np.nan, np.inf, -np.inf, 1e300, -1e300, 1e-300, 0.0]
    for k in range(600):
        q, qd, dp, xref, xdref, d = base[k % len(base)]
        v = d.flat()
        idx = rng.choice(63, size=rng.integers(1, 5), replace=False)
        v[idx] = rng.choice(specials, size=idx.size)
        sol = ctrl.solve(QCQPData.from_flat(v), qd=qd)
        assert np.all(np.isfinite(sol.u)) and np.all(np.isfinite(sol.a)), (idx, v[idx])
        assert 0 <= sol.status <= 4
        # the full step with hostile states, including singular configurations
        qq = q.copy()
        j = rng.integers(0, 6)
        qq[j] = rng.choice([np.nan, np.inf, 1e300, 0.0])
        if k % 3 == 0:
            qq = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # q5 = 0: the wrist singularity
        u, a, st = ctrl.step(qq, qd, dp, xref, xdref)
        assert np.all(np.isfinite(u)) and 0 <= st <= 4


def test_same_input_same_bits(ctrl, robot, rng):
    for q, qd, dp, xref, xdref, _ in _instances(robot, rng, 20, tight=True):
        u1, a1, s1 = ctrl.step(q, qd, dp, xref, xdref)
        u2, a2, s2 = ctrl.step(q, qd, dp, xref, xdref)
        assert s1 == s2 and u1.tobytes() == u2.tobytes() and a1.tobytes() == a2.tobytes()


def test_null_arguments(gen):
    lib = ctypes.CDLL(str(gen.libraries.shared))
    lib.slosh_ctrl_step.restype = ctypes.c_int
    assert lib.slosh_ctrl_step(None, None, None, None, None, None, None, None, None) == 5
    assert lib.slosh_ctrl_solve(None, None, None, ctypes.c_double(0.004), None, None, None) == 5


def test_init_rejects_bad_configuration(gen):
    with pytest.raises(Exception, match="status"):
        CController(gen.libraries.shared, np.r_[-1.0, CFG.vector()[1:]], PRM.vector())
    with pytest.raises(Exception, match="status"):
        CController(gen.libraries.shared, CFG.vector(), [22.65, 1.5, 9.81])


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
def test_c_loop_under_sanitizers(gen, robot, rng, tmp_path):
    try:
        exe = build_bench(gen, sanitize=True)
    except Exception as e:  # a compiler without the sanitizer runtimes
        pytest.skip(f"sanitizers unavailable: {e}")
    inst = _instances(robot, rng, 60) + _instances(robot, rng, 60, tight=True)
    qp = np.array([d.flat() for *_, d in inst])
    hostile = np.repeat(qp[:20], 10, axis=0)
    mask = rng.random(hostile.shape) < 0.05
    hostile[mask] = rng.choice([np.nan, np.inf, -np.inf, 1e300, -1e300], size=mask.sum())
    allqp = np.vstack([qp, hostile])
    qd = rng.normal(0, 0.3, (allqp.shape[0], 6))
    res, proc = run_bench(exe, allqp, qd, np.array(CFG.qdd_max), tmp_path, repeat=1)
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr, proc.stderr
    assert np.all(np.isfinite(res["u"]))
    assert np.all((res["status"] >= 0) & (res["status"] <= 4))


@pytest.mark.slow
@pytest.mark.parametrize("deg", [math.inf, 15.0, 10.0, 7.0])
def test_thesis_runs_c_matches_python_reference(deg):
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import SimConfig, simulate

    lim = math.radians(deg) if math.isfinite(deg) else math.inf
    rc = simulate(SimConfig(alpha_lim=lim, solver="c", t_max=8.0), controller_factory=c_controller_factory())
    # the same shaped controller (its mode oracle, as the command line runs it) on ipopt
    rp = simulate(SimConfig(alpha_lim=lim, solver="casadi", t_max=8.0), controller_factory=c_controller_factory(None))
    assert rc.attrs["mode"] == rp.attrs["mode"]
    assert rc.t.size == rp.t.size
    assert np.max(np.abs(rc.q - rp.q)) <= 1e-6
