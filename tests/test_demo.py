"""``windcli demo``: the whole pipeline on the bundled sample logs, through the CLI."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from conftest import ROOT
from windcli.cli import main
from windcli.errors import WindcliError


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    r = CliRunner().invoke(main, ["demo", "--samples", str(ROOT / "sample_logs"), "-o", str(out)])
    return r, out


def test_demo_runs_the_pipeline(demo_run):
    from windcli.demo import DEMO_FILTERS

    r, out = demo_run
    assert r.exit_code == 0, r.output
    assert sorted(p.stem for p in (out / "quad_hover").glob("*.parquet")) == sorted(
        DEMO_FILTERS["multirotor"]
    )  # the default set only: each other filter would compile its kernel on a first run
    assert (out / "sk8_sim.toml").exists() and (out / "report.txt").exists()
    for p in ("compare_timeseries.png", "compare_error_hist.png", "compare_scatter.png"):
        assert (out / "plots" / "quad_hover" / p).stat().st_size > 10_000
    assert "calibrate on" in r.output and "done" in r.output  # progress
    report = (out / "report.txt").read_text()
    assert "speed RMSE" in report
    assert "health: 100.0 % of rows healthy" in report  # each summary has its health line
    assert "healthy" in report.split("speed RMSE")[0].splitlines()[-1]  # a compare column


def test_demo_rmse_bounds(demo_run):
    from windcli.compare import compare

    _, out = demo_run
    comp = compare(out / "quad_hover", ROOT / "sample_logs" / "quad_hover_trisonica.txt",
                   offset=0.8, skip_transient=10.0)  # fmt: skip
    rmse = {row.filter: row.metrics["speed_rmse"] for row in comp.rows}
    # measured 0.139 (iekf, ekf), 0.816 (static) m/s; the truth's own variation about its
    # mean is 1.13 m/s (so a mean-wind output scores about that) and the wind is 8.8 m/s
    assert rmse["iekf"] < 0.2 and rmse["ekf"] < 0.2
    assert rmse["static"] < 1.0


def test_demo_fixed_wing_part(demo_run):
    from windcli.compare import compare
    from windcli.demo import DEMO_FILTERS, fixedwing_filters

    _, out = demo_run
    assert sorted(p.stem for p in (out / "fixedwing_survey").glob("*.parquet")) == sorted(
        DEMO_FILTERS["fixedwing"]
    )
    assert set(DEMO_FILTERS["fixedwing"]) <= set(fixedwing_filters())
    truth = ROOT / "sample_logs" / "fixedwing_survey_truth.parquet"
    comp = compare(out / "fixedwing_survey", truth, skip_transient=10.0)  # as the demo does
    m = {row.filter: row.metrics for row in comp.rows}
    # a constant 4 m/s wind (3.46, 2.00 N/E): the RMSE is the estimate's bias, 0.1 / 0.12
    # m/s is 3 % of the wind; a calm prior (zero) is 4 m/s off, a wind 3 deg off 0.2 m/s
    assert m["mekf"]["speed_rmse"] < 0.1 and m["mekf"]["e_rmse"] < 0.12
    assert "Fixed-wing survey vs the 10 Hz tower" in (out / "report.txt").read_text()


def test_demo_all_filters_runs_every_filter(tmp_path):
    """--all-filters: every multirotor filter on the hover, every fixed-wing one on the survey
    (the paper-000 filters in the second process, the fw-* ones here), one table each."""
    from windcli.demo import fixedwing_filters
    from windcli.filters import FILTERS

    out = tmp_path / "all"
    r = CliRunner().invoke(
        main, ["demo", "--all-filters", "--samples", str(ROOT / "sample_logs"), "-o", str(out)]
    )
    assert r.exit_code == 0, r.output
    fw = fixedwing_filters()
    quad = sorted(p.stem for p in (out / "quad_hover").glob("*.parquet"))
    assert quad == sorted(n for n in FILTERS if n not in fw)
    assert sorted(p.stem for p in (out / "fixedwing_survey").glob("*.parquet")) == sorted(fw)
    report = (out / "report.txt").read_text()
    table = report.split("# Fixed-wing survey vs the simulated truth")[1].split("# ")[0]
    assert all(f"\n{n} " in table for n in fw)
    assert "--all-filters runs every filter" not in report


def test_demo_refuses_to_overwrite_and_bad_samples(demo_run, tmp_path):
    _, out = demo_run
    r = CliRunner().invoke(main, ["demo", "--samples", str(ROOT / "sample_logs"), "-o", str(out)])
    assert r.exit_code == 2 and "--force" in r.output
    r = CliRunner().invoke(main, ["demo", "--samples", str(tmp_path), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2 and "not the sample_logs folder" in r.output
    assert "Traceback" not in r.output


def test_demo_outside_a_checkout_makes_the_samples_once_in_the_user_cache(tmp_path, monkeypatch):
    """Issue 18: an installed windcli has no sample_logs/ beside it; the demo said 'not the
    sample_logs folder' without a word on how to make them."""
    import shutil

    import windcli.sim.samples
    from windcli.demo import NEEDED, sample_folder

    made = []

    def fake_make(out):  # the real one simulates for seconds: copy the committed samples
        made.append(out)
        shutil.copytree(ROOT / "sample_logs", out)

    monkeypatch.setattr(windcli.sim.samples, "make_samples", fake_make)
    monkeypatch.setenv("WINDCLI_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)  # no sample_logs/ here
    lines = []
    S = sample_folder(None, lines.append)
    assert S.parent == tmp_path / "cache" and all((S / n).exists() for n in NEEDED)
    assert len(made) == 1 and lines[0].startswith(f"making the sample logs in {S}")
    assert sample_folder(None, lines.append) == S and len(made) == 1  # once
    with pytest.raises(WindcliError, match="python -m windcli.sim.samples"):
        sample_folder(tmp_path / "nothing", lines.append)
