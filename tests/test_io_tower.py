"""Tower sonic CSV reader: default naming, TOML mapping (TOA5 + CSAT3), speed/direction,
heights, time columns, sentinels, detection and seeded corruption."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from windcli import io
from windcli.errors import LogError
from windcli.flight import Flight
from windcli.io import tower, truth_common

DATA = Path(__file__).parent / "data"
TOA5 = DATA / "tower_toa5_csat3.dat"
TOML = DATA / "tower_columns.toml"


def write(tmp_path: Path, text: str, name: str = "tower.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def read(p: Path, **kw) -> Flight:
    return io.read(p, format="tower", **kw)


def deg(x):
    return np.degrees(np.asarray(x))


def three_heights(n: int = 5) -> str:
    """u east, v north, w up at 30, 45, 60 m; 10 Hz ISO stamps."""
    rows = ["time,u_30,v_30,w_30,T_30,u_45,v_45,w_45,u_60m,v_60m,w_60m"]
    for i in range(n):
        ts = f"2023-05-01T12:00:00.{i}Z"
        rows.append(f"{ts},3.0,-4.0,0.5,15.5,4.0,-5.0,0.2,5.0,-6.0,{0.1 * i:.1f}")
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------------- naming
def test_default_naming_lowest_height_is_wind_truth(tmp_path):
    f = read(write(tmp_path, three_heights()))
    assert list(f.streams) == ["wind_truth", "wind_truth_1", "wind_truth_2"]
    s = f["wind_truth"]
    assert s.attrs["height"] == 30.0 and s.attrs["primary"] and s.attrs["instance"] == 0
    assert f["wind_truth_1"].attrs["height"] == 45.0 and f["wind_truth_2"].attrs["height"] == 60
    assert f.meta.info["height"] == 30.0 and f.meta.info["heights"] == [30.0, 45.0, 60.0]
    assert any("several heights (30, 45, 60 m)" in w for w in f.meta.warnings)
    # u east, v north, w up -> wind_e = u, wind_n = v, wind_d = -w
    assert s["wind_e"][0] == 3.0 and s["wind_n"][0] == -4.0 and s["wind_d"][0] == -0.5
    # blowing to south-east (n -4, e 3): from the north-west, atan2(-3, 4) -> 323.13 deg
    assert deg(s["direction_from"][0]) == pytest.approx(323.130102, abs=1e-5)
    assert s["speed"][0] == pytest.approx(math.sqrt(9 + 16 + 0.25))
    assert s["temperature"][0] == 15.5 and "temperature" not in f["wind_truth_1"]
    np.testing.assert_array_equal(s.t, [0.0, 0.1, 0.2, 0.3, 0.4])
    assert f.meta.utc_epoch == 1682942400.0
    np.testing.assert_allclose(f["wind_truth_2"]["wind_d"], [0, -0.1, -0.2, -0.3, -0.4])
    assert s.attrs["columns"] == {"u": "u_30", "v": "v_30", "w": "w_30", "temperature": "T_30"}


def test_height_selection(tmp_path):
    f = read(write(tmp_path, three_heights()), height=45)
    assert f["wind_truth"].attrs["height"] == 45.0 and f["wind_truth"]["wind_e"][0] == 4.0
    assert f["wind_truth_1"].attrs["height"] == 30.0 and f["wind_truth_1"].attrs["instance"] == 1
    assert f["wind_truth_2"].attrs["height"] == 60.0
    assert f.meta.info["levels"] == {"wind_truth": 45.0, "wind_truth_1": 30.0, "wind_truth_2": 60.0}
    assert not any("several heights" in w for w in f.meta.warnings)


def test_unknown_height_lists_the_heights(tmp_path):
    with pytest.raises(LogError, match=r"no level at 50 m; its heights \(m\): 30, 45, 60"):
        read(write(tmp_path, three_heights()), height=50)


def test_missing_time_column(tmp_path):
    p = write(tmp_path, "u_30,v_30,w_30\n1,2,3\n1,2,3\n")
    with pytest.raises(LogError, match="no time column; name it with time"):
        read(p)
    f = read(p, rate=10.0)  # the way out for a file without time stamps
    np.testing.assert_allclose(f["wind_truth"].t, [0.0, 0.1])
    assert f.meta.utc_epoch is None


def test_speed_and_direction_form(tmp_path):
    text = "timestamp,speed_10,dir_10,w_10\n1682942400.0,5.0,270,0.0\n1682942400.1,4.0,0,-1.0\n"
    f = read(write(tmp_path, text))
    s = f["wind_truth"]
    # from the west -> blowing to the east; from the north -> blowing to the south
    assert s["wind_e"][0] == pytest.approx(5.0) and s["wind_n"][0] == pytest.approx(0, abs=1e-12)
    assert s["wind_n"][1] == pytest.approx(-4.0) and s["wind_d"][1] == 1.0
    assert deg(s["direction_from"]) == pytest.approx([270.0, 0.0], abs=1e-9)
    assert s["raw_direction"][0] == 270 and s.units["raw_direction"] == "deg"
    assert f.meta.utc_epoch == pytest.approx(1682942400.0)
    np.testing.assert_allclose(s.t, [0.0, 0.1], atol=1e-6)


def test_single_unnamed_level_takes_height_option(tmp_path):
    text = "time,u,v,w\n2023-05-01T12:00:00Z,1,2,0\n2023-05-01T12:00:01Z,1,2,0\n"
    f = read(write(tmp_path, text), height=2.0)
    assert f["wind_truth"].attrs["height"] == 2.0 and f.meta.info["height"] == 2.0
    g = read(write(tmp_path, text))
    assert g["wind_truth"].attrs["height"] is None


def test_csat_default_names_warn_about_the_bearing(tmp_path):
    text = (
        "time,Ux,Uy,Uz,Ts\n2023-05-01T12:00:00Z,2.0,1.0,0.1,20\n2023-05-01T12:00:01Z,2,1,0.1,20\n"
    )
    f = read(write(tmp_path, text))
    s = f["wind_truth"]
    # +x north, +y west (right-handed, z up): n = Ux, e = -Uy, d = -Uz
    assert (s["wind_n"][0], s["wind_e"][0], s["wind_d"][0]) == pytest.approx((2.0, -1.0, -0.1))
    assert any("bearing 0" in w for w in f.meta.warnings)
    g = read(write(tmp_path, text), bearing=90.0)  # +x east, +y north
    s = g["wind_truth"]
    assert (s["wind_n"][0], s["wind_e"][0]) == pytest.approx((1.0, 2.0))
    assert s.attrs["bearing"] == 90.0


# ---------------------------------------------------------------------------------- mapping
def test_toa5_file_with_the_example_mapping():
    f = read(TOA5, columns=TOML)
    s = f["wind_truth"]
    assert s.attrs["height"] == 3.0 and s.attrs["frame"] == "instrument"
    assert s.attrs["bearing"] == 270.0
    # array pointing west: Ux = -4 blows toward the east, Uy = +0.5 (y points south) to south
    assert (s["wind_n"][0], s["wind_e"][0], s["wind_d"][0]) == pytest.approx((-0.5, 4.0, -0.25))
    assert deg(s["direction_from"][0]) == pytest.approx(270.0 + math.degrees(math.atan(0.125)))
    assert np.isnan(s["wind_n"][7])  # Ux "NAN"
    assert np.isnan(s["temperature"][12])  # -7999, the mapping's missing code
    assert s["temperature"][0] == 21.5 and s.units["raw_diag_csat"] == "unitless"
    # logger clock on UTC+2: 14:00 local = 12:00 UTC
    assert f.meta.utc_epoch == 1685620800.0
    np.testing.assert_array_equal(s.t[:3], [0.0, 0.1, 0.2])
    cup = f["wind_truth_1"]
    assert cup.attrs["height"] == 10.0 and cup.attrs["frame"] == "speed_direction"
    assert deg(cup["direction_from"][0]) == pytest.approx(250.0)
    assert np.isnan(cup["speed"][15])  # -99.9
    info = f.meta.info
    assert info["sentinels"] == {"Ts": 1, "WS_ms": 1} and info["unreadable"] == {"Ux": 1}
    assert info["toa5"][:2] == ["TOA5", "tower1"] and info["time_column"] == "TIMESTAMP"
    assert io.detect(TOA5) == "tower"


def test_mapping_errors(tmp_path):
    text = three_heights()
    p = write(tmp_path, text)
    cases = [
        ("[[level]]\nheight = 3\nu = 'U3'\nv = 'v_30'\n", "no column 'U3'"),
        ("[[level]]\nheight = 3\nu = 'u_30'\nvv = 'v_30'\n", "unknown key"),
        ("[[level]]\nheight = 3\nu = 'u_30'\n", "has no wind"),
        ("[[level]]\nheight = 3\nu = 'u_30'\nv = 'v_30'\nx = 'u_45'\ny = 'v_45'\n", "mixes"),
        ("time_format = 'julian'\n", "time_format must be"),
        ("time = 'clock'\n", "no column 'clock'"),
        ("[[level]\n", "not a valid TOML"),
        ("pressure_unit = 'bar'\n", "pressure_unit"),
    ]
    for k, (toml, msg) in enumerate(cases):
        m = write(tmp_path, toml, f"m{k}.toml")
        with pytest.raises(LogError, match=msg):
            read(p, columns=m)


def test_mapping_for_renamed_columns_and_pressure(tmp_path):
    text = (
        "Date;Time;WS;WD;Baro;RH\n"
        "2023-05-01;12:00:00;5;90;1013.0;55\n"
        "2023-05-01;12:00:01;5;90;-9999;55\n"
    )
    m = write(
        tmp_path,
        'time = ["Date", "Time"]\n[[level]]\nspeed = "WS"\ndirection = "WD"\n'
        'pressure = "Baro"\nhumidity = "RH"\n',
        "m.toml",
    )
    f = read(write(tmp_path, text, "met.txt"), columns=m)
    s = f["wind_truth"]
    assert f.meta.utc_epoch == 1682942400.0 and f.meta.info["time_column"] == "Date + Time"
    assert s["wind_e"][0] == pytest.approx(-5.0)  # from the east blows to the west
    assert s["pressure"][0] == pytest.approx(101300.0) and np.isnan(s["pressure"][1])
    assert s.units["raw_pressure"] == "hPa" and s["humidity"][1] == 55


# ---------------------------------------------------------------------------------- values
def test_sentinels_nan_and_counted(tmp_path):
    text = (
        "time,u_30,v_30,w_30,T_30\n"
        "2023-05-01T12:00:00Z,1,2,0.1,20\n"
        "2023-05-01T12:00:01Z,-9999,2,0.1,-99.9\n"
        "2023-05-01T12:00:02Z,NAN,,0.1,20\n"
        "2023-05-01T12:00:03Z,1,2,150.0,20\n"
        "2023-05-01T12:00:04Z,1,2,0.1,nan\n"
    )
    f = read(write(tmp_path, text))
    s = f["wind_truth"]
    assert np.isnan(s["wind_e"][1]) and np.isnan(s["temperature"][1])
    assert np.isnan(s["wind_e"][2]) and np.isnan(s["wind_n"][2]) and np.isnan(s["wind_d"][3])
    assert np.isnan(s["temperature"][4]) and s["wind_e"][4] == 1.0
    info = f.meta.info
    assert info["sentinels"] == {"T_30": 1, "u_30": 1}
    assert info["unreadable"] == {"T_30": 1, "u_30": 1, "v_30": 1}
    assert info["out_of_range"] == {"w_30": 1}
    assert len(s) == 5


def test_bad_lines_and_backwards_time_are_salvaged(tmp_path):
    text = three_heights(8).splitlines()
    text[3] = text[3] + ",9,9"  # too many fields
    text[5] = text[5].replace("00.4Z", "00.1Z")  # time goes back
    f = read(write(tmp_path, "\n".join(text) + "\n"))
    assert f.meta.skipped_records == 1 and len(f["wind_truth"]) == 6
    assert any("wind_truth 1" in w for w in f.meta.warnings)
    assert any("1 lines skipped" in w for w in f.meta.warnings)


def test_parse_times_kinds():
    rel, t0, kind = truth_common.parse_times(["1682942400000", "1682942400100"])
    assert kind == "epoch_ms" and t0 == 1682942400.0
    np.testing.assert_allclose(rel, [0.0, 0.1])
    rel, t0, kind = truth_common.parse_times(["0.0", "0.1", "x"])
    assert kind == "relative" and np.isnan(rel[2])
    rel, t0, kind = truth_common.parse_times(["2023-05-01T12:00:00,5Z", "bad"])
    assert kind == "iso" and t0 == 1682942400.5 and np.isnan(rel[1])


def test_relative_times_give_no_utc_epoch(tmp_path):
    text = "time,u_2,v_2\n0.0,1,1\n0.1,1,1\n"
    f = read(write(tmp_path, text), time_offset=3.0)
    assert f.meta.utc_epoch is None
    assert any("not UTC" in w for w in f.meta.warnings)


# ---------------------------------------------------------------------------------- detect
def test_detect_scores():
    assert tower.detect(TOA5, TOA5.read_bytes()) == 60
    assert tower.detect(Path("x.csv"), three_heights().encode()) == 60
    assert tower.detect(Path("x.csv"), b"time,u,v,w\n2023-05-01T12:00:00Z,1,2,3\n") == 40
    assert tower.detect(Path("x.csv"), b"time,a,b\n1,2,3\n") == 0
    tri = (DATA / "trisonica_capture_iso.txt").read_bytes()
    assert tower.detect(Path("x.txt"), tri) == 0
    assert tower.detect(Path("x"), np.random.default_rng(1).bytes(5000)) == 0
    assert tower.detect(Path("x"), b"") == 0


# ---------------------------------------------------------------------------------- corruption
def corrupt(data: bytes, rng: np.random.Generator) -> bytes:
    op = rng.integers(7)
    b = bytearray(data)
    lines = data.split(b"\n")
    if op == 0:
        return bytes(b[: rng.integers(0, len(b))])
    if op == 1:
        for i in rng.integers(0, len(b), rng.integers(1, 6)):
            b[i] ^= 1 << int(rng.integers(8))
        return bytes(b)
    if op == 2:
        i = int(rng.integers(0, len(b)))
        b[i : i + 12] = rng.bytes(12)
        return bytes(b)
    if op == 3:
        for _ in range(rng.integers(1, 4)):
            if len(lines) > 1:
                del lines[int(rng.integers(len(lines)))]
        return b"\n".join(lines)
    if op == 4:
        i, j = rng.integers(0, len(lines), 2)
        lines.insert(int(i), lines[int(j)])
        return b"\n".join(lines)
    if op == 5:
        i = int(rng.integers(len(lines)))
        lines[i] = lines[i][: rng.integers(0, len(lines[i]) + 1)]
        return b"\n".join(lines)
    return rng.bytes(int(rng.integers(1, 300)))


@pytest.mark.parametrize("which", ["default", "toa5"])
def test_seeded_corruptions(tmp_path, which):
    if which == "default":
        base, kw = three_heights(30).encode(), {}
    else:
        base, kw = TOA5.read_bytes(), {"columns": TOML}
    outcomes = {"flight": 0, "error": 0}
    p = tmp_path / "c.csv"
    for seed in range(120):
        p.write_bytes(corrupt(base, np.random.default_rng(seed)))
        try:
            f = read(p, **kw)
        except LogError:
            outcomes["error"] += 1
            continue
        assert isinstance(f, Flight)
        assert np.all(np.diff(f["wind_truth"].t) > 0)
        outcomes["flight"] += 1
    assert outcomes["flight"] > 50 and outcomes["error"] > 5
