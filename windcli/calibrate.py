"""``windcli calibrate``: fit the thrust and drag models of paper 001 on a calibration hover.

Inputs: a hover log (ArduPilot DataFlash, tlog, ULog... anything :func:`windcli.io.read`
reads with ``imu``, ``attitude``, ``gps``, and for the polynomial thrust ``motors`` and
``battery``) and an anemometer truth file (TriSonica or tower) at the hover point.

Method (everything on the motor-output clock, 10 Hz on ArduPilot):

1. the truth is put on the flight's clock (UTC epochs and ``clock_offset``,
   :mod:`windcli.compare.align`); the remaining lag is estimated by cross-correlating the
   high-passed horizontal specific force (which follows the drag, so ``|v_r|^2``) with the
   high-passed square of the truth's horizontal wind speed, and reported;
2. the hover segment is detected (airborne, altitude within a band of the hover altitude,
   small vertical speed; take-off and landing trimmed) unless ``start``/``end`` are given;
3. ``v_r = R^T (v_gps - w_truth)`` in body axes with R from the logged roll, pitch, yaw;
4. **drag from the accelerometer**, not eq. 35: by eq. 5, ``m a = f_d - f_c b3`` in body
   axes, so ``f_d,x = m a_x`` and ``f_d,y = m a_y`` need neither a thrust model nor the
   attitude, while eq. 35 needs the GPS velocity differentiated (5 Hz, noisy) and 77 N of
   gravity and thrust rotated away with an attitude good to 0.2 deg. Only ``f_d,z = m a_z +
   f_c`` needs the thrust;
5. the thrust: ``thrust_target="projection"`` is the paper's way (eq. 34 fitted to the eq. 33
   projection thrust, then ``f_d,z = m a_z + f_c``); ``thrust_target="accel"`` (default) fits
   eq. 34 and the vertical drag jointly to ``-m a_z = f_c(p, volt) + D_z(v_r)``, which is what
   the accelerometer measures: eq. 33 neglects the vertical acceleration and the drag (eq. 32),
   an error of about 1.8 N RMS on the sample calibration, as large as the thrust variations
   that identify a2..a5. Either way only samples on the rising branch of the fitted eq. 34
   (thrust growing with PWM) are kept, iterating the fit until that set is stable;
6. the static tilt map (:mod:`windcli.models.tilt`) is fitted on the same samples.

:func:`write_toml` / :func:`read_toml` store the result in ``calibration/NAME.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.atomic import atomic_write
from windcli.compare.align import AlignedTruth, align_truth, estimate_lag, interpolate
from windcli.errors import WindcliError
from windcli.flight import Flight
from windcli.geometry import angle_span_deg
from windcli.models.drag import (
    DragModel,
    _labels,
    air_relative_velocity,
    drag_design,
    euler_to_rotmat,
)
from windcli.models.fit import FitResult, least_squares
from windcli.models.thrust import (
    PolynomialThrust,
    ProjectionThrust,
    ThrustNormalisation,
    poly_features,
    projection_thrust,
    thrust_from_dict,
)
from windcli.models.tilt import TiltMap, fit_tilt_map, tilt_angle

DRAG_FORMS = {"linear": "linear", "quadratic": "quadratic", "both": "both"}
#: below this range (m/s) of horizontal air-relative speed the drag fit is flagged
MIN_WIND_RANGE = 3.0
#: below this span (m/s, 5-95 %) of a horizontal body axis's air-relative velocity the drag
#: of that axis cannot be separated from the wind and the offset: refused
MIN_SEPARABLE_RANGE = 1.0
#: folds of the time-block cross-validation
CV_FOLDS = 5
#: estimate warns when a flight's air-relative speed exceeds the calibration's by this factor
EXTRAPOLATION_FACTOR = 1.2


class CalibrationError(WindcliError, ValueError):
    """The logs cannot be calibrated (missing streams, no hover, no truth overlap)."""


@dataclass
class Calibration:
    """Result of :func:`calibrate`; ``print(cal)`` shows the table.

    Attributes
    ----------
    name, mass
        Vehicle name and mass (kg; None for a tilt map alone).
    thrust
        :class:`PolynomialThrust` or :class:`ProjectionThrust`; None for a tilt map alone
        (:func:`calibrate_tilt`: the ``static`` filter is then the only one it serves).
    drag
        :class:`DragModel` (positive coefficients oppose ``v_r``); None for a tilt map alone.
    tilt_map
        :class:`TiltMap` or None (too few samples).
    fits
        Name -> :class:`FitResult` (``thrust``, ``drag_x``, ``drag_y``, ``drag_z``).
    noise
        Suggested noise levels from the residuals.
    source
        Logs, their sha256, clock offset, estimated lag, segment used.
    warnings
        Ill-conditioned fits, narrow wind range, lag, ...
    validation
        Time-block cross-validated errors of each fit (``fits``) and the air-relative speeds
        the hover covered (``airspeed``); written to the TOML's ``[validation]``.
    samples
        The arrays used (t, v_r, f_d, thrust target...) for plots; not written to TOML.
    """

    name: str
    mass: float | None
    thrust: PolynomialThrust | ProjectionThrust | None
    drag: DragModel | None
    tilt_map: TiltMap | None = None
    fits: dict[str, FitResult] = field(default_factory=dict)
    noise: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    samples: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    method: dict[str, Any] = field(default_factory=dict)
    validation: dict[str, Any] = field(default_factory=dict)

    @property
    def tilt_only(self) -> bool:
        """A tilt map without thrust and drag models (:func:`calibrate_tilt`)."""
        return self.drag is None

    def table(self) -> str:
        """The printable report: coefficients with standard errors and fit statistics."""
        what = "tilt map only (no thrust or drag)" if self.tilt_only else f"mass {self.mass:.3f} kg"
        lines = [f"calibration {self.name!r}: {what}"]
        src = self.source
        if src:
            seg = src.get("segment", [math.nan, math.nan])
            lag = src.get("lag")
            lags = "not estimated" if lag is None else f"{lag:+.2f} s (r={src['lag_corr']:.2f})"
            lines.append(
                f"segment {seg[0]:.1f}-{seg[1]:.1f} s, clock offset "
                f"{src.get('clock_offset', 0.0):+.2f} s"
                + ("" if self.tilt_only else f", remaining truth lag {lags}")
            )
        if self.fits:
            lines.append(f"{'fit':<8} {'coefficient':<14} {'value':>12} {'std err':>10}")
        for key, fr in self.fits.items():
            for nm, c, s in zip(fr.names, fr.coef, fr.stderr, strict=True):
                lines.append(f"{key:<8} {nm:<14} {c:>12.5g} {s:>10.2g}")
            lines.append(
                f"{key:<8} R^2 {fr.r2:.4f}  residual RMS {fr.rms:.3g} N  cond {fr.cond:.3g}  "
                f"samples {fr.n}"
            )
        val = self.validation or {}
        for key, v in val.get("fits", {}).items():
            lines.append(
                f"{key:<8} cross-validated ({CV_FOLDS} time blocks): RMS {v['cv_rms']:.3g} N "
                f"(in-sample {v['rms']:.3g}), R^2 {v['cv_r2']:.4f}"
            )
        if "airspeed" in val:
            a = val["airspeed"]
            lines.append(
                f"air-relative speed covered: horizontal {a['horizontal_p5_p95'][0]:.1f}-"
                f"{a['horizontal_p5_p95'][1]:.1f} m/s (5-95 %, max {a['horizontal_max']:.1f}), "
                f"|vertical| <= {a['vertical_abs_p95']:.1f} m/s (95 %)"
            )
        span = val.get("heading_span_deg")
        if span is not None:
            lines.append(
                f"heading covered: {span:.0f} deg"
                + (
                    " (one heading: d0 takes in the anemometer's north-mark error; a hover "
                    "turning at ~1 deg/s avoids it)"
                    if span < HEADING_SPAN
                    else ""
                )
            )
        sb = val.get("accel_bias_sensitivity")
        if sb:
            dv = sb["dv_r_per_axis"]
            lines.append(
                f"an accelerometer bias of {sb['bias']:g} m/s^2 that this hover did not have "
                f"(another power-up) moves the wind by {dv[0]:.2f} / {dv[1]:.2f} / {dv[2]:.2f} "
                "m/s (body x / y / z) at this hover's air-relative velocity"
            )
        if isinstance(self.thrust, ProjectionThrust):
            lines.append("thrust   projection model (eq. 33), no coefficients")
        if self.tilt_map is not None:
            tm = self.tilt_map
            cv = ", ".join(f"{k} {v:.3f}" for k, v in tm.cv_rmse.items())
            lines.append(
                f"tilt map {tm.form} {np.round(tm.coefficients, 4).tolist()} (CV RMS {cv})"
            )
        tv = val.get("tilt")
        if tv:
            lines.append(
                f"tilt map on the {tv['samples']} samples: wind speed RMS {tv['speed_rmse']:.2f} "
                f"m/s ({CV_FOLDS}-block cross-validated {tv['speed_cv_rmse']:.2f}), direction "
                f"RMS {tv['direction_rmse_deg']:.1f} deg (winds over {tv['direction_min_speed']:g}"
                f" m/s), vector RMS {tv['vector_rmse']:.2f} m/s"
            )
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    __str__ = table

    def to_dict(self) -> dict:
        """Everything :func:`write_toml` writes."""
        d: dict[str, Any] = {
            "format": "windcli calibration 1",
            "vehicle": {"name": self.name} | ({} if self.mass is None else {"mass": self.mass}),
        }
        if self.thrust is not None:
            d["thrust"] = self.thrust.to_dict()
        if self.drag is not None:
            d["drag"] = self.drag.to_dict()
        if self.tilt_map is not None:
            d["tilt_map"] = self.tilt_map.to_dict()
        if self.noise:
            d["noise"] = self.noise
        if self.method:
            d["method"] = self.method
        if self.source:
            d["source"] = {k: v for k, v in self.source.items() if v is not None}
        if self.fits:
            d["fit"] = {k: v.summary() for k, v in self.fits.items()}
        if self.validation:
            d["validation"] = self.validation
        if self.warnings:
            d["warnings"] = list(self.warnings)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Calibration:
        tm = d.get("tilt_map")
        fits = {}
        for k, v in d.get("fit", {}).items():
            fits[k] = FitResult(
                list(v["names"]),
                np.asarray(v["coef"], float),
                np.asarray(v["stderr"], float),
                float(v["r2"]),
                float(v["rms"]),
                float(v["cond"]),
                int(v["n"]),
                np.empty(0),
                np.empty((0, 0)),
            )
        if "drag" not in d and "thrust" not in d and not tm:
            raise KeyError("thrust, drag or tilt_map: it has none of the three")
        tilt_only = "drag" not in d and "thrust" not in d
        return cls(
            name=str(d["vehicle"]["name"]),
            mass=None if tilt_only else float(d["vehicle"]["mass"]),
            thrust=None if tilt_only else thrust_from_dict(d["thrust"]),
            drag=None if tilt_only else DragModel.from_dict(d["drag"]),
            tilt_map=TiltMap.from_dict(tm) if tm else None,
            fits=fits,
            noise=dict(d.get("noise", {})),
            source=dict(d.get("source", {})),
            warnings=list(d.get("warnings", [])),
            method=dict(d.get("method", {})),
            validation=dict(d.get("validation", {})),
        )


# ----------------------------------------------------------------------------- helpers
def _need(flight: Flight, names, path) -> None:
    missing = [n for n in names if n not in flight]
    if missing:
        have = ", ".join(flight.streams) or "none"
        raise CalibrationError(
            f"{path}: calibration needs the stream(s) {', '.join(missing)} (the log has {have})"
        )


def _box(t: np.ndarray, x: np.ndarray, width: float) -> np.ndarray:
    """Centred moving average of about ``width`` seconds (NaN-aware)."""
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(width / dt))) if width > 0 else 1
    if k == 1:
        return x
    ok = np.isfinite(x)
    ker = np.ones(k)
    num = np.convolve(np.where(ok, x, 0.0), ker, mode="same")
    den = np.convolve(ok.astype(float), ker, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def _highpass(t, x, width: float = 10.0):
    return x - _box(t, x, width)


def detect_hover(t, height, vel_d, margin: float = 5.0, band: float | None = None):
    """The longest steady-hover interval (start, end) in s.

    Airborne means above half the typical flight height; hover means within ``band``
    (default max(1 m, 10 % of the hover height)) of the median airborne height with a
    vertical speed under 0.5 m/s. ``margin`` seconds are trimmed at both ends.
    """
    t = np.asarray(t, float)
    h = np.asarray(height, float)
    h = h - np.nanpercentile(h, 2)  # ground level
    top = np.nanpercentile(h, 98)
    if not top > 1.0:
        raise CalibrationError("the log never leaves the ground (height range under 1 m)")
    air = h > 0.5 * top
    h_ref = float(np.nanmedian(h[air]))
    band = max(1.0, 0.1 * h_ref) if band is None else band
    ok = air & (np.abs(h - h_ref) < band) & (np.abs(np.nan_to_num(vel_d, nan=9.0)) < 0.5)
    # longest run of ok
    best, cur, bstart, cstart = 0, 0, 0, 0
    for i, o in enumerate(ok):
        if o:
            if cur == 0:
                cstart = i
            cur += 1
            if cur > best:
                best, bstart = cur, cstart
        else:
            cur = 0
    if best < 2:
        raise CalibrationError("no steady hover found (airborne at near-constant altitude)")
    t0, t1 = t[bstart] + margin, t[bstart + best - 1] - margin
    if t1 <= t0:
        raise CalibrationError("the hover segment is shorter than the trimmed margins")
    return float(t0), float(t1)


#: eq. 34's thrust columns kept by each rung of :func:`_fit_rising`: all five, then without
#: the curvature a4, then also without the voltage-PWM cross term a5
POLY_LADDER = ((0, 1, 2, 3, 4), (0, 1, 2, 4), (0, 1, 2))
#: a rung is accepted when at most this share of the samples lies on its falling branch
FALLING_TOLERANCE = 0.5


def _fit_rising(X, y, pwm, volt, norm, names, max_iter=20):
    """Eq. 34 (the first five columns of ``X``; any further ones are fitted with it) on the
    rising branch of its own fit, the set iterated until stable.

    A hover's PWM spans a narrow band (a few percent of the range), in which the curvature
    a4 is poorly determined. Part of a hover may truly lie below the vertex (the bundled
    simulated calibration: 1823 of 5676 samples, where the simulator's rotor follows a ramp,
    not eq. 34), but on a real vehicle (an ESC curve that is not eq. 34, thrust that grows
    with the airspeed so that the controller lowers the PWM in gusts) the full fit can put its
    vertex inside the data and the rising-branch iteration then throws most of the hover away
    (realistic simulated vehicles: up to 5590 of 5610 samples, and the filters' winds off by
    metres per second). So when more than :data:`FALLING_TOLERANCE` of the samples end up
    on the falling branch, the terms are dropped in the order of :data:`POLY_LADDER`.

    Returns (model, FitResult over the kept columns, mask of the samples used, kept columns
    of X, the rung: 0 full eq. 34, 1 without a4, 2 without a4 and a5).
    """
    extra = tuple(range(5, X.shape[1]))
    ok = np.all(np.isfinite(X), axis=1) & np.isfinite(y)
    best = None
    for rung, terms in enumerate(POLY_LADDER):
        cols = list(terms + extra)
        sel = ok.copy()
        res = model = None
        for _ in range(max_iter):
            res = least_squares(X[sel][:, cols], y[sel], [names[c] for c in cols])
            coef = np.zeros(5)
            coef[list(terms)] = res.coef[: len(terms)]
            model = PolynomialThrust(tuple(coef), norm)
            new = ok & model.rising(pwm, volt)
            if np.array_equal(new, sel) or new.sum() < 20:
                break
            sel = new
        cand = (model, res, sel, cols, rung)
        falling = 1.0 - np.count_nonzero(ok & model.rising(pwm, volt)) / max(ok.sum(), 1)
        if best is None or sel.sum() > best[2].sum():
            best = cand
        if falling <= FALLING_TOLERANCE:
            return cand
    return best


def _fit_joint(pwm, volt, v_r, fz_meas, form, norm, max_iter=20):
    """Eq. 34 and the vertical drag jointly: ``-m a_z = f_c(p, volt) + (D v_r)_z``
    (:func:`_fit_rising`). Returns the thrust model, the fit, the vertical drag coefficients
    (names -> value), the mask used, the design matrix of the kept columns and the rung."""
    p, v = norm.apply(pwm, volt)
    Xt = poly_features(p, v)
    Xd, dnames = drag_design(v_r, form, 2, diagonal=True, offset=False)
    # drag_design's columns are -phi (opposing-positive f_d); -m a_z = f_c - f_d,z
    X = np.column_stack([Xt, -Xd])
    names = [f"a{i}" for i in range(1, 6)] + dnames
    model, res, sel, cols, rung = _fit_rising(X, fz_meas, pwm, volt, norm, names, max_iter)
    dz = dict(zip(dnames, res.coef[len(cols) - len(dnames) :], strict=True))
    return model, res, dz, sel, X[:, cols], rung


def _fit_poly_rising(pwm, volt, target, norm, max_iter=20):
    """Eq. 34 alone to a thrust target (:func:`_fit_rising`): model, fit, mask, design, rung."""
    p, v = norm.apply(pwm, volt)
    X = poly_features(p, v)
    names = [f"a{i}" for i in range(1, 6)]
    model, res, sel, cols, rung = _fit_rising(X, target, pwm, volt, norm, names, max_iter)
    return model, res, sel, X[:, cols], rung


# ----------------------------------------------------------------------------- calibrate
def calibrate(
    hover_log,
    truth_log,
    mass: float,
    thrust: str = "polynomial",
    drag: str = "quadratic",
    name: str | None = None,
    clock_offset: float | None = None,
    start: float | None = None,
    end: float | None = None,
    plot_dir=None,
    thrust_target: str = "accel",
    drag_offset: bool = True,
    apply_lag: bool | str = "auto",
    accel_smoothing: float = 0.0,
    allow_narrow: bool = False,
    mount_deg=(0.0, 0.0, 0.0),
    lever_arm=(0.0, 0.0, 0.0),
    progress=None,
) -> Calibration:
    """Fit the thrust and drag models on a calibration hover with anemometer truth.

    Parameters
    ----------
    hover_log, truth_log
        The hover: a log, a CSV flight record, an ingested flight folder or a
        :class:`Flight`. The truth: what :func:`windcli.compare.read_truth` reads (tower,
        TriSonica, truth Parquet, a flight with an on-vehicle anemometer), or None for the
        hover flight's own on-vehicle anemometer (its ``anemometer`` stream).
    mass
        Vehicle mass, kg.
    thrust
        ``polynomial`` (eq. 34, fitted) or ``projection`` (eq. 33, nothing to fit).
    drag
        ``quadratic``, ``linear`` or ``both`` (eq. 7, diagonal matrices).
    name
        Vehicle name (default: the hover log's file stem).
    clock_offset
        Known amount (s) by which the truth's clock runs ahead of the log's GPS time; None
        is 0, except that a truth whose stamps count from an unknown start needs it
        (:func:`windcli.compare.align.truth_shift`).
    start, end
        Segment (s, flight clock) to use; auto-detected when omitted (:func:`detect_hover`
        on the barometric height where the log has one, else the GPS height).
    plot_dir
        Folder for PNGs of measured vs fitted thrust and drag.
    thrust_target
        What eq. 34 is fitted to: ``accel`` (jointly with the vertical drag, to the
        accelerometer's ``-m a_z``) or ``projection`` (the paper: eq. 33's thrust).
    drag_offset
        Fit the offset ``d0`` of eq. 7 on the body x and y axes (absorbs accelerometer bias).
    apply_lag
        Shift the truth by the estimated lag: True, False (only reported) or ``"auto"``
        (default: when the lag is over 0.3 s and the cross-correlation over 0.3). A mast
        anemometer 20 m upwind of the hover point sees a gust about 3 s before the vehicle
        feels it; fitting the drag against the unshifted truth blurs the fit (realistic
        simulated vehicles, tuning seeds 0-15: IEKF east wind RMSE 0.55 -> 0.42 m/s, vertical
        2.6 -> 1.4 m/s).
    accel_smoothing
        Width (s) of a centred moving average of the accelerometer before it is sampled at
        the PWM times. Default 0: the sample at the same instant as the PWM and attitude
        (on the sample calibration a 0.1 s average biased a4, a5 and D_z by a few percent
        more, because the thrust changes within 0.1 s while PWM is an instantaneous sample).
    allow_narrow
        Fit even when a horizontal body axis's air-relative velocity spans less than
        :data:`MIN_SEPARABLE_RANGE` (refused otherwise: its drag and offset are collinear).
    mount_deg, lever_arm
        An on-vehicle anemometer's mounting (roll, pitch, yaw in deg relative to the body)
        and position (m, body FRD from the centre of mass), for
        :func:`windcli.compare.onvehicle.vehicle_anemometer_truth`.
    progress
        Called with a line per stage (reading, aligning, fitting), e.g. the CLI's stage lines.

    Returns
    -------
    Calibration
    """
    say = progress or (lambda what: None)
    if thrust not in ("polynomial", "projection"):
        raise ValueError(f"thrust must be 'polynomial' or 'projection', got {thrust!r}")
    if drag not in DRAG_FORMS:
        raise ValueError(f"drag must be one of {', '.join(DRAG_FORMS)}, got {drag!r}")
    if thrust_target not in ("accel", "projection"):
        raise ValueError(f"thrust_target must be 'accel' or 'projection', got {thrust_target!r}")
    say("reading the hover log and the truth")
    fl, tf = _inputs(hover_log, truth_log, mount_deg, lever_arm)
    hpath = fl.meta.source_path or str(hover_log)
    need = ["imu", "attitude", "gps"] + (["motors", "battery"] if thrust == "polynomial" else [])
    if any(n not in fl for n in need):
        missing = ", ".join(n for n in need if n not in fl)
        raise CalibrationError(
            f"{hpath}: the thrust and drag fits need the stream(s) {missing} (the log has "
            f"{', '.join(fl.streams) or 'none'}); with attitude and a wind truth alone, fit "
            "the static tilt map: windcli calibrate --tilt-only"
        )
    warnings: list[str] = []

    # ---- common grid: the motor outputs (PWM is what eq. 34 needs), else the attitude
    grid_stream = fl["motors"] if "motors" in fl else fl["attitude"]
    t = grid_stream.t.copy()
    dt = float(np.median(np.diff(t)))
    att = fl["attitude"]
    roll = interpolate(att.t, att["roll"], t)
    pitch = interpolate(att.t, att["pitch"], t)
    yaw_u = np.unwrap(att["yaw"])
    yaw = interpolate(att.t, yaw_u, t)
    imu = fl["imu"]
    acc = np.stack(
        [interpolate(imu.t, _box(imu.t, imu[f"accel_{c}"], accel_smoothing), t) for c in "xyz"], -1
    )
    gps = fl["gps"]
    vel = np.stack([interpolate(gps.t, gps[f"vel_{c}"], t) for c in "ned"], -1)
    # the hover is found on the barometer where there is one: a GPS's coloured vertical
    # error (metres over a minute) leaves the hover band; GPS height otherwise
    height_source = "gps"
    if "baro" in fl and "alt" in fl["baro"] and np.isfinite(fl["baro"]["alt"]).sum() > 10:
        height = interpolate(fl["baro"].t, fl["baro"]["alt"], t)
        height_source = "baro"
    elif "pos_d" in gps:
        height = -interpolate(gps.t, gps["pos_d"], t)
    else:
        height = interpolate(gps.t, gps["alt"], t)

    # ---- truth on the flight clock
    aligned = _align(fl, tf, clock_offset)

    # ---- hover segment
    if start is None or end is None:
        h0, h1 = detect_hover(t, height, vel[:, 2])
        start = h0 if start is None else start
        end = h1 if end is None else end
    seg = (t >= start) & (t <= end)
    if seg.sum() < 50:
        raise CalibrationError(f"only {int(seg.sum())} samples between {start} and {end} s")

    # ---- remaining lag of the truth behind the drag it causes
    lag = None
    try:
        ts = aligned.stream.t
        tsel = (ts >= start) & (ts <= end)
        wsq = aligned.stream["wind_n"] ** 2 + aligned.stream["wind_e"] ** 2
        ah = np.hypot(acc[:, 0], acc[:, 1])
        lag = estimate_lag(
            t[seg],
            _highpass(t[seg], ah[seg]),
            ts[tsel],
            _highpass(ts[tsel], wsq[tsel]),
            max_lag=min(5.0, (end - start) / 5.0),
        )
    except ValueError as e:
        warnings.append(f"truth lag not estimated: {e}")
    significant = lag is not None and abs(lag.lag) > max(0.3, dt * 2) and lag.correlation > 0.3
    if apply_lag == "auto":
        apply_lag = significant
    if lag is not None:
        if apply_lag:
            aligned = AlignedTruth(
                _shifted(aligned.stream, -lag.lag),
                aligned.shift - lag.lag,
                aligned.clock_offset,
                lag,
            )
            if significant:
                warnings.append(
                    f"the truth lags the log by {lag.lag:+.2f} s after the clock offset (r = "
                    f"{lag.correlation:.2f}): applied (an anemometer on a mast away from the "
                    "hover point sees the gusts earlier or later); if the clocks are off "
                    "instead, give the clock offset (--clock-offset)"
                )
        else:
            aligned.lag = lag
            if significant:
                warnings.append(
                    f"the truth appears to lag the log by {lag.lag:+.2f} s after the clock "
                    f"offset; not applied: check the clock offset (--clock-offset)"
                )
    w = aligned.at(t)
    R = euler_to_rotmat(roll, pitch, yaw)
    v_r = air_relative_velocity(R, vel, w)
    use = seg & np.all(np.isfinite(v_r), axis=1) & np.all(np.isfinite(acc), axis=1)
    if use.sum() < 50:
        raise CalibrationError(
            "the truth does not cover the hover segment (check the clocks: UTC epochs and "
            "clock_offset)"
        )

    say(f"fitting the drag and thrust on {int(use.sum())} hover samples")
    # ---- drag x, y from the accelerometer (eq. 5): f_d,xy = m a_xy
    f_d = mass * acc
    fits: dict[str, FitResult] = {}
    D = {lab: np.zeros((3, 3)) for lab in _labels(drag)}
    d0 = np.zeros(3)
    cv_sets: dict[str, tuple] = {}  # fit -> (design matrix, target) for the cross-validation
    for ax in (0, 1):
        X, names = drag_design(v_r[use], drag, ax, True, drag_offset)
        fr = least_squares(X, f_d[use, ax], names)
        cv_sets[f"drag_{'xyz'[ax]}"] = (X, f_d[use, ax])
        fits[f"drag_{'xyz'[ax]}"] = fr
        for nm, c in zip(names, fr.coef, strict=True):
            if nm.startswith("d0"):
                d0[ax] = c
            else:
                D[nm.split("_")[0]][ax, ax] = c

    # ---- thrust and the vertical drag
    fc_proj = projection_thrust(mass, roll, pitch)
    method = {"drag_force": "accelerometer (eq. 5): f_d = m a + f_c b3", "thrust": thrust}
    if thrust == "polynomial":
        mot = fl["motors"]
        pcols = sorted((c for c in mot.columns if c.startswith("pwm_")), key=lambda c: int(c[4:]))
        if len(pcols) != 4:
            raise CalibrationError(f"{hpath}: eq. 34 needs 4 motors, the log has {len(pcols)}")
        pwm = np.stack([interpolate(mot.t, mot[c], t) for c in pcols])
        bat = fl["battery"]
        volt = interpolate(bat.t, bat["voltage"], t)
        ok = use & np.all(np.isfinite(pwm), axis=0) & np.isfinite(volt)
        norm = ThrustNormalisation.fit(pwm[:, ok], volt[ok])
        method["thrust_target"] = thrust_target
        if thrust_target == "accel":
            model, fr, dz, sel, Xj, rung = _fit_joint(
                pwm[:, ok], volt[ok], v_r[ok], -mass * acc[ok, 2], drag, norm
            )
            cv_sets["thrust"] = (Xj[sel], -mass * acc[ok][sel, 2])
            for nm, c in dz.items():
                D[nm.split("_")[0]][2, 2] = c
            f_c = model(pwm, volt)
            f_d[:, 2] = mass * acc[:, 2] + f_c
            # the vertical-drag statistics: same residuals as the joint fit
            Xz, zn = drag_design(v_r[ok][sel], drag, 2, True, False)
            fits["drag_z"] = least_squares(Xz, f_d[ok][sel, 2], zn)
            fits["thrust"] = fr
        else:
            model, fr, sel, Xp, rung = _fit_poly_rising(pwm[:, ok], volt[ok], fc_proj[ok], norm)
            fits["thrust"] = fr
            cv_sets["thrust"] = (Xp[sel], fc_proj[ok][sel])
            f_c = model(pwm, volt)
            f_d[:, 2] = mass * acc[:, 2] + f_c
        method["thrust_terms"] = ["full", "no a4", "no a4, a5"][rung]
        if rung:
            warnings.append(
                "eq. 34 fitted without "
                + ("a4" if rung == 1 else "a4 and a5")
                + ": the full fit had thrust falling with PWM on over "
                f"{FALLING_TOLERANCE:.0%} of the hover; its narrow PWM band does not determine "
                "the curvature, so do not use this model far outside that band"
            )
        rising = np.zeros_like(use)
        rising[np.flatnonzero(ok)[sel]] = True
        dropped = int(ok.sum() - sel.sum())
        if dropped:
            warnings.append(
                f"{dropped} of {int(ok.sum())} hover samples lie below the vertex of the fitted "
                f"eq. 34 (thrust falling with PWM) and were left out of the thrust fit"
            )
        thrust_model: PolynomialThrust | ProjectionThrust = model
    else:
        thrust_model = ProjectionThrust(mass)
        f_c = fc_proj
        f_d[:, 2] = mass * acc[:, 2] + f_c
        rising = use
        pwm = volt = None
    if "drag_z" not in fits:
        Xz, zn = drag_design(v_r[rising], drag, 2, True, False)
        fr = least_squares(Xz, f_d[rising, 2], zn)
        fits["drag_z"] = fr
        cv_sets["drag_z"] = (Xz, f_d[rising, 2])
        for nm, c in zip(zn, fr.coef, strict=True):
            D[nm.split("_")[0]][2, 2] = c
    drag_model = DragModel(drag, D.get("D1"), D.get("D2"), d0, diagonal=True)
    fits = {k: fits[k] for k in ("thrust", "drag_x", "drag_y", "drag_z") if k in fits}

    # ---- warnings on the fits and the data
    for k, fr in fits.items():
        if fr.ill_conditioned:
            warnings.append(f"{k} fit is ill-conditioned (condition number {fr.cond:.3g})")
    vh = np.hypot(v_r[use, 0], v_r[use, 1])
    lo, hi = np.percentile(vh, [5, 95])
    validation = _validation(fits, cv_sets, v_r[use], thrust_target if pwm is not None else None)
    validation["accel_bias_sensitivity"] = _bias_sensitivity(drag_model, mass, v_r[use])
    validation["heading_span_deg"] = angle_span_deg(yaw[use], unwrap=False)  # yaw unwrapped
    spans = validation["airspeed"]["span_xy"]
    if min(spans) < MIN_SEPARABLE_RANGE and not allow_narrow:
        ax = "xy"[int(np.argmin(spans))]
        raise CalibrationError(
            f"{hpath}: the air-relative velocity on body {ax} spans only {min(spans):.2f} m/s "
            f"(5-95 %) over the hover: its drag cannot be told from the wind and the "
            f"accelerometer offset (need >= {MIN_SEPARABLE_RANGE:g} m/s). Calibrate on a hover "
            f"in a changing wind, or turning (yaw) through the wind; --allow-narrow fits anyway"
        )
    for k, v in validation["fits"].items():
        if v["cv_r2"] < 0:
            warnings.append(
                f"{k}: held-out time blocks are predicted worse than by their mean (CV R^2 "
                f"{v['cv_r2']:.2f}): the fit does not generalise"
            )
    if hi - lo < MIN_WIND_RANGE:
        warnings.append(
            f"narrow wind range: horizontal airspeed {lo:.1f}-{hi:.1f} m/s (5-95 %); the drag "
            f"fit extrapolates outside it"
        )

    # ---- tilt map
    tilt = tilt_angle(roll, pitch)
    speed_h = np.hypot(w[:, 0], w[:, 1])
    tilt_map = None
    try:
        tilt_map = fit_tilt_map(tilt[use], speed_h[use])
    except ValueError as e:
        warnings.append(f"tilt map not fitted: {e}")

    # ---- noise suggestions from the residuals
    drag_rms = [fits[f"drag_{c}"].rms for c in "xyz"]
    noise = {
        "note": "suggested from the calibration residuals (1 sigma)",
        "drag_force": drag_rms,
        "accel_model": [r / mass for r in drag_rms],
        "thrust": fits["thrust"].rms if "thrust" in fits else float(np.std(f_d[use, 2])),
        "truth_lag": None if lag is None else lag.lag,
    }
    noise = {k: v for k, v in noise.items() if v is not None}

    source = {
        "hover_log": fl.meta.source_path or str(hover_log),
        "hover_sha256": fl.meta.source_sha256,
        "truth_log": tf.meta.source_path or str(truth_log),
        "truth_sha256": tf.meta.source_sha256,
        "clock_offset": float(clock_offset or 0.0),
        "truth_shift": float(aligned.shift),
        "lag": None if lag is None else float(lag.lag),
        "lag_corr": None if lag is None else float(lag.correlation),
        "lag_applied": bool(apply_lag and lag is not None),
        "segment": [float(start), float(end)],
        "segment_height": height_source,
        "samples": int(use.sum()),
    }
    samples = {
        "t": t[use],
        "v_r": v_r[use],
        "f_d": f_d[use],
        "f_c": f_c[use],
        "f_c_projection": fc_proj[use],
        "tilt": tilt[use],
        "wind_speed": speed_h[use],
        "rising": rising[use],
    }
    if thrust == "polynomial" and thrust_target == "accel":
        drag_z = drag_model.force(v_r[use])[:, 2]
        samples["thrust_measured"] = -mass * acc[use, 2] + drag_z
    elif thrust == "polynomial":
        samples["thrust_measured"] = fc_proj[use]
    cal = Calibration(
        name=name or Path(str(source["hover_log"])).stem,
        mass=float(mass),
        thrust=thrust_model,
        drag=drag_model,
        tilt_map=tilt_map,
        fits=fits,
        noise=noise,
        source=source,
        warnings=warnings,
        samples=samples,
        method=method,
        validation=validation,
    )
    _physical(cal, hpath)
    if plot_dir is not None:
        plot_calibration(cal, plot_dir)
    return cal


def _inputs(hover_log, truth_log, mount_deg, lever_arm) -> tuple[Flight, Flight]:
    """The flight (log, CSV record, folder or Flight) and its truth, the truth defaulting to
    the flight's own on-vehicle anemometer; the truth as a Flight with ``wind_truth``."""
    from windcli.compare.core import read_truth
    from windcli.compare.onvehicle import has_vehicle_anemometer
    from windcli.ingest import load

    fl = hover_log if isinstance(hover_log, Flight) else load(hover_log)
    path = fl.meta.source_path or str(hover_log)
    if truth_log is None:
        if "wind_truth" not in fl and not has_vehicle_anemometer(fl):
            raise CalibrationError(
                f"{path}: no truth given (--truth) and the flight carries no anemometer of its "
                f"own (streams: {', '.join(fl.streams) or 'none'})"
            )
        truth_log = fl
    tf = read_truth(truth_log, mount_deg=mount_deg, lever_arm=lever_arm)
    if "wind_truth" not in tf:
        raise CalibrationError(
            f"{tf.meta.source_path or truth_log}: holds no wind truth (no wind_truth stream or "
            "on-vehicle anemometer; streams: "
            f"{', '.join(tf.streams) or 'none'})"
        )
    return fl, tf


def _align(fl: Flight, tf: Flight, clock_offset: float | None):
    """The truth on the flight's clock (:func:`windcli.compare.align.align_truth`); a clock
    that cannot be related is a CalibrationError naming the file at fault."""
    from windcli.compare.align import ClockError

    try:
        return align_truth(fl, tf, clock_offset)
    except ClockError as e:
        who = fl if e.side == "flight" else tf
        raise CalibrationError(
            f"{who.meta.source_path or e.side}: {str(e).replace('--offset', '--clock-offset')}"
        ) from None


def _euler(att) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw (rad) of an attitude stream given as Euler angles or a quaternion."""
    if all(c in att for c in ("roll", "pitch", "yaw")):
        return tuple(np.asarray(att[c], float) for c in ("roll", "pitch", "yaw"))
    from windcli.geometry import quat_to_euler

    q = np.stack([np.asarray(att[f"q{c}"], float) for c in "wxyz"], -1)
    e = np.asarray(quat_to_euler(q))
    return e[..., 0], e[..., 1], e[..., 2]


#: winds below this speed (m/s) are left out of the tilt map's direction error (the tilt
#: azimuth of a calm is noise)
TILT_DIRECTION_MIN_SPEED = 1.5


def calibrate_tilt(
    flight_log,
    truth_log=None,
    name: str | None = None,
    clock_offset: float | None = None,
    start: float | None = None,
    end: float | None = None,
    plot_dir=None,
    mount_deg=(0.0, 0.0, 0.0),
    lever_arm=(0.0, 0.0, 0.0),
    progress=None,
) -> Calibration:
    """The static tilt map alone (paper 001's baseline) from attitude and a wind truth.

    For records without motors, battery or IMU (a DJI/AirData CSV, 1 Hz tilt tables): the
    wind speed is fitted as a function of the tilt (:func:`windcli.models.tilt.fit_tilt_map`,
    the form of least 5-block cross-validated error), over the hover (:func:`detect_hover`
    on the GPS height where there is one, else the whole overlap with the truth, or
    ``start``..``end``). The map assumes a hover: the tilt balances the drag of the wind
    alone. Reported in ``validation.tilt``: the speed error in-sample and cross-validated,
    the direction error of the tilt azimuth (no fitted parameter) and the vector error.

    Parameters are those of :func:`calibrate`; ``truth_log`` None takes the flight's own
    on-vehicle anemometer. The result has no thrust, drag or mass (:attr:`Calibration.tilt_only`):
    ``estimate`` runs only the ``static`` filter with it.
    """
    (progress or (lambda what: None))("reading the record and the truth")
    fl, tf = _inputs(flight_log, truth_log, mount_deg, lever_arm)
    path = fl.meta.source_path or str(flight_log)
    att = fl["attitude"] if "attitude" in fl else None
    if att is None or not (
        all(c in att for c in ("roll", "pitch", "yaw")) or all(f"q{c}" in att for c in "wxyz")
    ):
        raise CalibrationError(
            f"{path}: the tilt map needs the attitude (roll, pitch, yaw or a quaternion); the "
            f"record has {', '.join(fl.streams) or 'no stream'}"
        )
    warnings: list[str] = []
    t = np.asarray(att.t, float)
    roll, pitch, yaw = _euler(att)
    aligned = _align(fl, tf, clock_offset)
    w = aligned.at(t)
    g = fl["gps"] if "gps" in fl else None
    seg_how = "given"
    if start is None or end is None:
        h = None
        if g is not None and "vel_d" in g and ("pos_d" in g or "alt" in g):
            h = -g["pos_d"] if "pos_d" in g else g["alt"]
        if h is not None:
            h0, h1 = detect_hover(g.t, h, g["vel_d"])
            seg_how = "hover detected on the GPS height"
        else:
            h0, h1 = -math.inf, math.inf
            seg_how = "whole record (no GPS height and vertical speed to find the hover)"
            warnings.append(f"tilt map fitted on the {seg_how}: give --start/--end for the hover")
        start = h0 if start is None else start
        end = h1 if end is None else end
    tilt = tilt_angle(roll, pitch)
    speed = np.hypot(w[:, 0], w[:, 1])
    use = (t >= start) & (t <= end) & np.isfinite(tilt) & np.isfinite(speed)
    use &= np.isfinite(yaw)
    if use.sum() < 5 * CV_FOLDS:
        raise CalibrationError(
            f"{path}: only {int(use.sum())} attitude samples with a truth value in "
            f"{start:.1f}..{end:.1f} s (check the clocks: --clock-offset)"
        )
    if g is not None and "vel_n" in g and "vel_e" in g:
        vg = np.hypot(interpolate(g.t, g["vel_n"], t), interpolate(g.t, g["vel_e"], t))[use]
        if np.isfinite(vg).any() and np.nanpercentile(vg, 95) > 1.0:
            warnings.append(
                f"the vehicle moved at up to {np.nanpercentile(vg, 95):.1f} m/s (95 %) over "
                "the samples: the tilt map assumes a hover, its speed is biased where it flew"
            )
    try:
        tm = fit_tilt_map(tilt[use], speed[use], k=CV_FOLDS)
    except ValueError as e:
        raise CalibrationError(f"{path}: tilt map not fitted: {e}") from None
    wn, we = tm.wind(roll[use], pitch[use], yaw[use])
    err = np.column_stack([wn - w[use, 0], we - w[use, 1]])
    strong = speed[use] > TILT_DIRECTION_MIN_SPEED
    d_err = np.angle(np.exp(1j * (np.arctan2(we, wn) - np.arctan2(w[use, 1], w[use, 0]))))
    validation = {
        "tilt": {
            "samples": int(use.sum()),
            "speed_rmse": float(tm.rms),
            "speed_cv_rmse": float(tm.cv_rmse[tm.form]),
            "direction_rmse_deg": float(np.degrees(np.sqrt(np.mean(d_err[strong] ** 2))))
            if strong.any()
            else math.nan,
            "direction_min_speed": TILT_DIRECTION_MIN_SPEED,
            "vector_rmse": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))),
            "wind_speed_p5_p95": [float(v) for v in np.percentile(speed[use], [5, 95])],
        }
    }
    source = {
        "hover_log": path,
        "hover_sha256": fl.meta.source_sha256,
        "truth_log": tf.meta.source_path or str(truth_log or path),
        "truth_sha256": tf.meta.source_sha256,
        "clock_offset": float(clock_offset or 0.0),
        "truth_shift": float(aligned.shift),
        "segment": [float(t[use][0]), float(t[use][-1])],
        "segment_how": seg_how,
        "samples": int(use.sum()),
    }
    cal = Calibration(
        name=name or Path(path).stem,
        mass=None,
        thrust=None,
        drag=None,
        tilt_map=tm,
        source=source,
        warnings=warnings,
        samples={"t": t[use], "tilt": tilt[use], "wind_speed": speed[use]},
        method={"fit": "tilt map only (attitude and wind truth)"},
        validation=validation,
    )
    if plot_dir is not None:
        plot_calibration(cal, plot_dir)
    return cal


def _physical(cal: Calibration, path: str) -> None:
    """Refuse a fit that ``read_toml`` would refuse (:func:`windcli.validate.calibration`:
    drag that does not oppose the air, a thrust model without finite coefficients), with
    the usual causes, instead of writing it."""
    from windcli import validate

    try:
        validate.calibration(cal.to_dict(), "", CalibrationError)
    except CalibrationError as e:
        raise CalibrationError(
            f"{path}: the fitted model is not physical ({e}); this is what a truth on the "
            "wrong clock gives (check --clock-offset) or a segment that is not a steady hover "
            "(--start/--end)"
        ) from None


#: the accelerometer bias change of :func:`_bias_sensitivity`, m/s^2: a MEMS accelerometer's
#: repeatability from one power-up (and temperature) to the next, after its calibration
BIAS_REFERENCE = 0.05


#: deg of heading a calibration hover should cover (:meth:`Calibration.table`'s advice,
#: :func:`heading_warning`): on realistic simulated vehicles (tuning seeds 0-15, IEKF north /
#: east m/s) a calibration turning at 1 deg/s took one-heading test hovers from 0.757 / 0.431
#: to 0.604 / 0.375, and test hovers turning at 6 deg/s reach 0.435 / 0.384 after it but
#: 0.900 / 0.742 after a one-heading calibration
HEADING_SPAN = 180.0


def _bias_sensitivity(drag: DragModel, mass: float, v_r: np.ndarray) -> dict:
    """How far an accelerometer bias the calibration cannot know moves the wind.

    The filters find the air-relative velocity from the drag the accelerometer measures
    (eq. 5): a bias ``db`` (body) is read as ``m db`` of drag, i.e. ``dv_r = m J^-1 db`` with
    ``J = d f_d / d v_r`` at the hover's median ``v_r``. The calibration hover's own bias is
    in ``d0``; a test flight's (another power-up) is not, hence this figure per
    :data:`BIAS_REFERENCE` m/s^2 on each body axis alone (m/s)."""
    v0 = np.median(v_r, axis=0)
    J = np.empty((3, 3))
    for j in range(3):  # central differences of the fitted drag (any form)
        e = np.zeros(3)
        e[j] = 1e-3
        J[:, j] = (drag.force(v0 + e) - drag.force(v0 - e)) / 2e-3
    try:
        S = mass * np.linalg.inv(J) * BIAS_REFERENCE
    except np.linalg.LinAlgError:
        return {}
    return {
        "bias": BIAS_REFERENCE,
        "at_v_r": [float(x) for x in v0],
        "dv_r_per_axis": [float(np.linalg.norm(S[:, j])) for j in range(3)],
        "units": "m/s of air-relative velocity for a bias of `bias` m/s^2 on body x, y, z",
    }


def _validation(fits: dict, cv_sets: dict, v_r: np.ndarray, thrust_target) -> dict:
    """Time-block cross-validated errors of each fit and the air-relative speeds covered."""
    from windcli.models.fit import kfold

    out: dict[str, Any] = {
        "method": f"{CV_FOLDS} contiguous time blocks, each predicted by the fit on the others",
        "fits": {},
    }
    for k, (X, y) in cv_sets.items():
        try:
            cv = kfold(X, y, CV_FOLDS)
        except ValueError:
            continue
        out["fits"][k] = {"cv_rms": cv["rms"], "cv_r2": cv["r2"], "rms": fits[k].rms}
    if thrust_target == "accel" and "thrust" in out["fits"]:
        out["fits"]["thrust"]["note"] = "jointly with the vertical drag (one fit)"
    vh = np.hypot(v_r[:, 0], v_r[:, 1])
    out["airspeed"] = {
        "horizontal_p5_p95": [float(x) for x in np.percentile(vh, [5, 95])],
        "horizontal_max": float(np.max(vh)),
        "vertical_abs_p95": float(np.percentile(np.abs(v_r[:, 2]), 95)),
        "span_xy": [float(np.subtract(*np.percentile(v_r[:, a], [95, 5]))) for a in (0, 1)],
        "units": "m/s, body axes",
    }
    return out


def extrapolation_warning(cal: Calibration, est) -> str | None:
    """A warning when the estimated air-relative speed of a flight (95th percentile of the
    horizontal speed) exceeds :data:`EXTRAPOLATION_FACTOR` times the calibration hover's, else
    None. ``est`` is a filter's estimates (``vr_x/vr_y``, or ground velocity minus wind)."""
    rng = (getattr(cal, "validation", None) or {}).get("airspeed")
    if not rng:
        return None
    if "vr_x" in est and "vr_y" in est:
        vh = np.hypot(est["vr_x"], est["vr_y"])
    elif all(c in est for c in ("vel_n", "vel_e", "wind_n", "wind_e")):
        vh = np.hypot(est["vel_n"] - est["wind_n"], est["vel_e"] - est["wind_e"])
    else:
        return None
    vh = vh[np.isfinite(vh)]
    if len(vh) == 0:
        return None
    top, cal_top = float(np.percentile(vh, 95)), float(rng["horizontal_p5_p95"][1])
    if top <= EXTRAPOLATION_FACTOR * cal_top:
        return None
    return (
        f"the flight's air-relative speed reaches {top:.1f} m/s (95th percentile), "
        f"{100 * (top / cal_top - 1):.0f} % beyond the calibration hover's {cal_top:.1f} m/s: "
        f"the drag model extrapolates (calibrate in a stronger wind or faster flight)"
    )


def heading_warning(cal: Calibration, est) -> str | None:
    """A warning when a flight turns through :data:`HEADING_SPAN` deg or more (the
    estimates' ``yaw``) but its calibration hover kept one heading (its ``[validation]``
    ``heading_span_deg``; older calibrations do not have it: None)."""
    span = (getattr(cal, "validation", None) or {}).get("heading_span_deg")
    if span is None or span >= HEADING_SPAN or "yaw" not in est:
        return None
    turned = angle_span_deg(est["yaw"])
    if turned < HEADING_SPAN:
        return None
    return (
        f"the flight turns through {turned:.0f} deg, its calibration hover kept one heading "
        f"({span:.0f} deg): that calibration's d0 holds the anemometer's north-mark error along "
        "one body axis, which a turning flight sees rotate; calibrate on a turning hover too"
    )


def _shifted(stream, dt: float):
    from windcli.flight import Stream

    cols = dict(stream.columns)
    cols["t"] = stream.t + dt
    return Stream(stream.name, cols, stream.units, stream.attrs)


# ----------------------------------------------------------------------------- plots
def _cv_label(cal: Calibration, key: str) -> str:
    v = (cal.validation or {}).get("fits", {}).get(key)
    return "" if v is None else f", CV RMS {v['cv_rms']:.3g} N (in-sample {v['rms']:.3g})"


def plot_calibration(cal: Calibration, folder) -> list[Path]:
    """PNGs of measured vs fitted thrust, tilt map and drag into ``folder``; the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    s = cal.samples
    out = []
    if "thrust_measured" in s:
        fig, ax = plt.subplots(figsize=(6, 5))
        r = s["rising"]
        ax.plot(s["thrust_measured"][r], s["f_c"][r], ".", ms=2, label="fitted samples")
        ax.plot(s["thrust_measured"][~r], s["f_c"][~r], ".", ms=2, label="below vertex")
        lim = [np.nanmin(s["f_c"]), np.nanmax(s["f_c"])]
        ax.plot(lim, lim, "k-", lw=0.8)
        ax.set_xlabel("measured thrust (N)")
        ax.set_ylabel("eq. 34 fitted thrust (N)")
        ax.set_title(f"{cal.name}: thrust{_cv_label(cal, 'thrust')}")
        ax.legend()
        p = folder / f"{cal.name}_thrust.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        out.append(p)
    if cal.tilt_map is not None and "tilt" in s:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        ax.plot(np.degrees(s["tilt"]), s["wind_speed"], ".", ms=2, label="truth")
        grid = np.linspace(0.0, float(np.nanmax(s["tilt"])), 100)
        ax.plot(np.degrees(grid), cal.tilt_map.speed(grid), "k-", lw=1.2, label="map")
        ax.set_xlabel("tilt (deg)")
        ax.set_ylabel("horizontal wind speed (m/s)")
        cv = cal.tilt_map.cv_rmse.get(cal.tilt_map.form, math.nan)
        ax.set_title(f"{cal.name}: tilt map {cal.tilt_map.form}, CV RMS {cv:.2f} m/s")
        ax.legend()
        p = folder / f"{cal.name}_tilt.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        out.append(p)
    if cal.drag is None:
        return out
    fig, axs = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    fit = cal.drag.force(s["v_r"])
    for i, ax in enumerate(axs):
        ax.plot(s["v_r"][:, i], s["f_d"][:, i], ".", ms=2, label="measured")
        o = np.argsort(s["v_r"][:, i])
        ax.plot(s["v_r"][o, i], fit[o, i], ".", ms=1, label="model")
        ax.set_xlabel(f"v_r {'xyz'[i]} (m/s)")
        ax.set_ylabel(f"f_d {'xyz'[i]} (N)")
        ax.set_title(_cv_label(cal, f"drag_{'xyz'[i]}").strip(", ") or None, fontsize=9)
        ax.legend()
    fig.suptitle(f"{cal.name}: drag ({cal.drag.form})")
    p = folder / f"{cal.name}_drag.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    out.append(p)
    return out


# ----------------------------------------------------------------------------- TOML
def _toml_key(k: str) -> str:
    k = str(k)
    if k and all(c.isalnum() or c in "_-" for c in k):
        return k
    return _toml_str(k)


def _toml_str(s: str) -> str:
    out = ['"']
    for c in s:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    out.append('"')
    return "".join(out)


def _toml_value(v) -> str:
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        x = float(v)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(d: dict, header: str = "") -> str:
    """A nested dict as TOML (tables for dicts, arrays for lists; None values are left out)."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []

    def emit(table: dict, path: list[str]):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) and v is not None}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        if path and (scalars or not subs):
            if lines:
                lines.append("")
            lines.append("[" + ".".join(_toml_key(p) for p in path) + "]")
        for k, v in scalars.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs.items():
            emit(v, [*path, k])

    emit(d, [])
    return "\n".join(lines) + "\n"


def write_toml(cal: Calibration, path=None) -> Path:
    """Write ``cal`` as TOML (default ``calibration/NAME.toml``), atomically; returns the path."""
    path = Path(path) if path is not None else Path("calibration") / f"{cal.name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    text = dumps_toml(
        cal.to_dict(),
        header=f"windcli calibration of {cal.name}\nwritten by windcli.calibrate.write_toml",
    )
    return atomic_write(path, text)


def read_toml(path) -> Calibration:
    """Read a calibration TOML written by :func:`write_toml` (or by hand, same tables).

    Every mistake in the file is one :class:`CalibrationError` line naming it: not found, a
    folder, unreadable, not TOML, or a model value of the wrong type, shape, sign or range
    (:func:`windcli.validate.calibration`: a mass in (0, 1000) kg, eq. 34's normalisation
    stds > 0, drag coefficients >= 0 with drag on body x and y ...), checked before any
    filter runs on it.
    """
    import tomllib

    from windcli import validate

    p = Path(path)
    if p.is_dir():
        tomls = ", ".join(str(q) for q in sorted(p.glob("*.toml"))[:5]) or "none there"
        raise CalibrationError(
            f"{p}: is a folder, not a calibration file; give one TOML file (in it: {tomls})"
        )
    try:
        with open(p, "rb") as f:
            d = tomllib.load(f)
    except FileNotFoundError:
        raise CalibrationError(
            f"{p}: calibration file not found (make one with windcli calibrate)"
        ) from None
    except OSError as e:
        raise CalibrationError(f"{p}: cannot be read ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{p}: not a valid TOML file ({e})") from None
    validate.calibration(d, f"{p}: ", CalibrationError)
    try:
        return Calibration.from_dict(d)
    except (KeyError, TypeError, ValueError) as e:
        raise CalibrationError(f"{p}: not a windcli calibration ({e})") from None
