"""``v-ukf``: the v-UKF baseline of paper 000 Section V (ii): an unscented Kalman filter on
Euler angles and the ground speed, with the transformed air-angle measurements of MEKF-Wind.

State (18, the order of :data:`STATES`)::

    s = [roll, pitch, yaw (ZYX Euler, body FRD -> NED), v (NED), x (NED), w_b, a_b, w]

Same model (eqs. 1-6), same noise (Table 2), same measurement set and same treatment of the
measurements as :mod:`windcli.filters.mekf`; only the attitude parametrisation (Euler angles,
additive errors, wrapped) and the filter (unscented instead of linearised) differ.

Propagation (continuous-discrete, the log's own dt between events, as mekf)
---------------------------------------------------------------------------
Each sigma point (:mod:`windcli.filters.unscented`) is integrated exactly for the IMU sample
held over the step (interpolated at the step's midpoint like mekf): its Euler angles turned
into a quaternion, ``q+ = q * exp((omega - w_b) dt)``, ``v+ = v + R J((omega - w_b) dt)(a -
a_b) dt + g e3 dt``, ``x+`` and the biases as mekf
(:func:`windcli.filters.fixedwing.propagate_state`), back to Euler angles. Mean and covariance
are those of the propagated points (angle deviations wrapped) plus the process noise ``Q dt``
of eq. 7 mapped at the mean: the gyro noise enters the Euler rates through ``W^-1(roll,
pitch)`` (``d euler / dt = W^-1 omega``), so ``Q_euler = sigma_omega^2 W^-1 W^-T dt``; the
accelerometer noise enters v through R (``R R^T = I``: ``sigma_a^2 I dt``); the biases and the
wind get their densities squared times dt (the wind's only once the flight is established).

Two discretisations of that (``Config.ukf_scheme``):

* ``"interval"`` (the default): the sigma points are drawn once after each measurement update
  and propagated through every IMU sample up to the next measurement event (re-drawn before
  a step that would hold them longer than ``Config.ukf_hold``, 0.1 s: logs with sparse
  measurements); the ``Q dt`` of those samples (each at the mean of its sample) are summed
  and added to the points' covariance at the end of the interval: the additive-noise UKF
  over the interval. **A departure** from the per-sample UKF: the noise of an interval's
  first samples is not carried through the dynamics of its later ones (over the 20 ms
  between 50 Hz air-data samples, cross terms of order ``g sigma_omega^2 T^2``, far below
  the covariance itself). The rows between two measurement events are the mean and std of
  the held points (plus the noise so far).
  The points lie along the Cholesky factor of the covariance ordered with the nonlinear
  sub-state first, roll, pitch, yaw and w_b (:data:`PERM_PRED`): the 24 points along the other
  12 columns (v, x, a_b, w) then share the centre's attitude and gyro bias, the model is
  affine in what they change (v, x, a_b, w), so they are carried as 12 deviations propagated
  linearly along the centre; only the centre and the 12 points of the nonlinear columns are
  integrated (:func:`hold_draw`, :func:`hold_step`). That equals the 37-point transform with
  that square root to rounding (tests/test_ukf.py). Another square root than the state-ordered
  one is another, equally valid, unscented transform: results differ from ``"sample"`` at the
  transform's order of approximation, well inside Monte-Carlo noise (tests/test_ukf.py, the
  campaign of benchmarks/fw_campaign.py). Implementation: the held points are one structure
  of arrays (the loops over them vectorise); the step's rotation coefficients and the angle
  deviations from the centre come from their series while small (every term to 1e-22 kept:
  the same values to rounding), libm beyond.
* ``"sample"``: the earlier implementation, bit for bit (tests/test_ukf.py): re-drawn from the
  state-ordered Cholesky factor at every IMU sample, all 2n + 1 = 37 points integrated, ``Q
  dt`` added each sample (about 5x slower).

Measurements (kinds in code order, as mekf)
-------------------------------------------
* ``gps_vel`` ``y = v`` (eq. 11), ``gps_pos`` ``y = x`` (eq. 12), ``baro`` ``y = x_d`` (eq. 14):
  linear in the state, so the unscented update equals the Kalman update exactly (the sigma
  points carry the mean and covariance exactly through a linear map); the kernel takes that
  cheaper path (:func:`windcli.filters.unscented.kf_select_update`, Joseph form; with
  ``"interval"`` ``P -= K C^T``, :func:`windcli.filters.unscented.kf_select_fast`).
* ``mag`` ``y = R^T b`` (eq. 13), ``pitot`` ``y = e_1^T R^T (v - w)`` (eq. 22): unscented.
* ``alpha`` ``0 = C(y_alpha) v_a`` and ``beta`` ``0 = v_a^T B(y_beta) v_a`` (or the linear
  form, ``Config.beta_form``): the transformed pseudo-measurements of eqs. 23-28, unscented.
  The unscented mean of ``c(z, y)`` over the sigma points is itself the state part of the
  Appendix C bias correction (``E_z[c] - c(z_hat)``, here to the order of the transform);
  with ``bias_correction`` (default) the noise bias ``b_n`` and the exact noise variance of
  :func:`windcli.filters.fixedwing.angle_noise_moments` at the mean airspeed complete it;
  without, ``b_n = 0`` and the linearised noise ``(dc/dn sigma)^2`` (eqs. 33-34 corrected).

With ``"interval"`` the unscented updates draw along the Cholesky factor ordered with the
states the measurement depends on first (:data:`UPD_PERM`: the angles for ``mag``; the
angles, v and w for the air data), and only the ``2 na + 1`` points that differ are
evaluated (:func:`windcli.filters.unscented.split_update`; 7 and 19 points instead of 37;
the same as the 37-point update along that factor to rounding): for ``mag`` that is the
state-ordered factor's transform itself (its first three columns, the others leave the
angles alone), for the air data again another square root. With ``"sample"`` all 37 points
of the state-ordered factor.

With ``"interval"`` the air data of one instant (pitot, alpha, beta: the log's 50 Hz air-data
rows share their time stamps) are **one** unscented update of up to three rows
(:func:`update_air`, :func:`windcli.filters.unscented.split_update_rows`): they depend on the
same nine states, so one factor and one set of 19 points serve all three, where three
sequential updates each re-factor, re-evaluate and down-date (about twice the cost). Each row
stays its own kind for the gate and the health figures: its NIS is its own innovation squared
over its own diagonal entry of S (1 dof, as a lone update's; the innovation the prior one),
gated alone; the accepted rows update together. **Not identical** to three sequential updates
(the second and third are not conditioned on a re-drawn transform; the same only for linear h
with independent noises, as here): on the 6 s reference log within 10 % of a std of
``"sample"`` while the wind converges, 4 % after (tests/test_ukf.py), the campaign's accuracy
unchanged (benchmarks/fw_campaign.py). ``"sample"`` keeps three sequential updates (bit for
bit the earlier implementation).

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
from windcli.filters import unscented as us
from windcli.filters.common import finite, kernel_outputs, quat_rot_into
from windcli.filters.fixedwing import (
    INPUTS,
    MEAS_DIMS,
    MEASUREMENTS,
    NEEDS,
    P_B,
    P_BFORM,
    P_BIASCORR,
    P_GATE,
    P_GRAV,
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
from windcli.filters.runner import KERNEL_OUTPUTS, FilterError, Prepared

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

#: the two UKFs' own parameter entries, after the shared ones (``fixedwing.N_PARAMS``)
P_UKF_ALPHA = fw.N_PARAMS
P_UKF_BETA = fw.N_PARAMS + 1
P_UKF_KAPPA = fw.N_PARAMS + 2
P_UKF_SCHEME = fw.N_PARAMS + 3  # index into SCHEMES
P_UKF_HOLD = fw.N_PARAMS + 4
N_UKF_PARAMS = fw.N_PARAMS + 5
SCHEMES = ("sample", "interval")


def _first(states) -> np.ndarray:
    """A permutation of the state indices: ``states`` first, then the rest in state order."""
    return np.array(list(states) + [i for i in range(N) if i not in states], dtype=np.int64)


#: the prediction's square-root order ("interval"): the nonlinear sub-state (Euler angles,
#: gyro bias) first, then v, x, a_b, w (in which the model is affine given the former)
PERM_PRED = _first((0, 1, 2, 9, 10, 11))
NZ = 6  # nonlinear sub-state
NF = 2 * NZ + 1  # points integrated: the centre and those of the nonlinear columns
NL = N - NZ  # deviations propagated linearly (the other columns)
#: per nonlinear kind (row = kind code), the states its h depends on first; UPD_NA their count
UPD_PERM = np.tile(np.arange(N, dtype=np.int64), (8, 1))
UPD_NA = np.zeros(8, dtype=np.int64)
_AIR = (0, 1, 2, 3, 4, 5, 15, 16, 17)  # pitot, alpha, beta: the angles, v and w
for _k, _a in ((3, (0, 1, 2)), (5, _AIR), (6, _AIR), (7, _AIR)):
    UPD_PERM[_k], UPD_NA[_k] = _first(_a), len(_a)


@dataclass
class Config(fw.UKFConfig):
    """v-UKF settings: the fixed-wing ones (Table 2, :class:`fixedwing.FixedWingConfig`), the
    sigma-point parameters (:class:`fixedwing.UKFConfig`) and the discretisation.

    Attributes
    ----------
    ukf_scheme : str
        ``"interval"``: sigma points drawn after each measurement update and held through the
        IMU samples up to the next one, the split square root (module docstring); ``"sample"``:
        re-drawn at every IMU sample, all 37 points (the earlier implementation, bit for bit).
    ukf_hold : float
        ``"interval"``: the longest time (s) the points are held before a re-draw when no
        measurement comes (0: re-drawn at every IMU sample, with the split square root).
    """

    ukf_scheme: str = "interval"
    ukf_hold: float = 0.1


def needs(calibration) -> tuple[str, ...]:
    """imu and gps; no calibration."""
    return NEEDS


def params_array(config, b_ref=(2.4e-5, 0.0, 4.0e-5), has_pitot=True) -> np.ndarray:
    """The kernel's parameter array: the shared layout plus ``P_UKF_*``."""
    if config.ukf_scheme not in SCHEMES:
        raise FilterError(f"ukf_scheme must be one of {SCHEMES}, not {config.ukf_scheme!r}")
    if not (math.isfinite(config.ukf_hold) and config.ukf_hold >= 0.0):
        raise FilterError(f"ukf_hold must be >= 0 s, not {config.ukf_hold!r}")
    p = fw.params_array(config, b_ref, has_pitot, n_params=N_UKF_PARAMS)
    p[P_UKF_ALPHA], p[P_UKF_BETA] = config.ukf_alpha, config.ukf_beta
    p[P_UKF_KAPPA] = config.ukf_kappa
    p[P_UKF_SCHEME] = SCHEMES.index(config.ukf_scheme)
    p[P_UKF_HOLD] = config.ukf_hold
    us.ukf_weights(N, config.ukf_alpha, config.ukf_beta, config.ukf_kappa)  # validates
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
    if not us.cholesky_into(L, P, N):
        return False
    us.sigma_points_into(X, x, L, gamma, N)
    eg, ea = math.exp(-dt / p[P_TAUG]), math.exp(-dt / p[P_TAUA])
    for i in range(NS):
        propagate_sigma(X[i], gyro, accel, p, dt, eg, ea, xs, R)
    us.ut_mean_into(x, X, Wm, N, NANG)
    us.ut_cov_into(P, X, x, Wc, N, NANG, D)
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


# ----------------------------------------------------------------------------- "interval"
# The held sigma points (module docstring). Shared with va-ukf: ``va`` True when the velocity
# states are the body airspeed (``v = R v_a + w``); the integration is in NED ground speed.
# One flat structure of arrays S, row k of point i at ``S[k * NP + i]`` (compile-time
# offsets: the loops over the points vectorise): rows SX.. (19) point i as ``[q, v (NED),
# x, w_b, a_b, w]`` (the layout of fixedwing.propagate_state), SR.. (9) its rotation
# (row-major), SE.. (6) its first six filter coordinates (for the centre, i = 0, its Euler
# angles, for the others their deviations from the centre's: small, kept unwrapped; then
# the velocity states, v or v_a), SW.. (6) work. Points 1 + c and 1 + NZ + c lie along + and
# - column c of the factor (c < NZ); points NF .. NP - 1 pad (copies of the centre).
NP = 16
SX, SR, SE, SW = 0, 19, 28, 34
NROWS = 40
HQ = 4  # Qacc's place in the hold_work tuple


@njit(cache=True, error_model="numpy")
def hold_work():
    """Work arrays of the held points (allocated once per run): Pp, LT (the permuted
    covariance, its Cholesky factor's columns as rows), S (the points, module comment), Dl
    (NL x NL: the linear deviations ``[dv (NED), dx, da_b, dw]``), Qacc (the process noise
    so far), then work arrays."""
    return (
        np.zeros((N, N)),
        np.zeros((N, N)),
        np.zeros(NROWS * NP),
        np.zeros((NL, NL)),
        np.zeros((N, N)),
        np.zeros((NF, N)),
        np.zeros((NL, NL)),
        np.zeros((6, 3)),
        np.zeros((N, N)),
    )


@njit(cache=True, error_model="numpy")
def _q2r(S, i):
    """The rotation (row-major, body -> NED) of point i's unit quaternion into its SR rows."""
    w, a, b, c = S[i], S[NP + i], S[2 * NP + i], S[3 * NP + i]
    S[SR * NP + i] = 1 - 2 * (b * b + c * c)
    S[(SR + 1) * NP + i] = 2 * (a * b - w * c)
    S[(SR + 2) * NP + i] = 2 * (a * c + w * b)
    S[(SR + 3) * NP + i] = 2 * (a * b + w * c)
    S[(SR + 4) * NP + i] = 1 - 2 * (a * a + c * c)
    S[(SR + 5) * NP + i] = 2 * (b * c - w * a)
    S[(SR + 6) * NP + i] = 2 * (a * c - w * b)
    S[(SR + 7) * NP + i] = 2 * (b * c + w * a)
    S[(SR + 8) * NP + i] = 1 - 2 * (a * a + b * b)


@njit(cache=True, error_model="numpy")
def _cs_near(d):
    """(cos d, sin d): their series while |d| < 0.1 (to d^11: exact to rounding), else libm."""
    if abs(d) < 0.1:
        u = d * d
        c = 1.0 - u * (1 / 2 - u * (1 / 24 - u * (1 / 720 - u * (1 / 40320 - u / 3628800))))
        s = d * (
            1.0 - u * (1 / 6 - u * (1 / 120 - u * (1 / 5040 - u * (1 / 362880 - u / 39916800))))
        )
        return c, s
    return math.cos(d), math.sin(d)


@njit(cache=True, error_model="numpy")
def hold_draw(x, P, H, gamma, va):
    """Draw the points from (x, P) along the Cholesky factor of P in :data:`PERM_PRED` order:
    the centre and the 2 NZ points of the nonlinear columns into S; the + point's deviation
    of each other column into Dl (the - point's is its negative); Qacc zeroed. False when P
    is not positive definite."""
    Pp, LT, S, Dl, Qacc, _, _, _, Lw = H
    us.permute_into(Pp, P, PERM_PRED, N)
    if not us.cholesky_t_into(LT, Pp, N, Lw):
        return False
    hc = Pp[0]  # (free now) cos, sin of the centre's half angles
    for i in range(NP):  # rows SX + 1 .. 18 hold the filter state until converted below
        for j in range(N):
            S[(SX + 1 + j) * NP + i] = x[j]
    for c in range(NZ):
        for r in range(c, N):
            j = PERM_PRED[r]
            d = gamma * LT[c, r]
            S[(SX + 1 + j) * NP + 1 + c] = x[j] + d
            S[(SX + 1 + j) * NP + 1 + NZ + c] = x[j] - d
    for i in range(NP):
        for m in range(3):
            S[(SE + m) * NP + i] = S[(SX + 1 + m) * NP + i] - x[m] if i > 0 else x[m]
            S[(SE + 3 + m) * NP + i] = S[(SX + 4 + m) * NP + i]
        if i > 0 and not (i < NF and (i - 1) % NZ < NANG):  # the centre's angles
            for m in range(4):
                S[(SX + m) * NP + i] = S[(SX + m) * NP]
            for m in range(9):
                S[(SR + m) * NP + i] = S[(SR + m) * NP]
            if i >= NF:
                for m in range(3):
                    S[(SE + m) * NP + i] = 0.0
        else:  # fixedwing.euler_to_quat_into; off the centre by the half-angle additions
            if i == 0:
                for m in range(3):
                    hc[2 * m] = math.cos(0.5 * x[m])
                    hc[2 * m + 1] = math.sin(0.5 * x[m])
            c, s = _cs_near(0.5 * S[(SE + 0) * NP + i] if i > 0 else 0.0)
            cr, sr = hc[0] * c - hc[1] * s, hc[1] * c + hc[0] * s
            c, s = _cs_near(0.5 * S[(SE + 1) * NP + i] if i > 0 else 0.0)
            cp, sp = hc[2] * c - hc[3] * s, hc[3] * c + hc[2] * s
            c, s = _cs_near(0.5 * S[(SE + 2) * NP + i] if i > 0 else 0.0)
            cy, sy = hc[4] * c - hc[5] * s, hc[5] * c + hc[4] * s
            S[(SX + 0) * NP + i] = cr * cp * cy + sr * sp * sy
            S[(SX + 1) * NP + i] = sr * cp * cy - cr * sp * sy
            S[(SX + 2) * NP + i] = cr * sp * cy + sr * cp * sy
            S[(SX + 3) * NP + i] = cr * cp * sy - sr * sp * cy
            _q2r(S, i)
        if va:
            a0, a1, a2 = S[(SE + 3) * NP + i], S[(SE + 4) * NP + i], S[(SE + 5) * NP + i]
            for m in range(3):
                S[(SX + 4 + m) * NP + i] = (
                    S[(SR + 3 * m) * NP + i] * a0 + S[(SR + 3 * m + 1) * NP + i] * a1
                    + S[(SR + 3 * m + 2) * NP + i] * a2 + S[(SX + 16 + m) * NP + i]
                )  # fmt: skip
    for c in range(NL):
        for r in range(NL):
            Dl[c, r] = gamma * LT[NZ + c, NZ + r]
        if va:  # d v = R d v_a + d w
            a0, a1, a2 = Dl[c, 0], Dl[c, 1], Dl[c, 2]
            for m in range(3):
                Dl[c, m] = (
                    S[(SR + 3 * m) * NP] * a0 + S[(SR + 3 * m + 1) * NP] * a1
                    + S[(SR + 3 * m + 2) * NP] * a2 + Dl[c, 9 + m]
                )  # fmt: skip
    for a in range(N):
        for b in range(N):
            Qacc[a, b] = 0.0
    return True


# the exact step's coefficients by their series (terms down to 1e-22 of the value kept while
# th^2 < 1e-2: the same values to rounding, no transcendental, and they vectorise):
# c1 = (1 - cos th) / th^2, c2 = (th - sin th) / th^3, cos(th / 2), sin(th / 2) / th
@njit(cache=True, error_model="numpy")
def _c1(t):
    return 0.5 - t * (1 / 24 - t * (1 / 720 - t * (1 / 40320 - t * (1 / 3628800 - t / 479001600))))


@njit(cache=True, error_model="numpy")
def _c2(t):
    return 1 / 6 - t * (
        1 / 120 - t * (1 / 5040 - t * (1 / 362880 - t * (1 / 39916800 - t / 6227020800)))
    )


@njit(cache=True, error_model="numpy")
def _ch(t):
    q = 0.25 * t
    return 1.0 - q * (1 / 2 - q * (1 / 24 - q * (1 / 720 - q * (1 / 40320 - q / 3628800))))


@njit(cache=True, error_model="numpy")
def _sn(t):
    q = 0.25 * t
    return 0.5 * (
        1.0 - q * (1 / 6 - q * (1 / 120 - q * (1 / 5040 - q * (1 / 362880 - q / 39916800))))
    )


@njit(cache=True, error_model="numpy")
def _atan_series(t):
    """atan(t) for |t| < 0.1, by its series to t^19 (exact to rounding)."""
    u = t * t
    return t * (1.0 - u * (1 / 3 - u * (1 / 5 - u * (1 / 7 - u * (1 / 9 - u * (
        1 / 11 - u * (1 / 13 - u * (1 / 15 - u * (1 / 17 - u / 19)))))))))  # fmt: skip


@njit(cache=True, error_model="numpy")
def hold_step(x, H, gyro, accel, p, dt, Wm, va):
    """The held points over dt with the sample (gyro, accel); x <- their unscented mean
    (angles wrapped). The caller adds the step's process noise to Qacc."""
    _, _, S, Dl, _, _, _, M, _ = H
    eg, ea = math.exp(-dt / p[P_TAUG]), math.exp(-dt / p[P_TAUA])
    g = p[P_GRAV]
    hh = 0.5 * dt * dt
    g0, g1, g2 = gyro[0], gyro[1], gyro[2]
    f0s, f1s, f2s = accel[0], accel[1], accel[2]
    # the step's coefficients into SW: c1, c2, cos(th / 2), sin(th / 2) / th, th^2
    for i in range(NP):
        w0 = (g0 - S[(SX + 10) * NP + i]) * dt
        w1 = (g1 - S[(SX + 11) * NP + i]) * dt
        w2 = (g2 - S[(SX + 12) * NP + i]) * dt
        t = w0 * w0 + w1 * w1 + w2 * w2
        S[SW * NP + i], S[(SW + 1) * NP + i] = _c1(t), _c2(t)
        S[(SW + 2) * NP + i], S[(SW + 3) * NP + i], S[(SW + 4) * NP + i] = _ch(t), _sn(t), t
    for i in range(NP):  # a fast turn (th >= 0.1): as fixedwing.propagate_state
        t = S[(SW + 4) * NP + i]
        if t >= 1e-2:
            th = math.sqrt(t)
            S[SW * NP + i] = (1.0 - math.cos(th)) / t
            S[(SW + 1) * NP + i] = (th - math.sin(th)) / (t * th)
            S[(SW + 2) * NP + i] = math.cos(0.5 * th)
            S[(SW + 3) * NP + i] = math.sin(0.5 * th) / th
    # the deviations, along the centre's step (its R and phi before it moves), affine model:
    # dv+ = dv - R J(phi) dt da_b, dx+ = dx + dv dt - R dt^2 / 2 da_b, da_b+ = e_a da_b
    w0, w1, w2 = (
        (g0 - S[(SX + 10) * NP]) * dt,
        (g1 - S[(SX + 11) * NP]) * dt,
        (g2 - S[(SX + 12) * NP]) * dt,
    )
    c1, c2 = S[SW * NP], S[(SW + 1) * NP]
    for k in range(3):  # M[0:3, k] = R J e_k dt, M[3:6, k] = R e_k dt^2 / 2
        f0, f1, f2 = 1.0 if k == 0 else 0.0, 1.0 if k == 1 else 0.0, 1.0 if k == 2 else 0.0
        a0 = w1 * f2 - w2 * f1
        a1 = w2 * f0 - w0 * f2
        a2 = w0 * f1 - w1 * f0
        j0 = f0 + c1 * a0 + c2 * (w1 * a2 - w2 * a1)
        j1 = f1 + c1 * a1 + c2 * (w2 * a0 - w0 * a2)
        j2 = f2 + c1 * a2 + c2 * (w0 * a1 - w1 * a0)
        for m in range(3):
            rm0, rm1, rm2 = S[(SR + 3 * m) * NP], S[(SR + 3 * m + 1) * NP], S[(SR + 3 * m + 2) * NP]
            M[m, k] = (rm0 * j0 + rm1 * j1 + rm2 * j2) * dt
            M[3 + m, k] = S[(SR + 3 * m + k) * NP] * hh
    for c in range(NL):
        b0, b1, b2 = Dl[c, 6], Dl[c, 7], Dl[c, 8]
        for m in range(3):
            Dl[c, 3 + m] += Dl[c, m] * dt - (M[3 + m, 0] * b0 + M[3 + m, 1] * b1 + M[3 + m, 2] * b2)
            Dl[c, m] -= M[m, 0] * b0 + M[m, 1] * b1 + M[m, 2] * b2
        Dl[c, 6], Dl[c, 7], Dl[c, 8] = b0 * ea, b1 * ea, b2 * ea
    # every point: fixedwing.propagate_state with those coefficients, then its rotation
    for i in range(NP):
        w0 = (g0 - S[(SX + 10) * NP + i]) * dt
        w1 = (g1 - S[(SX + 11) * NP + i]) * dt
        w2 = (g2 - S[(SX + 12) * NP + i]) * dt
        f0 = f0s - S[(SX + 13) * NP + i]
        f1 = f1s - S[(SX + 14) * NP + i]
        f2 = f2s - S[(SX + 15) * NP + i]
        c1, c2 = S[SW * NP + i], S[(SW + 1) * NP + i]
        ch, sn = S[(SW + 2) * NP + i], S[(SW + 3) * NP + i]
        a0 = w1 * f2 - w2 * f1
        a1 = w2 * f0 - w0 * f2
        a2 = w0 * f1 - w1 * f0
        j0 = f0 + c1 * a0 + c2 * (w1 * a2 - w2 * a1)
        j1 = f1 + c1 * a1 + c2 * (w2 * a0 - w0 * a2)
        j2 = f2 + c1 * a2 + c2 * (w0 * a1 - w1 * a0)
        r0, r1, r2 = S[SR * NP + i], S[(SR + 1) * NP + i], S[(SR + 2) * NP + i]
        r3, r4, r5 = S[(SR + 3) * NP + i], S[(SR + 4) * NP + i], S[(SR + 5) * NP + i]
        r6, r7, r8 = S[(SR + 6) * NP + i], S[(SR + 7) * NP + i], S[(SR + 8) * NP + i]
        v0, v1, v2 = S[(SX + 4) * NP + i], S[(SX + 5) * NP + i], S[(SX + 6) * NP + i]
        S[(SX + 7) * NP + i] += v0 * dt + hh * (r0 * f0 + r1 * f1 + r2 * f2)
        S[(SX + 8) * NP + i] += v1 * dt + hh * (r3 * f0 + r4 * f1 + r5 * f2)
        S[(SX + 9) * NP + i] += v2 * dt + hh * (r6 * f0 + r7 * f1 + r8 * f2 + g)
        S[(SX + 4) * NP + i] = v0 + (r0 * j0 + r1 * j1 + r2 * j2) * dt
        S[(SX + 5) * NP + i] = v1 + (r3 * j0 + r4 * j1 + r5 * j2) * dt
        S[(SX + 6) * NP + i] = v2 + (r6 * j0 + r7 * j1 + r8 * j2) * dt + g * dt
        for m in range(10, 13):
            S[(SX + m) * NP + i] *= eg
        for m in range(13, 16):
            S[(SX + m) * NP + i] *= ea
        e1, e2, e3 = sn * w0, sn * w1, sn * w2
        a0, a1, a2, a3 = S[i], S[NP + i], S[2 * NP + i], S[3 * NP + i]
        q0 = a0 * ch - a1 * e1 - a2 * e2 - a3 * e3
        q1 = a0 * e1 + a1 * ch + a2 * e3 - a3 * e2
        q2 = a0 * e2 - a1 * e3 + a2 * ch + a3 * e1
        q3 = a0 * e3 + a1 * e2 - a2 * e1 + a3 * ch
        nq = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        S[i], S[NP + i], S[2 * NP + i], S[3 * NP + i] = q0 * nq, q1 * nq, q2 * nq, q3 * nq
        _q2r(S, i)
    # filter coordinates: the centre's Euler angles (fixedwing.rot_to_euler_into), the
    # others' deviations from them (angle differences by the atan2 identities, their series
    # while small, else atan2)
    r21, r22 = S[(SR + 7) * NP], S[(SR + 8) * NP]
    r10, r00, r20 = S[(SR + 3) * NP], S[SR * NP], S[(SR + 6) * NP]
    e0c = math.atan2(r21, r22)
    e1c = math.asin(max(-1.0, min(1.0, -r20)))
    e2c = math.atan2(r10, r00)
    cpc = math.sqrt(r21 * r21 + r22 * r22)
    nbad = 0
    for i in range(NP):
        s21, s22 = S[(SR + 7) * NP + i], S[(SR + 8) * NP + i]
        s10, s00, s20 = S[(SR + 3) * NP + i], S[SR * NP + i], S[(SR + 6) * NP + i]
        cp = math.sqrt(s21 * s21 + s22 * s22)
        y0, x0 = s21 * r22 - s22 * r21, s22 * r22 + s21 * r21
        y1, x1 = r20 * cp - s20 * cpc, cp * cpc + s20 * r20
        y2, x2 = s10 * r00 - s00 * r10, s00 * r00 + s10 * r10
        S[SW * NP + i], S[(SW + 1) * NP + i] = y0, x0
        S[(SW + 2) * NP + i], S[(SW + 3) * NP + i] = y1, x1
        S[(SW + 4) * NP + i], S[(SW + 5) * NP + i] = y2, x2
        S[SE * NP + i] = _atan_series(y0 / x0)
        S[(SE + 1) * NP + i] = _atan_series(y1 / x1)
        S[(SE + 2) * NP + i] = _atan_series(y2 / x2)
        nbad += (not (abs(y0) < 0.1 * x0)) + (not (abs(y1) < 0.1 * x1)) + (not (abs(y2) < 0.1 * x2))
    if nbad:  # a deviation past the series' range (a wide attitude uncertainty): atan2
        for i in range(1, NF):
            for m in range(3):
                yy, xx = S[(SW + 2 * m) * NP + i], S[(SW + 2 * m + 1) * NP + i]
                if not (abs(yy) < 0.1 * xx):
                    S[(SE + m) * NP + i] = math.atan2(yy, xx)
    S[SE * NP], S[(SE + 1) * NP], S[(SE + 2) * NP] = e0c, e1c, e2c
    for i in range(NP):
        if va:
            t0 = S[(SX + 4) * NP + i] - S[(SX + 16) * NP + i]
            t1 = S[(SX + 5) * NP + i] - S[(SX + 17) * NP + i]
            t2 = S[(SX + 6) * NP + i] - S[(SX + 18) * NP + i]
            S[(SE + 3) * NP + i] = (
                S[SR * NP + i] * t0 + S[(SR + 3) * NP + i] * t1 + S[(SR + 6) * NP + i] * t2
            )
            S[(SE + 4) * NP + i] = (
                S[(SR + 1) * NP + i] * t0 + S[(SR + 4) * NP + i] * t1 + S[(SR + 7) * NP + i] * t2
            )
            S[(SE + 5) * NP + i] = (
                S[(SR + 2) * NP + i] * t0 + S[(SR + 5) * NP + i] * t1 + S[(SR + 8) * NP + i] * t2
            )
        else:
            for m in range(3):
                S[(SE + 3 + m) * NP + i] = S[(SX + 4 + m) * NP + i]
    # the mean: the 2 NL linear points' deviations from the centre cancel in pairs
    w = Wm[1]
    for j in range(N):
        row = (SE + j) * NP if j < 6 else (SX + 1 + j) * NP
        ref = S[row]
        s = 0.0
        if j < NANG:
            for i in range(1, NF):
                s += S[row + i]
            x[j] = us.wrap_angle(ref + w * s)
        else:
            for i in range(1, NF):
                s += S[row + i] - ref
            x[j] = ref + w * s


@njit(cache=True, error_model="numpy")
def _wrap_near(a):
    """:func:`unscented.wrap_angle` for the usual case of an angle already in [-pi, pi)."""
    return a if -math.pi <= a < math.pi else us.wrap_angle(a)


@njit(cache=True, error_model="numpy")
def hold_moments(x, H, Wc, va, full, P, var):
    """The covariance of the held points about their mean x plus the process noise so far:
    into P (``full``) or only its diagonal into var. The 2 NL linear points count as the
    centre's offset from the mean plus ``2 Wc sum dl dl^T`` (``dl`` gamma times a column)."""
    _, _, S, Dl, Qacc, D, Dlf, _, _ = H
    wc = Wc[1]
    w0 = Wc[0] + 2 * NL * wc
    wl = 2.0 * wc
    if not full:  # the diagonal only, straight from the rows of S (contiguous sums)
        for j in range(N):
            row = (SE + j) * NP if j < 6 else (SX + 1 + j) * NP
            xj = x[j]
            s = 0.0
            if j < NANG:
                ref = S[row] - xj
                d = _wrap_near(ref)
                for i in range(1, NF):
                    di = _wrap_near(ref + S[row + i])
                    s += di * di
            else:
                d = S[row] - xj
                for i in range(1, NF):
                    di = S[row + i] - xj
                    s += di * di
            var[j] = Qacc[j, j] + w0 * (d * d) + wc * s
        for r in range(NL):
            s = 0.0
            if va and r < 3:  # dv_a = R^T (dv - dw)
                for c in range(NL):
                    dr = (
                        S[(SR + r) * NP] * (Dl[c, 0] - Dl[c, 9])
                        + S[(SR + 3 + r) * NP] * (Dl[c, 1] - Dl[c, 10])
                        + S[(SR + 6 + r) * NP] * (Dl[c, 2] - Dl[c, 11])
                    )  # fmt: skip
                    s += dr * dr
            else:
                for c in range(NL):
                    s += Dl[c, r] * Dl[c, r]
            var[PERM_PRED[NZ + r]] += wl * s
        return
    for j in range(N):
        row = (SE + j) * NP if j < 6 else (SX + 1 + j) * NP
        if j < NANG:
            ref = S[row] - x[j]
            D[0, j] = _wrap_near(ref)
            for i in range(1, NF):
                D[i, j] = _wrap_near(ref + S[row + i])
        else:
            xj = x[j]
            for i in range(NF):
                D[i, j] = S[row + i] - xj
    for c in range(NL):
        for m in range(NL):
            Dlf[c, m] = Dl[c, m]
        if va:  # dv_a = R^T (dv - dw)
            for m in range(3):
                Dlf[c, m] = (
                    S[(SR + m) * NP] * (Dl[c, 0] - Dl[c, 9])
                    + S[(SR + 3 + m) * NP] * (Dl[c, 1] - Dl[c, 10])
                    + S[(SR + 6 + m) * NP] * (Dl[c, 2] - Dl[c, 11])
                )  # fmt: skip
    # sum_i w_i d_i d_i^T: the upper triangle by rows (independent sums), then mirrored
    for a in range(N):
        da = w0 * D[0, a]
        for b in range(a, N):
            P[a, b] = Qacc[a, b] + da * D[0, b]
    for i in range(1, NF):
        for a in range(N):
            da = wc * D[i, a]
            for b in range(a, N):
                P[a, b] += da * D[i, b]
    for c in range(NL):  # the l-block: states 3..8 and 12..17 (PERM_PRED[NZ:])
        for r in range(NL):
            ja, dr = PERM_PRED[NZ + r], wl * Dlf[c, r]
            for q in range(r, NL):
                P[ja, PERM_PRED[NZ + q]] += dr * Dlf[c, q]
    for a in range(N):
        for b in range(a + 1, N):
            P[b, a] = P[a, b]


def hold_blocks(dts, params) -> list[tuple[int, int]]:
    """The runs of steps ``[i, j)`` one draw of the points covers when no measurement comes,
    for steps of lengths ``dts`` (the kernel's rule: re-drawn before a step that would hold
    them longer than ``ukf_hold``; every step its own with ``"sample"``)."""
    hold = params[P_UKF_HOLD] if SCHEMES[int(params[P_UKF_SCHEME])] == "interval" else -1.0
    blocks, i0, held = [], 0, 0.0
    for i, h in enumerate(dts):
        if i > i0 and held + h > hold + 1e-9:
            blocks.append((i0, i))
            i0, held = i, 0.0
        held += h
    return blocks + [(i0, len(dts))] if len(dts) else blocks


# ----------------------------------------------------------------------------- updates
@njit(cache=True, error_model="numpy")
def _air_h(k, u, v, w, sy, cy, p):
    """The air-data h of kind k (5 pitot, 6 alpha, 7 beta) at the body airspeed (u, v, w):
    :func:`fixedwing.row_into`'s value, ``sy, cy`` the sine and cosine of the measured angle
    (computed once per update)."""
    if k == 5:
        return u
    if k == 6:
        return sy * u - cy * w
    if p[P_BFORM] != 0.0:
        return sy * u - cy * v
    b0, b1 = sy * sy, -cy * cy
    return b0 * u * u + b1 * v * v


@njit(cache=True, error_model="numpy")
def _h_a(k, za, R, p, sy, cy, Z, j):
    """h of the nonlinear kind k into Z[j] from the states it depends on, ``za`` in
    :data:`UPD_PERM` order (the angles, then v and w for the air data), R = R(za[0:3])."""
    if k == 3:
        for i in range(3):
            Z[j, i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]
        return
    t0, t1, t2 = za[3] - za[6], za[4] - za[7], za[5] - za[8]
    u = R[0, 0] * t0 + R[1, 0] * t1 + R[2, 0] * t2
    v = R[0, 1] * t0 + R[1, 1] * t1 + R[2, 1] * t2
    w = R[0, 2] * t0 + R[1, 2] * t1 + R[2, 2] * t2
    Z[j, 0] = _air_h(k, u, v, w, sy, cy, p)


@njit(cache=True, error_model="numpy")
def meas_noise(k, x, ya, p, R, Wa, y, zoff, Rm):
    """The noise of the nonlinear kind k into Rm; for the angle pseudo-measurements also
    their noise bias zoff and target y = 0 (module docstring), at the mean x. ``ya`` the
    measured angle; R, Wa work arrays."""
    if k == 3:
        for i in range(3):
            Rm[i, i] = p[P_RM] ** 2
    elif k == 5:
        Rm[0, 0] = p[P_RP] ** 2
    else:
        # the pseudo-measurement's noise at the mean airspeed (module docstring): its bias
        # b_n and variance, or the linearised noise
        measure_sigma(k, x, ya, p, R, Wa, y)
        u, vv, w = Wa[3], Wa[4], Wa[5]
        if p[P_BIASCORR] != 0.0:
            bn, var = fw.angle_noise_moments(k, u, w if k == 6 else vv, p)
            zoff[0], Rm[0, 0] = bn, var
        else:
            sig = p[P_RAL] if k == 6 else p[P_RBE]
            Rm[0, 0] = (fw.noise_jacobian_w(Wa, k, ya, p) * sig) ** 2
        y[0] = 0.0


@njit(cache=True, error_model="numpy")
def update_full(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate, innov_row, L, Xs, Z, R, Wa,
                uw):  # fmt: skip
    """The unscented update of the nonlinear kind k (measurement y, Rm and zoff zeroed) on
    all 37 points of the state-ordered Cholesky factor ("sample"). Returns (nis, accepted,
    ok) as :func:`unscented.ukf_update`."""
    m = 3 if k == 3 else 1
    if not us.cholesky_into(L, P, N):
        return math.nan, 0, False
    us.sigma_points_into(Xs, x, L, gamma, N)
    ya = y[0]
    for i in range(NS):
        measure_sigma(k, Xs[i], ya, p, R, Wa, Z[i])
    meas_noise(k, x, ya, p, R, Wa, y, zoff, Rm)
    return us.ukf_update(x, P, Xs, Z, m, y, zoff, Rm, mang, Wm, Wc, gate, innov_row, N, NANG, uw)


@njit(cache=True, error_model="numpy")
def rot_perturbed_into(R, CS, d0, d1, d2):
    """R (body -> NED) of the ZYX Euler angles ``e + d``, ``CS = [cos e_0, sin e_0, cos e_1,
    sin e_1, cos e_2, sin e_2]`` (the centre's, computed once), by the angle-addition formulas
    (:func:`fixedwing.euler_rot_into` to rounding, with no transcendental for small d)."""
    c, s = _cs_near(d0)
    cr, sr = CS[0] * c - CS[1] * s, CS[1] * c + CS[0] * s
    c, s = _cs_near(d1)
    cp, sp = CS[2] * c - CS[3] * s, CS[3] * c + CS[2] * s
    c, s = _cs_near(d2)
    cy, sy = CS[4] * c - CS[5] * s, CS[5] * c + CS[4] * s
    R[0, 0], R[0, 1], R[0, 2] = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
    R[1, 0], R[1, 1], R[1, 2] = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
    R[2, 0], R[2, 1], R[2, 2] = -sp, sr * cp, cr * cp


@njit(cache=True, error_model="numpy")
def rot_cs_into(R, CS, e0, e1, e2):
    """fixedwing.euler_rot_into(R, e0, e1, e2), keeping the sines and cosines in CS."""
    CS[0], CS[1] = math.cos(e0), math.sin(e0)
    CS[2], CS[3] = math.cos(e1), math.sin(e1)
    CS[4], CS[5] = math.cos(e2), math.sin(e2)
    rot_perturbed_into(R, CS, 0.0, 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def update_split(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate, innov, im, L, za, Z,
                 R, Rc, CS, Wa, sw):  # fmt: skip
    """The same update with the split transform ("interval"): the states it depends on
    first (:data:`UPD_PERM`, the angles first), the 2 na + 1 points that differ
    (:func:`unscented.split_update`), each as those na states (za); the points of columns
    past the angles share the centre's rotation, the others turn it by their small angle
    deviations (:func:`rot_perturbed_into`)."""
    m = 3 if k == 3 else 1
    na = UPD_NA[k]
    if not us.chol_block_into(L, P, UPD_PERM, k, na):
        return math.nan, 0, False
    ya = y[0]
    sy, cy = (math.sin(ya), math.cos(ya)) if k != 3 else (0.0, 0.0)
    rot_cs_into(Rc, CS, x[0], x[1], x[2])
    for r in range(na):
        za[r] = x[UPD_PERM[k, r]]
    _h_a(k, za, Rc, p, sy, cy, Z, np.int64(0))
    for c in range(na):
        for sg in range(2):
            g = gamma if sg == 0 else -gamma
            for r in range(na):
                za[r] = x[UPD_PERM[k, r]] + g * L[r, c]  # (L[r, c] = 0 for r < c)
            i = 1 + c + sg * na
            if c < NANG:  # the angles move: (UPD_PERM puts them first)
                rot_perturbed_into(R, CS, g * L[0, c], g * L[1, c], g * L[2, c])
                _h_a(k, za, R, p, sy, cy, Z, i)
            else:
                _h_a(k, za, Rc, p, sy, cy, Z, i)
    meas_noise(k, x, ya, p, R, Wa, y, zoff, Rm)
    return us.split_update(
        x, P, L, UPD_PERM, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, gate, innov, im, N,
        NANG, sw,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def air_group(e, t, kind, index, n_ev, gvel, gpos, mag, baro, pitot, alpha, beta, y, gk, ym,
              mk, mr, mo, im, row):  # fmt: skip
    """The air-data events (kinds 5 pitot, 6 alpha, 7 beta) from event ``e`` on that share
    its time, each kind at most once (the schedule orders them by kind): those one
    :func:`update_air` takes together. Fills their kinds ``gk`` and values ``ym`` and the
    measurement log (``mk``, ``mr``, ``mo`` from ``im``, output row ``row``); returns their
    number."""
    g = 1
    while e + g < n_ev and t[e + g] == t[e] and kind[e + g - 1] < kind[e + g] <= 7:
        g += 1
    for i in range(g):
        gk[i] = kind[e + i]
        fw.measurement_row(
            np.int8(gk[i]), index[e + i], gvel, gpos, mag, baro, pitot, alpha, beta, y
        )
        ym[i] = y[0]
        mk[im + i], mr[im + i], mo[im + i] = gk[i], index[e + i], row
    return g


@njit(cache=True, error_model="numpy")
def update_air(gk, ym, m, x, P, p, Wm, Wc, gamma, innov, im, nis, acc, L, za, Z, R, Rc, CS,
               Wa, aw, y, zoff, Rm, mang, sw):  # fmt: skip
    """The air data of one instant (``m`` kinds ``gk`` in 5 pitot, 6 alpha, 7 beta, measured
    values ``ym``) as one m-row unscented update ("interval"): the split transform on the
    states they share (the angles, v and w: :data:`UPD_PERM`), each of the 19 points
    evaluating all m rows, each row gated and reported as its own kind
    (:func:`unscented.split_update_rows`). Instead of three updates that each re-factor and
    re-draw (a different, equally valid approximation: the second and third not conditioned
    on a re-drawn transform; the same for linear h, as the noises are independent). Returns
    ok."""
    na = UPD_NA[5]
    if not us.chol_block_into(L, P, UPD_PERM, np.int8(5), na):
        return False
    for i in range(m):  # sines and cosines of the measured angles, once
        aw[i], aw[3 + i] = (math.sin(ym[i]), math.cos(ym[i])) if gk[i] != 5 else (0.0, 0.0)
    rot_cs_into(Rc, CS, x[0], x[1], x[2])
    for r in range(na):
        za[r] = x[UPD_PERM[5, r]]
    _h_air(gk, m, za, Rc, p, aw, Z, np.int64(0))
    for c in range(na):
        for sg in range(2):
            g = gamma if sg == 0 else -gamma
            for r in range(na):
                za[r] = x[UPD_PERM[5, r]] + g * L[r, c]  # (L[r, c] = 0 for r < c)
            i = 1 + c + sg * na
            if c < NANG:  # the angles move: (UPD_PERM puts them first)
                rot_perturbed_into(R, CS, g * L[0, c], g * L[1, c], g * L[2, c])
                _h_air(gk, m, za, R, p, aw, Z, i)
            else:
                _h_air(gk, m, za, Rc, p, aw, Z, i)
    # the noise at the mean airspeed (meas_noise): v_a = R^T (v - w) at x
    for i in range(3):
        Wa[i] = x[3 + i] - x[15 + i]
    for i in range(3):
        Wa[3 + i] = Rc[0, i] * Wa[0] + Rc[1, i] * Wa[1] + Rc[2, i] * Wa[2]
    for i in range(m):
        k = gk[i]
        mang[i] = False
        for j in range(m):
            Rm[i, j] = 0.0
        zoff[i] = 0.0
        y[i] = ym[i] if k == 5 else 0.0
        if k == 5:
            Rm[i, i] = p[P_RP] ** 2
        elif p[P_BIASCORR] != 0.0:
            zoff[i], Rm[i, i] = fw.angle_noise_moments(k, Wa[3], Wa[5] if k == 6 else Wa[4], p)
        else:
            sig = p[P_RAL] if k == 6 else p[P_RBE]
            Rm[i, i] = (fw.noise_jacobian_w(Wa, k, ym[i], p) * sig) ** 2
        aw[6 + i] = p[P_GATE + k - 1]
    return us.split_update_rows(
        x, P, L, UPD_PERM, np.int8(5), na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, aw[6:9],
        innov, im, nis, acc, N, NANG, sw,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def _h_air(gk, m, za, R, p, aw, Z, j):
    """The m air-data rows of kinds gk into Z[j] from ``za`` (:data:`UPD_PERM` order: the
    angles, v, w), R = R(za[0:3]); the body airspeed once for all rows."""
    t0, t1, t2 = za[3] - za[6], za[4] - za[7], za[5] - za[8]
    u = R[0, 0] * t0 + R[1, 0] * t1 + R[2, 0] * t2
    v = R[0, 1] * t0 + R[1, 1] * t1 + R[2, 1] * t2
    w = R[0, 2] * t0 + R[1, 2] * t1 + R[2, 2] * t2
    for i in range(m):
        Z[j, i] = _air_h(gk[i], u, v, w, aw[i], aw[3 + i], p)


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, error_model="numpy")
def _loop(t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, p):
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
    # weights of the scaled unscented transform (unscented.ukf_weights)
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
    za = np.zeros(N)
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
    interval = p[P_UKF_SCHEME] == 1.0
    hold_max = p[P_UKF_HOLD] + 1e-9
    H = hold_work()
    # the hold_* flags as np.bool_, not literal True / False: literal arguments compile one
    # specialisation per value, these one for both UKFs
    va, full, part = np.bool_(False), np.bool_(True), np.bool_(False)
    Qacc = H[HQ]
    sw = us.split_work(N)
    var = np.zeros(N)
    gk = np.zeros(3, np.int64)  # the air data of one instant (update_air)
    ym = np.zeros(3)
    aw = np.zeros(9)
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
                    ok = _predict(x, P, gm, am, p, h, est, Wm, Wc, gamma, L, Xs, D, xs, R)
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
                add_process_noise(Qacc, x, p, h, est, R)
                held += h
        tc = t[e]
        k = kind[e]
        if ok and k == 0:
            cur = index[e]
            if not has_pitot:  # no pitot: the estimated airspeed decides (Section IV)
                s = 0.0
                for i in range(3):
                    s += (x[3 + i] - x[15 + i]) ** 2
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
                m = air_group(e, t, kind, index, n_ev, gvel, gpos, mag, baro, pitot, alpha,
                              beta, y, gk, ym, mk, mr, mo, im, cur + 1)  # fmt: skip
                ok = update_air(gk, ym, m, x, P, p, Wm, Wc, gamma, innov, im, nis, acc_, L,
                                za, Z, R, Rc, CS, Wa, aw, y, zoff, Rm, mang, sw)  # fmt: skip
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
            if k == 1 or k == 2 or k == 4:  # linear: the UKF update is the Kalman update
                m = 3 if k != 4 else 1
                for i in range(m):
                    idx[i] = (3 if k == 1 else 6) + i if k != 4 else 8
                    Rm[i, i] = p[(P_RV if k == 1 else P_RX) + i] ** 2 if k != 4 else p[P_RB] ** 2
                if interval:
                    v, a, ok = us.kf_select_fast(x, P, idx, m, y, Rm, gate, innov, im, N, NANG, sw)
                else:
                    v, a, ok = us.kf_select_update(
                        x, P, idx, m, y, Rm, gate, innov[im], N, NANG, uw
                    )
            elif interval:
                v, a, ok = update_split(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate,
                                        innov, im, L, za, Z, R, Rc, CS, Wa, sw)  # fmt: skip
            else:
                v, a, ok = update_full(k, x, P, y, zoff, Rm, mang, p, Wm, Wc, gamma, gate,
                                       innov[im], L, Xs, Z, R, Wa, uw)  # fmt: skip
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
    """The unscented prediction in plain numpy (all 37 sigma points, vectorised over them,
    dense matrices, scipy rotations): the reference of the kernel's for the benchmark and the
    tests.

    Parameters
    ----------
    x : (18,) state, P : (18, 18), gyro (rad/s), accel (m/s^2) : (3,) or (k, 3) samples,
    params : the kernel's parameter array, dt : s, scalar or (k,), wind_on : wind process
    noise on. ``"interval"`` (in params): one draw held over the k samples (along the Cholesky
    factor in :data:`PERM_PRED` order; every point integrated through every sample; the ``Q
    dt`` of each sample, at its mean, summed); ``"sample"``: re-drawn (state order) before
    each.

    Returns
    -------
    (x, P) after the samples (new arrays).
    """
    return _np_predict(x, P, gyro, accel, params, dt, wind_on, "v", _np_q)


def _np_q(xm, p, wind_on):
    """Q (per second) of eq. 7 at the mean xm (module docstring)."""
    sr, cr, tp, cp = math.sin(xm[0]), math.cos(xm[0]), math.tan(xm[1]), math.cos(xm[1])
    Wi = np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])
    Q = np.zeros((N, N))
    Q[0:3, 0:3] = p[P_SG] ** 2 * Wi @ Wi.T
    Q[3:6, 3:6] = p[P_SA] ** 2 * np.eye(3)
    Q[9:12, 9:12] = p[P_SBG] ** 2 * np.eye(3)
    Q[12:15, 12:15] = p[P_SBA] ** 2 * np.eye(3)
    Q[15:18, 15:18] = p[P_SW] ** 2 * np.eye(3) * wind_on
    return Q


def _np_predict(x, P, gyro, accel, p, dt, wind_on, variant, qfun):
    """:func:`step_numpy` of either UKF (``variant`` "v" or "va", ``qfun`` its Q)."""
    g, a = np.atleast_2d(gyro), np.atleast_2d(accel)
    dts = np.broadcast_to(np.asarray(dt, dtype=np.float64), (len(g),))
    Wm, Wc, gamma = us.ukf_weights(N, p[P_UKF_ALPHA], p[P_UKF_BETA], p[P_UKF_KAPPA])
    interval = SCHEMES[int(p[P_UKF_SCHEME])] == "interval"
    order = PERM_PRED if interval else np.arange(N)
    for i in range(len(g)):
        if i == 0 or not interval:
            L = np.empty((N, N))
            L[order] = np.linalg.cholesky(P[np.ix_(order, order)])
            X = np.concatenate([x[None], x + gamma * L.T, x - gamma * L.T])
            Qs = np.zeros((N, N))
        X = _np_propagate_sigma(X, g[i], a[i], p, dts[i], variant)
        Qs = Qs + qfun(_np_mean(X, Wm), p, wind_on) * dts[i]
        if not interval or i == len(g) - 1:
            x, Pn = _np_ut(X, Wm, Wc)
            P = Pn + Qs
    return x, P


def _np_wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _np_mean(X, Wm, nang=NANG):
    """Unscented mean of the rows of X (first nang columns angles, about the first row)."""
    d0 = X - X[0]
    d0[:, :nang] = _np_wrap(d0[:, :nang])
    xm = X[0] + Wm @ d0
    xm[:nang] = _np_wrap(xm[:nang])
    return xm


def _np_ut(X, Wm, Wc, nang=NANG):
    """Unscented mean and covariance of the rows of X (first nang columns angles)."""
    xm = _np_mean(X, Wm, nang)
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
