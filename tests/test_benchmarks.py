"""The benchmark scripts still run (on a small log), so their figures stay reproducible."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT


def test_ingest_benchmark_runs_on_a_small_log(tmp_path):
    from windcli.io import dataflash

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import ingest_bin
    finally:
        sys.path.pop(0)
    log = ingest_bin.build_log(tmp_path / "small.bin", 2.0, seed=3)
    assert dataflash.detect(log, log.read_bytes()[:4096]) == 100
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "ingest_bin.py"), "--file", str(log),
         "--pymavlink-mb", "0.5"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "x faster than pymavlink" in r.stdout and "windcli ingest" in r.stdout


def test_filters_benchmark_runs_briefly():
    """The multirotor part by default (its kernels compile here on a cold machine: the
    fixed-wing ones compile in their own tests); the whole script with -m slow."""
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "filters.py"), "--hours", "0.01",
         "--baseline-seconds", "2", "--multirotor-only"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "x real time" in r.stdout and "numba kernel is" in r.stdout


@pytest.mark.slow
def test_filters_benchmark_runs_whole():
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "filters.py"), "--hours", "0.01",
         "--baseline-seconds", "2"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "fw-iekf" in r.stdout and "mekf" in r.stdout and "numba kernel is" in r.stdout
