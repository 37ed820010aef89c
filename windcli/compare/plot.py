"""PNG figures of a :class:`~windcli.compare.core.Comparison` (matplotlib, Agg backend).

Into a folder: ``compare_timeseries.png``, one row per estimator and one column per wind
component (north, east, down), the truth in black and the estimate with its own 2-sigma band
(the ``wind_*_std`` it wrote), the axes of a column shared and set by the truth and the
better estimates, so a diverging filter cannot flatten the others; ``compare_error_hist.png``,
the horizontal speed error per estimator; ``compare_scatter.png``, estimated against true
horizontal speed with the 1:1 line, only where the truth varies (a constant truth makes it a
vertical smear: it is left out, and the time series says all there is).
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
#: below this std of the true horizontal speed (m/s) the scatter is not drawn
SCATTER_MIN_STD = 0.3


def _limits(comp: Comparison, c: str) -> tuple[float, float] | None:
    """The y range of a component's column: the truth's, widened to hold the estimates whose
    RMSE is within 3 times the best one's (a diverged filter is cut, its own row says so)."""
    vals = [np.asarray(r.aligned[f"truth_{c}"], float) for r in comp.rows[:1]]
    rm = [r.metrics.get(f"{c}_rmse", np.nan) for r in comp.rows]
    best = np.nanmin(rm) if np.isfinite(rm).any() else np.nan
    for r, e in zip(comp.rows, rm, strict=True):
        if np.isfinite(e) and e <= 3 * best + 0.1:
            vals.append(np.asarray(r.aligned[f"est_{c}"], float))
    v = np.concatenate(vals)
    v = v[np.isfinite(v)]
    if not v.size:
        return None
    lo, hi = np.percentile(v, [0.5, 99.5])
    pad = max(0.15 * (hi - lo), 0.5)
    return float(lo - pad), float(hi + pad)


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

    # ---- time series: a row per estimator, a column per component, 2-sigma bands
    comps = [("n", "north"), ("e", "east")] + (
        [("d", "down")] if any(r.vertical for r in comp.rows) else []
    )
    nr = len(comp.rows)
    fig, axs = plt.subplots(
        nr, len(comps), figsize=(4.6 * len(comps), 1.9 + 1.7 * nr), sharex=True,
        squeeze=False, constrained_layout=True,
    )  # fmt: skip
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (c, name) in enumerate(comps):
        lims = _limits(comp, c)
        for i, r in enumerate(comp.rows):
            ax = axs[i, j]
            a = r.aligned
            ax.plot(a["t_truth"], a[f"truth_{c}"], "k-", lw=0.8, label="truth")
            if c != "d" or r.vertical:
                col = colors[i % len(colors)]
                sd = np.asarray(a.get(f"std_{c}", np.nan), float) * np.ones(len(a["t"]))
                if np.isfinite(sd).any():
                    ax.fill_between(a["t"], a[f"est_{c}"] - 2 * sd, a[f"est_{c}"] + 2 * sd,
                                    color=col, alpha=0.25, lw=0, label="+-2 std")  # fmt: skip
                rm = r.metrics.get(f"{c}_rmse", np.nan)
                ax.plot(a["t"], a[f"est_{c}"], color=col, lw=0.9, label=f"RMSE {rm:.2f}")
                ax.legend(loc="upper right", fontsize=7, ncol=3, framealpha=0.7)
            else:
                ax.text(0.5, 0.9, "not estimated", transform=ax.transAxes, ha="center",
                        fontsize=8, color="0.4")  # fmt: skip
            if lims is not None:
                ax.set_ylim(*lims)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{r.label}\n(m/s)")
            if i == 0:
                ax.set_title(f"wind {name}")
        axs[-1, j].set_xlabel("t (s, estimates' clock)")
    fig.suptitle(f"wind blowing to: estimates vs truth ({Path(comp.truth_path).name})")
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

    # ---- scatter of the speeds, where the truth varies
    a0 = comp.rows[0].aligned
    if not np.nanstd(np.hypot(a0["truth_n"], a0["truth_e"])) >= SCATTER_MIN_STD:
        return out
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
