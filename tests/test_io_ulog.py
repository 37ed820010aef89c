"""The PX4 ULog reader: the real AUAV-X2.1 log, synthetic logs of other PX4 versions, damage."""

from __future__ import annotations

import math
import struct
from collections import Counter

import numpy as np
import pytest

import windcli.io as wio
from conftest import real_log
from windcli.errors import LogError
from windcli.flight import Flight
from windcli.geometry import euler_to_quat
from windcli.io import ulog

REAL = "px4/quad_auav_x21.ulg"


# ------------------------------------------------------------------------------ writer
_CODES = {
    "uint64_t": "Q",
    "int64_t": "q",
    "uint32_t": "I",
    "int32_t": "i",
    "uint16_t": "H",
    "int16_t": "h",
    "uint8_t": "B",
    "int8_t": "b",
    "float": "f",
    "double": "d",
    "bool": "?",
}


class ULogWriter:
    """A minimal ULog writer: header, info, formats, parameters, then subscriptions and data."""

    def __init__(self, path):
        self.path = path
        self.f = open(path, "wb")
        self.f.write(ulog.MAGIC + b"\x01" + struct.pack("<Q", 1000))
        self.formats: dict[str, str] = {}
        self.ids: dict[tuple[str, int], int] = {}

    def _msg(self, kind: str, payload: bytes):
        self.f.write(struct.pack("<HB", len(payload), ord(kind)) + payload)

    def info(self, key: str, value: str):
        k = f"char[{len(value)}] {key}".encode()
        self._msg("I", bytes([len(k)]) + k + value.encode())

    def param(self, name: str, value):
        if isinstance(value, int):
            k, v = f"int32_t {name}".encode(), struct.pack("<i", value)
        else:
            k, v = f"float {name}".encode(), struct.pack("<f", value)
        self._msg("P", bytes([len(k)]) + k + v)

    def format(self, name: str, fields: list[tuple[str, str]]):
        """fields: (type, name), type may be an array like float[4]; timestamp comes first."""
        fields = [("uint64_t", "timestamp")] + fields
        self.formats[name] = "".join(
            _CODES[t.split("[")[0]] * (int(t.split("[")[1][:-1]) if "[" in t else 1)
            for t, _ in fields
        )
        self._msg("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())

    def subscribe(self, name: str, multi_id: int = 0):
        msg_id = len(self.ids)
        self.ids[(name, multi_id)] = msg_id
        self._msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())

    def data(self, name: str, t_us: int, *values, multi_id: int = 0):
        payload = struct.pack("<" + self.formats[name], t_us, *values)
        self._msg("D", struct.pack("<H", self.ids[(name, multi_id)]) + payload)

    def close(self):
        self.f.close()
        return self.path


def synthetic(path, *, new_gps=True, baro_mbar=False, n=50, mav_type=1):
    """A fixed-wing log with GPS, baro, airspeed, wind, battery and two magnetometers."""
    w = ULogWriter(path)
    w.info("ver_hw", "TEST_BOARD")
    w.info("sys_name", "PX4")
    gps_fields = (
        [("double", "latitude_deg"), ("double", "longitude_deg"), ("double", "altitude_msl_m")]
        if new_gps
        else [("int32_t", "lat"), ("int32_t", "lon"), ("int32_t", "alt")]
    )
    w.format(
        "sensor_gps",
        [
            ("uint64_t", "time_utc_usec"),
            *gps_fields,
            ("float", "vel_n_m_s"),
            ("float", "vel_e_m_s"),
            ("float", "vel_d_m_s"),
            ("float", "eph"),
            ("uint8_t", "fix_type"),
            ("uint8_t", "satellites_used"),
        ],
    )
    w.format("sensor_baro", [("float", "pressure"), ("float", "temperature")])
    w.format("sensor_mag", [("float", "x"), ("float", "y"), ("float", "z")])
    w.format("airspeed", [("float", "indicated_airspeed_m_s"), ("float", "true_airspeed_m_s")])
    w.format("wind", [("float", "windspeed_north"), ("float", "windspeed_east")])
    w.format("battery_status", [("float", "voltage_v"), ("float", "current_a")])
    w.format("vehicle_attitude", [("float[4]", "q")])
    w.format(
        "vehicle_local_position",
        [
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("float", "vx"),
            ("float", "vy"),
            ("float", "vz"),
            ("double", "ref_lat"),
            ("double", "ref_lon"),
            ("float", "ref_alt"),
            ("bool", "xy_global"),
        ],
    )
    w.param("MAV_TYPE", mav_type)
    w.param("FW_AIRSPD_TRIM", 15.0)
    for name in (
        "sensor_gps",
        "sensor_baro",
        "airspeed",
        "wind",
        "battery_status",
        "vehicle_attitude",
        "vehicle_local_position",
    ):
        w.subscribe(name)
    w.subscribe("sensor_mag", 0)
    w.subscribe("sensor_mag", 1)
    utc0 = 1_650_000_000_000_000
    q = euler_to_quat(0.1, -0.2, 2.0)
    for i in range(n):
        t = 5_000_000 + 100_000 * i
        lat, lon, alt = 47.0 + 1e-5 * i, 8.0, 500.0
        g = (lat, lon, alt) if new_gps else (int(lat * 1e7), int(lon * 1e7), int(alt * 1000))
        fix = 3 if i >= 2 else 0
        w.data("sensor_gps", t, utc0 + t - 80_000 if i else 0, *g, 1.1, 0.0, -0.5, 2.0, fix, 9)
        p = 95000.0 - i
        w.data("sensor_baro", t + 1000, p / 100 if baro_mbar else p, 25.0)
        w.data("sensor_mag", t + 2000, 0.2, 0.0, 0.4, multi_id=0)
        w.data("sensor_mag", t + 3000, 0.21, 0.01, 0.41, multi_id=1)
        w.data("airspeed", t + 4000, 14.0, 14.7)
        w.data("wind", t + 5000, -3.0, 1.5)
        w.data("battery_status", t + 6000, 16.4, 12.0 if i else -1.0)
        w.data("vehicle_attitude", t + 7000, *q)
        w.data(
            "vehicle_local_position",
            t + 8000,
            1.0 * i,
            2.0,
            -3.0,
            1.0,
            0.0,
            0.5,
            47.0,
            8.0,
            490.0,
            True,
        )
    return w.close()


# ------------------------------------------------------------------------------ real log
@pytest.fixture(scope="module")
def real():
    from pyulog import ULog

    path = real_log(REAL)
    return wio.read(path), ULog(str(path))


def ds(u, name, multi_id=0):
    return u.get_dataset(name, multi_id).data


def test_real_counts_and_values(real):
    f, u = real
    assert list(f.streams) == ["imu", "mag", "attitude", "position", "motors"]
    assert f.meta.warnings == [] and f.meta.skipped_records == 0
    sc = ds(u, "sensor_combined")
    imu = f["imu"]
    assert len(imu) == len(sc["timestamp"]) == 17070
    np.testing.assert_array_equal(imu.t, sc["timestamp"] * 1e-6)
    for i, a in enumerate("xyz"):
        np.testing.assert_array_equal(imu[f"gyro_{a}"], sc[f"gyro_rad[{i}]"].astype(float))
        np.testing.assert_array_equal(imu[f"accel_{a}"], sc[f"accelerometer_m_s2[{i}]"])
    assert -10.5 < np.median(imu["accel_z"]) < -9.0  # FRD specific force at rest
    # the old sensor_combined carries the magnetometer, repeated until its next sample
    ts = sc["timestamp"].astype(np.int64) + sc["magnetometer_timestamp_relative"]
    new = np.concatenate([[True], np.diff(ts) != 0])
    mag = f["mag"]
    assert len(mag) == new.sum() == 6759
    np.testing.assert_array_equal(mag.t, ts[new] * 1e-6)
    np.testing.assert_array_equal(mag["mag_x"], sc["magnetometer_ga[0]"][new])
    assert 0.2 < np.median(np.sqrt(mag["mag_x"] ** 2 + mag["mag_y"] ** 2 + mag["mag_z"] ** 2)) < 0.7
    # no barometer in this log (baro_timestamp_relative is always "invalid"): no baro stream
    assert "baro" not in f

    va = ds(u, "vehicle_attitude")
    a = f["attitude"]
    assert len(a) == len(va["timestamp"]) == 6461
    for i, k in enumerate(("qw", "qx", "qy", "qz")):
        np.testing.assert_array_equal(a[k], va[f"q[{i}]"])
    np.testing.assert_array_equal(a["roll_rate"], va["rollspeed"])

    lp = ds(u, "vehicle_local_position")
    p = f["position"]
    assert len(p) == len(lp["timestamp"]) == 678
    np.testing.assert_array_equal(p["pos_n"], lp["x"])
    np.testing.assert_array_equal(p["vel_d"], lp["vz"])
    assert f.meta.origin is None  # no GPS and no valid EKF reference (ref_lat = 0)
    assert "local origin" in p.attrs["frame"]

    ao = ds(u, "actuator_outputs")
    m = f["motors"]
    assert len(m) == len(ao["timestamp"]) == 1311
    # noutputs = 8, but outputs 5..8 are never driven (0): only the four motors are kept
    assert [k for k in m.columns if k.startswith("pwm_")] == [f"pwm_{i}" for i in range(1, 5)]
    np.testing.assert_array_equal(m["pwm_1"], ao["output[0]"])
    assert (m.attrs["pwm_min"], m.attrs["pwm_max"]) == (1075.0, 1950.0)  # PWM_MIN / PWM_MAX
    # the log never arms: PWM_DISARMED = 900 throughout, below PWM_MIN, so cmd = 0
    assert np.all(m["pwm_4"] == 900) and np.all(m["cmd_4"] == 0)


def test_real_euler_sanity(real):
    f, _ = real
    a = f["attitude"]
    q = np.stack([a["qw"], a["qx"], a["qy"], a["qz"]], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    back = euler_to_quat(a["roll"], a["pitch"], a["yaw"])
    # the same rotation: q and -q agree
    assert np.all(np.abs(np.abs(np.sum(back * q, axis=1)) - 1.0) < 1e-5)
    assert np.all(np.abs(a["roll"]) < math.radians(45)) and np.all(np.abs(a["pitch"]) < 0.8)
    assert np.ptp(np.unwrap(a["yaw"])) > 0.1  # it turned
    # the gyro integrates to the attitude's yaw change while hovering (same body rates)
    rate = np.interp(a.t, f["imu"].t, f["imu"]["gyro_z"])
    np.testing.assert_allclose(np.median(rate - a["yaw_rate"]), 0.0, atol=0.02)


def test_real_meta(real):
    f, u = real
    m = f.meta
    assert len(m.parameters) == len(u.initial_parameters) == 493
    assert m.parameters["MAV_TYPE"] == 2 and m.vehicle_type == "multirotor"
    assert m.parameters["PWM_MIN"] == 1075
    # parameters changed in flight: the last value wins
    last = [v for _, k, v in u.changed_parameters if k == "COM_AUTOS_PAR"][-1]
    assert m.parameters["COM_AUTOS_PAR"] == last == 1
    assert m.info["hardware"] == "AUAV_X21"
    assert m.info["firmware"] == "fd483321a5cf50ead91164356d15aa474643aa73"
    assert m.info["dropouts"]["count"] == 4
    assert m.utc_epoch is None  # no GPS topic
    assert m.format == "ulog"
    t0, t1 = f.time_range()
    assert 68 < t1 - t0 < 70


def test_real_detect():
    path = real_log(REAL)
    head = path.read_bytes()[:65536]
    assert ulog.detect(path, head) == 100
    assert wio.detect(path) == "ulog"


# ---------------------------------------------------------------------------- synthetic
@pytest.mark.parametrize("new_gps", [True, False])
def test_gps_old_and_new_fields(tmp_path, new_gps):
    f = wio.read(synthetic(tmp_path / "g.ulg", new_gps=new_gps))
    g = f["gps"]
    assert len(g) == 50
    assert np.isnan(g["lat"][:2]).all()  # no fix yet
    np.testing.assert_allclose(g["lat"][2:], 47.0 + 1e-5 * np.arange(2, 50), atol=2e-7)
    np.testing.assert_allclose(g["alt"][2:], 500.0, atol=1e-3)
    np.testing.assert_allclose(g["vel_n"], 1.1, atol=1e-6)
    np.testing.assert_allclose(g["h_acc"], 2.0)
    assert np.all(g["num_sats"] == 9)
    o = f.meta.origin
    assert o["lat"] == pytest.approx(47.00002, abs=2e-7) and o["alt"] == pytest.approx(500.0)
    assert g["pos_n"][2] == pytest.approx(0.0, abs=1e-6)
    assert g["pos_n"][-1] == pytest.approx(47 * 1e-5 * 111_190, rel=0.01)
    # utc_epoch from time_utc_usec - timestamp (the fix is 80 ms older than its message)
    assert f.meta.utc_epoch == pytest.approx(1_650_000_000.0 - 0.08, abs=1e-6)


@pytest.mark.parametrize("mbar", [False, True])
def test_baro_units(tmp_path, mbar):
    b = wio.read(synthetic(tmp_path / "b.ulg", baro_mbar=mbar))["baro"]
    np.testing.assert_allclose(b["pressure"], 95000.0 - np.arange(50), rtol=1e-6)
    np.testing.assert_allclose(b["temperature"], 25.0)


def test_other_topics(tmp_path):
    f = wio.read(synthetic(tmp_path / "o.ulg"))
    assert f.meta.vehicle_type == "fixedwing"
    assert f.meta.parameters == {"FW_AIRSPD_TRIM": pytest.approx(15.0), "MAV_TYPE": 1}
    assert f.meta.info["hardware"] == "TEST_BOARD"
    a = f["airspeed"]
    np.testing.assert_allclose(a["airspeed"], 14.0)
    np.testing.assert_allclose(a["airspeed_true"], 14.7, rtol=1e-6)
    w = f["wind_onboard"]
    np.testing.assert_allclose(w["wind_n"], -3.0)
    np.testing.assert_allclose(w["wind_e"], 1.5)
    bat = f["battery"]
    np.testing.assert_allclose(bat["voltage"], 16.4, rtol=1e-6)
    assert np.isnan(bat["current"][0]) and bat["current"][1] == pytest.approx(12.0)
    assert f["mag"].attrs["instance"] == 0 and f["mag_1"].attrs["instance"] == 1
    np.testing.assert_allclose(f["mag_1"]["mag_z"], 0.41, rtol=1e-6)
    np.testing.assert_allclose(f["mag"].t, 5.002 + 0.1 * np.arange(50))
    att = f["attitude"]
    np.testing.assert_allclose(att["roll"], 0.1, atol=1e-6)
    np.testing.assert_allclose(att["pitch"], -0.2, atol=1e-6)
    np.testing.assert_allclose(att["yaw"], 2.0, atol=1e-6)
    # the EKF origin (47, 8, 490) lies 10 m below the GPS origin: positions move into its frame
    p = f["position"]
    assert p.attrs["frame"] == "NED from meta.origin"
    o = f.meta.origin
    np.testing.assert_allclose(p["pos_d"], -3.0 + (o["alt"] - 490.0), atol=1e-3)
    assert p["pos_n"][0] == pytest.approx(-(o["lat"] - 47.0) * 111_190, rel=0.01)


def mag_log(path, params: dict, vehicle_mag: bool = False, n: int = 20):
    """Two sensor_mag instances, 0 carrying garbage (a broken sensor), 1 the true field;
    device ids 1001 and 1002; optionally the calibrated vehicle_magnetometer."""
    w = ULogWriter(path)
    w.format(
        "sensor_mag", [("uint32_t", "device_id"), ("float", "x"), ("float", "y"), ("float", "z")]
    )
    if vehicle_mag:
        w.format(
            "vehicle_magnetometer", [("uint32_t", "device_id"), ("float[3]", "magnetometer_ga")]
        )
    w.format("vehicle_attitude", [("float[4]", "q")])
    w.param("MAV_TYPE", 2)
    for k, v in params.items():
        w.param(k, v)
    w.subscribe("vehicle_attitude")
    w.subscribe("sensor_mag", 0)
    w.subscribe("sensor_mag", 1)
    if vehicle_mag:
        w.subscribe("vehicle_magnetometer")
    for i in range(n):
        t = 1_000_000 + 100_000 * i
        w.data("vehicle_attitude", t, 1.0, 0.0, 0.0, 0.0)
        w.data("sensor_mag", t + 10, 1001, 37.0 * (-1) ** i, 1e4, -55.5, multi_id=0)
        w.data("sensor_mag", t + 20, 1002, 0.21, 0.01, 0.41, multi_id=1)
        if vehicle_mag:
            w.data("vehicle_magnetometer", t + 30, 1002, 0.2, 0.02, 0.4)
    return w.close()


@pytest.mark.parametrize("key", ["CAL_MAG0_EN", "CAL_MAG0_PRIO"])
def test_disabled_sensor_mag_instance_is_not_the_primary_mag(tmp_path, key):
    """Instance 0 disabled (PX4 <= 1.11: CAL_MAG0_EN; later CAL_MAG0_PRIO) and broken: the
    primary mag is the first enabled instance, and a warning says so."""
    f = wio.read(mag_log(tmp_path / "m.ulg", {key: 0, "CAL_MAG1_EN": 1}))
    m = f["mag"]
    assert m.attrs["source"] == "sensor_mag" and m.attrs["instance"] == 1
    np.testing.assert_allclose(m["mag_x"], 0.21, rtol=1e-6)
    np.testing.assert_allclose(m["mag_z"], 0.41, rtol=1e-6)
    np.testing.assert_allclose(m.t, 1.00002 + 0.1 * np.arange(20))
    assert [s for s in f.streams if s.startswith("mag")] == ["mag"]  # instance 0 not written
    assert any(
        w.startswith(f"sensor_mag instance 0 ({key} = 0) disabled")
        and w.endswith("mag is sensor_mag instance 1 (the raw driver output)")
        for w in f.meta.warnings
    ), f.meta.warnings


def test_disabled_slot_found_by_device_id(tmp_path):
    """Calibration slots follow the device ids, not the uORB instances: slot 0 is device 1002
    (instance 1) and disabled, so instance 0 is the one read."""
    f = wio.read(mag_log(tmp_path / "d.ulg", {"CAL_MAG0_ID": 1002, "CAL_MAG0_EN": 0}))
    assert f["mag"].attrs["instance"] == 0 and "mag_1" not in f
    assert any("sensor_mag instance 1 (CAL_MAG0_EN = 0)" in w for w in f.meta.warnings)


def test_vehicle_magnetometer_preferred(tmp_path):
    """The calibrated vehicle_magnetometer is the mag stream, whatever sensor_mag holds."""
    f = wio.read(mag_log(tmp_path / "v.ulg", {"CAL_MAG0_EN": 0}, vehicle_mag=True))
    m = f["mag"]
    assert m.attrs["source"] == "vehicle_magnetometer"
    np.testing.assert_allclose(
        np.stack([m["mag_x"], m["mag_y"], m["mag_z"]]).T, [[0.2, 0.02, 0.4]] * 20, rtol=1e-6
    )
    assert f.meta.info["mag_source"] == "vehicle_magnetometer (calibrated, body frame)"
    assert any(
        w.endswith("mag is vehicle_magnetometer (calibrated, body frame)") for w in f.meta.warnings
    )
    # all enabled: no warning, the calibrated field still wins
    f = wio.read(mag_log(tmp_path / "v2.ulg", {}, vehicle_mag=True))
    assert f["mag"].attrs["source"] == "vehicle_magnetometer" and f.meta.warnings == []


def test_every_sensor_mag_disabled_gives_no_mag(tmp_path):
    f = wio.read(mag_log(tmp_path / "a.ulg", {"CAL_MAG0_EN": 0, "CAL_MAG1_EN": 0}))
    assert "mag" not in f and "attitude" in f
    assert any("every sensor_mag is disabled" in w for w in f.meta.warnings)


def test_truncated_file_is_salvaged(tmp_path):
    data = synthetic(tmp_path / "full.ulg", n=200).read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) - 37])  # the last message loses its end
    f = wio.read(cut, format="ulog")
    assert len(f["gps"]) == 200 and len(f["position"]) == 199  # the last message is cut
    assert any("cut off" in w for w in f.meta.warnings) and f.meta.skipped_records == 1
    full = wio.read(tmp_path / "full.ulg")
    assert full.meta.warnings == [] and len(full["position"]) == 200


def test_not_ulog(tmp_path):
    for name, content in (
        ("empty.ulg", b""),
        ("random.ulg", np.random.default_rng(3).bytes(5000)),
        ("text.ulg", b"hello\n" * 100),
        ("header.ulg", ulog.MAGIC + b"\x01" + bytes(8)),
        ("short.ulg", ulog.MAGIC + b"\x01\x00"),
    ):
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(LogError):
            wio.read(p, format="ulog")
    assert ulog.detect(tmp_path / "x.tlog", struct.pack(">Q", 1_600_000_000 * 10**6) + b"\xfe") == 0
    assert ulog.detect(tmp_path / "x.ulg", b"ULog") == 0


def test_progress(tmp_path):
    path = synthetic(tmp_path / "p.ulg", n=2000)
    seen = []
    wio.read(path, progress=seen.append)
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) >= 3


# --------------------------------------------------------------------------- corruption
def test_corruption_real_slice(tmp_path):
    data = real_log(REAL).read_bytes()[:150_000]
    rng = np.random.default_rng(11)
    outcome = Counter()
    p = tmp_path / "c.ulg"
    for i in range(220):
        b = bytearray(data)
        kind = i % 4
        if kind == 0:  # truncation
            b = b[: int(rng.integers(1, len(b)))]
        elif kind == 1:  # bit flips
            for _ in range(int(rng.integers(1, 30))):
                b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        elif kind == 2:  # a stretch of random bytes
            at, k = int(rng.integers(0, len(b))), int(rng.integers(1, 600))
            b[at : at + k] = rng.bytes(k)
        else:  # a stretch deleted
            at, k = int(rng.integers(0, len(b))), int(rng.integers(1, 3000))
            del b[at : at + k]
        p.write_bytes(bytes(b))
        try:
            f = wio.read(p, format="ulog")
        except LogError:
            outcome["error", kind] += 1
            continue
        assert isinstance(f, Flight)
        f.meta.to_json()  # the metadata stays serialisable
        for s in f.streams.values():
            assert np.all(np.diff(s.t) > 0)
        outcome["ok", kind] += 1
    assert sum(outcome.values()) == 220
    assert sum(v for (r, _), v in outcome.items() if r == "ok") >= 120


def test_corruption_synthetic(tmp_path):
    """Seeded damage to a synthetic log (runs without the real logs too)."""
    data = synthetic(tmp_path / "s.ulg", n=120).read_bytes()
    rng = np.random.default_rng(12)
    p = tmp_path / "c.ulg"
    ok = 0
    for i in range(200):
        b = bytearray(data)
        if i % 3 == 0:
            b = b[: int(rng.integers(1, len(b)))]
        elif i % 3 == 1:
            for _ in range(int(rng.integers(1, 20))):
                b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        else:
            at, k = int(rng.integers(0, len(b))), int(rng.integers(1, 800))
            del b[at : at + k]
        p.write_bytes(bytes(b))
        try:
            f = wio.read(p, format="ulog")
        except LogError:
            continue
        f.meta.to_json()
        ok += 1
    assert ok >= 100
