"""ROS recordings of mavros topics: ROS 1 ``.bag``, ROS 2 ``.db3`` / ``.mcap`` or bag folder.

Read with the pure-Python `rosbags <https://gitlab.com/ternaris/rosbags>`_ package, an optional
dependency (``pip install 'windcli[ros]'``). The same topic mapping, frame conversions and clock
serve the ``rostopic echo -p`` CSV exports (:mod:`windcli.io.rostopic_csv`).

Topics and the streams they become
----------------------------------
A topic is found under any namespace (``/mavros/imu/data`` or ``/uav1/mavros/imu/data``); the
message type must be the one listed (ROS 1 and ROS 2 spellings alike).

==========================================  ===============================  ====================
topic (message type)                        stream: columns                  conversion
==========================================  ===============================  ====================
``imu/data_raw`` (sensor_msgs/Imu)          ``imu``: gyro_x/y/z,             FLU -> FRD
                                            accel_x/y/z (specific force)
``imu/data`` (sensor_msgs/Imu)              ``attitude``: roll, pitch, yaw,  base_link(FLU)->ENU
                                            qw..qz, roll/pitch/yaw_rate      -> FRD->NED
``imu/mag`` (sensor_msgs/MagneticField)     ``mag``: mag_x/y/z (gauss)       FLU -> FRD, T -> G
``global_position/raw/fix`` or, when        ``gps``: lat, lon, alt, pos_n/   (alt: see below)
absent, ``global_position/global``          e/d, nav_status, h_acc, v_acc
(sensor_msgs/NavSatFix)
``global_position/raw/gps_vel``             ``gps``: vel_n, vel_e, vel_d,    ENU -> NED
(geometry_msgs/TwistStamped)                ground_speed, course
``local_position/velocity_local`` or        ``position``: vel_n/e/d (the     ENU -> NED
``local_position/velocity`` (TwistStamped)  autopilot's fused velocity)
``nav_info/airspeed``                       ``airspeed``: airspeed           -
(mavros_msgs/NavDataPair, CMU ALFA)         (``measured``), airspeed_cmd
``vfr_hud`` (mavros_msgs/VFR_HUD)           ``airspeed`` (``vfr_hud`` when   heading deg -> rad
                                            nav_info/airspeed exists):
                                            airspeed, ground_speed,
                                            heading, throttle, alt, climb
``wind_estimation``                         ``wind_onboard``: wind_n/e/d,    ENU -> NED
(geometry_msgs/TwistWithCovarianceStamped)  var_horiz, var_vert
``battery`` (sensor_msgs/BatteryState)      ``battery``: voltage, current,   current sign, see
                                            remaining (%)                    below
``rc/out`` (mavros_msgs/RCOut)              ``motors``: pwm_<ch> (us),       -
                                            cmd_<ch> (0..1)
==========================================  ===============================  ====================

Frames (mavros follows REP 103/105; windcli uses NED and FRD)
-------------------------------------------------------------
* World-frame vectors (velocities, wind) are ENU: ``(n, e, d) = (y, x, -z)``. A ``frame_id``
  ending in ``ned`` (mavros's ``map_ned``, ``odom_ned``) is taken as NED already.
* Body-frame vectors (gyro, accelerometer, magnetometer, body rates) are FLU in ``base_link``:
  FRD is ``(x, -y, -z)``. A ``frame_id`` ending in ``frd`` or equal to ``aircraft`` is taken
  as FRD already.
* The ``imu/data`` orientation rotates base_link (FLU) to ENU. The FRD -> NED attitude is
  ``q_NED<-FRD = q_NED<-ENU * q_ENU<-FLU * q_FLU<-FRD`` with ``q_NED<-ENU = (0, 1/sqrt2, 1/sqrt2,
  0)`` (a half turn about the north-east diagonal) and ``q_FLU<-FRD = (0, 1, 0, 0)`` (a half turn
  about x); roll, pitch, yaw are its ZYX Euler angles, so the identity quaternion (base_link
  facing east, level) is yaw = +90 deg; of q and -q the one with qw >= 0 is kept. An
  ``imu/data`` whose ``frame_id`` says FRD is taken as FRD -> NED already. Rows whose
  orientation covariance[0] is -1 (REP 145: "no orientation") or whose quaternion is not of
  unit norm are dropped. ``roll_rate``... are the message's angular velocity (the autopilot's
  ATTITUDE rates), FLU -> FRD.
* Wind (``wind_estimation``) is the velocity of the air mass (blowing TO), ENU: mavros turns
  ArduPilot's WIND direction FROM into a direction TO, and PX4's WIND_COV (NED) into ENU.
  Mavros before the wind_estimation plugin (2018) published a ``TwistStamped`` on this topic
  from ArduPilot's WIND without the half turn, i.e. pointing where the wind comes FROM, with
  ``z`` = speed_z positive down: that variant is read with ``(n, e, d) = (-y, -x, z)`` and a
  warning.

Units and quirks of mavros
--------------------------
* ``MagneticField`` is in tesla (gauss = 1e4 T). Mavros scales the milligauss of ArduPilot's
  RAW_IMU / SCALED_IMU by 1000 ("MILLIT_TO_TESLA"), not 1e-7: a median field above 1e3 "T" is
  taken as that scaling (gauss = value * 1e-6), with a warning.
* ``NavSatFix.altitude`` from mavros is the height above the WGS-84 ellipsoid (it adds the
  geoid height to the autopilot's MSL altitude). Positions with ``status.status`` = -1 (no fix)
  or at 0/0 become NaN. ``nav_status`` is that status (-1 none, 0 fix, 1 SBAS, 2 GBAS), not a
  fix type, so there is no ``fix`` column. ``h_acc``/``v_acc`` are the square roots of the mean
  horizontal and of the vertical position variance, when the covariance type is not UNKNOWN.
* ``gps_vel`` comes from GPS_RAW_INT, which has no vertical speed: mavros writes ``z = 0``.
  When ``z`` is exactly 0 in every message, ``vel_d`` is left out (with a warning; the
  autopilot's vertical velocity is in ``position``). The velocity is taken at the gps rows'
  time stamps (mavros stamps ``raw/fix`` and ``gps_vel`` alike), else interpolated between
  samples at most 1 s apart.
* ``sensor_msgs/BatteryState.current`` is negative while discharging (mavros writes
  ``-current``); windcli's ``current`` is positive while discharging, so the sign is turned.
  The old ``mavros_msgs/BatteryStatus`` carries the autopilot's sign and is read unchanged.
* ``VFR_HUD.throttle`` is 0..1 (mavros divides the MAVLink percentage by 100). Its airspeed is
  the autopilot's, which without an airspeed sensor is its own estimate.
* RCOut carries no PWM range: ``cmd_i`` assumes 1000..2000 us (with a warning).

Clock
-----
``t`` is the header stamp (ROS time) minus the earliest stamp used, in seconds;
``meta.utc_epoch`` is that earliest stamp when it is a plausible Unix time (simulation time is
not). A message with a zero stamp takes its recording time; a topic whose stamps are more than
60 s away from the recording clock (stamped on another clock, e.g. the autopilot's boot time)
is placed by its recording times, with a warning.

Damage
------
rosbags reads only complete recordings: a ROS 1 bag cut off before its index was written, a
truncated database or MCAP file, or an undecodable message stops the read with one
:class:`~windcli.errors.LogError` line (``rosbag reindex`` repairs a cut-off ROS 1 bag).
"""

from __future__ import annotations

import hashlib
import math
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight, clean_time
from windcli.geometry import geodetic_to_ned, quat_to_euler
from windcli.io.motors import add_motors

NAME = "rosbag"
DESCRIPTION = "ROS 1 .bag or ROS 2 .db3 / .mcap / bag folder of mavros topics (needs windcli[ros])"

INSTALL_HINT = "reading ROS recordings needs the rosbags package: pip install 'windcli[ros]'"

ROS1_MAGIC = b"#ROSBAG V"
SQLITE_MAGIC = b"SQLite format 3\x00"
MCAP_MAGIC = b"\x89MCAP0\r\n"

_UNIX_NS_MIN = 946684800 * 10**9  # 2000-01-01
_UNIX_NS_MAX = 4102444800 * 10**9  # 2100-01-01
_OTHER_CLOCK_NS = 60 * 10**9  # stamps this far from the recording clock: another clock
_MAX_GAP_NS = 10**9  # interpolate gps velocity between samples at most this far apart
_PROGRESS_EVERY = 4096  # messages

# mavros_msgs definitions, for ROS 2 bags that carry none (rosbag2 before Iron)
MAVROS_MSGS = {
    "mavros_msgs/msg/VFR_HUD": (
        "std_msgs/Header header\nfloat32 airspeed\nfloat32 groundspeed\nint16 heading\n"
        "float32 throttle\nfloat32 altitude\nfloat32 climb\n"
    ),
    "mavros_msgs/msg/RCOut": "std_msgs/Header header\nuint16[] channels\n",
}


# ------------------------------------------------------------------------------ the mapping
def _v3(prefix: str, out: str = "") -> dict[str, str]:
    return {f"{out}{a}": f"{prefix}.{a}" for a in "xyz"}


_NAVSAT = {
    "sensor_msgs/NavSatFix": {
        "lat": "latitude",
        "lon": "longitude",
        "alt": "altitude",
        "status": "status.status",
        "cov_e": "position_covariance[0]",
        "cov_n": "position_covariance[4]",
        "cov_u": "position_covariance[8]",
        "cov_type": "position_covariance_type",
    }
}
_TWIST = {"geometry_msgs/TwistStamped": _v3("twist.linear")}


@dataclass(frozen=True)
class Spec:
    """One kind of mavros topic: where it is, which message types, which fields are read.

    ``variants`` maps a message type (ROS 1 spelling) to ``{column: field path}``; a path is
    dotted (``twist.linear.x``), may end in ``[k]`` (one array element) or ``[]`` (the whole
    array, e.g. RCOut channels).
    """

    role: str
    topics: tuple[str, ...]  # under the mavros namespace, in order of preference
    variants: dict[str, dict[str, str]]
    aliases: tuple[str, ...] = ()  # extra file-name endings (CSV exports)


SPECS: tuple[Spec, ...] = (
    Spec(
        "imu_raw",
        ("imu/data_raw",),
        {"sensor_msgs/Imu": {**_v3("angular_velocity", "g"), **_v3("linear_acceleration", "a")}},
    ),
    Spec(
        "imu",
        ("imu/data",),
        {
            "sensor_msgs/Imu": {
                "qw": "orientation.w",
                **_v3("orientation", "q"),
                "ocov0": "orientation_covariance[0]",
                **_v3("angular_velocity", "w"),
            }
        },
    ),
    Spec("mag", ("imu/mag",), {"sensor_msgs/MagneticField": _v3("magnetic_field")}),
    Spec("fix_raw", ("global_position/raw/fix",), _NAVSAT, aliases=("raw_fix",)),
    Spec("fix", ("global_position/global",), _NAVSAT),
    Spec("gps_vel", ("global_position/raw/gps_vel",), _TWIST, aliases=("gps_vel",)),
    Spec("local_vel", ("local_position/velocity_local", "local_position/velocity"), _TWIST),
    Spec(
        "nav_airspeed",
        ("nav_info/airspeed",),
        {"mavros_msgs/NavDataPair": {"measured": "measured", "commanded": "commanded"}},
    ),
    Spec(
        "vfr_hud",
        ("vfr_hud",),
        {
            "mavros_msgs/VFR_HUD": {
                k: k
                for k in ("airspeed", "groundspeed", "heading", "throttle", "altitude", "climb")
            }
        },
    ),
    Spec(
        "wind",
        ("wind_estimation",),
        {
            "geometry_msgs/TwistWithCovarianceStamped": {
                **_v3("twist.twist.linear"),
                "var_h": "twist.covariance[0]",
                "var_v": "twist.covariance[14]",
            },
            "geometry_msgs/TwistStamped": _v3("twist.linear"),
        },
    ),
    Spec(
        "battery",
        ("battery",),
        {
            "sensor_msgs/BatteryState": {
                "voltage": "voltage",
                "current": "current",
                "fraction": "percentage",
            },
            "mavros_msgs/BatteryStatus": {
                "voltage": "voltage",
                "current": "current",
                "fraction": "remaining",
            },
        },
    ),
    Spec("rc_out", ("rc/out",), {"mavros_msgs/RCOut": {"channels": "channels[]"}}),
)
SPEC_BY_ROLE = {s.role: s for s in SPECS}

#: topics whose absence is reported (the streams the wind filters use)
CORE = (
    ("imu_raw", "imu/data_raw", "imu"),
    ("imu", "imu/data", "attitude"),
    ("mag", "imu/mag", "mag"),
    ("fix", "global_position/global", "gps"),
    ("gps_vel", "global_position/raw/gps_vel", "gps velocity"),
    ("battery", "battery", "battery"),
    ("rc_out", "rc/out", "motors"),
)


def ros1_type(msgtype: str) -> str:
    """``sensor_msgs/msg/Imu`` (ROS 2, rosbags) -> ``sensor_msgs/Imu``."""
    return msgtype.replace("/msg/", "/")


def _under_mavros(topic: str, rel: str) -> bool:
    t = topic.strip("/")
    return t == f"mavros/{rel}" or t.endswith(f"/mavros/{rel}")


@dataclass
class TopicData:
    """The fields read from one topic, one row per message.

    ``stamp`` and ``record`` are int64 nanoseconds: the header stamp (0 where a message had
    none) and the recording time; ``cols`` holds float64 columns (2-D for ``[]`` paths).
    """

    topic: str
    msgtype: str
    stamp: np.ndarray
    record: np.ndarray
    cols: dict[str, np.ndarray]
    frame_id: str = ""


def match_topics(
    available: dict[str, tuple[str, int]], flight: Flight
) -> dict[str, tuple[str, str]]:
    """role -> (topic, ROS 1 type) for the known topics among ``available`` (name -> (type,
    message count)); wrong types and extra namespaces are reported as warnings."""
    chosen: dict[str, tuple[str, str]] = {}
    for spec in SPECS:
        for rel in spec.topics:
            cands = [t for t in available if _under_mavros(t, rel)]
            good = [t for t in cands if ros1_type(available[t][0]) in spec.variants]
            for t in cands:
                if t not in good:
                    flight.warn(
                        f"{t} is a {available[t][0]}, not {' or '.join(spec.variants)}: not read"
                    )
            if not good:
                continue
            good.sort(key=lambda t: (t.strip("/") != f"mavros/{rel}", -available[t][1], t))
            if len(good) > 1:
                flight.warn(f"several {rel} topics: {good[0]} read, {', '.join(good[1:])} not")
            chosen[spec.role] = (good[0], ros1_type(available[good[0]][0]))
            break
    return chosen


# ------------------------------------------------------------------------------ detection
def _is_bag_folder(path: Path) -> bool:
    meta = path / "metadata.yaml"
    try:
        return meta.is_file() and b"rosbag2_bagfile_information" in meta.read_bytes()[:4096]
    except OSError:
        return False


def _kind(path: Path, head: bytes) -> str | None:
    """``ros1``, ``db3``, ``mcap``, ``folder`` or None."""
    if path.is_dir():
        return "folder" if _is_bag_folder(path) else None
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC) and b"messages" in head and b"topics" in head:
        return "db3"
    return None


def detect(path: Path, head: bytes) -> int:
    """100 for a ROS 1 bag or a ROS 2 bag folder (``metadata.yaml``), 95 for a ROS 2 MCAP file,
    90 for a rosbag2 sqlite3 database (tables ``topics`` and ``messages``), else 0."""
    try:
        kind = _kind(Path(path), head)
        if kind == "mcap":
            return 95 if b"ros2" in head[:64] else 60
        return {"ros1": 100, "folder": 100, "db3": 90}.get(kind or "", 0)
    except Exception:  # detect must never raise
        return 0


# ------------------------------------------------------------------------------ reading
def read(path, *, progress: Callable[[float], None] | None = None) -> Flight:
    """Read a ROS 1 or ROS 2 recording of mavros topics.

    Parameters
    ----------
    path
        A ROS 1 ``.bag``, a ROS 2 ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder (with its
        ``metadata.yaml``). The content decides, not the name.
    progress
        None or a callable receiving the fraction read (0..1).

    Returns
    -------
    Flight
        The streams of the module docstring that the recording has; ``meta.info["ros"]``
        lists every topic with its type and message count, and which were read.

    Raises
    ------
    LogError
        rosbags is not installed; not a ROS recording; damaged or cut off; no known topic.
    """
    path = Path(path)
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise LogError(path, INSTALL_HINT) from None
    head = b""
    if path.is_file():
        try:
            with open(path, "rb") as f:
                head = f.read(4096)
        except OSError as e:
            raise LogError(path, f"cannot be read: {e.strerror or e}") from None
    kind = _kind(path, head)
    if kind is None:
        raise LogError(
            path,
            "is not a ROS recording (no ROS 1 bag header, rosbag2 sqlite3 tables, MCAP magic "
            "or rosbag2 metadata.yaml)",
        )
    if kind == "ros1" and not head.startswith(b"#ROSBAG V2.0"):
        version = head[len(ROS1_MAGIC) : head.find(b"\n")].decode("ascii", "replace")
        raise LogError(path, f"is a ROS 1 bag of version {version}; only 2.0 can be read")
    flight = Flight()
    with tempfile.TemporaryDirectory(prefix="windcli-ros-") as tmp:
        src = _named_for_rosbags(path, kind, Path(tmp))
        try:
            reader = AnyReader([src], default_typestore=_default_typestore(kind))
        except Exception as e:
            raise LogError(path, _problem(e, "cannot be opened")) from None
        try:
            reader.open()
        except Exception as e:
            raise LogError(path, _problem(e, "cannot be opened")) from None
        try:
            data, available = _extract(path, reader, flight, progress)
        finally:
            try:
                reader.close()
            except Exception:
                pass
    label = {
        "ros1": "ROS 1 bag",
        "db3": "ROS 2 bag (sqlite3)",
        "mcap": "ROS 2 bag (MCAP)",
        "folder": "ROS 2 bag folder",
    }[kind]
    build(path, flight, data, available, label)
    if path.is_dir():
        flight.meta.source_sha256 = sha256_folder(path)
    if progress is not None:
        progress(1.0)
    return flight


def _problem(e: Exception, what: str) -> str:
    text = " ".join(str(e).split()) or type(e).__name__  # one line, whatever rosbags says
    if len(text) > 300:
        text = text[:297] + "..."
    if "not indexed" in text:
        return (
            "is a ROS 1 bag without its index: the recording was cut off before rosbag "
            "finished it (repair a copy with 'rosbag reindex', then read that)"
        )
    if "index looks damaged" in text:
        return (
            f"is a ROS 1 bag whose index is damaged or cut off ({text}); 'rosbag reindex' "
            "on a copy may repair it"
        )
    return f"{what}: damaged, cut off or not a ROS recording ({type(e).__name__}: {text})"


def _named_for_rosbags(path: Path, kind: str, tmp: Path) -> Path:
    """rosbags chooses the format by the name (.bag, .db3, .mcap or a folder): give it a
    symbolic link with the right name when the file's own name says otherwise."""
    want = {"ros1": ".bag", "db3": ".db3", "mcap": ".mcap", "folder": ""}[kind]
    if path.suffix == want or (kind == "folder" and path.suffix != ".bag"):
        return path
    link = tmp / f"recording{want}"
    try:
        link.symlink_to(path.resolve(), target_is_directory=path.is_dir())
    except OSError:
        raise LogError(
            path, f"rosbags reads this recording only when its name ends in '{want or '/'}'"
        ) from None
    return link


_TYPESTORE = None


def _default_typestore(kind: str):
    """ROS 2 Humble's types plus mavros_msgs, for ROS 2 bags without message definitions
    (ROS 1 bags always carry theirs)."""
    global _TYPESTORE
    if kind == "ros1":
        return None
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        types = {}
        for name, text in MAVROS_MSGS.items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def _getter(p: str) -> Callable:
    if p.endswith("[]"):
        g = attrgetter(p[:-2])
        return lambda m: np.asarray(g(m), dtype=np.float64).ravel()
    m = re.fullmatch(r"(.+)\[(\d+)\]", p)
    if m:
        g, k = attrgetter(m.group(1)), int(m.group(2))
        return lambda msg: g(msg)[k]
    return attrgetter(p)


def _extract(path: Path, reader, flight: Flight, progress):
    """Deserialize the known topics' messages into :class:`TopicData` columns."""
    topics = reader.topics
    available = {
        name: (info.msgtype or "?", int(info.msgcount or 0)) for name, info in topics.items()
    }
    chosen = match_topics(available, flight)
    if not chosen:
        raise LogError(path, no_topic_problem(available))
    conns, plan = [], {}
    for role, (topic, rtype) in chosen.items():
        variant = SPEC_BY_ROLE[role].variants[rtype]
        getters = {c: _getter(p) for c, p in variant.items()}
        for c in topics[topic].connections:
            conns.append(c)
            plan[c.id] = (role, getters)
    rows: dict[str, dict] = {
        role: {"stamp": [], "record": [], "cols": {c: [] for c in SPEC_BY_ROLE[role].variants[t]}}
        for role, (_topic, t) in chosen.items()
    }
    frames: dict[str, str] = {}
    start, end = reader.start_time, reader.end_time
    n = bad = 0
    first_error = ""
    try:
        for conn, ts, raw in reader.messages(connections=conns):
            role, getters = plan[conn.id]
            n += 1
            if progress is not None and n % _PROGRESS_EVERY == 0 and end > start:
                progress(0.9 * min(max((ts - start) / (end - start), 0.0), 1.0))
            try:
                msg = reader.deserialize(raw, conn.msgtype)
                vals = {c: g(msg) for c, g in getters.items()}
                header = getattr(msg, "header", None)
                stamp = 0
                if header is not None:
                    stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
                    if role not in frames:
                        frames[role] = str(header.frame_id)
            except Exception as e:
                bad += 1
                first_error = (
                    first_error or " ".join(f"{conn.topic}: {type(e).__name__}: {e}".split())[:300]
                )
                continue
            r = rows[role]
            r["stamp"].append(stamp)
            r["record"].append(int(ts))
            for c, v in vals.items():
                r["cols"][c].append(v)
    except LogError:
        raise
    except Exception as e:
        raise LogError(
            path, _problem(e, f"could not be read past message {n}") + _where(reader, n)
        ) from None
    if bad:
        flight.meta.skipped_records += bad
        if bad > n // 2:
            raise LogError(path, f"{bad} of {n} messages could not be decoded ({first_error})")
        flight.warn(f"{bad} message(s) could not be decoded and were skipped ({first_error})")
    data = {}
    for role, (topic, rtype) in chosen.items():
        r = rows[role]
        if not r["stamp"]:
            continue
        cols = {}
        for c, vals in r["cols"].items():
            if SPEC_BY_ROLE[role].variants[rtype][c].endswith("[]"):
                cols[c] = _pad(vals)
            else:
                cols[c] = np.asarray(vals, dtype=np.float64)
        data[role] = TopicData(
            topic,
            rtype,
            np.asarray(r["stamp"], dtype=np.int64),
            np.asarray(r["record"], dtype=np.int64),
            cols,
            frames.get(role, ""),
        )
    return data, available


def _where(reader, n: int) -> str:
    try:
        return f" ({n} messages of {reader.message_count} read)"
    except Exception:
        return ""


def _pad(rows: list[np.ndarray]) -> np.ndarray:
    """Variable-length arrays -> (n, longest) float64, padded with 0 (RCOut: no pulse)."""
    k = max((len(r) for r in rows), default=0)
    out = np.zeros((len(rows), k), dtype=np.float64)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def no_topic_problem(available: dict[str, tuple[str, int]]) -> str:
    have = ", ".join(sorted(available)[:12]) or "none"
    if len(available) > 12:
        have += f", ... ({len(available)} in all)"
    known = ", ".join(f"/mavros/{s.topics[0]}" for s in SPECS)
    return f"holds none of the mavros topics windcli reads ({known}); its topics: {have}"


def sha256_folder(path: Path) -> str:
    """SHA-256 over a folder's files (relative names and bytes, sorted by name)."""
    h = hashlib.sha256()
    for p in sorted(x for x in Path(path).rglob("*") if x.is_file()):
        h.update(str(p.relative_to(path)).encode() + b"\0")
        with open(p, "rb") as f:
            for block in iter(lambda f=f: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


# ------------------------------------------------------------------------------ frames
#: q_NED<-ENU (a half turn about the north-east diagonal) and q_FLU<-FRD (a half turn about x)
Q_NED_ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product of quaternions (w, x, y, z), broadcast over leading axes."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def enu_flu_to_ned_frd(q_enu_flu) -> np.ndarray:
    """mavros orientation (base_link FLU -> ENU, w first) -> windcli's FRD -> NED quaternion."""
    return quat_mul(quat_mul(Q_NED_ENU, q_enu_flu), Q_FLU_FRD)


def _body_is_frd(frame_id: str) -> bool:
    f = frame_id.strip().lower()
    return f == "aircraft" or f.endswith("frd")


def _world_is_ned(frame_id: str) -> bool:
    return frame_id.strip().lower().endswith("ned")


def body_to_frd(x, y, z, frame_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A body vector in FLU (base_link) -> FRD: (x, -y, -z); unchanged when already FRD."""
    if _body_is_frd(frame_id):
        return x, y, z
    return x, -y, -z


def world_to_ned(x, y, z, frame_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A world vector in ENU -> NED: (n, e, d) = (y, x, -z); unchanged when already NED."""
    if _world_is_ned(frame_id):
        return x, y, z
    return y, x, -z


def _body_note(frame_id: str) -> str:
    if _body_is_frd(frame_id):
        return f"FRD as recorded (frame_id {frame_id!r})"
    return f"converted from FLU (frame_id {frame_id!r}) to FRD"


def _world_note(frame_id: str) -> str:
    if _world_is_ned(frame_id):
        return f"NED as recorded (frame_id {frame_id!r})"
    return f"converted from ENU (frame_id {frame_id!r}) to NED"


# ------------------------------------------------------------------------------ building
@dataclass
class _Clock:
    t0: int
    times: dict[str, np.ndarray] = field(default_factory=dict)

    def t(self, role: str) -> np.ndarray:
        return (self.times[role] - self.t0).astype(np.float64) * 1e-9


def _clock(flight: Flight, data: dict[str, TopicData]) -> _Clock:
    times = {}
    for role, td in data.items():
        s = td.stamp.copy()
        missing = s <= 0
        s[missing] = td.record[missing]
        if missing.all():
            flight.warn(f"{td.topic}: no header stamps; the recording time is used")
        elif ((td.record > 0) & ~missing).any():
            both = (td.record > 0) & ~missing
            off = np.median((s - td.record)[both])
            if abs(off) > _OTHER_CLOCK_NS:
                flight.warn(
                    f"{td.topic}: header stamps are {off * 1e-9:+.0f} s from the recording "
                    "clock (stamped on another clock); the recording time is used"
                )
                s = td.record.copy()
        times[role] = s
    t0 = min(int(v.min()) for v in times.values())
    if _UNIX_NS_MIN <= t0 < _UNIX_NS_MAX:
        flight.meta.utc_epoch = t0 * 1e-9
    return _Clock(t0, times)


def build(
    path: Path,
    flight: Flight,
    data: dict[str, TopicData],
    available: dict[str, tuple[str, int]],
    label: str,
) -> Flight:
    """The streams of the module docstring from the topics' columns (shared with the CSV
    reader); raises LogError when none can be made."""
    if not data:
        raise LogError(path, "has the mavros topics windcli reads but no message on them")
    clk = _clock(flight, data)
    b = _Builder(flight, data, clk)
    for step in (b.imu, b.attitude, b.mag, b.gps, b.position, b.airspeed, b.wind, b.battery):
        step()
    b.motors()
    missing = [
        f"/mavros/{rel} ({what})"
        for role, rel, what in CORE
        if role not in data and not (role == "fix" and "fix_raw" in data)
    ]
    if missing:
        flight.warn(
            "topics not in the recording, so their streams are absent: " + ", ".join(missing)
        )
    read_topics = {td.topic for td in data.values()}
    flight.meta.info["ros"] = {
        "recording": label,
        "topics": {k: {"type": v[0], "messages": v[1]} for k, v in sorted(available.items())},
        "read": {role: td.topic for role, td in data.items()},
        "clock": "header stamps (ROS time), t = 0 at the earliest",
    }
    not_read = sorted(set(available) - read_topics)
    if not_read:
        flight.meta.info["not_read"] = not_read
    if not flight.streams:
        raise LogError(path, "has mavros topics but no usable sample on them")
    return flight


class _Builder:
    def __init__(self, flight: Flight, data: dict[str, TopicData], clk: _Clock):
        self.flight, self.data, self.clk = flight, data, clk

    def add(self, name: str, role: str, cols: dict, units=None, attrs=None, t=None) -> None:
        td = self.data[role]
        a = {"source": td.topic, "type": td.msgtype, "instance": 0, "primary": True}
        a.update(attrs or {})
        t = self.clk.t(role) if t is None else t
        self.flight.add_columns(
            name, {"t": t, **cols}, units, a, why="repeated or late header stamps"
        )

    def imu(self) -> None:
        td = self.data.get("imu_raw")
        if td is None:
            return
        c, fr = td.cols, td.frame_id
        gx, gy, gz = body_to_frd(c["gx"], c["gy"], c["gz"], fr)
        ax, ay, az = body_to_frd(c["ax"], c["ay"], c["az"], fr)
        cols = {"gyro_x": gx, "gyro_y": gy, "gyro_z": gz, "accel_x": ax, "accel_y": ay}
        cols["accel_z"] = az
        self.add("imu", "imu_raw", cols, attrs={"frame": _body_note(fr)})

    def attitude(self) -> None:
        td = self.data.get("imu")
        if td is None:
            return
        c, fr = td.cols, td.frame_id
        q = np.stack([c["qw"], c["qx"], c["qy"], c["qz"]], axis=-1)
        with np.errstate(invalid="ignore"):
            norm = np.linalg.norm(q, axis=-1)
            ok = np.isfinite(norm) & (np.abs(norm - 1.0) < 0.01) & (c["ocov0"] != -1.0)
        if not ok.any():
            self.flight.warn(f"{td.topic}: no valid orientation (all unknown or not unit)")
            return
        if not ok.all():
            self.flight.warn(
                f"{td.topic}: {int((~ok).sum())} row(s) without a valid orientation dropped"
            )
        q = q[ok] / norm[ok, None]
        if _body_is_frd(fr):
            qn = q
            note = f"FRD -> NED as recorded (frame_id {fr!r})"
        else:
            qn = enu_flu_to_ned_frd(q)
            note = "converted from base_link (FLU) -> ENU to FRD -> NED"
        qn = np.where(qn[:, :1] < 0, -qn, qn)
        roll, pitch, yaw = quat_to_euler(qn)
        wx, wy, wz = body_to_frd(c["wx"][ok], c["wy"][ok], c["wz"][ok], fr)
        cols = {"roll": roll, "pitch": pitch, "yaw": yaw}
        cols.update(roll_rate=wx, pitch_rate=wy, yaw_rate=wz)
        cols.update({n: qn[:, i] for i, n in enumerate(("qw", "qx", "qy", "qz"))})
        attrs = {
            "frame": note,
            "estimate": "the autopilot's attitude (ATTITUDE / ATTITUDE_QUATERNION)",
        }
        self.add("attitude", "imu", cols, None, attrs, t=self.clk.t("imu")[ok])

    def mag(self) -> None:
        td = self.data.get("mag")
        if td is None:
            return
        c, fr = td.cols, td.frame_id
        x, y, z = body_to_frd(c["x"], c["y"], c["z"], fr)
        with np.errstate(invalid="ignore"):
            mags = np.sqrt(x**2 + y**2 + z**2)
        med = float(np.nanmedian(mags)) if np.isfinite(mags).any() else math.nan
        scale, attrs = 1e4, {"frame": _body_note(fr), "units_in_message": "T"}
        if med > 1e3:
            scale = 1e-6
            attrs["units_in_message"] = "mavros MILLIT_TO_TESLA: milligauss * 1000"
            self.flight.warn(
                f"{td.topic}: field of {med:.3g} 'T' is mavros's scaling of ArduPilot's "
                "milligauss by 1000; read as gauss = value * 1e-6"
            )
        elif med > 1e-2:
            self.flight.warn(
                f"{td.topic}: a field of {med:.3g} T is not the Earth's; its units are unknown "
                "(read as tesla)"
            )
        cols = {"mag_x": x * scale, "mag_y": y * scale, "mag_z": z * scale}
        self.add("mag", "mag", cols, attrs=attrs)

    def gps(self) -> None:
        role = "fix_raw" if "fix_raw" in self.data else "fix"
        td = self.data.get(role)
        vel = self.data.get("gps_vel")
        if td is None:
            if vel is not None:
                self.flight.warn(
                    f"{vel.topic}: a GPS velocity without a position topic (global_position/"
                    "global or raw/fix) makes no gps stream"
                )
            return
        c = td.cols
        lat, lon, alt = c["lat"], c["lon"], c["alt"]
        with np.errstate(invalid="ignore"):
            good = np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0))
            good &= (np.abs(lat) <= 90) & (np.abs(lon) <= 180) & (c["status"] >= 0)
        nan = np.full(len(lat), np.nan)
        lat, lon = np.where(good, lat, np.nan), np.where(good, lon, np.nan)
        alt = np.where(good & np.isfinite(alt), alt, np.nan)
        cols = {"lat": lat, "lon": lon, "alt": alt}
        ok = np.flatnonzero(np.isfinite(lat) & np.isfinite(alt))
        meta = self.flight.meta
        if len(ok) and meta.origin is None:
            i = ok[0]
            meta.origin = {"lat": float(lat[i]), "lon": float(lon[i]), "alt": float(alt[i])}
        if meta.origin is not None:
            o = meta.origin
            pn, pe, pd = nan.copy(), nan.copy(), nan.copy()
            if len(ok):
                pn[ok], pe[ok], pd[ok] = geodetic_to_ned(
                    lat[ok], lon[ok], alt[ok], o["lat"], o["lon"], o["alt"]
                )
            cols.update(pos_n=pn, pos_e=pe, pos_d=pd)
        # a status the export could not read stays missing (NaN), not int64's minimum
        cols["nav_status"] = np.asarray(c["status"], np.float64)
        units = {"nav_status": "1"}
        known = c["cov_type"] > 0
        if known.any():
            with np.errstate(invalid="ignore"):
                h = 0.5 * (c["cov_e"] + c["cov_n"])
                cols["h_acc"] = np.where(known & (h >= 0), np.sqrt(np.abs(h)), np.nan)
                cols["v_acc"] = np.where(
                    known & (c["cov_u"] >= 0), np.sqrt(np.abs(c["cov_u"])), np.nan
                )
        attrs = {
            "alt": "WGS-84 ellipsoid (mavros adds the geoid height to the autopilot's MSL "
            "altitude)",
            "position": "the receiver's (GPS_RAW_INT)"
            if role == "fix_raw"
            else "the autopilot's fused position (GLOBAL_POSITION_INT)",
        }
        if vel is not None:
            cols.update(self._gps_velocity(role, vel, attrs))
        self.add("gps", role, cols, units, attrs)

    def _gps_velocity(self, role: str, vel: TopicData, attrs: dict) -> dict:
        fr = vel.frame_id
        n, e, d = world_to_ned(vel.cols["x"], vel.cols["y"], vel.cols["z"], fr)
        ts = self.clk.times["gps_vel"]
        kept, _ = clean_time({"t": ts, "i": np.arange(len(ts))})
        idx = kept["i"]
        tq = self.clk.times[role]
        out = dict(
            zip(
                ("vel_n", "vel_e", "vel_d"),
                _on_rows(ts[idx], [n[idx], e[idx], d[idx]], tq),
                strict=True,
            )
        )
        z = vel.cols["z"]
        if len(z) and np.all(z[np.isfinite(z)] == 0):
            del out["vel_d"]
            self.flight.warn(
                f"{vel.topic}: z is 0 in every message (GPS_RAW_INT has no vertical speed), "
                "so gps has no vel_d; the autopilot's vertical velocity is in position"
            )
        with np.errstate(invalid="ignore"):
            out["ground_speed"] = np.hypot(out["vel_n"], out["vel_e"])
            out["course"] = np.mod(np.arctan2(out["vel_e"], out["vel_n"]), 2 * np.pi)
        attrs["velocity"] = f"{vel.topic}, {_world_note(fr)}"
        return out

    def position(self) -> None:
        td = self.data.get("local_vel")
        if td is None:
            return
        n, e, d = world_to_ned(td.cols["x"], td.cols["y"], td.cols["z"], td.frame_id)
        attrs = {
            "frame": _world_note(td.frame_id),
            "estimate": "the autopilot's fused velocity (LOCAL_POSITION_NED)",
        }
        self.add("position", "local_vel", {"vel_n": n, "vel_e": e, "vel_d": d}, None, attrs)

    def airspeed(self) -> None:
        nav, hud = self.data.get("nav_airspeed"), self.data.get("vfr_hud")
        if nav is not None:
            cols = {"airspeed": nav.cols["measured"], "airspeed_cmd": nav.cols["commanded"]}
            self.add(
                "airspeed",
                "nav_airspeed",
                cols,
                {"airspeed_cmd": "m/s"},
                {"note": "mavros_msgs/NavDataPair 'measured' (the autopilot's airspeed)"},
            )
        if hud is not None:
            c = hud.cols
            cols = {
                "airspeed": c["airspeed"],
                "ground_speed": c["groundspeed"],
                "heading": np.radians(c["heading"]),
                "throttle": c["throttle"],
                "alt": c["altitude"],
                "climb": c["climb"],
            }
            attrs = {
                "alt": "VFR_HUD altitude (MSL per MAVLink)",
                "note": "the autopilot's airspeed: without an airspeed sensor, its own estimate",
            }
            name = "vfr_hud" if nav is not None else "airspeed"
            self.add(name, "vfr_hud", cols, {"heading": "rad", "climb": "m/s"}, attrs)

    def wind(self) -> None:
        td = self.data.get("wind")
        if td is None:
            return
        c = td.cols
        attrs = {"wind": "velocity of the air mass (blowing TO)"}
        units = {}
        if td.msgtype == "geometry_msgs/TwistStamped":
            n, e, d = -c["y"], -c["x"], c["z"]
            attrs["frame"] = "old mavros (vfr_hud plugin): ENU, pointing FROM, z positive down"
            self.flight.warn(
                f"{td.topic} is a TwistStamped (mavros before 2018): its vector points where "
                "the wind comes FROM and was turned round"
            )
            cols = {"wind_n": n, "wind_e": e, "wind_d": d}
        else:
            n, e, d = world_to_ned(c["x"], c["y"], c["z"], td.frame_id)
            attrs["frame"] = _world_note(td.frame_id)
            cols = {"wind_n": n, "wind_e": e, "wind_d": d}
            for src, dst in (("var_h", "var_horiz"), ("var_v", "var_vert")):
                v = np.where(c[src] >= 0, c[src], np.nan)
                if np.any(v > 0):
                    cols[dst] = v
                    units[dst] = "m^2/s^2"
        self.add("wind_onboard", "wind", cols, units, attrs)

    def battery(self) -> None:
        td = self.data.get("battery")
        if td is None:
            return
        c = td.cols
        with np.errstate(invalid="ignore"):
            v = np.where(c["voltage"] > 0, c["voltage"], np.nan)
            if td.msgtype == "sensor_msgs/BatteryState":
                cur = -c["current"]  # REP: negative while discharging
                note = "sensor_msgs/BatteryState current negated (positive = discharging)"
            else:
                cur = c["current"]
                note = "mavros_msgs/BatteryStatus current as recorded"
            frac = c["fraction"]
            rem = np.where((frac >= 0) & (frac <= 1), frac * 100.0, np.nan)
        cols = {"voltage": v, "current": cur}
        units = {}
        if np.isfinite(rem).any():
            cols["remaining"] = rem
            units["remaining"] = "%"
        if not (np.isfinite(v).any() or np.isfinite(cur).any()):
            return
        self.add("battery", "battery", cols, units, {"current": note})

    def motors(self) -> None:
        td = self.data.get("rc_out")
        if td is None:
            return
        ch = td.cols["channels"]
        pwm = {i + 1: ch[:, i] for i in range(ch.shape[1])}
        attrs = {"instance": 0, "primary": True, "type": td.msgtype}
        add_motors(self.flight, self.clk.t("rc_out"), pwm, td.topic, "ardupilot", attrs)


def _on_rows(ts: np.ndarray, values: list[np.ndarray], tq: np.ndarray) -> list[np.ndarray]:
    """``values`` sampled at int64 ``ts`` (increasing), taken at ``tq``: the sample itself at an
    equal stamp, else linear between neighbours at most :data:`_MAX_GAP_NS` apart, else NaN."""
    n = len(ts)
    if n == 0:
        return [np.full(len(tq), np.nan) for _ in values]
    i = np.searchsorted(ts, tq)
    ic = np.clip(i, 0, n - 1)
    exact = ts[ic] == tq
    lo, hi = np.clip(i - 1, 0, n - 1), ic
    gap = (ts[hi] - ts[lo]).astype(np.float64)
    inside = (i > 0) & (i < n) & (gap > 0) & (gap <= _MAX_GAP_NS)
    w = np.where(inside, (tq - ts[lo]).astype(np.float64) / np.where(gap > 0, gap, 1.0), 0.0)
    out = []
    for v in values:
        v = np.asarray(v, dtype=np.float64)
        lin = v[lo] + w * (v[hi] - v[lo])
        out.append(np.where(exact, v[ic], np.where(inside, lin, np.nan)))
    return out
