"""The ``shaped`` controller's reference: zero-vibration input shaping of the trajectory
generator, for tight spill limits where the reactive controller cannot stop (docs/controller.md).

Why the reactive controller does not stop at 7 deg (thesis Fig. 5.19): its trajectory generator
plans time-optimal bang-bang braking at the full task acceleration from the *actual* state
every cycle, while the spill constraint bounds only the free response after the next sample.
When braking should start the liquid is swung forward and the constraint lets through a
fraction of the planned deceleration; the replanned deceleration ``v^2 / (2 d)`` grows, the robot
overshoots, and the corrections (full-acceleration pulses admitted only in some phases of the
slosh) keep the liquid at the limit and the robot hunting around the goal.

The shaped reference instead plans a motion the liquid can follow and leaves it calm:

1. a *nominal* straight-line motion from rest to the target, time-optimal with the horizontal
   acceleration capped at :math:`a_h = g \\tan(\\alpha_{lim}) / k_s` (the trajectory generator run
   on its own output, so it is open loop and exactly phase-synchronised);
2. a ZV shaper at the liquid's damped frequency (two impulses half a damped period apart):

   .. math::
       \\omega_d = \\omega_n \\sqrt{1 - \\xi^2},\\quad K = e^{-\\xi\\pi/\\sqrt{1-\\xi^2}},\\quad
       A_1 = \\frac{1}{1+K},\\ A_2 = \\frac{K}{1+K},\\quad D = \\mathrm{round}\\left(\\frac{\\pi}{\\omega_d T_s}\\right)

       x_{ref,k} = A_1 x_{n,k} + A_2 x_{n,k-D}\\ \\text{(and the same for the velocity)},

   whose every acceleration step excites the pendulum and then cancels it half a period later,
   so the liquid follows the quasi-static angle :math:`\\arctan(a_h / g)` and is at rest when the
   reference stops;
3. a *tail*: once the shaped reference has reached the target, the trajectory generator from the
   actual state (as the reactive controller), with the horizontal acceleration capped at
   :math:`g \\tan(\\alpha_{lim}) / k_{tail}` per axis over :math:`\\sqrt 2`, removes what the QCQP
   did not track.

The QCQP with its spill constraint runs unchanged every cycle, as the last safety layer.
Shaping costs about half a sloshing period of motion time, so it is used only when it is
needed: when the unshaped time-optimal motion's predicted peak
:math:`\\arctan(2 a_{h,max} / (g - a_z))` (linear pendulum, a step of the plan's horizontal
acceleration) exceeds :math:`\\rho\\,\\alpha_{lim}`; otherwise the reference is the reactive
controller's, unchanged.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import ParameterError, check_positive
from slosh_toolkit.control.otg import OTG

__all__ = ["ShapingConfig", "zv_shaper", "predicted_peak", "nominal_limits", "ShapedReference", "MODES"]

MODES = ("reactive", "shaped")
AT_REST = 1e-6  # [m, m/s] the start counts as at rest, the shaped reference as arrived, below this
MOVING = 1e-6  # relative: an axis moves when its displacement exceeds this times the largest


@dataclass(frozen=True)
class ShapingConfig:
    """Parameters of the shaped reference.

    Attributes
    ----------
    rho : float
        [-] shape when the predicted unshaped peak exceeds ``rho * alpha_lim`` (>= 1).
    k_s : float
        [-] margin of the nominal motion's horizontal acceleration ``g tan(alpha_lim) / k_s``
        (>= 1; it covers the vertical acceleration, the pendulum's nonlinearity and sampling).
    k_tail : float
        [-] margin of the tail's horizontal acceleration ``g tan(alpha_lim) / k_tail`` (>= 1).
    max_delay : int
        [samples] longest shaper delay (the ring buffer of the C implementation).
    """

    rho: float = 1.2
    k_s: float = 1.15
    k_tail: float = 2.0
    max_delay: int = 255

    def __post_init__(self) -> None:
        for name in ("rho", "k_s", "k_tail"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 1.0):
                raise ParameterError(f"shaping {name} must be a finite number >= 1, got {v!r}")
        if not (isinstance(self.max_delay, int) and 1 <= self.max_delay <= 4096):
            raise ParameterError(f"shaping max_delay must be 1..4096 samples, got {self.max_delay!r}")

    def vector(self) -> np.ndarray:
        """``[rho, k_s, k_tail, max_delay]`` (the C configuration)."""
        return np.array([self.rho, self.k_s, self.k_tail, float(self.max_delay)])


def zv_shaper(wn: float, xi: float, Ts: float) -> tuple[int, float, float]:
    """The ZV shaper ``(D [samples], A1, A2)`` at the damped frequency, delay rounded to whole
    samples of ``Ts`` [s] (see the module notes)."""
    check_positive("wn", wn, "rad/s")
    check_positive("Ts", Ts, "s")
    if not 0 <= xi < 1:
        raise ParameterError(f"xi must be in [0, 1), got {xi!r}")
    s = math.sqrt(1.0 - xi * xi)
    K = math.exp(-xi * math.pi / s)
    D = int(round(math.pi / (wn * s * Ts)))
    return max(D, 1), 1.0 / (1.0 + K), K / (1.0 + K)


def predicted_peak(x0, x_target, a_max, g: float) -> float:
    """Peak angle [rad] the linear pendulum reaches under the first acceleration step of the
    unshaped, phase-synchronised time-optimal motion from rest at ``x0`` to ``x_target`` (4,):
    ``atan2(2 a_h, g - a_z)`` with ``a_h`` and ``a_z`` the plan's horizontal and vertical
    accelerations [m/s^2]."""
    d = np.asarray(x_target, float) - np.asarray(x0, float)
    dn = np.abs(d)
    if np.max(dn) <= 0:
        return 0.0
    moving = dn > MOVING * np.max(dn)
    s = float(np.min(np.asarray(a_max, float)[moving] / dn[moving]))
    return math.atan2(2.0 * s * math.hypot(d[0], d[1]), g - s * dn[2])


def nominal_limits(x0, x_target, a_max, a_h: float) -> np.ndarray:
    """Per-axis acceleration limits (4,) whose phase-synchronised scaling caps the straight
    line's horizontal acceleration at ``a_h``: ``min(a_max_i, a_h |d_i| / d_h)`` for x and y
    (axes that do not move keep ``a_max``)."""
    d = np.asarray(x_target, float) - np.asarray(x0, float)
    dn = np.abs(d)
    lim = np.asarray(a_max, float).copy()
    dh = math.hypot(d[0], d[1])
    big = np.max(dn) if np.max(dn) > 0 else 1.0
    for i in (0, 1):
        if dh > 0 and dn[i] > MOVING * big:
            lim[i] = min(lim[i], a_h * dn[i] / dh)
    return lim


class ShapedReference:
    """The reference of the ``shaped`` controller (see the module notes).

    Parameters
    ----------
    Ts : float
        QCQP period [s].
    xd_max, xdd_max : sequence of 4 float
        Task speed [m/s, rad/s] and acceleration [m/s^2, rad/s^2] limits.
    alpha_lim : float
        Sloshing limit [rad] or ``inf``.
    wn, xi, g : float
        Liquid model [rad/s], [-], [m/s^2].
    x_target : (4,) array
    cfg : ShapingConfig
    phase : bool
        Phase synchronisation of the trajectory generators.
    moving_start : str
        What a start that is not at rest plans: ``reactive``, the reactive reference (a task's
        leg, whose start is at rest within the stop rule's speed); ``tail``, where the limit
        is tight, the tail's liquid-capped trajectory generation from the actual state (a new
        target while moving, :mod:`slosh_toolkit.control.events`).

    Attributes ``mode`` (``reactive``/``shaped``, decided at the first update) and ``tail``
    (the shaped reference has arrived) describe the state.
    """

    def __init__(self, Ts, xd_max, xdd_max, alpha_lim, wn, xi, g, x_target, cfg: ShapingConfig = ShapingConfig(),
                 phase: bool = True, moving_start: str = "reactive") -> None:
        if moving_start not in ("reactive", "tail"):
            raise ParameterError(f"moving_start must be reactive or tail, got {moving_start!r}")
        self.moving_start = moving_start
        self.Ts, self.alpha_lim, self.g, self.cfg = Ts, alpha_lim, g, cfg
        self.xd_max = np.asarray(xd_max, float)
        self.xdd_max = np.asarray(xdd_max, float)
        self.x_target = np.asarray(x_target, float)
        self.phase = phase
        self.D, self.A1, self.A2 = zv_shaper(wn, xi, Ts)
        if self.D > cfg.max_delay:
            raise ParameterError(f"the shaper's delay ({self.D} samples of {Ts:g} s) exceeds max_delay "
                                 f"({cfg.max_delay}): wn = {wn:g} rad/s is too low for this period")
        self.otg = OTG(Ts, self.xd_max, self.xdd_max, phase=phase)  # the reactive generator
        self.mode: str | None = None
        self.tail = False
        self.predicted_peak = math.nan
        # the reactive reference whatever the rule says (the controller's model found it at least as
        # fast and within the limit: ShapedController's mode_oracle; slosh_ref_keep_reactive)
        self.keep_reactive = False

    def _tan_lim(self) -> float:
        return math.tan(self.alpha_lim) if math.isfinite(self.alpha_lim) and self.alpha_lim < math.pi / 2 else math.inf

    def _start(self, x4: np.ndarray, v4: np.ndarray) -> None:
        self.predicted_peak = predicted_peak(x4, self.x_target, self.xdd_max, self.g)
        at_rest = float(np.max(np.abs(v4))) <= AT_REST
        tl = self._tan_lim()
        tight = math.isfinite(tl) and self.predicted_peak > self.cfg.rho * self.alpha_lim
        if self.keep_reactive or not (tight and (at_rest or self.moving_start == "tail")):
            self.mode = "reactive"
            return
        self.mode = "shaped"
        a_tail = self.xdd_max.copy()
        a_tail[:2] = np.minimum(a_tail[:2], self.g * tl / self.cfg.k_tail / math.sqrt(2.0))
        self.otg_tail = OTG(self.Ts, self.xd_max, a_tail, phase=self.phase)
        if not at_rest:  # a new target while moving: the tail from the actual state
            self.tail = True
            return
        a_h = self.g * tl / self.cfg.k_s
        self.otg_nominal = OTG(self.Ts, self.xd_max, nominal_limits(x4, self.x_target, self.xdd_max, a_h),
                               phase=self.phase)
        self._xs, self._vs = x4.copy(), np.zeros(4)
        self._buf = deque([(x4.copy(), np.zeros(4))] * (self.D + 1), maxlen=self.D + 1)

    def update(self, x4, v4) -> tuple[np.ndarray, np.ndarray]:
        """The reference ``(x_ref, xd_ref)`` (4,) at the next sample from the task state ``(x4, v4)``."""
        x4 = np.asarray(x4, float)
        v4 = np.asarray(v4, float)
        if self.mode is None:
            self._start(x4, v4)
        if self.mode == "reactive":
            r = self.otg.update(x4, v4, self.x_target)
            return r.position, r.velocity
        if not self.tail:
            r = self.otg_nominal.update(self._xs, self._vs, self.x_target)
            self._xs, self._vs = r.position, r.velocity
            self._buf.appendleft((r.position, r.velocity))
            (x1, v1), (x2, v2) = self._buf[0], self._buf[self.D]
            xr, vr = self.A1 * x1 + self.A2 * x2, self.A1 * v1 + self.A2 * v2
            if np.max(np.abs(x2 - self.x_target)) > AT_REST or np.max(np.abs(v2)) > AT_REST:
                return xr, vr
            self.tail = True
        r = self.otg_tail.update(x4, v4, self.x_target)
        return r.position, r.velocity
