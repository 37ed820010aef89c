"""The ``windcli`` command line: thin click commands over library functions.

Every command reports a problem with an input as one line ``windcli: error: FILE: problem``
and exit code 2; an unexpected failure is one line asking for a bug report and exit code 3.
"""

from __future__ import annotations

import errno
import functools
import math
import sys
from pathlib import Path

import click

from windcli import __version__
from windcli.errors import WindcliError

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3


def fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    click.echo(f"windcli: error: {message}", err=True)
    sys.exit(code)


def guarded(func):
    """Turn WindcliError into one line + exit 2, anything unexpected into one line + exit 3."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except WindcliError as e:
            fail(str(e))
        except (click.exceptions.Exit, click.ClickException, click.Abort, SystemExit):
            raise
        except KeyboardInterrupt:
            fail("interrupted", 130)
        except OSError as e:
            if e.errno not in USER_ERRNOS:
                raise_internal(e)
            # the file system said no (permissions, read-only, full): the user's to fix
            where = f"{e.filename}: " if e.filename else ""
            fail(f"{where}{e.strerror or e}")
        except Exception as e:  # never a traceback for users; WINDCLI_DEBUG=1 shows it
            raise_internal(e)

    return wrapper


#: errno values of OSErrors that are the user's to fix (exit 2, not an internal error)
USER_ERRNOS = {
    errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOENT,
    errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.ENAMETOOLONG,
}  # fmt: skip


def raise_internal(e: BaseException):
    """An unexpected exception: one line and exit 3 (the traceback with WINDCLI_DEBUG=1)."""
    import os

    if os.environ.get("WINDCLI_DEBUG"):  # the traceback, and still exit code 3
        import traceback

        traceback.print_exception(e)
        sys.exit(EXIT_INTERNAL)
    fail(
        f"internal error: {type(e).__name__}: {e} (rerun with WINDCLI_DEBUG=1 and "
        "report it at the project's issue tracker)",
        EXIT_INTERNAL,
    )


class Progress:
    """A click progress bar fed with fractions; silent for small files or off a terminal."""

    def __init__(self, label: str, size: int, threshold: int = 8 << 20):
        self.bar = None
        if size >= threshold:
            self.bar = click.progressbar(length=1000, label=label, file=sys.stderr)
            self.bar.__enter__()
        self.done = 0

    def __call__(self, fraction: float) -> None:
        if self.bar is not None:
            n = int(1000 * min(max(fraction, 0.0), 1.0))
            if n > self.done:
                self.bar.update(n - self.done)
                self.done = n

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None


class Stages:
    """Stage lines on stderr for the commands that take seconds (``windcli: estimate:
    running iekf (2 of 3) ...``, with the time since the command started): on a terminal,
    or with WINDCLI_PROGRESS=1; silent off a terminal (scripts, pipes) or with
    WINDCLI_PROGRESS=0. Given to the library functions as their ``progress`` callback."""

    def __init__(self, command: str):
        import os
        import time

        flag = os.environ.get("WINDCLI_PROGRESS")
        self.on = flag == "1" or (flag != "0" and sys.stderr.isatty())
        self.command, self.t0, self.clock = command, time.monotonic(), time.monotonic

    def __call__(self, what: str) -> None:
        if self.on:
            dt = self.clock() - self.t0
            click.echo(f"windcli: {self.command}: {what} ... [{dt:.0f} s]", err=True)


# reader options shared by ingest and info
def reader_options(f):
    from windcli.io import READERS

    opts = [
        click.option(
            "--format",
            "fmt",
            type=click.Choice(list(READERS)),
            help="Force the input format (default: detected from the content).",
        ),
        click.option("--aircraft", type=int, help="Paparazzi: the aircraft id to read (ac_id)."),
        click.option(
            "--orientuv",
            type=click.Choice(["std", "ati", "otsm"]),
            help="TriSonica: the instrument's U/V convention (default otsm).",
        ),
        click.option(
            "--bearing",
            type=float,
            help=(
                "TriSonica: bearing of the N mark; tower CSAT3: azimuth of the +x axis; "
                "degrees clockwise from true north (default 0)."
            ),
        ),
        click.option(
            "--on-vehicle",
            is_flag=True,
            default=None,
            help="TriSonica: the anemometer rides on the vehicle (measures relative air velocity).",
        ),
        click.option(
            "--system-id",
            type=int,
            help="tlog: the MAVLink system id of the vehicle to read (default: the busiest).",
        ),
        click.option(
            "--definitions",
            type=click.Path(exists=True, dir_okay=False),
            help="Paparazzi: a messages.xml or .log whose message definitions to use.",
        ),
        click.option("--height", type=float, help="Tower CSV: the measurement height to keep (m)."),
        click.option(
            "--columns",
            type=click.Path(exists=True, dir_okay=False),
            help=(
                "Tower/TriSonica/flight CSV: TOML file mapping this file's column names to "
                "windcli's (flight CSV: windcli ingest --columns-template prints one)."
            ),
        ),
        click.option(
            "--rate",
            type=float,
            help="Truth files without time stamps: the sample rate (Hz) to assume.",
        ),
        click.option(
            "--time-offset",
            type=float,
            help="Truth files: seconds to add to the file's time stamps (a known clock offset).",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _options(kw: dict) -> dict:
    keys = (
        "aircraft",
        "system_id",
        "definitions",
        "orientuv",
        "bearing",
        "on_vehicle",
        "height",
        "columns",
        "rate",
        "time_offset",
    )
    return {k: kw.get(k) for k in keys}


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="windcli")
def main():
    """windcli: small-UAV flight logs to wind measurements.

    Reads ArduPilot (.bin, .tlog), Paparazzi (.log + .data, CSV export), PX4 (.ulg), ROS
    recordings of mavros topics (.bag, .db3, .mcap, rostopic CSV folders), CSV flight records
    (AirData, DJI, any other with a column mapping), TriSonica Mini and tower anemometer files
    into Parquet flight folders.

    \b
    Examples:
      windcli ingest flight.bin -o flights/
      windcli info flights/flight
      windcli ingest --help
    """


def _columns_template(ctx, param, value):
    if not value or ctx.resilient_parsing:
        return
    from windcli.io.flight_csv import template

    click.echo(template(), nl=False)
    ctx.exit(0)


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--columns-template",
    is_flag=True,
    is_eager=True,
    expose_value=False,
    callback=_columns_template,
    help="Print a commented column mapping for --format flight-csv --columns, and exit.",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    default="flights",
    show_default=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder receiving one flight folder per log.",
)
@click.option("--force", is_flag=True, help="Replace flight folders that already exist.")
@reader_options
@guarded
def ingest(logs, out_dir, force, fmt, **kw):
    """Read logs into flight folders (one Parquet file per sensor stream).

    Prints, per stream, rows, rate, duration and columns. A log that cannot be read is
    reported in one line; the others are still ingested, and the exit code is 2.

    \b
    Examples:
      windcli ingest 00000042.BIN                      # -> flights/00000042/
      windcli ingest flight.tlog hover.ulg -o out/
      windcli ingest 09_05_13__14_38_13.log --aircraft 4
      windcli ingest anemo.txt --format trisonica --bearing 90
      windcli ingest tower.csv --height 30 --columns tower_columns.toml
      windcli ingest airdata_export.csv                # AirData / DJI CSV: recognised
      windcli ingest --columns-template > my_csv.toml  # any other CSV flight record:
      windcli ingest flight.csv --format flight-csv --columns my_csv.toml
    """
    from windcli.ingest import format_summary
    from windcli.ingest import ingest as do_ingest

    failed = 0
    for log in logs:
        size = log.stat().st_size if log.is_file() else 0
        bar = Progress(f"reading {log.name}", size)
        try:
            flight, target = do_ingest(
                log, out_dir, format=fmt, force=force, progress=bar, **_options(kw)
            )
        except WindcliError as e:
            bar.close()
            click.echo(f"windcli: error: {e}", err=True)
            failed += 1
            continue
        bar.close()
        click.echo(format_summary(flight, f"{log} -> {target}"))
    if failed:
        sys.exit(EXIT_BAD_INPUT)


@main.command()
@click.argument("path", type=click.Path(path_type=Path))
@reader_options
@guarded
def info(path, fmt, **kw):
    """Summarise a log or an ingested flight folder, without writing anything.

    \b
    Examples:
      windcli info flight.bin
      windcli info flights/flight
      windcli info 20_06_02__14_19_30.data
    """
    from windcli.ingest import format_summary, load

    size = path.stat().st_size if path.is_file() else 0
    bar = Progress(f"reading {path.name}", size)
    try:
        flight = load(path, format=fmt, progress=bar, **_options(kw))
    finally:
        bar.close()
    click.echo(format_summary(flight, str(path)))


def _list_settings(ctx, value):
    if value is None or ctx.resilient_parsing:
        return
    from windcli.estimate import list_settings

    try:
        click.echo(list_settings(value))
    except WindcliError as e:
        fail(str(e))
    ctx.exit(0)


def _triple(what: str, unit: str):
    def parse(ctx, param, value):
        if value is None:
            return (0.0, 0.0, 0.0)
        try:
            parts = tuple(float(x) for x in value.split(","))
        except ValueError:
            parts = ()
        if len(parts) != 3 or not all(math.isfinite(x) for x in parts):
            raise click.BadParameter(f"give three numbers {what} in {unit}, e.g. 0,0,90")
        return parts

    return parse


def anemometer_options(f):
    """--mount and --lever-arm: an on-vehicle anemometer's mounting and position."""
    f = click.option(
        "--lever-arm",
        callback=_triple("X,Y,Z", "m"),
        metavar="X,Y,Z",
        help="On-vehicle anemometer: its position from the centre of mass, m, body "
        "front-right-down (the body rate's term omega x r is removed). Default 0,0,0.",
    )(f)
    return click.option(
        "--mount",
        callback=_triple("ROLL,PITCH,YAW", "deg"),
        metavar="ROLL,PITCH,YAW",
        help="On-vehicle anemometer (a flight with an anemometer stream as the truth): the "
        "sensor axes relative to the body, deg (yaw 90: its x axis points right). Default "
        "0,0,0.",
    )(f)


@main.command()
@click.argument("hover_log", type=click.Path(path_type=Path))
@click.option(
    "--truth",
    "truth_log",
    type=click.Path(path_type=Path),
    help="The anemometer of the hover: a TriSonica capture, a tower CSV, a truth Parquet, or "
    "a flight with an on-vehicle anemometer. Default: the hover record's own anemometer.",
)
@click.option("--mass", type=float, help="Vehicle mass (kg); needed for the thrust and drag fits.")
@click.option(
    "--tilt-only",
    is_flag=True,
    help="Fit only the static tilt map (wind speed from the tilt), from the attitude and the "
    "truth: for records without motors, battery or IMU. The estimate filter 'static' uses it.",
)
@click.option(
    "--thrust",
    type=click.Choice(["polynomial", "projection"]),
    default="polynomial",
    show_default=True,
    help="Thrust model: eq. 34 polynomial in PWM and voltage, or the tilt projection (eq. 33).",
)
@click.option(
    "--drag",
    type=click.Choice(["quadratic", "linear", "both"]),
    default="quadratic",
    show_default=True,
    help="Drag model (eq. 7): D2 |v_r| v_r, D1 v_r, or both terms.",
)
@click.option("--name", help="Vehicle / calibration name (default: the hover log's stem).")
@click.option(
    "-o",
    "--out",
    "out_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="TOML file to write (default: calibration/NAME.toml).",
)
@click.option(
    "--clock-offset",
    type=float,
    help="Seconds the anemometer's clock runs ahead of the log's GPS time (default 0; "
    "needed when the anemometer's stamps count from an unknown start).",
)
@click.option("--start", type=float, help="Start of the hover segment (s, log time).")
@click.option("--end", type=float, help="End of the hover segment (s, log time).")
@click.option("--plot", is_flag=True, help="Save PNGs of measured vs fitted thrust and drag.")
@click.option("--force", is_flag=True, help="Replace an existing calibration file.")
@click.option(
    "--allow-narrow",
    is_flag=True,
    help="Fit even when the hover's air-relative velocity spans under 1 m/s on a horizontal "
    "body axis (refused otherwise: drag and wind cannot be told apart).",
)
@anemometer_options
@guarded
def calibrate(
    hover_log, truth_log, mass, tilt_only, thrust, drag, name, out_path, clock_offset, start, end,
    plot, force, allow_narrow, mount, lever_arm,
):  # fmt: skip
    """Fit thrust and drag models from a calibration hover and its anemometer (paper 001).

    HOVER_LOG is a log, a CSV flight record or an ingested flight folder (a CSV that needs
    a column mapping: windcli ingest it with --columns first, then calibrate the folder).
    With --tilt-only only the static tilt map is fitted, with its cross-validated error
    (records without motors, battery or IMU: a DJI/AirData CSV, 1 Hz tilt tables).

    Aligns the anemometer with the log (UTC epochs, --clock-offset, estimated lag reported),
    finds the hover, computes the body-frame drag force and the air-relative velocity, fits
    by least squares and writes calibration/NAME.toml, with each fit's error cross-validated
    on 5 time blocks and the air-relative speeds the hover covered (estimate warns when a
    flight goes 20 % beyond them).

    \b
    Examples:
      windcli calibrate sample_logs/quad_calibration.bin \\
          --truth sample_logs/quad_calibration_trisonica.txt --mass 7.91 --clock-offset 0.8
      windcli calibrate hover.bin --truth anemo.txt --mass 7.91 --drag both --plot -o sk8.toml
      windcli calibrate flights/dji_hover --tilt-only --mount 0,0,90 -o dji.toml
    """
    from windcli.calibrate import calibrate as do_calibrate
    from windcli.calibrate import calibrate_tilt, write_toml

    stem = name or hover_log.stem
    target = out_path or Path("calibration") / f"{stem}.toml"
    if target.exists() and not force:
        raise WindcliError(f"{target} exists; use --force to replace it")
    from windcli.atomic import check_writable

    check_writable(target)  # before the fit, not after it
    common = dict(name=stem, clock_offset=clock_offset, start=start, end=end,
                  mount_deg=mount, lever_arm=lever_arm, progress=Stages("calibrate"))  # fmt: skip
    if tilt_only:
        cal = calibrate_tilt(hover_log, truth_log, **common)
    else:
        if mass is None:
            raise WindcliError(
                "--mass is needed for the thrust and drag fits (or --tilt-only for the tilt map)"
            )
        cal = do_calibrate(hover_log, truth_log, mass, thrust=thrust, drag=drag,
                           allow_narrow=allow_narrow, **common)  # fmt: skip
    click.echo(cal.table())
    click.echo(f"wrote {write_toml(cal, target)}")
    if plot:
        from windcli.calibrate import plot_calibration

        for p in plot_calibration(cal, target.parent):
            click.echo(f"wrote {p}")


@main.command()
@click.argument("log", type=click.Path(path_type=Path))
@click.option(
    "--calibration",
    "calibration_path",
    default=None,
    type=click.Path(path_type=Path),
    help="Calibration TOML of the vehicle (from windcli calibrate); the multirotor filters "
    "need it, the fixed-wing ones do not.",
)
@click.option(
    "--filter",
    "filters",
    default=None,
    help="Comma-separated estimators: iekf, ekf, tekf, static (multirotor, paper 001), mekf, "
    "v-ukf, va-ukf (fixed-wing, paper 000), fw-iekf, fw-ekf, fw-ekf-euler (fixed-wing, paper "
    "002), triangle (the direct wind triangle, the fixed-wing baseline). Default: every one the "
    "log's vehicle type, streams and calibration allow.",
)
@click.option("--start", type=float, help="Start time (s, log time).")
@click.option("--end", type=float, help="End time (s, log time).")
@click.option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder receiving one estimates Parquet file per filter (default: estimates/LOGSTEM).",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="TOML file of filter settings, one table per filter ([iekf] q_wind = 1.0 ...).",
)
@click.option("--force", is_flag=True, help="Replace estimates that already exist.")
@click.option(
    "--strict",
    is_flag=True,
    help="Exit with code 1 when a filter is unhealthy (health != 0) on more than 10 % of its "
    "rows (the estimates are still written).",
)
@click.option(
    "--list-settings",
    metavar="FILTER",
    is_eager=True,
    expose_value=False,
    callback=lambda ctx, param, value: _list_settings(ctx, value),
    help="Print FILTER's settings (for a --config table): default, expected form, meaning "
    "and units; then exit.",
)
@guarded
def estimate(log, calibration_path, filters, start, end, out_dir, config_path, force, strict):
    """Run wind estimators offline on a log and write their estimates.

    Each filter's estimates (time, wind_n/e/d and their standard deviations, the other
    states, NIS per measurement, the health bits: 0 = healthy) go to OUT/<filter>.parquet;
    a summary per filter is printed, its warnings (degraded sensors, health episodes) go to
    stderr as "windcli: warning: FILTER: ...".

    \b
    Examples:
      windcli estimate sample_logs/quad_hover.bin --calibration calibration/sk8_paper.toml
      windcli estimate flights/hover --calibration calibration/sk8.toml --filter iekf,tekf -o est/
      windcli estimate sample_logs/fixedwing_survey.data --filter mekf --config my_noise.toml
      windcli estimate sample_logs/fixedwing_survey.data --filter mekf --strict
      windcli estimate --list-settings iekf
    """
    from windcli.estimate import estimate as do_estimate
    from windcli.estimate import format_summary, unhealthy, warnings_of
    from windcli.filters import FILTERS

    names = None if filters is None else [f.strip() for f in filters.split(",") if f.strip()]
    unknown = [f for f in names or () if f not in FILTERS]
    if unknown:
        raise WindcliError(
            f"unknown filter(s) {', '.join(unknown)}; available: {', '.join(FILTERS)}"
        )
    out = out_dir or Path("estimates") / log.stem
    configs = None
    if config_path is not None:  # read before any work: a bad key fails at once
        from windcli.estimate import read_configs

        configs = read_configs(config_path)
    results = do_estimate(
        log, calibration_path, filters=names, start=start, end=end, out=out, force=force,
        configs=configs, progress=Stages("estimate"),
    )  # fmt: skip
    click.echo(format_summary(results))
    for line in warnings_of(results):
        click.echo(f"windcli: warning: {line}", err=True)
    click.echo(f"wrote {out}/")
    if strict:
        bad = unhealthy(results)
        for line in bad:
            click.echo(f"windcli: --strict: {line}", err=True)
        if bad:
            sys.exit(1)


def _lag_option(ctx, param, value):
    if value is None or value == "auto":
        return value
    try:
        return float(value)
    except ValueError:
        raise click.BadParameter("give 'auto' or a number of seconds, e.g. --lag 0.4") from None


@main.command()
@click.argument("estimates", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--truth",
    "truth_path",
    type=click.Path(path_type=Path),
    help="Ground truth: tower CSV, TriSonica log, NAME_truth.parquet from windcli simulate, or "
    "a flight with an on-vehicle anemometer (see --mount, --lever-arm).",
)
@click.option(
    "--against-onboard",
    "onboard_log",
    type=click.Path(path_type=Path),
    help="Compare instead with the autopilot's own wind estimate in this log (ArduPilot "
    "NKF2/XKF2, PX4 wind, Paparazzi WIND_INFO_RET, MAVLink WIND), as a peer.",
)
@click.option(
    "--truth-format",
    type=click.Choice(["auto", "tower", "trisonica", "truth"]),
    default="auto",
    show_default=True,
    help="Format of the truth file (truth: the simulator's Parquet truth).",
)
@click.option(
    "--height",
    type=float,
    help="Tower level to compare with (m); default the nearest to the aircraft's mean height.",
)
@click.option(
    "--offset",
    type=float,
    help="Seconds the truth's clock runs ahead of the log's (needed when one has no UTC time).",
)
@click.option(
    "--lag",
    callback=_lag_option,
    metavar="auto|S",
    help="Apply a lag of the estimates behind the truth: 'auto' (estimated) or seconds. "
    "The estimated lag is always reported.",
)
@click.option("--start", type=float, help="Start of the comparison (s, estimates' clock).")
@click.option("--end", type=float, help="End of the comparison (s, estimates' clock).")
@click.option("--airborne", is_flag=True, help="Compare only the airborne part of the flight.")
@click.option(
    "--skip-transient",
    type=float,
    default=0.0,
    show_default=True,
    help="Seconds left out after each filter's first estimate (its convergence).",
)
@click.option("--window", type=float, help="Also compare block means over WINDOW seconds.")
@click.option(
    "--min-speed",
    type=float,
    default=1.0,
    show_default=True,
    help="Truth speed (m/s) below which direction errors are left out.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--csv", "as_csv", is_flag=True, help="Print the report as CSV, one row a filter.")
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder receiving compare_timeseries.png, compare_error_hist.png, compare_scatter.png.",
)
@click.option(
    "--max-rmse",
    type=float,
    help="Exit with code 1 when a filter's horizontal speed RMSE exceeds this (m/s).",
)
@click.option(
    "--aligned",
    "aligned_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the paired samples (estimates at the truth times) to this Parquet file.",
)
@click.option(
    "--healthy-only",
    is_flag=True,
    help="Score only the samples where the estimates are healthy (health == 0); estimates "
    "without a health column count whole (a note says so).",
)
@click.option("--force", is_flag=True, help="Replace an existing --aligned file or plots.")
@anemometer_options
@guarded
def compare(
    estimates,
    truth_path,
    onboard_log,
    truth_format,
    height,
    offset,
    lag,
    start,
    end,
    airborne,
    skip_transient,
    window,
    min_speed,
    as_json,
    as_csv,
    plot_dir,
    max_rmse,
    aligned_path,
    healthy_only,
    force,
    mount,
    lever_arm,
):
    """Compare wind estimates with a ground truth: mean error / RMSE table, plots.

    ESTIMATES are folders written by windcli estimate (or their <filter>.parquet files);
    each filter is one row. The truth is put on the log's clock by the UTC times of both
    and --offset; the lag of each filter behind the truth is estimated by cross-correlation
    and reported (applied with --lag auto). Errors are estimate - truth; directions are
    meteorological (FROM, degrees clockwise from north). The healthy column is the share
    of each filter's rows in the window with health == 0; the filters' warnings are listed
    under the table.

    \b
    Examples:
      windcli compare estimates/quad_hover --truth sample_logs/quad_hover_truth.parquet
      windcli compare estimates/quad_hover --truth sample_logs/quad_hover_trisonica.txt \\
          --offset 0.8 --lag auto --skip-transient 10 --window 10 --plot plots/
      windcli compare est/a est/b/tekf.parquet --truth tower.csv --height 45 --json
      windcli compare est/hover --truth anemo.txt --max-rmse 1.5 --aligned paired.parquet
      windcli compare est/flight --against-onboard flight.bin
      windcli compare est/survey --truth survey_truth.parquet --healthy-only
    """
    from windcli.compare.core import compare as do_compare
    from windcli.compare.plot import plot_comparison, plot_targets
    from windcli.compare.report import check_target, format_table, to_csv, to_json, write_aligned

    if as_json and as_csv:
        raise WindcliError("--json and --csv exclude each other")
    if (truth_path is None) == (onboard_log is None):
        raise WindcliError("give either --truth FILE or --against-onboard LOG")
    if onboard_log is not None:
        from windcli.compare.core import onboard_truth

        truth_path = onboard_truth(onboard_log)
    if max_rmse is not None and not max_rmse > 0:
        raise WindcliError(f"--max-rmse must be > 0 m/s, not {max_rmse}")
    if aligned_path is not None:  # before any work
        check_target(aligned_path, force)
    if plot_dir is not None:
        plot_targets(plot_dir, force)
    result = do_compare(
        list(estimates),
        truth_path,
        truth_format=truth_format,
        height=height,
        offset=offset,
        lag=lag,
        start=start,
        end=end,
        airborne=airborne,
        skip_transient=skip_transient,
        window=window,
        min_speed=min_speed,
        healthy_only=healthy_only,
        mount_deg=mount,
        lever_arm=lever_arm,
        progress=Stages("compare"),
    )
    scripted = as_json or as_csv
    if as_json:
        click.echo(to_json(result))
    elif as_csv:
        click.echo(to_csv(result), nl=False)
    else:
        click.echo(format_table(result))
    if aligned_path is not None:
        click.echo(f"wrote {write_aligned(result, aligned_path, force)}", err=scripted)
    if plot_dir is not None:
        for p in plot_comparison(result, plot_dir, force):
            click.echo(f"wrote {p}", err=scripted)
    if max_rmse is not None:
        over = result.over(max_rmse)
        if over:
            each = ", ".join(f"{r.label} {r.metrics['speed_rmse']:.3f} m/s" for r in over)
            click.echo(
                f"windcli: horizontal speed RMSE above --max-rmse {max_rmse:g} m/s: {each}",
                err=True,
            )
            sys.exit(1)


def _wind_mean(value: str | None):
    if value is None:
        return None
    try:
        parts = [float(x) for x in value.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3:
        raise click.BadParameter("give three numbers N,E,D in m/s, e.g. --wind-mean=-2,-5,0")
    return tuple(parts)


@main.command()
@click.argument("scenario")
@click.option("--seed", default=0, show_default=True, help="Seed of all random numbers.")
@click.option("--duration", type=float, help="Flight duration (s); default per scenario.")
@click.option(
    "--wind-mean",
    help="Mean wind N,E,D in m/s, the direction it blows TO (e.g. -2.4,-6.6,0).",
)
@click.option(
    "--wind-from",
    type=(float, float),
    help="Mean wind as SPEED DIRECTION: m/s and degrees it comes FROM (e.g. 7 250).",
)
@click.option("--turbulence", type=float, help="Turbulence intensity sigma (m/s); 0 for none.")
@click.option("--length", type=float, help="Turbulence length scale (m).")
@click.option(
    "--sensor-errors",
    default="ideal",
    show_default=True,
    metavar="ideal|realistic|FILE.toml",
    help="Sensor, vehicle and environment errors (fixed-wing: pitot scale, vane offsets, "
    "IMU misalignment, GPS latency, ...; quad: a drag and thrust no fitted form matches, "
    "IMU biases, coloured GPS, the anemometer mast away from the hover; see "
    "windcli/sim/errors.py). ideal: the filters' own models; realistic: drawn per seed from "
    "documented ranges.",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    default="simulated",
    show_default=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder receiving the logs, the truth and a description.",
)
@click.option("--name", help="File name stem (default: the scenario name).")
@click.option("--plot", is_flag=True, help="Also save NAME_truth.png (wind, path, attitude).")
@click.option(
    "--force", is_flag=True, help="Replace the files of an earlier simulation of the same name."
)
@click.option(
    "--anemometer",
    type=click.Choice(["mast", "onboard"]),
    default="mast",
    show_default=True,
    help="Quad scenarios: the TriSonica on a mast at the hover point, or riding on the vehicle.",
)
@click.option(
    "--yaw-rate", type=click.FloatRange(-90, 90), default=0.0, metavar="DEG_S",
    help="Quad scenarios: turn through the hover at this yaw rate (deg/s; 0: hold the heading). "
    "A turning hover lets the filters estimate the accelerometer bias (README).",
)  # fmt: skip
@guarded
def simulate(
    scenario,
    seed,
    duration,
    wind_mean,
    wind_from,
    turbulence,
    length,
    sensor_errors,
    out_dir,
    name,
    plot,
    force,
    anemometer,
    yaw_rate,
):
    """Simulate a flight with known truth and write it in the real log formats.

    \b
    Scenarios:
      quad-hover         quadcopter holding position in turbulent wind  -> .bin + TriSonica
      quad-calibration   long hover through several wind levels         -> .bin + TriSonica
      fixedwing-survey   box survey at 15 m/s (paper 000)               -> Paparazzi + tower CSV
      fixedwing-helix    MTD2 descending helix (paper 002)              -> .bin
    Every flight also gets NAME_truth.parquet (the state at the IMU rate) and NAME_README.txt.

    \b
    Examples:
      windcli simulate quad-hover --seed 3 -o sim/ --plot
      windcli simulate quad-hover --wind-from 9 270 --turbulence 1.5 --duration 300
      windcli simulate quad-calibration --seed 3 --sensor-errors realistic --yaw-rate 1
      windcli simulate fixedwing-survey --seed 1 -o sim/ && windcli ingest sim/fixedwing_survey.log
      windcli simulate fixedwing-survey --seed 1000 --sensor-errors realistic -o sim/
    """
    from windcli.sim import scenarios

    stem = name or scenario.replace("-", "_")
    old = scenarios.existing_outputs(out_dir, stem)  # before the simulation runs
    if old and not force:
        raise WindcliError(
            f"{out_dir} already holds a simulation named {stem} ("
            + ", ".join(p.name for p in old)
            + "); use --force to replace it, or --name / -o for another"
        )
    mean = _wind_mean(wind_mean)
    if wind_from is not None:
        if mean is not None:
            raise click.BadParameter("give --wind-mean or --wind-from, not both")
        mean = scenarios._from(*wind_from)
    turn = {}
    if yaw_rate:
        if not scenario.startswith("quad-"):
            raise click.BadParameter(
                f"--yaw-rate is for the quad scenarios, not {scenario}", param_hint="--yaw-rate"
            )
        turn["yaw_rate_deg_s"] = yaw_rate
    say = Stages("simulate")
    say(f"simulating {scenario} (seed {seed})")
    result = scenarios.run(
        scenario,
        seed=seed,
        duration=duration,
        wind_mean=mean,
        turbulence=turbulence,
        length=length,
        sensor_errors=sensor_errors,
        **turn,
    )
    for p in old:  # an earlier seed's plot or tower file must not stay beside the new one
        p.unlink()
    say(f"writing {out_dir}")
    files = scenarios.write(result, out_dir, name, anemometer=anemometer)
    if plot:
        from windcli.sim.plot import plot_truth

        say("plotting the truth")
        files.append(plot_truth(result, Path(out_dir) / f"{stem}_truth.png"))
    click.echo(scenarios.describe(result, files))


def engine_options(f):
    """--workers, --scheduler, --dask, --memory-limit: where batch and campaign run
    (:func:`windcli.batch.map_tasks`)."""
    for opt in reversed((
        click.option("--workers", type=click.IntRange(min=1),
                     help="Processes (default: all cores)."),
        click.option("--scheduler", metavar="tcp://HOST:PORT",
                     help="Run on this Dask cluster's scheduler."),
        click.option("--dask", type=click.Choice(["local"]),
                     help="Start a Dask LocalCluster of --workers processes (pip install "
                     "'windcli[distributed]')."),
        click.option("--memory-limit", default="auto", show_default=True,
                     help="Memory per Dask worker (e.g. 4GB); a task that needs more fails "
                     "alone."),
    )):  # fmt: skip
        f = opt(f)
    return f


@main.command()
@click.argument("source", type=click.Path(path_type=Path))
@click.option(
    "-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
    default=Path("batch"), show_default=True,
    help="Folder receiving a folder per flight and batch.parquet / batch.csv.",
)  # fmt: skip
@engine_options
@click.option("--force", is_flag=True, help="Rerun the flights whose inputs are unchanged too.")
@click.option(
    "--max-rmse", type=click.FloatRange(min=0, min_open=True),
    help="A flight whose horizontal speed RMSE exceeds this (m/s) counts as failed (exit 1).",
)  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print the records as JSON.")
@guarded
def batch(source, out_dir, workers, scheduler, dask, memory_limit, force, max_rmse, as_json):
    """Ingest, estimate and compare many flights: a manifest TOML or a folder of logs.

    Each flight goes to OUT/NAME/ (its estimates, compare.json, batch.json); one table of
    per-flight, per-filter figures to OUT/batch.parquet and OUT/batch.csv; a summary per
    filter is printed. A flight that fails is recorded with its reason and does not stop
    the others; a flight whose inputs (sha256) and settings are unchanged is not rerun
    (--force reruns it). Exit code 0 when all succeeded, 1 when any flight failed or
    exceeded --max-rmse, 2 for a bad manifest. The manifest's keys: windcli/batch.py.

    \b
    Examples:
      windcli batch sample_logs -o out/batch
      windcli batch flights.toml -o out/campaign --workers 8 --max-rmse 1.5
      windcli batch flights.toml --dask local --workers 4 --memory-limit 4GB
      windcli batch flights.toml --scheduler tcp://10.0.0.5:8786 --json
    """
    from windcli.batch import batch as do_batch
    from windcli.batch import records_json

    result = do_batch(
        source, out_dir, workers=workers, scheduler=scheduler, dask=dask,
        memory_limit=memory_limit, force=force, max_rmse=max_rmse,
        progress=lambda s: click.echo(f"windcli: batch: {s}", err=True),
    )  # fmt: skip
    if as_json:
        click.echo(records_json(result))
    else:
        click.echo(result.summary())
        for p in result.files:
            click.echo(f"wrote {p}")
    if result.failed:
        sys.exit(1)


@main.command()
@click.argument("scenario", metavar="SCENARIO")
@click.option("-n", "n", type=click.IntRange(min=1), help="Runs (default 50 / 200 / 20).")
@click.option("--filters", help="Comma-separated filters (default: the campaign's set).")
@click.option(
    "--sensor-errors", default="ideal", show_default=True, metavar="ideal|realistic|FILE.toml",
    help="Sensor-error profile of the simulated flights (windcli/sim/errors.py).",
)  # fmt: skip
@click.option(
    "--seeds", metavar="A:B",
    help="Seeds A to B-1, or A: for N from A (default: the held-out 1000:1000+N; the "
    "filters were tuned on 0-99).",
)  # fmt: skip
@click.option(
    "--duration", type=click.FloatRange(min=0, min_open=True),
    help="Flight duration (s); default 90 / 150 / 60.",
)  # fmt: skip
@click.option("--tables", help="quad-hover: the tables, e.g. VI or VI,VIII (default all).")
@click.option(
    "--yaw-sweep", metavar="CAL,TEST",
    help="quad-hover: the vehicle turns through its calibration and test hovers at these "
    "yaw rates (deg/s, e.g. 1,6; default 0,0: one heading).",
)  # fmt: skip
@engine_options
@click.option(
    "-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
    default=Path("campaign"), show_default=True,
    help="Folder receiving SCENARIO.parquet, SCENARIO.csv (one row per run and filter) and "
    "SCENARIO.txt (the printed tables).",
)  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print the summary and records as JSON.")
@guarded
def campaign(scenario, n, filters, sensor_errors, seeds, duration, tables, yaw_sweep, workers,
             scheduler, dask, memory_limit, out_dir, as_json):  # fmt: skip
    """Run a paper's Monte-Carlo campaign on simulated flights and print its tables.

    SCENARIO: quad-hover (paper 001 Tables VI-VIII), fixedwing-survey (paper 000 Table 3)
    or fixedwing-helix (paper 002 Fig. 3). One row per run and filter (seed, RMSE per state
    group, NEES, healthy fraction) goes to OUT/SCENARIO.parquet and .csv; the summary tables
    (RMSE, NEES and its 95 % band) are printed, with whether the seeds are the tuning set.
    Runs on local processes or Dask, as windcli batch; the same figures either way.

    \b
    Examples:
      windcli campaign fixedwing-survey -n 200 --filters mekf,v-ukf,va-ukf
      windcli campaign quad-hover -n 50 --tables VI --sensor-errors realistic
      windcli campaign fixedwing-helix -n 20 --seeds 1000:1020 --dask local --workers 4
    """
    from windcli.campaign import print_progress, result_json, run

    options = {} if tables is None else {"tables": tables}
    if yaw_sweep is not None:
        options["yaw_sweep"] = yaw_sweep
    result = run(
        scenario, n=n, filters=filters, sensor_errors=sensor_errors, seeds=seeds,
        duration=duration, workers=workers, scheduler=scheduler, dask=dask,
        memory_limit=memory_limit, out=out_dir, progress=print_progress, **options,
    )  # fmt: skip
    if as_json:
        click.echo(result_json(result))
        return
    click.echo(result.text)
    for p in result.files:
        click.echo(f"wrote {p}")


if __name__ == "__main__":  # pragma: no cover
    main()


@main.command()
@click.option(
    "--samples",
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder holding the sample logs. Default: ./sample_logs in a checkout, else a copy "
    "in the user cache (~/.cache/windcli, or $WINDCLI_CACHE), simulated the first time.",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("demo"),
    show_default=True,
    help="Folder receiving the calibration, estimates, plots and report.txt.",
)
@click.option("--force", is_flag=True, help="Replace the outputs of an earlier demo.")
@click.option(
    "--all-filters",
    is_flag=True,
    help="Run every filter windcli has (its first run takes about 55 s longer: more kernels "
    "to compile).",
)
@guarded
def demo(samples, out_dir, force, all_filters):
    """Run the whole pipeline on the bundled sample logs.

    Calibrates the simulated quadcopter on its calibration hover, estimates the test hover
    (IEKF, EKF and static tilt map of paper 001) and the fixed-wing survey (MEKF-Wind of paper
    000 and the model-free triangle), compares each with its truth and prints the tables;
    progress goes to stderr. The first run also compiles the filters' kernels, once.

    \b
    Examples:
      windcli demo
      windcli demo --all-filters -o /tmp/demo --force
      windcli demo --samples path/to/sample_logs -o /tmp/demo --force
    """
    from windcli.demo import demo as run_demo

    text = run_demo(
        samples,
        out_dir,
        force=force,
        progress=lambda s: click.echo(s, err=True),
        all_filters=all_filters,
    )
    click.echo(text)
    click.echo(f"wrote {out_dir}/report.txt")
