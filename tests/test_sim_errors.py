"""Sensor-error profiles of the fixed-wing simulators (windcli.sim.errors): ideal changes
nothing, each error enters as documented (checked against the ideal flight of the same seed,
whose white noise is the same draw), draws are seeded, and bad profiles get one-line errors."""

import numpy as np
import pytest

from windcli.errors import WindcliError
from windcli.sim import errors
from windcli.sim.scenarios import run

SEED = 1000


@pytest.fixture(scope="module")
def ideal():
    return run("fixedwing-survey", seed=SEED, duration=20.0)


def _fixed(**kw):
    return run("fixedwing-survey", seed=SEED, duration=20.0, sensor_errors=kw)


def test_ideal_is_the_simulator(ideal):
    again = run("fixedwing-survey", seed=SEED, duration=20.0, sensor_errors="ideal")
    for name, cols in ideal.streams.items():
        for c, v in cols.items():
            np.testing.assert_array_equal(v, again.streams[name][c], err_msg=f"{name}.{c}")


def test_realistic_is_seeded_and_recorded(ideal):
    a = run("fixedwing-survey", seed=SEED, duration=20.0, sensor_errors="realistic")
    b = run("fixedwing-survey", seed=SEED, duration=20.0, sensor_errors="realistic")
    c = run("fixedwing-survey", seed=SEED + 1, duration=20.0, sensor_errors="realistic")
    e = a.meta["sensor_errors"]
    assert e == b.meta["sensor_errors"] and e != c.meta["sensor_errors"]
    assert e["profile"] == "realistic" and 0.75 <= e["pitot_scale"] <= 1.0
    np.testing.assert_array_equal(
        a.streams["airspeed"]["airspeed"], b.streams["airspeed"]["airspeed"]
    )
    # the realistic survey flies in turbulence (the ideal one in the constant wind)
    assert e["turbulence"] > 0 and np.std(a.truth["wind_n"]) > 0.2 * e["turbulence"]
    assert np.std(ideal.truth["wind_n"]) < 1e-9


def test_pitot_and_vanes(ideal):
    r = _fixed(pitot_scale=0.8, pitot_offset=0.3, alpha_offset_deg=2.0, beta_offset_deg=-1.0)
    np.testing.assert_allclose(
        r.streams["airspeed"]["airspeed"], 0.8 * ideal.streams["airspeed"]["airspeed"] + 0.3
    )
    d = r.streams["air_angles"]["alpha"] - ideal.streams["air_angles"]["alpha"]
    np.testing.assert_allclose(d, np.radians(2.0))
    d = r.streams["air_angles"]["beta"] - ideal.streams["air_angles"]["beta"]
    np.testing.assert_allclose(d, np.radians(-1.0))
    np.testing.assert_array_equal(r.streams["imu"]["gyro_x"], ideal.streams["imu"]["gyro_x"])


def test_gps_latency(ideal):
    r = _fixed(gps_latency=0.2)
    t, tt = ideal.streams["gps"]["t"], ideal.truth["t"]
    late = np.clip(t - 0.2, tt[0], None)
    for a in "ned":
        want = ideal.streams["gps"][f"vel_{a}"] + (
            np.interp(late, tt, ideal.truth[f"vel_{a}"]) - np.interp(t, tt, ideal.truth[f"vel_{a}"])
        )
        np.testing.assert_allclose(r.streams["gps"][f"vel_{a}"], want, atol=1e-12)
    # the position moved back along the path by ~ 0.2 s of ground speed
    from windcli.geometry import geodetic_to_ned

    o = ideal.meta["origin"]
    p = [geodetic_to_ned(x.streams["gps"]["lat"], x.streams["gps"]["lon"], x.streams["gps"]["alt"],
                         o["lat"], o["lon"], o["alt"]) for x in (r, ideal)]  # fmt: skip
    shift = np.hypot(p[0][0] - p[1][0], p[0][1] - p[1][1])[5:]
    gs = np.hypot(ideal.streams["gps"]["vel_n"], ideal.streams["gps"]["vel_e"])[5:]
    np.testing.assert_allclose(shift, 0.2 * gs, rtol=0.05)


def test_imu_misalignment_and_biases(ideal):
    m = np.array([1.0, -0.5, 0.3])
    r = _fixed(imu_misalignment_deg=list(m), gyro_bias=[1e-3, 0.0, 0.0], accel_bias=[0, 0.1, 0])
    from windcli.geometry import rotvec_to_rotmat

    C = rotvec_to_rotmat(np.radians(m))
    g0 = np.stack([ideal.streams["imu"][f"gyro_{a}"] for a in "xyz"])
    g1 = np.stack([r.streams["imu"][f"gyro_{a}"] for a in "xyz"])
    np.testing.assert_allclose(g1, C.T @ g0 + np.array([[1e-3], [0], [0]]), atol=1e-12)
    a0 = np.stack([ideal.streams["imu"][f"accel_{a}"] for a in "xyz"])
    a1 = np.stack([r.streams["imu"][f"accel_{a}"] for a in "xyz"])
    np.testing.assert_allclose(a1, C.T @ a0 + np.array([[0], [0.1], [0]]), atol=1e-12)
    np.testing.assert_allclose(r.truth["accel_bias_y"], ideal.truth["accel_bias_y"] + 0.1)


def test_magnetometer_iron(ideal):
    S = [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.0]]
    r = _fixed(mag_hard_iron=[0.05, 0.0, -0.02], mag_soft_iron=S)
    m0 = np.stack([ideal.streams["mag"][f"mag_{a}"] for a in "xyz"])
    m1 = np.stack([r.streams["mag"][f"mag_{a}"] for a in "xyz"])
    np.testing.assert_allclose(m1, np.asarray(S) @ m0 + np.array([[0.05], [0], [-0.02]]))


def test_coloured_gps_error_statistics():
    r = run("fixedwing-survey", seed=3, duration=150.0)
    c = run("fixedwing-survey", seed=3, duration=150.0,
            sensor_errors={"gps_vel_sigma": 0.3, "gps_vel_tau": 2.0})  # fmt: skip
    d = c.streams["gps"]["vel_n"] - r.streams["gps"]["vel_n"]
    # stationary std 0.3 m/s; 750 samples over 75 time constants: std within ~20 %
    assert 0.22 < d.std() < 0.38
    # coloured: neighbours 0.2 s apart correlate by exp(-0.2 / 2) = 0.90
    rho = np.corrcoef(d[1:], d[:-1])[0, 1]
    assert 0.8 < rho < 0.97


def test_helix_keeps_its_turbulence_and_takes_the_errors():
    a = run("fixedwing-helix", seed=1, duration=10.0)
    b = run("fixedwing-helix", seed=1, duration=10.0, sensor_errors={"pitot_scale": 0.9})
    np.testing.assert_allclose(
        b.streams["airspeed"]["airspeed"], 0.9 * a.streams["airspeed"]["airspeed"]
    )
    np.testing.assert_array_equal(a.truth["wind_n"], b.truth["wind_n"])
    r = run("fixedwing-helix", seed=1, duration=10.0, sensor_errors="realistic")
    assert r.meta["sensor_errors"]["turbulence"] is None  # its own field, not the profile's


def test_toml_profile(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('base = "realistic"\npitot_scale = 0.7\ngps_latency = {uniform = [0.1, 0.1]}\n')
    e = errors.draw(p, 5)
    assert e.pitot_scale == 0.7 and e.gps_latency == pytest.approx(0.1)
    assert e.profile == "p" and e.turbulence is not None
    # the other draws are those of the realistic profile for that seed
    assert e.alpha_offset_deg == errors.draw("realistic", 5).alpha_offset_deg


@pytest.mark.parametrize(
    "text, words",
    [
        ("pitot_scal = 0.8", "unknown sensor error 'pitot_scal'"),
        ("pitot_scale = {gauss = [1, 2]}", "give a number or one of"),
        ("gps_latency = {uniform = [0.2, 0.1]}", "not a valid range"),
        ('base = "bad"', "base must be"),
        ("pitot_scale = [", "not a valid TOML"),
        ('pitot_scale = "x"', "is not a number"),
        ("pitot_scale = 0", "pitot_scale must be > 0"),
    ],
)
def test_bad_profiles(tmp_path, text, words):
    p = tmp_path / "bad.toml"
    p.write_text(text + "\n")
    with pytest.raises(WindcliError) as ei:
        errors.draw(p, 0)
    assert words in str(ei.value)


def test_quad_takes_its_own_entries(tmp_path):
    """The quad scenarios take the profiles too (tests/test_sim_quad_errors.py), with their
    own entries: a fixed-wing entry in a quad profile is named in a one-line error."""
    e = errors.draw("realistic", 0, kind="quad", flight="hover")
    assert isinstance(e, errors.QuadErrors) and not e.is_ideal()
    p = tmp_path / "q.toml"
    p.write_text("pitot_scale = 0.8\n")
    with pytest.raises(WindcliError, match="unknown quad sensor error 'pitot_scale'"):
        run("quad-hover", seed=0, duration=5.0, sensor_errors=p)
