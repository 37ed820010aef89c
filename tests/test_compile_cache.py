"""The kernels' compile notice and numba cache folder (windcli.filters, runner.compile_notice)."""

from __future__ import annotations

import importlib.util
import io
import sys

import numba
import numpy as np
import pytest

from windcli.filters import default_cache_dir, runner

TOY = """
from numba import njit

NAME = "toy"


@njit(cache=True)
def kernel(a):
    return a.sum()
"""


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def _load(path, name):
    """Import ``path`` afresh as module ``name`` (a new dispatcher, nothing compiled yet)."""
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """A cached toy kernel module whose numba cache is an empty folder of its own."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    src = tmp_path / "toy_kernel.py"
    src.write_text(TOY)
    yield lambda: _load(src, "toy_kernel")
    sys.modules.pop("toy_kernel", None)


def test_notice_only_when_the_kernel_will_compile(toy):
    mod = toy()
    a = (np.zeros(3),)
    out = _Terminal()
    assert runner.will_compile(runner.dispatcher(mod), a) is True
    assert runner.compile_notice(mod, a, out)
    assert out.getvalue() == "windcli: compiling the toy kernel (once, about 30 s)\n"
    assert mod.kernel(*a) == 0.0
    out = _Terminal()  # compiled in this process: silent
    assert not runner.compile_notice(mod, a, out) and out.getvalue() == ""
    again = toy()  # a new process' view: nothing compiled, the on-disk cache has it
    assert not again.kernel.signatures
    assert runner.will_compile(runner.dispatcher(again), a) is False
    assert not runner.compile_notice(again, a, _Terminal())
    # other argument types: not in the cache, a compile
    assert runner.will_compile(runner.dispatcher(again), (np.zeros(3, np.int64),)) is True


def test_notice_silent_off_a_terminal(toy):
    mod = toy()
    out = io.StringIO()
    assert not runner.compile_notice(mod, (np.zeros(3),), out)
    assert out.getvalue() == ""


def test_will_compile_cannot_tell_without_a_dispatcher():
    assert runner.will_compile(lambda a: a, (np.zeros(3),)) is None


def test_every_kernel_has_a_compile_figure():
    from windcli.filters import FILTERS

    for name, path in FILTERS.items():
        mod = importlib.import_module(path)
        if hasattr(mod, "kernel"):
            disp = runner.dispatcher(mod)
            assert hasattr(disp, "signatures"), name  # a numba dispatcher
            assert disp.__module__ in runner.COMPILE_SECONDS, name


def test_cache_folder_for_an_installed_copy_only(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    installed = tmp_path / "lib" / "python3.11" / "site-packages" / "windcli" / "filters"
    got = default_cache_dir(str(installed / "__init__.py"), env)
    if sys.platform.startswith("linux"):
        assert got == tmp_path / "xdg" / "windcli" / "numba"
    else:
        assert got is not None and got.parts[-2:] == ("windcli", "numba")
    checkout = tmp_path / "src" / "windcli" / "filters" / "__init__.py"
    assert default_cache_dir(str(checkout), env) is None  # numba's __pycache__
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    assert default_cache_dir(str(installed / "__init__.py"), env) is None  # the user's
