"""Typed exceptions.

Every error raised for bad user input names the offending quantity and its value, so that the
``slosh`` command can print it as a one-line reason and exit with code 2. Failures that are not
the user's input (a compiled library that is missing or does not load, a CasADi or solver
runtime failure) are :class:`RuntimeFailure`: the command exits 1 with the reason.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "SloshError",
    "InputError",
    "ParameterError",
    "DataError",
    "RuntimeFailure",
    "check_positive",
    "check_finite",
    "check_range",
]


class SloshError(Exception):
    """Base class of all errors raised by slosh-toolkit."""


class InputError(SloshError, ValueError):
    """Bad input from the user: a value, a file or an option. The CLI exits 2 on it."""


class ParameterError(InputError):
    """A physical or numerical parameter outside its valid range."""


class DataError(InputError):
    """A data file that is missing, empty, garbled or inconsistent."""


class RuntimeFailure(SloshError, RuntimeError):
    """An internal failure, not bad input: a generated C library that is missing or does not
    load, or a CasADi/solver runtime failure. The CLI exits 1 on it, with the reason."""


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return repr(value)


def _as_float(name: str, value: Any) -> float:
    """``float(value)``; booleans and strings are not numbers (``True`` is not 1 rad/s)."""
    if isinstance(value, (bool, str, bytes)):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None


def check_finite(name: str, value: float, unit: str = "") -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` if it is not a finite number."""
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {_fmt(v)}{(' ' + unit) if unit else ''}")
    return v


def check_positive(name: str, value: float, unit: str = "", allow_inf: bool = False) -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` unless ``value > 0``."""
    v = _as_float(name, value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf) or v <= 0.0:
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must be positive{' (or inf)' if allow_inf else ''}, got {_fmt(v)}{u}")
    return v


def check_range(name: str, value: float, lo: float, hi: float, unit: str = "",
                lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``float(value)`` or raise unless it lies in the interval ``lo..hi``."""
    v = check_finite(name, value, unit)
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must lie in {left}{_fmt(lo)}, {_fmt(hi)}{right}{u}, got {_fmt(v)}{u}")
    return v
