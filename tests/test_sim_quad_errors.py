"""Quad sensor-error profiles (windcli.sim.errors.QuadErrors, quad.simulate(errors=...)):
ideal is today's simulator bit for bit; the realistic vehicle's drag and thrust are measurably
not the filters' models (eq. 7, eq. 34); biases, GPS and the mast enter as documented; a
seed's calibration and test flights share one true vehicle."""

from __future__ import annotations

import hashlib
import sys

import numpy as np
import pytest

from windcli.errors import WindcliError
from windcli.sim import errors, quad
from windcli.sim.errors import QuadErrors
from windcli.sim.scenarios import run

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_sim_quad import StandIn  # noqa: E402

G = quad.G


def _digest(r) -> str:
    h = hashlib.sha256()
    for name in sorted(r.streams):
        for c in sorted(r.streams[name]):
            h.update(np.ascontiguousarray(r.streams[name][c], dtype=np.float64).tobytes())
    for c in sorted(r.truth):
        h.update(np.ascontiguousarray(r.truth[c], dtype=np.float64).tobytes())
    for c in ("t", "u", "v", "w"):
        h.update(np.ascontiguousarray(r.anemometer[c], dtype=np.float64).tobytes())
    return h.hexdigest()


def _same(a, b):
    assert a.meta == b.meta
    for name in a.streams:
        for c, v in a.streams[name].items():
            np.testing.assert_array_equal(v, b.streams[name][c], err_msg=f"{name}.{c}")
    for c, v in a.truth.items():
        np.testing.assert_array_equal(v, b.truth[c], err_msg=c)
    for c in ("t", "u", "v", "w"):
        np.testing.assert_array_equal(a.anemometer[c], b.anemometer[c])


def test_ideal_is_todays_simulator_bit_for_bit():
    plain = run("quad-hover", seed=7, duration=12.0, imu_hz=100.0)
    # the digest of this flight before the profiles existed (commit 949c630)
    assert _digest(plain) == "920ec51860669d71ee8f7634dda326cdc075187b7a346e30c0a8b4b5e484e9a7"
    for prof in ("ideal", {}, {"base": "ideal"}, QuadErrors()):
        _same(plain, run("quad-hover", seed=7, duration=12.0, imu_hz=100.0, sensor_errors=prof))
    assert "sensor_errors" not in plain.meta


def _hover(r, margin=20.0):
    t = r.truth["t"]
    return (t > margin) & (t < t[-1] - margin)


@pytest.fixture(scope="module")
def cal_flight():
    """A calibration hover (3-9 m/s) of a vehicle with a 35 % rotor-drag share, the ESC
    curve and translational lift; no sensor noise (the models are what is tested)."""
    e = QuadErrors(
        drag_linear_fraction=(0.35, 0.35, 0.35),
        translational_lift=0.15,
        axial_inflow=0.3,
        esc_expo=0.7,
        esc_volt_exponent=1.8,
        hover_throttle=0.55,
        motor_gain=(0.02, -0.01, -0.02, 0.01),
        profile="test",
    )
    w = StandIn(6.0, gust=1.0)
    kw = {"calibration": True, "wind": w, "imu_hz": 50.0, "imu_noise": False}
    return quad.simulate(seed=1, errors=e, **kw), quad.simulate(seed=1, **kw), e


def test_true_drag_is_not_eq7(cal_flight):
    r, ideal, e = cal_flight
    tr, h = r.truth, _hover(r)
    v_r = np.stack([tr[f"v_r_{a}"][h] for a in "xyz"])
    static = tr["thrust"][h] / quad.airspeed_thrust_factor(
        v_r, e.translational_lift, e.axial_inflow
    )
    sp, rr = tr["airspeed"][h], np.sqrt(static / (quad.MASS * G))  # rotor-speed ratio
    k2, k1 = quad._drag_coefficients(quad._setup(**_setup_kw()), e)
    for i, a in enumerate("xyz"):
        v, f = tr[f"v_r_{a}"][h], tr[f"drag_{a}"][h]
        # eq. 7 quadratic with an offset (what calibrate fits): a residual of the size of
        # the linear share it cannot represent (4-8 % of the drag's variation here) ...
        A = np.stack([-sp * v, np.ones_like(v)], 1)
        res = f - A @ np.linalg.lstsq(A, f, rcond=None)[0]
        share = -k1[i] * rr * v
        res_share = share - A @ np.linalg.lstsq(A, share, rcond=None)[0]
        np.testing.assert_allclose(res.std(), res_share.std(), rtol=0.02)
        if a != "z":
            assert 0.03 * f.std() < res.std() < 0.12 * f.std(), (a, res.std(), f.std())
        # ... eq. 7 with every term (d0 + D1 v + D2 |v| v) still misses the rotor-speed factor
        A3 = np.stack([-sp * v, -v, np.ones_like(v)], 1)
        res3 = f - A3 @ np.linalg.lstsq(A3, f, rcond=None)[0]
        # the documented form fits to the loop's one-step thrust lag
        At = np.stack([-sp * v, -rr * v], 1)
        ct = np.linalg.lstsq(At, f, rcond=None)[0]
        np.testing.assert_allclose(ct, [k2[i], k1[i]], rtol=2e-3)
        rest = f - At @ ct
        assert rest.std() < 0.05 * res3.std() and res3.std() > 1e-3, (a, rest.std(), res3.std())
    # the ideal flight's drag is eq. 7 exactly
    np.testing.assert_allclose(
        ideal.truth["drag_x"], -0.36 * ideal.truth["airspeed"] * ideal.truth["v_r_x"], atol=1e-9
    )
    # the true drag at the reference speed is drag_scale x eq. 7 (here 1): k2 V^2 + k1 V
    np.testing.assert_allclose(k2 * 49.0 + k1 * 7.0, np.array(quad.DRAG_QUADRATIC) * 49.0)


def _setup_kw():
    import inspect

    d = {
        k: v.default
        for k, v in inspect.signature(quad.simulate).parameters.items()
        if k not in ("seed", "wind", "errors")
    }
    return {**d, "calibration": True, "imu_hz": 50.0}


def test_thrust_depends_on_airspeed_and_the_esc_curve(cal_flight):
    r, ideal, e = cal_flight
    tr, mo = r.truth, r.streams["motors"]
    si = np.arange(0, tr["t"].size, 5)
    h = _hover(r)[si]
    pwm = np.stack([mo[f"pwm_{i}"] for i in range(1, 5)])[:, h]
    v_r = np.stack([tr[f"v_r_{a}"][si][h] for a in "xyz"])
    f = tr["thrust"][si][h]
    lift = quad.airspeed_thrust_factor(v_r, e.translational_lift, e.axial_inflow)
    # the logged PWM and voltage through the ESC curve, times the airspeed factor, give the
    # true thrust (1 us PWM rounding: ~0.3 N)
    est = quad.esc_thrust(pwm, tr["voltage"][si][h], e) * lift
    assert np.abs(est - f).max() < 0.6
    # the thrust per PWM varies with the air-relative velocity through the rotors (here by
    # 3-8 % RMS: vertical gusts change the inflow): eq. 34 has no term for it
    assert 0.02 < lift.std() < 0.1
    assert np.corrcoef(lift, v_r[2])[0, 1] > 0.8  # body-z air speed: more thrust descending


def test_airspeed_factor_and_esc_curve():
    # edgewise 7 m/s: translational lift, c_tl v^2 / (v^2 + v_i^2) with v_i = 6.3 m/s
    v = np.array([[7.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T
    k = quad.airspeed_thrust_factor(v, 0.15, 0.3)
    vi = quad.VI_HOVER
    assert 6.0 < vi < 6.6
    np.testing.assert_allclose(k, [1 + 0.15 * 49 / (49 + vi**2), 1.0, 1 - 0.3 / vi])
    # the ESC curve hovers at hover_throttle at 23.85 V and is not eq. 34: a least-squares
    # eq. 34 over the flight envelope fits it to a few tenths of a newton at worst (the
    # voltage^beta x throttle^2 term and the per-motor gains)
    e = QuadErrors(esc_expo=0.7, esc_volt_exponent=1.8, hover_throttle=0.55,
                   motor_gain=(0.02, -0.01, -0.02, 0.01))  # fmt: skip
    assert quad.esc_thrust(np.full((4, 1), 1550.0), 23.85, e)[0] == pytest.approx(
        quad.MASS * G * (1 + 0.0) * 1.0, rel=1e-9
    )
    rng = np.random.default_rng(0)
    volt = rng.uniform(22.5, 25.2, 2000)
    pwm = rng.uniform(1450, 1700, 2000) + rng.normal(0, 15, (4, 2000))
    T = quad.esc_thrust(pwm, volt, e)
    n = quad.THRUST_NORM
    p = (pwm - n["pwm_mean"]) / n["pwm_std"]
    vn = (volt - n["volt_mean"]) / n["volt_std"]
    A = np.stack([np.ones_like(vn), -p.sum(0), -vn, (p * p).sum(0), vn * p.sum(0)], 1)
    res = T - A @ np.linalg.lstsq(A, T, rcond=None)[0]
    assert 0.02 < res.std() < 0.3 and np.abs(res).max() > 0.1


def test_vehicle_shared_by_the_seeds_flights():
    cal = errors.draw("realistic", 1003, kind="quad", flight="calibration")
    hov = errors.draw("realistic", 1003, kind="quad", flight="hover")
    other = errors.draw("realistic", 1004, kind="quad", flight="hover")
    vehicle = ("drag_scale", "drag_linear_fraction", "esc_expo", "translational_lift")
    vehicle += ("motor_gain", "mast_bearing_deg", "anemometer_heading_deg", "accel_offset")
    for k in vehicle:
        assert getattr(cal, k) == getattr(hov, k) != getattr(other, k), k
    for k in errors.QUAD_PER_FLIGHT:
        assert getattr(cal, k) != getattr(hov, k), k
    # and the scenarios draw them so: quad-calibration vs quad-hover of one seed
    a = run("quad-calibration", seed=1003, imu_hz=50.0, sensor_errors="realistic")
    b = run("quad-hover", seed=1003, duration=10.0, imu_hz=50.0, sensor_errors="realistic")
    ea, eb = a.meta["sensor_errors"], b.meta["sensor_errors"]
    assert ea["drag_scale"] == eb["drag_scale"] and ea["accel_bias"] != eb["accel_bias"]
    assert ea["accel_offset"] == eb["accel_offset"]  # the vehicle's, absorbed by d0
    assert a.meta["true_drag"] == b.meta["true_drag"]
    assert ea == QuadErrors(**_tuples(ea)).as_dict() == cal.as_dict()


def _tuples(d):
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def test_realistic_ranges_and_record():
    e = errors.draw("realistic", 1000, kind="quad", flight="hover")
    for k, (kind, a, b) in errors.QUAD_REALISTIC.items():
        v = np.atleast_1d(getattr(e, k))
        if kind == "uniform":
            assert np.all((v >= a) & (v <= b)), k
        elif kind == "fixed":
            assert np.all(v == a), k
    assert e.mast_distance == 20.0 and e.profile == "realistic" and not e.is_ideal()
    r = run("quad-hover", seed=1000, duration=8.0, imu_hz=50.0, sensor_errors="realistic")
    assert r.meta["sensor_errors"] == e.as_dict()
    assert "sensor-error profile realistic" in r.meta["description"]


def test_imu_biases_and_drift():
    kw = {"seed": 5, "duration": 30.0, "imu_hz": 100.0}
    ideal = run("quad-hover", **kw)
    b = run("quad-hover", sensor_errors={"accel_bias": [0.1, -0.2, 0.05],
                                         "gyro_bias": [1e-3, 0, -2e-3]}, **kw)  # fmt: skip
    for a, ba, bg in zip("xyz", (0.1, -0.2, 0.05), (1e-3, 0, -2e-3), strict=True):
        d = b.streams["imu"][f"accel_{a}"] - ideal.streams["imu"][f"accel_{a}"]
        np.testing.assert_allclose(d, ba, atol=1e-12)
        d = b.streams["imu"][f"gyro_{a}"] - ideal.streams["imu"][f"gyro_{a}"]
        np.testing.assert_allclose(d, bg, atol=1e-12)
        np.testing.assert_allclose(b.truth[f"accel_bias_{a}"] - ideal.truth[f"accel_bias_{a}"], ba)
    # the rest of the flight is untouched (the drag, thrust and mast are ideal)
    np.testing.assert_array_equal(b.streams["motors"]["pwm_1"], ideal.streams["motors"]["pwm_1"])
    # slow drift: a Gauss-Markov process of the given std, smooth at the IMU rate
    c = run("quad-hover", sensor_errors={"accel_drift": 0.05, "bias_drift_tau": 20.0}, **kw)
    d = np.stack([c.streams["imu"][f"accel_{a}"] - ideal.streams["imu"][f"accel_{a}"]
                  for a in "xyz"])  # fmt: skip
    assert 0.01 < d.std(axis=1).mean() < 0.1 and np.abs(np.diff(d, axis=1)).max() < 0.01


def test_coloured_gps():
    from windcli.geometry import geodetic_to_ned

    kw = {"seed": 6, "duration": 120.0, "imu_hz": 50.0}
    ideal = run("quad-hover", **kw)
    c = run("quad-hover", sensor_errors={"gps_pos_sigma": 0.5, "gps_pos_tau": 4.0}, **kw)
    o = ideal.meta["origin"]
    p = [geodetic_to_ned(x.streams["gps"]["lat"], x.streams["gps"]["lon"],
                         x.streams["gps"]["alt"], o["lat"], o["lon"], o["alt"])
         for x in (c, ideal)]  # fmt: skip
    dn, dd = p[0][0] - p[1][0], p[0][2] - p[1][2]
    assert 0.35 < dn.std() < 0.65 and 0.7 < dd.std() < 1.3  # vertical twice
    assert 0.9 < np.corrcoef(dn[1:], dn[:-1])[0, 1] < 0.99  # exp(-0.2 / 4) = 0.95


def _mast_wind(r):
    a = r.anemometer
    return a["t"] - r.meta["utc_epoch"], np.stack([-a["u"], -a["v"], -a["w"]])


def test_mast_sees_the_hover_wind_after_the_advection_delay():
    # default wind: 7 m/s from 250 deg, von Karman 1 m/s, L = 100 m; mast 20 m downwind
    kw = {"seed": 8, "duration": 80.0, "imu_hz": 50.0}
    e = {"mast_distance": 20.0, "mast_bearing_deg": 70.0, "anemometer_noise": 0.0}
    r = run("quad-hover", sensor_errors=e, **kw)
    np.testing.assert_allclose(r.anemometer["point_ned"], [20 * np.cos(np.radians(70)),
                               20 * np.sin(np.radians(70)), -20.0], atol=1e-9)  # fmt: skip
    t, wm = _mast_wind(r)
    tr = r.truth
    sel = (t > 25.0) & (t < tr["t"][-1] - 25.0)
    delay = 20.0 / 7.0
    for i, a in enumerate("ned"):
        at_hover = np.interp(t[sel], tr["t"], tr[f"wind_{a}"])
        before = np.interp(t[sel] - delay, tr["t"], tr[f"wind_{a}"])
        # the hover point's wind, delay s earlier (interpolation error of the 50 Hz truth)
        d = wm[i, sel] - before
        assert np.sqrt(np.mean(d**2)) < 0.01 and np.abs(d).max() < 0.08, a
        # and not the wind at the hover point at the same instant
        assert np.sqrt(np.mean((wm[i, sel] - at_hover) ** 2)) > 0.1, a
    # the ideal mast is at the hover point: the same wind at the same instant (+ 0.05 noise)
    i0 = run("quad-hover", **kw)
    t0, w0 = _mast_wind(i0)
    d = w0[0] - np.interp(t0, i0.truth["t"], i0.truth["wind_n"])
    assert np.abs(d[(t0 > 25) & (t0 < 55)]).max() < 0.25 and d.std() < 0.07


def test_crosswind_mast_decorrelates():
    """A mast across the wind samples partly other turbulence: correlation exp(-d / L)."""
    from windcli.sim.wind import WindField

    field = WindField(mean=(2.0, 5.5, 0.0), sigma=1.0, length=50.0, seed=3, extent=60000.0)
    t = np.arange(0.0, 8000.0, 0.5)
    hover = np.array([0.0, 0.0, -20.0])
    e = np.array([2.0, 5.5]) / np.hypot(2.0, 5.5)
    cross = np.degrees(np.arctan2(-e[0], e[1]))  # bearing perpendicular to the wind
    rhos = []
    for d in (0.0, 20.0, 50.0):
        q = QuadErrors(mast_distance=d, mast_bearing_deg=float(cross))
        p, wm = quad._mast_anemometer(field, t, hover, q, seed=1)
        assert abs(np.dot(p[:2] - hover[:2], e)) < 1e-9  # no along-wind offset
        uh = field.advected(t, hover) - field.mean[:, None]
        um = wm - field.mean[:, None]
        rhos.append(np.mean([np.corrcoef(uh[i], um[i])[0, 1] for i in range(3)]))
        # the mast's turbulence keeps its intensity
        np.testing.assert_allclose(um.std(axis=1), uh.std(axis=1), rtol=0.15)
    assert rhos[0] == pytest.approx(1.0)
    assert rhos[1] == pytest.approx(np.exp(-20 / 50), abs=0.08)
    assert rhos[2] == pytest.approx(np.exp(-1.0), abs=0.08)


def test_anemometer_heading_and_noise():
    kw = {"seed": 9, "duration": 30.0, "imu_hz": 50.0}
    a = run("quad-hover", sensor_errors={"anemometer_noise": 0.0}, **kw)
    b = run("quad-hover", sensor_errors={"anemometer_noise": 0.0,
                                         "anemometer_heading_deg": 5.0}, **kw)  # fmt: skip
    _, wa = _mast_wind(a)
    _, wb = _mast_wind(b)
    ang = np.degrees(np.arctan2(wb[1], wb[0]) - np.arctan2(wa[1], wa[0]))
    np.testing.assert_allclose((ang + 180) % 360 - 180, -5.0, atol=1e-9)
    np.testing.assert_allclose(np.hypot(wb[0], wb[1]), np.hypot(wa[0], wa[1]))
    c = run("quad-hover", sensor_errors={"anemometer_noise": 0.2}, **kw)
    _, wc = _mast_wind(c)
    assert np.diff(a.anemometer["t"]).mean() == pytest.approx(0.2)  # 5 Hz
    assert (wc - wa).std() == pytest.approx(0.2, rel=0.1)


def test_simulate_many_equals_simulate_with_errors():
    es = [errors.draw("realistic", s, kind="quad", flight="hover") for s in (11, 12)]
    winds = [StandIn(6.0 + s / 4, 250.0, seed=s) for s in (11, 12)]
    many = quad.simulate_many([11, 12], winds=winds, errors=es, duration=15.0, imu_hz=50.0)
    for s, w, e, m in zip((11, 12), winds, es, many, strict=True):
        one = quad.simulate(seed=s, wind=w, errors=e, duration=15.0, imu_hz=50.0)
        for c, v in one.truth.items():
            np.testing.assert_allclose(m.truth[c], v, rtol=1e-12, atol=0, err_msg=c)
        for c, v in one.streams["motors"].items():
            np.testing.assert_array_equal(m.streams["motors"][c], v)


def test_toml_profile(tmp_path):
    p = tmp_path / "site.toml"
    p.write_text('base = "realistic"\nmast_distance = {uniform = [10, 30]}\ndrag_scale = 1.1\n')
    e = errors.draw(p, 4, kind="quad", flight="hover")
    assert 10 <= e.mast_distance <= 30 and e.drag_scale == (1.1, 1.1, 1.1)
    assert e.esc_expo == errors.draw("realistic", 4, kind="quad").esc_expo
    assert e.profile == "site"


@pytest.mark.parametrize(
    "text, words",
    [
        ("hover_throttle = 1.5", "hover_throttle must be within 0..1"),
        ("drag_linear_fraction = [0.2, 0.3, 1.4]", "drag_linear_fraction must be within 0..1"),
        ("motor_gain = [0.1, 0.2]", "motor_gain needs 4 numbers"),
        ("mast_distanc = 20", "unknown quad sensor error 'mast_distanc'"),
        ("drag_scale = {uniform = [1.2, 0.8]}", "not a valid range"),
    ],
)
def test_bad_quad_profiles(tmp_path, text, words):
    p = tmp_path / "bad.toml"
    p.write_text(text + "\n")
    with pytest.raises(WindcliError) as ei:
        run("quad-hover", seed=0, duration=5.0, sensor_errors=p)
    assert words in str(ei.value)
    with pytest.raises(WindcliError, match="SensorErrors given for a quad"):
        errors.draw(errors.SensorErrors(), 0, kind="quad")
