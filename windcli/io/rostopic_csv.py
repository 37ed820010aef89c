"""``rostopic echo -p`` CSV exports of mavros topics: a folder of them (one file per topic), or
one such file.

Each file is what ``rostopic echo -b flight.bag -p /mavros/imu/data_raw > f.csv`` writes: a
header line ``%time,field.header.seq,field.header.stamp,field.header.frame_id,
field.angular_velocity.x,...`` (array elements as ``field.orientation_covariance0`` ...,
``field.channels0`` ...), then one line per message. ``%time`` is the recording time and
``field.header.stamp`` the header stamp, both integer nanoseconds since the epoch (a decimal
value is read as seconds). Files are recognised by that header.

Which topic a file holds comes from its name: the topic with ``/`` written as ``-``, ``_``,
``.`` or ``_slash_`` at the end of the name (``flight1-mavros-imu-data_raw.csv``,
``_slash_mavros_slash_imu_slash_mag.csv``, ``imu_data.csv``...), else from its columns where
only one of windcli's message types has them (an Imu file is ``imu/data_raw`` when its name
says ``raw``, a TwistStamped ``global_position/raw/gps_vel`` when it says ``gps``). The
topics, streams, frame conversions, units and clock are those of :mod:`windcli.io.rosbag`.
"""

from __future__ import annotations

import io
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io.rosbag import (
    SPECS,
    TopicData,
    build,
    match_topics,
    no_topic_problem,
    sha256_folder,
)

NAME = "rostopic-csv"
DESCRIPTION = "rostopic echo -p CSV exports of mavros topics (a folder of them, or one file)"

_HEADER_RE = re.compile(rb"^\s*%?time,field\.")
_SUFFIXES = (".csv", ".txt", "")
_STAMP = "field.header.stamp"
_FRAME = "field.header.frame_id"


# ------------------------------------------------------------------------------ detection
def _is_export(head: bytes) -> bool:
    return bool(_HEADER_RE.match(head))


def _exports(folder: Path) -> list[Path]:
    out = []
    try:
        entries = sorted(folder.iterdir())
    except OSError:
        return out
    for p in entries:
        if not p.is_file() or p.suffix.lower() not in _SUFFIXES:
            continue
        try:
            with open(p, "rb") as f:
                if _is_export(f.read(256)):
                    out.append(p)
        except OSError:
            continue
    return out


def detect(path: Path, head: bytes) -> int:
    """95 for a file starting ``%time,field.``; 90 for a folder holding such files."""
    try:
        path = Path(path)
        if path.is_dir():
            return 90 if _exports(path) else 0
        return 95 if _is_export(head) else 0
    except Exception:  # detect must never raise
        return 0


# ------------------------------------------------------------------------------ topics
def _column(p: str) -> str:
    """Field path -> CSV column: ``twist.linear.x`` -> ``field.twist.linear.x``,
    ``position_covariance[4]`` -> ``field.position_covariance4``."""
    m = re.fullmatch(r"(.+)\[(\d+)\]", p)
    if m:
        return f"field.{m.group(1)}{m.group(2)}"
    return f"field.{p}"


def _array_columns(names: list[str], p: str) -> list[str]:
    base = re.escape(f"field.{p[:-2]}")
    found = [(int(m.group(1)), n) for n in names if (m := re.fullmatch(base + r"(\d+)", n))]
    return [n for _, n in sorted(found)]


def _variant(spec, names: list[str]) -> str | None:
    """The message type of ``spec`` whose fields are all columns of the file."""
    have = set(names)
    for mtype, fields in spec.variants.items():
        ok = all(
            _array_columns(names, p) if p.endswith("[]") else _column(p) in have
            for p in fields.values()
        )
        if ok:
            return mtype
    return None


def _name_key(path: Path) -> str:
    s = path.name.lower()
    for suf in (".csv", ".txt"):
        if s.endswith(suf):
            s = s[: -len(suf)]
    s = s.replace("_slash_", "_")
    return re.sub(r"[^a-z0-9]+", "_", s).strip("_")


def _by_name(path: Path) -> str | None:
    """The mavros topic (relative) whose name ends the file name, longest first."""
    key = _name_key(path)
    ends = []
    for spec in SPECS:
        for rel in spec.topics:
            ends.append((rel.replace("/", "_"), rel))
        for alias in spec.aliases:
            ends.append((alias, spec.topics[0]))
    for end, rel in sorted(ends, key=lambda x: -len(x[0])):
        if key == end or key.endswith("_" + end):
            return rel
    return None


#: the top-level fields of the message types a file may be recognised by (when its name says
#: nothing); BatteryState's differ between distributions, so those listed must be present
_SIGNATURES: dict[str, frozenset[str]] = {
    "sensor_msgs/Imu": frozenset(
        {
            "header",
            "orientation",
            "orientation_covariance",
            "angular_velocity",
            "angular_velocity_covariance",
            "linear_acceleration",
            "linear_acceleration_covariance",
        }
    ),
    "sensor_msgs/MagneticField": frozenset(
        {"header", "magnetic_field", "magnetic_field_covariance"}
    ),
    "sensor_msgs/NavSatFix": frozenset(
        {
            "header",
            "status",
            "latitude",
            "longitude",
            "altitude",
            "position_covariance",
            "position_covariance_type",
        }
    ),
    "geometry_msgs/TwistStamped": frozenset({"header", "twist"}),
    "geometry_msgs/TwistWithCovarianceStamped": frozenset({"header", "twist"}),
    "mavros_msgs/VFR_HUD": frozenset(
        {"header", "airspeed", "groundspeed", "heading", "throttle", "altitude", "climb"}
    ),
    "mavros_msgs/RCOut": frozenset({"header", "channels"}),
}
_BATTERY = frozenset({"header", "voltage", "current", "percentage", "power_supply_status"})


def _top_fields(names: list[str]) -> set[str]:
    """``field.twist.linear.x`` -> ``twist``, ``field.channels3`` -> ``channels``."""
    out = set()
    for n in names:
        if n.startswith("field."):
            out.add(re.sub(r"\d+$", "", n[len("field.") :].split(".", 1)[0]))
    return out


def _message_type(names: list[str]) -> str | None:
    top = _top_fields(names)
    for mtype, sig in _SIGNATURES.items():
        if top == sig and mtype != "geometry_msgs/TwistWithCovarianceStamped":
            return mtype
    if top == _SIGNATURES["geometry_msgs/TwistWithCovarianceStamped"]:
        return None  # TwistStamped and TwistWithCovarianceStamped share their top fields
    if _BATTERY <= top:
        return "sensor_msgs/BatteryState"
    return None


def _by_columns(path: Path, names: list[str]) -> str | None:
    """The topic of a file whose name says nothing: by its message type where that is one of
    windcli's and unambiguous, with the name's hints for the types several topics share
    (an Imu, a NavSatFix, a twist); NavDataPair and unhinted twists are not guessed."""
    key = _name_key(path)
    mtype = _message_type(names)
    twist = "geometry_msgs/TwistStamped"
    if mtype is None and _top_fields(names) == _SIGNATURES[twist]:
        if "field.twist.covariance0" in names:
            return "wind_estimation" if "wind" in key else None
        mtype = twist
    if mtype == "sensor_msgs/Imu":
        return "imu/data_raw" if "raw" in key else "imu/data"
    if mtype == "sensor_msgs/NavSatFix":
        return "global_position/raw/fix" if "raw" in key else "global_position/global"
    if mtype == twist:
        if "gps" in key:
            return "global_position/raw/gps_vel"
        if "local" in key:
            return "local_position/velocity_local"
        return None
    unique = {
        "sensor_msgs/MagneticField": "imu/mag",
        "mavros_msgs/VFR_HUD": "vfr_hud",
        "mavros_msgs/RCOut": "rc/out",
        "sensor_msgs/BatteryState": "battery",
    }
    return unique.get(mtype or "")


# ------------------------------------------------------------------------------ reading
def _header(path: Path) -> list[str]:
    with open(path, "rb") as f:
        line = f.readline().decode("utf-8", errors="replace")
    return [c.strip() for c in line.rstrip("\r\n").split(",")]


_INT_RE = re.compile(r"\s*(\d+)\s*")
_DEC_RE = re.compile(r"\s*(\d+)\.(\d{1,9})\d*\s*")


def _nanoseconds(col) -> np.ndarray:
    """Integer nanoseconds (a decimal value is seconds); 0 where unreadable."""
    out = np.zeros(len(col), dtype=np.int64)
    for i, v in enumerate(col):
        m = _INT_RE.fullmatch(v)
        if m and len(m.group(1)) <= 19:
            n = int(m.group(1))
            out[i] = n if n < 2**63 else 0
            continue
        m = _DEC_RE.fullmatch(v)
        if m and len(m.group(1)) <= 10:
            out[i] = int(m.group(1)) * 10**9 + int(m.group(2).ljust(9, "0"))
    return out


def _read_file(path: Path, rel: str, names: list[str], flight: Flight):
    """One export -> (ROS 1 type, TopicData) or None with a warning."""
    import pandas as pd

    spec = next(s for s in SPECS if rel in s.topics)
    mtype = _variant(spec, names)
    if mtype is None:
        flight.warn(
            f"{path.name}: named like /mavros/{rel} but its columns are not those of "
            f"{' or '.join(spec.variants)}: not read"
        )
        return None
    fields = spec.variants[mtype]
    need: dict[str, list[str]] = {}
    for c, p in fields.items():
        need[c] = _array_columns(names, p) if p.endswith("[]") else [_column(p)]
    rec_col = names[0]
    stamps = [x for x in (rec_col, _STAMP) if x in names]
    use = sorted({n for cols in need.values() for n in cols} | set(stamps) | {_FRAME} & set(names))
    lines = path.read_bytes().splitlines()
    width = lines[0].count(b",") if lines else 0
    body = [ln for ln in lines[1:] if ln.strip()]
    good = [ln for ln in body if ln.count(b",") == width]
    skipped = len(body) - len(good)
    if skipped:  # cut or merged lines: pandas would pad them with NaN or fail
        flight.meta.skipped_records += skipped
        flight.warn(f"{path.name}: {skipped} damaged line(s) skipped")
    try:
        df = pd.read_csv(
            io.BytesIO(b"\n".join([lines[0], *good]) + b"\n"),
            usecols=use,
            dtype={n: str for n in stamps + ([_FRAME] if _FRAME in names else [])},
            keep_default_na=False,
            engine="c",
        )
    except Exception as e:  # pandas' parser errors on damaged text
        raise LogError(path, f"is not a readable CSV export ({type(e).__name__}: {e})") from None
    if len(df) == 0:
        return None
    record = _nanoseconds(df[rec_col].astype(str).tolist())
    stamp = (
        _nanoseconds(df[_STAMP].astype(str).tolist())
        if _STAMP in df
        else np.zeros(len(df), dtype=np.int64)
    )
    cols = {}
    for c, ns in need.items():
        vals = [pd.to_numeric(df[n], errors="coerce").to_numpy(np.float64) for n in ns]
        if fields[c].endswith("[]"):
            cols[c] = np.nan_to_num(np.stack(vals, axis=-1), nan=0.0)
        else:
            cols[c] = vals[0]
    frame = str(df[_FRAME].iloc[0]) if _FRAME in df else ""
    ok = (record > 0) | (stamp > 0)
    if not ok.all():
        flight.warn(f"{path.name}: {int((~ok).sum())} line(s) without a readable time dropped")
        cols = {k: v[ok] for k, v in cols.items()}
        record, stamp = record[ok], stamp[ok]
        if not ok.any():
            return None
    return mtype, TopicData(f"/mavros/{rel}", mtype, stamp, record, cols, frame)


def read(path, *, progress: Callable[[float], None] | None = None) -> Flight:
    """Read a folder of ``rostopic echo -p`` exports (or one export).

    Parameters
    ----------
    path
        The folder (every file in it whose first line is a rostopic header is read; others
        are ignored) or one ``.csv`` export.
    progress
        None or a callable receiving the fraction of files read (0..1).

    Returns
    -------
    Flight
        As :func:`windcli.io.rosbag.read`; ``meta.info["ros"]["files"]`` says which file gave
        which topic.

    Raises
    ------
    LogError
        No export in the folder, no file of a known topic, or a damaged file.
    """
    path = Path(path)
    files = _exports(path) if path.is_dir() else [path]
    if not files:
        raise LogError(path, "holds no rostopic echo -p export (first line '%time,field....')")
    flight = Flight()
    found: dict[str, tuple[Path, list[str]]] = {}
    headers = {}
    for p in files:
        try:
            headers[p] = _header(p)
        except OSError as e:
            raise LogError(p, f"cannot be read: {e.strerror or e}") from None
        if not _HEADER_RE.match(",".join(headers[p]).encode()):
            raise LogError(p, "does not start with a rostopic header ('%time,field....')")
    # names first; the columns only for files whose name says nothing, and topics not found
    unnamed = []
    for p, names in headers.items():
        rel = _by_name(p)
        if rel is None:
            unnamed.append(p)
        elif f"/mavros/{rel}" in found:
            flight.warn(
                f"{p.name} and {found[f'/mavros/{rel}'][0].name} both hold /mavros/"
                f"{rel}: the first read"
            )
        else:
            found[f"/mavros/{rel}"] = (p, names)
    ignored = []
    for p in unnamed:
        rel = _by_columns(p, headers[p])
        if rel is None or f"/mavros/{rel}" in found:
            ignored.append(p.name)
            continue
        found[f"/mavros/{rel}"] = (p, headers[p])
        flight.warn(
            f"{p.name}: its name names no mavros topic; read as /mavros/{rel} (its message type)"
        )
    parsed: dict[str, TopicData] = {}
    available: dict[str, tuple[str, int]] = {}
    for k, (topic, (p, names)) in enumerate(found.items()):
        got = _read_file(p, topic[len("/mavros/") :], names, flight)
        if progress is not None:
            progress(0.9 * (k + 1) / len(found))
        if got is None:
            continue
        mtype, td = got
        parsed[topic] = td
        available[topic] = (mtype, len(td.stamp))
    if ignored:
        flight.meta.info["files_not_read"] = ignored
    if not available:
        listing = {f"{n} (file)": ("?", 0) for n in ignored}
        raise LogError(path, no_topic_problem(listing))
    chosen = match_topics(available, flight)
    data = {role: parsed[topic] for role, (topic, _t) in chosen.items()}
    build(path, flight, data, available, "rostopic echo -p CSV export")
    flight.meta.info["ros"]["files"] = {t: found[t][0].name for t in parsed}
    if path.is_dir():
        flight.meta.source_sha256 = sha256_folder(path)
    if progress is not None:
        progress(1.0)
    return flight
