"""compare.align.estimate_lag: the FFT cross-correlation against the per-lag loop it replaced.

``_reference_estimate_lag`` is the implementation before issue 16 (a Python loop over the
lags, each over the whole grid), kept here verbatim as the definition: the FFT version must
give the same correlation at every lag, the same peak, the same refinement and the same
errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from windcli.compare.align import (
    LagEstimate,
    _masked_correlation,
    estimate_lag,
    interpolate,
)


def _reference_curve(ga, gb, kmax):
    """The joint normalised correlation per lag, as the old loop computed it."""
    lags = np.arange(-kmax, kmax + 1)
    corr = np.full(lags.size, np.nan)
    n = ga.shape[0]
    for i, k in enumerate(lags):
        # b(t) ~ a(t - lag): compare b[j] with a[j - k]
        if k >= 0:
            x, y = ga[: n - k], gb[k:]
        else:
            x, y = ga[-k:], gb[: n + k]
        ok = np.isfinite(x).all(axis=1) & np.isfinite(y).all(axis=1)
        if ok.sum() < 10:
            continue
        xa, ya = x[ok] - x[ok].mean(axis=0), y[ok] - y[ok].mean(axis=0)
        den = math.sqrt(float(np.sum(xa * xa)) * float(np.sum(ya * ya)))
        corr[i] = float(np.sum(xa * ya)) / den if den > 0 else np.nan
    return corr


def _reference_estimate_lag(t_a, a, t_b, b, max_lag=5.0, dt=None):
    """estimate_lag as it was before the FFT (O(N x lags))."""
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
    corr = _reference_curve(ga, gb, kmax)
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


def _smooth_noise(rng, n, k, width):
    """Band-limited random signal (n, k): white noise through a running mean of ``width``."""
    kern = np.ones(width) / width
    return np.column_stack([np.convolve(rng.normal(size=n), kern, mode="same") for _ in range(k)])


def _punch_gaps(rng, v, runs, longest):
    """Set ``runs`` random runs of up to ``longest`` samples to NaN, each in one component
    (or in all of them, one run in three), so the rows dropped differ per lag."""
    v = v.copy()
    n, k = v.shape
    for _ in range(runs):
        i = int(rng.integers(0, n))
        m = int(rng.integers(1, longest + 1))
        cols = slice(None) if rng.random() < 1 / 3 else int(rng.integers(0, k))
        v[i : i + m, cols] = np.nan
    return v


def _pair(seed, k, lag, dur=120.0, rate_a=50.0, rate_b=20.0, gaps=True, offset=3.0):
    """Signal a at ``rate_a`` Hz and b(t) = M a(t - lag) + noise at ``rate_b`` Hz, k
    components mixed by a random matrix (plus an offset and a slope, so the detrending and
    the per-lag means matter), with NaN runs in both."""
    rng = np.random.default_rng(seed)
    ta = np.arange(0.0, dur, 1 / rate_a)
    a = _smooth_noise(rng, ta.size, k, int(rate_a)) + offset + 0.01 * ta[:, None]
    tb = np.arange(0.37, dur - 0.5, 1 / rate_b)
    mix = np.eye(k) + 0.3 * rng.normal(size=(k, k))
    b = interpolate(ta, a, tb - lag) @ mix.T + 0.2 * rng.normal(size=(tb.size, k))
    b = np.where(np.isfinite(b), b, 0.0)  # interpolate's NaN at the start: not a gap here
    if gaps:
        a = _punch_gaps(rng, a, 40, int(2 * rate_a))
        b = _punch_gaps(rng, b, 40, int(2 * rate_b))
    if k == 1 and seed % 2:
        a, b = a[:, 0], b[:, 0]  # 1-D inputs are accepted as one component
    return ta, a, tb, b


CASES = [
    # seed, components, true lag (s), max_lag (s), dt (s or None)
    (1, 1, 0.8, 3.0, None),
    (2, 1, -1.3, 3.0, None),
    (3, 2, 2.25, 5.0, None),
    (4, 2, -0.05, 2.0, 0.05),
    (5, 3, 1.7, 4.0, None),
    (6, 3, -2.9, 3.0, 0.1),
    (7, 2, 3.0, 3.0, None),  # at the limit: the peak is on the last lag
    (8, 2, -4.5, 3.0, None),  # beyond it: whatever peak the noise gives, the same one
    (9, 1, 0.0, 1.0, 0.02),
]


@pytest.mark.parametrize("seed,k,lag,max_lag,dt", CASES)
def test_fft_equals_the_per_lag_loop(seed, k, lag, max_lag, dt):
    ta, a, tb, b = _pair(seed, k, lag)
    new = estimate_lag(ta, a, tb, b, max_lag=max_lag, dt=dt)
    old = _reference_estimate_lag(ta, a, tb, b, max_lag=max_lag, dt=dt)
    assert new.lag == pytest.approx(old.lag, abs=1e-9)
    assert new.correlation == pytest.approx(old.correlation, abs=1e-9)
    assert (new.dt, new.samples) == (old.dt, old.samples)
    if abs(lag) <= max_lag:  # and the answer is the lag put in
        assert new.lag == pytest.approx(lag, abs=0.06)


@pytest.mark.parametrize("seed,k", [(11, 1), (12, 2), (13, 3)])
def test_every_lag_of_the_curve_equals_the_loop(seed, k):
    """Not only the peak: the whole curve, with NaN rows that differ per component and runs
    of NaN long enough to leave some lags with fewer than 10 pairs."""
    rng = np.random.default_rng(seed)
    n, kmax = 600, 150
    x = _punch_gaps(rng, _smooth_noise(rng, n, k, 7) + 5.0, 25, 30)
    y = _punch_gaps(rng, _smooth_noise(rng, n, k, 3) - 2.0, 25, 30)
    x[:300] = np.nan  # pairs (x[j], y[j + k]) only for 300 <= j < 360 - k:
    y[360:] = np.nan  # fewer than 10 beyond k = 50
    ref = _reference_curve(x, y, kmax)
    got = _masked_correlation(x, y, kmax)
    assert np.isnan(ref).any() and np.isfinite(ref).sum() > 20
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


def test_recovers_a_known_lag_at_200_hz():
    """The compare case: 200 Hz truth against 200 Hz estimates, 2001 lags, two components."""
    rng = np.random.default_rng(21)
    t = np.arange(0.0, 600.0, 0.005)
    w = _smooth_noise(rng, t.size, 2, 400)
    te = t[::2]
    est = interpolate(t, w, te - 0.734) + 0.02 * rng.normal(size=(te.size, 2))
    got = estimate_lag(t, w, te, est, max_lag=5.0)
    assert got.dt == pytest.approx(0.01)
    assert got.lag == pytest.approx(0.734, abs=0.005)
    assert got.correlation > 0.9  # noise std 0.02 against a signal std of 0.05
    back = estimate_lag(te, est, t, w, max_lag=5.0)
    assert back.lag == pytest.approx(-0.734, abs=0.005)


def test_hour_at_200_hz_is_fast():
    """An hour of 200 Hz signals, 2001 lags: the old loop took minutes (O(N x lags))."""
    rng = np.random.default_rng(22)
    t = np.arange(0.0, 3600.0, 0.005)
    x = np.convolve(rng.normal(size=t.size), np.ones(200) / 200, mode="same")
    y = np.interp(t - 1.234, t, x)
    # no wall-clock bound (a cold or loaded CI box): the old loop would take minutes here,
    # benchmarks/scaling.py measures it (compare of 60 min: 61x faster than the loop)
    got = estimate_lag(t, x, t, y, max_lag=5.0)
    assert got.lag == pytest.approx(1.234, abs=0.005)


def test_errors_are_the_same():
    t = np.arange(0.0, 100.0, 0.1)
    x = np.sin(t)
    cases = [
        ((t, x, t, np.column_stack([x, x])), {}, "the signals have 1 and 2 components"),
        ((t[:1], x[:1], t, x), {}, "a signal has fewer than two samples"),
        ((t, x, t[:150], x[:150]), {}, "the signals overlap for 14.9 s, too short for lags"),
        ((t, np.full_like(x, np.nan), t, x), {}, "no finite overlap to correlate"),
    ]
    for args, kw, msg in cases:
        for f in (estimate_lag, _reference_estimate_lag):
            with (
                pytest.warns(RuntimeWarning) if "finite" in msg else _nothing(),
                pytest.raises(ValueError, match=msg),
            ):
                f(*args, **kw)


def test_constant_signal_has_no_lag():
    """A constant signal has no variance: every lag is skipped, whatever the round-off of
    its mean leaves (the FFT sums are not exactly zero)."""
    t = np.arange(0.0, 100.0, 0.1)
    with pytest.raises(ValueError, match="no finite overlap to correlate"):
        estimate_lag(t, np.full_like(t, 7.3), t, np.sin(t))
    with pytest.raises(ValueError, match="no finite overlap to correlate"):
        estimate_lag(t, np.column_stack([np.sin(t), np.cos(t)]), t, np.full((t.size, 2), 0.1))


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _reference_interpolate(t, v, tq, max_gap=None):
    """interpolate before issue 16: np.interp per column, each query's bracketing samples
    searched among all of them and the query dropped where that step is longer than
    ``max_gap`` (default 3x the median step), unless it hits a sample."""
    one = v.ndim == 1
    v2 = v[:, None] if one else v
    out = np.full((tq.size, v2.shape[1]), np.nan)
    if max_gap is None:
        max_gap = 3.0 * float(np.median(np.diff(t)))
    for j in range(v2.shape[1]):
        ok = np.isfinite(v2[:, j]) & np.isfinite(t)
        ts, vs = t[ok], v2[ok, j]
        if ts.size < 2:
            continue
        col = np.interp(tq, ts, vs)
        i = np.searchsorted(ts, tq, side="right")
        lo, hi = np.clip(i - 1, 0, ts.size - 1), np.clip(i, 0, ts.size - 1)
        inside = (tq >= ts[0]) & (tq <= ts[-1])
        col[~inside | ((ts[hi] - ts[lo] > max_gap) & (ts[lo] != tq))] = np.nan
        out[:, j] = col
    return out[:, 0] if one else out


@pytest.mark.parametrize("seed", range(40))
def test_interpolate_equals_the_bracket_search(seed):
    """The gap test searched among the long steps only: bit-identical to the full search,
    on random clocks with gaps, NaN samples, queries outside and on the samples."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 300))
    dt = rng.exponential(0.1, n)
    dt[rng.random(n) < 0.05] *= 30  # gaps
    t = np.cumsum(dt)
    v = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 3)
    v[rng.random(v.shape) < 0.1] = np.nan
    tq = np.sort(np.r_[rng.uniform(t[0] - 1, t[-1] + 1, 300), t[rng.integers(0, n, 20)]])
    for max_gap in (None, 0.05, 0.3):
        for vv in (v, v[:, 1]):
            got = interpolate(t, vv, tq, max_gap)
            np.testing.assert_array_equal(got, _reference_interpolate(t, vv, tq, max_gap))
