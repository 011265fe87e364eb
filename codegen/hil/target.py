"""The HIL target ``slosh-hil-target``: generation, build, configuration, process control.

Pipeline (like :mod:`slosh_toolkit.codegen.ctrl_generator`, whose generation emits the CasADi
Functions the target calls, ``task_state`` and ``plant_step``, once, beside the problem data):
:func:`write_target` (the main program, plain C ``runtime/slosh_hil_target.c``, copied beside
the generated header ``slosh_hil_target_gen.h`` (the Functions' names and work sizes) with the
other runtime sources), :func:`build_target` (one strict-C99 executable with the generated
controller). The
configuration reaches the process as a text file (:func:`write_config`; :func:`scenario_config`
builds it for a scenario, as ``slosh hil`` and ``slosh codegen`` write it), so one executable
serves every run. :class:`TargetProcess` starts it (bound to its peer, keyed, dying with this
process), reads the port it bound, and stops it with SIGTERM, collecting its counters.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.build import compile_executable
from slosh_toolkit.codegen.play_binding import PLAY_GAINS
from slosh_toolkit.codegen.emit import EmittedFunction
from slosh_toolkit.codegen.hil.wire import CODEC_SOURCES, codec_sources
from slosh_toolkit.codegen.templating import c_number, render
from slosh_toolkit.errors import SloshError

__all__ = ["TARGET", "RUNTIME_SOURCES", "EASE_FACTORS", "eased_configs", "eased_step", "write_target", "task_config",
           "build_target", "add_target", "generate_target",
           "cached_target", "TargetConfig", "TARGET_CONTROLLERS", "with_mpc", "scenario_config", "write_config",
           "TargetProcess", "TargetError"]

TARGET = "slosh-hil-target"
# slosh_otg and slosh_ref come with the controller
RUNTIME_SOURCES = CODEC_SOURCES


class TargetError(SloshError):
    """The target process failed to start, or died."""


# The target's step when no command within the task and joint limits follows the orientation law
# (status 3 or 4: the container has tilted, the robot having run commands not made for its state):
# tried again with the law's gains eased, kp_o f^2 and kd_o f (slosh_hil_target.c, ease_orientation).
EASE_FACTORS = (0.25, 0.0625, 0.0)


def eased_configs(cfg) -> list[np.ndarray]:
    """The configuration vectors (:meth:`slosh_toolkit.control.qcqp.QCQPConfig.vector`) of the eased tries,
    in the target's order."""
    from slosh_toolkit.codegen.ctrl_binding import joints_of_cfg
    from slosh_toolkit.files.layouts import for_joints

    lay = for_joints(joints_of_cfg(cfg)).CFG
    out = []
    for f in EASE_FACTORS:
        c = np.array(cfg, dtype=float)
        c[lay.offset("kp_o")] *= f * f
        c[lay.offset("kd_o")] *= f
        out.append(c)
    return out


def _rank(status: int) -> int:
    return 0 if status in (0, 2) else 1 if status == 3 else 2


def eased_step(first: tuple, tries) -> tuple:
    """The target's command from its step's answer ``first`` and the eased tries: each a
    ``(u, status)``; ``tries`` yields them in :data:`EASE_FACTORS` order and is consumed only while
    needed. Returns the first answer unless its status is 3 or 4, else the least eased try of the
    best status rank (0 or 2 before 3 before 4)."""
    best = first
    if _rank(first[1]) == 0:
        return first
    for t in tries:
        if _rank(t[1]) < _rank(best[1]):
            best = t
            if _rank(t[1]) == 0:
                break
    return best


def write_target(out: Path, emitted: tuple[EmittedFunction, ...], cg_header: str, n_joints: int = 6) -> list[Path]:
    """Stage 1: the main program and the runtime sources; returns the C files to compile.
    ``emitted``: the controller generation's Functions (data, task, plant), ``cg_header`` their
    header."""
    from slosh_toolkit.codegen.ctrl_generator import copy_runtime
    from slosh_toolkit import __version__

    _, task, plant = emitted
    sz = {k: max(getattr(task, k), getattr(plant, k), 1) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    (out / "slosh_hil_target_gen.h").write_text(render("slosh_hil_target_gen.h.j2", version=__version__,
                                                       cg_header=cg_header, task_fn=task.name, plant_fn=plant.name,
                                                       **sz))
    from slosh_toolkit.codegen.mpc_binding import copy_daqp

    main, mpc, _, play, _ = copy_runtime(out, ("slosh_hil_target.c", "slosh_mpc.c", "slosh_mpc.h", "slosh_play.c",
                                               "slosh_play.h"))
    copy_daqp(out)  # the MPC's solver (slosh_mpc.h): daqp/*.h and libdaqp.so beside the sources
    return [main, mpc, play, *codec_sources(out, n_joints)]


def build_target(out: Path, sources: list[Path]) -> Path:
    """Stage 2: compile ``slosh-hil-target`` (strict C99 + POSIX sockets: the main program sets
    ``_POSIX_C_SOURCE`` itself)."""
    from slosh_toolkit.codegen.mpc_binding import DAQP_LINK

    return compile_executable(sources, out, TARGET, opt="-O2", libs=(*DAQP_LINK, "-lm"))


def add_target(out: str | Path, gen, compile_: bool = True) -> tuple[list[Path], Path | None]:
    """Stages 1-2 beside the generated controller ``gen``
    (:class:`slosh_toolkit.codegen.ctrl_generator.GeneratedController`) in ``out``; returns the target's
    own sources followed by the controller's, and the executable."""
    from slosh_toolkit.codegen.ctrl_generator import CG_BASENAME
    from slosh_toolkit.codegen.est_generator import generate_estimator

    out = Path(out)
    est = generate_estimator(out, compile_=False)  # the camera feedback's filter (slosh_est)
    sources = [*write_target(out, gen.functions, f"{CG_BASENAME}.h", gen.n_joints), *est.sources, *gen.sources]
    return sources, (build_target(out, sources) if compile_ else None)


def generate_target(out: str | Path, robot=None, compile_: bool = True) -> tuple[list[Path], Path | None]:
    """Generate the controller and the target into ``out``; returns the sources and the executable."""
    from slosh_toolkit.codegen.ctrl_generator import generate_controller
    from slosh_toolkit.robots.irb140 import IRB140

    robot = robot or IRB140()
    gen = generate_controller(out, robot, compile_=False)
    return add_target(out, gen, compile_)


def cached_target(robot=None) -> Path:
    """``slosh-hil-target`` generated and built once per toolkit version and source
    (:func:`slosh_toolkit.codegen.build.cached_build`)."""
    from slosh_toolkit.codegen.build import cached_build

    made = {}

    def generate(folder):
        made[folder], _ = generate_target(folder, robot, compile_=False)
        return [*made[folder], *sorted(Path(folder).glob("*.h"))]

    return cached_build("hil", generate, lambda folder: build_target(Path(folder), made[folder]), TARGET)


@dataclass(frozen=True)
class TargetConfig:
    """What the target needs at run time.

    Attributes
    ----------
    cfg : (44,) array
        :meth:`slosh_toolkit.control.qcqp.QCQPConfig.vector` (its ``Ts`` is the cycle time [s]).
    prm : (3,) array
        Liquid parameters ``[wn rad/s, xi, g m/s^2]``.
    target : (4,) array
        Target task coordinates ``(x, y, z, oz0)`` [m, rad].
    stop_after : int
        Cycles without any state before the spill-safe stop [cycles].
    grace_us : float
        Wait beyond a state's expected arrival before answering from the prediction [us].
    max_cycles : int
        Commands before the target exits by itself (0: until SIGTERM).
    controller : str
        ``reactive``, ``shaped`` (the reference, :mod:`slosh_toolkit.control.shaping`) or ``mpc``
        (:mod:`slosh_toolkit.control.mpc_controller`; then ``mpc`` and ``mpc_model`` are needed, and
        ``cfg`` carries the MPC's task boxes: :func:`with_mpc`).
    shaping : (4,) array
        :meth:`slosh_toolkit.control.shaping.ShapingConfig.vector`.
    waypoints : (K, 5) array, optional
        A task's further goals ``(x, y, z, oz0, wait)`` [m, rad, s]: after ``wait`` s at rest at the
        current target (within 1 mm, slower than 1 mm/s), the target becomes the next one.
    estimator : (N_SETUP,) array, optional
        Camera feedback: the setup of the target's filter ``slosh_est``
        (:meth:`slosh_toolkit.control.estimator.SloshEstimator.setup_vector`); the states then carry frames.
    kappa : float
        Camera feedback: the spill limit's back-off in standard deviations of the estimated
        amplitude [-] (:class:`slosh_toolkit.control.feedback.CameraConfig`).
    mpc : (11,) array, optional
        The MPC's configuration (:meth:`slosh_toolkit.control.mpc.MPCConfig.c_vector`).
    mpc_model : (22,) array, optional
        The MPC's axis model (:meth:`slosh_toolkit.control.mpc.AxisProblem.c_model`).
    play : PlayPlan, optional
        The ``play`` controller's plan and stored stops (:class:`slosh_toolkit.planning.playback.PlayPlan`),
        played with the tracking gains ``play_gains`` (kp [1/s^2], kd [1/s];
        ``codegen/runtime/slosh_play.h``); its events may only be emergency stops.
    play_tracking : TrackingGains, optional
        With ``play``: the loop closed on the liquid too (:mod:`slosh_toolkit.planning.tracking`; None:
        the joint PD alone).
    keep_reactive : bool
        The shaped controller's first motion takes the reactive reference whatever the shaping rule
        says (:func:`slosh_toolkit.codegen.c_engine.keep_reactive`, computed by the session from the
        start); later motions (waypoints, events, camera feedback's start) follow the rule.
    events : (M, 6) array, optional
        On-line events ``(at, kind, x, y, z, oz0)`` [s, -, m, rad] by time (kind 0: a new target,
        the goal; 1: an emergency stop, the goal unused): the target applies each at the first
        cycle at or after ``at`` (:mod:`slosh_toolkit.control.events`).
    """

    cfg: np.ndarray
    prm: np.ndarray
    target: np.ndarray
    stop_after: int = 25
    grace_us: float = 1000.0
    max_cycles: int = 0
    controller: str = "shaped"
    shaping: np.ndarray | None = None
    waypoints: np.ndarray | None = None
    estimator: np.ndarray | None = None
    kappa: float = 2.0
    events: np.ndarray | None = None
    mpc: np.ndarray | None = None
    mpc_model: np.ndarray | None = None
    keep_reactive: bool = False
    play: object = None
    play_gains: tuple = PLAY_GAINS
    play_tracking: object = None

    def __post_init__(self) -> None:
        from slosh_toolkit.codegen.ctrl_binding import joints_of_cfg
        from slosh_toolkit.errors import ParameterError

        joints_of_cfg(self.cfg)  # 20 + 4 n numbers
        for name, v, n in (("prm", self.prm, 3), ("target", self.target, 4)):
            if np.shape(v) != (n,):
                raise ParameterError(f"target configuration {name} must have {n} numbers, got shape {np.shape(v)}")
        if self.waypoints is not None:
            w = np.asarray(self.waypoints, float)
            if w.ndim != 2 or w.shape[1] != 5 or not 1 <= w.shape[0] <= 64 or not np.all(np.isfinite(w)):
                raise ParameterError(f"target waypoints must be 1..64 finite rows (x, y, z, oz0, wait), got shape "
                                     f"{w.shape}")
        if not np.all(np.isfinite(self.target)):
            raise ParameterError(f"target position must be finite, got {self.target}")
        if not 1 <= self.stop_after <= 10**6:
            raise ParameterError(f"stop_after must be 1..1e6 cycles, got {self.stop_after}")
        if self.controller not in TARGET_CONTROLLERS:
            raise ParameterError(f"target controller must be one of {', '.join(TARGET_CONTROLLERS)}, got "
                                 f"{self.controller!r}")
        if self.controller == "mpc":
            for name, v, n in (("mpc", self.mpc, 11), ("mpc_model", self.mpc_model, 22)):
                if v is None or np.shape(v) != (n,):
                    raise ParameterError(f"the mpc controller's target configuration needs {name} ({n} numbers), got "
                                         f"{None if v is None else np.shape(v)}")
        if self.controller == "play":
            self._check_play(joints_of_cfg(self.cfg))
        if not (math.isfinite(self.grace_us) and 0 <= self.grace_us <= 1e6):
            raise ParameterError(f"grace_us must be 0..1e6 us, got {self.grace_us}")
        if self.estimator is not None:
            from slosh_toolkit.control.estimator import N_SETUP

            e = np.asarray(self.estimator, float)
            if e.shape != (N_SETUP,) or not np.all(np.isfinite(e)):
                raise ParameterError(f"the target's estimator setup must be {N_SETUP} finite numbers, got shape "
                                     f"{e.shape}")
        if self.events is not None:
            e = np.asarray(self.events, float)
            if (e.ndim != 2 or e.shape[1] != 6 or not 1 <= e.shape[0] <= 100 or not np.all(np.isfinite(e))
                    or not np.all(np.isin(e[:, 1], (0.0, 1.0))) or np.any(np.diff(e[:, 0]) < 0)
                    or np.any((e[:, 0] < 0) | (e[:, 0] > 3600))):
                raise ParameterError(f"target events must be 1..100 finite rows (at, kind 0/1, x, y, z, oz0) by time "
                                     f"in [0, 3600] s, got shape {e.shape}")
        if not (math.isfinite(self.kappa) and 0 <= self.kappa <= 10):
            raise ParameterError(f"kappa must be 0..10 standard deviations, got {self.kappa!r}")


    def _check_play(self, n: int) -> None:
        from slosh_toolkit.errors import ParameterError

        if self.play is None or self.play.n != n:
            raise ParameterError(f"the play controller's target configuration needs a plan of {n} joints, got "
                                 f"{None if self.play is None else f'{self.play.n} joints'}")
        if self.waypoints is not None:
            raise ParameterError("a played plan has its waypoints in it: no target waypoints")
        if self.events is not None and np.any(np.asarray(self.events)[:, 1] != 1.0):
            raise ParameterError("a played plan takes emergency stops, not new targets")
        tr = self.play_tracking
        if tr is not None and (tr.n != n or np.asarray(tr.p_ref).shape[0] != self.play.qdd.shape[0] + 1):
            raise ParameterError(f"the play controller's tracking gains are for {tr.n} joints and "
                                 f"{np.asarray(tr.p_ref).shape[0] - 1} rows, the plan has {n} and "
                                 f"{self.play.qdd.shape[0]}")
        kp, kd = self.play_gains
        if not (math.isfinite(kp) and math.isfinite(kd) and kp >= 0.0 and kd >= 0.0):
            raise ParameterError(f"the play controller's gains must be finite and >= 0, got {self.play_gains!r}")


TARGET_CONTROLLERS = ("reactive", "shaped", "mpc", "play")
# slosh_hil_target.c: SLOSH_REF_*, HIL_MPC, HIL_PLAY
_CONTROLLER_CODE = {"reactive": 0, "shaped": 1, "mpc": 2, "play": 3}


def with_mpc(c: TargetConfig, qcqp_cfg, params, mpc=None) -> TargetConfig:
    """``c`` for the ``mpc`` controller: the QCQP configuration ``qcqp_cfg`` with the MPC's task boxes
    (:func:`slosh_toolkit.control.mpc_controller.mpc_qcqp`, as the Python controller runs it), the MPC's
    configuration ``mpc`` (:class:`slosh_toolkit.control.mpc.MPCConfig`, default) and its model for the
    liquid ``params``."""
    from dataclasses import replace

    from slosh_toolkit.control.mpc import MPCConfig, axis_problem
    from slosh_toolkit.control.mpc_controller import mpc_qcqp

    m = mpc or MPCConfig()
    prob = axis_problem(params.wn, params.xi, params.L, m)
    return replace(c, controller="mpc", cfg=mpc_qcqp(qcqp_cfg, m).vector(), mpc=m.c_vector(), mpc_model=prob.c_model())


def task_config(task, qcqp_cfg, params, controller: str, stop_after: int = 25, grace_us: float = 1000.0) -> TargetConfig:
    """The target's configuration for a task (:class:`slosh_toolkit.robots.task.Task`): the first goal as
    the target, the others as its waypoints with the dwell at the goal before each."""
    from slosh_toolkit.control.shaping import ShapingConfig

    robot = task.robot_model()
    goals = [np.asarray(robot.fk_np(q)[:4], float) for q in task.joint_waypoints()[1:]]
    dwells = [w.dwell for w in task.waypoints[1:]]
    rows = [np.r_[g, dwells[k]] for k, g in enumerate(goals[1:])]  # go there after the dwell at goal k
    c = TargetConfig(cfg=qcqp_cfg.vector(), prm=params.vector(), target=goals[0], stop_after=stop_after,
                     grace_us=grace_us, controller="shaped" if controller == "mpc" else controller,
                     shaping=ShapingConfig().vector(), waypoints=np.array(rows) if rows else None)
    return with_mpc(c, qcqp_cfg, params) if controller == "mpc" else c


def scenario_config(scenario: str, qcqp_cfg, params, controller: str = "shaped", robot=None, stop_after: int = 25,
                    grace_us: float = 1000.0) -> TargetConfig:
    """The target's configuration for a scenario: ``qcqp_cfg`` (:class:`slosh_toolkit.control.qcqp.QCQPConfig`),
    the liquid ``params`` (:class:`slosh_toolkit.liquid.pendulum.SloshParams`), the scenario's target pose, the
    default shaping. ``slosh hil`` starts the target with it, ``slosh codegen`` writes it as
    ``target.conf`` (for the scenario's default run)."""
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import get_scenario
    from slosh_toolkit.control.shaping import ShapingConfig

    sc = get_scenario(scenario)
    robot = robot or IRB140()
    x_target = np.asarray(robot.fk_np(sc.qT_array())[:4], float)
    c = TargetConfig(cfg=qcqp_cfg.vector(), prm=params.vector(), target=x_target, stop_after=stop_after,
                     grace_us=grace_us, controller="shaped" if controller == "mpc" else controller,
                     shaping=ShapingConfig().vector())
    return with_mpc(c, qcqp_cfg, params) if controller == "mpc" else c


def _play_lines(play, gains, nums, tracking=None) -> str:
    """The play controller's lines (after ``cfg``): setup, the plan's rows, each stop and its rows; with
    ``tracking`` the plan's liquid at each sample and each gain, one line per joint."""
    lines = [f"play_setup {nums((*gains, *play.q0))}"]
    lines += [f"play_row {nums(r)}" for r in np.asarray(play.qdd, float)]
    for k0, u in zip(play.stop_k0, play.stop_u):
        lines.append(f"play_stop {int(k0)} {int(u.shape[0])}")
        lines += [f"play_stop_row {nums(r)}" for r in np.asarray(u, float)]
    if tracking is not None:
        lines += [f"play_liquid {nums(p)}" for p in np.asarray(tracking.p_ref, float)]
        lines += [f"play_gain_row {int(tracking.every)} {nums(r)}" for g in np.asarray(tracking.K, float) for r in g]
    return "\n".join(lines) + "\n"


def write_config(path: str | Path, c: TargetConfig) -> Path:
    """The target's configuration file (``%.17g`` numbers; ``inf`` as ``inf``)."""

    def nums(v):
        return " ".join("inf" if x == math.inf else "-inf" if x == -math.inf else c_number(float(x)) for x in v)

    text = ("# slosh-hil-target configuration (docs/hil.md)\n"
            f"cfg {nums(c.cfg)}\nprm {nums(c.prm)}\ntarget {nums(c.target)}\n"
            f"stop_after {c.stop_after}\ngrace_us {c_number(float(c.grace_us))}\nmax_cycles {c.max_cycles}\n"
            f"controller {_CONTROLLER_CODE[c.controller]}\n")
    if c.shaping is not None:
        text += f"shaping {nums(c.shaping)}\n"
    if c.mpc is not None:
        text += f"mpc {nums(c.mpc)}\nmpc_model {nums(c.mpc_model)}\n"
    if c.keep_reactive:
        text += "keep_reactive 1\n"
    for w in ([] if c.waypoints is None else np.asarray(c.waypoints, float)):
        text += f"waypoint {nums(w)}\n"
    if c.estimator is not None:
        text += f"estimator {nums(c.estimator)}\nkappa {c_number(float(c.kappa))}\n"
    for e in ([] if c.events is None else np.asarray(c.events, float)):
        text += f"event {nums(e)}\n"
    if c.controller == "play":
        text += _play_lines(c.play, c.play_gains, nums, c.play_tracking)
    path = Path(path)
    path.write_text(text)
    return path


class TargetProcess:
    """``slosh-hil-target`` as a child process.

    Use as a context manager: it starts the process, waits for the line that names the port
    it bound, and on exit sends SIGTERM and parses the counters it prints.

    ``peer`` (``"ADDR:PORT"``) binds the session to that sender (default: the first one);
    ``key_file`` keys it (HMAC-SHA256, docs/hil.md); ``log`` makes it write its cycle records there
    (docs/egm.md); ``die_with_parent`` (default) makes the
    target end when this process does (``--die-with-parent`` with this process's id: the target
    is signalled when the thread that started it ends, so start it from a thread that lives as
    long as the session, e.g. the main thread).
    """

    def __init__(self, exe: str | Path, config: str | Path, bind: str = "127.0.0.1", port: int = 0,
                 start_timeout: float = 10.0, peer: str | None = None, key_file: str | Path | None = None,
                 die_with_parent: bool = True, log: str | Path | None = None) -> None:
        self.cmd = [str(exe), "--config", str(config), "--bind", bind, "--port", str(port)]
        if log is not None:
            self.cmd += ["--log", str(log)]
        if peer is not None:
            self.cmd += ["--peer", str(peer)]
        if key_file is not None:
            self.cmd += ["--key-file", str(key_file)]
        if die_with_parent:
            self.cmd += ["--die-with-parent", str(os.getpid())]
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen | None = None
        self.address: tuple[str, int] | None = None
        self.counters: dict | None = None
        self.stderr = ""

    def __enter__(self) -> "TargetProcess":
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self._read_line(self.start_timeout)
        if not line.startswith(("slosh-hil-target listening on ", "slosh-egm listening on ")):
            self.stop()
            why = line.strip() or self.stderr.strip() or "no output"
            raise TargetError(f"{Path(self.cmd[0]).name} did not start: {why}")
        host, port = line.rsplit(" ", 1)[1].strip().rsplit(":", 1)
        self.address = (host, int(port))
        return self

    def _read_line(self, timeout: float) -> str:
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        ready = sel.select(timeout)
        sel.close()
        if not ready:
            return ""
        return self.proc.stdout.readline()

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> dict | None:
        """SIGTERM, wait, and parse the counters (None if the process printed none)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        self.stderr = err or ""
        for line in reversed((out or "").splitlines()):
            if line.startswith("{"):
                try:
                    self.counters = json.loads(line)
                except json.JSONDecodeError:
                    self.counters = None
                break
        self.returncode = self.proc.returncode
        return self.counters

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop()
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):  # SIGINT or SIGTERM: say where it stood
            import sys

            print(f"{Path(self.cmd[0]).name} stopped: {json.dumps(self.counters)}", file=sys.stderr, flush=True)

