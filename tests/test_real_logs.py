"""Every file in ../shared/real_logs through the command line, as a new user would run it:
``ingest``, ``info`` and the default ``estimate`` end with exit 0, or exit 2 and one error line;
never an internal error (exit 3) or a traceback (issue 15 item 4).

The figures checked per file are the row counts of its main streams (``FIGURES``): the
binary logs' counts equal the records pymavlink / pyulog decode (tests/test_io_*.py check
the values); a Paparazzi stream whose count other work may still change (the 2020 IMU with
extra fields) is only required to be there. The whole folder is skipped when absent (a
clone of the project alone), and a file added to it without figures here fails, so that it
is not silently left out.
"""

from __future__ import annotations

import os
import re

import pytest
from click.testing import CliRunner

from conftest import REAL_LOGS, ROOT, real_log
from windcli.cli import main
from windcli.flight import Flight

#: relative path -> the main streams' row counts after ``ingest`` (None: present, count not
#: pinned), or the fragment of ingest's one error line (files that are not logs)
FIGURES: dict[str, dict[str, int | None] | str] = {
    "SOURCES.md": "unknown format",
    "ardupilot/copter_3.3_loiter_log171.bin": {
        "imu": 11916,
        "gps": 1199,
        "mag": 2384,
        "attitude": 2383,
        "motors": 11916,  # RCOU Ch1..Ch4 (Copter 3.3 labels)
        "battery": 2384,
    },
    "ardupilot/plane_3.8.2_ground.BIN": {
        "imu": 45,
        "imu_1": 45,
        "gps": 5,
        "attitude": 24,
        "mag": 8,
        "baro": 8,
        "motors": 23,
        "air_angles": 23,
    },
    "mavlink/quadplane_sitl.tlog": {
        "imu": 794,
        "gps": 798,
        "attitude": 886,
        "airspeed": 876,
        "motors": 795,
        "wind_onboard": 808,
    },
    "paparazzi/2005_muret/test.data": {"attitude": 1100, "battery": 272},
    "paparazzi/2005_muret/test.log": {"attitude": 1100, "battery": 272},
    "paparazzi/2009_longyearbyen/09_05_13__14_38_13.data": {"attitude": 98, "battery": 45},
    "paparazzi/2009_longyearbyen/09_05_13__14_38_13.log": {"attitude": 98, "battery": 45},
    "paparazzi/messages.xml": "unknown format",  # message definitions, not a log
    "paparazzi/tudelft_2020/20_06_02__14_19_30.data": {
        "gps": 849,
        "attitude": 2014,
        "imu": None,
    },
    "px4/quad_auav_x21.ulg": {
        "imu": 17070,
        "mag": 6759,
        "attitude": 6461,
        "position": 678,
        "motors": 1311,
    },
    # no time stamps: ingest asks for the rate (tested with --rate below)
    "trisonica/line_samples.txt": "give the sample rate in Hz with --rate",
}
FILES = sorted(FIGURES)


def run(*args):
    return CliRunner().invoke(main, [os.fspath(a) for a in args])


def lines_of(result) -> list[str]:
    return [ln for ln in result.output.splitlines() if ln.strip()]


def clean_exit(result, *, what: str) -> None:
    """Exit 0, or exit 2 with exactly one 'windcli: error:' line; no internal error."""
    out = result.output
    assert "Traceback" not in out and "internal error" not in out, f"{what}:\n{out}"
    assert result.exit_code in (0, 2), f"{what}: exit {result.exit_code}\n{out}"
    if result.exit_code == 2:
        lines = lines_of(result)
        assert len(lines) == 1 and lines[0].startswith("windcli: error: "), f"{what}:\n{out}"


def test_every_real_file_has_figures():
    if not REAL_LOGS.is_dir():
        pytest.skip(f"real logs folder {REAL_LOGS} not found (set WINDCLI_REAL_LOGS)")
    found = sorted(str(p.relative_to(REAL_LOGS)) for p in REAL_LOGS.rglob("*") if p.is_file())
    assert found == FILES


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    """relative path -> (ingest result, flight folder or None), each file ingested once."""
    out = tmp_path_factory.mktemp("real_ingest")
    cache: dict[str, tuple] = {}

    def get(rel: str):
        if rel not in cache:
            dest = out / re.sub(r"\W", "_", rel)
            r = run("ingest", real_log(rel), "-o", dest)
            folders = sorted(dest.iterdir()) if dest.is_dir() else []
            cache[rel] = (r, folders[0] if len(folders) == 1 else None)
        return cache[rel]

    return get


@pytest.mark.parametrize("rel", FILES)
def test_ingest(rel, ingested):
    r, folder = ingested(rel)
    clean_exit(r, what=f"windcli ingest {rel}")
    want = FIGURES[rel]
    if isinstance(want, str):
        assert r.exit_code == 2 and want in r.output, r.output
        return
    assert r.exit_code == 0 and folder is not None, r.output
    f = Flight.read(folder)
    rows = {name: len(s) for name, s in f.streams.items()}
    for name, n in want.items():
        assert name in rows, f"{rel}: no {name} stream (has {rows})"
        if n is not None:
            assert rows[name] == n, f"{rel}: {name} has {rows[name]} rows, expected {n}"
        assert rows[name] > 0
        # ingest's own summary prints the same count
        assert re.search(rf"^\s+{name}\s+{rows[name]}\s", r.output, re.M), r.output


@pytest.mark.parametrize("rel", FILES)
def test_info(rel):
    r = run("info", real_log(rel))
    clean_exit(r, what=f"windcli info {rel}")
    want = FIGURES[rel]
    if isinstance(want, str):
        assert r.exit_code == 2 and want in r.output
        return
    assert r.exit_code == 0
    for name, n in want.items():
        count = r"\d+" if n is None else str(n)
        assert re.search(rf"^\s+{name}\s+{count}\s", r.output, re.M), (name, r.output)


@pytest.mark.parametrize("rel", FILES)
def test_default_estimate(rel, tmp_path):
    """The default estimate (no --filter, no --calibration): estimates, or one line saying
    why none can be made (e.g. the multirotor filters need a calibration)."""
    r = run("estimate", real_log(rel), "-o", tmp_path / "est")
    clean_exit(r, what=f"windcli estimate {rel}")
    if r.exit_code == 0:
        assert list((tmp_path / "est").glob("*.parquet")), r.output
    elif isinstance(FIGURES[rel], dict) and "motors" in FIGURES[rel] and "imu" in FIGURES[rel]:
        assert "calibration" in r.output or "needs" in r.output, r.output


def test_trisonica_samples_with_a_rate(tmp_path):
    r = run("ingest", real_log("trisonica/line_samples.txt"), "--rate", "10", "-o", tmp_path)
    clean_exit(r, what="windcli ingest line_samples.txt --rate 10")
    assert r.exit_code == 0
    s = Flight.read(tmp_path / "line_samples")["wind_truth"]
    assert len(s) == 5  # the five instrument lines, comments skipped


def test_copter_33_runs_the_multirotor_filters(tmp_path):
    """With its motors read (RCOU Ch1..Ch4), the real ArduCopter 3.3 flight runs iekf, ekf and
    tekf; the bundled calibration is another vehicle's, so only the run itself is checked."""
    cal = ROOT / "calibration" / "sk8_paper.toml"
    log = real_log("ardupilot/copter_3.3_loiter_log171.bin")
    out = tmp_path / "est"
    r = run("estimate", log, "--calibration", cal, "--filter", "iekf,ekf,tekf", "-o", out)
    clean_exit(r, what="windcli estimate copter_3.3 --calibration sk8_paper.toml")
    assert r.exit_code == 0, r.output
    for name in ("iekf", "ekf", "tekf"):
        assert (out / f"{name}.parquet").exists()
        assert re.search(rf"^{name}: \d+ rows", r.output, re.M), r.output
