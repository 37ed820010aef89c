"""``fw-iekf`` / ``fw-ekf`` of paper 002 (windcli.filters.se3wind): the SE(3) symmetry of
Props. 1-2 checked numerically, the Jacobians of both error definitions against central finite
differences (each filter under its own error, manif style), the inputs formed from a log, the
profile, missing streams, accuracy on simulated helices and the CLI end to end."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import ROOT
from windcli.filters import fw_ekf, fw_iekf, runner, se3wind
from windcli.filters.health import Settings
from windcli.flight import Flight, Stream

MODS = {"fw-iekf": fw_iekf, "fw-ekf": fw_ekf}
MTD2 = ROOT / "calibration" / "mtd2.toml"


def _R(q):
    return se3wind.quat_rot(np.asarray(q, dtype=np.float64))


def _q(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _log(R):
    return Rotation.from_matrix(R).as_rotvec()


def _random_state(seed):
    rng = np.random.default_rng(seed)
    q = Rotation.random(random_state=rng).as_quat()
    xs = np.concatenate(
        [rng.normal(0, 50, 3), np.roll(q, 1), rng.normal(0, 8, 3) + [20, 0, 1]]
        + [rng.normal(0, 0.5, 3), rng.normal(0, 4, 3)]
    )
    return xs, rng.normal(0, 3, 3), rng.normal(0, 2, 3)  # state, f_A, m_A


def _params(mode, inertia=None):
    return se3wind.params_array(se3wind.Config(model="paper"), mode, inertia)


def _act(xs, Xg, Rg):
    """phi_g(x) of eq. 6: (X + X_g, R R_g^T, R_g v_r, R_g omega, V_w)."""
    out = xs.copy()
    out[0:3] += Xg
    out[3:7] = _q(_R(xs[3:7]) @ Rg.T)
    out[7:10] = Rg @ xs[7:10]
    out[10:13] = Rg @ xs[10:13]
    return out


# ----------------------------------------------------------------------------- symmetry
@pytest.mark.parametrize("seed", range(4))
def test_dynamics_invariant_and_output_equivariant(seed):
    """Props. 1-2: D phi_g . f(x, u) = f(phi_g(x), psi_g(u)) and h(phi_g(x)) = rho_g(h(x)),
    for a random g, to rounding. Eq. 1d needs the inertia transformed as R_g I R_g^T."""
    xs, fa, ma = _random_state(seed)
    rng = np.random.default_rng(100 + seed)
    Xg, Rg = rng.normal(0, 100, 3), Rotation.random(random_state=rng).as_matrix()
    inertia = se3wind.inertia_matrix(se3wind.Config())
    p = _params(0)
    pg = _params(0, Rg @ inertia @ Rg.T)
    xd, vd, wd = se3wind.derivatives(xs, fa, ma, p)
    xg = _act(xs, Xg, Rg)
    xdg, vdg, wdg = se3wind.derivatives(xg, Rg @ fa, Rg @ ma, pg)
    np.testing.assert_allclose(xdg, xd, atol=1e-10)  # d/dt (X + X_g) = X_dot
    np.testing.assert_allclose(vdg, Rg @ vd, atol=1e-10)  # d/dt (R_g v_r) = R_g v_r_dot
    np.testing.assert_allclose(wdg, Rg @ wd, atol=1e-10)
    # d/dt (R R_g^T) = R S(omega) R_g^T must equal R' S(omega') at the transformed state
    S = lambda a: np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])  # noqa: E731
    np.testing.assert_allclose(
        _R(xg[3:7]) @ S(xg[10:13]), _R(xs[3:7]) @ S(xs[10:13]) @ Rg.T, atol=1e-10
    )
    # the output (eq. 4) and rho_g (eq. 8)
    np.testing.assert_allclose(se3wind.meas_model(1, xg), xs[0:3] + Xg, atol=1e-9)
    np.testing.assert_allclose(_R(se3wind.meas_model(2, xg)), _R(xs[3:7]) @ Rg.T, atol=1e-12)
    np.testing.assert_allclose(se3wind.meas_model(3, xg), Rg @ xs[7:10], atol=1e-12)
    np.testing.assert_allclose(se3wind.meas_model(4, xg), Rg @ xs[10:13], atol=1e-12)
    # without transforming the (anisotropic) inertia eq. 1d is NOT invariant: the check bites
    _, _, wd_bad = se3wind.derivatives(xg, Rg @ fa, Rg @ ma, p)
    assert np.abs(wd_bad - Rg @ wd).max() > 1e-3
    # an isotropic inertia needs no transformation
    piso = _params(0, 0.3 * np.eye(3))
    _, _, wdi = se3wind.derivatives(xs, fa, ma, piso)
    _, _, wdgi = se3wind.derivatives(xg, Rg @ fa, Rg @ ma, piso)
    np.testing.assert_allclose(wdgi, Rg @ wdi, atol=1e-10)


def _err_iekf(xs, xh):
    Rh = _R(xh[3:7])
    return np.concatenate(
        [
            xs[0:3] - xh[0:3],
            _log(_R(xs[3:7]) @ Rh.T),
            Rh @ (xs[7:10] - xh[7:10]),
            Rh @ (xs[10:13] - xh[10:13]),
            xs[13:16] - xh[13:16],
        ]
    )


def _err_ekf(xs, xh):
    d = xs - xh
    return np.concatenate([d[0:3], _log(_R(xh[3:7]).T @ _R(xs[3:7])), d[7:16]])


ERRORS = {"fw-iekf": _err_iekf, "fw-ekf": _err_ekf}


def test_invariant_error_is_invariant_and_the_conventional_is_not():
    xs, _, _ = _random_state(1)
    xh, _, _ = _random_state(2)
    rng = np.random.default_rng(3)
    Xg, Rg = rng.normal(0, 100, 3), Rotation.random(random_state=rng).as_matrix()
    for name, inv in (("fw-iekf", True), ("fw-ekf", False)):
        e0 = ERRORS[name](xs, xh)
        e1 = ERRORS[name](_act(xs, Xg, Rg), _act(xh, Xg, Rg))
        assert np.allclose(e0, e1, atol=1e-9) == inv, name


def test_invariant_jacobian_depends_only_on_invariants():
    """The IEKF's A is unchanged by phi_g (inertia transformed with the state); the EKF's
    changes with the attitude."""
    xh, _, _ = _random_state(4)
    rng = np.random.default_rng(5)
    Xg, Rg = rng.normal(0, 100, 3), Rotation.random(random_state=rng).as_matrix()
    inertia = se3wind.inertia_matrix(se3wind.Config())
    for mode, inv in ((0, True), (1, False)):
        A0 = se3wind.error_jacobian(xh, _params(mode))
        A1 = se3wind.error_jacobian(_act(xh, Xg, Rg), _params(mode, Rg @ inertia @ Rg.T))
        assert np.allclose(A0, A1, atol=1e-9) == inv, mode


# ----------------------------------------------------------------------------- Jacobians
def _flow(xs, fa, ma, p, h):
    """One first-order step of +-h of the nonlinear model (exact rotation)."""
    xd, vd, wd = se3wind.derivatives(xs, fa, ma, p)
    out = xs.copy()
    out[0:3] += h * xd
    out[7:10] += h * vd
    out[10:13] += h * wd
    out[3:7] = _q(_R(xs[3:7]) @ Rotation.from_rotvec(h * xs[10:13]).as_matrix())
    return out


def _fd(f, n, eps):
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        cols.append((f(e) - f(-e)) / (2 * eps))
    return np.stack(cols, -1)


@pytest.mark.parametrize("name", MODS)
def test_retract_inverts_error(name):
    xh, _, _ = _random_state(3)
    xi = np.random.default_rng(1).normal(0, 0.2, 15)
    np.testing.assert_allclose(ERRORS[name](MODS[name].retract(xh, xi), xh), xi, atol=1e-12)


@pytest.mark.parametrize("name", MODS)
@pytest.mark.parametrize("seed", range(3))
def test_error_dynamics_jacobian_vs_central_differences(name, seed):
    mod = MODS[name]
    p = mod.params_array(se3wind.Config(model="paper"))
    xh, fa, ma = _random_state(seed)
    err, h = ERRORS[name], 1e-5

    def rate(xi):
        xs = mod.retract(xh, xi)
        ep = err(_flow(xs, fa, ma, p, h), _flow(xh, fa, ma, p, h))
        em = err(_flow(xs, fa, ma, p, -h), _flow(xh, fa, ma, p, -h))
        return (ep - em) / (2 * h)

    A = mod.error_jacobian(xh, p)
    np.testing.assert_allclose(A, _fd(rate, 15, 1e-4), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(rate(np.zeros(15)), 0, atol=1e-7)


def test_the_two_error_dynamics_differ():
    xh, _, _ = _random_state(0)
    Ai = fw_iekf.error_jacobian(xh, fw_iekf.params_array(se3wind.Config(model="paper")))
    Ae = fw_ekf.error_jacobian(xh, fw_ekf.params_array(se3wind.Config(model="paper")))
    assert np.abs(Ai - Ae).max() > 0.5
    assert np.all(Ai[6:9, 6:9] == 0)  # invariant: the v_r error does not feed itself


@pytest.mark.parametrize("name", MODS)
@pytest.mark.parametrize("kind", [1, 2, 3, 4], ids=se3wind.MEASUREMENTS)
def test_measurement_jacobian_vs_central_differences(name, kind):
    mod = MODS[name]
    xh, _, _ = _random_state(11 + kind)

    def z(xi):
        return mod.innovation(kind, xh, mod.meas_model(kind, mod.retract(xh, xi)))

    H = mod.meas_jacobian(kind)
    np.testing.assert_allclose(H, _fd(z, 15, 1e-6), rtol=1e-6, atol=1e-8)
    # and the output error is exactly the error block, not only to first order
    xi = np.random.default_rng(kind).normal(0, 0.3, 15)
    np.testing.assert_allclose(z(xi), H @ xi, atol=1e-10)


# ----------------------------------------------------------------------------- inputs, profile
def test_specific_moment_from_the_gyro():
    """m_A from the Savitzky-Golay derivative of the gyro matches the simulator's truth: to
    rounding of the fit without turbulence, to ~6 % (window 0.05 s) in the paper's 0.3 s von
    Karman gusts (0.11 s: 26 %, 0.21 s: 52 %: hence the short default window)."""
    from windcli.sim import helix

    inertia = se3wind.inertia_matrix(se3wind.Config())
    k = slice(50, -50)
    for wind, tol in (((3.0, -2.0, 0.5), 0.1), (None, 0.1)):
        r = helix.simulate(seed=2, duration=40, noise=False, wind=wind)
        s = r.streams
        t = s["imu"]["t"]
        gyro = np.stack([s["imu"][f"gyro_{a}"] for a in "xyz"], -1)
        w, wd = se3wind.angular_acceleration(t, gyro, se3wind.Config().m_a_window)
        m_a = se3wind.specific_moment(w, wd, inertia)
        truth = np.stack([s["aero"][f"m_a_{a}"] for a in "xyz"], -1)
        scale = np.sqrt(np.mean(truth[k] ** 2))
        err = np.sqrt(np.mean((m_a[k] - truth[k]) ** 2))
        assert err < tol * scale, (wind, err, scale)
    # differentiation noise: 3e-3 rad/s white gyro noise at 100 Hz, 5-point quadratic fit
    noisy = gyro + np.random.default_rng(0).normal(0, 3e-3, gyro.shape)
    _, wdn = se3wind.angular_acceleration(t, noisy, 0.05)
    sd = np.std(wdn[k] - wd[k])
    pred = 3e-3 * np.sqrt(12 / (5 * (5**2 - 1))) / 0.01  # slope noise of a 5-point LS fit
    assert 0.8 * pred < sd < 1.2 * pred, (sd, pred)


def test_profile_toml_agrees_with_config_defaults(tmp_path):
    cfg = se3wind.Config()
    prof = se3wind.load_profile(MTD2)
    for k in ("mass", "Ixx", "Iyy", "Izz", "Ixz"):
        assert prof[k] == getattr(cfg, k) == se3wind.MTD2_PROFILE[k], k
    np.testing.assert_array_equal(
        se3wind.inertia_matrix(se3wind.Config(profile=str(MTD2))), se3wind.inertia_matrix(cfg)
    )
    other = tmp_path / "other.toml"
    other.write_text(
        '[vehicle]\nname = "x"\nmass = 2.0\n[inertia]\nIxx = 1.0\nIyy = 2.0\nIzz = 3.0\nIxz = 0.0\n'
    )
    np.testing.assert_array_equal(
        se3wind.inertia_matrix(se3wind.Config(profile=str(other))), np.diag([1.0, 2.0, 3.0])
    )
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass = 2.0\n")
    with pytest.raises(runner.FilterError, match="not a vehicle profile"):
        se3wind.inertia_matrix(se3wind.Config(profile=str(bad)))


#: the helix simulator's sensor errors as R (GPS ~1 m, probe 0.1 m/s, attitude and gyro
#: 0.005) and the gust drive (se3wind.Config.q_gust): the diagnosis of the paper model's
#: NIS ~1e4 (GPS) and ~3e4 (probe) on this helix
GUST = dict(gps_pos_std=(1.0, 1.0, 1.0), vr_std=0.1, attitude_std=0.005, gyro_std=0.005)


# ----------------------------------------------------------------------------- flights
@pytest.fixture(scope="module")
def helix_flight():
    from windcli.sim.scenarios import run

    r = run("fixedwing-helix", seed=5, duration=50)
    return r.to_flight(), r.truth_stream()


def _without(flight, stream=None, column=None):
    out = Flight(meta=flight.meta)
    for name, s in flight.streams.items():
        if name == stream and column is None:
            continue
        cols = {k: v for k, v in s.columns.items() if not (name == stream and k == column)}
        out.add(Stream(name, cols, s.units, s.attrs))
    return out


@pytest.mark.parametrize("name", MODS)
def test_missing_air_angles_named(helix_flight, name):
    f, _ = helix_flight
    with pytest.raises(runner.FilterError, match="air_angles"):
        runner.run(name, _without(f, "air_angles"), None)
    with pytest.raises(runner.FilterError, match="lacks alpha"):
        runner.run(name, _without(f, "air_angles", "alpha"), None)
    # without a sideslip vane only when told to refuse (beta_missing_std = None)
    with pytest.raises(runner.FilterError, match="lacks beta"):
        runner.run(name, _without(f, "air_angles", "beta"), None,
                   se3wind.Config(model="paper", beta_missing_std=None))  # fmt: skip


@pytest.mark.parametrize("name", MODS)
def test_alpha_only_runs_and_says_so(helix_flight, name):
    """Most airframes have no sideslip vane: beta = 0 with a 3 deg std (the body-y noise
    widened by V x 3 deg, 1.05 m/s at 20 m/s), said in the warnings. On this helix (its
    turbulence gives sideslips of several degrees) with the gust drive: 1.6 / 2.2 / 1.1 m/s
    measured, the probe NIS/dim 1.0; bound: better than the mean wind (1.0 x std) and a
    consistent probe NIS (0.3-3 x dim)."""
    f, tr = helix_flight
    cfg = se3wind.Config(model="paper", **GUST, q_gust=8.0, q_omega=0.1)
    est = runner.run(name, _without(f, "air_angles", "beta"), None, cfg)
    assert any("no sideslip vane" in w for w in est.attrs["warnings"])
    rmse = _wind_rmse(est, tr, 10.0)
    wstd = np.array([np.std(np.asarray(tr[f"wind_{c}"])[np.asarray(tr.t) > 10]) for c in "ned"])
    assert np.all(rmse < 0.8 * wstd), (rmse, wstd)
    air = est.attrs["measurements"]["airdata"]
    assert 0.3 < air["mean_nis"] / air["dim"] < 3.0, air


def _wind_rmse(est, tr, t_after):
    t = est["t"]
    m = t > t_after
    return np.array(
        [
            np.sqrt(np.mean((est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"])) ** 2))
            for c in "ned"
        ]
    )


@pytest.mark.parametrize("name", MODS)
def test_constant_wind_noiseless_is_exact(name):
    """Without turbulence or sensor noise the model is exact: the wind to ~1 cm/s."""
    from windcli.sim import helix

    r = helix.simulate(seed=1, duration=30, wind=(3.0, -2.0, 0.5), noise=False)
    est = runner.run(name, r.to_flight(), None)
    assert np.all(_wind_rmse(est, r.truth_stream(), 5.0) < 0.03)  # measured 0.011 max


@pytest.mark.parametrize("name", MODS)
def test_helix_accuracy_from_the_paper_initial_estimate(helix_flight, name):
    """The paper's deliberately bad start (Section 5), the default (realistic) model: after
    10 s the wind error is under 0.3 x the wind's std per axis (predicting the mean wind
    scores 1.0 x, the paper's model 0.95-1.05 x: test_gust_drive_...), and the wind NEES over
    3 dof (from the per-axis stds) within 1-6 (its 95 % band for one run of ~30 independent
    gust intervals is about 1.9-4.3; the wider band allows the cross-covariances the per-axis
    stds leave out). Helix report seeds 1000-1019: 0.40 m/s 3-D at the probe rate."""
    f, tr = helix_flight
    pi = se3wind.PAPER_INITIAL
    cfg = se3wind.Config(
        x0_pos=pi["pos"], x0_euler=pi["euler"], x0_vr=pi["vr"], x0_omega=pi["omega"],
        x0_wind=pi["wind"],
    )  # fmt: skip
    assert cfg.model == "realistic"
    est = runner.run(name, f, None, cfg)
    rm = _wind_rmse(est, tr, 10.0)
    m = est["t"] > 10.0
    std = np.array([np.std(np.asarray(tr[f"wind_{c}"])[np.asarray(tr.t) > 10]) for c in "ned"])
    assert np.all(rm < 0.3 * std), (rm, std)
    z = np.stack([(est[f"wind_{c}"][m] - np.interp(est["t"][m], tr.t, tr[f"wind_{c}"]))
                  / est[f"wind_{c}_std"][m] for c in "ned"])  # fmt: skip
    nees = float(np.mean(np.sum(z**2, axis=0)))
    assert 1.0 < nees < 6.0, nees
    # started ~36 m/s off
    w0 = np.array([est["wind_n"][0], est["wind_e"][0], est["wind_d"][0]])
    assert np.linalg.norm(w0 - np.asarray(pi["wind"])) < 1e-9
    # the ~180 deg attitude error is gone at the first attitude updates: the attitude follows
    # the logged one (0.2-0.5 deg noise) to within a degree
    t = est["t"]
    m = t > 1.0
    for c in ("roll", "pitch", "yaw"):
        e = np.angle(np.exp(1j * (est[c][m] - np.interp(t[m], tr.t, np.unwrap(tr[c])))))
        assert np.degrees(np.sqrt(np.mean(e**2))) < 1.0, c


def _flags(on):
    names = ("gps_pos", "attitude", "airdata", "gyro")
    keys = ("use_gps", "use_attitude", "use_airdata", "use_gyro")
    return {k: n in on for n, k in zip(names, keys, strict=True)}


@pytest.mark.parametrize("kind", se3wind.MEASUREMENTS)
def test_each_measurement_alone(helix_flight, kind):
    """Each kind works on its own (asynchronous updates of its own block); GPS alone leaves
    v_r, omega and the attitude unobserved, and the paper's 1 cm GPS noise then throws them
    off until the Euler term blows up: reported as a divergence with its time, never written."""
    f, _ = helix_flight
    cfg = se3wind.Config(model="paper", **_flags({kind}))
    if kind == "gps_pos":
        with pytest.raises(runner.FilterDiverged, match=r"t = \d"):
            runner.run("fw-iekf", f, None, cfg, start=5.0, end=10.0)
        return
    est = runner.run("fw-iekf", f, None, cfg, start=5.0, end=10.0)
    block = {"attitude": "roll", "airdata": "vr_x", "gyro": "omega_x"}[kind]
    assert est[block + "_std"][-1] < 0.1  # P0 = 1: that kind's updates shrink it
    used = est.attrs["measurements"]
    assert used[kind]["used"] > 0 and all(used[k]["used"] == 0 for k in used if k != kind)


#: measured wind RMSE N/E/D (m/s, seed 5, 15-45 s) with one kind left out
LEFT_OUT = {
    ("fw-iekf", "gps_pos"): (3.55, 2.87, 3.09),  # wind from the initial GPS velocity only
    ("fw-iekf", "attitude"): (17.1, 19.0, 4.4),  # heading drifts: the wind is lost
    ("fw-iekf", "airdata"): (3.03, 2.99, 3.73),
    ("fw-iekf", "gyro"): (2.96, 3.06, 4.21),
    ("fw-ekf", "gps_pos"): (3.55, 2.87, 3.09),
    ("fw-ekf", "attitude"): (22.2, 21.1, 4.7),
    ("fw-ekf", "airdata"): (10.3, 16.1, 56.1),  # the EKF does not cope without the probe
    ("fw-ekf", "gyro"): (3.08, 3.22, 4.19),
}


#: the runner stops a filter whose wind passes 60 m/s as diverged; these runs go there on
#: purpose (a filter without one of its sensors) and measure how far
NO_LIMIT = Settings(max_wind_speed=1e4, max_air_speed=1e4)


@pytest.mark.parametrize("name,kind", LEFT_OUT)
def test_each_measurement_left_out(helix_flight, name, kind):
    f, tr = helix_flight
    others = set(se3wind.MEASUREMENTS) - {kind}
    cfg = se3wind.Config(model="paper", **_flags(others))
    est = runner.run(name, f, None, cfg, start=5.0, end=45.0, health=NO_LIMIT)
    rm = _wind_rmse(est, tr, 15.0)
    assert np.all(rm < 1.5 * np.asarray(LEFT_OUT[(name, kind)])), (name, kind, rm)


def test_iekf_copes_without_the_probe_and_the_ekf_does_not(helix_flight):
    f, tr = helix_flight
    cfg = se3wind.Config(model="paper", **_flags({"gps_pos", "attitude", "gyro"}))
    ri = _wind_rmse(runner.run("fw-iekf", f, None, cfg, start=5.0, end=45.0), tr, 15.0)
    est = runner.run("fw-ekf", f, None, cfg, start=5.0, end=45.0, health=NO_LIMIT)
    re_ = _wind_rmse(est, tr, 15.0)
    assert np.linalg.norm(ri) < 0.5 * np.linalg.norm(re_), (ri, re_)
    with pytest.raises(runner.FilterDiverged, match="beyond the physical limit"):
        runner.run("fw-ekf", f, None, cfg, start=5.0, end=45.0)  # the default limits stop it


# ----------------------------------------------------------------------------- CLI end to end
def _compare_rows(output: str) -> dict:
    """N, E, D RMSE per estimator from ``compare --json``."""
    import json

    d = json.loads(output)
    return {e["estimator"]: np.array([e[f"{c}_rmse"] for c in "ned"]) for e in d["estimators"]}


def test_cli_estimate_and_compare(tmp_path):
    """The sample helix (seed 404, sigma 3 m/s turbulence) through the CLI with the defaults:
    each SE(3) filter's N/E/D RMSE under 0.3 x the truth's std (the mean wind scores 1.0 x;
    the paper model 0.95-1.05 x) and its 3-D RMSE within 2 x the direct wind triangle's (the
    issue's bar), every kind's mean NIS within 0.3-3 x its dimension."""
    from click.testing import CliRunner

    from windcli.cli import main

    out = tmp_path / "est"
    cr = CliRunner()
    log = str(ROOT / "sample_logs" / "fixedwing_helix.bin")
    names = ("fw-iekf", "fw-ekf", "triangle")
    r = cr.invoke(main, ["estimate", log, "--filter", ",".join(names), "-o", str(out)])
    assert r.exit_code == 0, r.output
    for ln in (ln for ln in r.output.splitlines() if "mean NIS" in ln):
        nis, dim = map(float, re.search(r"mean NIS ([\d.]+) \(expected (\d+)\)", ln).groups())
        assert 0.3 * dim < nis < 3.0 * dim, ln
    truth = str(ROOT / "sample_logs" / "fixedwing_helix_truth.parquet")
    r = cr.invoke(main, ["compare", str(out), "--truth", truth, "--json"])
    assert r.exit_code == 0, r.output
    rows = _compare_rows(r.stdout)
    import pandas as pd

    tr = pd.read_parquet(truth)
    std = np.array([tr[f"wind_{c}"].std() for c in "ned"])
    for name in ("fw-iekf", "fw-ekf"):
        assert np.all(rows[name] < 0.3 * std), (name, rows[name], std)
        assert np.linalg.norm(rows[name]) <= 2.0 * np.linalg.norm(rows["triangle"]), rows


def test_sample_survey_bar():
    """The sample survey (constant wind; Table 2 noise: 0.1 rad vanes) with the demo's
    settings: fw-iekf's horizontal speed RMSE against the truth <= 0.15 m/s (the issue's bar;
    the direct wind triangle scores 0.95, the paper model 1.34), every kind's mean NIS within
    0.3-3 x its dimension and no health flag."""
    import pandas as pd

    from windcli import io
    from windcli.demo import _survey_configs

    f = io.read(ROOT / "sample_logs" / "fixedwing_survey.data")
    tr = pd.read_parquet(ROOT / "sample_logs" / "fixedwing_survey_truth.parquet")
    est = runner.run("fw-iekf", f, None, _survey_configs(["fw-iekf"])["fw-iekf"])
    t = est["t"]
    w = {c: np.interp(t, tr.t, tr[f"wind_{c}"]) for c in "ne"}
    sp = np.hypot(est["wind_n"], est["wind_e"]) - np.hypot(w["n"], w["e"])
    assert np.sqrt(np.mean(sp**2)) <= 0.15, np.sqrt(np.mean(sp**2))
    for kind, m in est.attrs["measurements"].items():
        assert 0.3 < m["mean_nis"] / m["dim"] < 3.0, (kind, m)
    assert np.all(est["health"] == 0)


@pytest.mark.parametrize("name", ["fw-iekf", "fw-ekf"])
def test_gust_drive_lets_the_filter_track_turbulence(helix_flight, name):
    """Eq. 1c moves v_r only by forces, so a gust (the wind changing, the ground velocity not
    yet) is a probe innovation the paper's model cannot explain: it predicts the mean wind
    (RMSE ~ the wind's std, ~3 m/s per axis here). With ``q_gust`` the wind drive moves v_r
    by -R^T n_w and the probe updates the wind through that correlation. Bounds derived from
    the useless answer: the mean wind scores 1.0 x std; with the drive the error must be
    under 0.35 x std per axis (measured on report seeds 1000-1009: 0.63 / 0.71 / 0.71 m/s
    against 2.95 / 3.21 / 3.78 without; NEES 6.0; probe NIS/dim 1.46)."""
    f, tr = helix_flight
    out = {}
    for label, kw in (("paper", {}), ("gust", {**GUST, "q_gust": 8.0})):
        est = runner.run(name, f, None, se3wind.Config(model="paper", **kw))
        m = est["t"] > 10
        e = np.stack([est[f"wind_{c}"][m] - np.interp(est["t"][m], tr.t, tr[f"wind_{c}"])
                      for c in "ned"])  # fmt: skip
        out[label] = (np.sqrt(np.mean(e**2, axis=1)), est.attrs["measurements"])
    wstd = np.array([np.std(np.asarray(tr[f"wind_{c}"])[np.asarray(tr.t) > 10]) for c in "ned"])
    assert np.all(out["paper"][0] > 0.7 * wstd), (out["paper"][0], wstd)
    assert np.all(out["gust"][0] < 0.35 * wstd), (out["gust"][0], wstd)
    air = out["gust"][1]["airdata"]
    assert 0.3 < air["mean_nis"] / air["dim"] < 3.0, air


@pytest.mark.parametrize("name", MODS)
def test_realistic_preset_tracks_and_is_consistent(helix_flight, name):
    """``model = "realistic"`` (se3wind.SE3_PRESETS: the gust drive, a metre of GPS, a
    0.5 m/s probe): under 0.35 x the wind's std per axis (the mean wind scores 1.0 x) and
    every kind's mean NIS within 0.3-3 x its dimension (the paper model: 100-30000 x)."""
    f, tr = helix_flight
    cfg = se3wind.Config(model="realistic")
    assert cfg.q_gust == "auto" and se3wind.Config(model="paper").q_gust == 0.0
    est = runner.run(name, f, None, cfg)
    rmse = _wind_rmse(est, tr, 10.0)
    wstd = np.array([np.std(np.asarray(tr[f"wind_{c}"])[np.asarray(tr.t) > 10]) for c in "ned"])
    assert np.all(rmse < 0.35 * wstd), (rmse, wstd)
    for kind, m in est.attrs["measurements"].items():
        assert 0.3 < m["mean_nis"] / m["dim"] < 3.0, (kind, m)
