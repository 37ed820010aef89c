"""PNG figures of a :class:`~windcli.compare.core.Comparison` (matplotlib, Agg backend).

Three files into a folder: ``compare_timeseries.png`` (north, east, down wind of the truth
and of every estimator against time), ``compare_error_hist.png`` (histogram of the
horizontal speed error per estimator) and ``compare_scatter.png`` (estimated against true
horizontal speed, with the 1:1 line).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from windcli.atomic import atomic_write
from windcli.compare.core import Comparison
from windcli.errors import WindcliError

PLOT_NAMES = ("compare_timeseries.png", "compare_error_hist.png", "compare_scatter.png")


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return atomic_write(path, buf.getvalue())


def plot_targets(folder: str | os.PathLike, force: bool = False) -> list[Path]:
    """The PNG paths in ``folder``; WindcliError when one exists and ``force`` is not given."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise WindcliError(f"{folder} is a file; --plot takes a folder")
    paths = [folder / n for n in PLOT_NAMES]
    there = [p for p in paths if p.exists()]
    if there and not force:
        raise WindcliError(f"{there[0]} exists; use --force to replace it")
    return paths


def plot_comparison(comp: Comparison, folder: str | os.PathLike, force: bool = False) -> list[Path]:
    """Write the three PNGs into ``folder`` (created if needed); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no screen needed
    import matplotlib.pyplot as plt

    paths = plot_targets(folder, force)
    Path(folder).mkdir(parents=True, exist_ok=True)
    out = []

    # ---- time series per component
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), sharex=True, constrained_layout=True)
    r0 = comp.rows[0]
    for j, (c, name) in enumerate(zip("ned", ("north", "east", "down"), strict=True)):
        ax = axs[j]
        ax.plot(r0.aligned["t_truth"], r0.aligned[f"truth_{c}"], "k-", lw=1.0, label="truth")
        for r in comp.rows:
            v = r.aligned[f"est_{c}"]
            if c == "d" and not r.vertical:
                continue
            ax.plot(r.aligned["t"], v, lw=0.9, label=r.label)
        ax.set_ylabel(f"wind {name} (m/s)")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8, ncol=min(4, len(comp.rows) + 1))
    axs[-1].set_xlabel("t (s, estimates' clock)")
    fig.suptitle(f"wind blowing to, estimates vs truth ({Path(comp.truth_path).name})")
    out.append(_save(fig, paths[0]))
    plt.close(fig)

    # ---- horizontal speed error histogram
    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    for r in comp.rows:
        a = r.aligned
        err = np.hypot(a["est_n"], a["est_e"]) - np.hypot(a["truth_n"], a["truth_e"])
        err = err[np.isfinite(err)]
        if err.size:
            rmse = r.metrics["speed_rmse"]
            ax.hist(err, bins=40, histtype="step", lw=1.3, label=f"{r.label} (RMSE {rmse:.2f})")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set(xlabel="horizontal speed error, estimate - truth (m/s)", ylabel="samples")
    ax.legend(loc="best", fontsize=8)
    out.append(_save(fig, paths[1]))
    plt.close(fig)

    # ---- scatter of the speeds
    fig, ax = plt.subplots(figsize=(6, 6), constrained_layout=True)
    lo, hi = np.inf, -np.inf
    for r in comp.rows:
        a = r.aligned
        st = np.hypot(a["truth_n"], a["truth_e"])
        se = np.hypot(a["est_n"], a["est_e"])
        ok = np.isfinite(st) & np.isfinite(se)
        if ok.any():
            ax.plot(st[ok], se[ok], ".", ms=2, alpha=0.6, label=r.label)
            lo = min(lo, st[ok].min(), se[ok].min())
            hi = max(hi, st[ok].max(), se[ok].max())
    if np.isfinite(lo):
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="1:1")
    ax.set(xlabel="true horizontal speed (m/s)", ylabel="estimated horizontal speed (m/s)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8, markerscale=4)
    out.append(_save(fig, paths[2]))
    plt.close(fig)
    return out
