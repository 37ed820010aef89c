"""Reports of a :class:`~windcli.compare.core.Comparison`: table, JSON, CSV, aligned Parquet.

The table is for people (one row per estimator, units in the header, the notes below); JSON
and CSV carry every figure for scripts, in SI units except the directions (deg, FROM,
clockwise from north) as the keys say. The aligned table is one Parquet file with the
paired samples of every estimator (``estimator`` column), units in the field metadata.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from windcli.compare.core import Comparison, Row
from windcli.errors import WindcliError
from windcli.geometry import direction_from


def _f(v, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, fmt)


def _lag(r: Row) -> str:
    if r.lag is None:
        return "-"
    mark = "*" if r.lag_applied and abs(r.lag_applied - r.lag.lag) < 1e-12 else ""
    return f"{r.lag.lag:+.2f}{mark}"


def _healthy(r: Row) -> str:
    """The healthy percentage of the estimates in the window; '-' without a health column."""
    return "-" if r.healthy_fraction is None else f"{100 * r.healthy_fraction:.1f}"


#: (header, unit, cell) of the table's columns
_COLUMNS = (
    ("estimator", "", lambda r: r.label),
    ("samples", "", lambda r: str(r.metrics["samples"])),
    ("duration", "s", lambda r: _f(r.metrics["duration"], ".1f")),
    ("healthy", "%", lambda r: _healthy(r)),
    ("lag", "s", _lag),
    ("speed ME", "m/s", lambda r: _f(r.metrics["speed_mean_error"], "+.3f")),
    ("speed RMSE", "m/s", lambda r: _f(r.metrics["speed_rmse"], ".3f")),
    ("N ME", "m/s", lambda r: _f(r.metrics["n_mean_error"], "+.3f")),
    ("N RMSE", "m/s", lambda r: _f(r.metrics["n_rmse"], ".3f")),
    ("E ME", "m/s", lambda r: _f(r.metrics["e_mean_error"], "+.3f")),
    ("E RMSE", "m/s", lambda r: _f(r.metrics["e_rmse"], ".3f")),
    ("D ME", "m/s", lambda r: _f(r.metrics["d_mean_error"], "+.3f")),
    ("D RMSE", "m/s", lambda r: _f(r.metrics["d_rmse"], ".3f")),
    ("dir MAE", "deg", lambda r: _f(r.metrics["direction_mae_deg"], ".1f")),
    ("r N", "", lambda r: _f(r.metrics["n_corr"], ".2f")),
    ("r E", "", lambda r: _f(r.metrics["e_corr"], ".2f")),
    ("r D", "", lambda r: _f(r.metrics["d_corr"], ".2f")),
    (
        "truth speed",
        "m/s",
        lambda r: (
            f"{_f(r.metrics['truth_speed_mean'], '.2f')} +- "
            f"{_f(r.metrics['truth_speed_std'], '.2f')}"
        ),
    ),
)


#: the table's first block ends before this column (dir MAE, correlations, truth speed follow)
SPLIT = 13


def _grid(header: list[str], units: list[str], cells: list[list[str]]) -> list[str]:
    widths = [max(len(x) for x in col) for col in zip(header, units, *cells, strict=True)]

    def line(vals):
        first = vals[0].ljust(widths[0])
        rest = [v.rjust(w) for v, w in zip(vals[1:], widths[1:], strict=True)]
        return "  ".join([first, *rest]).rstrip()

    return [line(header), line(units), *(line(c) for c in cells)]


def _windowed_cells(r: Row) -> list[str]:
    w = r.windowed or {}

    def g(k, fmt):
        return _f(w.get(k), fmt)

    return [
        r.label,
        str(w.get("windows", 0)),
        g("speed_mean_error", "+.3f"),
        g("speed_rmse", ".3f"),
        g("n_rmse", ".3f"),
        g("e_rmse", ".3f"),
        g("d_rmse", ".3f"),
        g("direction_mae_deg", ".1f"),
    ]


def format_table(comp: Comparison, warnings: bool = True) -> str:
    """The readable report: header lines, one row per estimator, windowed table, notes and
    (with ``warnings``) each estimator's warnings."""
    lines = [f"truth: {comp.truth_path} ({comp.truth_format})"]
    r0 = comp.rows[0] if comp.rows else None
    if r0 is not None:
        lv = r0.truth_stream + (f" at {r0.truth_height:g} m" if r0.truth_height else "")
        lines.append(f"  stream {lv}; truth times {r0.shift:+.3f} s onto the estimates' clock")
    lines.append("errors are estimate - truth (wind blowing to, NED); speed = horizontal;")
    lines.append("lag > 0: estimates later than the truth (* applied)")
    lines.append("")
    # two blocks of at most ~120 characters: the errors, then the agreement with the truth
    for k, cols in enumerate((_COLUMNS[:SPLIT], _COLUMNS[:1] + _COLUMNS[SPLIT:])):
        if k:
            lines.append("")
        header = [c[0] for c in cols]
        units = [c[1] for c in cols]
        lines += _grid(header, units, [[c[2](r) for c in cols] for r in comp.rows])
    if any(r.windowed for r in comp.rows):
        w = next(r.windowed for r in comp.rows if r.windowed)["window"]
        lines += ["", f"{w:g} s block means:"]
        lines += _grid(
            ["estimator", "windows", "speed ME", "speed RMSE", "N RMSE", "E RMSE"]
            + ["D RMSE", "dir MAE"],
            ["", "", "m/s", "m/s", "m/s", "m/s", "m/s", "deg"],
            [_windowed_cells(r) for r in comp.rows],
        )
    lines.append("")
    for r in comp.rows:
        m = r.metrics
        extra = [
            f"window {r.window[0]:.1f}-{r.window[1]:.1f} s",
            f"direction over {m['direction_samples']} samples "
            f"(truth from {_f(m['truth_direction_deg'], '.0f')} deg, "
            f"estimate from {_f(m['est_direction_deg'], '.0f')} deg)",
        ]
        if r.lag is not None:
            extra.append(
                f"lag {r.lag.lag:+.3f} s (correlation {r.lag.correlation:.2f}), "
                f"applied {r.lag_applied:+.3f} s"
            )
        if r.distance is not None:
            extra.append(f"distance to the truth sensor {r.distance:.1f} m")
        if r.height_difference is not None:
            extra.append(f"height above it {r.height_difference:+.1f} m")
        lines.append(f"{r.label}: {extra[0]}")  # the rest one per line: lines stay short
        lines += [f"  {x}" for x in extra[1:]]
        lines += [_wrap(n, "  ") for n in r.notes]
        if warnings:
            lines += [_wrap(f"warning: {w}", "  ") for w in r.warnings]
    lines += [_wrap(f"warning: {w}", "") for w in comp.warnings]
    return "\n".join(lines)


#: the report's text lines are wrapped at this width (the tables stay one line per row)
WIDTH = 100


def _wrap(text: str, indent: str) -> str:
    """A note or warning wrapped at :data:`WIDTH`, its continuation lines indented more."""
    import textwrap

    return "\n".join(
        textwrap.wrap(
            text,
            WIDTH,
            initial_indent=indent,
            subsequent_indent=indent + "    ",
            break_on_hyphens=False,
            break_long_words=False,
        )  # fmt: skip
    )


def to_json(comp: Comparison) -> str:
    """The comparison as JSON (NaN as null), indented."""
    return json.dumps(comp.to_dict(), indent=2, allow_nan=False)


def to_csv(comp: Comparison) -> str:
    """One CSV row per estimator with every figure (flat keys; empty cell for none)."""
    recs = [r.record(flat=True) for r in comp.rows]
    keys: list[str] = []
    for rec in recs:
        keys += [k for k in rec if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for rec in recs:
        w.writerow({k: "" if rec.get(k) is None else rec.get(k) for k in keys})
    return buf.getvalue()


ALIGNED_UNITS = {
    "t": "s",
    "t_truth": "s",
    **{f"{side}_{c}": "m/s" for side in ("est", "truth") for c in "ned"},
    "est_speed": "m/s",
    "truth_speed": "m/s",
    "est_direction_from": "rad",
    "truth_direction_from": "rad",
    "valid": "1",
}


def aligned_table(comp: Comparison):
    """A pyarrow Table of every estimator's paired samples (``estimator`` first).

    Columns: ``estimator``, ``t`` (estimates' clock, s), ``t_truth`` (truth sample time on
    the flight clock, s), ``est_n/e/d``, ``truth_n/e/d`` (m/s, blowing to), ``est_speed``,
    ``truth_speed`` (horizontal, m/s), ``est_direction_from``, ``truth_direction_from``
    (rad, FROM, clockwise from north), ``valid`` (paired on both sides).
    """
    import pyarrow as pa

    parts: dict[str, list[np.ndarray]] = {k: [] for k in ALIGNED_UNITS}
    labels: list[str] = []
    for r in comp.rows:
        a = r.aligned
        n = len(a["t"])
        labels += [r.label] * n
        for k in ("t", "t_truth", "est_n", "est_e", "est_d", "truth_n", "truth_e", "truth_d"):
            parts[k].append(np.asarray(a[k], np.float64))
        for side in ("est", "truth"):
            parts[f"{side}_speed"].append(np.hypot(a[f"{side}_n"], a[f"{side}_e"]))
            parts[f"{side}_direction_from"].append(
                np.asarray(direction_from(a[f"{side}_n"], a[f"{side}_e"]), np.float64)
            )
        ok = np.isfinite(np.column_stack([a["est_n"], a["est_e"], a["truth_n"], a["truth_e"]]))
        parts["valid"].append(ok.all(axis=1))
    fields = [pa.field("estimator", pa.string(), metadata={"unit": ""})]
    arrays = [pa.array(labels, pa.string())]
    for k, unit in ALIGNED_UNITS.items():
        v = np.concatenate(parts[k]) if parts[k] else np.empty(0)
        arr = pa.array(v)
        fields.append(pa.field(k, arr.type, metadata={"unit": unit}))
        arrays.append(arr)
    meta = {
        "windcli.compare": json.dumps(
            {"truth": comp.truth_path, "estimators": [r.label for r in comp.rows]}
        )
    }
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def check_target(path: str | os.PathLike, force: bool) -> Path:
    """``path``, or WindcliError when it exists and ``force`` is not given."""
    p = Path(path)
    if p.exists() and not force:
        raise WindcliError(f"{p} exists; use --force to replace it")
    if p.is_dir():
        raise WindcliError(f"{p} is a folder; give a .parquet file name")
    return p


def write_aligned(comp: Comparison, path: str | os.PathLike, force: bool = False) -> Path:
    """Write :func:`aligned_table` to ``path`` (Parquet, atomically). Returns the path."""
    import pyarrow.parquet as pq

    from windcli.atomic import atomic_write

    p = check_target(path, force)
    buf = io.BytesIO()
    pq.write_table(aligned_table(comp), buf, compression="zstd")
    return atomic_write(p, buf.getvalue())
