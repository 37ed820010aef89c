"""Two checks beside ``helix_campaign.py --extra fw-ekf-euler`` (paper 002 Fig. 3 against the
Euler-angle EKF), on the same seeds and the same paper initial estimate, Q and R:

    python benchmarks/fig3_euler_checks.py [-n 20] [--seed0 1000] [--duration 30]

1. ``fw-ekf-euler`` with the attitude entries' std raised by sqrt(2) (``attitude_std =
   0.01 sqrt(2)``): 9 entries of std s carry the rotation information of a rotation vector of
   std s / sqrt(2), so this variant sees exactly the attitude information of fw-iekf / fw-ekf
   (the as-printed R = 0.01^2 I_18 gives the Euler EKF sqrt(2) more).
2. The same filters on constant-wind helices (no turbulence), with the simulator's sensor
   noise and without it: the regimes in which the convergence from the bad start is visible
   rather than masked by the gusts the paper model cannot follow (noiseless, the model is
   exact and the paper's tiny R is right).

Printed: RMSE(t) (3-D, over the runs) at a few times, the RMS over 0.2-5 s and after 10 s,
and in how many runs fw-iekf's is the lower one.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import helix_campaign as hc  # noqa: E402

NAMES = ("fw-iekf", "fw-ekf", "fw-ekf-euler", "fw-ekf-euler-eqinfo")
TIMES = (0.0, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0)


def _errors(flight, truth, duration):
    from windcli.filters import runner

    n = int(duration / hc.DT_GRID)
    tg = hc.DT_GRID * np.arange(n)
    base = hc.paper_config()
    out = {}
    for name in NAMES:
        filt, cfg = name, base
        if name == "fw-ekf-euler-eqinfo":
            filt = "fw-ekf-euler"
            cfg = dataclasses.replace(base, attitude_std=base.attitude_std * math.sqrt(2.0))
        a = np.full((n, 3), np.nan)
        try:
            est = runner.run(filt, flight, None, cfg)
            for k, c in enumerate("ned"):
                a[:, k] = np.interp(tg, est["t"], est[f"wind_{c}"], right=np.nan) - np.interp(
                    tg, truth.t, truth[f"wind_{c}"]
                )
        except runner.FilterDiverged as e:
            print(f"  {name} diverged at {e.time:.2f} s", file=sys.stderr)
        out[name] = a
    return out


def run(seeds, duration, constant_wind, noise=True):
    from windcli.sim import helix
    from windcli.sim.scenarios import run_many

    runs = []
    if constant_wind:
        rng = np.random.default_rng(seeds[0])
        for s in seeds:
            w = tuple(rng.normal(0.0, 3.0, 3) * (1.0, 1.0, 0.3))
            r = helix.simulate(seed=s, duration=duration, wind=w, noise=noise)
            runs.append(_errors(r.to_flight(), r.truth_stream(), duration))
    else:
        for r in run_many("fixedwing-helix", seeds, duration=duration):
            runs.append(_errors(r.to_flight(), r.truth_stream(), duration))
    return {f: np.stack([r[f] for r in runs]) for f in NAMES}


def report(res, title):
    print(title)
    print(f"{'t (s)':>7} " + " ".join(f"{f:>19}" for f in NAMES))
    rm = {}
    for f, a in res.items():
        ok = np.all(np.isfinite(a), axis=(1, 2))
        rm[f] = (np.sqrt(np.mean(np.sum(a[ok] ** 2, axis=2), axis=0)), a, ok)
    for tt in TIMES:
        k = int(round(tt / hc.DT_GRID))
        if k < len(rm[NAMES[0]][0]):
            print(f"{tt:7.1f} " + " ".join(f"{rm[f][0][k]:19.3f}" for f in NAMES))
    k0, k1, k2 = int(0.2 / hc.DT_GRID), int(5.0 / hc.DT_GRID), int(10.0 / hc.DT_GRID)
    per = {}
    for f in NAMES:
        _, a, ok = rm[f]
        e2 = np.sum(a**2, axis=2)
        per[f] = (np.sqrt(np.mean(e2[:, k0:k1], axis=1)), np.sqrt(np.mean(e2[:, k2:], axis=1)))
        print(
            f"{f:>20}: RMS 0.2-5 s {np.sqrt(np.mean(e2[ok][:, k0:k1])):.3f}, after 10 s "
            f"{np.sqrt(np.mean(e2[ok][:, k2:])):.3f} m/s, diverged {int((~ok).sum())}"
        )
    for f in NAMES[1:]:
        w0 = int(np.sum(per["fw-iekf"][0] < per[f][0]))
        w1 = int(np.sum(per["fw-iekf"][1] < per[f][1]))
        n = len(per[f][0])
        print(f"  fw-iekf lower than {f}: {w0}/{n} runs over 0.2-5 s, {w1}/{n} after 10 s")
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=30.0)
    a = ap.parse_args(argv)
    seeds = list(range(a.seed0, a.seed0 + a.n))
    cases = (("von Karman turbulence (Fig. 3)", False, True),
             ("constant wind (no turbulence), sensor noise", True, True),
             ("constant wind, noiseless sensors", True, False))  # fmt: skip
    for what, const, noise in cases:
        report(run(seeds, a.duration, const, noise), f"{what}, seeds {seeds[0]}-{seeds[-1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
