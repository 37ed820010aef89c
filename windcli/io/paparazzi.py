"""Paparazzi ground-station logs: the ``.log`` + ``.data`` pair, or a ``.data`` alone.

The Paparazzi server writes two files per session:

``NAME.log``
    XML, ``<configuration time_of_day="<unix start>" data_file="NAME.data">`` holding the
    configuration of every aircraft (airframe, flight plan...) and a ``<protocol>`` section with
    the message definitions in force at the time. Old logs spell attributes in upper case
    (``NAME=``, ``TYPE=``), newer ones in lower case; classes are ``<class>`` or ``<msg_class>``.
``NAME.data``
    one text line per message received: ``t ac_id MSG_NAME v1 v2 ...`` with ``t`` in seconds
    since the server started and array values joined by ``,``.

The field list of every message is taken from the ``.log``'s own protocol (layouts and units
changed over the years: GPS ``alt`` was in cm in 2005 and is in mm today, 2005 ATTITUDE was in
int8 degrees). A ``.data`` without its ``.log`` is read with the bundled pprzlink
``messages.xml``; messages whose field count does not match it are reported and skipped, never
guessed, but for one known change: the leading sensor ``id`` field pprzlink added in 2022
(IMU_* ...), matched either way with a warning (:func:`_id_fitted`).

A ``.log`` that stays invalid XML after repair is read for its protocol section alone, by
linear-time scanning, up to :data:`REPAIR_LIMIT` bytes.

Parsing is column-wise and bounded in memory: the ``.data`` is read :data:`CHUNK_BYTES` at a
time, each chunk's lines split into time, aircraft, message name and the rest, and kept per
message as two joined blobs (the times, the rests: about the file's size in all, no object per
line); then each message's blobs are converted to numbers by numpy, a call per blob, so no
Python object is made per value. Lines that do not convert are found by bisection and skipped.

The message -> stream mapping (:func:`build_streams`) is shared with the log-plotter CSV reader
(:mod:`windcli.io.paparazzi_csv`).
"""

from __future__ import annotations

import functools
import importlib.resources
import math
import os
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli import geometry
from windcli.errors import LogError
from windcli.flight import Flight, Stream, check_utc_epoch, clean_time

NAME = "paparazzi"
DESCRIPTION = (
    "Paparazzi ground-station log: the .log (XML configuration + protocol) and .data (text) "
    "pair, or a .data alone"
)

BUNDLED_LABEL = (
    "bundled messages.xml (paparazzi/pprzlink message_definitions/v1.0/messages.xml, "
    "commit f0abfd1a)"
)

#: Telemetry messages the mapping reads; the others are only counted.
MAPPED_MESSAGES = frozenset(
    {
        "IMU_GYRO",
        "IMU_ACCEL",
        "IMU_MAG",
        "IMU_GYRO_SCALED",
        "IMU_ACCEL_SCALED",
        "IMU_MAG_SCALED",
        "GPS",
        "GPS_INT",
        "GPS_LLA",
        "GPS_SOL",
        "ATTITUDE",
        "ROTORCRAFT_FP",
        "AIR_DATA",
        "AIRSPEED",
        "BARO_RAW",
        "BARO_MS5611",
        "AOA",
        "AEROPROBE",
        "ENERGY",
        "BAT",
        "ACTUATORS",
        "WIND_INFO_RET",
        "ESTIMATOR",
        "NAVIGATION_REF",
        "AUTOPILOT_VERSION",
    }
)

_NAME_RE = re.compile(rb"[A-Za-z_][A-Za-z0-9_]*\Z")
_DATA_LINE_RE = re.compile(rb"-?\d+(?:\.\d*)? \d+ [A-Za-z_][A-Za-z0-9_]*(?: |\r?$)")
_FILE_DATE_RE = re.compile(r"(\d\d)_(\d\d)_(\d\d)__(\d\d)_(\d\d)_(\d\d)")

# Fixed binary-point scalings of the *_SCALED integer messages (pprzlink alt_unit_coef):
# gyro 2^-12 rad/s, accel 2^-10 m/s^2, mag 2^-11 (normalised), rotorcraft angles 2^-12 rad.
GYRO_FRAC = 2.0**-12
ACCEL_FRAC = 2.0**-10
MAG_FRAC = 2.0**-11
ANGLE_FRAC = 2.0**-12
#: an IMU stream below this rate (Hz) is reported as too slow to propagate a filter with
IMU_SLOW_HZ = 10.0


# --------------------------------------------------------------------------- definitions
@dataclass(frozen=True)
class FieldDef:
    """One field of a message definition (``unit`` as written in the protocol, or None)."""

    name: str
    type: str
    unit: str | None = None

    @property
    def is_array(self) -> bool:
        return "[" in self.type and not self.is_text

    @property
    def is_text(self) -> bool:
        return self.type.startswith("char") or self.type == "string"


@dataclass(frozen=True)
class MessageDef:
    """A message definition: its class (``telemetry``, ``datalink``...) and ordered fields."""

    name: str
    msg_class: str
    fields: tuple[FieldDef, ...]

    def field(self, name: str) -> FieldDef | None:
        for f in self.fields:
            if f.name == name:
                return f
        return None

    @property
    def numeric(self) -> bool:
        """True when every field is a scalar number (the fast column-wise path applies)."""
        return not any(f.is_array or f.is_text for f in self.fields)


def _tag(el: ET.Element) -> str:
    return el.tag.lower() if isinstance(el.tag, str) else ""


def _attr(el: ET.Element, key: str) -> str | None:
    """Attribute ``key`` in any case (old logs write ``NAME=``, new ones ``name=``)."""
    v = el.get(key)
    if v is None:
        v = el.get(key.upper())
    if v is None:
        for k, val in el.attrib.items():
            if k.lower() == key:
                return val
    return v


def parse_protocol(root: ET.Element) -> dict[str, MessageDef]:
    """Message definitions of a ``<protocol>`` element (or of any element holding one).

    Telemetry classes win over the others when a name is defined twice (``WIND_INFO`` is an
    uplink message in ``datalink``; the aircraft's downlink is what the ``.data`` holds).
    """
    proto = root if _tag(root) == "protocol" else None
    if proto is None:
        for el in root.iter():
            if _tag(el) == "protocol":
                proto = el
                break
    if proto is None:
        proto = root
    classes = [el for el in proto.iter() if _tag(el) in ("class", "msg_class")]

    def rank(el):
        name = (_attr(el, "name") or "").lower()
        return 0 if "telemetry" in name else 1 if "datalink" in name else 2

    defs: dict[str, MessageDef] = {}
    for cl in sorted(classes, key=rank):
        cname = _attr(cl, "name") or ""
        for m in cl:
            if _tag(m) != "message":
                continue
            name = _attr(m, "name")
            if not name or name in defs:
                continue
            fields = tuple(
                FieldDef(
                    _attr(f, "name") or f"field_{i}",
                    (_attr(f, "type") or "").strip().lower(),
                    _attr(f, "unit"),
                )
                for i, f in enumerate(x for x in m if _tag(x) == "field")
            )
            defs[name] = MessageDef(name, cname, fields)
    return defs


@functools.lru_cache(maxsize=1)
def bundled_definitions() -> dict[str, MessageDef]:
    """The definitions of the bundled pprzlink ``messages.xml`` (LGPL-3.0, see data/)."""
    res = importlib.resources.files("windcli.io") / "data" / "messages.xml"
    return parse_protocol(ET.fromstring(res.read_bytes()))


def definitions_from_file(path: str | Path) -> dict[str, MessageDef]:
    """Message definitions from a ``messages.xml`` or a ``.log`` (its protocol section).

    Raises
    ------
    LogError
        The file cannot be read or holds no message definition.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise LogError(path, f"definitions file cannot be read: {e.strerror or e}") from None
    root, _, err = _parse_xml(raw)
    if root is None and len(raw) > REPAIR_LIMIT:
        raise LogError(path, f"definitions file is not valid XML ({err})")
    if root is None:
        section = _protocol_section(raw)
        root = section[0] if section else None
    defs = parse_protocol(root) if root is not None else {}
    if not defs:
        raise LogError(path, "holds no Paparazzi message definitions (no <message> in a <class>)")
    return defs


# --------------------------------------------------------------------------- the .log
_CTRL_RE = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f]")
_AMP_RE = re.compile(r"&(?!(?:[A-Za-z_][\w.-]*|#[0-9]+|#x[0-9A-Fa-f]+);)")
_ATTVAL_RE = re.compile(r'(=\s*")([^"]*)(")')
_BSLASH_RE = re.compile(r'\\(\\|")')
# name="value" pairs of a start tag. Possessive quantifiers and the look-behind (a name starts
# where no name character precedes) keep it linear on hostile text (a 10 MB attribute name
# would otherwise be re-scanned from each of its characters).
_ATTR_RE = re.compile(r'(?<![\w:.-])([\w:.-]++)\s*+=\s*+"([^"]*+)"')
# tags looked for by the fallback reading of a log that stays invalid XML: fixed prefixes
# (no backtracking); what follows each is found with str.find
_PROTOCOL_OPEN_RE = re.compile(r"<protocol\b", re.I)
_PROTOCOL_CLOSE_RE = re.compile(r"</protocol\s*+>", re.I)
_CONFIGURATION_RE = re.compile(r"<configuration\b")
_AIRCRAFT_RE = re.compile(r"<aircraft\b")

#: Largest .log (or definitions file) that is repaired and scanned when it is not valid XML
#: (bytes). The real logs are 0.1-2 MB; a valid file of any size is parsed by expat alone.
REPAIR_LIMIT = 16 << 20


def _decode_text(raw: bytes) -> str:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # old logs: accented names without an encoding line
    text = text.lstrip("\ufeff")
    # the declaration may name an encoding that no longer applies to the decoded str
    return re.sub(r"^\s*<\?xml[^>]*\?>", "", text, count=1)


def _parse_xml(raw: bytes) -> tuple[ET.Element | None, list[str], str]:
    """Parse XML bytes, repairing what old Paparazzi logs get wrong.

    Returns the root (or None), the repairs made (for warnings) and the last parser error.
    Repairs, tried in turn: control characters removed and stray ``&`` (not starting an
    entity, e.g. a C ``&&`` in a flight-plan condition) escaped; then also ``<`` inside
    attribute values escaped.
    """
    try:
        return ET.fromstring(raw), [], ""
    except ET.ParseError as e:
        err = str(e)
    except (ValueError, RecursionError) as e:
        err = str(e)
    if len(raw) > REPAIR_LIMIT:
        return None, [], f"{err}; too large to repair ({_too_large(raw)})"
    text = _decode_text(raw)
    text, n_ctrl = _CTRL_RE.subn("", text)
    text, n_amp = _AMP_RE.subn("&amp;", text)
    n_q = 0

    def quote(m):
        nonlocal n_q
        if m[1] == '"':
            n_q += 1
            return "&quot;"
        return m[0]

    # OCaml-style \" inside attribute values (XBEE_INIT="\"ATPL2\\r\"" in 2009 airframes)
    text = _BSLASH_RE.sub(quote, text)
    repairs = []
    if n_ctrl:
        repairs.append(f"removed {n_ctrl} control character(s)")
    if n_amp:
        repairs.append(f"escaped {n_amp} stray '&'")
    if n_q:
        repairs.append(f"escaped {n_q} backslash-quoted '\"'")
    try:
        return ET.fromstring(text), repairs, ""
    except (ET.ParseError, ValueError, RecursionError) as e:
        err = str(e)
    n_lt = 0

    def esc(m):
        nonlocal n_lt
        n_lt += m[2].count("<")
        return m[1] + m[2].replace("<", "&lt;") + m[3]

    text2 = _ATTVAL_RE.sub(esc, text)
    if n_lt:
        try:
            root = ET.fromstring(text2)
            return root, [*repairs, f"escaped {n_lt} '<' in attribute values"], ""
        except (ET.ParseError, ValueError, RecursionError) as e:
            err = str(e)
    return None, repairs, err


def _too_large(raw: bytes) -> str:
    return f"{len(raw) / 1e6:.1f} MB, over the {REPAIR_LIMIT >> 20} MiB windcli repairs"


def _protocol_section(raw: bytes) -> tuple[ET.Element, list[str]] | None:
    """The ``<protocol>`` element alone, for a log whose configuration part is unreadable.

    From the first ``<protocol`` to the first ``</protocol>`` after it (what the lazy
    ``<protocol\\b.*?</protocol\\s*>`` matched), found in linear time: that regex re-scanned
    the rest of the text from every ``<protocol`` (minutes for 1 MB of them).
    """
    if len(raw) > REPAIR_LIMIT:
        return None
    text = _decode_text(raw)
    m = _PROTOCOL_OPEN_RE.search(text)
    if not m:
        return None
    end = _PROTOCOL_CLOSE_RE.search(text, m.end())
    if not end:
        return None
    root, repairs, _ = _parse_xml(text[m.start() : end.end()].encode("utf-8"))
    return (root, repairs) if root is not None else None


def _start_tags(text: str, tag_re: re.Pattern):
    """The attribute text of each start tag matching ``tag_re`` (up to its ``>``), in order.

    As ``re.finditer(tag + r"([^>]*)>")``, in linear time: each search goes on after the
    ``>`` found, and the scan stops at the first tag with no ``>`` after it (none of the
    later ones has one either).
    """
    pos = 0
    while (m := tag_re.search(text, pos)) is not None:
        end = text.find(">", m.end())
        if end < 0:
            return
        yield text[m.end() : end]
        pos = end + 1


@dataclass
class LogInfo:
    """What a ``.log`` says: definitions, root attributes, aircraft configurations."""

    path: Path
    defs: dict[str, MessageDef] = field(default_factory=dict)
    attrs: dict[str, str] = field(default_factory=dict)
    aircraft: dict[int, dict[str, Any]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    error: str = ""  # why the log is unusable; empty when it is usable


def _value(text: str | None):
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        return text
    return v if math.isfinite(v) else text


def _aircraft_config(el: ET.Element) -> dict[str, Any]:
    """Name, airframe and parameters (airframe defines as PREFIX+NAME) of one <aircraft>."""
    out: dict[str, Any] = {"name": _attr(el, "name"), "airframe_file": _attr(el, "airframe")}
    params: dict[str, Any] = {}
    for child in el:
        tag = _tag(child)
        if tag == "airframe":
            out["airframe"] = _attr(child, "name")
            for fw in child.iter():
                if _tag(fw) == "firmware" and _attr(fw, "name"):
                    out["airframe_firmware"] = _attr(fw, "name")
                    break
            for sec in child.iter():
                if _tag(sec) != "section":
                    continue
                prefix = _attr(sec, "prefix") or ""
                for d in sec:
                    if _tag(d) == "define" and _attr(d, "name"):
                        params[prefix + _attr(d, "name")] = _value(_attr(d, "value"))
        elif tag == "flight_plan":
            fp = {"name": _attr(child, "name")}
            for k in ("lat0", "lon0", "alt", "ground_alt"):
                v = _value(_attr(child, k))
                if isinstance(v, float):
                    fp[k] = v
            out["flight_plan"] = fp
    out["parameters"] = params
    return {k: v for k, v in out.items() if v is not None}


def _read_log(path: Path) -> LogInfo:
    """Parse a ``.log``; never raises (problems go to ``error`` / ``warnings``)."""
    info = LogInfo(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        info.error = f"cannot be read: {e.strerror or e}"
        return info
    if not raw.strip():
        info.error = "is empty"
        return info
    root, repairs, err = _parse_xml(raw)
    if root is not None and _tag(root) != "configuration":
        info.error = f"is XML but not a Paparazzi log (root element <{root.tag}>)"
        return info
    if repairs and root is not None:
        info.warnings.append(
            f"{path.name} is not valid XML; repaired it ({', '.join(repairs)}) before reading"
        )
    if root is not None:
        info.attrs = dict(root.attrib)
        for el in root.iter():
            if _tag(el) == "aircraft":
                ac = _attr(el, "ac_id")
                if ac is not None and ac.strip().isdigit():
                    info.aircraft[int(ac)] = _aircraft_config(el)
        info.defs = parse_protocol(root)
    elif len(raw) > REPAIR_LIMIT:
        info.error = f"is not valid XML ({err})"
        return info
    else:
        section = _protocol_section(raw)
        if section is None:
            info.error = f"is not valid XML, even after repair ({err})"
            return info
        info.defs = parse_protocol(section[0])
        text = _decode_text(raw)
        for conf in _start_tags(text, _CONFIGURATION_RE):
            info.attrs = dict(_ATTR_RE.findall(conf))
            break
        for tag in _start_tags(text, _AIRCRAFT_RE):
            a = {k.lower(): v for k, v in _ATTR_RE.findall(tag)}
            if a.get("ac_id", "").isdigit():
                info.aircraft[int(a["ac_id"])] = {
                    k: v
                    for k, v in {"name": a.get("name"), "airframe_file": a.get("airframe")}.items()
                    if v is not None
                }
        info.warnings.append(
            f"{path.name} is not valid XML ({err}); read only its protocol section "
            "(the aircraft configuration may be incomplete)"
        )
    if not info.defs:
        info.error = "has no message definitions (no <protocol> section with <message>s)"
    return info


def _looks_like_log(head: bytes) -> bool:
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    text = re.sub(rb"^<\?xml[^>]*\?>\s*", b"", text)
    text = re.sub(rb"^(?:<!--.*?-->\s*)+", b"", text, flags=re.S)
    return text.startswith(b"<configuration")


def _partner_data(log_path: Path, info: LogInfo) -> Path | None:
    """The ``.data`` named by ``data_file`` (its file name only: never another folder), else
    the one with the log's stem; None when neither is there.

    Raises
    ------
    LogError
        ``data_file`` names no file (``.``, ``/``, ``..``, ``dir/``) or a name the system
        refuses.
    """
    names = []
    df = info.attrs.get("data_file") or info.attrs.get("DATA_FILE")
    if df:
        # the last component as written (Path would drop a trailing "/" or "/.")
        name = df.replace("\\", "/").rsplit("/", 1)[-1].strip()
        if name in ("", ".", ".."):
            raise LogError(
                log_path, f"its data_file attribute {df!r} is not a file name (a folder?)"
            )
        names.append(name)
    names.append(log_path.stem + ".data")
    for n in names:
        try:
            p = log_path.with_name(n)
            if p.is_file():
                return p
        except (OSError, ValueError) as e:
            why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            raise LogError(
                log_path, f"its data file {n[:80]!r} cannot be looked up: {why}"
            ) from None
    return None


def _partner_log(data_path: Path) -> Path | None:
    p = data_path.with_suffix(".log")
    if p.is_file() and p != data_path:
        return p
    # a renamed pair: the .log names its .data in data_file="..."
    needle = f'data_file="{data_path.name}"'.encode()
    try:
        candidates = sorted(data_path.parent.glob("*.log"))[:200]
    except OSError:
        return None
    for c in candidates:
        try:
            with open(c, "rb") as f:
                if needle in f.read(4096):
                    return c
        except OSError:
            continue
    return None


# --------------------------------------------------------------------------- number parsing
def _floats(blob: bytes, count: int) -> np.ndarray | None:
    """``count`` whitespace-separated numbers of ``blob``, or None if it holds anything else."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            a = np.fromstring(blob, dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            return None
    return a if a.size == count else None


def _field_counts(lines: list[bytes]) -> np.ndarray:
    """Number of fields on each line (none holds a ``\n``) separated by the blanks that
    ``np.fromstring(sep=" ")`` takes: space, tab, CR, VT, FF."""
    u8 = np.frombuffer(b"\n".join(lines), dtype=np.uint8)
    blank = (u8 == 32) | ((u8 >= 9) & (u8 <= 13))
    first = np.flatnonzero(blank[:-1] & ~blank[1:]) + 1  # where a field starts...
    if len(u8) and not blank[0]:
        first = np.concatenate([[0], first])  # ... or at the start
    ends = np.concatenate([[0], np.flatnonzero(u8 == 10) + 1, [len(u8) + 1]])
    return np.diff(np.searchsorted(first, ends))


def _parse_rows(lines: list[bytes], ncols: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``ncols`` numbers, one per line; bad lines are found by bisection.

    Returns the values (n, ncols) and a mask of the lines that converted: exactly those
    that :func:`_floats` converts alone. A whole block is converted in one numpy call; only
    a block that fails is split, so a clean file costs one call per message and a corrupt
    line costs about log2(n) calls. Only lines of ``ncols`` fields enter a block: a line
    one value short beside one a value long (a tab in a field) would pass a block's count.
    """
    n = len(lines)
    out = np.full((n, ncols), np.nan)
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return out, ok
    fit = np.flatnonzero(_field_counts(lines) == ncols)
    if len(fit) < n:
        v, vok = _parse_rows([lines[i] for i in fit], ncols)
        out[fit], ok[fit] = v, vok
        return out, ok
    stack = [(0, n)]
    while stack:
        lo, hi = stack.pop()
        if hi <= lo:
            continue
        if hi - lo <= 8:
            for i in range(lo, hi):
                v = _floats(lines[i], ncols)
                if v is not None:
                    out[i] = v
                    ok[i] = True
            continue
        v = _floats(b"\n".join(lines[lo:hi]), (hi - lo) * ncols)
        if v is not None:
            out[lo:hi] = v.reshape(hi - lo, ncols)
            ok[lo:hi] = True
        else:
            mid = (lo + hi) // 2
            stack.append((mid, hi))
            stack.append((lo, mid))
    return out, ok


def _token_counts(blob: bytes) -> np.ndarray:
    """Number of single-space-separated tokens on each ``\n``-separated line of ``blob``
    (0 for an empty line)."""
    u8 = np.frombuffer(blob, dtype=np.uint8)
    nl = np.flatnonzero(u8 == 10)
    starts = np.concatenate([[0], nl + 1])
    ends = np.concatenate([nl, [len(u8)]])
    spaces = np.flatnonzero(u8 == 32)
    n_sp = np.searchsorted(spaces, ends) - np.searchsorted(spaces, starts)
    return np.where(ends > starts, n_sp + 1, 0)


@dataclass
class MessageData:
    """The decoded samples of one message: times (s) and raw field values (message units).

    Array fields are 2-D (rows, elements), NaN-padded; text fields are lists of str.
    """

    t: np.ndarray
    values: dict[str, Any]

    def __len__(self) -> int:
        return len(self.t)


def _concat(pieces: list[MessageData]) -> MessageData:
    """The pieces of one message (decoded a blob at a time) as one, in file order; array
    fields padded with NaN to the widest row of all."""
    if len(pieces) == 1:
        return pieces[0]
    values: dict[str, Any] = {}
    for name in list(pieces[0].values):
        cols = [p.values.pop(name) for p in pieces]  # emptied as copied: never held twice
        if isinstance(cols[0], list):
            values[name] = [x for c in cols for x in c]
        elif cols[0].ndim == 2:
            width = max(c.shape[1] for c in cols)
            pad = [
                np.pad(c, ((0, 0), (0, width - c.shape[1])), constant_values=np.nan) for c in cols
            ]
            values[name] = np.concatenate(pad)
        else:
            values[name] = np.concatenate(cols)
    return MessageData(np.concatenate([p.t for p in pieces]), values)


def _decode_message(ts: list[bytes], rests: list[bytes], mdef: MessageDef, counts: np.ndarray):
    """Decode the lines of one message whose token counts were checked.

    Returns (MessageData, number of lines skipped).
    """
    nf = len(mdef.fields)
    good_count = counts == nf
    # lines with odd spacing (double spaces, a trailing CR) get a tolerant second look
    idx = np.flatnonzero(good_count)
    t_all, t_ok = _parse_rows(ts, 1)
    if mdef.numeric:
        vals = np.full((len(ts), nf), np.nan)
        ok = np.zeros(len(ts), dtype=bool)
        if nf == 0:
            ok[:] = True
        else:
            if len(idx):
                v, vok = _parse_rows([rests[i] for i in idx], nf)
                vals[idx] = v
                ok[idx] = vok
            for i in np.flatnonzero(~good_count):
                v = _floats(rests[i], nf)
                if v is not None:
                    vals[i] = v
                    ok[i] = True
        ok &= t_ok
        values = {f.name: vals[ok, j] for j, f in enumerate(mdef.fields)}
        return MessageData(t_all[ok, 0], values), int(len(ts) - ok.sum())
    # array or text fields: line by line (these messages are few and slow)
    rows: list[list[Any]] = []
    keep = []
    for i in range(len(ts)):
        if not t_ok[i]:
            continue
        toks = rests[i].split()
        if len(toks) < nf:
            continue
        if len(toks) > nf:
            if not mdef.fields[-1].is_text:
                continue
            toks = [*toks[: nf - 1], b" ".join(toks[nf - 1 :])]
        row: list[Any] = []
        for f, tok in zip(mdef.fields, toks, strict=True):
            if f.is_text:
                row.append(tok.decode("utf-8", "replace"))
            elif f.is_array:
                a = _floats(tok.replace(b",", b" "), tok.count(b",") + 1)
                if a is None:
                    break
                row.append(a)
            else:
                a = _floats(tok, 1)
                if a is None:
                    break
                row.append(float(a[0]))
        else:
            rows.append(row)
            keep.append(i)
    values: dict[str, Any] = {}
    for j, f in enumerate(mdef.fields):
        col = [r[j] for r in rows]
        if f.is_text:
            values[f.name] = col
        elif f.is_array:
            width = max((len(a) for a in col), default=0)
            arr = np.full((len(col), width), np.nan)
            for k, a in enumerate(col):
                arr[k, : len(a)] = a
            values[f.name] = arr
        else:
            values[f.name] = np.asarray(col, dtype=np.float64)
    t = t_all[np.asarray(keep, dtype=np.int64), 0] if keep else np.zeros(0)
    return MessageData(t, values), int(len(ts) - len(keep))


# --------------------------------------------------------------------------- units
_ANGLE = {
    "rad": 1.0,
    "deg": math.pi / 180,
    "degres": math.pi / 180,
    "degree": math.pi / 180,
    "degrees": math.pi / 180,
    "decideg": math.pi / 1800,
    "1e-1deg": math.pi / 1800,
    "centideg": math.pi / 18000,
    "cdeg": math.pi / 18000,
}
_LENGTH = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}
_SPEED = {"m/s": 1.0, "cm/s": 0.01, "mm/s": 0.001}
_RATE = {"rad/s": 1.0, "deg/s": math.pi / 180}
_ACCEL = {"m/s2": 1.0, "m/s^2": 1.0, "m/s-2": 1.0, "m.s-2": 1.0, "m/s/s": 1.0}
_VOLT = {
    "v": 1.0,
    "1e-1v": 0.1,
    "decivolt": 0.1,
    "dv": 0.1,
    "1e-2v": 0.01,
    "cv": 0.01,
    "mv": 0.001,
    "1e-3v": 0.001,
}
_CURRENT = {"a": 1.0, "1e-1a": 0.1, "da": 0.1, "1e-2a": 0.01, "ca": 0.01, "ma": 0.001}
_PRESSURE = {"pa": 1.0, "hpa": 100.0, "mbar": 100.0, "kpa": 1000.0}
_TIME = {"s": 1.0, "ms": 0.001}
# latitude / longitude in degrees (GPS_LLA sends 1e7 deg; the log plotter's columns are deg)
_LATLON = {"1e7deg": 1e-7, "deg": 1.0, "degree": 1.0, "degrees": 1.0}
_TEMP = {
    "degc": 1.0,
    "c": 1.0,
    "celcius": 1.0,
    "celsius": 1.0,
    "degcelcius": 1.0,
    "degcelsius": 1.0,
    "deg_celsius": 1.0,
    "deg_celcius": 1.0,
    "°c": 1.0,
    "dc": 0.1,
}
_KINDS = {
    "angle": _ANGLE,
    "length": _LENGTH,
    "speed": _SPEED,
    "rate": _RATE,
    "accel": _ACCEL,
    "voltage": _VOLT,
    "current": _CURRENT,
    "pressure": _PRESSURE,
    "time": _TIME,
    "temperature": _TEMP,
    "latlon": _LATLON,
}


class _Units:
    """Unit-aware scaling: the protocol's ``unit`` attribute when present, a default otherwise."""

    def __init__(self, defs: Mapping[str, MessageDef], flight: Flight):
        self.defs = defs
        self.flight = flight

    def factor(self, msg: str, fname: str, kind: str, default: str) -> float:
        table = _KINDS[kind]
        fd = self.defs[msg].field(fname) if msg in self.defs else None
        unit = fd.unit if fd is not None else None
        if unit is None or unit.strip().lower() in ("", "none"):
            return table[default.lower()]
        key = unit.strip().lower().replace(" ", "")
        if key in table:
            return table[key]
        self.flight.warn(f"{msg}.{fname}: unknown unit {unit!r}; assumed {default}")
        return table[default.lower()]


# --------------------------------------------------------------------------- mapping
def _add(flight: Flight, name: str, cols: dict[str, np.ndarray], units=None, attrs=None) -> None:
    flight.add_columns(
        name, cols, units, attrs, why="messages received in one radio packet share a time stamp"
    )


def _col(m: MessageData, name: str) -> np.ndarray | None:
    v = m.values.get(name)
    return v if isinstance(v, np.ndarray) and v.ndim == 1 else None


def _interp(t: np.ndarray, ts: np.ndarray, v: np.ndarray, max_gap: float = 1.0) -> np.ndarray:
    """Linear interpolation of (ts, v) at t; NaN outside and across gaps longer than max_gap."""
    if len(ts) == 0:
        return np.full(len(t), np.nan)
    out = np.interp(t, ts, v, left=np.nan, right=np.nan)
    j = np.clip(np.searchsorted(ts, t), 1, max(len(ts) - 1, 1))
    if len(ts) > 1:
        gap = ts[j] - ts[j - 1]
        exact = ts[np.minimum(j, len(ts) - 1)] == t
        out[(gap > max_gap) & ~exact] = np.nan
    return out


def _hold(t: np.ndarray, ts: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Last value of (ts, v) at or before each t (NaN before the first)."""
    out = np.full(len(t), np.nan)
    if len(ts):
        j = np.searchsorted(ts, t, side="right") - 1
        have = j >= 0
        out[have] = v[j[have]]
    return out


def _sorted(m: MessageData, names: list[str]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Time and columns cleaned to strictly increasing time (for interpolation)."""
    cols = {"t": m.t, **{f"c{i}": _col(m, n) for i, n in enumerate(names)}}
    cols, _ = clean_time(cols)
    return cols["t"], [cols[f"c{i}"] for i in range(len(names))]


def _instances(m: MessageData) -> list[tuple[int | None, np.ndarray]]:
    """Rows of each sensor instance (the ``id`` field added in 2022), most rows first."""
    ids = _col(m, "id")
    if ids is None or len(ids) == 0:
        return [(None, np.ones(len(m), dtype=bool))]
    uniq, counts = np.unique(ids[np.isfinite(ids)], return_counts=True)
    order = sorted(zip(counts.tolist(), uniq.tolist(), strict=True), key=lambda x: (-x[0], x[1]))
    return [(int(u), ids == u) for _, u in order]


def _sub(m: MessageData, mask: np.ndarray) -> MessageData:
    return MessageData(
        m.t[mask], {k: v[mask] for k, v in m.values.items() if isinstance(v, np.ndarray)}
    )


def _imu_streams(flight, msgs, cu, used):
    for gname, aname, scaled in (
        ("IMU_GYRO", "IMU_ACCEL", False),
        ("IMU_GYRO_SCALED", "IMU_ACCEL_SCALED", True),
    ):
        g, a = msgs.get(gname), msgs.get(aname)
        if not g and not a:
            continue
        gf = GYRO_FRAC if scaled else None
        af = ACCEL_FRAC if scaled else None
        base = g if g else a
        inst = _instances(base)
        a_inst = dict(_instances(a)) if a else {}
        for k, (iid, mask) in enumerate(inst):
            cols: dict[str, np.ndarray] = {}
            attrs: dict[str, Any] = {"instance": iid if iid is not None else 0, "primary": k == 0}
            if g:
                gm = _sub(g, mask)
                cols["t"] = gm.t
                for ax, fname in zip("xyz", ("gp", "gq", "gr"), strict=True):
                    v = _col(gm, fname)
                    if v is None:
                        continue
                    f = gf if gf else cu.factor(gname, fname, "rate", "rad/s")
                    cols[f"gyro_{ax}"] = v * f
                attrs["source"] = gname
                amask = a_inst.get(iid) if a else None
                if amask is not None:
                    am = _sub(a, amask)
                    names = [n for n in ("ax", "ay", "az") if _col(am, n) is not None]
                    ta, vs = _sorted(am, names)
                    for fname, v in zip(names, vs, strict=True):
                        f = af if af else cu.factor(aname, fname, "accel", "m/s^2")
                        cols[f"accel_{fname[1]}"] = _interp(cols["t"], ta, v * f)
                    attrs["source"] = f"{gname}+{aname}"
                    attrs["accel_interpolated"] = (
                        f"accel_x/y/z linearly interpolated from {aname} onto the {gname} "
                        "times (NaN outside its span and across gaps over 1 s)"
                    )
            else:
                am = _sub(a, mask)
                cols["t"] = am.t
                for fname in ("ax", "ay", "az"):
                    v = _col(am, fname)
                    if v is not None:
                        f = af if af else cu.factor(aname, fname, "accel", "m/s^2")
                        cols[f"accel_{fname[1]}"] = v * f
                attrs["source"] = aname
            name = "imu" if k == 0 else f"imu_{iid}"
            _add(flight, name, cols, attrs=attrs)
            rate = flight[name].rate() if name in flight else math.nan
            if k == 0 and rate < IMU_SLOW_HZ:
                flight.warn(
                    f"imu: {attrs['source']} at {rate:.1f} Hz, too slow for the filters, which "
                    "propagate the state with it (a ground-station log holds what the telemetry "
                    "sent; the aircraft's SD-card log has the full rate)"
                )
        used.update(n for n in (gname, aname) if n in msgs)
        break
    for mname, scaled in (("IMU_MAG", False), ("IMU_MAG_SCALED", True)):
        m = msgs.get(mname)
        if not m:
            continue
        for k, (iid, mask) in enumerate(_instances(m)):
            mm = _sub(m, mask)
            cols = {"t": mm.t}
            for ax in "xyz":
                v = _col(mm, f"m{ax}")
                if v is not None:
                    cols[f"mag_{ax}"] = v * (MAG_FRAC if scaled else 1.0)
            attrs = {
                "instance": iid if iid is not None else 0,
                "primary": k == 0,
                "source": mname,
                "note": "normalised field (calibrated to a unit vector), not gauss",
            }
            units = {f"mag_{ax}": "1" for ax in "xyz"}
            _add(flight, "mag" if k == 0 else f"mag_{iid}", cols, units, attrs)
        used.add(mname)
        break


def _gps_from_utm(m: MessageData, name: str, cu: _Units) -> dict[str, np.ndarray]:
    """Columns of a GPS / GPS_LLA message; ``fix`` and ``alt`` only when it has the field."""
    n = len(m)
    nan = np.full(n, np.nan)
    e = _col(m, "utm_east")
    no = _col(m, "utm_north")
    z = _col(m, "utm_zone")
    fix = _col(m, "mode")
    cols = {"t": m.t}
    if fix is not None:
        cols["fix"] = fix
    if e is not None and no is not None and z is not None:
        fe = cu.factor(name, "utm_east", "length", "cm")
        fn = cu.factor(name, "utm_north", "length", "cm")
        # zone 0 and a 0/0 position: what a receiver without a fix sends
        zone_ok = (z >= 1) & (z <= 60) & ((e != 0) | (no != 0))
        with np.errstate(all="ignore"):
            # Paparazzi writes southern northings without the false northing (negative)
            lat, lon = geometry.utm_to_geodetic(e * fe, no * fn, np.where(zone_ok, z, 31))
        lat = np.where(zone_ok, lat, np.nan)
        lon = np.where(zone_ok, lon, np.nan)
    else:
        lat = _col(m, "lat")
        lon = _col(m, "lon")
        lat = lat * cu.factor(name, "lat", "latlon", "1e7deg") if lat is not None else nan.copy()
        lon = lon * cu.factor(name, "lon", "latlon", "1e7deg") if lon is not None else nan.copy()
        none = (lat == 0) & (lon == 0)
        lat, lon = np.where(none, np.nan, lat), np.where(none, np.nan, lon)
    cols["lat"], cols["lon"] = lat, lon
    # GPS sends hmsl in "alt"; GPS_LLA has both: keep the same reference
    aname = "hmsl" if _col(m, "hmsl") is not None else "alt"
    alt = _col(m, aname)
    if alt is not None:
        cols["alt"] = alt * cu.factor(name, aname, "length", "mm")
    course = _col(m, "course")
    speed = _col(m, "speed")
    climb = _col(m, "climb")
    if course is not None and speed is not None:
        c = np.mod(course * cu.factor(name, "course", "angle", "decideg"), 2 * np.pi)
        s = speed * cu.factor(name, "speed", "speed", "cm/s")
        cols["vel_n"] = s * np.cos(c)
        cols["vel_e"] = s * np.sin(c)
        cols["ground_speed"] = s
        cols["course"] = c
    if climb is not None:
        cols["vel_d"] = -climb * cu.factor(name, "climb", "speed", "cm/s")
    week = _col(m, "week")
    if week is not None:
        cols["gps_week"] = week
    itow = _col(m, "itow")
    if itow is not None:
        cols["gps_tow"] = itow * cu.factor(name, "itow", "time", "ms")
    return cols


def _gps_from_ecef(m: MessageData, name: str, cu: _Units) -> dict[str, np.ndarray]:
    n = len(m)
    nan = np.full(n, np.nan)
    x, y, z = (_col(m, f"ecef_{a}") for a in "xyz")
    cols = {"t": m.t}
    fix = _col(m, "fix")
    have_ecef = x is not None and y is not None and z is not None
    if have_ecef:
        f = cu.factor(name, "ecef_x", "length", "cm")
        x, y, z = x * f, y * f, z * f
        ok = np.hypot(np.hypot(x, y), z) > 6.0e6
        with np.errstate(all="ignore"):
            lat, lon, h = geometry.ecef_to_geodetic(x, y, z)
        lat, lon, h = (np.where(ok, v, np.nan) for v in (lat, lon, h))
    else:
        ok = np.zeros(n, dtype=bool)
        lat, lon, h = nan.copy(), nan.copy(), nan.copy()
    la, lo = _col(m, "lat"), _col(m, "lon")
    if la is not None and lo is not None:
        use = ~ok & ((la != 0) | (lo != 0))
        lat = np.where(use, la * 1e-7, lat)
        lon = np.where(use, lo * 1e-7, lon)
    if fix is not None:
        cols["fix"] = fix
    cols["lat"], cols["lon"] = lat, lon
    hmsl = _col(m, "hmsl")
    alt = _col(m, "alt")
    if hmsl is not None:
        cols["alt"] = hmsl * cu.factor(name, "hmsl", "length", "mm")
    elif alt is not None:
        cols["alt"] = alt * cu.factor(name, "alt", "length", "mm")
    elif have_ecef:
        cols["alt"] = h
    vx, vy, vz = (_col(m, f"ecef_{a}d") for a in "xyz")
    if vx is not None and vy is not None and vz is not None:
        f = cu.factor(name, "ecef_xd", "speed", "cm/s")
        vx, vy, vz = vx * f, vy * f, vz * f
        # the rotation of geometry.ecef_to_ned_matrix, evaluated at each fix
        sl, cl = np.sin(np.radians(lat)), np.cos(np.radians(lat))
        so, co = np.sin(np.radians(lon)), np.cos(np.radians(lon))
        vn = -sl * co * vx - sl * so * vy + cl * vz
        ve = -so * vx + co * vy
        vd = -cl * co * vx - cl * so * vy - sl * vz
        cols["vel_n"], cols["vel_e"], cols["vel_d"] = vn, ve, vd
        cols["ground_speed"] = np.hypot(vn, ve)
        cols["course"] = np.mod(np.arctan2(ve, vn), 2 * np.pi)
    for src, dst, kind, unit in (
        ("numsv", "num_sats", None, None),
        ("pacc", "p_acc", "length", "cm"),
        ("sacc", "s_acc", "speed", "cm/s"),
        ("tow", "gps_tow", "time", "ms"),
    ):
        v = _col(m, src)
        if v is not None:
            cols[dst] = v * (cu.factor(name, src, kind, unit) if kind else 1.0)
    return cols


def _gps_stream(flight, msgs, cu, used):
    candidates = []
    for name in ("GPS_INT", "GPS", "GPS_LLA"):
        m = msgs.get(name)
        if not m:
            continue
        cols = _gps_from_ecef(m, name, cu) if name == "GPS_INT" else _gps_from_utm(m, name, cu)
        valid = (
            np.isfinite(cols["lat"])
            & np.isfinite(cols["lon"])
            & (np.abs(cols["lat"]) <= 90)
            & (np.abs(cols["lon"]) <= 180)
        )
        if "fix" in cols:
            valid &= cols["fix"] >= 3
        candidates.append((int(valid.sum()), name, cols, valid))
    if not candidates:
        return
    best = max(candidates, key=lambda c: c[0])  # ties keep the first: GPS_INT, GPS, GPS_LLA
    n_valid, name, cols, valid = best
    used.add(name)
    has_fix = "fix" in cols
    fix_field = "fix" if name == "GPS_INT" else "mode"
    if n_valid == 0:
        why = "has a 3-D fix" if has_fix else "has a position (no fix-mode field either)"
        flight.warn(f"{name}: none of its {len(cols['t'])} messages {why}; no gps stream")
        return
    if not has_fix:
        flight.warn(
            f"{name}: no fix-mode field ({fix_field}); every message with a position "
            "(finite, in range, not 0/0) is taken as a fix"
        )
    # without a fix the receiver sends zeros or stale garbage: not positions
    for k in ("lat", "lon", "alt", "vel_n", "vel_e", "vel_d", "ground_speed", "course"):
        if k in cols:
            cols[k] = np.where(valid, cols[k], np.nan)
    i0 = int(np.flatnonzero(valid)[0])
    has_alt = "alt" in cols
    alt0 = float(cols["alt"][i0]) if has_alt and np.isfinite(cols["alt"][i0]) else 0.0
    origin = {"lat": float(cols["lat"][i0]), "lon": float(cols["lon"][i0]), "alt": alt0}
    flight.meta.origin = origin
    alt = np.where(np.isfinite(cols["alt"]), cols["alt"], alt0) if has_alt else alt0
    pn, pe, pd = geometry.geodetic_to_ned(
        cols["lat"], cols["lon"], alt, origin["lat"], origin["lon"], origin["alt"]
    )
    cols["pos_n"], cols["pos_e"] = pn, pe
    if has_alt:
        cols["pos_d"] = np.where(np.isfinite(cols["alt"]), pd, np.nan)
    sol = msgs.get("GPS_SOL")
    if sol and name != "GPS_INT":
        names = [n for n in ("numSV", "Pacc", "Sacc") if _col(sol, n) is not None]
        ts, vs = _sorted(sol, names)
        for n_, v in zip(names, vs, strict=True):
            if n_ == "numSV":
                cols["num_sats"] = _hold(cols["t"], ts, v)
            elif n_ == "Pacc":
                cols["p_acc"] = _hold(cols["t"], ts, v * cu.factor("GPS_SOL", n_, "length", "cm"))
            else:
                f = cu.factor("GPS_SOL", n_, "speed", "cm/s")
                cols["s_acc"] = _hold(cols["t"], ts, v * f)
        used.add("GPS_SOL")
    attrs = {
        "instance": 0,
        "primary": True,
        "source": name + ("+GPS_SOL" if "GPS_SOL" in used and name != "GPS_INT" else ""),
        "note": "positions and velocities are NaN in messages without a 3-D fix"
        if has_fix
        else f"no fix-mode field ({fix_field}): positions and velocities are NaN in messages "
        "without a position",
    }
    if has_alt:
        attrs["alt_reference"] = (
            "msl" if name != "GPS_INT" or _col(msgs[name], "hmsl") is not None else "ellipsoid"
        )
    units = {"p_acc": "m"}
    _add(flight, "gps", cols, units, attrs)


def gps_height(flight: Flight, what: str | None = None) -> None:
    """Give a gps stream without altitude a height, and say where it came from.

    Tried in turn: the GPS climb (``vel_d``) integrated over the stream's time (trapezoids;
    0 m at the first sample, so a height relative to it that drifts with the climb error);
    the ``baro`` stream's ``alt`` (QNH-referenced), else its ``pressure`` as a
    standard-atmosphere pressure altitude (offset by the day's QNH), both linearly
    interpolated onto the GPS times (NaN across baro gaps over 2 s). The climb comes first:
    it is the receiver's own measurement on its own times, and leaves the barometer an
    independent measurement for the filters that use it. With none of them the stream is
    left without ``alt`` (and ``pos_d``), so that the filters' column check names it.

    Parameters
    ----------
    flight
        The flight; its ``gps`` stream (if it lacks ``alt``) is replaced, ``meta.origin``
        gets the height of the first fix (m) and a warning says which source was used.
    what
        How to name the GPS source in the warning; the stream's ``source`` attribute (the
        message name) by default.
    """
    gps = flight.streams.get("gps")
    if gps is None or "alt" in gps:
        return
    what = what or str(gps.attrs.get("source", "gps"))
    t = gps.t
    ok = np.isfinite(gps["lat"]) & np.isfinite(gps["lon"])
    h = None
    vd = gps["vel_d"] if "vel_d" in gps else None
    if vd is not None and np.count_nonzero(ok & np.isfinite(vd)) >= 2:
        idx = np.flatnonzero(ok & np.isfinite(vd))
        h = np.full(len(t), np.nan)
        step = 0.5 * (vd[idx[1:]] + vd[idx[:-1]]) * np.diff(t[idx])
        h[idx] = -np.concatenate([[0.0], np.cumsum(step)])  # vel_d is down, height up
        ref = "relative to the first GPS sample (integrated climb)"
        how = "the height integrated from the GPS climb (vel_d), 0 m at its first sample"
        src = "integrated GPS climb (vel_d)"
    baro = flight.streams.get("baro")
    if h is None and baro is not None:
        if "alt" in baro:
            hb, ref = baro["alt"], "msl (barometric, QNH-referenced)"
            how = f"the barometric altitude of the baro stream ({baro.attrs.get('source')})"
        elif "pressure" in baro:
            with np.errstate(all="ignore"):
                hb = (1.0 - (baro["pressure"] / 101325.0) ** (1.0 / 5.25588)) / 2.25577e-5
            ref = "standard-atmosphere pressure altitude (offset by the day's QNH)"
            how = (
                f"the standard-atmosphere pressure altitude of the baro stream's pressure "
                f"({baro.attrs.get('source')}; offset from MSL by the day's QNH)"
            )
        else:
            hb = None
        if hb is not None:
            good = np.isfinite(hb)
            h = _interp(t, baro.t[good], hb[good], max_gap=2.0)
            h = np.where(ok, h, np.nan)
            how += ", interpolated onto the GPS times"
            src = "baro stream"
            if not np.isfinite(h).any():
                h = None
    if h is None:
        flight.warn(
            f"{what}: no altitude, no climb and no barometer to derive one from: the gps stream "
            "has no alt, so the filters needing a GPS position cannot run on it"
        )
        return
    flight.warn(f"{what}: no altitude field; alt is {how}")
    i0 = int(np.flatnonzero(np.isfinite(h))[0])
    origin = {"lat": float(gps["lat"][i0]), "lon": float(gps["lon"][i0]), "alt": float(h[i0])}
    flight.meta.origin = origin
    pn, pe, pd = geometry.geodetic_to_ned(
        gps["lat"],
        gps["lon"],
        np.where(np.isfinite(h), h, origin["alt"]),
        origin["lat"],
        origin["lon"],
        origin["alt"],
    )
    cols: dict[str, np.ndarray] = {}
    for k, v in gps.columns.items():
        if k in ("pos_n", "pos_e", "pos_d"):
            continue
        cols[k] = v
        if k == "lon":
            cols["alt"] = h
    cols["pos_n"], cols["pos_e"] = pn, pe
    cols["pos_d"] = np.where(np.isfinite(h), pd, np.nan)
    attrs = {**gps.attrs, "alt_reference": ref, "alt_source": src}
    flight.add(Stream("gps", cols, gps.units, attrs))


def _attitude_stream(flight, msgs, cu, used):
    m = msgs.get("ATTITUDE")
    if m:
        cols = {"t": m.t}
        for dst, src in (("roll", "phi"), ("pitch", "theta"), ("yaw", "psi")):
            v = _col(m, src)
            if v is not None:
                cols[dst] = v * cu.factor("ATTITUDE", src, "angle", "rad")
        _add(flight, "attitude", cols, attrs={"source": "ATTITUDE"})
        used.add("ATTITUDE")
        return
    m = msgs.get("ROTORCRAFT_FP")
    if m:
        cols = {"t": m.t}
        for dst, src in (("roll", "phi"), ("pitch", "theta"), ("yaw", "psi")):
            v = _col(m, src)
            if v is not None:
                fd = cu.defs.get("ROTORCRAFT_FP")
                has_unit = fd is not None and fd.field(src) is not None and fd.field(src).unit
                f = cu.factor("ROTORCRAFT_FP", src, "angle", "rad") if has_unit else ANGLE_FRAC
                cols[dst] = v * f
        _add(flight, "attitude", cols, attrs={"source": "ROTORCRAFT_FP"})
        used.add("ROTORCRAFT_FP")


_AIRSPEED_COLS = ("airspeed", "airspeed_true", "diff_pressure")


def _airspeed_cols(m: MessageData, src: str, cu: _Units) -> tuple[dict, list[str]]:
    """Airspeed columns of AIR_DATA or AIRSPEED, and the names of those with no data.

    A negative airspeed (the logs carry -1 where there is none) is no data; a column that is
    zero or no-data in every message is a sensor that is not there, not a measurement.
    """
    cols = {"t": m.t}
    spec = [("airspeed", "airspeed", "speed", "m/s")]
    if src == "AIR_DATA":
        spec += [
            ("airspeed_true", "tas", "speed", "m/s"),
            ("diff_pressure", "diff_p", "pressure", "Pa"),
            ("temperature", "temp", "temperature", "degC"),
        ]
    empty = []
    for dst, fname, kind, unit in spec:
        v = _col(m, fname)
        if v is None:
            continue
        v = v * cu.factor(src, fname, kind, unit)
        if kind == "speed":
            v = np.where(v < 0, np.nan, v)
        if dst in _AIRSPEED_COLS and np.all((v == 0) | ~np.isfinite(v)):
            empty.append(f"{fname} ({len(v)} messages)")
            continue
        cols[dst] = v
    return cols, empty


def _air_streams(flight, msgs, cu, used):
    ad = msgs.get("AIR_DATA")
    for src in ("AIR_DATA", "AIRSPEED"):
        m = msgs.get(src)
        if not m:
            continue
        cols, empty = _airspeed_cols(m, src, cu)
        if empty:
            flight.warn(
                f"{src}: no valid non-zero value in {', '.join(empty)}: no working airspeed "
                "sensor? Those fields were left out"
            )
        if any(k in cols for k in _AIRSPEED_COLS):
            _add(flight, "airspeed", cols, attrs={"source": src})
            used.add(src)
            break
    # baro: AIR_DATA static pressure and QNH altitude, else a baro driver message
    cols = None
    if ad:
        p = _col(ad, "pressure")
        cols = {"t": ad.t}
        if p is not None:
            p = p * cu.factor("AIR_DATA", "pressure", "pressure", "Pa")
            cols["pressure"] = np.where((p > 20000) & (p < 120000), p, np.nan)
        amsl = _col(ad, "amsl_baro")
        qnh = _col(ad, "qnh")
        if amsl is not None:
            a = amsl * cu.factor("AIR_DATA", "amsl_baro", "length", "m")
            if qnh is not None:
                a = np.where(qnh > 0, a, np.nan)  # no QNH set: the altitude means nothing
            cols["alt"] = a
        temp = _col(ad, "temp")
        if temp is not None:
            cols["temperature"] = temp * cu.factor("AIR_DATA", "temp", "temperature", "degC")
        source = "AIR_DATA"
    elif msgs.get("BARO_MS5611"):
        m = msgs["BARO_MS5611"]
        cols = {"t": m.t}
        p = _col(m, "pressure")
        if p is not None:
            cols["pressure"] = p * cu.factor("BARO_MS5611", "pressure", "pressure", "hPa")
        temp = _col(m, "temp")
        if temp is not None:
            cols["temperature"] = temp * cu.factor("BARO_MS5611", "temp", "temperature", "degC")
        source = "BARO_MS5611"
    elif msgs.get("BARO_RAW"):
        m = msgs["BARO_RAW"]
        p = _col(m, "abs")
        if p is not None and len(p) and 20000 < np.nanmedian(p) < 120000:
            cols = {"t": m.t, "pressure": np.where((p > 20000) & (p < 120000), p, np.nan)}
            source = "BARO_RAW"
        else:
            flight.warn("BARO_RAW: 'abs' is not a pressure in Pa (raw sensor counts?); not used")
    if cols is not None:
        for k in [k for k in cols if k != "t"]:
            if not np.isfinite(cols[k]).any():
                del cols[k]
        if "pressure" in cols or "alt" in cols:
            _add(flight, "baro", cols, attrs={"source": source})
            used.add(source)
    # angles of attack / sideslip
    aoa = msgs.get("AOA")
    probe = msgs.get("AEROPROBE")
    if aoa and _col(aoa, "angle") is not None:
        cols = {"t": aoa.t, "alpha": _col(aoa, "angle") * cu.factor("AOA", "angle", "angle", "rad")}
        _add(flight, "air_angles", cols, attrs={"source": "AOA"})
        used.add("AOA")
    elif probe:
        cols = {"t": probe.t}
        for dst, src_ in (("alpha", "a_attack"), ("beta", "a_sideslip")):
            v = _col(probe, src_)
            if v is not None:
                cols[dst] = v * cu.factor("AEROPROBE", src_, "angle", "centideg")
        if len(cols) > 1:
            _add(flight, "air_angles", cols, attrs={"source": "AEROPROBE"})
            used.add("AEROPROBE")


def _battery_stream(flight, msgs, cu, used):
    for name in ("ENERGY", "BAT"):
        m = msgs.get(name)
        if not m or _col(m, "voltage") is None:
            continue
        fd = cu.defs[name].field("voltage") if name in cu.defs else None
        # old BAT sends uint8 decivolts; a float voltage is in volts
        default = "1e-1V" if fd is not None and "int" in fd.type else "V"
        cols = {
            "t": m.t,
            "voltage": _col(m, "voltage") * cu.factor(name, "voltage", "voltage", default),
        }
        cur = _col(m, "current")
        if cur is not None:
            cols["current"] = cur * cu.factor(name, "current", "current", "A")
        _add(flight, "battery", cols, attrs={"source": name})
        used.add(name)
        return


def _other_streams(flight, msgs, cu, used):
    m = msgs.get("ACTUATORS")
    if m is not None and isinstance(m.values.get("values"), np.ndarray):
        arr = m.values["values"]
        if arr.ndim == 2 and arr.shape[1] > 0:
            cols = {"t": m.t, **{f"act_{i + 1}": arr[:, i] for i in range(arr.shape[1])}}
            units = {f"act_{i + 1}": "driver units" for i in range(arr.shape[1])}
            attrs = {
                "source": "ACTUATORS",
                "note": "raw actuator driver values (PWM us for servo drivers), not converted",
            }
            _add(flight, "actuators", cols, units, attrs)
            used.add("ACTUATORS")
    m = msgs.get("WIND_INFO_RET")
    if m and _col(m, "east") is not None and _col(m, "north") is not None:
        f = cu.factor("WIND_INFO_RET", "east", "speed", "m/s")
        cols = {"t": m.t, "wind_n": _col(m, "north") * f, "wind_e": _col(m, "east") * f}
        up = _col(m, "up")
        if up is not None:
            cols["wind_d"] = -up * cu.factor("WIND_INFO_RET", "up", "speed", "m/s")
        a = _col(m, "airspeed")
        if a is not None:
            cols["airspeed"] = a * cu.factor("WIND_INFO_RET", "airspeed", "speed", "m/s")
        attrs = {
            "source": "WIND_INFO_RET",
            "note": "onboard estimate; east/north/up (blowing to) mapped to NED, wind_d = -up",
        }
        _add(flight, "wind_onboard", cols, attrs=attrs)
        used.add("WIND_INFO_RET")
    m = msgs.get("ESTIMATOR")
    if m and _col(m, "z") is not None:
        cols = {"t": m.t, "z": _col(m, "z") * cu.factor("ESTIMATOR", "z", "length", "m")}
        if _col(m, "z_dot") is not None:
            cols["z_dot"] = _col(m, "z_dot") * cu.factor("ESTIMATOR", "z_dot", "speed", "m/s")
        attrs = {"source": "ESTIMATOR", "note": "autopilot altitude estimate (z up, z_dot climb)"}
        _add(flight, "estimator", cols, {"z": "m", "z_dot": "m/s"}, attrs)
        used.add("ESTIMATOR")
    m = msgs.get("NAVIGATION_REF")
    if m and len(m):
        e, n, z = (_col(m, k) for k in ("utm_east", "utm_north", "utm_zone"))
        if e is not None and n is not None and z is not None:
            ok = np.flatnonzero((z >= 1) & (z <= 60))
            if len(ok):
                i = int(ok[-1])
                fe = cu.factor("NAVIGATION_REF", "utm_east", "length", "m")
                lat, lon = geometry.utm_to_geodetic(e[i] * fe, n[i] * fe, z[i])
                ref = {
                    "utm_east": float(e[i] * fe),
                    "utm_north": float(n[i] * fe),
                    "utm_zone": int(z[i]),
                    "lat": float(lat),
                    "lon": float(lon),
                }
                ga = _col(m, "ground_alt")
                if ga is not None:
                    ref["ground_alt"] = float(ga[i])
                flight.meta.info["navigation_ref"] = ref
                used.add("NAVIGATION_REF")
    m = msgs.get("AUTOPILOT_VERSION")
    if m and len(m):
        desc = m.values.get("desc")
        if isinstance(desc, list) and desc:
            flight.meta.info["firmware"] = desc[-1]
        ver = m.values.get("version")
        if isinstance(ver, np.ndarray) and len(ver):
            flight.meta.info["firmware_version"] = int(ver[-1])
        used.add("AUTOPILOT_VERSION")


def build_streams(
    flight: Flight, msgs: Mapping[str, MessageData], defs: Mapping[str, MessageDef]
) -> set[str]:
    """Map decoded telemetry messages to windcli streams (shared by the .data and CSV readers).

    Parameters
    ----------
    flight
        The flight to add streams, origin, warnings and ``info`` entries to.
    msgs
        Message name -> samples, values in the message's own units.
    defs
        The definitions the values were read with: their ``unit`` attributes pick the
        scalings (2005 GPS alt in cm, today's in mm; ATTITUDE in deg or rad...).

    Returns
    -------
    set of str
        The names of the messages that went into a stream or into ``meta.info``.
    """
    used: set[str] = set()
    cu = _Units(defs, flight)
    msgs = {k: v for k, v in msgs.items() if len(v)}
    with np.errstate(all="ignore"):
        _imu_streams(flight, msgs, cu, used)
        _gps_stream(flight, msgs, cu, used)
        _attitude_stream(flight, msgs, cu, used)
        _air_streams(flight, msgs, cu, used)
        _battery_stream(flight, msgs, cu, used)
        _other_streams(flight, msgs, cu, used)
        gps_height(flight)
    return used


def gps_utc_epoch(msgs: Mapping[str, MessageData], near: float | None = None) -> float | None:
    """Unix time of t = 0 from GPS time of week (median over the messages).

    Messages with a 3-D fix are preferred (a receiver also sends its time without a fix).
    Old GPS messages have no week number: then ``near`` (a Unix time known to within half a
    week, e.g. the .log's time_of_day) picks the week.
    """
    for name in ("GPS", "GPS_LLA"):
        m = msgs.get(name)
        if not m or _col(m, "itow") is None:
            continue
        itow, mode = _col(m, "itow"), _col(m, "mode")
        week = _col(m, "week")
        if week is None and near is None:
            continue
        wk = week if week is not None else np.ones(len(itow))
        ok = (wk > 0) & (wk < 10000) & (itow > 0) & (itow <= 604800e3) & np.isfinite(m.t)
        if mode is not None and (ok & (mode >= 3)).any():
            ok &= mode >= 3
        if not ok.any():
            continue
        # itow is in ms in every protocol version seen
        if week is not None:
            x = float(np.median(wk[ok] * 604800.0 + itow[ok] / 1000.0 - m.t[ok]))
        else:
            tow0 = float(np.median(itow[ok] / 1000.0 - m.t[ok]))
            gps_near = near - geometry.GPS_EPOCH_UNIX + geometry.gps_leap_seconds(near)
            x = tow0 + 604800.0 * round((gps_near - tow0) / 604800.0)
        return float(geometry.gps_to_unix(0, x))
    return None


#: Paparazzi airframe ``<firmware name=...>`` -> FlightMeta.vehicle_type
FIRMWARE_VEHICLE = {"fixedwing": "fixedwing", "fixed_wing": "fixedwing", "rotorcraft": "multirotor"}


def guess_vehicle_type(flight: Flight, names, why: str | None) -> None:
    """Set ``meta.vehicle_type`` from the message names; warn that it is a guess.

    ``multirotor`` when a ROTORCRAFT_* message appears (only the rotorcraft firmware sends
    them), ``fixedwing`` otherwise: a rotorcraft whose log or export holds none of them
    would be taken for a plane, hence the warning, which says what it was guessed from.
    ``info["vehicle_type_source"]`` always says so.

    Parameters
    ----------
    flight
        Gets ``meta.vehicle_type``, ``info["vehicle_type_source"]`` and the warning.
    names
        The message names seen.
    why
        Why nothing better was known (``"no .log to read the airframe from"`` ...), for the
        warning; None for no warning (a ``.log`` whose airframe names no firmware: the old
        logs, all fixed-wing, and windcli's simulated ones).
    """
    rc = sorted(n for n in names if n.startswith("ROTORCRAFT_"))
    kind = "multirotor" if rc else "fixedwing"
    basis = f"{rc[0]} messages" if rc else "no ROTORCRAFT_* message"
    flight.meta.vehicle_type = kind
    flight.meta.info["vehicle_type_source"] = f"guessed from the message names ({basis})"
    if why is None:
        return
    flight.warn(
        f"vehicle type {kind!r} is a guess from the message names ({basis}; {why}); "
        "the filters picked by default depend on it"
    )


def file_name_time(path: Path) -> float | None:
    """The session start named by a ``YY_MM_DD__HH_MM_SS`` file name, read as UTC (s)."""
    import calendar

    m = _FILE_DATE_RE.search(path.name)
    if not m:
        return None
    y, mo, d, h, mi, s = (int(x) for x in m.groups())
    if not (1 <= mo <= 12 and 1 <= d <= 31 and h < 24 and mi < 60 and s < 61):
        return None
    return float(calendar.timegm((2000 + y, mo, d, h, mi, s, 0, 0, 0)))


def check_file_date(flight: Flight, path: Path) -> None:
    """Warn when utc_epoch and the ground station's file-name date disagree by over a day.

    The file name is the ground computer's local time, so hours of difference are normal.
    """
    named = file_name_time(path)
    epoch = flight.meta.utc_epoch
    if named is None or epoch is None:
        return
    flight.meta.info["file_name_time"] = named
    diff = epoch - named
    if abs(diff) > 86400:
        import datetime as dt

        def day(x):
            return dt.datetime.fromtimestamp(x, dt.UTC).strftime("%Y-%m-%d %H:%M")

        flight.warn(
            f"utc_epoch ({day(epoch)} UTC) and the file name's date ({day(named)} local) "
            f"differ by {diff / 86400:.2f} days; one of the two clocks was wrong"
        )


# --------------------------------------------------------------------------- reader
def detect(path: Path, head: bytes) -> int:
    """95 for a ``.log`` (XML ``<configuration ...>``), 85 for ``.data`` lines."""
    try:
        if _looks_like_log(head):
            if re.search(rb"time_of_day|data_file|<protocol|<conf\b|<aircraft", head):
                return 95
            return 40 if Path(path).suffix.lower() == ".log" else 20
        lines = head.split(b"\n")
        if len(lines) > 1:
            lines = lines[:-1]  # the last one may be cut by the head limit
        lines = [ln for ln in lines[:50] if ln.strip()]
        if not lines:
            return 0
        hits = sum(1 for ln in lines if _DATA_LINE_RE.match(ln))
        if hits / len(lines) >= 0.8:
            return 85
        if hits / len(lines) >= 0.5:
            return 50
        return 0
    except Exception:  # detect must never raise, whatever the bytes
        return 0


#: Bytes of a ``.data`` read per step (a module attribute, so that a test can make it tiny).
CHUNK_BYTES = 1 << 18


@dataclass
class _Lines:
    """The lines of one (ac_id, message name): per chunk of the file, their time tokens and
    the rest of each line joined by ``\n`` (blobs, not an object per line), and how many."""

    n: int = 0
    ts: list[bytes] = field(default_factory=list)
    rests: list[bytes] = field(default_factory=list)

    def blobs(self):
        """(time tokens, rests) of each chunk, as lists of bytes."""
        for ts, rests in zip(self.ts, self.rests, strict=True):
            yield ts.split(b"\n"), rests.split(b"\n")


def _scan(path: Path, progress: Callable[[float], None] | None):
    """Read a ``.data`` a chunk at a time, its lines sorted by (ac_id, name) into
    :class:`_Lines`. Returns them, the number of lines without a name and whether the file
    holds anything but blanks."""
    groups: dict[tuple[bytes, bytes], _Lines] = {}
    bad = 0
    filled = False
    try:
        f = open(path, "rb")
    except OSError as e:
        raise LogError(path, f"cannot be read: {e.strerror or e}") from None
    with f:
        size = max(os.fstat(f.fileno()).st_size, 1)
        rest = b""
        while True:
            try:
                block = f.read(CHUNK_BYTES)
            except OSError as e:
                raise LogError(path, f"cannot be read: {e.strerror or e}") from None
            buf = rest + block
            cut = buf.rfind(b"\n") + 1 if block else len(buf)  # a chunk ends with a line
            data, rest = buf[:cut], buf[cut:]
            del buf
            filled = filled or bool(data.strip())
            if b"\r" in data:
                data = data.replace(b"\r\n", b"\n")
            chunk: dict[tuple[bytes, bytes], tuple[list[bytes], list[bytes]]] = {}
            for line in data.split(b"\n"):
                parts = line.split(b" ", 3)
                if len(parts) < 3:
                    if line.strip():
                        bad += 1
                    continue
                key = (parts[1], parts[2])
                g = chunk.get(key)
                if g is None:
                    g = chunk[key] = ([], [])
                g[0].append(parts[0])
                g[1].append(parts[3] if len(parts) == 4 else b"")
            del data
            for key, (ts, rests) in chunk.items():
                g = groups.get(key)
                if g is None:
                    g = groups[key] = _Lines()
                g.n += len(ts)
                g.ts.append(b"\n".join(ts))
                g.rests.append(b"\n".join(rests))
            del chunk
            if progress is not None:
                progress(0.6 * min(f.tell() / size, 1.0))
            if not block:
                break
    return groups, bad, filled


def _id_fitted(
    mdef: MessageDef, n_log: int, lines: _Lines, counts: list[np.ndarray]
) -> tuple[MessageDef, str] | None:
    """The definition fitted to lines that differ from it by a leading ``id`` field, or None.

    pprzlink added a leading sensor ``id`` (uint8) to the IMU_* messages (and others) in
    2022, so the same message comes with and without it: lines one field short of a
    definition starting with ``id`` are read without it; lines one field longer than a
    definition without ``id`` are read with one, when that first value is an integer 0..255
    on every line of the right length (else it is not an id, and nothing is guessed).
    Returns the fitted definition and what was done, for the warning. ``counts``: the token
    counts of each blob of ``lines``.
    """
    fields = mdef.fields
    if n_log == len(fields) - 1 and fields and fields[0].name == "id":
        return (
            MessageDef(mdef.name, mdef.msg_class, fields[1:]),
            "read without the definitions' leading id field (the layout before 2022; instance 0)",
        )
    if n_log != len(fields) + 1 or mdef.field("id") is not None:
        return None
    seen: set[float] = set()
    for (_, rests), cnt in zip(lines.blobs(), counts, strict=True):
        firsts = [r.split(b" ", 1)[0] for r, c in zip(rests, cnt, strict=True) if c == n_log]
        ids, ok = _parse_rows(firsts, 1)
        ids = ids[:, 0]
        if not ok.all() or not np.all((ids >= 0) & (ids <= 255) & (ids == np.round(ids))):
            return None
        seen.update(np.unique(ids).tolist())
    uniq = ", ".join(str(int(v)) for v in sorted(seen)[:8])
    return (
        MessageDef(mdef.name, mdef.msg_class, (FieldDef("id", "uint8"), *fields)),
        f"their first value read as a leading sensor id field (the layout since 2022; ids {uniq})",
    )


def _pick_aircraft(path, groups, aircraft, flight, log: LogInfo | None):
    per_ac: dict[int, int] = {}
    bad = 0
    for (ac, name), lines in groups.items():
        # only the canonical spelling ("04" is a corrupted line, not aircraft 4)
        if ac.isdigit() and len(ac) < 10 and ac == b"%d" % int(ac) and _NAME_RE.match(name):
            per_ac[int(ac)] = per_ac.get(int(ac), 0) + lines.n
        else:
            bad += lines.n
    if not per_ac:
        raise LogError(path, "holds no Paparazzi telemetry line ('time ac_id MESSAGE values...')")
    flight.meta.info["aircraft_ids"] = {str(k): v for k, v in sorted(per_ac.items())}
    if aircraft is not None:
        try:
            ac = int(aircraft)
        except (TypeError, ValueError):
            raise LogError(path, f"--aircraft must be an integer ac_id, not {aircraft!r}") from None
        if ac not in per_ac:
            ids = ", ".join(f"{k} ({v} lines)" for k, v in sorted(per_ac.items()))
            raise LogError(path, f"has no aircraft {ac}; the aircraft in this log are: {ids}")
    else:
        ac = max(per_ac, key=lambda k: (per_ac[k], -k))
        others = [k for k in sorted(per_ac) if k != ac]
        if others:
            desc = ", ".join(f"{k} ({per_ac[k]} lines)" for k in others)
            flight.warn(
                f"the log holds several aircraft; read {ac} ({per_ac[ac]} lines), the one with "
                f"most messages; the others: {desc} (choose one with --aircraft)"
            )
    return ac, bad


def read(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    aircraft: int | None = None,
    definitions: str | Path | None = None,
) -> Flight:
    """Read a Paparazzi ``.log`` + ``.data`` pair (either file may be given) or a ``.data``.

    Parameters
    ----------
    path
        The ``.log`` or the ``.data``. The partner has the same stem, or is named by the
        ``.log``'s ``data_file`` attribute.
    progress
        None or a callable taking the fraction done (0..1).
    aircraft
        The ``ac_id`` to read; by default the one with most messages (a warning names the
        others).
    definitions
        A ``messages.xml`` (or another ``.log``) to take the message definitions from instead
        of the ``.log``'s protocol or the bundled file, e.g. the one matching an old ``.data``.

    Returns
    -------
    Flight
        ``t`` = seconds since the server start (the ``.data`` time); ``utc_epoch`` from the
        ``.log``'s ``time_of_day``, else from GPS week/time of week.

    Raises
    ------
    LogError
        Missing or unreadable files, a ``.log`` that stays invalid XML after repair, no
        telemetry lines, an ``aircraft`` not in the log.
    """
    path = Path(path)
    return _read(path, progress, aircraft, definitions)


def _read(path: Path, progress, aircraft, definitions) -> Flight:
    try:
        with open(path, "rb") as f:
            head = f.read(65536)
    except OSError as e:
        raise LogError(path, f"cannot be opened: {e.strerror or e}") from None
    flight = Flight()
    log: LogInfo | None = None
    if _looks_like_log(head):
        log = _read_log(path)
        if log.error:
            raise LogError(
                path,
                f"{log.error}; read the .data file directly to use the bundled message "
                "definitions instead",
            )
        data_path = _partner_data(path, log)
        if data_path is None:
            df = log.attrs.get("data_file") or path.stem + ".data"
            raise LogError(path, f"its data file {df!r} is not next to it")
    else:
        data_path = path
        log_path = _partner_log(path)
        if log_path is not None:
            log = _read_log(log_path)
            if log.error:
                flight.warn(
                    f"{log_path.name} {log.error}; used the {BUNDLED_LABEL} definitions instead"
                )
                log = None
        elif definitions is None:
            flight.warn(
                f"no .log next to {path.name}; used the {BUNDLED_LABEL} definitions "
                "(field counts are checked per message)"
            )
    for w in log.warnings if log else ():
        flight.warn(w)

    if definitions is not None:
        defs = definitions_from_file(definitions)
        flight.meta.info["definitions"] = f"definitions option: {Path(definitions).name}"
    elif log is not None:
        defs = log.defs
        flight.meta.info["definitions"] = f"protocol section of {log.path.name}"
    else:
        defs = bundled_definitions()
        flight.meta.info["definitions"] = BUNDLED_LABEL
    if log is not None:
        flight.meta.info["log_file"] = log.path.name
    flight.meta.info["data_file"] = data_path.name

    groups, bad, filled = _scan(data_path, progress)
    if not filled:
        raise LogError(data_path, "is empty: no telemetry lines")
    ac, bad_keys = _pick_aircraft(data_path, groups, aircraft, flight, log)
    bad += bad_keys
    flight.meta.info["aircraft_id"] = ac
    if log is not None and ac in log.aircraft:
        conf = log.aircraft[ac]
        for k in ("name", "airframe", "airframe_file", "airframe_firmware", "flight_plan"):
            if k in conf:
                flight.meta.info["aircraft_name" if k == "name" else k] = conf[k]
        flight.meta.parameters = dict(conf.get("parameters", {}))

    acb = str(ac).encode()
    mine = {
        k[1].decode("ascii"): v for k, v in groups.items() if k[0] == acb and _NAME_RE.match(k[1])
    }
    del groups
    counts = {name: v.n for name, v in sorted(mine.items())}
    flight.meta.info["message_counts"] = counts

    msgs: dict[str, MessageData] = {}
    undefined: dict[str, int] = {}
    mismatch: dict[str, dict[str, int]] = {}
    id_fitted: dict[str, dict[str, int]] = {}
    n_bad_lines = 0
    names = sorted(mine)
    for k, name in enumerate(names):
        lines = mine.pop(name)  # each message's lines freed once decoded
        mdef = defs.get(name)
        if mdef is None:
            undefined[name] = lines.n
            continue
        tok = [_token_counts(r) for r in lines.rests]
        nf = len(mdef.fields)
        mode = int(np.bincount(np.concatenate(tok)).argmax())
        if mode != nf:
            fitted = _id_fitted(mdef, mode, lines, tok)
            if fitted is None:
                mismatch[name] = {"definition": nf, "log": mode, "lines": lines.n}
                continue
            mdef, how = fitted
            id_fitted[name] = {"definition": nf, "log": mode, "lines": lines.n}
            flight.warn(
                f"{name}: the definitions have {nf} fields, the log's lines have {mode}: {how}"
            )
        if name in MAPPED_MESSAGES:
            pieces = []
            for (ts, rests), cnt in zip(lines.blobs(), tok, strict=True):
                m, nbad = _decode_message(ts, rests, mdef, cnt)
                pieces.append(m)
                n_bad_lines += nbad
            msgs[name] = _concat(pieces)
        if progress is not None:
            progress(0.6 + 0.35 * (k + 1) / len(names))
    if bad or n_bad_lines:
        flight.warn(
            f"skipped {bad + n_bad_lines} malformed lines (too few fields, non-numeric values "
            "or no message name)"
        )
    for name, d in mismatch.items():
        flight.warn(
            f"{name}: the definitions have {d['definition']} fields, the log's lines have "
            f"{d['log']}; its {d['lines']} lines were skipped"
        )
    if undefined:
        desc = ", ".join(f"{k} ({v})" for k, v in list(undefined.items())[:10])
        more = f" and {len(undefined) - 10} more" if len(undefined) > 10 else ""
        flight.warn(
            f"{sum(undefined.values())} lines of messages the definitions do not have were "
            f"skipped: {desc}{more}"
        )
    flight.meta.skipped_records += (
        bad + n_bad_lines + sum(d["lines"] for d in mismatch.values()) + sum(undefined.values())
    )
    if mismatch:
        flight.meta.info["field_count_mismatch"] = mismatch
    if id_fitted:
        flight.meta.info["id_field_fitted"] = id_fitted
    if undefined:
        flight.meta.info["undefined_messages"] = undefined

    used = build_streams(flight, msgs, defs)
    flight.meta.info["unmapped_messages"] = {
        n: c for n, c in counts.items() if n not in used and n not in undefined
    }
    fw = log.aircraft.get(ac, {}).get("airframe_firmware") if log is not None else None
    if fw is not None and fw.lower() in FIRMWARE_VEHICLE:
        flight.meta.vehicle_type = FIRMWARE_VEHICLE[fw.lower()]
        flight.meta.info["vehicle_type_source"] = f"airframe firmware {fw!r} in {log.path.name}"
    else:
        guess_vehicle_type(
            flight, counts, "no .log to read the airframe from" if log is None else None
        )

    tod = None
    if log is not None:
        tod = _value(log.attrs.get("time_of_day") or log.attrs.get("TIME_OF_DAY"))
    tod = tod if isinstance(tod, float) and tod > 0 else None
    if tod is not None:
        tod, why = check_utc_epoch(tod)
        if why:  # a corrupted time_of_day: the GPS time, where there is one, is the UTC
            flight.warn(f"{log.path.name}: time_of_day: {why}")
    gps_epoch = gps_utc_epoch(msgs, near=tod)
    if tod is not None:
        flight.meta.utc_epoch = tod
        flight.meta.info["time_of_day"] = tod
        if gps_epoch is not None:
            flight.meta.info["gps_minus_log_clock_s"] = round(gps_epoch - tod, 3)
    elif gps_epoch is not None:
        flight.meta.utc_epoch = gps_epoch
        flight.meta.info["utc_epoch_source"] = "GPS week and time of week"
    check_file_date(flight, data_path)
    if not flight.streams:
        have = ", ".join(f"{k} ({v})" for k, v in list(counts.items())[:12]) or "none"
        raise LogError(
            data_path,
            f"aircraft {ac} has no message windcli can turn into a stream (messages: {have})",
        )
    if progress is not None:
        progress(1.0)
    return flight
