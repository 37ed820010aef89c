"""``iekf``: the invariant EKF of paper 001 Section III (eqs. 18-28, Algorithm 1).

State ``X = (x, v_r, R, d, b_w, b_a)``: NED position, air-relative velocity in body axes (FRD),
attitude (Hamilton quaternion, scalar first, body -> NED, kept unit), wind ``d`` (``C = I``,
``A`` from the config, default 0), gyro and accelerometer biases (body).

Model (eq. 3 with windcli's drag sign, ``f_d = d0 - D1 v_r - D2 |v_r| v_r`` opposing ``v_r``;
``omega = gyro - b_w``)::

    x_dot   = R v_r + d
    v_r_dot = v_r x omega + R^T (g e3 - A d) + (-f_c e3 + f_d(v_r)) / m
    R_dot   = R S(omega),  d_dot = A d,  b_w_dot = b_a_dot = 0

The ``- R^T A d`` term is the ``R^T v_w_dot`` of eq. 1 that eq. 3 drops; it vanishes at the
default ``A = 0`` and keeps the invariance (it transforms like ``R^T g``).

Invariant errors (eq. 25, with the rotation error as a rotation vector instead of the
quaternion ``q q_hat^-1``): ``R = exp(S(th)) R_hat``, ``x = x_hat + dx``,
``v_r = v_r_hat + R_hat^T dv``, ``d = d_hat + dd``, ``b = b_hat + R_hat^T db``; error vector
``(dx, dv, th, dd, dbw, dba)`` (18). Linearised error dynamics (derived here; the printed eq. 27
does not follow this state order and carries quaternion half-angle factors), with
``I_v = R_hat v_r_hat``, ``I_w = R_hat omega_hat``, ``J`` the drag Jacobian::

    dx_dot  = dv - S(I_v) th + dd
    dv_dot  = R_hat J R_hat^T / m dv + S(g e3 - A d_hat) th - A dd - S(I_v) dbw
    th_dot  = -dbw
    dd_dot  = A dd
    db_dot  = S(I_w) db                     (both biases)

Measurements, with the invariant innovation ``z = T (y - h(X_hat))`` of eqs. 20-21 (``T`` =
identity for GPS, ``R_hat`` for the body-frame ones) and ``H`` (eq. 28, our order):

* ``gps_pos``: ``y = x``; ``H = [I 0 0 0 0 0]``.
* ``accel``: ``y = (-f_c e3 + f_d(v_r)) / m + b_a`` (eq. 5); ``H = [0 R J R^T/m 0 0 0 I]``.
* ``mag``: unit field direction ``y = R^T b``; ``H = [0 0 S(b) 0 0 0]``.

Noise is rotated to the invariant frame (``R_rot = T R T^T``, ``Q_rot = N Q N^T``, Section
III-B). Update (Algorithm 1, line 14, on the group): ``xi = K z`` then the retraction above.
Joseph form, chi-square gate, NIS recorded. Biases are frozen at the config values by default
(unobservable at hover, Section III-C; the paper pre-calibrates them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from windcli.filters.common import (
    P_A,
    P_G,
    P_MASS,
    _interp,
    drag_force,
    drag_jacobian,
    fill_model_params,
    gate_threshold,
    gps_ned,
    inv3,
    thrust_input,
)
from windcli.filters.runner import FilterError, Prepared
from windcli.models.thrust import G, PolynomialThrust  # noqa: F401 (G: the model's gravity)

NAME = "iekf"
DESCRIPTION = "invariant EKF of paper 001 (Section III): gyro + thrust model in, GPS/accel/mag"
NEEDS = ("imu", "gps", "mag")
INPUTS = ("gyro", "thrust")
MEASUREMENTS = ("gps_pos", "accel", "mag")
MEAS_DIMS = (3, 3, 3)
STATES = (
    ("pos_n", "pos_e", "pos_d", "vr_x", "vr_y", "vr_z", "roll", "pitch", "yaw")
    + ("wind_n", "wind_e", "wind_d", "gyro_bias_x", "gyro_bias_y", "gyro_bias_z")
    + ("accel_bias_x", "accel_bias_y", "accel_bias_z")
)
STATE_UNITS = (
    ("m",) * 3 + ("m/s",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3 + ("m/s^2",) * 3
)
NX = 19  # internal state: x, v_r, q (4), d, b_w, b_a
NE = 18  # error state

P_QPOS, P_QVEL, P_QGYRO, P_QWIND, P_QBW, P_QBA = 32, 33, 34, 35, 36, 37
P_RPOS, P_RACC, P_RMAG = 38, 41, 44
P_GATE, P_B, P_MAXSTEP = 47, 50, 53
N_PARAMS = 54


@dataclass
class Config:
    """IEKF settings. P0 as paper 001 Section IV-E (1^2 on position, velocity, wind); the noise
    levels are windcli's (the paper gives none), set for the simulator's sensors.

    Attributes
    ----------
    q_pos : float
        Position process noise, m/sqrt(s).
    q_vel : float
        Force-model error (thrust, drag, turbulence) on v_r, m/s^2/sqrt(s).
    q_gyro : float
        Gyro white noise, rad/s/sqrt(Hz) -> rad/sqrt(s).
    q_wind : float
        Wind random walk, m/s/sqrt(s).
    q_gyro_bias, q_accel_bias : float
        Bias random walks (used only when the biases are estimated).
    gps_pos_std : tuple
        GPS position noise N, E, D, m.
    accel_std : tuple
        Accelerometer measurement noise incl. model error, body x, y, z, m/s^2.
    mag_std : float
        Noise of the unit field direction (rad).
    accel_every : int
        Use every n-th IMU sample as an accelerometer measurement (1 = the IMU rate).
    use_mag : bool
        Update on the magnetometer.
    mag_reference : tuple or None
        NED field (any units, only the direction is used); None = first mag sample rotated by
        the initial attitude.
    freeze_biases : bool
        Keep the biases at ``gyro_bias``/``accel_bias`` (no covariance); default True (hover).
    gyro_bias, accel_bias : tuple
        Initial (or frozen) biases, body.
    p0_std : tuple
        Initial std of position, v_r, attitude (rad), wind, gyro bias, accel bias.
    wind0 : tuple
        Initial wind (N, E, D), m/s.
    A : tuple
        Wind dynamics matrix (3x3 row-major, 1/s).
    gate_probability : float
        Reject an update whose NIS exceeds the chi-square(3) quantile of ``1 - p`` (0: no gate).
    max_step : float
        Longest propagation step, s.
    """

    q_pos: float = 0.02
    q_vel: float = 0.3
    q_gyro: float = 0.005
    q_wind: float = 0.3
    q_gyro_bias: float = 1e-4
    q_accel_bias: float = 1e-3
    gps_pos_std: tuple[float, float, float] = (0.15, 0.15, 0.3)
    accel_std: tuple[float, float, float] = (0.3, 0.3, 0.3)
    mag_std: float = 0.01
    accel_every: int = 1
    use_mag: bool = True
    mag_reference: tuple[float, float, float] | None = None
    freeze_biases: bool = True
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    p0_std: tuple[float, ...] = (1.0, 1.0, 0.05, 1.0, 0.01, 0.1)
    wind0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    A: tuple[float, ...] = (0.0,) * 9
    gate_probability: float = 1e-6
    max_step: float = 0.05


def needs(calibration) -> tuple[str, ...]:
    """imu, gps, mag; motors + battery for the polynomial thrust, attitude for the projection."""
    if isinstance(calibration.thrust, PolynomialThrust):
        return NEEDS + ("motors", "battery")
    return NEEDS + ("attitude",)


# ----------------------------------------------------------------------------- numpy helpers
def skew(a) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rotvec_to_rotmat(th) -> np.ndarray:
    """exp(S(th)) (Rodrigues)."""
    th = np.asarray(th, dtype=np.float64)
    a = float(np.linalg.norm(th))
    K = skew(th)
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(a) / a * K + (1 - math.cos(a)) / a**2 * K @ K


def rotmat_to_rotvec(R) -> np.ndarray:
    c = max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))
    a = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return w if a < 1e-12 else w * a / math.sin(a)


def _triad(acc, mag) -> np.ndarray:
    """Body->NED rotation from a specific force (~ -g R^T e3) and a field direction."""
    down = -np.asarray(acc, dtype=np.float64)
    down /= np.linalg.norm(down)
    m = np.asarray(mag, dtype=np.float64)
    east = np.cross(down, m)
    east /= np.linalg.norm(east)
    north = np.cross(east, down)
    return np.stack([north, east, down])  # rows: N, E, D in body axes -> R (body -> NED)


def _rot_to_quat(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


# ----------------------------------------------------------------------------- prepare
def params_array(calibration, config: Config, b_ref=(0.0, 0.0, 1.0)) -> np.ndarray:
    p = np.zeros(N_PARAMS)
    fill_model_params(p, calibration, config.A)
    p[P_QPOS], p[P_QVEL], p[P_QGYRO], p[P_QWIND] = (
        config.q_pos,
        config.q_vel,
        config.q_gyro,
        config.q_wind,
    )
    if not config.freeze_biases:
        p[P_QBW], p[P_QBA] = config.q_gyro_bias, config.q_accel_bias
    p[P_RPOS : P_RPOS + 3] = config.gps_pos_std
    p[P_RACC : P_RACC + 3] = config.accel_std
    p[P_RMAG : P_RMAG + 3] = config.mag_std
    p[P_GATE : P_GATE + 3] = gate_threshold(config.gate_probability)
    b = np.asarray(b_ref, dtype=np.float64)
    p[P_B : P_B + 3] = b / np.linalg.norm(b)
    p[P_MAXSTEP] = config.max_step
    return p


def prepare(flight, calibration, config: Config) -> Prepared:
    """Gyro + model thrust at the IMU times; GPS, accel, mag measurements; x0, P0, params."""
    imu = flight["imu"]
    t = np.asarray(imu.t, dtype=np.float64)
    gyro = np.stack([imu[f"gyro_{a}"] for a in "xyz"], -1).astype(np.float64)
    acc = np.stack([imu[f"accel_{a}"] for a in "xyz"], -1).astype(np.float64)
    roll = pitch = yaw = None
    if "attitude" in flight:
        att = flight["attitude"]
        roll, pitch = _interp(att.t, att["roll"], t), _interp(att.t, att["pitch"], t)
        yaw = _interp(att.t, np.unwrap(np.asarray(att["yaw"], dtype=np.float64)), t)
    elif not isinstance(calibration.thrust, PolynomialThrust):
        raise FilterError("projection thrust needs the attitude stream (roll, pitch)")
    fc = thrust_input(flight, calibration, t, roll, pitch)
    ok = np.all(np.isfinite(gyro), axis=1) & np.isfinite(fc)
    dropped = {"input": int(np.count_nonzero(~ok))}
    t, gyro, fc, acc = t[ok], gyro[ok], fc[ok], acc[ok]
    if roll is not None:
        roll, pitch, yaw = roll[ok], pitch[ok], yaw[ok]
    meas = {}
    tg, pos = gps_ned(flight)
    mp = np.column_stack([tg, pos])
    okm = np.all(np.isfinite(mp), axis=1)
    dropped["gps_pos"] = int(np.count_nonzero(~okm))
    meas["gps_pos"] = mp[okm]
    ma = np.column_stack([t, acc])[:: max(1, int(config.accel_every))]
    okm = np.all(np.isfinite(ma), axis=1)
    dropped["accel"] = int(np.count_nonzero(~okm))
    meas["accel"] = ma[okm]
    mg = flight["mag"]
    mm = np.column_stack([mg.t] + [mg[f"mag_{a}"] for a in "xyz"]).astype(np.float64)
    okm = np.all(np.isfinite(mm), axis=1) & (np.linalg.norm(mm[:, 1:], axis=1) > 0)
    dropped["mag"] = int(np.count_nonzero(~okm))
    mm = mm[okm]
    if len(mm) == 0:
        raise FilterError("the mag stream has no finite sample")
    mm[:, 1:] /= np.linalg.norm(mm[:, 1:], axis=1, keepdims=True)
    if config.use_mag:
        meas["mag"] = mm
    gps = flight["gps"]
    info = {
        "dropped": dropped,
        "derived": {"thrust": fc},
        "imu_acc": np.column_stack([t, acc]),
        "mag_dir": mm,
        "att": None if roll is None else np.column_stack([t, roll, pitch, yaw]),
        "gps_v": np.column_stack([gps.t] + [gps[f"vel_{a}"] for a in "ned"]).astype(np.float64)
        if all(f"vel_{a}" in gps for a in "ned")
        else None,
    }
    prep = Prepared(
        {"t": t, "gyro": gyro, "thrust": fc}, meas, np.zeros(NX), np.eye(NE), np.zeros(N_PARAMS)
    )
    prep.info = info
    prep.info["calibration"], prep.info["config"] = calibration, config
    prep.x0 = initial_state(prep, float(t[0]), config)
    return prep


def _interp_rows(a, t0):
    return np.array([np.interp(t0, a[:, 0], a[:, 1 + j]) for j in range(a.shape[1] - 1)])


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """x0 at the first event (sets P0 and params too): GPS position and velocity, attitude from
    the attitude stream (else accel + mag TRIAD), v_r = R^T (v - wind0), the mag reference."""
    from windcli.geometry import euler_to_quat

    info = prep.info
    mdir = _interp_rows(info["mag_dir"], t0)
    if info["att"] is not None:
        r, p_, y = _interp_rows(info["att"], t0)
        q = np.asarray(euler_to_quat(r, p_, y), dtype=np.float64)
    else:
        a = info["imu_acc"]
        w = (a[:, 0] >= t0) & (a[:, 0] <= t0 + 1.0)
        acc = a[w, 1:].mean(axis=0) if w.any() else _interp_rows(a, t0)
        q = _rot_to_quat(_triad(acc, mdir))
    q /= np.linalg.norm(q)
    from windcli.geometry import quat_to_rotmat

    R = np.asarray(quat_to_rotmat(q), dtype=np.float64).reshape(3, 3)
    v = np.zeros(3) if info["gps_v"] is None else _interp_rows(info["gps_v"], t0)
    if not np.all(np.isfinite(v)):
        v = np.zeros(3)
    x0 = np.zeros(NX)
    x0[0:3] = _interp_rows(prep.measurements["gps_pos"], t0)
    x0[3:6] = R.T @ (v - np.asarray(config.wind0, dtype=np.float64))
    x0[6:10] = q
    x0[10:13] = config.wind0
    x0[13:16] = config.gyro_bias
    x0[16:19] = config.accel_bias
    b = R @ mdir if config.mag_reference is None else np.asarray(config.mag_reference, float)
    prep.params = params_array(info["calibration"], config, b)
    s = np.repeat(np.asarray(config.p0_std, dtype=np.float64) ** 2, 3)
    if config.freeze_biases:
        s[12:18] = 0.0
    prep.P0 = np.diag(s)
    return x0


# ----------------------------------------------------------------------------- numba model
@njit(cache=True, error_model="numpy")
def quat_rot(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@njit(cache=True, error_model="numpy")
def quat_mul(a, b):
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit(cache=True, error_model="numpy")
def quat_exp(th):
    """Unit quaternion of the rotation vector th."""
    a = math.sqrt(th[0] ** 2 + th[1] ** 2 + th[2] ** 2)
    q = np.empty(4)
    q[0] = math.cos(0.5 * a)
    s = 0.5 if a < 1e-12 else math.sin(0.5 * a) / a
    for i in range(3):
        q[1 + i] = s * th[i]
    return q


@njit(cache=True, error_model="numpy")
def derivatives(xs, gyro, fc, p):
    """(x_dot, v_r_dot, omega body, d_dot) of the nonlinear model at state xs (19)."""
    R = quat_rot(xs[6:10])
    m, g = p[P_MASS], p[P_G]
    w = np.empty(3)
    for i in range(3):
        w[i] = gyro[i] - xs[13 + i]
    vr = xs[3:6]
    fd = drag_force(vr, p)
    fd[2] -= fc
    Ad = np.zeros(3)
    for i in range(3):
        for j in range(3):
            Ad[i] += p[P_A + 3 * i + j] * xs[10 + j]
    gA = -Ad
    gA[2] += g
    xd = np.empty(3)
    vd = np.empty(3)
    cr = np.empty(3)  # v_r x omega
    cr[0] = vr[1] * w[2] - vr[2] * w[1]
    cr[1] = vr[2] * w[0] - vr[0] * w[2]
    cr[2] = vr[0] * w[1] - vr[1] * w[0]
    for i in range(3):
        xd[i] = R[i, 0] * vr[0] + R[i, 1] * vr[1] + R[i, 2] * vr[2] + xs[10 + i]
        vd[i] = cr[i] + R[0, i] * gA[0] + R[1, i] * gA[1] + R[2, i] * gA[2] + fd[i] / m
    return xd, vd, w, Ad


@njit(cache=True, error_model="numpy")
def _rjrt(R, J):
    """R J R^T (3 x 3), explicit loops (no BLAS call for a 3 x 3)."""
    T = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            T[i, j] = R[i, 0] * J[0, j] + R[i, 1] * J[1, j] + R[i, 2] * J[2, j]
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = T[i, 0] * R[j, 0] + T[i, 1] * R[j, 1] + T[i, 2] * R[j, 2]
    return M


@njit(cache=True, error_model="numpy")
def _skew_into(F, r0, c0, u0, u1, u2):
    """F[r0:r0+3, c0:c0+3] = S(u)."""
    F[r0, c0], F[r0 + 1, c0 + 1], F[r0 + 2, c0 + 2] = 0.0, 0.0, 0.0
    F[r0, c0 + 1], F[r0, c0 + 2] = -u2, u1
    F[r0 + 1, c0], F[r0 + 1, c0 + 2] = u2, -u0
    F[r0 + 2, c0], F[r0 + 2, c0 + 1] = -u1, u0


@njit(cache=True, error_model="numpy")
def _jacobian_into(F, xs, gyro, p):
    """Write the structurally non-zero entries of the error-dynamics matrix into F (18 x 18);
    the other entries are left untouched (the caller zeroes F once). Scalars, no temporaries
    beyond R and the drag Jacobian."""
    R = quat_rot(xs[6:10])
    m, g = p[P_MASS], p[P_G]
    vr = xs[3:6]
    w0, w1, w2 = gyro[0] - xs[13], gyro[1] - xs[14], gyro[2] - xs[15]
    v0 = R[0, 0] * vr[0] + R[0, 1] * vr[1] + R[0, 2] * vr[2]
    v1 = R[1, 0] * vr[0] + R[1, 1] * vr[1] + R[1, 2] * vr[2]
    v2 = R[2, 0] * vr[0] + R[2, 1] * vr[1] + R[2, 2] * vr[2]
    i0 = R[0, 0] * w0 + R[0, 1] * w1 + R[0, 2] * w2
    i1 = R[1, 0] * w0 + R[1, 1] * w1 + R[1, 2] * w2
    i2 = R[2, 0] * w0 + R[2, 1] * w1 + R[2, 2] * w2
    J = drag_jacobian(vr, p)
    for i in range(3):
        # row i of R J, then (R J R^T)[i, j]
        t0 = R[i, 0] * J[0, 0] + R[i, 1] * J[1, 0] + R[i, 2] * J[2, 0]
        t1 = R[i, 0] * J[0, 1] + R[i, 1] * J[1, 1] + R[i, 2] * J[2, 1]
        t2 = R[i, 0] * J[0, 2] + R[i, 1] * J[1, 2] + R[i, 2] * J[2, 2]
        F[i, 3 + i] = 1.0
        F[i, 9 + i] = 1.0
        F[6 + i, 12 + i] = -1.0
        for j in range(3):
            a = p[P_A + 3 * i + j]
            F[3 + i, 3 + j] = (t0 * R[j, 0] + t1 * R[j, 1] + t2 * R[j, 2]) / m
            F[3 + i, 9 + j] = -a
            F[9 + i, 9 + j] = a
    g0, g1, g2 = 0.0, 0.0, g
    for j in range(3):
        g0 -= p[P_A + j] * xs[10 + j]
        g1 -= p[P_A + 3 + j] * xs[10 + j]
        g2 -= p[P_A + 6 + j] * xs[10 + j]
    # F[x, th] = -S(I_v), F[v, th] = S(g e3 - A d), F[v, bw] = -S(I_v), F[b, b] = S(I_w)
    _skew_into(F, 0, 6, -v0, -v1, -v2)
    _skew_into(F, 3, 6, g0, g1, g2)
    _skew_into(F, 3, 12, -v0, -v1, -v2)
    _skew_into(F, 12, 12, i0, i1, i2)
    _skew_into(F, 15, 15, i0, i1, i2)


@njit(cache=True, error_model="numpy")
def error_jacobian(xs, gyro, fc, p):
    """A (18 x 18) of the linearised invariant error dynamics (module docstring)."""
    F = np.zeros((NE, NE))
    _jacobian_into(F, xs, gyro, p)
    return F


@njit(cache=True, error_model="numpy")
def meas_model(k, xs, fc, p):
    """h(X) of kind k (1 gps_pos, 2 accel, 3 mag unit direction)."""
    y = np.empty(3)
    if k == 1:
        y[:] = xs[0:3]
    elif k == 2:
        fd = drag_force(xs[3:6], p)
        fd[2] -= fc
        for i in range(3):
            y[i] = fd[i] / p[P_MASS] + xs[16 + i]
    else:
        R = quat_rot(xs[6:10])
        for i in range(3):
            y[i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]
    return y


@njit(cache=True, error_model="numpy")
def meas_jacobian(k, xs, fc, p):
    """H (3 x 18) of the invariant innovation z = T (y - h(X_hat)) of kind k."""
    H = np.zeros((3, NE))
    if k == 1:
        for i in range(3):
            H[i, i] = 1.0
    elif k == 2:
        R = quat_rot(xs[6:10])
        M = _rjrt(R, drag_jacobian(xs[3:6], p))
        for i in range(3):
            H[i, 15 + i] = 1.0
            for j in range(3):
                H[i, 3 + j] = M[i, j] / p[P_MASS]
    else:
        b = p[P_B : P_B + 3]
        H[0, 7], H[0, 8] = -b[2], b[1]
        H[1, 6], H[1, 8] = b[2], -b[0]
        H[2, 6], H[2, 7] = -b[1], b[0]
    return H


@njit(cache=True, error_model="numpy")
def retract(xs, xi):
    """X_hat (+) xi: the inverse of the invariant error (used by the update)."""
    R = quat_rot(xs[6:10])
    out = xs.copy()
    for i in range(3):
        out[i] += xi[i]
        out[10 + i] += xi[9 + i]
        for j in range(3):
            out[3 + i] += R[j, i] * xi[3 + j]
            out[13 + i] += R[j, i] * xi[12 + j]
            out[16 + i] += R[j, i] * xi[15 + j]
    q = quat_mul(quat_exp(xi[6:9]), xs[6:10])
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    for i in range(4):
        out[6 + i] = q[i] / n
    return out


@njit(cache=True, error_model="numpy")
def _sparse_rows(F, ne, nzc, nnz):
    """Column indices of the non-zero entries of each row of F[:ne, :ne] (skipping exact zeros
    changes no sum: the covariance is finite)."""
    for i in range(ne):
        c = 0
        for j in range(ne):
            if F[i, j] != 0.0:
                nzc[i, c] = j
                c += 1
        nnz[i] = c


@njit(cache=True, error_model="numpy")
def _propagate(xs, P, gyro, fc, p, dt, frozen, F, Y, Pn, nzc, nnz):
    """One Euler step of the state and P <- Phi P Phi^T + Q_rot dt, Phi = I + F dt.

    F, Y, Pn (18 x 18), nzc (18 x 18 int), nnz (18 int) are work arrays; F holds zeros off the
    structural pattern of the error dynamics (the kernel zeroes it once). Phi P Phi^T is formed
    row by row over the non-zero entries of F only (F is block sparse: 2-5 per row)."""
    _jacobian_into(F, xs, gyro, p)
    xd, vd, w, Ad = derivatives(xs, gyro, fc, p)
    R = quat_rot(xs[6:10])
    Iv = np.empty(3)
    for i in range(3):
        Iv[i] = R[i, 0] * xs[3] + R[i, 1] * xs[4] + R[i, 2] * xs[5]
    for i in range(3):
        xs[i] += xd[i] * dt
        xs[3 + i] += vd[i] * dt
        xs[10 + i] += Ad[i] * dt
    dth = np.empty(3)
    for i in range(3):
        dth[i] = w[i] * dt
    q = quat_mul(xs[6:10], quat_exp(dth))
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    for i in range(4):
        xs[6 + i] = q[i] / n
    ne = 12 if frozen else NE
    _sparse_rows(F, ne, nzc, nnz)
    # Y = Phi P (row i: P[i] + dt sum_j F[i, j] P[j])
    for i in range(ne):
        for k in range(ne):
            Y[i, k] = P[i, k]
        for c in range(nnz[i]):
            j = nzc[i, c]
            a = F[i, j] * dt
            for k in range(ne):
                Y[i, k] += a * P[j, k]
    # Pn = Y Phi^T = Phi Y^T (row i: Y^T[i] + dt sum_j F[i, j] Y^T[j]); Y^T kept in Pn first
    for i in range(ne):
        for k in range(ne):
            Pn[i, k] = Y[k, i]
    for i in range(ne):
        for k in range(ne):
            Y[i, k] = Pn[i, k]  # Y <- Y^T
    for i in range(ne):
        for c in range(nnz[i]):
            j = nzc[i, c]
            a = F[i, j] * dt
            for k in range(ne):
                Pn[i, k] += a * Y[j, k]
    qp, qv, qg, qw = (
        p[P_QPOS] ** 2 * dt,
        p[P_QVEL] ** 2 * dt,
        p[P_QGYRO] ** 2 * dt,
        p[P_QWIND] ** 2 * dt,
    )
    # N Q N^T: gyro noise enters th_dot = -R w_g and dv_dot = -S(I_v) R w_g (module docstring)
    S = np.empty((3, 3))
    S[0, 0], S[1, 1], S[2, 2] = 0.0, 0.0, 0.0
    S[0, 1], S[0, 2], S[1, 2] = -Iv[2], Iv[1], -Iv[0]
    S[1, 0], S[2, 0], S[2, 1] = Iv[2], -Iv[1], Iv[0]
    for i in range(3):
        Pn[i, i] += qp
        Pn[3 + i, 3 + i] += qv
        Pn[6 + i, 6 + i] += qg
        Pn[9 + i, 9 + i] += qw
        for j in range(3):
            ss = S[i, 0] * S[j, 0] + S[i, 1] * S[j, 1] + S[i, 2] * S[j, 2]
            Pn[3 + i, 3 + j] += qg * ss
            Pn[3 + i, 6 + j] += qg * S[i, j]
            Pn[6 + j, 3 + i] += qg * S[i, j]
    if not frozen:
        for i in range(3):
            Pn[12 + i, 12 + i] += p[P_QBW] ** 2 * dt
            Pn[15 + i, 15 + i] += p[P_QBA] ** 2 * dt
    for i in range(ne):
        for j in range(i, ne):
            s = 0.5 * (Pn[i, j] + Pn[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True, error_model="numpy")
def _update(xs, P, k, y, fc, p, gate, innov_out, frozen, Y, Pn, U, hc, hn):
    """Invariant update of kind k with measurement y; Joseph form. (nis, accepted, ok).

    Y, Pn (18 x 18), U (18 x 15), hc (>= 3 x 18 int), hn (>= 3 int) are work arrays. H has at
    most 6 non-zeros per row on the active block, so
    (I - K H) P (I - K H)^T is formed as Y = P - K (H P), then Y - (Y H^T) K^T (same product,
    no dense ne x ne matrix product)."""
    R = quat_rot(xs[6:10])
    yh = meas_model(k, xs, fc, p)
    H = meas_jacobian(k, xs, fc, p)
    o = P_RPOS if k == 1 else (P_RACC if k == 2 else P_RMAG)
    z = np.empty(3)
    Rm = np.zeros((3, 3))
    if k == 1:
        for i in range(3):
            z[i] = y[i] - yh[i]
            Rm[i, i] = p[o + i] ** 2
    else:  # T = R_hat; R_rot = R_hat diag(r^2) R_hat^T
        for i in range(3):
            z[i] = 0.0
            for j in range(3):
                z[i] += R[i, j] * (y[j] - yh[j])
                s = 0.0
                for l in range(3):
                    s += R[i, l] * p[o + l] ** 2 * R[j, l]
                Rm[i, j] = s
    for i in range(3):
        innov_out[i] = z[i]
    ne = 12 if frozen else NE
    # non-zero columns of H on the active block
    for j in range(3):
        hn[j] = 0
        for l in range(ne):
            if H[j, l] != 0.0:
                hc[j, hn[j]] = l
                hn[j] += 1
    PHt = U[:ne, 0:3]
    for i in range(ne):
        for j in range(3):
            s = 0.0
            for c in range(hn[j]):
                l = hc[j, c]
                s += P[i, l] * H[j, l]
            PHt[i, j] = s
    S = Rm.copy()
    for i in range(3):
        for j in range(3):
            s = 0.0
            for c in range(hn[i]):
                l = hc[i, c]
                s += H[i, l] * PHt[l, j]
            S[i, j] += s
    Si, det = inv3(S)
    if not (det > 0.0) or not np.isfinite(det):
        return math.nan, 0, False
    nis = 0.0
    for i in range(3):
        for j in range(3):
            nis += z[i] * Si[i, j] * z[j]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    K = U[:ne, 3:6]
    for i in range(ne):
        for j in range(3):
            K[i, j] = PHt[i, 0] * Si[0, j] + PHt[i, 1] * Si[1, j] + PHt[i, 2] * Si[2, j]
    xi = np.zeros(NE)
    for i in range(ne):
        for j in range(3):
            xi[i] += K[i, j] * z[j]
    xn = retract(xs, xi)
    for i in range(NX):
        xs[i] = xn[i]
    # HP = H P (3 x ne), Y = (I - K H) P = P - K HP
    HP = U[:ne, 12:15]  # (H P)^T
    for m in range(ne):
        for j in range(3):
            s = 0.0
            for c in range(hn[j]):
                l = hc[j, c]
                s += H[j, l] * P[l, m]
            HP[m, j] = s
    for i in range(ne):
        for m in range(ne):
            Y[i, m] = P[i, m] - (K[i, 0] * HP[m, 0] + K[i, 1] * HP[m, 1] + K[i, 2] * HP[m, 2])
    # Pn = Y (I - K H)^T + K Rm K^T = Y - (Y H^T) K^T + (K Rm) K^T
    YH = U[:ne, 6:9]
    KR = U[:ne, 9:12]
    for i in range(ne):
        for j in range(3):
            s = 0.0
            for c in range(hn[j]):
                l = hc[j, c]
                s += Y[i, l] * H[j, l]
            YH[i, j] = s
            KR[i, j] = K[i, 0] * Rm[0, j] + K[i, 1] * Rm[1, j] + K[i, 2] * Rm[2, j]
    for i in range(ne):
        for m in range(ne):
            s = 0.0
            for j in range(3):
                s += (KR[i, j] - YH[i, j]) * K[m, j]
            Pn[i, m] = Y[i, m] + s
    for i in range(ne):
        for j in range(i, ne):
            s = 0.5 * (Pn[i, j] + Pn[j, i])
            P[i, j] = s
            P[j, i] = s
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def _finite(xs, P):
    for i in range(NX):
        if not np.isfinite(xs[i]):
            return False
    for i in range(NE):
        if not np.isfinite(P[i, i]) or P[i, i] < 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _record(xs, P, Xo, So):
    for i in range(6):
        Xo[i] = xs[i]
    q = xs[6:10]
    Xo[6] = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    Xo[7] = math.asin(max(-1.0, min(1.0, 2 * (q[0] * q[2] - q[3] * q[1]))))
    Xo[8] = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    for i in range(9):
        Xo[9 + i] = xs[10 + i]
    R = quat_rot(q)
    for i in range(NE):
        So[i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
    # v_r and biases: errors are NED-rotated (dv = R_hat dv_r): std of R^T dv, diag only
    for blk in (3, 12, 15):
        for i in range(3):
            s = 0.0
            for a in range(3):
                for b in range(3):
                    s += R[a, i] * P[blk + a, blk + b] * R[b, i]
            So[blk + i] = math.sqrt(s) if s >= 0.0 else math.nan


@njit(cache=True, error_model="numpy")
def kernel(t, kind, index, gyro, thrust, pos, acc, mag, x0, P0, params):
    """The whole IEKF loop over the schedule; returns runner.KERNEL_OUTPUTS.

    Attitude std columns are those of the NED rotation error about N, E, D (rad)."""
    n_in = gyro.shape[0]
    n_ev = t.shape[0]
    X = np.full((n_in, NE), np.nan)
    STD = np.full((n_in, NE), np.nan)
    n_m = 0
    for e in range(n_ev):
        if kind[e] != 0:
            n_m += 1
    mk = np.zeros(n_m, np.int8)
    mr = np.zeros(n_m, np.int64)
    mo = np.zeros(n_m, np.int64)
    nis = np.full(n_m, np.nan)
    acc_ = np.zeros(n_m, np.int8)
    innov = np.full((n_m, 3), np.nan)
    status = np.zeros(3)
    xs = x0.copy()
    P = np.zeros((NE, NE))
    frozen = True
    for i in range(NE):
        for j in range(NE):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    for i in range(12, NE):
        if P[i, i] != 0.0:
            frozen = False
    if params[P_QBW] > 0.0 or params[P_QBA] > 0.0:
        frozen = False
    max_step = params[P_MAXSTEP]
    cur = -1
    tc = t[0]
    im = 0
    y = np.empty(3)
    # work arrays of _propagate / _update, allocated once (F zero off its structural pattern)
    Fw = np.zeros((NE, NE))
    Yw = np.empty((NE, NE))
    Pw = np.empty((NE, NE))
    Uw = np.empty((NE, 15))
    nzc = np.empty((NE, NE), np.int64)
    nnz = np.empty(NE, np.int64)
    for e in range(n_ev):
        dt = t[e] - tc
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for _ in range(nsub):
                _propagate(xs, P, gyro[cur], thrust[cur], params, h, frozen, Fw, Yw, Pw, nzc, nnz)
        tc = t[e]
        k = kind[e]
        ok = True
        if k == 0:
            cur = index[e]
            _record(xs, P, X[cur], STD[cur])
        else:
            r = index[e]
            mk[im], mr[im], mo[im] = k, r, cur + 1
            src = pos if k == 1 else (acc if k == 2 else mag)
            for i in range(3):
                y[i] = src[r, 1 + i]
            fc = thrust[cur] if cur >= 0 else thrust[0]
            gate = params[P_GATE + k - 1]
            v, a, ok = _update(
                xs, P, k, y, fc, params, gate, innov[im], frozen, Yw, Pw, Uw, nzc, nnz
            )
            nis[im], acc_[im] = v, a
            im += 1
        if not ok or not _finite(xs, P):
            status[0], status[1], status[2] = 1.0, e, t[e]
            return X, STD, mk[:im], mr[:im], mo[:im], nis[:im], acc_[:im], innov[:im], status
    return X, STD, mk, mr, mo, nis, acc_, innov, status
