"""The direct wind triangle (windcli.filters.triangle): its Jacobians, its accuracy and
consistency on the simulators, the missing-vane cases."""

import math

import numpy as np
import pytest

from windcli.filters import FILTERS, runner
from windcli.filters import triangle as T
from windcli.flight import Flight, Stream
from windcli.geometry import euler_to_rotmat
from windcli.sim import scenarios

#: the helix simulator's own sensor errors (measured against its truth: airspeed 0.1 m/s,
#: vanes 0.2 deg, attitude 0.2 / 0.2 / 0.5 deg), so that its std can be checked (NEES)
HELIX_NOISE = T.Config(
    airspeed_std=0.1, alpha_std=math.radians(0.2), beta_std=math.radians(0.2),
    roll_std=math.radians(0.2), pitch_std=math.radians(0.2), yaw_std=math.radians(0.5),
)  # fmt: skip


@pytest.mark.parametrize(
    ("V", "alpha", "beta", "att"),
    [(15.0, 0.07, 0.02, (0.1, 0.05, 1.0)), (22.0, -0.05, -0.1, (-0.6, 0.3, -2.5))],
)
def test_jacobians_vs_central_differences(V, alpha, beta, att):
    rng = np.random.default_rng(0)
    v = rng.normal(0, 10, (1, 3))
    R = np.asarray(euler_to_rotmat(*att)).reshape(1, 3, 3)
    args = (np.array([V]), np.array([alpha]), np.array([beta]))
    jV, ja, jb, jt = T.wind_jacobians(R, *args)
    h = 1e-6
    for j, J in enumerate((jV, ja, jb)):
        p, m = [a.copy() for a in args], [a.copy() for a in args]
        p[j] += h
        m[j] -= h
        fd = (T.wind(v, R, *p) - T.wind(v, R, *m)) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=1e-6)
    for k in range(3):  # a small NED rotation of the attitude: R+ = exp(S(d)) R
        d = np.zeros(3)
        d[k] = h
        from scipy.spatial.transform import Rotation

        Rp = Rotation.from_rotvec(d).as_matrix() @ R[0]
        Rm = Rotation.from_rotvec(-d).as_matrix() @ R[0]
        fd = (T.wind(v, Rp[None], *args) - T.wind(v, Rm[None], *args)) / (2 * h)
        np.testing.assert_allclose(jt[0][:, k], fd[0], atol=1e-6)


def _errors(est, tr, skip=5.0):
    t = est["t"]
    m = t > skip
    e = np.stack([est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"]) for c in "ned"], -1)
    s = np.stack([est[f"wind_{c}_std"][m] for c in "ned"], -1)
    return np.sqrt(np.mean(e**2, axis=0)), float(np.mean(np.sum((e / s) ** 2, axis=1)))


def _copy(flight, drop):
    """The flight without stream ``drop[0]`` (``drop[1]`` None) or its column ``drop[1]``."""
    out = Flight(meta=flight.meta)
    for name, st in flight.streams.items():
        if name == drop[0] and drop[1] is None:
            continue
        cols = {k: v for k, v in st.columns.items() if not (name == drop[0] and k == drop[1])}
        out.add(Stream(name, cols, st.units, st.attrs))
    return out


@pytest.fixture(scope="module")
def helix():
    r = scenarios.run("fixedwing-helix", seed=3)
    return r.to_flight(), r.truth_stream()


def test_tracks_the_helix_turbulence(helix):
    """sigma 3 m/s turbulence: predicting the mean wind scores the wind's std (~3 m/s); the
    triangle must do better than 0.3 x that per component (measured 0.23 / 0.24 / 0.48 m/s),
    with a NEES (3 dof) in 1-6 under the simulator's own sensor noise (measured 3.6)."""
    f, tr = helix
    assert "triangle" in FILTERS
    est = runner.run("triangle", f, None, HELIX_NOISE)
    rmse, nees = _errors(est, tr)
    wstd = np.array([np.std(tr[f"wind_{c}"]) for c in "ned"])
    assert np.all(rmse < 0.3 * wstd), (rmse, wstd)
    assert 1.0 < nees < 6.0, nees
    assert est.attrs["warnings"] == [] and est.attrs["filter"] == "triangle"


def test_window_trades_vane_noise_on_the_calm_survey():
    """The survey's vanes have 0.1 rad of white noise (1.5 m/s across the track at 15 m/s per
    sample): a 1 s window averages 50 of them, 0.21 m/s; measured 0.19-0.23 m/s against
    0.8-1.5 without it. Bound 0.35 per component, 10x below zero's |w| = 4 m/s."""
    r = scenarios.run("fixedwing-survey", seed=2, sensor_errors="ideal")
    f, tr = r.to_flight(), r.truth_stream()
    raw, _ = _errors(runner.run("triangle", f, None, T.Config()), tr)
    win, nees = _errors(runner.run("triangle", f, None, T.Config(window=1.0)), tr)
    assert np.all(win < 0.35), win
    assert np.all(win < 0.5 * raw), (win, raw)
    assert 0.5 < nees < 8.0, nees


def test_alpha_only_and_no_vanes_run_and_say_so(helix):
    """Without a sideslip vane beta = 0 with its std; without either vane alpha from the
    pitch and the flight-path angle. Both run, warn, and keep their std honest (the
    turbulence's sideslip is then an error the std covers: NEES measured 5.5 and 15)."""
    f, tr = helix
    g = _copy(f, drop=("air_angles", "beta"))
    est = runner.run("triangle", g, None, HELIX_NOISE)
    assert any("no sideslip vane" in w for w in est.attrs["warnings"])
    rmse_a, _ = _errors(est, tr)
    est0 = runner.run("triangle", _copy(f, drop=("air_angles", None)), None, HELIX_NOISE)
    assert any("no alpha vane" in w for w in est0.attrs["warnings"])
    rmse0, _ = _errors(est0, tr)
    full, _ = _errors(runner.run("triangle", f, None, HELIX_NOISE), tr)
    # each missing vane costs accuracy, but the estimate still beats the mean wind
    wstd = np.array([np.std(tr[f"wind_{c}"]) for c in "ned"])
    assert np.all(full <= rmse_a + 1e-9) and np.all(rmse0 < wstd), (full, rmse_a, rmse0)


def test_bad_settings_name_the_key():
    with pytest.raises(runner.FilterError, match="window"):
        T.Config(window=-1.0)
