"""Readers of flight logs and ground-truth files: one module per format.

Every reader module defines

``NAME`` (str)
    the format's name as given to ``--format``;
``DESCRIPTION`` (str)
    one line for ``--help`` and the README;
``detect(path, head) -> int``
    a confidence from 0 (not this format) to 100 (certain), from the file's first bytes
    ``head`` (up to 64 KiB) and, only as a tie-breaker, its name;
``read(path, *, progress=None, **options) -> Flight``
    the flight, or :class:`windcli.errors.LogError` naming the problem. ``progress`` is
    ``None`` or a callable taking the fraction done (0..1), for long files.

:func:`read` here is what everything else calls: it checks the file, detects the format,
passes only the options the reader accepts, and fills the provenance metadata.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from windcli.errors import LogError, ReaderBug
from windcli.flight import Flight

#: format name -> module, in the order detection tries them
READERS: dict[str, str] = {
    "dataflash": "windcli.io.dataflash",
    "ulog": "windcli.io.ulog",
    "tlog": "windcli.io.tlog",
    "paparazzi": "windcli.io.paparazzi",
    "paparazzi-csv": "windcli.io.paparazzi_csv",
    "trisonica": "windcli.io.trisonica",
    "tower": "windcli.io.tower",
    "flight-csv": "windcli.io.flight_csv",
    "rosbag": "windcli.io.rosbag",
    "rostopic-csv": "windcli.io.rostopic_csv",
}

#: formats whose input may be a folder (a ROS 2 bag, a folder of rostopic CSV exports); their
#: ``detect`` gets ``head = b""`` for a folder, and their ``read`` sets ``meta.source_sha256``
FOLDER_FORMATS = ("rosbag", "rostopic-csv")

HEAD_BYTES = 65536


def reader_module(fmt: str) -> ModuleType:
    """The module implementing format ``fmt``."""
    if fmt not in READERS:
        raise LogError(fmt, f"unknown format; choose one of {', '.join(READERS)}")
    return importlib.import_module(READERS[fmt])


def _check_file(path: Path) -> bytes:
    if not path.exists():
        raise LogError(path, "no such file")
    if path.is_dir():
        if any(reader_module(f).detect(path, b"") > 0 for f in FOLDER_FORMATS):
            return b""
        raise LogError(path, "is a folder, not a log file")
    try:
        with open(path, "rb") as f:
            head = f.read(HEAD_BYTES)
    except OSError as e:
        raise LogError(path, f"cannot be opened: {e.strerror or e}") from None
    if not head:
        raise LogError(path, "is empty (0 bytes)")
    return head


def detect(path: str | os.PathLike) -> str:
    """Name of the format of ``path``, from its content (extension only breaks ties)."""
    path = Path(path)
    head = _check_file(path)
    scores = []
    for fmt in FOLDER_FORMATS if path.is_dir() else READERS:
        score = reader_module(fmt).detect(path, head)
        if score > 0:
            scores.append((score, fmt))
    if not scores:
        raise LogError(
            path,
            "unknown format (not DataFlash, ULog, tlog, Paparazzi, TriSonica, tower CSV or a "
            "known flight CSV); name it with --format (any CSV flight record: --format "
            "flight-csv --columns FILE.toml, see windcli ingest --columns-template)",
        )
    return max(scores)[1]


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read(
    path: str | os.PathLike,
    format: str | None = None,
    progress: Callable[[float], None] | None = None,
    **options,
) -> Flight:
    """Read any supported log into a :class:`Flight`.

    Parameters
    ----------
    path
        The log file (for a Paparazzi pair, either the ``.log`` or the ``.data``).
    format
        Force a format (see :data:`READERS`); detected from the content when ``None``.
    progress
        Optional callable receiving the fraction read (0..1).
    **options
        Reader options (``aircraft``, ``orientuv``, ``bearing``, ``height``, ...). Options
        that the chosen reader does not take are ignored with a warning; ``None`` values are
        dropped, so a CLI can pass all of its flags.

    Raises
    ------
    LogError
        The file is missing, empty, of unknown format, or cannot be decoded.
    ReaderBug
        The reader failed unexpectedly (a bug; the message asks for a report).
    """
    path = Path(path)
    _check_file(path)
    fmt = format or detect(path)
    if path.is_dir() and fmt not in FOLDER_FORMATS:
        raise LogError(path, "is a folder, not a log file")
    mod = reader_module(fmt)
    params = inspect.signature(mod.read).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    given = {k: v for k, v in options.items() if v is not None}
    accepted = {k: v for k, v in given.items() if takes_any or k in params}
    ignored = sorted(set(given) - set(accepted))
    try:
        flight = mod.read(path, progress=progress, **accepted)
    except LogError:
        raise
    except MemoryError:
        raise LogError(path, "is too large to decode in the memory available") from None
    except Exception as e:  # one line for the user; ReaderBug so that tests can tell
        raise ReaderBug(path, fmt, e) from e
    flight.meta.source_path = str(path.resolve())
    if path.is_file():
        flight.meta.source_sha256 = sha256_file(path)
    flight.meta.format = fmt
    if accepted:
        flight.meta.info.setdefault("reader_options", {}).update(
            {
                k: v if isinstance(v, int | float | str | bool) else str(v)
                for k, v in accepted.items()
            }
        )
    for k in ignored:
        flight.warn(f"option {k!r} does not apply to {fmt} files and was ignored")
    return flight
