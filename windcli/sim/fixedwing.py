"""The ``fixedwing-survey`` scenario: the box survey of paper 000 (Brossard et al. 2018), Sec. V.

A small fixed-wing UAV, already in flight, flies a 300 m x 200 m lawn-mower ("box") survey for
about 150 s at 15 m/s airspeed through the paper's constant wind (4 cos 30deg, 4 sin 30deg,
0.5) m/s (NED, blowing TO), with climbs and descents. It carries the sensor suite of paper 000
Sec. II.B: IMU with first-order Gauss-Markov biases (eqs. 1-5), GPS velocity and position
(eqs. 11-12), magnetometer (eq. 13), barometer (eq. 14), a 1-D pitot along body x (eqs. 15,
22) and angle-of-attack / sideslip vanes (eqs. 9-10, 16-17), with the noise of Table 2.

Model (kinematic, point mass + coordinated turn)
------------------------------------------------
* The ground track is planned as closed forms of time: the course ``psi(t)`` is a sum of
  C2 smoothstep ramps of the turn rate (straight legs, constant-rate turns with smooth
  entry and exit), the height a sum of C2 smoothstep climbs. The ground speed along the
  course is the one that gives the commanded airspeed in the planning wind ``w_p(t)`` (the
  wind object's slowly varying ``mean_wind`` when it has one, else its mean):
  ``|g tau(psi) + v_d e_d - w_p| = V``. Each U-turn's rate is solved so that the legs land on
  the survey lines whatever the wind; each leg is cut so that the next turn stays in the box.
* Inertial velocity ``v(t)`` is that closed form (C2), the position its integral on the IMU
  grid (trapezoid with the Euler-Maclaurin end correction, O(dt^4)), the acceleration its
  derivative (central difference with a 1e-4 s step on the closed form: exact to ~1e-8).
* Attitude: coordinated turn. The specific force ``f = a - g`` (eq. 2) minus its component
  along the planned air velocity ``v - w_p`` is the lift; body -z lies along it, rotated by
  the angle of attack from a linear lift curve (``alpha = alpha_0L + n_z (V_ref/V)^2
  (alpha_trim - alpha_0L)``, 4 deg in level flight at 15 m/s) and by a small adverse-yaw
  sideslip proportional to the turn rate. The body rates are ``omega = vee(R^T dR/dt)`` of
  that attitude (central difference, 1e-4 s step).
* The true wind ``w`` is sampled along the final path; the air-relative velocity is then
  ``v_a = R^T (v - w)`` exactly (wind triangle, eq. 19), and ``airspeed``, ``alpha =
  atan2(w_a, u_a)``, ``beta = asin(v_a / |v_a|)`` (eqs. 9-10) follow from it. Turbulence and
  gusts therefore show in airspeed, alpha and beta, not in the (smooth) inertial motion, as
  for a real aircraft whose inertia filters the gusts.

Noise (Table 2; read as continuous-time densities where the units say so)
-------------------------------------------------------------------------
The IMU white noises sigma_omega, sigma_a are densities (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)): the
per-sample standard deviation is ``sigma / sqrt(dt)``. The bias driving noises sigma_omega_b,
sigma_a_b are densities of eqs. 4-5 with time constants tau_omega = 800 s and tau_a = 1000 s
(Table 2 prints them with rate units: a slip; they are seconds). The biases are simulated
exactly in discrete time (``b_k+1 = phi b_k + sqrt(sigma^2 tau / 2 (1 - phi^2)) xi``,
``phi = exp(-dt / tau)``) from their stationary law (std ``sigma sqrt(tau / 2)``). The others
(GPS, magnetometer, baro, pitot, vanes) are per-sample standard deviations. Pass ``noise=``
to change any of them (see :data:`TABLE2`); the values used are in ``meta["noise"]``.
"""

from __future__ import annotations

import datetime as _dt
from typing import Any

import numpy as np

from windcli.geometry import euler_to_quat, ned_to_geodetic, quat_to_euler
from windcli.sim.base import SimResult

SCENARIO = "fixedwing-survey"
G = 9.80665  # m/s^2
GAUSS_PER_TESLA = 1e4

#: Table 2 of paper 000 (SI). IMU noises and bias drives are densities; tau in seconds.
TABLE2: dict[str, float] = {
    "gyro": 3e-3,  # sigma_omega, rad/s/sqrt(Hz)
    "accel": 3e-2,  # sigma_a, m/s^2/sqrt(Hz)
    "gyro_bias": 3e-4,  # sigma_omega_b, rad/s/sqrt(s) (drive of eq. 4)
    "accel_bias": 1e-2,  # sigma_a_b, m/s^2/sqrt(s) (drive of eq. 5)
    "tau_gyro": 800.0,  # tau_omega, s
    "tau_accel": 1000.0,  # tau_a, s
    "gps_vel": 1e-1,  # sigma_v, m/s per axis
    "gps_pos": 1.0,  # sigma_x, m per axis
    "mag": 1e-5,  # sigma_m, T per axis (0.1 gauss)
    "baro": 1.0,  # sigma_b, m
    "pitot": 3e-1,  # sigma_p, m/s
    "alpha": 1e-1,  # sigma_alpha, rad
    "beta": 1e-1,  # sigma_beta, rad
    # not in Table 2: the autopilot's own attitude (AHRS output) and the tower sonics
    "attitude_rp": 0.01,  # rad, roll and pitch
    "attitude_yaw": 0.02,  # rad
    "tower": 0.02,  # m/s per component
}

#: the paper's constant wind, NED blowing-to (m/s): 4 m/s towards 30 deg, 0.5 m/s down
PAPER_WIND = (4.0 * np.cos(np.radians(30.0)), 4.0 * np.sin(np.radians(30.0)), 0.5)
#: Earth field near Toulouse / Campistrous (WMM, 2017): F 46.3 uT, incl. 58.9 deg, decl. 0.9 deg
MAG_FIELD_GAUSS = (0.2392, 0.0038, 0.3964)
#: default boot time: the paper's flight day, 6 June 2017, 11:36 local (09:36 UTC)
DEFAULT_UTC = _dt.datetime(2017, 6, 6, 9, 36, 0, tzinfo=_dt.UTC).timestamp()
#: height changes per 150 s block: (start s, duration s, change m); they sum to zero
CLIMBS = ((25.0, 16.0, 20.0), (70.0, 16.0, -25.0), (110.0, 12.0, 5.0))
_H = 1e-4  # s, step of the central differences on the closed forms


# ----------------------------------------------------------------------------- smooth steps
def _step(x):
    """Quintic smoothstep S(x) (0 -> 1 on [0, 1]); S' and S'' vanish at both ends (C2)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _dstep(x):
    """dS/dx = 30 x^2 (1 - x)^2 on [0, 1], 0 outside."""
    x = np.clip(x, 0.0, 1.0)
    return 30.0 * x * x * (1.0 - x) ** 2


def _istep(x):
    """Integral of S from 0 to x: 0 before, x^6 - 3 x^5 + 5/2 x^4 inside, x - 1/2 after."""
    xc = np.clip(x, 0.0, 1.0)
    inside = xc**4 * (xc * (xc - 3.0) + 2.5)
    return np.where(x > 1.0, x - 0.5, inside)


# ----------------------------------------------------------------------------- the plan
class _Plan:
    """Closed-form course psi(t), height h(t) and planning wind w_p(t); v(t) from them."""

    def __init__(self, airspeed: float, h0: float, wind_plan, duration: float):
        self.V = float(airspeed)
        self.h0 = float(h0)
        self.wind_plan = wind_plan  # callable t -> (3, n)
        self.psi0 = 0.0
        self.ramp_t = np.zeros(0)  # start times of the turn-rate ramps, s
        self.ramp_c = np.zeros(0)  # their rate change, rad/s
        self.t_e = 2.5  # s, length of a ramp (turn entry / exit)
        blocks = int(np.ceil(duration / 150.0)) + 1
        cl = [(b * 150.0 + t0, d, dh) for b in range(blocks) for t0, d, dh in CLIMBS]
        self.climb = np.array(cl, dtype=np.float64).reshape(-1, 3)

    # course and height ------------------------------------------------------------
    def psi(self, t):
        """Course over ground (rad): psi0 + sum_k c_k T_e I((t - t_k) / T_e).

        Ramps never overlap (a turn's exit ends where the next leg or turn begins), so the
        ramps finished by t add ``c_k (t - t_k - T_e / 2)`` (cumulative sums) and at most
        one is under way: O(n log K) rather than O(n K).
        """
        t = np.asarray(t, dtype=np.float64)
        if self.ramp_t.size == 0:
            return np.full(t.shape, self.psi0)
        k = np.searchsorted(self.ramp_t, t, side="right") - 1  # last ramp started
        c_cum = np.concatenate([[0.0], np.cumsum(self.ramp_c)])
        d_cum = np.concatenate([[0.0], np.cumsum(self.ramp_c * (self.ramp_t + 0.5 * self.t_e))])
        kk = np.maximum(k, 0)
        x = (t - self.ramp_t[kk]) / self.t_e
        cur = np.where(k >= 0, self.ramp_c[kk] * self.t_e * _istep(x), 0.0)
        return self.psi0 + t * c_cum[kk] - d_cum[kk] + cur

    def height(self, t):
        """Height above the origin (m)."""
        t0, d, dh = self.climb[:, 0:1], self.climb[:, 1:2], self.climb[:, 2:3]
        return self.h0 + (dh * _step((np.asarray(t)[None, :] - t0) / d)).sum(axis=0)

    def climb_rate(self, t):
        """dh/dt (m/s)."""
        t0, d, dh = self.climb[:, 0:1], self.climb[:, 1:2], self.climb[:, 2:3]
        return (dh / d * _dstep((np.asarray(t)[None, :] - t0) / d)).sum(axis=0)

    def ground_speed(self, t, psi):
        """Speed along the course giving airspeed V in the planning wind (wind triangle)."""
        w = self.wind_plan(t)
        vd = -self.climb_rate(t)
        c = np.cos(psi) * w[0] + np.sin(psi) * w[1]
        disc = self.V**2 - (vd - w[2]) ** 2 - w[0] ** 2 - w[1] ** 2 + c * c
        if np.any(disc <= 0):
            raise ValueError(f"wind too strong for airspeed {self.V} m/s: no ground speed")
        return c + np.sqrt(disc)

    def velocity(self, t):
        """Inertial velocity v(t), NED (3, n) m/s: the closed form of the plan."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        psi = self.psi(t)
        g = self.ground_speed(t, psi)
        return np.stack([g * np.cos(psi), g * np.sin(psi), -self.climb_rate(t)])

    def accel(self, t):
        """dv/dt (3, n) m/s^2, central difference of the closed form (error ~1e-8)."""
        return (self.velocity(t + _H) - self.velocity(t - _H)) / (2.0 * _H)

    # building the survey ----------------------------------------------------------
    def _track(self, t0, dur, psi_fn, n=600):
        """Horizontal displacement (2, n) from t0 along a course psi_fn(t) (trapezoid)."""
        tt = np.linspace(t0, t0 + dur, n)
        psi = psi_fn(tt)
        g = self.ground_speed(tt, psi)
        dt = tt[1] - tt[0]
        step = 0.5 * dt * (g[1:] + g[:-1])
        c, s = np.cos(psi), np.sin(psi)
        out = np.zeros((2, n))
        out[0, 1:] = np.cumsum(step * 0.5 * (c[1:] + c[:-1]))
        out[1, 1:] = np.cumsum(step * 0.5 * (s[1:] + s[:-1]))
        return out

    def _turn_course(self, t0, psi0, sign, r):
        """Course of a U-turn from t0: rate ramps up over T_e, holds r, ramps down."""

        def psi_fn(t):
            x = (t - t0) / self.t_e
            x2 = (t - t0 - np.pi / r) / self.t_e
            return psi0 + sign * r * self.t_e * (_istep(x) - _istep(x2))

        return psi_fn, np.pi / r + self.t_e

    def _solve_turn(self, t0, psi0, sign, target, r_max):
        """Rate r of a U-turn whose lateral displacement is ``target`` m (D ~ 1/r)."""
        r = self.V / max(target / 2.0, 1.0)
        for _ in range(6):
            r = min(r, r_max)
            psi_fn, dur = self._turn_course(t0, psi0, sign, r)
            tr = self._track(t0, dur, psi_fn)
            lateral = abs(tr[1, -1])
            r = r * lateral / target
        r = min(r, r_max)
        psi_fn, dur = self._turn_course(t0, psi0, sign, r)
        return r, psi_fn, dur, self._track(t0, dur, psi_fn)

    def build_survey(self, duration, north, east, radius, max_bank):
        """Legs along north at east = 0, 2R, 4R ... inside a north x east box, back and forth.

        Each U-turn's rate is solved (fixed point on D ~ 1/r) so that the turn ends on the
        next survey line; each leg is cut so that the turn after it (its downwind bulge
        included) stays inside the box.
        """
        n_lines = max(1, int(round(east / (2.0 * radius))))
        lines = np.arange(n_lines + 1) * east / n_lines
        r_max = G * np.tan(max_bank) / (self.V + 6.0)
        t_cur, pos, psi_c, j, step = 0.0, np.array([radius, 0.0]), 0.0, 0, 1
        ramp_t, ramp_c = [], []
        while t_cur < duration + 1.0:
            heading_north = np.cos(psi_c) > 0
            if not 0 <= j + step <= n_lines:
                step = -step
            j_next = j + step
            d_east = lines[j_next] - pos[1]
            sign = 1.0 if (heading_north == (d_east > 0)) else -1.0
            t_leg = 0.0
            for _ in range(2):  # the turn's bulge depends (weakly) on when it starts
                tr = self._solve_turn(t_cur + t_leg, psi_c, sign, abs(d_east), r_max)[3]
                if heading_north:
                    remaining = north - tr[0].max() - pos[0]
                else:
                    remaining = pos[0] + tr[0].min()
                if remaining <= 0:
                    t_leg = 0.0
                    break
                tt = t_cur + np.linspace(0.0, 4.0 * remaining / self.V + 1.0, 2000)
                gs = self.ground_speed(tt, np.full_like(tt, psi_c))
                dist = np.concatenate([[0.0], np.cumsum(np.diff(tt) * 0.5 * (gs[1:] + gs[:-1]))])
                t_leg = float(np.interp(remaining, dist, tt)) - t_cur
            if t_leg > 0:
                pos = pos + self._track(t_cur, t_leg, lambda t, p=psi_c: np.full_like(t, p))[:, -1]
                t_cur += t_leg
            r, _, dur, tr = self._solve_turn(t_cur, psi_c, sign, abs(d_east), r_max)
            pos = pos + tr[:, -1]
            ramp_t += [t_cur, t_cur + np.pi / r]
            ramp_c += [sign * r, -sign * r]
            psi_c += sign * np.pi
            t_cur += dur
            j = j_next
        self.ramp_t, self.ramp_c = np.array(ramp_t), np.array(ramp_c)
        self.start_ne = np.array([radius, 0.0])
        self.lines = lines


# ----------------------------------------------------------------------------- attitude
def _attitude(plan: _Plan, t, alpha_trim, alpha_0l, v_ref, beta_gain):
    """Coordinated-turn attitude R (n, 3, 3) body FRD -> NED, and nominal alpha, beta.

    Lift = the specific force f = a - g (eq. 2) less its part along the planned air
    velocity v - w_p; body -z along the lift, turned by alpha (lift curve) and beta.
    """
    v = plan.velocity(t)
    a = plan.accel(t)
    va = v - plan.wind_plan(t)
    speed = np.linalg.norm(va, axis=0)
    u = va / speed
    f = a - np.array([0.0, 0.0, G])[:, None]
    f_perp = f - (f * u).sum(axis=0) * u
    lift = np.linalg.norm(f_perp, axis=0)
    z_w = -f_perp / lift
    y_w = np.cross(z_w, u, axis=0)
    n_z = lift / G
    alpha = alpha_0l + n_z * (v_ref / speed) ** 2 * (alpha_trim - alpha_0l)
    # adverse yaw: the nose lags the turn, a small sideslip proportional to the course rate
    psi_dot = (v[0] * a[1] - v[1] * a[0]) / (v[0] ** 2 + v[1] ** 2)
    beta = beta_gain * psi_dot
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    # C_b<-w: columns are the wind axes in body axes (x_w^b = (ca cb, sb, sa cb))
    cbw = np.stack(
        [
            np.stack([ca * cb, -ca * sb, -sa], -1),
            np.stack([sb, cb, np.zeros_like(sb)], -1),
            np.stack([sa * cb, -sa * sb, ca], -1),
        ],
        -2,
    )
    w_axes = np.stack([u.T, y_w.T, z_w.T], -1)  # (n, 3, 3), columns x_w, y_w, z_w in NED
    return np.einsum("nij,nkj->nik", w_axes, cbw), alpha, beta


def _rot_to_quat(R):
    """Rotation matrices (n, 3, 3) -> unit quaternions (n, 4), sign continuous (Shepperd)."""
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], -1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    s = np.sqrt(np.maximum(1.0 + 2.0 * cand[np.arange(len(R)), k] - tr, 1e-300)) * 2.0
    r21, r12 = R[:, 2, 1], R[:, 1, 2]
    r02, r20 = R[:, 0, 2], R[:, 2, 0]
    r10, r01 = R[:, 1, 0], R[:, 0, 1]
    for i, row in enumerate(
        (
            (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s),
            ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s),
            ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s),
            ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s),
        )
    ):
        sel = k == i
        q[sel] = np.stack([c[sel] for c in row], -1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    # a continuous sign (q and -q are one attitude): no jump where w crosses zero, so the
    # truth quaternions can be differenced; the first sample has w >= 0
    flip = np.concatenate([[q[0, 0] < 0], (q[1:] * q[:-1]).sum(axis=1) < 0])
    return q * np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)[:, None]


def _gauss_markov(rng, n, dt, sigma, tau, size=3):
    """First-order Gauss-Markov process (eqs. 4-5), exact discretisation, stationary start."""
    from scipy.signal import lfilter

    phi = np.exp(-dt / tau)
    std = sigma * np.sqrt(tau / 2.0)  # stationary standard deviation
    e = rng.normal(0.0, std * np.sqrt(1.0 - phi * phi), (size, n))
    e[:, 0] = rng.normal(0.0, std, size)
    return lfilter([1.0], [1.0, -phi], e, axis=1)


def _isa_pressure(h_amsl):
    """ISA static pressure (Pa) at a geopotential altitude (m), troposphere."""
    return 101325.0 * (1.0 - 2.25577e-5 * h_amsl) ** 5.25588


def _isa_altitude(p):
    """Inverse of :func:`_isa_pressure`."""
    return (1.0 - (p / 101325.0) ** (1.0 / 5.25588)) / 2.25577e-5


def _decimate(n, imu_hz, rate):
    """Indices of the IMU grid nearest to a ``rate`` Hz sampling."""
    k = np.arange(int(np.floor((n - 1) * rate / imu_hz)) + 1)
    return np.unique(np.minimum(np.round(k * imu_hz / rate).astype(np.int64), n - 1))


# ----------------------------------------------------------------------------- scenario
def simulate(
    seed=0,
    duration=150.0,
    wind=None,
    airspeed=15.0,
    imu_hz=100.0,
    gps_hz=5.0,
    origin=(43.4626, 1.2731, 180.0),
    utc_start=None,
    *,
    mag_hz=50.0,
    baro_hz=50.0,  # = air_hz: Paparazzi logs both in AIR_DATA, so one time base
    air_hz=50.0,
    attitude_hz=20.0,
    noise: dict[str, float] | None = None,
    height=60.0,
    box=(300.0, 200.0),
    turn_radius=50.0,
    max_bank_deg=45.0,
    alpha_trim_deg=4.0,
    alpha_zero_lift_deg=-1.0,
    beta_gain=0.05,
    mag_field=MAG_FIELD_GAUSS,
    tower_ne=(150.0, -60.0),
    tower_heights=(30.0, 45.0, 60.0),
    tower_hz=10.0,
) -> SimResult:
    """Simulate the fixed-wing box survey of paper 000 Sec. V, with sensors and truth.

    Parameters
    ----------
    seed : int
        Seed of the ``numpy.random.Generator`` every noise and bias is drawn from.
    duration : float
        Flight time, s (the paper: 150 s). The flight starts airborne at t = 0 (boot clock).
    wind : object, optional
        Anything with ``along_path(t, pos_ned, vel_ned) -> (3, n)`` (m/s NED, blowing-to),
        e.g. :class:`windcli.sim.wind.WindField`; optionally ``mean_wind(t) -> (3, n)``
        (used to plan the ground speed) and ``tower(t, point_ned) -> (3, n)`` (the tower).
        Default: the paper's constant wind :data:`PAPER_WIND`.
    airspeed : float
        Commanded airspeed, m/s (the plan holds it in the planning wind).
    imu_hz, gps_hz, mag_hz, baro_hz, air_hz, attitude_hz : float
        Sensor rates, Hz (air_hz: pitot and vanes; attitude: the autopilot's AHRS output).
    origin : (lat deg, lon deg, alt m)
        Origin of the NED frame (the ground, WGS-84 height); the survey box's corner.
    utc_start : float or datetime, optional
        UTC of t = 0 (Unix s or aware datetime); default :data:`DEFAULT_UTC`.
    noise : dict, optional
        Overrides of :data:`TABLE2` (e.g. ``{"gyro": 0.0}``); 0 switches a noise off.
    height : float
        Initial height above the origin, m; :data:`CLIMBS` adds climbs and descents.
    box : (north m, east m)
        Survey box; legs run north-south at east = 0, 2 R, ... (R = turn_radius).
    turn_radius, max_bank_deg : float
        Nominal U-turn radius (m; half the line spacing) and the bank limit (deg).
    alpha_trim_deg, alpha_zero_lift_deg, beta_gain : float
        Lift curve (angle of attack at 1 g and ``airspeed``; zero-lift angle) and the
        adverse-yaw sideslip per unit course rate (rad per rad/s).
    mag_field : (3,) gauss
        Earth magnetic field, NED.
    tower_ne, tower_heights, tower_hz
        Tower position (m NED from the origin), sonic heights (m above the origin), rate.

    Returns
    -------
    SimResult
        ``streams``: imu, gps, mag, baro, airspeed, air_angles, attitude; ``truth`` at the IMU
        rate (pos, vel, q, Euler, omega, biases, wind, v_r, airspeed, alpha, beta);
        ``anemometer``: the tower (UTC times, ``levels`` {height: (wind_n, wind_e, wind_d)}).
    """
    rng = np.random.default_rng(seed)
    nz = dict(TABLE2)
    if noise:
        unknown = set(noise) - set(nz)
        if unknown:
            raise ValueError(f"unknown noise keys {sorted(unknown)}; known: {sorted(nz)}")
        nz.update({k: float(v) for k, v in noise.items()})
    if nz["tau_gyro"] <= 0 or nz["tau_accel"] <= 0 or min(nz.values()) < 0:
        raise ValueError("noise levels must be >= 0 and the bias time constants > 0")
    lat0, lon0, alt0 = (float(x) for x in origin)
    if utc_start is None:
        utc_epoch = DEFAULT_UTC
    elif isinstance(utc_start, _dt.datetime):
        utc_epoch = utc_start.timestamp()
    else:
        utc_epoch = float(utc_start)
    dt = 1.0 / float(imu_hz)
    n = int(round(duration * imu_hz))
    t = np.arange(n) * dt

    # planning wind: the slow mean the autopilot flies in (constant unless mean_wind says)
    if wind is None:
        w_const = np.array(PAPER_WIND, dtype=np.float64)
        wind_plan = lambda tt: np.repeat(w_const[:, None], np.size(tt), axis=1)  # noqa: E731
    elif hasattr(wind, "mean_wind"):
        wind_plan = lambda tt: np.asarray(wind.mean_wind(np.atleast_1d(tt)), float)  # noqa: E731
    else:
        # no slow mean given: a first plan in still air, the wind's average along it
        probe = _Plan(airspeed, height, lambda tt: np.zeros((3, np.size(tt))), duration)
        probe.build_survey(duration, box[0], box[1], turn_radius, np.radians(max_bank_deg))
        pv = probe.velocity(t)
        pp = np.cumsum(pv, axis=1) * dt
        w_mean = np.asarray(wind.along_path(t, pp, pv), float).reshape(3, -1).mean(axis=1)
        wind_plan = lambda tt: np.repeat(w_mean[:, None], np.size(tt), axis=1)  # noqa: E731

    plan = _Plan(airspeed, height, wind_plan, duration)
    plan.build_survey(duration, box[0], box[1], turn_radius, np.radians(max_bank_deg))

    # --- inertial motion: v closed form, a its derivative, x its integral (eq. 3)
    vel = plan.velocity(t)
    acc = plan.accel(t)
    pos = np.empty((3, n))
    pos[:, 0] = [plan.start_ne[0], plan.start_ne[1], -plan.height(t[:1])[0]]
    # trapezoid + Euler-Maclaurin end correction: O(dt^4) per step, so d2x/dt2 matches a
    inc = 0.5 * dt * (vel[:, 1:] + vel[:, :-1]) - dt * dt / 12.0 * (acc[:, 1:] - acc[:, :-1])
    pos[:, 1:] = pos[:, :1] + np.cumsum(inc, axis=1)

    # --- attitude (coordinated turn) and body rates omega = vee(R^T dR/dt) (eq. 1)
    kw = dict(
        alpha_trim=np.radians(alpha_trim_deg),
        alpha_0l=np.radians(alpha_zero_lift_deg),
        v_ref=float(airspeed),
        beta_gain=float(beta_gain),
    )
    R, _, _ = _attitude(plan, t, **kw)
    Rp, _, _ = _attitude(plan, t + _H, **kw)
    Rm, _, _ = _attitude(plan, t - _H, **kw)
    W = np.einsum("nji,njk->nik", R, (Rp - Rm) / (2.0 * _H))
    omega = 0.5 * np.stack(
        [W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]]
    )
    q = _rot_to_quat(R)
    roll, pitch, yaw = quat_to_euler(q)

    # --- true wind along the final path, air-relative velocity (eq. 19), eqs. 9-10
    if wind is None:
        w_true = wind_plan(t)
    else:
        w_true = np.asarray(wind.along_path(t, pos, vel), dtype=np.float64).reshape(3, n)
    v_r = np.einsum("nji,jn->in", R, vel - w_true)
    tas = np.linalg.norm(v_r, axis=0)
    alpha = np.arctan2(v_r[2], v_r[0])
    beta = np.arcsin(np.clip(v_r[1] / tas, -1.0, 1.0))

    # --- IMU: omega + b_omega + n_omega, R^T (a - g) + a_b + n_a (eqs. 1-5)
    b_g = _gauss_markov(rng, n, dt, nz["gyro_bias"], nz["tau_gyro"])
    b_a = _gauss_markov(rng, n, dt, nz["accel_bias"], nz["tau_accel"])
    sf = np.einsum("nji,jn->in", R, acc - np.array([0.0, 0.0, G])[:, None])
    gyro = omega + b_g + rng.normal(0.0, nz["gyro"] / np.sqrt(dt), (3, n))
    accel = sf + b_a + rng.normal(0.0, nz["accel"] / np.sqrt(dt), (3, n))
    streams: dict[str, dict[str, np.ndarray]] = {
        "imu": {
            "t": t.copy(),
            **{f"gyro_{a}": gyro[i] for i, a in enumerate("xyz")},
            **{f"accel_{a}": accel[i] for i, a in enumerate("xyz")},
        }
    }

    # --- GPS (eqs. 11-12): position noise in NED metres, then geodetic
    gi = _decimate(n, imu_hz, gps_hz)
    p_gps = pos[:, gi] + rng.normal(0.0, nz["gps_pos"], (3, gi.size))
    v_gps = vel[:, gi] + rng.normal(0.0, nz["gps_vel"], (3, gi.size))
    lat, lon, alt = ned_to_geodetic(p_gps[0], p_gps[1], p_gps[2], lat0, lon0, alt0)
    streams["gps"] = {
        "t": t[gi],
        "lat": lat,
        "lon": lon,
        "alt": alt,
        "vel_n": v_gps[0],
        "vel_e": v_gps[1],
        "vel_d": v_gps[2],
        "fix": np.full(gi.size, 3.0),
        "num_sats": np.full(gi.size, 12.0),
    }

    # --- magnetometer (eq. 13): R^T b + n_m, gauss
    mi = _decimate(n, imu_hz, mag_hz)
    b_ned = np.asarray(mag_field, dtype=np.float64)
    mag = np.einsum("nji,j->in", R[mi], b_ned)
    mag = mag + rng.normal(0.0, nz["mag"] * GAUSS_PER_TESLA, mag.shape)
    streams["mag"] = {"t": t[mi], **{f"mag_{a}": mag[i] for i, a in enumerate("xyz")}}

    # --- barometer (eq. 14): AMSL altitude, pressure (ISA) consistent with it
    bi = _decimate(n, imu_hz, baro_hz)
    h_true = alt0 - pos[2, bi]
    h_meas = h_true + rng.normal(0.0, nz["baro"], bi.size)
    streams["baro"] = {
        "t": t[bi],
        "alt": h_meas,
        "pressure": _isa_pressure(h_meas),
        "temperature": 15.0 - 6.5e-3 * h_true,
    }

    # --- pitot (eqs. 15, 22): body-x air velocity; vanes (eqs. 16-17)
    ai = _decimate(n, imu_hz, air_hz)
    streams["airspeed"] = {
        "t": t[ai],
        "airspeed": v_r[0, ai] + rng.normal(0.0, nz["pitot"], ai.size),
    }
    streams["air_angles"] = {
        "t": t[ai],
        "alpha": alpha[ai] + rng.normal(0.0, nz["alpha"], ai.size),
        "beta": beta[ai] + rng.normal(0.0, nz["beta"], ai.size),
    }

    # --- the autopilot's attitude: truth + small noise
    ti = _decimate(n, imu_hz, attitude_hz)
    ar = roll[ti] + rng.normal(0.0, nz["attitude_rp"], ti.size)
    ap = pitch[ti] + rng.normal(0.0, nz["attitude_rp"], ti.size)
    ay = np.mod(yaw[ti] + rng.normal(0.0, nz["attitude_yaw"], ti.size) + np.pi, 2 * np.pi) - np.pi
    aq = euler_to_quat(ar, ap, ay)
    streams["attitude"] = {
        "t": t[ti],
        "roll": ar,
        "pitch": ap,
        "yaw": ay,
        **{f"q{c}": aq[:, i] for i, c in enumerate("wxyz")},
    }

    truth = {
        "t": t.copy(),
        **{f"pos_{a}": pos[i] for i, a in enumerate("ned")},
        **{f"vel_{a}": vel[i] for i, a in enumerate("ned")},
        **{f"q{c}": q[:, i] for i, c in enumerate("wxyz")},
        "roll": roll,
        "pitch": pitch,
        "yaw": yaw,
        **{f"omega_{a}": omega[i] for i, a in enumerate("xyz")},
        **{f"gyro_bias_{a}": b_g[i] for i, a in enumerate("xyz")},
        **{f"accel_bias_{a}": b_a[i] for i, a in enumerate("xyz")},
        **{f"wind_{a}": w_true[i] for i, a in enumerate("ned")},
        **{f"v_r_{a}": v_r[i] for i, a in enumerate("xyz")},
        "airspeed": tas,
        "alpha": alpha,
        "beta": beta,
    }

    # --- the 60-m tower beside the box (Sec. IV.B): sonics at 30, 45, 60 m, 10 Hz
    tt = np.arange(int(round(duration * tower_hz))) / float(tower_hz)
    levels = {}
    for h in tower_heights:
        point = np.array([tower_ne[0], tower_ne[1], -float(h)])
        if wind is not None and hasattr(wind, "tower"):
            wt = np.asarray(wind.tower(tt, point), dtype=np.float64).reshape(3, -1)
        else:
            wt = wind_plan(tt)  # the constant (or slowly varying) mean
        wt = wt + rng.normal(0.0, nz["tower"], wt.shape)
        levels[float(h)] = (wt[0], wt[1], wt[2])
    anemometer = {
        "kind": "tower",
        "t": utc_epoch + tt,
        "levels": levels,
        "point_ned": (float(tower_ne[0]), float(tower_ne[1]), 0.0),
        "position": dict(
            zip(
                ("lat", "lon", "alt"),
                (float(x) for x in ned_to_geodetic(tower_ne[0], tower_ne[1], 0.0, *origin)),
                strict=True,
            )
        ),
    }

    wind_desc: Any = (
        {"constant": list(PAPER_WIND)}
        if wind is None
        else (wind.describe() if hasattr(wind, "describe") else repr(wind))
    )
    meta = {
        "vehicle_type": "fixedwing",
        "origin": {"lat": lat0, "lon": lon0, "alt": alt0},
        "utc_epoch": utc_epoch,
        "seed": seed,
        "noise": nz,
        "wind": wind_desc,
        "airspeed": float(airspeed),
        "rates_hz": {
            "imu": float(imu_hz),
            "gps": float(gps_hz),
            "mag": float(mag_hz),
            "baro": float(baro_hz),
            "air": float(air_hz),
            "attitude": float(attitude_hz),
        },
        "mag_field_gauss": list(b_ned),
        "description": (
            f"fixed-wing box survey (paper 000 Sec. V): {duration:g} s, {box[0]:g} m x "
            f"{box[1]:g} m lawn-mower, {airspeed:g} m/s airspeed, height {height:g} m with "
            "climbs; coordinated-turn kinematics; Table 2 noise; tower at "
            f"{tower_ne} m NED, sonics at {', '.join(f'{h:g}' for h in tower_heights)} m"
        ),
    }
    return SimResult(
        scenario=SCENARIO,
        streams=streams,
        truth=truth,
        params={"NAV_AIRSPEED": float(airspeed)},
        anemometer=anemometer,
        meta=meta,
    )
