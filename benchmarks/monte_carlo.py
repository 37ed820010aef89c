"""Monte-Carlo simulation speed: N seeded flights of a scenario in memory, on all cores.

    python benchmarks/monte_carlo.py [--scenario fixedwing-survey] [-n 200] [--duration 150]

Prints the wall time, flights per second and simulated seconds per wall second, and the
ratio against simulating the same flights one by one in this process (the baseline, on a
subset of --baseline-n flights, extrapolated).
"""

from __future__ import annotations

import argparse
import os
import time

from windcli.sim import scenarios


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="fixedwing-survey", choices=list(scenarios.SCENARIOS))
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--baseline-n", type=int, default=10)
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args(argv)
    workers = a.workers or os.cpu_count()

    t0 = time.perf_counter()
    for i in range(a.baseline_n):
        scenarios.run(a.scenario, seed=10_000 + i, duration=a.duration).to_flight()
    base = (time.perf_counter() - t0) / a.baseline_n

    t0 = time.perf_counter()
    runs = scenarios.monte_carlo(a.scenario, a.n, seed0=0, workers=workers, duration=a.duration)
    wall = time.perf_counter() - t0
    assert len(runs) == a.n
    print(f"{a.scenario}: {a.n} flights of {a.duration:g} s on {workers} workers in {wall:.1f} s")
    print(f"  {a.n / wall:.1f} flights/s, {a.n * a.duration / wall:.0f}x real time")
    print(f"  one by one in this process: {base:.3f} s/flight -> {base * a.n:.1f} s for {a.n}")
    print(f"  ratio (serial baseline / parallel): {base * a.n / wall:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
