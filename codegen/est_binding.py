"""ctypes binding of the generated estimator (``libslosh_est``): :class:`CEstimator` owns the
caller-side memory (``slosh_est_mem``) and mirrors :class:`slosh_toolkit.control.estimator.SloshEstimator`'s
interface (``predict``, ``measure``, ``x``, ``P``, ``amplitude_std``, the counters)."""

from __future__ import annotations

import ctypes

import numpy as np

from slosh_toolkit.codegen.binding import load_library
from slosh_toolkit.codegen.est_generator import N_SETUP, setup_vector
from slosh_toolkit.control.estimator import SETUP
from slosh_toolkit.errors import ParameterError

__all__ = ["CEstimator"]

_DP = ctypes.POINTER(ctypes.c_double)
NXM = 5


class CEstimator:
    """The C filter set up like ``est`` (a :class:`slosh_toolkit.control.estimator.SloshEstimator`, in
    the state it has now).

    Parameters
    ----------
    library : path
        ``libslosh_est.so`` (the ``libraries.shared`` of :func:`slosh_toolkit.codegen.est_generator.generate_estimator`).
    est : SloshEstimator
    """

    def __init__(self, library, est) -> None:
        lib = load_library(library)
        lib.slosh_est_mem_size.restype = ctypes.c_int
        lib.slosh_est_init.argtypes = [ctypes.c_void_p, _DP, ctypes.c_int]
        lib.slosh_est_init.restype = ctypes.c_int
        lib.slosh_est_predict.argtypes = [ctypes.c_void_p, _DP, _DP]
        lib.slosh_est_predict.restype = None
        lib.slosh_est_measure.argtypes = [ctypes.c_void_p, ctypes.c_double, _DP]
        lib.slosh_est_measure.restype = ctypes.c_int
        lib.slosh_est_amplitude_std.argtypes = [ctypes.c_void_p]
        lib.slosh_est_amplitude_std.restype = ctypes.c_double
        lib.slosh_est_state.argtypes = [ctypes.c_void_p, _DP, _DP]
        lib.slosh_est_state.restype = None
        lib.slosh_est_counter.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.slosh_est_counter.restype = ctypes.c_long
        self._lib = lib
        self._mem = ctypes.create_string_buffer(lib.slosh_est_mem_size())
        setup = np.ascontiguousarray(setup_vector(est), dtype=float)
        if lib.slosh_est_init(self._mem, setup.ctypes.data_as(_DP), N_SETUP) != 0:
            raise ParameterError("slosh_est_init refused the setup (non-finite values or a history beyond the "
                                 "generated filter's)")
        self.nx = est.x.size
        self._wn0 = float(setup[dict((n, o) for n, o, _ in SETUP)["prm"]])  # the model's wn
        self._a0, self._a1, self._z = np.zeros(3), np.zeros(3), np.zeros(2)
        self._x, self._P = np.zeros(NXM), np.zeros(NXM * NXM)
        self._pa0, self._pa1, self._pz = (b.ctypes.data_as(_DP) for b in (self._a0, self._a1, self._z))
        self._px, self._pP = self._x.ctypes.data_as(_DP), self._P.ctypes.data_as(_DP)

    def predict(self, a, a_end=None) -> None:
        """One period (as :meth:`SloshEstimator.predict`: (2,) horizontal or (3,) [m/s^2])."""
        self._a0[:] = self._as3(a)
        if a_end is None:
            self._lib.slosh_est_predict(self._mem, self._pa0, None)
        else:
            self._a1[:] = self._as3(a_end)
            self._lib.slosh_est_predict(self._mem, self._pa0, self._pa1)

    @staticmethod
    def _as3(a) -> np.ndarray:
        a = np.asarray(a, float).ravel()
        if a.size == 2:
            return np.r_[a, 0.0]
        return a if a.size == 3 else np.full(3, np.nan)

    def measure(self, t_frame: float, z) -> bool:
        z = np.asarray(z, float).ravel()
        if z.size != 2:
            return False
        self._z[:] = z
        return bool(self._lib.slosh_est_measure(self._mem, float(t_frame), self._pz))

    def _state(self):
        self._lib.slosh_est_state(self._mem, self._px, self._pP)
        n = self.nx
        return self._x[:n].copy(), self._P.reshape(NXM, NXM)[:n, :n].copy()

    @property
    def x(self) -> np.ndarray:
        return self._state()[0]

    @property
    def P(self) -> np.ndarray:
        return self._state()[1]

    def amplitude_std(self) -> float:
        return float(self._lib.slosh_est_amplitude_std(self._mem))

    @property
    def wn(self) -> float:
        """The estimated natural frequency [rad/s] (the model's without the fifth state)."""
        x = self.x
        return float(x[4]) if x.size == 5 else float(self._wn0)

    def std(self) -> np.ndarray:
        """Standard deviations of the estimate (4,) or (5,)."""
        return np.sqrt(np.maximum(np.diag(self.P), 0.0))

    @property
    def accepted(self) -> int:
        return int(self._lib.slosh_est_counter(self._mem, 0))

    @property
    def refused(self) -> int:
        return int(self._lib.slosh_est_counter(self._mem, 1))

    @property
    def stale(self) -> int:
        return int(self._lib.slosh_est_counter(self._mem, 2))

    @property
    def overflow(self) -> int:
        return int(self._lib.slosh_est_counter(self._mem, 3))
