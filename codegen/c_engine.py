"""``slosh simulate --engine c``: the closed loop of :func:`slosh_toolkit.control.simulator.simulate`
run in C (:mod:`slosh_toolkit.codegen.loop_binding`), one C call a motion, and batches of runs.

:func:`simulate_c` takes the simulator's :class:`slosh_toolkit.control.simulator.SimConfig` and
returns its :class:`slosh_toolkit.control.simulator.SimResult` (the same log fields; equal to the
Python engine with the generated C solver bit for bit, tests/test_c_engine.py). It runs the
scenarios and task files (any robot: one library per robot's kinematics), with the reactive,
shaped and MPC controllers, the plant's own liquid or the model's (model error: ``plant_params``;
initial sloshing), and on-line events (the loop split at their cycles: Python delivers them as
the simulator does, and each segment goes on from the last). What it does not run is refused
with the reason (:class:`EngineUnsupported`): a QCQP slower than the plant's period. Camera
feedback runs the generated C filter on the frames :meth:`slosh_toolkit.control.feedback.CameraFrames.
schedule` draws (the Python engine's, with the C solver and its C filter, bit for bit). :func:`simulate_batch` runs many configurations in one process with one
loop memory and no Python work per cycle, and returns their summary rows.
"""

from __future__ import annotations

import math
import time

import numpy as np

from slosh_toolkit.errors import ParameterError

__all__ = ["EngineUnsupported", "unsupported", "simulate_c", "simulate_batch", "simulate_python_c", "simulate_python",
           "keep_reactive", "keep_reactive_vec", "shaped_mode_oracle", "ENGINES", "SWEEP_SIMULATORS"]

ENGINES = ("python", "c")


class EngineUnsupported(ParameterError):
    """The C engine does not run this configuration (yet): the message says what and why."""


def unsupported(cfg) -> str | None:
    """Why the C engine cannot run the :class:`SimConfig` ``cfg``, or None."""
    if abs(cfg.qcqp_period - cfg.Ts) > 1e-12:
        return f"the C loop runs the QCQP every period (qcqp_period = Ts), got {cfg.qcqp_period:g} and {cfg.Ts:g} s"
    return None


_LOOPS: dict = {}
_KEYS: dict = {}  # id(robot) -> (robot, its loop's key): the robot is held, so its id is not reused


def _loop(robot):
    """The :class:`CLoop` of ``robot``'s library (one per robot's kinematics, kept for the process)."""
    import hashlib

    from slosh_toolkit.codegen import loop_binding
    from slosh_toolkit.errors import RuntimeFailure

    held = _KEYS.get(id(robot))
    if held is None or held[0] is not robot:  # the kinematics' digest once per robot object (0.3 ms)
        held = (robot, (getattr(robot, "name", "robot"),
                        hashlib.sha1(robot.task_state.serialize().encode()).hexdigest()))
        if len(_KEYS) >= 8:  # a task run builds its robot anew: keep only the recent ones
            _KEYS.clear()
        _KEYS[id(robot)] = held
    key = held[1]
    if key not in _LOOPS:
        shared = loop_binding.cached_loop(robot)
        try:
            _LOOPS[key] = loop_binding.CLoop(shared, getattr(robot, "n_joints", 6))
        except OSError as e:
            raise RuntimeFailure(f"the C engine's library {shared.name} does not load: {e}") from e
    return _LOOPS[key]


def _controller(cfg, ccfg, params) -> dict:
    """The loop's controller arguments of a run: the QCQP vector of ``ccfg`` (:func:`_mpc_config`'s:
    the MPC's task boxes with the MPC), the MPC's vectors, the reference's settings."""
    from slosh_toolkit.control.mpc import MPCConfig, axis_problem

    mpc_cfg, mpc_model = None, None
    if cfg.controller == "mpc":
        m = MPCConfig()
        mpc_cfg, mpc_model = m.c_vector(), axis_problem(params.wn, params.xi, params.L, m).c_model()
    return {"cfg_vec": ccfg.qcqp.vector(), "prm": params.vector(), "controller": cfg.controller, "phase": ccfg.phase_sync,
            "shaping": ccfg.shaping.vector(), "mpc_cfg": mpc_cfg, "mpc_model": mpc_model}


ORACLE_T_MAX = 20.0  # s: the longest motion the oracle simulates
ORACLE_HOLD = 0.2  # s at rest that end an oracle's run
ORACLE_TOL_DEG = 0.05  # deg: the reactive motion must stay this close to the limit


def keep_reactive(robot, params, ccfg, x_target, q, qd, dp) -> bool:
    """Whether the shaped controller should take the reactive reference from the joint state
    ``(q, qd)`` with the liquid deviation ``dp``: its model (``params``, the plant's own liquid)
    simulated in C with both references, the reactive motion stops, stays within the limit
    (+0.05 deg) and arrives no later than the shaped one (where the shaping rule would shape).
    ``ccfg``: the controller's :class:`slosh_toolkit.control.controller.ControllerConfig`. False where
    the C engine cannot be built here (the rule decides)."""
    return keep_reactive_vec(robot, params, ccfg.qcqp.vector(), ccfg.qcqp.alpha_lim, ccfg.qcqp_period,
                             ccfg.phase_sync, ccfg.shaping.vector(), x_target, q, qd, dp)


def keep_reactive_vec(robot, params, cfg_vec, alpha_lim: float, Ts: float, phase: bool, shaping, x_target, q, qd,
                      dp) -> bool:
    """:func:`keep_reactive` on the configuration vectors (the QCQP's ``cfg_vec``, its limit
    ``alpha_lim`` [rad] and period ``Ts`` [s], the shaping vector): the HIL session's form."""
    from slosh_toolkit.codegen.build import BuildError
    from slosh_toolkit.control.simulator import motion_time
    from slosh_toolkit.errors import RuntimeFailure
    from slosh_toolkit.liquid.pendulum import sloshing_angle

    try:
        loop = _loop(robot)
    except (BuildError, RuntimeFailure):
        return False
    d = np.asarray(dp, float)
    base = {"cfg_vec": np.asarray(cfg_vec, float), "prm": params.vector(), "plant_prm": params.vector(),
            "target": np.asarray(x_target, float), "q0": np.asarray(q, float), "qd0": np.asarray(qd, float),
            "p0": np.array([d[0] + math.pi / 2, d[1], d[2], d[3]]), "model_p0": np.array([math.pi / 2, 0, 0, 0.0]),
            "Ts": Ts, "t0": 0.0, "hold": ORACLE_HOLD, "n_max": int(math.ceil(ORACLE_T_MAX / Ts)) + 1,
            "feedback": "plant", "phase": bool(phase), "shaping": np.asarray(shaping, float)}
    r = loop.run(controller="shaped", **base)
    if r["mode"] != "shaped":
        return False  # the rule takes the reactive reference anyway
    t_shaped = motion_time(r["t"], r["x"], base["target"])  # (the records are reused by the next run)
    if math.isfinite(t_shaped):  # the reactive motion only as long as it could still be the faster one
        base["n_max"] = min(base["n_max"], int(math.ceil((t_shaped + ORACLE_HOLD) / Ts)) + 2)
    r = loop.run(controller="reactive", **base)
    t_reactive = motion_time(r["t"], r["x"], base["target"])
    peak = float(np.max(sloshing_angle(r["p"][:, 0], r["p"][:, 2])))
    lim = alpha_lim
    return bool(math.isfinite(t_reactive) and peak <= lim + math.radians(ORACLE_TOL_DEG) and t_reactive <= t_shaped)


def shaped_mode_oracle(ctrl, q, qd, dp) -> bool:
    """The shaped controller's ``mode_oracle`` (:class:`slosh_toolkit.control.controller.ShapedController`):
    :func:`keep_reactive` on its model, target and configuration."""
    return keep_reactive(ctrl.robot, ctrl.params, ctrl.cfg, ctrl.x_target, q, qd, dp)


def _seen0(feedback: str, p0, model_p0) -> np.ndarray:
    p = np.asarray(model_p0 if feedback == "model" else p0, float)
    return np.array([p[0] - math.pi / 2, p[1], p[2], p[3]])


def _feedback(cfg, plant_params) -> str:
    """The liquid the controller sees (:func:`slosh_toolkit.control.simulator.make_feedback`)."""
    if cfg.feedback == "model" and plant_params is None and not cfg.initial_alpha_deg:
        return "plant"  # the model's prediction is the plant's own state
    return cfg.feedback


def _camera(cfg, params, legs: int = 1):
    """The :class:`slosh_toolkit.codegen.loop_binding.CameraRun` of a run with camera feedback over
    ``legs`` legs (None without): the filter of :func:`slosh_toolkit.control.feedback.camera_estimator`,
    the frames of the whole run."""
    if cfg.feedback != "camera":
        return None
    from slosh_toolkit.codegen.est_generator import setup_vector
    from slosh_toolkit.codegen.loop_binding import CameraRun
    from slosh_toolkit.control.controller import WN_ADAPT_RANGE
    from slosh_toolkit.control.feedback import CameraFrames, camera_estimator

    cam = cfg.camera
    frames = CameraFrames(cam, cfg.Ts)
    pre = int(round(cam.preroll / cfg.Ts)) if cam.preroll > 0.0 else 0
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1
    ks, noise = frames.schedule(pre + legs * n_max)
    return CameraRun(setup_vector(camera_estimator(params, cfg.Ts, cam)), cam.kappa, cam.adapt_wn, WN_ADAPT_RANGE,
                     pre, frames.latency_periods, ks, noise)


class _EventTarget:
    """The controller's side of :meth:`slosh_toolkit.control.events.EventSchedule.deliver` for the C
    loop: what the Python controller's ``retarget`` and ``stop`` would set (the target, and for a
    stop the braking's limits: :meth:`slosh_toolkit.control.controller.ReactiveController.stop`),
    for the next segment of the loop to start from."""

    def __init__(self, robot, ccfg, params, x_target) -> None:
        from slosh_toolkit.control.events import braking_acceleration

        self.robot, self.xdd_max = robot, np.asarray(ccfg.qcqp.xdd_max, float)
        self.a_h = braking_acceleration(ccfg.qcqp.alpha_lim, params.g, ccfg.shaping.k_tail)
        self.x_target = np.asarray(x_target, float)
        self.start, self.brake = "fresh", None

    def retarget(self, goal) -> None:
        self.x_target, self.start, self.brake = np.asarray(goal, float).copy(), "retarget", None

    def stop(self, q, qd) -> np.ndarray:
        from slosh_toolkit.control.events import stop_goal, task_state

        x4, v4 = task_state(self.robot, q, qd, float(self.x_target[3]))
        self.x_target, self.brake = stop_goal(x4, v4, self.xdd_max, self.a_h)
        self.start = "brake"
        return self.x_target.copy()


def _event_cycle(schedule, t0: float, Ts: float, k: int, n_max: int) -> int:
    """The first cycle from ``k`` (before ``n_max``) at which an event of ``schedule`` not yet
    delivered is due (``at <= t0 + k Ts + 1e-9``, as :meth:`EventSchedule.due`), else ``n_max``."""
    at = None if schedule is None else schedule.next_at()
    if at is None:
        return n_max
    k = max(k, int(math.floor((at - 1e-9 - t0) / Ts)) - 1)
    while k < n_max and not at <= t0 + k * Ts + 1e-9:
        k += 1
    return min(k, n_max)


def _run_leg(loop, robot, params, ccfg, schedule, x_target, q, qd, p, mp, *, cfg, t0, hold, n_max, fb, camera, ctl,
             plant_prm, oracle: bool):
    """One motion (a task's leg) in C, split at the cycles where on-line events are due: the events
    delivered in Python as the simulator delivers them (:meth:`EventSchedule.deliver` to
    :class:`_EventTarget`), each segment a loop call that goes on from the last (the state, the
    filter, the MPC). Returns (the records, the last loop run, the final target, the mode)."""
    ev = _EventTarget(robot, ccfg, params, x_target)
    parts, k, mode, r = [], 0, None, None
    back_off, wn = 0.0, float(params.wn)
    while True:
        k_end = _event_cycle(schedule, t0, cfg.Ts, k, n_max)
        if k_end == k:  # events due now, before this cycle's step (run_loop)
            x_pose = np.asarray(robot.task_state(q, qd)[0], float).ravel()
            schedule.deliver(t0 + k * cfg.Ts, ev, q, qd, x_pose)
            continue
        shaped_ref = ev.start != "brake"
        keep = oracle and k == 0 and shaped_ref and keep_reactive(robot, params, ccfg, ev.x_target, q, qd,
                                                                    _seen0(fb, p, mp))
        lim0 = ccfg.qcqp.alpha_lim
        r = loop.run(plant_prm=plant_prm, target=ev.x_target, q0=q, qd0=qd, p0=p, model_p0=mp, Ts=cfg.Ts, t0=t0,
                     hold=hold, n_max=k_end, k0=k, feedback=fb, keep_reactive=keep, camera=camera,
                     ref_start=ev.start, ref_lim=lim0 - back_off if back_off > 0.0 and lim0 - back_off > 0.0 else lim0,
                     ref_wn=wn, brake_xdd=ev.brake, **ctl)
        parts.append(_records(r))
        if shaped_ref or mode is None:
            mode = r["mode"]
        q, qd, p, mp = r["q_end"], r["qd_end"], r["p_end"], r["model_p_end"]
        back_off, wn, k = r["back_off"], r["wn"], r["n"]
        if r["stopped"] or k >= n_max:
            break
    rec = parts[0] if len(parts) == 1 else {key: np.concatenate([pt[key] for pt in parts]) for key in parts[0]}
    return rec, r, ev.x_target, mode


def _records(r) -> dict:
    rec = {k: np.array(r[k]) for k in ("t", "q", "qd", "qdd", "x", "p", "solve_us", "xref", "a_demand", "a", "spill")}
    rec["status"] = np.asarray(r["status"], int)
    rec["liquid_seen"] = np.array(r["seen"])
    rec["ref_us"] = np.array(r["ref_us"])
    return rec


def _mpc_metrics(res, cfg, rec, failures) -> None:
    if cfg.controller == "mpc":
        ms = np.asarray(rec, float) * 1e-3
        res.attrs["mpc_solve_ms"] = {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                                     "max": float(np.max(ms)), "periods": int(ms.size)}
        res.attrs["mpc_failures"] = int(failures)


def simulate_c(cfg, params=None, robot=None, plant_params=None):
    """The run of ``cfg`` (:class:`slosh_toolkit.control.simulator.SimConfig`) in C; arguments as
    :func:`slosh_toolkit.control.simulator.simulate` (the liquid ``params``, the ``robot``, the plant's
    liquid ``plant_params``). Raises :class:`EngineUnsupported` for what it does not run."""
    from slosh_toolkit.control.simulator import add_event_metrics, sim_result
    from slosh_toolkit.liquid.pendulum import rest_state
    from slosh_toolkit.robots.scenarios import scenario_liquid

    why = unsupported(cfg)
    if why is not None:
        raise EngineUnsupported(f"the C engine cannot run this: {why} (use --engine python)")
    if cfg.task is not None:
        from slosh_toolkit.robots.task import load_task

        return _simulate_task(cfg, load_task(cfg.task), params, plant_params)
    robot = robot or _default_robot()
    sc, params = scenario_liquid(cfg.scenario, cfg.container, cfg.param_set, params)
    x_target = np.asarray(sc.target_pose(robot), float)
    p0 = rest_state() + np.array([math.radians(cfg.initial_alpha_deg), 0.0, 0.0, 0.0])
    q0 = sc.q0_array()
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1
    loop = _loop(robot)  # built or found in the cache once per process (outside the run's time)
    ccfg, fb = _mpc_config(cfg, cfg.controller_config()), _feedback(cfg, plant_params)
    ctl = _controller(cfg, ccfg, params)
    schedule = _schedule(cfg, robot, q0)
    t_wall = time.perf_counter()
    rec, r, x_target, mode = _run_leg(loop, robot, params, ccfg, schedule, x_target, q0,
                                      np.zeros(q0.size), p0, rest_state(), cfg=cfg, t0=0.0,
                                      hold=max(cfg.free_after, cfg.Ts), n_max=n_max, fb=fb,
                                      camera=_camera(cfg, params), ctl=ctl, plant_prm=(plant_params or params).vector(),
                                      oracle=cfg.controller == "shaped" and fb == "plant")
    wall = time.perf_counter() - t_wall
    res = sim_result(cfg, rec, params, x_target)
    res.attrs.update({"wall_time_s": wall, "mode": mode or "reactive", "engine": "c",
                      "plant_prm": (plant_params or params).vector()})
    add_event_metrics(res, schedule)
    _mpc_metrics(res, cfg, rec["ref_us"], r["mpc_failures"])
    return res


def _schedule(cfg, robot, q_start):
    """The run's events (:func:`slosh_toolkit.control.simulator.event_schedule`), delivered in Python."""
    from slosh_toolkit.control.simulator import event_schedule

    return event_schedule(cfg, robot, q_start)


def _mpc_config(cfg, ccfg):
    """The controller configuration of the C loop and of the events: the MPC's task boxes with the
    MPC (:class:`slosh_toolkit.control.mpc_controller.MPCController`)."""
    if cfg.controller != "mpc":
        return ccfg
    from dataclasses import replace

    from slosh_toolkit.control.mpc import MPCConfig
    from slosh_toolkit.control.mpc_controller import mpc_qcqp

    return replace(ccfg, qcqp=mpc_qcqp(ccfg.qcqp, MPCConfig()))


def _simulate_task(cfg, task, params, plant_params):
    """A task's legs in C (:func:`slosh_toolkit.control.task_run.simulate_task`): one loop call a leg,
    the plant's and the model's liquid carried over."""
    from slosh_toolkit.control.simulator import add_event_metrics, sim_result
    from slosh_toolkit.control.task_run import take_leg, task_controller_config
    from slosh_toolkit.liquid.pendulum import rest_state

    robot = task.robot_model()
    Q = task.joint_waypoints()
    params = params if params is not None else task.params()
    ccfg = _mpc_config(cfg, task_controller_config(task, robot, cfg))
    ctl = _controller(cfg, ccfg, params)
    loop = _loop(robot)
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1  # per leg
    q, qd = np.asarray(Q[0], float), np.zeros(len(Q[0]))
    p, mp = rest_state() + np.array([math.radians(cfg.initial_alpha_deg), 0.0, 0.0, 0.0]), rest_state()
    parts, arrivals, t0, r = [], [0.0], 0.0, None
    camera = _camera(cfg, params, len(Q) - 1)  # one filter and camera over the legs
    schedule = _schedule(cfg, robot, Q[0])
    x_final = robot.fk_np(Q[-1])
    fb = _feedback(cfg, plant_params)
    t_wall = time.perf_counter()
    for k in range(1, len(Q)):
        last = k == len(Q) - 1
        hold = max(cfg.free_after, cfg.Ts) if last else max(task.waypoints[k].dwell, cfg.Ts)
        fired = 0 if schedule is None else len(schedule.fired)
        rec, r, x_target, mode = _run_leg(loop, robot, params, ccfg, schedule, robot.fk_np(Q[k])[:4], q, qd, p, mp,
                                          cfg=cfg, t0=t0, hold=hold, n_max=n_max, fb=fb, camera=camera, ctl=ctl,
                                          plant_prm=(plant_params or params).vector(),
                                          oracle=cfg.controller == "shaped" and fb == "plant")
        if schedule is not None and len(schedule.fired) > fired:  # the leg's goal changed on-line (task_run)
            last = last or schedule.fired[-1][0].kind == "stop"  # a stop ends the task
            if last:
                x_final = np.r_[x_target, x_final[4:]]
        dt, done = take_leg(parts, arrivals, rec, n_max, last, x_target, cfg.Ts)
        t0 += dt
        q, qd, p, mp = r["q_end"], r["qd_end"], r["p_end"], r["model_p_end"]
        if done:
            break
    merged = {key: np.concatenate([pt[key] for pt in parts]) for key in parts[0]}
    res = sim_result(cfg, merged, params, x_final)
    arrivals += [math.nan] * (len(Q) - len(arrivals))
    res.attrs.update({"wall_time_s": time.perf_counter() - t_wall, "mode": mode or "reactive", "engine": "c",
                      "plant_prm": (plant_params or params).vector(), "robot": getattr(robot, "name", "robot"),
                      "tool": np.asarray(robot.tool), "waypoint_positions": np.array([robot.fk_np(q_)[:3] for q_ in Q]),
                      "waypoint_times": np.asarray(arrivals), "task": task.name, "n_joints": robot.n_joints})
    add_event_metrics(res, schedule)
    _mpc_metrics(res, cfg, parts[-1]["ref_us"], r["mpc_failures"])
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


def simulate_python_c(cfg, params=None, plant_params=None):
    """The Python engine with the generated C solver (and the C MPC's axis solvers, the shaped
    controller's mode oracle): the reference the C engine equals."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import simulate

    return simulate(cfg, params=params, plant_params=plant_params, controller_factory=c_controller_factory())


def simulate_python(cfg, params=None, plant_params=None):
    """The Python engine with the Python solver ``cfg.solver`` and the shaped controller's mode
    oracle (:func:`shaped_mode_oracle`)."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import simulate

    return simulate(cfg, params=params, plant_params=plant_params, controller_factory=c_controller_factory(None))


#: The simulators a sweep's workers run (:func:`slosh_toolkit.sweeps.jobs.run_one`): the C engine, the
#: Python engine with the generated C solver, and with a Python solver (each with the mode oracle).
SWEEP_SIMULATORS = {"c": simulate_c, "python-c": simulate_python_c, "python": simulate_python}
