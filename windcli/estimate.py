"""The library behind ``windcli estimate``: run wind estimators on a log, write, summarise.

:func:`estimate` reads the log (or takes a :class:`~windcli.flight.Flight`), reads the
calibration TOML, checks every requested filter's streams before running any, runs them
through :func:`windcli.filters.runner.run` and, with ``out``, writes one Parquet file per
filter (``OUT/<filter>.parquet``, units in each field's metadata, the flight metadata and the
estimates' attributes under ``windcli.stream``; :meth:`Flight.write` conventions, so
``Flight.read(OUT)`` opens them). Each estimates stream gets ``attrs["summary"]``, a few
lines: mean wind speed and direction FROM, duration, measurements used / rejected, the
healthy fraction and the health flags raised.

Warnings: each stream's ``attrs["warnings"]`` (written with it) holds the lines of its
filter, each starting with the filter name: what ``prepare`` degraded (a dead pitot
dropped, a normalised magnetometer, no GPS velocity...) and one line per health episode
(:mod:`windcli.filters.health`). :func:`warnings_of` lists them for all filters: the one
path ``windcli estimate`` (stderr), ``windcli demo`` (its report) and ``windcli compare``
(its notes) show them through. :func:`unhealthy` is ``--strict``.
"""

from __future__ import annotations

import importlib
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from windcli.errors import WindcliError
from windcli.filters import FILTERS, runner
from windcli.filters.health import FLAG_NAMES, merge_runs
from windcli.flight import Flight, Stream
from windcli.geometry import direction_from


def _calibration(cal):
    from windcli.calibrate import Calibration, read_toml

    if cal is None or isinstance(cal, Calibration):
        return cal
    return read_toml(cal)  # one line for a missing file, a folder, bad TOML or bad values


def read_configs(path: str | os.PathLike) -> dict:
    """Filter settings from a TOML file: one table per filter, keys = its ``Config`` fields.

    ::

        [iekf]
        q_wind = 1.0                    # m/s/sqrt(s)
        accel_std = [0.2, 0.2, 0.3]     # m/s^2

        [mekf]
        airspeed_min = 12.0             # m/s

    Lists become tuples. Returns filter name -> Config (defaults for the keys not given).
    Each value is checked against the Config's schema (:mod:`windcli.validate`: type, shape,
    sign, finiteness, range), a bad one is one line naming the file, the table, the key, the
    value and the expected form. Unknown filters or keys are errors naming the valid ones
    (the units of each key are in the filter's ``Config`` docstring: ``python -c "import
    windcli.filters.iekf as m; help(m.Config)"``).
    """
    import dataclasses
    import tomllib

    from windcli import validate

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise WindcliError(f"{p}: config file not found") from None
    except OSError as e:  # a folder, no permission
        raise WindcliError(f"{p}: cannot be read ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise WindcliError(f"{p}: not a valid TOML file ({e})") from None
    out = {}
    for name, table in data.items():
        if name not in FILTERS:
            raise WindcliError(
                f"{p}: [{name}] is not a filter; tables must be one of {', '.join(FILTERS)}"
            )
        if not isinstance(table, dict):
            raise WindcliError(f"{p}: {name} must be a table ([{name}])")
        cfg_type = importlib.import_module(FILTERS[name]).Config
        fields = {f.name for f in dataclasses.fields(cfg_type)}
        bad = sorted(set(table) - fields)
        if bad:
            raise WindcliError(
                f"{p}: [{name}] has no setting {', '.join(bad)}; it has {', '.join(sorted(fields))}"
            )
        # type, shape, sign and range of each value first (windcli.validate): one line
        # naming the file, the key and the expected form, not an error inside the filter
        values = validate.config_values(cfg_type, table, f"{p}: [{name}] ")
        try:
            out[name] = cfg_type(**values)
        except (TypeError, ValueError) as e:
            raise WindcliError(f"{p}: [{name}]: {e}") from None
    return out


def _attribute_docs(doc: str) -> dict[str, str]:
    """Field name -> description, from a numpy-style docstring's ``Attributes`` section
    (``name : type`` lines, ``a, b : type`` for several, the description indented below)."""
    import inspect
    import re

    lines = inspect.cleandoc(doc or "").splitlines()
    out: dict[str, str] = {}
    try:
        i = next(k for k, ln in enumerate(lines) if ln.strip() == "Attributes") + 2
    except StopIteration:
        return out
    names: list[str] = []
    for ln in lines[i:]:
        if ln and not ln.startswith(" "):
            m = re.match(r"([\w, ]+?)\s*:\s*(.*)$", ln)
            if m is None:  # the next section
                break
            names = [n.strip() for n in m.group(1).split(",")]
            for n in names:
                out[n] = ""
        elif ln.strip():
            for n in names:
                out[n] = (out[n] + " " + ln.strip()).strip()
    return out


def list_settings(filter_name: str) -> str:
    """Every setting of a filter: name, default, the form a value must have
    (:func:`windcli.validate.schema`) and its meaning with units (the Config docstring)."""
    import textwrap

    from windcli import validate

    if filter_name not in FILTERS:
        raise WindcliError(f"unknown filter {filter_name!r}; choose one of {', '.join(FILTERS)}")
    mod = importlib.import_module(FILTERS[filter_name])
    docs: dict[str, str] = {}
    for cls in reversed(mod.Config.__mro__):  # a base Config describes the shared fields
        docs.update({k: v for k, v in _attribute_docs(cls.__doc__).items() if v})
    out = [
        f"[{filter_name}] settings (a TOML table in --config; {mod.DESCRIPTION})",
        "",
    ]
    for st in validate.schema(mod.Config):
        default = "None" if st.default is None else repr(st.default)
        out.append(f"{st.name} = {default}")
        out.append(f"    expected: {st.expected}")
        text = docs.get(st.name, "")
        if text:
            pad = "    "
            out += textwrap.wrap(
                text, 92, initial_indent=pad, subsequent_indent=pad, break_on_hyphens=False
            )
    return "\n".join(out)


def summarise(est: Stream) -> str:
    """The one-screen summary of one filter's estimates."""
    t = est["t"]
    wn, we = est["wind_n"], est["wind_e"]
    speed = np.hypot(wn, we)
    d = math.degrees(float(direction_from(np.mean(wn), np.mean(we))))
    mean_vec = float(np.hypot(np.mean(wn), np.mean(we)))
    frm = f"from {d:.0f} deg" if mean_vec >= 0.05 else "direction undefined (calm)"
    lines = [
        f"{est.attrs.get('filter', est.name)}: {len(t)} rows, "
        f"{t[0]:.1f}-{t[-1]:.1f} s ({t[-1] - t[0]:.1f} s)"
        + (f", {est.attrs['segment']}" if est.attrs.get("segment", "given") != "given" else ""),
        f"  mean horizontal wind {np.mean(speed):.2f} m/s {frm} "
        f"(mean vector {mean_vec:.2f} m/s), "
        f"std of speed {np.std(speed):.2f} m/s",
    ]
    if "wind_d" in est:
        lines.append(f"  mean vertical wind {np.mean(est['wind_d']):+.2f} m/s (down +)")
    meas = est.attrs.get("measurements", {})
    if not meas:
        lines.append("  measurements: none (no filter loop)")
    elif not any(m["used"] for m in meas.values()):
        lines.append("  no measurement was used: the wind is the filter's prior, not an estimate")
    if est.attrs.get("accel_bias"):  # a turning flight: the bias left the consider states
        bias = [est[f"accel_bias_{a}"][-1] for a in "xyz" if f"accel_bias_{a}" in est]
        lines.append(
            f"  accelerometer bias {est.attrs['accel_bias']}"
            + (
                f"; at the end {', '.join(f'{b:+.3f}' for b in bias)} m/s^2 (x, y, z)"
                if bias
                else ""
            )
        )
    n_in = est.attrs.get("inputs_dropped_nonfinite", 0)
    if n_in:
        lines.append(f"  inputs (IMU rows): {n_in} with a non-finite value dropped")
    for k, m in meas.items():
        if m["used"] or m["rejected"] or m["dropped_nonfinite"]:
            lines.append(
                f"  {k}: {m['used']} used, {m['rejected']} rejected by the gate, "
                f"{m['dropped_nonfinite']} non-finite dropped; mean NIS {m['mean_nis']:.2f} "
                f"(expected {m['dim']})"
            )
    lines.append(health_line(est))
    return "\n".join(lines)


def health_line(est: Stream) -> str:
    """One line: the healthy fraction of the rows and, per bit raised, the kinds and spans."""
    h = est.attrs.get("health")
    if not h or "health" not in est:
        return "  health: not assessed (estimates without a health column)"
    if not h.get("kinds"):
        return "  health: nothing to check (no measurement updates)"
    frac = h["healthy_fraction"]
    if not h.get("episodes"):
        return f"  health: {100 * frac:.1f} % of rows healthy, no flag"
    col = np.asarray(est["health"], np.int64)
    gap = float(h.get("settings", {}).get("window", 20.0))
    flags = []
    for bit in sorted({e["bit"] for e in h["episodes"]}):
        kinds = ", ".join(dict.fromkeys(e["kind"] for e in h["episodes"] if e["bit"] == bit))
        runs = merge_runs(est.t, (col & bit) != 0, gap)
        spans = ", ".join(f"{est.t[a]:.0f}-{est.t[b - 1]:.0f} s" for a, b in runs[:3])
        more = f" +{len(runs) - 3} more" if len(runs) > 3 else ""
        flags.append(f"{bit} = {FLAG_NAMES.get(bit, '?')} ({kinds}: {spans}{more})")
    return f"  health: {100 * frac:.1f} % of rows healthy; flags {'; '.join(flags)}"


class Results(dict):
    """Filter name -> estimates :class:`Stream`, and ``skipped``: one line per filter of the
    default set that could not run on this flight (its reason), which did not stop the
    others."""

    def __init__(self, *args, skipped: Sequence[str] = (), **kw):
        super().__init__(*args, **kw)
        self.skipped = list(skipped)


def warnings_of(results: dict[str, Stream]) -> list[str]:
    """The filters skipped from the default set (:class:`Results`), then every filter's
    warnings (``attrs["warnings"]``), in filter order, each line naming its filter."""
    return list(getattr(results, "skipped", ())) + [
        w for est in results.values() for w in est.attrs.get("warnings", [])
    ]


def unhealthy(results: dict[str, Stream], max_fraction: float = 0.10) -> list[str]:
    """One line per filter whose ``health`` is non-zero on more than ``max_fraction`` of its
    rows (``--strict``); empty when all are healthy enough."""
    out = []
    for name, est in results.items():
        if "health" not in est or len(est) == 0:
            continue
        bad = float(np.mean(np.asarray(est["health"]) != 0))
        if bad > max_fraction:
            bits = int(np.bitwise_or.reduce(np.asarray(est["health"], np.int64)))
            which = ", ".join(n for b, n in FLAG_NAMES.items() if bits & b)
            out.append(
                f"{name} unhealthy on {100 * bad:.1f} % of its rows (more than "
                f"{100 * max_fraction:g} %; flags: {which})"
            )
    return out


def _heights(flight: Flight):
    """``(t, h, on_ground)`` of the GPS: height (m, above the 2nd percentile) and the samples
    on the ground (near the lowest height, within max(2 m, 5 % of the range), and slower than
    3 m/s: a landed multirotor, a taxiing aircraft); ``on_ground`` None without a GPS
    velocity. None without a usable GPS height."""
    if "gps" not in flight:
        return None
    g = flight["gps"]
    if "pos_d" in g:
        h = -np.asarray(g["pos_d"], float)
    elif "alt" in g:
        h = np.asarray(g["alt"], float)
    else:  # a record without any height (a CSV export with lat/lon only)
        return None
    ok = np.isfinite(h)
    if ok.sum() < 2:
        return None
    h = h - np.nanpercentile(h[ok], 2)
    if not all(f"vel_{c}" in g for c in "ned"):
        return g.t, h, None
    speed = np.sqrt(sum(np.asarray(g[f"vel_{c}"], float) ** 2 for c in "ned"))
    top = np.nanpercentile(h[ok], 98)
    low = h - np.nanmin(h[ok]) < max(2.0, 0.05 * top)
    return g.t, h, ok & np.isfinite(speed) & low & (speed < 3.0)


def airborne_segment(flight: Flight, margin: float = 3.0) -> tuple[float, float] | None:
    """The time range (s) in which the vehicle is airborne, from the GPS height and speed.

    Airborne is more than max(2 m, 30 % of the climb) above the ground the vehicle stood on
    (:func:`_heights`: near the lowest height and at rest; without a GPS velocity, the 2nd
    percentile of height), from the first such sample to the last. A log that never shows
    the vehicle at rest near its lowest (a descending helix, a survey started in the air)
    is airborne throughout. ``margin`` s are trimmed at both ends, where take-off and
    landing (ground contact, spin-up) break the flight models. ``None`` without a usable
    GPS, or when the vehicle never leaves the ground.
    """
    got = _heights(flight)
    if got is None:
        return None
    t, h, ground = got
    ok = np.isfinite(h)
    if ground is not None and not ground.any():
        air = ok  # never at rest near its lowest: in the air throughout (a helix, a survey)
    else:
        # above the ground it stood on (else the 2nd percentile) by max(2 m, 30 % of the
        # climb): the take-off climb and the landing are trimmed, where the rotor wash and
        # the ground break the hover models
        h0 = float(np.median(h[ground])) if ground is not None else 0.0
        top = np.percentile(h[ok], 98) - h0
        air = ok & (h - h0 > max(2.0, 0.3 * top))
    if not air.any():
        return None
    idx = np.flatnonzero(air)
    t0, t1 = t[idx[0]] + margin, t[idx[-1]] - margin
    return (float(t0), float(t1)) if t1 > t0 else None


def height_origin(flight: Flight) -> str | None:
    """Where the local frame's origin (the first GPS fix, ``pos_d = 0``) lies: ``"ground"``
    when the log starts on the ground, ``"air"`` when it starts flying (heights then do not
    measure from the ground: a tower level cannot be matched by them), None when unknown."""
    got = _heights(flight)
    if got is None or got[2] is None or not len(got[2]):
        return None
    return "ground" if got[2][0] else "air"


def _on_the_ground(e: Exception, flight: Flight) -> Exception:
    """A divergence before take-off or after landing said as such: the vehicle models do
    not hold on the ground (no ground reaction, idle rotors), the calibration may be fine."""
    seg = airborne_segment(flight) if isinstance(e, runner.FilterDiverged) else None
    if seg is None or seg[0] - 3.0 <= e.time <= seg[1] + 3.0:
        return e
    return runner.FilterError(
        f"{e}. That was on the ground (airborne {seg[0]:.1f}-{seg[1]:.1f} s): the models do "
        "not hold there; run on the airborne part (leave out --start/--end, or give times "
        "inside it)"
    )


def _plural(line: str) -> str:
    """ "iekf, ekf: not run: needs X" -> "iekf, ekf need X" (one filter: "needs")."""
    names, _, why = line.partition(": not run: ")
    if "," in names and why.startswith("needs "):
        why = "need " + why[6:]
    return f"{names} {why}"


def _at_rest(flight: Flight, max_height: float = 1.0, max_speed: float = 0.3) -> str | None:
    """A warning when the GPS shows no flight at all (a bench or ground test): the height
    never rises ``max_height`` m above its lowest and the horizontal ground speed stays below
    ``max_speed`` m/s (98th percentiles), and roll and pitch stay within 0.5 deg (std; a
    hover held in place still rocks in the gusts). The wind is not observable from a vehicle
    that never moves through the air; its estimates would be read as a measured calm."""
    got = _heights(flight)  # the GPS height as airborne_segment reads it
    if got is None or airborne_segment(flight) is not None:
        return None
    g, h = flight["gps"], got[1]
    if "vel_n" in g and "vel_e" in g:
        v = np.hypot(np.asarray(g["vel_n"], float), np.asarray(g["vel_e"], float))
    elif "pos_n" in g and "pos_e" in g and len(g) > 1:
        dt = np.diff(g.t)
        ok = dt > 0
        v = np.hypot(np.diff(g["pos_n"])[ok], np.diff(g["pos_e"])[ok]) / dt[ok]
    else:
        return None
    h, v = h[np.isfinite(h)], v[np.isfinite(v)]
    if len(h) < 2 or len(v) < 2:
        return None
    rise = float(np.percentile(h, 98) - np.percentile(h, 2))
    speed = float(np.percentile(v, 98))
    if rise >= max_height or speed >= max_speed:
        return None
    if "attitude" in flight and all(c in flight["attitude"] for c in ("roll", "pitch")):
        att = flight["attitude"]  # a hover that holds its place still rocks in the gusts
        wobble = max(float(np.nanstd(att["roll"])), float(np.nanstd(att["pitch"])))
        if wobble > math.radians(0.5):
            return None
    return (
        f"the GPS shows no flight (height range {rise:.2f} m, ground speed below {speed:.2f} "
        "m/s): a bench or ground test? The wind is not observable from a vehicle at rest; "
        "these estimates are not a wind measurement"
    )


def estimate(
    log_or_flight: str | os.PathLike | Flight,
    calibration_path,
    filters: Sequence[str] | None = None,
    start: float | None = None,
    end: float | None = None,
    out: str | os.PathLike | None = None,
    configs: dict | None = None,
    force: bool = False,
    health: runner.HealthSettings | None = None,
    progress=None,
) -> dict[str, Stream]:
    """Run ``filters`` on a log; dict filter name -> estimates :class:`Stream`.

    Parameters
    ----------
    log_or_flight
        A log file, an ingested flight folder, or a Flight.
    calibration_path
        ``calibration/NAME.toml`` (or a :class:`windcli.calibrate.Calibration`); None for
        the fixed-wing filters, which need none.
    filters
        Names from :data:`windcli.filters.FILTERS`; None = every filter for the log's
        vehicle type whose streams the flight has and whose needs the calibration meets
        (``static`` only with a tilt map; the multirotor ones only with a calibration).
    start, end
        Time range, s (log clock). When neither is given the filters run over the airborne
        part of the flight (:func:`airborne_segment`).
    out
        Folder to write ``<filter>.parquet`` files into (replaced only with ``force``).
    configs
        Filter name -> its Config (defaults otherwise), or a TOML file of them
        (:func:`read_configs`).
    health
        Window and thresholds of the health flags
        (:class:`windcli.filters.health.Settings`; its defaults when None).
    progress
        Called with a line per stage (``"running iekf (1 of 3)"``), e.g. the CLI's stage
        lines on stderr.
    """
    say = progress or (lambda what: None)
    if out is not None:  # before any work
        from windcli.atomic import check_writable

        if os.path.lexists(out) and not force:
            raise WindcliError(f"{out} exists; use --force to replace it")
        check_writable(out)
    if isinstance(log_or_flight, Flight):
        flight = log_or_flight
    else:
        from windcli.ingest import load

        say(f"reading {Path(log_or_flight).name}")
        flight = load(log_or_flight)
    cal = _calibration(calibration_path)

    def vehicle(name):
        return getattr(importlib.import_module(FILTERS[name]), "VEHICLE", "multirotor")

    default_set = filters is None
    tilt_only = bool(getattr(cal, "tilt_only", False))
    not_run: list = []  # the default set's filters that cannot run, with the reason
    if filters is None:
        kinds = {"multirotor": ("multirotor",), "fixedwing": ("fixedwing",)}.get(
            flight.meta.vehicle_type, ("multirotor", "fixedwing")
        )
        filters = []
        for name, path in FILTERS.items():
            if vehicle(name) not in kinds:
                continue
            mod = importlib.import_module(path)
            miss = [w for w in (runner.lacking(flight, x) for x in runner.needs(mod, cal)) if w]
            if vehicle(name) == "multirotor" and cal is None:
                why = "needs --calibration (windcli calibrate)"
            elif miss:
                why = f"needs {'+'.join(miss)}"
            elif name == "static" and getattr(cal, "tilt_map", None) is None:
                why = f"needs a tilt map, which the calibration {cal.name!r} lacks"
            elif tilt_only and vehicle(name) == "multirotor" and name != "static":
                why = f"needs thrust and drag; the calibration {cal.name!r} is a tilt map only"
            else:
                filters.append(name)
                continue
            not_run.append((name, why))
        # one line per reason: "iekf, ekf, tekf: not run: needs --calibration ..."
        reasons = dict.fromkeys(why for _, why in not_run)
        not_run = [
            f"{', '.join(n for n, w in not_run if w == why)}: not run: {why}" for why in reasons
        ]
        if not filters:
            have = ", ".join(flight.streams) or "none"
            raise runner.FilterError(
                f"no filter can run on this flight (it has: {have}; "
                + "; ".join(_plural(w) for w in not_run)
                + ")"
            )
    filters = list(filters)
    for name in filters:  # every check before any filter runs
        if name not in FILTERS:
            raise runner.FilterError(f"unknown filter {name!r}; choose one of {', '.join(FILTERS)}")
        if cal is None and vehicle(name) == "multirotor":
            raise runner.FilterError(
                f"filter {name!r} needs the vehicle's calibration (--calibration, made by "
                f"windcli calibrate); the fixed-wing filters need none"
            )
        if tilt_only and vehicle(name) == "multirotor" and name != "static":
            raise runner.FilterError(
                f"filter {name!r} needs the thrust and drag models, and the calibration "
                f"{cal.name!r} is a tilt map only (windcli calibrate --tilt-only): use --filter "
                "static, or calibrate on a hover log with motors, battery and IMU"
            )
        runner.check_needs(importlib.import_module(FILTERS[name]), flight, cal)
    if "static" in filters and getattr(cal, "tilt_map", None) is None:
        raise runner.FilterError(
            f"filter 'static' needs a tilt map and the calibration {cal.name!r} has none; "
            f"drop it (e.g. --filter tekf) or re-run windcli calibrate"
        )
    if isinstance(configs, str | os.PathLike):
        configs = read_configs(configs)
    configs = configs or {}
    segment = "given"
    if start is None and end is None:
        seg = airborne_segment(flight)
        if seg is not None:
            start, end = seg
            segment = f"airborne part {start:.1f}-{end:.1f} s (choose with --start/--end)"
        else:
            segment = "whole log (no GPS height to find the airborne part)"
    results = Results(skipped=not_run)
    origin = height_origin(flight)  # the flight's, once: the same for every filter
    common = [w for w in (_at_rest(flight),) if w]
    for k, name in enumerate(filters):
        say(f"running {name} ({k + 1} of {len(filters)})")
        try:
            est = runner.run(name, flight, cal, configs.get(name), start, end, health)
        except (runner.FilterError, runner.FilterDiverged) as e:
            e = _on_the_ground(e, flight)
            if not default_set:
                raise e from None
            results.skipped.append(f"{name}: not run: {e}")
            continue
        est.attrs.setdefault("warnings", []).extend(f"{name}: {w}" for w in common)
        if not default_set and flight.meta.vehicle_type in ("multirotor", "fixedwing"):
            if vehicle(name) != flight.meta.vehicle_type:
                est.attrs["warnings"].append(
                    f"{name}: a {vehicle(name)} filter on a log the reader takes for a "
                    f"{flight.meta.vehicle_type}: its vehicle model does not describe this "
                    "aircraft (choose a filter with --filter; windcli info shows the type)"
                )
        if cal is not None:
            from windcli.calibrate import extrapolation_warning, heading_warning

            for w in (extrapolation_warning(cal, est), heading_warning(cal, est)):
                if w:
                    est.attrs.setdefault("warnings", []).append(f"{name}: {w}")
        est.name = name
        est.attrs["segment"] = segment
        if origin is not None:
            est.attrs["height_origin"] = origin
        est.attrs["summary"] = summarise(est)
        results[name] = est
    if not results:
        raise runner.FilterError(
            "no filter of the default set could run on this flight: " + "; ".join(results.skipped)
        )
    if out is not None:
        say(f"writing {out}")
        f = Flight(meta=flight.meta)
        for est in results.values():
            f.add(est)
        f.write(out, force=force)
    return results


def format_summary(results: dict[str, Stream]) -> str:
    """All filters' summaries, one block each."""
    return "\n".join(s.attrs["summary"] for s in results.values())
