"""Filter speed: TEKF and IEKF (numba kernels) and static on a 1-hour simulated hover log.

    python benchmarks/filters.py [--hours 1] [--baseline-seconds 120]

The log: a 120 s ``quad-hover`` simulation whose 90 s hover segment (attitude, motors and
battery 10 Hz, GPS 5 Hz, IMU 200 Hz, mag) is tiled end to end to the requested length (the
timing does not depend on the wind). Prints, per filter, the wall time and "x real time"
(log seconds per wall second; numba compilation excluded, it is cached on disk and timed
separately), and for the TEKF the ratio against a plain-numpy implementation of the same
propagate/update step (below, same equations) run in this process on the first
``--baseline-seconds`` of the log, extrapolated per event; the two are checked to agree on
that slice.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from windcli.calibrate import read_toml
from windcli.filters import common, iekf, runner, tekf
from windcli.flight import Flight, Stream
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--baseline-seconds", type=float, default=120.0)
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

    # IEKF: gyro + thrust in at the IMU rate (200 Hz), accel updates at the IMU rate, GPS, mag
    t0 = time.perf_counter()
    runner.run("iekf", flight, cal, end=flight["imu"].t[0] + 2.0)
    print(f"iekf: first call (numba compile or cache load) {time.perf_counter() - t0:.2f} s")
    icfg = iekf.Config()
    t0 = time.perf_counter()
    iprep = iekf.prepare(flight, cal, icfg)
    t_prep = time.perf_counter() - t0
    isched = runner.build_schedule(
        iprep.inputs["t"], {k: v[:, 0] for k, v in iprep.measurements.items()}, iekf.MEASUREMENTS
    )
    iprep.x0 = iekf.initial_state(iprep, float(isched.t[0]), icfg)
    t0 = time.perf_counter()
    iout = runner.execute(iekf, iprep, isched)
    t_kernel = time.perf_counter() - t0
    assert iout["status"][0] == 0
    print(
        f"iekf: {len(isched)} events ({len(iprep.inputs['t'])} IMU samples); prepare "
        f"{t_prep:.3f} s, kernel {t_kernel:.3f} s ({dur / t_kernel:,.0f}x real time)"
    )

    t0 = time.perf_counter()
    runner.run("static", flight, cal)
    t_st = time.perf_counter() - t0
    print(f"static: {t_st:.3f} s ({dur / t_st:,.0f}x real time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
