"""``mekf``: the MEKF-Wind of paper 000 (Brossard, Condomines, Bonnabel 2018), Section III.

Tightly coupled navigation and wind estimation for a fixed-wing UAV: a quaternion
multiplicative EKF fed with the IMU (inputs) and GPS velocity / position, magnetometer,
barometer, a 1-D pitot and angle-of-attack / sideslip vanes (measurements, asynchronous).

State (eq. 21), internal layout of the 19-vector ``xs``::

    xs = [q (4), v (3), x (3), w_b (3), a_b (3), w (3)]

``q`` Hamilton, scalar first, body FRD -> NED (``R = R(q)``); ``v`` NED ground velocity;
``x`` NED position about the flight origin; ``w_b``, ``a_b`` gyro and accelerometer biases
(body); ``w`` wind, NED, blowing-to (m/s).

Model (eqs. 1-6; ``omega``, ``a`` the gyro and accelerometer samples)::

    q_dot = 1/2 q * (omega - w_b + n_omega)          v_dot = R (a - a_b + n_a) + g e3
    x_dot = v                                        w_b_dot = -w_b / tau_omega + n_omega_b
    a_b_dot = -a_b / tau_a + n_a_b                   w_dot = n_w

Error state (18) and its convention
-----------------------------------
*Left* multiplicative attitude error, expressed in NED (eqs. 38-39 with the quaternion written
out: the printed ``[0; eps]`` of eq. 38 is a slip for ``[1; eps / 2]``)::

    q = exp(eps_q) * q_hat,  i.e.  R = exp(S(eps_q)) R_hat,   eps_q = log(R R_hat^T)

and additive errors for the rest (eq. 40): ``e = [eps_q, dv, dx, dw_b, da_b, dw]``. The update
applies ``q_hat+ = exp(K_q nu) * q_hat`` (Algorithm 1, line 5). Linearised error dynamics
(derived here; every block checked by central differences in tests/test_mekf.py)::

    eps_q_dot = -R_hat dw_b + R_hat n_omega                                  (41)
    dv_dot    = -S(R_hat (a - a_b_hat)) eps_q - R_hat da_b + R_hat n_a          (42)
    dx_dot = dv,  dw_b_dot = -dw_b / tau_omega + n_omega_b,  da_b_dot = -da_b / tau_a + n_a_b,
    dw_dot = n_w                                                        (43-46)

So ``A[q, w_b] = -R_hat``: eq. 47 prints ``+R_hat`` (the slip noted in papers/README.md; eq. 41
has the sign). Eq. 42 prints ``+da_b - n_a``; the ``-R_hat`` of eq. 47 is the right sign for
``da_b`` (the sign of a white noise does not matter). ``A_n`` (18 x 15, noise order of eq. 7)
is eq. 48: ``R_hat`` for the gyro and accelerometer noises, ``I`` for the three others. With
isotropic noise densities ``A_n Q A_n^T`` is diagonal (``R R^T = I``), which the kernel uses.

Propagation (Algorithm 1, with the log's own dt between events)
---------------------------------------------------------------
Over each step (input sample to input sample, or to a measurement in between; gaps longer
than ``max_step`` subdivided) the IMU samples are interpolated linearly at the step's midpoint
(``Config.interpolate_inputs``; the next sample is at most one IMU period ahead of the row it
produces) or held (zero-order hold, which lags the attitude by half a period in turns). The
state is then integrated exactly for that sample held over the step (Algorithm 1's footnote
b): ``q+ = q * exp(omega_hat dt)`` then renormalised, ``v+ = v + R J(omega_hat dt)
(a - a_b) dt + g e3 dt`` with ``J`` the left Jacobian of SO(3) (the integral of the rotating
specific force), ``x+ = x + v dt + (R f + g e3) dt^2 / 2``, biases multiplied by
``exp(-dt / tau)``. The covariance uses ``Phi = I + A dt`` (bias blocks ``exp(-dt / tau)``):
``P+ = Phi P Phi^T + A_n Q A_n^T dt``. Algorithm 1, line 2 prints ``P + (A P A^T + ...) dt``,
a slip for ``P + (A P + P A^T + A_n Q A_n^T) dt`` (the first-order part of the product used
here). ``Phi P Phi^T = P + G + G^T + F G^T`` with ``F = Phi - I``, ``G = F P`` is formed over
the 33 structural non-zeros of ``F`` only (of 324).

Measurements (kinds, in code order)
-----------------------------------
================ === ==========================================================================
kind             dim model and Jacobian ``H`` (error order above)
================ === ==========================================================================
``gps_vel``       3  ``y = v`` (eq. 11); ``H = [0 I 0 0 0 0]``
``gps_pos``       3  ``y = x`` (eq. 12); ``H = [0 0 I 0 0 0]``
``mag``           3  ``y = R^T b`` (eq. 13, tesla); ``H_q = R_hat^T S(b)``
``baro``          1  ``y = x_d`` (eq. 14: the barometric altitude turned into a down position,
                     datum = median offset to the GPS height over the log); ``H = e_3^T`` on x
``pitot``         1  ``y = e_1^T v_a``, ``v_a = R^T (v - w)`` (eq. 22)
``alpha``         1  ``0 = C(y_alpha) v_a``, ``C = [sin y, 0, -cos y]`` (eqs. 23, 25, 27)
``beta``          1  ``0 = v_a^T B(y_beta) v_a``, ``B = diag(sin^2 y, -cos^2 y, 0)`` (eqs. 24,
                     26, 28); or, with ``Config.beta_form = "linear"``, ``0 = [sin y, -cos y, 0]
                     v_a`` (windcli's, see below)
================ === ==========================================================================

For the airspeed kinds ``d v_a = R_hat^T S(v_hat - w_hat) eps_q + R_hat^T (dv - dw)``, so
``H = g^T [S(v~), I, 0, 0, 0, -I]`` with ``g = R_hat c`` for the row ``c^T v_a`` (eq. 31: ``c =
e_1`` for the pitot, ``C^T`` for alpha, ``2 B v_a`` for the quadratic beta). Alpha and beta are
**separate scalar kinds**, so a log with an alpha vane and no beta vane (or the reverse, or
neither) runs with what it has; a NaN in one column drops only that angle's row.

Noise Jacobians of the transformed measurements (eqs. 32-34), from the implicit constraint
``0 = c(z, y - n)``: ``d/dn = -[cos y, 0, sin y] v_a`` (alpha, eq. 33 as printed; the
Appendix C version, eq. 64, differentiates the wrong vector) and ``d/dn = -sin(2 y) (u_a^2 +
v_a^2)`` (quadratic beta; eqs. 34 and 80 print ``[-sin 2y, 0, sin 2y] diag(v_a) v_a``, which
puts the second entry in the third place and flips its sign).

Bias corrections (Appendix C), derived again: the printed ones have slips
----------------------------------------------------------------------------
With ``bias_correction`` on (the default) the predicted pseudo-measurement of an angle kind is
``h(z_hat, y) + E_z[h(z, y)] - h(z_hat, y) - b_n`` and its noise variance the exact one:

* the state term ``E_z[h] - h`` (second order in ``P``, ``z = z_hat (+) e``, ``e ~ N(0, P)``)
  uses ``E[v_a] = v_a_hat + d``, ``d = R_hat^T (1/2 (P_qq - tr(P_qq) I) v~ - vee(P_qv~^T -
  P_qv~))``, ``P_qv~ = P_qv - P_qw``, ``v~ = v_hat - w_hat``. Eqs. 58-61 keep only the
  cross-covariance part, with the sign of its first component flipped in eq. 61 and ``+p~`` in
  eq. 62 against ``-p~`` in eq. 59; the ``P_qq`` part (same order) is dropped there. For the
  quadratic beta add ``tr(B J P J^T)`` (the velocity-error variance, also dropped in eq. 73).
* ``b_n``, the mean of the transformed measurement at the true state over the vane noise: 0
  for alpha and for the linear beta (``E sin(alpha + n) = e^{-s^2/2} sin(alpha)``), but
  ``1/2 (u^2 + v^2) cos(2 beta) (1 - e^{-2 s^2})`` (about ``V^2 s^2``: 2.3 m^2/s^2 at 15 m/s,
  0.1 rad) for the quadratic beta: eq. 74 sets it to zero, which ``E_n{B}`` of eq. 70 (also
  missing a factor 1/2, and with ``e^{-s^2}`` where eqs. 54-55 should read ``e^{-2 s^2}``)
  does not give.
* the variance: ``(u^2 + w^2)(1 - e^{-2 s^2}) / 2`` for alpha (``u^2 + v^2`` for the linear
  beta), ``(u^2 + v^2)^2 / 4 (1/2 (1 +
  e^{-8 s^2} cos 4 beta) - e^{-4 s^2} cos^2 2 beta)`` for the quadratic beta. Near zero
  sideslip the linearised noise of eq. 34 vanishes while this stays ``~ sqrt(2) V^2 s^2``: the
  squared form is nearly blind there (its gradient ``2 B v_a`` vanishes with ``v_a``). Hence
  the option ``beta_form = "linear"``: ``tan beta = v_a / u_a`` (the vane angle of eq. 10) is
  ``sin(beta) u_a - cos(beta) v_a = 0``, linear in ``v_a`` like eq. 23 and unbiased.

All are checked against Monte-Carlo averages in the tests. With ``bias_correction=False`` the
filter uses ``h(z_hat, y)`` and the linearised noise ``(dc/dn sigma)^2`` (the paper's Section V
choice, footnote f): with the quadratic beta the NEES then rises (24 instead of 18 on the
simulated survey) because of the uncorrected ``b_n``.

The simulator's sideslip is the aerodynamic ``asin(v_a / |v_a|)``; eqs. 10 and 24 use the vane
angle ``asin(v_a / sqrt(u_a^2 + v_a^2))``; they differ by a factor ``cos(alpha)`` on ``sin``
(0.25 % at 4 deg of alpha), far below the vane noise.

Real sensors (``Config.model = "realistic"``; windcli's, not the paper's)
------------------------------------------------------------------------
Six more states, frozen at zero variance under ``model = "paper"`` (which then is exactly
the paper's filter): the internal state is ``[q, v, x, w_b, a_b, w, k, b_alpha, b_beta,
w_t]`` (25), the error ``[eps_q, dv, dx, dw_b, da_b, dw, dk, db_alpha, db_beta, dw_t]`` (24).

* **Airspeed factor** ``k = 1 / s`` (the pitot reads ``s u_a``, so ``u_a = k y``): a random
  walk, prior ``1 / airspeed_scale0`` with std ``airspeed_scale_std / airspeed_scale0^2``.
  The pitot becomes ``y = u_a / k`` with the row of ``u_a`` over k and ``-u_a / k^2`` on dk.
  Why k and not s: on a straight leg the scale is unobservable (it trades against the wind
  along the track); with ``y = s u_a`` the EKF's null direction ``(ds, dw) = (1, R v_a / s)``
  moves with the estimate of s, the filter then gains false information and drifted s by
  10-30 % within seconds on ideal flights; with ``u_a / k`` the null direction is ``(1, -u_a /
  k R e1)``, ``u_a / k`` being the predicted reading, nearly fixed. The initial direct-method
  wind is correlated with k in P0 (``d w0 / d k = -(v0 - w0) / k``). The output
  ``airspeed_scale`` is ``1 / k`` (std ``std(k) / k^2``).
* **Vane offsets** ``b_alpha``, ``b_beta`` (the vane reads angle + b): random walks; the
  angle rows use ``y - b`` and ``d/db = -dc/dy``, the noise Jacobian of eqs. 33-34.
* **Normalised angle pseudo-measurements**: eqs. 23 and 25 are homogeneous in ``v_a`` (``0 =
  C v_a`` holds at ``v_a = 0``); once the airspeed magnitude is a state they pull it towards
  zero (the update along the scaling direction is ``-h / |v_a|`` times an innovation ``-h``:
  always the same sign). Divided by the airspeed in their plane, ``sin(y - b - alpha) = C
  v_a / |(u_a, w_a)|`` (and the linear beta likewise) are scale-invariant; their noise is
  ``(1 - e^{-2 s^2}) / 2`` exactly at the true state (the Appendix C state term is left out).
* **Turbulence**: the wind is ``w + w_t``, ``w`` the slowly varying mean (the random walk of
  ``sigma_wind``), ``w_t`` a first-order Gauss-Markov process (``turbulence_sigma``,
  ``turbulence_tau``; exact discrete transition and drive). The airspeed kinds see the sum
  (their rows carry ``-g`` on dw_t too, and the bias corrections its covariance); ``wind_*``
  is the sum (std from ``P_ww + P_tt + 2 P_wt``), ``wind_mean_*`` the mean alone.
* **GPS latency**: the GPS rows are re-stamped ``t - gps_latency`` in prepare (offline,
  nothing is causal); ``"auto"`` estimates it (:func:`windcli.filters.fixedwing.
  estimate_gps_latency`).

* **The scale from the whole log** (``airspeed_scale0 = "auto"``, the realistic default):
  updated by the filter, the scale drifted (1 -> 0.6 on the first straight leg, then 3-5 %
  low for the rest of the flight on the simulated survey, even with only a scale error):
  with the turbulence states the wind can explain the heading-dependent pitot residual
  that alone tells the scale. So a batch fit of the wind triangle over every turn of the log
  (:func:`windcli.filters.fixedwing.estimate_airspeed_factor`: one factor, a smooth wind)
  gives the prior, and the scale is a *consider* (Schmidt-Kalman) state
  (``airspeed_scale_consider``): its gain row is zeroed, so it keeps the fit's value while
  its uncertainty enters every update and the wind's std. ``turbulence_sigma = "auto"``
  takes the turbulence's std from the same fit's residuals (:func:`turbulence_prior`); 0
  on a calm flight.

Measured (``python benchmarks/fw_campaign.py -n 200 --seed0 1000 --sensor-errors
realistic``, report seeds 1000-1199; tuned on seeds 0-19): the realistic model's wind RMSE
0.44 m/s, 0.24 m/s between 30 s running means, wind NEES 2.4, airspeed scale within 1.4 %
(RMS) of the drawn effective one; the paper model on the same flights 1.86 m/s, 1.72 m/s,
NEES 2636, 18 %. On the ideal simulator (its sensors are the paper's model) the paper model
is the better one: 0.088 against 0.120 m/s. Hence the default ``model = "auto"``
(:func:`_prepare_auto`): the paper's filter where the shared health flags find it
consistent with the log, else the realistic model (0.441 m/s, NEES 3.4 on the realistic
profile; 0.088 m/s, Euler 0.57 deg on the ideal one).
Known limits: the alpha-vane offset and a mean vertical wind are nearly the same signal in
level flight (only the bank of the turns separates them), so a 2 deg offset costs ~0.5
m/s of vertical wind; the GPS position error's colour is not modelled (position NEES ~200).

Flight establishment (Section IV)
---------------------------------
The pitot, alpha and beta updates run only while the flight is established: the pitot
reading, low-passed with time constant ``airspeed_filter_tau``, above ``airspeed_min``
(without a pitot: the estimated airspeed ``|v_hat - w_hat|``). Before (and whenever not
established) the wind process noise is zero, so the wind stays at its initial value (direct
method, eq. 19, over the first second) without gaining correlations. Skipped updates are not
recorded (neither used nor rejected in the runner's counts).

Defaults (Table 2, how its units are read: :mod:`windcli.filters.fixedwing`, which holds what
the three fixed-wing filters share: the defaults, prepare, the initial state, flight
establishment). The initial bias stds are the stationary stds ``sigma sqrt(tau / 2)`` of
eqs. 4-5.

Magnetic field ``b``: ``Config.mag_field`` (NED, tesla) when given; else, when the log has the
autopilot's ``attitude`` stream, the flight average of ``R_att(t) m(t)`` (the field in the
autopilot's own heading reference); else the first second's mean sample rotated by the
initial TRIAD attitude (magnetic north, declination ``Config.mag_declination``). The mag
stream is converted to tesla from its unit (gauss, mgauss, T, uT, nT; a normalised field,
unit "1", is scaled by a typical 46 uT so that ``mag_std`` keeps its meaning).

Initial state: attitude from the ``attitude`` stream at t0 when present, else TRIAD on the
first second's mean specific force (compensated by the GPS acceleration) and magnetometer;
GPS velocity and position at t0; zero biases; wind from ``Config.wind0`` or the direct method.

Output columns: roll, pitch, yaw (ZYX Euler, rad) with the std of the Euler angles (the error
angles' covariance mapped by ``d euler / d eps_q``), then v, x, biases, wind (std from
``diag P``). Update: chi-square gate on the NIS (false-alarm ``gate_probability``), Joseph
form (expanded; valid for any gain), covariance symmetrised. No MEKF reset Jacobian (the
usual first-order choice). The kernel stops at the first non-finite state or covariance.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from windcli.filters import fixedwing as fw
from windcli.filters.common import apply_preset, finite, kernel_outputs, quat_rot, quat_rot_into
from windcli.filters.fixedwing import (  # noqa: F401  (re-exported: the MEKF's public names)
    INPUTS,
    MAG_SCALE,
    MEAS_DIMS,
    MEASUREMENTS,
    N_PARAMS,
    NEEDS,
    P_B,
    P_BFORM,
    P_BIASCORR,
    P_COVEVERY,
    P_GATE,
    P_GRAV,
    P_HASPITOT,
    P_INTERP,
    P_LPTAU,
    P_MAXSTEP,
    P_RAL,
    P_RB,
    P_RBE,
    P_RM,
    P_RP,
    P_RV,
    P_RX,
    P_SA,
    P_SBA,
    P_SBG,
    P_SG,
    P_SW,
    P_TAUA,
    P_TAUG,
    P_VMIN,
    TYPICAL_FIELD,
    FixedWingConfig,
    quat_exp,
    quat_mul,
    rotmat_to_rotvec,
    rotvec_to_rotmat,
    skew,
)
from windcli.filters.fixedwing import noise_jacobian_w as _noise_jacobian_w
from windcli.filters.fixedwing import propagate_state as _propagate_state
from windcli.filters.fixedwing import row_into as _row_into
from windcli.filters.runner import KERNEL_OUTPUTS, Prepared

NAME = "mekf"
VEHICLE = "fixedwing"
DESCRIPTION = (
    "MEKF-Wind of paper 000: quaternion multiplicative EKF, IMU in; GPS, mag, baro, pitot, "
    "AoA/sideslip pseudo-measurements"
)
STATES = (
    ("roll", "pitch", "yaw", "vel_n", "vel_e", "vel_d", "pos_n", "pos_e", "pos_d")
    + ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y")
    + ("accel_bias_z", "wind_n", "wind_e", "wind_d")
    + ("airspeed_scale", "alpha_offset", "beta_offset", "wind_mean_n", "wind_mean_e")
    + ("wind_mean_d",)
)
STATE_UNITS = (
    ("rad",) * 3 + ("m/s",) * 3 + ("m",) * 3 + ("rad/s",) * 3 + ("m/s^2",) * 3 + ("m/s",) * 3
) + ("1", "rad", "rad", "m/s", "m/s", "m/s")
G = fw.G  # m/s^2, as the simulator
#: internal state: q (4), v, x, w_b, a_b, w (the mean wind), s, b_alpha, b_beta, w_t
NX = 25
#: error state: eps_q, dv, dx, dw_b, da_b, dw, ds, db_alpha, db_beta, dw_t
NE = 24
X_S, X_BA, X_BB, X_WT = 19, 20, 21, 22  # internal offsets of the real-sensor states
E_S, E_BA, E_BB, E_WT = 18, 19, 20, 21  # their error offsets
#: the MEKF's own parameters after the shared ones (densities per sqrt(s); tau s; sigma m/s)
P_QS, P_QBA, P_QBB, P_TAUT, P_SIGT, P_NORM, P_SCALEON, P_CONSIDER = (
    fw.N_PARAMS + i for i in range(8)
)
N_MEKF_PARAMS = fw.N_PARAMS + 8
#: the noises of the model, in the order of :func:`noise_jacobian`: eq. 7's 15, then the
#: random walks of s, b_alpha, b_beta and the turbulence's 3 drives
N_NOISE = 21


#: the two models: the paper's MEKF-Wind (Table 2 noise, no real-sensor states) and the
#: default for real aircraft (airspeed scale, vane offsets, turbulence, GPS latency). The
#: values are those of the fields left as None; chosen on the realistic Monte-Carlo
#: campaign (benchmarks/fw_campaign.py --sensor-errors realistic, seeds 0-99 for tuning).
PRESETS: dict[str, dict] = {
    "paper": {
        "airspeed_scale": False,
        "normalise_angles": False,
        "beta_form": "quadratic",
        "alpha_offset": False,
        "beta_offset": False,
        "turbulence_sigma": 0.0,
        "airspeed_scale0": 1.0,
        "airspeed_scale_consider": False,
        "gps_latency": 0.0,
        "sigma_wind": 1e-2,
        "gps_pos_std": (1.0, 1.0, 1.0),
        "gps_vel_std": (0.1, 0.1, 0.1),
        "mag_std": 1e-5,
    },
    "realistic": {
        "airspeed_scale": True,
        "normalise_angles": True,
        "beta_form": "linear",
        "alpha_offset": True,
        "beta_offset": True,
        "turbulence_sigma": "auto",
        "mag_std": 4e-5,
        "airspeed_scale0": "auto",
        "airspeed_scale_consider": True,
        "gps_latency": "auto",
        "sigma_wind": 1e-2,
        "gps_pos_std": (1.0, 1.0, 1.0),
        "gps_vel_std": (0.1, 0.1, 0.1),
    },
}


@dataclass
class Config(FixedWingConfig):
    """MEKF-Wind settings: those of every fixed-wing filter
    (:class:`windcli.filters.fixedwing.FixedWingConfig`, where each is described), and the
    states for real sensors (module docstring, "Real sensors").

    Attributes
    ----------
    model : str
        ``"auto"`` (default), ``"realistic"`` or ``"paper"``: the defaults of every field
        below left as None (:data:`PRESETS`). ``"paper"`` is paper 000's MEKF-Wind with Table
        2's noise; ``"auto"`` runs it first and keeps it when it is healthy on the log, else
        takes ``"realistic"`` (:func:`_prepare_auto`; the estimates' metadata name the
        choice: ``model``, ``model_choice``).
    airspeed_scale : bool
        Estimate the pitot's scale factor ``s`` (pitot = ``s u_a``), a random walk.
    airspeed_scale0 : float or "auto"
        Its prior mean; ``"auto"`` (realistic model): the batch fit of the whole log's wind
        triangle (:func:`windcli.filters.fixedwing.estimate_airspeed_factor`), with its std
        times :data:`SCALE_FIT_STD_FACTOR` as the prior std.
    airspeed_scale_std : float
        The prior std with a number for ``airspeed_scale0`` (0.3: pitots read up to 30 % low).
    airspeed_scale_consider : bool
        Keep the scale at its prior (a consider, Schmidt-Kalman state: its uncertainty enters
        every update and the stds, its value is not updated). The realistic model's choice,
        with the batch fit as the prior: updating it from the filter drifts it (module
        docstring, "Real sensors").
    sigma_airspeed_scale : float
        Its random-walk density, 1/sqrt(s).
    normalise_angles : bool
        Divide the alpha and (linear) beta pseudo-measurements of eqs. 23 and 25 by the
        airspeed in their plane (module docstring, "Real sensors"): needed with the airspeed
        scale state, which the homogeneous forms would drive up.
    beta_form : str
        As for every fixed-wing filter (``"linear"`` with the realistic model).
    alpha_offset, beta_offset : bool
        Estimate a constant offset of the alpha / beta vane (vane = angle + offset).
    vane_offset_std : float
        Prior std of the offsets, rad.
    sigma_vane_offset : float
        Their random-walk density, rad/sqrt(s).
    turbulence_sigma, turbulence_tau : float
        The wind is a slowly varying mean (the random walk of ``sigma_wind``) plus a
        first-order Gauss-Markov turbulence of this stationary std (m/s per axis; 0: none)
        and time constant (s). ``wind_*`` are their sum, ``wind_mean_*`` the mean alone.
        ``turbulence_sigma = "auto"`` (realistic model): from the residuals of the batch
        airspeed fit (:func:`turbulence_prior`).
    sigma_wind, gps_pos_std, gps_vel_std, gps_latency, mag_std
        As for every fixed-wing filter, with the model's defaults (the realistic model's
        ``mag_std`` 4e-5 T, 9 % of the field: uncalibrated hard and soft iron).
    """

    model: str = "auto"
    airspeed_scale: bool | None = None
    airspeed_scale0: float | str | None = None
    airspeed_scale_std: float = 0.3
    airspeed_scale_consider: bool | None = None
    sigma_airspeed_scale: float = 1e-3
    normalise_angles: bool | None = None
    beta_form: str | None = None  # type: ignore[assignment]
    alpha_offset: bool | None = None
    beta_offset: bool | None = None
    vane_offset_std: float = math.radians(2.0)
    sigma_vane_offset: float = 1e-4
    turbulence_sigma: float | str | None = None
    turbulence_tau: float = 5.0
    sigma_wind: float | None = None  # type: ignore[assignment]
    gps_pos_std: tuple[float, float, float] | None = None  # type: ignore[assignment]
    gps_vel_std: tuple[float, float, float] | None = None  # type: ignore[assignment]
    gps_latency: float | str | None = None  # type: ignore[assignment]
    mag_std: float | None = None  # type: ignore[assignment]

    def __post_init__(self):
        # "auto": the fields stay unset until prepare chooses the model
        if not apply_preset(self, PRESETS, "[mekf] model", extra=("auto",)):
            return
        if not self.turbulence_tau > 0:
            raise fw.FilterError("[mekf] turbulence_tau must be > 0 s")
        if self.airspeed_scale0 != "auto" and not (
            isinstance(self.airspeed_scale0, (int, float)) and self.airspeed_scale0 > 0
        ):
            raise fw.FilterError('[mekf] airspeed_scale0 must be > 0 or "auto"')
        if self.normalise_angles and self.beta_form != "linear":
            raise fw.FilterError('[mekf] normalise_angles needs beta_form = "linear"')


#: ``model = "auto"`` takes the paper's filter when its health flags (the shared runner's,
#: :mod:`windcli.filters.health`) are set on fewer than this fraction of the rows
AUTO_MAX_FLAGGED = 0.01


def _prepare_auto(flight, calibration, config: Config) -> Prepared:
    """``model = "auto"``: run the paper's filter over the whole log; keep it when it is
    healthy there (flags on under :data:`AUTO_MAX_FLAGGED` of the rows: its model fits these
    sensors), else prepare the realistic model. The choice and why are in
    ``prep.info["attrs"]`` (the estimates' metadata)."""
    import sys

    from windcli.filters import health, runner

    mod = sys.modules[__name__]
    paper = dataclasses.replace(config, model="paper")
    prep = prepare(flight, calibration, paper)
    sched = runner.build_schedule(
        prep.inputs["t"], {k: v[:, 0] for k, v in prep.measurements.items()}, MEASUREMENTS
    )
    out = runner.execute(mod, prep, sched)
    frac, diverged = 1.0, out["status"][0] != 0
    if not diverged:
        rows = np.unique(sched.index[sched.kind == 0])
        h = health.assess_kernel(mod, prep, out, prep.inputs["t"][rows])
        frac = float(np.mean(h.column != 0)) if len(h.column) else 0.0
    if not diverged and frac < AUTO_MAX_FLAGGED:
        chosen = paper
        why = f"the paper's filter is healthy on this log ({frac:.1%} of rows flagged)"
    else:
        chosen = dataclasses.replace(config, model="realistic")
        why = (
            "the paper's filter diverged on this log"
            if diverged
            else f"the paper's filter is unhealthy on this log ({frac:.0%} of rows flagged)"
        )
        prep = prepare(flight, calibration, chosen)
    prep.info["config"] = chosen
    prep.info.setdefault("attrs", {}).update({"model": chosen.model, "model_choice": why})
    return prep


def needs(calibration) -> tuple[str, ...]:
    """imu and gps; the fixed-wing MEKF takes no calibration."""
    return NEEDS


# ----------------------------------------------------------------------------- prepare
def params_array(config: Config, b_ref=(2.4e-5, 0.0, 4.0e-5), has_pitot=True) -> np.ndarray:
    """The flat float64 parameter array of the kernel (layout: the ``P_*`` offsets); an
    ``"auto"`` model, not chosen yet (no log here), is taken as the realistic one."""
    config = config if config is not None else Config()
    if config.model == "auto":
        config = dataclasses.replace(config, model="realistic")
    p = fw.params_array(config, b_ref, has_pitot, n_params=N_MEKF_PARAMS)
    p[P_QS] = config.sigma_airspeed_scale if config.airspeed_scale else 0.0
    p[P_QBA] = config.sigma_vane_offset if config.alpha_offset else 0.0
    p[P_QBB] = config.sigma_vane_offset if config.beta_offset else 0.0
    sig_t = config.turbulence_sigma
    sig_t = TURBULENCE_FALLBACK if sig_t == "auto" else max(float(sig_t), 0.0)  # no log here
    p[P_TAUT], p[P_SIGT] = config.turbulence_tau, sig_t
    p[P_NORM] = 1.0 if config.normalise_angles else 0.0
    p[P_SCALEON] = 1.0 if config.airspeed_scale else 0.0
    p[P_CONSIDER] = 1.0 if config.airspeed_scale and config.airspeed_scale_consider else 0.0
    return p


def prepare(flight, calibration, config: Config) -> Prepared:
    """Vectorised preparation of one log for the kernel
    (:func:`windcli.filters.fixedwing.prepare_streams`), then :func:`initial_state`.

    Parameters
    ----------
    flight : Flight
        Needs ``imu`` and ``gps``; uses ``mag``, ``baro``, ``airspeed``, ``air_angles`` and
        ``attitude`` (initialisation only) when present.
    calibration
        Ignored (the fixed-wing filter has none); may be None.
    config : Config or None
        Settings (None: the defaults).

    Returns
    -------
    Prepared
        Inputs and measurement rows (see ``prepare_streams``), ``x0``, ``P0`` and ``params``.
    """
    config = config if config is not None else Config()
    if config.model == "auto":
        return _prepare_auto(flight, calibration, config)
    prep = fw.prepare_streams(flight, config, NX, NE)
    if (config.airspeed_scale and config.airspeed_scale0 == "auto") or (
        config.turbulence_sigma == "auto"
    ):
        m = prep.measurements
        fit = fw.estimate_airspeed_factor(
            m.get("gps_vel"), m.get("pitot"), m.get("alpha"), m.get("beta"),
            airspeed_min=config.airspeed_min,
        )  # fmt: skip
        prep.info["airspeed_fit"] = fit
        if fit["warning"]:
            prep.info.setdefault("warnings", []).append(fit["warning"])
    prep.x0 = initial_state(prep, float(prep.inputs["t"][0]), config)
    return prep


#: the batch fit's std is multiplied by this for the prior (its errors over the fit's std:
#: RMS 1.34 on the realistic profile's tuning seeds 0-39), floored at SCALE_FIT_STD_MIN
SCALE_FIT_STD_FACTOR = 1.5
SCALE_FIT_STD_MIN = 0.005


def scale_prior(prep: Prepared, config: Config) -> tuple[float, float]:
    """The airspeed scale's prior mean and std: the config's numbers, or the batch fit's
    (``airspeed_scale0 = "auto"``; 1 +- ``airspeed_scale_std`` when the fit failed)."""
    if config.airspeed_scale0 != "auto":
        return float(config.airspeed_scale0), float(config.airspeed_scale_std)
    fit = prep.info.get("airspeed_fit")
    if fit is None or fit["warning"]:
        return 1.0, float(config.airspeed_scale_std)
    s0 = 1.0 / fit["factor"]
    std = max(SCALE_FIT_STD_FACTOR * fit["std"] * s0**2, SCALE_FIT_STD_MIN)
    return s0, std


#: turbulence std over the batch fit's residual std (the smooth wind of the fit takes the
#: slow part of the turbulence: 1.6, tuned on the realistic profile's seeds 0-19), and the
#: std without a fit
TURBULENCE_FIT_FACTOR = 1.6
TURBULENCE_FALLBACK = 1.0


def turbulence_prior(prep: Prepared, config: Config) -> float:
    """``turbulence_sigma = "auto"``: the std of the batch airspeed fit's residuals, its
    measurement-noise part removed (the pitot averaged over a GPS interval, the GPS
    velocity), times :data:`TURBULENCE_FIT_FACTOR`, m/s; 0 on a calm flight, and
    :data:`TURBULENCE_FALLBACK` without a fit (no pitot, too few turns)."""
    fit = prep.info.get("airspeed_fit")
    if fit is None or fit["warning"] or not math.isfinite(fit.get("residual_std", math.nan)):
        return TURBULENCE_FALLBACK
    pt, gv = prep.measurements.get("pitot"), prep.measurements.get("gps_vel")
    n_avg = 1.0
    if pt is not None and gv is not None and len(pt) > 1 and len(gv) > 1:
        n_avg = max(float(np.median(np.diff(gv[:, 0])) / np.median(np.diff(pt[:, 0]))), 1.0)
    noise2 = config.pitot_std**2 / n_avg + float(np.mean(np.square(config.gps_vel_std)))
    return TURBULENCE_FIT_FACTOR * math.sqrt(max(fit["residual_std"] ** 2 - noise2, 0.0))


def initial_state(prep: Prepared, t0: float, config: Config) -> np.ndarray:
    """The initial state at the first event; sets ``prep.P0`` and ``prep.params`` too.

    Parameters
    ----------
    prep : Prepared
        From :func:`prepare`.
    t0 : float
        Time of the first event, s (log clock).
    config : Config
        Settings.

    Returns
    -------
    ndarray (19,)
        ``[q, v, x, w_b, a_b, w]`` (:func:`windcli.filters.fixedwing.initial_navigation`); P0
        diagonal in the error coordinates (the left NED attitude error per axis).
    """
    config = config if config is not None else Config()
    if config.model == "auto":  # the model prepare chose
        config = prep.info["config"]
    x19, var, b = fw.initial_navigation(prep, t0, config)
    meas = prep.measurements
    has_pitot = "pitot" in meas
    scale = bool(config.airspeed_scale) and has_pitot
    cfg = config
    if cfg.turbulence_sigma == "auto":
        cfg = dataclasses.replace(cfg, turbulence_sigma=turbulence_prior(prep, cfg))
    if scale != bool(config.airspeed_scale) or (
        (config.alpha_offset and "alpha" not in meas) or (config.beta_offset and "beta" not in meas)
    ):
        # a state without its sensor is unobservable: frozen (no prior, no drive)
        cfg = dataclasses.replace(
            cfg,
            airspeed_scale=scale,
            alpha_offset=bool(config.alpha_offset) and "alpha" in meas,
            beta_offset=bool(config.beta_offset) and "beta" in meas,
        )
    prep.params = params_array(cfg, b, has_pitot=has_pitot)
    x0 = np.zeros(NX)
    x0[:19] = x19
    # the state is the airspeed factor k = 1 / s (module docstring, "Real sensors")
    s0, s_std = scale_prior(prep, cfg)
    x0[X_S] = 1.0 / s0 if scale else 1.0
    if scale and config.wind0 is None and x0[X_S] != 1.0 and np.any(x19[16:19] != 0.0):
        # the direct method read the pitot as the airspeed; with the prior factor k0 the
        # airspeed is k0 pitot: w0 = v0 - k0 (v0 - w0)
        x0[16:19] = x19[4:7] - (x19[4:7] - x19[16:19]) * x0[X_S]
    P0 = np.zeros((NE, NE))
    P0[:18, :18] = np.diag(var)
    if scale:
        k2 = (s_std / s0**2) ** 2  # std of k = 1 / s
        P0[E_S, E_S] = k2
        if config.wind0 is None and np.any(x19[16:19] != 0.0):
            # the direct-method wind w0 = v - R v_a(k pitot) moves with k:
            # d w0 / d k = -R v_a / k = -(v0 - w0) / k, so the prior correlates them
            J = -(x0[4:7] - x0[16:19]) / x0[X_S]
            P0[15:18, 15:18] += np.outer(J, J) * k2
            P0[15:18, E_S] = P0[E_S, 15:18] = J * k2
    for on, e in ((cfg.alpha_offset, E_BA), (cfg.beta_offset, E_BB)):
        if on:
            P0[e, e] = cfg.vane_offset_std**2
    sig_t = max(float(cfg.turbulence_sigma), 0.0)
    for i in range(3):
        P0[E_WT + i, E_WT + i] = sig_t**2
    prep.P0 = P0
    return x0


# ----------------------------------------------------------------------------- numba model
@njit(cache=True, error_model="numpy")
def model_rates(xs, gyro, accel, noise, p):
    """Rates of the nonlinear model (eqs. 1-6 and the real-sensor states) at ``xs`` with the
    :data:`N_NOISE` noises (eq. 7's 15, the random walks of s, b_alpha, b_beta, the
    turbulence drives).

    Returns 24 values: the body angular rate (q_dot = 1/2 q * omega), v_dot, x_dot,
    w_b_dot, a_b_dot, w_dot, s_dot, b_alpha_dot, b_beta_dot, w_t_dot."""
    R = quat_rot(xs[0:4])
    out = np.empty(NE)
    f = np.empty(3)
    for i in range(3):
        out[i] = gyro[i] - xs[10 + i] + noise[i]
        f[i] = accel[i] - xs[13 + i] + noise[3 + i]
    for i in range(3):
        out[3 + i] = R[i, 0] * f[0] + R[i, 1] * f[1] + R[i, 2] * f[2]
        out[6 + i] = xs[4 + i]
        out[9 + i] = -xs[10 + i] / p[P_TAUG] + noise[6 + i]
        out[12 + i] = -xs[13 + i] / p[P_TAUA] + noise[9 + i]
        out[15 + i] = noise[12 + i]
        out[E_S + i] = noise[15 + i]  # s, b_alpha, b_beta: random walks
        out[E_WT + i] = -xs[X_WT + i] / p[P_TAUT] + noise[18 + i]
    out[5] += p[P_GRAV]
    return out


@njit(cache=True, error_model="numpy")
def _skew_into(F, r0, c0, u0, u1, u2, s):
    """F[r0:r0+3, c0:c0+3] = s S(u)."""
    F[r0, c0], F[r0 + 1, c0 + 1], F[r0 + 2, c0 + 2] = 0.0, 0.0, 0.0
    F[r0, c0 + 1], F[r0, c0 + 2] = -u2 * s, u1 * s
    F[r0 + 1, c0], F[r0 + 1, c0 + 2] = u2 * s, -u0 * s
    F[r0 + 2, c0], F[r0 + 2, c0 + 1] = -u1 * s, u0 * s


@njit(cache=True, error_model="numpy")
def _jacobian_into(F, R, xs, accel, p, dt, discrete):
    """Write ``A dt`` (the error dynamics, module docstring) on its structural pattern into F;
    with ``discrete`` the bias diagonals get ``exp(-dt / tau) - 1`` (exact on those blocks),
    else ``-dt / tau``. Other entries are left untouched (the caller zeroes F once)."""
    f0, f1, f2 = accel[0] - xs[13], accel[1] - xs[14], accel[2] - xs[15]
    n0 = R[0, 0] * f0 + R[0, 1] * f1 + R[0, 2] * f2
    n1 = R[1, 0] * f0 + R[1, 1] * f1 + R[1, 2] * f2
    n2 = R[2, 0] * f0 + R[2, 1] * f1 + R[2, 2] * f2
    _skew_into(F, 3, 0, n0, n1, n2, -dt)  # dv / eps_q = -S(R f)
    if discrete:
        eg, ea = math.expm1(-dt / p[P_TAUG]), math.expm1(-dt / p[P_TAUA])
        et = math.expm1(-dt / p[P_TAUT])
    else:
        eg, ea, et = -dt / p[P_TAUG], -dt / p[P_TAUA], -dt / p[P_TAUT]
    for i in range(3):
        for j in range(3):
            F[i, 9 + j] = -R[i, j] * dt  # eps_q / dw_b = -R   (eq. 41; eq. 47 prints +R)
            F[3 + i, 12 + j] = -R[i, j] * dt  # dv / da_b = -R
        F[6 + i, 3 + i] = dt  # dx / dv = I
        F[9 + i, 9 + i] = eg
        F[12 + i, 12 + i] = ea
        F[E_WT + i, E_WT + i] = et  # dw_t / dw_t = -1 / tau_t (Gauss-Markov turbulence)


@njit(cache=True, error_model="numpy")
def error_jacobian(xs, gyro, accel, p):
    """A (24 x 24) of the linearised error dynamics (module docstring, eqs. 41-47)."""
    F = np.zeros((NE, NE))
    _jacobian_into(F, quat_rot(xs[0:4]), xs, accel, p, 1.0, False)
    return F


@njit(cache=True, error_model="numpy")
def noise_jacobian(xs):
    """A_n (24 x 21) of eq. 48 (noise order of eq. 7), then identity for the six noises of
    the real-sensor states (:func:`model_rates`)."""
    R = quat_rot(xs[0:4])
    An = np.zeros((NE, N_NOISE))
    for i in range(3):
        for j in range(3):
            An[i, j] = R[i, j]
            An[3 + i, 3 + j] = R[i, j]
        An[9 + i, 6 + i] = 1.0
        An[12 + i, 9 + i] = 1.0
        An[15 + i, 12 + i] = 1.0
        An[E_S + i, 15 + i] = 1.0
        An[E_WT + i, 18 + i] = 1.0
    return An


@njit(cache=True, error_model="numpy")
def _f_times(G, In, Rdt, B, dt, eg, ea, et):
    """G = F In with F = A dt on its structure (module docstring): ``Rdt = R dt`` (the -R
    blocks of eps_q / dw_b and dv / da_b), ``B = -S(R f) dt`` (dv / eps_q), ``dt`` (dx / dv),
    ``eg, ea, et = exp(-dt / tau) - 1`` on the bias and turbulence diagonals; the rows of the
    mean wind, s and the vane offsets (random walks) are zero. 36 structural non-zeros
    instead of 576."""
    for k in range(NE):
        for i in range(3):
            G[i, k] = -(Rdt[i, 0] * In[9, k] + Rdt[i, 1] * In[10, k] + Rdt[i, 2] * In[11, k])
            G[3 + i, k] = (
                B[i, 0] * In[0, k]
                + B[i, 1] * In[1, k]
                + B[i, 2] * In[2, k]
                - (Rdt[i, 0] * In[12, k] + Rdt[i, 1] * In[13, k] + Rdt[i, 2] * In[14, k])
            )
            G[6 + i, k] = dt * In[3 + i, k]
            G[9 + i, k] = eg * In[9 + i, k]
            G[12 + i, k] = ea * In[12 + i, k]
            G[15 + i, k] = 0.0
            G[E_S + i, k] = 0.0
            G[E_WT + i, k] = et * In[E_WT + i, k]


@njit(cache=True, error_model="numpy")
def _propagate(xs, P, gyro, accel, p, dt, wind_on, R, Rdt, B, G, M):
    """One step: state (exact, :func:`_propagate_state`) and P <- Phi P Phi^T + Q dt.

    R, Rdt, B (3 x 3), G, M (24 x 24) are work arrays. With Phi = I + F (F = A dt, 36
    non-zeros), ``Phi P Phi^T = P + G + G^T + F G^T`` with ``G = F P`` (:func:`_f_times`
    twice: ``F G^T = (F (F P)^T)`` is symmetric), upper triangle formed, then mirrored."""
    quat_rot_into(xs[0:4], R)
    f0, f1, f2 = accel[0] - xs[13], accel[1] - xs[14], accel[2] - xs[15]
    n0 = R[0, 0] * f0 + R[0, 1] * f1 + R[0, 2] * f2
    n1 = R[1, 0] * f0 + R[1, 1] * f1 + R[1, 2] * f2
    n2 = R[2, 0] * f0 + R[2, 1] * f1 + R[2, 2] * f2
    for i in range(3):
        for j in range(3):
            Rdt[i, j] = R[i, j] * dt
    _skew_into(B, 0, 0, n0, n1, n2, -dt)  # dv / eps_q = -S(R f) dt
    eg1, ea1 = math.exp(-dt / p[P_TAUG]), math.exp(-dt / p[P_TAUA])
    eg, ea = eg1 - 1.0, ea1 - 1.0
    et1 = math.exp(-dt / p[P_TAUT])
    et = et1 - 1.0
    _f_times(G, P, Rdt, B, dt, eg, ea, et)  # G = F P
    # M = F G^T: M[i, k] = sum_j F[i, j] G[k, j] (symmetric: F P F^T)
    for k in range(NE):
        for i in range(3):
            M[i, k] = -(Rdt[i, 0] * G[k, 9] + Rdt[i, 1] * G[k, 10] + Rdt[i, 2] * G[k, 11])
            M[3 + i, k] = (
                B[i, 0] * G[k, 0]
                + B[i, 1] * G[k, 1]
                + B[i, 2] * G[k, 2]
                - (Rdt[i, 0] * G[k, 12] + Rdt[i, 1] * G[k, 13] + Rdt[i, 2] * G[k, 14])
            )
            M[6 + i, k] = dt * G[k, 3 + i]
            M[9 + i, k] = eg * G[k, 9 + i]
            M[12 + i, k] = ea * G[k, 12 + i]
            M[15 + i, k] = 0.0
            M[E_S + i, k] = 0.0
            M[E_WT + i, k] = et * G[k, E_WT + i]
    for i in range(NE):
        for k in range(i, NE):
            s = P[i, k] + G[i, k] + G[k, i] + 0.5 * (M[i, k] + M[k, i])
            P[i, k] = s
            P[k, i] = s
    # A_n Q A_n^T dt: diagonal for isotropic densities (R R^T = I, module docstring)
    qg, qa = p[P_SG] ** 2 * dt, p[P_SA] ** 2 * dt
    qbg, qba = p[P_SBG] ** 2 * dt, p[P_SBA] ** 2 * dt
    qw = p[P_SW] ** 2 * dt if wind_on else 0.0
    # turbulence: the exact discrete drive of a stationary Gauss-Markov process (always on:
    # its variance stays sigma_t^2 before the flight is established)
    qt = p[P_SIGT] ** 2 * (-math.expm1(-2.0 * dt / p[P_TAUT]))
    for i in range(3):
        P[i, i] += qg
        P[3 + i, 3 + i] += qa
        P[9 + i, 9 + i] += qbg
        P[12 + i, 12 + i] += qba
        P[15 + i, 15 + i] += qw
        P[E_WT + i, E_WT + i] += qt
    if wind_on:  # the scale and offsets drift only once the air data are used
        P[E_S, E_S] += p[P_QS] ** 2 * dt
        P[E_BA, E_BA] += p[P_QBA] ** 2 * dt
        P[E_BB, E_BB] += p[P_QBB] ** 2 * dt
    _propagate_state(xs, R, gyro, accel, p, dt, eg1, ea1)
    for i in range(3):
        xs[X_WT + i] *= et1


# ----------------------------------------------------------------------------- measurements
# Work vector W (length 12): :mod:`windcli.filters.fixedwing` (air data section), with the
# wind the total w + w_t (mean plus turbulence).


@njit(cache=True, error_model="numpy")
def _air_total_into(W, xs, R):
    """W[0:3] = v~ = v - (w + w_t) (NED), W[3:6] = v_a = R^T v~ (body, eqs. 19 and 22)."""
    for i in range(3):
        W[i] = xs[4 + i] - xs[16 + i] - xs[X_WT + i]
    for i in range(3):
        W[3 + i] = R[0, i] * W[0] + R[1, i] * W[1] + R[2, i] * W[2]


@njit(cache=True, error_model="numpy")
def _normalise_row(W, k, h):
    """The angle row divided by the airspeed in its plane: ``h / rho`` with ``rho = |(u_a,
    w_a)|`` (alpha) or ``|(u_a, v_a)|`` (linear beta), ``h / rho = sin(y - angle)``; the body
    row W[6:9] becomes ``(c - h a / rho^2) / rho``, ``a = (u_a, 0, w_a)`` or ``(u_a, v_a,
    0)`` (the gradient of rho times rho). Returns (h / rho, rho)."""
    u, v, w = W[3], W[4], W[5]
    a1 = 0.0 if k == 6 else v
    a2 = w if k == 6 else 0.0
    r2 = u * u + a1 * a1 + a2 * a2
    rho = math.sqrt(r2)
    f = h / r2
    W[6] = (W[6] - f * u) / rho
    W[7] = (W[7] - f * a1) / rho
    W[8] = (W[8] - f * a2) / rho
    return h / rho, rho


@njit(cache=True, error_model="numpy")
def vane_angle(k, xs, y):
    """The measured angle of kind k (6 alpha, 7 beta) less the estimated vane offset, rad."""
    return y - (xs[X_BA] if k == 6 else xs[X_BB])


@njit(cache=True, error_model="numpy")
def _jacobian_rows(k, xs, R, y_angle, p, H, W):
    """Write H (kind k) into the first rows of the (3 x 18) work array H (zeroed here);
    returns the measurement dimension. For the airspeed kinds W is filled (see above)."""
    for i in range(3):
        for j in range(NE):
            H[i, j] = 0.0
    if k == 1 or k == 2:
        o = 3 if k == 1 else 6
        for i in range(3):
            H[i, o + i] = 1.0
        return 3
    if k == 3:
        b0, b1, b2 = p[P_B], p[P_B + 1], p[P_B + 2]
        for i in range(3):
            # row i of R^T S(b) is r^T S(b) = (r x b)^T with r = R[:, i]
            r0, r1, r2 = R[0, i], R[1, i], R[2, i]
            H[i, 0] = r1 * b2 - r2 * b1
            H[i, 1] = r2 * b0 - r0 * b2
            H[i, 2] = r0 * b1 - r1 * b0
        return 3
    if k == 4:
        H[0, 8] = 1.0
        return 1
    _air_total_into(W, xs, R)
    ya = vane_angle(k, xs, y_angle)
    hv = _row_into(W, k, ya, p)
    rho = 1.0
    if k >= 6 and p[P_NORM] != 0.0:
        rho = _normalise_row(W, k, hv)[1]
    # g = R c; d(c^T v_a) = g^T (S(v~) eps_q + dv - dw - dw_t), g^T S(v~) = (g x v~)^T;
    # with the airspeed factor k the pitot reads u_a / k: its row is that of u_a over k, and
    # -u_a / k^2 on dk
    sc = 1.0 / xs[X_S] if k == 5 and p[P_SCALEON] != 0.0 else 1.0
    g0 = sc * (R[0, 0] * W[6] + R[0, 1] * W[7] + R[0, 2] * W[8])
    g1 = sc * (R[1, 0] * W[6] + R[1, 1] * W[7] + R[1, 2] * W[8])
    g2 = sc * (R[2, 0] * W[6] + R[2, 1] * W[7] + R[2, 2] * W[8])
    H[0, 0] = g1 * W[2] - g2 * W[1]
    H[0, 1] = g2 * W[0] - g0 * W[2]
    H[0, 2] = g0 * W[1] - g1 * W[0]
    H[0, 3], H[0, 4], H[0, 5] = g0, g1, g2
    H[0, 15], H[0, 16], H[0, 17] = -g0, -g1, -g2
    H[0, E_WT], H[0, E_WT + 1], H[0, E_WT + 2] = -g0, -g1, -g2
    if k == 5:
        if p[P_SCALEON] != 0.0:
            H[0, E_S] = -W[3] / xs[X_S] ** 2
    else:
        # c(z, y - b): d/db = -dc/dy = the noise Jacobian (eqs. 33-34) at y - b
        H[0, E_BA if k == 6 else E_BB] = _noise_jacobian_w(W, k, ya, p) / rho
    return 1


@njit(cache=True, error_model="numpy")
def meas_model(k, xs, y_angle, p):
    """h(z) of kind k (1..7, MEASUREMENTS order) as 3 values (scalar kinds in [0]): the pitot
    ``u_a`` (eq. 22), ``u_a / k`` with the airspeed factor k; for alpha and beta the
    transformed measurement c(z, y_angle - b) of eqs. 23-24 with the vane offset b taken off
    (its target is 0), divided by the airspeed in its plane when normalised."""
    R = quat_rot(xs[0:4])
    h = np.zeros(3)
    if k == 1:
        for i in range(3):
            h[i] = xs[4 + i]
    elif k == 2:
        for i in range(3):
            h[i] = xs[7 + i]
    elif k == 3:
        for i in range(3):
            h[i] = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]
    elif k == 4:
        h[0] = xs[9]
    else:
        W = np.zeros(12)
        _air_total_into(W, xs, R)
        h[0] = _row_into(W, k, vane_angle(k, xs, y_angle), p)
        if k == 5 and p[P_SCALEON] != 0.0:
            h[0] /= xs[X_S]
        elif k >= 6 and p[P_NORM] != 0.0:
            h[0] = _normalise_row(W, k, h[0])[0]
    return h


@njit(cache=True, error_model="numpy")
def meas_jacobian(k, xs, y_angle, p):
    """H (3 x 24; scalar kinds in row 0) of kind k in the error coordinates (eq. 31)."""
    H = np.zeros((3, NE))
    _jacobian_rows(k, xs, quat_rot(xs[0:4]), y_angle, p, H, np.zeros(12))
    return H


@njit(cache=True, error_model="numpy")
def angle_noise_jacobian(k, xs, y, p):
    """d c(z, y - b - n) / d n at n = 0 for alpha (6) and beta (7): eqs. 33-34, corrected."""
    W = np.zeros(12)
    _air_total_into(W, xs, quat_rot(xs[0:4]))
    nj = _noise_jacobian_w(W, k, vane_angle(k, xs, y), p)
    if p[P_NORM] != 0.0:
        nj /= math.sqrt(W[3] ** 2 + (W[5] if k == 6 else W[4]) ** 2)
    return nj


@njit(cache=True, error_model="numpy")
def _mean_air_into(W, P, R):
    """W[9:12] = E[v_a] to second order in P for z = z_hat (+) e, e ~ N(0, P) (Appendix C,
    eqs. 58-61 completed): v_a_hat + R^T (1/2 (P_qq - tr(P_qq) I) v~ - vee(C^T - C)),
    C = P_q,v~ = P_qv - P_qw - P_qw_t, E[eps_q x e_v~] = vee(C^T - C). Needs W[0:6]
    (``_air_total_into``)."""
    tr = P[0, 0] + P[1, 1] + P[2, 2]
    t = E_WT
    cr0 = (P[1, 5] - P[1, 17] - P[1, t + 2]) - (P[2, 4] - P[2, 16] - P[2, t + 1])
    cr1 = (P[2, 3] - P[2, 15] - P[2, t]) - (P[0, 5] - P[0, 17] - P[0, t + 2])
    cr2 = (P[0, 4] - P[0, 16] - P[0, t + 1]) - (P[1, 3] - P[1, 15] - P[1, t])
    d0 = 0.5 * (P[0, 0] * W[0] + P[0, 1] * W[1] + P[0, 2] * W[2] - tr * W[0]) - cr0
    d1 = 0.5 * (P[1, 0] * W[0] + P[1, 1] * W[1] + P[1, 2] * W[2] - tr * W[1]) - cr1
    d2 = 0.5 * (P[2, 0] * W[0] + P[2, 1] * W[1] + P[2, 2] * W[2] - tr * W[2]) - cr2
    for i in range(3):
        W[9 + i] = W[3 + i] + R[0, i] * d0 + R[1, i] * d1 + R[2, i] * d2


@njit(cache=True, error_model="numpy")
def mean_air_velocity(xs, P):
    """E[v_a] (3,) to second order in P (:func:`_mean_air_into`)."""
    R = quat_rot(xs[0:4])
    W = np.zeros(12)
    _air_total_into(W, xs, R)
    _mean_air_into(W, P, R)
    return W[9:12].copy()


@njit(cache=True, error_model="numpy")
def _angle_corrections_w(W, k, P, y, p, R):
    """(state_term, noise_bias, noise_var) of angle kind k (:func:`angle_corrections`) with W
    holding v~, v_a (``_air_into``); no allocation."""
    _mean_air_into(W, P, R)
    s, co = math.sin(y), math.cos(y)
    u, v, w = W[3], W[4], W[5]
    du, dv, dw = W[9] - u, W[10] - v, W[11] - w
    if k == 6:
        bias, var = fw.angle_noise_moments(k, u, w, p)
        return s * du - co * dw, bias, var
    if p[P_BFORM] != 0.0:
        bias, var = fw.angle_noise_moments(k, u, v, p)
        return s * du - co * dv, bias, var
    # quadratic beta: E[v_a^T B v_a] = E[v_a]^T B E[v_a] + tr(B Cov(v_a)), Cov = J P J^T with
    # rows i = 0, 1 of J = R^T [S(v~), I, 0, 0, 0, -I]: j_i = (r_i x v~, r_i, -r_i), r_i = R[:, i]
    b0, b1 = s * s, -co * co
    state = 2.0 * (b0 * u * du + b1 * v * dv)
    for i in range(2):
        r0, r1, r2 = R[0, i], R[1, i], R[2, i]
        j0 = r1 * W[2] - r2 * W[1]
        j1 = r2 * W[0] - r0 * W[2]
        j2 = r0 * W[1] - r1 * W[0]
        # j^T P j over the blocks eps_q (0:3), v (3:6), w (15:18), w_t (21:24); jv = (r,
        # -r, -r): the velocity part is the variance of dv - dw - dw_t
        acc = 0.0
        t = E_WT
        for a in range(3):
            ja = j0 if a == 0 else (j1 if a == 1 else j2)
            ra = r0 if a == 0 else (r1 if a == 1 else r2)
            for b in range(3):
                jb = j0 if b == 0 else (j1 if b == 1 else j2)
                rb = r0 if b == 0 else (r1 if b == 1 else r2)
                acc += ja * jb * P[a, b]
                acc += 2.0 * ja * rb * (P[a, 3 + b] - P[a, 15 + b] - P[a, t + b])
                vv = P[3 + a, 3 + b] - 2.0 * P[3 + a, 15 + b] + P[15 + a, 15 + b]
                vv += -2.0 * P[3 + a, t + b] + 2.0 * P[15 + a, t + b] + P[t + a, t + b]
                acc += ra * rb * vv
        state += (b0 if i == 0 else b1) * acc
    bias, var = fw.angle_noise_moments(k, u, v, p)
    return state, bias, var


@njit(cache=True, error_model="numpy")
def angle_corrections(k, xs, P, y, p):
    """Appendix C quantities of an angle kind (6 alpha, 7 beta), module docstring, at the
    measured angle y less the estimated vane offset.

    Returns (state_term, noise_bias, noise_var): ``E_z[c(z, y)] - c(z_hat, y)`` (second
    order in P), the mean ``b_n`` of ``c(z, angle(z) + n)`` over the vane noise at z_hat, and
    its variance."""
    R = quat_rot(xs[0:4])
    W = np.zeros(12)
    _air_total_into(W, xs, R)
    return _angle_corrections_w(W, k, P, vane_angle(k, xs, y), p, R)


# ----------------------------------------------------------------------------- update
@njit(cache=True, error_model="numpy")
def _inject(xs, dx):
    """z_hat (+) dx: q <- exp(dx_q) * q (left, eq. 38; Algorithm 1 line 5), the rest added."""
    th2 = dx[0] ** 2 + dx[1] ** 2 + dx[2] ** 2
    th = math.sqrt(th2)
    c = math.cos(0.5 * th)
    sn = 0.5 - th2 / 48.0 if th < 1e-6 else math.sin(0.5 * th) / th
    e1, e2, e3 = sn * dx[0], sn * dx[1], sn * dx[2]
    a0, a1, a2, a3 = xs[0], xs[1], xs[2], xs[3]
    q0 = c * a0 - e1 * a1 - e2 * a2 - e3 * a3
    q1 = c * a1 + e1 * a0 + e2 * a3 - e3 * a2
    q2 = c * a2 - e1 * a3 + e2 * a0 + e3 * a1
    q3 = c * a3 + e1 * a2 - e2 * a1 + e3 * a0
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    xs[0], xs[1], xs[2], xs[3] = q0 * n, q1 * n, q2 * n, q3 * n
    for i in range(NE - 3):
        xs[4 + i] += dx[3 + i]


@njit(cache=True, error_model="numpy")
def retract(xs, dx):
    """z_hat (+) dx as a new array (the inverse of the error, used by the tests)."""
    out = xs.copy()
    _inject(out, dx)
    return out


@njit(cache=True, error_model="numpy")
def _update(xs, P, m, H, z, Rm, gate, innov_out, HP, Kt, D, S, Si, hc, hn, dx, consider):
    """EKF update with the m (<= 3) rows of H, innovation z and noise Rm; Joseph form.

    Returns (nis, accepted, ok). Work arrays: HP, Kt (3 x 18: H P and K^T), D (18 x 3), S, Si
    (3 x 3), hc (3 x 18 int), hn (3 int), dx (18). The Joseph form (I - K H) P (I - K H)^T +
    K Rm K^T is expanded as P - K HP + (K S - (HP)^T) K^T (S = HP H^T + Rm), identical to it
    for any gain K (its second term vanishes only in exact arithmetic at the optimal gain),
    formed with contiguous inner loops and symmetrised. ``consider`` >= 0: that error
    component is a consider (Schmidt) state, its gain row zeroed (the Joseph form stays the
    exact covariance of the gain used)."""
    for i in range(m):
        innov_out[i] = z[i]
        hn[i] = 0
        for j in range(NE):
            if H[i, j] != 0.0:
                hc[i, hn[i]] = j
                hn[i] += 1
    for i in range(m):
        for k in range(NE):
            HP[i, k] = 0.0
        for c in range(hn[i]):
            j = hc[i, c]
            a = H[i, j]
            for k in range(NE):
                HP[i, k] += a * P[j, k]
    for i in range(m):
        for j in range(m):
            s = Rm[i, j]
            for c in range(hn[j]):
                l = hc[j, c]
                s += HP[i, l] * H[j, l]
            S[i, j] = s
    if m == 1:
        if not (S[0, 0] > 0.0) or not np.isfinite(S[0, 0]):
            return math.nan, 0, False
        Si[0, 0] = 1.0 / S[0, 0]
    else:
        # 3 x 3 inverse by cofactors (S symmetric positive definite)
        c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
        c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
        c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
        det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
        if not (det > 0.0) or not np.isfinite(det):
            return math.nan, 0, False
        Si[0, 0], Si[0, 1], Si[0, 2] = c00 / det, c01 / det, c02 / det
        Si[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
        Si[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
        Si[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
        Si[1, 0], Si[2, 0], Si[2, 1] = Si[0, 1], Si[0, 2], Si[1, 2]
    nis = 0.0
    for i in range(m):
        for j in range(m):
            nis += z[i] * Si[i, j] * z[j]
    if not (nis <= gate):
        return nis, 0, np.isfinite(nis)
    # K^T = Si HP (Si symmetric), D = K S - (HP)^T
    for j in range(m):
        for k in range(NE):
            s = 0.0
            for l in range(m):
                s += Si[j, l] * HP[l, k]
            Kt[j, k] = s
        if consider >= 0:
            Kt[j, consider] = 0.0
    for i in range(NE):
        for j in range(m):
            s = -HP[j, i]
            for l in range(m):
                s += Kt[l, i] * S[l, j]
            D[i, j] = s
        s = 0.0
        for j in range(m):
            s += Kt[j, i] * z[j]
        dx[i] = s
    _inject(xs, dx)
    if m == 1:
        # scalar: P - (K HP^T + HP K^T) + S K K^T, each term symmetric in (i, k) as written,
        # so the full matrix comes out exactly symmetric without a mirror pass
        s0 = S[0, 0]
        for i in range(NE):
            a, h = Kt[0, i], HP[0, i]
            for k in range(NE):
                P[i, k] += s0 * (a * Kt[0, k]) - (a * HP[0, k] + h * Kt[0, k])
        return nis, 1, True
    for i in range(NE):
        for j in range(m):
            a, d = Kt[j, i], D[i, j]
            for k in range(NE):
                P[i, k] += d * Kt[j, k] - a * HP[j, k]
    for i in range(NE):
        for k in range(i + 1, NE):
            s = 0.5 * (P[i, k] + P[k, i])
            P[i, k] = s
            P[k, i] = s
    return nis, 1, True


@njit(cache=True, error_model="numpy")
def _measure(k, xs, P, y, p, R, H, z, Rm, W):
    """Fill H, innovation z and noise Rm for kind k with measurement row values y; returns m."""
    quat_rot_into(xs[0:4], R)
    m = _jacobian_rows(k, xs, R, y[0], p, H, W)
    for i in range(3):
        for j in range(3):
            Rm[i, j] = 0.0
    if k == 1 or k == 2:
        o, r = (4, P_RV) if k == 1 else (7, P_RX)
        for i in range(3):
            z[i] = y[i] - xs[o + i]
            Rm[i, i] = p[r + i] ** 2
    elif k == 3:
        for i in range(3):
            hb = R[0, i] * p[P_B] + R[1, i] * p[P_B + 1] + R[2, i] * p[P_B + 2]
            z[i] = y[i] - hb
            Rm[i, i] = p[P_RM] ** 2
    elif k == 4:
        z[0] = y[0] - xs[9]
        Rm[0, 0] = p[P_RB] ** 2
    elif k == 5:
        if p[P_SCALEON] != 0.0:
            kf = xs[X_S]
            hp = W[3] / kf
            z[0] = y[0] - hp
        else:
            z[0] = y[0] - W[3]
        Rm[0, 0] = p[P_RP] ** 2
    else:
        ya = vane_angle(k, xs, y[0])
        hv = _row_into(W, k, ya, p)
        if p[P_NORM] != 0.0:
            # sin(y - angle): zero mean at the true state, variance (1 - e^{-2 s^2}) / 2
            # exactly (the state term of Appendix C is left out: second order, and the
            # normalised form is nearly linear in the angle)
            hn, rho = _normalise_row(W, k, hv)
            z[0] = -hn
            sig = p[P_RAL] if k == 6 else p[P_RBE]
            if p[P_BIASCORR] != 0.0:
                Rm[0, 0] = 0.5 * (-math.expm1(-2.0 * sig * sig))
            else:
                Rm[0, 0] = (_noise_jacobian_w(W, k, ya, p) / rho * sig) ** 2
        elif p[P_BIASCORR] != 0.0:
            st, bn, var = _angle_corrections_w(W, k, P, ya, p, R)
            z[0] = -(hv + st - bn)  # the pseudo-measurement is 0 (eqs. 27-29)
            Rm[0, 0] = var
        else:
            z[0] = -hv
            sig = p[P_RAL] if k == 6 else p[P_RBE]
            Rm[0, 0] = (_noise_jacobian_w(W, k, ya, p) * sig) ** 2
    return m


# ----------------------------------------------------------------------------- recording
@njit(cache=True, error_model="numpy")
def euler_jacobian(q):
    """d(roll, pitch, yaw) / d eps_q (3 x 3) for the left NED error: W(roll, pitch)^-1 R^T."""
    R = quat_rot(q)
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    tp = math.tan(pitch)
    Wi = np.empty((3, 3))
    Wi[0, 0], Wi[0, 1], Wi[0, 2] = 1.0, sr * tp, cr * tp
    Wi[1, 0], Wi[1, 1], Wi[1, 2] = 0.0, cr, -sr
    Wi[2, 0], Wi[2, 1], Wi[2, 2] = 0.0, sr / cp, cr / cp
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = Wi[i, 0] * R[j, 0] + Wi[i, 1] * R[j, 1] + Wi[i, 2] * R[j, 2]
    return M


@njit(cache=True, error_model="numpy")
def _record(xs, P, Xo, So, R):
    """One output row (:data:`STATES`): Euler angles (ZYX), v, x, the biases, the wind (mean
    plus turbulence), s, the vane offsets, the mean wind; std of the Euler angles from the
    error-angle covariance mapped by :func:`euler_jacobian` (R: a 3 x 3 work array), of the
    wind from ``P_ww + P_tt + 2 P_wt``."""
    quat_rot_into(xs[0:4], R)
    roll = math.atan2(R[2, 1], R[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    Xo[0], Xo[1], Xo[2] = roll, pitch, math.atan2(R[1, 0], R[0, 0])
    for i in range(12):
        Xo[3 + i] = xs[4 + i]
    for i in range(3):
        Xo[15 + i] = xs[16 + i] + xs[X_WT + i]
        Xo[E_S + i] = xs[X_S + i]
        Xo[E_WT + i] = xs[16 + i]
    Xo[E_S] = 1.0 / xs[X_S]  # the scale s = 1 / k
    for i in range(3, NE):
        So[i] = math.sqrt(P[i, i]) if P[i, i] >= 0.0 else math.nan
    for i in range(3):
        s = P[15 + i, 15 + i] + P[E_WT + i, E_WT + i] + 2.0 * P[15 + i, E_WT + i]
        So[15 + i] = math.sqrt(s) if s >= 0.0 else math.nan
        So[E_WT + i] = math.sqrt(P[15 + i, 15 + i]) if P[15 + i, 15 + i] >= 0.0 else math.nan
    So[E_S] *= Xo[E_S] * Xo[E_S]  # std of 1 / k: std(k) / k^2
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    tp = sr * math.tan(pitch), cr * math.tan(pitch)
    for i in range(3):
        # row i of W^-1 R^T: W^-1 rows (1, sr tp, cr tp), (0, cr, -sr), (0, sr / cp, cr / cp)
        if i == 0:
            w0, w1, w2 = 1.0, tp[0], tp[1]
        elif i == 1:
            w0, w1, w2 = 0.0, cr, -sr
        else:
            w0, w1, w2 = 0.0, sr / cp, cr / cp
        m0 = w0 * R[0, 0] + w1 * R[0, 1] + w2 * R[0, 2]
        m1 = w0 * R[1, 0] + w1 * R[1, 1] + w2 * R[1, 2]
        m2 = w0 * R[2, 0] + w1 * R[2, 1] + w2 * R[2, 2]
        s = (
            m0 * (P[0, 0] * m0 + P[0, 1] * m1 + P[0, 2] * m2)
            + m1 * (P[1, 0] * m0 + P[1, 1] * m1 + P[1, 2] * m2)
            + m2 * (P[2, 0] * m0 + P[2, 1] * m1 + P[2, 2] * m2)
        )
        So[i] = math.sqrt(s) if s >= 0.0 else math.nan


# ----------------------------------------------------------------------------- kernel
@njit(cache=True, error_model="numpy")
def _loop(t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, p):
    """The MEKF-Wind loop (Algorithm 1) over the schedule; runner.KERNEL_OUTPUTS plus the full
    covariance at every ``p[P_COVEVERY]``-th input row (an empty array when it is 0; a
    parameter rather than an argument, so that one compiled loop serves both callers)."""
    every = int(p[P_COVEVERY])
    n_in = gyro.shape[0]
    n_ev = t.shape[0]
    X, STD, mk, mr, mo, nis, acc_, innov, status = kernel_outputs(kind, n_in, NE, 3)
    n_cov = (n_in + every - 1) // every if every > 0 else 0
    COV = np.full((n_cov, NE, NE), np.nan)
    xs = x0.copy()
    P = np.empty((NE, NE))
    for i in range(NE):
        for j in range(NE):
            P[i, j] = 0.5 * (P0[i, j] + P0[j, i])
    # work arrays, allocated once (F zero off the structural pattern of A)
    R = np.empty((3, 3))
    Rdt = np.empty((3, 3))
    B = np.empty((3, 3))
    Y = np.empty((NE, NE))
    Z = np.empty((NE, NE))
    H = np.zeros((3, NE))
    HP = np.empty((3, NE))
    Kt = np.empty((3, NE))
    D = np.empty((NE, 3))
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    Rm = np.zeros((3, 3))
    hc = np.zeros((3, NE), np.int64)
    hn = np.zeros(3, np.int64)
    z = np.zeros(3)
    dx = np.zeros(NE)
    y = np.zeros(3)
    Wa = np.zeros(12)
    has_pitot = p[P_HASPITOT] != 0.0
    consider = E_S if p[P_CONSIDER] != 0.0 else -1
    vmin, lp_tau, max_step = p[P_VMIN], p[P_LPTAU], p[P_MAXSTEP]
    # np.int64(0) / np.bool_(False), not 0 / False: a literal first value makes numba compile
    # every helper they reach twice (for Literal[int](0), then int64)
    est = np.bool_(False)
    lp = math.nan
    t_lp = 0.0
    cur = -1
    tc = t[0]
    im = np.int64(0)
    # input sample times (from the schedule; NaN for samples outside it)
    interp = p[P_INTERP] != 0.0
    t_in = np.full(n_in, np.nan)
    for e in range(n_ev):
        if kind[e] == 0:
            t_in[index[e]] = t[e]
    gm = np.empty(3)
    am = np.empty(3)
    for e in range(n_ev):
        dt = t[e] - tc
        if cur >= 0 and dt > 0.0:
            nsub = int(math.ceil(dt / max_step)) if max_step > 0.0 else 1
            h = dt / nsub
            for j in range(nsub):
                # the samples at the sub-step's midpoint: linear between input cur and the
                # next one (second order for instantaneous samples), else held (ZOH)
                lam = -1.0
                if interp and cur + 1 < n_in and t_in[cur + 1] > t_in[cur]:
                    lam = (tc + (j + 0.5) * h - t_in[cur]) / (t_in[cur + 1] - t_in[cur])
                if lam > 0.0:
                    lam = min(lam, 1.0)
                    for i in range(3):
                        gm[i] = gyro[cur, i] + lam * (gyro[cur + 1, i] - gyro[cur, i])
                        am[i] = accel[cur, i] + lam * (accel[cur + 1, i] - accel[cur, i])
                    _propagate(xs, P, gm, am, p, h, est, R, Rdt, B, Y, Z)
                else:
                    _propagate(xs, P, gyro[cur], accel[cur], p, h, est, R, Rdt, B, Y, Z)
        tc = t[e]
        k = kind[e]
        ok = True
        if k == 0:
            cur = index[e]
            if not has_pitot:  # no pitot: the estimated airspeed decides (Section IV)
                s = 0.0
                for i in range(3):
                    s += (xs[4 + i] - xs[16 + i] - xs[X_WT + i]) ** 2
                est = math.sqrt(s) > vmin
            _record(xs, P, X[cur], STD[cur], R)
            if every > 0 and cur % every == 0:
                for i in range(NE):
                    for j in range(NE):
                        COV[cur // every, i, j] = P[i, j]
        else:
            r = index[e]
            if k == 5:
                yp = pitot[r, 1]
                lp = fw.lowpass_airspeed(lp, yp, t[e] - t_lp, lp_tau)
                t_lp = t[e]
                est = lp > vmin
            if k >= 5 and not est:
                continue  # airspeed-related updates only once the flight is established
            fw.measurement_row(k, r, gvel, gpos, mag, baro, pitot, alpha, beta, y)
            mk[im], mr[im], mo[im] = k, r, cur + 1
            m = _measure(k, xs, P, y, p, R, H, z, Rm, Wa)
            v, a, ok = _update(
                xs,
                P,
                m,
                H,
                z,
                Rm,
                p[P_GATE + k - 1],
                innov[im],
                HP,
                Kt,
                D,
                S,
                Si,
                hc,
                hn,
                dx,
                consider,
            )
            nis[im], acc_[im] = v, a
            im += 1
        if not ok or not finite(xs, P):
            status[0], status[1], status[2] = 1.0, e, t[e]
            break
    return (
        X,
        STD,
        mk[:im],
        mr[:im],
        mo[:im],
        nis[:im],
        acc_[:im],
        innov[:im],
        status,
        COV,
    )


def kernel(t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, params):
    """The whole MEKF-Wind loop (Algorithm 1) over the runner's schedule.

    Parameters
    ----------
    t, kind, index : ndarray
        The schedule (s, kind code, row), see :func:`windcli.filters.runner.build_schedule`.
    gyro, accel : ndarray (n, 3)
        IMU samples, rad/s and m/s^2 (specific force, body FRD).
    gvel, gpos, mag, baro, pitot, alpha, beta : ndarray
        Measurement rows ``[t, values...]`` of each kind ((0, 2) when absent).
    x0 : ndarray (19,)
        Initial state. P0 : ndarray (18, 18), initial error covariance.
    params : ndarray
        :func:`params_array`.

    Returns
    -------
    tuple
        runner.KERNEL_OUTPUTS: X and std (n, 18) in :data:`STATES` order (Euler angles rad,
        their std from the error angles), the per-update kind / row / output row / NIS /
        accepted flag / innovation (NaN-padded to 3), and the divergence status.
    """
    # plain Python: a jitted wrapper would link, re-optimise and re-generate all of the loop's
    # machine code once more on a cold compile
    o = _loop(
        t, kind, index, gyro, accel, gvel, gpos, mag, baro, pitot, alpha, beta, x0, P0, params
    )
    return o[:9]


#: the compiled function behind :func:`kernel` (runner.compile_notice)
kernel_jit = _loop


def execute_with_covariance(prep: Prepared, sched, every: int = 100):
    """As :func:`windcli.filters.runner.execute`, plus ``"cov"``: the full 18 x 18 covariance
    at every ``every``-th input row (row ``i * every``), for NEES checks."""
    ins = [np.ascontiguousarray(prep.inputs[k], dtype=np.float64) for k in INPUTS]
    ms = []
    for k in MEASUREMENTS:
        a = prep.measurements.get(k)
        ms.append(np.zeros((0, 2)) if a is None else np.ascontiguousarray(a, dtype=np.float64))
    p = np.array(prep.params, dtype=np.float64)
    p[P_COVEVERY] = max(int(every), 0)
    out = _loop(
        sched.t,
        sched.kind,
        sched.index,
        *ins,
        *ms,
        np.ascontiguousarray(prep.x0, dtype=np.float64),
        np.ascontiguousarray(prep.P0, dtype=np.float64),
        p,
    )
    d = dict(zip(KERNEL_OUTPUTS, out[:9], strict=True))
    d["cov"] = out[9]
    return d


# ----------------------------------------------------------------------------- numpy reference
def step_numpy(xs, P, gyro, accel, params, dt, wind_on=True):
    """One propagation step in plain numpy (dense matrices): the reference of the kernel's
    :func:`_propagate` (same equations; used by benchmarks/filters.py for the speed ratio).

    Parameters
    ----------
    xs : (25,) state, P : (24, 24) covariance, gyro (rad/s), accel (m/s^2) : (3,) samples,
    params : the kernel's parameter array, dt : s, wind_on : wind process noise on.

    Returns
    -------
    (xs, P) after the step (new arrays).
    """
    p = params
    q = np.asarray(xs[0:4], dtype=np.float64)
    w, x, y, z = q
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    om = np.asarray(gyro, dtype=np.float64) - xs[10:13]
    f = np.asarray(accel, dtype=np.float64) - xs[13:16]
    # Phi = I + A dt (bias blocks exp(-dt / tau))
    Phi = np.eye(NE)
    Phi[0:3, 9:12] = -R * dt
    Phi[3:6, 0:3] = -skew(R @ f) * dt
    Phi[3:6, 12:15] = -R * dt
    Phi[6:9, 3:6] = np.eye(3) * dt
    Phi[9:12, 9:12] = np.eye(3) * math.exp(-dt / p[P_TAUG])
    Phi[12:15, 12:15] = np.eye(3) * math.exp(-dt / p[P_TAUA])
    Phi[21:24, 21:24] = np.eye(3) * math.exp(-dt / p[P_TAUT])
    An = np.zeros((NE, N_NOISE))
    An[0:3, 0:3] = R
    An[3:6, 3:6] = R
    An[9:12, 6:9] = An[12:15, 9:12] = An[15:18, 12:15] = np.eye(3)
    An[18:24, 15:21] = np.eye(6)
    qd = [p[P_SG] ** 2, p[P_SA] ** 2, p[P_SBG] ** 2, p[P_SBA] ** 2, p[P_SW] ** 2 * wind_on]
    qx = np.array([p[P_QS], p[P_QBA], p[P_QBB]]) ** 2 * wind_on
    # the turbulence's exact discrete drive, as a density over dt
    qt = p[P_SIGT] ** 2 * (-math.expm1(-2.0 * dt / p[P_TAUT])) / dt
    Q = np.diag(np.concatenate([np.repeat(qd, 3), qx, np.full(3, qt)]))
    Pn = Phi @ P @ Phi.T + An @ Q @ An.T * dt
    Pn = 0.5 * (Pn + Pn.T)
    # state: exact for the held sample
    phi = om * dt
    th = float(np.linalg.norm(phi))
    Kp = skew(phi)
    if th < 1e-4:
        J = np.eye(3) + (0.5 - th**2 / 24) * Kp + (1 / 6 - th**2 / 120) * Kp @ Kp
    else:
        J = np.eye(3) + (1 - math.cos(th)) / th**2 * Kp + (th - math.sin(th)) / th**3 * Kp @ Kp
    gv = np.array([0.0, 0.0, p[P_GRAV]])
    out = np.array(xs, dtype=np.float64, copy=True)
    out[7:10] = xs[7:10] + xs[4:7] * dt + 0.5 * (R @ f + gv) * dt * dt
    out[4:7] = xs[4:7] + R @ (J @ f) * dt + gv * dt
    out[10:13] = xs[10:13] * math.exp(-dt / p[P_TAUG])
    out[13:16] = xs[13:16] * math.exp(-dt / p[P_TAUA])
    out[22:25] = xs[22:25] * math.exp(-dt / p[P_TAUT])
    half = 0.5 * th
    dq = np.concatenate([[math.cos(half)], (math.sin(half) / th if th > 0 else 0.5) * phi])
    a, b = q, dq
    qn = np.array(
        [
            a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
        ]
    )
    out[0:4] = qn / np.linalg.norm(qn)
    return out, Pn
