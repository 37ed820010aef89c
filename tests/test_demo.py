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
    r, out = demo_run
    assert r.exit_code == 0, r.output
    for name in ("iekf", "ekf", "tekf", "static"):
        assert (out / "quad_hover" / f"{name}.parquet").exists()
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
    # measured 0.129 (iekf, ekf), 0.585 (tekf), 0.816 (static) m/s
    assert rmse["iekf"] < 0.2 and rmse["ekf"] < 0.2
    assert rmse["tekf"] < 0.9 and rmse["static"] < 1.2


def test_demo_fixed_wing_part(demo_run):
    from windcli.compare import compare
    from windcli.demo import fixedwing_filters

    _, out = demo_run
    fw = fixedwing_filters()
    assert "mekf" in fw
    for name in fw:
        assert (out / "fixedwing_survey" / f"{name}.parquet").exists()
    truth = ROOT / "sample_logs" / "fixedwing_survey_truth.parquet"
    comp = compare(out / "fixedwing_survey", truth, skip_transient=10.0)  # as the demo does
    m = {row.filter: row.metrics for row in comp.rows}
    # a constant 4 m/s wind (3.46, 2.00 N/E): the RMSE is the estimate's bias, 0.1 / 0.12
    # m/s is 3 % of the wind; a calm prior (zero) is 4 m/s off, a wind 3 deg off 0.2 m/s
    assert m["mekf"]["speed_rmse"] < 0.1 and m["mekf"]["e_rmse"] < 0.12
    assert "Fixed-wing survey vs the 10 Hz tower" in (out / "report.txt").read_text()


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
