"""The fixedwing-helix scenario (paper 002): trim, physics consistency, the helix, determinism."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from windcli.geometry import quat_to_euler
from windcli.sim import helix

G = helix.G


@pytest.fixture(scope="module")
def run120():
    """The default scenario (paper turbulence), noise off, 120 s at 100 Hz, timed."""
    helix.simulate(seed=0, duration=0.5)  # warm the lazy imports out of the timing
    t0 = time.perf_counter()
    r = helix.simulate(seed=11, duration=120.0, noise=False)
    r.meta["wall_s"] = time.perf_counter() - t0
    return r


def _rot(tr):
    q = np.stack([tr[f"q{a}"] for a in "wxyz"], -1)
    return helix._rotmats(q)


def test_trim_balances_forces_and_moments():
    rho = helix.isa_density(850.0)
    tr = helix.trim(20.0, 0.0, rho)
    P = {**helix.MTD2_BODY, **helix.MTD2_AERO}
    vr = (20.0 * math.cos(tr.alpha), 0.0, 20.0 * math.sin(tr.alpha))
    (fx, fy, fz), (ml, mm, mn) = helix.forces_moments(
        vr, (0.0, 0.0, 0.0), (0.0, tr.elevator, 0.0, tr.prop_speed), rho, P
    )
    w = P["mass"] * G
    assert fx == pytest.approx(w * math.sin(tr.theta), abs=1e-6)
    assert fz == pytest.approx(-w * math.cos(tr.theta), abs=1e-6)
    assert abs(fy) < 1e-12 and abs(ml) < 1e-12 and abs(mm) < 1e-6 and abs(mn) < 1e-12
    # plausible numbers for the MTD2 at 20 m/s (module notes): small alpha, about 44 N thrust
    assert 0.0 < tr.alpha < math.radians(3) and 150 < tr.prop_speed < 250
    assert tr.thrust == pytest.approx(-P["CX0"] * 0.5 * rho * 400 * P["S"], rel=0.05)
    # a descending trim needs less thrust
    assert helix.trim(20.0, math.radians(-4), rho).prop_speed < tr.prop_speed


def test_trim_holds_in_calm_air():
    """Started in trim with a constant wind, the closed loop stays there (no manoeuvre)."""
    r = helix.simulate(seed=1, duration=5.0, wind=(2.0, -1.0, 0.0), t_level=100.0, noise=False)
    tr = r.truth
    assert np.max(np.abs(tr["airspeed"] - 20.0)) < 1e-3
    assert np.max(np.abs(tr["pos_d"] + 250.0)) < 0.01
    assert np.max(np.abs(np.stack([tr[f"omega_{a}"] for a in "xyz"]))) < 1e-4
    # ground velocity = air velocity + wind
    assert tr["vel_n"][-1] == pytest.approx(20.0 * math.cos(0.0) + 2.0, abs=1e-3)
    assert tr["vel_e"][-1] == pytest.approx(-1.0, abs=1e-3)


def test_accelerometer_matches_second_derivative_of_position(run120):
    tr, imu = run120.truth, run120.streams["imu"]
    h = tr["t"][1] - tr["t"][0]
    pos = np.stack([tr[f"pos_{a}"] for a in "ned"], -1)
    acc = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / h**2
    R = _rot(tr)[1:-1]
    sf = np.einsum("nji,nj->ni", R, acc - np.array([0.0, 0.0, G]))
    meas = np.stack([imu[f"accel_{a}"] for a in "xyz"], -1)[1:-1]
    err = sf - meas
    # turbulence makes the acceleration rough on a 0.3 s scale: compare RMS with the signal
    assert np.sqrt(np.mean(err**2)) < 0.02 * np.sqrt(np.mean(meas**2))  # measured 0.8%
    assert np.median(np.abs(err)) < 0.05
    # the gyro is the true body rate; the aero stream's f_a is the same specific force
    assert np.array_equal(imu["gyro_x"], tr["omega_x"])
    assert np.allclose(run120.streams["aero"]["f_a_z"], imu["accel_z"])


def test_accelerometer_exact_without_turbulence():
    r = helix.simulate(seed=2, duration=40.0, wind=(3.0, 1.0, 0.0), noise=False)
    tr, imu = r.truth, r.streams["imu"]
    h = tr["t"][1] - tr["t"][0]
    pos = np.stack([tr[f"pos_{a}"] for a in "ned"], -1)
    acc = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / h**2
    sf = np.einsum("nji,nj->ni", _rot(tr)[1:-1], acc - np.array([0.0, 0.0, G]))
    meas = np.stack([imu[f"accel_{a}"] for a in "xyz"], -1)[1:-1]
    assert np.max(np.abs(sf - meas)) < 0.005  # m/s^2 (measured 1e-3), turn entry included


def test_specific_moment_matches_rate_derivative(run120):
    tr, aero = run120.truth, run120.streams["aero"]
    h = tr["t"][1] - tr["t"][0]
    om = np.stack([tr[f"omega_{a}"] for a in "xyz"], -1)
    P = helix.MTD2_BODY
    inertia = np.array([[P["Ixx"], 0, -P["Ixz"]], [0, P["Iyy"], 0], [-P["Ixz"], 0, P["Izz"]]])
    dom = (om[2:] - om[:-2]) / (2 * h)
    gyro_term = np.linalg.solve(inertia, np.cross(om @ inertia, om).T).T[1:-1]
    m_a = np.stack([aero[f"m_a_{a}"] for a in "xyz"], -1)[1:-1]
    err = dom - (gyro_term + m_a)  # eq. (1d)
    assert np.sqrt(np.mean(err**2)) < 0.05 * np.sqrt(np.mean(m_a**2))


def test_quaternions_unit_and_euler_consistent(run120):
    tr = run120.truth
    q = np.stack([tr[f"q{a}"] for a in "wxyz"], -1)
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) < 1e-12
    roll, pitch, yaw = quat_to_euler(q)
    assert np.allclose(roll, tr["roll"]) and np.allclose(yaw, tr["yaw"])
    att = run120.streams["attitude"]
    qa = np.stack([att[f"q{a}"] for a in "wxyz"], -1)
    assert np.allclose(np.linalg.norm(qa, axis=1), 1.0)


def test_helix_descends_and_turns_at_20_mps(run120):
    tr = run120.truth
    t = tr["t"]
    level = (t > 5) & (t < 20)
    turn = t > 30
    # level phase: altitude held, wings level, heading about North
    assert np.ptp(tr["pos_d"][level]) < 8.0
    assert np.abs(np.degrees(tr["roll"][level])).mean() < 3.0
    # helix: banked about 25 deg, descending about 1.5 m/s, turning about g tan(phi) / V
    assert np.degrees(tr["roll"][turn]).mean() == pytest.approx(25.0, abs=2.0)
    hloss = tr["pos_d"][-1] - tr["pos_d"][t.searchsorted(30.0)]
    assert hloss == pytest.approx(1.5 * (t[-1] - 30.0), rel=0.15)
    yaw = np.unwrap(tr["yaw"][turn])
    rate = (yaw[-1] - yaw[0]) / (t[turn][-1] - t[turn][0])
    assert rate == pytest.approx(G * math.tan(math.radians(25)) / 20.0, rel=0.15)
    assert (yaw[-1] - yaw[0]) > 2 * 2 * math.pi  # at least two full turns
    assert tr["airspeed"][turn].mean() == pytest.approx(20.0, abs=0.5)
    assert tr["airspeed"].std() > 1.0  # the turbulence is felt


def test_wind_triangle_and_probe(run120):
    tr = run120.truth
    R = _rot(tr)
    v = np.stack([tr[f"vel_{a}"] for a in "ned"], -1)
    w = np.stack([tr[f"wind_{a}"] for a in "ned"], -1)
    vr = np.stack([tr[f"v_r_{a}"] for a in "xyz"], -1)
    assert np.allclose(np.einsum("nji,nj->ni", R, v - w), vr, atol=1e-9)
    assert np.allclose(np.linalg.norm(vr, axis=1), tr["airspeed"])
    assert np.allclose(np.arctan2(vr[:, 2], vr[:, 0]), tr["alpha"])
    assert np.allclose(np.arcsin(vr[:, 1] / tr["airspeed"]), tr["beta"])
    # probe streams, noise off: the truth at their own times
    for name, col in (("airspeed", "airspeed"), ("air_angles", "alpha"), ("air_angles", "beta")):
        s = run120.streams[name]
        assert np.allclose(s[col], np.interp(s["t"], tr["t"], tr[col]))
    # the wind is the paper's turbulence about the 3 m/s default mean
    assert np.mean(w, axis=0) == pytest.approx(helix.DEFAULT_MEAN_WIND, abs=0.6)
    assert np.std(w[:, 2]) == pytest.approx(helix.PAPER_TURBULENCE_SIGMA, rel=0.2)


def test_sensor_noise_and_gps():
    r = helix.simulate(seed=5, duration=20.0)
    tr, s = r.truth, r.streams
    assert set(s) == {"imu", "gps", "attitude", "airspeed", "air_angles", "aero"}
    gyro_err = s["imu"]["gyro_x"] - tr["omega_x"] - tr["gyro_bias_x"]
    assert np.std(gyro_err) == pytest.approx(3e-3, rel=0.1)
    assert np.ptp(tr["accel_bias_z"]) > 0  # Gauss-Markov drift
    g = s["gps"]
    assert np.median(np.diff(g["t"])) == pytest.approx(0.2)
    from windcli.geometry import geodetic_to_ned

    n, e, d = geodetic_to_ned(g["lat"], g["lon"], g["alt"], 37.2296, -80.4139, 600.0)
    idx = np.searchsorted(tr["t"], g["t"])
    assert np.std(n - tr["pos_n"][idx]) == pytest.approx(0.5, rel=0.3)
    assert np.std(d - tr["pos_d"][idx]) == pytest.approx(1.0, rel=0.3)
    flight = r.to_flight()
    assert "aero" in flight.streams and r.meta["stream_units"]["aero"]["m_a_x"] == "rad/s^2"
    assert r.meta["utc_epoch"] == pytest.approx(1718467200.0)


def test_deterministic_by_seed():
    a = helix.simulate(seed=3, duration=8.0)
    b = helix.simulate(seed=3, duration=8.0)
    c = helix.simulate(seed=4, duration=8.0)
    for k in a.truth:
        assert np.array_equal(a.truth[k], b.truth[k]), k
    for name in a.streams:
        for k in a.streams[name]:
            assert np.array_equal(a.streams[name][k], b.streams[name][k]), (name, k)
    assert not np.allclose(a.truth["wind_n"], c.truth["wind_n"])


def test_simulate_many_equals_simulate():
    many = helix.simulate_many([3, 4], duration=2.0)
    for seed, m in zip([3, 4], many, strict=True):
        one = helix.simulate(seed=seed, duration=2.0)
        for k in ("pos_n", "pos_d", "qx", "airspeed", "omega_y"):
            assert np.allclose(m.truth[k], one.truth[k], atol=1e-9), k
        assert np.allclose(m.streams["imu"]["accel_z"], one.streams["imu"]["accel_z"])


def test_wind_object_along_path():
    class Gust:
        calls = []

        def along_path(self, t, pos, vel):
            self.calls.append((np.shape(t), np.shape(pos), np.shape(vel)))
            w = np.zeros((3, np.size(t)))
            w[0] = 4.0
            w[2] = -0.5 * np.sin(2 * np.pi * pos[0] / 200.0)  # updraft cells along the path
            return w

    gust = Gust()
    r = helix.simulate(seed=0, duration=10.0, wind=gust, noise=False)
    (st, sp, sv) = gust.calls[0]
    assert sp == (3, st[0]) and sv == (3, st[0])
    tr = r.truth
    assert np.allclose(tr["wind_n"], 4.0)
    expect = -0.5 * np.sin(2 * np.pi * tr["air_distance"] / 200.0)
    assert np.allclose(tr["wind_d"], expect, atol=1e-4)


def test_vonkarman_standin_statistics():
    rng = np.random.default_rng(0)
    ds, n = 0.1, 2**21
    w = helix.vonkarman_1d(rng, n, ds, 3.0, 6.096, band=(0.0, np.inf))
    assert np.std(w, axis=1) == pytest.approx([3.0, 3.0, 3.0], rel=0.1)


def test_runtime_120s(run120):
    """Report: wall time of one 120 s flight at 100 Hz (RK4 in a float loop)."""
    print(f"\nfixedwing-helix 120 s at 100 Hz: {run120.meta['wall_s']:.2f} s")
    assert run120.meta["wall_s"] < 6.0


def test_bad_wind_rejected():
    with pytest.raises(ValueError, match="wind"):
        helix.simulate(duration=1.0, wind=(1.0, 2.0))
