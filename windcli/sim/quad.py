"""The ``quad-hover`` scenario (paper 001): an SK8-like quadcopter holding position in wind.

Physics (paper 001 eqs. 1, 5, 7, 34), in the project's conventions (NED, body FRD, Hamilton
scalar-first quaternions body -> NED, wind = velocity of the air mass):

* translation ``m dv/dt = m g e3 + R (f_d - f_c e3)`` (eq. 1 written with the inertial
  velocity), drag in body axes ``f_d = -D2 |v_r| v_r`` (quadratic, eq. 7 with the SK8
  D2 = diag(0.36, 0.28, 0.35)) or ``-D1 v_r`` (linear, D1 = diag(2.74, 1.44, 2.67)),
  ``v_r = R^T (v - w)``; drag opposes ``v_r`` (the paper leaves the sign implicit);
* attitude ``dR/dt = R S(omega)``: the body rates follow the attitude controller's command
  through a first-order response (no torque model: the mixing only shapes the logged PWM);
* rotor thrust from the four PWM outputs and the battery voltage through eq. 34 with the SK8
  coefficients; the controller inverts eq. 34 to choose PWM (:func:`pwm_for_thrust`);
* a cascaded PID (position -> desired acceleration -> thrust vector -> attitude -> rates),
  on the true state, with take-off, hover and landing on the reference path.

Integration: semi-implicit Euler at the IMU rate (``v += a dt``, ``x += v dt``; the
quaternion by the exact exponential of the rate held over the step). With that scheme the
central second difference of the logged position equals the acceleration of the step exactly,
so the accelerometer ``R^T (a - g e3)`` is consistent with the truth to rounding.
For campaigns :func:`simulate_many` runs the same loop once on arrays of one element per
flight (same values; about 0.19 s per 150 s flight in batches of 100 instead of 0.75 s).

Model mismatch (``errors``, a :class:`windcli.sim.errors.QuadErrors` drawn from the
``ideal`` / ``realistic`` / TOML profiles; ``None`` or ideal leaves every code path and value
above as it is): the true drag in the loop gets a rotor-drag share linear in ``v_r`` and
proportional to the rotor speed (:func:`_true_drag`); the logged PWM is what a true ESC curve
(not eq. 34) needs for the static thrust ``T / k(v_r)``, with ``k`` the airspeed factor
(translational lift, inflow; :func:`airspeed_thrust_factor`, :func:`_pwm_true`); the
TriSonica sits on a mast away from the hover point (:func:`_mast_anemometer`); IMU biases and
coloured GPS errors come last (:func:`windcli.sim.errors.apply_quad`). The controller
commands the rotors' static thrust (its first-order lag as above); the frame feels ``k(v_r)``
times it, so a vertical gust moves the vehicle until the position loop catches it, and the
PWM stays what the commanded static thrust needs.

Normalisation of eq. 34 (derived, the paper does not say): ``p_i = (PWM_i - pwm_mean) /
pwm_std`` and ``volt = (V - volt_mean) / volt_std`` (regressors centred and scaled, as
MATLAB's ``fit(..., 'Normalize', 'on')`` does). Why: with centred regressors the intercept
a1 = 78.227 N is the mean thrust of the calibration hover, and eq. 33 gives exactly that,
m g / cos(tilt) = 77.57 N / cos(7.4 deg), the tilt of a 7 m/s hover (Table III). With p in
0..1 (MOT_PWM_MIN..MAX) and volt = V / 25.2 instead, eq. 34 spans only 76.9..81.2 N over the
whole PWM range: the SK8 could neither take off nor hold the 9 m/s wind of Table III (it needs
about 83 N). Under the centred scaling, with the constants of :data:`THRUST_NORM`, the hover
PWM rises from about 1510 to 1600 us as the battery sags from 25.2 to 22.5 V, and dT/dPWM is
0.2-0.4 N/us: what a 7.9 kg quad on 6S does. Eq. 34 is a parabola in the mean p; it is used
on its rising branch, and below its vertex (spin-up, on the ground) the thrust falls linearly
to zero at MOT_PWM_MIN (:func:`rotor_thrust`).
"""

from __future__ import annotations

import datetime as _dt
import math
from typing import Any

import numpy as np

from windcli.geometry import (
    ned_to_geodetic,
    quat_to_euler,
    wind_from_speed_direction,
)
from windcli.geometry import quat_to_rotmat as _rotmat
from windcli.sim.base import SimResult

G = 9.80665  # m/s^2
MASS = 7.910  # kg, SK8 (paper 001 Table II)
ARM = 1.0414 / 2.0  # m, centre to motor (motor-to-motor length 1.0414 m, Table II)
INERTIA = np.array([0.30, 0.30, 0.52])  # kg m^2, assumed for a 1 m, 7.9 kg quad X
YAW_MOMENT = 0.016  # m, rotor torque / thrust (assumed)

#: SK8 coefficients of eq. 34, a1..a5 (N)
THRUST_COEFFS = (78.2270, 1.0525, 0.6386, 0.8445, 1.1095)
#: centring and scaling of eq. 34's regressors (PWM in us, voltage in V)
THRUST_NORM = {"pwm_mean": 1500.0, "pwm_std": 30.0, "volt_mean": 23.85, "volt_std": 0.78}
#: SK8 drag coefficient matrices (diagonals), paper 001 Section IV-B
DRAG_QUADRATIC = (0.36, 0.28, 0.35)  # kg/m
DRAG_LINEAR = (2.74, 1.44, 2.67)  # kg/s
PWM_MIN, PWM_MAX = 1000.0, 2000.0
#: rotor disk area of the SK8's four T-motor MF2009 (20 inch) propellers, m^2; air density
ROTOR_AREA = 4.0 * math.pi * (0.254**2)
RHO = 1.20  # kg/m^3
#: induced velocity at hover, sqrt(m g / (2 rho A)) = 6.3 m/s (momentum theory)
VI_HOVER = math.sqrt(MASS * G / (2.0 * RHO * ROTOR_AREA))
MAG_NED = np.array([0.183, 0.005, 0.445])  # gauss, the Earth's field near Delft
DEFAULT_UTC = _dt.datetime(2026, 6, 15, 10, 0, 0, tzinfo=_dt.UTC)
GPS_EPOCH_UNIX = 315964800.0
TRISONICA_CLOCK_OFFSET = 0.8  # s, the anemometer's host clock runs ahead of UTC
FIRMWARE = "ArduCopter V4.5.7 (windcli quad-hover)"


# ------------------------------------------------------------------------- thrust model
def thrust_poly(p, volt, a=THRUST_COEFFS):
    """Eq. 34: total thrust (N) from normalised PWM ``p`` (4, ...) and normalised voltage.

    ``f = a1 - a2 sum p_i - a3 volt + a4 sum p_i^2 + a5 volt sum p_i``.
    """
    p = np.asarray(p, dtype=np.float64)
    volt = np.asarray(volt, dtype=np.float64)
    s1, s2 = p.sum(axis=0), (p * p).sum(axis=0)
    return a[0] - a[1] * s1 - a[2] * volt + a[3] * s2 + a[4] * volt * s1


def _vertex(volt, spread, a=THRUST_COEFFS):
    """Mean p at the minimum of eq. 34 and that minimum (N), for sum (p_i - p_mean)^2."""
    pv = (a[1] - a[4] * volt) / (2.0 * a[3])
    fv = a[0] - 4.0 * a[1] * pv - a[2] * volt + a[3] * (4.0 * pv * pv + spread)
    fv = fv + 4.0 * a[4] * volt * pv
    return pv, fv


def rotor_thrust(pwm, voltage, norm=THRUST_NORM, a=THRUST_COEFFS):
    """Total rotor thrust (N) of four PWM outputs (4, n) in us at battery voltage (n,) in V.

    Eq. 34 on its rising branch; below the vertex a linear ramp to 0 N at MOT_PWM_MIN.
    """
    pwm = np.asarray(pwm, dtype=np.float64)
    p = (pwm - norm["pwm_mean"]) / norm["pwm_std"]
    v = (np.asarray(voltage, dtype=np.float64) - norm["volt_mean"]) / norm["volt_std"]
    pm = p.mean(axis=0)
    spread = ((p - pm) ** 2).sum(axis=0)
    pv, fv = _vertex(v, spread, a)
    p0 = (PWM_MIN - norm["pwm_mean"]) / norm["pwm_std"]
    ramp = np.clip(fv * (pm - p0) / (pv - p0), 0.0, None)
    return np.where(pm >= pv, thrust_poly(p, v, a), ramp)


def pwm_for_thrust(thrust, voltage, delta=None, norm=THRUST_NORM, a=THRUST_COEFFS):
    """Invert :func:`rotor_thrust`: the four PWM (4, n) in us giving ``thrust`` (N).

    Parameters
    ----------
    thrust : (n,) array_like
        Total thrust wanted, N.
    voltage : (n,) array_like
        Battery voltage, V.
    delta : (4, n) array_like, optional
        Zero-sum differential of the normalised PWM per motor (attitude control); it changes
        sum p_i^2 in eq. 34 and is accounted for.

    Returns
    -------
    (4, n) ndarray
        PWM in us (continuous, not clipped to MOT_PWM_MIN..MAX).
    """
    f = np.atleast_1d(np.asarray(thrust, dtype=np.float64))
    v = (np.asarray(voltage, dtype=np.float64) - norm["volt_mean"]) / norm["volt_std"]
    v = np.broadcast_to(v, f.shape)
    d = np.zeros((4, f.size)) if delta is None else np.asarray(delta, dtype=np.float64)
    spread = (d * d).sum(axis=0)
    pv, fv = _vertex(v, spread, a)
    # rising branch: a4 pm^2 + (a5 v - a2) pm + (a1 - a3 v + a4 S - f) / 4 = 0, larger root
    b = a[4] * v - a[1]
    disc = b * b - a[3] * (a[0] - a[2] * v + a[3] * spread - f)
    pm_hi = (-b + np.sqrt(np.clip(disc, 0.0, None))) / (2.0 * a[3])
    p0 = (PWM_MIN - norm["pwm_mean"]) / norm["pwm_std"]
    pm_lo = p0 + np.clip(f, 0.0, None) / fv * (pv - p0)
    pm = np.where(f >= fv, pm_hi, pm_lo)
    return norm["pwm_mean"] + norm["pwm_std"] * (pm + d)


def _mixer_inverse() -> np.ndarray:
    """(4, 4) matrix: [Sum T, tau_x, tau_y, tau_z] -> thrust per motor, ArduCopter quad X order.

    Motor 1 front-right (CCW), 2 back-left (CCW), 3 front-left (CW), 4 back-right (CW); a
    rotor at body (x, y) with thrust T along -z gives torque (-y T, x T, +-k T).
    """
    r = ARM / math.sqrt(2.0)
    x = np.array([r, -r, r, -r])
    y = np.array([r, -r, -r, r])
    spin = np.array([1.0, 1.0, -1.0, -1.0])  # CCW rotors push the frame clockwise (+z)
    m = np.stack([np.ones(4), -y, x, YAW_MOMENT * spin])
    return np.linalg.inv(m)


# ------------------------------------------------------------------------- wind helpers
class _GustWind:
    """Fallback wind (when ``windcli.sim.wind`` is absent): mean + frozen sum of sines."""

    def __init__(self, mean, sigma=1.0, length=100.0, seed=0, modes=48):
        rng = np.random.default_rng(seed)
        self.mean = np.asarray(mean, dtype=np.float64)
        k = np.geomspace(0.1 / length, 50.0 / length, modes)
        spec = k / (1.0 + (k * length) ** 2) ** (5.0 / 6.0)  # von Karman-like, per log k
        amp = np.sqrt(spec / spec.sum() * 2.0) * sigma
        self.k, self.amp = k, amp
        self.phase = rng.uniform(0, 2 * np.pi, (3, modes))

    def advected(self, t, pos_ned):
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        p = np.broadcast_to(np.asarray(pos_ned, dtype=np.float64).reshape(3, -1), (3, t.size))
        speed = float(np.linalg.norm(self.mean))
        e = self.mean / speed if speed > 0 else np.array([1.0, 0.0, 0.0])
        xi = e @ p - speed * t
        arg = self.k[None, :, None] * xi[None, None, :] + self.phase[:, :, None]
        return self.mean[:, None] + np.einsum("k,ikn->in", self.amp, np.cos(arg))


class _SteppedWind:
    """A wind whose mean speed steps through ``levels`` (m/s) along the base mean direction."""

    def __init__(self, base, levels, t0, t1, ramp=10.0):
        self.base, self.levels, self.t0, self.t1, self.ramp = base, levels, t0, t1, ramp
        m = np.asarray(base.mean, dtype=np.float64)
        self.speed = float(np.linalg.norm(m[:2]))
        self.e = m / max(self.speed, 1e-9)
        self.e[2] = 0.0

    def level(self, t):
        """Mean horizontal speed (m/s) at times ``t``: smooth steps between the levels."""
        t = np.asarray(t, dtype=np.float64)
        n = len(self.levels)
        edges = self.t0 + (self.t1 - self.t0) * np.arange(1, n) / n
        s = np.full(t.shape, float(self.levels[0]))
        for k, te in enumerate(edges):
            x = np.clip((t - te) / self.ramp + 0.5, 0.0, 1.0)
            s += (self.levels[k + 1] - self.levels[k]) * x * x * (3 - 2 * x)
        return s

    def advected(self, t, pos_ned):
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        w = self.base.advected(t, pos_ned)
        return w + self.e[:, None] * (self.level(t) - self.speed)

    def mean_wind(self, t):
        """The mean (without the turbulence) at times ``t``, (3, n) m/s."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        return _mean_wind(self.base, t) + self.e[:, None] * (self.level(t) - self.speed)


def _mean_wind(wind, t):
    """The mean part of a wind object at times ``t`` (3, n): its ``mean_wind`` or ``mean``."""
    if hasattr(wind, "mean_wind"):
        return np.asarray(wind.mean_wind(t), dtype=np.float64)
    return np.repeat(np.asarray(wind.mean, dtype=np.float64).reshape(3, 1), np.size(t), axis=1)


def _base_field(wind):
    """The :class:`windcli.sim.wind.WindField` under a wind object, or None."""
    while isinstance(wind, _SteppedWind):
        wind = wind.base
    return wind if hasattr(wind, "turbulence") and hasattr(wind, "sigma") else None


def _default_wind(seed: int, duration: float, speed=7.0, from_deg=250.0, sigma=1.0):
    n, e = wind_from_speed_direction(speed, math.radians(from_deg))
    mean = (float(n), float(e), 0.0)
    wseed = np.random.SeedSequence([seed, 1])
    try:
        from windcli.sim.wind import WindField
    except ImportError:
        return _GustWind(mean, sigma=sigma, seed=wseed)
    return WindField(
        mean=mean,
        sigma=sigma,
        length=100.0,
        model="vonkarman",
        seed=wseed,
        extent=max(5000.0, 1.5 * (speed + 3.0) * duration),
    )


# ------------------------------------------------------------------------- helpers
def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def _gauss_markov(rng, n, dt, tau, sigma):
    """Stationary first-order Gauss-Markov sequences (3, n), std ``sigma``, time constant tau."""
    from scipy.signal import lfilter

    a = math.exp(-dt / tau)
    x0 = rng.normal(0.0, sigma, (3, 1))
    w = rng.normal(0.0, sigma * math.sqrt(1 - a * a), (3, n))
    w[:, 0] = x0[:, 0]
    return lfilter([1.0], [1.0, -a], w, axis=1)


# ------------------------------------------------------------------------- the loop
def _yaw_steps(yaw_d):
    """The commanded yaw per step as a list of floats, or None when it is one constant
    (``yaw_d`` a float: the plain simulator, whose arithmetic stays as it was)."""
    return None if np.ndim(yaw_d) == 0 else np.asarray(yaw_d, np.float64).tolist()


def _integrate(t, dt, ref, idle, wind, drag_d, quadratic, yaw_d, battery, mixed=None, m=MASS):
    """Closed-loop rigid-body integration at the IMU rate (scalar floats: ~10 us a step).

    ``mixed``: None (eq. 7 with ``drag_d``, the thrust as commanded) or the true vehicle of
    a sensor-error profile, ``((k2x, k2y, k2z), (k1x, k1y, k1z), f_ref, c_tl, c_ax)``: drag
    ``f_d,i = -(k2_i |v_r| + k1_i sqrt(f / f_ref)) v_r,i`` with ``f`` the rotors' static
    thrust (what the controller commands, through the rotor lag), and the thrust the frame
    feels ``k(v_r) f`` (:func:`airspeed_thrust_factor`; :func:`_true_drag`). The recorded
    thrust is ``k f``.

    Returns a dict of (n,) / (k, n) arrays of the state at each step and the forces used.
    """
    n = t.size
    pr, vr, ar = ref
    idle = idle.tolist()
    wn, we, wd = (wind[i].tolist() for i in range(3))
    prn, pre, prd = (pr[i].tolist() for i in range(3))
    vrn, vre, vrd = (vr[i].tolist() for i in range(3))
    arn, are, ard = (ar[i].tolist() for i in range(3))
    rows: list[tuple] = []
    rec = rows.append
    # gains: horizontal wn 1.2 rad/s, vertical 1.6 rad/s, attitude 7 1/s, rates tau 0.05 s
    kph, kdh, kih = 1.44, 2.16, 0.35
    kpv, kdv, kiv = 2.56, 3.2, 0.6
    k_att = 7.0
    a_w = 1.0 - math.exp(-dt / 0.05)  # first-order body-rate response
    a_f = 1.0 - math.exp(-dt / 0.04)  # first-order rotor (thrust) response
    tilt_max = math.radians(35.0)
    d1, d2, d3 = drag_d
    kk = 1.0
    if mixed is not None:
        (q1, q2, q3), (l1, l2, l3), f_ref, c_tl, c_ax = mixed
    vi, vi2 = VI_HOVER, VI_HOVER * VI_HOVER
    v_oc0, sag_per_ah, r_int = battery["v_full"], battery["sag_per_ah"], battery["r_int"]
    tan_max = math.tan(tilt_max)
    c0, c1 = battery["i_idle"], battery["i_coeff"]
    yaws = _yaw_steps(yaw_d)
    y0 = yaw_d if yaws is None else yaws[0]
    cy, sy = math.cos(y0), math.sin(y0)
    qw, qx, qy, qz = math.cos(y0 / 2), 0.0, 0.0, math.sin(y0 / 2)
    pn = pe = pd = 0.0
    vn = ve = vd = 0.0
    ox = oy = oz = 0.0
    xin = xie = xid = 0.0
    f = 0.0
    q_ah = 0.0
    sqrt = math.sqrt
    for k in range(n):
        # rotation matrix body -> NED
        r11 = 1 - 2 * (qy * qy + qz * qz)
        r12 = 2 * (qx * qy - qw * qz)
        r13 = 2 * (qx * qz + qw * qy)
        r21 = 2 * (qx * qy + qw * qz)
        r22 = 1 - 2 * (qx * qx + qz * qz)
        r23 = 2 * (qy * qz - qw * qx)
        r31 = 2 * (qx * qz - qw * qy)
        r32 = 2 * (qy * qz + qw * qx)
        r33 = 1 - 2 * (qx * qx + qy * qy)
        # air-relative velocity in body axes and drag (eq. 7)
        un, ue, ud = vn - wn[k], ve - we[k], vd - wd[k]
        bx = r11 * un + r21 * ue + r31 * ud
        by = r12 * un + r22 * ue + r32 * ud
        bz = r13 * un + r23 * ue + r33 * ud
        if mixed is not None:  # quadratic + rotor drag linear in v_r (sensor-error profile)
            s = sqrt(bx * bx + by * by + bz * bz)
            rr = sqrt(f / f_ref) if f > 0.0 else 0.0
            fx = -(q1 * s + l1 * rr) * bx
            fy = -(q2 * s + l2 * rr) * by
            fz = -(q3 * s + l3 * rr) * bz
            vh2 = bx * bx + by * by
            kk = (1.0 + c_tl * vh2 / (vh2 + vi2)) * (1.0 + c_ax * bz / vi)
            kk = 0.5 if kk < 0.5 else (2.0 if kk > 2.0 else kk)
        elif quadratic:
            s = sqrt(bx * bx + by * by + bz * bz)
            fx, fy, fz = -d1 * s * bx, -d2 * s * by, -d3 * s * bz
        else:
            fx, fy, fz = -d1 * bx, -d2 * by, -d3 * bz
        # battery: open-circuit voltage falls with the charge drawn, minus the I R drop
        cur = c0 + c1 * f * sqrt(f)
        volt = v_oc0 - sag_per_ah * q_ah - r_int * cur
        q_ah += cur * dt / 3600.0
        # position controller -> thrust vector (NED), thrust along -b3
        en, ee, ed = prn[k] - pn, pre[k] - pe, prd[k] - pd
        flying = prd[k] < -0.05
        if flying:
            xin += en * dt
            xie += ee * dt
            xid += ed * dt
            # anti-windup: the integrators only need to cancel the mean drag (< 8 m/s^2 s)
            if xin > 8.0 or xin < -8.0:
                xin = 8.0 if xin > 0 else -8.0
            if xie > 8.0 or xie < -8.0:
                xie = 8.0 if xie > 0 else -8.0
            if xid > 4.0 or xid < -4.0:
                xid = 4.0 if xid > 0 else -4.0
        an = arn[k] + kph * en + kdh * (vrn[k] - vn) + kih * xin
        ae = are[k] + kph * ee + kdh * (vre[k] - ve) + kih * xie
        ad = ard[k] + kpv * ed + kdv * (vrd[k] - vd) + kiv * xid
        tn, te, td = -m * an, -m * ae, m * (G - ad)  # = -(m a - m g e3): thrust up is +td
        if td < 0.2 * m * G:
            td = 0.2 * m * G
        h = sqrt(tn * tn + te * te)
        if h > td * tan_max:
            sc = td * tan_max / h
            tn, te = tn * sc, te * sc
        f_des = sqrt(tn * tn + te * te + td * td)
        # desired body z (down) along the thrust demand: f b3 = m g e3 - m a_cmd
        z1, z2, z3 = tn / f_des, te / f_des, td / f_des
        if not flying and idle[k] >= 0.0:
            f_des = idle[k]  # on the ground before take-off or after landing: motors idle
        # b2 = b3 x b1c / |.|, b1 = b2 x b3 with b1c = (cos yaw, sin yaw, 0)
        if yaws is not None:
            cy, sy = math.cos(yaws[k]), math.sin(yaws[k])
        y1, y2, y3 = -z3 * sy, z3 * cy, z1 * sy - z2 * cy
        ny = sqrt(y1 * y1 + y2 * y2 + y3 * y3)
        y1, y2, y3 = y1 / ny, y2 / ny, y3 / ny
        x1, x2, x3 = y2 * z3 - y3 * z2, y3 * z1 - y1 * z3, y1 * z2 - y2 * z1
        # M = R_d^T R (columns of R_d: x, y, z)
        m12 = x1 * r12 + x2 * r22 + x3 * r32
        m13 = x1 * r13 + x2 * r23 + x3 * r33
        m21 = y1 * r11 + y2 * r21 + y3 * r31
        m23 = y1 * r13 + y2 * r23 + y3 * r33
        m31 = z1 * r11 + z2 * r21 + z3 * r31
        m32 = z1 * r12 + z2 * r22 + z3 * r32
        erx, ery, erz = 0.5 * (m32 - m23), 0.5 * (m13 - m31), 0.5 * (m21 - m12)
        # rotor thrust: first-order lag of the demand
        f += a_f * (f_des - f)
        ft = f if mixed is None else kk * f  # the thrust the frame feels
        # acceleration (eq. 1 with inertial velocity) and ground contact
        gx, gy, gz = fx, fy, fz - ft  # body force
        acn = (r11 * gx + r12 * gy + r13 * gz) / m
        ace = (r21 * gx + r22 * gy + r23 * gz) / m
        acd = (r31 * gx + r32 * gy + r33 * gz) / m + G
        # ground contact as a recorded acceleration (the IMU feels the impact): a step that
        # would end below the ground ends on it, at rest
        if pd + (vd + acd * dt) * dt > 0.0:
            acd = (-pd / dt - vd) / dt
            acn, ace = -vn / dt, -ve / dt
        rec(
            (pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, ox, oy, oz, acn, ace, acd)
            + (bx, by, bz, fx, fy, fz, ft, volt, cur)
        )
        # integrate: semi-implicit Euler for translation, exact exponential for attitude
        vn += acn * dt
        ve += ace * dt
        vd += acd * dt
        pn += vn * dt
        pe += ve * dt
        pd += vd * dt
        if pd > -1e-12 and vd >= 0.0:
            pd = 0.0
        th = sqrt(ox * ox + oy * oy + oz * oz) * dt
        if th > 1e-12:
            sh = math.sin(0.5 * th) / th * dt
            ch = math.cos(0.5 * th)
            ux, uy, uz = ox * sh, oy * sh, oz * sh
            qw, qx, qy, qz = (
                qw * ch - qx * ux - qy * uy - qz * uz,
                qw * ux + qx * ch + qy * uz - qz * uy,
                qw * uy - qx * uz + qy * ch + qz * ux,
                qw * uz + qx * uy - qy * ux + qz * ch,
            )
            nq = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            qw, qx, qy, qz = qw * nq, qx * nq, qy * nq, qz * nq
        ox += a_w * (-k_att * erx - ox)
        oy += a_w * (-k_att * ery - oy)
        oz += a_w * (-k_att * erz - oz)
    return np.array(rows).T


def _integrate_many(t, dt, ref, idle, wind, drag_d, quadratic, yaw_d, battery, mixed=None, m=MASS):
    """:func:`_integrate` for several flights at once: every state a (nf,) array.

    The flights share the reference, the idle schedule and the battery (they depend on the
    options only); ``wind`` is (n, 3, nf), the wind of each flight along the reference. Each
    expression is the one of :func:`_integrate`, in the same order, with the ``if`` branches
    as :func:`numpy.where` masks: IEEE arithmetic and sqrt are correctly rounded, so every
    flight gets the values of the scalar loop (sin/cos too where numpy's match libm's).

    ``mixed``: as for :func:`_integrate`, its coefficients (nf,) arrays (one per flight).

    Returns
    -------
    (n, 25, nf) ndarray
        Row ``k`` of flight ``j`` is the record of step ``k`` of :func:`_integrate`.
    """
    n, nf = t.size, wind.shape[2]
    pr, vr, ar = ref
    idle = idle.tolist()
    prn, pre, prd = (pr[i].tolist() for i in range(3))
    vrn, vre, vrd = (vr[i].tolist() for i in range(3))
    arn, are, ard = (ar[i].tolist() for i in range(3))
    buf = np.empty((n, 25, nf))
    kph, kdh, kih = 1.44, 2.16, 0.35
    kpv, kdv, kiv = 2.56, 3.2, 0.6
    k_att = 7.0
    a_w = 1.0 - math.exp(-dt / 0.05)
    a_f = 1.0 - math.exp(-dt / 0.04)
    tilt_max = math.radians(35.0)
    d1, d2, d3 = drag_d
    if mixed is not None:
        (q1, q2, q3), (l1, l2, l3), f_ref, c_tl, c_ax = mixed
    vi, vi2 = VI_HOVER, VI_HOVER * VI_HOVER
    v_oc0, sag_per_ah, r_int = battery["v_full"], battery["sag_per_ah"], battery["r_int"]
    tan_max = math.tan(tilt_max)
    c0, c1 = battery["i_idle"], battery["i_coeff"]
    yaws = _yaw_steps(yaw_d)
    y0 = yaw_d if yaws is None else yaws[0]
    cy, sy = math.cos(y0), math.sin(y0)
    td_min = 0.2 * m * G
    zero = np.zeros(nf)
    qw, qx, qy, qz = zero + math.cos(y0 / 2), zero, zero, zero + math.sin(y0 / 2)
    pn = pe = pd = vn = ve = vd = ox = oy = oz = xin = xie = xid = f = q_ah = zero
    sqrt, where, sin, cos, clip = np.sqrt, np.where, np.sin, np.cos, np.clip
    # 0/0 in the masked-out lanes (h = 0 on the ground, th = 0 at rest) is discarded by where
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(n):
            wn, we, wd = wind[k]
            r11 = 1 - 2 * (qy * qy + qz * qz)
            r12 = 2 * (qx * qy - qw * qz)
            r13 = 2 * (qx * qz + qw * qy)
            r21 = 2 * (qx * qy + qw * qz)
            r22 = 1 - 2 * (qx * qx + qz * qz)
            r23 = 2 * (qy * qz - qw * qx)
            r31 = 2 * (qx * qz - qw * qy)
            r32 = 2 * (qy * qz + qw * qx)
            r33 = 1 - 2 * (qx * qx + qy * qy)
            un, ue, ud = vn - wn, ve - we, vd - wd
            bx = r11 * un + r21 * ue + r31 * ud
            by = r12 * un + r22 * ue + r32 * ud
            bz = r13 * un + r23 * ue + r33 * ud
            if mixed is not None:
                s = sqrt(bx * bx + by * by + bz * bz)
                rr = where(f > 0.0, sqrt(np.maximum(f, 0.0) / f_ref), 0.0)
                fx = -(q1 * s + l1 * rr) * bx
                fy = -(q2 * s + l2 * rr) * by
                fz = -(q3 * s + l3 * rr) * bz
                vh2 = bx * bx + by * by
                kk = clip((1.0 + c_tl * vh2 / (vh2 + vi2)) * (1.0 + c_ax * bz / vi), 0.5, 2.0)
            elif quadratic:
                s = sqrt(bx * bx + by * by + bz * bz)
                fx, fy, fz = -d1 * s * bx, -d2 * s * by, -d3 * s * bz
            else:
                fx, fy, fz = -d1 * bx, -d2 * by, -d3 * bz
            cur = c0 + c1 * f * sqrt(f)
            volt = v_oc0 - sag_per_ah * q_ah - r_int * cur
            q_ah = q_ah + cur * dt / 3600.0
            en, ee, ed = prn[k] - pn, pre[k] - pe, prd[k] - pd
            flying = prd[k] < -0.05  # the reference is common to the flights
            if flying:
                xin = clip(xin + en * dt, -8.0, 8.0)
                xie = clip(xie + ee * dt, -8.0, 8.0)
                xid = clip(xid + ed * dt, -4.0, 4.0)
            an = arn[k] + kph * en + kdh * (vrn[k] - vn) + kih * xin
            ae = are[k] + kph * ee + kdh * (vre[k] - ve) + kih * xie
            ad = ard[k] + kpv * ed + kdv * (vrd[k] - vd) + kiv * xid
            tn, te, td = -m * an, -m * ae, m * (G - ad)
            td = np.maximum(td, td_min)
            h = sqrt(tn * tn + te * te)
            lim = td * tan_max
            tilt = h > lim
            sc = lim / h
            tn, te = where(tilt, tn * sc, tn), where(tilt, te * sc, te)
            f_des = sqrt(tn * tn + te * te + td * td)
            z1, z2, z3 = tn / f_des, te / f_des, td / f_des
            if not flying and idle[k] >= 0.0:
                f_des = idle[k]
            if yaws is not None:
                cy, sy = math.cos(yaws[k]), math.sin(yaws[k])
            y1, y2, y3 = -z3 * sy, z3 * cy, z1 * sy - z2 * cy
            ny = sqrt(y1 * y1 + y2 * y2 + y3 * y3)
            y1, y2, y3 = y1 / ny, y2 / ny, y3 / ny
            x1, x2, x3 = y2 * z3 - y3 * z2, y3 * z1 - y1 * z3, y1 * z2 - y2 * z1
            m12 = x1 * r12 + x2 * r22 + x3 * r32
            m13 = x1 * r13 + x2 * r23 + x3 * r33
            m21 = y1 * r11 + y2 * r21 + y3 * r31
            m23 = y1 * r13 + y2 * r23 + y3 * r33
            m31 = z1 * r11 + z2 * r21 + z3 * r31
            m32 = z1 * r12 + z2 * r22 + z3 * r32
            erx, ery, erz = 0.5 * (m32 - m23), 0.5 * (m13 - m31), 0.5 * (m21 - m12)
            f = f + a_f * (f_des - f)
            ft = f if mixed is None else kk * f
            gx, gy, gz = fx, fy, fz - ft
            acn = (r11 * gx + r12 * gy + r13 * gz) / m
            ace = (r21 * gx + r22 * gy + r23 * gz) / m
            acd = (r31 * gx + r32 * gy + r33 * gz) / m + G
            ground = pd + (vd + acd * dt) * dt > 0.0
            if ground.any():
                acd = where(ground, (-pd / dt - vd) / dt, acd)
                acn = where(ground, -vn / dt, acn)
                ace = where(ground, -ve / dt, ace)
            row = buf[k]
            row[0], row[1], row[2], row[3], row[4], row[5] = pn, pe, pd, vn, ve, vd
            row[6], row[7], row[8], row[9] = qw, qx, qy, qz
            row[10], row[11], row[12], row[13], row[14], row[15] = ox, oy, oz, acn, ace, acd
            row[16], row[17], row[18], row[19], row[20], row[21] = bx, by, bz, fx, fy, fz
            row[22], row[23], row[24] = ft, volt, cur
            vn = vn + acn * dt
            ve = ve + ace * dt
            vd = vd + acd * dt
            pn = pn + vn * dt
            pe = pe + ve * dt
            pd = pd + vd * dt
            pd = where((pd > -1e-12) & (vd >= 0.0), 0.0, pd)
            th = sqrt(ox * ox + oy * oy + oz * oz) * dt
            turn = th > 1e-12
            if turn.any():
                sh = sin(0.5 * th) / th * dt
                ch = cos(0.5 * th)
                ux, uy, uz = ox * sh, oy * sh, oz * sh
                pw = qw * ch - qx * ux - qy * uy - qz * uz
                px = qw * ux + qx * ch + qy * uz - qz * uy
                py = qw * uy - qx * uz + qy * ch + qz * ux
                pz = qw * uz + qx * uy - qy * ux + qz * ch
                nq = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
                qw = where(turn, pw * nq, qw)
                qx = where(turn, px * nq, qx)
                qy = where(turn, py * nq, qy)
                qz = where(turn, pz * nq, qz)
            ox = ox + a_w * (-k_att * erx - ox)
            oy = oy + a_w * (-k_att * ery - oy)
            oz = oz + a_w * (-k_att * erz - oz)
    return buf


# ------------------------------------------------------------------------- the scenario
def simulate(
    seed: int = 0,
    duration: float = 120.0,
    wind=None,
    drag: str = "quadratic",
    imu_hz: float = 200.0,
    hover_alt: float = 20.0,
    calibration: bool = False,
    origin=(52.0017, 4.3736, 1.5),
    utc_start: _dt.datetime | float | None = None,
    heading_deg: float = 30.0,
    wind_levels=(3.0, 5.0, 7.0, 9.0),
    imu_noise: bool = True,
    errors=None,
    yaw_rate_deg_s: float = 0.0,
) -> SimResult:
    """Simulate an SK8-like quadcopter taking off, holding position in wind, and landing.

    Parameters
    ----------
    seed : int
        Seed of every random draw (noise, biases, the default wind field).
    duration : float
        Flight length, s (with ``calibration`` at least 600 s is used, Table III).
    wind : object, optional
        Anything with ``advected(t, pos_ned) -> (3, n)`` (m/s NED, blowing-to), e.g.
        :class:`windcli.sim.wind.WindField`. Default: 7 m/s from 250 deg, von Karman
        turbulence sigma 1 m/s, L = 100 m.
    drag : {"quadratic", "linear"}
        Drag model of eq. 7 with the SK8 coefficients.
    imu_hz : float
        IMU and integration rate, Hz; GPS runs at 5 Hz, ATT/RCOU/MAG/BARO/BAT at 10 Hz.
    hover_alt : float
        Hover height above the take-off point, m.
    calibration : bool
        A calibration hover: longer, and the mean wind steps through ``wind_levels`` (m/s)
        along the mean direction (paper 001 Section IV-B), so the drag fit has a range.
    origin : (lat deg, lon deg, alt m)
        Take-off point = origin of the NED frame.
    utc_start : datetime or float, optional
        UTC of boot (t = 0); default 2026-06-15T10:00:00Z.
    heading_deg : float
        Yaw held during the flight, deg.
    yaw_rate_deg_s : float
        A yaw sweep: from the end of the climb to the start of the descent the commanded yaw
        turns from ``heading_deg`` at this rate (deg/s; 0: held). A vehicle that turns
        shows a body-fixed accelerometer bias and the earth-fixed wind in different axes,
        which a hover at one heading cannot tell apart.
    imu_noise : bool
        Add sensor noise and biases (False: the exact specific force and rates).
    errors : windcli.sim.errors.QuadErrors, optional
        Model mismatch and sensor errors (:func:`windcli.sim.errors.draw` with ``kind="quad"``;
        None or an ideal one: the plain simulator, bit for bit): the true drag in the loop
        (:func:`_true_drag`), the airspeed-dependent thrust and the ESC curve behind the
        logged PWM (:func:`_pwm_true`), the mast away from the hover point
        (:func:`_mast_anemometer`), IMU biases and coloured GPS errors
        (:func:`windcli.sim.errors.apply_quad`). Recorded in ``meta["sensor_errors"]``.

    Returns
    -------
    SimResult
        Streams ``imu, gps, mag, baro, attitude, motors, battery``; truth at the IMU rate;
        ``anemometer`` (TriSonica on a mast at the hover point, 5 Hz, UTC times).
    """
    s = _setup(
        duration=duration,
        drag=drag,
        imu_hz=imu_hz,
        hover_alt=hover_alt,
        calibration=calibration,
        origin=origin,
        utc_start=utc_start,
        heading_deg=heading_deg,
        wind_levels=wind_levels,
        imu_noise=imu_noise,
        yaw_rate_deg_s=yaw_rate_deg_s,
    )
    w_obj = _flight_wind(wind, seed, s)
    w = np.asarray(w_obj.advected(s["t"], s["ref"][0]), dtype=np.float64)  # along the reference
    errors = _active(errors)
    mixed = _scalar(_true_drag(s, [errors]))
    out = _integrate(s["t"], s["dt"], s["ref"], s["idle"], w, *_loop_args(s), mixed)
    return _assemble(seed, out, w, w_obj, s, errors)


def simulate_many(seeds, wind=None, *, winds=None, errors=None, **options) -> list[SimResult]:
    """Several seeded flights at once, the time loop vectorised over the flights.

    For Monte-Carlo campaigns: the loop of :func:`simulate` costs ~17 us a step in Python
    floats whatever the work, so it runs once on (nf,) arrays instead (~150 ufunc calls a
    step, a few us each up to a few hundred flights). Flight ``j`` equals
    ``simulate(seeds[j], wind=<its wind>, **options)`` value for value: the loop is the same
    IEEE arithmetic in the same order (see :func:`_integrate_many`).

    Parameters
    ----------
    seeds : sequence of int
        One flight per seed.
    wind : object, optional
        One wind object shared by every flight (as ``simulate(wind=...)``). Default (and
        ``winds`` not given): each flight gets the default field of its own seed, exactly as
        ``simulate(seed)`` does.
    winds : sequence of objects, optional
        One wind object per seed (exclusive with ``wind``), e.g. the campaign's per-seed fields.
    errors : sequence of QuadErrors (or None), optional
        One per seed (``simulate(errors=...)``); default none.
    **options
        The keyword options of :func:`simulate` (``duration``, ``drag``, ``calibration`` ...),
        common to all flights.

    Returns
    -------
    list of SimResult
        In the order of ``seeds``.

    Notes
    -----
    Memory: about 30 floats per IMU step and flight during the loop (a 150 s flight at 200 Hz:
    7 MB), on top of the results; batch a large campaign (see
    :func:`windcli.sim.scenarios.monte_carlo`).
    """
    import inspect

    seeds = [int(x) for x in seeds]
    defaults = {
        k: v.default
        for k, v in inspect.signature(simulate).parameters.items()
        if k not in ("seed", "wind", "errors")
    }
    unknown = set(options) - set(defaults)
    if unknown:
        raise TypeError(f"unknown options {sorted(unknown)}")
    if winds is not None and wind is not None:
        raise TypeError("give either wind (shared) or winds (one per seed), not both")
    if winds is None:
        winds = [wind] * len(seeds)
    winds = list(winds)
    if len(winds) != len(seeds):
        raise ValueError(f"{len(winds)} winds for {len(seeds)} seeds")
    if not seeds:
        return []
    errors = [None] * len(seeds) if errors is None else [_active(e) for e in errors]
    if len(errors) != len(seeds):
        raise ValueError(f"{len(errors)} errors for {len(seeds)} seeds")
    s = _setup(**{**defaults, **options})
    w_objs = [_flight_wind(wd, seed, s) for wd, seed in zip(winds, seeds, strict=True)]
    ws = [np.asarray(wo.advected(s["t"], s["ref"][0]), dtype=np.float64) for wo in w_objs]
    args = _loop_args(s)
    mixed = _true_drag(s, errors)
    if len(seeds) == 1:
        # one flight: the scalar loop is faster than (1,) arrays, and gives the same values
        mixed = _scalar(mixed)
        outs = [_integrate(s["t"], s["dt"], s["ref"], s["idle"], ws[0], *args, mixed)]
    else:
        # (n, 3, nf): the wind of step k for every flight is one contiguous block
        wt = np.ascontiguousarray(np.stack(ws, -1).transpose(1, 0, 2))
        buf = _integrate_many(s["t"], s["dt"], s["ref"], s["idle"], wt, *args, mixed)
        del wt
        outs = [np.ascontiguousarray(buf[:, :, j].T) for j in range(len(seeds))]
        del buf
    return [
        _assemble(seed, out, w, wo, s, e)
        for seed, out, w, wo, e in zip(seeds, outs, ws, w_objs, errors, strict=True)
    ]


def _setup(
    duration,
    drag,
    imu_hz,
    hover_alt,
    calibration,
    origin,
    utc_start,
    heading_deg,
    wind_levels,
    imu_noise,
    yaw_rate_deg_s=0.0,
) -> dict[str, Any]:
    """What the flights of one set of options share: clock, reference path, battery."""
    if calibration:
        duration = max(duration, 600.0)
    if drag not in ("quadratic", "linear"):
        raise ValueError(f"drag must be 'quadratic' or 'linear', got {drag!r}")
    if utc_start is None:
        utc_epoch = DEFAULT_UTC.timestamp()
    elif isinstance(utc_start, _dt.datetime):
        utc_epoch = utc_start.timestamp()
    else:
        utc_epoch = float(utc_start)
    dt = 1.0 / imu_hz
    t_log0 = 1.0  # s after boot: the first logged sample
    t = t_log0 + np.arange(int(round(duration * imu_hz))) * dt
    n = t.size
    tr = t - t_log0
    # reference: idle 3 s, climb 8 s, hover, descend 10 s, idle 3 s (smoothstep: C2 path)
    t_up, t_climb, t_down = 3.0, 8.0, 10.0
    t_land = duration - 3.0 - t_down
    up = _smoothstep((tr - t_up) / t_climb) * (1.0 - _smoothstep((tr - t_land) / t_down))
    pr = np.zeros((3, n))
    pr[2] = -hover_alt * up
    # the reference ends 0.3 m below ground: the vehicle settles instead of hovering at 0 m
    pr[2] += 0.3 * _smoothstep((tr - (t_land + t_down - 1.5)) / 1.5)
    vr = np.gradient(pr, dt, axis=1)
    ar = np.gradient(vr, dt, axis=1)
    idle = np.full(n, -1.0)
    spin = 0.15 * MASS * G
    pre = tr < t_up
    idle[pre] = spin * np.clip(tr[pre] - 1.0, 0.0, 1.0)  # arm at 1 s, spin up over 1 s
    post = tr > t_land + t_down
    idle[post] = spin * np.clip(1.0 - (tr[post] - (t_land + t_down + 1.0)), 0.0, 1.0)
    quadratic = drag == "quadratic"
    i_hover = 1.5 + 0.065 * (MASS * G) ** 1.5  # A
    battery = {
        "v_full": 25.2,
        "r_int": 0.012,  # ohm
        "i_idle": 1.5,
        "i_coeff": 0.065,  # A / N^1.5: electrical power ~ thrust^1.5 (momentum theory)
        # the open-circuit voltage falls 2.1 V over the flight's charge (25.2 V -> 22.5 V)
        "sag_per_ah": 2.1 / (i_hover * duration / 3600.0),
    }
    return {
        "duration": duration,
        "drag": drag,
        "imu_hz": imu_hz,
        "hover_alt": hover_alt,
        "calibration": calibration,
        "origin": origin,
        "wind_levels": wind_levels,
        "imu_noise": imu_noise,
        "utc_epoch": utc_epoch,
        "dt": dt,
        "t": t,
        "ref": (pr, vr, ar),
        "idle": idle,
        "t_up": t_up,
        "t_climb": t_climb,
        "t_land": t_land,
        "quadratic": quadratic,
        "drag_d": DRAG_QUADRATIC if quadratic else DRAG_LINEAR,
        "battery": battery,
        "yaw_d": _yaw_command(tr, heading_deg, yaw_rate_deg_s, t_up + t_climb, t_land),
        "yaw_rate_deg_s": float(yaw_rate_deg_s),
    }


def _yaw_command(tr, heading_deg, rate_deg_s, t_start, t_end):
    """The commanded yaw (rad): ``heading_deg``, turning at ``rate_deg_s`` between the end
    of the climb and the start of the descent (a yaw sweep), as an (n,) array; a float
    when the rate is 0."""
    if not rate_deg_s:
        return math.radians(heading_deg)
    turned = rate_deg_s * (np.clip(tr, t_start, t_end) - t_start)
    return np.radians(heading_deg + turned)


def _loop_args(s: dict[str, Any]) -> tuple:
    """The trailing arguments of :func:`_integrate` / :func:`_integrate_many`."""
    return s["drag_d"], s["quadratic"], s["yaw_d"], s["battery"]


def _active(errors):
    """``errors`` unless it is None or ideal (then None: the plain simulator's code paths)."""
    return None if errors is None or errors.is_ideal() else errors


def _drag_coefficients(s: dict[str, Any], e) -> tuple[np.ndarray, np.ndarray]:
    """True quadratic (kg/m) and linear (kg/s) coefficients per body axis of one flight.

    The scenario's eq. 7 drag (quadratic D2 or linear D1 of the SK8) scaled by
    ``e.drag_scale``, a share ``phi = e.drag_linear_fraction`` of it at ``V_ref =
    e.drag_ref_speed`` moved to the other form: quadratic base ``k2 = (1 - phi) c``, ``k1 =
    phi c V_ref``; linear base ``k1 = (1 - phi) c``, ``k2 = phi c / V_ref``.
    """
    c = np.asarray(s["drag_d"], float)
    if e is None:
        return (c, np.zeros(3)) if s["quadratic"] else (np.zeros(3), c)
    c = c * np.asarray(e.drag_scale, float)
    phi, v = np.asarray(e.drag_linear_fraction, float), e.drag_ref_speed
    if s["quadratic"]:
        return (1.0 - phi) * c, phi * c * v
    return phi * c / v, (1.0 - phi) * c


def _true_drag(s: dict[str, Any], errors: list):
    """The ``mixed`` argument of the loops for these flights, or None (every flight's drag
    is eq. 7 as the scenario says and its thrust as commanded): ((k2x, k2y, k2z), (k1x, k1y,
    k1z), f_ref, c_tl, c_ax), each coefficient an (nf,) array."""
    plain = [e is None or e.drag_is_ideal() for e in errors]
    lift = [e is not None and bool(e.translational_lift or e.axial_inflow) for e in errors]
    if all(plain) and not any(lift):
        return None
    if any(plain) and not s["quadratic"]:
        # the linear form's rotor-speed factor would change the plain flights' drag
        raise ValueError("linear drag: give every flight of a batch drag errors, or none")
    k = [_drag_coefficients(s, None if p else e) for p, e in zip(plain, errors, strict=True)]
    k2 = np.stack([a for a, _ in k], -1)  # (3, nf)
    k1 = np.stack([b for _, b in k], -1)
    c_tl = np.array([e.translational_lift if e is not None else 0.0 for e in errors])
    c_ax = np.array([e.axial_inflow if e is not None else 0.0 for e in errors])
    return tuple(k2), tuple(k1), MASS * G, c_tl, c_ax


def _scalar(mixed):
    """``mixed`` of one flight as Python floats (the scalar loop)."""
    if mixed is None:
        return None
    k2, k1, f_ref, c_tl, c_ax = mixed
    return (tuple(float(x[0]) for x in k2), tuple(float(x[0]) for x in k1), f_ref,
            float(c_tl[0]), float(c_ax[0]))  # fmt: skip


def _flight_wind(wind, seed: int, s: dict[str, Any]):
    """The wind one flight meets: the default field of its seed, stepped for a calibration."""
    if wind is None:
        wind = _default_wind(seed, s["duration"])
    if s["calibration"]:
        wind = _SteppedWind(wind, list(s["wind_levels"]), s["t_up"] + s["t_climb"], s["t_land"])
    return wind


def _assemble(
    seed: int, out: np.ndarray, w: np.ndarray, wind, s: dict[str, Any], errors=None
) -> SimResult:
    """Sensors, truth, anemometer and metadata of one integrated flight (``out`` (25, n));
    ``errors`` (an active QuadErrors or None) as for :func:`simulate`."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0]))
    t, dt, duration, imu_hz = s["t"], s["dt"], s["duration"], s["imu_hz"]
    n = t.size
    drag, drag_d, hover_alt = s["drag"], s["drag_d"], s["hover_alt"]
    calibration, wind_levels, imu_noise = s["calibration"], s["wind_levels"], s["imu_noise"]
    origin, utc_epoch = s["origin"], s["utc_epoch"]
    rate = s.get("yaw_rate_deg_s", 0.0)
    hover_pt = np.array([0.0, 0.0, -hover_alt])
    pos, vel, quat = out[0:3], out[3:6], out[6:10].T.copy()
    omega, acc, v_r, f_d, thrust = out[10:13], out[13:16], out[16:19], out[19:22], out[22]
    R = _rotmat(quat)
    roll, pitch, yaw = quat_to_euler(quat)
    volt, current = out[23], out[24]

    # IMU: specific force R^T (a - g e3) of the integrated motion, plus noise and biases
    sf_ned = acc - np.array([0.0, 0.0, G])[:, None]
    sf = np.einsum("nji,jn->in", R, sf_ned)
    if imu_noise:
        gyro_bias = _gauss_markov(rng, n, dt, 300.0, 0.003) + rng.normal(0, 0.002, (3, 1))
        accel_bias = _gauss_markov(rng, n, dt, 300.0, 0.03) + rng.normal(0, 0.03, (3, 1))
        gyro = omega + gyro_bias + rng.normal(0, 0.005, (3, n))
        accel = sf + accel_bias + rng.normal(0, 0.08, (3, n))
    else:
        gyro_bias = accel_bias = np.zeros((3, n))
        gyro, accel = omega.copy(), sf.copy()
    streams: dict[str, dict[str, np.ndarray]] = {}
    streams["imu"] = {
        "t": t,
        **{f"gyro_{a}": gyro[i] for i, a in enumerate("xyz")},
        **{f"accel_{a}": accel[i] for i, a in enumerate("xyz")},
    }
    # GPS 5 Hz
    gi = np.arange(0, n, max(1, int(round(imu_hz / 5.0))))
    lat0, lon0, alt0 = origin
    noisy = pos[:, gi] + rng.normal(0, [[0.15], [0.15], [0.3]], (3, gi.size))
    lat, lon, alt = ned_to_geodetic(noisy[0], noisy[1], noisy[2], lat0, lon0, alt0)
    gv = vel[:, gi] + rng.normal(0, [[0.05], [0.05], [0.08]], (3, gi.size))
    streams["gps"] = {
        "t": t[gi],
        "lat": lat,
        "lon": lon,
        "alt": alt,
        "vel_n": gv[0],
        "vel_e": gv[1],
        "vel_d": gv[2],
        "fix": np.full(gi.size, 3, np.int64),
        "num_sats": np.full(gi.size, 14, np.int64),
        "hdop": np.full(gi.size, 0.7),
    }
    # 10 Hz streams
    si = np.arange(0, n, max(1, int(round(imu_hz / 10.0))))
    mag = np.einsum("nji,j->in", R[si], MAG_NED) + rng.normal(0, 0.003, (3, si.size))
    streams["mag"] = {"t": t[si], **{f"mag_{a}": mag[i] for i, a in enumerate("xyz")}}
    h = -pos[2, si]
    press = 101325.0 * (1.0 - 2.25577e-5 * (alt0 + h)) ** 5.25588
    press = press + rng.normal(0, 2.0, si.size)
    temp = 21.0 - 0.0065 * h
    streams["baro"] = {
        "t": t[si],
        "alt": h + rng.normal(0, 0.1, si.size),
        "pressure": press,
        "temperature": temp,
    }
    att_err = rng.normal(0, np.radians(0.2), (3, si.size))
    streams["attitude"] = {
        "t": t[si],
        "roll": roll[si] + att_err[0],
        "pitch": pitch[si] + att_err[1],
        "yaw": np.mod(yaw[si] + att_err[2], 2 * np.pi),
    }
    # motors: per-motor thrust from the mixer (torque = J dw/dt + w x J w), then eq. 34
    # inverted with that differential, so the four logged PWM reproduce the total thrust
    wdot = np.gradient(omega, dt, axis=1)
    jw = INERTIA[:, None] * omega
    tau = INERTIA[:, None] * wdot + np.cross(omega, jw, axis=0)
    per = _mixer_inverse() @ np.vstack([thrust, tau])  # (4, n) N
    if errors is None:
        pwm = _pwm_eq34(thrust, per, volt)
    else:
        pwm = _pwm_true(thrust, per, volt, v_r, errors)
    pwm_log = np.round(pwm[:, si])
    streams["motors"] = {
        "t": t[si],
        **{f"pwm_{i + 1}": pwm_log[i] for i in range(4)},
        **{
            f"cmd_{i + 1}": np.clip((pwm_log[i] - PWM_MIN) / (PWM_MAX - PWM_MIN), 0.0, 1.0)
            for i in range(4)
        },
    }
    streams["battery"] = {
        "t": t[si],
        "voltage": volt[si] + rng.normal(0, 0.01, si.size),
        "current": current[si] + rng.normal(0, 0.2, si.size),
    }
    truth = {
        "t": t,
        **{f"pos_{a}": pos[i] for i, a in enumerate("ned")},
        **{f"vel_{a}": vel[i] for i, a in enumerate("ned")},
        **{f"q{a}": quat[:, i] for i, a in enumerate("wxyz")},
        "roll": roll,
        "pitch": pitch,
        "yaw": yaw,
        **{f"omega_{a}": omega[i] for i, a in enumerate("xyz")},
        **{f"gyro_bias_{a}": gyro_bias[i] for i, a in enumerate("xyz")},
        **{f"accel_bias_{a}": accel_bias[i] for i, a in enumerate("xyz")},
        **{f"wind_{a}": w[i] for i, a in enumerate("ned")},
        **{f"v_r_{a}": v_r[i] for i, a in enumerate("xyz")},
        "airspeed": np.linalg.norm(v_r, axis=0),
        "thrust": thrust,
        **{f"drag_{a}": f_d[i] for i, a in enumerate("xyz")},
        "voltage": volt,
    }
    # anemometer: TriSonica on a mast at the hover point, 5 Hz, host clock +0.8 s
    ai = np.arange(0, n, max(1, int(round(imu_hz / 5.0))))
    if errors is None:
        mast_pt = hover_pt
        wa = np.asarray(wind.advected(t[ai], hover_pt), dtype=np.float64)
        wa = wa + rng.normal(0, 0.05, wa.shape)
    else:
        mast_pt, wa = _mast_anemometer(wind, t[ai], hover_pt, errors, seed)
        # the simulator's own white draw, scaled to the profile's noise
        wa = wa + rng.normal(0, 0.05, wa.shape) * (errors.anemometer_noise / 0.05)
    anemometer = {
        "kind": "trisonica",
        "t": utc_epoch + t[ai],  # true UTC; the capture's stamps add clock_offset
        "clock_offset": TRISONICA_CLOCK_OFFSET,
        "mount": "mast",
        "point_ned": mast_pt.tolist(),
        "u": -wa[0],  # otsm: +U from north, +V from east, +W up
        "v": -wa[1],
        "w": -wa[2],
        "temperature": 21.0 - 0.0065 * hover_alt + 0.3 * np.sin(t[ai] / 30.0),
        "humidity": np.full(ai.size, 55.0),
        "pressure": 101325.0 * (1.0 - 2.25577e-5 * (alt0 + hover_alt)) ** 5.25588
        + np.zeros(ai.size),
    }
    params = {
        "MOT_PWM_MIN": PWM_MIN,
        "MOT_PWM_MAX": PWM_MAX,
        "MOT_SPIN_MIN": 0.15,
        "MOT_BAT_VOLT_MAX": 25.2,
        "MOT_BAT_VOLT_MIN": 19.8,
        "FRAME_CLASS": 1,
        "FRAME_TYPE": 1,
        **{f"SERVO{i}_FUNCTION": 32 + i for i in range(1, 5)},
        "INS_GYRO_FILTER": 20,
    }
    meta: dict[str, Any] = {
        "vehicle_type": "multirotor",
        "origin": {"lat": float(lat0), "lon": float(lon0), "alt": float(alt0)},
        "utc_epoch": utc_epoch,
        "seed": seed,
        "mass": MASS,
        "drag_model": drag,
        "drag_coefficients": list(drag_d),
        "thrust_model": {"coefficients": list(THRUST_COEFFS), **THRUST_NORM},
        "anemometer_clock_offset": TRISONICA_CLOCK_OFFSET,
        "hover_alt": hover_alt,
        "calibration": calibration,
        "firmware": FIRMWARE,
        "description": (
            f"quad-hover: SK8-like quadcopter ({MASS} kg), {duration:.0f} s, hover at "
            f"{hover_alt:g} m, {drag} drag, eq. 34 thrust"
            + (f", calibration wind levels {list(wind_levels)} m/s" if calibration else "")
            + (f", turning at {rate:g} deg/s through the hover" if rate else "")
        ),
    }
    if calibration:
        meta["wind_levels"] = list(wind_levels)
    if rate:
        meta["yaw_rate_deg_s"] = rate
    result = SimResult("quad-hover", streams, truth, params, anemometer, meta)
    if errors is not None:
        from windcli.sim import errors as _errors

        k2, k1 = _drag_coefficients(s, errors)
        meta["true_drag"] = {
            "quadratic": [round(float(x), 6) for x in k2],  # kg/m
            "linear_at_hover_rotor_speed": [round(float(x), 6) for x in k1],  # kg/s
        }
        meta["thrust_truth"] = (
            "eq. 34" if errors.esc_expo is None else "ESC curve (see windcli.sim.errors)"
        ) + (" x airspeed factor" if errors.translational_lift or errors.axial_inflow else "")
        meta["description"] += " (true vehicle: sensor-error profile " + errors.profile + ")"
        _errors.apply_quad(result, errors, seed, "calibration" if calibration else "hover")
    return result


def _pwm_eq34(thrust, per, volt):
    """The four PWM (4, n) whose eq. 34 thrust is ``thrust`` with the per-motor split ``per``.

    Eq. 34 is inverted with the differential of the mixer (it changes sum p_i^2)."""
    vnorm = (volt - THRUST_NORM["volt_mean"]) / THRUST_NORM["volt_std"]
    pm0 = (pwm_for_thrust(thrust, volt).mean(axis=0) - THRUST_NORM["pwm_mean"]) / THRUST_NORM[
        "pwm_std"
    ]
    slope = np.maximum(
        -THRUST_COEFFS[1] + 2 * THRUST_COEFFS[3] * pm0 + THRUST_COEFFS[4] * vnorm, 0.5
    )
    delta = (per - thrust / 4.0) / slope  # normalised PWM differential, zero-sum
    delta -= delta.mean(axis=0)
    pwm = pwm_for_thrust(thrust, volt, delta)
    pwm = np.clip(pwm, PWM_MIN, PWM_MAX)
    pwm[:, thrust <= 0.0] = PWM_MIN
    return pwm


def airspeed_thrust_factor(v_r, translational_lift, axial_inflow):
    """Thrust at a rotor speed over the static thrust at that speed, (n,).

    ``(1 + c_tl v_h^2 / (v_h^2 + v_i^2)) (1 + c_ax v_r,z / v_i)`` with ``v_h`` the in-plane
    and ``v_r,z`` the body-z air-relative speed, ``v_i`` = :data:`VI_HOVER` the induced
    velocity at hover; clipped to 0.5-2 (see :class:`windcli.sim.errors.QuadErrors`). The
    same expression as in the loops (:func:`_integrate`).
    """
    v_r = np.asarray(v_r, dtype=np.float64)
    vh2 = v_r[0] * v_r[0] + v_r[1] * v_r[1]
    vi, vi2 = VI_HOVER, VI_HOVER * VI_HOVER
    f = (1.0 + translational_lift * vh2 / (vh2 + vi2)) * (1.0 + axial_inflow * v_r[2] / vi)
    return np.clip(f, 0.5, 2.0)


def esc_thrust(pwm, voltage, e):
    """The true static rotor thrust (N, total) of four PWM (4, n) under an ESC curve ``e``.

    ``T_i = (1 + g_i) T_max / 4 (V / 23.85)^beta ((1 - x) u_i + x u_i^2)``,
    ``u_i = (PWM_i - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN)`` (QuadErrors).
    """
    x = e.esc_expo
    uh = e.hover_throttle
    t_max = MASS * G / ((1.0 - x) * uh + x * uh * uh)
    u = np.clip((np.asarray(pwm, dtype=np.float64) - PWM_MIN) / (PWM_MAX - PWM_MIN), 0.0, 1.0)
    g = 1.0 + np.asarray(e.motor_gain, dtype=np.float64)[:, None]
    vf = (np.asarray(voltage, dtype=np.float64) / THRUST_NORM["volt_mean"]) ** e.esc_volt_exponent
    return (g * t_max / 4.0 * vf * ((1.0 - x) * u + x * u * u)).sum(axis=0)


def _pwm_true(thrust, per, volt, v_r, e):
    """The four PWM (4, n) that give the true thrust under the profile ``e``: the rotors'
    static thrust is the thrust over :func:`airspeed_thrust_factor`, mapped to PWM through
    eq. 34 (``e.esc_expo`` None) or the ESC curve of :func:`esc_thrust` (per motor)."""
    lift = airspeed_thrust_factor(v_r, e.translational_lift, e.axial_inflow)
    static, per_s = thrust / lift, per / lift
    if e.esc_expo is None:
        return _pwm_eq34(static, per_s, volt)
    x, uh = e.esc_expo, e.hover_throttle
    t_max = MASS * G / ((1.0 - x) * uh + x * uh * uh)
    g = 1.0 + np.asarray(e.motor_gain, dtype=np.float64)[:, None]
    vf = (volt / THRUST_NORM["volt_mean"]) ** e.esc_volt_exponent
    y = np.clip(per_s / (g * t_max / 4.0 * vf), 0.0, None)
    u = y if x == 0 else (-(1.0 - x) + np.sqrt((1.0 - x) ** 2 + 4.0 * x * y)) / (2.0 * x)
    pwm = np.clip(PWM_MIN + u * (PWM_MAX - PWM_MIN), PWM_MIN, PWM_MAX)
    pwm[:, thrust <= 0.0] = PWM_MIN
    return pwm


def mast_point(hover_pt, distance: float, bearing_deg: float) -> np.ndarray:
    """The mast's position (NED, m): ``distance`` from the hover point at ``bearing_deg``
    (clockwise from north), at the hover height."""
    b = math.radians(bearing_deg)
    return np.asarray(hover_pt, dtype=np.float64) + distance * np.array(
        [math.cos(b), math.sin(b), 0.0]
    )


def _mast_anemometer(wind, t, hover_pt, e, seed: int):
    """(mast position, (3, n) wind the mast instrument sees before its noise).

    The wind field sampled at the mast (the along-wind offset becomes the frozen field's time
    shift), the turbulence partly decorrelated by the cross-wind offset ``d_lat``: ``w = m +
    rho u_mast + sqrt(1 - rho^2) u_indep`` with ``rho = exp(-d_lat / L)``, ``u_indep`` an
    independent field of the same spectrum (only when the wind is a WindField, else rho = 1),
    then rotated by the N-mark alignment error.
    """
    p = mast_point(hover_pt, e.mast_distance, e.mast_bearing_deg)
    wa = np.asarray(wind.advected(t, p), dtype=np.float64)
    field = _base_field(wind)
    if field is not None and field.turbulent and e.mast_distance > 0:
        m = np.asarray(field.mean[:2], dtype=np.float64)
        sp = float(np.linalg.norm(m))
        off = p[:2] - np.asarray(hover_pt, dtype=np.float64)[:2]
        lat = abs(float(m[0] * off[1] - m[1] * off[0])) / sp if sp > 0 else float(np.hypot(*off))
        rho = math.exp(-lat / float(np.min(field.length)))
        if rho < 1.0:
            from windcli.sim.wind import WindField

            ind = WindField(
                mean=field.mean,
                sigma=field.sigma,
                length=field.length,
                model=field.model,
                seed=np.random.SeedSequence([int(seed), 0xA7E]),
                extent=field.extent,
            )
            mean = _mean_wind(wind, t)
            u_ind = ind.advected(t, p) - ind.mean_wind(t)
            wa = mean + rho * (wa - mean) + math.sqrt(1.0 - rho * rho) * u_ind
    if e.anemometer_heading_deg:
        c, s_ = (
            math.cos(math.radians(e.anemometer_heading_deg)),
            math.sin(math.radians(e.anemometer_heading_deg)),
        )
        wa = np.stack([c * wa[0] + s_ * wa[1], -s_ * wa[0] + c * wa[1], wa[2]])
    return p, wa
