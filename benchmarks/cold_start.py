"""First-run benchmark: ``windcli demo`` with an empty numba cache against the same demo warm
(issue 18: the cold demo <= 30 s on the 2-core machine).

Usage::

    python benchmarks/cold_start.py [--runs 3] [--all-filters] [--samples sample_logs]

Each run starts ``windcli demo`` in a fresh process with ``NUMBA_CACHE_DIR`` pointing at a new,
empty folder (so every kernel the demo needs compiles, whatever the checkout's or the user's
cache holds), then runs it again on that folder (every kernel loads from the cache). It prints
both wall times per run, their medians and the cold / warm ratio, with the CPU time of each
(``RUSAGE_CHILDREN``: the demo runs the survey in a second process, so CPU > wall when both
cores work). The box's speed changes with the host; compare figures of the same run only.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def demo_once(
    cache: Path, out: Path, all_filters: bool, samples: str | None
) -> tuple[float, float]:
    """Wall and CPU seconds of one ``windcli demo`` process using the numba cache ``cache``."""
    cmd = [sys.executable, "-c", "from windcli.cli import main; main()", "demo", "-o", str(out)]
    cmd += ["--force"] + (["--all-filters"] if all_filters else [])
    cmd += ["--samples", samples] if samples else []
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "WINDCLI_PROGRESS": "0"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        sys.exit(f"windcli demo failed (exit {r.returncode}):\n{r.stderr[-2000:]}")
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return wall, cpu


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="cold + warm pairs (default 3)")
    ap.add_argument("--all-filters", action="store_true", help="the demo with every filter")
    ap.add_argument("--samples", help="sample logs folder (default: the demo's own choice)")
    a = ap.parse_args(argv)
    cold, warm = [], []
    print(f"windcli demo{' --all-filters' if a.all_filters else ''}, {os.cpu_count()} cores")
    print("run   cold s  (CPU s)   warm s  (CPU s)")
    for i in range(a.runs):
        with tempfile.TemporaryDirectory(prefix="windcli-cold-") as tmp:
            cache, out = Path(tmp) / "numba", Path(tmp) / "out"
            cache.mkdir()
            c = demo_once(cache, out, a.all_filters, a.samples)
            w = demo_once(cache, out, a.all_filters, a.samples)
        cold.append(c[0])
        warm.append(w[0])
        print(f"{i + 1:3d}  {c[0]:7.1f}  ({c[1]:5.1f})  {w[0]:7.1f}  ({w[1]:5.1f})", flush=True)
    mc, mw = statistics.median(cold), statistics.median(warm)
    print(f"median: cold {mc:.1f} s, warm {mw:.1f} s, cold / warm {mc / mw:.1f}x")
    if not a.all_filters:
        print(f"cold demo <= 30 s: {'ok' if mc <= 30.0 else 'NOT MET'} (median of {a.runs})")


if __name__ == "__main__":
    main()
