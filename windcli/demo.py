"""The library behind ``windcli demo``: the whole pipeline on the bundled ``sample_logs/``.

Calibrate the simulated SK8-like quadcopter on its calibration hover (TriSonica on a mast),
estimate the wind of the test hover, estimate the fixed-wing survey, compare each with its
truth (the anemometer / the simulator's truth file, and the 10 Hz tower as 30 s means), print
the tables (each filter's summary with its healthy fraction, its warnings below it) and write
the estimates, calibration and plots under one folder.

By default the demo runs :data:`DEMO_FILTERS`, one or two filters per paper family, because on a
first run most of the time is numba compiling each filter's kernel once (15-40 s of CPU per
kernel; :data:`windcli.filters.runner.COMPILE_SECONDS`): the default set compiles about 35 s of
CPU, split over two processes. ``all_filters`` runs every filter windcli has, as ``estimate``'s
default does.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable
from pathlib import Path

from windcli.errors import WindcliError

#: sample files the demo reads (see sample_logs/README.md)
QUAD_CALIBRATION = "quad_calibration.bin"
QUAD_CALIBRATION_TRUTH = "quad_calibration_trisonica.txt"
QUAD_HOVER = "quad_hover.bin"
QUAD_HOVER_TRUTH = "quad_hover_trisonica.txt"
SURVEY = "fixedwing_survey.data"
SURVEY_TRUTH = "fixedwing_survey_truth.parquet"
SURVEY_TOWER = "fixedwing_survey_tower.csv"
#: what a samples folder must hold (the fixed-wing part runs where its files are)
NEEDED = (QUAD_CALIBRATION, QUAD_CALIBRATION_TRUTH, QUAD_HOVER, QUAD_HOVER_TRUTH)
TRISONICA_CLOCK_AHEAD = 0.8  # s, the sample captures' logger clock (sample_logs/README.md)
MASS = 7.91  # kg, the simulated SK8
#: the default demo's filters: paper 001's IEKF and EKF (one kernel) and the static tilt map for
#: the hover; paper 000's MEKF-Wind and the model-free triangle for the survey
DEMO_FILTERS = {"multirotor": ("iekf", "ekf", "static"), "fixedwing": ("mekf", "triangle")}


def fixedwing_filters() -> list[str]:
    """Registered filters for fixed-wing logs (their module says ``VEHICLE = 'fixedwing'``)."""
    from windcli.filters import FILTERS

    out = []
    for name, path in FILTERS.items():
        if getattr(importlib.import_module(path), "VEHICLE", "multirotor") == "fixedwing":
            out.append(name)
    return out


#: the survey simulator's pitot reads the body-x air velocity (paper 000 eq. 15), which the
#: MEKF and UKFs assume; the model-free filters take a total airspeed unless told
SURVEY_SETTINGS = {"pitot": "body_x"}


def _survey_configs(filters: list[str]) -> dict:
    """Config per filter for the survey: :data:`SURVEY_SETTINGS` where the filter has them."""
    import dataclasses
    import importlib

    from windcli.filters import FILTERS

    out = {}
    for name in filters:
        cls = getattr(importlib.import_module(FILTERS[name]), "Config", None)
        fields = {f.name for f in dataclasses.fields(cls)} if cls is not None else set()
        kw = {k: v for k, v in SURVEY_SETTINGS.items() if k in fields}
        if kw:
            out[name] = cls(**kw)
    return out


def _survey_job(samples: str, out: str | None, filters: list[str]):
    """The survey with ``filters``: without ``out``, its estimates (dict name -> Stream) for
    the caller to report; with ``out``, its report lines (:func:`_survey_report`, which writes
    under ``out``) and no estimates to send back; or an error message. Runs in a worker
    process."""
    from windcli.estimate import estimate

    try:
        cfg = _survey_configs(filters)
        est = estimate(Path(samples) / SURVEY, None, filters=filters, configs=cfg)
        if out is None:
            return est, [], None
        return {}, _survey_report(Path(samples), Path(out), est), None
    except WindcliError as e:
        return {}, [], str(e)


def _survey_report(S: Path, O: Path, est: dict) -> list[str]:
    """Write the survey's estimates, compare them with its truth and the tower."""
    from windcli.compare import compare
    from windcli.compare.plot import plot_comparison
    from windcli.compare.report import format_table
    from windcli.estimate import format_summary, warnings_of
    from windcli.flight import Flight
    from windcli.ingest import load

    f = Flight(meta=load(S / SURVEY).meta)
    for name in est:
        f.add(est[name])
    f.write(O / "fixedwing_survey", force=True)
    lines = ["# Estimates (fixedwing_survey)", format_summary(est)]
    lines += [f"warning: {w}" for w in warnings_of(est)] + [""]  # once, not in each table
    # the first 10 s of each filter are its convergence from a calm prior, as for the quad
    comp = compare(O / "fixedwing_survey", S / SURVEY_TRUTH, airborne=True, skip_transient=10.0)
    plots = plot_comparison(comp, O / "plots" / "fixedwing_survey", force=True)
    lines += [
        "# Fixed-wing survey vs the simulated truth (first 10 s skipped)",
        format_table(comp, warnings=False),
    ]
    lines += [f"wrote {p}" for p in plots] + [""]
    if (S / SURVEY_TOWER).exists():
        comp = compare(
            O / "fixedwing_survey",
            S / SURVEY_TOWER,
            airborne=True,
            window=30.0,
            skip_transient=10.0,
        )
        lines += [
            "# Fixed-wing survey vs the 10 Hz tower (30 s means, first 10 s skipped)",
            format_table(comp, warnings=False),
            "",
        ]
    return lines


def sample_folder(samples: str | os.PathLike | None, say) -> Path:
    """The sample logs to run on: ``samples`` when given; else ``./sample_logs`` (a checkout);
    else the user cache's copy (:func:`windcli.cache.cache_dir`), made by
    :func:`windcli.sim.samples.make_samples` the first time (an installed windcli has no
    sample_logs folder beside it)."""
    if samples is not None:
        S = Path(samples)
        missing = [n for n in NEEDED if not (S / n).exists()]
        if missing:
            raise WindcliError(
                f"{S}: not the sample_logs folder (missing {', '.join(missing)}); omit --samples "
                "to use (and make, once) the samples in the user cache, or make them there with "
                f"python -m windcli.sim.samples {S}"
            )
        return S
    if all((Path("sample_logs") / n).exists() for n in NEEDED):
        return Path("sample_logs")
    from windcli import __version__
    from windcli.cache import cache_dir

    S = cache_dir(f"sample_logs-{__version__}")
    if not all((S / n).exists() for n in NEEDED):
        from windcli.atomic import check_writable
        from windcli.sim.samples import make_samples

        check_writable(S)
        say(f"making the sample logs in {S} (once; no sample_logs/ here)")
        tmp = S.with_name(S.name + f".{os.getpid()}.tmp")
        make_samples(tmp)
        try:
            os.replace(tmp, S)
        except OSError:  # another run made them meanwhile: theirs are as good
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    return S


def demo(
    samples: str | os.PathLike | None = None,
    out: str | os.PathLike = "demo",
    force: bool = False,
    progress: Callable[[str], None] | None = None,
    all_filters: bool = False,
) -> str:
    """Run the pipeline; returns the report text (also written to ``OUT/report.txt``).

    Parameters
    ----------
    samples
        Folder holding the sample logs; None: ``./sample_logs``, else the user cache's copy
        (made the first time, :func:`sample_folder`).
    out
        Output folder: ``sk8_sim.toml``, ``quad_hover/`` and ``fixedwing_survey/`` (estimates),
        ``plots/...`` and ``report.txt``. Existing outputs are replaced only with ``force``.
    progress
        Called with one line per step (default: silent).
    all_filters
        Run every filter windcli has instead of :data:`DEMO_FILTERS`.
    """
    from windcli.atomic import atomic_write
    from windcli.calibrate import calibrate, write_toml
    from windcli.compare import compare
    from windcli.compare.plot import plot_comparison
    from windcli.compare.report import format_table
    from windcli.estimate import estimate, format_summary, warnings_of

    say = progress or (lambda s: None)
    O = Path(out)
    if O.exists() and any(O.iterdir()) and not force:
        raise WindcliError(f"{O} exists and is not empty; use --force to replace its outputs")
    S = sample_folder(samples, say)
    O.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    report: list[str] = []

    def step(msg):
        say(f"[{time.perf_counter() - t_all:5.1f} s] {msg}")

    # On a first run most of the time is numba compiling the kernels (then cached on disk), so
    # the survey runs in a second process meanwhile. The default set goes there whole, compare
    # and plots included; with every filter the paper-000 ones go there and the fw-* ones run
    # here after the quad (the split balances the two cores).
    quad = None if all_filters else list(DEMO_FILTERS["multirotor"])
    fw = fixedwing_filters() if all_filters else list(DEMO_FILTERS["fixedwing"])
    if not (S / SURVEY).exists():
        fw = []
    fw_here = [f for f in fw if f.startswith("fw-")] if all_filters else []
    fw_there = [f for f in fw if f not in fw_here]
    survey = pool = None
    if fw_there:
        from concurrent.futures import ProcessPoolExecutor

        whole = "" if fw_here else " and compare it"
        step(f"estimate {SURVEY} with {', '.join(fw_there)}{whole} (in a second process)")
        pool = ProcessPoolExecutor(max_workers=1)
        survey = pool.submit(_survey_job, str(S), None if fw_here else str(O), fw_there)
    step(f"calibrate on {S / QUAD_CALIBRATION} with {QUAD_CALIBRATION_TRUTH}")
    cal = calibrate(
        S / QUAD_CALIBRATION,
        S / QUAD_CALIBRATION_TRUTH,
        MASS,
        clock_offset=TRISONICA_CLOCK_AHEAD,
        name="sk8_sim",
    )
    cal_path = write_toml(cal, O / "sk8_sim.toml")
    report += ["# Calibration (quad_calibration.bin)", cal.table(), f"wrote {cal_path}", ""]

    step(
        f"estimate {QUAD_HOVER} with "
        + ("every multirotor filter" if quad is None else ", ".join(quad))
    )
    est = estimate(S / QUAD_HOVER, cal, filters=quad, out=O / "quad_hover", force=True)
    report += ["# Estimates (quad_hover.bin)", format_summary(est)]
    report += [f"warning: {w}" for w in warnings_of(est)] + [""]
    step(f"compare with {QUAD_HOVER_TRUTH}")
    comp = compare(
        O / "quad_hover",
        S / QUAD_HOVER_TRUTH,
        offset=TRISONICA_CLOCK_AHEAD,
        skip_transient=10.0,
        window=10.0,
    )
    plots = plot_comparison(comp, O / "plots" / "quad_hover", force=True)
    report += [
        "# Quad hover vs the TriSonica capture (first 10 s skipped)",
        format_table(comp, warnings=False),
    ]
    report += [f"wrote {p}" for p in plots] + [""]

    if fw:
        est, lines = {}, []
        if fw_here:
            step(f"estimate {SURVEY} with {', '.join(fw_here)}")
            cfg = _survey_configs(fw_here)
            est.update(estimate(S / SURVEY, None, filters=fw_here, configs=cfg))
        if survey is not None:
            if not survey.done():
                step(f"wait for the second process ({SURVEY})")
            more, lines, err = survey.result()
            pool.shutdown()
            if err:
                raise WindcliError(err)
            est = {**more, **est}
        if fw_here:
            step("compare the survey with its truth and the tower")
            lines = _survey_report(S, O, {n: est[n] for n in fw})
        report += lines
    else:
        report += ["(no fixed-wing filter: the survey is not estimated)", ""]
    if not all_filters:
        report += [
            f"(the demo's filters: {', '.join(DEMO_FILTERS['multirotor'])} on the hover, "
            f"{', '.join(DEMO_FILTERS['fixedwing'])} on the survey; windcli demo --all-filters "
            "runs every filter, whose first run takes about 55 s longer: more kernels to compile)",
            "",
        ]
    step("done")
    text = "\n".join(report)
    atomic_write(O / "report.txt", text)
    return text
