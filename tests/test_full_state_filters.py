"""The full-state filters of paper 001, ``iekf`` (invariant errors, Section III) and ``ekf``
(multiplicative attitude error): Jacobians vs finite differences of the nonlinear model under
each filter's own error definition (one parametrised test per law, manif style), and accuracy
and consistency on simulated hovers."""

import numpy as np
import pytest
from scipy.stats import chi2

from windcli.calibrate import read_toml
from windcli.filters import ekf, iekf, runner, tekf
from windcli.filters.iekf import rotmat_to_rotvec, rotvec_to_rotmat
from windcli.geometry import euler_to_quat
from windcli.models.drag import DragModel

CAL = "calibration/sk8_paper.toml"
FORMS = ("quadratic", "linear", "both-full")


MODS = {"iekf": iekf, "ekf": ekf}


def _params(form, mod=iekf):
    cal = read_toml(CAL)
    full = np.random.default_rng(5).uniform(0.1, 0.5, (3, 3))
    cal.drag = {
        "quadratic": cal.drag,
        "linear": DragModel("linear", D1=[2.74, 1.44, 2.67]),
        "both-full": DragModel("both", D1=full * 5, D2=full, d0=[0.1, -0.2, 0.3], diagonal=False),
    }[form]
    cfg = mod.Config(A=tuple((-0.05 * np.eye(3) + 0.01).ravel()))
    return mod.params_array(cal, cfg, b_ref=(0.183, 0.005, 0.445))


def _random_state(seed):
    rng = np.random.default_rng(seed)
    q = np.asarray(euler_to_quat(*rng.uniform(-0.4, 0.4, 2), rng.uniform(0, 6.28)), float)
    xs = np.concatenate(
        [rng.normal(0, 5, 3), rng.normal(0, 4, 3), q, rng.normal(0, 6, 3)]
        + [rng.normal(0, 0.05, 3), rng.normal(0, 0.3, 3), rng.uniform(0.8, 1.2, 2)]
    )
    return xs, rng.normal(0, 0.5, 3), float(rng.uniform(60, 90))


def _R(xs):
    return iekf.quat_rot(xs[6:10])


def _error_iekf(xs, xh):
    """The invariant error (eq. 25, rotation vector for the attitude) of xs about xh."""
    Rh = _R(xh)
    return np.concatenate(
        [
            xs[0:3] - xh[0:3],
            Rh @ (xs[3:6] - xh[3:6]),
            rotmat_to_rotvec(_R(xs) @ Rh.T),
            xs[10:13] - xh[10:13],
            Rh @ (xs[13:16] - xh[13:16]),
            Rh @ (xs[16:19] - xh[16:19]),
            xs[19:21] - xh[19:21],
        ]
    )


def _error_ekf(xs, xh):
    """The conventional error: additive, body-frame rotation vector R = R_hat exp(S(th))."""
    d = xs - xh
    return np.concatenate([d[0:6], rotmat_to_rotvec(_R(xh).T @ _R(xs)), d[10:21]])


ERRORS = {"iekf": _error_iekf, "ekf": _error_ekf}


def _flow(xs, gyro, fc, p, h):
    """Nonlinear model step of +-h (first order in h, exact rotation): x + h f(x)."""
    xd, vd, w, Ad = iekf.derivatives(xs, gyro, fc, p)
    out = xs.copy()
    out[0:3] += h * xd
    out[3:6] += h * vd
    out[10:13] += h * Ad
    R = _R(xs) @ rotvec_to_rotmat(h * w)
    from scipy.spatial.transform import Rotation

    x, y, z, w_ = Rotation.from_matrix(R).as_quat()
    out[6:10] = [w_, x, y, z]
    return out


def _error_rate(name, xi, xh, gyro, fc, p, h=1e-5):
    """d/dt of the error of X = retract(xh, xi) about xh, both on the true model."""
    err = ERRORS[name]
    xs = MODS[name].retract(xh, xi)
    ep = err(_flow(xs, gyro, fc, p, h), _flow(xh, gyro, fc, p, h))
    em = err(_flow(xs, gyro, fc, p, -h), _flow(xh, gyro, fc, p, -h))
    return (ep - em) / (2 * h)


def _fd(f, n, eps):
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        cols.append((f(e) - f(-e)) / (2 * eps))
    return np.stack(cols, -1)


@pytest.mark.parametrize("name", MODS)
def test_retract_inverts_error(name):
    xh, _, _ = _random_state(3)
    xi = np.random.default_rng(1).normal(0, 0.1, iekf.NE)
    np.testing.assert_allclose(ERRORS[name](MODS[name].retract(xh, xi), xh), xi, atol=1e-12)


@pytest.mark.parametrize("name", MODS)
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("seed", range(3))
def test_error_dynamics_jacobian_vs_central_differences(name, form, seed):
    mod = MODS[name]
    p = _params(form, mod)
    xh, gyro, fc = _random_state(seed)
    A = mod.error_jacobian(xh, gyro, fc, p)
    An = _fd(lambda xi: _error_rate(name, xi, xh, gyro, fc, p), iekf.NE, 1e-4)
    np.testing.assert_allclose(A, An, rtol=1e-4, atol=2e-5)
    # and the error dynamics vanish at xi = 0 (the estimate follows the model)
    np.testing.assert_allclose(_error_rate(name, np.zeros(iekf.NE), xh, gyro, fc, p), 0, atol=1e-8)


def test_the_two_error_dynamics_differ():
    """The Jacobian tests compare each filter with its own error: make sure they are not
    trivially the same matrix (the ekf's depends on the attitude, the iekf's does not)."""
    xh, gyro, fc = _random_state(0)
    Ai = iekf.error_jacobian(xh, gyro, fc, _params("quadratic", iekf))
    Ae = ekf.error_jacobian(xh, gyro, fc, _params("quadratic", ekf))
    assert np.abs(Ai - Ae).max() > 0.5


@pytest.mark.parametrize("name", MODS)
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("kind", [1, 2, 3], ids=iekf.MEASUREMENTS)
def test_measurement_jacobian_vs_central_differences(name, kind, form):
    mod = MODS[name]
    p = _params(form, mod)
    xh, _, fc = _random_state(11 + kind)
    # the innovation frame: eq. 21 for the iekf (T = R_hat on body-frame measurements)
    T = _R(xh) if (kind != 1 and name == "iekf") else np.eye(3)
    yh = mod.meas_model(kind, xh, fc, p)

    def z(xi):
        return T @ (mod.meas_model(kind, mod.retract(xh, xi), fc, p) - yh)

    H = mod.meas_jacobian(kind, xh, fc, p)
    np.testing.assert_allclose(H, _fd(z, iekf.NE, 1e-6), rtol=1e-6, atol=1e-7)


def _dense_update(name, xh, P, kind, y, fc, p, r_std, consider=()):
    """The textbook Kalman update (dense H from :func:`meas_jacobian`, innovation frame
    T, Joseph form) and the retraction, in numpy; rows ``consider`` of the gain zeroed
    (Schmidt-Kalman)."""
    mod = MODS[name]
    T = _R(xh) if (kind != 1 and name == "iekf") else np.eye(3)
    H = mod.meas_jacobian(kind, xh, fc, p)
    z = T @ (y - mod.meas_model(kind, xh, fc, p))
    Rm = T @ np.diag(np.asarray(r_std) ** 2) @ T.T
    S = H @ P @ H.T + Rm
    K = P @ H.T @ np.linalg.inv(S)
    K[list(consider)] = 0.0
    IKH = np.eye(len(P)) - K @ H
    return mod.retract(xh, K @ z), IKH @ P @ IKH.T + K @ Rm @ K.T, z @ np.linalg.solve(S, z)


@pytest.mark.parametrize("name", MODS)
@pytest.mark.parametrize("kind", [1, 2, 3], ids=iekf.MEASUREMENTS)
@pytest.mark.parametrize("consider", [(), ("accel_bias", "thrust_scale")], ids=["", "consider"])
def test_kernel_update_equals_dense_update_with_every_state_active(name, kind, consider):
    """The kernel's sparse update (bias and scale columns added to P H^T by hand) against
    the dense one, with all NE error states carrying covariance; with consider states, the
    gain's rows for them zeroed and P still the Joseph form of that gain."""
    from windcli.filters import quadrotor as q

    cal = read_toml(CAL)
    p = MODS[name].params_array(cal, MODS[name].Config(consider=consider), (0.183, 0.005, 0.445))
    cols = [c for g in consider for c in q.CONSIDER_GROUPS[g]]
    xh, _, fc = _random_state(7)
    rng = np.random.default_rng(kind)
    L = rng.normal(0, 0.1, (q.NE, q.NE))
    P = L @ L.T + 0.01 * np.eye(q.NE)
    y = MODS[name].meas_model(kind, xh, fc, p) + rng.normal(0, 0.05, 3)
    r_std = p[[q.P_RPOS, q.P_RACC, q.P_RMAG][kind - 1] :][:3]
    x_ref, P_ref, nis_ref = _dense_update(name, xh, P, kind, y, fc, p, r_std, cols)
    xs, Pk = xh.copy(), P.copy()
    W3, U, wk, innov = np.empty((5, 3, 3)), np.empty((q.NE, 12)), np.empty(64), np.empty(3)
    nis, accepted, ok = q._update(xs, Pk, kind, y, fc, p, np.inf, innov, int(p[q.P_MODE]),
                                  q.NE, W3, U, wk)  # fmt: skip
    assert ok and accepted == 1
    assert nis == pytest.approx(nis_ref, rel=1e-9)
    np.testing.assert_allclose(xs, x_ref, atol=1e-12)
    np.testing.assert_allclose(Pk, P_ref, atol=1e-12)
    if cols:  # not updated, but their covariance with the rest is
        assert np.all(xs[[c + 1 for c in cols]] == xh[[c + 1 for c in cols]])
        assert not np.allclose(Pk[cols], P[cols])


def test_hover_at_rest_balance():
    cal = read_toml(CAL)
    p = iekf.params_array(cal, iekf.Config())
    xs = np.zeros(iekf.NX)
    xs[6] = xs[19] = xs[20] = 1.0
    xd, vd, w, Ad = iekf.derivatives(xs, np.zeros(3), cal.mass * iekf.G, p)
    np.testing.assert_allclose(np.concatenate([xd, vd, w, Ad]), 0, atol=1e-12)


@pytest.fixture(scope="module")
def hover():
    from windcli.sim.scenarios import run

    r = run("quad-hover", seed=0, duration=60)
    cal = read_toml(CAL)  # its eq. 34 normalisation = the simulator's (tests/test_tekf.py)
    f = r.to_flight()
    est = runner.run("iekf", f, cal, iekf.Config(), start=12.0, end=48.0)
    ref = runner.run("tekf", f, cal, tekf.Config(gps_pos_std=(0.15, 0.15, 0.3)), 12.0, 48.0)
    return r, est, ref


def _rmse(r, est, c):
    tr = r.truth_stream()
    t = est["t"]
    m = t > 22.0
    err = est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"])
    return float(np.sqrt(np.mean(err**2)))


def test_hover_wind_rmse(hover):
    r, est, ref = hover
    for c in "ne":
        rm, rt = _rmse(r, est, c), _rmse(r, ref, c)
        # measured IEKF 0.47 (N), 0.36 (E); TEKF 0.53, 0.52 m/s (seed 0)
        assert rm < 0.6, (c, rm)
        assert rm < rt * 1.05, (c, rm, rt)
    assert np.hypot(est["wind_n"][0], est["wind_e"][0]) < 0.5  # started from wind0 = 0
    m = est["t"] > 22.0
    assert np.hypot(est["wind_n"][m].mean(), est["wind_e"][m].mean()) > 5.5


def test_hover_attitude_error_small(hover):
    r, est, _ = hover
    tr = r.truth_stream()
    t = est["t"]
    m = t > 22.0
    for c, bound in (("roll", 1.0), ("pitch", 1.0), ("yaw", 3.0)):  # deg
        e = np.angle(np.exp(1j * (est[c][m] - np.interp(t[m], tr.t, np.unwrap(tr[c])))))
        assert np.degrees(np.sqrt(np.mean(e**2))) < bound, c


def test_hover_gps_nis_inside_chi_square_band(hover):
    _, est, _ = hover
    g = est.attrs["measurements"]["gps_pos"]
    n = g["used"]
    assert n == 181 and g["rejected"] == 0
    lo, hi = chi2.ppf([0.005, 0.995], 3 * n) / n
    assert lo < g["mean_nis"] < hi, (g["mean_nis"], lo, hi)
    for k in ("accel", "mag"):  # conservative by design (model error lumped in the noise)
        m = est.attrs["measurements"][k]
        assert m["used"] > 0 and 0.1 < m["mean_nis"] < 4.0, (k, m)


def test_paper_model_freezes_the_biases_and_scales():
    from windcli.sim.scenarios import run

    f = run("quad-hover", seed=0, duration=30).to_flight()
    est = runner.run("iekf", f, read_toml(CAL), iekf.Config(model="paper"), start=5.0, end=28.0)
    for c in ("gyro_bias_x", "accel_bias_z", "drag_scale", "thrust_scale"):
        v = 1.0 if "scale" in c else 0.0
        assert np.all(est[c] == v) and np.all(est[c + "_std"] == 0.0), c


def test_realistic_model_estimates_the_gyro_bias_and_considers_the_rest(hover):
    """Default (realistic) preset: the gyro bias is estimated (moves, std below its P0 of
    0.003 rad/s); the accelerometer bias and the scales are consider states: held at their
    values, with their P0 std (+ random walk) carried from extra_states_start on."""
    _, est, _ = hover
    cfg = iekf.Config()
    assert cfg.consider == ("accel_bias", "drag_scale", "thrust_scale") and not cfg.freeze_biases
    late = est["t"] > est["t"][0] + cfg.extra_states_start + 1.0
    assert np.ptp(est["gyro_bias_x"][late]) > 0.0
    assert 0.0 < est["gyro_bias_z_std"][late][-1] < 0.003
    held = (("accel_bias_x", 0.0, 0.09), ("drag_scale", 1.0, 0.05), ("thrust_scale", 1.0, 0.03))
    for c, v, s0 in held:
        assert np.all(est[c] == v), c
        assert np.all(est[c + "_std"][late] >= s0 * 0.999), c
    with pytest.raises(ValueError, match="consider"):
        iekf.params_array(read_toml(CAL), iekf.Config(consider=("wind",)))
    with pytest.raises(runner.FilterError, match="model"):
        iekf.Config(model="ideal")


def test_missing_stream_raises():
    from windcli.sim.scenarios import run

    f = run("quad-hover", seed=0, duration=20).to_flight()
    del f.streams["mag"]
    with pytest.raises(runner.FilterError, match="mag"):
        runner.run("iekf", f, read_toml(CAL))
