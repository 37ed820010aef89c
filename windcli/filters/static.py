"""``static``: paper 001's static-mapping baseline, the calibration's tilt map on the attitude.

No loop: wind speed from the tilt and direction from the tilt azimuth
(:meth:`windcli.models.tilt.TiltMap.wind`), evaluated vectorised at the attitude rate. The
map gives no vertical wind: ``wind_d`` is 0 (documented, not estimated), and every ``*_std``
is the configured std (default: the tilt map's fit RMS / sqrt 2). Output rows: the attitude
samples in ``[start, end]``; the runner packages them like any filter's estimates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from windcli.filters.runner import FilterError

NAME = "static"
VEHICLE = "multirotor"
DESCRIPTION = "static tilt map of paper 001: wind speed from the tilt, direction from its azimuth"
NEEDS = ("attitude",)
MEASUREMENTS: tuple[str, ...] = ()
MEAS_DIMS: tuple[int, ...] = ()
STATES = ("wind_n", "wind_e", "wind_d")
STATE_UNITS = ("m/s", "m/s", "m/s")


@dataclass
class Config:
    """Static map settings.

    Attributes
    ----------
    std : float or None
        Reported std of each horizontal component, m/s; None: the tilt map's fit RMS / sqrt 2
        (the RMS is of the speed).
    """

    std: float | None = None


def estimate(flight, calibration, config: Config, start=None, end=None):
    """Columns and units of the estimates (no kernel)."""
    tm = getattr(calibration, "tilt_map", None)
    if tm is None:
        raise FilterError(
            f"filter 'static' needs a tilt map in the calibration "
            f"{getattr(calibration, 'name', '?')!r}, which has none ([tilt_map] table); "
            f"re-run windcli calibrate, or use the tekf filter"
        )
    att = flight["attitude"]
    t = att.t
    m = np.ones(len(t), bool)
    if start is not None:
        m &= t >= start
    if end is not None:
        m &= t <= end
    if not m.any():
        raise FilterError("no attitude sample inside the requested time range")
    roll, pitch, yaw = (np.asarray(att[k], dtype=np.float64)[m] for k in ("roll", "pitch", "yaw"))
    ok = np.isfinite(roll) & np.isfinite(pitch) & np.isfinite(yaw)
    t, roll, pitch, yaw = t[m][ok], roll[ok], pitch[ok], yaw[ok]
    wn, we = tm.wind(roll, pitch, yaw)
    if config.std is not None:
        s = float(config.std)
    else:
        s = float(tm.rms) / np.sqrt(2.0) if np.isfinite(tm.rms) else 1.0
    std = np.full(len(t), s)
    cols = {
        "t": t,
        "wind_n": wn,
        "wind_e": we,
        "wind_d": np.zeros(len(t)),
        "wind_n_std": std,
        "wind_e_std": std.copy(),
        "wind_d_std": std.copy(),
    }
    units = {k: "m/s" for k in cols if k != "t"}
    return cols, units
