"""Hostile input to the outputs (issue 17): dates, bounded metadata, concurrent and forced
writes, symlinked and unwritable outputs, crafted flight folders, the pyarrow pin."""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from pathlib import Path

import numpy as np
import pyarrow
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from packaging.requirements import Requirement
from packaging.version import Version

from windcli.cli import main
from windcli.flight import Flight, FlightMeta, Stream, bounded
from windcli.ingest import format_summary

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ item 14: the pyarrow pin
def test_pyarrow_pin_excludes_cve_2023_47248():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (req,) = [Requirement(d) for d in deps if Requirement(d).name == "pyarrow"]
    # 14.0.0 deserialises arbitrary Python objects from Parquet metadata; 14.0.1 fixed it
    assert not req.specifier.contains("14.0.0")
    assert req.specifier.contains("14.0.1")
    assert req.specifier.contains(pyarrow.__version__)
    assert Version(pyarrow.__version__) >= Version("14.0.1")


# ------------------------------------------------------------------ helpers
SAMPLE_LOG = ROOT / "sample_logs" / "fixedwing_survey.log"
SAMPLE_DATA = ROOT / "sample_logs" / "fixedwing_survey.data"


def run(*args):
    """``windcli ARGS`` through click's CliRunner (stderr is in ``output``)."""
    return CliRunner().invoke(main, [os.fspath(a) for a in args])


def error_lines(result) -> list[str]:
    """The output's ``windcli: error:`` lines; no traceback allowed."""
    assert "Traceback" not in result.output, result.output
    return [ln for ln in result.output.splitlines() if ln.startswith("windcli: error:")]


def paparazzi_log(folder: Path, stem: str, **attrs: str) -> Path:
    """A short Paparazzi .log + .data pair (9 s of the sample) with ``.log`` attributes set.

    ``time_of_day`` replaces the configuration's, any other keyword the ``<aircraft>``
    element's attribute of that name (``airframe`` becomes ``info["airframe_file"]``).
    """
    folder.mkdir(parents=True, exist_ok=True)
    lines = SAMPLE_DATA.read_text().splitlines()[:3000]
    (folder / f"{stem}.data").write_text("\n".join(lines) + "\n")
    log = SAMPLE_LOG.read_text()
    log = re.sub(r'data_file="[^"]*"', f'data_file="{stem}.data"', log, count=1)
    if "time_of_day" in attrs:
        tod = attrs.pop("time_of_day")
        log = re.sub(r'time_of_day="[^"]*"', f'time_of_day="{tod}"', log, count=1)
    for k, v in attrs.items():
        attr = re.compile(rf'(<aircraft\b[^>]*?\s{k}=")[^"]*"')
        log = attr.sub(lambda m, v=v: f'{m[1]}{v}"', log, count=1)
    (folder / f"{stem}.log").write_text(log)
    return folder / f"{stem}.log"


def make_flight(seed: int = 0, n: int = 200) -> Flight:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    imu = Stream("imu", {"t": t, "gyro_x": rng.normal(size=n)}, attrs={"instance": 0})
    meta = FlightMeta(format="dataflash", utc_epoch=1.6e9, info={"firmware": "x"})
    return Flight({"imu": imu}, meta)


def rewrite_parquet(path: Path, meta=None, stream=None, columns=None) -> None:
    """Rewrite one stream file of a flight folder as a crafted one would be.

    ``meta(dict) -> dict`` edits the flight metadata, ``stream(dict) -> dict`` the stream's,
    ``columns(dict) -> dict`` the columns (name -> numpy array).
    """
    table = pq.read_table(path)
    md = dict(table.schema.metadata)
    if meta is not None:
        md[b"windcli.flight"] = json.dumps(meta(json.loads(md[b"windcli.flight"])))
    if stream is not None:
        md[b"windcli.stream"] = json.dumps(stream(json.loads(md[b"windcli.stream"])))
    cols = {c: table.column(c).to_numpy() for c in table.column_names}
    if columns is not None:
        cols = columns(cols)
    pq.write_table(pa.table(cols).replace_schema_metadata(md), path)


# ------------------------------------------------------------------ item 2: extreme dates
def test_extreme_time_of_day_is_a_warning_and_every_file_is_ingested(tmp_path):
    logs = [
        paparazzi_log(tmp_path, "far", time_of_day="1e12"),  # year 33658
        paparazzi_log(tmp_path, "overflow", time_of_day="1e300"),
        paparazzi_log(tmp_path, "fine"),
    ]
    r = run("ingest", *logs, "-o", tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert error_lines(r) == []
    assert r.output.count("is not between 1980 and 2100") == 2
    for stem in ("far", "overflow"):
        f = Flight.read(tmp_path / "out" / stem)
        assert f.meta.utc_epoch is None
        assert any("not between 1980 and 2100" in w for w in f.meta.warnings)
        assert len(f["imu"]) > 800  # the data are read all the same
    assert Flight.read(tmp_path / "out" / "fine").meta.utc_epoch == 1496741760.0
    assert "UTC start 2017-06-06 09:36:00" in r.output


@pytest.mark.parametrize(
    "value", [1e12, 1e300, -1.0, 0.0, math.nan, math.inf, "2024-01-01", True, [1.7e9]]
)
def test_utc_epoch_outside_1980_2100_or_not_a_number_is_not_used(value):
    m = FlightMeta(utc_epoch=value)
    assert m.utc_epoch is None and len(m.warnings) == 1
    m2 = FlightMeta(utc_epoch=1.7e9)
    m2.utc_epoch = value  # as the readers assign it
    assert m2.utc_epoch is None and m2.warnings == m.warnings
    assert FlightMeta(utc_epoch=np.float32(1.7e9)).utc_epoch == pytest.approx(1.7e9, rel=1e-6)
    assert FlightMeta(utc_epoch=None).warnings == []


def test_summary_of_a_start_time_out_of_range_does_not_crash():
    # utc_epoch is a fine date, but the stream's clock starts 3e7 years later
    f = Flight({"late": Stream("late", {"t": [1e15, 1e15 + 1]})}, FlightMeta(utc_epoch=1.6e9))
    text = format_summary(f, "x")
    assert "UTC start out of range" in text


def test_tower_utc_offset_beyond_a_day_is_refused(tmp_path):
    csv = tmp_path / "tower.csv"
    csv.write_text("time,u,v,w\n2017-06-06 09:36:00.0,1,2,0\n2017-06-06 09:36:00.1,1,2,0\n")
    args = ("info", csv, "--format", "tower", "--columns", tmp_path / "m.toml", "--height", "10")
    for value in ("1e300", "1e306", "25", "nan"):
        (tmp_path / "m.toml").write_text(f"utc_offset = {value}\n")
        r = run(*args)
        assert r.exit_code == 2, r.output
        (line,) = error_lines(r)
        assert "m.toml: utc_offset must be hours between -24 and 24" in line
    (tmp_path / "m.toml").write_text("utc_offset = 2.0\n")
    r = run(*args)
    assert r.exit_code == 0 and "UTC start 2017-06-06 07:36:00" in r.output


def test_flight_folder_with_nan_utc_epoch_reads_without_it(tmp_path):
    out = make_flight().write(tmp_path / "flight")
    rewrite_parquet(out / "imu.parquet", meta=lambda m: {**m, "utc_epoch": math.nan})
    r = run("info", out)
    assert r.exit_code == 0, r.output
    assert "UTC start" not in r.output and "no UTC time used" in r.output
    assert Flight.read(out).meta.utc_epoch is None


# ------------------------------------------------------------------ item 5: bounded metadata
def test_huge_log_attribute_is_cut_in_every_stream_file(tmp_path):
    big = "A" * (2 << 20)  # 2 MB; the 200 MB made 3.3 GB of output
    log = paparazzi_log(tmp_path, "big", airframe=big)
    r = run("ingest", log, "-o", tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert "metadata cut to 64 KB per text" in r.output
    assert "info.airframe_file cut from 2097152 characters" in r.output
    out = tmp_path / "out" / "big"
    files = sorted(out.glob("*.parquet"))
    assert len(files) >= 5
    for p in files:  # each file carries the metadata once: 64 KB, not 2 MB
        assert 64 << 10 < len(pq.read_schema(p).metadata[b"windcli.flight"]) < 100 << 10
    f = Flight.read(out)
    assert f.meta.info["airframe_file"] == "A" * 65536
    assert max(len(ln) for ln in r.output.splitlines()) < 1000
    r2 = run("info", out)
    assert r2.exit_code == 0 and max(len(ln) for ln in r2.output.splitlines()) < 1000


def test_bounded_cuts_texts_and_keys_and_deep_nesting():
    notes = []
    deep = [0]
    for _ in range(40):
        deep = [deep]
    value = {"a": "x" * 70000, "y" * 70000: 1, "deep": deep, "n": 3.5, "ok": ["s", None]}
    b = bounded(value, "info", notes)
    assert b["a"] == "x" * 65536 and b["y" * 65536] == 1 and b["n"] == 3.5
    assert b["ok"] == ["s", None]
    d, depth = b["deep"], 1
    while isinstance(d, list):
        d, depth = d[0], depth + 1
    assert d is None and depth == 32  # the 32nd level is dropped
    assert notes[0] == "info.a cut from 70000 characters"
    assert notes[1].endswith("(key) cut from 70000 characters")
    assert "dropped: nested deeper than 32 levels" in notes[2]


def test_printed_summary_is_capped():
    f = make_flight()
    f.meta.info["firmware"] = "F" * (5 << 20)
    f.meta.vehicle_type = "V" * 100000
    for i in range(30):
        f.warn(f"warning {i} " + "W" * 100000)
    text = format_summary(f, "x")
    assert len(text) < 20000
    assert max(len(ln) for ln in text.splitlines()) < 700
    assert "warning 19 " in text and "warning 20 " not in text
    assert "... and 10 more warnings" in text
    assert "F" * 80 in text and "F" * 81 not in text
