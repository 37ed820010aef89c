"""Paparazzi .log + .data reader: the three real logs, synthetic messages, bad input, corruption."""

from __future__ import annotations

import dataclasses
import math
import random
import shutil
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, real_log
from windcli import geometry, io
from windcli.errors import LogError
from windcli.io import paparazzi

MURET = "paparazzi/2005_muret/test"
LYR = "paparazzi/2009_longyearbyen/09_05_13__14_38_13"
DELFT = "paparazzi/tudelft_2020/20_06_02__14_19_30.data"


# ---------------------------------------------------------------- independent helpers
def lines_of(path: Path, ac: int | None = None, msg: str | None = None) -> list[list[str]]:
    """The .data lines split on whitespace, optionally of one aircraft and message."""
    out = []
    for line in path.read_text().splitlines():
        p = line.split()
        if len(p) < 3:
            continue
        if ac is not None and p[1] != str(ac):
            continue
        if msg is not None and p[2] != msg:
            continue
        out.append(p)
    return out


def distinct_times(rows: list[list[str]]) -> int:
    """Rows whose time differs from the previous row's (what clean_time keeps)."""
    n, prev = 0, None
    for p in rows:
        if p[0] != prev:
            n += 1
        prev = p[0]
    return n


def row_at(stream, t: float) -> int:
    i = int(np.flatnonzero(np.isclose(stream.t, t, atol=1e-9, rtol=0))[0])
    return i


def same_flight(a, b) -> bool:
    """Flights equal apart from the provenance the dispatcher fills from the path given."""
    ma = dataclasses.replace(a.meta, source_path="", source_sha256="")
    mb = dataclasses.replace(b.meta, source_path="", source_sha256="")
    return (
        dataclasses.asdict(ma) == dataclasses.asdict(mb)
        and all(s.equals(b.streams[k]) for k, s in a.streams.items())
        and list(a.streams) == list(b.streams)
    )


def write_data(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def read_data(path: Path, **kw):
    return io.read(path, format="paparazzi", **kw)


# ---------------------------------------------------------------- 2005, two aircraft, old protocol
@pytest.fixture(scope="module")
def muret4():
    return io.read(real_log(MURET + ".log"))


@pytest.fixture(scope="module")
def muret9():
    return io.read(real_log(MURET + ".data"), aircraft=9)


def test_muret_default_aircraft_is_the_busiest_and_the_other_is_named(muret4):
    data = real_log(MURET + ".data")
    per_ac = Counter(p[1] for p in lines_of(data))
    assert per_ac == {"4": 15383, "9": 4697}
    m = muret4.meta
    assert m.info["aircraft_id"] == 4
    assert m.info["aircraft_ids"] == {"4": 15383, "9": 4697}
    assert any("9 (4697 lines)" in w and "--aircraft" in w for w in m.warnings)
    assert m.info["aircraft_name"] == "Plaster1"
    assert m.info["airframe"] == "Plaster White 1"
    assert m.info["definitions"] == "protocol section of test.log"
    assert m.vehicle_type == "fixedwing"
    # the airframe in the .log names no firmware: guessed, but with a .log no warning
    assert (
        m.info["vehicle_type_source"] == "guessed from the message names (no ROTORCRAFT_* message)"
    )
    assert not any("is a guess" in w for w in m.warnings)
    assert m.utc_epoch == pytest.approx(1127312642.57)
    assert m.parameters["AILEVON_AILERON_RATE"] == 0.55
    assert m.skipped_records == 0


def test_muret_message_counts_match_the_lines(muret4):
    data = real_log(MURET + ".data")
    counts = Counter(p[2] for p in lines_of(data, ac=4))
    assert muret4.meta.info["message_counts"] == dict(counts)
    att = lines_of(data, 4, "ATTITUDE")
    assert len(muret4["attitude"]) == distinct_times(att) == 1100
    assert len(muret4["battery"]) == len(lines_of(data, 4, "BAT")) == 272
    unmapped = muret4.meta.info["unmapped_messages"]
    assert unmapped["CAM"] == counts["CAM"] and "ATTITUDE" not in unmapped


def test_muret_attitude_is_int8_degrees_in_field_order_phi_psi_theta(muret4):
    # "463.26 4 ATTITUDE 5 0 -15": phi = 5 deg, psi = 0, theta = -15 deg (the 2005 protocol)
    att = muret4["attitude"]
    i = row_at(att, 463.26)
    assert att["roll"][i] == pytest.approx(math.radians(5))
    assert att["yaw"][i] == 0
    assert att["pitch"][i] == pytest.approx(math.radians(-15))


def test_muret_bat_voltage_is_decivolts(muret4):
    # "463.26 4 BAT 25 126 0 0 4 4 0" with voltage unit="1e-1V"
    bat = muret4["battery"]
    assert bat["voltage"][row_at(bat, 463.26)] == pytest.approx(12.6)


def test_muret_aircraft_4_never_had_a_fix(muret4):
    modes = {p[3] for p in lines_of(real_log(MURET + ".data"), 4, "GPS")}
    assert modes == {"0"}
    assert "gps" not in muret4
    assert any("GPS" in w and "3-D fix" in w for w in muret4.meta.warnings)


def test_muret_gps_of_aircraft_9_is_at_garmisch_in_cm(muret9):
    # The "Muret" sample was flown at MAV05, Garmisch-Partenkirchen (UTM zone 32): the GPS
    # lines say so, and so do the flight plan and NAVIGATION_REF in the same log.
    data = real_log(MURET + ".data")
    gps_lines = lines_of(data, 9, "GPS")
    gps = muret9["gps"]
    assert len(gps) == len(gps_lines) == 584
    line = "897.26 9 GPS 3 65780642 526086479 2539 71371 11 -11 311862748 32".split()
    assert line in gps_lines
    i = row_at(gps, 897.26)
    lat, lon = geometry.utm_to_geodetic(657806.42, 5260864.79, 32)
    assert gps["lat"][i] == pytest.approx(lat, abs=1e-9)
    assert gps["lon"][i] == pytest.approx(lon, abs=1e-9)
    assert 47.47 < gps["lat"][i] < 47.50 and 11.08 < gps["lon"][i] < 11.11
    fp = muret9.meta.info["flight_plan"]
    assert fp["name"] == "Garmisch"
    assert gps["lat"][i] == pytest.approx(fp["lat0"], abs=0.01)
    # alt is in cm in the 2005 protocol: 713.71 m, next to the flight plan's 730 m ground
    assert gps["alt"][i] == pytest.approx(713.71)
    course = math.radians(253.9)
    assert gps["course"][i] == pytest.approx(course)
    assert gps["vel_n"][i] == pytest.approx(0.11 * math.cos(course))
    assert gps["vel_e"][i] == pytest.approx(0.11 * math.sin(course))
    assert gps["vel_d"][i] == pytest.approx(0.11)  # climb -11 cm/s
    assert gps["gps_tow"][i] == pytest.approx(311862.748)
    assert "gps_week" not in gps  # the 2005 GPS message has no week
    # no-fix rows carry no position; the origin is the first 3-D fix
    nofix = gps["fix"] < 3
    assert nofix.any() and np.isnan(gps["lat"][nofix]).all()
    first = np.flatnonzero(~nofix)[0]
    o = muret9.meta.origin
    assert (o["lat"], o["lon"], o["alt"]) == (
        gps["lat"][first],
        gps["lon"][first],
        gps["alt"][first],
    )
    assert gps["pos_n"][first] == pytest.approx(0, abs=1e-6)
    ref = muret9.meta.info["navigation_ref"]
    assert ref["utm_zone"] == 32 and ref["lat"] == pytest.approx(47.482, abs=0.001)
    # the ground computer's clock was 90 s ahead of GPS time
    assert muret9.meta.info["gps_minus_log_clock_s"] == pytest.approx(-90, abs=2)


def test_muret_either_file_gives_the_same_flight(muret9):
    via_log = io.read(real_log(MURET + ".log"), aircraft=9)
    assert same_flight(via_log, muret9)
    assert via_log.meta.source_path.endswith("test.log")
    assert muret9.meta.source_path.endswith("test.data")


def test_unknown_aircraft_lists_the_ids():
    with pytest.raises(LogError, match=r"no aircraft 7.*4 \(15383 lines\), 9 \(4697 lines\)"):
        io.read(real_log(MURET + ".log"), aircraft=7)


# ---------------------------------------------------------------- 2009, broken XML
@pytest.fixture(scope="module")
def lyr():
    return io.read(real_log(LYR + ".log"))


def test_lyr_log_is_repaired_and_its_protocol_used(lyr):
    raw = real_log(LYR + ".log").read_bytes()
    assert b"&& 20 >" in raw  # really broken
    m = lyr.meta
    assert any("not valid XML" in w and "'&'" in w for w in m.warnings)
    assert m.info["definitions"] == "protocol section of 09_05_13__14_38_13.log"
    assert m.info["aircraft_id"] == 61
    assert m.info["aircraft_name"] == "HITLUSB"
    assert m.info["airframe"] == "USB serial test"
    assert m.utc_epoch == pytest.approx(1242218293.02)
    assert m.parameters["AUTO1_MAX_ROLL"] == 0.85
    assert m.skipped_records == 0


def test_lyr_counts_and_values(lyr):
    data = real_log(LYR + ".data")
    counts = Counter(p[2] for p in lines_of(data))
    assert lyr.meta.info["message_counts"] == dict(counts)
    assert len(lyr["attitude"]) == counts["ATTITUDE"] == 98
    assert len(lyr["wind_onboard"]) == counts["WIND_INFO_RET"] == 4
    assert len(lyr["actuators"]) == counts["ACTUATORS"] == 10
    assert len(lyr["battery"]) == counts["BAT"] == 45
    # "15.950 61 ATTITUDE -3.098142 0. 1.191078": float rad, order phi, psi, theta
    att = lyr["attitude"]
    i = row_at(att, 15.95)
    assert (att["roll"][i], att["yaw"][i], att["pitch"][i]) == (-3.098142, 0.0, 1.191078)
    # "16.051 61 BAT 0 35 0 1 17 0 0": uint8 voltage, unit 1e-1V
    assert lyr["battery"]["voltage"][row_at(lyr["battery"], 16.051)] == pytest.approx(3.5)
    act = lyr["actuators"]
    i = row_at(act, 19.133)  # "1550,0,1781,0,0,0,1622"
    assert [act[f"act_{k}"][i] for k in range(1, 8)] == [1550, 0, 1781, 0, 0, 0, 1622]
    assert act.units["act_1"] == "driver units"
    # the 2009 WIND_INFO_RET is east, north, airspeed (no up): no wind_d
    assert "wind_d" not in lyr["wind_onboard"]


def test_lyr_aircraft_61_is_a_bench_test_at_the_muret_reference(lyr):
    # Aircraft 61 (HITLUSB) sent no GPS message; its navigation reference is the Muret
    # default of the "Basic" flight plan, not Longyearbyen (78.2N) where the others flew.
    assert "gps" not in lyr
    ref = lyr.meta.info["navigation_ref"]
    assert ref["lat"] == pytest.approx(43.4622, abs=1e-3)
    assert ref["lon"] == pytest.approx(1.2729, abs=1e-3)
    fp = lyr.meta.info["flight_plan"]
    assert fp["name"] == "Basic" and fp["lat0"] == pytest.approx(ref["lat"], abs=1e-3)


def test_lyr_either_file_gives_the_same_flight(lyr):
    assert same_flight(io.read(real_log(LYR + ".data")), lyr)


# ---------------------------------------------------------------- 2020, .data alone
@pytest.fixture(scope="module")
def delft():
    return io.read(real_log(DELFT))


def test_delft_uses_bundled_definitions_and_reports_mismatches(delft):
    data = real_log(DELFT)
    m = delft.meta
    assert m.info["definitions"] == paparazzi.BUNDLED_LABEL
    assert any("no .log next to" in w for w in m.warnings)
    counts = Counter(p[2] for p in lines_of(data))
    nfields = {p[2]: len(p) - 3 for p in lines_of(data)}
    mm = m.info["field_count_mismatch"]
    assert set(mm) == {"ENERGY"}
    assert mm["ENERGY"] == {"definition": 7, "log": nfields["ENERGY"], "lines": counts["ENERGY"]}
    # the 2020 IMU_* lines predate the leading id field of today's messages.xml
    fitted = m.info["id_field_fitted"]
    assert set(fitted) == {"IMU_ACCEL", "IMU_GYRO", "IMU_MAG"}
    assert fitted["IMU_GYRO"] == {"definition": 4, "log": 3, "lines": counts["IMU_GYRO"]}
    for name in [*mm, *fitted]:
        assert any(w.startswith(f"{name}: the definitions have") for w in m.warnings)
    assert any("IMU_GYRO: " in w and "without the definitions' leading id" in w for w in m.warnings)
    assert m.skipped_records == counts["ENERGY"] == 193
    assert "battery" not in delft
    assert m.info["firmware"] == "v5.15_devel-232-gea25c49d7-dirty"


def test_delft_imu_read_without_the_id_field(delft):
    data = real_log(DELFT)
    imu, mag = delft["imu"], delft["mag"]
    gyro = lines_of(data, msg="IMU_GYRO")
    assert len(imu) == distinct_times(gyro) == 354
    # "3.490 185 IMU_GYRO -0.005127 0.001221 -0.003662": float rad/s, no id
    i = row_at(imu, 3.49)
    assert (imu["gyro_x"][i], imu["gyro_y"][i], imu["gyro_z"][i]) == (
        -0.005127,
        0.001221,
        -0.003662,
    )
    assert imu.attrs["instance"] == 0 and imu.attrs["source"] == "IMU_GYRO+IMU_ACCEL"
    # accel interpolated onto the gyro times from the IMU_ACCEL lines around it
    acc = [(float(p[0]), float(p[3])) for p in lines_of(data, msg="IMU_ACCEL")]
    ta, ax = np.array(acc).T
    j = np.searchsorted(ta, 4.082)
    assert imu["accel_x"][row_at(imu, 4.082)] == pytest.approx(np.interp(4.082, ta, ax))
    assert ta[j - 1] < 4.082 < ta[j]
    assert len(mag) == len(lines_of(data, msg="IMU_MAG")) == 163
    # 354 gyro messages in 223 s of telemetry: said to be too slow for a filter
    assert imu.rate() == pytest.approx(353 / (imu.t[-1] - imu.t[0]))
    assert any(
        w.startswith("imu: IMU_GYRO+IMU_ACCEL at 1.6 Hz, too slow") for w in delft.meta.warnings
    )


def test_progress_is_reported():
    seen = []
    io.read(real_log(DELFT), progress=seen.append)
    assert len(seen) > 3 and seen[-1] == 1.0
    assert all(0 <= a <= b <= 1 for a, b in zip(seen, seen[1:], strict=False))


def test_delft_counts(delft):
    data = real_log(DELFT)
    assert len(delft["gps"]) == len(lines_of(data, msg="GPS")) == 849
    att = lines_of(data, msg="ATTITUDE")
    assert len(delft["attitude"]) == distinct_times(att) == 2014  # 108 share a time stamp
    assert delft.meta.info["time_dropped"]["attitude"] == 108
    assert any("share a time stamp" in w and "attitude 108" in w for w in delft.meta.warnings)
    assert len(delft["estimator"]) == len(lines_of(data, msg="ESTIMATOR"))
    assert len(delft["wind_onboard"]) == len(lines_of(data, msg="WIND_INFO_RET")) == 21


def test_delft_gps_is_in_the_netherlands_with_mm_altitude(delft):
    gps = delft["gps"]
    # "132.045 185 GPS 3 59416938 576079746 697 346873 1998 -1799 2109 217320250 31 0"
    i = row_at(gps, 132.045)
    lat, lon = geometry.utm_to_geodetic(594169.38, 5760797.46, 31)
    assert gps["lat"][i] == pytest.approx(lat, abs=1e-9)
    assert gps["lon"][i] == pytest.approx(lon, abs=1e-9)
    assert 51.9 < gps["lat"][i] < 52.1 and 4.3 < gps["lon"][i] < 4.5  # Delft
    assert gps["alt"][i] == pytest.approx(346.873)
    c = math.radians(69.7)
    assert gps["vel_e"][i] == pytest.approx(19.98 * math.sin(c))
    assert gps["vel_n"][i] == pytest.approx(19.98 * math.cos(c))
    assert gps["vel_d"][i] == pytest.approx(17.99)
    assert (gps["gps_week"][i], gps["gps_tow"][i]) == (2109, pytest.approx(217320.25))
    assert np.nanmax(gps["ground_speed"]) == pytest.approx(19.98)
    # GPS_SOL is held onto the GPS rows
    assert "num_sats" in gps and np.nanmax(gps["num_sats"]) > 0


def test_delft_utc_from_gps_and_the_file_date_disagreement(delft):
    m = delft.meta
    expect = geometry.gps_to_unix(2109, 217320.25) - 132.045
    assert m.utc_epoch == pytest.approx(expect, abs=0.5)
    assert m.info["utc_epoch_source"] == "GPS week and time of week"
    # the receiver says week 2109 (2020-06-09); the file name says 2020-06-02
    assert any("file name's date" in w and "6.92 days" in w for w in m.warnings)


def test_delft_airspeed_sensor_absent_and_air_data_pressure(delft):
    assert "airspeed" not in delft
    assert any("AIR_DATA: no valid non-zero value" in w for w in delft.meta.warnings)
    baro = delft["baro"]
    # "3.543 185 AIR_DATA 101716. 0. 30.65 0. 0. -1. -1.": qnh 0 -> no altitude
    i = row_at(baro, 3.543)
    assert baro["pressure"][i] == 101716.0 and baro["temperature"][i] == pytest.approx(30.65)
    assert "alt" not in baro


# ---------------------------------------------------------------- synthetic messages
def test_wind_info_ret_sign(tmp_path):
    p = write_data(
        tmp_path / "w.data",
        ["1.000 5 WIND_INFO_RET 0 3.0 -4.0 0.5 15.0", "2.000 5 WIND_INFO_RET 0 3.0 -4.0 0.5 15.0"],
    )
    w = read_data(p)["wind_onboard"]
    assert (w["wind_n"][0], w["wind_e"][0], w["wind_d"][0]) == (-4.0, 3.0, -0.5)
    # blowing to the south-east (n < 0, e > 0): it comes from the north-west
    assert math.degrees(geometry.direction_from(w["wind_n"][0], w["wind_e"][0])) == pytest.approx(
        323.13, abs=0.01
    )


def test_scaled_imu_interpolation_and_instances(tmp_path):
    lines = []
    for k in range(10):
        t = 1.0 + 0.1 * k
        lines.append(f"{t:.3f} 7 IMU_GYRO_SCALED 1 {4096 * k} {-4096} 2048")
        lines.append(f"{t + 0.05:.3f} 7 IMU_ACCEL_SCALED 1 {1024 * k} 0 -10045")
        lines.append(f"{t:.3f} 7 IMU_GYRO_SCALED 2 0 0 {4096}")
        lines.append(f"{t + 0.05:.3f} 7 IMU_MAG_SCALED 1 2048 0 -1024")
    lines.append("2.000 7 IMU_GYRO_SCALED 1 0 0 0")  # instance 1 has more rows: primary
    f = read_data(write_data(tmp_path / "imu.data", lines))
    imu = f["imu"]
    assert imu.attrs["instance"] == 1 and imu.attrs["primary"] is True
    assert imu.attrs["source"] == "IMU_GYRO_SCALED+IMU_ACCEL_SCALED"
    assert "interpolated" in imu.attrs["accel_interpolated"]
    assert imu["gyro_x"][3] == pytest.approx(3.0) and imu["gyro_y"][3] == -1.0
    assert imu["gyro_z"][0] == 0.5
    # accel at 1.35, 1.45 ...: interpolated onto gyro 1.4 -> midway between k=3 and k=4
    assert imu["accel_x"][4] == pytest.approx(3.5)
    assert np.isnan(imu["accel_x"][0])  # before the first accel sample: no extrapolation
    assert imu["accel_z"][5] == pytest.approx(-10045 / 1024)
    imu2 = f["imu_2"]
    assert imu2.attrs == {"instance": 2, "primary": False, "source": "IMU_GYRO_SCALED"}
    assert "accel_x" not in imu2 and imu2["gyro_z"][0] == 1.0  # no accel of instance 2
    mag = f["mag"]
    assert mag["mag_x"][0] == 1.0 and mag["mag_z"][0] == -0.5 and mag.units["mag_x"] == "1"


SD_PROTOCOL = """<protocol><msg_class name="telemetry">
<message name="IMU_GYRO_SCALED" id="1"><field name="gp" type="int32"/>
<field name="gq" type="int32"/><field name="gr" type="int32"/></message>
<message name="IMU_ACCEL_SCALED" id="2"><field name="ax" type="int32"/>
<field name="ay" type="int32"/><field name="az" type="int32"/></message>
</msg_class></protocol>"""


def test_extra_leading_id_field_is_matched(tmp_path):
    """An SD-card .data whose IMU lines carry a sensor id its .log's protocol lacks."""
    (tmp_path / "15_01_01__10_00_00_SD.log").write_text(
        '<configuration time_of_day="1420106400" data_file="15_01_01__10_00_00_SD.data">'
        + SD_PROTOCOL
        + "</configuration>"
    )
    lines = []
    for k in range(10):
        t = 1.0 + 0.1 * k
        lines.append(f"{t:.3f} 3 IMU_GYRO_SCALED 2 {4096 * k} -4096 2048")
        lines.append(f"{t:.3f} 3 IMU_ACCEL_SCALED 2 {1024 * k} 512 -10045")
    f = read_data(write_data(tmp_path / "15_01_01__10_00_00_SD.data", lines))
    assert f.meta.info["definitions"] == "protocol section of 15_01_01__10_00_00_SD.log"
    imu = f["imu"]
    assert len(imu) == 10 and imu.attrs["instance"] == 2
    assert list(imu["gyro_x"]) == [float(k) for k in range(10)]  # 4096 k / 2^12 rad/s
    assert list(imu["gyro_y"]) == [-1.0] * 10 and list(imu["gyro_z"]) == [0.5] * 10
    assert list(imu["accel_x"]) == [float(k) for k in range(10)]
    assert imu["accel_y"][0] == 0.5 and imu["accel_z"][0] == pytest.approx(-10045 / 1024)
    fitted = f.meta.info["id_field_fitted"]
    assert fitted["IMU_GYRO_SCALED"] == {"definition": 3, "log": 4, "lines": 10}
    w = [x for x in f.meta.warnings if x.startswith("IMU_ACCEL_SCALED: ")]
    assert len(w) == 1 and "3 fields" in w[0] and "have 4" in w[0] and "sensor id" in w[0]
    assert "field_count_mismatch" not in f.meta.info and f.meta.skipped_records == 0


def test_extra_leading_value_that_is_no_id_is_not_guessed(tmp_path):
    (tmp_path / "x.log").write_text(
        '<configuration time_of_day="1420106400" data_file="x.data">'
        + SD_PROTOCOL
        + "</configuration>"
    )
    lines = [f"{1 + 0.1 * k:.3f} 3 IMU_GYRO_SCALED 2.5 {4096 * k} -4096 2048" for k in range(5)]
    # the accel lines fit the protocol as they are
    lines += [f"{1 + 0.1 * k:.3f} 3 IMU_ACCEL_SCALED {1024 * k} 0 -10045" for k in range(5)]
    f = read_data(write_data(tmp_path / "x.data", lines))
    assert "gyro_x" not in f["imu"] and list(f["imu"]["accel_x"]) == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert "id_field_fitted" not in f.meta.info
    assert f.meta.info["field_count_mismatch"]["IMU_GYRO_SCALED"]["log"] == 4


def test_vehicle_type_without_the_log_is_a_guess_and_says_so(tmp_path):
    att = [f"{1 + 0.1 * k:.3f} 3 ATTITUDE 0.1 0.2 0.3" for k in range(5)]
    f = read_data(write_data(tmp_path / "a.data", att))
    assert f.meta.vehicle_type == "fixedwing"
    w = [x for x in f.meta.warnings if "is a guess" in x]
    assert w == [
        "vehicle type 'fixedwing' is a guess from the message names (no ROTORCRAFT_* message; "
        "no .log to read the airframe from); the filters picked by default depend on it"
    ]
    fp = [f"{1 + 0.1 * k:.3f} 3 ROTORCRAFT_FP 0 0 0 0 0 0 4096 0 0 0 0 0 0 0 5" for k in range(5)]
    g = read_data(write_data(tmp_path / "b.data", fp))
    assert g.meta.vehicle_type == "multirotor"
    assert (
        g.meta.info["vehicle_type_source"]
        == "guessed from the message names (ROTORCRAFT_FP messages)"
    )
    assert any(x.startswith("vehicle type 'multirotor' is a guess") for x in g.meta.warnings)
    # an airframe naming its firmware in the .log: no guess
    (tmp_path / "a.log").write_text(
        '<configuration time_of_day="1420106400" data_file="a.data">'
        '<aircraft ac_id="3" name="q"><airframe name="quad"><firmware name="rotorcraft"/>'
        '</airframe></aircraft><protocol><msg_class name="telemetry">'
        '<message name="ATTITUDE" id="6"><field name="phi" type="float"/>'
        '<field name="psi" type="float"/><field name="theta" type="float"/></message>'
        "</msg_class></protocol></configuration>"
    )
    h = read_data(tmp_path / "a.data")
    assert h.meta.vehicle_type == "multirotor"
    assert h.meta.info["vehicle_type_source"] == "airframe firmware 'rotorcraft' in a.log"
    assert not any("is a guess" in x for x in h.meta.warnings)


def test_gps_int_ecef_and_rotorcraft(tmp_path):
    lat0, lon0, h0 = 52.0, 4.4, 40.0
    x, y, z = geometry.geodetic_to_ecef(lat0, lon0, h0)
    # 2 m/s north, 1 m/s east, 0.5 m/s down, as ECEF
    r = geometry.ecef_to_ned_matrix(lat0, lon0)
    v = r.T @ np.array([2.0, 1.0, 0.5])
    lines = []
    for k in range(3):
        t = 10.0 + k
        lines.append(
            f"{t:.3f} 3 GPS_INT {x * 100:.0f} {y * 100:.0f} {z * 100:.0f} 520000000 44000000 "
            f"40000 0 {v[0] * 100:.0f} {v[1] * 100:.0f} {v[2] * 100:.0f} 150 40 {1000 * k} "
            "120 9 3 1"
        )
        lines.append(f"{t:.3f} 3 ROTORCRAFT_FP 0 0 0 0 0 0 {4096} {-2048} {8192} 0 0 0 0 0 5")
    f = read_data(write_data(tmp_path / "gpsint.data", lines))
    assert f.meta.vehicle_type == "multirotor"
    gps = f["gps"]
    assert gps.attrs["source"] == "GPS_INT"
    assert gps["lat"][0] == pytest.approx(lat0, abs=1e-6)
    assert gps["lon"][0] == pytest.approx(lon0, abs=1e-6)
    assert gps["alt"][0] == 0.0  # hmsl, mm
    assert gps["vel_n"][0] == pytest.approx(2.0, abs=0.01)
    assert gps["vel_e"][0] == pytest.approx(1.0, abs=0.01)
    assert gps["vel_d"][0] == pytest.approx(0.5, abs=0.01)
    assert (gps["num_sats"][0], gps["p_acc"][0], gps["s_acc"][0]) == (9, 1.5, 0.4)
    att = f["attitude"]
    assert att.attrs["source"] == "ROTORCRAFT_FP"
    assert (att["roll"][0], att["pitch"][0], att["yaw"][0]) == (1.0, -0.5, 2.0)


def test_float_imu_energy_air_data(tmp_path):
    lines = [
        "1.000 9 IMU_GYRO 0 0.1 0.2 0.3",
        "1.010 9 IMU_ACCEL 0 0.5 -0.1 -9.8",
        "1.100 9 IMU_GYRO 0 0.1 0.2 0.3",
        "1.110 9 IMU_ACCEL 0 0.7 -0.1 -9.8",
        "1.000 9 ENERGY 50 11.1 3.5 38.8 38.0 0.1 1.2",
        "1.000 9 AIR_DATA 95000. 120. 12.5 1013.25 540. 14.0 14.2",
        "1.500 9 AIR_DATA 95000. 121. 12.5 1013.25 540. 14.1 14.3",
        "1.000 9 AOA 123 0.05",
    ]
    f = read_data(write_data(tmp_path / "f.data", lines))
    imu = f["imu"]
    assert imu["gyro_z"][0] == 0.3 and imu["accel_x"][1] == pytest.approx(0.68)
    b = f["battery"]
    assert (b["voltage"][0], b["current"][0]) == (11.1, 3.5)
    a = f["airspeed"]
    assert (a["airspeed"][0], a["airspeed_true"][0], a["diff_pressure"][0]) == (14.0, 14.2, 120.0)
    baro = f["baro"]
    assert (baro["pressure"][0], baro["alt"][0], baro["temperature"][0]) == (95000.0, 540.0, 12.5)
    assert f["air_angles"]["alpha"][0] == 0.05


# ---------------------------------------------------------------- bad input
def test_malformed_lines_are_skipped_and_counted(tmp_path):
    good = [f"{1 + 0.1 * k:.3f} 5 ATTITUDE 0.1 0.2 0.3" for k in range(20)]
    bad = [
        "3.100 5 ATTITUDE 0.1 0.2",  # too few fields
        "3.200 5 ATTITUDE 0.1 abc 0.3",  # non-numeric
        "3.3x0 5 ATTITUDE 0.1 0.2 0.3",  # non-numeric time
        "3.400 5",  # no message name
        "3.500 5 ATTITUDE 0.1  0.2 0.3",  # a double space is still three numbers
    ]
    f = read_data(write_data(tmp_path / "bad.data", good + bad))
    assert len(f["attitude"]) == 21
    assert f.meta.skipped_records == 4
    assert any(w.startswith("skipped 4 malformed lines") for w in f.meta.warnings)


def test_missing_log_next_to_data_and_missing_data_next_to_log(tmp_path):
    shutil.copy(real_log(MURET + ".log"), tmp_path / "test.log")
    with pytest.raises(LogError, match="data file 'test.data' is not next to it"):
        io.read(tmp_path / "test.log")


def test_broken_log_next_to_data_falls_back_to_bundled(tmp_path):
    src = real_log(MURET + ".data").read_text().splitlines()[:400]
    write_data(tmp_path / "x.data", src)
    (tmp_path / "x.log").write_text('<configuration time_of_day="1"><conf><aircraft ')
    f = io.read(tmp_path / "x.data")
    assert f.meta.info["definitions"] == paparazzi.BUNDLED_LABEL
    assert any("x.log is not valid XML" in w and "bundled" in w for w in f.meta.warnings)
    # the 2005 GPS has 9 fields, today's 11: reported, not guessed
    assert f.meta.info["field_count_mismatch"]["GPS"]["definition"] == 11
    with pytest.raises(LogError, match="not valid XML.*read the .data file directly"):
        io.read(tmp_path / "x.log")


def test_partner_found_through_data_file_attribute(tmp_path):
    shutil.copy(real_log(LYR + ".log"), tmp_path / "session.log")
    shutil.copy(real_log(LYR + ".data"), tmp_path / "09_05_13__14_38_13.data")
    f = io.read(tmp_path / "session.log")
    assert f.meta.info["data_file"] == "09_05_13__14_38_13.data"
    g = io.read(tmp_path / "09_05_13__14_38_13.data")
    assert g.meta.info["log_file"] == "session.log" and same_flight(f, g)


ATT_PROTOCOL = (
    '<protocol><msg_class name="telemetry"><message name="ATTITUDE" id="6">'
    '<field name="phi" type="float"/><field name="psi" type="float"/>'
    '<field name="theta" type="float"/></message></msg_class></protocol>'
)


@pytest.mark.parametrize("data_file", [".", "/", "..", "logs/.", "logs/"])
def test_data_file_naming_a_folder_is_a_log_error(tmp_path, data_file):
    """Issue 17 item 10: data_file="." or "/" was a ReaderBug ("a windcli bug")."""
    from click.testing import CliRunner

    from windcli.cli import main

    write_data(tmp_path / "s.data", [f"{1 + 0.1 * k:.3f} 3 ATTITUDE 0.1 0.2 0.3" for k in range(5)])
    log = tmp_path / "s.log"
    log.write_text(f'<configuration data_file="{data_file}">{ATT_PROTOCOL}</configuration>')
    msg = f"s.log: its data_file attribute '{data_file}' is not a file name"
    with pytest.raises(LogError, match=msg):
        io.read(log)
    r = CliRunner().invoke(main, ["info", str(log)])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and msg in lines[0], r.output
    assert "windcli bug" not in r.output
    # the .data beside it is still read, with the log's protocol
    f = io.read(tmp_path / "s.data")
    assert f.meta.info["definitions"] == "protocol section of s.log"
    assert list(f["attitude"]["pitch"]) == [0.3] * 5


def test_data_file_name_too_long_is_a_log_error(tmp_path):
    log = tmp_path / "s.log"
    log.write_text(f'<configuration data_file="{"a" * 300}.data">{ATT_PROTOCOL}</configuration>')
    with pytest.raises(LogError, match="its data file 'a+' cannot be looked up"):
        io.read(log)


def test_definitions_option(tmp_path):
    # the 2005 .data read with its own protocol given explicitly, without the .log next to it
    shutil.copy(real_log(MURET + ".data"), tmp_path / "alone.data")
    f = io.read(tmp_path / "alone.data", aircraft=9, definitions=real_log(MURET + ".log"))
    assert f.meta.info["definitions"] == "definitions option: test.log"
    assert len(f["gps"]) == 584 and "field_count_mismatch" not in f.meta.info


def test_empty_and_foreign_files(tmp_path):
    (tmp_path / "e.data").write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        io.read(tmp_path / "e.data", format="paparazzi")
    (tmp_path / "s.data").write_bytes(b" \n\n  \n")
    with pytest.raises(LogError, match="empty"):
        io.read(tmp_path / "s.data", format="paparazzi")
    (tmp_path / "r.data").write_bytes(random.Random(1).randbytes(5000))
    with pytest.raises(LogError):
        io.read(tmp_path / "r.data", format="paparazzi")
    (tmp_path / "p.data").write_text("1.0 4 PONG \n2.0 4 PONG \n")
    with pytest.raises(LogError, match="no message windcli can turn into a stream"):
        io.read(tmp_path / "p.data", format="paparazzi")
    with pytest.raises(LogError, match="aircraft must be an integer"):
        io.read(real_log(LYR + ".data"), aircraft="x")


def test_detect():
    det = paparazzi.detect
    for rel in (MURET + ".log", LYR + ".log"):
        p = real_log(rel)
        assert det(p, p.read_bytes()[:65536]) == 95
    for rel in (MURET + ".data", LYR + ".data", DELFT):
        p = real_log(rel)
        assert det(p, p.read_bytes()[:65536]) == 85
    assert det(Path("x.data"), b"Time\tUTC\tGPS:alt\n1.0\t00:00:01.000\t3\n") == 0
    assert det(Path("x.log"), b'<?xml version="1.0"?>\n<configuration>\n<appSettings/>') == 40
    assert det(Path("x.bin"), random.Random(2).randbytes(4096)) == 0
    assert det(Path("x"), b"") == 0


# ---------------------------------------------------------------- corruption
def _corrupt(rng: random.Random, lines: list[bytes]) -> bytes:
    kind = rng.randrange(6)
    lines = list(lines)
    if kind == 0:  # delete lines
        for _ in range(rng.randint(1, 30)):
            del lines[rng.randrange(len(lines))]
    elif kind == 1:  # truncate lines
        for _ in range(rng.randint(1, 30)):
            i = rng.randrange(len(lines))
            lines[i] = lines[i][: rng.randrange(len(lines[i]) + 1)]
    elif kind == 2:  # duplicate lines
        for _ in range(rng.randint(1, 30)):
            i = rng.randrange(len(lines))
            lines.insert(rng.randrange(len(lines)), lines[i])
    blob = bytearray(b"\n".join(lines) + b"\n")
    if kind == 3:  # flipped characters
        for _ in range(rng.randint(1, 60)):
            i = rng.randrange(len(blob))
            blob[i] = rng.choice(b"0123456789.- ,\n\tAZ_xe+")
    elif kind == 4:  # random bytes
        for _ in range(rng.randint(1, 60)):
            blob[rng.randrange(len(blob))] = rng.randrange(256)
    elif kind == 5:  # truncated file
        blob = blob[: rng.randrange(len(blob) + 1)]
    return bytes(blob)


def _read_ok_or_logerror(path: Path, **kw) -> str:
    try:
        io.read(path, format="paparazzi", **kw)
        return "flight"
    except LogError as e:
        assert "unexpected decoding failure" not in str(e), str(e)
        return "error"


def test_corrupted_data_files(tmp_path):
    rng = random.Random(20240613)
    delft = real_log(DELFT).read_bytes().split(b"\n")[:900]
    muret = real_log(MURET + ".data").read_bytes().split(b"\n")[2000:2700]
    shutil.copy(real_log(MURET + ".log"), tmp_path / "m.log")
    outcomes = Counter()
    t0 = time.perf_counter()
    for k in range(240):
        if k % 3 == 2:  # with the 2005 .log next to it: the log's own protocol
            p = tmp_path / "m.data"
            p.write_bytes(_corrupt(rng, muret))
        else:
            p = tmp_path / "d.data"
            p.write_bytes(_corrupt(rng, delft))
        if p.stat().st_size == 0:
            continue
        outcomes[_read_ok_or_logerror(p)] += 1
    assert sum(outcomes.values()) >= 200
    assert outcomes["flight"] > 150  # most corruptions are salvaged
    assert time.perf_counter() - t0 < 30


def test_corrupted_log_files(tmp_path):
    rng = random.Random(7)
    raw = real_log(LYR + ".log").read_bytes()
    shutil.copy(real_log(LYR + ".data"), tmp_path / "c.data")
    outcomes = Counter()
    for k in range(40):
        blob = bytearray(raw[: rng.randrange(1, len(raw) + 1)])
        if k % 2:
            for _ in range(rng.randint(1, 20)):
                blob[rng.randrange(len(blob))] = rng.randrange(256)
        (tmp_path / "c.log").write_bytes(bytes(blob))
        outcomes[_read_ok_or_logerror(tmp_path / "c.log")] += 1
        # through the .data, a broken .log means the bundled definitions, never a failure
        assert _read_ok_or_logerror(tmp_path / "c.data") == "flight"
    assert outcomes["error"] > 0


# ---------------------------------------------------------------- speed
@pytest.mark.slow
def test_100_mb_data_ingests_well_under_a_minute(tmp_path):
    src = real_log(DELFT).read_text().splitlines()
    parts = [ln.split(" ", 1) for ln in src]
    p = tmp_path / "big.data"
    k = 0
    with open(p, "w") as f:
        while f.tell() < 100e6:
            f.write("\n".join(f"{float(t) + 240.0 * k:.3f} {r}" for t, r in parts) + "\n")
            k += 1
    t0 = time.perf_counter()
    fl = io.read(p)
    dt = time.perf_counter() - t0
    assert len(fl["gps"]) == 849 * k
    assert dt < 60, dt


# ---------------------------------------------------------------- hostile .log, bounded parsing
HOSTILE = r"""
import json, sys, time
from pathlib import Path
from windcli.io import paparazzi as pz

head = '<configuration time_of_day="1" data_file="x.data">'
proto = '<protocol><class name="telemetry"><message name="A"><field name="x" type="float"/>'
proto += "</message></class></protocol>"
out = {}
for mb in (1, 10):
    n = mb * 1_000_000
    shapes = {
        "protocol": head + "<protocol " * (n // 10),  # issue 17's
        "aircraft": head + proto + "<aircraft " * (n // 10),
        "configuration": "<configuration " * (n // 15) + proto,
        "attribute": head + proto + "<aircraft " + "a" * n + ">",
    }
    took, errors = 0.0, {}
    for name, text in shapes.items():
        p = Path(sys.argv[1]) / f"{name}.log"
        p.write_text(text)
        t0 = time.perf_counter()
        errors[name] = pz._read_log(p).error
        if name == "protocol":
            try:
                pz.definitions_from_file(p)
            except pz.LogError as e:
                errors["definitions"] = str(e)
        took += time.perf_counter() - t0
    out[mb] = {"s": took, "errors": errors}
print(json.dumps(out))
"""


def test_hostile_log_fallback_parsing_is_linear(tmp_path):
    """Issue 17: a .log invalid after repair was scanned by regexes that went quadratic.

    1 MB of '<protocol ' took minutes (10 MB: days), so the reads run in a subprocess with a
    generous limit, and linear time is checked as the 10 MB / 1 MB ratio (quadratic: 100).
    """
    import json
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-c", HOSTILE, str(tmp_path)],
        cwd=ROOT,  # the windcli of this tree
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    small, big = out["1"], out["10"]
    assert big["s"] < 20 * small["s"] + 1.0, (small["s"], big["s"])
    for res in (small, big):
        e = res["errors"]
        assert e["protocol"].startswith("is not valid XML, even after repair")
        assert "holds no Paparazzi message definitions" in e["definitions"]
        # the protocol section was found and read; the broken rest was scanned to the end
        assert e["aircraft"] == e["configuration"] == e["attribute"] == ""


def test_hostile_log_over_the_repair_limit_is_refused(tmp_path):
    # a protocol the fallback could read, then 16.8 MB of comments and no closing tag (linear
    # for the old code too, which read it: the test fails there rather than hanging)
    pad = "<!-- padding -->" * (paparazzi.REPAIR_LIMIT // 16 + 1)
    log = tmp_path / "big.log"
    log.write_text(
        '<configuration time_of_day="1" data_file="big.data"><protocol><class name="telemetry">'
        '<message name="ATTITUDE"><field name="phi" type="float"/><field name="psi" '
        'type="float"/><field name="theta" type="float"/></message></class></protocol>' + pad
    )
    write_data(
        tmp_path / "big.data", [f"{1 + 0.1 * k:.3f} 3 ATTITUDE 0.1 0.2 0.3" for k in range(5)]
    )
    with pytest.raises(
        LogError, match=r"big.log: is not valid XML .*too large to repair \(16.8 MB"
    ):
        io.read(log)
    with pytest.raises(LogError, match="definitions file is not valid XML .*too large to repair"):
        paparazzi.definitions_from_file(log)
    # through the .data: the bundled definitions, with the reason
    f = io.read(tmp_path / "big.data")
    assert f.meta.info["definitions"] == paparazzi.BUNDLED_LABEL
    assert any("big.log is not valid XML" in w and "too large" in w for w in f.meta.warnings)
    assert list(f["attitude"]["roll"]) == [0.1] * 5


def test_a_corrupted_time_of_day_falls_back_to_the_gps_time(tmp_path):
    """Issue 17 item 2: time_of_day="1e12" left the flight without any UTC time, although its
    GPS messages give week and time of week."""
    import re

    samples = ROOT / "sample_logs"
    shutil.copy(samples / "fixedwing_survey.data", tmp_path)
    text = (samples / "fixedwing_survey.log").read_text()
    (tmp_path / "fixedwing_survey.log").write_text(
        re.sub(r'time_of_day="[^"]*"', 'time_of_day="1e12"', text)
    )
    good = io.read(samples / "fixedwing_survey.data").meta.utc_epoch
    f = io.read(tmp_path / "fixedwing_survey.data")
    assert f.meta.utc_epoch == pytest.approx(good, abs=1.0)
    assert f.meta.info["utc_epoch_source"] == "GPS week and time of week"
    assert any("time_of_day" in w and "not between 1980 and 2100" in w for w in f.meta.warnings)


# ---------------------------------------------------------------- streaming the .data (issue 17)
SURVEY = ROOT / "sample_logs" / "fixedwing_survey.data"


def damaged_data(tmp_path: Path) -> tuple[Path, dict]:
    """The survey's first 4000 lines, damaged; what a line-by-line reading makes of them.

    The expected gyro and counts are worked out here, one line at a time (a line counts iff
    its time and each of its 4 values are numbers), not by the reader's code.
    """
    src = SURVEY.read_bytes().split(b"\n")[:4000]
    out: list[bytes] = []
    gyro: list[tuple[float, float]] = []
    names: Counter = Counter()
    bad = 0
    for i, line in enumerate(src):
        if i % 97 == 5:
            out.append(b"garbage\n")  # no aircraft, no name
            bad += 1
        if i % 89 == 7:
            out.append(b"1.0 1\n")
            bad += 1
        if b" IMU_GYRO_SCALED " in line:
            if i % 61 == 3:
                line = line[: line.rindex(b" ")] + b" x"  # a value that is no number
            elif i % 67 == 9:
                line = line.replace(b"D 0 ", b"D 0  ")  # a double space: still 4 values
        out.append(line + (b"\r\n" if i % 5 == 0 else b"\n"))
        parts = line.split(b" ", 3)
        names[parts[2].decode()] += 1
        if parts[2] == b"IMU_GYRO_SCALED":
            try:
                t, v = float(parts[0]), [float(x) for x in parts[3].split()]
            except ValueError:
                bad += 1
                continue
            assert len(v) == 4
            gyro.append((t, v[1] * 2.0**-12))  # gp, in units of 2^-12 rad/s
    p = tmp_path / "damaged.data"
    p.write_bytes(b"".join(out))
    return p, {"gyro": np.array(gyro), "names": dict(names), "bad": bad}


@pytest.mark.parametrize("chunk", [100, 4096, 1 << 18])
def test_damaged_data_reads_the_same_in_any_chunks(tmp_path, monkeypatch, chunk):
    """The .data is read a chunk at a time (memory bounded); whatever lines the chunks cut,
    the garbage lines and unreadable values are skipped and counted as a line-by-line
    reading says, CRLF endings and a double space cost nothing, and the values are right."""
    p, ex = damaged_data(tmp_path)
    monkeypatch.setattr(paparazzi, "CHUNK_BYTES", chunk)
    f = read_data(p)
    imu = f["imu"]
    np.testing.assert_array_equal(imu.t, ex["gyro"][:, 0])
    np.testing.assert_array_equal(imu["gyro_x"], ex["gyro"][:, 1])
    assert f.meta.info["message_counts"] == dict(sorted(ex["names"].items()))
    assert f.meta.skipped_records == ex["bad"]
    assert f"skipped {ex['bad']} malformed lines" in " ".join(f.meta.warnings)


def test_chunking_changes_nothing_on_the_real_logs(monkeypatch):
    """Each real .data read in some 30 chunks is the flight read in one chunk (what the
    reader did before it streamed): every stream, count and warning."""
    for rel in (MURET + ".data", LYR + ".data", DELFT):
        p = real_log(rel)
        monkeypatch.setattr(paparazzi, "CHUNK_BYTES", 1 << 30)
        whole = io.read(p, format="paparazzi")
        monkeypatch.setattr(paparazzi, "CHUNK_BYTES", p.stat().st_size // 30 + 1)
        assert same_flight(io.read(p, format="paparazzi"), whole), rel


def test_a_blank_inside_a_field_never_shifts_values(tmp_path):
    """One line with a tab inside a field (a value too many) next to one with a blank field
    (a value short): each has 4 single-space tokens and together 8 values, which a block
    conversion of both took as two rows of 4, shifting values across lines. Both are
    skipped, as each would be alone, and whatever chunk they fall in."""
    lines = [f"{0.01 * i:.2f} 1 IMU_GYRO_SCALED 0 {i} {2 * i} {3 * i}" for i in range(40)]
    lines[20] = "0.20 1 IMU_GYRO_SCALED 0 20\t40 60 80"
    lines[21] = "0.21 1 IMU_GYRO_SCALED 0 21 \t 63"
    f = read_data(write_data(tmp_path / "tab.data", lines))
    keep = [i for i in range(40) if i not in (20, 21)]
    np.testing.assert_array_equal(f["imu"]["gyro_y"], np.array(keep) * 2 * 2.0**-12)
    assert f.meta.skipped_records == 2


def test_data_memory_is_bounded_by_three_times_the_file(tmp_path):
    """Issue 17: peak traced memory <= 3 x the size of a .data (the survey's lines repeated,
    their time shifted: 100k lines, 5.3 MB); the whole file and two bytes objects per line
    were held before (4.2 x)."""
    import tracemalloc

    src = [ln for ln in SURVEY.read_bytes().split(b"\n") if ln]
    span = float(src[-1].split(b" ", 1)[0]) + 0.05
    reps = 2
    with open(tmp_path / "long.data", "wb") as out:
        for k in range(reps):
            for ln in src:
                t, rest = ln.split(b" ", 1)
                out.write(b"%.3f %s\n" % (float(t) + k * span, rest))
    p = tmp_path / "long.data"
    size = p.stat().st_size
    read_data(SURVEY)  # imports and the bundled definitions are not the reader's memory
    tracemalloc.start()
    try:
        f = read_data(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    gyro = sum(1 for ln in src if b" IMU_GYRO_SCALED " in ln)
    assert len(f["imu"]) == reps * gyro and f.meta.skipped_records == 0
    assert peak <= 3 * size, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB file"
