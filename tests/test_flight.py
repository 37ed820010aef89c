"""The Flight data model: Parquet round trip, readability by the usual tools, atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from windcli.atomic import OutputError, OutputExists
from windcli.flight import Flight, FlightMeta, Stream, clean_time, default_unit, is_flight_folder


def make_flight(seed: int = 0) -> Flight:
    rng = np.random.default_rng(seed)
    n = 500
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    imu = Stream(
        "imu",
        {
            "t": t,
            **{f"gyro_{a}": rng.normal(size=n) for a in "xyz"},
            "accel_z": -9.8 + rng.normal(size=n),
        },
        attrs={"instance": 0, "primary": True, "source": "IMU"},
    )
    gps = Stream(
        "gps",
        {
            "t": t[::40],
            "lat": 43.46 + rng.normal(size=len(t[::40])) * 1e-5,
            "lon": np.full(len(t[::40]), 1.27),
            "vel_n": np.full(len(t[::40]), np.nan),  # NaN must survive the trip
            "fix": np.full(len(t[::40]), 3, dtype=np.int8),
            "odd": np.arange(len(t[::40]), dtype=np.uint16),
        },
        units={"odd": "count"},
    )
    meta = FlightMeta(
        source_path="/x/y.bin",
        source_sha256="ab" * 32,
        format="dataflash",
        vehicle_type="multirotor",
        parameters={"MOT_PWM_MIN": 1000.0, "NAME": "x"},
        utc_epoch=1.6e9 + 0.25,
        origin={"lat": 43.46, "lon": 1.27, "alt": 150.0},
        warnings=["something salvaged"],
        skipped_records=3,
        info={"firmware": "ArduCopter V4.5.1"},
    )
    return Flight({"imu": imu, "gps": gps}, meta)


def test_round_trip_is_identical(tmp_path):
    f = make_flight()
    out = f.write(tmp_path / "flight")
    g = Flight.read(out)
    assert f.equals(g)
    assert g["gps"]["fix"].dtype == np.int8
    assert np.isnan(g["gps"]["vel_n"]).all()
    assert g.meta.utc_epoch == f.meta.utc_epoch
    assert list(g.streams) == ["imu", "gps"]


def test_equals_detects_a_change(tmp_path):
    f = make_flight()
    g = Flight.read(f.write(tmp_path / "flight"))
    g["imu"]["gyro_x"][3] += 1e-12
    assert not f.equals(g)
    h = Flight.read(tmp_path / "flight")
    h.meta.parameters["MOT_PWM_MIN"] = 1100.0
    assert not f.equals(h)


def test_units_in_schema_and_readable_by_pandas_and_pyarrow(tmp_path):
    out = make_flight().write(tmp_path / "flight")
    schema = pq.read_schema(out / "imu.parquet")
    assert schema.field("gyro_x").metadata[b"unit"] == b"rad/s"
    assert schema.field("t").metadata[b"unit"] == b"s"
    meta = json.loads(schema.metadata[b"windcli.flight"])
    assert meta["format"] == "dataflash" and meta["schema_version"] == 1
    df = pd.read_parquet(out / "imu.parquet")
    assert list(df.columns) == ["t", "gyro_x", "gyro_y", "gyro_z", "accel_z"]
    assert len(df) == 500
    gps = pq.read_table(out / "gps.parquet")
    assert gps.schema.field("odd").metadata[b"unit"] == b"count"


def test_readable_by_polars_and_duckdb(tmp_path):
    out = make_flight().write(tmp_path / "flight")
    pl = pytest.importorskip("polars", reason="polars not installed (optional)")
    # the float columns are byte-stream-split encoded (Flight.write): the values, not only
    # the row counts, must come back in both
    f = make_flight()
    df = pl.read_parquet(out / "imu.parquet")
    assert df.height == 500
    np.testing.assert_array_equal(df["gyro_x"].to_numpy(), f["imu"]["gyro_x"])
    duckdb = pytest.importorskip("duckdb", reason="duckdb not installed (optional)")
    n = duckdb.sql(f"select count(*) from '{out / 'gps.parquet'}'").fetchall()[0][0]
    assert n == len(f["gps"])
    got = duckdb.sql(f"select gyro_x from '{out / 'imu.parquet'}'").fetchnumpy()["gyro_x"]
    np.testing.assert_array_equal(got, f["imu"]["gyro_x"])


def test_write_refuses_existing_folder_without_force(tmp_path):
    f = make_flight()
    f.write(tmp_path / "flight")
    with pytest.raises(OutputExists, match="exists; use --force"):
        f.write(tmp_path / "flight")
    g = make_flight(seed=1)
    g.write(tmp_path / "flight", force=True)
    assert Flight.read(tmp_path / "flight").equals(g)
    # nothing but the flight folder is left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight"]


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    import pyarrow.parquet

    f = make_flight()
    calls = {"n": 0}
    real = pyarrow.parquet.write_table

    def boom(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("disk full")
        return real(*a, **k)

    monkeypatch.setattr(pyarrow.parquet, "write_table", boom)
    with pytest.raises(OutputError, match="flight: cannot be written: disk full"):
        f.write(tmp_path / "flight")
    assert list(tmp_path.iterdir()) == []
    assert not is_flight_folder(tmp_path / "flight")


def test_stream_validation():
    with pytest.raises(ValueError, match="no 't'"):
        Stream("x", {"a": [1, 2]})
    with pytest.raises(ValueError, match="shape"):
        Stream("x", {"t": [0.0, 1.0], "a": [1.0]})
    s = Stream("motors", {"t": [0.0, 0.5, 1.0], "pwm_1": [1000, 1500, 2000], "cmd_1": [0, 0.5, 1]})
    assert s.units == {"t": "s", "pwm_1": "us", "cmd_1": "1"}
    assert s.rate() == pytest.approx(2.0)
    assert default_unit("nonsense") == ""


def test_add_columns_cleans_time_and_warns():
    f = Flight()
    n = f.add_columns("baro", {"t": [0.0, 1.0, 1.0, 2.0], "alt": [1, 2, 3, 4]}, why="test")
    assert n == 1 and f["baro"]["alt"].tolist() == [1, 2, 4]
    assert f.meta.warnings == [
        "dropped rows whose time was missing, repeated, out of order or a jump (test): baro 1"
    ]
    assert f.add_columns("gps", {"t": [np.nan, 1.0, 0.5]}) == 2 and len(f["gps"]) == 1
    assert f.meta.warnings == [
        "dropped rows whose time was missing, repeated, out of order or a jump: baro 1, gps 2"
    ]
    assert f.meta.info["time_dropped"] == {"baro": 1, "gps": 2}


def test_empty_stream_is_absent():
    f = Flight()
    f.add(Stream("mag", {"t": np.array([])}))
    assert "mag" not in f
    with pytest.raises(KeyError, match="no stream 'mag'"):
        f["mag"]


def test_clean_time_drops_nan_repeats_and_backward_jumps():
    t = np.array([0.0, 0.1, np.nan, 0.2, 0.2, 0.15, 0.3, 5.0, 0.4, 0.5, 0.35, 5.1])
    cols, dropped = clean_time({"t": t, "v": np.arange(len(t))})
    # 5.0 is an isolated jump ahead (dropped, not the rows after it); 0.2 repeats; 0.15 and
    # 0.35 go back
    assert cols["t"].tolist() == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 5.1]
    assert cols["v"].tolist() == [0, 1, 3, 6, 8, 9, 11]
    assert dropped == 5
    same, zero = clean_time({"t": np.array([0.0, 1.0])})
    assert zero == 0 and same["t"].tolist() == [0.0, 1.0]


def test_written_folder_and_files_are_not_private(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        out = make_flight().write(tmp_path / "flight")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert stat.S_IMODE((out / "imu.parquet").stat().st_mode) == 0o644


def test_info_reads_a_truth_parquet_and_refuses_a_folder_of_logs(tmp_path):
    """Issue 18: info on a truth Parquet said 'unknown format; name it with --format' (no
    such choice), and info sample_logs merged its four truth files into one flight."""
    from click.testing import CliRunner

    from windcli.cli import main

    samples = Path(__file__).resolve().parents[1] / "sample_logs"
    r = CliRunner().invoke(main, ["info", str(samples / "quad_hover_truth.parquet")])
    assert r.exit_code == 0 and "simulated-truth" in r.output, r.output
    assert "1200" in r.output  # its rows
    r = CliRunner().invoke(main, ["info", str(samples)])
    assert r.exit_code == 2 and "not one flight" in r.output
    r = CliRunner().invoke(main, ["ingest", str(samples / "quad_hover_truth.parquet"), "-o",
                                  str(tmp_path)])  # fmt: skip
    assert r.exit_code == 2 and "nothing to ingest" in r.output
