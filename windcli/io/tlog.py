"""MAVLink telemetry logs (``.tlog``) as written by Mission Planner, QGroundControl and MAVProxy.

A tlog is a sequence of records ``<uint64 big-endian Unix microseconds><MAVLink v1 or v2 frame>``:
the stamp is the ground station's receive time. The records are framed here (with a
resynchronisation after damage, see :func:`_scan`) and each frame of a message windcli uses is
decoded and CRC-checked by pymavlink's MAVLink 2 ``all`` dialect, which also reads v1 frames and
the v2 extension fields.

Choices made here (see also the module constants):

* **Which messages.** Only the vehicle's: the system id whose HEARTBEAT says it is a vehicle (not
  a GCS, gimbal, ADS-B receiver or companion computer) and which sent the most messages, and of
  that system the component that sent the vehicle HEARTBEAT (the autopilot). Other systems are
  reported in a warning and ignored; ``read(..., system_id=N)`` reads another one.
* **One clock.** ``t`` is the vehicle's time since boot (``time_boot_ms`` of the messages that
  carry it, the *reference* messages). ``meta.utc_epoch`` is the 1st percentile over reference
  messages of ``receive stamp - vehicle time`` (receive latency only adds to it). Messages without
  vehicle time (SYS_STATUS, VFR_HUD, WIND, SIMSTATE...) take the vehicle time of the reference
  message received just before them plus the receive-time difference: a simulator (or a busy
  autopilot) lets the vehicle clock drift by seconds against the ground station's clock, so
  ``stamp - utc_epoch`` alone would misplace them. ``time_usec`` fields that ArduPilot fills with
  a 32-bit microsecond counter (RAW_IMU, SERVO_OUTPUT_RAW) are unwrapped after 71.6 minutes, and
  Unix-epoch ``time_usec`` values (PX4 GPS time) are mapped onto the boot clock. A vehicle
  reboot (time_boot_ms going back) is reported; later boots are placed after the first one using
  the receive clock, so ``t`` stays one increasing clock.
* **GPS.** ``gps`` is the receiver's own solution (GPS_RAW_INT: fix, satellites, DOP, speed and
  course over ground, accuracies); its ``vel_n``/``vel_e`` come from speed and course (the message
  has no vertical velocity). GLOBAL_POSITION_INT, the autopilot's fused (EKF) position and NED
  velocity, is kept separately as the ``position`` stream rather than merged, so that raw and
  fused data are never mixed in one table.
* **RAW_IMU.** ArduPilot sends RAW_IMU already scaled (mG, mrad/s, mgauss) for its first IMU and
  compass, the same data as SCALED_IMU would carry; it therefore becomes ``imu``/``mag``
  (instance 0) when no SCALED_IMU is present. From other autopilots RAW_IMU is kept as raw counts
  in ``imu_raw`` with a warning.
"""

from __future__ import annotations

import math
import operator
import re
import struct
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight, FlightMeta
from windcli.geometry import geodetic_to_ned, quat_to_euler, wind_from_speed_direction
from windcli.io.motors import add_motors

NAME = "tlog"
DESCRIPTION = "MAVLink telemetry log (.tlog) from Mission Planner, QGroundControl or MAVProxy"

G0 = 9.80665  # m/s^2 per g, the value ArduPilot uses for mG (GRAVITY_MSS)
_UNIX_US_MIN = 946684800 * 10**6  # 2000-01-01, in microseconds
_UNIX_US_MAX = 4102444800 * 10**6  # 2100-01-01
_UNIX_S_MIN, _UNIX_S_MAX = _UNIX_US_MIN * 1e-6, _UNIX_US_MAX * 1e-6
#: time_usec values at or above this are Unix-epoch microseconds (MAVLink: "the receiving end can
#: infer the format from the magnitude"); below, microseconds since boot.
_UNIX_USEC_THRESHOLD = 1e15
_WRAP32_US = 2.0**32 * 1e-6  # s, period of a 32-bit microsecond counter (71.6 min)
_REBOOT_DROP_S = 5.0  # a vehicle time this far below the running maximum is a reboot
_PROGRESS_EVERY = 4096  # messages

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
_AUTOPILOT_NAMES = {
    0: "generic",
    2: "slugs",
    3: "ardupilot",
    4: "openpilot",
    8: "invalid",
    9: "ppz",
    10: "udb",
    11: "flexipilot",
    12: "px4",
    13: "smaccmpilot",
    14: "autoquad",
    15: "armazila",
    16: "aerob",
    17: "asluav",
    18: "smartap",
    19: "airrails",
    20: "reflex",
}

#: MAV_TYPE -> FlightMeta.vehicle_type (MAVLink common.xml MAV_TYPE); ulog.py uses it too.
MAV_TYPE_TO_VEHICLE: dict[int, str] = {
    1: "fixedwing",
    2: "multirotor",
    3: "multirotor",  # coaxial
    4: "helicopter",
    7: "airship",
    8: "balloon",
    9: "rocket",
    10: "rover",
    11: "boat",
    12: "submarine",
    13: "multirotor",  # hexarotor
    14: "multirotor",  # octorotor
    15: "multirotor",  # tricopter
    16: "flappingwing",
    17: "kite",
    19: "vtol",  # VTOL_DUOROTOR (tailsitter)
    20: "vtol",  # VTOL_QUADROTOR (tailsitter)
    21: "vtol",  # VTOL_TILTROTOR
    22: "vtol",  # VTOL_RESERVED2 (ArduPilot, PX4: fixed-rotor quadplane)
    23: "vtol",  # VTOL_RESERVED3 (tailsitter)
    24: "vtol",  # VTOL_RESERVED4 (tiltwing)
    25: "vtol",  # VTOL_RESERVED5
    28: "parafoil",
    29: "multirotor",  # dodecarotor
    35: "multirotor",  # decarotor
    43: "multirotor",  # GENERIC_MULTIROTOR
    47: "vtol",  # VTOL_GYRODYNE
}
#: HEARTBEAT types that are not vehicles (GCS, antenna tracker, onboard controller, gimbal, ADS-B,
#: camera, ...); a heartbeat with MAV_AUTOPILOT_INVALID is not a flight controller either.
_NOT_VEHICLE_TYPES = frozenset(
    {5, 6, 18, 26, 27, 30, 31, 32, 33, 34, 36, 37, 38, 39, 40, 41, 42, 44, 48}
)
_MAV_AUTOPILOT_INVALID = 8
_MAV_COMP_ID_GIMBAL = 154

#: message -> (time field or None, value fields); values are collected per field into lists
_SPECS: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "RAW_IMU": (
        "time_usec",
        (
            "xacc",
            "yacc",
            "zacc",
            "xgyro",
            "ygyro",
            "zgyro",
            "xmag",
            "ymag",
            "zmag",
            "id",
            "temperature",
        ),
    ),
    **{
        name: (
            "time_boot_ms",
            (
                "xacc",
                "yacc",
                "zacc",
                "xgyro",
                "ygyro",
                "zgyro",
                "xmag",
                "ymag",
                "zmag",
                "temperature",
            ),
        )
        for name in ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3")
    },
    "HIGHRES_IMU": (
        "time_usec",
        (
            "xacc",
            "yacc",
            "zacc",
            "xgyro",
            "ygyro",
            "zgyro",
            "xmag",
            "ymag",
            "zmag",
            "temperature",
            "fields_updated",
            "id",
        ),
    ),
    "ATTITUDE": ("time_boot_ms", ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")),
    "ATTITUDE_QUATERNION": ("time_boot_ms", ("q1", "q2", "q3", "q4")),
    "GLOBAL_POSITION_INT": (
        "time_boot_ms",
        ("lat", "lon", "alt", "relative_alt", "vx", "vy", "vz", "hdg"),
    ),
    **{
        name: (
            "time_usec",
            (
                "fix_type",
                "lat",
                "lon",
                "alt",
                "eph",
                "epv",
                "vel",
                "cog",
                "satellites_visible",
                "alt_ellipsoid",
                "h_acc",
                "v_acc",
                "vel_acc",
            ),
        )
        for name in ("GPS_RAW_INT", "GPS2_RAW")
    },
    "VFR_HUD": (None, ("airspeed", "groundspeed", "throttle", "climb")),
    **{
        name: ("time_boot_ms", ("press_abs", "press_diff", "temperature"))
        for name in ("SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3")
    },
    "SERVO_OUTPUT_RAW": ("time_usec", ("port",) + tuple(f"servo{i}_raw" for i in range(1, 17))),
    "SYS_STATUS": (None, ("voltage_battery", "current_battery", "battery_remaining")),
    "WIND": (None, ("direction", "speed", "speed_z")),
    "WIND_COV": ("time_usec", ("wind_x", "wind_y", "wind_z")),
    "SIMSTATE": (
        None,
        ("roll", "pitch", "yaw", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "lat", "lng"),
    ),
    "SYSTEM_TIME": ("time_boot_ms", ("time_unix_usec",)),
}


# ------------------------------------------------------------------------------------ detect
def detect(path: Path, head: bytes) -> int:
    """90 when the file opens with two consecutive tlog records, less for weaker evidence."""
    try:
        end = len(head)
        n1 = _frame_length(head, 0, end)
        if n1:
            if n1 + 11 > end:
                return 70  # a single record fills the sample (tiny file)
            if _frame_length(head, n1, end):
                return 90
        # a few stray bytes before the first record: look a little further, and only where the
        # name also says tlog, since two chance matches in random data are not impossible
        if str(path).lower().endswith(".tlog"):
            pos = _resync(head, 1, min(end, 4096))
            if pos < min(end, 4096) and _frame_length(head, pos, end):
                return 50
        return 0
    except Exception:
        return 0


# -------------------------------------------------------------------------------------- read
def read(path, *, progress=None, system_id: int | None = None) -> Flight:
    """Read a MAVLink telemetry log.

    Parameters
    ----------
    path
        The ``.tlog`` file.
    progress
        None or a callable receiving the fraction of the file read (0..1).
    system_id
        Read this MAVLink system id instead of choosing the vehicle automatically.

    Returns
    -------
    Flight
        Streams ``imu``/``imu_N``, ``mag``/``mag_N``, ``imu_raw``, ``attitude``, ``gps``/``gps_1``,
        ``position``, ``airspeed``, ``baro``/``baro_N``, ``motors``, ``battery``,
        ``wind_onboard``, ``attitude_truth`` as present; ``t`` in s since the vehicle's boot.

    Raises
    ------
    LogError
        No MAVLink message could be decoded, or the chosen system has no data.
    """
    path = Path(path)
    try:
        raw = _scan(path, progress)
    except LogError:
        raise
    except MemoryError:
        raise LogError(path, "too large to read into memory") from None
    except Exception as e:  # pymavlink can fail in unforeseen ways on damaged bytes
        raise LogError(
            path, f"could not be decoded as a MAVLink tlog ({type(e).__name__}: {e})"
        ) from None
    with np.errstate(all="ignore"):  # NaN/inf in damaged or sentinel fields are expected
        flight = _build(path, raw, system_id)
    if progress is not None:
        progress(1.0)
    return flight


class _Rows:
    """Rows of numbers appended one at a time, kept as float64 blocks.

    A Python tuple per message costs ~0.5 kB; blocks of ``_BLOCK`` rows bound that overhead
    while appending stays a plain list append.
    """

    __slots__ = ("rows", "blocks")

    def __init__(self):
        self.rows: list[tuple] = []
        self.blocks: list[np.ndarray] = []

    def append(self, row: tuple) -> None:
        self.rows.append(row)
        if len(self.rows) >= _BLOCK:
            self.blocks.append(np.asarray(self.rows, dtype=np.float64))
            self.rows = []

    def array(self, width: int) -> np.ndarray:
        if self.rows:
            self.blocks.append(np.asarray(self.rows, dtype=np.float64))
            self.rows = []
        if not self.blocks:
            return np.empty((0, width))
        return np.concatenate(self.blocks) if len(self.blocks) > 1 else self.blocks[0]


_BLOCK = 4096


class _Raw:
    """What one pass over the file collected."""

    def __init__(self):
        #: (message, source) -> rows (seq, receive stamp s, [time field], value fields...)
        self.records: dict[tuple[str, tuple[int, int]], _Rows] = defaultdict(_Rows)
        #: source -> rows (seq, receive stamp s, time_boot_ms) of every message carrying it
        self.refs: dict[tuple[int, int], _Rows] = defaultdict(_Rows)
        self.counts: Counter = Counter()
        self.heartbeats: dict[tuple[int, int], Counter] = defaultdict(Counter)
        self.params: dict[tuple[int, int], dict[str, tuple[float, int]]] = defaultdict(dict)
        self.texts: dict[tuple[int, int], list[str]] = defaultdict(list)
        self.versions: dict[tuple[int, int], tuple[int, list[int]]] = {}
        self.bad_runs = 0
        self.bad_bytes = 0
        self.messages = 0


def _frame_length(buf, pos: int, end: int) -> int:
    """Length of the record at ``pos`` (stamp + frame), or 0 if it does not look like one.

    The stamp must be a plausible Unix time and the frame must start with a MAVLink marker;
    the record may run past ``end`` (a truncated tail: the caller checks).
    """
    if pos + 11 > end:
        return 0
    magic = buf[pos + 8]
    if magic == 0xFE:
        n = 8 + 6 + buf[pos + 9] + 2
    elif magic == 0xFD:
        incompat = buf[pos + 10]
        if incompat & ~0x01:
            return 0
        n = 8 + 10 + buf[pos + 9] + 2 + (13 if incompat & 0x01 else 0)
    else:
        return 0
    (stamp,) = _STAMP.unpack_from(buf, pos)
    if not _UNIX_US_MIN <= stamp <= _UNIX_US_MAX:
        return 0
    return n


_STAMP = struct.Struct(">Q")
_MARKERS = re.compile(rb"[\xfe\xfd]")


def _resync(buf, start: int, end: int) -> int:
    """The next position >= ``start`` where two consecutive plausible records begin (or one
    that ends exactly at the end of the file); ``end`` if there is none."""
    for m in _MARKERS.finditer(buf, start + 8, end):
        pos = m.start() - 8
        n = _frame_length(buf, pos, end)
        if n == 0:
            continue
        nxt = pos + n
        if nxt == end or (nxt < end and _frame_length(buf, nxt, end)):
            return pos
    return end


def _scan(path: Path, progress) -> _Raw:
    """One pass over the file: frame the records, decode the wanted ones with pymavlink.

    pymavlink's own tlog reader (``mavutil.mavlogfile``, behind ``mavlink_connection``) takes
    the 8 bytes after any undecodable byte as the next time stamp, so after a damaged or
    missing stretch it rarely finds the records again (a file cut at a random point loses
    everything after the cut). The record framing is trivial, so it is done here, with a
    resynchronisation that looks for two consecutive plausible records; each frame is then
    decoded and CRC-checked by pymavlink (MAVLink 2 ``all`` dialect, which reads v1 frames and
    the v2 extension fields). Frames of messages windcli does not use are not decoded.
    """
    import mmap

    from pymavlink.dialects.v20 import all as mavlink2

    out = _Raw()
    mav = mavlink2.MAVLink(None)
    wanted = {"HEARTBEAT", "PARAM_VALUE", "STATUSTEXT", "AUTOPILOT_VERSION", *_SPECS}
    by_id = {cls.id: cls.msgname for cls in mavlink2.mavlink_map.values() if cls.msgname in wanted}
    getters = {}
    for mtype, (tfield, fields) in _SPECS.items():
        names = ((tfield,) if tfield else ()) + fields
        getters[mtype] = operator.attrgetter(*names)
    records, refs, counts = out.records, out.refs, out.counts
    try:
        with open(path, "rb") as fh:
            try:
                buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError:  # empty file
                buf = b""
    except OSError as e:
        raise LogError(path, f"cannot be opened: {e.strerror or e}") from None
    end = len(buf)
    pos = 0
    n = 0  # decoded messages, the sequence number of each
    verified = True  # the previous record's length was confirmed by a CRC check
    prev = 0
    bad = 0  # damaged stretches
    bad_bytes = 0
    try:
        while pos < end:
            length = _frame_length(buf, pos, end)
            if length == 0 or pos + length > end:
                if length and pos + length > end and _resync(buf, pos + 1, end) == end:
                    bad += 1  # a record cut off by the end of the file
                    bad_bytes += end - pos
                    break
                # lost the framing: a damaged stamp or length. If the previous record was not
                # CRC-checked, its length byte may be the damaged one: search from just after it
                start = pos + 1 if verified else prev + 1
                nxt = _resync(buf, start, end)
                bad += 1
                bad_bytes += max(nxt - pos, 0)
                pos = max(nxt, start)
                if nxt == end:
                    break
                verified = True
                continue
            frame_start = pos + 8
            if buf[frame_start] == 0xFE:
                msgid = buf[frame_start + 5]
                src = (buf[frame_start + 3], buf[frame_start + 4])
            else:
                msgid = (
                    buf[frame_start + 7]
                    | (buf[frame_start + 8] << 8)
                    | (buf[frame_start + 9] << 16)
                )
                src = (buf[frame_start + 5], buf[frame_start + 6])
            mtype = by_id.get(msgid)
            prev = pos
            if mtype is None:
                counts[src] += 1
                verified = False
                pos += length
                continue
            try:
                msg = mav.decode(bytearray(buf[frame_start : pos + length]))
            except Exception:  # CRC mismatch or a damaged length: MAVError and relatives
                msg = None
            if msg is None:
                nxt = pos + length
                if nxt == end or _frame_length(buf, nxt, end):
                    pos = nxt  # only this record is damaged
                    bad += 1
                    bad_bytes += length
                    verified = True
                else:
                    verified = True
                    pos += 1  # its length is wrong too: the framing check resynchronises
                continue
            verified = True
            counts[src] += 1
            (stamp_us,) = _STAMP.unpack_from(buf, pos)
            stamp = stamp_us * 1e-6
            g = getters.get(mtype)
            if g is not None:
                v = g(msg)
                row = (n, stamp, *v) if isinstance(v, tuple) else (n, stamp, v)
                records[(mtype, src)].append(row)
                tfield = _SPECS[mtype][0]
                if tfield == "time_boot_ms":
                    refs[src].append((n, stamp, row[2]))
            elif mtype == "HEARTBEAT":
                out.heartbeats[src][(msg.type, msg.autopilot)] += 1
            elif mtype == "PARAM_VALUE":
                name = _text(msg.param_id)
                out.params[src][name] = (msg.param_value, msg.param_type)
            elif mtype == "STATUSTEXT":
                if len(out.texts[src]) < 50:
                    out.texts[src].append(_text(msg.text))
            elif mtype == "AUTOPILOT_VERSION":
                out.versions[src] = (msg.flight_sw_version, list(msg.flight_custom_version))
            n += 1
            pos += length
            if progress is not None and n % _PROGRESS_EVERY == 0:
                progress(min(pos / max(end, 1), 1.0) * 0.95)
    finally:
        if isinstance(buf, mmap.mmap):
            buf.close()
    out.messages = n
    out.bad_runs = bad
    out.bad_bytes = bad_bytes
    if n == 0:
        raise LogError(
            path,
            "holds no readable MAVLink message: not a telemetry log (.tlog), or too damaged "
            "to read",
        )
    return out


def _text(v) -> str:
    """A char[] field as str (pymavlink gives str, or bytes when it is not valid UTF-8)."""
    if isinstance(v, bytes):
        v = v.decode("latin-1")
    return str(v).split("\x00", 1)[0]


# ------------------------------------------------------------------------------ vehicle choice
def _choose_source(path, raw: _Raw, flight: Flight, system_id: int | None) -> tuple[int, int]:
    """(system id, component id) of the vehicle's autopilot."""
    vehicle_hb: dict[tuple[int, int], Counter] = {}
    for src, c in raw.heartbeats.items():
        good = Counter(
            {
                k: v
                for k, v in c.items()
                if k[0] not in _NOT_VEHICLE_TYPES
                and k[1] != _MAV_AUTOPILOT_INVALID
                and src[1] != _MAV_COMP_ID_GIMBAL
            }
        )
        if good:
            vehicle_hb[src] = good
    sys_counts = Counter()
    for (s, _c), k in raw.counts.items():
        sys_counts[s] += k
    vehicles = sorted({s for s, _c in vehicle_hb}, key=lambda s: -sys_counts[s])
    if system_id is not None:
        if system_id not in sys_counts:
            have = ", ".join(str(s) for s in sorted(sys_counts))
            raise LogError(path, f"has no messages from system id {system_id} (it has: {have})")
        sysid = system_id
    elif vehicles:
        sysid = vehicles[0]
        if len(vehicles) > 1:
            others = ", ".join(f"{s} ({sys_counts[s]} messages)" for s in vehicles[1:])
            flight.warn(
                f"tlog holds several vehicles; read system id {sysid} ({sys_counts[sysid]} "
                f"messages), ignored {others} (choose with system_id)"
            )
    else:
        # no vehicle heartbeat (a fragment of a log): the busiest system that is not a GCS
        gcs = {s for (s, _c), c in raw.heartbeats.items() if any(k[0] == 6 for k in c)}
        candidates = [s for s in sys_counts if s not in gcs] or list(sys_counts)
        sysid = max(candidates, key=lambda s: sys_counts[s])
        flight.warn(f"no vehicle HEARTBEAT in the log; read system id {sysid}, the busiest one")
    comps = [src for src in vehicle_hb if src[0] == sysid]
    if comps:
        src = max(comps, key=lambda c: raw.counts[c])
    else:
        src = max((c for c in raw.counts if c[0] == sysid), key=lambda c: raw.counts[c])
    ignored = sorted(c for c in raw.counts if c[0] == sysid and c != src)
    if ignored:
        flight.meta.info["ignored_components"] = [c[1] for c in ignored]
    return src


# ------------------------------------------------------------------------------------- clock
class _Clock:
    """Maps vehicle times and receive stamps onto one boot clock (see the module docstring)."""

    def __init__(self, flight: Flight, ref: np.ndarray):
        # ref: rows (seq, stamp, vehicle time s) in file order
        self.flight = flight
        self.receive_only = len(ref) == 0
        if self.receive_only:
            return
        seq, stamp, tv = ref[:, 0], ref[:, 1], ref[:, 2]
        starts = [0]
        pos = 0
        while len(starts) <= 50:
            seg = tv[pos:]
            if len(seg) < 2:
                break
            back = np.nonzero(seg[1:] < np.maximum.accumulate(seg)[:-1] - _REBOOT_DROP_S)[0]
            if len(back) == 0:
                break
            pos += int(back[0]) + 1
            starts.append(pos)
        bounds = starts + [len(tv)]
        epochs, shifts = [], []
        for k in range(len(starts)):
            a, b = bounds[k], bounds[k + 1]
            off = stamp[a:b] - tv[a:b]
            off = off[np.isfinite(off)]
            epochs.append(float(np.percentile(off, 1)) if len(off) else math.nan)
        for k in range(len(starts)):
            if k == 0:
                shifts.append(0.0)
                continue
            # the new boot starts (tv ~ 0) no earlier than the end of the previous one
            end_prev = shifts[-1] + float(np.nanmax(tv[bounds[k - 1] : bounds[k]]))
            by_receive = epochs[k] - epochs[0]
            shifts.append(
                by_receive if math.isfinite(by_receive) and by_receive > end_prev else end_prev
            )
        self.epoch = epochs[0]
        self.seg_seq = seq[starts]
        self.shifts = np.asarray(shifts)
        self.seq = seq
        self.stamp = stamp
        self.tv = tv + self.shifts[np.searchsorted(self.seg_seq, seq, side="right") - 1]
        self.reboots = len(starts) - 1
        if self.reboots:
            flight.warn(
                f"the vehicle rebooted {self.reboots} time(s) during the log (time_boot_ms went "
                "back); later boots are placed after the first one using the receive clock"
            )

    def shift(self, seq: np.ndarray) -> np.ndarray:
        k = np.searchsorted(self.seg_seq, seq, side="right") - 1
        return self.shifts[np.clip(k, 0, len(self.shifts) - 1)]

    def expected(self, seq: np.ndarray, stamp: np.ndarray) -> np.ndarray:
        """Boot-clock time of messages from their receive stamp and file position."""
        n = len(self.seq)
        j = np.searchsorted(self.seq, seq, side="right") - 1
        jj = np.clip(j, 0, n - 1)
        nxt = np.minimum(jj + 1, n - 1)
        # the receive-time difference is capped at the vehicle time to the next reference: the
        # message was sent before it, and a damaged stamp cannot throw a message far ahead
        room = np.where(jj + 1 < n, self.tv[nxt] - self.tv[jj], 3600.0)
        d = np.clip(stamp - self.stamp[jj], 0.0, np.maximum(room, 0.0))
        e = self.tv[jj] + d
        before = j < 0
        if before.any():
            e = np.where(before, self.tv[0] - np.clip(self.stamp[0] - stamp, 0.0, 3600.0), e)
        return e

    def times(self, seq, stamp, raw, kind: str | None) -> np.ndarray:
        """``t`` (s) of messages: ``kind`` is "ms" (time_boot_ms), "us" (time_usec) or None."""
        if self.receive_only:
            return stamp - self.epoch_receive
        if kind == "ms":
            return raw * 1e-3 + self.shift(seq)
        e = self.expected(seq, stamp)
        if kind is None:
            return e
        t = e.copy()
        unix = raw >= _UNIX_USEC_THRESHOLD
        boot = (raw > 0) & ~unix
        if boot.any():
            rs = raw[boot] * 1e-6
            sh = self.shift(seq[boot])
            k = np.round((e[boot] - sh - rs) / _WRAP32_US)
            k = np.where((k > 0) & (raw[boot] < 2.0**32), k, 0.0)
            t[boot] = rs + k * _WRAP32_US + sh
        if unix.any():
            rs = raw[unix] * 1e-6
            off = np.nanmedian(rs - e[unix])
            t[unix] = rs - off
        return t

    epoch_receive = math.nan


def _make_clock(flight: Flight, raw: _Raw, src, recs: dict[str, np.ndarray]) -> _Clock:
    ref = raw.refs[src].array(3) if src in raw.refs else np.empty((0, 3))
    if len(ref):
        ref[:, 2] *= 1e-3
        flight.meta.info["clock"] = "vehicle time since boot (time_boot_ms)"
    else:
        # no time_boot_ms at all: fall back on boot-relative time_usec messages
        rows = []
        for mtype, a in recs.items():
            if _SPECS[mtype][0] == "time_usec":
                a = a[:, :3]
                rows.append(a[(a[:, 2] > 0) & (a[:, 2] < _UNIX_USEC_THRESHOLD)])
        if rows:
            ref = np.concatenate(rows)
            ref = ref[np.argsort(ref[:, 0], kind="stable")]
            ref[:, 2] *= 1e-6
            flight.meta.info["clock"] = "vehicle time since boot (time_usec)"
    clock = _Clock(flight, ref)
    if clock.receive_only:
        stamps = [a[0, 1] for a in recs.values()]
        clock.epoch_receive = float(min(stamps)) if stamps else 0.0
        clock.epoch = clock.epoch_receive
        flight.meta.info["clock"] = "ground-station receive time since the first record"
        flight.warn("no message carries vehicle time: t is the ground station's receive time")
    if _UNIX_S_MIN <= clock.epoch <= _UNIX_S_MAX:
        flight.meta.utc_epoch = clock.epoch
    return clock


# ------------------------------------------------------------------------------------ build
def _build(path: Path, raw: _Raw, system_id: int | None) -> Flight:
    flight = Flight(meta=FlightMeta())
    meta = flight.meta
    if raw.bad_runs:
        meta.skipped_records += raw.bad_runs
        flight.warn(
            f"skipped {raw.bad_runs} damaged stretch(es) of the file ({raw.bad_bytes} bytes "
            "that did not decode as MAVLink)"
        )
    src = _choose_source(path, raw, flight, system_id)
    meta.info["system_id"], meta.info["component_id"] = int(src[0]), int(src[1])
    hb = raw.heartbeats.get(src)
    autopilot = None
    if hb:
        (mav_type, autopilot), _ = hb.most_common(1)[0]
        meta.info["mav_type"] = int(mav_type)
        meta.info["autopilot"] = _AUTOPILOT_NAMES.get(autopilot, str(autopilot))
        meta.vehicle_type = MAV_TYPE_TO_VEHICLE.get(mav_type)
    meta.parameters = _parameters(raw.params.get(src, {}), autopilot)
    if (
        meta.vehicle_type == "fixedwing"
        and autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
        and _num(meta.parameters.get("Q_ENABLE")) >= 1
    ):
        # older ArduPlane reports a quadplane as FIXED_WING; Q_ENABLE says it hovers too
        meta.vehicle_type = "vtol"
    _firmware(meta, raw, src)

    recs = {}
    for (mtype, s), rows in raw.records.items():
        if s == src:
            tfield, fields = _SPECS[mtype]
            a = rows.array(2 + (tfield is not None) + len(fields))
            if len(a):
                recs[mtype] = a
    clock = _make_clock(flight, raw, src, recs)
    _check_system_time(flight, recs.get("SYSTEM_TIME"))
    b = _Builder(flight, clock, recs, autopilot)
    b.all()
    if not flight.streams:
        raise LogError(
            path,
            f"system {src[0]} sent no sensor, attitude or position messages that windcli reads",
        )
    return flight


def _check_system_time(flight: Flight, a: np.ndarray | None) -> None:
    """Compare the vehicle's own UTC (SYSTEM_TIME, from GNSS) with the receive-clock epoch."""
    if a is None:
        return
    tb, unix = a[:, 2], a[:, 3]
    ok = (unix >= _UNIX_US_MIN) & (unix <= _UNIX_US_MAX) & (tb > 0)
    if not ok.any():
        return
    vehicle_epoch = float(np.median(unix[ok] * 1e-6 - tb[ok] * 1e-3))
    flight.meta.info["utc_epoch_vehicle"] = vehicle_epoch
    epoch = flight.meta.utc_epoch
    if epoch is not None and abs(vehicle_epoch - epoch) > 2.0:
        flight.warn(
            f"the vehicle's clock (SYSTEM_TIME) and the ground station's receive clock disagree "
            f"by {vehicle_epoch - epoch:+.1f} s; utc_epoch follows the ground station "
            "(info.utc_epoch_vehicle has the vehicle's)"
        )


def _num(v, default=math.nan) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def _parameters(params: dict[str, tuple[float, int]], autopilot) -> dict:
    """Name -> value; integer types as int (PX4 sends them bit-cast into the float field)."""
    out = {}
    for name, (value, ptype) in params.items():
        if not name or not name.isprintable():
            continue
        v = float(value)
        if 1 <= ptype <= 6:  # MAV_PARAM_TYPE UINT8..INT32
            if autopilot == MAV_AUTOPILOT_PX4:
                v = int(np.float32(v).view(np.int32))
            elif math.isfinite(v) and v == int(v):
                v = int(v)
        out[name] = v
    return dict(sorted(out.items()))


def _firmware(meta: FlightMeta, raw: _Raw, src) -> None:
    for text in raw.texts.get(src, []):
        if re.match(r"^(Ardu\w+|APM:\w+|PX4\w*|Rover|Blimp|AntennaTracker)\s+V?\d", text):
            meta.info["firmware"] = text.strip()
            break
    if src in raw.versions:
        v, custom = raw.versions[src]
        kind = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}.get(v & 0xFF, "")
        meta.info["firmware_version"] = f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"
        if kind:
            meta.info["firmware_version"] += f"-{kind}"
        git = bytes(c for c in custom if 32 < c < 127).decode("ascii", "replace")
        if git:
            meta.info["firmware_git"] = git


_STREAM_ORDER = (
    "imu",
    "mag",
    "imu_raw",
    "attitude",
    "gps",
    "position",
    "airspeed",
    "baro",
    "motors",
    "battery",
    "wind_onboard",
    "attitude_truth",
)


class _Builder:
    """Turns the collected arrays of one vehicle into streams."""

    def __init__(self, flight: Flight, clock: _Clock, recs: dict[str, np.ndarray], autopilot):
        self.flight = flight
        self.clock = clock
        self.recs = recs
        self.autopilot = autopilot
        self.params = flight.meta.parameters

    # helpers ------------------------------------------------------------------------------
    def fields(self, mtype: str):
        """(t, {field: column}) of a message type, or None if it is absent."""
        a = self.recs.get(mtype)
        if a is None or len(a) == 0:
            return None
        tfield, names = _SPECS[mtype]
        seq, stamp = a[:, 0], a[:, 1]
        if tfield:
            kind = "ms" if tfield == "time_boot_ms" else "us"
            t = self.clock.times(seq, stamp, a[:, 2], kind)
            vals = a[:, 3:]
        else:
            t = self.clock.times(seq, stamp, None, None)
            vals = a[:, 2:]
        return t, {n: vals[:, i] for i, n in enumerate(names)}

    def add(self, name: str, cols: dict, units=None, attrs=None) -> None:
        if name not in self.flight.streams:  # else a higher-priority source already made it
            self.flight.add_columns(name, cols, units, attrs)

    # streams ------------------------------------------------------------------------------
    def all(self) -> None:
        self.imus()
        self.attitude()
        self.gps()
        self.position()
        self.airspeed()
        self.baro()
        self.motors()
        self.battery()
        self.wind()
        self.truth()
        # a stable, readable order: by kind, then instance
        streams = self.flight.streams
        rank = {k: i for i, k in enumerate(_STREAM_ORDER)}

        def key(name):
            base, _, inst = name.rpartition("_")
            if not inst.isdigit():
                base, inst = name, "0"
            return rank.get(base, len(rank)), int(inst), name

        self.flight.streams = {k: streams[k] for k in sorted(streams, key=key)}

    def imus(self) -> None:
        ardupilot = self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
        # instance 0: SCALED_IMU, else ArduPilot's pre-scaled RAW_IMU
        sources = [("SCALED_IMU", 0), ("SCALED_IMU2", 1), ("SCALED_IMU3", 2)]
        for mtype, inst in sources:
            f = self.fields(mtype)
            if f is not None:
                self._scaled_imu(f, inst, mtype)
        f = self.fields("RAW_IMU")
        if f is not None:
            t, c = f
            if ardupilot:
                for inst in np.unique(c["id"]).astype(int):
                    m = c["id"] == inst
                    self._scaled_imu((t[m], {k: v[m] for k, v in c.items()}), int(inst), "RAW_IMU")
            else:
                cols = {"t": t, **{k: c[k] for k in _SPECS["RAW_IMU"][1][:9]}}
                self.add(
                    "imu_raw",
                    cols,
                    units={k: "count" for k in cols if k != "t"},
                    attrs={"source": "RAW_IMU", "instance": 0, "primary": True, "scale": "unknown"},
                )
                self.flight.warn(
                    "RAW_IMU from a non-ArduPilot autopilot is in sensor counts of unknown scale: "
                    "kept as stream imu_raw, not as imu"
                )
        f = self.fields("HIGHRES_IMU")
        if f is not None:
            t, c = f
            for inst in np.unique(c["id"]).astype(int):
                m = c["id"] == inst
                self._highres_imu(t[m], {k: v[m] for k, v in c.items()}, int(inst))

    def _scaled_imu(self, f, inst: int, source: str) -> None:
        t, c = f
        sfx = f"_{inst}" if inst else ""
        attrs = {"source": source, "instance": inst, "primary": inst == 0}
        acc = [c[f"{a}acc"] for a in "xyz"]
        gyr = [c[f"{a}gyro"] for a in "xyz"]
        if any(np.any(v != 0) for v in acc + gyr):
            cols = {"t": t}
            for a, v in zip("xyz", gyr, strict=True):
                cols[f"gyro_{a}"] = v * 1e-3  # mrad/s
            for a, v in zip("xyz", acc, strict=True):
                cols[f"accel_{a}"] = v * (G0 * 1e-3)  # mG
            temp = c["temperature"]
            if np.any(temp != 0):  # 0 means "not provided" (MAVLink)
                cols["temperature"] = np.where(temp != 0, temp * 1e-2, np.nan)  # cdegC
            self.add("imu" + sfx, cols, attrs=attrs)
        mag = [c[f"{a}mag"] for a in "xyz"]
        if any(np.any(v != 0) for v in mag):
            cols = {"t": t, **{f"mag_{a}": v * 1e-3 for a, v in zip("xyz", mag, strict=True)}}
            self.add("mag" + sfx, cols, attrs=attrs)  # mgauss

    def _highres_imu(self, t, c, inst: int) -> None:
        sfx = f"_{inst}" if inst else ""
        attrs = {"source": "HIGHRES_IMU", "instance": inst, "primary": inst == 0}
        upd = c["fields_updated"].astype(np.int64)
        every = not np.any(upd)
        m = every | ((upd & 0x3F) != 0)  # bits 0..5: accel and gyro axes
        cols = {"t": t[m]}
        for a in "xyz":
            cols[f"gyro_{a}"] = c[f"{a}gyro"][m]
        for a in "xyz":
            cols[f"accel_{a}"] = c[f"{a}acc"][m]
        cols["temperature"] = c["temperature"][m]
        self.add("imu" + sfx, cols, attrs=attrs)
        m = every | ((upd & 0x1C0) != 0)  # bits 6..8: magnetometer axes
        if np.any(m):
            self.add(
                "mag" + sfx,
                {"t": t[m], **{f"mag_{a}": c[f"{a}mag"][m] for a in "xyz"}},
                attrs=attrs,
            )

    def attitude(self) -> None:
        f = self.fields("ATTITUDE")
        q = self.fields("ATTITUDE_QUATERNION")
        attrs = {"source": "ATTITUDE", "instance": 0, "primary": True}
        if f is not None:
            t, c = f
            cols = {
                "t": t,
                "roll": c["roll"],
                "pitch": c["pitch"],
                "yaw": c["yaw"],
                "roll_rate": c["rollspeed"],
                "pitch_rate": c["pitchspeed"],
                "yaw_rate": c["yawspeed"],
            }
            if q is not None:
                # the quaternion is sent from the same AHRS tick: merge on equal time_boot_ms
                tq, cq = q
                order = np.argsort(tq, kind="stable")
                tq_s = tq[order]
                i = np.clip(np.searchsorted(tq_s, t), 0, len(tq_s) - 1)
                hit = tq_s[i] == t
                if hit.mean() >= 0.5:
                    for name, k in zip(
                        ("qw", "qx", "qy", "qz"), ("q1", "q2", "q3", "q4"), strict=True
                    ):
                        cols[name] = np.where(hit, cq[k][order][i], np.nan)
                    attrs["quaternion_source"] = "ATTITUDE_QUATERNION"
                else:
                    self.flight.meta.info.setdefault("not_read", []).append(
                        "ATTITUDE_QUATERNION (its times do not match ATTITUDE)"
                    )
            self.add("attitude", cols, attrs=attrs)
        elif q is not None:
            tq, cq = q
            quat = np.stack([cq["q1"], cq["q2"], cq["q3"], cq["q4"]], axis=-1)
            r, p, y = quat_to_euler(quat)
            cols = {"t": tq, "roll": r, "pitch": p, "yaw": y}
            cols.update({n: quat[:, i] for i, n in enumerate(("qw", "qx", "qy", "qz"))})
            self.add("attitude", cols, attrs={**attrs, "source": "ATTITUDE_QUATERNION"})

    def _origin(self) -> dict | None:
        if self.flight.meta.origin is not None:
            return self.flight.meta.origin
        for mtype, min_fix in (
            ("GPS_RAW_INT", 3),
            ("GPS_RAW_INT", 2),
            ("GLOBAL_POSITION_INT", None),
        ):
            a = self.recs.get(mtype)
            if a is None:
                continue
            names = _SPECS[mtype][1]
            col = {n: a[:, 3 + i] for i, n in enumerate(names)}
            ok = (col["lat"] != 0) | (col["lon"] != 0)
            ok &= (np.abs(col["lat"]) <= 90e7) & (np.abs(col["lon"]) <= 180e7)
            if min_fix is not None:
                ok &= col["fix_type"] >= min_fix
            idx = np.nonzero(ok)[0]
            if len(idx):
                # rows are in file order; the first valid one is the first fix received
                i = idx[0]
                self.flight.meta.origin = {
                    "lat": float(col["lat"][i] * 1e-7),
                    "lon": float(col["lon"][i] * 1e-7),
                    "alt": float(col["alt"][i] * 1e-3),
                }
                return self.flight.meta.origin
        return None

    def _ned(self, cols: dict) -> None:
        o = self._origin()
        if o is None:
            return
        n, e, d = geodetic_to_ned(
            cols["lat"], cols["lon"], cols["alt"], o["lat"], o["lon"], o["alt"]
        )
        cols["pos_n"], cols["pos_e"], cols["pos_d"] = n, e, d

    def gps(self) -> None:
        for mtype, inst in (("GPS_RAW_INT", 0), ("GPS2_RAW", 1)):
            f = self.fields(mtype)
            if f is None:
                continue
            t, c = f
            fix = c["fix_type"]
            valid = (fix >= 2) & ((c["lat"] != 0) | (c["lon"] != 0))
            valid &= (np.abs(c["lat"]) <= 90e7) & (np.abs(c["lon"]) <= 180e7)
            gs = np.where(c["vel"] == 65535, np.nan, c["vel"] * 1e-2)  # cm/s
            course = np.where(c["cog"] == 65535, np.nan, np.radians(c["cog"] * 1e-2))  # cdeg
            cols = {
                "t": t,
                "lat": np.where(valid, c["lat"] * 1e-7, np.nan),
                "lon": np.where(valid, c["lon"] * 1e-7, np.nan),
                "alt": np.where(valid, c["alt"] * 1e-3, np.nan),  # mm MSL
            }
            self._ned(cols)
            cols["vel_n"] = gs * np.cos(course)
            cols["vel_e"] = gs * np.sin(course)
            cols["fix"] = fix
            cols["num_sats"] = np.where(
                c["satellites_visible"] == 255, np.nan, c["satellites_visible"]
            )
            cols["hdop"] = np.where(c["eph"] == 65535, np.nan, c["eph"] * 1e-2)
            cols["vdop"] = np.where(c["epv"] == 65535, np.nan, c["epv"] * 1e-2)
            cols["ground_speed"] = gs
            cols["course"] = course
            # MAVLink 2 extensions: absent (zero) in v1 frames; 0 also means "unknown"
            for src, dst in (("h_acc", "h_acc"), ("v_acc", "v_acc"), ("vel_acc", "s_acc")):
                if np.any(c[src] > 0):
                    cols[dst] = np.where(c[src] > 0, c[src] * 1e-3, np.nan)  # mm, mm/s
            if np.any(c["alt_ellipsoid"] != 0):
                cols["alt_ellipsoid"] = np.where(valid, c["alt_ellipsoid"] * 1e-3, np.nan)
            name = "gps" if inst == 0 else f"gps_{inst}"
            self.add(
                name,
                cols,
                units={"vdop": "1", "alt_ellipsoid": "m"},
                attrs={
                    "source": mtype,
                    "instance": inst,
                    "primary": inst == 0,
                    "alt": "MSL",
                    "vel_ne": "from ground speed and course over ground",
                },
            )

    def position(self) -> None:
        f = self.fields("GLOBAL_POSITION_INT")
        if f is None:
            return
        t, c = f
        valid = ((c["lat"] != 0) | (c["lon"] != 0)) & (np.abs(c["lat"]) <= 90e7)
        valid &= np.abs(c["lon"]) <= 180e7
        cols = {
            "t": t,
            "lat": np.where(valid, c["lat"] * 1e-7, np.nan),
            "lon": np.where(valid, c["lon"] * 1e-7, np.nan),
            "alt": np.where(valid, c["alt"] * 1e-3, np.nan),  # mm MSL
        }
        self._ned(cols)
        cols["vel_n"] = c["vx"] * 1e-2  # cm/s
        cols["vel_e"] = c["vy"] * 1e-2
        cols["vel_d"] = c["vz"] * 1e-2
        cols["height"] = c["relative_alt"] * 1e-3  # mm above home
        cols["yaw"] = np.where(c["hdg"] == 65535, np.nan, np.radians(c["hdg"] * 1e-2))
        self.add(
            "position",
            cols,
            attrs={
                "source": "GLOBAL_POSITION_INT",
                "instance": 0,
                "primary": True,
                "estimate": "the autopilot's fused (EKF) position and velocity, not raw GNSS",
                "alt": "MSL",
                "height": "above home",
            },
        )

    def airspeed(self) -> None:
        f = self.fields("VFR_HUD")
        if f is None:
            return
        t, c = f
        attrs = {"source": "VFR_HUD", "instance": 0, "primary": True}
        if self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA and "ARSPD_TYPE" in self.params:
            sensor = _num(self.params["ARSPD_TYPE"]) != 0
            attrs["sensor"] = bool(sensor)
            if not sensor:
                attrs["estimated"] = True
                self.flight.warn(
                    "ARSPD_TYPE = 0 (no airspeed sensor): VFR_HUD airspeed is ArduPilot's "
                    "synthetic estimate from ground speed and its wind estimate"
                )
        cols = {
            "t": t,
            "airspeed": c["airspeed"],
            "ground_speed": c["groundspeed"],
            "throttle": c["throttle"] * 1e-2,  # %
            "climb": c["climb"],
        }
        self.add("airspeed", cols, units={"climb": "m/s"}, attrs=attrs)

    def baro(self) -> None:
        for mtype, inst in (
            ("SCALED_PRESSURE", 0),
            ("SCALED_PRESSURE2", 1),
            ("SCALED_PRESSURE3", 2),
        ):
            f = self.fields(mtype)
            if f is None:
                continue
            t, c = f
            have = c["press_abs"] != 0  # ArduPilot sends 0 for a missing barometer instance
            cols = {
                "t": t,
                "pressure": np.where(have, c["press_abs"] * 100.0, np.nan),  # hPa
                "temperature": np.where(have, c["temperature"] * 1e-2, np.nan),  # cdegC
            }
            if np.any(c["press_diff"] != 0):
                cols["diff_pressure"] = c["press_diff"] * 100.0  # hPa (airspeed sensor)
            if not have.any() and "diff_pressure" not in cols:
                continue
            name = "baro" if inst == 0 else f"baro_{inst}"
            self.add(name, cols, attrs={"source": mtype, "instance": inst, "primary": inst == 0})

    def motors(self) -> None:
        f = self.fields("SERVO_OUTPUT_RAW")
        if f is None:
            return
        t, c = f
        port0 = c["port"] == 0
        if not port0.all():
            ports = sorted({int(x) for x in np.unique(c["port"])} - {0})
            self.flight.meta.info.setdefault("not_read", []).append(
                f"SERVO_OUTPUT_RAW ports {ports} (only port 0, outputs 1..16, is read)"
            )
        if "motors" in self.flight.streams or not port0.any():
            return
        pwm = {i: c[f"servo{i}_raw"][port0] for i in range(1, 17)}
        funcs = {
            str(i): self.params[f"SERVO{i}_FUNCTION"]
            for i in range(1, 17)
            if f"SERVO{i}_FUNCTION" in self.params
        }
        attrs = {"instance": 0, "primary": True}
        if funcs:
            attrs["servo_function"] = funcs  # ArduPilot: 33..40 = motor 1..8, 70 = throttle
        autopilot = "px4" if self.autopilot == MAV_AUTOPILOT_PX4 else "ardupilot"
        add_motors(self.flight, t[port0], pwm, "SERVO_OUTPUT_RAW", autopilot, attrs)

    def battery(self) -> None:
        f = self.fields("SYS_STATUS")
        if f is None:
            return
        t, c = f
        v, i, r = c["voltage_battery"], c["current_battery"], c["battery_remaining"]
        cols = {
            "t": t,
            "voltage": np.where((v == 0) | (v == 65535), np.nan, v * 1e-3),  # mV
            "current": np.where(i == -1, np.nan, i * 1e-2),  # cA
            "remaining": np.where(r == -1, np.nan, r),  # %
        }
        if np.isfinite(cols["voltage"]).any() or np.isfinite(cols["current"]).any():
            self.add(
                "battery",
                cols,
                units={"remaining": "%"},
                attrs={"source": "SYS_STATUS", "instance": 0, "primary": True},
            )

    def wind(self) -> None:
        f = self.fields("WIND")
        if f is not None:
            t, c = f
            # ArduPilot: direction = degrees(atan2(-wind.y, -wind.x)) (FROM), speed =
            # wind.length() (3-D), speed_z = wind.z (NED, positive down); wind = blowing-to
            wz = c["speed_z"]
            h = np.sqrt(np.maximum(c["speed"] ** 2 - wz**2, 0.0))
            d = np.mod(np.radians(c["direction"]), 2 * np.pi)
            wn, we = wind_from_speed_direction(h, d)
            cols = {
                "t": t,
                "wind_n": wn,
                "wind_e": we,
                "wind_d": wz,
                "speed": h,
                "direction_from": d,
            }
            self.add(
                "wind_onboard",
                cols,
                attrs={"source": "WIND", "instance": 0, "primary": True, "speed": "horizontal"},
            )
            return
        f = self.fields("WIND_COV")
        if f is not None:
            t, c = f
            cols = {"t": t, "wind_n": c["wind_x"], "wind_e": c["wind_y"], "wind_d": c["wind_z"]}
            self.add(
                "wind_onboard", cols, attrs={"source": "WIND_COV", "instance": 0, "primary": True}
            )

    def truth(self) -> None:
        f = self.fields("SIMSTATE")
        if f is None:
            return
        t, c = f
        cols = {
            "t": t,
            "roll": c["roll"],
            "pitch": c["pitch"],
            "yaw": c["yaw"],
            "lat": c["lat"] * 1e-7,  # degE7
            "lon": c["lng"] * 1e-7,
        }
        for a in "xyz":
            cols[f"gyro_{a}"] = c[f"{a}gyro"]
        for a in "xyz":
            cols[f"accel_{a}"] = c[f"{a}acc"]
        self.add(
            "attitude_truth",
            cols,
            attrs={"source": "SIMSTATE", "instance": 0, "primary": True, "simulator": True},
        )
