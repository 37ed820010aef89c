"""Filter health: windowed gate rejection rates and NIS ratios from the kernel outputs.

Every kernel returns, for each measurement update it attempted, its kind code, its row in the
measurement array (hence its time), its normalised innovation squared (NIS) and whether the
gate accepted it (``KERNEL_OUTPUTS`` of :mod:`windcli.filters.runner`). :func:`assess` turns
those into a ``health`` bit column at the output rows, a report for
``attrs["health"]`` and one warning line per episode. It is the runner's job, the same for every
filter (:func:`windcli.filters.runner.run` calls :func:`assess_kernel`); a filter module
may only declare ``HEALTH_HINTS = {kind: "what to try"}`` for its warnings.

Statistics, per measurement kind over a centred sliding window of ``window`` s (20 s) around
each output row (offline: the rows before and after count alike, so a step from good to bad
flags near where it happens):

* the gate **rejection rate** of the attempted updates;
* the **mean NIS / dim** of all attempted updates, accepted or not (a filter rejecting
  everything has fine accepted NIS); each update's NIS/dim counts at most ``nis_cap`` (10), so
  that one gated outlier cannot raise a window on its own (it adds at most cap/n);
* for the position kinds (``gps_pos``): the time since the last **accepted** update.

Bits of the ``health`` column (0 = healthy):

=====  ======================================================================================
bit    meaning
=====  ======================================================================================
1      a kind's gate rejects more than ``max_rejected`` (50 %) of its updates in the window
2      a kind's windowed mean NIS/dim exceeds ``max_nis_ratio`` (3)
4      no accepted position update (``gps_pos``) for more than ``max_position_gap`` (5 s):
       dead reckoning
=====  ======================================================================================

Thresholds (why a consistent filter never trips them). For a consistent filter the
innovations are white and Gaussian with the covariance the filter predicts, so the NIS of one
update of dimension ``d`` is chi2(d) and the sum over the ``n`` updates of a window is
chi2(n d): the window mean of NIS/dim is chi2(n d) / (n d), mean 1, standard deviation
sqrt(2 / (n d)). With at least ``min_updates`` = 10 updates *and* ``min_dof`` = 30 degrees of
freedom (n d >= 30) in the window, P(chi2(30)/30 > 3) = 6.6e-8, and at typical rates far less
(1 Hz GPS, d = 3: n d = 60 in 20 s, 6.4e-14; 2 Hz: 8e-26; a 20 Hz scalar: 400 dof, ~1e-80), so
3 is astronomically unlikely under consistency, yet a real fault crosses it: innovations
sqrt(3) = 1.7 times larger than the filter believes (a pitot reading 25 % low drives the
MEKF's GPS velocity NIS/dim to hundreds, tests/test_health.py). Capping each NIS/dim at 10
only lowers the mean, so the bound still holds; real innovations are heavier-tailed than the
ideal and correlated in time (the margin of 3 against 1 covers that). The gates reject a
consistent update with probability 1e-4 (fixed-wing) or 1e-6 (multirotor); even a realistic
1 % gives P(> 50 % of >= 10 updates rejected) = 2e-10. A GPS fix every 0.2-1 s makes 5 s
without an accepted position (5-25 missed fixes) an outage or a locked-out gate, never chance.

**Plausibility** (:func:`plausibility`, a stop, not a flag): a filter whose estimate leaves
the physically possible has diverged even while every number is finite: a wind faster than
``max_wind_speed`` (60 m/s: hurricane force is 33 m/s, no small UAV flies in it), an
air-relative speed above ``max_air_speed`` (100 m/s, beyond the fastest small fixed-wing
UAVs), or a position innovation above ``max_position_innovation`` (1 km: metres for a GPS)
on an accepted update, or on every update for more than ``max_position_gap`` s (a GPS that
jumped and stayed; a single glitch the gate rejects is not divergence). The runner raises
:class:`~windcli.filters.runner.FilterDiverged` with the time, as for a non-finite state: a
calibration with an infinite mass or no drag, or a GPS jump of 1000 km, ends with that line
instead of winds of thousands of m/s and exit code 0. Filters without a loop (``static``,
``triangle``) compute each row from that row's data: a glitch there is one bad row, not a
run-away, and is not checked.

Episodes: each (kind, bit) stretch of flagged rows; stretches less than ``merge_gap`` s
(default: the window) apart are merged into one episode and the rows between them flagged too,
so a blinking fault is one episode and one warning. The reported ``value`` is the statistic
over the episode's own updates (rejection rate, mean NIS/dim) or its longest position gap (s);
``peak`` the largest windowed value (the NIS one uncapped).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from windcli import validate

REJECTING = 1  #: bit: a kind's gate rejects more than max_rejected of its updates
NIS_HIGH = 2  #: bit: a kind's windowed mean NIS/dim above max_nis_ratio
NO_POSITION = 4  #: bit: no accepted position update for more than max_position_gap

BITS = {
    REJECTING: "a kind's gate rejects more than {max_rejected:.0%} of its updates in the window",
    NIS_HIGH: "a kind's windowed mean NIS/dim exceeds {max_nis_ratio:g} (1 when consistent)",
    NO_POSITION: "no accepted position update for more than {max_position_gap:g} s "
    "(dead reckoning)",
}
REASONS = {REJECTING: "rejected", NIS_HIGH: "nis", NO_POSITION: "no_position"}
#: short names of the bits (summaries, --strict)
FLAG_NAMES = {REJECTING: "rejecting", NIS_HIGH: "NIS high", NO_POSITION: "no GPS position"}

#: what to try, per measurement kind, when the filter module has no HEALTH_HINTS entry
GENERIC_HINTS = {
    "pitot": "a pitot reading low or high (a scale error, a blocked or misplaced probe) or "
    "noisier than pitot_std says: try a larger pitot_std or use_pitot = false in --config, or "
    'a filter model with an airspeed scale state (mekf\'s default model = "realistic")',
    "alpha": "an angle-of-attack vane offset or misalignment: check the vane calibration, try a "
    "larger alpha_std or use_alpha = false in --config",
    "beta": "a sideslip vane offset or misalignment: check the vane calibration, try a larger "
    "beta_std or use_beta = false in --config",
    "gps_pos": "GPS latency or a wrong GPS noise: check the GPS time stamps, try a larger "
    "gps_pos_std in --config",
    "gps_vel": "GPS latency or a wrong GPS noise: check the GPS time stamps, try a larger "
    "gps_vel_std in --config",
    "mag": "magnetic interference (motor currents) or an uncalibrated magnetometer: calibrate "
    "it, or try a larger mag_std or use_mag = false in --config",
    "baro": "a barometer drift (temperature, dynamic pressure at speed): try a larger baro_std "
    "or use_baro = false in --config",
    "accel": "the drag/thrust calibration does not fit this flight (payload, propellers, "
    "battery): re-run windcli calibrate on a hover of this vehicle, or try a larger accel_std "
    "in --config",
}
GENERIC_HINT = (
    "the filter's model or noise settings do not fit this flight: check the sensor, and the "
    "filter's noise settings in --config"
)
AIRSPEED_KINDS = ("airspeed", "airdata", "pitot_airspeed")
OUTAGE_HINT = (
    "a GPS outage or no 3-D fix (no update in the log then): the position and the wind drift; "
    "check the gps stream (windcli info)"
)
LOCKED_OUT_HINT = (
    "the gate rejected every update then: the filter has locked itself out (see its rejection "
    "warning)"
)
#: kinds that measure the air-relative velocity
AIR_KINDS = ("pitot", "alpha", "beta", *AIRSPEED_KINDS)
GPS_VS_AIR_HINT = (
    "the GPS disagrees with the air data the filter trusts: a pitot reading low or high (a "
    "scale error) or a vane offset, else GPS latency or a wrong GPS noise: rerun with "
    "use_pitot = false (or use_alpha / use_beta = false) in --config, or with a filter model "
    'with an airspeed scale state (mekf\'s default model = "realistic", not "paper"); check '
    "the GPS time stamps"
)


@dataclass(frozen=True)
class Settings:
    """How :func:`assess` judges health (the module docstring derives the defaults).

    Attributes
    ----------
    window : float
        Length of the centred sliding window, s.
    max_rejected : float
        Flag (bit 1) a kind whose gate rejects more than this fraction of the window's updates.
    max_nis_ratio : float
        Flag (bit 2) a kind whose window mean of NIS/dim exceeds this.
    min_updates : int
        Fewest updates in the window for bits 1 and 2.
    min_dof : int
        Fewest degrees of freedom (updates x dim) in the window for bit 2.
    nis_cap : float
        Each update's NIS/dim counts at most this in the window mean.
    max_position_gap : float
        Flag (bit 4) rows more than this many seconds after the last accepted update of a
        position kind.
    position_kinds : tuple of str
        The position-type aiding kinds.
    merge_gap : float or None
        Flag stretches of one kind and bit closer than this (s) merge into one episode
        (None: the window).
    max_wind_speed : float
        A wind estimate faster than this (m/s, 3-D) stops the filter as diverged.
    max_air_speed : float
        An air-relative speed faster than this (m/s) stops the filter as diverged.
    max_position_innovation : float
        A position innovation longer than this (m) on an accepted update, or on every update
        for more than ``max_position_gap`` s, stops the filter as diverged.

    Every field is checked by :mod:`windcli.validate` (from its type; ``window`` > 0 by
    :attr:`RANGES`): a :class:`~windcli.validate.SettingsError` (a ValueError) otherwise.
    """

    #: ranges that differ from windcli.validate's name conventions
    RANGES: ClassVar[dict] = {"window": validate.POSITIVE}

    window: float = 20.0
    max_rejected: float = 0.5
    max_nis_ratio: float = 3.0
    min_updates: int = 10
    min_dof: int = 30
    nis_cap: float = 10.0
    max_position_gap: float = 5.0
    position_kinds: tuple[str, ...] = ("gps_pos",)
    merge_gap: float | None = None
    max_wind_speed: float = 60.0
    max_air_speed: float = 100.0
    max_position_innovation: float = 1000.0

    def __post_init__(self):
        validate.check_config(self, "health setting ")


@dataclass
class Health:
    """What :func:`assess` returns.

    Attributes
    ----------
    column : ndarray of int32
        The ``health`` bits at each output row (0 = healthy).
    report : dict
        JSON-ready, for ``attrs["health"]``: ``healthy_fraction``, ``kinds`` (per kind:
        ``updates``, ``rejection_rate``, ``mean_nis_per_dim``, ``flagged_fraction``),
        ``episodes`` (``kind``, ``reason``, ``bit``, ``t_start``, ``t_end``, ``value``,
        ``peak``), ``bits`` (their meanings) and ``settings``.
    warnings : list of str
        One line per episode, naming the filter, the kind, the time span and what to try.
    """

    column: np.ndarray
    report: dict[str, Any]
    warnings: list[str] = field(default_factory=list)


def hint(kind: str, hints: dict[str, str] | None = None, kinds: tuple[str, ...] = ()) -> str:
    """What to try when ``kind`` is rejected or inconsistent: the filter's own hint, else a
    generic one (airspeed-like kinds get the pitot one; GPS kinds of a filter that also takes
    air data, one naming the pitot too: a pitot reading low drags the velocity away from
    the GPS, which the gate then rejects)."""
    if hints and kind in hints:
        return hints[kind]
    if kind.startswith("gps_") and any(k in AIR_KINDS for k in kinds):
        return GPS_VS_AIR_HINT
    if kind in GENERIC_HINTS:
        return GENERIC_HINTS[kind]
    if kind in AIRSPEED_KINDS:
        return GENERIC_HINTS["pitot"]
    return GENERIC_HINT


def _window_sums(tm: np.ndarray, values: list[np.ndarray], t: np.ndarray, half: float):
    """Per row time in ``t``: the count of ``tm`` in [t - half, t + half] and the sums of each
    of ``values`` over those samples (cumulative sums, O(n log n))."""
    lo = np.searchsorted(tm, t - half, side="left")
    hi = np.searchsorted(tm, t + half, side="right")
    out = [hi - lo]
    for v in values:
        c = np.concatenate([[0.0], np.cumsum(v, dtype=np.float64)])
        out.append(c[hi] - c[lo])
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of ``mask`` (stop exclusive)."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def merge_runs(t: np.ndarray, mask: np.ndarray, gap: float) -> list[tuple[int, int]]:
    """The runs of ``mask`` with those less than ``gap`` s apart merged: (start, stop) pairs."""
    merged: list[list[int]] = []
    for s, e in _runs(mask):
        if merged and t[s] - t[merged[-1][1] - 1] < gap:
            merged[-1][1] = e
        else:
            merged.append([s, e])
    return [(s, e) for s, e in merged]


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _fmt_t(x: float) -> str:
    return f"{x:.1f} s"


def assess(
    t: np.ndarray,
    kinds: tuple[str, ...],
    dims: tuple[int, ...],
    meas_kind: np.ndarray,
    meas_t: np.ndarray,
    nis: np.ndarray,
    accepted: np.ndarray,
    settings: Settings | None = None,
    hints: dict[str, str] | None = None,
    filter_name: str = "filter",
) -> Health:
    """Health of one filter run from its attempted updates (see the module docstring).

    Parameters
    ----------
    t
        Output row times (s, increasing).
    kinds, dims
        The filter's measurement kinds (code = position + 1) and their dimensions.
    meas_kind, meas_t, nis, accepted
        Per attempted update: kind code, time (s), NIS, 1 accepted / 0 rejected by the gate.
    settings
        Thresholds and window (defaults: :class:`Settings`).
    hints
        Kind -> what to try (the filter module's ``HEALTH_HINTS``).
    filter_name
        Names the filter in the warnings.
    """
    st = settings or Settings()
    t = np.asarray(t, dtype=np.float64)
    meas_kind = np.asarray(meas_kind)
    meas_t = np.asarray(meas_t, dtype=np.float64)
    nis = np.asarray(nis, dtype=np.float64)
    accepted = np.asarray(accepted)
    n_rows = len(t)
    half = st.window / 2.0
    merge = st.window if st.merge_gap is None else st.merge_gap
    column = np.zeros(n_rows, np.int32)
    kinds_report: dict[str, dict[str, Any]] = {}
    episodes: list[dict[str, Any]] = []
    per_kind_flag: dict[str, np.ndarray] = {}

    def episode(kind, bit, flagged, stat, value_of, tm, acc):
        for s, e in merge_runs(t, flagged, merge):
            column[s:e] |= bit
            per_kind_flag[kind][s:e] = True
            t0, t1 = float(t[s]), float(t[e - 1])
            peak = stat[s:e]
            peak = peak[np.isfinite(peak)]
            a, b = np.searchsorted(tm, t0, "left"), np.searchsorted(tm, t1, "right")
            episodes.append(
                {
                    "kind": kind,
                    "reason": REASONS[bit],
                    "bit": bit,
                    "t_start": t0,
                    "t_end": t1,
                    "value": _num(value_of(t0, t1)),
                    "peak": _num(peak.max()) if peak.size else None,
                    "updates": int(b - a),
                    "accepted": int(acc[a:b].sum()),
                }
            )

    for code, (kind, dim) in enumerate(zip(kinds, dims, strict=True), start=1):
        m = meas_kind == code
        order = np.argsort(meas_t[m], kind="stable")
        tm = meas_t[m][order]
        x = nis[m][order] / float(dim)
        acc = accepted[m][order] == 1
        rej = ~acc
        fin = np.isfinite(x)
        n = int(m.sum())
        kinds_report[kind] = {
            "dim": int(dim),
            "updates": n,
            "rejection_rate": _num(rej.mean()) if n else None,
            "mean_nis_per_dim": _num(x[fin].mean()) if fin.any() else None,
            "flagged_fraction": 0.0,
        }
        per_kind_flag[kind] = np.zeros(n_rows, bool)
        if n and n_rows:
            xc = np.where(fin, np.minimum(x, st.nis_cap), 0.0)
            xr = np.where(fin, x, 0.0)
            cnt, nrej, nfin, sc, sr = _window_sums(
                tm, [rej.astype(float), fin.astype(float), xc, xr], t, half
            )
            with np.errstate(invalid="ignore", divide="ignore"):
                rate = nrej / cnt
                mean_c = sc / nfin
                mean_r = sr / nfin
            enough = cnt >= st.min_updates
            enough_nis = (nfin >= st.min_updates) & (nfin * dim >= st.min_dof)

            # tm is sorted: an episode's updates are one slice (searchsorted, not a mask
            # over the whole flight per episode, which grew as episodes x updates)
            def rate_in(t0, t1, tm=tm, rej=rej):
                a, b = np.searchsorted(tm, t0, "left"), np.searchsorted(tm, t1, "right")
                return rej[a:b].mean() if b > a else math.nan

            def nis_in(t0, t1, tm=tm, x=x, fin=fin):
                a, b = np.searchsorted(tm, t0, "left"), np.searchsorted(tm, t1, "right")
                sel = x[a:b][fin[a:b]]
                return sel.mean() if sel.size else math.nan

            bad_rate = enough & (rate > st.max_rejected)
            bad_nis = enough_nis & (mean_c > st.max_nis_ratio)
            episode(kind, REJECTING, bad_rate, rate, rate_in, tm, acc)
            episode(kind, NIS_HIGH, bad_nis, mean_r, nis_in, tm, acc)
        if kind in st.position_kinds and n_rows:
            ta = tm[acc]
            last = np.full(n_rows, t[0])
            if ta.size:
                j = np.searchsorted(ta, t, side="right") - 1
                last = np.where(j >= 0, ta[np.clip(j, 0, None)], t[0])
            since = t - last

            def longest(t0, t1, ta=ta):
                """The longest interval without an accepted update around [t0, t1]."""
                i = np.searchsorted(ta, t0, "right")  # ta[:i] <= t0
                j = np.searchsorted(ta, t1, "right")  # ta[j:] > t1
                prev = ta[i - 1] if i else t[0]
                nxt = ta[j] if j < ta.size else t1
                edges = np.concatenate([[prev], ta[i:j][ta[i:j] < nxt], [nxt]])
                return float(np.max(np.diff(edges)))

            episode(kind, NO_POSITION, since > st.max_position_gap, since, longest, tm, acc)

    for kind, f in per_kind_flag.items():
        kinds_report[kind]["flagged_fraction"] = float(f.mean()) if n_rows else 0.0
    episodes.sort(key=lambda e: (e["t_start"], e["bit"]))
    healthy = float(np.mean(column == 0)) if n_rows else 1.0
    report = {
        "healthy_fraction": healthy,
        "kinds": kinds_report,
        "episodes": episodes,
        "bits": {str(b): text.format(**asdict(st)) for b, text in BITS.items()},
        "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(st).items()},
    }
    warnings = [episode_warning(filter_name, e, st, hints, kinds) for e in episodes]
    return Health(column, report, warnings)


def episode_warning(
    filter_name: str,
    ep: dict[str, Any],
    settings: Settings | None = None,
    hints: dict[str, str] | None = None,
    kinds: tuple[str, ...] = (),
) -> str:
    """The one warning line of an episode: filter, kind, what, when, and what to try
    (``hints``: the filter's ``HEALTH_HINTS``; ``kinds``: its measurement kinds)."""
    st = settings or Settings()
    kind, span = ep["kind"], f"from {_fmt_t(ep['t_start'])} to {_fmt_t(ep['t_end'])}"
    v, pk = ep["value"], ep["peak"]
    if ep["bit"] == REJECTING:
        what = f"{kind} rejected {100 * (v if v is not None else pk or 0):.0f} % of its updates"
        todo = hint(kind, hints, kinds)
    elif ep["bit"] == NIS_HIGH:
        shown = v if v is not None else pk
        what = f"{kind} innovations too large, mean NIS/dim {_ratio(shown)} (1 when consistent),"
        todo = hint(kind, hints, kinds)
    else:
        longest = f" (longest gap {v:.1f} s: dead reckoning)" if v is not None else ""
        what = f"no accepted {kind} update for more than {st.max_position_gap:g} s{longest}"
        todo = LOCKED_OUT_HINT if ep.get("updates") else OUTAGE_HINT
    return f"{filter_name}: {what} {span}; the estimate is not trustworthy: {todo}"


def _ratio(x) -> str:
    if x is None:
        return "-"
    return f"{x:.1f}" if x < 100 else f"{x:.0f}" if x < 1e5 else f"{x:.1e}"


def update_times(mod, prep, out: dict) -> np.ndarray:
    """The time (s) of each attempted update of a kernel run: column 0 of its row
    (``meas_row``) in ``prep``'s measurement array of its kind."""
    mk = np.asarray(out["meas_kind"])
    mt = np.full(len(mk), np.nan)
    for code, kind in enumerate(mod.MEASUREMENTS, start=1):
        m = mk == code
        a = prep.measurements.get(kind)
        if m.any() and a is not None:
            mt[m] = a[np.asarray(out["meas_row"])[m], 0]
    return mt


def assess_kernel(mod, prep, out: dict, t_rows: np.ndarray, settings=None) -> Health:
    """:func:`assess` on a kernel's outputs (:data:`runner.KERNEL_OUTPUTS`) at the output row
    times ``t_rows``; the update times from :func:`update_times`, the hints from the
    module's ``HEALTH_HINTS``."""
    return assess(
        t_rows,
        tuple(mod.MEASUREMENTS),
        tuple(int(d) for d in mod.MEAS_DIMS),
        np.asarray(out["meas_kind"]),
        update_times(mod, prep, out),
        out["nis"],
        out["accepted"],
        settings,
        getattr(mod, "HEALTH_HINTS", None),
        mod.NAME,
    )


def no_updates() -> Health:
    """The health of a filter without a loop (nothing to check): an empty report."""
    st = Settings()
    return Health(
        np.zeros(0, np.int32),
        {
            "healthy_fraction": 1.0,
            "kinds": {},
            "episodes": [],
            "bits": {str(b): text.format(**asdict(st)) for b, text in BITS.items()},
            "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(st).items()},
            "note": "no measurement updates (no filter loop): nothing to check",
        },
    )


WIND_STATES = ("wind_n", "wind_e", "wind_d")
#: air-relative velocity: body states, else ground velocity minus wind (NED)
AIR_STATES = ("vr_x", "vr_y", "vr_z")
VEL_STATES = ("vel_n", "vel_e", "vel_d")
SPEED_HINT = (
    "a calibration that does not fit the vehicle (mass, drag coefficients) or noise settings "
    "far off: check them; for a flight that really went beyond the limit, raise it in the "
    "health settings"
)
POSITION_HINT = (
    "the GPS jumped (a corrupted or re-initialised position, a wrong origin): check the gps "
    "stream (windcli info) and cut the flight with --start/--end"
)


@dataclass
class Implausible:
    """The first implausible value of a run (:func:`plausibility`).

    Attributes
    ----------
    time : float
        When (s, log clock).
    row : int or None
        The output row (a state check), else None.
    update : int or None
        The index into the kernel's update arrays (an innovation check), else None.
    what : str
        What and by how much, naming the limit's setting.
    hint : str
        What to check.
    """

    time: float
    row: int | None
    update: int | None
    what: str
    hint: str = SPEED_HINT


def _metres(x: float) -> str:
    return f"{x / 1000:.0f} km" if x >= 10_000 else f"{x:.0f} m"


def plausibility(
    states: tuple[str, ...],
    X: np.ndarray,
    t_rows: np.ndarray,
    kinds: tuple[str, ...],
    meas_kind: np.ndarray,
    meas_t: np.ndarray,
    innov: np.ndarray,
    accepted: np.ndarray,
    settings: Settings | None = None,
) -> Implausible | None:
    """The earliest physically impossible value of a finite run, or None (module docstring).

    Parameters
    ----------
    states
        The filter's state names (``wind_n/e/d``; ``vr_x/y/z`` or ``vel_n/e/d``).
    X
        States at the output rows (n_rows, n_states).
    t_rows
        Output row times, s.
    kinds
        The filter's measurement kinds (code = position + 1).
    meas_kind, meas_t, innov, accepted
        Per attempted update: kind code, time (s), innovation (NaN-padded), 1 = accepted.
    settings
        The limits (:class:`Settings`).
    """
    st = settings or Settings()
    col = {n: j for j, n in enumerate(states)}
    X = np.asarray(X, dtype=np.float64)
    t_rows = np.asarray(t_rows, dtype=np.float64)
    found: list[Implausible] = []

    def vec(names):
        return X[:, [col[n] for n in names]] if all(n in col for n in names) else None

    def first_row(speed, limit, what, setting):
        over = np.flatnonzero(np.nan_to_num(speed, nan=0.0) > limit)
        if over.size:
            r = int(over[0])
            found.append(
                Implausible(
                    float(t_rows[r]),
                    r,
                    None,
                    f"{what} {speed[r]:.0f} m/s, beyond the physical limit of {limit:g} m/s "
                    f"({setting})",
                )
            )

    wind = vec(WIND_STATES)
    if wind is not None and len(X):
        first_row(np.linalg.norm(wind, axis=1), st.max_wind_speed, "wind speed", "max_wind_speed")
        air = vec(AIR_STATES)
        if air is None and vec(VEL_STATES) is not None:
            air = vec(VEL_STATES) - wind
        if air is not None:
            first_row(
                np.linalg.norm(air, axis=1), st.max_air_speed, "air-relative speed", "max_air_speed"
            )
    meas_kind = np.asarray(meas_kind)
    innov = np.asarray(innov, dtype=np.float64)
    for code, kind in enumerate(kinds, start=1):
        if kind not in st.position_kinds or innov.ndim != 2 or innov.shape[1] < 3:
            continue
        ix = np.flatnonzero(meas_kind == code)
        if not ix.size:
            continue
        size = np.linalg.norm(np.nan_to_num(innov[ix, :3], nan=0.0), axis=1)
        big = size > st.max_position_innovation
        acc = np.asarray(accepted)[ix] == 1
        tm = np.asarray(meas_t, dtype=np.float64)[ix]
        for s, e in _runs(big):
            took = np.flatnonzero(acc[s:e])
            if took.size:  # the filter took a position kilometres from its own
                k = s + int(took[0])
                what = f"an accepted {kind} update {_metres(size[k])} from the filter's position"
            elif tm[e - 1] - tm[s] > st.max_position_gap:  # the GPS jumped and stayed
                k = s
                what = (
                    f"every {kind} update at least {_metres(size[s:e].min())} from the filter's "
                    f"position for {tm[e - 1] - tm[s]:.0f} s"
                )
            else:  # a glitch the gate rejected
                continue
            found.append(
                Implausible(
                    float(tm[k]),
                    None,
                    int(ix[k]),
                    f"{what} (max_position_innovation {_metres(st.max_position_innovation)})",
                    POSITION_HINT,
                )
            )
            break
    return min(found, key=lambda f: f.time) if found else None
