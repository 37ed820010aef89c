"""Writers of the text formats and the truth file (windcli.sim.writers): every file read back
through windcli.io.read (format detection included), values equal within the format's
resolution."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from windcli import geometry, io
from windcli.atomic import atomic_write
from windcli.io import trisonica as tri_reader
from windcli.sim.base import SimResult
from windcli.sim.writers import paparazzi as pp
from windcli.sim.writers.paparazzi import geodetic_to_utm, write_paparazzi
from windcli.sim.writers.tower import write_tower
from windcli.sim.writers.trisonica import uvw_from_ned, write_trisonica
from windcli.sim.writers.truth import read_truth, write_truth

TOD = 1781517600.0  # 2026-06-15T10:00:00Z
HOME = (52.0017, 4.3736, 1.5)


# ---------------------------------------------------------------------------------- UTM
def test_utm_textbook_values():
    e, n, z = geodetic_to_utm(0.0, 3.0)
    assert int(z) == 31 and e == pytest.approx(500000.0, abs=1e-6) and n == pytest.approx(0.0)
    e, n, z = geodetic_to_utm(0.0, 0.0, zone=31)
    assert e == pytest.approx(166021.4431, abs=1e-3) and n == pytest.approx(0.0, abs=1e-6)
    # zones by longitude, 180 E wraps to zone 1
    assert pp.utm_zone([-180.0, -177.01, 4.37, 151.2, 179.99, 180.0]).tolist() == [
        1,
        1,
        31,
        56,
        60,
        1,
    ]


def test_utm_round_trip_below_a_millimetre():
    lat, dlon = np.meshgrid(np.linspace(-80, 84, 83), np.linspace(-3.5, 3.5, 29))
    for zone in (1, 31, 56):
        lon = (zone - 1) * 6 - 180 + 3 + dlon
        e, n, z = geodetic_to_utm(lat, lon, zone=zone)
        assert (z == zone).all()
        la, lo = geometry.utm_to_geodetic(e, n, zone)
        dn = np.radians(la - lat) * geometry.WGS84_A
        de = np.radians(lo - lon) * geometry.WGS84_A * np.cos(np.radians(lat))
        assert np.max(np.hypot(dn, de)) < 1e-3
    # southern northings carry no false northing (negative), as Paparazzi writes them
    _, n, _ = geodetic_to_utm(-33.9, 151.2)
    assert n < 0


# ---------------------------------------------------------------------------------- Paparazzi
def _pprz_streams(rng, duration=20.0, home=HOME):
    ti = np.arange(0.0, duration, 1 / 200)
    n = len(ti)
    tg = np.arange(0.0, duration, 0.25)
    m = len(tg)
    lat, lon, alt = geometry.ned_to_geodetic(
        300 * np.sin(tg / 10), 200 * np.cos(tg / 10), -60 - tg, *home
    )
    s = slice(None, None, 10)  # 20 Hz streams
    return {
        "imu": {
            "t": ti,
            **{f"gyro_{a}": rng.normal(0, 0.5, n) for a in "xyz"},
            **{f"accel_{a}": rng.normal(0, 5, n) for a in "xyz"},
        },
        "mag": {"t": ti[::4], **{f"mag_{a}": rng.normal(0, 0.5, n // 4) for a in "xyz"}},
        "gps": {
            "t": tg,
            "lat": lat,
            "lon": lon,
            "alt": alt,
            "vel_n": rng.normal(0, 12, m),
            "vel_e": rng.normal(0, 12, m),
            "vel_d": rng.normal(0, 2, m),
        },
        "attitude": {
            "t": ti[s],
            "roll": rng.uniform(-1, 1, n // 10),
            "pitch": rng.uniform(-0.5, 0.5, n // 10),
            "yaw": rng.uniform(-3, 3, n // 10),
        },
        "airspeed": {"t": ti[s], "airspeed": rng.uniform(12, 18, n // 10)},
        "baro": {
            "t": ti[s],
            "pressure": rng.uniform(100000, 101000, n // 10),
            "alt": rng.uniform(40, 80, n // 10),
            "temperature": rng.uniform(14, 16, n // 10),
        },
        "air_angles": {
            "t": ti[::2],
            "alpha": rng.normal(0, 0.1, n // 2),
            "beta": rng.normal(0, 0.05, n // 2),
        },
        "battery": {
            "t": ti[s],
            "voltage": rng.uniform(11, 12.6, n // 10),
            "current": rng.uniform(5, 10, n // 10),
        },
        "wind_onboard": {
            "t": ti[::40],
            "wind_n": rng.normal(-3, 1, n // 40),
            "wind_e": rng.normal(-2, 1, n // 40),
            "wind_d": rng.normal(0, 0.2, n // 40),
        },
    }


def _close(a, b, tol):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    err = np.max(np.abs(a - b))
    assert err <= tol, f"error {err} > {tol}"


@pytest.fixture(scope="module")
def pprz(tmp_path_factory):
    rng = np.random.default_rng(3)
    streams = _pprz_streams(rng)
    d = tmp_path_factory.mktemp("pprz")
    lp, dp = write_paparazzi(
        d / "flight",
        streams,
        ac_id=7,
        time_of_day=TOD,
        airframe="TestFrame",
        params={"NOMINAL_AIRSPEED": 15.0},
        origin={"lat": HOME[0], "lon": HOME[1], "alt": HOME[2]},
    )
    return streams, lp, dp


def test_paparazzi_pair_files_and_protocol(pprz):
    streams, lp, dp = pprz
    assert lp.name == "flight.log" and dp.name == "flight.data"
    assert sorted(os.listdir(lp.parent)) == ["flight.data", "flight.log"]  # no temp files left
    log = lp.read_text()
    assert log.startswith('<configuration time_of_day="1781517600.000" data_file="flight.data">')
    written = {
        "IMU_GYRO_SCALED",
        "IMU_ACCEL_SCALED",
        "IMU_MAG_SCALED",
        "GPS",
        "ATTITUDE",
        "AIR_DATA",
        "AEROPROBE",
        "ENERGY",
        "WIND_INFO_RET",
    }
    from windcli.io.paparazzi import definitions_from_file

    defs = definitions_from_file(lp)
    assert set(defs) == written  # only the messages written, with their bundled layout
    assert [f.name for f in defs["ATTITUDE"].fields] == ["phi", "psi", "theta"]
    assert "NAME=" not in log and 'name="GPS"' in log
    lines = dp.read_text().splitlines()
    t = np.array([float(x.split(" ", 1)[0]) for x in lines])
    assert np.all(np.diff(t) >= 0)
    assert {x.split()[2] for x in lines} == written
    assert all(x.split()[1] == "7" for x in lines)
    # ATTITUDE field order on the line: phi psi theta
    first = next(x for x in lines if " ATTITUDE " in x).split()
    a = streams["attitude"]
    assert [float(v) for v in first[3:]] == pytest.approx(
        [a["roll"][0], a["yaw"][0], a["pitch"][0]], abs=1e-6
    )


@pytest.mark.parametrize("which", ["log", "data"])
def test_paparazzi_round_trip(pprz, which):
    streams, lp, dp = pprz
    f = io.read(lp if which == "log" else dp)
    assert f.meta.format == "paparazzi"
    assert f.meta.warnings == []
    assert f.meta.info["definitions"] == "protocol section of flight.log"
    assert f.meta.utc_epoch == TOD and f.meta.info["gps_minus_log_clock_s"] == 0.0
    assert f.meta.info["aircraft_id"] == 7 and f.meta.info["airframe"] == "TestFrame"
    assert f.meta.parameters == {"NOMINAL_AIRSPEED": 15.0}
    assert f.meta.info["flight_plan"]["lat0"] == HOME[0]
    # IMU: integers of 2^-12 rad/s and 2^-10 m/s^2, rounded (half a step)
    imu, si = f["imu"], streams["imu"]
    _close(imu.t, si["t"], 1e-9)
    for a in "xyz":
        _close(imu[f"gyro_{a}"], si[f"gyro_{a}"], 0.5 * 2**-12 + 1e-12)
        _close(imu[f"accel_{a}"], si[f"accel_{a}"], 0.5 * 2**-10 + 1e-12)
        _close(f["mag"][f"mag_{a}"], streams["mag"][f"mag_{a}"], 0.5 * 2**-11 + 1e-12)
    # GPS: UTM cm, alt mm, speed cm/s, course decideg, climb cm/s
    g, sg = f["gps"], streams["gps"]
    _close(g.t, sg["t"], 1e-9)
    pn, pe, _ = geometry.geodetic_to_ned(g["lat"], g["lon"], sg["alt"], *HOME)
    tn, te, _ = geometry.geodetic_to_ned(sg["lat"], sg["lon"], sg["alt"], *HOME)
    assert np.max(np.hypot(pn - tn, pe - te)) < 0.5 * math.sqrt(2) * 0.01 * 1.001
    _close(g["alt"], sg["alt"], 0.0005 + 1e-9)
    speed = np.hypot(sg["vel_n"], sg["vel_e"])
    tol = 0.005 * math.sqrt(2) + speed.max() * math.radians(0.05) + 1e-9
    _close(g["vel_n"], sg["vel_n"], tol)
    _close(g["vel_e"], sg["vel_e"], tol)
    _close(g["vel_d"], sg["vel_d"], 0.005 + 1e-9)
    _close(g["ground_speed"], speed, 0.005 + 1e-9)
    assert np.all(g["fix"] == 3)
    # floats: 6 decimals of the float32 value
    att, sa = f["attitude"], streams["attitude"]
    for k in ("roll", "pitch", "yaw"):
        _close(att[k], sa[k], 1e-6)
    air, sair = f["airspeed"], streams["airspeed"]
    _close(air["airspeed"], sair["airspeed"], 1e-5)
    _close(air["diff_pressure"], 0.5 * pp.RHO0 * sair["airspeed"] ** 2, 1e-4)
    b, sb = f["baro"], streams["baro"]
    _close(b["pressure"], sb["pressure"], 0.01)  # float32 at 1e5 Pa: 0.008 Pa steps
    _close(b["alt"], sb["alt"], 1e-5)
    _close(b["temperature"], sb["temperature"], 1e-5)
    # sideslip goes through AEROPROBE (centideg) with alpha, the reader's only beta source
    aa, saa = f["air_angles"], streams["air_angles"]
    assert aa.attrs["source"] == "AEROPROBE"
    _close(aa["alpha"], saa["alpha"], math.radians(0.005) + 1e-9)
    _close(aa["beta"], saa["beta"], math.radians(0.005) + 1e-9)
    bat, sbat = f["battery"], streams["battery"]
    _close(bat["voltage"], sbat["voltage"], 1e-5)
    _close(bat["current"], sbat["current"], 1e-5)
    w, sw = f["wind_onboard"], streams["wind_onboard"]
    for k in ("wind_n", "wind_e", "wind_d"):
        _close(w[k], sw[k], 1e-6)


def test_paparazzi_aoa_quaternion_southern_hemisphere(tmp_path):
    rng = np.random.default_rng(5)
    home = (-33.9, 151.2, 20.0)
    t = np.arange(0.0, 5.0, 0.1)
    n = len(t)
    lat, lon, alt = geometry.ned_to_geodetic(
        rng.normal(0, 50, n), rng.normal(0, 50, n), np.full(n, -30.0), *home
    )
    r, p, y = rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-3, 3, n)
    q = geometry.euler_to_quat(r, p, y)
    alpha = rng.normal(0, 0.1, n)
    streams = {
        "gps": {"t": t, "lat": lat, "lon": lon, "alt": alt},
        "attitude": {"t": t, **{f"q{c}": q[:, i] for i, c in enumerate("wxyz")}},
        "air_angles": {"t": t, "alpha": alpha},
        "baro": {"t": t, "pressure": np.full(n, 101000.0)},
    }
    lp, _ = write_paparazzi(tmp_path / "south.log", streams, time_of_day=TOD)
    f = io.read(lp)
    g = f["gps"]
    pn, pe, _ = geometry.geodetic_to_ned(g["lat"], g["lon"], alt, *home)
    tn, te, _ = geometry.geodetic_to_ned(lat, lon, alt, *home)
    assert np.max(np.hypot(pn - tn, pe - te)) < 0.0071
    _close(f["attitude"]["yaw"], y, 1e-6)
    _close(f["attitude"]["roll"], r, 1e-6)
    aa = f["air_angles"]
    assert aa.attrs["source"] == "AOA" and "beta" not in aa
    _close(aa["alpha"], alpha, 1e-6)
    assert "airspeed" not in f  # no airspeed stream: AIR_DATA's airspeed is "none" (-1)
    _close(f["baro"]["pressure"], 101000.0 * np.ones(n), 0.01)


def test_paparazzi_deterministic_and_checked(tmp_path):
    streams = _pprz_streams(np.random.default_rng(1), duration=2.0)
    write_paparazzi(tmp_path / "a", streams, time_of_day=TOD)
    write_paparazzi(tmp_path / "b", streams, time_of_day=TOD)
    assert (tmp_path / "a.data").read_bytes() == (tmp_path / "b.data").read_bytes()
    assert (tmp_path / "a.log").read_text() == (tmp_path / "b.log").read_text().replace(
        "b.data", "a.data"
    )
    bad = {"imu": {**streams["imu"], "gyro_x": np.full(len(streams["imu"]["t"]), 1e6)}}
    with pytest.raises(ValueError, match="do not fit int32"):
        write_paparazzi(tmp_path / "c", bad)
    assert not (tmp_path / "c.data").exists()
    with pytest.raises(ValueError, match="no stream"):
        write_paparazzi(tmp_path / "d", {"unknown": {"t": np.arange(3.0)}})
    # extra messages in their own units
    defs = pp._field_types("NAVIGATION_REF")
    nav = {"t": [0.5], **{k: 1 for k, _ in defs}}
    write_paparazzi(tmp_path / "e", {"gps": streams["gps"]}, messages={"NAVIGATION_REF": nav})
    assert " NAVIGATION_REF " in (tmp_path / "e.data").read_text()


# ---------------------------------------------------------------------------------- TriSonica
def _wind(rng, n):
    """Gusty wind from about 250 deg (well off the N mark axis, so D tells the settings apart)."""
    d = np.radians(250.0)
    return (
        -6 * np.cos(d) + rng.normal(0, 0.6, n),
        -6 * np.sin(d) + rng.normal(0, 0.6, n),
        rng.normal(0, 0.3, n),
    )


@pytest.mark.parametrize("orientuv", ["otsm", "std", "ati"])
@pytest.mark.parametrize("bearing", [0.0, 40.0])
def test_trisonica_orientuv_round_trip(tmp_path, orientuv, bearing):
    rng = np.random.default_rng(11)
    n = 300
    wn, we, wd = _wind(rng, n)
    utc = TOD + 2.0 + np.arange(n) * 0.2
    u, v, w = uvw_from_ned(wn, we, wd, orientuv, bearing)
    # the inverse of the reader's components, before any file
    nn, ee = tri_reader.instrument_components(u, v, orientuv)
    _close(np.stack(tri_reader.tc.rotate(nn, ee, bearing)), np.stack([wn, we]), 1e-12)
    p = write_trisonica(tmp_path / "a.txt", utc, u, v, w, 21.0, 55.0, 1012.4, orientuv=orientuv)
    for given in (orientuv, None):  # given, and inferred from the D tag
        f = io.read(p, orientuv=given, bearing=bearing)
        assert f.meta.format == "trisonica"
        assert f.meta.info["orientuv"] == orientuv
        s = f["wind_truth"]
        tol = 0.005 * math.sqrt(2) + 1e-9  # 0.01 m/s steps, rotated
        _close(s["wind_n"], wn, tol)
        _close(s["wind_e"], we, tol)
        _close(s["wind_d"], wd, 0.005 + 1e-9)
        _close(s["temperature"], np.full(n, 21.0), 0)
        _close(s["pressure"], np.full(n, 101240.0), 1e-6)
        assert f.meta.utc_epoch == pytest.approx(utc[0], abs=1e-6)
        _close(s.t, utc - utc[0], 1e-6)


def test_trisonica_line_format_errors_and_stamps(tmp_path):
    u, v, w = np.array([-1.834, 12.0, 0.3]), np.array([-5.43, 0.0, 0.1]), np.array([-0.3, 0.0, 0])
    utc = TOD + np.array([2.8, 3.0, 3.2])
    p = write_trisonica(
        tmp_path / "t.txt",
        utc,
        u,
        v,
        w,
        temperature=21.0,
        humidity=55.0,
        pressure_hpa=1012.4,
        errors=[2],
    )
    lines = p.read_text().splitlines()
    s3, s2 = math.sqrt(1.834**2 + 5.43**2 + 0.09), math.hypot(1.834, 5.43)
    # the brief's example line: otsm U -1.83 V -5.43 is a wind blowing to N 71 E, from 251
    d = 251
    assert lines[0] == (
        f"2026-06-15T10:00:02.800Z S  {s3:05.2f} S2  {s2:05.2f} D  {d:03d} DV -003 U -01.83 "
        "V -05.43 W -00.30 T  21.00 H  55.00 P  1012.40"
    )
    assert lines[2] == (
        "2026-06-15T10:00:03.200Z S -99.53 S2 -99.51 D  000 DV  000 U -99.40 V -99.41 "
        "W -99.63 T -99.44 H  55.00 P  1012.40"
    )
    f = io.read(p)
    s = f["wind_truth"]
    assert np.isnan(s["wind_n"][2]) and np.isnan(s["temperature"][2])
    assert s["humidity"][2] == 55.0
    assert f.meta.info["sentinels"] == {t: 1 for t in ("S", "S2", "T", "U", "V", "W")}
    assert f.meta.info["wind_invalidated"] == 1
    assert s["wind_n"][1] == pytest.approx(-12.0)  # otsm: +U from north -> blows south
    # many errors, epoch stamps, NaN input as an error record, comma firmware
    rng = np.random.default_rng(2)
    n = 200
    u, v, w = uvw_from_ned(*_wind(rng, n))
    u[5] = np.nan
    errs = [10, 11, 12, 150]
    utc = TOD + np.arange(n) * 0.1
    p = write_trisonica(
        tmp_path / "e.txt", utc, u, v, w, stamps="epoch", errors=errs, delimiter=","
    )
    assert p.read_text().splitlines()[0].startswith("1781517600.000 S  ")
    f = io.read(p)
    s = f["wind_truth"]
    bad = np.zeros(n, bool)
    bad[[5, *errs]] = True
    assert np.isnan(s["wind_n"][bad]).all() and np.isfinite(s["wind_n"][~bad]).all()
    assert f.meta.info["sentinels"]["U"] == 5 and f.meta.info["wind_invalidated"] == 5
    _close(s.t, utc - utc[0], 1e-6)
    assert f.meta.utc_epoch == pytest.approx(TOD)
    # no stamps: the reader needs the rate
    p = write_trisonica(tmp_path / "n.txt", None, u, v, w, stamps=None, decimals=1)
    f = io.read(p, format="trisonica", rate=10.0)
    assert f.meta.utc_epoch is None
    ok = ~bad
    _close(f["wind_truth"]["raw_u"][ok], u[ok], 0.05 + 1e-9)
    assert "U -99.4 " in p.read_text()


def test_trisonica_on_vehicle_air_relative(tmp_path):
    rng = np.random.default_rng(4)
    ax, ay, az = rng.normal(-15, 1, 50), rng.normal(0, 1, 50), rng.normal(0, 1, 50)
    u, v, w = uvw_from_ned(ax, ay, az, "std")  # instrument axes, bearing 0
    p = write_trisonica(tmp_path / "v.txt", TOD + np.arange(50) * 0.2, u, v, w, orientuv="std")
    s = io.read(p, on_vehicle=True, orientuv="std")["air_relative"]
    for a, x in (("air_x", ax), ("air_y", ay), ("air_z", az)):
        _close(s[a], x, 0.005 + 1e-9)


def test_trisonica_argument_checks(tmp_path):
    with pytest.raises(ValueError, match="orientuv"):
        uvw_from_ned(1, 1, 1, "xyz")
    with pytest.raises(ValueError, match="stamps"):
        write_trisonica(tmp_path / "x.txt", [TOD], [1], [1], [1], stamps="local")
    with pytest.raises(ValueError, match="out of range"):
        write_trisonica(tmp_path / "x.txt", [TOD], [1], [1], [1], errors=[3])
    assert not (tmp_path / "x.txt").exists()


# ---------------------------------------------------------------------------------- tower
def test_tower_multi_height_round_trip_and_selection(tmp_path):
    rng = np.random.default_rng(8)
    n = 600
    utc = TOD + np.arange(n) * 0.1
    levels = {h: _wind(rng, n) for h in (30, 45, 60)}
    levels[2.5] = (*_wind(rng, n)[:2], None)  # no vertical component at 2.5 m
    levels[45][0][7] = np.nan
    temp = {30: rng.normal(15, 0.2, n), 45: rng.normal(14.8, 0.2, n)}
    p = write_tower(tmp_path / "tower.csv", utc, levels, temperature=temp)
    head = p.read_text().splitlines()[:2]
    assert head[0] == ("time,u_2.5,v_2.5,u_30,v_30,w_30,T_30,u_45,v_45,w_45,T_45,u_60,v_60,w_60")
    assert head[1].startswith("2026-06-15T10:00:00.000Z,")
    f = io.read(p)
    assert f.meta.format == "tower"
    assert f.meta.info["levels"] == {
        "wind_truth": 2.5,
        "wind_truth_1": 30.0,
        "wind_truth_2": 45.0,
        "wind_truth_3": 60.0,
    }
    assert f.meta.utc_epoch == pytest.approx(TOD)
    assert "wind_d" not in f["wind_truth"]
    assert f.meta.info["unreadable"] == {"v_45": 1}
    for h in (30, 45, 60):
        s = io.read(p, height=h)["wind_truth"]
        assert s.attrs["height"] == h
        wn, we, wd = levels[h]
        ok = np.isfinite(wn)
        assert np.isnan(s["wind_n"][~ok]).all()
        _close(s["wind_n"][ok], wn[ok], 0.0005 + 1e-9)
        _close(s["wind_e"], we, 0.0005 + 1e-9)
        _close(s["wind_d"], wd, 0.0005 + 1e-9)
        _close(s.t, utc - utc[0], 1e-6)
        if h in temp:
            _close(s["temperature"], temp[h], 0.005 + 1e-9)
        else:
            assert "temperature" not in s
    with pytest.raises(ValueError, match="same column name"):
        write_tower(tmp_path / "x.csv", utc, {30: levels[30], 30.0000001: levels[30]})


# ---------------------------------------------------------------------------------- truth
def test_truth_parquet_units_and_read_back(tmp_path):
    t = np.arange(0.0, 2.0, 0.005)
    q = geometry.euler_to_quat(0.1 * np.sin(t), 0.05 * t, np.ones_like(t))
    truth = {
        "t": t,
        "pos_n": 3 * t,
        **{f"q{c}": q[:, i] for i, c in enumerate("wxyz")},
        "wind_e": np.full_like(t, 2.0),
        "thrust": 77.6 + t,
        "custom": t * 0,
    }
    sim = SimResult("quad-hover", {}, truth)
    p = write_truth(
        tmp_path / "out" / "truth.parquet", sim.truth_stream(), meta={"seed": 4, "utc_epoch": TOD}
    )
    assert sorted(os.listdir(p.parent)) == ["truth.parquet"]
    schema = pq.read_schema(p)
    units = {f.name: f.metadata[b"unit"].decode() for f in schema}
    assert units == {
        "t": "s",
        "pos_n": "m",
        "qw": "1",
        "qx": "1",
        "qy": "1",
        "qz": "1",
        "wind_e": "m/s",
        "thrust": "N",
        "custom": "",
    }
    assert b"windcli.flight" in schema.metadata
    df = pd.read_parquet(p)
    np.testing.assert_array_equal(df["thrust"].to_numpy(), truth["thrust"])
    s = read_truth(p)
    assert s.equals(sim.truth_stream())
    # a plain mapping takes the TRUTH_COLUMNS units; the file is replaced atomically
    p2 = write_truth(p, {"t": t, "airspeed": t + 10})
    assert read_truth(p2).units == {"t": "s", "airspeed": "m/s"}
    with pytest.raises(ValueError, match="no rows"):
        write_truth(tmp_path / "e.parquet", {"t": np.zeros(0)})


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    p = atomic_write(tmp_path / "f.txt", "old\n")
    assert p.read_text() == "old\n"

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write(p, "new\n")
    assert p.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["f.txt"]


def test_writers_are_fast_enough(tmp_path):
    """A 150 s flight (IMU 200 Hz, GPS 4 Hz, 20 Hz air data) writes in well under 2 s."""
    import time

    streams = _pprz_streams(np.random.default_rng(0), duration=150.0)
    t0 = time.perf_counter()
    write_paparazzi(tmp_path / "big", streams)
    assert time.perf_counter() - t0 < 2.0
    assert Path(tmp_path / "big.data").stat().st_size > 1_000_000
