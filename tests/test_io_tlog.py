"""The MAVLink .tlog reader: the real SITL log, synthetic logs for each rule, and corruption."""

from __future__ import annotations

import hashlib
import math
import struct
from collections import Counter

import numpy as np
import pytest

import windcli.io as wio
from conftest import real_log
from windcli.errors import LogError
from windcli.flight import Flight, clean_time
from windcli.io import tlog

REAL = "mavlink/quadplane_sitl.tlog"
G0 = 9.80665
EPOCH = 1_700_000_000.0  # Unix time of the synthetic vehicles' boot


# ------------------------------------------------------------------------------ helpers
class TlogWriter:
    """Writes a synthetic tlog: 8-byte big-endian receive stamp (us) + a MAVLink frame."""

    def __init__(self, path):
        from pymavlink.dialects.v20 import all as mavlink2

        self._m2 = mavlink2
        self.path = path
        self.f = open(path, "wb")
        self.mavs = {}

    def send(self, stamp: float, name: str, sysid=1, compid=1, v1=True, **fields):
        key = (sysid, compid)
        if key not in self.mavs:
            self.mavs[key] = self._m2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav = self.mavs[key]
        msg = getattr(mav, name.lower() + "_encode")(**fields)
        self.f.write(struct.pack(">Q", int(round(stamp * 1e6))) + msg.pack(mav, force_mavlink1=v1))

    def close(self):
        self.f.close()
        return self.path


def heartbeat(w, stamp, sysid=1, compid=1, mav_type=2, autopilot=3):
    w.send(
        stamp,
        "HEARTBEAT",
        sysid,
        compid,
        type=mav_type,
        autopilot=autopilot,
        base_mode=0,
        custom_mode=0,
        system_status=4,
        mavlink_version=3,
    )


def attitude(w, stamp, boot_s, roll=0.1, sysid=1):
    w.send(
        stamp,
        "ATTITUDE",
        sysid,
        time_boot_ms=int(round(boot_s * 1000)),
        roll=roll,
        pitch=0.2,
        yaw=0.3,
        rollspeed=0.0,
        pitchspeed=0.0,
        yawspeed=0.0,
    )


def simple_log(path, n=50, dt=0.1, latency=0.02, autopilot=3, extra=None):
    """A vehicle at 10 Hz: HEARTBEAT, ATTITUDE (boot time), VFR_HUD (no vehicle time)."""
    w = TlogWriter(path)
    rng = np.random.default_rng(0)
    for i in range(n):
        boot = 10.0 + i * dt
        stamp = EPOCH + boot + latency + rng.uniform(0, 0.03) * (i % 3 != 0)
        if i % 10 == 0:
            heartbeat(w, stamp, autopilot=autopilot)
        attitude(w, stamp, boot, roll=0.01 * i)
        w.send(
            stamp + 0.001,
            "VFR_HUD",
            airspeed=12.0 + i,
            groundspeed=11.0,
            heading=90,
            throttle=40,
            alt=100.0,
            climb=0.5,
        )
        if extra is not None:
            extra(w, i, boot, stamp)
    return w.close()


# ------------------------------------------------------------------------------ real log
@pytest.fixture(scope="module")
def real():
    path = real_log(REAL)
    return path, wio.read(path)


@pytest.fixture(scope="module")
def pym():
    """Every message of the real log as pymavlink's own tlog reader sees it."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(real_log(REAL)))
    msgs = []
    while (m := conn.recv_match(blocking=False)) is not None:
        if m.get_type() != "BAD_DATA" and m.get_srcSystem() == 1:
            msgs.append(m)
    return msgs


def of(pym, mtype):
    return [m for m in pym if m.get_type() == mtype]


STREAM_SOURCES = {
    "imu": "RAW_IMU",
    "mag": "RAW_IMU",
    "imu_1": "SCALED_IMU2",
    "mag_1": "SCALED_IMU2",
    "attitude": "ATTITUDE",
    "gps": "GPS_RAW_INT",
    "position": "GLOBAL_POSITION_INT",
    "airspeed": "VFR_HUD",
    "baro": "SCALED_PRESSURE",
    "motors": "SERVO_OUTPUT_RAW",
    "wind_onboard": "WIND",
    "attitude_truth": "SIMSTATE",
}


def test_real_streams_and_counts(real, pym):
    _, f = real
    assert set(f.streams) == set(STREAM_SOURCES)
    assert "battery" not in f  # SYS_STATUS says voltage 0, current -1: no battery monitor
    dropped = f.meta.info.get("time_dropped", {})
    for name, mtype in STREAM_SOURCES.items():
        s = f[name]
        assert s.attrs["source"] == mtype
        n = len(of(pym, mtype))
        assert n > 700
        assert len(s) == n - dropped.get(name, 0), name
        assert dropped.get(name, 0) <= 3, name  # one burst in this log repeats older times
        assert np.all(np.diff(s.t) > 0)


def expected(pym, mtype, tfield, scale, cols):
    """pymavlink's values on the same clock, through the same clean_time."""
    ms = of(pym, mtype)
    d = {"t": np.array([getattr(m, tfield) for m in ms], dtype=float) * scale}
    for k in cols:
        d[k] = np.array([getattr(m, k) for m in ms], dtype=float)
    return clean_time(d)[0]


def test_real_values(real, pym):
    _, f = real
    e = expected(pym, "ATTITUDE", "time_boot_ms", 1e-3, ["roll", "pitch", "yaw", "yawspeed"])
    a = f["attitude"]
    np.testing.assert_array_equal(a.t, e["t"])
    for k in ("roll", "pitch", "yaw"):
        np.testing.assert_array_equal(a[k], e[k])
    np.testing.assert_array_equal(a["yaw_rate"], e["yawspeed"])

    e = expected(pym, "SCALED_IMU2", "time_boot_ms", 1e-3, ["xacc", "zacc", "ygyro", "xmag"])
    s = f["imu_1"]
    np.testing.assert_array_equal(s.t, e["t"])
    np.testing.assert_allclose(s["accel_z"], e["zacc"] * G0 / 1000)
    np.testing.assert_allclose(s["accel_x"], e["xacc"] * G0 / 1000)
    np.testing.assert_allclose(s["gyro_y"], e["ygyro"] / 1000)
    np.testing.assert_allclose(f["mag_1"]["mag_x"], e["xmag"] / 1000)
    assert -10.5 < np.median(s["accel_z"]) < -9.0  # specific force, FRD: -g at rest

    # ArduPilot's RAW_IMU is scaled like SCALED_IMU (mG, mrad/s, mgauss), time_usec in us
    e = expected(pym, "RAW_IMU", "time_usec", 1e-6, ["zacc", "zgyro", "zmag"])
    np.testing.assert_array_equal(f["imu"].t, e["t"])
    np.testing.assert_allclose(f["imu"]["accel_z"], e["zacc"] * G0 / 1000)
    np.testing.assert_allclose(f["imu"]["gyro_z"], e["zgyro"] / 1000)
    np.testing.assert_allclose(f["mag"]["mag_z"], e["zmag"] / 1000)

    e = expected(pym, "SCALED_PRESSURE", "time_boot_ms", 1e-3, ["press_abs", "temperature"])
    np.testing.assert_allclose(f["baro"]["pressure"], e["press_abs"] * 100)
    np.testing.assert_allclose(f["baro"]["temperature"], e["temperature"] / 100)
    assert 90000 < np.median(f["baro"]["pressure"]) < 100000

    e = expected(pym, "GPS_RAW_INT", "time_usec", 1e-6, ["lat", "lon", "alt", "vel", "cog"])
    g = f["gps"]
    np.testing.assert_array_equal(g.t, e["t"])
    np.testing.assert_allclose(g["lat"], e["lat"] * 1e-7)
    np.testing.assert_allclose(g["alt"], e["alt"] * 1e-3)
    np.testing.assert_allclose(g["ground_speed"], e["vel"] / 100)
    np.testing.assert_allclose(np.hypot(g["vel_n"], g["vel_e"]), e["vel"] / 100, atol=1e-9)
    np.testing.assert_allclose(g["course"], np.radians(e["cog"] / 100))
    assert np.all(g["fix"] == 6) and np.all(g["num_sats"] == 10)
    o = f.meta.origin
    first = of(pym, "GPS_RAW_INT")[0]
    assert o == {"lat": first.lat * 1e-7, "lon": first.lon * 1e-7, "alt": first.alt * 1e-3}
    assert abs(g["pos_n"][0]) < 1e-6 and abs(g["pos_d"][0]) < 1e-6
    # the flight goes about 200 m north of its first fix and back
    assert 100 < np.nanmax(np.abs(g["pos_n"])) < 2000

    e = expected(pym, "GLOBAL_POSITION_INT", "time_boot_ms", 1e-3, ["vx", "vz", "relative_alt"])
    p = f["position"]
    np.testing.assert_allclose(p["vel_n"], e["vx"] / 100)
    np.testing.assert_allclose(p["vel_d"], e["vz"] / 100)
    np.testing.assert_allclose(p["height"], e["relative_alt"] / 1000)

    e = expected(pym, "SERVO_OUTPUT_RAW", "time_usec", 1e-6, ["servo3_raw", "servo5_raw"])
    m = f["motors"]
    np.testing.assert_array_equal(m.t, e["t"])
    np.testing.assert_array_equal(m["pwm_5"], e["servo5_raw"])
    # Q_M_PWM_MIN/MAX are 0 in this quadplane: the RC3 range 1100..1900 applies
    assert (m.attrs["pwm_min"], m.attrs["pwm_max"]) == (1100.0, 1900.0)
    np.testing.assert_allclose(m["cmd_5"], np.clip((e["servo5_raw"] - 1100) / 800, 0, 1))
    assert [k for k in m.columns if k.startswith("pwm_")] == [f"pwm_{i}" for i in range(1, 9)]

    # messages without vehicle time: same values in the same order, a few rows dropped
    hud = np.array([x.airspeed for x in of(pym, "VFR_HUD")])
    assert f["airspeed"]["airspeed"][0] == hud[0]
    assert np.isin(f["airspeed"]["airspeed"], hud).all()
    assert 20 < np.max(f["airspeed"]["airspeed"]) < 40


def test_real_meta(real, pym):
    _, f = real
    m = f.meta
    names = {x.param_id for x in of(pym, "PARAM_VALUE")}
    assert len(m.parameters) == len(names) == 1053
    assert m.parameters["SIM_WIND_SPD"] == 0
    assert m.parameters["Q_ENABLE"] == 1
    assert m.parameters["RC3_MIN"] == 1100
    assert m.vehicle_type == "vtol"  # HEARTBEAT says fixed wing; Q_ENABLE = 1
    assert m.info["mav_type"] == 1 and m.info["autopilot"] == "ardupilot"
    assert m.info["system_id"] == 1 and m.info["component_id"] == 1
    assert m.info["firmware"].startswith("ArduPlane V3.10.0")
    assert m.info["firmware_version"] == "3.10.0-dev"
    # utc_epoch: receive stamp - time_boot_ms, at its low end (latency only adds)
    off = np.array([x._timestamp - x.time_boot_ms / 1000 for x in of(pym, "ATTITUDE")])
    assert off.min() - 0.01 <= m.utc_epoch <= np.percentile(off, 5)
    assert m.format == "tlog" and m.skipped_records == 0
    t0, t1 = f.time_range()
    assert 600 < t0 < 610 and 200 < t1 - t0 < 215  # 207.6 s of telemetry


def test_real_truth_agrees_with_attitude(real):
    """SIMSTATE has no vehicle time: placed by the receive clock next to ATTITUDE."""
    _, f = real
    a, tr = f["attitude"], f["attitude_truth"]
    assert len(tr) > 800
    for k in ("roll", "pitch", "yaw"):
        x = np.interp(a.t, tr.t, np.unwrap(tr[k]))
        d = np.degrees(np.abs(np.angle(np.exp(1j * (a[k] - x)))))
        assert d.max() < 3.0, k
    assert np.allclose(tr["lat"], -35.36, atol=0.01)


def test_real_wind(real, pym):
    _, f = real
    w = f["wind_onboard"]
    # SIM_WIND_SPD = 0 and the autopilot's estimate says 0 too
    assert np.all(np.array([x.speed for x in of(pym, "WIND")]) == 0)
    assert np.all(w["wind_n"] == 0) and np.all(w["wind_e"] == 0)


def test_real_detect(real):
    path, _ = real
    head = path.read_bytes()[:65536]
    assert tlog.detect(path, head) == 90
    assert wio.detect(path) == "tlog"


# ---------------------------------------------------------------------------- synthetic
def test_wind_direction_from_north(tmp_path):
    def extra(w, i, boot, stamp):
        if i == 5:  # from the north at 5 m/s: blows to the south
            w.send(stamp + 0.002, "WIND", direction=0.0, speed=5.0, speed_z=0.0)
        if i == 6:  # from the east, 4 m/s horizontal, 1 m/s down (speed is the 3-D length)
            w.send(stamp + 0.002, "WIND", direction=90.0, speed=math.sqrt(17.0), speed_z=1.0)
        if i == 7:  # ArduPilot sends -180..180: from the south-west
            w.send(stamp + 0.002, "WIND", direction=-135.0, speed=2.0, speed_z=0.0)

    f = wio.read(simple_log(tmp_path / "w.tlog", extra=extra))
    w = f["wind_onboard"]
    assert len(w) == 3
    np.testing.assert_allclose(w["wind_n"], [-5.0, 0.0, math.sqrt(2)], atol=1e-6)
    np.testing.assert_allclose(w["wind_e"], [0.0, -4.0, math.sqrt(2)], atol=1e-6)
    np.testing.assert_allclose(w["wind_d"], [0.0, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(w["speed"], [5.0, 4.0, 2.0], atol=1e-6)
    np.testing.assert_allclose(w["direction_from"], np.radians([0.0, 90.0, 225.0]), atol=1e-6)


def test_clock_and_utc_epoch(tmp_path):
    f = wio.read(simple_log(tmp_path / "c.tlog", latency=0.02))
    assert abs(f.meta.utc_epoch - (EPOCH + 0.02)) < 1e-3
    a, hud = f["attitude"], f["airspeed"]
    np.testing.assert_allclose(a.t, 10.0 + 0.1 * np.arange(50), atol=1e-9)
    # VFR_HUD (no vehicle time) lands just after the ATTITUDE it followed
    assert len(hud) == 50
    assert np.all(hud.t >= a.t) and np.all(hud.t - a.t < 0.035)
    np.testing.assert_array_equal(hud["airspeed"], 12.0 + np.arange(50))
    assert hud["throttle"][0] == pytest.approx(0.4)
    assert f.meta.vehicle_type == "multirotor"
    assert f.meta.info["clock"].startswith("vehicle time since boot")


def test_clock_drift_against_receive_time(tmp_path):
    """The vehicle clock runs 2 % slow against the ground station (as SITL can)."""
    w = TlogWriter(tmp_path / "d.tlog")
    for i in range(300):
        boot = 5.0 + 0.1 * i
        stamp = EPOCH + 5.0 + 0.1 * i * 1.02 + 0.01
        if i % 10 == 0:
            heartbeat(w, stamp)
        attitude(w, stamp, boot)
        w.send(stamp, "SYS_STATUS", **sys_status(12000 + i, 500, 80))
    f = wio.read(w.close())
    b, a = f["battery"], f["attitude"]
    assert len(b) == 300
    np.testing.assert_allclose(b.t, a.t, atol=1e-6)  # not stamp - utc_epoch (0.6 s off)
    np.testing.assert_allclose(b["voltage"], (12000 + np.arange(300)) / 1000)


def sys_status(mv, ca, remaining):
    return dict(
        onboard_control_sensors_present=0,
        onboard_control_sensors_enabled=0,
        onboard_control_sensors_health=0,
        load=0,
        voltage_battery=mv,
        current_battery=ca,
        battery_remaining=remaining,
        drop_rate_comm=0,
        errors_comm=0,
        errors_count1=0,
        errors_count2=0,
        errors_count3=0,
        errors_count4=0,
    )


def test_battery_units_and_unknown(tmp_path):
    def extra(w, i, boot, stamp):
        if i < 4:
            w.send(stamp, "SYS_STATUS", **sys_status(12600, 1530 if i else -1, 77 if i else -1))

    b = wio.read(simple_log(tmp_path / "b.tlog", extra=extra))["battery"]
    np.testing.assert_allclose(b["voltage"], 12.6)
    assert math.isnan(b["current"][0]) and b["current"][1] == pytest.approx(15.3)
    assert math.isnan(b["remaining"][0]) and b["remaining"][1] == 77


def test_reboot_is_detected_and_time_stays_increasing(tmp_path):
    w = TlogWriter(tmp_path / "r.tlog")
    for i in range(40):  # 4 s of flight, reboot, 4 s more
        boot = 20.0 + 0.1 * i if i < 20 else 1.0 + 0.1 * (i - 20)
        stamp = EPOCH + 100.0 + 0.1 * i + (5.0 if i >= 20 else 0.0)
        if i % 10 == 0:
            heartbeat(w, stamp)
        attitude(w, stamp, boot)
    f = wio.read(w.close())
    a = f["attitude"]
    assert len(a) == 40
    assert any("rebooted 1 time" in x for x in f.meta.warnings)
    assert np.all(np.diff(a.t) > 0)
    # the second boot starts 5 s (of receive time) after the first one ended
    np.testing.assert_allclose(a.t[20] - a.t[19], 5.1, atol=0.02)
    np.testing.assert_allclose(a.t[:20], 20.0 + 0.1 * np.arange(20), atol=1e-9)


def test_time_usec_32bit_wrap(tmp_path):
    """ArduPilot fills SERVO_OUTPUT_RAW.time_usec from a 32-bit us counter (wraps at 71.6 min)."""
    w = TlogWriter(tmp_path / "s.tlog")
    for i in range(60):
        boot = 4290.0 + 0.2 * i
        stamp = EPOCH + boot + 0.01
        if i % 10 == 0:
            heartbeat(w, stamp)
        attitude(w, stamp, boot)
        servos = {f"servo{k}_raw": 1000 + 10 * k for k in range(1, 9)}
        w.send(stamp, "SERVO_OUTPUT_RAW", time_usec=int(boot * 1e6) % 2**32, port=0, **servos)
    f = wio.read(w.close())
    m = f["motors"]
    assert len(m) == 60
    np.testing.assert_allclose(m.t, 4290.0 + 0.2 * np.arange(60), atol=1e-5)
    assert [k for k in m.columns if k.startswith("pwm")] == [f"pwm_{k}" for k in range(1, 9)]
    # ArduPilot with no MOT_/Q_M_/RC3_ parameters: 1000..2000
    np.testing.assert_allclose(m["cmd_4"], 0.04)


def test_vehicle_choice(tmp_path):
    w = TlogWriter(tmp_path / "v.tlog")
    for i in range(30):
        stamp = EPOCH + 10 + 0.1 * i
        heartbeat(w, stamp, sysid=255, compid=190, mav_type=6, autopilot=8)  # the GCS
        if i % 5 == 0:
            heartbeat(w, stamp, sysid=1)
            heartbeat(w, stamp, sysid=1, compid=154, mav_type=26, autopilot=8)  # its gimbal
        attitude(w, stamp, 10 + 0.1 * i, roll=0.1, sysid=1)
        if i < 10:
            if i % 5 == 0:
                heartbeat(w, stamp, sysid=7, mav_type=1)
            attitude(w, stamp, 50 + 0.1 * i, roll=-0.5, sysid=7)
    path = w.close()
    f = wio.read(path)
    assert f.meta.info["system_id"] == 1 and f.meta.info["component_id"] == 1
    assert len(f["attitude"]) == 30 and np.all(f["attitude"]["roll"] == np.float32(0.1))
    assert any("several vehicles" in x and "7" in x for x in f.meta.warnings)
    g = wio.read(path, system_id=7)
    assert len(g["attitude"]) == 10 and g.meta.vehicle_type == "fixedwing"
    with pytest.raises(LogError, match="no messages from system id 9"):
        wio.read(path, system_id=9)


def imu_fields(**kw):
    d = {f"{a}{k}": 0 for k in ("acc", "gyro", "mag") for a in "xyz"}
    d.update(kw)
    return d


def test_raw_imu_scale_depends_on_autopilot(tmp_path):
    def extra(w, i, boot, stamp):
        w.send(stamp, "RAW_IMU", time_usec=int(boot * 1e6), **imu_fields(zacc=-1000, xgyro=50))

    f = wio.read(simple_log(tmp_path / "ap.tlog", extra=extra, autopilot=3))
    np.testing.assert_allclose(f["imu"]["accel_z"], -G0)
    np.testing.assert_allclose(f["imu"]["gyro_x"], 0.05)
    assert "imu_raw" not in f and "mag" not in f  # all-zero magnetometer: absent
    g = wio.read(simple_log(tmp_path / "px4.tlog", extra=extra, autopilot=12))
    assert "imu" not in g
    assert np.all(g["imu_raw"]["zacc"] == -1000) and g["imu_raw"].units["zacc"] == "count"
    assert any("imu_raw" in x for x in g.meta.warnings)


def test_gps_extensions_and_no_fix(tmp_path):
    def extra(w, i, boot, stamp):
        w.send(
            stamp,
            "GPS_RAW_INT",
            v1=False,
            time_usec=int(boot * 1e6),
            fix_type=3 if i >= 2 else 1,
            lat=int(47.0e7) if i >= 2 else 0,
            lon=int(8.0e7) + 100 * i if i >= 2 else 0,
            alt=500_000,
            eph=120,
            epv=65535,
            vel=500,
            cog=9000,
            satellites_visible=12,
            alt_ellipsoid=548_000,
            h_acc=1500,
            v_acc=2500,
            vel_acc=300,
            hdg_acc=0,
            yaw=0,
        )

    g = wio.read(simple_log(tmp_path / "g.tlog", extra=extra))["gps"]
    assert np.isnan(g["lat"][:2]).all() and np.isfinite(g["lat"][2:]).all()
    np.testing.assert_allclose(g["h_acc"], 1.5)
    np.testing.assert_allclose(g["s_acc"], 0.3)
    np.testing.assert_allclose(g["alt_ellipsoid"][2:], 548.0)
    np.testing.assert_allclose(g["vel_e"], 5.0)
    np.testing.assert_allclose(g["vel_n"], 0.0, atol=1e-9)
    assert np.isnan(g["vdop"]).all() and g["hdop"][0] == pytest.approx(1.2)
    assert g["pos_n"][2] == 0 and g["pos_e"][-1] > 0  # origin: the first 3-D fix


def test_px4_integer_parameters_are_bytewise(tmp_path):
    def extra(w, i, boot, stamp):
        if i == 1:
            as_float = struct.unpack("<f", struct.pack("<i", 1234))[0]
            w.send(
                stamp,
                "PARAM_VALUE",
                param_id=b"SYS_AUTOSTART",
                param_value=as_float,
                param_type=6,
                param_count=2,
                param_index=0,
            )
            w.send(
                stamp,
                "PARAM_VALUE",
                param_id=b"MPC_XY_VEL_MAX",
                param_value=12.5,
                param_type=9,
                param_count=2,
                param_index=1,
            )

    f = wio.read(simple_log(tmp_path / "p.tlog", extra=extra, autopilot=12))
    assert f.meta.parameters == {"MPC_XY_VEL_MAX": 12.5, "SYS_AUTOSTART": 1234}


def test_detect_rejects_other_formats(tmp_path):
    assert tlog.detect(tmp_path / "x.ulg", b"ULog\x01\x12\x35\x01" + bytes(100)) == 0
    assert tlog.detect(tmp_path / "x.bin", b"\xa3\x95\x80" + bytes(200)) == 0
    assert tlog.detect(tmp_path / "x.csv", b"time,u,v,w\n1,2,3,4\n" * 20) == 0
    rng = np.random.default_rng(5)
    assert all(tlog.detect(tmp_path / "r", rng.bytes(4096)) == 0 for _ in range(50))
    head = simple_log(tmp_path / "s.tlog", n=3).read_bytes()
    assert tlog.detect(tmp_path / "s.dat", head) == 90


def test_empty_random_and_text_files(tmp_path):
    empty = tmp_path / "e.tlog"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        wio.read(empty, format="tlog")
    rnd = tmp_path / "r.tlog"
    rnd.write_bytes(np.random.default_rng(1).bytes(20000))
    with pytest.raises(LogError, match="no readable MAVLink"):
        wio.read(rnd, format="tlog")
    txt = tmp_path / "t.tlog"
    txt.write_text("not a log\n" * 100)
    with pytest.raises(LogError):
        wio.read(txt, format="tlog")


def test_progress_and_file_untouched(tmp_path):
    path = simple_log(tmp_path / "p.tlog", n=5000)  # more rows than one block
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    seen = []
    f = wio.read(path, progress=seen.append)
    assert len(f["attitude"]) == 5000
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) >= 2
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


def test_salvage_after_damage(tmp_path):
    """A file cut at a random point, or with a stretch overwritten, still gives the rest."""
    good = simple_log(tmp_path / "g.tlog", n=400).read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(good[1234:])  # starts in the middle of a record
    f = wio.read(cut, format="tlog")
    assert len(f["attitude"]) >= 380  # about 80 bytes per 0.1 s: ~15 cut off
    assert f.meta.skipped_records >= 1 and any("damaged" in x for x in f.meta.warnings)
    bad = bytearray(good)
    bad[5000:5300] = np.random.default_rng(2).bytes(300)
    p = tmp_path / "bad.tlog"
    p.write_bytes(bytes(bad))
    f = wio.read(p, format="tlog")
    assert 385 <= len(f["attitude"]) < 400


# --------------------------------------------------------------------------- corruption
def corruptions(data: bytes, n: int, seed: int):
    rng = np.random.default_rng(seed)
    for i in range(n):
        b = bytearray(data)
        kind = i % 5
        if kind == 0:  # truncation
            b = b[: int(rng.integers(1, len(b)))]
        elif kind == 1:  # bit flips
            for _ in range(int(rng.integers(1, 30))):
                b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        elif kind == 2:  # a stretch of random bytes
            p, k = int(rng.integers(0, len(b))), int(rng.integers(1, 400))
            b[p : p + k] = rng.bytes(k)
        elif kind == 3:  # a stretch deleted
            p, k = int(rng.integers(0, len(b))), int(rng.integers(1, 2000))
            del b[p : p + k]
        else:  # a stretch duplicated (a ground station writing a buffer twice)
            p, k = int(rng.integers(0, len(b))), int(rng.integers(1, 2000))
            b[p:p] = b[p : p + k]
        yield kind, bytes(b)


def test_corruption_real_slices(tmp_path):
    data = real_log(REAL).read_bytes()
    slices = [data[:30000], data[400000:430000]]  # the start, and mid-flight (mid-record cut)
    outcome = Counter()
    p = tmp_path / "c.tlog"
    for j, s in enumerate(slices):
        for kind, b in corruptions(s, 110, seed=j):
            p.write_bytes(b)
            try:
                f = wio.read(p, format="tlog")
            except LogError:
                outcome["error", kind] += 1
                continue
            assert isinstance(f, Flight)
            f.meta.to_json()  # the metadata stays serialisable
            for st in f.streams.values():
                assert np.all(np.diff(st.t) > 0)
            outcome["ok", kind] += 1
    assert sum(outcome.values()) == 220
    # nearly every damaged slice still reads (a cut very near the start may not)
    assert sum(v for (r, _), v in outcome.items() if r == "ok") >= 200


def test_px4_style_messages(tmp_path):
    """ATTITUDE_QUATERNION merged into attitude, HIGHRES_IMU, WIND_COV, second GPS and baro."""
    q = (0.9, 0.1, 0.2, 0.3)

    def extra(w, i, boot, stamp):
        ms = int(round(boot * 1000))
        w.send(
            stamp,
            "ATTITUDE_QUATERNION",
            time_boot_ms=ms,
            q1=q[0],
            q2=q[1],
            q3=q[2],
            q4=q[3],
            rollspeed=0.0,
            pitchspeed=0.0,
            yawspeed=0.0,
        )
        w.send(
            stamp,
            "HIGHRES_IMU",
            time_usec=int(boot * 1e6) + 500,
            xacc=0.1,
            yacc=0.2,
            zacc=-9.8,
            xgyro=0.01,
            ygyro=0.02,
            zgyro=0.03,
            xmag=0.2,
            ymag=0.0,
            zmag=0.4,
            abs_pressure=950.0,
            diff_pressure=0.0,
            pressure_alt=500.0,
            temperature=30.0,
            fields_updated=0x1FF,
            id=0,
        )
        w.send(
            stamp,
            "WIND_COV",
            time_usec=int(boot * 1e6),
            wind_x=-2.0,
            wind_y=1.0,
            wind_z=0.1,
            var_horiz=0.5,
            var_vert=0.5,
            wind_alt=500.0,
            horiz_accuracy=1.0,
            vert_accuracy=1.0,
        )
        w.send(
            stamp,
            "SCALED_PRESSURE2",
            time_boot_ms=ms,
            press_abs=951.5,
            press_diff=0.0,
            temperature=2150,
        )
        w.send(
            stamp,
            "GLOBAL_POSITION_INT",
            time_boot_ms=ms,
            lat=int(47.1e7),
            lon=int(8.2e7),
            alt=500_000,
            relative_alt=20_000,
            vx=100,
            vy=-200,
            vz=-50,
            hdg=9000,
        )

    f = wio.read(simple_log(tmp_path / "px4.tlog", extra=extra, autopilot=12))
    a = f["attitude"]
    assert a.attrs["quaternion_source"] == "ATTITUDE_QUATERNION"
    np.testing.assert_allclose(a["qx"], 0.1, rtol=1e-6)
    imu = f["imu"]
    assert imu.attrs["source"] == "HIGHRES_IMU"
    np.testing.assert_allclose(imu["accel_z"], -9.8, rtol=1e-6)
    np.testing.assert_allclose(imu.t, 10.0005 + 0.1 * np.arange(50), atol=1e-6)
    np.testing.assert_allclose(f["mag"]["mag_z"], 0.4, rtol=1e-6)
    w = f["wind_onboard"]
    assert w.attrs["source"] == "WIND_COV"
    np.testing.assert_allclose(
        [w["wind_n"][0], w["wind_e"][0], w["wind_d"][0]], [-2, 1, 0.1], rtol=1e-6
    )
    b1 = f["baro_1"]
    assert "baro" not in f and b1.attrs["instance"] == 1
    np.testing.assert_allclose(b1["pressure"], 95150.0, rtol=1e-6)
    np.testing.assert_allclose(b1["temperature"], 21.5)
    p = f["position"]
    np.testing.assert_allclose(p["vel_e"], -2.0)
    np.testing.assert_allclose(p["vel_d"], -0.5)
    np.testing.assert_allclose(p["height"], 20.0)
    np.testing.assert_allclose(p["yaw"], np.pi / 2)
    assert f.meta.origin == {"lat": 47.1, "lon": 8.2, "alt": 500.0}  # no GPS: the EKF position
    assert np.allclose(p["pos_n"], 0.0, atol=1e-6)


def test_receive_clock_only(tmp_path):
    w = TlogWriter(tmp_path / "r.tlog")
    for i in range(20):
        stamp = EPOCH + 0.5 * i
        if i % 5 == 0:
            heartbeat(w, stamp)
        w.send(stamp, "WIND", direction=180.0, speed=3.0, speed_z=0.0)
    f = wio.read(w.close())
    wd = f["wind_onboard"]
    np.testing.assert_allclose(wd.t, 0.5 * np.arange(20))
    np.testing.assert_allclose(wd["wind_n"], 3.0)  # from the south: blows north
    assert f.meta.utc_epoch == pytest.approx(EPOCH)
    assert any("receive time" in x for x in f.meta.warnings)


def test_corruption_synthetic(tmp_path):
    """The same, on a synthetic log (runs without the real logs too), v1 and v2 frames."""

    def extra(w, i, boot, stamp):
        w.send(stamp, "WIND", v1=bool(i % 2), direction=10.0, speed=3.0, speed_z=0.1)
        w.send(stamp, "SYS_STATUS", v1=bool(i % 3), **sys_status(12000, 300, 50))

    data = simple_log(tmp_path / "s.tlog", n=150, extra=extra).read_bytes()
    p = tmp_path / "c.tlog"
    ok = 0
    for _kind, b in corruptions(data, 200, seed=7):
        p.write_bytes(b)
        try:
            f = wio.read(p, format="tlog")
        except LogError:
            continue
        f.meta.to_json()
        ok += 1
    assert ok >= 180
