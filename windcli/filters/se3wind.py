"""The aerodynamic-model-free fixed-wing model of paper 002 and the loop ``fw-iekf`` / ``fw-ekf``.

State (eqs. 1-3): ``x = (X, R_IB, v_r, omega, V_w)``: NED position, attitude (Hamilton
quaternion, scalar first, body -> NED, kept unit), air-relative velocity in body axes (FRD),
body angular rate, wind in NED (blowing-to). Input ``u = (f_A, m_A)``: the specific
aerodynamic (+ thrust) force (m/s^2, body) and the specific moment ``I^-1 M_A`` (rad/s^2,
body). No aerodynamic model anywhere::

    X_dot     = R v_r + V_w                                 (1a)
    R_dot     = R S(omega)                                  (1b)
    v_r_dot   = v_r x omega + f_A + R^T g e3                (1c)
    omega_dot = I^-1 (I omega x omega) + m_A                (1d)
    V_w_dot   = 0                                           (1e)

Measurements (eq. 4), each its own asynchronous kind: ``gps_pos`` (X), ``attitude`` (R, from
the autopilot's attitude stream), ``airdata`` (v_r from the 5-hole probe, airspeed and both
air angles: ``v_r = V (cos a cos b, sin b, sin a cos b)``), ``gyro`` (omega).

Inputs from a real log (:func:`prepare`): ``f_A`` is the accelerometer's specific force (an
accelerometer measures exactly the non-gravitational acceleration, eq. 1c's ``f_A``).
``m_A = omega_dot - I^-1 (I omega x omega)`` (eq. 1d solved for m_A) needs the angular
acceleration, which no IMU logs: it is the first derivative of a Savitzky-Golay fit (local
quadratic over ``Config.m_a_window`` s) of the gyro, evaluated on a uniform grid at the median
IMU interval (vectorised, :func:`angular_acceleration`); ``omega`` in the Euler term is the
same fit's value. Differentiation amplifies the gyro's white noise (3e-3 rad/s at 100 Hz gives
0.095 rad/s^2 with the default 0.05 s window, 5 samples; 0.029 with 0.11 s), while a longer
window smooths the moment itself: in the paper's turbulence (0.3 s gusts) the fit's error is
6 % of m_A at 0.05 s, 26 % at 0.11 s, 52 % at 0.21 s (measured, see the tests), hence the
short default. Both errors are process noise on omega. The filter does not depend on m_A
much: the gyro update at every IMU sample pins omega, so ``q_omega`` need not cover the
differentiation noise.
``Config.inputs = "aero"`` takes f_A and m_A from a simulator's ``aero`` stream instead.

Symmetry (Section 3, Props. 1-2, checked numerically in ``tests/test_fw_invariant.py``):
``g = (X_g, R_g)`` acts by ``phi_g(x) = (X + X_g, R R_g^T, R_g v_r, R_g omega, V_w)``,
``psi_g(u) = (R_g f_A, R_g m_A)``, ``rho_g(y) = (y_X + X_g, y_R R_g^T, R_g y_v, R_g y_w)``.
Two remarks the paper does not make: (1) eq. 1d is invariant only if the inertia is transformed
as well, ``I -> R_g I R_g^T`` (the printed proof does so silently); with the MTD2's
anisotropic inertia the Euler term breaks the symmetry, so the omega block of the error
dynamics below depends on the attitude estimate. (2) The composition of these actions is
``(X_g + X_h, R_g R_h)``: the group is R^3 x SO(3) (a direct product, SE(3) as a set).

Errors (both modes; error vector ``xi = (dX, th, dv, dw, dV)``, 15, the paper's order):

* ``MODE_INVARIANT`` (``fw-iekf``): the left-invariant error ``phi_gamma(x_hat)(x) -
  phi_gamma(x_hat)(x_hat)`` with the moving frame ``gamma(x) = (-X, R)`` (normalisation
  ``phi_gamma(x)(x) = (0, I, R v_r, R omega, V_w)``), the attitude part as a rotation vector
  on SO(3) instead of the Euler angles of eq. 9::

      X = X_hat + dX,  R = exp(S(th)) R_hat,  v_r = v_r_hat + R_hat^T dv,
      omega = omega_hat + R_hat^T dw,  V_w = V_w_hat + dV

  ``th``, ``dv``, ``dw`` are NED vectors; the error is unchanged when ``phi_g`` acts on both
  the state and its estimate.
* ``MODE_MULTIPLICATIVE`` (``fw-ekf``): conventional errors, additive on the vectors and a
  body-frame rotation vector on the attitude (``R = R_hat exp(S(th))``), windcli's usual EKF.

Linearised error dynamics ``xi_dot = A xi`` (eq. 11 derived again; the printed matrix is
garbled: it has a sixth block row, ``R_gamma`` factors where the error frame cancels, and no
gravity coupling, which any attitude error must produce), with ``I_v = R_hat v_r_hat`` and
``I_w = R_hat omega_hat`` (NED), ``M(w) = I^-1 (S(I w) - S(w) I)`` the Jacobian of the Euler
term. Invariant::

    dX_dot = -S(I_v) th + dv + dV
    th_dot = dw
    dv_dot = S(g e3) th + S(I_v) dw          (the dv terms cancel exactly)
    dw_dot = R_hat (S(omega_hat) + M(omega_hat)) R_hat^T dw
    dV_dot = 0

Conventional::

    dX_dot = -R_hat S(v_r_hat) th + R_hat dv + dV
    th_dot = -S(omega_hat) th + dw
    dv_dot = S(R_hat^T g e3) th - S(omega_hat) dv + S(v_r_hat) dw
    dw_dot = M(omega_hat) dw
    dV_dot = 0

The invariant ``A`` depends only on invariants (``I_v``, ``g``, and the omega block, which
is invariant when the inertia is transformed with the state); the conventional one on the
attitude itself. Innovations: the invariant output error ``E = rho_gamma(x_hat)(y) -
rho_gamma(x_hat)(h(x_hat))``: ``y_X - X_hat``, ``log(y_R R_hat^T)``, ``R_hat (y_v - v_hat)``,
``R_hat (y_w - omega_hat)``; conventional: ``y_X - X_hat``, ``log(R_hat^T y_R)``, ``y_v -
v_hat``, ``y_w - omega_hat``. Both are exactly (not only to first order) the matching error
block, so ``H`` is the constant selection of eq. 12 in both modes.

Noise (Section 5 defaults): ``Q = diag(0, 0, 0.01^2 I, 0.001^2 I, 0.05^2 I)`` read as
spectral densities (``P += Q dt``, so the result does not depend on the IMU rate), ``R =
0.01^2 I`` for each kind (the paper's ``R = 0.01^2 I_18`` counts the attitude as the 9 entries
of R_IB; here it is the 3 of the rotation vector), ``P(0) = I``. Every block of Q and every
body-frame R is isotropic, hence the same in the NED (invariant) and body (conventional) error
frames: the two filters share Q, R and P0 exactly, as Section 5 requires.

Loop: one Euler step of the state per input interval (sub-stepped to ``max_step``), exact
rotation over the step; ``P <- Phi P Phi^T + Q dt`` with ``Phi = I + A dt`` over A's
structural non-zeros (found once at a generic state); the selection H makes the update a
block read of P; Joseph form expanded as in :mod:`windcli.filters.quadrotor` (no ``15 x 15``
product); optional chi-square gate (off by default: the paper has none, and with its 1 cm GPS
noise every real GPS fix would fail it); the kernel stops at the first non-finite state or
covariance. No heap allocation per event.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from windcli.filters.common import (
    apply_preset,
    finite,
    gate_threshold,
    gps_ned,
    joseph3,
    kernel_outputs,
    propagate_sparse,
    quat_mul_exp,
    quat_rot,
    quat_rot_into,
    skew_into,
    sparse_pattern,
)
from windcli.filters.runner import FilterError, Prepared

MODE_INVARIANT, MODE_MULTIPLICATIVE = 0, 1
G = 9.80665  # m/s^2, the simulator's and windcli's gravity

NEEDS = ("imu", "gps", "attitude", "airspeed", "air_angles")
INPUTS = ("f_a", "m_a")
MEASUREMENTS = ("gps_pos", "attitude", "airdata", "gyro")
MEAS_DIMS = (3, 3, 3, 3)
#: what to try when a kind is flagged (windcli.filters.health): the paper's noise defaults
#: (sigma_v = 0.01 for every measurement, its simulated 1 cm GPS) are far below real sensors';
#: the realistic model (the default) reads them from the log
HEALTH_HINTS = {
    "gps_pos": "the GPS noise gps_pos_std (0.01 m in the paper model: its simulated GPS) is far "
    'below a real receiver\'s: use model = "realistic" or set it in --config (e.g. '
    "gps_pos_std = [1.0, 1.0, 2.0]); else GPS latency",
    "attitude": "the logged attitude is noisier than attitude_std (0.01 rad in the paper "
    'model): set a larger attitude_std (e.g. 0.03), "auto", or use_attitude = false in '
    "--config",
    "airdata": "the probe's air-relative velocity is noisier than vr_std (0.01 m/s in the paper "
    "model), or the pitot has a scale error or a vane an offset: set a larger vr_std (e.g. "
    '1.0), "auto", pitot_scale = "auto" in --config, or use_airdata = false',
    "gyro": "the gyro is noisier than gyro_std (0.01 rad/s in the paper model) or the moment "
    'model misses: set a larger gyro_std (e.g. 0.03) or "auto" in --config',
}
STATES = ("pos_n", "pos_e", "pos_d", "roll", "pitch", "yaw", "vr_x", "vr_y", "vr_z") + (
    "omega_x",
    "omega_y",
    "omega_z",
    "wind_n",
    "wind_e",
    "wind_d",
)
STATE_UNITS = ("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3 + ("m/s",) * 3
NX = 16  # internal state: X, q (4), v_r, omega, V_w
NE = 15  # error state: dX, th, dv, dw, dV

P_G, P_INERTIA, P_IINV = 0, 1, 10
P_QPOS, P_QATT, P_QVR, P_QOM, P_QWIND = 19, 20, 21, 22, 23
P_RPOS, P_RATT, P_RVR, P_ROM = 24, 27, 28, 29
P_GATE, P_MAXSTEP, P_MODE, P_GATE_RECOVER, P_GATE_START = 30, 34, 35, 36, 37
P_GUST = 38  # q_gust: the wind drive that also moves v_r (-R^T n_w), m/s/sqrt(s)
P_RVRY = 39  # std of the probe's body-y component (vr_std, or larger without a beta vane)
P_RVRZ = 40  # ... and body-z (the probe's body-x std is P_RVR)
P_RVR_AXES = (P_RVR, P_RVRY, P_RVRZ)
#: the attitude's noise per body axis (rad); P_RATT holds their RMS (the isotropic value)
P_RATTX, P_RATTY, P_RATTZ = 41, 42, 43
P_RATT_AXES = (P_RATTX, P_RATTY, P_RATTZ)
N_PARAMS = 44
#: the realistic model's v_r drive (m/s/sqrt(s)): an accelerometer bias of ~0.2 m/s^2 (the
#: survey's Table 2 drift, stationary std 0.22) with no state of its own
REALISTIC_Q_VR = 0.3
#: ... and attitude drive (rad/sqrt(s)): with none (the paper's) the attitude gain decays
#: while an unmodelled gyro bias (0.006 rad/s on the survey) drifts it; survey tuning seeds
#: 0-9: attitude NEES 12 (3 dof) -> 1.9, Euler RMSE 0.33 -> 0.26 deg, the wind unchanged
REALISTIC_Q_ATT = 0.01
#: pitot_scale = "auto" applies the fitted scale only when it is this many stds from 1
PITOT_SCALE_SIGNIFICANCE = 2.0

#: the MTD2 of paper 002 Appendix A, Table 1 (kg, kg m^2); also calibration/mtd2.toml
MTD2_PROFILE = {"mass": 3.311, "Ixx": 0.319, "Iyy": 0.267, "Izz": 0.471, "Ixz": 0.024}

#: the deliberately bad initial estimate of Section 5: X0 (m), Theta0 (roll, pitch, yaw, rad,
#: eq. 10), v0 (m/s), omega0 (rad/s), V_w0 (m/s)
PAPER_INITIAL = {
    "pos": (0.0, 0.0, -200.0),
    "euler": (4 * math.pi / 3, 5 * math.pi / 4, 7 * math.pi / 6),
    "vr": (-20.0, 5.0, 50.0),
    "omega": (5.0, -5.0, 1.0),
    "wind": (-25.0, -10.0, 15.0),
}


@dataclass
class Config:
    """fw-iekf / fw-ekf settings; defaults from paper 002 Section 5 and Appendix A.

    Attributes
    ----------
    model : str
        ``"realistic"`` (default) or ``"paper"``: the defaults of ``q_vr``, ``q_omega``,
        ``q_gust``, ``gps_pos_std``, ``attitude_std``, ``vr_std``, ``gyro_std`` left as None
        (:data:`SE3_PRESETS`). The paper's (Section 5: a 1 cm GPS, no gust drive) cannot
        follow turbulence and flags every real log; the realistic one reads the noise levels
        and the gust drive from the log (``"auto"``).
    q_pos, q_att : float
        Process noise on position (m/sqrt(s)) and attitude (rad/sqrt(s)); 0 in Section 5.
        The realistic model's q_att (:data:`REALISTIC_Q_ATT`) covers a gyro bias the model
        has no state for.
    q_vr : float or None
        On v_r (m/s/sqrt(s)), sigma_vr = 0.01 (paper); the realistic model's
        covers an accelerometer bias the model has no state for.
    q_omega : float
        On omega (rad/s/sqrt(s)), sigma_omega = 0.001.
    q_wind : float
        Wind random walk (m/s/sqrt(s)), sigma_Vw = 0.05.
    q_gust : float
        A second wind drive, m/s/sqrt(s), that moves the air velocity too (``v_r`` by
        ``-R^T n_w``: a gust changes the air-relative velocity before any force acts; eq. 1c
        holds only for a constant wind). 0: the paper's model. ``"auto"`` (the realistic
        model): the direct wind triangle's random-walk rate at the filter's time scale
        (:func:`windcli.filters.autotune.gust_intensity`): 0.1-0.3 in a steady wind, ~9 in the
        helix's turbulence.
    gps_pos_std : tuple or "auto"
        GPS position noise N, E, D (m); sigma_v = 0.01. ``"auto"``: from the log, at least
        :data:`AUTO_FLOORS` (a receiver's error is coloured: its white part understates it).
    pitot : str
        What the airspeed column measures: ``"airspeed"`` (default) the air-relative speed
        ``V``; ``"body_x"`` its body-x component ``u = V cos(alpha) cos(beta)`` (paper 000
        eq. 15: windcli's survey simulator).
    pitot_scale : float or "auto"
        The pitot reads ``pitot_scale`` times the airspeed: its rows are divided by it (1 in
        the paper model). ``"auto"`` (the realistic model): the batch wind-triangle fit of the
        whole log (:func:`windcli.filters.fixedwing.estimate_airspeed_factor`; real pitots
        read 10-30 % low), applied where it is more than :data:`PITOT_SCALE_SIGNIFICANCE`
        stds from 1, reported in the estimates' ``auto`` metadata.
    beta_missing_std : float or None
        Without a sideslip vane: beta = 0 in the probe's v_r and this std (rad) on it (the
        body-y noise becomes ``hypot(vr_std, V beta_missing_std)``), said in the warnings;
        None: refuse such a log.
    attitude_std : float, (x, y, z) or "auto"
        Noise of the attitude (rad, rotation vector), one value or per body axis; sigma_v =
        0.01. ``"auto"`` (the realistic model): per body axis from the log
        (:mod:`windcli.filters.autotune`), each at least :data:`AUTO_FLOORS`.
    gyro_std : float or "auto"
        Noise of the gyro (rad/s); sigma_v = 0.01. ``"auto"``: the white-noise level read
        from the log (the RMS over the axes), at least :data:`AUTO_FLOORS`.
    vr_std : float, (x, y, z) or "auto"
        Noise of the probe's v_r (m/s), one value or per body axis (the pitot sets x, the
        vanes ``V sigma_beta`` y and ``V sigma_alpha`` z); sigma_v = 0.01. ``"auto"``: per
        axis from the log.
    p0_std : tuple
        Initial std of the error blocks X (m), attitude (rad), v_r (m/s), omega (rad/s),
        V_w (m/s): P(0) = I.
    use_gps, use_attitude, use_airdata, use_gyro : bool
        Which measurement kinds to apply (each works alone).
    inputs : str
        ``"imu"``: f_A from the accelerometer, m_A from the differentiated gyro (a real log);
        ``"aero"``: the ``aero`` stream of a simulation (f_a_*, m_a_*).
    m_a_window : float
        Savitzky-Golay window for the angular acceleration (s); 0.05 s = 5 samples at 100 Hz
        (the trade-off between gyro noise and smoothing the gusts: module notes).
    m_a_polyorder : int
        Its polynomial order.
    profile : str or None
        Vehicle profile TOML (``[vehicle] mass``, ``[inertia] Ixx Iyy Izz Ixz``) replacing the
        mass and inertia below, e.g. ``calibration/mtd2.toml``.
    mass, Ixx, Iyy, Izz, Ixz : float
        MTD2 (Table 1): kg and kg m^2, ``I = [[Ixx, 0, -Ixz], [0, Iyy, 0], [-Ixz, 0, Izz]]``.
        The mass is part of the profile but unused: f_A and m_A are specific quantities.
    x0_pos, x0_euler, x0_vr, x0_omega, x0_wind : tuple or None
        Initial estimate (NED m, ZYX roll/pitch/yaw rad, body m/s, body rad/s, NED m/s); None
        takes it from the log at the first event (GPS, attitude, probe, gyro; wind = GPS
        velocity - R v_r, or 0 without GPS velocity). :data:`PAPER_INITIAL` is Section 5's.
    gate_probability : float
        Reject an update whose NIS exceeds the chi-square(3) quantile of ``1 - p``; 0: no gate.
    gate_start : float
        No gate in the first seconds (s).
    gate_recover : float
        After this many seconds of rejections of one kind (and at least 3), apply the next one
        ungated (0: never), so that a filter far off does not lock itself out.
    max_step : float
        Longest propagation step (s).
    """

    model: str = "realistic"
    q_pos: float = 0.0
    q_att: float | None = None  # type: ignore[assignment]
    q_vr: float | None = None  # type: ignore[assignment]
    q_omega: float | None = None  # type: ignore[assignment]
    q_wind: float = 0.05
    q_gust: float | str | None = None  # type: ignore[assignment]
    gps_pos_std: tuple[float, float, float] | str | None = None  # type: ignore[assignment]
    attitude_std: float | tuple[float, float, float] | str | None = None  # type: ignore[assignment]
    vr_std: float | tuple[float, float, float] | str | None = None  # type: ignore[assignment]
    beta_missing_std: float | None = math.radians(3.0)
    pitot: str = "airspeed"
    pitot_scale: float | str | None = None  # type: ignore[assignment]
    gyro_std: float | str | None = None  # type: ignore[assignment]
    p0_std: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 1.0)
    use_gps: bool = True
    use_attitude: bool = True
    use_airdata: bool = True
    use_gyro: bool = True
    inputs: str = "imu"
    m_a_window: float = 0.05
    m_a_polyorder: int = 2
    profile: str | None = None
    mass: float = MTD2_PROFILE["mass"]
    Ixx: float = MTD2_PROFILE["Ixx"]
    Iyy: float = MTD2_PROFILE["Iyy"]
    Izz: float = MTD2_PROFILE["Izz"]
    Ixz: float = MTD2_PROFILE["Ixz"]
    x0_pos: tuple[float, float, float] | None = None
    x0_euler: tuple[float, float, float] | None = None
    x0_vr: tuple[float, float, float] | None = None
    x0_omega: tuple[float, float, float] | None = None
    x0_wind: tuple[float, float, float] | None = None
    gate_probability: float = 0.0
    gate_start: float = 0.0
    gate_recover: float = 1.0
    max_step: float = 0.02

    def __post_init__(self):
        apply_preset(self, SE3_PRESETS)
        if self.pitot not in ("airspeed", "body_x"):
            raise FilterError(f"pitot must be 'airspeed' or 'body_x', not {self.pitot!r}")
        for k in AUTO_SETTINGS:
            v = getattr(self, k)
            if isinstance(v, str) and v != "auto":
                raise FilterError(f'{k} must be a number or "auto", not {v!r}')

    def has_auto(self) -> bool:
        """Whether a setting is still ``"auto"`` (resolved from the log by :func:`prepare`)."""
        return any(getattr(self, k) == "auto" for k in AUTO_SETTINGS)


#: ``model = "paper"``: Section 5's Q and R. ``model = "realistic"`` (default): the gust
#: drive (``q_gust``: the paper's model cannot follow turbulence, module docstring), a v_r
#: drive for the accelerometer bias, and every noise level, the gust drive and the pitot
#: scale read from the log (``"auto"``, :func:`resolve_auto`). Helix report seeds
#: 1000-1019 (benchmarks/helix_campaign.py, probe rate, after 10 s): 0.22 / 0.23 / 0.26 m/s
#: N/E/D against 2.96 / 3.19 / 3.80 (paper); NEES 1.2 (3 dof); NIS/dim 0.9 / 2.2 / 1.0 / 1.6.
SE3_PRESETS: dict[str, dict] = {
    "paper": {
        "q_att": 0.0, "q_vr": 0.01, "q_omega": 0.001, "q_gust": 0.0,
        "gps_pos_std": (0.01, 0.01, 0.01), "attitude_std": 0.01, "vr_std": 0.01,
        "gyro_std": 0.01, "pitot_scale": 1.0,
    },
    "realistic": {
        "q_att": REALISTIC_Q_ATT, "q_vr": REALISTIC_Q_VR, "q_omega": 0.1, "q_gust": "auto",
        "gps_pos_std": "auto", "attitude_std": "auto", "vr_std": "auto", "gyro_std": "auto",
        "pitot_scale": "auto",
    },
}  # fmt: skip
#: the settings that may be "auto"
AUTO_SETTINGS = ("q_gust", "gps_pos_std", "attitude_std", "vr_std", "gyro_std", "pitot_scale")
#: the least noise "auto" assumes: where the signal is far rougher than the noise (turbulence
#: at the probe rate) the nugget is unresolved (near 0); a GPS's white part understates its
#: coloured error. Probe m/s, attitude rad, gyro rad/s, GPS m (N, E, D).
AUTO_FLOORS = {"vr_std": 0.1, "attitude_std": 0.005, "gyro_std": 0.003,
               "gps_pos_std": (0.5, 0.5, 1.0)}  # fmt: skip


# ----------------------------------------------------------------------------- profile
def load_profile(path) -> dict[str, float]:
    """Mass (kg) and inertia (kg m^2) of a vehicle profile TOML (``calibration/mtd2.toml``)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            d = tomllib.load(f)
        out = {"mass": float(d["vehicle"]["mass"])}
        out.update({k: float(d["inertia"][k]) for k in ("Ixx", "Iyy", "Izz", "Ixz")})
    except FileNotFoundError:
        raise FilterError(f"{p}: vehicle profile not found") from None
    except (KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as e:
        raise FilterError(
            f"{p}: not a vehicle profile ([vehicle] mass, [inertia] Ixx Iyy Izz Ixz): {e}"
        ) from None
    return out


def inertia_matrix(config: Config) -> np.ndarray:
    """The inertia tensor (kg m^2, body FRD) of the config's profile."""
    v = load_profile(config.profile) if config.profile else {
        k: getattr(config, k) for k in ("Ixx", "Iyy", "Izz", "Ixz")
    }  # fmt: skip
    return np.array([[v["Ixx"], 0.0, -v["Ixz"]], [0.0, v["Iyy"], 0.0], [-v["Ixz"], 0.0, v["Izz"]]])


def params_array(config: Config, mode: int, inertia=None) -> np.ndarray:
    """The kernel's float64 parameter array (``inertia`` overrides the config's tensor)."""
    if config.has_auto():
        raise FilterError(
            'params_array needs numbers: resolve the "auto" settings first '
            "(resolve_auto, done by prepare)"
        )
    p = np.zeros(N_PARAMS)
    p[P_G] = G
    J = inertia_matrix(config) if inertia is None else np.asarray(inertia, dtype=np.float64)
    if not np.all(np.linalg.eigvalsh(0.5 * (J + J.T)) > 0):
        raise FilterError(f"the inertia tensor is not positive definite: {J.tolist()}")
    p[P_INERTIA : P_INERTIA + 9] = J.ravel()
    p[P_IINV : P_IINV + 9] = np.linalg.inv(J).ravel()
    p[P_QPOS], p[P_QATT], p[P_QVR] = config.q_pos, config.q_att, config.q_vr
    p[P_QOM], p[P_QWIND] = config.q_omega, config.q_wind
    p[P_RPOS : P_RPOS + 3] = config.gps_pos_std
    vr = np.broadcast_to(np.asarray(config.vr_std, dtype=np.float64), (3,))
    att = np.broadcast_to(np.asarray(config.attitude_std, dtype=np.float64), (3,))
    p[P_RATT], p[P_RVR], p[P_ROM] = math.sqrt(float(np.mean(att**2))), vr[0], config.gyro_std
    p[P_RATTX : P_RATTZ + 1] = att
    p[P_GATE : P_GATE + 4] = gate_threshold(config.gate_probability)
    p[P_MAXSTEP] = config.max_step
    p[P_MODE] = mode
    p[P_GATE_RECOVER] = config.gate_recover
    p[P_GATE_START] = config.gate_start
    p[P_GUST] = config.q_gust
    p[P_RVRY], p[P_RVRZ] = vr[1], vr[2]
    return p


# ----------------------------------------------------------------------------- prepare
def angular_acceleration(t, gyro, window: float, polyorder: int = 2):
    """Smoothed rate and its derivative (rad/s, rad/s^2) at the times ``t`` (vectorised).

    A Savitzky-Golay fit (local polynomial of ``polyorder`` over ``window`` seconds, an odd
    number of samples) on a uniform grid at the median sampling interval (a real log's
    timestamps jitter; the fit needs even spacing), interpolated back to ``t``.
    """
    from scipy.signal import savgol_filter

    t = np.asarray(t, dtype=np.float64)
    gyro = np.asarray(gyro, dtype=np.float64)
    if len(t) < 2:
        return gyro.copy(), np.zeros_like(gyro)
    h = float(np.median(np.diff(t)))
    if not h > 0:
        raise FilterError("the imu stream's time does not increase")
    n = int(round((t[-1] - t[0]) / h)) + 1
    tg = t[0] + h * np.arange(n)
    g = np.stack([np.interp(tg, t, gyro[:, i]) for i in range(3)], -1)
    win = max(polyorder + 2, int(round(window / h)) | 1)
    if win % 2 == 0:
        win += 1
    if win > n:
        return gyro.copy(), np.zeros_like(gyro)
    w = savgol_filter(g, win, polyorder, axis=0)
    wd = savgol_filter(g, win, polyorder, deriv=1, delta=h, axis=0)
    back = np.stack([np.interp(t, tg, w[:, i]) for i in range(3)], -1)
    backd = np.stack([np.interp(t, tg, wd[:, i]) for i in range(3)], -1)
    return back, backd


def specific_moment(omega, omega_dot, inertia) -> np.ndarray:
    """m_A = omega_dot - I^-1 (I omega x omega), eq. 1d solved for m_A (rad/s^2, (n, 3))."""
    Iw = omega @ np.asarray(inertia).T
    return omega_dot - np.linalg.solve(inertia, np.cross(Iw, omega).T).T


def _stack(stream, cols):
    missing = [c for c in cols if c not in stream]
    if missing:
        raise FilterError(
            f"the {stream.name} stream lacks column(s) {', '.join(missing)} "
            f"(it has: {', '.join(c for c in stream.columns if c != 't')})"
        )
    return np.stack([np.asarray(stream[c], dtype=np.float64) for c in cols], -1)


def airdata_vr(
    flight, beta_missing_std=None, pitot: str = "airspeed", scale: float = 1.0
) -> np.ndarray:
    """``(t, v_r)`` rows from the probe: airspeed and both air angles (eq. 4's v_r).

    ``v_r = V (cos a cos b, sin b, sin a cos b)`` (body FRD, alpha = atan(w/u), beta =
    asin(v/V)); the airspeed is interpolated to the air-angle times, and an angle sample
    farther than two airspeed intervals from any airspeed sample is dropped. Without a beta
    column and with ``beta_missing_std`` (rad) given, beta = 0 (the caller widens the body-y
    noise by ``V beta_missing_std``). ``pitot = "body_x"``: the airspeed column is ``u``, and
    ``V = u / (cos a cos b)``.
    """
    ang = flight["air_angles"]
    no_beta = "beta" not in ang and "alpha" in ang and beta_missing_std is not None
    if "alpha" not in ang or ("beta" not in ang and not no_beta):
        miss = " and ".join(c for c in ("alpha", "beta") if c not in ang)
        raise FilterError(
            f"fw filters need the air angles: the air_angles stream lacks {miss} "
            "(v_r = V (cos a cos b, sin b, sin a cos b) needs alpha, and beta unless "
            "beta_missing_std is set)"
        )
    if no_beta:
        a_only = _stack(ang, ("alpha",))
        ab = np.column_stack([a_only[:, 0], np.zeros(len(a_only))])
    else:
        ab = _stack(ang, ("alpha", "beta"))
    ta = np.asarray(ang.t, dtype=np.float64)
    asp = flight["airspeed"]
    tv = np.asarray(asp.t, dtype=np.float64)
    V = _stack(asp, ("airspeed",))[:, 0]
    okv = np.isfinite(V) & np.isfinite(tv)
    tv, V = tv[okv], V[okv]
    if len(tv) == 0:
        raise FilterError("the airspeed stream has no finite sample")
    Vi = np.interp(ta, tv, V, left=np.nan, right=np.nan)
    if len(tv) > 1:
        j = np.clip(np.searchsorted(tv, ta), 1, len(tv) - 1)
        gap = np.minimum(np.abs(ta - tv[j - 1]), np.abs(tv[j] - ta))
        Vi[gap > 2.0 * float(np.median(np.diff(tv)))] = np.nan
    a, b = ab[:, 0], ab[:, 1]
    Vi = Vi / scale
    if pitot == "body_x":
        Vi = Vi / (np.cos(a) * np.cos(b))
    vr = Vi[:, None] * np.stack([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)], -1)
    if np.isfinite(vr).all(axis=1).sum() < 2:
        # the air-relative velocity is these filters' only wind measurement: without it the
        # wind state keeps its prior and drifts with the gyro integration, a made-up wind
        raise FilterError(
            "fw filters need the air-relative velocity, and no air-angle sample has a finite "
            "alpha" + ("" if no_beta else " and beta") + " with an airspeed beside it (a vane "
            "that logged nothing?)"
        )
    return np.column_stack([ta, vr])


def attitude_quat(flight) -> np.ndarray:
    """``(t, q)`` rows (Hamilton, body -> NED) from the attitude stream (q* or roll/pitch/yaw)."""
    from windcli.geometry import euler_to_quat

    att = flight["attitude"]
    if all(f"q{c}" in att for c in "wxyz"):
        q = _stack(att, tuple(f"q{c}" for c in "wxyz"))
    else:
        e = _stack(att, ("roll", "pitch", "yaw"))
        q = np.asarray(euler_to_quat(e[:, 0], e[:, 1], e[:, 2]), dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.column_stack([np.asarray(att.t, dtype=np.float64), q])


def prepare(flight, calibration, config: Config, mode: int) -> Prepared:
    """Inputs f_A, m_A at the IMU (or aero) times; the four measurement kinds; x0, P0, params.

    ``calibration`` is ignored (None from ``windcli estimate``): the vehicle profile is the
    config's (``profile`` or the MTD2 defaults).
    """
    inertia = inertia_matrix(config)
    imu = flight["imu"]
    t_imu = np.asarray(imu.t, dtype=np.float64)
    gyro = _stack(imu, ("gyro_x", "gyro_y", "gyro_z"))
    if config.inputs == "aero":
        if "aero" not in flight:
            raise FilterError("inputs='aero' needs the aero stream (a windcli simulation's)")
        ae = flight["aero"]
        t = np.asarray(ae.t, dtype=np.float64)
        f_a = _stack(ae, ("f_a_x", "f_a_y", "f_a_z"))
        m_a = _stack(ae, ("m_a_x", "m_a_y", "m_a_z"))
    elif config.inputs == "imu":
        t = t_imu
        f_a = _stack(imu, ("accel_x", "accel_y", "accel_z"))
        okg = np.all(np.isfinite(gyro), axis=1)
        w, wd = angular_acceleration(t[okg], gyro[okg], config.m_a_window, config.m_a_polyorder)
        m_a = np.full_like(gyro, np.nan)
        m_a[okg] = specific_moment(w, wd, inertia)
    else:
        raise FilterError(f"inputs must be 'imu' or 'aero', not {config.inputs!r}")
    ok = np.all(np.isfinite(f_a), axis=1) & np.all(np.isfinite(m_a), axis=1) & np.isfinite(t)
    dropped = {"input": int(np.count_nonzero(~ok))}
    t, f_a, m_a = t[ok], f_a[ok], m_a[ok]
    if len(t) == 0:
        raise FilterError("no finite input sample (accelerometer / angular acceleration)")
    tg, pos = gps_ned(flight)
    gps = flight["gps"]
    gv = None
    if all(f"vel_{c}" in gps for c in "ned"):
        gv = np.column_stack([gps.t] + [gps[f"vel_{c}"] for c in "ned"]).astype(np.float64)
        gv = gv[np.all(np.isfinite(gv), axis=1)]
    scale, scale_info, scale_warn = _pitot_scale(flight, config, gv)
    raw = {
        "gps_pos": np.column_stack([tg, pos]),
        "attitude": attitude_quat(flight),
        "airdata": airdata_vr(flight, config.beta_missing_std, config.pitot, scale),
        "gyro": np.column_stack([t_imu, gyro]),
    }
    use = {
        "gps_pos": config.use_gps,
        "attitude": config.use_attitude,
        "airdata": config.use_airdata,
        "gyro": config.use_gyro,
    }
    meas = {}
    for k, a in raw.items():
        okm = np.all(np.isfinite(a), axis=1)
        dropped[k] = int(np.count_nonzero(~okm))
        raw[k] = a[okm]
        if use[k]:
            meas[k] = raw[k]
    info = {"dropped": dropped, "raw": raw, "gps_v": gv, "mode": int(mode), "inertia": inertia}
    info["warnings"] = list(scale_warn)
    no_beta = "beta" not in flight["air_angles"]
    if config.has_auto():
        config, info["attrs"], warn = resolve_auto(config, raw, gv, no_beta)
        info["warnings"] += warn
    if scale_info is not None:
        info.setdefault("attrs", {}).setdefault("auto", {})["pitot_scale"] = scale_info
    params = params_array(config, mode, inertia)
    if no_beta and len(raw["airdata"]):
        # beta = 0: the body-y air velocity V sin(beta) is unknown to V beta_missing_std
        v_med = float(np.median(np.linalg.norm(raw["airdata"][:, 1:4], axis=1)))
        params[P_RVRY] = math.hypot(params[P_RVRY], v_med * config.beta_missing_std)
        info["warnings"].append(
            f"no sideslip vane: beta = 0 in the probe's v_r, its body-y std "
            f"{params[P_RVRY]:.2f} m/s (beta_missing_std "
            f"{math.degrees(config.beta_missing_std):.1f} deg at {v_med:.1f} m/s)"
        )
    prep = Prepared({"t": t, "f_a": f_a, "m_a": m_a}, meas, np.zeros(NX), np.eye(NE), params)
    prep.info = info
    prep.x0 = initial_state(prep, float(t[0]), config)
    return prep


def _pitot_scale(flight, config: Config, gv):
    """(scale, fit metadata or None, warnings) of ``config.pitot_scale``."""
    scale = config.pitot_scale
    if scale != "auto":
        if not (math.isfinite(scale) and 0.2 <= scale <= 5.0):
            raise FilterError(f"pitot_scale must be between 0.2 and 5, not {scale!r}")
        return float(scale), None, []
    from windcli.filters.fixedwing import estimate_airspeed_factor

    asp = flight["airspeed"]
    py = np.column_stack([asp.t, asp["airspeed"]]).astype(np.float64)
    py = py[np.all(np.isfinite(py), axis=1)]
    ang = flight["air_angles"]
    al = be = None
    if config.pitot == "body_x":  # the fit's c_i turns u into |v_a| with the vanes (eq. 10)
        al = _stack_t(ang, "alpha")
        be = _stack_t(ang, "beta")
    fit = estimate_airspeed_factor(gv, py, al, be)
    warn = [fit["warning"].replace("airspeed_scale0", "pitot_scale")] if fit["warning"] else []
    value = 1.0 / fit["factor"]
    std = fit["std"] * value**2  # of 1 / k, to first order
    # this filter has no scale state to carry the fit's error (the MEKF's consider state): a
    # scale within PITOT_SCALE_SIGNIFICANCE stds of 1 would add its error (2-9 % in the
    # helix's turbulence, 1-2 % on a survey) to an airspeed that is likely right
    applied = bool(math.isfinite(std) and abs(value - 1.0) > PITOT_SCALE_SIGNIFICANCE * std)
    meta = {"value": value, "std": std, "heading_span": fit["heading_span"], "applied": applied}
    return (value if applied else 1.0), meta, warn


def _stack_t(stream, col):
    """``(t, col)`` finite rows, or None where the column is absent."""
    if col not in stream:
        return None
    a = np.column_stack([stream.t, stream[col]]).astype(np.float64)
    return a[np.all(np.isfinite(a), axis=1)]


def triangle_wind(raw: dict, gv, mean: bool = True) -> np.ndarray | None:
    """``(t, w)`` rows: the direct wind triangle ``v_gps - R v_r`` at the probe times (GPS
    velocity and attitude interpolated), averaged over the GPS intervals.

    Why the means: interpolated GPS velocity errs alike on neighbouring probe rows, which
    :func:`autotune.gust_intensity` would read as wind, while over one GPS interval they are
    one error; the mean also shrinks the probe's and the attitude's white noise, so that the
    structure function of the 5 Hz series resolves a slow drive. None without GPS velocity,
    attitude or probe. ``mean=False``: the rows at the probe times.
    """
    from windcli.geometry import quat_to_rotmat

    a, q = raw["airdata"], raw["attitude"]
    if gv is None or len(gv) < 3 or len(q) < 2 or len(a) < 2:
        return None
    t = a[:, 0]
    m = (t >= max(gv[0, 0], q[0, 0])) & (t <= min(gv[-1, 0], q[-1, 0]))
    t, vr = t[m], a[m, 1:4]
    if len(t) < 2:
        return None
    # q and -q are one attitude: make neighbours agree in sign before interpolating
    d = np.sign(np.sum(q[1:, 1:5] * q[:-1, 1:5], axis=1))
    d[d == 0] = 1.0
    qs = q[:, 1:5] * np.concatenate([[1.0], np.cumprod(d)])[:, None]
    qi = np.stack([np.interp(t, q[:, 0], qs[:, i]) for i in range(4)], -1)
    qi /= np.linalg.norm(qi, axis=1, keepdims=True)
    R = np.asarray(quat_to_rotmat(qi), dtype=np.float64).reshape(-1, 3, 3)
    vg = np.stack([np.interp(t, gv[:, 0], gv[:, 1 + i]) for i in range(3)], -1)
    w = vg - np.einsum("nij,nj->ni", R, vr)
    if not mean:
        return np.column_stack([t, w])
    b = np.searchsorted(gv[:, 0], t, side="right")  # GPS interval of each probe row
    n = np.bincount(b)
    keep = n > 0
    tb = np.bincount(b, t)[keep] / n[keep]
    wb = np.stack([np.bincount(b, w[:, i])[keep] / n[keep] for i in range(3)], -1)
    return np.column_stack([tb, wb])


def _triangle_noise(raw: dict, gv, got: dict, mean: bool = True) -> float:
    """Std (m/s per axis) of the white noise on :func:`triangle_wind`'s GPS-interval means
    (``mean=False``: its probe-rate rows), from the probe's, the attitude's and the GPS
    velocity's own nuggets."""
    from windcli.filters import autotune as at

    a, q = raw["airdata"], raw["attitude"]
    T = float(np.median(np.diff(gv[:, 0])))
    n_air = max(1.0, T / float(np.median(np.diff(a[:, 0])))) if mean else 1.0
    n_att = max(1.0, T / float(np.median(np.diff(q[:, 0])))) if mean else 1.0
    vr = np.asarray(got.get("vr_std", at.white_noise_std(a[:, 1:4])), dtype=np.float64)
    att = got.get("attitude_std", at.attitude_noise_std(q[:, 1:5]))
    att = float(np.sqrt(np.nanmean(np.square(att))))
    V = float(np.median(np.linalg.norm(a[:, 1:4], axis=1)))
    sgv = at.white_noise_std(gv[:, 1:4])
    var = (
        np.nanmean(vr**2) / n_air
        + (2.0 / 3.0) * (V * att) ** 2 / n_att  # a rotation error moves two of three axes
        + np.nanmean(sgv**2) * (2.0 / 3.0)  # linear interpolation: (1-f)^2 + f^2 on average
    )
    return float(np.sqrt(var)) if np.isfinite(var) else 0.0


def resolve_auto(config: Config, raw: dict, gv, no_beta: bool = False):
    """The config with its ``"auto"`` settings read from the log (:mod:`autotune`).

    Returns the resolved config, the values as metadata (``auto``: name -> value) and warnings
    (a setting that could not be read falls back to the paper-independent default and says
    so).
    """
    import dataclasses

    from windcli.filters import autotune as at

    fl, got, warn = AUTO_FLOORS, {}, []

    def rms(v):
        v = np.asarray(v, dtype=np.float64)
        return float(np.sqrt(np.nanmean(v * v))) if np.isfinite(v).any() else math.nan

    def need(name):
        return getattr(config, name) == "auto"

    if need("vr_std"):
        s = at.white_noise_std(raw["airdata"][:, 1:4]) if len(raw["airdata"]) > 20 else [np.nan] * 3
        s = np.where(np.isfinite(s), np.maximum(s, fl["vr_std"]), 0.5)
        if no_beta:
            s[1] = fl["vr_std"]  # beta = 0 is constant: its nugget says nothing
        got["vr_std"] = tuple(float(x) for x in s)
    if need("attitude_std"):
        q = raw["attitude"][:, 1:5]
        v = at.attitude_noise_std(q) if len(q) > 20 else np.full(3, np.nan)
        got["attitude_std"] = tuple(
            float(max(x, fl["attitude_std"])) if math.isfinite(x) else 0.01 for x in v
        )
    if need("gyro_std"):
        g = raw["gyro"][:, 1:4]
        v = rms(at.white_noise_std(g)) if len(g) > 20 else math.nan
        got["gyro_std"] = max(v, fl["gyro_std"]) if math.isfinite(v) else 0.01
    if need("gps_pos_std"):
        g = raw["gps_pos"][:, 1:4]
        s = at.white_noise_std(g) if len(g) > 20 else [np.nan] * 3
        got["gps_pos_std"] = tuple(
            float(max(x, f)) if math.isfinite(x) else 2.0 * f
            for x, f in zip(s, fl["gps_pos_std"], strict=True)
        )
    if need("q_gust"):
        tw = triangle_wind(raw, gv)
        if tw is None or len(tw) < 50:
            got["q_gust"] = 8.0
            warn.append("q_gust = auto needs GPS velocity, attitude and probe together: using 8.0")
        else:
            dt = float(np.median(np.diff(tw[:, 0])))
            sw = rms(at.white_noise_std(tw[:, 1:4]))
            # the nugget of a 5 Hz series is loose (a few hundred rows): not below what the
            # sensors' own nuggets (resolved at their rates) put into one GPS interval's mean
            sw = max(sw if math.isfinite(sw) else 0.0, _triangle_noise(raw, gv, got))
            q, tau = at.gust_intensity(tw[:, 1:4], dt, sw)
            if tau <= 1.01 * dt:
                # the filter's time scale is shorter than a GPS interval (turbulence): read
                # the drive off the probe-rate triangle instead, the noise from the sensors
                tp = triangle_wind(raw, gv, mean=False)
                dtp = float(np.median(np.diff(tp[:, 0])))
                q, tau = at.gust_intensity(tp[:, 1:4], dtp, _triangle_noise(raw, gv, got, False))
            got["q_gust"] = float(q)
            got["q_gust_timescale_s"] = tau
    cfg = dataclasses.replace(config, **{k: v for k, v in got.items() if k in AUTO_SETTINGS})
    if cfg.pitot_scale == "auto":  # applied to the probe rows by prepare already
        cfg = dataclasses.replace(cfg, pitot_scale=1.0)
    return cfg, {"auto": got}, warn


def _at(a, t0):
    """Row of the time-stamped array ``a`` interpolated at ``t0`` (held at the ends)."""
    if a is None or len(a) == 0:
        return None
    return np.array([np.interp(t0, a[:, 0], a[:, 1 + j]) for j in range(a.shape[1] - 1)])


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """x0 at the first event (sets P0 too): each part from the config when given, else from
    the log at ``t0`` (GPS position, attitude, probe v_r, gyro, GPS velocity - R v_r)."""
    from windcli.geometry import euler_to_quat, quat_to_rotmat

    raw = prep.info["raw"]
    x0 = np.zeros(NX)

    def pick(given, a, n=3):
        if given is not None:
            return np.asarray(given, dtype=np.float64)
        v = _at(a, t0)
        return np.zeros(n) if v is None else v

    x0[0:3] = pick(config.x0_pos, raw["gps_pos"])
    if config.x0_euler is not None:
        q = np.asarray(euler_to_quat(*config.x0_euler), dtype=np.float64)
    else:
        a = raw["attitude"]
        if len(a) == 0:
            q = np.array([1.0, 0.0, 0.0, 0.0])
        else:  # nearest sample (quaternions do not interpolate component-wise)
            q = a[int(np.argmin(np.abs(a[:, 0] - t0))), 1:5].copy()
    x0[3:7] = q / np.linalg.norm(q)
    x0[7:10] = pick(config.x0_vr, raw["airdata"])
    x0[10:13] = pick(config.x0_omega, raw["gyro"])
    if config.x0_wind is not None:
        x0[13:16] = config.x0_wind
    elif prep.info["gps_v"] is not None and len(prep.info["gps_v"]):
        R = np.asarray(quat_to_rotmat(x0[3:7]), dtype=np.float64).reshape(3, 3)
        x0[13:16] = _at(prep.info["gps_v"], t0) - R @ x0[7:10]
    prep.P0 = np.diag(np.repeat(np.asarray(config.p0_std, dtype=np.float64) ** 2, 3))
    return x0


# ----------------------------------------------------------------------------- numba model
@njit(cache=True, error_model="numpy")
def _euler_term_into(w, p, out):
    """out <- I^-1 (I w x w) (rad/s^2)."""
    a0 = p[P_INERTIA] * w[0] + p[P_INERTIA + 1] * w[1] + p[P_INERTIA + 2] * w[2]
    a1 = p[P_INERTIA + 3] * w[0] + p[P_INERTIA + 4] * w[1] + p[P_INERTIA + 5] * w[2]
    a2 = p[P_INERTIA + 6] * w[0] + p[P_INERTIA + 7] * w[1] + p[P_INERTIA + 8] * w[2]
    c0, c1, c2 = a1 * w[2] - a2 * w[1], a2 * w[0] - a0 * w[2], a0 * w[1] - a1 * w[0]
    for i in range(3):
        out[i] = p[P_IINV + 3 * i] * c0 + p[P_IINV + 3 * i + 1] * c1 + p[P_IINV + 3 * i + 2] * c2


@njit(cache=True, error_model="numpy")
def _derivatives_into(xs, fa, ma, p, R, xd, vd, wd):
    """Eqs. 1a, 1c, 1d at xs (R: its rotation): xd, vd, wd."""
    g = p[P_G]
    v0, v1, v2 = xs[7], xs[8], xs[9]
    w0, w1, w2 = xs[10], xs[11], xs[12]
    for i in range(3):
        xd[i] = R[i, 0] * v0 + R[i, 1] * v1 + R[i, 2] * v2 + xs[13 + i]
    vd[0] = v1 * w2 - v2 * w1 + fa[0] + R[2, 0] * g
    vd[1] = v2 * w0 - v0 * w2 + fa[1] + R[2, 1] * g
    vd[2] = v0 * w1 - v1 * w0 + fa[2] + R[2, 2] * g
    _euler_term_into(xs[10:13], p, wd)
    for i in range(3):
        wd[i] += ma[i]


@njit(cache=True, error_model="numpy")
def derivatives(xs, fa, ma, p):
    """(X_dot, v_r_dot, omega_dot) of eq. 1 at xs (16); R_dot = R S(omega)."""
    R = quat_rot(xs[3:7])
    xd, vd, wd = np.empty(3), np.empty(3), np.empty(3)
    _derivatives_into(xs, fa, ma, p, R, xd, vd, wd)
    return xd, vd, wd


@njit(cache=True, error_model="numpy")
def _euler_jacobian_into(w, p, M):
    """M <- d/dw [I^-1 (I w x w)] = I^-1 (S(I w) - S(w) I) (no allocation)."""
    a0 = p[P_INERTIA] * w[0] + p[P_INERTIA + 1] * w[1] + p[P_INERTIA + 2] * w[2]
    a1 = p[P_INERTIA + 3] * w[0] + p[P_INERTIA + 4] * w[1] + p[P_INERTIA + 5] * w[2]
    a2 = p[P_INERTIA + 6] * w[0] + p[P_INERTIA + 7] * w[1] + p[P_INERTIA + 8] * w[2]
    for j in range(3):
        # column j of S(I w) - S(w) I: S(a) e_j - w x (I e_j)
        i0, i1, i2 = p[P_INERTIA + j], p[P_INERTIA + 3 + j], p[P_INERTIA + 6 + j]
        b0 = (0.0 if j == 0 else (-a2 if j == 1 else a1)) - (w[1] * i2 - w[2] * i1)
        b1 = (a2 if j == 0 else (0.0 if j == 1 else -a0)) - (w[2] * i0 - w[0] * i2)
        b2 = (-a1 if j == 0 else (a0 if j == 1 else 0.0)) - (w[0] * i1 - w[1] * i0)
        for i in range(3):
            M[i, j] = (
                p[P_IINV + 3 * i] * b0 + p[P_IINV + 3 * i + 1] * b1 + p[P_IINV + 3 * i + 2] * b2
            )


@njit(cache=True, error_model="numpy")
def _jacobian_into(F, xs, p, mode, R, M):
    """Write the structural non-zeros of A (15 x 15, module docstring) into F; R holds the
    rotation of xs, M is a 3 x 3 work array. Other entries are left untouched."""
    g = p[P_G]
    v0, v1, v2 = xs[7], xs[8], xs[9]
    w = xs[10:13]
    _euler_jacobian_into(w, p, M)
    for i in range(3):
        F[i, 12 + i] = 1.0  # dX / dV
    if mode == MODE_INVARIANT:
        iv0 = R[0, 0] * v0 + R[0, 1] * v1 + R[0, 2] * v2  # I_v = R v_r
        iv1 = R[1, 0] * v0 + R[1, 1] * v1 + R[1, 2] * v2
        iv2 = R[2, 0] * v0 + R[2, 1] * v1 + R[2, 2] * v2
        skew_into(F, 0, 3, iv0, iv1, iv2, -1.0)  # dX/th = -S(I_v)
        skew_into(F, 6, 3, 0.0, 0.0, g, 1.0)  # dv/th = S(g e3)
        skew_into(F, 6, 9, iv0, iv1, iv2, 1.0)  # dv/dw = S(I_v)
        for i in range(3):
            F[i, 6 + i] = 1.0  # dX/dv
            F[3 + i, 9 + i] = 1.0  # th/dw
        # dw/dw = R (S(w) + M) R^T; M <- S(w) + M, then T = R (S(w) + M)
        M[0, 1] -= w[2]
        M[0, 2] += w[1]
        M[1, 0] += w[2]
        M[1, 2] -= w[0]
        M[2, 0] -= w[1]
        M[2, 1] += w[0]
        for i in range(3):
            t0 = R[i, 0] * M[0, 0] + R[i, 1] * M[1, 0] + R[i, 2] * M[2, 0]
            t1 = R[i, 0] * M[0, 1] + R[i, 1] * M[1, 1] + R[i, 2] * M[2, 1]
            t2 = R[i, 0] * M[0, 2] + R[i, 1] * M[1, 2] + R[i, 2] * M[2, 2]
            for j in range(3):
                F[9 + i, 9 + j] = t0 * R[j, 0] + t1 * R[j, 1] + t2 * R[j, 2]
    else:
        for i in range(3):
            # dX/th = -R S(v_r): row i is -(R[i] x v_r) written out
            F[i, 3] = -(R[i, 1] * v2 - R[i, 2] * v1)
            F[i, 4] = -(R[i, 2] * v0 - R[i, 0] * v2)
            F[i, 5] = -(R[i, 0] * v1 - R[i, 1] * v0)
            for j in range(3):
                F[i, 6 + j] = R[i, j]  # dX/dv = R
                F[9 + i, 9 + j] = M[i, j]  # dw/dw = M
            F[3 + i, 9 + i] = 1.0  # th/dw
        skew_into(F, 3, 3, w[0], w[1], w[2], -1.0)  # th/th = -S(w)
        skew_into(F, 6, 3, R[2, 0] * g, R[2, 1] * g, R[2, 2] * g, 1.0)  # S(R^T g e3)
        skew_into(F, 6, 6, w[0], w[1], w[2], -1.0)  # dv/dv = -S(w)
        skew_into(F, 6, 9, v0, v1, v2, 1.0)  # dv/dw = S(v_r)


@njit(cache=True, error_model="numpy")
def error_jacobian(xs, p):
    """A (15 x 15) of the linearised error dynamics for ``params[P_MODE]`` (it does not
    depend on the input: f_A and m_A cancel in the error dynamics)."""
    F = np.zeros((NE, NE))
    M = np.empty((3, 3))
    _jacobian_into(F, xs, p, int(p[P_MODE]), quat_rot(xs[3:7]), M)
    return F


@njit(cache=True, error_model="numpy")
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


@njit(cache=True, error_model="numpy")
def _qlog(w, x, y, z):
    """Rotation vector of a unit quaternion (the shorter way round: angle in [0, pi])."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    s = 2.0 * math.atan2(n, w) / n
    return s * x, s * y, s * z


@njit(cache=True, error_model="numpy")
def _innovation_into(k, xs, y, mode, R, z):
    """z <- the output error of kind k (module docstring): the matching error block exactly.
    Returns the first error column of that block."""
    if k == 1:
        for i in range(3):
            z[i] = y[i] - xs[i]
        return 0
    if k == 2:
        q0, q1, q2, q3 = xs[3], xs[4], xs[5], xs[6]
        if mode == MODE_INVARIANT:  # log(y_R R_hat^T): y (x) q_hat^*
            e = _qmul(y[0], y[1], y[2], y[3], q0, -q1, -q2, -q3)
        else:  # log(R_hat^T y_R): q_hat^* (x) y
            e = _qmul(q0, -q1, -q2, -q3, y[0], y[1], y[2], y[3])
        z[0], z[1], z[2] = _qlog(e[0], e[1], e[2], e[3])
        return 3
    o = 7 if k == 3 else 10
    d0, d1, d2 = y[0] - xs[o], y[1] - xs[o + 1], y[2] - xs[o + 2]
    if mode == MODE_INVARIANT:  # R_hat (y - h): NED
        for i in range(3):
            z[i] = R[i, 0] * d0 + R[i, 1] * d1 + R[i, 2] * d2
    else:
        z[0], z[1], z[2] = d0, d1, d2
    return 6 if k == 3 else 9


@njit(cache=True, error_model="numpy")
def innovation(k, xs, y, mode):
    """The output error of kind k (1 gps_pos, 2 attitude quaternion, 3 airdata v_r, 4 gyro)."""
    z = np.empty(3)
    _innovation_into(k, xs, y, mode, quat_rot(xs[3:7]), z)
    return z


@njit(cache=True, error_model="numpy")
def meas_model(k, xs):
    """h(x) of kind k: X, q (4), v_r or omega."""
    if k == 1:
        return xs[0:3].copy()
    if k == 2:
        return xs[3:7].copy()
    return xs[7:10].copy() if k == 3 else xs[10:13].copy()


def meas_jacobian(k: int) -> np.ndarray:
    """H (3 x 15) of kind k in both modes: the constant selection of eq. 12."""
    H = np.zeros((3, NE))
    H[:, 3 * (k - 1) : 3 * k] = np.eye(3)
    return H


@njit(cache=True, error_model="numpy")
def _retract_into(xs, xi, mode, R):
    """xs <- x_hat (+) xi, the inverse of the error of ``mode``; R holds the rotation of xs
    on entry (not updated)."""
    for i in range(3):
        xs[i] += xi[i]
        xs[13 + i] += xi[12 + i]
    if mode == MODE_INVARIANT:  # v_r += R^T dv, omega += R^T dw, R = exp(th) R_hat
        for i in range(3):
            for j in range(3):
                xs[7 + i] += R[j, i] * xi[6 + j]
                xs[10 + i] += R[j, i] * xi[9 + j]
        quat_mul_exp(xs[3:7], xi[3], xi[4], xi[5], True)
    else:
        for i in range(3):
            xs[7 + i] += xi[6 + i]
            xs[10 + i] += xi[9 + i]
        quat_mul_exp(xs[3:7], xi[3], xi[4], xi[5], False)


@njit(cache=True, error_model="numpy")
def retract(xs, xi, mode):
    """x_hat (+) xi (a new array)."""
    out = xs.copy()
    _retract_into(out, xi, mode, quat_rot(xs[3:7]))
    return out


@njit(cache=True, error_model="numpy")
def _pattern(p, mode, nzc, nnz):
    """Column indices of A's structural non-zeros per row, from A at a generic state (no
    entry of the formulas vanishes there by accident; gravity's zeros are structural)."""
    xs = np.array(
        [1.0, 2.0, 3.0, 0.9, 0.1, 0.2, 0.3, 17.0, -2.0, 1.5, 0.3, -0.2, 0.1, 0.5, 0.2, -0.1]
    )
    for i in range(3, 7):  # not xs[3:7] /= ...: a slice assignment compiles numba's
        xs[i] /= math.sqrt(0.95)  # error-message code, 2 s of the first compile
    F = np.zeros((NE, NE))
    M = np.empty((3, 3))
    _jacobian_into(F, xs, p, mode, quat_rot(xs[3:7]), M)
    sparse_pattern(F, NE, nzc, nnz)


@njit(cache=True, error_model="numpy")
def _propagate(xs, P, fa, ma, p, dt, mode, F, Y, nzc, nnz, R, M, wk):
    """One Euler step of the state (exact rotation) and P <- Phi P Phi^T + Q dt with
    Phi = I + A dt over A's structural non-zeros. Work: F, Y (15 x 15), R, M (3 x 3), wk (9)."""
    quat_rot_into(xs[3:7], R)
    _jacobian_into(F, xs, p, mode, R, M)
    xd, vd, wd = wk[0:3], wk[3:6], wk[6:9]
    _derivatives_into(xs, fa, ma, p, R, xd, vd, wd)
    w0, w1, w2 = xs[10], xs[11], xs[12]
    for i in range(3):
        xs[i] += xd[i] * dt
        xs[7 + i] += vd[i] * dt
        xs[10 + i] += wd[i] * dt
    quat_mul_exp(xs[3:7], w0 * dt, w1 * dt, w2 * dt, False)
    propagate_sparse(P, F, dt, NE, nzc, nnz, Y)  # Phi P Phi^T, upper triangle
    # Q dt: isotropic blocks, the same in the NED (invariant) and body (conventional) frames
    for b in range(5):
        q = p[P_QPOS + b] ** 2 * dt
        if q != 0.0:
            for i in range(3):
                P[3 * b + i, 3 * b + i] += q
    qg = p[P_GUST] ** 2 * dt
    if qg != 0.0:
        # a gust n_w changes the wind and, the ground velocity unchanged, the air velocity by
        # -R^T n_w: the drive of (dv, dV) is correlated (dv NED in the invariant mode, -n_w;
        # body in the conventional one, -R_hat^T n_w), upper triangle
        for i in range(3):
            P[6 + i, 6 + i] += qg
            P[12 + i, 12 + i] += qg
            for j in range(3):
                c = -qg if mode == MODE_INVARIANT and i == j else 0.0
                if mode != MODE_INVARIANT:
                    c = -qg * R[j, i]
                P[6 + i, 12 + j] += c
    for i in range(NE):
        for k in range(i + 1, NE):
            P[k, i] = P[i, k]


@njit(cache=True, error_model="numpy")
def _update(xs, P, k, y, p, gate, innov_out, mode, R, U, wk, Si):
    """Update of kind k with measurement y, Joseph form expanded (see
    :mod:`windcli.filters.quadrotor`). Returns (nis, accepted, ok). Work: U (15 x 12), wk (>= 36),
    Si (3 x 3)."""
    quat_rot_into(xs[3:7], R)
    z, Sm, xi = wk[0:3], wk[3:12], wk[12:27]
    c0 = _innovation_into(k, xs, y, mode, R, z)
    r0 = p[P_RPOS] ** 2
    r1 = r0
    r2 = r0
    if k == 1:
        r1, r2 = p[P_RPOS + 1] ** 2, p[P_RPOS + 2] ** 2
    else:
        r0 = p[P_RATT + k - 2] ** 2
        r1 = r2 = r0
    # the probe's noise is per body axis (pitot on x, the vanes V sigma_beta on y and
    # V sigma_alpha on z), and so is the attitude's (an AHRS's yaw is noisier than its roll
    # and pitch): diag(rx, ry, rz) in the body frame, C diag C^T with C = R_hat in the
    # invariant (NED) innovations R_hat (y - v_hat) and log(y_R R_hat^T), C = I in the
    # conventional (body) ones; r0 I + sum_a (r_a - r0) c_a c_a^T
    for i in range(3):
        innov_out[i] = z[i]
    PHt, K, Yh, KR = U[:, 0:3], U[:, 3:6], U[:, 6:9], U[:, 9:12]
    for i in range(NE):
        for j in range(3):
            PHt[i, j] = P[i, c0 + j]
    Rm = wk[27:36]
    for i in range(9):
        Rm[i] = 0.0
    Rm[0], Rm[4], Rm[8] = r0, r1, r2
    if k == 2 or k == 3:
        axes = P_RATT_AXES if k == 2 else P_RVR_AXES
        for a in range(3):
            da = p[axes[a]] ** 2 - r0
            if da != 0.0:
                for i in range(3):
                    ci = R[i, a] if mode == MODE_INVARIANT else (1.0 if i == a else 0.0)
                    for j in range(3):
                        cj = R[j, a] if mode == MODE_INVARIANT else (1.0 if j == a else 0.0)
                        Rm[3 * i + j] += da * ci * cj
    for i in range(3):
        for j in range(3):
            Sm[3 * i + j] = P[c0 + i, c0 + j] + Rm[3 * i + j]
    Sinv = Si
    det = _inv3_into(Sm, Sinv)
    if not (det > 0.0) or not np.isfinite(det):
        return math.nan, 0, False
    nis = 0.0
    for i in range(3):
        for j in range(3):
            nis += z[i] * Sinv[i, j] * z[j]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    for i in range(NE):
        for j in range(3):
            K[i, j] = PHt[i, 0] * Sinv[0, j] + PHt[i, 1] * Sinv[1, j] + PHt[i, 2] * Sinv[2, j]
    for i in range(NE):
        for j in range(3):
            # Y = P H^T - K H P H^T; H P H^T is the block P[c0:c0+3, c0:c0+3]
            Yh[i, j] = PHt[i, j] - (
                K[i, 0] * P[c0, c0 + j] + K[i, 1] * P[c0 + 1, c0 + j] + K[i, 2] * P[c0 + 2, c0 + j]
            )
        for j in range(3):
            KR[i, j] = K[i, 0] * Rm[j] + K[i, 1] * Rm[3 + j] + K[i, 2] * Rm[6 + j]
    for i in range(NE):
        xi[i] = K[i, 0] * z[0] + K[i, 1] * z[1] + K[i, 2] * z[2]
    _retract_into(xs, xi, mode, R)
    joseph3(P, K, PHt, Yh, KR, NE)  # Joseph form, expanded (common.joseph3)
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def _inv3_into(S, out):
    """out <- inverse of the 3 x 3 matrix S (flat, row-major) by cofactors; returns det."""
    a, b, c, d, e, f, g, h, k = S[0], S[1], S[2], S[3], S[4], S[5], S[6], S[7], S[8]
    A, B, C = e * k - f * h, -(d * k - f * g), d * h - e * g
    det = a * A + b * B + c * C
    out[0, 0], out[1, 0], out[2, 0] = A / det, B / det, C / det
    out[0, 1] = -(b * k - c * h) / det
    out[1, 1] = (a * k - c * g) / det
    out[2, 1] = -(a * h - b * g) / det
    out[0, 2] = (b * f - c * e) / det
    out[1, 2] = -(a * f - c * d) / det
    out[2, 2] = (a * e - b * d) / det
    return det


@njit(cache=True, error_model="numpy")
def _record(xs, P, Xo, So, mode, R):
    """Output row: position, roll/pitch/yaw, v_r and omega (body), wind, and their std.
    Attitude std: of the NED rotation error in both modes; v_r, omega std: body axes."""
    for i in range(3):
        Xo[i] = xs[i]
        Xo[6 + i] = xs[7 + i]
        Xo[9 + i] = xs[10 + i]
        Xo[12 + i] = xs[13 + i]
    q = xs[3:7]
    Xo[3] = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    Xo[4] = math.asin(max(-1.0, min(1.0, 2 * (q[0] * q[2] - q[3] * q[1]))))
    Xo[5] = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    quat_rot_into(q, R)
    for i in range(NE):
        So[i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
    # invariant: dv, dw are NED (std of R^T dv); conventional: th is body (std of R th)
    nb = 2 if mode == MODE_INVARIANT else 1
    for ib in range(nb):
        blk = (6 + 3 * ib) if mode == MODE_INVARIANT else 3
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
def kernel(t, kind, index, f_a, m_a, gps_pos, attitude, airdata, gyro, x0, P0, params):
    """The whole loop over the schedule; returns runner.KERNEL_OUTPUTS."""
    mode = int(params[P_MODE])
    n_in = f_a.shape[0]
    n_ev = t.shape[0]
    X, STD, mk, mr, mo, nis, acc_, innov, status = kernel_outputs(kind, n_in, NE, 3)
    xs = x0.copy()
    P = np.zeros((NE, NE))
    for i in range(NE):
        for j in range(NE):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    max_step = params[P_MAXSTEP]
    # work arrays, allocated once; F is zero off its structural pattern
    F = np.zeros((NE, NE))
    Y = np.empty((NE, NE))
    U = np.empty((NE, 12))
    R = np.empty((3, 3))
    M = np.empty((3, 3))
    wk = np.empty(36)
    nzc = np.empty((NE, NE), np.int64)
    nnz = np.empty(NE, np.int64)
    _pattern(params, mode, nzc, nnz)
    cur = -1
    tc = t[0]
    im = 0
    y = np.empty(4)
    rej_since = np.full(5, np.nan)
    rej_count = np.zeros(5, np.int64)
    recover = params[P_GATE_RECOVER]
    for e in range(n_ev):
        dt = t[e] - tc
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for _ in range(nsub):
                _propagate(xs, P, f_a[cur], m_a[cur], params, h, mode, F, Y, nzc, nnz, R, M, wk)
        tc = t[e]
        k = kind[e]
        ok = True
        if k == 0:
            cur = index[e]
            _record(xs, P, X[cur], STD[cur], mode, R)
        else:
            r = index[e]
            mk[im], mr[im], mo[im] = k, r, cur + 1
            if k == 1:
                src = gps_pos
            elif k == 2:
                src = attitude
            elif k == 3:
                src = airdata
            else:
                src = gyro
            for i in range(src.shape[1] - 1):
                y[i] = src[r, 1 + i]
            gate = params[P_GATE + k - 1]
            if recover > 0.0 and rej_count[k] >= 3 and t[e] - rej_since[k] >= recover:
                gate = math.inf
            if t[e] - t[0] < params[P_GATE_START]:
                gate = math.inf
            v, a, ok = _update(xs, P, k, y, params, gate, innov[im], mode, R, U, wk, M)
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
