"""The truth file of a simulated flight: one Parquet table, units in the field metadata.

The table is written by :meth:`windcli.flight.Flight.write` itself (a one-stream flight in a
temporary folder whose Parquet file is then renamed into place), so a truth file has exactly
the schema of every other windcli stream file: a ``unit`` entry in the metadata of each field,
the flight metadata as JSON under ``windcli.flight`` and the stream name and attributes under
``windcli.stream``. pandas, polars, duckdb and pyarrow open it unchanged;
:func:`read_truth` gives it back as a :class:`~windcli.flight.Stream`.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from windcli.flight import Flight, FlightMeta, Stream
from windcli.sim.base import TRUTH_COLUMNS


def _as_stream(stream: Stream | Mapping[str, Any], name: str) -> Stream:
    if isinstance(stream, Stream):
        return stream
    cols = dict(stream)
    units = {k: TRUTH_COLUMNS.get(k, "") for k in cols}
    return Stream(name, cols, units=units)


def write_truth(
    path: str | os.PathLike,
    stream: Stream | Mapping[str, Any],
    *,
    meta: Mapping[str, Any] | None = None,
    name: str = "truth",
) -> Path:
    """Write the truth of a simulated flight as one Parquet file, atomically.

    Parameters
    ----------
    path
        The ``.parquet`` file to write (replaced if it exists).
    stream
        A :class:`~windcli.flight.Stream` (e.g. :meth:`SimResult.truth_stream`), or a mapping
        column -> 1-D array with a ``t`` column (s); a mapping takes its units from
        :data:`windcli.sim.base.TRUTH_COLUMNS` (unknown columns get ``""``).
    meta
        Extra facts stored in the flight metadata's ``info`` (scenario, seed, utc_epoch of
        t = 0 under ``utc_epoch``, origin under ``origin``...).
    name
        Stream name stored in the file when ``stream`` is a mapping.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    s = _as_stream(stream, name)
    if len(s) == 0:
        raise ValueError(f"{path}: the truth stream has no rows")
    info = dict(meta or {})
    fm = FlightMeta(
        source_path=f"<simulated truth {path.name}>",
        format="simulated-truth",
        utc_epoch=info.pop("utc_epoch", None),
        origin=info.pop("origin", None),
        info=info,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    # Flight.write is the one place that knows the on-disk schema: let it write the file into
    # a scratch folder beside the target (same file system, so the rename below is atomic)
    scratch = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        folder = Flight({s.name: s}, fm).write(scratch / "flight")
        os.replace(folder / f"{s.name}.parquet", path)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return path


def read_truth(path: str | os.PathLike) -> Stream:
    """Read a truth file written by :func:`write_truth` back as a Stream (units, attrs)."""
    import pyarrow.parquet as pq

    table = pq.read_table(Path(path))
    md = table.schema.metadata or {}
    sinfo = json.loads(md.get(b"windcli.stream", b'{"name": "truth", "attrs": {}}').decode())
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}
    cols = {c: np.array(table.column(c).to_numpy()) for c in table.column_names}
    return Stream(sinfo.get("name", "truth"), cols, units, sinfo.get("attrs", {}))
