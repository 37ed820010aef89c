"""The bundled sample logs are what their documented command writes."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from windcli import io
from windcli.sim.samples import make_samples
from windcli.sim.writers.truth import read_truth

SAMPLES = ROOT / "sample_logs"


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    return out, make_samples(out)


def _same_values(a, b):
    assert list(a.streams) == list(b.streams)
    for name, s in a.streams.items():
        for col, v in s.columns.items():
            w = b[name][col]
            if v.dtype.kind in "fc":
                np.testing.assert_allclose(v, w, rtol=1e-9, atol=1e-12, err_msg=f"{name}.{col}")
            else:
                assert np.array_equal(v, w), f"{name}.{col}"


def test_the_command_regenerates_the_committed_samples(regenerated):
    out, written = regenerated
    assert len(written) == 16
    for p in written:
        committed = SAMPLES / p.name
        assert committed.exists(), f"{p.name} is not committed in sample_logs/"
        if p.read_bytes() == committed.read_bytes():
            continue
        # not byte for byte (another numpy/pyarrow build): the decoded values must agree
        if p.suffix == ".parquet":
            a, b = read_truth(p), read_truth(committed)
            for col in a.columns:
                np.testing.assert_allclose(a[col], b[col], rtol=1e-9, atol=1e-12)
        elif p.name.endswith("README.txt"):
            assert p.read_text() == committed.read_text()
        elif p.suffix != ".log":
            _same_values(io.read(p), io.read(committed))


def test_every_sample_reads(regenerated):
    for p in sorted(SAMPLES.iterdir()):
        if p.suffix in (".bin", ".txt", ".csv", ".data") and "README" not in p.name:
            f = io.read(p)
            assert f.streams, p.name


def test_sample_sizes_are_small():
    files = [p for p in SAMPLES.iterdir() if p.is_file()]
    assert all(p.stat().st_size <= 3_000_000 for p in files), [
        (p.name, p.stat().st_size) for p in files if p.stat().st_size > 3_000_000
    ]
    assert sum(p.stat().st_size for p in files) <= 12_000_000
