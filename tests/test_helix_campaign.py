"""The Section 5 campaign of paper 002 (``windcli.campaigns.helix``): both filters from
the deliberately bad initial estimate on seeded helices. A fast version (2 short flights,
loose bounds) runs by default; the 20-run campaign is marked slow."""

from __future__ import annotations

import numpy as np
import pytest

from windcli.campaigns import helix as hc


def _check(s, level_max, iekf_tol):
    for f in hc.FILTERS:
        r = s[f]
        assert r["diverged"] == 0, f
        # from ~33 m/s (3-D) off to the turbulence-limited level within a few seconds
        assert r["rmse_t"][0] > 25.0, f
        assert r["t_converge"] < 3.0, (f, r["t_converge"])
        assert r["converged_3d"] < level_max, (f, r["converged_3d"])
    i, e = s["fw-iekf"], s["fw-ekf"]
    assert i["converged_3d"] <= e["converged_3d"] * (1 + iekf_tol), (i, e)


def test_campaign_fast():
    s = hc.summarise(hc.campaign(n=2, duration=20.0, workers=2, batch=1))
    _check(s, level_max=8.0, iekf_tol=0.05)
    text = hc.format_report(s)
    assert "Fig. 3 shape" in text and "fw-iekf" in text
    assert "i = fw-iekf" in hc.ascii_plot(s)
    # the baseline beside them: the helix's turbulence (sigma 3 m/s per axis, ~5.2 m/s 3-D)
    # is what predicting the mean wind scores; the direct triangle tracks it (measured ~1.0)
    assert s["triangle"]["diverged"] == 0 and s["triangle"]["converged_3d"] < 2.0
    assert "triangle" in text
    # fw-iekf with the gust drive tracks it too (report seeds 1000-1019: 0.43 m/s 3-D after
    # 10 s against the paper model's 5.78 and the triangle's 0.62)
    g = s["fw-iekf-gust"]
    assert g["diverged"] == 0 and g["converged_3d"] < min(2.0, 0.3 * s["fw-iekf"]["converged_3d"])


@pytest.mark.slow
def test_campaign_20_runs():
    """Measured (20 runs of 60 s): converged 3-D wind RMSE 5.85 (IEKF) vs 5.92 m/s (EKF),
    IEKF lower in 20/20 runs; both converge in ~0.9 s, transient equal (IEKF lower in 9/20):
    the faster convergence of Fig. 3 does not reproduce (see the issue report)."""
    s = hc.summarise(hc.campaign(n=20, duration=60.0, workers=2))
    _check(s, level_max=7.0, iekf_tol=0.0)
    assert s["iekf_wins_converged"] >= 0.75 * s["compared"]
    assert np.all(s["fw-iekf"]["converged"] < 4.5)
