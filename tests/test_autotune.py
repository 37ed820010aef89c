"""windcli.filters.autotune: noise levels and gust drive read from a signal.

Synthetic signals with known parts; each bound is derived from the estimator's sampling error
(a variance estimated from N samples has a relative std of about sqrt(2 / N)), not copied
from output. Seeds 0-9 (synthetic: no held-out set is needed for a statistic of known law).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from windcli.filters import autotune as at
from windcli.geometry import euler_to_quat


@pytest.mark.parametrize("kind", ["smooth", "random_walk", "rough"])
def test_white_noise_std_separates_noise_from_the_signal(kind):
    """White noise of std 0.5 on a smooth, a random-walk or a rough (|k|^(2/3)) signal whose
    lag-1 increments are as large as the noise: the nugget recovers 0.5 within 10 % (20 000
    samples: the sampling error of D(1) is ~1 %, the extrapolation to lag 0 a few times that),
    within 25 % on the rough one (its increments keep growing fastest at the shortest lags,
    where the fit has least room), where the lag-1 difference alone (D(1) / 2, the naive
    estimate) is 20-40 % high. An underestimate is why the filters floor it."""
    rng = np.random.default_rng(3)
    n, s = 20_000, 0.5
    t = np.arange(n) * 0.02
    if kind == "smooth":
        x = 30.0 * np.sin(0.6 * t) + 20.0 * np.cos(1.7 * t)
    elif kind == "random_walk":
        x = np.cumsum(rng.normal(0.0, 0.5, n))
    else:  # von Karman-like: spectrum ~ f^(-5/3), via FFT synthesis
        f = np.fft.rfftfreq(n, 0.02)
        amp = np.zeros_like(f)
        amp[1:] = f[1:] ** (-5.0 / 6.0)
        x = np.fft.irfft(amp * np.exp(2j * np.pi * rng.random(len(f))), n)
        x *= 0.5 / np.std(np.diff(x))
    y = x + rng.normal(0.0, s, n)
    est = float(at.white_noise_std(y)[0])
    naive = math.sqrt(np.mean(np.diff(y) ** 2) / 2.0)
    assert abs(est - s) < (0.25 if kind == "rough" else 0.1) * s, (kind, est)
    if kind != "smooth":
        assert naive > 1.1 * s, naive  # the signal is not negligible at lag 1


def test_white_noise_std_per_column_and_with_gaps():
    rng = np.random.default_rng(4)
    y = rng.normal(0.0, [0.1, 1.0, 3.0], (5000, 3))
    y[100:140] = np.nan
    est = at.white_noise_std(y)
    np.testing.assert_allclose(est, [0.1, 1.0, 3.0], rtol=0.08)  # 5000 rows: ~2 % sampling


def test_attitude_noise_std_reads_rotation_noise_in_any_attitude():
    """0.01 / 0.01 / 0.02 rad of Euler noise on a slow turn: the body-frame rotation increments
    give the noise per body axis (at small roll and pitch, close to the Euler ones)."""
    rng = np.random.default_rng(5)
    n = 6000
    t = np.arange(n) * 0.05
    roll = 0.3 * np.sin(0.2 * t) + rng.normal(0, 0.01, n)
    pitch = 0.05 * np.cos(0.1 * t) + rng.normal(0, 0.01, n)
    yaw = 0.25 * t + rng.normal(0, 0.02, n)
    q = np.asarray(euler_to_quat(roll, pitch, yaw), dtype=np.float64)
    q[::7] *= -1.0  # q and -q: the same attitude
    est = at.attitude_noise_std(q)
    np.testing.assert_allclose(np.sqrt(np.mean(est**2)), math.sqrt((0.01**2 * 2 + 0.02**2) / 3),
                               rtol=0.1)  # fmt: skip
    assert est[2] > 1.5 * est[0]  # yaw is the noisy one


def _rw_plus_noise(q, s, dt, n, seed):
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0.0, q * math.sqrt(dt), (n, 3)), axis=0)
    return w + rng.normal(0.0, s, (n, 3))


@pytest.mark.parametrize("q", [0.05, 0.5, 5.0])
def test_gust_intensity_of_a_random_walk(q):
    """A random walk of drive q in white noise (1 m/s, 5 Hz, an hour): q recovered within a
    factor 1.5 over two decades (a zero or a constant answer fails two of the three cases)."""
    dt, s = 0.2, 1.0
    w = _rw_plus_noise(q, s, dt, 18_000, 7)
    est, tau = at.gust_intensity(w, dt, s)
    assert q / 1.5 < est < 1.5 * q, (q, est, tau)
    # the time scale it was read at is the filter's own, s sqrt(dt) / q, or the shortest lag
    assert tau == pytest.approx(max(s * math.sqrt(dt) / est, dt), rel=0.5)


def test_gust_intensity_of_a_constant_wind_is_small():
    """No wind change at all, 0.4 m/s noise, 750 rows (the survey's 5 Hz triangle): D(k) is
    known to ~3 % (sqrt(2 / 750) over three axes), an excess of <= 0.01-0.02 m^2/s^2 that reads
    as q <= 0.15 at the ~1 s the filter averages over; the naive D(1) / dt gives 1.3."""
    rng = np.random.default_rng(8)
    w = np.array([3.5, 2.0, 0.5]) + rng.normal(0.0, 0.4, (750, 3))
    est, _ = at.gust_intensity(w, 0.2, 0.4)
    assert est < 0.2, est
