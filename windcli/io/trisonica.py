"""TriSonica Mini ultrasonic anemometer files: raw serial captures and CSV logs.

Forms read (FORMATS.md section 3):

* **tagged serial lines**, one record per line, tag/value pairs separated by two spaces or one
  space before a minus sign (``S  05.2 D  112 U -01.9 V  04.7 W  01.1 T  22.6``), by commas
  (``S  05.2,D  112,...``) or with colons (``S: 05.2,...``); a host time stamp may precede each
  line (ISO 8601, or epoch seconds);
* **untagged lines** (values only): their field order is not in FORMATS.md, so it must be
  given (``order = ["S", "D", "U", "V", "W", "T"]`` in a ``--columns`` TOML, or the
  ``tag_order`` argument); the instrument's ``display`` command lists it;
* **CSV logs**: a header line, a time column and one column per tag (``S``, ``U``, ``Um``...),
  or columns named by a ``--columns`` TOML.

``--columns`` TOML for TriSonica files: the common keys of :mod:`windcli.io.truth_common`
(``time``, ``time_format``, ``utc_offset``, ``delimiter``, ``header_line``, ``data_line``,
``missing``) plus::

    order = ["S", "D", "U", "V", "W", "T"]   # untagged lines: the tag of each field
    [tags]                                   # CSV: tag = "column name in the file"
    U = "u_sonic"
    V = "v_sonic"
    W = "w_sonic"
    T = "t_sonic"

Wind (derived in FORMATS.md): the instrument's "blowing-to" components along its N mark and
90 degrees clockwise from it are, by ``orientuv`` setting, otsm n = -U, e = -V; std n = V,
e = U; ati n = -U, e = V. With the N mark at ``bearing`` psi (degrees clockwise from true
north): wind_n = n cos psi - e sin psi, wind_e = n sin psi + e cos psi, wind_d = -W.
Without ``orientuv`` the reader takes otsm (the manual's example fits it), unless the
instrument's own ``D`` tag (direction FROM, relative to the N mark) clearly fits another
setting, which is then used and reported. ``-99.x`` values are instrument errors: NaN,
counted in ``meta.info["sentinels"]``; impossible values (``|W| > 100 m/s``, a temperature of
55889220 degC) likewise in ``meta.info["out_of_range"]``. A record whose ``S`` or ``S2`` is an
error code has no valid wind (the instrument writes placeholder zeros for ``U``/``V``): its
wind columns are NaN, the row is kept.

Long files are read in chunks of lines (:class:`windcli.io.truth_common.LineChunks`), each
turned into numbers before the next is read, so that the peak memory stays under about twice
the file's size for the instrument's usual lines (a dense CSV of short numbers: about three
times).

Streams: ``wind_truth`` (t, wind_n, wind_e, wind_d, speed 3-D, direction_from, temperature,
pressure, humidity, raw_<tag> in the instrument's units), or with ``on_vehicle`` the
``air_relative`` stream (air_x, air_y, air_z: the air velocity relative to the instrument,
blowing-to, x toward the N mark, y 90 degrees clockwise from it seen from above, z down;
airspeed; no NED wind claimed).
"""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.geometry import direction_from
from windcli.io import truth_common as tc

NAME = "trisonica"
DESCRIPTION = "TriSonica Mini anemometer: tagged serial captures (with or without host time) or CSV"

ORIENTUV = ("otsm", "std", "ati")
DEFAULT_ORIENTUV = "otsm"

#: tag -> (unit, lowest, highest possible value, -99.x is an error code)
TAGS: dict[str, tuple[str, float | None, float | None, bool]] = {
    "S": ("m/s", 0.0, 100.0, True),
    "S2": ("m/s", 0.0, 100.0, True),
    "D": ("deg", -360.0, 360.0, True),
    "DV": ("deg", -180.0, 180.0, True),
    "U": ("m/s", -100.0, 100.0, True),
    "V": ("m/s", -100.0, 100.0, True),
    "W": ("m/s", -100.0, 100.0, True),
    "T": ("degC", -80.0, 100.0, True),
    "C": ("m/s", 250.0, 450.0, True),
    "RHST": ("degC", -80.0, 100.0, True),
    "RHSH": ("%", 0.0, 105.0, True),
    "H": ("%", 0.0, 105.0, True),
    "DP": ("degC", -90.0, 60.0, True),
    "PST": ("degC", -80.0, 100.0, True),
    "P": ("hPa", 200.0, 1100.0, True),
    "AD": ("kg/m^3", 0.3, 2.0, True),
    # level sensor and compass raw counts: any integer, -99 included, is a valid reading
    "AX": ("1", None, None, False),
    "AY": ("1", None, None, False),
    "AZ": ("1", None, None, False),
    "PI": ("deg", -180.0, 180.0, True),
    "RO": ("deg", -180.0, 180.0, True),
    "MT": ("degC", -80.0, 100.0, True),
    "MX": ("1", None, None, False),
    "MY": ("1", None, None, False),
    "MZ": ("1", None, None, False),
    "MD": ("deg", -360.0, 360.0, True),
    "TD": ("deg", -360.0, 360.0, True),
}
WIND_TAGS = {"S", "D", "U", "V", "W", "T"}

# CSV header names that mean a tag (lower case, units in brackets stripped)
_ALIASES = {
    "speed": "S",
    "speed3d": "S",
    "speed2d": "S2",
    "s2d": "S2",
    "direction": "D",
    "dir": "D",
    "temperature": "T",
    "temp": "T",
    "humidity": "H",
    "rh": "H",
    "pressure": "P",
    "density": "AD",
    "pitch": "PI",
    "roll": "RO",
    "heading": "MD",
}

_NUM = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)"
_PAIR = rf"([A-Za-z][A-Za-z0-9]*)(?:\s*:\s*|\s+)({_NUM})"
_SEP = r"(?:\s*[,;]\s*|\s+)"
PAIR_RE = re.compile(_PAIR)
TAGGED_RE = re.compile(rf"{_PAIR}(?:{_SEP}{_PAIR})*\s*[,;]?")
VALUES_RE = re.compile(rf"{_NUM}(?:{_SEP}{_NUM})*\s*[,;]?")
_STAMP_ISO_RE = re.compile(rf"\s*[\[\"']?({tc.ISO_RE.pattern})[\]\"']?(?:\s*[,;]\s*|\s+)")
_STAMP_NUM_RE = re.compile(rf"\s*({_NUM})(?:\s*[,;]\s*|\s+)(?=[A-Za-z])")


# ---------------------------------------------------------------------------------- lines
def _split_stamp(line: str, tagged: bool = True) -> tuple[str, str]:
    """(host time stamp or '', the record) of one line."""
    m = _STAMP_ISO_RE.match(line)
    if m:
        return m.group(1), line[m.end() :]
    if tagged:
        m = _STAMP_NUM_RE.match(line)
        if m:
            return m.group(1), line[m.end() :]
    return "", line


def parse_tagged(line: str) -> tuple[str, list[tuple[str, str]]] | None:
    """(time stamp, [(TAG, value), ...]) of a tagged line, or None when it is not one."""
    stamp, body = _split_stamp(line)
    body = body.strip()
    if not body or not TAGGED_RE.fullmatch(body):
        return None
    return stamp, [(t.upper(), v) for t, v in PAIR_RE.findall(body)]


def _delimiter_style(line: str) -> str:
    _, body = _split_stamp(line)
    if ":" in body:
        return "colon"
    if "," in body:
        return "comma"
    if ";" in body:
        return "semicolon"
    return "space"


def _tag_of_header(name: str) -> str | None:
    """The tag a CSV column name stands for (``U``, ``Um``, ``U (m/s)``, ``speed``...)."""
    n = re.sub(r"\s*[\(\[].*?[\)\]]\s*$", "", name.strip().strip('"')).strip()
    if n in TAGS:
        return n
    if len(n) == 2 and n[1] == "m" and n[0] in WIND_TAGS:  # Um, Vm, Wm...
        return n[0]
    return _ALIASES.get(n.lower().replace(" ", "").replace("_", ""))


# ---------------------------------------------------------------------------------- detect
def detect(path: Path, head: bytes) -> int:
    """80 for tagged TriSonica lines, 60 for a CSV with U/V/W or S/D tag columns, else 0."""
    try:
        lines = tc.head_lines(head, 40)
        if not lines:
            return 0
        n_ok = 0
        for ln in lines:
            p = parse_tagged(ln)
            if p is not None and len({t for t, _ in p[1]} & WIND_TAGS) >= 3:
                n_ok += 1
        if n_ok >= max(1, (len(lines) + 1) // 2):
            return 80
        delim = tc.guess_delimiter(lines[0])
        if delim == "whitespace":
            return 0
        names = tc.split_fields(lines[0], delim)
        # the instrument's own tag names only (U, Um...): "Speed", "Direction" are too common
        tags = {_tag_of_header(n) for n in names if n in TAGS or (len(n) == 2 and n[1] == "m")}
        if not ({"U", "V", "W"} <= tags or {"S", "D"} <= tags):
            return 0
        for ln in lines[1:4]:
            f = tc.split_fields(ln, delim)
            if len(f) == len(names) and any(re.fullmatch(_NUM, x) for x in f):
                return 60
        return 0
    except Exception:  # detect must never raise, whatever the bytes
        return 0


# ---------------------------------------------------------------------------------- read
def read(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    orientuv: str | None = None,
    bearing: float | None = None,
    on_vehicle: bool | None = None,
    columns: str | Path | None = None,
    rate: float | None = None,
    time_offset: float | None = None,
    tag_order: Sequence[str] | str | None = None,
) -> Flight:
    """Read a TriSonica Mini file.

    Parameters
    ----------
    path
        Serial capture (tagged or untagged lines, optional host time stamps) or CSV log.
    progress
        Called with the fraction done (0..1) on long files.
    orientuv
        The instrument's ``orientuv`` setting: ``otsm``, ``std`` or ``ati`` (default: otsm,
        or the one the ``D`` tag fits).
    bearing
        Bearing of the instrument's N mark, degrees clockwise from true north (default 0).
    on_vehicle
        The instrument rides on the vehicle: write ``air_relative`` (instrument frame)
        instead of ``wind_truth``.
    columns
        TOML mapping (``[tags]`` for CSV columns, ``order`` for untagged lines, time keys).
    rate
        Sample rate (Hz) for files without time stamps.
    time_offset
        Seconds added to the file's time stamps (a known clock offset).
    tag_order
        Tags of the fields of untagged lines (list, or a comma/space separated string).

    Returns
    -------
    Flight
        One stream, ``wind_truth`` or ``air_relative``.
    """
    path = Path(path)
    if orientuv is not None and orientuv not in ORIENTUV:
        raise LogError(path, f"orientuv must be one of {', '.join(ORIENTUV)}, not {orientuv!r}")
    for name, v in (("bearing", bearing), ("time_offset", time_offset)):
        if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
            raise LogError(path, f"{name} must be a finite number, not {v!r}")
    mapping = tc.load_mapping(columns, {"order": (list,), "tags": (dict,)})
    order = _order(path, mapping, tag_order)

    # the file is read a quarter MiB at a time: the whole text as Python strings (and the
    # tokens of every line) would take some 25 times the file's size
    chunks = tc.LineChunks(path, None if progress is None else (lambda frac: progress(0.65 * frac)))
    first = _first_lines(chunks, mapping)
    data = [ln for ln in first if tc.is_data_line(ln)]
    if not data:
        raise LogError(path, "has no data lines (it is empty or only comments)")
    flight = Flight()
    info = flight.meta.info
    info["instrument"] = "TriSonica Mini"
    clock = _Clock(mapping)
    later = itertools.chain([first], chunks)

    form = _form(data, mapping, order)
    if form == "tagged":
        vals, units_of, secs, row_index = _read_tagged(path, flight, later, chunks, data, clock)
        info["delimiter"] = Counter(_delimiter_style(ln) for ln in data[:200]).most_common(1)[0][0]
    elif form == "untagged":
        vals, units_of, secs, row_index = _read_untagged(path, flight, later, order, clock)
    elif form == "csv":
        vals, units_of, secs, row_index = _read_csv(path, flight, first, chunks, mapping, clock)
    else:
        raise LogError(
            path,
            "does not look like TriSonica output (no tagged records such as 'S  05.2 D  112', "
            "no CSV header of tag names, no lines of values)",
        )
    del first, data, later
    info["form"] = form
    info["records"] = int(len(row_index))
    if progress is not None:
        progress(0.7)

    n = len(row_index)
    if secs is None:
        t = tc.time_base(
            flight,
            path,
            n,
            stamps=None,
            mapping=mapping,
            rate=rate,
            time_offset=time_offset,
            row_index=row_index,
        )
    else:
        # the rows' times were parsed chunk by chunk against one reference stamp; time_base
        # on that stamp alone sets the flight's clock (utc_epoch, time_source, warnings) as
        # it would for the whole column, and raises when no stamp at all was readable
        tc.time_base(
            flight,
            path,
            1,
            stamps=np.array([clock.ref if clock.ref is not None else ""], dtype=object),
            mapping={**mapping, "time_format": clock.kind or mapping.get("time_format", "auto")},
            rate=rate,
            time_offset=time_offset,
        )
        t = secs
    del row_index

    fail = _speed_failed(vals)
    tally = tc.Tally(mapping.get("missing", []))
    clean: dict[str, np.ndarray] = {}
    for tag in list(vals):
        unit, lo, hi, sent = TAGS.get(tag, ("", None, None, True))
        x = tally.clean(tag, vals.pop(tag), lo, hi, sentinel=sent)  # raw column freed
        if not sent:
            x[~np.isfinite(x)] = np.nan
        clean[tag] = x
    tally.report(flight, what="tag")

    cols, units = _wind(path, flight, clean, fail, orientuv, bearing, bool(on_vehicle))
    for tag, x in clean.items():
        key = "raw_" + re.sub(r"\W", "_", tag.lower())
        cols[key] = x
        units[key] = TAGS[tag][0] if tag in TAGS else units_of.get(tag, "")
    out = {"t": t, **cols}
    name = "air_relative" if on_vehicle else "wind_truth"
    attrs = {"instance": 0, "primary": True, "source": f"TriSonica Mini ({form})"}
    flight.add_columns(name, out, units, attrs)
    if name not in flight:
        raise LogError(path, "has no record with a readable time")
    if progress is not None:
        progress(1.0)
    return flight


def _order(path: Path, mapping: dict, tag_order) -> list[str] | None:
    order = tag_order if tag_order is not None else mapping.get("order")
    if order is None:
        return None
    if isinstance(order, str):
        order = [x for x in re.split(r"[\s,;]+", order) if x]
    if not order or not all(
        isinstance(x, str) and re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", x) for x in order
    ):
        raise LogError(path, "the tag order must be a list of tag names such as S, D, U, V, W, T")
    order = [x.upper() for x in order]
    if len(set(order)) != len(order):
        raise LogError(path, "the tag order names a tag twice")
    return order


def _form(data: list[str], mapping: dict, order) -> str:
    """'tagged', 'untagged' or 'csv' from the first data lines."""
    if mapping.get("tags"):
        return "csv"
    sample = data[:50]
    n_tag = sum(1 for ln in sample if parse_tagged(ln) is not None)
    if n_tag * 2 >= len(sample):
        return "tagged"
    delim = tc.guess_delimiter(data[0])
    names = tc.split_fields(data[0], delim)
    if delim != "whitespace" and not any(re.fullmatch(_NUM, x) for x in names):
        if any(_tag_of_header(x) for x in names) or mapping.get("time"):
            return "csv"  # a header line of tag (and time) names
    n_val = sum(1 for ln in sample if VALUES_RE.fullmatch(_split_stamp(ln, False)[1].strip()))
    if n_val * 2 >= len(sample) or order is not None:
        return "untagged"
    return "unknown"


def _first_lines(chunks: Iterator[list[str]], mapping: dict) -> list[str]:
    """The first chunks, enough of them to hold 200 data lines (the sample that tells the
    form and the layout) and the lines a mapping's ``header_line`` / ``data_line`` name."""
    need = max(int(mapping.get("header_line") or 0), int(mapping.get("data_line") or 0))
    first: list[str] = []
    n_data = 0
    for lines in chunks:
        first += lines
        n_data += sum(map(tc.is_data_line, lines))
        if len(first) > need and n_data >= 200:
            break
    return first


class _Clock(tc.Clock):
    """:class:`truth_common.Clock` over the pieces of one chunk: their stamps are parsed
    together in file order, so the reference is the first readable stamp of the file and
    every chunk is on the clock the whole column would have had."""

    def __init__(self, mapping: dict):
        super().__init__(mapping.get("time_format", "auto"), mapping.get("utc_offset", 0.0))

    def convert(self, pieces: list[_Piece]) -> None:
        """Replace the stamps of one chunk's pieces by their seconds (NaN: unreadable)."""
        timed = [p for p in pieces if p.stamps is not None]
        if not timed:
            return
        rows = np.concatenate([p.rows for p in timed])
        order = np.argsort(rows, kind="stable")
        stamps = np.concatenate([p.stamps for p in timed])
        secs = np.empty(len(rows))
        secs[order] = self.seconds(stamps[order])
        k = 0
        for p in timed:
            n = len(p.rows)
            p.secs, p.stamped, p.stamps = secs[k : k + n], p.stamps != "", None
            k += n


@dataclass
class _Piece:
    """Records of one tag layout from one chunk: file row ordinals, host time stamps (None
    without), the tags and their values (one array per tag); the stamps become ``secs`` (and
    ``stamped``) through :meth:`_Clock.convert`."""

    rows: np.ndarray
    stamps: np.ndarray | None
    sig: tuple[str, ...]
    vals: list[np.ndarray | None]
    secs: np.ndarray | None = None
    stamped: np.ndarray | None = None


def _columns_of(vals: np.ndarray) -> list[np.ndarray]:
    """The columns of a (rows x tags) array as separate arrays (copies, not views of it), so
    that :func:`_collect` can free them one by one."""
    return [vals[:, j].copy() for j in range(vals.shape[1])]


def _pieces(records: list[tuple[int, str, tuple[str, ...], list[str]]]) -> list[_Piece]:
    """(row, stamp, tags, values) records -> one piece per tag layout."""
    groups: dict[tuple[str, ...], list[int]] = {}
    for i, r in enumerate(records):
        groups.setdefault(r[2], []).append(i)
    out = []
    for sig, idx in groups.items():
        rows = np.array([records[i][0] for i in idx], dtype=np.int64)
        stamps = np.array([records[i][1] for i in idx], dtype=object)
        vals = np.array([records[i][3] for i in idx], dtype=np.float64).reshape(len(idx), len(sig))
        out.append(_Piece(rows, stamps, sig, _columns_of(vals)))
    return out


def _collect(
    flight: Flight, pieces: list[_Piece]
) -> tuple[dict[str, np.ndarray], np.ndarray | None, np.ndarray]:
    """Columns in file order from pieces: NaN where a record lacks a tag. Returns the tag
    columns, the seconds of the host time stamps (None without) and the row ordinals. The
    pieces are emptied as they are copied, so that the values are never held twice."""
    pieces[:] = [p for p in pieces if len(p.rows)]
    rows = np.concatenate([p.rows for p in pieces])
    order = np.argsort(rows, kind="stable")
    pos = np.empty(len(rows), dtype=np.int64)
    pos[order] = np.arange(len(rows))  # where each piece row lands in file order
    row_index = rows[order]
    del rows, order
    n = len(row_index)
    total: Counter = Counter()
    for p in pieces:
        total[p.sig] += len(p.rows)
    tags: list[str] = []
    for sig, _ in total.most_common():
        tags += [x for x in sig if x not in tags]
    starts = np.cumsum([0] + [len(p.rows) for p in pieces])
    at = [pos[starts[i] : starts[i + 1]] for i in range(len(pieces))]
    secs = np.full(n, np.nan)
    stamped = np.zeros(n, dtype=bool)
    for p, where in zip(pieces, at, strict=True):
        if p.secs is not None:
            secs[where] = p.secs
            stamped[where] = p.stamped
        p.secs = p.stamped = None
    vals = {}
    for tag in tags:
        col = vals[tag] = np.full(n, np.nan)
        for p, where in zip(pieces, at, strict=True):
            if tag in p.sig:
                j = p.sig.index(tag)
                col[where] = p.vals[j]
                p.vals[j] = None  # its memory goes back as the columns fill
    n_stamped = int(np.count_nonzero(stamped))
    if n_stamped == 0:
        return vals, None, row_index
    if n_stamped * 2 < n:
        flight.warn(f"only {n_stamped} of {n} records have a host time stamp: time stamps ignored")
        return vals, None, row_index
    if n_stamped < n:
        flight.warn(f"{n - n_stamped} records have no host time stamp and are dropped")
        secs[~stamped] = np.nan
    return vals, secs, row_index


_CHAR_DIGIT = np.zeros(256, dtype=bool)
_CHAR_DIGIT[np.frombuffer(b"0123456789", np.uint8)] = True
_CHAR_SIGN = np.zeros(256, dtype=bool)
_CHAR_SIGN[np.frombuffer(b"+-", np.uint8)] = True
_CHAR_DOT = np.zeros(256, dtype=bool)
_CHAR_DOT[ord(".")] = True


def _strict_numbers(tokens: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float values of string tokens and the mask of those that follow the grammar ``_NUM``
    (optional leading sign, digits, at most one point, at least one digit), checked for all
    tokens at once on their bytes rather than with a regular expression each.
    """
    m = len(tokens)
    if m == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    lens = np.fromiter(map(len, tokens), dtype=np.int64, count=m)
    ok = lens > 0
    b = np.frombuffer("".join(tokens).encode("ascii", "replace"), np.uint8)
    starts = np.cumsum(lens) - lens
    st = np.minimum(starts, max(len(b) - 1, 0))
    digit, sign, dot = _CHAR_DIGIT[b], _CHAR_SIGN[b], _CHAR_DOT[b]
    first = np.zeros(len(b), dtype=bool)
    first[starts[ok]] = True
    other = ~(digit | sign | dot)
    ok &= np.add.reduceat(digit, st) > 0
    ok &= np.add.reduceat(dot, st) <= 1
    ok &= np.add.reduceat(other | (sign & ~first), st) == 0
    x = np.full(m, np.nan)
    if ok.any():
        x[ok] = tokens[ok].astype(np.float64)
    return x, ok & np.isfinite(x)


def _layout(line: str, sig: tuple[str, ...]) -> tuple[int, list[str]] | None:
    """(number of stamp tokens, tag tokens) of a line split on blanks, commas, semicolons."""
    toks = line.replace(",", " ").replace(";", " ").split()
    ns = len(toks) - 2 * len(sig)
    if ns < 0 or ns > 2 or "," in " ".join(toks[:ns]):
        return None
    tag_toks = toks[ns::2]
    if [t.rstrip(":").upper() for t in tag_toks] != list(sig):
        return None
    return ns, tag_toks


def _fast_tagged(data: list[str], ns: int, tag_toks: list[str]) -> tuple[np.ndarray, ...]:
    """The lines that follow the file's usual layout exactly, read column-wise.

    Returns (rows, stamps, values, ok) with ``ok`` the mask of lines read here; the others go
    through the per-line parser. Splitting on blanks then checking every tag token and every
    value at once is ~8x faster than a regular expression per line.
    """

    ntok = ns + 2 * len(tag_toks)
    toks = [ln.replace(",", " ").replace(";", " ").split() for ln in data]
    cand = np.array([len(t) == ntok for t in toks], dtype=bool)
    idx = np.flatnonzero(cand)
    ok = np.zeros(len(data), dtype=bool)
    if len(idx) == 0:
        return idx, np.array([], dtype=object), np.zeros((0, len(tag_toks))), ok
    arr = np.array([toks[i] for i in idx], dtype=object).reshape(len(idx), ntok)
    good = (arr[:, ns::2] == np.array(tag_toks, dtype=object)).all(axis=1)
    raw = arr[:, ns + 1 :: 2]
    x, strict = _strict_numbers(raw.ravel())
    vals = x.reshape(raw.shape)
    good &= strict.reshape(raw.shape).all(axis=1)
    if ns:
        # an unreadable stamp becomes NaN in parse_times and its row is dropped there
        stamps = arr[:, 0] if ns == 1 else arr[:, 0] + " " + arr[:, 1]
    else:
        stamps = np.full(len(idx), "", dtype=object)
    ok[idx[good]] = True
    return idx[good], stamps[good], vals[good], ok


def _read_tagged(path, flight, lines_of, chunks, sample_lines, clock):
    """``lines_of``: the chunks to read (``chunks`` with the first lines in front)."""
    sample = [p for p in (parse_tagged(ln) for ln in sample_lines[:200]) if p is not None]
    lay = dom0 = None
    if sample:
        dom0 = Counter(tuple(t for t, _ in p[1]) for p in sample).most_common(1)[0][0]
        lay = next((x for x in (_layout(ln, dom0) for ln in sample_lines[:200]) if x), None)
    fast: list[_Piece] = []  # the usual layout, read column-wise
    other: list[_Piece] = []  # the lines the per-line parser read
    lengths: dict[tuple[str, ...], list[int]] = {}  # a sample of line lengths per layout
    bad = offset = 0
    last = ""
    for lines in lines_of:
        data = [ln for ln in lines if tc.is_data_line(ln)]
        if not data:
            continue
        last = data[-1]
        fast_ok = np.zeros(len(data), dtype=bool)
        new: list[_Piece] = []
        if lay is not None:
            rows, stamps, vals, fast_ok = _fast_tagged(data, *lay)
            if len(rows):
                cols = _columns_of(vals)
                new.append(_Piece(rows + offset, stamps if lay[0] else None, dom0, cols))
                seen = lengths.setdefault(dom0, [])
                seen += [len(data[i]) for i in rows[: max(0, 1000 - len(seen))]]
        parsed = []
        for k in np.flatnonzero(~fast_ok):
            p = parse_tagged(data[k])
            if p is None:
                bad += 1
                continue
            stamp, pairs = p
            sig = tuple(t for t, _ in pairs)
            parsed.append((int(k) + offset, stamp, sig, [v for _, v in pairs]))
            seen = lengths.setdefault(sig, [])
            if len(seen) < 1000:
                seen.append(len(data[k]))
        slow = _pieces(parsed)
        clock.convert(new + slow)
        fast += new
        other += slow
        offset += len(data)
    if not fast and not other:
        raise LogError(path, "has no readable TriSonica records")
    sigs: Counter = Counter()
    for p in fast + other:
        sigs[p.sig] += len(p.rows)
    dom = sigs.most_common(1)[0][0]
    dom_len = float(np.median(lengths[dom])) if lengths.get(dom) else 0.0
    keep = fast
    truncated = merged = 0
    for p in other:
        sig = p.sig
        if sig != dom:
            if len(sig) < len(dom) and sig == dom[: len(sig)]:
                truncated += len(p.rows)
                continue
            if len(set(sig)) != len(sig) or any(x not in TAGS and x not in dom for x in sig):
                merged += len(p.rows)
                continue
        keep.append(p)
    if not chunks.ended and len(last) < dom_len:
        # the file ends inside its last line: its last value may be cut
        for p in keep:
            m = p.rows != offset - 1
            if not m.all():
                truncated += int(np.count_nonzero(~m))
                p.rows, p.vals = p.rows[m], [x[m] for x in p.vals]
                if p.secs is not None:
                    p.secs, p.stamped = p.secs[m], p.stamped[m]
    skipped = bad + truncated + merged
    if skipped:
        flight.meta.skipped_records += skipped
        parts = []
        if bad:
            parts.append(f"{bad} unreadable")
        if truncated:
            parts.append(f"{truncated} truncated")
        if merged:
            parts.append(f"{merged} with repeated or unknown tags")
        flight.warn(f"{skipped} lines skipped ({', '.join(parts)})")
    if not any(len(p.rows) for p in keep):
        raise LogError(path, "has no complete TriSonica records")
    vals, secs, row_index = _collect(flight, keep)
    flight.meta.info["tags"] = list(vals)
    return vals, {}, secs, row_index


def _read_untagged(path, flight, chunks, order, clock):
    if order is None:
        raise LogError(
            path,
            "holds untagged TriSonica lines (values only) whose field order is not documented; "
            'give it as order = ["S", "D", "U", "V", "W", "T"] (your unit\'s order) in a '
            "--columns TOML file",
        )
    pieces: list[_Piece] = []
    bad = offset = 0
    for lines in chunks:
        data = [ln for ln in lines if tc.is_data_line(ln)]
        recs = []
        for k, ln in enumerate(data):
            stamp, body = _split_stamp(ln, tagged=False)
            body = body.strip()
            if not VALUES_RE.fullmatch(body):
                bad += 1
                continue
            vals = re.findall(_NUM, body)
            if not stamp and len(vals) == len(order) + 1:
                stamp, vals = vals[0], vals[1:]  # an epoch-seconds host stamp
            if len(vals) != len(order):
                bad += 1
                continue
            recs.append((k + offset, stamp, tuple(order), vals))
        new = _pieces(recs)
        clock.convert(new)
        pieces += new
        offset += len(data)
    if bad:
        flight.meta.skipped_records += bad
        flight.warn(f"{bad} lines skipped (unreadable, or not {len(order)} values)")
    if not any(len(p.rows) for p in pieces):
        raise LogError(path, f"has no line of {len(order)} values as the tag order says")
    vals, secs, row_index = _collect(flight, pieces)
    flight.meta.info["tags"] = list(order)
    return vals, {}, secs, row_index


def _read_csv(path, flight, first, chunks, mapping, clock):
    """A CSV log, chunk by chunk: the first lines give the header (and a TOA5 units line);
    each later chunk is read as a table under the same header."""

    def table_of(lines, head: bool):
        keys = (
            {"header_line": 1, "data_line": 2, "delimiter": delim}
            if not head
            else {
                "header_line": mapping.get("header_line"),
                "data_line": mapping.get("data_line"),
                "delimiter": mapping.get("delimiter"),
            }
        )
        return tc.read_table(
            path,
            lines,
            **keys,
            text_columns=lambda names: tc.time_indices(path, names, mapping),
        )

    delim = None
    table = table_of(first, True)
    names, delim, units_line = table.names, table.delimiter, table.units
    header = (" " if delim == "whitespace" else delim).join(names)
    if not mapping.get("tags"):
        _refuse_vehicle_record(path, names)
    tidx = tc.time_indices(path, names, mapping)
    chosen: dict[str, int] = {}
    if mapping.get("tags"):
        for tag, col in mapping["tags"].items():
            if not isinstance(col, str):
                raise LogError(mapping["_path"], f"[tags] {tag} must be a column name")
            chosen[tag.upper()] = tc.find_column(path, names, col, mapping)
    else:
        for i, name in enumerate(names):
            tag = _tag_of_header(name)
            if i in tidx or tag is None:
                continue
            if tag in chosen:
                flight.warn(f"column {name!r} ignored: tag {tag} already read from another column")
                continue
            chosen[tag] = i
    if not chosen:
        raise LogError(
            path,
            "has no TriSonica tag columns (S, D, U, V, W, T...); name them under [tags] in a "
            "--columns TOML file",
        )
    pieces: list[_Piece] = []
    skipped = unreadable = offset = 0
    while table is not None:
        skipped += table.skipped
        cols = []
        for i in chosen.values():
            x, nbad = tc.to_float(table.cells[i])
            unreadable += nbad
            cols.append(x)
        stamps = tc.time_column_cells(path, table, mapping)[0]
        piece = _Piece(table.row_index + offset, stamps, tuple(chosen), cols)
        clock.convert([piece])
        if piece.stamped is not None:
            # the time column times every row: an empty cell is an unreadable time (its row
            # dropped with the others), not a record without a host stamp
            piece.stamped[:] = True
        pieces.append(piece)
        offset += len(table) + table.skipped
        lines = next(chunks, None)
        table = None if lines is None else table_of([header, *lines], False)
    if skipped:
        flight.meta.skipped_records += skipped
        flight.warn(f"{skipped} lines skipped (not {len(names)} fields as the header)")
    if unreadable:
        flight.warn(f"{unreadable} empty or unreadable cells read as NaN")
    flight.meta.info["tags"] = list(chosen)
    flight.meta.info["columns"] = {tag: names[i] for tag, i in chosen.items()}
    if tidx:
        flight.meta.info["time_column"] = " + ".join(names[i] for i in tidx)
    if not any(len(p.rows) for p in pieces):
        raise LogError(path, "has a header but no complete data line")
    vals, secs, row_index = _collect(flight, pieces)
    units = {tag: units_line[i] for tag, i in chosen.items()} if units_line else {}
    return vals, units, secs, row_index


# the vehicle's own columns in a CSV (names lower case, units and separators removed): a
# TriSonica record with these was logged on the vehicle, next to its GPS and attitude
_VEHICLE_COLUMN_RE = re.compile(
    r"(gps)?(lat|latitude|lon|lng|long|longitude)|.*(latitude|longitude).*|.*yaw.*"
    r"|.*(velocity|groundspeed).*|vel.*|[xyz]speed|speed[xyzned]|v[xyzned]"
)


def _refuse_vehicle_record(path: Path, names: Sequence[str]) -> None:
    """Raise when a TriSonica CSV also carries the vehicle's position, velocity or yaw.

    Such a file is an on-vehicle anemometer record, not a ground station: read as a station
    its anemometer's relative air velocity would be written as the earth-frame wind, and the
    vehicle's roll and pitch taken for the instrument's own tilt (RO / PI tags).
    """
    vehicle, tilt = [], []
    for name in names:
        key = re.sub(r"\s*[\(\[].*?[\)\]]\s*$", "", name.strip().strip('"'))
        key = re.sub(r"[^a-z0-9]", "", key.lower())
        if _tag_of_header(name) in ("RO", "PI"):
            tilt.append(name)
        elif _tag_of_header(name) is None and _VEHICLE_COLUMN_RE.fullmatch(key):
            vehicle.append(name)
    if not vehicle:
        return
    shown = ", ".join(vehicle[:6]) + (f" and {len(vehicle) - 6} more" if len(vehicle) > 6 else "")
    tilt_note = (
        f" (its {' and '.join(tilt)} would be taken for the anemometer's own tilt)" if tilt else ""
    )
    raise LogError(
        path,
        f"looks like an on-vehicle anemometer record, not a ground station: it has vehicle "
        f"columns {shown}{tilt_note}. Which is it? On the vehicle: ingest it as a flight with "
        "--format flight-csv --columns MAP.toml (windcli ingest --columns-template prints one; "
        "map the anemometer's U, V, W to anem_x, anem_y, anem_z in body axes, with the vehicle's "
        "position, velocity and attitude), then give that flight folder to compare --truth or "
        "calibrate --truth, which turn it into NED wind. A ground station after all: name its "
        'anemometer columns under [tags] in a --columns TOML (U = "U", V = "V", ...)',
    )


# ---------------------------------------------------------------------------------- wind
def instrument_components(u, v, orientuv: str) -> tuple[np.ndarray, np.ndarray]:
    """Blowing-to components along the N mark (n) and 90 deg clockwise from it (e)."""
    if orientuv == "otsm":
        return -u, -v
    if orientuv == "std":
        return v, u
    return -u, v  # ati


def _angle_error_deg(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


def fit_orientuv(u, v, d, hspeed, min_speed: float = 0.05) -> dict[str, Any] | None:
    """How well each ``orientuv`` setting reproduces the D tag.

    Returns ``{"errors": {setting: median error deg}, "records": n, "best": setting or None}``
    over records with a horizontal speed of at least ``min_speed`` m/s (below it the
    instrument's rounded components give no direction), or None without such records.
    ``best`` is set only when one setting fits (< 15 deg) and the others clearly do not.
    """
    ok = np.isfinite(u) & np.isfinite(v) & np.isfinite(d) & (hspeed >= min_speed)
    nrec = int(ok.sum())
    if nrec == 0:
        return None
    errs = {}
    for conv in ORIENTUV:
        n, e = instrument_components(u[ok], v[ok], conv)
        fr = np.degrees(direction_from(n, e))
        errs[conv] = float(np.median(_angle_error_deg(fr, d[ok])))
    best = min(errs, key=errs.get)
    clear = errs[best] < 15.0 and all(e > 45.0 for c, e in errs.items() if c != best)
    return {"errors": errs, "records": nrec, "best": best if clear else None}


def _speed_failed(vals: dict[str, np.ndarray]) -> np.ndarray:
    """Records whose S or S2 is an error code: the sonic measurement failed, and U/V/W are
    placeholders then."""
    n_rows = len(next(iter(vals.values())))
    fail = np.zeros(n_rows, dtype=bool)
    for tag in ("S", "S2"):
        if tag in vals:
            x = vals[tag]
            fail |= ((x > -100.0) & (x <= -99.0)) | (x <= -999.0)
    return fail


def _wind(path, flight, clean, fail, orientuv, bearing, on_vehicle):
    """Wind (or relative air) columns and their units from the cleaned tag columns;
    ``fail``: the records with a speed error code (:func:`_speed_failed`)."""
    info = flight.meta.info
    cols: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    nfail = int(fail.sum())

    def wind_tag(tag):
        x = clean[tag].copy()
        x[fail] = np.nan
        return x

    if "U" in clean and "V" in clean:
        u, v = wind_tag("U"), wind_tag("V")
        hs = np.hypot(u, v)
        fit = fit_orientuv(u, v, wind_tag("D"), hs) if "D" in clean else None
        if fit is not None:
            info["orientuv_fit_deg"] = {k: round(e, 1) for k, e in fit["errors"].items()}
        if orientuv is None:
            if fit is not None and fit["best"] is not None:
                orientuv = fit["best"]
                if orientuv != DEFAULT_ORIENTUV:
                    flight.warn(
                        f"orientuv not given: the instrument's D tag fits orientuv={orientuv} "
                        f"(median error {fit['errors'][orientuv]:.0f} deg over {fit['records']} "
                        f"records) and not the default {DEFAULT_ORIENTUV} "
                        f"({fit['errors'][DEFAULT_ORIENTUV]:.0f} deg): using {orientuv}; "
                        "give --orientuv to override"
                    )
                info["orientuv_source"] = "inferred from the D tag"
            else:
                orientuv = DEFAULT_ORIENTUV
                info["orientuv_source"] = (
                    "default (otsm: the manual's example fits it); give --orientuv if the "
                    "instrument was set otherwise"
                )
        else:
            info["orientuv_source"] = "given"
            if fit is not None and fit["errors"][orientuv] > 45.0:
                hint = f"; it fits orientuv={fit['best']}" if fit["best"] else ""
                flight.warn(
                    f"the instrument's D tag disagrees with orientuv={orientuv} (median "
                    f"{fit['errors'][orientuv]:.0f} deg over {fit['records']} records){hint}"
                )
        info["orientuv"] = orientuv
        n, e = instrument_components(u, v, orientuv)
        del u, v, hs  # long files: hold no more columns than the result needs
        info["wind_source"] = "U, V" + (", W" if "W" in clean else "")
    elif ("S2" in clean or "S" in clean) and "D" in clean:
        if "S2" in clean:
            hs = wind_tag("S2")
        elif "W" in clean:
            s3, w = wind_tag("S"), wind_tag("W")
            hs = np.sqrt(np.maximum(s3 * s3 - w * w, 0.0))
        else:
            hs = wind_tag("S")
            flight.warn("no S2 or W tag: the 3-D speed S is taken as the horizontal speed")
        d = np.radians(wind_tag("D"))
        n, e = -hs * np.cos(d), -hs * np.sin(d)  # D is FROM, relative to the N mark
        del hs, d
        info["wind_source"] = ("S2" if "S2" in clean else "S") + ", D"
        if orientuv is not None:
            flight.warn("orientuv does not apply: the file has no U/V tags (wind from S, D)")
    else:
        raise LogError(
            path,
            "has no wind: it needs the U and V tags, or S (or S2) with D; found "
            + (", ".join(clean) or "none"),
        )
    if nfail:
        info["wind_invalidated"] = nfail
        flight.warn(f"{nfail} records have a speed error code (S/S2 -99.x): their wind is NaN")
    w = wind_tag("W") if "W" in clean else None

    if on_vehicle:
        info["on_vehicle"] = True
        if bearing:
            flight.warn("bearing ignored: on a vehicle the air velocity stays in instrument axes")
        cols["air_x"], cols["air_y"] = n, e
        if w is not None:
            cols["air_z"] = -w
        mag = np.sqrt(n * n + e * e + (w * w if w is not None else 0.0))
        cols["airspeed"] = mag
        units.update({"air_x": "m/s", "air_y": "m/s", "air_z": "m/s"})
        info["frame"] = (
            "instrument: x toward the N mark, y 90 deg clockwise from it (seen from above), "
            "z down; air velocity relative to the instrument, blowing-to"
        )
    else:
        psi = float(bearing or 0.0)
        info["bearing"] = psi
        info["bearing_source"] = "given" if bearing is not None else "default 0 (N mark true north)"
        wn, we = tc.rotate(n, e, psi)
        del n, e
        cols.update(tc.wind_columns(wn, we, None if w is None else np.negative(w, out=w)))
    if "T" in clean:
        cols["temperature"] = clean["T"]
    if "P" in clean:
        cols["pressure"] = clean["P"] * 100.0
        info["pressure_unit"] = "P tag read as hPa, stored in Pa (unit unverified)"
    if "H" in clean:
        cols["humidity"] = clean["H"]
    return cols, units
