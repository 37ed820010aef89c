"""``v-ukf``: the v-UKF baseline of paper 000 Section V (ii): an unscented Kalman filter on
Euler angles and the ground speed, with the transformed air-angle measurements of MEKF-Wind.

State (18, the order of :data:`STATES`)::

    s = [roll, pitch, yaw (ZYX Euler, body FRD -> NED), v (NED), x (NED), w_b, a_b, w]

Same model (eqs. 1-6), same noise (Table 2), same measurement set and same treatment of the
measurements as :mod:`windcli.filters.mekf`; only the attitude parametrisation (Euler angles,
additive errors, wrapped) and the filter (unscented instead of linearised) differ.

Propagation (continuous-discrete, the log's own dt between events, as mekf)
---------------------------------------------------------------------------
Each of the 2n + 1 = 37 sigma points (:mod:`windcli.filters.fixedwing`, unscented core) is
integrated exactly for the IMU sample held over the step (interpolated at the step's midpoint
like mekf): its Euler angles turned into a quaternion, ``q+ = q * exp((omega - w_b) dt)``,
``v+ = v + R J((omega - w_b) dt)(a - a_b) dt + g e3 dt``, ``x+`` and the biases as mekf
(:func:`windcli.filters.fixedwing.propagate_state`), back to Euler angles. Mean and covariance
are those of the propagated points (angle deviations wrapped) plus the process noise ``Q dt``
of eq. 7 mapped at the mean: the gyro noise enters the Euler rates through ``W^-1(roll,
pitch)`` (``d euler / dt = W^-1 omega``), so ``Q_euler = sigma_omega^2 W^-1 W^-T dt``; the
accelerometer noise enters v through R (``R R^T = I``: ``sigma_a^2 I dt``); the biases and the
wind get their densities squared times dt (the wind's only once the flight is established).

Measurements (kinds in code order, as mekf)
-------------------------------------------
* ``gps_vel`` ``y = v`` (eq. 11), ``gps_pos`` ``y = x`` (eq. 12), ``baro`` ``y = x_d`` (eq. 14):
  linear in the state, so the unscented update equals the Kalman update exactly (the sigma
  points carry the mean and covariance exactly through a linear map); the kernel takes that
  cheaper path (:func:`windcli.filters.fixedwing.kf_select_update`, Joseph form).
* ``mag`` ``y = R^T b`` (eq. 13), ``pitot`` ``y = e_1^T R^T (v - w)`` (eq. 22): unscented.
* ``alpha`` ``0 = C(y_alpha) v_a`` and ``beta`` ``0 = v_a^T B(y_beta) v_a`` (or the linear
  form, ``Config.beta_form``): the transformed pseudo-measurements of eqs. 23-28, unscented.
  The unscented mean of ``c(z, y)`` over the sigma points is itself the state part of the
  Appendix C bias correction (``E_z[c] - c(z_hat)``, here to the order of the transform);
  with ``bias_correction`` (default) the noise bias ``b_n`` and the exact noise variance of
  :func:`windcli.filters.fixedwing.angle_noise_moments` at the mean airspeed complete it;
  without, ``b_n = 0`` and the linearised noise ``(dc/dn sigma)^2`` (eqs. 33-34 corrected).

Flight establishment, dead sensors, NaN rows, the initial state (mapped to Euler angles: the
attitude covariance ``M P_eps M^T`` with ``M = d euler / d eps_q``) and the chi-square gate:
as mekf (:mod:`windcli.filters.fixedwing`). The kernel stops at the first non-finite state,
or at a covariance that is not positive definite (Cholesky fails), and reports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from windcli.filters import fixedwing as fw
from windcli.filters.common import finite, kernel_outputs, quat_rot_into
from windcli.filters.fixedwing import (
    INPUTS,
    MEAS_DIMS,
    MEASUREMENTS,
    N_UKF_PARAMS,
    NEEDS,
    P_B,
    P_BIASCORR,
    P_GATE,
    P_HASPITOT,
    P_INTERP,
    P_LPTAU,
    P_MAXSTEP,
    P_RAL,
    P_RB,
    P_RBE,
    P_RM,
    P_RP,
    P_RV,
    P_RX,
    P_SA,
    P_SBA,
    P_SBG,
    P_SG,
    P_SW,
    P_TAUA,
    P_TAUG,
    P_UKF_ALPHA,
    P_UKF_BETA,
    P_UKF_KAPPA,
    P_VMIN,
)
from windcli.filters.runner import KERNEL_OUTPUTS, Prepared

__all__ = ["INPUTS", "KERNEL_OUTPUTS", "MEASUREMENTS", "MEAS_DIMS", "NEEDS"]

NAME = "v-ukf"
VEHICLE = "fixedwing"
DESCRIPTION = (
    "v-UKF baseline of paper 000: UKF on Euler angles and ground speed, IMU in; GPS, mag, "
    "baro, pitot, transformed AoA/sideslip pseudo-measurements"
)
STATES = (
    ("roll", "pitch", "yaw", "vel_n", "vel_e", "vel_d", "pos_n", "pos_e", "pos_d")
    + ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y")
    + ("accel_bias_z", "wind_n", "wind_e", "wind_d")
)
STATE_UNITS = (
    ("rad",) * 3 + ("m/s",) * 3 + ("m",) * 3 + ("rad/s",) * 3 + ("m/s^2",) * 3 + ("m/s",) * 3
)
N = 18  # state dimension
NS = 2 * N + 1  # sigma points
NANG = 3  # the Euler angles (wrapped)


@dataclass
class Config(fw.UKFConfig):
    """v-UKF settings: the fixed-wing ones (Table 2, :class:`fixedwing.FixedWingConfig`) and
    the sigma-point parameters (:class:`fixedwing.UKFConfig`)."""


def needs(calibration) -> tuple[str, ...]:
    """imu and gps; no calibration."""
    return NEEDS


def params_array(config, b_ref=(2.4e-5, 0.0, 4.0e-5), has_pitot=True) -> np.ndarray:
    """The kernel's parameter array: the shared layout plus ``P_UKF_*``."""
    p = fw.params_array(config, b_ref, has_pitot, n_params=N_UKF_PARAMS)
    p[P_UKF_ALPHA], p[P_UKF_BETA] = config.ukf_alpha, config.ukf_beta
    p[P_UKF_KAPPA] = config.ukf_kappa
    fw.ukf_weights(N, config.ukf_alpha, config.ukf_beta, config.ukf_kappa)  # validates
    return p


def prepare(flight, calibration, config: Config) -> Prepared:
    """As :func:`windcli.filters.mekf.prepare` (shared: ``fixedwing.prepare_streams``)."""
    config = config if config is not None else Config()
    prep = fw.prepare_streams(flight, config, N, N)
    prep.x0 = initial_state(prep, float(prep.inputs["t"][0]), config)
    return prep


def euler_covariance(q, P_eps):
    """Covariance of the ZYX Euler angles from that of the left NED attitude error: ``M P M^T``,
    ``M = d euler / d eps_q`` (:func:`windcli.filters.mekf.euler_jacobian`)."""
    from windcli.filters.mekf import euler_jacobian

    M = euler_jacobian(np.asarray(q, dtype=np.float64))
    return M @ P_eps @ M.T, M


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """The initial state at the first event (the mekf one in Euler angles); sets ``prep.P0``
    (the same prior: attitude block ``M P_eps M^T``) and ``prep.params``.

    Returns
    -------
    ndarray (18,)
        ``[roll, pitch, yaw, v, x, w_b, a_b, w]`` (rad, m/s, m, rad/s, m/s^2, m/s).
    """
    from windcli.geometry import quat_to_euler

    config = config if config is not None else Config()
    x19, var, b = fw.initial_navigation(prep, t0, config)
    P = np.diag(var)
    P[0:3, 0:3], _ = euler_covariance(x19[0:4], P[0:3, 0:3])
    prep.P0 = P
    prep.params = params_array(config, b, has_pitot="pitot" in prep.measurements)
    return np.concatenate([np.array(quat_to_euler(x19[0:4]), dtype=np.float64), x19[4:19]])


# ----------------------------------------------------------------------------- model
@njit(cache=True, error_model="numpy")
def propagate_sigma(s, gyro, accel, p, dt, eg, ea, xs, R):
    """One sigma point s (18) over dt with the held sample: exact integration of eqs. 1-6
    (:func:`fixedwing.propagate_state`) through the quaternion of its Euler angles. xs (19)
    and R (3 x 3) are work arrays; ``eg, ea = exp(-dt / tau)``."""
    fw.euler_to_quat_into(xs, s[0], s[1], s[2])
    for i in range(15):
        xs[4 + i] = s[3 + i]
    quat_rot_into(xs, R)
    fw.propagate_state(xs, R, gyro, accel, p, dt, eg, ea)
    quat_rot_into(xs, R)
    fw.rot_to_euler_into(s, R)
    for i in range(15):
        s[3 + i] = xs[4 + i]


@njit(cache=True, error_model="numpy")
def add_process_noise(P, x, p, dt, wind_on, Wi):
    """P += Q dt (eq. 7 mapped at the mean x, module docstring); Wi a 3 x 3 work array."""
    fw.euler_rate_inverse_into(Wi, x[0], x[1])
    qg = p[P_SG] ** 2 * dt
    for i in range(3):
        for j in range(3):
            P[i, j] += qg * (Wi[i, 0] * Wi[j, 0] + Wi[i, 1] * Wi[j, 1] + Wi[i, 2] * Wi[j, 2])
    qa, qbg, qba = p[P_SA] ** 2 * dt, p[P_SBG] ** 2 * dt, p[P_SBA] ** 2 * dt
    qw = p[P_SW] ** 2 * dt if wind_on else 0.0
    for i in range(3):
        P[3 + i, 3 + i] += qa
        P[9 + i, 9 + i] += qbg
        P[12 + i, 12 + i] += qba
        P[15 + i, 15 + i] += qw


@njit(cache=True, error_model="numpy")
def _predict(x, P, gyro, accel, p, dt, wind_on, Wm, Wc, gamma, L, X, D, xs, R):
    """The unscented prediction over dt; False when P is not positive definite."""
    if not fw.cholesky_into(L, P, N):
        return False
    fw.sigma_points_into(X, x, L, gamma, N)
    eg, ea = math.exp(-dt / p[P_TAUG]), math.exp(-dt / p[P_TAUA])
    for i in range(NS):
        propagate_sigma(X[i], gyro, accel, p, dt, eg, ea, xs, R)
    fw.ut_mean_into(x, X, Wm, N, NANG)
    fw.ut_cov_into(P, X, x, Wc, N, NANG, D)
    add_process_noise(P, x, p, dt, wind_on, R)
    return True


@njit(cache=True, error_model="numpy")
def measure_sigma(k, s, y_angle, p, R, Wa, z):
    """h(s) of the nonlinear kind k (3 mag, 5 pitot, 6 alpha, 7 beta) into z; the transformed
    pseudo-measurement ``c(s, y_angle)`` for the angle kinds (its target is 0)."""
    fw.euler_rot_into(R, s[0], s[1], s[2])
    if k == 3:
        for i in range(3):
            z[i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]
        return
    for i in range(3):
        Wa[i] = s[3 + i] - s[15 + i]
    for i in range(3):
        Wa[3 + i] = R[0, i] * Wa[0] + R[1, i] * Wa[1] + R[2, i] * Wa[2]
    z[0] = fw.row_into(Wa, k, y_angle, p)


@njit(cache=True, error_model="numpy")
def meas_model(k, s, y_angle, p):
    """h(s) (3,) of any kind (1..7; scalar kinds in [0]), for the tests."""
    z = np.zeros(3)
    if k == 1 or k == 2:
        for i in range(3):
            z[i] = s[(3 if k == 1 else 6) + i]
    elif k == 4:
        z[0] = s[8]
    else:
        measure_sigma(k, s, y_angle, p, np.empty((3, 3)), np.zeros(12), z)
    return z


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, error_model="numpy")
def _loop(t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, p):
    n_in = gyro.shape[0]
    n_ev = t.shape[0]
    X_out, STD, mk, mr, mo, nis, acc_, innov, status = kernel_outputs(kind, n_in, N, 3)
    # weights of the scaled unscented transform (fixedwing.ukf_weights)
    a_, b_, k_ = p[P_UKF_ALPHA], p[P_UKF_BETA], p[P_UKF_KAPPA]
    lam = a_ * a_ * (N + k_) - N
    Wm = np.full(NS, 0.5 / (N + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (N + lam)
    Wc[0] = Wm[0] + 1.0 - a_ * a_ + b_
    gamma = math.sqrt(N + lam)
    x = x0.copy()
    P = np.empty((N, N))
    for i in range(N):
        for j in range(N):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    # work arrays, allocated once
    L = np.zeros((N, N))
    Xs = np.empty((NS, N))
    D = np.empty((NS, N))
    xs = np.empty(19)
    R = np.empty((3, 3))
    Wa = np.zeros(12)
    Z = np.zeros((NS, 3))
    y = np.zeros(3)
    zoff = np.zeros(3)
    Rm = np.zeros((3, 3))
    mang = np.zeros(3, np.bool_)
    idx = np.zeros(3, np.int64)
    uw = (
        np.zeros((NS, 3)),
        np.zeros((NS, N)),
        np.zeros(3),
        np.zeros((3, 3)),
        np.zeros((3, 3)),
        np.zeros((N, 3)),
        np.zeros((N, 3)),
        np.zeros(3),
    )
    has_pitot = p[P_HASPITOT] != 0.0
    vmin, lp_tau, max_step = p[P_VMIN], p[P_LPTAU], p[P_MAXSTEP]
    interp = p[P_INTERP] != 0.0
    est = False
    lp = math.nan
    t_lp = 0.0
    cur = -1
    tc = t[0]
    im = 0
    t_in = np.full(n_in, np.nan)
    for e in range(n_ev):
        if kind[e] == 0:
            t_in[index[e]] = t[e]
    gm = np.empty(3)
    am = np.empty(3)
    for e in range(n_ev):
        dt = t[e] - tc
        ok = True
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for j in range(nsub):
                lam_i = -1.0  # the samples at the sub-step's midpoint, as mekf
                if interp and cur + 1 < n_in and t_in[cur + 1] > t_in[cur]:
                    lam_i = (tc + (j + 0.5) * h - t_in[cur]) / (t_in[cur + 1] - t_in[cur])
                if lam_i > 0.0:
                    lam_i = min(lam_i, 1.0)
                    for i in range(3):
                        gm[i] = gyro[cur, i] + lam_i * (gyro[cur + 1, i] - gyro[cur, i])
                        am[i] = accel[cur, i] + lam_i * (accel[cur + 1, i] - accel[cur, i])
                else:
                    for i in range(3):
                        gm[i], am[i] = gyro[cur, i], accel[cur, i]
                ok = _predict(x, P, gm, am, p, h, est, Wm, Wc, gamma, L, Xs, D, xs, R)
                if not ok:
                    break
        tc = t[e]
        k = kind[e]
        if ok and k == 0:
            cur = index[e]
            if not has_pitot:  # no pitot: the estimated airspeed decides (Section IV)
                s = 0.0
                for i in range(3):
                    s += (x[3 + i] - x[15 + i]) ** 2
                est = math.sqrt(s) > vmin
            for i in range(N):
                X_out[cur, i] = x[i]
                STD[cur, i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
        elif ok:
            r = index[e]
            if k == 5:
                lp = fw.lowpass_airspeed(lp, pitot[r, 1], t[e] - t_lp, lp_tau)
                t_lp = t[e]
                est = lp > vmin
            if k >= 5 and not est:
                continue  # airspeed-related updates only once the flight is established
            src = gvel
            if k == 2:
                src = gpos
            elif k == 3:
                src = mag
            elif k == 4:
                src = baro
            elif k == 5:
                src = pitot
            elif k == 6:
                src = alpha
            elif k == 7:
                src = beta
            nc = src.shape[1] - 1
            for i in range(3):
                y[i] = src[r, 1 + i] if i < nc else 0.0
                zoff[i] = 0.0
                for j in range(3):
                    Rm[i, j] = 0.0
            mk[im], mr[im], mo[im] = k, r, cur + 1
            gate = p[P_GATE + k - 1]
            if k == 1 or k == 2 or k == 4:  # linear: the UKF update is the Kalman update
                m = 3 if k != 4 else 1
                for i in range(m):
                    idx[i] = (3 if k == 1 else 6) + i if k != 4 else 8
                    Rm[i, i] = p[(P_RV if k == 1 else P_RX) + i] ** 2 if k != 4 else p[P_RB] ** 2
                v, a, ok = fw.kf_select_update(x, P, idx, m, y, Rm, gate, innov[im], N, NANG, uw)
            else:
                m = 3 if k == 3 else 1
                ok = fw.cholesky_into(L, P, N)
                if ok:
                    fw.sigma_points_into(Xs, x, L, gamma, N)
                    ya = y[0]
                    for i in range(NS):
                        measure_sigma(k, Xs[i], ya, p, R, Wa, Z[i])
                    if k == 3:
                        for i in range(3):
                            Rm[i, i] = p[P_RM] ** 2
                    elif k == 5:
                        Rm[0, 0] = p[P_RP] ** 2
                    else:
                        # the pseudo-measurement's noise at the mean airspeed (module
                        # docstring): its bias b_n and variance, or the linearised noise
                        measure_sigma(k, x, ya, p, R, Wa, y)
                        u, vv, w = Wa[3], Wa[4], Wa[5]
                        if p[P_BIASCORR] != 0.0:
                            bn, var = fw.angle_noise_moments(k, u, w if k == 6 else vv, p)
                            zoff[0], Rm[0, 0] = bn, var
                        else:
                            sig = p[P_RAL] if k == 6 else p[P_RBE]
                            Rm[0, 0] = (fw.noise_jacobian_w(Wa, k, ya, p) * sig) ** 2
                        y[0] = 0.0
                    v, a, ok = fw.ukf_update(
                        x, P, Xs, Z, m, y, zoff, Rm, mang, Wm, Wc, gate, innov[im], N, NANG, uw
                    )
                else:
                    v, a = math.nan, 0
            nis[im], acc_[im] = v, a
            im += 1
        if not ok or not finite(x, P):
            status[0], status[1], status[2] = 1.0, e, t[e]
            break
    return X_out, STD, mk[:im], mr[:im], mo[:im], nis[:im], acc_[:im], innov[:im], status


@njit(cache=True, error_model="numpy")
def kernel(t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, params):
    """The whole v-UKF loop over the runner's schedule.

    Parameters
    ----------
    t, kind, index : ndarray
        The schedule (s, kind code, row), see :func:`windcli.filters.runner.build_schedule`.
    gyro, accel : ndarray (n, 3)
        IMU samples, rad/s and m/s^2 (specific force, body FRD).
    gvel, gpos, mag, baro, pitot, alpha, beta : ndarray
        Measurement rows ``[t, values...]`` of each kind ((0, 2) when absent).
    x0 : ndarray (18,)
        Initial state. P0 : ndarray (18, 18), its covariance.
    params : ndarray
        :func:`params_array`.

    Returns
    -------
    tuple
        runner.KERNEL_OUTPUTS (X and std in :data:`STATES` order).
    """
    return _loop(
        t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, params
    )


# ----------------------------------------------------------------------------- numpy reference
def step_numpy(x, P, gyro, accel, params, dt, wind_on=True):
    """One unscented prediction in plain numpy (vectorised over the sigma points, dense
    matrices, scipy rotations): the reference of :func:`_predict` for the benchmark.

    Parameters
    ----------
    x : (18,) state, P : (18, 18), gyro (rad/s), accel (m/s^2) : (3,), params : the kernel's
    parameter array, dt : s, wind_on : wind process noise on.

    Returns
    -------
    (x, P) after the step (new arrays).
    """
    p = params
    Wm, Wc, gamma = fw.ukf_weights(N, p[P_UKF_ALPHA], p[P_UKF_BETA], p[P_UKF_KAPPA])
    L = np.linalg.cholesky(P)
    X = np.concatenate([x[None], x + gamma * L.T, x - gamma * L.T])
    X = _np_propagate_sigma(X, gyro, accel, p, dt, "v")
    xm, Pn = _np_ut(X, Wm, Wc)
    sr, cr, tp, cp = math.sin(xm[0]), math.cos(xm[0]), math.tan(xm[1]), math.cos(xm[1])
    Wi = np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])
    Q = np.zeros((N, N))
    Q[0:3, 0:3] = p[P_SG] ** 2 * Wi @ Wi.T
    Q[3:6, 3:6] = p[P_SA] ** 2 * np.eye(3)
    Q[9:12, 9:12] = p[P_SBG] ** 2 * np.eye(3)
    Q[12:15, 12:15] = p[P_SBA] ** 2 * np.eye(3)
    Q[15:18, 15:18] = p[P_SW] ** 2 * np.eye(3) * wind_on
    return xm, Pn + Q * dt


def _np_wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _np_ut(X, Wm, Wc, nang=NANG):
    """Unscented mean and covariance of the rows of X (first nang columns angles)."""
    d0 = X - X[0]
    d0[:, :nang] = _np_wrap(d0[:, :nang])
    xm = X[0] + Wm @ d0
    xm[:nang] = _np_wrap(xm[:nang])
    d = X - xm
    d[:, :nang] = _np_wrap(d[:, :nang])
    return xm, (d * Wc[:, None]).T @ d


def _np_propagate_sigma(X, gyro, accel, p, dt, variant):
    """Every sigma point (rows of X) through the exact held-sample step, numpy + scipy."""
    from scipy.spatial.transform import Rotation

    X = X.copy()
    rot = Rotation.from_euler("ZYX", X[:, [2, 1, 0]])
    Rm = rot.as_matrix()
    wb, ab, w = X[:, 9:12], X[:, 12:15], X[:, 15:18]
    v = X[:, 3:6] if variant == "v" else np.einsum("nij,nj->ni", Rm, X[:, 3:6]) + w
    phi = (gyro - wb) * dt
    f = accel - ab
    th = np.linalg.norm(phi, axis=1)[:, None]
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    c1 = np.where(small, 0.5 - th**2 / 24.0, (1 - np.cos(ths)) / ths**2)
    c2 = np.where(small, 1 / 6.0 - th**2 / 120.0, (ths - np.sin(ths)) / ths**3)
    a = np.cross(phi, f)
    jf = f + c1 * a + c2 * np.cross(phi, a)
    gv = np.array([0.0, 0.0, p[fw.P_GRAV]])
    Rf = np.einsum("nij,nj->ni", Rm, f)
    X[:, 6:9] = X[:, 6:9] + v * dt + 0.5 * (Rf + gv) * dt * dt
    vn = v + np.einsum("nij,nj->ni", Rm, jf) * dt + gv * dt
    X[:, 9:12] = wb * math.exp(-dt / p[P_TAUG])
    X[:, 12:15] = ab * math.exp(-dt / p[P_TAUA])
    rn = rot * Rotation.from_rotvec(phi)
    X[:, [2, 1, 0]] = rn.as_euler("ZYX")
    if variant == "v":
        X[:, 3:6] = vn
    else:
        X[:, 3:6] = np.einsum("nji,nj->ni", rn.as_matrix(), vn - w)
    return X
