"""What the fixed-wing filters of paper 000 share: ``mekf`` (MEKF-Wind, Section III) and its
Section V baselines ``v-ukf`` and ``va-ukf``.

* **Table 2 defaults** (:class:`FixedWingConfig`) and how its units are read: the IMU white
  noises sigma_omega = 3e-3, sigma_a = 3e-2 are continuous densities (rad/s/sqrt(Hz),
  m/s^2/sqrt(Hz): Table 2's "rad/s^{3/2}" read as rad/s per sqrt(Hz)); the bias drives
  sigma_omega_b = 3e-4 rad/s/sqrt(s), sigma_a_b = 1e-2 m/s^2/sqrt(s) and the wind random walk
  sigma_w = 1e-2 m/s/sqrt(s) are densities too; tau_omega = 800 s, tau_a = 1000 s are time
  constants (Table 2 prints rate units: a slip). GPS (0.1 m/s, 1 m), magnetometer (1e-5 T),
  baro (1 m), pitot (0.3 m/s) and vanes (0.1 rad) are per-sample standard deviations. This is
  also how :mod:`windcli.sim.fixedwing` simulates them.
* **The flat parameter array** (the ``P_*`` offsets, :func:`params_array`); the UKFs append
  their sigma-point parameters (``P_UKF_*``).
* **prepare** (:func:`prepare_streams`): the IMU input rows and the measurement rows of the
  kinds of eq. 8 (``gps_vel``, ``gps_pos``, ``mag``, ``baro``, ``pitot``, ``alpha``, ``beta``;
  non-finite rows dropped and counted, GPS rows without a 3-D fix dropped, dead sensors (all
  samples equal, a pitot never above 1 m/s) dropped with a warning, the magnetometer converted
  to tesla, the barometric altitude turned into a down position).
* **The initial state** (:func:`initial_navigation`, Section V: "the raw estimates
  corresponding to the first measurements, the direct method for the wind"), in the MEKF
  layout; each filter maps it (and its covariance) into its own coordinates.
* **Flight establishment** (Section IV, :func:`lowpass_airspeed`): the air-data updates run
  only while the low-passed pitot reads above ``airspeed_min`` (without a pitot: the
  estimated airspeed), and the wind process noise is zero before.
* numba pieces of the common model (eqs. 1-6 integrated exactly for a held IMU sample,
  :func:`propagate_state`), of the transformed angle measurements (eqs. 23-28,
  :func:`row_into`, their noise Jacobians and exact noise moments); the **unscented core**
  of the two UKFs lives in :mod:`windcli.filters.unscented` (re-exported here).
* **GPS latency** (:func:`estimate_gps_latency`): the GPS rows re-stamped by a configured or
  estimated latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from windcli.filters.common import apply_preset, gate_threshold, gps_ned
from windcli.filters.runner import FilterError, Prepared

# SO(3) helpers, re-exported for mekf and the UKFs (``x as x``: an explicit re-export)
from windcli.geometry import angle_span_deg
from windcli.geometry import rotmat_to_quat as rot_to_quat  # noqa: F401
from windcli.geometry import rotmat_to_rotvec as rotmat_to_rotvec
from windcli.geometry import rotvec_to_rotmat as rotvec_to_rotmat
from windcli.geometry import skew as skew

#: the measurement kinds of the three filters, in kind-code order (eq. 8)
MEASUREMENTS = ("gps_vel", "gps_pos", "mag", "baro", "pitot", "alpha", "beta")
MEAS_DIMS = (3, 3, 3, 1, 1, 1, 1)
NEEDS = ("imu", "gps")
INPUTS = ("gyro", "accel")
G = 9.80665  # m/s^2, as the simulator
#: a typical total field (T) used to scale a normalised (unit "1") magnetometer stream
TYPICAL_FIELD = 4.6e-5


# parameter array layout
P_SG, P_SA, P_SBG, P_SBA, P_SW, P_TAUG, P_TAUA, P_GRAV = 0, 1, 2, 3, 4, 5, 6, 7
P_RV, P_RX, P_RM, P_RB, P_RP, P_RAL, P_RBE = 8, 11, 14, 15, 16, 17, 18
P_B, P_VMIN, P_LPTAU, P_HASPITOT = 19, 22, 23, 24
P_GATE, P_MAXSTEP, P_BIASCORR, P_BFORM, P_COVEVERY, P_INTERP = 25, 32, 33, 34, 35, 36
N_PARAMS = 37

MAG_SCALE = {
    "gauss": 1e-4,
    "g": 1e-4,
    "mgauss": 1e-7,
    "milligauss": 1e-7,
    "mg": 1e-7,
    "t": 1.0,
    "tesla": 1.0,
    "mt": 1e-3,
    "ut": 1e-6,
    "µt": 1e-6,
    "nt": 1e-9,
    "1": TYPICAL_FIELD,
    "": TYPICAL_FIELD,
}


@dataclass
class FixedWingConfig:
    """Settings shared by the fixed-wing filters (``mekf``, ``v-ukf``, ``va-ukf``); defaults
    from paper 000 Table 2 (module docstring: how its units are read).

    Attributes
    ----------
    sigma_gyro : float
        Gyro white-noise density (eq. 1), rad/s/sqrt(Hz).
    sigma_accel : float
        Accelerometer white-noise density (eq. 2), m/s^2/sqrt(Hz).
    sigma_gyro_bias, sigma_accel_bias : float
        Driving-noise densities of the Gauss-Markov biases (eqs. 4-5), rad/s/sqrt(s) and
        m/s^2/sqrt(s).
    sigma_wind : float
        Wind random-walk density (eq. 6) once the flight is established, m/s/sqrt(s).
    tau_gyro, tau_accel : float
        Bias time constants (eqs. 4-5), s.
    gps_vel_std : tuple
        GPS velocity noise N, E, D (eq. 11), m/s.
    gps_pos_std : tuple
        GPS position noise N, E, D (eq. 12), m.
    mag_std : float
        Magnetometer noise per body axis (eq. 13), T.
    baro_std : float
        Barometric altitude noise (eq. 14), m.
    pitot_std : float
        Pitot (body-x airspeed) noise (eq. 22), m/s.
    alpha_std, beta_std : float
        Vane noises (eqs. 16-17), rad.
    airspeed_min : float
        Flight-established threshold on the (low-passed) pitot airspeed, m/s (Section IV).
    airspeed_filter_tau : float
        Time constant of that low-pass, s.
    beta_form : str
        ``"quadratic"`` (eq. 24, the paper's) or ``"linear"`` (``[sin y, -cos y, 0] v_a = 0``).
    bias_correction : bool
        Appendix C bias corrections and exact noise variances of the angle pseudo-measurements
        (module docstring); False: plain transformed measurements (paper Section V).
    mag_field : tuple or None
        Earth field, NED, T; None: from the log (module docstring).
    mag_declination : float
        Declination (rad, east positive) applied to the TRIAD-derived field (no attitude
        stream, no ``mag_field``).
    use_mag, use_baro, use_pitot, use_alpha, use_beta : bool
        Use these measurements when the log has them.
    p0_std : tuple
        Initial std of attitude (rad, per NED axis), velocity (m/s), position (m), gyro bias
        (rad/s), accel bias (m/s^2), wind (m/s). The bias entries are the stationary stds
        ``sigma sqrt(tau / 2)``.
    wind0 : tuple or None
        Initial wind, NED m/s; None: direct method (GPS velocity minus the rotated air
        velocity, eq. 19) over the first ``init_window`` s when a pitot reads above
        ``airspeed_min``, else zero.
    init_window : float
        Window of the initial attitude (TRIAD) and wind (direct method) averages, s.
    gate_probability : float
        Reject an update whose NIS exceeds the chi-square(dim) quantile of ``1 - p`` (0: none).
    max_step : float
        Longest propagation step, s (longer gaps between events are subdivided).
    interpolate_inputs : bool
        Over each step use the IMU samples interpolated linearly at the step's midpoint (the
        next sample is at most one IMU period ahead); False: hold each sample until the next
        (zero-order hold, which lags the attitude by half a sample period in turns).
    gps_latency : float or "auto"
        GPS latency, s: a GPS row stamped t reports the position and velocity of ``t -
        latency``, so (offline, nothing is causal) its rows are re-stamped ``t - latency``.
        ``"auto"``: estimated from the log (:func:`estimate_gps_latency`).
    pitot_scale : float or "auto"
        The pitot reads ``pitot_scale`` times the airspeed: its rows are divided by it (a
        fixed calibration, for the filters without a scale state: the UKFs). ``"auto"``: the
        batch fit of the whole log (:func:`estimate_airspeed_factor`; 1 when it cannot fit).
    """

    sigma_gyro: float = 3e-3
    sigma_accel: float = 3e-2
    sigma_gyro_bias: float = 3e-4
    sigma_accel_bias: float = 1e-2
    sigma_wind: float = 1e-2
    tau_gyro: float = 800.0
    tau_accel: float = 1000.0
    gps_vel_std: tuple[float, float, float] = (0.1, 0.1, 0.1)
    gps_pos_std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    mag_std: float = 1e-5
    baro_std: float = 1.0
    pitot_std: float = 0.3
    alpha_std: float = 0.1
    beta_std: float = 0.1
    airspeed_min: float = 10.0
    airspeed_filter_tau: float = 1.0
    beta_form: str = "quadratic"
    bias_correction: bool = True
    mag_field: tuple[float, float, float] | None = None
    mag_declination: float = 0.0
    use_mag: bool = True
    use_baro: bool = True
    use_pitot: bool = True
    use_alpha: bool = True
    use_beta: bool = True
    p0_std: tuple[float, ...] = (0.05, 0.2, 1.0, 6e-3, 0.22, 2.0)
    wind0: tuple[float, float, float] | None = None
    init_window: float = 1.0
    gate_probability: float = 1e-4
    max_step: float = 0.05
    interpolate_inputs: bool = True
    gps_latency: float | str = 0.0
    pitot_scale: float | str = 1.0


@dataclass
class UKFConfig(FixedWingConfig):
    """The two UKF baselines' settings: the shared ones (:class:`FixedWingConfig`, Table 2)
    plus the scaled unscented transform's.

    Attributes
    ----------
    ukf_alpha, ukf_beta, ukf_kappa : float
        Spread, prior-distribution and secondary scaling parameters of the sigma points
        (Wan & van der Merwe). The defaults ``1, 2, 0`` put the 2n + 1 = 37 points at
        ``+- sqrt(n)`` standard deviations with non-negative weights (a tiny alpha would give
        a large negative centre weight and lose positive definiteness), ``beta = 2`` the
        Gaussian kurtosis correction of the centre covariance weight.
    model : str
        ``"paper"`` (default) or ``"realistic"``: the defaults of ``sigma_wind``,
        ``gps_latency``, ``mag_std`` and ``pitot_scale`` left as None (:data:`UKF_PRESETS`).
    """

    ukf_alpha: float = 1.0
    ukf_beta: float = 2.0
    ukf_kappa: float = 0.0
    model: str = "paper"
    sigma_wind: float | None = None  # type: ignore[assignment]
    gps_latency: float | str | None = None  # type: ignore[assignment]
    mag_std: float | None = None  # type: ignore[assignment]
    pitot_scale: float | str | None = None  # type: ignore[assignment]

    def __post_init__(self):
        apply_preset(self, UKF_PRESETS)


#: the UKFs' models: ``"paper"`` (default: paper 000's baselines, Table 2), ``"realistic"``
#: for real sensors within their state (no room for a scale, offset or turbulence state):
#: the pitot divided by the batch-fitted scale, a wind random walk fast enough for
#: turbulence, the GPS latency from the log, a magnetometer noise for uncalibrated iron.
#: On the realistic profile's tuning seeds 0-19 (sigma_wind 0.2 / 0.3 / 0.5 tried): v-ukf
#: wind 0.69 m/s, NEES 13; va-ukf 0.53 m/s, NEES 11.5 (paper model, seeds 0-9: 2.17, 3811).
UKF_PRESETS: dict[str, dict] = {
    "paper": {"sigma_wind": 1e-2, "gps_latency": 0.0, "mag_std": 1e-5, "pitot_scale": 1.0},
    "realistic": {
        "sigma_wind": 0.3, "gps_latency": "auto", "mag_std": 4e-5, "pitot_scale": "auto",
    },
}  # fmt: skip


# ----------------------------------------------------------------------------- numpy helpers
def triad(f_body, m_body, f_ned, m_ned) -> np.ndarray:
    """Body -> NED rotation from two vector pairs (the specific force first: trusted most)."""

    def frame(a, b):
        u1 = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
        u2 = np.cross(u1, b)
        u2 /= np.linalg.norm(u2)
        return np.column_stack([u1, u2, np.cross(u1, u2)])

    return frame(f_ned, m_ned) @ frame(f_body, m_body).T


# ----------------------------------------------------------------------------- prepare
def params_array(
    config: FixedWingConfig,
    b_ref=(2.4e-5, 0.0, 4.0e-5),
    has_pitot=True,
    meas_dims=MEAS_DIMS,
    n_params: int = N_PARAMS,
) -> np.ndarray:
    """The flat float64 parameter array of a fixed-wing kernel (layout: the ``P_*`` offsets;
    entries from ``N_PARAMS`` to ``n_params`` are the filter's own, left zero here).

    ``meas_dims`` gives the chi-square degrees of freedom of each kind's gate (eq. 8 order)."""
    if config.beta_form not in ("quadratic", "linear"):
        raise FilterError(f"beta_form must be 'quadratic' or 'linear', not {config.beta_form!r}")
    for name in ("tau_gyro", "tau_accel"):
        if not getattr(config, name) > 0:
            raise FilterError(f"Config.{name} must be > 0 s")
    p = np.zeros(n_params)
    p[P_SG], p[P_SA] = config.sigma_gyro, config.sigma_accel
    p[P_SBG], p[P_SBA], p[P_SW] = config.sigma_gyro_bias, config.sigma_accel_bias, config.sigma_wind
    p[P_TAUG], p[P_TAUA], p[P_GRAV] = config.tau_gyro, config.tau_accel, G
    p[P_RV : P_RV + 3] = config.gps_vel_std
    p[P_RX : P_RX + 3] = config.gps_pos_std
    p[P_RM], p[P_RB], p[P_RP] = config.mag_std, config.baro_std, config.pitot_std
    p[P_RAL], p[P_RBE] = config.alpha_std, config.beta_std
    p[P_B : P_B + 3] = np.asarray(b_ref, dtype=np.float64)
    p[P_VMIN], p[P_LPTAU] = config.airspeed_min, config.airspeed_filter_tau
    p[P_HASPITOT] = 1.0 if has_pitot else 0.0
    for k, d in enumerate(meas_dims):
        p[P_GATE + k] = gate_threshold(config.gate_probability, d)
    p[P_MAXSTEP] = config.max_step
    p[P_BIASCORR] = 1.0 if config.bias_correction else 0.0
    p[P_BFORM] = 0.0 if config.beta_form == "quadratic" else 1.0
    p[P_INTERP] = 1.0 if config.interpolate_inputs else 0.0
    return p


def rows(name, cols, dropped, ok_extra=None):
    """[t, cols...] rows, the non-finite ones dropped and counted under ``name``."""
    a = np.column_stack([np.asarray(c, dtype=np.float64) for c in cols])
    ok = np.all(np.isfinite(a), axis=1)
    if ok_extra is not None:
        ok &= ok_extra
    dropped[name] = int(np.count_nonzero(~ok))
    return a[ok]


def dead(values) -> str | None:
    """Why a sensor column looks dead (all equal: zeros or stuck), or None."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "no finite sample"
    if np.ptp(v) == 0.0:
        return f"constant {v[0]:g} over all {v.size} samples (dead or disconnected sensor)"
    return None


def prepare_streams(flight, config: FixedWingConfig, nx: int, ne: int) -> Prepared:
    """Vectorised preparation of one log for the kernel.

    Parameters
    ----------
    flight : Flight
        Needs ``imu`` (gyro rad/s, specific force m/s^2) and ``gps``; uses ``mag``, ``baro``
        (``alt``, m), ``airspeed`` (m/s), ``air_angles`` (``alpha``, ``beta``, rad, either may
        be absent) and ``attitude`` (initialisation only) when present.
    config : FixedWingConfig
        Settings.
    nx, ne : int
        Sizes of the filter's state and covariance (placeholders until the filter's
        ``initial_state`` fills ``x0``, ``P0`` and ``params``).

    Returns
    -------
    Prepared
        ``inputs`` t, gyro, accel (rows with a non-finite value dropped); ``measurements``
        rows ``[t, values...]`` per kind: gps_vel (m/s), gps_pos (m NED), mag (T, body),
        baro (down position, m), pitot (m/s), alpha, beta (rad); ``x0``, ``P0``, ``params``
        zero (the filter's ``initial_state`` sets them). ``info["dropped"]`` counts the rows
        dropped per kind (non-finite, or GPS without a 3-D fix); ``info["warnings"]`` names
        the streams dropped as dead (all samples equal, e.g. an unplugged pitot reading 0, or
        never above 1 m/s) and other degradations.
    """
    imu = flight["imu"]
    warnings: list[str] = []
    dropped: dict[str, int] = {}
    cols = [imu.t] + [imu[f"gyro_{a}"] for a in "xyz"] + [imu[f"accel_{a}"] for a in "xyz"]
    a = rows("input", cols, dropped)
    if len(a) < 2:
        raise FilterError("the imu stream has fewer than 2 finite samples")
    t, gyro, acc = a[:, 0].copy(), a[:, 1:4].copy(), a[:, 4:7].copy()
    meas: dict[str, np.ndarray] = {}

    gps = flight["gps"]
    tg, pos = gps_ned(flight)
    fix_ok = None
    if "fix" in gps:
        fix = np.asarray(gps["fix"], dtype=np.float64)
        fix_ok = ~(fix < 3)  # 0-1 no fix, 2 a 2-D fix (no height); NaN = unknown: kept
    meas["gps_pos"] = rows("gps_pos", [tg, pos[:, 0], pos[:, 1], pos[:, 2]], dropped, fix_ok)
    if all(f"vel_{c}" in gps for c in "ned"):
        vcols = [gps.t] + [gps[f"vel_{c}"] for c in "ned"]
        meas["gps_vel"] = rows("gps_vel", vcols, dropped, fix_ok)
    else:
        warnings.append("gps has no vel_n/e/d: no GPS velocity updates")
    if len(meas["gps_pos"]) == 0:
        raise FilterError("the gps stream has no finite position with a 3-D fix")
    latency = config.gps_latency
    latency_info = None
    if isinstance(latency, str):
        if latency != "auto":
            raise FilterError(f"gps_latency must be a number of seconds or 'auto', not {latency!r}")
        latency_info = estimate_gps_latency(t, acc, meas.get("gps_vel"))
        latency = latency_info["latency"]
        if latency_info.get("warning"):
            warnings.append(latency_info["warning"])
    elif not (math.isfinite(latency) and 0.0 <= latency <= 2.0):
        raise FilterError(f"gps_latency must be between 0 and 2 s, not {latency!r}")
    if latency:
        for k in ("gps_pos", "gps_vel"):
            if k in meas:
                meas[k] = meas[k].copy()
                meas[k][:, 0] -= latency

    mag_rows = None
    if "mag" in flight:
        mg = flight["mag"]
        unit = str(mg.units.get("mag_x", "gauss")).strip().lower()
        if unit not in MAG_SCALE:
            raise FilterError(f"mag stream unit {unit!r} unknown (expected gauss, T, uT ...)")
        mcols = [mg.t] + [np.asarray(mg[f"mag_{c}"], float) * MAG_SCALE[unit] for c in "xyz"]
        mm = rows("mag", mcols, dropped)
        nz = np.linalg.norm(mm[:, 1:], axis=1) > 0  # an all-zero sample is an error sentinel
        dropped["mag"] += int(np.count_nonzero(~nz))
        mm = mm[nz]
        why = dead(np.linalg.norm(mm[:, 1:], axis=1)) if len(mm) else "no finite sample"
        if why:
            warnings.append(f"mag dropped: {why}")
        else:
            mag_rows = mm
            if config.use_mag:
                meas["mag"] = mm
            if unit in ("1", ""):
                warnings.append(f"mag is normalised: scaled by {TYPICAL_FIELD} T")

    info_baro_offset = None
    if "baro" in flight and config.use_baro:
        br = flight["baro"]
        if "alt" in br:
            bb = rows("baro", [br.t, br["alt"]], dropped)
            why = dead(bb[:, 1]) if len(bb) else "no finite sample"
            if why:
                warnings.append(f"baro dropped: {why}")
            else:
                # eq. 14 as a down position: the barometric altitude minus its datum, the
                # median offset to the GPS height over the whole log (an offset error is a
                # bias the state does not model: a short window would leave ~0.2 m of it)
                gp = meas["gps_pos"]
                inside = (gp[:, 0] >= bb[0, 0]) & (gp[:, 0] <= bb[-1, 0])
                if not inside.any():
                    inside = np.ones(len(gp), bool)
                hb = np.interp(gp[inside, 0], bb[:, 0], bb[:, 1])
                off = float(np.median(hb + gp[inside, 3]))
                info_baro_offset = off
                meas["baro"] = np.column_stack([bb[:, 0], off - bb[:, 1]])

    if "airspeed" in flight and config.use_pitot:
        ar = flight["airspeed"]
        col = "airspeed" if "airspeed" in ar else None
        if col is None:
            warnings.append("airspeed stream has no 'airspeed' column: no pitot updates")
        else:
            pr = rows("pitot", [ar.t, ar[col]], dropped)
            why = dead(pr[:, 1]) if len(pr) else "no finite sample"
            if why is None and np.nanmax(np.abs(pr[:, 1])) < 1.0:
                why = "never above 1 m/s"
            if why:
                warnings.append(f"airspeed (pitot) dropped: {why}")
            else:
                meas["pitot"] = pr

    if "air_angles" in flight:
        aa = flight["air_angles"]
        for kind, use in (("alpha", config.use_alpha), ("beta", config.use_beta)):
            if kind not in aa or not use:
                continue
            rr = rows(kind, [aa.t, aa[kind]], dropped)
            why = dead(rr[:, 1]) if len(rr) else "no finite sample"
            if why:
                warnings.append(f"air_angles.{kind} dropped: {why}")
            else:
                meas[kind] = rr

    scale, scale_fit = config.pitot_scale, None
    if isinstance(scale, str):
        if scale != "auto":
            raise FilterError(f"pitot_scale must be a number or 'auto', not {scale!r}")
        scale = 1.0
        if "pitot" in meas:
            scale_fit = estimate_airspeed_factor(
                meas.get("gps_vel"), meas["pitot"], meas.get("alpha"), meas.get("beta"),
                airspeed_min=config.airspeed_min,
            )  # fmt: skip
            scale = 1.0 / scale_fit["factor"]
            if scale_fit["warning"]:
                warnings.append(scale_fit["warning"].replace("airspeed_scale0", "pitot_scale"))
    elif not (math.isfinite(scale) and 0.2 <= scale <= 5.0):
        raise FilterError(f"pitot_scale must be between 0.2 and 5, not {scale!r}")
    if scale != 1.0 and "pitot" in meas:
        meas["pitot"] = meas["pitot"].copy()
        meas["pitot"][:, 1] /= scale

    att = None
    if "attitude" in flight and all(c in flight["attitude"] for c in ("roll", "pitch", "yaw")):
        at = flight["attitude"]
        ar_ = np.column_stack([at.t, at["roll"], at["pitch"], at["yaw"]]).astype(np.float64)
        ar_ = ar_[np.all(np.isfinite(ar_), axis=1)]
        ar_[:, 3] = np.unwrap(ar_[:, 3])  # interpolated below: no 2 pi jumps
        att = ar_ if len(ar_) else None

    info = {
        "dropped": dropped,
        "warnings": warnings,
        "imu": np.column_stack([t, acc]),
        "mag": mag_rows,
        "att": att,
        "baro_offset": info_baro_offset,
        "config": config,
        "gps_latency": float(latency),
        "gps_latency_estimate": latency_info,
        "pitot_scale": float(scale),
        "pitot_scale_fit": scale_fit,
    }
    inputs = {"t": t, "gyro": gyro, "accel": acc}
    return Prepared(inputs, meas, np.zeros(nx), np.eye(ne), np.zeros(N_PARAMS), info)


def _boxcar(t, y, grid, width):
    """Running mean of y(t) over ``width`` s centred on each grid time (trapezoid integral)."""
    cs = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    return (np.interp(grid + 0.5 * width, t, cs) - np.interp(grid - 0.5 * width, t, cs)) / width


def estimate_gps_latency(t_imu, accel, gps_vel, max_latency=0.5, smooth=1.0) -> dict:
    """GPS latency (s) from the log: the lag of the GPS acceleration behind the accelerometer.

    The norm of the specific force ``|f| = |a - g e3|`` does not depend on the attitude: the
    accelerometer reads it directly (``|accel|``, its bias ~0.1 m/s^2 aside), the GPS gives it
    as ``|dv/dt - g e3|`` from its differenced velocity (a running mean over one GPS period of
    the true one, centred between the two samples). Turns (load factor ``1 / cos(roll)``) and
    pull-ups make it vary by metres per second squared. The accelerometer is averaged over one
    GPS period too, both are smoothed by a ``smooth`` s running mean (the differenced GPS
    velocity is noisy: 0.1 m/s over 0.2 s is 0.7 m/s^2), and the lag is the peak of their
    normalised cross-correlation over 0 .. ``max_latency`` s on a 10 ms grid, refined by a
    parabola through the peak. On the simulated survey (seeds 1000-1003, latencies 0, 0.1,
    0.2 s) it is within 0.04 s of the truth.

    Returns
    -------
    dict
        ``latency`` (s, 0 when it cannot be estimated), ``correlation`` (the peak's),
        ``warning`` (why it fell back to 0, or None).
    """
    out = {"latency": 0.0, "correlation": math.nan, "warning": None}
    if gps_vel is None or len(gps_vel) < 20:
        out["warning"] = "gps_latency auto: too few GPS velocity rows; latency 0 s"
        return out
    tg = gps_vel[:, 0]
    dt = np.diff(tg)
    ok = dt > 0
    a = np.diff(gps_vel[:, 1:4], axis=0)[ok] / dt[ok, None]
    tc = 0.5 * (tg[1:] + tg[:-1])[ok]
    gps_f = np.linalg.norm(a - np.array([0.0, 0.0, G]), axis=1)
    imu_f = np.linalg.norm(accel, axis=1)
    h = 0.01
    margin = max_latency + smooth
    lo, hi = max(tc[0], t_imu[0]) + margin, min(tc[-1], t_imu[-1]) - margin
    if hi - lo < 30.0:
        out["warning"] = "gps_latency auto: under 30 s of GPS and IMU together; latency 0 s"
        return out
    grid = np.arange(lo, hi, h)
    period = float(np.median(dt[ok]))
    ai = _boxcar(grid, _boxcar(t_imu, imu_f, grid, period), grid, smooth)
    ai -= ai.mean()
    if not np.dot(ai, ai) > 0:
        out["warning"] = "gps_latency auto: constant specific force; latency 0 s"
        return out
    c = np.empty(int(round(max_latency / h)) + 1)
    for k in range(len(c)):
        g = _boxcar(grid, np.interp(grid + k * h, tc, gps_f), grid, smooth)
        g -= g.mean()
        c[k] = np.dot(ai, g) / math.sqrt(np.dot(ai, ai) * np.dot(g, g) + 1e-300)
    i = int(np.argmax(c))
    out["correlation"] = float(c[i])
    if c[i] < 0.6:
        out["warning"] = (
            f"gps_latency auto: the GPS and IMU accelerations correlate only {c[i]:.2f} "
            "(no turns or pull-ups?); latency 0 s"
        )
        return out
    frac = 0.0
    if 0 < i < len(c) - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        frac = 0.5 * (c[i - 1] - c[i + 1]) / den if den < 0 else 0.0
    out["latency"] = float(min(max((i + frac) * h, 0.0), max_latency))
    return out


def estimate_airspeed_factor(
    gps_vel,
    pitot,
    alpha=None,
    beta=None,
    airspeed_min=8.0,
    knot=10.0,
    sigma_step=0.05,
    sigma_fit=1.0,
) -> dict:
    """The pitot's airspeed factor ``k`` (airspeed = ``k`` pitot, ``k = 1 / s``) from the whole
    log, by a batch fit of the wind triangle's magnitude (offline; the scale of the realistic
    model's ``airspeed_scale0 = "auto"``).

    Why a batch fit: on a straight leg the scale trades against the wind along the track, so
    only the changes of heading tell it; a filter whose wind follows turbulence (the GM states)
    can explain those changes by the wind too, and drifts along that direction (10-30 % on
    the first straight leg, then 3-5 % low after it on the simulated survey). Here every turn
    of the flight constrains one ``k`` shared by all of it, against a smooth wind::

        k y_i c_i = |v_i - w(t_i)|,     c_i = sqrt(1 + tan^2 alpha_i + tan^2 beta_i)

    ``y`` the pitot (the body-x airspeed ``u_a``, eq. 22; ``c`` turns it into ``|v_a|`` with
    the vanes, eq. 10, when present), ``v`` the GPS velocity (latency already removed),
    ``w(t)`` linear between knots every ``knot`` s whose steps have a prior std
    ``sigma_step`` (m/s per knot, a random walk: the 30 s mean wind moves), residuals of
    ``sigma_fit`` m/s (turbulence and noise) with a soft-L1 loss. The pitot and vanes are
    averaged over each GPS interval first, only while the airspeed exceeds ``airspeed_min``.

    Returns
    -------
    dict
        ``factor`` (k; 1 when it cannot be fitted), ``std`` (its std from the fit's
        covariance, inflated by the residuals' autocorrelation: they are turbulence,
        correlated over seconds), ``heading_span`` (deg of course covered), ``warning``.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    out = {
        "factor": 1.0, "std": math.nan, "heading_span": 0.0, "residual_std": math.nan,
        "warning": None,
    }  # fmt: skip
    if gps_vel is None or pitot is None or len(gps_vel) < 20 or len(pitot) < 20:
        out["warning"] = "airspeed_scale0 auto: too few GPS velocity or pitot rows; scale 1"
        return out
    tg = gps_vel[:, 0]
    ok = (tg > pitot[0, 0]) & (tg < pitot[-1, 0])
    tg, v = tg[ok], gps_vel[ok, 1:4]
    if len(tg) < 20:
        out["warning"] = "airspeed_scale0 auto: the GPS and the pitot do not overlap; scale 1"
        return out
    period = float(np.median(np.diff(tg)))
    y = _boxcar(pitot[:, 0], pitot[:, 1], tg, period)
    c = np.ones(len(tg))
    for a in (alpha, beta):
        if a is not None and len(a) >= 2:
            c += np.tan(_boxcar(a[:, 0], a[:, 1], tg, period)) ** 2
    use = np.isfinite(y) & (y > airspeed_min) & np.all(np.isfinite(v), axis=1)
    tg, v, y = tg[use], v[use], (y * np.sqrt(c))[use]
    course = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
    span = angle_span_deg(np.radians(course))
    out["heading_span"] = span
    if len(tg) < 20 or span < 90.0:
        out["warning"] = (
            "airspeed_scale0 auto: the flight turns through under 90 deg of course, the scale "
            "is not observable; scale 1"
        )
        return out
    nk = max(2, int(math.ceil((tg[-1] - tg[0]) / knot)) + 1)
    tk = np.linspace(tg[0], tg[-1], nk)
    j = np.clip(np.searchsorted(tk, tg, side="right") - 1, 0, nk - 2)
    lam = (tg - tk[j]) / (tk[j + 1] - tk[j])
    n, p = len(tg), 1 + 3 * nk

    def wind(th):
        W = th[1:].reshape(nk, 3)
        return W[j] * (1.0 - lam)[:, None] + W[j + 1] * lam[:, None]

    def res(th):
        va = v - wind(th)
        r1 = (th[0] * y - np.linalg.norm(va, axis=1)) / sigma_fit
        W = th[1:].reshape(nk, 3)
        return np.concatenate([r1, (np.diff(W, axis=0) / sigma_step).ravel()])

    rows_i = np.repeat(np.arange(n), 7)
    ar3 = np.arange(3)
    cols_i = np.concatenate(
        [np.zeros((n, 1), int), 1 + 3 * j[:, None] + ar3, 4 + 3 * j[:, None] + ar3],
        axis=1,
    ).ravel()
    dr = np.arange(3 * (nk - 1))
    rows_r = np.concatenate([n + dr, n + dr])
    cols_r = np.concatenate([1 + dr, 4 + dr])

    def jac(th):
        va = v - wind(th)
        u = va / np.maximum(np.linalg.norm(va, axis=1), 1e-6)[:, None]
        vals = (
            np.concatenate([y[:, None], u * (1.0 - lam)[:, None], u * lam[:, None]], axis=1)
            / sigma_fit
        )
        rv = np.concatenate([-np.ones(len(dr)), np.ones(len(dr))]) / sigma_step
        return coo_matrix(
            (np.concatenate([vals.ravel(), rv]),
             (np.concatenate([rows_i, rows_r]), np.concatenate([cols_i, cols_r]))),
            shape=(n + len(dr), p),
        ).tocsr()  # fmt: skip

    th0 = np.zeros(p)
    th0[0] = float(np.median(np.linalg.norm(v, axis=1)) / np.median(y))
    fit = least_squares(res, th0, jac=jac, loss="soft_l1", f_scale=1.0, x_scale="jac")
    k = float(fit.x[0])
    J = fit.jac  # sparse: J^T J is p x p (hours of flight: thousands of knots, not J dense)
    JtJ = (J.T @ J).toarray() if hasattr(J, "toarray") else J.T @ J
    r = fit.fun[:n]
    # residual autocorrelation over the GPS samples: n / n_eff = 1 + 2 sum rho_l
    rc = r - r.mean()
    den = float(np.dot(rc, rc)) or 1.0
    infl = 1.0
    for lag in range(1, min(n // 4, int(60.0 / period))):
        rho = float(np.dot(rc[:-lag], rc[lag:])) / den
        if rho <= 0.05:
            break
        infl += 2.0 * rho
    s2 = float(np.sum(r**2)) / max(n - p, 1)
    try:
        cov = np.linalg.inv(JtJ) * s2 * infl
        std = float(math.sqrt(max(cov[0, 0], 0.0)))
    except np.linalg.LinAlgError:
        std = math.nan
    if not (math.isfinite(k) and 0.5 < k < 3.0 and math.isfinite(std)):
        out["warning"] = f"airspeed_scale0 auto: the fit failed (factor {k:.3g}); scale 1"
        return out
    out["factor"], out["std"] = k, std
    # the residuals' std (m/s): turbulence along the air velocity plus the averaged pitot noise
    out["residual_std"] = float(np.std(r) * sigma_fit)
    return out


def at_time(a, t0):
    """Row values of [t, ...] array ``a`` interpolated at t0 (held at the ends)."""
    return np.array([np.interp(t0, a[:, 0], a[:, 1 + j]) for j in range(a.shape[1] - 1)])


def window_mean(a, t0, width):
    w = (a[:, 0] >= t0) & (a[:, 0] <= t0 + width)
    return a[w, 1:].mean(axis=0) if w.any() else at_time(a, t0)


def euler_rot(roll, pitch, yaw):
    from windcli.geometry import euler_to_rotmat

    return np.asarray(euler_to_rotmat(roll, pitch, yaw), dtype=np.float64)


def initial_navigation(prep: Prepared, t0: float, config: FixedWingConfig):
    """The initial state of the fixed-wing filters at the first event, in the MEKF layout.

    Parameters
    ----------
    prep : Prepared
        From :func:`prepare` (its ``info`` holds the IMU, mag and attitude rows used here).
    t0 : float
        Time of the first event, s (log clock).
    config : FixedWingConfig
        Settings (``p0_std``, ``wind0``, ``mag_field``, ``init_window`` ...).

    Returns
    -------
    x0 : ndarray (19,)
        ``[q, v, x, w_b, a_b, w]``: attitude from the attitude stream (else TRIAD of the
        GPS-compensated specific force and the magnetometer, else level with the GPS course),
        GPS velocity and position at t0, zero biases, wind from ``wind0`` or the direct
        method (eq. 19) over ``init_window`` s.
    p0_var : ndarray (18,)
        The initial error variances, attitude as a left NED rotation vector (rad^2, per axis),
        then v, x, w_b, a_b, w (``p0_std`` squared; a wide yaw without a heading reference).
    b : ndarray (3,)
        The magnetic field reference, NED, T.
    """
    info, meas = prep.info, prep.measurements
    W = max(float(config.init_window), 1e-3)
    gp = meas["gps_pos"]
    gv = meas.get("gps_vel")
    v0 = at_time(gv, t0) if gv is not None and len(gv) else np.zeros(3)
    # NED acceleration over the window from the GPS velocity (compensates the TRIAD's
    # specific force when the aircraft is already manoeuvring)
    a_ned = np.zeros(3)
    if gv is not None and len(gv) >= 2:
        v1 = at_time(gv, t0 + W)
        a_ned = (v1 - v0) / W
    f_ned = a_ned - np.array([0.0, 0.0, G])
    f_body = window_mean(info["imu"], t0, W)
    mag = info["mag"]
    p0 = np.asarray(config.p0_std, dtype=np.float64)
    att_var = np.full(3, p0[0] ** 2)
    if info["att"] is not None:
        r, p_, y = at_time(info["att"], t0)
        R0 = euler_rot(r, p_, y)[0]
    elif mag is not None:
        m_ned = (
            np.asarray(config.mag_field, dtype=np.float64)
            if config.mag_field is not None
            else np.array([math.cos(config.mag_declination), math.sin(config.mag_declination), 0.0])
        )
        R0 = triad(-f_body, window_mean(mag, t0, W), -f_ned, m_ned)
    else:
        # no heading reference: level attitude from the specific force, yaw along the GPS
        # course (the crab angle unknown: a wide yaw uncertainty)
        yaw = math.atan2(v0[1], v0[0]) if np.hypot(v0[0], v0[1]) > 3.0 else 0.0
        m_ned = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        Ry = euler_rot(0.0, 0.0, yaw)[0]
        R0 = triad(-f_body, Ry.T @ m_ned, -f_ned, m_ned)
        att_var[2] = 0.5**2
    q0 = rot_to_quat(R0)
    q0 /= np.linalg.norm(q0)
    # magnetic field reference (T, NED)
    if config.mag_field is not None:
        b = np.asarray(config.mag_field, dtype=np.float64)
    elif mag is not None and info["att"] is not None:
        at = info["att"]
        tm = mag[:, 0]
        sel = (tm >= at[0, 0]) & (tm <= at[-1, 0])
        if not sel.any():
            sel = np.ones(len(tm), bool)
        Rm = euler_rot(*(np.interp(tm[sel], at[:, 0], at[:, j]) for j in (1, 2, 3)))
        b = np.einsum("nij,nj->i", Rm, mag[sel, 1:]) / np.count_nonzero(sel)
    elif mag is not None:
        # the first second's mean sample in NED (its strength and inclination), its
        # horizontal part turned to the declination (the TRIAD's own heading reference)
        b = R0 @ window_mean(mag, t0, W)
        h = math.hypot(b[0], b[1])
        b = np.array(
            [h * math.cos(config.mag_declination), h * math.sin(config.mag_declination), b[2]]
        )
    else:
        b = np.array([2.4e-5, 0.0, 4.0e-5])  # unused: no magnetometer updates
    # initial wind
    if config.wind0 is not None:
        w0 = np.asarray(config.wind0, dtype=np.float64)
    else:
        w0 = np.zeros(3)
        pt = meas.get("pitot")
        if pt is not None and gv is not None and len(gv):
            sel = (pt[:, 0] >= t0) & (pt[:, 0] <= t0 + W)
            if sel.any() and np.median(pt[sel, 1]) > config.airspeed_min:
                ts = pt[sel, 0]
                u = pt[sel, 1]
                al = meas.get("alpha")
                be = meas.get("beta")
                ta = np.interp(ts, al[:, 0], al[:, 1]) if al is not None and len(al) else 0.0 * u
                tb = np.interp(ts, be[:, 0], be[:, 1]) if be is not None and len(be) else 0.0 * u
                va = np.stack([u, u * np.tan(tb), u * np.tan(ta)], -1)
                vg = np.stack([np.interp(ts, gv[:, 0], gv[:, 1 + j]) for j in range(3)], -1)
                w0 = (vg - va @ R0.T).mean(axis=0)
    x0 = np.zeros(19)
    x0[0:4] = q0
    x0[4:7] = v0
    x0[7:10] = at_time(gp, t0)
    x0[16:19] = w0
    return x0, np.concatenate([att_var, np.repeat(p0[1:] ** 2, 3)]), b


# ----------------------------------------------------------------------------- numba model
@njit(cache=True, error_model="numpy")
def quat_mul(a, b):
    """Hamilton product a * b (scalar first)."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit(cache=True, error_model="numpy")
def quat_exp(th):
    """Unit quaternion of the rotation vector th (rad)."""
    a = math.sqrt(th[0] ** 2 + th[1] ** 2 + th[2] ** 2)
    q = np.empty(4)
    q[0] = math.cos(0.5 * a)
    s = 0.5 - a * a / 48.0 if a < 1e-6 else math.sin(0.5 * a) / a
    for i in range(3):
        q[1 + i] = s * th[i]
    return q


@njit(cache=True, error_model="numpy")
def propagate_state(xs, R, gyro, accel, p, dt, eg, ea):
    """Exact integration of eqs. 1-6 (zero noise) over dt with the sample held constant;
    ``eg, ea = exp(-dt / tau)`` of the two biases."""
    w0, w1, w2 = (gyro[0] - xs[10]) * dt, (gyro[1] - xs[11]) * dt, (gyro[2] - xs[12]) * dt
    f0, f1, f2 = accel[0] - xs[13], accel[1] - xs[14], accel[2] - xs[15]
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-8:  # series of the left-Jacobian coefficients
        c1 = 0.5 - th2 / 24.0
        c2 = 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        c1 = (1.0 - math.cos(th)) / th2
        c2 = (th - math.sin(th)) / (th2 * th)
    # J(phi) f = f + c1 phi x f + c2 phi x (phi x f)
    a0 = w1 * f2 - w2 * f1
    a1 = w2 * f0 - w0 * f2
    a2 = w0 * f1 - w1 * f0
    b0 = w1 * a2 - w2 * a1
    b1 = w2 * a0 - w0 * a2
    b2 = w0 * a1 - w1 * a0
    j0 = f0 + c1 * a0 + c2 * b0
    j1 = f1 + c1 * a1 + c2 * b1
    j2 = f2 + c1 * a2 + c2 * b2
    g = p[P_GRAV]
    for i in range(3):
        dvi = (R[i, 0] * j0 + R[i, 1] * j1 + R[i, 2] * j2) * dt
        ai = R[i, 0] * f0 + R[i, 1] * f1 + R[i, 2] * f2 + (g if i == 2 else 0.0)
        xs[7 + i] += xs[4 + i] * dt + 0.5 * ai * dt * dt
        xs[4 + i] += dvi
    xs[6] += g * dt
    for i in range(3):
        xs[10 + i] *= eg
        xs[13 + i] *= ea
    # q <- q * exp(phi), written out (no temporaries in the hot loop)
    th = math.sqrt(th2)
    c = math.cos(0.5 * th)
    sn = 0.5 - th2 / 48.0 if th < 1e-6 else math.sin(0.5 * th) / th
    e1, e2, e3 = sn * w0, sn * w1, sn * w2
    a0, a1, a2, a3 = xs[0], xs[1], xs[2], xs[3]
    q0 = a0 * c - a1 * e1 - a2 * e2 - a3 * e3
    q1 = a0 * e1 + a1 * c + a2 * e3 - a3 * e2
    q2 = a0 * e2 - a1 * e3 + a2 * c + a3 * e1
    q3 = a0 * e3 + a1 * e2 - a2 * e1 + a3 * c
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    xs[0], xs[1], xs[2], xs[3] = q0 * n, q1 * n, q2 * n, q3 * n


# ----------------------------------------------------------------------------- air data
# Work vector W (length 12) of the airspeed kinds: W[0:3] = v~ = v - w (NED), W[3:6] = v_a =
# R^T v~ (body), W[6:9] the body row c of H (c^T d v_a), W[9:12] E[v_a] (MEKF bias corrections).
@njit(cache=True, error_model="numpy")
def air_into(W, xs, R):
    """W[0:3] = v~ = v - w (NED), W[3:6] = v_a = R^T v~ (body, eqs. 19 and 22)."""
    for i in range(3):
        W[i] = xs[4 + i] - xs[16 + i]
    for i in range(3):
        W[3 + i] = R[0, i] * W[0] + R[1, i] * W[1] + R[2, i] * W[2]


@njit(cache=True, error_model="numpy")
def row_into(W, k, y, p):
    """The airspeed kind k at v_a = W[3:6]: writes the body row of H into W[6:9] (``e_1`` for
    the pitot, ``C^T`` for alpha and the linear beta, ``2 B v_a`` for the quadratic beta) and
    returns h (``u_a``, ``C v_a`` or ``v_a^T B v_a``; eqs. 22-26)."""
    u, v, w = W[3], W[4], W[5]
    W[6], W[7], W[8] = 0.0, 0.0, 0.0
    if k == 5:
        W[6] = 1.0
        return u
    s, co = math.sin(y), math.cos(y)
    if k == 6:
        W[6], W[8] = s, -co
        return s * u - co * w
    if p[P_BFORM] != 0.0:  # linear beta
        W[6], W[7] = s, -co
        return s * u - co * v
    b0, b1 = s * s, -co * co
    W[6], W[7] = 2.0 * b0 * u, 2.0 * b1 * v
    return b0 * u * u + b1 * v * v


@njit(cache=True, error_model="numpy")
def noise_jacobian_w(W, k, y, p):
    u, v, w = W[3], W[4], W[5]
    s, co = math.sin(y), math.cos(y)
    if k == 6:
        return -(co * u + s * w)
    if p[P_BFORM] != 0.0:
        return -(co * u + s * v)
    return -math.sin(2.0 * y) * (u * u + v * v)


@njit(cache=True, error_model="numpy")
def angle_noise_moments(k, u, v, p):
    """(b_n, var) of the transformed angle measurement of kind k (6 alpha, 7 beta) over the
    vane noise, at the body airspeed ``(u, v, w)`` (``v`` is ``w_a`` for alpha).

    ``b_n`` is the mean of ``c(z, angle(z) + n)`` at the true state: 0 for alpha (eq. 23) and
    the linear beta, ``1/2 (u^2 + v^2) cos(2 beta) (1 - e^{-2 s^2})`` for the quadratic beta
    (eq. 24; eq. 74 sets it to 0). ``var`` its variance: ``(u^2 + w^2)(1 - e^{-2 s^2}) / 2``
    for alpha (``u^2 + v^2`` for the linear beta), ``(u^2 + v^2)^2 / 4 (1/2 (1 + e^{-8 s^2}
    cos 4 beta) - e^{-4 s^2} cos^2 2 beta)`` for the quadratic beta (Appendix C, corrected:
    see :mod:`windcli.filters.mekf`)."""
    sig = p[P_RAL] if k == 6 else p[P_RBE]
    s2 = sig * sig
    if k == 6 or p[P_BFORM] != 0.0:
        return 0.0, (u * u + v * v) * 0.5 * (-math.expm1(-2.0 * s2))
    ss = u * u + v * v
    be = math.atan2(v, u)
    bias = 0.5 * ss * math.cos(2.0 * be) * (-math.expm1(-2.0 * s2))
    c2 = math.cos(2.0 * be)
    var = (
        ss
        * ss
        / 4.0
        * (0.5 * (1.0 + math.exp(-8.0 * s2) * math.cos(4.0 * be)) - math.exp(-4.0 * s2) * c2 * c2)
    )
    return bias, max(var, 0.0)


@njit(cache=True, error_model="numpy")
def measurement_row(k, r, gvel, gpos, mag, baro, pitot, alpha, beta, y):
    """``y`` <- the values of row ``r`` of measurement kind ``k`` (1-7, :data:`MEASUREMENTS`
    order), zero-padded to 3: the loop of every fixed-wing kernel reads its rows here."""
    src = gvel
    if k == 2:
        src = gpos
    elif k == 3:
        src = mag
    elif k == 4:
        src = baro
    elif k == 5:
        src = pitot
    elif k == 6:
        src = alpha
    elif k == 7:
        src = beta
    nc = src.shape[1] - 1
    for i in range(3):
        y[i] = src[r, 1 + i] if i < nc else 0.0


@njit(cache=True, error_model="numpy")
def lowpass_airspeed(lp, y, dt, tau):
    """One step of the flight-establishment low-pass (Section IV) of the pitot reading y (m/s)
    after dt s, time constant tau s (exact first-order hold); NaN ``lp`` starts it at y."""
    if math.isnan(lp):
        return y
    return lp + (y - lp) * (-math.expm1(-dt / tau))


# ----------------------------------------------------------------------------- Euler angles
@njit(cache=True, error_model="numpy")
def wrap_angle(a):
    """a wrapped into [-pi, pi) (rad)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy")
def euler_rot_into(R, roll, pitch, yaw):
    """R (body -> NED) of ZYX Euler angles (rad), written into the 3 x 3 work array R."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    R[0, 0], R[0, 1], R[0, 2] = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
    R[1, 0], R[1, 1], R[1, 2] = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
    R[2, 0], R[2, 1], R[2, 2] = -sp, sr * cp, cr * cp


@njit(cache=True, error_model="numpy")
def euler_to_quat_into(q, roll, pitch, yaw):
    """Hamilton quaternion (scalar first, body -> NED) of ZYX Euler angles, into q[0:4]."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy


@njit(cache=True, error_model="numpy")
def rot_to_euler_into(e, R):
    """ZYX Euler angles (rad) of R into e[0:3] (as :func:`windcli.filters.mekf._record`)."""
    e[0] = math.atan2(R[2, 1], R[2, 2])
    e[1] = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    e[2] = math.atan2(R[1, 0], R[0, 0])


@njit(cache=True, error_model="numpy")
def euler_rate_inverse_into(Wi, roll, pitch):
    """W^-1 (3 x 3): Euler-angle rates = W^-1 omega (body rate, rad/s), ZYX angles."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp, tp = math.cos(pitch), math.tan(pitch)
    Wi[0, 0], Wi[0, 1], Wi[0, 2] = 1.0, sr * tp, cr * tp
    Wi[1, 0], Wi[1, 1], Wi[1, 2] = 0.0, cr, -sr
    Wi[2, 0], Wi[2, 1], Wi[2, 2] = 0.0, sr / cp, cr / cp


# ----------------------------------------------------------------------------- unscented core
# Moved to :mod:`windcli.filters.unscented` (sigma points, wrapped means and covariances, the
# UKF and linear-KF updates, the split transform); the names stay reachable here, resolved on
# first use (unscented imports this module: no import cycle).
_UNSCENTED = (
    "ukf_weights",
    "cholesky_into",
    "sigma_points_into",
    "ut_mean_into",
    "ut_cov_into",
    "ukf_update",
    "ukf_work",
    "kf_select_update",
)


def __getattr__(name):
    if name in _UNSCENTED:
        from windcli.filters import unscented

        return getattr(unscented, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
