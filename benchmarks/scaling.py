"""Scaling benchmark: ingest, estimate and compare against the flight length (issue 16).

Usage::

    python benchmarks/scaling.py [--minutes 5,20,60] [--seed 1] [--filter iekf,tekf]
                                 [--reference-lag] [--json]

For each length it simulates (once, cached under ``benchmarks/_data/scaling/``) a seeded
``quad-hover`` flight with the 200 Hz IMU, written as the DataFlash log and the 200 Hz Parquet
truth, then runs the three commands on it as a user would, each in its own process:

- ``windcli ingest LOG``: the log to a flight folder;
- ``windcli estimate FLIGHT --calibration calibration/sk8_paper.toml``: the default multirotor
  filters (iekf, ekf, tekf), or ``--filter``;
- ``windcli compare ESTIMATES --truth TRUTH.parquet``: against the simulator's 200 Hz truth.

Per step it records the wall time of the process, the time of the command itself (after
Python has started and the command's modules (numpy, pyarrow, windcli's library) are
imported: ``work``), and the peak resident memory of that process (``os.wait4``'s rusage, so
each step's own peak, not the largest child so far) and what it held once imported. The
table gives each figure's ratio to the first (shortest) length, with the length ratio beside
it: a step that grows linearly has ``x/linear`` = 1.
Memory is compared above the import floor (``RSS - floor``), which is what the flight adds.

``--reference-lag`` adds the row ``compare-loop``: the same compare with the lag estimated by
the pre-FFT loop kept as the definition in ``tests/test_align.py`` (O(N x lags)): the
before/after of issue 16 in one run. It takes minutes for an hour of flight.

A warm-up run of the three steps on the shortest flight comes first (numba's on-disk cache,
the file cache), and is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "benchmarks" / "_data" / "scaling"
CALIBRATION = ROOT / "calibration" / "sk8_paper.toml"
STEPS = ("ingest", "estimate", "compare", "compare-loop")

# Run in each step's process: time the import and the command apart, write them as JSON.
CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
out, reference, modules, args = sys.argv[1], sys.argv[2] == "1", sys.argv[3], sys.argv[4:]
import importlib
from windcli.cli import main
for m in modules.split(","):  # the command's library, which the CLI imports when called
    importlib.import_module(m)
if reference:
    sys.path.insert(0, REPO + "/tests")
    import windcli.compare.align as align, windcli.compare.core as core
    from test_align import _reference_estimate_lag
    align.estimate_lag = core.estimate_lag = _reference_estimate_lag
t1 = time.perf_counter()
floor = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
code = 0
try:
    main(args, standalone_mode=False)
except SystemExit as e:
    code = e.code if isinstance(e.code, int) else 1
t2 = time.perf_counter()
with open(out, "w") as f:
    json.dump({"import_s": t1 - t0, "work_s": t2 - t1, "floor_kb": floor, "code": code}, f)
sys.exit(code)
"""


def flight(minutes: float, seed: int) -> dict[str, Path]:
    """The simulated flight of ``minutes`` (cached): the DataFlash log and the truth."""
    d = DATA / f"quad_hover_{minutes:g}min_seed{seed}"
    log, truth = d / "quad_hover.bin", d / "quad_hover_truth.parquet"
    if not (log.exists() and truth.exists()):
        print(f"simulating {minutes:g} min of quad-hover (seed {seed}) -> {d}", file=sys.stderr)
        tmp = d.with_name(d.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        code = (
            "import sys; from windcli.sim import scenarios; "
            "r = scenarios.run('quad-hover', int(sys.argv[1]), duration=float(sys.argv[2])); "
            "scenarios.write(r, sys.argv[3])"
        )
        subprocess.run(
            [sys.executable, "-c", code, str(seed), str(60.0 * minutes), str(tmp)],
            check=True,
            cwd=ROOT,
        )
        shutil.rmtree(d, ignore_errors=True)
        tmp.rename(d)
    return {"log": log, "truth": truth}


#: the modules each command imports when called: imported before the clock starts
MODULES = {
    "ingest": "pyarrow.parquet,windcli.ingest,windcli.io",
    "estimate": "pyarrow.parquet,numba,windcli.estimate,windcli.filters",
    "compare": "pyarrow.parquet,windcli.compare.core,windcli.compare.report",
}


def step(args: list[str], work: Path, reference: bool = False) -> dict:
    """Run ``windcli ARGS`` in a fresh process; its wall time, work time and peak RSS."""
    out = work / "child.json"
    out.unlink(missing_ok=True)
    child = CHILD.replace("REPO", repr(str(ROOT)))
    flag = "1" if reference else "0"
    cmd = [sys.executable, "-c", child, str(out), flag, MODULES[args[0]], *args]
    with open(work / "output.txt", "a") as log:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(
            f"windcli {' '.join(args)} exited with {p.returncode}; see {work / 'output.txt'}"
        )
    r = json.loads(out.read_text())
    return {
        "wall_s": wall,
        "work_s": r["work_s"],
        "import_s": r["import_s"],
        "rss_mb": usage.ru_maxrss / 1024.0,  # kB on Linux
        "floor_mb": r["floor_kb"] / 1024.0,
    }


def run_length(
    minutes: float, seed: int, filters: str | None, reference: bool, work: Path
) -> dict[str, dict]:
    """The steps on one flight length, in order; their figures by step name."""
    f = flight(minutes, seed)
    d = work / f"{minutes:g}min"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    fl, est = d / "flights", d / "estimates"
    res = {}
    res["ingest"] = step(["ingest", str(f["log"]), "-o", str(fl)], d)
    est_args = ["estimate", str(fl / "quad_hover"), "--calibration", str(CALIBRATION)]
    est_args += ["-o", str(est)] + (["--filter", filters] if filters else [])
    res["estimate"] = step(est_args, d)
    cmp_args = ["compare", str(est), "--truth", str(f["truth"])]
    res["compare"] = step(cmp_args, d)
    if reference:
        res["compare-loop"] = step(cmp_args, d, reference=True)
    return res


def table(results: dict[float, dict[str, dict]]) -> str:
    """Per step and length: times, memory, and their ratios to the shortest length."""
    lengths = sorted(results)
    base = lengths[0]
    head = (
        f"{'step':<13}{'min':>5}{'wall s':>8}{'work s':>8}{'RSS MB':>8}{'floor':>7}"
        f"{'len x':>7}{'work x':>8}{'/linear':>8}{'RSS-fl x':>9}{'/linear':>8}"
    )
    lines = [head, "-" * len(head)]
    for s in STEPS:
        if s not in results[base]:
            continue
        b = results[base][s]
        for m in lengths:
            r = results[m][s]
            lin = m / base
            wx = r["work_s"] / b["work_s"]
            mx = (r["rss_mb"] - r["floor_mb"]) / max(b["rss_mb"] - b["floor_mb"], 1e-9)
            lines.append(
                f"{s:<13}{m:>5g}{r['wall_s']:>8.2f}{r['work_s']:>8.2f}{r['rss_mb']:>8.0f}"
                f"{r['floor_mb']:>7.0f}{lin:>7.1f}{wx:>8.2f}{wx / lin:>8.2f}{mx:>9.2f}"
                f"{mx / lin:>8.2f}"
            )
    if "compare-loop" in results[base]:
        lines.append("")
        for m in lengths:
            r = results[m]
            speed = r["compare-loop"]["work_s"] / r["compare"]["work_s"]
            lines.append(f"compare {m:g} min: FFT lag {speed:.1f}x faster than the per-lag loop")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", default="5,20,60", help="flight lengths, comma-separated")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--filter", default=None, help="estimate's --filter (default: all)")
    ap.add_argument("--reference-lag", action="store_true", help="also the old lag loop")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--keep", action="store_true", help="keep the outputs (printed)")
    a = ap.parse_args(argv)
    try:
        lengths = sorted({float(x) for x in a.minutes.split(",") if x.strip()})
    except ValueError:
        ap.error(f"--minutes: not a list of numbers: {a.minutes!r}")
    if not lengths or min(lengths) <= 0:
        ap.error("--minutes: give positive lengths")
    work = Path(tempfile.mkdtemp(prefix="windcli_scaling_"))
    try:
        print(f"warm-up on {lengths[0]:g} min (not counted)", file=sys.stderr)
        run_length(lengths[0], a.seed, a.filter, False, work)
        results = {}
        for m in lengths:
            print(f"{m:g} min ...", file=sys.stderr)
            results[m] = run_length(m, a.seed, a.filter, a.reference_lag, work)
    finally:
        if a.keep:
            print(f"outputs kept in {work}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)
    if a.json:
        print(json.dumps({f"{m:g}": r for m, r in results.items()}, indent=1))
    else:
        print(f"quad-hover, 200 Hz IMU and truth, seed {a.seed}, {os.cpu_count()} CPUs")
        print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
