"""The library behind ``windcli compare``: wind estimates against a ground truth.

:func:`compare` reads the estimates (``OUT/<filter>.parquet`` folders or files written by
:func:`windcli.estimate.estimate`, or in-memory :class:`~windcli.flight.Flight` objects) and
the truth (a tower CSV or TriSonica log through :func:`windcli.io.read`, the
``NAME_truth.parquet`` of ``windcli simulate``, or an ingested flight folder holding
``wind_truth``), and for each estimator:

1. puts the truth on the estimates' clock: ``t = t_truth + (truth UTC epoch - flight UTC
   epoch) - offset``, ``offset`` (s) being how far the truth's clock runs ahead
   (:func:`windcli.compare.align.truth_shift`); without a UTC epoch on one side the clocks
   are related by ``offset`` alone, which must then be given, as for a truth whose stamps
   count from an unknown start;
2. cuts the comparison window, on the estimates' clock: the whole overlap, or ``start`` /
   ``end``, or the airborne part; ``skip_transient`` s after each filter's first estimate
   are left out;
3. estimates the lag of the estimates behind the truth by the joint cross-correlation of the
   north and east components (:func:`windcli.compare.align.estimate_lag`), always reported;
   applied with ``lag="auto"``, or a given lag (s) is applied;
4. interpolates the estimates (linear, never across their gaps nor beyond their ends) at
   the truth's own sample times ``t`` (+ the applied lag), and pairs them;
5. computes :func:`windcli.compare.metrics.wind_metrics` (and block means with ``window``),
   the gaps, and the distance and height difference aircraft to truth sensor where the
   positions are known.

Health: each row reports the healthy fraction of the estimates inside its window (rows with
``health == 0``, the bits of :mod:`windcli.filters.health`; None for estimates without a
``health`` column) and carries the estimator's warnings (``attrs["warnings"]``). With
``healthy_only`` a paired sample counts only where the estimate rows around it are healthy
(the others are left out of the metrics and NaN in the aligned table); estimates without a
health column are compared whole, and a note says so.

Lag convention: ``lag`` > 0 s when the estimates come later than the truth (a filter's
delay): ``est(t) ~ truth(t - lag)``; applying it compares the estimate at ``t + lag`` with
the truth at ``t``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.compare.align import ClockError, LagEstimate, estimate_lag, interpolate, truth_shift
from windcli.compare.metrics import DIRECTION_MIN_SPEED, wind_metrics, windowed_metrics
from windcli.errors import LogError, WindcliError
from windcli.flight import Flight, FlightMeta, Stream, is_flight_folder

TRUTH_FORMATS = ("auto", "tower", "trisonica", "truth")

#: The reader's own note about the level it picked; compare picks the level itself.
_TOWER_LEVEL_WARNING = "several heights ("


# ----------------------------------------------------------------------------- inputs
@dataclass
class Estimates:
    """One estimator's estimates and the flight they come from.

    Attributes
    ----------
    label : str
        Name in the report: the filter name, prefixed by the source folder when two sources
        hold the same filter.
    stream : Stream
        ``t``, ``wind_n``, ``wind_e`` [``wind_d``] ... (m/s, blowing to), attrs ``filter``,
        ``segment``, ``flight_sha256`` as :func:`windcli.estimate.estimate` writes them.
    flight : Flight
        The flight holding it (its metadata: UTC epoch, origin; its other streams: a
        filter's positions serve the others of the same folder).
    source : str
        File or folder read ("<memory>" for a Flight given in memory).
    """

    label: str
    stream: Stream
    flight: Flight
    source: str


#: what compare reads of a truth Parquet file (a simulator's holds some forty columns)
TRUTH_COLUMNS = ("wind_n", "wind_e", "wind_d", "pos_n", "pos_e", "pos_d")
#: what compare reads of estimates files (a filter writes all its states, stds and NIS)
ESTIMATE_COLUMNS = (
    *TRUTH_COLUMNS, "wind_n_std", "wind_e_std", "wind_d_std", "health", "vel_n", "vel_e",
    "vel_d",
)  # fmt: skip


def _read_stream_file(path: Path, columns=None) -> tuple[Stream, FlightMeta]:
    """One Parquet stream file (:meth:`Flight.read_file`): the stream and its flight's meta."""
    f = Flight.read_file(path, columns)
    return next(iter(f.streams.values())), f.meta


def _is_wind(s: Stream) -> bool:
    return "wind_n" in s and "wind_e" in s


def read_estimates(paths: Sequence[str | os.PathLike | Flight]) -> list[Estimates]:
    """The estimators in ``paths`` (folders of ``<filter>.parquet``, such files, Flights).

    Raises
    ------
    WindcliError
        A path is missing or holds no wind estimates (the message names it).
    """
    found: list[Estimates] = []
    for p in paths:
        if isinstance(p, Flight):
            flight, source = p, "<memory>"
        else:
            path = Path(p)
            source = str(path)
            if not path.exists():
                raise WindcliError(f"{path}: no such file or folder")
            try:
                if path.is_dir():
                    if not is_flight_folder(path):
                        raise LogError(
                            path, "holds no estimates (*.parquet); write them with windcli estimate"
                        )
                    flight = Flight.read(path, ESTIMATE_COLUMNS)
                else:
                    s, meta = _read_stream_file(path, ESTIMATE_COLUMNS)
                    flight = Flight({s.name: s}, meta)
            except WindcliError:
                raise
            except Exception as e:  # a damaged or foreign Parquet file
                raise LogError(
                    path, f"cannot be read as estimates ({type(e).__name__}: {e})"
                ) from e
        winds = [s for s in flight.streams.values() if _is_wind(s)]
        if not winds:
            raise LogError(
                source, "holds no wind estimates (no stream with wind_n and wind_e columns)"
            )
        for s in winds:
            found.append(Estimates(str(s.attrs.get("filter", s.name)), s, flight, source))
    labels = [e.label for e in found]
    for e in found:
        if labels.count(e.label) > 1:
            e.label = f"{Path(e.source).name}/{e.label}"
    labels = [e.label for e in found]
    for i, e in enumerate(found):  # still equal (the same folder twice): number them
        if labels.count(e.label) > 1:
            e.label = f"{e.label}#{labels[: i + 1].count(e.label)}"
    return found


def _read_truth_parquet(path: Path) -> Flight:
    s, meta = _read_stream_file(path, TRUTH_COLUMNS)
    if not _is_wind(s):
        raise LogError(path, "has no wind_n and wind_e columns (not a windcli truth file)")
    s.name = "wind_truth"
    meta.source_path = str(path.resolve())
    meta.format = meta.format or "truth"
    return Flight({s.name: s}, meta)


def read_truth(
    path: str | os.PathLike | Flight,
    truth_format: str = "auto",
    height: float | None = None,
    mount_deg=(0.0, 0.0, 0.0),
    lever_arm=(0.0, 0.0, 0.0),
) -> Flight:
    """The truth as a Flight with ``wind_truth`` (and ``wind_truth_1``... for a tower).

    A flight (a log, a CSV flight record, a flight folder) that carries an on-vehicle
    anemometer instead (``anemometer`` stream) gives its wind in NED through the same
    flight's attitude and GPS velocity (:func:`windcli.compare.onvehicle.vehicle_anemometer_truth`,
    with ``mount_deg`` and ``lever_arm``).

    Parameters
    ----------
    path
        Tower CSV / TOA5, TriSonica capture, ``*_truth.parquet`` (``windcli simulate``), an
        ingested flight folder with ``wind_truth``, or a Flight.
    truth_format
        ``auto`` (a Parquet file by its magic bytes, else :func:`windcli.io.detect`),
        ``tower``, ``trisonica`` or ``truth`` (the Parquet truth file).
    height
        Tower: the level (m) to make ``wind_truth`` (the reader says when it has none).
    """
    if isinstance(path, Flight):
        return _vehicle_truth(path, mount_deg, lever_arm)
    if truth_format not in TRUTH_FORMATS:
        raise WindcliError(f"unknown truth format {truth_format!r}; choose {TRUTH_FORMATS}")
    p = Path(path)
    if not p.exists():
        raise LogError(p, "no such file")
    if p.is_dir():
        if not is_flight_folder(p):
            raise LogError(p, "is a folder without stream files (*.parquet)")
        try:
            fl = Flight.read(p)
        except Exception as e:
            raise LogError(p, f"cannot be read ({type(e).__name__}: {e})") from e
        return _vehicle_truth(fl, mount_deg, lever_arm)
    is_parquet = truth_format == "truth"
    if truth_format == "auto":
        with open(p, "rb") as f:
            is_parquet = f.read(4) == b"PAR1"
    if is_parquet:
        try:
            return _read_truth_parquet(p)
        except WindcliError:
            raise
        except Exception as e:
            raise LogError(p, f"cannot be read as a truth Parquet file ({e})") from e
    from windcli.io import read

    fmt = None if truth_format == "auto" else truth_format
    try:
        fl = read(p, format=fmt, height=height)
    except LogError as e:  # the reader's advice names ingest's --format
        if "--format" in e.problem:
            raise LogError(e.path, e.problem.replace("--format", "--truth-format")) from None
        raise
    return _vehicle_truth(fl, mount_deg, lever_arm)


def _vehicle_truth(flight: Flight, mount_deg, lever_arm) -> Flight:
    """``flight`` itself, or the NED wind of its on-vehicle anemometer when it has no
    ``wind_truth`` but one (:mod:`windcli.compare.onvehicle`)."""
    from windcli.compare.onvehicle import has_vehicle_anemometer, vehicle_anemometer_truth

    if "wind_truth" in flight or not has_vehicle_anemometer(flight):
        return flight
    return vehicle_anemometer_truth(flight, mount_deg, lever_arm)


def onboard_truth(log: str | os.PathLike | Flight) -> Flight:
    """The autopilot's own wind estimate in a log (``wind_onboard``: ArduPilot NKF2/XKF2, PX4
    ``wind``, Paparazzi WIND_INFO_RET, MAVLink WIND) as a truth Flight, to compare the
    offline estimates with it as with a peer."""
    from windcli.ingest import load

    flight = log if isinstance(log, Flight) else load(log)
    name = flight.meta.source_path or str(log)
    if "wind_onboard" not in flight:
        raise LogError(
            name,
            "has no onboard wind estimate (no NKF2/XKF2, PX4 wind, WIND_INFO_RET or WIND "
            f"messages; streams: {', '.join(flight.streams) or 'none'})",
        )
    s = flight["wind_onboard"]
    cols = {k: np.asarray(v) for k, v in s.columns.items()}
    attrs = {**s.attrs, "onboard": True, "label": f"onboard wind ({s.attrs.get('source', '?')})"}
    out = Flight(meta=flight.meta)
    out.add(Stream("wind_truth", cols, units=dict(s.units), attrs=attrs))
    return out


def truth_levels(truth: Flight) -> list[Stream]:
    """The truth's wind streams: ``wind_truth`` first, then ``wind_truth_1``..."""
    names = ["wind_truth"] + sorted(
        (n for n in truth.streams if n.startswith("wind_truth_")),
        key=lambda n: int(n.rsplit("_", 1)[1]) if n.rsplit("_", 1)[1].isdigit() else 0,
    )
    return [truth[n] for n in names if n in truth and _is_wind(truth[n])]


# ----------------------------------------------------------------------------- clocks
# ----------------------------------------------------------------------------- windows
def _positions(est: Estimates) -> Stream | None:
    """A stream of the estimates' flight with pos_n, pos_e, pos_d (the filter's own first)."""
    cands = [est.stream] + [s for s in est.flight.streams.values() if s is not est.stream]
    for s in cands:
        if all(f"pos_{c}" in s for c in "ned") and np.isfinite(s["pos_d"]).any():
            return s
    return None


def _airborne(est: Estimates) -> tuple[tuple[float, float] | None, str]:
    seg = str(est.stream.attrs.get("segment", ""))
    if seg.startswith("airborne"):
        return None, f"already the airborne part ({seg.split(' (')[0]})"
    pos = _positions(est)
    if pos is not None:
        from windcli.estimate import airborne_segment

        g = Stream("gps", {"t": pos.t, "pos_d": pos["pos_d"]})
        found = airborne_segment(Flight({"gps": g}))
        if found is not None:
            return found, f"airborne part {found[0]:.1f}-{found[1]:.1f} s from the filter height"
    return None, "whole estimates (not trimmed to the airborne part, and no height to find it)"


def _window(est: Estimates, start, end, airborne: bool, skip: float):
    t = est.stream.t
    lo, hi = float(t[0]), float(t[-1])
    notes = []
    if airborne:
        seg, note = _airborne(est)
        notes.append(note)
        if seg is not None:
            lo, hi = max(lo, seg[0]), min(hi, seg[1])
    if start is not None:
        lo = max(lo, float(start))
    if end is not None:
        hi = min(hi, float(end))
    if skip:
        lo = max(lo, float(t[0]) + float(skip))
        notes.append(f"first {skip:g} s of the filter skipped")
    return lo, hi, notes


# ----------------------------------------------------------------------------- one row
@dataclass
class Row:
    """The comparison of one estimator with the truth.

    Attributes
    ----------
    label, source, filter : str
        Report name, estimates file or folder, filter name.
    metrics : dict
        :func:`windcli.compare.metrics.wind_metrics` of the paired samples.
    windowed : dict or None
        :func:`windcli.compare.metrics.windowed_metrics` with ``window``.
    lag : LagEstimate or None
        Estimated lag of the estimates behind the truth (s); None when it could not be.
    lag_applied : float
        Lag applied, s.
    shift : float
        Seconds added to the truth's own times (clocks).
    window : (float, float)
        Comparison window on the estimates' clock, s.
    aligned : dict of ndarray
        The paired table: ``t`` (estimates' clock, s), ``t_truth`` (truth times on the
        flight clock, s), ``est_n/e/d``, ``truth_n/e/d`` (m/s), NaN where missing.
    vertical : bool
        Whether the vertical component was compared.
    truth_stream : str
        The truth stream compared (``wind_truth``, ``wind_truth_1``...).
    truth_height : float or None
        Its height (m), when the truth says.
    gaps : dict
        ``count``, ``total`` (s), ``longest`` (s): runs of truth samples inside the window
        with no estimate; ``truth_missing``: truth samples without a wind value.
    distance : float or None
        Mean horizontal distance aircraft to truth sensor, m, when both positions are known.
    height_difference : float or None
        Mean aircraft height minus sensor height, m (see :func:`compare`).
    notes : list of str
        How the window, clocks, level and positions were found; warnings.
    """

    label: str
    source: str
    filter: str
    metrics: dict[str, float]
    windowed: dict[str, float] | None
    lag: LagEstimate | None
    lag_applied: float
    shift: float
    window: tuple[float, float]
    aligned: dict[str, np.ndarray]
    vertical: bool
    truth_stream: str
    truth_height: float | None
    gaps: dict[str, float]
    distance: float | None = None
    height_difference: float | None = None
    segment: str = ""
    flight_sha256: str = ""
    notes: list[str] = field(default_factory=list)
    healthy_fraction: float | None = None
    warnings: list[str] = field(default_factory=list)

    def record(self, flat: bool = True) -> dict[str, Any]:
        """A JSON-ready dict (NaN as None) of this row's figures.

        With ``flat`` the windowed metrics are keys prefixed ``window_`` (for CSV),
        otherwise a nested dict under ``windowed`` (None without a window).
        """
        d: dict[str, Any] = {
            "estimator": self.label,
            "filter": self.filter,
            "source": self.source,
            "flight_sha256": self.flight_sha256,
            "segment": self.segment,
            "truth_stream": self.truth_stream,
            "truth_height": self.truth_height,
            "window_start": self.window[0],
            "window_end": self.window[1],
            "time_shift": self.shift,
            "lag": self.lag.lag if self.lag else None,
            "lag_correlation": self.lag.correlation if self.lag else None,
            "lag_applied": self.lag_applied,
            "vertical": self.vertical,
            "healthy_fraction": self.healthy_fraction,
            **self.metrics,
            "gap_count": self.gaps["count"],
            "gap_total": self.gaps["total"],
            "gap_longest": self.gaps["longest"],
            "truth_missing": self.gaps["truth_missing"],
            "distance": self.distance,
            "height_difference": self.height_difference,
        }
        win = self.windowed
        if flat and win is not None:
            d.update({k if k.startswith("window") else f"window_{k}": v for k, v in win.items()})
        elif not flat:
            d["windowed"] = None if win is None else {k: _clean(v) for k, v in win.items()}
        return {k: _clean(v) for k, v in d.items()}


def _clean(v):
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def _has_vertical(s: Stream) -> bool:
    """The stream estimates the vertical wind (the static map writes zeros: it does not)."""
    if "wind_d" not in s or s.attrs.get("vertical") is False:
        return False
    d = np.asarray(s["wind_d"], float)
    fin = np.isfinite(d)
    return bool(fin.any()) and not bool(np.all(d[fin] == 0.0))


def _gaps(t: np.ndarray, missing: np.ndarray) -> dict[str, float]:
    """Runs of ``missing`` rows: count, total and longest duration (s, at the median step)."""
    out = {"count": 0, "total": 0.0, "longest": 0.0}
    if not missing.any() or len(t) < 2:
        return out
    dt = float(np.median(np.diff(t)))
    m = np.concatenate([[False], missing, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(m) == 1)
    ends = np.flatnonzero(np.diff(m) == -1)  # exclusive
    lengths = [t[e - 1] - t[s] + dt for s, e in zip(starts, ends, strict=True)]
    out.update(count=len(starts), total=float(np.sum(lengths)), longest=float(np.max(lengths)))
    return out


def _unhealthy_at(t: np.ndarray, health: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Whether an estimate row next to each time ``tq`` (the rows it is interpolated from)
    has ``health != 0``."""
    bad = np.asarray(health) != 0
    i = np.searchsorted(t, tq, side="right")
    lo = np.clip(i - 1, 0, len(t) - 1)
    hi = np.clip(i, 0, len(t) - 1)
    return bad[lo] | (bad[hi] & (t[lo] != tq))


def _geodetic(meta: FlightMeta, n, e, d):
    from windcli.geometry import ned_to_geodetic

    o = meta.origin
    return ned_to_geodetic(n, e, d, o["lat"], o["lon"], o["alt"])


def _position_figures(
    est: Estimates, truth_meta: FlightMeta, ts: Stream, t_est, idx, notes, memo=None
):
    """(distance, height difference) at the paired rows, or None where not known.

    ``memo``: a dict kept over one :func:`compare` call, holding the truth positions in the
    flight's NED frame per truth level and flight origin (the geodetic round trip of an
    hour of 200 Hz truth is 0.3 s, once, not once per estimator)."""
    pos = _positions(est)
    if pos is None:
        notes.append("aircraft position unknown (no filter position): distance not computed")
        return None, None
    a = np.stack([interpolate(pos.t, pos[f"pos_{c}"], t_est) for c in "ned"], -1)
    if all(f"pos_{c}" in ts for c in "ned"):
        fo, to = est.flight.meta.origin, truth_meta.origin
        same = fo is not None and fo == to
        if fo is not None and to is not None and not same:  # one origin: no round trip
            from windcli.geometry import geodetic_to_ned

            key = (id(ts), tuple(sorted(fo.items())))
            memo = {} if memo is None else memo
            if key not in memo:
                b = [np.asarray(ts[f"pos_{c}"], np.float64) for c in "ned"]
                lat, lon, alt = _geodetic(truth_meta, *b)
                # the stream is held beside its positions so that its id stays its own
                memo[key] = (ts, np.stack(geodetic_to_ned(lat, lon, alt, fo["lat"], fo["lon"],
                                                          fo["alt"]), -1))  # fmt: skip
            b = memo[key][1][idx]
        elif fo is not None or to is not None:
            notes.append("one side has no origin: positions not related, distance not computed")
            return None, None
        else:
            b = np.stack([ts[f"pos_{c}"][idx] for c in "ned"], -1)
        dist = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
        dh = -(a[:, 2] - b[:, 2])
        ok = np.isfinite(dist) & np.isfinite(dh)
        if not ok.any():
            return None, None
        return float(np.mean(dist[ok])), float(np.mean(dh[ok]))
    h = ts.attrs.get("height")
    if h is not None:
        dh = -a[:, 2] - float(h)
        ok = np.isfinite(dh)
        notes.append(
            "height difference: aircraft height above its origin (first GPS fix) minus the "
            "sensor height; the sensor's horizontal position is unknown"
        )
        return None, float(np.mean(dh[ok])) if ok.any() else None
    notes.append("truth sensor position unknown: distance not computed")
    return None, None


def _choose_level(
    est: Estimates, levels: list[Stream], height, notes, truth_name: str = ""
) -> Stream:
    """The truth level to compare with: ``height`` (m), else the nearest to the aircraft."""
    hs = [s.attrs.get("height") for s in levels]
    if height is not None:
        # a file read with --height has it as wind_truth; a Flight given in memory may not
        match = [s for s, h in zip(levels, hs, strict=True) if h is not None]
        match = [s for s in match if abs(float(s.attrs["height"]) - float(height)) <= 0.005]
        if match:
            return match[0]
        if len(levels) > 1:
            have = ", ".join(f"{h:g}" for h in hs if h is not None)
            raise LogError(truth_name, f"has no level at {height:g} m; its heights (m): {have}")
        return levels[0]
    if len(levels) == 1:
        return levels[0]
    pos = _positions(est)
    if pos is None or any(h is None for h in hs):
        notes.append(
            f"truth level {levels[0].name} (aircraft height unknown; choose with --height)"
        )
        return levels[0]
    if est.stream.attrs.get("height_origin") == "air":
        k = int(np.argmin(hs))
        notes.append(
            f"truth level {hs[k]:g} m, the lowest of {', '.join(f'{h:g}' for h in hs)} m: the "
            "aircraft's height above the ground is unknown (the log starts in the air, and "
            "its heights count from that first GPS fix); choose with --height"
        )
        return levels[k]
    t = est.stream.t
    sel = (pos.t >= t[0]) & (pos.t <= t[-1])
    ha = float(np.nanmean(-pos["pos_d"][sel] if sel.any() else -pos["pos_d"]))
    k = int(np.argmin([abs(h - ha) for h in hs]))
    notes.append(
        f"truth level {hs[k]:g} m (of {', '.join(f'{h:g}' for h in hs)} m), the nearest to the "
        f"aircraft's mean height {ha:.1f} m above its first GPS fix; choose with --height"
    )
    return levels[k]


def compare_one(
    est: Estimates,
    truth: Flight,
    truth_name: str,
    *,
    height: float | None = None,
    offset: float | None = None,
    lag: str | float | None = None,
    start: float | None = None,
    end: float | None = None,
    airborne: bool = False,
    skip_transient: float = 0.0,
    window: float | None = None,
    min_speed: float = DIRECTION_MIN_SPEED,
    max_lag: float = 5.0,
    healthy_only: bool = False,
    _memo: dict | None = None,
) -> Row:
    """One estimator against the truth; the arguments are those of :func:`compare`
    (``_memo``: what :func:`compare` keeps over its estimators, :func:`_position_figures`)."""
    notes: list[str] = []
    levels = truth_levels(truth)
    ts = _choose_level(est, levels, height, notes, truth_name)
    try:
        shift, how = truth_shift(est.flight.meta, truth.meta, offset)
    except ClockError as e:
        raise LogError(est.source if e.side == "flight" else truth_name, str(e)) from None
    notes.append(f"clocks: {how}")
    s = est.stream
    lo, hi, wnotes = _window(est, start, end, airborne, skip_transient)
    notes.extend(wnotes)
    if not hi > lo:
        raise WindcliError(
            f"{est.source}: {est.label}: the comparison window is empty "
            f"({lo:.1f}-{hi:.1f} s; check --start/--end/--skip-transient)"
        )
    tt = ts.t + shift  # truth times on the flight clock
    truth_vals = np.stack([ts["wind_n"], ts["wind_e"]], -1).astype(np.float64)
    vertical = _has_vertical(s) and "wind_d" in ts and np.isfinite(ts["wind_d"]).any()
    if not vertical and "wind_d" in s and "wind_d" in ts:
        notes.append("vertical wind not compared (the estimator does not estimate it)")
    if vertical and s.attrs.get("vertical") == "unreliable":
        notes.append(
            "vertical wind compared but marked unreliable by the filter: "
            + str(s.attrs.get("vertical_note", "its std is not honest"))
        )
    cols = ["wind_n", "wind_e"] + (["wind_d"] if vertical else [])
    if vertical:
        truth_vals = np.column_stack([truth_vals, ts["wind_d"]])
    est_vals = np.stack([s[c] for c in cols], -1).astype(np.float64)
    in_est = (s.t >= lo) & (s.t <= hi)

    # ---- lag of the estimates behind the truth, horizontal components
    lag_est = None
    span_t = (tt >= lo - max_lag) & (tt <= hi + max_lag)
    overlap = min(hi, tt[-1]) - max(lo, tt[0]) if len(tt) else -1.0
    if overlap <= 0 or not span_t.any():
        raise LogError(
            truth_name,
            f"does not overlap {est.label} in time: truth from {tt[0]:.1f} to {tt[-1]:.1f} s, "
            f"estimates from {lo:.1f} to {hi:.1f} s on the estimates' clock ({how}); check "
            "--offset and the files",
        )
    ml = min(max_lag, overlap / 4.5)
    try:
        lag_est = estimate_lag(
            tt[span_t], truth_vals[span_t, :2], s.t[in_est], est_vals[in_est, :2], max_lag=ml
        )
    except ValueError as e:
        notes.append(f"lag not estimated: {e}")
    warnings = _lag_warnings(lag_est, ml, truth_vals[span_t, :2], truth_name, notes)
    if lag == "auto":
        if lag_est is None:
            notes.append("--lag auto: no lag estimate, none applied")
        applied = lag_est.lag if lag_est is not None else 0.0
    elif lag is None:
        applied = 0.0
    else:
        applied = float(lag)

    # ---- pair: the truth's own samples, the estimates interpolated at t + lag
    t_cmp = tt + applied
    rows = (t_cmp >= lo) & (t_cmp <= hi)
    if not rows.any():
        raise LogError(truth_name, f"has no sample inside the window of {est.label}")
    idx = np.flatnonzero(rows)
    t_est = t_cmp[idx]
    e_at = interpolate(s.t, est_vals, t_est)  # all samples: the window's edges are covered
    w_at = truth_vals[idx]
    truth_ok = np.isfinite(w_at[:, :2]).all(axis=1)
    if not truth_ok.any():
        raise LogError(truth_name, f"has no finite wind value inside the window of {est.label}")
    est_missing = truth_ok & ~np.isfinite(e_at[:, :2]).all(axis=1)
    if (truth_ok & ~est_missing).sum() < 2:
        raise WindcliError(
            f"{est.source}: {est.label}: fewer than two estimates pair with the truth samples "
            f"of {truth_name} (the estimates have gaps where the truth has data)"
        )
    gaps = _gaps(t_est, est_missing)
    gaps["truth_missing"] = int((~truth_ok).sum())
    if gaps["count"]:
        notes.append(
            f"{gaps['count']} gap(s) in the estimates, {gaps['total']:.1f} s (longest "
            f"{gaps['longest']:.1f} s): those truth samples not compared"
        )
    healthy = None
    if "health" in s:
        h = np.asarray(s["health"])[in_est]
        healthy = float(np.mean(h == 0)) if h.size else None
    if healthy_only and "health" in s:
        bad = _unhealthy_at(s.t, s["health"], t_est) & truth_ok & ~est_missing
        e_at[bad] = np.nan
        paired = int((truth_ok & ~est_missing).sum())
        notes.append(
            f"--healthy-only: {int(bad.sum())} of {paired} paired samples left out (health != 0)"
        )
        if bad.sum() == paired:
            notes.append("--healthy-only: no healthy sample left: nothing scored")
    elif healthy_only:
        notes.append(
            "--healthy-only: these estimates have no health column (written before windcli "
            "had health flags): every row counts"
        )
    metrics = wind_metrics(e_at, w_at, t_est, min_speed)
    win = windowed_metrics(t_est, e_at, w_at, window, min_speed) if window else None
    if win is not None and win["windows"] < 2:
        notes.append(f"only {win['windows']} window(s) of {window:g} s in the comparison")
    dist, dh = _position_figures(est, truth.meta, ts, t_est, idx, notes, _memo)

    nan = np.full(len(idx), np.nan)
    if vertical:
        est_d = e_at[:, 2]
    elif "wind_d" in s:  # carried along for the table, not compared
        est_d = interpolate(s.t, np.asarray(s["wind_d"], float), t_est)
    else:
        est_d = nan
    aligned = {
        "t": t_est,
        "t_truth": tt[idx],
        "est_n": e_at[:, 0],
        "est_e": e_at[:, 1],
        "est_d": est_d,
        "truth_n": w_at[:, 0],
        "truth_e": w_at[:, 1],
        "truth_d": np.asarray(ts["wind_d"], float)[idx] if "wind_d" in ts else nan,
    }
    for c in "ned":  # the filter's own std at the same times, for the plots' bands
        col = f"wind_{c}_std"
        aligned[f"std_{c}"] = (
            interpolate(s.t, np.asarray(s[col], float), t_est) if col in s else nan
        )
    return Row(
        label=est.label,
        source=est.source,
        filter=str(s.attrs.get("filter", s.name)),
        metrics=metrics,
        windowed=win,
        lag=lag_est,
        lag_applied=float(applied),
        shift=float(shift),
        window=(float(lo), float(hi)),
        aligned=aligned,
        vertical=bool(vertical),
        truth_stream=ts.name,
        truth_height=ts.attrs.get("height"),
        gaps=gaps,
        distance=dist,
        height_difference=dh,
        segment=str(s.attrs.get("segment", "")),
        flight_sha256=str(s.attrs.get("flight_sha256", "")),
        notes=notes,
        healthy_fraction=healthy,
        warnings=warnings + [str(w) for w in s.attrs.get("warnings", [])],
    )


#: a truth whose horizontal components vary less than this (std, m/s) has no features to
#: align: its lag and correlation are noise (a constant simulated wind, a calm day)
LAG_MIN_TRUTH_STD = 0.3
#: below this peak correlation the estimates and the truth do not describe the same air
LAG_MIN_CORRELATION = 0.3


def _lag_warnings(lag_est, max_lag, truth_vals, truth_name, notes) -> list[str]:
    """Warnings on a lag that says the truth may be the wrong one: a peak at the end of the
    search (the true lag is farther, or there is none) or a weak correlation; a note
    instead when the truth is too constant for either to mean anything."""
    out = []
    speed = np.hypot(truth_vals[:, 0], truth_vals[:, 1])
    if np.isfinite(speed).any() and np.nanmax(speed) > 60.0:
        out.append(
            f"the truth reaches {np.nanmax(speed):.0f} m/s horizontal, beyond any surface "
            f"wind: check the units and columns of {truth_name}"
        )
    if lag_est is None:
        return out
    sd = float(np.nanmax(np.nanstd(truth_vals, axis=0))) if len(truth_vals) > 1 else 0.0
    if not sd >= LAG_MIN_TRUTH_STD:
        notes.append(
            f"the truth is nearly constant (std {sd:.2f} m/s): the lag and its correlation "
            "carry no information here"
        )
        return out
    at_limit = abs(lag_est.lag) >= 0.98 * max_lag
    weak = not lag_est.correlation >= LAG_MIN_CORRELATION
    if at_limit or weak:
        why = []
        if at_limit:
            why.append(f"the lag {lag_est.lag:+.2f} s is at the search limit (+-{max_lag:.2f} s)")
        if weak:
            why.append(
                f"the estimates and the truth hardly correlate (r = {lag_est.correlation:.2f} "
                f"at the best lag, < {LAG_MIN_CORRELATION})"
            )
        out.append(
            f"{' and '.join(why)}: is {truth_name} the right truth file, and are the clocks "
            "related right (--offset)? The figures below compare unrelated winds if not"
        )
    return out


# ----------------------------------------------------------------------------- all rows
@dataclass
class Comparison:
    """The result of :func:`compare`: one :class:`Row` per estimator.

    Attributes
    ----------
    rows : list of Row
    truth_path : str
        The truth file (or "<memory>").
    truth_format : str
        Its format (``tower``, ``trisonica``, ``simulated-truth``...).
    options : dict
        The options the comparison ran with.
    warnings : list of str
        The truth reader's warnings.
    """

    rows: list[Row]
    truth_path: str
    truth_format: str
    options: dict[str, Any]
    warnings: list[str] = field(default_factory=list)

    def over(self, max_rmse: float) -> list[Row]:
        """Rows whose horizontal-speed RMSE exceeds ``max_rmse`` (m/s), or is not finite."""
        return [r for r in self.rows if not r.metrics["speed_rmse"] <= max_rmse]  # NaN: over

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: truth, options, one record per estimator, notes and warnings."""
        return {
            "truth": {"path": self.truth_path, "format": self.truth_format},
            "options": {k: _clean(v) for k, v in self.options.items()},
            "estimators": [
                {**r.record(flat=False), "notes": list(r.notes), "warnings": list(r.warnings)}
                for r in self.rows
            ],
            "warnings": list(self.warnings),
        }


def compare(
    estimates: Sequence[str | os.PathLike | Flight] | str | os.PathLike | Flight,
    truth: str | os.PathLike | Flight,
    *,
    truth_format: str = "auto",
    height: float | None = None,
    offset: float | None = None,
    lag: str | float | None = None,
    start: float | None = None,
    end: float | None = None,
    airborne: bool = False,
    skip_transient: float = 0.0,
    window: float | None = None,
    min_speed: float = DIRECTION_MIN_SPEED,
    max_lag: float = 5.0,
    healthy_only: bool = False,
    mount_deg=(0.0, 0.0, 0.0),
    lever_arm=(0.0, 0.0, 0.0),
    progress=None,
) -> Comparison:
    """Compare wind estimates with a ground truth; one :class:`Row` per estimator.

    Parameters
    ----------
    estimates
        Folders written by ``windcli estimate`` (``<filter>.parquet`` files), such files,
        or Flights holding streams with ``wind_n``/``wind_e`` (m/s, blowing to).
    truth
        Tower CSV, TriSonica log, ``*_truth.parquet`` (``windcli simulate``), a flight
        folder with ``wind_truth``, or a Flight (see :func:`read_truth`).
    truth_format
        ``auto``, ``tower``, ``trisonica`` or ``truth``.
    height
        Tower level (m); default the nearest to the aircraft's mean height when a filter
        gives positions, else the lowest.
    offset
        Seconds the truth's clock runs ahead of the estimates' (e.g. 0.8 for the sample
        TriSonica capture). Required when only one side has a UTC epoch.
    lag
        ``None``: lag estimated and reported only; ``"auto"``: also applied; a number (s):
        that lag applied (the estimate, positive when the estimates come later).
    start, end
        Comparison window (s, estimates' clock).
    airborne
        Compare the airborne part: the estimates as they are when ``windcli estimate``
        trimmed them to it, else the part found from a filter's height; else all.
    skip_transient
        Seconds left out after each filter's first estimate (its convergence).
    window
        Also compare ``window``-second block means (s).
    min_speed
        Truth horizontal speed (m/s) above which samples count for the direction error.
    max_lag
        Largest lag searched, s (less on short comparisons).
    healthy_only
        Score only the paired samples whose estimate rows have ``health == 0`` (estimates
        without a health column: all, with a note).
    mount_deg, lever_arm
        A truth that is a flight with an on-vehicle anemometer: the sensor's mounting (roll,
        pitch, yaw, deg, relative to the body) and position (m, body FRD from the centre of
        mass), see :func:`windcli.compare.onvehicle.vehicle_anemometer_truth`.
    progress
        Called with a line per stage (reading the truth, each estimator), e.g. the CLI's.

    Height difference: with positions on both sides (the simulator's truth file), the mean
    aircraft height minus sensor height on the common frame; with a tower level's height
    only, the aircraft height above the flight origin (its first GPS fix, taken as the
    ground) minus the level height.

    Raises
    ------
    WindcliError, LogError
        Unreadable input, no overlap in time, clocks that cannot be related (the message
        names the file).
    """
    if isinstance(estimates, str | os.PathLike | Flight):
        estimates = [estimates]
    if airborne and (start is not None or end is not None):
        raise WindcliError("--airborne and --start/--end exclude each other")
    if skip_transient is None or not (skip_transient >= 0):
        raise WindcliError(f"--skip-transient must be >= 0 s, not {skip_transient}")
    if window is not None and not window > 0:
        raise WindcliError(f"--window must be > 0 s, not {window}")
    if start is not None and end is not None and not end > start:
        raise WindcliError(f"--end ({end}) must be after --start ({start})")
    if isinstance(lag, str) and lag != "auto":
        try:
            lag = float(lag)
        except ValueError:
            raise WindcliError(f"--lag must be 'auto' or seconds, not {lag!r}") from None
    if isinstance(lag, float) and not math.isfinite(lag):
        raise WindcliError(f"--lag must be finite, not {lag}")
    say = progress or (lambda what: None)
    say("reading the estimates and the truth")
    ests = read_estimates(list(estimates))
    tr = read_truth(truth, truth_format, height, mount_deg, lever_arm)
    tname = str(truth)
    if isinstance(truth, Flight):
        lab = truth["wind_truth"].attrs.get("label") if "wind_truth" in truth else None
        src = truth.meta.source_path
        tname = f"{lab} of {src}" if lab and src else (src or "<memory>")
    levels = truth_levels(tr)
    if not levels:
        raise LogError(tname, "has no wind truth stream (wind_n, wind_e)")
    for s in levels:
        if np.isfinite(s["wind_n"]).sum() < 2 or np.isfinite(s["wind_e"]).sum() < 2:
            raise LogError(tname, f"{s.name} has no finite wind values (all NaN)")
    warnings = [w for w in tr.meta.warnings if not w.startswith(_TOWER_LEVEL_WARNING)]
    rows = []
    memo: dict = {}
    for k, e in enumerate(ests):
        say(f"comparing {e.label} ({k + 1} of {len(ests)})")
        rows.append(
            compare_one(
                e,
                tr,
                tname,
                height=height,
                offset=offset,
                lag=lag,
                start=start,
                end=end,
                airborne=airborne,
                skip_transient=skip_transient,
                window=window,
                min_speed=min_speed,
                max_lag=max_lag,
                healthy_only=healthy_only,
                _memo=memo,
            )
        )
    options = {
        "truth_format": truth_format,
        "height": height,
        "offset": offset,
        "lag": lag,
        "start": start,
        "end": end,
        "airborne": airborne,
        "skip_transient": skip_transient,
        "window": window,
        "min_speed": min_speed,
        "healthy_only": healthy_only,
    }
    return Comparison(rows, tname, tr.meta.format or truth_format, options, warnings)
