"""Thrust models of paper 001 (Section IV-B): the projection model and the polynomial of eq. 34.

Conventions: NED navigation frame, body FRD, thrust ``f_c >= 0`` (N) acting along ``-b3``
(body up). Translation (eq. 1 with the inertial velocity, NED):
``m a_ned = m g e3 + R (f_d - f_c e3)``, so the down component is
``m z_ddot = m g + R_3 . f_d - f_c cos(roll) cos(pitch)`` with ``z_ddot`` the NED down
acceleration (positive down; an altitude ``h`` has ``h_ddot = -z_ddot``). Neglecting the drag
(eq. 32) gives the projection thrust ``f_c = m (g - z_ddot) / (cos(roll) cos(pitch))`` and,
with ``z_ddot = 0`` (steady hover), eq. 33.

Eq. 34 (the polynomial) works on normalised regressors; the paper does not say how it
normalises. Here (as in :mod:`windcli.sim.quad`) both are z-scores with constants fitted on
the calibration data and stored with the model:
``p_i = (PWM_i - pwm_mean) / pwm_std`` (PWM in us) and ``volt = (V - volt_mean) / volt_std``.
Then ``f_c = a1 - a2 sum p_i - a3 volt + a4 sum p_i^2 + a5 volt sum p_i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G = 9.80665  # m/s^2, standard gravity

#: regressor names of eq. 34, in the order of a1..a5
POLY_TERMS = ("1", "-sum(p)", "-volt", "sum(p^2)", "volt*sum(p)")


def projection_thrust(mass, roll, pitch, z_ddot=None, g: float = G):
    """Projection thrust (eqs. 32-33), N.

    Parameters
    ----------
    mass : float
        Vehicle mass, kg.
    roll, pitch : array_like
        Attitude, rad.
    z_ddot : array_like, optional
        NED down acceleration, m/s^2 (positive down). Omitted: 0 (eq. 33).
    g : float
        Gravity, m/s^2.

    Returns
    -------
    ndarray
        ``m (g - z_ddot) / (cos(roll) cos(pitch))``.
    """
    zdd = 0.0 if z_ddot is None else np.asarray(z_ddot, dtype=np.float64)
    c = np.cos(np.asarray(roll, dtype=np.float64)) * np.cos(np.asarray(pitch, dtype=np.float64))
    return mass * (g - zdd) / c


@dataclass
class ThrustNormalisation:
    """Z-score normalisation of eq. 34's regressors (PWM in us, voltage in V)."""

    pwm_mean: float
    pwm_std: float
    volt_mean: float
    volt_std: float

    @classmethod
    def fit(cls, pwm, voltage) -> ThrustNormalisation:
        """Mean and standard deviation of all PWM values (k, n) and of the voltage (n,)."""
        pwm = np.asarray(pwm, dtype=np.float64)
        v = np.asarray(voltage, dtype=np.float64)
        ok = np.all(np.isfinite(pwm), axis=0) & np.isfinite(v)
        ps = float(np.std(pwm[:, ok]))
        vs = float(np.std(v[ok]))
        return cls(
            pwm_mean=float(np.mean(pwm[:, ok])),
            pwm_std=ps if ps > 0 else 1.0,
            volt_mean=float(np.mean(v[ok])),
            volt_std=vs if vs > 0 else 1.0,
        )

    def apply(self, pwm, voltage):
        """Normalised ``p`` (k, n) and ``volt`` (n,) from PWM (us) and voltage (V)."""
        p = (np.asarray(pwm, dtype=np.float64) - self.pwm_mean) / self.pwm_std
        v = (np.asarray(voltage, dtype=np.float64) - self.volt_mean) / self.volt_std
        return p, v

    def to_dict(self) -> dict:
        return {
            "kind": "zscore",
            "pwm_mean": self.pwm_mean,
            "pwm_std": self.pwm_std,
            "volt_mean": self.volt_mean,
            "volt_std": self.volt_std,
        }

    @classmethod
    def from_dict(cls, d) -> ThrustNormalisation:
        return cls(
            float(d["pwm_mean"]), float(d["pwm_std"]), float(d["volt_mean"]), float(d["volt_std"])
        )


def poly_features(p, volt) -> np.ndarray:
    """Design matrix (n, 5) of eq. 34 from normalised ``p`` (k, n) and ``volt`` (n,).

    Columns ``[1, -sum p_i, -volt, sum p_i^2, volt sum p_i]`` (:data:`POLY_TERMS`), so that
    ``features @ a`` is eq. 34 with the paper's signs.
    """
    p = np.asarray(p, dtype=np.float64)
    v = np.asarray(volt, dtype=np.float64)
    s1, s2 = p.sum(axis=0), (p * p).sum(axis=0)
    return np.stack([np.ones_like(s1), -s1, -v, s2, v * s1], axis=-1)


@dataclass
class PolynomialThrust:
    """Eq. 34 with its normalisation: total thrust (N) from motor PWM (us) and battery V.

    Attributes
    ----------
    coefficients : tuple of 5 floats
        a1..a5 (N) in the paper's sign convention.
    norm : ThrustNormalisation
        The normalisation the coefficients were fitted with.
    """

    coefficients: tuple[float, float, float, float, float]
    norm: ThrustNormalisation
    kind: str = "polynomial"

    def __post_init__(self):
        self.coefficients = tuple(float(a) for a in self.coefficients)
        if len(self.coefficients) != 5:
            raise ValueError(f"eq. 34 has 5 coefficients, got {len(self.coefficients)}")

    def thrust(self, pwm, voltage):
        """Thrust (N), eq. 34, vectorised.

        Parameters
        ----------
        pwm : array_like (k, n)
            PWM per motor (rows) in us, e.g. the ``pwm_i`` columns of the ``motors`` stream.
        voltage : array_like (n,)
            Battery voltage, V.
        """
        p, v = self.norm.apply(pwm, voltage)
        return poly_features(p, v) @ np.asarray(self.coefficients)

    __call__ = thrust

    def vertex(self, voltage, spread=0.0):
        """Mean normalised PWM at the minimum of eq. 34 (per sample), for the given voltage (V).

        Thrust rises with PWM only above it: ``d f_c / d p_mean = 4 (-a2 + 2 a4 p_mean + a5 volt)``
        (plus nothing from ``spread = sum (p_i - p_mean)^2``, which does not move the vertex).
        """
        a = self.coefficients
        v = (np.asarray(voltage, dtype=np.float64) - self.norm.volt_mean) / self.norm.volt_std
        return (a[1] - a[4] * v) / (2.0 * a[3]) if a[3] != 0 else np.full(v.shape, -np.inf)

    def slope(self, pwm, voltage):
        """``d f_c / d p_mean`` (N per unit of the mean normalised PWM), per sample:
        ``4 (-a2 + 2 a4 p_mean + a5 volt)``."""
        a = self.coefficients
        p, v = self.norm.apply(pwm, voltage)
        return 4.0 * (-a[1] + 2.0 * a[3] * p.mean(axis=0) + a[4] * v)

    def rising(self, pwm, voltage):
        """Boolean mask: the samples on the rising branch of eq. 34 (thrust grows with PWM).
        The slope's sign, so also right for ``a4 <= 0`` (no vertex, or a maximum)."""
        return self.slope(pwm, voltage) > 0.0

    def renormalised(self, norm: ThrustNormalisation) -> PolynomialThrust:
        """The same function of PWM (us) and voltage (V), with coefficients for ``norm``.

        Eq. 34's regressors are closed under affine changes of ``p`` and ``volt``, so the
        conversion is exact (for four motors).
        """
        # p_old = al * p_new + be, v_old = ga * v_new + de
        al = norm.pwm_std / self.norm.pwm_std
        be = (norm.pwm_mean - self.norm.pwm_mean) / self.norm.pwm_std
        ga = norm.volt_std / self.norm.volt_std
        de = (norm.volt_mean - self.norm.volt_mean) / self.norm.volt_std
        a1, a2, a3, a4, a5 = self.coefficients
        k = 4.0  # motors: sum of a constant over the motors
        # f = a1 - a2 S1 - a3 v + a4 S2 + a5 v S1 with S1 = al S1' + k be,
        # S2 = al^2 S2' + 2 al be S1' + k be^2, v = ga v' + de
        c1 = a1 - a2 * k * be - a3 * de + a4 * k * be * be + a5 * de * k * be
        c_s1 = -a2 * al + 2 * a4 * al * be + a5 * de * al
        c_v = -a3 * ga + a5 * ga * k * be
        c_s2 = a4 * al * al
        c_vs1 = a5 * al * ga
        return PolynomialThrust((c1, -c_s1, -c_v, c_s2, c_vs1), norm)

    def to_dict(self) -> dict:
        return {
            "kind": "polynomial",
            "equation": "f_c = a1 - a2 sum p_i - a3 volt + a4 sum p_i^2 + a5 volt sum p_i",
            "coefficients": list(self.coefficients),
            "normalisation": self.norm.to_dict(),
        }

    @classmethod
    def from_dict(cls, d) -> PolynomialThrust:
        return cls(tuple(d["coefficients"]), ThrustNormalisation.from_dict(d["normalisation"]))


@dataclass
class ProjectionThrust:
    """Eq. 33 (or 32 with ``z_ddot``): thrust from the attitude and the mass only."""

    mass: float
    g: float = G
    kind: str = "projection"

    def thrust(self, roll, pitch, z_ddot=None):
        """Thrust (N); see :func:`projection_thrust`."""
        return projection_thrust(self.mass, roll, pitch, z_ddot, self.g)

    __call__ = thrust

    def to_dict(self) -> dict:
        return {"kind": "projection", "mass": self.mass, "g": self.g}

    @classmethod
    def from_dict(cls, d) -> ProjectionThrust:
        return cls(float(d["mass"]), float(d.get("g", G)))


def thrust_from_dict(d) -> PolynomialThrust | ProjectionThrust:
    """The thrust model a ``[thrust]`` table describes (``kind`` = polynomial | projection)."""
    kind = d.get("kind")
    if kind == "polynomial":
        return PolynomialThrust.from_dict(d)
    if kind == "projection":
        return ProjectionThrust.from_dict(d)
    raise ValueError(f"unknown thrust model kind {kind!r} (polynomial or projection)")


def fit_polynomial(pwm, voltage, thrust, norm: ThrustNormalisation | None = None):
    """Least-squares fit of eq. 34 to a thrust target.

    Parameters
    ----------
    pwm : array_like (k, n)
        Motor PWM, us.
    voltage : array_like (n,)
        Battery voltage, V.
    thrust : array_like (n,)
        Target thrust, N (the paper uses the projection thrust of eq. 33).
    norm : ThrustNormalisation, optional
        Fitted on ``pwm`` and ``voltage`` when omitted.

    Returns
    -------
    (PolynomialThrust, FitResult)
    """
    from windcli.models.fit import least_squares

    norm = norm or ThrustNormalisation.fit(pwm, voltage)
    p, v = norm.apply(pwm, voltage)
    res = least_squares(poly_features(p, v), thrust, [f"a{i}" for i in range(1, 6)])
    return PolynomialThrust(tuple(res.coef), norm), res
