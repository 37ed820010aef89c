"""windcli compare: metrics by hand, clock offset and lag recovery, conventions, and the CLI
on the bundled sample hover against its simulator truth and its TriSonica capture."""

from __future__ import annotations

import csv
import io
import json
import math
import os

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from conftest import ROOT
from windcli.cli import main
from windcli.compare import (
    angle_difference,
    block_means,
    compare,
    estimate_lag,
    wind_metrics,
    windowed_metrics,
)
from windcli.errors import WindcliError
from windcli.flight import Flight, FlightMeta, Stream
from windcli.geometry import direction_from, wind_from_speed_direction

SAMPLES = ROOT / "sample_logs"
HOVER = SAMPLES / "quad_hover.bin"
TRUTH_PARQUET = SAMPLES / "quad_hover_truth.parquet"
TRISONICA = SAMPLES / "quad_hover_trisonica.txt"
TRISONICA_OFFSET = 0.8  # the capture's host clock runs 0.8 s ahead (sample_logs/README.md)

# Horizontal speed RMSE (m/s) measured on the sample hover with --skip-transient 10 (the TEKF
# starts from zero wind and needs ~10 s), calibration fitted on quad_calibration:
#   vs the simulator truth: tekf 0.634, static 0.810; vs TriSonica (--offset 0.8): tekf 0.628,
#   static 0.816. Bounds are ~1.5x those.
RMSE_BOUND = {"tekf": 0.95, "static": 1.22}


def run(*args):
    args = [os.fspath(a) if isinstance(a, os.PathLike) else str(a) for a in args]
    return CliRunner().invoke(main, ["compare", *args])


def one_error_line(result, *fragments):
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("windcli: error: "), result.output
    for frag in fragments:
        assert frag in lines[0], result.output
    assert "Traceback" not in result.output


# ----------------------------------------------------------------------------- metrics
def test_metrics_on_a_hand_computed_case():
    # rows: truth from the west, from the south, from the east, and a calm
    truth = np.array([[0.0, 5.0, 0.0], [5.0, 0.0, 1.0], [0.0, -3.0, 0.0], [0.5, 0.0, 0.0]])
    est = np.array([[0.0, 4.0, 0.5], [6.0, 0.0, 1.0], [-3.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    m = wind_metrics(est, truth, t=[0.0, 1.0, 2.0, 3.0], min_speed=1.0)
    assert m["samples"] == 4 and m["duration"] == 3.0
    # speed errors -1, +1, 0, 0
    assert m["speed_mean_error"] == pytest.approx(0.0, abs=1e-12)
    assert m["speed_mae"] == pytest.approx(0.5)
    assert m["speed_rmse"] == pytest.approx(math.sqrt(0.5))
    # north errors 0, 1, -3, -0.5; east -1, 0, 3, 0.5; down 0.5, 0, 0, 0
    assert m["n_mean_error"] == pytest.approx(-0.625)
    assert m["n_rmse"] == pytest.approx(math.sqrt(10.25 / 4))
    assert m["e_mean_error"] == pytest.approx(0.625)
    assert m["e_rmse"] == pytest.approx(math.sqrt(10.25 / 4))
    assert m["d_mean_error"] == pytest.approx(0.125)
    assert m["d_rmse"] == pytest.approx(0.25)
    # directions: 0, 0, -90 deg; the calm (0.5 m/s) is left out
    assert m["direction_samples"] == 3
    assert m["direction_mae_deg"] == pytest.approx(30.0)
    assert m["direction_mean_error_deg"] == pytest.approx(-30.0)
    assert m["truth_speed_mean"] == pytest.approx(3.375)
    assert m["truth_speed_std"] == pytest.approx(math.sqrt(3.421875))
    # without vertical components the D figures are absent, the rest unchanged
    h = wind_metrics(est[:, :2], truth[:, :2])
    assert math.isnan(h["d_rmse"]) and h["n_rmse"] == pytest.approx(m["n_rmse"])
    # a NaN row is left out of everything
    est2 = np.vstack([est, [np.nan, 1.0, 0.0]])
    truth2 = np.vstack([truth, [1.0, 1.0, 0.0]])
    assert wind_metrics(est2, truth2)["samples"] == 4


def test_correlation_and_direction_wrap():
    a = np.array([0.0, 1.0, 2.0, 3.0])
    m = wind_metrics(np.column_stack([a, -a]), np.column_stack([2 * a + 1, a]))
    assert m["n_corr"] == pytest.approx(1.0) and m["e_corr"] == pytest.approx(-1.0)
    # from 350 vs from 10 deg is a 20 deg error, not 340
    assert np.degrees(angle_difference(np.radians(350.0), np.radians(10.0))) == pytest.approx(-20)
    e = wind_from_speed_direction(5.0, np.radians(350.0))
    w = wind_from_speed_direction(5.0, np.radians(10.0))
    m = wind_metrics(np.array([e]), np.array([w]))
    assert m["direction_mae_deg"] == pytest.approx(20.0)


def test_block_means_and_windowed_metrics():
    t = np.arange(0.0, 10.0, 1.0)
    v = np.column_stack([t, 2 * t])
    tm, m = block_means(t, v, 5.0)
    assert np.allclose(tm, [2.5, 7.5]) and np.allclose(m, [[2.0, 4.0], [7.0, 14.0]])
    v[5:9, 0] = np.nan  # 1 of 5 samples left in block 2, column 0: dropped there
    tm, m = block_means(t, v, 5.0)
    assert np.isnan(m[1, 0]) and m[1, 1] == pytest.approx(14.0)
    # constant error of +1 m/s north: every block mean is off by +1
    tt = np.arange(0.0, 60.0, 0.1)
    truth = np.column_stack([4 + np.sin(tt), 3 + np.cos(tt), 0 * tt])
    w = windowed_metrics(tt, truth + [1.0, 0.0, 0.0], truth, 10.0)
    assert w["windows"] == 6
    assert w["n_mean_error"] == pytest.approx(1.0) and w["n_rmse"] == pytest.approx(1.0)
    assert w["e_rmse"] == pytest.approx(0.0, abs=1e-12)


def test_wind_from_the_west_is_blowing_east_and_270_deg():
    """Convention: blowing-to NED inside, meteorological FROM direction in the report."""
    wn, we = wind_from_speed_direction(5.0, np.radians(270.0))
    assert wn == pytest.approx(0.0, abs=1e-12) and we == pytest.approx(5.0)
    assert np.degrees(direction_from(0.0, 5.0)) == pytest.approx(270.0)
    t = np.arange(0.0, 60.0, 0.1)
    truth = np.column_stack([0 * t, 5 + 0 * t])
    m = wind_metrics(truth, truth)
    assert m["truth_direction_deg"] == pytest.approx(270.0)
    # an estimate from 260 deg (5 m/s) is -10 deg off
    e = np.tile(wind_from_speed_direction(5.0, np.radians(260.0)), (len(t), 1))
    m = wind_metrics(e, truth)
    assert m["direction_mean_error_deg"] == pytest.approx(-10.0)
    assert m["est_direction_deg"] == pytest.approx(260.0)


def test_tower_csv_from_the_west_reads_270(tmp_path):
    """Through the tower reader: u = +5 m/s (toward east) is wind from 270 deg."""
    t = np.arange(0.0, 60.0, 0.1)
    stamps = pd.to_datetime(1781517600.0 + t, unit="s", utc=True)
    rows = "\n".join(
        f"{s.strftime('%Y-%m-%dT%H:%M:%S.%f')[:-3]}Z,5.000,0.000,0.000" for s in stamps
    )
    path = tmp_path / "tower.csv"
    path.write_text("time,u_10,v_10,w_10\n" + rows + "\n")
    est = _estimates_flight(t, np.column_stack([0 * t, 5 + 0 * t, 0 * t]), utc=1781517600.0)
    c = compare(est, path)
    m = c.rows[0].metrics
    assert m["truth_direction_deg"] == pytest.approx(270.0)
    assert m["speed_rmse"] == pytest.approx(0.0, abs=1e-9)
    assert c.rows[0].truth_height == 10.0


# ----------------------------------------------------------------------------- synthetic
def _turbulence(rng, t, sigma=1.0, tau=3.0):
    """Band-limited random signal (first-order filtered white noise), std ~sigma."""
    x = np.zeros(len(t))
    dt = t[1] - t[0]
    a = math.exp(-dt / tau)
    w = rng.normal(0.0, sigma * math.sqrt(1 - a * a), len(t))
    for i in range(1, len(t)):
        x[i] = a * x[i - 1] + w[i]
    return x


def _estimates_flight(t, wind, utc=None, name="tekf", extra=None, origin=None):
    cols = {"t": t, "wind_n": wind[:, 0], "wind_e": wind[:, 1]}
    if wind.shape[1] > 2:
        cols["wind_d"] = wind[:, 2]
    cols.update(extra or {})
    s = Stream(name, cols, attrs={"filter": name, "segment": "given"})
    return Flight({name: s}, FlightMeta(format="dataflash", utc_epoch=utc, origin=origin))


def _truth_flight(t_truth, wind, utc=None, height=None, name="wind_truth"):
    cols = {"t": t_truth, "wind_n": wind[:, 0], "wind_e": wind[:, 1], "wind_d": wind[:, 2]}
    attrs = {} if height is None else {"height": height}
    return Flight(
        {name: Stream(name, cols, attrs=attrs)}, FlightMeta(format="tower", utc_epoch=utc)
    )


@pytest.fixture(scope="module")
def synthetic():
    """A wind w(t) on a fine clock; estimates = w(t - LAG) + BIAS at 50 Hz on the log clock;
    truth = w at 10 Hz on a logger clock whose UTC start differs and that runs OFFSET ahead."""
    rng = np.random.default_rng(7)
    tf = np.arange(-20.0, 260.0, 0.002)
    w = np.column_stack(
        [-4 + _turbulence(rng, tf), 7 + _turbulence(rng, tf), 0.5 * _turbulence(rng, tf)]
    )
    lag, offset, bias = 0.36, 0.8, np.array([0.5, -0.3, 0.1])
    fe, te = 1781517600.0, 1781517600.0 + 20.8  # the logger starts 20.8 s of UTC later

    def w_at(t):
        return np.column_stack([np.interp(t, tf, w[:, j]) for j in range(3)])

    t_est = np.arange(0.0, 200.0, 0.02)
    est = _estimates_flight(t_est, w_at(t_est - lag) + bias, utc=fe)
    tau = np.arange(0.0, 240.0, 0.1)  # truth clock; flight time = tau + 20.8 - 0.8
    truth = _truth_flight(tau, w_at(tau + (te - fe) - offset), utc=te)
    return {"est": est, "truth": truth, "lag": lag, "offset": offset, "bias": bias, "w_at": w_at}


def test_lag_and_offset_recovered_on_a_synthetic_pair(synthetic):
    s = synthetic
    c = compare(s["est"], s["truth"], offset=s["offset"], lag="auto")
    r = c.rows[0]
    assert r.shift == pytest.approx(20.0, abs=1e-6)
    assert abs(r.lag.lag - s["lag"]) < 0.05
    assert r.lag.correlation > 0.95 and r.lag_applied == r.lag.lag
    # after the alignment the errors are the bias
    m = r.metrics
    for j, c_ in enumerate("ned"):
        assert m[f"{c_}_mean_error"] == pytest.approx(s["bias"][j], abs=0.02)
        assert m[f"{c_}_rmse"] == pytest.approx(abs(s["bias"][j]), abs=0.05)
    # the estimated lag is reported but not applied without --lag
    c0 = compare(s["est"], s["truth"], offset=s["offset"])
    assert c0.rows[0].lag.lag == pytest.approx(r.lag.lag) and c0.rows[0].lag_applied == 0.0
    assert c0.rows[0].metrics["n_rmse"] > m["n_rmse"] + 0.05
    # without the clock offset the truth lands 0.8 s late: the estimates seem less late
    c1 = compare(s["est"], s["truth"], offset=0.0)
    assert c1.rows[0].lag.lag == pytest.approx(s["lag"] - s["offset"], abs=0.05)


def test_metrics_after_alignment_equal_hand_computed_values(synthetic):
    s = synthetic
    c = compare(s["est"], s["truth"], offset=s["offset"], lag=s["lag"])
    r = c.rows[0]
    # by hand: the truth samples whose flight time + lag lies inside the estimates (0-200 s)
    tau = s["truth"]["wind_truth"].t
    t = tau + 20.0
    keep = (t + s["lag"] >= 0.0) & (t + s["lag"] <= s["est"]["tekf"].t[-1])
    wt = s["w_at"](t[keep])
    we = wt + s["bias"]  # est(t + lag) = w(t) + bias
    ds = np.hypot(we[:, 0], we[:, 1]) - np.hypot(wt[:, 0], wt[:, 1])
    m = r.metrics
    assert m["samples"] == keep.sum()
    assert m["speed_mean_error"] == pytest.approx(ds.mean(), abs=1e-6)
    assert m["speed_rmse"] == pytest.approx(math.sqrt(np.mean(ds**2)), abs=1e-6)
    for j, k in enumerate("ned"):
        assert m[f"{k}_mean_error"] == pytest.approx(s["bias"][j], abs=1e-6)
        assert m[f"{k}_rmse"] == pytest.approx(abs(s["bias"][j]), abs=1e-6)
    ddir = np.degrees(
        angle_difference(direction_from(we[:, 0], we[:, 1]), direction_from(wt[:, 0], wt[:, 1]))
    )
    assert m["direction_mae_deg"] == pytest.approx(np.abs(ddir).mean(), abs=1e-4)
    assert m["truth_speed_mean"] == pytest.approx(np.hypot(wt[:, 0], wt[:, 1]).mean(), abs=1e-6)


def test_gaps_are_not_bridged_and_are_reported(synthetic):
    s = synthetic
    e = s["est"]["tekf"]
    cut = (e.t > 100.0) & (e.t < 103.0)  # a 3 s hole in the estimates
    est = Flight({"tekf": e.select(~cut)}, s["est"].meta)
    r = compare(est, s["truth"], offset=s["offset"], lag=s["lag"]).rows[0]
    assert r.gaps["count"] == 1 and r.gaps["total"] == pytest.approx(3.0, abs=0.25)
    full = compare(s["est"], s["truth"], offset=s["offset"], lag=s["lag"]).rows[0]
    assert full.metrics["samples"] - r.metrics["samples"] == pytest.approx(29, abs=2)
    assert np.isnan(r.aligned["est_n"][(r.aligned["t"] > 100.2) & (r.aligned["t"] < 102.8)]).all()


def test_windows_and_skip_transient(synthetic):
    s = synthetic
    r = compare(s["est"], s["truth"], offset=0.8, lag=0.36, start=50.0, end=150.0).rows[0]
    assert r.window == (50.0, 150.0)
    assert r.aligned["t"].min() >= 50.0 and r.aligned["t"].max() <= 150.0
    assert r.metrics["duration"] == pytest.approx(100.0, abs=0.2)
    r = compare(s["est"], s["truth"], offset=0.8, lag=0.36, skip_transient=30.0).rows[0]
    assert r.aligned["t"].min() >= 30.0
    r = compare(s["est"], s["truth"], offset=0.8, lag=0.36, window=20.0).rows[0]
    assert r.windowed["windows"] == 9  # truth from 20 s on the log clock, estimates to 200 s
    assert r.windowed["n_mean_error"] == pytest.approx(0.5, abs=1e-6)


def test_tower_level_nearest_to_the_aircraft(synthetic):
    s = synthetic
    t = s["est"]["tekf"].t
    base = s["truth"]["wind_truth"]
    streams = {}
    for k, h in enumerate((10.0, 20.0, 30.0)):
        cols = dict(base.columns)
        cols["wind_n"] = cols["wind_n"] + 0.1 * k  # tell the levels apart
        name = "wind_truth" if k == 0 else f"wind_truth_{k}"
        streams[name] = Stream(name, cols, attrs={"height": h})
    truth = Flight(streams, s["truth"].meta)
    extra = {"pos_n": 0 * t, "pos_e": 0 * t, "pos_d": -19.0 + 0 * t}
    est = _estimates_flight(
        t, np.column_stack([s["est"]["tekf"][c] for c in ("wind_n", "wind_e", "wind_d")]),
        utc=s["est"].meta.utc_epoch, extra=extra,
    )  # fmt: skip
    r = compare(est, truth, offset=0.8, lag=0.36).rows[0]
    assert r.truth_stream == "wind_truth_1" and r.truth_height == 20.0
    assert r.height_difference == pytest.approx(-1.0)
    assert r.metrics["n_mean_error"] == pytest.approx(0.4, abs=1e-6)
    r = compare(est, truth, offset=0.8, lag=0.36, height=30.0).rows[0]
    assert r.truth_stream == "wind_truth_2"
    with pytest.raises(WindcliError, match="no level at 45"):
        compare(est, truth, offset=0.8, height=45.0)


def test_clock_problems_are_errors(synthetic):
    s = synthetic
    no_utc = Flight(s["truth"].streams, FlightMeta(format="tower"))
    with pytest.raises(WindcliError, match="no UTC time"):
        compare(s["est"], no_utc)
    # with --offset the clocks are related by it alone: flight = truth clock - offset
    r = compare(s["est"], no_utc, offset=-20.0, lag=0.36).rows[0]
    assert r.shift == pytest.approx(20.0)
    assert r.metrics["n_rmse"] == pytest.approx(0.5, abs=1e-6)
    with pytest.raises(WindcliError, match="does not overlap"):
        compare(s["est"], s["truth"], offset=5000.0)


# ----------------------------------------------------------------------------- sample hover
@pytest.fixture(scope="module")
def est_dir(tmp_path_factory):
    """``windcli estimate`` of the sample hover with the TEKF and the static map.

    calibration/sk8_paper.toml has no tilt map (the static filter needs one), so the
    calibration is fitted on the sample calibration hover first, as the README does.
    """
    from windcli.calibrate import calibrate, write_toml
    from windcli.estimate import estimate

    d = tmp_path_factory.mktemp("compare")
    cal = calibrate(
        SAMPLES / "quad_calibration.bin",
        SAMPLES / "quad_calibration_trisonica.txt",
        mass=7.91,
        clock_offset=TRISONICA_OFFSET,
    )
    toml = write_toml(cal, d / "sk8_sim.toml")
    out = d / "quad_hover"
    estimate(HOVER, toml, filters=["tekf", "static"], out=out)
    return out


@pytest.mark.parametrize(
    "truth, extra",
    [(TRUTH_PARQUET, []), (TRISONICA, ["--offset", TRISONICA_OFFSET])],
    ids=["simulator-truth", "trisonica"],
)
def test_cli_on_the_sample_hover(est_dir, truth, extra):
    r = run(est_dir, "--truth", truth, "--skip-transient", 10, "--json", *extra)
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    rows = {e["estimator"]: e for e in rep["estimators"]}
    assert set(rows) == {"tekf", "static"}
    for name, bound in RMSE_BOUND.items():
        e = rows[name]
        assert 0.05 < e["speed_rmse"] < bound, (name, e["speed_rmse"])
        assert e["samples"] > 400 and e["duration"] > 85.0
        assert e["direction_mae_deg"] < 10.0
        assert e["lag"] is not None and e["lag_applied"] == 0.0
    assert rows["tekf"]["vertical"] and not rows["static"]["vertical"]
    # the health bits (windcli.filters.health): every row healthy; static has nothing to flag
    assert rows["tekf"]["healthy_fraction"] == 1.0 and rows["static"]["healthy_fraction"] == 1.0
    assert rows["static"]["d_rmse"] is None  # the static map gives no vertical wind
    # the sample's wind: 8 m/s from 300 deg (quad_hover_README.txt)
    assert rows["tekf"]["truth_direction_deg"] == pytest.approx(300.0, abs=5.0)
    if truth == TRUTH_PARQUET:  # the simulator's truth is the wind at the vehicle
        assert rows["tekf"]["distance"] < 1.0 and abs(rows["tekf"]["height_difference"]) < 1.0
    else:
        assert rows["tekf"]["distance"] is None


def test_cli_offset_shifts_the_estimated_lag(est_dir):
    def lag(*extra):
        r = run(est_dir, "--truth", TRISONICA, "--skip-transient", 10, "--csv", *extra)
        assert r.exit_code == 0, r.output
        return {
            row["estimator"]: float(row["lag"]) for row in csv.DictReader(io.StringIO(r.stdout))
        }

    with_offset, without = lag("--offset", TRISONICA_OFFSET), lag()
    for k in ("tekf", "static"):
        assert without[k] == pytest.approx(with_offset[k] - TRISONICA_OFFSET, abs=0.05)


def test_cli_table_max_rmse_plots_and_aligned(est_dir, tmp_path):
    plots, aligned = tmp_path / "plots", tmp_path / "paired.parquet"
    r = run(est_dir, "--truth", TRUTH_PARQUET, "--skip-transient", 10, "--window", 10,
            "--plot", plots, "--aligned", aligned, "--max-rmse", 0.72)  # fmt: skip
    # measured: tekf 0.63, static 0.81 -> only static is over 0.72
    assert r.exit_code == 1, r.output
    assert "speed RMSE" in r.output and "block means" in r.output
    last = r.output.strip().splitlines()[-1]
    assert "--max-rmse" in last and "static" in last and "tekf" not in last
    for p in plots.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    assert sorted(p.name for p in plots.iterdir()) == sorted(
        ["compare_timeseries.png", "compare_error_hist.png", "compare_scatter.png"]
    )
    df = pd.read_parquet(aligned)
    assert set(df["estimator"]) == {"tekf", "static"}
    s = df[(df["estimator"] == "tekf") & df["valid"]]
    rmse = math.sqrt(np.mean((s["est_speed"] - s["truth_speed"]) ** 2))
    line = next(ln for ln in r.output.splitlines() if ln.startswith("tekf "))
    assert f"{rmse:.3f}" in line
    # existing outputs are not replaced without --force
    r = run(est_dir, "--truth", TRUTH_PARQUET, "--aligned", aligned)
    assert r.exit_code == 2
    one_error_line(r, "exists", "--force")
    r = run(est_dir / "tekf.parquet", "--truth", TRUTH_PARQUET, "--max-rmse", 5)
    assert r.exit_code == 0, r.output


def test_cli_airborne_finds_the_airborne_part(tmp_path):
    from windcli.estimate import estimate

    out = tmp_path / "given"
    estimate(HOVER, ROOT / "calibration" / "sk8_paper.toml", ["tekf"], start=0.5, end=125, out=out)
    r = run(out, "--truth", TRUTH_PARQUET, "--airborne", "--json")
    assert r.exit_code == 0, r.output
    e = json.loads(r.stdout)["estimators"][0]
    assert 5.0 < e["window_start"] < 20.0 and 100.0 < e["window_end"] < 118.0
    assert any("airborne part" in n for n in e["notes"])
    r = run(out, "--truth", TRUTH_PARQUET, "--airborne", "--start", 20)
    assert r.exit_code == 2
    one_error_line(r, "exclude")


def _write(path, text):
    path.write_text(text)
    return path


def test_cli_bad_truth_is_one_line_and_exit_2(est_dir, tmp_path):
    no_time = _write(tmp_path / "no_time.csv", "u_10,v_10,w_10\n1,2,0\n1,2,0\n")
    r = run(est_dir, "--truth", no_time, "--truth-format", "tower")
    assert r.exit_code == 2
    one_error_line(r, "no_time.csv", "time")

    rows = "".join(f"2026-06-15T10:00:{k:02d}.000Z,NAN,NAN,NAN\n" for k in range(30))
    all_nan = _write(tmp_path / "all_nan.csv", "time,u_10,v_10,w_10\n" + rows)
    r = run(est_dir, "--truth", all_nan)
    assert r.exit_code == 2
    one_error_line(r, "all_nan.csv")

    rows = "".join(f"2017-06-06T09:36:{k:02d}.000Z,1.0,2.0,0.0\n" for k in range(30))
    elsewhen = _write(tmp_path / "elsewhen.csv", "time,u_10,v_10,w_10\n" + rows)
    r = run(est_dir, "--truth", elsewhen)
    assert r.exit_code == 2
    one_error_line(r, "elsewhen.csv", "does not overlap")

    # the simulator truth without its metadata: no UTC epoch, the estimates have one
    bare = tmp_path / "bare_truth.parquet"
    pd.read_parquet(TRUTH_PARQUET)[["t", "wind_n", "wind_e", "wind_d"]].to_parquet(bare)
    r = run(est_dir, "--truth", bare)
    assert r.exit_code == 2
    one_error_line(r, "bare_truth.parquet", "UTC", "--offset")
    r = run(est_dir, "--truth", bare, "--offset", 0, "--json")  # the same clock: fine
    assert r.exit_code == 0, r.output

    r = run(est_dir, "--truth", tmp_path / "missing.csv")
    assert r.exit_code == 2
    one_error_line(r, "missing.csv", "no such file")
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    r = run(est_dir, "--truth", junk)
    assert r.exit_code == 2
    one_error_line(r, "junk.bin")
    r = run(tmp_path, "--truth", TRUTH_PARQUET)  # a folder without estimates
    assert r.exit_code == 2
    one_error_line(r, "estimates")
    r = run(est_dir, "--truth", TRUTH_PARQUET, "--lag", "soon")
    assert r.exit_code == 2 and "Traceback" not in r.output


def test_lag_estimate_joint_components():
    """Two components correlated jointly give the lag of the pair."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 200.0, 0.02)
    x = np.column_stack([_turbulence(rng, t, tau=1.0), _turbulence(rng, t, tau=1.0)])
    tb = np.arange(0.0, 199.0, 0.1)
    b = np.column_stack([np.interp(tb - 0.55, t, x[:, j]) for j in range(2)])
    lag = estimate_lag(t, x, tb, b, max_lag=3.0)
    assert lag.lag == pytest.approx(0.55, abs=0.03) and lag.correlation > 0.95


# ----------------------------------------------------------------------------- --against-onboard
def test_onboard_wind_as_a_peer():
    """The autopilot's own estimate (wind_onboard) as the reference: errors by hand."""
    from windcli.compare.core import onboard_truth

    t = np.arange(0.0, 60.0, 0.1)
    w = np.column_stack([np.full(len(t), 3.0), np.full(len(t), -2.0), np.zeros(len(t))])
    log = _estimates_flight(t, w + [0.5, 0.0, 0.0], utc=1.7e9, name="tekf")
    log.add(Stream("wind_onboard", {"t": t, "wind_n": w[:, 0], "wind_e": w[:, 1]},
                   attrs={"source": "XKF2"}))  # fmt: skip
    ref = onboard_truth(log)
    assert list(ref.streams) == ["wind_truth"] and ref["wind_truth"].attrs["source"] == "XKF2"
    comp = compare(Flight({"tekf": log["tekf"]}, log.meta), ref)
    m = comp.rows[0].metrics
    assert m["n_mean_error"] == pytest.approx(0.5) and m["e_rmse"] == pytest.approx(0.0, abs=1e-12)
    assert m["speed_mean_error"] == pytest.approx(math.hypot(3.5, 2.0) - math.hypot(3.0, 2.0))


def test_cli_against_onboard_errors(est_dir, tmp_path):
    r = run(est_dir)
    one_error_line(r, "--truth", "--against-onboard")
    r = run(est_dir, "--truth", TRUTH_PARQUET, "--against-onboard", HOVER)
    one_error_line(r, "either")
    r = run(est_dir, "--against-onboard", HOVER)  # the sample log has no onboard wind
    assert r.exit_code == 2
    one_error_line(r, "quad_hover.bin", "no onboard wind estimate")


def test_cli_against_onboard_on_a_real_tlog(tmp_path):
    from conftest import real_log
    from windcli.ingest import load

    log = real_log("mavlink/quadplane_sitl.tlog")
    # any estimates on the log's clock: the autopilot's own wind, shifted by 1 m/s north
    f = load(log)
    s = f["wind_onboard"]
    est = Flight({"peer": Stream("peer", {"t": s.t, "wind_n": s["wind_n"] + 1.0,
                                          "wind_e": s["wind_e"]}, attrs={"filter": "peer"})},
                 f.meta)  # fmt: skip
    est.write(tmp_path / "est")
    r = run(tmp_path / "est", "--against-onboard", log, "--json")
    assert r.exit_code == 0, r.output
    row = json.loads(r.output)["estimators"][0]
    assert row["n_mean_error"] == pytest.approx(1.0, abs=1e-6)


def test_paper_iekf_vertical_wind_is_compared_but_marked_unreliable(tmp_path):
    """With model = paper, iekf / ekf write wind_d with a std that leaves out the thrust
    model's error (vertical NEES 11-15 on simulated hovers, benchmarks/quad_campaign.py):
    the estimates say so in their attrs and compare prints it beside the figures; the
    default (realistic) iekf carries a thrust-scale uncertainty and is not marked, nor is
    the TEKF."""
    from windcli.estimate import estimate
    from windcli.filters import iekf

    cal = ROOT / "calibration" / "sk8_paper.toml"
    out = tmp_path / "iekf"
    estimate(HOVER, cal, ["iekf", "tekf"], out=out)
    paper = tmp_path / "paper"
    estimate(HOVER, cal, ["iekf"], out=paper, configs={"iekf": iekf.Config(model="paper")})
    r = run(out, "--truth", TRUTH_PARQUET, "--skip-transient", 10, "--json")
    assert r.exit_code == 0, r.output
    rows = {e["estimator"]: e for e in json.loads(r.stdout)["estimators"]}
    assert rows["iekf"]["vertical"] and rows["tekf"]["vertical"]
    for name in ("iekf", "tekf"):
        assert not any("marked unreliable" in n for n in rows[name]["notes"]), name
    r = run(paper, "--truth", TRUTH_PARQUET, "--skip-transient", 10, "--json")
    e = json.loads(r.stdout)["estimators"][0]
    assert e["vertical"] and any("marked unreliable" in n for n in e["notes"])
    r = run(paper, "--truth", TRUTH_PARQUET, "--skip-transient", 10)
    assert "marked unreliable" in r.output


# ----------------------------------------------------------------------------- wrong truth
def _lag_warnings(c):
    return [w for w in c.rows[0].warnings if "right truth file" in w]


def test_the_wrong_truth_and_a_lag_at_the_limit_are_warned_of(synthetic):
    """Issue 15: a lag stuck at the search limit and a truth from another flight were printed
    as results without a word."""
    s = synthetic
    assert _lag_warnings(compare(s["est"], s["truth"], offset=s["offset"])) == []
    # another day's truth: the same statistics, an independent realisation
    rng = np.random.default_rng(8)
    tau = s["truth"]["wind_truth"].t
    other = np.column_stack(
        [-4 + _turbulence(rng, tau), 7 + _turbulence(rng, tau), 0.5 * _turbulence(rng, tau)]
    )
    wrong = _truth_flight(tau, other, utc=s["truth"].meta.utc_epoch)
    w = _lag_warnings(compare(s["est"], wrong, offset=s["offset"]))
    assert len(w) == 1 and "hardly correlate" in w[0]
    # the right truth, its clock 30 s off: the peak lies beyond the +-5 s searched
    w = _lag_warnings(compare(s["est"], s["truth"], offset=s["offset"] + 30.0))
    assert len(w) == 1 and "at the search limit" in w[0] or "hardly correlate" in w[0]


def test_a_constant_truth_gets_a_note_not_a_wrong_file_warning():
    t = np.arange(0.0, 120.0, 0.1)
    wind = np.tile([3.0, 2.0, 0.0], (len(t), 1))
    rng = np.random.default_rng(1)
    est = _estimates_flight(t, wind + rng.normal(0, 0.2, wind.shape))
    c = compare(est, _truth_flight(t, wind + rng.normal(0, 0.05, wind.shape)))  # sensor noise
    assert c.rows[0].lag is not None and abs(c.rows[0].lag.correlation) < 0.3
    assert _lag_warnings(c) == []
    assert any("nearly constant" in n for n in c.rows[0].notes)


def test_a_truth_in_the_wrong_units_is_warned_of():
    t = np.arange(0.0, 120.0, 0.1)
    rng = np.random.default_rng(2)
    wind = np.column_stack([-4 + _turbulence(rng, t), 7 + _turbulence(rng, t), 0 * t])
    c = compare(_estimates_flight(t, wind), _truth_flight(t, wind * 100.0))  # cm/s
    assert any("beyond any surface wind" in w for w in c.rows[0].warnings)


# ----------------------------------------------------------------------------- relative clocks
def test_a_truth_with_relative_stamps_is_never_re_based_silently(tmp_path):
    """Issue 15: a tower CSV stamped 30.4 ... 713.2 s (seconds since its logger started) was
    re-based to 0 and compared as if its clock were the log's."""
    rng = np.random.default_rng(3)
    tf = np.arange(0.0, 800.0, 0.1)
    w = np.column_stack([-4 + _turbulence(rng, tf), 7 + _turbulence(rng, tf)])
    est = _estimates_flight(tf, np.column_stack([w, 0 * tf]))  # no UTC on the log either
    stamps = np.round(np.arange(30.4, 713.25, 0.1), 1)  # the log's clock, not from 0
    wi = np.column_stack([np.interp(stamps, tf, w[:, j]) for j in range(2)])
    path = tmp_path / "tower.csv"
    lines = ["time,u_10,v_10"] + [
        f"{s:.1f},{e:.3f},{n:.3f}" for s, n, e in zip(stamps, wi[:, 0], wi[:, 1], strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    from windcli.errors import LogError

    with pytest.raises(LogError, match=r"unknown start .*--offset.*time_base"):
        compare(est, path)
    # the user says the stamps are the log's clock: they are used as written
    (tmp_path / "m.toml").write_text(
        'time = "time"\ntime_base = "log"\n[[level]]\nheight = 10.0\nu = "u_10"\nv = "v_10"\n'
    )
    from windcli.io import read

    truth = read(path, format="tower", columns=tmp_path / "m.toml")
    r = compare(est, truth).rows[0]
    assert r.shift == pytest.approx(30.4) and r.metrics["n_rmse"] < 0.01
    # or gives --offset, which relates the stamps as written: here the clocks are equal
    r = compare(est, path, offset=0.0).rows[0]
    assert r.shift == pytest.approx(30.4) and r.metrics["n_rmse"] < 0.01
    r = compare(est, path, offset=5.0).rows[0]  # a truth clock 5 s ahead
    assert r.shift == pytest.approx(25.4) and r.metrics["n_rmse"] > 0.3


def test_a_log_that_starts_in_the_air_does_not_pick_a_tower_level_by_its_height():
    """Issue 18: heights count from the first GPS fix; for a log that starts flying that is
    not the ground, and the nearest level by it was the wrong one."""
    from windcli.estimate import estimate
    from windcli.ingest import load

    f = load(SAMPLES / "fixedwing_survey.data")  # starts at cruise, 15 m/s
    res = estimate(f, None, filters=["mekf"], start=20.0, end=80.0)
    assert res["mekf"].attrs["height_origin"] == "air"
    est = Flight({"mekf": res["mekf"]}, f.meta)
    r = compare(est, SAMPLES / "fixedwing_survey_tower.csv").rows[0]
    assert any("height above the ground is unknown (the log starts in the air" in n
               for n in r.notes)  # fmt: skip
    hover = load(SAMPLES / "quad_hover.bin")
    from windcli.estimate import height_origin

    assert height_origin(hover) == "ground"


def test_plots_leave_out_the_scatter_of_a_constant_truth_and_carry_the_std(tmp_path):
    """Issue 18: the scatter is a smear for a constant truth; the time series had no band."""
    from windcli.compare.plot import plot_comparison

    t = np.arange(0.0, 120.0, 0.1)
    rng = np.random.default_rng(4)
    wind = np.tile([3.0, 2.0, 0.0], (len(t), 1))
    sd = {f"wind_{c}_std": 0.2 + 0 * t for c in "ned"}
    est = _estimates_flight(t, wind + rng.normal(0, 0.2, wind.shape), extra=sd)
    c = compare(est, _truth_flight(t, wind))
    assert np.allclose(c.rows[0].aligned["std_n"], 0.2)
    names = [p.name for p in plot_comparison(c, tmp_path / "p")]
    assert names == ["compare_timeseries.png", "compare_error_hist.png"]
    gust = wind + np.column_stack([_turbulence(rng, t), _turbulence(rng, t), 0 * t])
    c = compare(_estimates_flight(t, gust, extra=sd), _truth_flight(t, gust))
    assert len(plot_comparison(c, tmp_path / "q")) == 3  # a varying truth: the scatter too
