"""The thesis's identification (Sec. 5.2.1): peaks of |y|, least squares on log(peaks) for the
decay rate sigma, the interval between peaks for the damped frequency wd (eq. 5.2).

Also the preprocessing shared with the Kalman method: a rough frequency (Lomb-Scargle, which
takes irregular samples), the start of the free decay, and a robust outlier screen.

Details beyond the thesis, each needed on camera data:

- outliers are screened before peak picking: each sample is compared with a least-squares
  sinusoid of the rough frequency fitted to its neighbours within +-1 period; residuals beyond
  5 robust standard deviations are dropped;
- each peak's time and height come from a least-squares sinusoid through the samples within a
  third of a period (the largest sample alone is lifted by the noise);
- only peaks above 4 noise standard deviations enter the log fit, weighted by peak^2 (the
  noise biases small peaks upward, which would flatten the envelope and under-estimate xi);
- ``wd`` is the slope of a least-squares line through the peak times against their half-period
  index (the thesis's ``(t_n - t_1) / (n - 1)`` uses the end points only), and
  ``wn = sqrt(wd^2 + sigma^2)`` (the thesis takes ``wn ~ wd``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from toolkit.errors import DataError

__all__ = ["EnvelopeResult", "rough_frequency", "free_decay_start", "screen_outliers", "envelope_fit",
           "W_MIN", "W_MAX"]

W_MIN, W_MAX = 2.0, 200.0  # rad/s: the range searched for the sloshing frequency


@dataclass(frozen=True)
class EnvelopeResult:
    """Result of the envelope method on one run.

    Attributes
    ----------
    wn, xi : float
        Natural frequency [rad/s] and damping ratio [-].
    wn_se, xi_se : float
        Standard errors from the two regressions.
    sigma, wd : float
        Decay rate [1/s] and damped frequency [rad/s].
    peak_t, peak_y : ndarray
        Peaks used (times [s], |y| above the offset).
    offset : float
        Signal offset removed.
    noise : float
        Robust noise standard deviation (signal units).
    amp0 : float
        Envelope amplitude at the first peak's time (signal units).
    """

    wn: float
    xi: float
    wn_se: float
    xi_se: float
    sigma: float
    wd: float
    peak_t: np.ndarray
    peak_y: np.ndarray
    offset: float
    noise: float
    amp0: float
    extra: dict = field(default_factory=dict)


def rough_frequency(t: np.ndarray, y: np.ndarray, w_min: float = W_MIN, w_max: float = W_MAX) -> float:
    """Dominant angular frequency [rad/s] by a Lomb-Scargle periodogram (irregular samples)."""
    from scipy.signal import lombscargle

    yc = y - np.mean(y)
    span = t[-1] - t[0]
    if span <= 0:
        raise DataError("the recording spans no time")
    w_max = min(w_max, 0.95 * math.pi / float(np.median(np.diff(t))))  # below the Nyquist frequency
    # a coarse grid finer than the periodogram's resolution (2 pi / span), then a fine one
    step = min(0.25 * 2 * math.pi / span, (w_max - w_min) / 200)
    w = np.arange(w_min, w_max, step)
    pw = lombscargle(t, yc, w)
    k = int(np.argmax(pw))
    w = np.linspace(max(w_min, w[k] - 2 * step), min(w_max, w[k] + 2 * step), 201)
    pw = lombscargle(t, yc, w)
    k = int(np.argmax(pw))
    if 0 < k < w.size - 1:
        a, b, c = pw[k - 1], pw[k], pw[k + 1]
        den = a - 2 * b + c
        if den < 0:
            return float(w[k] + 0.5 * (a - c) / den * (w[1] - w[0]))
    return float(w[k])


def _window_envelope(t: np.ndarray, y: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Robust amplitude per window of one period: (window start times, amplitude)."""
    edges = np.arange(t[0], t[-1], period)
    centre = np.median(y)
    starts, amps = [], []
    for a in edges:
        sel = (t >= a) & (t < a + period)
        if sel.sum() >= 3:
            starts.append(a)
            amps.append(np.median(np.abs(y[sel] - centre)) / math.sqrt(0.5))  # A of a sinusoid
    return np.asarray(starts), np.asarray(amps)


def free_decay_start(t: np.ndarray, y: np.ndarray, wd: float) -> float:
    """Time at which the free decay starts: after the largest swing and, while the amplitude is
    still above half that swing, after any lasting drop of the per-period amplitude below 30 %
    (the end of a forced motion, whose swing is larger than the free one: a free decay loses at
    most half its amplitude per period for xi < 0.1), plus half a period.

    The amplitude of each one-period window is estimated robustly from the median of |y|."""
    period = 2 * math.pi / wd
    starts, amps = _window_envelope(t, y, period)
    if amps.size < 3:
        return float(t[0])
    k = int(np.argmax(amps))
    start = starts[k]
    for j in range(k, amps.size - 1):
        if amps[j] < 0.5 * amps[k]:
            break
        if np.median(amps[j + 1:j + 4]) < 0.3 * amps[j]:  # a lasting drop, not a noisy window
            start = starts[j + 1]
    return float(min(start + 0.5 * period, t[-1]))


def screen_outliers(t: np.ndarray, y: np.ndarray, wd: float, k: float = 5.0) -> tuple[np.ndarray, float]:
    """Mask of inliers (True) and the robust noise standard deviation.

    Each sample is compared with the least-squares sinusoid ``a cos(wd t) + b sin(wd t) + c``
    of its neighbours within +-1 period (itself excluded).
    """
    period = 2 * math.pi / wd
    n = t.size
    res = np.full(n, np.nan)
    lo = np.searchsorted(t, t - period)
    hi = np.searchsorted(t, t + period)
    for i in range(n):
        idx = np.r_[lo[i]:i, i + 1:hi[i]]
        if idx.size < 5:
            continue
        tt = t[idx] - t[i]
        A = np.column_stack([np.cos(wd * tt), np.sin(wd * tt), np.ones_like(tt)])
        coef, *_ = np.linalg.lstsq(A, y[idx], rcond=None)
        res[i] = y[i] - (coef[0] + coef[2])
    ok = np.isfinite(res)
    if ok.sum() < 5:
        return np.ones(n, dtype=bool), float(np.std(y))
    mad = np.median(np.abs(res[ok] - np.median(res[ok])))
    noise = 1.4826 * mad
    inl = ~ok | (np.abs(res - np.median(res[ok])) <= k * max(noise, 1e-12))
    # the first pass is polluted by the outliers themselves: once more on the inliers
    if inl.sum() < n:
        r2 = res[inl & ok]
        noise = 1.4826 * np.median(np.abs(r2 - np.median(r2)))
        inl = ~ok | (np.abs(res - np.median(r2)) <= k * max(noise, 1e-12))
    return inl, float(noise)


def _parabola_peak(t3: np.ndarray, y3: np.ndarray) -> tuple[float, float]:
    """Vertex of the parabola through three points (time, value); the middle point if flat."""
    A = np.column_stack([t3**2, t3, np.ones(3)])
    try:
        a, b, c = np.linalg.solve(A, y3)
    except np.linalg.LinAlgError:
        return float(t3[1]), float(y3[1])
    if a >= 0:
        return float(t3[1]), float(y3[1])
    tv = -b / (2 * a)
    if not (t3[0] <= tv <= t3[2]):
        return float(t3[1]), float(y3[1])
    return float(tv), float(c - b * b / (4 * a))


def _local_peak(t: np.ndarray, y: np.ndarray, i: int, wd: float) -> tuple[float, float]:
    """Time and height of the peak near sample ``i``: a least-squares sinusoid of frequency
    ``wd`` through the samples within a third of a period, whose crest is the peak.

    Averaging the neighbouring samples keeps the noise from lifting the peak, which the largest
    sample (or a parabola through it) would do, by about 0.85 noise standard deviations at
    camera rates; with fewer than 4 samples the parabola through three is used."""
    reach = (2 * math.pi / wd) / 3
    sel = np.flatnonzero(np.abs(t - t[i]) <= reach)
    if sel.size < 4:
        return _parabola_peak(t[i - 1:i + 2], np.sign(y[i]) * y[i - 1:i + 2])
    tt = t[sel] - t[i]
    A = np.column_stack([np.cos(wd * tt), np.sin(wd * tt)])
    (a, b), *_ = np.linalg.lstsq(A, np.sign(y[i]) * y[sel], rcond=None)
    return float(t[i] + math.atan2(b, a) / wd), float(math.hypot(a, b))


def find_peaks_abs(t: np.ndarray, y: np.ndarray, wd: float, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Peaks of |y|: the largest |y| in each half period between zero crossings, refined."""
    half = math.pi / wd
    a = np.abs(y)
    cand = [i for i in range(1, y.size - 1) if a[i] >= a[i - 1] and a[i] >= a[i + 1] and a[i] > floor]
    # keep the largest candidate of each run of same-sign samples (one per half period)
    peaks = []
    for i in cand:
        if peaks and np.sign(y[i]) == np.sign(y[peaks[-1]]) and t[i] - t[peaks[-1]] < 0.75 * half:
            if a[i] > a[peaks[-1]]:
                peaks[-1] = i
            continue
        peaks.append(i)
    pt, py = [], []
    for i in peaks:
        tv, yv = _local_peak(t, y, i, wd)
        pt.append(tv)
        py.append(yv)
    return np.asarray(pt), np.asarray(py)


def _wls_line(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares line ``y = c0 x + c1``: coefficients, their covariance, residuals."""
    A = np.column_stack([x, np.ones(x.size)])
    sw = np.sqrt(w / np.mean(w))
    coef, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
    r = y - A @ coef
    dof = max(x.size - 2, 1)
    cov = np.linalg.inv((A * sw[:, None]).T @ (A * sw[:, None])) * float(np.sum((r * sw) ** 2)) / dof
    return coef, cov, r


def envelope_fit(t: np.ndarray, y: np.ndarray, wd_guess: float, noise: float | None = None,
                 inliers: np.ndarray | None = None) -> EnvelopeResult:
    """The thesis's method on one free decay (already cropped to the free part).

    Raises
    ------
    DataError
        Fewer than 4 usable peaks, or no decay (sigma <= 0).
    """
    if inliers is None:
        inliers, noise_est = screen_outliers(t, y, wd_guess)
        noise = noise_est if noise is None else noise
    t, y = t[inliers], y[inliers]
    offset = float(np.median(y))
    yc = y - offset
    floor = 4.0 * (noise or 0.0)
    pt, py = find_peaks_abs(t, yc, wd_guess, floor)
    if pt.size < 4:
        raise DataError(f"only {pt.size} peaks above the noise floor in the free decay: too short or too noisy "
                        "(a free decay needs at least two periods above the noise)")
    # log-linear LS weighted by peak^2 (the variance of log(peak) is noise^2 / peak^2), with
    # rejection of peaks that do not fit the line (outliers the screen let through)
    keep = np.ones(pt.size, dtype=bool)
    logp = np.log(py)
    for _ in range(3):
        coef, cov, r = _wls_line(pt[keep], logp[keep], py[keep] ** 2)
        resid = (logp - (coef[0] * pt + coef[1])) * py
        s = 1.4826 * np.median(np.abs(resid[keep])) + 1e-300
        new = np.abs(resid) <= 4 * s
        if new.sum() < 4 or np.array_equal(new, keep):
            break
        keep = new
    pt_k, py_k = pt[keep], py[keep]
    coef, cov, _ = _wls_line(pt_k, logp[keep], py_k**2)
    slope = coef[0]
    sigma, sigma_se = -slope, math.sqrt(cov[0, 0])
    if not sigma > 0:
        raise DataError(f"the oscillation does not decay in the window (fitted decay rate {sigma:.3g} 1/s): "
                        "no free decay, or the window holds the forced motion (use --start)")
    half = math.pi / wd_guess
    idx = np.round((pt_k - pt_k[0]) / half)
    B = np.column_stack([idx, np.ones(idx.size)])
    c2, *_ = np.linalg.lstsq(B, pt_k, rcond=None)
    r2 = pt_k - B @ c2
    cov2 = np.linalg.inv(B.T @ B) * (r2 @ r2) / max(idx.size - 2, 1)
    half_period, hp_se = c2[0], math.sqrt(cov2[0, 0])
    wd = math.pi / half_period
    wd_se = wd * hp_se / half_period
    wn = math.hypot(wd, sigma)
    xi = sigma / wn
    wn_se = math.hypot(wd * wd_se, sigma * sigma_se) / wn
    xi_se = xi * math.hypot(sigma_se / sigma, wn_se / wn)
    return EnvelopeResult(wn=wn, xi=xi, wn_se=wn_se, xi_se=xi_se, sigma=sigma, wd=wd, peak_t=pt_k, peak_y=py_k,
                          offset=offset, noise=float(noise or 0.0), amp0=float(math.exp(coef[1] + slope * pt_k[0])),
                          extra={"peaks_rejected": int((~keep).sum()), "peaks_used": int(keep.sum())})
