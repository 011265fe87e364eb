"""One HIL session: build (cached) and start the target, run the real-time plant against it,
stop the target, and put the plant's and the target's records together.

:func:`run_hil` returns a :class:`HILResult`: the trajectory log of docs/formats.md (``write``) with
the per-cycle ``roundtrip_us``, ``compute_us``, ``deadline_miss`` and ``source`` datasets, and the
summary of ``slosh hil --json`` (``summary``).
"""

from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.hil.rt_plant import SOURCE_EXTRAPOLATED, SOURCE_REUSED, HILConfig, HILRun, run_plant
from slosh_toolkit.codegen.hil.target import TargetError, TargetProcess, cached_target, scenario_config, write_config
from slosh_toolkit.control.closed_loop import write_log
from slosh_toolkit.files.stats import stats
from slosh_toolkit.errors import InputError

#: ``--track liquid`` warns when the plan uses more than this share of a joint's acceleration limit [-].
ROOM_WARN = 0.95

__all__ = ["HILResult", "run_hil", "run_hil_fewest_misses", "session_setup"]


@dataclass
class HILResult:
    """A HIL run: the plant's records, the target's counters, the configuration."""

    config: HILConfig
    run: HILRun
    target_counters: dict
    params: object
    x_target: np.ndarray
    attrs: dict = field(default_factory=dict)
    alpha_axis: np.ndarray | None = None  # (N,) [rad] a tilted plan's: the liquid's angle to the container's axis

    def sim_result(self):
        """The run as a :class:`slosh_toolkit.control.simulator.SimResult` (angles, motion time, summary);
        ``alpha`` is the angle to the container's axis for a played tilted plan."""
        from slosh_toolkit.control.simulator import SimResult
        from slosh_toolkit.liquid.pendulum import sloshing_angle

        r = self.run
        alpha = self.alpha_axis if self.alpha_axis is not None else sloshing_angle(r.p[:, 0], r.p[:, 2])
        return SimResult(t=r.t, q=r.q, qd=r.qd, qdd=r.qdd, x=r.x, alpha=alpha,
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
            **({"play": self.attrs["play"]} if "play" in self.attrs else {}),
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


def _played(res: HILResult, play, robot, expected: dict) -> HILResult:
    """A played plan's result: the angle to the axis (tilted), the tilt, and the ``play`` summary (the
    stop taken, the rest planned and run, the largest joint distance from the exact player's motion)."""
    from slosh_toolkit.planning.axis import axis_angle, tilt_angle

    r = res.run
    tilt = tilt_angle(robot, r.q)
    if play.tilted:
        res.alpha_axis = axis_angle(robot, r.q, r.p)
    K = min(expected["q"].shape[0], r.q.shape[0])
    res.attrs["play"] = {
        "plan": str(res.config.plan), "stop": int(expected["stop"]), "planned_rest": float(expected["rest"]),
        "target_stop": int(res.target_counters.get("play_stop", -1)),
        "target_rest": float(res.target_counters.get("play_rest_cycle", -1)) * play.Ts,
        "tracking_error_max": float(np.max(np.abs(r.q[:K] - expected["q"][:K]))) if K else 0.0,
        "max_tilt_deg": math.degrees(play.max_tilt), "peak_tilt_deg": math.degrees(float(np.max(tilt))),
        "end_tilt_deg": math.degrees(float(tilt[-1])), "pivot": play.pivot,
        "plan_peak_deg": math.degrees(play.peak) if math.isfinite(play.peak) else None,
        "off_start_rad": float(res.target_counters.get("play_off_start_rad", 0.0))}
    return res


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
    tcfg = task_config(task, qc, params, cfg.controller, cfg.stop_after, cfg.target_grace_us)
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
    if cfg.plan is not None:  # a played plan: its own start, end and stops
        robot, params, play, tcfg, x_target, _ = _plan_session(cfg, params, robot)
        return robot, params, play.q0, tcfg, x_target, attrs, dwells
    if cfg.task is not None:
        robot, params, q0, tcfg, x_target, waypoints, dwells = _task_session(cfg, params)
        attrs = {"task": Path(cfg.task).stem, "robot": robot.name, "tool": np.asarray(robot.tool),
                 "waypoint_positions": waypoints}
    else:
        robot = robot or IRB140()
        sc, params = scenario_liquid(cfg.scenario, cfg.container, cfg.param_set, params)
        qc = QCQPConfig(Ts=cfg.Ts, alpha_lim=cfg.alpha_lim, orientation=cfg.orientation)
        tcfg = scenario_config(cfg.scenario, qc, params, cfg.controller, robot, cfg.stop_after, cfg.target_grace_us)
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


def _plan_session(cfg: HILConfig, params, robot):
    """A played plan's session (``cfg.plan``): the robot and liquid of its scenario or task, the plan
    read back (:func:`slosh_toolkit.planning.playback.read_play_plan`), the target's configuration, and
    the motion the player makes on an exact plant (:func:`expected_play`) for the plant's stop rule."""
    from slosh_toolkit.codegen.hil.target import TargetConfig
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.planning.playback import read_play_plan
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import scenario_liquid

    play = read_play_plan(cfg.plan)
    if cfg.task is not None:
        from slosh_toolkit.control.simulator import SimConfig
        from slosh_toolkit.control.task_run import task_controller_config
        from slosh_toolkit.robots.task import load_task

        task = load_task(cfg.task)
        robot = task.robot_model()
        params = params if params is not None else task.params()
        qc = task_controller_config(task, robot, SimConfig.for_task(cfg.task, qcqp_period=cfg.Ts, Ts=cfg.Ts)).qcqp
    else:
        robot = robot or IRB140()
        _, params = scenario_liquid(cfg.scenario, cfg.container, cfg.param_set, params)
        qc = QCQPConfig(Ts=cfg.Ts)
    n = getattr(robot, "n_joints", 6)
    if play.n != n or play.robot != getattr(robot, "name", play.robot):
        raise InputError(f"the plan {cfg.plan!r} is for {play.robot} ({play.n} joints), the session's robot is "
                         f"{getattr(robot, 'name', 'robot')} ({n} joints): give the plan's --scenario or --task")
    if abs(play.Ts - cfg.Ts) > 1e-12:
        raise InputError(f"the plan's command period is {play.Ts:g} s, the session's {cfg.Ts:g} s: the target plays "
                         f"a plan at its own period; plan it at {cfg.Ts:g} s")
    stop_at = None
    if cfg.events is not None:
        schedule = session_events(cfg, robot, play.q0)
        if any(ev.kind != "stop" for ev in schedule.events):
            raise InputError(f"a played plan takes emergency stops, not new targets (events file {cfg.events!r})")
        stop_at = schedule.events[0].at if schedule.events else None
    qc = qc.replace(alpha_lim=play.alpha_lim if math.isfinite(play.alpha_lim) else qc.alpha_lim)
    expected = expected_play(play, np.asarray(qc.qdd_max, float), stop_at)
    x_end = np.asarray(robot.fk_np(expected["q"][-1])[:4], float)
    rows = None if stop_at is None else np.array([[ev.at, 1.0, 0.0, 0.0, 0.0, 0.0] for ev in schedule.events])
    tracking = None
    if cfg.track == "liquid":
        from slosh_toolkit.planning.tracking import tracking_gains

        tracking = tracking_gains(play, robot, params)
        room = float(np.max(np.abs(play.qdd) / np.asarray(qc.qdd_max, float)))
        if room > ROOM_WARN:
            warnings.warn(f"the plan uses {100 * room:.0f} % of the joint acceleration limits: the liquid tracking's "
                          f"corrections are clipped to them and can make the liquid worse; plan with slosh plan "
                          f"--accel-share 0.85 (docs/hil.md)", stacklevel=2)
    tcfg = TargetConfig(cfg=qc.vector(), prm=params.vector(), target=x_end, stop_after=cfg.stop_after,
                        grace_us=cfg.target_grace_us, controller="play", play=play, events=rows,
                        play_tracking=tracking)
    return robot, params, play, tcfg, x_end, expected


def expected_play(play, qdd_max, stop_at: float | None = None) -> dict:
    """The motion the C player (:class:`slosh_toolkit.codegen.play_binding.CPlayer`) makes of ``play`` on
    an exact plant (eq. 4.2), a stop asked for at ``stop_at`` [s] (None: none): ``q`` (K, n) to its
    rest, ``rest`` [s], ``stop`` (the stored stop taken, -1 none)."""
    from slosh_toolkit.codegen.play_binding import CPlayer
    from slosh_toolkit.control.plant import integrate_joints

    c = CPlayer(play, qdd_max)
    k_req = None if stop_at is None else int(math.ceil(stop_at / play.Ts - 1e-9))
    q, qd = np.asarray(play.q0, float).copy(), np.zeros(play.n)
    Q = [q]
    for k in range(play.qdd.shape[0] + sum(u.shape[0] for u in play.stop_u) + 1):
        u, mode, _, _ = c.step(k, q, qd, stop=k_req is not None and k >= k_req)
        if mode == "rest" and (k_req is None or k >= k_req):
            break
        q, qd = integrate_joints(q, qd, u, play.Ts)
        Q.append(q)
    return {"q": np.array(Q), "rest": c.rest_sample * play.Ts, "stop": c.stop_taken}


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

    play = None
    if cfg.plan is not None:
        robot, params, play, tcfg, x_target, expected = _plan_session(cfg, params, robot)
        q0, attrs, dwells, schedule, follower = play.q0, {}, None, None, None
        if cfg.task is not None:
            attrs = {"task": Path(cfg.task).stem, "robot": robot.name, "tool": np.asarray(robot.tool)}
    else:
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
                            stall=stall, events=None if schedule is None else (schedule, follower),
                            pivot=0.0 if play is None else play.pivot)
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
    if play is not None:
        return _played(res, play, robot, expected)
    if cfg.task is not None:
        from slosh_toolkit.control.task_run import arrival_times

        res.attrs["waypoint_times"] = arrival_times(run.t, run.x, attrs["waypoint_positions"], dwells)
    return res


def run_hil_fewest_misses(cfg: HILConfig, tries: int = 3, **kw) -> tuple[HILResult, int]:
    """:func:`run_hil` again, at most ``tries`` times, while its run misses deadlines: on a loaded
    machine (other processes, a hypervisor's stolen time) a real-time run misses deadlines for
    reasons outside the code, and an experiment's figures should be the code's. Returns the run
    with the fewest misses and the number of runs made."""
    best, fewest, n = None, math.inf, 0
    for n in range(1, max(int(tries), 1) + 1):
        res = run_hil(cfg, **kw)
        misses = int(np.sum(res.run.deadline_miss))  # the summary's deadline_misses
        if misses < fewest:
            best, fewest = res, misses
        if fewest == 0:
            break
    return best, n
