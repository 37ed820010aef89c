"""Hostile input to the outputs (issue 17): dates, bounded metadata, concurrent and forced
writes, symlinked and unwritable outputs, crafted flight folders, the pyarrow pin."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pyarrow
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ item 14: the pyarrow pin
def test_pyarrow_pin_excludes_cve_2023_47248():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (req,) = [Requirement(d) for d in deps if Requirement(d).name == "pyarrow"]
    # 14.0.0 deserialises arbitrary Python objects from Parquet metadata; 14.0.1 fixed it
    assert not req.specifier.contains("14.0.0")
    assert req.specifier.contains("14.0.1")
    assert req.specifier.contains(pyarrow.__version__)
    assert Version(pyarrow.__version__) >= Version("14.0.1")
