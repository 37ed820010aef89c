"""What the multirotor filters (paper 001: ``tekf``, ``iekf``) share: the head of their
parameter arrays (mass, gravity, drag model, wind dynamics A), the model thrust over a whole
log and the GPS position in NED (vectorised, for ``prepare``), the drag model (eq. 7) and its
Jacobian as numba functions, a 3x3 inverse and the chi-square gate.

Drag sign convention (as :mod:`windcli.models.drag`): f_d = d0 - (D1 v_r + D2 |v_r| v_r),
positive coefficients oppose the air-relative velocity v_r (body axes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from windcli.filters.runner import FilterError
from windcli.models.thrust import G, PolynomialThrust, ProjectionThrust

#: offsets into a filter's float64 parameter array; the filter's own entries start at
#: N_MODEL_PARAMS
P_MASS, P_G, P_D1, P_D2, P_D0, P_A = 0, 1, 2, 11, 20, 23
N_MODEL_PARAMS = 32


def apply_preset(config, presets: dict, what: str = "model", extra=()) -> bool:
    """Fill the settings of a filter config left at None from ``presets[config.model]``.

    The shared mechanism of the ``model = "paper" | "realistic"`` presets: an unknown model
    is a one-line :class:`FilterError`; ``extra`` are further accepted names that are not
    presets (e.g. ``"auto"``, resolved later), for which nothing is filled and False is
    returned.
    """
    if config.model in extra:
        return False
    if config.model not in presets:
        raise FilterError(
            f"{what} must be one of {', '.join((*extra, *presets))}, not {config.model!r}"
        )
    for k, v in presets[config.model].items():
        if getattr(config, k) is None:
            setattr(config, k, v)
    return True


def fill_model_params(p: np.ndarray, calibration, A) -> None:
    """Write the calibration's mass and drag model and the wind matrix ``A`` into ``p``."""
    p[P_MASS], p[P_G] = calibration.mass, G
    drag = calibration.drag
    if drag.D1 is not None:
        p[P_D1 : P_D1 + 9] = np.asarray(drag.D1, dtype=np.float64).ravel()
    if drag.D2 is not None:
        p[P_D2 : P_D2 + 9] = np.asarray(drag.D2, dtype=np.float64).ravel()
    p[P_D0 : P_D0 + 3] = drag.d0
    p[P_A : P_A + 9] = np.asarray(A, dtype=np.float64).ravel()


# ------------------------------------------------------------------ vectorised inputs
def _interp(t_src, y, t):
    return np.interp(t, t_src, np.asarray(y, dtype=np.float64))


def thrust_input(flight, calibration, t_att, roll, pitch) -> np.ndarray:
    """The calibration's thrust model over the whole log, at the attitude times (N)."""
    th = calibration.thrust
    if isinstance(th, PolynomialThrust):
        mot, bat = flight["motors"], flight["battery"]
        cols = sorted(
            (c for c in mot.columns if c.startswith("pwm_")), key=lambda c: int(c.split("_")[1])
        )
        if len(cols) != 4:
            raise FilterError(
                f"polynomial thrust (eq. 34) needs 4 motor PWM columns, motors has {cols}"
            )
        pwm = np.stack([_interp(mot.t, mot[c], t_att) for c in cols])
        volt = _interp(bat.t, bat["voltage"], t_att)
        return np.asarray(th.thrust(pwm, volt), dtype=np.float64)
    if isinstance(th, ProjectionThrust):
        return np.asarray(th.thrust(roll, pitch), dtype=np.float64)
    raise FilterError(f"unsupported thrust model {type(th).__name__}")


def gps_ned(flight) -> tuple[np.ndarray, np.ndarray]:
    """GPS times and NED position (n, 3) about the flight origin (first fix when none)."""
    from windcli.geometry import geodetic_to_ned

    gps = flight["gps"]
    if "pos_n" in gps:
        pos = np.stack([gps["pos_n"], gps["pos_e"], gps["pos_d"]], -1).astype(np.float64)
        return gps.t, pos
    ok = np.isfinite(gps["lat"]) & np.isfinite(gps["lon"]) & np.isfinite(gps["alt"])
    if not ok.any():
        raise FilterError("the gps stream has no finite lat/lon/alt")
    o = flight.meta.origin
    if o is None:
        i = np.flatnonzero(ok)[0]
        o = {"lat": float(gps["lat"][i]), "lon": float(gps["lon"][i]), "alt": float(gps["alt"][i])}
    n, e, d = geodetic_to_ned(gps["lat"], gps["lon"], gps["alt"], o["lat"], o["lon"], o["alt"])
    return gps.t, np.stack([n, e, d], -1)


def gate_threshold(probability: float, dof: int = 3) -> float:
    """Chi-square NIS threshold rejecting an innovation with this false-alarm probability."""
    from scipy.stats import chi2

    return math.inf if probability <= 0 else float(chi2.isf(probability, dof))


@njit(cache=True, error_model="numpy")
def drag_force(vr, p):
    """f_d (body, N) = d0 - D1 vr - D2 |vr| vr."""
    n = math.sqrt(vr[0] ** 2 + vr[1] ** 2 + vr[2] ** 2)
    f = np.empty(3)
    for i in range(3):
        s = p[P_D0 + i]
        for j in range(3):
            s -= (p[P_D1 + 3 * i + j] + p[P_D2 + 3 * i + j] * n) * vr[j]
        f[i] = s
    return f


@njit(cache=True, error_model="numpy")
def drag_jacobian(vr, p):
    """d f_d / d vr = -(D1 + D2 (|vr| I + vr vr^T / |vr|))."""
    n = math.sqrt(vr[0] ** 2 + vr[1] ** 2 + vr[2] ** 2)
    J = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            q = 0.0
            for k in range(3):
                dk = (n if k == j else 0.0) + (vr[k] * vr[j] / n if n > 0.0 else 0.0)
                q += p[P_D2 + 3 * i + k] * dk
            J[i, j] = -(p[P_D1 + 3 * i + j] + q)
    return J


@njit(cache=True, error_model="numpy")
def inv3(S):
    """Inverse of a 3x3 matrix by cofactors, and its determinant."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, k = S[2, 0], S[2, 1], S[2, 2]
    A = e * k - f * h
    B = -(d * k - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    out = np.empty((3, 3))
    out[0, 0], out[1, 0], out[2, 0] = A / det, B / det, C / det
    out[0, 1] = -(b * k - c * h) / det
    out[1, 1] = (a * k - c * g) / det
    out[2, 1] = -(a * h - b * g) / det
    out[0, 2] = (b * f - c * e) / det
    out[1, 2] = -(a * f - c * d) / det
    out[2, 2] = (a * e - b * d) / det
    return out, det


@njit(cache=True, error_model="numpy")
def kernel_outputs(kind, n_in, nx, max_dim):
    """The arrays of :data:`windcli.filters.runner.KERNEL_OUTPUTS` for a schedule, before
    the loop: state and std rows (``n_in`` x ``nx``, NaN), one entry per measurement event
    (kind, row, output row, NIS, accepted, innovation padded to ``max_dim``), status."""
    n_m = 0
    for e in range(kind.shape[0]):
        if kind[e] != 0:
            n_m += 1
    return (
        np.full((n_in, nx), np.nan),
        np.full((n_in, nx), np.nan),
        np.zeros(n_m, np.int8),
        np.zeros(n_m, np.int64),
        np.zeros(n_m, np.int64),
        np.full(n_m, np.nan),
        np.zeros(n_m, np.int8),
        np.full((n_m, max_dim), np.nan),
        np.zeros(3),
    )


@njit(cache=True, error_model="numpy")
def finite(x, P):
    """Whether the state is finite and the covariance's diagonal finite and non-negative
    (the runner's divergence test)."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    for i in range(P.shape[0]):
        if not np.isfinite(P[i, i]) or P[i, i] < 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy")
def joseph3(P, K, PHt, Y, KR, ne):
    """Joseph-form covariance update of a 3-dimensional measurement, in place on P[:ne, :ne].

    ``P <- P + (K R - Y) K^T - K (P H^T)^T`` with ``Y = P H^T - K (H P H^T)``: this is
    ``(I - K H) P (I - K H)^T + K R K^T`` expanded (no optimal-gain shortcut) and formed from
    the ``ne x 3`` blocks ``K``, ``P H^T``, ``Y`` and ``K R`` only, without any ``ne x ne``
    product; computed on the upper triangle and mirrored.
    """
    for i in range(ne):
        g0, g1, g2 = KR[i, 0] - Y[i, 0], KR[i, 1] - Y[i, 1], KR[i, 2] - Y[i, 2]
        k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
        for m in range(i, ne):
            P[i, m] += (
                g0 * K[m, 0]
                + g1 * K[m, 1]
                + g2 * K[m, 2]
                - k0 * PHt[m, 0]
                - k1 * PHt[m, 1]
                - k2 * PHt[m, 2]
            )
    for i in range(ne):
        for m in range(i + 1, ne):
            P[m, i] = P[i, m]


@njit(cache=True, error_model="numpy")
def sparse_pattern(F, ne, nzc, nnz):
    """Column indices ``nzc[i, :nnz[i]]`` of the non-zero entries of each row of F[:ne, :ne]
    (F evaluated once at a generic state, where no structural entry vanishes by accident)."""
    for i in range(ne):
        c = 0
        for j in range(ne):
            if F[i, j] != 0.0:
                nzc[i, c] = j
                c += 1
        nnz[i] = c


@njit(cache=True, error_model="numpy")
def propagate_sparse(P, F, dt, ne, nzc, nnz, Y):
    """P[:ne, :ne] <- Phi P Phi^T with Phi = I + F dt, over F's structural non-zeros only
    (``nzc``/``nnz`` from :func:`sparse_pattern`): ``Y = Phi P`` row by row, then the upper
    triangle of ``Y Phi^T``; the caller adds the process noise and mirrors the triangle."""
    for i in range(ne):
        for k in range(ne):
            Y[i, k] = P[i, k]
        for c in range(nnz[i]):
            j = nzc[i, c]
            a = F[i, j] * dt
            for k in range(ne):
                Y[i, k] += a * P[j, k]
    for i in range(ne):
        for k in range(i, ne):
            s = Y[i, k]
            for c in range(nnz[k]):
                j = nzc[k, c]
                s += F[k, j] * dt * Y[i, j]
            P[i, k] = s


# ------------------------------------------------------------------ rotations (numba)
@njit(cache=True, error_model="numpy")
def quat_rot_into(q, R):
    """R (3 x 3) <- the rotation matrix (body -> NED) of the unit quaternion q."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def quat_rot(q):
    """R(q) (3 x 3), body -> NED (a new array)."""
    R = np.empty((3, 3))
    quat_rot_into(q, R)
    return R


@njit(cache=True, error_model="numpy")
def quat_mul_exp(q, th0, th1, th2, left):
    """q <- exp(th) (x) q (left) or q (x) exp(th) (right), renormalised; th a rotation vector."""
    a = math.sqrt(th0 * th0 + th1 * th1 + th2 * th2)
    c = math.cos(0.5 * a)
    s = 0.5 if a < 1e-12 else math.sin(0.5 * a) / a
    b0, b1, b2, b3 = c, s * th0, s * th1, s * th2
    a0, a1, a2, a3 = q[0], q[1], q[2], q[3]
    if left:  # (b) (x) (a)
        a0, a1, a2, a3, b0, b1, b2, b3 = b0, b1, b2, b3, a0, a1, a2, a3
    r0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    r1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    r2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    r3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    n = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    q[0], q[1], q[2], q[3] = r0 / n, r1 / n, r2 / n, r3 / n


# inlined (numba IR): its callers pass literal offsets, and a call would compile one
# specialisation per (r0, c0) pair, 11 in all, where the nine stores cost nothing inline
@njit(cache=True, error_model="numpy", inline="always")
def skew_into(F, r0, c0, u0, u1, u2, s):
    """F[r0:r0+3, c0:c0+3] = s S(u)."""
    F[r0, c0], F[r0 + 1, c0 + 1], F[r0 + 2, c0 + 2] = 0.0, 0.0, 0.0
    F[r0, c0 + 1], F[r0, c0 + 2] = -s * u2, s * u1
    F[r0 + 1, c0], F[r0 + 1, c0 + 2] = s * u2, -s * u0
    F[r0 + 2, c0], F[r0 + 2, c0 + 1] = -s * u1, s * u0
