"""``calibrate`` from any flight (issue 15 item 2): a CSV flight record with an on-vehicle
anemometer and no motors, battery or IMU gives the static tilt map with its cross-validated
error; flight folders are inputs like logs.

The record is built from the sample calibration hover: its attitude, GPS, and the air's
velocity relative to the vehicle in body axes (``-v_r`` of the simulator's truth, plus 0.1 m/s
of anemometer noise) at 5 Hz, as a DJI-like export with a TriSonica on board would have it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from windcli.calibrate import CalibrationError, calibrate, calibrate_tilt, read_toml
from windcli.cli import main
from windcli.compare import compare
from windcli.compare.align import interpolate
from windcli.compare.core import read_truth
from windcli.estimate import estimate
from windcli.flight import Flight
from windcli.ingest import load

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
MAPPING = """time = "time"
time_format = "relative"
velocity_frame = "ned"
vehicle = "multirotor"
[columns]
lat = "latitude"
lon = "longitude"
alt = "altitude"
vel_x = "vel_n"
vel_y = "vel_e"
vel_z = "vel_d"
roll = {column = "roll", unit = "deg"}
pitch = {column = "pitch", unit = "deg"}
yaw = {column = "yaw", unit = "deg"}
anem_x = "anem_x"
anem_y = "anem_y"
anem_z = "anem_z"
"""


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """The CSV record and its mapping, ingested into a flight folder."""
    import pandas as pd

    d = tmp_path_factory.mktemp("dji")
    f = load(SAMPLES / "quad_calibration.bin")
    # the simulator's whole truth (attitude, v_r): compare's read_truth keeps the wind only
    tr = next(iter(Flight.read_file(SAMPLES / "quad_calibration_truth.parquet").streams.values()))
    t = np.arange(tr.t[0], tr.t[-1], 0.2)
    g = f["gps"]
    cols = {"time": t}
    for c, src in (("latitude", "lat"), ("longitude", "lon"), ("altitude", "alt")):
        cols[c] = interpolate(g.t, g[src], t)
    for c in ("vel_n", "vel_e", "vel_d"):
        cols[c] = interpolate(g.t, g[c], t)
    for c in ("roll", "pitch", "yaw"):
        cols[c] = np.degrees(interpolate(tr.t, np.unwrap(tr[c]) if c == "yaw" else tr[c], t))
    rng = np.random.default_rng(0)
    for c in "xyz":  # the air past the vehicle, body axes: -v_r
        cols[f"anem_{c}"] = -interpolate(tr.t, tr[f"v_r_{c}"], t) + rng.normal(0, 0.1, len(t))
    pd.DataFrame(cols).to_csv(d / "dji.csv", index=False, float_format="%.7f")
    (d / "map.toml").write_text(MAPPING)
    r = run("ingest", d / "dji.csv", "--format", "flight-csv", "--columns", d / "map.toml",
            "-o", d / "fl")  # fmt: skip
    assert r.exit_code == 0, r.output
    return d


def test_tilt_map_from_a_csv_flight_with_an_onboard_anemometer(record, tmp_path):
    out = tmp_path / "dji.toml"
    r = run("calibrate", record / "fl" / "dji", "--tilt-only", "-o", out, "--plot")
    assert r.exit_code == 0, r.output
    assert "tilt map only" in r.output and "cross-validated" in r.output
    assert (tmp_path / "dji_tilt.png").exists() and f"wrote {tmp_path / 'dji_tilt.png'}" in r.output
    cal = read_toml(out)
    assert cal.tilt_only and cal.mass is None and cal.tilt_map is not None
    v = cal.validation["tilt"]
    assert v["samples"] > 2000 and v["speed_cv_rmse"] == pytest.approx(
        cal.tilt_map.cv_rmse[cal.tilt_map.form]
    )
    # the hover's wind speed spans 2.8-9.4 m/s (5-95 %): the map must explain most of it
    assert v["speed_cv_rmse"] < 0.2 * (v["wind_speed_p5_p95"][1] - v["wind_speed_p5_p95"][0])

    # the same map as the full calibration fits on the simulator's truth at the vehicle:
    # the anemometer path (body air velocity -> NED through attitude and GPS) agrees
    full = calibrate(SAMPLES / "quad_calibration.bin", SAMPLES / "quad_calibration_truth.parquet",
                     7.91)  # fmt: skip
    tilt = np.radians([3.0, 6.0, 9.0])
    assert np.allclose(cal.tilt_map.speed(tilt), full.tilt_map.speed(tilt), atol=0.25)

    # the static filter with it on the sample hover beats the hover's own mean wind
    hover = load(SAMPLES / "quad_hover.bin")
    res = estimate(hover, cal, filters=["static"])
    row = compare(
        Flight({"static": res["static"]}, hover.meta), SAMPLES / "quad_hover_truth.parquet"
    ).rows[0]
    truth = read_truth(SAMPLES / "quad_hover_truth.parquet")["wind_truth"]
    m = (truth.t >= row.window[0]) & (truth.t <= row.window[1])
    mean_rmse = np.hypot(np.std(truth["wind_n"][m]), np.std(truth["wind_e"][m]))
    rmse = np.hypot(row.metrics["n_rmse"], row.metrics["e_rmse"])
    assert rmse < 0.7 * mean_rmse, (rmse, mean_rmse)


def test_a_tilt_only_calibration_runs_static_alone(record, tmp_path):
    cal = calibrate_tilt(load(record / "fl" / "dji"))
    res = estimate(SAMPLES / "quad_hover.bin", cal)  # the default set: static only
    assert list(res) == ["static"]
    with pytest.raises(Exception, match="tilt map only"):
        estimate(SAMPLES / "quad_hover.bin", cal, filters=["iekf"])


def test_the_full_fit_on_a_record_without_imu_points_to_tilt_only(record):
    with pytest.raises(CalibrationError, match="--tilt-only"):
        calibrate(record / "fl" / "dji", None, 7.91)
    r = run("calibrate", record / "fl" / "dji", "--mass", "7.91")
    assert r.exit_code == 2 and "--tilt-only" in r.output


def test_calibrate_takes_a_flight_folder(tmp_path):
    r = run("ingest", SAMPLES / "quad_calibration.bin", "-o", tmp_path)
    assert r.exit_code == 0, r.output
    a = calibrate(tmp_path / "quad_calibration", SAMPLES / "quad_calibration_truth.parquet", 7.91)
    b = calibrate(
        SAMPLES / "quad_calibration.bin", SAMPLES / "quad_calibration_truth.parquet", 7.91
    )
    assert np.allclose(a.drag.D2, b.drag.D2) and a.thrust.to_dict() == b.thrust.to_dict()
