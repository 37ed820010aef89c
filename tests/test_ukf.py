"""The UKF baselines of paper 000 Section V (``v-ukf``, ``va-ukf``): the unscented core
(sigma points, wrapped angle means, the UKF update equal to the Kalman update on a linear
measurement), the prediction against its numpy reference, the measurement functions against
mekf's and eqs. 9-10, accuracy on the simulated box survey, missing sensors and NaN rows."""

import math

import numpy as np
import pytest

from windcli.filters import fixedwing as fw
from windcli.filters import mekf, runner, v_ukf, va_ukf
from windcli.geometry import euler_to_quat, euler_to_rotmat
from windcli.sim import scenarios

N = v_ukf.N


def _spd(rng, n=N, scale=0.1):
    A = rng.normal(0, scale, (n, n))
    return A @ A.T + np.diag(rng.uniform(0.01, 0.05, n))


def _state(seed):
    """A flying v-UKF state: banked, 15 m/s through a 4 m/s wind."""
    rng = np.random.default_rng(seed)
    e = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3.1, 3.1)])
    R = euler_to_rotmat(*e)[0]
    wind = rng.normal(0, 3, 3)
    va = np.array([15.0, 0.5, 1.0]) + rng.normal(0, 1.0, 3)
    x = np.concatenate([e, R @ va + wind, rng.normal(0, 50, 3), rng.normal(0, 0.01, 3)])
    return np.concatenate([x, rng.normal(0, 0.2, 3), wind]), va


def _params(**kw):
    return v_ukf.params_array(v_ukf.Config(**kw), b_ref=(2.39e-5, 0.4e-6, 3.96e-5))


def _sigma(x, P, cfg=None):
    cfg = cfg or v_ukf.Config()
    Wm, Wc, gamma = fw.ukf_weights(N, cfg.ukf_alpha, cfg.ukf_beta, cfg.ukf_kappa)
    L = np.zeros((N, N))
    assert fw.cholesky_into(L, P, N)
    X = np.zeros((2 * N + 1, N))
    fw.sigma_points_into(X, x, L, gamma, N)
    return X, Wm, Wc


# ----------------------------------------------------------------------------- unscented core
@pytest.mark.parametrize("alpha,beta,kappa", [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0)])
def test_sigma_points_reproduce_mean_and_covariance(alpha, beta, kappa):
    rng = np.random.default_rng(0)
    x, _ = _state(1)
    P = _spd(rng)
    cfg = v_ukf.Config(ukf_alpha=alpha, ukf_beta=beta, ukf_kappa=kappa)
    X, Wm, Wc = _sigma(x, P, cfg)
    xm, Pm = np.zeros(N), np.zeros((N, N))
    fw.ut_mean_into(xm, X, Wm, N, 3)
    # the covariance weights include 1 - a^2 + b on the centre, which is at the mean: no effect
    fw.ut_cov_into(Pm, X, xm, Wc, N, 3, np.zeros_like(X))
    np.testing.assert_allclose(xm, x, atol=1e-12)
    np.testing.assert_allclose(Pm, P, atol=1e-12)


def test_angle_mean_and_covariance_wrap_across_pi():
    """Yaw sigma points straddling +-pi: the mean stays at the seam (a plain average would
    give ~0) and the covariance is the small one."""
    rng = np.random.default_rng(1)
    x, _ = _state(2)
    x[2] = math.pi - 0.01
    P = np.diag(rng.uniform(0.01, 0.05, N) ** 2)
    P[2, 2] = 0.05**2
    X, Wm, Wc = _sigma(x, P)
    X[:, 0:3] = np.vectorize(fw.wrap_angle)(X[:, 0:3])  # as the propagation returns them
    assert X[:, 2].min() < 0 < X[:, 2].max()
    xm, Pm = np.zeros(N), np.zeros((N, N))
    fw.ut_mean_into(xm, X, Wm, N, 3)
    fw.ut_cov_into(Pm, X, xm, Wc, N, 3, np.zeros_like(X))
    assert fw.wrap_angle(xm[2] - x[2]) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(Pm, P, atol=1e-12)
    for a in (-7.0, -math.pi, 0.3, math.pi, 10.0):
        w = fw.wrap_angle(a)
        assert -math.pi <= w < math.pi and math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)


def _kf_numpy(x, P, H, y, Rm):
    S = H @ P @ H.T + Rm
    K = P @ H.T @ np.linalg.inv(S)
    nu = y - H @ x
    return x + K @ nu, P - K @ S @ K.T, float(nu @ np.linalg.solve(S, nu))


@pytest.mark.parametrize("m", [1, 2, 3])
def test_ukf_update_equals_kalman_on_a_linear_measurement(m):
    """y = H x + n: the unscented update (sigma points through H) is the Kalman update to
    rounding, and so is the selection shortcut the kernels take for GPS, baro (and pitot)."""
    rng = np.random.default_rng(m)
    x, _ = _state(3)
    x[0:3] = [0.1, -0.2, 0.4]  # away from the seam: H mixes the angles linearly
    P = _spd(rng)
    H = rng.normal(0, 1, (m, N))
    Rm = np.diag(rng.uniform(0.1, 0.5, m))
    y = H @ x + rng.normal(0, 0.3, m)
    xe, Pe, nis_e = _kf_numpy(x, P, H, y, Rm)
    X, Wm, Wc = _sigma(x, P)
    Z = np.zeros((2 * N + 1, 3))
    Z[:, :m] = X @ H.T
    R3, y3 = np.zeros((3, 3)), np.zeros(3)
    R3[:m, :m], y3[:m] = Rm, y
    xu, Pu, inn = x.copy(), P.copy(), np.zeros(3)
    nis, acc, ok = fw.ukf_update(
        xu, Pu, X, Z, m, y3, np.zeros(3), R3, np.zeros(3, np.bool_), Wm, Wc, 1e9, inn, N, 3,
        fw.ukf_work(N),
    )  # fmt: skip
    assert ok and acc == 1 and nis == pytest.approx(nis_e, rel=1e-9)
    np.testing.assert_allclose(xu, xe, atol=1e-10)
    np.testing.assert_allclose(Pu, Pe, atol=1e-10)
    # the selection form (H = rows of I)
    idx = np.array([6, 7, 8][:m])
    Hs = np.eye(N)[idx]
    ys = Hs @ x + rng.normal(0, 0.3, m)
    y3[:m] = ys
    xe, Pe, nis_e = _kf_numpy(x, P, Hs, ys, Rm)
    idx3 = np.zeros(3, np.int64)
    idx3[:m] = idx
    xk, Pk = x.copy(), P.copy()
    nis, acc, ok = fw.kf_select_update(xk, Pk, idx3, m, y3, R3, 1e9, inn, N, 3, fw.ukf_work(N))
    assert ok and acc == 1 and nis == pytest.approx(nis_e, rel=1e-9)
    np.testing.assert_allclose(xk, xe, atol=1e-10)
    np.testing.assert_allclose(Pk, Pe, atol=1e-10)
    np.testing.assert_allclose(Pk, Pk.T, atol=0)


def test_gate_rejects_and_leaves_state():
    rng = np.random.default_rng(5)
    x, _ = _state(4)
    P = _spd(rng)
    R3, y3 = np.eye(3), np.zeros(3)
    y3[:3] = x[6:9] + 100.0
    xk, Pk = x.copy(), P.copy()
    idx = np.array([6, 7, 8])
    nis, acc, ok = fw.kf_select_update(xk, Pk, idx, 3, y3, R3, 16.0, np.zeros(3), N, 3,
                                       fw.ukf_work(N))  # fmt: skip
    assert ok and acc == 0 and nis > 1e3
    np.testing.assert_array_equal(xk, x)
    np.testing.assert_array_equal(Pk, P)


# ----------------------------------------------------------------------------- models
@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_prediction_matches_numpy_reference(mod):
    rng = np.random.default_rng(7)
    x, va = _state(5)
    if mod is va_ukf:
        x[3:6] = va
    P = _spd(rng, scale=0.02)
    p = _params()
    gyro, accel = rng.normal(0, 0.3, 3), np.array([0.3, 0.2, -9.8])
    xe, Pe = mod.step_numpy(x, P, gyro, accel, p, 0.01)
    xk, Pk = x.copy(), P.copy()
    work = [np.zeros((N, N)), np.zeros((2 * N + 1, N)), np.zeros((2 * N + 1, N)), np.zeros(19)]
    Wm, Wc, gamma = fw.ukf_weights(N, 1.0, 2.0, 0.0)
    extra = (np.zeros((3, 3)),) if mod is va_ukf else ()
    assert mod._predict(xk, Pk, gyro, accel, p, 0.01, True, Wm, Wc, gamma, *work,
                        np.zeros((3, 3)), *extra)  # fmt: skip
    np.testing.assert_allclose(xk, xe, atol=1e-10)
    np.testing.assert_allclose(Pk, Pe, atol=1e-12)
    # and the mean of a near-certain state follows the MEKF's exact step
    P0 = np.eye(N) * 1e-14
    xk = x.copy()
    mod._predict(xk, P0, gyro, accel, p, 0.01, True, Wm, Wc, gamma, *work, np.zeros((3, 3)),
                 *extra)  # fmt: skip
    xs = np.concatenate([euler_to_quat(*x[0:3]), x[3:]])
    if mod is va_ukf:
        xs[4:7] = euler_to_rotmat(*x[0:3])[0] @ va + x[15:18]
    xm, _ = mekf.step_numpy(_mx(xs), np.eye(mekf.NE), gyro, accel, _mp(p), 0.01)
    Rn = mekf.quat_rot(xm[0:4])
    np.testing.assert_allclose(euler_to_rotmat(*xk[0:3])[0], Rn, atol=1e-9)
    v = xm[4:7] if mod is v_ukf else Rn.T @ (xm[4:7] - xm[16:19])
    np.testing.assert_allclose(xk[3:6], v, atol=1e-9)
    np.testing.assert_allclose(xk[6:], xm[7:19], atol=1e-9)


def _mx(xs):
    """A UKF-comparable MEKF state: the paper's 19 entries, then the real-sensor states
    neutral (airspeed factor 1, no vane offsets, no turbulence)."""
    return np.concatenate([xs[:19], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])


def _mp(p):
    """The MEKF parameter array of the shared entries of a UKF one (the paper's model)."""
    return np.concatenate([p[: fw.N_PARAMS], mekf.params_array(mekf.Config())[fw.N_PARAMS :]])


@pytest.mark.parametrize("kind", range(1, 8), ids=mekf.MEASUREMENTS)
def test_v_ukf_measurements_match_mekf(kind):
    """Same measurement functions as MEKF-Wind (transformed angles, eqs. 22-28)."""
    p = _params()
    for seed in range(3):
        x, _ = _state(seed)
        xs = np.concatenate([euler_to_quat(*x[0:3]), x[3:]])
        y = 0.07 if kind == 6 else 0.03
        np.testing.assert_allclose(
            v_ukf.meas_model(kind, x, y, p),
            mekf.meas_model(kind, _mx(xs), y, _mp(p)),
            atol=1e-12,
        )


def test_va_ukf_raw_measurements():
    """Eq. 20 (GPS velocity from the airspeed), eq. 15 (pitot), eqs. 9-10 (vane angles)."""
    p = _params()
    x, va = _state(6)
    x[3:6] = va
    R = euler_to_rotmat(*x[0:3])[0]
    np.testing.assert_allclose(va_ukf.meas_model(1, x, p), R @ va + x[15:18], atol=1e-12)
    assert va_ukf.meas_model(5, x, p)[0] == va[0]
    assert va_ukf.meas_model(6, x, p)[0] == pytest.approx(math.atan2(va[2], va[0]), abs=1e-14)
    assert va_ukf.meas_model(7, x, p)[0] == pytest.approx(
        math.asin(va[1] / math.hypot(va[0], va[1])), abs=1e-14
    )
    b = p[fw.P_B : fw.P_B + 3]
    np.testing.assert_allclose(va_ukf.meas_model(3, x, p), R.T @ b, atol=1e-18)


def test_va_initial_prior_is_the_mekf_prior_mapped():
    """va-UKF P0 = T P_mekf T^T: check T against central differences of v_a(eps, v, w)."""
    r = scenarios.run("fixedwing-survey", seed=3, duration=20)
    f = r.to_flight()
    pm = mekf.prepare(f, None, mekf.Config())
    pa = va_ukf.prepare(f, None, va_ukf.Config())
    xs = pm.x0
    R = mekf.quat_rot(xs[0:4])
    np.testing.assert_allclose(pa.x0[3:6], R.T @ (xs[4:7] - xs[16:19]), atol=1e-12)

    def va_of(d):
        x2 = mekf.retract(xs, d)
        return mekf.quat_rot(x2[0:4]).T @ (x2[4:7] - x2[16:19])

    J = np.zeros((3, mekf.NE))
    for j in range(mekf.NE):
        e = np.zeros(mekf.NE)
        e[j] = 1e-6
        J[:, j] = (va_of(e) - va_of(-e)) / 2e-6
    np.testing.assert_allclose(pa.P0[3:6, 3:6], J @ pm.P0 @ J.T, rtol=1e-5, atol=1e-9)


# ----------------------------------------------------------------------------- simulation
def _scores(mod, seed, f=None, tr=None):
    r = scenarios.run("fixedwing-survey", seed=seed, duration=150) if f is None else None
    f = r.to_flight() if f is None else f
    tr = r.truth_stream() if tr is None else tr
    est = runner.run(mod.NAME, f, None)
    t = est["t"]
    m = t > 30
    ew = np.stack([est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"]) for c in "ned"])
    ee = np.stack(
        [
            np.angle(np.exp(1j * (est[c][m] - np.interp(t[m], tr.t, np.unwrap(tr[c])))))
            for c in ("roll", "pitch", "yaw")
        ]
    )
    sw = np.stack([est[f"wind_{c}_std"][m] for c in "ned"])
    return est, float(np.sqrt(np.mean(ew**2))), float(np.degrees(np.sqrt(np.mean(ee**2)))), sw


@pytest.fixture(scope="module")
def survey():
    r = scenarios.run("fixedwing-survey", seed=11, duration=150)
    return r.to_flight(), r.truth_stream()


@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_survey_accuracy_and_consistency(mod, survey):
    """Seed 11, t > 30 s. Measured: v-UKF wind 0.04 m/s, Euler 0.5 deg; va-UKF alike (paper
    Table 3: 0.22 / 0.27 m/s and 5.5 / 6.0 deg with its own simulator, see the campaign)."""
    est, w, eul, sw = _scores(mod, 11, *survey)
    assert w < 0.1, w
    assert eul < 1.0, eul
    assert 0.3 < w / np.sqrt(np.mean(sw**2)) < 3.0  # the std speaks of the error
    for k, c in est.attrs["measurements"].items():
        assert c["used"] > 0 and c["rejected"] <= 0.02 * c["used"], (k, c)
        assert 0.6 * c["dim"] < c["mean_nis"] < 1.6 * c["dim"], (k, c)


@pytest.mark.parametrize("name", ["v-ukf", "va-ukf"])
def test_missing_sensors(name):
    """No vanes, no magnetometer, no attitude stream: runs with GPS, baro and pitot; a flight
    without GPS is refused naming it."""
    r = scenarios.run("fixedwing-survey", seed=12, duration=60)
    f = r.to_flight()
    for s in ("air_angles", "mag", "attitude"):
        del f.streams[s]
    est = runner.run(name, f, None)
    c = est.attrs["measurements"]
    assert c["alpha"]["used"] == 0 and c["mag"]["used"] == 0 and c["pitot"]["used"] > 2000
    assert all(np.all(np.isfinite(est[s])) for s in est.columns if not s.startswith("nis"))
    del f.streams["gps"]
    with pytest.raises(runner.FilterError, match="gps"):
        runner.run(name, f, None)


@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_nan_rows_dropped_and_counted(mod):
    f = scenarios.run("fixedwing-survey", seed=8, duration=40).to_flight()
    rng = np.random.default_rng(0)
    bad = {}
    for stream, col, kind in (
        ("gps", "vel_e", "gps_vel"),
        ("air_angles", "beta", "beta"),
        ("airspeed", "airspeed", "pitot"),
        ("imu", "accel_x", "input"),
    ):
        v = np.array(f[stream][col], dtype=float)
        i = rng.choice(len(v), size=len(v) // 10, replace=False)
        v[i] = np.nan
        f.streams[stream].columns[col] = v
        bad[kind] = len(i)
    prep = mod.prepare(f, None, mod.Config())
    for kind, n in bad.items():
        assert prep.info["dropped"][kind] == n, kind
    est = runner.run(mod.NAME, f, None)
    for c in mod.STATES:
        assert np.all(np.isfinite(est[c])), c
    assert est.attrs["measurements"]["beta"]["dropped_nonfinite"] == bad["beta"]
