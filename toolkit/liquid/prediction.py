"""The slosh a given container motion will cause (``slosh predict``).

A user checks an existing robot program for spills before running it: the container path
(time and position) is differentiated twice to the fulcrum acceleration, the nonlinear
pendulum of :mod:`slosh_toolkit.liquid.pendulum` is integrated through it, and on after the path ends with the
container at rest, because the liquid can still spill after the robot stops.

Differentiation
---------------
The path is resampled on a uniform grid (its median step; linear interpolation where the
samples are not uniform), then differentiated twice by a Savitzky-Golay filter (cubic local
polynomials over a window of ``smooth`` seconds, at least 5 samples). The container is taken as
at rest before the first and after the last sample (the signal is padded with its end values),
as a robot program starts and ends at standstill. Smoothing with a window ``w`` attenuates the
acceleration at the sloshing frequency by about ``(wn w)^2 / 60`` for the cubic fit (measured on
a sine: 0.5 % at 25 rad/s with the default 20 ms window at 500 Hz, 2.7 % with 50 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from slosh_toolkit.errors import DataError, ParameterError, check_positive
from slosh_toolkit.files.limits import LIMITS
from slosh_toolkit.liquid.paths import check_path
from slosh_toolkit.liquid.pendulum import SloshParams, rest_state, simulate_nonlinear, sloshing_angle

__all__ = ["Prediction", "fulcrum_acceleration", "predict", "resample_uniform", "yaw_rate", "check_samples",
           "settle_samples"]

MAX_SETTLE = 30.0  # s: the longest free sloshing integrated after the path ends
SETTLE_FRACTION = 0.01  # stop when the amplitude decayed below this fraction of the peak


@dataclass(frozen=True)
class Prediction:
    """Predicted sloshing along a container path.

    Attributes
    ----------
    t : (N,) ndarray
        Time [s], uniform, starting at the path's first sample.
    alpha : (N,) ndarray
        Sloshing angle [rad].
    theta, phi : (N,) ndarray
        Pendulum angles [rad] (eq. 4.6; theta = pi/2 at rest).
    acc : (N, 3) ndarray
        Fulcrum acceleration used [m/s^2] (zero after the path ends).
    t_end : float
        Time at which the path ends [s].
    params : SloshParams
    radius : float or None
        Container radius [m], when known.
    """

    t: np.ndarray
    alpha: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    acc: np.ndarray
    t_end: float
    params: SloshParams
    radius: float | None = None
    settings: dict = field(default_factory=dict)
    wall: np.ndarray | None = None
    model: str = "pendulum"

    @property
    def wall_height(self) -> np.ndarray:
        """Height of the liquid on the wall above the rest level [m]: the model's highest point over
        the circumference (:func:`slosh_toolkit.liquid.models.wall_height`), ``R tan(alpha)`` for
        the pendulum."""
        if self.radius is None:
            raise ParameterError("the wall height needs the container radius, which is not set")
        if self.wall is not None:
            return self.wall
        return self.radius * np.tan(np.minimum(self.alpha, np.radians(89.0)))

    def summary(self) -> dict:
        """Peak angle and wall height with their times (rad, m, s) as a JSON-ready dict."""
        k = int(np.argmax(self.alpha))
        out = {
            "peak_alpha": float(self.alpha[k]),
            "peak_alpha_deg": math.degrees(float(self.alpha[k])),
            "t_peak_alpha": float(self.t[k]),
            "t_end_of_motion": float(self.t_end),
            "t_final": float(self.t[-1]),
            "wn": self.params.wn,
            "xi": self.params.xi,
            "model": self.model,
        }
        after = self.t >= self.t_end
        if np.any(after):
            out["peak_alpha_after_stop"] = float(np.max(self.alpha[after]))
        if self.radius is not None:
            h = self.wall_height
            j = int(np.argmax(h))
            out["peak_wall_height"] = float(h[j])
            out["t_peak_wall_height"] = float(self.t[j])
            out["radius"] = self.radius
        return out


def resample_uniform(t: np.ndarray, pos: np.ndarray, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Resample a path on a uniform grid.

    Parameters
    ----------
    t : (N,) ndarray
        Strictly increasing times [s].
    pos : (N, 3) ndarray
        Positions [m].
    dt : float, optional
        Grid step [s]; the median sample interval by default.

    Returns
    -------
    tu : (M,) ndarray, pos_u : (M, 3) ndarray
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    steps = np.diff(t)
    h = float(np.median(steps)) if dt is None else check_positive("time step", dt, "s")
    if np.allclose(steps, h, rtol=1e-6, atol=1e-9):
        return t, pos  # already uniform: the arrays themselves (nothing here writes into them)
    n = int(math.floor((t[-1] - t[0]) / h + 1e-9)) + 1
    tu = t[0] + h * np.arange(n)
    return tu, np.column_stack([np.interp(tu, t, pos[:, i]) for i in range(pos.shape[1])])


def fulcrum_acceleration(t: np.ndarray, pos: np.ndarray, smooth: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Second derivative of a uniformly sampled path by Savitzky-Golay differentiation.

    Parameters
    ----------
    t : (N,) ndarray
        Uniform times [s].
    pos : (N, 3) ndarray
        Positions [m].
    smooth : float
        Window length [s]; rounded to an odd number of samples, at least 5.

    Returns
    -------
    t : (N,) ndarray, acc : (N, 3) ndarray [m/s^2]
    """
    check_positive("smoothing window", smooth, "s")
    return t, _derivative(t, pos, smooth, 2)


def _derivative(t: np.ndarray, y: np.ndarray, smooth: float, deriv: int, out: np.ndarray | None = None) -> np.ndarray:
    """The ``deriv``-th derivative of the columns of ``y`` (N, k) sampled at the uniform times
    ``t``: cubic Savitzky-Golay over ``smooth`` seconds (an odd number of samples, at least 5), the
    container at rest before the first and after the last sample (the ends repeated); written
    into ``out`` (N, k) when given."""
    h = float(t[1] - t[0])
    win = max(5, int(round(smooth / h)) | 1)
    pad = win
    out = np.empty(y.shape) if out is None else out
    for j in range(y.shape[1]):  # column by column: the memory of one padded column at a time
        padded = np.concatenate([np.repeat(y[:1, j], pad), y[:, j], np.repeat(y[-1:, j], pad)])
        out[:, j] = savgol_filter(padded, win, 3, deriv=deriv, delta=h, mode="nearest")[pad:-pad]
    return out


def _amplitude(P: np.ndarray, params: SloshParams) -> np.ndarray:
    """Linear free-oscillation amplitude of each state row (rad)."""
    s, wd = params.sigma, params.wd
    d_th, d_thd = P[:, 0] - math.pi / 2, P[:, 1]
    d_ph, d_phd = P[:, 2], P[:, 3]
    a_th = np.hypot(d_th, (d_thd + s * d_th) / wd)
    a_ph = np.hypot(d_ph, (d_phd + s * d_ph) / wd)
    return np.hypot(a_th, a_ph)


def _settle(T, A, P, m: int, params: SloshParams, settle: float | None, step: float, integrate):
    """The free sloshing after the path (its ``m`` samples at the start of the arrays ``T`` (n,),
    ``A`` (n, 3), zero beyond, and ``P`` (n, 4), n from :func:`settle_samples`), in 2 s chunks: for
    ``settle`` s, or (None) until the amplitude falls below SETTLE_FRACTION of its peak, at most
    MAX_SETTLE s; ``integrate(t, acc, p0)`` is the model's integration (the one of the path).
    Returns the arrays cut to the samples used."""
    if settle is None:
        peak = float(np.max(_amplitude(P[:m], params)))
        budget = MAX_SETTLE
    else:
        peak, budget = math.inf, settle
    chunk = 2.0
    elapsed = 0.0
    while elapsed < budget - 1e-12:
        amp_now = float(_amplitude(P[m - 1:m], params)[0])
        if settle is None and amp_now <= SETTLE_FRACTION * peak:
            break
        span = min(chunk, budget - elapsed)
        n = max(1, int(round(span / step)))
        tt = T[m - 1] + step * np.arange(n + 1)
        Pn = integrate(tt, np.zeros((n + 1, 3)), P[m - 1])
        T[m:m + n], P[m:m + n] = tt[1:], Pn[1:]
        m += n
        elapsed += n * step
    return T[:m], A[:m], P[:m]


def check_samples(t: np.ndarray, step: float, settle: float | None) -> int:
    """The number of samples a prediction of the path sampled at ``t`` integrates at ``step`` [s]
    (its uniform grid and the longest settling after it), or :class:`ParameterError` when that is
    beyond ``LIMITS["prediction_samples"]`` (time and memory grow with it)."""
    lim = LIMITS["prediction_samples"]
    if not step >= LIMITS["path_step"].lo:
        raise ParameterError(f"the path's time step {step:.3g} s is below {LIMITS['path_step'].lo:g} s")
    span = float(t[-1] - t[0])
    budget = MAX_SETTLE if settle is None else settle
    if (span + budget) / step > lim.hi:  # before counting: the count itself would take long
        raise ParameterError(f"the prediction would integrate {(span + budget) / step:.3g} samples ({span:.6g} s of "
                             f"path and {budget:g} s of settling at {step:.3g} s), more than {lim.hi:.0f}")
    return int(math.floor(span / step + 1e-9)) + 1 + settle_samples(budget, step)


def settle_samples(budget: float, step: float) -> int:
    """The most samples :func:`_settle` appends for ``budget`` seconds at ``step`` (its 2 s chunks
    rounded to whole steps)."""
    n, elapsed = 0, 0.0
    while elapsed < budget - 1e-12:
        k = max(1, int(round(min(2.0, budget - elapsed) / step)))
        n += k
        elapsed += k * step
    return n


def predict(t: np.ndarray, pos: np.ndarray, params: SloshParams, radius: float | None = None,
            settle: float | None = None, smooth: float = 0.02, max_step: float = 0.005,
            model=None, fill: float | None = None, quat: np.ndarray | None = None,
            pivot_height: float = 0.0) -> Prediction:
    """Predict the sloshing caused by a container path.

    Parameters
    ----------
    t : (N,) ndarray
        Strictly increasing times [s], N >= 5.
    pos : (N, 3) ndarray
        Container (fulcrum) positions x, y, z in the world frame [m].
    params : SloshParams
    radius : float, optional
        Container radius [m] for the wall height.
    settle : float, optional
        Seconds of free sloshing to integrate after the path ends. By default: until the
        amplitude has decayed below 1 % of its peak, at most 30 s.
    smooth : float
        Savitzky-Golay window [s] (see the module notes).
    max_step : float
        Largest integration step [s]; finer paths are integrated at their own step.
    model : LiquidModel or str, optional
        The liquid model (:mod:`slosh_toolkit.liquid.models`; the thesis's ``pendulum`` by default).
    fill : float, optional
        Fill depth [m] (the ``modal`` wall height needs it).
    quat : (N, 4) ndarray, optional
        The container's orientation quaternions ``(qx, qy, qz, qw)`` at ``t``: the yaw rate of a
        model with ``rotation``, and, where the container's axis leaves the vertical by more than
        :data:`slosh_toolkit.liquid.paths.MAX_UPRIGHT_TILT`, the tilting container's model
        (:mod:`slosh_toolkit.liquid.tilt`: ``alpha`` and the wall height from the container's axis;
        a tilt beyond :data:`slosh_toolkit.liquid.tilt.MAX_TILT` is refused).
    pivot_height : float
        [m] where the pendulum's pivot sits on the container's axis above the path's point (the
        tilting container's model only; chosen on the real tilted recordings, docs/validation.md).

    Returns
    -------
    Prediction
    """
    t, pos = check_path(t, pos)
    if radius is not None:
        check_positive("radius", radius, "m")
    if settle is not None and (not math.isfinite(settle) or settle < 0):
        raise ParameterError(f"settle time must be >= 0 s, got {settle:.6g} s")
    step = min(float(np.median(np.diff(t))), check_positive("max step", max_step, "s"))
    check_samples(t, step, settle)
    substeps = max(1, int(math.ceil(step * params.wn / 0.1)))
    from slosh_toolkit.liquid.models import get_model, simulate_model, wall_height

    lm = get_model(model) if isinstance(model, str) else (model or get_model("pendulum"))
    if lm.nonlinear:
        prm5 = np.array([params.wn, params.xi, params.g, lm.xi2, lm.soft])

        def integrate(tt, a, p0, out=None):
            return simulate_model(tt, a, prm5, p0, substeps, out=out)
    else:
        def integrate(tt, a, p0, out=None):
            return simulate_nonlinear(tt, a, params, p0, substeps=substeps, out=out)

    # one allocation of every array for the path and the longest settling after it: the memory
    # of the result, without a copy per stage (the path's own arrays are not written)
    tu, pu = resample_uniform(t, pos, step)
    m = tu.size
    n = m + settle_samples(MAX_SETTLE if settle is None else settle, step)
    T, A, P = np.empty(n), np.zeros((n, 3)), np.empty((n, 4))
    T[:m] = tu
    _derivative(tu, pu, smooth, 2, out=A[:m])
    del pu
    tilt = _tilting(t, tu, quat, step, smooth, A[:m], pivot_height)  # the pivot's acceleration into A
    integrate(T[:m], A[:m], rest_state(), out=P[:m])
    t_end = float(tu[-1])
    T, A, P = _settle(T, A, P, m, params, settle, step, integrate)
    if tilt is not None:
        return _tilted_prediction(T, A, P, m, tilt, t_end, params, radius, lm, fill,
                                  {"smooth": smooth, "step": step, "substeps": substeps, "settle": settle, "fill": fill,
                                   "pivot_height": pivot_height})
    alpha = np.empty(T.size)
    for s in range(0, T.size, 1 << 16):  # in blocks: the memory of a block's temporaries
        alpha[s:s + (1 << 16)] = sloshing_angle(P[s:s + (1 << 16), 0], P[s:s + (1 << 16), 2])
    if not np.all(np.isfinite(alpha)):
        raise DataError("the predicted sloshing diverged (is the path's acceleration physical?)")
    wall = None
    if radius is not None:
        wz = None
        if lm.rotation and quat is not None:  # on the path's grid, at rest after it
            _, yu = resample_uniform(t, _yaw(quat, t.size)[:, None], step)
            wz = np.zeros(T.size)
            wz[:m] = _derivative(tu, yu, smooth, 1)[:, 0]
        wall = wall_height(P, A, wz, lm, params.wn, radius, fill, params.g)
    return Prediction(t=T, alpha=alpha, theta=P[:, 0], phi=P[:, 2], acc=A, t_end=t_end,
                      params=params, radius=radius,
                      settings={"smooth": smooth, "step": step, "substeps": substeps,
                                "settle": settle, "fill": fill}, wall=wall, model=lm.name)


def _tilting(t, tu, quat, step: float, smooth: float, acc: np.ndarray, h: float):
    """For a path whose container tilts (beyond MAX_UPRIGHT_TILT): its orientations ``Rm`` and axial
    spin on the uniform grid ``tu``, with ``acc`` (the path point's acceleration) replaced in place
    by the pivot's (:mod:`slosh_toolkit.liquid.tilt`); None for an upright one (today's model)."""
    from slosh_toolkit.liquid.paths import MAX_UPRIGHT_TILT, container_tilt
    from slosh_toolkit.liquid import tilt as tl

    if quat is None:
        return None
    q = np.asarray(quat, float)
    if q.shape != (t.size, 4) or not np.all(np.isfinite(q)):
        raise DataError(f"the orientation must be (N, 4) finite quaternions at the path's {t.size} times, "
                        f"got shape {q.shape}")
    beta = container_tilt(q / np.linalg.norm(q, axis=1, keepdims=True))
    if not float(np.max(beta)) > MAX_UPRIGHT_TILT:
        return None
    tl.check_tilt(t, beta)
    _, qu = resample_uniform(t, tl.continuous_quaternions(q), step)
    qu /= np.linalg.norm(qu, axis=1, keepdims=True)
    om, omd = tl.angular_rates(qu, _derivative(tu, qu, smooth, 1), _derivative(tu, qu, smooth, 2))
    Rm = tl.rotation_matrices(qu)
    acc[:] = tl.pivot_acceleration(acc, Rm, om, omd, float(h))
    return {"Rm": Rm, "spin": np.sum(om * Rm[:, :, 2], axis=1), "max_tilt": float(np.max(beta))}


def _tilted_prediction(T, A, P, m: int, tilt: dict, t_end: float, params, radius, lm, fill, settings) -> Prediction:
    """The :class:`Prediction` of a tilting container (:mod:`slosh_toolkit.liquid.tilt`): the angle and
    the wall height from the container's axis; at rest in its last orientation after the path."""
    from slosh_toolkit.liquid.models import modal_gain
    from slosh_toolkit.liquid.tilt import tilted_wall

    n = T.size
    Rm = np.empty((n, 3, 3))
    Rm[:m], Rm[m:] = tilt["Rm"], tilt["Rm"][-1]
    spin = np.zeros(n)
    spin[:m] = tilt["spin"]
    K = 1.0
    if lm.wall == "modal" and radius is not None:
        if fill is None:
            raise ParameterError(f"the {lm.name!r} model's wall height needs the fill depth (--fill or the params "
                                 "file's fill)")
        K = modal_gain(params.wn, radius, fill, params.g)
    wall, alpha = tilted_wall(P, A, Rm, spin if lm.rotation else None, K, 1.0 if radius is None else radius,
                              lm.rotation, params.g)
    if not np.all(np.isfinite(alpha)):
        raise DataError("the predicted sloshing diverged (is the path's acceleration physical?)")
    return Prediction(t=T, alpha=alpha, theta=P[:, 0], phi=P[:, 2], acc=A, t_end=t_end, params=params, radius=radius,
                      settings={**settings, "max_tilt": tilt["max_tilt"]}, wall=wall if radius is not None else None,
                      model=lm.name)


def _yaw(quat, n: int) -> np.ndarray:
    """The unwrapped yaw [rad] about the world vertical of ``n`` orientation quaternions
    ``(qx, qy, qz, qw)``: ``atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))``."""
    q = np.asarray(quat, float)
    if q.shape != (n, 4) or not np.all(np.isfinite(q)):
        raise DataError(f"the orientation must be (N, 4) finite quaternions at the path's {n} times, "
                        f"got shape {q.shape}")
    x, y, z, w = q.T
    return np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def yaw_rate(t: np.ndarray, quat: np.ndarray, smooth: float = 0.02) -> np.ndarray:
    """The container's yaw rate [rad/s] about the world vertical from its orientation quaternions
    ``(qx, qy, qz, qw)`` (N, 4) at the uniform times ``t`` (N,) [s]: the unwrapped yaw
    differentiated as the path is (:func:`fulcrum_acceleration`'s filter, first derivative)."""
    t = np.asarray(t, float)
    return _derivative(t, _yaw(quat, t.size)[:, None], check_positive("smoothing window", smooth, "s"), 1)[:, 0]
