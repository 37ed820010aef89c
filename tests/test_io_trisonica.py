"""TriSonica Mini reader: real instrument lines, delimiter styles, orientuv / bearing, time
stamps, CSV and untagged forms, on-vehicle mode, detection and seeded corruption."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import real_log
from windcli import io
from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io import trisonica
from windcli.io import truth_common as tc

DATA = Path(__file__).parent / "data"
CAPTURE = DATA / "trisonica_capture_iso.txt"
MANUAL = "S  05.2 D  112 U -01.9 V  04.7 W  01.1 T  22.6"  # the manual's tagged example


def write(tmp_path: Path, text: str, name: str = "anemo.txt") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def read(p: Path, **kw) -> Flight:
    return io.read(p, format="trisonica", **kw)


def deg(x):
    return np.degrees(np.asarray(x))


# ---------------------------------------------------------------------------------- real lines
def real_lines() -> list[str]:
    text = real_log("trisonica/line_samples.txt").read_text()
    return [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]


def test_real_sample_file_values_and_error_codes():
    f = read(real_log("trisonica/line_samples.txt"), rate=1.0)
    s = f["wind_truth"]
    assert len(s) == 5 and f.meta.skipped_records == 0
    np.testing.assert_allclose(s.t, [0, 1, 2, 3, 4])
    # GOOD line (comma firmware)
    assert s["raw_s"][0] == 0.14 and s["raw_d"][0] == 285 and s["raw_u"][0] == 0.14
    assert s["raw_v"][0] == -0.04 and s["raw_w"][0] == 0.01 and s["raw_td"][0] == 114.87
    assert s["temperature"][0] == 21.60 and s["humidity"][0] == 40.22
    assert s["pressure"][0] == pytest.approx(102262.0)  # 1022.62 hPa
    # SENTINEL line: every -99.x is NaN, the good H and P stay
    for col in ("raw_s", "raw_s2", "raw_u", "raw_v", "raw_w", "raw_t", "wind_n", "speed"):
        assert np.isnan(s[col][1]), col
    assert s["raw_h"][1] == 40.91 and s["raw_p"][1] == 1022.59
    # OUT_OF_RANGE line: W -150.37 is impossible, S -99.58 an error code -> no wind at all
    assert np.isnan(s["raw_w"][2]) and np.isnan(s["raw_s"][2]) and s["raw_s2"][2] == 0.0
    assert np.isnan(s["wind_n"][2]) and np.isnan(s["wind_e"][2])
    # Paparazzi line (space form, DV and AD)
    assert s["raw_dv"][3] == -63 and s["raw_ad"][3] == pytest.approx(1.1724622)
    assert s["temperature"][3] == 22.53 and s["pressure"][3] == pytest.approx(100334.0)
    # ArduPilot line: T 55889220 impossible, P -099.70 an error code, AD 0 impossible
    assert np.isnan(s["temperature"][4]) and np.isnan(s["pressure"][4])
    assert np.isnan(s["raw_ad"][4]) and s["raw_c"][4] == 346.68 and s["raw_ax"][4] == -2913
    assert s["raw_mz"][4] == 782 and s["raw_md"][4] == 337
    info = f.meta.info
    assert info["sentinels"] == {"P": 1, "S": 2, "S2": 1, "T": 2, "U": 1, "V": 1, "W": 1}
    assert info["out_of_range"] == {"AD": 1, "T": 1, "W": 1}
    assert info["wind_invalidated"] == 2
    assert any("9 error values" in w for w in f.meta.warnings)
    assert s.units["raw_p"] == "hPa" and s.units["pressure"] == "Pa"
    assert s.units["raw_d"] == "deg" and s.units["raw_u"] == "m/s"


def test_real_lines_fit_orientuv_std_by_their_d_tag(tmp_path):
    # all three real instruments were set so that the D tag matches std, not the manual's otsm
    f = read(real_log("trisonica/line_samples.txt"), rate=1.0)
    assert f.meta.info["orientuv"] == "std"
    assert f.meta.info["orientuv_source"] == "inferred from the D tag"
    assert any("fits orientuv=std" in w for w in f.meta.warnings)
    s = f["wind_truth"]
    # GOOD line: std n = V = -0.04, e = U = 0.14 -> from 285.9 deg, the instrument says 285
    assert s["wind_n"][0] == pytest.approx(-0.04) and s["wind_e"][0] == pytest.approx(0.14)
    assert deg(s["direction_from"][0]) == pytest.approx(285.9, abs=0.1)
    assert deg(s["direction_from"][4]) == pytest.approx(243.4, abs=0.1)  # D 245
    # forcing otsm is obeyed, with a warning that D disagrees
    g = read(real_log("trisonica/line_samples.txt"), rate=1.0, orientuv="otsm")
    assert g.meta.info["orientuv"] == "otsm"
    assert g["wind_truth"]["wind_n"][0] == pytest.approx(-0.14)
    assert any("disagrees with orientuv=otsm" in w for w in g.meta.warnings)


@pytest.mark.parametrize("k,style", [(0, "comma"), (3, "space"), (4, "space")])
def test_each_real_line_alone(tmp_path, k, style):
    line = real_lines()[k]
    f = read(write(tmp_path, line + "\n"), rate=10.0)
    assert f.meta.info["delimiter"] == style
    s = f["wind_truth"]
    assert len(s) == 1
    first_value = float(line.replace(",", " ").split()[1])
    assert s["raw_s"][0] == first_value


# ---------------------------------------------------------------------------------- wind
def test_manual_example_direction_matches_d_tag_for_otsm(tmp_path):
    f = read(write(tmp_path, MANUAL + "\n"), rate=10.0, orientuv="otsm")
    s = f["wind_truth"]
    assert s["wind_n"][0] == pytest.approx(1.9) and s["wind_e"][0] == pytest.approx(-4.7)
    assert s["wind_d"][0] == pytest.approx(-1.1)  # W up -> wind_d negative
    assert deg(s["direction_from"][0]) == pytest.approx(112.0, abs=0.5)  # D 112
    assert s["speed"][0] == pytest.approx(5.2, abs=0.05)  # S 05.2 (3-D)
    assert s["temperature"][0] == 22.6
    assert not any("disagrees" in w for w in f.meta.warnings)
    # and the reader's own choice without orientuv is otsm too
    g = read(write(tmp_path, MANUAL + "\n"), rate=10.0)
    assert g.meta.info["orientuv"] == "otsm"


def test_bearing_rotates_the_manual_example(tmp_path):
    f = read(write(tmp_path, MANUAL + "\n"), rate=10.0, orientuv="otsm", bearing=90.0)
    s = f["wind_truth"]
    # N mark pointing east: instrument (n, e) = (1.9, -4.7) -> true (4.7, 1.9), from 202 deg
    assert s["wind_n"][0] == pytest.approx(4.7) and s["wind_e"][0] == pytest.approx(1.9)
    assert deg(s["direction_from"][0]) == pytest.approx(202.0, abs=0.5)
    assert f.meta.info["bearing"] == 90.0 and f.meta.info["bearing_source"] == "given"


# U = 1, V = 2, bearing 30 deg, by hand: c = cos 30 = 0.8660254, s = sin 30 = 0.5
#   otsm (n, e) = (-1, -2): N = -c + 2s = 0.1339746, E = -s - 2c = -2.2320508
#   std  (n, e) = ( 2,  1): N = 2c - s  = 1.2320508, E = 2s + c  =  1.8660254
#   ati  (n, e) = (-1,  2): N = -c - 2s = -1.8660254, E = -s + 2c = 1.2320508
@pytest.mark.parametrize(
    "conv,n0,e0,n30,e30",
    [
        ("otsm", -1.0, -2.0, 0.1339746, -2.2320508),
        ("std", 2.0, 1.0, 1.2320508, 1.8660254),
        ("ati", -1.0, 2.0, -1.8660254, 1.2320508),
    ],
)
def test_orientuv_conventions_and_bearing(tmp_path, conv, n0, e0, n30, e30):
    p = write(tmp_path, "S  02.30 U  01.00 V  02.00 W  00.50 T  20.00\n")
    s = read(p, rate=10.0, orientuv=conv)["wind_truth"]
    assert (s["wind_n"][0], s["wind_e"][0]) == pytest.approx((n0, e0))
    s = read(p, rate=10.0, orientuv=conv, bearing=30.0)["wind_truth"]
    assert (s["wind_n"][0], s["wind_e"][0]) == pytest.approx((n30, e30))
    assert s["wind_d"][0] == pytest.approx(-0.5)
    assert s["speed"][0] == pytest.approx(math.sqrt(1 + 4 + 0.25))


def test_speed_and_direction_only(tmp_path):
    s = read(write(tmp_path, "S  05.00 D  270 T  20.0\n"), rate=1.0, bearing=10.0)["wind_truth"]
    # from 270 relative to the N mark, N mark at 10 deg -> from 280 deg true
    assert deg(s["direction_from"][0]) == pytest.approx(280.0)
    assert s["speed"][0] == pytest.approx(5.0)


def test_on_vehicle_writes_air_relative(tmp_path):
    f = read(write(tmp_path, MANUAL + "\n"), rate=10.0, on_vehicle=True, orientuv="otsm")
    assert "wind_truth" not in f and f.meta.info["on_vehicle"] is True
    s = f["air_relative"]
    assert (s["air_x"][0], s["air_y"][0], s["air_z"][0]) == pytest.approx((1.9, -4.7, -1.1))
    assert s["airspeed"][0] == pytest.approx(5.19, abs=0.01)
    assert s.units["air_x"] == "m/s"


def test_fit_orientuv_is_clear_or_undecided():
    rng = np.random.default_rng(3)
    u, v = rng.normal(0, 3, 200), rng.normal(0, 3, 200)
    d = np.degrees(np.arctan2(-u, -v)) % 360  # std
    fit = trisonica.fit_orientuv(u, v, d, np.hypot(u, v))
    assert fit["best"] == "std" and fit["errors"]["std"] < 1e-6
    # directions near 135 deg cannot tell otsm from std apart: no decision
    u1, v1 = np.full(5, -3.0), np.full(5, 3.0)
    fit = trisonica.fit_orientuv(u1, v1, np.full(5, 135.0), np.hypot(u1, v1))
    assert fit["best"] is None


# ---------------------------------------------------------------------------------- delimiters
@pytest.mark.parametrize(
    "line",
    [
        "S  05.2 D  112 U -01.9 V  04.7 W  01.1 T  22.6",
        "S  05.2,D  112,U -01.9,V  04.7,W  01.1,T  22.6",
        "S: 05.2,D: 112,U: -01.9,V: 04.7,W: 01.1,T: 22.6",
        "S  05.2;D  112;U -01.9;V  04.7;W  01.1;T  22.6",
        "S 05.2 D 112 U -01.9 V 04.7 W 01.1 T 22.6,",
    ],
)
def test_delimiter_styles_give_the_same_record(tmp_path, line):
    s = read(write(tmp_path, (line + "\r\n") * 3), rate=10.0)["wind_truth"]
    assert len(s) == 3
    assert list(s["raw_u"]) == [-1.9] * 3 and list(s["raw_v"]) == [4.7] * 3
    assert s["raw_d"][2] == 112 and s["temperature"][1] == 22.6


def test_fast_and_per_line_parsers_agree():
    rng = np.random.default_rng(7)
    lines = []
    for _ in range(300):
        u, v, w = rng.normal(0, 4, 3)
        lines.append(f"S  {abs(u):05.2f},U {u: 06.2f},V {v: 06.2f},W {w: 06.2f},T  21.00")
    lines[10] = lines[10].replace("U ", "U:")  # off-layout: per-line parser only
    lines[20] = lines[20][:-3]
    lay = trisonica._layout(lines[0], ("S", "U", "V", "W", "T"))
    rows, stamps, vals, ok = trisonica._fast_tagged(lines, *lay)
    assert not ok[10] and ok[20] and ok.sum() == 299
    for k, row in zip(rows, vals, strict=True):
        ref = [float(v) for _, v in trisonica.parse_tagged(lines[k])[1]]
        assert list(row) == ref


# ---------------------------------------------------------------------------------- time
def test_iso_host_stamps_capture_file():
    f = read(CAPTURE)
    s = f["wind_truth"]
    assert len(s) == 40
    np.testing.assert_array_equal(s.t[:4], [0.0, 0.1, 0.2, 0.3])
    assert f.meta.utc_epoch == 1709633700.0  # 2024-03-05T10:15:00Z
    assert f.meta.info["orientuv"] == "otsm"
    assert deg(s["direction_from"][0]) == pytest.approx(112.0, abs=0.5)
    assert np.isnan(s["wind_n"][20]) and f.meta.info["sentinels"]["U"] == 1


@pytest.mark.parametrize(
    "stamps,epoch",
    [
        (["2023-05-01T12:00:00.0Z", "2023-05-01T12:00:00.1Z"], 1682942400.0),
        (["2023-05-01T14:00:00.0+02:00", "2023-05-01T14:00:00.1+02:00"], 1682942400.0),
        (["2023-05-01 12:00:00.0", "2023-05-01 12:00:00.1"], 1682942400.0),
        (["1682942400.0", "1682942400.1"], 1682942400.0),
        (["1682942400.0,", "1682942400.1,"], 1682942400.0),
        (["[2023-05-01 12:00:00.000]", "[2023-05-01 12:00:00.100]"], 1682942400.0),
    ],
)
def test_host_time_stamps(tmp_path, stamps, epoch):
    text = "".join(f"{st} {MANUAL}\n" for st in stamps)
    f = read(write(tmp_path, text))
    assert f.meta.utc_epoch == pytest.approx(epoch)
    np.testing.assert_allclose(f["wind_truth"].t, [0.0, 0.1], atol=1e-6)
    g = read(write(tmp_path, text), time_offset=2.5)
    assert g.meta.utc_epoch == pytest.approx(epoch + 2.5)


def test_no_stamps_needs_rate(tmp_path):
    p = write(tmp_path, (MANUAL + "\n") * 4)
    with pytest.raises(LogError, match="--rate"):
        read(p)
    f = read(p, rate=40.0)
    np.testing.assert_allclose(f["wind_truth"].t, [0, 0.025, 0.05, 0.075])
    assert f.meta.utc_epoch is None
    assert any("no utc_epoch" in w for w in f.meta.warnings)


def test_time_going_backwards_is_dropped_with_a_warning(tmp_path):
    stamps = [0.0, 0.1, 0.2, 0.15, 0.3, 0.3, 0.4]
    text = "".join(f"{1682942400 + x:.2f} {MANUAL}\n" for x in stamps)
    f = read(write(tmp_path, text))
    np.testing.assert_allclose(f["wind_truth"].t, [0, 0.1, 0.2, 0.3, 0.4], atol=1e-6)
    assert any("wind_truth 2" in w for w in f.meta.warnings)


def test_truncated_last_line_and_garbage_lines_are_counted(tmp_path):
    text = CAPTURE.read_text()
    lines = text.splitlines()
    lines.insert(5, "Trisonica Mini v2.1 booting...")
    p = write(tmp_path, "\n".join(lines)[:-20])  # cut inside the last record
    f = read(p)
    assert len(f["wind_truth"]) == 39
    assert f.meta.skipped_records == 2
    assert any("1 unreadable, 1 truncated" in w for w in f.meta.warnings)


# ---------------------------------------------------------------------------------- CSV
def test_csv_log_with_tag_columns(tmp_path):
    text = (
        "time,S,D,U,V,W,T,P\n"
        "2023-05-01T12:00:00.0Z,05.2,112,-1.9,4.7,1.1,22.6,1013.2\n"
        "2023-05-01T12:00:00.1Z,-99.5,112,-99.4,4.7,1.1,-99.4,1013.2\n"
        "2023-05-01T12:00:00.2Z,05.2,112,-1.9,4.7,1.1,22.6,\n"
    )
    f = read(write(tmp_path, text, "anemo.csv"))
    s = f["wind_truth"]
    assert f.meta.info["form"] == "csv" and f.meta.utc_epoch == 1682942400.0
    np.testing.assert_array_equal(s.t, [0.0, 0.1, 0.2])
    assert deg(s["direction_from"][0]) == pytest.approx(112.0, abs=0.5)
    assert np.isnan(s["wind_n"][1]) and np.isnan(s["temperature"][1])
    assert np.isnan(s["pressure"][2]) and s["pressure"][0] == pytest.approx(101320.0)
    assert f.meta.info["sentinels"] == {"S": 1, "T": 1, "U": 1}
    assert io.detect(tmp_path / "anemo.csv") == "trisonica"


def test_csv_um_vm_wm_columns(tmp_path):
    text = "epoch,Um,Vm,Wm,T\n1682942400.0,-1.9,4.7,1.1,22\n1682942400.1,-1.9,4.7,1.1,22\n"
    f = read(write(tmp_path, text, "anemo.csv"), orientuv="otsm")
    s = f["wind_truth"]
    assert f.meta.info["columns"] == {"U": "Um", "V": "Vm", "W": "Wm", "T": "T"}
    assert s["wind_n"][0] == pytest.approx(1.9) and f.meta.utc_epoch == 1682942400.0


def test_csv_with_columns_toml(tmp_path):
    text = "when;a;b;c\n2023-05-01 12:00:00;-1.9;4.7;1.1\n2023-05-01 12:00:01;-1.9;4.7;1.1\n"
    m = write(
        tmp_path,
        'time = "when"\n[tags]\nU = "a"\nV = "b"\nW = "c"\n',
        "map.toml",
    )
    f = read(write(tmp_path, text, "log.txt"), columns=m, orientuv="otsm")
    s = f["wind_truth"]
    np.testing.assert_array_equal(s.t, [0.0, 1.0])
    assert s["wind_e"][1] == pytest.approx(-4.7) and s["wind_d"][0] == pytest.approx(-1.1)
    bad = write(tmp_path, '[tags]\nU = "nope"\nV = "b"\n', "bad.toml")
    with pytest.raises(LogError, match="no column 'nope'"):
        read(write(tmp_path, text, "log.txt"), columns=bad)
    typo = write(tmp_path, 'tyme = "when"\n', "typo.toml")
    with pytest.raises(LogError, match="unknown key 'tyme'"):
        read(write(tmp_path, text, "log.txt"), columns=typo)
    broken = write(tmp_path, "time = \n", "broken.toml")
    with pytest.raises(LogError, match="not a valid TOML"):
        read(write(tmp_path, text, "log.txt"), columns=broken)


def vehicle_record(tmp_path: Path) -> Path:
    """A hexacopter's record with its onboard TriSonica: hovering (no ground velocity), nose
    east (yaw 90 deg), level, in a 3 m/s wind blowing to the north. The air relative to the
    vehicle moves to its left, (0, -3, 0) in body FRD; the TriSonica (orientuv otsm, N mark
    forward) writes U = -x, V = -y, W = -z: U = 0, V = 3, W = 0."""
    rows = [
        "Time,Latitude,Longitude,Altitude,VelocityN,VelocityE,VelocityD,Roll,Pitch,Yaw,S,D,U,V,W,T"
    ]
    for i in range(50):
        rows.append(
            f"{0.1 * i:.1f},47.0,8.0,500.0,0.0,0.0,0.0,0.0,0.0,90.0,3.0,270,0.0,3.0,0.0,21.5"
        )
    return write(tmp_path, "\n".join(rows) + "\n", "hexa.csv")


def test_csv_with_vehicle_columns_is_not_a_ground_station(tmp_path):
    """Read as a station, the relative air velocity became ground wind and the vehicle's
    Roll/Pitch the instrument's RO/PI: the reader refuses and says which way to read it."""
    p = vehicle_record(tmp_path)
    with pytest.raises(LogError) as e:
        io.read(p)  # detected as TriSonica by its U, V, W columns
    msg = str(e.value)
    assert "looks like an on-vehicle anemometer record, not a ground station" in msg
    assert "vehicle columns Latitude, Longitude, VelocityN, VelocityE, VelocityD, Yaw" in msg
    assert "its Roll and Pitch would be taken for the anemometer's own tilt" in msg
    assert "--format flight-csv --columns" in msg and "anem_x, anem_y, anem_z" in msg
    assert "[tags]" in msg and "\n" not in msg
    # a ground station after all: [tags] says which columns are the anemometer's
    m = write(tmp_path, 'time = "Time"\n[tags]\nU = "U"\nV = "V"\nW = "W"\n', "station.toml")
    f = read(p, columns=m)
    assert list(f.meta.info["columns"]) == ["U", "V", "W"]
    assert "raw_ro" not in f["wind_truth"].columns


def test_vehicle_record_read_the_way_the_error_says(tmp_path):
    """The advice works: flight-csv with anem_x/y/z, then the on-vehicle truth gives the
    wind in NED (3 m/s to the north)."""
    from windcli.compare.core import read_truth

    p = vehicle_record(tmp_path)
    m = write(
        tmp_path,
        'time = "Time"\ntime_format = "relative"\nvelocity_frame = "ned"\n[columns]\n'
        'lat = "Latitude"\nlon = "Longitude"\nalt = "Altitude"\n'
        'vel_x = "VelocityN"\nvel_y = "VelocityE"\nvel_z = "VelocityD"\n'
        'roll = {column = "Roll", unit = "deg"}\npitch = {column = "Pitch", unit = "deg"}\n'
        'yaw = {column = "Yaw", unit = "deg"}\n'
        'anem_x = {column = "U", scale = -1.0}\nanem_y = {column = "V", scale = -1.0}\n'
        'anem_z = {column = "W", scale = -1.0}\n',
        "hexa.toml",
    )
    flight = io.read(p, format="flight-csv", columns=m)
    assert "anemometer" in flight and "wind_truth" not in flight
    w = read_truth(flight)["wind_truth"]
    np.testing.assert_allclose(w["wind_n"], 3.0, atol=1e-9)
    np.testing.assert_allclose(w["wind_e"], 0.0, atol=1e-9)


# ---------------------------------------------------------------------------------- untagged
def test_untagged_lines_need_the_order(tmp_path):
    p = write(tmp_path, "05.2  112 -01.9  04.7  01.1  22.6\n" * 3)
    with pytest.raises(LogError, match="order"):
        read(p, rate=10.0)
    m = write(tmp_path, 'order = ["S", "D", "U", "V", "W", "T"]\n', "order.toml")
    f = read(p, rate=10.0, columns=m)
    s = f["wind_truth"]
    assert len(s) == 3 and s["raw_d"][0] == 112 and s["raw_w"][2] == 1.1
    assert deg(s["direction_from"][0]) == pytest.approx(112.0, abs=0.5)
    g = trisonica.read(p, rate=10.0, tag_order="S,D,U,V,W,T")
    assert g["wind_truth"]["raw_u"][1] == -1.9


def test_untagged_lines_with_epoch_stamps(tmp_path):
    p = write(tmp_path, "1682942400.0 05.2 112 -01.9 04.7\n1682942400.5 05.2 112 -01.9 04.7\n")
    f = trisonica.read(p, tag_order=["S", "D", "U", "V"])
    assert f.meta.utc_epoch == pytest.approx(1682942400.0)
    np.testing.assert_allclose(f["wind_truth"].t, [0.0, 0.5], atol=1e-6)
    assert "wind_d" not in f["wind_truth"]  # no W: no vertical wind claimed


# ---------------------------------------------------------------------------------- detect
def test_detect_scores(tmp_path):
    assert trisonica.detect(CAPTURE, CAPTURE.read_bytes()) == 80
    assert trisonica.detect(Path("x"), (MANUAL + "\n").encode()) == 80
    csv = b"time,S,D,U,V,W,T\n2023-05-01T12:00:00Z,05.2,112,-1.9,4.7,1.1,22.6\n"
    assert trisonica.detect(Path("x.csv"), csv) == 60
    tower = b"time,u_30,v_30,w_30\n2023-05-01T12:00:00Z,1,2,3\n"
    assert trisonica.detect(Path("x.csv"), tower) == 0
    rng = np.random.default_rng(0)
    assert trisonica.detect(Path("x"), rng.bytes(4096)) == 0
    assert trisonica.detect(Path("x"), b"") == 0
    assert trisonica.detect(Path("x"), b"12.5 1 ATTITUDE 0.1 0.2 0.3\n" * 5) == 0


def test_not_trisonica_content_is_a_log_error(tmp_path):
    with pytest.raises(LogError, match="does not look like TriSonica"):
        read(write(tmp_path, "hello world\nthis is text\n"), rate=1.0)
    with pytest.raises(LogError, match="orientuv must be"):
        read(write(tmp_path, MANUAL + "\n"), rate=1.0, orientuv="north")


def test_progress_is_reported():
    seen = []
    read(CAPTURE, progress=seen.append)
    assert seen and seen[-1] == 1.0 and all(0 <= x <= 1 for x in seen)


# ---------------------------------------------------------------------------------- long files
REAL_FORM = (  # the comma-separated firmware's line (trisonica/line_samples.txt), 118 bytes
    "S  {s:05.2f},S2  {s2:05.2f},D  {d:03d},U {u: 06.2f},V {v: 06.2f},W {w: 06.2f},T  21.60,"
    "H  40.22,P  1022.62,PI  000.7,RO  001.8,MD  115,TD  114.87"
)


def long_capture(path: Path, n: int, stamps: bool) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(5)
    uvw = np.round(rng.normal(0, 3, (n, 3)), 2)
    t0 = 1682942400.0
    with open(path, "w") as f:
        for i, (u, v, w) in enumerate(uvw):
            line = REAL_FORM.format(s=math.hypot(u, v), s2=abs(v), d=i % 360, u=u, v=v, w=w)
            f.write((f"{t0 + 0.1 * i:.1f} " if stamps else "") + line + "\n")
    return path, uvw


@pytest.mark.parametrize("stamps", [False, True])
def test_memory_stays_under_three_times_the_file_size(tmp_path, stamps):
    """Issue 17 item 12: the whole text as strings and every line's tokens were held at once,
    some 23 x the file size. Read in chunks, the peak traced memory (the reader's own
    allocations, numpy's included) stays under 3 x the file size, values unchanged."""
    import tracemalloc

    n = 80_000
    path, uvw = long_capture(tmp_path / "long.txt", n, stamps)
    size = path.stat().st_size
    small, _ = long_capture(tmp_path / "small.txt", 300, stamps)
    read(small, rate=10.0)  # imports (pandas ...) are not the reader's memory
    tracemalloc.start()
    try:
        f = read(path, rate=None if stamps else 10.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    s = f["wind_truth"]
    assert len(s) == n and f.meta.skipped_records == 0
    np.testing.assert_array_equal(s["raw_u"], uvw[:, 0])
    np.testing.assert_array_equal(s["raw_w"], uvw[:, 2])
    np.testing.assert_allclose(s.t, 0.1 * np.arange(n), atol=1e-6)
    if stamps:
        assert f.meta.utc_epoch == 1682942400.0
    assert peak <= 3 * size, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB file"


CHUNKY = (  # CRLF and lone CR breaks, comments, blank lines, garbage, an off-layout line,
    # missing host stamps, a UTF-8 BOM and a non-ASCII byte; the last line cut
    "\ufeff# capture\r\n"
    + "".join(
        (f"2023-05-01T12:00:{i // 10:02d}.{i % 10}Z " if i % 17 else "")
        + ("garbage é\r" if i % 23 == 5 else "")
        + (f"S  05.2 D  {i % 360:03d} U -01.9 V  04.7 W  0{i % 10}.1 T  22.6" if i % 31 else "S 1")
        + ("\r\n" if i % 2 else "\n")
        + ("\n# note\n" if i % 50 == 0 else "")
        for i in range(400)
    )
    + "S  05.2 D  112 U -01.9 V  04"
)


def test_chunk_boundaries_change_nothing(tmp_path, monkeypatch):
    """Lines cut by the chunking anywhere (a chunk of 7 bytes ends inside lines, inside
    CRLF pairs and next to multibyte characters) read exactly as the whole file at once."""
    p = tmp_path / "chunky.txt"
    p.write_bytes(CHUNKY.encode("utf-8"))

    monkeypatch.setattr(tc, "CHUNK_BYTES", 1 << 30)
    whole = read(p)
    cols = whole["wind_truth"].columns
    assert len(cols["t"]) > 300 and any("truncated" in w for w in whole.meta.warnings)
    for size in (7, 64, 1000):
        monkeypatch.setattr(tc, "CHUNK_BYTES", size)
        f = read(p)
        assert f.meta.warnings == whole.meta.warnings and f.meta.info == whole.meta.info
        got = f["wind_truth"].columns
        assert list(got) == list(cols)
        for k, v in cols.items():
            np.testing.assert_array_equal(got[k], v, err_msg=f"{k}, chunks of {size} bytes")


# ---------------------------------------------------------------------------------- corruption
def corrupt(data: bytes, rng: np.random.Generator) -> bytes:
    """One random corruption of a text file's bytes."""
    op = rng.integers(7)
    b = bytearray(data)
    lines = data.split(b"\n")
    if op == 0:  # truncate anywhere
        return bytes(b[: rng.integers(0, len(b))])
    if op == 1:  # flip bits in a few bytes
        for i in rng.integers(0, len(b), rng.integers(1, 6)):
            b[i] ^= 1 << int(rng.integers(8))
        return bytes(b)
    if op == 2:  # overwrite a run with random bytes
        i = int(rng.integers(0, len(b)))
        b[i : i + 16] = rng.bytes(16)
        return bytes(b)
    if op == 3:  # delete lines
        for _ in range(rng.integers(1, 4)):
            if len(lines) > 1:
                del lines[int(rng.integers(len(lines)))]
        return b"\n".join(lines)
    if op == 4:  # duplicate or swap lines
        i, j = rng.integers(0, len(lines), 2)
        lines.insert(int(i), lines[int(j)])
        lines[int(i)], lines[int(j)] = lines[int(j)], lines[int(i)]
        return b"\n".join(lines)
    if op == 5:  # cut one line in the middle (a lost newline joins two records)
        i = int(rng.integers(len(lines)))
        lines[i] = lines[i][: rng.integers(0, len(lines[i]) + 1)]
        return b"\n".join(lines)
    return rng.bytes(int(rng.integers(1, 400)))  # not text at all


def _check_one(path: Path, data: bytes, **kw) -> str:
    path.write_bytes(data)
    try:
        f = read(path, **kw)
    except LogError:
        return "error"
    assert isinstance(f, Flight)
    s = f["wind_truth"]
    assert np.all(np.diff(s.t) > 0)
    return "flight"


def test_seeded_corruptions_of_a_capture(tmp_path):
    base = CAPTURE.read_bytes()
    outcomes = {"flight": 0, "error": 0}
    for seed in range(240):
        data = corrupt(base, np.random.default_rng(seed))
        outcomes[_check_one(tmp_path / f"c{seed % 4}.txt", data, rate=10.0)] += 1
    assert outcomes["flight"] > 150 and outcomes["error"] > 5  # both paths exercised


def test_seeded_corruptions_of_real_lines_and_csv(tmp_path):
    real = real_log("trisonica/line_samples.txt").read_bytes()
    csv = b"time,S,D,U,V,W,T\n" + b"".join(
        f"2023-05-01T12:00:{i // 10:02d}.{i % 10}Z,05.2,112,-1.9,4.7,1.1,22.6\n".encode()
        for i in range(30)
    )
    for seed in range(120):
        rng = np.random.default_rng(1000 + seed)
        base = real if seed % 2 else csv
        _check_one(tmp_path / "c.txt", corrupt(base, rng), rate=5.0)
