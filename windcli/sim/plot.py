"""A one-page picture of a simulated flight's truth: wind, path, attitude, air data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from windcli.sim.base import SimResult


def plot_truth(result: SimResult, path: str | os.PathLike) -> Path:
    """Save a PNG with four panels: the wind at the vehicle (N, E, D), the path seen from
    above, roll/pitch/yaw, and airspeed / angle of attack / sideslip (or thrust for a
    multirotor). Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no screen needed
    import matplotlib.pyplot as plt

    tr = result.truth
    t = tr["t"] - tr["t"][0]
    fig, ax = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    for c, label in zip("ned", ("north", "east", "down"), strict=True):
        ax[0, 0].plot(t, tr[f"wind_{c}"], lw=0.8, label=f"wind {label}")
    ax[0, 0].set(xlabel="t (s)", ylabel="m/s", title="wind at the vehicle (blowing to)")
    ax[0, 0].legend(loc="best", fontsize=8)
    sc = ax[0, 1].scatter(tr["pos_e"], tr["pos_n"], c=-tr["pos_d"], s=1, cmap="viridis")
    fig.colorbar(sc, ax=ax[0, 1], label="height (m)")
    ax[0, 1].set(xlabel="east (m)", ylabel="north (m)", title="path", aspect="equal")
    for k in ("roll", "pitch", "yaw"):
        ax[1, 0].plot(t, np.degrees(tr[k]), lw=0.8, label=k)
    ax[1, 0].set(xlabel="t (s)", ylabel="deg", title="attitude")
    ax[1, 0].legend(loc="best", fontsize=8)
    a = ax[1, 1]
    if "alpha" in tr:
        a.plot(t, tr["airspeed"], lw=0.8, color="k", label="airspeed (m/s)")
        a.set(xlabel="t (s)", ylabel="m/s", title="air data")
        b = a.twinx()
        b.plot(t, np.degrees(tr["alpha"]), lw=0.8, label="alpha (deg)")
        b.plot(t, np.degrees(tr["beta"]), lw=0.8, label="beta (deg)")
        b.set_ylabel("deg")
        b.legend(loc="upper right", fontsize=8)
    elif "thrust" in tr:
        a.plot(t, tr["thrust"], lw=0.8, label="thrust (N)")
        if "drag_x" in tr:
            for c in "xyz":
                a.plot(t, tr[f"drag_{c}"], lw=0.8, label=f"drag {c} (N, body)")
        a.set(xlabel="t (s)", ylabel="N", title="rotor thrust and drag")
    a.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"{result.scenario}, seed {result.meta.get('seed')}")
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
