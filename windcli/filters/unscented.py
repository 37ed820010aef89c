"""The unscented core of the fixed-wing UKF baselines (``v-ukf``, ``va-ukf``): sigma points,
means and covariances with wrapped angle components, the UKF update, the Kalman update of a
linear selection measurement (which a UKF equals exactly for a linear measurement), and the
pieces of the *split* unscented transform.

Split transform
---------------
The sigma points of the scaled unscented transform lie along the columns of a square root
``L`` of the covariance (``L L^T = P``). Any square root gives a valid transform; with the
lower Cholesky factor of the covariance *permuted so that the states a function depends on
come first*, the columns past the first ``na`` are zero in those states, so their 2 (n - na)
points give the function's value at the mean: they need not be evaluated, and their
deviations cancel in pairs in the cross covariance. :func:`split_update` is the UKF update
computed that way from the ``2 na + 1`` points that differ (the same as :func:`ukf_update`
on all ``2 n + 1`` points of that factor, to rounding: tests/test_ukf.py);
:func:`chol_block_into` factors only the ``na x na`` block it needs (:func:`cholesky_t_into`:
the factor's columns as rows, its dot products by partial sums that pipeline). The UKFs'
predictions use the same idea (their nonlinear sub-state first: :mod:`windcli.filters.v_ukf`).

The loops of the split transform accumulate entry-wise over contiguous rows rather than
as dot products: on the small (18) sizes here a dot product is a chain of dependent
additions, and the independent updates pipeline several times faster.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from windcli.filters.fixedwing import wrap_angle
from windcli.filters.runner import FilterError

__all__ = [
    "chol_block_into",
    "cholesky_t_into",
    "cholesky_into",
    "kf_select_fast",
    "kf_select_update",
    "permute_into",
    "sigma_points_into",
    "split_update",
    "split_update_rows",
    "split_work",
    "ukf_update",
    "ukf_weights",
    "ukf_work",
    "ut_cov_into",
    "ut_mean_into",
    "wrap_angle",
]

# Sigma points of the scaled unscented transform (Julier; Wan & van der Merwe): 2n + 1 points
# x, x +- gamma L[:, i] (L L^T = P), gamma = sqrt(n + lambda), lambda = a^2 (n + k) - n, mean
# weights lambda / (n + lambda), 1 / (2 (n + lambda)), covariance weight of the centre
# lambda / (n + lambda) + 1 - a^2 + b. The first ``nang`` state components are angles (rad):
# their sigma deviations, means and innovations are wrapped (a yaw near +-pi averages right).


def ukf_weights(n: int, alpha: float, beta: float, kappa: float):
    """(Wm, Wc, gamma) of the scaled unscented transform for dimension n."""
    lam = alpha * alpha * (n + kappa) - n
    if not n + lam > 0:
        raise FilterError(f"UKF parameters give n + lambda = {n + lam:g} <= 0")
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = Wm[0] + 1.0 - alpha * alpha + beta
    return Wm, Wc, math.sqrt(n + lam)


@njit(cache=True, error_model="numpy")
def cholesky_into(L, P, n):
    """Lower Cholesky factor of the n x n block of P into L; False when P is not positive
    definite (the kernel then reports divergence: nothing is silently repaired)."""
    for j in range(n):
        for i in range(j):
            L[i, j] = 0.0
        s = P[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = P[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@njit(cache=True, error_model="numpy")
def sigma_points_into(X, x, L, gamma, n):
    """X[0] = x, X[1 + i] = x + gamma L[:, i], X[1 + n + i] = x - gamma L[:, i]."""
    for j in range(n):
        X[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            d = gamma * L[j, i]
            X[1 + i, j] = x[j] + d
            X[1 + n + i, j] = x[j] - d


@njit(cache=True, error_model="numpy")
def ut_mean_into(xm, X, Wm, n, nang):
    """Weighted mean of the sigma points; the first nang components about X[0], wrapped."""
    ns = 2 * n + 1
    for j in range(n):
        ref = X[0, j]
        s = 0.0
        for i in range(ns):
            d = X[i, j] - ref
            if j < nang:
                d = wrap_angle(d)
            s += Wm[i] * d
        xm[j] = wrap_angle(ref + s) if j < nang else ref + s


@njit(cache=True, error_model="numpy")
def ut_cov_into(P, X, xm, Wc, n, nang, D):
    """P = sum_i Wc_i (X_i - xm)(X_i - xm)^T (angle deviations wrapped); D (2n+1, n) work."""
    ns = 2 * n + 1
    for i in range(ns):
        for j in range(n):
            d = X[i, j] - xm[j]
            D[i, j] = wrap_angle(d) if j < nang else d
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for i in range(ns):
                s += Wc[i] * D[i, a] * D[i, b]
            P[a, b] = s
            P[b, a] = s


@njit(cache=True, error_model="numpy")
def _inv_into(S, Si, m):
    """Si = S^-1 for m <= 3 (symmetric positive definite); False when singular."""
    if m == 1:
        if not (S[0, 0] > 0.0) or not np.isfinite(S[0, 0]):
            return False
        Si[0, 0] = 1.0 / S[0, 0]
        return True
    if m == 2:
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        if not (det > 0.0) or not np.isfinite(det):
            return False
        Si[0, 0], Si[1, 1] = S[1, 1] / det, S[0, 0] / det
        Si[0, 1] = Si[1, 0] = -S[0, 1] / det
        return True
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    if not (det > 0.0) or not np.isfinite(det):
        return False
    Si[0, 0], Si[0, 1], Si[0, 2] = c00 / det, c01 / det, c02 / det
    Si[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
    Si[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
    Si[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
    Si[1, 0], Si[2, 0], Si[2, 1] = Si[0, 1], Si[0, 2], Si[1, 2]
    return True


@njit(cache=True, error_model="numpy")
def _gate_and_correct(x, nu, C, S, Si, K, gate, n, m, nang):
    """What the UKF and the linear KF updates share once the innovation ``nu``, its
    covariance ``S`` and the cross covariance ``C`` (= P H^T) are known: invert S, NIS, the
    gate, the gain ``K = C S^-1`` and the state correction (angles wrapped). Returns (nis,
    accepted, ok); the caller updates P only when accepted."""
    if not _inv_into(S, Si, m):
        return math.nan, 0, False
    nis = 0.0
    for r in range(m):
        for c in range(m):
            nis += nu[r] * Si[r, c] * nu[c]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    for j in range(n):
        for r in range(m):
            s = 0.0
            for c in range(m):
                s += C[j, c] * Si[c, r]
            K[j, r] = s
    for j in range(n):
        s = 0.0
        for r in range(m):
            s += K[j, r] * nu[r]
        x[j] += s
        if j < nang:
            x[j] = wrap_angle(x[j])
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def ukf_update(x, P, X, Z, m, y, zoff, Rm, mang, Wm, Wc, gate, innov_out, n, nang, W):
    """Unscented update with the sigma points X (drawn from x, P) and their predicted
    measurements Z[:, :m]; the prediction is ``sum Wm Z - zoff`` (``zoff``: a known mean
    offset, the noise bias b_n of a pseudo-measurement), its noise covariance Rm, the
    measurement y. ``mang[r]`` marks angle components of the measurement (wrapped).

    ``S = sum Wc dZ dZ^T + Rm``, ``C = sum Wc dX dZ^T``, ``K = C S^-1``, ``x += K nu``,
    ``P -= K S K^T`` (= ``K C^T``, formed symmetric). Returns (nis, accepted, ok); a NIS above
    ``gate`` (chi-square) rejects. W: the work arrays (:func:`ukf_work`)."""
    Dz, Dx, zm, S, Si, C, K, nu = W
    ns = 2 * n + 1
    for r in range(m):
        ref = Z[0, r]
        s = 0.0
        for i in range(ns):
            d = Z[i, r] - ref
            if mang[r]:
                d = wrap_angle(d)
            s += Wm[i] * d
        zm[r] = ref + s
        for i in range(ns):
            d = Z[i, r] - zm[r]
            Dz[i, r] = wrap_angle(d) if mang[r] else d
        d = y[r] - (zm[r] - zoff[r])
        nu[r] = wrap_angle(d) if mang[r] else d
        innov_out[r] = nu[r]
    for i in range(ns):
        for j in range(n):
            d = X[i, j] - x[j]
            Dx[i, j] = wrap_angle(d) if j < nang else d
    for r in range(m):
        for c in range(r, m):
            s = Rm[r, c]
            for i in range(ns):
                s += Wc[i] * Dz[i, r] * Dz[i, c]
            S[r, c] = s
            S[c, r] = s
        for j in range(n):
            s = 0.0
            for i in range(ns):
                s += Wc[i] * Dx[i, j] * Dz[i, r]
            C[j, r] = s
    nis, accepted, ok = _gate_and_correct(x, nu, C, S, Si, K, gate, n, m, nang)
    if not accepted:
        return nis, 0, ok
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for r in range(m):
                s += 0.5 * (K[a, r] * C[b, r] + C[a, r] * K[b, r])
            P[a, b] -= s
            P[b, a] = P[a, b]
    return nis, 1, True


def ukf_work(n: int):
    """Work arrays of :func:`ukf_update` (allocated once per run)."""
    ns = 2 * n + 1
    return (
        np.zeros((ns, 3)),
        np.zeros((ns, n)),
        np.zeros(3),
        np.zeros((3, 3)),
        np.zeros((3, 3)),
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        np.zeros(3),
    )


@njit(cache=True, error_model="numpy")
def kf_select_update(x, P, idx, m, y, Rm, gate, innov_out, n, nang, W):
    """Kalman update of the linear measurement ``y = x[idx] + noise(Rm)`` (GPS velocity and
    position, baro, the va-UKF's pitot), Joseph form expanded (``P - K HP - HP^T K^T + K S
    K^T``, valid for any gain; symmetric as formed). For a linear measurement the UKF update
    equals this one to rounding (its sigma points reproduce mean and covariance exactly:
    tests/test_ukf.py), so the UKFs take this cheaper path for them. Same returns as
    :func:`ukf_update`; W: :func:`ukf_work` arrays (``C`` holds P H^T)."""
    Dz, Dx, zm, S, Si, C, K, nu = W
    for r in range(m):
        d = y[r] - x[idx[r]]
        nu[r] = wrap_angle(d) if idx[r] < nang else d
        innov_out[r] = nu[r]
        for j in range(n):
            C[j, r] = P[j, idx[r]]
    for r in range(m):
        for c in range(m):
            S[r, c] = C[idx[r], c] + Rm[r, c]
    nis, accepted, ok = _gate_and_correct(x, nu, C, S, Si, K, gate, n, m, nang)
    if not accepted:
        return nis, 0, ok
    # KS = K S (n x m), then P += K S K^T - K C^T - C K^T
    for j in range(n):
        for r in range(m):
            s = 0.0
            for c in range(m):
                s += K[j, c] * S[c, r]
            Dz[j, r] = s  # Dz (2n+1 >= n rows) as the K S scratch
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for r in range(m):
                s += Dz[a, r] * K[b, r] - K[a, r] * C[b, r] - C[a, r] * K[b, r]
            P[a, b] += s
            P[b, a] = P[a, b]
    return nis, 1, True


# ----------------------------------------------------------------------------- split transform
@njit(cache=True, error_model="numpy")
def permute_into(Pp, P, perm, n):
    """Pp = P[perm][:, perm] (n x n): the covariance in the order ``perm``."""
    for r in range(n):
        pr = perm[r]
        for c in range(n):
            Pp[r, c] = P[pr, perm[c]]


@njit(cache=True, error_model="numpy")
def _dot4(L, i, j, k):
    """sum_{q < k} L[i, q] L[j, q] by four interleaved partial sums (independent chains of
    additions that pipeline; the sum rounds differently from the sequential one)."""
    s0 = s1 = s2 = s3 = 0.0
    q = 0
    while q + 3 < k:
        s0 += L[i, q] * L[j, q]
        s1 += L[i, q + 1] * L[j, q + 1]
        s2 += L[i, q + 2] * L[j, q + 2]
        s3 += L[i, q + 3] * L[j, q + 3]
        q += 4
    while q < k:
        s0 += L[i, q] * L[j, q]
        q += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, error_model="numpy")
def cholesky_t_into(LT, A, n, L):
    """The lower Cholesky factor L of the symmetric A (n x n) and its columns as the rows of
    LT (``LT[c, r] = L[r, c]``, zero for r < c). The dot products by four partial sums
    (:func:`_dot4`: they pipeline, where the sequential sums of :func:`cholesky_into` are
    chains of dependent additions): the same factor to rounding. False when A is not
    positive definite."""
    for j in range(n):
        s = A[j, j] - _dot4(L, j, j, j)
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            L[i, j] = (A[i, j] - _dot4(L, i, j, j)) / d
    for c in range(n):
        for r in range(c):
            LT[c, r] = 0.0
            L[r, c] = 0.0
        for r in range(c, n):
            LT[c, r] = L[r, c]
    return True


@njit(cache=True, error_model="numpy")
def chol_block_into(L, P, A, k, na):
    """Lower Cholesky factor of ``P[a][:, a]`` (the states ``a = A[k, :na]``, read in place)
    into L[:na, :na] (upper part zeroed; the dot products as :func:`cholesky_t_into`); False
    when that block is not positive definite."""
    for j in range(na):
        aj = A[k, j]
        s = P[aj, aj] - _dot4(L, j, j, j)
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, na):
            L[i, j] = (P[A[k, i], aj] - _dot4(L, i, j, j)) / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, error_model="numpy")
def split_work(n):
    """Work arrays of :func:`split_update` and :func:`kf_select_fast` (allocated once per
    run): Dz, zm, S, Si, CT, KT (C and K transposed: contiguous rows), nu, u."""
    return (
        np.zeros((2 * n + 1, 3)),
        np.zeros(3),
        np.zeros((3, 3)),
        np.zeros((3, 3)),
        np.zeros((3, n)),
        np.zeros((3, n)),
        np.zeros(3),
        np.zeros(n),
    )


@njit(cache=True, error_model="numpy")
def _gate_correct_t(x, nu, CT, S, Si, KT, gate, n, m, nang):
    """:func:`_gate_and_correct` with C and K transposed (``CT[r] = C[:, r]``)."""
    if not _inv_into(S, Si, m):
        return math.nan, 0, False
    nis = 0.0
    for r in range(m):
        for c in range(m):
            nis += nu[r] * Si[r, c] * nu[c]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    for r in range(m):
        for j in range(n):
            KT[r, j] = 0.0
        for c in range(m):
            sc = Si[c, r]
            for j in range(n):
                KT[r, j] += CT[c, j] * sc
    for r in range(m):
        nr = nu[r]
        for j in range(n):
            x[j] += KT[r, j] * nr
    for j in range(nang):
        x[j] = wrap_angle(x[j])
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def _downdate_t(P, KT, CT, n, m):
    """P -= K C^T (= C S^-1 C^T, symmetric: the upper triangle formed, then mirrored)."""
    for a in range(n):
        for r in range(m):
            ka = KT[r, a]
            for b in range(a, n):
                P[a, b] -= ka * CT[r, b]
    for a in range(n):
        for b in range(a + 1, n):
            P[b, a] = P[a, b]


@njit(cache=True, error_model="numpy")
def _split_moments(P, L, A, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, n, W):
    """What :func:`split_update` and :func:`split_update_rows` share: from the ``2 na + 1``
    predicted measurements Z, the innovation ``nu`` (W), its covariance ``S`` and the cross
    covariance transposed ``CT`` (``C[:, r] = P[:, a] L^-T gamma Wc (dZ+ - dZ-)``)."""
    Dz, zm, S, Si, CT, KT, nu, u = W
    nsp = 2 * na + 1
    w = Wm[1]
    wc = Wc[1]
    w0 = Wc[0] + 2 * (n - na) * wc  # the centre and the points not evaluated
    for r in range(m):
        ref = Z[0, r]
        s = 0.0
        for i in range(1, nsp):
            d = Z[i, r] - ref
            if mang[r]:
                d = wrap_angle(d)
            s += d
        zm[r] = ref + w * s
        for i in range(nsp):
            d = Z[i, r] - zm[r]
            Dz[i, r] = wrap_angle(d) if mang[r] else d
        d = y[r] - (zm[r] - zoff[r])
        nu[r] = wrap_angle(d) if mang[r] else d
    for r in range(m):
        for c in range(r, m):
            s = 0.0
            for i in range(1, nsp):
                s += Dz[i, r] * Dz[i, c]
            s = Rm[r, c] + w0 * Dz[0, r] * Dz[0, c] + wc * s
            S[r, c] = s
            S[c, r] = s
    gw = gamma * wc
    for r in range(m):  # u = L^-T gamma Wc (dZ+ - dZ-), C[:, r] = P[:, a] u
        for c in range(na - 1, -1, -1):
            s = gw * (Dz[1 + c, r] - Dz[1 + na + c, r])
            for q in range(c + 1, na):
                s -= L[q, c] * u[q]
            u[c] = s / L[c, c]
        for j in range(n):
            CT[r, j] = 0.0
        for c in range(na):  # by the (symmetric) rows P[a[c]]: contiguous
            ac, uc = A[k, c], u[c]
            for j in range(n):
                CT[r, j] += P[ac, j] * uc


@njit(cache=True, error_model="numpy")
def split_update(x, P, L, A, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, gate, innov, im,
                 n, nang, W):  # fmt: skip
    """The UKF update of :func:`ukf_update` from the ``2 na + 1`` sigma points that differ
    (module docstring), for a measurement that depends only on the states ``a = A[k, :na]``:
    L the Cholesky factor of ``P[a][:, a]`` (:func:`chol_block_into`), ``Z[0]`` the
    prediction at x, ``Z[1 + c]`` and ``Z[1 + na +
    c]`` at ``x[a] +- gamma L[:, c]`` (c < na; these points' other states move by the rows
    of the full factor ``P[:, a] L^-T``, which are not needed). The other ``2 (n - na)``
    points count with the centre's value; their state deviations cancel in pairs in the
    cross covariance ``C = P[:, a] L^-T gamma Wc (dZ+ - dZ-)``.

    The sigma deviations of angle states are not wrapped here (``ukf_update`` wraps them):
    the same unless a deviation ``gamma L`` reaches pi (a std above ~0.7 rad at n = 18). The
    covariance update ``P -= K C^T`` is formed symmetric. The innovation goes to
    ``innov[im]``; W: :func:`split_work`. Otherwise the arguments and returns of
    :func:`ukf_update`."""
    Dz, zm, S, Si, CT, KT, nu, u = W
    _split_moments(P, L, A, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, n, W)
    for r in range(m):
        innov[im, r] = nu[r]
    nis, accepted, ok = _gate_correct_t(x, nu, CT, S, Si, KT, gate, n, m, nang)
    if not accepted:
        return nis, 0, ok
    _downdate_t(P, KT, CT, n, m)
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def split_update_rows(x, P, L, A, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, gates,
                      innov, im, nis, acc, n, nang, W):  # fmt: skip
    """:func:`split_update` of ``m`` scalar measurements of different kinds taken at one
    instant (the air data: pitot, alpha, beta) that depend on the same states ``A[k, :na]``,
    as **one** m-row update (one factor, one set of points, one covariance update: the
    sequential updates would each re-factor and re-evaluate). Row r is its own kind for the
    gate and the health figures: its NIS is ``nu_r^2 / S_rr`` (its own innovation and
    diagonal block: chi-square with 1 dof when consistent, as a lone update's), gated by
    ``gates[r]``, into ``nis[im + r]``, ``acc[im + r]`` and ``innov[im + r, 0]``; the rows
    the gate accepts update the state together (their joint S, their own noise, Rm diagonal
    as the kinds' noises are independent). Rm's off-diagonal entries must be zero. Returns
    ok (False: a non-positive S_rr or a non-finite NIS, as :func:`ukf_update`)."""
    Dz, zm, S, Si, CT, KT, nu, u = W
    _split_moments(P, L, A, k, na, Z, m, y, zoff, Rm, mang, Wm, Wc, gamma, n, W)
    # accepted rows, compacted to the front (in order: never overwrites a later one); int64,
    # not the literal 0, or numba compiles the helpers below twice (see v_ukf._loop)
    ma = np.int64(0)
    for r in range(m):
        innov[im + r, 0] = nu[r]
        srr = S[r, r]
        if not (srr > 0.0) or not np.isfinite(srr):
            return False
        v = nu[r] * nu[r] / srr
        nis[im + r] = v
        if not np.isfinite(v):
            return False
        if v <= gates[r]:
            acc[im + r] = 1
            nu[ma] = nu[r]
            zm[ma] = r  # (zm free now: the accepted rows' original index)
            for j in range(n):
                CT[ma, j] = CT[r, j]
            ma += 1
        else:
            acc[im + r] = 0
    if ma == 0:
        return True
    for a in range(ma):  # S of the accepted rows (indices ascending: in place is safe)
        ra = int(zm[a])
        for b in range(ma):
            S[a, b] = S[ra, int(zm[b])]
    _, accepted, ok = _gate_correct_t(x, nu, CT, S, Si, KT, math.inf, n, ma, nang)
    if not accepted:
        return ok
    _downdate_t(P, KT, CT, n, ma)
    return True


@njit(cache=True, error_model="numpy")
def kf_select_fast(x, P, idx, m, y, Rm, gate, innov, im, n, nang, W):
    """:func:`kf_select_update` with the covariance update ``P -= K C^T`` (formed symmetric)
    instead of the Joseph form: the same to rounding for this (optimal) gain, at a third of
    the work (the "interval" scheme's linear updates). The innovation goes to
    ``innov[im]``; W: :func:`split_work`."""
    Dz, zm, S, Si, CT, KT, nu, u = W
    for r in range(m):
        d = y[r] - x[idx[r]]
        nu[r] = wrap_angle(d) if idx[r] < nang else d
        innov[im, r] = nu[r]
        for j in range(n):
            CT[r, j] = P[idx[r], j]  # (symmetric P: its row)
    for r in range(m):
        for c in range(m):
            S[r, c] = CT[c, idx[r]] + Rm[r, c]
    nis, accepted, ok = _gate_correct_t(x, nu, CT, S, Si, KT, gate, n, m, nang)
    if not accepted:
        return nis, 0, ok
    _downdate_t(P, KT, CT, n, m)
    return nis, 1, True
