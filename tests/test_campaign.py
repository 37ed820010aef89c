"""``windcli campaign`` (issue 16 item 3): the papers' Monte-Carlo campaigns as one command on
the batch engine. For each scenario a tiny campaign (two short flights, the fast tests'
settings) run by the command on a process pool gives the library's serial figures, and its
table holds one row per run and filter whose values are the summary's; bad input is one
line and exit code 2 before any work."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from windcli.campaign import parse_seeds, run, seed_batches, seed_note
from windcli.cli import main
from windcli.errors import WindcliError


def _cli(tmp_path, *args):
    """The command on 2 worker processes; (its stdout, the table read back)."""
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["campaign", *args, "--workers", "2", "-o", str(out)])
    assert r.exit_code == 0, r.output
    scenario = args[0]
    df = pd.read_parquet(out / f"{scenario}.parquet")
    csv = pd.read_csv(out / f"{scenario}.csv")
    assert list(csv.columns) == list(df.columns) and len(csv) == len(df)
    assert (out / f"{scenario}.txt").read_text().startswith(r.stdout.split("\n")[0])
    return r.stdout, df


def _same(lib, stdout, df):
    """The command's printed tables and its table are the library's (the closing line, with
    the wall time and where it ran, aside)."""
    assert stdout.startswith(lib.tables + "\n" + seed_note(lib.seeds) + "\n"), stdout
    ref = pd.DataFrame(lib.records)
    assert list(df.columns) == list(ref.columns)
    pd.testing.assert_frame_equal(df, ref, check_exact=True)


def test_fixedwing_survey_command_pool_equals_library_serial(tmp_path):
    filters = ("mekf", "v-ukf", "va-ukf")
    lib = run("fixedwing-survey", seeds="50:52", duration=60.0, filters=filters, workers=1)
    stdout, df = _cli(tmp_path, "fixedwing-survey", "--seeds", "50:52", "--duration", "60",
                      "--filters", ",".join(filters))  # fmt: skip
    _same(lib, stdout, df)
    assert "Table 3 shape" in stdout and "seeds 50-51: the TUNING set" in stdout
    assert len(df) == 2 * 3 and list(df["seed"]) == [50, 50, 50, 51, 51, 51]
    assert list(df["filter"]) == list(filters) * 2 and not df["held_out"].any()
    # the per-run rows are the summary's: equal row counts per run, so the RMSE over the runs
    # is the root mean of the runs' squares; and their std and NEES are finite and sensible
    s = lib.summary
    for f in filters:
        d = df[df["filter"] == f]
        assert s[f]["w"]["rmse"] == pytest.approx(np.sqrt(np.mean(d["rmse_wind"] ** 2)), 1e-12)
        assert s[f]["euler"]["rmse"] == pytest.approx(
            np.sqrt(np.mean(d["rmse_euler_deg"] ** 2)), 1e-12
        )
        assert s[f]["w"]["std"] == pytest.approx(d["std_wind"].mean(), 1e-12)
        assert np.all((d["nees_wind"] > 0.3) & (d["nees_wind"] < 10))
        assert np.all(d["healthy_fraction"] > 0.9) and not d["diverged"].any()
    assert df[df["filter"] == "va-ukf"]["rmse_vel"].isna().all()  # no ground speed state


def test_quad_hover_command_pool_equals_library_serial(tmp_path):
    lib = run("quad-hover", seeds="0:2", duration=30.0, tables="VI", workers=1)
    stdout, df = _cli(tmp_path, "quad-hover", "--seeds", "0:2", "--duration", "30",
                      "--tables", "VI")  # fmt: skip
    _same(lib, stdout, df)
    assert "Table VI shape" in stdout and "Table VII" not in stdout
    filters = ("ekf", "iekf", "iekf-paper", "tekf")
    assert len(df) == 2 * len(filters) and set(df["filter"]) == set(filters)
    assert set(df["table"]) == {"VI"} and df["calibration_trusted"].all()
    for f in filters:
        d = df[df["filter"] == f]
        s = lib.summary[("VI", f)]
        med = np.median(d[["rmse_wind_n_steady", "rmse_wind_e_steady"]].to_numpy(), axis=0)
        np.testing.assert_allclose(s["rmse_run_median"], med, rtol=1e-12)
        assert np.all(d["rmse_wind_n_steady"] < 2.0) and np.all(d["nees_wind_n"] > 0)
        # 30 s from the draw's ~7 m/s and 30 deg off: the health flags may cover the run
        assert np.all((d["healthy_fraction"] >= 0) & (d["healthy_fraction"] <= 1))


def test_fixedwing_helix_command_pool_equals_library_serial(tmp_path):
    lib = run("fixedwing-helix", seeds="0:2", duration=20.0, filters="fw-iekf,fw-ekf", workers=1)
    stdout, df = _cli(tmp_path, "fixedwing-helix", "--seeds", "0:2", "--duration", "20",
                      "--filters", "fw-iekf,fw-ekf")  # fmt: skip
    _same(lib, stdout, df)
    assert "Fig. 3 shape" in stdout and "IEKF lower than EKF in" in stdout
    assert len(df) == 2 * 2 and "triangle" not in set(df["filter"])
    for f in ("fw-iekf", "fw-ekf"):
        d = df[df["filter"] == f]
        s = lib.summary[f]
        np.testing.assert_allclose(s["run_converged"], d["rmse_wind_3d_converged"], rtol=1e-12)
        assert s["nees"] / 3 == pytest.approx(d["nees_wind_per_dof"].mean(), rel=1e-9)
        # from the deliberately bad initial estimate (~33 m/s off) to a few m/s
        assert np.all(d["rmse_wind_3d_transient"] > d["rmse_wind_3d_converged"])


def test_json_and_the_default_held_out_seeds(tmp_path):
    import json

    r = CliRunner().invoke(main, ["campaign", "fixedwing-survey", "-n", "1", "--duration",
                                  "40", "--filters", "mekf", "--workers", "1", "--json", "-o",
                                  str(tmp_path)])  # fmt: skip
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["seeds"] == [1000] and d["seed_note"].startswith("seeds 1000-1000: held out")
    assert len(d["records"]) == 1 and d["records"][0]["held_out"] is True
    assert d["summary"]["mekf"]["w"]["rmse"] == pytest.approx(d["records"][0]["rmse_wind"])


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["quad-hover", "--seeds", "a:b"], "--seeds 'a:b': expected A:B"),
        (["quad-hover", "--seeds", "10:5"], "--seeds '10:5': expected A:B"),
        (["quad-hover", "--seeds", "7"], "--seeds '7': expected A:B"),
        (["quad-hover", "--seeds", "0:2", "-n", "3"], "holds 2 seeds but -n is 3"),
        (["fixedwing-survey", "--filters", "mekf,ekf"], "unknown: ekf"),
        (["fixedwing-survey", "--tables", "VI"], "--tables is not an option of fixedwing"),
        (["quad-hover", "--tables", "IX"], "unknown table(s) IX"),
        (["hover"], "unknown campaign scenario 'hover'"),
        (["fixedwing-helix", "--sensor-errors", "nofile.toml"], "no such sensor-error profile"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, fragment):
    r = CliRunner().invoke(main, ["campaign", *args, "-o", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("windcli: error: ") and fragment in lines[0]
    assert not (tmp_path / "o").exists()  # refused before any work


def test_seeds_notes_and_batches():
    assert parse_seeds(None, 3, 50) == [1000, 1001, 1002]
    assert parse_seeds(None, None, 2) == [1000, 1001]
    assert parse_seeds("5:8", None, 50) == [5, 6, 7] == parse_seeds("5:", 3, 50)
    with pytest.raises(WindcliError):
        parse_seeds("-1:3", None, 50)
    with pytest.raises(WindcliError):
        parse_seeds(None, 0, 50)
    assert "held out" in seed_note(range(1000, 1050))
    assert "TUNING set" in seed_note(range(0, 50))
    assert "partly" in seed_note(range(90, 110))
    # at least a batch per worker, consecutive, none over the size, every seed once
    assert seed_batches(range(4), 5, 2) == [[0, 1], [2, 3]]
    b = seed_batches(range(1000, 1023), 5, 2)
    assert [len(x) for x in b] == [5, 5, 5, 5, 3] and sum(b, []) == list(range(1000, 1023))
    assert seed_batches([3], 5, 8) == [[3]]
