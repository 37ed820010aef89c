"""Wind fields (windcli.sim.wind): normalisation, statistics, spectra, determinism, sampling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.signal import welch

from windcli.sim.wind import (
    PAPER002_LENGTH,
    PAPER002_SIGMA,
    WindField,
    paper002_field,
    psd,
)

MEAN = np.array([4 * np.cos(np.radians(30)), 4 * np.sin(np.radians(30)), 0.5])


def straight_north(distance_m: float, speed: float = 20.0, ds: float = 0.5, mean=(0, 0, 0)):
    """t, pos, vel of a vehicle flying due north through the air at ``speed`` (m/s)."""
    dt = ds / speed
    t = np.arange(int(distance_m / ds)) * dt
    vel = np.zeros((3, t.size))
    vel[0] = speed
    vel += np.asarray(mean, dtype=float)[:, None]  # ground velocity = air-relative + wind
    pos = vel * t
    return t, pos, vel


# ---------------------------------------------------------------- analytic spectra
@pytest.mark.parametrize("model", ["dryden", "vonkarman"])
@pytest.mark.parametrize("comp", [0, 1, 2])
def test_one_sided_psd_integrates_to_sigma2(model, comp):
    sigma, L = 1.7, 37.0
    val, _ = quad(lambda o: psd(model, o, sigma, L, comp), 0, np.inf, limit=500)
    assert val == pytest.approx(sigma**2, rel=1e-4)


def test_dryden_psd_is_mil_f_8785c():
    """Against the MIL-F-8785C formulas written out independently (one-sided, per rad/m)."""
    s, L = 2.0, 150.0
    o = np.logspace(-4, 0, 40)
    phi_u = s**2 * 2 * L / np.pi / (1 + (L * o) ** 2)
    phi_v = s**2 * L / np.pi * (1 + 3 * (L * o) ** 2) / (1 + (L * o) ** 2) ** 2
    np.testing.assert_allclose(psd("dryden", o, s, L, 0), phi_u, rtol=1e-12)
    np.testing.assert_allclose(psd("dryden", o, s, L, 1), phi_v, rtol=1e-12)
    np.testing.assert_allclose(psd("dryden", o, s, L, 2), phi_v, rtol=1e-12)


def test_paper002_eq13_is_two_sided():
    """Eq. 13 as printed integrates to sigma^2 / 2 over [0, inf): it is the two-sided form."""
    L, s = PAPER002_LENGTH, PAPER002_SIGMA
    a = 1.339 * L

    def eq13a(o):
        return L * s**2 / np.pi / (1 + (a * o) ** 2) ** (5 / 6)

    def eq13b(o):
        return L * s**2 / (2 * np.pi) * (1 + 8 / 3 * (a * o) ** 2) / (1 + (a * o) ** 2) ** (11 / 6)

    o = np.logspace(-4, 1, 50)
    np.testing.assert_allclose(psd("vonkarman", o, s, L, 0, sided="two"), eq13a(o), rtol=1e-12)
    np.testing.assert_allclose(psd("vonkarman", o, s, L, 1, sided="two"), eq13b(o), rtol=1e-12)
    np.testing.assert_allclose(psd("vonkarman", o, s, L, 2, sided="two"), eq13b(o), rtol=1e-12)
    for f in (eq13a, eq13b):
        assert quad(f, 0, np.inf, limit=500)[0] == pytest.approx(0.5 * s**2, rel=1e-4)


def test_paper002_constants_si():
    assert PAPER002_LENGTH == pytest.approx(6.096)
    assert PAPER002_SIGMA == pytest.approx(3.048)
    w = paper002_field(seed=3)
    assert w.model == "vonkarman"
    np.testing.assert_allclose(w.sigma, 3.048)
    np.testing.assert_allclose(w.length, 6.096)


# ---------------------------------------------------------------- constant / mean
def test_constant_field_is_exactly_the_mean():
    t = np.linspace(0, 100, 501)
    pos = np.stack([10 * t, -3 * t, -50 + 0 * t])
    vel = np.repeat([[10.0], [-3.0], [0.0]], t.size, axis=1)
    for w in (WindField(mean=MEAN), WindField(mean=MEAN, sigma=2.0, model="none")):
        for out in (w.along_path(t, pos, vel), w.advected(t, pos), w.tower(t, (5, 5, -10))):
            assert out.shape == (3, t.size)
            np.testing.assert_array_equal(out, np.repeat(MEAN[:, None], t.size, axis=1))


def test_mean_recovered_over_long_record():
    w = WindField(mean=MEAN, sigma=(1.5, 1.2, 0.8), length=20.0, seed=11, extent=100_000)
    t, pos, vel = straight_north(100_000, mean=MEAN)
    out = w.along_path(t, pos, vel)
    # 100 km / L = 5000 length scales: the sample mean scatters by about sigma * sqrt(2L/X)
    np.testing.assert_allclose(out.mean(axis=1), MEAN, atol=0.1)
    rec = w.tower_record(10_000.0, 10.0, (0, 0, -10))
    np.testing.assert_allclose(
        [rec["wind_n"].mean(), rec["wind_e"].mean(), rec["wind_d"].mean()], MEAN, atol=0.15
    )


# ---------------------------------------------------------------- intensity
@pytest.mark.parametrize("model", ["dryden", "vonkarman"])
def test_std_within_10_percent_each_component(model):
    sigma = np.array([2.0, 1.5, 1.0])
    w = WindField(mean=(0, 0, 0), sigma=sigma, length=20.0, model=model, seed=5, extent=100_000)
    t, pos, vel = straight_north(100_000)
    std = w.along_path(t, pos, vel).std(axis=1)
    np.testing.assert_allclose(std, sigma, rtol=0.10)
    # advected (tower) sampling of a moving air mass: 8 m/s for 3 h = 86 km of air
    w2 = WindField(mean=(8, 0, 0), sigma=sigma, length=20.0, model=model, seed=6, extent=100_000)
    rec = w2.tower_record(10_800.0, 10.0)
    std2 = np.array([rec["wind_n"].std(), rec["wind_e"].std(), rec["wind_d"].std()])
    np.testing.assert_allclose(std2, sigma, rtol=0.10)


def test_dryden_and_vonkarman_variance_equal():
    """Same sigma -> same variance, whatever the spectrum (ensemble over seeds, long records)."""
    t, pos, vel = straight_north(50_000, ds=1.0)
    var = {}
    for model in ("dryden", "vonkarman"):
        v = [
            WindField(sigma=1.3, length=50.0, model=model, seed=s, extent=50_000)
            .along_path(t, pos, vel)
            .var(axis=1)
            for s in range(8)
        ]
        var[model] = np.mean(v, axis=0)
    np.testing.assert_allclose(var["dryden"], 1.3**2, rtol=0.06)
    np.testing.assert_allclose(var["vonkarman"], 1.3**2, rtol=0.06)
    np.testing.assert_allclose(var["dryden"], var["vonkarman"], rtol=0.08)


def test_full_period_variance_and_paper_field():
    """Over one whole grid period the realised variance is the discrete spectrum's draw."""
    w = paper002_field(seed=2)
    std = w.grid.std(axis=1)
    # 5 km / 6 m: ~800 eddies, so the realised std is within a few percent of 10 ft/s
    np.testing.assert_allclose(std, PAPER002_SIGMA, rtol=0.05)
    np.testing.assert_allclose(w.grid.mean(axis=1), 0.0, atol=1e-9)


# ---------------------------------------------------------------- spectrum shape
def _log_ratio(x, ds, model, sigma, L, comp):
    f, p = welch(x, fs=1.0 / ds, nperseg=8192)
    omega, phi = 2 * np.pi * f, p / (2 * np.pi)  # one-sided PSD per rad/m
    band = (omega > 0.5 / L) & (omega < 40.0 / L)
    # average in log-spaced bins so each decade weighs the same
    edges = np.logspace(np.log10(0.5 / L), np.log10(40.0 / L), 13)
    idx = np.digitize(omega[band], edges)
    ratios = []
    for i in np.unique(idx):
        sel = idx == i
        ratios.append(
            np.log(phi[band][sel].mean() / psd(model, omega[band][sel], sigma, L, comp).mean())
        )
    return np.array(ratios)


@pytest.mark.parametrize("model", ["dryden", "vonkarman"])
def test_spectrum_shape_matches_model(model):
    sigma, L, ds = 1.0, 20.0, 0.5
    w = WindField(sigma=sigma, length=L, model=model, seed=9, extent=100_000)
    t, pos, vel = straight_north(100_000, ds=ds)
    out = w.along_path(t, pos, vel)
    other = "dryden" if model == "vonkarman" else "vonkarman"
    for comp in range(3):
        r = _log_ratio(out[comp], ds, model, sigma, L, comp)
        assert np.abs(r).max() < 0.25, (comp, r)
        assert abs(r.mean()) < 0.1, (comp, r)
        # the other model's shape is detectably wrong (the test can tell the spectra apart)
        r_other = _log_ratio(out[comp], ds, other, sigma, L, comp)
        assert np.abs(r_other).max() > 0.3, (comp, r_other)


# ---------------------------------------------------------------- determinism
def test_same_seed_same_field_different_seed_differs():
    t, pos, vel = straight_north(3000)
    a = WindField(mean=MEAN, sigma=1.5, length=50, seed=42).along_path(t, pos, vel)
    b = WindField(mean=MEAN, sigma=1.5, length=50, seed=42).along_path(t, pos, vel)
    c = WindField(mean=MEAN, sigma=1.5, length=50, seed=43).along_path(t, pos, vel)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.5
    # a Generator is accepted as the seed too
    g1 = WindField(sigma=1.0, seed=np.random.default_rng(7)).tower(t)
    g2 = WindField(sigma=1.0, seed=np.random.default_rng(7)).tower(t)
    np.testing.assert_array_equal(g1, g2)


def test_component_draws_independent_of_other_sigmas():
    """Setting one component's sigma to zero does not change the others' realisation."""
    t = np.arange(0, 600, 0.1)
    a = WindField(mean=(6, 0, 0), sigma=(1.0, 1.0, 1.0), seed=4).tower(t)
    b = WindField(mean=(6, 0, 0), sigma=(1.0, 0.0, 1.0), seed=4).tower(t)
    np.testing.assert_array_equal(a[[0, 2]], b[[0, 2]])
    assert np.all(b[1] == 0.0)


# ---------------------------------------------------------------- advected / tower
def test_hovering_vehicle_sees_exactly_the_tower_series():
    w = WindField(mean=(5.0, -3.0, 0.2), sigma=(1.5, 1.0, 0.7), length=80, seed=8)
    point = np.array([12.0, -7.0, -20.0])
    t = np.arange(0, 300, 0.005)  # vehicle at 200 Hz
    veh = w.advected(t, np.repeat(point[:, None], t.size, axis=1))
    tow = w.tower(t, point)
    np.testing.assert_array_equal(veh, tow)
    # the 10 Hz tower record is the 200 Hz series decimated
    rec = w.tower_record(300.0, 10.0, point)
    np.testing.assert_allclose(rec["wind_n"], veh[0, ::20], rtol=0, atol=1e-9)
    assert veh.std(axis=1).min() > 0.3  # turbulent, not a constant


def test_downwind_tower_sees_same_air_later():
    mean = np.array([6.0, 2.0, 0.0])
    w = WindField(mean=mean, sigma=1.2, length=40, seed=12)
    e = mean / np.linalg.norm(mean)
    dist = 60.0
    lag = dist / np.linalg.norm(mean)
    t = np.arange(0, 200, 0.1)
    up = w.tower(t, (0, 0, -10))
    down = w.tower(t + lag, e * dist + np.array([0, 0, -10.0]))
    np.testing.assert_allclose(down, up, atol=1e-9)
    # a point displaced across the wind samples the same 1-D field too (frozen 1-D model)
    side = w.tower(t, np.array([-e[1], e[0], 0.0]) * 30 + np.array([0, 0, -10.0]))
    np.testing.assert_allclose(side, up, atol=1e-9)


def test_advected_components_in_mean_wind_axes():
    """The longitudinal (largest sigma) component lies along the mean wind direction."""
    mean = np.array([0.0, 7.0, 0.0])  # blowing to the east
    w = WindField(mean=mean, sigma=(2.0, 0.5, 0.5), length=20, seed=1, extent=100_000)
    rec = w.tower_record(10_000.0, 10.0)
    assert rec["wind_e"].std() == pytest.approx(2.0, rel=0.1)
    assert rec["wind_n"].std() == pytest.approx(0.5, rel=0.1)


def test_along_path_frame_path_follows_track():
    sigma = (2.0, 0.5, 0.5)
    # fly due east: in "path" axes the longitudinal gust goes on east, in "ned" on north
    t = np.arange(0, 5000, 0.025)
    vel = np.repeat([[0.0], [20.0], [0.0]], t.size, axis=1)
    pos = vel * t
    w = WindField(sigma=sigma, length=20, seed=3, extent=100_000)
    ned = w.along_path(t, pos, vel)
    path = w.along_path(t, pos, vel, frame="path")
    assert ned[0].std() == pytest.approx(2.0, rel=0.1)
    assert path[1].std() == pytest.approx(2.0, rel=0.1)
    np.testing.assert_allclose(path[1], ned[0], atol=1e-12)  # same air, rotated axes
    np.testing.assert_allclose(path[0], -ned[1], atol=1e-12)


def test_along_path_coordinate_is_air_distance():
    """Two vehicles covering the same air distance at different speeds see the same gusts."""
    w = WindField(mean=(3.0, 0, 0), sigma=1.0, length=30, seed=2)
    fast = straight_north(2000, speed=20.0, mean=(3.0, 0, 0))
    slow = straight_north(2000, speed=10.0, mean=(3.0, 0, 0))
    np.testing.assert_allclose(w.along_path(*fast), w.along_path(*slow), atol=1e-9)


# ---------------------------------------------------------------- slowly varying mean
def test_one_minus_cosine_gust():
    gust = {"t0": 10.0, "duration": 4.0, "amplitude": (0.0, 3.0, -1.0)}
    w = WindField(mean=MEAN, gust=gust)
    m = w.mean_wind([5.0, 10.0, 11.0, 12.0, 14.0, 20.0])
    np.testing.assert_allclose(m[:, 0], MEAN)
    np.testing.assert_allclose(m[:, 1], MEAN)
    np.testing.assert_allclose(m[:, 2], MEAN + 0.5 * np.array([0, 3.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(m[:, 3], MEAN + np.array([0, 3.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(m[:, 4], MEAN, atol=1e-12)
    np.testing.assert_allclose(m[:, 5], MEAN)
    # a scalar amplitude is along the mean wind; several gusts add
    w2 = WindField(mean=(6, 0, 0), gust=[(0.0, 2.0, 2.0), {"t0": 5, "duration": 2, "amplitude": 1}])
    np.testing.assert_allclose(w2.mean_wind([1.0, 6.0]), [[8.0, 7.0], [0, 0], [0, 0]], atol=1e-12)
    # the tower sees the gust on top of the turbulence
    t = np.arange(0, 30, 0.1)
    wt = WindField(mean=MEAN, sigma=0.5, seed=1, gust=gust)
    w0 = WindField(mean=MEAN, sigma=0.5, seed=1)
    np.testing.assert_allclose(wt.tower(t) - w0.tower(t), wt.mean_wind(t) - MEAN[:, None])


def test_direction_drift():
    w = WindField(mean=(5.0, 0.0, 0.3), drift_deg_per_s=0.5)
    m = w.mean_wind([0.0, 180.0])  # 90 deg later: north wind has turned to east
    np.testing.assert_allclose(m[:, 0], [5.0, 0.0, 0.3])
    np.testing.assert_allclose(m[:, 1], [0.0, 5.0, 0.3], atol=1e-12)
    # turbulence turns with it: a vehicle hovering at the origin still sees mean-axis gusts
    wt = WindField(mean=(5.0, 0.0, 0.0), sigma=(1.5, 0.0, 0.0), seed=1, drift_deg_per_s=0.5)
    out = wt.tower(np.array([180.0])) - wt.mean_wind([180.0])
    assert abs(out[0, 0]) < 1e-12  # longitudinal gust is now along east


# ---------------------------------------------------------------- guards
def test_wraparound_warns_and_bad_input_raises():
    w = WindField(sigma=1.0, length=10.0, extent=500.0)  # period max(500, 1000) m
    t, pos, vel = straight_north(3000)
    with pytest.warns(UserWarning, match="repeats"):
        w.along_path(t, pos, vel)
    with pytest.raises(ValueError, match="model"):
        WindField(model="kolmogorov")
    with pytest.raises(ValueError, match="sigma"):
        WindField(sigma=(1.0, 2.0))
    with pytest.raises(ValueError, match="agree"):
        w.along_path(t, pos[:, :-1], vel)


def test_grid_fine_enough_and_fast():
    import time

    w = WindField(mean=MEAN, sigma=2.0, length=200.0, seed=0)
    assert w.dx <= 0.25 and w.period >= 5000.0
    t = np.arange(0, 150, 0.005)  # 150 s at 200 Hz
    vel = np.stack([15 * np.cos(t / 10), 15 * np.sin(t / 10), 0 * t])
    pos = np.cumsum(vel, axis=1) * 0.005
    t0 = time.perf_counter()
    WindField(mean=MEAN, sigma=2.0, length=200.0, seed=1).along_path(t, pos, vel)
    assert time.perf_counter() - t0 < 0.3
