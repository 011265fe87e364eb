"""ctypes bindings with prebuilt pointers.

Calling a compiled function through ``casadi.external`` with numpy arguments costs about 20 us;
ctypes with argument pointers prepared once costs well under a microsecond. A
:class:`PreparedCall` owns one contiguous float64 buffer per argument, binds their addresses
once, and on each call copies the inputs into the buffers and calls the C function.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from slosh_toolkit.errors import SloshError

__all__ = ["load_library", "PreparedCall", "CallError"]

_DP = ctypes.POINTER(ctypes.c_double)


class CallError(SloshError):
    """A generated function returned a non-zero status."""


def load_library(path: str | Path) -> ctypes.CDLL:
    """Load a shared library (absolute path, so that the right file is used)."""
    return ctypes.CDLL(str(Path(path).resolve()))


class PreparedCall:
    """A C function ``int f(...)`` with array and scalar ``double`` arguments.

    Parameters
    ----------
    lib : ctypes.CDLL
    name : str
        Symbol.
    inputs : sequence of int or None
        Length of each input array; ``None`` marks a scalar passed by value.
    outputs : sequence of int
        Length of each output array (written by the function).
    """

    def __init__(self, lib: ctypes.CDLL, name: str, inputs: Sequence[int | None], outputs: Sequence[int]):
        self.name = name
        self._fn = getattr(lib, name)
        self._fn.restype = ctypes.c_int
        self._in = [None if n is None else np.zeros(n) for n in inputs]
        self._out = [np.zeros(n) for n in outputs]
        argtypes, self._ptrs = [], []
        for buf in self._in:
            if buf is None:
                argtypes.append(ctypes.c_double)
                self._ptrs.append(None)
            else:
                argtypes.append(_DP)
                self._ptrs.append(buf.ctypes.data_as(_DP))
        for buf in self._out:
            argtypes.append(_DP)
            self._ptrs.append(buf.ctypes.data_as(_DP))
        self._fn.argtypes = argtypes

    def __call__(self, *args) -> list[np.ndarray]:
        status = self.raw(*args)
        if status != 0:
            raise CallError(f"{self.name} returned status {status}")
        return [o.copy() for o in self._out]

    def raw(self, *args) -> int:
        """Call without copying the outputs; returns the status. Outputs: :attr:`outputs`."""
        call_args = list(self._ptrs)
        for i, (buf, a) in enumerate(zip(self._in, args)):
            if buf is None:
                call_args[i] = float(a)
            else:
                buf[:] = a
        return self._fn(*call_args)

    @property
    def outputs(self) -> list[np.ndarray]:
        return self._out
