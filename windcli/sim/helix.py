"""The ``fixedwing-helix`` scenario of paper 002 (Ahmed & Woolsey), Section 5 and Appendix A.

The MTD2 aircraft (Table 1) flies in 6-DOF with the identified aerodynamic model of eqs.
(14)-(16) (Table 2 coefficients), gravity and propeller thrust, under a simple autopilot:
trimmed wings-level flight at constant altitude, then a smooth transition into a steady
descending helical turn at about 20 m/s airspeed, through 1-D von Karman turbulence (eq. 13,
L = 20 ft, sigma = 10 ft/s).

Model choices (the paper's text has typos; each choice below was checked numerically):

* Units. Table 1 is already SI (kg, kg m^2, m); the aerodynamic coefficients are
  non-dimensional. Only the turbulence is imperial: L = 20 ft = 6.096 m, sigma = 10 ft/s =
  3.048 m/s and the band 1e-4 .. 1 rad/ft = 3.28e-4 .. 3.281 rad/m (eq. 13 is homogeneous in
  the length unit, so it is evaluated in SI directly).
* Thrust, eqs. (14), (16a). xi = D^4 rho eta_e eta_n n^2 with n = delta_tps the propeller speed
  in rev/s (J = V / (n D) is the advance ratio). With the printed signs C_J is negative for every
  J < 1.25 and the largest thrust is reached at n = 0 (a windmill pushing the aircraft), so the
  signs are flipped: C_J = 0.131 + 0.040 J - 0.116 J^2 (static thrust coefficient 0.131, zero
  thrust at J = 1.25, windmilling drag beyond), the shape of a real propeller curve. We write
  T = rho eta_e eta_n D^2 (C_J0 n^2 D^2 + C_J1 V n D + C_J2 V^2), which is the same thing
  without the division by n.
* ``alpha_dot`` in eq. (16f) is made non-dimensional like the rates, alpha_dot c / (2 V)
  (the usual convention; the dimensional reading gives a pitch moment 150 times larger).
* Inertia: I = [[Ixx, 0, -Ixz], [0, Iyy, 0], [-Ixz, 0, Izz]] with the Table 1 Ixz = 0.024
  (the usual sign convention of the product of inertia).
* Eq. (1d) is omega_dot = I^-1 (I omega x omega) + m_A with m_A = I^-1 M_A, so the ``aero``
  stream gives m_A in rad/s^2 (moment pre-multiplied by the inverse inertia, as the paper
  defines it) and f_A in N/kg = m/s^2 (aerodynamic plus thrust force over mass).
* C_X0 = -0.428 is kept as printed although it means a drag of about 44 N at 20 m/s
  (L/D about 0.7, about 0.9 kW of propulsive power); ``aero=`` overrides any coefficient.
* Air density: ISA at the starting altitude, constant over the flight.

Wind inside the step-by-step integration. The integrator needs the wind at the current point.
Frozen turbulence (Taylor) is a function of the distance flown through the air mass,
``s = integral of the airspeed dt``; the wind is tabulated once on a fine grid of ``s`` and
interpolated linearly in the loop (``s`` is integrated as a 14th state). The table comes from
``wind.along_path`` called on a synthetic straight path due North at the nominal airspeed,
which is exactly the assumption under which the paper writes eq. (13) ("nominal aircraft
motion is due North": components N, E, D = Phi_11, Phi_22, Phi_33). ``wind`` may also be a
3-vector (a constant wind) or ``None`` (3 m/s mean plus a local von Karman stand-in with the
paper's L and sigma, synthesised by FFT from eq. (13)).

The autopilot uses the true state (it is the simulator's controller, not a navigation
filter): pitch-attitude and rate loops on the elevator under a climb-rate loop with integral
action, a bank loop on the ailerons, a yaw damper with sideslip feedback on the rudder, and a
PI airspeed loop on the propeller speed with a low-passed airspeed. Each loop's feed-forward
is the steady-turn value (body rates of a coordinated turn, the extra angle of attack of a
load factor 1/cos(phi)).

Integration: classic RK4 at the IMU rate, the controls held over each step (the autopilot
runs at the IMU rate), the quaternion renormalised after each step. The loop is plain Python
on floats (no numpy inside: a numpy call on a 3-vector costs more than the arithmetic); one
RK4 step costs about 70 us, so a 120 s flight at 100 Hz takes about 0.8 s (measured, one core).
For campaigns :func:`simulate_many` runs the same loop once on arrays of one element per
flight: about 0.37 s per 150 s flight in batches of 100, 0.19 s in batches of 400 (memory:
about 20 floats per step and flight). The IMU specific force and the ``aero`` inputs are the
first RK4 stage at each sample, so they are exactly the model's forces at the sample time.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from windcli.geometry import euler_to_quat, ned_to_geodetic, quat_to_euler
from windcli.geometry import quat_to_rotmat as _rotmats
from windcli.sim.base import SimResult

G = 9.80665  # m/s^2
FT = 0.3048  # m per foot (the paper's turbulence is given in ft and ft/s)

#: MTD2 mass and geometry, paper 002 Table 1 (SI as printed)
MTD2_BODY: dict[str, float] = {
    "mass": 3.311,  # kg
    "Ixx": 0.319,  # kg m^2
    "Iyy": 0.267,
    "Izz": 0.471,
    "Ixz": 0.024,
    "b": 1.80,  # wing span, m
    "c": 0.254,  # mean aerodynamic chord, m
    "S": 0.457,  # wing area, m^2
    "D": 0.254,  # propeller diameter, m
    "eta_n": 2.0,  # number of propellers
    "eta_e": 0.90,  # propeller efficiency
}

#: MTD2 aerodynamic coefficients, paper 002 Table 2 (C_J signs flipped, see the module notes)
MTD2_AERO: dict[str, float] = {
    "CJ0": 0.131,
    "CJ1": 0.040,
    "CJ2": -0.116,
    "CX0": -0.428,
    "CXde": 0.051,
    "CXa": 0.282,
    "CXa2": 3.292,
    "CYp": 0.221,
    "CYr": 0.230,
    "CYda": 0.118,
    "CYdr": 0.136,
    "CYb": -0.525,
    "CZ0": -0.225,
    "CZq": -12.54,
    "CZa": -4.451,
    "Cm0": 0.008,
    "Cmq": -14.02,
    "Cmde": -0.415,
    "Cma": -0.471,
    "Cmad": 0.550,
    "Clp": -0.386,
    "Clda": -0.137,
    "Clb": -0.039,
    "Cnr": -0.119,
    "Cnda": 0.013,
    "Cndr": -0.068,
    "Cnb": 0.103,
}

#: the paper's turbulence (Section 5): length scale and intensity, converted from ft and ft/s
PAPER_TURBULENCE_LENGTH = 20.0 * FT  # m
PAPER_TURBULENCE_SIGMA = 10.0 * FT  # m/s
#: eq. (13) band, 1e-4 .. 1 rad/ft, in rad/m
PAPER_OMEGA_BAND = (1e-4 / FT, 1.0 / FT)

DEFAULT_MEAN_WIND = (1.5, 2.598, 0.0)  # m/s blowing-to NED: 3 m/s from 240 deg
DEFAULT_UTC_START = _dt.datetime(2024, 6, 15, 16, 0, 0, tzinfo=_dt.UTC)

_SURFACE_LIMIT = 0.35  # rad, control-surface travel
_PROP_MAX = 400.0  # rev/s


def isa_density(h: float) -> float:
    """ISA troposphere air density (kg/m^3) at geopotential height ``h`` (m)."""
    temp = 288.15 - 0.0065 * h
    return 1.225 * (temp / 288.15) ** (G / (287.053 * 0.0065) - 1.0)


def _params(aero: dict | None, body: dict | None) -> dict[str, float]:
    p = {**MTD2_BODY, **MTD2_AERO}
    for extra in (body, aero):
        if extra:
            unknown = set(extra) - set(p)
            if unknown:
                raise ValueError(f"unknown MTD2 parameters {sorted(unknown)}")
            p.update(extra)
    return p


def forces_moments(vr, omega, controls, rho, P, alpha_dot=0.0):
    """Aerodynamic + thrust force and moment in body axes, paper 002 eqs. (14)-(16).

    Parameters
    ----------
    vr : sequence of 3 floats
        Air-relative velocity in body axes (u, v, w), m/s.
    omega : sequence of 3 floats
        Body rates (p, q, r), rad/s.
    controls : sequence of 4 floats
        Aileron, elevator, rudder (rad) and propeller speed delta_tps (rev/s).
    rho : float
        Air density, kg/m^3.
    P : dict
        Parameters (:data:`MTD2_BODY` and :data:`MTD2_AERO` keys).
    alpha_dot : float
        Rate of the angle of attack, rad/s (eq. 16f, used as alpha_dot c / 2V).

    Returns
    -------
    tuple
        (Fx, Fy, Fz) in N and (L, M, N) in N m, body FRD.
    """
    u, v, w = vr
    p, q, r = omega
    da, de, dr, n = controls
    V = math.sqrt(u * u + v * v + w * w)
    al = math.atan2(w, u)
    be = math.asin(v / V)
    qs = 0.5 * rho * V * V * P["S"]
    b2v, c2v = P["b"] / (2.0 * V), P["c"] / (2.0 * V)
    ph, qh, rh = p * b2v, q * c2v, r * b2v
    D = P["D"]
    thrust = (
        rho
        * P["eta_e"]
        * P["eta_n"]
        * D
        * D
        * (P["CJ0"] * n * n * D * D + P["CJ1"] * V * n * D + P["CJ2"] * V * V)
    )
    fx = qs * (P["CX0"] + P["CXde"] * de + P["CXa"] * al + P["CXa2"] * al * al) + thrust
    fy = qs * (P["CYp"] * ph + P["CYr"] * rh + P["CYda"] * da + P["CYdr"] * dr + P["CYb"] * be)
    fz = qs * (P["CZ0"] + P["CZq"] * qh + P["CZa"] * al)
    ml = qs * P["b"] * (P["Clp"] * ph + P["Clda"] * da + P["Clb"] * be)
    mm = (
        qs
        * P["c"]
        * (P["Cm0"] + P["Cmq"] * qh + P["Cmde"] * de + P["Cma"] * al + P["Cmad"] * alpha_dot * c2v)
    )
    mn = qs * P["b"] * (P["Cnr"] * rh + P["Cnda"] * da + P["Cndr"] * dr + P["Cnb"] * be)
    return (fx, fy, fz), (ml, mm, mn)


@dataclass(frozen=True)
class Trim:
    """A wings-level trim at airspeed ``airspeed`` and flight-path angle ``gamma``.

    Attributes are SI: angle of attack ``alpha`` and pitch ``theta`` (rad), ``elevator`` (rad),
    ``prop_speed`` (rev/s), ``thrust`` (N), ``residual`` (the X, Z force residuals in N and the
    pitch moment residual in N m at the solution).
    """

    airspeed: float
    gamma: float
    rho: float
    alpha: float
    theta: float
    elevator: float
    prop_speed: float
    thrust: float
    residual: tuple[float, float, float]


def trim(airspeed=20.0, gamma=0.0, rho=1.225, aero=None, body=None) -> Trim:
    """Wings-level, zero-sideslip trim of the MTD2 (scipy least squares on eqs. 14-16).

    Solves X, Z force and pitch-moment balance for (alpha, elevator, propeller speed) with
    theta = alpha + gamma, p = q = r = 0 and no lateral inputs (the lateral coefficients of
    eq. 16 vanish identically there).

    Parameters
    ----------
    airspeed : float
        m/s.
    gamma : float
        Flight-path angle relative to the air, rad (negative descending).
    rho : float
        Air density, kg/m^3.
    aero, body : dict, optional
        Overrides of :data:`MTD2_AERO` / :data:`MTD2_BODY`.
    """
    P = _params(aero, body)
    m = P["mass"]

    def res(x):
        al, de, n = x
        vr = (airspeed * math.cos(al), 0.0, airspeed * math.sin(al))
        (fx, _, fz), (_, mm, _) = forces_moments(vr, (0.0, 0.0, 0.0), (0.0, de, 0.0, n), rho, P)
        th = al + gamma
        return [fx - m * G * math.sin(th), fz + m * G * math.cos(th), mm]

    sol = least_squares(res, [0.02, 0.0, 150.0], x_scale=[0.05, 0.05, 50.0], xtol=1e-14)
    al, de, n = (float(v) for v in sol.x)
    r = res(sol.x)
    vr = (airspeed * math.cos(al), 0.0, airspeed * math.sin(al))
    (fx, _, _), _ = forces_moments(vr, (0.0, 0.0, 0.0), (0.0, de, 0.0, n), rho, P)
    qs = 0.5 * rho * airspeed**2 * P["S"]
    thrust = fx - qs * (P["CX0"] + P["CXde"] * de + P["CXa"] * al + P["CXa2"] * al * al)
    if max(abs(v) for v in r) > 1e-6 or not 0.0 < n < _PROP_MAX:
        raise RuntimeError(f"no trim at {airspeed} m/s, gamma {gamma} rad: residual {r}, n {n}")
    return Trim(airspeed, gamma, rho, al, al + gamma, de, n, thrust, tuple(float(v) for v in r))


def vonkarman_1d(rng, n, ds, sigma, length, band=PAPER_OMEGA_BAND) -> np.ndarray:
    """Frozen 1-D von Karman turbulence on a grid of ``n`` points spaced ``ds`` (m), eq. (13).

    FFT synthesis: white Gaussian noise shaped by sqrt(Phi(Omega) dOmega n), so that the
    variance is the integral of the two-sided spectra (13a)-(13c) over the ``band`` (rad/m),
    i.e. sigma^2 for the full band. Components: longitudinal (13a) for North, lateral (13b,
    13c) for East and Down - the paper's nominal path due North. The field is periodic over
    ``n ds``; make the grid longer than the path. Returns (3, n) in m/s.
    """
    om = 2.0 * np.pi * np.fft.rfftfreq(n, ds)  # rad/m
    dom = 2.0 * np.pi / (n * ds)
    x = (1.339 * length * om) ** 2
    phi_long = length * sigma**2 / np.pi / (1.0 + x) ** (5.0 / 6.0)
    phi_lat = length * sigma**2 / (2.0 * np.pi) * (1.0 + 8.0 / 3.0 * x) / (1.0 + x) ** (11.0 / 6.0)
    inband = (om >= band[0]) & (om <= band[1])
    out = np.empty((3, n))
    for i, phi in enumerate((phi_long, phi_lat, phi_lat)):
        h = np.sqrt(np.where(inband, phi, 0.0) * dom * n)
        out[i] = np.fft.irfft(np.fft.rfft(rng.standard_normal(n)) * h, n)
    return out


def _wind_table(wind, rng, s_max, ds, airspeed, t_scale, turb_sigma, turb_length):
    """Wind (3, m) on the grid s = k ds (m of air flown), see the module notes."""
    m = int(math.ceil(s_max / ds)) + 2
    s = np.arange(m) * ds
    if wind is None:
        turb = vonkarman_1d(rng, m, ds, turb_sigma, turb_length)
        return np.asarray(DEFAULT_MEAN_WIND, float)[:, None] + turb
    if hasattr(wind, "along_path"):
        t = s / airspeed * t_scale
        # along_path measures the air distance from the GROUND velocity minus the mean wind:
        # a straight path due North at the nominal airspeed through the mean wind
        mean = np.asarray(getattr(wind, "mean", np.zeros(3)), float)
        vel = np.array([airspeed, 0.0, 0.0])[:, None] + mean[:, None] + np.zeros((3, m))
        pos = vel * (s / airspeed)[None, :]
        w = np.asarray(wind.along_path(t, pos, vel), float)
        if w.shape != (3, m):
            raise ValueError(f"wind.along_path returned shape {w.shape}, expected (3, {m})")
        return w
    w = np.asarray(wind, float)
    if w.shape != (3,):
        raise ValueError("wind must be None, a 3-vector (m/s NED) or have along_path()")
    return np.repeat(w[:, None], m, axis=1)


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def simulate(
    seed: int = 0,
    duration: float = 120.0,
    wind: Any = None,
    airspeed: float = 20.0,
    imu_hz: float = 100.0,
    origin: tuple[float, float, float] = (37.2296, -80.4139, 600.0),
    utc_start: float | _dt.datetime | None = None,
    *,
    start_height: float = 250.0,
    t_level: float = 20.0,
    t_transition: float = 5.0,
    bank_deg: float = 25.0,
    descent_rate: float = 1.5,
    gps_hz: float = 5.0,
    attitude_hz: float = 50.0,
    probe_hz: float = 50.0,
    turbulence_sigma: float = PAPER_TURBULENCE_SIGMA,
    turbulence_length: float = PAPER_TURBULENCE_LENGTH,
    aero: dict | None = None,
    body: dict | None = None,
    noise: bool = True,
) -> SimResult:
    """Simulate the MTD2 flying level, then a descending helix, paper 002 Section 5.

    Parameters
    ----------
    seed : int
        Seed of the numpy Generator behind every random number (turbulence, noise, biases).
    duration : float
        s.
    wind : None, 3-vector or object with ``along_path(t, pos_ned, vel_ned) -> (3, n)``
        None: 3 m/s mean (from 240 deg) plus a local von Karman stand-in (eq. 13) with
        ``turbulence_sigma`` and ``turbulence_length``. A 3-vector: constant wind, m/s NED
        blowing-to. An object: sampled once along a synthetic path due North (module notes).
    airspeed : float
        Commanded airspeed, m/s (the paper: 20).
    imu_hz : float
        Integration and IMU rate, Hz.
    origin : (lat deg, lon deg, alt m)
        The NED origin (the home point on the ground; the default is Blacksburg, VA).
    utc_start : float (Unix s), datetime or None
        UTC of t = 0 (default 2024-06-15 16:00 UTC).
    start_height : float
        Height above the origin at t = 0, m.
    t_level, t_transition : float
        Level flight until ``t_level``, then the bank and descent are blended in over
        ``t_transition`` (s, a smoothstep, so the commands have continuous derivatives).
    bank_deg, descent_rate : float
        Bank angle of the helix (deg, positive right: a clockwise helix seen from above) and its
        descent rate (m/s).
    gps_hz, attitude_hz, probe_hz : float
        Rates of the gps, attitude and 5-hole-probe (airspeed, air_angles) streams.
    turbulence_sigma, turbulence_length : float
        The default stand-in turbulence: intensity (m/s) and length scale (m); the paper's
        10 ft/s and 20 ft by default.
    aero, body : dict, optional
        Overrides of :data:`MTD2_AERO` / :data:`MTD2_BODY`.
    noise : bool
        False: the sensor streams carry the truth (no noise, no biases).

    Returns
    -------
    SimResult
        Streams ``imu``, ``gps``, ``attitude``, ``airspeed``, ``air_angles`` and ``aero``
        (f_a_x/y/z in m/s^2 = N/kg, m_a_x/y/z in rad/s^2 = I^-1 M_A, eqs. 1c-1d), truth at the
        IMU rate, meta (with ``trim`` and ``stream_units``).
    """
    opts = dict(
        duration=duration,
        airspeed=airspeed,
        imu_hz=imu_hz,
        origin=tuple(origin),
        utc_start=utc_start,
        start_height=start_height,
        t_level=t_level,
        t_transition=t_transition,
        bank_deg=bank_deg,
        descent_rate=descent_rate,
        gps_hz=gps_hz,
        attitude_hz=attitude_hz,
        probe_hz=probe_hz,
        turbulence_sigma=turbulence_sigma,
        turbulence_length=turbulence_length,
        noise=noise,
    )
    return _simulate_batch([seed], False, [wind], aero, body, opts)[0]


def simulate_many(
    seeds, wind: Any = None, aero=None, body=None, *, winds=None, **options
) -> list[SimResult]:
    """Several seeded flights at once, vectorised over the flights (for Monte-Carlo campaigns).

    The time loop runs once, on numpy arrays of one element per flight, so the cost per flight
    falls with the batch size (see the tests for measured figures). ``simulate_many([s])[0]``
    equals ``simulate(s)`` to rounding. Options are those of :func:`simulate`.

    Parameters
    ----------
    seeds : sequence of int
        One flight per seed.
    wind : optional
        One wind (None, a 3-vector or an object, as in :func:`simulate`) shared by all flights.
    winds : sequence, optional
        One wind per seed instead (exclusive with ``wind``): flight ``j`` is then
        ``simulate(seeds[j], wind=winds[j])``, as a campaign with per-seed fields needs.
    """
    import inspect

    defaults = {
        k: v.default
        for k, v in inspect.signature(simulate).parameters.items()
        if k not in ("seed", "wind", "aero", "body")
    }
    unknown = set(options) - set(defaults)
    if unknown:
        raise TypeError(f"unknown options {sorted(unknown)}")
    opts = {**defaults, **options}
    opts["origin"] = tuple(opts["origin"])
    seeds = list(seeds)
    if winds is not None and wind is not None:
        raise TypeError("give either wind (shared) or winds (one per seed), not both")
    winds = [wind] * len(seeds) if winds is None else list(winds)
    if len(winds) != len(seeds):
        raise ValueError(f"{len(winds)} winds for {len(seeds)} seeds")
    if not seeds:
        return []
    return _simulate_batch(seeds, True, winds, aero, body, opts)


def _simulate_batch(seeds, vector, winds, aero, body, opts) -> list[SimResult]:
    """The integration loop shared by :func:`simulate` (floats) and :func:`simulate_many`.

    ``winds`` holds one wind per seed (the same object repeated when it is shared).
    """
    nf = len(seeds)
    rngs = [np.random.default_rng(s) for s in seeds]
    P = _params(aero, body)
    airspeed, duration = opts["airspeed"], opts["duration"]
    h = 1.0 / opts["imu_hz"]
    n_steps = int(round(duration * opts["imu_hz"]))
    start_height = opts["start_height"]
    rho = isa_density(opts["origin"][2] + start_height)
    tr = trim(airspeed, 0.0, rho, aero, body)
    m = P["mass"]
    ixx, iyy, izz, ixz = P["Ixx"], P["Iyy"], P["Izz"], P["Ixz"]
    det = ixx * izz - ixz * ixz
    j11, j13, j33, j22 = izz / det, ixz / det, ixx / det, 1.0 / iyy  # I^-1 entries

    # wind tables over the air distance; the aircraft can fly up to ~2x the nominal airspeed
    ds = min(0.1, airspeed * h / 2.0)
    s_max = 2.0 * airspeed * duration + 100.0
    Ws = [
        _wind_table(
            wind, rng, s_max, ds, airspeed, 1.0, opts["turbulence_sigma"], opts["turbulence_length"]
        )
        for wind, rng in zip(winds, rngs, strict=True)
    ]
    mw = Ws[0].shape[1]
    inv_ds = 1.0 / ds
    s_last = (mw - 2) * ds
    if vector:
        sqrt, atan2, asin, sin, cos = np.sqrt, np.arctan2, np.arcsin, np.sin, np.cos
        minimum, maximum = np.minimum, np.maximum
        Wc = np.stack(Ws)  # (nf, 3, mw)
        wfl = [np.ascontiguousarray(Wc[:, i, :]).ravel() for i in range(3)]
        dfl = [
            np.ascontiguousarray(np.diff(Wc[:, i, :], axis=1, append=0.0)).ravel() for i in range(3)
        ]
        base = np.arange(nf) * mw

        def wind_at(s):
            x = np.minimum(np.maximum(s, 0.0), s_last) * inv_ds
            i0 = x.astype(np.intp)
            f = x - i0
            i = i0 + base
            out = []
            for c in range(3):
                a = wfl[c][i]
                out.append(a + f * (wfl[c][i + 1] - a))
            return out[0], out[1], out[2], dfl[0][i], dfl[1][i], dfl[2][i]
    else:
        sqrt, atan2, asin, sin, cos = math.sqrt, math.atan2, math.asin, math.sin, math.cos
        minimum, maximum = min, max
        wl = [Ws[0][i].tolist() for i in range(3)]
        dwl = [np.diff(Ws[0][i], append=0.0).tolist() for i in range(3)]
        w0, w1, w2 = wl
        d0, d1, d2 = dwl

        def wind_at(s):
            x = (0.0 if s < 0.0 else (s_last if s > s_last else s)) * inv_ds
            i = int(x)
            f = x - i
            a0, a1, a2 = w0[i], w1[i], w2[i]
            return (
                a0 + f * (w0[i + 1] - a0),
                a1 + f * (w1[i + 1] - a1),
                a2 + f * (w2[i + 1] - a2),
                d0[i],
                d1[i],
                d2[i],
            )

    Sref, bspan, cbar, Dp = P["S"], P["b"], P["c"], P["D"]
    kT = rho * P["eta_e"] * P["eta_n"] * Dp * Dp
    CJ0, CJ1, CJ2 = P["CJ0"] * Dp * Dp, P["CJ1"] * Dp, P["CJ2"]
    (CX0, CXde, CXa, CXa2, CYp, CYr, CYda, CYdr, CYb, CZ0, CZq, CZa) = (
        P[k]
        for k in "CX0 CXde CXa CXa2 CYp CYr CYda CYdr CYb CZ0 CZq CZa".split()  # noqa: SIM905
    )
    (Cm0, Cmq, Cmde, Cma, Cmad, Clp, Clda, Clb, Cnr, Cnda, Cndr, Cnb) = (
        P[k]
        for k in "Cm0 Cmq Cmde Cma Cmad Clp Clda Clb Cnr Cnda Cndr Cnb".split()  # noqa: SIM905
    )
    half_rho_s = 0.5 * rho * Sref

    def air(y):
        """Airspeed (m/s) and sideslip (rad) of a state (the autopilot's noise-free probe)."""
        qw, qx, qy, qz = y[6], y[7], y[8], y[9]
        wn, we, wd, _, _, _ = wind_at(y[13])
        an, ae, ad = y[3] - wn, y[4] - we, y[5] - wd
        v = (
            2.0 * (qx * qy - qw * qz) * an
            + (1.0 - 2.0 * (qx * qx + qz * qz)) * ae
            + 2.0 * (qy * qz + qw * qx) * ad
        )
        V = sqrt(an * an + ae * ae + ad * ad)
        return V, asin(v / V)

    def rhs(y, da, de, dr, npr):
        """State derivative: eqs. (1a)-(1d) in inertial velocity form, plus s_dot = |v_r|."""
        _, _, _, vn, ve, vd, qw, qx, qy, qz, p, q, r, s = y
        # rotation body -> NED of a not-quite-unit quaternion (RK4 stages): scale 2/|q|^2
        k2 = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
        r00 = 1.0 - k2 * (qy * qy + qz * qz)
        r01 = k2 * (qx * qy - qw * qz)
        r02 = k2 * (qx * qz + qw * qy)
        r10 = k2 * (qx * qy + qw * qz)
        r11 = 1.0 - k2 * (qx * qx + qz * qz)
        r12 = k2 * (qy * qz - qw * qx)
        r20 = k2 * (qx * qz - qw * qy)
        r21 = k2 * (qy * qz + qw * qx)
        r22 = 1.0 - k2 * (qx * qx + qy * qy)
        # wind at the air distance s (linear interpolation of the table) and its slope d(w)/ds
        wn, we, wd, gn, ge, gd = wind_at(s)
        an, ae, ad = vn - wn, ve - we, vd - wd
        u = r00 * an + r10 * ae + r20 * ad  # v_r = R^T (v - w)
        v = r01 * an + r11 * ae + r21 * ad
        w = r02 * an + r12 * ae + r22 * ad
        V = sqrt(u * u + v * v + w * w)
        al = atan2(w, u)
        be = asin(v / V)
        qs = half_rho_s * V * V
        b2v, c2v = bspan / (2.0 * V), cbar / (2.0 * V)
        ph, qh, rh = p * b2v, q * c2v, r * b2v
        thrust = kT * (CJ0 * npr * npr + CJ1 * V * npr + CJ2 * V * V)  # eqs. (14), (16a)
        fx = (qs * (CX0 + CXde * de + CXa * al + CXa2 * al * al) + thrust) / m
        fy = qs * (CYp * ph + CYr * rh + CYda * da + CYdr * dr + CYb * be) / m
        fz = qs * (CZ0 + CZq * qh + CZa * al) / m
        # inertial acceleration (NED) = R f_A + g
        acn = r00 * fx + r01 * fy + r02 * fz
        ace = r10 * fx + r11 * fy + r12 * fz
        acd = r20 * fx + r21 * fy + r22 * fz + G
        # alpha_dot from v_r_dot = -omega x v_r + f_A + R^T g - R^T w_dot, w_dot = dw/ds V
        gv = V * inv_ds
        gn, ge, gd = gn * gv, ge * gv, gd * gv
        du = r * v - q * w + fx + r20 * G - (r00 * gn + r10 * ge + r20 * gd)
        dw = q * u - p * v + fz + r22 * G - (r02 * gn + r12 * ge + r22 * gd)
        ald = (u * dw - w * du) / (u * u + w * w)
        ml = qs * bspan * (Clp * ph + Clda * da + Clb * be)  # eq. (15), (16e-g)
        mm = qs * cbar * (Cm0 + Cmq * qh + Cmde * de + Cma * al + Cmad * ald * c2v)
        mn = qs * bspan * (Cnr * rh + Cnda * da + Cndr * dr + Cnb * be)
        # eq. (1d): omega_dot = I^-1 (M - omega x I omega)
        hx, hy, hz = ixx * p - ixz * r, iyy * q, izz * r - ixz * p
        tx = ml - (q * hz - r * hy)
        ty = mm - (r * hx - p * hz)
        tz = mn - (p * hy - q * hx)
        return (
            vn,
            ve,
            vd,
            acn,
            ace,
            acd,
            0.5 * (-qx * p - qy * q - qz * r),
            0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p),
            0.5 * (qw * r + qx * q - qy * p),
            j11 * tx + j13 * tz,
            j22 * ty,
            j13 * tx + j33 * tz,
            V,
        )

    # ---- initial state: the level trim heading North, at rest relative to the local air
    q0 = euler_to_quat(0.0, tr.theta, 0.0)
    ct, st = math.cos(tr.theta), math.sin(tr.theta)
    ur, wr = airspeed * math.cos(tr.alpha), airspeed * math.sin(tr.alpha)
    Y0 = np.zeros((14, nf))
    Y0[2] = -start_height
    Y0[3:6] = np.array([ct * ur + st * wr, 0.0, -st * ur + ct * wr])[:, None]
    Y0[3:6] += np.stack([W[:, 0] for W in Ws], -1)
    Y0[6:10] = q0[:, None]
    y = list(Y0) if vector else Y0[:, 0].tolist()

    # ---- autopilot gains (from the model's dimensional derivatives at trim)
    qs0 = 0.5 * rho * airspeed**2 * Sref
    l_da = abs(qs0 * bspan * Clda / ixx)  # roll acceleration per rad of aileron
    m_de = abs(qs0 * cbar * Cmde / iyy)
    k_phi, k_p = 16.0 / l_da, 2.0 / l_da  # roll: omega_n = 4 rad/s (roll damping is strong)
    k_th, k_q = 25.0 / m_de, 3.0 / m_de  # pitch attitude: omega_n = 5 rad/s
    k_r, k_beta = 0.15, 0.3  # yaw damper, sideslip (rad of rudder per rad/s, per rad)
    k_h, k_hd, k_hi = 0.3, 0.02, 0.01  # climb-rate loop: 1/s, rad per m/s, rad per m
    k_v, k_vi, tau_v = 8.0, 2.0, 0.5  # airspeed loop: rev/s per m/s, per m; filter s
    dal_dn = m * G / (qs0 * -CZa)  # extra alpha per unit of extra load factor
    sgn_a = 1.0 if Clda < 0 else -1.0
    sgn_e = 1.0 if Cmde < 0 else -1.0
    sgn_r = 1.0 if Cndr < 0 else -1.0
    bank = math.radians(opts["bank_deg"])
    t_level, t_transition, descent_rate = (
        opts["t_level"],
        opts["t_transition"],
        opts["descent_rate"],
    )

    Y = np.empty((n_steps, 14, nf) if vector else (n_steps, 14))
    # of the first RK4 stage keep the inertial acceleration and omega_dot (the IMU and aero)
    K1 = np.empty((n_steps, 6, nf) if vector else (n_steps, 6))
    U = np.empty((n_steps, 4, nf) if vector else (n_steps, 4))
    h_ref, i_h, i_v, v_f = start_height, 0.0, 0.0, airspeed
    half, h6 = 0.5 * h, h / 6.0
    clip = _SURFACE_LIMIT
    for k in range(n_steps):
        t = k * h
        qw, qx, qy, qz = y[6], y[7], y[8], y[9]
        p, q, r = y[10], y[11], y[12]
        phi = atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        th = asin(maximum(-1.0, minimum(1.0, 2.0 * (qw * qy - qz * qx))))
        ramp = _smoothstep((t - t_level) / t_transition)
        phi_c = ramp * bank
        hdot_ref = -ramp * descent_rate
        # climb-rate loop with integral action -> pitch command
        hdot_c = maximum(-4.0, minimum(4.0, hdot_ref + k_h * (h_ref + y[2])))
        e_h = hdot_c + y[5]
        i_h = maximum(-50.0, minimum(50.0, i_h + e_h * h))
        om_turn = G * math.tan(phi_c) / airspeed
        sth, cth = sin(th), cos(th)
        p_ref = -om_turn * sth
        q_ref = om_turn * sin(phi) * cth
        r_ref = om_turn * cos(phi) * cth
        th_c = (
            tr.theta
            + hdot_c / airspeed
            + k_hd * e_h
            + k_hi * i_h
            + dal_dn * (1.0 / math.cos(phi_c) - 1.0)
        )
        de = tr.elevator + sgn_e * (k_th * (th - th_c) + k_q * (q - q_ref))
        da = sgn_a * (k_phi * (phi - phi_c) + k_p * (p - p_ref))
        vel_air, beta = air(y)
        v_f = v_f + (vel_air - v_f) * (h / tau_v)
        e_v = airspeed - v_f
        i_v = maximum(-100.0, minimum(100.0, i_v + e_v * h))
        npr = maximum(0.0, minimum(_PROP_MAX, tr.prop_speed + k_v * e_v + k_vi * i_v))
        dr = sgn_r * (k_r * (r - r_ref) - k_beta * beta)
        da = maximum(-clip, minimum(clip, da))
        de = maximum(-clip, minimum(clip, de))
        dr = maximum(-clip, minimum(clip, dr))
        # RK4, controls held over the step
        k1 = rhs(y, da, de, dr, npr)
        k2 = rhs([a + half * b for a, b in zip(y, k1)], da, de, dr, npr)  # noqa: B905
        k3 = rhs([a + half * b for a, b in zip(y, k2)], da, de, dr, npr)  # noqa: B905
        k4 = rhs([a + h * b for a, b in zip(y, k3)], da, de, dr, npr)  # noqa: B905
        Y[k] = y
        K1[k] = (k1[3], k1[4], k1[5], k1[10], k1[11], k1[12])
        U[k] = (da, de, dr, npr)
        y = [
            a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
            for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)  # noqa: B905
        ]
        nq = 1.0 / sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
        y[6], y[7], y[8], y[9] = y[6] * nq, y[7] * nq, y[8] * nq, y[9] * nq
        h_ref += hdot_ref * h
    if not vector:
        Y, K1, U = Y[..., None], K1[..., None], U[..., None]
    out = []
    for j, (seed, rng, W, wind) in enumerate(zip(seeds, rngs, Ws, winds, strict=True)):
        # a stable description (a repr would carry the object's address)
        if wind is None or not hasattr(wind, "describe"):
            wdesc = None if wind is None else type(wind).__name__
        else:
            wdesc = wind.describe()
        o = {"seed": seed, **opts, "wind": wdesc}
        out.append(_assemble(Y[..., j], K1[..., j], U[..., j], W, ds, h, rng, P, tr, rho, o))
    return out


def _gauss_markov(rng, n, h, tau, sigma, sigma0):
    """First-order Gauss-Markov bias (stationary std ``sigma``), starting N(0, sigma0)."""
    from scipy.signal import lfilter

    a = math.exp(-h / tau)
    x0 = rng.normal(0.0, sigma0)
    e = rng.normal(0.0, sigma * math.sqrt(1.0 - a * a), n)
    e[0] += a * x0
    return lfilter([1.0], [1.0, -a], e)


def _assemble(Y, K1, U, W, ds, h, rng, P, tr, rho, opts) -> SimResult:
    """Truth and sensor streams from the integrated states (all vectorised over time)."""
    n = len(Y)
    t = np.arange(n) * h
    pos, vel, quat, omega, s = Y[:, 0:3], Y[:, 3:6], Y[:, 6:10], Y[:, 10:13], Y[:, 13]
    R = _rotmats(quat)
    grid = np.arange(W.shape[1]) * ds
    wind = np.stack([np.interp(s, grid, W[i]) for i in range(3)], -1)
    v_r = np.einsum("nji,nj->ni", R, vel - wind)
    V = np.linalg.norm(v_r, axis=1)
    alpha = np.arctan2(v_r[:, 2], v_r[:, 0])
    beta = np.arcsin(v_r[:, 1] / V)
    roll, pitch, yaw = quat_to_euler(quat)
    acc = K1[:, 0:3]
    f_a = np.einsum("nji,nj->ni", R, acc - np.array([0.0, 0.0, G]))  # specific force, body
    ixx, iyy, izz, ixz = P["Ixx"], P["Iyy"], P["Izz"], P["Ixz"]
    inertia = np.array([[ixx, 0.0, -ixz], [0.0, iyy, 0.0], [-ixz, 0.0, izz]])
    # m_A = omega_dot - I^-1 (I omega x omega), eq. (1d)
    m_a = K1[:, 3:6] - np.linalg.solve(inertia, np.cross(omega @ inertia, omega).T).T

    noisy = opts["noise"]
    sc = 1.0 if noisy else 0.0
    # IMU biases: a constant turn-on part plus a slow Gauss-Markov drift (tau 300 s)
    gb = np.stack([_gauss_markov(rng, n, h, 300.0, 2e-4, 2e-3) for _ in range(3)], -1) * sc
    ab = np.stack([_gauss_markov(rng, n, h, 300.0, 5e-3, 5e-2) for _ in range(3)], -1) * sc
    gyro = omega + gb + sc * rng.normal(0.0, 3e-3, (n, 3))
    accel = f_a + ab + sc * rng.normal(0.0, 5e-2, (n, 3))

    def every(hz):
        step = max(1, int(round(1.0 / (hz * h))))
        return np.arange(0, n, step)

    origin = opts["origin"]
    gi = every(opts["gps_hz"])
    pn = pos[gi] + sc * rng.normal(0.0, [0.5, 0.5, 1.0], (len(gi), 3))
    lat, lon, alt = ned_to_geodetic(pn[:, 0], pn[:, 1], pn[:, 2], *origin)
    gv = vel[gi] + sc * rng.normal(0.0, 0.1, (len(gi), 3))
    ai = every(opts["attitude_hz"])
    eul = np.stack([roll[ai], pitch[ai], yaw[ai]], -1)
    eul = eul + sc * rng.normal(0.0, np.radians([0.2, 0.2, 0.5]), (len(ai), 3))
    eul[:, 2] = np.angle(np.exp(1j * eul[:, 2]))  # wrap the noisy yaw into (-pi, pi]
    qa = euler_to_quat(eul[:, 0], eul[:, 1], eul[:, 2])
    pi = every(opts["probe_hz"])
    probe_v = V[pi] + sc * rng.normal(0.0, 0.1, len(pi))
    probe_ab = np.stack([alpha[pi], beta[pi]], -1)
    probe_ab = probe_ab + sc * rng.normal(0.0, np.radians(0.2), (len(pi), 2))
    f_a_m = f_a + sc * rng.normal(0.0, 5e-2, (n, 3))
    m_a_m = m_a + sc * rng.normal(0.0, 5e-2, (n, 3))

    streams = {
        "imu": {"t": t, **{f"gyro_{a}": gyro[:, i] for i, a in enumerate("xyz")}}
        | {f"accel_{a}": accel[:, i] for i, a in enumerate("xyz")},
        "gps": {
            "t": t[gi],
            "lat": lat,
            "lon": lon,
            "alt": alt,
            **{f"vel_{a}": gv[:, i] for i, a in enumerate("ned")},
            "fix": np.full(len(gi), 3, np.int64),
            "num_sats": np.full(len(gi), 14, np.int64),
        },
        "attitude": {
            "t": t[ai],
            "roll": eul[:, 0],
            "pitch": eul[:, 1],
            "yaw": eul[:, 2],
            **{f"q{a}": qa[:, i] for i, a in enumerate("wxyz")},
        },
        "airspeed": {"t": t[pi], "airspeed": probe_v},
        "air_angles": {"t": t[pi], "alpha": probe_ab[:, 0], "beta": probe_ab[:, 1]},
        "aero": {"t": t}
        | {f"f_a_{a}": f_a_m[:, i] for i, a in enumerate("xyz")}
        | {f"m_a_{a}": m_a_m[:, i] for i, a in enumerate("xyz")},
    }
    truth = {
        "t": t,
        **{f"pos_{a}": pos[:, i] for i, a in enumerate("ned")},
        **{f"vel_{a}": vel[:, i] for i, a in enumerate("ned")},
        **{f"q{a}": quat[:, i] for i, a in enumerate("wxyz")},
        "roll": roll,
        "pitch": pitch,
        "yaw": yaw,
        **{f"omega_{a}": omega[:, i] for i, a in enumerate("xyz")},
        **{f"gyro_bias_{a}": gb[:, i] for i, a in enumerate("xyz")},
        **{f"accel_bias_{a}": ab[:, i] for i, a in enumerate("xyz")},
        **{f"wind_{a}": wind[:, i] for i, a in enumerate("ned")},
        **{f"v_r_{a}": v_r[:, i] for i, a in enumerate("xyz")},
        "airspeed": V,
        "alpha": alpha,
        "beta": beta,
        "aileron": U[:, 0],
        "elevator": U[:, 1],
        "rudder": U[:, 2],
        "prop_speed": U[:, 3],
        "air_distance": s,
    }
    utc = opts["utc_start"]
    if utc is None:
        utc = DEFAULT_UTC_START
    if isinstance(utc, _dt.datetime):
        utc = utc.timestamp()
    meta = {
        "vehicle_type": "fixedwing",
        "aircraft": "MTD2 (paper 002, Appendix A)",
        "origin": {"lat": origin[0], "lon": origin[1], "alt": origin[2]},
        "utc_epoch": float(utc),
        "seed": opts["seed"],
        "description": (
            f"MTD2 fixed-wing, {opts['duration']:.0f} s: level flight at "
            f"{opts['airspeed']:.0f} m/s until {opts['t_level']:.0f} s, then a descending "
            f"helix (bank {opts['bank_deg']:.0f} deg, {opts['descent_rate']:.1f} m/s down) "
            "in 1-D von Karman turbulence (paper 002, Section 5)"
        ),
        "rho": rho,
        "trim": {
            "alpha": tr.alpha,
            "theta": tr.theta,
            "elevator": tr.elevator,
            "prop_speed": tr.prop_speed,
            "thrust": tr.thrust,
        },
        "options": opts,
        "stream_units": {
            "aero": {
                **{f"f_a_{a}": "m/s^2" for a in "xyz"},
                **{f"m_a_{a}": "rad/s^2" for a in "xyz"},
            }
        },
        "truth_units": {
            "aileron": "rad",
            "elevator": "rad",
            "rudder": "rad",
            "prop_speed": "rev/s",
            "air_distance": "m",
        },
    }
    params = {"AIRSPEED_CRUISE": opts["airspeed"], "VEHICLE_MASS_KG": P["mass"]}
    return SimResult("fixedwing-helix", streams, truth, params=params, meta=meta)
