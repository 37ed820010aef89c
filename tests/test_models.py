"""Thrust, drag, tilt-map models and the least-squares statistics (windcli.models)."""

import math

import numpy as np
import pytest

from windcli.geometry import euler_to_quat
from windcli.models import (
    DragModel,
    G,
    PolynomialThrust,
    ThrustNormalisation,
    air_relative_velocity,
    euler_to_rotmat,
    fit_drag,
    fit_polynomial,
    fit_tilt_map,
    kfold_rmse,
    least_squares,
    projection_thrust,
    thrust_from_dict,
    tilt_angle,
    tilt_azimuth,
)
from windcli.sim import quad

SIM_NORM = ThrustNormalisation(**quad.THRUST_NORM)


def test_projection_thrust_hand_values():
    assert projection_thrust(7.91, 0.0, 0.0) == pytest.approx(7.91 * G)
    # 60 deg roll: cos = 1/2 doubles the thrust
    assert projection_thrust(2.0, math.pi / 3, 0.0) == pytest.approx(4 * G)
    # z_ddot is the NED down acceleration: accelerating down needs less thrust
    assert projection_thrust(1.0, 0.0, 0.0, z_ddot=1.0) == pytest.approx(G - 1.0)
    f = projection_thrust(1.0, np.array([0.1, 0.2]), np.array([0.3, 0.0]))
    assert f == pytest.approx(G / (np.cos([0.1, 0.2]) * np.cos([0.3, 0.0])))


def test_polynomial_matches_simulator_thrust_poly():
    rng = np.random.default_rng(1)
    pwm = rng.uniform(1450, 1700, (4, 200))
    volt = rng.uniform(22.5, 25.2, 200)
    m = PolynomialThrust(quad.THRUST_COEFFS, SIM_NORM)
    p = (pwm - 1500.0) / 30.0
    v = (volt - 23.85) / 0.78
    np.testing.assert_allclose(m(pwm, volt), quad.thrust_poly(p, v), rtol=1e-12)
    # on the rising branch the simulator's rotor thrust is eq. 34
    r = m.rising(pwm, volt)
    assert r.any() and not r.all()
    np.testing.assert_allclose(m(pwm, volt)[r], quad.rotor_thrust(pwm, volt)[r], rtol=1e-12)
    # hand value: all p = 0, volt = 0 -> a1
    assert m(np.full((4, 1), 1500.0), [23.85])[0] == pytest.approx(78.2270)


def test_polynomial_renormalised_and_dict_round_trip():
    m = PolynomialThrust(quad.THRUST_COEFFS, SIM_NORM)
    m2 = m.renormalised(ThrustNormalisation(1546.0, 39.0, 23.6, 0.58))
    pwm = np.random.default_rng(2).uniform(1400, 1700, (4, 50))
    volt = np.linspace(22, 25, 50)
    np.testing.assert_allclose(m2(pwm, volt), m(pwm, volt), rtol=1e-12)
    np.testing.assert_allclose(m2.renormalised(SIM_NORM).coefficients, quad.THRUST_COEFFS)
    back = thrust_from_dict(m2.to_dict())
    assert back == m2


def test_fit_polynomial_recovers_exact_coefficients():
    rng = np.random.default_rng(3)
    pwm = rng.uniform(1560, 1700, (4, 400))
    volt = rng.uniform(22.5, 25.2, 400)
    true = PolynomialThrust(quad.THRUST_COEFFS, SIM_NORM)
    m, res = fit_polynomial(pwm, volt, true(pwm, volt))
    np.testing.assert_allclose(m(pwm, volt), true(pwm, volt), atol=1e-9)
    np.testing.assert_allclose(m.renormalised(SIM_NORM).coefficients, quad.THRUST_COEFFS, rtol=1e-8)
    assert res.n == 400 and res.rms < 1e-9 and res.r2 == pytest.approx(1.0)
    # the normalisation is the data's z-score
    assert m.norm.pwm_mean == pytest.approx(pwm.mean())
    assert m.norm.volt_std == pytest.approx(volt.std())


def test_drag_sign_convention_and_forms():
    v = np.array([[2.0, 0.0, 0.0], [0.0, -3.0, 4.0]])
    d = DragModel("quadratic", D2=[0.36, 0.28, 0.35])
    f = d(v)
    # opposes v_r: negative along +x
    assert f[0] == pytest.approx([-0.36 * 2 * 2, 0, 0])
    assert f[1] == pytest.approx([0, 0.28 * 5 * 3, -0.35 * 5 * 4])
    lin = DragModel("linear", D1=[2.74, 1.44, 2.67], d0=[0.1, 0, 0])
    assert lin(np.array([1.0, 1.0, 1.0])) == pytest.approx([0.1 - 2.74, -1.44, -2.67])
    both = DragModel("both", D1=np.eye(3), D2=np.eye(3) * 0.5)
    assert both(np.array([0, 0, 2.0])) == pytest.approx([0, 0, -2 - 0.5 * 2 * 2])
    full = DragModel("linear", D1=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], diagonal=False)
    assert full(np.array([0, 1.0, 0])) == pytest.approx([-0.5, -1, 0])
    for m in (d, lin, both, full):
        r = DragModel.from_dict(m.to_dict())
        np.testing.assert_allclose(r(v), m(v))
    with pytest.raises(ValueError):
        DragModel("cubic", D1=np.eye(3))


def test_drag_matches_simulator_convention():
    """The simulator's f_d = -D2 |v_r| v_r with v_r = R^T (v - w) is our DragModel."""
    rng = np.random.default_rng(4)
    n = 50
    roll, pitch, yaw = rng.normal(0, 0.2, n), rng.normal(0, 0.2, n), rng.uniform(0, 6, n)
    R = euler_to_rotmat(roll, pitch, yaw)
    np.testing.assert_allclose(R, quad._rotmat(euler_to_quat(roll, pitch, yaw)), atol=1e-12)
    v, w = rng.normal(0, 1, (n, 3)), rng.normal(0, 5, (n, 3))
    vr = air_relative_velocity(R, v, w)
    np.testing.assert_allclose(vr[0], R[0].T @ (v[0] - w[0]))
    f = DragModel("quadratic", D2=quad.DRAG_QUADRATIC)(vr)
    s = np.linalg.norm(vr, axis=1)
    np.testing.assert_allclose(f, -np.array(quad.DRAG_QUADRATIC) * s[:, None] * vr)


@pytest.mark.parametrize("form", ["linear", "quadratic", "both"])
def test_fit_drag_recovers_known_matrices(form):
    rng = np.random.default_rng(5)
    vr = rng.normal(0, 4, (2000, 3))
    true = DragModel(
        form,
        D1=[2.74, 1.44, 2.67] if form != "quadratic" else None,
        D2=[0.36, 0.28, 0.35] if form != "linear" else None,
        d0=[0.3, -0.2, 0.0],
    )
    f = true(vr) + rng.normal(0, 0.05, vr.shape)
    model, fits = fit_drag(vr, f, form, offset=True)
    if true.D1 is not None:
        np.testing.assert_allclose(np.diag(model.D1), [2.74, 1.44, 2.67], rtol=0.01)
    if true.D2 is not None:
        np.testing.assert_allclose(np.diag(model.D2), [0.36, 0.28, 0.35], rtol=0.01)
    np.testing.assert_allclose(model.d0, [0.3, -0.2, 0.0], atol=0.01)
    assert all(fr.r2 > 0.99 and fr.n == 2000 for fr in fits)
    assert all(0.04 < fr.rms < 0.06 for fr in fits)


def test_full_matrix_fit():
    rng = np.random.default_rng(6)
    vr = rng.normal(0, 3, (3000, 3))
    D1 = np.array([[2.0, 0.3, 0.0], [0.1, 1.5, 0.0], [0.0, -0.2, 2.5]])
    f = DragModel("linear", D1=D1, diagonal=False)(vr)
    model, _ = fit_drag(vr, f, "linear", diagonal=False)
    np.testing.assert_allclose(model.D1, D1, atol=1e-10)


def test_least_squares_statistics_known_answer():
    rng = np.random.default_rng(7)
    n = 5000
    x = rng.uniform(-1, 1, n)
    sigma = 0.1
    y = 2.0 + 3.0 * x + rng.normal(0, sigma, n)
    X = np.column_stack([np.ones(n), x])
    res = least_squares(X, y, ["b", "m"])
    assert res.coef == pytest.approx([2.0, 3.0], abs=5 * sigma / math.sqrt(n) * 2)
    # standard errors: sigma / sqrt(n) for the mean, sigma / sqrt(n var x) for the slope
    assert res.stderr[0] == pytest.approx(sigma / math.sqrt(n), rel=0.1)
    assert res.stderr[1] == pytest.approx(sigma / math.sqrt(n / 3.0), rel=0.1)
    assert res.rms == pytest.approx(sigma, rel=0.05)
    assert res.r2 == pytest.approx(1 - sigma**2 / (3.0**2 / 3 + sigma**2), abs=0.002)
    assert res.n == n and res.cond < 2 and not res.ill_conditioned
    # NaN rows are dropped and not counted
    y2 = y.copy()
    y2[:10] = np.nan
    assert least_squares(X, y2).n == n - 10
    # collinear regressors: flagged
    Xc = np.column_stack([np.ones(n), x, x + 1e-6 * rng.normal(size=n)])
    assert least_squares(Xc, y).ill_conditioned
    with pytest.raises(ValueError):
        least_squares(X[:1], y[:1])


def test_kfold_prefers_the_true_model():
    rng = np.random.default_rng(8)
    x = np.sort(rng.uniform(0, 1, 400))
    y = 1 + 2 * x**2 + rng.normal(0, 0.01, x.size)
    lin = kfold_rmse(np.column_stack([np.ones_like(x), x]), y)
    quad_ = kfold_rmse(np.column_stack([np.ones_like(x), x, x**2]), y)
    assert quad_ < lin
    assert quad_ == pytest.approx(0.01, rel=0.2)


def test_tilt_map_direction_leans_into_the_wind():
    """A hovering vehicle in wind blowing TO the north tilts its thrust (-b3) south."""
    # simulate: drag pushes north, so thrust must have a southward component
    for yaw in (0.0, 1.0, 2.5, -2.0):
        # wind to the east-north-east (azimuth 60 deg): find the attitude the simulator's
        # controller would command: b3 = -thrust direction = (m g e3 - m a) / |.| with
        # a = 0 and the drag along the wind: thrust = m g e3 - drag_ned
        az = math.radians(60.0)
        drag_ned = 10.0 * np.array([math.cos(az), math.sin(az), 0.0])
        td = np.array([0.0, 0.0, quad.MASS * G]) + drag_ned  # f b3 = m g e3 + drag
        z = td / np.linalg.norm(td)
        # body z = z; build R with that z and the yaw (the simulator's construction)
        y_ = np.array(
            [
                -z[2] * math.sin(yaw),
                z[2] * math.cos(yaw),
                z[0] * math.sin(yaw) - z[1] * math.cos(yaw),
            ]
        )
        y_ /= np.linalg.norm(y_)
        x_ = np.cross(y_, z)
        R = np.column_stack([x_, y_, z])
        q = np.array(_rot_to_quat(R))
        from windcli.geometry import quat_to_euler

        roll, pitch, yw = quat_to_euler(q)
        assert tilt_azimuth(roll, pitch, yw) == pytest.approx(az, abs=1e-9)
        assert tilt_angle(roll, pitch) == pytest.approx(math.atan2(10.0, quad.MASS * G), abs=1e-9)


def _rot_to_quat(R):
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    return (
        w,
        (R[2, 1] - R[1, 2]) / (4 * w),
        (R[0, 2] - R[2, 0]) / (4 * w),
        (R[1, 0] - R[0, 1]) / (4 * w),
    )


def test_tilt_map_fit_and_wind():
    rng = np.random.default_rng(9)
    tilt = rng.uniform(0.01, 0.3, 1000)
    speed = 2.0 * np.tan(tilt) + 15.0 * np.sqrt(np.tan(tilt)) + rng.normal(0, 0.05, 1000)
    tm = fit_tilt_map(tilt, speed)
    assert tm.form == "tan_sqrt"
    assert tm.coefficients == pytest.approx([2.0, 15.0], rel=0.05)
    assert set(tm.cv_rmse) == {"tan_sqrt", "poly1", "poly2", "poly3"}
    # positive pitch (nose up) at yaw 0 tips b3 north (R13 = sin(pitch)): wind to the north
    wn, we = tm.wind(0.0, 0.1, 0.0)
    assert wn > 0 and abs(we) < 1e-9
    wn, we = tm.wind(0.1, 0.0, 0.0)  # roll right: b3 tips west (R23 = -sin(roll))
    assert we < 0 and abs(wn) < 1e-9
    assert type(tm).from_dict(tm.to_dict()) == tm
