"""Monte-Carlo campaign of paper 002 Section 5 on simulated helices: the shape of Fig. 3.

    windcli campaign fixedwing-helix [-n 20] [--duration 60] [--workers 2] [--seeds A:B]
                                     [--filters fw-iekf,fw-ekf,...,fw-ekf-euler]
    python benchmarks/helix_campaign.py [-n 20] [--duration 60] [--workers 2] [--plot out.png]
                                        [--seed0 1000] [--extra fw-ekf-euler]

For each of ``n`` seeded ``fixedwing-helix`` flights (the MTD2 in level flight, then a
descending helical turn at 20 m/s through 1-D von Karman turbulence, L = 20 ft, sigma = 10
ft/s), ``fw-iekf`` and ``fw-ekf`` run from t = 0 with the deliberately bad initial estimate
of Section 5 (``X0 = (0, 0, -200)`` m, ``Theta0 = (4 pi/3, 5 pi/4, 7 pi/6)`` rad, ``v0 =
(-20, 5, 50)`` m/s, ``omega0 = (5, -5, 1)`` rad/s, ``V_w0 = (-25, -10, 15)`` m/s), ``P(0) =
I`` and the paper's Q and R (the filters' defaults). Printed:

* the wind RMS error over time, ``RMSE(t) = sqrt(mean_j |V_w,j(t) - V_w_hat,j(t)|^2)`` over the
  runs (3-D error), at a few times (Fig. 3's curves), or as a PNG with ``--plot``;
* a table per filter: RMSE per component over the transient (first ``TRANSIENT`` s) and after
  convergence (``t > CONVERGED`` s), the time after which ``RMSE(t)`` (1-s running mean square)
  stays below 1.5x its converged level, and in how many runs the IEKF's converged (and
  transient) error is the lower one.

Beside them ``triangle`` (the direct wind triangle, :mod:`windcli.filters.triangle`) runs on
the same flights: the baseline the filters must beat; ``fw-iekf-gust`` (the gust drive and R
set by hand to the helix's sensors) and ``fw-iekf-realistic`` (the default model: noise and
gust drive read from the log, :mod:`windcli.filters.autotune`), from the same initial
estimate. The table also gives, after ``CONVERGED`` s, the wind NEES per dof (3 dof from the
per-axis stds, 1 when consistent) and each kind's mean NIS per dimension (1 when consistent).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from windcli.campaign import Engine, Outcome, seed_batches

SCENARIO = "fixedwing-helix"
FILTERS = ("fw-iekf", "fw-ekf")
#: run beside them: the direct wind triangle (its defaults, no window), the bar to beat, and
#: fw-iekf with the gust drive (se3wind.Config.q_gust) and R matched to the helix's sensors
#: (GPS 1 m, probe 0.1 m/s, attitude and gyro 0.005; q_omega 0.1 for the differentiated
#: moment), from the paper's initial estimate too
BASELINES = ("triangle", "fw-iekf-gust", "fw-iekf-realistic")
ALL = FILTERS + BASELINES
#: columns run only when asked (``--extra``): paper 002's EKF as printed, on Euler angles
#: (:mod:`windcli.filters.fw_ekf_euler`), from the same initial estimate, Q and R
OPTIONAL = ("fw-ekf-euler",)
CHOICES = ALL + OPTIONAL  #: the columns it can run
DEFAULT_FILTERS = ALL
DEFAULT_N, DEFAULT_DURATION = 20, 60.0
OPTIONS = ()  #: no settings of its own
ERRORS_KIND = "fixedwing"
BATCH = 5  # seeds simulated in one vectorised loop (one task)
GUST = dict(
    gps_pos_std=(1.0, 1.0, 1.0), vr_std=0.1, attitude_std=0.005, gyro_std=0.005, q_gust=8.0,
    q_omega=0.1,
)  # fmt: skip


def _spec(label):
    """(filter name, Config or None) of a campaign column."""
    from windcli.filters import se3wind

    if label in FILTERS + OPTIONAL:
        return label, paper_config()
    if label == "fw-iekf-gust":
        return "fw-iekf", se3wind.Config(**{**paper_config().__dict__, **GUST})
    if label == "fw-iekf-realistic":  # the default model: noise and gust drive from the log
        unset = dict.fromkeys(se3wind.SE3_PRESETS["paper"])  # None: the realistic preset's
        kw = {**paper_config().__dict__, **unset, "model": "realistic"}
        return "fw-iekf", se3wind.Config(**kw)
    return label, None


#: the kinds' short names in the report (se3wind.MEASUREMENTS order)
MEAS_SHORT = ("gps", "att", "air", "gyro")
DT_GRID = 0.02  # s: the probe (airdata) rate of the helix: scored where it measures
TRANSIENT = 5.0  # s
CONVERGED = 10.0  # s
TIMES = (0.0, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0)


def paper_config():
    """The filters' Config with Section 5's initial estimate (and its Q, R, P0 defaults)."""
    from windcli.filters import se3wind

    pi = se3wind.PAPER_INITIAL
    return se3wind.Config(
        model="paper", x0_pos=pi["pos"], x0_euler=pi["euler"], x0_vr=pi["vr"], x0_omega=pi["omega"],
        x0_wind=pi["wind"],
    )  # fmt: skip


def run_flight(flight, truth, duration, names=ALL):
    """Both filters on one flight: dict filter -> (n_grid, 3) wind error N/E/D (NaN after a
    divergence) on the grid ``k DT_GRID``; ``filter/nees`` (n_grid,) the 3-dof wind NEES,
    ``filter/nis`` the mean NIS per dimension of each kind after ``CONVERGED`` s and
    ``filter/health`` the healthy fraction (NaN when diverged)."""
    from windcli.filters import runner, se3wind

    n_grid = int(duration / DT_GRID)
    tg = DT_GRID * np.arange(n_grid)
    out = {}
    for name in names:
        a = np.full((n_grid, 3), np.nan)
        nees = np.full(n_grid, np.nan)
        nis = np.full(len(se3wind.MEASUREMENTS), np.nan)
        healthy = math.nan
        try:
            filt, cfg = _spec(name)
            est = runner.run(filt, flight, None, cfg)
            t = est["t"]
            var = np.zeros(n_grid)
            for k, c in enumerate("ned"):
                # a filter's rows end where it diverged (NaN after); the triangle's at the
                # last GPS sample, a fraction of a second before the end: held
                right = np.nan if name in FILTERS + OPTIONAL else None
                a[:, k] = np.interp(tg, t, est[f"wind_{c}"], right=right) - np.interp(
                    tg, truth.t, truth[f"wind_{c}"]
                )
                sd = np.interp(tg, t, est[f"wind_{c}_std"], right=right)
                var += (a[:, k] / sd) ** 2
            nees = var  # 3 dof (per-axis stds: the cross-covariances are not written)
            # after convergence, as the errors: the bad initial estimate's first seconds give
            # GPS innovations of hundreds of metres
            late = t > CONVERGED
            nis = np.full(len(se3wind.MEASUREMENTS), np.nan)
            for j, (k, d) in enumerate(zip(se3wind.MEASUREMENTS, se3wind.MEAS_DIMS, strict=True)):
                v = est[f"nis_{k}"][late] if f"nis_{k}" in est else np.array([])
                if np.isfinite(v).any():
                    nis[j] = float(np.nanmean(v)) / d
            healthy = est.attrs["health"]["healthy_fraction"]
        except runner.FilterDiverged as e:  # keep NaN: counted as diverged
            print(f"  {name} diverged at {e.time:.2f} s", file=sys.stderr)
        out[name] = a
        out[name + "/nees"] = nees
        out[name + "/nis"] = nis
        out[name + "/health"] = np.float64(healthy)
    return out


def _job(args):
    """One task: the flights of a batch of seeds, simulated in one vectorised loop."""
    seeds, duration, names, errors = args
    from windcli.sim.scenarios import run_many

    flights = run_many("fixedwing-helix", seeds, duration=duration, sensor_errors=errors)
    return [run_flight(r.to_flight(), r.truth_stream(), duration, names) for r in flights]


def campaign(n=20, duration=60.0, workers=None, progress=None, batch=BATCH, first_seed=0,
             names=ALL, seeds=None, engine=None, sensor_errors="ideal"):  # fmt: skip
    """Run the campaign; dict filter -> (n, n_grid, 3) wind errors (runs stacked). Seeds
    ``first_seed`` .. ``first_seed + n - 1`` (or ``seeds``; tune on 0-99, report on 1000 and
    up), ``batch`` of them per task; ``engine``: where the tasks run
    (:class:`windcli.campaign.Engine`; default a process pool of ``workers``)."""
    engine = engine or Engine(workers)
    seeds = list(seeds) if seeds is not None else list(range(first_seed, first_seed + n))
    jobs = [(b, duration, tuple(names), sensor_errors)
            for b in seed_batches(seeds, batch, engine.workers)]  # fmt: skip
    per_run = engine.map(_job, jobs, len(seeds), progress)
    return {f: np.stack([r[f] for r in per_run]) for f in per_run[0]}


def summarise(res) -> dict:
    """Per filter: RMSE(t) (3-D, over the runs), transient / converged RMSE per component,
    convergence time; per run the converged and transient 3-D RMS errors."""
    out = {}
    k0, k1 = int(TRANSIENT / DT_GRID), int(CONVERGED / DT_GRID)
    for name, a in res.items():
        if "/" in name:
            continue
        ok = np.all(np.isfinite(a), axis=(1, 2))
        e = a[ok]
        rmse_t = np.sqrt(np.mean(np.sum(e**2, axis=2), axis=0))
        level = float(np.sqrt(np.mean(rmse_t[k1:] ** 2)))
        # 1-s running mean square: single gusts should not count as "not converged"
        w = max(1, int(round(1.0 / DT_GRID)))
        ms = np.convolve(rmse_t**2, np.ones(w) / w, mode="same")
        above = np.flatnonzero(np.sqrt(ms) > 1.5 * level)
        t_conv = (above[-1] + 1) * DT_GRID if above.size else 0.0
        run_conv = np.full(a.shape[0], np.nan)
        run_tr = np.full(a.shape[0], np.nan)
        run_conv[ok] = np.sqrt(np.mean(np.sum(e[:, k1:] ** 2, axis=2), axis=1))
        run_tr[ok] = np.sqrt(np.mean(np.sum(e[:, :k0] ** 2, axis=2), axis=1))
        out[name] = {
            "rmse_t": rmse_t,
            "transient": np.sqrt(np.mean(e[:, :k0] ** 2, axis=(0, 1))),
            "converged": np.sqrt(np.mean(e[:, k1:] ** 2, axis=(0, 1))),
            "converged_3d": level,
            "t_converge": float(t_conv),
            "run_converged": run_conv,
            "run_transient": run_tr,
            "diverged": int((~ok).sum()),
            "runs": int(a.shape[0]),
        }
        if name + "/nees" in res:
            ne = res[name + "/nees"][ok][:, k1:]
            out[name]["nees"] = float(np.nanmean(ne)) if ne.size else math.nan
            # per kind: the mean over the runs of each run's mean NIS / dim
            v = res[name + "/nis"][ok]
            out[name]["nis"] = np.nanmean(v, axis=0) if np.isfinite(v).any() else None
    if "fw-iekf" not in out:  # nothing to compare the EKFs with
        return out
    i = out["fw-iekf"]
    if "fw-ekf" in out:
        e = out["fw-ekf"]
        both = np.isfinite(i["run_converged"]) & np.isfinite(e["run_converged"])
        out["iekf_wins_converged"] = int(
            np.sum(i["run_converged"][both] < e["run_converged"][both])
        )
        out["iekf_wins_transient"] = int(
            np.sum(i["run_transient"][both] < e["run_transient"][both])
        )
        out["compared"] = int(both.sum())
    for o in (f for f in OPTIONAL if f in out):  # the IEKF against an optional EKF too
        e = out[o]
        both = np.isfinite(i["run_converged"]) & np.isfinite(e["run_converged"])
        out[f"vs {o}"] = tuple(
            int(np.sum(i[k][both] < e[k][both])) for k in ("run_converged", "run_transient")
        ) + (int(both.sum()),)
    return out


def format_report(s) -> str:
    lines = ["Fig. 3 shape: wind RMS error (3-D, m/s) over the runs vs time"]
    names = [f for f in ALL + OPTIONAL if f in s]
    lines.append(f"{'t (s)':>7} " + " ".join(f"{f:>8}" for f in names))
    for tt in TIMES:
        k = int(round(tt / DT_GRID))
        if k < len(s[names[0]]["rmse_t"]):
            lines.append(f"{tt:7.1f} " + " ".join(f"{s[f]['rmse_t'][k]:8.2f}" for f in names))
    lines.append("")
    lines.append(
        f"{'filter':8} {'0-' + format(TRANSIENT, 'g') + ' s N/E/D':>20} "
        f"{'>' + format(CONVERGED, 'g') + ' s N/E/D':>20} {'3-D':>6} {'t_conv':>7} {'div':>4}"
        f" {'NEES/3':>8}  NIS/dim " + "/".join(MEAS_SHORT)
    )
    for f in names:
        r = s[f]
        tr = "/".join(f"{v:.2f}" for v in r["transient"])
        cv = "/".join(f"{v:.2f}" for v in r["converged"])
        nis = r.get("nis")
        nis = "-" if nis is None or not np.isfinite(nis).any() else "/".join(
            f"{v:.3g}" for v in nis)  # fmt: skip
        lines.append(
            f"{f:8} {tr:>20} {cv:>20} {r['converged_3d']:6.2f} {r['t_converge']:6.2f}s "
            f"{r['diverged']:4d} {r.get('nees', math.nan) / 3:8.3g}  {nis}"
        )
    if "compared" in s:
        lines.append(
            f"IEKF lower than EKF in {s['iekf_wins_converged']}/{s['compared']} runs after "
            f"{CONVERGED:g} s, {s['iekf_wins_transient']}/{s['compared']} over the first "
            f"{TRANSIENT:g} s; t_conv: RMSE(t) (1-s mean) stays below 1.5x its level after "
            f"{CONVERGED:g} s"
        )
    for o in (f for f in OPTIONAL if f"vs {f}" in s):
        w = s[f"vs {o}"]
        lines.append(
            f"IEKF lower than {o} in {w[0]}/{w[2]} runs after {CONVERGED:g} s, {w[1]}/{w[2]} "
            f"over the first {TRANSIENT:g} s"
        )
    return "\n".join(lines)


def ascii_plot(s, width=60, height=14, t_max=10.0) -> str:
    """Fig. 3 as text: RMSE(t) of both filters over the first ``t_max`` s (log scale)."""
    n = min(len(s[FILTERS[0]]["rmse_t"]), int(t_max / DT_GRID))
    cols = np.linspace(0, n - 1, width).astype(int)
    vals = {f: s[f]["rmse_t"][cols] for f in FILTERS}
    lo = math.log10(max(1e-3, min(v.min() for v in vals.values())))
    hi = math.log10(max(v.max() for v in vals.values()))
    grid = [[" "] * width for _ in range(height)]
    for f, mark in zip(FILTERS, "ie", strict=True):
        for c, v in enumerate(vals[f]):
            r = int(round((hi - math.log10(max(v, 1e-3))) / max(hi - lo, 1e-9) * (height - 1)))
            grid[r][c] = "*" if grid[r][c] not in (" ", mark) else mark
    lines = [f"RMSE (m/s, log) {10**hi:.1f} .. {10**lo:.2f};  i = fw-iekf, e = fw-ekf, * = both"]
    lines += ["|" + "".join(row) for row in grid]
    lines.append("+" + "-" * width + f"> t (0-{t_max:g} s)")
    return "\n".join(lines)


def save_plot(s, path, t_max=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for f in (f for f in ALL + OPTIONAL if f in s):
        r = s[f]["rmse_t"]
        t = DT_GRID * np.arange(len(r))
        ax.semilogy(t, r, label=f.upper().replace("FW-", ""))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("wind RMS error (m/s)")
    runs = next(s[f]["runs"] for f in ALL + OPTIONAL if f in s)
    ax.set_title(f"paper 002 Fig. 3 shape, {runs} helix runs")
    if t_max:
        ax.set_xlim(0, t_max)
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def records(res: dict, seeds) -> list[dict]:
    """One record per run and filter: the wind RMSE per component over the first
    ``TRANSIENT`` s and after ``CONVERGED`` s (m/s), the 3-D RMSE of both, the wind NEES per
    dof after ``CONVERGED`` s, the mean NIS per dimension of each kind, the healthy fraction
    and diverged."""
    k0, k1 = int(TRANSIENT / DT_GRID), int(CONVERGED / DT_GRID)
    out = []
    for j, seed in enumerate(seeds):
        for name in (f for f in ALL + OPTIONAL if f in res):
            e = res[name][j]
            rec = {"seed": seed, "filter": name, "diverged": bool(not np.all(np.isfinite(e)))}
            with np.errstate(all="ignore"):
                for k, c in enumerate("ned"):
                    rec[f"rmse_wind_{c}_transient"] = float(np.sqrt(np.mean(e[:k0, k] ** 2)))
                    rec[f"rmse_wind_{c}_converged"] = float(np.sqrt(np.mean(e[k1:, k] ** 2)))
                rec["rmse_wind_3d_transient"] = float(np.sqrt(np.mean(np.sum(e[:k0] ** 2, 1))))
                rec["rmse_wind_3d_converged"] = float(np.sqrt(np.mean(np.sum(e[k1:] ** 2, 1))))
                ne = res[name + "/nees"][j][k1:]
                fin = np.isfinite(ne)
                rec["nees_wind_per_dof"] = float(np.mean(ne[fin])) / 3 if fin.any() else np.nan
            for kind, v in zip(MEAS_SHORT, res[name + "/nis"][j], strict=True):
                rec[f"nis_{kind}_per_dim"] = float(v)
            rec["healthy_fraction"] = float(res[name + "/health"][j])
            out.append(rec)
    return out


def execute(seeds, filters, sensor_errors, duration, engine, progress=None) -> Outcome:
    """The campaign for :func:`windcli.campaign.run`: its summary, tables and records."""
    res = campaign(duration=duration, progress=progress, names=filters, seeds=seeds,
                   engine=engine, sensor_errors=sensor_errors)  # fmt: skip
    summary = summarise(res)
    return Outcome(summary, format_report(summary), records(res, seeds),
                   f"sensor errors {sensor_errors}")  # fmt: skip
