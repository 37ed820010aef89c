"""Met-tower sonic anemometer files: delimited text (CSV, Campbell TOA5), one or more heights.

Default column naming (no ``--columns`` file needed; names are case-insensitive, the height
suffix is metres: ``_30``, ``30m``, ``_2.5`` or ``_2p5``)::

    time, u_30, v_30, w_30, T_30, u_45, v_45, w_45, T_45 ...

* ``time``: ISO 8601 (UTC unless the stamp has an offset) or Unix epoch seconds; also
  ``timestamp``, ``datetime``, ``utc``, ``epoch``..., or a ``Date`` + ``Time`` pair.
* ``u_H``, ``v_H``, ``w_H``: meteorological components, m/s: u toward east, v toward north,
  w up.
* ``speed_H`` (or ``ws_H``, ``spd_H``) + ``dir_H`` (or ``wd_H``): horizontal speed (m/s) and
  the direction it blows FROM (deg clockwise from true north), optionally with ``w_H``.
* ``ux_H``, ``uy_H``, ``uz_H`` (Campbell CSAT3 ``Ux``, ``Uy``, ``Uz``): instrument axes,
  right-handed, +x from the block toward the array, +z up; ``bearing`` gives the azimuth of
  +x (deg clockwise from true north; 0 assumed, with a warning, when not given).
* ``T_H`` / ``temp_H`` / ``Ts_H`` (degC), ``rh_H`` (%), ``p_H`` / ``pressure_H`` (hPa; Pa or
  kPa are recognised from the values).
* A file whose columns have no height suffix is one level (its height from ``--height``).

``--columns`` TOML mapping for files named otherwise. The common keys (see
:mod:`windcli.io.truth_common`): ``time``, ``time_format``, ``utc_offset``, ``delimiter``,
``header_line``, ``data_line``, ``missing``; plus ``pressure_unit`` (``hPa``, ``Pa``,
``kPa``) and one ``[[level]]`` table per height::

    time = "TIMESTAMP"
    utc_offset = 0.0          # hours the logger clock is ahead of UTC
    missing = [-9999.0]

    [[level]]
    height = 3.0              # m; required when there are several levels
    x = "Ux"                  # instrument axes (CSAT3): x, y, z + bearing of +x ...
    y = "Uy"
    z = "Uz"
    bearing = 225.0           # deg clockwise from true north
    temperature = "Ts"
    keep = ["diag_csat"]      # other columns carried along as raw_<name>

    [[level]]
    height = 10.0
    speed = "WS_10"           # ... or speed + direction (FROM, deg) [+ w]
    direction = "WD_10"
    # or u = "...", v = "...", w = "..." (u east, v north, w up); bearing then rotates a
    # misaligned frame (its "north" axis points at the bearing)

Streams: ``wind_truth`` is the selected level (``--height``), or the only one, or the
lowest (warned, all listed); the other levels are ``wind_truth_1``, ``wind_truth_2`` ... in
ascending height. Each has ``attrs["height"]`` (m), ``instance``, ``primary``, ``columns``
(role -> file column) and the columns t, wind_n, wind_e, wind_d (when a vertical component
is given), speed (3-D when it is), direction_from (rad), temperature, pressure (Pa),
humidity, and raw_<role> (the file's values, error codes as NaN). Error codes (-99.x,
<= -999, the ``missing`` list), ``NAN`` / empty cells and impossible values become NaN and
are counted in ``meta.info`` (``sentinels``, ``unreadable``, ``out_of_range``).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io import truth_common as tc

NAME = "tower"
DESCRIPTION = "met-tower sonic anemometer CSV / TOA5 (u, v, w or speed, direction per height)"

#: role -> (unit of the raw column, lowest, highest possible value)
ROLES: dict[str, tuple[str, float | None, float | None]] = {
    "u": ("m/s", -100.0, 100.0),
    "v": ("m/s", -100.0, 100.0),
    "w": ("m/s", -100.0, 100.0),
    "x": ("m/s", -100.0, 100.0),
    "y": ("m/s", -100.0, 100.0),
    "z": ("m/s", -100.0, 100.0),
    "speed": ("m/s", 0.0, 100.0),
    "direction": ("deg", -360.0, 360.0),
    "temperature": ("degC", -80.0, 80.0),
    "humidity": ("%", 0.0, 105.0),
    "pressure": ("hPa", None, None),  # range checked in Pa after the unit is known
}

# default column-name stems (lower case) -> role
_STEMS = {
    "u": "u",
    "v": "v",
    "w": "w",
    "ux": "x",
    "uy": "y",
    "uz": "z",
    "speed": "speed",
    "spd": "speed",
    "ws": "speed",
    "wspd": "speed",
    "windspeed": "speed",
    "dir": "direction",
    "wd": "direction",
    "wdir": "direction",
    "direction": "direction",
    "winddir": "direction",
    "t": "temperature",
    "temp": "temperature",
    "temperature": "temperature",
    "ts": "temperature",
    "tsonic": "temperature",
    "rh": "humidity",
    "humidity": "humidity",
    "p": "pressure",
    "pressure": "pressure",
}
_NAME_RE = re.compile(r"(?P<stem>[a-z]+?)(?:_?(?P<h>\d+(?:[.p]\d+)?)m?)?")
_LEVEL_KEYS = set(ROLES) | {"height", "bearing", "keep"}
PRESSURE_UNITS = {"hpa": 100.0, "pa": 1.0, "kpa": 1000.0}


def _parse_name(name: str) -> tuple[str, float | None] | None:
    """(role, height or None) of a default-named column, or None."""
    n = re.sub(r"\s*[\(\[].*?[\)\]]\s*$", "", name.strip()).lower().replace("-", "_")
    if n == "t":
        return None  # a lone 't' is a time column, never a temperature
    m = _NAME_RE.fullmatch(n.replace(" ", "_"))
    if not m:
        return None
    stem = m.group("stem").rstrip("_")
    role = _STEMS.get(stem) or _STEMS.get(stem.replace("_", ""))
    if role is None:
        return None
    h = m.group("h")
    return role, (float(h.replace("p", ".")) if h else None)


def _header(lines: list[str]) -> tuple[list[str], str, int] | None:
    """(column names, delimiter, index of the header line) of a file's first lines."""
    data = [i for i, ln in enumerate(lines) if tc.is_data_line(ln)]
    if not data:
        return None
    h = data[0]
    if tc.is_toa5(lines[h]) and h + 1 < len(lines):
        h += 1
    delim = tc.guess_delimiter(lines[h])
    return tc.split_fields(lines[h], delim), delim, h


# ---------------------------------------------------------------------------------- detect
def detect(path: Path, head: bytes) -> int:
    """60 for a table with a time-like first column and u_H/v_H/speed_H/dir_H or CSAT3
    (Ux, Uy) columns, 40 when the wind columns carry no height, else 0."""
    try:
        lines = tc.split_lines(head.decode("utf-8", errors="replace").replace("\x00", ""))
        if len(head) >= 65536:
            lines = lines[:-1]
        hd = _header(lines[:200])
        if hd is None:
            return 0
        names, delim, h = hd
        if len(names) < 3:
            return 0
        rows = [tc.split_fields(ln, delim) for ln in lines[h + 1 : h + 8] if tc.is_data_line(ln)]
        rows = [r for r in rows if len(r) == len(names)]
        if not rows:
            return 0
        first_is_time = tc.is_time_name(names[0]) or any(tc.ISO_RE.fullmatch(r[0]) for r in rows)
        if not first_is_time:
            return 0
        found: dict[float | None, set[str]] = {}
        for n in names[1:]:
            p = _parse_name(n)
            if p:
                found.setdefault(p[1], set()).add(p[0])
        wind = {
            h_: r
            for h_, r in found.items()
            if {"u", "v"} <= r or {"x", "y"} <= r or {"speed", "direction"} <= r
        }
        if not wind:
            return 0
        if any(h_ is not None for h_ in wind) or any({"x", "y"} <= r for r in wind.values()):
            return 60
        return 40
    except Exception:  # detect must never raise, whatever the bytes
        return 0


# ---------------------------------------------------------------------------------- levels
def _wanted(names: list[str], mapping: dict) -> set[int]:
    """The columns a level may read (roles, ``keep``), to be kept as numbers: those the
    mapping's ``[[level]]`` tables name, else every column named by the default naming.
    Names the file lacks are left for :func:`_levels_from_mapping` to report."""
    raw = mapping.get("level")
    if raw is None:
        return {i for i, n in enumerate(names) if _parse_name(n) is not None}
    low = [n.lower() for n in names]
    wanted: set[int] = set()
    for lv in raw if isinstance(raw, list) else []:
        if not isinstance(lv, dict):
            continue
        keep = lv.get("keep")
        cols = [lv[r] for r in ROLES if r in lv] + (keep if isinstance(keep, list) else [])
        for c in cols:
            if isinstance(c, str) and (c in names or c.lower() in low):
                wanted.add(names.index(c) if c in names else low.index(c.lower()))
    return wanted


def _levels_from_mapping(path: Path, table: tc.Table, mapping: dict) -> list[dict[str, Any]]:
    mpath = mapping["_path"]
    raw = mapping.get("level", [])
    if not isinstance(raw, list) or not all(isinstance(x, dict) for x in raw):
        raise LogError(mpath, "[[level]] must be an array of tables")
    levels = []
    for k, lv in enumerate(raw, start=1):
        bad = set(lv) - _LEVEL_KEYS
        if bad:
            raise LogError(
                mpath,
                f"unknown key(s) {', '.join(sorted(bad))} in [[level]] {k}; allowed: "
                + ", ".join(sorted(_LEVEL_KEYS)),
            )
        roles = {}
        for role in ROLES:
            if role in lv:
                if not isinstance(lv[role], str):
                    raise LogError(mpath, f"[[level]] {k}: {role} must be a column name")
                roles[role] = tc.find_column(path, table.names, lv[role], mapping)
        keep = lv.get("keep", [])
        if not isinstance(keep, list) or not all(isinstance(x, str) for x in keep):
            raise LogError(mpath, f"[[level]] {k}: keep must be a list of column names")
        for key in ("height", "bearing"):
            v = lv.get(key)
            if v is not None and (
                isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
            ):
                raise LogError(mpath, f"[[level]] {k}: {key} must be a number")
        levels.append(
            {
                "height": float(lv["height"]) if "height" in lv else None,
                "roles": roles,
                "bearing": float(lv["bearing"]) if "bearing" in lv else None,
                "keep": [tc.find_column(path, table.names, c, mapping) for c in keep],
                "label": f"[[level]] {k}",
            }
        )
    if not levels:
        raise LogError(mpath, "the column mapping has no [[level]] table naming wind columns")
    return levels


def _levels_from_names(flight: Flight, table: tc.Table, exclude: list[int]) -> list[dict]:
    by_h: dict[float | None, dict[str, int]] = {}
    ignored = []
    for i, name in enumerate(table.names):
        if i in exclude:
            continue
        p = _parse_name(name)
        if p is None:
            ignored.append(name)
            continue
        role, h = p
        roles = by_h.setdefault(h, {})
        if role in roles:
            flight.warn(f"column {name!r} ignored: {role} at this height is already read")
            continue
        roles[role] = i
    if ignored:
        flight.meta.info["ignored_columns"] = ignored
    return [
        {"height": h, "roles": r, "bearing": None, "keep": [], "label": "default naming"}
        for h, r in by_h.items()
    ]


def _check_level(path: Path, lv: dict, names: list[str]) -> str | None:
    """The level's frame ('met', 'instrument', 'speed_direction'), or None if it has no wind."""
    r = lv["roles"]
    if {"u", "v"} <= set(r):
        frame = "met"
    elif {"x", "y"} <= set(r):
        frame = "instrument"
    elif {"speed", "direction"} <= set(r):
        frame = "speed_direction"
    else:
        return None
    mixed = {"met": "xyz", "instrument": "uvw", "speed_direction": "uvxy"}[frame]
    extra = [names[r[k]] for k in mixed if k in r and not (frame == "speed_direction" and k == "w")]
    if extra and lv["label"] != "default naming":
        raise LogError(
            path,
            f"{lv['label']}: mixes frames ({', '.join(extra)}); give u/v/w, x/y/z or "
            "speed/direction for one level",
        )
    return frame


# ---------------------------------------------------------------------------------- read
def read(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    height: float | None = None,
    columns: str | Path | None = None,
    bearing: float | None = None,
    rate: float | None = None,
    time_offset: float | None = None,
) -> Flight:
    """Read a tower sonic anemometer file.

    Parameters
    ----------
    path
        CSV (``,`` ``;`` tab or blank separated) or Campbell TOA5 file.
    progress
        Called with the fraction done (0..1).
    height
        The level (m) to make ``wind_truth``; the others become ``wind_truth_1``...
    columns
        TOML column mapping (see the module docstring).
    bearing
        Deg clockwise from true north of the instrument +x axis (CSAT3 ``Ux``), for levels
        whose mapping gives none.
    rate
        Sample rate (Hz) for a file without a time column.
    time_offset
        Seconds added to the file's time stamps (a known clock offset).
    """
    path = Path(path)
    for name, v in (("height", height), ("bearing", bearing), ("time_offset", time_offset)):
        if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
            raise LogError(path, f"{name} must be a finite number, not {v!r}")
    mapping = tc.load_mapping(columns, {"level": (list,), "pressure_unit": (str,)})
    punit = mapping.get("pressure_unit")
    if punit is not None and punit.lower() not in PRESSURE_UNITS:
        raise LogError(mapping["_path"], "pressure_unit must be hPa, Pa or kPa")

    # the file is read a chunk at a time into the numbers of the columns a level may use
    table = tc.read_columns(
        path,
        mapping,
        lambda names: _wanted(names, mapping),
        None if progress is None else (lambda x: progress(0.8 * x)),
    )
    flight = Flight()
    info = flight.meta.info
    info["instrument"] = "tower sonic anemometer"
    info["delimiter"] = table.delimiter
    if tc.is_toa5(table.first_line):
        info["toa5"] = tc.split_fields(table.first_line, table.delimiter)
    if table.skipped:
        flight.meta.skipped_records += table.skipped
        flight.warn(f"{table.skipped} lines skipped (not {len(table.names)} fields as the header)")
    if len(table) == 0:
        raise LogError(path, "has a header but no complete data line")

    tidx = tc.time_indices(path, table.names, mapping)
    if table.times is None and rate is None:
        raise LogError(
            path,
            'has no time column; name it with time = "<column>" in a --columns TOML file '
            "(or give --rate for a file without time stamps)",
        )
    if tidx:
        info["time_column"] = " + ".join(table.names[i] for i in tidx)

    if mapping.get("level") is not None:
        levels = _levels_from_mapping(path, table, mapping)
        info["columns_file"] = Path(mapping["_path"]).name
    else:
        levels = _levels_from_names(flight, table, tidx)
    wind_levels = []
    for lv in levels:
        frame = _check_level(path, lv, table.names)
        if frame is None:
            have = ", ".join(table.names[i] for i in lv["roles"].values()) or "no columns"
            at = f"{lv['height']:g} m" if lv["height"] is not None else "no height"
            if lv["label"] != "default naming":
                raise LogError(
                    path,
                    f"{lv['label']} ({at}) has no wind: give u and v, x and y, or speed and "
                    f"direction (it has {have})",
                )
            flight.warn(f"columns {have} ({at}) ignored: no wind components at that height")
            continue
        lv["frame"] = frame
        wind_levels.append(lv)
    if not wind_levels:
        raise LogError(
            path,
            "has no wind columns: name them u_30, v_30, w_30 (or speed_30, dir_30, or "
            "Ux, Uy, Uz), or map them in a --columns TOML file",
        )
    levels = _select(path, flight, wind_levels, height)

    t = tc.time_base(
        flight,
        path,
        len(table),
        stamps=None,
        times=table.times,
        mapping=mapping,
        rate=rate,
        time_offset=time_offset,
        row_index=table.row_index,
    )
    tally = tc.Tally(mapping.get("missing", []))
    # a column's numbers leave the table at their last use: never held both as read and
    # as cleaned (the memory of a large file)
    uses = Counter(i for _, lv in levels for i in (*lv["roles"].values(), *lv["keep"]))
    for name, lv in levels:
        cols, units = _level_columns(flight, table, lv, tally, bearing, punit, uses)
        attrs = {
            "height": lv["height"],
            "instance": lv["instance"],
            "primary": lv["instance"] == 0,
            "source": "tower file",
            "frame": lv["frame"],
            "columns": {role: table.names[i] for role, i in lv["roles"].items()},
        }
        if lv.get("bearing_used") is not None:
            attrs["bearing"] = lv["bearing_used"]
        flight.add_columns(name, {"t": t, **cols}, units, attrs)
    tally.report(flight)
    if "wind_truth" not in flight:
        raise LogError(path, "has no row with a readable time")
    if progress is not None:
        progress(1.0)
    return flight


def _select(path: Path, flight: Flight, levels: list[dict], height: float | None):
    """[(stream name, level)]: the chosen level as wind_truth, the others _1, _2... by height."""
    info = flight.meta.info
    named = [lv for lv in levels if lv["height"] is not None]
    if len(levels) > 1 and len(named) != len(levels):
        raise LogError(
            path,
            "has several wind levels but not all have a height; give each [[level]] a height "
            "in the --columns TOML file",
        )
    hs = sorted(lv["height"] for lv in named)
    dup = {h for h in hs if hs.count(h) > 1}
    if dup:
        raise LogError(path, f"has two wind levels at {min(dup):g} m")
    levels = sorted(levels, key=lambda lv: lv["height"] if lv["height"] is not None else 0.0)
    heights = ", ".join(f"{h:g}" for h in hs)
    if height is not None:
        if len(levels) == 1 and levels[0]["height"] is None:
            levels[0]["height"] = float(height)
            info["height_source"] = "--height (the file's columns name no height)"
            chosen = levels[0]
        else:
            match = [lv for lv in levels if abs(lv["height"] - height) <= 0.005]
            if not match:
                raise LogError(path, f"has no level at {height:g} m; its heights (m): {heights}")
            chosen = match[0]
    else:
        chosen = levels[0]
        if len(levels) > 1:
            flight.warn(
                f"several heights ({heights} m) and no --height: wind_truth is the lowest, "
                f"{chosen['height']:g} m; the others are wind_truth_1 ..."
            )
    out = [("wind_truth", chosen)]
    chosen["instance"] = 0
    k = 0
    for lv in levels:
        if lv is not chosen:
            k += 1
            lv["instance"] = k
            out.append((f"wind_truth_{k}", lv))
    info["height"] = chosen["height"]
    info["heights"] = hs if hs else [chosen["height"]]
    info["levels"] = {name: lv["height"] for name, lv in out}
    return out


def _level_columns(flight, table, lv, tally, bearing, punit, uses):
    """Wind columns and units of one level (``uses``: how many more times each column of
    the table is read; at 0 it is dropped from the table)."""
    names = table.names
    r = lv["roles"]
    suffix = f"@{lv['height']:g}m" if lv["height"] is not None else ""
    raw: dict[str, np.ndarray] = {}
    for role, i in r.items():
        x, nbad = _take(table, i, uses)
        tally.count_unreadable(names[i], nbad)
        unit, lo, hi = ROLES[role]
        raw[role] = tally.clean(names[i], x, lo, hi)
    psi = lv["bearing"] if lv["bearing"] is not None else bearing
    frame = lv["frame"]
    if frame == "met":
        n, e = raw["v"], raw["u"]
        d = -raw["w"] if "w" in raw else None
    elif frame == "instrument":
        # right-handed, z up: y is 90 deg anticlockwise of x, so "east of x" is -y
        n, e = raw["x"], -raw["y"]
        d = -raw["z"] if "z" in raw else None
        if psi is None:
            flight.warn(
                f"instrument-axis wind{suffix} ({names[r['x']]}, {names[r['y']]}) read with "
                "bearing 0 (+x toward true north); give the boom bearing"
            )
    else:
        dr = np.radians(raw["direction"])
        n, e = -raw["speed"] * np.cos(dr), -raw["speed"] * np.sin(dr)
        d = -raw["w"] if "w" in raw else None
    lv["bearing_used"] = float(psi) if psi is not None else (0.0 if frame == "instrument" else None)
    if psi:
        n, e = tc.rotate(n, e, float(psi))
    cols = tc.wind_columns(n, e, d)
    units: dict[str, str] = {}
    if "temperature" in raw:
        cols["temperature"] = raw["temperature"]
    if "pressure" in raw:
        p = raw["pressure"]
        unit = punit.lower() if punit else _guess_pressure_unit(p)
        pa = p * PRESSURE_UNITS[unit]
        with np.errstate(invalid="ignore"):
            bad = (pa < 20000.0) | (pa > 110000.0)
        if bad.any():
            key = names[r["pressure"]]
            tally.out_of_range[key] = tally.out_of_range.get(key, 0) + int(bad.sum())
            pa[bad] = np.nan
            p = p.copy()
            p[bad] = np.nan
        cols["pressure"] = pa
        raw["pressure"] = p
        units["raw_pressure"] = {"hpa": "hPa", "pa": "Pa", "kpa": "kPa"}[unit]
    if "humidity" in raw:
        cols["humidity"] = raw["humidity"]
    for role in ("u", "v", "w", "x", "y", "z", "speed", "direction", "pressure"):
        if role in raw:
            cols[f"raw_{role}"] = raw[role]
            units.setdefault(f"raw_{role}", ROLES[role][0])
    for i in lv["keep"]:
        key = "raw_" + re.sub(r"\W", "_", names[i].lower())
        if key in cols:
            continue
        x, nbad = _take(table, i, uses)
        tally.count_unreadable(names[i], nbad)
        cols[key] = tally.clean(names[i], x)
        units[key] = table.units[i] if table.units else ""
    return cols, units


def _take(table: tc.Table, i: int, uses: Counter) -> tuple[np.ndarray, int]:
    """Column ``i`` as float64 and its number of unreadable cells (:func:`tc.to_float`),
    dropped from the table after its last use."""
    x = tc.to_float(table.cells[i])
    uses[i] -= 1
    if uses[i] <= 0:
        table.cells[i] = None
    return x


def _guess_pressure_unit(p: np.ndarray) -> str:
    fin = p[np.isfinite(p)]
    med = float(np.median(fin)) if len(fin) else 1000.0
    return "pa" if med > 2000.0 else "kpa" if med < 200.0 else "hpa"
