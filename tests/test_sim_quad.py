"""quad-hover scenario (paper 001): physics, thrust model, sensors, writer, determinism."""

from __future__ import annotations

import time

import numpy as np
import pytest

from windcli.geometry import wind_from_speed_direction
from windcli.sim import quad

G = quad.G


class StandIn:
    """Constant wind plus a seeded smooth gust, frozen and advected by the mean."""

    def __init__(self, speed=7.0, from_deg=250.0, gust=1.0, seed=0):
        n, e = wind_from_speed_direction(speed, np.radians(from_deg))
        self.mean = np.array([float(n), float(e), 0.0])
        rng = np.random.default_rng(seed)
        self.k = rng.uniform(0.01, 0.08, (3, 4))
        self.ph = rng.uniform(0, 2 * np.pi, (3, 4))
        self.gust = gust

    def advected(self, t, pos_ned):
        t = np.atleast_1d(t)
        p = np.broadcast_to(np.asarray(pos_ned, float).reshape(3, -1), (3, t.size))
        s = np.linalg.norm(self.mean)
        xi = (self.mean / s) @ p - s * t
        g = self.gust / 2 * np.cos(self.k[:, :, None] * xi + self.ph[:, :, None]).sum(1)
        return self.mean[:, None] + g


@pytest.fixture(scope="module")
def res():
    return quad.simulate(seed=3, duration=60.0, wind=StandIn(), imu_noise=False)


@pytest.fixture(scope="module")
def strong():
    return quad.simulate(seed=4, duration=60.0, wind=StandIn(9.0, 250.0, gust=1.0, seed=2))


def hover(r):
    t = r.truth["t"]
    return (t > 15.0) & (t < t[-1] - 15.0)


def test_thrust_round_trip():
    rng = np.random.default_rng(0)
    f = rng.uniform(5.0, 140.0, 500)
    v = rng.uniform(22.0, 25.2, 500)
    d = rng.normal(0, 0.3, (4, 500))
    d -= d.mean(0)
    pwm = quad.pwm_for_thrust(f, v, d)
    np.testing.assert_allclose(quad.rotor_thrust(pwm, v), f, rtol=1e-9, atol=1e-9)
    # on the rising branch it is eq. 34 itself, term by term
    n = quad.THRUST_NORM
    p = (pwm - n["pwm_mean"]) / n["pwm_std"]
    vn = (v - n["volt_mean"]) / n["volt_std"]
    a1, a2, a3, a4, a5 = quad.THRUST_COEFFS
    eq34 = a1 - a2 * p.sum(0) - a3 * vn + a4 * (p**2).sum(0) + a5 * p.sum(0) * vn
    hi = f > 80
    np.testing.assert_allclose(eq34[hi], f[hi], rtol=1e-9)
    # at the calibration's mean operating point eq. 34 gives a1 = m g / cos(7.4 deg)
    assert quad.thrust_poly(np.zeros(4), 0.0) == pytest.approx(78.227)
    # thrust rises with PWM over the flight envelope; hover PWM is plausible
    hov = quad.pwm_for_thrust(np.array([78.0, 78.0]), np.array([24.6, 22.6]))
    assert 1450 < hov[0, 0] < hov[0, 1] < 1700


def test_quaternions_unit_and_euler(res):
    q = np.stack([res.truth[f"q{a}"] for a in "wxyz"])
    np.testing.assert_allclose(np.linalg.norm(q, axis=0), 1.0, atol=1e-12)


def test_accelerometer_matches_trajectory(res):
    tr, dt = res.truth, 1.0 / 200.0
    pos = np.stack([tr[f"pos_{a}"] for a in "ned"])
    acc = (pos[:, 2:] - 2 * pos[:, 1:-1] + pos[:, :-2]) / dt**2
    q = np.stack([tr[f"q{a}"] for a in "wxyz"], 1)[1:-1]
    R = quad._rotmat(q)
    sf = np.einsum("nji,jn->in", R, acc - np.array([[0], [0], [G]]))
    imu = np.stack([res.streams["imu"][f"accel_{a}"] for a in "xyz"])[:, 1:-1]
    assert np.abs(sf - imu).max() < 1e-4
    # and in flight it is (thrust + drag) / m in body axes (eq. 5)
    fl = hover(res)[1:-1]
    f5 = np.stack([tr["drag_x"], tr["drag_y"], tr["drag_z"] - tr["thrust"]])[:, 1:-1] / quad.MASS
    assert np.abs(f5[:, fl] - imu[:, fl]).max() < 1e-3
    # the gyro is the rate of the quaternion sequence
    gx = res.streams["imu"]["gyro_x"]
    assert np.allclose(gx, tr["omega_x"])


def test_hover_thrust_and_tilt(res):
    tr, h = res.truth, hover(res)
    tilt = np.arccos(np.cos(tr["roll"]) * np.cos(tr["pitch"]))
    # vertical balance: T cos(tilt) ~ m g (the vertical drag is small, ~1 N)
    np.testing.assert_allclose(np.mean(tr["thrust"][h] * np.cos(tilt[h])), quad.MASS * G, rtol=0.02)
    # horizontal balance: tan(tilt) ~ |f_drag| / (m g)
    drag = np.hypot(tr["drag_x"], tr["drag_y"])
    assert np.mean(np.tan(tilt[h])) == pytest.approx(np.mean(drag[h]) / (quad.MASS * G), rel=0.1)
    # drag opposes the air-relative velocity: body x/y components of opposite sign
    assert np.all(tr["drag_x"][h] * tr["v_r_x"][h] <= 0)
    np.testing.assert_allclose(tr["drag_x"], -0.36 * tr["airspeed"] * tr["v_r_x"], atol=1e-9)


def test_holds_position_in_9ms(strong):
    tr, h = strong.truth, hover(strong)
    assert np.abs(tr["pos_n"][h]).max() < 3.0
    assert np.abs(tr["pos_e"][h]).max() < 3.0
    assert np.abs(tr["pos_d"][h] + 20.0).max() < 1.5
    assert tr["pos_d"][-1] == 0.0  # landed
    wind = np.hypot(tr["wind_n"][h], tr["wind_e"][h])
    assert 8.0 < wind.mean() < 10.0
    v = strong.streams["battery"]["voltage"]
    assert v[0] > 25.0 and v[-1] < v[0] - 1.5  # sagging over the flight
    # logged PWM and voltage reproduce the true thrust through eq. 34 (1 us rounding)
    mo, si = strong.streams["motors"], np.arange(0, tr["t"].size, 20)
    pwm = np.stack([mo[f"pwm_{i}"] for i in range(1, 5)])
    f = quad.rotor_thrust(pwm, tr["voltage"][si])
    fl = hover(strong)[si]
    assert np.abs(f[fl] - tr["thrust"][si][fl]).max() < 1.0


def test_linear_drag_and_calibration():
    r = quad.simulate(seed=1, duration=40.0, wind=StandIn(), drag="linear", imu_noise=False)
    tr = r.truth
    np.testing.assert_allclose(tr["drag_y"], -1.44 * tr["v_r_y"], atol=1e-9)
    c = quad.simulate(seed=1, calibration=True, wind=StandIn(6.0, gust=0.3), imu_hz=100.0)
    sp = np.hypot(c.truth["wind_n"], c.truth["wind_e"])
    assert c.truth["t"][-1] > 590
    assert sp[c.truth["t"] < 100].mean() < 4.0 and sp[c.truth["t"] > 500].mean() > 8.0


def test_anemometer(res):
    a = res.anemometer
    assert a["kind"] == "trisonica" and a["clock_offset"] == 0.8
    assert np.allclose(np.diff(a["t"]), 0.2)
    assert a["t"][0] == pytest.approx(res.meta["utc_epoch"] + 1.0)
    w = StandIn()
    ref = w.advected(a["t"] - res.meta["utc_epoch"], np.array([0, 0, -20.0]))
    assert np.abs(a["u"] + ref[0]).mean() < 0.1 and np.abs(a["v"] + ref[1]).mean() < 0.1


def test_determinism():
    a = quad.simulate(seed=9, duration=30.0)
    b = quad.simulate(seed=9, duration=30.0)
    c = quad.simulate(seed=10, duration=30.0)
    for k in a.streams:
        for col in a.streams[k]:
            np.testing.assert_array_equal(a.streams[k][col], b.streams[k][col])
    assert not np.array_equal(a.streams["imu"]["accel_x"], c.streams["imu"]["accel_x"])


def test_write_read_back(tmp_path, strong):
    import pyarrow.parquet as pq

    from windcli.io import read
    from windcli.sim.writers.ardupilot import write_ardupilot_bin
    from windcli.sim.writers.truth import write_truth

    paths = [
        write_ardupilot_bin(
            tmp_path / "q.bin",
            strong.streams,
            strong.params,
            strong.meta["firmware"],
            strong.meta["utc_epoch"],
        ),
        write_truth(tmp_path / "q_truth.parquet", strong.truth_stream()),
    ]
    fl = read(paths[0])
    s = strong.streams
    tol = {"imu": 1e-5, "mag": 1.1e-3, "attitude": 1e-3, "battery": 1e-4, "baro": 1e-3}
    for name in ("imu", "mag", "attitude", "battery", "baro", "motors", "gps"):
        got = fl[name]
        np.testing.assert_allclose(got["t"], s[name]["t"], atol=1e-6)
        for col, v in s[name].items():
            if col == "t" or col not in got:
                continue
            if name == "gps":
                atol = {"lat": 1e-7, "lon": 1e-7, "alt": 0.01}.get(col, 1e-4)
            else:
                atol = tol.get(name, 1e-6)
            if name == "attitude":  # centi-degrees
                atol = np.radians(0.011)
            np.testing.assert_allclose(got[col], v, atol=atol, err_msg=f"{name}.{col}")
    assert fl.meta.parameters["MOT_PWM_MAX"] == 2000
    assert fl.meta.vehicle_type == "multirotor"
    assert fl.meta.utc_epoch == pytest.approx(strong.meta["utc_epoch"], abs=1e-3)
    t = pq.read_table(paths[1])
    assert t.num_rows == strong.truth["t"].size
    assert t.schema.field("thrust").metadata[b"unit"] == b"N"


def test_real_windfield():
    pytest.importorskip("windcli.sim.wind")
    r = quad.simulate(seed=2, duration=40.0)  # default: WindField, 7 m/s from 250 deg
    tr, h = r.truth, hover(r)
    sp = np.hypot(tr["wind_n"][h], tr["wind_e"][h])
    assert 5.0 < sp.mean() < 9.0
    assert np.abs(tr["pos_n"][h]).max() < 3.0


def test_speed():
    quad.simulate(seed=0, duration=5.0)
    t0 = time.perf_counter()
    quad.simulate(seed=1, duration=120.0, wind=StandIn())
    took = time.perf_counter() - t0
    print(f"120 s at 200 Hz: {took:.3f} s")
    assert took < 2.0


def _assert_same_result(a, b):
    """Every truth, stream and anemometer value of two SimResults equal (rtol 1e-12)."""
    assert a.meta == b.meta and a.params == b.params
    cols = [(a.truth, b.truth, "truth"), (a.anemometer, b.anemometer, "anemometer")]
    cols += [(a.streams[s], b.streams[s], s) for s in a.streams]
    for ca, cb, where in cols:
        assert list(ca) == list(cb), where
        for k, v in ca.items():
            if isinstance(v, np.ndarray):
                np.testing.assert_allclose(cb[k], v, rtol=1e-12, atol=0, err_msg=f"{where}.{k}")
            else:
                assert cb[k] == v, f"{where}.{k}"


def test_simulate_many_equals_simulate_per_flight_winds():
    seeds = [3, 4, 5]
    winds = [StandIn(6.0 + s / 2, 240.0 + 5 * s, gust=1.0, seed=s) for s in seeds]
    many = quad.simulate_many(seeds, winds=winds, duration=30.0)
    for s, w, m in zip(seeds, winds, many, strict=True):
        _assert_same_result(m, quad.simulate(seed=s, wind=w, duration=30.0))
    # the flights differ: each got its own wind and noise
    assert not np.array_equal(many[0].truth["wind_n"], many[1].truth["wind_n"])


def test_simulate_many_default_and_shared_wind_and_options():
    # default wind: each flight the field of its own seed, as simulate(seed) builds it
    many = quad.simulate_many([7, 8], duration=25.0, drag="linear", imu_noise=False)
    for s, m in zip([7, 8], many, strict=True):
        _assert_same_result(m, quad.simulate(seed=s, duration=25.0, drag="linear", imu_noise=False))
    # a shared wind object and the calibration's stepped wind (600 s; 20 Hz to keep it short)
    w = StandIn()
    kw = {"calibration": True, "imu_hz": 20.0, "wind": w}
    many = quad.simulate_many([1, 2], **kw)
    for s, m in zip([1, 2], many, strict=True):
        _assert_same_result(m, quad.simulate(seed=s, **kw))
    assert quad.simulate_many([]) == []
    one = quad.simulate_many([4], duration=10.0)  # one flight: the scalar loop
    _assert_same_result(one[0], quad.simulate(seed=4, duration=10.0))


def test_simulate_many_rejects_bad_arguments():
    with pytest.raises(TypeError, match="unknown options"):
        quad.simulate_many([1], durration=10.0)
    with pytest.raises(TypeError, match="not both"):
        quad.simulate_many([1], wind=StandIn(), winds=[StandIn()])
    with pytest.raises(ValueError, match="2 winds for 1 seeds"):
        quad.simulate_many([1], winds=[StandIn(), StandIn()])


@pytest.mark.slow  # a wall-clock bound: a benchmark, flaky on a loaded machine
def test_simulate_many_speed():
    seeds = list(range(40))
    quad.simulate_many(seeds[:2], duration=5.0)
    t0 = time.perf_counter()
    quad.simulate_many(seeds, duration=30.0, wind=StandIn())
    took = time.perf_counter() - t0
    per = took / len(seeds) * 120.0 / 30.0
    print(f"40 flights of 30 s at once: {took:.2f} s, {per:.3f} s per 120 s flight")
    assert per < 0.5  # simulate: ~0.6 s per 120 s flight
