"""The C reference generator (codegen/runtime/slosh_ref.c) against slosh_toolkit.control.shaping.ShapedReference,
and the C-loop benchmark of the whole step (codegen/runtime/slosh_step_bench.c, codegen/step_bench.py).

The C code evaluates every formula of toolkit/control/shaping.py in the same order, on slosh_otg (the
bit-for-bit twin of slosh_toolkit.control.otg.OTG), with CPython's own hypot and Python's round-half-even; on
the closed-loop runs below its references equal the Python ones bit for bit at every step. The
contract asserted is TOL = 1e-9 (and most steps bit-identical), except on steps where
slosh_toolkit.control.otg.OTG takes ruckig's jerk-limited fallback (test_c_otg.py), where slosh_otg instead
solves the second-order problem with round-off tolerances: there we check that ruckig's
second-order solver did fail on the Python generator's input, and that the two references,
both from the same state with accelerations within +-a_max, differ by at most what one period
allows (a_max Ts^2 in position, 2 a_max Ts in velocity, per axis: the non-limiting axes may take
another profile of the same duration). None of the closed-loop runs here reaches such a state;
the random sequences fed their own reference (no noise) do, rarely.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest

from slosh_toolkit.codegen.build import compile_libraries
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.control.otg import OTG
from slosh_toolkit.control.shaping import ShapedReference, ShapingConfig, zv_shaper

from otghelp import ruckig_second_order_fails

RUNTIME = Path(__file__).resolve().parents[1] / "codegen" / "runtime"
REACTIVE, SHAPED = 0, 1
OK, BAD_INPUT, OTG_FAILED = 0, 1, 2
MODE = {None: -1, "reactive": 0, "shaped": 1}

TOL = 1e-9  # xref [m, rad] and xdref [m/s, rad/s], absolute
TOL_U = 1e-6  # bench command vs the recorded run's [rad/s^2]

VMAX = np.array([0.82, 0.82, 0.82, 1.5])
AMAX = np.array([1.28, 1.28, 1.28, 3.0])

_D4 = ctypes.c_double * 4
_DP = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    folder = tmp_path_factory.mktemp("slosh_ref")
    libs = compile_libraries([RUNTIME / "slosh_ref.c", RUNTIME / "slosh_otg.c"], folder, "slosh_ref")
    dll = ctypes.CDLL(str(libs.shared))
    dll.slosh_ref_size.restype = ctypes.c_ulong
    dll.slosh_ref_size.argtypes = []
    dll.slosh_ref_init.restype = ctypes.c_int
    dll.slosh_ref_init.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, _DP, _DP, ctypes.c_double,
                                   ctypes.c_double, ctypes.c_double, ctypes.c_double, _DP, _DP, ctypes.c_int]
    dll.slosh_ref_update.restype = ctypes.c_int
    dll.slosh_ref_update.argtypes = [ctypes.c_void_p, _DP, _DP, _DP, _DP]
    dll.slosh_ref_reset.restype = None
    dll.slosh_ref_reset.argtypes = [ctypes.c_void_p]
    for name in ("slosh_ref_mode", "slosh_ref_tail"):
        getattr(dll, name).restype = ctypes.c_int
        getattr(dll, name).argtypes = [ctypes.c_void_p]
    dll.slosh_ref_predicted_peak.restype = ctypes.c_double
    dll.slosh_ref_predicted_peak.argtypes = [ctypes.c_void_p]
    dll.slosh_ref_shaper.restype = ctypes.c_int
    dll.slosh_ref_shaper.argtypes = [ctypes.c_void_p, _DP, _DP]
    dll.slosh_ref_set_moving_start.restype = None
    dll.slosh_ref_set_moving_start.argtypes = [ctypes.c_void_p, ctypes.c_int]
    dll.slosh_ref_hypot.restype = ctypes.c_double
    dll.slosh_ref_hypot.argtypes = [ctypes.c_double, ctypes.c_double]
    return dll


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_DP)


class CRef:
    """slosh_ref through ctypes, in a buffer of slosh_ref_size() bytes (8-byte aligned)."""

    def __init__(self, lib, controller, Ts, xd_max, xdd_max, alpha_lim, wn, xi, g, target,
                 shaping=ShapingConfig().vector(), phase=True, moving_start: str = "reactive") -> None:
        self.lib = lib
        size = int(lib.slosh_ref_size())
        self.mem = (ctypes.c_double * (size // 8 + 1))()
        self._x, self._v = np.zeros(4), np.zeros(4)
        self._xr, self._vr = np.zeros(4), np.zeros(4)
        args = [np.ascontiguousarray(a, dtype=float) for a in (xd_max, xdd_max, target)]
        sh = None if shaping is None else _ptr(np.ascontiguousarray(shaping, dtype=float))
        self._keep = (args, shaping)
        self.rc = lib.slosh_ref_init(self.mem, int(controller), float(Ts), _ptr(args[0]), _ptr(args[1]),
                                     float(alpha_lim), float(wn), float(xi), float(g), _ptr(args[2]), sh, int(phase))
        lib.slosh_ref_set_moving_start(self.mem, int(moving_start == "tail"))

    def update(self, x4, v4):
        self._x[:] = x4
        self._v[:] = v4
        rc = self.lib.slosh_ref_update(self.mem, _ptr(self._x), _ptr(self._v), _ptr(self._xr), _ptr(self._vr))
        return rc, self._xr.copy(), self._vr.copy()

    def reset(self) -> None:
        self.lib.slosh_ref_reset(self.mem)

    @property
    def mode(self) -> int:
        return self.lib.slosh_ref_mode(self.mem)

    @property
    def tail(self) -> int:
        return self.lib.slosh_ref_tail(self.mem)

    @property
    def predicted_peak(self) -> float:
        return self.lib.slosh_ref_predicted_peak(self.mem)

    def shaper(self):
        a1, a2 = ctypes.c_double(), ctypes.c_double()
        D = self.lib.slosh_ref_shaper(self.mem, ctypes.byref(a1), ctypes.byref(a2))
        return D, a1.value, a2.value


def _record_otg_calls(monkeypatch, replan: bool) -> list:
    """Record every slosh_toolkit.control.otg.OTG.update call as (otg, x, v, target), to check the fallback's
    cause; with ``replan``, make every call plan afresh (a new ruckig instance) instead of
    letting ruckig continue its previous plan when the input equals its prediction."""
    from ruckig import Ruckig

    calls = []
    orig = OTG.update

    def update(self, x, v, target):
        calls.append((self, np.array(x, float), np.array(v, float), np.array(target, float)))
        if replan:
            self._otg = Ruckig(4, self.Ts)
        return orig(self, x, v, target)

    monkeypatch.setattr(OTG, "update", update)
    return calls


@pytest.fixture
def otg_calls(monkeypatch):
    """slosh_toolkit.control.otg.OTG unchanged, its calls recorded."""
    return _record_otg_calls(monkeypatch, replan=False)


@pytest.fixture
def otg_calls_replan(monkeypatch):
    """slosh_toolkit.control.otg.OTG replanning every cycle (as slosh_otg), its calls recorded."""
    return _record_otg_calls(monkeypatch, replan=True)


def _check_step(xc, vc, xr, vr, calls, where) -> int:
    """Assert the C reference (xc, vc) equals the Python one (xr, vr) within TOL, or else that
    the Python generator took its jerk-limited fallback and the two are one period's motion
    apart at most; returns 1 for a fallback step, else 0."""
    if max(np.max(np.abs(xc - xr)), np.max(np.abs(vc - vr))) <= TOL:
        return 0
    assert len(calls) == 1, where
    o, x, v, t = calls[0]
    assert ruckig_second_order_fails(x, v, t, o.Ts, o.v_max, o.a_max), (where, xc - xr, vc - vr)
    assert np.all(np.abs(xc - xr) <= o.a_max * o.Ts**2 + TOL), (where, xc - xr)
    assert np.all(np.abs(vc - vr) <= 2 * o.a_max * o.Ts + TOL), (where, vc - vr)
    return 1


# ------------------------------------------------------------------ closed-loop runs

RUNS = (("thesis-sim", 10.0, "shaped"), ("thesis-sim", 5.0, "shaped"), ("thesis-exp", 7.0, "shaped"),
        ("thesis-sim", 15.0, "shaped"),  # the shaped controller in reactive mode
        ("thesis-sim", 15.0, "reactive"))  # the reactive controller (bench only)
EXPECTED_MODE = {("thesis-sim", 10.0, "shaped"): "shaped", ("thesis-sim", 5.0, "shaped"): "shaped",
                 ("thesis-exp", 7.0, "shaped"): "shaped", ("thesis-sim", 15.0, "shaped"): "reactive",
                 ("thesis-sim", 15.0, "reactive"): "reactive"}


@pytest.fixture(scope="module")
def runs():
    """Closed loops with the generated C step (the Python reference), and their task states
    (x4 with oz0 unwrapped, v4) as slosh_toolkit.control.controller.ReactiveController.step computes them."""
    import functools

    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.control.controller import make_controller
    from slosh_toolkit.control.events import task_state
    from slosh_toolkit.control.simulator import SimConfig, simulate
    from slosh_toolkit.robots.irb140 import IRB140

    robot = IRB140()
    out = {}
    for sc, deg, ctl in RUNS:
        # the shaping rule alone (no mode oracle, which takes the reactive reference at 10 deg): the twin's
        # shaped mode is what these runs exercise
        res = simulate(SimConfig(scenario=sc, alpha_lim=math.radians(deg), solver="c", controller=ctl),
                       controller_factory=functools.partial(make_controller, solver_factory=c_solver))
        xt = res.x_target
        X4, V4 = np.empty((len(res.t), 4)), np.empty((len(res.t), 4))
        for k, (q, qd) in enumerate(zip(res.q, res.qd)):  # the controllers' own task state
            X4[k], V4[k] = task_state(robot, q, qd, float(xt[3]))
        out[(sc, deg, ctl)] = (res, X4, V4)
    return out


def _python_ref(res) -> ShapedReference:
    cc = res.config.controller_config()
    qc, p = cc.qcqp, res.params
    return ShapedReference(cc.qcqp_period, qc.xd_max, qc.xdd_max, qc.alpha_lim, p.wn, p.xi, p.g, res.x_target,
                           cc.shaping, phase=cc.phase_sync)


def _c_ref(lib, res, controller=SHAPED) -> CRef:
    cc = res.config.controller_config()
    qc, p = cc.qcqp, res.params
    c = CRef(lib, controller, cc.qcqp_period, qc.xd_max, qc.xdd_max, qc.alpha_lim, p.wn, p.xi, p.g, res.x_target,
             cc.shaping.vector(), cc.phase_sync)
    assert c.rc == OK
    return c


def _compare_sequence(py_update, c: CRef, X4, V4, calls, where):
    """Feed the same states to both; returns (n_exact, n_fallback, Python refs, C refs, modes)."""
    n_exact = n_fallback = 0
    refs_py, refs_c, modes = [], [], []
    for k, (x4, v4) in enumerate(zip(X4, V4)):
        calls.clear()
        xr, vr, mode_py = py_update(x4, v4)
        rc, xc, vc = c.update(x4, v4)
        assert rc == OK, (where, k)
        assert np.all(np.isfinite(xc)) and np.all(np.isfinite(vc)), (where, k)
        n_fallback += _check_step(xc, vc, xr, vr, calls, (where, k))
        n_exact += bool(np.array_equal(xc, xr) and np.array_equal(vc, vr))
        refs_py.append((xr, vr))
        refs_c.append((xc, vc))
        modes.append((mode_py, (c.mode, c.tail)))
    return n_exact, n_fallback, refs_py, refs_c, modes


@pytest.mark.parametrize("key", RUNS[:4], ids=lambda k: f"{k[0]}-{k[1]:g}deg")
def test_closed_loop_matches_python(lib, runs, otg_calls, key):
    res, X4, V4 = runs[key]
    py, c = _python_ref(res), _c_ref(lib, res)
    assert (c.mode, c.tail) == (-1, 0)
    D, A1, A2 = zv_shaper(res.params.wn, res.params.xi, res.config.qcqp_period)
    assert c.shaper() == (D, A1, A2)

    def py_update(x4, v4):
        xr, vr = py.update(x4, v4)
        return xr, vr, (MODE[py.mode], int(py.tail))

    n_exact, n_fb, refs_py, refs_c, modes = _compare_sequence(py_update, c, X4, V4, otg_calls, key)
    n = len(X4)
    assert n_fb <= 3 and n_exact >= 0.95 * (n - n_fb), (n, n_exact, n_fb)
    # the Python reference on these states is the run's own (the states are reconstructed right)
    assert np.array_equal(np.array([r[0] for r in refs_py]), res.xref)
    # the same mode from the first step, the tail from the same step
    assert [m[0] for m in modes] == [m[1] for m in modes]
    assert c.mode == MODE[EXPECTED_MODE[key]] == MODE[res.attrs["mode"]]
    assert c.predicted_peak == py.predicted_peak
    tails = np.array([m[1][1] for m in modes])
    if c.mode == SHAPED:
        k_tail = int(np.argmax(tails))
        assert tails[k_tail] == 1 and np.all(tails[k_tail:] == 1) and k_tail > D, k_tail
    else:
        assert not tails.any()
    # the reference ends at the target at rest
    xc, vc = refs_c[-1]
    assert np.max(np.abs(xc - res.x_target)) < 1e-5 and np.max(np.abs(vc)) < 1e-4, (xc - res.x_target, vc)


@pytest.mark.parametrize("key", RUNS[:4], ids=lambda k: f"{k[0]}-{k[1]:g}deg")
def test_reactive_controller_matches_otg(lib, runs, otg_calls, key):
    """controller = SLOSH_REF_REACTIVE on the same states: the reactive controller's reference
    (one slosh_toolkit.control.otg.OTG from the actual state, as ReactiveController.reference), never shaped."""
    res, X4, V4 = runs[key]
    cc = res.config.controller_config()
    qc = cc.qcqp
    otg = OTG(cc.qcqp_period, qc.xd_max, qc.xdd_max, phase=cc.phase_sync)
    c = _c_ref(lib, res, REACTIVE)
    assert c.shaper() == (0, 1.0, 0.0)

    def py_update(x4, v4):
        r = otg.update(x4, v4, res.x_target)
        return r.position, r.velocity, (0, 0)

    n_exact, n_fb, _, _, modes = _compare_sequence(py_update, c, X4, V4, otg_calls, key)
    assert n_fb <= 3 and n_exact >= 0.95 * (len(X4) - n_fb)
    assert all(m[1] == (0, 0) for m in modes)


def test_reset_gives_the_same_bits(lib, runs):
    res, X4, V4 = runs[("thesis-sim", 5.0, "shaped")]
    c = _c_ref(lib, res)

    def play():
        rows = []
        for x4, v4 in zip(X4, V4):
            rc, xr, vr = c.update(x4, v4)
            rows.append(np.concatenate([xr, vr, [rc, c.mode, c.tail]]))
        return np.array(rows)

    first = play()
    assert c.mode == SHAPED and c.tail == 1
    c.reset()
    assert (c.mode, c.tail) == (-1, 0) and math.isnan(c.predicted_peak)
    again = play()
    assert np.array_equal(first, again)
    fresh = _c_ref(lib, res)
    assert np.array_equal(np.array([fresh.update(x, v)[1] for x, v in zip(X4, V4)]), first[:, :4])
    # reset mid-motion: the next update decides again (here: not at rest, so reactive)
    c.reset()
    for x4, v4 in zip(X4[:150], V4[:150]):
        c.update(x4, v4)
    c.reset()
    c.update(X4[150], V4[150])
    assert np.max(np.abs(V4[150])) > 1e-6 and c.mode == REACTIVE


# ------------------------------------------------------------------ invariants on random inputs

def _random_config(rng):
    Ts = float(rng.choice([0.004, 0.008, 0.012]))
    vm = VMAX * rng.uniform(0.5, 1.5, 4)
    am = AMAX * rng.uniform(0.5, 1.5, 4)
    alpha = math.radians(rng.uniform(2.0, 25.0)) if rng.random() < 0.9 else math.inf
    wn, xi, g = rng.uniform(12.0, 40.0), rng.uniform(0.0, 0.1), 9.81
    cfg = ShapingConfig(rho=float(rng.uniform(1.0, 1.5)), k_s=float(rng.uniform(1.0, 1.5)),
                        k_tail=float(rng.uniform(1.0, 3.0)))
    return Ts, vm, am, alpha, wn, xi, g, cfg


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
def test_random_sequences_match_python(lib, otg_calls_replan):
    """Random configurations, starts and targets; a crude 'plant' that follows the reference
    with seeded noise (so the tail and the reactive mode see states off the plan), or exactly.

    The Python generators replan every cycle here: the nominal generator is fed its own output,
    and in a cruise (no axis accelerating) ruckig would continue its previous plan instead, which
    differs from a fresh plan by round-off (~1e-17) that the open-loop nominal motion accumulates
    (to ~1e-9 over a few hundred cycles on some of these cases). slosh_otg always replans
    (slosh_otg.h). The closed-loop runs above compare with the unchanged Python class."""
    otg_calls = otg_calls_replan
    rng = np.random.default_rng(6061)
    seen = {"shaped": 0, "reactive": 0, "tail": 0, "inf": 0, "moving_start": 0, "moving_tail": 0}
    n_fb = n_steps = n_exact = 0
    for case in range(40):
        Ts, vm, am, alpha, wn, xi, g, cfg = _random_config(rng)
        x0 = rng.uniform(-0.5, 0.5, 4)
        target = x0 + rng.uniform(-1, 1, 4) * rng.choice([0.05, 0.3, 1.0], 4)
        if case % 5 == 0:
            target[rng.integers(4)] = x0[rng.integers(4)]  # an axis that may not move
        v0 = np.zeros(4) if case % 4 else rng.uniform(-0.2, 0.2, 4)
        moving = "tail" if case % 8 == 0 else "reactive"  # every other moving start: a new target while moving
        py = ShapedReference(Ts, vm, am, alpha, wn, xi, g, target, cfg, moving_start=moving)
        c = CRef(lib, SHAPED, Ts, vm, am, alpha, wn, xi, g, target, cfg.vector(), moving_start=moving)
        assert c.rc == OK, case
        noise = float(rng.choice([0.0, 1e-6, 1e-4]))
        x, v = x0.copy(), v0.copy()
        for k in range(1500):
            otg_calls.clear()
            xr, vr = py.update(x, v)
            rc, xc, vc = c.update(x, v)
            assert rc == OK and np.all(np.isfinite(xc)) and np.all(np.isfinite(vc)), (case, k)
            n_fb += _check_step(xc, vc, xr, vr, otg_calls, (case, k))
            n_exact += bool(np.array_equal(xc, xr) and np.array_equal(vc, vr))
            assert (c.mode, c.tail) == (MODE[py.mode], int(py.tail)), (case, k)
            n_steps += 1
            x = xc + noise * rng.standard_normal(4)
            v = vc + noise * rng.standard_normal(4)
            if c.mode == REACTIVE or c.tail:
                if np.max(np.abs(xc - target)) < 1e-9 and np.max(np.abs(vc)) < 1e-9 and noise == 0.0:
                    break
        seen[py.mode] += 1
        seen["tail"] += int(py.tail)
        seen["inf"] += not math.isfinite(alpha)
        seen["moving_start"] += bool(np.any(v0 != 0))
        seen["moving_tail"] += bool(np.any(v0 != 0)) and moving == "tail"
        assert c.predicted_peak == py.predicted_peak, case
        if noise == 0.0 and (c.mode == REACTIVE or c.tail):  # the reference has arrived at rest
            assert np.max(np.abs(xc - target)) < 1e-8 and np.max(np.abs(vc)) < 1e-8, case
    assert min(seen.values()) >= 3, seen
    assert n_fb <= n_steps // 500 and n_exact >= 0.99 * (n_steps - n_fb), (n_fb, n_exact, n_steps)


def test_shaper_and_rounding_match_python(lib):
    rng = np.random.default_rng(7071)
    for _ in range(2000):
        wn, xi, Ts = rng.uniform(3.0, 200.0), rng.uniform(0.0, 0.99), float(rng.choice([0.001, 0.004, 0.012]))
        D, A1, A2 = zv_shaper(wn, xi, Ts)
        c = CRef(lib, SHAPED, Ts, VMAX, AMAX, 0.1, wn, xi, 9.81, np.zeros(4), ShapingConfig(max_delay=4096).vector())
        if D > 255:
            assert c.rc == BAD_INPUT
            continue
        assert c.rc == OK and c.shaper() == (D, A1, A2)
    # exact .5 ties: pi / (wn Ts) == k + 1/2 (xi = 0, Ts = 1): Python's round goes to the even integer
    ties = 0
    for k in range(1, 255):
        wn0 = math.pi / (k + 0.5)
        for wn in (wn0, math.nextafter(wn0, 0), math.nextafter(wn0, 1), math.nextafter(math.nextafter(wn0, 0), 0)):
            if math.pi / (wn * 1.0 * 1.0) != k + 0.5:
                continue
            D = zv_shaper(wn, 0.0, 1.0)[0]
            assert D == (k if k % 2 == 0 else k + 1)
            c = CRef(lib, SHAPED, 1.0, VMAX, AMAX, 0.1, wn, 0.0, 9.81, np.zeros(4))
            if D <= 255:
                assert c.rc == OK and c.shaper()[0] == D, k
                ties += 1
    assert ties >= 50, ties


def test_hypot_is_pythons(lib):
    rng = np.random.default_rng(8081)
    a = rng.uniform(-1, 1, 40000) * 10.0 ** rng.uniform(-8, 3, 40000)
    b = rng.uniform(-1, 1, 40000) * 10.0 ** rng.uniform(-8, 3, 40000)
    b[::7] = 0.0
    a[::11] = b[::11]
    extra = [(0.0, 0.0), (3.0, 4.0), (5e-324, 1e-320), (1e-310, 3e-310), (1e300, 1e300), (1.7e308, 1.7e308),
             (math.inf, 1.0), (1.0, -math.inf), (-0.0, 2.0)]
    for x, y in [*zip(a.tolist(), b.tolist()), *extra]:
        assert lib.slosh_ref_hypot(x, y) == math.hypot(x, y), (x, y)
    assert math.isnan(lib.slosh_ref_hypot(math.nan, 1.0)) and lib.slosh_ref_hypot(math.nan, math.inf) == math.inf


def test_bad_input(lib):
    target = np.array([0.5, 0.1, 0.6, 0.2])
    x0 = np.array([0.2, -0.3, 0.5, 0.0])
    base = dict(controller=SHAPED, Ts=0.004, xd_max=VMAX, xdd_max=AMAX, alpha_lim=math.radians(7.0), wn=22.65,
                xi=0.012, g=9.81, target=target, shaping=ShapingConfig().vector(), phase=True)
    c = CRef(lib, **base)
    assert c.rc == OK
    # a non-finite state: the target at rest, nothing decided or advanced
    for bad in (math.nan, math.inf, -math.inf):
        for which in ("x", "v"):
            x, v = x0.copy(), np.zeros(4)
            (x if which == "x" else v)[1] = bad
            rc, xr, vr = c.update(x, v)
            assert rc == BAD_INPUT and np.array_equal(xr, target) and np.all(vr == 0.0)
            assert (c.mode, c.tail) == (-1, 0)
    rc, xr, vr = c.update(x0, np.zeros(4))
    assert rc == OK and c.mode == SHAPED
    rc2, _, _ = c.update(x0 * math.nan, np.zeros(4))
    assert rc2 == BAD_INPUT and c.mode == SHAPED
    py = ShapedReference(0.004, VMAX, AMAX, base["alpha_lim"], 22.65, 0.012, 9.81, target)
    assert np.array_equal(py.update(x0, np.zeros(4))[0], xr)

    # invalid configurations, each refused at init; an update of a refused struct is refused too
    def python_raises(**kw) -> bool:
        p = {**base, **kw}
        try:
            cfg = ShapingConfig(*p["shaping"][:3], int(p["shaping"][3]))
            ShapedReference(p["Ts"], p["xd_max"], p["xdd_max"], p["alpha_lim"], p["wn"], p["xi"], p["g"],
                            p["target"], cfg).update(x0, np.zeros(4))
        except (ParameterError, ValueError):
            return True
        return False

    cases = [dict(xi=-0.01), dict(xi=1.0), dict(xi=math.nan), dict(wn=0.5),  # D = 1571 > 255
             dict(shaping=ShapingConfig(max_delay=20).vector()),  # D = 35 > 20
             dict(wn=0.0), dict(wn=math.inf), dict(Ts=0.0), dict(Ts=math.nan),
             dict(xd_max=VMAX * [1, 1, 0, 1]), dict(xdd_max=AMAX * [0, 1, 1, 1]), dict(xdd_max=AMAX * [1, 1, 1, -1]),
             dict(shaping=np.array([0.9, 1.15, 2.0, 255.0])), dict(shaping=np.array([1.2, 1.15, 0.5, 255.0])),
             dict(alpha_lim=0.0), dict(alpha_lim=-0.1)]
    for kw in cases:
        assert python_raises(**kw), kw
    cases += [dict(controller=2), dict(controller=-1), dict(target=target * [1, math.nan, 1, 1]),
              dict(shaping=np.array([1.2, 1.15, 2.0, 2.5])), dict(shaping=np.array([1.2, 1.15, 2.0, 0.0])),
              dict(shaping=np.array([1.2, math.inf, 2.0, 255.0])), dict(shaping=None), dict(g=0.0),
              dict(alpha_lim=math.nan), dict(wn=0.05, shaping=ShapingConfig(max_delay=4096).vector())]
    for kw in cases:
        bad = CRef(lib, **{**base, **kw})
        assert bad.rc == BAD_INPUT, kw
        rc, xr, vr = bad.update(x0, np.zeros(4))
        assert rc == BAD_INPUT and np.all(np.isfinite(xr)) and np.all(vr == 0.0), kw
        if np.all(np.isfinite(bad_target := np.asarray(kw.get("target", target)))):
            assert np.array_equal(xr, bad_target), kw
    # the reactive controller needs no shaper: a low wn, any xi, no shaping are accepted
    for kw in (dict(wn=0.5), dict(xi=1.5), dict(shaping=None)):
        r = CRef(lib, **{**base, "controller": REACTIVE, **kw})
        assert r.rc == OK, kw
        rc, xr, vr = r.update(x0, np.zeros(4))
        assert rc == OK and r.mode == REACTIVE
        ref = OTG(0.004, VMAX, AMAX).update(x0, np.zeros(4), target)
        assert np.array_equal(xr, ref.position) and np.array_equal(vr, ref.velocity)
    # a shaped controller not at rest, or with alpha_lim = inf, is reactive
    for kw, v in ((dict(), np.array([0.0, 2e-6, 0.0, 0.0])), (dict(alpha_lim=math.inf), np.zeros(4))):
        r = CRef(lib, **{**base, **kw})
        rc, xr, _ = r.update(x0, v)
        assert rc == OK and r.mode == REACTIVE, kw
        assert np.array_equal(xr, OTG(0.004, VMAX, AMAX).update(x0, v, target).position)


# ------------------------------------------------------------------ the step benchmark

@pytest.fixture(scope="module")
def step_bench(tmp_path_factory):
    from slosh_toolkit.codegen.step_bench import build_step_bench

    folder = tmp_path_factory.mktemp("step_bench")
    return build_step_bench(folder), folder


@pytest.mark.parametrize("key", RUNS, ids=lambda k: f"{k[0]}-{k[1]:g}deg-{k[2]}")
def test_step_bench_reproduces_the_run(runs, step_bench, key):
    """The bench's C step (C task state, C reference, C QCQP step) on the run's joint states gives
    the run's commands (Python reference + the same C QCQP step) to within round-off."""
    from slosh_toolkit.codegen.step_bench import run_step_bench, write_step_input

    exe, folder = step_bench
    res, _, _ = runs[key]
    cc = res.config.controller_config()
    inp = write_step_input(folder / f"{key[0]}-{key[1]:g}-{key[2]}.bin", res, cc, res.params, res.x_target)
    out = run_step_bench(exe, inp, repeat=3)
    n = len(res.t)
    assert out["u"].shape == (n, 6) and out["status"].shape == (n,) and out["ns"].shape == (n,)
    assert np.max(np.abs(out["u"] - res.qdd)) <= TOL_U
    assert np.array_equal(out["status"], res.status)
    assert np.all(out["ref_rc"] == OK)
    assert np.all(np.isfinite(out["ns"])) and np.all(out["ns"] > 0)
    assert np.all(np.isfinite(out["ns_mean"])) and np.all(out["ns_mean"] >= out["ns"])
    mode = MODE[EXPECTED_MODE[key]]
    assert np.all(out["mode"] == mode)
    if key[2] == "shaped":  # the Python reference of the run switches to the tail at the same step
        py = _python_ref(res)
        tails = []
        for x4, v4 in zip(runs[key][1], runs[key][2]):
            py.update(x4, v4)
            tails.append(int(py.tail))
        assert np.array_equal(out["tail"], np.array(tails))
    else:
        assert not out["tail"].any()


def test_step_bench_refuses_bad_files(step_bench, tmp_path):
    from slosh_toolkit.codegen.step_bench import StepBenchError, run_step_bench

    exe, _ = step_bench
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"SLQP" + bytes(12))
    with pytest.raises(StepBenchError):
        run_step_bench(exe, bad, 1)


@pytest.mark.parametrize("deg", [5.0, 7.0, 10.0])
def test_a_new_target_while_moving_plans_the_tail_as_python(lib, deg):
    """ShapedReference(moving_start="tail") against slosh_ref_set_moving_start(1): a start that is not
    at rest under a tight limit runs the tail's liquid-capped generator from the actual state."""
    from slosh_toolkit.control.qcqp import QCQPConfig

    qc = QCQPConfig()
    Ts, alpha, wn, xi, g = 0.004, math.radians(deg), 22.65, 0.012, 9.81
    x0, v0 = np.array([0.5, 0.2, 0.4, 0.3]), np.array([0.4, -0.2, 0.05, 0.0])
    target = np.array([0.0, -0.4, 0.3, -0.5])
    py = ShapedReference(Ts, qc.xd_max, qc.xdd_max, alpha, wn, xi, g, target, moving_start="tail")
    c = CRef(lib, SHAPED, Ts, qc.xd_max, qc.xdd_max, alpha, wn, xi, g, target, moving_start="tail")
    x, v = x0, v0
    for k in range(2000):
        xr, vr = py.update(x, v)
        rc, xc, vc = c.update(x, v)
        assert rc == OK and (c.mode, c.tail) == (MODE[py.mode], int(py.tail)) == (SHAPED, 1), (k, py.mode)
        np.testing.assert_allclose(xc, xr, rtol=0, atol=1e-9)
        np.testing.assert_allclose(vc, vr, rtol=0, atol=1e-9)
        x, v = xc, vc
    np.testing.assert_allclose(x, target, atol=1e-9)
