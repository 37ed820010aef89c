"""Paparazzi log-plotter CSV export, built here from a real .data in the exporter's layout."""

from __future__ import annotations

import calendar
import math
import random
import shutil
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from conftest import real_log
from windcli import io
from windcli.errors import LogError
from windcli.io import paparazzi, paparazzi_csv

DELFT = "paparazzi/tudelft_2020/20_06_02__14_19_30.data"
MURET = "paparazzi/2005_muret/test"
START = calendar.timegm((2020, 6, 2, 14, 19, 30, 0, 0, 0))

FIELDS = {
    "GPS": "mode utm_east utm_north course alt speed climb week itow utm_zone".split(),
    "ATTITUDE": ["phi", "psi", "theta"],
    "AIR_DATA": ["pressure", "diff_p", "temp", "qnh", "amsl_baro", "airspeed", "tas"],
    "WIND_INFO_RET": ["flags", "east", "north", "up", "airspeed"],
    "ACTUATORS": ["values"],
    "ESTIMATOR": ["z", "z_dot"],
}


def export_csv(
    data, out, fields, *, period=0.05, sep="\t", log_date=0.0, defs=None, ac=None, units=None
) -> int:
    """Write what sw/logalizer/export.ml writes for a periodic export of ``fields``.

    A row at every multiple of ``period`` from the first message, holding the last value of
    each field received before that time; rows only once every field has a value; ``Time``
    as %.3f, ``UTC`` as %02d:%02d:%2.3f of log_date + t.
    """
    defs = defs or paparazzi.bundled_definitions()
    units = units or {}
    cols = [(m, f) for m, fs in fields.items() for f in fs]
    last: dict = {}
    head = "".join(
        f"{sep}{m}:{f}" + (f"({units[m, f]})" if (m, f) in units else "") for m, f in cols
    )
    rows = ["Time" + sep + "UTC" + head]
    t0, k, step = None, 0, round(period * 1000)
    for line in Path(data).read_text().splitlines():
        p = line.split()
        if len(p) < 3 or (ac is not None and p[1] != str(ac)):
            continue
        t = float(p[0])
        t0 = round(t * 1000) if t0 is None else t0
        # grid times in whole ms, so that "a message at the row time comes after the row"
        # holds exactly
        while t >= (t0 + k * step) / 1000:
            tr = (t0 + k * step) / 1000
            k += 1
            if all(c in last for c in cols):
                x = log_date + tr
                tm = time.gmtime(x)
                # the exporter's Printf "%02d:%02d:%2.3f": seconds not zero-padded
                utc = f"{tm.tm_hour:02d}:{tm.tm_min:02d}:{tm.tm_sec + x % 1:2.3f}"
                rows.append(f"{tr:.3f}{sep}{utc}" + "".join(sep + last[c] for c in cols))
        md = defs.get(p[2])
        if p[2] in fields and md is not None and len(p) - 3 == len(md.fields):
            for fd, v in zip(md.fields, p[3:], strict=True):
                last[(p[2], fd.name)] = v
    Path(out).write_text("\n".join(rows) + "\n")
    return len(rows) - 1


def message_lines(data: Path, msg: str, ac: int | None = None):
    """(t, fields) of every line of one message, in file order."""
    out = []
    for line in data.read_text().splitlines():
        p = line.split()
        if len(p) >= 3 and p[2] == msg and (ac is None or p[1] == str(ac)):
            out.append((float(p[0]), p[3:]))
    return out


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    data = real_log(DELFT)
    csv = tmp_path_factory.mktemp("csv") / "20_06_02__14_19_30.csv"
    n = export_csv(data, csv, FIELDS, log_date=START)
    assert n > 4000
    return io.read(data), io.read(csv), data, csv


def test_detected_as_csv(pair):
    _, _, data, csv = pair
    head = csv.read_bytes()[:65536]
    assert paparazzi_csv.detect(csv, head) == 85
    assert paparazzi.detect(csv, head) == 0
    assert paparazzi_csv.detect(data, data.read_bytes()[:65536]) == 0
    assert io.detect(csv) == "paparazzi-csv"


def test_same_streams_as_the_data_reader(pair):
    fd, fc, _, _ = pair
    assert set(fc.streams) == {"gps", "attitude", "baro", "actuators", "wind_onboard", "estimator"}
    assert set(fc.streams) <= set(fd.streams)
    for name, s in fc.streams.items():
        # GPS_SOL (num_sats, p_acc, s_acc on the .data gps stream) was not exported
        extra = {"num_sats", "p_acc", "s_acc"} if name == "gps" else set()
        assert list(s.columns) == [c for c in fd[name].columns if c not in extra]
        assert s.units == {k: u for k, u in fd[name].units.items() if k not in extra}
    assert fc.meta.info["definitions"] == paparazzi.BUNDLED_LABEL
    assert fc.meta.info["export_period_s"] == pytest.approx(0.05, abs=1e-6)
    assert fc.meta.origin == fd.meta.origin
    assert fc.meta.vehicle_type == "fixedwing"
    assert any(
        w.startswith("vehicle type 'fixedwing' is a guess from the message names")
        and "an export names no airframe" in w
        for w in fc.meta.warnings
    )


def test_samples_are_the_data_messages_seen_through_the_export(pair):
    """Each CSV sample is the last message before its row time, with identical values."""
    fd, fc, data, csv = pair
    for name, msg in (("gps", "GPS"), ("attitude", "ATTITUDE"), ("estimator", "ESTIMATOR")):
        sc, sd = fc[name], fd[name]
        lines = message_lines(data, msg)
        lt = np.array([t for t, _ in lines])
        j = np.searchsorted(lt, sc.t, side="left") - 1
        assert (j >= 0).all()
        # the row time is at most one export period after the message (but for the first
        # row, written only once every exported field had a value)
        lag = (sc.t - lt[j])[1:]
        assert np.all(lag > 0) and np.all(lag <= 0.0505)
        # the same values as the .data reader gives for that message (where its time is kept)
        jd = np.searchsorted(sd.t, lt[j])
        hit = (jd < len(sd)) & (sd.t[np.minimum(jd, len(sd) - 1)] == lt[j])
        # a message sharing its time stamp with the one before: the reader kept the first of
        # the two, the export shows the second
        hit &= (j == 0) | (lt[j] != lt[np.maximum(j - 1, 0)])
        assert hit.mean() > 0.9
        for col in sc.columns:
            if col == "t":
                continue
            a, b = sc[col][hit], sd[col][jd[hit]]
            assert np.array_equal(a, b, equal_nan=True), (name, col)
        # one sample per row whose held values differ from the row before, counted here
        # from the rows' times and the .data lines
        rows_t = np.array([float(r.split("\t", 1)[0]) for r in csv.read_text().splitlines()[1:]])
        held = [tuple(lines[i][1]) for i in np.searchsorted(lt, rows_t, side="left") - 1]
        expect = 1 + sum(a != b for a, b in zip(held[1:], held[:-1], strict=True))
        assert len(sc) == expect <= len(lines)


def test_held_values_are_not_new_samples(pair):
    _, fc, _, csv = pair
    n_rows = sum(1 for _ in csv.open()) - 1
    for s in fc.streams.values():
        assert len(s) < n_rows
        v = np.column_stack([s[c] for c in s.columns if c != "t"])
        same = np.all((v[1:] == v[:-1]) | (np.isnan(v[1:]) & np.isnan(v[:-1])), axis=1)
        assert not same.any(), s.name
    # all-zero WIND_INFO_RET: one sample, not one per row
    assert len(fc["wind_onboard"]) == 1
    assert "log-plotter export" in fc["gps"].attrs["sampling"]


def test_gps_values_and_utc(pair):
    fd, fc, _, _ = pair
    gps = fc["gps"]
    i = int(np.flatnonzero(gps.t > 132.045)[0])  # the row after "132.045 ... GPS 3 59416938 ..."
    assert gps["lat"][i] == pytest.approx(51.98985, abs=1e-5)
    assert gps["alt"][i] == pytest.approx(346.873)
    assert gps["gps_week"][i] == 2109
    # GPS week/itow win over the UTC column; samples are late by up to 50 ms
    assert fc.meta.info["utc_epoch_source"] == "GPS week and time of week"
    assert fc.meta.utc_epoch == pytest.approx(fd.meta.utc_epoch, abs=0.06)


def test_utc_column_and_file_name_date(tmp_path):
    csv = tmp_path / "20_06_02__14_19_30.csv"
    export_csv(real_log(DELFT), csv, {"ATTITUDE": ["phi", "psi", "theta"]}, log_date=START)
    f = io.read(csv)
    assert f.meta.info["utc_epoch_source"] == "UTC column and the file name's date"
    assert f.meta.utc_epoch == pytest.approx(START, abs=0.002)
    other = tmp_path / "flight.csv"
    shutil.copy(csv, other)
    g = io.read(other)
    assert g.meta.utc_epoch is None
    assert g.meta.info["utc_time_of_day_at_t0_s"] == pytest.approx(START % 86400, abs=0.002)


def test_semicolon_separator_and_header_units(tmp_path):
    csv = tmp_path / "s.csv"
    export_csv(real_log(DELFT), csv, {"GPS": FIELDS["GPS"]}, sep=";", units={("GPS", "alt"): "cm"})
    assert paparazzi_csv.detect(csv, csv.read_bytes()) == 80
    gps = io.read(csv)["gps"]
    i = int(np.flatnonzero(gps.t > 132.045)[0])
    assert gps["alt"][i] == pytest.approx(3468.73)  # the header said cm


def test_old_flight_with_its_log_as_definitions(tmp_path):
    """A 2005 export: GPS alt was in cm then; the .log's protocol says so."""
    log = real_log(MURET + ".log")
    defs = paparazzi.definitions_from_file(log)
    csv = tmp_path / "muret.csv"
    fields = {"GPS": "mode utm_east utm_north course alt speed climb itow utm_zone".split()}
    export_csv(real_log(MURET + ".data"), csv, fields, defs=defs, ac=9, period=0.1)
    f = io.read(csv, definitions=log)
    assert f.meta.info["definitions"] == "definitions option: test.log"
    gps = f["gps"]
    i = int(np.flatnonzero(gps.t > 897.26)[0])
    assert gps["alt"][i] == pytest.approx(713.71)
    assert gps["lat"][i] == pytest.approx(47.482, abs=0.001)
    bundled = io.read(csv)["gps"]  # today's units would read mm: ten times too low
    assert bundled["alt"][i] == pytest.approx(71.371)


def test_geo_columns_only(tmp_path):
    csv = tmp_path / "geo.csv"
    csv.write_text(
        "Time\tUTC\tGPS_lat(deg)\tGPS_long(deg)\tATTITUDE:phi\n"
        "1.000\t12:00:1.000\t52.000000000\t4.300000000\t0.1\n"
        "1.050\t12:00:1.050\t52.000000000\t4.300000000\t0.2\n"
        "1.100\t12:00:1.100\t52.000010000\t4.300000000\t0.2\n"
    )
    f = io.read(csv)
    assert list(f["gps"]["lat"]) == [52.0, 52.00001]
    assert list(f["attitude"]["roll"]) == [0.1, 0.2]


def test_bad_input(tmp_path):
    p = tmp_path / "h.csv"
    p.write_text("Time\tUTC\tATTITUDE:phi\n")
    with pytest.raises(LogError, match="no data rows"):
        io.read(p, format="paparazzi-csv")
    p.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(LogError, match="not a Paparazzi log-plotter export"):
        io.read(p, format="paparazzi-csv")
    p.write_text("Time\tUTC\tNAVIGATION:cur_block\n1.0\t00:00:1.000\t3\n")
    with pytest.raises(LogError, match="no column windcli can turn into a stream"):
        io.read(p, format="paparazzi-csv")
    p.write_text(
        "Time\tUTC\tATTITUDE:phi\tATTITUDE:psi\tATTITUDE:theta\n"
        "1.0\t00:00:1.000\t0.1\t0.2\t0.3\n"
        "1.1\t00:00:1.100\t0.1\tx\t0.3\n"  # unreadable cell: not a sample
        "1.2\t00:00:1.200\t0.1\t0.2\n"  # a cell missing
        "zz\t00:00:1.300\t0.5\t0.2\t0.3\n"  # bad time
        "1.4\t00:00:1.400\t0.5\t0.2\t0.3\t9\n"  # a column too many
        "1.5\t00:00:1.500\t0.6\t0.2\t0.3\n"
    )
    f = io.read(p, format="paparazzi-csv")
    assert list(f["attitude"].t) == [1.0, 1.5]
    assert f.meta.skipped_records == 4
    assert any("2 rows with a bad time" in w for w in f.meta.warnings)


def test_corrupted_exports(tmp_path):
    src = tmp_path / "src.csv"
    export_csv(real_log(DELFT), src, FIELDS, log_date=START)
    lines = src.read_bytes().split(b"\n")[:400]
    rng = random.Random(99)
    outcomes = Counter()
    p = tmp_path / "c.csv"
    for _ in range(220):
        cur = list(lines)
        kind = rng.randrange(5)
        if kind == 0:
            for _ in range(rng.randint(1, 20)):
                del cur[rng.randrange(len(cur))]
        elif kind == 1:
            for _ in range(rng.randint(1, 20)):
                i = rng.randrange(len(cur))
                cur.insert(rng.randrange(len(cur)), cur[i])
        blob = bytearray(b"\n".join(cur))
        if kind == 2:
            for _ in range(rng.randint(1, 50)):
                blob[rng.randrange(len(blob))] = rng.choice(b"0123456789.-,:;\t\n\"'xN/A ")
        elif kind == 3:
            for _ in range(rng.randint(1, 50)):
                blob[rng.randrange(len(blob))] = rng.randrange(256)
        elif kind == 4:
            blob = blob[: rng.randrange(1, len(blob))]
        p.write_bytes(bytes(blob))
        try:
            io.read(p, format="paparazzi-csv")
            outcomes["flight"] += 1
        except LogError as e:
            assert "unexpected decoding failure" not in str(e), str(e)
            outcomes["error"] += 1
    assert sum(outcomes.values()) == 220
    assert outcomes["flight"] > 150


# ---------------------------------------------------------------- a GPS without altitude or fix
def gps_export(path: Path, *, geo=True, utm=False, climb=True, baro=False) -> dict:
    """An export whose GPS message has speed, course (and climb) but no alt and no mode.

    20 Hz rows; a new GPS message every 0.25 s (held in between), course turning 10 deg per
    message at 20 m/s, climbing 1.5 m/s for 10 s then sinking 1 m/s; AIR_DATA pressure
    falling 12 Pa/m of height when ``baro``; attitude and airspeed (for the wind triangle).
    Returns the GPS messages written (t of the row
    first showing each, and its raw fields).
    """
    from windcli import geometry

    cols = ["Time", "UTC"]
    cols += ["GPS_lat(deg)", "GPS_long(deg)"] if geo else []
    cols += ["GPS:utm_east", "GPS:utm_north", "GPS:utm_zone"] if utm else []
    cols += ["GPS:course", "GPS:speed"] + (["GPS:climb"] if climb else [])
    cols += ["AIR_DATA:pressure"] if baro else []
    cols += ["ATTITUDE:phi", "ATTITUDE:psi", "ATTITUDE:theta", "AIRSPEED:airspeed"]
    rows = ["\t".join(cols)]
    sent = {"t": [], "course": [], "speed": [], "climb": [], "lat": [], "lon": []}
    east, north, h = 594169.0, 5760797.0, 0.0  # UTM zone 31, Delft
    for k in range(400):
        t = 100.0 + 0.05 * k
        if k % 5 == 0:  # a GPS message
            j = k // 5
            course = (100 * j) % 3600  # decideg
            speed, cl = 2000, (150 if t < 110 else -100)  # cm/s
            c = math.radians(course / 10)
            north += 20 * math.cos(c) * 0.25
            east += 20 * math.sin(c) * 0.25
            lat, lon = (float(v) for v in geometry.utm_to_geodetic(east, north, 31))
            for key, v in zip(sent, (t, course, speed, cl, lat, lon), strict=True):
                sent[key].append(v)
        h += (1.5 if t < 110 else -1.0) * 0.05
        row = [f"{t:.3f}", f"12:00:{t - 60:.3f}"]
        row += [f"{lat:.9f}", f"{lon:.9f}"] if geo else []
        row += [f"{east * 100:.0f}", f"{north * 100:.0f}", "31"] if utm else []
        row += [str(course), str(speed)] + ([str(cl)] if climb else [])
        row += [f"{95000 - 12 * h:.1f}"] if baro else []
        row += ["0.1", f"{c:.4f}", "0.05", f"{18 + 0.001 * k:.3f}"]
        rows.append("\t".join(row))
    path.write_text("\n".join(rows) + "\n")
    return {k: np.array(v) for k, v in sent.items()}


def test_gps_without_alt_and_mode_uses_velocity_and_integrated_climb(tmp_path):
    from windcli.filters.runner import lacking

    csv = tmp_path / "nofix.csv"
    sent = gps_export(csv)
    f = io.read(csv)
    gps = f["gps"]
    assert len(gps) == len(sent["t"]) == 80
    assert np.allclose(gps.t, sent["t"])
    c = np.radians(sent["course"] / 10)
    assert np.allclose(gps["vel_n"], 20 * np.cos(c)) and np.allclose(gps["vel_e"], 20 * np.sin(c))
    assert np.allclose(gps["vel_d"], -sent["climb"] / 100)
    assert np.allclose(gps["lat"], sent["lat"], atol=1e-9)
    # alt: trapezoids of the climb between GPS messages, 0 at the first
    h = [0.0]
    for k in range(1, len(sent["t"])):
        dt = sent["t"][k] - sent["t"][k - 1]
        h.append(h[-1] + 0.5 * (sent["climb"][k] + sent["climb"][k - 1]) / 100 * dt)
    assert np.allclose(gps["alt"], h)
    assert gps["alt"][39] == pytest.approx(1.5 * 9.75)  # 10 s at 1.5 m/s, to the 40th message
    assert np.allclose(gps["pos_d"], -np.array(h), atol=0.01)
    assert gps.attrs["alt_source"] == "integrated GPS climb (vel_d)"
    assert f.meta.origin["alt"] == 0.0
    w = f.meta.warnings
    assert not any("3-D fix" in x for x in w), w
    assert any("no fix-mode field (mode)" in x for x in w)
    assert any("no altitude field" in x and "integrated from the GPS climb" in x for x in w)
    assert lacking(f, "gps") is None


def test_gps_without_alt_estimate_runs(tmp_path):
    import pandas as pd
    from click.testing import CliRunner

    from windcli.cli import main

    csv = tmp_path / "nofix.csv"
    gps_export(csv)
    out = tmp_path / "est"
    r = CliRunner().invoke(main, ["estimate", str(csv), "--filter", "triangle", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "KeyError" not in r.output and "internal error" not in r.output
    est = pd.read_parquet(out / "triangle.parquet")
    assert len(est) > 100 and np.isfinite(est["wind_n"]).mean() > 0.9


def test_gps_utm_without_alt_or_climb_takes_the_barometer(tmp_path):
    csv = tmp_path / "baro.csv"
    sent = gps_export(csv, geo=False, utm=True, climb=False, baro=True)
    f = io.read(csv)
    gps = f["gps"]
    assert np.allclose(gps["lat"], sent["lat"], atol=1e-6)
    assert "vel_d" not in gps and np.allclose(gps["ground_speed"], 20.0)
    # the ISA pressure altitude of the baro stream, interpolated onto the GPS times
    b = f["baro"]
    isa = (1 - (b["pressure"] / 101325.0) ** (1 / 5.25588)) / 2.25577e-5
    assert np.allclose(gps["alt"], np.interp(gps.t, b.t, isa))
    assert isa[0] == pytest.approx(540.4, abs=0.5)  # 95000 Pa
    # 1 Pa ~ 0.088 m there: 12 Pa/m of height -> about 1.06 m per m climbed
    assert gps["alt"][39] - gps["alt"][0] == pytest.approx(1.06 * 1.5 * 9.75, rel=0.02)
    assert gps.attrs["alt_source"] == "baro stream"
    assert any("no altitude field" in x and "pressure altitude" in x for x in f.meta.warnings)


def test_gps_without_any_height_leaves_alt_out(tmp_path):
    from click.testing import CliRunner

    from windcli.cli import main
    from windcli.filters.runner import lacking

    csv = tmp_path / "flat.csv"
    gps_export(csv, climb=False)
    f = io.read(csv)
    assert "alt" not in f["gps"] and "pos_d" not in f["gps"]
    assert np.allclose(f["gps"]["ground_speed"], 20.0)
    assert any("no altitude, no climb and no barometer" in x for x in f.meta.warnings)
    assert lacking(f, "gps") == "gps (no alt)"
    r = CliRunner().invoke(main, ["estimate", str(csv), "--filter", "triangle", "-o", "e"])
    assert r.exit_code == 2 and "gps (no alt)" in r.output and "KeyError" not in r.output
