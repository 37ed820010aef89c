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
_VECTOR = ("imu_misalignment_deg", "gyro_bias", "accel_bias", "mag_hard_iron")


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


def _draw(spec, rng, size=None):
    kind, a, b = spec
    if kind == "uniform":
        return rng.uniform(a, b, size)
    if kind == "normal":
        return rng.normal(a, b, size)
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


def load_profile(profile) -> dict[str, Any]:
    """The entries of a profile: ``"ideal"``, ``"realistic"``, a TOML path or a dict."""
    if isinstance(profile, SensorErrors):
        return {"_fixed": profile}
    if profile is None or profile == "ideal":
        return {"_name": "ideal"}
    if profile == "realistic":
        return {"_name": "realistic", **REALISTIC}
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
        out.update(REALISTIC)
    known = {f.name for f in dataclasses.fields(SensorErrors)} - {"profile"}
    for k, v in data.items():
        if k not in known:
            raise WindcliError(
                f"{source}: unknown sensor error {k!r}; known: {', '.join(sorted(known))}"
            )
        out[k] = _spec(k, v, source)
    return out


def draw(profile, seed: int) -> SensorErrors:
    """The errors of flight ``seed`` under ``profile`` (same seed, same errors).

    Parameters
    ----------
    profile : str, path, dict or SensorErrors
        ``"ideal"`` (none), ``"realistic"`` (:data:`REALISTIC`), a TOML file or its dict
        (module docstring), or fixed errors.
    seed : int
        The flight's seed; the draws use their own random stream (the sensors' white noise
        is not disturbed).
    """
    spec = load_profile(profile)
    if "_fixed" in spec:
        return spec["_fixed"]
    kw: dict[str, Any] = {"profile": spec.pop("_name")}
    for k, s in spec.items():
        # each entry its own random stream: a profile that fixes one entry leaves the
        # others' draws as the realistic profile's for the same seed
        rng = np.random.default_rng(
            np.random.SeedSequence([int(seed), 0x5E5E, zlib.crc32(k.encode())])
        )
        if s[0] == "fixed":
            v = s[1]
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
        elif k in _VECTOR:
            kw[k] = tuple(float(x) for x in _draw(s, rng, 3))
        else:
            kw[k] = float(_draw(s, rng))
    if "pitot_scale" in kw and not kw["pitot_scale"] > 0:
        raise WindcliError(f"pitot_scale must be > 0, not {kw['pitot_scale']}")
    for k in ("gps_latency", "gps_pos_sigma", "gps_vel_sigma", "turbulence"):
        if k in kw and kw[k] is not None and kw[k] < 0:
            kw[k] = 0.0  # a normal draw of a non-negative quantity: clipped
    return SensorErrors(**kw)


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
    from windcli.geometry import geodetic_to_ned, ned_to_geodetic, rotvec_to_rotmat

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
    # GPS: latency from the truth, then the coloured errors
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
