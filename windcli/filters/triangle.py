"""``triangle``: the direct wind triangle, the baseline every fixed-wing filter must beat.

No loop and no model of the aircraft: at each GPS velocity sample (time ``t``, after the GPS
latency is removed)::

    w = v_gps - R(roll, pitch, yaw) v_a,   v_a = V [cos a cos b, sin b, sin a cos b]

``V`` the airspeed stream (the pitot's, read as the airspeed magnitude; a pitot along the
body x axis reads ``V cos a cos b`` instead, 0.3 % less at 4 deg of alpha), ``a, b`` the
angle of attack and sideslip (aerodynamic definitions, rad), ``R`` body FRD -> NED from the
autopilot's attitude. The rows are the airspeed samples, the GPS velocity and the other
streams interpolated there (the helix's turbulence decorrelates in 0.3 s, faster than a
5 Hz GPS: rows at the GPS rate, interpolated in between, scored 3 m/s). With ``Config.window``
> 0 the wind is the centred running mean over that many seconds: a low-pass that trades the
vanes' noise against the turbulence it smooths away. Measured (seeds 0-1): on the helix
(sigma 3 m/s turbulence) window 0 gives 0.23 / 0.25 / 0.49 m/s (N/E/D; the vertical from
the interpolated GPS climb rate in the helix's pull-ups) and 1 s gives 2.1-2.3 m/s; on the
calm survey with its 0.1 rad vanes window 0 gives 0.8 / 1.3 / 1.5 m/s and 1 s 0.19 / 0.23 /
0.22 m/s.

Missing sensors, stated in the output's warnings:

* no sideslip vane: ``b = 0`` with the std ``beta_std_missing`` (default 3 deg: the sideslip
  of a coordinated fixed-wing rarely exceeds it);
* no alpha vane: ``a = pitch - gamma``, ``gamma = atan2(-v_d, |v_h|)`` the flight-path angle
  over the ground (exact for wings-level flight in still vertical air; with bank ``phi`` the
  body pitch no longer lies in the vertical plane of the track and a vertical wind shifts
  it), with the std ``alpha_std_missing`` (default 3 deg).

The std of each component is propagated to first order from independent errors::

    d w = d v - (R v_a / V) dV - R (dv_a/da) da - R (dv_a/db) db + S(R v_a) d theta

plus the GPS velocity's interpolation error between its samples (a std of 1/4 of its second
difference: twice the bound of a parabola's, for the noise and the jerk) (``S`` the
cross-product matrix; ``d theta`` the attitude error as a small NED rotation,
``R+ = exp(S(d theta)) R``, whose covariance is taken as ``diag(roll, pitch, yaw std^2)``).
White sensor noise (GPS velocity, airspeed, vanes) is divided by the square root of the
samples averaged in the window; the attitude error is a bias of
the autopilot's estimate over seconds, not averaged. Checked against finite differences in
tests/test_triangle.py.

Offline helpers shared with the filters (:mod:`windcli.filters.fixedwing`):
``gps_latency`` (a number or ``"auto"``: the lag of the GPS acceleration behind the
accelerometer, needs the ``imu`` stream) and ``pitot_scale`` (a number or ``"auto"``: the
batch wind-triangle fit of the whole log).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from windcli.filters import fixedwing as fw
from windcli.filters.runner import FilterError

NAME = "triangle"
VEHICLE = "fixedwing"
DESCRIPTION = "direct wind triangle: GPS velocity minus the attitude-rotated air velocity"
NEEDS = ("gps", "attitude", "airspeed")
MEASUREMENTS: tuple[str, ...] = ()
MEAS_DIMS: tuple[int, ...] = ()
STATES = ("wind_n", "wind_e", "wind_d")
STATE_UNITS = ("m/s", "m/s", "m/s")
#: what an airspeed column may measure (Config.pitot)
PITOT_KINDS = ("airspeed", "body_x")


@dataclass
class Config:
    """Wind-triangle settings.

    Attributes
    ----------
    window : float
        Boxcar over which every stream is averaged at each GPS time, s (0: interpolated, the
        instantaneous triangle).
    gps_vel_std, airspeed_std, alpha_std, beta_std : float
        White noise of one sample: m/s, m/s, rad, rad (Table 2 of paper 000).
    roll_std, pitch_std, yaw_std : float
        Error of the autopilot's attitude, rad (not averaged: correlated over seconds).
    alpha_std_missing, beta_std_missing : float
        Std of the angle used without its vane (module docstring), rad.
    gps_latency : float or "auto"
        As for the fixed-wing filters (:class:`windcli.filters.fixedwing.FixedWingConfig`).
    pitot_scale : float or "auto"
        The airspeed is divided by it; ``"auto"``: the batch fit
        (:func:`windcli.filters.fixedwing.estimate_airspeed_factor`).
    airspeed_min : float
        Rows with a lower airspeed (on the ground, stalled) are left out, m/s.
    pitot : str
        What the airspeed column measures: ``"airspeed"`` (default) the air-relative speed
        ``V`` (a pitot-static tube reads it within a fraction of a percent to +-15 deg of
        incidence); ``"body_x"`` its body-x component ``u = V cos(alpha) cos(beta)`` (paper
        000 eq. 15, windcli's survey simulator).
    """

    window: float = 0.0
    gps_vel_std: float = 0.1
    airspeed_std: float = 0.3
    alpha_std: float = 0.1
    beta_std: float = 0.1
    roll_std: float = math.radians(0.5)
    pitch_std: float = math.radians(0.5)
    yaw_std: float = math.radians(2.0)
    alpha_std_missing: float = math.radians(3.0)
    beta_std_missing: float = math.radians(3.0)
    gps_latency: float | str = 0.0
    pitot_scale: float | str = 1.0
    airspeed_min: float = 8.0
    pitot: str = "airspeed"

    def __post_init__(self):
        if self.pitot not in PITOT_KINDS:
            raise FilterError(f"[triangle] pitot must be one of {PITOT_KINDS}, not {self.pitot!r}")
        for k in ("window", "gps_vel_std", "airspeed_std", "alpha_std", "beta_std"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise FilterError(f"[triangle] {k} must be a number >= 0, not {v!r}")


def air_velocity(V, alpha, beta):
    """Body-axis air velocity ``V [cos a cos b, sin b, sin a cos b]`` (n, 3), m/s."""
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    return np.stack([V * ca * cb, V * sb, V * sa * cb], -1)


def wind(v, R, V, alpha, beta):
    """The triangle ``w = v - R v_a`` for rows of GPS velocity ``v`` (n, 3), rotations ``R``
    (n, 3, 3), airspeed ``V``, angles ``alpha``, ``beta`` (n,)."""
    return v - np.einsum("nij,nj->ni", R, air_velocity(V, alpha, beta))


def wind_jacobians(R, V, alpha, beta):
    """First-order sensitivities of :func:`wind` (module docstring): ``dV`` (n, 3),
    ``dalpha`` (n, 3), ``dbeta`` (n, 3) and ``dtheta`` (n, 3, 3) for a small NED rotation
    of the attitude (``d w / d v`` is the identity)."""
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    z = np.zeros_like(V)
    da = np.stack([-V * sa * cb, z, V * ca * cb], -1)
    db = np.stack([-V * ca * sb, V * cb, -V * sa * sb], -1)
    rv = np.einsum("nij,nj->ni", R, air_velocity(V, alpha, beta))
    S = np.zeros((len(V), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -rv[:, 2], rv[:, 1], -rv[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = rv[:, 2], -rv[:, 1], rv[:, 0]
    return (
        -np.einsum("nij,nj->ni", R, air_velocity(np.ones_like(V), alpha, beta)),
        -np.einsum("nij,nj->ni", R, da),
        -np.einsum("nij,nj->ni", R, db),
        S,
    )


def _at(t_src, y, t_out):
    """``y(t_src)`` interpolated linearly at ``t_out`` over its finite samples."""
    ok = np.isfinite(y) & np.isfinite(t_src)
    if ok.sum() < 2:
        raise FilterError("too few finite samples")
    return np.interp(t_out, t_src[ok], y[ok])


def _rate(t):
    return (len(t) - 1) / max(float(t[-1] - t[0]), 1e-9)


def running_mean(y, k):
    """Centred running mean over ``k`` rows of each column of ``y`` (n, c), the window
    shortened at the ends; and the rows in each window (n,)."""
    if k <= 1:
        return y, np.ones(len(y))
    ker = np.ones(k)
    den = np.convolve(np.ones(len(y)), ker, "same")
    return np.stack([np.convolve(y[:, i], ker, "same") / den for i in range(y.shape[1])], -1), den


def estimate(flight, calibration, config: Config, start=None, end=None):
    """Columns and units of the estimates (no kernel); see the module docstring."""
    config = config if config is not None else Config()
    warnings: list[str] = []
    gps = flight["gps"]
    if not all(f"vel_{c}" in gps for c in "ned"):
        raise FilterError("filter 'triangle' needs the GPS velocity (gps vel_n/e/d)")
    tg = np.asarray(gps.t, dtype=np.float64)
    vg = np.stack([np.asarray(gps[f"vel_{c}"], dtype=np.float64) for c in "ned"], -1)
    ok = np.all(np.isfinite(vg), axis=1) & np.isfinite(tg)
    tg, vg = tg[ok], vg[ok]
    if len(tg) < 3:
        raise FilterError("the gps stream has fewer than 3 finite velocity rows")
    latency = config.gps_latency
    if isinstance(latency, str):
        if latency != "auto":
            raise FilterError(f"gps_latency must be a number of seconds or 'auto', not {latency!r}")
        if "imu" in flight and all(f"accel_{c}" in flight["imu"] for c in "xyz"):
            imu = flight["imu"]
            acc = np.stack([np.asarray(imu[f"accel_{c}"], dtype=np.float64) for c in "xyz"], -1)
            est = fw.estimate_gps_latency(np.asarray(imu.t), acc, np.column_stack([tg, vg]))
            latency = est["latency"]
            if est["warning"]:
                warnings.append(est["warning"])
        else:
            latency = 0.0
            warnings.append("gps_latency auto: no imu stream; latency 0 s")
    tg = tg - float(latency)

    ar = flight["airspeed"]
    if "airspeed" not in ar:
        raise FilterError("the airspeed stream has no 'airspeed' column")
    ta = np.asarray(ar.t, dtype=np.float64)
    Vraw = np.asarray(ar["airspeed"], dtype=np.float64)
    att = flight["attitude"]
    t_att = np.asarray(att.t, dtype=np.float64)
    # the output rows: the airspeed samples inside every span (the GPS velocity interpolated:
    # turbulence decorrelates faster than the GPS rate)
    lo, hi = max(tg[0], t_att[0]), min(tg[-1], t_att[-1])
    keep = np.isfinite(Vraw) & (ta >= lo) & (ta <= hi)
    t, V = ta[keep], Vraw[keep]
    if start is not None:
        keep2 = t >= start
        t, V = t[keep2], V[keep2]
    if end is not None:
        keep2 = t <= end
        t, V = t[keep2], V[keep2]
    if len(t) < 2:
        raise FilterError("no airspeed sample inside the GPS and attitude spans and time range")
    v = np.stack([np.interp(t, tg, vg[:, i]) for i in range(3)], -1)
    # the linear interpolation's error between GPS samples: a parabola's is up to 1/8 of the
    # second difference (pull-ups give metres per second); 1/4 taken as its std
    d2 = np.zeros_like(vg)
    d2[1:-1] = np.abs(vg[2:] - 2 * vg[1:-1] + vg[:-2])
    interp_var = np.stack([np.interp(t, tg, d2[:, i]) for i in range(3)], -1) ** 2 / 16.0
    roll = _at(t_att, np.asarray(att["roll"], dtype=np.float64), t)
    pitch = _at(t_att, np.asarray(att["pitch"], dtype=np.float64), t)
    yaw = _at(t_att, np.unwrap(np.asarray(att["yaw"], dtype=np.float64)), t)
    angles = flight["air_angles"] if "air_angles" in flight else None
    std_a = np.full(len(t), config.alpha_std_missing)
    std_b = np.full(len(t), config.beta_std_missing)
    white_a = white_b = 0.0  # the vanes' white noise (averaged), beside the missing-vane std
    if angles is not None and "alpha" in angles:
        alpha = _at(np.asarray(angles.t, float), np.asarray(angles["alpha"], float), t)
        std_a[:], white_a = 0.0, config.alpha_std
    else:
        gamma = np.arctan2(-v[:, 2], np.hypot(v[:, 0], v[:, 1]))
        alpha = pitch - gamma
        warnings.append(
            "no alpha vane: alpha = pitch - flight-path angle (wings-level, still vertical air), "
            f"std {math.degrees(config.alpha_std_missing):.1f} deg"
        )
    if angles is not None and "beta" in angles:
        beta = _at(np.asarray(angles.t, float), np.asarray(angles["beta"], float), t)
        std_b[:], white_b = 0.0, config.beta_std
    else:
        beta = np.zeros(len(t))
        warnings.append(
            f"no sideslip vane: beta = 0, std {math.degrees(config.beta_std_missing):.1f} deg"
        )
    scale = config.pitot_scale
    if isinstance(scale, str):
        if scale != "auto":
            raise FilterError(f"pitot_scale must be a number or 'auto', not {scale!r}")
        fit = fw.estimate_airspeed_factor(
            np.column_stack([tg, vg]), np.column_stack([ta, Vraw]),
            airspeed_min=config.airspeed_min,
        )  # fmt: skip
        scale = 1.0 / fit["factor"]
        if fit["warning"]:
            warnings.append(fit["warning"].replace("airspeed_scale0", "pitot_scale"))
    V = V / float(scale)
    if config.pitot == "body_x":
        V = V / (np.cos(alpha) * np.cos(beta))  # u = V cos(alpha) cos(beta)

    from windcli.geometry import euler_to_rotmat

    R = np.asarray(euler_to_rotmat(roll, pitch, yaw), dtype=np.float64)
    w = wind(v, R, V, alpha, beta)
    jV, ja, jb, jt = wind_jacobians(R, V, alpha, beta)
    use = (V > config.airspeed_min) & np.all(np.isfinite(w), axis=1)
    if use.sum() < 2:
        raise FilterError(f"no airspeed sample above {config.airspeed_min:g} m/s in the time range")
    t, w, jV, ja, jb, jt = t[use], w[use], jV[use], ja[use], jb[use], jt[use]
    interp_var = interp_var[use]
    std_a, std_b = std_a[use], std_b[use]
    k = max(1, int(round(config.window * _rate(t)))) if config.window > 0 else 1
    w, n = running_mean(w, k)
    # white noise, over the samples averaged: the air data at their rate, the GPS at its own
    n_gps = np.maximum(n * _rate(tg) / _rate(t), 1.0)
    var = (config.gps_vel_std**2 / n_gps)[:, None] + (
        jV**2 * config.airspeed_std**2 + ja**2 * white_a**2 + jb**2 * white_b**2
    ) / n[:, None]
    # correlated over the window, not averaged: the attitude's error, the missing vanes' std
    Sig = np.array([config.roll_std, config.pitch_std, config.yaw_std]) ** 2
    var += np.einsum("nij,j,nij->ni", jt, Sig, jt)
    var += ja**2 * (std_a**2)[:, None] + jb**2 * (std_b**2)[:, None] + interp_var
    std = np.sqrt(var)
    cols = {"t": t}
    units = {}
    for i, c in enumerate("ned"):
        cols[f"wind_{c}"] = w[:, i]
        cols[f"wind_{c}_std"] = std[:, i]
        units[f"wind_{c}"] = units[f"wind_{c}_std"] = "m/s"
    return cols, units, warnings
