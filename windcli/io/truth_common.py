"""Shared parts of the ground-truth readers (:mod:`windcli.io.trisonica`, :mod:`windcli.io.tower`).

What both readers need, written once:

* reading a text file whatever its bytes (:func:`read_text`, or :class:`LineChunks` a
  chunk of lines at a time) and splitting a delimited table with salvage of bad lines
  (:func:`read_table`; :func:`read_columns` streams a large file into numbers, with a
  :class:`Clock` for its time stamps);
* time columns: ISO 8601 (UTC when the stamp carries no offset; ``Z`` and ``+hh:mm`` offsets
  honoured), Unix epoch seconds (or milliseconds), or seconds since an arbitrary start
  (:func:`parse_times`, :func:`time_base`);
* the ``--columns`` TOML mapping file (:func:`load_mapping`);
* error sentinels and impossible values -> NaN, counted per column (:class:`Tally`);
* NED "blowing-to" wind from instrument components with a mounting bearing, and the
  ``wind_truth`` columns ``speed`` / ``direction_from`` (:func:`rotate`, :func:`wind_columns`);

Common keys of a ``--columns`` TOML file (each reader adds its own, see its docstring)::

    time = "TIMESTAMP"     # the time column; a list ["Date", "Time"] joins columns with a space
    time_format = "auto"   # auto | iso | epoch | epoch_ms | relative
    time_base = "relative" # stamps that are not UTC: "log" = the flight log's own clock,
                           # "relative" = an unknown start (compare/calibrate need --offset)
    utc_offset = 0.0       # hours the logger clock is ahead of UTC (naive ISO stamps only)
    delimiter = ","        # "," ";" "\\t" or "whitespace" (default: from the header line)
    header_line = 1        # 1-based line holding the column names (TOA5 files: found alone)
    data_line = 2          # 1-based first data line (default: the line after the header)
    missing = [-9999.0]    # extra values meaning "no data" (-99.x and <= -999 always are)
"""

from __future__ import annotations

import csv
import io as _io
import itertools
import math
import os
import re
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from operator import methodcaller
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.geometry import direction_from

#: Column names (lower case) taken for a time column when no mapping names one.
TIME_NAMES = {
    "time",
    "timestamp",
    "datetime",
    "date_time",
    "time_utc",
    "utc",
    "utc_time",
    "unix_time",
    "unixtime",
    "epoch",
    "host_time",
    "time_s",
}

#: Cell texts read as "no value" (besides pandas' defaults: '', NaN, nan, NA, NULL...).
NA_STRINGS = ["NAN", "Nan", "-NAN", "INF", "-INF", "inf", "-inf", "Inf", "-Inf"]

TIME_FORMATS = ("auto", "iso", "epoch", "epoch_ms", "relative")

#: What stamps that are not UTC count from (the ``time_base`` mapping key): ``log`` = the
#: flight log's own clock, ``relative`` = an unknown start (compare needs ``--offset``).
TIME_BASES = ("log", "relative")

#: Time-stamp kinds that give an absolute (UTC) time.
ABSOLUTE_KINDS = ("iso", "epoch", "epoch_ms")

# ISO 8601 date-time as loggers write it (T or space, optional fraction with . or , and zone)
ISO_RE = re.compile(
    r"\d{4}-\d{2}-\d{2}(?:[T ]\d{2}:\d{2}(?::\d{2}(?:[.,]\d+)?)?)?(?:Z|[+-]\d{2}(?::?\d{2})?)?"
)
_ZONE_RE = r"(?:Z|[+-]\d{2}(?::?\d{2})?)$"

COMMON_KEYS: dict[str, tuple[type, ...]] = {
    "time": (str, list),
    "time_format": (str,),
    "time_base": (str,),
    "utc_offset": (int, float),
    "delimiter": (str,),
    "header_line": (int,),
    "data_line": (int,),
    "missing": (list,),
}


# ---------------------------------------------------------------------------------- text
def read_text(path: Path) -> str:
    """The file's text: UTF-8 (BOM dropped), undecodable bytes replaced, NUL bytes removed.

    Truth files are ASCII in practice; decoding never fails so that a few damaged bytes
    cost only the lines they sit on.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise LogError(path, f"cannot be opened: {e.strerror or e}") from None
    text = data.decode("utf-8", errors="replace")
    if text.startswith("\ufeff"):
        text = text[1:]
    return text.replace("\x00", "")


def split_lines(text: str) -> list[str]:
    """Lines split on ``\\n``, ``\\r\\n`` or a lone ``\\r`` (serial captures use all three)."""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def is_data_line(line: str) -> bool:
    """False for blank lines and ``#`` comments."""
    s = line.strip()
    return bool(s) and not s.startswith("#")


def head_lines(head: bytes, limit: int = 40) -> list[str]:
    """Up to ``limit`` data lines of a file's first bytes (a cut last line dropped)."""
    lines = split_lines(head.decode("utf-8", errors="replace").replace("\x00", ""))
    if len(head) >= 65536 and len(lines) > 1:
        lines = lines[:-1]  # the head may end inside a line
    return [ln for ln in lines if is_data_line(ln)][:limit]


# ---------------------------------------------------------------------------------- tables
def guess_delimiter(header: str) -> str:
    """``,``, ``;`` or tab (the most frequent in the header line), else ``whitespace``."""
    counts = {d: header.count(d) for d in (",", ";", "\t")}
    best = max(counts, key=counts.get)
    return best if counts[best] > 0 else "whitespace"


def split_fields(line: str, delimiter: str) -> list[str]:
    """The fields of one line, stripped of blanks and double quotes."""
    parts = line.split() if delimiter == "whitespace" else line.split(delimiter)
    return [p.strip().strip('"').strip() for p in parts]


class Table:
    """A delimited text table as string cells, after dropping lines of the wrong width.

    Attributes
    ----------
    names : list of str
        Column names from the header line (quotes and blanks stripped).
    cells : list of numpy.ndarray
        One array per column: float64 where every cell was a number or empty, else an
        object array of ``str``.
    row_index : numpy.ndarray
        Ordinal of each kept row among all data lines (gaps where lines were dropped), so
        that a rate-based time stays right across damaged lines.
    skipped : int
        Data lines dropped because their field count differed from the header's.
    units : list of str or None
        The units line of a Campbell TOA5 file.
    delimiter : str
    times : tuple or None
        :func:`read_columns` only: ``(rel, t0, kind)`` of the time column (see
        :func:`parse_times`), None without one.
    first_line : str
        :func:`read_columns` only: the file's first data line (a TOA5 environment line).
    """

    def __init__(
        self, names, cells, row_index, skipped, units, delimiter, times=None, first_line=""
    ):
        self.names: list[str] = names
        self.cells: list[np.ndarray] = cells
        self.row_index: np.ndarray = row_index
        self.skipped: int = skipped
        self.units: list[str] | None = units
        self.delimiter: str = delimiter
        self.times: tuple[np.ndarray, float, str] | None = times
        self.first_line: str = first_line

    def __len__(self) -> int:
        return len(self.row_index)

    def column(self, name: str) -> np.ndarray:
        return self.cells[self.names.index(name)]


def is_toa5(line: str) -> bool:
    """True for the first line of a Campbell Scientific TOA5 file."""
    return line.strip().lstrip('"').startswith("TOA5")


def _layout(
    path: Path,
    lines: Sequence[str],
    header_line: int | None,
    data_line: int | None,
    delimiter: str | None,
    with_header: bool,
    ncols: int | None,
) -> tuple[list[str], list[str] | None, str, int]:
    """Column names, TOA5 units (or None), delimiter and the index of the first line that
    may hold data, from a file's first lines (see :func:`read_table`)."""
    units = None
    if header_line is not None:
        h = header_line - 1
    else:
        h = next((i for i, ln in enumerate(lines) if is_data_line(ln)), None)
        if h is None:
            raise LogError(path, "has no data lines (only blank or comment lines)")
    if with_header and header_line is None and is_toa5(lines[h]) and h + 1 < len(lines):
        # TOA5: environment line, names, units, processing, then data
        if h + 2 < len(lines):
            units = lines[h + 2]
        h += 1
        start = h + 3 if data_line is None else data_line - 1
    elif with_header:
        start = h + 1 if data_line is None else data_line - 1
    else:
        start = h if data_line is None else data_line - 1
    if not 0 <= h < len(lines):
        raise LogError(path, f"has no line {h + 1} to read the column names from")
    if delimiter is None:
        delimiter = guess_delimiter(lines[h])
    elif delimiter in ("\\t", "tab"):
        delimiter = "\t"
    if with_header:
        names = split_fields(lines[h], delimiter)
    else:
        names = [f"col{i + 1}" for i in range(ncols or len(split_fields(lines[h], delimiter)))]
    n = len(names)
    if n < 2:
        raise LogError(path, "is not a delimited table: its header line has fewer than two columns")
    if units is not None:
        units = split_fields(units, delimiter)
        if len(units) != n:
            units = None
    return names, units, delimiter, max(start, 0)


def _parse_lines(
    path: Path, lines: Sequence[str], n: int, delimiter: str, text: Sequence[int], k0: int = 0
) -> tuple[list[np.ndarray], np.ndarray, int, int]:
    """The rows of ``n`` fields among ``lines`` (data lines only; the header is elsewhere).

    Returns the cells (one array per column, see :class:`Table`), the ordinal of each kept
    row among the data lines counted from ``k0``, the number of lines of the wrong width and
    the number of data lines (blank and ``#`` lines are not data). Each step runs over all
    the lines in one C call (str methods mapped, one ``read_csv``), not a Python loop per line.
    """
    import pandas as pd

    kept = [s for s in map(str.strip, lines) if s and s[0] != "#"]
    if not kept:
        return [np.array([], dtype=object) for _ in range(n)], np.zeros(0, np.int64), 0, 0
    # quotes only wrap whole fields in these files (TOA5 "NAN", time stamps); a stray one
    # left to the CSV parser would swallow the lines that follow it. No line holds a "\n".
    rows = "\n".join(kept).replace('"', "").split("\n")
    del kept
    if delimiter == "whitespace":
        parts = [r.split() for r in rows]
        ok = np.fromiter(map(len, parts), np.int64, len(parts)) == n
        rows = [",".join(p) for p in itertools.compress(parts, ok)]
        del parts
    else:
        count = np.fromiter(map(methodcaller("count", delimiter), rows), np.int64, len(rows))
        ends = np.fromiter(map(methodcaller("endswith", delimiter), rows), bool, len(rows))
        for i in np.flatnonzero(ends & (count == n)):
            rows[i] = rows[i][:-1]  # a trailing delimiter is common and harmless
            count[i] = rows[i].count(delimiter)
        ok = count == n - 1
        if not ok.all():
            rows = list(itertools.compress(rows, ok))
    index = k0 + np.flatnonzero(ok)
    skipped, n_data = len(ok) - len(rows), len(ok)
    if not rows:
        return [np.array([], dtype=object) for _ in range(n)], index, skipped, n_data
    try:
        # numbers are typed by the C parser itself (a float64 column costs nothing more);
        # a column with any unreadable cell stays text and is coerced in to_float
        df = pd.read_csv(
            _io.StringIO("\n".join(rows)),
            sep="," if delimiter == "whitespace" else delimiter,
            header=None,
            names=list(range(n)),
            dtype={i: str for i in text} or None,
            na_values=NA_STRINGS,
            keep_default_na=True,
            quoting=csv.QUOTE_NONE,
            skip_blank_lines=False,
            low_memory=False,
            engine="c",
        )
    except Exception as e:  # the C parser's errors are many; all mean "not this table"
        raise LogError(path, f"cannot be parsed as a delimited table ({e})") from None
    cells = []
    for i in range(n):
        col = df[i]
        if col.dtype.kind in "fiub":
            cells.append(np.array(col.to_numpy(dtype=np.float64, na_value=np.nan)))
        else:
            cells.append(np.asarray(col.to_numpy(dtype=object, na_value=""), dtype=object))
    if len(df) != len(rows):  # never expected after the width check; stay honest
        m = min(len(df), len(rows))
        cells = [c[:m] for c in cells]
        skipped += len(rows) - m
        index = index[:m]
    return cells, index, skipped, n_data


def read_table(
    path: Path,
    lines: Sequence[str],
    *,
    header_line: int | None = None,
    data_line: int | None = None,
    delimiter: str | None = None,
    with_header: bool = True,
    ncols: int | None = None,
    text_columns: Callable[[list[str]], Sequence[int]] | None = None,
) -> Table:
    """Parse the lines of a delimited file into a :class:`Table`.

    Parameters
    ----------
    path
        The file (for error messages).
    lines
        Its lines (:func:`split_lines`).
    header_line, data_line
        1-based line numbers of the column names and of the first data line (default: the
        first data line holds the names, data follows; TOA5: line 2 names, line 3 units,
        data from line 5).
    delimiter
        ``,`` ``;`` ``\\t`` or ``whitespace``; guessed from the header line when ``None``.
    with_header
        False for files without a header line (``ncols`` then gives the width).
    text_columns
        Function of the column names giving the columns to keep as text (time stamps:
        epoch seconds re-read by the float parser would lose their last digit).

    See :func:`read_columns` for a large file: this one holds every cell.
    """
    names, units, delimiter, start = _layout(
        path, lines, header_line, data_line, delimiter, with_header, ncols
    )
    text = text_columns(names) if text_columns else []
    cells, index, skipped, _ = _parse_lines(path, lines[start:], len(names), delimiter, text)
    return Table(names, cells, index, skipped, units, delimiter)


# ---------------------------------------------------------------------------------- streaming
#: Bytes of text read per step by :class:`LineChunks` (a module attribute, so that a test can
#: make chunks tiny): the per-line temporaries of one step take some 30 times that.
CHUNK_BYTES = 1 << 18


class LineChunks:
    """A file's lines, about :data:`CHUNK_BYTES` at a time (an iterator of lists of str).

    The lines are exactly those of ``split_lines(read_text(path))``, chunk after chunk,
    whatever the chunk size: bytes are decoded only up to a line break (never inside a UTF-8
    character, nor between a ``\\r`` and the ``\\n`` after it), undecodable bytes replaced,
    NUL bytes removed, a leading BOM dropped. Once exhausted, ``ended`` says whether the file
    ends with a line break (blanks after it aside): if not, its last line may be cut.

    Parameters
    ----------
    path
        The file.
    progress
        None or a callable taking the fraction of the file read (0..1).
    """

    def __init__(self, path: Path, progress: Callable[[float], None] | None = None):
        self.path = Path(path)
        self.progress = progress
        self.ended = False
        self._it = self._chunks()

    def __iter__(self) -> LineChunks:
        return self

    def __next__(self) -> list[str]:
        return next(self._it)

    def _chunks(self) -> Iterator[list[str]]:
        path = self.path
        try:
            f = open(path, "rb")
        except OSError as e:
            raise LogError(path, f"cannot be opened: {e.strerror or e}") from None
        with f:
            size = max(os.fstat(f.fileno()).st_size, 1)
            rest, carry, start, broken = b"", "", True, False
            while True:
                try:
                    block = f.read(CHUNK_BYTES)
                except OSError as e:
                    raise LogError(path, f"cannot be read: {e.strerror or e}") from None
                if not block:
                    break
                buf = rest + block
                cut = max(buf.rfind(b"\n"), buf.rfind(b"\r")) + 1
                buf, rest = buf[:cut], buf[cut:]
                if buf:
                    broken = True
                    text = carry + _decode(buf, start)
                    start = False
                    # a "\r" at the end may be the first half of a "\r\n" cut by the chunking
                    cr = "\r" if text.endswith("\r") else ""
                    lines = split_lines(text[: len(text) - len(cr)])
                    carry = lines.pop() + cr  # what follows the last line break
                    if lines:
                        yield lines
                if self.progress is not None:
                    self.progress(min(f.tell() / size, 1.0))
        lines = split_lines(carry + _decode(rest, start))
        self.ended = broken and not lines[-1].strip(" \t")
        yield lines


def _decode(buf: bytes, start: bool) -> str:
    """Bytes -> text as :func:`read_text` does (``start``: the file's first bytes)."""
    text = buf.decode("utf-8", errors="replace")
    if start and text.startswith("\ufeff"):
        text = text[1:]
    return text.replace("\x00", "")


def _first_lines(chunks: Iterator[list[str]], header_line: int | None) -> list[str]:
    """The first chunks of lines, enough of them for :func:`_layout` to find what it would
    in the whole file: the header line (``header_line``, else the first data line) and the
    TOA5 lines after it."""
    first: list[str] = []
    h = None
    for lines in chunks:
        seen = len(first)
        first += lines
        if header_line is not None:
            if len(first) >= header_line:
                break
            continue
        if h is None:
            h = next((seen + i for i, ln in enumerate(lines) if is_data_line(ln)), None)
        if h is not None and len(first) >= h + 3:
            break
    return first


class Clock:
    """Time stamps -> seconds (:func:`parse_times`), chunk by chunk, on one clock.

    The first chunk with a readable stamp fixes the stamp kind (``auto`` resolved from that
    chunk's stamps), the first stamp ``t0`` and the reference stamp; each later chunk is
    parsed with the reference in front, so that its seconds count from the same stamp as
    the whole column's would.
    """

    def __init__(self, time_format: str = "auto", utc_offset: float = 0.0):
        self.fmt = time_format
        self.utc_offset = utc_offset
        self.ref: str | None = None
        self.t0 = math.nan
        self.kind = time_format

    def seconds(self, stamps: np.ndarray) -> np.ndarray:
        """Seconds since the reference stamp (NaN: unreadable) of one chunk's stamps."""
        if self.ref is None:
            rel, t0, kind = parse_times(stamps, self.fmt, self.utc_offset)
            ok = np.flatnonzero(np.isfinite(rel))
            if len(ok):
                self.ref, self.t0, self.kind = str(stamps[ok[0]]), t0, kind
            return rel
        both = np.concatenate([np.array([self.ref], dtype=object), stamps])
        return parse_times(both, self.kind, self.utc_offset)[0][1:]


def read_columns(
    path: Path,
    mapping: Mapping[str, Any],
    value_columns: Callable[[list[str]], Iterable[int]],
    progress: Callable[[float], None] | None = None,
) -> Table:
    """A delimited file read :data:`CHUNK_BYTES` at a time, keeping numbers only.

    What :func:`read_table` then :func:`to_float` and :func:`parse_times` give for the
    whole file, in memory of the order of the values kept: each chunk's cells are turned
    into float64 (the ``value_columns``: a function of the column names) and time seconds
    (the time column(s) of :func:`time_indices`, through a :class:`Clock`) before the next
    chunk is read.

    Parameters
    ----------
    path
        The file.
    mapping
        The ``--columns`` keys (``header_line``, ``data_line``, ``delimiter``, ``time``,
        ``time_format``, ``utc_offset``).
    value_columns
        The indices of the columns to keep as numbers.
    progress
        None or a callable taking the fraction of the file read (0..1).

    Returns
    -------
    Table
        ``cells[i]`` is float64 for the value columns (NaN where a cell was empty,
        unreadable or infinite, as :func:`to_float` makes it), None for the others;
        ``times`` is ``(rel, t0, kind)`` as :func:`parse_times` returns them for the time
        column (or None when there is none); ``first_line`` is the first data line (a
        TOA5 environment line, say). The stamp kind of ``time_format = "auto"`` is decided
        from the first chunk holding a readable stamp (the whole column decided it before).
    """
    chunks = LineChunks(path, progress)
    header_line = mapping.get("header_line")
    first = _first_lines(chunks, header_line)
    names, units, delim, start = _layout(
        path, first, header_line, mapping.get("data_line"), mapping.get("delimiter"), True, None
    )
    tidx = time_indices(path, names, mapping)
    vidx = sorted(set(value_columns(names)))
    clock = Clock(mapping.get("time_format", "auto"), mapping.get("utc_offset", 0.0))
    values: dict[int, list[np.ndarray]] = {i: [] for i in vidx}
    secs: list[np.ndarray] = []
    index: list[np.ndarray] = []
    skipped = k = 0
    pos = 0  # file line number of the chunk's first line
    first_line = next((ln for ln in first if is_data_line(ln)), "")
    skipped = k = 0  # lines of the wrong width; data lines so far
    pos = len(first)  # file line number of the next chunk's first line
    lines: list[str] | None = first[start:]
    del first
    while lines is not None:
        cells, idx, bad, n_data = _parse_lines(path, lines, len(names), delim, tidx, k)
        k += n_data
        skipped += bad
        index.append(idx)
        for i in vidx:
            values[i].append(to_float(cells[i])[0])
        if tidx:
            secs.append(clock.seconds(_stamps(cells, tidx)))
        del cells
        lines = next(chunks, None)
        if lines is not None:
            pos += len(lines)
            lines = lines[max(start - (pos - len(lines)), 0) :]
    out: list[np.ndarray | None] = [None] * len(names)
    for i in vidx:
        out[i] = np.concatenate(values.pop(i))  # one column at a time: never all twice
    times = (np.concatenate(secs), clock.t0, clock.kind) if tidx else None
    return Table(names, out, np.concatenate(index), skipped, units, delim, times, first_line)


def to_float(cells: np.ndarray) -> tuple[np.ndarray, int]:
    """Cells -> float64, with the number of cells that were empty, ``NAN`` or unreadable.

    Infinite values count as unreadable and become NaN.
    """
    import pandas as pd

    if len(cells) == 0:
        return np.array([], dtype=np.float64), 0
    if cells.dtype.kind in "fiub":
        x = np.array(cells, dtype=np.float64)
        bad = ~np.isfinite(x)
        x[bad] = np.nan
        return x, int(bad.sum())
    s = pd.Series(cells, dtype=object).astype(str).str.strip().str.strip('"')
    x = np.array(pd.to_numeric(s, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan))
    bad = ~np.isfinite(x)
    x[bad] = np.nan
    return x, int(bad.sum())


# ---------------------------------------------------------------------------------- time
def is_time_name(name: str) -> bool:
    """True for a column name that means a time stamp (``time``, ``TIMESTAMP``, ``utc``...).

    A lone lower-case ``t`` is time too; ``T`` is left for temperature.
    """
    if name.strip() == "t":
        return True
    n = re.sub(r"\s*[\(\[].*?[\)\]]\s*$", "", name.strip()).lower().replace(" ", "_")
    return n in TIME_NAMES


def parse_times(
    values: Sequence[str] | np.ndarray,
    time_format: str = "auto",
    utc_offset: float = 0.0,
) -> tuple[np.ndarray, float, str]:
    """Time stamps (strings) -> seconds since the first readable stamp, that stamp, the kind.

    Parameters
    ----------
    values
        Time-stamp strings: ISO 8601 (``2023-05-01T12:00:00.1Z``, ``2023-05-01 12:00:00``,
        ``...+02:00``) or numbers.
    time_format
        ``auto`` (ISO when the stamps look like dates; numbers above 1e11 are epoch
        milliseconds, above 1e8 epoch seconds, smaller ones seconds since some start),
        ``iso``, ``epoch``, ``epoch_ms`` or ``relative``.
    utc_offset
        Hours the logger clock was ahead of UTC; subtracted from ISO stamps without a zone.

    Returns
    -------
    rel : numpy.ndarray
        Seconds since the first readable stamp (NaN where unreadable). ISO stamps are
        differenced as integers, so 10 Hz stamps give exactly 0.1 s steps.
    t0 : float
        The first readable stamp: Unix UTC seconds (kinds ``iso``, ``epoch``,
        ``epoch_ms``) or seconds since an unknown start (``relative``); NaN if none.
    kind : str
    """
    import pandas as pd

    s = pd.Series(np.asarray(values, dtype=object), dtype=object).astype(str).str.strip()
    s = s.str.strip("\"'[]").str.strip()  # loggers quote or bracket their stamps
    n = len(s)
    kind = time_format
    if kind == "auto":
        sample = [v for v in s.iloc[:200] if v][:50]
        n_iso = sum(1 for v in sample if ISO_RE.fullmatch(v))
        kind = "iso" if sample and n_iso * 2 >= len(sample) else "number"
    if kind == "iso":
        s2 = s.str.replace(",", ".", regex=False)
        try:
            dt = pd.to_datetime(s2, format="ISO8601", utc=True, errors="coerce")
            ok = dt.notna().to_numpy(dtype=bool)
            if not ok.any():
                return np.full(n, np.nan), math.nan, "iso"
            dt0 = dt[ok.argmax()]
            rel = np.array((dt - dt0).dt.total_seconds().to_numpy(np.float64, na_value=np.nan))
            t0 = (dt0 - pd.Timestamp(0, tz="UTC")).total_seconds()
        except (ValueError, OverflowError, TypeError):
            return np.full(n, np.nan), math.nan, "iso"
        if utc_offset:
            naive = ~s2.str.contains(_ZONE_RE, regex=True).to_numpy(dtype=bool, na_value=False)
            adj = np.where(naive, -float(utc_offset) * 3600.0, 0.0)
            first = int(ok.argmax())
            rel = rel + (adj - adj[first])  # exactly 0 for stamps like the first
            t0 += adj[first]
        return rel, float(t0), "iso"
    x = np.array(pd.to_numeric(s, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan))
    x[~np.isfinite(x)] = np.nan
    if kind == "number":
        fin = x[np.isfinite(x)]
        med = float(np.median(np.abs(fin))) if len(fin) else 0.0
        kind = "epoch_ms" if med > 1e11 else "epoch" if med > 1e8 else "relative"
    scale = 1000.0 if kind == "epoch_ms" else 1.0
    fin = np.flatnonzero(np.isfinite(x))
    if len(fin) == 0:
        return x, math.nan, kind
    x0 = float(x[fin[0]])
    rel = (x - x0) / scale
    # 1682942400.1 is not a binary fraction: differences come out as 0.0999999. Round them
    # to the stamps' own decimals (up to microseconds), which the float error never reaches.
    txt = s[np.isfinite(x)]
    if not txt.str.contains("[eE]", regex=True).any():
        pos = txt.str.find(".").to_numpy(dtype=np.int64)
        dec = np.where(pos >= 0, txt.str.len().to_numpy(dtype=np.int64) - pos - 1, 0)
        k = int(dec.max()) + (3 if kind == "epoch_ms" else 0)
        if k <= 6:
            rel = np.round(rel, k)
    return rel, x0 / scale, kind


def time_base(
    flight: Flight,
    path: Path,
    n: int,
    *,
    stamps,
    mapping: Mapping[str, Any],
    rate: float | None,
    time_offset: float | None,
    row_index: np.ndarray | None = None,
    rate_hint: str = "--rate",
    times: tuple[np.ndarray, float, str] | None = None,
) -> np.ndarray:
    """The ``t`` column (s since the first record) and ``flight.meta.utc_epoch``.

    ``stamps`` are the file's time-stamp strings or ``None``; ``mapping`` gives their
    ``time_format`` and ``utc_offset`` (the ``--columns`` TOML keys). ``times`` instead of
    ``stamps``: what :func:`parse_times` made of them (:attr:`Table.times`).
    With time stamps (:func:`parse_times`): ``t = stamp - first readable stamp``;
    ``utc_epoch`` is that first stamp
    plus ``time_offset`` when the stamps are absolute. Without: ``t = row / rate`` (row
    ordinals keep gaps for dropped lines) and no ``utc_epoch``; no rate is a LogError.
    """
    info = flight.meta.info
    if stamps is not None:
        times = parse_times(
            stamps, mapping.get("time_format", "auto"), mapping.get("utc_offset", 0.0)
        )
    if times is not None:
        rel, t0, kind = times
        if rate is not None:
            flight.warn(f"option rate={rate:g} Hz ignored: the file has time stamps")
        if not math.isfinite(t0):
            raise LogError(path, "none of its time stamps could be read")
        info["time_source"] = f"file time stamps ({kind})"
        if kind in ABSOLUTE_KINDS:
            flight.meta.utc_epoch = t0 + float(time_offset or 0.0)
            if time_offset:
                info["time_offset"] = float(time_offset)
        else:
            # never re-based silently: t counts from the first stamp, and the stamp is kept
            # so that compare relates the stamps as written to the log's clock (time_base
            # "log") or asks for --offset (an unknown start)
            base = mapping.get("time_base", "unknown")
            info["time_base"], info["first_stamp"] = base, float(t0)
            if base == "log":
                flight.warn(
                    f"the time stamps ({t0:g} s ...) are the flight log's clock (time_base = log)"
                )
            else:
                flight.warn(
                    f"the time stamps are seconds since an unknown start ({t0:g} s ...), not "
                    'UTC: compare and calibrate need --offset (or time_base = "log" in the '
                    "--columns mapping when they are the flight log's clock)"
                )
            if time_offset:
                flight.warn("option time_offset ignored: the time stamps are not absolute")
        return rel
    if rate is None:
        raise LogError(
            path,
            f"has no time stamps; give the sample rate in Hz with {rate_hint} "
            "(the anemometer's output rate, e.g. 10)",
        )
    if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
        raise LogError(path, f"rate must be a positive number of Hz, not {rate!r}")
    idx = np.arange(n, dtype=np.float64) if row_index is None else row_index.astype(np.float64)
    if len(idx):
        idx = idx - idx[0]
    info["time_source"] = f"row number / rate ({float(rate):g} Hz)"
    info["time_base"], info["first_stamp"] = mapping.get("time_base", "unknown"), 0.0
    flight.warn(
        f"no time stamps: t = row / {float(rate):g} Hz and no utc_epoch "
        "(compare and calibrate need --offset to match it to a flight)"
    )
    if time_offset:
        flight.warn("option time_offset ignored: the file has no time stamps")
    return idx / float(rate)


# ---------------------------------------------------------------------------------- mapping
def load_mapping(
    columns: str | os.PathLike | None,
    extra_keys: Mapping[str, tuple[type, ...]],
) -> dict[str, Any]:
    """Read and check a ``--columns`` TOML mapping file (``{}`` when ``columns`` is None).

    Unknown keys are refused (a misspelt key silently ignored would give wrong truth).
    Errors are LogErrors naming the TOML file.
    """
    if columns is None:
        return {}
    mpath = Path(columns)
    try:
        text = mpath.read_bytes().decode("utf-8")
        m = tomllib.loads(text)
    except OSError as e:
        raise LogError(mpath, f"column mapping cannot be opened: {e.strerror or e}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise LogError(mpath, f"is not a valid TOML column mapping: {e}") from None
    allowed = {**COMMON_KEYS, **extra_keys}
    for k, v in m.items():
        if k not in allowed:
            raise LogError(
                mpath, f"unknown key {k!r} in the column mapping; allowed: {', '.join(allowed)}"
            )
        if not isinstance(v, allowed[k]) or isinstance(v, bool) and bool not in allowed[k]:
            want = " or ".join(t.__name__ for t in allowed[k])
            raise LogError(mpath, f"key {k!r} must be a {want}, not {type(v).__name__}")
    tf = m.get("time_format", "auto")
    if tf not in TIME_FORMATS:
        raise LogError(mpath, f"time_format must be one of {', '.join(TIME_FORMATS)}, not {tf!r}")
    if m.get("time_base", "relative") not in TIME_BASES:
        raise LogError(
            mpath, f"time_base must be one of {', '.join(TIME_BASES)}, not {m['time_base']!r}"
        )
    t = m.get("time")
    if isinstance(t, list) and not (t and all(isinstance(x, str) for x in t)):
        raise LogError(mpath, "key 'time' must be a column name or a list of column names")
    off = m.get("utc_offset", 0.0)
    if not (math.isfinite(off) and abs(off) <= 24):  # zones span -12..+14 h
        raise LogError(
            mpath, f"utc_offset must be hours between -24 and 24 (clock ahead of UTC), not {off!r}"
        )
    miss = m.get("missing", [])
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in miss):
        raise LogError(mpath, "key 'missing' must be a list of numbers")
    for k in ("header_line", "data_line"):
        if k in m and m[k] < 1:
            raise LogError(mpath, f"key {k!r} is a 1-based line number (>= 1)")
    m["_path"] = str(mpath)
    return m


def find_column(path: Path, names: Sequence[str], wanted: str, mapping: Mapping[str, Any]) -> int:
    """Index of the column named ``wanted`` by a mapping (exact name, else case-insensitive)."""
    if wanted in names:
        return list(names).index(wanted)
    low = [n.lower() for n in names]
    if wanted.lower() in low:
        return low.index(wanted.lower())
    src = Path(mapping.get("_path", "the column mapping")).name
    have = ", ".join(names[:40]) + (" ..." if len(names) > 40 else "")
    raise LogError(path, f"has no column {wanted!r} (named in {src}); its columns: {have}")


def time_indices(path: Path, names: Sequence[str], mapping: Mapping[str, Any]) -> list[int]:
    """Indices of the time column(s): the mapping's ``time`` (a name, or a list of names to
    join with a space), else the first column with a time-like name, else a ``Date`` +
    ``Time`` pair; ``[]`` when there is none."""
    want = mapping.get("time")
    if want is not None:
        wanted = [want] if isinstance(want, str) else list(want)
        return [find_column(path, names, w, mapping) for w in wanted]
    idx = [i for i, n in enumerate(names) if is_time_name(n)][:1]
    if not idx:
        low = [n.strip().lower() for n in names]
        if "date" in low and "time" in low:
            idx = [low.index("date"), low.index("time")]
    return idx


def time_column_cells(
    path: Path, table: Table, mapping: Mapping[str, Any]
) -> tuple[np.ndarray | None, list[int]]:
    """The time-stamp strings of a table and the indices of the column(s) they came from
    (see :func:`time_indices`); ``(None, [])`` when there is no time column."""
    idx = time_indices(path, table.names, mapping)
    if not idx:
        return None, []
    return _stamps(table.cells, idx), idx


def _stamps(cells: Sequence[np.ndarray], idx: Sequence[int]) -> np.ndarray:
    """The time-stamp strings of columns ``idx`` (several are joined with a space)."""
    out = cells[idx[0]].astype(str)
    for i in idx[1:]:
        out = np.char.add(np.char.add(out, " "), cells[i].astype(str))
    return out.astype(object)


# ---------------------------------------------------------------------------------- values
class Tally:
    """Counts of values set to NaN, per column: error sentinels, impossible values, missing.

    ``-99.x`` (-100 < x <= -99) and values <= -999 (-999, -9999...) are instrument or logger
    error codes; the mapping's ``missing`` list adds others.
    """

    def __init__(self, missing: Sequence[float] = ()):
        self.missing = np.asarray(list(missing), dtype=np.float64)
        self.sentinels: dict[str, int] = {}
        self.out_of_range: dict[str, int] = {}
        self.unreadable: dict[str, int] = {}

    def clean(
        self,
        key: str,
        x: np.ndarray,
        lo: float | None = None,
        hi: float | None = None,
        sentinel: bool = True,
    ) -> np.ndarray:
        """``x`` with sentinels and values outside ``[lo, hi]`` set to NaN (a copy), counted."""
        x = np.array(x, dtype=np.float64)
        if sentinel:
            bad = ((x > -100.0) & (x <= -99.0)) | (x <= -999.0)
            if len(self.missing):
                bad |= np.isin(x, self.missing)
            nb = int(bad.sum())
            if nb:
                self.sentinels[key] = self.sentinels.get(key, 0) + nb
                x[bad] = np.nan
        with np.errstate(invalid="ignore"):
            oor = np.zeros(len(x), dtype=bool)
            if lo is not None:
                oor |= x < lo
            if hi is not None:
                oor |= x > hi
        no = int(oor.sum())
        if no:
            self.out_of_range[key] = self.out_of_range.get(key, 0) + no
            x[oor] = np.nan
        return x

    def count_unreadable(self, key: str, n: int) -> None:
        if n:
            self.unreadable[key] = self.unreadable.get(key, 0) + n

    def report(self, flight: Flight, what: str = "column") -> None:
        """Store the counts in ``meta.info`` and warn once per kind."""
        info = flight.meta.info
        for name, d, text in (
            ("sentinels", self.sentinels, "error values (-99.x, -9999 ...)"),
            ("out_of_range", self.out_of_range, "physically impossible values"),
            ("unreadable", self.unreadable, "empty or unreadable cells"),
        ):
            if d:
                info[name] = dict(sorted(d.items()))
                per = ", ".join(f"{k} {v}" for k, v in sorted(d.items()))
                flight.warn(f"{sum(d.values())} {text} set to NaN (per {what}: {per})")


def rotate(n: np.ndarray, e: np.ndarray, bearing_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal components in a frame whose "north" axis points at ``bearing_deg``
    (clockwise from true north) -> true north / east components.
    """
    psi = math.radians(bearing_deg)
    c, s = math.cos(psi), math.sin(psi)
    return n * c - e * s, n * s + e * c


def wind_columns(
    n: np.ndarray, e: np.ndarray, d: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """``wind_n``, ``wind_e`` (``wind_d``), ``speed`` (3-D when ``d`` is given) and
    ``direction_from`` (rad, meteorological, from the horizontal components; NaN where a
    component is NaN or the horizontal wind is exactly zero).
    """
    cols = {"wind_n": n, "wind_e": e}
    # in place where it can be: a large file's columns are not copied more than needed
    if d is not None:
        cols["wind_d"] = d
        speed = n * n
        speed += e * e
        speed += d * d
        cols["speed"] = np.sqrt(speed, out=speed)
    else:
        cols["speed"] = np.hypot(n, e)
    with np.errstate(invalid="ignore"):
        calm = ~(np.hypot(n, e) > 0)
    # no direction for a calm (exactly zero horizontal wind): atan2 would say south
    cols["direction_from"] = direction_from(n, e)
    cols["direction_from"][calm] = np.nan
    return cols


def progress_every(
    progress: Callable[[float], None] | None, total: int, step: int = 20000
) -> Callable[[int], None]:
    """A function of the item number that calls ``progress`` every ``step`` items."""
    if progress is None or total <= 0:
        return lambda i: None

    def tick(i: int) -> None:
        if i % step == 0:
            progress(min(i / total, 1.0))

    return tick
