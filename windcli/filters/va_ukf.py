"""``va-ukf``: the va-UKF baseline of paper 000 Section V (i): an unscented Kalman filter on
Euler angles with the **airspeed** (body frame) in the state instead of the ground speed, and
the raw measurements of eq. 8 (like Rhudy et al., paper 000's ref. 17).

State (18, the order of :data:`STATES`)::

    s = [roll, pitch, yaw (ZYX Euler, body FRD -> NED), v_a (body), x (NED), w_b, a_b, w]

the ground speed being implicit through the wind triangle (eq. 19), ``v = R v_a + w``. Same
model (eqs. 1-6), same noise (Table 2), same measurement streams, dead-sensor and NaN
handling, flight establishment, initial prior and gate as :mod:`windcli.filters.mekf` and
:mod:`windcli.filters.v_ukf` (:mod:`windcli.filters.fixedwing`).

Propagation: each sigma point's ground speed ``R v_a + w`` is integrated exactly for the held
IMU sample as in v-UKF (:func:`windcli.filters.fixedwing.propagate_state`) and turned back
into ``v_a+ = R+^T (v+ - w)``. Process noise ``G Q G^T dt`` at the mean (noise order of eq.
7): ``v_a = R^T (v - w)`` gives ``d v_a / dt = -(omega - w_b) x v_a + (a - a_b) + R^T g e3 -
R^T n_w``, so ``G`` has ``W^-1`` (Euler rows) and ``S(v_a)`` (v_a rows) on the gyro noise,
``I`` on the accelerometer noise, ``-R^T`` on the wind noise in the v_a rows and ``I`` in the
wind rows: the airspeed and the wind errors are correlated by the process itself.

Discretisation (``Config.ukf_scheme``) as :mod:`windcli.filters.v_ukf`: ``"interval"`` (the
default: the points drawn after each measurement update and held through the IMU samples up
to the next one, the process noise of the interval added at its end, the nonlinear sub-state
(angles, w_b) first in the square root: only 13 points integrated, the other 24 as linear
deviations, here mapped ``d v_a = R^T (d v - d w)``) or ``"sample"`` (the earlier
implementation, bit for bit: re-drawn at every IMU sample, all 37 points).

Measurements (eq. 8, raw):

* ``gps_vel`` ``y = R v_a + w`` (eq. 20: nonlinear here, unscented), ``mag`` ``y = R^T b``
  (eq. 13): unscented;
* ``gps_pos`` ``y = x`` (eq. 12), ``baro`` ``y = x_d`` (eq. 14), ``pitot`` ``y = u_a`` (eq. 15:
  linear here): the Kalman update, which the UKF equals for a linear measurement;
* ``alpha`` ``y = atan2(w_a, u_a)`` (eq. 9) and ``beta`` ``y = asin(v_a / sqrt(u_a^2 +
  v_a^2))`` (eq. 10) with additive vane noise (eqs. 16-17): unscented, innovations wrapped.
  ``Config.beta_form`` and ``bias_correction`` (the transformed measurements') do not apply.

With ``"interval"`` the unscented updates use the split transform of v-ukf
(:data:`UPD_PERM`: the angles, v_a and w for ``gps_vel``, the angles for ``mag``, v_a alone
for the vane angles: 19, 7 and 7 points instead of 37); the linear ones drop the Joseph form
(the same for the optimal gain, to rounding). The air data of one instant (pitot, alpha, beta,
all functions of v_a alone) are one update of up to three rows on v_a's 7 points
(:func:`update_air`; each row gated and reported as its own kind, as in
:func:`windcli.filters.v_ukf.update_air`): the pitot is linear, so its part is its Kalman update;
the vanes differ from two sequential updates at the transform's order only.

Without a pitot the flight counts as established when ``|v_a|`` exceeds ``airspeed_min``.
The ground speed is not an output column (``vr_x/y/z`` are the body airspeed); paper 000's
Table 3 also leaves the va-UKF's v blank.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from windcli.filters import fixedwing as fw
from windcli.filters import unscented as us
from windcli.filters import v_ukf
from windcli.filters.common import finite, kernel_outputs, quat_rot_into
from windcli.filters.fixedwing import (
    INPUTS,
    MEAS_DIMS,
    MEASUREMENTS,
    NEEDS,
    P_B,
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
    P_VMIN,
)
from windcli.filters.runner import KERNEL_OUTPUTS, Prepared
from windcli.filters.v_ukf import (
    HQ,
    NANG,
    NS,
    P_UKF_ALPHA,
    P_UKF_BETA,
    P_UKF_HOLD,
    P_UKF_KAPPA,
    P_UKF_SCHEME,
    N,
    hold_draw,
    hold_moments,
    hold_step,
    hold_work,
)

__all__ = ["INPUTS", "KERNEL_OUTPUTS", "MEASUREMENTS", "MEAS_DIMS", "NEEDS"]

NAME = "va-ukf"
VEHICLE = "fixedwing"
DESCRIPTION = (
    "va-UKF baseline of paper 000 (like Rhudy et al.): UKF on Euler angles and body airspeed, "
    "IMU in; GPS, mag, baro, pitot, raw AoA/sideslip"
)
STATES = (
    ("roll", "pitch", "yaw", "vr_x", "vr_y", "vr_z", "pos_n", "pos_e", "pos_d")
    + ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y")
    + ("accel_bias_z", "wind_n", "wind_e", "wind_d")
)
STATE_UNITS = v_ukf.STATE_UNITS


@dataclass
class Config(v_ukf.Config):
    """va-UKF settings: the fixed-wing ones (Table 2), the sigma-point parameters and the
    discretisation (``ukf_scheme``, ``ukf_hold``: :class:`windcli.filters.v_ukf.Config`)."""


def needs(calibration) -> tuple[str, ...]:
    """imu and gps; no calibration."""
    return NEEDS


params_array = v_ukf.params_array


def prepare(flight, calibration, config: Config) -> Prepared:
    """As :func:`windcli.filters.mekf.prepare` (shared: ``fixedwing.prepare_streams``)."""
    config = config if config is not None else Config()
    prep = fw.prepare_streams(flight, config, N, N)
    prep.x0 = initial_state(prep, float(prep.inputs["t"][0]), config)
    return prep


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """The mekf initial state and prior in va-UKF coordinates; sets ``prep.P0``, ``params``.

    ``v_a = R^T (v - w)``: with the MEKF error ``(eps_q, dv, dw)``, ``d v_a = R^T S(v - w)
    eps_q + R^T (dv - dw)``, so ``P0 = T P_mekf T^T`` with that row block and ``M = d euler /
    d eps_q`` for the angles (the same prior, correlated in these coordinates).

    Returns
    -------
    ndarray (18,)
        ``[roll, pitch, yaw, v_a, x, w_b, a_b, w]``.
    """
    from windcli.geometry import quat_to_euler, quat_to_rotmat

    config = config if config is not None else Config()
    x19, var, b = fw.initial_navigation(prep, t0, config)
    R = np.asarray(quat_to_rotmat(x19[0:4]), dtype=np.float64).reshape(3, 3)
    vt = x19[4:7] - x19[16:19]
    _, M = v_ukf.euler_covariance(x19[0:4], np.eye(3))
    T = np.eye(N)
    T[0:3, 0:3] = M
    T[3:6, 0:3] = R.T @ fw.skew(vt)
    T[3:6, 3:6] = R.T
    T[3:6, 15:18] = -R.T
    P = T @ np.diag(var) @ T.T
    prep.P0 = 0.5 * (P + P.T)
    prep.params = params_array(config, b, has_pitot="pitot" in prep.measurements)
    e = np.array(quat_to_euler(x19[0:4]), dtype=np.float64)
    return np.concatenate([e, R.T @ vt, x19[7:19]])


# ----------------------------------------------------------------------------- model
@njit(cache=True, error_model="numpy")
def propagate_sigma(s, gyro, accel, p, dt, eg, ea, xs, R):
    """One sigma point over dt: its ground speed ``R v_a + w`` integrated exactly
    (:func:`fixedwing.propagate_state`), then ``v_a+ = R+^T (v+ - w)``."""
    fw.euler_to_quat_into(xs, s[0], s[1], s[2])
    quat_rot_into(xs, R)
    for i in range(3):
        xs[4 + i] = R[i, 0] * s[3] + R[i, 1] * s[4] + R[i, 2] * s[5] + s[15 + i]
    for i in range(3, 15):
        xs[4 + i] = s[3 + i]
    fw.propagate_state(xs, R, gyro, accel, p, dt, eg, ea)
    quat_rot_into(xs, R)
    fw.rot_to_euler_into(s, R)
    for i in range(3, 15):
        s[3 + i] = xs[4 + i]
    for i in range(3):
        s[3 + i] = (
            R[0, i] * (xs[4] - xs[16]) + R[1, i] * (xs[5] - xs[17]) + R[2, i] * (xs[6] - xs[18])
        )


@njit(cache=True, error_model="numpy")
def _skew_entry(u, v, w, i, j):
    """S(v_a)[i, j] (no temporary matrix in the hot loop)."""
    if i == j:
        return 0.0
    if i == 0:
        return -w if j == 1 else v
    if i == 1:
        return w if j == 0 else -u
    return -v if j == 0 else u


@njit(cache=True, error_model="numpy")
def add_process_noise(P, x, p, dt, wind_on, R, Wi):
    """P += G Q G^T dt at the mean x (module docstring); R, Wi 3 x 3 work arrays."""
    fw.euler_rate_inverse_into(Wi, x[0], x[1])
    fw.euler_rot_into(R, x[0], x[1], x[2])
    qg, qa = p[P_SG] ** 2 * dt, p[P_SA] ** 2 * dt
    qbg, qba = p[P_SBG] ** 2 * dt, p[P_SBA] ** 2 * dt
    qw = p[P_SW] ** 2 * dt if wind_on else 0.0
    u, v, w = x[3], x[4], x[5]
    for i in range(3):
        for j in range(3):
            ee = 0.0
            ev = 0.0
            vv = 0.0
            for k in range(3):
                ee += Wi[i, k] * Wi[j, k]
                ev += Wi[i, k] * _skew_entry(u, v, w, j, k)
                vv += _skew_entry(u, v, w, i, k) * _skew_entry(u, v, w, j, k)
            P[i, j] += qg * ee
            P[i, 3 + j] += qg * ev
            P[3 + j, i] += qg * ev
            P[3 + i, 3 + j] += qg * vv
            P[3 + i, 15 + j] -= qw * R[j, i]
            P[15 + j, 3 + i] -= qw * R[j, i]
        P[3 + i, 3 + i] += qa + qw
        P[9 + i, 9 + i] += qbg
        P[12 + i, 12 + i] += qba
        P[15 + i, 15 + i] += qw


@njit(cache=True, error_model="numpy")
def add_process_noise_held(P, x, p, dt, wind_on, R, Wi):
    """:func:`add_process_noise` for the "interval" scheme (at every IMU sample, into the
    interval's Qacc): the same to rounding (``tan = sin / cos``), each sine and cosine of the
    mean angles computed once for ``W^-1`` and R (there: ten transcendentals a sample) and
    ``S(v_a)`` written out."""
    sr, cr = math.sin(x[0]), math.cos(x[0])
    sp, cp = math.sin(x[1]), math.cos(x[1])
    sy, cy = math.sin(x[2]), math.cos(x[2])
    tp = sp / cp
    Wi[0, 0], Wi[0, 1], Wi[0, 2] = 1.0, sr * tp, cr * tp
    Wi[1, 0], Wi[1, 1], Wi[1, 2] = 0.0, cr, -sr
    Wi[2, 0], Wi[2, 1], Wi[2, 2] = 0.0, sr / cp, cr / cp
    R[0, 0], R[0, 1], R[0, 2] = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
    R[1, 0], R[1, 1], R[1, 2] = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
    R[2, 0], R[2, 1], R[2, 2] = -sp, sr * cp, cr * cp
    qg, qa = p[P_SG] ** 2 * dt, p[P_SA] ** 2 * dt
    qbg, qba = p[P_SBG] ** 2 * dt, p[P_SBA] ** 2 * dt
    qw = p[P_SW] ** 2 * dt if wind_on else 0.0
    u, v, w = x[3], x[4], x[5]
    # the rows of S(v_a): [0, -w, v], [w, 0, -u], [-v, u, 0]
    s00, s01, s02, s10, s11, s12, s20, s21, s22 = 0.0, -w, v, w, 0.0, -u, -v, u, 0.0
    for i in range(3):
        a0, a1, a2 = Wi[i, 0], Wi[i, 1], Wi[i, 2]
        b0, b1, b2 = (s00, s01, s02) if i == 0 else ((s10, s11, s12) if i == 1 else (s20, s21, s22))
        for j in range(3):
            c0, c1, c2 = (
                (s00, s01, s02) if j == 0 else ((s10, s11, s12) if j == 1 else (s20, s21, s22))
            )
            ev = a0 * c0 + a1 * c1 + a2 * c2
            P[i, j] += qg * (a0 * Wi[j, 0] + a1 * Wi[j, 1] + a2 * Wi[j, 2])
            P[i, 3 + j] += qg * ev
            P[3 + j, i] += qg * ev
            P[3 + i, 3 + j] += qg * (b0 * c0 + b1 * c1 + b2 * c2)
            P[3 + i, 15 + j] -= qw * R[j, i]
            P[15 + j, 3 + i] -= qw * R[j, i]
        P[3 + i, 3 + i] += qa + qw
        P[9 + i, 9 + i] += qbg
        P[12 + i, 12 + i] += qba
        P[15 + i, 15 + i] += qw


@njit(cache=True, error_model="numpy")
def _predict(x, P, gyro, accel, p, dt, wind_on, Wm, Wc, gamma, L, X, D, xs, R, Wi):
    """The unscented prediction over dt; False when P is not positive definite."""
    if not us.cholesky_into(L, P, N):
        return False
    us.sigma_points_into(X, x, L, gamma, N)
    eg, ea = math.exp(-dt / p[P_TAUG]), math.exp(-dt / p[P_TAUA])
    for i in range(NS):
        propagate_sigma(X[i], gyro, accel, p, dt, eg, ea, xs, R)
    us.ut_mean_into(x, X, Wm, N, NANG)
    us.ut_cov_into(P, X, x, Wc, N, NANG, D)
    add_process_noise(P, x, p, dt, wind_on, R, Wi)
    return True


@njit(cache=True, error_model="numpy")
def measure_sigma(k, s, p, R, z):
    """h(s) of the nonlinear kinds 1 (GPS velocity, eq. 20), 3 (mag), 6 (alpha, eq. 9), 7
    (beta, eq. 10) into z."""
    u, v, w = s[3], s[4], s[5]
    if k == 6:
        z[0] = math.atan2(w, u)
        return
    if k == 7:
        z[0] = math.asin(max(-1.0, min(1.0, v / math.sqrt(u * u + v * v))))
        return
    fw.euler_rot_into(R, s[0], s[1], s[2])
    if k == 1:
        for i in range(3):
            z[i] = R[i, 0] * u + R[i, 1] * v + R[i, 2] * w + s[15 + i]
    else:
        for i in range(3):
            z[i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]


@njit(cache=True, error_model="numpy")
def meas_model(k, s, p):
    """h(s) (3,) of any kind (1..7; scalar kinds in [0]), for the tests."""
    z = np.zeros(3)
    if k == 2:
        for i in range(3):
            z[i] = s[6 + i]
    elif k == 4:
        z[0] = s[8]
    elif k == 5:
        z[0] = s[3]
    else:
        measure_sigma(k, s, p, np.empty((3, 3)), z)
    return z


# ----------------------------------------------------------------------------- updates
#: per nonlinear kind (row = kind code) the states its h depends on, first (v_ukf.UPD_PERM)
UPD_PERM = np.tile(np.arange(N, dtype=np.int64), (8, 1))
UPD_NA = np.zeros(8, dtype=np.int64)
for _k, _a in ((1, (0, 1, 2, 3, 4, 5, 15, 16, 17)), (3, (0, 1, 2)), (6, (3, 4, 5)), (7, (3, 4, 5))):
    UPD_PERM[_k], UPD_NA[_k] = v_ukf._first(_a), len(_a)


@njit(cache=True, error_model="numpy")
def _h_a(k, za, R, p, Z, j):
    """h of the nonlinear kind k into Z[j] from the states it depends on, ``za`` in
    :data:`UPD_PERM` order (angles, v_a, w for gps_vel; angles for mag; v_a for the vanes),
    R = R(za[0:3]) for the kinds with angles."""
    if k == 6:
        Z[j, 0] = math.atan2(za[2], za[0])
    elif k == 7:
        u, v = za[0], za[1]
        Z[j, 0] = math.asin(max(-1.0, min(1.0, v / math.sqrt(u * u + v * v))))
    elif k == 1:
        for i in range(3):
            Z[j, i] = R[i, 0] * za[3] + R[i, 1] * za[4] + R[i, 2] * za[5] + za[6 + i]
    else:
        for i in range(3):
            Z[j, i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]


@njit(cache=True, error_model="numpy")
def meas_noise(k, p, Rm, mang):
    """Rm of the nonlinear kind k; ``mang``: the vane angles' innovations wrapped."""
    for i in range(3):
        mang[i] = k >= 6  # the raw vane angles: wrapped innovations
    if k == 1:
        for i in range(3):
            Rm[i, i] = p[P_RV + i] ** 2
    elif k == 3:
        for i in range(3):
            Rm[i, i] = p[P_RM] ** 2
    else:
        Rm[0, 0] = p[P_RAL if k == 6 else P_RBE] ** 2


@njit(cache=True, error_model="numpy")
def update_full(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate, innov_row, L, Xs, Z, R, uw):
    """The unscented update of the nonlinear kind k on all 37 points of the state-ordered
    Cholesky factor ("sample"); returns (nis, accepted, ok)."""
    m = 3 if k <= 3 else 1
    if not us.cholesky_into(L, P, N):
        return math.nan, 0, False
    us.sigma_points_into(Xs, x, L, gamma, N)
    for i in range(NS):
        measure_sigma(k, Xs[i], p, R, Z[i])
    meas_noise(k, p, Rm, mang)
    return us.ukf_update(x, P, Xs, Z, m, y, zoff, Rm, mang, Wm, Wc, gate, innov_row, N, NANG, uw)


@njit(cache=True, error_model="numpy")
def update_split(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate, innov, im, L, za, Z,
                 R, Rc, CS, sw):  # fmt: skip
    """The same update with the split transform ("interval", :func:`v_ukf.update_split`)."""
    m = 3 if k <= 3 else 1
    na = UPD_NA[k]
    if not us.chol_block_into(L, P, UPD_PERM, k, na):
        return math.nan, 0, False
    angles = k <= 3
    if angles:
        v_ukf.rot_cs_into(Rc, CS, x[0], x[1], x[2])
    for r in range(na):
        za[r] = x[UPD_PERM[k, r]]
    _h_a(k, za, Rc, p, Z, np.int64(0))
    for c in range(na):
        for sg in range(2):
            g = gamma if sg == 0 else -gamma
            for r in range(na):
                za[r] = x[UPD_PERM[k, r]] + g * L[r, c]  # (L[r, c] = 0 for r < c)
            i = 1 + c + sg * na
            if angles and c < NANG:
                v_ukf.rot_perturbed_into(R, CS, g * L[0, c], g * L[1, c], g * L[2, c])
                _h_a(k, za, R, p, Z, i)
            else:
                _h_a(k, za, Rc, p, Z, i)
    meas_noise(k, p, Rm, mang)
    return us.split_update(
        x, P, L, UPD_PERM, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, gate, innov, im, N,
        NANG, sw,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _h_air(gk, m, za, Z, j):
    """The m air-data rows of kinds gk (5 pitot ``u_a``, 6 alpha, 7 beta) into Z[j] from
    ``za`` = v_a."""
    u, v, w = za[0], za[1], za[2]
    for i in range(m):
        k = gk[i]
        if k == 5:
            Z[j, i] = u
        elif k == 6:
            Z[j, i] = math.atan2(w, u)
        else:
            Z[j, i] = math.asin(max(-1.0, min(1.0, v / math.sqrt(u * u + v * v))))


@njit(cache=True, error_model="numpy")
def update_air(gk, ym, m, x, P, p, Wm, Wc, gamma, innov, im, nis, acc, L, za, Z, aw, zoff,
               Rm, mang, sw):  # fmt: skip
    """The air data of one instant (``m`` kinds ``gk`` in 5 pitot, 6 alpha, 7 beta, measured
    values ``ym``) as one m-row unscented update ("interval"): all three depend on v_a alone,
    so one factor of its 3 x 3 block and 7 points serve them (:func:`v_ukf.update_air`); each
    row gated and reported as its own kind (:func:`unscented.split_update_rows`). The
    pitot's h is linear: in the transform it is its Kalman update (and one of independent
    noise, so the same whether taken alone or with the vanes). Returns ok."""
    na = UPD_NA[6]
    if not us.chol_block_into(L, P, UPD_PERM, np.int8(6), na):
        return False
    for r in range(na):
        za[r] = x[UPD_PERM[6, r]]
    _h_air(gk, m, za, Z, np.int64(0))
    for c in range(na):
        for sg in range(2):
            g = gamma if sg == 0 else -gamma
            for r in range(na):
                za[r] = x[UPD_PERM[6, r]] + g * L[r, c]  # (L[r, c] = 0 for r < c)
            _h_air(gk, m, za, Z, 1 + c + sg * na)
    for i in range(m):
        k = gk[i]
        mang[i] = k >= 6  # the raw vane angles: wrapped innovations
        for j in range(m):
            Rm[i, j] = 0.0
        zoff[i] = 0.0
        Rm[i, i] = p[P_RP if k == 5 else (P_RAL if k == 6 else P_RBE)] ** 2
        aw[i] = p[P_GATE + k - 1]
    return us.split_update_rows(
        x, P, L, UPD_PERM, np.int8(6), na, Z, m, ym, zoff, Rm, mang, Wm, Wc, gamma, aw, innov, im,
        nis, acc, N, NANG, sw,
    )  # fmt: skip


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, error_model="numpy")
def _loop(t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, p):
    """The whole va-UKF loop over the runner's schedule.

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
    p : ndarray
        :func:`params_array` (the runner's ``params``).

    Returns
    -------
    tuple
        runner.KERNEL_OUTPUTS (X and std in :data:`STATES` order).
    """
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
    Rc = np.empty((3, 3))
    CS = np.zeros(6)
    Wi = np.empty((3, 3))
    za = np.zeros(N)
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
    interval = p[P_UKF_SCHEME] == 1.0
    hold_max = p[P_UKF_HOLD] + 1e-9
    H = hold_work()
    # the hold_* flags as np.bool_, not literal True / False: literal arguments compile one
    # specialisation per value, these one for both UKFs
    va, full, part = np.bool_(True), np.bool_(True), np.bool_(False)
    Qacc = H[HQ]
    sw = us.split_work(N)
    var = np.zeros(N)
    gk = np.zeros(3, np.int64)  # the air data of one instant (update_air)
    ym = np.zeros(3)
    aw = np.zeros(3)
    skip = 0  # events up to here taken by an update_air already
    active = False  # points held (x their mean, P stale until hold_moments)
    held = 0.0
    has_pitot = p[P_HASPITOT] != 0.0
    vmin, lp_tau, max_step = p[P_VMIN], p[P_LPTAU], p[P_MAXSTEP]
    interp = p[P_INTERP] != 0.0
    # np.int64(0) / np.bool_(False), not 0 / False: a literal first value makes numba compile
    # every helper they reach twice (for Literal[int](0), then int64); hence also the
    # np.int64(0) / np.int8(k) constant arguments in the update helpers above
    est = np.bool_(False)
    lp = math.nan
    t_lp = 0.0
    cur = -1
    tc = t[0]
    im = np.int64(0)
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
                if not interval:
                    ok = _predict(x, P, gm, am, p, h, est, Wm, Wc, gamma, L, Xs, D, xs, R, Wi)
                    if not ok:
                        break
                    continue
                if active and held + h > hold_max:  # held long enough: re-draw
                    hold_moments(x, H, Wc, va, full, P, var)
                    active = False
                if not active:
                    ok = hold_draw(x, P, H, gamma, va)
                    if not ok:
                        break
                    active, held = True, 0.0
                hold_step(x, H, gm, am, p, h, Wm, va)
                add_process_noise_held(Qacc, x, p, h, est, R, Wi)
                held += h
        tc = t[e]
        k = kind[e]
        if ok and k == 0:
            cur = index[e]
            if not has_pitot:  # no pitot: the estimated airspeed decides (Section IV)
                s = 0.0
                for i in range(3):
                    s += x[3 + i] ** 2
                est = math.sqrt(s) > vmin
            if active:
                hold_moments(x, H, Wc, va, part, P, var)
            for i in range(N):
                X_out[cur, i] = x[i]
                vi = var[i] if active else P[i, i]
                STD[cur, i] = math.sqrt(vi) if vi >= 0.0 else math.nan
                if active and not (vi >= 0.0 and np.isfinite(vi)):
                    ok = False
        elif ok and e >= skip:
            r = index[e]
            if k == 5:
                lp = fw.lowpass_airspeed(lp, pitot[r, 1], t[e] - t_lp, lp_tau)
                t_lp = t[e]
                est = lp > vmin
            if k >= 5 and not est:
                continue  # airspeed-related updates only once the flight is established
            if active:  # the points' mean and covariance, for the update
                hold_moments(x, H, Wc, va, full, P, var)
                active = False
            if interval and k >= 5:  # this instant's air data in one update
                m = v_ukf.air_group(e, t, kind, index, n_ev, gvel, gpos, mag, baro, pitot,
                                    alpha, beta, y, gk, ym, mk, mr, mo, im, cur + 1)  # fmt: skip
                ok = update_air(gk, ym, m, x, P, p, Wm, Wc, gamma, innov, im, nis, acc_, L,
                                za, Z, aw, zoff, Rm, mang, sw)  # fmt: skip
                im += m
                skip = e + m
                if not ok or not finite(x, P):
                    status[0], status[1], status[2] = 1.0, e, t[e]
                    break
                continue
            for i in range(3):  # (y: measurement_row writes all three)
                zoff[i] = 0.0
                for j in range(3):
                    Rm[i, j] = 0.0
            fw.measurement_row(k, r, gvel, gpos, mag, baro, pitot, alpha, beta, y)
            mk[im], mr[im], mo[im] = k, r, cur + 1
            gate = p[P_GATE + k - 1]
            if k == 2 or k == 4 or k == 5:  # linear: the UKF update is the Kalman update
                m = 3 if k == 2 else 1
                for i in range(m):
                    idx[i] = 6 + i if k == 2 else (8 if k == 4 else 3)
                    Rm[i, i] = p[P_RX + i] ** 2 if k == 2 else p[P_RB if k == 4 else P_RP] ** 2
                if interval:
                    v, a, ok = us.kf_select_fast(x, P, idx, m, y, Rm, gate, innov, im, N, NANG, sw)
                else:
                    v, a, ok = us.kf_select_update(
                        x, P, idx, m, y, Rm, gate, innov[im], N, NANG, uw
                    )
            elif interval:
                v, a, ok = update_split(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate,
                                        innov, im, L, za, Z, R, Rc, CS, sw)  # fmt: skip
            else:
                v, a, ok = update_full(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate,
                                       innov[im], L, Xs, Z, R, uw)  # fmt: skip
            nis[im], acc_[im] = v, a
            im += 1
        if not ok or not finite(x, P):
            status[0], status[1], status[2] = 1.0, e, t[e]
            break
    return X_out, STD, mk[:im], mr[:im], mo[:im], nis[:im], acc_[:im], innov[:im], status


#: the whole loop is the kernel: a jitted wrapper around it would link, re-optimise and
#: re-generate all of its machine code once more on a cold compile (~5-10 s)
kernel = _loop


# ----------------------------------------------------------------------------- numpy reference
def step_numpy(x, P, gyro, accel, params, dt, wind_on=True):
    """The unscented prediction in plain numpy (all 37 sigma points, vectorised over them):
    the reference of the kernel's for the benchmark and the tests. Same arguments and returns
    as :func:`windcli.filters.v_ukf.step_numpy` (one draw held over the samples with
    ``"interval"``)."""
    return v_ukf._np_predict(x, P, gyro, accel, params, dt, wind_on, "va", _np_q)


def _np_q(xm, p, wind_on):
    """G Q G^T (per second) at the mean xm (module docstring)."""
    sr, cr, tp, cp = math.sin(xm[0]), math.cos(xm[0]), math.tan(xm[1]), math.cos(xm[1])
    Wi = np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])
    from windcli.geometry import euler_to_rotmat

    R = euler_to_rotmat(*xm[0:3])[0]
    G = np.zeros((N, 15))
    G[0:3, 0:3] = Wi
    G[3:6, 0:3] = fw.skew(xm[3:6])
    G[3:6, 3:6] = np.eye(3)
    G[3:6, 12:15] = -R.T
    G[9:12, 6:9] = G[12:15, 9:12] = G[15:18, 12:15] = np.eye(3)
    q = np.repeat([p[P_SG] ** 2, p[P_SA] ** 2, p[P_SBG] ** 2, p[P_SBA] ** 2, p[P_SW] ** 2], 3)
    q[12:15] *= wind_on
    return G @ np.diag(q) @ G.T
