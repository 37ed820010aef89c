"""Static tilt map through the runner, and windcli.estimate end to end on a simulated hover."""

import numpy as np
import pytest

from windcli.calibrate import read_toml
from windcli.filters import runner
from windcli.geometry import direction_from
from windcli.models.tilt import fit_tilt_map, tilt_angle

CAL = "calibration/sk8_paper.toml"


@pytest.fixture(scope="module")
def case():
    from windcli.sim.scenarios import run

    cal = read_toml(CAL)
    # fit the tilt map on one simulated hover (truth as the anemometer) ...
    r1 = run("quad-hover", seed=11, duration=60)
    f1, tr1 = r1.to_flight(), r1.truth_stream()
    a = f1["attitude"]
    m = (a.t > 12) & (a.t < 48)
    wn = np.interp(a.t[m], tr1.t, tr1["wind_n"])
    we = np.interp(a.t[m], tr1.t, tr1["wind_e"])
    cal.tilt_map = fit_tilt_map(tilt_angle(a["roll"][m], a["pitch"][m]), np.hypot(wn, we))
    # ... and apply it to another
    r = run("quad-hover", seed=0, duration=60)
    return cal, r


def test_static_speed_and_direction(case):
    cal, r = case
    tr = r.truth_stream()
    est = runner.run("static", r.to_flight(), cal, start=12.0, end=48.0)
    t = est["t"]
    assert t[0] >= 12.0 and t[-1] <= 48.0 and len(t) == 361
    tn, te = np.interp(t, tr.t, tr["wind_n"]), np.interp(t, tr.t, tr["wind_e"])
    sp = np.hypot(est["wind_n"], est["wind_e"]).mean()
    assert sp == pytest.approx(np.hypot(tn, te).mean(), abs=0.5)  # measured 6.75 vs 6.82
    d_est = np.degrees(direction_from(est["wind_n"].mean(), est["wind_e"].mean()))
    d_true = np.degrees(direction_from(tn.mean(), te.mean()))
    assert abs((d_est - d_true + 180) % 360 - 180) < 12.0  # measured 241 vs 248 deg
    for c, v in (("n", tn), ("e", te)):
        assert np.sqrt(np.mean((est[f"wind_{c}"] - v) ** 2)) < 1.2  # measured 0.75, 0.50
    assert est.attrs["filter"] == "static" and est.units["wind_n"] == "m/s"


def test_static_without_tilt_map_says_so(case):
    _, r = case
    cal = read_toml(CAL)  # the paper's values carry no tilt map
    with pytest.raises(runner.FilterError, match="tilt map"):
        runner.run("static", r.to_flight(), cal)


def test_estimate_writes_parquet_and_summarises(case, tmp_path):
    from windcli.estimate import estimate, format_summary
    from windcli.flight import Flight

    cal, r = case
    out = tmp_path / "est"
    res = estimate(r.to_flight(), cal, ("tekf", "static"), start=12.0, end=48.0, out=out)
    assert set(res) == {"tekf", "static"}
    back = Flight.read(out)
    assert set(back.streams) == {"tekf", "static"}
    assert back["tekf"].units["wind_n"] == "m/s" and back["tekf"].units["nis_gps_pos"] == "1"
    np.testing.assert_array_equal(back["tekf"]["wind_e"], res["tekf"]["wind_e"])
    assert back["tekf"].attrs["calibration"] == "sk8_paper"
    text = format_summary(res)
    assert "tekf" in text and "static" in text and "from" in text and "gps_pos: 181 used" in text
    assert len(text.splitlines()) < 25


def test_estimate_checks_all_filters_first(case):
    from windcli.estimate import estimate

    _, r = case
    f = r.to_flight()
    del f.streams["gps"]
    with pytest.raises(runner.FilterError, match="gps"):
        estimate(f, CAL, ("static", "tekf"))
    with pytest.raises(Exception, match="not found"):
        estimate(f, "calibration/none.toml", ("tekf",))
