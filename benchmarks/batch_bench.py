"""``windcli batch`` on many simulated flights: 1 worker, a local pool, a Dask LocalCluster.

    python benchmarks/batch_bench.py [-n 40] [--duration 60] [--workers 2] [--no-dask]

Simulates ``n`` seeded ``quad-hover`` flights with their truth (seeds 1000.., held out;
cached under ``benchmarks/_data/batch/``), writes a manifest running ``tekf`` and ``iekf``
with the sample calibration and comparing each with its truth, then times ``batch`` three
ways in this one run: serially (the baseline), on a process pool of ``--workers``, and on a
``distributed.LocalCluster`` of as many single-threaded workers. It prints the wall times,
the speed-up of each against the serial run, and checks that the three give the same figures.
Every run is ``force``d (nothing resumed); the numba kernels are compiled (and cached) by a
warm-up flight first, so the times are the batch's own.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "benchmarks" / "_data" / "batch"


def make_flights(n: int, duration: float) -> Path:
    """``n`` simulated hovers (log + truth) in the cache folder, made once."""
    from windcli.sim import scenarios

    d = DATA / f"quad_{n}x{duration:g}s"
    if (d / "done").exists():
        return d
    d.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        r = scenarios.run("quad-hover", seed=1000 + k, duration=duration)
        scenarios.write(r, d, f"hover_{1000 + k}", truth_hz=10.0)
    (d / "done").write_text("")
    return d


def manifest(flights: Path, n: int, out: Path) -> Path:
    cal = ROOT / "calibration" / "sk8_paper.toml"
    lines = [f'[defaults]\ncalibration = "{cal}"\nfilters = ["tekf", "iekf"]\n']
    for k in range(n):
        s = 1000 + k
        lines.append(
            f'[[flight]]\nlog = "{flights}/hover_{s}.bin"\n'
            f'truth = "{flights}/hover_{s}_truth.parquet"\n'
        )
    p = out / "flights.toml"
    p.write_text("\n".join(lines))
    return p


def _figures(res):
    keep = ("flight", "filter", "status", "speed_rmse", "n_rmse", "e_rmse", "healthy_fraction")
    return sorted(tuple(r[k] for k in keep) for r in res.records)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=40)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-dask", action="store_true")
    a = ap.parse_args(argv)
    from windcli.batch import batch

    flights = make_flights(a.n, a.duration)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        m = manifest(flights, a.n, tmp)
        (tmp / "w").mkdir()
        batch(manifest(flights, 1, tmp / "w"), tmp / "warm", workers=1, force=True)  # compile
        runs = [("serial", dict(workers=1)), (f"pool x{a.workers}", dict(workers=a.workers))]
        if not a.no_dask:
            runs.append((f"dask local x{a.workers}", dict(workers=a.workers, dask="local")))
        times, figs = {}, {}
        for label, kw in runs:
            out = tmp / label.replace(" ", "_")
            t0 = time.perf_counter()
            res = batch(m, out, force=True, **kw)
            times[label] = time.perf_counter() - t0
            figs[label] = _figures(res)
            shutil.rmtree(out, ignore_errors=True)
    base = times["serial"]
    print(f"windcli batch, {a.n} simulated {a.duration:g} s hovers (seeds 1000-{999 + a.n}, "
          f"held out), tekf + iekf, compared with their truth")  # fmt: skip
    print(f"{'run':<18} {'wall s':>8} {'speed-up':>9} {'same figures':>13}")
    for label in times:
        same = figs[label] == figs["serial"]
        print(f"{label:<18} {times[label]:8.1f} {base / times[label]:8.2f}x {str(same):>13}")
    return 0 if all(f == figs["serial"] for f in figs.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
