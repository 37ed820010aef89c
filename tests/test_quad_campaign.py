"""The Section IV-E Monte-Carlo campaign of paper 001 (``benchmarks/quad_campaign.py``): what
the paper reports must hold on simulated hovers. A fast version (4 short flights, loose
bounds) runs by default; the 50-run campaign of the closing note is marked slow."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
try:
    import quad_campaign as qc
finally:
    sys.path.pop(0)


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
        lo, hi = nees_band if nees_band else i["band"]
        assert np.all((i["nees"] > lo) & (i["nees"] < hi)), (table, i["nees"], lo, hi)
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
