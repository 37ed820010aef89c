"""TEKF (paper 001 eq. 37): analytic Jacobians, accuracy and consistency on a simulated hover."""

import numpy as np
import pytest
from scipy.stats import chi2

from windcli.calibrate import read_toml
from windcli.filters import runner, tekf
from windcli.models.drag import DragModel, euler_to_rotmat

CAL = "calibration/sk8_paper.toml"


def _params(form):
    cal = read_toml(CAL)
    rng = np.random.default_rng(5)
    full = rng.uniform(0.1, 0.5, (3, 3))
    cal.drag = {
        "quadratic": cal.drag,
        "linear": DragModel("linear", D1=[2.74, 1.44, 2.67]),
        "both-full": DragModel("both", D1=full * 5, D2=full, d0=[0.1, -0.2, 0.3], diagonal=False),
    }[form]
    cfg = tekf.Config(A=tuple((-0.05 * np.eye(3) + 0.01).ravel()))
    return tekf.params_array(cal, cfg)


def _random_case(seed):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, 6, 3)])
    R = euler_to_rotmat(*rng.uniform(-0.4, 0.4, 2), rng.uniform(0, 6.28))[0].ravel()
    return x, R, float(rng.uniform(60, 90))


def _fd(f, x, h=1e-6):
    cols = []
    for j in range(len(x)):
        e = np.zeros(len(x))
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, -1)


FORMS = ("quadratic", "linear", "both-full")


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("seed", range(3))
def test_dynamics_jacobian_vs_central_differences(form, seed):
    p = _params(form)
    x, R, fc = _random_case(seed)
    J = tekf.jacobian(x, R, fc, p)
    Jn = _fd(lambda y: tekf.dynamics(y, R, fc, p), x)
    np.testing.assert_allclose(J, Jn, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("seed", range(3))
def test_drag_jacobian_vs_central_differences(form, seed):
    p = _params(form)
    vr = np.random.default_rng(seed).normal(0, 5, 3)
    J = tekf.drag_jacobian(vr, p)
    Jn = _fd(lambda v: tekf.drag_force(v, p), vr)
    np.testing.assert_allclose(J, Jn, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("kind", tekf.MEASUREMENTS)
def test_measurement_jacobian_vs_central_differences(kind):
    x, _, _ = _random_case(9)
    H = tekf.measurement_jacobian(kind, x)
    Hn = _fd(lambda y: tekf.measurement(kind, y), x)
    np.testing.assert_allclose(H, Hn, atol=1e-8)


def test_drag_force_matches_models_drag():
    cal = read_toml(CAL)
    p = tekf.params_array(cal, tekf.Config())
    vr = np.array([3.0, -2.0, 0.5])
    np.testing.assert_allclose(tekf.drag_force(vr, p), cal.drag.force(vr), rtol=1e-12)


def test_hover_at_rest_dynamics_balance():
    """Level, no wind, thrust = m g: no acceleration."""
    cal = read_toml(CAL)
    p = tekf.params_array(cal, tekf.Config())
    f = tekf.dynamics(np.zeros(9), np.eye(3).ravel(), cal.mass * tekf.G, p)
    np.testing.assert_allclose(f, 0.0, atol=1e-12)


@pytest.fixture(scope="module")
def hover():
    from windcli.sim.scenarios import run

    r = run("quad-hover", seed=0, duration=60)
    # the simulator's eq. 34 normalisation is the one sk8_paper.toml holds: check, not assume
    cal = read_toml(CAL)
    tm = r.meta["thrust_model"]
    assert tuple(tm["coefficients"]) == cal.thrust.coefficients
    n = cal.thrust.norm
    assert (tm["pwm_mean"], tm["pwm_std"], tm["volt_mean"], tm["volt_std"]) == (
        n.pwm_mean,
        n.pwm_std,
        n.volt_mean,
        n.volt_std,
    )
    # the simulator's GPS noise (quad.py): 0.15, 0.15, 0.3 m
    cfg = tekf.Config(gps_pos_std=(0.15, 0.15, 0.3))
    est = runner.run("tekf", r.to_flight(), cal, cfg, start=12.0, end=48.0)  # hover segment
    return r, est


def test_hover_wind_rmse(hover):
    r, est = hover
    tr = r.truth_stream()
    t = est["t"]
    m = t > 22.0  # after 10 s of convergence from wind0 = 0
    for c in "ne":
        err = est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"])
        rmse = float(np.sqrt(np.mean(err**2)))
        # measured 0.53 (N) and 0.52 (E) m/s on seed 0 (0.44-0.88 over seeds 0-4)
        assert rmse < 0.9, (c, rmse)
    # and the filter is not trivially right: from 0 it had 7 m/s to find
    assert np.hypot(est["wind_n"][0], est["wind_e"][0]) < 0.5
    assert np.hypot(est["wind_n"][m].mean(), est["wind_e"][m].mean()) > 5.5


def test_hover_nis_inside_chi_square_band(hover):
    _, est = hover
    g = est.attrs["measurements"]["gps_pos"]
    n = g["used"]
    assert n == 181 and g["rejected"] == 0  # 12.0 .. 48.0 s at 5 Hz
    lo, hi = chi2.ppf([0.005, 0.995], 3 * n) / n  # 99% band of the mean of n chi2(3)
    assert lo < g["mean_nis"] < hi, (g["mean_nis"], lo, hi)  # measured 2.77 in [2.55, 3.49]
    nis = est["nis_gps_pos"]
    assert np.nanmean(nis) == pytest.approx(g["mean_nis"])


def test_hover_std_covers_error(hover):
    r, est = hover
    tr = r.truth_stream()
    t = est["t"]
    m = t > 22.0
    for c in "ne":
        err = est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"])
        z = err / est[f"wind_{c}_std"][m]
        assert 0.3 < np.sqrt(np.mean(z**2)) < 2.0


def test_gps_velocity_option(hover):
    r, _ = hover
    cal = read_toml(CAL)
    cfg = tekf.Config(gps_pos_std=(0.15, 0.15, 0.3), use_gps_vel=True)
    est = runner.run("tekf", r.to_flight(), cal, cfg, start=12.0, end=48.0)
    assert est.attrs["measurements"]["gps_vel"]["used"] == 181
    assert np.isfinite(est["nis_gps_vel"]).sum() == 181


def test_projection_thrust_runs_without_motors(hover):
    from windcli.models.thrust import ProjectionThrust

    r, _ = hover
    cal = read_toml(CAL)
    cal.thrust = ProjectionThrust(cal.mass)
    f = r.to_flight()
    del f.streams["motors"], f.streams["battery"]
    est = runner.run("tekf", f, cal, start=12.0, end=48.0)
    assert np.all(np.isfinite(est["wind_n"]))
