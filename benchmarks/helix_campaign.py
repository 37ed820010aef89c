"""Monte-Carlo campaign of paper 002 Section 5 on simulated helices: the shape of Fig. 3.

    python benchmarks/helix_campaign.py [-n 20] [--duration 60] [--workers 2] [--plot out.png]
                                        [--seed0 1000] [--extra fw-ekf-euler]

A thin caller of ``windcli campaign fixedwing-helix`` (:mod:`windcli.campaigns.helix`: what
it runs, its measured figures); its names are this module's too.
"""

from __future__ import annotations

import argparse

from windcli.campaigns import helix as _campaign


def __getattr__(name):  # the campaign's names, as when its code lived here
    return getattr(_campaign, name)


def main(argv=None) -> int:
    from windcli.campaign import print_progress, run
    from windcli.errors import WindcliError

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--plot", default=None, help="write Fig. 3 as a PNG here (and print ASCII)")
    ap.add_argument(
        "--seed0", type=int, default=0, help="first seed (tune on 0-99, report on 1000 and up)"
    )
    ap.add_argument(
        "--extra", action="append", default=[], choices=_campaign.OPTIONAL,
        help="an optional column",
    )  # fmt: skip
    a = ap.parse_args(argv)
    try:
        r = run(
            "fixedwing-helix", seeds=range(a.seed0, a.seed0 + a.n), duration=a.duration,
            workers=a.workers, filters=_campaign.ALL + tuple(a.extra), progress=print_progress,
        )  # fmt: skip
    except WindcliError as e:
        ap.error(str(e))
    print(r.text)
    if a.plot:
        print(_campaign.ascii_plot(r.summary))
        _campaign.save_plot(r.summary, a.plot)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
