"""The full-state quadrotor model of paper 001 and the one filter loop ``iekf`` and ``ekf`` run.

Both filters estimate ``X = (x, v_r, R, d, b_w, b_a)``: NED position, air-relative velocity in
body axes (FRD), attitude (Hamilton quaternion, scalar first, body -> NED, kept unit), wind
``d`` (``C = I``, ``A`` from the config, default 0), gyro and accelerometer biases (body).
They share the model, the measurements, the noise levels and this loop; they differ only in
the definition of the error (``MODE_INVARIANT``: eq. 25, see :mod:`windcli.filters.iekf`;
``MODE_MULTIPLICATIVE``: conventional additive errors with a body-frame multiplicative
attitude error, see :mod:`windcli.filters.ekf`), hence in the Jacobians, the frame of the
innovations and noises, and the retraction. ``mode`` is a parameter of the kernel
(``params[P_MODE]``), so the two filters are one compiled loop.

Model (eq. 3 with windcli's drag sign, ``f_d = d0 - D1 v_r - D2 |v_r| v_r`` opposing ``v_r``;
``omega = gyro - b_w``)::

    x_dot   = R v_r + d
    v_r_dot = v_r x omega + R^T (g e3 - A d) + (-f_c e3 + f_d(v_r)) / m
    R_dot   = R S(omega),  d_dot = A d,  b_w_dot = b_a_dot = 0

The ``- R^T A d`` term is the ``R^T v_w_dot`` of eq. 1 that eq. 3 drops; it vanishes at the
default ``A = 0`` and keeps the invariance (it transforms like ``R^T g``).

Measurements: ``gps_pos`` ``y = x``; ``accel`` ``y = (-f_c e3 + f_d(v_r)) / m + b_a``
(eq. 5); ``mag`` the unit field direction ``y = R^T b``. Inputs: gyro and the model thrust
``f_c`` (polynomial eq. 34 from motor PWM and battery voltage, or the projection eqs. 31-33
from the logged attitude).

Optional drag and thrust scales ``s_d``, ``s_t`` (``f_d = d0 + s_d g(v_r)``, thrust
``s_t f_c``; random walks, off by default: :class:`Config`) enter every force above.

Error state order (both modes): ``(dx, dv, th, dd, dbw, dba, ds_d, ds_t)`` (20).
Propagation: one Euler step of the state per input interval (sub-stepped to ``max_step``),
exact rotation over the step, ``P <- Phi P Phi^T + Q dt`` with ``Phi = I + F dt``;
Joseph-form update, chi-square gate, NIS recorded. With frozen biases (the default at hover,
Section III-C) and no scales only the first 12 error components carry covariance and the
loop works on that block.

Speed: no heap allocation per event. The structural non-zeros of ``F`` are found once (at a
generic state) and ``Phi P Phi^T`` runs over them only; the Joseph update is formed from
``P H^T`` and the gain without any ``ne x ne`` product::

    P+ = P + (K R - Y) K^T - K (P H^T)^T,   Y = P H^T - K (H P H^T)

which is ``(I - K H) P (I - K H)^T + K R K^T`` expanded (no optimal-gain shortcut), computed
on the upper triangle and mirrored.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from windcli.filters.common import (
    P_A,
    P_D0,
    P_D1,
    P_D2,
    P_G,
    P_MASS,
    _interp,
    apply_preset,
    fill_model_params,
    finite,
    gate_threshold,
    gps_ned,
    inv3,
    joseph3,
    kernel_outputs,
    propagate_sparse,
    quat_mul_exp,
    quat_rot,
    quat_rot_into,
    skew_into,
    sparse_pattern,
    thrust_input,
)
from windcli.filters.runner import FilterError, Prepared
from windcli.geometry import (  # noqa: F401 (rotvec helpers re-exported for the tests)
    angle_span_deg,
    rotmat_to_quat,
    rotmat_to_rotvec,
    rotvec_to_rotmat,
    skew,
)
from windcli.models.thrust import G, PolynomialThrust  # noqa: F401 (G: the model's gravity)

MODE_INVARIANT, MODE_MULTIPLICATIVE = 0, 1

#: why ``wind_d`` is marked unreliable (``attrs["vertical"]``; ``compare`` says so beside its
#: figures) when the thrust's uncertainty is not carried (``thrust_scale_std = 0``, the paper
#: preset): the vertical air-relative velocity is found from the thrust model and the
#: vertical drag, whose slope at hover is small, so a 1 % thrust error is ~0.3 m/s of vertical
#: wind, and nothing at hover separates the two. With the realistic preset's 3 % consider
#: thrust scale the std covers it (held-out seeds 1000-1049, benchmarks/quad_campaign.py:
#: vertical NEES 0.77 realistic, 1.71 ideal; the paper preset 10.9 and 15.2)
VERTICAL_NOTE = (
    "the vertical wind is not a measurement here: it rests on the thrust model, whose error "
    "it cannot tell from a vertical wind at hover, and this filter's std leaves that error "
    "out (thrust_scale_std = 0; vertical NEES 11-15 on simulated hovers); the default "
    "model = realistic carries it"
)

NEEDS = ("imu", "gps", "mag")
INPUTS = ("gyro", "thrust")
MEASUREMENTS = ("gps_pos", "accel", "mag")
MEAS_DIMS = (3, 3, 3)
STATES = (
    ("pos_n", "pos_e", "pos_d", "vr_x", "vr_y", "vr_z", "roll", "pitch", "yaw")
    + ("wind_n", "wind_e", "wind_d", "gyro_bias_x", "gyro_bias_y", "gyro_bias_z")
    + ("accel_bias_x", "accel_bias_y", "accel_bias_z", "drag_scale", "thrust_scale")
)
STATE_UNITS = (
    ("m",) * 3
    + ("m/s",) * 3
    + ("rad",) * 3
    + ("m/s",) * 3
    + ("rad/s",) * 3
    + ("m/s^2",) * 3
    + ("1", "1")
)
NX = 21  # internal state: x, v_r, q (4), d, b_w, b_a, drag scale, thrust scale
NE = 20  # error state

P_QPOS, P_QVEL, P_QGYRO, P_QWIND, P_QBW, P_QBA = 32, 33, 34, 35, 36, 37
P_RPOS, P_RACC, P_RMAG = 38, 41, 44
P_GATE, P_B, P_MAXSTEP, P_MODE, P_WIND_IN_VR, P_GATE_RECOVER = 47, 50, 53, 54, 55, 56
P_GATE_START, P_QDS, P_QTS, P_XSTART = 57, 58, 59, 60
P_CONSIDER = 61  # 8 flags: error states 12-19 kept as consider states (no gain)
N_PARAMS = 69
#: the groups of Config.consider and their error columns
CONSIDER_GROUPS = {
    "gyro_bias": (12, 13, 14),
    "accel_bias": (15, 16, 17),
    "drag_scale": (18,),
    "thrust_scale": (19,),
}


@dataclass
class Config:
    """IEKF / EKF settings. P0 as paper 001 Section IV-E (1^2 on position, velocity, wind);
    the noise levels are windcli's (the paper gives none), chosen on simulated hovers (7 m/s
    with 1 m/s von Karman turbulence): q_vel 0.05 and q_wind ~2 minimise the wind RMSE on 8
    hovers (0.27/0.36 m/s north/east; the first guess 0.3/0.3 gave 0.58/0.52), and q_wind 1.5
    puts the time-averaged NEES of both wind components inside the 95 % band of the 50-run
    campaign at the same RMSE (``benchmarks/quad_campaign.py``, Table VI: 0.76 / 0.76 for the
    band 0.65-1.43). The wind random walk stands in for the turbulence, hence its size.
    ``accel_std`` is 3-4x the accelerometer's white residual on truth (0.08 m/s^2): the model
    error (thrust from 10 Hz PWM) is coloured, and a smaller value makes the filter
    overconfident (NEES 4.8 at 0.15).

    Attributes
    ----------
    q_pos : float
        Position process noise, m/sqrt(s).
    q_vel : float
        Force-model error (thrust, drag, turbulence) on v_r, m/s^2/sqrt(s).
    q_gyro : float
        Gyro white noise, rad/s/sqrt(Hz) -> rad/sqrt(s).
    q_wind : float
        Wind random walk, m/s/sqrt(s).
    wind_noise_in_vr : bool
        The wind's random walk also moves v_r (``v_r = R^T (v - d)``: a gust changes the
        air-relative velocity at once, the ground velocity only through the forces), i.e.
        the ``-R^T d_dot`` of eq. 1 kept in the noise. Eq. 3 drops it (paper's filter:
        False); True lets the accelerometer see a wind change directly.
    q_gyro_bias, q_accel_bias : float
        Bias random walks (used only when the biases are estimated).
    gps_pos_std : tuple
        GPS position noise N, E, D, m.
    accel_std : tuple
        Accelerometer measurement noise incl. model error, body x, y, z, m/s^2.
    mag_std : float
        Noise of the unit field direction (rad).
    accel_every : int
        Use every n-th IMU sample as an accelerometer measurement (1 = the IMU rate).
    use_mag : bool
        Update on the magnetometer.
    mag_reference : tuple or None
        NED field (any units, only the direction is used); None = first mag sample rotated by
        the initial attitude.
    model : str
        ``"realistic"`` (default) or ``"paper"``: fills every setting left at None
        (:data:`QUAD_PRESETS`).
    freeze_biases : bool
        Keep the biases at ``gyro_bias``/``accel_bias`` (no covariance); True in the paper
        preset (hover), False in the realistic one.
    gyro_bias, accel_bias : tuple
        Initial (or frozen) biases, body.
    p0_std : tuple
        Initial std of position, v_r, attitude (rad), wind, gyro bias, accel bias.
    wind0 : tuple
        Initial wind (N, E, D), m/s.
    A : tuple
        Wind dynamics matrix (3x3 row-major, 1/s).
    gate_probability : float
        Reject an update whose NIS exceeds the chi-square(3) quantile of ``1 - p`` (0: no gate).
    gate_start : float
        No gate in the first seconds of the run (s): the initial state is drawn far from the
        truth (wind and v_r about 0, Section IV-E) and its first innovations are large by
        design; gating them slows the convergence (on the campaign's Section IV-E draws,
        IEKF north/east RMSE over the first 10 s 1.2/2.0 m/s ungated vs 2.8/5.8 gated).
    gate_recover : float
        After this many seconds of uninterrupted rejections of one kind (and at least 3 of
        them), apply the next one of that kind ungated (0: never). A filter started far from
        the truth (paper 001 Section IV-E draws the wind and v_r about 0) otherwise locks
        itself out of the GPS and is lost for good; a short glitch is still rejected.
    max_step : float
        Longest propagation step, s.
    drag_scale_std, thrust_scale_std : float
        Prior std of the drag scale ``s_d`` (``f_d = d0 + s_d g(v_r)``, g the calibrated
        velocity drag) and of the thrust scale ``s_t`` (thrust ``s_t f_c``), both starting
        at 1; 0 (default) keeps them at 1 without covariance (the paper's model). Their
        error columns: ``F[dv, s_d] = T g / m``, ``F[dv, s_t] = -f_c T e3 / m`` and the same
        in the accelerometer's H (T = R_hat for the invariant errors, I otherwise).
        Not on by default: at hover they are observable only through the vehicle's own
        motion, and on simulated hovers whose true drag IS the calibrated one the drag
        scale still settles at 1.6-2.0 (seed 0, std 0.06): the linearised model's errors,
        not the drag, move it (see the note in benchmarks/quad_campaign.py).
    q_drag_scale, q_thrust_scale : float
        Their random walks, 1/sqrt(s).
    consider : tuple of str
        Groups among ``gyro_bias``, ``accel_bias``, ``drag_scale``, ``thrust_scale`` kept as
        consider states (Schmidt-Kalman): never updated (zero gain; the Joseph form keeps the
        covariance exact for that gain), but their P0 and random walk carried with their
        cross-covariances, so the wind's std includes what an unknown bias or scale of that
        size does to it. For parameters the hover cannot observe: estimated, they follow the
        model's other errors instead (see ``drag_scale_std``).
    accel_bias_yaw_span : float
        Estimate the accelerometer bias, instead of keeping it a consider state, on a flight
        whose heading spans at least this many degrees while airborne (0: never; only when
        ``consider`` lists ``accel_bias``). A vehicle that turns sees its body-fixed bias and
        the earth-fixed wind in different axes, so the bias becomes observable; at one
        heading it is not (it and the wind shift the specific force alike). On realistic
        simulated hovers (tuning seeds 0-15, the calibration hover turning at 1 deg/s):
        estimated at 6 deg/s, IEKF north / east 0.435 / 0.384 m/s against 0.539 / 0.405
        considered; estimated at one heading 0.514 / 0.557 against 0.604 / 0.375.
    drag_offset : str
        How the calibration's drag offset ``d0`` (eq. 7) is read. ``force``: a body-fixed
        force, in the dynamics and the accelerometer alike (paper 001). ``accel``: the
        accelerometer's offset, which it is on a hovering vehicle (a constant body force
        would be flown out by the position controller and seen as tilt): the bias state
        starts at ``d0 / m``, the dynamics get none. ``auto`` (the realistic preset; the paper's
        is ``force``): ``accel`` when the
        calibration hover turned through 180 deg or more (``[validation] heading_span_deg``),
        where ``d0`` is the body-fixed offset alone; at one heading it also holds the
        anemometer's north-mark error along the wind, and ``force`` does better. On realistic
        simulated turning hovers (tuning seeds 16-47, ``--yaw-sweep 1,6``), IEKF north / east
        0.479 / 0.389 m/s with ``force``, 0.240 / 0.292 with ``accel``; at one heading after
        a one-heading calibration (ideal vehicles, seeds 16-47) 0.264 / 0.204 against
        0.313 / 0.202.
    extra_states_start : float
        The biases and scales carry no covariance for the first seconds of the run (s);
        then they get their P0 variance. They are nearly unobservable at hover, and the
        transient of a filter started far from the truth (paper 001 Section IV-E) would
        otherwise park its errors in them for good (an accelerometer bias of 0.08 m/s^2
        after 10 s on an ideal hover whose true bias is 0).
    """

    q_pos: float = 0.02
    q_vel: float = 0.05
    q_gyro: float = 0.005
    q_wind: float = 1.5
    wind_noise_in_vr: bool = True
    q_gyro_bias: float | None = None
    q_accel_bias: float | None = None
    gps_pos_std: tuple[float, float, float] = (0.15, 0.15, 0.3)
    accel_std: tuple[float, float, float] = (0.3, 0.3, 0.3)
    mag_std: float = 0.01
    accel_every: int = 1
    use_mag: bool = True
    mag_reference: tuple[float, float, float] | None = None
    freeze_biases: bool | None = None
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    p0_std: tuple[float, ...] | None = None
    wind0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    A: tuple[float, ...] = (0.0,) * 9
    gate_probability: float = 1e-6
    gate_start: float = 10.0
    gate_recover: float = 1.0
    max_step: float = 0.05
    drag_scale_std: float | None = None
    extra_states_start: float = 10.0
    consider: tuple[str, ...] | None = None
    accel_bias_yaw_span: float = 180.0
    drag_offset: str | None = None
    thrust_scale_std: float | None = None
    q_drag_scale: float = 0.0
    q_thrust_scale: float = 0.0
    model: str = "realistic"

    def __post_init__(self):
        apply_preset(self, QUAD_PRESETS)


#: ``model = "paper"``: paper 001's filter (biases frozen at the config values, Section
#: III-C; the calibrated drag and thrust taken as exact). ``model = "realistic"``
#: (default): the gyro bias estimated (observable through the magnetometer and the
#: dynamics); the accelerometer bias and the drag and thrust scales as consider states
#: (:attr:`Config.consider`: not estimated, as the hover cannot observe them, but their
#: uncertainty carried into the wind's std). Their sizes: a MEMS accelerometer's
#: power-up-to-power-up bias and its drift plus the d0 error of a calibration whose
#: anemometer heading is 2 deg off (0.06 m/s^2 per axis at 7 m/s, calibrate's
#: ``accel_bias_sensitivity``): 0.09 m/s^2; drag 5 % (the calibrated form at another wind
#: speed); thrust 3 % (the airspeed-dependent thrust of translational lift at 7 m/s, which
#: eq. 34 fitted at hover cannot follow). Chosen on tuning seeds 0-63 of the realistic quad
#: profile; held-out seeds 1000-1049 (benchmarks/quad_campaign.py): north / east RMSE 0.625 /
#: 0.401 m/s, NEES 1.36 / 0.76, vertical NEES 0.77 (the paper preset 0.637 / 0.378, NEES
#: 3.42 / 1.53, vertical 10.9); ideal vehicles 0.249 / 0.178, NEES 0.25 (conservative).
#: On turning hovers (``--yaw-sweep 1,6``; the bias then estimated, :attr:`Config.
#: accel_bias_yaw_span`; the calibration's d0 read as the accelerometer's offset,
#: :attr:`Config.drag_offset`) the same seeds give 0.266 / 0.291, NEES 0.52 / 0.64.
QUAD_PRESETS: dict[str, dict] = {
    "paper": {
        "freeze_biases": True, "p0_std": (1.0, 1.0, 0.05, 1.0, 0.01, 0.1),
        "q_gyro_bias": 1e-4, "q_accel_bias": 1e-3, "consider": (),
        "drag_scale_std": 0.0, "thrust_scale_std": 0.0, "drag_offset": "force",
    },
    "realistic": {
        "freeze_biases": False, "p0_std": (1.0, 1.0, 0.05, 1.0, 0.003, 0.09),
        "q_gyro_bias": 1e-4, "q_accel_bias": 2e-3,
        "consider": ("accel_bias", "drag_scale", "thrust_scale"),
        "drag_scale_std": 0.05, "thrust_scale_std": 0.03, "drag_offset": "auto",
    },
}  # fmt: skip


def needs(calibration) -> tuple[str, ...]:
    """imu, gps, mag; motors + battery for the polynomial thrust, attitude for the projection."""
    if isinstance(calibration.thrust, PolynomialThrust):
        return NEEDS + ("motors", "battery")
    return NEEDS + ("attitude",)


# ----------------------------------------------------------------------------- numpy helpers
def _triad(acc, mag) -> np.ndarray:
    """Body->NED rotation from a specific force (~ -g R^T e3) and a field direction."""
    down = -np.asarray(acc, dtype=np.float64)
    down /= np.linalg.norm(down)
    m = np.asarray(mag, dtype=np.float64)
    east = np.cross(down, m)
    east /= np.linalg.norm(east)
    north = np.cross(east, down)
    return np.stack([north, east, down])  # rows: N, E, D in body axes -> R (body -> NED)


# ----------------------------------------------------------------------------- prepare
def heading_span(yaw, thrust) -> float:
    """Degrees the heading covers while airborne: the range of the unwrapped ``yaw`` (rad)
    over the samples whose thrust is over half its 90th percentile (on the ground the
    motors idle or stop); 0 without an attitude."""
    if yaw is None or len(yaw) == 0:
        return 0.0
    y = np.asarray(yaw, dtype=np.float64)
    f = np.asarray(thrust, dtype=np.float64)
    fly = np.isfinite(y) & np.isfinite(f)
    if fly.any():
        fly &= f > 0.5 * np.percentile(f[fly], 90)
    return angle_span_deg(y[fly], unwrap=False)  # yaw unwrapped over the whole log


def _bias_estimated(config: Config, span: float) -> bool:
    """Whether :attr:`Config.accel_bias_yaw_span` takes the accelerometer bias out of the
    consider states on a flight whose heading spans ``span`` deg."""
    s = config.accel_bias_yaw_span
    return "accel_bias" in config.consider and s > 0 and span >= s


def offset_is_accel(config: Config, calibration) -> bool:
    """Whether the calibration's drag offset ``d0`` is read as the accelerometer's offset
    (:attr:`Config.drag_offset`): the bias state starts at ``d0 / m`` and the dynamics get
    no such force. ``auto``: when the calibration hover turned through
    :data:`windcli.calibrate.HEADING_SPAN` deg or more (its ``heading_span_deg``)."""
    mode = config.drag_offset
    if mode == "auto":
        from windcli.calibrate import HEADING_SPAN

        span = (getattr(calibration, "validation", None) or {}).get("heading_span_deg")
        return span is not None and span >= HEADING_SPAN
    if mode not in ("accel", "force"):
        raise FilterError(f"drag_offset must be auto, accel or force, not {mode!r}")
    return mode == "accel"


def effective_config(config: Config, info: dict) -> Config:
    """``config`` with the accelerometer bias estimated where :func:`_bias_estimated`."""
    if not _bias_estimated(config, info.get("heading_span_deg", 0.0)):
        return config
    keep = tuple(g for g in config.consider if g != "accel_bias")
    return dataclasses.replace(config, consider=keep)


def params_array(calibration, config: Config, b_ref=(0.0, 0.0, 1.0), mode=MODE_INVARIANT):
    p = np.zeros(N_PARAMS)
    fill_model_params(p, calibration, config.A)
    if offset_is_accel(config, calibration):  # d0 read as the accelerometer's offset
        p[P_D0 : P_D0 + 3] = 0.0
    p[P_QPOS], p[P_QVEL], p[P_QGYRO], p[P_QWIND] = (
        config.q_pos,
        config.q_vel,
        config.q_gyro,
        config.q_wind,
    )
    if not config.freeze_biases:
        p[P_QBW], p[P_QBA] = config.q_gyro_bias, config.q_accel_bias
    p[P_QDS], p[P_QTS] = config.q_drag_scale, config.q_thrust_scale
    p[P_RPOS : P_RPOS + 3] = config.gps_pos_std
    p[P_RACC : P_RACC + 3] = config.accel_std
    p[P_RMAG : P_RMAG + 3] = config.mag_std
    p[P_GATE : P_GATE + 3] = gate_threshold(config.gate_probability)
    b = np.asarray(b_ref, dtype=np.float64)
    p[P_B : P_B + 3] = b / np.linalg.norm(b)
    p[P_MAXSTEP] = config.max_step
    p[P_MODE] = mode
    p[P_WIND_IN_VR] = 1.0 if config.wind_noise_in_vr else 0.0
    p[P_GATE_RECOVER] = config.gate_recover
    p[P_GATE_START] = config.gate_start
    p[P_XSTART] = config.extra_states_start
    for group in config.consider:
        if group not in CONSIDER_GROUPS:
            raise ValueError(
                f"consider: unknown state group {group!r}; known: {', '.join(CONSIDER_GROUPS)}"
            )
        for c in CONSIDER_GROUPS[group]:
            p[P_CONSIDER + c - 12] = 1.0
    return p


def prepare(flight, calibration, config: Config, mode: int) -> Prepared:
    """Gyro + model thrust at the IMU times; GPS, accel, mag measurements; x0, P0, params."""
    imu = flight["imu"]
    t = np.asarray(imu.t, dtype=np.float64)
    gyro = np.stack([imu[f"gyro_{a}"] for a in "xyz"], -1).astype(np.float64)
    acc = np.stack([imu[f"accel_{a}"] for a in "xyz"], -1).astype(np.float64)
    roll = pitch = yaw = None
    if "attitude" in flight:
        att = flight["attitude"]
        roll, pitch = _interp(att.t, att["roll"], t), _interp(att.t, att["pitch"], t)
        yaw = _interp(att.t, np.unwrap(np.asarray(att["yaw"], dtype=np.float64)), t)
    elif not isinstance(calibration.thrust, PolynomialThrust):
        raise FilterError("projection thrust needs the attitude stream (roll, pitch)")
    fc = thrust_input(flight, calibration, t, roll, pitch)
    ok = np.all(np.isfinite(gyro), axis=1) & np.isfinite(fc)
    dropped = {"input": int(np.count_nonzero(~ok))}
    t, gyro, fc, acc = t[ok], gyro[ok], fc[ok], acc[ok]
    if roll is not None:
        roll, pitch, yaw = roll[ok], pitch[ok], yaw[ok]
    meas = {}
    tg, pos = gps_ned(flight)
    mp = np.column_stack([tg, pos])
    okm = np.all(np.isfinite(mp), axis=1)
    dropped["gps_pos"] = int(np.count_nonzero(~okm))
    meas["gps_pos"] = mp[okm]
    ma = np.column_stack([t, acc])[:: max(1, int(config.accel_every))]
    okm = np.all(np.isfinite(ma), axis=1)
    dropped["accel"] = int(np.count_nonzero(~okm))
    meas["accel"] = ma[okm]
    mg = flight["mag"]
    mm = np.column_stack([mg.t] + [mg[f"mag_{a}"] for a in "xyz"]).astype(np.float64)
    okm = np.all(np.isfinite(mm), axis=1) & (np.linalg.norm(mm[:, 1:], axis=1) > 0)
    dropped["mag"] = int(np.count_nonzero(~okm))
    mm = mm[okm]
    if len(mm) == 0:
        raise FilterError("the mag stream has no finite sample")
    mm[:, 1:] /= np.linalg.norm(mm[:, 1:], axis=1, keepdims=True)
    if config.use_mag:
        meas["mag"] = mm
    gps = flight["gps"]
    span = heading_span(yaw, fc)
    attrs = {"vertical": "unreliable", "vertical_note": VERTICAL_NOTE}
    attrs = attrs if not config.thrust_scale_std else {}
    if _bias_estimated(config, span):
        attrs["accel_bias"] = f"estimated: the heading spans {span:.0f} deg airborne"
    info = {
        "dropped": dropped,
        "derived": {"thrust": fc},
        "imu_acc": np.column_stack([t, acc]),
        "mag_dir": mm,
        "att": None if roll is None else np.column_stack([t, roll, pitch, yaw]),
        "gps_v": np.column_stack([gps.t] + [gps[f"vel_{a}"] for a in "ned"]).astype(np.float64)
        if all(f"vel_{a}" in gps for a in "ned")
        else None,
        "mode": int(mode),
        "attrs": attrs,
        "heading_span_deg": span,
    }
    prep = Prepared(
        {"t": t, "gyro": gyro, "thrust": fc}, meas, np.zeros(NX), np.eye(NE), np.zeros(N_PARAMS)
    )
    prep.info = info
    prep.info["calibration"], prep.info["config"] = calibration, config
    prep.x0 = initial_state(prep, float(t[0]), config)
    return prep


def _interp_rows(a, t0):
    return np.array([np.interp(t0, a[:, 0], a[:, 1 + j]) for j in range(a.shape[1] - 1)])


def _mag_reference(att, mag_dir) -> np.ndarray:
    """The NED field direction: the mean over the log of the logged attitude applied to the
    unit field samples. One sample would do in principle, but its noise is all heading: on the
    sample hover a single sample was 2.5 deg off in declination, and the filter held that
    heading (and the wind direction) 2.6 deg off for the whole flight."""
    from windcli.geometry import euler_to_rotmat

    t = mag_dir[:, 0]
    ok = (t >= att[0, 0]) & (t <= att[-1, 0])
    if not ok.any():
        ok = np.ones(len(t), bool)
    t = t[ok]
    R = euler_to_rotmat(*(np.interp(t, att[:, 0], att[:, 1 + j]) for j in range(3)))
    b = np.einsum("nij,nj->ni", R, mag_dir[ok, 1:]).mean(axis=0)
    return b / np.linalg.norm(b)


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """x0 at the first event (sets P0 and params too): GPS position and velocity, attitude from
    the attitude stream (else accel + mag TRIAD), v_r = R^T (v - wind0), the mag reference
    (:func:`_mag_reference` with an attitude stream, else the first sample rotated by x0).

    P0 is diagonal with ``p0_std`` in either error definition (the paper's P0 of Section IV-E
    is the same for both filters); with frozen biases their rows are zero."""
    from windcli.geometry import euler_to_quat, quat_to_rotmat

    info = prep.info
    mdir = _interp_rows(info["mag_dir"], t0)
    if info["att"] is not None:
        r, p_, y = _interp_rows(info["att"], t0)
        q = np.asarray(euler_to_quat(r, p_, y), dtype=np.float64)
    else:
        a = info["imu_acc"]
        w = (a[:, 0] >= t0) & (a[:, 0] <= t0 + 1.0)
        acc = a[w, 1:].mean(axis=0) if w.any() else _interp_rows(a, t0)
        q = rotmat_to_quat(_triad(acc, mdir))
    q /= np.linalg.norm(q)
    R = np.asarray(quat_to_rotmat(q), dtype=np.float64).reshape(3, 3)
    v = np.zeros(3) if info["gps_v"] is None else _interp_rows(info["gps_v"], t0)
    if not np.all(np.isfinite(v)):
        v = np.zeros(3)
    x0 = np.zeros(NX)
    x0[0:3] = _interp_rows(prep.measurements["gps_pos"], t0)
    x0[3:6] = R.T @ (v - np.asarray(config.wind0, dtype=np.float64))
    x0[6:10] = q
    x0[10:13] = config.wind0
    x0[13:16] = config.gyro_bias
    x0[16:19] = config.accel_bias
    cal = info["calibration"]
    if offset_is_accel(config, cal):  # ... which the bias state then starts from
        x0[16:19] += np.asarray(cal.drag.d0, dtype=np.float64) / cal.mass
    x0[19] = x0[20] = 1.0  # drag and thrust scales: the calibration as it is
    if config.mag_reference is not None:
        b = np.asarray(config.mag_reference, float)
    elif info["att"] is not None:
        b = _mag_reference(info["att"], info["mag_dir"])
    else:
        b = R @ mdir
    prep.params = params_array(info["calibration"], effective_config(config, info), b, info["mode"])
    s = np.repeat(np.asarray(config.p0_std, dtype=np.float64) ** 2, 3)
    if config.freeze_biases:
        s[12:18] = 0.0
    s = np.concatenate([s, [config.drag_scale_std**2, config.thrust_scale_std**2]])
    prep.P0 = np.diag(s)
    return x0


# ----------------------------------------------------------------------------- numba model
@njit(cache=True, error_model="numpy")
def _drag_into(vr, sd, p, fd, J, gv):
    """fd <- f_d(vr) = d0 + sd gv (body, N) with gv = -D1 vr - D2 |vr| vr the calibrated
    velocity-dependent drag and sd the drag scale; J <- d f_d / d vr (scaled)."""
    n = math.sqrt(vr[0] ** 2 + vr[1] ** 2 + vr[2] ** 2)
    for i in range(3):
        s = 0.0
        for j in range(3):
            s -= (p[P_D1 + 3 * i + j] + p[P_D2 + 3 * i + j] * n) * vr[j]
            q = 0.0
            for k in range(3):
                dk = (n if k == j else 0.0) + (vr[k] * vr[j] / n if n > 0.0 else 0.0)
                q += p[P_D2 + 3 * i + k] * dk
            J[i, j] = -sd * (p[P_D1 + 3 * i + j] + q)
        gv[i] = s
        fd[i] = p[P_D0 + i] + sd * s


@njit(cache=True, error_model="numpy")
def derivatives(xs, gyro, fc, p):
    """(x_dot, v_r_dot, omega body, d_dot) of the nonlinear model at state xs (NX)."""
    R = quat_rot(xs[6:10])
    fd, gv = np.empty(3), np.empty(3)
    J = np.empty((3, 3))
    _drag_into(xs[3:6], xs[19], p, fd, J, gv)
    xd, vd, w, Ad = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    _derivatives_into(xs, gyro, fc, p, R, fd, xd, vd, w, Ad)
    return xd, vd, w, Ad


@njit(cache=True, error_model="numpy")
def _derivatives_into(xs, gyro, fc, p, R, fd, xd, vd, w, Ad):
    m, g = p[P_MASS], p[P_G]
    for i in range(3):
        w[i] = gyro[i] - xs[13 + i]
    for i in range(3):
        s = 0.0
        for j in range(3):
            s += p[P_A + 3 * i + j] * xs[10 + j]
        Ad[i] = s
    u0, u1, u2 = -Ad[0], -Ad[1], g - Ad[2]  # g e3 - A d
    v0, v1, v2 = xs[3], xs[4], xs[5]
    cr0 = v1 * w[2] - v2 * w[1]  # v_r x omega
    cr1 = v2 * w[0] - v0 * w[2]
    cr2 = v0 * w[1] - v1 * w[0]
    for i in range(3):
        xd[i] = R[i, 0] * v0 + R[i, 1] * v1 + R[i, 2] * v2 + xs[10 + i]
    vd[0] = cr0 + R[0, 0] * u0 + R[1, 0] * u1 + R[2, 0] * u2 + fd[0] / m
    vd[1] = cr1 + R[0, 1] * u0 + R[1, 1] * u1 + R[2, 1] * u2 + fd[1] / m
    vd[2] = cr2 + R[0, 2] * u0 + R[1, 2] * u1 + R[2, 2] * u2 + (fd[2] - xs[20] * fc) / m


@njit(cache=True, error_model="numpy")
def _jacobian_into(F, xs, gyro, fc, p, mode, R, J, gv):
    """Write the structurally non-zero entries of the error-dynamics matrix (NE x NE) into F
    (the other entries are left untouched). R must hold the rotation of xs, J the (scaled)
    drag Jacobian at its v_r and gv its unscaled velocity drag. The linearisations are
    derived in the iekf / ekf module docstrings."""
    m, g = p[P_MASS], p[P_G]
    # the scale errors move v_r by their force per unit scale (body: gv / m for the drag,
    # -fc e3 / m for the thrust), rotated to NED for the invariant dv
    for i in range(3):
        if mode == MODE_INVARIANT:
            F[3 + i, 18] = (R[i, 0] * gv[0] + R[i, 1] * gv[1] + R[i, 2] * gv[2]) / m
            F[3 + i, 19] = -fc * R[i, 2] / m
        else:
            F[3 + i, 18] = gv[i] / m
            F[3 + i, 19] = -fc / m if i == 2 else 0.0
    vr0, vr1, vr2 = xs[3], xs[4], xs[5]
    w0, w1, w2 = gyro[0] - xs[13], gyro[1] - xs[14], gyro[2] - xs[15]
    u0, u1, u2 = 0.0, 0.0, g  # g e3 - A d
    for j in range(3):
        u0 -= p[P_A + j] * xs[10 + j]
        u1 -= p[P_A + 3 + j] * xs[10 + j]
        u2 -= p[P_A + 6 + j] * xs[10 + j]
    if mode == MODE_INVARIANT:
        v0 = R[0, 0] * vr0 + R[0, 1] * vr1 + R[0, 2] * vr2  # I_v = R v_r
        v1 = R[1, 0] * vr0 + R[1, 1] * vr1 + R[1, 2] * vr2
        v2 = R[2, 0] * vr0 + R[2, 1] * vr1 + R[2, 2] * vr2
        i0 = R[0, 0] * w0 + R[0, 1] * w1 + R[0, 2] * w2  # I_w = R omega
        i1 = R[1, 0] * w0 + R[1, 1] * w1 + R[1, 2] * w2
        i2 = R[2, 0] * w0 + R[2, 1] * w1 + R[2, 2] * w2
        for i in range(3):
            t0 = R[i, 0] * J[0, 0] + R[i, 1] * J[1, 0] + R[i, 2] * J[2, 0]  # (R J)[i]
            t1 = R[i, 0] * J[0, 1] + R[i, 1] * J[1, 1] + R[i, 2] * J[2, 1]
            t2 = R[i, 0] * J[0, 2] + R[i, 1] * J[1, 2] + R[i, 2] * J[2, 2]
            F[i, 3 + i] = 1.0
            F[i, 9 + i] = 1.0
            F[6 + i, 12 + i] = -1.0
            for j in range(3):
                a = p[P_A + 3 * i + j]
                F[3 + i, 3 + j] = (t0 * R[j, 0] + t1 * R[j, 1] + t2 * R[j, 2]) / m
                F[3 + i, 9 + j] = -a
                F[9 + i, 9 + j] = a
        # F[x, th] = -S(I_v), F[v, th] = S(g e3 - A d), F[v, bw] = -S(I_v), F[b, b] = S(I_w)
        skew_into(F, 0, 6, v0, v1, v2, -1.0)
        skew_into(F, 3, 6, u0, u1, u2, 1.0)
        skew_into(F, 3, 12, v0, v1, v2, -1.0)
        skew_into(F, 12, 12, i0, i1, i2, 1.0)
        skew_into(F, 15, 15, i0, i1, i2, 1.0)
    else:
        # body-frame errors: F[x, v] = R, F[x, th] = -R S(v_r), F[x, d] = I,
        # F[v, v] = -S(omega) + J / m, F[v, th] = S(R^T (g e3 - A d)), F[v, d] = -R^T A,
        # F[v, bw] = -S(v_r), F[th, th] = -S(omega), F[th, bw] = -I, F[d, d] = A
        r0 = R[0, 0] * u0 + R[1, 0] * u1 + R[2, 0] * u2  # R^T (g e3 - A d)
        r1 = R[0, 1] * u0 + R[1, 1] * u1 + R[2, 1] * u2
        r2 = R[0, 2] * u0 + R[1, 2] * u1 + R[2, 2] * u2
        skew_into(F, 3, 3, w0, w1, w2, -1.0)
        skew_into(F, 3, 6, r0, r1, r2, 1.0)
        skew_into(F, 3, 12, vr0, vr1, vr2, -1.0)
        skew_into(F, 6, 6, w0, w1, w2, -1.0)
        for i in range(3):
            # -R S(v_r): row i = -(R[i] x ... ) written out: (R S(v))[i, j] = sum_k R[i,k] S_kj
            s0 = R[i, 1] * vr2 - R[i, 2] * vr1
            s1 = R[i, 2] * vr0 - R[i, 0] * vr2
            s2 = R[i, 0] * vr1 - R[i, 1] * vr0
            F[i, 6], F[i, 7], F[i, 8] = -s0, -s1, -s2
            F[i, 9 + i] = 1.0
            F[6 + i, 12 + i] = -1.0
            for j in range(3):
                F[i, 3 + j] = R[i, j]
                F[3 + i, 3 + j] += J[i, j] / m
                ra = 0.0
                for k in range(3):
                    ra += R[k, i] * p[P_A + 3 * k + j]
                F[3 + i, 9 + j] = -ra
                F[9 + i, 9 + j] = p[P_A + 3 * i + j]


@njit(cache=True, error_model="numpy")
def error_jacobian(xs, gyro, fc, p):
    """F (NE x NE) of the linearised error dynamics, for ``params[P_MODE]``."""
    F = np.zeros((NE, NE))
    R = quat_rot(xs[6:10])
    fd, gv = np.empty(3), np.empty(3)
    J = np.empty((3, 3))
    _drag_into(xs[3:6], xs[19], p, fd, J, gv)
    _jacobian_into(F, xs, gyro, fc, p, int(p[P_MODE]), R, J, gv)
    return F


@njit(cache=True, error_model="numpy")
def meas_model(k, xs, fc, p):
    """h(X) of kind k (1 gps_pos, 2 accel, 3 mag unit direction)."""
    y = np.empty(3)
    if k == 1:
        y[:] = xs[0:3]
    elif k == 2:
        fd, gv = np.empty(3), np.empty(3)
        J = np.empty((3, 3))
        _drag_into(xs[3:6], xs[19], p, fd, J, gv)
        fd[2] -= xs[20] * fc
        for i in range(3):
            y[i] = fd[i] / p[P_MASS] + xs[16 + i]
    else:
        R = quat_rot(xs[6:10])
        for i in range(3):
            y[i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]
    return y


@njit(cache=True, error_model="numpy")
def _meas_block(k, p, mode, R, J, Hb, gv, fc, Hs):
    """The dense 3 x 3 block of H of kind k into Hb; returns its first error column. The
    accelerometer's H also has I on the accel-bias error (columns 15-17), in both modes, and
    the force per unit scale on the drag- and thrust-scale errors (columns 18, 19: body
    ``gv / m`` and ``-fc e3 / m``, rotated by R_hat in the invariant frame) into Hs (3 x 2).

    Invariant (innovation z = T (y - h), T = I for GPS, R_hat otherwise): gps I at dx;
    accel R J R^T / m at dv; mag S(b) at th. Multiplicative (z = y - h): gps I at dx;
    accel J / m at dv; mag S(R^T b) at th."""
    if k == 1:
        for i in range(3):
            for j in range(3):
                Hb[i, j] = 1.0 if i == j else 0.0
        return 0
    m = p[P_MASS]
    if k == 2:
        for i in range(3):
            if mode == MODE_INVARIANT:
                Hs[i, 0] = (R[i, 0] * gv[0] + R[i, 1] * gv[1] + R[i, 2] * gv[2]) / m
                Hs[i, 1] = -fc * R[i, 2] / m
            else:
                Hs[i, 0] = gv[i] / m
                Hs[i, 1] = -fc / m if i == 2 else 0.0
        if mode == MODE_INVARIANT:
            for i in range(3):
                t0 = R[i, 0] * J[0, 0] + R[i, 1] * J[1, 0] + R[i, 2] * J[2, 0]
                t1 = R[i, 0] * J[0, 1] + R[i, 1] * J[1, 1] + R[i, 2] * J[2, 1]
                t2 = R[i, 0] * J[0, 2] + R[i, 1] * J[1, 2] + R[i, 2] * J[2, 2]
                for j in range(3):
                    Hb[i, j] = (t0 * R[j, 0] + t1 * R[j, 1] + t2 * R[j, 2]) / m
        else:
            for i in range(3):
                for j in range(3):
                    Hb[i, j] = J[i, j] / m
        return 3
    b0, b1, b2 = p[P_B], p[P_B + 1], p[P_B + 2]
    if mode == MODE_MULTIPLICATIVE:  # R^T b
        b0, b1, b2 = (
            R[0, 0] * p[P_B] + R[1, 0] * p[P_B + 1] + R[2, 0] * p[P_B + 2],
            R[0, 1] * p[P_B] + R[1, 1] * p[P_B + 1] + R[2, 1] * p[P_B + 2],
            R[0, 2] * p[P_B] + R[1, 2] * p[P_B + 1] + R[2, 2] * p[P_B + 2],
        )
    skew_into(Hb, 0, 0, b0, b1, b2, 1.0)
    return 6


@njit(cache=True, error_model="numpy")
def meas_jacobian(k, xs, fc, p):
    """H (3 x NE) of kind k for ``params[P_MODE]`` (see :func:`_meas_block`)."""
    R = quat_rot(xs[6:10])
    fd, gv = np.empty(3), np.empty(3)
    J = np.empty((3, 3))
    _drag_into(xs[3:6], xs[19], p, fd, J, gv)
    Hb, Hs = np.empty((3, 3)), np.empty((3, 2))
    c0 = _meas_block(k, p, int(p[P_MODE]), R, J, Hb, gv, fc, Hs)
    H = np.zeros((3, NE))
    H[:, c0 : c0 + 3] = Hb
    if k == 2:
        for i in range(3):
            H[i, 15 + i] = 1.0
            H[i, 18], H[i, 19] = Hs[i, 0], Hs[i, 1]
    return H


@njit(cache=True, error_model="numpy")
def _retract_into(xs, xi, mode, R):
    """xs <- X_hat (+) xi, the inverse of the error definition of ``mode``; R holds the
    rotation of xs on entry (it is not updated)."""
    for i in range(3):
        xs[i] += xi[i]
        xs[10 + i] += xi[9 + i]
    xs[19] += xi[18]  # the scales: additive in both modes
    xs[20] += xi[19]
    if mode == MODE_INVARIANT:  # v_r = v_r_hat + R^T dv, b = b_hat + R^T db, R = exp(th) R
        for i in range(3):
            for j in range(3):
                xs[3 + i] += R[j, i] * xi[3 + j]
                xs[13 + i] += R[j, i] * xi[12 + j]
                xs[16 + i] += R[j, i] * xi[15 + j]
        quat_mul_exp(xs[6:10], xi[6], xi[7], xi[8], True)
    else:  # additive, R = R exp(th)
        for i in range(3):
            xs[3 + i] += xi[3 + i]
            xs[13 + i] += xi[12 + i]
            xs[16 + i] += xi[15 + i]
        quat_mul_exp(xs[6:10], xi[6], xi[7], xi[8], False)


@njit(cache=True, error_model="numpy")
def retract(xs, xi, mode):
    """X_hat (+) xi (a new array)."""
    out = xs.copy()
    _retract_into(out, xi, mode, quat_rot(xs[6:10]))
    return out


@njit(cache=True, error_model="numpy")
def _pattern(xs_generic, p, mode, ne, nzc, nnz):
    """Column indices of the structural non-zeros of F's rows, from F at a generic state
    (no entry of the formulas vanishes there by accident); fixed for the whole run because
    mass, drag and A are constants."""
    F = np.zeros((NE, NE))
    R = quat_rot(xs_generic[6:10])
    fd, gv = np.empty(3), np.empty(3)
    J = np.empty((3, 3))
    _drag_into(xs_generic[3:6], xs_generic[19], p, fd, J, gv)
    g = np.array([0.31, -0.23, 0.17])
    _jacobian_into(F, xs_generic, g, 71.3, p, mode, R, J, gv)
    sparse_pattern(F, ne, nzc, nnz)


@njit(cache=True, error_model="numpy")
def _propagate(xs, P, gyro, fc, p, dt, mode, ne, F, Y, nzc, nnz, R, J, wk, qx):
    """One Euler step of the state and P <- Phi P Phi^T + N Q N^T dt on the active block
    (Phi = I + F dt over F's structural non-zeros). Work arrays: F, Y (NE x NE), R, J (3 x 3),
    wk (>= 18)."""
    quat_rot_into(xs[6:10], R)
    fd, xd, vd, w, Ad, gv = wk[0:3], wk[3:6], wk[6:9], wk[9:12], wk[12:15], wk[15:18]
    _drag_into(xs[3:6], xs[19], p, fd, J, gv)
    _jacobian_into(F, xs, gyro, fc, p, mode, R, J, gv)
    _derivatives_into(xs, gyro, fc, p, R, fd, xd, vd, w, Ad)
    vr0, vr1, vr2 = xs[3], xs[4], xs[5]
    for i in range(3):
        xs[i] += xd[i] * dt
        xs[3 + i] += vd[i] * dt
        xs[10 + i] += Ad[i] * dt
    quat_mul_exp(xs[6:10], w[0] * dt, w[1] * dt, w[2] * dt, False)
    propagate_sparse(P, F, dt, ne, nzc, nnz, Y)  # Phi P Phi^T, upper triangle
    # N Q N^T dt. Gyro noise n_g (omega = gyro - b_w - n_g) enters, invariant:
    # th_dot = -R n_g, dv_dot = -S(R v_r) R n_g; multiplicative: th_dot = -n_g,
    # dv_dot = -S(v_r) n_g. Both: blocks qg [S S^T, S; S^T, I] with S = S(I_v) or S(v_r).
    qg = p[P_QGYRO] ** 2 * dt
    qp, qv, qw = p[P_QPOS] ** 2 * dt, p[P_QVEL] ** 2 * dt, p[P_QWIND] ** 2 * dt
    if mode == MODE_INVARIANT:
        s0 = R[0, 0] * vr0 + R[0, 1] * vr1 + R[0, 2] * vr2
        s1 = R[1, 0] * vr0 + R[1, 1] * vr1 + R[1, 2] * vr2
        s2 = R[2, 0] * vr0 + R[2, 1] * vr1 + R[2, 2] * vr2
    else:
        s0, s1, s2 = vr0, vr1, vr2
    S = J  # J is not needed any more: reuse it for S(s)
    S[0, 0], S[1, 1], S[2, 2] = 0.0, 0.0, 0.0
    S[0, 1], S[0, 2], S[1, 2] = -s2, s1, -s0
    S[1, 0], S[2, 0], S[2, 1] = s2, -s1, s0
    for i in range(3):
        P[i, i] += qp
        P[3 + i, 3 + i] += qv
        P[6 + i, 6 + i] += qg
        P[9 + i, 9 + i] += qw
        for j in range(3):
            if j >= i:
                P[3 + i, 3 + j] += qg * (S[i, 0] * S[j, 0] + S[i, 1] * S[j, 1] + S[i, 2] * S[j, 2])
            P[3 + i, 6 + j] += qg * S[i, j]
    if p[P_WIND_IN_VR] != 0.0:
        # wind noise n_d: dd_dot = n_d and v_r_dot = -R^T n_d, i.e. dv_dot = -n_d (invariant,
        # NED) or -R^T n_d (body): blocks qw [I, -T; -T^T, I] on (dv, dd), T = I or R^T
        for i in range(3):
            P[3 + i, 3 + i] += qw
            for j in range(3):
                P[3 + i, 9 + j] -= qw * (
                    (1.0 if i == j else 0.0) if mode == MODE_INVARIANT else R[j, i]
                )
    if ne > 12 and qx:  # the biases' and scales' random walks, once they are released
        for i in range(3):
            P[12 + i, 12 + i] += p[P_QBW] ** 2 * dt
            P[15 + i, 15 + i] += p[P_QBA] ** 2 * dt
        P[18, 18] += p[P_QDS] ** 2 * dt
        P[19, 19] += p[P_QTS] ** 2 * dt
    for i in range(ne):
        for k in range(i + 1, ne):
            P[k, i] = P[i, k]


@njit(cache=True, error_model="numpy")
def _update(xs, P, k, y, fc, p, gate, innov_out, mode, ne, W3, U, wk):
    """Update of kind k with measurement y, Joseph form (module docstring). Returns
    (nis, accepted, ok). Work arrays: W3 (5 x 3 x 3), U (NE x 12), wk (>= 47)."""
    R, J, Hb, HPH, Hs = W3[0], W3[1], W3[2], W3[3], W3[4]
    quat_rot_into(xs[6:10], R)
    fd, z, Rm, Sm, xi = wk[0:3], wk[3:6], wk[6:15], wk[15:24], wk[24:44]
    gv = wk[44:47]
    fcs = xs[20] * fc  # the thrust scaled by its state
    _drag_into(xs[3:6], xs[19], p, fd, J, gv)
    c0 = _meas_block(k, p, mode, R, J, Hb, gv, fc, Hs)
    # accel H has I on the accel-bias error and the force per unit scale on the scale
    # errors; with ne = 12 those columns carry no covariance and are skipped
    bias = k == 2 and ne > 12
    o = P_RPOS if k == 1 else (P_RACC if k == 2 else P_RMAG)
    # residual y - h(X_hat)
    if k == 1:
        for i in range(3):
            z[i] = y[i] - xs[i]
    elif k == 2:
        for i in range(3):
            z[i] = y[i] - (fd[i] - (fcs if i == 2 else 0.0)) / p[P_MASS] - xs[16 + i]
    else:
        for i in range(3):
            z[i] = y[i] - (R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2])
    if k != 1 and mode == MODE_INVARIANT:  # z <- R_hat z, R_rot = R_hat diag(r^2) R_hat^T
        a0 = R[0, 0] * z[0] + R[0, 1] * z[1] + R[0, 2] * z[2]
        a1 = R[1, 0] * z[0] + R[1, 1] * z[1] + R[1, 2] * z[2]
        a2 = R[2, 0] * z[0] + R[2, 1] * z[1] + R[2, 2] * z[2]
        z[0], z[1], z[2] = a0, a1, a2
        for i in range(3):
            for j in range(3):
                s = 0.0
                for l in range(3):
                    s += R[i, l] * p[o + l] ** 2 * R[j, l]
                Rm[3 * i + j] = s
    else:
        for i in range(3):
            for j in range(3):
                Rm[3 * i + j] = p[o + i] ** 2 if i == j else 0.0
    for i in range(3):
        innov_out[i] = z[i]
    PHt, K, Yh, KR = U[:ne, 0:3], U[:ne, 3:6], U[:ne, 6:9], U[:ne, 9:12]
    for i in range(ne):
        for j in range(3):
            s = P[i, c0] * Hb[j, 0] + P[i, c0 + 1] * Hb[j, 1] + P[i, c0 + 2] * Hb[j, 2]
            if bias:
                s += P[i, 15 + j] + P[i, 18] * Hs[j, 0] + P[i, 19] * Hs[j, 1]
            PHt[i, j] = s
    # H P H^T = H (P H^T); S = H P H^T + R
    for i in range(3):
        for j in range(3):
            s = Hb[i, 0] * PHt[c0, j] + Hb[i, 1] * PHt[c0 + 1, j] + Hb[i, 2] * PHt[c0 + 2, j]
            if bias:
                s += PHt[15 + i, j] + Hs[i, 0] * PHt[18, j] + Hs[i, 1] * PHt[19, j]
            HPH[i, j] = s
            Sm[3 * i + j] = s + Rm[3 * i + j]
    Sinv, det = inv3(Sm.reshape(3, 3))
    if not (det > 0.0) or not np.isfinite(det):
        return math.nan, 0, False
    nis = 0.0
    for i in range(3):
        for j in range(3):
            nis += z[i] * Sinv[i, j] * z[j]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    for i in range(ne):
        for j in range(3):
            K[i, j] = PHt[i, 0] * Sinv[0, j] + PHt[i, 1] * Sinv[1, j] + PHt[i, 2] * Sinv[2, j]
    for i in range(12, ne):  # consider states (Schmidt): no gain; the Joseph form below
        if p[P_CONSIDER + i - 12] != 0.0:  # stays exact for this sub-optimal gain
            K[i, 0] = K[i, 1] = K[i, 2] = 0.0
    for i in range(ne):
        for j in range(3):
            Yh[i, j] = PHt[i, j] - (K[i, 0] * HPH[0, j] + K[i, 1] * HPH[1, j] + K[i, 2] * HPH[2, j])
            KR[i, j] = K[i, 0] * Rm[j] + K[i, 1] * Rm[3 + j] + K[i, 2] * Rm[6 + j]
    for i in range(NE):
        xi[i] = 0.0
    for i in range(ne):
        xi[i] = K[i, 0] * z[0] + K[i, 1] * z[1] + K[i, 2] * z[2]
    _retract_into(xs, xi, mode, R)
    joseph3(P, K, PHt, Yh, KR, ne)  # Joseph form, expanded (common.joseph3)
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def _record(xs, P, Xo, So, mode, R):
    """Output row: position, v_r (body), roll/pitch/yaw, wind, biases (body) and their std.
    Attitude std: of the NED rotation error (about N, E, D) in both modes."""
    for i in range(6):
        Xo[i] = xs[i]
    q = xs[6:10]
    Xo[6] = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    Xo[7] = math.asin(max(-1.0, min(1.0, 2 * (q[0] * q[2] - q[3] * q[1]))))
    Xo[8] = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    for i in range(11):
        Xo[9 + i] = xs[10 + i]
    quat_rot_into(q, R)
    for i in range(NE):
        So[i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
    # invariant: v_r and bias errors are NED-rotated (dv = R_hat dv_r): std of R^T dv;
    # multiplicative: the attitude error is body-frame: std of R th
    for b_ in range(3 if mode == MODE_INVARIANT else 1):
        blk = (3, 12, 15)[b_] if mode == MODE_INVARIANT else 6
        if blk > 11 and P[blk, blk] == 0.0 and P[blk + 1, blk + 1] == 0.0:
            continue  # frozen
        for i in range(3):
            s = 0.0
            for a in range(3):
                for b in range(3):
                    if mode == MODE_INVARIANT:
                        s += R[a, i] * P[blk + a, blk + b] * R[b, i]
                    else:
                        s += R[i, a] * P[blk + a, blk + b] * R[i, b]
            So[blk + i] = math.sqrt(s) if s >= 0.0 else math.nan


@njit(cache=True, error_model="numpy")
def kernel(t, kind, index, gyro, thrust, pos, acc, mag, x0, P0, params):
    """The whole loop over the schedule; returns runner.KERNEL_OUTPUTS."""
    mode = int(params[P_MODE])
    n_in = gyro.shape[0]
    n_ev = t.shape[0]
    X, STD, mk, mr, mo, nis, acc_, innov, status = kernel_outputs(kind, n_in, NE, 3)
    xs = x0.copy()
    P = np.zeros((NE, NE))
    frozen = True
    for i in range(NE):
        for j in range(NE):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    for i in range(12, NE):
        if P[i, i] != 0.0:
            frozen = False
    if params[P_QBW] > 0.0 or params[P_QBA] > 0.0 or params[P_QDS] > 0.0 or params[P_QTS] > 0.0:
        frozen = False
    ne = 12 if frozen else NE
    # the biases and scales are held (no covariance) until P_XSTART s into the run, then get
    # their P0 variance: see Config.extra_states_start
    prior = np.zeros(NE)
    for i in range(12, NE):
        prior[i] = P[i, i]
    released = params[P_XSTART] <= 0.0
    if not released:
        for i in range(12, NE):
            for j in range(NE):
                P[i, j] = 0.0
                P[j, i] = 0.0
    max_step = params[P_MAXSTEP]
    # work arrays, allocated once; F is zero off its structural pattern
    F = np.zeros((NE, NE))
    Y = np.empty((NE, NE))
    U = np.empty((NE, 12))
    W3 = np.empty((5, 3, 3))
    wk = np.empty(64)
    nzc = np.empty((NE, NE), np.int64)
    nnz = np.empty(NE, np.int64)
    generic = np.array(
        [1.0, 2.0, 3.0, 1.3, -0.7, 0.4, 0.9, 0.1, 0.2, 0.3, 0.5, 0.2, -0.1]
        + [0.01, -0.02, 0.03, 0.1, 0.2, -0.3, 1.1, 0.95]
    )
    for i in range(6, 10):  # not generic[6:10] /= ...: a slice assignment compiles numba's
        generic[i] /= math.sqrt(0.95)  # error-message code, 2 s of the first compile
    _pattern(generic, params, mode, ne, nzc, nnz)
    cur = -1
    tc = t[0]
    im = 0
    y = np.empty(3)
    # gate lock-out recovery: per kind, time of the first of the current run of rejections
    rej_since = np.full(4, np.nan)
    rej_count = np.zeros(4, np.int64)
    recover = params[P_GATE_RECOVER]
    for e in range(n_ev):
        dt = t[e] - tc
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for _ in range(nsub):
                _propagate(
                    xs, P, gyro[cur], thrust[cur], params, h, mode, ne, F, Y, nzc, nnz,
                    W3[0], W3[1], wk, released,
                )  # fmt: skip
        tc = t[e]
        if not released and t[e] - t[0] >= params[P_XSTART]:
            released = True
            for i in range(12, NE):
                P[i, i] = prior[i]
        k = kind[e]
        ok = True
        if k == 0:
            cur = index[e]
            _record(xs, P, X[cur], STD[cur], mode, W3[0])
        else:
            r = index[e]
            mk[im], mr[im], mo[im] = k, r, cur + 1
            src = pos if k == 1 else (acc if k == 2 else mag)
            for i in range(3):
                y[i] = src[r, 1 + i]
            fc = thrust[cur] if cur >= 0 else thrust[0]
            gate = params[P_GATE + k - 1]
            if recover > 0.0 and rej_count[k] >= 3 and t[e] - rej_since[k] >= recover:
                gate = math.inf
            if t[e] - t[0] < params[P_GATE_START]:
                gate = math.inf
            v, a, ok = _update(xs, P, k, y, fc, params, gate, innov[im], mode, ne, W3, U, wk)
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
