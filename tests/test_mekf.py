"""MEKF-Wind (paper 000 Section III): Jacobians vs central differences, Appendix C bias
corrections vs Monte Carlo, propagation vs the numpy reference, accuracy and consistency on
the simulated box survey (Section V), partial sensor suites and bad rows."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

import windcli.filters
from windcli.filters import mekf, runner
from windcli.filters.mekf import rotmat_to_rotvec, rotvec_to_rotmat
from windcli.geometry import euler_to_quat, euler_to_rotmat, quat_to_rotmat
from windcli.sim import scenarios

KINDS = dict(enumerate(mekf.MEASUREMENTS, start=1))


def _params(form="quadratic", model="paper", **kw):
    cfg = mekf.Config(beta_form=form, model=model, **kw)
    return mekf.params_array(cfg, b_ref=(2.39e-5, 0.4e-6, 3.96e-5))


def _random_state(seed):
    """A flying state: ~15 m/s through a 4 m/s wind, banked up to 0.5 rad, biased IMU."""
    rng = np.random.default_rng(seed)
    q = np.asarray(euler_to_quat(*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3.1, 3.1)), float)
    R = quat_to_rotmat(q)
    wind = rng.normal(0, 3, 3)
    va = np.array([15.0, 0.0, 1.0]) + rng.normal(0, 1.0, 3)
    turb = rng.normal(0, 1.0, 3)
    xs = np.concatenate(
        [q, R @ va + wind + turb, rng.normal(0, 50, 3), rng.normal(0, 0.01, 3)]
        + [rng.normal(0, 0.2, 3), wind, [rng.uniform(0.7, 1.1)], rng.normal(0, 0.03, 2), turb]
    )
    gyro = rng.normal(0, 0.3, 3)
    accel = np.array([0.0, 0.0, -9.8]) + rng.normal(0, 2.0, 3)
    return xs, gyro, accel


def _R(xs):
    return quat_to_rotmat(xs[0:4])


def _error(xs, xh):
    """The filter's error (module docstring): left NED rotation vector, then differences."""
    return np.concatenate([rotmat_to_rotvec(_R(xs) @ _R(xh).T), xs[4:] - xh[4:]])


def _flow(xs, gyro, accel, p, h, noise=None):
    """The nonlinear model (eqs. 1-6) over +-h, first order in h with the exact rotation."""
    r = mekf.model_rates(xs, gyro, accel, np.zeros(mekf.N_NOISE) if noise is None else noise, p)
    out = xs.copy()
    out[4:] += h * r[3:]
    q = (Rotation.from_quat(np.r_[xs[1:4], xs[0]]) * Rotation.from_rotvec(h * r[0:3])).as_quat()
    out[0:4] = [q[3], q[0], q[1], q[2]]
    return out


def _error_rate(xh, gyro, accel, p, h=1e-5):
    """xi -> d(error)/dt of the state xh (+) xi against xh under the model (central in h)."""

    def rate(xi):
        xs = mekf.retract(xh, xi)
        ep = _error(_flow(xs, gyro, accel, p, h), _flow(xh, gyro, accel, p, h))
        em = _error(_flow(xs, gyro, accel, p, -h), _flow(xh, gyro, accel, p, -h))
        return (ep - em) / (2 * h)

    return rate


def _fd(f, n, eps):
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        cols.append((f(e) - f(-e)) / (2 * eps))
    return np.stack(cols, -1)


# ----------------------------------------------------------------------------- Jacobians
def test_retract_inverts_error():
    xh, _, _ = _random_state(3)
    xi = np.random.default_rng(1).normal(0, 0.1, mekf.NE)
    np.testing.assert_allclose(_error(mekf.retract(xh, xi), xh), xi, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_error_dynamics_jacobian_vs_central_differences(seed):
    """A (eqs. 41-47, with A[q, w_b] = -R: eq. 47's sign slip) against the model itself."""
    p = _params()
    xh, gyro, accel = _random_state(seed)
    rate = _error_rate(xh, gyro, accel, p)
    A = mekf.error_jacobian(xh, gyro, accel, p)
    np.testing.assert_allclose(A, _fd(rate, mekf.NE, 1e-4), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(rate(np.zeros(mekf.NE)), 0.0, atol=1e-8)
    # the attitude / gyro-bias block is -R_hat (eq. 41), not the +R_hat printed in eq. 47
    np.testing.assert_allclose(A[0:3, 9:12], -_R(xh), atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_noise_jacobian_vs_central_differences(seed):
    """A_n (eq. 48): how each of the 15 noises of eq. 7 drives the error."""
    p = _params()
    xh, gyro, accel = _random_state(10 + seed)
    h = 1e-5

    def rate(n):
        ep = _error(_flow(xh, gyro, accel, p, h, n), _flow(xh, gyro, accel, p, h))
        em = _error(_flow(xh, gyro, accel, p, -h, n), _flow(xh, gyro, accel, p, -h))
        return (ep - em) / (2 * h)

    np.testing.assert_allclose(mekf.noise_jacobian(xh), _fd(rate, mekf.N_NOISE, 1e-3), atol=2e-6)


CASES = [(k, "quadratic") for k in KINDS] + [(7, "linear")]
CASE_IDS = list(KINDS.values()) + ["beta-linear"]
ANGLES = [(6, "quadratic"), (7, "quadratic"), (7, "linear")]
ANGLE_IDS = ["alpha", "beta", "beta-linear"]


@pytest.mark.parametrize(
    "kind,form,model",
    [(k, f, "paper") for k, f in CASES] + [(k, "linear", "realistic") for k in (5, 6, 7)],
    ids=CASE_IDS + ["pitot-factor", "alpha-normalised-offset", "beta-normalised-offset"],
)
def test_measurement_jacobian_vs_central_differences(kind, form, model):
    """H of every kind (eq. 31, the angle rows with the measured angle in C and B); with the
    realistic model the pitot u_a / k (airspeed factor column) and the normalised angle rows
    sin(y - b - angle) (vane offset columns)."""
    p = _params(form, model=model)
    xh, _, _ = _random_state(20 + kind)
    # measured angle (rad), near the state's own; the pitot reading (m/s) for the airspeed
    # factor's pseudo-measurement
    y = 0.07 if kind == 6 else (14.0 if kind == 5 else 0.05)
    h0 = mekf.meas_model(kind, xh, y, p)

    def z(xi):
        return mekf.meas_model(kind, mekf.retract(xh, xi), y, p) - h0

    H = mekf.meas_jacobian(kind, xh, y, p)
    Hn = _fd(z, mekf.NE, 1e-6)
    np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(Hn).max()))
    assert np.abs(H).max() > 0.0
    if model == "realistic":  # the new columns are there (the test can fail)
        col = {5: mekf.E_S, 6: mekf.E_BA, 7: mekf.E_BB}[kind]
        assert abs(H[0, col]) > 1e-3 and np.abs(H[0, 21:24]).max() > 1e-3


@pytest.mark.parametrize("seed", range(2))
def test_error_dynamics_jacobian_realistic_model(seed):
    """A with the turbulence (Gauss-Markov, tau_t) and random-walk states, against the model."""
    p = _params("linear", model="realistic")
    xh, gyro, accel = _random_state(40 + seed)
    A = mekf.error_jacobian(xh, gyro, accel, p)
    rate = _error_rate(xh, gyro, accel, p)
    np.testing.assert_allclose(A, _fd(rate, mekf.NE, 1e-4), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(np.diag(A)[21:24], -1.0 / p[mekf.P_TAUT])


def test_normalised_angle_is_scale_invariant():
    """sin(y - b - angle) does not change when v_a is scaled: the direction (dk, dw) that
    scales the air velocity with the airspeed factor is in the null space of its row (the
    homogeneous forms of eqs. 23 and 25 would pull the airspeed towards zero)."""
    p = _params("linear", model="realistic")
    xh, _, _ = _random_state(70)
    d = np.zeros(mekf.NE)
    d[15:18] = -(xh[4:7] - xh[16:19] - xh[22:25])  # dw: v~ grows by itself
    for kind in (6, 7):
        H = mekf.meas_jacobian(kind, xh, 0.05, p)
        assert abs(H[0] @ d) < 1e-9 * np.abs(H[0]).max() * 15
    H = mekf.meas_jacobian(5, xh, 0.0, p)
    d[mekf.E_S] = xh[mekf.X_S]  # ... and k with it: the pitot u_a / k is unchanged too
    assert abs(H[0] @ d) < 1e-9


@pytest.mark.parametrize("bias_correction", [False, True])
@pytest.mark.parametrize("kind,form", CASES, ids=CASE_IDS)
def test_kernel_measurement_path_matches_model(kind, form, bias_correction):
    """The kernel's own innovation / H / noise (``_measure``) are the tested h, H and the
    noise models: y - h(z) (0 - h for the angle pseudo-measurements, minus the Appendix C
    terms when enabled), and Rm = (dc/dn sigma)^2 or the exact variance."""
    p = _params(form, bias_correction=bias_correction)
    xh, _, _ = _random_state(60 + kind)
    _, P = _mc_state(61)
    y = np.array([0.3, -0.2, 0.1]) if kind <= 3 else np.array([0.04, 0.0, 0.0])
    if kind == 3:
        y = y * 1e-5
    H, z, Rm = np.zeros((3, mekf.NE)), np.zeros(3), np.zeros((3, 3))
    m = mekf._measure(kind, xh, P, y, p, np.empty((3, 3)), H, z, Rm, np.zeros(12))
    assert m == mekf.MEAS_DIMS[kind - 1]
    np.testing.assert_array_equal(H[:m], mekf.meas_jacobian(kind, xh, y[0], p)[:m])
    h = mekf.meas_model(kind, xh, y[0], p)[:m]
    if kind <= 5:
        np.testing.assert_allclose(z[:m], y[:m] - h, atol=1e-12)
        assert np.all(np.diag(Rm)[:m] > 0)
        return
    sig = p[mekf.P_RAL] if kind == 6 else p[mekf.P_RBE]
    if bias_correction:
        st, bn, var = mekf.angle_corrections(kind, xh, P, y[0], p)
        assert z[0] == pytest.approx(-(h[0] + st - bn), rel=1e-12)
        assert Rm[0, 0] == pytest.approx(var, rel=1e-12)
    else:
        assert z[0] == pytest.approx(-h[0], rel=1e-12)
        jn = mekf.angle_noise_jacobian(kind, xh, y[0], p)
        assert Rm[0, 0] == pytest.approx((jn * sig) ** 2, rel=1e-12)


@pytest.mark.parametrize("kind,form", ANGLES, ids=ANGLE_IDS)
def test_angle_noise_jacobian_vs_central_differences(kind, form):
    """d c(z, y - n) / dn (eqs. 32-34): eq. 34's entries [-sin 2y, 0, sin 2y] are wrong."""
    p = _params(form)
    for seed in range(3):
        xh, _, _ = _random_state(30 + seed)
        for y in (-0.3, 0.02, 0.2):
            num = _fd(lambda n, x=xh, y=y: mekf.meas_model(kind, x, y - n[0], p)[:1], 1, 1e-6)
            num = num[0, 0]
            ana = mekf.angle_noise_jacobian(kind, xh, y, p)
            assert ana == pytest.approx(num, rel=1e-6, abs=1e-6)
    if kind == 7 and form == "quadratic":  # the printed eq. 34 fails the same check
        va = _R(xh).T @ (xh[4:7] - xh[16:19])
        printed = np.array([-math.sin(2 * y), 0.0, math.sin(2 * y)]) @ (va * va)
        assert abs(printed - num) > 1e3 * 1e-6 * abs(num)


def test_euler_jacobian_vs_central_differences():
    for seed in range(3):
        xh, _, _ = _random_state(40 + seed)

        def eul(e, xh=xh):
            q = mekf.retract(xh, np.r_[e, np.zeros(15)])[0:4]
            r = Rotation.from_quat(np.r_[q[1:], q[0]]).as_euler("ZYX")[::-1]
            r0 = Rotation.from_quat(np.r_[xh[1:4], xh[0]]).as_euler("ZYX")[::-1]
            return np.angle(np.exp(1j * (r - r0)))

        np.testing.assert_allclose(mekf.euler_jacobian(xh[0:4]), _fd(eul, 3, 1e-6), atol=1e-7)


# ----------------------------------------------------------------------------- propagation
@pytest.mark.parametrize("model", ["paper", "realistic"])
def test_propagation_matches_numpy_reference_and_A(model):
    p = _params("linear", model=model)
    xs, gyro, accel = _random_state(5)
    rng = np.random.default_rng(2)
    L = rng.normal(0, 0.05, (mekf.NE, mekf.NE))
    P = L @ L.T + 1e-3 * np.eye(mekf.NE)
    dt = 0.01
    xn, Pn = mekf.step_numpy(xs, P, gyro, accel, p, dt)
    # numba kernel step
    x2, P2 = xs.copy(), P.copy()
    w = [np.empty((3, 3)) for _ in range(3)] + [np.empty((mekf.NE, mekf.NE)) for _ in range(2)]
    mekf._propagate(x2, P2, gyro, accel, p, dt, True, *w)
    np.testing.assert_allclose(x2, xn, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P2, Pn, rtol=1e-10, atol=1e-14)
    assert np.array_equal(P2, P2.T)
    # the covariance step is Phi P Phi^T + A_n Q A_n^T dt with Phi = I + A dt (bias blocks
    # exp(-dt / tau): a 1e-10 relative difference)
    A = mekf.error_jacobian(xs, gyro, accel, p)
    An = mekf.noise_jacobian(xs)
    q = np.repeat(p[[mekf.P_SG, mekf.P_SA, mekf.P_SBG, mekf.P_SBA, mekf.P_SW]] ** 2, 3)
    qx = p[[mekf.P_QS, mekf.P_QBA, mekf.P_QBB]] ** 2
    # the turbulence (tau_t = 5 s): its exact discrete drive and transition, as the kernel
    et = math.exp(-dt / p[mekf.P_TAUT])
    qt = np.full(3, p[mekf.P_SIGT] ** 2 * (1.0 - et * et) / dt)
    Q = np.diag(np.concatenate([q, qx, qt]))
    Phi = np.eye(mekf.NE) + A * dt
    Phi[21:24, 21:24] = np.eye(3) * et
    np.testing.assert_allclose(P2, Phi @ P @ Phi.T + An @ Q @ An.T * dt, rtol=1e-8, atol=1e-14)


def test_state_step_exact_for_a_held_sample():
    """One 0.2 s step with constant gyro / accel equals a fine RK-free integration: the
    quaternion product with exp(omega dt) and the rotating specific force (left Jacobian)."""
    p = _params()
    xs, gyro, accel = _random_state(6)
    gyro = np.array([0.4, -0.3, 0.8])
    dt, n = 0.2, 20000
    x1, _ = mekf.step_numpy(xs, np.eye(mekf.NE), gyro, accel, p, dt)
    R0 = _R(xs)
    om, f = gyro - xs[10:13], accel - xs[13:16]
    s = (np.arange(n) + 0.5) * dt / n
    Rs = Rotation.from_rotvec(s[:, None] * om).as_matrix()
    dv = R0 @ (Rs @ f).mean(axis=0) * dt + np.array([0.0, 0.0, mekf.G]) * dt
    np.testing.assert_allclose(x1[4:7] - xs[4:7], dv, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(_R(x1), R0 @ rotvec_to_rotmat(om * dt), atol=1e-13)
    np.testing.assert_allclose(x1[10:13], xs[10:13] * math.exp(-dt / 800.0), rtol=1e-14)


@pytest.mark.parametrize("interpolate", [True, False])
def test_kernel_integrates_a_ramping_rate(interpolate):
    """A yaw rate ramping at 0.5 rad/s^2 for 1 s (100 Hz): interpolating the samples at each
    step's midpoint integrates the attitude exactly (0.25 rad of yaw); holding each sample
    lags by half a period, 0.25 dt rad."""
    cfg = mekf.Config(model="paper", interpolate_inputs=interpolate)
    t = np.arange(101) * 0.01
    gyro = np.stack([0 * t, 0 * t, 0.5 * t], -1)
    accel = np.tile([0.0, 0.0, -mekf.G], (len(t), 1))
    x0 = np.zeros(mekf.NX)
    x0[0] = 1.0
    prep = runner.Prepared(
        {"t": t, "gyro": gyro, "accel": accel},
        {},
        x0,
        np.eye(mekf.NE) * 1e-4,
        mekf.params_array(cfg),
    )
    out = runner.execute(mekf, prep, runner.build_schedule(t, {}, mekf.MEASUREMENTS))
    yaw = out["X"][-1, 2]
    if interpolate:
        assert yaw == pytest.approx(0.25, abs=1e-12)
    else:
        assert yaw == pytest.approx(0.25 - 0.25 * 0.01, abs=1e-12)
    np.testing.assert_allclose(out["X"][:, 3:9], 0.0, atol=1e-12)  # v, x stay at rest


# ----------------------------------------------------------------------------- Appendix C
def _mc_state(seed, att_std=0.05):
    """A state and a covariance with strong attitude / velocity / wind cross-correlations."""
    xh, _, _ = _random_state(seed)
    rng = np.random.default_rng(seed + 100)
    L = np.zeros((mekf.NE, mekf.NE))
    L[np.diag_indices(mekf.NE)] = np.r_[
        [att_std] * 3, [0.5] * 3, [1.0] * 3, [0.005] * 6, [0.8] * 3, [0.05, 0, 0], [0.5] * 3
    ]
    L[21:24, 3:6] = rng.normal(0, 0.2, (3, 3))  # turbulence correlated with v
    L[3:6, 0:3] = rng.normal(0, 0.3, (3, 3))  # v correlated with attitude
    L[15:18, 0:3] = rng.normal(0, 0.3, (3, 3))  # wind correlated with attitude
    L[15:18, 3:6] = rng.normal(0, 0.3, (3, 3))
    return xh, L @ L.T


def _va_samples(xh, E):
    """v_a = R^T (v - w) for z = z_hat (+) e, vectorised over the rows of E."""
    R = Rotation.from_rotvec(E[:, 0:3]).as_matrix() @ _R(xh)
    vt = xh[4:7] + E[:, 3:6] - xh[16:19] - E[:, 15:18] - xh[22:25] - E[:, 21:24]
    return np.einsum("nji,nj->ni", R, vt)


def _c(kind, form, va, y):
    s, c = np.sin(y), np.cos(y)
    if kind == 6:
        return s * va[..., 0] - c * va[..., 2]
    if form == "linear":
        return s * va[..., 0] - c * va[..., 1]
    return s * s * va[..., 0] ** 2 - c * c * va[..., 1] ** 2


@pytest.mark.parametrize("kind,form", ANGLES, ids=ANGLE_IDS)
def test_state_bias_correction_vs_monte_carlo(kind, form):
    """E_z[c(z, y)] - c(z_hat, y) (Appendix C, completed) against an antithetic Monte Carlo."""
    p = _params(form)
    xh, P = _mc_state(7)
    rng = np.random.default_rng(3)
    n = 200_000
    E = rng.multivariate_normal(np.zeros(mekf.NE), P, n)
    E = np.concatenate([E, -E])  # antithetic: first-order terms cancel pair by pair
    y = 0.12
    # the filter takes the estimated vane offset off the reading (exact: no offset variance)
    c = _c(kind, form, _va_samples(xh, E), y - xh[20 if kind == 6 else 21])
    c0 = mekf.meas_model(kind, xh, y, p)[0]
    mc = c.mean() - c0
    pair = 0.5 * (c[:n] + c[n:]) - c0
    tol = 5 * pair.std() / math.sqrt(n) + 2e-3 * abs(mc)  # MC error + 4th-order terms
    st, _, _ = mekf.angle_corrections(kind, xh, P, y, p)
    assert st == pytest.approx(mc, abs=tol), (st, mc, tol)
    assert abs(mc) > 10 * tol  # the correction is not negligible at this P (test can fail)
    # E[v_a] itself (eqs. 58-61 completed with the P_qq term)
    ma = mekf.mean_air_velocity(xh, P)
    vs = _va_samples(xh, E)
    np.testing.assert_allclose(ma, vs.mean(axis=0), atol=5e-4)
    va0 = _R(xh).T @ (xh[4:7] - xh[16:19] - xh[22:25])
    assert np.abs(vs.mean(axis=0) - va0).max() > 5e-3


@pytest.mark.parametrize("sigma", [0.1, 0.3])
@pytest.mark.parametrize("kind,form", ANGLES, ids=ANGLE_IDS)
def test_noise_bias_and_variance_vs_monte_carlo(kind, form, sigma):
    """Mean and variance of c(z, angle(z) + n) over the vane noise: zero mean for alpha and
    the linear beta, 1/2 (u^2 + v^2) cos(2 beta) (1 - e^{-2 s^2}) for the quadratic beta (eq. 74
    claims 0)."""
    key = "alpha_std" if kind == 6 else "beta_std"
    p = _params(form, **{key: sigma})
    rng = np.random.default_rng(4)
    for seed in range(2):
        xh, _, _ = _random_state(50 + seed)
        xh[20:22] = 0.0  # no vane offsets: ang is the reading
        va = _R(xh).T @ (xh[4:7] - xh[16:19] - xh[22:25])
        ang = math.atan2(va[2], va[0]) if kind == 6 else math.atan2(va[1], va[0])
        c = _c(kind, form, va[None, :], ang + rng.normal(0, sigma, 1_000_000))
        _, bias, var = mekf.angle_corrections(kind, xh, np.zeros((mekf.NE, mekf.NE)), ang, p)
        se = c.std() / 1000.0
        assert bias == pytest.approx(c.mean(), abs=5 * se)
        assert var == pytest.approx(c.var(), rel=0.02)
        if kind == 7 and form == "quadratic":
            assert c.mean() > 20 * se  # the noise bias eq. 74 sets to zero is there


# ----------------------------------------------------------------------------- simulation
SEEDS = (1, 2, 3)


def _schedule(prep):
    mt = {k: v[:, 0] for k, v in prep.measurements.items()}
    return runner.build_schedule(prep.inputs["t"], mt, mekf.MEASUREMENTS)


def _wrap(a):
    return np.angle(np.exp(1j * a))


def _truth_error(tr, X, i):
    """Filter-convention error (truth - estimate) at input row i, attitude as eps_q."""
    truth = np.concatenate(
        [np.zeros(3)]
        + [
            np.array([tr[f"{k}_{c}"][i] for c in cs])
            for k, cs in (("vel", "ned"), ("pos", "ned"), ("gyro_bias", "xyz"))
            + (("accel_bias", "xyz"), ("wind", "ned"))
        ]
    )
    e = truth - X[i, :18]
    Rt = quat_to_rotmat(np.array([tr[f"q{c}"][i] for c in "wxyz"]))
    e[0:3] = rotmat_to_rotvec(Rt @ euler_to_rotmat(X[i, 0], X[i, 1], X[i, 2])[0].T)
    return e


def _run_sim(seed, cfg, every=100):
    r = scenarios.run("fixedwing-survey", seed=seed, duration=150)
    prep = mekf.prepare(r.to_flight(), None, cfg)
    out = mekf.execute_with_covariance(prep, _schedule(prep), every=every)
    assert out["status"][0] == 0
    tr = r.truth_stream()
    X, t = out["X"], prep.inputs["t"]
    m = t > 30.0
    we = np.stack([X[:, 15 + i] - tr[f"wind_{c}"] for i, c in enumerate("ned")], -1)[m]
    ee = np.stack([_wrap(X[:, i] - tr[c]) for i, c in enumerate(("roll", "pitch", "yaw"))], -1)[m]
    nees, nees_w = [], []
    for j, C in enumerate(out["cov"]):
        i = j * every
        if t[i] > 30.0:
            e = _truth_error(tr, X, i)
            C = C[:18, :18]  # the paper's 18 states (the others frozen at zero variance)
            nees.append(e @ np.linalg.solve(C, e))
            nees_w.append(e[15:] @ np.linalg.solve(C[15:, 15:], e[15:]))
    return {
        "wind_rmse": float(np.sqrt(np.mean(we**2))),  # per component
        "euler_rmse_deg": float(np.degrees(np.sqrt(np.mean(ee**2)))),
        "nees": np.array(nees),
        "nees_wind": np.array(nees_w),
        "out": out,
        "prep": prep,
    }


@pytest.fixture(scope="module")
def survey():
    return {s: _run_sim(s, mekf.Config(model="paper")) for s in SEEDS}


def test_survey_wind_and_attitude_rmse(survey):
    """Measured (seeds 1, 2, 3; t > 30 s): wind 0.041, 0.035, 0.029 m/s RMS per component;
    Euler 0.51, 0.43, 0.48 deg. Paper Table 3: 0.18 m/s and 2.0 deg (its own simulator)."""
    for s, r in survey.items():
        assert r["wind_rmse"] < 0.08, (s, r["wind_rmse"])
        assert r["euler_rmse_deg"] < 1.0, (s, r["euler_rmse_deg"])
        acc = r["out"]["accepted"]
        kinds = r["out"]["meas_kind"]
        for k in range(1, 8):  # every kind used, few rejected
            sel = kinds == k
            assert sel.sum() > 0 and acc[sel].mean() > 0.98, (s, KINDS[k], acc[sel].mean())


def test_survey_full_state_nees_inside_chi_square_band(survey):
    """Monte-Carlo NEES of the 18-dim error (1 Hz, t > 30 s, 3 seeds): measured 18.4, 18.4,
    16.6 (mean 17.8; chi-square(18) mean 18)."""
    N = np.stack([r["nees"] for r in survey.values()])
    M = N.shape[0]
    lo, hi = chi2.ppf([0.025, 0.975], 18 * M) / M
    avg = N.mean(axis=0)  # over the runs at each time
    inside = np.mean((avg > lo) & (avg < hi))
    assert inside > 0.85, (inside, avg.mean())
    assert 0.8 * 18 < N.mean() < 1.2 * 18, N.mean()


def test_survey_wind_nees():
    """With the wind random walk matched to the simulator's constant wind (sigma_w = 1e-3) the
    wind NEES is chi-square(3): measured mean 3.3 over seeds 1-8 (per seed 2.2, 2.2, 6.0, 2.4,
    4.4, 0.7, 7.3, 1.3: the error is nearly constant over a run, one draw per seed). With
    Table 2's 1e-2 the filter is conservative (mean 2.1 < 3 on seeds 1-3), never
    overconfident."""
    cfg = mekf.Config(model="paper", sigma_wind=1e-3)
    N = np.stack([_run_sim(s, cfg)["nees_wind"] for s in range(1, 9)])
    M = N.shape[0]
    lo, hi = chi2.ppf([0.025, 0.975], 3 * M) / M
    inside = np.mean((N.mean(axis=0) > lo) & (N.mean(axis=0) < hi))
    assert inside > 0.7 and 0.7 * 3 < N.mean() < 1.4 * 3, (inside, N.mean())


def test_survey_wind_nees_default_not_overconfident(survey):
    N = np.stack([r["nees_wind"] for r in survey.values()])
    hi = chi2.ppf(0.975, 3 * N.size) / N.size
    assert N.mean() < hi, N.mean()


# ----------------------------------------------------------------------------- runner, sensors
@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(windcli.filters.FILTERS, "mekf", "windcli.filters.mekf")


def test_runner_columns_and_counts(registered):
    f = scenarios.run("fixedwing-survey", seed=4, duration=40).to_flight()
    est = runner.run("mekf", f, None, mekf.Config(model="paper"))
    for c in mekf.STATES:
        assert c in est and c + "_std" in est and np.all(np.isfinite(est[c]))
    assert np.all(est["roll_std"] > 0) and np.all(est["wind_n_std"] > 0)
    counts = est.attrs["measurements"]
    assert set(counts) == set(mekf.MEASUREMENTS)
    assert counts["gps_pos"]["used"] > 150 and counts["beta"]["dim"] == 1
    assert 0.5 < counts["gps_vel"]["mean_nis"] / 3 < 1.5


def test_missing_gps_names_it(registered):
    f = scenarios.run("fixedwing-survey", seed=4, duration=10).to_flight()
    del f.streams["gps"]
    with pytest.raises(runner.FilterError, match="gps"):
        runner.run("mekf", f, None)


def test_dead_pitot_and_no_vanes_still_runs(registered):
    """No air_angles stream, pitot reading 0 throughout: dropped with a warning; the
    navigation runs, the wind stays at its prior (nothing measures the air)."""
    f = scenarios.run("fixedwing-survey", seed=5, duration=40).to_flight()
    del f.streams["air_angles"]
    f.streams["airspeed"].columns["airspeed"] = np.zeros(len(f["airspeed"].t))
    prep = mekf.prepare(f, None, mekf.Config())
    assert "pitot" not in prep.measurements and "alpha" not in prep.measurements
    assert any("airspeed" in w and "dead" in w for w in prep.info["warnings"])
    est = runner.run("mekf", f, None)
    assert est.attrs["measurements"]["pitot"]["used"] == 0
    assert est.attrs["measurements"]["gps_vel"]["used"] > 0
    np.testing.assert_allclose(est["wind_n"], 0.0, atol=1e-9)  # no air data: w = w0 = 0
    assert np.all(np.isfinite(est["yaw"]))


def test_no_attitude_stream_triad_start(registered):
    """Without the autopilot's attitude: TRIAD start, the field from the first second's mean
    sample (magnetic north + ``mag_declination``); attitude still within a degree."""
    r = scenarios.run("fixedwing-survey", seed=10, duration=90)
    f = r.to_flight()
    del f.streams["attitude"]
    for dec in (0.0, 0.1):
        prep = mekf.prepare(f, None, mekf.Config(mag_declination=dec))
        b = prep.params[mekf.P_B : mekf.P_B + 3]
        assert math.atan2(b[1], b[0]) == pytest.approx(dec, abs=1e-9)
        incl = math.degrees(math.atan2(b[2], math.hypot(b[0], b[1])))
        assert incl == pytest.approx(58.9, abs=4.0)  # the simulator's field (WMM, Toulouse)
    est = runner.run("mekf", f, None)
    tr = r.truth_stream()
    m = est["t"] > 30
    for c in ("roll", "pitch", "yaw"):
        e = _wrap(est[c][m] - np.interp(est["t"][m], tr.t, np.unwrap(tr[c])))
        assert np.degrees(np.sqrt(np.mean(e**2))) < 1.5, c


def test_pitot_and_alpha_only(registered):
    """A pitot and an alpha vane, no beta: runs with what it has; horizontal wind still good."""
    r = scenarios.run("fixedwing-survey", seed=6, duration=150)
    f = r.to_flight()
    del f.streams["air_angles"].columns["beta"]
    est = runner.run("mekf", f, None)
    c = est.attrs["measurements"]
    assert c["alpha"]["used"] > 7000 and c["beta"]["used"] == 0
    tr = r.truth_stream()
    m = est["t"] > 30
    for k in "ne":
        e = est[f"wind_{k}"][m] - np.interp(est["t"][m], tr.t, tr[f"wind_{k}"])
        assert np.sqrt(np.mean(e**2)) < 0.15, k


def test_air_updates_wait_for_flight_established(registered):
    """Section IV: pitot below airspeed_min for the first 20 s (taxi / take-off): no air
    updates and a frozen wind until then, converged wind afterwards."""
    r = scenarios.run("fixedwing-survey", seed=7, duration=150)
    f = r.to_flight()
    a = f.streams["airspeed"]
    a.columns["airspeed"] = np.where(a.t < 20.0, 5.0, a["airspeed"])
    est = runner.run("mekf", f, None, mekf.Config(model="paper"))  # Section IV as printed
    t = est["t"]
    pre = t < 19.0
    assert np.all(est["wind_n"][pre] == est["wind_n"][0]) and est["wind_n"][0] == 0.0
    assert np.all(est["wind_e_std"][pre] == est["wind_e_std"][0])  # no wind process noise
    assert np.all(np.isnan(est["nis_alpha"][pre])) and np.any(np.isfinite(est["nis_alpha"]))
    tr = r.truth_stream()
    m = t > 60
    e = est["wind_n"][m] - np.interp(t[m], tr.t, tr["wind_n"])
    assert np.sqrt(np.mean(e**2)) < 0.1


def test_nan_rows_dropped_and_counted(registered):
    f = scenarios.run("fixedwing-survey", seed=8, duration=40).to_flight()
    rng = np.random.default_rng(0)
    bad = {}
    for stream, col, kind in (
        ("gps", "vel_e", "gps_vel"),
        ("mag", "mag_y", "mag"),
        ("air_angles", "alpha", "alpha"),
        ("airspeed", "airspeed", "pitot"),
        ("imu", "gyro_z", "input"),
    ):
        v = np.array(f[stream][col], dtype=float)
        idx = rng.choice(len(v), size=len(v) // 10, replace=False)
        v[idx] = np.nan
        f.streams[stream].columns[col] = v
        bad[kind] = len(idx)
    prep = mekf.prepare(f, None, mekf.Config())
    for kind, n in bad.items():
        assert prep.info["dropped"][kind] == n, kind
    assert prep.info["dropped"]["beta"] == 0  # the beta column of those rows is kept
    assert prep.info["dropped"]["gps_pos"] == 0
    est = runner.run("mekf", f, None)
    for c in mekf.STATES:
        assert np.all(np.isfinite(est[c])), c
    assert est.attrs["measurements"]["alpha"]["dropped_nonfinite"] == bad["alpha"]


def test_gps_outlier_rejected_by_gate():
    f = scenarios.run("fixedwing-survey", seed=9, duration=40).to_flight()
    prep = mekf.prepare(f, None, mekf.Config())
    gp = prep.measurements["gps_pos"]
    gp[100, 1] += 60.0  # a 60 m glitch north
    out = runner.execute(mekf, prep, _schedule(prep))
    sel = out["meas_kind"] == 2
    rows, acc, nis = out["meas_row"][sel], out["accepted"][sel], out["nis"][sel]
    assert acc[rows == 100][0] == 0 and nis[rows == 100][0] > 100
    assert acc.sum() == len(acc) - 1


def test_bias_correction_keeps_beta_consistent(survey):
    """Without the noise-bias correction the quadratic beta pseudo-measurement (eq. 24) is
    biased by ~V^2 s^2 and the full-state NEES rises (measured 24.2 vs 17.8 on these seeds)."""
    mean_nees = np.mean([r["nees"].mean() for r in survey.values()])
    plain = np.mean(
        [
            _run_sim(s, mekf.Config(model="paper", bias_correction=False))["nees"].mean()
            for s in SEEDS
        ]
    )
    assert plain > mean_nees + 2.0, (plain, mean_nees)


# ----------------------------------------------------------------------------- real sensors
def test_presets():
    paper, real = mekf.Config(model="paper"), mekf.Config(model="realistic")
    assert not paper.airspeed_scale and paper.beta_form == "quadratic"
    assert paper.gps_pos_std == (1.0, 1.0, 1.0) and paper.turbulence_sigma == 0.0
    assert real.airspeed_scale and real.beta_form == "linear" and real.gps_latency == "auto"
    # a field set by the user wins over the preset
    assert mekf.Config(model="realistic", turbulence_sigma=0.3).turbulence_sigma == 0.3
    with pytest.raises(runner.FilterError, match="model must be one of"):
        mekf.Config(model="best")
    with pytest.raises(runner.FilterError, match="normalise_angles needs"):
        mekf.Config(model="realistic", beta_form="quadratic")


@pytest.mark.parametrize("latency", [0.0, 0.2])
def test_gps_latency_estimate(latency):
    """The lag of |dv_gps/dt - g| behind |accel| (fixedwing.estimate_gps_latency): within
    0.05 s of the simulated latency (measured on seeds 1000-1003: errors 0.00-0.03 s)."""
    from windcli.filters import fixedwing as fw

    r = scenarios.run("fixedwing-survey", seed=1001, sensor_errors={"gps_latency": latency})
    prep = fw.prepare_streams(r.to_flight(), fw.FixedWingConfig(gps_latency="auto"), 19, 18)
    est = prep.info["gps_latency_estimate"]
    assert est["warning"] is None and est["correlation"] > 0.9
    assert est["latency"] == pytest.approx(latency, abs=0.05)
    assert prep.info["gps_latency"] == est["latency"]
    # the GPS rows are re-stamped by it
    raw = fw.prepare_streams(r.to_flight(), fw.FixedWingConfig(), 19, 18)
    d = raw.measurements["gps_vel"][:, 0] - prep.measurements["gps_vel"][:, 0]
    np.testing.assert_allclose(d, est["latency"])


def test_realistic_model_on_a_pitot_reading_low():
    """A survey with a pitot 20 % low, a 1.5 deg alpha vane offset and 1 m/s turbulence
    (seed 2, tuning range): the paper's MEKF is off by the missing 3 m/s of airspeed along
    each leg; the realistic model recovers the scale within 2 % and cuts the wind error at
    least by half. Measured: paper 1.3 m/s, realistic 0.3-0.5 m/s."""
    errs = {"pitot_scale": 0.8, "alpha_offset_deg": 1.5, "turbulence": 1.0}
    r = scenarios.run("fixedwing-survey", seed=2, sensor_errors=errs)
    f, tr = r.to_flight(), r.truth_stream()
    out = {}
    for model in ("paper", "realistic"):
        est = runner.run("mekf", f, None, mekf.Config(model=model))
        m = est["t"] > 30
        e = np.stack([est[f"wind_{c}"][m] - np.interp(est["t"][m], tr.t, tr[f"wind_{c}"])
                      for c in "ned"])  # fmt: skip
        out[model] = (float(np.sqrt(np.mean(e**2))), est)
    assert out["paper"][0] > 0.8, out["paper"][0]
    assert out["realistic"][0] < 0.5 * out["paper"][0], (out["realistic"][0], out["paper"][0])
    s = out["realistic"][1]["airspeed_scale"]
    assert s[-1] == pytest.approx(0.8, rel=0.02)


@pytest.mark.parametrize(
    ("errors", "seed"),
    [({"pitot_scale": 0.8}, 3), ({"pitot_scale": 0.9, "turbulence": 1.0}, 4)],
)
def test_airspeed_factor_batch_fit(errors, seed):
    """The batch wind-triangle fit (fixedwing.estimate_airspeed_factor) recovers a pitot
    scale of 0.8 / 0.9 within 2 % (the issue's bar; 1 / 0.9 = 11 % off fails it), calm and in
    1 m/s turbulence, with an error inside 3 of its stds; its residual std tracks the
    turbulence (0.14 m/s of noise calm, ~0.6 m/s at 1 m/s: 0.3-1.2 allowed)."""
    from windcli.filters import fixedwing as fw

    r = scenarios.run("fixedwing-survey", seed=seed, sensor_errors=errors)
    prep = mekf.prepare(r.to_flight(), None, mekf.Config(model="realistic"))
    fit = prep.info["airspeed_fit"]
    assert fit["warning"] is None and fit["heading_span"] > 300
    s, s_std = 1.0 / fit["factor"], fit["std"] / fit["factor"] ** 2
    assert s == pytest.approx(errors["pitot_scale"], rel=0.02)
    assert abs(s - errors["pitot_scale"]) < 3 * s_std + 1e-3
    if "turbulence" in errors:
        assert 0.3 < fit["residual_std"] < 1.2
        assert 0.5 < mekf.turbulence_prior(prep, mekf.Config(model="realistic")) < 2.0
    else:
        assert fit["residual_std"] < 0.25
        assert mekf.turbulence_prior(prep, mekf.Config(model="realistic")) < 0.3
    # a flight without turns cannot tell the scale: it says so and falls back to 1
    m = prep.measurements
    leg = m["gps_vel"][:, 0] < 10.0
    out = fw.estimate_airspeed_factor(m["gps_vel"][leg], m["pitot"][m["pitot"][:, 0] < 10.0])
    assert out["factor"] == 1.0 and "not observable" in out["warning"]


def test_airspeed_scale_consider_state():
    """With the realistic model the scale is a consider (Schmidt) state: its value stays the
    batch fit's for the whole flight, its std enters the wind's (the wind std is larger than
    with the scale's prior std set to ~0)."""
    r = scenarios.run("fixedwing-survey", seed=5, duration=80, sensor_errors={"pitot_scale": 0.85})
    f = r.to_flight()
    est = runner.run("mekf", f, None, mekf.Config(model="realistic"))
    s = est["airspeed_scale"]
    assert np.ptp(s) == 0.0 and s[0] == pytest.approx(0.85, rel=0.02)
    assert np.all(est["airspeed_scale_std"] > 0.004)
    tight = runner.run(
        "mekf", f, None,
        mekf.Config(model="realistic", airspeed_scale0=float(s[0]), airspeed_scale_std=1e-6),
    )  # fmt: skip
    m = est["t"] > 30
    assert np.median(est["wind_n_std"][m]) > np.median(tight["wind_n_std"][m])


def test_auto_model_takes_the_paper_filter_only_where_it_is_healthy():
    """The default ``model = "auto"``: on an ideal flight (the paper's model is the sensors')
    the paper's filter is healthy and kept, exactly (same wind as ``model = "paper"``); with a
    pitot 25 % low it is flagged on most rows (measured 99 % on realistic flights) and the
    realistic model runs instead. The choice is in the metadata; user fields survive it."""
    assert mekf.Config().model == "auto"
    for errors, want in (("ideal", "paper"), ({"pitot_scale": 0.75}, "realistic")):
        r = scenarios.run("fixedwing-survey", seed=6, duration=90, sensor_errors=errors)
        f = r.to_flight()
        est = runner.run("mekf", f, None, mekf.Config(gate_probability=1e-5))
        assert est.attrs["model"] == want, est.attrs["model_choice"]
        assert "healthy" in est.attrs["model_choice"]
        same = runner.run("mekf", f, None, mekf.Config(model=want, gate_probability=1e-5))
        np.testing.assert_array_equal(est["wind_n"], same["wind_n"])
        assert ("airspeed_scale" in est.columns) and (
            (np.ptp(est["airspeed_scale"]) == 0.0) if want == "realistic" else True
        )
