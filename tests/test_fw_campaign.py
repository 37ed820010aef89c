"""The Section V campaign of paper 000 (windcli.campaigns.fixedwing): a fast version (two short
runs, loose bounds) and the full 200-run one (``-m slow``) against the issue's targets."""

import numpy as np
import pytest

from windcli.campaigns import fixedwing as fw_campaign


def _check_common(s, wind_max, euler_max):
    for name in fw_campaign.PAPER_FILTERS:
        assert s[name]["_diverged"] == 0, name
        for g, v in s[name].items():
            if g.startswith("_"):
                continue
            assert np.isfinite(v["rmse"]) and v["std"] > 0, (name, g)
            # the estimated std speaks of the error (Table 3: "coherent", not overconfident)
            assert 0.3 < v["rmse"] / v["std"] < 3.0, (name, g, v)
    assert s["mekf"]["w"]["rmse"] < wind_max, s["mekf"]["w"]
    assert s["mekf"]["euler"]["rmse"] < euler_max, s["mekf"]["euler"]


def test_fast_campaign_and_table():
    runs = fw_campaign.campaign(
        n=2, duration=60.0, workers=1, first_seed=50, filters=fw_campaign.PAPER_FILTERS
    )
    s = fw_campaign.summarise(runs)
    _check_common(s, wind_max=0.3, euler_max=3.0)
    text = fw_campaign.format_table(s)
    for word in ("RMSE", "Estimated STD", "NEES", "va-ukf", "[ 0.180]", "[ 2.000]"):
        assert word in text, word
    assert "v (m/s)" in text and s["va-ukf"].get("v") is None  # no ground speed in its state


@pytest.fixture(scope="module")
def full():
    runs = fw_campaign.campaign(n=200, duration=150.0, filters=fw_campaign.PAPER_FILTERS)
    return fw_campaign.summarise(runs)


@pytest.mark.slow
def test_full_campaign_targets(full):
    """Issue targets on 200 runs. Measured (seeds 0-199, whole flight): wind RMSE MEKF 0.090,
    v-UKF 0.092, va-UKF 0.081 m/s; Euler 0.57, 0.58, 0.49 deg (Table 3: 0.18 / 0.22 / 0.27
    and 2.0 / 5.5 / 6.0); wind NEES 1.9 (< 3: Table 2's random walk on a constant wind)."""
    _check_common(full, wind_max=0.18, euler_max=2.0)
    assert full["mekf"]["w"]["rmse"] < full["v-ukf"]["w"]["rmse"]
    for name in fw_campaign.PAPER_FILTERS:
        assert full[name]["w"]["nees"] < full[name]["w"]["band"][1], name  # not overconfident


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="paper 000 Table 3 ranks v-UKF above va-UKF on wind (0.22 vs 0.27 m/s); on "
    "windcli's simulator the va-UKF is better (0.081 vs 0.092 m/s over 200 runs): its raw "
    "vane/pitot measurements match the simulated sensors' additive Gaussian noise exactly",
)
def test_full_campaign_paper_ranking_v_ukf_beats_va_ukf(full):
    assert full["v-ukf"]["w"]["rmse"] < full["va-ukf"]["w"]["rmse"]


def test_fast_realistic_campaign():
    """Two realistic-profile flights (tuning seeds 10-11): the paper's MEKF is far off and
    overconfident; the realistic model (which the default "auto" runs on such flights)
    tracks the turbulence, its wind NEES in [1, 6], its airspeed scale within 2 % of the
    drawn effective one.

    The bounds are relative to what a useless answer scores on these flights: the true
    flight-mean wind, output as a constant, has a wind RMSE equal to the turbulence's std
    (RMS over the flights and axes) and a ``w30`` equal to the std of the 30 s running mean of
    the true wind; zero scores the mean wind speed (~4 m/s). The filter must beat them by
    30 % and 25 %. Measured here: w 0.57 m/s against 1.04, w30 0.34 against 0.57, NEES 2.8,
    scale 0.9 %; on seeds 1000-1199 (report): w 0.44 vs the paper's 1.86 m/s, w30 0.24 vs
    1.72, wind NEES 2.4 vs 2636, scale error 1.4 % vs 18 % (RMS)."""
    from windcli.sim.scenarios import run

    runs = fw_campaign.campaign(
        n=2, duration=150.0, workers=1, first_seed=10, sensor_errors="realistic",
        filters=("mekf", "mekf-realistic"),
    )  # fmt: skip
    s = fw_campaign.summarise(runs)
    paper, real = s["mekf"], s["mekf-realistic"]
    assert paper["_diverged"] == 0 and real["_diverged"] == 0
    var, var30 = [], []
    for seed in (10, 11):
        tr = run("fixedwing-survey", seed=seed, duration=150.0, sensor_errors="realistic")
        tr = tr.truth_stream()
        for c in "ned":
            w = np.asarray(tr[f"wind_{c}"])
            m30 = fw_campaign.running_mean(np.asarray(tr.t), w, fw_campaign.RUNNING_MEAN_S)
            var.append(np.var(w))
            var30.append(np.nanvar(m30))
    const_w, const_w30 = np.sqrt(np.mean(var)), np.sqrt(np.mean(var30))
    assert real["w"]["rmse"] < 0.7 * const_w, (real["w"], const_w)
    assert real["w30"]["rmse"] < 0.75 * const_w30, (real["w30"], const_w30)
    assert 1.0 < real["w"]["nees"] < 6.0, real["w"]["nees"]
    assert real["_scale_err"] < 0.02
    assert paper["w"]["rmse"] > const_w and paper["w"]["nees"] > 100.0
    assert "airspeed scale at the end" in fw_campaign.format_table(s)


@pytest.mark.slow
@pytest.mark.parametrize("errors", ["ideal", "realistic"])
def test_full_default_model_targets(errors):
    """Issue 11's bars for the default MEKF (``model = "auto"``) on report seeds 1000-1199.
    Measured: ideal wind 0.088 m/s, Euler 0.57 deg; realistic wind 0.441, w30 0.237, wind
    NEES 3.36, scale 1.4 % RMS (the paper model there: 1.86, 1.72, 2636, 18 %)."""
    runs = fw_campaign.campaign(
        n=200, duration=150.0, first_seed=1000, sensor_errors=errors,
        filters=("mekf", "mekf-auto"),
    )  # fmt: skip
    s = fw_campaign.summarise(runs)
    d = s["mekf-auto"]
    assert d["_diverged"] == 0
    if errors == "ideal":
        assert d["w"]["rmse"] <= 0.09 and d["euler"]["rmse"] <= 0.6, (d["w"], d["euler"])
    else:
        assert d["w"]["rmse"] <= 0.5 and d["w30"]["rmse"] <= 0.25, (d["w"], d["w30"])
        assert 1.0 <= d["w"]["nees"] <= 6.0 and d["_scale_err"] <= 0.02
        assert s["mekf"]["w"]["rmse"] > 2 * d["w"]["rmse"]
