"""A task's closed loop: the robot drives its container through the waypoints, stopping at each.

Each leg (waypoint k-1 to waypoint k) is one point-to-point motion of the controller (a new
target, the liquid's state carried over): it ends when the container has stayed within 1 mm of
the waypoint, at rest, for the waypoint's ``dwell`` (at least one cycle), and after the last one
for the free sloshing time of a run (:data:`slosh_toolkit.control.closed_loop.FREE_AFTER`). The legs form
one trajectory log (docs/formats.md) with the attributes ``robot``, ``tool`` (4x4, flange to
container frame), ``waypoint_positions`` (K, 3) [m] and ``waypoint_times`` (K,) [s] (the start,
then each arrival; NaN for a waypoint not reached).
"""

from __future__ import annotations

import math
import time

import numpy as np

from slosh_toolkit.control.closed_loop import Plant, Recorder, progress_bar, run_loop
from slosh_toolkit.control.controller import ControllerConfig, make_controller
from slosh_toolkit.control.qcqp import QCQPConfig

__all__ = ["task_controller_config", "simulate_task", "arrival_times", "take_leg"]


def arrival_times(t: np.ndarray, x: np.ndarray, positions: np.ndarray, dwells=None, tol: float = 1e-3) -> np.ndarray:
    """When a run reached each waypoint (K,) [s]: the start, then for each next waypoint, after the
    previous arrival, the start of the first stay within ``tol`` [m] of it that lasts the waypoint's
    dwell (``dwells`` (K,) [s], at least one sample; the last waypoint's stay lasts to the end of
    the run): the simulator's rule (:func:`slosh_toolkit.control.simulator.motion_time` of each leg). NaN
    for a waypoint not reached."""
    positions = np.asarray(positions, float)
    K = len(positions)
    dwells = np.zeros(K) if dwells is None else np.asarray(dwells, float)
    Ts = float(t[1] - t[0]) if t.size > 1 else 1.0
    out, i0 = [float(t[0])], 0
    for k in range(1, K):
        inside = np.linalg.norm(x[i0:, :3] - positions[k], axis=1) <= tol
        if k == K - 1:
            outside = np.flatnonzero(~inside)
            j = 0 if outside.size == 0 else int(outside[-1]) + 1
            found = j < inside.size
        else:
            need = max(1, int(round(dwells[k] / Ts)))
            run = np.convolve(inside.astype(int), np.ones(need, int), mode="valid")  # samples inside per window
            hits = np.flatnonzero(run == need)
            found = hits.size > 0
            j = int(hits[0]) if found else 0
        if not found:
            out += [math.nan] * (K - len(out))
            break
        i0 += j
        out.append(float(t[i0]))
    return np.asarray(out)


def take_leg(parts: list, arrivals: list, r: dict, n_max: int, last: bool, x_target, Ts: float) -> tuple[float, bool]:
    """A leg's records ``r`` (name -> array of its cycles; at most ``n_max``) into ``parts`` and its
    arrival time at ``x_target`` into ``arrivals`` (NaN if it never stopped); a leg that is not the
    ``last`` loses its last record, which is the next leg's first. Returns the time [s] from this
    leg's start to the next's, and whether the task ends here (the last leg, or one that did not
    stop)."""
    from slosh_toolkit.control.simulator import motion_time

    n = r["t"].size
    reached = n < n_max
    arrivals.append(motion_time(r["t"], r["x"], x_target) if reached else math.nan)
    if not last and reached:
        r = {key: v[:-1] for key, v in r.items()}
    parts.append(r)
    return ((n - 1) * Ts if not last else 0.0), (not reached or last)


def task_controller_config(task, robot, cfg) -> ControllerConfig:
    """The controller of ``task`` on ``robot`` with the run settings ``cfg``
    (:class:`slosh_toolkit.control.simulator.SimConfig`: limit, controller, solver, periods): the robot's
    joint limits and the task's (or the robot's default) acceleration limits."""
    qp = QCQPConfig(Ts=cfg.qcqp_period, alpha_lim=cfg.alpha_lim, qdd_max=task.qdd_max(), limits=robot.limits,
                    orientation=cfg.orientation)
    return ControllerConfig(Ts=cfg.Ts, qcqp_period=cfg.qcqp_period, qcqp=qp, solver=cfg.solver,
                            polygon_sides=cfg.polygon_sides, controller=cfg.controller)


def simulate_task(cfg, task, params=None, progress: bool = False, controller_factory=None, record_qp: bool = False,
                  plant_params=None):
    """Run ``task`` (:class:`slosh_toolkit.robots.task.Task`) in closed loop with the settings of ``cfg``
    (:class:`slosh_toolkit.control.simulator.SimConfig`, made by :meth:`~slosh_toolkit.control.simulator.SimConfig.for_task`:
    limit, controller, solver, periods); returns the :class:`slosh_toolkit.control.simulator.SimResult` of
    all legs."""
    from slosh_toolkit.control.simulator import (SIM_FIELDS, add_event_metrics, add_mpc_metrics, controller_cycle, event_schedule,
                                                 make_feedback, sim_result)

    robot = task.robot_model()
    Q = task.joint_waypoints()
    params = params if params is not None else task.params()
    ccfg = task_controller_config(task, robot, cfg)
    plant = Plant(robot, (plant_params or params).vector(), cfg.Ts, Q[0])
    fb = make_feedback(cfg, robot, params, plant_params, plant, controller_factory)
    n_max = int(math.ceil(cfg.t_max / cfg.Ts)) + 1  # per leg (SimConfig.for_task: the file's t_max)
    schedule = event_schedule(cfg, robot, Q[0])
    x_final = robot.fk_np(Q[-1])
    parts, arrivals, t0, qps, qp_qd = [], [0.0], 0.0, [], []
    bar = progress_bar(cfg.t_max * (len(Q) - 1), progress, "s sim")
    t_wall = time.perf_counter()
    try:
        for k in range(1, len(Q)):
            last = k == len(Q) - 1
            x_target = robot.fk_np(Q[k])[:4]
            ctrl = (controller_factory or make_controller)(robot, params, ccfg, x_target)
            rec = Recorder(n_max, SIM_FIELDS, robot.n_joints)
            cycle = controller_cycle(ctrl, plant, rec, qps if record_qp else None, qp_qd, fb)
            hold = max(cfg.free_after, cfg.Ts) if last else max(task.waypoints[k].dwell, cfg.Ts)
            fired = 0 if schedule is None else len(schedule.fired)
            events = None if schedule is None else (
                lambda t, x, ctrl=ctrl: schedule.deliver(t, ctrl, plant.q, plant.qd, x))
            n = run_loop(plant, x_target, n_max, cycle, rec, bar, hold=hold, t0=t0, events=events)
            if schedule is not None and len(schedule.fired) > fired:  # the leg's goal changed on-line
                x_target = schedule.final_target(x_target)
                last = last or schedule.fired[-1][0].kind == "stop"  # a stop ends the task
                if last:
                    x_final = np.r_[x_target, x_final[4:]]
            dt, done = take_leg(parts, arrivals, rec.arrays(n), n_max, last, x_target, cfg.Ts)
            t0 += dt
            if done:
                break
    finally:
        bar.close()
    merged = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    res = sim_result(cfg, merged, params, x_final)
    arrivals += [math.nan] * (len(Q) - len(arrivals))
    res.attrs.update({"wall_time_s": time.perf_counter() - t_wall, "mode": getattr(ctrl, "mode", "reactive"),
                      "plant_prm": plant.prm, "robot": getattr(robot, "name", "robot"), "tool": np.asarray(robot.tool),
                      "waypoint_positions": np.array([robot.fk_np(q)[:3] for q in Q]),
                      "waypoint_times": np.asarray(arrivals), "task": task.name, "n_joints": robot.n_joints})
    add_event_metrics(res, schedule)
    add_mpc_metrics(res, ctrl)
    if record_qp:
        res.attrs["qp"] = np.asarray(qps).reshape(len(qps), -1)
        res.attrs["qp_qd"] = np.asarray(qp_qd).reshape(len(qp_qd), -1)
    return res
