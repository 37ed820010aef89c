"""``windcli campaign``: the papers' Monte-Carlo campaigns on simulated flights, in one line.

Three campaigns, each a module of :mod:`windcli.campaigns`:

* ``quad-hover`` (:mod:`windcli.campaigns.quad`): paper 001 Tables VI-VIII, the EKF, IEKF
  and TEKF on seeded hovers, each table a thrust and drag model setting (``tables``);
* ``fixedwing-survey`` (:mod:`windcli.campaigns.fixedwing`): paper 000 Table 3, MEKF-Wind,
  v-UKF, va-UKF (and windcli's other fixed-wing filters) on seeded box surveys;
* ``fixedwing-helix`` (:mod:`windcli.campaigns.helix`): paper 002 Fig. 3, fw-iekf and fw-ekf
  from a deliberately bad initial estimate on seeded helices.

Seeds: the filters' settings were tuned on seeds 0-99 (:data:`TUNING_SEEDS`); a campaign
reports on held-out seeds ``1000 .. 1000 + n - 1`` unless told otherwise (``seeds``), and its
printout says which set its seeds belong to (:func:`seed_note`).

It runs on the engine of ``windcli batch`` (:func:`windcli.batch.map_tasks`: serially, a
local process pool, or a Dask cluster): one task per seed, or per few seeds where the
simulator runs several flights in one vectorised loop (quad, helix). Each task returns small
per-run results; the figures do not depend on where or in what order the tasks ran.

Outputs (:func:`run`): the papers' summary tables as text (what the benchmark scripts print),
the summary figures, and the per-run metrics table (one row per run and filter: the seed,
the filter, RMSE per state group, NEES, healthy fraction, diverged), written as
``OUT/SCENARIO.parquet`` and ``OUT/SCENARIO.csv`` beside the text in ``OUT/SCENARIO.txt``.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import WindcliError

#: scenario -> the module that defines its campaign
SCENARIOS = {
    "quad-hover": "windcli.campaigns.quad",
    "fixedwing-survey": "windcli.campaigns.fixedwing",
    "fixedwing-helix": "windcli.campaigns.helix",
}
TUNING_SEEDS = (0, 99)  #: the seeds the filters' settings were tuned on
HELD_OUT = 1000  #: the first seed of the default (held-out) seeds


def definition(scenario: str):
    """The module of ``scenario``'s campaign; a WindcliError naming the choices otherwise."""
    if scenario not in SCENARIOS:
        raise WindcliError(
            f"unknown campaign scenario {scenario!r}; choose from {', '.join(SCENARIOS)}"
        )
    return importlib.import_module(SCENARIOS[scenario])


def parse_seeds(text: str | None, n: int | None, default_n: int) -> list[int]:
    """The seeds of a campaign from ``--seeds A:B`` (seeds A .. B - 1) and ``-n``.

    ``A:`` takes ``n`` seeds from A; no ``text``: the held-out ``1000 .. 1000 + n - 1``.
    ``n`` defaults to ``default_n``; given with ``A:B`` it must be ``B - A``.
    """
    if n is not None and n < 1:
        raise WindcliError(f"-n must be at least 1, not {n}")
    if text is None:
        return list(range(HELD_OUT, HELD_OUT + (n or default_n)))
    a, sep, b = str(text).partition(":")
    try:
        lo = int(a)
        hi = int(b) if b.strip() else lo + (n or default_n)
    except ValueError:
        lo = hi = -1
    if not sep or lo < 0 or hi <= lo:
        raise WindcliError(
            f"--seeds {text!r}: expected A:B, integers with 0 <= A < B (seeds A to B - 1), "
            "or A: (n seeds from A)"
        )
    if n is not None and hi - lo != n:
        raise WindcliError(f"--seeds {text} holds {hi - lo} seeds but -n is {n}: give one of them")
    return list(range(lo, hi))


def seed_note(seeds: Sequence[int]) -> str:
    """Which set the seeds belong to: held out, the tuning set, or overlapping it."""
    lo, hi = min(seeds), max(seeds)
    t0, t1 = TUNING_SEEDS
    tuning = [s for s in seeds if t0 <= s <= t1]
    if not tuning:
        kind = f"held out (the filters were tuned on seeds {t0}-{t1})"
    elif len(tuning) == len(seeds):
        kind = (
            f"the TUNING set (seeds {t0}-{t1}): in-sample figures, report on seeds "
            f"{HELD_OUT} and up"
        )
    else:
        kind = f"partly the tuning set (seeds {t0}-{t1}): in-sample figures"
    span = f"{lo}-{hi}" if len(seeds) == hi - lo + 1 else f"{lo}..{hi} ({len(seeds)})"
    return f"seeds {span}: {kind}"


def seed_batches(seeds: Sequence[int], size: int, workers: int | None) -> list[list[int]]:
    """Consecutive batches of at most ``size`` seeds, and at least one per worker where there
    are enough seeds (a batch is one task; the simulators run a batch in one loop)."""
    workers = workers or os.cpu_count() or 1
    seeds = list(seeds)
    size = max(1, min(size, math.ceil(len(seeds) / workers)))
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def print_progress(done: int, n: int) -> None:
    """``  done/n flights`` on one stderr line, rewritten as the runs finish."""
    import sys

    print(f"\r  {done}/{n} flights", end="\n" if done >= n else "", file=sys.stderr, flush=True)


@dataclass
class Engine:
    """Where the tasks run (:func:`windcli.batch.map_tasks`): ``workers`` processes (default:
    all cores; 1: serially), or a Dask cluster (``scheduler`` address, ``dask="local"``)."""

    workers: int | None = None
    scheduler: str | None = None
    dask: str | None = None
    memory_limit: str = "auto"

    def map(self, job: Callable, items: Sequence, n: int, progress=None) -> list:
        """``job(item)`` for every item (each returns a list of per-run results); all the
        results flattened in the order of the items. ``progress(done, n)`` after each."""
        from windcli.batch import map_tasks

        out: list = [None] * len(items)
        done = 0
        for i, res in map_tasks(
            job, items, self.workers, self.scheduler, self.dask, self.memory_limit
        ):
            out[i] = res
            done += len(res)
            if progress:
                progress(done, n)
        return [r for res in out for r in res]


@dataclass
class Outcome:
    """What a campaign module returns: its summary, the printed tables, the per-run records
    and a short phrase of its settings for the closing line."""

    summary: dict
    text: str
    records: list[dict[str, Any]]
    settings: str


@dataclass
class CampaignResult:
    """A campaign's seeds, summary figures, printed report, per-run records and files."""

    scenario: str
    seeds: list[int]
    summary: dict
    tables: str
    text: str
    records: list[dict[str, Any]]
    files: list[Path] = field(default_factory=list)
    seconds: float = 0.0


def _check_filters(mod, filters) -> tuple[str, ...]:
    if filters is None:
        return tuple(mod.DEFAULT_FILTERS)
    if isinstance(filters, str):
        filters = [f.strip() for f in filters.split(",")]
    filters = tuple(dict.fromkeys(f for f in filters if f))
    bad = [f for f in filters if f not in mod.CHOICES]
    if bad or not filters:
        raise WindcliError(
            f"--filters {','.join(filters) or '(none)'}: {mod.SCENARIO} runs "
            f"{', '.join(mod.CHOICES)}" + (f"; unknown: {', '.join(bad)}" if bad else "")
        )
    return filters


def _check_sensor_errors(mod, sensor_errors):
    """The profile as the workers get it (a TOML path made absolute), checked before any
    work starts: a bad file is one line, not a failure in every task."""
    if sensor_errors is None or sensor_errors in ("ideal", "realistic"):
        return sensor_errors or "ideal"
    from windcli.sim.errors import load_profile

    load_profile(sensor_errors, kind=mod.ERRORS_KIND)
    return str(Path(os.fspath(sensor_errors)).resolve())


def run(
    scenario: str,
    n: int | None = None,
    filters: Sequence[str] | str | None = None,
    sensor_errors: str | None = "ideal",
    seeds: str | Sequence[int] | None = None,
    duration: float | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    dask: str | None = None,
    memory_limit: str = "auto",
    out: str | os.PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    **options,
) -> CampaignResult:
    """Run one campaign (module docstring) and, when ``out`` is given, write its table.

    Parameters
    ----------
    scenario
        ``quad-hover``, ``fixedwing-survey`` or ``fixedwing-helix``.
    n
        Number of runs (default: the campaign's own, 50 / 200 / 20).
    filters
        The filters (a list, or comma-separated); default: the campaign's set.
    sensor_errors
        ``ideal``, ``realistic`` or a TOML profile (:mod:`windcli.sim.errors`).
    seeds
        ``"A:B"`` (seeds A .. B - 1), ``"A:"`` or a list of seeds; default: the held-out
        ``1000 .. 1000 + n - 1``.
    duration
        Flight duration (s); default: the campaign's own.
    workers, scheduler, dask, memory_limit
        Where it runs (:func:`windcli.batch.map_tasks`); default: a process pool on all cores.
    out
        Folder receiving ``SCENARIO.parquet``, ``SCENARIO.csv`` and ``SCENARIO.txt``.
    progress
        Called with (runs done, runs) as tasks finish.
    **options
        The campaign's own settings (e.g. ``tables=["VI"]`` for ``quad-hover``; its
        module's ``OPTIONS``).
    """
    mod = definition(scenario)
    unknown = sorted(set(options) - set(mod.OPTIONS))
    if unknown:
        k = unknown[0]
        where = [name for name in SCENARIOS if k in definition(name).OPTIONS]
        raise WindcliError(
            f"--{k.replace('_', '-')} is not an option of {scenario}"
            + (f" (only of {', '.join(where)})" if where else "")
        )
    if seeds is None or isinstance(seeds, str):
        seed_list = parse_seeds(seeds, n, mod.DEFAULT_N)
    else:
        seed_list = [int(s) for s in seeds]
    if not seed_list or min(seed_list) < 0:
        raise WindcliError("the seeds must be one or more integers >= 0")
    filters = _check_filters(mod, filters)
    errors = _check_sensor_errors(mod, sensor_errors)
    duration = float(duration if duration is not None else mod.DEFAULT_DURATION)
    if not duration > 0:
        raise WindcliError(f"--duration must be > 0 s, not {duration:g}")
    if out is not None:
        from windcli.atomic import check_writable

        check_writable(Path(out) / f"{scenario}.csv")
    engine = Engine(workers, scheduler, dask, memory_limit)
    t0 = time.perf_counter()
    res = mod.execute(seed_list, filters, errors, duration, engine, progress, **options)
    dt = time.perf_counter() - t0
    w = workers or os.cpu_count() or 1
    where = (
        f"Dask {scheduler}" if scheduler else
        f"a Dask LocalCluster of {w} workers" if dask else
        "1 process" if w == 1 else f"{w} processes"
    )  # fmt: skip
    closing = (
        f"({scenario}: {len(seed_list)} flights of {duration:g} s, {res.settings}; "
        f"{dt:.0f} s on {where})"
    )
    text = "\n".join([res.text, seed_note(seed_list), closing])
    held = {s: not (TUNING_SEEDS[0] <= s <= TUNING_SEEDS[1]) for s in seed_list}
    records = [
        {"scenario": scenario, "seed": r["seed"], "held_out": held[r["seed"]], **r}
        for r in res.records
    ]
    result = CampaignResult(scenario, seed_list, res.summary, res.text, text, records, [], dt)
    if out is not None:
        result.files = write_outputs(result, Path(out))
    return result


def write_outputs(result: CampaignResult, out: Path) -> list[Path]:
    """``SCENARIO.parquet`` and ``SCENARIO.csv`` (the per-run records) and ``SCENARIO.txt``
    (the printed report) in ``out``."""
    import pandas as pd

    from windcli.atomic import atomic_write
    from windcli.batch import write_frame

    out.mkdir(parents=True, exist_ok=True)
    paths = write_frame(pd.DataFrame(result.records), out / result.scenario)
    paths.append(atomic_write(out / f"{result.scenario}.txt", result.text + "\n"))
    return paths


def _jsonable(v):
    """Summary figures as JSON can hold them: arrays as lists, tuple keys joined by '/',
    NaN as null."""
    if isinstance(v, dict):
        return {"/".join(map(str, k)) if isinstance(k, tuple) else str(k): _jsonable(x)
                for k, x in v.items()}  # fmt: skip
    if isinstance(v, np.ndarray | list | tuple):
        return [_jsonable(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def result_json(result: CampaignResult) -> str:
    """The campaign as JSON (``--json``): scenario, seeds, seed note, summary, records."""
    return json.dumps(
        _jsonable(
            {
                "scenario": result.scenario,
                "seeds": result.seeds,
                "seed_note": seed_note(result.seeds),
                "summary": result.summary,
                "records": result.records,
                "files": [str(p) for p in result.files],
                "seconds": result.seconds,
            }
        ),
        indent=1,
    )


__all__ = (
    "SCENARIOS", "CampaignResult", "Engine", "Outcome", "definition", "parse_seeds",
    "print_progress", "run", "result_json", "seed_batches", "seed_note", "write_outputs",
)  # fmt: skip
