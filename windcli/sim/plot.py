"""A one-page picture of a simulated flight's truth: wind, path, attitude, air data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from windcli.sim.base import SimResult

#: width (s) of the running mean drawn over each raw (turbulent) series
SMOOTH_S = 5.0


def _smooth(t: np.ndarray, x: np.ndarray, width: float = SMOOTH_S) -> np.ndarray:
    """Centred running mean over about ``width`` s (the raw series stays, thin, beneath)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    k = max(1, int(round(width / dt)))
    if k == 1 or len(x) < k:
        return x
    c = np.cumsum(np.insert(np.asarray(x, float), 0, 0.0))
    m = (c[k:] - c[:-k]) / k
    pad = (len(x) - len(m)) // 2
    return np.concatenate([np.full(pad, np.nan), m, np.full(len(x) - len(m) - pad, np.nan)])


def _series(ax, t, x, label, color):
    """The raw series thin and light, its running mean on top."""
    ax.plot(t, x, lw=0.5, alpha=0.35, color=color)
    ax.plot(t, _smooth(t, x), lw=1.3, color=color, label=f"{label} ({SMOOTH_S:g} s mean)")
    lo, hi = np.nanmin(x), np.nanmax(x)
    if np.isfinite(lo) and hi - lo < 1.0:  # a constant wind: a 1-unit axis, not float noise
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - 0.5, mid + 0.5)


def plot_truth(result: SimResult, path: str | os.PathLike) -> Path:
    """Save a PNG of the truth: the wind at the vehicle (north, east, down, one panel each),
    the airspeed, the path seen from above coloured by height, roll / pitch / yaw (yaw
    unwrapped), and the air angles (or, for a multirotor, thrust and drag). Turbulent series
    are drawn raw and as a 5 s running mean. Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no screen needed
    import matplotlib.pyplot as plt
    from matplotlib.ticker import ScalarFormatter

    tr = result.truth
    t = tr["t"] - tr["t"][0]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig = plt.figure(figsize=(13, 10), constrained_layout=True)
    gs = fig.add_gridspec(4, 2)
    left = [fig.add_subplot(gs[i, 0]) for i in range(4)]
    for ax in left[1:]:
        ax.sharex(left[0])
    for ax, c, label, col in zip(left, "ned", ("north", "east", "down"), colors, strict=False):
        _series(ax, t, tr[f"wind_{c}"], f"wind {label}", col)
        ax.set_ylabel("m/s")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    left[0].set_title("wind at the vehicle (blowing to)")
    a = left[3]
    if "airspeed" in tr:
        _series(a, t, tr["airspeed"], "airspeed", "k")
        a.set_ylabel("m/s")
        a.legend(loc="upper right", fontsize=8)
    a.set_xlabel("t (s)")
    a.grid(alpha=0.3)
    for ax in left:  # no "1e-11+1.5e1" offset text on a nearly constant series
        ax.yaxis.set_major_formatter(ScalarFormatter(useOffset=False))

    p = fig.add_subplot(gs[0:2, 1])
    sc = p.scatter(tr["pos_e"], tr["pos_n"], c=-tr["pos_d"], s=1, cmap="viridis")
    fig.colorbar(sc, ax=p, label="height (m)")
    p.set(xlabel="east (m)", ylabel="north (m)", title="path", aspect="equal")
    p.grid(alpha=0.3)

    att = fig.add_subplot(gs[2, 1], sharex=left[0])
    for k in ("roll", "pitch", "yaw"):
        v = np.unwrap(tr[k]) if k == "yaw" else tr[k]
        att.plot(t, np.degrees(v), lw=0.9, label=k + (" (unwrapped)" if k == "yaw" else ""))
    att.set(ylabel="deg", title="attitude")
    att.legend(loc="best", fontsize=8)
    att.grid(alpha=0.3)

    b = fig.add_subplot(gs[3, 1], sharex=left[0])
    if "alpha" in tr:
        for k, col in zip(("alpha", "beta"), colors, strict=False):
            _series(b, t, np.degrees(tr[k]), k, col)
        b.set(ylabel="deg", title="air angles")
    elif "thrust" in tr:
        b.plot(t, tr["thrust"], lw=0.8, color="k", label="thrust (N)")
        if "drag_x" in tr:
            for c, col in zip("xyz", colors, strict=False):
                b.plot(t, tr[f"drag_{c}"], lw=0.8, color=col, label=f"drag {c} (N, body)")
        b.set(ylabel="N", title="rotor thrust and drag")
    b.set_xlabel("t (s)")
    b.legend(loc="upper right", fontsize=8)
    b.grid(alpha=0.3)
    fig.suptitle(f"{result.scenario}, seed {result.meta.get('seed')}")
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
