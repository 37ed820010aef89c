"""Sensor and environment errors of the simulated fixed-wing flights: ``ideal``, ``realistic``
or a TOML profile, one definition shared by every fixed-wing scenario (survey and helix).

The simulators' own sensors are exactly the filters' models (white noise, Gauss-Markov IMU
biases). Real aircraft add errors no filter of paper 000 models; this module adds them to a
simulated flight after the simulator ran (:func:`apply`), so that a flight with the ``ideal``
profile is bit-identical to the simulator's, and a ``realistic`` one differs from it only by
the drawn errors (the sensors' white noise stays the same draw):

===================== ======================================================================
error                 how it enters (``x`` the simulator's sample of the same instant)
===================== ======================================================================
pitot scale, offset   ``airspeed' = pitot_scale x + pitot_offset`` (position error,
                      installation, calibration: real pitots read 10-30 % low)
vane offsets          ``alpha' = x + alpha_offset``, ``beta' = x + beta_offset`` (mounting)
IMU misalignment      the IMU axes turned from the body axes by the rotation vector ``m``:
                      ``gyro' = C^T x``, ``accel' = C^T x``, ``C = exp(S(m))`` (the vanes and
                      the pitot stay on the body axes; so do the helix's f_A and m_A, which
                      come from the same IMU: they turn too)
IMU turn-on biases    constant ``gyro_bias``, ``accel_bias`` added to the IMU (the truth's
                      bias columns include them)
GPS latency           the GPS row stamped t reports position and velocity of ``t - latency``
coloured GPS error    first-order Gauss-Markov errors on position (sigma, tau) and velocity
magnetometer          hard iron ``h`` and soft iron ``S``: ``mag' = S x + h`` (gauss)
turbulence            von Karman turbulence sigma (m/s) and length (m) in the wind field, for
                      scenarios whose default wind has none (the survey; the helix keeps its
                      paper-002 turbulence)
===================== ======================================================================

The ``realistic`` profile draws each error per flight (seeded: seed ``s`` always gives the
same errors) from :data:`REALISTIC`. The drawn values are recorded in ``meta["sensor_errors"]``
(and so in the truth file's metadata and the README of a written flight). The filters never
read them.

A TOML profile sets any entry to a number (fixed) or a distribution, optionally starting from
the realistic ranges (``base = "realistic"``; default ``"ideal"``, all zero)::

    base = "realistic"
    pitot_scale = 0.8                     # fixed
    gps_latency = {uniform = [0.0, 0.1]}  # s
    alpha_offset_deg = {normal = [0.0, 1.0]}

The quad scenarios (``quad-hover``, ``quad-calibration``) take the same ``ideal`` /
``realistic`` / TOML profiles with their own entries (:class:`QuadErrors`,
:data:`QUAD_REALISTIC`, ``kind="quad"`` in :func:`load_profile` / :func:`draw`): model
mismatch (a true drag and thrust that eq. 7 and eq. 34 do not match), IMU biases, coloured
GPS errors and the calibration mast away from the hover point. The physics part enters in
:mod:`windcli.sim.quad` (the drag inside the time loop, the ESC curve and the mast when the
streams are assembled), the IMU and GPS part in :func:`apply_quad`. See :class:`QuadErrors`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import WindcliError

#: per-flight draws of the ``realistic`` profile: name -> ("uniform", lo, hi) or
#: ("normal", mean, std), per component for the 3-vectors. Ranges from the field: pitot
#: scale errors of 0-25 % low (position error and installation; paper 000's and other real
#: Paparazzi flights read ~25 % low), vane mounting offsets of a degree or two, IMU boards
#: aligned to half a degree, u-blox GPS latency 0-0.2 s with a position error correlated
#: over a minute, magnetometer calibration residuals of ~10 % of the field.
REALISTIC: dict[str, tuple[str, float, float]] = {
    "pitot_scale": ("uniform", 0.75, 1.0),
    "pitot_offset": ("normal", 0.0, 0.2),  # m/s
    "alpha_offset_deg": ("normal", 0.0, 1.5),
    "beta_offset_deg": ("normal", 0.0, 1.5),
    "imu_misalignment_deg": ("normal", 0.0, 0.5),  # per axis
    "gyro_bias": ("normal", 0.0, 2e-3),  # rad/s per axis, turn-on
    "accel_bias": ("normal", 0.0, 0.05),  # m/s^2 per axis, turn-on
    "gps_latency": ("uniform", 0.0, 0.2),  # s
    "gps_pos_sigma": ("uniform", 0.3, 1.0),  # m, horizontal (vertical: twice)
    "gps_pos_tau": ("uniform", 30.0, 120.0),  # s
    "gps_vel_sigma": ("uniform", 0.0, 0.05),  # m/s per axis
    "gps_vel_tau": ("uniform", 1.0, 5.0),  # s
    "mag_hard_iron": ("normal", 0.0, 0.03),  # gauss per axis (field ~0.46 gauss)
    "mag_soft_iron": ("normal", 0.0, 0.02),  # off-identity entries of S (symmetric)
    "turbulence": ("uniform", 0.0, 1.5),  # m/s
    "turbulence_length": ("uniform", 50.0, 200.0),  # m
}


@dataclass
class SensorErrors:
    """One flight's drawn errors (SI units but where the name says ``_deg``).

    Attributes
    ----------
    pitot_scale, pitot_offset : float
        ``airspeed' = pitot_scale * airspeed + pitot_offset`` (offset m/s).
    alpha_offset_deg, beta_offset_deg : float
        Vane offsets, deg.
    imu_misalignment_deg : (3,)
        Rotation vector of the IMU axes from the body axes, deg.
    gyro_bias, accel_bias : (3,)
        Constant turn-on biases, rad/s and m/s^2, IMU axes.
    gps_latency : float
        s.
    gps_pos_sigma, gps_pos_tau, gps_vel_sigma, gps_vel_tau : float
        Stationary std (m horizontal, twice that vertical; m/s) and time constant (s) of the
        Gauss-Markov GPS errors.
    mag_hard_iron : (3,)
        gauss. mag_soft_iron : (3, 3) the matrix S (identity when ideal).
    turbulence, turbulence_length : float or None
        Turbulence sigma (m/s) and length scale (m) for scenarios without their own; None:
        the scenario's default.
    profile : str
        Which profile drew these.
    """

    pitot_scale: float = 1.0
    pitot_offset: float = 0.0
    alpha_offset_deg: float = 0.0
    beta_offset_deg: float = 0.0
    imu_misalignment_deg: tuple = (0.0, 0.0, 0.0)
    gyro_bias: tuple = (0.0, 0.0, 0.0)
    accel_bias: tuple = (0.0, 0.0, 0.0)
    gps_latency: float = 0.0
    gps_pos_sigma: float = 0.0
    gps_pos_tau: float = 60.0
    gps_vel_sigma: float = 0.0
    gps_vel_tau: float = 3.0
    mag_hard_iron: tuple = (0.0, 0.0, 0.0)
    mag_soft_iron: tuple = field(default_factory=lambda: tuple(map(tuple, np.eye(3))))
    turbulence: float | None = None
    turbulence_length: float | None = None
    profile: str = "ideal"

    def is_ideal(self) -> bool:
        """True when applying these changes nothing."""
        d = dataclasses.asdict(SensorErrors())
        mine = dataclasses.asdict(self)
        return all(
            np.allclose(np.asarray(mine[k], float), np.asarray(d[k], float))
            for k in d
            if k not in ("profile", "turbulence", "turbulence_length", "gps_pos_tau", "gps_vel_tau")
        ) and self.turbulence in (None, 0.0)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready values (for the truth metadata and the flight's README)."""
        out = {}
        for k, v in dataclasses.asdict(self).items():
            out[k] = np.asarray(v, float).round(6).tolist() if isinstance(v, tuple | list) else v
            if isinstance(out[k], float):
                out[k] = round(out[k], 6)
        return out


#: per-flight draws of the quad ``realistic`` profile (see :class:`QuadErrors` for each
#: entry's meaning, range and reason). The entries of :data:`QUAD_PER_FLIGHT` are drawn anew
#: for every flight of a seed (power-up to power-up); the others describe the vehicle and the
#: calibration site and are the same for the seed's calibration and test flights.
QUAD_REALISTIC: dict[str, tuple[str, float, float]] = {
    # the vehicle
    "drag_scale": ("uniform", 0.85, 1.15),  # per body axis, x SK8 D2 at drag_ref_speed
    "drag_linear_fraction": ("uniform", 0.2, 0.5),  # per body axis, at drag_ref_speed
    "translational_lift": ("uniform", 0.05, 0.20),
    "axial_inflow": ("uniform", 0.2, 0.5),
    "esc_expo": ("uniform", 0.55, 0.80),
    "esc_volt_exponent": ("uniform", 1.5, 2.0),
    "hover_throttle": ("uniform", 0.50, 0.60),
    "motor_gain": ("normal", 0.0, 0.03),  # per motor
    # the calibration site
    "mast_distance": ("fixed", 20.0, 0.0),  # m (a TOML sets e.g. {uniform = [10, 30]})
    "mast_bearing_deg": ("uniform", 0.0, 360.0),
    "anemometer_noise": ("uniform", 0.08, 0.15),  # m/s per component
    "anemometer_heading_deg": ("normal", 0.0, 2.0),
    "accel_offset": ("normal", 0.0, 0.1),  # m/s^2 per axis, the vehicle's (both flights)
    # each flight
    "gyro_bias": ("normal", 0.0, 2e-3),  # rad/s per axis
    "accel_bias": ("normal", 0.0, 0.05),  # m/s^2 per axis
    "gyro_drift": ("uniform", 5e-4, 2e-3),  # rad/s
    "accel_drift": ("uniform", 0.01, 0.05),  # m/s^2
    "bias_drift_tau": ("uniform", 300.0, 1200.0),  # s
    "gps_latency": ("uniform", 0.0, 0.2),
    "gps_pos_sigma": ("uniform", 0.3, 1.0),
    "gps_pos_tau": ("uniform", 30.0, 120.0),
    "gps_vel_sigma": ("uniform", 0.0, 0.05),
    "gps_vel_tau": ("uniform", 1.0, 5.0),
}
QUAD_PER_FLIGHT = frozenset(
    ("gyro_bias", "accel_bias", "gyro_drift", "accel_drift", "bias_drift_tau")
    + ("gps_latency", "gps_pos_sigma", "gps_pos_tau", "gps_vel_sigma", "gps_vel_tau")
)


@dataclass
class QuadErrors:
    """One quad flight's drawn errors: what makes the simulated SK8 differ from the models
    the filters fit (paper 001 eqs. 7 and 34) and from ideal sensors.

    Defaults are ``ideal``: the simulator as it is without a profile, bit for bit.

    The true vehicle (same values for a seed's calibration and test flights, so that a
    calibration fitted on the seed's ``quad-calibration`` flight mismatches its ``quad-hover``
    flight as a real calibration does: the form is wrong, not the coefficients drawn anew):

    drag_scale : (3,)
        The true drag at ``drag_ref_speed`` is ``drag_scale`` times the SK8's quadratic
        eq. 7 drag, per body axis. Realistic 0.85-1.15: the SK8's paper coefficients come from
        one vehicle and one fit; another airframe of the type, or the same with a different
        payload, camera or battery mount, differs by +-10-20 % in drag area (the issue's
        +-20 % test cases).
    drag_linear_fraction : (3,)
        Share ``phi`` of that drag at ``drag_ref_speed`` that is linear in the air-relative
        velocity (induced drag and blade flapping, proportional to the rotor speed):
        ``f_d,i = -k_i [(1 - phi_i) |v_r| v_r,i + phi_i V_ref (w / w_hover) v_r,i]`` with
        ``k_i = drag_scale_i D2_i`` and ``w / w_hover = sqrt(T / m g)`` the rotor-speed ratio.
        No diagonal eq. 7 form (linear, quadratic, or both with a fixed rotor speed) matches
        it. Realistic 0.2-0.5: rotor (H-force / blade-flapping) drag is linear in the speed
        and dominates small quads at low speed (Martin and Salaun, ICRA 2010; Leishman,
        Macdonald, Beard and McLain, IEEE CSM 2014: ``mu / m`` of 0.2-0.6 1/s), parasitic
        drag of the frame is quadratic; for a 7.9 kg quad with 20 inch rotors at 3-9 m/s
        both matter, and paper 001 finds the quadratic form better, so the linear part is
        the minor one.
    drag_ref_speed : float
        V_ref, m/s (default 7, the mean wind of the test hovers).
    translational_lift, axial_inflow : float
        The thrust at a given rotor speed depends on the air-relative velocity:
        ``T = T_static (1 + c_tl v_h^2 / (v_h^2 + v_i^2)) (1 + c_ax v_r,z / v_i)`` with
        ``v_h`` the in-plane air speed, ``v_r,z`` the body-z air speed (positive: descending
        through the air, more thrust) and ``v_i = sqrt(m g / (2 rho A))`` the hover induced
        velocity (four 20 inch MF2009 rotors, about 6.3 m/s). The controller commands the
        static thrust; the frame feels the factor (a vertical gust moves the vehicle), and the
        logged PWM is what the static thrust takes. Realistic ``c_tl`` 0.05-0.20
        (translational lift: edgewise-flow rotor tests show 5-20 % more thrust at constant
        rpm by advance ratios of a 7 m/s wind; Theys et al. 2016, Hoffmann et al. 2007) and
        ``c_ax`` 0.2-0.5 (momentum theory gives dT/T = -dV_c / (2 v_i) ... -dV_c / v_i for a
        fixed-pitch rotor at constant rpm). Eq. 34 has no airspeed term.
    esc_expo, esc_volt_exponent, hover_throttle, motor_gain :
        The ESC and rotor curve replacing eq. 34 (None: eq. 34 stays the truth). Per motor
        ``T_i = (1 + g_i) T_max / 4 (V / 23.85 V)^beta ((1 - e) u_i + e u_i^2)``, ``u_i =
        (PWM_i - 1000) / 1000``, ``T_max`` such that the vehicle hovers at ``u =
        hover_throttle`` at 23.85 V. Realistic ``e`` 0.55-0.80 (ArduPilot's MOT_THST_EXPO
        defaults 0.65, 0.75 and more for large rotors), ``beta`` 1.5-2 (rotor speed about
        proportional to the voltage x duty, thrust to its square, less under load),
        hover throttle 0.50-0.60 (the SK8's eq. 34 hovers at 1510-1600 us over the battery's
        range, :mod:`windcli.sim.quad`), motor-to-motor gains +-3 % (motor Kv and propeller
        tolerances). Eq. 34 is quadratic in PWM with a linear voltage term: it fits this over
        a calibration's range of PWM and voltage to about 0.1 N RMS (0.3 N at worst), so the
        ESC curve is a small mismatch; the airspeed factor is the large one.

    The calibration site (same for both flights of a seed):

    mast_distance, mast_bearing_deg : float
        The TriSonica sits on a mast ``mast_distance`` m from the hover point, at the hover
        height, bearing ``mast_bearing_deg`` (clockwise from north). It samples the frozen
        turbulence where it is: the along-wind separation becomes a time shift of d cos / U
        (Taylor), the cross-wind separation a partial decorrelation (coherence ``exp(-d_lat /
        L)``, the field's own length). Realistic 20 m (a mast beside the hover point, clear of
        the rotor wash: 10-30 m is usual; set e.g. ``{uniform = [10, 30]}``), bearing
        uniform.
    anemometer_noise : float
        Std of the anemometer's white noise per component, m/s (the simulator's own: 0.05).
        Realistic 0.08-0.15: the TriSonica Mini's stated accuracy is +-0.1 m/s (0-10 m/s)
        at its 5 Hz output, plus mast vibration.
    anemometer_heading_deg : float
        Alignment error of the instrument's N mark (its readings rotated by it), deg.
        Realistic N(0, 2 deg): aligned by hand-held compass or sight line.

    accel_offset : (3,)
        The vehicle's accelerometer offset, m/s^2, the same on every flight: residual of the
        autopilot's accelerometer calibration and of the board levelling against the rotor
        plane (0.5 deg is 0.09 m/s^2). Realistic N(0, 0.1). A calibration that fits eq. 7's
        offset d0 absorbs it.

    Each flight (drawn per power-up: the calibration's d0 absorbs the calibration flight's
    biases, not the test flight's):

    gyro_bias, accel_bias : (3,)
        Turn-on biases (rad/s, m/s^2) of this flight after the autopilot's own calibration,
        on top of the simulator's small Gauss-Markov biases. Realistic N(0, 0.002 rad/s) and
        N(0, 0.05 m/s^2): the boot-time gyro calibration leaves ~0.1 deg/s; ICM-206xx /
        BMI088 accelerometers repeat to a few mg from one power-up to the next and move by
        ~0.5-1 mg/K (a calibration flight and a test flight 10 K apart: 5-10 mg). With
        0.1 m/s^2 per flight (pessimistic) the IEKF's error on seeds 1000-1049 doubles (see
        benchmarks/quad_campaign.py).
    gyro_drift, accel_drift, bias_drift_tau : float
        Slow temperature drift: first-order Gauss-Markov, std (rad/s, m/s^2) and time
        constant (s). Realistic 0.0005-0.002 rad/s, 0.01-0.05 m/s^2, 300-1200 s (boards
        warming up over the first minutes of a flight).
    gps_latency, gps_pos_sigma, gps_pos_tau, gps_vel_sigma, gps_vel_tau : float
        As :class:`SensorErrors` (same ranges: u-blox M8 class receivers), on top of the
        simulator's white noise.
    profile : str
        Which profile drew these.
    """

    drag_scale: tuple = (1.0, 1.0, 1.0)
    drag_linear_fraction: tuple = (0.0, 0.0, 0.0)
    drag_ref_speed: float = 7.0
    translational_lift: float = 0.0
    axial_inflow: float = 0.0
    esc_expo: float | None = None
    esc_volt_exponent: float = 2.0
    hover_throttle: float = 0.5
    motor_gain: tuple = (0.0, 0.0, 0.0, 0.0)
    mast_distance: float = 0.0
    mast_bearing_deg: float = 0.0
    anemometer_noise: float = 0.05
    anemometer_heading_deg: float = 0.0
    accel_offset: tuple = (0.0, 0.0, 0.0)
    gyro_bias: tuple = (0.0, 0.0, 0.0)
    accel_bias: tuple = (0.0, 0.0, 0.0)
    gyro_drift: float = 0.0
    accel_drift: float = 0.0
    bias_drift_tau: float = 600.0
    gps_latency: float = 0.0
    gps_pos_sigma: float = 0.0
    gps_pos_tau: float = 60.0
    gps_vel_sigma: float = 0.0
    gps_vel_tau: float = 3.0
    profile: str = "ideal"

    def is_ideal(self) -> bool:
        """True when these change nothing (the plain simulator's flight)."""
        d, mine = dataclasses.asdict(QuadErrors()), dataclasses.asdict(self)
        skip = ("profile", "drag_ref_speed", "bias_drift_tau", "gps_pos_tau", "gps_vel_tau")
        skip += ("esc_volt_exponent", "hover_throttle", "motor_gain", "mast_bearing_deg")
        if self.esc_expo is not None:
            return False
        return all(
            np.allclose(np.asarray(mine[k], float), np.asarray(d[k], float))
            for k in d
            if k not in skip + ("esc_expo",)
        )

    def drag_is_ideal(self) -> bool:
        """True when the true drag is the simulator's eq. 7 drag."""
        return np.allclose(self.drag_scale, 1.0) and np.allclose(self.drag_linear_fraction, 0.0)

    as_dict = SensorErrors.as_dict


def _draw(spec, rng, size=None):
    kind, a, b = spec
    if kind == "uniform":
        return rng.uniform(a, b, size)
    if kind == "normal":
        return rng.normal(a, b, size)
    if kind == "fixed":  # a table entry held at a (for QUAD_REALISTIC's mast distance)
        return a if size is None else np.full(size, a)
    raise WindcliError(f"unknown distribution {kind!r} (uniform or normal)")


def _spec(name, value, source):
    """A profile entry: a fixed number (or 3-vector / 3x3) or {uniform|normal = [a, b]}."""
    if isinstance(value, dict):
        if len(value) != 1 or next(iter(value)) not in ("uniform", "normal"):
            raise WindcliError(
                f"{source}: {name} = {value!r}: give a number or one of "
                "{uniform = [lo, hi]} / {normal = [mean, std]}"
            )
        kind, ab = next(iter(value.items()))
        if not (isinstance(ab, list) and len(ab) == 2 and all(_num(x) for x in ab)):
            raise WindcliError(f"{source}: {name}.{kind} must be two numbers, not {ab!r}")
        if kind == "uniform" and ab[1] < ab[0] or kind == "normal" and ab[1] < 0:
            raise WindcliError(f"{source}: {name}.{kind} = {ab!r} is not a valid range")
        return (kind, float(ab[0]), float(ab[1]))
    arr = np.asarray(value, dtype=object)
    if not all(_num(x) for x in arr.ravel()):
        raise WindcliError(f"{source}: {name} = {value!r} is not a number")
    return ("fixed", np.asarray(value, float))


def _num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


_KINDS = {"fixedwing": "SensorErrors", "quad": "QuadErrors"}


def _kind(kind: str):
    """(errors class, realistic table) of a vehicle kind."""
    if kind == "fixedwing":
        return SensorErrors, REALISTIC
    if kind == "quad":
        return QuadErrors, QUAD_REALISTIC
    raise ValueError(f"kind must be one of {', '.join(_KINDS)}, not {kind!r}")


def load_profile(profile, kind: str = "fixedwing") -> dict[str, Any]:
    """The entries of a profile: ``"ideal"``, ``"realistic"``, a TOML path or a dict.

    ``kind`` (``"fixedwing"`` or ``"quad"``) picks the entries a profile may set and what
    ``realistic`` means (:data:`REALISTIC` or :data:`QUAD_REALISTIC`).
    """
    cls, realistic = _kind(kind)
    if isinstance(profile, SensorErrors | QuadErrors):
        if not isinstance(profile, cls):
            raise WindcliError(
                f"{type(profile).__name__} given for a {kind} scenario (needs {cls.__name__})"
            )
        return {"_fixed": profile}
    if profile is None or profile == "ideal":
        return {"_name": "ideal"}
    if profile == "realistic":
        return {"_name": "realistic", **realistic}
    if isinstance(profile, dict):
        data, source = dict(profile), "sensor errors"
    else:
        p = Path(os.fspath(profile))
        source = str(p)
        if not p.is_file():
            raise WindcliError(
                f"{p}: no such sensor-error profile (give ideal, realistic or a TOML file)"
            )
        try:
            data = tomllib.loads(p.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise WindcliError(f"{p}: not a valid TOML sensor-error profile: {e}") from None
    base = data.pop("base", "ideal")
    if base not in ("ideal", "realistic"):
        raise WindcliError(f"{source}: base must be 'ideal' or 'realistic', not {base!r}")
    out: dict[str, Any] = {"_name": Path(source).stem if source != "sensor errors" else "custom"}
    if base == "realistic":
        out.update(realistic)
    known = {f.name for f in dataclasses.fields(cls)} - {"profile"}
    for k, v in data.items():
        if k not in known:
            what = "sensor error" if kind == "fixedwing" else f"{kind} sensor error"
            raise WindcliError(f"{source}: unknown {what} {k!r}; known: {', '.join(sorted(known))}")
        out[k] = _spec(k, v, source)
    return out


def _sizes(cls) -> dict[str, int]:
    """Entries of ``cls`` that are vectors (tuples of numbers) and their length."""
    out = {}
    for f in dataclasses.fields(cls):
        d = f.default_factory() if f.default is dataclasses.MISSING else f.default
        if isinstance(d, tuple) and d and not isinstance(d[0], tuple):
            out[f.name] = len(d)
    return out


def draw(profile, seed: int, kind: str = "fixedwing", flight: str | None = None):
    """The errors of flight ``seed`` under ``profile`` (same seed, same errors).

    Parameters
    ----------
    profile : str, path, dict, SensorErrors or QuadErrors
        ``"ideal"`` (none), ``"realistic"`` (:data:`REALISTIC` / :data:`QUAD_REALISTIC`), a
        TOML file or its dict (module docstring), or fixed errors.
    seed : int
        The flight's seed; the draws use their own random stream (the sensors' white noise
        is not disturbed).
    kind : {"fixedwing", "quad"}
        Which errors (:class:`SensorErrors` or :class:`QuadErrors`).
    flight : str, optional
        Quad only: which flight of the seed (``"calibration"``, ``"hover"``). The entries of
        :data:`QUAD_PER_FLIGHT` (IMU biases, GPS) get a stream of their own per flight; the
        vehicle's and the site's are the seed's, whatever the flight.
    """
    cls, _ = _kind(kind)
    spec = load_profile(profile, kind)
    if "_fixed" in spec:
        return spec["_fixed"]
    sizes = _sizes(cls)
    kw: dict[str, Any] = {"profile": spec.pop("_name")}
    for k, s in spec.items():
        # each entry its own random stream: a profile that fixes one entry leaves the
        # others' draws as the realistic profile's for the same seed
        key = [int(seed), 0x5E5E, zlib.crc32(k.encode())]
        if kind == "quad" and flight and k in QUAD_PER_FLIGHT:
            key.append(zlib.crc32(flight.encode()))
        rng = np.random.default_rng(np.random.SeedSequence(key))
        if s[0] == "fixed":
            v = np.asarray(s[1], float)
            if kind != "fixedwing" and k in sizes:
                v = np.broadcast_to(v, (sizes[k],)) if v.ndim == 0 else v
                if v.shape != (sizes[k],):
                    raise WindcliError(f"{k} needs {sizes[k]} numbers, not {v.tolist()}")
            kw[k] = tuple(map(tuple, v)) if v.ndim == 2 else (tuple(v) if v.ndim else float(v))
            continue
        if k == "mag_soft_iron":
            o = _draw(s, rng, 3)
            d = _draw(s, rng, 3)
            S = np.eye(3) + np.diag(d)
            S[0, 1] = S[1, 0] = o[0]
            S[0, 2] = S[2, 0] = o[1]
            S[1, 2] = S[2, 1] = o[2]
            kw[k] = tuple(map(tuple, S))
        elif k in sizes:
            kw[k] = tuple(float(x) for x in _draw(s, rng, sizes[k]))
        else:
            kw[k] = float(_draw(s, rng))
    if "pitot_scale" in kw and not kw["pitot_scale"] > 0:
        raise WindcliError(f"pitot_scale must be > 0, not {kw['pitot_scale']}")
    for k in ("gps_latency", "gps_pos_sigma", "gps_vel_sigma", "turbulence"):
        if k in kw and kw[k] is not None and kw[k] < 0:
            kw[k] = 0.0  # a normal draw of a non-negative quantity: clipped
    if kind == "quad":
        _check_quad(kw)
    return cls(**kw)


def _check_quad(kw: dict) -> None:
    """One-line errors for quad entries outside their physical range."""
    for k in ("gyro_drift", "accel_drift", "anemometer_noise", "translational_lift"):
        if k in kw and kw[k] < 0:
            kw[k] = 0.0
    rules = {
        "drag_scale": (lambda v: min(v) > 0, "> 0"),
        "drag_linear_fraction": (lambda v: 0 <= min(v) and max(v) <= 1, "within 0..1"),
        "drag_ref_speed": (lambda v: v > 0, "> 0"),
        "esc_expo": (lambda v: 0 <= v <= 1, "within 0..1"),
        "hover_throttle": (lambda v: 0 < v < 1, "within 0..1 (exclusive)"),
        "motor_gain": (lambda v: min(v) > -0.5 and max(v) < 0.5, "within -0.5..0.5"),
        "mast_distance": (lambda v: 0 <= v <= 200, "within 0..200 m"),
        "bias_drift_tau": (lambda v: v > 0, "> 0"),
        "gps_pos_tau": (lambda v: v > 0, "> 0"),
        "gps_vel_tau": (lambda v: v > 0, "> 0"),
        "axial_inflow": (lambda v: 0 <= v <= 1, "within 0..1"),
    }
    for k, (ok, what) in rules.items():
        if k in kw and not ok(kw[k]):
            raise WindcliError(f"{k} must be {what}, not {kw[k]}")


def _gm(rng, t, sigma, tau, size):
    """Stationary first-order Gauss-Markov samples at times t (exact for uneven steps)."""
    out = np.zeros((size, len(t)))
    if sigma <= 0 or len(t) == 0:
        return out
    out[:, 0] = rng.normal(0.0, sigma, size)
    phi = np.exp(-np.diff(t) / tau)
    e = rng.normal(0.0, 1.0, (size, len(t) - 1)) * sigma * np.sqrt(1.0 - phi * phi)
    for k in range(1, len(t)):
        out[:, k] = phi[k - 1] * out[:, k - 1] + e[:, k - 1]
    return out


def apply(result, errors: SensorErrors, seed: int):
    """Add ``errors`` to a simulated flight's sensor streams, in place; returns ``result``.

    Parameters
    ----------
    result : SimResult
        From a fixed-wing simulator (streams imu, gps, and airspeed / air_angles / mag /
        aero where present; truth at the IMU rate with pos_*, vel_*).
    errors : SensorErrors
        From :func:`draw`.
    seed : int
        The flight's seed (the coloured GPS errors' own random stream).
    """
    from windcli.geometry import rotvec_to_rotmat

    result.meta["sensor_errors"] = errors.as_dict()
    if errors.is_ideal():
        return result
    s, tr = result.streams, result.truth
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x6B5]))
    # IMU: misalignment, then the turn-on biases (IMU axes)
    C = rotvec_to_rotmat(np.radians(np.asarray(errors.imu_misalignment_deg, float)))
    for name, bias in (("gyro", errors.gyro_bias), ("accel", errors.accel_bias)):
        x = np.stack([s["imu"][f"{name}_{a}"] for a in "xyz"])
        x = C.T @ x + np.asarray(bias, float)[:, None]
        for i, a in enumerate("xyz"):
            s["imu"][f"{name}_{a}"] = x[i]
            if f"{name}_bias_{a}" in tr:
                tr[f"{name}_bias_{a}"] = np.asarray(tr[f"{name}_bias_{a}"]) + bias[i]
    if "aero" in s:
        for pre in ("f_a", "m_a"):
            if f"{pre}_x" in s["aero"]:
                x = C.T @ np.stack([s["aero"][f"{pre}_{a}"] for a in "xyz"])
                for i, a in enumerate("xyz"):
                    s["aero"][f"{pre}_{a}"] = x[i]
    _apply_gps(result, errors, rng)
    # magnetometer (gauss): soft then hard iron
    if "mag" in s:
        m = np.stack([s["mag"][f"mag_{a}"] for a in "xyz"])
        m = np.asarray(errors.mag_soft_iron, float) @ m + np.asarray(errors.mag_hard_iron)[:, None]
        for i, a in enumerate("xyz"):
            s["mag"][f"mag_{a}"] = m[i]
    if "airspeed" in s:
        s["airspeed"]["airspeed"] = (
            errors.pitot_scale * np.asarray(s["airspeed"]["airspeed"]) + errors.pitot_offset
        )
    if "air_angles" in s:
        for k, off in (("alpha", errors.alpha_offset_deg), ("beta", errors.beta_offset_deg)):
            if k in s["air_angles"]:
                s["air_angles"][k] = np.asarray(s["air_angles"][k]) + math.radians(off)
    return result


def _apply_gps(result, errors, rng) -> None:
    """GPS latency (from the truth) then the coloured errors, in place (fixed-wing and quad).

    ``errors`` has ``gps_latency``, ``gps_pos_sigma``/``_tau``, ``gps_vel_sigma``/``_tau``;
    the position error is twice as large vertically.
    """
    from windcli.geometry import geodetic_to_ned, ned_to_geodetic

    s, tr = result.streams, result.truth
    g = s["gps"]
    tg = np.asarray(g["t"], float)
    tt = np.asarray(tr["t"], float)
    td = np.clip(tg - errors.gps_latency, tt[0], tt[-1])
    dpos = np.stack(
        [np.interp(td, tt, tr[f"pos_{a}"]) - np.interp(tg, tt, tr[f"pos_{a}"]) for a in "ned"]
    )
    dvel = np.stack(
        [np.interp(td, tt, tr[f"vel_{a}"]) - np.interp(tg, tt, tr[f"vel_{a}"]) for a in "ned"]
    )
    dpos += _gm(rng, tg, errors.gps_pos_sigma, errors.gps_pos_tau, 3) * np.array([[1], [1], [2]])
    dvel += _gm(rng, tg, errors.gps_vel_sigma, errors.gps_vel_tau, 3)
    o = result.meta["origin"]
    n, e, d = geodetic_to_ned(g["lat"], g["lon"], g["alt"], o["lat"], o["lon"], o["alt"])
    g["lat"], g["lon"], g["alt"] = ned_to_geodetic(
        n + dpos[0], e + dpos[1], d + dpos[2], o["lat"], o["lon"], o["alt"]
    )
    for i, a in enumerate("ned"):
        if f"vel_{a}" in g:
            g[f"vel_{a}"] = np.asarray(g[f"vel_{a}"]) + dvel[i]


def _gm_even(rng, n: int, dt: float, sigma: float, tau: float, size: int = 3) -> np.ndarray:
    """Stationary first-order Gauss-Markov sequences (size, n) on an even step ``dt``."""
    from scipy.signal import lfilter

    if sigma <= 0 or n == 0:
        return np.zeros((size, n))
    a = math.exp(-dt / tau)
    w = rng.normal(0.0, sigma * math.sqrt(1.0 - a * a), (size, n))
    w[:, 0] = rng.normal(0.0, sigma, size)
    return lfilter([1.0], [1.0, -a], w, axis=1)


def apply_quad(result, errors: QuadErrors, seed: int, flight: str = "hover"):
    """The IMU and GPS part of ``errors`` on a simulated quad flight, in place.

    The simulator (:func:`windcli.sim.quad.simulate` with ``errors``) calls it after it has
    put the drag, thrust and mast errors into its streams. The vehicle's accelerometer offset,
    the flight's turn-on biases and their Gauss-Markov drift are added to the gyro and the
    accelerometer (and to the truth's bias columns); the GPS gets the latency and the
    coloured errors of :func:`_apply_gps`. Random numbers from a stream of the seed and the
    flight (never the simulator's white-noise stream).
    """
    result.meta["sensor_errors"] = errors.as_dict()
    if errors.is_ideal():
        return result
    s, tr = result.streams, result.truth
    rng = np.random.default_rng(
        np.random.SeedSequence([int(seed), 0x6B5, zlib.crc32(flight.encode())])
    )
    t = np.asarray(s["imu"]["t"], float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    tau = errors.bias_drift_tau
    accel = np.asarray(errors.accel_bias, float) + np.asarray(errors.accel_offset, float)
    for name, bias, drift in (
        ("gyro", errors.gyro_bias, errors.gyro_drift),
        ("accel", accel, errors.accel_drift),
    ):
        b = np.asarray(bias, float)[:, None] + _gm_even(rng, t.size, dt, drift, tau)
        if not np.any(b):
            continue
        for i, a in enumerate("xyz"):
            s["imu"][f"{name}_{a}"] = np.asarray(s["imu"][f"{name}_{a}"]) + b[i]
            if f"{name}_bias_{a}" in tr:
                tr[f"{name}_bias_{a}"] = np.asarray(tr[f"{name}_bias_{a}"]) + b[i]
    _apply_gps(result, errors, rng)
    return result
