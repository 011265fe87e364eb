"""ctypes binding of the generated controller (``libslosh_ctrl``), with prebuilt pointers.

:class:`CController` owns the caller-side memory (``slosh_ctrl_mem``), the problem-data struct
and the output buffers; each call copies the inputs into buffers whose addresses were bound
once, so a call costs about a microsecond of Python on top of the C time.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.binding import load_library
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.files.layouts import INFO, NA, QP, for_joints, joints_of

__all__ = ["QPStruct", "InfoStruct", "CController", "QP_FIELDS", "structure_fields"]

_CT = {"double": ctypes.c_double, "int": ctypes.c_int}


def structure_fields(layout) -> list[tuple[str, type]]:
    """ctypes ``_fields_`` of a :class:`slosh_toolkit.files.layouts.Layout` (a length-1 field is a scalar)."""
    return [(f.name, _CT[f.ctype] * f.length if f.length > 1 else _CT[f.ctype]) for f in layout.fields]


QP_FIELDS = tuple((f.name, f.length) for f in QP.fields)
N_QP = QP.size
_DP = ctypes.POINTER(ctypes.c_double)


class QPStruct(ctypes.Structure):
    """``slosh_ctrl_qp``, from :data:`slosh_toolkit.files.layouts.QP`."""

    _fields_ = structure_fields(QP)


@functools.lru_cache(maxsize=8)
def qp_struct(n: int) -> type:
    """``slosh_ctrl_qp`` of a controller generated for ``n`` joints (:data:`QPStruct` for 6)."""
    if n == 6:
        return QPStruct
    return type(f"QPStruct{n}", (ctypes.Structure,), {"_fields_": structure_fields(for_joints(n).QP)})


def joints_of_cfg(cfg) -> int:
    """The number of joints of a configuration vector (:data:`slosh_toolkit.files.layouts.CFG`)."""
    return joints_of("CFG", int(np.size(cfg)), "a configuration vector")


class InfoStruct(ctypes.Structure):
    """``slosh_ctrl_info``, from :data:`slosh_toolkit.files.layouts.INFO`."""

    _fields_ = structure_fields(INFO)


def qp_vector(d) -> np.ndarray:
    """A :class:`slosh_toolkit.control.qcqp.QCQPData` as the flat layout of ``slosh_ctrl_qp`` (:data:`N_QP` doubles)."""
    return d.flat()


class CController:
    """The generated controller through ctypes.

    Parameters
    ----------
    shared : path
        ``libslosh_ctrl.so``.
    cfg : (N_CFG,) array (:data:`slosh_toolkit.files.layouts.CFG`)
        :meth:`slosh_toolkit.control.qcqp.QCQPConfig.vector`.
    prm : (NPRM,) array
        :meth:`slosh_toolkit.liquid.pendulum.SloshParams.vector`.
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
        self.n_joints = joints_of_cfg(self._cfg)
        lay = for_joints(self.n_joints)
        self.qdd_max = self._cfg[lay.CFG.slice("qdd_max")].copy()
        self.Ts = float(self._cfg[lay.CFG.offset("Ts")])
        # slosh_ctrl_mem begins with cfg (NCFG doubles) and prm (NPRM): the run-time limit and liquid
        self._mem_view = np.frombuffer(self._mem, dtype=np.float64, count=self._cfg.size + self._prm.size)
        self._i_lim = lay.CFG.offset("alpha_lim")
        # prebuilt buffers and pointers
        self._qp_type = qp_struct(self.n_joints)
        self._qp = self._qp_type()
        self._qpv = np.frombuffer(self._qp, dtype=np.float64)
        self._info = InfoStruct()
        self._a = np.zeros(NA)
        self._u = np.zeros(self.n_joints)
        self._qd = np.zeros(self.n_joints)
        self._qdd = np.ascontiguousarray(self.qdd_max)
        self._in = {f.name: np.zeros(f.length) for f in lay.IN.fields}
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
        """Solve a flat problem (:data:`N_QP`,); returns (a, u, status)."""
        self._qpv[:] = qp
        self._qd[:] = 0.0 if qd is None else qd
        st = self._solve(*self._solve_args)
        return self._a.copy(), self._u.copy(), int(st)

    def solve(self, d, qd=None):
        """A :class:`slosh_toolkit.control.qcqp.QCQPData` -> :class:`slosh_toolkit.control.solvers.Solution` (as a primary solver)."""
        import time

        from slosh_toolkit.control.solvers import Solution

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
        """The C problem data (:data:`N_QP`,) of a state."""
        self._set_inputs(q, qd, dp, xref, xdref)
        st = self._data(*self._data_args)
        if st != 0:
            raise ParameterError(f"slosh_ctrl_data failed (status {st})")
        return self._qpv.copy()

    def last(self):
        """The data of the last :meth:`step` as a :class:`slosh_toolkit.control.qcqp.QCQPData`."""
        from slosh_toolkit.files.layouts import NCOEFF, NX

        x, v, k = np.zeros(NX), np.zeros(NX), np.zeros(NCOEFF)
        qp = self._qp_type()
        self._last(self._mem, ctypes.byref(qp), x.ctypes.data_as(_DP), v.ctypes.data_as(_DP), k.ctypes.data_as(_DP))
        return self.to_qcqp_data(np.frombuffer(qp, dtype=np.float64).copy(), x, v, k)

    full_step = True

    def tune(self, alpha_lim: float, prm) -> None:
        """The spill limit ``alpha_lim`` [rad] and the liquid ``prm`` (NPRM,) the next steps use,
        written into the controller's memory as the HIL target does (``slosh_ctrl_step`` reads
        them each call): a limit backed off for an estimated liquid and an adapted natural
        frequency (:meth:`slosh_toolkit.control.controller.ReactiveController.back_off`,
        ``adapt_wn``)."""
        self._mem_view[self._i_lim] = float(alpha_lim)
        self._mem_view[self._cfg.size:] = np.asarray(prm, float)

    def full(self, q, qd, dp, xref, xdref):
        """The C step as (Solution, QCQPData), for :class:`slosh_toolkit.control.controller.ReactiveController`."""
        import time

        from slosh_toolkit.control.solvers import Solution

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
        from slosh_toolkit.control.qcqp import QCQPData

        return QCQPData.from_flat(v, x, vel, coeffs)

