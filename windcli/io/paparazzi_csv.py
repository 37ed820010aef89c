"""Paparazzi log-plotter CSV export (``sw/logalizer/export.ml``).

Layout, as the exporter writes it: a header ``Time<TAB>UTC[<TAB>GPS_lat(deg)<TAB>GPS_long(deg)]``
followed by one ``MESSAGE:field`` column per exported field (a unit may follow in parentheses,
``GPS:alt(mm)``); then one row per export time, every period (e.g. 50 ms) or at each instance
of a chosen message, holding the last value received of every field. ``Time`` is the ``.data``
time (s since the server start, ``%.3f``); ``UTC`` is ``HH:MM:SS.sss`` of the ground-station
clock; rows are only written once every field has a value. The separator may also be ``;`` or
``,`` (an export option).

Reading: each message's columns are turned back into samples with the mapping of
:mod:`windcli.io.paparazzi` (same streams, same scalings; units are those of the telemetry
message, from the bundled ``messages.xml`` unless the header or the ``definitions`` option
says otherwise). A held value is not a new measurement, so a message's samples are the rows
where at least one of its fields **changes** (compared with its last readable row). Hence:

* a sample's ``t`` is the first export row showing it: up to one export period after the
  message really arrived;
* two messages within one export period are one sample (the later one);
* consecutive identical messages (a sensor reading exactly the same) collapse into one.

The exporter's own ``GPS_lat(deg)``/``GPS_long(deg)`` columns, computed from the GPS message,
are that message's position when its UTM fields were not exported. A GPS message exported
without ``alt`` or ``mode`` keeps its velocity; its height comes from the climb or the
barometer (:func:`windcli.io.paparazzi.gps_height`, which says which in a warning).
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io.paparazzi import (
    BUNDLED_LABEL,
    FieldDef,
    MessageData,
    MessageDef,
    build_streams,
    bundled_definitions,
    check_file_date,
    definitions_from_file,
    file_name_time,
    gps_height,
    gps_utc_epoch,
    guess_vehicle_type,
)

NAME = "paparazzi-csv"
DESCRIPTION = (
    "Paparazzi log-plotter CSV export: Time, UTC and MESSAGE:field columns, one row per "
    "export time with values held"
)

_COL_RE = re.compile(
    r"\s*([A-Za-z_][A-Za-z0-9_]*):([A-Za-z_][A-Za-z0-9_]*)\s*(?:\(([^)]*)\))?\s*\Z"
)
_SEPS = ("\t", ";", ",")


def _header(head: bytes) -> tuple[str, list[str]] | None:
    """The separator and column names when the first line is a log-plotter header."""
    line = head.split(b"\n", 1)[0].decode("latin-1").strip("\r\ufeff")
    line = line.removeprefix("\xef\xbb\xbf")
    for sep in _SEPS:
        cols = line.split(sep)
        if len(cols) >= 2 and cols[0].strip() == "Time":
            if any(_COL_RE.match(c) for c in cols[1:]):
                return sep, [c.strip() for c in cols]
    return None


def detect(path: Path, head: bytes) -> int:
    """85 for a tab-separated ``Time ... MESSAGE:field`` header (80 with ``;`` or ``,``)."""
    try:
        h = _header(head)
    except Exception:  # detect must never raise, whatever the bytes
        return 0
    if h is None:
        return 0
    return 85 if h[0] == "\t" else 80


def _utc_seconds(col) -> np.ndarray:
    """``HH:MM:SS.sss`` (seconds not always zero-padded) -> seconds of the day; NaN if not."""
    import pandas as pd

    parts = col.astype(str).str.split(":", expand=True)
    if parts.shape[1] != 3:
        return np.full(len(col), np.nan)
    h, m, s = (pd.to_numeric(parts[i], errors="coerce").to_numpy(float) for i in range(3))
    ok = (h >= 0) & (h < 24) & (m >= 0) & (m < 60) & (s >= 0) & (s < 61)
    return np.where(ok, h * 3600 + m * 60 + s, np.nan)


def read(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    definitions: str | Path | None = None,
) -> Flight:
    """Read a log-plotter CSV export.

    Parameters
    ----------
    path
        The CSV file.
    progress
        None or a callable taking the fraction done (0..1).
    definitions
        A ``messages.xml`` or ``.log`` giving the field units (e.g. the ``.log`` of an old
        flight whose GPS ``alt`` was in cm); the bundled ``messages.xml`` by default.

    Returns
    -------
    Flight
        The streams of :func:`windcli.io.paparazzi.build_streams`, one sample per value
        change; ``t`` = the export's ``Time`` (s since the server start).

    Raises
    ------
    LogError
        Not a log-plotter header, no data row, or no column windcli can map.
    """
    path = Path(path)
    return _read(path, progress, definitions)


def _read(path: Path, progress, definitions) -> Flight:
    import pandas as pd

    try:
        raw = path.read_bytes()
    except OSError as e:
        raise LogError(path, f"cannot be read: {e.strerror or e}") from None
    hdr = _header(raw[:65536])
    if hdr is None:
        raise LogError(
            path, "is not a Paparazzi log-plotter export (no 'Time<TAB>...MESSAGE:field' header)"
        )
    sep, names = hdr
    body = raw.split(b"\n", 1)[1] if b"\n" in raw else b""
    if b"\r" in body:
        body = body.replace(b"\r\n", b"\n")
    n_lines = sum(1 for ln in body.split(b"\n") if ln.strip())
    if n_lines == 0:
        raise LogError(path, "has a header but no data rows")
    flight = Flight()
    if definitions is not None:
        defs = definitions_from_file(definitions)
        flight.meta.info["definitions"] = f"definitions option: {Path(definitions).name}"
    else:
        defs = bundled_definitions()
        flight.meta.info["definitions"] = BUNDLED_LABEL

    # unique labels for pandas; the header's own names are kept in `names`
    labels = [f"c{i}" for i in range(len(names))]
    try:
        df = pd.read_csv(
            io.BytesIO(body),
            sep=sep,
            header=None,
            names=labels,
            low_memory=False,
            quoting=csv.QUOTE_NONE,
            on_bad_lines="skip",
            engine="c",
            encoding="latin-1",
            skip_blank_lines=True,
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as e:
        raise LogError(path, f"cannot be parsed as a {sep!r}-separated table: {e}") from None
    if progress is not None:
        progress(0.5)
    n_dropped = n_lines - len(df)

    def numeric(label) -> np.ndarray:
        col = df[label]
        if col.dtype.kind in "fiub":
            return col.to_numpy(dtype=np.float64)
        return pd.to_numeric(col, errors="coerce").to_numpy(dtype=np.float64)

    t = numeric("c0")
    good_t = np.isfinite(t)
    n_dropped += int((~good_t).sum())

    # group the MESSAGE:field columns
    groups: dict[str, list[tuple[str, str, str | None]]] = {}
    others = []
    for label, name in zip(labels[1:], names[1:], strict=True):
        m = _COL_RE.match(name)
        if m:
            groups.setdefault(m[1], []).append((m[2], label, m[3]))
        elif name not in ("UTC", "GPS_lat(deg)", "GPS_long(deg)"):
            others.append(name)
    if others:
        flight.meta.info["ignored_columns"] = others
    geo = "GPS_lat(deg)" in names and "GPS_long(deg)" in names
    gps_fields = {f for f, _, _ in groups.get("GPS", ())}
    if geo and gps_fields and not {"utm_east", "utm_north", "utm_zone"} <= gps_fields:
        # the exporter computes these two columns from the GPS message's position: they are
        # that message's lat/lon when its UTM fields were not exported
        for fname, col in (("lat", "GPS_lat(deg)"), ("lon", "GPS_long(deg)")):
            groups["GPS"].append((fname, labels[names.index(col)], "deg"))

    msgs: dict[str, MessageData] = {}
    csv_defs: dict[str, MessageDef] = dict(defs)
    n_bad_rows = np.zeros(len(df), dtype=bool)
    samples: dict[str, int] = {}
    for msg, fields in groups.items():
        base = defs.get(msg)
        fdefs = []
        values: dict[str, Any] = {}
        keys = []  # numeric views used for change detection
        for fname, label, unit in fields:
            bf = base.field(fname) if base is not None else None
            ftype = bf.type if bf is not None else "float"
            fdefs.append(FieldDef(fname, ftype, unit if unit else (bf.unit if bf else None)))
            if bf is not None and bf.is_text:
                codes, uniq = pd.factorize(df[label])
                values[fname] = np.asarray(uniq, dtype=object)[np.maximum(codes, 0)]
                keys.append(np.where(codes >= 0, codes, np.nan))
            elif bf is not None and bf.is_array:
                parts = df[label].astype(str).str.split(",", expand=True)
                arr = np.column_stack(
                    [pd.to_numeric(parts[c], errors="coerce").to_numpy(float) for c in parts]
                )
                values[fname] = arr
                keys.extend(arr[:, j] for j in range(arr.shape[1]))
            else:
                v = numeric(label)
                values[fname] = v
                keys.append(v)
        csv_defs[msg] = MessageDef(msg, base.msg_class if base else "telemetry", tuple(fdefs))
        key = np.column_stack(keys) if keys else np.zeros((len(df), 0))
        readable = np.isfinite(key).all(axis=1)
        n_bad_rows |= good_t & ~readable
        idx = np.flatnonzero(readable & good_t)
        kv = key[idx]
        change = np.ones(len(idx), dtype=bool)
        if len(idx) > 1:
            change[1:] = np.any(kv[1:] != kv[:-1], axis=1)
        rows = idx[change]
        samples[msg] = len(rows)
        out: dict[str, Any] = {}
        for fname, v in values.items():
            if isinstance(v, np.ndarray) and v.dtype == object:
                out[fname] = list(v[rows])
            else:
                out[fname] = v[rows]
        msgs[msg] = MessageData(t[rows], out)
    if not groups:
        raise LogError(path, "has no MESSAGE:field column")
    if progress is not None:
        progress(0.8)

    n_bad = int(n_bad_rows.sum())
    if n_dropped:
        flight.warn(f"skipped {n_dropped} rows with a bad time or a wrong number of columns")
    if n_bad:
        flight.warn(f"{n_bad} rows had missing or non-numeric values (those cells were ignored)")
    flight.meta.skipped_records += n_dropped + n_bad

    used = build_streams(flight, msgs, csv_defs)
    if "gps" not in flight.streams and geo:
        _geo_stream(flight, df, labels, names, t, good_t)
    period = np.diff(t[good_t])
    flight.meta.info["export_period_s"] = float(np.median(period)) if len(period) else None
    flight.meta.info["message_samples"] = samples
    flight.meta.info["unmapped_messages"] = {m: n for m, n in samples.items() if m not in used}
    guess_vehicle_type(flight, groups, "an export names no airframe")
    note = (
        "log-plotter export: one sample per change of the message's values; t is the first "
        "export row showing it (up to one export period late)"
    )
    for s in flight.streams.values():
        s.attrs["sampling"] = note

    epoch = gps_utc_epoch(msgs)
    if epoch is not None:
        flight.meta.utc_epoch = epoch
        flight.meta.info["utc_epoch_source"] = "GPS week and time of week"
    elif "UTC" in names:
        sod = _utc_seconds(df[labels[names.index("UTC")]])
        ok = np.isfinite(sod) & good_t
        if ok.any():
            off = float(np.median(np.mod(sod[ok] - t[ok], 86400.0)))
            flight.meta.info["utc_time_of_day_at_t0_s"] = off
            named = file_name_time(path)
            if named is not None:
                # the exporter wrote UTC from the file name's (local) date: the UTC day is
                # within one day of it
                day0 = np.floor(named / 86400.0) * 86400.0
                cands = [day0 + k * 86400.0 + off for k in (-1, 0, 1)]
                flight.meta.utc_epoch = float(min(cands, key=lambda c: abs(c - named)))
                flight.meta.info["utc_epoch_source"] = "UTC column and the file name's date"
    check_file_date(flight, path)
    if not flight.streams:
        have = ", ".join(sorted(groups)[:12])
        raise LogError(path, f"has no column windcli can turn into a stream (messages: {have})")
    if progress is not None:
        progress(1.0)
    return flight


def _geo_stream(flight, df, labels, names, t, good_t) -> None:
    """lat/lon from the exporter's own GPS_lat/GPS_long columns (when no GPS message is)."""
    import pandas as pd

    lat = pd.to_numeric(df[labels[names.index("GPS_lat(deg)")]], errors="coerce").to_numpy(float)
    lon = pd.to_numeric(df[labels[names.index("GPS_long(deg)")]], errors="coerce").to_numpy(float)
    ok = good_t & np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    idx = np.flatnonzero(ok)
    change = np.ones(len(idx), dtype=bool)
    if len(idx) > 1:
        change[1:] = (lat[idx[1:]] != lat[idx[:-1]]) | (lon[idx[1:]] != lon[idx[:-1]])
    rows = idx[change]
    attrs = {"source": "GPS_lat(deg)/GPS_long(deg) columns of the export", "primary": True}
    flight.add_columns("gps", {"t": t[rows], "lat": lat[rows], "lon": lon[rows]}, attrs=attrs)
    gps_height(flight, "the GPS_lat/GPS_long columns")
