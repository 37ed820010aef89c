"""ArduPilot DataFlash logs (``.bin``): decoded with the log's own FMT records, vectorised.

A DataFlash log is a sequence of packed little-endian records ``A3 95 <type> <body>``. The
``FMT`` records (type 128, 89 bytes, ``BBnNZ``) say, for every other type, its name, total
length, format characters and column labels. Nothing else about the layout is assumed: 3.x
logs (``TimeMS``, ``IMU2``/``MAG2`` messages, ``CURR``, the 3.1 GPS with ``TimeMS`` = GPS time
of week and ``T`` = boot ms) and 4.x logs (``TimeUS``, instance columns ``I``/``C``/``Instance``)
are read by the same code.

How it is fast
--------------
1. Every ``A3 95`` pair in the file is found with numpy (the *candidates*), and each
   candidate's record length comes from the FMT in effect for its type at that offset.
2. The record chain is walked like pymavlink does (a record ends where the next begins; on a
   mismatch, skip to the next candidate), but in runs: where every candidate's end is the
   next candidate's start, the whole run is accepted at once, so the Python loop only turns
   at irregularities (a false ``A3 95`` inside a payload, garbage, a truncated record).
3. The records of one FMT are fixed-size structs: their byte rows are gathered into an
   ``(n, length)`` uint8 array and viewed as a numpy structured dtype, one message type at a
   time, and only for the types that become streams.
"""

from __future__ import annotations

import bisect
import math
import mmap
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.geometry import geodetic_to_ned, gps_to_unix
from windcli.io.motors import add_motors

NAME = "dataflash"
DESCRIPTION = "ArduPilot DataFlash binary log (.bin), 3.x and 4.x, decoded with its own FMT records"

HEAD1 = 0xA3
HEAD2 = 0x95
FMT_TYPE = 0x80
FMT_LENGTH = 89

#: format character -> (numpy dtype, element shape, scale pymavlink applies or None)
FORMAT_CHARS: dict[str, tuple[str, tuple[int, ...], float | None]] = {
    "a": ("<i2", (32,), None),
    "b": ("i1", (), None),
    "B": ("u1", (), None),
    "h": ("<i2", (), None),
    "H": ("<u2", (), None),
    "i": ("<i4", (), None),
    "I": ("<u4", (), None),
    "q": ("<i8", (), None),
    "Q": ("<u8", (), None),
    "f": ("<f4", (), None),
    "d": ("<f8", (), None),
    "g": ("<f2", (), None),
    "n": ("S4", (), None),
    "N": ("S16", (), None),
    "Z": ("S64", (), None),
    "c": ("<i2", (), 0.01),
    "C": ("<u2", (), 0.01),
    "e": ("<i4", (), 0.01),
    "E": ("<u4", (), 0.01),
    "L": ("<i4", (), 1e-7),
    "M": ("u1", (), None),
}
_VALID_CHARS = frozenset(FORMAT_CHARS)

# columns that carry the sensor / EKF-core instance in 4.x logs
_INSTANCE_COLUMNS = ("I", "Instance", "Inst", "C", "Core")

# firmware name in MSG / VER text -> vehicle type
_FIRMWARE_RE = re.compile(
    r"(ArduPlane|ArduCopter|ArduRover|ArduSub|Rover|Blimp|AntennaTracker|"
    r"APM:Plane|APM:Copter|APM:Rover|APM:Sub)\b[^\x00]*"
)
_VEHICLE = {
    "ArduPlane": "fixedwing",
    "APM:Plane": "fixedwing",
    "ArduCopter": "multirotor",
    "APM:Copter": "multirotor",
    "ArduRover": "rover",
    "Rover": "rover",
    "APM:Rover": "rover",
    "ArduSub": "submarine",
    "APM:Sub": "submarine",
    "Blimp": "blimp",
    "AntennaTracker": "tracker",
}

_CHUNK = 1 << 24  # bytes per step of the candidate search (bounds its temporary memory)


# ---------------------------------------------------------------------------- detection
def _fmt_record_plausible(rec: bytes) -> bool:
    """A 89-byte candidate FMT record whose name and format characters make sense."""
    if len(rec) < FMT_LENGTH or rec[:3] != bytes((HEAD1, HEAD2, FMT_TYPE)):
        return False
    length = rec[4]
    name = rec[5:9].split(b"\0", 1)[0]
    fmt = rec[9:25].split(b"\0", 1)[0]
    if length < 3 or not name or not fmt:
        return False
    if not all(0x20 < c < 0x7F for c in name):
        return False
    return all(chr(c) in _VALID_CHARS for c in fmt)


def detect(path: Path, head: bytes) -> int:
    """Confidence (0..100) that ``head`` starts a DataFlash log.

    100 when the file starts with a FMT record (``A3 95 80``); 80 (60) when at least three
    (one) plausible FMT records appear in the first bytes; otherwise 0. Never raises.
    """
    try:
        if head[:3] == bytes((HEAD1, HEAD2, FMT_TYPE)) and _fmt_record_plausible(head[:89]):
            return 100
        if head[:3] == bytes((HEAD1, HEAD2, FMT_TYPE)):
            return 90
        n = 0
        start = 0
        marker = bytes((HEAD1, HEAD2, FMT_TYPE))
        while n < 3:
            i = head.find(marker, start)
            if i < 0:
                break
            if _fmt_record_plausible(head[i : i + FMT_LENGTH]):
                n += 1
            start = i + 1
        if n == 0:
            return 0
        score = 80 if n >= 3 else 60
        if str(path).lower().endswith((".bin", ".log")):
            score += 5  # the extension only breaks ties
        return score
    except Exception:  # detection must never raise
        return 0


# ---------------------------------------------------------------------------- formats
@dataclass
class _Format:
    """One distinct FMT definition."""

    type: int
    length: int
    name: str
    format: str
    labels: list[str]
    dtype: np.dtype | None  # whole record (3-byte header included); None: cannot decode
    fields: list[str]  # dtype field of each label
    problem: str = ""


def _make_format(mtype: int, length: int, name: str, fmt: str, cols: str) -> _Format:
    labels = [c.strip() for c in cols.split(",")] if cols.strip() else []
    labels = labels[: len(fmt)]
    labels += [f"f{i}" for i in range(len(labels), len(fmt))]
    seen: dict[str, int] = {}
    for i, lab in enumerate(labels):  # duplicated labels would make an ambiguous table
        if not lab or lab in seen:
            labels[i] = f"{lab or 'f'}_{i}"
        seen[labels[i]] = i
    names, formats, offsets = ["_h1", "_h2", "_type"], ["u1", "u1", "u1"], [0, 1, 2]
    off = 3
    fields = []
    for i, ch in enumerate(fmt):
        dt, shape, _ = FORMAT_CHARS[ch]
        f = f"c{i}"
        fields.append(f)
        names.append(f)
        formats.append((dt, shape) if shape else dt)
        offsets.append(off)
        off += np.dtype((dt, shape) if shape else dt).itemsize
    if off != length:
        return _Format(
            mtype,
            length,
            name,
            fmt,
            labels,
            None,
            fields,
            f"FMT says {length} bytes but format {fmt!r} needs {off}",
        )
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": length})
    return _Format(mtype, length, name, fmt, labels, dtype, fields)


def _cstr(b: bytes) -> str:
    return b.split(b"\0", 1)[0].decode("ascii", "replace")


_FMT_BODY = np.dtype(
    {
        "names": ["type", "length", "name", "format", "columns"],
        "formats": ["u1", "u1", "S4", "S16", "S64"],
        "offsets": [3, 4, 5, 9, 25],
        "itemsize": FMT_LENGTH,
    }
)


# ---------------------------------------------------------------------------- the log
class _Log:
    """Record index of one DataFlash file plus lazy, vectorised decoding by message name."""

    def __init__(self, data: np.ndarray, progress: Callable[[float], None] | None):
        self.d = data
        self.n_bytes = len(data)
        self.progress = progress
        self.warnings: list[str] = []
        self.skipped = 0
        self.formats: list[_Format] = []
        self._build_index()

    # .................................................................. indexing
    def _report(self, frac: float) -> None:
        if self.progress is not None:
            self.progress(min(max(frac, 0.0), 1.0))

    def _candidates(self) -> np.ndarray:
        """Offsets of every ``A3 95`` pair (sorted), found chunk by chunk."""
        d = self.d
        n = self.n_bytes
        out = []
        for s in range(0, max(n - 1, 0), _CHUNK):
            e = min(s + _CHUNK, n - 1)
            a = np.flatnonzero(d[s:e] == HEAD1)
            a += s
            out.append(a[d[a + 1] == HEAD2])
            self._report(0.25 * e / n)
        return np.concatenate(out) if out else np.zeros(0, np.int64)

    def _read_fmts(self, cand: np.ndarray, ctype: np.ndarray):
        """The plausible FMT records among the candidates: offsets, types, lengths, format ids."""
        n = self.n_bytes
        fpos = cand[(ctype == FMT_TYPE) & (cand + FMT_LENGTH <= n)]
        if len(fpos) == 0:
            return fpos, fpos, fpos, fpos
        rows = np.lib.stride_tricks.sliding_window_view(self.d, FMT_LENGTH)[fpos]
        body = rows.view(_FMT_BODY).reshape(-1)
        ok = (body["type"] != FMT_TYPE) & (body["length"] >= 3)
        first = rows[:, 5]
        ok &= (first > 0x20) & (first < 0x7F)
        fpos, rows = fpos[ok], rows[ok]
        # identical FMT records (repeated definitions, or a flood of garbage) are parsed once
        keys = np.ascontiguousarray(rows[:, 3:]).view(np.dtype((np.void, FMT_LENGTH - 3)))
        uniq, inverse = np.unique(keys.reshape(-1), return_inverse=True)
        sig_of_unique = np.full(len(uniq), -1, np.int64)
        sigs: dict[tuple, int] = {}
        for u, raw in enumerate(uniq):
            rec = bytes(raw)
            mtype, length = rec[0], rec[1]
            name, fmt, cols = _cstr(rec[2:6]), _cstr(rec[6:22]), _cstr(rec[22:86])
            if not name or not fmt or not all(c in _VALID_CHARS for c in fmt):
                continue
            if not all(0x20 < ord(c) < 0x7F for c in name):
                continue
            key = (mtype, length, name, fmt, cols)
            if key not in sigs:
                sigs[key] = len(self.formats)
                self.formats.append(_make_format(mtype, length, name, fmt, cols))
            sig_of_unique[u] = sigs[key]
        sig = sig_of_unique[inverse.reshape(-1)]
        keep = sig >= 0
        fpos, sig = fpos[keep], sig[keep]
        ftype = np.array([self.formats[s].type for s in sig], np.int64)
        flen = np.array([self.formats[s].length for s in sig], np.int64)
        return fpos, ftype, flen, sig

    def _build_index(self) -> None:
        d = self.d
        n = self.n_bytes
        cand = self._candidates()
        ctype = d[np.minimum(cand + 2, n - 1)] if len(cand) else np.zeros(0, np.uint8)
        if len(cand):
            has_type = cand + 2 < n
            cand, ctype = cand[has_type], ctype[has_type]
        fpos, ftype, flen, fsig = self._read_fmts(cand, ctype)
        if len(fpos) == 0:
            raise _NoFormats()
        self._report(0.3)
        # A definition only counts if its own FMT record is on the record chain; a FMT-like
        # byte pattern inside some payload must not redefine a type. Repeat until stable.
        for _ in range(6):
            if len(fpos) == 0:
                raise _NoFormats()
            path, clen, csig = self._walk(cand, ctype, fpos, ftype, flen, fsig)
            rp = cand[path]  # sorted, like fpos: membership by binary search
            i = np.minimum(np.searchsorted(rp, fpos), max(len(rp) - 1, 0))
            on = rp[i] == fpos if len(rp) else np.zeros(len(fpos), bool)
            if on.all():
                break
            fpos, ftype, flen, fsig = fpos[on], ftype[on], flen[on], fsig[on]
        if len(fpos) == 0:
            raise _NoFormats()
        self.rec_pos = cand[path]
        self.rec_len = clen[path]
        self.rec_sig = csig[path]
        self._account_gaps()
        self._report(0.5)
        self._by_name: dict[str, list[int]] = {}
        for i, f in enumerate(self.formats):
            self._by_name.setdefault(f.name, []).append(i)
        counts = np.bincount(self.rec_sig[self.rec_sig >= 0], minlength=len(self.formats))
        self.counts: dict[str, int] = {}
        self.decodable: set[str] = set()
        for i, f in enumerate(self.formats):
            if counts[i]:
                self.counts[f.name] = self.counts.get(f.name, 0) + int(counts[i])
                if f.dtype is not None:
                    self.decodable.add(f.name)
                else:  # stepped over with the FMT's length, like pymavlink
                    self.warnings.append(f"{f.name}: {counts[i]} records not decoded ({f.problem})")
                    self.skipped += int(counts[i])
        n_fmt = int(np.sum(self.rec_sig == -2))
        if n_fmt:
            self.counts["FMT"] = n_fmt

    def _walk(self, cand, ctype, fpos, ftype, flen, fsig):
        """The record chain: indices into ``cand`` of the records pymavlink would read.

        Returns the chain and, for every candidate, its length and format id (-1 unknown,
        -2 the FMT type itself).
        """
        n = self.n_bytes
        # the FMT in effect for a candidate: the latest definition of its type before it.
        # Nearly every type is defined once, so a 256-entry table does; types defined again
        # later in the log (concatenated logs) get a per-type search.
        first_pos = np.full(256, n, np.int64)
        table_len = np.zeros(256, np.int16)
        table_sig = np.full(256, -1, np.int32)
        redefined = []
        for t in np.unique(ftype).tolist():
            k = np.flatnonzero(ftype == t)  # fpos is sorted, so k[0] is the first definition
            first_pos[t], table_len[t], table_sig[t] = fpos[k[0]], flen[k[0]], fsig[k[0]]
            if len(k) > 1 and (np.any(flen[k] != flen[k[0]]) or np.any(fsig[k] != fsig[k[0]])):
                redefined.append((t, k))
        before = cand <= first_pos[ctype]  # not yet defined (or the FMT record itself)
        clen = table_len[ctype]
        clen[before] = 0
        csig = table_sig[ctype]
        csig[before] = -1
        del before
        for t, k in redefined:
            m = np.flatnonzero(ctype == t)
            j = np.searchsorted(fpos[k], cand[m], side="left") - 1
            ok = j >= 0
            clen[m[ok]] = flen[k][j[ok]]
            csig[m[ok]] = fsig[k][j[ok]]
        is_fmt = ctype == FMT_TYPE
        clen[is_fmt] = FMT_LENGTH
        csig[is_fmt] = -2
        del is_fmt
        valid = (clen >= 3) & (cand + clen <= n)
        idx = np.flatnonzero(valid)
        vpos = cand[idx]
        vend = vpos + clen[idx]
        m = len(idx)
        if m == 0:
            return idx, clen, csig
        # successor: the first candidate at or after the record's end (resync if not equal)
        succ = np.searchsorted(vpos, vend, side="left")
        brk = np.flatnonzero(succ != np.arange(1, m + 1))
        brk_l = brk.tolist()
        succ_brk = succ[brk].tolist()
        nb = len(brk_l)
        starts, ends = [], []
        k, j = 0, 0
        while k < m:
            j = bisect.bisect_left(brk_l, k, j)
            if j >= nb:  # cannot happen (the last candidate always ends the chain), but be safe
                starts.append(k)
                ends.append(m - 1)
                break
            starts.append(k)
            ends.append(brk_l[j])
            k = succ_brk[j]
        mark = np.zeros(m + 1, np.int32)
        np.add.at(mark, np.asarray(starts), 1)
        np.add.at(mark, np.asarray(ends) + 1, -1)
        on = np.cumsum(mark[:-1]) > 0
        return idx[on], clen, csig

    def _account_gaps(self) -> None:
        """Count the bytes that belong to no record (garbage, truncated records)."""
        pos, end = self.rec_pos, self.rec_pos + self.rec_len
        if len(pos) == 0:
            return
        gaps = np.concatenate([[pos[0]], pos[1:] - end[:-1], [self.n_bytes - end[-1]]])
        bad = gaps > 0
        n_gaps = int(bad.sum())
        if n_gaps:
            nbytes = int(gaps[bad].sum())
            self.skipped += n_gaps
            where = []
            if gaps[0] > 0:
                where.append(f"{int(gaps[0])} at the start")
            if gaps[-1] > 0:
                where.append(f"{int(gaps[-1])} at the end, a truncated record or padding")
            mid = n_gaps - int(gaps[0] > 0) - int(gaps[-1] > 0)
            if mid:
                where.append(f"{mid} stretch(es) in the middle")
            self.warnings.append(
                f"skipped {nbytes} bytes that form no complete record ({', '.join(where)}); "
                "resynchronised on the next record header"
            )

    # .................................................................. decoding
    def has(self, name: str) -> bool:
        return self.counts.get(name, 0) > 0

    def labels(self, name: str) -> list[str]:
        for i in self._by_name.get(name, []):
            return self.formats[i].labels
        return []

    def _positions(self, name: str) -> list[tuple[_Format, np.ndarray]]:
        """(format, record offsets) for each decodable definition of ``name``."""
        out = []
        for sid in self._by_name.get(name, []):
            pos = self.rec_pos[self.rec_sig == sid]
            if len(pos) == 0:
                continue
            f = self.formats[sid]
            if f.dtype is None:  # reported once by _build_index
                continue
            out.append((f, pos))
        return out

    def _column_at(self, f: _Format, pos: np.ndarray, label: str) -> np.ndarray:
        """One scalar column of the records at ``pos``, read without gathering the records."""
        fld = f.fields[f.labels.index(label)]
        dt, off = f.dtype.fields[fld][:2]
        raw = np.lib.stride_tricks.sliding_window_view(self.d, dt.itemsize)[pos + off]
        return raw.view(dt).reshape(-1)

    def _decode(self, f: _Format, pos: np.ndarray, want, convert) -> dict[str, np.ndarray]:
        arr = np.lib.stride_tricks.sliding_window_view(self.d, f.length)[pos]
        arr = arr.view(f.dtype).reshape(-1)
        cols = {}
        for lab, fld, ch in zip(f.labels, f.fields, f.format, strict=True):
            if want is not None and lab not in want:
                continue
            v = _scaled(arr[fld], ch)
            if convert is not None:
                v = convert(lab, ch, v)
            cols[lab] = v
        return cols

    def tables(
        self,
        name: str,
        want: list[str] | None = None,
        convert: Callable[[str, str, np.ndarray], np.ndarray] | None = None,
        split: str | None = None,
    ) -> dict[int | None, dict[str, np.ndarray]]:
        """Columns of message ``name`` with pymavlink's scalings, in file order, by instance.

        ``want`` limits the columns decoded; ``convert(label, format_char, values)`` may
        change a column per definition (units that depend on the format character);
        ``split`` names the instance column: the records are split by its value before they
        are gathered (key ``None`` where a definition has no such column).
        """
        pieces: dict[int | None, list] = {}
        for f, pos in self._positions(name):
            if split is None or split not in f.labels:
                pieces.setdefault(None, []).append((pos, self._decode(f, pos, want, convert)))
                continue
            inst = _i64(self._column_at(f, pos, split))
            if len(inst) and inst.min() >= 0 and inst.max() < 65536:
                values = np.flatnonzero(np.bincount(inst))  # cheaper than a sort
            else:
                values = np.unique(inst)
            for k in values.tolist():
                p = pos[inst == k]
                pieces.setdefault(int(k), []).append((p, self._decode(f, p, want, convert)))
        return {k: self._merge(name, v) for k, v in pieces.items()}

    def table(self, name: str, want=None, convert=None) -> dict[str, np.ndarray] | None:
        """All records of ``name`` as one table (see :meth:`tables`), or None."""
        return self.tables(name, want, convert).get(None)

    def _merge(self, name: str, pieces) -> dict[str, np.ndarray]:
        if len(pieces) == 1:
            return pieces[0][1]
        common = [k for k in pieces[0][1] if all(k in p[1] for p in pieces[1:])]
        if len(common) < max(len(p[1]) for p in pieces):
            self.warnings.append(
                f"{name} is defined {len(pieces)} ways in this log; kept the columns they share"
            )
        pos = np.concatenate([p[0] for p in pieces])
        order = np.argsort(pos, kind="stable")
        out = {}
        for k in common:
            try:
                out[k] = np.concatenate([p[1][k] for p in pieces])[order]
            except (TypeError, ValueError):  # incompatible kinds (string vs number)
                continue
        return out


class _NoFormats(Exception):
    pass


def _scaled(v: np.ndarray, ch: str) -> np.ndarray:
    scale = FORMAT_CHARS[ch][2]
    if scale is not None:
        # exactly pymavlink's arithmetic: divide by 1/scale (100.0, 9999999.999999998)
        return v.astype(np.float64) / (1.0 / scale)
    return np.ascontiguousarray(v)


def _strings(v: np.ndarray) -> list[str]:
    """Decode a bytes column (NUL padded) to str, each distinct value once."""
    if v.dtype.kind != "S" or v.ndim != 1:  # a corrupted FMT made it a number
        return [""] * len(v)
    uniq, inv = np.unique(v, return_inverse=True)
    dec = [_cstr(bytes(u)) for u in uniq]
    return [dec[i] for i in inv.reshape(-1)]


# ---------------------------------------------------------------------------- helpers
def _f64(v) -> np.ndarray:
    """A numeric column as float64; NaN where a (corrupted) FMT made it text or an array."""
    a = np.asarray(v)
    if a.dtype.kind not in "biuf" or a.ndim != 1:
        return np.full(len(a), np.nan)
    return a.astype(np.float64)


def _i64(v) -> np.ndarray:
    """An integer column (fix, counts, week, instance) as int64; 0 where it is not numeric."""
    a = np.asarray(v)
    if a.dtype.kind not in "biuf" or a.ndim != 1:
        return np.zeros(len(a), np.int64)
    if a.dtype.kind == "f":
        a = np.clip(np.nan_to_num(a.astype(np.float64)), -(2.0**62), 2.0**62)
    return a.astype(np.int64)


def _time(tab: dict[str, np.ndarray], gps_style: bool = False) -> np.ndarray | None:
    """Seconds since boot: TimeUS, or the 3.1 GPS ``T`` (boot ms), or TimeMS."""
    if "TimeUS" in tab:
        return _f64(tab["TimeUS"]) * 1e-6
    if gps_style and "T" in tab and "TimeMS" in tab:
        return _f64(tab["T"]) * 1e-3
    if "TimeMS" in tab:
        return _f64(tab["TimeMS"]) * 1e-3
    return None


def _instance_column(labels) -> str | None:
    for c in _INSTANCE_COLUMNS:
        if c in labels:
            return c
    return None


def _sensor_tables(
    log: _Log, base: str, extra: dict[str, int], want: list[str] | None = None, convert=None
):
    """[(instance, source message, table)] for a sensor logged as ``base`` with an instance
    column (4.x) or as separate messages ``extra`` = {"IMU2": 1, "IMU3": 2} (3.x)."""
    out: list[tuple[int, str, dict]] = []
    seen: set[int] = set()
    for msg, default in [(base, 0), *extra.items()]:
        if not log.has(msg):
            continue
        ic = _instance_column(log.labels(msg))
        w = None if want is None else list(want)
        for inst, sub in log.tables(msg, w, convert, split=ic).items():
            inst = default if inst is None else inst
            if inst in seen:
                log.warnings.append(f"{msg}: instance {inst} also logged elsewhere; ignored here")
                continue
            seen.add(inst)
            out.append((inst, msg, sub))
    out.sort(key=lambda x: x[0])
    return out


class _Builder:
    """Adds streams to the flight through :meth:`Flight.add_columns` (time cleaned, warned)."""

    def __init__(self, flight: Flight):
        self.flight = flight

    def add(self, name: str, cols: dict, units: dict | None = None, attrs: dict | None = None):
        if len(cols["t"]):
            self.flight.add_columns(name, cols, units, attrs, why="corrupted or repeated records")


def _named(base: str, items):
    """Stream names: the primary (instance 0, else the lowest) is ``base``, others base_k."""
    if not items:
        return []
    primary = 0 if any(i[0] == 0 for i in items) else items[0][0]
    out = []
    for inst, msg, tab in items:
        name = base if inst == primary else f"{base}_{inst}"
        out.append((name, inst, inst == primary, msg, tab))
    return out


# ---------------------------------------------------------------------------- streams
def _imu(log: _Log, b: _Builder) -> None:
    want = ["TimeUS", "TimeMS", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ", "T"]
    items = _sensor_tables(log, "IMU", {"IMU2": 1, "IMU3": 2}, want)
    for name, inst, primary, msg, tab in _named("imu", items):
        t = _time(tab)
        if t is None or not all(k in tab for k in ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ")):
            continue
        cols = {"t": t}
        for a in "XYZ":
            cols[f"gyro_{a.lower()}"] = _f64(tab[f"Gyr{a}"])
        for a in "XYZ":
            cols[f"accel_{a.lower()}"] = _f64(tab[f"Acc{a}"])
        if "T" in tab:
            cols["temperature"] = _f64(tab["T"])
        b.add(name, cols, attrs={"instance": inst, "primary": primary, "source": msg})


def _gps(log: _Log, b: _Builder, flight: Flight) -> None:
    items = _sensor_tables(log, "GPS", {"GPS2": 1})
    if not items:
        return
    acc = {inst: tab for inst, _, tab in _sensor_tables(log, "GPA", {"GPA2": 1})}
    named = _named("gps", items)
    origin = None
    for _name, _inst, primary, _msg, tab in named:
        if primary:
            origin = _gps_origin(tab)
    if origin is not None:
        flight.meta.origin = origin
    epochs = []
    for name, inst, primary, msg, tab in named:
        t = _time(tab, gps_style=True)
        if t is None or "Lat" not in tab:
            continue
        lon_key = "Lng" if "Lng" in tab else "Lon"
        if lon_key not in tab:
            continue
        n = len(t)
        nan = np.full(n, np.nan)
        lat, lon = _f64(tab["Lat"]), _f64(tab[lon_key])
        alt = _f64(tab["Alt"]) if "Alt" in tab else nan
        fix = _i64(tab["Status"]) if "Status" in tab else None
        cols = {"t": t, "lat": lat, "lon": lon, "alt": alt}
        with np.errstate(invalid="ignore"):
            if "Spd" in tab and "GCrs" in tab:
                spd = _f64(tab["Spd"])
                crs = np.radians(_f64(tab["GCrs"]))
                cols["vel_n"] = spd * np.cos(crs)
                cols["vel_e"] = spd * np.sin(crs)
            if "VZ" in tab:
                cols["vel_d"] = _f64(tab["VZ"])  # ArduPilot logs VZ positive down
            good = np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0))
            good &= (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
            if fix is not None:
                good &= fix >= 2
            if origin is not None:
                pn, pe, pd = nan.copy(), nan.copy(), nan.copy()
                if good.any():
                    a = np.where(np.isfinite(alt), alt, origin["alt"])
                    gn, ge, gd = geodetic_to_ned(
                        lat[good], lon[good], a[good], origin["lat"], origin["lon"], origin["alt"]
                    )
                    pn[good], pe[good], pd[good] = gn, ge, gd
                cols.update(pos_n=pn, pos_e=pe, pos_d=pd)
        if fix is not None:
            cols["fix"] = fix
        if "NSats" in tab:
            cols["num_sats"] = _i64(tab["NSats"])
        if "HDop" in tab:
            cols["hdop"] = _f64(tab["HDop"])
        if "Spd" in tab:
            cols["ground_speed"] = _f64(tab["Spd"])
        if "GCrs" in tab:
            cols["course"] = np.radians(_f64(tab["GCrs"]))
        week, tow = _gps_week_tow(tab)
        if week is not None:
            cols["gps_week"] = week
            cols["gps_tow"] = tow
            ok = (week > 0) & np.isfinite(tow) & np.isfinite(t)
            if fix is not None:
                ok &= fix >= 3
            if ok.any():
                idx = np.flatnonzero(ok)
                if len(idx) > 2000:  # gps_to_unix is per element; the median needs no more
                    idx = idx[np.linspace(0, len(idx) - 1, 2000).astype(np.int64)]
                epochs.append(gps_to_unix(week[idx], tow[idx]) - t[idx])
        if inst in acc:
            cols.update(_gps_accuracy(t, acc[inst]))
        b.add(name, cols, attrs={"instance": inst, "primary": primary, "source": msg})
    if epochs:
        e = np.concatenate(epochs)
        e = e[np.isfinite(e)]
        if len(e):
            epoch = float(np.median(e))
            if 315964800.0 <= epoch < 4.1e9:
                flight.meta.utc_epoch = epoch


def _gps_week_tow(tab):
    if "GWk" in tab and "GMS" in tab:
        return _i64(tab["GWk"]), _f64(tab["GMS"]) * 1e-3
    if "Week" in tab and "TimeMS" in tab:  # 3.1-era: TimeMS is the GPS time of week
        return _i64(tab["Week"]), _f64(tab["TimeMS"]) * 1e-3
    return None, None


def _gps_origin(tab) -> dict | None:
    if "Lat" not in tab or ("Lng" not in tab and "Lon" not in tab):
        return None
    lat = _f64(tab["Lat"])
    lon = _f64(tab["Lng" if "Lng" in tab else "Lon"])
    alt = _f64(tab["Alt"]) if "Alt" in tab else np.zeros(len(lat))
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & ((lat != 0) | (lon != 0))
    ok &= (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    if "Status" in tab:
        ok &= _i64(tab["Status"]) >= 3
    i = np.flatnonzero(ok)
    if len(i) == 0:
        return None
    i = int(i[0])
    return {"lat": float(lat[i]), "lon": float(lon[i]), "alt": float(alt[i])}


def _gps_accuracy(t: np.ndarray, gpa: dict) -> dict:
    """GPA accuracies on the GPS rows (same TimeUS; nearest within 0.1 s, else NaN)."""
    ta = _time(gpa)
    out = {}
    if ta is None or len(ta) == 0:
        return out
    order = np.argsort(ta, kind="stable")
    ta = ta[order]
    j = np.clip(np.searchsorted(ta, t), 1, max(len(ta) - 1, 1))
    j0 = np.clip(j - 1, 0, len(ta) - 1)
    j1 = np.clip(j, 0, len(ta) - 1)
    jn = np.where(np.abs(ta[j0] - t) <= np.abs(ta[j1] - t), j0, j1)
    close = np.abs(ta[jn] - t) <= 0.1
    for src, dst in (("HAcc", "h_acc"), ("VAcc", "v_acc"), ("SAcc", "s_acc")):
        if src in gpa:
            v = _f64(gpa[src])[order][jn]
            out[dst] = np.where(close, v, np.nan)
    return out


def _mag(log: _Log, b: _Builder) -> None:
    want = ["TimeUS", "TimeMS", "MagX", "MagY", "MagZ"]
    items = _sensor_tables(log, "MAG", {"MAG2": 1, "MAG3": 2}, want)
    for name, inst, primary, msg, tab in _named("mag", items):
        t = _time(tab)
        if t is None or not all(f"Mag{a}" in tab for a in "XYZ"):
            continue
        cols = {"t": t}
        for a in "XYZ":
            cols[f"mag_{a.lower()}"] = _f64(tab[f"Mag{a}"]) * 1e-3  # milligauss -> gauss
        b.add(name, cols, attrs={"instance": inst, "primary": primary, "source": msg})


def _baro(log: _Log, b: _Builder) -> None:
    want = ["TimeUS", "TimeMS", "Alt", "Press", "Temp", "CRt"]
    items = _sensor_tables(log, "BARO", {"BAR2": 1, "BAR3": 2}, want)
    for name, inst, primary, msg, tab in _named("baro", items):
        t = _time(tab)
        if t is None or "Press" not in tab:
            continue
        cols = {"t": t}
        if "Alt" in tab:
            cols["alt"] = _f64(tab["Alt"])
        cols["pressure"] = _f64(tab["Press"])
        if "Temp" in tab:
            cols["temperature"] = _f64(tab["Temp"])
        units = {}
        if "CRt" in tab:
            cols["climb_rate"] = _f64(tab["CRt"])
            units["climb_rate"] = "m/s"
        b.add(name, cols, units, {"instance": inst, "primary": primary, "source": msg})


def _attitude(log: _Log, b: _Builder) -> None:
    if not log.has("ATT"):
        return
    tab = log.table("ATT")
    if tab is None:
        return
    t = _time(tab)
    if t is None or not all(k in tab for k in ("Roll", "Pitch", "Yaw")):
        return
    cols = {"t": t}
    units = {}
    for k in ("Roll", "Pitch", "Yaw"):
        cols[k.lower()] = np.radians(_f64(tab[k]))
    for k in ("DesRoll", "DesPitch", "DesYaw"):
        if k in tab:
            c = f"{k[3:].lower()}_des"
            cols[c] = np.radians(_f64(tab[k]))
            units[c] = "rad"
    b.add("attitude", cols, units, {"source": "ATT", "frame": "autopilot estimate (AHRS)"})


def _motors(log: _Log, flight: Flight) -> None:
    if not log.has("RCOU"):
        return
    tab = log.table("RCOU")
    t = None if tab is None else _time(tab)
    if t is None:
        return
    pwm = {}
    for lab in tab:
        # C1.. (4.x), Chan1.. (some 3.x), Ch1.. (Copter 3.3): the channel's PWM in us
        m = re.fullmatch(r"(?:C|Ch|Chan)(\d+)", lab)
        if m:
            pwm[int(m.group(1))] = _f64(tab[lab])
    add_motors(flight, t, pwm, source="RCOU")


def _battery(log: _Log, b: _Builder) -> None:
    def volts_amps(lab: str, ch: str, v: np.ndarray) -> np.ndarray:
        # c/C/e/E are already scaled by 0.01 (-> V, A); f/d are V, A; raw integers are
        # centivolts / centiamps (3.x CURR)
        if lab in ("Volt", "VoltR", "Curr") and ch in "bBhHiIqQ":
            return _f64(v) * 0.01
        return v

    want = ["TimeUS", "TimeMS", "Volt", "Curr", "CurrTot", "Temp"]
    if log.has("BAT") or log.has("BAT2"):
        src = "BAT"
        items = _sensor_tables(log, "BAT", {"BAT2": 1}, want, volts_amps)
    elif log.has("CURR"):
        src = "CURR"
        items = _sensor_tables(log, "CURR", {"CUR2": 1}, want, volts_amps)
    else:
        return
    for name, inst, primary, msg, tab in _named("battery", items):
        t = _time(tab)
        if t is None or "Volt" not in tab:
            continue
        cols = {"t": t, "voltage": _f64(tab["Volt"])}
        if "Curr" in tab:
            cols["current"] = _f64(tab["Curr"])
        units = {}
        if "CurrTot" in tab:
            cols["consumed"] = _f64(tab["CurrTot"])
            units["consumed"] = "mAh"
        if "Temp" in tab and src == "BAT":
            cols["temperature"] = _f64(tab["Temp"])
        b.add(name, cols, units, {"instance": inst, "primary": primary, "source": msg})


def _airspeed(log: _Log, b: _Builder) -> None:
    want = ["TimeUS", "TimeMS", "Airspeed", "DiffPress", "Temp"]
    items = _sensor_tables(log, "ARSP", {"ASP2": 1}, want)
    for name, inst, primary, msg, tab in _named("airspeed", items):
        t = _time(tab)
        if t is None or "Airspeed" not in tab:
            continue
        cols = {"t": t, "airspeed": _f64(tab["Airspeed"])}
        if "DiffPress" in tab:
            cols["diff_pressure"] = _f64(tab["DiffPress"])
        if "Temp" in tab:
            cols["temperature"] = _f64(tab["Temp"])
        b.add(name, cols, attrs={"instance": inst, "primary": primary, "source": msg})


def _air_angles(log: _Log, b: _Builder) -> None:
    if not log.has("AOA"):
        return
    tab = log.table("AOA")
    if tab is None:
        return
    t = _time(tab)
    if t is None:
        return
    cols = {"t": t}
    if "AOA" in tab:
        cols["alpha"] = np.radians(_f64(tab["AOA"]))
    if "SSA" in tab:
        cols["beta"] = np.radians(_f64(tab["SSA"]))
    if len(cols) > 1:
        b.add("air_angles", cols, attrs={"source": "AOA"})


def _wind(log: _Log, b: _Builder, params: dict) -> None:
    order = ["XKF2", "NKF2", "EKF2"]
    if float(params.get("AHRS_EKF_TYPE", 3) or 3) == 2:
        order = ["NKF2", "XKF2", "EKF2"]  # the EKF the autopilot flew with comes first
    for msg in order:
        if not log.has(msg) or not {"VWN", "VWE"} <= set(log.labels(msg)):
            continue
        ic = "C" if "C" in log.labels(msg) else None
        by_core = log.tables(msg, ["TimeUS", "TimeMS", "VWN", "VWE"], split=ic)
        tab = by_core.get(0) if ic else by_core.get(None)
        if tab is None:
            continue
        t = _time(tab)
        if t is None or len(t) == 0:
            continue
        cols = {"t": t, "wind_n": _f64(tab["VWN"]), "wind_e": _f64(tab["VWE"])}
        b.add("wind_onboard", cols, attrs={"source": msg, "core": 0})
        return


def _parameters(log: _Log, flight: Flight) -> None:
    if not log.has("PARM"):
        return
    tab = log.table("PARM", ["Name", "Value"])
    if tab is None or "Name" not in tab or "Value" not in tab:
        return
    names = _strings(tab["Name"])
    values = _f64(tab["Value"]).tolist()
    params: dict = {}
    changed = 0
    for k, v in zip(names, values, strict=True):
        if not k:
            continue
        if k in params and params[k] != v and not (math.isnan(v) and math.isnan(params[k])):
            changed += 1
        params[k] = v
    flight.meta.parameters = params
    if changed:
        flight.meta.info["parameter_changes"] = changed


def _texts(log: _Log) -> list[tuple[float, str]]:
    out = []
    for msg, col in (("MSG", "Message"), ("VER", "FWS")):
        if not log.has(msg):
            continue
        tab = log.table(msg, ["TimeUS", "TimeMS", col])
        if tab is None or col not in tab:
            continue
        t = _time(tab)
        strs = _strings(tab[col])
        tt = t.tolist() if t is not None else [math.nan] * len(strs)
        out.extend(zip(tt, strs, strict=True))
    return out


def _vehicle(log: _Log, flight: Flight) -> None:
    texts = _texts(log)
    if texts:
        flight.meta.info["text_messages"] = [[t, s] for t, s in texts[:200]]
    params = flight.meta.parameters
    for _, s in texts:
        m = _FIRMWARE_RE.search(s)
        if m:
            flight.meta.info["firmware"] = m.group(0).strip()
            kind = _VEHICLE.get(m.group(1))
            if kind == "fixedwing" and float(params.get("Q_ENABLE", 0) or 0) > 0:
                kind = "vtol"
            if kind == "multirotor" and float(params.get("FRAME_CLASS", 0) or 0) == 6:
                kind = "helicopter"
            flight.meta.vehicle_type = kind
            return
    if float(params.get("Q_ENABLE", 0) or 0) > 0:
        flight.meta.vehicle_type = "vtol"


# ---------------------------------------------------------------------------- read
def read(path, *, progress: Callable[[float], None] | None = None) -> Flight:
    """Read an ArduPilot DataFlash ``.bin`` log.

    Parameters
    ----------
    path
        The log file (never modified).
    progress
        Optional callable receiving the fraction done (0..1).

    Returns
    -------
    Flight
        Streams ``imu`` (+ ``imu_1``...), ``gps`` (+ ``gps_1``), ``mag``, ``baro``,
        ``attitude``, ``motors``, ``battery``, ``airspeed``, ``air_angles``,
        ``wind_onboard`` where the log has them; all PARM parameters; vehicle type and
        firmware from MSG/VER; the UTC epoch of ``t = 0`` from GPS week and time of week.
        ``t`` is seconds since boot (TimeUS * 1e-6, or TimeMS * 1e-3 in 3.x logs).

    Raises
    ------
    LogError
        Not a DataFlash log (no FMT record), or no decodable record in it.
    """
    path = Path(path)
    try:
        return _read(path, progress)
    except LogError:
        raise
    except MemoryError:
        raise LogError(path, "is too large to decode in the memory available") from None
    except OSError as e:
        raise LogError(path, f"cannot be read: {e.strerror or e}") from None


def _read(path: Path, progress) -> Flight:
    with open(path, "rb") as fh:
        size = fh.seek(0, 2)
        if size == 0:
            raise LogError(path, "is empty (0 bytes)")
        try:
            buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError):
            fh.seek(0)
            buf = fh.read()
    try:
        data = np.frombuffer(buf, dtype=np.uint8)
        with np.errstate(all="ignore"):
            try:
                log = _Log(data, progress)
            except _NoFormats:
                raise LogError(
                    path,
                    "has no FMT record, so it is not an ArduPilot DataFlash log (or its "
                    "start is lost); if it is a telemetry log, use --format tlog",
                ) from None
            flight = _decode(path, log, progress)
        del log, data
        return flight
    finally:
        if isinstance(buf, mmap.mmap):
            try:
                buf.close()
            except BufferError:  # a view is still alive somewhere: the GC will close it
                pass


def _decode(path: Path, log: _Log, progress) -> Flight:
    meta_types = ("FMT", "FMTU", "UNIT", "MULT")
    if not any(k not in meta_types for k in log.counts):
        raise LogError(path, "has format definitions (FMT) but no data record that they describe")
    if not any(k not in meta_types for k in log.decodable):
        raise LogError(
            path,
            "has no decodable data record (every FMT disagrees with its own record length)",
        )
    flight = Flight()
    meta = flight.meta
    b = _Builder(flight)
    _parameters(log, flight)
    _vehicle(log, flight)
    steps = [
        lambda: _imu(log, b),
        lambda: _gps(log, b, flight),
        lambda: _mag(log, b),
        lambda: _baro(log, b),
        lambda: _attitude(log, b),
        lambda: _motors(log, flight),
        lambda: _battery(log, b),
        lambda: _airspeed(log, b),
        lambda: _air_angles(log, b),
        lambda: _wind(log, b, meta.parameters),
    ]
    for i, step in enumerate(steps):
        step()
        if progress is not None:
            progress(0.5 + 0.5 * (i + 1) / len(steps))
    for w in log.warnings:
        flight.warn(w)
    meta.skipped_records += log.skipped
    meta.info["definitions"] = f"the log's own FMT records ({len(log.formats)} formats)"
    meta.info["message_counts"] = dict(sorted(log.counts.items()))
    if not flight.streams:
        flight.warn(
            "no sensor stream found (no IMU, GPS, ATT, BARO, MAG, RCOU, BAT/CURR, ARSP, AOA or "
            "EKF wind messages)"
        )
    return flight
