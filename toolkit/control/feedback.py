"""What the controller knows of the liquid in a simulated closed loop (docs/controller.md).

- ``plant`` (the simulator's default, the thesis's virtual loop): the plant's own state, as a
  perfect sensor would give it (with a plant unlike the model, an oracle);
- ``model``: the controller's model of the liquid (its ``params``) integrated open loop from rest
  along the commanded joint motion, blind to a different plant or an initial sloshing;
- ``camera``: the estimator of :mod:`slosh_toolkit.control.estimator` driven by the commanded container
  acceleration and fed with a simulated camera: frames of the plant's angles ``(dtheta, dphi)``
  every ``1 / rate`` s, each with Gaussian noise of ``noise_deg`` per angle, dropped with
  probability ``drop``, delivered ``latency`` s after they were taken (seeded); the filter also
  estimates the liquid's natural frequency unless ``adapt_wn`` is off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import ParameterError

__all__ = ["FEEDBACKS", "CameraConfig", "CameraFrames", "LiquidFeedback", "camera_estimator"]

FEEDBACKS = ("plant", "model", "camera")


@dataclass(frozen=True)
class CameraConfig:
    """Attributes: ``rate`` [Hz], ``latency`` [s], ``noise_deg`` [deg] per angle, ``drop`` [-]
    probability of a lost frame, ``seed`` of the noise and drops; ``adapt_wn``: the filter also
    estimates the liquid's natural frequency (:class:`slosh_toolkit.control.estimator.EstimatorConfig`;
    without it a plant whose wn is 10 % off the model's breaks the limit by up to 10 deg);
    ``kappa`` [-] the spill limit's back-off in standard deviations of the estimated amplitude
    (:meth:`LiquidFeedback.margin`); ``preroll`` [s] the camera watches the liquid this long
    before the motion (:meth:`LiquidFeedback.observe_before`); the filter's ``accel_std``
    [m/s^2/sqrt(Hz)] and ``wn_drift`` [-/sqrt(s)] (:class:`slosh_toolkit.control.estimator.
    EstimatorConfig`; a smaller drift lets the filter grow sure of a wrong wn, measured)."""

    rate: float = 30.0
    latency: float = 0.05
    noise_deg: float = 0.7
    drop: float = 0.03
    seed: int = 0
    adapt_wn: bool = True
    kappa: float = 2.0
    preroll: float = 1.0
    accel_std: float = 0.003
    wn_drift: float = 0.1

    def __post_init__(self) -> None:
        from slosh_toolkit.files.limits import check

        for name in ("rate", "latency", "noise_deg", "drop", "kappa", "preroll", "accel_std", "wn_drift"):  # the bounds of the CLI's --camera-* (one table)
            check(f"camera_{name}", getattr(self, name), name=f"camera {name}")


def camera_estimator(params, Ts: float, camera: CameraConfig):
    """The filter of the camera loop (:class:`slosh_toolkit.control.estimator.SloshEstimator`) for the
    model's liquid ``params``, the period ``Ts`` [s] and the camera's settings (its noise, at
    least 0.05 deg; wn estimated unless ``adapt_wn`` is off)."""
    from slosh_toolkit.control.estimator import EstimatorConfig, SloshEstimator

    ecfg = EstimatorConfig(Ts=Ts, meas_std=max(math.radians(camera.noise_deg), math.radians(0.05)),
                           adapt_wn=camera.adapt_wn, accel_std=camera.accel_std, wn_drift=camera.wn_drift)
    return SloshEstimator(params, ecfg)


class CameraFrames:
    """The simulated camera of :class:`CameraConfig`: frames of the plant's angles taken every
    ``1 / rate`` s from ``t = 0``, each lost with probability ``drop`` or else given Gaussian
    noise of ``noise_deg`` per angle, and delivered ``latency`` s (rounded to periods) after they
    were taken (seeded: the same frames for the same seed).

    :meth:`step` is called once per command period ``k`` with the plant's pendulum state and
    returns the frames delivered at ``k``: a list of ``(t_taken [s], (dtheta, dphi) [rad])``.
    """

    def __init__(self, camera: CameraConfig, Ts: float) -> None:
        self.camera, self.Ts = camera, Ts
        self._rng = np.random.default_rng(camera.seed)
        self._pending: list = []  # (due period, time taken [s], angles)
        self._next = 0.0
        self.k = 0

    def schedule(self, n_periods: int) -> tuple[np.ndarray, np.ndarray]:
        """The frames not lost over the periods ``0 .. n_periods - 1`` as :meth:`step` takes them
        (the same draws of a fresh camera of this seed): the period each is taken at (n,) and its
        noise (n, 2) [rad]. The angles are the state's at that period plus the noise; a frame is
        delivered ``round(latency / Ts)`` periods later (the C engine's camera,
        ``codegen/runtime/slosh_loop.c``)."""
        cam = self.camera
        rng, nxt, ks, noise = np.random.default_rng(cam.seed), 0.0, [], []
        for k in range(int(n_periods)):
            t = k * self.Ts
            while nxt <= t + 1e-12:
                if rng.uniform() >= cam.drop:
                    ks.append(k)
                    noise.append(rng.normal(0, math.radians(cam.noise_deg), 2))
                nxt += 1.0 / cam.rate
        return np.asarray(ks, dtype=np.int64), np.asarray(noise, float).reshape(-1, 2)

    @property
    def latency_periods(self) -> int:
        """The periods from a frame's taking to its delivery."""
        return int(round(self.camera.latency / self.Ts))

    def step(self, p) -> list:
        """The frames delivered at this period (``p``: the plant's ``[theta, theta_dot, phi,
        phi_dot]`` now); advances to the next period."""
        cam, t = self.camera, self.k * self.Ts
        while self._next <= t + 1e-12:  # a frame is taken now (the plant's angles at this period)
            if self._rng.uniform() >= cam.drop:  # else lost
                z = np.array([p[0] - math.pi / 2, p[2]]) + self._rng.normal(0, math.radians(cam.noise_deg), 2)
                self._pending.append((self.k + self.latency_periods, t, z))
            self._next += 1.0 / cam.rate
        due = [(tf, z) for d, tf, z in self._pending if d <= self.k]
        self._pending = [f for f in self._pending if f[0] > self.k]
        self.k += 1
        return due


class LiquidFeedback:
    """The controller's liquid input each cycle (:meth:`seen`), advanced with the applied command
    (:meth:`advance`).

    Parameters
    ----------
    mode : str
        ``plant``, ``model`` or ``camera`` (module docstring).
    robot, params
        The robot and the controller's model of the liquid.
    Ts : float
        Command period [s].
    camera : CameraConfig, optional
        The simulated camera of ``camera``.
    c_filter : callable, optional
        ``c_filter(robot, est) -> filter``: the generated C filter set up like the Python one
        ``est`` (:class:`slosh_toolkit.codegen.est_binding.CEstimator`; passed by the caller, the toolkit
        never imports codegen). With it the filter's accelerations come from the plant's
        Function, as in the HIL target and the C engine, which this run then equals bit for bit.
    """

    def __init__(self, mode: str, robot, params, Ts: float, camera: CameraConfig | None = None,
                 c_filter=None) -> None:
        if mode not in FEEDBACKS:
            raise ParameterError(f"feedback must be one of {', '.join(FEEDBACKS)}, got {mode!r}")
        self.mode, self.robot, self.Ts = mode, robot, Ts
        self.camera = camera or CameraConfig()
        self.k = 0
        if mode == "model":
            from slosh_toolkit.control.plant import plant_function
            from slosh_toolkit.liquid.pendulum import rest_state

            self._f, self._prm, self._p = plant_function(robot), params.vector(), rest_state()
        elif mode == "camera":
            self.est = camera_estimator(params, Ts, self.camera)
            self.cam = CameraFrames(self.camera, Ts)
            self._acc = None
            if c_filter is not None:
                from slosh_toolkit.control.plant import plant_function

                self.est, self._acc = c_filter(robot, self.est), plant_function(robot)
                self._acc_prm = params.vector()

    def seen(self, plant) -> np.ndarray:
        """The liquid deviation ``(dtheta, dtheta_dot, dphi, dphi_dot)`` the controller uses at
        this cycle (the plant: :class:`slosh_toolkit.control.closed_loop.Plant`)."""
        from slosh_toolkit.control.closed_loop import liquid_deviation

        if self.mode == "plant":
            return liquid_deviation(plant.p)
        if self.mode == "model":
            return liquid_deviation(self._p)
        self._fuse(plant.p)
        return self.est.x[:4].copy()

    def _fuse(self, p) -> None:
        """The camera's frames delivered at this period (the pendulum state ``p`` now) into the filter."""
        for tf, z in self.cam.step(p):
            self.est.measure(tf, z)

    def observe_before(self, plant) -> None:
        """The camera watches the liquid for ``CameraConfig.preroll`` seconds before the motion,
        the robot at rest: the filter gets the frames of the liquid's free motion that ends in
        the plant's state at the start (integrated backwards from it), so that the run starts
        with the liquid the case names and an estimate that has settled."""
        if self.mode != "camera" or self.camera.preroll <= 0.0:
            return
        from slosh_toolkit.control.plant import plant_function

        f = plant_function(self.robot)
        n = int(round(self.camera.preroll / self.Ts))
        zero = np.zeros(plant.q.size)
        states = [np.asarray(plant.p, float)]
        for _ in range(n):
            states.append(np.asarray(f(states[-1], plant.q, zero, zero, plant.prm, -self.Ts)[0]).ravel())
        for p in states[:0:-1]:  # from -n Ts to -Ts
            self._fuse(p)
            self.est.predict(np.zeros(3))
            self.k += 1

    def margin(self) -> float:
        """How much the spill limit is lowered this cycle [rad]: ``kappa`` (``CameraConfig.
        kappa``) standard deviations of the estimated amplitude
        (:meth:`slosh_toolkit.control.estimator.SloshEstimator.amplitude_std`) with ``camera``; 0 otherwise
        (the plant's state is exact, the model's is what the model knows)."""
        if self.mode != "camera":
            return 0.0
        return self.camera.kappa * self.est.amplitude_std()

    def wn_for_control(self, w0: float) -> float:
        """The natural frequency the controller predicts with [rad/s]: the model's ``w0`` moved
        towards the estimate as far as the estimate's deviation says it differs,

        .. math:: \\hat w = w_0 + d \\max\\left(0, 1 - \\frac{(z\\sigma_w)^2}{d^2}\\right),
            \\quad d = w_{est} - w_0,\\ z = 2

        (a positive-part shrinkage: an estimate within two deviations of the model leaves the
        model's frequency nearly alone, one far off is taken nearly as it is)."""
        if self.mode != "camera" or self.est.x.size < 5:
            return float(w0)
        d = self.est.wn - w0
        sw = float(self.est.std()[4])
        if d == 0.0:
            return float(w0)
        return float(w0 + d * max(0.0, 1.0 - (2.0 * sw) ** 2 / (d * d)))

    def advance(self, q, qd, u) -> None:
        """The command ``u`` (n,) [rad/s^2] applied from the joint state ``(q, qd)`` over one period."""
        if self.mode == "model":
            self._p = np.asarray(self._f(self._p, q, qd, u, self._prm, self.Ts)[0]).ravel()
        elif self.mode == "camera":
            from slosh_toolkit.control.plant import integrate_joints

            u = np.asarray(u, float)
            q1, qd1 = integrate_joints(q, qd, u, self.Ts)
            if self._acc is not None:  # the plant Function's xdd, as slosh_loop.c has it
                from slosh_toolkit.liquid.pendulum import rest_state

                p, prm = rest_state(), self._acc_prm
                a0 = np.asarray(self._acc(p, q, qd, u, prm, self.Ts)[1]).ravel()
                a1 = np.asarray(self._acc(p, q1, qd1, u, prm, self.Ts)[1]).ravel()
            else:
                a0 = self.robot.jac_np(q) @ u + self.robot.jdot_qd_np(q, qd)
                a1 = self.robot.jac_np(q1) @ u + self.robot.jdot_qd_np(q1, qd1)
            self.est.predict(a0[:3], a1[:3])
        self.k += 1
