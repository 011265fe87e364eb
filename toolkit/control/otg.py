"""On-line trajectory generation (thesis Sec. 4.1.1): every cycle, from the current 4-D task
state (x, y, z, oz0) to the target at rest, time-optimal under per-axis velocity and
acceleration limits, all axes synchronised, as the thesis's Reflexxes Type II did.

We use ruckig (Reflexxes' successor, pip package ``ruckig``: a well-kept, fast C++ library,
about 2 us per update here) with infinite jerk, i.e. acceleration-limited, second-order
profiles. Reflexxes Type II synchronised the axes in phase, so that a motion from rest is a
straight segment (thesis Fig. 5.12); ruckig's phase synchronisation is for jerk-limited
profiles only, so we obtain it by scaling the axes' limits in proportion to their remaining
displacement whenever the current velocity is parallel to it (always true from rest). When it
is not (after the controller deviated from the plan), the axes are synchronised in time.

Every update plans afresh from the state it is given (ruckig's ``reset`` first): ruckig would
otherwise continue its previous trajectory whenever the state equals the one it predicted bit for
bit (the shaped reference's nominal generator, fed its own output), whose samples differ from a
fresh plan's in the last bits. Stateless, it is what its C port ``codegen/runtime/slosh_otg.c``
computes, so the Python and the C closed loops stay equal bit for bit (docs/c_engine.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import ParameterError, check_positive

__all__ = ["OTG", "OTGOutput"]

PARALLEL_TOL = 1e-3  # relative: velocity counts as parallel to the displacement below this


@dataclass(frozen=True)
class OTGOutput:
    """The reference at the next sample: position (4,), velocity (4,), acceleration (4,), and
    whether the target is reached (``finished``) and the remaining duration [s]."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    finished: bool
    duration: float
    phase_synchronised: bool


class OTG:
    """Acceleration-limited time-optimal trajectory generator for 4 task coordinates.

    Parameters
    ----------
    Ts : float
        Cycle time [s] (the reference is returned for ``t + Ts``).
    v_max, a_max : sequence of 4 float
        Per-axis speed [m/s, rad/s] and acceleration [m/s^2, rad/s^2] limits.
    phase : bool
        Phase-synchronise (straight lines) when the state allows it.
    sync : bool
        Synchronise the axes in time (False: each axis time-optimal on its own, the MPC's
        vertical axis and ``oz0``; implies ``phase = False``).
    """

    def __init__(self, Ts: float, v_max, a_max, phase: bool = True, sync: bool = True) -> None:
        from ruckig import InputParameter, OutputParameter, Ruckig, Synchronization

        check_positive("OTG cycle time", Ts, "s")
        self.v_max = np.asarray(v_max, dtype=float)
        self.a_max = np.asarray(a_max, dtype=float)
        if self.v_max.shape != (4,) or self.a_max.shape != (4,):
            raise ParameterError(f"OTG limits must have 4 entries, got {self.v_max.shape} and {self.a_max.shape}")
        if not (np.all(self.v_max > 0) and np.all(self.a_max > 0)):
            raise ParameterError("OTG limits must be positive")
        self.Ts = Ts
        self.phase = phase and sync
        self._otg = Ruckig(4, Ts)
        self._inp = InputParameter(4)
        self._out = OutputParameter(4)
        self._inp.synchronization = Synchronization.Time if sync else Synchronization.No
        self._inp.max_jerk = [math.inf] * 4
        self._inp.current_acceleration = [0.0] * 4
        self._inp.target_velocity = [0.0] * 4
        self._inp.target_acceleration = [0.0] * 4

    def _limits(self, x: np.ndarray, v: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        d = target - x
        dn = np.abs(d)
        if not self.phase or np.max(dn) < 1e-12:
            return self.v_max, self.a_max, False
        # velocity parallel to the displacement: v = lam d with lam >= 0
        lam = float(v @ d) / float(d @ d)
        if lam < 0 or np.linalg.norm(v - lam * d) > PARALLEL_TOL * max(np.linalg.norm(v), 1e-9) + 1e-12:
            return self.v_max, self.a_max, False
        moving = dn > 1e-6 * np.max(dn)  # axes that barely move keep their own limits
        sv = np.min(self.v_max[moving] / dn[moving])
        sa = np.min(self.a_max[moving] / dn[moving])
        vl = np.where(moving, sv * dn, self.v_max)
        al = np.where(moving, sa * dn, self.a_max)
        return vl, al, True

    def update(self, x, v, target) -> OTGOutput:
        """Reference at ``t + Ts`` from the state ``(x, v)`` (4,) to ``target`` (4,) at rest."""
        from ruckig import Result, RuckigError

        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        target = np.asarray(target, dtype=float)
        vl, al, phased = self._limits(x, v, target)
        inp = self._inp
        inp.current_position = x.tolist()
        inp.current_velocity = v.tolist()
        inp.target_position = target.tolist()
        res = None
        # attempts: the (scaled) limits; the plain limits in time synchronisation; and, as ruckig's
        # second-order solver fails on rare states, a jerk so large that the profile is the same
        # to within a microsecond of ramp
        attempts = [(vl, al, math.inf)] if phased else []
        attempts += [(self.v_max, self.a_max, math.inf), (self.v_max, self.a_max, 1e4 * float(np.max(self.a_max)))]
        self._otg.reset()  # a plan afresh from (x, v) every call, as slosh_otg (not ruckig's continued plan)
        for i, (vm, am, jm) in enumerate(attempts):
            inp.max_velocity = vm.tolist()
            inp.max_acceleration = am.tolist()
            inp.max_jerk = [jm] * 4
            try:
                res = self._otg.update(inp, self._out)
            except RuckigError:
                res = None
            if res in (Result.Working, Result.Finished):
                phased = phased and i == 0
                break
        if res not in (Result.Working, Result.Finished):
            raise ParameterError(f"trajectory generation failed ({res}) from x = {x}, v = {v} to {target}")
        out = self._out
        return OTGOutput(np.array(out.new_position), np.array(out.new_velocity), np.array(out.new_acceleration),
                         res == Result.Finished, float(out.trajectory.duration), phased)
