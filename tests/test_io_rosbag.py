"""ROS recordings of mavros topics (windcli.io.rosbag, windcli.io.rostopic_csv).

The recordings are written here with rosbags itself from the bundled sample flight
(``sample_logs/quad_hover.bin``, 20 s of it): its streams are turned into the mavros messages
(NED -> ENU, FRD -> FLU, attitude -> a base_link->ENU quaternion, built through rotation
matrices rather than the reader's quaternion products), written as a ROS 1 bag, a ROS 2 sqlite3
bag, a ROS 2 MCAP bag and a ``rostopic echo -p`` CSV folder, read back with windcli and compared
with the originals. Known attitudes and vectors check the frame conventions on their own.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sqlite3
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import ROOT
from windcli import io
from windcli.errors import LogError
from windcli.geometry import euler_to_quat, geodetic_to_ned
from windcli.io import rosbag as rb
from windcli.io import rostopic_csv as rc

rosbags = pytest.importorskip("rosbags", reason="rosbags is in the test extra (windcli[ros])")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

SAMPLE = ROOT / "sample_logs" / "quad_hover.bin"
T0, T1 = 40.0, 60.0  # the part of the sample flight written (s)
EPOCH_NS = 1781517600 * 10**9  # the sample's utc_epoch: ROS time of its t = 0

EXTRA_MSGS = {
    **rb.MAVROS_MSGS,
    "mavros_msgs/msg/NavDataPair": "std_msgs/Header header\nfloat32 measured\nfloat32 commanded\n",
}

# ENU <-> NED (symmetric, its own inverse) and FLU <-> FRD
M_EN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
M_FF = np.diag([1.0, -1.0, -1.0])


def store(ros: int):
    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    types = {}
    for name, text in EXTRA_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


STORES = {1: store(1), 2: store(2)}


# ------------------------------------------------------------------------------ messages
class Msgs:
    """Messages to write: (topic, type, stamp ns, field dict), built once, typed per store."""

    def __init__(self):
        self.items: list[tuple[str, str, int, dict]] = []

    def add(self, topic: str, mtype: str, t_ns, fields_per_row) -> None:
        for ns, f in zip(t_ns, fields_per_row, strict=True):
            self.items.append((topic, mtype, int(ns), f))

    def t0(self) -> int:
        return min(x[2] for x in self.items)


def _ns(t) -> np.ndarray:
    return EPOCH_NS + np.round(np.asarray(t) * 1e6).astype(np.int64) * 1000


def _v3(x, y, z) -> dict:
    return {"_type": "geometry_msgs/msg/Vector3", "x": float(x), "y": float(y), "z": float(z)}


def _build(ts, mtype: str, fields: dict, stamp_ns: int, ros: int, frame: str = ""):
    """A rosbags message object from a nested field dict ('_type' names nested types); the
    header, where the type has one, is made here."""
    T = ts.types

    def make(tname, d):
        kw = {k: make(v["_type"], v) if isinstance(v, dict) else v for k, v in d.items()}
        kw.pop("_type", None)
        return T[tname](**kw)

    d = {k: v for k, v in fields.items() if k not in ("_frame", "header")}
    if "header" in {f.name for f in dataclasses.fields(T[mtype])}:
        sec, nsec = divmod(stamp_ns, 10**9)
        hdr = {"stamp": T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)}
        hdr["frame_id"] = frame
        if ros == 1:
            hdr["seq"] = 0
        d["header"] = T["std_msgs/msg/Header"](**hdr)
    return make(mtype, d)


def _imu_fields(orientation=(0.0, 0.0, 0.0, 0.0), ocov0=-1.0, gyro=(0, 0, 0), accel=(0, 0, 0)):
    cov = np.zeros(9)
    cov[0] = ocov0
    w, x, y, z = orientation
    return {
        "header": None,
        "orientation": {
            "_type": "geometry_msgs/msg/Quaternion",
            "x": float(x),
            "y": float(y),
            "z": float(z),
            "w": float(w),
        },
        "orientation_covariance": cov,
        "angular_velocity": _v3(*gyro),
        "angular_velocity_covariance": np.zeros(9),
        "linear_acceleration": _v3(*accel),
        "linear_acceleration_covariance": np.zeros(9),
    }


def _navsat(lat, lon, alt, status=0):
    cov = np.zeros(9)
    cov[0], cov[4], cov[8] = 0.49, 0.49, 1.44
    return {
        "header": None,
        "status": {"_type": "sensor_msgs/msg/NavSatStatus", "status": status, "service": 1},
        "latitude": float(lat),
        "longitude": float(lon),
        "altitude": float(alt),
        "position_covariance": cov,
        "position_covariance_type": 1,
    }


def _twist(x, y, z):
    return {
        "header": None,
        "twist": {
            "_type": "geometry_msgs/msg/Twist",
            "linear": _v3(x, y, z),
            "angular": _v3(0, 0, 0),
        },
    }


def _twist_cov(x, y, z, var_h, var_v):
    cov = np.zeros(36)
    cov[0], cov[14] = var_h, var_v
    return {
        "header": None,
        "twist": {
            "_type": "geometry_msgs/msg/TwistWithCovariance",
            "twist": {
                "_type": "geometry_msgs/msg/Twist",
                "linear": _v3(x, y, z),
                "angular": _v3(0, 0, 0),
            },
            "covariance": cov,
        },
    }


def _battery(voltage, current, fraction):
    return {
        "header": None,
        "voltage": float(voltage),
        "temperature": float("nan"),
        "current": float(current),
        "charge": float("nan"),
        "capacity": float("nan"),
        "design_capacity": float("nan"),
        "percentage": float(fraction),
        "power_supply_status": 2,
        "power_supply_health": 0,
        "power_supply_technology": 3,
        "present": True,
        "cell_voltage": np.zeros(0, np.float32),
        "cell_temperature": np.zeros(0, np.float32),
        "location": "",
        "serial_number": "",
    }


def _strip_header(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != "header"}


def q_enu_flu_from_euler(roll, pitch, yaw) -> np.ndarray:
    """FRD->NED Euler angles -> the base_link(FLU)->ENU quaternion (w, x, y, z), by matrices."""
    R_nf = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_matrix()
    R_ef = M_EN @ R_nf @ M_FF
    x, y, z, w = Rotation.from_matrix(R_ef).as_quat().T
    return np.stack([w, x, y, z], -1)


def sample_messages(sample, with_nav_airspeed=False, skip=()) -> tuple[Msgs, dict]:
    """The sample's streams as mavros messages, plus the synthetic truths (wind, HUD...)."""
    m = Msgs()
    imu = sample["imu"]
    flu = lambda a, b, c: (a, -b, -c)  # noqa: E731 - FRD -> FLU
    if "imu_raw" not in skip:
        rows = [
            _strip_header(
                _imu_fields(
                    gyro=flu(imu["gyro_x"][i], imu["gyro_y"][i], imu["gyro_z"][i]),
                    accel=flu(imu["accel_x"][i], imu["accel_y"][i], imu["accel_z"][i]),
                )
            )
            for i in range(len(imu))
        ]
        m.add("/mavros/imu/data_raw", "sensor_msgs/msg/Imu", _ns(imu.t), rows)
    att = sample["attitude"]
    q = q_enu_flu_from_euler(att["roll"], att["pitch"], att["yaw"])
    rates = np.stack([np.interp(att.t, imu.t, imu[f"gyro_{a}"]) for a in "xyz"], -1)
    rows = [_strip_header(_imu_fields(q[i], 1.0, gyro=flu(*rates[i]))) for i in range(len(att))]
    m.add("/mavros/imu/data", "sensor_msgs/msg/Imu", _ns(att.t), rows)
    mag = sample["mag"]
    rows = [
        {
            "magnetic_field": _v3(
                *(1e-4 * np.array(flu(mag["mag_x"][i], mag["mag_y"][i], mag["mag_z"][i])))
            ),
            "magnetic_field_covariance": np.zeros(9),
        }
        for i in range(len(mag))
    ]
    m.add("/mavros/imu/mag", "sensor_msgs/msg/MagneticField", _ns(mag.t), rows)
    g = sample["gps"]
    rows = [_strip_header(_navsat(g["lat"][i], g["lon"][i], g["alt"][i])) for i in range(len(g))]
    m.add("/mavros/global_position/global", "sensor_msgs/msg/NavSatFix", _ns(g.t), rows)
    rows = [
        _strip_header(_twist(g["vel_e"][i], g["vel_n"][i], -g["vel_d"][i])) for i in range(len(g))
    ]
    m.add("/mavros/global_position/raw/gps_vel", "geometry_msgs/msg/TwistStamped", _ns(g.t), rows)
    # the fused velocity: the GPS velocity smoothed, 50 ms after each fix
    fused = {a: np.convolve(g[f"vel_{a}"], np.ones(3) / 3, mode="same") for a in "ned"}
    rows = [
        _strip_header(_twist(fused["e"][i], fused["n"][i], -fused["d"][i])) for i in range(len(g))
    ]
    m.add(
        "/mavros/local_position/velocity_local",
        "geometry_msgs/msg/TwistStamped",
        _ns(g.t + 0.05),
        rows,
    )
    bat = sample["battery"]
    rows = [
        _strip_header(_battery(bat["voltage"][i], -bat["current"][i], 0.8)) for i in range(len(bat))
    ]
    m.add("/mavros/battery", "sensor_msgs/msg/BatteryState", _ns(bat.t), rows)
    mot = sample["motors"]
    pwm = np.stack([mot[f"pwm_{k}"] for k in range(1, 5)], -1).astype(np.uint16)
    rows = [{"channels": pwm[i]} for i in range(len(mot))]
    m.add("/mavros/rc/out", "mavros_msgs/msg/RCOut", _ns(mot.t), rows)

    truth = {}
    tw = np.arange(T0, T1, 0.2)
    wn, we, wd = -4.0 + np.sin(tw / 3), 6.9 + np.cos(tw / 5), 0.1 * np.sin(tw)
    truth["wind"] = (tw, wn, we, wd)
    rows = [_twist_cov(we[i], wn[i], -wd[i], 0.3, 0.05) for i in range(len(tw))]
    rows = [_strip_header(r) for r in rows]
    m.add(
        "/mavros/wind_estimation",
        "geometry_msgs/msg/TwistWithCovarianceStamped",
        _ns(tw + 0.01),
        rows,
    )
    th = np.arange(T0, T1, 0.25) + 0.02
    hud = {
        "airspeed": 8.0 + np.sin(th),
        "groundspeed": 0.5 + 0.1 * np.cos(th),
        "heading": np.round(28.0 + 2 * np.sin(th)).astype(np.int16),
        "throttle": 0.45 + 0.01 * np.sin(th),
        "altitude": 21.5 + np.sin(th / 7),
        "climb": 0.1 * np.cos(th),
    }
    truth["vfr_hud"] = (th, hud)
    rows = [{k: v[i] for k, v in hud.items()} for i in range(len(th))]
    rows = [{k: (int(v) if k == "heading" else float(v)) for k, v in r.items()} for r in rows]
    m.add("/mavros/vfr_hud", "mavros_msgs/msg/VFR_HUD", _ns(th), rows)
    if with_nav_airspeed:
        tn = np.arange(T0, T1, 0.05) + 0.03
        meas, cmd = 8.2 + 0.3 * np.sin(tn), np.full(len(tn), 8.0)
        truth["nav_airspeed"] = (tn, meas, cmd)
        rows = [{"measured": float(meas[i]), "commanded": float(cmd[i])} for i in range(len(tn))]
        m.add("/mavros/nav_info/airspeed", "mavros_msgs/msg/NavDataPair", _ns(tn), rows)
    m.items = [x for x in m.items if x[0] not in skip]
    return m, truth


# ------------------------------------------------------------------------------ writers
_FRAMES = {
    "/mavros/imu/data_raw": "base_link",
    "/mavros/imu/data": "base_link",
    "/mavros/imu/mag": "base_link",
    "/mavros/global_position/global": "base_link",
    "/mavros/global_position/raw/gps_vel": "map",
    "/mavros/local_position/velocity_local": "map",
}


def _typed(msgs: Msgs, ros: int):
    ts = STORES[ros]
    out = []
    for topic, mtype, ns, f in sorted(msgs.items, key=lambda x: (x[2], x[0])):
        frame = f.get("_frame", _FRAMES.get(topic, ""))
        out.append((topic, mtype, ns, _build(ts, mtype, f, ns, ros, frame)))
    return ts, out


def write_ros1(path, msgs: Msgs, record_offset_ns: dict | None = None):
    ts, items = _typed(msgs, 1)
    with Writer1(path) as w:
        conns = {}
        for topic, mtype, ns, obj in items:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            rec = ns + (record_offset_ns or {}).get(topic, 0)
            w.write(conns[topic], rec, ts.serialize_ros1(obj, mtype))
    return path


def write_ros2(path, msgs: Msgs, plugin=StoragePlugin.SQLITE3):
    ts, items = _typed(msgs, 2)
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, mtype, ns, obj in items:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            w.write(conns[topic], ns, ts.serialize_cdr(obj, mtype))
    return path


def _flatten(obj, prefix: str):
    """rostopic echo -p columns of a message: names and printed values."""
    names, vals = [], []
    for f in dataclasses.fields(obj):
        if f.name.startswith("__") or f.name.isupper():  # rostopic prints no constants
            continue
        v = getattr(obj, f.name)
        name = f"{prefix}.{f.name}"
        if dataclasses.is_dataclass(v):
            if type(v).__name__.endswith("Time"):
                names.append(name)
                vals.append(str(v.sec * 10**9 + v.nanosec))
            else:
                n2, v2 = _flatten(v, name)
                names += n2
                vals += v2
        elif isinstance(v, np.ndarray):
            for k, x in enumerate(v.tolist()):
                names.append(f"{name}{k}")
                vals.append(repr(x))
        elif isinstance(v, bool):
            vals.append(str(v))
            names.append(name)
        elif isinstance(v, float):
            names.append(name)
            vals.append(repr(v))
        else:
            names.append(name)
            vals.append(str(v))
    return names, vals


def write_csv(
    folder, msgs: Msgs, name=lambda topic: "flight-" + topic.strip("/").replace("/", "-")
):
    ts, items = _typed(msgs, 1)
    folder.mkdir()
    files: dict[str, list[str]] = {}
    for topic, mtype, ns, obj in items:
        obj = ts.deserialize_ros1(ts.serialize_ros1(obj, mtype), mtype)  # float32 fields
        names, vals = _flatten(obj, "field")
        lines = files.setdefault(topic, ["%time," + ",".join(names)])
        lines.append(f"{ns}," + ",".join(vals))
    for topic, lines in files.items():
        (folder / f"{name(topic)}.csv").write_text("\n".join(lines) + "\n")
    return folder


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def sample():
    f = io.read(SAMPLE)
    for s in list(f.streams.values()):
        f.add(s.select((s.t >= T0) & (s.t < T1)))
    return f


@pytest.fixture(scope="module")
def written(sample, tmp_path_factory):
    """The sample as every recording kind: kind -> (path, messages, truths)."""
    d = tmp_path_factory.mktemp("ros")
    msgs, truth = sample_messages(sample)
    out = {
        "ros1": write_ros1(d / "flight.bag", msgs),
        "ros2": write_ros2(d / "flight_ros2", msgs),
        "mcap": write_ros2(d / "flight_mcap", msgs, StoragePlugin.MCAP),
        "csv": write_csv(d / "flight_csv", msgs),
    }
    return out, msgs, truth


@pytest.fixture(scope="module", params=["ros1", "ros2", "mcap", "csv"])
def roundtrip(request, written):
    paths, msgs, truth = written
    return request.param, io.read(paths[request.param]), msgs, truth


# ------------------------------------------------------------------------------ round trip
def _close(a, b, atol=1e-9, rtol=0.0):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), atol=atol, rtol=rtol)


def test_roundtrip_clock_and_metadata(roundtrip, sample):
    kind, f, msgs, _ = roundtrip
    assert f.meta.format == ("rostopic-csv" if kind == "csv" else "rosbag")
    t0 = msgs.t0()
    assert t0 == EPOCH_NS + int(T0 * 1e9)
    assert f.meta.utc_epoch == pytest.approx(sample.meta.utc_epoch + T0, abs=1e-6)
    assert f.meta.origin == pytest.approx(
        {k: sample["gps"][k][0] for k in ("lat", "lon", "alt")}, abs=1e-12
    )
    assert len(f.meta.source_sha256) == 64
    for name in ("imu", "attitude", "mag", "gps", "battery", "motors"):
        _close(f[name].t, sample[name].t - T0)
    assert f.meta.info["ros"]["read"]["imu_raw"] == "/mavros/imu/data_raw"


def test_roundtrip_imu_mag_attitude(roundtrip, sample):
    _, f, _, _ = roundtrip
    for c in ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"):
        _close(f["imu"][c], sample["imu"][c], atol=1e-12)
    assert f["imu"].units["gyro_x"] == "rad/s"
    for c in ("mag_x", "mag_y", "mag_z"):
        _close(f["mag"][c], sample["mag"][c], atol=1e-12)
    a, s = f["attitude"], sample["attitude"]
    _close(a["roll"], s["roll"])
    _close(a["pitch"], s["pitch"])
    _close(np.angle(np.exp(1j * (a["yaw"] - s["yaw"]))), 0.0)
    q = np.stack([a[k] for k in ("qw", "qx", "qy", "qz")], -1)
    qs = euler_to_quat(s["roll"], s["pitch"], s["yaw"])
    _close(np.abs(np.sum(q * qs, axis=-1)), 1.0)  # the same rotation (q and -q alike)
    assert np.all(a["qw"] >= 0)  # of the two, the one with a positive scalar part
    for c, axis in (("roll_rate", "x"), ("pitch_rate", "y"), ("yaw_rate", "z")):
        _close(a[c], np.interp(s.t, sample["imu"].t, sample["imu"][f"gyro_{axis}"]), atol=1e-12)


def test_roundtrip_gps_and_position(roundtrip, sample):
    _, f, _, _ = roundtrip
    g, s = f["gps"], sample["gps"]
    for c in ("lat", "lon", "alt", "vel_n", "vel_e", "vel_d"):
        _close(g[c], s[c], atol=1e-12)
    _close(g["ground_speed"], s["ground_speed"], rtol=1e-6)
    _close(np.angle(np.exp(1j * (g["course"] - s["course"]))), 0.0, atol=1e-6)
    o = f.meta.origin
    pn, pe, pd = geodetic_to_ned(s["lat"], s["lon"], s["alt"], o["lat"], o["lon"], o["alt"])
    _close(g["pos_n"], pn)
    _close(g["pos_e"], pe)
    _close(g["pos_d"], pd)
    assert "fix" not in g and np.all(g["nav_status"] == 0)
    _close(g["h_acc"], 0.7)
    _close(g["v_acc"], 1.2)
    p = f["position"]
    _close(p.t, s.t - T0 + 0.05)
    _close(p["vel_n"], np.convolve(s["vel_n"], np.ones(3) / 3, mode="same"), atol=1e-12)
    _close(p["vel_d"], np.convolve(s["vel_d"], np.ones(3) / 3, mode="same"), atol=1e-12)


def test_roundtrip_power_wind_hud(roundtrip, sample):
    _, f, _, truth = roundtrip
    b, s = f["battery"], sample["battery"]
    # float32 fields: the sample's DataFlash values are float32 themselves
    _close(b["voltage"], s["voltage"], rtol=1e-7)
    _close(b["current"], s["current"], rtol=1e-7)
    _close(b["remaining"], 80.0, atol=1e-4)
    m, sm = f["motors"], sample["motors"]
    for k in range(1, 5):
        _close(m[f"pwm_{k}"], sm[f"pwm_{k}"], atol=0)
        _close(m[f"cmd_{k}"], sm[f"cmd_{k}"], atol=1e-12)
    tw, wn, we, wd = truth["wind"]
    w = f["wind_onboard"]
    _close(w.t, tw - T0 + 0.01)
    _close(w["wind_n"], wn, atol=1e-12)
    _close(w["wind_e"], we, atol=1e-12)
    _close(w["wind_d"], wd, atol=1e-12)
    _close(w["var_horiz"], 0.3)
    th, hud = truth["vfr_hud"]
    a = f["airspeed"]
    _close(a.t, th - T0)
    f32 = lambda x: np.asarray(x, np.float32).astype(np.float64)  # noqa: E731
    _close(a["airspeed"], f32(hud["airspeed"]), atol=0)
    _close(a["ground_speed"], f32(hud["groundspeed"]), atol=0)
    _close(a["throttle"], f32(hud["throttle"]), atol=0)
    _close(a["alt"], f32(hud["altitude"]), atol=0)
    _close(a["climb"], f32(hud["climb"]), atol=0)
    _close(a["heading"], np.radians(hud["heading"].astype(float)), atol=1e-12)
    assert a.units["heading"] == "rad"


def test_roundtrip_has_the_dataflash_streams_and_columns(roundtrip, sample):
    """The streams and the columns the filters use have the DataFlash reader's names."""
    _, f, _, _ = roundtrip
    need = {
        "imu": [f"{k}_{a}" for k in ("gyro", "accel") for a in "xyz"],
        "attitude": ["roll", "pitch", "yaw"],
        "mag": ["mag_x", "mag_y", "mag_z"],
        "gps": ["lat", "lon", "alt", "vel_n", "vel_e", "vel_d", "pos_n", "pos_e", "pos_d"],
        "battery": ["voltage", "current"],
        "motors": ["pwm_1", "pwm_2", "pwm_3", "pwm_4", "cmd_1", "cmd_4"],
    }
    for name, cols in need.items():
        assert set(cols) <= set(f[name].columns), name
        assert set(cols) <= set(sample[name].columns), name
        for c in cols:
            assert f[name].units[c] == sample[name].units[c], (name, c)


# ------------------------------------------------------------------------------ frames
def _known_frames() -> Msgs:
    """Known attitudes and vectors at 1 s intervals."""
    m = Msgs()
    d = math.radians
    quats = [
        (1.0, 0.0, 0.0, 0.0),  # base_link level, facing east -> yaw +90 deg
        (-math.cos(d(45)), 0.0, 0.0, -math.sin(d(45))),  # turned 90 deg left: facing north
        (math.cos(d(-5)), 0.0, math.sin(d(-5)), 0.0),  # facing east, nose up 10 deg
        (math.cos(d(10)), math.sin(d(10)), 0.0, 0.0),  # facing east, right wing down 20 deg
    ]
    t = np.arange(4) * 1.0 + 100.0
    m.add(
        "/mavros/imu/data",
        "sensor_msgs/msg/Imu",
        _ns(t),
        [_strip_header(_imu_fields(q, 1.0, gyro=(0.1, 0.2, 0.3))) for q in quats],
    )
    raw = [_strip_header(_imu_fields(gyro=(0.1, 0.2, 0.3), accel=(0.5, 0.0, 9.81)))] * 4
    m.add("/mavros/imu/data_raw", "sensor_msgs/msg/Imu", _ns(t), raw)
    mag = [{"magnetic_field": _v3(2e-5, 1e-5, -4e-5), "magnetic_field_covariance": np.zeros(9)}]
    m.add("/mavros/imu/mag", "sensor_msgs/msg/MagneticField", _ns(t), mag * 4)
    fixes = [_strip_header(_navsat(52.0, 4.37, 10.0))] * 4
    m.add("/mavros/global_position/global", "sensor_msgs/msg/NavSatFix", _ns(t), fixes)
    vel = [_twist(1.0, 0.0, 0.0), _twist(0.0, 2.0, 0.5), _twist(-1.0, 0.0, 0.0), _twist(0, 0, 0)]
    m.add(
        "/mavros/global_position/raw/gps_vel",
        "geometry_msgs/msg/TwistStamped",
        _ns(t),
        [_strip_header(v) for v in vel],
    )
    wind = [_strip_header(_twist_cov(3.0, -1.0, 0.2, -1.0, 0.0))] * 4
    m.add("/mavros/wind_estimation", "geometry_msgs/msg/TwistWithCovarianceStamped", _ns(t), wind)
    m.add(
        "/mavros/battery",
        "sensor_msgs/msg/BatteryState",
        _ns(t),
        [_strip_header(_battery(24.0, -5.0, 0.5))] * 4,
    )
    return m


@pytest.fixture(scope="module", params=["ros1", "csv"])
def frames(request, tmp_path_factory):
    d = tmp_path_factory.mktemp("frames")
    m = _known_frames()
    path = write_ros1(d / "f.bag", m) if request.param == "ros1" else write_csv(d / "f", m)
    return io.read(path)


def test_known_attitudes(frames):
    a = frames["attitude"]
    d = np.radians
    _close(a["yaw"], d([90.0, 0.0, 90.0, 90.0]), atol=1e-12)
    _close(a["pitch"], d([0.0, 0.0, 10.0, 0.0]), atol=1e-12)
    _close(a["roll"], d([0.0, 0.0, 0.0, 20.0]), atol=1e-12)
    _close(a["roll_rate"], 0.1)  # FLU (0.1, 0.2, 0.3) rad/s -> FRD (0.1, -0.2, -0.3)
    _close(a["pitch_rate"], -0.2)
    _close(a["yaw_rate"], -0.3)
    assert np.all(a["qw"] >= 0)  # q and -q are one attitude: the positive scalar part is kept
    # the FRD -> NED quaternion of yaw +90 deg
    _close([a["qw"][0], a["qx"][0], a["qy"][0], a["qz"][0]], [math.sqrt(0.5), 0, 0, math.sqrt(0.5)])


def test_known_body_and_world_vectors(frames):
    i = frames["imu"]
    _close(i["gyro_x"], 0.1)
    _close(i["gyro_y"], -0.2)
    _close(i["gyro_z"], -0.3)
    _close(i["accel_x"], 0.5)
    _close(i["accel_z"], -9.81)  # at rest: the specific force points up, -g along FRD z
    m = frames["mag"]
    _close(m["mag_x"], 0.2, atol=1e-12)  # 2e-5 T = 0.2 gauss
    _close(m["mag_y"], -0.1, atol=1e-12)
    _close(m["mag_z"], 0.4, atol=1e-12)
    g = frames["gps"]
    _close(g["vel_e"], [1.0, 0.0, -1.0, 0.0])  # ENU x = east
    _close(g["vel_n"], [0.0, 2.0, 0.0, 0.0])  # ENU y = north
    _close(g["vel_d"], [0.0, -0.5, 0.0, 0.0])  # ENU z = up
    _close(g["course"][:3], np.radians([90.0, 0.0, 270.0]))
    w = frames["wind_onboard"]
    _close(w["wind_n"], -1.0)
    _close(w["wind_e"], 3.0)
    _close(w["wind_d"], -0.2)
    assert "var_horiz" not in w  # ArduPilot through mavros: covariance unknown (-1)
    _close(frames["battery"]["current"], 5.0)  # BatteryState: negative while discharging


def test_frame_conversion_helpers_invert_the_test_writers():
    rng = np.random.default_rng(3)
    r, p, y = rng.uniform(-1, 1, 50), rng.uniform(-1.4, 1.4, 50), rng.uniform(-3, 3, 50)
    qn = rb.enu_flu_to_ned_frd(q_enu_flu_from_euler(r, p, y))
    qs = euler_to_quat(r, p, y)
    _close(np.abs(np.sum(qn * qs, axis=-1)), 1.0, atol=1e-12)
    v = rng.normal(size=(3, 50))
    _close(np.stack(rb.world_to_ned(*(M_EN @ v), "map")), v, atol=1e-15)
    _close(np.stack(rb.body_to_frd(*(M_FF @ v), "base_link")), v, atol=1e-15)
    _close(np.stack(rb.world_to_ned(*v, "map_ned")), v, atol=0)  # already NED
    _close(np.stack(rb.body_to_frd(*v, "aircraft")), v, atol=0)  # already FRD


# ------------------------------------------------------------------------------ detection
def test_detection_picks_the_ros_formats(written, tmp_path):
    paths, _, _ = written
    assert io.detect(paths["ros1"]) == "rosbag"
    assert io.detect(paths["ros2"]) == "rosbag"  # the bag folder
    assert io.detect(paths["mcap"]) == "rosbag"
    assert io.detect(next(paths["ros2"].glob("*.db3"))) == "rosbag"
    assert io.detect(next(paths["mcap"].glob("*.mcap"))) == "rosbag"
    assert io.detect(paths["csv"]) == "rostopic-csv"
    one = next(paths["csv"].glob("*imu-data_raw.csv"))
    assert io.detect(one) == "rostopic-csv"
    renamed = tmp_path / "flight.dat"  # the content decides, not the name
    renamed.write_bytes(paths["ros1"].read_bytes())
    assert io.detect(renamed) == "rosbag"
    assert len(io.read(renamed)["imu"]) == len(io.read(paths["ros1"])["imu"])


def test_detection_leaves_other_files_alone(tmp_path):
    for log, fmt in (
        (SAMPLE, "dataflash"),
        (ROOT / "sample_logs" / "quad_hover_trisonica.txt", "trisonica"),
        (ROOT / "sample_logs" / "fixedwing_survey.data", "paparazzi"),
    ):
        head = log.read_bytes()[: io.HEAD_BYTES]
        assert rb.detect(log, head) == 0 and rc.detect(log, head) == 0
        assert io.detect(log) == fmt
    db = tmp_path / "other.db3"  # an sqlite database that is not a rosbag2
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE things(id INTEGER)")
    con.commit()
    con.close()
    assert rb.detect(db, db.read_bytes()[:4096]) == 0
    plain = tmp_path / "plain.csv"
    plain.write_text("time,u,v\n1,2,3\n")
    assert rc.detect(plain, plain.read_bytes()) == 0
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / "notes.txt").write_text("nothing here\n")
    with pytest.raises(LogError, match="is a folder, not a log file"):
        io.read(folder)
    with pytest.raises(LogError, match="is a folder"):
        io.read(tmp_path / "folder", format="dataflash")


# ------------------------------------------------------------------------------ bad input
def test_truncated_bags_give_one_line_naming_the_file(written, tmp_path):
    paths, _, _ = written
    cases = {
        "cut.bag": paths["ros1"].read_bytes(),
        "cut.db3": next(paths["ros2"].glob("*.db3")).read_bytes(),
        "cut.mcap": next(paths["mcap"].glob("*.mcap")).read_bytes(),
    }
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data[: len(data) // 2])
        with pytest.raises(LogError) as e:
            io.read(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(LogError, match="rosbag reindex"):
        io.read(tmp_path / "cut.bag")
    folder = tmp_path / "folder_bag"  # a ROS 2 bag folder whose metadata.yaml is cut off
    shutil.copytree(paths["ros2"], folder)
    meta = folder / "metadata.yaml"
    meta.write_text(meta.read_text()[:300])
    with pytest.raises(LogError) as e:
        io.read(folder)
    assert str(folder) in str(e.value) and "\n" not in str(e.value)
    # a recording killed before rosbag wrote its index: the header's index_pos is still 0
    data = bytearray(cases["cut.bag"])
    i = data.index(b"index_pos=") + len(b"index_pos=")
    data[i : i + 8] = bytes(8)
    p = tmp_path / "killed.bag"
    p.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(LogError, match="without its index.*rosbag reindex"):
        io.read(p)


def test_bag_without_known_topics(tmp_path):
    m = Msgs()
    m.add("/camera/imu", "sensor_msgs/msg/Imu", _ns([1.0, 2.0]), [_strip_header(_imu_fields())] * 2)
    p = write_ros1(tmp_path / "other.bag", m)
    with pytest.raises(LogError, match="none of the mavros topics") as e:
        io.read(p)
    assert str(p) in str(e.value) and "/camera/imu" in str(e.value)


def test_wrong_type_on_a_known_topic_is_reported(tmp_path):
    m = _known_frames()
    m.items = [x for x in m.items if x[0] != "/mavros/imu/mag"]
    m.add("/mavros/imu/mag", "geometry_msgs/msg/TwistStamped", _ns([100.0]), [_twist(1, 2, 3)])
    f = io.read(write_ros1(tmp_path / "f.bag", m))
    assert "mag" not in f
    assert any("/mavros/imu/mag is a geometry_msgs/msg/TwistStamped" in w for w in f.meta.warnings)


def test_missing_imu_topic_reads_with_a_warning(sample, tmp_path):
    msgs, _ = sample_messages(sample, skip=("/mavros/imu/data_raw",))
    f = io.read(write_ros1(tmp_path / "noimu.bag", msgs))
    assert "imu" not in f
    assert {"attitude", "mag", "gps", "battery", "motors"} <= set(f.streams)
    warn = [w for w in f.meta.warnings if "not in the recording" in w]
    assert len(warn) == 1 and "/mavros/imu/data_raw (imu)" in warn[0]
    assert "/mavros/imu/mag" not in warn[0]


def test_without_rosbags_the_error_says_what_to_install(written, monkeypatch):
    paths, _, _ = written
    for mod in [m for m in sys.modules if m == "rosbags" or m.startswith("rosbags.")]:
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(LogError, match=r"windcli\[ros\]") as e:
        io.read(paths["ros1"])
    assert str(paths["ros1"]) in str(e.value)


# ------------------------------------------------------------------------------ quirks
def test_mavros_milligauss_scaling_is_recognised(tmp_path):
    m = _known_frames()
    for k, (topic, mtype, ns, f) in enumerate(m.items):
        if topic == "/mavros/imu/mag":  # ArduPilot mgauss * 1000 (mavros MILLIT_TO_TESLA)
            f = {**f, "magnetic_field": _v3(200.0 * 1e3, 100.0 * 1e3, -400.0 * 1e3)}
            m.items[k] = (topic, mtype, ns, f)
    f = io.read(write_ros1(tmp_path / "f.bag", m))
    _close(f["mag"]["mag_x"], 0.2, atol=1e-12)
    _close(f["mag"]["mag_z"], 0.4, atol=1e-12)
    assert any("MILLIT" not in w and "milligauss by 1000" in w for w in f.meta.warnings)


def test_zero_vertical_gps_velocity_is_not_a_measurement(tmp_path):
    m = _known_frames()
    for k, (topic, mtype, ns, _f) in enumerate(m.items):
        if topic.endswith("gps_vel"):  # GPS_RAW_INT through mavros: z is always 0
            m.items[k] = (topic, mtype, ns, _twist(1.0, 2.0, 0.0))
    f = io.read(write_ros1(tmp_path / "f.bag", m))
    assert "vel_d" not in f["gps"] and "vel_n" in f["gps"]
    _close(f["gps"]["vel_n"], 2.0)
    assert any("no vel_d" in w for w in f.meta.warnings)


def test_stamps_on_another_clock_take_the_recording_time(tmp_path):
    m = _known_frames()
    for k, (topic, mtype, ns, f) in enumerate(m.items):
        if topic == "/mavros/battery":  # stamped with the autopilot's boot time
            m.items[k] = (topic, mtype, 12_000_000_000 + (ns - EPOCH_NS), f)
    offset = {"/mavros/battery": EPOCH_NS - 12_000_000_000}
    f = io.read(write_ros1(tmp_path / "f.bag", m, record_offset_ns=offset))
    _close(f["battery"].t, f["imu"].t)  # placed by the recording times
    assert f.meta.utc_epoch == pytest.approx(EPOCH_NS * 1e-9 + 100.0)
    assert any("/mavros/battery: header stamps are" in w for w in f.meta.warnings)


def test_old_mavros_wind_points_from(tmp_path):
    m = _known_frames()
    m.items = [x for x in m.items if x[0] != "/mavros/wind_estimation"]
    # old vfr_hud plugin: (speed sin(from), speed cos(from), speed_z): wind FROM the north-east
    s, frm = 2.0, math.radians(45.0)
    old = _strip_header(_twist(s * math.sin(frm), s * math.cos(frm), 0.3))
    m.add("/mavros/wind_estimation", "geometry_msgs/msg/TwistStamped", _ns([100.0]), [old])
    f = io.read(write_ros1(tmp_path / "f.bag", m))
    w = f["wind_onboard"]
    _close(w["wind_n"], -s * math.cos(frm))  # blowing TO the south-west
    _close(w["wind_e"], -s * math.sin(frm))
    _close(w["wind_d"], 0.3)
    assert any("comes FROM" in x for x in f.meta.warnings)


def test_ros2_bag_without_definitions_uses_the_bundled_ones(sample, tmp_path):
    """rosbag2 before Iron stores no message definitions: Humble's and mavros_msgs' are used."""
    msgs, truth = sample_messages(sample)
    folder = write_ros2(tmp_path / "humble", msgs)
    db = next(folder.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()
    f = io.read(db)
    assert len(f["imu"]) == len(sample["imu"])
    _close(f["motors"]["pwm_1"], sample["motors"]["pwm_1"], atol=0)  # mavros_msgs/RCOut
    _close(f["airspeed"]["airspeed"], np.float32(truth["vfr_hud"][1]["airspeed"]), atol=0)


def test_nav_info_airspeed_takes_the_airspeed_stream(sample, tmp_path):
    msgs, truth = sample_messages(sample, with_nav_airspeed=True)
    f = io.read(write_ros1(tmp_path / "alfa.bag", msgs))
    tn, meas, cmd = truth["nav_airspeed"]
    _close(f["airspeed"].t, tn - T0)
    _close(f["airspeed"]["airspeed"], np.float32(meas), atol=0)
    _close(f["airspeed"]["airspeed_cmd"], cmd, atol=0)
    assert f["airspeed"].attrs["source"] == "/mavros/nav_info/airspeed"
    assert f["vfr_hud"].attrs["source"] == "/mavros/vfr_hud"


def test_csv_file_names_and_columns_tell_the_topic(tmp_path):
    m = _known_frames()
    tn = np.arange(4) + 100.0
    pair = [{"measured": 9.5, "commanded": 9.0}] * 4
    m.add("/mavros/nav_info/airspeed", "mavros_msgs/msg/NavDataPair", _ns(tn), pair)
    names = {
        "/mavros/nav_info/airspeed": "_slash_mavros_slash_nav_info_slash_airspeed",
        "/mavros/imu/data_raw": "raw imu export",  # no topic in the name: an Imu, 'raw'
        "/mavros/imu/data": "attitude_export",  # no topic in the name: an Imu -> imu/data
        "/mavros/imu/mag": "imu_mag",
        "/mavros/global_position/global": "gps position",  # a NavSatFix -> global
        "/mavros/global_position/raw/gps_vel": "gps_vel",
        "/mavros/wind_estimation": "run3.mavros.wind_estimation",
        "/mavros/battery": "power",  # a BatteryState
    }
    folder = write_csv(tmp_path / "csv", m, name=lambda t: names[t])
    (folder / "README.txt").write_text("not an export\n")
    f = io.read(folder)
    read = f.meta.info["ros"]["read"]
    assert read == {
        "nav_airspeed": "/mavros/nav_info/airspeed",
        "imu_raw": "/mavros/imu/data_raw",
        "imu": "/mavros/imu/data",
        "mag": "/mavros/imu/mag",
        "fix": "/mavros/global_position/global",
        "gps_vel": "/mavros/global_position/raw/gps_vel",
        "wind": "/mavros/wind_estimation",
        "battery": "/mavros/battery",
    }
    _close(f["attitude"]["yaw"][0], math.pi / 2)
    _close(f["imu"]["accel_z"], -9.81)
    _close(f["airspeed"]["airspeed"], 9.5)
    assert f.meta.info["ros"]["files"]["/mavros/battery"] == "power.csv"
    assert any("raw imu export.csv: its name names no mavros topic" in w for w in f.meta.warnings)


def test_csv_damaged_lines_are_skipped_and_counted(tmp_path):
    folder = write_csv(tmp_path / "csv", _known_frames())
    p = next(folder.glob("*imu-data_raw.csv"))
    lines = p.read_text().splitlines()
    lines[2] = lines[2][: len(lines[2]) // 3]  # a cut line: too few fields
    p.write_text("\n".join(lines) + "\n")
    f = io.read(folder)
    assert len(f["imu"]) == 3
    assert f.meta.skipped_records == 1
    assert any("1 damaged line" in w for w in f.meta.warnings)


def test_no_fix_rows_have_no_position_and_raw_fix_comes_first(tmp_path):
    m = _known_frames()
    t = 100.0 + np.arange(4)
    for k, (topic, mtype, ns, _f) in enumerate(m.items):
        if topic == "/mavros/global_position/global" and ns == _ns([100.0])[0]:
            m.items[k] = (topic, mtype, ns, _strip_header(_navsat(52.1, 4.3, 9.0, status=-1)))
    f = io.read(write_ros1(tmp_path / "global.bag", m))
    g = f["gps"]
    assert np.isnan(g["lat"][0]) and np.isnan(g["pos_n"][0]) and g["nav_status"][0] == -1
    _close(g["lat"][1:], 52.0, atol=0)
    assert f.meta.origin == {"lat": 52.0, "lon": 4.37, "alt": 10.0}
    assert "fused" in g.attrs["position"]
    # the receiver's fix, when recorded, gives the gps rows; gps_vel is interpolated onto them
    fixes = [_strip_header(_navsat(52.001, 4.371, 12.0))] * 4
    m.add("/mavros/global_position/raw/fix", "sensor_msgs/msg/NavSatFix", _ns(t + 0.25), fixes)
    f = io.read(write_ros1(tmp_path / "raw.bag", m))
    g = f["gps"]
    assert g.attrs["source"] == "/mavros/global_position/raw/fix"
    _close(g["lat"], 52.001, atol=0)
    _close(g.t, [0.25, 1.25, 2.25, 3.25])
    # gps_vel east: 1, 0, -1, 0 at 100..103 s -> a quarter of the way between neighbours
    _close(g["vel_e"][:3], [0.75, -0.25, -0.75])
    assert np.isnan(g["vel_e"][3])  # after the last velocity sample: none
    assert "global_position/global" not in str(f.meta.warnings)  # raw/fix stands in for it


def test_gps_velocity_is_not_bridged_across_a_gap(tmp_path):
    m = _known_frames()
    m.items = [x for x in m.items if not x[0].endswith("gps_vel")]
    vt = np.array([99.0, 99.5, 101.0, 101.5, 102.4])  # 1.5 s without a velocity before 101 s
    vel = [_strip_header(_twist(e, 0.0, 0.1)) for e in (1.0, 2.0, 4.0, 6.0, 8.0)]
    m.add("/mavros/global_position/raw/gps_vel", "geometry_msgs/msg/TwistStamped", _ns(vt), vel)
    f = io.read(write_ros1(tmp_path / "gap.bag", m))
    g = f["gps"]  # fixes at 100..103 s
    assert np.isnan(g["vel_e"][0])  # 99.5 -> 101.0 is more than 1 s
    _close(g["vel_e"][1:3], [4.0, 6.0 + 2.0 * (0.5 / 0.9)])  # exact at 101, then linear
    assert np.isnan(g["vel_e"][3])


def test_estimate_runs_unchanged_on_a_ros_flight(written, sample):
    """The same filter on the ROS 1 bag and on the DataFlash sample gives the same wind."""
    from windcli.estimate import estimate

    paths, _, _ = written
    cal = ROOT / "calibration" / "sk8_paper.toml"
    ros = estimate(io.read(paths["ros1"]), cal, filters=["iekf"])["iekf"]
    ref = estimate(sample, cal, filters=["iekf"])["iekf"]
    _close(ros.t, ref.t - T0, atol=1e-9)
    for c in ("wind_n", "wind_e"):
        assert np.isfinite(ros[c]).all()
        _close(ros[c], ref[c], atol=1e-6)


def test_csv_files_of_other_topics_are_not_guessed(tmp_path):
    """ALFA-like folders hold many more topics: a NavDataPair roll or an Odometry must not be
    taken for the airspeed or the wind because their columns look alike."""
    m = Msgs()
    tn = np.arange(3) + 100.0
    m.add(
        "/mavros/nav_info/roll",
        "mavros_msgs/msg/NavDataPair",
        _ns(tn),
        [{"measured": 0.1, "commanded": 0.2}] * 3,
    )
    folder = write_csv(tmp_path / "alfa", _known_frames())
    write_csv(tmp_path / "extra", m)
    for p in (tmp_path / "extra").iterdir():
        p.rename(folder / p.name)
    odom = ["%time", "field.header.seq", "field.header.stamp", "field.header.frame_id"]
    odom += ["field.child_frame_id"] + [f"field.pose.pose.position.{a}" for a in "xyz"]
    odom += [f"field.twist.twist.linear.{a}" for a in "xyz"]
    odom += [f"field.twist.covariance{k}" for k in range(36)]
    row = [str(_ns([100.0])[0]), "1", str(_ns([100.0])[0]), "map", "base_link"] + ["0.5"] * 42
    (folder / "odometry.csv").write_text(",".join(odom) + "\n" + ",".join(row) + "\n")
    (folder / "flight-mavros-wind_estimation.csv").unlink()
    f = io.read(folder)
    assert "airspeed" not in f and "wind_onboard" not in f
    assert set(f.meta.info["files_not_read"]) == {"flight-mavros-nav_info-roll.csv", "odometry.csv"}


def test_csv_time_stamps_and_a_single_export(written, sample):
    ns = rc._nanoseconds(["1781517640000000001", " 1781517640.25 ", "1781517640.123456789", "x"])
    assert ns.tolist() == [1781517640000000001, 1781517640250000000, 1781517640123456789, 0]
    paths, _, _ = written
    one = next(paths["csv"].glob("*imu-data_raw.csv"))
    f = io.read(one)
    assert list(f.streams) == ["imu"]
    _close(f["imu"]["gyro_y"], sample["imu"]["gyro_y"], atol=1e-12)
    assert f.meta.source_sha256 == io.sha256_file(one)
    assert any("/mavros/imu/mag (mag)" in w for w in f.meta.warnings)


def test_csv_an_unreadable_fix_status_stays_missing(tmp_path):
    """The fuzz campaign (rostopic-csv case 741): a NaN NavSatFix status was cast to int64's
    minimum, -9223372036854775808, as if the receiver had said so."""
    folder = write_csv(tmp_path / "csv", _known_frames())
    p = next(folder.glob("*global_position-global.csv"))
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    k = head.index("field.status.status")
    row = lines[2].split(",")
    row[k] = "nan"
    lines[2] = ",".join(row)
    p.write_text("\n".join(lines) + "\n")
    g = io.read(folder)["gps"]
    assert np.isnan(g["nav_status"][1]) and np.all(g["nav_status"][[0, 2, 3]] == 0)
