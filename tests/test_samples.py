"""The bundled sample logs are what their documented command writes, byte for byte."""

from __future__ import annotations

import importlib.util

from conftest import ROOT

SAMPLES = ROOT / "sample_logs"


def test_make_samples_regenerates_the_committed_files(tmp_path):
    spec = importlib.util.spec_from_file_location("make_samples", SAMPLES / "make_samples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    written = mod.main(tmp_path)
    assert written
    for p in written:
        committed = SAMPLES / p.name
        assert committed.exists(), f"{p.name} is not committed in sample_logs/"
        assert p.read_bytes() == committed.read_bytes(), f"{p.name} differs from the committed one"


def test_sample_sizes_are_small():
    files = [p for p in SAMPLES.iterdir() if p.is_file() and p.suffix not in (".py", ".md")]
    assert all(p.stat().st_size <= 3 << 20 for p in files)
    assert sum(p.stat().st_size for p in files) <= 12 << 20
