"""The Flight data model: the contract between readers, filters and the comparison.

A :class:`Flight` is a set of named :class:`Stream` tables, each with its own rate, plus
:class:`FlightMeta`. Conventions (stated here once, used everywhere):

* every stream has a ``t`` column, float64 seconds, on **one clock per flight** (time since
  boot, or since the first record when the log has no boot clock), strictly increasing after
  :func:`clean_time`;
* ``FlightMeta.utc_epoch`` is the Unix time (UTC seconds) of ``t = 0`` when the log can tell;
* units are SI (m, m/s, m/s^2, rad, rad/s, Pa, V, A, kg, s) with three deliberate exceptions
  that users expect: ``lat``/``lon`` in degrees, magnetic field in gauss, temperatures in degC;
* navigation frame NED, body frame FRD; wind is the velocity of the air mass (blowing TO);
* a stream a log does not have is absent, never filled with zeros.

Several instances of one sensor: the primary is ``imu``, the others ``imu_1``, ``imu_2``...
(the suffix is the instance number in the log); ``Stream.attrs`` carries ``instance`` and
``primary``.

On disk a flight is a folder with one Parquet file per stream. Each file carries the flight
metadata (JSON under the key ``windcli.flight``), the stream attributes (``windcli.stream``)
and a ``unit`` entry in the metadata of every field, so the files open unchanged in pandas,
polars, duckdb or pyarrow. :meth:`Flight.write` publishes the folder in one step, exclusive
unless replacing, and a replacement never leaves the path empty (:mod:`windcli.atomic`);
texts in the metadata are bounded (:data:`MAX_META_TEXT`, :data:`MAX_META_DEPTH`).
:meth:`Flight.read` treats a folder as untrusted data: stream files only inside it,
metadata type-checked and bounded, time cleaned as the readers clean it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.atomic import (
    OutputError,
    OutputExists,
    check_writable,
    clean_stale,
    make_tmp_dir,
    output_error,
    publish_dir,
)
from windcli.errors import LogError

SCHEMA_VERSION = 1

#: UTC epochs (s) windcli uses: 1980-01-01 to 2100-01-01. Outside, the log's clock is wrong
#: (unset, corrupted) and a date from it would mislead the alignment with truth, or overflow
#: the date functions (year 33658 from ``time_of_day="1e12"``).
UTC_EPOCH_RANGE = (315532800.0, 4102444800.0)

#: Longest text (characters) kept in a written flight's metadata. Every stream file carries
#: the flight metadata: a 200 MB ``.log`` attribute copied into each made gigabytes that
#: Parquet readers then refuse (footer size limits). Longer texts are cut, with a warning.
MAX_META_TEXT = 64 * 1024

#: Deepest nesting of lists and objects kept in metadata (readers write two or three
#: levels; a crafted folder's 900 exhausted the recursion of copying and comparing).
MAX_META_DEPTH = 32

#: Units of the standard column names. Readers may add others through ``Stream(units=...)``.
STANDARD_UNITS: dict[str, str] = {
    "t": "s",
    **{f"gyro_{a}": "rad/s" for a in "xyz"},
    **{f"accel_{a}": "m/s^2" for a in "xyz"},
    **{f"mag_{a}": "gauss" for a in "xyz"},
    "lat": "deg",
    "lon": "deg",
    "alt": "m",
    **{f"vel_{a}": "m/s" for a in "ned"},
    **{f"pos_{a}": "m" for a in "ned"},
    **{f"wind_{a}": "m/s" for a in "ned"},
    "speed": "m/s",
    "ground_speed": "m/s",
    "course": "rad",
    "direction_from": "rad",
    "fix": "1",
    "num_sats": "1",
    "hdop": "1",
    "h_acc": "m",
    "v_acc": "m",
    "s_acc": "m/s",
    "gps_week": "week",
    "gps_tow": "s",
    "pressure": "Pa",
    "diff_pressure": "Pa",
    "temperature": "degC",
    "humidity": "%",
    "roll": "rad",
    "pitch": "rad",
    "yaw": "rad",
    "qw": "1",
    "qx": "1",
    "qy": "1",
    "qz": "1",
    "roll_rate": "rad/s",
    "pitch_rate": "rad/s",
    "yaw_rate": "rad/s",
    "airspeed": "m/s",
    "airspeed_true": "m/s",
    "alpha": "rad",
    "beta": "rad",
    "voltage": "V",
    "current": "A",
    "throttle": "1",
    "height": "m",
}


def default_unit(name: str) -> str:
    """Unit of a standard column name; ``pwm_3`` -> us, ``cmd_3`` -> 1, unknown -> ''."""
    if name in STANDARD_UNITS:
        return STANDARD_UNITS[name]
    if name.startswith("pwm_"):
        return "us"
    if name.startswith("cmd_"):
        return "1"
    return ""


class Stream:
    """One sensor stream: equal-length 1-D numpy columns, ``t`` first.

    Parameters
    ----------
    name
        Stream name (``imu``, ``gps``, ``imu_1`` ...).
    columns
        Mapping column name -> 1-D array. Must contain ``t`` (s). Arrays are not copied.
    units
        Units of the non-standard columns (standard ones come from :data:`STANDARD_UNITS`).
    attrs
        JSON-serialisable stream attributes (``instance``, ``primary``, ``source`` message...).
    """

    __slots__ = ("name", "columns", "units", "attrs")

    def __init__(
        self,
        name: str,
        columns: Mapping[str, Any],
        units: Mapping[str, str] | None = None,
        attrs: Mapping[str, Any] | None = None,
    ):
        if "t" not in columns:
            raise ValueError(f"stream {name!r} has no 't' column")
        cols = {"t": np.asarray(columns["t"], dtype=np.float64)}
        for k, v in columns.items():
            if k != "t":
                cols[k] = np.asarray(v)
        n = len(cols["t"])
        for k, v in cols.items():
            if v.ndim != 1 or len(v) != n:
                raise ValueError(
                    f"stream {name!r}: column {k!r} has shape {v.shape}, expected ({n},)"
                )
        self.name = name
        self.columns: dict[str, np.ndarray] = cols
        units = dict(units or {})
        self.units: dict[str, str] = {k: units.get(k, default_unit(k)) for k in cols}
        self.attrs: dict[str, Any] = dict(attrs or {})

    def __len__(self) -> int:
        return len(self.columns["t"])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def __contains__(self, key: str) -> bool:
        return key in self.columns

    def __repr__(self) -> str:
        return f"Stream({self.name!r}, rows={len(self)}, columns={list(self.columns)})"

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def duration(self) -> float:
        """Seconds between the first and last sample (0 for fewer than two rows)."""
        t = self.t
        return float(t[-1] - t[0]) if len(t) > 1 else 0.0

    def rate(self) -> float:
        """Mean sample rate in Hz (median spacing is fooled by batched logging)."""
        d = self.duration()
        return (len(self) - 1) / d if d > 0 else float("nan")

    def select(self, mask: np.ndarray) -> Stream:
        """A new stream with the rows where ``mask`` is true (or at the given indices)."""
        return Stream(
            self.name, {k: v[mask] for k, v in self.columns.items()}, self.units, self.attrs
        )

    def to_pandas(self):
        """A pandas DataFrame of the columns (units in ``df.attrs['units']``)."""
        import pandas as pd

        df = pd.DataFrame(self.columns, copy=False)
        df.attrs["units"] = dict(self.units)
        df.attrs.update({"stream": self.name, **self.attrs})
        return df

    def equals(self, other: Stream) -> bool:
        """Same name, columns (dtype and values, NaN equal NaN), units and attrs."""
        if (self.name, list(self.columns), self.units, self.attrs) != (
            other.name,
            list(other.columns),
            other.units,
            other.attrs,
        ):
            return False
        for k, a in self.columns.items():
            b = other.columns[k]
            if a.dtype != b.dtype or not np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"):
                return False
        return True


@dataclass
class FlightMeta:
    """What a flight says about itself.

    Attributes
    ----------
    source_path : str
        The log file read (absolute path at ingest time).
    source_sha256 : str
        SHA-256 of the source file's bytes.
    format : str
        Detected (or forced) format name, e.g. ``dataflash``, ``tlog``, ``paparazzi``.
    vehicle_type : str or None
        ``multirotor``, ``fixedwing``, ``vtol`` ... when the log tells.
    parameters : dict
        Autopilot parameters (name -> value).
    utc_epoch : float or None
        Unix time (s, UTC) of ``t = 0``.
    origin : dict or None
        Origin of the local NED frame: ``{"lat": deg, "lon": deg, "alt": m}``.
    warnings : list of str
        Reader warnings (salvaged records, ignored streams, assumed scalings).
    skipped_records : int
        Records the reader could not decode and skipped.
    info : dict
        Format-specific extras (firmware version, aircraft id, definitions used...).
    schema_version : int
        Version of this on-disk schema.
    """

    source_path: str = ""
    source_sha256: str = ""
    format: str = ""
    vehicle_type: str | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    utc_epoch: float | None = None
    origin: dict[str, float] | None = None
    warnings: list[str] = field(default_factory=list)
    skipped_records: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self):
        self.utc_epoch = self.utc_epoch  # checked by __setattr__ now that warnings exist

    def __setattr__(self, name: str, value: Any) -> None:
        # Every reader sets ``meta.utc_epoch`` (and from_json rebuilds it from a folder that
        # may be crafted): checking it here is the one place for all of them. During
        # __init__ ``warnings`` is not set yet; __post_init__ repeats the assignment.
        if name == "utc_epoch" and "warnings" in self.__dict__:
            value, why = check_utc_epoch(value)
            if why and why not in self.warnings:
                self.warnings.append(why)
        object.__setattr__(self, name, value)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), default=_json_default, allow_nan=True)

    @classmethod
    def from_json(cls, text: str) -> FlightMeta:
        """Metadata from its JSON (a flight folder's: data from anywhere, never trusted).

        Each field must have its type (:data:`_FIELD_TYPES`; ``parameters`` values scalars,
        ``origin`` finite ``lat``/``lon``/``alt``) and fit the :func:`bounded` limits; what
        does not is ignored or cut, with a warning. Unknown keys are ignored; text that is
        not a JSON object gives empty metadata and a warning.
        """
        notes: list[str] = []
        try:
            d = json.loads(text)
        except (ValueError, RecursionError) as e:
            d = None
            notes.append(f"flight metadata is not valid JSON ({shorten(str(e), 80)}): ignored")
        if not isinstance(d, dict):
            if d is not None:
                notes.append(f"flight metadata is a JSON {type(d).__name__}, not an object")
            d = {}
        kw = {}
        for name, want in _FIELD_TYPES.items():
            if name not in d:
                continue
            v = bounded(d[name], name, notes)
            if name == "utc_epoch":  # any value: __setattr__ checks it
                kw[name] = v
            elif isinstance(v, want) and not (isinstance(v, bool) and bool not in want):
                kw[name] = v
            else:
                kinds = " or ".join("null" if t is type(None) else t.__name__ for t in want)
                notes.append(f"metadata {name!r} is a {type(v).__name__}, not {kinds}: ignored")
        params = kw.get("parameters", {})
        odd = [k for k, v in params.items() if not isinstance(v, str | int | float | None)]
        for k in odd:
            del params[k]
        if odd:
            notes.append(f"metadata parameters that are not numbers or texts ignored: {len(odd)}")
        origin = kw.get("origin")
        if origin is not None and not all(
            isinstance(origin.get(k), int | float) and math.isfinite(origin[k])
            for k in ("lat", "lon", "alt")
        ):
            kw["origin"] = None
            notes.append("metadata origin is not finite lat, lon, alt: ignored")
        meta = cls(**kw)
        meta.warnings = [w if isinstance(w, str) else repr(w) for w in meta.warnings]
        for n in notes:
            if n not in meta.warnings:
                meta.warnings.append(n)
        return meta


#: The JSON types of the FlightMeta fields in a flight folder (checked by from_json).
_FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "source_path": (str,),
    "source_sha256": (str,),
    "format": (str,),
    "vehicle_type": (str, type(None)),
    "parameters": (dict,),
    "utc_epoch": (),
    "origin": (dict, type(None)),
    "warnings": (list,),
    "skipped_records": (int,),
    "info": (dict,),
    "schema_version": (int,),
}


def check_utc_epoch(value: Any) -> tuple[float | None, str | None]:
    """``value`` as a UTC epoch (s), or ``None`` and the warning saying why it is not used.

    ``None`` stays ``None`` (no warning). A number must be finite and inside
    :data:`UTC_EPOCH_RANGE`; anything else (NaN, 1e300, a string) is not used.
    """
    if value is None:
        return None, None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return None, f"utc_epoch {shorten(repr(value), 40)} is not a number: no UTC time used"
    v = float(value)
    lo, hi = UTC_EPOCH_RANGE
    if not lo <= v < hi:  # NaN fails too
        return None, (
            f"the UTC time of t = 0 ({v:.6g} s since 1970) is not between 1980 and 2100 "
            "(an unset or corrupted clock): no UTC time used"
        )
    return v, None


def utc_text(epoch: float | None) -> str | None:
    """``epoch`` (UTC s) as ``YYYY-MM-DD HH:MM:SS``, or None outside :data:`UTC_EPOCH_RANGE`."""
    import datetime as dt

    v, _ = check_utc_epoch(epoch)
    if v is None:
        return None
    return dt.datetime.fromtimestamp(v, tz=dt.UTC).strftime("%Y-%m-%d %H:%M:%S")


def shorten(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, the cut marked with how much was left out."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text) - limit} more characters)"


def bounded(value: Any, where: str, notes: list[str], depth: int = 0) -> Any:
    """A copy of the JSON-like ``value`` whose texts fit :data:`MAX_META_TEXT` and whose
    nesting fits :data:`MAX_META_DEPTH`.

    Longer strings (values or keys) are cut; lists and objects nested deeper are replaced by
    ``None``. Each change is described in ``notes`` by its place (``info.airframe``).
    Other values (numbers, None, numpy arrays) are returned as they are.
    """
    if isinstance(value, str):
        if len(value) > MAX_META_TEXT:
            notes.append(f"{where} cut from {len(value)} characters")
            return value[:MAX_META_TEXT]
        return value
    if not isinstance(value, Mapping | list | tuple):
        return value
    if depth >= MAX_META_DEPTH:
        notes.append(f"{where} dropped: nested deeper than {MAX_META_DEPTH} levels")
        return None
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            at = f"{where}.{shorten(str(k), 40)}"
            out[bounded(k, f"{at} (key)", notes)] = bounded(v, at, notes, depth + 1)
        return out
    return [bounded(v, f"{where}[{i}]", notes, depth + 1) for i, v in enumerate(value)]


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


class Flight:
    """Streams on one clock plus metadata. ``flight['imu']['gyro_x']`` is a numpy array."""

    def __init__(self, streams: Mapping[str, Stream] | None = None, meta: FlightMeta | None = None):
        self.streams: dict[str, Stream] = {}
        self.meta = meta or FlightMeta()
        for s in (streams or {}).values():
            self.add(s)

    def add(self, stream: Stream) -> None:
        """Add (or replace) a stream; empty streams are dropped, never stored."""
        if len(stream) == 0:
            self.streams.pop(stream.name, None)
            return
        self.streams[stream.name] = stream

    def add_columns(
        self,
        name: str,
        columns: Mapping[str, Any],
        units: Mapping[str, str] | None = None,
        attrs: Mapping[str, Any] | None = None,
        why: str = "",
    ) -> int:
        """Clean the time of ``columns`` (:func:`clean_time`), add them as stream ``name``.

        This is how readers add streams. Rows dropped for their time are counted in
        ``meta.info["time_dropped"][name]`` and reported as a warning (``why`` may say what
        causes them in this format); returns their number.
        """
        cols, dropped = clean_time(dict(columns))
        if dropped:
            counts = self.meta.info.get("time_dropped")
            if not isinstance(counts, dict):  # absent, or damaged in a flight folder
                counts = self.meta.info["time_dropped"] = {}
            prev = counts.get(name, 0)
            counts[name] = (prev if isinstance(prev, int) else 0) + dropped
            # one warning for the whole flight, rewritten as streams are added
            prefix = "dropped rows whose time was missing, repeated, out of order or a jump"
            self.meta.warnings = [w for w in self.meta.warnings if not w.startswith(prefix)]
            each = ", ".join(f"{k} {v}" for k, v in counts.items())
            self.warn(f"{prefix}{' (' + why + ')' if why else ''}: {each}")
        self.add(Stream(name, cols, units, attrs))
        return dropped

    def bound_metadata(self) -> None:
        """Cut over-long texts and over-deep nesting (:func:`bounded`) in the metadata, the
        stream attributes and units, in place, with one warning saying what was cut."""
        notes: list[str] = []
        m = self.meta
        for name in ("source_path", "format", "vehicle_type", "parameters", "origin", "info"):
            setattr(m, name, bounded(getattr(m, name), name, notes))
        m.warnings = [shorten(w, MAX_META_TEXT) for w in m.warnings]
        for s in self.streams.values():
            s.attrs = bounded(s.attrs, f"{s.name} attrs", notes)
            s.units = bounded(s.units, f"{s.name} units", notes)
        if notes:
            more = f"; and {len(notes) - 5} more" if len(notes) > 5 else ""
            self.warn(
                f"metadata cut to {MAX_META_TEXT // 1024} KB per text and {MAX_META_DEPTH} "
                f"levels (a damaged or hostile log?): {'; '.join(notes[:5])}{more}"
            )

    def warn(self, message: str) -> None:
        """Record a reader warning (shown by ``ingest``/``info`` and kept in the metadata)."""
        if message not in self.meta.warnings:
            self.meta.warnings.append(message)

    def __getitem__(self, name: str) -> Stream:
        try:
            return self.streams[name]
        except KeyError:
            have = ", ".join(self.streams) or "none"
            raise KeyError(f"flight has no stream {name!r} (it has: {have})") from None

    def __contains__(self, name: str) -> bool:
        return name in self.streams

    def __repr__(self) -> str:
        return f"Flight(format={self.meta.format!r}, streams={list(self.streams)})"

    def time_range(self) -> tuple[float, float]:
        """Earliest and latest ``t`` over all streams."""
        lo = min((s.t[0] for s in self.streams.values()), default=math.nan)
        hi = max((s.t[-1] for s in self.streams.values()), default=math.nan)
        return float(lo), float(hi)

    def equals(self, other: Flight) -> bool:
        """Same metadata and identical streams (see :meth:`Stream.equals`)."""
        return (
            dataclasses.asdict(self.meta) == dataclasses.asdict(other.meta)
            and list(self.streams) == list(other.streams)
            and all(s.equals(other.streams[k]) for k, s in self.streams.items())
        )

    # ------------------------------------------------------------------ disk
    def write(self, folder: str | os.PathLike, force: bool = False) -> Path:
        """Write the flight as ``folder/<stream>.parquet``, atomically.

        The files are written into a temporary sibling folder which is then moved in one
        step (:func:`windcli.atomic.publish_dir`), so a crash never leaves a half-written
        flight and of two runs writing ``folder`` at once only one wins (the other gets
        :class:`~windcli.atomic.OutputExists`, exit code 2). An existing folder is replaced
        only with ``force``, only if it is a flight folder (or empty), and by a swap that
        never leaves ``folder`` missing. A symlinked ``folder`` is followed: the folder it
        points to is replaced and the link kept. Leftovers of killed writes are removed
        first (:func:`windcli.atomic.clean_stale`). Over-long metadata texts are cut in
        this flight too (:meth:`bound_metadata`), so what it shows is what was written.
        File-system errors are :class:`~windcli.atomic.OutputError`. Returns ``folder``.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        folder = Path(folder)
        # where a link points: the swap happens there, on the target's file system
        real = Path(os.path.realpath(folder)) if folder.is_symlink() else folder
        check_writable(real)
        if os.path.lexists(real):
            if not force:
                raise OutputExists(folder)
            if not (is_flight_folder(real) or real.is_dir() and not any(real.iterdir())):
                raise OutputError(
                    folder, "exists and is not a flight folder: not replaced (remove it first)"
                )
        for name in self.streams:
            why = _bad_stream_name(name)
            if why:
                raise OutputError(folder, f"stream {shorten(repr(name), 60)} {why}")
        self.bound_metadata()
        try:
            real.parent.mkdir(parents=True, exist_ok=True)
            clean_stale(real)
            tmp = make_tmp_dir(real)
        except OSError as e:
            raise output_error(folder, e) from None
        try:
            meta_json = self.meta.to_json()

            def write_one(item):
                name, s = item
                fields = [
                    pa.field(k, pa.from_numpy_dtype(v.dtype), metadata={"unit": s.units[k]})
                    for k, v in s.columns.items()
                ]
                schema = pa.schema(
                    fields,
                    metadata={
                        "windcli.flight": meta_json,
                        "windcli.stream": json.dumps({"name": name, "attrs": s.attrs}),
                        "windcli.schema_version": str(SCHEMA_VERSION),
                    },
                )
                table = pa.Table.from_arrays(
                    [pa.array(v) for v in s.columns.values()], schema=schema
                )
                # Float columns (sensor samples: nearly every value distinct) without the
                # dictionary pyarrow tries first and drops, byte-stream-split so that zstd
                # finds the repeated sign/exponent bytes; level 1. On the 100 MB benchmark
                # log: 0.26 s and 31 MB, against 0.62 s and 39 MB with the defaults.
                floats = [k for k, v in s.columns.items() if v.dtype.kind == "f"]
                others = [k for k in s.columns if k not in floats]
                pq.write_table(
                    table,
                    tmp / f"{name}.parquet",
                    compression="zstd",
                    compression_level=1,
                    use_dictionary=others,
                    use_byte_stream_split=floats or False,
                )

            # the stream files in threads: pyarrow encodes and compresses without the GIL
            # (100 MB log: 0.94 s one by one at level 3, 0.3-0.6 s now on 2 cores)
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
                list(pool.map(write_one, self.streams.items()))
            order = json.dumps(list(self.streams))
            (tmp / "streams.json").write_text(order + "\n")
            publish_dir(tmp, real, replace=force)
        except OSError as e:
            raise output_error(folder, e) from None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # gone already when published
        return folder

    @classmethod
    def read(cls, folder: str | os.PathLike, columns: Sequence[str] | None = None) -> Flight:
        """Read a flight folder written by :meth:`write` (``columns``: only these, of every
        stream that has them, and ``t``).

        The folder may come from anywhere and is data, never trusted: ``streams.json`` must
        list plain stream names whose files lie inside the folder; the metadata is parsed
        with type checks and bounds (:meth:`FlightMeta.from_json`, :func:`bounded`), a bad
        entry ignored with a warning; time is cleaned as the readers clean it
        (:meth:`add_columns`: rows with a missing, repeated or backward ``t`` dropped and
        counted). A folder that cannot be read is a LogError naming the file at fault.
        """
        folder = Path(folder)
        files = {n: folder / f"{n}.parquet" for n in _stream_names(folder)}
        return cls._from_files(files, columns)

    @classmethod
    def read_file(cls, path: str | os.PathLike, columns: Sequence[str] | None = None) -> Flight:
        """One stream file (a flight folder's ``NAME.parquet``, a ``*_truth.parquet`` of
        ``windcli simulate``, an estimates file) as a one-stream Flight, with the checks of
        :meth:`read`; the stream keeps the name it was written with (else the file stem).
        ``columns``: read only these (those the file has, and ``t``), e.g. the few of a
        simulator's truth that compare needs out of its forty."""
        return cls._from_files({None: Path(path)}, columns)

    @classmethod
    def _from_files(
        cls, files: dict[str | None, Path], columns: Sequence[str] | None = None
    ) -> Flight:
        """The Flight of stream files ``name -> path`` (name None: the one in the file)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = {}
        paths = {}
        for name, path in files.items():
            try:
                want = None
                if columns is not None:
                    have = pq.read_schema(path).names
                    want = [c for c in dict.fromkeys(["t", *columns]) if c in have]
                table = pq.read_table(path, columns=want)
            except (OSError, pa.ArrowException, ValueError) as e:
                problem = f"is not a readable stream file ({shorten(str(e), 200)})"
                raise LogError(path, problem) from None
            if name is None:
                name = _written_name(table.schema.metadata or {}) or path.stem
            tables[name], paths[name] = table, path
        flight = cls()
        for table in tables.values():  # the flight metadata of the first file that has it
            md = table.schema.metadata or {}
            if b"windcli.flight" in md:
                flight.meta = FlightMeta.from_json(md[b"windcli.flight"].decode(errors="replace"))
                break
        for name, table in tables.items():
            path = paths[name]
            md = table.schema.metadata or {}
            notes: list[str] = []
            attrs = _stream_attrs(md.get(b"windcli.stream"), name, notes)
            units = {}
            for f in table.schema:
                unit = (f.metadata or {}).get(b"unit", b"").decode(errors="replace")
                units[f.name] = bounded(unit, f"{name} unit", notes)
            try:
                # copies: arrow's zero-copy views are read-only, and users edit columns in place
                cols = {c: np.array(table.column(c).to_numpy()) for c in table.column_names}
                flight.add_columns(name, cols, units, attrs, why="in the flight folder")
            except (pa.ArrowException, ValueError, TypeError) as e:
                problem = f"is not a stream file of windcli ({shorten(str(e), 200)})"
                raise LogError(path, problem) from None
            for n in notes:
                flight.warn(n)
        return flight


def _stream_names(folder: Path) -> list[str]:
    """The stream names of a flight folder: its ``streams.json``, else its Parquet files.

    Every name must be a plain file name (:func:`_bad_stream_name`) and its file must lie in
    the folder (no link out of it): a crafted ``streams.json`` naming ``../../other/imu``
    would otherwise read any Parquet file on the machine.
    """
    order = folder / "streams.json"
    if order.exists():
        try:
            with open(order, "rb") as fh:
                raw = fh.read((1 << 20) + 1)  # a list of names: a few hundred bytes
            names = json.loads(raw) if len(raw) <= 1 << 20 else None
        except (OSError, ValueError, RecursionError) as e:
            problem = f"is not a JSON list of stream names ({shorten(str(e), 80)})"
            raise LogError(order, problem) from None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise LogError(order, "is not a JSON list of stream names")
        for n in names:
            why = _bad_stream_name(n)
            if why:
                raise LogError(
                    order,
                    f"names stream {shorten(repr(n), 60)}, which {why}: only files inside "
                    "the folder are read",
                )
    else:
        names = sorted(p.stem for p in folder.glob("*.parquet"))
    if not names:
        raise LogError(folder, "no stream files (*.parquet) in this folder")
    inside = folder.resolve()
    for n in names:
        p = folder / f"{n}.parquet"
        if p.is_symlink() and p.resolve().parent != inside:
            raise LogError(p, "is a link to a file outside the flight folder: not read")
    return list(dict.fromkeys(names))


def _written_name(md: dict) -> str | None:
    """The stream name a file's ``windcli.stream`` metadata gives, if a plain one."""
    try:
        name = json.loads(md.get(b"windcli.stream", b"{}").decode(errors="replace")).get("name")
    except (ValueError, RecursionError, AttributeError):
        return None
    return name if isinstance(name, str) and _bad_stream_name(name) is None else None


def _stream_attrs(raw: bytes | None, name: str, notes: list[str]) -> dict[str, Any]:
    """The ``attrs`` of a stream file's ``windcli.stream`` metadata, checked and bounded."""
    if raw is None:
        return {}
    try:
        info = json.loads(raw.decode(errors="replace"))
    except (ValueError, RecursionError):
        info = None
    attrs = info.get("attrs", {}) if isinstance(info, dict) else None
    if not isinstance(attrs, dict):
        notes.append(f"stream {name!r}: its attributes are not a JSON object: ignored")
        return {}
    return bounded(attrs, f"{name} attrs", notes)


def is_flight_folder(path: str | os.PathLike) -> bool:
    """True if ``path`` is a folder written by :meth:`Flight.write` (its ``streams.json``),
    or a folder of Parquet stream files alone; a folder of logs that holds Parquet files
    among them (``sample_logs/`` with its truth files) is not one flight."""
    p = Path(path)
    if not p.is_dir():
        return False
    if (p / "streams.json").exists():
        return True
    files = [f for f in p.iterdir() if not f.name.startswith(".") and f.is_file()]
    return bool(files) and all(f.suffix == ".parquet" for f in files)


def _bad_stream_name(name: Any) -> str | None:
    """Why ``name`` cannot be a stream's file name in a flight folder (None when it can).

    A stream ``name`` is the file ``name.parquet`` inside the folder: a path separator, a
    ``..`` or a leading dot would reach outside it (or hide the file).
    """
    if not isinstance(name, str) or not name:
        return "is not a name"
    if "/" in name or "\\" in name or "\0" in name or name.startswith("."):
        return "is not a plain file name (a path, or hidden)"
    if len(name.encode()) > 200:
        return "has a name too long for a file"
    return None


def clean_time(columns: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Make ``t`` finite and strictly increasing by dropping the offending rows.

    Dropped are rows whose time is not finite; isolated time stamps that jump far ahead of
    both neighbours (one corrupted record would otherwise hide every later row); and rows that
    repeat the previous time or go back before the latest time kept (a clock jump or a
    corrupted record). Returns the cleaned columns and the number of rows dropped.
    """
    t = np.asarray(columns["t"], dtype=np.float64)
    finite = np.isfinite(t)
    if finite.all() and (len(t) < 2 or np.all(np.diff(t) > 0)):
        return columns, 0
    keep = finite.copy()
    if len(t) >= 3:
        tf = t[finite]
        spike = np.zeros(len(tf), bool)
        # ahead of the next sample by far more than the gap between its neighbours: a
        # corrupted stamp, not a late neighbour (that case is the "goes back" rule below)
        gap = tf[2:] - tf[:-2]
        spike[1:-1] = (gap > 0) & (tf[1:-1] - tf[2:] > 10.0 * gap)
        keep[np.flatnonzero(finite)[spike]] = False
    # keep a row only if its time exceeds every earlier kept time
    tk = np.where(keep, t, -np.inf)
    prev_max = np.maximum.accumulate(np.concatenate([[-np.inf], tk[:-1]]))
    keep &= tk > prev_max
    return {k: np.asarray(v)[keep] for k, v in columns.items()}, int(len(t) - keep.sum())


def summary_rows(flight: Flight) -> list[dict[str, Any]]:
    """Per-stream summary: name, rows, rate (Hz), duration (s), columns."""
    return [
        {
            "stream": name,
            "rows": len(s),
            "rate_hz": s.rate(),
            "duration_s": s.duration(),
            "columns": [c for c in s.columns if c != "t"],
        }
        for name, s in flight.streams.items()
    ]
