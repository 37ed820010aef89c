"""The fixedwing-survey scenario (paper 000 Sec. V): physics, sensors, statistics, speed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from windcli.geometry import euler_to_quat, geodetic_to_ned
from windcli.sim import fixedwing as fw
from windcli.sim.fixedwing import PAPER_WIND, TABLE2, simulate

G = 9.80665
QUIET = {k: 0.0 for k in TABLE2 if not k.startswith("tau")}


@pytest.fixture(scope="module")
def sim():
    return simulate(seed=3)


@pytest.fixture(scope="module")
def quiet():
    return simulate(seed=3, noise=QUIET)


def rot(T):
    """Rotation matrices (n, 3, 3) body -> NED from the truth quaternions."""
    w, x, y, z = (T[f"q{c}"] for c in "wxyz")
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def vec(T, prefix, axes):
    return np.stack([T[f"{prefix}{a}"] for a in axes])


def specific_force_from_position(T):
    """R^T (d2x/dt2 - g) by second differences of the true position (interior samples)."""
    t = T["t"]
    dt = t[1] - t[0]
    p = vec(T, "pos_", "ned")
    a = (p[:, 2:] - 2 * p[:, 1:-1] + p[:, :-2]) / dt**2
    R = rot(T)[1:-1]
    return np.einsum("nji,jn->in", R, a - np.array([0, 0, G])[:, None])


def rates_from_quaternions(T):
    """omega = 2 Im(q^-1 dq/dt), central differences of the truth quaternions."""
    dt = T["t"][1] - T["t"][0]
    q = vec(T, "q", "wxyz")
    dq = (q[:, 2:] - q[:, :-2]) / (2 * dt)
    w, x, y, z = q[:, 1:-1]
    dw, dx, dy, dz = dq
    # vector part of conj(q) * dq
    return 2 * np.stack(
        [
            w * dx - x * dw - y * dz + z * dy,
            w * dy + x * dz - y * dw - z * dx,
            w * dz - x * dy + y * dx - z * dw,
        ]
    )


# ----------------------------------------------------------------------------- geometry
def test_wind_triangle_and_air_angles(sim):
    T = sim.truth
    R = rot(T)
    v_r = vec(T, "v_r_", "xyz")
    # v = R v_a + w (eq. 19), to rounding
    v = np.einsum("nij,jn->in", R, v_r) + vec(T, "wind_", "ned")
    np.testing.assert_allclose(v, vec(T, "vel_", "ned"), atol=1e-9)
    np.testing.assert_allclose(T["airspeed"], np.linalg.norm(v_r, axis=0), rtol=1e-12)
    np.testing.assert_allclose(T["alpha"], np.arctan2(v_r[2], v_r[0]), atol=1e-12)
    np.testing.assert_allclose(T["beta"], np.arcsin(v_r[1] / T["airspeed"]), atol=1e-12)
    # the paper's constant wind, airspeed held at 15 m/s, a realistic alpha and a small beta
    np.testing.assert_allclose(vec(T, "wind_", "ned"), np.array(PAPER_WIND)[:, None] + 0 * v)
    np.testing.assert_allclose(T["airspeed"], 15.0, atol=1e-6)
    assert np.radians(2) < T["alpha"].min() and T["alpha"].max() < np.radians(6)
    assert np.abs(T["beta"]).max() < np.radians(2) and np.abs(T["beta"]).max() > np.radians(0.2)


def test_quaternions_unit_and_euler_consistent(sim):
    T = sim.truth
    q = vec(T, "q", "wxyz")
    np.testing.assert_allclose(np.linalg.norm(q, axis=0), 1.0, atol=1e-12)
    q2 = euler_to_quat(T["roll"], T["pitch"], T["yaw"]).T
    np.testing.assert_allclose(np.abs((q * q2).sum(axis=0)), 1.0, atol=1e-9)
    # coordinated turns: banks up to ~35 deg, both directions
    assert np.radians(20) < T["roll"].max() < np.radians(45)
    assert -np.radians(45) < T["roll"].min() < -np.radians(20)


def test_box_survey_extent_and_airspeed(sim):
    T = sim.truth
    n, e, d = T["pos_n"], T["pos_e"], T["pos_d"]
    assert n.max() - n.min() == pytest.approx(300.0, abs=3.0)
    assert e.max() - e.min() == pytest.approx(200.0, abs=3.0)
    assert abs(n.min()) < 3 and abs(e.min()) < 3  # the box starts at the origin
    assert T["t"][-1] == pytest.approx(150.0, abs=0.02)
    # climbs and descents of about 20 m, flight path angles under 15 deg
    assert -d.max() < 58 and -d.min() > 78
    vh = np.hypot(T["vel_n"], T["vel_e"])
    assert np.degrees(np.arctan2(-T["vel_d"], vh)).max() < 15
    # downwind / upwind legs: 15 +- ~3.5 m/s ground speed
    assert vh.max() > 18 and vh.min() < 12
    # several survey legs: the course passes north and south at least twice each
    course = np.arctan2(T["vel_e"], T["vel_n"])
    north = np.abs(course) < 0.05
    south = np.abs(np.abs(course) - np.pi) < 0.05
    assert np.count_nonzero(np.diff(north.astype(int)) == 1) >= 2
    assert np.count_nonzero(np.diff(south.astype(int)) == 1) >= 2


# ----------------------------------------------------------------------------- IMU
def test_accelerometer_is_specific_force_of_the_path(quiet, sim):
    sf = specific_force_from_position(quiet.truth)
    acc = vec(quiet.streams["imu"], "accel_", "xyz")[:, 1:-1]
    # noiseless: the second difference of the integrated position matches to ~1e-4 m/s^2
    assert np.abs(acc - sf).max() < 2e-3
    assert np.abs(acc[2]).mean() > 9.0  # gravity is there, with the right sign (up = -z)
    assert np.mean(acc[2]) < 0
    # noisy: the residual is the bias plus white noise of sigma_a / sqrt(dt)
    T = sim.truth
    res = vec(sim.streams["imu"], "accel_", "xyz")[:, 1:-1] - specific_force_from_position(T)
    res -= vec(T, "accel_bias_", "xyz")[:, 1:-1]
    expected = TABLE2["accel"] / np.sqrt(0.01)
    np.testing.assert_allclose(res.std(axis=1), expected, rtol=0.05)
    np.testing.assert_allclose(res.mean(axis=1), 0.0, atol=5 * expected / np.sqrt(res.shape[1]))


def test_gyro_is_the_attitude_derivative(quiet, sim):
    w = rates_from_quaternions(quiet.truth)
    gyro = vec(quiet.streams["imu"], "gyro_", "xyz")[:, 1:-1]
    assert np.abs(gyro - w).max() < 2e-3
    np.testing.assert_allclose(vec(quiet.truth, "omega_", "xyz")[:, 1:-1], w, atol=2e-3)
    assert np.abs(w[2]).max() > 0.2  # turns do show
    T = sim.truth
    res = vec(sim.streams["imu"], "gyro_", "xyz")[:, 1:-1] - rates_from_quaternions(T)
    res -= vec(T, "gyro_bias_", "xyz")[:, 1:-1]
    np.testing.assert_allclose(res.std(axis=1), TABLE2["gyro"] / np.sqrt(0.01), rtol=0.05)


def test_bias_gauss_markov_statistics(sim):
    T = sim.truth
    dt = 0.01
    for key, tau, sigma in (
        ("gyro_bias_", TABLE2["tau_gyro"], TABLE2["gyro_bias"]),
        ("accel_bias_", TABLE2["tau_accel"], TABLE2["accel_bias"]),
    ):
        b = vec(T, key, "xyz")
        phi = np.exp(-dt / tau)
        innov = b[:, 1:] - phi * b[:, :-1]  # the discrete driving noise of eqs. 4-5
        std = sigma * np.sqrt(tau / 2 * (1 - phi**2))
        np.testing.assert_allclose(innov.std(axis=1), std, rtol=0.05)
        assert np.abs(np.corrcoef(innov[0, 1:], innov[0, :-1])[0, 1]) < 0.05
    # the process itself: stationary std sigma sqrt(tau/2) and autocorrelation exp(-lag/tau)
    rng = np.random.default_rng(1)
    x = fw._gauss_markov(rng, 400, 1.0, 3e-4, 800.0, size=4000)
    sd = 3e-4 * np.sqrt(400.0)
    np.testing.assert_allclose(x[:, [0, -1]].std(axis=0), sd, rtol=0.06)
    rho = np.mean(x[:, 0] * x[:, 200]) / sd**2
    assert rho == pytest.approx(np.exp(-200 / 800), abs=0.05)


# ----------------------------------------------------------------------------- sensors
def test_sensor_streams(sim):
    S, T, o = sim.streams, sim.truth, sim.meta["origin"]
    assert set(S) == {"imu", "gps", "mag", "baro", "airspeed", "air_angles", "attitude"}
    rates = {k: (len(s["t"]) - 1) / (s["t"][-1] - s["t"][0]) for k, s in S.items()}
    assert rates["imu"] == pytest.approx(100, rel=1e-3)
    assert rates["gps"] == pytest.approx(5, rel=1e-2)
    assert 10 <= rates["attitude"] <= 20
    idx = np.searchsorted(T["t"], S["gps"]["t"])
    n, e, d = geodetic_to_ned(S["gps"]["lat"], S["gps"]["lon"], S["gps"]["alt"], *o.values())
    err = np.stack([n, e, d]) - vec(T, "pos_", "ned")[:, idx]
    np.testing.assert_allclose(err.std(axis=1), TABLE2["gps_pos"], rtol=0.15)
    verr = vec(S["gps"], "vel_", "ned") - vec(T, "vel_", "ned")[:, idx]
    np.testing.assert_allclose(verr.std(axis=1), TABLE2["gps_vel"], rtol=0.15)
    # magnetometer: the Earth field rotated into the body (eq. 13), gauss
    m = vec(S["mag"], "mag_", "xyz")
    mi = np.searchsorted(T["t"], S["mag"]["t"])
    pred = np.einsum("nji,j->in", rot(T)[mi], np.array(fw.MAG_FIELD_GAUSS))
    np.testing.assert_allclose((m - pred).std(axis=1), TABLE2["mag"] * 1e4, rtol=0.05)
    # barometer: AMSL altitude, pressure decreasing with it
    bi = np.searchsorted(T["t"], S["baro"]["t"])
    berr = S["baro"]["alt"] - (o["alt"] - T["pos_d"][bi])
    assert berr.std() == pytest.approx(TABLE2["baro"], rel=0.1)
    np.testing.assert_allclose(fw._isa_altitude(S["baro"]["pressure"]), S["baro"]["alt"])
    assert 95000 < S["baro"]["pressure"].mean() < 100000
    # pitot along body x (eq. 15), vanes (eqs. 16-17)
    ai = np.searchsorted(T["t"], S["airspeed"]["t"])
    perr = S["airspeed"]["airspeed"] - T["v_r_x"][ai]
    assert perr.std() == pytest.approx(TABLE2["pitot"], rel=0.1)
    assert abs(perr.mean()) < 0.02
    aerr = S["air_angles"]["alpha"] - T["alpha"][ai]
    assert aerr.std() == pytest.approx(TABLE2["alpha"], rel=0.1)
    # autopilot attitude: truth + small noise
    ti = np.searchsorted(T["t"], S["attitude"]["t"])
    rerr = S["attitude"]["roll"] - T["roll"][ti]
    assert rerr.std() == pytest.approx(TABLE2["attitude_rp"], rel=0.15)
    f = sim.to_flight()
    assert f.meta.vehicle_type == "fixedwing" and f.meta.utc_epoch == fw.DEFAULT_UTC


def test_truth_columns_known():
    from windcli.sim.base import TRUTH_COLUMNS

    r = simulate(duration=5.0)
    assert set(r.truth) <= set(TRUTH_COLUMNS)
    assert {"pos_n", "qw", "omega_x", "gyro_bias_x", "wind_n", "v_r_x", "alpha"} <= set(r.truth)
    assert all(len(v) == 500 for v in r.truth.values())
    r.truth_stream()


def test_tower(sim):
    a = sim.anemometer
    assert a["kind"] == "tower" and sorted(a["levels"]) == [30.0, 45.0, 60.0]
    t = a["t"]
    assert t[0] == pytest.approx(sim.meta["utc_epoch"])
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-6)
    for wn, we, wd in a["levels"].values():
        assert len(wn) == len(t) == 1500
        np.testing.assert_allclose([wn.mean(), we.mean(), wd.mean()], PAPER_WIND, atol=0.01)
        assert wn.std() == pytest.approx(TABLE2["tower"], rel=0.1)


# ----------------------------------------------------------------------------- wind objects
class GustyWind:
    """Stand-in for windcli.sim.wind.WindField: mean + gusts along the path, and a tower."""

    def __init__(self, mean, with_mean=True):
        self.mean = np.asarray(mean, float)
        if with_mean:
            self.mean_wind = lambda t: self._slow(np.atleast_1d(t))

    def _slow(self, t):
        m = np.repeat(self.mean[:, None], t.size, axis=1)
        m[1] += 1.0 * np.sin(2 * np.pi * t / 120.0)  # a slow swing of the mean
        return m

    def along_path(self, t, pos_ned, vel_ned):
        pos = np.asarray(pos_ned)
        assert pos.shape == (3, len(t)) and np.asarray(vel_ned).shape == (3, len(t))
        gust = np.stack(
            [
                0.8 * np.sin(pos[0] / 7.0 + 0.3 * t),
                0.6 * np.cos(pos[1] / 5.0),
                0.3 * np.sin(t * 3.1),
            ]
        )
        return self._slow(np.asarray(t)) + gust

    def tower(self, t, point):
        return self._slow(np.asarray(t)) + np.array([0.0, 0.0, -0.01 * point[2]])[:, None]


@pytest.mark.parametrize("with_mean", [True, False])
def test_varying_wind_keeps_triangle_and_imu(with_mean):
    wind = GustyWind((3.0, -2.0, 0.2), with_mean=with_mean)
    r = simulate(seed=5, wind=wind, noise=QUIET)
    T = r.truth
    R = rot(T)
    w = vec(T, "wind_", "ned")
    # the truth wind is the object's wind at the final path
    np.testing.assert_allclose(
        w, wind.along_path(T["t"], vec(T, "pos_", "ned"), vec(T, "vel_", "ned")), atol=1e-12
    )
    v = np.einsum("nij,jn->in", R, vec(T, "v_r_", "xyz")) + w
    np.testing.assert_allclose(v, vec(T, "vel_", "ned"), atol=1e-9)
    acc = vec(r.streams["imu"], "accel_", "xyz")[:, 1:-1]
    assert np.abs(acc - specific_force_from_position(T)).max() < 2e-3
    assert (
        np.abs(vec(r.streams["imu"], "gyro_", "xyz")[:, 1:-1] - rates_from_quaternions(T)).max()
        < 2e-3
    )
    # gusts show in the airspeed about the commanded 15 m/s
    assert T["airspeed"].std() > 0.2
    assert T["airspeed"].mean() == pytest.approx(15.0, abs=0.3 if with_mean else 0.6)
    assert np.ptp(T["pos_n"]) == pytest.approx(300, abs=5) and np.ptp(T["pos_e"]) == pytest.approx(
        200, abs=5
    )
    # the tower comes from wind.tower at each height
    wn, we, wd = r.anemometer["levels"][45.0]
    assert wd.mean() == pytest.approx(0.2 + 0.45, abs=0.01)


def test_wind_field_if_available():
    wind_mod = pytest.importorskip("windcli.sim.wind")
    wf = wind_mod.WindField(mean=PAPER_WIND, sigma=1.0, length=50.0, model="dryden", seed=2)
    r = simulate(seed=1, wind=wf, duration=30.0)
    T = r.truth
    v = np.einsum("nij,jn->in", rot(T), vec(T, "v_r_", "xyz")) + vec(T, "wind_", "ned")
    np.testing.assert_allclose(v, vec(T, "vel_", "ned"), atol=1e-9)
    assert 0.5 < (T["wind_n"] - PAPER_WIND[0]).std() < 1.5


# ----------------------------------------------------------------------------- reproducibility
def test_deterministic_by_seed():
    a, b, c = (
        simulate(seed=11, duration=20),
        simulate(seed=11, duration=20),
        simulate(seed=12, duration=20),
    )
    for name in a.streams:
        for k in a.streams[name]:
            np.testing.assert_array_equal(a.streams[name][k], b.streams[name][k])
    for k in a.truth:
        np.testing.assert_array_equal(a.truth[k], b.truth[k])
    assert not np.array_equal(a.streams["imu"]["gyro_x"], c.streams["imu"]["gyro_x"])
    np.testing.assert_array_equal(a.truth["pos_n"], c.truth["pos_n"])  # same path, new noise


def test_options():
    r = simulate(duration=10, imu_hz=200, gps_hz=4, utc_start=1.5e9, origin=(52.0, 4.0, 0.0))
    assert len(r.streams["imu"]["t"]) == 2000 and r.meta["utc_epoch"] == 1.5e9
    assert (len(r.streams["gps"]["t"]) - 1) / r.streams["gps"]["t"][-1] == pytest.approx(
        4, rel=0.02
    )
    assert r.streams["gps"]["lat"][0] == pytest.approx(52.0 + 50 / 111_200, abs=1e-4)
    with pytest.raises(ValueError, match="unknown noise"):
        simulate(duration=1, noise={"gyr": 0})
    with pytest.raises(ValueError, match="wind too strong"):
        simulate(duration=5, wind=GustyWind((20.0, 0, 0)))


def test_speed():
    simulate(duration=5)  # imports, caches
    best = min(_timed() for _ in range(3))
    # 200 flights of 150 s on 2 cores in well under a minute needs << 0.6 s a flight
    assert best < 0.3, f"one 150 s flight at 100 Hz took {best:.3f} s"


def _timed():
    t0 = time.perf_counter()
    simulate(seed=1)
    return time.perf_counter() - t0
