"""Format detection by content, over every real log, and the dispatcher's option handling."""

from __future__ import annotations

import shutil

import pytest

from conftest import real_log
from windcli import io
from windcli.errors import LogError

REAL = {
    "ardupilot/plane_3.8.2_ground.BIN": "dataflash",
    "mavlink/quadplane_sitl.tlog": "tlog",
    "px4/quad_auav_x21.ulg": "ulog",
    "paparazzi/2005_muret/test.log": "paparazzi",
    "paparazzi/2005_muret/test.data": "paparazzi",
    "paparazzi/2009_longyearbyen/09_05_13__14_38_13.log": "paparazzi",
    "paparazzi/tudelft_2020/20_06_02__14_19_30.data": "paparazzi",
    "trisonica/line_samples.txt": "trisonica",
}


@pytest.mark.parametrize("relpath,fmt", sorted(REAL.items()))
def test_detects_real_logs(relpath, fmt):
    assert io.detect(real_log(relpath)) == fmt


@pytest.mark.parametrize("relpath,fmt", sorted(REAL.items()))
def test_detection_ignores_the_extension(relpath, fmt, tmp_path):
    src = real_log(relpath)
    if fmt == "paparazzi":
        pytest.skip("a Paparazzi pair is found by its shared stem")
    renamed = tmp_path / "renamed.txt"
    shutil.copy(src, renamed)
    assert io.detect(renamed) == fmt


@pytest.mark.parametrize("fmt", list(io.READERS))
def test_every_reader_declares_the_contract(fmt):
    mod = io.reader_module(fmt)
    assert mod.NAME == fmt
    assert isinstance(mod.DESCRIPTION, str) and mod.DESCRIPTION
    assert callable(mod.detect) and callable(mod.read)


def test_unknown_format_name():
    with pytest.raises(LogError, match="unknown format"):
        io.reader_module("nonsense")


def test_options_that_do_not_apply_are_ignored_with_a_warning():
    log = real_log("ardupilot/plane_3.8.2_ground.BIN")
    f = io.read(log, aircraft=4, height=None)
    assert any("'aircraft'" in w for w in f.meta.warnings)
    assert not any("'height'" in w for w in f.meta.warnings)  # None means "not given"
