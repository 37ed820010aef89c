"""``windcli simulate`` end to end: every scenario written in its real formats and read back."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from windcli import io
from windcli.cli import main
from windcli.sim import scenarios
from windcli.sim.writers.truth import read_truth


def simulate_cli(tmp_path, *args):
    r = CliRunner().invoke(main, ["simulate", *args, "-o", str(tmp_path)])
    assert r.exit_code == 0, r.output
    return r.output


def test_quad_hover_written_and_read_back(tmp_path):
    out = simulate_cli(tmp_path, "quad-hover", "--seed", "2", "--duration", "30")
    assert "quad_hover.bin" in out and "quad_hover_trisonica.txt" in out
    f = io.read(tmp_path / "quad_hover.bin")
    assert f.meta.format == "dataflash" and f.meta.vehicle_type == "multirotor"
    assert {"imu", "gps", "attitude", "motors", "battery"} <= set(f.streams)
    a = io.read(tmp_path / "quad_hover_trisonica.txt")
    truth = read_truth(tmp_path / "quad_hover_truth.parquet")
    # the mast anemometer sees the mean wind the scenario was given (7 m/s from 250 deg)
    w = a["wind_truth"]
    assert np.nanmean(w["speed"]) == pytest.approx(7.0, abs=1.0)
    assert np.degrees(np.nanmedian(w["direction_from"])) == pytest.approx(250, abs=10)
    # the capture's clock runs 0.8 s ahead of the log's GPS time, as documented
    assert a.meta.utc_epoch - (f.meta.utc_epoch + truth["t"][0]) == pytest.approx(0.8, abs=0.25)
    assert len(truth) == len(f["imu"])


def test_wind_options(tmp_path):
    simulate_cli(
        tmp_path, "quad-hover", "--duration", "20", "--wind-from", "4", "90", "--turbulence", "0"
    )
    truth = read_truth(tmp_path / "quad_hover_truth.parquet")
    assert np.allclose(truth["wind_e"], -4.0, atol=1e-9) and np.allclose(
        truth["wind_n"], 0, atol=1e-9
    )


def test_fixedwing_survey_written_and_read_back(tmp_path):
    simulate_cli(tmp_path, "fixedwing-survey", "--seed", "1", "--duration", "40")
    f = io.read(tmp_path / "fixedwing_survey.log")
    assert f.meta.format == "paparazzi" and f.meta.vehicle_type == "fixedwing"
    assert {"imu", "gps", "attitude", "airspeed", "air_angles"} <= set(f.streams)
    tower = io.read(tmp_path / "fixedwing_survey_tower.csv", height=45.0)
    assert tower["wind_truth"].attrs["height"] == 45.0
    # paper 000's wind (4 cos 30, 4 sin 30, 0.5)
    w = tower["wind_truth"]
    assert np.nanmean(w["wind_n"]) == pytest.approx(4 * np.cos(np.pi / 6), abs=0.05)
    assert np.nanmean(w["wind_d"]) == pytest.approx(0.5, abs=0.05)


def test_unknown_scenario_is_one_line(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "zeppelin", "-o", str(tmp_path)])
    assert r.exit_code == 2
    assert r.output.startswith("windcli: error: unknown scenario 'zeppelin'")


def test_same_seed_same_flight_and_monte_carlo_seeds():
    a = scenarios.run("fixedwing-survey", seed=5, duration=20.0)
    b = scenarios.run("fixedwing-survey", seed=5, duration=20.0)
    assert all(np.array_equal(a.truth[k], b.truth[k]) for k in a.truth)
    runs = scenarios.monte_carlo("fixedwing-survey", 3, seed0=5, workers=2, duration=20.0)
    assert len(runs) == 3
    flight0, truth0 = runs[0]
    assert np.array_equal(truth0["pos_n"], a.truth["pos_n"])  # flight i has seed seed0 + i
    assert not np.array_equal(runs[1][0]["imu"]["gyro_x"], flight0["imu"]["gyro_x"])


def test_fixedwing_helix_written_and_read_back(tmp_path):
    simulate_cli(tmp_path, "fixedwing-helix", "--seed", "1", "--duration", "30")
    f = io.read(tmp_path / "fixedwing_helix.bin")
    assert f.meta.vehicle_type == "fixedwing" and "ArduPlane" in f.meta.info["firmware"]
    truth = read_truth(tmp_path / "fixedwing_helix_truth.parquet")
    aa = f["air_angles"]
    # the 5-hole probe's angles, logged in AOA, follow the true ones (noise + 0.01 deg steps)
    alpha_true = np.interp(aa["t"], truth["t"], truth["alpha"])
    assert np.std(aa["alpha"] - alpha_true) < np.radians(1.0)
    assert np.mean(f["airspeed"]["airspeed"]) == pytest.approx(20.0, abs=1.0)


def test_plot_option_saves_a_png(tmp_path):
    out = simulate_cli(tmp_path, "fixedwing-survey", "--duration", "10", "--plot")
    png = tmp_path / "fixedwing_survey_truth.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fixedwing_survey_truth.png" in out


def _assert_same_flight(a, b):
    """Two (Flight, truth Stream) pairs hold the same values (floats to rtol 1e-12)."""
    (fa, ta), (fb, tb) = a, b
    assert list(fa.streams) == list(fb.streams)
    assert fa.meta.info == fb.meta.info and fa.meta.utc_epoch == fb.meta.utc_epoch
    pairs = [(ta.columns, tb.columns, "truth")]
    pairs += [(fa[s].columns, fb[s].columns, s) for s in fa.streams]
    for ca, cb, where in pairs:
        assert list(ca) == list(cb), where
        for col, v in ca.items():
            np.testing.assert_allclose(cb[col], v, rtol=1e-12, atol=0, err_msg=f"{where}.{col}")


@pytest.mark.parametrize("name", ["quad-hover", "fixedwing-helix"])
def test_monte_carlo_batches_equal_run_per_seed(name):
    # 3 flights on 2 workers: batches of 2 and 1, vectorised over the flights of a batch
    runs = scenarios.monte_carlo(name, 3, seed0=11, workers=2, duration=10.0)
    assert len(runs) == 3
    for i, r in enumerate(runs):
        one = scenarios.run(name, seed=11 + i, duration=10.0)
        _assert_same_flight(r, (one.to_flight(), one.truth_stream()))
    many = scenarios.run_many(name, [12, 11], duration=10.0, turbulence=0.5)
    for s, m in zip([12, 11], many, strict=True):
        one = scenarios.run(name, seed=s, duration=10.0, turbulence=0.5)
        assert m.scenario == one.scenario and m.meta == one.meta
        _assert_same_flight(
            (m.to_flight(), m.truth_stream()), (one.to_flight(), one.truth_stream())
        )


def test_batches_are_contiguous_and_bounded():
    seeds = list(range(10))
    assert scenarios._batches(seeds, 2, 128) == [seeds[:5], seeds[5:]]
    b = scenarios._batches(seeds, 2, 3)
    assert sum(b, []) == seeds and max(map(len, b)) <= 3 and len(b) % 2 == 0


def test_onboard_anemometer_measures_the_air_relative_to_the_vehicle(tmp_path):
    simulate_cli(tmp_path, "quad-hover", "--duration", "40", "--anemometer", "onboard")
    f = io.read(tmp_path / "quad_hover_trisonica.txt", on_vehicle=True)
    air = f["air_relative"]
    truth = read_truth(tmp_path / "quad_hover_truth.parquet")
    t0 = truth["t"][0]
    # the capture's clock: UTC + 0.8 s; the truth: boot time with utc_epoch at t = 0
    tb = air["t"] + (f.meta.utc_epoch - 0.8) - io.read(tmp_path / "quad_hover.bin").meta.utc_epoch
    for c in "xyz":
        expected = np.interp(tb, truth["t"], -truth[f"v_r_{c}"])
        ok = tb > t0 + 1
        assert np.std(air[f"air_{c}"][ok] - expected[ok]) < 0.1, c


def test_simulate_does_not_overwrite_without_force_and_leaves_no_stale_plot(tmp_path):
    """Issue 18: simulate -o DIR overwrote an earlier run and kept its plot beside the new."""
    simulate_cli(tmp_path, "fixedwing-survey", "--duration", "5", "--seed", "1", "--plot")
    first = (tmp_path / "fixedwing_survey_truth.parquet").read_bytes()
    r = CliRunner().invoke(main, ["simulate", "fixedwing-survey", "--duration", "5", "--seed",
                                  "2", "-o", str(tmp_path)])  # fmt: skip
    assert (
        r.exit_code == 2 and "--force" in r.output and "fixedwing_survey_truth.parquet" in r.output
    )
    assert (tmp_path / "fixedwing_survey_truth.parquet").read_bytes() == first
    simulate_cli(tmp_path, "fixedwing-survey", "--duration", "5", "--seed", "2", "--force")
    assert (tmp_path / "fixedwing_survey_truth.parquet").read_bytes() != first
    assert not (tmp_path / "fixedwing_survey_truth.png").exists()  # seed 1's plot is gone
