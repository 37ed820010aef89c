"""The library behind ``windcli demo``: the whole pipeline on the bundled ``sample_logs/``.

Calibrate the simulated SK8-like quadcopter on its calibration hover (TriSonica on a mast),
estimate the wind of the test hover with every multirotor filter, estimate the fixed-wing
survey with every fixed-wing filter windcli has, compare each with its truth (the
anemometer / the simulator's truth file, and the 10 Hz tower as 30 s means), print the tables
(each filter's summary with its healthy fraction, its warnings below it) and write the
estimates, calibration and plots under one folder.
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


def _estimate_survey(samples: str, filters: list[str]):
    """Estimates of the survey with ``filters`` (dict name -> Stream), or an error message.
    Runs in a worker process."""
    from windcli.estimate import estimate

    try:
        cfg = _survey_configs(filters)
        return estimate(Path(samples) / SURVEY, None, filters=filters, configs=cfg), None
    except WindcliError as e:
        return {}, str(e)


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

    # the paper-000 fixed-wing filters run in a second process meanwhile, the rest here after
    # the quad (on a first run most of the time is numba compiling the kernels, which then
    # sit in the on-disk cache; the split balances the two cores)
    fw = fixedwing_filters()
    survey = pool = None
    fw_here = [f for f in fw if f.startswith("fw-")]
    fw_there = [f for f in fw if f not in fw_here]
    if fw and (S / SURVEY).exists():
        from concurrent.futures import ProcessPoolExecutor

        if fw_there:
            step(f"estimate {SURVEY} with {', '.join(fw_there)} (in a second process)")
            pool = ProcessPoolExecutor(max_workers=1)
            survey = pool.submit(_estimate_survey, str(S), fw_there)
    else:
        fw = []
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

    step(f"estimate {QUAD_HOVER} with every multirotor filter")
    est = estimate(S / QUAD_HOVER, cal, out=O / "quad_hover", force=True)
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
        est = {}
        if fw_here:
            step(f"estimate {SURVEY} with {', '.join(fw_here)}")
            cfg = _survey_configs(fw_here)
            est.update(estimate(S / SURVEY, None, filters=fw_here, configs=cfg))
        if survey is not None:
            more, err = survey.result()
            pool.shutdown()
            if err:
                raise WindcliError(err)
            est = {**more, **est}
        step("compare the survey with its truth and the tower")
        report += _survey_report(S, O, {n: est[n] for n in fw})
    else:
        report += ["(no fixed-wing filter: the survey is not estimated)", ""]
    step("done")
    text = "\n".join(report)
    atomic_write(O / "report.txt", text)
    return text
