"""``slosh simulate --engine c``: the closed loop of :func:`slosh_toolkit.control.simulator.simulate`
run in C (:mod:`slosh_toolkit.codegen.loop_binding`), one C call a motion, and batches of runs.

:func:`simulate_c` takes the simulator's :class:`slosh_toolkit.control.simulator.SimConfig` and
returns its :class:`slosh_toolkit.control.simulator.SimResult` (the same log fields; equal to the
Python engine with the generated C solver to round-off, tests/test_c_engine.py). It runs the
scenarios with the reactive, shaped and MPC controllers, the plant's own liquid or the model's
(model error: ``plant_params``; initial sloshing). What it does not run yet is refused with the
reason (:class:`EngineUnsupported`): task files, on-line events, camera feedback, a QCQP slower
than the plant's period. :func:`simulate_batch` runs many configurations in one process with one
loop memory and no Python work per cycle, and returns their summary rows.
"""

from __future__ import annotations

import math
import time

import numpy as np

from slosh_toolkit.errors import ParameterError

__all__ = ["EngineUnsupported", "unsupported", "simulate_c", "simulate_batch", "ENGINES"]

ENGINES = ("python", "c")


class EngineUnsupported(ParameterError):
    """The C engine does not run this configuration (yet): the message says what and why."""


def unsupported(cfg) -> str | None:
    """Why the C engine cannot run the :class:`SimConfig` ``cfg``, or None."""
    if cfg.task is not None:
        return "task files (--task) run on the Python engine only so far"
    if cfg.events is not None:
        return "on-line events (--events) run on the Python engine only so far"
    if cfg.feedback == "camera":
        return "camera feedback (--feedback camera) runs on the Python engine only so far"
    if abs(cfg.qcqp_period - cfg.Ts) > 1e-12:
        return f"the C loop runs the QCQP every period (qcqp_period = Ts), got {cfg.qcqp_period:g} and {cfg.Ts:g} s"
    return None


def _loop(robot):
    from slosh_toolkit.codegen.loop_binding import CLoop, cached_loop

    key = id(robot)
    if key not in _LOOPS:
        _LOOPS[key] = CLoop(cached_loop(robot), getattr(robot, "n_joints", 6))
    return _LOOPS[key]


_LOOPS: dict = {}


def simulate_c(cfg, params=None, robot=None, plant_params=None):
    """The run of ``cfg`` (:class:`slosh_toolkit.control.simulator.SimConfig`) in C; arguments as
    :func:`slosh_toolkit.control.simulator.simulate` (the liquid ``params``, the ``robot``, the plant's
    liquid ``plant_params``). Raises :class:`EngineUnsupported` for what it does not run."""
    from slosh_toolkit.control.mpc import MPCConfig, axis_problem
    from slosh_toolkit.control.mpc_controller import mpc_qcqp
    from slosh_toolkit.control.simulator import sim_result
    from slosh_toolkit.liquid.pendulum import rest_state
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import scenario_liquid

    why = unsupported(cfg)
    if why is not None:
        raise EngineUnsupported(f"the C engine cannot run this: {why} (use --engine python)")
    robot = robot or _default_robot()
    sc, params = scenario_liquid(cfg.scenario, cfg.container, cfg.param_set, params)
    x_target = np.asarray(sc.target_pose(robot), float)
    cc = cfg.controller_config()
    qc = cc.qcqp
    mpc_cfg = mpc_model = None
    if cfg.controller == "mpc":
        m = MPCConfig()
        qc = mpc_qcqp(qc, m)
        mpc_cfg, mpc_model = m.c_vector(), axis_problem(params.wn, params.xi, params.L, m).c_model()
    feedback = cfg.feedback
    if feedback == "model" and plant_params is None and not cfg.initial_alpha_deg:
        feedback = "plant"  # the model's prediction is the plant's own state (make_feedback)
    p0 = rest_state() + np.array([math.radians(cfg.initial_alpha_deg), 0.0, 0.0, 0.0])
    q0 = sc.q0_array()
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1
    t_wall = time.perf_counter()
    r = _loop(robot).run(qc.vector(), params.vector(), (plant_params or params).vector(), x_target, q0,
                         np.zeros(q0.size), p0, rest_state(), cfg.Ts, 0.0, max(cfg.free_after, cfg.Ts), n_max,
                         cfg.controller, feedback, cc.phase_sync, cc.shaping.vector(), mpc_cfg, mpc_model)
    wall = time.perf_counter() - t_wall
    rec = {k: np.array(r[k]) for k in ("t", "q", "qd", "qdd", "x", "p", "solve_us", "xref", "a_demand", "a", "spill")}
    rec["status"] = np.asarray(r["status"], int)
    rec["liquid_seen"] = np.array(r["seen"])
    res = sim_result(cfg, rec, params, x_target)
    res.attrs.update({"wall_time_s": wall, "mode": r["mode"] or "reactive", "plant_prm": (plant_params or params).vector(),
                      "engine": "c"})
    if cfg.controller == "mpc":
        ms = np.asarray(r["ref_us"], float) * 1e-3
        res.attrs["mpc_solve_ms"] = {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                                     "max": float(np.max(ms)), "periods": int(ms.size)}
        res.attrs["mpc_failures"] = r["mpc_failures"]
    return res


def _default_robot():
    from slosh_toolkit.robots.irb140 import IRB140

    if "irb140" not in _ROBOTS:
        _ROBOTS["irb140"] = IRB140()
    return _ROBOTS["irb140"]


_ROBOTS: dict = {}


def simulate_batch(cfgs, params=None, plant_params=None, keep_logs: bool = False, progress: bool = False) -> list:
    """Run every :class:`SimConfig` of ``cfgs`` in C; ``params`` and ``plant_params`` are None, one
    liquid for all, or one per configuration. Returns their summary rows
    (:meth:`SimResult.summary` with ``wall_time_s``), or the :class:`SimResult` themselves with
    ``keep_logs``."""
    from tqdm import tqdm

    cfgs = list(cfgs)

    def each(v):
        return v if isinstance(v, (list, tuple)) else [v] * len(cfgs)

    ps, pps = each(params), each(plant_params)
    if len(ps) != len(cfgs) or len(pps) != len(cfgs):
        raise ParameterError(f"simulate_batch needs one liquid per configuration ({len(cfgs)}), got {len(ps)} and "
                             f"{len(pps)}")
    out = []
    for c, p, pp in tqdm(list(zip(cfgs, ps, pps)), disable=not progress, leave=False, unit="run"):
        res = simulate_c(c, p, plant_params=pp)
        out.append(res if keep_logs else {**res.summary(), "wall_time_s": res.attrs["wall_time_s"]})
    return out
