"""A Paparazzi ground-station log writer: the ``.log`` (XML) + ``.data`` (text) pair.

What the Paparazzi server writes for a session (FORMATS.md section 2), and what
:mod:`windcli.io.paparazzi` reads:

``NAME.log``
    ``<configuration time_of_day="<unix start>" data_file="NAME.data">`` holding the
    aircraft configuration (name, ac_id, airframe with its defines, a flight plan with the
    origin) and a ``<protocol>`` section with the definitions of the messages written, copied
    from the bundled pprzlink ``messages.xml`` (lower-case attribute style).
``NAME.data``
    ``t ac_id MSG_NAME v1 v2 ...`` sorted by time; ``t`` in seconds since the server start
    (= ``time_of_day``), 3 decimals as the server writes them; integer fields as integers,
    float fields with ``%f`` (6 decimals) of their float32 value, as today's server prints.

Streams (windcli conventions, SI, NED, blowing-to wind) -> messages, scaled as the aircraft
sends them:

=============== =====================================================================
imu             IMU_GYRO_SCALED (rad/s * 2^12) + IMU_ACCEL_SCALED (m/s^2 * 2^10), int32
mag             IMU_MAG_SCALED (* 2^11, int32; Paparazzi's field is normalised, so give
                unit-norm values for realism - values are written as given)
gps             GPS: UTM east/north (cm, :func:`geodetic_to_utm`), course (decideg clockwise
                from north), alt (mm), speed (cm/s horizontal), climb (cm/s up), week,
                itow (ms), utm_zone
attitude        ATTITUDE phi, psi, theta (that order!), rad (from roll/pitch/yaw or qw..qz)
airspeed, baro  AIR_DATA pressure (Pa), diff_p (Pa), temp, qnh (hPa), amsl_baro (m),
                airspeed (EAS), tas; one message for both streams, at the union of their
                times (each linearly interpolated at the other's times)
air_angles      AOA (raw, angle rad) when there is no sideslip; with ``beta`` AEROPROBE
                (a_attack, a_sideslip in centideg): the only message the reader takes
                sideslip from, and the reader ignores AEROPROBE when AOA is present
battery         ENERGY (throttle %, voltage, current, power, charge Ah, energy Wh)
wind_onboard    WIND_INFO_RET (flags, east, north, up, airspeed; blowing-to)
=============== =====================================================================

Resolution of the values read back: GPS position 1 cm (UTM rounding) and alt 1 mm, speed and
climb 1 cm/s, course 0.1 deg; gyro 2^-12 rad/s, accel 2^-10 m/s^2, mag 2^-11 (half a step
after rounding); floats 1e-6 absolute (and float32's 6e-8 relative); AEROPROBE angles 0.01 deg.
"""

from __future__ import annotations

import copy
import functools
import importlib.resources
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from windcli import geometry
from windcli.atomic import atomic_write
from windcli.io.paparazzi import ACCEL_FRAC, GYRO_FRAC, MAG_FRAC

#: 2026-06-15T10:00:00Z, the default session start (the interim sample logs' date)
DEFAULT_TIME_OF_DAY = 1781517600.0
#: Paparazzi GPS mode of a 3-D fix
GPS_MODE_3D = 3
#: sea-level air density (kg/m^3) relating EAS and dynamic pressure, q = rho0 EAS^2 / 2
RHO0 = 1.225
QNH_HPA = 1013.25

_INT_RANGE = {
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
}


# --------------------------------------------------------------------------- UTM
def utm_zone(lon_deg) -> np.ndarray:
    """Standard UTM zone (1..60) of a longitude (deg); no Norway/Svalbard exceptions, as
    Paparazzi's own ``utm_of_lla`` zone computation."""
    lon = np.mod(np.asarray(lon_deg, dtype=np.float64) + 180.0, 360.0)
    return np.clip(np.floor(lon / 6.0).astype(np.int64) + 1, 1, 60)


def geodetic_to_utm(lat_deg, lon_deg, zone=None):
    """WGS-84 latitude, longitude (deg) -> UTM easting, northing (m) and zone. Kruger series.

    The forward transverse Mercator projection in Kruger's n-series (Karney 2011, eqs. 7-11,
    to order n^4: sub-millimetre within the zone and well beyond it), the inverse of
    :func:`windcli.geometry.utm_to_geodetic`.

    Parameters
    ----------
    lat_deg, lon_deg
        Latitude and longitude, degrees (arrays broadcast).
    zone
        UTM zone number(s) 1..60 to project in; default the zone of each longitude
        (:func:`utm_zone`).

    Returns
    -------
    east, north : numpy.ndarray
        Metres; easting with the 500 km false easting; northing WITHOUT the southern
        hemisphere's 10 000 km false northing (negative south of the equator), as Paparazzi
        writes it and :mod:`windcli.io.paparazzi` reads it.
    zone : numpy.ndarray
        The zone numbers used (int).
    """
    lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lon_d = np.asarray(lon_deg, dtype=np.float64)
    z = utm_zone(lon_d) if zone is None else np.asarray(zone, dtype=np.int64)
    z = np.broadcast_to(z, np.broadcast(lat, lon_d).shape)
    k0 = 0.9996
    n = geometry.WGS84_F / (2.0 - geometry.WGS84_F)
    a_ = geometry.WGS84_A / (1.0 + n) * (1.0 + n**2 / 4.0 + n**4 / 64.0)  # rectifying radius
    alpha = [
        n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16 + 41 * n**4 / 180,
        13 * n**2 / 48 - 3 * n**3 / 5 + 557 * n**4 / 1440,
        61 * n**3 / 240 - 103 * n**4 / 140,
        49561 * n**4 / 161280,
    ]
    dlon = np.radians(lon_d - ((z - 1) * 6.0 - 180.0 + 3.0))
    # conformal latitude: tau' = sinh(atanh(sin phi) - e atanh(e sin phi)), e = 2 sqrt(n)/(1+n)
    e = 2.0 * math.sqrt(n) / (1.0 + n)
    t = np.sinh(np.arctanh(np.sin(lat)) - e * np.arctanh(e * np.sin(lat)))
    xi_p = np.arctan2(t, np.cos(dlon))
    eta_p = np.arctanh(np.sin(dlon) / np.sqrt(1.0 + t * t))
    xi, eta = xi_p.copy(), eta_p.copy()
    for j, al in enumerate(alpha, start=1):
        xi = xi + al * np.sin(2 * j * xi_p) * np.cosh(2 * j * eta_p)
        eta = eta + al * np.cos(2 * j * xi_p) * np.sinh(2 * j * eta_p)
    return 500_000.0 + k0 * a_ * eta, k0 * a_ * xi, np.array(z, dtype=np.int64)


# --------------------------------------------------------------------------- definitions
@functools.lru_cache(maxsize=1)
def _bundled_messages() -> dict[str, ET.Element]:
    """Telemetry ``<message>`` elements of the bundled pprzlink messages.xml, by name."""
    res = importlib.resources.files("windcli.io") / "data" / "messages.xml"
    root = ET.fromstring(res.read_bytes())
    out: dict[str, ET.Element] = {}
    for cl in root.iter():
        if cl.tag in ("msg_class", "class") and cl.get("name") == "telemetry":
            for m in cl:
                if m.tag == "message" and m.get("name"):
                    out.setdefault(m.get("name"), m)
    return out


def _field_types(name: str) -> list[tuple[str, str]]:
    m = _bundled_messages().get(name)
    if m is None:
        raise ValueError(f"message {name!r} is not a telemetry message of the bundled messages.xml")
    return [(f.get("name"), (f.get("type") or "").strip().lower()) for f in m if f.tag == "field"]


# --------------------------------------------------------------------------- messages
class _Messages:
    """Messages collected as columns, formatted into sorted ``.data`` lines at the end."""

    def __init__(self, ac_id: int):
        self.ac_id = int(ac_id)
        self.times: list[np.ndarray] = []
        self.lines: list[list[str]] = []
        self.names: list[str] = []

    def add(self, name: str, t, values: Mapping[str, Any]) -> None:
        """Add one message type: ``values`` field -> array or scalar, in the message's units.

        Every field of the definition must be given. Integer fields are rounded; rows with a
        non-finite integer field are dropped (an aircraft cannot send them); an integer out of
        its type's range is an error, never a silent wrap.
        """
        fields = _field_types(name)
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = len(t)
        missing = [f for f, _ in fields if f not in values]
        extra = set(values) - {f for f, _ in fields}
        if missing or extra:
            raise ValueError(
                f"{name}: fields missing {missing} / unknown {sorted(extra)}; "
                f"its fields are {[f for f, _ in fields]}"
            )
        cols, fmts = [], []
        keep = np.isfinite(t)
        for fname, ftype in fields:
            x = np.broadcast_to(np.asarray(values[fname], dtype=np.float64), (n,))
            if ftype in _INT_RANGE:
                keep &= np.isfinite(x)
                cols.append(x)
                fmts.append("%d")
            elif ftype in ("float", "double"):
                cols.append(x.astype(np.float32) if ftype == "float" else x)
                fmts.append("%f")
            else:
                raise ValueError(f"{name}.{fname}: type {ftype!r} is not written by this writer")
        out = []
        for (fname, ftype), x, fmt in zip(fields, cols, fmts, strict=True):
            x = x[keep]
            if fmt == "%d":
                x = np.rint(x)
                lo, hi = _INT_RANGE[ftype]
                if len(x) and (x.min() < lo or x.max() > hi):
                    raise ValueError(
                        f"{name}.{fname}: values {x.min():g}..{x.max():g} do not fit {ftype}"
                    )
                x = x.astype(np.int64)
            out.append(x.tolist())
        t = np.round(t[keep], 3)
        head = f"{self.ac_id} {name}"
        fmt = "%.3f " + head + "".join(" " + f for f in fmts)
        self.times.append(t)
        self.lines.append([fmt % row for row in zip(t.tolist(), *out, strict=True)])
        self.names.append(name)

    def text(self) -> str:
        if not self.times:
            return ""
        t = np.concatenate(self.times)
        lines = [ln for block in self.lines for ln in block]
        # stable: messages sharing a time stamp keep the order they were added in
        order = np.argsort(t, kind="stable")
        return "\n".join(lines[i] for i in order.tolist()) + "\n"


def _get(cols: Mapping[str, Any], key: str, n: int, default=None):
    v = cols.get(key)
    if v is None:
        return default
    return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))


def _interp(t_to: np.ndarray, t_from: np.ndarray, x) -> np.ndarray:
    """x(t_from) linearly interpolated at t_to; NaN outside the span of t_from."""
    if x is None:
        return None
    return np.interp(t_to, t_from, x, left=np.nan, right=np.nan)


def _gps_time(utc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GPS week and time of week (s) of Unix UTC times."""
    leap = np.array([geometry.gps_leap_seconds(x) for x in (utc[0], utc[-1])])
    if leap[0] == leap[1]:
        gps = utc - geometry.GPS_EPOCH_UNIX + leap[0]
    else:  # a leap second inside the flight: look each time up
        gps = utc - geometry.GPS_EPOCH_UNIX + np.array([geometry.gps_leap_seconds(x) for x in utc])
    week = np.floor(gps / 604800.0)
    return week, gps - week * 604800.0


def _add_imu(msgs: _Messages, s: Mapping[str, Any]) -> None:
    t = np.asarray(s["t"], dtype=np.float64)
    n = len(t)
    if all(f"gyro_{a}" in s for a in "xyz"):
        g = {
            f"g{k}": _get(s, f"gyro_{a}", n) / GYRO_FRAC for k, a in zip("pqr", "xyz", strict=True)
        }
        msgs.add("IMU_GYRO_SCALED", t, {"id": 0, **g})
    if all(f"accel_{a}" in s for a in "xyz"):
        a_ = {f"a{a}": _get(s, f"accel_{a}", n) / ACCEL_FRAC for a in "xyz"}
        msgs.add("IMU_ACCEL_SCALED", t, {"id": 0, **a_})


def _add_mag(msgs: _Messages, s: Mapping[str, Any]) -> None:
    t = np.asarray(s["t"], dtype=np.float64)
    if all(f"mag_{a}" in s for a in "xyz"):
        m = {f"m{a}": _get(s, f"mag_{a}", len(t)) / MAG_FRAC for a in "xyz"}
        msgs.add("IMU_MAG_SCALED", t, {"id": 0, **m})


def _add_gps(msgs: _Messages, s: Mapping[str, Any], time_of_day: float) -> None:
    t = np.asarray(s["t"], dtype=np.float64)
    n = len(t)
    lat, lon = _get(s, "lat", n), _get(s, "lon", n)
    if lat is None or lon is None:
        raise ValueError("gps stream needs lat and lon")
    east, north, zone = geodetic_to_utm(lat, lon)
    vn = _get(s, "vel_n", n, np.zeros(n))
    ve = _get(s, "vel_e", n, np.zeros(n))
    vd = _get(s, "vel_d", n, np.zeros(n))
    course = np.mod(np.degrees(np.arctan2(ve, vn)), 360.0) * 10.0
    course = np.where(np.rint(course) >= 3600, 0.0, course)  # 359.96 deg is 0, not 3600
    week, tow = _gps_time(time_of_day + t)
    week = _get(s, "gps_week", n, week)
    tow = _get(s, "gps_tow", n, tow)
    fix = _get(s, "fix", n, np.full(n, GPS_MODE_3D))
    alt = _get(s, "alt", n, np.zeros(n))
    msgs.add(
        "GPS",
        t,
        {
            "mode": fix,
            "utm_east": east * 100.0,
            "utm_north": north * 100.0,
            "course": course,
            "alt": alt * 1000.0,
            "speed": np.hypot(vn, ve) * 100.0,
            "climb": -vd * 100.0,
            "week": week,
            "itow": np.rint(tow * 1000.0),
            "utm_zone": zone,
            "gps_nb_err": 0,
        },
    )


def _add_attitude(msgs: _Messages, s: Mapping[str, Any]) -> None:
    t = np.asarray(s["t"], dtype=np.float64)
    if all(k in s for k in ("roll", "pitch", "yaw")):
        r, p, y = (np.asarray(s[k], dtype=np.float64) for k in ("roll", "pitch", "yaw"))
    elif all(k in s for k in ("qw", "qx", "qy", "qz")):
        q = np.stack([np.asarray(s[k], dtype=np.float64) for k in ("qw", "qx", "qy", "qz")], -1)
        r, p, y = geometry.quat_to_euler(q)
    else:
        raise ValueError("attitude stream needs roll, pitch, yaw or qw, qx, qy, qz")
    # the message's field order is phi, psi, theta: the dict names them, add() orders them
    msgs.add("ATTITUDE", t, {"phi": r, "psi": y, "theta": p})


def _add_air_data(msgs: _Messages, air: Mapping | None, baro: Mapping | None) -> None:
    """AIR_DATA at the union of the airspeed and baro times (one message carries both)."""
    ta = np.asarray(air["t"], dtype=np.float64) if air is not None else np.zeros(0)
    tb = np.asarray(baro["t"], dtype=np.float64) if baro is not None else np.zeros(0)
    t = np.union1d(ta, tb)
    n = len(t)
    nan = np.full(n, np.nan)

    def at(stream, ts, key):
        if stream is None or key not in stream:
            return None
        return _interp(t, ts, _get(stream, key, len(ts)))

    eas = at(air, ta, "airspeed")
    tas = at(air, ta, "airspeed_true")
    q = at(air, ta, "diff_pressure")
    if q is None and eas is not None:
        q = 0.5 * RHO0 * eas * eas  # the definition of EAS
    p = at(baro, tb, "pressure")
    alt = at(baro, tb, "alt")
    temp = at(baro, tb, "temperature")
    if temp is None:
        temp = at(air, ta, "temperature")
    true = tas if tas is not None else eas  # without a TAS column EAS stands in for it
    msgs.add(
        "AIR_DATA",
        t,
        {
            "pressure": nan if p is None else p,
            "diff_p": nan if q is None else q,
            "temp": nan if temp is None else temp,
            # the reader trusts amsl_baro only where a QNH is set
            "qnh": QNH_HPA if alt is not None else 0.0,
            "amsl_baro": nan if alt is None else alt,
            "airspeed": -1.0 if eas is None else np.where(np.isfinite(eas), eas, -1.0),
            "tas": -1.0 if true is None else np.where(np.isfinite(true), true, -1.0),
        },
    )


def _add_air_angles(msgs: _Messages, s: Mapping, air: Mapping | None, baro: Mapping | None):
    t = np.asarray(s["t"], dtype=np.float64)
    n = len(t)
    alpha = _get(s, "alpha", n)
    beta = _get(s, "beta", n)
    if beta is None:
        if alpha is None:
            return
        # a 12-bit absolute encoder count, for the raw field
        raw = np.mod(np.rint(alpha / (2 * np.pi) * 4096.0), 4096.0)
        msgs.add("AOA", t, {"raw": raw, "angle": alpha})
        return
    va = (
        _interp(t, np.asarray(air["t"], np.float64), np.asarray(air["airspeed"], np.float64))
        if air is not None and "airspeed" in air
        else np.zeros(n)
    )
    alt = (
        _interp(t, np.asarray(baro["t"], np.float64), np.asarray(baro["alt"], np.float64))
        if baro is not None and "alt" in baro
        else np.zeros(n)
    )
    ps = (
        _interp(t, np.asarray(baro["t"], np.float64), np.asarray(baro["pressure"], np.float64))
        if baro is not None and "pressure" in baro
        else np.zeros(n)
    )
    va, alt, ps = (np.where(np.isfinite(x), x, 0.0) for x in (va, alt, ps))
    cdeg = 18000.0 / np.pi
    msgs.add(
        "AEROPROBE",
        t,
        {
            "counter": np.arange(n),
            "velocity": va * 100.0,
            "a_attack": (alpha if alpha is not None else np.zeros(n)) * cdeg,
            "a_sideslip": beta * cdeg,
            "altitude": alt * 100.0,
            "dynamic_p": 0.5 * RHO0 * va * va,
            "static_p": ps,
            "checksum": 0,
        },
    )


def _add_battery(msgs: _Messages, s: Mapping) -> None:
    t = np.asarray(s["t"], dtype=np.float64)
    n = len(t)
    volt = _get(s, "voltage", n)
    if volt is None:
        return
    cur = _get(s, "current", n, np.zeros(n))
    power = volt * cur
    dt = np.diff(t, prepend=t[0])
    charge = np.cumsum(cur * dt) / 3600.0  # Ah
    energy = np.cumsum(power * dt) / 3600.0  # Wh
    thr = _get(s, "throttle", n, np.zeros(n))
    msgs.add(
        "ENERGY",
        t,
        {
            "throttle": np.clip(thr * 100.0, 0, 100),
            "voltage": volt,
            "current": cur,
            "power": power,
            "avg_power": power,
            "charge": charge,
            "energy": energy,
        },
    )


def _add_wind(msgs: _Messages, s: Mapping) -> None:
    t = np.asarray(s["t"], dtype=np.float64)
    n = len(t)
    wn, we = _get(s, "wind_n", n), _get(s, "wind_e", n)
    if wn is None or we is None:
        return
    wd = _get(s, "wind_d", n)
    va = _get(s, "airspeed", n)
    flags = 1 | (2 if wd is not None else 0) | (4 if va is not None else 0)
    msgs.add(
        "WIND_INFO_RET",
        t,
        {
            "flags": flags,
            "east": we,
            "north": wn,
            "up": 0.0 if wd is None else -wd,
            "airspeed": 0.0 if va is None else va,
        },
    )


# --------------------------------------------------------------------------- the .log
def _log_xml(
    data_name: str,
    time_of_day: float,
    ac_id: int,
    aircraft_name: str,
    airframe: str,
    params: Mapping[str, Any],
    origin: Mapping[str, float] | None,
    names: list[str],
) -> str:
    attrs = {"time_of_day": f"{time_of_day:.3f}", "data_file": data_name}
    root = ET.Element("configuration", attrs)
    conf = ET.SubElement(root, "conf")
    ac = ET.SubElement(
        conf,
        "aircraft",
        {
            "name": aircraft_name,
            "ac_id": str(int(ac_id)),
            "airframe": f"airframes/windcli/{airframe}.xml",
            "flight_plan": "flight_plans/windcli/simulation.xml",
        },
    )
    af = ET.SubElement(ac, "airframe", {"name": airframe})
    if params:
        sec = ET.SubElement(af, "section", {"name": "MISC"})
        for k, v in params.items():
            number = isinstance(v, int | float) and not isinstance(v, bool)
            val = repr(float(v)) if number else str(v)
            ET.SubElement(sec, "define", {"name": str(k), "value": val})
    if origin is not None:
        alt = float(origin.get("alt", 0.0))
        ET.SubElement(
            ac,
            "flight_plan",
            {
                "name": "windcli simulation",
                "lat0": repr(float(origin["lat"])),
                "lon0": repr(float(origin["lon"])),
                "alt": repr(alt + 50.0),
                "ground_alt": repr(alt),
            },
        )
    proto = ET.SubElement(root, "protocol")
    cl = ET.SubElement(proto, "msg_class", {"name": "telemetry", "id": "1"})
    bundled = _bundled_messages()
    for name in dict.fromkeys(names):  # each definition once, in the order first written
        cl.append(copy.deepcopy(bundled[name]))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def write_paparazzi(
    path_stem: str | os.PathLike,
    streams: Mapping[str, Mapping[str, Any]],
    ac_id: int = 1,
    time_of_day: float = DEFAULT_TIME_OF_DAY,
    airframe: str = "windcli_sim",
    messages: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    aircraft_name: str = "SIM",
    params: Mapping[str, Any] | None = None,
    origin: Mapping[str, float] | None = None,
) -> tuple[Path, Path]:
    """Write a Paparazzi ``.log`` + ``.data`` pair, each file atomically.

    Parameters
    ----------
    path_stem
        Path without suffix: ``stem.log`` and ``stem.data`` are written (a ``.log`` or
        ``.data`` suffix given is dropped).
    streams
        Stream name -> {column: array} in windcli conventions, ``t`` in s since the server
        start (e.g. :attr:`SimResult.streams`). Used: ``imu``, ``mag``, ``gps``,
        ``attitude``, ``airspeed``, ``baro``, ``air_angles``, ``battery``,
        ``wind_onboard`` (see the module docstring); others are ignored.
    ac_id
        Aircraft id of every line.
    time_of_day
        Unix time (UTC s) of the server start, t = 0; also the clock of the GPS week and
        time of week when the gps stream has no ``gps_week`` / ``gps_tow``.
    airframe
        Airframe name in the aircraft configuration.
    messages
        Extra messages written as given: name -> {field: array or scalar, "t": times}, in
        the message's own units (every field of its bundled definition).
    aircraft_name
        The aircraft's name in the configuration.
    params
        Airframe defines (name -> value), read back as ``meta.parameters``.
    origin
        ``{"lat", "lon", "alt"}``: written as the flight plan's lat0, lon0, ground_alt.

    Returns
    -------
    (log_path, data_path) : tuple of pathlib.Path
    """
    stem = Path(path_stem)
    if stem.suffix.lower() in (".log", ".data"):
        stem = stem.with_suffix("")
    log_path, data_path = stem.with_name(stem.name + ".log"), stem.with_name(stem.name + ".data")
    msgs = _Messages(ac_id)
    st = {k: v for k, v in streams.items() if v is not None and len(np.atleast_1d(v["t"]))}
    if "imu" in st:
        _add_imu(msgs, st["imu"])
    if "mag" in st:
        _add_mag(msgs, st["mag"])
    if "gps" in st:
        _add_gps(msgs, st["gps"], float(time_of_day))
    if "attitude" in st:
        _add_attitude(msgs, st["attitude"])
    air, baro = st.get("airspeed"), st.get("baro")
    if air is not None and "airspeed" not in air:
        air = None
    if baro is not None and not ({"pressure", "alt"} & set(baro)):
        baro = None
    if air is not None or baro is not None:
        _add_air_data(msgs, air, baro)
    if "air_angles" in st:
        _add_air_angles(msgs, st["air_angles"], air, baro)
    if "battery" in st:
        _add_battery(msgs, st["battery"])
    if "wind_onboard" in st:
        _add_wind(msgs, st["wind_onboard"])
    for name, cols in (messages or {}).items():
        cols = dict(cols)
        msgs.add(name, cols.pop("t"), cols)
    if not msgs.names:
        raise ValueError(
            "no stream to write: give at least one of imu, mag, gps, attitude, airspeed, "
            "baro, air_angles, battery, wind_onboard (or messages)"
        )
    log = _log_xml(
        data_path.name,
        float(time_of_day),
        ac_id,
        aircraft_name,
        airframe,
        params or {},
        origin,
        msgs.names,
    )
    # the .data first: a .log never names a data file that is not complete yet
    atomic_write(data_path, msgs.text())
    atomic_write(log_path, log)
    return log_path, data_path
