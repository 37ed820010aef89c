"""Noise levels and gust intensity read from the log itself (``"auto"`` filter settings).

A real log does not say how noisy its sensors are, and the paper defaults (a 1 cm GPS, a
0.01 m/s probe) are off by orders of magnitude. Two measures of a sampled signal ``x_i``
separate what a filter must average from what it must follow:

* the **structure function** ``D(k) = mean (x_{i+k} - x_i)^2`` over lags of ``k`` samples;
* its **nugget**: white measurement noise of std ``s`` adds ``2 s^2`` at every lag ``k >= 1``,
  while the signal's own part vanishes as ``k -> 0`` (a smooth signal as ``k^2``, a random walk
  as ``k``, von Karman turbulence as ``k^(2/3)``). Fitting ``D(k) = c0 + a k^p`` (``p`` in
  0.3-2) on the first lags gives ``s = sqrt(c0 / 2)`` whatever the signal's roughness.

On the sample survey (Table 2 noise: pitot 0.3 m/s, vanes 0.1 rad at 15 m/s, gyro 0.03 rad/s
per sample, attitude 0.01 / 0.01 / 0.02 rad, GPS 1 m) the nuggets are 0.34 / 1.49 / 1.49 m/s,
0.030 rad/s, 0.010 / 0.009 / 0.020 rad and 0.94-1.01 m. Where the signal is much rougher than
the noise (the helix's 6 m turbulence length at 20 m/s) the nugget is unresolved and comes
out near 0: callers apply a floor.

The **gust intensity** (:func:`gust_intensity`) is the random-walk drive ``q`` (m/s/sqrt(s))
that matches the direct wind triangle's increments once the nugget is removed,
``q^2(k) = (D(k) - c0) / (k dt)``, read at the lag equal to the time constant of the filter
that this very ``q`` gives, ``tau = s sqrt(dt) / q`` (the steady-state Kalman filter of a
random walk seen through white noise): turbulence is not a random walk, and its rate depends
on the time scale (von Karman: ``q^2 ~ k^(-1/3)``); the filter only cares about its own.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

#: lags (samples) of the nugget fit: short enough for the signal's part to stay small
NUGGET_LAGS = np.array([1, 2, 3, 4, 6, 8, 12, 16])


def structure_function(x, lags) -> np.ndarray:
    """``D(k) = mean_i (x_{i+k} - x_i)^2`` per column (NaN pairs skipped), shape (lags, cols)."""
    x = np.asarray(x, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    out = np.full((len(lags), x.shape[1]), np.nan)
    for r, k in enumerate(lags):
        if k < len(x):
            d = x[k:] - x[:-k]
            with np.errstate(invalid="ignore"):
                out[r] = np.nanmean(d * d, axis=0) if np.isfinite(d).any() else np.nan
    return out


def _fit_nugget(d: np.ndarray, lags: np.ndarray) -> float:
    """``c0`` of ``D(k) = c0 + a k^p`` (relative least squares; c0, a >= 0; p in 0.3-2)."""
    ok = np.isfinite(d) & (d > 0)
    if np.count_nonzero(ok) < 4:
        return math.nan
    d, lags = d[ok], lags[ok].astype(np.float64)
    scale = d[0]

    def resid(c):
        return (c[0] + c[1] * lags ** c[2]) * scale / d - 1.0

    res = least_squares(resid, [0.5, 0.5, 1.0], bounds=([0, 0, 0.3], [np.inf, np.inf, 2.0]))
    return float(res.x[0] * scale)


def white_noise_std(x, lags=NUGGET_LAGS) -> np.ndarray:
    """Std of the white noise on each column of ``x`` (the signal's units), from the nugget.

    ``x`` is sampled at a roughly constant rate; gaps only cost pairs. NaN where fewer than four
    lags have data.
    """
    lags = np.asarray(lags)
    D = structure_function(x, lags)
    return np.sqrt(np.array([_fit_nugget(D[:, j], lags) for j in range(D.shape[1])]) / 2.0)


def rotation_increments(q: np.ndarray, k: int) -> np.ndarray:
    """Body-frame rotation vectors ``log(q_i^-1 q_{i+k})`` (rad) of unit quaternions w, x, y, z."""
    a, b = q[:-k], q[k:]
    w = np.sum(a * b, axis=1)
    v = a[:, 0:1] * b[:, 1:4] - b[:, 0:1] * a[:, 1:4] - np.cross(a[:, 1:4], b[:, 1:4])
    n = np.linalg.norm(v, axis=1)
    ang = 2.0 * np.arctan2(n, np.abs(w))  # the shorter rotation (q and -q are the same)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(n > 1e-12, ang / n, 2.0) * np.sign(np.where(w == 0, 1.0, w))
    return v * f[:, None]


def attitude_noise_std(q, lags=NUGGET_LAGS) -> np.ndarray:
    """White-noise std (rad) of a logged attitude per body axis, from its rotation increments."""
    q = np.asarray(q, dtype=np.float64)
    D = np.full((len(lags), 3), np.nan)
    for r, k in enumerate(lags):
        if k < len(q):
            d = rotation_increments(q, int(k))
            D[r] = np.nanmean(d * d, axis=0)
    return np.sqrt(np.array([_fit_nugget(D[:, j], np.asarray(lags)) for j in range(3)]) / 2.0)


def gust_intensity(
    w, dt: float, noise_std: float, max_lag_s: float = 10.0, floor: float = 0.0
) -> tuple[float, float]:
    """Random-walk drive (m/s/sqrt(s)) of a wind series, at the filter's own time scale.

    Parameters
    ----------
    w : (n, 3) array
        Wind samples (m/s), e.g. the direct wind triangle at the probe times, about ``dt``
        apart.
    dt : float
        Their spacing (s).
    noise_std : float
        White-noise std of ``w`` per axis (m/s), e.g. the nugget of ``w``.
    max_lag_s : float
        Longest lag looked at (s): beyond it the drive is read there.
    floor : float
        Smallest drive returned.

    Returns
    -------
    q, tau : float
        The drive and the time scale (s) it was read at.
    """
    w = np.asarray(w, dtype=np.float64)
    kmax = max(2, int(max_lag_s / dt))
    lags = np.unique(np.round(np.geomspace(1, kmax, 40)).astype(int))
    lags = lags[lags < len(w)]
    if len(lags) == 0:
        return floor, math.nan
    D = np.nanmean(structure_function(w, lags), axis=1)
    q2 = np.clip(D - 2.0 * noise_std**2, 0.0, None) / (lags * dt)
    tau_lag = lags * dt
    for r in range(len(lags)):
        q = math.sqrt(q2[r])
        tau_filter = noise_std * math.sqrt(dt) / q if q > 0 else math.inf
        if tau_filter <= tau_lag[r]:
            return max(q, floor), float(tau_lag[r])
    return max(math.sqrt(q2[-1]), floor), float(tau_lag[-1])
