"""DataFlash reader and writer: the real log against pymavlink, writer round trips (4.x and 3.x
layouts), PWM normalisation, bad input and a seeded corruption campaign."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from conftest import real_log
from windcli import io
from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io import dataflash
from windcli.sim.writers.dataflash import DataFlashWriter

REAL = "ardupilot/plane_3.8.2_ground.BIN"


def pymavlink_messages(path: Path) -> tuple[dict[str, list[dict]], dict]:
    """Every message pymavlink decodes, by type (as dicts), and its parameters."""
    m = mavutil.mavlink_connection(str(path))
    out: dict[str, list[dict]] = defaultdict(list)
    while (msg := m.recv_match(blocking=False)) is not None:
        d = msg.to_dict()
        d["_timestamp"] = msg._timestamp
        out[msg.get_type()].append(d)
    return out, dict(m.params)


def col(msgs: list[dict], key: str) -> np.ndarray:
    return np.array([m[key] for m in msgs], dtype=np.float64)


# --------------------------------------------------------------------------- real log
@pytest.fixture(scope="module")
def real():
    path = real_log(REAL)
    msgs, params = pymavlink_messages(path)
    return path, io.read(path), msgs, params


STREAM_OF = {
    "imu": "IMU",
    "imu_1": "IMU2",
    "gps": "GPS",
    "attitude": "ATT",
    "mag": "MAG",
    "mag_1": "MAG2",
    "mag_2": "MAG3",
    "baro": "BARO",
    "battery": "BAT",
    "motors": "RCOU",
    "air_angles": "AOA",
    "wind_onboard": "NKF2",
}


@pytest.mark.parametrize("stream,msg", sorted(STREAM_OF.items()))
def test_real_log_rows_equal_pymavlink_counts(real, stream, msg):
    _, f, msgs, _ = real
    assert len(msgs[msg]) > 0
    assert len(f[stream]) == len(msgs[msg])
    assert np.array_equal(f[stream].t, col(msgs[msg], "TimeUS") * 1e-6)


def test_real_log_parameters_equal_pymavlink(real):
    _, f, msgs, params = real
    assert len(f.meta.parameters) == len(params) == 809
    assert len(msgs["PARM"]) == 809
    for k, v in params.items():
        assert f.meta.parameters[k] == v


def test_real_log_values_equal_pymavlink_after_unit_conversion(real):
    _, f, m, params = real
    imu = f["imu"]
    for a in "xyz":
        assert np.array_equal(imu[f"gyro_{a}"], col(m["IMU"], f"Gyr{a.upper()}"))
        assert np.array_equal(imu[f"accel_{a}"], col(m["IMU"], f"Acc{a.upper()}"))
    assert np.array_equal(f["imu_1"]["gyro_z"], col(m["IMU2"], "GyrZ"))
    assert np.array_equal(imu["temperature"], col(m["IMU"], "T"))
    att = f["attitude"]
    for k in ("Roll", "Pitch", "Yaw"):
        assert np.allclose(att[k.lower()], np.radians(col(m["ATT"], k)), rtol=0, atol=1e-12)
    assert att["roll"][0] == pytest.approx(math.radians(-7.18))
    for s, msg in (("mag", "MAG"), ("mag_1", "MAG2"), ("mag_2", "MAG3")):
        for a in "xyz":
            assert np.allclose(f[s][f"mag_{a}"], col(m[msg], f"Mag{a.upper()}") / 1000.0)
    assert f["mag"]["mag_x"][0] == pytest.approx(0.219)
    gps = f["gps"]
    assert np.array_equal(gps["lat"], col(m["GPS"], "Lat"))
    assert np.array_equal(gps["lon"], col(m["GPS"], "Lng"))
    assert np.array_equal(gps["alt"], col(m["GPS"], "Alt"))
    assert np.array_equal(gps["vel_d"], col(m["GPS"], "VZ"))
    spd, crs = col(m["GPS"], "Spd"), np.radians(col(m["GPS"], "GCrs"))
    assert np.allclose(gps["vel_n"], spd * np.cos(crs)) and np.allclose(
        gps["vel_e"], spd * np.sin(crs)
    )
    assert np.array_equal(gps["fix"], col(m["GPS"], "Status"))
    assert np.array_equal(gps["num_sats"], col(m["GPS"], "NSats"))
    assert np.array_equal(gps["hdop"], col(m["GPS"], "HDop"))
    assert np.array_equal(gps["gps_week"], col(m["GPS"], "GWk"))
    assert np.allclose(gps["gps_tow"], col(m["GPS"], "GMS") / 1000.0)
    assert np.array_equal(gps["h_acc"], col(m["GPA"], "HAcc"))
    assert np.array_equal(gps["s_acc"], col(m["GPA"], "SAcc"))
    assert np.array_equal(f["baro"]["pressure"], col(m["BARO"], "Press"))
    assert np.array_equal(f["baro"]["alt"], col(m["BARO"], "Alt"))
    assert np.array_equal(f["battery"]["voltage"], col(m["BAT"], "Volt"))
    assert np.array_equal(f["battery"]["current"], col(m["BAT"], "Curr"))
    assert np.allclose(f["air_angles"]["alpha"], np.radians(col(m["AOA"], "AOA")))
    assert np.array_equal(f["wind_onboard"]["wind_n"], col(m["NKF2"], "VWN"))
    assert np.array_equal(f["wind_onboard"]["wind_e"], col(m["NKF2"], "VWE"))
    # Plane 3.8 has no MOT_PWM_*: RCOU is normalised with RC3_MIN/MAX
    mot = f["motors"]
    lo, hi = params["RC3_MIN"], params["RC3_MAX"]
    assert "MOT_PWM_MIN" not in params
    assert (mot.attrs["pwm_min"], mot.attrs["pwm_max"]) == (lo, hi)
    assert np.array_equal(mot["pwm_3"], col(m["RCOU"], "C3"))
    assert np.allclose(mot["cmd_3"], np.clip((col(m["RCOU"], "C3") - lo) / (hi - lo), 0, 1))
    assert [c for c in mot.columns if c.startswith("pwm_")] == [f"pwm_{i}" for i in range(1, 15)]


def test_real_log_metadata(real):
    _, f, m, _ = real
    meta = f.meta
    assert meta.format == "dataflash"
    assert meta.vehicle_type == "fixedwing"
    assert meta.info["firmware"].startswith("ArduPlane V3.8.2-dev")
    first = m["GPS"][0]
    assert meta.origin == {"lat": first["Lat"], "lon": first["Lng"], "alt": first["Alt"]}
    assert f["gps"]["pos_n"][0] == 0.0 and f["gps"]["pos_d"][0] == pytest.approx(0.0, abs=1e-9)
    # GPS week 1973, 6448 s into it (2017-10-29), 18 leap seconds
    gps = f["gps"]
    expected = 315964800 + 1973 * 604800 + first["GMS"] / 1000 - 18 - first["TimeUS"] * 1e-6
    assert meta.utc_epoch == pytest.approx(expected, abs=0.3)
    # pymavlink's clock for the same message (it also builds it from GPS week and ms)
    assert meta.utc_epoch + gps.t[-1] == pytest.approx(m["GPS"][-1]["_timestamp"], abs=0.5)
    assert f["imu"].attrs == {"instance": 0, "primary": True, "source": "IMU"}
    assert f["imu_1"].attrs == {"instance": 1, "primary": False, "source": "IMU2"}
    assert f["mag_2"].attrs["instance"] == 2
    assert meta.info["message_counts"]["NKF1"] == len(m["NKF1"])
    # the 64 KiB copy ends in the middle of a record
    assert meta.skipped_records == 1 and any("end" in w for w in meta.warnings)
    assert f["imu"].units["gyro_x"] == "rad/s" and f["battery"].units["consumed"] == "mAh"


def test_detect():
    path = real_log(REAL)
    head = path.read_bytes()[:65536]
    assert dataflash.detect(path, head) == 100
    assert dataflash.detect(Path("x.txt"), head[200:]) in (60, 80)  # FMTs, not at the start
    assert dataflash.detect(Path("x.bin"), b"") == 0
    assert dataflash.detect(Path("x.bin"), np.random.default_rng(0).bytes(4096)) == 0
    assert dataflash.detect(Path("x.bin"), b"\xa3\x95\x80") >= 90


@pytest.mark.parametrize(
    "relpath",
    [
        "mavlink/quadplane_sitl.tlog",
        "px4/quad_auav_x21.ulg",
        "paparazzi/2005_muret/test.data",
        "paparazzi/2005_muret/test.log",
        "trisonica/line_samples.txt",
    ],
)
def test_detect_says_zero_for_other_formats(relpath):
    path = real_log(relpath)
    assert dataflash.detect(path, path.read_bytes()[:65536]) == 0


def test_other_formats_forced_as_dataflash_give_a_log_error():
    path = real_log("px4/quad_auav_x21.ulg")
    with pytest.raises(LogError, match="no FMT record"):
        io.read(path, format="dataflash")


def test_progress_is_reported():
    seen = []
    io.read(real_log(REAL), progress=seen.append)
    assert seen and seen[-1] == 1.0
    assert all(0.0 <= x <= 1.0 for x in seen) and seen == sorted(seen)


# --------------------------------------------------------------------------- writer round trips
DEFS_4X = {
    "IMU": (
        "QBffffffIIfBBHH",
        "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
        "s#EEEooo--O--zz",
        "F-000000-----00",
    ),
    "GPS": (
        "QBBIHBcLLeffffB",
        "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
        "s#---SmDUmnhnh-",
        "F----0BGGB000--",
    ),
    "GPA": ("QBCCCCfBIH", "TimeUS,I,VDop,HAcc,VAcc,SAcc,YAcc,VV,SMS,Delta", None, None),
    "MAG": (
        "QBhhhhhhhhhBI",
        "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S",
        None,
        None,
    ),
    "BARO": (
        "QBfffcfIffB",
        "TimeUS,I,Alt,AltAMSL,Press,Temp,CRt,SMS,Offset,GndTemp,Health",
        None,
        None,
    ),
    "ATT": (
        "QccccCCCCB",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
        None,
        None,
    ),
    "RCOU": ("QHHHHHHHHHHHHHH", "TimeUS," + ",".join(f"C{i}" for i in range(1, 15)), None, None),
    "BAT": (
        "QBfffffcfBBB",
        "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H,SH",
        None,
        None,
    ),
    "ARSP": (
        "QBffcffBBffB",
        "TimeUS,I,Airspeed,DiffPress,Temp,RawPress,Offset,U,H,Hp,TR,Pri",
        None,
        None,
    ),
    "AOA": ("Qff", "TimeUS,AOA,SSA", None, None),
    "XKF2": (
        "QBccccchhhhhhfff",
        "TimeUS,C,AX,AY,AZ,VWN,VWE,MN,ME,MD,MX,MY,MZ,IDX,IDY,IS",
        None,
        None,
    ),
    "PARM": ("QNff", "TimeUS,Name,Value,Default", None, None),
    "MSG": ("QZ", "TimeUS,Message", None, None),
}


def times(n: int, hz: float, start_us: int = 2_000_000, off: int = 0) -> np.ndarray:
    return start_us + off + np.round(np.arange(n) * 1e6 / hz).astype(np.int64)


def write_4x(path: Path, params: dict | None = None, n_imu: int = 400, seed: int = 0) -> dict:
    """A 4.x-style log; returns the values written."""
    rng = np.random.default_rng(seed)
    w = DataFlashWriter()
    for name, (fmt, cols, units, mults) in DEFS_4X.items():
        w.add_format(name, fmt, cols, units, mults)
    v: dict = {}
    for inst in (0, 1, 2):
        t = times(n_imu, 400, off=17 * inst)
        g = rng.normal(0, 0.3, (3, n_imu))
        a = rng.normal(0, 2, (3, n_imu))
        w.add_messages(
            "IMU",
            TimeUS=t,
            I=inst,
            GyrX=g[0],
            GyrY=g[1],
            GyrZ=g[2],
            AccX=a[0],
            AccY=a[1],
            AccZ=a[2] - 9.81,
            T=40 + inst,
        )
        v[f"imu{inst}"] = (t, g, a)
    ng = 20
    for inst in (0, 1):
        t = times(ng, 10, off=100 + inst)
        lat = -35.3632621 + rng.normal(0, 1e-4, ng)
        lon = 149.1652374 + rng.normal(0, 1e-4, ng)
        status = np.full(ng, 3)
        status[:2] = 1  # no fix yet
        w.add_messages(
            "GPS",
            TimeUS=t,
            I=inst,
            Status=status,
            GMS=345_600_000 + np.arange(ng) * 100,
            GWk=2300,
            NSats=14,
            HDop=0.77,
            Lat=lat,
            Lng=lon,
            Alt=584.31 + inst,
            Spd=5.0,
            GCrs=30.0,
            VZ=-1.25,
            U=1,
        )
        w.add_messages("GPA", TimeUS=t, I=inst, VDop=1.2, HAcc=0.61 + inst, VAcc=0.93, SAcc=0.21)
        v[f"gps{inst}"] = (t, lat, lon, status)
    nm = 50
    for inst in (0, 1):
        t = times(nm, 50, off=200 + inst)
        mag = rng.normal(0, 400, (3, nm))
        w.add_messages("MAG", TimeUS=t, I=inst, MagX=mag[0], MagY=mag[1], MagZ=mag[2], Health=1)
        v[f"mag{inst}"] = (t, mag)
    t = times(nm, 50, off=300)
    press = 94000 + rng.normal(0, 10, nm)
    w.add_messages("BARO", TimeUS=t, I=0, Alt=12.5, Press=press, Temp=31.27, CRt=0.5)
    v["baro"] = (t, press)
    t = times(100, 100, off=400)
    roll = rng.uniform(-60, 60, 100)
    yaw = rng.uniform(0, 359.99, 100)
    w.add_messages("ATT", TimeUS=t, DesRoll=roll, Roll=roll, Pitch=-4.56, Yaw=yaw)
    v["att"] = (t, roll, yaw)
    t = times(50, 50, off=500)
    pwm = rng.integers(900, 2100, (14, 50))
    w.add_messages("RCOU", TimeUS=t, **{f"C{i + 1}": pwm[i] for i in range(14)})
    v["rcou"] = (t, pwm)
    t = times(10, 10, off=600)
    volt = 16.8 - np.arange(10) * 0.01
    w.add_messages(
        "BAT", TimeUS=t, Inst=0, Volt=volt, Curr=12.5, CurrTot=np.arange(10) * 3.0, Temp=25.5
    )
    v["bat"] = (t, volt)
    for inst in (0, 1):
        t = times(20, 10, off=700 + inst)
        asp = rng.uniform(10, 20, 20)
        w.add_messages(
            "ARSP", TimeUS=t, I=inst, Airspeed=asp, DiffPress=0.5 * 1.2 * asp**2, Temp=20.5
        )
        v[f"arsp{inst}"] = (t, asp)
    t = times(20, 10, off=800)
    w.add_messages("AOA", TimeUS=t, AOA=np.linspace(-5, 15, 20), SSA=np.linspace(-3, 3, 20))
    for core in (0, 1):
        t = times(20, 10, off=900 + core)
        wn = rng.normal(0, 5, 20)
        w.add_messages("XKF2", TimeUS=t, C=core, VWN=wn, VWE=-wn)
        v[f"xkf2_{core}"] = (t, wn)
    w.add_messages("MSG", TimeUS=1_000_000, Message="ArduCopter V4.5.7 (2a3dc4b7)")
    w.params.update(params if params is not None else {"MOT_PWM_MIN": 1100, "MOT_PWM_MAX": 1900})
    w.params_time_us = 1_000_000
    w.write(path)
    return v


@pytest.fixture(scope="module")
def log4x(tmp_path_factory):
    path = tmp_path_factory.mktemp("df") / "copter4x.bin"
    params = {
        "MOT_PWM_MIN": 1100,
        "MOT_PWM_MAX": 1900,
        "MOT_SPIN_MIN": 0.12,
        "SERVO1_FUNCTION": 33,
        "SERVO2_FUNCTION": 34,
        "SERVO3_FUNCTION": 35,
        "SERVO4_FUNCTION": 36,
        "SERVO5_FUNCTION": 0,
    }
    v = write_4x(path, params)
    return path, v, io.read(path), pymavlink_messages(path)


def test_4x_round_trip_streams_and_instances(log4x):
    _, _, f, _ = log4x
    assert set(f.streams) == {
        "imu", "imu_1", "imu_2", "gps", "gps_1", "mag", "mag_1", "baro", "attitude", "motors",
        "battery", "airspeed", "airspeed_1", "air_angles", "wind_onboard",
    }  # fmt: skip
    assert f["imu_2"].attrs == {"instance": 2, "primary": False, "source": "IMU"}
    assert f["gps"].attrs["primary"] and not f["gps_1"].attrs["primary"]
    assert f.meta.vehicle_type == "multirotor" and f.meta.info["firmware"].startswith(
        "ArduCopter V4.5.7"
    )
    assert f.meta.warnings == [] and f.meta.skipped_records == 0


def test_4x_round_trip_values_within_resolution(log4x):
    _, v, f, _ = log4x
    for inst, name in ((0, "imu"), (1, "imu_1"), (2, "imu_2")):
        t, g, a = v[f"imu{inst}"]
        s = f[name]
        assert np.array_equal(s.t, t * 1e-6)
        assert np.allclose(s["gyro_x"], g[0], rtol=1e-6, atol=1e-7)  # float32
        assert np.allclose(s["accel_z"], a[2] - 9.81, rtol=1e-6, atol=1e-6)
        assert np.all(s["temperature"] == 40 + inst)
    t, lat, lon, status = v["gps1"]
    g = f["gps_1"]
    assert np.array_equal(g.t, t * 1e-6)
    assert np.allclose(g["lat"], lat, rtol=0, atol=0.51e-7) and np.allclose(
        g["lon"], lon, atol=0.51e-7
    )
    assert np.allclose(g["alt"], 585.31, atol=0.005)
    assert np.array_equal(g["fix"], status)
    assert np.allclose(g["vel_n"], 5 * math.cos(math.radians(30)), atol=1e-5)
    assert np.allclose(g["vel_d"], -1.25) and np.allclose(g["h_acc"], 1.61, atol=0.005)
    assert np.all(np.isnan(g["pos_n"][:2])) and np.all(np.isfinite(g["pos_n"][2:]))
    # origin: first 3-D fix of the primary GPS
    t0, lat0, lon0, _ = v["gps0"]
    assert f.meta.origin["lat"] == pytest.approx(lat0[2], abs=1e-7)
    assert f["gps"]["pos_e"][2] == pytest.approx(0.0, abs=1e-6)
    # GPS week 2300, 345600.2 s at the third row (TimeUS 2.2001 s), 18 leap seconds
    expect = 315964800 + 2300 * 604800 + 345600.2 - 18 - 2.2001
    assert f.meta.utc_epoch == pytest.approx(expect, abs=1e-3)
    t, mag = v["mag1"]
    assert np.allclose(f["mag_1"]["mag_y"], mag[1] / 1000, atol=0.5e-3 + 1e-12)
    t, roll, yaw = v["att"]
    att = f["attitude"]
    assert np.allclose(att["roll"], np.radians(roll), atol=np.radians(0.005) + 1e-12)
    assert np.allclose(att["yaw"], np.radians(yaw), atol=np.radians(0.005) + 1e-12)
    assert np.allclose(att["pitch"], np.radians(-4.56), atol=1e-12)
    t, press = v["baro"]
    assert np.allclose(f["baro"]["pressure"], press, rtol=1e-7)
    assert np.allclose(f["baro"]["temperature"], 31.27, atol=1e-9)
    t, volt = v["bat"]
    assert np.allclose(f["battery"]["voltage"], volt, rtol=1e-6)
    assert np.allclose(f["battery"]["current"], 12.5)
    for inst, name in ((0, "airspeed"), (1, "airspeed_1")):
        t, asp = v[f"arsp{inst}"]
        assert np.allclose(f[name]["airspeed"], asp, rtol=1e-6)
        assert np.allclose(f[name]["temperature"], 20.5)
    assert np.allclose(f["air_angles"]["beta"], np.radians(np.linspace(-3, 3, 20)), rtol=1e-6)
    t, wn = v["xkf2_0"]  # core 0 only
    wo = f["wind_onboard"]
    assert np.array_equal(wo.t, t * 1e-6)
    assert np.allclose(wo["wind_n"], wn, atol=0.005 + 1e-12) and wo.attrs["source"] == "XKF2"


def test_4x_pymavlink_reads_the_writer_output(log4x):
    _, v, _, (m, params) = log4x
    assert len(m["IMU"]) == 3 * 400 and len(m["GPS"]) == 40 and len(m["RCOU"]) == 50
    assert (
        len(m["XKF2"]) == 40
        and len(m["PARM"]) == 8
        and params["MOT_SPIN_MIN"] == pytest.approx(0.12)
    )
    assert len(m["FMTU"]) == 2 and len(m["UNIT"]) > 30 and len(m["MULT"]) > 10
    imu1 = [d for d in m["IMU"] if d["I"] == 1]
    t, g, a = v["imu1"]
    assert np.array_equal(col(imu1, "TimeUS"), t)
    assert np.allclose(col(imu1, "GyrY"), g[1], rtol=1e-6, atol=1e-7)
    t, roll, _ = v["att"]
    assert np.allclose(col(m["ATT"], "Roll"), roll, atol=0.005 + 1e-9)
    t, lat, lon, _ = v["gps0"]
    gps0 = [d for d in m["GPS"] if d["I"] == 0]
    assert np.allclose(col(gps0, "Lat"), lat, atol=0.51e-7)
    assert np.allclose(col(gps0, "HDop"), 0.77) and np.allclose(col(gps0, "Alt"), 584.31)
    t, pwm = v["rcou"]
    assert np.array_equal(col(m["RCOU"], "C7"), pwm[6])
    assert m["MSG"][0]["Message"] == "ArduCopter V4.5.7 (2a3dc4b7)"
    # records come out in time order (FMT first)
    ts = [d["TimeUS"] for k, ms in m.items() if k not in ("FMT",) for d in ms if "TimeUS" in d]
    assert min(ts) == 1_000_000


def test_4x_motors_normalised_with_mot_pwm(log4x):
    _, v, f, _ = log4x
    mot = f["motors"]
    t, pwm = v["rcou"]
    assert (mot.attrs["pwm_min"], mot.attrs["pwm_max"]) == (1100.0, 1900.0)
    assert mot.attrs["spin_min"] == pytest.approx(0.12)
    assert mot.attrs["motor_channels"] == [1, 2, 3, 4]
    assert np.array_equal(mot["pwm_5"], pwm[4])
    assert np.allclose(mot["cmd_5"], np.clip((pwm[4] - 1100) / 800, 0, 1))
    assert mot["cmd_1"].min() >= 0 and mot["cmd_1"].max() <= 1


def test_motors_fall_back_to_rc3_when_mot_pwm_min_is_zero(tmp_path):
    p = tmp_path / "old.bin"
    v = write_4x(p, {"MOT_PWM_MIN": 0, "MOT_PWM_MAX": 0, "RC3_MIN": 1050, "RC3_MAX": 1950})
    mot = io.read(p)["motors"]
    assert (mot.attrs["pwm_min"], mot.attrs["pwm_max"]) == (1050.0, 1950.0)
    assert mot.attrs["pwm_range_from"] == "RC3_MIN/RC3_MAX"
    assert np.allclose(mot["cmd_2"], np.clip((v["rcou"][1][1] - 1050) / 900, 0, 1))
    assert "motor_channels" not in mot.attrs


def test_motors_without_any_pwm_parameter_assume_1000_2000_with_a_warning(tmp_path):
    p = tmp_path / "noparams.bin"
    v = write_4x(p, {"FOO": 1})
    f = io.read(p)
    assert (f["motors"].attrs["pwm_min"], f["motors"].attrs["pwm_max"]) == (1000.0, 2000.0)
    assert np.allclose(f["motors"]["cmd_1"], np.clip((v["rcou"][1][0] - 1000) / 1000, 0, 1))
    assert any("1000-2000" in w for w in f.meta.warnings)


def write_3x(path: Path) -> dict:
    """An ArduCopter 3.1-style log: TimeMS, IMU + IMU2, 3.1 GPS, CURR in centivolts, PARM
    without time."""
    w = DataFlashWriter()
    w.add_format("PARM", "Nf", "Name,Value")
    w.add_format("MSG", "Z", "Message")
    w.add_format("IMU", "Iffffff", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.add_format("IMU2", "Iffffff", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    w.add_format(
        "GPS", "BIHBcLLeeEefI", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T"
    )
    w.add_format("ATT", "IccccCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw")
    w.add_format("CURR", "IhIhhhf", "TimeMS,ThrOut,ThrInt,Volt,Curr,Vcc,CurrTot")
    w.add_format("MAG", "Ihhhhhhhhh", "TimeMS,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOfsX,MOfsY,MOfsZ")
    w.add_messages("MSG", Message="ArduCopter V3.1.3 (7c3a6b9b)")
    w.params.update({"RC3_MIN": 1000, "RC3_MAX": 2000, "FRAME": 1})
    n = 100
    tms = 10_000 + np.arange(n) * 20
    w.add_messages("IMU", TimeMS=tms, GyrX=np.linspace(-1, 1, n), AccZ=-9.8)
    w.add_messages("IMU2", TimeMS=tms + 1, GyrX=np.linspace(-2, 2, n), AccZ=-9.7)
    boot = 10_000 + np.arange(10) * 200
    tow = 100_000_000 + np.arange(10) * 200
    w.add_messages(
        "GPS",
        order_us=boot * 1000,
        Status=3,
        TimeMS=tow,
        Week=1800,
        NSats=9,
        HDop=1.5,
        Lat=47.3977419,
        Lng=8.5455939,
        RelAlt=1.0,
        Alt=488.0,
        Spd=2.0,
        GCrs=90.0,
        VZ=0.5,
        T=boot,
    )
    w.add_messages("ATT", TimeMS=tms[::2] + 3, Roll=12.34, Pitch=-5.67, Yaw=271.5)
    w.add_messages("CURR", TimeMS=tms[::10] + 5, Volt=1640, Curr=1234, CurrTot=100.0)  # cV, cA
    w.add_messages("MAG", TimeMS=tms[::5] + 7, MagX=210, MagY=-30, MagZ=-400)
    w.write(path)
    return {"tms": tms, "boot": boot, "tow": tow}


def test_3x_round_trip(tmp_path):
    p = tmp_path / "copter31.bin"
    v = write_3x(p)
    f = io.read(p)
    assert {"imu", "imu_1", "gps", "attitude", "battery", "mag"} <= set(f.streams)
    assert f["imu_1"].attrs["source"] == "IMU2" and f["imu_1"].attrs["instance"] == 1
    assert np.allclose(f["imu"].t, v["tms"] * 1e-3)
    assert np.allclose(f["imu_1"]["gyro_x"], np.linspace(-2, 2, 100), rtol=1e-6, atol=1e-7)
    gps = f["gps"]
    assert np.allclose(gps.t, v["boot"] * 1e-3)  # T is boot ms ...
    assert np.allclose(gps["gps_tow"], v["tow"] * 1e-3)  # ... and TimeMS the GPS time of week
    assert np.all(gps["gps_week"] == 1800)
    assert np.allclose(gps["lat"], 47.3977419, atol=1e-9) and np.allclose(gps["alt"], 488.0)
    assert np.allclose(gps["vel_e"], 2.0) and np.allclose(gps["vel_n"], 0.0, atol=1e-12)
    expect = 315964800 + 1800 * 604800 + 100_000.0 - 16 - 10.0  # 2014: 16 leap seconds
    assert f.meta.utc_epoch == pytest.approx(expect, abs=1e-6)
    assert np.allclose(f["attitude"]["roll"], math.radians(12.34))
    assert np.allclose(f["attitude"]["yaw"], math.radians(271.5))
    bat = f["battery"]
    assert bat.attrs["source"] == "CURR"
    assert np.allclose(bat["voltage"], 16.40) and np.allclose(bat["current"], 12.34)
    assert np.allclose(f["mag"]["mag_x"], 0.210)
    assert f.meta.vehicle_type == "multirotor" and f.meta.info["firmware"].startswith(
        "ArduCopter V3.1.3"
    )
    assert f.meta.parameters == {"RC3_MIN": 1000.0, "RC3_MAX": 2000.0, "FRAME": 1.0}
    # pymavlink reads the same file; CURR.Volt stays the raw centivolts there
    m, params = pymavlink_messages(p)
    assert len(m["IMU"]) == len(m["IMU2"]) == 100 and len(m["GPS"]) == 10
    assert m["CURR"][0]["Volt"] == 1640 and m["CURR"][0]["Curr"] == 1234
    assert col(m["GPS"], "TimeMS").tolist() == v["tow"].tolist()
    assert m["ATT"][0]["Roll"] == pytest.approx(12.34) and params["RC3_MAX"] == 2000.0


def test_copter_33_rcou_ch_fields_give_motors(tmp_path):
    """ArduCopter 3.3 logs: RCOU with TimeMS and Ch1..Ch8 (neither C1 nor Chan1)."""
    w = DataFlashWriter()
    w.add_format("RCOU", "Ihhhhhhhh", "TimeMS," + ",".join(f"Ch{i}" for i in range(1, 9)))
    w.params.update({"RC3_MIN": 1000, "RC3_MAX": 1900})
    tms = 5_000 + 20 * np.arange(30)
    pwm = {i: 1100 + 10 * i + np.arange(30) for i in range(1, 5)}  # motors 1..4 driven
    w.add_messages("RCOU", TimeMS=tms, **{f"Ch{i}": v for i, v in pwm.items()}, Ch5=1500)
    p = w.write(tmp_path / "copter33.bin")
    mot = io.read(p)["motors"]
    assert np.array_equal(mot.t, tms * 1e-3)
    for i in range(1, 5):
        assert np.array_equal(mot[f"pwm_{i}"], pwm[i])
        assert np.allclose(mot[f"cmd_{i}"], (pwm[i] - 1000) / 900)
    assert np.all(mot["pwm_5"] == 1500)
    assert "pwm_6" not in mot.columns  # Ch6..Ch8 are 0 throughout: never driven


def test_real_copter_33_motors_equal_pymavlink_rcou():
    """The real ArduCopter 3.3 quadrotor flight: motors from RCOU Ch1..Ch4, row for row."""
    path = real_log("ardupilot/copter_3.3_loiter_log171.bin")
    f = io.read(path)
    m, params = pymavlink_messages(path)
    rcou = m["RCOU"]
    assert len(rcou) == 11916 and sorted(k for k in rcou[0] if k.startswith("Ch")) == [
        "Ch1",
        "Ch2",
        "Ch3",
        "Ch4",
    ]
    mot = f["motors"]
    assert len(mot) == len(rcou)
    assert np.array_equal(mot.t, col(rcou, "TimeMS") * 1e-3)
    assert [c for c in mot.columns if c.startswith("pwm_")] == ["pwm_1", "pwm_2", "pwm_3", "pwm_4"]
    for i in range(1, 5):
        assert np.array_equal(mot[f"pwm_{i}"], col(rcou, f"Ch{i}"))
    # no MOT_PWM_* in 3.3: the throttle channel's range
    assert (mot.attrs["pwm_min"], mot.attrs["pwm_max"]) == (params["RC3_MIN"], params["RC3_MAX"])
    assert np.allclose(mot["cmd_1"], np.clip((col(rcou, "Ch1") - 1000.0) / 900.0, 0, 1))
    assert mot["pwm_1"].max() > 1500  # it flew
    assert {"imu", "gps", "mag", "battery", "attitude"} <= set(f.streams)


def test_writer_rejects_bad_definitions():
    w = DataFlashWriter()
    with pytest.raises(ValueError, match="columns"):
        w.add_format("X", "Qf", "TimeUS")
    with pytest.raises(ValueError, match="unknown format"):
        w.add_format("X", "Qx", "TimeUS,A")
    with pytest.raises(ValueError, match="4 ASCII"):
        w.add_format("TOOLONG", "Q", "TimeUS")
    w.add_format("X", "Qf", "TimeUS,A")
    with pytest.raises(ValueError, match="no columns"):
        w.add_messages("X", TimeUS=1, B=2)
    with pytest.raises(KeyError):
        w.add_messages("Y", TimeUS=1)


def test_writer_saturates_and_rounds_scaled_integers(tmp_path):
    w = DataFlashWriter()
    w.add_format("T", "QcCeLb", "TimeUS,A,B,C,D,E")
    w.add_messages("T", TimeUS=[1, 2], A=[12.346, 400.0], B=[-1.0, 1.005], C=[1e9, -0.004],
                   D=[-35.12345678, 181.0], E=[300, -300])  # fmt: skip
    p = w.write(tmp_path / "t.bin")
    m, _ = pymavlink_messages(p)
    r = m["T"]
    assert [r[0]["A"], r[1]["A"]] == [12.35, 327.67]  # int16 saturates at 32767
    assert r[0]["B"] == 0.0 and r[1]["B"] == pytest.approx(1.0, abs=0.011)
    assert r[0]["C"] == pytest.approx(21474836.47) and r[1]["C"] == 0.0
    assert r[0]["D"] == pytest.approx(-35.1234568, abs=1e-9) and r[1]["D"] == pytest.approx(181.0)
    assert [r[0]["E"], r[1]["E"]] == [127, -128]


# --------------------------------------------------------------------------- bad input
def test_empty_file(tmp_path):
    p = tmp_path / "empty.bin"
    p.write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        io.read(p, format="dataflash")
    with pytest.raises(LogError, match="empty"):
        dataflash.read(p)


def test_random_bytes(tmp_path):
    p = tmp_path / "random.bin"
    p.write_bytes(np.random.default_rng(1).bytes(20000))
    with pytest.raises(LogError, match="no FMT record"):
        io.read(p, format="dataflash")


def test_formats_without_data_records(tmp_path):
    w = DataFlashWriter()
    w.add_format("IMU", "Qf", "TimeUS,GyrX")
    p = w.write(tmp_path / "fmt_only.bin")
    with pytest.raises(LogError, match="no data record"):
        io.read(p, format="dataflash")


def test_records_without_fmt(tmp_path, log4x):
    raw = log4x[0].read_bytes()
    fmt = bytes((0xA3, 0x95, 0x80))
    # drop the leading FMT block (89 bytes each): the data records are then undecodable
    k = 0
    while raw[k : k + 3] == fmt:
        k += 89
    assert k > 89 * 10
    p = tmp_path / "nofmt.bin"
    p.write_bytes(raw[k:])
    with pytest.raises(LogError, match="no FMT record"):
        io.read(p, format="dataflash")


def test_truncated_real_log_is_salvaged(tmp_path):
    raw = real_log(REAL).read_bytes()
    full = io.read(real_log(REAL))
    p = tmp_path / "cut.bin"
    p.write_bytes(raw[:40_013])  # in the middle of a record
    f = io.read(p)
    assert 0 < len(f["imu"]) < len(full["imu"])
    assert f.meta.skipped_records >= 1
    assert any("skipped" in w and "end" in w for w in f.meta.warnings)
    n = len(f["imu"])
    assert np.array_equal(f["imu"]["gyro_x"], full["imu"]["gyro_x"][:n])


def test_garbage_in_the_middle_resyncs(tmp_path):
    raw = bytearray(real_log(REAL).read_bytes())
    full = io.read(real_log(REAL))
    rng = np.random.default_rng(7)
    # three stretches of garbage, each ending in a false header
    for at in (50_000, 30_000, 20_011):
        raw[at:at] = rng.bytes(37) + b"\xa3\x95"
    p = tmp_path / "garbage.bin"
    p.write_bytes(bytes(raw))
    f = io.read(p)
    assert f.meta.skipped_records >= 3
    assert any("middle" in w for w in f.meta.warnings)
    for s in ("imu", "imu_1", "attitude", "gps", "wind_onboard"):
        assert len(full[s]) - 3 <= len(f[s]) <= len(full[s])
    # the same records as pymavlink, which resyncs byte by byte too
    m, params = pymavlink_messages(p)
    assert 806 <= len(f.meta.parameters) == len(params)
    assert len(f["imu"]) == len(m["IMU"]) and len(f["attitude"]) == len(m["ATT"])
    assert f.meta.info["message_counts"] == {k: len(v) for k, v in sorted(m.items())}


def test_time_going_backwards_and_nan_are_dropped_with_a_warning(tmp_path):
    w = DataFlashWriter()
    w.add_format("IMU", "Qffffff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ")
    t = 1_000_000 + np.arange(100) * 2500
    t[50] = 10**15  # one corrupted time stamp far ahead
    t[70] = t[69]  # a repeat
    t[80:83] = 900_000  # going back
    gx = np.linspace(0, 1, 100)
    gx[10] = np.nan
    # order_us keeps the records in this (corrupted) order instead of sorting them by time
    w.add_messages("IMU", order_us=np.arange(100), TimeUS=t, GyrX=gx, AccZ=-9.8)
    f = io.read(w.write(tmp_path / "back.bin"))
    imu = f["imu"]
    assert len(imu) == 100 - 1 - 1 - 3
    assert np.all(np.diff(imu.t) > 0) and np.isnan(imu["gyro_x"][10])
    assert f.meta.info["time_dropped"]["imu"] == 5
    assert any("a jump" in x and "imu 5" in x for x in f.meta.warnings)


def test_file_never_modified(tmp_path):
    raw = real_log(REAL).read_bytes()
    p = tmp_path / "ro.bin"
    p.write_bytes(raw)
    p.chmod(0o444)
    io.read(p)
    assert p.read_bytes() == raw


# --------------------------------------------------------------------------- corruption campaign
def small_log(path: Path) -> Path:
    w = DataFlashWriter()
    for name in ("IMU", "GPS", "ATT", "MAG", "RCOU", "BAT", "XKF2", "PARM", "MSG"):
        fmt, cols, units, mults = DEFS_4X[name]
        w.add_format(name, fmt, cols, units, mults)
    rng = np.random.default_rng(3)
    t = times(40, 100)
    w.add_messages("IMU", TimeUS=t, I=t % 2, GyrX=rng.normal(0, 1, 40), AccZ=-9.8)
    t = times(6, 10)
    w.add_messages(
        "GPS", TimeUS=t, Status=3, GMS=1000 * np.arange(6), GWk=2200, Lat=-35.1, Lng=149.1
    )
    w.add_messages("ATT", TimeUS=times(10, 50, off=3), Roll=np.linspace(-10, 10, 10))
    w.add_messages("MAG", TimeUS=times(5, 25, off=5), MagX=300)
    w.add_messages("RCOU", TimeUS=times(10, 50, off=7), C1=1500, C3=1200)
    w.add_messages("BAT", TimeUS=times(3, 10, off=9), Volt=12.0, Curr=3.0)
    w.add_messages("XKF2", TimeUS=times(5, 25, off=11), C=0, VWN=1.5, VWE=-2.5)
    w.add_messages("MSG", TimeUS=1_000_000, Message="ArduPlane V4.5.0")
    w.params.update({"MOT_PWM_MIN": 1000, "MOT_PWM_MAX": 2000, "Q_ENABLE": 1})
    return w.write(path)


def corrupt(raw: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(raw)
    kind = int(rng.integers(7))
    n = len(b)
    if kind == 0:  # truncation at a random point
        return bytes(b[: int(rng.integers(0, n))])
    if kind == 1:  # flipped bits
        for i in rng.integers(0, n, int(rng.integers(1, 40))):
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == 2:  # random bytes overwritten
        i = int(rng.integers(0, n))
        k = int(rng.integers(1, 300))
        b[i : i + k] = rng.bytes(min(k, n - i))
    elif kind == 3:  # garbage inserted (sometimes with false headers)
        for _ in range(int(rng.integers(1, 6))):
            g = bytearray(rng.bytes(int(rng.integers(1, 120))))
            if rng.random() < 0.5 and len(g) > 3:
                g[0:3] = bytes((0xA3, 0x95, int(rng.integers(0, 256))))
            i = int(rng.integers(0, len(b) + 1))
            b[i:i] = g
    elif kind == 4:  # stretches deleted or duplicated
        i = int(rng.integers(0, n))
        k = int(rng.integers(1, 500))
        if rng.random() < 0.5:
            del b[i : i + k]
        else:
            b[i:i] = b[i : i + k]
    elif kind == 5:  # header bytes and FMT fields hit on purpose
        pos = [j for j in range(n - 2) if b[j] == 0xA3 and b[j + 1] == 0x95]
        for j in rng.choice(pos, size=min(len(pos), int(rng.integers(1, 20))), replace=False):
            b[int(j) + int(rng.integers(0, 8))] = int(rng.integers(0, 256))
    else:  # FMT definitions mangled: other format characters, lengths or labels
        fmts = [j for j in range(n - 89) if b[j : j + 3] == b"\xa3\x95\x80"]
        chars = b"abBhHiIqQfdgnNZcCeELM"
        for j in rng.choice(fmts, size=min(len(fmts), int(rng.integers(1, 6))), replace=False):
            j = int(j)
            what = int(rng.integers(3))
            if what == 0:
                k = int(rng.integers(1, 17))
                b[j + 9 : j + 25] = bytes(rng.choice(list(chars), k).tolist()).ljust(16, b"\0")
            elif what == 1:
                b[j + 4] = int(rng.integers(0, 256))
            else:
                b[j + 25 : j + 89] = b",".join([b"TimeUS", b"I", b"GyrX", b"Name", b"C"]).ljust(
                    64, b"\0"
                )
    return bytes(b)


def test_corruption_campaign(tmp_path):
    """240 seeded corruptions (truncation, flipped, overwritten, inserted, deleted or duplicated
    bytes, hit headers, mangled FMT definitions) of a small synthetic log and of a slice of the
    real log: only a Flight or a LogError may come out."""
    sources = [small_log(tmp_path / "small.bin").read_bytes()]
    try:
        sources.append(real_log(REAL).read_bytes()[:24_000])
    except pytest.skip.Exception:
        pass
    rng = np.random.default_rng(2024)
    outcomes = Counter()
    p = tmp_path / "c.bin"
    for i in range(240):
        raw = sources[i % len(sources)]
        p.write_bytes(corrupt(raw, rng))
        try:
            f = io.read(p, format="dataflash")
        except LogError as e:
            assert str(e).startswith(str(p))
            outcomes["LogError"] += 1
            continue
        assert isinstance(f, Flight)
        for s in f.streams.values():
            assert np.all(np.diff(s.t) > 0)
        outcomes["Flight"] += 1
    assert sum(outcomes.values()) == 240
    assert outcomes["Flight"] > 120  # most corruptions leave a salvageable log


@pytest.mark.parametrize("att_id", [201, 200])
def test_fmt_anywhere_and_type_ids_redefined(tmp_path, att_id):
    """Two logs back to back: FMTs in the middle of the file; with att_id 200, type 200 is
    IMU in the first part and ATT in the second (as when logs are concatenated)."""
    a = DataFlashWriter()
    a.add_format("IMU", "Qffffff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ", type_id=200)
    a.add_messages("IMU", TimeUS=times(30, 100), GyrX=np.linspace(0, 1, 30))
    b = DataFlashWriter()
    b.add_format("ATT", "QccccCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw", type_id=att_id)
    b.add_format("MSG", "QZ", "TimeUS,Message", type_id=202)
    b.add_messages("ATT", TimeUS=times(12, 10, start_us=9_000_000), Roll=np.arange(12.0))
    b.add_messages("MSG", TimeUS=9_000_000, Message="ArduRover V4.4.0")
    p = tmp_path / "two.bin"
    p.write_bytes(a.to_bytes() + b.to_bytes())
    f = io.read(p)
    assert len(f["imu"]) == 30 and np.allclose(f["imu"]["gyro_x"], np.linspace(0, 1, 30))
    assert len(f["attitude"]) == 12
    assert np.allclose(f["attitude"]["roll"], np.radians(np.arange(12.0)))
    assert f.meta.vehicle_type == "rover" and f.meta.skipped_records == 0
    if att_id != 200:  # pymavlink's indexer keeps only the last definition of a type id
        m, _ = pymavlink_messages(p)
        assert len(m["IMU"]) == 30 and len(m["ATT"]) == 12


@pytest.mark.parametrize(
    "text,params,kind",
    [
        ("ArduPlane V4.5.0 (abc)", {"Q_ENABLE": 1}, "vtol"),
        ("ArduPlane V4.5.0 (abc)", {"Q_ENABLE": 0}, "fixedwing"),
        ("APM:Copter V3.3.3 (d6053245)", {}, "multirotor"),
        ("ArduCopter V4.4.4 (heli)", {"FRAME_CLASS": 6}, "helicopter"),
        ("Rover V4.2.0", {}, "rover"),
        ("Initialising APM", {}, None),
    ],
)
def test_vehicle_type_from_msg_text(tmp_path, text, params, kind):
    w = DataFlashWriter()
    w.add_format("MSG", "QZ", "TimeUS,Message")
    w.add_format("ATT", "QccccCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw")
    w.add_messages("MSG", TimeUS=1000, Message=text)
    w.add_messages("ATT", TimeUS=times(3, 10), Roll=1.0)
    w.params.update(params)
    f = io.read(w.write(tmp_path / "v.bin"))
    assert f.meta.vehicle_type == kind
    if kind:
        assert f.meta.info["firmware"] == text


def test_vehicle_type_from_ver_message(tmp_path):
    w = DataFlashWriter()
    w.add_format("VER", "QBHBBBBIZHBBII", "TimeUS,BT,BST,Maj,Min,Pat,FWT,GH,FWS,APJ,BU,FV,IMI,ICI")
    w.add_messages("VER", TimeUS=1000, FWS="ArduCopter V4.6.0-dev", Maj=4, Min=6)
    w.add_format("AOA", "Qff", "TimeUS,AOA,SSA")
    w.add_messages("AOA", TimeUS=times(3, 10), AOA=2.0)
    f = io.read(w.write(tmp_path / "ver.bin"))
    assert (
        f.meta.vehicle_type == "multirotor" and f.meta.info["firmware"] == "ArduCopter V4.6.0-dev"
    )
    assert np.allclose(f["air_angles"]["alpha"], math.radians(2.0))


def test_undecodable_format_is_skipped_and_counted(tmp_path):
    """A FMT whose length disagrees with its format: its records are stepped over (as
    pymavlink does) and counted, the rest of the log is read."""
    w = DataFlashWriter()
    w.add_format("ATT", "QccccCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw")
    w.add_format("BAD", "Qf", "TimeUS,X")
    w.add_messages("ATT", TimeUS=times(5, 10), Roll=3.0)
    w.add_messages("BAD", TimeUS=times(7, 10, off=1), X=1.0)
    raw = bytearray(w.to_bytes())
    fmt_bad = raw.find(b"BAD\0") - 5  # the FMT record of BAD; its Length byte is at +4
    raw[fmt_bad + 4] = 9  # says 9 bytes; "Qf" needs 3 + 12
    p = tmp_path / "bad.bin"
    p.write_bytes(bytes(raw))
    f = io.read(p)
    assert len(f["attitude"]) == 5
    assert any("BAD: 7 records not decoded" in w for w in f.meta.warnings)
    assert f.meta.skipped_records >= 7


def test_no_decodable_record(tmp_path):
    w = DataFlashWriter()
    w.add_format("ATT", "QccccCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw")
    w.add_messages("ATT", TimeUS=times(5, 10), Roll=3.0)
    raw = bytearray(w.to_bytes())
    raw[raw.find(b"ATT\0") - 1] = 20  # the FMT's Length byte: 20, but QccccCC needs 25
    p = tmp_path / "undecodable.bin"
    p.write_bytes(bytes(raw))
    with pytest.raises(LogError, match="no decodable data record"):
        io.read(p, format="dataflash")
