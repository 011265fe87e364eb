"""One HIL session: build (cached) and start the target, run the real-time plant against it,
stop the target, and put the plant's and the target's records together.

:func:`run_hil` returns a :class:`HILResult`: the trajectory log of docs/formats.md (``write``) with
the per-cycle ``roundtrip_us``, ``compute_us``, ``deadline_miss`` and ``source`` datasets, and the
summary of ``slosh hil --json`` (``summary``).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.hil.rt_plant import SOURCE_EXTRAPOLATED, SOURCE_REUSED, HILConfig, HILRun, run_plant
from slosh_toolkit.codegen.hil.target import TargetError, TargetProcess, cached_target, scenario_config, write_config
from slosh_toolkit.control.closed_loop import write_log
from slosh_toolkit.files.stats import stats
from slosh_toolkit.errors import InputError

__all__ = ["HILResult", "run_hil", "session_setup"]


@dataclass
class HILResult:
    """A HIL run: the plant's records, the target's counters, the configuration."""

    config: HILConfig
    run: HILRun
    target_counters: dict
    params: object
    x_target: np.ndarray
    attrs: dict = field(default_factory=dict)

    def sim_result(self):
        """The run as a :class:`slosh_toolkit.control.simulator.SimResult` (angles, motion time, summary)."""
        from slosh_toolkit.control.simulator import SimResult
        from slosh_toolkit.liquid.pendulum import sloshing_angle

        r = self.run
        return SimResult(t=r.t, q=r.q, qd=r.qd, qdd=r.qdd, x=r.x, alpha=sloshing_angle(r.p[:, 0], r.p[:, 2]),
                         theta=r.p[:, 0], phi=r.p[:, 2], p=r.p, solve_us=r.compute_us, status=r.status,
                         xref=np.full((r.t.size, 4), np.nan), config=self.config.sim_config(), params=self.params,
                         x_target=self.x_target, attrs=dict(self.attrs))

    def lost_packets(self) -> int:
        """States that never reached the target plus commands that never reached the plant
        (the injected drops included)."""
        c, tc = self.run.counters, self.target_counters
        # states still held by --delay-ms when the run ended were never due: not lost
        states_lost = c["states_sent"] - c.get("states_unsent", 0) - int(tc.get("received", 0))
        commands_lost = c.get("commands_missing", 0)  # of the run's cycles (the target goes on after it)
        return int(max(states_lost, 0) + max(commands_lost, 0))

    def summary(self) -> dict:
        """The JSON of ``slosh hil``: cycles, deadline misses, lost packets, compute and
        round-trip times [us], and the run's outcome (peak angle, motion time, final error)."""
        r = self.run
        s = self.sim_result().summary()
        lim = self.config.alpha_lim
        return {
            "cycles": int(r.t.size), "deadline_misses": int(np.sum(r.deadline_miss)),
            "lost_packets": self.lost_packets(), "compute_us": stats(r.compute_us),
            "roundtrip_us": stats(r.roundtrip_us),
            "deadline_miss_rate": float(np.mean(r.deadline_miss)) if r.t.size else 0.0,
            "extrapolated_commands": int(np.sum(r.source == SOURCE_EXTRAPOLATED)),
            "reused_commands": int(np.sum(r.source == SOURCE_REUSED)),
            "send_lateness_us": stats(r.send_lateness_us),
            "peak_alpha": s["peak_alpha"], "peak_alpha_deg": s["peak_alpha_deg"],
            "within_limit": bool(not math.isfinite(lim) or s["peak_alpha"] <= lim + math.radians(0.25)),
            "motion_time": s["motion_time"], "stopped": s["stopped"], "final_error": s["final_error"],
            "status_counts": s["status_counts"], "plant": dict(r.counters), "target": dict(self.target_counters),
            "config": self.config.to_dict(),
            **({"events": self.attrs["events"]} if "events" in self.attrs else {}),
        }

    def write(self, path) -> None:
        """The trajectory log of docs/formats.md (:func:`slosh_toolkit.control.closed_loop.write_log`) plus the
        HIL datasets and the configuration with both sides' counters."""
        r, c = self.run, self.config
        extra = {"roundtrip_us": r.roundtrip_us, "compute_us": r.compute_us, "deadline_miss": r.deadline_miss,
                 "source": r.source, "send_lateness_us": r.send_lateness_us}
        from slosh_toolkit.control.simulator import TASK_ATTRS

        more = {k: self.attrs[k] for k in TASK_ATTRS if k in self.attrs}
        if "events" in self.attrs:
            import json

            more["events"] = json.dumps(self.attrs["events"])
        write_log(path, self.sim_result(), extra, solver="hil-c",
                  config={**c.to_dict(), "target_counters": self.target_counters, "plant_counters": r.counters},
                  more_attrs=more)


def _task_session(cfg: HILConfig, params):
    """A task's robot, liquid, start, target configuration (with its waypoints), last goal,
    waypoint positions (K, 3) and dwells (K,) [s]."""
    from slosh_toolkit.codegen.hil.target import task_config
    from slosh_toolkit.control.simulator import SimConfig
    from slosh_toolkit.robots.task import load_task
    from slosh_toolkit.control.task_run import task_controller_config

    task = load_task(cfg.task)
    robot = task.robot_model()
    params = params if params is not None else task.params()
    sim = SimConfig.for_task(cfg.task, alpha_lim=cfg.alpha_lim, controller=cfg.controller, qcqp_period=cfg.Ts,
                             Ts=cfg.Ts, orientation=cfg.orientation)
    qc = task_controller_config(task, robot, sim).qcqp
    tcfg = task_config(task, qc, params, cfg.controller, cfg.stop_after, cfg.grace_us)
    Q = task.joint_waypoints()
    return (robot, params, Q[0], tcfg, np.asarray(robot.fk_np(Q[-1])[:4], float),
            np.array([robot.fk_np(q)[:3] for q in Q]), np.array([w.dwell for w in task.waypoints]))


def session_setup(cfg: HILConfig, params=None, robot=None):
    """The robot, the liquid, the start, the target's configuration (:class:`TargetConfig`), the
    target pose, the log's attributes and the waypoints' dwells of a session (``slosh hil``,
    ``slosh egm``)."""
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import scenario_liquid

    attrs, dwells = {}, None
    if cfg.task is not None:
        robot, params, q0, tcfg, x_target, waypoints, dwells = _task_session(cfg, params)
        attrs = {"task": Path(cfg.task).stem, "robot": robot.name, "tool": np.asarray(robot.tool),
                 "waypoint_positions": waypoints}
    else:
        robot = robot or IRB140()
        sc, params = scenario_liquid(cfg.scenario, cfg.container, cfg.param_set, params)
        qc = QCQPConfig(Ts=cfg.Ts, alpha_lim=cfg.alpha_lim, orientation=cfg.orientation)
        tcfg = scenario_config(cfg.scenario, qc, params, cfg.controller, robot, cfg.stop_after, cfg.grace_us)
        q0, x_target = sc.q0_array(), tcfg.target
    if tcfg.controller == "shaped" and cfg.feedback == "state":  # the first motion's mode, from the model in C
        from dataclasses import replace

        from slosh_toolkit.codegen.c_engine import keep_reactive_vec

        dp = np.array([math.radians(cfg.initial_alpha_deg), 0.0, 0.0, 0.0])
        keep = keep_reactive_vec(robot, params, tcfg.cfg, cfg.alpha_lim, cfg.Ts, True, tcfg.shaping, tcfg.target, q0,
                                 np.zeros(len(q0)), dp)
        tcfg = replace(tcfg, keep_reactive=keep)
    if cfg.feedback == "camera":  # the target's filter, set up as the simulator's (its model: params)
        from dataclasses import replace

        from slosh_toolkit.codegen.est_generator import setup_vector
        from slosh_toolkit.control.feedback import camera_estimator

        est = camera_estimator(params, cfg.Ts, cfg.camera)
        tcfg = replace(tcfg, estimator=setup_vector(est), kappa=cfg.camera.kappa)
    if cfg.events is not None:
        from dataclasses import replace

        tcfg = replace(tcfg, events=_event_rows(session_events(cfg, robot, q0)))
    return robot, params, q0, tcfg, x_target, attrs, dwells


def session_events(cfg: HILConfig, robot, q0):
    """The session's :class:`slosh_toolkit.control.events.EventSchedule` (None without ``cfg.events``)."""
    if cfg.events is None:
        return None
    from slosh_toolkit.control.events import EventSchedule, load_events

    return EventSchedule(load_events(cfg.events), robot, q0)


def _event_rows(schedule) -> np.ndarray:
    """The target's event lines ``(at, kind, x, y, z, oz0)`` of a schedule."""
    return np.array([[ev.at, 1.0 if ev.kind == "stop" else 0.0, *(np.zeros(4) if goal is None else goal)]
                     for ev, goal in zip(schedule.events, schedule.goals)])


def _goal_follower(cfg: HILConfig, robot, tcfg, x_target):
    """The plant's :class:`slosh_toolkit.control.events.GoalFollower`: the stop rule's target after each
    event, as the target computes it (its task acceleration limits, liquid and shaping)."""
    from slosh_toolkit.control.events import GoalFollower, braking_acceleration
    from slosh_toolkit.files.layouts import for_joints

    off = for_joints(robot.limits.n).CFG.offset("xdd_max")
    k_tail = float(tcfg.shaping[2]) if tcfg.shaping is not None else 2.0
    return GoalFollower(robot, x_target, tcfg.cfg[off:off + 4],
                        braking_acceleration(cfg.alpha_lim, float(tcfg.prm[2]), k_tail))


def run_hil(cfg: HILConfig, params=None, robot=None, exe: str | Path | None = None,
            progress: bool = False, key_file: str | Path | None = None, stall=None) -> HILResult:
    """Run one HIL session (builds the target on first use, then reuses the cached build).

    Parameters
    ----------
    cfg : HILConfig
    params : SloshParams, optional
        The liquid of the plant and of the target's spill constraint (by default the
        ``param_set`` of the configured container).
    robot : IRB140, optional
        The robot of the plant and of the target's model (default: a new one).
    exe : path, optional
        A ``slosh-hil-target`` built by ``slosh codegen`` (default: the cached build).
    progress : bool
        A progress bar on stderr.
    key_file : path, optional
        The shared key (:func:`slosh_toolkit.codegen.hil.packets.load_key`): every packet keyed with HMAC-SHA256.
    stall : callable, optional
        ``k -> seconds`` the plant is held before cycle ``k`` (a loaded machine, injected;
        :func:`slosh_toolkit.codegen.hil.rt_plant.run_plant`).

    The target is bound to the plant (``cfg.peer``, or the plant's first packet) and dies with
    this process (``--die-with-parent``).
    """
    from slosh_toolkit.codegen.hil.packets import load_key

    robot, params, q0, tcfg, x_target, attrs, dwells = session_setup(cfg, params, robot)
    schedule = session_events(cfg, robot, q0)
    follower = _goal_follower(cfg, robot, tcfg, x_target) if schedule is not None else None
    key = load_key(key_file) if key_file is not None else None
    if cfg.protocol == "egm":
        from slosh_toolkit.codegen.hil.egm_target import cached_egm
        from slosh_toolkit.extras import require

        require("egm", "a HIL session over EGM")
        if key_file is not None:
            raise InputError("EGM datagrams are not keyed (no --key-file with --protocol egm)")
        exe = Path(exe) if exe is not None else cached_egm(robot)
    else:
        exe = Path(exe) if exe is not None else cached_target(robot)
    with tempfile.TemporaryDirectory(prefix="slosh-hil-") as tmp:
        conf = write_config(Path(tmp) / "target.conf", tcfg)
        proc = TargetProcess(exe, conf, peer=cfg.peer, key_file=key_file, die_with_parent=True)
        with proc:
            run = run_plant(cfg, proc.address, params, robot, x_target, q0, progress=progress, key=key,
                            stall=stall, events=None if schedule is None else (schedule, follower))
            if not proc.alive():
                raise TargetError(f"slosh-hil-target died during the run (exit {proc.proc.returncode}): "
                                  f"{proc.proc.stderr.read().strip()}")
        counters = proc.counters
        if counters is None:
            raise TargetError(f"slosh-hil-target printed no counters (exit {proc.returncode}): {proc.stderr.strip()}")
    if schedule is not None:
        from slosh_toolkit.control.events import event_metrics

        attrs["events"] = event_metrics(run.t, run.x, schedule.fired)
        x_target = schedule.final_target(x_target)
    res = HILResult(config=cfg, run=run, target_counters=counters, params=params, x_target=x_target, attrs=attrs)
    if cfg.task is not None:
        from slosh_toolkit.control.task_run import arrival_times

        res.attrs["waypoint_times"] = arrival_times(run.t, run.x, attrs["waypoint_positions"], dwells)
    return res
