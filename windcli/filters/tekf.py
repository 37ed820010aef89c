"""``tekf``: the translational EKF of paper 001 (eq. 37), cascaded to the autopilot's attitude.

Model. Paper 001 writes eq. 37 in the state ``(x, v_r, d)`` with the body-frame air-relative
velocity ``v_r = R^T (v - C d)``::

    x_dot   = R v_r + C d
    v_r_dot = v_r x omega + R^T g - f_c b3 / m + f_d(v_r) / m
    d_dot   = A d

Here the state is ``(x, v, d)`` with ``v = R v_r + C d`` the NED ground velocity. That is the
same system (differentiate ``v``: ``v_dot = R (S(omega) v_r + v_r_dot) + C A d`` and the
``v_r x omega`` term cancels ``R S(omega) v_r``), but it needs no angular rate: the attitude
stream gives ``R`` and the filter is cascaded to it exactly as the paper says, without a
gyro or a differentiated attitude. With windcli's conventions (NED, body FRD, wind blowing TO,
drag ``f_d = d0 - (D1 v_r + D2 |v_r| v_r)`` opposing ``v_r``)::

    x_dot = v
    v_dot = g e3 + R (f_d(v_r) - f_c e3) / m,     v_r = R^T (v - C d)
    d_dot = A d

with ``C = I`` (``d`` is the wind, m = 3) and ``A`` from the config (default 0, Section IV).
Inputs (at the attitude rate): ``R`` from roll, pitch, yaw and ``f_c`` from the calibration's
thrust model (eq. 34 polynomial from the motors' PWM and the battery voltage, or the eq. 33
projection), held between attitude samples. Measurements: GPS position (``gps_pos``, NED from
lat/lon/alt about the flight origin) and, optionally, GPS velocity (``gps_vel``).

Discretisation between events with the true dt (sub-stepped at ``max_step``): Euler for the
state, ``F = I + J dt``, ``P <- F P F^T + Q dt`` with ``Q = diag(q_pos^2 I, q_vel^2 I,
q_wind^2 I)`` (continuous white-noise intensities). Updates: Joseph form, symmetrised;
an innovation whose NIS exceeds the chi-square gate is rejected (counted, not applied).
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
    drag_force,
    drag_jacobian,
    fill_model_params,
    finite,
    gate_threshold,
    gps_ned,
    inv3,
    kernel_outputs,
    thrust_input,
)
from windcli.filters.runner import FilterError, Prepared
from windcli.models.drag import euler_to_rotmat
from windcli.models.thrust import G, PolynomialThrust, ProjectionThrust  # noqa: F401 (G: the model's gravity)

NAME = "tekf"
VEHICLE = "multirotor"
DESCRIPTION = "translational EKF of paper 001 eq. 37: logged attitude + thrust/drag models, GPS"
NEEDS = ("attitude", "gps")
INPUTS = ("R", "thrust")
MEASUREMENTS = ("gps_pos", "gps_vel")
MEAS_DIMS = (3, 3)
#: what to try when a kind is flagged (windcli.filters.health): the GPS is the only aiding,
#: so its innovations also carry the thrust/drag model's errors
HEALTH_HINTS = {
    "gps_pos": "the thrust/drag calibration does not fit this flight, the wind changes faster "
    "than q_wind allows, or the GPS noise is wrong: re-run windcli calibrate on a hover of this "
    "vehicle, or try a larger q_wind or gps_pos_std in --config",
    "gps_vel": "the thrust/drag calibration does not fit this flight, or GPS latency or a wrong "
    "GPS velocity noise: re-run windcli calibrate, or try a larger gps_vel_std or "
    "use_gps_vel = false in --config",
}
STATES = ("pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d", "wind_n", "wind_e", "wind_d")
STATE_UNITS = ("m",) * 3 + ("m/s",) * 6
NX = 9

# params layout
P_QPOS, P_QVEL, P_QWIND, P_RPOS, P_RVEL, P_GATE_POS, P_GATE_VEL, P_MAXSTEP = (
    32,
    33,
    34,
    35,
    38,
    41,
    42,
    43,
)
N_PARAMS = 44


@dataclass
class Config:
    """TEKF settings. Defaults: P0 of paper 001 Section IV-E (1^2 on every state), A = 0,
    C = I (Section IV-D); noise levels are windcli's choice (the paper gives none for the
    TEKF), set for a 5 Hz u-blox-class GPS and the turbulence of a hover in 5-10 m/s wind
    (q_wind 0.45: on the sample hover with its fitted calibration wind RMSE N/E ~0.7/0.6 m/s
    with a NEES per component near 1; 0.3 gave 0.80/0.64 and NEES 2.0).

    Attributes
    ----------
    q_pos : float
        Position process noise, m/sqrt(s).
    q_vel : float
        Acceleration (thrust, drag and attitude model error), m/s^2/sqrt(s).
    q_wind : float
        Wind random walk (the turbulent component), m/s/sqrt(s).
    gps_pos_std : tuple
        GPS position noise N, E, D, m.
    gps_vel_std : tuple
        GPS velocity noise N, E, D, m/s.
    use_gps_vel : bool
        Also update on the GPS velocity.
    p0_std : tuple
        Initial std of position, velocity, wind (m, m/s, m/s).
    wind0 : tuple
        Initial wind estimate (N, E, D), m/s.
    A : tuple
        Wind dynamics matrix (3x3 row-major, 1/s); default 0 (constant wind + noise).
    gate_probability : float
        An update is rejected when its NIS exceeds the chi-square quantile of ``1 - p``
        (0 disables the gate).
    max_step : float
        Longest propagation step, s (longer gaps are sub-stepped).
    """

    q_pos: float = 0.02
    q_vel: float = 0.3
    q_wind: float = 0.45
    gps_pos_std: tuple[float, float, float] = (0.2, 0.2, 0.4)
    gps_vel_std: tuple[float, float, float] = (0.1, 0.1, 0.15)
    use_gps_vel: bool = False
    p0_std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    wind0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    A: tuple[float, ...] = (0.0,) * 9
    gate_probability: float = 1e-6
    max_step: float = 0.05


def needs(calibration) -> tuple[str, ...]:
    """attitude + gps, and motors + battery when the thrust model is the polynomial."""
    if isinstance(calibration.thrust, PolynomialThrust):
        return NEEDS + ("motors", "battery")
    return NEEDS


# ----------------------------------------------------------------------------- prepare
def params_array(calibration, config: Config) -> np.ndarray:
    p = np.zeros(N_PARAMS)
    fill_model_params(p, calibration, config.A)
    p[P_QPOS], p[P_QVEL], p[P_QWIND] = config.q_pos, config.q_vel, config.q_wind
    p[P_RPOS : P_RPOS + 3] = config.gps_pos_std
    p[P_RVEL : P_RVEL + 3] = config.gps_vel_std
    p[P_GATE_POS] = p[P_GATE_VEL] = gate_threshold(config.gate_probability)
    p[P_MAXSTEP] = config.max_step
    return p


def prepare(flight, calibration, config: Config) -> Prepared:
    """Inputs at the attitude rate, GPS measurements, x0, P0 and params, vectorised."""
    att = flight["attitude"]
    t = att.t
    roll, pitch, yaw = (np.asarray(att[k], dtype=np.float64) for k in ("roll", "pitch", "yaw"))
    R = euler_to_rotmat(roll, pitch, yaw).reshape(-1, 9)
    fc = thrust_input(flight, calibration, t, roll, pitch)
    okin = np.all(np.isfinite(R), axis=1) & np.isfinite(fc)
    dropped = {}
    if not okin.all():  # an input row that cannot propagate: drop it (hold the previous one)
        dropped["input"] = int(np.count_nonzero(~okin))
        t, R, fc = t[okin], R[okin], fc[okin]
    tg, pos = gps_ned(flight)
    meas = {}
    mp = np.column_stack([tg, pos])
    ok = np.all(np.isfinite(mp), axis=1)
    dropped["gps_pos"] = int(np.count_nonzero(~ok))
    meas["gps_pos"] = mp[ok]
    gps = flight["gps"]
    has_vel = all(f"vel_{a}" in gps for a in "ned")
    if config.use_gps_vel:
        if not has_vel:
            raise FilterError("use_gps_vel is set but the gps stream has no vel_n/e/d")
        mv = np.column_stack([gps.t] + [gps[f"vel_{a}"] for a in "ned"]).astype(np.float64)
        ok = np.all(np.isfinite(mv), axis=1)
        dropped["gps_vel"] = int(np.count_nonzero(~ok))
        meas["gps_vel"] = mv[ok]
    s = np.asarray(config.p0_std, dtype=np.float64)
    P0 = np.diag(np.repeat(s**2, 3))
    x0 = np.zeros(NX)
    info = {"dropped": dropped, "derived": {"thrust": fc}, "gps_vel": has_vel}
    info["gps_v"] = (
        np.column_stack([gps.t] + [gps[f"vel_{a}"] for a in "ned"]).astype(np.float64)
        if has_vel
        else None
    )
    prep = Prepared({"t": t, "R": R, "thrust": fc}, meas, x0, P0, params_array(calibration, config))
    prep.info = info
    return prep


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """x0 at the first event: GPS position (and velocity when logged) there, ``wind0``."""
    x0 = np.zeros(NX)
    mp = prep.measurements["gps_pos"]
    for j in range(3):
        x0[j] = np.interp(t0, mp[:, 0], mp[:, 1 + j])
    gv = prep.info.get("gps_v")
    if gv is not None:
        ok = np.all(np.isfinite(gv), axis=1)
        if ok.any():
            for j in range(3):
                x0[3 + j] = np.interp(t0, gv[ok, 0], gv[ok, 1 + j])
    x0[6:9] = config.wind0
    return x0


# ----------------------------------------------------------------------------- model (numba)
@njit(cache=True, error_model="numpy")
def dynamics(x, Rf, fc, p):
    """x_dot of the state (pos, vel, wind) for rotation R (row-major 9) and thrust fc."""
    m, g = p[P_MASS], p[P_G]
    dv = np.empty(3)
    for i in range(3):
        dv[i] = x[3 + i] - x[6 + i]
    vr = np.empty(3)
    for i in range(3):
        vr[i] = Rf[i] * dv[0] + Rf[3 + i] * dv[1] + Rf[6 + i] * dv[2]  # R^T dv
    fd = drag_force(vr, p)
    fd[2] -= fc
    f = np.empty(NX)
    for i in range(3):
        f[i] = x[3 + i]
        f[3 + i] = (Rf[3 * i] * fd[0] + Rf[3 * i + 1] * fd[1] + Rf[3 * i + 2] * fd[2]) / m
        s = 0.0
        for j in range(3):
            s += p[P_A + 3 * i + j] * x[6 + j]
        f[6 + i] = s
    f[5] += g
    return f


@njit(cache=True, error_model="numpy")
def jacobian(x, Rf, fc, p):
    """d x_dot / d x (9 x 9)."""
    m = p[P_MASS]
    dv = np.empty(3)
    for i in range(3):
        dv[i] = x[3 + i] - x[6 + i]
    vr = np.empty(3)
    for i in range(3):
        vr[i] = Rf[i] * dv[0] + Rf[3 + i] * dv[1] + Rf[6 + i] * dv[2]
    Jd = drag_jacobian(vr, p)
    # M = R Jd R^T / m
    T = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Jd[i, k] * Rf[3 * j + k]  # Jd R^T
            T[i, j] = s
    M = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Rf[3 * i + k] * T[k, j]
            M[i, j] = s / m
    F = np.zeros((NX, NX))
    for i in range(3):
        F[i, 3 + i] = 1.0
        for j in range(3):
            F[3 + i, 3 + j] = M[i, j]
            F[3 + i, 6 + j] = -M[i, j]
            F[6 + i, 6 + j] = p[P_A + 3 * i + j]
    return F


@njit(cache=True, error_model="numpy")
def _propagate(x, P, Rf, fc, p, dt):
    """Euler step of the state, first-order transition of P, with process noise."""
    f = dynamics(x, Rf, fc, p)
    F = jacobian(x, Rf, fc, p)
    for i in range(NX):
        for j in range(NX):
            F[i, j] *= dt
        F[i, i] += 1.0
    for i in range(NX):
        x[i] += f[i] * dt
    FP = F @ P
    Pn = FP @ F.T
    qp, qv, qw = p[P_QPOS] ** 2 * dt, p[P_QVEL] ** 2 * dt, p[P_QWIND] ** 2 * dt
    for i in range(3):
        Pn[i, i] += qp
        Pn[3 + i, 3 + i] += qv
        Pn[6 + i, 6 + i] += qw
    for i in range(NX):
        for j in range(NX):
            P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])


@njit(cache=True, error_model="numpy")
def update_block(x, P, z, off, rstd, gate, innov_out):
    """Update on a direct measurement of states off..off+2 (H = [0 I 0]); Joseph form.

    Returns (nis, accepted, ok): ok False when S is singular or not finite.
    """
    nu = np.empty(3)
    for i in range(3):
        nu[i] = z[i] - x[off + i]
        innov_out[i] = nu[i]
    S = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            S[i, j] = P[off + i, off + j]
        S[i, i] += rstd[i] ** 2
    Si, det = inv3(S)
    if not (det > 0.0) or not np.isfinite(det):
        return math.nan, 0, False
    nis = 0.0
    for i in range(3):
        for j in range(3):
            nis += nu[i] * Si[i, j] * nu[j]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    # K = P H^T S^-1 (NX x 3)
    K = np.zeros((NX, 3))
    for i in range(NX):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += P[i, off + k] * Si[k, j]
            K[i, j] = s
    for i in range(NX):
        s = 0.0
        for j in range(3):
            s += K[i, j] * nu[j]
        x[i] += s
    # Joseph: (I - K H) P (I - K H)^T + K R K^T
    IKH = np.eye(NX)
    for i in range(NX):
        for j in range(3):
            IKH[i, off + j] -= K[i, j]
    Pn = IKH @ P @ IKH.T
    for i in range(NX):
        for j in range(NX):
            s = 0.0
            for k in range(3):
                s += K[i, k] * rstd[k] ** 2 * K[j, k]
            Pn[i, j] += s
    for i in range(NX):
        for j in range(NX):
            P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def kernel(t, kind, index, R, thrust, pos, vel, x0, P0, params):
    """The whole TEKF loop over the schedule; returns runner.KERNEL_OUTPUTS."""
    n_in = R.shape[0]
    n_ev = t.shape[0]
    X, STD, mk, mr, mo, nis, acc, innov, status = kernel_outputs(kind, n_in, NX, 3)
    x = x0.copy()
    P = P0.copy()
    for i in range(NX):
        for j in range(NX):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    rpos = params[P_RPOS : P_RPOS + 3].copy()
    rvel = params[P_RVEL : P_RVEL + 3].copy()
    max_step = params[P_MAXSTEP]
    cur = -1
    tc = t[0]
    im = 0
    z = np.empty(3)
    for e in range(n_ev):
        dt = t[e] - tc
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for _ in range(nsub):
                _propagate(x, P, R[cur], thrust[cur], params, h)
        tc = t[e]
        k = kind[e]
        ok = True
        if k == 0:
            cur = index[e]
            for i in range(NX):
                X[cur, i] = x[i]
                STD[cur, i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
        else:
            r = index[e]
            mk[im], mr[im], mo[im] = k, r, cur + 1
            if k == 1:
                for i in range(3):
                    z[i] = pos[r, 1 + i]
                v, a, ok = update_block(x, P, z, 0, rpos, params[P_GATE_POS], innov[im])
            else:
                for i in range(3):
                    z[i] = vel[r, 1 + i]
                v, a, ok = update_block(x, P, z, 3, rvel, params[P_GATE_VEL], innov[im])
            nis[im], acc[im] = v, a
            im += 1
        if not ok or not finite(x, P):
            status[0], status[1], status[2] = 1.0, e, t[e]
            return X, STD, mk[:im], mr[:im], mo[:im], nis[:im], acc[:im], innov[:im], status
    return X, STD, mk, mr, mo, nis, acc, innov, status


# ----------------------------------------------------------------------------- measurements
#: first state each measurement kind observes directly (the kernel's H = [0 I 0] blocks)
MEAS_OFFSETS = (0, 3)


def measurement(kind: str, x: np.ndarray) -> np.ndarray:
    """h(x) of a measurement kind: GPS position (x[0:3]) or GPS velocity (x[3:6])."""
    o = MEAS_OFFSETS[MEASUREMENTS.index(kind)]
    return np.asarray(x, dtype=np.float64)[o : o + 3].copy()


def measurement_jacobian(kind: str, x: np.ndarray | None = None) -> np.ndarray:
    """H = dh/dx (3 x 9) of a measurement kind, as the kernel's update applies it."""
    H = np.zeros((3, NX))
    o = MEAS_OFFSETS[MEASUREMENTS.index(kind)]
    H[:, o : o + 3] = np.eye(3)
    return H
