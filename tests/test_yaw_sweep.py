"""Turning hovers: the simulator's yaw sweep, and the multirotor filters estimating the
accelerometer bias when the heading spans enough (``Config.accel_bias_yaw_span``).

At one heading a body-fixed accelerometer bias and the earth-fixed wind shift the specific
force alike, so the realistic preset keeps the bias a consider state; a vehicle that turns
sees the two in different axes, and the bias becomes observable."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from windcli.calibrate import read_toml
from windcli.errors import WindcliError
from windcli.estimate import airborne_segment
from windcli.filters import quadrotor, runner
from windcli.sim import quad
from windcli.sim.errors import QuadErrors

BIAS = (0.12, -0.08, 0.0)  # m/s^2, body: the flight's turn-on accelerometer bias


def test_yaw_sweep_turns_between_climb_and_descent():
    r = quad.simulate(3, duration=60.0, imu_hz=50.0, yaw_rate_deg_s=6.0)
    t = np.asarray(r.truth["t"])
    yaw = np.degrees(np.unwrap(np.asarray(r.truth["yaw"])))
    at = {s: float(np.interp(s, t, yaw)) for s in (5.0, 11.5, 25.0, 35.0, 50.0, 58.0)}
    assert abs(at[5.0] - 30.0) < 2 and abs(at[11.5] - 30.0) < 4  # held through the climb
    # 6 deg/s while hovering (the controller lags the command by about rate / k_att)
    assert (at[35.0] - at[25.0]) / 10.0 == pytest.approx(6.0, abs=0.3)
    assert abs(at[58.0] - at[50.0]) < 2  # held again on the way down (from 47 s)
    # the vectorised loop gives the same flights, value for value
    many = quad.simulate_many([3, 4], duration=60.0, imu_hz=50.0, yaw_rate_deg_s=6.0)
    np.testing.assert_array_equal(np.asarray(many[0].truth["yaw"]), np.asarray(r.truth["yaw"]))


def test_heading_span():
    f = np.r_[np.zeros(10), np.full(100, 80.0), np.zeros(10)]  # on the ground, flying, landed
    yaw = np.r_[np.full(10, 3.0), np.linspace(0.0, np.radians(400.0), 100), np.full(10, -3.0)]
    assert quadrotor.heading_span(yaw, f) == pytest.approx(400.0)
    assert quadrotor.heading_span(None, f) == 0.0
    assert quadrotor.heading_span(np.full(120, 0.5), f) == 0.0


def _run(rate, seed=5):
    r = quad.simulate(seed, duration=90.0, errors=QuadErrors(accel_bias=BIAS), yaw_rate_deg_s=rate)
    f, truth = r.to_flight(), r.truth_stream()
    est = runner.run(
        "iekf", f, read_toml(ROOT / "calibration" / "sk8_paper.toml"), None, *airborne_segment(f)
    )
    late = est.t > est.t[0] + 30.0
    north = est["wind_n"][late] - np.interp(est.t[late], truth.t, truth["wind_n"])
    bias = np.array([est[f"accel_bias_{a}"][-1] for a in "xy"])
    true = np.array([truth[f"accel_bias_{a}"][-1] for a in "xy"])
    return est, float(np.sqrt(np.mean(north**2))), bias, true


def test_turning_hover_estimates_the_accelerometer_bias():
    """A 6 deg/s sweep: the bias is estimated to 0.04 m/s^2 per axis (a zero estimate is off
    by the bias itself, 0.12-0.19 here), and the north wind, which a 0.15 m/s^2 bias shifts
    by ~0.8 m/s at one heading (the drag's slope at this wind), to 0.3 m/s RMS. At one
    heading the bias stays a consider state (not updated), as the preset says."""
    est, rmse, bias, true = _run(6.0)
    assert "estimated" in est.attrs["accel_bias"], est.attrs
    assert np.all(np.abs(true) > 0.1)
    np.testing.assert_array_less(np.abs(bias - true), 0.04)
    assert rmse < 0.3, rmse
    est0, rmse0, bias0, _ = _run(0.0)
    assert "accel_bias" not in est0.attrs
    np.testing.assert_array_equal(bias0, 0.0)
    assert rmse0 > 2 * rmse, (rmse0, rmse)


def test_yaw_span_setting_off_keeps_the_bias_considered():
    cfg = quadrotor.Config(accel_bias_yaw_span=0.0)
    assert quadrotor.effective_config(cfg, {"heading_span_deg": 400.0}) is cfg
    cfg = quadrotor.Config()
    eff = quadrotor.effective_config(cfg, {"heading_span_deg": 400.0})
    assert "accel_bias" not in eff.consider and "drag_scale" in eff.consider
    assert quadrotor.effective_config(cfg, {"heading_span_deg": 90.0}) is cfg
    paper = quadrotor.Config(model="paper")  # frozen biases: nothing to switch
    assert quadrotor.effective_config(paper, {"heading_span_deg": 400.0}) is paper


def test_campaign_yaw_sweep_option():
    from windcli.campaigns import quad as qc

    assert qc._yaw_sweep("1,6") == (1.0, 6.0)
    assert qc._yaw_sweep((0, 0)) == (0.0, 0.0)
    for bad in ("6", "a,b", "1,500", "nan,1"):
        with pytest.raises(WindcliError, match="--yaw-sweep"):
            qc._yaw_sweep(bad)


def test_calibration_reports_the_heading_it_covered(tmp_path):
    """calibrate records the heading span of its hover and advises a turning hover when it
    kept one heading (the sample calibration), not when it turned."""
    from windcli.calibrate import calibrate, write_toml
    from windcli.campaigns import quad as qc
    from windcli.sim.scenarios import run

    one = calibrate(
        ROOT / "sample_logs" / "quad_calibration.bin",
        ROOT / "sample_logs" / "quad_calibration_trisonica.txt",
        7.91,
        clock_offset=0.8,
    )
    assert one.validation["heading_span_deg"] < 20.0
    assert "turning at ~1 deg/s" in one.table()
    r = run("quad-calibration", seed=3, imu_hz=50.0, yaw_rate_deg_s=1.0)
    turned = qc.seed_calibrations(r, {"VI": qc.TABLES["VI"]})["VI"]
    assert turned.validation["heading_span_deg"] > 360.0
    assert "heading covered" in turned.table() and "turning at" not in turned.table()
    back = read_toml(write_toml(turned, tmp_path / "c.toml"))
    assert back.validation["heading_span_deg"] == turned.validation["heading_span_deg"]


def test_turning_flight_after_a_one_heading_calibration_is_warned():
    """estimate warns when the flight turns through 180 deg or more and its calibration kept
    one heading; not after a turning calibration, nor at one heading, nor for a calibration
    written before the heading span was recorded."""
    import dataclasses

    from windcli.calibrate import calibrate
    from windcli.estimate import estimate

    one = calibrate(
        ROOT / "sample_logs" / "quad_calibration.bin",
        ROOT / "sample_logs" / "quad_calibration_trisonica.txt",
        7.91,
        clock_offset=0.8,
    )
    turning = quad.simulate(5, duration=60.0, imu_hz=50.0, yaw_rate_deg_s=10.0).to_flight()
    still = quad.simulate(5, duration=60.0, imu_hz=50.0).to_flight()

    def warned(flight, cal):
        w = estimate(flight, cal, filters=["iekf"])["iekf"].attrs.get("warnings", [])
        return any("calibration hover kept one heading" in x for x in w)

    assert warned(turning, one)
    assert not warned(still, one)
    spun = dataclasses.replace(one, validation={**one.validation, "heading_span_deg": 400.0})
    assert not warned(turning, spun)
    old = dataclasses.replace(one, validation={k: v for k, v in one.validation.items()
                                               if k != "heading_span_deg"})  # fmt: skip
    assert not warned(turning, old)


def test_simulate_and_estimate_commands(tmp_path):
    """``simulate --yaw-rate`` writes a turning hover (said in its description), refuses a
    fixed-wing scenario with exit 2, and ``estimate`` prints that the bias was estimated."""
    from click.testing import CliRunner

    from windcli.cli import main

    run = CliRunner().invoke
    r = run(main, ["simulate", "quad-hover", "--seed", "3", "--duration", "60", "--yaw-rate",
                   "6", "-o", str(tmp_path)])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "turning at 6 deg/s through the hover" in r.output
    bad = run(main, ["simulate", "fixedwing-survey", "--yaw-rate", "6", "-o", str(tmp_path)])
    assert bad.exit_code == 2 and "for the quad scenarios" in bad.output
    cal = str(ROOT / "calibration" / "sk8_paper.toml")
    r = run(main, ["estimate", str(tmp_path / "quad_hover.bin"), "--calibration", cal,
                   "--filter", "iekf", "-o", str(tmp_path / "est")])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "accelerometer bias estimated: the heading spans" in r.output


def test_drag_offset_read_as_the_accelerometer_offset_after_a_turning_calibration(tmp_path):
    """``drag_offset = "auto"``: after a calibration hover that turned, d0 starts the bias
    state (d0 / m) and leaves the dynamics; after a one-heading one it stays a force; the
    paper preset keeps the force."""
    import dataclasses

    from windcli.calibrate import calibrate

    one = calibrate(
        ROOT / "sample_logs" / "quad_calibration.bin",
        ROOT / "sample_logs" / "quad_calibration_trisonica.txt",
        7.91,
        clock_offset=0.8,
    )
    turned = dataclasses.replace(one, validation={**one.validation, "heading_span_deg": 400.0})
    flight = quad.simulate(5, duration=40.0, imu_hz=50.0).to_flight()
    d0 = np.asarray(one.drag.d0, float)
    assert np.abs(d0[:2]).max() > 0.05  # the check below could not fail with d0 = 0
    for cal, cfg, as_accel in (
        (one, quadrotor.Config(), False),
        (turned, quadrotor.Config(), True),
        (turned, quadrotor.Config(model="paper"), False),
        (one, quadrotor.Config(drag_offset="accel"), True),
    ):
        prep = quadrotor.prepare(flight, cal, cfg, quadrotor.MODE_INVARIANT)
        p_d0 = prep.params[quadrotor.P_D0 : quadrotor.P_D0 + 3]
        b0 = prep.x0[16:19] - np.asarray(cfg.accel_bias)
        if as_accel:
            np.testing.assert_array_equal(p_d0, 0.0)
            np.testing.assert_allclose(b0, d0 / cal.mass)
        else:
            np.testing.assert_array_equal(p_d0, d0)
            np.testing.assert_array_equal(b0, 0.0)
    with pytest.raises(runner.FilterError, match="drag_offset"):
        quadrotor.prepare(flight, one, quadrotor.Config(drag_offset="x"), quadrotor.MODE_INVARIANT)
    # the same mistake in a user's --config: one line and exit 2, not an internal error
    from click.testing import CliRunner

    from windcli.cli import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text('[iekf]\ndrag_offset = "x"\n')
    r = CliRunner().invoke(main, ["estimate", str(ROOT / "sample_logs" / "quad_hover.bin"),
                                  "--calibration", str(ROOT / "calibration" / "sk8_paper.toml"),
                                  "--filter", "iekf", "--config", str(cfg),
                                  "-o", str(tmp_path / "est")])  # fmt: skip
    assert r.exit_code == 2 and "drag_offset must be auto, accel or force" in r.output, r.output
    assert "internal error" not in r.output
