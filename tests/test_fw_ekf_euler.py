"""``fw-ekf-euler`` (windcli.filters.fw_ekf_euler): paper 002's conventional EKF as printed, on
Euler angles with the 9 entries of R_IB measured. Eqs. 9-10 against eq. 1b, the analytic
Jacobians against central finite differences on random states (both Euler branches), the
gimbal-lock guard (at the pole, and a vertical loop flown through it), tracking on the helix
with the realistic model, convergence from Section 5's initial estimate, the runner contract
and the campaign's optional column."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import ROOT
from windcli.filters import FILTERS, fw_ekf, fw_ekf_euler, runner, se3wind
from windcli.flight import Flight, Stream

E = fw_ekf_euler


def _random_state(seed, pitch=None):
    """15-state (X, Theta, v_r, omega, V_w), f_A, m_A; ``pitch`` overrides theta."""
    rng = np.random.default_rng(seed)
    th = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.3, 1.3), rng.uniform(-np.pi, np.pi)])
    if pitch is not None:
        th[1] = pitch
    xs = np.concatenate(
        [rng.normal(0, 50, 3), th, rng.normal(0, 8, 3) + [20, 0, 1]]
        + [rng.normal(0, 0.5, 3), rng.normal(0, 4, 3)]
    )
    return xs, rng.normal(0, 3, 3), rng.normal(0, 2, 3)


def _params():
    return E.params_array(se3wind.Config(model="paper"))


def _fd(f, x, eps):
    cols = []
    for j in range(len(x)):
        e = np.zeros(len(x))
        e[j] = eps
        cols.append((f(x + e) - f(x - e)) / (2 * eps))
    return np.stack(cols, -1)


def _S(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


#: states for the checks: generic ones, the non-canonical branch (Section 5's theta0 = 5 pi/4)
#: and 80 deg of pitch, where L's derivatives are 33 times their level-flight size
CASES = [(0, None), (1, None), (2, None), (3, 5 * math.pi / 4), (4, math.radians(80.0))]


# ----------------------------------------------------------------------------- model
@pytest.mark.parametrize("seed,pitch", CASES)
def test_euler_kinematics_agree_with_the_rotation_kinematics(seed, pitch):
    """Eq. 10 is geometry's ZYX matrix, and eq. 9's Theta_dot = L(Theta) omega moves R(Theta)
    by R S(omega) (eq. 1b), on either branch of the angles."""
    from windcli.geometry import euler_to_rotmat

    xs, fa, ma = _random_state(seed, pitch)
    th, w = xs[3:6], xs[9:12]
    R = E.meas_model(2, xs).reshape(3, 3)
    np.testing.assert_allclose(R, euler_to_rotmat(*th)[0], atol=1e-14)
    td = E.derivatives(xs, fa, ma, _params())[3:6]
    h = 1e-6

    def rot(a):
        x = xs.copy()
        x[3:6] = a
        return E.meas_model(2, x).reshape(3, 3)

    Rdot = (rot(th + h * td) - rot(th - h * td)) / (2 * h)
    np.testing.assert_allclose(Rdot, R @ _S(w), atol=1e-8)


@pytest.mark.parametrize("seed,pitch", CASES)
def test_derivatives_are_fw_ekfs_model(seed, pitch):
    """X_dot, v_r_dot, omega_dot are se3wind's eq. 1 at the same rotation."""
    xs, fa, ma = _random_state(seed, pitch)
    p = _params()
    d = E.derivatives(xs, fa, ma, p)
    R = E.meas_model(2, xs).reshape(3, 3)
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    x16 = np.concatenate([xs[0:3], [w, x, y, z], xs[6:15]])
    xd, vd, wd = se3wind.derivatives(
        x16, fa, ma, se3wind.params_array(se3wind.Config(model="paper"), 1)
    )
    np.testing.assert_allclose(d[0:3], xd, atol=1e-9)
    np.testing.assert_allclose(d[6:9], vd, atol=1e-9)
    np.testing.assert_allclose(d[9:12], wd, atol=1e-9)
    assert np.all(d[12:15] == 0)


# ----------------------------------------------------------------------------- Jacobians
@pytest.mark.parametrize("seed,pitch", CASES)
def test_dynamics_jacobian_vs_central_differences(seed, pitch):
    """Additive errors: the error dynamics are A = df/dx exactly."""
    xs, fa, ma = _random_state(seed, pitch)
    p = _params()
    A = E.error_jacobian(xs, p)
    num = _fd(lambda x: E.derivatives(x, fa, ma, p), xs, 1e-6)
    np.testing.assert_allclose(A, num, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(num).max()))
    # the structure the kernel's sparse propagation relies on: nothing on the wind rows
    assert np.all(A[12:15] == 0)


@pytest.mark.parametrize("seed,pitch", CASES)
@pytest.mark.parametrize("kind", [1, 2, 3, 4], ids=se3wind.MEASUREMENTS)
def test_measurement_jacobian_vs_central_differences(seed, pitch, kind):
    xs, _, _ = _random_state(seed, pitch)
    H = E.meas_jacobian(kind, xs)
    assert H.shape == (E.MEAS_DIMS[kind - 1], 15)
    np.testing.assert_allclose(H, _fd(lambda x: E.meas_model(kind, x), xs, 1e-6), atol=1e-9)
    # the innovation is the plain residual y - h(x_hat); additive retraction
    y = E.meas_model(kind, xs) + 0.01
    np.testing.assert_allclose(E.innovation(kind, xs, y), 0.01, atol=1e-15)
    xi = np.random.default_rng(kind).normal(0, 0.1, 15)
    np.testing.assert_allclose(E.retract(xs, xi) - xs, xi, atol=1e-12)


def test_attitude_entries_carry_twice_the_rotation_information():
    """|S(d) R|_F^2 = 2 |d|^2: H^T H of the 9 entries, mapped to a rotation-vector error,
    is 2 I, the sqrt(2) weighting the module docstring states."""
    xs, _, _ = _random_state(7)
    Hb = E.meas_jacobian(2, xs)[:, 3:6]
    # dR = S(d) R with d the NED rotation vector: d = T dTheta
    R = E.meas_model(2, xs).reshape(3, 3)
    T = np.stack([(_S_inv((Hb[:, j].reshape(3, 3)) @ R.T)) for j in range(3)], -1)
    G = np.linalg.inv(T).T @ Hb.T @ Hb @ np.linalg.inv(T)
    np.testing.assert_allclose(G, 2 * np.eye(3), atol=1e-12)


def _S_inv(M):
    return np.array([M[2, 1], M[0, 2], M[1, 0]])


def test_differs_from_fw_ekf():
    """Not fw-ekf renamed: the attitude block of A depends on the Euler angles (L(Theta))."""
    xs, _, _ = _random_state(0)
    A = E.error_jacobian(xs, _params())
    R = E.meas_model(2, xs).reshape(3, 3)
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    x16 = np.concatenate([xs[0:3], [w, x, y, z], xs[6:15]])
    B = fw_ekf.error_jacobian(x16, fw_ekf.params_array(se3wind.Config(model="paper")))
    assert np.abs(A[3:6, 9:12] - B[3:6, 9:12]).max() > 0.1
    assert E.MEAS_DIMS == (3, 9, 3, 3)


# ----------------------------------------------------------------------------- gimbal lock
@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-13, 3 * math.pi / 2])
def test_gimbal_lock_is_guarded(pitch):
    """At pitch +-90 deg L(Theta) is singular: the guard keeps |cos theta| >= COS_MIN, so
    the rates stay under |omega| (1 + 1 / COS_MIN) and the Jacobian finite."""
    xs, fa, ma = _random_state(5, pitch)
    p = _params()
    d = E.derivatives(xs, fa, ma, p)
    A = E.error_jacobian(xs, p)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(A))
    w = np.linalg.norm(xs[9:12])
    assert np.all(np.abs(d[3:6]) <= w * (1 + 1 / E.COS_MIN) + 1e-9)
    assert np.all(np.isfinite(E.meas_jacobian(2, xs)))


def _loop_flight(seed=0, q0=0.5, V=20.0, wind=(3.0, -2.0, 0.5), duration=20.0):
    """A vertical loop (pitch rate q0, no roll or yaw): the Euler pitch passes +90 deg at
    pi / (2 q0) s and 270 deg at 3 pi / (2 q0); constant wind, small sensor noise. Exact
    kinematics: v_r = (V, 0, 0), omega = (0, q0, 0), f_A = (g s, 0, -V q0 - g c)."""
    rng = np.random.default_rng(seed)
    g = se3wind.G
    t = np.arange(0.0, duration, 0.01)
    th = q0 * t
    c, s = np.cos(th), np.sin(th)
    w = np.asarray(wind)
    pos = (V / q0) * np.stack([s, 0 * s, c - 1], -1) + t[:, None] * w
    vel = V * np.stack([c, 0 * c, -s], -1) + w
    n = len(t)
    imu = {"t": t, "gyro_x": rng.normal(0, 1e-3, n), "gyro_y": q0 + rng.normal(0, 1e-3, n)}
    imu |= {"gyro_z": rng.normal(0, 1e-3, n), "accel_x": g * s, "accel_y": 0 * s}
    imu["accel_z"] = -V * q0 - g * c
    gi, ai = slice(0, None, 10), slice(0, None, 2)
    rv = rng.normal(0, 0.003, (len(t[ai]), 3))  # attitude noise, rad (rotation vector)
    Rm = Rotation.from_rotvec(rv) * Rotation.from_euler("y", th[ai][:, None])
    x, y, z, qw = Rm.as_quat().T
    f = Flight()
    f.add(Stream("imu", imu))
    gps = {"t": t[gi]} | {f"pos_{a}": pos[gi, i] + rng.normal(0, 0.3, len(t[gi]))
                          for i, a in enumerate("ned")}  # fmt: skip
    gps |= {f"vel_{a}": vel[gi, i] for i, a in enumerate("ned")}
    f.add(Stream("gps", gps))
    f.add(Stream("attitude", {"t": t[ai], "qw": qw, "qx": x, "qy": y, "qz": z}))
    na = len(t[ai])
    f.add(Stream("airspeed", {"t": t[ai], "airspeed": V + rng.normal(0, 0.05, na)}))
    f.add(Stream("air_angles", {"t": t[ai], "alpha": rng.normal(0, 0.002, na),
                                "beta": rng.normal(0, 0.002, na)}))  # fmt: skip
    return f, t, th, w


#: the loop's sensors as R (the filter told the truth about them)
LOOP = dict(model="paper", gps_pos_std=(0.3, 0.3, 0.3), attitude_std=0.003, vr_std=0.06,
            gyro_std=0.002, q_omega=0.1)  # fmt: skip


def test_vertical_loop_through_gimbal_lock():
    """Pitch passes +90 and +270 deg (cos theta = 0 twice): no crash, nothing non-finite, and
    the estimate stays good. Bound: the wind triangle's noise from these sensors is
    sqrt(0.06^2 + (20 x 0.003)^2 + (20 x 0.002)^2) ~ 0.09 m/s per axis; the filter averages
    it over the GPS: 3-D RMSE after 2 s under 0.5 m/s (the wind itself is 3.6 m/s, P(0) = I
    starts it 1 m/s off). The attitude (as a rotation) within 1 deg throughout."""
    f, t, th, w = _loop_flight()
    est = runner.run("fw-ekf-euler", f, None, se3wind.Config(**LOOP))
    cols = [c for c in est.columns if c != "t"]
    assert all(np.all(np.isfinite(est[c])) for c in cols if not c.startswith("nis_"))
    te = est["t"]
    m = te > 2.0
    err = np.stack([est[f"wind_{c}"][m] - w[i] for i, c in enumerate("ned")], -1)
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.5
    Rt = Rotation.from_euler("y", np.interp(te[m], t, th)[:, None])
    Re = Rotation.from_euler("ZYX", np.stack([est["yaw"][m], est["pitch"][m], est["roll"][m]], -1))
    ang = np.degrees((Re * Rt.inv()).magnitude())
    assert ang.max() < 1.0, ang.max()
    # the loop did cross the poles: the canonical pitch reached +-90 deg
    assert np.abs(est["pitch"]).max() > math.radians(89.0)


def test_start_at_the_pole_does_not_crash():
    f, *_ = _loop_flight(duration=6.0)
    est = runner.run(
        "fw-ekf-euler", f, None, se3wind.Config(**LOOP, x0_euler=(0.3, math.pi / 2, -1.0))
    )
    assert np.all(np.isfinite(est["wind_n"]))


# ----------------------------------------------------------------------------- flights
@pytest.fixture(scope="module")
def helix_flight():
    from windcli.sim.scenarios import run

    r = run("fixedwing-helix", seed=5, duration=50)
    return r.to_flight(), r.truth_stream()


def _wind_err(est, tr, t_after):
    t = est["t"]
    m = t > t_after
    return np.stack(
        [est[f"wind_{c}"][m] - np.interp(t[m], tr.t, tr[f"wind_{c}"]) for c in "ned"], -1
    )


def test_registered_fixedwing_runner_contract(helix_flight):
    assert FILTERS["fw-ekf-euler"] == "windcli.filters.fw_ekf_euler"
    assert E.VEHICLE == "fixedwing" and E.NAME == "fw-ekf-euler"
    assert E.NEEDS == se3wind.NEEDS and E.STATES == se3wind.STATES
    f, _ = helix_flight
    out = Flight(meta=f.meta)
    for name, s in f.streams.items():
        if name != "air_angles":
            out.add(s)
    with pytest.raises(runner.FilterError, match="air_angles"):
        runner.run("fw-ekf-euler", out, None)


#: the helix simulator's sensors as R (GPS ~1 m, probe 0.1 m/s, attitude and gyro 0.005) with
#: the gust drive: the explicit twin of model = "realistic", whose defaults may change
GUST = dict(model="paper", gps_pos_std=(1.0, 1.0, 1.0), vr_std=0.1, attitude_std=0.005,
            gyro_std=0.005, q_gust=8.0, q_omega=0.1)  # fmt: skip


def test_helix_realistic_model_tracks_the_turbulence(helix_flight):
    """``model = "realistic"`` and its explicit twin :data:`GUST`, the same Config as fw-iekf
    / fw-ekf. The bound is derived from the useless answer: predicting the mean wind scores
    RMSE = the wind's std exactly, so a tracking filter must be well below it: the 3-D RMSE
    after 10 s under 0.3 x the 3-D std of the truth (0.3 x 5.3 = 1.6 m/s here; the helix's
    sensors give a wind triangle to ~0.2 m/s per axis, the 5 Hz GPS and the 0.3 s gusts limit
    any filter above that). The paper model, which cannot follow gusts, must fail it (the
    test can fail). With R matching the sensors, each 3-component kind's mean NIS within
    0.3-3 x its dimension, and the attitude's (9 entries, only 3 excited) within 0.3-3 x its
    expectation 2 sum(sigma_i^2) / s^2 = 8.0 (the simulator's Euler noise 0.2 / 0.2 / 0.5 deg,
    s = 0.005 per entry)."""
    f, tr = helix_flight
    wstd = math.sqrt(sum(np.var(np.asarray(tr[f"wind_{c}"])[np.asarray(tr.t) > 10]) for c in "ned"))
    res = {}
    cfgs = {"realistic": se3wind.Config(model="realistic"), "gust": se3wind.Config(**GUST),
            "paper": se3wind.Config(model="paper")}  # fmt: skip
    for label, cfg in cfgs.items():
        est = runner.run("fw-ekf-euler", f, None, cfg)
        e = _wind_err(est, tr, 10.0)
        res[label] = (math.sqrt(np.mean(np.sum(e**2, axis=1))), est.attrs["measurements"])
    assert res["realistic"][0] < 0.3 * wstd, (res["realistic"][0], wstd)
    assert res["gust"][0] < 0.3 * wstd, (res["gust"][0], wstd)
    assert res["paper"][0] > 0.7 * wstd, (res["paper"][0], wstd)
    meas = res["gust"][1]
    for kind in ("gps_pos", "airdata", "gyro"):
        m = meas[kind]
        assert m["dim"] == 3 and 0.3 < m["mean_nis"] / m["dim"] < 3.0, (kind, m)
    att = meas["attitude"]
    expect = 2 * np.sum(np.radians([0.2, 0.2, 0.5]) ** 2) / 0.005**2
    assert att["dim"] == 9 and 0.3 < att["mean_nis"] / expect < 3.0, (att, expect)


def test_helix_gust_config_and_alpha_only(helix_flight):
    """q_gust with explicit sensor noise, and a log without the sideslip vane: runs, says so."""
    f, tr = helix_flight
    out = Flight(meta=f.meta)
    for name, s in f.streams.items():
        cols = {k: v for k, v in s.columns.items() if not (name == "air_angles" and k == "beta")}
        out.add(Stream(name, cols, s.units, s.attrs))
    est = runner.run("fw-ekf-euler", out, None, se3wind.Config(**GUST))
    assert any("no sideslip vane" in w for w in est.attrs["warnings"])
    wstd = np.array([np.std(np.asarray(tr[f"wind_{c}"])[np.asarray(tr.t) > 10]) for c in "ned"])
    rm = np.sqrt(np.mean(_wind_err(est, tr, 10.0) ** 2, axis=0))
    assert np.all(rm < 0.8 * wstd), (rm, wstd)


def test_constant_wind_from_the_paper_initial_estimate():
    """Section 5's start (Theta0 = (4 pi/3, 5 pi/4, 7 pi/6) on the non-canonical branch, wind
    36 m/s off) on a noiseless constant-wind helix, paper model: the model is exact, so the
    EKF must converge to the wind (the fw filters' 3 cm/s bound, after 10 s) and the rotation,
    whatever branch its angles end on. Here, without turbulence to mask it, the paper's
    claim shows: fw-iekf converges faster than the Euler EKF (measured 0.04 vs 0.68 m/s at
    0.5 s, 0.001 vs 0.025 at 5 s); checked as at least 2x lower RMS over 0.2-5 s."""
    from windcli.sim import helix

    r = helix.simulate(seed=1, duration=30, wind=(3.0, -2.0, 0.5), noise=False)
    pi = se3wind.PAPER_INITIAL
    cfg = se3wind.Config(model="paper", x0_pos=pi["pos"], x0_euler=pi["euler"], x0_vr=pi["vr"],
                         x0_omega=pi["omega"], x0_wind=pi["wind"])  # fmt: skip
    tr = r.truth_stream()
    est = runner.run("fw-ekf-euler", r.to_flight(), None, cfg)
    # the first row is the initial estimate: its canonical angles give R(Theta0)
    R0 = Rotation.from_euler("ZYX", [est["yaw"][0], est["pitch"][0], est["roll"][0]])
    R0p = Rotation.from_euler("ZYX", pi["euler"][::-1])
    assert (R0 * R0p.inv()).magnitude() < 1e-9
    assert np.all(np.sqrt(np.mean(_wind_err(est, tr, 10.0) ** 2, axis=0)) < 0.03)
    iekf = runner.run("fw-iekf", r.to_flight(), None, cfg)

    def early(e):
        m = (e["t"] > 0.2) & (e["t"] < 5.0)
        x = _wind_err(e, tr, 0.0)[m[e["t"] > 0.0]]
        return math.sqrt(np.mean(np.sum(x**2, axis=1)))

    assert 2.0 * early(iekf) < early(est), (early(iekf), early(est))


def test_campaign_optional_column():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import helix_campaign as hc
    finally:
        sys.path.pop(0)
    assert "fw-ekf-euler" in hc.OPTIONAL and "fw-ekf-euler" not in hc.ALL
    s = hc.summarise(
        hc.campaign(n=1, duration=11.0, workers=1, names=("fw-iekf", "fw-ekf", "fw-ekf-euler"))
    )
    r = s["fw-ekf-euler"]
    assert r["diverged"] == 0 and r["rmse_t"][0] > 25.0  # the paper's start, ~33 m/s off
    assert "IEKF lower than fw-ekf-euler" in hc.format_report(s)
