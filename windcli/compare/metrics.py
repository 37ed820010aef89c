"""Error metrics of wind estimates against a truth, on samples already paired in time.

Inputs are blowing-to NED components (m/s), ``(n, 2)`` (north, east) or ``(n, 3)`` (north,
east, down), one row per paired sample; NaN rows are left out. The horizontal speed is
``hypot(wind_n, wind_e)``; the direction is the meteorological FROM direction, clockwise
from north (:func:`windcli.geometry.direction_from`), and only enters where the truth's
horizontal speed exceeds ``min_speed`` (the direction of a calm is noise).

Errors are estimate minus truth. The speed figures are those of paper 001's Table IV (mean
error and RMSE of the horizontal wind speed); the mean absolute error is given beside the
signed mean.

Keys of :func:`wind_metrics` (units):

``samples`` (1), ``duration`` (s, first to last paired sample, when times are given),
``speed_mean_error``, ``speed_mae``, ``speed_rmse``, ``speed_corr``;
``n_mean_error``, ``n_rmse``, ``n_corr`` and the same for ``e`` and ``d`` (m/s, 1; the ``d``
ones NaN without vertical components on both sides); ``direction_mae_deg``,
``direction_mean_error_deg`` (deg, estimate minus truth wrapped to -180..180, positive
clockwise), ``direction_samples`` (1); ``truth_speed_mean``, ``truth_speed_std``,
``est_speed_mean``, ``est_speed_std`` (m/s); ``truth_direction_deg``, ``est_direction_deg``
(deg FROM, of the mean vectors).
"""

from __future__ import annotations

import math

import numpy as np

from windcli.geometry import direction_from

#: Truth horizontal speed (m/s) below which direction errors are left out.
DIRECTION_MIN_SPEED = 1.0

COMPONENTS = ("n", "e", "d")


def angle_difference(a, b) -> np.ndarray:
    """``a - b`` wrapped to [-pi, pi), rad."""
    return np.mod(np.asarray(a, float) - np.asarray(b, float) + np.pi, 2 * np.pi) - np.pi


def correlation(x, y) -> float:
    """Pearson correlation of the finite pairs; NaN with fewer than 3 or a constant side."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return math.nan
    xa, ya = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
    den = math.sqrt(float(xa @ xa) * float(ya @ ya))
    return float(xa @ ya) / den if den > 0 else math.nan


def _mean(x) -> float:
    return float(np.mean(x)) if len(x) else math.nan


def _rmse(x) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def wind_metrics(
    est,
    truth,
    t=None,
    min_speed: float = DIRECTION_MIN_SPEED,
    est_speed=None,
    truth_speed=None,
) -> dict[str, float]:
    """Mean error, RMSE, direction error and correlations of paired wind samples.

    Parameters
    ----------
    est, truth : array_like (n, 2) or (n, 3)
        Blowing-to wind north, east[, down] (m/s) of the estimate and the truth, paired row
        by row. A row is used for the horizontal figures where both horizontal components
        of both sides are finite, for the vertical ones where both ``down`` values are.
    t : array_like (n,), optional
        Times of the rows (s), for ``duration``.
    min_speed : float
        Truth horizontal speed (m/s) above which a row counts for the direction error.
    est_speed, truth_speed : array_like (n,), optional
        Horizontal speeds (m/s) to use instead of ``hypot(n, e)`` (block means of the speed
        for :func:`windowed_metrics`).

    Returns
    -------
    dict
        The keys listed in the module docstring; NaN where a figure has no samples.
    """
    e = np.atleast_2d(np.asarray(est, dtype=np.float64))
    w = np.atleast_2d(np.asarray(truth, dtype=np.float64))
    if e.shape != w.shape or e.shape[1] not in (2, 3):
        raise ValueError(f"est and truth must both be (n, 2) or (n, 3), got {e.shape}, {w.shape}")
    ok = np.isfinite(e[:, :2]).all(axis=1) & np.isfinite(w[:, :2]).all(axis=1)
    se = np.hypot(e[:, 0], e[:, 1]) if est_speed is None else np.asarray(est_speed, float)
    sw = np.hypot(w[:, 0], w[:, 1]) if truth_speed is None else np.asarray(truth_speed, float)
    ok &= np.isfinite(se) & np.isfinite(sw)
    out: dict[str, float] = {"samples": int(ok.sum())}
    if t is not None and ok.any():
        tt = np.asarray(t, float)[ok]
        out["duration"] = float(tt[-1] - tt[0])
    else:
        out["duration"] = math.nan
    ds = se[ok] - sw[ok]
    out["speed_mean_error"] = _mean(ds)
    out["speed_mae"] = _mean(np.abs(ds))
    out["speed_rmse"] = _rmse(ds)
    out["speed_corr"] = correlation(se[ok], sw[ok])
    for j, c in enumerate(COMPONENTS):
        if j < 2:
            m = ok
        elif e.shape[1] == 3:
            m = np.isfinite(e[:, 2]) & np.isfinite(w[:, 2])
        else:
            m = np.zeros(len(e), bool)
        d = e[m, j] - w[m, j] if m.any() else np.array([])
        out[f"{c}_mean_error"] = _mean(d)
        out[f"{c}_rmse"] = _rmse(d)
        out[f"{c}_corr"] = correlation(e[m, j], w[m, j]) if m.any() else math.nan
    dm = ok & (sw > min_speed)
    if dm.any():
        dd = np.degrees(
            angle_difference(direction_from(e[dm, 0], e[dm, 1]), direction_from(w[dm, 0], w[dm, 1]))
        )
    else:
        dd = np.array([])
    out["direction_mae_deg"] = _mean(np.abs(dd))
    out["direction_mean_error_deg"] = _mean(dd)
    out["direction_samples"] = int(dm.sum())
    out["truth_speed_mean"] = _mean(sw[ok])
    out["truth_speed_std"] = float(np.std(sw[ok])) if ok.any() else math.nan
    out["est_speed_mean"] = _mean(se[ok])
    out["est_speed_std"] = float(np.std(se[ok])) if ok.any() else math.nan
    for side, v in (("truth", w), ("est", e)):
        if ok.any():
            mn, me = np.mean(v[ok, 0]), np.mean(v[ok, 1])
            out[f"{side}_direction_deg"] = float(np.degrees(direction_from(mn, me)))
        else:
            out[f"{side}_direction_deg"] = math.nan
    return out


def block_means(t, values, window: float, min_fraction: float = 0.5):
    """Means of ``values`` over consecutive ``window``-second blocks, column by column.

    Parameters
    ----------
    t : array_like (n,)
        Increasing times, s.
    values : array_like (n,) or (n, k)
        Samples; NaN samples do not count.
    window : float
        Block length, s; blocks start at the first sample with a finite value.
    min_fraction : float
        A column's block mean is kept when its finite samples are at least this fraction
        of the samples a full block holds at the median spacing of ``t``; NaN otherwise.

    Returns
    -------
    t_mid : ndarray (m,)
        Centres of the blocks with at least one mean kept, s.
    means : ndarray (m, k)
        Block means (NaN where a column has too few samples in a block).
    """
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    if v.ndim == 1:
        v = v[:, None]
    if not window > 0:
        raise ValueError(f"the window must be positive, got {window}")
    fin = np.isfinite(v) & np.isfinite(t)[:, None]
    rows = fin.any(axis=1)
    if rows.sum() < 2:
        return np.empty(0), np.empty((0, v.shape[1]))
    t0 = float(t[rows][0])
    dt = float(np.median(np.diff(t[rows])))
    need = max(1.0, min_fraction * (window / dt if dt > 0 else 1.0))
    k = np.floor((t[rows] - t0) / window).astype(np.int64)
    nb = int(k.max()) + 1
    means = np.full((nb, v.shape[1]), np.nan)
    for j in range(v.shape[1]):
        f = fin[rows, j]
        cnt = np.bincount(k[f], minlength=nb)
        tot = np.bincount(k[f], weights=v[rows, j][f], minlength=nb)
        good = cnt >= need
        means[good, j] = tot[good] / cnt[good]
    keep = np.isfinite(means).any(axis=1)
    idx = np.flatnonzero(keep)
    return t0 + (idx + 0.5) * window, means[keep]


def windowed_metrics(
    t, est, truth, window: float, min_speed: float = DIRECTION_MIN_SPEED
) -> dict[str, float]:
    """:func:`wind_metrics` of ``window``-second block means of paired samples.

    The components are averaged per block, and so is the horizontal speed (the block mean
    of the speed, as a cup anemometer averages; the direction is that of the mean vector).
    Only rows whose horizontal components are finite on both sides enter the horizontal
    means; the vertical ones, rows with both ``down`` values. Blocks need half their samples
    (:func:`block_means`). Adds ``windows`` (blocks compared) and ``window`` (s).
    """
    e = np.atleast_2d(np.asarray(est, float))
    w = np.atleast_2d(np.asarray(truth, float))
    h = np.column_stack(
        [e[:, :2], w[:, :2], np.hypot(e[:, 0], e[:, 1]), np.hypot(w[:, 0], w[:, 1])]
    )
    h[~np.isfinite(h).all(axis=1)] = np.nan
    cols = [h]
    if e.shape[1] == 3:
        v = np.column_stack([e[:, 2], w[:, 2]])
        v[~np.isfinite(v).all(axis=1)] = np.nan
        cols.append(v)
    tm, m = block_means(t, np.column_stack(cols), window)
    if e.shape[1] == 3:
        ev, wv = m[:, [0, 1, 6]], m[:, [2, 3, 7]]
    else:
        ev, wv = m[:, 0:2], m[:, 2:4]
    res = wind_metrics(ev, wv, tm, min_speed, est_speed=m[:, 4], truth_speed=m[:, 5])
    res["windows"] = int(res["samples"])
    res["window"] = float(window)
    return res
