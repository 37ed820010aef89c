"""The shared filter runner: one event loop contract for every estimator in windcli.filters.

A filter module (``windcli.filters.tekf`` ...) declares

* ``NAME``, ``VEHICLE`` (``multirotor``: needs a calibration; ``fixedwing``: none),
  ``DESCRIPTION``, ``NEEDS`` (stream names), ``MEASUREMENTS`` (kind names, in the
  order of the kind codes 1, 2, ...), ``STATES`` (state column names), a ``Config``
  dataclass;
* ``prepare(flight, calibration, config) -> Prepared`` done vectorised over the log: the
  ``inputs`` (dict of float64 arrays aligned to the input stream, ``inputs["t"]`` its time),
  the ``measurements`` (dict kind -> 2-D float64 array, column 0 the time, then the values),
  ``x0``, ``P0`` and a flat ``params`` array;
* ``kernel(t, kind, index, *inputs, *measurements, x0, P0, params)``, a numba ``@njit``
  function running the whole loop and returning :data:`KERNEL_OUTPUTS`;
* optionally ``estimate(flight, calibration, config) -> dict of columns`` instead of a
  kernel (no loop, e.g. ``static``).

**Schedule** (:func:`build_schedule`): the times of the input samples and of every measurement
row are concatenated and stable-sorted into ``t`` (float64), ``kind`` (int8: 0 = input
sample, k = ``MEASUREMENTS[k-1]``) and ``index`` (int64 row in that array). At equal times a
measurement comes *before* the input sample, so the row recorded at an input time is the
posterior including the measurements stamped at that time (except at the very first input,
which must come first: measurements tied with it are applied just after it and show in the
second row). Events before the first input sample or after the last one are dropped (no
input to propagate with, no row to record in).
The filter propagates between events with the log's own dt (never a constant).

**Output rows** are at the input rate: row ``i`` is the state after processing every event
up to and including input sample ``i`` (propagated to its time). ``nis_<kind>`` holds the NIS
of the update(s) applied since the previous row (the last one when several), NaN where none.

**Health** (:mod:`windcli.filters.health`): from the attempted updates (``meas_kind``,
``nis``, ``accepted`` and the update times) the runner adds a ``health`` bit column (0 =
healthy; 1 = a kind's gate rejects most updates, 2 = a kind's NIS far above its dimension,
4 = no accepted GPS position for a while), ``attrs["health"]`` (rates, NIS, episodes, the
healthy fraction) and one line per episode in ``attrs["warnings"]``, after the warnings of
``prepare`` (``info["warnings"]``, prefixed with the filter name). A module may declare
``HEALTH_HINTS = {kind: "what to try"}`` for those lines.

**Settings**: :func:`run` checks the config against its schema first
(:func:`windcli.validate.check_config`: type, shape, sign, finiteness, range): a bad value is
one :class:`FilterError` line naming the setting and the expected form.

**Divergence**: the kernel stops at the first event leaving a non-finite state or covariance
(or a singular innovation covariance) and reports it; :func:`run` then raises
:class:`FilterDiverged` with the time. Nothing non-finite is ever written out silently. A
finite run that leaves the physically possible (a wind or air-relative speed beyond the
health settings' limits, position innovations of kilometres:
:func:`windcli.filters.health.plausibility`) is stopped the same way, at the time of the
first such value.

**Compilation**: a kernel compiles on its first call on a machine (numba, cached on disk
after); :func:`execute` says so first on stderr, one line with the usual duration
(:data:`COMPILE_SECONDS`), when stderr is a terminal and the kernel is neither compiled in
this process nor in numba's cache (:func:`will_compile`).

**Streams**: a needed stream must have its columns and at least one row where they are all
finite (an all-NaN GPS): else the filter is refused by name (:func:`lacking`) before
``prepare`` runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from windcli import validate
from windcli.errors import WindcliError
from windcli.filters import health as _health
from windcli.filters.health import Settings as HealthSettings
from windcli.flight import Flight, Stream

#: what a kernel returns, in order
KERNEL_OUTPUTS = (
    "X",  # (n_input, nx) state after each input row
    "std",  # (n_input, nx) sqrt(diag P)
    "meas_kind",  # (n_meas,) int8 kind code of each measurement event processed
    "meas_row",  # (n_meas,) int64 index of the measurement in its array
    "meas_out",  # (n_meas,) int64 output row the update falls in
    "nis",  # (n_meas,) normalised innovation squared
    "accepted",  # (n_meas,) int8 1 = applied, 0 = rejected by the gate
    "innov",  # (n_meas, max_dim) innovation, NaN-padded
    "status",  # (3,) float64: diverged flag, event index, time
)


class FilterError(WindcliError, ValueError):
    """A filter cannot run on this flight (missing stream, calibration, bad config)."""


class FilterDiverged(WindcliError, RuntimeError):
    """The filter diverged: its state or covariance became non-finite, or (``what``) its
    estimate left the physically possible; ``time`` is when (s, log clock)."""

    def __init__(
        self,
        filter_name: str,
        time: float,
        event: int,
        detail: str = "",
        what: str = "state or covariance became non-finite",
    ):
        self.filter_name, self.time, self.event = filter_name, time, event
        super().__init__(
            f"filter {filter_name!r} diverged at t = {time:.3f} s (event {event}): "
            f"{what}{'; ' + detail if detail else ''}"
        )


@dataclass
class Schedule:
    """Time-ordered events: ``t`` (s), ``kind`` (int8, 0 = input), ``index`` (int64 row)."""

    t: np.ndarray
    kind: np.ndarray
    index: np.ndarray
    kinds: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.t)

    def counts(self) -> dict[str, int]:
        names = ("input",) + self.kinds
        return {n: int(np.count_nonzero(self.kind == k)) for k, n in enumerate(names)}


@dataclass
class Prepared:
    """What ``prepare`` returns (see the module docstring)."""

    inputs: dict[str, np.ndarray]
    measurements: dict[str, np.ndarray]
    x0: np.ndarray
    P0: np.ndarray
    params: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


def build_schedule(
    t_input: np.ndarray,
    measurement_times: dict[str, np.ndarray],
    kinds: tuple[str, ...],
    start: float | None = None,
    end: float | None = None,
) -> Schedule:
    """Merge the input times and each measurement kind's times into one event schedule.

    Parameters
    ----------
    t_input
        Times of the input (propagation) samples, increasing.
    measurement_times
        Kind name -> times of its rows (increasing). Kinds absent here have no events.
    kinds
        The filter's measurement kinds, in code order (code = position + 1).
    start, end
        Keep only events in ``[start, end]`` (s, log clock).
    """
    t_input = np.asarray(t_input, dtype=np.float64)
    ts, ks, ix, pr = [t_input], [np.zeros(len(t_input), np.int8)], [], []
    ix.append(np.arange(len(t_input), dtype=np.int64))
    pr.append(np.ones(len(t_input), np.int8))  # inputs sort after measurements at ties
    for code, name in enumerate(kinds, start=1):
        tm = measurement_times.get(name)
        if tm is None:
            continue
        tm = np.asarray(tm, dtype=np.float64)
        ts.append(tm)
        ks.append(np.full(len(tm), code, np.int8))
        ix.append(np.arange(len(tm), dtype=np.int64))
        pr.append(np.zeros(len(tm), np.int8))
    t = np.concatenate(ts)
    kind = np.concatenate(ks)
    index = np.concatenate(ix)
    prio = np.concatenate(pr)
    order = np.lexsort((prio, t))  # stable: by t, then measurements before the input
    t, kind, index = t[order], kind[order], index[order]
    keep = np.isfinite(t)
    lo, hi = start, end
    if len(t_input):
        lo = t_input[0] if lo is None else max(lo, t_input[0])
        hi = t_input[-1] if hi is None else min(hi, t_input[-1])
    if lo is not None:
        keep &= t >= lo
    if hi is not None:
        keep &= t <= hi
    sched = Schedule(t[keep], kind[keep], index[keep], tuple(kinds))
    # the first event must be an input sample (a measurement needs an input to propagate with)
    first_in = np.flatnonzero(sched.kind == 0)
    if first_in.size == 0:
        raise FilterError("no input sample inside the requested time range")
    f = int(first_in[0])
    if f > 0:
        # drop measurements before the first input; those tied with it go just after it
        tie = np.flatnonzero(sched.t[:f] == sched.t[f])
        order = np.concatenate([[f], tie, np.arange(f + 1, len(sched.t))]).astype(np.int64)
        sched = Schedule(sched.t[order], sched.kind[order], sched.index[order], sched.kinds)
    return sched


# ----------------------------------------------------------------------------- registry
def _module(name: str):
    from windcli.filters import FILTERS

    if name not in FILTERS:
        raise FilterError(f"unknown filter {name!r}; choose one of {', '.join(FILTERS)}")
    return importlib.import_module(FILTERS[name])


#: the columns a needed stream must have (any one alternative, all of its columns): a
#: stream without them (a CSV record without altitude, an IMU without accelerometers) does
#: not satisfy a filter's NEEDS, so the filter is refused by name instead of failing inside
REQUIRED_COLUMNS: dict[str, tuple[tuple[str, ...], ...]] = {
    "gps": (("lat", "lon", "alt"), ("pos_n", "pos_e", "pos_d")),
    "imu": (tuple(f"{k}_{a}" for k in ("gyro", "accel") for a in "xyz"),),
    "attitude": (("roll", "pitch", "yaw"), ("qw", "qx", "qy", "qz")),
    "mag": (("mag_x", "mag_y", "mag_z"),),
    "battery": (("voltage",),),
    "motors": (("pwm_1",),),
    "airspeed": (("airspeed",),),
}  # air_angles: alpha alone is usable (the fw filters take beta = 0 and say so)


def lacking(flight: Flight, stream: str) -> str | None:
    """Why ``flight`` cannot give ``stream`` to a filter (absent, missing columns, or no
    row where they are all finite), or None when it can."""
    if stream not in flight:
        return stream
    alts = REQUIRED_COLUMNS.get(stream)
    if not alts:
        return None
    cols = flight[stream].columns
    have = [alt for alt in alts if all(c in cols for c in alt)]
    if not have:
        miss = [c for c in alts[0] if c not in cols]
        return f"{stream} (no {', '.join(miss)})"
    for alt in have:
        ok = np.ones(len(flight[stream]), bool)
        for c in alt:
            ok &= np.isfinite(np.asarray(cols[c], dtype=np.float64))
        if ok.any():
            return None
    return f"{stream} (no row with finite {', '.join(have[0])})"


def working_filters(flight: Flight, calibration=None) -> list[str]:
    """Filters whose NEEDS the flight satisfies (streams and their columns)."""
    from windcli.filters import FILTERS

    out = []
    for name in FILTERS:
        mod = importlib.import_module(FILTERS[name])
        if all(lacking(flight, s) is None for s in needs(mod, calibration)):
            out.append(name)
    return out


def needs(mod, calibration=None) -> tuple[str, ...]:
    """Streams a filter needs (``mod.needs(calibration)`` when the calibration matters)."""
    if hasattr(mod, "needs") and calibration is not None:
        return tuple(mod.needs(calibration))
    return tuple(mod.NEEDS)


def check_needs(mod, flight: Flight, calibration=None) -> None:
    """Raise :class:`FilterError` naming the missing streams and the filters that would work."""
    missing = [w for w in (lacking(flight, s) for s in needs(mod, calibration)) if w]
    if missing:
        ok = [f for f in working_filters(flight, calibration) if f != mod.NAME]
        alt = ", ".join(ok) if ok else "none (the flight lacks the streams of every filter)"
        have = ", ".join(flight.streams) or "none"
        raise FilterError(
            f"filter {mod.NAME!r} needs stream(s) {', '.join(missing)} which the flight lacks "
            f"(it has: {have}); filters that would work on it: {alt}"
        )


def flight_sha256(flight: Flight) -> str:
    """The source log's sha256, or a hash of the stream contents when there is none."""
    if flight.meta.source_sha256:
        return flight.meta.source_sha256
    h = hashlib.sha256()
    for name, s in flight.streams.items():
        h.update(name.encode())
        for k, v in s.columns.items():
            h.update(k.encode())
            h.update(np.ascontiguousarray(v).tobytes())
    return h.hexdigest()


# ----------------------------------------------------------------------------- compiling
#: about how long (s) the first compile of each kernel takes (the module that defines it; a
#: cold cache, one core of a 2-core machine, numba 0.68): the figure of the notice
COMPILE_SECONDS = {
    "windcli.filters.quadrotor": 18,  # iekf, ekf
    "windcli.filters.tekf": 7,
    "windcli.filters.mekf": 15,
    "windcli.filters.v_ukf": 38,
    "windcli.filters.va_ukf": 20,  # after v-ukf (the helpers they share compiled once)
    "windcli.filters.se3wind": 15,  # fw-iekf, fw-ekf
    "windcli.filters.fw_ekf_euler": 12,
}


def dispatcher(mod):
    """The numba dispatcher behind ``mod.kernel`` (``mod.kernel_jit`` where the kernel is a
    Python function around it)."""
    return getattr(mod, "kernel_jit", mod.kernel)


def will_compile(disp, args) -> bool | None:
    """Whether calling the numba dispatcher ``disp`` on ``args`` compiles: False when a
    specialisation is in this process already or numba's on-disk cache has one for these
    argument types, True when neither; None when it cannot tell (not a cached dispatcher, or a
    numba whose cache internals differ: :class:`numba.core.caching.Cache` index keys)."""
    try:
        if disp.signatures:
            return False  # compiled (or loaded from the cache) in this process already
        sig = tuple(disp.typeof_pyval(a) for a in args)
        cache = disp._cache
        index = cache._cache_file._load_index()  # {} when absent or stale (source changed)
        return cache._index_key(sig, disp.targetctx.codegen()) not in index
    except Exception:  # private numba API: no notice rather than a failure
        return None


def compile_notice(mod, args, stream=None) -> bool:
    """Print ``windcli: compiling the NAME kernel (once, about N s)`` on ``stream`` (stderr)
    when it is a terminal and :func:`will_compile` says the call compiles; whether printed."""
    stream = sys.stderr if stream is None else stream
    if not getattr(stream, "isatty", lambda: False)():
        return False
    disp = dispatcher(mod)
    if not will_compile(disp, args):
        return False
    secs = COMPILE_SECONDS.get(getattr(disp, "__module__", ""), 30)
    stream.write(f"windcli: compiling the {mod.NAME} kernel (once, about {secs} s)\n")
    stream.flush()
    return True


# ----------------------------------------------------------------------------- running
def execute(mod, prep: Prepared, sched: Schedule) -> dict[str, np.ndarray]:
    """Call the module's kernel on a prepared problem and schedule; dict of KERNEL_OUTPUTS.
    The arrays go in as C-contiguous float64 (the schedule's as built), so that each kernel
    compiles one specialisation; :func:`compile_notice` first."""
    ins = [np.ascontiguousarray(prep.inputs[k], dtype=np.float64) for k in mod.INPUTS]
    ms = []
    for k in mod.MEASUREMENTS:
        a = prep.measurements.get(k)
        ms.append(np.zeros((0, 2)) if a is None else np.ascontiguousarray(a, dtype=np.float64))
    args = (
        sched.t,
        sched.kind,
        sched.index,
        *ins,
        *ms,
        np.ascontiguousarray(prep.x0, dtype=np.float64),
        np.ascontiguousarray(prep.P0, dtype=np.float64),
        np.ascontiguousarray(prep.params, dtype=np.float64),
    )
    compile_notice(mod, args)
    out = mod.kernel(*args)
    return dict(zip(KERNEL_OUTPUTS, out, strict=True))


def run(
    filter_name: str,
    flight: Flight,
    calibration,
    config=None,
    start: float | None = None,
    end: float | None = None,
    health: HealthSettings | None = None,
) -> Stream:
    """Run one filter on a flight; the estimates as a :class:`~windcli.flight.Stream`.

    Parameters
    ----------
    filter_name
        A key of :data:`windcli.filters.FILTERS`.
    flight
        The log.
    calibration
        A :class:`windcli.calibrate.Calibration` (thrust, drag, tilt map).
    config
        The filter's ``Config`` (defaults from the paper when None).
    start, end
        Time range (s, log clock).
    health
        Window and thresholds of the health flags (:class:`windcli.filters.health.Settings`).

    Returns
    -------
    Stream
        Named ``estimates``: ``t`` (input rate), ``wind_n/e/d`` and ``*_std``, the other
        states and their ``*_std``, ``nis_<kind>`` (NaN where no update), ``health`` (bits,
        0 = healthy). ``attrs`` carry the filter, config, calibration name, flight sha256,
        counts of measurements used / rejected, ``health`` (the report of
        :func:`windcli.filters.health.assess`) and ``warnings`` (list of lines, each
        starting with the filter name).
    """
    mod = _module(filter_name)
    check_needs(mod, flight, calibration)
    config = config if config is not None else mod.Config()
    validate.check_config(config, f"filter {mod.NAME!r}: setting ", FilterError)
    attrs: dict[str, Any] = {
        "filter": mod.NAME,
        "config": _jsonable(dataclasses.asdict(config)),
        "calibration": getattr(calibration, "name", None),
        "flight_sha256": flight_sha256(flight),
    }
    if hasattr(mod, "estimate"):  # no loop: the module computes the columns itself
        res = mod.estimate(flight, calibration, config, start, end)
        cols, units = res[0], res[1]  # (a third item: the module's warning lines)
        attrs["measurements"] = {}
        cols = {**cols, "health": np.zeros(len(cols["t"]), np.int32)}
        units = {**units, "health": "1"}
        attrs["health"] = _health.no_updates().report
        attrs["warnings"] = [f"{mod.NAME}: {w}" for w in (res[2] if len(res) > 2 else [])]
        return Stream("estimates", cols, units=units, attrs=attrs)
    prep = mod.prepare(flight, calibration, config)
    tin = prep.inputs["t"]
    _check_input_rate(mod, tin, start, end)
    mtimes = {k: v[:, 0] for k, v in prep.measurements.items()}
    sched = build_schedule(tin, mtimes, tuple(mod.MEASUREMENTS), start, end)
    if hasattr(mod, "initial_state"):  # x0 at the first event (start may trim the log)
        prep.x0 = mod.initial_state(prep, float(sched.t[0]), config)
    out = execute(mod, prep, sched)
    status = out["status"]
    if status[0] != 0:
        raise FilterDiverged(mod.NAME, float(status[2]), int(status[1]), prep.info.get("hint", ""))
    rows = np.unique(sched.index[sched.kind == 0])
    cols: dict[str, np.ndarray] = {"t": tin[rows]}
    units: dict[str, str] = {}
    X, S = out["X"][rows], out["std"][rows]
    _check_plausible(mod, prep, sched, out, rows, X, cols["t"], health)
    for j, (name, unit) in enumerate(zip(mod.STATES, mod.STATE_UNITS, strict=True)):
        cols[name] = X[:, j]
        cols[name + "_std"] = S[:, j]
        units[name] = units[name + "_std"] = unit
    # NIS per kind at the output rows
    pos = np.full(len(tin), -1, np.int64)
    pos[rows] = np.arange(len(rows))
    counts = {}
    for code, kname in enumerate(mod.MEASUREMENTS, start=1):
        m = out["meas_kind"] == code
        col = np.full(len(rows), np.nan)
        r = pos[out["meas_out"][m]]
        ok = r >= 0
        col[r[ok]] = out["nis"][m][ok]
        cols[f"nis_{kname}"] = col
        units[f"nis_{kname}"] = "1"
        acc = out["accepted"][m]
        counts[kname] = {
            "used": int(np.count_nonzero(acc == 1)),
            "rejected": int(np.count_nonzero(acc == 0)),
            "dropped_nonfinite": int(prep.info.get("dropped", {}).get(kname, 0)),
            "mean_nis": float(np.mean(out["nis"][m][acc == 1])) if np.any(acc == 1) else math.nan,
            "dim": int(mod.MEAS_DIMS[code - 1]),
        }
    for k, v in prep.info.get("derived", {}).items():
        cols[k] = np.asarray(v)[rows]
    attrs["measurements"] = counts
    # the input rows (IMU, gyro) a non-finite value took out, beside the measurements'
    attrs["inputs_dropped_nonfinite"] = int(prep.info.get("dropped", {}).get("input", 0))
    attrs.update(_jsonable(prep.info.get("attrs", {})))  # what prepare decided (e.g. a model)
    h = _health.assess_kernel(mod, prep, out, cols["t"], health)
    cols["health"] = h.column
    units["health"] = "1"
    attrs["health"] = h.report
    attrs["warnings"] = [f"{mod.NAME}: {w}" for w in prep.info.get("warnings", [])] + h.warnings
    return Stream("estimates", cols, units=units, attrs=attrs)


#: the slowest input (IMU) rate a filter loop is run on, Hz: the state is propagated with
#: the input between updates; below this a turn or a gust falls between two samples (a
#: ground station's telemetry log holds the IMU at 1-2 Hz, the aircraft's SD card 50-500 Hz)
MIN_INPUT_RATE = 5.0


def _check_input_rate(mod, tin: np.ndarray, start, end) -> None:
    """Refuse, before running, an input stream too slow to propagate the state with."""
    t = np.asarray(tin, float)
    t = t[
        (t >= (start if start is not None else -np.inf))
        & (t <= (end if end is not None else np.inf))
    ]
    if len(t) < 3:
        raise FilterError(
            f"filter {mod.NAME!r}: fewer than 3 input (IMU) samples in the time range"
        )
    rate = 1.0 / float(np.median(np.diff(t)))
    if rate < MIN_INPUT_RATE:
        raise FilterError(
            f"filter {mod.NAME!r} propagates its state with the IMU, which the log holds at "
            f"{rate:.1f} Hz (needs >= {MIN_INPUT_RATE:g} Hz: a telemetry log? the aircraft's "
            "own SD-card log has the full rate)"
        )


def _check_plausible(mod, prep, sched, out, rows, X, t_rows, health) -> None:
    """Raise :class:`FilterDiverged` at the first physically impossible value of a finite
    run (:func:`windcli.filters.health.plausibility`), naming its event."""
    bad = _health.plausibility(
        tuple(mod.STATES),
        X,
        t_rows,
        tuple(mod.MEASUREMENTS),
        out["meas_kind"],
        _health.update_times(mod, prep, out),
        out["innov"],
        out["accepted"],
        health,
    )
    if bad is None:
        return
    if bad.row is not None:  # the event of that output row's input sample
        event = np.flatnonzero((sched.kind == 0) & (sched.index == rows[bad.row]))[0]
    else:  # the kernel records the measurement events in schedule order
        event = np.flatnonzero(sched.kind != 0)[bad.update]
    raise FilterDiverged(mod.NAME, bad.time, int(event), bad.hint, bad.what)


def _jsonable(d):
    return json.loads(json.dumps(d, default=lambda o: np.asarray(o).tolist()))
