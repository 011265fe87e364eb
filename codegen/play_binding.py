"""The C plan player ``slosh_play`` (``codegen/runtime/slosh_play.c``, the HIL target's ``play``
controller): its build and a ctypes binding for the tests (:class:`CPlayer`), set up from a
:class:`slosh_toolkit.planning.playback.PlayPlan`."""

from __future__ import annotations

import ctypes
import shutil
from pathlib import Path

import numpy as np

from slosh_toolkit.codegen.binding import load_library
from slosh_toolkit.codegen.build import cached_build, compile_libraries
from slosh_toolkit.errors import ParameterError, check_range

__all__ = ["PLAY_SOURCES", "PLAY_MODES", "PLAY_GAINS", "cached_player", "CPlayer", "played_on_plant"]

PLAY_SOURCES = ("slosh_play.c", "slosh_play.h")
#: slosh_play_step's modes
PLAY_MODES = {0: "plan", 1: "stop", 2: "rest"}
#: The player's tracking gains (kp [1/s^2], kd [1/s]): a critically damped joint PD at 20 rad/s,
#: a tenth of the 4 ms period's Nyquist rate (it acts only on a tracking error).
PLAY_GAINS = (400.0, 40.0)
_DP = ctypes.POINTER(ctypes.c_double)
_RUNTIME = Path(__file__).parent / "runtime"


def cached_player() -> Path:
    """``libslosh_play.so`` built once per toolkit version and source."""

    def generate(folder):
        files = []
        for n in PLAY_SOURCES:
            shutil.copyfile(_RUNTIME / n, Path(folder) / n)
            files.append(Path(folder) / n)
        return files

    def build(folder):
        compile_libraries([Path(folder) / "slosh_play.c"], folder, "slosh_play")

    return cached_build("play", generate, build, "libslosh_play.so")


class CPlayer:
    """The C player of ``plan`` (a :class:`slosh_toolkit.planning.playback.PlayPlan`) with the joint
    acceleration limits ``qdd_max`` (n,) [rad/s^2] and the gains ``(kp, kd)``.

    :meth:`step` is ``slosh_play_step_liquid``: the command (n,) [rad/s^2] of cycle ``k`` from the
    measured joints (and liquid, with ``tracking``), the mode (:data:`PLAY_MODES`) and the reference
    ``(q_ref, qd_ref)``. ``tracking``: a :class:`slosh_toolkit.planning.tracking.TrackingGains` of the
    plan (the loop closed on the liquid; None: the joint PD alone)."""

    def __init__(self, plan, qdd_max, gains=PLAY_GAINS, library: str | Path | None = None, tracking=None) -> None:
        lib = load_library(library or cached_player())
        lib.slosh_play_mem_size.restype = ctypes.c_long
        lib.slosh_play_init.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_double, _DP, _DP]
        for name in ("slosh_play_add_row", "slosh_play_add_stop_row"):
            getattr(lib, name).argtypes = [ctypes.c_void_p, _DP]
        lib.slosh_play_add_stop.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long]
        lib.slosh_play_finish.argtypes = [ctypes.c_void_p]
        lib.slosh_play_step_liquid.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_int, _DP, _DP, _DP, _DP, _DP,
                                               _DP]
        lib.slosh_play_add_liquid.argtypes = [ctypes.c_void_p, _DP]
        lib.slosh_play_add_gain.argtypes = [ctypes.c_void_p, ctypes.c_long, _DP]
        lib.slosh_play_tracks_liquid.argtypes = [ctypes.c_void_p]
        for name in ("slosh_play_rest_sample", "slosh_play_stop_taken"):
            getattr(lib, name).argtypes = [ctypes.c_void_p]
            getattr(lib, name).restype = ctypes.c_long
        self._lib, n = lib, plan.n
        self.n = n
        self._mem = ctypes.create_string_buffer(lib.slosh_play_mem_size())
        qm = self._arr(qdd_max)
        q0 = self._arr(plan.q0)
        if qm.size != n or lib.slosh_play_init(self._mem, n, plan.Ts, float(gains[0]), float(gains[1]),
                                               qm.ctypes.data_as(_DP), q0.ctypes.data_as(_DP)) != 0:
            raise ParameterError(f"slosh_play_init refused the setup: {n} joints, Ts {plan.Ts!r} s, gains {gains!r}, "
                                 f"qdd_max {np.asarray(qdd_max).tolist()!r}")
        for r in np.asarray(plan.qdd, float):
            self._add(lib.slosh_play_add_row, r, "a plan row")
        for k0, u in zip(plan.stop_k0, plan.stop_u):
            if lib.slosh_play_add_stop(self._mem, int(k0), int(u.shape[0])) != 0:
                raise ParameterError(f"slosh_play_add_stop refused the stop at sample {k0} ({u.shape[0]} rows)")
            for r in np.asarray(u, float):
                self._add(lib.slosh_play_add_stop_row, r, f"a row of the stop at sample {k0}")
        if tracking is not None:
            if tracking.n != n or np.asarray(tracking.p_ref).shape[0] != plan.qdd.shape[0] + 1:
                raise ParameterError(f"the tracking gains are for {tracking.n} joints and "
                                     f"{np.asarray(tracking.p_ref).shape[0] - 1} rows, the plan has {n} and "
                                     f"{plan.qdd.shape[0]}")
            for r in np.asarray(tracking.p_ref, float):
                self._add(lib.slosh_play_add_liquid, r, "the plan's liquid")
            for g in np.asarray(tracking.K, float):
                gk = self._arr(g)
                if lib.slosh_play_add_gain(self._mem, int(tracking.every), gk.ctypes.data_as(_DP)) != 0:
                    raise ParameterError("the player refused a tracking gain")
        if lib.slosh_play_finish(self._mem) != 0:
            raise ParameterError("slosh_play_finish refused the plan")
        self._u, self._qr, self._qdr = np.zeros(n), np.zeros(n), np.zeros(n)

    @staticmethod
    def _arr(x) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(x, float).ravel())

    def _add(self, fn, row, what: str) -> None:
        r = self._arr(row)
        if fn(self._mem, r.ctypes.data_as(_DP)) != 0:
            raise ParameterError(f"the player refused {what}")

    def step(self, k: int, q, qd, stop: bool = False, liquid=None) -> tuple[np.ndarray, str, np.ndarray, np.ndarray]:
        q, qd = self._arr(q), self._arr(qd)
        liq = None if liquid is None else self._arr(liquid)
        if liq is not None and liq.size != 4:
            raise ParameterError(f"the measured liquid must be the pendulum's 4 states, got {liq.size}")
        mode = self._lib.slosh_play_step_liquid(self._mem, int(k), int(bool(stop)), q.ctypes.data_as(_DP),
                                         qd.ctypes.data_as(_DP), None if liq is None else liq.ctypes.data_as(_DP),
                                         self._u.ctypes.data_as(_DP),
                                         self._qr.ctypes.data_as(_DP), self._qdr.ctypes.data_as(_DP))
        if mode < 0:
            raise ParameterError("slosh_play_step refused the call")
        return self._u.copy(), PLAY_MODES[mode], self._qr.copy(), self._qdr.copy()

    @property
    def tracks_liquid(self) -> bool:
        return bool(self._lib.slosh_play_tracks_liquid(self._mem))

    @property
    def rest_sample(self) -> int:
        return int(self._lib.slosh_play_rest_sample(self._mem))

    @property
    def stop_taken(self) -> int:
        return int(self._lib.slosh_play_stop_taken(self._mem))


def played_on_plant(play, robot, params, qdd_max, tracking=None, lost: float = 0.0, wn_scale: float = 1.0,
                    seed: int = 0, after: int = 250) -> dict:
    """The C player of ``play`` on the simulator's plant (:class:`slosh_toolkit.control.closed_loop.Plant`,
    the pendulum at the plan's pivot), a fault study of ``slosh hil --plan`` without the wire.

    Parameters
    ----------
    play : PlayPlan
    robot, params : the robot and the plan's liquid (:class:`slosh_toolkit.liquid.pendulum.SloshParams`)
    qdd_max : array_like, shape (n,)
        The robot's joint acceleration limits [rad/s^2] the player clips to.
    tracking : TrackingGains, optional
        The loop closed on the liquid (:mod:`slosh_toolkit.planning.tracking`); None: the joint PD.
    lost : float
        Probability [-] that a cycle's command is lost: the plant repeats the last one (seeded by ``seed``).
    wn_scale : float
        The plant's natural frequency over the plan's [-] (a liquid off the model).
    after : int
        Cycles played after the plan's last row.

    Returns
    -------
    dict
        ``alpha`` (K,) [rad] the liquid's angle to the container's axis (upright: the sloshing angle),
        ``q`` (K, n) [rad], ``u`` (K-1, n) [rad/s^2] the commands the plant ran, ``lost`` the commands lost.
    """
    from slosh_toolkit.control.closed_loop import Plant
    from slosh_toolkit.planning.axis import axis_angle

    check_range("the share of lost commands", lost, 0.0, 1.0, hi_open=True)
    check_range("the plant's wn_scale", wn_scale, 0.1, 10.0)
    c = CPlayer(play, qdd_max, tracking=tracking)
    rng = np.random.default_rng(seed)
    plant = Plant(robot, params.vector() * np.array([wn_scale, 1.0, 1.0]), play.Ts, play.q0, pivot=play.pivot)
    K = play.qdd.shape[0] + int(after)
    Q, P, U = np.zeros((K + 1, play.n)), np.zeros((K + 1, 4)), np.zeros((K, play.n))
    Q[0], P[0] = plant.q, plant.p
    last, n_lost = np.zeros(play.n), 0
    for k in range(K):
        u, _, _, _ = c.step(k, plant.q, plant.qd, liquid=plant.p)
        if rng.random() < lost:
            u, n_lost = last, n_lost + 1
        plant.step(u)
        last = u
        Q[k + 1], P[k + 1], U[k] = plant.q, plant.p, u
    return {"alpha": axis_angle(robot, Q, P), "q": Q, "u": U, "lost": n_lost}
