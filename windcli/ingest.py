"""``windcli ingest`` and ``windcli info``: logs -> flight folders, and their summaries."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from windcli import io
from windcli.atomic import check_writable
from windcli.errors import LogError
from windcli.flight import Flight, is_flight_folder, shorten, summary_rows, utc_text


def output_name(path: Path) -> str:
    """Folder name of the flight ingested from ``path`` (its stem; ``.tlog`` etc. dropped)."""
    return path.stem or path.name


def load(
    path: str | os.PathLike,
    format: str | None = None,
    progress: Callable[[float], None] | None = None,
    **options,
) -> Flight:
    """A flight from a log file, an already ingested flight folder, or one Parquet stream
    file (a ``*_truth.parquet`` of ``windcli simulate``, a filter's estimates)."""
    path = Path(path)
    if is_flight_folder(path):
        try:
            return Flight.read(path)
        except LogError:
            raise
        except Exception as e:  # a damaged folder: pyarrow raises many kinds
            raise LogError(path, f"is not a readable flight folder ({e})") from None
    if path.is_dir():
        logs = sorted(f.name for f in path.iterdir() if f.is_file() and not f.name.startswith("."))
        more = f" ({', '.join(logs[:4])}{' ...' if len(logs) > 4 else ''})" if logs else ""
        raise LogError(
            path, f"is a folder of files{more}, not one flight: give a log file or a flight folder"
        )
    if format is None and path.is_file():
        with open(path, "rb") as f:
            if f.read(4) == b"PAR1":  # Parquet: windcli's own stream files
                return Flight.read_file(path)
    return io.read(path, format=format, progress=progress, **options)


def ingest(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    format: str | None = None,
    force: bool = False,
    progress: Callable[[float], None] | None = None,
    name: str | None = None,
    **options,
) -> tuple[Flight, Path]:
    """Read one log and write it as ``out_dir/<name>/`` (one Parquet file per stream).

    The folder is written atomically (:meth:`Flight.write`); an existing one is replaced
    only with ``force``. That and whether the output can be written at all are checked
    before the log is read, so no time is wasted; a run that wrote the same output
    meanwhile still wins (:class:`~windcli.atomic.OutputExists` for this one).
    """
    path = Path(path)
    target = Path(out_dir) / (name or output_name(path))
    if os.path.lexists(target) and not force:
        raise LogError(path, f"output {target} exists; use --force to replace it")
    check_writable(target)
    if format is None and path.is_file():
        with open(path, "rb") as f:
            if f.read(4) == b"PAR1":
                raise LogError(
                    path,
                    "is a Parquet stream file of windcli already (a truth or estimates file): "
                    "nothing to ingest; give it to compare --truth, or windcli info it",
                )
    flight = io.read(path, format=format, progress=progress, **options)
    flight.write(target, force=force)
    return flight, target


#: What the summary prints at most: a log's texts are the log's, of any length.
SUMMARY_TEXT = 80  # characters of the format, vehicle, firmware, stream names
SUMMARY_WARNING = 500  # characters of each warning
SUMMARY_WARNINGS = 20  # warnings listed (the others are counted)


def format_summary(flight: Flight, title: str) -> str:
    """The per-stream table printed by ``ingest`` and ``info`` (texts from the log capped)."""
    m = flight.meta
    head = [f"{title}"]
    bits = [shorten(m.format or "?", SUMMARY_TEXT)]
    if m.vehicle_type:
        bits.append(shorten(str(m.vehicle_type), SUMMARY_TEXT))
    if m.info.get("firmware"):
        bits.append(shorten(str(m.info["firmware"]), SUMMARY_TEXT))
    t0, t1 = flight.time_range()
    if flight.streams:
        bits.append(f"t {t0:.2f}..{t1:.2f} s")
    if m.utc_epoch is not None and flight.streams:
        # utc_epoch is in range (FlightMeta checks it) but t0 need not be
        start = utc_text(m.utc_epoch + t0)
        bits.append(f"UTC start {start}" if start else "UTC start out of range")
    if m.parameters:
        bits.append(f"{len(m.parameters)} parameters")
    head.append("  " + ", ".join(bits))
    rows = summary_rows(flight)
    for r in rows:
        r["stream"] = shorten(r["stream"], SUMMARY_TEXT)
    w = max([len(r["stream"]) for r in rows] + [6])
    head.append(f"  {'stream':<{w}} {'rows':>9} {'rate_Hz':>8} {'dur_s':>8}  columns")
    for r in rows:
        rate = "-" if r["rate_hz"] != r["rate_hz"] else f"{r['rate_hz']:.1f}"
        cols = " ".join(r["columns"])
        if len(cols) > 70:
            cols = cols[:67] + "..."
        head.append(
            f"  {r['stream']:<{w}} {r['rows']:>9} {rate:>8} {r['duration_s']:>8.1f}  {cols}"
        )
    if not rows:
        head.append("  (no streams)")
    if m.skipped_records:
        head.append(f"  skipped records: {m.skipped_records}")
    for wmsg in m.warnings[:SUMMARY_WARNINGS]:
        head.append(f"  warning: {shorten(wmsg, SUMMARY_WARNING)}")
    if len(m.warnings) > SUMMARY_WARNINGS:
        head.append(f"  ... and {len(m.warnings) - SUMMARY_WARNINGS} more warnings")
    return "\n".join(head)
