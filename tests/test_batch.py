"""``windcli batch`` (issue 16): many flights from a manifest or a folder, a failure that does
not stop the others, resumable runs, and the same records serially, on a process pool and
on a Dask LocalCluster."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from windcli.batch import ManifestError, batch, read_manifest, scan_folder
from windcli.cli import main

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
MANIFEST = """
[defaults]
skip_transient = 10.0

[[flight]]
log = "quad_hover.bin"
truth = "quad_hover_truth.parquet"
calibration = "{cal}"
filters = ["tekf"]
tags = {{site = "sim", aircraft = "sk8"}}

[[flight]]
log = "fixedwing_survey.data"
truth = "fixedwing_survey_truth.parquet"
filters = ["mekf", "triangle"]
tags = {{site = "sim", aircraft = "mtd2"}}

[[flight]]
log = "broken.bin"
name = "broken"
"""


@pytest.fixture
def flights(tmp_path):
    """The samples a manifest names, and a truncated log that cannot be read."""
    d = tmp_path / "flights"
    d.mkdir()
    for n in ("quad_hover.bin", "quad_hover_truth.parquet", "fixedwing_survey.data",
              "fixedwing_survey.log", "fixedwing_survey_truth.parquet"):  # fmt: skip
        shutil.copy(SAMPLES / n, d / n)
    (d / "broken.bin").write_bytes((SAMPLES / "quad_hover.bin").read_bytes()[:300])
    (d / "m.toml").write_text(MANIFEST.format(cal=ROOT / "calibration" / "sk8_paper.toml"))
    return d


def _figures(records):
    """The records without what differs between runs (timing, resume flag)."""
    return sorted(
        ({k: v for k, v in r.items() if k not in ("seconds", "resumed")} for r in records),
        key=lambda r: (r["flight"], r["filter"] or ""),
    )


def test_a_manifest_runs_every_flight_and_a_failure_stops_none(flights, tmp_path):
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["batch", str(flights / "m.toml"), "-o", str(out), "--workers",
                                  "1"])  # fmt: skip
    assert r.exit_code == 1, r.output  # the broken flight failed
    df = pd.read_parquet(out / "batch.parquet")
    assert set(df["flight"]) == {"quad_hover", "fixedwing_survey", "broken"}
    bad = df[df["flight"] == "broken"]
    assert list(bad["status"]) == ["failed"] and "broken.bin" in bad["reason"].iloc[0]
    ok = df[df["status"] == "ok"].set_index("filter")
    assert set(ok.index) == {"tekf", "mekf", "triangle"}
    assert set(df["tag_aircraft"].dropna()) == {"sk8", "mtd2"}
    # the table's figures are compare's on the same estimates
    from windcli.compare import compare

    c = compare(out / "quad_hover" / "estimates", flights / "quad_hover_truth.parquet",
                skip_transient=10.0)  # fmt: skip
    assert ok.loc["tekf", "speed_rmse"] == pytest.approx(c.rows[0].metrics["speed_rmse"])
    assert json.loads((out / "quad_hover" / "compare.json").read_text())["estimators"]
    # the survey's mekf is within 0.1 m/s of its constant 4 m/s wind, the calm prior 4 m/s off
    assert ok.loc["mekf", "speed_rmse"] < 0.1 and ok.loc["mekf", "healthy_fraction"] == 1.0
    assert "failed: broken" in r.output and "tekf" in r.output
    assert pd.read_csv(out / "batch.csv").shape[0] == len(df)


def test_unchanged_flights_are_not_rerun_and_a_change_reruns_only_its_flight(flights, tmp_path):
    out = tmp_path / "out"
    first = batch(flights / "m.toml", out, workers=1)
    again = batch(flights / "m.toml", out, workers=1)
    assert all(r["resumed"] for r in again.records)
    assert _figures(again.records) == _figures(first.records)
    text = (flights / "m.toml").read_text().replace('"triangle"]', '"triangle", "v-ukf"]')
    (flights / "m.toml").write_text(text)  # the survey's filters changed, nothing else
    third = batch(flights / "m.toml", out, workers=1)
    rerun = {r["flight"] for r in third.records if not r["resumed"]}
    assert rerun == {"fixedwing_survey"}
    assert "v-ukf" in {r["filter"] for r in third.records}
    forced = batch(flights / "m.toml", out, workers=1, force=True)
    assert not any(r["resumed"] for r in forced.records)


def test_the_same_records_serially_on_a_pool_and_on_dask(flights, tmp_path):
    serial = batch(flights / "m.toml", tmp_path / "a", workers=1)
    pool = batch(flights / "m.toml", tmp_path / "b", workers=2)
    assert _figures(pool.records) == _figures(serial.records)
    pytest.importorskip("distributed")
    dask = batch(flights / "m.toml", tmp_path / "c", workers=2, dask="local")
    assert _figures(dask.records) == _figures(serial.records)


def test_a_folder_runs_its_logs_with_their_truth_files(tmp_path):
    d = tmp_path / "f"
    d.mkdir()
    for n in ("quad_hover.bin", "quad_hover_truth.parquet", "quad_hover_trisonica.txt"):
        shutil.copy(SAMPLES / n, d / n)
    shutil.copy(ROOT / "calibration" / "sk8_paper.toml", d / "calibration.toml")
    jobs = scan_folder(d)
    assert [j.name for j in jobs] == ["quad_hover"]  # the TriSonica capture is a truth
    assert jobs[0].truth.endswith("quad_hover_truth.parquet") and jobs[0].calibration


@pytest.mark.parametrize(
    "text,fragment",
    [
        ("[[flight]]\nlog = 3\n", "log must be a path"),
        ("[[flight]]\nlog = 'a.bin'\nspeed = 1\n", "unknown key speed"),
        ("[[flight]]\nlog = 'a.bin'\nfilters = ['nope']\n", "unknown filter(s) nope"),
        ("[[flight]]\nlog = 'a.bin'\noffset = 'x'\n", "offset must be a finite number"),
        ("[defaults]\ncolour = 1\n[[flight]]\nlog = 'a.bin'\n", "[defaults] has no key colour"),
        ("[[flight]]\nlog = 'a.bin'\n[[flight]]\nlog = 'b/a.bin'\n", "two flights named a"),
        ("flight = 1\n", "no flight"),
        ("[[flight\n", "not a valid TOML manifest"),
    ],
)
def test_a_bad_manifest_is_one_line_and_exit_2(tmp_path, text, fragment):
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(ManifestError, match=None) as e:
        read_manifest(p)
    assert fragment in str(e.value) and "\n" not in str(e.value)
    r = CliRunner().invoke(main, ["batch", str(p), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2 and r.output.count("windcli: error:") == 1


def test_max_rmse_makes_a_flight_count_as_failed(flights, tmp_path):
    res = batch(flights / "m.toml", tmp_path / "o", workers=1, max_rmse=0.001)
    over = [r for r in res.records if r["status"] == "over"]
    assert {r["filter"] for r in over} >= {"tekf", "mekf"}
    assert all("max_rmse" in r["reason"] for r in over)
    assert np.all([r["speed_rmse"] > 0.001 for r in over])
