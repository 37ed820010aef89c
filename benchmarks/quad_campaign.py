"""Monte-Carlo campaign of paper 001 Section IV-E on simulated hovers: Tables VI-VIII shapes.

    python benchmarks/quad_campaign.py [-n 50] [--duration 90] [--workers 2]
        [--seed0 1000] [--sensor-errors ideal|realistic|FILE.toml] [--calibration auto]
        [--tables VI,VII,VIII]

A thin caller of ``windcli campaign quad-hover`` (:mod:`windcli.campaigns.quad`: what it
runs, its measured figures); its names are this module's too.
"""

from __future__ import annotations

import argparse

from windcli.campaigns import quad as _campaign


def __getattr__(name):  # the campaign's names, as when its code lived here
    return getattr(_campaign, name)


def main(argv=None) -> int:
    from windcli.campaign import print_progress, run
    from windcli.errors import WindcliError

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=50)
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument(
        "--seed0", type=int, default=1000,
        help="first seed (default 1000: held out; the filters were tuned on seeds 0-99)",
    )  # fmt: skip
    ap.add_argument(
        "--sensor-errors", default="ideal", metavar="ideal|realistic|FILE.toml",
        help="quad sensor-error profile of the hover (and per-seed calibration) flights",
    )  # fmt: skip
    ap.add_argument(
        "--calibration", choices=("auto", "bundled", "per-seed"), default="auto",
        help="bundled sample calibration, or each seed's own calibration flight (auto: "
        "bundled for ideal, per-seed otherwise)",
    )  # fmt: skip
    ap.add_argument("--tables", default="VI,VII,VIII", help="e.g. VI or VI,VIII")
    ap.add_argument("--attitude-init", choices=("identity", "logged"), default="identity")
    ap.add_argument("--attitude-std", type=float, default=0.6)
    ap.add_argument(
        "--gate", type=float, default=None,
        help="gate false-alarm probability of every filter (0: no gate, as Algorithm 1; "
        "default: the filters' own)",
    )  # fmt: skip
    ap.add_argument(
        "--yaw-sweep", default="0,0", metavar="CAL,TEST",
        help="yaw rates (deg/s) of the calibration and test hovers (e.g. 1,6; default 0,0)",
    )  # fmt: skip
    a = ap.parse_args(argv)
    try:
        r = run(
            "quad-hover", seeds=range(a.seed0, a.seed0 + a.n), duration=a.duration,
            workers=a.workers, sensor_errors=a.sensor_errors, calibration=a.calibration,
            tables=a.tables, attitude_init=a.attitude_init, attitude_std=a.attitude_std,
            gate=a.gate, yaw_sweep=a.yaw_sweep, progress=print_progress,
        )  # fmt: skip
    except WindcliError as e:
        ap.error(str(e))
    print(r.text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
