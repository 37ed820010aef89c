"""Tower sonic CSV reader: default naming, TOML mapping (TOA5 + CSAT3), speed/direction,
heights, time columns, sentinels, detection and seeded corruption."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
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


# ---------------------------------------------------------------------------------- streaming
def same_flight(a: Flight, b: Flight) -> None:
    """Every stream's columns (NaN where NaN), units and attrs, and the metadata, equal."""
    assert list(a.streams) == list(b.streams)
    for k, s in a.streams.items():
        assert list(s.columns) == list(b[k].columns), k
        for c in s.columns:
            np.testing.assert_array_equal(s[c], b[k][c], err_msg=f"{k}.{c}")
        assert s.units == b[k].units and s.attrs == b[k].attrs, k
    assert a.meta.warnings == b.meta.warnings
    assert a.meta.info == b.meta.info
    assert a.meta.skipped_records == b.meta.skipped_records
    assert a.meta.utc_epoch == b.meta.utc_epoch or (
        math.isnan(a.meta.utc_epoch) and math.isnan(b.meta.utc_epoch)
    )


def damaged_tower(n: int = 400) -> tuple[bytes, dict]:
    """A two-level CSV with every damage the salvage handles, and what it must read as.

    Each row's values are known from its number; the expected columns, counts and skipped
    lines are worked out here from the damage done to each line, not by any reader code.
    """
    out = ["\ufeff# tower export\n", "\n", "time,u_30,v_30,w_30,u_45,v_45,w_45\n"]
    keep, u30, v45, w30, u45 = [], [], [], [], []
    stamps: list[float] = []
    sentinels = unreadable = out_of_range = skipped = 0
    for i in range(n):
        t = 1682942400 + i / 10
        vals = [
            f"{0.01 * i - 3:.2f}",
            "1.5",
            f"{0.001 * i:.3f}",
            f"{-0.02 * i:.2f}",
            "-2.5",
            "0.25",
        ]
        ok = True
        if i % 17 == 6:
            vals[0] = "-9999"  # a logger's error code
        if i % 19 == 7:
            vals[4] = '"NAN"'  # a TOA5-style missing value
        if i % 23 == 8:
            vals[2] = "150.0"  # no wind blows vertically at 150 m/s
        if i % 41 == 12:
            vals[3] = vals[3][:2] + "\x00" + vals[3][2:]  # a NUL byte: removed, value intact
        cells = [f'"{t:.1f}"' if i % 47 == 14 else f"{t:.1f}", *vals]
        if i % 13 == 4:
            cells = cells[:-1]  # one field short: the line is skipped, and counted
            ok = False
        line = ",".join(cells).encode()
        if i % 43 == 13 and ok:
            line = line.replace(b",-2.5,", b",-2.\xff5,")  # an undecodable byte: unreadable
        if i % 29 == 9 and ok:
            line += b","  # a trailing delimiter is harmless (on a short line: an empty field)
        line += b"\r\n" if i % 7 == 3 else b"\r" if i % 11 == 5 else b"\n"
        if i % 31 == 10:
            line += b"# a comment\n"
        if i % 37 == 11:
            line += b"   \n"
        if i % 53 == 15:
            line += b"!!garbage\n"
            skipped += 1
        out.append(line)
        if not ok:
            skipped += 1
            continue
        keep.append(i)
        stamps.append(t)
        u30.append(math.nan if vals[0] == "-9999" else float(vals[0]))
        sentinels += vals[0] == "-9999"
        w = float(vals[2])
        out_of_range += w > 100
        w30.append(math.nan if w > 100 else w)
        bad45 = vals[4] == '"NAN"' or i % 43 == 13
        unreadable += bad45
        v45.append(math.nan if bad45 else -2.5)
        u45.append(float(vals[3].replace("\x00", "")))
    data = b"".join(x if isinstance(x, bytes) else x.encode() for x in out)
    expect = {
        "t": np.round(np.array(stamps) - stamps[0], 1),
        "u30": np.array(u30),
        "w30": np.array(w30),
        "u45": np.array(u45),
        "v45": np.array(v45),
        "counts": {
            "sentinels": {"u_30": sentinels},
            "unreadable": {"v_45": unreadable},
            "out_of_range": {"w_30": out_of_range},
        },
        "skipped": skipped,
        "rows": len(keep),
    }
    return data, expect


@pytest.mark.parametrize("chunk", [150, 1000, 1 << 18])
def test_damaged_file_reads_the_same_in_any_chunks(tmp_path, monkeypatch, chunk):
    """The file is read a chunk of lines at a time (memory bounded); every damage is salvaged
    as before whatever the chunk boundaries cut (lines, CRLF pairs, a multibyte character's
    neighbours): values, NaN and their counts, the skipped lines, the warnings."""
    data, ex = damaged_tower()
    p = tmp_path / "tower.csv"
    p.write_bytes(data)
    monkeypatch.setattr(truth_common, "CHUNK_BYTES", chunk)
    f = read(p)
    lo, hi = f["wind_truth"], f["wind_truth_1"]
    assert len(lo) == len(hi) == ex["rows"]
    np.testing.assert_array_equal(lo.t, ex["t"])
    np.testing.assert_array_equal(lo["raw_u"], ex["u30"])  # NaN where the code -9999 was
    np.testing.assert_array_equal(lo["wind_e"], ex["u30"])
    np.testing.assert_array_equal(lo["wind_d"], -ex["w30"])
    np.testing.assert_array_equal(hi["wind_e"], ex["u45"])
    np.testing.assert_array_equal(hi["wind_n"], ex["v45"])
    assert f.meta.utc_epoch == 1682942400.0
    for kind, counts in ex["counts"].items():
        assert f.meta.info[kind] == counts, kind
    assert f.meta.skipped_records == ex["skipped"]
    assert f.meta.warnings[0] == f"{ex['skipped']} lines skipped (not 7 fields as the header)"
    n = ex["counts"]["sentinels"]["u_30"]
    assert f"{n} error values (-99.x, -9999 ...) set to NaN (per column: u_30 {n})" in (
        f.meta.warnings
    )


def test_line_chunks_are_the_lines_of_the_whole_text(tmp_path, monkeypatch):
    """Chunks of 1 to 9 bytes end inside lines, between the CR and LF of a pair, beside NUL
    bytes and multibyte or undecodable characters: the lines are those of the whole text."""
    data, _ = damaged_tower(120)
    data = data.replace(b"1.5,", "1.5\u00e9,".encode(), 5) + b"\r\x00\n\xe2\x82\nlast"
    p = tmp_path / "x.csv"
    p.write_bytes(data)
    want = truth_common.split_lines(truth_common.read_text(p))
    for size in range(1, 10):
        monkeypatch.setattr(truth_common, "CHUNK_BYTES", size)
        chunks = truth_common.LineChunks(p)
        assert [ln for c in chunks for ln in c] == want, size
        assert not chunks.ended
    p.write_bytes(data + b"\r\n \t")
    chunks = truth_common.LineChunks(p)
    assert [ln for c in chunks for ln in c][-2:] == ["last", " \t"] and chunks.ended


BLANKS = "# logger\nDate Time u_10 v_10 w_10\n" + "".join(
    f"2023-05-01 14:{i // 600:02d}:{i // 10 % 60:02d}.{i % 10} {i % 9 - 4} 2.{i} "
    f"{'-99.9' if i % 31 == 3 else '0.5'}\n"
    for i in range(900)
)
EPOCHS = "time;speed_2p5;dir_2p5\n" + "".join(
    f"{1682942400 + i * 0.25};{i % 7};{(i * 37) % 360}\n" for i in range(700)
)


@pytest.mark.parametrize(
    "name, text, mapping",
    [
        ("toa5", None, None),
        ("survey", None, None),
        ("blanks", BLANKS, 'time = ["Date", "Time"]\nutc_offset = 2.0\n'),
        ("epochs", EPOCHS, None),
    ],
)
def test_chunking_changes_nothing(tmp_path, monkeypatch, name, text, mapping):
    """Small chunks (some 40, each ending inside a line) read exactly as the whole file in
    one chunk (what the reader did before it streamed): stamps of every kind against one
    reference stamp (TOA5 ISO on a clock 2 h ahead, epoch seconds of 1 and 2 decimals), TOA5
    headers, blank-separated fields, Date + Time columns."""
    p = {"toa5": TOA5, "survey": ROOT / "sample_logs" / "fixedwing_survey_tower.csv"}.get(name)
    p = p or write(tmp_path, text)
    opts = {"columns": TOML} if name == "toa5" else {}
    if mapping:
        opts["columns"] = write(tmp_path, mapping, "m.toml")
    monkeypatch.setattr(truth_common, "CHUNK_BYTES", 1 << 30)
    whole = read(p, **opts)
    monkeypatch.setattr(truth_common, "CHUNK_BYTES", p.stat().st_size // 40)  # some 40 chunks
    same_flight(read(p, **opts), whole)
    if name == "blanks":  # 14:00 on a clock 2 h ahead of UTC
        assert whole.meta.utc_epoch == 1682942400.0
        np.testing.assert_array_equal(whole["wind_truth"].t[:3], [0.0, 0.1, 0.2])
        assert whole.meta.info["sentinels"] == {"w_10": len(range(3, 900, 31))}
    if name == "epochs":
        np.testing.assert_array_equal(whole["wind_truth"].t, 0.25 * np.arange(700))


def big_tower(path: Path, n: int, toa5: bool) -> Path:
    """``n`` 10 Hz records: two levels with epoch stamps, or a TOA5 CSAT3 table."""
    rng = np.random.default_rng(3)
    v = rng.normal(0.0, 3.0, (n, 6)).round(3)
    if toa5:
        head = (
            '"TOA5","CR3000","CR3000","1","Std.11","CPU:x.CR3","1","ts"\n'
            '"TIMESTAMP","RECORD","Ux","Uy","Uz","Ts","diag_csat"\n'
            '"TS","RN","m/s","m/s","m/s","C","unitless"\n'
            '"","","Smp","Smp","Smp","Smp","Smp"\n'
        )
        base = np.datetime64("2023-05-01T12:00:00.0")
        ts = (base + np.arange(n) * np.timedelta64(100, "ms")).astype(str)
        rows = [
            f'"{ts[i].replace("T", " ")}",{i},{r[0]},{r[1]},{r[2]},{20 + r[3]:.2f},0'
            for i, r in enumerate(v)
        ]
    else:
        head = "time,u_30,v_30,w_30,u_45,v_45,w_45\n"
        rows = [
            f"{1682942400 + i / 10:.1f},{r[0]},{r[1]},{r[2]},{r[3]},{r[4]},{r[5]}"
            for i, r in enumerate(v)
        ]
    path.write_text(head + "\n".join(rows) + "\n")
    return path


CSAT3 = """time = "TIMESTAMP"
[[level]]
x = "Ux"
y = "Uy"
z = "Uz"
bearing = 270.0
temperature = "Ts"
keep = ["diag_csat"]
"""


@pytest.mark.parametrize("toa5", [False, True])
def test_memory_is_bounded_by_three_times_the_file(tmp_path, toa5):
    """Issue 17: peak traced memory <= 3 x the file size (a 300k-line, 15.6 MB two-level
    CSV took 10-12 x when the whole text and a Python string per line were held; now 2.7 x,
    of which the Flight's own 13 columns are 2 x)."""
    import tracemalloc

    n = 60_000
    p = big_tower(tmp_path / "big.csv", n, toa5)
    size = p.stat().st_size
    kw = {"columns": write(tmp_path, CSAT3, "csat3.toml")} if toa5 else {}
    small = big_tower(tmp_path / "small.csv", 50, toa5)
    tower.read(small, **kw)  # imports (pandas ...) are not the reader's memory
    tracemalloc.start()
    try:
        f = tower.read(p, **kw)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    s = f["wind_truth"]
    assert len(s) == n and f.meta.skipped_records == 0
    np.testing.assert_allclose(s.t, 0.1 * np.arange(n), atol=1e-6)
    assert f.meta.utc_epoch == 1682942400.0
    assert peak <= 3 * size, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB file"
