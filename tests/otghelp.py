"""Shared by the C trajectory-generator tests: where ruckig's own solver gives up."""

from __future__ import annotations

import math


def ruckig_second_order_fails(x, v, target, Ts, v_max, a_max) -> bool:
    """Whether ruckig's second-order solver (time synchronisation, the axes' own limits) finds
    no trajectory: the case where OTG falls back to a jerk-limited profile."""
    from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

    inp = InputParameter(4)
    inp.synchronization = Synchronization.Time
    inp.max_jerk = [math.inf] * 4
    inp.current_position, inp.current_velocity, inp.target_position = list(x), list(v), list(target)
    inp.max_velocity, inp.max_acceleration = list(v_max), list(a_max)
    try:
        return Ruckig(4, Ts).update(inp, OutputParameter(4)) not in (Result.Working, Result.Finished)
    except RuckigError:
        return True
