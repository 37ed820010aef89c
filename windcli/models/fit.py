"""Ordinary least squares with the statistics a calibration report needs.

Everything here is plain linear algebra on a design matrix ``X`` (n, k) and a target ``y``
(n,): coefficients, their standard errors (from ``s^2 (X^T X)^-1`` with ``s^2`` the residual
variance on n - k degrees of freedom), R^2, residual RMS, the condition number of the
column-equilibrated design matrix and the number of samples used. Rows with a NaN anywhere
are dropped and not counted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: above this (column-scaled) condition number a fit is reported as ill-conditioned
ILL_CONDITIONED = 1e3


@dataclass
class FitResult:
    """Result of :func:`least_squares`.

    Attributes
    ----------
    names : list of str
        Regressor names, one per column of the design matrix.
    coef : ndarray (k,)
        Least-squares coefficients (units of y per unit of each regressor).
    stderr : ndarray (k,)
        Standard errors of ``coef`` (NaN when there are no spare degrees of freedom).
    r2 : float
        Coefficient of determination ``1 - SS_res / SS_tot`` (``SS_tot`` about the mean of
        y, also for a fit without intercept, so it can be negative for a poor model).
    rms : float
        Root mean square of the residuals ``y - X coef`` (units of y).
    cond : float
        2-norm condition number of ``X`` after scaling each column to unit length (how
        collinear the regressors are, independent of their units).
    n : int
        Samples used (finite rows).
    residuals : ndarray (n,)
        The residuals of the rows used.
    cov : ndarray (k, k)
        Covariance of ``coef``.
    """

    names: list[str]
    coef: np.ndarray
    stderr: np.ndarray
    r2: float
    rms: float
    cond: float
    n: int
    residuals: np.ndarray = field(repr=False)
    cov: np.ndarray = field(repr=False)

    @property
    def ill_conditioned(self) -> bool:
        return not (self.cond < ILL_CONDITIONED)

    def as_dict(self) -> dict[str, float]:
        """Coefficient name -> value."""
        return {k: float(v) for k, v in zip(self.names, self.coef, strict=True)}

    def summary(self) -> dict:
        """JSON/TOML-friendly statistics (no arrays of samples)."""
        return {
            "names": list(self.names),
            "coef": [float(c) for c in self.coef],
            "stderr": [float(s) for s in self.stderr],
            "r2": float(self.r2),
            "rms": float(self.rms),
            "cond": float(self.cond),
            "n": int(self.n),
        }


def finite_rows(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows where ``X`` and ``y`` are all finite."""
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return np.isfinite(y) & np.all(np.isfinite(X.reshape(len(y), -1)), axis=1)


def scaled_condition_number(X: np.ndarray) -> float:
    """Condition number of ``X`` with every column scaled to unit 2-norm."""
    X = np.asarray(X, dtype=np.float64)
    norms = np.linalg.norm(X, axis=0)
    if X.size == 0 or np.any(norms == 0):
        return math.inf
    s = np.linalg.svd(X / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def least_squares(X, y, names: Sequence[str] | None = None) -> FitResult:
    """Fit ``y ~ X c`` by ordinary least squares.

    Parameters
    ----------
    X : array_like (n, k)
        Design matrix (include a column of ones for an intercept).
    y : array_like (n,)
        Target.
    names : sequence of str, optional
        Regressor names (default ``x0``, ``x1``...).

    Returns
    -------
    FitResult

    Raises
    ------
    ValueError
        Fewer finite rows than regressors.
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    k = X.shape[1]
    names = list(names) if names is not None else [f"x{i}" for i in range(k)]
    if len(names) != k:
        raise ValueError(f"{len(names)} names for {k} regressors")
    ok = finite_rows(X, y)
    X, y = X[ok], y[ok]
    n = len(y)
    if n < k:
        raise ValueError(f"least squares needs at least {k} finite samples, got {n}")
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    ss_res = float(res @ res)
    dy = y - y.mean()
    ss_tot = float(dy @ dy)
    dof = n - k
    s2 = ss_res / dof if dof > 0 else math.nan
    xtx_inv = np.linalg.pinv(X.T @ X)
    cov = s2 * xtx_inv
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if dof > 0 else np.full(k, math.nan)
    return FitResult(
        names=names,
        coef=coef,
        stderr=stderr,
        r2=1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan,
        rms=math.sqrt(ss_res / n) if n else math.nan,
        cond=scaled_condition_number(X),
        n=n,
        residuals=res,
        cov=cov,
    )


def kfold_rmse(X, y, k: int = 5, contiguous: bool = True, seed: int = 0) -> float:
    """Cross-validated prediction RMS of the least-squares fit ``y ~ X c`` (:func:`kfold`)."""
    return kfold(X, y, k, contiguous, seed)["rms"]


def kfold(X, y, k: int = 5, contiguous: bool = True, seed: int = 0) -> dict:
    """Cross-validated prediction errors of the least-squares fit ``y ~ X c``: each fold is
    predicted by the fit on the others.

    Parameters
    ----------
    X, y
        Design matrix (n, p) and target (n,); non-finite rows are dropped.
    k
        Number of folds.
    contiguous
        Folds are contiguous blocks of samples (the honest choice for time series, where
        neighbours are correlated); otherwise a seeded random partition.
    seed
        Seed of the random partition.

    Returns
    -------
    dict
        ``rms`` (units of y), ``r2`` (``1 - SS_cv / SS_tot``: below 0 when the held-out folds
        are predicted worse than by their mean), ``folds`` and ``n``.
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    ok = finite_rows(X, y)
    X, y = X[ok], y[ok]
    n = len(y)
    if n < 2 * k:
        raise ValueError(f"{k}-fold cross-validation needs at least {2 * k} samples, got {n}")
    idx = np.arange(n) if contiguous else np.random.default_rng(seed).permutation(n)
    sq = 0.0
    for fold in np.array_split(idx, k):
        train = np.ones(n, bool)
        train[fold] = False
        c, *_ = np.linalg.lstsq(X[train], y[train], rcond=None)
        e = y[fold] - X[fold] @ c
        sq += float(e @ e)
    dy = y - y.mean()
    ss_tot = float(dy @ dy)
    return {
        "rms": math.sqrt(sq / n),
        "r2": 1.0 - sq / ss_tot if ss_tot > 0 else math.nan,
        "folds": int(k),
        "n": int(n),
    }
