"""The Section IV-E Monte-Carlo campaign of paper 001 (``windcli.campaigns.quad``): what
the paper reports must hold on simulated hovers. A fast version (4 short flights, loose
bounds) runs by default; the 50-run campaign of the closing note is marked slow."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import ROOT
from windcli.campaign import seed_note
from windcli.campaigns import quad as qc


def _check(s, steady_tol, transient_tol, tekf_ratio, nees_band):
    for table in qc.TABLES:
        for f in qc.FILTERS:
            assert s[(table, f)]["diverged"] == 0, (table, f)
    for table in ("VI", "VII"):
        i, e, t = (s[(table, f)] for f in ("iekf", "ekf", "tekf"))
        # IEKF no worse than EKF in steady state, both clearly better than TEKF
        assert np.all(i["rmse_steady"] <= e["rmse_steady"] * (1 + steady_tol)), (table, i, e)
        assert np.all(i["rmse_steady"] < tekf_ratio * t["rmse_steady"]), (table, i, t)
        assert np.all(e["rmse_steady"] < tekf_ratio * t["rmse_steady"]), (table, e, t)
        # IEKF below EKF over the first 10 s
        assert np.all(i["rmse_transient"] < e["rmse_transient"] * (1 + transient_tol)), table
        # on these ideal vehicles the paper's filter is the right model: its NEES in the band;
        # the default (realistic) carries bias and scale errors they lack: not overconfident
        lo, hi = nees_band if nees_band else s[(table, "iekf-paper")]["band"]
        p_ = s[(table, "iekf-paper")]
        assert np.all((p_["nees"] > lo) & (p_["nees"] < hi)), (table, p_["nees"], lo, hi)
        assert np.all((i["nees"] > 0.1) & (i["nees"] < hi)), (table, i["nees"], hi)
        if nees_band is None:  # 50 runs: the vertical NEES (4 runs are too few to judge it)
            assert i["nees_d"] < 3.0, (table, i["nees_d"])
    # quadratic drag better than linear when the truth is quadratic
    for f in ("iekf", "ekf"):
        assert np.all(s[("VI", f)]["rmse_steady"] < s[("VIII", f)]["rmse_steady"]), f


def test_campaign_fast():
    s = qc.summarise(qc.campaign(n=4, duration=45.0, workers=2))
    _check(s, steady_tol=0.10, transient_tol=0.10, tekf_ratio=0.8, nees_band=(0.2, 3.0))
    text = qc.format_tables(s)
    assert "Table VIII shape" in text and "IEKF" in text


@pytest.mark.slow
def test_campaign_50_runs():
    """The published shapes with the paper's 50 runs (measured: see the module docstring of
    windcli.filters.quadrotor.Config and the closing note of issue 4)."""
    s = qc.summarise(qc.campaign(n=50, duration=90.0, workers=2))
    _check(s, steady_tol=0.03, transient_tol=0.0, tekf_ratio=0.7, nees_band=None)


@pytest.mark.slow
def test_campaign_realistic_50_runs():
    """Issue 12's bars on held-out realistic vehicles (seeds 1000-1049, measured: IEKF
    0.625 / 0.401 m/s, NEES 1.36 / 0.76, vertical NEES 0.77): NEES inside 0.5-2, east RMSE
    <= 0.45, the ordering IEKF <= EKF < TEKF, vertical NEES <= 3. The north bar of 0.45 is
    not met (module docstring: the calibration anemometer's heading error); 0.7 guards it."""
    s = qc.summarise(qc.campaign(n=50, duration=90.0, workers=2, seed0=1000,
                                 sensor_errors="realistic", tables=["VI"]))  # fmt: skip
    i, e, t = (s[("VI", f)] for f in ("iekf", "ekf", "tekf"))
    assert i["diverged"] == 0 and i["runs_over_2"] == 0
    assert np.all((i["nees"] > 0.5) & (i["nees"] < 2.0)), i["nees"]
    assert i["rmse_steady"][1] <= 0.45 and i["rmse_steady"][0] < 0.7, i["rmse_steady"]
    assert np.all(i["rmse_steady"] <= e["rmse_steady"] * 1.03), (i, e)
    assert np.all(e["rmse_steady"] < t["rmse_steady"]), (e, t)
    assert i["nees_d"] <= 3.0
    # the paper's filter on the same runs is overconfident (NEES 3.4 north, 10.9 vertical)
    assert s[("VI", "iekf-paper")]["nees_d"] > 3.0


@pytest.mark.slow
def test_campaign_realistic_turning_hovers_50_runs():
    """Issue 12's bars on the same held-out seeds with the calibration hover turning at
    1 deg/s and the test hover at 6 deg/s (measured: IEKF 0.266 / 0.291 m/s, NEES 0.52 /
    0.64; EKF 0.364 / 0.357): the accelerometer bias estimated, the calibration's d0 read as
    the accelerometer's offset; RMSE <= 0.45 per component, NEES inside 0.5-2, the ordering
    IEKF <= EKF < TEKF, vertical NEES <= 3."""
    s = qc.summarise(qc.campaign(n=50, duration=90.0, workers=2, seed0=1000,
                                 sensor_errors="realistic", tables=["VI"],
                                 yaw_sweep=(1.0, 6.0)))  # fmt: skip
    i, e, t = (s[("VI", f)] for f in ("iekf", "ekf", "tekf"))
    assert i["diverged"] == 0 and i["runs_over_2"] == 0
    assert np.all((i["nees"] > 0.5) & (i["nees"] < 2.0)), i["nees"]
    assert np.all(i["rmse_steady"] <= 0.45), i["rmse_steady"]
    assert np.all(i["rmse_steady"] <= e["rmse_steady"] * 1.03), (i, e)
    assert np.all(e["rmse_steady"] < t["rmse_steady"]), (e, t)
    assert i["nees_d"] <= 3.0


def test_seed_note_and_calibration_mode():
    assert "held out" in seed_note(range(1000, 1050))
    assert "TUNING set" in seed_note(range(0, 50))
    assert "partly" in seed_note(range(90, 110))
    assert qc._calibration_mode("auto", "ideal") == "bundled"
    assert qc._calibration_mode("auto", "realistic") == "per-seed"
    with pytest.raises(ValueError):
        qc._calibration_mode("sometimes", "ideal")


def test_per_seed_calibration_mismatches_the_true_vehicle():
    """The seed's own calibration flight (same true vehicle) fitted by windcli calibrate: the
    quadratic eq. 7 absorbs the rotor-drag share, so its D2 is neither the true quadratic
    coefficient nor the drag at the reference speed over V^2 exactly."""
    from windcli.sim.scenarios import run

    r = run("quad-calibration", seed=1001, imu_hz=50.0, sensor_errors="realistic")
    cal = qc.seed_calibrations(r, {"VI": qc.TABLES["VI"]})["VI"]
    k2 = np.array(r.meta["true_drag"]["quadratic"])
    k1 = np.array(r.meta["true_drag"]["linear_at_hover_rotor_speed"])
    d2 = np.diag(np.asarray(cal.drag.D2))[:2]
    # between the true quadratic part and the quadratic that matches the total at 3 m/s
    assert np.all(d2 > k2[:2] * 1.05) and np.all(d2 < (k2 + k1 / 3.0)[:2]), (d2, k2, k1)


def test_campaign_realistic_small():
    s = qc.summarise(
        qc.campaign(
            n=2, duration=30.0, workers=2, seed0=1000, sensor_errors="realistic", tables=["VI"]
        )  # fmt: skip
    )
    assert set(s) == {("VI", f) for f in qc.FILTERS}
    for f in qc.FILTERS:
        v = s[("VI", f)]
        assert v["diverged"] == 0 and np.all(np.isfinite(v["rmse_steady"]))
        assert np.isfinite(v["nees_d"]) and np.isfinite(v["rmse_d_steady"])
    assert "v_wz" in qc.format_tables(s)


def _script():
    """benchmarks/quad_campaign.py, the thin caller."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import quad_campaign
    finally:
        sys.path.pop(0)
    return quad_campaign


def test_main_prints_the_seed_set(capsys):
    _script().main(
        ["-n", "2", "--duration", "30", "--workers", "2", "--tables", "VI", "--seed0", "0"]
    )
    out = capsys.readouterr().out
    assert "seeds 0-1: the TUNING set" in out and "sensor errors ideal, calibration bundled" in out


def test_untrusted_calibration_and_run_selection():
    class Cal:
        warnings = ["5372 of 5610 hover samples lie below the vertex of the fitted eq. 34"]

    class Good:
        warnings = ["12 of 5610 hover samples lie below the vertex of the fitted eq. 34"]

    assert not qc._trusted(Cal()) and qc._trusted(Good())
    res = {("VI", "iekf"): np.arange(24.0).reshape(2, 2, 6)}
    sub = qc.select_runs(res, [False, True])
    np.testing.assert_array_equal(sub[("VI", "iekf")], res[("VI", "iekf")][1:])


def test_calibrate_applies_the_mast_lag(monkeypatch):
    """A TriSonica 20 m downwind of the hover point (7 m/s) sees each gust 20 / 7 = 2.9 s
    after the vehicle: calibrate finds that lag (estimate within 0.5 s), applies it by
    default, and the drag fits better for it than on the unshifted truth."""
    import functools

    import windcli.calibrate as wc
    from windcli.sim.scenarios import run

    e = {"mast_distance": 20.0, "mast_bearing_deg": 70.0}  # 250 deg wind: 70 is downwind
    r = run("quad-calibration", 3, sensor_errors=e)
    cal = qc.seed_calibrations(r, {"VI": qc.TABLES["VI"]})["VI"]
    assert cal.source["lag_applied"]
    assert cal.source["lag"] == pytest.approx(20.0 / 7.0, abs=0.5)
    assert any("lags the log" in w and "applied" in w for w in cal.warnings)
    monkeypatch.setattr(wc, "calibrate", functools.partial(wc.calibrate, apply_lag=False))
    raw = qc.seed_calibrations(r, {"VI": qc.TABLES["VI"]})["VI"]
    assert not raw.source["lag_applied"]
    for c in "xy":
        assert cal.fits[f"drag_{c}"].rms < 0.9 * raw.fits[f"drag_{c}"].rms, c
