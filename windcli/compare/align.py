"""Put a truth stream (anemometer, tower) on a flight's clock, and find what lag remains.

Clocks: a flight's streams have ``t`` on its own clock with ``meta.utc_epoch`` the UTC of
``t = 0``; a truth file read by :func:`windcli.io.read` has the same. A sample at truth time
``t_truth`` is at flight time::

    t_flight = t_truth + (truth.utc_epoch - flight.utc_epoch) - clock_offset

where ``clock_offset`` (s) is how far the truth logger's clock runs AHEAD of the flight's
(GPS) time, when known (e.g. +0.8 s for the sample TriSonica capture). Whatever lag remains
is estimated by cross-correlation of two signals (:func:`estimate_lag`).

Interpolation (:func:`interpolate`) is linear, NaN outside the truth's time span (never
extrapolated) and across gaps longer than ``max_gap``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft

from windcli.flight import Flight, Stream


class ClockError(ValueError):
    """The truth's clock cannot be related to the flight's; ``side`` (``"flight"`` or
    ``"truth"``) is the file at fault, the message says what to give."""

    def __init__(self, side: str, problem: str):
        self.side = side
        super().__init__(problem)


def truth_shift(flight_meta, truth_meta, offset: float | None = None) -> tuple[float, str]:
    """Seconds to add to truth times to put them on the flight's clock, and how.

    ``offset`` (s) is how far the truth's clock runs ahead of the flight's. With UTC epochs
    on both sides: ``epoch_truth - epoch_flight - offset``. Without on either side, the
    truth's ``info["time_base"]`` (set by the readers from stamps that are not UTC) decides:
    ``"log"`` means its stamps are the flight log's clock; ``"unknown"`` / ``"relative"``
    means they count from an unknown start, so ``offset`` must be given and relates the stamps
    as written (``info["first_stamp"]``, the truth's ``t`` counting from it) to the log's
    clock. Files without a time base (windcli's own truth files, simulated with the flight)
    share its clock.

    Raises
    ------
    ClockError
        One side has a UTC epoch and the other not, or the truth's stamps have an unknown
        start, and no ``offset`` relates the clocks.
    """
    fe, te = flight_meta.utc_epoch, truth_meta.utc_epoch
    off = 0.0 if offset is None else float(offset)
    if fe is not None and te is not None:
        return float(te) - float(fe) - off, f"UTC epochs, offset {off:+.2f} s"
    info = truth_meta.info or {}
    base = info.get("time_base")
    first = float(info.get("first_stamp", 0.0) or 0.0)
    if fe is None and te is None:
        if base == "log":
            return first - off, f"the truth's stamps are the log's clock, offset {off:+.2f} s"
        if base in ("unknown", "relative"):
            if offset is None:
                src = info.get("time_source", "no UTC")
                raise ClockError(
                    "truth",
                    f"its time stamps count from an unknown start ({src}, first {first:g} s) "
                    "and neither side has a UTC time: give --offset (seconds its clock runs "
                    'ahead of the log\'s), or time_base = "log" in its --columns mapping when '
                    "the stamps are the flight log's own clock",
                )
            return first - off, f"relative truth stamps related by --offset {off:+.2f} s alone"
        return -off, f"no UTC time on either side: clocks taken as equal, offset {off:+.2f} s"
    if offset is None:
        side = "flight" if fe is None else "truth"
        raise ClockError(
            side,
            f"has no UTC time while the {'truth' if side == 'flight' else 'flight'} has; the "
            "clocks cannot be related: give --offset (seconds the truth clock is ahead of the "
            "estimates')",
        )
    return (first if te is None else 0.0) - off, (
        f"one side has no UTC time: clocks related by --offset {off:+.2f} s alone"
    )


def truth_time_shift(flight: Flight, truth: Flight, clock_offset: float | None = 0.0) -> float:
    """:func:`truth_shift` of two Flights, the shift alone (s)."""
    return truth_shift(flight.meta, truth.meta, clock_offset)[0]


def interpolate(t_src, values, t_query, max_gap: float | None = None) -> np.ndarray:
    """Linear interpolation of ``values`` (n,) or (n, k) at ``t_query``; NaN where not covered.

    Parameters
    ----------
    t_src : array_like (n,)
        Increasing sample times of the source.
    values : array_like (n,) or (n, k)
        Source values; NaN samples are treated as gaps.
    t_query : array_like (m,)
        Times wanted.
    max_gap : float, optional
        Longest source spacing (s) to interpolate across; default 3x the median spacing.

    Returns
    -------
    ndarray (m,) or (m, k)
        NaN before the first sample, after the last, and inside gaps.
    """
    t = np.asarray(t_src, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    tq = np.asarray(t_query, dtype=np.float64)
    one = v.ndim == 1
    v2 = v[:, None] if one else v
    out = np.full((tq.size, v2.shape[1]), np.nan)
    if t.size < 2:
        return out[:, 0] if one else out
    if max_gap is None:
        max_gap = 3.0 * float(np.median(np.diff(t)))
    for j in range(v2.shape[1]):
        ok = np.isfinite(v2[:, j]) & np.isfinite(t)
        ts, vs = t[ok], v2[ok, j]
        if ts.size < 2:
            continue
        col = np.interp(tq, ts, vs)
        bad = (tq < ts[0]) | (tq > ts[-1])
        # inside a gap: strictly between the ends of a source step longer than max_gap;
        # searched among those steps alone (few or none), not among all the samples
        step = np.flatnonzero(np.diff(ts) > max_gap)
        if step.size:
            k = np.searchsorted(ts[step], tq, side="right") - 1
            kk = np.clip(k, 0, step.size - 1)
            bad |= (k >= 0) & (tq > ts[step[kk]]) & (tq < ts[step[kk] + 1])
        col[bad] = np.nan
        out[:, j] = col
    return out[:, 0] if one else out


@dataclass
class LagEstimate:
    """Result of :func:`estimate_lag`.

    Attributes
    ----------
    lag : float
        Seconds by which signal ``b`` lags ``a``: ``b(t) ~ a(t - lag)``. To align ``b`` with
        ``a``, shift its times by ``-lag``.
    correlation : float
        Normalised cross-correlation at the peak (-1..1).
    dt : float
        Grid spacing used, s.
    samples : int
        Overlapping samples.
    """

    lag: float
    correlation: float
    dt: float
    samples: int


def estimate_lag(t_a, a, t_b, b, max_lag: float = 5.0, dt: float | None = None) -> LagEstimate:
    """Lag of signal ``b`` behind signal ``a`` by normalised cross-correlation.

    Both signals are interpolated onto one uniform grid over their common span (spacing
    ``dt``, default the coarser median spacing of the two, at most 0.1 s), detrended, and
    correlated over lags up to ``max_lag``; the peak is refined by a parabola through the
    three highest points. NaN samples are left out of each product: at each lag, the grid
    rows where a component of either signal is NaN are dropped, both signals' means are
    taken over the rows left, and the correlation is normalised by their variances over
    those rows (a lag with fewer than 10 such rows, or a zero variance, is skipped).

    The sums this needs at every lag (counts, sums, sums of squares and of products over
    the rows left) are cross-correlations of the masked signals and of the masks, computed
    with FFTs: the cost is O(N log N) in the grid length N, not O(N x lags).

    Parameters
    ----------
    t_a, t_b : array_like (n,), (m,)
        Increasing sample times, s.
    a, b : array_like (n,) or (n, k), (m,) or (m, k)
        The signals. With k components (e.g. the north and east wind, m/s) the correlation
        is the joint one: the sum over components of the covariances, divided by the
        square root of the product of the summed variances, so that the components with
        the larger variance weigh more.
    max_lag : float
        Largest lag searched, s.
    dt : float, optional
        Grid spacing, s.

    Returns
    -------
    LagEstimate
        ``lag`` > 0 when ``b`` comes later than ``a``: ``b(t) ~ a(t - lag)``.

    Raises
    ------
    ValueError
        The signals overlap for less than ``4 max_lag`` or have no finite overlap.
    """
    ta, va = np.asarray(t_a, float), np.asarray(a, float)
    tb, vb = np.asarray(t_b, float), np.asarray(b, float)
    if va.ndim == 1:
        va = va[:, None]
    if vb.ndim == 1:
        vb = vb[:, None]
    if va.shape[1] != vb.shape[1]:
        raise ValueError(f"the signals have {va.shape[1]} and {vb.shape[1]} components")
    if ta.size < 2 or tb.size < 2:
        raise ValueError("a signal has fewer than two samples")
    if dt is None:
        dt = min(0.1, max(float(np.median(np.diff(ta))), float(np.median(np.diff(tb)))))
    t0, t1 = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if t1 - t0 < 4 * max_lag:
        raise ValueError(
            f"the signals overlap for {max(t1 - t0, 0):.1f} s, too short for lags up to {max_lag} s"
        )
    grid = np.arange(t0, t1, dt)
    ga = interpolate(ta, va, grid)
    gb = interpolate(tb, vb, grid)
    ga = ga - np.nanmean(ga, axis=0)
    gb = gb - np.nanmean(gb, axis=0)
    kmax = int(math.ceil(max_lag / dt))
    lags = np.arange(-kmax, kmax + 1)
    corr = _masked_correlation(ga, gb, kmax)
    if not np.isfinite(corr).any():
        raise ValueError("the signals have no finite overlap to correlate")
    i = int(np.nanargmax(corr))
    frac = 0.0
    if 0 < i < lags.size - 1 and np.isfinite(corr[i - 1 : i + 2]).all():
        c0, c1, c2 = corr[i - 1], corr[i], corr[i + 1]
        den = c0 - 2 * c1 + c2
        if den < 0:
            frac = 0.5 * (c0 - c2) / den
    ok = np.isfinite(ga).all(axis=1) & np.isfinite(gb).all(axis=1)
    return LagEstimate(float((lags[i] + frac) * dt), float(corr[i]), float(dt), int(ok.sum()))


# A variance below this fraction of the mean square is round-off (a constant signal), not
# signal: the FFT sums carry errors of about 1e-16 of the signal's energy.
_ZERO_VARIANCE = 1e-10


def _masked_correlation(x: np.ndarray, y: np.ndarray, kmax: int) -> np.ndarray:
    """Joint normalised correlation of ``y`` against ``x`` at lags ``-kmax..kmax``.

    At lag ``k`` the pairs are ``(x[j], y[j + k])`` over the rows ``j`` where every
    component of both is finite; means and variances are those of the pairs. The sums over
    the pairs are cross-correlations ``sum_j p[j] q[j + k]`` of the signals with their NaN
    rows set to zero and of the 0/1 masks, by FFT zero-padded past ``n + kmax`` so that no
    lag wraps around.

    Parameters
    ----------
    x, y : ndarray (n, k)
        The two signals on one grid, NaN where missing.
    kmax : int
        Largest lag, grid steps.

    Returns
    -------
    ndarray (2 kmax + 1,)
        The correlation at lags ``-kmax..kmax``; NaN where fewer than 10 pairs or a zero
        variance.
    """
    n = x.shape[0]
    mx = np.isfinite(x).all(axis=1)
    my = np.isfinite(y).all(axis=1)
    xz = np.where(mx[:, None], x, 0.0)
    yz = np.where(my[:, None], y, 0.0)
    size = sp_fft.next_fast_len(n + kmax, real=True)
    idx = np.arange(-kmax, kmax + 1) % size

    def spec(*cols):
        return sp_fft.rfft(np.column_stack(cols), n=size, axis=0)

    # columns: mask, sum of squares over the components, then each component
    fx = spec(mx.astype(float), (xz * xz).sum(axis=1), *xz.T)
    fy = spec(my.astype(float), (yz * yz).sum(axis=1), *yz.T)

    def xcorr(p, q):
        # sum_j p[j] q[j + k] at lags -kmax..kmax
        return sp_fft.irfft(np.conj(p) * q, n=size, axis=0)[idx]

    count = np.rint(xcorr(fx[:, 0], fy[:, 0]))
    sxx = xcorr(fx[:, 1], fy[:, 0])  # sum of x^2 over the pairs
    syy = xcorr(fx[:, 0], fy[:, 1])
    sxy = xcorr(fx[:, 2:], fy[:, 2:]).sum(axis=1)  # joint: summed over the components
    sx = xcorr(fx[:, 2:], fy[:, :1])  # (lags, k): per component
    sy = xcorr(fx[:, :1], fy[:, 2:])
    with np.errstate(divide="ignore", invalid="ignore"):
        cov = sxy - (sx * sy).sum(axis=1) / count
        vx = sxx - (sx * sx).sum(axis=1) / count
        vy = syy - (sy * sy).sum(axis=1) / count
        corr = cov / np.sqrt(vx * vy)
    bad = (count < 10) | (vx <= _ZERO_VARIANCE * sxx) | (vy <= _ZERO_VARIANCE * syy)
    corr[bad] = np.nan
    return corr


@dataclass
class AlignedTruth:
    """A truth stream on the flight's clock.

    Attributes
    ----------
    stream : Stream
        The truth stream with ``t`` shifted by ``shift`` (other columns unchanged).
    shift : float
        Seconds added to the truth's own times (UTC epochs and the clock offset).
    clock_offset : float
        The known offset that was applied, s.
    lag : LagEstimate or None
        The remaining lag of the truth behind the flight's proxy signal, when estimated.
    """

    stream: Stream
    shift: float
    clock_offset: float
    lag: LagEstimate | None = None

    def at(self, t, columns=("wind_n", "wind_e", "wind_d"), max_gap: float | None = None):
        """The truth columns interpolated at flight times ``t``: (len(t), len(columns))."""
        vals = np.stack([self.stream[c] for c in columns], -1)
        return interpolate(self.stream.t, vals, t, max_gap)


def align_truth(
    flight: Flight,
    truth: Flight,
    clock_offset: float | None = 0.0,
    stream: str = "wind_truth",
    proxy: tuple[np.ndarray, np.ndarray] | None = None,
    truth_signal=None,
    max_lag: float = 5.0,
) -> AlignedTruth:
    """Put ``truth[stream]`` on the flight's clock; optionally estimate the remaining lag.

    Parameters
    ----------
    flight, truth
        As read by :func:`windcli.io.read`.
    clock_offset
        Known amount (s) by which the truth's clock runs ahead of the flight's.
    stream
        The truth stream.
    proxy
        ``(t, signal)`` on the flight's clock that should follow ``truth_signal``: e.g. the
        horizontal specific force of a hovering multirotor, which follows the square of the
        horizontal wind speed. Without it no lag is estimated.
    truth_signal
        Callable ``Stream -> array`` giving the truth signal to correlate; default the
        square of the horizontal wind speed ``wind_n^2 + wind_e^2``.
    max_lag
        Largest lag searched, s.
    """
    s = truth[stream]
    shift = truth_time_shift(flight, truth, clock_offset)
    cols = dict(s.columns)
    cols["t"] = s.t + shift
    shifted = Stream(s.name, cols, s.units, {**s.attrs, "time_shift": shift})
    lag = None
    if proxy is not None:
        if truth_signal is None:
            sig = shifted["wind_n"] ** 2 + shifted["wind_e"] ** 2
        else:
            sig = np.asarray(truth_signal(shifted), dtype=np.float64)
        lag = estimate_lag(proxy[0], proxy[1], shifted.t, sig, max_lag=max_lag)
    return AlignedTruth(shifted, shift, float(clock_offset or 0.0), lag)
