"""Filter health (windcli.filters.health): windowed rejection rates and NIS ratios on synthetic
kernel outputs, no false alarms on nominal simulated flights, a pitot reading 25 % low flags,
and the CLI's --strict and compare --healthy-only."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import chi2

from conftest import ROOT
from windcli.cli import main
from windcli.filters import fw_iekf, health, mekf, runner
from windcli.filters.health import NIS_HIGH, NO_POSITION, REJECTING, Settings, assess
from windcli.flight import Flight, FlightMeta, Stream

CAL = ROOT / "calibration" / "sk8_paper.toml"


# ----------------------------------------------------------------------------- synthetic
def _stream(rng, t0, t1, rate, dim, nis=None, accepted=None):
    """Update times at ``rate`` Hz over [t0, t1) with chi2(dim) NIS (or the given ones)."""
    tm = np.arange(t0, t1, 1.0 / rate)
    x = rng.chisquare(dim, len(tm)) if nis is None else np.broadcast_to(nis, tm.shape).copy()
    acc = np.ones(len(tm), np.int8) if accepted is None else accepted
    return tm, x, acc


def _assess(rows_t, kinds, dims, streams, **kw):
    """assess() on per-kind (times, nis, accepted) tuples (kind codes in ``kinds`` order)."""
    mk = np.concatenate([np.full(len(s[0]), i + 1, np.int8) for i, s in enumerate(streams)])
    tm = np.concatenate([s[0] for s in streams])
    nis = np.concatenate([s[1] for s in streams])
    acc = np.concatenate([s[2] for s in streams])
    order = np.argsort(tm, kind="stable")
    return assess(rows_t, kinds, dims, mk[order], tm[order], nis[order], acc[order], **kw)


def _gated(nis, dim, p=1e-6):
    return (nis <= chi2.ppf(1 - p, dim)).astype(np.int8)


@pytest.mark.parametrize("seed", range(5))
def test_consistent_updates_raise_no_flag(seed):
    """chi2(dim) NIS at 5 Hz (GPS, 3-D) and 50 Hz (a scalar), the gate at 1e-6: healthy."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 600.0, 0.01)
    g = _stream(rng, 0.0, 600.0, 5.0, 3)
    p = _stream(rng, 0.0, 600.0, 50.0, 1)
    streams = [(g[0], g[1], _gated(g[1], 3)), (p[0], p[1], _gated(p[1], 1))]
    h = _assess(t, ("gps_pos", "pitot"), (3, 1), streams, filter_name="x")
    assert not h.column.any() and h.warnings == [] and h.report["episodes"] == []
    assert h.report["healthy_fraction"] == 1.0
    k = h.report["kinds"]["gps_pos"]
    assert k["updates"] == 3000 and k["rejection_rate"] == 0.0
    assert 0.9 < k["mean_nis_per_dim"] < 1.1 and k["flagged_fraction"] == 0.0


def test_rejected_updates_flag_and_the_warning_names_kind_and_span():
    """gps_vel rejected 49 times in 50 from 100 s to 300 s (huge NIS): bits 1 and 2 there,
    one warning each naming gps_vel, the span and a hint; gps_pos stays healthy."""
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 400.0, 0.1)
    tv = np.arange(0.0, 400.0, 0.2)
    bad = (tv >= 100.0) & (tv < 300.0)
    nis = rng.chisquare(3, len(tv))
    nis[bad] = 400.0
    acc = np.ones(len(tv), np.int8)
    acc[np.flatnonzero(bad)[np.arange(bad.sum()) % 50 != 0]] = 0  # 98 % rejected
    gp = _stream(rng, 0.0, 400.0, 5.0, 3)
    h = _assess(t, ("gps_vel", "gps_pos"), (3, 3), [(tv, nis, acc), gp], filter_name="mekf")
    rej = [e for e in h.report["episodes"] if e["bit"] == REJECTING]
    assert len(rej) == 1 and rej[0]["kind"] == "gps_vel" and rej[0]["reason"] == "rejected"
    # the centred window crosses 50 % where the fault starts and ends
    assert rej[0]["t_start"] == pytest.approx(100.0, abs=0.5)
    assert rej[0]["t_end"] == pytest.approx(300.0, abs=0.5)
    assert rej[0]["value"] == pytest.approx(0.98, abs=0.005)
    nis_ep = [e for e in h.report["episodes"] if e["bit"] == NIS_HIGH]
    assert len(nis_ep) == 1 and nis_ep[0]["kind"] == "gps_vel"
    # flagged from where the window first holds enough bad NIS: <= window/2 early
    assert 90.0 - 0.5 <= nis_ep[0]["t_start"] <= 100.0 and 300.0 <= nis_ep[0]["t_end"] <= 310.5
    assert nis_ep[0]["value"] > 100 and nis_ep[0]["peak"] > 100
    assert h.report["kinds"]["gps_pos"]["flagged_fraction"] == 0.0
    flagged = h.column != 0
    assert np.all(h.column[(t >= 101) & (t <= 299)] == REJECTING | NIS_HIGH)
    assert not flagged[(t < 89) | (t > 311)].any()
    assert h.report["healthy_fraction"] == pytest.approx(1 - flagged.mean())
    w = [x for x in h.warnings if "rejected" in x]
    assert len(w) == 1 and len(h.warnings) == 2
    span = f"from {rej[0]['t_start']:.1f} s to {rej[0]['t_end']:.1f} s"
    assert w[0].startswith(f"mekf: gps_vel rejected 98 % of its updates {span}")
    assert "not trustworthy" in w[0] and "GPS" in w[0]


def test_one_gated_outlier_or_too_few_updates_do_not_flag():
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 100.0, 0.1)
    tm, x, acc = _stream(rng, 0.0, 100.0, 1.0, 3)
    x[50], acc[50] = 1e6, 0  # one GPS outlier, rejected by the gate: the filter works
    h = _assess(t, ("gps_pos",), (3,), [(tm, x, acc)])
    assert not h.column.any()
    assert h.report["kinds"]["gps_pos"]["mean_nis_per_dim"] > 1000  # the raw mean shows it
    # everything rejected but only 5 updates, far apart: too few in any window to judge
    tm = np.array([5.0, 30.0, 55.0, 80.0, 95.0])
    h = _assess(t, ("pitot",), (1,), [(tm, np.full(5, 50.0), np.zeros(5, np.int8))])
    assert not (h.column & (REJECTING | NIS_HIGH)).any()


def test_dead_reckoning_gap_flags_bit_4():
    """No GPS position from 50 s to 70 s (an outage: no update at all)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 120.0, 0.1)
    tm, x, acc = _stream(rng, 0.0, 120.0, 5.0, 3)
    keep = (tm < 50.0) | (tm >= 70.0)
    h = _assess(t, ("gps_pos",), (3,), [(tm[keep], x[keep], acc[keep])], filter_name="iekf")
    (ep,) = h.report["episodes"]
    assert ep["bit"] == NO_POSITION and ep["reason"] == "no_position"
    assert ep["t_start"] == pytest.approx(55.0, abs=0.15)  # 5 s after the last fix
    assert ep["t_end"] == pytest.approx(69.9, abs=0.15)
    assert ep["value"] == pytest.approx(20.2, abs=0.01)  # the whole gap
    assert np.all(h.column[(t > 55.1) & (t < 69.9)] == NO_POSITION)
    assert not h.column[(t < 54.9) | (t >= 70.0)].any()
    (w,) = h.warnings
    assert w.startswith("iekf: no accepted gps_pos update for more than 5 s") and "outage" in w


def test_blips_closer_than_the_window_merge_into_one_episode():
    """Rejection bursts of 15 s (each > 50 % of a 20 s window): two 10 s apart merge into one
    episode (and the rows between are flagged), a third 120 s later is its own."""
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 300.0, 0.1)
    tm, x, acc = _stream(rng, 0.0, 300.0, 5.0, 1)
    for a, b in ((40.0, 55.0), (65.0, 80.0), (200.0, 215.0)):
        acc[(tm >= a) & (tm < b)] = 0
    h = _assess(t, ("baro",), (1,), [(tm, x, acc)])
    eps = [e for e in h.report["episodes"] if e["bit"] == REJECTING]
    assert len(eps) == 2, eps
    for e, (a, b) in zip(eps, ((40.0, 80.0), (200.0, 215.0)), strict=True):
        assert e["t_start"] == pytest.approx(a, abs=1.0) and e["t_end"] == pytest.approx(b, abs=1.0)
    assert np.all(h.column[(t >= 41) & (t <= 79)] & REJECTING)  # the gap between is flagged
    assert len(h.warnings) == 2
    # without merging, the rows where the window holds about 50 % flicker into many blips
    h = _assess(t, ("baro",), (1,), [(tm, x, acc)], settings=Settings(merge_gap=0.0))
    assert len([e for e in h.report["episodes"] if e["bit"] == REJECTING]) > 3


def test_settings_window_and_thresholds():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 200.0, 0.1)
    tm, _, acc = _stream(rng, 0.0, 200.0, 10.0, 1)
    x = rng.chisquare(1, len(tm)) * 2.0  # innovations sqrt(2) too large: NIS/dim ~ 2
    h = _assess(t, ("pitot",), (1,), [(tm, x, acc)])
    assert not h.column.any()  # below 3
    h = _assess(t, ("pitot",), (1,), [(tm, x, acc)], settings=Settings(max_nis_ratio=1.5))
    assert np.all(h.column == NIS_HIGH)
    assert h.report["settings"]["max_nis_ratio"] == 1.5 and h.report["bits"]["2"]
    with pytest.raises(ValueError, match="window"):
        Settings(window=0.0)


def test_hints_from_the_module_else_generic():
    assert health.hint("pitot", {"pitot": "mine"}) == "mine"
    assert "pitot_std" in health.hint("pitot")
    assert "pitot" in health.hint("airdata")  # airspeed kinds get the pitot hint
    assert "gps_vel_std" in health.hint("gps_vel")
    # a GPS kind of a filter with air data: the pitot is a suspect too
    assert "use_pitot = false" in health.hint("gps_vel", None, ("gps_vel", "pitot"))
    assert health.hint("whatever") == health.GENERIC_HINT
    assert "gps_pos_std" in fw_iekf.HEALTH_HINTS["gps_pos"]


def test_json_ready_report():
    rng = np.random.default_rng(6)
    t = np.arange(0.0, 60.0, 0.1)
    tm, x, acc = _stream(rng, 0.0, 60.0, 5.0, 3)
    h = _assess(t, ("gps_pos", "mag"), (3, 3), [(tm, x, acc), (tm[:0], x[:0], acc[:0])])
    text = json.dumps(h.report, allow_nan=False)  # no NaN: None where nothing to say
    assert json.loads(text)["kinds"]["mag"]["updates"] == 0
    assert h.column.dtype == np.int32


# ----------------------------------------------------------------------------- simulated
@pytest.fixture(scope="module")
def survey():
    from windcli.sim import scenarios

    return scenarios.run("fixedwing-survey", seed=1000, duration=60)


def _airborne(flight):
    from windcli.estimate import airborne_segment

    return airborne_segment(flight)


@pytest.mark.parametrize("name", ["mekf", "v-ukf", "va-ukf"])
def test_no_false_alarm_on_the_nominal_survey(survey, name):
    f = survey.to_flight()
    est = runner.run(name, f, None, None, *_airborne(f))
    flagged = float(np.mean(est["health"] != 0))
    # measured 0.0 for all three (seed 1000, 60 s)
    assert flagged < 0.01, (name, flagged, est.attrs["warnings"])
    assert est.attrs["health"]["healthy_fraction"] == pytest.approx(1 - flagged)
    assert not any("not trustworthy" in w for w in est.attrs["warnings"])


@pytest.fixture(scope="module")
def hover():
    from windcli.calibrate import read_toml
    from windcli.sim import scenarios

    return scenarios.run("quad-hover", seed=1000).to_flight(), read_toml(CAL)


@pytest.mark.parametrize("name", ["iekf", "tekf"])
def test_no_false_alarm_on_the_nominal_hover(hover, name):
    f, cal = hover
    est = runner.run(name, f, cal, None, *_airborne(f))
    flagged = float(np.mean(est["health"] != 0))
    assert flagged < 0.01, (name, flagged, est.attrs["warnings"])  # measured 0.0 for both


def _paper_mekf():
    """The paper's MEKF (no airspeed scale state) where the module offers a choice of model."""
    fields = {f.name for f in dataclasses.fields(mekf.Config)}
    return mekf.Config(model="paper") if "model" in fields else mekf.Config()


def test_pitot_reading_25_percent_low_flags_the_gps(survey):
    """A pitot reading 25 % low: the MEKF (paper model) follows the pitot, its velocity
    drifts from the GPS, whose updates the gate then rejects for good. The pitot itself
    stays consistent (the filter fits it); gps_vel and gps_pos are what is flagged, and the
    hint names the pitot."""
    f = survey.to_flight()
    a = f["airspeed"]
    f.add(Stream("airspeed", {**a.columns, "airspeed": a["airspeed"] * 0.75}, a.units, a.attrs))
    est = runner.run("mekf", f, None, _paper_mekf(), *_airborne(f))
    h = est.attrs["health"]
    flagged = float(np.mean(est["health"] != 0))
    assert flagged > 0.5, flagged  # measured 0.86 (airborne part 33-57 s)
    assert h["kinds"]["gps_vel"]["flagged_fraction"] > 0.5
    assert h["kinds"]["pitot"]["flagged_fraction"] == 0.0
    rej = [e for e in h["episodes"] if e["kind"] == "gps_vel" and e["reason"] == "rejected"]
    assert rej and rej[0]["value"] > 0.9
    w = [x for x in est.attrs["warnings"] if x.startswith("mekf: gps_vel rejected")]
    assert len(w) == 1 and "pitot" in w[0], est.attrs["warnings"]
    assert f"from {rej[0]['t_start']:.1f} s to {rej[0]['t_end']:.1f} s" in w[0]
    assert est["health"][-1] & REJECTING and est["health"][-1] & NO_POSITION


def test_fw_iekf_with_the_papers_noise_is_flagged_and_the_hint_cures_it(survey):
    """fw-iekf with the paper's sigma = 0.01 everywhere is inconsistent with this GPS and
    pitot (NIS/dim ~ 1e4): flagged on every row; with the noise its hints suggest, healthy."""
    f = survey.to_flight()
    seg = _airborne(f)
    paper = fw_iekf.Config(
        model="paper", gps_pos_std=(0.01,) * 3, vr_std=0.01, attitude_std=0.01, gyro_std=0.01
    )
    est = runner.run("fw-iekf", f, None, paper, *seg)
    assert np.all(est["health"] & NIS_HIGH)
    assert est.attrs["health"]["kinds"]["gps_pos"]["mean_nis_per_dim"] > 1000
    assert any("gps_pos_std" in w for w in est.attrs["warnings"])
    hinted = fw_iekf.Config(
        model="paper", gps_pos_std=(1.0, 1.0, 2.0), vr_std=1.0, attitude_std=0.03, gyro_std=0.03
    )
    est = runner.run("fw-iekf", f, None, hinted, *seg)
    assert np.mean(est["health"] != 0) < 0.01, est.attrs["warnings"]


def test_prepare_warnings_reach_the_estimates(survey):
    f = survey.to_flight()
    f.streams["airspeed"].columns["airspeed"] = np.zeros(len(f["airspeed"].t))  # unplugged
    est = runner.run("mekf", f, None)
    assert any(w.startswith("mekf: airspeed (pitot) dropped") for w in est.attrs["warnings"])


# ----------------------------------------------------------------------------- CLI
def _run(*args):
    return CliRunner().invoke(main, [os.fspath(a) for a in args])


@pytest.fixture(scope="module")
def written(survey, tmp_path_factory):
    """The survey written as Paparazzi logs + truth; estimated by the CLI with mekf and with
    fw-iekf at the paper's noise (unhealthy), --strict."""
    from windcli.sim import scenarios

    d = tmp_path_factory.mktemp("health")
    scenarios.write(survey, d)
    cfg = d / "paper_noise.toml"
    cfg.write_text(
        '[fw-iekf]\nmodel = "paper"\ngps_pos_std = [0.01, 0.01, 0.01]\nvr_std = 0.01\n'
        "attitude_std = 0.01\n"
        "gyro_std = 0.01\n"
    )
    out = d / "est"
    r = _run("estimate", d / "fixedwing_survey.data", "--filter", "mekf,fw-iekf", "--config",
             cfg, "-o", out, "--strict")  # fmt: skip
    return d, out, r


def test_estimate_strict_exit_code_and_warnings(written, tmp_path):
    d, out, r = written
    assert r.exit_code == 1, r.output
    strict = [ln for ln in r.stderr.splitlines() if ln.startswith("windcli: --strict: ")]
    assert len(strict) == 1 and "fw-iekf unhealthy on 100.0 % of its rows" in strict[0]
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("windcli: warning: ")]
    assert any(ln.startswith("windcli: warning: fw-iekf: gps_pos innovations") for ln in warn)
    assert not any("mekf: " in ln and "not trustworthy" in ln for ln in warn)
    assert len(warn) == len(set(warn))  # each once
    assert "health: 100.0 % of rows healthy, no flag" in r.stdout  # mekf's summary
    assert "health: 0.0 % of rows healthy; flags 2 = NIS high" in r.stdout  # fw-iekf's
    # the estimates are written all the same, health and warnings in the Parquet metadata
    f = Flight.read(out)
    assert f["fw-iekf"].attrs["health"]["healthy_fraction"] == 0.0
    assert f["fw-iekf"].attrs["warnings"] and np.all(f["fw-iekf"]["health"] == NIS_HIGH)
    assert np.all(f["mekf"]["health"] == 0)
    # mekf alone passes --strict
    r = _run("estimate", d / "fixedwing_survey.data", "--filter", "mekf", "-o", tmp_path / "e",
             "--strict")  # fmt: skip
    assert r.exit_code == 0, r.output


def test_compare_reports_the_healthy_fraction_and_healthy_only(written):
    d, out, _ = written
    truth = d / "fixedwing_survey_truth.parquet"
    r = _run("compare", out, "--truth", truth, "--json")
    assert r.exit_code == 0, r.output
    rows = {e["estimator"]: e for e in json.loads(r.stdout)["estimators"]}
    assert rows["mekf"]["healthy_fraction"] == 1.0 and rows["fw-iekf"]["healthy_fraction"] == 0.0
    assert rows["fw-iekf"]["warnings"] and rows["fw-iekf"]["speed_rmse"] is not None
    r = _run("compare", out, "--truth", truth, "--json", "--healthy-only")
    assert r.exit_code == 0, r.output
    only = {e["estimator"]: e for e in json.loads(r.stdout)["estimators"]}
    assert only["mekf"]["speed_rmse"] == pytest.approx(rows["mekf"]["speed_rmse"])
    assert only["fw-iekf"]["speed_rmse"] is None  # nothing healthy left to score
    assert any("no healthy sample left" in n for n in only["fw-iekf"]["notes"])
    r = _run("compare", out, "--truth", truth, "--csv")
    assert r.exit_code == 0 and "healthy_fraction" in r.stdout.splitlines()[0]
    r = _run("compare", out, "--truth", truth)
    assert r.exit_code == 0, r.output
    head = r.stdout.splitlines()
    assert any(ln.startswith("estimator") and "healthy" in ln for ln in head)
    assert any(ln.strip().startswith("warning: fw-iekf:") for ln in head)


def test_healthy_only_without_a_health_column_counts_every_row():
    from windcli.compare import compare

    t = np.arange(0.0, 100.0, 0.1)
    wind = np.column_stack([np.sin(t / 7), np.cos(t / 5), 0 * t])
    cols = {"t": t, "wind_n": wind[:, 0] + 0.1, "wind_e": wind[:, 1], "wind_d": wind[:, 2]}
    est = Flight({"tekf": Stream("tekf", cols, attrs={"filter": "tekf"})}, FlightMeta())
    tr = {"t": t, "wind_n": wind[:, 0], "wind_e": wind[:, 1], "wind_d": wind[:, 2]}
    truth = Flight({"wind_truth": Stream("wind_truth", tr)}, FlightMeta())
    a = compare(est, truth)
    b = compare(est, truth, healthy_only=True)
    assert a.rows[0].healthy_fraction is None and b.rows[0].record()["healthy_fraction"] is None
    assert b.rows[0].metrics["speed_rmse"] == a.rows[0].metrics["speed_rmse"]
    assert any("no health column" in n and "every row counts" in n for n in b.rows[0].notes)
    # with a health column, half unhealthy: only the healthy half is scored
    cols["health"] = np.where(t < 50.0, 0, 2).astype(np.int32)
    cols["wind_n"] = np.where(t < 50.0, cols["wind_n"], cols["wind_n"] + 5.0)
    est = Flight({"tekf": Stream("tekf", cols, attrs={"filter": "tekf"})}, FlightMeta())
    b = compare(est, truth, healthy_only=True)
    assert b.rows[0].healthy_fraction == pytest.approx(0.5, abs=0.01)
    assert b.rows[0].metrics["n_mean_error"] == pytest.approx(0.1, abs=1e-9)
    assert b.rows[0].metrics["duration"] < 50.0


# ----------------------------------------------------------------------------- plausibility
WIND_VR = ("wind_n", "wind_e", "wind_d", "vr_x", "vr_y", "vr_z")


def _plausibility(X=None, innov=None, accepted=None, tm=None, states=WIND_VR, **settings):
    """plausibility() on 100 rows at 10 Hz (calm, 15 m/s air-relative) and gps_pos updates."""
    t = np.arange(100) * 0.1
    if X is None:
        X = np.tile([3.0, 0.0, 0.0, 15.0, 0.0, 0.0], (100, 1))
    if innov is None:
        innov = np.full((0, 3), np.nan)
    n = len(innov)
    tm = np.arange(n) * 1.0 if tm is None else tm
    acc = np.ones(n, np.int8) if accepted is None else np.asarray(accepted, np.int8)
    return health.plausibility(
        states, X, t, ("gps_pos",), np.ones(n, np.int8), tm, innov, acc, Settings(**settings)
    )


def test_plausibility_wind_and_air_speed():
    assert _plausibility() is None
    X = np.tile([3.0, 0.0, 0.0, 15.0, 0.0, 0.0], (100, 1))
    X[40:, 0] = 70.0  # a wind of 70 m/s from row 40
    bad = _plausibility(X)
    assert bad.row == 40 and bad.time == pytest.approx(4.0)
    assert "wind speed 70 m/s" in bad.what and "max_wind_speed" in bad.what
    assert _plausibility(X, max_wind_speed=80.0) is None  # the limit is a setting
    X = np.tile([3.0, 0.0, 0.0, 15.0, 0.0, 0.0], (100, 1))
    X[10:, 3] = 150.0
    bad = _plausibility(X)
    assert bad.row == 10 and "air-relative speed 150 m/s" in bad.what
    # without body air-relative states: the ground velocity minus the wind
    states = ("wind_n", "wind_e", "wind_d", "vel_n", "vel_e", "vel_d")
    X = np.tile([3.0, 0.0, 0.0, 18.0, 0.0, 0.0], (100, 1))
    assert _plausibility(X, states=states) is None
    X[25:, 3] = 200.0
    assert _plausibility(X, states=states).row == 25


def test_plausibility_position_innovations():
    n = 20  # 1 Hz gps_pos updates
    small = np.full((n, 3), 0.5)
    assert _plausibility(innov=small) is None
    glitch = small.copy()
    glitch[7] = [2.0e6, 0.0, 0.0]  # one corrupted fix the gate rejected: not divergence
    acc = np.ones(n)
    acc[7] = 0
    assert _plausibility(innov=glitch, accepted=acc) is None
    # the same fix accepted (no gate): the filter jumped 2000 km
    bad = _plausibility(innov=glitch)
    assert bad.update == 7 and bad.time == 7.0 and "accepted gps_pos update 2000 km" in bad.what
    # a GPS that jumps 1000 km at update 5 and stays, every update rejected: diverged at 5
    jump = small.copy()
    jump[5:] = [1.0e6, 0.0, 0.0]
    acc = np.ones(n)
    acc[5:] = 0
    bad = _plausibility(innov=jump, accepted=acc)
    assert bad.update == 5 and bad.time == 5.0 and "for 14 s" in bad.what
    # ... but not when the disagreement lasts no longer than max_position_gap (5 s)
    short = small.copy()
    short[5:9] = [1.0e6, 0.0, 0.0]
    acc = np.ones(n)
    acc[5:9] = 0
    assert _plausibility(innov=short, accepted=acc) is None
    assert _plausibility(innov=jump, accepted=acc, max_position_innovation=2.0e6) is None
