"""Clock alignment (windcli.compare.align) and calibration on the bundled sample logs."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from windcli.calibrate import (
    Calibration,
    CalibrationError,
    calibrate,
    detect_hover,
    dumps_toml,
    read_toml,
    write_toml,
)
from windcli.compare.align import align_truth, estimate_lag, interpolate, truth_time_shift
from windcli.io import read
from windcli.models import PolynomialThrust, ThrustNormalisation
from windcli.sim import quad

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
HOVER = SAMPLES / "quad_calibration.bin"
TRUTH = SAMPLES / "quad_calibration_trisonica.txt"
SIM_NORM = ThrustNormalisation(**quad.THRUST_NORM)


@pytest.fixture(scope="module")
def logs():
    return read(HOVER), read(TRUTH)


@pytest.fixture(scope="module")
def cal(logs):
    return calibrate(*logs, mass=quad.MASS, clock_offset=quad.TRISONICA_CLOCK_OFFSET)


# ----------------------------------------------------------------------------- align
def test_interpolate_never_extrapolates_and_respects_gaps():
    t = np.array([0.0, 1.0, 2.0, 3.0, 10.0, 11.0])
    v = np.array([0.0, 1.0, 2.0, np.nan, 10.0, 11.0])
    out = interpolate(t, v, [-0.5, 0.5, 2.0, 2.5, 6.0, 10.5, 11.0, 11.5], max_gap=1.5)
    assert np.isnan(out[0]) and np.isnan(out[-1])  # outside: NaN
    assert out[1] == pytest.approx(0.5) and out[2] == pytest.approx(2.0)
    assert np.isnan(out[3])  # next to the NaN sample: the gap 2 -> 10 s
    assert np.isnan(out[4])  # inside the 7 s gap
    assert out[5] == pytest.approx(10.5) and out[6] == pytest.approx(11.0)
    two = interpolate(t, np.column_stack([v, 2 * v]), [0.5])
    assert two.shape == (1, 2) and two[0, 1] == pytest.approx(1.0)


def test_estimate_lag_recovers_known_shift():
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 300.0, 0.02)
    # band-limited random signal
    x = np.convolve(rng.normal(size=t.size), np.ones(25) / 25, mode="same")
    tb = np.arange(0.3, 299.0, 0.2)
    b = np.interp(tb - 0.8, t, x)  # b(t) = a(t - 0.8): b lags by 0.8 s
    lag = estimate_lag(t, x, tb, b, max_lag=3.0)
    assert lag.lag == pytest.approx(0.8, abs=0.03)
    assert lag.correlation > 0.9
    assert estimate_lag(tb, b, t, x, max_lag=3.0).lag == pytest.approx(-0.8, abs=0.03)


def test_truth_shift_uses_utc_epochs_and_clock_offset(logs):
    fl, tr = logs
    shift = truth_time_shift(fl, tr, 0.8)
    assert shift == pytest.approx(tr.meta.utc_epoch - fl.meta.utc_epoch - 0.8)
    # the simulator's anemometer starts with the log (t = 1 s after boot)
    a = align_truth(fl, tr, 0.8)
    assert a.stream.t[0] == pytest.approx(1.0, abs=1e-6)


def test_alignment_recovers_the_trisonica_clock_offset(logs, cal):
    """Without the offset the truth lags the log's drag by the TriSonica's 0.8 s."""
    fl, tr = logs
    raw = calibrate(fl, tr, mass=quad.MASS, clock_offset=0.0)
    assert raw.source["lag"] == pytest.approx(0.8, abs=0.1)
    assert any("lag" in w for w in raw.warnings)
    assert abs(cal.source["lag"]) < 0.1
    # and applying the estimated lag fixes the fit without being told the offset
    fixed = calibrate(fl, tr, mass=quad.MASS, clock_offset=0.0, apply_lag=True)
    assert fixed.source["truth_shift"] == pytest.approx(cal.source["truth_shift"], abs=0.1)


def test_truth_against_simulator_truth(logs):
    import pandas as pd

    fl, tr = logs
    T = pd.read_parquet(SAMPLES / "quad_calibration_truth.parquet")
    w = align_truth(fl, tr, 0.8).at(T["t"].to_numpy())
    err = w - T[["wind_n", "wind_e", "wind_d"]].to_numpy()
    assert np.nanmax(np.abs(np.nanmean(err, axis=0))) < 0.01
    assert np.nanmax(np.nanstd(err, axis=0)) < 0.08  # the anemometer's 0.05 m/s noise
    w_bad = align_truth(fl, tr, 0.0).at(T["t"].to_numpy())
    assert np.nanstd(w_bad - T[["wind_n", "wind_e", "wind_d"]].to_numpy(), axis=0).max() > 0.1


# ----------------------------------------------------------------------------- calibration
def test_hover_detection():
    t = np.arange(0, 100, 0.1)
    h = np.clip(np.minimum(t - 10, 90 - t), 0, 20)
    vd = -np.gradient(h, t)
    t0, t1 = detect_hover(t, h, vd, margin=5)
    assert t0 == pytest.approx(35.0, abs=1.0) and t1 == pytest.approx(65.0, abs=1.0)
    with pytest.raises(CalibrationError):
        detect_hover(t, np.zeros_like(t), np.zeros_like(t))


def test_calibration_segment_trims_takeoff_and_landing(cal):
    t0, t1 = cal.source["segment"]
    # reference: idle 3 s, climb 8 s (log starts at t = 1 s), descent starts at 587 s
    assert 12.0 < t0 < 25.0
    assert 570.0 < t1 < 588.0


def test_calibration_recovers_simulator_drag(cal):
    d2 = np.diag(cal.drag.D2)
    # body x, y: from the accelerometer alone; within 5 % of the simulator's diag
    np.testing.assert_allclose(d2[:2], quad.DRAG_QUADRATIC[:2], rtol=0.05)
    # body z is split from the thrust (eq. 34 jointly fitted): measured -6 %, bound 10 %
    assert d2[2] == pytest.approx(quad.DRAG_QUADRATIC[2], rel=0.10)
    assert cal.drag.form == "quadratic" and cal.drag.D1 is None
    assert all(cal.fits[f"drag_{c}"].r2 > 0.95 for c in "xyz")


def test_calibration_recovers_simulator_thrust(logs, cal):
    fl, _ = logs
    mot, bat = fl["motors"], fl["battery"]
    t0, t1 = cal.source["segment"]
    m = (mot.t >= t0) & (mot.t <= t1)
    pwm = np.stack([mot[f"pwm_{i}"][m] for i in range(1, 5)])
    volt = bat["voltage"][m]
    sim = PolynomialThrust(quad.THRUST_COEFFS, SIM_NORM)
    on = sim.rising(pwm, volt)  # where the simulator's rotor thrust is eq. 34
    err = cal.thrust(pwm[:, on], volt[on]) - quad.rotor_thrust(pwm[:, on], volt[on])
    f = quad.rotor_thrust(pwm[:, on], volt[on])
    # the fitted function: within 1.5 % everywhere on the hover, 0.5 % RMS
    assert np.max(np.abs(err / f)) < 0.015
    assert np.sqrt(np.mean((err / f) ** 2)) < 0.005
    a = np.array(cal.thrust.renormalised(SIM_NORM).coefficients)
    # coefficient by coefficient (simulator's normalisation): a1 and a2 within 5 %; a4, a5
    # within 10 % (measured -4 %, -2 %); a3 is not identified (see the report)
    assert a[0] == pytest.approx(quad.THRUST_COEFFS[0], rel=0.05)
    assert a[1] == pytest.approx(quad.THRUST_COEFFS[1], rel=0.05)
    assert a[3] == pytest.approx(quad.THRUST_COEFFS[3], rel=0.10)
    assert a[4] == pytest.approx(quad.THRUST_COEFFS[4], rel=0.10)


def test_paper_method_is_reported_and_worse(logs, cal):
    fl, tr = logs
    paper = calibrate(fl, tr, quad.MASS, clock_offset=0.8, thrust_target="projection")
    mot, bat = fl["motors"], fl["battery"]
    pwm = np.stack([mot[f"pwm_{i}"] for i in range(1, 5)])
    volt = bat["voltage"]
    sim = PolynomialThrust(quad.THRUST_COEFFS, SIM_NORM)
    t0, t1 = cal.source["segment"]
    on = sim.rising(pwm, volt) & (mot.t >= t0) & (mot.t <= t1)
    f = quad.rotor_thrust(pwm[:, on], volt[on])

    def rms(c):
        return float(np.sqrt(np.mean((c.thrust(pwm[:, on], volt[on]) - f) ** 2)))

    assert rms(cal) < rms(paper)
    assert paper.method["thrust_target"] == "projection"


def test_projection_thrust_and_linear_drag(logs):
    fl, tr = logs
    c = calibrate(fl, tr, quad.MASS, thrust="projection", drag="both", clock_offset=0.8)
    assert c.thrust.kind == "projection" and "thrust" not in c.fits
    assert c.drag.D1 is not None and c.drag.D2 is not None
    lin = calibrate(fl, tr, quad.MASS, drag="linear", clock_offset=0.8)
    # a linear model of quadratic drag fits worse
    quad_cal = calibrate(fl, tr, quad.MASS, drag="quadratic", clock_offset=0.8)
    assert lin.fits["drag_x"].rms > quad_cal.fits["drag_x"].rms


def test_tilt_map_on_the_hover(cal):
    s = cal.samples
    tm = cal.tilt_map
    speed = tm.speed(s["tilt"])
    assert np.sqrt(np.mean((speed - s["wind_speed"]) ** 2)) < 0.6
    assert min(tm.cv_rmse.values()) == tm.cv_rmse[tm.form]


def test_tilt_direction_matches_truth_on_the_hover(logs, cal):
    """The vehicle leans into the wind: the tilt azimuth is the direction the wind blows TO."""
    fl, tr = logs
    att = fl["attitude"]
    t0, t1 = cal.source["segment"]
    m = (att.t > t0) & (att.t < t1)
    wn, we = cal.tilt_map.wind(att["roll"][m], att["pitch"][m], att["yaw"][m])
    w = align_truth(fl, tr, 0.8).at(att.t[m])
    dang = np.angle(np.exp(1j * (np.arctan2(we, wn) - np.arctan2(w[:, 1], w[:, 0]))))
    assert np.degrees(np.sqrt(np.nanmean(dang**2))) < 20.0


def test_table_and_warnings(cal):
    text = cal.table()
    for word in ("a1", "D2_xx", "R^2", "cond", "samples", "std err"):
        assert word in text
    assert str(cal) == text


def test_missing_stream_is_a_clear_error(logs):
    fl, tr = logs
    from windcli.flight import Flight

    bare = Flight({k: v for k, v in fl.streams.items() if k != "motors"}, fl.meta)
    with pytest.raises(CalibrationError, match="motors"):
        calibrate(bare, tr, quad.MASS)
    with pytest.raises(CalibrationError, match="wind_truth"):
        calibrate(fl, fl, quad.MASS)


def test_toml_round_trip(cal, tmp_path):
    p = write_toml(cal, tmp_path / "cal" / "x.toml")
    assert p.exists()
    with open(p, "rb") as f:
        d = tomllib.load(f)
    assert d["vehicle"]["mass"] == quad.MASS
    assert d["source"]["hover_sha256"] == cal.source["hover_sha256"]
    assert len(d["source"]["truth_sha256"]) == 64
    assert "normalisation" in d["thrust"] and "noise" in d
    back = read_toml(p)
    assert isinstance(back, Calibration)
    assert back.thrust == cal.thrust
    np.testing.assert_array_equal(back.drag.D2, cal.drag.D2)
    np.testing.assert_array_equal(back.drag.d0, cal.drag.d0)
    assert back.tilt_map == cal.tilt_map
    assert back.fits["drag_x"].coef.tolist() == cal.fits["drag_x"].coef.tolist()


def test_toml_writer_escapes_and_special_values():
    d = {"a": 'q"uo\\te\n', "b": [1, 2.5, math.nan], "t": {"x": math.inf, "y": True}, "n": None}
    back = tomllib.loads(dumps_toml(d))
    assert back["a"] == 'q"uo\\te\n' and back["b"][:2] == [1, 2.5] and math.isnan(back["b"][2])
    assert back["t"] == {"x": math.inf, "y": True} and "n" not in back


def test_sk8_paper_toml_reads():
    c = read_toml(ROOT / "calibration" / "sk8_paper.toml")
    assert c.mass == pytest.approx(7.910)
    assert c.thrust.coefficients == pytest.approx((78.2270, 1.0525, 0.6386, 0.8445, 1.1095))
    np.testing.assert_allclose(np.diag(c.drag.D2), [0.36, 0.28, 0.35])
    with open(ROOT / "calibration" / "sk8_paper.toml", "rb") as f:
        d = tomllib.load(f)
    np.testing.assert_allclose(d["alternatives"]["drag_linear"]["D1"], [2.74, 1.44, 2.67])
    assert d["thrust"]["normalisation"]["assumed"] is True
    assert "paper" in d["source"]["note"]


def test_plots(cal, tmp_path):
    from windcli.calibrate import plot_calibration

    paths = plot_calibration(cal, tmp_path)
    names = {f"{cal.name}_{k}.png" for k in ("thrust", "drag", "tilt")}
    assert {p.name for p in paths} == names
    assert all(p.stat().st_size > 1000 for p in paths)


# ----------------------------------------------------------------------------- validation
def test_cross_validated_errors_reported_and_written(cal, tmp_path):
    """Each fit's time-block cross-validated RMS: on the simulator (whose drag is eq. 7's own
    form) at least the in-sample RMS and within 10 % of it (five blocks of ~1100 samples: a
    fit of 2-6 coefficients loses ~k/n of its error); in the table and the TOML, read back."""
    v = cal.validation
    assert set(v["fits"]) >= {"drag_x", "drag_y", "thrust"}
    for k, f in v["fits"].items():
        assert f["rms"] <= f["cv_rms"] < 1.1 * f["rms"], (k, f)
        assert f["cv_r2"] <= cal.fits[k].r2
    a = v["airspeed"]
    assert 0 < a["horizontal_p5_p95"][0] < a["horizontal_p5_p95"][1] <= a["horizontal_max"]
    assert "cross-validated (5 time blocks)" in cal.table()
    assert "air-relative speed covered" in cal.table()
    back = read_toml(write_toml(cal, tmp_path / "x.toml"))
    assert back.validation["fits"]["drag_x"]["cv_rms"] == v["fits"]["drag_x"]["cv_rms"]


def test_cross_validation_sees_what_in_sample_fit_hides():
    """A drag whose coefficient changes halfway through the hover (a model that does not
    generalise): one fit of the whole log hides it in-sample, the time blocks expose it."""
    from windcli.models.fit import kfold, least_squares

    rng = np.random.default_rng(0)
    n = 5000
    v = 3.0 + 2.0 * np.sin(np.linspace(0, 40, n)) + rng.normal(0, 0.3, n)
    k = np.where(np.arange(n) < n // 2, 0.25, 0.45)
    y = k * v * np.abs(v) + rng.normal(0, 0.2, n)
    X = np.column_stack([np.ones(n), v * np.abs(v)])
    ins = least_squares(X, y).rms
    cv = kfold(X, y, 5)
    assert cv["rms"] > 1.15 * ins, (cv, ins)  # measured +25 %
    # and where the model holds, the two agree (within the k/n optimism, ~1 %)
    y2 = 0.3 * v * np.abs(v) + rng.normal(0, 0.2, n)
    assert kfold(X, y2, 5)["rms"] < 1.02 * least_squares(X, y2).rms


def test_hover_that_cannot_separate_drag_from_wind_is_refused(logs, tmp_path):
    """A steady wind seen at a fixed heading leaves one air-relative velocity: drag and the
    accelerometer offset are collinear. The truth replaced by its mean wind: refused, with what
    to do; --allow-narrow fits anyway, and the fit is then refused as not physical."""
    from windcli.flight import Flight, Stream

    hover, truth = logs
    wt = truth["wind_truth"]
    cols = {k: np.asarray(v).copy() for k, v in wt.columns.items()}
    for c in ("wind_n", "wind_e"):
        cols[c][:] = np.nanmean(cols[c])
    steady = Flight(meta=truth.meta)
    steady.add(Stream("wind_truth", cols, wt.units, wt.attrs))
    # the sample hover turns its yaw; hold the attitude's yaw too (a fixed heading)
    att = hover["attitude"]
    acols = {k: np.asarray(v).copy() for k, v in att.columns.items()}
    acols["yaw"][:] = np.nanmedian(acols["yaw"])
    fixed = Flight(meta=hover.meta)
    for name, s in hover.streams.items():
        fixed.add(Stream(name, acols, att.units, att.attrs) if name == "attitude" else s)
    kw = dict(mass=quad.MASS, clock_offset=quad.TRISONICA_CLOCK_OFFSET)
    with pytest.raises(CalibrationError, match="cannot be told from the wind.*allow-narrow"):
        calibrate(fixed, steady, **kw)
    # fitted anyway, this one comes out with a drag that pushes with the air: never written
    with pytest.raises(CalibrationError, match="not physical .*body x does not oppose"):
        calibrate(fixed, steady, allow_narrow=True, **kw)


def test_estimate_warns_when_the_flight_leaves_the_calibrated_airspeeds(cal):
    """The calibration covered up to p95 = P m/s: a flight at 1.1 P is within the 20 %
    margin, one at 1.5 P is warned about, with both speeds."""
    from windcli.calibrate import extrapolation_warning

    top = cal.validation["airspeed"]["horizontal_p5_p95"][1]
    n = 1000
    for f, warned in ((1.1, False), (1.5, True)):
        est = {"vr_x": np.full(n, f * top), "vr_y": np.zeros(n)}
        w = extrapolation_warning(cal, est)
        assert (w is not None) == warned, (f, w)
        if warned:
            assert f"{f * top:.1f} m/s" in w and f"{top:.1f} m/s" in w and "extrapolates" in w
    # ground velocity minus wind (tekf) is read as well; no range (an old calibration): silent
    est = {"vel_n": np.full(n, 2 * top), "vel_e": np.zeros(n), "wind_n": np.zeros(n),
           "wind_e": np.zeros(n)}  # fmt: skip
    assert extrapolation_warning(cal, est) is not None
    old = Calibration(cal.name, cal.mass, cal.thrust, cal.drag)
    assert extrapolation_warning(old, est) is None


def test_hover_found_on_the_barometer_despite_coloured_gps():
    """A calibration flight with the realistic profile's coloured GPS (metres of vertical
    error over a minute, tuning seed 0): the GPS height leaves the hover band within a minute
    (detected 47 s of a 567 s hover); the barometer keeps it (the whole hover, takeoff and
    landing trimmed). The sample log's segment is the same either way."""
    from windcli.sim.scenarios import run

    f = run("quad-calibration", seed=0, sensor_errors="realistic").to_flight()
    t = f["motors"].t
    g = f["gps"]
    vd = interpolate(g.t, g["vel_d"], t)
    on_gps = detect_hover(t, interpolate(g.t, g["alt"], t), vd)
    on_baro = detect_hover(t, interpolate(f["baro"].t, f["baro"]["alt"], t), vd)
    assert on_gps[1] - on_gps[0] < 200.0, on_gps
    assert on_baro[1] - on_baro[0] > 500.0, on_baro


def test_thrust_fit_drops_the_curvature_when_most_of_the_hover_falls():
    """The ladder of calibrate._fit_rising: a full eq. 34 fit with its vertex above most of
    the samples (73 % on the falling branch) is replaced by the fit without a4, whose slope
    is positive over the data; a fit with most samples rising is kept whole."""
    from windcli.calibrate import FALLING_TOLERANCE, _fit_poly_rising
    from windcli.models.thrust import ThrustNormalisation

    rng = np.random.default_rng(0)
    n = 4000
    pm = rng.exponential(1.0, n) - 1.0  # normalised mean PWM: skewed, mean 0, std 1
    volt = rng.normal(23.85, 0.5, n)
    norm = ThrustNormalisation(1500.0, 30.0, 23.85, 0.5)
    pwm = np.tile(1500.0 + 30.0 * pm, (4, 1))
    vn = (volt - 23.85) / 0.5

    def target(vertex):  # 4 x (pm - vertex)^2 in eq. 34's terms, exact
        return 78.0 + 4.0 * (pm - vertex) ** 2 + 0.3 * vn

    falling = np.mean(pm < 0.3)
    assert falling > FALLING_TOLERANCE  # the premise: 73 % below the vertex at 0.3
    model, res, sel, X, rung = _fit_poly_rising(pwm, volt, target(0.3), norm)
    assert rung == 1 and model.coefficients[3] == 0.0
    assert np.all(model.slope(pwm, volt) > 0) and sel.all()
    assert X.shape[1] == 4  # the design matrix the cross-validation refits: a4 left out
    # vertex at -1 (the lower edge): nearly all rising, the full form is kept and exact
    model, res, sel, X, rung = _fit_poly_rising(pwm, volt, target(-1.0), norm)
    assert rung == 0 and res.rms < 1e-9
    assert sel.mean() > 0.99


def test_accel_bias_sensitivity_is_m_over_the_drag_slope():
    """calibrate._bias_sensitivity against the slopes of eq. 7's quadratic drag by hand:
    with v_r = (7, 0, 0) m/s, d|v|v_x/dv_x = 2|v|, d|v|v_y/dv_y = |v|, so a bias b moves v_r
    by m b / (2 D2x |v|) on x and m b / (D2y |v|) on y."""
    from windcli.calibrate import BIAS_REFERENCE, _bias_sensitivity
    from windcli.models.drag import DragModel

    drag = DragModel("quadratic", D2=[0.36, 0.28, 0.35])
    v = np.tile([7.0, 0.0, 0.0], (50, 1))
    s = _bias_sensitivity(drag, 7.91, v)
    b = BIAS_REFERENCE
    np.testing.assert_allclose(
        s["dv_r_per_axis"][:2], [7.91 * b / (2 * 0.36 * 7), 7.91 * b / (0.28 * 7)], rtol=1e-5
    )
    assert s["at_v_r"] == [7.0, 0.0, 0.0]
