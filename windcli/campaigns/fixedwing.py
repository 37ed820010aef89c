"""Monte-Carlo campaign of paper 000 Section V on simulated box surveys: the shape of Table 3.

    windcli campaign fixedwing-survey [-n 200] [--duration 150] [--workers N] [--seeds A:B]
                                      [--sensor-errors ideal|realistic|FILE.toml] [--filters ...]
    python benchmarks/fw_campaign.py [-n 200] [--duration 150] [--workers N] [--skip 0]
                                     [--sensor-errors ideal|realistic|FILE.toml] [--seed0 S]

Seeds: tune on 0-99, report on 1000 and up (``--seed0 1000``); the printout says which.
``--sensor-errors realistic`` draws each flight's pitot scale, vane offsets, IMU
misalignment, GPS latency and coloured error, magnetometer iron and turbulence
(:mod:`windcli.sim.errors`); the filters never see the draws. Beside the paper's three
filters it runs ``mekf-realistic`` (``[mekf] model = "realistic"``: airspeed scale, vane
offsets, turbulence, GPS latency) and ``mekf-auto`` (windcli's default: the paper's filter
where it is healthy on the flight, else the realistic model), ``v-ukf-realistic`` and
``va-ukf-realistic`` (the UKFs' ``model = "realistic"``: fitted pitot scale, faster wind
random walk, GPS latency; their state has no room for more), ``fw-iekf`` (paper 002's
model-free filter, its default model: noise, gust drive and pitot scale read from the log;
no velocity state, so no ``v`` row), and scores the wind also as
``w30``: the 30 s running mean
of the estimate against that of the true wind (what a user who averages the output gets; a
perfect tracker of the turbulence scores 0 there, as it should).

For each of ``n`` seeded ``fixedwing-survey`` flights (150 s, 300 m x 200 m box at 15 m/s,
constant wind (4 cos 30 deg, 4 sin 30 deg, 0.5) m/s, Table 2 noise on every sensor; simulated
inside the worker processes), MEKF-Wind, v-UKF and va-UKF run with their defaults (Table 2,
the same measurement set, the same initial prior: :mod:`windcli.filters.fixedwing`) over the
whole log, as the paper's filters start on the raw first measurements.

Printed, per filter, Table 3's two halves over the runs and the rows after ``--skip`` s:

* RMSE ``sqrt(mean e^2)`` over runs, times and the 3 components of each state group (Euler
  angles in deg, wrapped; v, x, w_b, a_b, w); the va-UKF has no ground speed in its state
  (Table 3 leaves it blank too);
* the mean estimated std (``sqrt(diag P)``) over the same;
* the NEES of each group from the diagonal of P (``sum_c e_c^2 / sigma_c^2``, 3 dof; the
  cross-covariances within a group are not output by the kernels), averaged over the runs at
  each second, so ``chi2(3 M) / M`` distributed for M consistent runs: its time average and
  the fraction of seconds inside the two-sided 95 % band.
"""

from __future__ import annotations

import importlib

import numpy as np

from windcli.campaign import Engine, Outcome, seed_batches

SCENARIO = "fixedwing-survey"
FILTERS = (
    "mekf", "v-ukf", "va-ukf", "mekf-realistic", "mekf-auto", "v-ukf-realistic",
    "va-ukf-realistic", "fw-iekf",
)  # fmt: skip
PAPER_FILTERS = FILTERS[:3]  #: the paper's three (Table 3)
CHOICES = DEFAULT_FILTERS = FILTERS  #: the filters it can run, and runs by default
DEFAULT_N, DEFAULT_DURATION = 200, 150.0
OPTIONS = ("skip",)  #: the campaign's own settings (:func:`execute`)
ERRORS_KIND = "fixedwing"
BATCH = 4  # seeds per task
MODULES = {
    "mekf": "windcli.filters.mekf",
    "v-ukf": "windcli.filters.v_ukf",
    "va-ukf": "windcli.filters.va_ukf",
    "mekf-realistic": "windcli.filters.mekf",
    "mekf-auto": "windcli.filters.mekf",
    "v-ukf-realistic": "windcli.filters.v_ukf",
    "va-ukf-realistic": "windcli.filters.va_ukf",
    "fw-iekf": "windcli.filters.fw_iekf",
}
#: Config keyword arguments per campaign filter (the paper's defaults otherwise)
CONFIGS = {
    "mekf": {"model": "paper"},
    "mekf-realistic": {"model": "realistic"},
    "mekf-auto": {"model": "auto"},  # windcli's default: the paper's when healthy, else realistic
    "v-ukf-realistic": {"model": "realistic"},  # the UKFs' default is the paper's
    "va-ukf-realistic": {"model": "realistic"},
    # paper 002's model-free filter, its default (realistic) model; this simulator's pitot
    # reads the body-x air velocity (eq. 15), as the paper-000 filters assume
    "fw-iekf": {"pitot": "body_x"},
}
#: state group -> (filter state columns, truth columns); ``None``: not in that filter's state
GROUPS = {
    "euler": (("roll", "pitch", "yaw"), ("roll", "pitch", "yaw")),
    "v": (("vel_n", "vel_e", "vel_d"), ("vel_n", "vel_e", "vel_d")),
    "x": (("pos_n", "pos_e", "pos_d"), ("pos_n", "pos_e", "pos_d")),
    "w_b": (("gyro_bias_x", "gyro_bias_y", "gyro_bias_z"),) * 2,
    "a_b": (("accel_bias_x", "accel_bias_y", "accel_bias_z"),) * 2,
    "w": (("wind_n", "wind_e", "wind_d"),) * 2,
}
RUNNING_MEAN_S = 30.0
UNITS = {
    "euler": "deg",
    "v": "m/s",
    "x": "m",
    "w_b": "rad/s",
    "a_b": "m/s^2",
    "w": "m/s",
    "w30": "m/s",
}
#: paper 000 Table 3: group -> (RMSE mekf, v-ukf, va-ukf), (est. std mekf, v-ukf, va-ukf)
PAPER = {
    "euler": ((2.0, 5.5, 6.0), (2.5, 1.7, 1.7)),
    "v": ((3.1e-2, 5.1e-2, None), (9.0e-2, 8.8e-2, None)),
    "x": ((6.3e-2, 1.0e-1, 1.2e-1), (5.1e-1, 5.1e-1, 5.1e-1)),
    "w_b": ((5.1e-3, 4.9e-3, 5.1e-3), (1.2e-2, 5.2e-2, 5.1e-2)),
    "a_b": ((8.0e-2, 8.0e-2, 8.1e-2), (2.0e-2, 2.1e-2, 2.0e-2)),
    "w": ((1.8e-1, 2.2e-1, 2.7e-1), (2.4e-1, 2.4e-1, 2.0e-1)),
}


def running_mean(t, x, window):
    """The centred running mean of ``x`` over ``window`` s (``t`` uniform enough: the window
    in samples from the median step; NaN where the window leaves the record)."""
    k = max(1, int(round(window / np.median(np.diff(t)))))
    c = np.concatenate([[0.0], np.cumsum(x)])
    out = np.full(len(x), np.nan)
    h = k // 2
    out[h : len(x) - (k - 1 - h)] = (c[k:] - c[:-k]) / k
    return out


def run_flight(flight, truth, skip=0.0, filters=FILTERS):
    """Every filter on one flight.

    Returns
    -------
    dict
        filter -> group -> ``(sse, count, sum_std, nees_1hz)``: the sum of squared errors and
        of the stds over the rows after ``skip`` s and the 3 components (Euler in rad), and
        the diagonal NEES at each whole second after ``skip`` (NaN when diverged there);
        ``_diverged``, ``_healthy`` (the healthy fraction,
        :func:`windcli.filters.health.assess_kernel`) and, with drawn sensor errors and an
        airspeed scale state, ``_scale_err`` (its end value against the drawn effective one).
    """
    from windcli.filters import runner
    from windcli.filters.health import assess_kernel

    out = {}
    for name in filters:
        mod = importlib.import_module(MODULES[name])
        prep = mod.prepare(flight, None, mod.Config(**CONFIGS.get(name, {})))
        sched = runner.build_schedule(
            prep.inputs["t"], {k: v[:, 0] for k, v in prep.measurements.items()},
            mod.MEASUREMENTS,
        )  # fmt: skip
        res = runner.execute(mod, prep, sched)
        t = prep.inputs["t"]
        X, S = res["X"], res["std"]
        col = {s: j for j, s in enumerate(mod.STATES)}
        tt = np.asarray(truth.t)
        sel = (t >= skip) & np.isfinite(X[:, 0])
        grid = np.arange(np.ceil(max(skip, t[0])), t[-1], 1.0)
        gi = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
        gi = gi[sel[gi]] if sel.any() else gi[:0]
        groups = {}
        for g, (cols, tcols) in GROUPS.items():
            if not all(c in col for c in cols):
                continue
            e = np.stack(
                [
                    X[:, col[c]] - np.interp(t, tt, truth[tc])
                    for c, tc in zip(cols, tcols, strict=True)
                ],
                -1,
            )
            if g == "euler":  # yaw truth unwrapped before interpolating, errors wrapped
                for k, tc in enumerate(tcols):
                    e[:, k] = np.angle(
                        np.exp(1j * (X[:, col[cols[k]]] - np.interp(t, tt, np.unwrap(truth[tc]))))
                    )
            s = np.stack([S[:, col[c]] for c in cols], -1)
            nees = np.full(len(grid), np.nan)
            ok_g = np.isin(np.clip(np.searchsorted(t, grid), 0, len(t) - 1), gi)
            nees[ok_g] = np.sum((e[gi] / s[gi]) ** 2, axis=1)
            groups[g] = (float(np.sum(e[sel] ** 2)), int(sel.sum() * 3), float(s[sel].sum()), nees)
        # the 30 s running means of the estimated and the true wind
        wc = [f"wind_{c}" for c in "ned"]
        sel30 = sel & (t >= tt[0] + RUNNING_MEAN_S / 2) & (t <= tt[-1] - RUNNING_MEAN_S / 2)
        e30 = np.stack(
            [
                running_mean(t, X[:, col[c]], RUNNING_MEAN_S)
                - np.interp(t, tt, running_mean(tt, np.asarray(truth[c]), RUNNING_MEAN_S))
                for c in wc
            ],
            -1,
        )
        s30 = np.stack([S[:, col[c]] for c in wc], -1)
        n30 = np.full(len(grid), np.nan)
        groups["w30"] = (
            float(np.sum(e30[sel30] ** 2)),
            int(sel30.sum() * 3),
            float(s30[sel30].sum()),
            n30,
        )
        if "airspeed_scale" in col and "sensor_errors" in flight.meta.info:
            # against the effective scale: a pitot offset b reads as a scale change
            # b mean(u) / mean(u^2) at the flight's airspeeds u (indistinguishable from it at
            # a nearly constant airspeed)
            se = flight.meta.info["sensor_errors"]
            u = np.asarray(truth["airspeed"])
            eff = se["pitot_scale"] + se["pitot_offset"] * u.mean() / np.mean(u * u)
            groups["_scale_err"] = float(X[-1, col["airspeed_scale"]] / eff - 1.0)
        groups["_diverged"] = bool(res["status"][0] != 0)
        groups["_healthy"] = assess_kernel(mod, prep, res, t).report["healthy_fraction"]
        out[name] = groups
    return out


def _job(args):
    seeds, duration, skip, errors, filters = args
    from windcli.sim.scenarios import run

    res = []
    for s in seeds:
        r = run("fixedwing-survey", seed=s, duration=duration, sensor_errors=errors)
        f = r.to_flight()
        if "sensor_errors" in r.meta:  # for the scoring only: the filters never read it
            f.meta.info["sensor_errors"] = r.meta["sensor_errors"]
        res.append(run_flight(f, r.truth_stream(), skip, filters))
    return res


def campaign(
    n=200,
    duration=150.0,
    workers=None,
    skip=0.0,
    progress=None,
    first_seed=0,
    sensor_errors="ideal",
    filters=FILTERS,
    seeds=None,
    engine=None,
):
    """Run the campaign; list (one per run, seed order) of :func:`run_flight` dicts.

    Seeds ``first_seed .. first_seed + n - 1`` (or ``seeds``); ``engine``: where the tasks
    run (:class:`windcli.campaign.Engine`; default a process pool of ``workers``)."""
    engine = engine or Engine(workers)
    seeds = list(seeds) if seeds is not None else list(range(first_seed, first_seed + n))
    jobs = [
        (b, duration, skip, sensor_errors, tuple(filters))
        for b in seed_batches(seeds, BATCH, engine.workers)
    ]
    return engine.map(_job, jobs, len(seeds), progress)


def summarise(runs) -> dict:
    """filter -> group -> {rmse, std (Euler in deg), nees, in_band, band, runs, diverged}."""
    from scipy.stats import chi2

    out = {}
    for name in FILTERS:
        if name not in runs[0]:
            continue
        ok = [r[name] for r in runs if not r[name]["_diverged"]]
        m = len(ok)
        out[name] = {"_runs": len(runs), "_diverged": len(runs) - m}
        sc = [r["_scale_err"] for r in ok if "_scale_err" in r]
        if sc:
            out[name]["_scale_err"] = float(np.sqrt(np.mean(np.square(sc))))
        for g in (*GROUPS, "w30"):
            if not ok or g not in ok[0]:
                continue
            sse = sum(r[g][0] for r in ok)
            cnt = sum(r[g][1] for r in ok)
            sst = sum(r[g][2] for r in ok)
            k = min(len(r[g][3]) for r in ok)
            N = np.stack([r[g][3][:k] for r in ok])
            with np.errstate(all="ignore"):
                mean_t = np.nanmean(N, axis=0) if np.isfinite(N).any() else np.full(k, np.nan)
            lo, hi = chi2.ppf([0.025, 0.975], 3 * m) / m
            scale = np.degrees(1.0) if g == "euler" else 1.0
            with np.errstate(all="ignore"):
                nees = float(np.nanmean(mean_t)) if np.isfinite(mean_t).any() else float("nan")
            out[name][g] = {
                # no rows scored (w30 on a flight under 30 s): NaN, not a division by zero
                "rmse": float(np.sqrt(sse / cnt)) * scale if cnt else float("nan"),
                "std": float(sst / cnt) * scale if cnt else float("nan"),
                "nees": nees,
                "in_band": float(np.mean((mean_t > lo) & (mean_t < hi))),
                "band": (float(lo), float(hi)),
            }
    return out


def _f(v):
    return "      -" if v is None else f"{v:7.2g}" if abs(v) < 0.1 else f"{v:7.3f}"


def format_table(summary) -> str:
    """Table 3's shape (ours beside the paper's) and the NEES table."""
    names = [f for f in FILTERS if f in summary]
    lines = ["Table 3 shape: RMSE and mean estimated std per state group (paper 000 in [ ])"]
    head = f"{'state':14}" + "".join(f"{n:>17}" for n in names)
    lines += [f"{'RMSE':14}", head]
    for half, key in ((0, "rmse"), (1, "std")):
        if half == 1:
            lines += ["", f"{'Estimated STD':14}", head]
        for g in (*GROUPS, "w30"):
            row = f"{g + ' (' + UNITS[g] + ')':14}"
            for j, n in enumerate(names):
                ours = summary[n].get(g, {}).get(key)
                i = FILTERS.index(n)
                paper = PAPER[g][half][i] if g in PAPER and i < 3 else None
                row += f" {_f(ours)} [{_f(paper).strip():>6}]"
                del j
            lines.append(row)
    lines += ["", "NEES per group (diagonal of P, 3 dof), mean over seconds; fraction inside 95 %"]
    lines.append(f"{'state':14}" + "".join(f"{n:>17}" for n in names))
    band = None
    for g in GROUPS:
        row = f"{g:14}"
        for n in names:
            s = summary[n].get(g)
            if s is None:
                row += f"{'-':>17}"
            else:
                row += f"   {s['nees']:6.2f} ({s['in_band']:4.0%})"
                band = s["band"]
        lines.append(row)
    div = ", ".join(f"{n} {summary[n]['_diverged']}" for n in names)
    sc = ", ".join(
        f"{n} {summary[n]['_scale_err']:.1%}" for n in names if "_scale_err" in summary[n]
    )
    if sc:
        lines.append(f"  airspeed scale at the end vs the drawn effective one (RMS): {sc}")
    runs = summary[names[0]]["_runs"]
    if band:
        lines.append(
            f"  {runs} runs; 95% band of the run-averaged NEES {band[0]:.2f}-{band[1]:.2f}"
        )
    lines.append(f"  diverged: {div}")
    return "\n".join(lines)


#: record column per state group (its RMSE and std: Euler angles in degrees, ``_deg``)
COLUMN = {"euler": "euler", "v": "vel", "x": "pos", "w_b": "gyro_bias",
          "a_b": "accel_bias", "w": "wind", "w30": "wind_30s"}  # fmt: skip


def records(runs, seeds) -> list[dict]:
    """One record per run and filter: per state group the RMSE and the mean estimated std
    over the scored rows and components, the mean diagonal NEES (3 dof) over the seconds;
    diverged, the healthy fraction and the airspeed scale error (where there is one)."""
    out = []
    for seed, run in zip(seeds, runs, strict=True):
        for name in (f for f in FILTERS if f in run):
            g = run[name]
            rec = {"seed": seed, "filter": name, "diverged": g["_diverged"]}
            for grp, c in COLUMN.items():
                sse, cnt, sst, nees = g.get(grp, (np.nan, 0, np.nan, np.full(1, np.nan)))
                scale, u = (np.degrees(1.0), "_deg") if grp == "euler" else (1.0, "")
                rec[f"rmse_{c}{u}"] = float(np.sqrt(sse / cnt)) * scale if cnt else np.nan
                rec[f"std_{c}{u}"] = float(sst / cnt) * scale if cnt else np.nan
                if grp != "w30":  # no NEES of a running mean
                    fin = np.isfinite(nees)
                    rec[f"nees_{c}"] = float(np.mean(nees[fin])) if fin.any() else np.nan
            rec["healthy_fraction"] = g["_healthy"]
            rec["airspeed_scale_error"] = g.get("_scale_err", np.nan)
            out.append(rec)
    return out


def execute(seeds, filters, sensor_errors, duration, engine, progress=None,
            skip=0.0) -> Outcome:  # fmt: skip
    """The campaign for :func:`windcli.campaign.run`: its summary, table and records."""
    runs = campaign(duration=duration, skip=skip, progress=progress, sensor_errors=sensor_errors,
                    filters=filters, seeds=seeds, engine=engine)  # fmt: skip
    summary = summarise(runs)
    return Outcome(
        summary,
        format_table(summary),
        records(runs, seeds),
        f"sensor errors {sensor_errors}, scored after {skip:g} s",
    )
