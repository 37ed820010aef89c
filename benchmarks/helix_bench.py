"""Filter speed of ``fw-iekf`` / ``fw-ekf`` (paper 002) on an hour of 200 Hz fixed-wing log.

    python benchmarks/helix_bench.py [--hours 1] [--baseline-seconds 60]

The log: a 60 s ``fixedwing-helix`` simulation at 200 Hz (IMU 200 Hz, attitude and probe 50 Hz,
GPS 5 Hz) whose 5-55 s part is tiled end to end to the requested length, each tile shifted to
start where the previous one ended (the timing does not depend on the wind). Per filter:
``prepare`` and kernel wall time and "x real time" (log seconds per wall second, numba
compilation excluded: it is cached on disk and timed separately), and the ratio per event
against a plain-numpy implementation of the same propagate / update steps (dense 15 x 15
matrices, the gust drive and the per-axis noise of the default realistic model included,
below) run in this process on the first ``baseline_seconds`` of the log; the two are checked
to agree there (the benchmark fails otherwise).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from npquat import conj as _conj
from npquat import qexp as _qexp
from npquat import qlog as _qlog
from npquat import qmul as _qmul
from npquat import qrot as _qrot

from windcli.filters import fw_ekf, fw_iekf, runner, se3wind
from windcli.filters.common import gps_ned
from windcli.flight import Flight, Stream
from windcli.geometry import skew as _skew


def tiled_flight(hours: float, seed: int = 0) -> Flight:
    """``hours`` of 200 Hz helix log tiled from one 60 s simulation (module docstring)."""
    from windcli.sim.scenarios import run

    f = run("fixedwing-helix", seed=seed, duration=60.0, imu_hz=200.0).to_flight()
    lo, hi = 5.0, 55.0
    span = hi - lo
    reps = int(math.ceil(hours * 3600.0 / span))
    tg, pos = gps_ned(f)
    m = (tg >= lo) & (tg < hi)
    step = pos[m][-1] - pos[m][0] + (pos[m][-1] - pos[m][-2])  # one tile's displacement
    out = Flight(meta=f.meta)
    for name in ("imu", "gps", "attitude", "airspeed", "air_angles"):
        s = f[name]
        m = (s.t >= lo) & (s.t < hi)
        cols = {}
        for k, v in s.columns.items():
            v = np.asarray(v)[m]
            cols[k] = np.concatenate([v + i * span for i in range(reps)]) if k == "t" else (
                np.tile(v, reps)
            )  # fmt: skip
        if name == "gps":
            p = pos[(tg >= lo) & (tg < hi)]
            tiles = np.concatenate([p + i * step for i in range(reps)])
            for j, c in enumerate("ned"):
                cols[f"pos_{c}"] = tiles[:, j]
        out.add(Stream(name, cols, s.units, s.attrs))
    return out


# ----------------------------------------------------------------------------- numpy baseline


def numpy_kernel(t, kind, index, f_a, m_a, gps, att, air, gyro, x0, P0, p):
    """The se3wind loop in plain numpy with dense matrices (same equations); (n_in, 15) rows
    of position, roll/pitch/yaw placeholders (NaN), v_r, omega, wind."""
    inv = p[se3wind.P_MODE] == se3wind.MODE_INVARIANT
    J = p[se3wind.P_INERTIA : se3wind.P_INERTIA + 9].reshape(3, 3)
    Ji = p[se3wind.P_IINV : se3wind.P_IINV + 9].reshape(3, 3)
    g = p[se3wind.P_G]
    ge = np.array([0.0, 0.0, g])
    I3 = np.eye(3)
    Q = np.diag(np.repeat(p[se3wind.P_QPOS : se3wind.P_QPOS + 5] ** 2, 3))
    # the attitude's and the probe's noise per body axis: C diag C^T, C = R_hat in the
    # invariant (NED) innovations, I in the conventional (body) ones
    r_att = np.diag(p[list(se3wind.P_RATT_AXES)] ** 2)
    r_vr = np.diag(p[list(se3wind.P_RVR_AXES)] ** 2)
    Rk = [
        np.diag(p[se3wind.P_RPOS : se3wind.P_RPOS + 3] ** 2),
        r_att,
        r_vr,
        p[se3wind.P_ROM] ** 2 * I3,
    ]
    qg = p[se3wind.P_GUST] ** 2  # the gust drive: n_w on the wind, -R^T n_w on v_r
    srcs = (gps, att, air, gyro)
    xs, P = x0.copy(), P0.copy()
    X = np.full((f_a.shape[0], 15), np.nan)
    cur, tc = -1, t[0]
    for e in range(len(t)):
        dt = t[e] - tc
        if cur >= 0 and dt > 0:
            n = int(math.ceil(dt / p[se3wind.P_MAXSTEP]))
            h = dt / n
            for _ in range(n):
                R = _qrot(xs[3:7])
                v, w = xs[7:10].copy(), xs[10:13].copy()  # views would move with xs
                M = Ji @ (_skew(J @ w) - _skew(w) @ J)
                F = np.zeros((15, 15))
                F[0:3, 12:15] = I3
                if inv:
                    Iv = R @ v
                    F[0:3, 3:6], F[0:3, 6:9], F[3:6, 9:12] = -_skew(Iv), I3, I3
                    F[6:9, 3:6], F[6:9, 9:12] = _skew(ge), _skew(Iv)
                    F[9:12, 9:12] = R @ (_skew(w) + M) @ R.T
                else:
                    F[0:3, 3:6], F[0:3, 6:9] = -R @ _skew(v), R
                    F[3:6, 3:6], F[3:6, 9:12] = -_skew(w), I3
                    F[6:9, 3:6], F[6:9, 6:9], F[6:9, 9:12] = _skew(R.T @ ge), -_skew(w), _skew(v)
                    F[9:12, 9:12] = M
                Phi = np.eye(15) + F * h
                xd = R @ v + xs[13:16]
                vd = np.cross(v, w) + f_a[cur] + R.T @ ge
                wd = Ji @ np.cross(J @ w, w) + m_a[cur]
                xs[0:3] += xd * h
                xs[7:10] += vd * h
                xs[10:13] += wd * h
                qn = _qmul(xs[3:7], _qexp(w * h))
                xs[3:7] = qn / np.linalg.norm(qn)
                P = Phi @ P @ Phi.T + Q * h
                if qg:
                    G = np.zeros((15, 3))  # dv (NED -I invariant, body -R^T), dV (I)
                    G[6:9] = -I3 if inv else -R.T
                    G[12:15] = I3
                    P += qg * h * (G @ G.T)
                P = 0.5 * (P + P.T)
        tc = t[e]
        k = kind[e]
        if k == 0:
            cur = index[e]
            X[cur, 0:3], X[cur, 6:15] = xs[0:3], xs[7:16]
            continue
        y = srcs[k - 1][index[e], 1:]
        R = _qrot(xs[3:7])
        if k == 1:
            z = y - xs[0:3]
        elif k == 2:
            z = _qlog(_qmul(y, _conj(xs[3:7])) if inv else _qmul(_conj(xs[3:7]), y))
        else:
            d = y - xs[7:10] if k == 3 else y - xs[10:13]
            z = R @ d if inv else d
        H = np.zeros((3, 15))
        H[:, 3 * (k - 1) : 3 * k] = I3
        Rm = Rk[k - 1]
        if k in (2, 3) and inv:
            Rm = R @ Rm @ R.T
        S = H @ P @ H.T + Rm
        K = P @ H.T @ np.linalg.inv(S)
        if z @ np.linalg.solve(S, z) <= p[se3wind.P_GATE + k - 1]:
            xi = K @ z
            xs[0:3] += xi[0:3]
            xs[13:16] += xi[12:15]
            if inv:
                xs[7:10] += R.T @ xi[6:9]
                xs[10:13] += R.T @ xi[9:12]
                qn = _qmul(_qexp(xi[3:6]), xs[3:7])
            else:
                xs[7:10] += xi[6:9]
                xs[10:13] += xi[9:12]
                qn = _qmul(xs[3:7], _qexp(xi[3:6]))
            xs[3:7] = qn / np.linalg.norm(qn)
            IKH = np.eye(15) - K @ H
            P = IKH @ P @ IKH.T + K @ Rm @ K.T
            P = 0.5 * (P + P.T)
    return X


def bench(hours: float = 1.0, baseline_seconds: float = 60.0) -> list[str]:
    """Time both filters on ``hours`` of 200 Hz log; the report lines (module docstring)."""
    lines = []
    t0 = time.perf_counter()
    flight = tiled_flight(hours)
    dur = flight.time_range()[1] - flight.time_range()[0]
    lines.append(
        f"fw log: {dur:.0f} s, imu {len(flight['imu'])} rows (200 Hz), attitude "
        f"{len(flight['attitude'])}, probe {len(flight['air_angles'])}, gps {len(flight['gps'])}"
        f" (built in {time.perf_counter() - t0:.1f} s)"
    )
    for mod in (fw_iekf, fw_ekf):
        name = mod.NAME
        t0 = time.perf_counter()
        runner.run(name, flight, None, end=flight["imu"].t[0] + 2.0)
        lines.append(f"{name}: first call (numba compile or cache load) "
                     f"{time.perf_counter() - t0:.2f} s")  # fmt: skip
        cfg = mod.Config()
        t0 = time.perf_counter()
        prep = mod.prepare(flight, None, cfg)
        t_prep = time.perf_counter() - t0
        sched = runner.build_schedule(
            prep.inputs["t"], {k: v[:, 0] for k, v in prep.measurements.items()},
            mod.MEASUREMENTS,
        )  # fmt: skip
        prep.x0 = mod.initial_state(prep, float(sched.t[0]), cfg)
        t0 = time.perf_counter()
        out = runner.execute(mod, prep, sched)
        t_kernel = time.perf_counter() - t0
        if out["status"][0] != 0:
            raise RuntimeError(f"{name} diverged at {out['status'][2]:.2f} s in the benchmark")
        lines.append(
            f"{name}: {len(sched)} events ({len(prep.inputs['t'])} input samples); prepare "
            f"{t_prep:.3f} s, kernel {t_kernel:.3f} s ({dur / t_kernel:,.0f}x real time), "
            f"{t_kernel / len(sched) * 1e9:.0f} ns per event"
        )
        tb = sched.t[0] + baseline_seconds
        k = int(np.searchsorted(sched.t, tb, side="right"))
        ms = [prep.measurements[m] for m in mod.MEASUREMENTS]
        t0 = time.perf_counter()
        Xn = numpy_kernel(
            sched.t[:k], sched.kind[:k], sched.index[:k], prep.inputs["f_a"],
            prep.inputs["m_a"], *ms, prep.x0, prep.P0, prep.params,
        )  # fmt: skip
        t_np = time.perf_counter() - t0
        rows = np.unique(sched.index[:k][sched.kind[:k] == 0])
        cols = np.r_[0:3, 6:15]
        diff = np.nanmax(np.abs(Xn[rows][:, cols] - out["X"][rows][:, cols]))
        wdiff = np.nanmax(np.abs(Xn[rows][:, 12:15] - out["X"][rows][:, 12:15]))
        if not diff < 1e-6:  # the two implement the same equations: a real disagreement
            raise RuntimeError(f"{name}: the numpy baseline and the kernel differ by {diff:.2e}")
        per_np, per_nb = t_np / k, t_kernel / len(sched)
        lines.append(
            f"  numpy baseline ({name}): {k} events in {t_np:.2f} s "
            f"({baseline_seconds / t_np:,.1f}x real time); numba kernel {per_np / per_nb:,.0f}x "
            f"faster per event; max |state difference| {diff:.1e}, wind {wdiff:.1e} m/s"
        )
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--baseline-seconds", type=float, default=60.0)
    a = ap.parse_args(argv)
    for line in bench(a.hours, a.baseline_seconds):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
