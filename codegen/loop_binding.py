"""The closed loop in C, ``slosh_loop`` (``codegen/runtime/slosh_loop.c``): its build for a robot
and a ctypes binding that runs one motion into preallocated records.

The library holds the robot's generated controller, its ``task_state`` and ``plant_step``
Functions (:func:`slosh_toolkit.codegen.hil.target.generate_target`, as the HIL target), the
references (``slosh_ref``, ``slosh_mpc`` on DAQP) and the loop. :class:`CLoop` owns the loop's
memory (reused run after run) and the records (grown when a run needs more rows), so a run costs
one C call and no Python work per cycle.
"""

from __future__ import annotations

import ctypes
import functools
import math
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.binding import load_library
from slosh_toolkit.control.estimator import N_SETUP
from slosh_toolkit.errors import ParameterError

__all__ = ["LOOP_SOURCES", "build_loop", "cached_loop", "CLoop", "LoopRun", "CameraRun", "CONTROLLER_CODES", "FEEDBACK_CODES"]

LOOP_SOURCES = ("slosh_loop.c", "slosh_loop.h")
CONTROLLER_CODES = {"reactive": 0, "shaped": 1, "mpc": 2}
FEEDBACK_CODES = {"plant": 0, "model": 1, "camera": 2}
REF_STARTS = {"fresh": 0, "retarget": 1, "brake": 2}
MODES = {-1: None, 0: "reactive", 1: "shaped", 2: "mpc"}
_D = ctypes.c_double
_DP = ctypes.POINTER(ctypes.c_double)
_IP = ctypes.POINTER(ctypes.c_int)
N_MPC_CFG, N_MPC_MODEL = 11, 22


def _compile(folder: Path, sources: list[Path]) -> Path:
    from slosh_toolkit.codegen.build import compile_libraries
    from slosh_toolkit.codegen.mpc_binding import DAQP_LINK

    return compile_libraries(sources, folder, "slosh_loop", extra_flags=("-I", str(Path(folder).resolve())),
                             libs=(*DAQP_LINK, "-lm")).shared


def build_loop(folder, robot=None) -> Path:
    """Generate the robot's controller and Functions into ``folder`` and build ``libslosh_loop.so``."""
    return _compile(Path(folder), generate_loop(folder, robot))


def generate_loop(folder, robot=None) -> list[Path]:
    """The sources of ``libslosh_loop.so`` for ``robot`` in ``folder`` (the C files to compile)."""
    from slosh_toolkit.codegen.ctrl_generator import copy_runtime
    from slosh_toolkit.codegen.hil.target import generate_target

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sources, _ = generate_target(folder, robot, compile_=False)
    copy_runtime(folder, LOOP_SOURCES)
    keep = [Path(s) for s in sources if Path(s).name not in ("slosh_hil_target.c",)]
    return [folder / "slosh_loop.c", *keep]


@functools.lru_cache(maxsize=8)
def _cached(robot_key: str, robot) -> Path:
    from slosh_toolkit.codegen.build import cached_build

    made = {}

    def generate(folder):
        made[folder] = generate_loop(folder, robot)
        return [*made[folder], *sorted(Path(folder).glob("*.h"))]

    def build(folder):
        _compile(Path(folder), made[folder])

    return cached_build("loop", generate, build, "libslosh_loop.so")


def cached_loop(robot=None) -> Path:
    """``libslosh_loop.so`` for ``robot`` (the IRB 140 by default), built once per toolkit version
    and source (:func:`slosh_toolkit.codegen.build.cached_build`)."""
    from slosh_toolkit.robots.irb140 import IRB140

    import hashlib

    robot = robot or IRB140()
    return _cached(f"{getattr(robot, 'name', 'robot')}-"
                   f"{hashlib.sha1(robot.task_state.serialize().encode()).hexdigest()}", robot)


@functools.lru_cache(maxsize=8)
def _structs(nq: int):
    ncfg = 20 + 4 * nq

    class Cfg(ctypes.Structure):
        _fields_ = [("cfg", _D * ncfg), ("prm", _D * 3), ("plant_prm", _D * 3), ("target", _D * 4),
                    ("q0", _D * nq), ("qd0", _D * nq), ("p0", _D * 4), ("model_p0", _D * 4), ("Ts", _D), ("t0", _D),
                    ("hold", _D), ("n_max", ctypes.c_long), ("k0", ctypes.c_long), ("ref_start", ctypes.c_int),
                    ("ref_lim", _D), ("ref_wn", _D), ("brake_xdd", _D * 4), ("controller", ctypes.c_int), ("feedback", ctypes.c_int),
                    ("phase", ctypes.c_int), ("shaping", _D * 4), ("keep_reactive", ctypes.c_int),
                    ("mpc_cfg", _D * N_MPC_CFG),
                    ("mpc_model", _D * N_MPC_MODEL), ("est_setup", _D * N_SETUP), ("kappa", _D),
                    ("adapt_wn", ctypes.c_int), ("wn_range", _D * 2), ("camera_start", ctypes.c_int),
                    ("preroll", ctypes.c_long), ("latency", ctypes.c_long), ("n_frames", ctypes.c_long),
                    ("frame_k", ctypes.POINTER(ctypes.c_long)), ("frame_noise", _DP), ("frame_z", _DP),
                    ("preroll_p", _DP)]

    class Log(ctypes.Structure):
        _fields_ = [(n, _DP) for n in ("t", "q", "qd", "qdd", "x", "p", "solve_us")] + [("status", _IP)] + \
                   [(n, _DP) for n in ("xref", "a_demand", "a", "spill", "seen", "ref_us")]

    class Out(ctypes.Structure):
        _fields_ = [("n", ctypes.c_long), ("stopped", ctypes.c_int), ("back_off", _D), ("wn", _D),
                    ("mode", ctypes.c_int), ("mpc_failures", ctypes.c_long),
                    ("q", _D * nq), ("qd", _D * nq), ("p", _D * 4), ("model_p", _D * 4)]

    return Cfg, Log, Out


# the records: name -> row width (0: one value a cycle)
RECORDS = {"t": 0, "q": -1, "qd": -1, "qdd": -1, "x": 6, "p": 4, "solve_us": 0, "status": 0, "xref": 4, "a_demand": 4,
           "a": 4, "spill": 0, "seen": 4, "ref_us": 0}


class CameraRun:
    """The camera feedback of a run (or a task's legs) in the C loop: the filter's ``setup``
    (:meth:`slosh_toolkit.control.estimator.SloshEstimator.setup_vector`), ``kappa`` [-], ``adapt_wn``,
    the held range ``wn_range`` [-] (2,), the ``preroll`` and ``latency`` [periods] and the frames
    not lost (:meth:`slosh_toolkit.control.feedback.CameraFrames.schedule`: the periods ``frame_k`` and
    the noise ``frame_noise`` (n, 2) [rad]). It holds the work arrays the loop writes; ``start``
    is set for the first call and cleared after it (the next leg goes on with the filter)."""

    def __init__(self, setup, kappa: float, adapt_wn: bool, wn_range, preroll: int, latency: int, frame_k,
                 frame_noise) -> None:
        self.setup = np.ascontiguousarray(setup, float)
        if self.setup.size != N_SETUP:
            raise ParameterError(f"the camera filter's setup needs {N_SETUP} numbers, got {self.setup.size}")
        self.kappa, self.adapt_wn, self.wn_range = float(kappa), bool(adapt_wn), tuple(float(w) for w in wn_range)
        self.preroll, self.latency = int(preroll), int(latency)
        self.frame_k = np.ascontiguousarray(frame_k, dtype=np.int64)
        self.frame_noise = np.ascontiguousarray(frame_noise, float).reshape(-1, 2)
        if self.frame_k.size != self.frame_noise.shape[0]:
            raise ParameterError(f"the camera needs one noise pair per frame, got {self.frame_k.size} frames and "
                                 f"{self.frame_noise.shape[0]} pairs")
        self.frame_z = np.zeros((max(self.frame_k.size, 1), 2))
        self.preroll_p = np.zeros((max(self.preroll, 1), 4))
        self.start = True

    def fill(self, c) -> None:
        c.est_setup[:] = self.setup.tolist()
        c.kappa, c.adapt_wn, c.camera_start = self.kappa, int(self.adapt_wn), int(self.start)
        c.wn_range[:] = list(self.wn_range)
        c.preroll, c.latency, c.n_frames = self.preroll, self.latency, int(self.frame_k.size)
        c.frame_k = self.frame_k.ctypes.data_as(ctypes.POINTER(ctypes.c_long))
        c.frame_noise = self.frame_noise.ctypes.data_as(_DP)
        c.frame_z = self.frame_z.ctypes.data_as(_DP)
        c.preroll_p = self.preroll_p.ctypes.data_as(_DP)
        self.start = False


class LoopRun(dict):
    """One run's records (name -> array of its cycles ``k0 .. n - 1``; views into the loop's buffers
    until the next run, unless copied) and ``n``, ``stopped`` (by the stop rule), the last cycle's
    ``back_off`` [rad] and ``wn`` [rad/s], ``mode``, ``mpc_failures`` and the state after the last
    cycle ``q_end``, ``qd_end``, ``p_end``, ``model_p_end``."""


class CLoop:
    """The C closed loop for a robot with ``nq`` joints (``shared``: its ``libslosh_loop.so``)."""

    def __init__(self, shared: str | Path, nq: int = 6) -> None:
        self._lib = lib = load_library(shared)
        self.nq = nq
        self.Cfg, self.Log, self.Out = _structs(nq)
        lib.slosh_loop_cfg_size.restype = ctypes.c_ulong
        lib.slosh_loop_mem_size.restype = ctypes.c_ulong
        if lib.slosh_loop_cfg_size() != ctypes.sizeof(self.Cfg):
            raise ParameterError(f"slosh_loop_cfg is {lib.slosh_loop_cfg_size()} bytes in the library, "
                                 f"{ctypes.sizeof(self.Cfg)} for {nq} joints here: a library of another robot")
        self._mem = ctypes.create_string_buffer(int(lib.slosh_loop_mem_size()))
        self._rows = 0
        self._buf: dict[str, np.ndarray] = {}

    def _grow(self, n: int) -> None:
        if n <= self._rows:
            return
        self._buf = {}
        for name, w in RECORDS.items():
            w = self.nq if w < 0 else w
            dt = np.int32 if name == "status" else float
            self._buf[name] = np.full((n, w) if w else n, np.nan if dt is float else 0, dtype=dt)
        self._rows = n

    def run(self, *, cfg_vec, prm, plant_prm, target, q0, qd0, p0, model_p0, Ts: float, t0: float, hold: float,
            n_max: int, controller: str, feedback: str, phase: bool, shaping, mpc_cfg=None, mpc_model=None,
            keep_reactive: bool = False, camera: "CameraRun | None" = None, k0: int = 0, ref_start: str = "fresh",
            ref_lim: float = math.nan, ref_wn: float = math.nan, brake_xdd=None) -> LoopRun:
        """One motion, or its cycles ``k0 .. n_max - 1`` after an on-line event (``slosh_loop_run``;
        arguments as ``slosh_loop_cfg``'s fields; ``camera``: the camera feedback's settings and
        frames, :class:`CameraRun`, with ``feedback = "camera"``; ``ref_start`` one of
        :data:`REF_STARTS`)."""
        if ref_start not in REF_STARTS:
            raise ParameterError(f"the C loop's reference start must be one of {', '.join(REF_STARTS)}, got "
                                 f"{ref_start!r}")
        if controller not in CONTROLLER_CODES:
            raise ParameterError(f"the C loop's controller must be one of {', '.join(CONTROLLER_CODES)}, got "
                                 f"{controller!r}")
        if feedback not in FEEDBACK_CODES:
            raise ParameterError(f"the C loop's liquid feedback must be one of {', '.join(FEEDBACK_CODES)}, got "
                                 f"{feedback!r}")
        c = self.Cfg()
        for name, v in (("cfg", cfg_vec), ("prm", prm), ("plant_prm", plant_prm), ("target", target), ("q0", q0),
                        ("qd0", qd0), ("p0", p0), ("model_p0", model_p0), ("shaping", shaping),
                        ("mpc_cfg", np.zeros(N_MPC_CFG) if mpc_cfg is None else mpc_cfg),
                        ("mpc_model", np.zeros(N_MPC_MODEL) if mpc_model is None else mpc_model)):
            arr = np.asarray(v, float).ravel()
            field = getattr(c, name)
            if arr.size != len(field):
                raise ParameterError(f"the C loop's {name} needs {len(field)} numbers, got {arr.size}")
            field[:] = arr.tolist()
        c.Ts, c.t0, c.hold, c.n_max, c.k0 = float(Ts), float(t0), float(hold), int(n_max), int(k0)
        c.ref_start, c.ref_lim, c.ref_wn = REF_STARTS[ref_start], float(ref_lim), float(ref_wn)
        c.brake_xdd[:] = [0.0] * 4 if brake_xdd is None else np.asarray(brake_xdd, float).ravel()[:4].tolist()
        c.controller, c.feedback, c.phase = CONTROLLER_CODES[controller], FEEDBACK_CODES[feedback], int(bool(phase))
        c.keep_reactive = int(bool(keep_reactive))
        if feedback == "camera":
            if camera is None:
                raise ParameterError("the C loop's camera feedback needs its frames and settings (camera=CameraRun)")
            camera.fill(c)
        self._grow(int(n_max) - int(k0))
        log = self.Log(**{name: a.ctypes.data_as(_IP if name == "status" else _DP) for name, a in self._buf.items()})
        out = self.Out()
        st = self._lib.slosh_loop_run(self._mem, ctypes.byref(c), ctypes.byref(log), ctypes.byref(out))
        if st != 0:
            raise ParameterError(f"slosh_loop_run refused the run's configuration (status {st}): the controller's "
                                 f"configuration, its reference or the MPC's was not valid")
        n = int(out.n)
        r = LoopRun({name: a[:n - int(k0)] for name, a in self._buf.items()})
        r.update(n=n, stopped=bool(out.stopped), back_off=float(out.back_off), wn=float(out.wn),
                 mode=MODES.get(int(out.mode)), mpc_failures=int(out.mpc_failures), q_end=np.array(out.q[:]),
                 qd_end=np.array(out.qd[:]), p_end=np.array(out.p[:]), model_p_end=np.array(out.model_p[:]))
        return r
