"""A met-tower sonic CSV writer, in the default naming :mod:`windcli.io.tower` reads.

One header line and one row per sample::

    time,u_30,v_30,w_30,T_30,u_45,v_45,w_45,T_45
    2026-06-15T10:00:00.000Z,3.464,2.000,-0.500,15.20,...

``time`` is ISO 8601 UTC with milliseconds; per height H (metres, ``30`` or ``2.5``):
``u_H`` toward east, ``v_H`` toward north, ``w_H`` up (m/s, the meteorological components of
the blowing-to wind: u = wind_e, v = wind_n, w = -wind_d) and optionally ``T_H`` (degC).
Missing values (NaN) are written ``NAN``, as Campbell loggers do; the reader reads them back
as NaN and counts them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from windcli.atomic import atomic_write
from windcli.sim.writers.trisonica import iso_stamps


def height_label(h: float) -> str:
    """Column suffix of a height in metres: ``30`` for 30.0, ``2.5`` for 2.5."""
    h = float(h)
    if not (np.isfinite(h) and h >= 0):
        raise ValueError(f"tower height must be a finite number of metres >= 0, not {h!r}")
    return f"{h:g}" if "e" not in f"{h:g}" else f"{h:.3f}".rstrip("0").rstrip(".")


def _fmt(x: np.ndarray, decimals: int) -> list[str]:
    f = f"%.{decimals}f"
    return ["NAN" if not np.isfinite(v) else f % v for v in x.tolist()]


def write_tower(
    path: str | os.PathLike,
    utc_times,
    levels: Mapping[float, tuple],
    temperature=None,
    decimals: int = 3,
) -> Path:
    """Write a tower sonic CSV (one or more heights), atomically.

    Parameters
    ----------
    path
        The CSV file to write.
    utc_times
        Unix seconds (UTC) of each row, typically 10 Hz.
    levels
        Height (m) -> ``(wind_n, wind_e, wind_d)``: the blowing-to NED wind (m/s) at that
        height; ``wind_d`` may be None (no ``w_H`` column).
    temperature
        None, one array (the same sonic temperature at every height) or a mapping height ->
        array, degC.
    decimals
        Decimals of the wind columns (3: mm/s, the resolution a sonic reports); T keeps 2.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    t = np.atleast_1d(np.asarray(utc_times, dtype=np.float64))
    n = len(t)
    if not levels:
        raise ValueError("write_tower needs at least one height in levels")
    labels = {h: height_label(h) for h in levels}
    if len(set(labels.values())) != len(labels):
        raise ValueError(f"two heights give the same column name: {sorted(labels)}")
    names = ["time"]
    cols: list[list[str]] = [iso_stamps(t)]
    for h in sorted(levels, key=float):
        comp = levels[h]
        if len(comp) != 3:
            raise ValueError(f"levels[{h}] must be (wind_n, wind_e, wind_d)")
        wn, we, wd = comp
        lab = labels[h]
        parts = [("u", we, 1.0), ("v", wn, 1.0)]
        if wd is not None:
            parts.append(("w", wd, -1.0))  # w is up, wind_d down
        for stem, x, sign in parts:
            x = sign * np.broadcast_to(np.asarray(x, dtype=np.float64), (n,))
            names.append(f"{stem}_{lab}")
            cols.append(_fmt(x, decimals))
        temp = temperature.get(h) if isinstance(temperature, Mapping) else temperature
        if temp is not None:
            names.append(f"T_{lab}")
            cols.append(_fmt(np.broadcast_to(np.asarray(temp, dtype=np.float64), (n,)), 2))
    lines = [",".join(names)] + [",".join(row) for row in zip(*cols, strict=True)]
    return atomic_write(path, "\n".join(lines) + "\n")
