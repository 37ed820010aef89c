"""``windcli estimate`` with the fixed-wing filters on the real logs of ../shared/real_logs
(skipped with a reason when absent, see conftest.py): a log lacking what the filters need
gets one clear line naming it and exit code 2, never a traceback; a log with the sensors
gets a run with those that work."""

import os

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import real_log
from windcli.cli import main
from windcli.flight import Flight

FW = ("mekf", "v-ukf", "va-ukf")
# (log, what the flight lacks for the fixed-wing filters)
LACKING = [
    ("paparazzi/2005_muret/test.data", "imu"),  # telemetry without IMU samples
    ("paparazzi/tudelft_2020/20_06_02__14_19_30.data", "airspeed"),  # no IMU, no airspeed
    ("paparazzi/2009_longyearbyen/09_05_13__14_38_13.data", "gps"),  # HITL bench, no GPS
]


def _estimate(*args):
    return CliRunner().invoke(main, ["estimate", *[os.fspath(a) for a in args]])


@pytest.mark.parametrize("rel,missing", LACKING, ids=[r.split("/")[1] for r, _ in LACKING])
def test_paparazzi_logs_without_the_needed_streams_say_so(rel, missing, tmp_path):
    log = real_log(rel)
    res = _estimate(log, "-o", tmp_path / "est", "--force")
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert missing in res.output and "mekf" in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
    assert not (tmp_path / "est").exists()  # nothing half-written


@pytest.mark.parametrize("name", FW)
def test_paparazzi_named_filter_names_the_missing_stream(name, tmp_path):
    log = real_log("paparazzi/2009_longyearbyen/09_05_13__14_38_13.data")
    res = _estimate(log, "--filter", name, "-o", tmp_path / "est")
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert f"{name!r}" in res.output and "gps" in res.output, res.output


def test_ardupilot_plane_ground_log_runs_all_fixed_wing_filters(tmp_path):
    """A ~1 s ArduPlane log on the ground: IMU, GPS, mag, baro; no airspeed or vanes. The
    three filters run on what works. Nothing measures the air: the MEKF's and v-UKF's wind
    stays at its prior; the va-UKF's moves with the GPS velocity (it measures ``R v_a + w``,
    and v_a and w are both uncertain: the error-definition point ii of paper 000 Sec. II.C)
    but stays inside its std."""
    log = real_log("ardupilot/plane_3.8.2_ground.BIN")
    out = tmp_path / "est"
    res = _estimate(log, "--filter", ",".join(FW), "-o", out, "--force")
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output
    f = Flight.read(out)
    for name in FW:
        assert f"{name}:" in res.output
        est = f[name]
        assert len(est.t) > 10
        for c in ("roll", "pitch", "yaw", "pos_n", "wind_n", "wind_n_std"):
            assert np.all(np.isfinite(est[c])), (name, c)
        if name == "va-ukf":
            assert np.all(np.abs(est["wind_n"]) < 3 * est["wind_n_std"])
        else:
            np.testing.assert_array_equal(est["wind_n"], est["wind_n"][0])  # no air data
        counts = est.attrs["measurements"]
        assert counts["gps_pos"]["used"] > 0 and counts["pitot"]["used"] == 0
