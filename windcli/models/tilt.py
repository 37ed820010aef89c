"""Static tilt map (paper 001's ``static`` baseline): wind from the attitude alone.

A multirotor holding position leans INTO the wind: to cancel the drag, which points
downwind, its thrust (along ``-b3``) tilts upwind. So the horizontal part of the body down
axis ``b3 = R e3`` (third column of R: ``(R13, R23)`` in N, E) points the way the wind blows
TO, and ``wind_n, wind_e = speed(tilt) * (R13, R23) / |(R13, R23)|``.
The tilt is the angle between ``b3`` and the vertical, ``arccos(cos(roll) cos(pitch))``.

The speed map is one of

* ``tan_sqrt``: ``a tan(tilt) + b sqrt(tan(tilt))``;
* ``poly1``, ``poly2``, ``poly3``: polynomials in tilt (rad) of that order with intercept;

chosen by k-fold cross-validation (contiguous folds) in :func:`fit_tilt_map`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from windcli.models.fit import kfold_rmse, least_squares

CANDIDATES = ("tan_sqrt", "poly1", "poly2", "poly3")


def tilt_angle(roll, pitch):
    """Tilt of the body z axis from the vertical, rad: ``arccos(cos(roll) cos(pitch))``."""
    c = np.cos(np.asarray(roll, dtype=np.float64)) * np.cos(np.asarray(pitch, dtype=np.float64))
    return np.arccos(np.clip(c, -1.0, 1.0))


def tilt_azimuth(roll, pitch, yaw):
    """Direction (rad, clockwise from north) the horizontal part of ``b3`` points to.

    For a hovering vehicle this is the direction the wind blows TO.
    """
    r, p, y = (np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw))
    r13 = np.cos(r) * np.sin(p) * np.cos(y) + np.sin(r) * np.sin(y)
    r23 = np.cos(r) * np.sin(p) * np.sin(y) - np.sin(r) * np.cos(y)
    return np.arctan2(r23, r13)


def _features(form: str, tilt) -> tuple[np.ndarray, list[str]]:
    x = np.asarray(tilt, dtype=np.float64)
    if form == "tan_sqrt":
        t = np.tan(x)
        return np.stack([t, np.sqrt(np.clip(t, 0.0, None))], -1), ["a_tan", "b_sqrt_tan"]
    if form.startswith("poly") and form[4:].isdigit():
        k = int(form[4:])
        return np.stack([x**i for i in range(k + 1)], -1), [f"c{i}" for i in range(k + 1)]
    raise ValueError(f"unknown tilt map form {form!r}; choose one of {CANDIDATES}")


@dataclass
class TiltMap:
    """Wind speed (m/s) as a function of tilt (rad), and its direction from the tilt azimuth.

    Attributes
    ----------
    form : str
        One of :data:`CANDIDATES`.
    coefficients : list of float
        Of the form's regressors (see the module docstring).
    cv_rmse : dict
        Cross-validated RMS error (m/s) of every candidate tried.
    """

    form: str
    coefficients: list[float]
    cv_rmse: dict[str, float] = field(default_factory=dict)
    rms: float = float("nan")

    def speed(self, tilt):
        """Horizontal wind speed, m/s (clipped at 0)."""
        X, _ = _features(self.form, tilt)
        return np.clip(X @ np.asarray(self.coefficients), 0.0, None)

    def wind(self, roll, pitch, yaw):
        """Horizontal wind (wind_n, wind_e), m/s, blowing TO, from the attitude (rad)."""
        s = self.speed(tilt_angle(roll, pitch))
        az = tilt_azimuth(roll, pitch, yaw)
        return s * np.cos(az), s * np.sin(az)

    def to_dict(self) -> dict:
        return {
            "form": self.form,
            "coefficients": [float(c) for c in self.coefficients],
            "rms": float(self.rms),
            "cv_rmse": {k: float(v) for k, v in self.cv_rmse.items()},
        }

    @classmethod
    def from_dict(cls, d) -> TiltMap:
        return cls(
            d["form"],
            [float(c) for c in d["coefficients"]],
            dict(d.get("cv_rmse", {})),
            float(d.get("rms", float("nan"))),
        )


def fit_tilt_map(tilt, speed, candidates: Sequence[str] = CANDIDATES, k: int = 5) -> TiltMap:
    """Fit every candidate speed map and keep the one of least k-fold CV error.

    Parameters
    ----------
    tilt : array_like (n,)
        Tilt, rad (:func:`tilt_angle`).
    speed : array_like (n,)
        Horizontal wind speed (truth), m/s.
    candidates
        Forms to try.
    k
        Folds (contiguous blocks).
    """
    cv = {}
    for form in candidates:
        X, _ = _features(form, tilt)
        cv[form] = kfold_rmse(X, speed, k=k)
    best = min(cv, key=cv.get)
    X, _ = _features(best, tilt)
    res = least_squares(X, speed)
    return TiltMap(best, [float(c) for c in res.coef], cv, res.rms)
