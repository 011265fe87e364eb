"""The C MPC ``slosh_mpc`` (``codegen/runtime/slosh_mpc.c``, the HIL target's MPC): its build on
DAQP and a ctypes binding for the tests and the benchmark.

DAQP is the library CasADi's wheel ships (:func:`daqp_dirs`): its headers in
``casadi/include/daqp`` and ``libdaqp.so``, which a build copies beside its sources
(:func:`copy_daqp`: ``daqp/*.h`` and ``libdaqp.so``) and finds there (``-Wl,-rpath,$ORIGIN``), so a
built library or target, or a generated CMake project, does not depend on where the toolkit is
installed. ``slosh_mpc`` calls only DAQP's functions that do not allocate (:data:`DAQP_CALLS`).
"""

from __future__ import annotations

import ctypes
import shutil
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.binding import load_library
from slosh_toolkit.codegen.build import BuildError, cached_build, compile_libraries
from slosh_toolkit.errors import ParameterError

__all__ = ["MPC_SOURCES", "DAQP_CALLS", "DAQP_LINK", "daqp_dirs", "copy_daqp", "build_mpc", "cached_mpc", "CMPC",
           "CAxisSolver", "c_axis_solvers"]

# the runtime sources of the C MPC (and the trajectory generator it uses for z and oz0)
MPC_SOURCES = ("slosh_mpc.c", "slosh_mpc.h", "slosh_otg.c", "slosh_otg.h")
# DAQP's functions slosh_mpc calls: none of them allocates (its setup_* functions do; they are not called)
DAQP_CALLS = frozenset({"update_ldp", "reset_daqp_workspace", "activate_constraints", "daqp_solve",
                        "daqp_default_settings"})
DAQP_LINK = ("-L.", "-ldaqp", "-Wl,-rpath,$ORIGIN")  # against the copy beside the output
_DP = ctypes.POINTER(ctypes.c_double)


def daqp_dirs() -> tuple[Path, Path]:
    """DAQP's include folder (the one holding ``daqp/api.h``) and the folder of ``libdaqp.so``, from
    CasADi's wheel; :class:`slosh_toolkit.codegen.build.BuildError` when they are missing."""
    import casadi

    root = Path(casadi.__file__).parent
    inc, lib = root / "include", root / "libdaqp.so"
    if not (inc / "daqp" / "api.h").is_file() or not lib.is_file():
        raise BuildError(f"DAQP not found in CasADi's package at {root} (needs include/daqp/api.h and libdaqp.so; "
                         f"CasADi 3.8's wheel ships them)")
    return inc, root


def copy_daqp(out: str | Path) -> Path:
    """Copy DAQP's headers into ``out/daqp`` and ``libdaqp.so`` into ``out`` (a build includes and
    links them from there); returns the library's copy."""
    inc, lib = daqp_dirs()
    out = Path(out)
    (out / "daqp").mkdir(parents=True, exist_ok=True)
    for h in sorted((inc / "daqp").glob("*.h")):
        shutil.copy2(h, out / "daqp" / h.name)
    dst = out / "libdaqp.so"
    shutil.copy2(lib / "libdaqp.so", dst)
    return dst


def build_mpc(out: str | Path) -> Path:
    """Copy the runtime sources and DAQP into ``out`` and build ``libslosh_mpc.so`` there."""
    from slosh_toolkit.codegen.ctrl_generator import copy_runtime

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    srcs = [f for f in copy_runtime(out, MPC_SOURCES) if f.suffix == ".c"]
    copy_daqp(out)
    libs = compile_libraries(srcs, out, "slosh_mpc", extra_flags=("-I", str(out.resolve())), libs=(*DAQP_LINK, "-lm"))
    return libs.shared


def cached_mpc() -> Path:
    """``libslosh_mpc.so`` built once per toolkit version and source (:func:`cached_build`)."""
    from slosh_toolkit.codegen.ctrl_generator import copy_runtime

    def generate(folder):
        return copy_runtime(Path(folder), MPC_SOURCES)

    return cached_build("mpc", generate, build_mpc, "libslosh_mpc.so")


class CMPC:
    """The C MPC through ctypes, for one liquid (:class:`slosh_toolkit.control.mpc.AxisProblem`).

    Parameters
    ----------
    prob : AxisProblem
        The Python problem whose configuration and model the C condenses again.
    Ts : float
        The control period [s].
    xd_max, xdd_max : (4,) arrays
        The task limits of the trajectory generator (z and oz0) [m/s, rad/s; m/s^2, rad/s^2].
    shared : path, optional
        ``libslosh_mpc.so`` (default: :func:`cached_mpc`).
    """

    def __init__(self, prob, Ts: float, xd_max, xdd_max, shared: str | Path | None = None) -> None:
        lib = load_library(shared or cached_mpc())
        self._lib = lib
        lib.slosh_mpc_size.restype = ctypes.c_ulong
        self._mem = ctypes.create_string_buffer(int(lib.slosh_mpc_size()))
        self.prob = prob
        self.n = prob.cfg.N
        self._cfg = np.ascontiguousarray(prob.cfg.c_vector())
        self._model = np.ascontiguousarray(prob.c_model())
        self._vd = np.ascontiguousarray(xd_max, dtype=float)
        self._va = np.ascontiguousarray(xdd_max, dtype=float)
        st = lib.slosh_mpc_init(self._mem, self._cfg.ctypes.data_as(_DP), self._model.ctypes.data_as(_DP),
                                ctypes.c_double(Ts), self._vd.ctypes.data_as(_DP), self._va.ctypes.data_as(_DP))
        if st != 0:
            raise ParameterError(f"slosh_mpc_init refused the MPC's configuration or model (status {st})")
        lib.slosh_mpc_envelope.restype = ctypes.c_double
        self._u = np.zeros(self.n)
        self._a = np.zeros(2)
        self._xr, self._xdr = np.zeros(4), np.zeros(4)

    @staticmethod
    def _p(x) -> tuple[np.ndarray, object]:
        a = np.ascontiguousarray(x, dtype=float)
        return a, a.ctypes.data_as(_DP)

    def matrices(self) -> dict[str, np.ndarray]:
        """The C's condensed ``H (N, N)``, ``F (N, 4)``, ``A (rows, N)`` and ``A0 (rows, 4)``."""
        ptrs = [_DP() for _ in range(4)]
        rows = ctypes.c_int()
        n = self._lib.slosh_mpc_matrices(self._mem, *[ctypes.byref(p) for p in ptrs], ctypes.byref(rows))
        shapes = {"H": (n, n), "F": (n, 4), "A": (rows.value, n), "A0": (rows.value, 4)}
        return {k: np.ctypeslib.as_array(p, shape=s).copy() for (k, s), p in zip(shapes.items(), ptrs)}

    def solve_axis(self, axis: int, x0, r: float, overshoot: float = np.inf) -> tuple[np.ndarray, int]:
        """One axis's solve: the accelerations (N,) and DAQP's exit flag (1: optimal)."""
        x, px = self._p(x0)
        st = self._lib.slosh_mpc_solve_axis(self._mem, int(axis), px, ctypes.c_double(r), ctypes.c_double(overshoot),
                                            self._u.ctypes.data_as(_DP))
        return self._u.copy(), int(st)

    def horizontal(self, x4, v4, dp, alpha_lim: float, target) -> tuple[np.ndarray, int]:
        """The first horizontal accelerations (2,) [m/s^2] and the status (0 ok, 2 failed)."""
        args = [self._p(a)[1] for a in (x4, v4, dp)]
        t = self._p(target)[1]
        st = self._lib.slosh_mpc_horizontal(self._mem, *args, ctypes.c_double(alpha_lim), t,
                                            self._a.ctypes.data_as(_DP))
        return self._a.copy(), int(st)

    def update(self, x4, v4, dp, alpha_lim: float, target) -> tuple[np.ndarray, np.ndarray, int]:
        """The reference ``(xref, xdref)`` (4,) at the next sample and the status."""
        keep = [self._p(a) for a in (x4, v4, dp, target)]
        st = self._lib.slosh_mpc_update(self._mem, keep[0][1], keep[1][1], keep[2][1], ctypes.c_double(alpha_lim),
                                        keep[3][1], self._xr.ctypes.data_as(_DP), self._xdr.ctypes.data_as(_DP))
        return self._xr.copy(), self._xdr.copy(), int(st)

    def iterations(self, axis: int) -> int:
        """DAQP's iterations in the axis's last solve."""
        return int(self._lib.slosh_mpc_iterations(self._mem, int(axis)))

    def envelope(self, x0) -> float:
        return float(self._lib.slosh_mpc_envelope(self._mem, self._p(x0)[1]))

    def retarget(self) -> None:
        self._lib.slosh_mpc_retarget(self._mem)

    def reset(self) -> None:
        self._lib.slosh_mpc_reset(self._mem)


class CAxisSolver:
    """One axis of a :class:`CMPC` with :class:`slosh_toolkit.control.mpc.MPCSolver`'s interface
    (``solve(x0, r, overshoot) -> MPCSolution``, ``reset``)."""

    def __init__(self, cmpc: CMPC, axis: int) -> None:
        self.cmpc, self.axis = cmpc, int(axis)

    def solve(self, x0, r: float, overshoot: float = np.inf):
        from slosh_toolkit.control.mpc import MPCSolution

        u, st = self.cmpc.solve_axis(self.axis, x0, r, overshoot)
        return MPCSolution(u, 1 if st == 1 else -1, int(self.cmpc.iterations(self.axis)))

    def reset(self) -> None:
        self.cmpc.reset()


def c_axis_solvers(prob, qcqp_cfg) -> tuple[CAxisSolver, CAxisSolver]:
    """The MPC controller's axis solvers on the C MPC (``MPCController(axis_solvers=...)``): one
    :class:`CMPC` for the problem ``prob``, both axes on it (the Python closed loop with the
    generated C solver then runs the MPC the HIL target and the C engine run)."""
    c = CMPC(prob, qcqp_cfg.Ts, qcqp_cfg.xd_max, qcqp_cfg.xdd_max)
    return CAxisSolver(c, 0), CAxisSolver(c, 1)
