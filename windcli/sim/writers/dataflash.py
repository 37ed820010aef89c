"""A DataFlash (``.bin``) writer: the binary log ArduPilot's AP_Logger writes and pymavlink reads.

Records are ``A3 95 <type id>`` followed by the packed little-endian fields; FMT records
(type 128) define every other type. Values are given as pymavlink returns them (``c``/``C``/
``e``/``E`` columns in units, not hundredths; ``L`` in degrees) and converted back to the
stored integers. Everything is vectorised: :meth:`DataFlashWriter.add_messages` takes whole
columns, and :meth:`DataFlashWriter.write` packs all records with numpy, FMT records first and
then every other record in time order.

Example
-------
>>> w = DataFlashWriter()
>>> w.add_format("IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
...              units="s#EEEooo", mults="F-000000")
>>> w.add_messages("IMU", TimeUS=t_us, I=0, GyrX=gx, GyrY=gy, GyrZ=gz, AccX=ax, AccY=ay, AccZ=az)
>>> w.params["MOT_PWM_MIN"] = 1000
>>> w.write("flight.bin")
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# the framing and format characters are the reader's: one definition of the format
from windcli.io.dataflash import FMT_TYPE, FORMAT_CHARS, HEAD1, HEAD2

# exact inverses, so that 12.34 -> 1234 is not 1233.9999
_INVERSE = {0.01: 100.0, 1e-7: 1e7}

#: ArduPilot's unit ids (AP_Logger/LogStructure.h log_Units)
UNITS: dict[str, str] = {
    "-": "",
    "?": "UNKNOWN",
    "A": "A",
    "a": "Ah",
    "d": "deg",
    "b": "B",
    "B": "B/s",
    "k": "deg/s",
    "D": "deglatitude",
    "e": "deg/s/s",
    "E": "rad/s",
    "G": "Gauss",
    "h": "degheading",
    "i": "A.s",
    "J": "W.s",
    "l": "l",
    "L": "rad/s/s",
    "m": "m",
    "n": "m/s",
    "o": "m/s/s",
    "O": "degC",
    "%": "%",
    "S": "satellites",
    "s": "s",
    "q": "rpm",
    "r": "rad",
    "U": "deglongitude",
    "u": "ppm",
    "v": "V",
    "P": "Pa",
    "w": "Ohm",
    "W": "Watt",
    "X": "W.h",
    "y": "l/s",
    "Y": "us",
    "z": "Hz",
    "#": "instance",
}
#: ArduPilot's multiplier ids (log_Multipliers)
MULTS: dict[str, float] = {
    "-": 0.0,
    "?": 1.0,
    "2": 1e2,
    "1": 1e1,
    "0": 1e0,
    "A": 1e-1,
    "B": 1e-2,
    "C": 1e-3,
    "D": 1e-4,
    "E": 1e-5,
    "F": 1e-6,
    "G": 1e-7,
    "I": 1e-9,
    "!": 3.6,
    "/": 3600.0,
}

_FMT_DEF = ("FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
_UNIT_DEF = ("UNIT", "QbZ", "TimeUS,Id,Label")
_MULT_DEF = ("MULT", "Qbd", "TimeUS,Id,Mult")
_FMTU_DEF = ("FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
_PARM_DEF = ("PARM", "QNf", "TimeUS,Name,Value")


@dataclass
class _WFormat:
    type_id: int
    name: str
    chars: str
    columns: list[str]
    units: str | None
    mults: str | None
    dtype: np.dtype

    @property
    def length(self) -> int:
        return self.dtype.itemsize


def _record_dtype(chars: str, columns: Sequence[str]) -> np.dtype:
    names, formats, offsets = ["_h1", "_h2", "_type"], ["u1", "u1", "u1"], [0, 1, 2]
    off = 3
    for col, ch in zip(columns, chars, strict=True):
        dt, shape, _ = FORMAT_CHARS[ch]
        spec = (dt, shape) if shape else dt
        names.append(col)
        formats.append(spec)
        offsets.append(off)
        off += np.dtype(spec).itemsize
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})


def _encode_strings(v, size: int, n: int) -> np.ndarray:
    a = np.asarray(v)
    if a.dtype.kind == "S":
        out = a.astype(f"S{size}")
    elif a.dtype.kind == "U":
        flat = [s.encode("ascii", "replace")[:size] for s in a.reshape(-1).tolist()]
        out = np.array(flat, dtype=f"S{size}").reshape(a.shape)
    else:
        flat = [
            (x if isinstance(x, bytes) else str(x).encode("ascii", "replace"))[:size]
            for x in a.reshape(-1).tolist()
        ]
        out = np.array(flat, dtype=f"S{size}").reshape(a.shape)
    return np.broadcast_to(out, (n,))


def _to_stored(v, ch: str, n: int) -> np.ndarray:
    """Physical values (as pymavlink returns them) -> the stored integers / floats."""
    dt, shape, scale = FORMAT_CHARS[ch]
    if dt.startswith("S"):
        return _encode_strings(v, int(dt[1:]), n)
    target = np.dtype(dt)
    a = np.asarray(v)
    if shape:
        a = np.broadcast_to(a, (n, *shape))
    else:
        a = np.broadcast_to(a, (n,))
    if target.kind == "f":
        return a.astype(target)
    if scale is not None:
        a = np.asarray(a, dtype=np.float64) * _INVERSE.get(scale, 1.0 / scale)
    if a.dtype.kind == "f":
        info = np.iinfo(target)
        with np.errstate(invalid="ignore"):
            a = np.rint(np.nan_to_num(a, nan=0.0, posinf=info.max, neginf=info.min))
        return np.clip(a, info.min, info.max).astype(target)
    if a.dtype.kind in "iu" and not np.can_cast(a.dtype, target, "safe"):
        # out-of-range integers saturate instead of wrapping around
        info = np.iinfo(target)
        lo, hi = max(info.min, -(2**63)), min(info.max, 2**63 - 1)
        a = np.clip(a.astype(np.int64), lo, hi)
    return a.astype(target)


class DataFlashWriter:
    """Collects formats, records and parameters, then writes one DataFlash log.

    Attributes
    ----------
    params : dict
        Parameters written as PARM records (at the first record time, or ``params_time_us``).
    params_time_us : int or None
        Time stamp (us) of those PARM records; default the earliest record time.
    """

    def __init__(self):
        self._formats: dict[str, _WFormat] = {}
        self._batches: list[tuple[_WFormat, np.ndarray, np.ndarray]] = []
        self._param_sets: list[tuple[int | None, dict]] = []
        self.params: dict[str, float] = {}
        self.params_time_us: int | None = None
        self._used_ids = {FMT_TYPE}
        self._next_id = FMT_TYPE + 1
        self._fmt = self._define(*_FMT_DEF, type_id=FMT_TYPE)

    # ---------------------------------------------------------------- formats
    def _new_id(self) -> int:
        for _ in range(256):
            tid = self._next_id
            self._next_id = (self._next_id + 1) % 256
            if tid not in self._used_ids:
                return tid
        raise ValueError("all 255 DataFlash message type ids are in use")

    def _define(self, name, chars, columns, units=None, mults=None, type_id=None) -> _WFormat:
        cols = (
            [c.strip() for c in columns.split(",")] if isinstance(columns, str) else list(columns)
        )
        if not 1 <= len(name) <= 4 or not name.isascii():
            raise ValueError(f"message name {name!r} must be 1 to 4 ASCII characters")
        if not 1 <= len(chars) <= 16:
            raise ValueError(f"{name}: format {chars!r} must have 1 to 16 characters")
        bad = [c for c in chars if c not in FORMAT_CHARS]
        if bad:
            raise ValueError(f"{name}: unknown format characters {bad}")
        if len(cols) != len(chars):
            raise ValueError(f"{name}: {len(cols)} columns for {len(chars)} format characters")
        if len(set(cols)) != len(cols) or any(not c for c in cols):
            raise ValueError(f"{name}: column names must be unique and not empty")
        if len(",".join(cols)) > 64:
            raise ValueError(f"{name}: the column labels exceed the 64 characters of FMT.Columns")
        for label, ids, table in (("units", units, UNITS), ("mults", mults, MULTS)):
            if ids is not None:
                if len(ids) != len(chars):
                    raise ValueError(f"{name}: {label} {ids!r} needs one id per column")
                unknown = sorted({c for c in ids if c not in table})
                if unknown:
                    raise ValueError(f"{name}: unknown {label} ids {unknown}")
        dtype = _record_dtype(chars, cols)
        if dtype.itemsize > 255:
            raise ValueError(f"{name}: a record of {dtype.itemsize} bytes exceeds 255")
        if type_id is None:
            type_id = self._new_id()
        elif type_id in self._used_ids and type_id != FMT_TYPE:
            raise ValueError(f"{name}: type id {type_id} is already used")
        self._used_ids.add(type_id)
        fmt = _WFormat(type_id, name, chars, cols, units, mults, dtype)
        return fmt

    def add_format(
        self,
        name: str,
        fmt_chars: str,
        columns: str | Sequence[str],
        units: str | None = None,
        mults: str | None = None,
        type_id: int | None = None,
    ) -> int:
        """Define message ``name``; returns its type id.

        Parameters
        ----------
        name
            Up to 4 characters (``IMU``, ``GPS`` ...).
        fmt_chars
            DataFlash format characters, one per column (``QBffffff``).
        columns
            Column labels, a list or one comma-separated string.
        units, mults
            ArduPilot unit and multiplier ids, one character per column (``s#EEEooo``,
            ``F-000000``). With ``units``, the log carries UNIT, MULT and FMTU records as 4.x
            firmware writes them; ``mults`` defaults to ``-`` for every column.
        type_id
            Force the message type id (default: the next free one).
        """
        if name in self._formats:
            raise ValueError(f"message {name!r} is already defined")
        if name in ("FMT", "FMTU", "UNIT", "MULT"):
            raise ValueError(f"{name} is written by the writer itself")
        if units is not None and mults is None:
            mults = "-" * len(fmt_chars)
        f = self._define(name, fmt_chars, columns, units, mults, type_id)
        self._formats[name] = f
        return f.type_id

    # ---------------------------------------------------------------- records
    def add_messages(self, name: str, /, *, order_us=None, **columns) -> int:
        """Append records of message ``name``, one per row of the given columns.

        Parameters
        ----------
        name
            A message defined with :meth:`add_format` (PARM is defined on first use).
        order_us
            Time (us) used to place the records among the others, when the message has no
            ``TimeUS`` column (3.x ``TimeMS`` messages are placed by ``TimeMS * 1000``
            without it; the 3.1 GPS, whose ``TimeMS`` is the GPS time of week, needs it).
        **columns
            Arrays (or scalars, broadcast) in the units pymavlink returns. Columns left out
            are written as zeros (empty strings).

        Returns
        -------
        int
            The number of records added.
        """
        if name == "PARM" and name not in self._formats:
            self.add_format(*_PARM_DEF)
        if name not in self._formats:
            raise KeyError(f"message {name!r} has no format; call add_format first")
        f = self._formats[name]
        unknown = sorted(set(columns) - set(f.columns))
        if unknown:
            raise ValueError(f"{name}: no columns {unknown} (it has {f.columns})")
        n = None
        for k, v in columns.items():
            a = np.asarray(v)
            shape = FORMAT_CHARS[f.chars[f.columns.index(k)]][1]
            if a.ndim > len(shape):
                if n is not None and len(a) != n:
                    raise ValueError(f"{name}: column {k} has {len(a)} rows, others {n}")
                n = len(a)
        if order_us is not None and np.ndim(order_us) > 0:
            if n is not None and len(order_us) != n:
                raise ValueError(f"{name}: order_us has {len(order_us)} rows, columns {n}")
            n = len(order_us)
        if n is None:
            n = 1  # all scalars: one record
        rec = np.zeros(n, f.dtype)
        rec["_h1"], rec["_h2"], rec["_type"] = HEAD1, HEAD2, f.type_id
        for k, v in columns.items():
            rec[k] = _to_stored(v, f.chars[f.columns.index(k)], n)
        if order_us is not None:
            key = np.broadcast_to(np.asarray(order_us, dtype=np.int64), (n,)).copy()
        elif "TimeUS" in f.columns:
            key = rec["TimeUS"].astype(np.int64)
        elif "TimeMS" in f.columns:
            key = rec["TimeMS"].astype(np.int64) * 1000
        else:
            key = np.full(n, np.iinfo(np.int64).min, np.int64)  # untimed: at the start
        self._batches.append((f, rec, key))
        return n

    def add_params(self, params: Mapping[str, float], time_us: int | None = None) -> None:
        """PARM records for ``params`` at ``time_us`` (default: the start of the log)."""
        self._param_sets.append((time_us, dict(params)))

    # ---------------------------------------------------------------- output
    def _fmt_records(self, formats: list[_WFormat]) -> np.ndarray:
        rec = np.zeros(len(formats), self._fmt.dtype)
        rec["_h1"], rec["_h2"], rec["_type"] = HEAD1, HEAD2, FMT_TYPE
        rec["Type"] = [f.type_id for f in formats]
        rec["Length"] = [f.length for f in formats]
        rec["Name"] = [f.name.encode() for f in formats]
        rec["Format"] = [f.chars.encode() for f in formats]
        rec["Columns"] = [",".join(f.columns).encode() for f in formats]
        return rec

    def _param_batches(self, t0: int) -> list[tuple[_WFormat, np.ndarray, np.ndarray]]:
        sets = []
        if self.params:
            sets.append((self.params_time_us, self.params))
        sets += self._param_sets
        if not sets:
            return []
        if "PARM" not in self._formats:
            self.add_format(*_PARM_DEF)
        f = self._formats["PARM"]
        out = []
        for t, p in sets:
            if not p:
                continue
            n = len(p)
            rec = np.zeros(n, f.dtype)
            rec["_h1"], rec["_h2"], rec["_type"] = HEAD1, HEAD2, f.type_id
            rec["Name"] = _encode_strings(list(p), 16, n)
            rec["Value"] = np.asarray([float(v) for v in p.values()], np.float32)
            tt = t0 if t is None else int(t)
            if "TimeUS" in f.columns:
                rec["TimeUS"] = tt
            elif "TimeMS" in f.columns:
                rec["TimeMS"] = tt // 1000
            if "Default" in f.columns:
                rec["Default"] = rec["Value"]
            out.append((f, rec, np.full(n, tt, np.int64)))
        return out

    def to_bytes(self) -> bytes:
        """The whole log as bytes (see :meth:`write`)."""
        return b"".join(bytes(memoryview(part)) for part in self._assemble())

    def write(self, path: str | os.PathLike) -> Path:
        """Write the log: FMT records first, then all records in time order.

        Records with equal time keep the order in which they were added. The file is
        written to a temporary name and renamed, so a reader never sees half a log.
        """
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            with open(tmp, "wb") as fh:
                for part in self._assemble():
                    part.tofile(fh)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return path

    def _assemble(self) -> list[np.ndarray]:
        untimed = np.iinfo(np.int64).min
        starts = [int(k[k != untimed].min()) for _, _, k in self._batches if (k != untimed).any()]
        t0 = max(min(starts), 0) if starts else 0
        batches = self._param_batches(t0) + list(self._batches)
        head: list[tuple[_WFormat, np.ndarray, np.ndarray]] = []
        meta_formats: list[_WFormat] = []
        if any(f.units is not None for f in self._formats.values()):
            unit = self._define(*_UNIT_DEF)
            mult = self._define(*_MULT_DEF)
            fmtu = self._define(*_FMTU_DEF)
            meta_formats = [unit, mult, fmtu]
            first = np.iinfo(np.int64).min
            u = np.zeros(len(UNITS), unit.dtype)
            u["_h1"], u["_h2"], u["_type"] = HEAD1, HEAD2, unit.type_id
            u["TimeUS"] = t0
            u["Id"] = [ord(c) for c in UNITS]
            u["Label"] = [v.encode() for v in UNITS.values()]
            m = np.zeros(len(MULTS), mult.dtype)
            m["_h1"], m["_h2"], m["_type"] = HEAD1, HEAD2, mult.type_id
            m["TimeUS"] = t0
            m["Id"] = [ord(c) for c in MULTS]
            m["Mult"] = list(MULTS.values())
            with_units = [f for f in self._formats.values() if f.units is not None]
            fu = np.zeros(len(with_units), fmtu.dtype)
            fu["_h1"], fu["_h2"], fu["_type"] = HEAD1, HEAD2, fmtu.type_id
            fu["TimeUS"] = t0
            fu["FmtType"] = [f.type_id for f in with_units]
            fu["UnitIds"] = [f.units.encode() for f in with_units]
            fu["MultIds"] = [f.mults.encode() for f in with_units]
            for f, r in ((unit, u), (mult, m), (fmtu, fu)):
                head.append((f, r, np.full(len(r), first, np.int64)))
            for f in meta_formats:  # ids are taken again next time; release them
                self._used_ids.discard(f.type_id)
        fmt_rec = self._fmt_records([self._fmt, *meta_formats, *self._formats.values()])
        parts = head + batches
        if not parts:
            return [fmt_rec]
        keys = np.concatenate([k for _, _, k in parts])
        lens = np.concatenate([np.full(len(r), f.length, np.int64) for f, r, _ in parts])
        order = np.argsort(keys, kind="stable")
        offs_sorted = np.cumsum(lens[order]) - lens[order]
        offs = np.empty_like(offs_sorted)
        offs[order] = offs_sorted
        total = int(lens.sum())
        out = np.zeros(total, np.uint8)
        start = 0
        for f, r, _ in parts:
            n = len(r)
            if n == 0:
                continue
            rows = np.ascontiguousarray(r).view(np.uint8).reshape(n, f.length)
            # a writeable (total - L + 1, L) window over the output: row i starts at byte i
            win = np.lib.stride_tricks.as_strided(
                out, shape=(total - f.length + 1, f.length), strides=(1, 1), writeable=True
            )
            win[offs[start : start + n]] = rows
            start += n
        return [fmt_rec, out]
