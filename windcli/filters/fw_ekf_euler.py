"""``fw-ekf-euler``: the conventional EKF of paper 002 as printed, on Euler angles.

The paper compares its IEKF with "a conventional EKF" (Section 5) without writing it down.
What the text fixes: the state has ``n = 15`` components (eq. 3) although it lists ``R_IB``,
so the attitude is the three Euler angles ``Theta = (phi, theta, psi)`` of eqs. 9-10; the
initial estimate ``Theta_0 = (4 pi/3, 5 pi/4, 7 pi/6)`` is given as Euler angles; ``P(0) =
I_15``; and the output ``y`` has ``q = 18`` components (eq. 4) with ``R = sigma_v^2 I_18``,
i.e. X (3), **the 9 entries of R_IB**, v_r (3) and omega (3). This filter is that EKF:

State ``x = (X, Theta, v_r, omega, V_w)`` (15, NED m, ZYX roll/pitch/yaw rad, body m/s, body
rad/s, NED m/s), all errors additive (``x = x_hat + dx``, ``Theta = Theta_hat + dTheta``)::

    X_dot     = R(Theta) v_r + V_w                          (1a, R of eq. 10)
    Theta_dot = L(Theta) omega = E(Theta)^-1 omega          (9)
    v_r_dot   = v_r x omega + f_A + R(Theta)^T g e3         (1c)
    omega_dot = I^-1 (I omega x omega) + m_A                (1d)
    V_w_dot   = 0                                           (1e)

``L = [[1, s_phi t_theta, c_phi t_theta], [0, c_phi, -s_phi], [0, s_phi / c_theta, c_phi /
c_theta]]``. Measurements (eq. 4): ``gps_pos`` X, ``attitude`` ``vec R(Theta)`` (9, row
major, from the autopilot's attitude), ``airdata`` v_r, ``gyro`` omega.

**Why the 9 entries and not Euler angles.** The paper's output is ``R_IB`` (eq. 4) counted
as 9 numbers (``q = 18``, ``R = sigma_v^2 I_18``). It also has the practical merit that
needs no angle wrapping: ``R(Theta)`` is 2 pi-periodic in every angle, so the innovation
``vec(y_R) - vec R(Theta_hat)`` is well defined on any branch of the Euler angles (the
paper's ``theta_0 = 5 pi/4`` lies on the non-canonical branch ``|theta| > pi/2``, which the
filter keeps: ``(phi + pi, pi - theta, psi + pi)`` is the same rotation). An Euler-angle
measurement would need wrapping and a branch choice at every update, and an innovation of 2 pi
near yaw = +-pi. Noise: ``attitude_std`` on each entry, as printed (sigma_v for every output
component). A rotation-vector noise ``d`` moves the entries by ``S(d) R`` with ``|S(d) R|_F^2 =
2 |d|^2``, so 9 entries of std ``s`` carry the information of a rotation vector of std ``s /
sqrt(2)``: at the same ``attitude_std`` this EKF weights the attitude sqrt(2) more than
``fw-iekf`` / ``fw-ekf`` do (their attitude is the 3-component rotation vector). The attitude
NIS then has 9 components of which only 3 are excited (the noise lies in the tangent space):
its mean is about ``6 s_true^2 / s^2``, not 9.

Jacobians (derived here, checked against central differences in
``tests/test_fw_ekf_euler.py``): with ``a = (0, c_phi, -s_phi)`` (``dR/dtheta = R S(a)``),
``dR/dphi = R S(e1)``, ``dR/dpsi = S(e3) R``, ``k = q s_phi + r c_phi``::

    dX_dot/dTheta     = [R (e1 x v_r), R (a x v_r), e3 x (R v_r)],  dX_dot/dv_r = R,
                        dX_dot/dV_w = I
    dTheta_dot/dphi   = ((q c_phi - r s_phi) t_theta, -k, (q c_phi - r s_phi) / c_theta)
    dTheta_dot/dtheta = (k / c_theta^2, 0, k s_theta / c_theta^2),  dTheta_dot/domega = L
    dv_dot/dTheta     = g [(0, c_theta c_phi, -c_theta s_phi), (-c_theta, -s_theta s_phi,
                        -s_theta c_phi), 0],  dv_dot/dv_r = -S(omega), dv_dot/domega = S(v_r)
    domega_dot/domega = M(omega) = I^-1 (S(I omega) - S(omega) I)
    H_attitude        = [vec(R S(e1)), vec(R S(a)), vec(S(e3) R)]   (9 x 3, on dTheta)

and the selections of eq. 12 for the other kinds. Unlike fw-ekf's, this A depends on the
Euler angles through ``L`` and its derivatives, which grow like ``1 / cos(theta)^2``.

**Gimbal lock** (``cos(theta) = 0``, pitch +-90 deg): ``L`` is singular there. Wherever
``|cos(theta)|`` falls below :data:`COS_MIN` (cos 89.5 deg, i.e. within 0.5 deg of the pole)
it is replaced by ``+-COS_MIN`` in ``L`` and in the Jacobian (the Euler rates are then
bounded by ``|omega| / COS_MIN``, 115 |omega|), so the state and covariance stay finite and the
filter does not crash; near the pole the Euler coordinates are ill-conditioned (the attitude
measurement does not separate phi from psi there) and the estimate degrades until the pitch
leaves the band. ``tests/test_fw_ekf_euler.py`` flies a vertical loop through +-90 deg.
Each angle of the state is wrapped into [-pi, pi) after every step and update (R, L and
their derivatives are 2 pi-periodic, so neither the model nor P changes). The output
``roll``, ``pitch``, ``yaw`` are the canonical ZYX angles of ``R(Theta_hat)`` (pitch in
[-pi/2, pi/2]), comparable with the truth; their ``*_std`` are those of the Euler-angle
errors (the same on either branch).

Measured (Fig. 3's set-up: the paper's start, Q, R; report seeds 1000-1019, 60 s helices,
``python benchmarks/helix_campaign.py -n 20 --seed0 1000 --extra fw-ekf-euler``): 3-D wind
RMSE after 10 s 5.69 m/s against fw-iekf's 5.78 and fw-ekf's 5.84, lower than fw-iekf's in
20/20 runs, transient (0-5 s) lower in 19/20: in turbulence the paper's "IEKF lower than the
EKF" does not reproduce against this EKF either. With the attitude information equalised
(entries' std 0.01 sqrt(2)) it ties with fw-iekf (10/20 runs each way); on noiseless
constant-wind helices fw-iekf converges about ten times faster (RMS over 0.2-5 s 0.036 vs
0.34 m/s, 20/20 runs): ``benchmarks/fig3_euler_checks.py``.

Everything else is fw-ekf's (:mod:`windcli.filters.se3wind`): the config (``model =
"paper"`` / ``"realistic"``, ``q_gust``, the noises, P(0)), :func:`se3wind.prepare` (inputs
f_A, m_A, the four kinds), Q (``P += Q dt``, the gust drive correlating dv and dV by ``-R^T``
as in fw-ekf's body-frame v_r error) and the loop (Euler step, ``Phi = I + A dt`` over A's
structural non-zeros, Joseph form). The kernel is its own (not a third mode of se3wind's):
the 9-component update, the 15-component state without a quaternion and the
state-dependent H would have touched every function of that kernel and widened its
innovation output. No heap allocation per event.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from windcli.filters import se3wind as _s
from windcli.filters.common import (
    finite,
    gate_threshold,
    kernel_outputs,
    propagate_sparse,
    skew_into,
    sparse_pattern,
)
from windcli.filters.runner import Prepared
from windcli.filters.se3wind import (  # noqa: F401 (the shared model, re-exported)
    HEALTH_HINTS,
    INPUTS,
    MEASUREMENTS,
    NEEDS,
    P_G,
    P_GATE,
    P_GATE_RECOVER,
    P_GATE_START,
    P_GUST,
    P_MAXSTEP,
    P_QPOS,
    P_RATT,
    P_ROM,
    P_RPOS,
    P_RVR,
    P_RVRY,
    PAPER_INITIAL,
    STATE_UNITS,
    STATES,
    Config,
    _euler_jacobian_into,
    _euler_term_into,
)

NAME = "fw-ekf-euler"
VEHICLE = "fixedwing"
DESCRIPTION = (
    "paper 002's conventional EKF as printed: Euler-angle attitude, additive errors, the 9 "
    "entries of R_IB measured; same model, sensors, Q and R as fw-iekf"
)
MODE_EULER = 2  # se3wind's modes are 0 (invariant) and 1 (multiplicative)
MEAS_DIMS = (3, 9, 3, 3)
MAX_DIM = 9
#: the probe's body-z std (se3wind keeps one per body axis: x P_RVR, y P_RVRY, z P_RVRZ)
P_RVRZ = _s.P_RVRZ
NX = NE = 15  # X, Theta, v_r, omega, V_w (state and additive error alike)
#: |cos(pitch)| floor in L(Theta) and its Jacobian: cos(89.5 deg) (module docstring)
COS_MIN = math.cos(math.radians(89.5))


def params_array(config: Config, inertia=None) -> np.ndarray:
    """se3wind's parameter array (mode 2); the attitude gate on chi-square(9)."""
    p = _s.params_array(config, MODE_EULER, inertia)
    p[P_GATE + 1] = gate_threshold(config.gate_probability, 9)
    return p


def rotmat_entries(q) -> np.ndarray:
    """Quaternions (n, 4) -> the 9 entries of R_IB, row major (n, 9)."""
    from windcli.geometry import quat_to_rotmat

    return np.asarray(quat_to_rotmat(q), dtype=np.float64).reshape(-1, 9)


def prepare(flight, calibration, config: Config) -> Prepared:
    """:func:`windcli.filters.se3wind.prepare` with the attitude as the 9 entries of R_IB,
    the Euler-angle initial state and the 9-dof attitude gate."""
    prep = _s.prepare(flight, calibration, config, MODE_EULER)
    # se3wind's params as prepared (noise read from the log, the widened probe axes): only the
    # attitude gate differs (9 dof)
    prep.params[P_GATE + 1] = gate_threshold(config.gate_probability, 9)
    if "attitude" in prep.measurements:
        a = prep.measurements["attitude"]
        prep.measurements["attitude"] = np.column_stack([a[:, 0], rotmat_entries(a[:, 1:5])])
    prep.x0 = initial_state(prep, float(prep.inputs["t"][0]), config)
    return prep


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """x0 (15) at ``t0`` (sets P0): as fw-ekf's, the attitude as Euler angles:
    ``config.x0_euler`` exactly as given (any branch, e.g. Section 5's pitch 5 pi/4), else
    the canonical ZYX angles of the log's attitude."""
    from windcli.geometry import quat_to_euler

    x16 = _s.initial_state(prep, t0, config)
    th = (
        np.asarray(config.x0_euler, dtype=np.float64)
        if config.x0_euler is not None
        else np.array(quat_to_euler(x16[3:7]), dtype=np.float64)
    )
    return np.concatenate([x16[0:3], th, x16[7:16]])


# ----------------------------------------------------------------------------- numba model
@njit(cache=True, error_model="numpy")
def _rot_into(th, R):
    """R <- R_IB(Theta) of eq. 10 (ZYX: R = Rz(psi) Ry(theta) Rx(phi))."""
    sf, cf = math.sin(th[0]), math.cos(th[0])
    st, ct = math.sin(th[1]), math.cos(th[1])
    sp, cp = math.sin(th[2]), math.cos(th[2])
    R[0, 0] = ct * cp
    R[0, 1] = cp * st * sf - cf * sp
    R[0, 2] = cp * st * cf + sf * sp
    R[1, 0] = ct * sp
    R[1, 1] = sf * st * sp + cf * cp
    R[1, 2] = st * cf * sp - sf * cp
    R[2, 0] = -st
    R[2, 1] = ct * sf
    R[2, 2] = ct * cf


@njit(cache=True, error_model="numpy")
def _guarded_cos(theta):
    """cos(theta), kept at least COS_MIN away from 0 (the gimbal-lock guard)."""
    c = math.cos(theta)
    if abs(c) < COS_MIN:
        c = -COS_MIN if c < 0.0 else COS_MIN
    return c


@njit(cache=True, error_model="numpy")
def _wrap(a):
    """a wrapped into [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy")
def _derivatives_into(xs, fa, ma, p, R, d):
    """d (15) <- f(x, u) of the module docstring at xs (R: R(Theta) of xs)."""
    g = p[P_G]
    v0, v1, v2 = xs[6], xs[7], xs[8]
    w0, w1, w2 = xs[9], xs[10], xs[11]
    for i in range(3):
        d[i] = R[i, 0] * v0 + R[i, 1] * v1 + R[i, 2] * v2 + xs[12 + i]
    sf, cf = math.sin(xs[3]), math.cos(xs[3])
    st, ct = math.sin(xs[4]), _guarded_cos(xs[4])
    k = w1 * sf + w2 * cf
    d[3] = w0 + k * st / ct
    d[4] = w1 * cf - w2 * sf
    d[5] = k / ct
    d[6] = v1 * w2 - v2 * w1 + fa[0] + R[2, 0] * g
    d[7] = v2 * w0 - v0 * w2 + fa[1] + R[2, 1] * g
    d[8] = v0 * w1 - v1 * w0 + fa[2] + R[2, 2] * g
    _euler_term_into(xs[9:12], p, d[9:12])
    for i in range(3):
        d[9 + i] += ma[i]
        d[12 + i] = 0.0


@njit(cache=True, error_model="numpy")
def derivatives(xs, fa, ma, p):
    """x_dot = f(x, u) (15) at xs."""
    R = np.empty((3, 3))
    _rot_into(xs[3:6], R)
    d = np.empty(NE)
    _derivatives_into(xs, fa, ma, p, R, d)
    return d


@njit(cache=True, error_model="numpy")
def _jacobian_into(F, xs, p, R, M):
    """Write the structural non-zeros of A = df/dx (15 x 15, module docstring) into F; R holds
    R(Theta) of xs, M is 3 x 3 work. Other entries are left untouched."""
    g = p[P_G]
    v0, v1, v2 = xs[6], xs[7], xs[8]
    w0, w1, w2 = xs[9], xs[10], xs[11]
    sf, cf = math.sin(xs[3]), math.cos(xs[3])
    st, ct_true = math.sin(xs[4]), math.cos(xs[4])
    ct = _guarded_cos(xs[4])
    # a = (0, c_phi, -s_phi); a x v = (c_phi v2 + s_phi v1, -s_phi v0, -c_phi v0)
    ax0, ax1, ax2 = cf * v2 + sf * v1, -sf * v0, -cf * v0
    rv0 = R[0, 0] * v0 + R[0, 1] * v1 + R[0, 2] * v2
    rv1 = R[1, 0] * v0 + R[1, 1] * v1 + R[1, 2] * v2
    for i in range(3):
        F[i, 3] = -R[i, 1] * v2 + R[i, 2] * v1  # R (e1 x v)
        F[i, 4] = R[i, 0] * ax0 + R[i, 1] * ax1 + R[i, 2] * ax2  # R (a x v)
        for j in range(3):
            F[i, 6 + j] = R[i, j]
        F[i, 12 + i] = 1.0
    F[0, 5], F[1, 5] = -rv1, rv0  # e3 x (R v); F[2, 5] = 0
    k = w1 * sf + w2 * cf
    kp = w1 * cf - w2 * sf  # dk/dphi
    tt = st / ct
    F[3, 3], F[4, 3], F[5, 3] = kp * tt, -k, kp / ct
    F[3, 4], F[5, 4] = k / (ct * ct), k * st / (ct * ct)
    F[3, 9], F[3, 10], F[3, 11] = 1.0, sf * tt, cf * tt  # L
    F[4, 10], F[4, 11] = cf, -sf
    F[5, 10], F[5, 11] = sf / ct, cf / ct
    # d(R^T g e3)/dTheta, R^T e3 = (-s_theta, c_theta s_phi, c_theta c_phi)
    F[7, 3], F[8, 3] = g * ct_true * cf, -g * ct_true * sf
    F[6, 4], F[7, 4], F[8, 4] = -g * ct_true, -g * st * sf, -g * st * cf
    skew_into(F, 6, 6, w0, w1, w2, -1.0)
    skew_into(F, 6, 9, v0, v1, v2, 1.0)
    _euler_jacobian_into(xs[9:12], p, M)
    for i in range(3):
        for j in range(3):
            F[9 + i, 9 + j] = M[i, j]


@njit(cache=True, error_model="numpy")
def error_jacobian(xs, p):
    """A = df/dx (15 x 15) at xs (independent of the input)."""
    F = np.zeros((NE, NE))
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    _rot_into(xs[3:6], R)
    _jacobian_into(F, xs, p, R, M)
    return F


@njit(cache=True, error_model="numpy")
def _att_jacobian_into(th, R, Hb):
    """Hb (9 x 3) <- d vec R(Theta) / dTheta: [vec(R S(e1)), vec(R S(a)), vec(S(e3) R)]."""
    a1, a2 = math.cos(th[0]), -math.sin(th[0])
    for i in range(3):
        # R S(e1): columns (0, R[:, 2], -R[:, 1])
        Hb[3 * i, 0] = 0.0
        Hb[3 * i + 1, 0] = R[i, 2]
        Hb[3 * i + 2, 0] = -R[i, 1]
        # R S(a), a0 = 0: columns (R[:,1] a2 - R[:,2] a1, -R[:,0] a2, R[:,0] a1)
        Hb[3 * i, 1] = R[i, 1] * a2 - R[i, 2] * a1
        Hb[3 * i + 1, 1] = -R[i, 0] * a2
        Hb[3 * i + 2, 1] = R[i, 0] * a1
    for j in range(3):
        Hb[j, 2] = -R[1, j]  # S(e3) R: rows (-R[1], R[0], 0)
        Hb[3 + j, 2] = R[0, j]
        Hb[6 + j, 2] = 0.0


@njit(cache=True, error_model="numpy")
def meas_model(k, xs):
    """h(x) of kind k: X, vec R(Theta) (9), v_r or omega."""
    if k == 2:
        R = np.empty((3, 3))
        _rot_into(xs[3:6], R)
        return R.copy().reshape(9)
    o = 0 if k == 1 else (6 if k == 3 else 9)
    return xs[o : o + 3].copy()


@njit(cache=True, error_model="numpy")
def meas_jacobian(k, xs):
    """H (m x 15) of kind k at xs: the selection of eq. 12, or d vec R / dTheta (9 x 3 in the
    Theta columns) for the attitude."""
    if k == 2:
        H = np.zeros((9, NE))
        R = np.empty((3, 3))
        Hb = np.empty((9, 3))
        _rot_into(xs[3:6], R)
        _att_jacobian_into(xs[3:6], R, Hb)
        H[:, 3:6] = Hb
        return H
    H = np.zeros((3, NE))
    o = 0 if k == 1 else (6 if k == 3 else 9)
    for i in range(3):
        H[i, o + i] = 1.0
    return H


def innovation(k, xs, y):
    """y - h(x_hat) (no wrapping needed: the attitude is the 9 entries of R)."""
    return np.asarray(y, dtype=np.float64) - meas_model(k, np.asarray(xs, dtype=np.float64))


def retract(xs, xi):
    """x_hat + xi (additive errors)."""
    return np.asarray(xs, dtype=np.float64) + np.asarray(xi, dtype=np.float64)


@njit(cache=True, error_model="numpy")
def _pattern(p, nzc, nnz):
    """A's structural non-zeros per row, from A at a generic state."""
    xs = np.array([1.0, 2.0, 3.0, 0.3, 0.2, 0.7, 17.0, -2.0, 1.5, 0.3, -0.2, 0.1, 0.5, 0.2, -0.1])
    F = np.zeros((NE, NE))
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    _rot_into(xs[3:6], R)
    _jacobian_into(F, xs, p, R, M)
    sparse_pattern(F, NE, nzc, nnz)


@njit(cache=True, error_model="numpy")
def _wrap_angles(xs):
    for i in range(3, 6):
        xs[i] = _wrap(xs[i])


@njit(cache=True, error_model="numpy")
def _propagate(xs, P, fa, ma, p, dt, F, Y, nzc, nnz, R, M, d):
    """One Euler step of x and P <- Phi P Phi^T + Q dt (Phi = I + A dt, A at the old state)."""
    _rot_into(xs[3:6], R)
    _jacobian_into(F, xs, p, R, M)
    _derivatives_into(xs, fa, ma, p, R, d)
    for i in range(NE):
        xs[i] += d[i] * dt
    _wrap_angles(xs)
    propagate_sparse(P, F, dt, NE, nzc, nnz, Y)
    for b in range(5):
        q = p[P_QPOS + b] ** 2 * dt
        if q != 0.0:
            for i in range(3):
                P[3 * b + i, 3 * b + i] += q
    qg = p[P_GUST] ** 2 * dt
    if qg != 0.0:
        # the gust drive n_w: dV += n_w, dv (body) -= R^T n_w (as fw-ekf), upper triangle
        for i in range(3):
            P[6 + i, 6 + i] += qg
            P[12 + i, 12 + i] += qg
            for j in range(3):
                P[6 + i, 12 + j] -= qg * R[j, i]
    for i in range(NE):
        for k in range(i + 1, NE):
            P[k, i] = P[i, k]


@njit(cache=True, error_model="numpy")
def _chol_into(S, m, L):
    """L (lower) <- Cholesky factor of S[:m, :m]; False unless positive definite."""
    for j in range(m):
        s = S[j, j]
        for c in range(j):
            s -= L[j, c] * L[j, c]
        if not (s > 0.0) or not np.isfinite(s):
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, m):
            s = S[i, j]
            for c in range(j):
                s -= L[i, c] * L[j, c]
            L[i, j] = s / L[j, j]
    return True


@njit(cache=True, error_model="numpy")
def _chol_solve(L, m, b, x):
    """x <- S^-1 b with S = L L^T (x may be b)."""
    for i in range(m):
        s = b[i]
        for c in range(i):
            s -= L[i, c] * x[c]
        x[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = x[i]
        for c in range(i + 1, m):
            s -= L[c, i] * x[c]
        x[i] = s / L[i, i]


@njit(cache=True, error_model="numpy")
def _update(xs, P, k, y, p, gate, innov_out, R, Hb, W, S, L, z, u, rd, dx):
    """Update of kind k (m = 3 or 9 rows, H non-zero in columns c0:c0+3 only), Joseph form
    ``P + (K R - Y) K^T - K (P H^T)^T`` with ``Y = P H^T - K H P H^T`` (common.joseph3 for m
    rows). Returns (nis, accepted, ok). Work: Hb (9 x 3), W (15 x 36), S, L (9 x 9), z, u,
    rd (9), dx (15)."""
    _rot_into(xs[3:6], R)
    m = 9 if k == 2 else 3
    c0 = 3 * (k - 1)
    if k == 2:
        _att_jacobian_into(xs[3:6], R, Hb)
        for i in range(3):
            for j in range(3):
                z[3 * i + j] = y[3 * i + j] - R[i, j]
        for a in range(9):
            rd[a] = p[P_RATT] ** 2
    else:
        for a in range(3):
            for b in range(3):
                Hb[a, b] = 1.0 if a == b else 0.0
            z[a] = y[a] - xs[c0 + a]
        if k == 1:
            for a in range(3):
                rd[a] = p[P_RPOS + a] ** 2
        elif k == 3:
            rd[0], rd[1], rd[2] = p[P_RVR] ** 2, p[P_RVRY] ** 2, p[P_RVRZ] ** 2
        else:
            rd[0] = rd[1] = rd[2] = p[P_ROM] ** 2
    for a in range(m):
        innov_out[a] = z[a]
    PHt, K, Yh, KR = W[:, 0:9], W[:, 9:18], W[:, 18:27], W[:, 27:36]
    for i in range(NE):
        for a in range(m):
            PHt[i, a] = Hb[a, 0] * P[i, c0] + Hb[a, 1] * P[i, c0 + 1] + Hb[a, 2] * P[i, c0 + 2]
    for a in range(m):
        for b in range(m):
            # H P H^T = Hb (P H^T)[c0:c0+3]
            S[a, b] = Hb[a, 0] * PHt[c0, b] + Hb[a, 1] * PHt[c0 + 1, b] + Hb[a, 2] * PHt[c0 + 2, b]
    for a in range(m):
        for b in range(a + 1, m):
            S[a, b] = S[b, a] = 0.5 * (S[a, b] + S[b, a])
    for a in range(m):
        S[a, a] += rd[a]
    if not _chol_into(S, m, L):
        return math.nan, 0, False
    _chol_solve(L, m, z, u)
    nis = 0.0
    for a in range(m):
        nis += z[a] * u[a]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    for i in range(NE):  # dx = P H^T S^-1 z, before u is reused as work
        s = 0.0
        for a in range(m):
            s += PHt[i, a] * u[a]
        dx[i] = s
    for i in range(NE):
        for a in range(m):
            u[a] = PHt[i, a]
        _chol_solve(L, m, u, u)  # K[i] = S^-1 (P H^T)[i] (S symmetric)
        for a in range(m):
            K[i, a] = u[a]
    for i in range(NE):
        for a in range(m):
            h = -K[i, a] * rd[a]  # (K H P H^T)[i, a], H P H^T = S - R
            for b in range(m):
                h += K[i, b] * S[b, a]
            Yh[i, a] = PHt[i, a] - h
            KR[i, a] = K[i, a] * rd[a]
    for i in range(NE):
        xs[i] += dx[i]
    _wrap_angles(xs)
    for i in range(NE):
        for j in range(i, NE):
            s = P[i, j]
            for a in range(m):
                s += (KR[i, a] - Yh[i, a]) * K[j, a] - K[i, a] * PHt[j, a]
            P[i, j] = s
    for i in range(NE):
        for j in range(i + 1, NE):
            P[j, i] = P[i, j]
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def _record(xs, P, Xo, So, R):
    """Output row: X, the canonical ZYX roll/pitch/yaw of R(Theta), v_r, omega, V_w; std."""
    _rot_into(xs[3:6], R)
    for i in range(NE):
        Xo[i] = xs[i]
        So[i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
    Xo[3] = math.atan2(R[2, 1], R[2, 2])
    Xo[4] = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    Xo[5] = math.atan2(R[1, 0], R[0, 0])


@njit(cache=True, error_model="numpy")
def kernel(t, kind, index, f_a, m_a, gps_pos, attitude, airdata, gyro, x0, P0, params):
    """The whole loop over the schedule; returns runner.KERNEL_OUTPUTS."""
    n_in = f_a.shape[0]
    n_ev = t.shape[0]
    X, STD, mk, mr, mo, nis, acc_, innov, status = kernel_outputs(kind, n_in, NE, MAX_DIM)
    xs = x0.copy()
    P = np.zeros((NE, NE))
    for i in range(NE):
        for j in range(NE):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    max_step = params[P_MAXSTEP]
    F = np.zeros((NE, NE))
    Y = np.empty((NE, NE))
    W = np.empty((NE, 36))
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    Hb = np.empty((9, 3))
    S = np.empty((9, 9))
    L = np.zeros((9, 9))
    z = np.empty(9)
    u = np.empty(9)
    rd = np.empty(9)
    d = np.empty(NE)
    nzc = np.empty((NE, NE), np.int64)
    nnz = np.empty(NE, np.int64)
    _pattern(params, nzc, nnz)
    cur = -1
    tc = t[0]
    im = 0
    y = np.empty(9)
    rej_since = np.full(5, np.nan)
    rej_count = np.zeros(5, np.int64)
    recover = params[P_GATE_RECOVER]
    for e in range(n_ev):
        dt = t[e] - tc
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for _ in range(nsub):
                _propagate(xs, P, f_a[cur], m_a[cur], params, h, F, Y, nzc, nnz, R, M, d)
        tc = t[e]
        k = kind[e]
        ok = True
        if k == 0:
            cur = index[e]
            _record(xs, P, X[cur], STD[cur], R)
        else:
            r = index[e]
            mk[im], mr[im], mo[im] = k, r, cur + 1
            if k == 1:
                src = gps_pos
            elif k == 2:
                src = attitude
            elif k == 3:
                src = airdata
            else:
                src = gyro
            for i in range(src.shape[1] - 1):
                y[i] = src[r, 1 + i]
            gate = params[P_GATE + k - 1]
            if recover > 0.0 and rej_count[k] >= 3 and t[e] - rej_since[k] >= recover:
                gate = math.inf
            if t[e] - t[0] < params[P_GATE_START]:
                gate = math.inf
            v, a, ok = _update(xs, P, k, y, params, gate, innov[im], R, Hb, W, S, L, z, u, rd, d)
            if a == 1:
                rej_count[k] = 0
            else:
                if rej_count[k] == 0:
                    rej_since[k] = t[e]
                rej_count[k] += 1
            nis[im], acc_[im] = v, a
            im += 1
        if not ok or not finite(xs, P):
            status[0], status[1], status[2] = 1.0, e, t[e]
            return X, STD, mk[:im], mr[:im], mo[:im], nis[:im], acc_[:im], innov[:im], status
    return X, STD, mk, mr, mo, nis, acc_, innov, status
