"""A TriSonica Mini serial-capture writer: tagged lines, as a logger PC records them.

Each record is one line of tag/value pairs (FORMATS.md section 3), the tag followed by two
spaces before a positive value and one space before a minus sign, optionally preceded by the
host's time stamp (ISO 8601 with milliseconds and ``Z``, or epoch seconds)::

    2026-06-15T10:00:02.800Z S  05.74 S2  05.73 D  251 DV -003 U -01.83 V -05.43 W -00.30 T  21.00

Tags written: ``S`` (3-D speed), ``S2`` (horizontal speed), ``D`` (horizontal direction the
air comes FROM, degrees relative to the N mark, as the instrument computes it from its own U
and V in the chosen ``orientuv`` setting, so that :mod:`windcli.io.trisonica` infers the same
setting from it), ``DV`` (vertical direction, atan2(W, S2) in degrees), ``U``, ``V``, ``W``
(m/s, W up) and, when given, ``T`` (degC), ``H`` (%), ``P`` (hPa).

:func:`uvw_from_ned` goes from windcli's NED blowing-to wind to the instrument's U, V, W for
each ``orientuv`` setting: the exact inverse of the reader's
:func:`windcli.io.trisonica.instrument_components` followed by the rotation by the N mark's
bearing. For an anemometer riding on the vehicle, pass the air velocity relative to the
instrument in its own axes (x toward the N mark, y 90 deg clockwise from it, z down) with
bearing 0: the reader's ``on_vehicle`` mode gives exactly those back as air_x, air_y, air_z.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from windcli.atomic import atomic_write
from windcli.geometry import direction_from
from windcli.io.trisonica import ORIENTUV, instrument_components

#: the instrument's error value of each tag (real captures: -99.53, -99.51, -99.40 ...)
ERROR_VALUES = {"S": "53", "S2": "51", "U": "40", "V": "41", "W": "63", "T": "44"}
#: tags set to their error value in an error record (as in the real SENTINEL line, H and P
#: keep their readings and D, DV read 000)
ERROR_TAGS = ("S", "S2", "U", "V", "W", "T")


def uvw_from_ned(wind_n, wind_e, wind_d, orientuv: str = "otsm", bearing: float = 0.0):
    """NED blowing-to wind (m/s) -> the instrument's U, V, W tags (m/s, W up).

    Parameters
    ----------
    wind_n, wind_e, wind_d
        Velocity of the air mass, north / east / down (m/s).
    orientuv
        The instrument's ``orientuv`` setting: ``otsm`` (+U from north, +V from east),
        ``std`` (+U from west, +V from south) or ``ati`` (+U from north, +V from west),
        with "north" the N mark.
    bearing
        Bearing of the N mark, degrees clockwise from true north.

    Returns
    -------
    u, v, w : numpy.ndarray
        Inverse of the reader (FORMATS.md section 3): with psi the bearing, the "to"
        components along the N mark and 90 deg clockwise from it are
        n = wN cos psi + wE sin psi, e = -wN sin psi + wE cos psi; then otsm U = -n, V = -e;
        std U = e, V = n; ati U = -n, V = e; and W = -wD.
    """
    if orientuv not in ORIENTUV:
        raise ValueError(f"orientuv must be one of {', '.join(ORIENTUV)}, not {orientuv!r}")
    wn = np.asarray(wind_n, dtype=np.float64)
    we = np.asarray(wind_e, dtype=np.float64)
    psi = math.radians(bearing)
    c, s = math.cos(psi), math.sin(psi)
    n, e = wn * c + we * s, -wn * s + we * c
    w = -np.asarray(wind_d, dtype=np.float64)
    if orientuv == "otsm":
        return -n, -e, w
    if orientuv == "std":
        return e, n, w
    return -n, e, w  # ati


def _field(tag: str, x: np.ndarray, int_digits: int, decimals: int) -> list[str]:
    """``TAG  05.74`` / ``TAG -01.83``: two spaces before a positive value, one before a minus.

    The sign comes from the value before rounding, as the instrument writes ``V -00.00``.
    """
    width = int_digits + (decimals + 1 if decimals else 0)
    fmt = f"%0{width}.{decimals}f"
    return [
        f"{tag} {'-' if v < 0 else ' '}{fmt % abs(v)}" for v in np.asarray(x, np.float64).tolist()
    ]


def _error_field(tag: str, decimals: int) -> str:
    # truncated, never rounded: -99.53 at 0 decimals must stay -99, not become -100
    frac = ERROR_VALUES.get(tag, "50")[:decimals]
    return f"{tag} -99" + (f".{frac}" if decimals else "")


def iso_stamps(utc_times) -> list[str]:
    """Unix seconds -> ISO 8601 UTC stamps with milliseconds and ``Z`` (vectorised)."""
    ms = np.round(np.asarray(utc_times, dtype=np.float64) * 1000.0).astype(np.int64)
    text = np.datetime_as_string(ms.astype("datetime64[ms]"), unit="ms")
    return [s + "Z" for s in text.tolist()]


def write_trisonica(
    path: str | os.PathLike,
    utc_times,
    u,
    v,
    w,
    temperature=None,
    humidity=None,
    pressure_hpa=None,
    orientuv: str = "otsm",
    stamps: str | None = "iso",
    decimals: int = 2,
    errors: Sequence[int] | np.ndarray | None = None,
    delimiter: str = " ",
) -> Path:
    """Write a TriSonica Mini serial capture (one tagged line per record), atomically.

    Parameters
    ----------
    path
        The text file to write.
    utc_times
        Host clock of each record, Unix seconds (UTC as the host believes it: add the host
        clock's offset from GPS time here). Ignored, and may be None, when ``stamps`` is None.
    u, v, w
        The instrument's U, V, W components (m/s, W up) in its ``orientuv`` setting; from a
        NED wind use :func:`uvw_from_ned`. Non-finite values make an error record.
    temperature, humidity, pressure_hpa
        Optional ``T`` (degC), ``H`` (%) and ``P`` (hPa) columns (scalars are broadcast).
    orientuv
        The setting the components are in; it decides ``D`` (direction FROM, deg relative to
        the N mark), which is how the reader recognises the setting.
    stamps
        ``"iso"`` (``2026-06-15T10:00:02.800Z``), ``"epoch"`` (``1781517602.800``) or None
        (no host stamps: the reader then needs the rate).
    decimals
        Decimals of S, S2, U, V, W, T and H (the instrument's resolution, 0.01 m/s by
        default); P keeps 2.
    errors
        Indices of records written with the instrument's -99.xx error values in S, S2, U,
        V, W and T (D and DV read 000; H and P keep their readings, as in real captures).
    delimiter
        ``" "`` (the manual's form) or ``","`` (the comma firmware: ``S  05.2,D  112,...``).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if orientuv not in ORIENTUV:
        raise ValueError(f"orientuv must be one of {', '.join(ORIENTUV)}, not {orientuv!r}")
    if stamps not in ("iso", "epoch", None):
        raise ValueError(f"stamps must be 'iso', 'epoch' or None, not {stamps!r}")
    if delimiter not in (" ", ","):
        raise ValueError("delimiter must be ' ' or ','")
    u = np.atleast_1d(np.asarray(u, dtype=np.float64))
    v = np.atleast_1d(np.asarray(v, dtype=np.float64))
    w = np.atleast_1d(np.asarray(w, dtype=np.float64))
    n = len(u)
    if len(v) != n or len(w) != n:
        raise ValueError("u, v and w must have the same length")
    bad = ~(np.isfinite(u) & np.isfinite(v) & np.isfinite(w))
    if errors is not None:
        idx = np.asarray(errors, dtype=np.int64).ravel()
        if idx.size and (idx.min() < -n or idx.max() >= n):
            raise ValueError(f"errors: record index out of range for {n} records")
        bad[idx] = True
    # placeholders where the record is an error: the values are replaced below
    uu, vv, ww = (np.where(bad, 0.0, x) for x in (u, v, w))
    s2 = np.hypot(uu, vv)
    s3 = np.sqrt(s2 * s2 + ww * ww)
    nn, ee = instrument_components(uu, vv, orientuv)
    d = np.round(np.degrees(direction_from(nn, ee))) % 360.0
    dv = np.round(np.degrees(np.arctan2(ww, s2)))

    cols: list[list[str]] = [
        _field("S", s3, 2, decimals),
        _field("S2", s2, 2, decimals),
        _field("D", d, 3, 0),
        _field("DV", dv, 3, 0),
        _field("U", uu, 2, decimals),
        _field("V", vv, 2, decimals),
        _field("W", ww, 2, decimals),
    ]
    tags = ["S", "S2", "D", "DV", "U", "V", "W"]
    for tag, x, digits, dec in (
        ("T", temperature, 2, decimals),
        ("H", humidity, 2, decimals),
        ("P", pressure_hpa, 4, 2),
    ):
        if x is not None:
            cols.append(_field(tag, np.broadcast_to(np.asarray(x, np.float64), (n,)), digits, dec))
            tags.append(tag)
    for j in np.flatnonzero(bad).tolist():
        for k, tag in enumerate(tags):
            if tag in ERROR_TAGS:
                cols[k][j] = _error_field(tag, decimals)
            elif tag in ("D", "DV"):
                cols[k][j] = f"{tag}  000"
    sep = " " if delimiter == " " else ","
    records = [sep.join(parts) for parts in zip(*cols, strict=True)]
    if stamps is not None:
        t = np.atleast_1d(np.asarray(utc_times, dtype=np.float64))
        if len(t) != n:
            raise ValueError("utc_times must have one time per record")
        if stamps == "iso":
            st = iso_stamps(t)
        else:
            st = [f"{x:.3f}" for x in t.tolist()]
        records = [f"{a} {b}" for a, b in zip(st, records, strict=True)]
    return atomic_write(path, "\n".join(records) + ("\n" if records else ""))
