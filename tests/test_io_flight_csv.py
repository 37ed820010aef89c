"""flight-csv: CSV flight records through a column mapping. The AirData and DJI exports are
built from their published column lists and the bundled sample hover's data (its .bin),
then read back and compared with the .bin within the resolution the CSV was written with;
a generic mapping exercises the units, frames, quaternion and time forms; missing pieces
read with warnings."""

from __future__ import annotations

import math
import tomllib
from datetime import UTC, datetime

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import ROOT
from windcli.cli import main
from windcli.errors import LogError
from windcli.geometry import euler_to_quat
from windcli.io import detect, read

HOVER = ROOT / "sample_logs" / "quad_hover.bin"
FT, MPH = 0.3048, 0.44704


@pytest.fixture(scope="module")
def source():
    """The sample hover at its attitude rows (10 Hz): what the exports are written from."""
    f = read(HOVER)
    att, gps, bat = f["attitude"], f["gps"], f["battery"]
    t = np.asarray(att.t, float)
    t = t[(t >= gps.t[0]) & (t <= gps.t[-1])]

    def at(s, c):
        return np.interp(t, s.t, np.asarray(s[c], float))

    d = {c: at(gps, c) for c in ("lat", "lon", "alt", "vel_n", "vel_e", "vel_d")}
    d.update({c: at(att, c) for c in ("roll", "pitch")})
    d["yaw"] = np.angle(np.exp(1j * at(att, "yaw")))
    d["voltage"] = at(bat, "voltage")
    d["t"] = t - t[0]
    d["utc0"] = f.meta.utc_epoch + t[0]
    return d


def _airdata(path, s, swap=False):
    alt0 = s["alt"][0]
    hdr = ["time(millisecond)", "datetime(utc)", "latitude", "longitude",
           "height_above_takeoff(feet)", "altitude_above_seaLevel(feet)", "speed(mph)",
           "satellites", "voltage(v)", "xSpeed(mph)", "ySpeed(mph)", "zSpeed(mph)",
           "compass_heading(degrees)", "pitch(degrees)", "roll(degrees)", "isPhoto",
           "message"]  # fmt: skip
    rows = [",".join(hdr)]
    for i in range(len(s["t"])):
        utc = datetime.fromtimestamp(math.floor(s["utc0"] + s["t"][i]), UTC)
        vx, vy = (s["vel_e"][i], s["vel_n"][i]) if swap else (s["vel_n"][i], s["vel_e"][i])
        rows.append(",".join([
            f"{round(s['t'][i] * 1000):d}", utc.strftime("%Y-%m-%d %H:%M:%S"),
            f"{s['lat'][i]:.8f}", f"{s['lon'][i]:.8f}",
            f"{(s['alt'][i] - alt0) / FT:.2f}", f"{s['alt'][i] / FT:.2f}",
            f"{math.hypot(s['vel_n'][i], s['vel_e'][i]) / MPH:.2f}", "17",
            f"{s['voltage'][i]:.2f}", f"{vx / MPH:.2f}", f"{vy / MPH:.2f}",
            f"{s['vel_d'][i] / MPH:.2f}", f"{math.degrees(s['yaw'][i]) % 360:.1f}",
            f"{math.degrees(s['pitch'][i]):.1f}", f"{math.degrees(s['roll'][i]):.1f}", "0", "",
        ]))  # fmt: skip
    path.write_text("\n".join(rows) + "\n")
    return path


def _dji(path, s):
    alt0 = s["alt"][0]
    hdr = ["CUSTOM.updateTime [local]", "OSD.flyTime [s]", "OSD.latitude", "OSD.longitude",
           "OSD.height [ft]", "OSD.altitude [ft]", "OSD.xSpeed [MPH]", "OSD.ySpeed [MPH]",
           "OSD.zSpeed [MPH]", "OSD.pitch", "OSD.roll", "OSD.yaw", "OSD.gpsNum",
           "BATTERY.voltage [V]"]  # fmt: skip
    rows = [",".join(hdr)]
    for i in range(len(s["t"])):
        rows.append(",".join([
            "10:00:00 AM", f"{s['t'][i]:.1f}", f"{s['lat'][i]:.8f}", f"{s['lon'][i]:.8f}",
            f"{(s['alt'][i] - alt0) / FT:.1f}", f"{s['alt'][i] / FT:.1f}",
            f"{s['vel_n'][i] / MPH:.2f}", f"{s['vel_e'][i] / MPH:.2f}",
            f"{s['vel_d'][i] / MPH:.2f}", f"{math.degrees(s['pitch'][i]):.1f}",
            f"{math.degrees(s['roll'][i]):.1f}", f"{math.degrees(s['yaw'][i]):.1f}", "18",
            f"{s['voltage'][i]:.3f}",
        ]))  # fmt: skip
    path.write_text("\n".join(rows) + "\n")
    return path


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def test_airdata_export_round_trips(tmp_path, source):
    s = source
    p = _airdata(tmp_path / "airdata.csv", s)
    assert detect(p) == "flight-csv"
    f = read(p)
    assert f.meta.format == "flight-csv" and f.meta.vehicle_type == "multirotor"
    g, a = f["gps"], f["attitude"]
    assert len(g.t) == len(s["t"])
    np.testing.assert_allclose(g.t, s["t"], atol=5e-4)  # ms in the file
    np.testing.assert_allclose(g["lat"], s["lat"], atol=5e-9)
    np.testing.assert_allclose(g["lon"], s["lon"], atol=5e-9)
    np.testing.assert_allclose(g["alt"], s["alt"], atol=0.005 * FT + 1e-9)
    for c in ("vel_n", "vel_e", "vel_d"):
        np.testing.assert_allclose(g[c], s[c], atol=0.005 * MPH + 1e-9, err_msg=c)
    for c in ("roll", "pitch", "yaw"):
        np.testing.assert_allclose(_wrap(a[c] - s[c]), 0, atol=math.radians(0.05) + 1e-9)
    np.testing.assert_allclose(f["battery"]["voltage"], s["voltage"], atol=0.005 + 1e-9)
    # the UTC of t = 0 from whole-second stamps: the largest stamp - t, to the row spacing
    assert f.meta.utc_epoch == pytest.approx(s["utc0"], abs=0.11)
    assert f.meta.utc_epoch <= s["utc0"] + 1e-6
    assert not any("swapped" in w for w in f.meta.warnings)
    assert any("no imu" in w for w in f.meta.warnings)  # the export has no IMU


def test_dji_flight_record_round_trips(tmp_path, source):
    s = source
    p = _dji(tmp_path / "DJIFlightRecord_2026-06-15.csv", s)
    assert detect(p) == "flight-csv"
    f = read(p)
    g, a = f["gps"], f["attitude"]
    np.testing.assert_allclose(g.t, s["t"], atol=0.05 + 1e-9)
    np.testing.assert_allclose(g["alt"], s["alt"], atol=0.05 * FT + 1e-9)
    np.testing.assert_allclose(g["vel_e"], s["vel_e"], atol=0.005 * MPH + 1e-9)
    np.testing.assert_allclose(_wrap(a["yaw"] - s["yaw"]), 0, atol=math.radians(0.05) + 1e-9)
    assert f.meta.utc_epoch is None and any("no UTC" in w for w in f.meta.warnings)


def _circling(s):
    """The source with a 20 m circle at 0.15 rad/s (3 m/s) added to position and velocity:
    the hover alone hardly moves, and the check needs a track."""
    m = dict(s)
    w, r, t = 0.15, 20.0, s["t"]
    dn, de = r * np.sin(w * t), r * (1 - np.cos(w * t))
    m["lat"] = s["lat"] + np.degrees(dn / 6378137.0)
    m["lon"] = s["lon"] + np.degrees(de / (6378137.0 * np.cos(np.radians(s["lat"]))))
    m["vel_n"] = s["vel_n"] + r * w * np.cos(w * t)
    m["vel_e"] = s["vel_e"] + r * w * np.sin(w * t)
    return m


def test_swapped_velocity_is_warned(tmp_path, source):
    moving = _circling(source)
    f = read(_airdata(tmp_path / "airdata.csv", moving))
    assert not any("swapped" in w or "against the track" in w for w in f.meta.warnings)
    f = read(_airdata(tmp_path / "airdata_swapped.csv", moving, swap=True))
    assert any("look swapped" in w and "vel_x / vel_y" in w for w in f.meta.warnings)


def _generic(tmp_path, s, extra=""):
    """A logger of its own: epoch-ms time, ENU velocity in km/h, quaternion attitude,
    gyro in deg/s, accel in g, one motor; mapped by a TOML file."""
    n = len(s["t"])
    q = euler_to_quat(s["roll"], s["pitch"], s["yaw"])
    t_ms = np.round((s["utc0"] + s["t"]) * 1000).astype(np.int64)
    gyro = np.column_stack([np.sin(s["t"]), np.cos(s["t"]), 0.1 * s["t"]])  # rad/s
    cols = {
        "stamp_ms": [str(x) for x in t_ms],
        "lat": [f"{x:.9f}" for x in s["lat"]], "lon": [f"{x:.9f}" for x in s["lon"]],
        "alt_m": [f"{x:.3f}" for x in s["alt"]],
        "ve_kmh": [f"{x * 3.6:.4f}" for x in s["vel_e"]],
        "vn_kmh": [f"{x * 3.6:.4f}" for x in s["vel_n"]],
        "vu_kmh": [f"{-x * 3.6:.4f}" for x in s["vel_d"]],
        **{f"q{i}": [f"{x:.9f}" for x in q[:, i]] for i in range(4)},
        **{f"g{a}": [f"{math.degrees(x):.6f}" for x in gyro[:, i]] for i, a in enumerate("xyz")},
        "az_g": [f"{-1.0:.4f}"] * n,
        "m1": ["1500"] * n,
    }  # fmt: skip
    p = tmp_path / "logger.tsv"
    p.write_text("\t".join(cols) + "\n" + "\n".join(
        "\t".join(cols[c][i] for c in cols) for i in range(n)) + "\n")  # fmt: skip
    m = tmp_path / "logger.toml"
    m.write_text(
        'time = "stamp_ms"\ntime_format = "epoch_ms"\nvelocity_frame = "enu"\n'
        'vehicle = "multirotor"\n' + extra + "[columns]\n"
        'lat = "lat"\nlon = "lon"\nalt = "alt_m"\n'
        'vel_x = {column = "ve_kmh", unit = "km/h"}\nvel_y = {column = "vn_kmh", unit = "km/h"}\n'
        'vel_z = {column = "vu_kmh", unit = "km/h"}\n'
        'qw = "q0"\nqx = "q1"\nqy = "q2"\nqz = "q3"\n'
        'gyro_x = {column = "gx", unit = "deg/s"}\ngyro_y = {column = "gy", unit = "deg/s"}\n'
        'gyro_z = {column = "gz", unit = "deg/s"}\naccel_z = {column = "az_g", unit = "g"}\n'
        'pwm_1 = "m1"\n'
    )
    return p, m, gyro


def test_generic_mapping_units_frames_and_quaternion(tmp_path, source):
    s = source
    p, m, gyro = _generic(tmp_path, s)
    try:  # no bundled mapping knows it: not detected as a flight record
        assert detect(p) != "flight-csv"
    except LogError:
        pass
    with pytest.raises(LogError, match="columns-template"):
        read(p, format="flight-csv")
    f = read(p, format="flight-csv", columns=m)
    assert f.meta.utc_epoch == pytest.approx(s["utc0"], abs=5e-4)
    g = f["gps"]
    for c in ("vel_n", "vel_e", "vel_d"):  # ENU km/h -> NED m/s
        np.testing.assert_allclose(g[c], s[c], atol=5e-5 / 3.6 + 1e-9, err_msg=c)
    a = f["attitude"]
    for c in ("roll", "pitch", "yaw"):
        np.testing.assert_allclose(_wrap(a[c] - s[c]), 0, atol=1e-7, err_msg=c)
    imu = f["imu"]
    np.testing.assert_allclose(np.column_stack([imu[f"gyro_{a}"] for a in "xyz"]), gyro,
                               atol=math.radians(5e-7) + 1e-12)  # fmt: skip
    np.testing.assert_allclose(imu["accel_z"], -9.80665)
    assert imu.units["gyro_x"] == "rad/s" and "accel_x" not in imu.columns  # absent, not 0
    assert any("imu: only" in w for w in f.meta.warnings)  # 4 of the 6 IMU columns
    assert np.all(f["motors"]["pwm_1"] == 1500.0)


def test_missing_altitude_and_bad_mappings(tmp_path, source):
    s = source
    p, m, _ = _generic(tmp_path, s)
    text = m.read_text().replace('alt = "alt_m"\n', "")
    m2 = tmp_path / "noalt.toml"
    m2.write_text(text)
    f = read(p, format="flight-csv", columns=m2)
    assert "alt" not in f["gps"] and any("no altitude" in w for w in f.meta.warnings)
    for bad, words in (
        (text.replace('lat = "lat"', 'latitude = "lat"'), "unknown role 'latitude'"),
        (text.replace('unit = "km/h"}', 'unit = "furlong"}', 1), "unknown unit 'furlong'"),
        (text.replace('unit = "km/h"}', 'unit = "deg"}', 1), "is a angle, but vel_x is a speed"),
        (text.replace('velocity_frame = "enu"', 'velocity_frame = "nwu"'), "velocity_frame"),
        (text.replace('time = "stamp_ms"', 'time = "clock"'), "no column 'clock'"),
    ):
        m3 = tmp_path / "bad.toml"
        m3.write_text(bad)
        with pytest.raises(LogError, match=words):
            read(p, format="flight-csv", columns=m3)


def test_columns_template_and_bundled_mappings_parse(tmp_path):
    r = CliRunner().invoke(main, ["ingest", "--columns-template"])
    assert r.exit_code == 0 and "[columns]" in r.output
    tomllib.loads(r.output)
    from windcli.io import flight_csv

    for name in ("template", "airdata", "dji"):
        path = flight_csv.DATA / (
            "flight_csv_template.toml" if name == "template" else f"flight_csv_{name}.toml"
        )
        flight_csv.check_mapping_file(path)


def test_estimate_on_an_airdata_export_runs_what_it_can(tmp_path, source):
    """No IMU, no motors: the filters that need them cannot run; estimate says so in one
    line and exits 2, or runs the rest; never an internal error (exit 3)."""
    p = _airdata(tmp_path / "airdata.csv", source)
    r = CliRunner().invoke(
        main,
        [
            "estimate",
            str(p),
            "--calibration",
            str(ROOT / "calibration" / "sk8_paper.toml"),
            "-o",
            str(tmp_path / "est"),
        ],  # fmt: skip
    )
    assert r.exit_code in (0, 2), r.output
    if r.exit_code == 2:
        assert len([ln for ln in r.output.splitlines() if ln.startswith("windcli: error")]) == 1


def test_estimate_without_altitude_runs_what_it_can(tmp_path, source):
    """An AirData export without its altitude columns: the filters that need the GPS height
    are refused by name (exit 2, one line), the static map runs; never exit 3."""
    import csv

    from windcli.calibrate import calibrate, write_toml

    p = _airdata(tmp_path / "full.csv", source)
    rows = list(csv.reader(p.open()))
    drop = [i for i, h in enumerate(rows[0]) if h.startswith(("altitude_", "height_"))]
    q = tmp_path / "noalt.csv"
    with q.open("w", newline="") as fh:
        csv.writer(fh).writerows([[x for i, x in enumerate(r) if i not in drop] for r in rows])
    cal = calibrate(ROOT / "sample_logs" / "quad_calibration.bin",
                    ROOT / "sample_logs" / "quad_calibration_trisonica.txt", 7.91,
                    thrust="projection", clock_offset=0.8)  # fmt: skip
    toml = write_toml(cal, tmp_path / "proj.toml")
    run = CliRunner().invoke
    r = run(main, ["estimate", str(q), "--calibration", str(toml), "-o", str(tmp_path / "e")])
    assert r.exit_code == 0, r.output
    assert "static:" in r.output and "no GPS height" in r.output
    r = run(main, ["estimate", str(q), "--calibration", str(toml), "--filter", "tekf",
                   "-o", str(tmp_path / "e2")])  # fmt: skip
    assert r.exit_code == 2, r.output
    assert "gps (no alt)" in r.output and "static" in r.output
    assert len(r.output.strip().splitlines()) == 1
