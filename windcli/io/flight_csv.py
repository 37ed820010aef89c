"""Any CSV/TSV flight record as a Flight, through a TOML column mapping (``--columns``).

Most multirotor users hold their flights as CSV: the AirData export, the DJI flight record
(decoded by DJI Flight Reader, CsvView or airdata), a ground station's or a companion
computer's own logger. One row per time, one column per quantity, units in the column name
or nowhere. This reader turns such a table into windcli's streams with a mapping that says
which column is what and in which unit; two mappings are bundled and chosen by the file's
header (``windcli/io/data/flight_csv_airdata.toml``, ``flight_csv_dji.toml``); ``windcli
ingest --columns-template`` prints a commented one to fill in.

The mapping (``--columns FILE.toml``)::

    time = "time(millisecond)"  # the time column (a list joins columns with a space)
    time_format = "relative"    # auto | iso | epoch | epoch_ms | relative
    time_scale = 0.001          # seconds per unit of a numeric time (ms: 0.001, us: 1e-6)
    utc = "datetime(utc)"       # a column of UTC stamps: gives the UTC of t = 0 (optional)
    utc_start = "2026-05-01T10:00:00Z"  # or the UTC of t = 0 itself (optional)
    velocity_frame = "ned"      # what vel_x/vel_y/vel_z are: ned | enu | body (FRD)
    vehicle = "multirotor"      # multirotor | fixedwing | vtol
    delimiter, header_line, data_line, missing, utc_offset   # as the tower --columns file

    [columns]                   # role = "column" or {column = ..., unit = ..., scale = ...}
    lat = "latitude"
    alt = {column = "altitude_above_seaLevel(feet)", unit = "ft"}
    vel_x = {column = ["OSD.xSpeed [m/s]", "OSD.xSpeed [MPH]"]}   # the first present

A column's unit is the mapping's ``unit``, else the one its name carries (``(feet)``,
``[MPH]``, ``(degrees)`` ...), else the role's own unit (:data:`ROLES`); ``scale``
multiplies after the unit conversion (``-1`` flips a sign). The roles and the streams they
make (the same names and units as the binary readers):

* ``gps``: ``lat``, ``lon`` (deg), ``alt`` (m above sea level) or ``height`` (m above the
  take-off: ``alt`` is then the height, with a warning), velocity as ``vel_x/y/z`` in the
  ``velocity_frame``, or ``speed`` + ``course`` (+ ``climb``, positive up);
* ``attitude``: ``roll``, ``pitch``, ``yaw`` (rad; Z-Y-X Euler angles, yaw clockwise from
  true north), or a quaternion ``qw, qx, qy, qz`` (body FRD -> NED);
* ``imu``: ``gyro_x/y/z`` (rad/s), ``accel_x/y/z`` (m/s^2, specific force), body FRD;
* ``mag``: ``mag_x/y/z`` (gauss); ``baro``: ``baro_alt`` (m); ``battery``: ``voltage``
  (V), ``current`` (A); ``motors``: ``pwm_1`` ... ``pwm_12`` (us);
* ``airspeed``: ``airspeed`` (m/s); ``air_angles``: ``alpha``, ``beta`` (rad);
* ``anemometer``: ``anem_x/y/z``, an anemometer on the vehicle: the air's velocity relative
  to the vehicle in body axes FRD (m/s), kept as measured (``attrs["frame"] = "body"``).

Missing pieces give the streams that exist and a warning, never an empty stream; a row
whose stream columns are all empty is not a sample of that stream. The velocity is checked
against the track of the positions: a velocity whose north and east look swapped, or whose
vertical sign looks flipped, gets a warning naming the mapping key to change.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io import truth_common as tc

NAME = "flight-csv"
DESCRIPTION = (
    "any CSV/TSV flight record through a TOML column mapping (--columns); the AirData "
    "export and the DJI flight-record CSV are recognised by their headers"
)

#: role -> (stream, column, unit of the stream, dimension)
ROLES: dict[str, tuple[str, str, str, str]] = {
    "lat": ("gps", "lat", "deg", "angle"),
    "lon": ("gps", "lon", "deg", "angle"),
    "alt": ("gps", "alt", "m", "length"),
    "height": ("gps", "height", "m", "length"),
    "vel_x": ("gps", "vel_x", "m/s", "speed"),
    "vel_y": ("gps", "vel_y", "m/s", "speed"),
    "vel_z": ("gps", "vel_z", "m/s", "speed"),
    "speed": ("gps", "ground_speed", "m/s", "speed"),
    "course": ("gps", "course", "rad", "angle"),
    "climb": ("gps", "climb", "m/s", "speed"),
    "num_sats": ("gps", "num_sats", "1", "count"),
    "roll": ("attitude", "roll", "rad", "angle"),
    "pitch": ("attitude", "pitch", "rad", "angle"),
    "yaw": ("attitude", "yaw", "rad", "angle"),
    "qw": ("attitude", "qw", "1", "count"),
    "qx": ("attitude", "qx", "1", "count"),
    "qy": ("attitude", "qy", "1", "count"),
    "qz": ("attitude", "qz", "1", "count"),
    **{f"gyro_{a}": ("imu", f"gyro_{a}", "rad/s", "rate") for a in "xyz"},
    **{f"accel_{a}": ("imu", f"accel_{a}", "m/s^2", "acceleration") for a in "xyz"},
    **{f"mag_{a}": ("mag", f"mag_{a}", "gauss", "field") for a in "xyz"},
    "baro_alt": ("baro", "alt", "m", "length"),
    "voltage": ("battery", "voltage", "V", "voltage"),
    "current": ("battery", "current", "A", "current"),
    **{f"pwm_{i}": ("motors", f"pwm_{i}", "us", "pulse") for i in range(1, 13)},
    "airspeed": ("airspeed", "airspeed", "m/s", "speed"),
    "alpha": ("air_angles", "alpha", "rad", "angle"),
    "beta": ("air_angles", "beta", "rad", "angle"),
    **{f"anem_{a}": ("anemometer", f"anem_{a}", "m/s", "speed") for a in "xyz"},
}

#: unit name (lower case, as written in mappings and column names) -> (dimension, factor to
#: the dimension's SI unit of ROLES)
UNITS: dict[str, tuple[str, float]] = {
    "m": ("length", 1.0), "meters": ("length", 1.0), "metres": ("length", 1.0),
    "ft": ("length", 0.3048), "feet": ("length", 0.3048), "km": ("length", 1000.0),
    "cm": ("length", 0.01), "mm": ("length", 0.001),
    "m/s": ("speed", 1.0), "mps": ("speed", 1.0), "km/h": ("speed", 1 / 3.6),
    "kmh": ("speed", 1 / 3.6), "kph": ("speed", 1 / 3.6), "mph": ("speed", 0.44704),
    "kn": ("speed", 0.514444), "kt": ("speed", 0.514444), "knots": ("speed", 0.514444),
    "ft/s": ("speed", 0.3048), "fps": ("speed", 0.3048), "cm/s": ("speed", 0.01),
    "deg": ("angle", 1.0), "degrees": ("angle", 1.0), "degree": ("angle", 1.0),
    "rad": ("angle", 180.0 / math.pi), "radians": ("angle", 180.0 / math.pi),
    "deg/s": ("rate", math.pi / 180.0), "dps": ("rate", math.pi / 180.0),
    "rad/s": ("rate", 1.0),
    "m/s^2": ("acceleration", 1.0), "m/s2": ("acceleration", 1.0), "g": ("acceleration", 9.80665),
    "mg": ("acceleration", 9.80665e-3),
    "gauss": ("field", 1.0), "ga": ("field", 1.0), "ut": ("field", 0.01), "mgauss": ("field", 1e-3),
    "nt": ("field", 1e-5),
    "v": ("voltage", 1.0), "mv": ("voltage", 1e-3), "a": ("current", 1.0), "ma": ("current", 1e-3),
    "us": ("pulse", 1.0), "1": ("count", 1.0),
}  # fmt: skip

#: ROLES' "angle" unit is deg for lat/lon and rad for the others: the factor to rad
_DEG = math.pi / 180.0
_UNIT_IN_NAME = re.compile(r"[\(\[]\s*([^()\[\]]+?)\s*[\)\]]\s*$")

MAPPING_KEYS: dict[str, tuple[type, ...]] = {
    "time_scale": (int, float),
    "utc": (str,),
    "utc_start": (str,),
    "velocity_frame": (str,),
    "vehicle": (str,),
    "columns": (dict,),
    "detect": (dict,),
}

DATA = Path(__file__).resolve().parent / "data"
#: bundled mappings: name -> file, in the order detection tries them
BUNDLED = {"dji": DATA / "flight_csv_dji.toml", "airdata": DATA / "flight_csv_airdata.toml"}


# ---------------------------------------------------------------------------- detection
def _bundled(name: str) -> dict[str, Any]:
    return tc.load_mapping(BUNDLED[name], MAPPING_KEYS)


def _header_names(head: bytes) -> list[str]:
    lines = tc.head_lines(head, 5)
    if not lines:
        return []
    line = lines[0]
    return [c.strip().strip('"') for c in tc.split_fields(line, tc.guess_delimiter(line))]


def match_bundled(names: list[str]) -> str | None:
    """The bundled mapping whose ``[detect] all = [...]`` columns the header has, or None."""
    low = {n.lower() for n in names}
    for name in BUNDLED:
        need = _bundled(name).get("detect", {}).get("all", [])
        if need and all(x.lower() in low for x in need):
            return name
    return None


def detect(path: Path, head: bytes) -> int:
    """90 for a header a bundled mapping recognises (AirData, DJI flight record), else 0:
    any other CSV flight record is read with ``--format flight-csv --columns FILE``."""
    try:
        return 90 if match_bundled(_header_names(head)) else 0
    except Exception:  # detect must never raise, whatever the bytes
        return 0


# ---------------------------------------------------------------------------- mapping
def _unit_of(name: str) -> str | None:
    m = _UNIT_IN_NAME.search(name)
    return m.group(1).strip().lower() if m else None


def _factor(role: str, unit: str | None, where: str, path: Path) -> float:
    """Multiplier from ``unit`` to the role's stream unit (:data:`ROLES`)."""
    _, _, target, dim = ROLES[role]
    if unit is None:
        return 1.0
    u = unit.strip().lower()
    if u not in UNITS:
        raise LogError(path, f"{where}: unknown unit {unit!r}; known: {', '.join(sorted(UNITS))}")
    udim, f = UNITS[u]
    if udim != dim:
        raise LogError(path, f"{where}: unit {unit!r} is a {udim}, but {role} is a {dim}")
    if dim == "angle" and target == "rad":
        f *= _DEG
    return f


def _columns(path: Path, names: list[str], mapping: dict) -> dict[str, tuple[int, float]]:
    """role -> (column index, factor) for the mapping's ``[columns]`` present in the file."""
    src = Path(mapping.get("_path", "the mapping")).name
    out: dict[str, tuple[int, float]] = {}
    low = [n.lower() for n in names]
    for role, spec in mapping.get("columns", {}).items():
        if role not in ROLES:
            raise LogError(
                Path(mapping.get("_path", path)),
                f"unknown role {role!r} in [columns]; known: {', '.join(ROLES)}",
            )
        if isinstance(spec, str | list):
            spec = {"column": spec}
        if not isinstance(spec, dict) or "column" not in spec:
            raise LogError(Path(mapping.get("_path", path)), f"[columns] {role}: give a column")
        cands = spec["column"] if isinstance(spec["column"], list) else [spec["column"]]
        idx = next((low.index(c.lower()) for c in cands if c.lower() in low), None)
        if idx is None:
            continue  # absent: the stream is built from what exists (warned below)
        unit = spec.get("unit", _unit_of(names[idx]))
        scale = spec.get("scale", 1.0)
        if not isinstance(scale, int | float) or isinstance(scale, bool):
            raise LogError(
                Path(mapping.get("_path", path)), f"[columns] {role}: scale must be a number"
            )
        out[role] = (idx, _factor(role, unit, f"{src} [columns] {role}", path) * float(scale))
    return out


# ---------------------------------------------------------------------------- read
def read(path: Path, *, columns=None, progress=None) -> Flight:
    """The flight in a CSV flight record (module docstring). ``columns``: the TOML mapping
    (default: the bundled one the header matches)."""
    path = Path(path)
    lines = tc.split_lines(tc.read_text(path))
    if not lines:
        raise LogError(path, "is empty")
    if columns is not None:
        mapping = tc.load_mapping(columns, MAPPING_KEYS)
        which = Path(columns).name
    else:
        hdr = [
            c.strip().strip('"') for c in tc.split_fields(lines[0], tc.guess_delimiter(lines[0]))
        ]
        name = match_bundled(hdr)
        if name is None:
            raise LogError(
                path,
                "is not a flight record windcli recognises; map its columns with --format "
                "flight-csv --columns FILE.toml (windcli ingest --columns-template prints one)",
            )
        mapping, which = _bundled(name), f"bundled {name} mapping"
    table = tc.read_table(
        path,
        lines,
        header_line=mapping.get("header_line"),
        data_line=mapping.get("data_line"),
        delimiter=mapping.get("delimiter"),
        text_columns=lambda names: (
            tc.time_indices(path, names, mapping)
            + ([tc.find_column(path, names, mapping["utc"], mapping)] if "utc" in mapping else [])
        ),
    )
    if progress:
        progress(0.5)
    flight = Flight()
    info = flight.meta.info
    info["columns_mapping"] = which
    if table.skipped:
        flight.warn(f"{table.skipped} lines with the wrong number of fields skipped")
    roles = _columns(path, table.names, mapping)
    if not roles:
        raise LogError(path, f"none of the columns named in {which} is in the file")
    t = _times(flight, path, table, mapping)
    tally = tc.Tally(mapping.get("missing", []))
    vals = {}
    for role, (i, f) in roles.items():
        x, _ = tc.to_float(table.cells[i])  # empty cells: no value at that row
        if ROLES[role][3] == "angle":
            # -99.x is a valid longitude or heading: only the mapping's own missing values
            x = np.where(np.isin(x, tally.missing), np.nan, x)
            vals[role] = tally.clean(table.names[i], x, sentinel=False) * f
        else:
            vals[role] = tally.clean(table.names[i], x) * f
    tally.report(flight)
    _build(flight, path, t, vals, mapping)
    vt = mapping.get("vehicle")
    if vt is not None:
        flight.meta.vehicle_type = vt
    if progress:
        progress(1.0)
    return flight


def _times(flight: Flight, path: Path, table: tc.Table, mapping: dict) -> np.ndarray:
    """t (s since the first row) and the UTC of t = 0 (``utc`` column or ``utc_start``)."""
    idx = tc.time_indices(path, table.names, mapping)
    if not idx:
        raise LogError(path, 'has no time column; name it with time = "<column>" in the mapping')
    cells = [np.asarray(table.cells[i]).astype(str) for i in idx]
    joined = [" ".join(r) for r in zip(*cells, strict=True)]
    stamps = cells[0] if len(cells) == 1 else np.array(joined)
    rel, t0, kind = tc.parse_times(
        stamps, mapping.get("time_format", "auto"), mapping.get("utc_offset", 0.0)
    )
    if not math.isfinite(t0):
        raise LogError(path, "none of its time stamps could be read")
    scale = float(mapping.get("time_scale", 1.0))
    if kind == "relative":
        rel = rel * scale
    info = flight.meta.info
    info["time_source"] = f"column {table.names[idx[0]]!r} ({kind})"
    if kind in tc.ABSOLUTE_KINDS:
        flight.meta.utc_epoch = float(t0)
    elif "utc" in mapping:
        j = tc.find_column(path, table.names, mapping["utc"], mapping)
        urel, u0, ukind = tc.parse_times(
            np.asarray(table.cells[j]).astype(str), "auto", mapping.get("utc_offset", 0.0)
        )
        ok = np.isfinite(urel) & np.isfinite(rel)
        if ukind in tc.ABSOLUTE_KINDS and ok.any():
            # stamps of whole seconds are the floor of the true time: the largest
            # stamp - t over the rows is the UTC of t = 0 to the row spacing
            flight.meta.utc_epoch = float(u0 + np.max(urel[ok] - rel[ok]))
            info["utc_source"] = f"column {mapping['utc']!r}"
    elif "utc_start" in mapping:
        srel, s0, skind = tc.parse_times(np.array([mapping["utc_start"]]), "iso")
        if not math.isfinite(s0):
            raise LogError(path, f"utc_start {mapping['utc_start']!r} is not an ISO 8601 time")
        flight.meta.utc_epoch = float(s0)
        info["utc_source"] = "utc_start of the mapping"
    if flight.meta.utc_epoch is None:
        flight.warn("no UTC time in the file or the mapping: truth cannot be matched by clock")
    return rel


def _rows(cols: dict[str, np.ndarray]) -> np.ndarray:
    """Rows where at least one of the stream's columns has a value."""
    return np.any(np.stack([np.isfinite(v) for v in cols.values()]), axis=0)


def _add(flight, name, t, cols, units, attrs=None):
    keep = _rows(cols)
    if not keep.any():
        flight.warn(f"{name}: the mapped columns are all empty: no {name} stream")
        return
    flight.add_columns(name, {"t": t[keep], **{k: v[keep] for k, v in cols.items()}}, units, attrs)


def _build(flight: Flight, path: Path, t: np.ndarray, v: dict, mapping: dict) -> None:
    """The streams from the converted role columns ``v``."""
    have = set(v)
    # ---- gps
    gps: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    if {"lat", "lon"} <= have:
        gps["lat"], gps["lon"] = v["lat"], v["lon"]
        units.update(lat="deg", lon="deg")
        if "alt" in have:
            gps["alt"] = v["alt"]
        elif "height" in have:
            gps["alt"] = v["height"]
            flight.warn("gps: no altitude above sea level; alt is the height above take-off")
        else:
            flight.warn("gps: no altitude column: the filters need one (map alt or height)")
        if "alt" in gps:
            units["alt"] = "m"
    elif have & {"lat", "lon"}:
        flight.warn("gps: latitude or longitude missing: no gps positions")
    vel = _velocity(flight, v, have, mapping)
    if vel is not None:
        gps.update(vel_n=vel[0], vel_e=vel[1], vel_d=vel[2])
        units.update(vel_n="m/s", vel_e="m/s", vel_d="m/s")
    if "num_sats" in have:
        gps["num_sats"] = v["num_sats"]
        units["num_sats"] = "1"
    if gps:
        _add(flight, "gps", t, gps, units)
        if "gps" in flight and vel is not None and "lat" in gps:
            _check_velocity(flight)
    # ---- attitude
    if {"roll", "pitch", "yaw"} <= have:
        _add(flight, "attitude", t, {k: v[k] for k in ("roll", "pitch", "yaw")},
             dict.fromkeys(("roll", "pitch", "yaw"), "rad"))  # fmt: skip
    elif {"qw", "qx", "qy", "qz"} <= have:
        from windcli.geometry import quat_to_euler

        q = np.stack([v[k] for k in ("qw", "qx", "qy", "qz")], -1)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        r, p, y = quat_to_euler(q)
        _add(flight, "attitude", t, {"roll": r, "pitch": p, "yaw": y},
             dict.fromkeys(("roll", "pitch", "yaw"), "rad"))  # fmt: skip
    elif have & {"roll", "pitch", "yaw", "qw", "qx", "qy", "qz"}:
        flight.warn("attitude: needs roll, pitch and yaw (or qw, qx, qy, qz): no attitude")
    # ---- the rest: one stream per group of roles, what exists
    groups: dict[str, dict[str, np.ndarray]] = {}
    gunits: dict[str, dict[str, str]] = {}
    for role in sorted(have):
        stream, col, unit, _ = ROLES[role]
        if stream in ("gps", "attitude"):
            continue
        groups.setdefault(stream, {})[col] = v[role]
        gunits.setdefault(stream, {})[col] = unit
    for stream in ("imu", "mag"):
        if stream in groups and len(groups[stream]) < (6 if stream == "imu" else 3):
            flight.warn(f"{stream}: only {', '.join(sorted(groups[stream]))} mapped")
    for stream, cols in groups.items():
        attrs = {"frame": "body"} if stream == "anemometer" else None
        _add(flight, stream, t, cols, gunits[stream], attrs)
    missing = [s for s in ("gps", "attitude", "imu") if s not in flight]
    if missing:
        flight.warn(f"no {', '.join(missing)} stream: the filters that need it will not run")


def _velocity(flight, v: dict, have: set, mapping: dict):
    """(vel_n, vel_e, vel_d) from vel_x/y/z in the mapping's frame, or speed + course."""
    frame = mapping.get("velocity_frame", "ned")
    if {"vel_x", "vel_y", "vel_z"} <= have or {"vel_x", "vel_y"} <= have:
        x, y = v["vel_x"], v["vel_y"]
        z = v.get("vel_z", np.full_like(x, np.nan))
        if frame == "ned":
            return x, y, z
        if frame == "enu":
            return y, x, -z
        if frame == "body":
            if not {"roll", "pitch", "yaw"} <= have:
                flight.warn("gps: a body-frame velocity needs roll, pitch and yaw: dropped")
                return None
            from windcli.geometry import euler_to_rotmat

            R = euler_to_rotmat(v["roll"], v["pitch"], v["yaw"])
            n = np.einsum("nij,nj->ni", R, np.stack([x, y, z], -1))
            return n[:, 0], n[:, 1], n[:, 2]
        raise LogError(
            Path(mapping.get("_path", "mapping")),
            f"velocity_frame must be ned, enu or body, not {frame!r}",
        )
    if {"speed", "course"} <= have:
        s, c = v["speed"], v["course"]
        d = -v["climb"] if "climb" in have else np.full_like(s, np.nan)
        return s * np.cos(c), s * np.sin(c), d
    if have & {"vel_x", "vel_y", "vel_z", "speed", "course"}:
        flight.warn("gps: velocity needs vel_x and vel_y (or speed and course): no velocity")
    return None


def _check_velocity(flight: Flight) -> None:
    """Warn when the velocity does not follow the track of the positions (swapped axes,
    a flipped sign): the mapping's frame or scale is then wrong."""
    from windcli.geometry import geodetic_to_ned

    g = flight["gps"]
    ok = np.isfinite(g["lat"]) & np.isfinite(g["lon"]) & np.isfinite(g["vel_n"])
    ok &= np.isfinite(g["vel_e"])
    if ok.sum() < 20:
        return
    t = g.t[ok]
    lat, lon = np.asarray(g["lat"])[ok], np.asarray(g["lon"])[ok]
    alt = np.zeros_like(lat)
    n, e, _ = geodetic_to_ned(lat, lon, alt, lat[0], lon[0], 0.0)
    vn, ve = np.asarray(g["vel_n"])[ok], np.asarray(g["vel_e"])[ok]
    tn, te = np.gradient(n, t), np.gradient(e, t)
    if np.hypot(tn, te).max() < 1.0:
        return  # hardly moving: nothing to check against
    good = float(np.mean((vn - tn) ** 2 + (ve - te) ** 2))
    swapped = float(np.mean((ve - tn) ** 2 + (vn - te) ** 2))
    if swapped < 0.5 * good:
        flight.warn(
            "gps: the velocity's north and east look swapped against the track of the "
            f"positions (mean square error {good:.2f} as mapped, {swapped:.2f} swapped): check "
            "vel_x / vel_y and velocity_frame in the mapping"
        )
    elif np.mean(vn * tn + ve * te) < 0:
        flight.warn(
            "gps: the velocity points against the track of the positions: check the signs "
            "(scale = -1) of vel_x / vel_y in the mapping"
        )


# ---------------------------------------------------------------------------- template
def template() -> str:
    """A commented mapping to fill in (``windcli ingest --columns-template``)."""
    return (DATA / "flight_csv_template.toml").read_text()


def check_mapping_file(path: Path) -> None:
    """Parse a mapping (raises LogError naming it); for tests of the bundled files."""
    _columns(Path(path), [], tc.load_mapping(path, MAPPING_KEYS))
