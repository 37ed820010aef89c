"""``windcli.estimate.estimate`` on flights real users hold (issue 15): the default filter set
runs the filters that can and lists the others, a filter of the other vehicle type is named, a
bench test is called one, and a wind that was never estimated is not printed as a calm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from windcli.estimate import estimate, summarise, warnings_of
from windcli.filters.runner import FilterError
from windcli.flight import Stream
from windcli.ingest import load

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
SK8 = ROOT / "calibration" / "sk8_paper.toml"


def _survey_without_air_angles():
    f = load(SAMPLES / "fixedwing_survey.data")
    for c in ("alpha", "beta"):  # a vane that logged nothing: the columns exist, all NaN
        f["air_angles"].columns[c][:] = np.nan
    return f


def test_default_set_runs_the_filters_that_can_and_lists_the_others():
    f = _survey_without_air_angles()
    with pytest.raises(FilterError, match="too few finite"):  # named, it is an error
        estimate(f, None, filters=["triangle"], start=100, end=160)
    r = estimate(f, None, start=100, end=160)  # the default set: the others still run
    # the fw filters' only wind measurement is the air-relative velocity: without the vane
    # they kept their prior wind (16-25 m/s, "100 % healthy") before they were stopped
    not_run = {"triangle", "fw-iekf", "fw-ekf", "fw-ekf-euler"}
    assert set(r) == {"mekf", "v-ukf", "va-ukf"}
    assert {w.split(":")[0] for w in r.skipped} == not_run
    assert all(": not run: " in w for w in r.skipped)
    assert warnings_of(r)[: len(not_run)] == r.skipped
    for est in r.values():  # the survey's true wind: 4.0 m/s horizontal (its README)
        assert abs(np.mean(np.hypot(est["wind_n"], est["wind_e"])) - 4.0) < 0.5


def test_a_filter_of_the_other_vehicle_type_is_named():
    f = load(SAMPLES / "fixedwing_survey.data")
    r = estimate(f, None, filters=["mekf"], start=100, end=130)
    assert not any("vehicle model" in w for w in warnings_of(r))
    f.meta.vehicle_type = "multirotor"  # a log that says it is a multirotor
    r = estimate(f, None, filters=["mekf"], start=100, end=130)
    w = [w for w in warnings_of(r) if "vehicle model" in w]
    assert w == [
        "mekf: a fixedwing filter on a log the reader takes for a multirotor: its vehicle "
        "model does not describe this aircraft (choose a filter with --filter; windcli info "
        "shows the type)"
    ]


def test_a_bench_test_is_called_one():
    f = load(SAMPLES / "quad_hover.bin")
    r = estimate(f, SK8, filters=["tekf"])
    assert not any("no flight" in w for w in warnings_of(r))  # the real hover flies
    g = f["gps"]
    for c in g.columns:  # the vehicle on a bench: one position, zero velocity, 3-D fix
        if c in ("pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d"):
            g.columns[c][:] = 0.0
        elif c in ("lat", "lon", "alt"):
            g.columns[c][:] = g.columns[c][0]
    r = estimate(f, SK8, filters=["tekf"])  # the attitude still rocks: a hover, not a bench
    assert not any("no flight" in w for w in warnings_of(r))
    for c in ("roll", "pitch"):
        f["attitude"].columns[c][:] = 0.01  # on the bench, level within a degree, still
    r = estimate(f, SK8, filters=["tekf"])
    w = [w for w in warnings_of(r) if "no flight" in w]
    assert len(w) == 1 and w[0].startswith("tekf: the GPS shows no flight (height range 0.00 m")
    assert "not a wind measurement" in w[0]


def _est(wn, we, used):
    t = np.arange(len(wn), dtype=float)
    meas = {"gps": {"used": used, "rejected": 0, "dropped_nonfinite": 0, "mean_nis": 1.0,
                    "dim": 6}}  # fmt: skip
    return Stream("x", {"t": t, "wind_n": wn, "wind_e": we}, attrs={"measurements": meas})


def test_a_wind_never_estimated_is_not_printed_as_a_calm_from_the_south():
    zero = np.zeros(10)
    s = summarise(_est(zero, zero, used=0))
    assert "from 180 deg" not in s and "direction undefined (calm)" in s
    assert "no measurement was used: the wind is the filter's prior" in s
    s = summarise(_est(zero + 3.0, zero, used=10))  # 3 m/s towards north: from 180 deg
    assert "from 180 deg" in s and "prior" not in s


def test_static_without_a_tilt_map_is_listed_not_dropped_silently():
    from windcli.calibrate import read_toml

    cal = read_toml(SK8)
    cal.tilt_map = None
    f = load(SAMPLES / "quad_hover.bin")
    r = estimate(f, cal, start=20.0, end=40.0)
    assert "static" not in r and "tekf" in r
    assert [w for w in r.skipped if w.startswith("static")] == [
        "static: not run: needs a tilt map, which the calibration 'sk8_paper' lacks"
    ]


def test_windcli_debug_shows_the_traceback_and_still_exits_3(monkeypatch):
    from click.testing import CliRunner

    import windcli.estimate
    from windcli.cli import main

    def broken(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(windcli.estimate, "estimate", broken)
    args = ["estimate", str(SAMPLES / "quad_hover.bin"), "--calibration", str(SK8)]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 3 and "internal error: RuntimeError: a bug" in r.output
    r = CliRunner(env={"WINDCLI_DEBUG": "1"}).invoke(main, args)
    assert r.exit_code == 3 and "Traceback" in r.output and "RuntimeError: a bug" in r.output


def test_the_airborne_part_of_a_log_that_ends_in_the_air_keeps_its_end():
    """Issue 18: the 2nd percentile of height taken as the ground cut the last 24 s off the
    sample helix, which descends 100 m and ends in the air at 21 m/s."""
    from windcli.estimate import airborne_segment

    helix = load(SAMPLES / "fixedwing_helix.bin")
    g = helix["gps"]
    assert airborne_segment(helix) == pytest.approx((g.t[0] + 3.0, g.t[-1] - 3.0))
    # on the ground at both ends: the climb to 30 % of the 20 m hover and the descent from it
    # are trimmed, where the rotor wash and the ground break the hover models
    hover = load(SAMPLES / "quad_hover.bin")
    a, b = airborne_segment(hover)
    h = -hover["gps"]["pos_d"]
    t = hover["gps"].t
    up = t[np.flatnonzero(h > 0.3 * np.percentile(h, 98))[[0, -1]]]
    assert abs(a - 3.0 - up[0]) < 0.5 and abs(b + 3.0 - up[1]) < 0.5


def test_unwritable_outputs_are_user_errors_found_before_the_work(tmp_path, monkeypatch):
    """Issue 17 item 9: an unwritable output was an internal error, found after the fit."""
    from click.testing import CliRunner

    import windcli.calibrate
    from windcli.cli import main

    blocker = tmp_path / "a_file"
    blocker.write_text("")

    def never(*a, **k):  # the work must not start
        raise AssertionError("ran before the output was checked")

    monkeypatch.setattr(windcli.calibrate, "calibrate", never)
    r = CliRunner().invoke(main, ["calibrate", str(SAMPLES / "quad_calibration.bin"), "--truth",
                                  str(SAMPLES / "quad_calibration_truth.parquet"), "--mass", "7.91",
                                  "-o", str(blocker / "x.toml")])  # fmt: skip
    assert r.exit_code == 2 and "is not a folder" in r.output, r.output
    monkeypatch.setattr(windcli.estimate, "load", never, raising=False)
    r = CliRunner().invoke(main, ["estimate", str(SAMPLES / "quad_hover.bin"), "--calibration",
                                  str(SK8), "-o", str(blocker / "est")])  # fmt: skip
    assert r.exit_code == 2 and "is not a folder" in r.output, r.output


def test_a_permission_error_anywhere_is_exit_2(monkeypatch):
    from click.testing import CliRunner

    import windcli.estimate
    from windcli.cli import main

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied", "/data/x.bin")

    monkeypatch.setattr(windcli.estimate, "estimate", denied)
    r = CliRunner().invoke(main, ["estimate", str(SAMPLES / "quad_hover.bin")])
    assert r.exit_code == 2 and "/data/x.bin: Permission denied" in r.output


@pytest.mark.parametrize("name", ["iekf", "mekf", "v-ukf", "fw-iekf", "static", "triangle"])
def test_list_settings_describes_every_setting(name):
    """Issue 18: ``estimate --list-settings FILTER``: each setting with its default, the form
    the validation layer expects, and its meaning from the Config docstrings (a base
    Config's included)."""
    import dataclasses
    import importlib

    from click.testing import CliRunner

    from windcli.cli import main
    from windcli.filters import FILTERS

    r = CliRunner().invoke(main, ["estimate", "--list-settings", name])
    assert r.exit_code == 0, r.output
    cfg = importlib.import_module(FILTERS[name]).Config
    blocks = r.output.split("\n\n", 1)[1].split("\n")
    heads = [i for i, ln in enumerate(blocks) if ln and not ln.startswith(" ")]
    assert [blocks[i].split(" = ")[0] for i in heads] == [f.name for f in dataclasses.fields(cfg)]
    for i, j in zip(heads, heads[1:] + [len(blocks)], strict=True):
        body = [ln for ln in blocks[i + 1 : j] if ln.strip()]
        assert body[0].startswith("    expected: ")
        assert len(body) >= 2, f"{blocks[i]}: no description"  # every field is documented


def test_stage_lines_on_a_terminal_or_asked_for_and_silent_in_scripts(tmp_path):
    """Issue 18: estimate, simulate, compare and calibrate printed nothing for 4-32 s."""
    from click.testing import CliRunner

    from windcli.cli import main

    args = ["estimate", str(SAMPLES / "quad_hover.bin"), "--calibration", str(SK8), "--filter",
            "tekf", "--start", "20", "--end", "40"]  # fmt: skip
    r = CliRunner(env={"WINDCLI_PROGRESS": "1"}).invoke(main, args + ["-o", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    stages = [ln for ln in r.stderr.splitlines() if ln.startswith("windcli: estimate: ")]
    assert [s.split(" ... ")[0] for s in stages] == [
        "windcli: estimate: reading quad_hover.bin",
        "windcli: estimate: running tekf (1 of 1)",
        f"windcli: estimate: writing {tmp_path / 'a'}",
    ]
    r = CliRunner().invoke(main, args + ["-o", str(tmp_path / "b")])  # not a terminal
    assert r.exit_code == 0 and "windcli: estimate: " not in r.stderr
    r = CliRunner(env={"WINDCLI_PROGRESS": "1"}).invoke(
        main, ["compare", str(tmp_path / "a"), "--truth", str(SAMPLES / "quad_hover_truth.parquet")]
    )
    assert "windcli: compare: comparing tekf (1 of 1)" in r.stderr


def test_non_finite_imu_rows_are_counted_in_the_summary():
    """Issue 17 item 13: NaN gyro rows were dropped without being counted."""
    f = load(SAMPLES / "quad_hover.bin")
    imu = f["imu"]
    i = np.flatnonzero((imu.t > 30) & (imu.t < 40))
    imu.columns["gyro_x"][i[:10]] = np.nan
    imu.columns["gyro_y"][i[20:23]] = np.inf
    r = estimate(f, SK8, filters=["iekf"], start=20.0, end=60.0)
    assert r["iekf"].attrs["inputs_dropped_nonfinite"] == 13
    assert "inputs (IMU rows): 13 with a non-finite value dropped" in r["iekf"].attrs["summary"]


def test_a_divergence_on_the_ground_says_so():
    """A multirotor filter run from power-up meets idle rotors and the ground, which its
    models do not hold: the plausibility stop then names the ground, not the calibration."""
    with pytest.raises(FilterError, match=r"on the ground \(airborne 10\.2-111\.2 s\)"):
        estimate(load(SAMPLES / "quad_hover.bin"), SK8, filters=["iekf"], start=0.0)
