"""Filter speed: every estimator on 1 hour of simulated 200 Hz log, against plain numpy.

    python benchmarks/filters.py [--hours 1] [--baseline-seconds 120] [--multirotor-only]

Multirotor (paper 001): TEKF, IEKF, EKF (numba kernels) and static, below. Fixed-wing: the
MEKF-Wind and UKFs of paper 000 (``benchmarks/fixedwing_bench.py``) and the SE(3) filters of
paper 002 (``benchmarks/helix_bench.py``), each on its own simulated log, same measures.

The log: a 120 s ``quad-hover`` simulation whose 90 s hover segment (attitude, motors and
battery 10 Hz, GPS 5 Hz, IMU 200 Hz, mag) is tiled end to end to the requested length (the
timing does not depend on the wind). Prints, per filter, the wall time and "x real time"
(log seconds per wall second; numba compilation excluded, it is cached on disk and timed
separately), and for each kernel the ratio against a plain-numpy implementation of the same
propagate/update steps (below, same equations, dense matrices) run in this process on the
first ``--baseline-seconds`` of the log (a quarter of it for the IEKF/EKF), per event; the
two are checked to agree on that slice.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from npquat import qexp as _qexp
from npquat import qmul as _qmul
from npquat import qrot as _qrot

from windcli.calibrate import read_toml
from windcli.filters import common, ekf, iekf, runner, tekf
from windcli.flight import Flight, Stream
from windcli.geometry import skew as _skew
from windcli.models.tilt import TiltMap


def tiled_flight(hours: float, seed: int = 0) -> Flight:
    from windcli.sim.scenarios import run

    r = run("quad-hover", seed=seed, duration=120)
    f = r.to_flight()
    lo, hi = 15.0, 105.0
    span = hi - lo
    reps = int(math.ceil(hours * 3600.0 / span))
    out = Flight(meta=f.meta)
    for name in ("attitude", "motors", "battery", "gps", "imu", "mag"):
        s = f[name]
        m = (s.t >= lo) & (s.t < hi)
        cols = {}
        for k, v in s.columns.items():
            v = v[m]
            if k == "t":
                cols[k] = np.concatenate([v + i * span for i in range(reps)])
            else:
                cols[k] = np.tile(v, reps)
        out.add(Stream(name, cols, s.units, s.attrs))
    return out


# ----------------------------------------------------------------------------- numpy baseline
def _np_unpack(p):
    return (
        p[common.P_MASS],
        p[common.P_G],
        p[common.P_D1 : common.P_D1 + 9].reshape(3, 3),
        p[common.P_D2 : common.P_D2 + 9].reshape(3, 3),
        p[common.P_D0 : common.P_D0 + 3],
        p[common.P_A : common.P_A + 9].reshape(3, 3),
    )


def numpy_kernel(t, kind, index, R, thrust, pos, x0, P0, p):
    """The TEKF loop (position updates only) in plain numpy: the baseline."""
    m, g, D1, D2, d0, A = _np_unpack(p)
    Q = np.diag(np.repeat([p[tekf.P_QPOS] ** 2, p[tekf.P_QVEL] ** 2, p[tekf.P_QWIND] ** 2], 3))
    Rm = np.diag(p[tekf.P_RPOS : tekf.P_RPOS + 3] ** 2)
    H = np.zeros((3, 9))
    H[:, :3] = np.eye(3)
    I9 = np.eye(9)
    e3 = np.array([0.0, 0.0, 1.0])
    x, P = x0.copy(), P0.copy()
    X = np.full((R.shape[0], 9), np.nan)
    cur, tc = -1, t[0]
    for e in range(len(t)):
        dt = t[e] - tc
        if cur >= 0 and dt > 0:
            n = int(math.ceil(dt / p[tekf.P_MAXSTEP]))
            h = dt / n
            Rb = R[cur].reshape(3, 3)
            for _ in range(n):
                vr = Rb.T @ (x[3:6] - x[6:9])
                nv = np.linalg.norm(vr)
                fd = d0 - D1 @ vr - D2 @ (nv * vr)
                Jd = -(D1 + D2 @ (nv * np.eye(3) + (np.outer(vr, vr) / nv if nv > 0 else 0.0)))
                M = Rb @ Jd @ Rb.T / m
                f = np.concatenate([x[3:6], g * e3 + Rb @ (fd - thrust[cur] * e3) / m, A @ x[6:9]])
                F = np.zeros((9, 9))
                F[0:3, 3:6] = np.eye(3)
                F[3:6, 3:6], F[3:6, 6:9], F[6:9, 6:9] = M, -M, A
                F = I9 + F * h
                x = x + f * h
                P = F @ P @ F.T + Q * h
                P = 0.5 * (P + P.T)
        tc = t[e]
        if kind[e] == 0:
            cur = index[e]
            X[cur] = x
        elif kind[e] == 1:
            nu = pos[index[e], 1:4] - H @ x
            S = H @ P @ H.T + Rm
            K = P @ H.T @ np.linalg.inv(S)
            if nu @ np.linalg.solve(S, nu) <= p[tekf.P_GATE_POS]:
                x = x + K @ nu
                IKH = I9 - K @ H
                P = IKH @ P @ IKH.T + K @ Rm @ K.T
                P = 0.5 * (P + P.T)
    return X


def numpy_full_state(t, kind, index, gyro, thrust, pos, acc, mag, x0, P0, p):
    """The iekf / ekf loop (frozen biases: 12 error states) in plain numpy, dense matrices:
    the baseline of the numba kernel of windcli.filters.quadrotor (same equations)."""
    q_ = __import__("windcli.filters.quadrotor", fromlist=["x"])
    m, g, D1, D2, d0, A = _np_unpack(p)
    inv = p[q_.P_MODE] == q_.MODE_INVARIANT
    b = p[q_.P_B : q_.P_B + 3]
    I3, e3 = np.eye(3), np.array([0.0, 0.0, 1.0])
    xs, P = x0.copy(), P0[:12, :12].copy()
    X = np.full((gyro.shape[0], 3), np.nan)
    cur, tc = -1, t[0]
    for e in range(len(t)):
        dt = t[e] - tc
        if cur >= 0 and dt > 0:
            n = int(math.ceil(dt / p[q_.P_MAXSTEP]))
            h = dt / n
            for _ in range(n):
                R = _qrot(xs[6:10])
                vr, d = xs[3:6], xs[10:13]
                w = gyro[cur] - xs[13:16]
                nv = np.linalg.norm(vr)
                fd = d0 - D1 @ vr - D2 @ (nv * vr)
                J = -(D1 + D2 @ (nv * I3 + (np.outer(vr, vr) / nv if nv > 0 else 0.0)))
                u = g * e3 - A @ d
                F = np.zeros((12, 12))
                if inv:
                    Iv = R @ vr
                    F[0:3, 3:6], F[0:3, 6:9], F[0:3, 9:12] = I3, -_skew(Iv), I3
                    F[3:6, 3:6], F[3:6, 6:9], F[3:6, 9:12] = R @ J @ R.T / m, _skew(u), -A
                    S = _skew(Iv)
                    Nw = np.vstack([np.zeros((3, 3)), -S @ R, -R, np.zeros((3, 3))])
                    Nd = np.vstack([np.zeros((3, 3)), -I3, np.zeros((3, 3)), I3])
                else:
                    F[0:3, 3:6], F[0:3, 6:9], F[0:3, 9:12] = R, -R @ _skew(vr), I3
                    F[3:6, 3:6] = -_skew(w) + J / m
                    F[3:6, 6:9], F[3:6, 9:12] = _skew(R.T @ u), -R.T @ A
                    F[6:9, 6:9] = -_skew(w)
                    Nw = np.vstack([np.zeros((3, 3)), -_skew(vr), -I3, np.zeros((3, 3))])
                    Nd = np.vstack([np.zeros((3, 3)), -R.T, np.zeros((3, 3)), I3])
                F[9:12, 9:12] = A
                Q = np.zeros((12, 12))
                Q[0:3, 0:3] = p[q_.P_QPOS] ** 2 * I3
                Q[3:6, 3:6] = p[q_.P_QVEL] ** 2 * I3
                Q += p[q_.P_QGYRO] ** 2 * Nw @ Nw.T
                if p[q_.P_WIND_IN_VR]:
                    Q += p[q_.P_QWIND] ** 2 * Nd @ Nd.T
                else:
                    Q[9:12, 9:12] += p[q_.P_QWIND] ** 2 * I3
                Phi = np.eye(12) + F * h
                xd = R @ vr + d
                vd = np.cross(vr, w) + R.T @ u + (fd - thrust[cur] * e3) / m
                xs[0:3] += xd * h
                xs[3:6] += vd * h
                xs[10:13] += A @ d * h
                qn = _qmul(xs[6:10], _qexp(w * h))
                xs[6:10] = qn / np.linalg.norm(qn)
                P = Phi @ P @ Phi.T + Q * h
                P = 0.5 * (P + P.T)
        tc = t[e]
        k = kind[e]
        if k == 0:
            cur = index[e]
            X[cur] = xs[10:13]
            continue
        R = _qrot(xs[6:10])
        H = np.zeros((3, 12))
        if k == 1:
            y, yh, H[:, 0:3] = pos[index[e], 1:4], xs[0:3], I3
            Rm = np.diag(p[q_.P_RPOS : q_.P_RPOS + 3] ** 2)
            T = I3
        else:
            vr = xs[3:6]
            nv = np.linalg.norm(vr)
            if k == 2:
                y = acc[index[e], 1:4]
                yh = (d0 - D1 @ vr - D2 @ (nv * vr) - thrust[cur] * e3) / m + xs[16:19]
                J = -(D1 + D2 @ (nv * I3 + (np.outer(vr, vr) / nv if nv > 0 else 0.0)))
                H[:, 3:6] = R @ J @ R.T / m if inv else J / m
                r = p[q_.P_RACC : q_.P_RACC + 3]
            else:
                y, yh = mag[index[e], 1:4], R.T @ b
                H[:, 6:9] = _skew(b) if inv else _skew(R.T @ b)
                r = p[q_.P_RMAG : q_.P_RMAG + 3]
            T = R if inv else I3
            Rm = T @ np.diag(r**2) @ T.T
        z = T @ (y - yh)
        S = H @ P @ H.T + Rm
        K = P @ H.T @ np.linalg.inv(S)
        if z @ np.linalg.solve(S, z) <= p[q_.P_GATE + k - 1] or t[e] - t[0] < p[q_.P_GATE_START]:
            xi = K @ z
            xs[0:3] += xi[0:3]
            xs[10:13] += xi[9:12]
            if inv:  # v_r = v_r_hat + R^T dv, R = exp(th) R_hat
                xs[3:6] += R.T @ xi[3:6]
                qn = _qmul(_qexp(xi[6:9]), xs[6:10])
            else:  # additive, R = R_hat exp(th)
                xs[3:6] += xi[3:6]
                qn = _qmul(xs[6:10], _qexp(xi[6:9]))
            xs[6:10] = qn / np.linalg.norm(qn)
            IKH = np.eye(12) - K @ H
            P = IKH @ P @ IKH.T + K @ Rm @ K.T
            P = 0.5 * (P + P.T)
    return X


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--baseline-seconds", type=float, default=120.0)
    ap.add_argument("--multirotor-only", action="store_true", help="skip the fixed-wing filters")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    flight = tiled_flight(a.hours)
    cal = read_toml("calibration/sk8_paper.toml")
    cal.tilt_map = TiltMap("tan_sqrt", [30.0, 5.0])  # any map: timing only
    dur = flight.time_range()[1] - flight.time_range()[0]
    print(
        f"log: {dur:.0f} s, attitude {len(flight['attitude'])} rows, gps {len(flight['gps'])}"
        f" rows (built in {time.perf_counter() - t0:.1f} s)"
    )

    # compile / load the numba cache on a tiny slice first
    t0 = time.perf_counter()
    runner.run("tekf", flight, cal, end=flight["attitude"].t[0] + 2.0)
    print(f"tekf: first call (numba compile or cache load) {time.perf_counter() - t0:.2f} s")

    cfg = tekf.Config()
    t0 = time.perf_counter()
    prep = tekf.prepare(flight, cal, cfg)
    t_prep = time.perf_counter() - t0
    sched = runner.build_schedule(
        prep.inputs["t"], {k: v[:, 0] for k, v in prep.measurements.items()}, tekf.MEASUREMENTS
    )
    prep.x0 = tekf.initial_state(prep, float(sched.t[0]), cfg)
    t0 = time.perf_counter()
    out = runner.execute(tekf, prep, sched)
    t_kernel = time.perf_counter() - t0
    assert out["status"][0] == 0
    t0 = time.perf_counter()
    runner.run("tekf", flight, cal, cfg)
    t_run = time.perf_counter() - t0
    print(
        f"tekf: {len(sched)} events; prepare {t_prep:.3f} s, kernel {t_kernel:.3f} s "
        f"({dur / t_kernel:,.0f}x real time), whole runner.run {t_run:.3f} s "
        f"({dur / t_run:,.0f}x real time)"
    )

    # plain numpy on a slice
    tb = sched.t[0] + a.baseline_seconds
    k = int(np.searchsorted(sched.t, tb, side="right"))
    t0 = time.perf_counter()
    Xn = numpy_kernel(
        sched.t[:k],
        sched.kind[:k],
        sched.index[:k],
        prep.inputs["R"],
        prep.inputs["thrust"],
        prep.measurements["gps_pos"],
        prep.x0,
        prep.P0,
        prep.params,
    )
    t_np = time.perf_counter() - t0
    rows = np.unique(sched.index[:k][sched.kind[:k] == 0])
    diff = np.nanmax(np.abs(Xn[rows] - out["X"][rows]))
    per_np = t_np / k
    per_nb = t_kernel / len(sched)
    print(
        f"numpy baseline: {k} events in {t_np:.3f} s ({a.baseline_seconds / t_np:,.0f}x real "
        f"time); numba kernel is {per_np / per_nb:,.0f}x faster per event; "
        f"max |state difference| {diff:.2e}"
    )

    # IEKF and EKF: gyro + thrust in at the IMU rate (200 Hz), accel updates at the IMU
    # rate, GPS, mag; one compiled kernel (windcli.filters.quadrotor)
    for mod in (iekf, ekf):
        name = mod.NAME
        t0 = time.perf_counter()
        runner.run(name, flight, cal, end=flight["imu"].t[0] + 2.0)
        print(f"{name}: first call (numba compile or cache load) {time.perf_counter() - t0:.2f} s")
        # the default (realistic) preset: 20 error states once extra_states_start has passed
        t0 = time.perf_counter()
        runner.run(name, flight, cal, mod.Config())
        t_real = time.perf_counter() - t0
        print(f"{name} (model realistic, the default): runner.run {t_real:.3f} s "
              f"({dur / t_real:,.0f}x real time)")  # fmt: skip
        # the paper preset (frozen biases, 12 error states): what the numpy baseline runs
        icfg = mod.Config(model="paper")
        t0 = time.perf_counter()
        iprep = mod.prepare(flight, cal, icfg)
        t_prep = time.perf_counter() - t0
        isched = runner.build_schedule(
            iprep.inputs["t"], {k: v[:, 0] for k, v in iprep.measurements.items()},
            mod.MEASUREMENTS,
        )  # fmt: skip
        iprep.x0 = mod.initial_state(iprep, float(isched.t[0]), icfg)
        t0 = time.perf_counter()
        iout = runner.execute(mod, iprep, isched)
        t_kernel = time.perf_counter() - t0
        assert iout["status"][0] == 0
        print(
            f"{name} (model paper): {len(isched)} events ({len(iprep.inputs['t'])} IMU "
            "samples); prepare "
            f"{t_prep:.3f} s, kernel {t_kernel:.3f} s ({dur / t_kernel:,.0f}x real time)"
        )
        tb = isched.t[0] + a.baseline_seconds / 4  # numpy is slow here: a quarter of the slice
        k = int(np.searchsorted(isched.t, tb, side="right"))
        ms = [iprep.measurements[m] for m in mod.MEASUREMENTS]
        t0 = time.perf_counter()
        Wn = numpy_full_state(
            isched.t[:k], isched.kind[:k], isched.index[:k], iprep.inputs["gyro"],
            iprep.inputs["thrust"], *ms, iprep.x0, iprep.P0, iprep.params,
        )  # fmt: skip
        t_np = time.perf_counter() - t0
        rows = np.unique(isched.index[:k][isched.kind[:k] == 0])
        diff = np.nanmax(np.abs(Wn[rows] - iout["X"][rows][:, 9:12]))
        per_np, per_nb = t_np / k, t_kernel / len(isched)
        print(
            f"  numpy baseline ({name}): {k} events in {t_np:.3f} s "
            f"({a.baseline_seconds / 4 / t_np:,.1f}x real time); numba kernel is "
            f"{per_np / per_nb:,.0f}x faster per event; max |wind difference| {diff:.2e} m/s"
        )

    t0 = time.perf_counter()
    runner.run("static", flight, cal)
    t_st = time.perf_counter() - t0
    print(f"static: {t_st:.3f} s ({dur / t_st:,.0f}x real time)")

    if a.multirotor_only:
        return 0
    # the fixed-wing filters (papers 000 and 002), on their own simulated logs
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import fixedwing_bench
    import helix_bench

    for line in fixedwing_bench.bench(a.hours, a.baseline_seconds):
        print(line)
    for line in helix_bench.bench(a.hours, a.baseline_seconds):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
