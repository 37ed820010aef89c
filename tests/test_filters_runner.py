"""The shared filter runner: schedule, missing streams, divergence, packaging."""

import re

import numpy as np
import pytest

from windcli.calibrate import read_toml
from windcli.filters import FILTERS, runner, tekf
from windcli.flight import Flight, Stream

CAL = "calibration/sk8_paper.toml"


def test_schedule_tiny_flight():
    t_in = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    gps = np.array([-0.05, 0.1, 0.25, 0.4, 0.5])  # before, tie, between, tie at end, after
    vel = np.array([0.1, 0.3])
    s = runner.build_schedule(t_in, {"gps_pos": gps, "gps_vel": vel}, ("gps_pos", "gps_vel"))
    # leading measurement and trailing one dropped; at ties measurements come first
    assert s.t.tolist() == [0.0, 0.1, 0.1, 0.1, 0.2, 0.25, 0.3, 0.3, 0.4, 0.4]
    assert s.kind.tolist() == [0, 1, 2, 0, 0, 1, 2, 0, 1, 0]
    assert s.index.tolist() == [0, 1, 0, 1, 2, 2, 1, 3, 3, 4]
    assert s.kind.dtype == np.int8 and s.index.dtype == np.int64 and s.t.dtype == np.float64
    assert s.counts() == {"input": 5, "gps_pos": 3, "gps_vel": 2}
    s2 = runner.build_schedule(t_in, {"gps_pos": gps}, ("gps_pos", "gps_vel"), start=0.15, end=0.3)
    assert s2.t.tolist() == [0.2, 0.25, 0.3] and s2.kind.tolist() == [0, 1, 0]


def test_schedule_no_input_in_range():
    with pytest.raises(runner.FilterError, match="no input sample"):
        runner.build_schedule(np.array([0.0, 1.0]), {}, ("gps_pos",), start=2.0)


def _tiny_flight(with_gps=True, n=40):
    t = np.arange(n) * 0.1 + 1.0
    f = Flight()
    f.add(Stream("attitude", {"t": t, "roll": 0 * t, "pitch": 0 * t, "yaw": 0 * t}))
    if with_gps:
        tg = t[::2]
        f.add(
            Stream(
                "gps",
                {"t": tg, "pos_n": 0 * tg, "pos_e": 0 * tg, "pos_d": 0 * tg - 10.0},
            )
        )
    return f


def _projection_cal():
    from windcli.models.thrust import ProjectionThrust

    cal = read_toml(CAL)
    cal.thrust = ProjectionThrust(cal.mass)
    return cal


def test_missing_stream_names_it_and_alternatives():
    cal = read_toml(CAL)  # polynomial thrust: needs motors and battery too
    f = _tiny_flight(with_gps=False)
    with pytest.raises(runner.FilterError) as e:
        runner.run("tekf", f, cal)
    msg = str(e.value)
    assert "gps" in msg and "motors" in msg and "battery" in msg and "static" in msg


def test_unknown_filter():
    with pytest.raises(runner.FilterError, match="unknown filter"):
        runner.run("nope", _tiny_flight(), _projection_cal())
    assert set(FILTERS) >= {"tekf", "static"}


def test_packaging_tiny_flight_at_rest():
    cal = _projection_cal()
    est = runner.run("tekf", _tiny_flight(), cal)
    assert est["t"].tolist() == (np.arange(40) * 0.1 + 1.0).tolist()
    for c in tekf.STATES:
        assert np.all(np.isfinite(est[c])) and np.all(est[c + "_std"] > 0)
    nis = est["nis_gps_pos"]
    # GPS at 5 Hz on a 10 Hz input: an update in every second row (the tie rows); the fix
    # tied with the first input is applied just after it and shows in row 1
    assert np.isnan(nis[0]) and np.isfinite(nis[1]) and np.isfinite(nis[2::2]).all()
    assert np.isnan(nis[3::2]).all()
    assert np.isnan(est["nis_gps_vel"]).all()
    a = est.attrs
    assert (
        a["filter"] == "tekf" and a["calibration"] == "sk8_paper" and len(a["flight_sha256"]) == 64
    )
    assert a["measurements"]["gps_pos"]["used"] == 20
    # at rest with zero tilt, the wind stays 0 and the position at the GPS one
    assert np.abs(est["wind_n"]).max() < 1e-9 and np.allclose(est["pos_d"], -10.0, atol=1e-6)


def test_divergence_nan_measurement_reported_with_time():
    cal = _projection_cal()
    f = _tiny_flight()
    cfg = tekf.Config()
    prep = tekf.prepare(f, cal, cfg)
    prep.measurements["gps_pos"][7, 2] = np.nan  # injected after prepare (which drops NaN rows)
    t_bad = prep.measurements["gps_pos"][7, 0]
    sched = runner.build_schedule(
        prep.inputs["t"], {"gps_pos": prep.measurements["gps_pos"][:, 0]}, tekf.MEASUREMENTS
    )
    out = runner.execute(tekf, prep, sched)
    assert out["status"][0] == 1 and out["status"][2] == pytest.approx(t_bad)


def test_divergence_broken_config_raises(monkeypatch):
    cal = _projection_cal()
    cfg = tekf.Config(gps_pos_std=(0.0, 0.0, 0.0), p0_std=(0.0, 0.0, 0.0), q_pos=0.0)
    # zero noise everywhere is refused up front by the settings check ...
    with pytest.raises(runner.FilterError, match=r"gps_pos_std = \[0.0, 0.0, 0.0\]: expected"):
        runner.run("tekf", _tiny_flight(), cal, cfg)
    # ... and without that check the kernel's singular innovation covariance stops it
    monkeypatch.setattr(runner.validate, "check_config", lambda *a, **k: None)
    with pytest.raises(runner.FilterDiverged) as e:
        runner.run("tekf", _tiny_flight(), cal, cfg)
    assert e.value.time == pytest.approx(1.0) and "diverged at t = 1.000 s" in str(e.value)


def test_nan_measurement_rows_dropped_and_counted():
    cal = _projection_cal()
    f = _tiny_flight()
    f["gps"]["pos_n"][3] = np.nan
    est = runner.run("tekf", f, cal)
    m = est.attrs["measurements"]["gps_pos"]
    assert m["dropped_nonfinite"] == 1 and m["used"] == 19
    assert np.all(np.isfinite(est["wind_n"]))


# ------------------------------------------------------- plausibility and unusable streams
SAMPLES = "sample_logs"


@pytest.fixture(scope="module")
def survey():
    from windcli.ingest import load

    return load(f"{SAMPLES}/fixedwing_survey.data")


@pytest.fixture(scope="module")
def hover():
    from windcli.ingest import load

    return load(f"{SAMPLES}/quad_hover.bin")


def _gps_jump(flight, t_jump, north=1.0e6):
    """A copy of ``flight`` whose GPS jumps ``north`` m (lat and pos_n) at ``t_jump`` and
    stays there."""
    import copy

    f = copy.deepcopy(flight)
    g = f["gps"]
    after = g.t > t_jump
    g.columns["lat"] = np.where(after, g["lat"] + np.degrees(north / 6.371e6), g["lat"])
    g.columns["pos_n"] = np.where(after, g["pos_n"] + north, g["pos_n"])
    return f


def test_gps_jump_of_1000_km_stops_the_filters_as_diverged(survey, hover):
    # before: fw-ekf went on to 3309 m/s winds with exit 0; v-ukf and tekf rejected every
    # fix after the jump and dead-reckoned to the end of the log without a word but a flag
    f = _gps_jump(survey, 75.0)
    for name in ("fw-ekf", "v-ukf"):
        with pytest.raises(runner.FilterDiverged) as e:
            runner.run(name, f, None)
        assert e.value.time == pytest.approx(75.0, abs=0.3), str(e.value)
        assert "gps_pos update" in str(e.value) and "1000 km" in str(e.value)
        assert "the GPS jumped" in str(e.value)
    with pytest.raises(runner.FilterDiverged, match=r"at t = 60\.\d+ s .*every gps_pos update"):
        runner.run("tekf", _gps_jump(hover, 60.0), read_toml(CAL), start=10.0, end=111.0)
    # the unmodified logs run (no false alarm)
    assert np.all(np.abs(runner.run("fw-ekf", survey, None)["wind_n"]) < 20)


def test_gps_jump_through_the_cli_exits_2(survey, tmp_path):
    from click.testing import CliRunner

    from windcli.cli import main

    folder = tmp_path / "jumped"
    _gps_jump(survey, 75.0).write(folder)
    r = CliRunner().invoke(
        main, ["estimate", str(folder), "--filter", "fw-ekf", "-o", str(tmp_path / "est")]
    )
    assert r.exit_code == 2, r.output
    assert re.search(r"^windcli: error: filter 'fw-ekf' diverged at t = 75\.[0-4]", r.output)
    assert "mean horizontal wind" not in r.output and "m/s" not in r.output
    assert "Traceback" not in r.output and not (tmp_path / "est").exists()


def test_infinite_mass_calibration_stops_as_diverged(hover):
    # a Calibration built in Python bypasses the TOML check (windcli.validate): with an
    # infinite mass the drag has no effect and the ekf's wind ran away to 887 m/s, exit 0
    from windcli.estimate import estimate

    cal = read_toml(CAL)
    cal.mass = float("inf")
    with pytest.raises(runner.FilterDiverged) as e:
        estimate(hover, cal, filters=["ekf"])
    msg = str(e.value)
    assert msg.startswith("filter 'ekf' diverged at t = ") and "beyond the physical limit" in msg
    assert "wind speed" in msg and "max_wind_speed" in msg and "calibration" in msg
    assert 10.0 < e.value.time < 111.0


def test_all_nan_gps_refuses_the_filter_by_name(hover):
    # before: ValueError "array of sample points is empty" (exit 3) from initial_state
    import copy

    from windcli.estimate import estimate

    f = copy.deepcopy(hover)
    g = f["gps"]
    for c in g.columns:
        if c != "t":
            g.columns[c] = np.full(len(g), np.nan)
    assert runner.lacking(f, "gps") == "gps (no row with finite lat, lon, alt)"
    assert runner.lacking(hover, "gps") is None
    with pytest.raises(runner.FilterError, match=r"filter 'iekf' needs stream\(s\) gps \(no row"):
        estimate(f, CAL, filters=["iekf"])
    with pytest.raises(runner.FilterError, match="no filter can run on this flight"):
        estimate(f, CAL)


def test_an_imu_too_slow_to_propagate_with_is_refused_before_running():
    """A ground station's telemetry log holds the IMU at 1-2 Hz (the 2020 Delft .data: 1.6
    Hz): the filters diverged on it (air-relative speed 102 m/s); now refused by name."""
    from windcli.ingest import load

    f = load(f"{SAMPLES}/fixedwing_survey.data")
    imu = f["imu"]
    keep = np.zeros(len(imu), bool)
    keep[::60] = True  # 100 Hz -> 1.7 Hz
    f.streams["imu"] = imu.select(keep)
    with pytest.raises(runner.FilterError, match=r"IMU, which the log holds at 1\.7 Hz"):
        runner.run("mekf", f, None, start=20.0, end=60.0)
