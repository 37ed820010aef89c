"""Hostile input to the outputs (issue 17): dates, bounded metadata, concurrent and forced
writes, symlinked and unwritable outputs, crafted flight folders, the pyarrow pin."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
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

from windcli import atomic, io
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

    ``meta(dict) -> dict or str`` edits the flight metadata, ``stream(dict) -> dict`` the stream's,
    ``columns(dict) -> dict`` the columns (name -> numpy array).
    """
    table = pq.read_table(path)
    md = dict(table.schema.metadata)
    if meta is not None:  # a str result is written as it is (not JSON-encoded)
        new = meta(json.loads(md[b"windcli.flight"]))
        md[b"windcli.flight"] = new if isinstance(new, str) else json.dumps(new)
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
        f = Flight.read(tmp_path / "out" / stem)  # the GPS time gives the UTC instead
        assert f.meta.utc_epoch == 1496741760.0
        assert f.meta.info["utc_epoch_source"] == "GPS week and time of week"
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


# ------------------------------------------------------------------ item 6: concurrent writers
def test_a_run_that_wrote_the_output_meanwhile_wins(tmp_path, monkeypatch):
    """Two ingests to one -o: the second starts and finishes while the first reads its log
    (after the first checked that the output did not exist). The first must lose, with one
    error line and exit 2, and leave the second's flight in place."""
    first = paparazzi_log(tmp_path / "a", "flight")
    second = paparazzi_log(tmp_path / "b", "flight")
    out = tmp_path / "out"
    real_read = io.read
    calls = []

    def read_with_a_rival(path, **kw):
        calls.append(Path(path))
        if len(calls) == 1:  # the rival runs now, between the check and the write
            assert run("ingest", second, "-o", out).exit_code == 0
        return real_read(path, **kw)

    monkeypatch.setattr(io, "read", read_with_a_rival)
    r = run("ingest", first, "-o", out)
    assert r.exit_code == 2, r.output
    (line,) = error_lines(r)
    assert f"{out / 'flight'}: exists; use --force" in line
    assert Flight.read(out / "flight").meta.source_path == str(second)
    assert sorted(p.name for p in out.iterdir()) == ["flight"]  # no temporary folder left


@pytest.mark.parametrize("how", ["renameat2", "fallback"])
def test_simultaneous_publishes_have_exactly_one_winner(tmp_path, monkeypatch, how):
    if how == "fallback":  # as where renameat2 is missing: mkdir claim, rename over it
        monkeypatch.setattr(atomic, "_renameat2", lambda *a: False)
    final = tmp_path / "flight"
    tmps = []
    for i in range(8):
        d = atomic.make_tmp_dir(final)
        (d / "who").write_text(str(i))
        tmps.append(d)
    barrier = threading.Barrier(len(tmps))
    results = [None] * len(tmps)

    def publish(i):
        barrier.wait()
        try:
            atomic.publish_dir(tmps[i], final, replace=False)
            results[i] = "won"
        except atomic.OutputExists:
            results[i] = "lost"

    threads = [threading.Thread(target=publish, args=(i,)) for i in range(len(tmps))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert results.count("won") == 1 and results.count("lost") == 7
    assert (final / "who").read_text() == str(results.index("won"))
    assert not (final / "flight").exists()  # never a folder moved inside the winner


# ------------------------------------------------------------------ item 7: --force, stale temps
KILLED_WRITE = """
import os, sys
import numpy as np
from windcli import atomic
from windcli.flight import Flight, FlightMeta, Stream

out, step, fallback = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "fallback"
if fallback:  # as where renameat2 is missing
    atomic._renameat2 = lambda *a: False
renames = [0]
real_rename = os.rename

def rename(src, dst):  # the process is killed at this file-system step
    renames[0] += 1
    if renames[0] == step:
        os._exit(9)
    real_rename(src, dst)

os.rename = rename
if step == 0:  # killed while the stream files are written
    import pyarrow.parquet as pq
    pq.write_table = lambda *a, **k: os._exit(9)
t = np.arange(100) * 0.01
Flight({"imu": Stream("imu", {"t": t, "gyro_x": t * 0 + 2.0})}, FlightMeta(format="new")).write(
    out, force=True
)
"""


def killed_write(out: Path, step: int, mode: str = "exchange") -> int:
    """Run a forced write of ``out`` in a process killed at rename number ``step`` (0: while
    writing the files); returns its exit code."""
    script = [sys.executable, "-c", KILLED_WRITE, os.fspath(out), str(step), mode]
    return subprocess.run(script, cwd=ROOT, timeout=120).returncode


@pytest.mark.parametrize("step", [1, 2])
def test_force_replacement_killed_at_any_rename_leaves_a_flight(tmp_path, step):
    out = make_flight().write(tmp_path / "flight")
    code = killed_write(out, step)
    # never an empty path: the old flight or the new one, complete
    assert Flight.read(out).meta.format in ("dataflash", "new")
    if code == 0:  # the swap used no rename (Linux renameat2): done in one step
        assert Flight.read(out).meta.format == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight"]


def test_fallback_two_renames_killed_between_is_restored_by_the_next_run(tmp_path, caplog):
    out = make_flight().write(tmp_path / "flight")
    assert killed_write(out, 2, "fallback") == 9  # after flight -> .flight.PID.old
    left = sorted(p.name for p in tmp_path.iterdir())
    assert "flight" not in left and any(n.endswith(".old") for n in left)
    make_flight(seed=1).write(tmp_path / "other")  # a write elsewhere leaves them alone
    assert "flight" not in {p.name for p in tmp_path.iterdir()}
    with caplog.at_level("WARNING", logger="windcli.atomic"):
        g = make_flight(seed=2)
        g.meta.format = "third"
        g.write(out, force=True)  # the next run of this output: puts the old back, replaces it
    assert "restored" in caplog.text
    assert Flight.read(out).meta.format == "third"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight", "other"]


def test_stale_temporary_folder_of_a_killed_run_is_removed_by_the_next(tmp_path, caplog):
    out = make_flight().write(tmp_path / "flight")
    assert killed_write(out, 0) == 9
    (stale,) = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert stale.name.startswith(".flight.") and stale.is_dir()
    live = tmp_path / f".flight.{os.getppid()}.abcd1234.tmp"  # a write in progress
    live.mkdir()
    other = tmp_path / ".flight.5.777.abcd1234.tmp"  # output "flight.5", not "flight"
    other.mkdir()
    with caplog.at_level("WARNING", logger="windcli.atomic"):
        make_flight(seed=1).write(out, force=True)
    assert not stale.exists() and live.exists() and other.exists()
    assert f"removed {stale}, left by a killed run" in caplog.text
    assert Flight.read(out).equals(make_flight(seed=1))


# ------------------------------------------------------------------ item 8: symlinked output
def test_force_over_a_symlinked_flight_folder_replaces_its_target(tmp_path):
    store = tmp_path / "store"
    target = make_flight().write(store / "flight")
    out = tmp_path / "out"
    out.mkdir()
    (out / "flight").symlink_to(target)
    log = paparazzi_log(tmp_path / "logs", "flight")
    for _ in range(3):  # each --force works (the old code exited 3 from the second on)
        r = run("ingest", log, "-o", out, "--force")
        assert r.exit_code == 0, r.output
        assert (out / "flight").is_symlink() and (out / "flight").resolve() == target
        assert Flight.read(target).meta.format == "paparazzi"
        assert sorted(p.name for p in out.iterdir()) == ["flight"]
        assert sorted(p.name for p in store.iterdir()) == ["flight"]
    r = run("ingest", log, "-o", out)  # without --force: exists, as any folder
    assert r.exit_code == 2 and "exists; use --force" in error_lines(r)[0]


def test_force_never_replaces_what_is_not_a_flight_folder(tmp_path):
    out = tmp_path / "out"
    (out / "flight").mkdir(parents=True)
    (out / "flight" / "thesis.tex").write_text("years of work")
    (out / "elsewhere").symlink_to(tmp_path)  # a link to a folder of other things
    for name in ("flight", "elsewhere"):
        r = run("ingest", paparazzi_log(tmp_path / "logs", name), "-o", out, "--force")
        assert r.exit_code == 2, r.output
        assert "is not a flight folder: not replaced" in error_lines(r)[0]
    assert (out / "flight" / "thesis.tex").read_text() == "years of work"
    assert (out / "elsewhere").resolve() == tmp_path


# ------------------------------------------------------------------ item 9: unwritable outputs
@pytest.fixture
def unwritable_dir(tmp_path):
    """A folder nobody may create files in: mode 0555, or (root ignores modes) immutable."""
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() != 0:
        d.chmod(0o555)
        yield d
        d.chmod(0o755)
        return
    if subprocess.run(["chattr", "+i", d], capture_output=True).returncode != 0:
        pytest.skip("running as root without chattr +i: no folder root cannot write")
    yield d
    subprocess.run(["chattr", "-i", d], check=True)


def test_unwritable_output_is_a_user_error_before_the_log_is_read(
    tmp_path, unwritable_dir, monkeypatch
):
    log = paparazzi_log(tmp_path / "logs", "flight")
    read = []
    monkeypatch.setattr(io, "read", lambda *a, **k: read.append(a) or pytest.fail("read"))
    for out in (unwritable_dir, unwritable_dir / "sub" / "dir"):
        r = run("ingest", log, "-o", out)
        assert r.exit_code == 2, r.output
        (line,) = error_lines(r)
        assert "cannot be written" in line and str(unwritable_dir) in line
    assert read == []


def test_output_under_a_file_is_a_user_error(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(atomic.OutputError, match="notes.txt is not a folder"):
        atomic.check_writable(tmp_path / "notes.txt" / "out" / "flight")
    log = paparazzi_log(tmp_path / "logs", "flight")
    r = run("ingest", log, "-o", tmp_path / "notes.txt" / "out")
    assert r.exit_code == 2 and "is not a folder" in error_lines(r)[0]


def test_write_errors_of_the_file_system_are_user_errors(tmp_path, unwritable_dir):
    with pytest.raises(atomic.OutputError, match="cannot be written: .*(Permission|not permitted)"):
        make_flight().write(unwritable_dir / "flight")
    with pytest.raises(atomic.OutputError, match="cannot be written"):
        atomic.check_writable(unwritable_dir / "cal.toml")  # what calibrate should call
    assert list(unwritable_dir.iterdir()) == []


# ------------------------------------------------------------------ item 11: crafted folders
def test_metadata_of_the_wrong_type_is_ignored_with_a_warning(tmp_path):
    out = make_flight().write(tmp_path / "flight")

    def craft(m):
        return {
            **m,
            "info": [1],
            "parameters": {"GOOD": 2.0, "BAD": [1, 2]},
            "origin": {"lat": "north", "lon": 1.0, "alt": 0.0},
            "warnings": ["kept", 3],
            "skipped_records": "many",
            "vehicle_type": 7,
        }

    rewrite_parquet(out / "imu.parquet", meta=craft)
    r = run("info", out)
    assert r.exit_code == 0, r.output
    assert "metadata 'info' is a list, not dict: ignored" in r.output
    m = Flight.read(out).meta
    assert m.info == {} and m.parameters == {"GOOD": 2.0} and m.origin is None
    assert m.skipped_records == 0 and m.vehicle_type is None and m.format == "dataflash"
    assert m.warnings[:2] == ["kept", "3"]
    for text in ("[1, 2]", '"a string"', "not json {"):
        rewrite_parquet(out / "imu.parquet", meta=lambda m, text=text: text)
        r = run("info", out)
        assert r.exit_code == 0 and "flight metadata is" in r.output, r.output


def test_deeply_nested_metadata_is_cut_at_32_levels(tmp_path):
    out = make_flight().write(tmp_path / "flight")
    deep = "[" * 900 + "]" * 900
    for p in out.glob("*.parquet"):
        table = pq.read_table(p)
        md = dict(table.schema.metadata)
        md[b"windcli.flight"] = md[b"windcli.flight"].replace(
            b'"info": {', b'"info": {"deep": ' + deep.encode() + b", "
        )
        md[b"windcli.stream"] = b'{"name": "imu", "attrs": {"deep": ' + deep.encode() + b"}}"
        pq.write_table(table.replace_schema_metadata(md), p)
    r = run("info", out)
    assert r.exit_code == 0, r.output
    f = Flight.read(out)
    d, depth = f.meta.info["deep"], 1
    while isinstance(d, list):
        d, depth = d[0] if d else None, depth + 1
    assert depth == 32 and f.meta.info["firmware"] == "x"
    assert any("nested deeper than 32 levels" in w for w in f.meta.warnings)
    f.write(tmp_path / "again")  # and it can be copied, compared, written again
    assert Flight.read(tmp_path / "again").equals(Flight.read(tmp_path / "again"))


def test_streams_json_cannot_reach_outside_the_folder(tmp_path):
    other = make_flight(seed=5).write(tmp_path / "other")
    out = make_flight().write(tmp_path / "a" / "b" / "flight")
    for entry in ("../../../other/imu", "/" + os.fspath(other / "imu"), ".hidden", ""):
        (out / "streams.json").write_text(json.dumps(["imu", entry]))
        r = run("info", out)
        assert r.exit_code == 2, r.output
        (line,) = error_lines(r)
        assert "streams.json: names stream" in line and "only files inside the folder" in line
    (out / "streams.json").write_text('{"imu": 1}')
    r = run("info", out)
    assert r.exit_code == 2 and "is not a JSON list of stream names" in error_lines(r)[0]
    (out / "streams.json").write_text('["imu", "gyro"]')
    (out / "gyro.parquet").symlink_to(other / "imu.parquet")
    r = run("info", out)
    assert r.exit_code == 2 and "link to a file outside the flight folder" in error_lines(r)[0]


def test_flight_folder_time_is_cleaned_like_the_readers(tmp_path):
    out = make_flight().write(tmp_path / "flight")
    t = np.array([0.0, 0.1, 0.2, 0.2, 0.15, 0.3, np.nan, 0.4])

    def craft(cols):
        return {"t": t, "gyro_x": np.arange(len(t), dtype=np.float64)}

    rewrite_parquet(out / "imu.parquet", columns=craft)
    f = Flight.read(out)
    assert f["imu"]["t"].tolist() == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert f["imu"]["gyro_x"].tolist() == [0.0, 1.0, 2.0, 5.0, 7.0]
    assert f.meta.info["time_dropped"] == {"imu": 3}
    assert any(w.startswith("dropped rows whose time") and "imu 3" in w for w in f.meta.warnings)
    r = run("info", out)
    assert r.exit_code == 0 and "imu 3" in r.output


def test_stream_file_that_is_not_windcli_is_one_error_line(tmp_path):
    out = make_flight().write(tmp_path / "flight")
    rewrite_parquet(out / "imu.parquet", columns=lambda c: {"t": np.array(["a", "b"])})
    r = run("info", out)
    assert r.exit_code == 2, r.output
    (line,) = error_lines(r)
    assert "imu.parquet: is not a stream file of windcli" in line
    (out / "imu.parquet").write_bytes(b"PAR1 not really")
    r = run("info", out)
    assert r.exit_code == 2 and "imu.parquet: is not a readable stream file" in error_lines(r)[0]
