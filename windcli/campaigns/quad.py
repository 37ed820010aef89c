"""Monte-Carlo campaign of paper 001 Section IV-E on simulated hovers: Tables VI-VIII shapes.

    windcli campaign quad-hover [-n 50] [--duration 90] [--workers 2] [--seeds 1000:1050]
        [--sensor-errors ideal|realistic|FILE.toml] [--tables VI,VII,VIII] [--filters ...]
    python benchmarks/quad_campaign.py [-n 50] [--duration 90] [--workers 2]
        [--seed0 1000] [--sensor-errors ideal|realistic|FILE.toml] [--calibration auto]
        [--tables VI,VII,VIII]

For each of ``n`` seeded ``quad-hover`` flights (7 m/s from 250 deg, 1 m/s von Karman
turbulence, the SK8-like simulator with quadratic drag), the EKF, the IEKF and the TEKF run
with three model settings, each calibrated once by ``windcli.calibrate.calibrate`` on the
bundled simulated calibration hover (``sample_logs/quad_calibration.bin`` + its TriSonica
capture), as a user would:

* Table VI: polynomial thrust (eq. 34), quadratic drag;
* Table VII: projection thrust (eq. 33), quadratic drag;
* Table VIII: polynomial thrust, linear drag (the truth is quadratic).

Initial estimates are drawn per run as in Section IV-E, ``X0_hat ~ N(mu0, P0)`` with
``mu0 = 0`` (and the identity quaternion) and ``P0 = diag(1^2, ..., 0.1^2)``. How the printed
P0 (12 entries for 13 states) is read here: position, ``v_r`` and horizontal wind get std 1
(m, m/s), the vertical wind 0.1 m/s; position is drawn about the first GPS fix (``mu0 = 0``
is the hover point of the paper's flights); ``v_r`` and wind about 0, so the filters start
~7 m/s off in wind and in air-relative velocity as in the paper; the attitude about the
identity (``--attitude-init identity``, level and facing north, i.e. 30 deg off in heading
and ~13 deg in tilt here) with ``attitude_std`` (default 0.6 rad) in P0, or about the logged
attitude (``logged``). The TEKF draws position, ground velocity and wind the same way. The
EKF and IEKF of one run start from the same draw. The filters' P0 is the draw's covariance.

Seeds: the filters' noise settings (``q_wind`` ...) were tuned on seeds 0-99; report on
held-out seeds, 1000 and up (the default of the commands; :func:`campaign` keeps 0). The
printout says which set the seeds belong to (:func:`windcli.campaign.seed_note`).

Sensor errors (``--sensor-errors``, :mod:`windcli.sim.errors`, ``kind="quad"``): ``ideal``
is the simulator whose drag and thrust are the filters' models; ``realistic`` draws a true
vehicle per seed (drag with a rotor share, airspeed-dependent thrust, an ESC curve), IMU
biases, coloured GPS errors and a mast 20 m from the hover point. Calibration
(``--calibration``): ``bundled`` (the sample calibration hover, one vehicle for all runs, as
before) or ``per-seed`` (seed ``s``'s own ``quad-calibration`` flight with the same profile,
i.e. the same true vehicle, calibrated by ``windcli.calibrate.calibrate`` on its log and its
TriSonica capture, the hover segment given as 20 s .. end - 20 s); ``auto`` (default):
bundled for ``ideal``, per-seed otherwise.

Printed, per table: ``RMSE_i(t) = sqrt(mean_j (X_ij(t) - X_hat_ij(t))^2)`` over the runs
(the paper's definition) of the north and east wind, averaged over the whole run, over its
first 10 s (the transient) and after; and for every filter the NEES of each wind component
(``mean_j e_ij^2 / sigma_ij^2``, 1 dof per run, so ``chi2(n)/n`` distributed) averaged after
10 s, with the fraction of time steps inside the two-sided 95 % band; the same for the
vertical wind (``v_wz``: RMSE and NEES after 10 s; ``wind_d`` is drawn with std 0.1 m/s),
the median over the runs of each run's RMSE after 10 s (one collapsed calibration dominates
the RMSE over the runs), and with per-seed calibrations the tables again without the seeds
whose eq. 34 fit left over 20 % of the hover samples out (:func:`_trusted`).

Measured (Table VI: polynomial thrust, quadratic drag; seeds 1000-1049, held out; 90 s;
2-core machine, 50 s ideal, 91 s realistic; ``iekf`` and ``ekf`` with their default
``model = "realistic"``, ``iekf-paper`` the paper's filter on the same runs)::

    python benchmarks/quad_campaign.py -n 50 --seed0 1000 --tables VI \
        --sensor-errors ideal|realistic

    N / E after 10 s (m/s)        RMSE over runs      median per run   NEES N / E     v_wz RMSE,NEES
    ideal, bundled calibration
      IEKF                        0.249 / 0.178       0.215 / 0.173    0.25 / 0.23    0.59, 1.71
      EKF                         0.253 / 0.180       0.219 / 0.179    0.26 / 0.25    0.59, 1.71
      IEKF-PAPER                  0.258 / 0.201       0.226 / 0.183    0.63 / 0.58    0.62, 15.2
      TEKF                        0.635 / 0.548       0.647 / 0.549    0.67 / 0.67    0.76, 0.85
    realistic (per-seed calibration, same true vehicle), all 50 runs
      IEKF                        0.625 / 0.401       0.502 / 0.347    1.36 / 0.76    1.12, 0.77
      EKF                         0.634 / 0.418       0.502 / 0.350    1.40 / 0.83    1.12, 0.77
      IEKF-PAPER                  0.637 / 0.378       0.487 / 0.274    3.42 / 1.53    1.19, 10.9
      TEKF                        0.870 / 0.675       0.802 / 0.635    1.16 / 0.91    1.01, 1.09
    realistic, turning hovers (--yaw-sweep 1,6: calibration 1 deg/s, test 6 deg/s; 115 s)
      IEKF                        0.266 / 0.291       0.268 / 0.277    0.52 / 0.64    1.28, 1.00
      EKF                         0.364 / 0.357       0.276 / 0.284    1.04 / 0.97    1.29, 1.01
      IEKF-PAPER                  0.524 / 0.389       0.432 / 0.390    2.46 / 2.04    1.27, 11.9
      TEKF                        0.797 / 0.638       0.763 / 0.617    1.04 / 0.94    1.03, 1.13

A turning hover makes the per-flight accelerometer bias observable (the IEKF and EKF then
estimate it: ``Config.accel_bias_yaw_span``) and keeps the anemometer's north-mark error out
of the calibration's ``d0``, which is then the accelerometer's offset alone and is read as
such (``Config.drag_offset``: the bias state starts at ``d0 / m``; a force ``d0`` in the
dynamics pushed the tilt and the wind). North 0.625 -> 0.473 m/s with the bias estimated,
0.266 with ``d0`` read as the offset. The error budget before that last step (tuning seeds
16-63, ``--yaw-sweep 1,6``; IEKF N / E): all 0.478 / 0.394; no per-flight accelerometer
bias 0.445 / 0.382; mast at the hover point 0.454 / 0.352; no vehicle accelerometer offset
0.346 / 0.341 (the lead to ``drag_offset``); rates 1,3 0.470 / 0.415 and 2,6 0.472 / 0.390.
On realistic vehicles at one heading the
ordering IEKF <= EKF < TEKF holds (north and east), no run is over 2 m/s and no calibration
collapsed; the default's NEES is inside 0.5-2 (the paper's filter is
overconfident, north 3.4, vertical 11) at the same RMSE. On ideal vehicles the default is
conservative (NEES 0.25: its consider states stand for biases and scale errors the ideal
simulator does not have). The north error is what is left above 0.45 m/s (below). Before
calibrate applied the mast lag (the same command at commit b4b07d1), realistic gave IEKF
1.451 / 1.938 (median 0.556 / 0.519, NEES 28.8 / 50.8, vertical NEES 2500): on 9 of the 50
seeds the eq. 34 fit against the unshifted truth left 1450-5590 of 5610 samples below its
vertex and the thrust model was useless.

Error budget (IEKF, realistic, tuning seeds 0-15, one error source removed at a time, with
the calibrate of that moment: lag not applied, eq. 34's curvature dropped when over 5 % of the
hover fell; RMSE over runs N / E, median N / E): all 0.87 / 0.55 (0.72 / 0.46); no IMU biases
0.62 / 0.53 (0.51 / 0.36); no accelerometer bias 0.64 / 0.55 (0.46 / 0.38); no gyro bias
0.78 / 0.60; no anemometer heading error (N(0, 2 deg)) 0.78 / 0.55 (0.55 / 0.43); mast at the
hover point 0.81 / 0.40 (vertical 2.6 -> 0.73); GPS ideal, airspeed-independent thrust or
eq. 7 drag form: within 0.05; biases, mast and heading all removed 0.48 / 0.31 (0.31 / 0.24).
The north error left is systematic per run (a calibration's anemometer heading error turns
the wind by it, mostly across the 250 deg wind, i.e. north-south; a per-flight accelerometer
bias shifts the drag), which is why its NEES stays at 3.4.

How the realistic preset was chosen (IEKF, realistic, tuning seeds 16-63, lag applied; N / E
RMSE, NEES N / E, vertical NEES): paper 0.707 / 0.373, 4.30 / 1.58, 11.4; drag and thrust
scales considered 0.706 / 0.371, 3.83 / 0.98, 1.0; + gyro bias estimated and accelerometer
bias considered with P0 0.06 m/s^2 0.648 / 0.363, 2.06 / 0.77, 0.9; the same with 0.09 m/s^2
(the default) 0.663 / 0.397, 1.57 / 0.78, 0.8. On seeds 0-15, estimating the accelerometer
bias instead of considering it moved it with the model's other errors (east 0.42 -> 0.55
m/s), and an estimated drag scale settled at 1.6-2.0 on an ideal hover whose true scale is 1
(seed 0, std 0.06; east 0.44 -> 0.80 m/s): hence consider states.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from windcli.campaign import Engine, Outcome, seed_batches

SCENARIO = "quad-hover"
TABLES = {
    "VI": ("polynomial", "quadratic"),
    "VII": ("projection", "quadratic"),
    "VIII": ("polynomial", "linear"),
}
FILTERS = ("ekf", "iekf", "iekf-paper", "tekf")
CHOICES = DEFAULT_FILTERS = FILTERS  #: the filters it can run, and runs by default
DEFAULT_N, DEFAULT_DURATION = 50, 90.0
#: the campaign's own settings (:func:`execute`); sensor errors of the quad kind
OPTIONS = ("tables", "calibration", "attitude_init", "attitude_std", "gate", "yaw_sweep")
ERRORS_KIND = "quad"
BATCH = 5  # seeds simulated in one vectorised loop (one task)
#: campaign names that are a registered filter with other settings: the paper's IEKF (no
#: estimated or consider states, the calibration taken as exact) beside the default one
VARIANTS = {"iekf-paper": ("iekf", {"model": "paper"})}
DT_GRID = 0.1  # s, the common time grid of the error series
TRANSIENT = 10.0  # s
#: hover segment given to calibrate() on the per-seed calibration flights (s from the start
#: of the log, and before its end): the auto-detection needs the GPS height within 2 m of
#: its median, which a realistic GPS's coloured vertical error (2 x 0.3-1 m) breaks
CAL_MARGIN = 20.0


def _samples() -> Path:
    """The bundled sample logs: the checkout's ``sample_logs/``, else the user cache's copy
    (:func:`windcli.demo.sample_folder`, simulated the first time)."""
    from windcli import demo

    here = Path(__file__).resolve().parents[2] / "sample_logs"
    if all((here / f).exists() for f in demo.NEEDED):
        return here
    return demo.sample_folder(None, lambda s: print(f"windcli: {s}", file=sys.stderr))


def calibrations(tables=TABLES) -> dict:
    """Table -> Calibration fitted on the bundled simulated calibration hover."""
    from windcli import demo
    from windcli.calibrate import calibrate

    S = _samples()
    out = {}
    for name, (thrust, drag) in tables.items():
        out[name] = calibrate(
            S / demo.QUAD_CALIBRATION,
            S / demo.QUAD_CALIBRATION_TRUTH,
            demo.MASS,
            thrust=thrust,
            drag=drag,
            clock_offset=demo.TRISONICA_CLOCK_AHEAD,
            name=f"sim-{thrust}-{drag}",
        )
    return out


def seed_calibrations(result, tables=TABLES) -> dict:
    """Table -> Calibration fitted on one simulated ``quad-calibration`` flight (SimResult):
    its log as the Flight a reader gives, its TriSonica capture written and read back."""
    from windcli.calibrate import calibrate
    from windcli.io import read
    from windcli.sim.writers.trisonica import write_trisonica

    a = result.anemometer
    t_end = float(result.truth["t"][-1])
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"cal_{result.meta['seed']}_trisonica.txt"
        write_trisonica(p, np.asarray(a["t"]) + a["clock_offset"], a["u"], a["v"], a["w"],
                        temperature=a.get("temperature"), humidity=a.get("humidity"))  # fmt: skip
        truth = read(p)
    flight = result.to_flight()
    out = {}
    for name, (thrust, drag) in tables.items():
        cal = calibrate(
            flight,
            truth,
            7.91,
            thrust=thrust,
            drag=drag,
            clock_offset=a["clock_offset"],
            name=f"seed{result.meta['seed']}-{thrust}-{drag}",
            start=CAL_MARGIN,
            end=t_end - CAL_MARGIN,
        )
        bad = [w for w in cal.warnings if "below the vertex" in w or "does not generalise" in w]
        if bad:  # a calibration a user should not trust: say so beside the figures
            print(f"\n  seed {result.meta['seed']} table {name}: {'; '.join(bad)}", file=sys.stderr)
        out[name] = cal
    return out


def _draw(rng, attitude_std):
    """One Section IV-E draw: position offset, v_r (or v), wind, attitude rotation vector."""
    return {
        "pos": rng.normal(0.0, 1.0, 3),
        "vel": rng.normal(0.0, 1.0, 3),
        "wind": rng.normal(0.0, 1.0, 3) * np.array([1.0, 1.0, 0.1]),
        "att": rng.normal(0.0, attitude_std, 3),
    }


def _start(mod, name, flight, cal, seg, draw, attitude_init, attitude_std, cfg=None):
    """Prepare one filter and overwrite its initial state and P0 with the draw."""
    from scipy.spatial.transform import Rotation

    from windcli.filters import runner

    cfg = cfg if cfg is not None else mod.Config()
    prep = mod.prepare(flight, cal, cfg)
    sched = runner.build_schedule(
        prep.inputs["t"], {k: v[:, 0] for k, v in prep.measurements.items()},
        mod.MEASUREMENTS, *seg,
    )  # fmt: skip
    t0 = float(sched.t[0])
    x0 = mod.initial_state(prep, t0, cfg)  # sets params (mag reference) and P0
    gps = prep.measurements["gps_pos"]
    p_fix = np.array([np.interp(t0, gps[:, 0], gps[:, 1 + j]) for j in range(3)])
    s_wind = np.array([1.0, 1.0, 0.1])
    if name == "tekf":  # state p, v, d
        x0[0:3] = p_fix + draw["pos"]
        x0[3:6] = draw["vel"]
        x0[6:9] = draw["wind"]
        prep.P0 = np.diag(np.concatenate([np.ones(6), s_wind**2]))
    else:  # x, v_r, q (scalar first), d, biases
        q_ref = [1.0, 0.0, 0.0, 0.0] if attitude_init == "identity" else x0[6:10]
        r = Rotation.from_rotvec(draw["att"]) * Rotation.from_quat(np.roll(q_ref, -1))
        x0[0:3] = p_fix + draw["pos"]
        x0[3:6] = draw["vel"]
        x0[6:10] = np.roll(r.as_quat(), 1)
        x0[10:13] = draw["wind"]
        d = np.diag(prep.P0).copy()  # the filter's own P0 for the biases and scales
        d[0:6], d[6:9], d[9:12] = 1.0, attitude_std**2, s_wind**2
        prep.P0 = np.diag(d)
    prep.x0 = x0
    return prep, sched


def run_flight(flight, truth, cals, seed, attitude_init="identity", attitude_std=0.6, gate=None,
               filters=FILTERS, health=None):  # fmt: skip
    """Every filter x table on one flight: dict (table, filter) -> (n_grid, 6) array of the
    north/east/down wind errors and stds on the grid ``t0 + k DT_GRID`` (NaN after
    divergence): columns err_n, err_e, std_n, std_e, err_d, std_d. ``health``: a dict that
    receives (table, filter) -> the run's healthy fraction
    (:func:`windcli.filters.health.assess_kernel`)."""
    import importlib

    from windcli.estimate import airborne_segment
    from windcli.filters import FILTERS as REG
    from windcli.filters import runner
    from windcli.filters.health import assess_kernel

    seg = airborne_segment(flight)
    n_grid = int((seg[1] - seg[0]) / DT_GRID)
    rng = np.random.default_rng(10_000 + seed)
    draw = _draw(rng, attitude_std)
    out = {}
    for table, cal in cals.items():
        for name in filters:
            base, kw = VARIANTS.get(name, (name, {}))
            mod = importlib.import_module(REG[base])
            cfg = mod.Config(**kw) if gate is None else mod.Config(gate_probability=gate, **kw)
            prep, sched = _start(
                mod, base, flight, cal, seg, draw, attitude_init, attitude_std, cfg
            )
            res = runner.execute(mod, prep, sched)
            rows = np.unique(sched.index[sched.kind == 0])
            t = prep.inputs["t"][rows]
            if health is not None:
                health[(table, name)] = assess_kernel(mod, prep, res, t).report["healthy_fraction"]
            X, S = res["X"][rows], res["std"][rows]
            col = {s: j for j, s in enumerate(mod.STATES)}
            tg = t[0] + DT_GRID * np.arange(n_grid)
            a = np.full((n_grid, 6), np.nan)
            if res["status"][0] != 0:  # diverged: keep what came before
                ok = t < res["status"][2]
                t, X, S = t[ok], X[ok], S[ok]
            for c, ke, ks in (("n", 0, 2), ("e", 1, 3), ("d", 4, 5)):
                j = col[f"wind_{c}"]
                a[:, ke] = np.interp(tg, t, X[:, j], right=np.nan) - np.interp(
                    tg, truth.t, truth[f"wind_{c}"]
                )
                a[:, ks] = np.interp(tg, t, S[:, j], right=np.nan)
            out[(table, name)] = a
    return out


def _job(args):
    """One task: the flights of a batch of seeds. A list of (seed, errors dict, trusted,
    healthy fractions) per seed."""
    seeds, duration, attitude_init, attitude_std, gate, cals, errs, tables, filters, yaw = args
    from windcli.sim.scenarios import run, run_many

    cal_rate, test_rate = yaw
    flights = run_many(
        "quad-hover", seeds, duration=duration, sensor_errors=errs, yaw_rate_deg_s=test_rate
    )
    out = []
    for s, r in zip(seeds, flights, strict=True):
        c, trusted = cals, True  # bundled: one calibration for every run, nothing to select
        if c is None:  # per seed: the same true vehicle's calibration flight
            cal = run("quad-calibration", s, sensor_errors=errs, yaw_rate_deg_s=cal_rate)
            c = seed_calibrations(cal, tables)
            trusted = all(_trusted(cal) for cal in c.values())
        health = {}
        res = run_flight(r.to_flight(), r.truth_stream(), c, s, attitude_init, attitude_std,
                         gate, filters, health)  # fmt: skip
        out.append((s, res, trusted, health))
    return out


def _yaw_sweep(value) -> tuple[float, float]:
    """(calibration, test) yaw rates, deg/s, from a pair or a text ``"CAL,TEST"``."""
    from windcli.errors import WindcliError

    try:
        if isinstance(value, str):
            value = [float(x) for x in value.split(",")]
        cal, test = (float(x) for x in value)
    except (TypeError, ValueError):
        raise WindcliError(f"--yaw-sweep takes CAL,TEST (deg/s, e.g. 1,6), not {value!r}") from None
    if not all(np.isfinite([cal, test])) or max(abs(cal), abs(test)) > 90:
        raise WindcliError(f"--yaw-sweep rates must be finite, within +-90 deg/s: {value!r}")
    return cal, test


def _trusted(cal) -> bool:
    """False when calibrate's eq. 34 fit left over 20 % of the hover samples out (below its
    fitted vertex). On ideal vehicles the rest still fits eq. 34 exactly; on realistic ones
    these are the calibrations whose thrust model collapses (1450-5590 of 5610 samples out,
    the runs with wind errors of several m/s)."""
    for w in cal.warnings:
        m = re.match(r"(\d+) of (\d+) hover samples lie below the vertex", w)
        if m and int(m.group(1)) > 0.2 * int(m.group(2)):
            return False
    return True


def _calibration_mode(calibration: str, sensor_errors) -> str:
    if calibration == "auto":
        return "bundled" if sensor_errors in (None, "ideal") else "per-seed"
    if calibration not in ("bundled", "per-seed"):
        raise ValueError(f"calibration must be auto, bundled or per-seed, not {calibration!r}")
    return calibration


def _tables(tables) -> dict:
    """Name -> (thrust, drag) of the tables asked for (all by default)."""
    from windcli.errors import WindcliError

    if isinstance(tables, str):
        tables = [x.strip() for x in tables.split(",") if x.strip()]
    unknown = [x for x in tables or () if x not in TABLES]
    if unknown:
        raise WindcliError(
            f"--tables: unknown table(s) {', '.join(unknown)}; choose from {', '.join(TABLES)}"
        )
    return {k: TABLES[k] for k in (tables or TABLES)}


def campaign(n=50, duration=90.0, workers=None, attitude_init="identity", attitude_std=0.6,
             gate=None, progress=None, seed0=0, sensor_errors="ideal", calibration="auto",
             tables=None, return_info=False, filters=FILTERS, seeds=None,
             engine=None, yaw_sweep=(0.0, 0.0)):  # fmt: skip
    """Run the campaign; dict (table, filter) -> (n, n_grid, 6) array (runs stacked, in the
    order of the seeds).

    Seeds ``seed0 .. seed0 + n - 1`` (or ``seeds``); ``sensor_errors`` and ``calibration``
    as the module docstring says; ``tables``: a subset of :data:`TABLES` (names), default
    all. ``engine``: where the tasks run (:class:`windcli.campaign.Engine`; default a
    process pool of ``workers``). ``return_info``: also return {"seeds": [...], "trusted":
    [bool per run], "health": [{(table, filter): healthy fraction} per run]} (trusted False
    where a per-seed calibration's eq. 34 fit collapsed, :func:`_trusted`). ``yaw_sweep``:
    (calibration, test) yaw rates in deg/s, the vehicle turning through its hovers
    (:func:`windcli.sim.quad.simulate`'s ``yaw_rate_deg_s``; the bundled calibration is the
    sample one, at one heading, whatever the first).
    """
    engine = engine or Engine(workers)
    yaw = _yaw_sweep(yaw_sweep)
    tabs = _tables(tables)
    mode = _calibration_mode(calibration, sensor_errors)
    cals = calibrations(tabs) if mode == "bundled" else None
    seeds = list(seeds) if seeds is not None else list(range(seed0, seed0 + n))
    jobs = [
        (b, duration, attitude_init, attitude_std, gate, cals, sensor_errors, tabs,
         tuple(filters), yaw)
        for b in seed_batches(seeds, BATCH, engine.workers)
    ]  # fmt: skip
    per_run = engine.map(_job, jobs, len(seeds), progress)  # in the order of the seeds
    m = min(a.shape[0] for _, r, _, _ in per_run for a in r.values())
    res = {k: np.stack([r[k][:m] for _, r, _, _ in per_run]) for k in per_run[0][1]}
    if return_info:
        info = {
            "seeds": [x[0] for x in per_run],
            "trusted": [x[2] for x in per_run],
            "health": [x[3] for x in per_run],
        }
        return res, info
    return res


def select_runs(res: dict, keep) -> dict:
    """The campaign result restricted to the runs where ``keep`` (bool per run) is true."""
    keep = np.asarray(keep, bool)
    return {k: a[keep] for k, a in res.items()}


def summarise(res) -> dict:
    """Per (table, filter): RMSE (whole, first 10 s, after) of N and E, NEES after 10 s and the
    fraction of time inside the 95 % band, and the number of runs that diverged."""
    from scipy.stats import chi2

    out = {}
    for key, a in res.items():
        n = a.shape[0]
        k0 = int(TRANSIENT / DT_GRID)
        e, s = a[..., 0:2], a[..., 2:4]
        ok = np.all(np.isfinite(e), axis=(1, 2))
        e, s = e[ok], s[ok]
        vert = {}
        if a.shape[-1] >= 6:  # vertical wind
            ed, sd = a[ok][..., 4], a[ok][..., 5]
            vert = {
                "rmse_d_steady": float(np.sqrt(np.mean(ed**2, axis=0))[k0:].mean()),
                "bias_d_steady": float(np.mean(ed, axis=0)[k0:].mean()),
                "nees_d": float(np.mean((ed / sd) ** 2, axis=0)[k0:].mean()),
            }
        rmse_t = np.sqrt(np.mean(e**2, axis=0))  # (n_grid, 2)
        per_run = np.sqrt(np.mean(e[:, k0:] ** 2, axis=1))  # (runs, 2) after the transient
        nees_t = np.mean((e / s) ** 2, axis=0)
        lo, hi = chi2.ppf([0.025, 0.975], ok.sum()) / ok.sum()
        out[key] = {
            "rmse": rmse_t.mean(axis=0),
            "rmse_transient": rmse_t[:k0].mean(axis=0),
            "rmse_steady": rmse_t[k0:].mean(axis=0),
            "nees": nees_t[k0:].mean(axis=0),
            "nees_in_band": np.mean((nees_t[k0:] > lo) & (nees_t[k0:] < hi), axis=0),
            "band": (float(lo), float(hi)),
            "diverged": int(n - ok.sum()),
            "runs": int(n),
            # robust view: one bad calibration or run dominates the RMSE over the runs
            "rmse_run_median": np.median(per_run, axis=0) if len(per_run) else np.full(2, np.nan),
            "runs_over_2": int(np.sum(np.any(per_run > 2.0, axis=1))),
            **vert,
        }
    return out


def format_tables(summary) -> str:
    """Tables VI-VIII's shape: per table and filter the wind RMSE, NEES and its band."""
    lines = []
    tables = sorted({k[0] for k in summary}, key=list(TABLES).index)
    for table in tables:
        names = [f for f in FILTERS if (table, f) in summary]
        thrust, drag = TABLES[table]
        lines.append(f"Table {table} shape: wind RMSE (m/s), {thrust} thrust, {drag} drag")
        lines.append(
            f"{'estimator':10} {'wind':5} {'RMSE':>7} {'0-10 s':>7} {'>10 s':>7} "
            f"{'NEES':>6} {'in 95%':>7}"
        )
        for name in names:
            s = summary[(table, name)]
            for k, c in enumerate(("v_wx", "v_wy")):
                lines.append(
                    f"{name.upper():10} {c:5} {s['rmse'][k]:7.4f} {s['rmse_transient'][k]:7.4f} "
                    f"{s['rmse_steady'][k]:7.4f} {s['nees'][k]:6.2f} {s['nees_in_band'][k]:7.0%}"
                )
            lines.append(
                f"{'':10} {'':5} per-run RMSE after {TRANSIENT:g} s, median N/E "
                f"{s['rmse_run_median'][0]:.3f} / {s['rmse_run_median'][1]:.3f}; runs over "
                f"2 m/s: {s['runs_over_2']}"
            )
            if "nees_d" in s:
                lines.append(
                    f"{name.upper():10} {'v_wz':5} {'':7} {'':7} {s['rmse_d_steady']:7.4f} "
                    f"{s['nees_d']:6.2f}   (bias {s['bias_d_steady']:+.3f})"
                )
        s = summary[(table, names[0])]
        lines.append(
            f"  {s['runs']} runs; NEES per component after {TRANSIENT:g} s, 95% band "
            f"{s['band'][0]:.2f}-{s['band'][1]:.2f}; diverged: "
            + ", ".join(f"{f} {summary[(table, f)]['diverged']}" for f in names)
        )
        lines.append("")
    return "\n".join(lines)


def records(res: dict, info: dict) -> list[dict]:
    """One record per run, table and filter: the wind RMSE per component over the whole run,
    the first ``TRANSIENT`` s and after (m/s), the NEES per component after ``TRANSIENT``
    (``mean_t e^2 / sigma^2``, 1 dof), the healthy fraction, diverged, and whether the run's
    calibration is trusted (:func:`_trusted`)."""
    k0 = int(TRANSIENT / DT_GRID)
    out = []
    for j, seed in enumerate(info["seeds"]):
        for (table, name), a in res.items():
            e = a[j]
            rec = {"seed": seed, "table": table, "thrust": TABLES[table][0],
                   "drag": TABLES[table][1], "filter": name,
                   "diverged": bool(not np.all(np.isfinite(e[:, [0, 1, 4]])))}  # fmt: skip
            with np.errstate(all="ignore"):
                for c, ke, ks in (("n", 0, 2), ("e", 1, 3), ("d", 4, 5)):
                    x, s = e[:, ke], e[:, ks]
                    rec[f"rmse_wind_{c}"] = float(np.sqrt(np.mean(x**2)))
                    rec[f"rmse_wind_{c}_transient"] = float(np.sqrt(np.mean(x[:k0] ** 2)))
                    rec[f"rmse_wind_{c}_steady"] = float(np.sqrt(np.mean(x[k0:] ** 2)))
                    rec[f"nees_wind_{c}"] = float(np.mean((x[k0:] / s[k0:]) ** 2))
            rec["healthy_fraction"] = info["health"][j].get((table, name))
            rec["calibration_trusted"] = bool(info["trusted"][j])
            out.append(rec)
    return out


def report(res: dict, info: dict) -> tuple[dict, str]:
    """The summary and the printed tables; with per-seed calibrations whose eq. 34 fit
    collapsed (:func:`_trusted`), the seeds and the tables again without them."""
    summary = summarise(res)
    text = [format_tables(summary)]
    bad = [s for s, ok in zip(info["seeds"], info["trusted"], strict=True) if not ok]
    if bad:
        text.append(
            f"calibrate left over 20 % of the hover samples out of the eq. 34 fit (below "
            f"its fitted vertex) on {len(bad)} of {len(info['seeds'])} seeds: "
            f"{', '.join(map(str, bad))}"
        )
        if any(info["trusted"]):
            text.append("without those runs:\n")
            text.append(format_tables(summarise(select_runs(res, info["trusted"]))))
    return summary, "\n".join(text)


def execute(seeds, filters, sensor_errors, duration, engine, progress=None, tables=None,
            calibration="auto", attitude_init="identity", attitude_std=0.6,
            gate=None, yaw_sweep=(0.0, 0.0)) -> Outcome:  # fmt: skip
    """The campaign for :func:`windcli.campaign.run`: its summary, tables and records."""
    from windcli.errors import WindcliError

    if calibration not in ("auto", "bundled", "per-seed"):
        raise WindcliError(f"--calibration takes auto, bundled or per-seed, not {calibration!r}")
    if attitude_init not in ("identity", "logged"):
        raise WindcliError(f"attitude_init takes identity or logged, not {attitude_init!r}")
    res, info = campaign(
        duration=duration, attitude_init=attitude_init, attitude_std=attitude_std, gate=gate,
        progress=progress, sensor_errors=sensor_errors, calibration=calibration, tables=tables,
        return_info=True, filters=filters, seeds=seeds, engine=engine, yaw_sweep=yaw_sweep,
    )  # fmt: skip
    summary, text = report(res, info)
    settings = (
        f"sensor errors {sensor_errors}, calibration "
        f"{_calibration_mode(calibration, sensor_errors)}, attitude init {attitude_init}, "
        f"gate {'default' if gate is None else gate}"
    )
    cal_rate, test_rate = _yaw_sweep(yaw_sweep)
    if cal_rate or test_rate:
        settings += f", yaw sweep {cal_rate:g} deg/s calibrating, {test_rate:g} deg/s testing"
    return Outcome(summary, text, records(res, info), settings)
