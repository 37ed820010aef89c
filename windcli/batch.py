"""``windcli batch``: ingest -> estimate -> compare over many flights, on local cores or Dask.

A manifest (TOML) lists the flights; a folder runs every recognised log in it with the
defaults::

    [defaults]                      # every key optional; a flight's own keys win
    calibration = "calibration/sk8.toml"
    filters = ["iekf", "tekf"]      # default: every filter that can run on the flight
    config = "noise.toml"           # estimate --config
    skip_transient = 10.0           # s left out of the comparison after each filter's start
    max_rmse = 1.5                  # m/s: a flight above it counts as failed (exit code 1)

    [[flight]]
    log = "flights/2026-05-01_a.bin"        # a log file, a CSV record or a flight folder
    truth = "towers/2026-05-01.csv"         # optional: compared when given
    offset = 0.8                            # s the truth clock runs ahead (compare --offset)
    name = "a"                              # the output folder (default: the log's stem)
    tags = {site = "cabauw", aircraft = "sk8", date = "2026-05-01"}

Paths are relative to the manifest's folder. In a folder (``windcli batch DIR``) every file
:func:`windcli.io.detect` recognises as a flight log is a flight (truth formats are not);
``NAME_truth.parquet`` beside ``NAME.*`` (``windcli simulate``'s) is its truth, and a
``calibration.toml`` in the folder its calibration.

Each flight is one task (:func:`run_flight`): its outputs go to ``OUT/NAME/`` (the estimates
folder ``estimates/`` as ``windcli estimate`` writes it, the comparison ``compare.json``, and
``batch.json``: the inputs' sha256 and the settings with the flight's result), and it returns
small records, one per filter. A flight that fails (a corrupt log, no filter that can run, a
truth that does not overlap) is recorded with its one-line reason and does not stop the
others. A flight whose inputs (sha256) and settings are those of its ``batch.json`` is not
rerun (its stored result is used) unless ``force``.

Where it runs (:func:`map_tasks`, the same code path for all three, results identical to the
serial run): a local process pool of ``workers`` processes (default: all cores), or a Dask
cluster through the ``distributed`` scheduler (``scheduler="tcp://HOST:PORT"``, or
``dask="local"`` to start a ``distributed.LocalCluster`` of ``workers`` single-threaded
processes with ``memory_limit`` each); ``pip install 'windcli[distributed]'``.

The table of all flights' records is written as ``OUT/batch.parquet`` and ``OUT/batch.csv``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import WindcliError

#: truth formats: files of these are truths, not flights, in a scanned folder
TRUTH_FORMATS = ("trisonica", "tower")
#: the columns of the results table, in order (tags follow as ``tag_<key>``)
COLUMNS = (
    "flight", "log", "filter", "status", "reason", "resumed", "rows", "duration_s",
    "mean_wind_speed", "healthy_fraction", "speed_rmse", "n_rmse", "e_rmse", "d_rmse",
    "direction_mae_deg", "lag_s", "lag_correlation", "warnings", "seconds",
)  # fmt: skip
FLIGHT_KEYS = {"log", "truth", "offset", "name", "tags", "calibration", "filters", "config",
               "skip_transient", "max_rmse", "truth_format"}  # fmt: skip
DEFAULT_KEYS = FLIGHT_KEYS - {"log", "truth", "offset", "name", "tags"}


class ManifestError(WindcliError):
    """A manifest (or folder) that cannot be run: one line naming the key, exit code 2."""


@dataclass
class FlightJob:
    """One flight of a batch: what to run on it (paths absolute)."""

    name: str
    log: str
    truth: str | None = None
    offset: float | None = None
    calibration: str | None = None
    filters: list[str] | None = None
    config: str | None = None
    skip_transient: float = 10.0
    truth_format: str = "auto"
    max_rmse: float | None = None
    tags: dict[str, str] = field(default_factory=dict)

    def settings(self) -> dict[str, Any]:
        """What decides the result besides the files' bytes (for the resume key)."""
        d = asdict(self)
        d.pop("tags")
        return d


# ----------------------------------------------------------------------------- inputs
def _path(base: Path, v, key: str, where: str) -> str:
    if not isinstance(v, str) or not v:
        raise ManifestError(f"{where}: {key} must be a path (a string), not {v!r}")
    p = Path(v).expanduser()
    return str(p if p.is_absolute() else (base / p).resolve())


def _job(entry: dict, defaults: dict, base: Path, where: str) -> FlightJob:
    bad = sorted(set(entry) - FLIGHT_KEYS)
    if bad:
        raise ManifestError(
            f"{where}: unknown key {', '.join(bad)}; a flight takes "
            + ", ".join(sorted(FLIGHT_KEYS))
        )
    d = {**defaults, **entry}
    if "log" not in d:
        raise ManifestError(f'{where}: no log (log = "path/to/flight.bin")')
    log = _path(base, d["log"], "log", where)
    kw: dict[str, Any] = {"log": log, "name": d.get("name") or Path(log).stem}
    if not isinstance(kw["name"], str) or "/" in kw["name"] or kw["name"].startswith("."):
        raise ManifestError(f"{where}: name must be a plain folder name, not {kw['name']!r}")
    for key in ("truth", "calibration", "config"):
        if d.get(key) is not None:
            kw[key] = _path(base, d[key], key, where)
    for key in ("offset", "skip_transient", "max_rmse"):
        if d.get(key) is not None:
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ManifestError(f"{where}: {key} must be a finite number (s or m/s), not {v!r}")
            kw[key] = float(v)
    if d.get("filters") is not None:
        f = d["filters"]
        if isinstance(f, str):
            f = [x.strip() for x in f.split(",") if x.strip()]
        if not isinstance(f, list) or not f or not all(isinstance(x, str) for x in f):
            raise ManifestError(f"{where}: filters must be a list of filter names, not {f!r}")
        from windcli.filters import FILTERS

        unknown = [x for x in f if x not in FILTERS]
        if unknown:
            raise ManifestError(
                f"{where}: unknown filter(s) {', '.join(unknown)}; choose from {', '.join(FILTERS)}"
            )
        kw["filters"] = f
    if d.get("truth_format") is not None:
        kw["truth_format"] = str(d["truth_format"])
    tags = d.get("tags", {})
    if not isinstance(tags, dict):
        raise ManifestError(f'{where}: tags must be a table (tags = {{site = "..."}})')
    kw["tags"] = {str(k): str(v) for k, v in tags.items()}
    return FlightJob(**kw)


def read_manifest(path: str | os.PathLike) -> list[FlightJob]:
    """The flights of a manifest TOML (see the module docstring); ManifestError on any
    problem, naming the file, the flight and the key."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as e:
        raise ManifestError(f"{p}: cannot be read ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ManifestError(f"{p}: not a valid TOML manifest ({e})") from None
    bad = sorted(set(data) - {"defaults", "flight"})
    if bad:
        raise ManifestError(
            f"{p}: unknown table {', '.join(bad)}; a manifest has [defaults] and [[flight]]"
        )
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ManifestError(f"{p}: [defaults] must be a table")
    bad = sorted(set(defaults) - DEFAULT_KEYS)
    if bad:
        raise ManifestError(
            f"{p}: [defaults] has no key {', '.join(bad)}; it takes "
            + ", ".join(sorted(DEFAULT_KEYS))
        )
    flights = data.get("flight", [])
    if not isinstance(flights, list) or not flights:
        raise ManifestError(f"{p}: no flight ([[flight]] tables with log = ...)")
    jobs = []
    for i, e in enumerate(flights):
        if not isinstance(e, dict):
            raise ManifestError(f"{p}: flight {i + 1} must be a table ([[flight]])")
        jobs.append(_job(e, defaults, p.parent, f"{p}: flight {i + 1}"))
    _unique(jobs, str(p))
    return jobs


def scan_folder(path: str | os.PathLike) -> list[FlightJob]:
    """Every flight log in a folder (not recursive), with its ``NAME_truth.parquet`` and the
    folder's ``calibration.toml`` where they exist."""
    from windcli import io
    from windcli.errors import LogError

    folder = Path(path)
    cal = folder / "calibration.toml"
    jobs = []
    for f in sorted(folder.iterdir()):
        if not f.is_file() or f.name.startswith(".") or f.suffix in (".parquet", ".toml", ".md"):
            continue
        try:
            fmt = io.detect(f)
        except LogError:
            continue
        if fmt in TRUTH_FORMATS or (fmt == "paparazzi" and f.suffix == ".log"):
            continue  # a truth, or the .log of a .data pair (the .data is the flight)
        truth = folder / f"{f.stem}_truth.parquet"
        jobs.append(FlightJob(
            name=f.stem, log=str(f.resolve()),
            truth=str(truth.resolve()) if truth.exists() else None,
            calibration=str(cal.resolve()) if cal.exists() else None,
        ))  # fmt: skip
    if not jobs:
        raise ManifestError(f"{folder}: no flight log in this folder")
    _unique(jobs, str(folder))
    return jobs


def _unique(jobs: list, where: str) -> None:
    names = [j.name for j in jobs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ManifestError(f'{where}: two flights named {dup[0]}: give each a name = "..."')


# ----------------------------------------------------------------------------- one flight
def _sha(path: str | None) -> str | None:
    """sha256 of a file, or of a folder's files (names and bytes); None for no path."""
    if path is None:
        return None
    p = Path(path)
    h = hashlib.sha256()
    files = sorted(x for x in p.rglob("*") if x.is_file()) if p.is_dir() else [p]
    for f in files:
        h.update(str(f.relative_to(p) if p.is_dir() else f.name).encode())
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def _key(job: FlightJob) -> dict[str, Any]:
    """The inputs' sha256 and the settings: a flight is rerun when any changes."""
    from windcli import __version__

    return {
        "windcli": __version__,
        "settings": job.settings(),
        "sha256": {k: _sha(getattr(job, k)) for k in ("log", "truth", "calibration", "config")},
    }


def _row(job: FlightJob, **kw) -> dict[str, Any]:
    r = {c: None for c in COLUMNS}
    r.update(flight=job.name, log=job.log, resumed=False)
    r.update(kw)
    r.update({f"tag_{k}": v for k, v in job.tags.items()})
    return r


def run_flight(job: FlightJob, out_root: str, force: bool = False) -> list[dict[str, Any]]:
    """One flight: estimate (and compare with its truth) into ``OUT/NAME/``; its records.

    Never raises for a flight's own problem: a failure is one record with ``status =
    "failed"`` and the one-line reason (an unexpected exception says it is internal).
    """
    from windcli.compare import compare
    from windcli.estimate import estimate, read_configs
    from windcli.flight import Flight

    t0 = time.perf_counter()
    folder = Path(out_root) / job.name
    state = folder / "batch.json"
    try:
        key = _key(job)
    except OSError as e:
        return [_row(job, status="failed", reason=f"{e.filename or job.log}: {e.strerror or e}",
                     seconds=time.perf_counter() - t0)]  # fmt: skip
    if state.exists() and not force:
        try:
            old = json.loads(state.read_text())
            if old.get("key") == key:
                return [{**r, "resumed": True} for r in old["records"]]
        except (OSError, ValueError, KeyError, TypeError):
            pass  # damaged: run again
    try:
        configs = read_configs(job.config) if job.config else None
        from windcli.ingest import load

        flight = load(job.log)
        res = estimate(flight, job.calibration, filters=job.filters, configs=configs,
                       out=folder / "estimates", force=True)  # fmt: skip
        comp = None
        if job.truth is not None:
            ests = Flight(meta=flight.meta)
            for s in res.values():
                ests.add(s)
            comp = compare(ests, job.truth, truth_format=job.truth_format, offset=job.offset,
                           skip_transient=job.skip_transient)  # fmt: skip
            from windcli.atomic import atomic_write
            from windcli.compare.report import to_json

            atomic_write(folder / "compare.json", to_json(comp))
    except WindcliError as e:
        return _store(state, key, [_row(job, status="failed", reason=str(e),
                                        seconds=time.perf_counter() - t0)])  # fmt: skip
    except Exception as e:  # a bug: this flight's record says so, the batch goes on
        reason = f"internal error: {type(e).__name__}: {e}"
        return [_row(job, status="failed", reason=reason, seconds=time.perf_counter() - t0)]
    rows = {r.filter: r for r in comp.rows} if comp is not None else {}
    out = []
    for name, est in res.items():
        r = rows.get(name)
        m = r.metrics if r is not None else {}
        speed = np.hypot(est["wind_n"], est["wind_e"])
        health = est.attrs.get("health") or {}
        status = "ok"
        reason = None
        if job.max_rmse is not None and m.get("speed_rmse") is not None:
            if m["speed_rmse"] > job.max_rmse:
                status, reason = (
                    "over",
                    f"speed RMSE {m['speed_rmse']:.3f} > max_rmse {job.max_rmse:g} m/s",
                )
        out.append(_row(
            job, filter=name, status=status, reason=reason, rows=len(est),
            duration_s=float(est.t[-1] - est.t[0]) if len(est) else 0.0,
            mean_wind_speed=float(np.nanmean(speed)) if len(est) else None,
            healthy_fraction=health.get("healthy_fraction"),
            speed_rmse=m.get("speed_rmse"), n_rmse=m.get("n_rmse"), e_rmse=m.get("e_rmse"),
            d_rmse=m.get("d_rmse"), direction_mae_deg=m.get("direction_mae_deg"),
            lag_s=r.lag.lag if r is not None and r.lag else None,
            lag_correlation=r.lag.correlation if r is not None and r.lag else None,
            warnings=len(est.attrs.get("warnings", [])) + (len(r.warnings) if r else 0),
        ))  # fmt: skip
    for line in getattr(res, "skipped", []):
        names, _, why = line.partition(": not run: ")
        for n in names.split(", "):
            out.append(_row(job, filter=n, status="not run", reason=why))
    dt = time.perf_counter() - t0
    for r in out:
        r["seconds"] = dt
    return _store(state, key, _clean(out))


def _clean(rows: list[dict]) -> list[dict]:
    """Records JSON can hold: numpy scalars as Python numbers, NaN as None."""
    out = []
    for r in rows:
        d = {}
        for k, v in r.items():
            if isinstance(v, np.generic):
                v = v.item()
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            d[k] = v
        out.append(d)
    return out


def _store(state: Path, key: dict, records: list[dict]) -> list[dict]:
    """Write ``batch.json`` (the resume key and the result); the records."""
    from windcli.atomic import atomic_write

    records = _clean(records)
    try:
        state.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(state, json.dumps({"key": key, "records": records}, indent=1))
    except OSError:
        pass  # no resume for this one; the result still counts
    return records


def _task(args) -> list[dict]:
    """The picklable unit of work (a process pool and Dask call it)."""
    job, out_root, force = args
    return run_flight(job, out_root, force)


# ----------------------------------------------------------------------------- executors
def map_tasks(
    fn: Callable,
    items: Sequence,
    workers: int | None = None,
    scheduler: str | None = None,
    dask: str | None = None,
    memory_limit: str = "auto",
) -> Iterator[tuple[int, Any]]:
    """``(index, fn(item))`` as each finishes: serially (``workers == 1``), on a local
    process pool, or on a Dask cluster (``scheduler`` address, or ``dask == "local"`` for a
    LocalCluster of ``workers`` single-threaded processes of ``memory_limit`` each). Each
    item is an independent task; ``fn`` must be a module-level function."""
    workers = workers or os.cpu_count() or 1
    if scheduler is not None or dask is not None:
        if dask not in (None, "local"):
            raise WindcliError(f"--dask takes 'local', not {dask!r}")
        try:
            from distributed import Client, LocalCluster, as_completed
        except ImportError:
            raise WindcliError(
                "Dask is not installed: pip install 'windcli[distributed]'"
            ) from None
        cluster = None
        if scheduler is None:
            import dask

            # forked workers inherit the imported modules and the loaded kernels, as the
            # process pool's do; spawned ones (Dask's default) import windcli and load every
            # kernel anew, seconds per worker
            method = "fork" if sys.platform.startswith("linux") else "spawn"  # macOS: spawn
            with dask.config.set({"distributed.worker.multiprocessing-method": method}):
                cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    memory_limit=memory_limit, dashboard_address=None,
                )  # fmt: skip
        try:
            client = Client(scheduler or cluster, timeout="30s")
        except OSError as e:
            if cluster is not None:
                cluster.close()
            raise WindcliError(f"cannot reach the Dask scheduler {scheduler}: {e}") from None
        try:
            futures = {client.submit(fn, it, pure=False): i for i, it in enumerate(items)}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    if workers == 1 or len(items) <= 1:
        for i, it in enumerate(items):
            yield i, fn(it)
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=min(workers, len(items))) as pool:
        futures = {pool.submit(fn, it): i for i, it in enumerate(items)}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()


# ----------------------------------------------------------------------------- the batch
@dataclass
class BatchResult:
    """The records of every flight (in the manifest's order) and where they were written."""

    records: list[dict[str, Any]]
    out: Path
    files: list[Path] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Flights that failed or exceeded max_rmse (one record each at least)."""
        return [r for r in self.records if r["status"] in ("failed", "over")]

    def summary(self) -> str:
        """Per filter: flights, median / p90 speed RMSE, failures; then the failed flights."""
        lines = []
        flights = sorted({r["flight"] for r in self.records})
        resumed = sorted({r["flight"] for r in self.records if r.get("resumed")})
        lines.append(
            f"{len(flights)} flights ({len(resumed)} unchanged since the last run, not rerun), "
            f"{len({r['flight'] for r in self.failed})} failed or over max_rmse"
        )
        by: dict[str, list] = {}
        for r in self.records:
            if r["filter"]:
                by.setdefault(r["filter"], []).append(r)
        if by:
            lines.append(f"{'filter':<13} {'flights':>7} {'ok':>4} {'RMSE median':>12} "
                         f"{'RMSE p90':>9} {'not run':>8}")  # fmt: skip
            for name, rs in by.items():
                ok = [r for r in rs if r["status"] in ("ok", "over")]
                e = np.array([r["speed_rmse"] for r in ok if r["speed_rmse"] is not None], float)
                med = f"{np.median(e):.3f}" if e.size else "-"
                p90 = f"{np.percentile(e, 90):.3f}" if e.size else "-"
                nr = sum(r["status"] == "not run" for r in rs)
                lines.append(f"{name:<13} {len(rs):>7} {len(ok):>4} {med:>12} {p90:>9} {nr:>8}")
        for r in self.failed:
            what = r["flight"] + (f" / {r['filter']}" if r["filter"] else "")
            lines.append(f"failed: {what}: {r['reason']}")
        return "\n".join(lines)


def batch(
    source: str | os.PathLike,
    out: str | os.PathLike,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    dask: str | None = None,
    memory_limit: str = "auto",
    force: bool = False,
    max_rmse: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> BatchResult:
    """Run every flight of a manifest TOML or a folder (module docstring); the records.

    Parameters
    ----------
    source
        A manifest TOML or a folder of logs.
    out
        Output folder: ``NAME/`` per flight, ``batch.parquet`` and ``batch.csv``.
    workers, scheduler, dask, memory_limit
        Where it runs (:func:`map_tasks`); default: a process pool on all cores.
    force
        Rerun the flights whose inputs and settings are unchanged too.
    max_rmse
        m/s: a flight's filter above it is recorded as ``over`` (a manifest's own wins).
    progress
        Called with a line per finished flight.
    """
    from windcli.atomic import check_writable

    src = Path(source)
    if not src.exists():
        raise ManifestError(f"{src}: no such manifest or folder")
    jobs = scan_folder(src) if src.is_dir() else read_manifest(src)
    if max_rmse is not None:
        for j in jobs:
            j.max_rmse = j.max_rmse if j.max_rmse is not None else float(max_rmse)
    out = Path(out)
    check_writable(out / "batch.csv")
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda what: None)
    results: list[list[dict] | None] = [None] * len(jobs)
    tasks = [(j, str(out), force) for j in jobs]
    for done, (i, recs) in enumerate(
        map_tasks(_task, tasks, workers, scheduler, dask, memory_limit), start=1
    ):
        results[i] = recs
        st = "resumed" if recs and recs[0].get("resumed") else (
            "failed" if any(r["status"] == "failed" for r in recs) else "ok")  # fmt: skip
        say(f"[{done}/{len(jobs)}] {jobs[i].name}: {st} ({recs[0]['seconds'] or 0:.1f} s)")
    records = [r for rs in results for r in (rs or [])]
    return BatchResult(records, out, write_table(records, out))


def write_table(records: list[dict], out: Path) -> list[Path]:
    """``batch.parquet`` and ``batch.csv`` of the records (tags as ``tag_*`` columns)."""
    import pandas as pd

    cols = list(COLUMNS) + sorted({k for r in records for k in r if k.startswith("tag_")})
    df = pd.DataFrame([{c: r.get(c) for c in cols} for r in records], columns=cols)
    df["resumed"] = df["resumed"].astype(bool)
    return write_frame(df, out / "batch")


def write_frame(df, stem: Path) -> list[Path]:
    """A pandas table as ``STEM.parquet`` and ``STEM.csv``, each written atomically (the
    results tables of batch and campaign)."""
    import io

    from windcli.atomic import atomic_write

    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    paths = [stem.with_name(stem.name + ".parquet"), stem.with_name(stem.name + ".csv")]
    atomic_write(paths[0], buf.getvalue())
    atomic_write(paths[1], df.to_csv(index=False))
    return paths


def records_json(result: BatchResult) -> str:
    """The records as JSON (``--json``)."""
    return json.dumps(_clean(result.records), indent=1)


__all__: Iterable[str] = (
    "BatchResult", "FlightJob", "ManifestError", "batch", "map_tasks", "read_manifest",
    "run_flight", "scan_folder",
)  # fmt: skip
