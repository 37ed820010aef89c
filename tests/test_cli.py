"""The command line through click's CliRunner: help, happy paths, and bad input."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import ROOT, real_log
from windcli import __version__
from windcli.cli import main
from windcli.flight import Flight

SAMPLES = ROOT / "sample_logs"


def run(*args):
    return CliRunner().invoke(main, [os.fspath(a) for a in args])


def one_error_line(result, *fragments):
    """The output is exactly one 'windcli: error:' line containing the fragments."""
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("windcli: error: "), result.output
    for frag in fragments:
        assert frag in lines[0], result.output
    assert "Traceback" not in result.output


def test_version_and_help():
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.output
    r = run("--help")
    assert r.exit_code == 0 and "ingest" in r.output and "info" in r.output


@pytest.mark.parametrize("command", ["ingest", "info", "simulate", "calibrate", "estimate"])
def test_every_command_has_help_with_examples(command):
    r = run(command, "--help")
    assert r.exit_code == 0
    assert "Examples:" in r.output and f"windcli {command}" in r.output


def test_missing_file(tmp_path):
    r = run("info", tmp_path / "nope.bin")
    assert r.exit_code == 2
    one_error_line(r, "nope.bin", "no such file")


def test_empty_file(tmp_path):
    p = tmp_path / "empty.bin"
    p.write_bytes(b"")
    r = run("ingest", p, "-o", tmp_path / "out")
    assert r.exit_code == 2
    one_error_line(r, "empty.bin", "empty")
    assert not (tmp_path / "out" / "empty").exists()


def test_random_bytes_unknown_format(tmp_path):
    p = tmp_path / "noise.dat"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    r = run("info", p)
    assert r.exit_code == 2
    one_error_line(r, "noise.dat", "unknown format")


def test_forced_wrong_format_is_one_line(tmp_path):
    p = tmp_path / "text.bin"
    p.write_text("hello world\n" * 50)
    r = run("info", p, "--format", "dataflash")
    assert r.exit_code == 2
    one_error_line(r, "text.bin")


def test_internal_error_is_one_line_and_exit_3(tmp_path, monkeypatch):
    import windcli.ingest

    def boom(*a, **k):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(windcli.ingest, "load", boom)
    p = tmp_path / "x.bin"
    p.write_bytes(b"x")
    r = run("info", p)
    assert r.exit_code == 3
    one_error_line(r, "internal error", "kaboom")


def _a_log():
    """A readable log: the bundled DataFlash sample, else the real one."""
    for p in sorted(SAMPLES.glob("*.bin")):
        return p
    return real_log("ardupilot/plane_3.8.2_ground.BIN")


def test_ingest_then_info_round_trip(tmp_path):
    log = _a_log()
    r = run("ingest", log, "-o", tmp_path / "out")
    assert r.exit_code == 0, r.output
    folder = tmp_path / "out" / log.stem
    assert (folder / "imu.parquet").exists()
    assert "imu" in r.output and "rate_Hz" in r.output
    f = Flight.read(folder)
    assert f.meta.format == "dataflash" and len(f.meta.source_sha256) == 64
    r2 = run("info", folder)
    assert r2.exit_code == 0
    # the same per-stream table whether from the log or the folder
    table = [ln for ln in r.output.splitlines()[1:]]
    assert table == r2.output.splitlines()[1:]


def test_ingest_refuses_to_overwrite_without_force(tmp_path):
    log = _a_log()
    out = tmp_path / "out"
    assert run("ingest", log, "-o", out).exit_code == 0
    stamp = (out / log.stem / "imu.parquet").stat().st_mtime_ns
    r = run("ingest", log, "-o", out)
    assert r.exit_code == 2
    one_error_line(r, "exists", "--force")
    assert (out / log.stem / "imu.parquet").stat().st_mtime_ns == stamp
    r = run("ingest", log, "-o", out, "--force")
    assert r.exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == [log.stem]


def test_one_bad_log_does_not_stop_the_others(tmp_path):
    log = _a_log()
    good = tmp_path / log.name
    shutil.copy(log, good)
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"")
    r = run("ingest", bad, good, "-o", tmp_path / "out")
    assert r.exit_code == 2
    assert "windcli: error:" in r.output and "bad.bin" in r.output
    assert (tmp_path / "out" / good.stem / "imu.parquet").exists()


def test_input_is_never_modified(tmp_path):
    log = _a_log()
    copy = tmp_path / log.name
    shutil.copy(log, copy)
    before = copy.read_bytes()
    run("ingest", copy, "-o", tmp_path / "out")
    assert copy.read_bytes() == before


def test_truncated_bin_is_salvaged_with_skipped_count(tmp_path):
    log = _a_log()
    cut = tmp_path / "cut.bin"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3 + 7])  # mid-record
    r = run("ingest", cut, "-o", tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert "skipped records:" in r.output and "warning:" in r.output
    f = Flight.read(tmp_path / "out" / "cut")
    assert f.meta.skipped_records >= 1
    assert len(f["imu"]) < len(Flight.read(_ingest(log, tmp_path))["imu"])


def _ingest(log, tmp_path):
    out = tmp_path / "full"
    assert run("ingest", log, "-o", out).exit_code == 0
    return out / log.stem


def test_csv_without_time_column_is_one_line(tmp_path):
    p = tmp_path / "tower.csv"
    p.write_text("u_30,v_30,w_30\n" + "1.0,2.0,0.1\n" * 20)
    r = run("ingest", p, "--format", "tower", "-o", tmp_path / "out")
    assert r.exit_code == 2
    one_error_line(r, "tower.csv", "time")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_paparazzi_data_with_bad_lines_is_salvaged(tmp_path):
    src = real_log("paparazzi/2009_longyearbyen/09_05_13__14_38_13.data")
    lines = src.read_text().splitlines()
    lines[10] = lines[10].split(" ")[0] + " 61 ATTITUDE 0.1"  # too few fields
    lines[20] = lines[20].replace(lines[20].split(" ")[-1], "abc")  # not a number
    bad = tmp_path / "09_05_13__14_38_13.data"
    bad.write_text("\n".join(lines) + "\n")  # without its .log: bundled definitions
    r = run("info", bad)
    assert r.exit_code == 0, r.output
    assert "skipped records:" in r.output and "bundled messages.xml" in r.output


def test_broken_paparazzi_log_is_one_line(tmp_path):
    p = tmp_path / "x.log"
    p.write_text('<?xml version="1.0"?>\n<configuration time_of_day="1" data_file="x.data">\n<pro')
    (tmp_path / "x.data").write_text("1.0 4 ATTITUDE 0.1 0.2 0.3\n")
    r = run("info", p)
    assert r.exit_code == 2
    one_error_line(r, "x.log")


def test_unforeseen_reader_failure_is_one_line_naming_a_bug(tmp_path, monkeypatch):
    from windcli import io
    from windcli.errors import LogError, ReaderBug

    mod = io.reader_module("dataflash")

    def broken(path, **kw):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(mod, "read", broken)
    log = _a_log()
    with pytest.raises(ReaderBug) as e:
        io.read(log)
    assert not isinstance(e.value, LogError)  # the corruption tests must not accept it
    r = run("info", log)
    assert r.exit_code == 2
    one_error_line(r, log.name, "ZeroDivisionError", "windcli bug")


def test_calibrate_on_the_sample_hover(tmp_path):
    out = tmp_path / "cal" / "sk8_sim.toml"
    args = [
        "calibrate",
        SAMPLES / "quad_calibration.bin",
        "--truth",
        SAMPLES / "quad_calibration_trisonica.txt",
        "--mass",
        "7.91",
        "--clock-offset",
        "0.8",
        "--name",
        "sk8_sim",
        "-o",
        out,
    ]
    r = run(*args)
    assert r.exit_code == 0, r.output
    assert "D2_xx" in r.output and out.exists()
    from windcli.calibrate import read_toml

    cal = read_toml(out)
    assert cal.name == "sk8_sim" and cal.mass == 7.91
    r = run(*args)  # the file exists now
    assert r.exit_code == 2
    one_error_line(r, "exists", "--force")


def test_calibrate_without_the_needed_streams_names_them(tmp_path):
    r = run(
        "calibrate",
        SAMPLES / "fixedwing_helix.bin",
        "--truth",
        SAMPLES / "quad_hover_trisonica.txt",
        "--mass",
        "3.3",
        "-o",
        tmp_path / "x.toml",
    )
    assert r.exit_code == 2, r.output
    one_error_line(r)
    assert not (tmp_path / "x.toml").exists()


def test_estimate_on_the_sample_hover(tmp_path):
    out = tmp_path / "est"
    r = run(
        "estimate",
        SAMPLES / "quad_hover.bin",
        "--calibration",
        ROOT / "calibration" / "sk8_paper.toml",
        "--filter",
        "tekf",
        "--start",
        "15",
        "--end",
        "105",
        "-o",
        out,
    )
    assert r.exit_code == 0, r.output
    assert "tekf:" in r.output and (out / "tekf.parquet").exists()
    est = Flight.read(out)["tekf"]
    # the sample's wind is 8 m/s from 300 deg (its README); the TEKF gets it within 1 m/s
    speed = np.hypot(est["wind_n"], est["wind_e"])[est.t > 25]
    assert abs(np.mean(speed) - 8.0) < 1.0


def test_estimate_strict_on_the_healthy_sample_hover(tmp_path):
    """--strict passes a healthy run; the summary gives the healthy fraction, no warning."""
    r = run("estimate", SAMPLES / "quad_hover.bin", "--calibration", ROOT / "calibration" /
            "sk8_paper.toml", "--filter", "tekf", "-o", tmp_path / "e", "--strict")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "health: 100.0 % of rows healthy, no flag" in r.stdout
    assert "windcli: warning" not in r.stderr and "--strict" not in r.stderr
    est = Flight.read(tmp_path / "e")["tekf"]
    assert np.all(est["health"] == 0) and est.attrs["health"]["healthy_fraction"] == 1.0
    assert est.attrs["warnings"] == []


def test_estimate_with_an_unknown_filter_is_one_line(tmp_path):
    r = run("estimate", SAMPLES / "quad_hover.bin", "--calibration",
            ROOT / "calibration" / "sk8_paper.toml", "--filter", "ukf", "-o", tmp_path)  # fmt: skip
    assert r.exit_code == 2
    one_error_line(r, "unknown filter", "tekf")


def test_estimate_runs_on_the_airborne_part_by_default(tmp_path):
    cal = ROOT / "calibration" / "sk8_paper.toml"
    r = run("estimate", SAMPLES / "quad_hover.bin", "--calibration", cal, "-o", tmp_path / "e",
            "--filter", "tekf")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "airborne part" in r.output and "0 rejected by the gate" in r.output
    est = Flight.read(tmp_path / "e")["tekf"]
    assert est.t[0] > 5.0 and est.t[-1] < 115.0  # take-off and landing left out


def test_estimate_refuses_to_overwrite_without_force(tmp_path):
    (tmp_path / "e").mkdir()
    cal = ROOT / "calibration" / "sk8_paper.toml"
    r = run("estimate", SAMPLES / "quad_hover.bin", "--calibration", cal, "--filter", "tekf",
            "-o", tmp_path / "e")  # fmt: skip
    assert r.exit_code == 2
    one_error_line(r, "exists", "--force")


def test_estimate_help_lists_every_filter():
    from windcli.filters import FILTERS

    r = run("estimate", "--help")
    assert all(name in r.output for name in FILTERS)


def test_estimate_config_file(tmp_path):
    """--config: one TOML table per filter, keys = its Config fields (lists -> tuples)."""
    from windcli.flight import Flight

    cfg = tmp_path / "noise.toml"
    cfg.write_text("[tekf]\nq_wind = 0.9\ngps_pos_std = [0.3, 0.3, 0.5]\n")
    out = tmp_path / "est"
    r = run("estimate", SAMPLES / "quad_hover.bin", "--calibration", "calibration/sk8_paper.toml",
            "--filter", "tekf", "--config", cfg, "-o", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    c = Flight.read(out)["tekf"].attrs["config"]
    assert c["q_wind"] == 0.9 and c["gps_pos_std"] == [0.3, 0.3, 0.5]


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[tekf]\nq_nope = 1\n", "has no setting q_nope"),
        ("[nofilter]\na = 1\n", "is not a filter"),
        ("q = [\n", "not a valid TOML file"),
    ],
)
def test_estimate_bad_config_is_one_line(tmp_path, text, fragment):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    r = run("estimate", SAMPLES / "quad_hover.bin", "--calibration", "calibration/sk8_paper.toml",
            "--config", cfg, "-o", tmp_path / "est")  # fmt: skip
    assert r.exit_code == 2 and fragment in r.output and "Traceback" not in r.output
    assert not (tmp_path / "est").exists()
