"""ctypes binding of the generated controller (``libslosh_ctrl``), with prebuilt pointers.

:class:`CController` owns the caller-side memory (``slosh_ctrl_mem``), the problem-data struct
and the output buffers; each call copies the inputs into buffers whose addresses were bound
once, so a call costs about a microsecond of Python on top of the C time.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.binding import load_library
from slosh_toolkit.errors import ParameterError

__all__ = ["QPStruct", "InfoStruct", "CController", "QP_FIELDS"]

QP_FIELDS = (("h", 4), ("g", 4), ("lb", 4), ("ub", 4), ("M", 24), ("u0", 6), ("ulo", 6), ("uhi", 6), ("ell", 5))
N_QP = sum(n for _, n in QP_FIELDS)
_DP = ctypes.POINTER(ctypes.c_double)


class QPStruct(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double * n) for name, n in QP_FIELDS]


class InfoStruct(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("path", ctypes.c_int), ("iterations", ctypes.c_int),
                ("spill", ctypes.c_double), ("residual", ctypes.c_double)]


def qp_vector(d) -> np.ndarray:
    """A :class:`slosh_toolkit.qcqp.QCQPData` as the flat layout of ``slosh_ctrl_qp`` (63 doubles)."""
    return d.flat()


class CController:
    """The generated controller through ctypes.

    Parameters
    ----------
    shared : path
        ``libslosh_ctrl.so``.
    cfg : (44,) array
        :meth:`slosh_toolkit.qcqp.QCQPConfig.vector`.
    prm : (3,) array
        :meth:`slosh_toolkit.slosh.SloshParams.vector`.
    """

    name = "c"

    def __init__(self, shared: str | Path, cfg, prm) -> None:
        self.path = Path(shared)
        lib = load_library(self.path)
        self._lib = lib
        lib.slosh_ctrl_mem_size.restype = ctypes.c_ulong
        self._mem = ctypes.create_string_buffer(int(lib.slosh_ctrl_mem_size()))
        self._cfg = np.ascontiguousarray(cfg, dtype=float)
        self._prm = np.ascontiguousarray(prm, dtype=float)
        lib.slosh_ctrl_init.restype = ctypes.c_int
        st = lib.slosh_ctrl_init(self._mem, self._cfg.ctypes.data_as(_DP), self._prm.ctypes.data_as(_DP))
        if st != 0:
            raise ParameterError(f"slosh_ctrl_init rejected the configuration (status {st})")
        self.qdd_max = self._cfg[10:16].copy()
        self.Ts = float(self._cfg[0])
        # prebuilt buffers and pointers
        self._qp = QPStruct()
        self._qpv = np.frombuffer(self._qp, dtype=np.float64)
        self._info = InfoStruct()
        self._a = np.zeros(4)
        self._u = np.zeros(6)
        self._qd = np.zeros(6)
        self._qdd = np.ascontiguousarray(self.qdd_max)
        self._in = {k: np.zeros(n) for k, n in (("q", 6), ("qd", 6), ("dp", 4), ("xref", 4), ("xdref", 4))}
        p = {k: v.ctypes.data_as(_DP) for k, v in self._in.items()}
        self._solve = lib.slosh_ctrl_solve
        self._solve.restype = ctypes.c_int
        self._solve_args = (ctypes.byref(self._qp), self._qd.ctypes.data_as(_DP), self._qdd.ctypes.data_as(_DP),
                            ctypes.c_double(self.Ts), self._a.ctypes.data_as(_DP), self._u.ctypes.data_as(_DP),
                            ctypes.byref(self._info))
        self._step = lib.slosh_ctrl_step
        self._step.restype = ctypes.c_int
        self._step_args = (self._mem, p["q"], p["qd"], p["dp"], p["xref"], p["xdref"], self._u.ctypes.data_as(_DP),
                           self._a.ctypes.data_as(_DP), ctypes.byref(self._info))
        self._data = lib.slosh_ctrl_data
        self._data.restype = ctypes.c_int
        self._data_args = (self._mem, p["q"], p["qd"], p["dp"], p["xref"], p["xdref"], ctypes.byref(self._qp))
        self._last = lib.slosh_ctrl_last
        self._last.restype = ctypes.c_int

    # ------------------------------------------------------------------ calls
    def solve_vector(self, qp: np.ndarray, qd=None) -> tuple[np.ndarray, np.ndarray, int]:
        """Solve a flat problem (63,); returns (a, u, status)."""
        self._qpv[:] = qp
        self._qd[:] = 0.0 if qd is None else qd
        st = self._solve(*self._solve_args)
        return self._a.copy(), self._u.copy(), int(st)

    def solve(self, d, qd=None):
        """A :class:`slosh_toolkit.qcqp.QCQPData` -> :class:`slosh_toolkit.solvers.Solution` (as a primary solver)."""
        import time

        from slosh_toolkit.solvers import Solution

        self._qpv[:] = qp_vector(d)
        self._qd[:] = 0.0 if qd is None else qd
        t0 = time.perf_counter()
        st = self._solve(*self._solve_args)
        us = (time.perf_counter() - t0) * 1e6
        return Solution(self._a.copy(), self._u.copy(), int(st), us, self.info())

    def _set_inputs(self, q, qd, dp, xref, xdref) -> None:
        i = self._in
        i["q"][:] = q
        i["qd"][:] = qd
        i["dp"][:] = dp
        i["xref"][:] = xref
        i["xdref"][:] = xdref

    def step(self, q, qd, dp, xref, xdref) -> tuple[np.ndarray, np.ndarray, int]:
        """The full C step (data and solve); returns (u, a, status). :meth:`last` gives its data."""
        self._set_inputs(q, qd, dp, xref, xdref)
        st = self._step(*self._step_args)
        return self._u.copy(), self._a.copy(), int(st)

    def data(self, q, qd, dp, xref, xdref) -> np.ndarray:
        """The C problem data (63,) of a state."""
        self._set_inputs(q, qd, dp, xref, xdref)
        st = self._data(*self._data_args)
        if st != 0:
            raise ParameterError(f"slosh_ctrl_data failed (status {st})")
        return self._qpv.copy()

    def last(self):
        """The data of the last :meth:`step` as a :class:`slosh_toolkit.qcqp.QCQPData`."""
        x, v, k = np.zeros(6), np.zeros(6), np.zeros(6)
        qp = QPStruct()
        self._last(self._mem, ctypes.byref(qp), x.ctypes.data_as(_DP), v.ctypes.data_as(_DP), k.ctypes.data_as(_DP))
        return self.to_qcqp_data(np.frombuffer(qp, dtype=np.float64).copy(), x, v, k)

    full_step = True

    def full(self, q, qd, dp, xref, xdref):
        """The C step as (Solution, QCQPData), for :class:`slosh_toolkit.controller.ReactiveController`."""
        import time

        from slosh_toolkit.solvers import Solution

        t0 = time.perf_counter()
        u, a, st = self.step(q, qd, dp, xref, xdref)
        us = (time.perf_counter() - t0) * 1e6
        return Solution(a, u, st, us, self.info()), self.last()

    def info(self) -> dict:
        f = self._info
        return {"status": f.status, "path": f.path, "iterations": f.iterations, "spill": f.spill,
                "residual": f.residual}

    @staticmethod
    def to_qcqp_data(v: np.ndarray, x=None, vel=None, coeffs=None):
        from slosh_toolkit.qcqp import QCQPData

        return QCQPData.from_flat(v, x, vel, coeffs)


def _factory(robot, qcqp_cfg, params):
    from slosh_toolkit.codegen.controller import cached_controller

    return CController(cached_controller(robot), qcqp_cfg.vector(), params.vector())


def register() -> None:
    """Make ``--solver c`` available to :mod:`slosh_toolkit.controller`."""
    from slosh_toolkit.solvers import register_solver

    register_solver("c", _factory)


register()
