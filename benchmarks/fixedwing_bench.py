"""Fixed-wing filter speed: MEKF-Wind, v-UKF and va-UKF (numba kernels) on an hour of 200 Hz
input, against plain-numpy steps in the same run.

    python benchmarks/fixedwing_bench.py [--hours 1] [--baseline-seconds 60]

The log: a 600 s ``fixedwing-survey`` simulation with a 200 Hz IMU (GPS 5 Hz; mag, baro,
pitot and vanes 50 Hz) tiled end to end to the requested length. At each seam the aircraft
jumps back to the start, so the filters run with the gate off (``gate_probability=0``) and
re-converge within seconds; the timing does not depend on it. Printed per filter: the wall
time of the whole loop (numba compilation excluded: cached on disk, warmed on a short slice
first) and "x real time" (log seconds per wall second); then, on the first
``baseline_seconds`` of IMU samples with no measurement, the kernel's propagation against
the plain-numpy step of the same equations (``step_numpy`` of each module: dense matrices,
numpy/scipy vectorised over the sigma points for the UKFs), with the zero-order hold both
use there; the two final states are checked to agree. The UKFs run with their default
discretisation (``ukf_scheme = "interval"``: the numpy side draws all 37 sigma points when
the kernel does, ``v_ukf.hold_blocks``, and integrates every one of them, where the kernel
integrates 13 and carries the rest as linear deviations) and, rows ``.../sample``, with the
earlier per-sample one (re-drawn at every IMU sample).
"""

from __future__ import annotations

import argparse
import importlib
import math
import time

import numpy as np

from windcli.filters import runner
from windcli.flight import Flight, Stream

#: label -> (module, Config overrides)
FILTERS = {
    # the paper model: the numpy baseline steps its 18 states (the realistic default adds 6)
    "mekf": ("windcli.filters.mekf", {"model": "paper"}),
    "v-ukf": ("windcli.filters.v_ukf", {}),
    "va-ukf": ("windcli.filters.va_ukf", {}),
    "v-ukf/sample": ("windcli.filters.v_ukf", {"ukf_scheme": "sample"}),
    "va-ukf/sample": ("windcli.filters.va_ukf", {"ukf_scheme": "sample"}),
}
STREAMS = ("imu", "gps", "mag", "baro", "airspeed", "air_angles", "attitude")


def tiled_flight(hours: float, seed: int = 0, span: float = 600.0) -> Flight:
    """A ``span`` s 200 Hz fixed-wing survey tiled to ``hours`` (the clock keeps running)."""
    from windcli.sim.scenarios import run

    f = run("fixedwing-survey", seed=seed, duration=span, imu_hz=200.0).to_flight()
    reps = max(1, int(math.ceil(hours * 3600.0 / span)))
    out = Flight(meta=f.meta)
    for name in STREAMS:
        if name not in f:
            continue
        s = f[name]
        m = s.t < span
        cols = {}
        for k, v in s.columns.items():
            v = np.asarray(v)[m]
            cols[k] = np.concatenate([v + i * span for i in range(reps)]) if k == "t" else (
                np.tile(v, reps)
            )  # fmt: skip
        out.add(Stream(name, cols, s.units, s.attrs))
    return out


def _prepared(mod, flight, **cfg):
    config = mod.Config(**{"gate_probability": 0.0, **cfg})
    prep = mod.prepare(flight, None, config)
    return prep, config


def time_kernel(mod, flight, end=None, **cfg):
    """Wall time (s) of the whole loop and the log seconds covered."""
    prep, _ = _prepared(mod, flight, **cfg)
    mt = {k: v[:, 0] for k, v in prep.measurements.items()}
    sched = runner.build_schedule(prep.inputs["t"], mt, mod.MEASUREMENTS, None, end)
    t0 = time.perf_counter()
    out = runner.execute(mod, prep, sched)
    wall = time.perf_counter() - t0
    if out["status"][0] != 0:
        raise RuntimeError(f"{mod.NAME} diverged at t = {out['status'][2]:.1f} s")
    return wall, float(sched.t[-1] - sched.t[0])


def _euler_of(mod, x):
    """(Euler angles, the paper's other 15 states) of a numpy-step state."""
    if mod.NAME == "mekf":
        from windcli.geometry import quat_to_euler

        return np.array(quat_to_euler(x[0:4]), dtype=np.float64), x[4:19]
    return x[0:3], x[3:18]


def baseline(mod, flight, seconds, **cfg):
    """(kernel s per step, numpy s per step, max abs difference of the final state) over the
    first ``seconds`` of IMU samples, propagation only."""
    prep, _ = _prepared(mod, flight, interpolate_inputs=False, **cfg)
    tin = prep.inputs["t"]
    n = int(np.searchsorted(tin, tin[0] + seconds))
    sched = runner.build_schedule(tin[:n], {}, mod.MEASUREMENTS)
    prep.measurements = {}
    sub = runner.Prepared(
        {k: v[:n] for k, v in prep.inputs.items()}, {}, prep.x0, prep.P0, prep.params, prep.info
    )
    t0 = time.perf_counter()
    out = runner.execute(mod, sub, sched)
    k_wall = time.perf_counter() - t0
    g, a = prep.inputs["gyro"], prep.inputs["accel"]
    x, P = prep.x0.copy(), prep.P0.copy()
    dts = np.diff(tin[:n])
    blocks = None
    if mod.NAME != "mekf":  # the samples each draw of the sigma points is held over
        from windcli.filters.v_ukf import hold_blocks

        blocks = hold_blocks(dts, prep.params)
    t0 = time.perf_counter()
    if blocks is None:
        for i in range(n - 1):
            x, P = mod.step_numpy(x, P, g[i], a[i], prep.params, dts[i], wind_on=False)
    else:
        for i, j in blocks:
            x, P = mod.step_numpy(x, P, g[i:j], a[i:j], prep.params, dts[i:j], wind_on=False)
    n_wall = time.perf_counter() - t0
    e_np, r_np = _euler_of(mod, x)
    xk = out["X"][n - 1]  # the paper's 18 states compared (mekf outputs more columns after)
    diff = max(
        float(np.max(np.abs(np.angle(np.exp(1j * (xk[0:3] - e_np)))))),
        float(np.max(np.abs(xk[3:18] - r_np))),
    )
    sk = out["std"][n - 1]
    std_np = np.sqrt(np.diag(P))
    if mod.NAME != "mekf":  # the MEKF's Euler std is mapped from eps_q: compare the rest
        diff = max(diff, float(np.max(np.abs(sk[:18] - std_np[:18]))))
    else:
        diff = max(diff, float(np.max(np.abs(sk[3:18] - std_np[3:18]))))
    return k_wall / (n - 1), n_wall / (n - 1), diff


def bench(hours: float = 1.0, baseline_seconds: float = 60.0) -> list[str]:
    """Time the three kernels on ``hours`` of 200 Hz input; the lines to print."""
    t0 = time.perf_counter()
    flight = tiled_flight(hours)
    lines = [
        f"fixed-wing filters on {hours:g} h of 200 Hz IMU input "
        f"({len(flight['imu'].t)} IMU samples; built in {time.perf_counter() - t0:.0f} s)"
    ]
    for name, (path, cfg) in FILTERS.items():
        mod = importlib.import_module(path)
        time_kernel(mod, flight, end=float(flight["imu"].t[0]) + 5.0, **cfg)  # compile / cache
        wall, span = time_kernel(mod, flight, **cfg)
        k_step, n_step, diff = baseline(mod, flight, baseline_seconds, **cfg)
        ok = "agree" if diff < 1e-6 else f"DISAGREE by {diff:.2e}"
        lines.append(
            f"  {name:13} {wall:7.2f} s  {span / wall:8.0f} x real time; propagation "
            f"{k_step * 1e6:7.2f} us/step vs numpy {n_step * 1e6:8.1f} us/step: "
            f"{n_step / k_step:6.0f} x ({baseline_seconds:g} s slice, {ok}, max diff {diff:.1e})"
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
