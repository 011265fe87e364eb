"""The plausible range of every numeric input, in one table.

Every number a user gives (on the command line, in a params file, a path file, a task file)
is checked against this table before any work, so that an absurd value exits 2 with its name
and value instead of hanging, overflowing or producing NaN. The ranges are wide enough for
every real cell (a 0.1 mm vial to a 10 m tank, a 0.1 ms to 100 ms command period) and narrow
enough that every computation stays finite and bounded in time and memory. docs/inputs.md
prints :func:`markdown_table` (a test checks it).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

from slosh_toolkit.errors import ParameterError, fmt

__all__ = ["NUMBER", "Limit", "LIMITS", "check", "check_int", "arg_float", "arg_int", "arg_angle_deg", "markdown_table"]


@dataclass(frozen=True)
class Limit:
    """The plausible range of one quantity.

    Attributes
    ----------
    name : str
        The quantity as messages name it (``natural frequency wn``).
    lo, hi : float
        Bounds, in ``unit``.
    unit : str
        SI unit (or ``-``, ``deg`` for command-line angles).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    integer : bool
        Whether the quantity is a count.
    allow_inf : bool
        Whether ``inf`` (no limit) is accepted besides the range.
    """

    name: str
    lo: float
    hi: float
    unit: str = "-"
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    allow_inf: bool = False

    def interval(self) -> str:
        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        text = f"{left}{fmt(self.lo)}, {fmt(self.hi)}{right}"
        return text + (" or inf" if self.allow_inf else "")

    def contains(self, v: float) -> bool:
        if math.isnan(v):
            return False
        if math.isinf(v):
            return self.allow_inf and v > 0
        lo_ok = v > self.lo if self.lo_open else v >= self.lo
        hi_ok = v < self.hi if self.hi_open else v <= self.hi
        return lo_ok and hi_ok


def _L(name, lo, hi, unit="-", **kw) -> Limit:
    return Limit(name, lo, hi, unit, **kw)


#: key -> Limit. Keys are the CLI option names without dashes (underscores) or the file keys.
LIMITS: dict[str, Limit] = {
    # the liquid (params files, --wn/--xi, slosh params)
    "wn": _L("natural frequency wn", 0.0, 1000.0, "rad/s", lo_open=True),
    "xi": _L("damping ratio xi", 0.0, 1.0, hi_open=True),
    "mass": _L("sloshing mass M", 0.0, 1e4, "kg", lo_open=True),
    "g": _L("gravity g", 0.1, 100.0, "m/s^2"),
    "radius": _L("container radius", 1e-4, 10.0, "m"),
    "fill": _L("fill depth", 1e-4, 100.0, "m"),
    "viscosity": _L("kinematic viscosity", 1e-9, 1.0, "m^2/s"),
    "density": _L("liquid density", 1.0, 1e5, "kg/m^3"),
    "freeboard": _L("freeboard", 0.0, 10.0, "m", lo_open=True),
    "alpha_lim_deg": _L("sloshing limit", 0.0, 90.0, "deg", lo_open=True, hi_open=True, allow_inf=True),
    "max_tilt_deg": _L("container tilt", 0.0, 45.0, "deg"),
    # periods and durations
    "Ts": _L("period Ts", 1e-4, 0.1, "s"),
    "qcqp_period": _L("QCQP period", 1e-4, 0.1, "s"),
    "t_max": _L("run length", 0.0, 600.0, "s", lo_open=True),
    "settle": _L("settling time", 0.0, 600.0, "s"),
    "pivot_height": _L("pendulum pivot height on the container's axis", -10.0, 10.0, "m"),
    "robust_pivot": _L("robust plan's pivot uncertainty", 0.0, 0.1, "m"),
    "stops": _L("stored stops' spacing", 0.0, 10.0, "s"),
    "accel_share": _L("plan's share of the joint acceleration limits", 0.5, 1.0, "-"),
    "margin_deg": _L("plan's margin under the limit", 0.0, 5.0, "deg"),
    "smooth": _L("differentiation window", 1e-4, 10.0, "s"),
    "crop_time": _L("crop time", -1e6, 1e6, "s"),
    "free_sloshing": _L("free sloshing used", 0.0, 600.0, "s", lo_open=True),
    "angle_scale": _L("sloshing angle per signal unit", 0.0, 1e6, "rad"),
    "lag": _L("axis lag", 0.0, 10.0, "s"),
    "delay_ms": _L("packet delay", 0.0, 1000.0, "ms"),
    "grace_us": _L("grace time", 0.0, 1e6, "us"),
    "drop_rate": _L("drop rate", 0.0, 1.0, hi_open=True),
    # pendulum states (slosh constraint coeffs, degrees on the command line)
    "angle0_deg": _L("initial pendulum angle", -90.0, 90.0, "deg", lo_open=True, hi_open=True),
    "rate0_deg": _L("initial pendulum rate", -1e5, 1e5, "deg/s"),
    # counts
    "instances": _L("number of instances", 100, 1_000_000, integer=True),
    "repeat": _L("solves per instance", 1, 10_000, integer=True),
    "step_repeat": _L("replays per run", 0, 100_000, integer=True),
    "estimator_periods": _L("estimator benchmark periods", 0, 100_000, integer=True),
    "samples": _L("number of cases", 10, 1_000_000, integer=True),
    "polygon_sides": _L("polygon sides", 3, 1024, integer=True),
    "stop_after": _L("cycles without data before the stop", 1, 1_000_000, integer=True),
    "seed": _L("seed", 0, 2**32 - 1, integer=True),
    "intervals": _L("shooting intervals per leg", 8, 400, integer=True),
    "workers": _L("worker processes of a local sweep", 1, 256, integer=True),
    "port": _L("UDP port", 0, 65535, integer=True),
    "max_cycles": _L("datagrams answered before the end", 0, 1_000_000_000, integer=True),
    "max_std_deg": _L("largest angle deviation of a frame", 0.0, 45.0, "deg", lo_open=True),
    # the liquid feedback of the simulated closed loop
    "initial_alpha_deg": _L("initial sloshing", -45.0, 45.0, "deg"),
    "camera_rate": _L("camera rate", 1.0, 1000.0, "Hz"),
    "camera_latency": _L("camera latency", 0.0, 0.2, "s"),
    "camera_noise_deg": _L("camera noise", 0.0, 10.0, "deg"),
    "camera_drop": _L("camera drop rate", 0.0, 0.9),
    "camera_kappa": _L("spill limit back-off in standard deviations", 0.0, 10.0),
    "camera_accel_std": _L("estimator process noise", 0.0, 100.0, "m/s^2/sqrt(Hz)"),
    "camera_preroll": _L("camera observation before the motion", 0.0, 10.0, "s"),
    "camera_wn_drift": _L("estimator wn drift", 0.0, 1.0, "1/sqrt(s)"),
    # the offline planner
    "residual_deg": _L("calm-arrival residual", 0.0, 90.0, "deg", lo_open=True, hi_open=True),
    "robust_wn": _L("robust wn spread", 0.0, 0.5),
    "export_period": _L("export period", 1e-4, 1.0, "s"),
    # files
    "path_time": _L("path time", -1e6, 1e6, "s"),
    "path_position": _L("path position", -1e3, 1e3, "m"),
    "path_samples": _L("path samples", 2, 10_000_000, integer=True),
    "path_step": _L("path time step (median)", 1e-5, 10.0, "s"),
    "prediction_samples": _L("samples a prediction integrates", 2, 12_000_000, integer=True),
    "waypoints": _L("waypoints of a task", 2, 256, integer=True),
}


def check(key: str, value, *, name: str | None = None) -> float:
    """``float(value)`` if it lies in ``LIMITS[key]``, else :class:`ParameterError`.

    Booleans, strings and other non-numbers are refused (``True`` is not 1 rad/s).
    """
    lim = LIMITS[key]
    label = name or lim.name
    unit = "" if lim.unit == "-" else f" {lim.unit}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise ParameterError(f"{label} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{label} must be a number, got {value!r}") from None
    if not lim.contains(v):
        raise ParameterError(f"{label} must lie in {lim.interval()}{unit}, got {fmt(v)}{unit}")
    if lim.integer and v != math.floor(v):
        raise ParameterError(f"{label} must be a whole number, got {fmt(v)}")
    return v


def check_int(key: str, value, *, name: str | None = None) -> int:
    """:func:`check` for counts; returns an ``int``."""
    return int(check(key, value, name=name))


#: A number as the readers take it: ASCII digits with an optional sign, fraction and exponent, or
#: nan/inf (not ``1.2e``, ``1_0`` or non-ASCII digits, which Python's float() takes).
NUMBER = re.compile(r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|nan|inf(?:inity)?)", re.IGNORECASE | re.ASCII)
_INTEGER = re.compile(r"\s*[+-]?\d+\s*", re.ASCII)


def _parse_number(s: str) -> float:
    if not NUMBER.fullmatch(s.strip()):
        raise argparse.ArgumentTypeError(f"not a number: {s[:40]!r}")
    return float(s)


def arg_float(key: str) -> Callable[[str], float]:
    """argparse type: a number in ``LIMITS[key]``; the message names the range."""

    def parse(s: str) -> float:
        try:
            return check(key, _parse_number(s))
        except ParameterError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = key  # argparse names the type in some messages
    return parse


def arg_int(key: str) -> Callable[[str], int]:
    """argparse type: a whole number in ``LIMITS[key]`` (``1e3`` is accepted as 1000)."""

    def parse(s: str) -> int:
        if _INTEGER.fullmatch(s) and len(s) <= 40:
            v = int(s)
        else:
            v = _parse_number(s)
        try:
            return check_int(key, v)
        except ParameterError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = key
    return parse


def arg_angle_deg(key: str = "alpha_lim_deg") -> Callable[[str], float]:
    """argparse type: an angle in degrees within ``LIMITS[key]``; returned in radians."""

    def parse(s: str) -> float:
        try:
            v = check(key, _parse_number(s))
        except ParameterError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return math.inf if math.isinf(v) else math.radians(v)

    parse.__name__ = key
    return parse


#: Where each quantity is given (for the documentation).
WHERE: dict[str, str] = {
    "wn": "`--wn`; params file `wn`", "xi": "`--xi`; params file `xi`", "mass": "params file `M`",
    "g": "(Python API)", "radius": "`--radius`; params file `radius`", "fill": "`--fill` (params, measure); params file `fill`",
    "viscosity": "`params --viscosity`", "density": "`params --density`", "freeboard": "`params --freeboard`",
    "alpha_lim_deg": "`--alpha-lim`", "max_tilt_deg": "`plan --max-tilt`; task file `max_tilt_deg`", "Ts": "`--Ts` (constraint, codegen)", "qcqp_period": "`simulate --qcqp-period`",
    "t_max": "`--t-max` (simulate, hil)", "settle": "`predict --settle`", "pivot_height": "`predict --pivot-height`, `plan --pivot-height`", "robust_pivot": "`plan --robust-pivot`", "stops": "`plan --stops`", "accel_share": "`plan --accel-share`", "margin_deg": "`plan --margin`", "smooth": "`predict --smooth`",
    "crop_time": "`identify --start/--end`", "free_sloshing": "`identify --motion --free`", "angle_scale": "`identify --angle-scale`", "lag": "`hil --lag`", "delay_ms": "`hil --delay-ms`",
    "grace_us": "`hil --grace-us`", "drop_rate": "`hil --drop-rate`",
    "angle0_deg": "`constraint coeffs --theta0/--phi0`", "rate0_deg": "`constraint coeffs --dtheta0/--dphi0`",
    "instances": "`bench --instances`", "repeat": "`bench --repeat`", "step_repeat": "`bench --step-repeat`",
    "estimator_periods": "`bench --estimator-periods`",
    "samples": "`constraint compare --samples`", "polygon_sides": "`simulate --polygon-sides`",
    "stop_after": "`hil --stop-after`", "seed": "`--seed`", "intervals": "`plan --intervals`",
    "workers": "`sweep --workers`", "port": "`egm --port`", "max_cycles": "`egm --max-cycles`",
    "max_std_deg": "`measure --max-std-deg`", "initial_alpha_deg": "`simulate`, `hil --initial-alpha-deg`",
    "camera_rate": "`simulate`, `hil --camera-rate`",
    "camera_latency": "`simulate`, `hil --camera-latency`", "camera_noise_deg": "`simulate`, `hil --camera-noise-deg`",
    "camera_drop": "`simulate`, `hil --camera-drop`", "camera_kappa": "`simulate`, `hil --camera-kappa`",
    "camera_accel_std": "`CameraConfig.accel_std`", "camera_preroll": "`simulate --camera-preroll`",
    "camera_wn_drift": "`CameraConfig.wn_drift`",
    "residual_deg": "`plan --residual-deg`", "robust_wn": "`plan --robust-wn`", "export_period": "`plan --export-period`", "path_time": "path file `t`",
    "path_position": "path file `x, y, z`", "path_samples": "path file rows",
    "path_step": "path file `t` (its median step)",
    "prediction_samples": "`predict`: the path's uniform grid and the settling after it",
    "waypoints": "task file `[[waypoints]]`",
}


def markdown_table() -> str:
    """The table of :data:`LIMITS` as Markdown (``docs/inputs.md``; a test keeps them equal)."""
    rows = ["| quantity | given as | range | unit |", "|---|---|---|---|"]
    for k, lim in LIMITS.items():
        rows.append(f"| {lim.name} | {WHERE.get(k, k)} | {lim.interval()} | {lim.unit} |")
    return "\n".join(rows)
