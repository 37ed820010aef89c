"""Monte-Carlo campaign of paper 000 Section V on simulated box surveys: the shape of Table 3.

    python benchmarks/fw_campaign.py [-n 200] [--duration 150] [--workers N] [--skip 0]
                                     [--sensor-errors ideal|realistic|FILE.toml] [--seed0 S]

A thin caller of ``windcli campaign fixedwing-survey`` (:mod:`windcli.campaigns.fixedwing`:
what it runs, its measured figures); its names are this module's too.
"""

from __future__ import annotations

import argparse

from windcli.campaigns import fixedwing as _campaign


def __getattr__(name):  # the campaign's names, as when its code lived here
    return getattr(_campaign, name)


def main(argv=None) -> int:
    from windcli.campaign import print_progress, run
    from windcli.errors import WindcliError

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--skip", type=float, default=0.0, help="score rows after this time, s")
    ap.add_argument("--sensor-errors", default="ideal", help="ideal | realistic | FILE.toml")
    ap.add_argument(
        "--seed0", type=int, default=0, help="first seed (tune on 0-99, report on 1000 and up)"
    )
    ap.add_argument("--filters", default=",".join(_campaign.FILTERS), help="comma-separated subset")
    a = ap.parse_args(argv)
    try:
        r = run(
            "fixedwing-survey", seeds=range(a.seed0, a.seed0 + a.n), duration=a.duration,
            workers=a.workers, sensor_errors=a.sensor_errors, filters=a.filters, skip=a.skip,
            progress=print_progress,
        )  # fmt: skip
    except WindcliError as e:
        ap.error(str(e))
    print(r.text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
