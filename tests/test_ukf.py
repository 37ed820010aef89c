"""The UKF baselines of paper 000 Section V (``v-ukf``, ``va-ukf``): the unscented core
(sigma points, wrapped angle means, the UKF update equal to the Kalman update on a linear
measurement), the prediction against its numpy reference, the measurement functions against
mekf's and eqs. 9-10, accuracy on the simulated box survey, missing sensors and NaN rows.

The two discretisations (``Config.ukf_scheme``): ``"sample"`` reproduces the earlier
implementation bit for bit (a stored short log, tests/data/ukf_sample_reference.npz);
``"interval"``'s split transform equals the full 37-point transform with the same square
root to rounding (prediction held over several samples, every nonlinear update), and its
accuracy matches (the survey and the campaign)."""

import hashlib
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from windcli.filters import fixedwing as fw
from windcli.filters import mekf, runner, v_ukf, va_ukf
from windcli.filters import unscented as us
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
    Wm, Wc, gamma = us.ukf_weights(N, cfg.ukf_alpha, cfg.ukf_beta, cfg.ukf_kappa)
    L = np.zeros((N, N))
    assert us.cholesky_into(L, P, N)
    X = np.zeros((2 * N + 1, N))
    us.sigma_points_into(X, x, L, gamma, N)
    return X, Wm, Wc


def _sigma_along(x, P, perm, gamma):
    """The 37 points along the Cholesky factor of P in the order ``perm`` (numpy)."""
    L = np.empty((N, N))
    L[perm] = np.linalg.cholesky(P[np.ix_(perm, perm)])
    return np.concatenate([x[None], x + gamma * L.T, x - gamma * L.T])


# ----------------------------------------------------------------------------- unscented core
@pytest.mark.parametrize("alpha,beta,kappa", [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0)])
def test_sigma_points_reproduce_mean_and_covariance(alpha, beta, kappa):
    rng = np.random.default_rng(0)
    x, _ = _state(1)
    P = _spd(rng)
    cfg = v_ukf.Config(ukf_alpha=alpha, ukf_beta=beta, ukf_kappa=kappa)
    X, Wm, Wc = _sigma(x, P, cfg)
    xm, Pm = np.zeros(N), np.zeros((N, N))
    us.ut_mean_into(xm, X, Wm, N, 3)
    # the covariance weights include 1 - a^2 + b on the centre, which is at the mean: no effect
    us.ut_cov_into(Pm, X, xm, Wc, N, 3, np.zeros_like(X))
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
    us.ut_mean_into(xm, X, Wm, N, 3)
    us.ut_cov_into(Pm, X, xm, Wc, N, 3, np.zeros_like(X))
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
    nis, acc, ok = us.ukf_update(
        xu, Pu, X, Z, m, y3, np.zeros(3), R3, np.zeros(3, np.bool_), Wm, Wc, 1e9, inn, N, 3,
        us.ukf_work(N),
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
    nis, acc, ok = us.kf_select_update(xk, Pk, idx3, m, y3, R3, 1e9, inn, N, 3, us.ukf_work(N))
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
    nis, acc, ok = us.kf_select_update(xk, Pk, idx, 3, y3, R3, 16.0, np.zeros(3), N, 3,
                                       us.ukf_work(N))  # fmt: skip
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
    p = _params(ukf_scheme="sample")  # _predict: the per-sample step (state-ordered factor)
    gyro, accel = rng.normal(0, 0.3, 3), np.array([0.3, 0.2, -9.8])
    xe, Pe = mod.step_numpy(x, P, gyro, accel, p, 0.01)
    xk, Pk = x.copy(), P.copy()
    work = [np.zeros((N, N)), np.zeros((2 * N + 1, N)), np.zeros((2 * N + 1, N)), np.zeros(19)]
    Wm, Wc, gamma = us.ukf_weights(N, 1.0, 2.0, 0.0)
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
    return np.concatenate(
        [p[: fw.N_PARAMS], mekf.params_array(mekf.Config(model="paper"))[fw.N_PARAMS :]]
    )


def _held(mod, x, P, gyros, accels, dts, p, wind_on=True):
    """The "interval" prediction of the kernel's pieces: one draw held over the samples."""
    va = mod is va_ukf
    Wm, Wc, gamma = us.ukf_weights(N, p[v_ukf.P_UKF_ALPHA], p[v_ukf.P_UKF_BETA],
                                   p[v_ukf.P_UKF_KAPPA])  # fmt: skip
    H = v_ukf.hold_work()
    xk = x.copy()
    assert v_ukf.hold_draw(xk, P, H, gamma, va)
    R, Wi = np.zeros((3, 3)), np.zeros((3, 3))
    var, Pk = np.zeros(N), np.zeros((N, N))
    for g, a, dt in zip(gyros, accels, dts, strict=True):
        v_ukf.hold_step(xk, H, g, a, p, dt, Wm, va)
        if va:
            mod.add_process_noise(H[v_ukf.HQ], xk, p, dt, wind_on, R, Wi)
        else:
            mod.add_process_noise(H[v_ukf.HQ], xk, p, dt, wind_on, R)
    v_ukf.hold_moments(xk, H, Wc, va, False, Pk, var)
    v_ukf.hold_moments(xk, H, Wc, va, True, Pk, var)
    np.testing.assert_allclose(var, np.diag(Pk), rtol=1e-13, atol=0)
    return xk, Pk


@pytest.mark.parametrize("case", ["1 sample", "4 samples", "fast turn", "wide yaw"])
@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_held_prediction_equals_the_full_transform(mod, case):
    """ "interval": 13 points integrated and 12 deviations carried linearly (the split) equal
    the 37-point transform along the same factor (PERM_PRED order), every point integrated
    through every sample (step_numpy), to rounding; also past the series' ranges (a turn
    of th >= 0.1 per step, a yaw spread beyond the atan series)."""
    rng = np.random.default_rng(11)
    x, va = _state(7)
    if mod is va_ukf:
        x[3:6] = va
    P = _spd(rng, scale=0.02)
    k, dt = (1, 0.01) if case == "1 sample" else (4, 0.005)
    gyros = rng.normal(0, 0.3, (k, 3))
    if case == "fast turn":
        gyros[:, 2] = 30.0  # th = 0.15 rad per step
    if case == "wide yaw":
        P[2, :] *= 30.0
        P[:, 2] *= 30.0  # yaw std ~0.6 rad: sigma deviations past the series (|t| > 0.1)
    accels = np.array([[0.3, 0.2, -9.8]] * k) + rng.normal(0, 0.5, (k, 3))
    dts = np.full(k, dt)
    p = _params()
    xe, Pe = mod.step_numpy(x, P, gyros, accels, p, dts)
    xk, Pk = _held(mod, x, P, gyros, accels, dts, p)
    np.testing.assert_allclose(xk, xe, rtol=0, atol=1e-12 * max(1.0, np.abs(xe).max()))
    np.testing.assert_allclose(Pk, Pe, rtol=0, atol=1e-13 * np.abs(Pe).max())
    np.testing.assert_array_equal(Pk, Pk.T)


def _update_case(mod, k, seed):
    """A state, covariance and measurement of the nonlinear kind k."""
    rng = np.random.default_rng(seed)
    x, va = _state(seed)
    if mod is va_ukf:
        x[3:6] = va
    P = _spd(rng, scale=0.02)
    p = _params()
    y = np.zeros(3)
    if mod is v_ukf:
        y[0] = 0.07 if k == 6 else 0.03
        if k in (3, 5):
            y[:] = v_ukf.meas_model(k, x, 0.0, p) + rng.normal(0, 3e-6 if k == 3 else 0.3, 3)
    else:
        m = 3 if k <= 3 else 1
        y[:m] = va_ukf.meas_model(k, x, p)[:m] + rng.normal(0, 3e-6 if k == 3 else 0.05, m)
    return x, P, p, y


@pytest.mark.parametrize(
    "mod,k", [(v_ukf, 3), (v_ukf, 5), (v_ukf, 6), (v_ukf, 7), (va_ukf, 1), (va_ukf, 3),
              (va_ukf, 6), (va_ukf, 7)],
    ids=lambda v: getattr(v, "NAME", str(v)),
)  # fmt: skip
def test_split_update_equals_the_full_transform(mod, k):
    """ "interval": the update from the 2 na + 1 points that differ (the states the kind's h
    depends on first) equals the 37-point UKF update (unscented.ukf_update) along the same
    factor (UPD_PERM order), to rounding; every nonlinear kind of both filters."""
    for seed in range(3):
        x, P, p, y = _update_case(mod, k, seed)
        Wm, Wc, gamma = us.ukf_weights(N, 1.0, 2.0, 0.0)
        m = 3 if k in (1, 3) else 1
        # the kernel's split update
        x1, P1, inn = x.copy(), P.copy(), np.zeros((1, 3))
        work = (np.zeros((2 * N + 1, N)), np.zeros(N), np.zeros((2 * N + 1, 3)),
                np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(6))  # fmt: skip
        zoff, Rm, mang = np.zeros(3), np.zeros((3, 3)), np.zeros(3, np.bool_)
        extra = (np.zeros(12),) if mod is v_ukf else ()
        nis1, acc1, ok1 = mod.update_split(k, x1, P1, y.copy(), zoff, Rm, mang, p, Wm, Wc,
                                           gamma, 1e9, inn, 0, *work, *extra,
                                           us.split_work(N))  # fmt: skip
        # the 37 points along the same factor, the full update
        X = _sigma_along(x, P, mod.UPD_PERM[k], gamma)
        y2, zoff2, Rm2, mang2 = y.copy(), np.zeros(3), np.zeros((3, 3)), np.zeros(3, np.bool_)
        if mod is v_ukf:
            Z = np.array([v_ukf.meas_model(k, s, y[0], p) for s in X])
            v_ukf.meas_noise(k, x, y[0], p, np.zeros((3, 3)), np.zeros(12), y2, zoff2, Rm2)
        else:
            Z = np.array([va_ukf.meas_model(k, s, p) for s in X])
            va_ukf.meas_noise(k, p, Rm2, mang2)
        x2, P2 = x.copy(), P.copy()
        nis2, acc2, ok2 = us.ukf_update(x2, P2, X, Z, m, y2, zoff2, Rm2, mang2, Wm, Wc, 1e9,
                                        np.zeros(3), N, 3, us.ukf_work(N))  # fmt: skip
        assert ok1 and ok2 and acc1 == acc2 == 1
        assert nis1 == pytest.approx(nis2, rel=1e-9)
        np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-12 * max(1.0, np.abs(x2).max()))
        np.testing.assert_allclose(P1, P2, rtol=0, atol=1e-12 * np.abs(P).max())
        np.testing.assert_array_equal(P1, P1.T)


def _air_case(mod, seed):
    """A state, covariance and this instant's pitot, alpha and beta values (the vanes' raw
    angles) near the true ones."""
    rng = np.random.default_rng(seed)
    x, va = _state(seed)
    if mod is va_ukf:
        x[3:6] = va
    P = _spd(rng, scale=0.02)
    ym = np.array([va[0], math.atan2(va[2], va[0]), math.asin(va[1] / np.linalg.norm(va[:2]))])
    return x, P, _params(), ym + rng.normal(0, [0.3, 0.02, 0.02])


def _air_full(mod, x, P, p, gk, ym, gamma, Wm, Wc):
    """The 37-point UKF update (unscented.ukf_update) of the rows gk stacked into one
    measurement, along the air data's factor (UPD_PERM); (x, P, the S of the rows, nu)."""
    ka = 5 if mod is v_ukf else 6
    X = _sigma_along(x, P, mod.UPD_PERM[ka], gamma)
    m = len(gk)
    Z, y, zoff = np.zeros((len(X), 3)), np.zeros(3), np.zeros(3)
    Rm, mang = np.zeros((3, 3)), np.zeros(3, np.bool_)
    for i, k in enumerate(gk):
        yk = ym[k - 5]  # (ym: pitot, alpha, beta)
        if mod is v_ukf:
            Z[:, i] = [v_ukf.meas_model(k, s, yk, p)[0] for s in X]
            y1, z1, R1 = np.array([yk, 0, 0]), np.zeros(3), np.zeros((3, 3))
            v_ukf.meas_noise(k, x, yk, p, np.zeros((3, 3)), np.zeros(12), y1, z1, R1)
            y[i], zoff[i], Rm[i, i] = y1[0], z1[0], R1[0, 0]
        else:
            Z[:, i] = [va_ukf.meas_model(k, s, p)[0] for s in X]
            y[i], mang[i] = yk, k >= 6
            Rm[i, i] = p[(fw.P_RP, fw.P_RAL, fw.P_RBE)[k - 5]] ** 2
    zm = Wm @ Z[:, :m]
    dz = Z[:, :m] - zm
    S = (dz * Wc[:, None]).T @ dz + Rm[:m, :m]
    nu = y[:m] - (zm - zoff[:m])
    x2, P2 = x.copy(), P.copy()
    us.ukf_update(x2, P2, X, Z, m, y, zoff, Rm, mang, Wm, Wc, 1e9, np.zeros(3), N, 3,
                  us.ukf_work(N))  # fmt: skip
    return x2, P2, S, nu


def _air_kernel(mod, x, P, p, gk, ym, gamma, Wm, Wc, gates=None):
    """The kernel's update_air on copies; (x, P, nis, accepted, innovations, ok)."""
    m = len(gk)
    x1, P1 = x.copy(), P.copy()
    nis, acc, inn = np.full(m, np.nan), np.zeros(m, np.int8), np.full((m, 3), np.nan)
    gk_, ym_ = np.zeros(3, np.int64), np.zeros(3)
    gk_[:m], ym_[:m] = gk, ym[np.array(gk) - 5]
    if gates is not None:
        p = p.copy()
        for k, gv in zip(gk, gates, strict=True):
            p[fw.P_GATE + k - 1] = gv
    L, za, Z = np.zeros((N, N)), np.zeros(N), np.zeros((2 * N + 1, 3))
    zoff, Rm, mang = np.zeros(3), np.zeros((3, 3)), np.zeros(3, np.bool_)
    if mod is v_ukf:
        w = (np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(6), np.zeros(12), np.zeros(9),
             np.zeros(3))  # fmt: skip
    else:
        w = (np.zeros(3),)
    ok = mod.update_air(gk_, ym_, m, x1, P1, p, Wm, Wc, gamma, inn, 0, nis, acc, L, za, Z,
                        *w, zoff, Rm, mang, us.split_work(N))  # fmt: skip
    return x1, P1, nis, acc, inn, ok


@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_air_data_of_one_instant_is_one_update(mod):
    """ "interval": pitot, alpha and beta of one instant (or any two, or one) as one m-row
    update (update_air) equal the 37-point UKF update of the stacked measurement along the
    air data's factor, to rounding; each row's NIS is its own innovation over its own
    diagonal of S (chi-square, 1 dof), its innovation the prior one; a row the gate rejects
    leaves the update of the others."""
    Wm, Wc, gamma = us.ukf_weights(N, 1.0, 2.0, 0.0)
    for seed in range(3):
        x, P, p, ym = _air_case(mod, seed)
        for gk in ([5, 6, 7], [6, 7], [5, 7], [5], [6], [7]):
            x1, P1, nis, acc, inn, ok = _air_kernel(mod, x, P, p, gk, ym, gamma, Wm, Wc)
            x2, P2, S, nu = _air_full(mod, x, P, p, gk, ym, gamma, Wm, Wc)
            assert ok and np.all(acc == 1)
            np.testing.assert_allclose(inn[:, 0], nu, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(nis, nu**2 / np.diag(S), rtol=1e-9)
            np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-12 * max(1.0, np.abs(x2).max()))
            np.testing.assert_allclose(P1, P2, rtol=0, atol=1e-12 * np.abs(P).max())
            np.testing.assert_array_equal(P1, P1.T)
        # the gate: alpha rejected (a gate below its NIS), pitot and beta still update
        _, _, nis, _, _, _ = _air_kernel(mod, x, P, p, [5, 6, 7], ym, gamma, Wm, Wc)
        x1, P1, nis1, acc, _, ok = _air_kernel(
            mod, x, P, p, [5, 6, 7], ym, gamma, Wm, Wc, gates=(1e9, 0.5 * nis[1], 1e9)
        )
        x2, P2, _, _ = _air_full(mod, x, P, p, [5, 7], ym, gamma, Wm, Wc)
        assert ok and list(acc) == [1, 0, 1]
        np.testing.assert_allclose(nis1, nis, rtol=1e-12)
        np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-12 * max(1.0, np.abs(x2).max()))
        np.testing.assert_allclose(P1, P2, rtol=0, atol=1e-12 * np.abs(P).max())
        # all rejected: nothing changes
        x1, P1, _, acc, _, ok = _air_kernel(mod, x, P, p, [5, 6, 7], ym, gamma, Wm, Wc,
                                            gates=(0.0, 0.0, 0.0))  # fmt: skip
        assert ok and list(acc) == [0, 0, 0]
        np.testing.assert_array_equal(x1, x)
        np.testing.assert_array_equal(P1, P)


def test_kf_select_fast_equals_the_joseph_form():
    """The "interval" linear update (P -= K C^T) is the Joseph form's, to rounding."""
    rng = np.random.default_rng(3)
    x, _ = _state(3)
    P = _spd(rng)
    for m, idx in ((1, [8, 0, 0]), (3, [3, 4, 5]), (3, [6, 7, 8])):
        Rm = np.diag(rng.uniform(0.1, 0.5, 3))
        y = x[idx] + rng.normal(0, 0.3, 3)
        idx = np.array(idx)
        xa, Pa, xb, Pb = x.copy(), P.copy(), x.copy(), P.copy()
        ra = us.kf_select_update(xa, Pa, idx, m, y, Rm, 1e9, np.zeros(3), N, 3, us.ukf_work(N))
        rb = us.kf_select_fast(xb, Pb, idx, m, y, Rm, 1e9, np.zeros((1, 3)), 0, N, 3,
                               us.split_work(N))  # fmt: skip
        assert ra[1:] == rb[1:] and ra[0] == pytest.approx(rb[0], rel=1e-12)
        np.testing.assert_allclose(xb, xa, atol=1e-12)
        np.testing.assert_allclose(Pb, Pa, atol=1e-12)
        np.testing.assert_array_equal(Pb, Pb.T)


def test_cholesky_variants():
    """cholesky_t_into (the draw's) and chol_block_into (the updates') against numpy, and a
    covariance that is not positive definite refused."""
    rng = np.random.default_rng(4)
    P = _spd(rng)
    L, LT = np.zeros((N, N)), np.zeros((N, N))
    assert us.cholesky_t_into(LT, P, N, L)
    np.testing.assert_allclose(L, np.linalg.cholesky(P), atol=1e-13)
    np.testing.assert_array_equal(LT, L.T)
    A = v_ukf.UPD_PERM
    for k in (3, 5):
        na = v_ukf.UPD_NA[k]
        a = A[k, :na]
        Lb = np.zeros((2 * N + 1, N))
        assert us.chol_block_into(Lb, P, A, k, na)
        np.testing.assert_allclose(Lb[:na, :na], np.linalg.cholesky(P[np.ix_(a, a)]), atol=1e-13)
    P[5, 5] = -1.0
    assert not us.cholesky_t_into(LT, P, N, L)
    assert not us.chol_block_into(Lb, P, A, 5, v_ukf.UPD_NA[5])


def test_hold_blocks_rule():
    """The runs of IMU samples one draw covers with no measurement (what the kernel does)."""
    p = _params(ukf_hold=0.02)
    assert v_ukf.hold_blocks(np.full(10, 0.005), p) == [(0, 4), (4, 8), (8, 10)]
    assert v_ukf.hold_blocks(np.full(3, 0.005), _params(ukf_hold=0.0)) == [(0, 1), (1, 2),
                                                                            (2, 3)]  # fmt: skip
    assert v_ukf.hold_blocks(np.full(3, 0.005), _params(ukf_scheme="sample")) == [
        (0, 1), (1, 2), (2, 3)]  # fmt: skip
    assert v_ukf.hold_blocks(np.array([0.05, 0.001]), p) == [(0, 1), (1, 2)]


def test_config_validation():
    for bad in ({"ukf_scheme": "bogus"}, {"ukf_hold": -1.0}, {"ukf_hold": float("nan")}):
        with pytest.raises(runner.FilterError, match="ukf_"):
            _params(**bad)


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
    pm = mekf.prepare(f, None, mekf.Config(model="paper"))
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


# ----------------------------------------------------------------------------- schemes
REFERENCE = Path(__file__).parent / "data" / "ukf_sample_reference.npz"
KINDS = fw.MEASUREMENTS
#: the reference's settings: the defaults, and a variant through the other code paths
#: (linear beta, no bias correction, held samples, subdivided steps, a tight gate, other
#: sigma-point parameters); each with and without the pitot
REF_CASES = {
    "default": {},
    "variant": dict(bias_correction=False, beta_form="linear", interpolate_inputs=False,
                    max_step=0.002, gate_probability=0.01, ukf_alpha=0.5, ukf_kappa=1.0),
}  # fmt: skip


def _digest(outs):
    h = hashlib.sha256()
    for a in outs:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _reference_run(d, mod, case, pitot, **cfg):
    """The kernel on the stored log (inputs as stored: float32-exact values)."""
    params = mod.params_array(mod.Config(**REF_CASES[case], **cfg), d["b_ref"], pitot)
    meas = [
        np.column_stack([d["mt_" + k], d["mv_" + k].astype(np.float64)])
        if (k != "pitot" or pitot) else np.zeros((0, 2))
        for k in KINDS
    ]  # fmt: skip
    t, kind, index = d["t"], d["kind"], d["index"]
    if not pitot:
        keep = kind != KINDS.index("pitot") + 1
        t, kind, index = t[keep], kind[keep], index[keep]
    g, a = d["gyro"].astype(np.float64), d["accel"].astype(np.float64)
    return mod.kernel(t, kind, index, g, a, *meas, d[mod.NAME + "_x0"], d[mod.NAME + "_P0"],
                      params)  # fmt: skip


def write_reference(path=REFERENCE):
    """Store the log and the "sample" outputs' digests (how tests/data/ukf_sample_reference.npz
    was made, with the implementation before the "interval" scheme, commit cd86cdb, which
    had no ``ukf_scheme``): a 6 s simulated survey, seed 21, 200 Hz, its inputs rounded to
    float32 (stored exactly), the schedule, both filters' initial states."""
    f = scenarios.run("fixedwing-survey", seed=21, duration=6.0, imu_hz=200.0).to_flight()
    prep = v_ukf.prepare(f, None, v_ukf.Config())
    d = {"t_in": prep.inputs["t"], "b_ref": prep.params[fw.P_B : fw.P_B + 3]}
    d["gyro"] = prep.inputs["gyro"].astype(np.float32)
    d["accel"] = prep.inputs["accel"].astype(np.float32)
    for k in KINDS:
        m = prep.measurements.get(k, np.zeros((0, 2)))
        d["mt_" + k], d["mv_" + k] = m[:, 0], m[:, 1:].astype(np.float32)
    for mod in (v_ukf, va_ukf):
        pr = mod.prepare(f, None, mod.Config())
        d[mod.NAME + "_x0"], d[mod.NAME + "_P0"] = pr.x0, pr.P0
    s = runner.build_schedule(d["t_in"], {k: d["mt_" + k] for k in KINDS}, KINDS)
    d["t"], d["kind"], d["index"] = s.t, s.kind, s.index
    for mod in (v_ukf, va_ukf):
        for case in REF_CASES:
            for pitot in (True, False):
                outs = _reference_run(d, mod, case, pitot, ukf_scheme="sample")
                key = f"{mod.NAME}|{case}|{'pitot' if pitot else 'nopitot'}"
                d["sha|" + key] = np.array(_digest(outs))
                d["X|" + key] = outs[0][::100]
    np.savez_compressed(path, **d)


@pytest.fixture(scope="module")
def reference():
    return dict(np.load(REFERENCE))


@pytest.mark.parametrize("pitot", [True, False], ids=["pitot", "no-pitot"])
@pytest.mark.parametrize("case", list(REF_CASES))
@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_sample_scheme_is_the_previous_implementation(reference, mod, case, pitot):
    """``ukf_scheme = "sample"`` gives the outputs of the implementation before the
    "interval" scheme bit for bit (every kernel output; stored digests of that code's run)."""
    outs = _reference_run(reference, mod, case, pitot, ukf_scheme="sample")
    key = f"{mod.NAME}|{case}|{'pitot' if pitot else 'nopitot'}"
    assert outs[8][0] == 0  # not diverged
    assert _digest(outs) == str(reference["sha|" + key]), np.nanmax(
        np.abs(outs[0][::100] - reference["X|" + key])
    )


@pytest.mark.parametrize(
    "mod,tol_x,tol_std", [(v_ukf, 0.15, 0.03), (va_ukf, 0.05, 0.01)], ids=["v-ukf", "va-ukf"]
)
def test_interval_scheme_close_to_sample_on_the_reference_log(reference, mod, tol_x, tol_std):
    """The two discretisations on the same 6 s log: every state within ``tol_x`` of its std
    once the first second is past, the stds within ``tol_std``, the same measurements
    accepted. Measured: v-ukf 9.5 % (the wind at 1.5 s, while it converges; 3.7 % from 2 s
    on) and 1.9 %: "interval" takes the air data of one instant as one update where
    "sample" takes three (update_air; 0.4 % and 0.1 % with three); va-ukf 0.7 % and 0.2 %
    (its air data depend on v_a alone and the pitot is linear: nearly the same either way)."""
    a = _reference_run(reference, mod, "default", True)
    b = _reference_run(reference, mod, "default", True, ukf_scheme="sample")
    rows = reference["t_in"] > reference["t_in"][0] + 1.0
    d = np.abs(a[0] - b[0])
    d[:, :3] = np.abs(np.angle(np.exp(1j * (a[0][:, :3] - b[0][:, :3]))))
    assert np.max(d[rows] / b[1][rows]) < tol_x
    np.testing.assert_allclose(a[1][rows], b[1][rows], rtol=tol_std)
    np.testing.assert_array_equal(a[6], b[6])


def test_held_process_noise_is_the_per_sample_one():
    """va-ukf's "interval" process noise (add_process_noise_held: each sine once) equals
    add_process_noise (the "sample" scheme's, kept bit for bit) to rounding."""
    p = _params()
    for seed in range(3):
        x, va = _state(seed)
        x[3:6] = va
        Pa, Pb = np.zeros((N, N)), np.zeros((N, N))
        for wind_on in (True, False):
            va_ukf.add_process_noise(Pa, x, p, 0.005, wind_on, np.zeros((3, 3)), np.zeros((3, 3)))
            va_ukf.add_process_noise_held(Pb, x, p, 0.005, wind_on, np.zeros((3, 3)),
                                          np.zeros((3, 3)))  # fmt: skip
            np.testing.assert_allclose(Pb, Pa, rtol=0, atol=1e-14 * np.abs(Pa).max())


@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_interval_kernel_propagation_equals_numpy(reference, mod):
    """IMU samples only (no measurement): the kernel's held points, re-drawn every ukf_hold,
    against step_numpy (all 37 points) over the same runs (hold_blocks), 1.5 s."""
    d = reference
    cfg = mod.Config(interpolate_inputs=False, ukf_hold=0.05)
    params = mod.params_array(cfg, d["b_ref"], True)
    n = 300
    tin, g, a = d["t_in"][:n], d["gyro"][:n].astype(np.float64), d["accel"][:n].astype(float)
    s = runner.build_schedule(tin, {}, KINDS)
    empty = [np.zeros((0, 4 if k in ("gps_vel", "gps_pos", "mag") else 2)) for k in KINDS]
    x0, P0 = d[mod.NAME + "_x0"], d[mod.NAME + "_P0"]
    out = mod.kernel(s.t, s.kind, s.index, g, a, *empty, x0, P0, params)
    x, P = x0.copy(), P0.copy()
    dts = np.diff(tin)
    blocks = v_ukf.hold_blocks(dts, params)
    assert len(blocks) == 30
    for i, j in blocks:
        x, P = mod.step_numpy(x, P, g[i:j], a[i:j], params, dts[i:j], wind_on=False)
    np.testing.assert_allclose(out[0][n - 1], x, rtol=0, atol=1e-9 * np.abs(x).max())
    np.testing.assert_allclose(out[1][n - 1], np.sqrt(np.diag(P)), rtol=1e-9)


# ----------------------------------------------------------------------------- simulation
def _scores(mod, seed, f=None, tr=None, config=None):
    r = scenarios.run("fixedwing-survey", seed=seed, duration=150) if f is None else None
    f = r.to_flight() if f is None else f
    tr = r.truth_stream() if tr is None else tr
    est = runner.run(mod.NAME, f, None, config)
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


@pytest.mark.parametrize("scheme", v_ukf.SCHEMES)
@pytest.mark.parametrize("mod", [v_ukf, va_ukf], ids=["v-ukf", "va-ukf"])
def test_survey_accuracy_and_consistency(mod, scheme, survey):
    """Seed 11, t > 30 s, both discretisations. Measured: v-UKF wind 0.04 m/s, Euler 0.5
    deg; va-UKF alike (paper Table 3: 0.22 / 0.27 m/s and 5.5 / 6.0 deg with its own
    simulator, see the campaign)."""
    est, w, eul, sw = _scores(mod, 11, *survey, config=mod.Config(ukf_scheme=scheme))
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


if __name__ == "__main__" and sys.argv[1:] == ["--write-reference"]:
    write_reference()


@pytest.mark.parametrize("name", ["v-ukf", "va-ukf"])
def test_realistic_model_divides_the_pitot_by_the_fitted_scale(name):
    """``model = "realistic"`` for the UKFs: the pitot rows are divided by the batch-fitted
    scale (0.8 drawn: within 2 %), and on a flight with that pitot and 1 m/s turbulence the
    wind error after 30 s is under half the paper model's (measured on tuning seed 7: v-ukf
    1.81 -> 0.60 m/s, va-ukf 1.71 -> 0.45). The paper model stays the default (Table 3's
    baselines)."""
    mod = v_ukf if name == "v-ukf" else va_ukf
    assert mod.Config().model == "paper" and mod.Config().pitot_scale == 1.0
    r = scenarios.run("fixedwing-survey", seed=7, sensor_errors={"pitot_scale": 0.8,
                                                                 "turbulence": 1.0})  # fmt: skip
    f, tr = r.to_flight(), r.truth_stream()
    prep = mod.prepare(f, None, mod.Config(model="realistic"))
    assert prep.info["pitot_scale"] == pytest.approx(0.8, rel=0.02)
    err = {}
    for model in ("paper", "realistic"):
        est = runner.run(name, f, None, mod.Config(model=model))
        m = est["t"] > 30
        e = np.stack([est[f"wind_{c}"][m] - np.interp(est["t"][m], tr.t, tr[f"wind_{c}"])
                      for c in "ned"])  # fmt: skip
        err[model] = float(np.sqrt(np.mean(e**2)))
    assert err["realistic"] < 0.5 * err["paper"], err
    # and below what the true mean wind, output as a constant, scores (the turbulence's std,
    # 0.81 m/s RMS over the axes here)
    m = np.asarray(tr.t) > 30
    wstd = math.sqrt(np.mean([np.var(np.asarray(tr[f"wind_{c}"])[m]) for c in "ned"]))
    assert err["realistic"] < 0.85 * wstd, (err, wstd)
