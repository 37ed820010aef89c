"""The scenario registry behind ``windcli simulate`` and the Monte-Carlo campaigns.

Each scenario is a vehicle simulator (``windcli.sim.quad``, ``fixedwing``, ``helix``) with
its default options, a wind field, and the real log formats its flights are written in:

=================== ============================ ===========================================
scenario            simulator                    written as
=================== ============================ ===========================================
quad-hover          quad.simulate                DataFlash .bin + TriSonica capture (mast)
quad-calibration    quad.simulate(calibration)   DataFlash .bin + TriSonica capture (mast)
fixedwing-survey    fixedwing.simulate           Paparazzi .log/.data + 10 Hz tower CSV
fixedwing-helix     helix.simulate               DataFlash .bin (ArduPlane: IMU, GPS, ATT,
                                                 ARSP, AOA with the 5-hole probe's angles)
=================== ============================ ===========================================

Every flight also gets ``truth.parquet`` (the state at the IMU rate) and ``README.txt`` (what
was simulated). :func:`monte_carlo` returns N seeded flights in memory, using all cores.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windcli.errors import WindcliError
from windcli.flight import Stream
from windcli.sim.base import SimResult

FIRMWARE = "ArduCopter V4.5.7 (windcli simulation)"


@dataclass(frozen=True)
class Scenario:
    name: str
    module: str
    description: str
    options: dict[str, Any] = field(default_factory=dict)
    #: default wind: mean (NED blowing-to, m/s), turbulence sigma (m/s), length scale (m), model
    wind: dict[str, Any] = field(default_factory=dict)


def _from(speed: float, from_deg: float, down: float = 0.0) -> tuple[float, float, float]:
    d = np.radians(from_deg)
    return (-speed * float(np.cos(d)), -speed * float(np.sin(d)), down)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "quad-hover",
            "windcli.sim.quad",
            "SK8-like quadcopter (7.91 kg) holding position in turbulent wind (paper 001)",
            {},
            {"mean": _from(7.0, 250.0), "sigma": 1.0, "length": 100.0, "model": "vonkarman"},
        ),
        Scenario(
            "quad-calibration",
            "windcli.sim.quad",
            "long calibration hover through several wind levels (paper 001 calibration flights)",
            {"calibration": True},
            {"mean": _from(6.0, 250.0), "sigma": 0.8, "length": 100.0, "model": "vonkarman"},
        ),
        Scenario(
            "fixedwing-survey",
            "windcli.sim.fixedwing",
            "fixed-wing 300 m x 200 m box survey at 15 m/s in constant wind (paper 000, Sec. V)",
            {},
            {"mean": (4 * np.cos(np.pi / 6), 4 * np.sin(np.pi / 6), 0.5), "sigma": 0.0},
        ),
        Scenario(
            "fixedwing-helix",
            "windcli.sim.helix",
            "MTD2 aircraft, level flight then a descending helical turn at 20 m/s, 1-D von Karman "
            "turbulence L = 20 ft, sigma = 10 ft/s (paper 002, Sec. 5)",
            {},
            {"mean": (0.0, 0.0, 0.0), "sigma": 3.048, "length": 6.096, "model": "vonkarman"},
        ),
    )
}


def scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise WindcliError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def make_wind(sc: Scenario, seed: int, duration: float | None = None, **overrides):
    """The scenario's wind field (``windcli.sim.wind.WindField``) with user overrides."""
    from windcli.sim.wind import WindField

    w = {**sc.wind, **{k: v for k, v in overrides.items() if v is not None}}
    # the frozen field must cover the air the vehicle meets: mean wind (hover) or
    # airspeed (at most ~25 m/s here) times the duration, with a margin
    speed = float(np.linalg.norm(w.get("mean", (0.0, 0.0, 0.0)))) + 25.0
    extent = max(5000.0, 2.5 * speed * (duration or 600.0))
    return WindField(
        extent=extent,
        mean=tuple(w.get("mean", (0.0, 0.0, 0.0))),
        sigma=w.get("sigma", 0.0),
        length=w.get("length", 200.0),
        model=w.get("model", "vonkarman") if w.get("sigma", 0.0) else "none",
        seed=seed + 7919,  # the wind's stream of random numbers is not the sensors'
    )


def run(
    name: str,
    seed: int = 0,
    duration: float | None = None,
    wind_mean=None,
    turbulence: float | None = None,
    length: float | None = None,
    sensor_errors=None,
    **options,
) -> SimResult:
    """Simulate one flight of scenario ``name``.

    Parameters
    ----------
    name
        A key of :data:`SCENARIOS`.
    seed
        Seed of every random number of the flight (sensors and wind).
    duration
        Flight duration (s); the scenario's default when ``None``.
    wind_mean
        Mean wind (N, E, D blowing-to, m/s); the scenario's default when ``None``.
    turbulence, length
        Turbulence intensity (m/s, per component) and length scale (m).
    sensor_errors
        ``"ideal"`` (default: the simulator's sensors, exactly the filters' models),
        ``"realistic"``, a TOML profile or a :class:`windcli.sim.errors.SensorErrors`
        (fixed-wing) / :class:`windcli.sim.errors.QuadErrors` (quad scenarios: model
        mismatch, IMU biases, GPS, the mast; see :mod:`windcli.sim.errors`). The drawn values
        are in ``meta["sensor_errors"]``. A quad seed's ``quad-calibration`` and
        ``quad-hover`` flights share the vehicle and site draws (the same true vehicle);
        IMU biases and GPS errors are drawn per flight.
    **options
        Passed to the vehicle simulator.
    """
    sc = scenario(name)
    mod = importlib.import_module(sc.module)
    kw = _sim_options(sc, duration, options)
    errs, turbulence, length = _errors(sc, seed, sensor_errors, turbulence, length, kw)
    wind = make_wind(sc, seed, duration, mean=wind_mean, sigma=turbulence, length=length)
    if _is_quad(sc):
        result = mod.simulate(seed=seed, wind=wind, errors=errs, **kw)
        return _label(result, sc, seed, wind, turbulence, length)
    result = mod.simulate(seed=seed, wind=wind, **kw)
    return _finish(result, sc, seed, wind, turbulence, length, errs)


def _is_quad(sc: Scenario) -> bool:
    return sc.module == "windcli.sim.quad"


def _errors(sc: Scenario, seed: int, profile, turbulence, length, options=None):
    """The flight's sensor errors, and the turbulence it flies in (the profile's for a
    scenario without turbulence of its own, unless the caller gave one).

    Quad scenarios: :class:`windcli.sim.errors.QuadErrors` drawn for the seed and the flight
    (``"calibration"`` when the simulator's ``calibration`` option is on, else ``"hover"``),
    handed to the simulator; their turbulence is the scenario's."""
    if profile is None or profile == "ideal":
        return None, turbulence, length
    from windcli.sim import errors

    if _is_quad(sc):
        flight = "calibration" if (options or {}).get("calibration") else "hover"
        return errors.draw(profile, seed, kind="quad", flight=flight), turbulence, length
    if sc.module not in ("windcli.sim.fixedwing", "windcli.sim.helix"):
        raise WindcliError(
            f"--sensor-errors {profile if isinstance(profile, str) else 'profile'}: only the "
            f"fixed-wing scenarios simulate sensor errors yet, not {sc.name!r}"
        )
    e = errors.draw(profile, seed)
    if sc.wind.get("sigma"):  # the scenario's own turbulence (the helix's paper-002 field)
        e = dataclasses.replace(e, turbulence=None, turbulence_length=None)
    if turbulence is None and e.turbulence:
        turbulence = e.turbulence
        if length is None and e.turbulence_length:
            length = e.turbulence_length
    return e, turbulence, length


def _finish(result, sc, seed, wind, turbulence, length, errs):
    if errs is not None:
        from windcli.sim import errors

        errors.apply(result, errs, seed)
    return _label(result, sc, seed, wind, turbulence, length)


def run_many(
    name: str,
    seeds,
    duration: float | None = None,
    wind_mean=None,
    turbulence: float | None = None,
    length: float | None = None,
    sensor_errors=None,
    **options,
) -> list[SimResult]:
    """:func:`run` for each of ``seeds``, in one vectorised time loop where the simulator can.

    A simulator module with ``simulate_many(seeds, winds=..., **options)`` (quad, helix) runs
    all the flights at once, each with the wind field :func:`run` would build for its seed;
    the others run flight by flight. Either way flight ``j`` equals
    ``run(name, seeds[j], ...)``. Memory grows with ``len(seeds)`` (all the flights' time
    series are held together): batch large campaigns, as :func:`monte_carlo` does.

    Parameters
    ----------
    name, duration, wind_mean, turbulence, length, **options
        As for :func:`run`.
    seeds : sequence of int
        One flight per seed.

    Returns
    -------
    list of SimResult
        In the order of ``seeds``.
    """
    sc = scenario(name)
    mod = importlib.import_module(sc.module)
    seeds = [int(s) for s in seeds]
    if not hasattr(mod, "simulate_many"):
        return [
            run(name, s, duration, wind_mean, turbulence, length, sensor_errors, **options)
            for s in seeds
        ]
    kw = _sim_options(sc, duration, options)
    setup = [_errors(sc, s, sensor_errors, turbulence, length, kw) for s in seeds]
    winds = [
        make_wind(sc, s, duration, mean=wind_mean, sigma=tb, length=ln)
        for s, (_, tb, ln) in zip(seeds, setup, strict=True)
    ]
    if _is_quad(sc):
        results = mod.simulate_many(seeds, winds=winds, errors=[e for e, _, _ in setup], **kw)
        return [
            _label(r, sc, s, w, tb, ln)
            for r, s, w, (_, tb, ln) in zip(results, seeds, winds, setup, strict=True)
        ]
    results = mod.simulate_many(seeds, winds=winds, **kw)
    return [
        _finish(r, sc, s, w, tb, ln, e)
        for r, s, w, (e, tb, ln) in zip(results, seeds, winds, setup, strict=True)
    ]


def _sim_options(sc: Scenario, duration: float | None, options: dict) -> dict[str, Any]:
    """The simulator's keyword options of a run: the scenario's, the caller's, the duration."""
    kw = {**sc.options, **options}
    if duration is not None:
        kw["duration"] = duration
    return kw


def _label(result: SimResult, sc: Scenario, seed: int, wind, turbulence, length) -> SimResult:
    """Name the result after its scenario and record the wind it was given (in place)."""
    result.scenario = sc.name  # quad-calibration is quad.simulate(calibration=True)
    result.meta.setdefault("seed", seed)
    result.meta["wind"] = {
        "mean": [float(x) for x in wind.mean] if hasattr(wind, "mean") else None,
        "sigma": turbulence if turbulence is not None else sc.wind.get("sigma"),
        "length": length if length is not None else sc.wind.get("length"),
        "model": sc.wind.get("model", "none"),
    }
    return result


def _decimate(cols: dict, hz: float | None) -> dict:
    """Every k-th row, so that the rate is at most ``hz`` (as a logger logs every k-th sample)."""
    t = np.asarray(cols["t"])
    if hz is None or len(t) < 2:
        return cols
    k = max(1, int(round((len(t) - 1) / (t[-1] - t[0]) / hz)))
    return {c: np.asarray(v)[::k] for c, v in cols.items()}


#: what :func:`write` (and ``windcli simulate --plot``) may write, after the file stem
OUTPUT_SUFFIXES = (
    ".bin", ".log", ".data", "_trisonica.txt", "_tower.csv", "_truth.parquet", "_README.txt",
    "_truth.png",
)  # fmt: skip


def existing_outputs(out_dir: str | os.PathLike, stem: str) -> list[Path]:
    """The files of an earlier simulation named ``stem`` in ``out_dir`` (any scenario's)."""
    out = Path(out_dir)
    return [out / f"{stem}{x}" for x in OUTPUT_SUFFIXES if (out / f"{stem}{x}").exists()]


def write(
    result: SimResult,
    out_dir: str | os.PathLike,
    name: str | None = None,
    imu_log_hz: float | None = None,
    truth_hz: float | None = None,
    anemometer: str = "mast",
) -> list[Path]:
    """Write a simulated flight in its scenario's real formats, plus truth and a description.

    Parameters
    ----------
    result
        The simulated flight.
    out_dir
        Folder receiving the files.
    name
        File name stem (default: the scenario name with underscores).
    imu_log_hz
        Log the IMU at this rate (every k-th sample), as an autopilot without fast IMU
        logging does; default: every sample.
    truth_hz
        Write the truth at this rate; default: the IMU rate.
    anemometer
        Multirotor scenarios: ``"mast"`` (the TriSonica on a mast at the hover point, the
        ground truth) or ``"onboard"`` (the TriSonica rides on the vehicle, N mark along the
        body x axis, and measures the air relative to the vehicle: read it back with
        ``--on-vehicle``). No rotor wash is simulated.
    """
    from windcli.sim.writers.truth import write_truth

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = name or result.scenario.replace("-", "_")
    sc = scenario(result.scenario)
    streams = dict(result.streams)
    if imu_log_hz is not None and "imu" in streams:
        streams["imu"] = _decimate(streams["imu"], imu_log_hz)
    written: list[Path] = []
    if sc.module == "windcli.sim.fixedwing":
        from windcli.sim.writers.paparazzi import write_paparazzi

        written += list(
            write_paparazzi(
                out / stem,
                streams,
                ac_id=1,
                time_of_day=result.meta.get("utc_epoch"),
                airframe="windcli simulated fixed-wing",
                params=result.params,
                origin=result.meta.get("origin"),
            )
        )
    else:
        from windcli.sim.writers.ardupilot import write_ardupilot_bin

        plane = result.meta.get("vehicle_type") == "fixedwing"
        default_fw = "ArduPlane V4.5.7 (windcli simulation)" if plane else FIRMWARE
        written.append(
            write_ardupilot_bin(
                out / f"{stem}.bin",
                streams,
                result.params,
                firmware=result.meta.get("firmware", default_fw),
                utc_epoch=result.meta["utc_epoch"],
                notes=[f"windcli: vehicle mass {result.meta['mass']:.3f} kg"]
                if "mass" in result.meta
                else None,
            )
        )
    a = result.anemometer
    if anemometer not in ("mast", "onboard"):
        raise WindcliError(f"anemometer must be 'mast' or 'onboard', not {anemometer!r}")
    if anemometer == "onboard" and a is not None and a.get("kind") == "trisonica":
        a = _onboard_anemometer(result, a)
    if a is not None and a.get("kind") == "trisonica":
        from windcli.sim.writers.trisonica import write_trisonica

        p = out / f"{stem}_trisonica.txt"
        write_trisonica(
            p,
            np.asarray(a["t"]) + a.get("clock_offset", 0.0),  # the logger PC's clock
            a["u"],
            a["v"],
            a["w"],
            temperature=a.get("temperature"),
            humidity=a.get("humidity"),
            pressure_hpa=a.get("pressure_hpa"),
            errors=a.get("errors"),
        )
        written.append(p)
    elif a is not None and a.get("kind") == "tower":
        from windcli.sim.writers.tower import write_tower

        p = out / f"{stem}_tower.csv"
        write_tower(p, a["t"], a["levels"], temperature=a.get("temperature"))
        written.append(p)
    ts = result.truth_stream()
    written.append(
        write_truth(
            out / f"{stem}_truth.parquet",
            Stream("truth", _decimate(ts.columns, truth_hz), ts.units, ts.attrs),
            meta={
                "scenario": result.scenario,
                "seed": result.meta.get("seed"),
                "utc_epoch": result.meta.get("utc_epoch"),
                "origin": result.meta.get("origin"),
                "sensor_errors": result.meta.get("sensor_errors"),
            },
        )
    )
    desc = out / f"{stem}_README.txt"
    desc.write_text(describe(result, written) + "\n")
    written.append(desc)
    return written


def _onboard_anemometer(result: SimResult, mast: dict) -> dict:
    """TriSonica samples of an instrument riding on the vehicle (body-aligned, upright).

    It sees the air moving past the vehicle, -v_r = R^T (w - v) in body axes (blowing-to),
    at the mast instrument's sample times, with the same noise level.
    """
    from windcli.sim.writers.trisonica import uvw_from_ned

    tr = result.truth
    t_boot = np.asarray(mast["t"]) - result.meta["utc_epoch"]
    air = [np.interp(t_boot, tr["t"], -tr[f"v_r_{c}"]) for c in "xyz"]
    rng = np.random.default_rng(np.random.SeedSequence([int(result.meta.get("seed", 0)), 77]))
    air = [x + rng.normal(0.0, 0.05, x.shape) for x in air]
    u, v, w = uvw_from_ned(*air, orientuv="otsm")  # instrument axes = body axes
    out = {**mast, "u": u, "v": v, "w": w, "mount": "onboard (N mark along body x)"}
    result.meta["anemometer_mount"] = out["mount"]
    return out


def _plain(v) -> str:
    """A metadata value as a person reads it: numbers to 6 significant digits (no
    ``np.float64(...)`` reprs, no ``1.65e-15`` float noise for a zero), lists and dicts alike."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return str(v)
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        x = float(v)
        if abs(x) >= 1e5:  # an epoch, a count: every digit down to the millisecond
            return f"{x:.3f}".rstrip("0").rstrip(".")
        return "0" if abs(x) < 1e-12 else f"{x:.6g}"
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_plain(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_plain(x)}" for k, x in v.items()) + "}"
    return str(v)


def describe(result: SimResult, files: list[Path] | None = None) -> str:
    """A short human description of what was simulated."""
    sc = scenario(result.scenario)
    t = result.truth["t"]
    lines = [
        f"scenario: {result.scenario} - {sc.description}",
        f"seed: {result.meta.get('seed')}, duration {t[-1] - t[0]:.1f} s, {len(t)} truth samples",
        f"wind: {_plain(result.meta.get('wind'))}",
    ]
    if "wind_n" in result.truth:
        w = np.stack([result.truth[f"wind_{a}"] for a in "ned"])
        lines.append(
            "wind at the vehicle (mean, std) N/E/D m/s: "
            + ", ".join(f"{m:.2f} +- {s:.2f}" for m, s in zip(w.mean(1), w.std(1), strict=True))
        )
    for k, v in sorted(result.meta.items()):
        if k not in ("wind", "seed"):
            lines.append(f"{k}: {_plain(v)}")
    lines.append("streams: " + ", ".join(f"{k} ({len(v['t'])})" for k, v in result.streams.items()))
    if files:
        lines.append("files: " + ", ".join(p.name for p in files))
    return "\n".join(lines)


#: flights per vectorised batch at most: bounds a worker's memory (a 150 s quad flight holds
#: ~15 MB while it is simulated) while keeping the per-step cost shared by many flights
MAX_BATCH = 128


def _one(args):
    name, seed, kw = args
    r = run(name, seed=seed, **kw)
    return r.to_flight(), r.truth_stream()


def _batch(args):
    name, seeds, kw = args
    return [(r.to_flight(), r.truth_stream()) for r in run_many(name, seeds, **kw)]


def _batches(seeds: list[int], workers: int, max_batch: int) -> list[list[int]]:
    """Contiguous batches, a multiple of ``workers`` of them, none over ``max_batch``."""
    per_worker = -(-len(seeds) // workers)
    k = workers * -(-per_worker // max_batch)
    size = -(-len(seeds) // k)
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def monte_carlo(
    name: str,
    n: int,
    seed0: int = 0,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    max_batch: int = MAX_BATCH,
    **kw,
):
    """N seeded flights of a scenario in memory: a list of (Flight, truth Stream).

    Flight ``i`` uses seed ``seed0 + i``, so any one can be rerun alone with :func:`run`
    (the results are the same values). The flights are simulated in ``workers`` processes
    (default: all cores). Where the simulator has ``simulate_many`` (quad-hover,
    quad-calibration, fixedwing-helix) each worker gets contiguous batches of seeds (one, or
    more when a batch would exceed ``max_batch`` flights) and runs each batch's time loop
    once, vectorised over its flights (:func:`run_many`); ``progress`` then advances a batch
    at a time.
    """
    workers = workers or os.cpu_count() or 1
    seeds = [seed0 + i for i in range(n)]
    if n == 0:
        return []
    if hasattr(importlib.import_module(scenario(name).module), "simulate_many"):
        jobs = [(name, b, kw) for b in _batches(seeds, workers, max(1, max_batch))]
        fn, chunk = _batch, 1
    else:
        jobs = [(name, s, kw) for s in seeds]
        fn, chunk = _one, max(1, n // (4 * workers))
    out: list = []

    def collect(r):
        for item in r if fn is _batch else [r]:
            out.append(item)
            if progress:
                progress(len(out), n)

    if workers == 1 or len(jobs) == 1:
        for j in jobs:
            collect(fn(j))
        return out
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as ex:
        for r in ex.map(fn, jobs, chunksize=chunk):
            collect(r)
    return out
