"""The README's main job on the bundled sample logs, through the library: calibrate on the
simulated calibration hover, estimate on the test hover with every multirotor filter, compare
with the TriSonica capture. Bounds at ~1.5x what was measured (issue 4's end-to-end check)."""

from __future__ import annotations

import pytest

from conftest import ROOT

S = ROOT / "sample_logs"

# measured (horizontal speed RMSE, north RMSE, east RMSE, m/s) after the first 10 s
MEASURED = {
    "iekf": (0.129, 0.155, 0.127),
    "ekf": (0.129, 0.156, 0.127),
    "tekf": (0.585, 0.729, 0.598),
    "static": (0.816, 0.580, 0.779),
}


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    from windcli.calibrate import calibrate
    from windcli.compare import compare
    from windcli.estimate import estimate

    cal = calibrate(
        S / "quad_calibration.bin", S / "quad_calibration_trisonica.txt", 7.91, clock_offset=0.8
    )
    out = tmp_path_factory.mktemp("e2e") / "est"
    res = estimate(S / "quad_hover.bin", cal, out=out)  # every filter that can run
    assert set(res) == set(MEASURED)
    return compare(out, S / "quad_hover_trisonica.txt", offset=0.8, skip_transient=10.0)


@pytest.mark.parametrize("name", MEASURED)
def test_rmse_against_the_anemometer(comparison, name):
    row = next(r for r in comparison.rows if r.filter == name)
    m = row.metrics
    got = (m["speed_rmse"], m["n_rmse"], m["e_rmse"])
    for g, ref in zip(got, MEASURED[name], strict=True):
        assert g < 1.5 * ref + 0.05, (name, got)
    assert m["samples"] > 400


def test_full_filters_beat_the_baselines(comparison):
    r = {row.filter: row.metrics["speed_rmse"] for row in comparison.rows}
    assert max(r["iekf"], r["ekf"]) < 0.5 * min(r["tekf"], r["static"])
