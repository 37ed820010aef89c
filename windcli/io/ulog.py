"""PX4 ULog files (``.ulg``), read with pyulog.

Topics and the streams they become (``t`` = ``timestamp`` * 1e-6, seconds since boot):

=========================================  ==================================================
``sensor_combined``                        ``imu`` (``gyro_rad``, ``accelerometer_m_s2``);
                                           in old logs also ``mag`` and ``baro`` from its
                                           ``magnetometer_ga`` / ``baro_alt_meter`` fields
``vehicle_attitude``                       ``attitude`` (``q`` w,x,y,z -> qw..qz, Euler ZYX)
``vehicle_gps_position`` / ``sensor_gps``  ``gps`` (old int ``lat``/``lon`` 1e-7 deg and ``alt``
                                           mm, or new ``latitude_deg`` / ``altitude_msl_m``)
``vehicle_local_position``                 ``position`` (the EKF's NED position and velocity)
``vehicle_magnetometer`` / ``sensor_mag``  ``mag``, ``mag_1``... (gauss): the calibrated
                                           ``vehicle_magnetometer`` when logged, else the
                                           enabled ``sensor_mag`` instances (``CAL_MAGn_EN``
                                           / ``CAL_MAGn_PRIO`` not 0), the first as ``mag``
``sensor_baro`` / ``vehicle_air_data``     ``baro`` (Pa; old ``sensor_baro`` was in mbar)
``airspeed`` / ``airspeed_validated``      ``airspeed`` (indicated and true airspeed)
``wind`` / ``wind_estimate``               ``wind_onboard`` (blowing-to north, east)
``actuator_outputs`` (instance 0)          ``motors`` (``output[i]`` us, the first ``noutputs``)
``battery_status``                         ``battery``, ``battery_1``...
=========================================  ==================================================

Multi-instance topics (``multi_id`` k > 0) give ``<stream>_k``.
"""

from __future__ import annotations

import contextlib
import io
import struct
from pathlib import Path

import numpy as np

from windcli.errors import LogError
from windcli.flight import Flight, FlightMeta
from windcli.geometry import geodetic_to_ned, quat_to_euler
from windcli.io.motors import add_motors
from windcli.io.tlog import MAV_TYPE_TO_VEHICLE

NAME = "ulog"
DESCRIPTION = "PX4 ULog flight log (.ulg)"

MAGIC = b"ULog\x01\x12\x35"
_RELATIVE_TIMESTAMP_INVALID = 2147483647  # int32 max: "no sample" in sensor_combined
_PROGRESS_EVERY = 4096  # reads

_TOPICS = [
    "sensor_combined",
    "vehicle_attitude",
    "vehicle_gps_position",
    "sensor_gps",
    "vehicle_local_position",
    "sensor_mag",
    "vehicle_magnetometer",
    "sensor_baro",
    "vehicle_air_data",
    "airspeed",
    "airspeed_validated",
    "wind",
    "wind_estimate",
    "actuator_outputs",
    "battery_status",
    "vehicle_status",
]


def detect(path: Path, head: bytes) -> int:
    """100 for the ULog magic bytes, else 0."""
    try:
        return 100 if head[:7] == MAGIC else 0
    except Exception:
        return 0


class _Reader:
    """File wrapper handed to pyulog: progress, a cut-off file, and protection from loops.

    * pyulog stops quietly when a message is longer than what is left of the file: that read
      comes back short. A clean end is a 3-byte header read that returns nothing; pyulog's
      search for a sync marker reads 512-byte chunks and may also come back short at the end.
    * On a damaged message pyulog seeks back "to advance by one byte" by the size it asked for,
      which near the end of the file is more than it got: it would read the same bytes again
      forever. A relative seek never goes back before the start of the message being read, and
      reading many times the file's size aborts.
    """

    def __init__(self, f, size: int, progress):
        self._f = f
        self._size = max(size, 1)
        self._progress = progress
        self._reads = 0
        self._budget = 20 * self._size + (1 << 20)
        self._msg_start = 0
        self.truncated = False

    def read(self, n=-1):
        if n == 3:
            self._msg_start = self._f.tell()
        b = self._f.read(n)
        if 0 <= len(b) < n and not (len(b) == 0 and n == 3) and n != 512:
            self.truncated = True
        self._budget -= len(b) + 1
        if self._budget < 0:
            raise _Looping()
        self._reads += 1
        if self._progress is not None and self._reads % _PROGRESS_EVERY == 0:
            self._progress(min(self._f.tell() / self._size, 1.0) * 0.9)
        return b

    def seek(self, offset, whence=0):
        if whence == 1:
            target = self._f.tell() + offset
            if target < self._msg_start:
                return self._f.seek(self._msg_start + 1)
        return self._f.seek(offset, whence)

    def tell(self):
        return self._f.tell()

    def close(self):
        pass  # the caller's ``with`` closes the file


class _Looping(Exception):
    """pyulog went round in circles on a damaged file."""


def read(path, *, progress=None) -> Flight:
    """Read a PX4 ULog file.

    Parameters
    ----------
    path
        The ``.ulg`` file.
    progress
        None or a callable receiving the fraction of the file read (0..1).

    Returns
    -------
    Flight
        Streams as listed in the module docstring; ``meta.parameters`` holds the parameters'
        last values (initial values with the in-flight changes applied).

    Raises
    ------
    LogError
        Not a ULog file, or nothing readable in it.
    """
    path = Path(path)
    try:
        from pyulog import ULog, ULogException
    except ImportError:  # pragma: no cover - pyulog is a dependency
        raise LogError(path, "reading ULog files needs the pyulog package") from None
    captured = io.StringIO()
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
            if head[:7] != MAGIC:
                raise LogError(path, "does not start with the ULog header: not a PX4 .ulg file")
            if len(head) < 16:
                raise LogError(path, "is cut off inside the 16-byte ULog header")
            fh.seek(0)
            reader = _Reader(fh, path.stat().st_size, progress)
            with contextlib.redirect_stdout(captured):  # pyulog prints its complaints
                ulog = ULog(reader, message_name_filter_list=_TOPICS, disable_str_exceptions=True)
    except LogError:
        raise
    except OSError as e:
        raise LogError(path, f"cannot be read: {e.strerror or e}") from None
    except MemoryError:
        raise LogError(path, "too large, or so damaged that it claims impossible sizes") from None
    except _Looping:
        raise LogError(path, "is too damaged to read (pyulog kept re-reading it)") from None
    except (ULogException, struct.error, UnicodeDecodeError, ValueError, OverflowError) as e:
        # what pyulog raises on damaged bytes: its ULogException (bad header, unknown
        # incompatible flags) and what its own parsing loops count as corruption (a short
        # field, a bad size or number, an undecodable name) where it escapes those loops
        raise LogError(path, f"is not a readable ULog file ({type(e).__name__}: {e})") from None
    # no catch-all here or above: anything else (a TypeError in _build, an AttributeError
    # in _Reader, ...) is a bug, which the dispatcher reports as a ReaderBug
    with np.errstate(all="ignore"):  # damaged bytes decode as NaN, inf, signalling NaN
        flight = _build(path, ulog, reader.truncated, captured.getvalue())
    if progress is not None:
        progress(1.0)
    return flight


# ----------------------------------------------------------------------------------- build
def _build(path: Path, ulog, truncated: bool, printed: str) -> Flight:
    flight = Flight(meta=FlightMeta())
    meta = flight.meta
    damaged = bool(getattr(ulog, "file_corruption", False))
    if damaged:
        meta.skipped_records += 1  # pyulog does not count what it skipped: at least one
        flight.warn("the ULog file is damaged; pyulog skipped what it could not read")
    if truncated:
        meta.skipped_records += 1
        flight.warn("the ULog file is cut off: its last message is incomplete and was dropped")
    notes = [x.strip() for x in printed.splitlines() if x.strip()]
    if notes:
        meta.info["pyulog_messages"] = notes[:20]

    params = dict(ulog.initial_parameters)
    changes = ulog.changed_parameters
    for _t, name, value in changes:
        params[name] = value
    meta.parameters = {}
    odd = 0
    for k, v in sorted((k, v) for k, v in params.items() if isinstance(k, str)):
        v = _plain(v)
        if isinstance(v, int | float) and not isinstance(v, bool) and k.isprintable():
            meta.parameters[k] = v
        else:  # a damaged parameter message (unknown type, unreadable name)
            odd += 1
    if odd:
        flight.warn(f"{odd} parameter(s) with an unreadable name or value were ignored")
    if changes:
        meta.info["parameter_changes"] = len(changes)
    _info(meta, ulog)

    data = {}
    for d in ulog.data_list:
        if "timestamp" in d.data and len(d.data["timestamp"]):
            data[(d.name, int(d.multi_id))] = d.data
    b = _Builder(flight, data)
    b.all()
    meta.vehicle_type = _vehicle_type(meta.parameters, data.get(("vehicle_status", 0)))
    if not flight.streams:
        problem = (
            "holds no usable samples of the topics windcli reads (sensor_combined, "
            "vehicle_attitude, vehicle_gps_position, vehicle_local_position, ...)"
        )
        if damaged or truncated:
            problem += "; the file is damaged or cut off"
        raise LogError(path, problem)
    return flight


def _plain(v):
    """numpy scalars -> Python numbers, for JSON."""
    if isinstance(v, np.generic):
        return v.item()
    return v


def _info(meta: FlightMeta, ulog) -> None:
    info = ulog.msg_info_dict
    for key, dst in (
        ("ver_sw", "firmware"),
        ("ver_sw_branch", "firmware_branch"),
        ("ver_hw", "hardware"),
        ("sys_name", "system"),
        ("sys_os_name", "os"),
    ):
        v = info.get(key)
        if isinstance(v, str) and v and v.isprintable():
            meta.info[dst] = v
    try:
        release = ulog.get_version_info_str()
    except TypeError:  # a damaged ver_sw_release of another type than uint32
        release = None
    if release:
        meta.info["firmware_version"] = release
    drops = ulog.dropouts
    if drops:
        meta.info["dropouts"] = {
            "count": len(drops),
            "total_ms": int(sum(int(d.duration) for d in drops)),
        }


def _vehicle_type(params: dict, status) -> str | None:
    mav_type = params.get("MAV_TYPE")
    if isinstance(mav_type, int | float) and int(mav_type) in MAV_TYPE_TO_VEHICLE:
        return MAV_TYPE_TO_VEHICLE[int(mav_type)]
    if status is None:
        return None
    if "is_vtol" in status and np.any(status["is_vtol"]):
        return "vtol"
    if "system_type" in status:
        st = int(status["system_type"][-1])
        if st in MAV_TYPE_TO_VEHICLE:
            return MAV_TYPE_TO_VEHICLE[st]
    if "is_rotary_wing" in status:
        return "multirotor" if status["is_rotary_wing"][-1] else "fixedwing"
    return None


def _f(d: dict, *names):
    """The first of ``names`` present in a topic's data, as float64, else None."""
    for n in names:
        if n in d:
            return np.asarray(d[n], dtype=np.float64)
    return None


class _Builder:
    def __init__(self, flight: Flight, data: dict):
        self.flight = flight
        self.data = data
        self.params = flight.meta.parameters

    def instances(self, topic: str) -> list[tuple[int, dict]]:
        return sorted((k[1], v) for k, v in self.data.items() if k[0] == topic)

    @staticmethod
    def t(d) -> np.ndarray:
        return np.asarray(d["timestamp"], dtype=np.float64) * 1e-6

    def add(self, name: str, cols: dict, units=None, attrs=None) -> None:
        if name not in self.flight.streams:  # else a higher-priority source already made it
            self.flight.add_columns(name, cols, units, attrs)

    def all(self) -> None:
        self.imu()
        self.mag()
        self.attitude()
        self.gps()
        self.position()
        self.baro()
        self.airspeed()
        self.wind()
        self.motors()
        self.battery()

    # ------------------------------------------------------------------------------ streams
    def imu(self) -> None:
        for k, d in self.instances("sensor_combined"):
            gyro = [_f(d, f"gyro_rad[{i}]", f"gyro_rad_s[{i}]") for i in range(3)]
            acc = [_f(d, f"accelerometer_m_s2[{i}]") for i in range(3)]
            if any(v is None for v in gyro + acc):
                continue
            cols = {"t": self.t(d)}
            cols.update({f"gyro_{a}": v for a, v in zip("xyz", gyro, strict=True)})
            cols.update({f"accel_{a}": v for a, v in zip("xyz", acc, strict=True)})
            name = "imu" if k == 0 else f"imu_{k}"
            attrs = {"source": "sensor_combined", "instance": k, "primary": k == 0}
            self.add(name, cols, attrs=attrs)

    def mag(self) -> None:
        """``mag`` from the calibrated ``vehicle_magnetometer``, else the first enabled
        ``sensor_mag`` instance, else (old logs) ``sensor_combined``.

        ``vehicle_magnetometer`` is the field PX4's estimator uses: calibrated (offsets,
        scale, rotation) and in the body frame. ``sensor_mag`` is the driver's raw output;
        an instance the user disabled (``CAL_MAGn_EN = 0``, or ``CAL_MAGn_PRIO = 0`` since
        PX4 v1.12) is often a broken or disturbed sensor and is never read.
        """
        raw, calibrated = [], []
        for topic, fields, out in (
            ("sensor_mag", ("x", "y", "z"), raw),
            ("vehicle_magnetometer", [f"magnetometer_ga[{i}]" for i in range(3)], calibrated),
        ):
            for k, d in self.instances(topic):
                xyz = [_f(d, f) for f in fields]
                if all(v is not None for v in xyz):
                    out.append((k, d, xyz))
        disabled = {k: why for k, d, _ in raw if (why := self._mag_disabled(k, d))}
        enabled = [r for r in raw if r[0] not in disabled]
        used = None
        if calibrated:
            for k, d, xyz in calibrated:
                self._add_mag("mag" if k == 0 else f"mag_{k}", "vehicle_magnetometer", k, d, xyz)
            used = "vehicle_magnetometer (calibrated, body frame)"
        elif enabled:
            first = enabled[0][0]
            for k, d, xyz in enabled:
                self._add_mag("mag" if k == first else f"mag_{k}", "sensor_mag", k, d, xyz)
            used = f"sensor_mag instance {first} (the raw driver output)"
        if used is not None and raw:
            self.flight.meta.info["mag_source"] = used
        if disabled:
            off = ", ".join(f"{k} ({why})" for k, why in disabled.items())
            what = f"mag is {used}" if used else "no mag stream: every sensor_mag is disabled"
            self.flight.warn(
                f"sensor_mag instance {off} disabled by its parameters, not read; {what}"
            )
        if raw or calibrated:
            return
        # old logs: the magnetometer rides in sensor_combined, repeated at the gyro rate
        d = self.data.get(("sensor_combined", 0))
        if d is None or "magnetometer_ga[0]" not in d:
            return
        t, keep = self._relative(d, "magnetometer_timestamp_relative")
        if t is None:
            return
        cols = {"t": t}
        cols.update({f"mag_{a}": _f(d, f"magnetometer_ga[{i}]")[keep] for i, a in enumerate("xyz")})
        self.add("mag", cols, attrs={"source": "sensor_combined", "instance": 0, "primary": True})

    def _add_mag(self, name: str, topic: str, k: int, d: dict, xyz: list) -> None:
        cols = {"t": self.t(d), **{f"mag_{a}": v for a, v in zip("xyz", xyz, strict=True)}}
        temp = _f(d, "temperature")
        if temp is not None and np.any(temp != 0):
            cols["temperature"] = temp
        self.add(name, cols, attrs={"source": topic, "instance": k, "primary": name == "mag"})

    def _mag_disabled(self, k: int, d: dict) -> str | None:
        """Why ``sensor_mag`` instance ``k`` is disabled ("CAL_MAG1_EN = 0"), or None.

        The calibration slot n of an instance is the one whose ``CAL_MAGn_ID`` is the
        instance's ``device_id`` (the slots follow the order the drivers started in, not the
        uORB instance; a device in no slot is uncalibrated, and enabled). Without device ids
        in the log or in the parameters, n = k.
        """
        ids = {}
        for n in range(8):
            v = self.params.get(f"CAL_MAG{n}_ID")
            if isinstance(v, int | float) and v != 0:
                ids[int(v) & 0xFFFFFFFF] = n  # an int32 parameter holds the uint32 device id
        dev = _f(d, "device_id")
        slot = k
        if ids and dev is not None and len(dev) and dev[-1] != 0:
            slot = ids.get(int(dev[-1]) & 0xFFFFFFFF)
            if slot is None:
                return None
        for key in (f"CAL_MAG{slot}_EN", f"CAL_MAG{slot}_PRIO"):
            v = self.params.get(key)
            if isinstance(v, int | float) and v == 0:
                return f"{key} = 0"
        return None

    def _relative(self, d, rel_field: str):
        """Sample times of a sensor carried in sensor_combined, one row per new sample."""
        if rel_field not in d:
            return None, None
        rel = np.asarray(d[rel_field], dtype=np.int64)
        ts = np.asarray(d["timestamp"], dtype=np.int64)
        ok = rel != _RELATIVE_TIMESTAMP_INVALID
        ts = ts + np.where(ok, rel, 0)
        # the same sample is repeated until the next one arrives: keep each once
        new = ok & np.concatenate([[True], ts[1:] != ts[:-1]])
        if not new.any():
            return None, None
        return ts[new] * 1e-6, new

    def attitude(self) -> None:
        d = self.data.get(("vehicle_attitude", 0))
        if d is None:
            return
        q = [_f(d, f"q[{i}]") for i in range(4)]
        if any(v is None for v in q):
            return
        quat = np.stack(q, axis=-1)
        roll, pitch, yaw = quat_to_euler(quat)
        cols = {"t": self.t(d), "roll": roll, "pitch": pitch, "yaw": yaw}
        for src, dst in (
            ("rollspeed", "roll_rate"),
            ("pitchspeed", "pitch_rate"),
            ("yawspeed", "yaw_rate"),
        ):
            v = _f(d, src)
            if v is not None:
                cols[dst] = v
        cols.update({n: quat[:, i] for i, n in enumerate(("qw", "qx", "qy", "qz"))})
        self.add(
            "attitude", cols, attrs={"source": "vehicle_attitude", "instance": 0, "primary": True}
        )

    def _gps_sources(self) -> list[tuple[str, str, int, dict]]:
        """(stream name, topic, instance, data): the selected receiver first."""
        out = []
        selected = self.instances("vehicle_gps_position")
        for k, d in selected:
            out.append(("gps" if k == 0 else f"gps_{k}", "vehicle_gps_position", k, d))
        for k, d in self.instances("sensor_gps"):
            if selected and k == 0:
                continue  # vehicle_gps_position is the selected (or blended) receiver
            out.append(("gps" if k == 0 else f"gps_{k}", "sensor_gps", k, d))
        return out

    def _gps_columns(self, d) -> dict | None:
        lat = _f(d, "latitude_deg")
        lon = _f(d, "longitude_deg")
        alt = _f(d, "altitude_msl_m")
        if lat is None or lon is None:
            lat, lon = _f(d, "lat"), _f(d, "lon")
            if lat is None or lon is None:
                return None
            lat, lon = lat * 1e-7, lon * 1e-7  # int32 1e-7 deg
            alt = _f(d, "alt")
            alt = alt * 1e-3 if alt is not None else None  # int32 mm
        fix = _f(d, "fix_type")
        valid = ((lat != 0) | (lon != 0)) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
        if fix is not None:
            valid &= fix >= 2
        cols = {"lat": np.where(valid, lat, np.nan), "lon": np.where(valid, lon, np.nan)}
        cols["alt"] = np.where(valid, alt, np.nan) if alt is not None else np.full(len(lat), np.nan)
        cols["_fix"] = fix if fix is not None else np.where(valid, 3.0, 0.0)
        return cols

    def _origin(self) -> dict | None:
        meta = self.flight.meta
        if meta.origin is not None:
            return meta.origin
        for _name, _topic, _k, d in self._gps_sources():
            c = self._gps_columns(d)
            if c is None:
                continue
            for min_fix in (3, 2):
                idx = np.nonzero(
                    (c["_fix"] >= min_fix) & np.isfinite(c["lat"]) & np.isfinite(c["alt"])
                )[0]
                if len(idx):
                    i = idx[0]
                    meta.origin = {
                        "lat": float(c["lat"][i]),
                        "lon": float(c["lon"][i]),
                        "alt": float(c["alt"][i]),
                    }
                    return meta.origin
        # no GNSS: the EKF's own geodetic origin, if it has one
        d = self.data.get(("vehicle_local_position", 0))
        if d is not None and "ref_lat" in d:
            ok = self._ref_valid(d)
            idx = np.nonzero(ok)[0]
            if len(idx):
                i = idx[0]
                meta.origin = {
                    "lat": float(d["ref_lat"][i]),
                    "lon": float(d["ref_lon"][i]),
                    "alt": float(d["ref_alt"][i]) if "ref_alt" in d else 0.0,
                }
                return meta.origin
        return None

    @staticmethod
    def _ref_valid(d) -> np.ndarray:
        lat, lon = _f(d, "ref_lat"), _f(d, "ref_lon")
        ok = ((lat != 0) | (lon != 0)) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
        if "xy_global" in d:
            ok &= np.asarray(d["xy_global"]) != 0
        return ok

    def gps(self) -> None:
        epochs = []
        for name, topic, k, d in self._gps_sources():
            c = self._gps_columns(d)
            if c is None:
                continue
            t = self.t(d)
            cols = {"t": t, "lat": c["lat"], "lon": c["lon"], "alt": c["alt"]}
            o = self._origin()
            if o is not None:
                cols["pos_n"], cols["pos_e"], cols["pos_d"] = geodetic_to_ned(
                    c["lat"], c["lon"], c["alt"], o["lat"], o["lon"], o["alt"]
                )
            for src, dst in (
                ("vel_n_m_s", "vel_n"),
                ("vel_e_m_s", "vel_e"),
                ("vel_d_m_s", "vel_d"),
            ):
                v = _f(d, src)
                if v is not None:
                    cols[dst] = v
            units = {}
            extra = (
                ("fix_type", "fix", 1.0),
                ("satellites_used", "num_sats", 1.0),
                ("hdop", "hdop", 1.0),
                ("vdop", "vdop", 1.0),
                ("vel_m_s", "ground_speed", 1.0),
                ("cog_rad", "course", 1.0),
                ("eph", "h_acc", 1.0),
                ("epv", "v_acc", 1.0),
                ("s_variance_m_s", "s_acc", 1.0),  # despite its name: an accuracy in m/s
            )
            for src, dst, scale in extra:
                v = _f(d, src)
                if v is not None:
                    cols[dst] = v * scale
            ell = _f(d, "altitude_ellipsoid_m")
            if ell is None:
                ell = _f(d, "alt_ellipsoid")
                ell = ell * 1e-3 if ell is not None else None
            if ell is not None and np.any(ell != 0):
                cols["alt_ellipsoid"] = np.where(np.isfinite(c["lat"]), ell, np.nan)
                units["alt_ellipsoid"] = "m"
            units["vdop"] = "1"
            utc = _f(d, "time_utc_usec")
            if utc is not None:
                ok = (utc > 946684800e6) & (utc < 4102444800e6)
                if ok.any():
                    epochs.append(float(np.median(utc[ok] * 1e-6 - t[ok])))
            attrs = {"source": topic, "instance": k, "primary": name == "gps", "alt": "MSL"}
            self.add(name, cols, units=units, attrs=attrs)
        if epochs and self.flight.meta.utc_epoch is None:
            self.flight.meta.utc_epoch = epochs[0]

    def position(self) -> None:
        d = self.data.get(("vehicle_local_position", 0))
        if d is None:
            return
        xyz = [_f(d, n) for n in ("x", "y", "z")]
        if any(v is None for v in xyz):
            return
        cols = {"t": self.t(d)}
        attrs = {
            "source": "vehicle_local_position",
            "instance": 0,
            "primary": True,
            "estimate": "the EKF's fused position and velocity",
        }
        o = self._origin()
        n, e, dd = xyz
        if o is not None and "ref_lat" in d:
            # the EKF's NED frame starts at its own origin (ref_lat/lon/alt): move it to
            # meta.origin so that position and gps share one frame
            ok = self._ref_valid(d)
            if ok.any():
                ref_alt = _f(d, "ref_alt") if "ref_alt" in d else np.zeros(len(n))
                on, oe, od = geodetic_to_ned(
                    _f(d, "ref_lat"), _f(d, "ref_lon"), ref_alt, o["lat"], o["lon"], o["alt"]
                )
                n = np.where(ok, n + on, np.nan)
                e = np.where(ok, e + oe, np.nan)
                dd = np.where(ok, dd + od, np.nan)
                attrs["frame"] = "NED from meta.origin"
            else:
                attrs["frame"] = "NED from the EKF's local origin (its geodetic position unknown)"
        else:
            attrs["frame"] = "NED from the EKF's local origin (its geodetic position unknown)"
        cols.update(pos_n=n, pos_e=e, pos_d=dd)
        for src, dst in (
            ("vx", "vel_n"),
            ("vy", "vel_e"),
            ("vz", "vel_d"),
            ("heading", "yaw"),
            ("yaw", "yaw"),
        ):
            v = _f(d, src)
            if v is not None and dst not in cols:
                cols[dst] = v
        self.add("position", cols, attrs=attrs)

    def baro(self) -> None:
        found = False
        for k, d in self.instances("sensor_baro"):
            p = _f(d, "pressure")
            if p is None:
                continue
            cols = {"t": self.t(d), "pressure": _pascal(p)}
            for src, dst in (("temperature", "temperature"), ("altitude", "alt")):
                v = _f(d, src)
                if v is not None:
                    cols[dst] = v
            name = "baro" if k == 0 else f"baro_{k}"
            self.add(name, cols, attrs={"source": "sensor_baro", "instance": k, "primary": k == 0})
            found = True
        if found:
            return
        for k, d in self.instances("vehicle_air_data"):
            cols = {"t": self.t(d)}
            for src, dst in (("baro_alt_meter", "alt"), ("baro_temp_celcius", "temperature")):
                v = _f(d, src)
                if v is not None:
                    cols[dst] = v
            p = _f(d, "baro_pressure_pa")
            if p is not None:
                cols["pressure"] = _pascal(p)
            rho = _f(d, "rho")
            units = {}
            if rho is not None:
                cols["air_density"] = rho
                units["air_density"] = "kg/m^3"
            if len(cols) > 1:
                name = "baro" if k == 0 else f"baro_{k}"
                attrs = {"source": "vehicle_air_data", "instance": k, "primary": k == 0}
                self.add(name, cols, units=units, attrs=attrs)
                found = True
        if found:
            return
        d = self.data.get(("sensor_combined", 0))
        if d is None or "baro_alt_meter" not in d:
            return
        t, keep = self._relative(d, "baro_timestamp_relative")
        if t is None:
            return
        cols = {"t": t, "alt": _f(d, "baro_alt_meter")[keep]}
        if "baro_temp_celcius" in d:
            cols["temperature"] = _f(d, "baro_temp_celcius")[keep]
        self.add("baro", cols, attrs={"source": "sensor_combined", "instance": 0, "primary": True})

    def airspeed(self) -> None:
        for topic in ("airspeed", "airspeed_validated"):
            d = self.data.get((topic, 0))
            if d is None:
                continue
            ias = _f(d, "indicated_airspeed_m_s")
            if ias is None:
                continue
            cols = {"t": self.t(d), "airspeed": ias}
            tas = _f(d, "true_airspeed_m_s")
            if tas is not None:
                cols["airspeed_true"] = tas
            temp = _f(d, "air_temperature_celsius")
            if temp is not None:
                cols["temperature"] = temp
            self.add("airspeed", cols, attrs={"source": topic, "instance": 0, "primary": True})
            return

    def wind(self) -> None:
        for topic in ("wind", "wind_estimate"):
            d = self.data.get((topic, 0))
            if d is None:
                continue
            wn, we = _f(d, "windspeed_north"), _f(d, "windspeed_east")
            if wn is None or we is None:
                continue
            cols = {"t": self.t(d), "wind_n": wn, "wind_e": we}
            units = {}
            for src, dst in (("variance_north", "var_n"), ("variance_east", "var_e")):
                v = _f(d, src)
                if v is not None:
                    cols[dst] = v
                    units[dst] = "m^2/s^2"
            self.add(
                "wind_onboard",
                cols,
                units=units,
                attrs={"source": topic, "instance": 0, "primary": True},
            )
            return

    def motors(self) -> None:
        d = self.data.get(("actuator_outputs", 0))
        if d is None or "motors" in self.flight.streams:
            return
        have = 0
        while f"output[{have}]" in d:
            have += 1
        nout = _f(d, "noutputs")
        pwm = {}
        for i in range(have):
            v = _f(d, f"output[{i}]")
            if nout is not None:
                v = np.where(i < nout, v, np.nan)  # beyond this row's noutputs: not driven
            pwm[i + 1] = v
        attrs = {"instance": 0, "primary": True}
        add_motors(self.flight, self.t(d), pwm, "actuator_outputs", "px4", attrs)

    def battery(self) -> None:
        for k, d in self.instances("battery_status"):
            v = _f(d, "voltage_v", "voltage_filtered_v")
            if v is None:
                continue
            cols = {"t": self.t(d), "voltage": np.where(v > 0, v, np.nan)}
            i = _f(d, "current_a", "current_filtered_a")
            if i is not None:
                cols["current"] = np.where(i == -1, np.nan, i)  # -1: not measured
            r = _f(d, "remaining")
            units = {}
            if r is not None:
                cols["remaining"] = np.where(r < 0, np.nan, r * 100.0)  # 0..1 -> %
                units["remaining"] = "%"
            if not np.isfinite(cols["voltage"]).any():
                continue
            name = "battery" if k == 0 else f"battery_{k}"
            attrs = {"source": "battery_status", "instance": k, "primary": k == 0}
            self.add(name, cols, units=units, attrs=attrs)


def _pascal(p: np.ndarray) -> np.ndarray:
    """Pressure in Pa: sensor_baro was in mbar before PX4 v1.13 (no overlap in the ranges)."""
    finite = p[np.isfinite(p) & (p > 0)]
    if len(finite) and np.median(finite) < 2000.0:
        return p * 100.0
    return p
