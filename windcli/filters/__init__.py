"""Wind estimators (DESIGN.md, section Filters) and the shared runner.

:data:`FILTERS` maps a filter name to its module; every module follows the contract of
:mod:`windcli.filters.runner` (NAME, DESCRIPTION, NEEDS, MEASUREMENTS, Config, prepare,
kernel, or estimate for loop-free filters). Run one with :func:`windcli.filters.runner.run`.

The kernels compile on first use (numba, ``cache=True``: once per machine, 15-40 s each
for mekf and the UKFs, 7-18 s for the others). An installed copy (in ``site-packages``) keeps the
compiled code in a user cache folder, ``$XDG_CACHE_HOME/windcli/numba`` (``~/.cache/...``;
``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows), which a reinstall of the same
version leaves valid (numba 0.68 stamps a source by its content; older releases by its
modification time, so there a reinstall compiles once more); a checkout keeps it next to
the sources (``__pycache__``, numba's default). ``NUMBA_CACHE_DIR`` overrides both.
"""

import os
import sys
from pathlib import Path


def _user_cache_dir(environ) -> Path:
    """windcli's numba cache folder under the platform's user cache folder."""
    if sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif os.name == "nt":
        base = Path(environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    else:
        base = Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "windcli" / "numba"


def default_cache_dir(package_file: str, environ) -> Path | None:
    """The folder numba should cache windcli's kernels in, or None for numba's own choice:
    none when ``NUMBA_CACHE_DIR`` is set or ``package_file`` is not in an installed copy."""
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    parts = Path(package_file).resolve().parts
    if "site-packages" not in parts and "dist-packages" not in parts:
        return None  # a checkout: __pycache__ beside the sources
    return _user_cache_dir(environ)


def _default_cache_dir() -> None:
    """Point numba at :func:`default_cache_dir`, before any kernel module is imported (numba
    picks a function's cache folder when it decorates it)."""
    folder = default_cache_dir(__file__, os.environ)
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # unwritable: numba's own fallbacks
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:  # imported already: its config read the environment then
        sys.modules["numba"].config.CACHE_DIR = str(folder)


_default_cache_dir()

FILTERS: dict[str, str] = {
    "iekf": "windcli.filters.iekf",
    "ekf": "windcli.filters.ekf",
    "tekf": "windcli.filters.tekf",
    "static": "windcli.filters.static",
    "mekf": "windcli.filters.mekf",
    "v-ukf": "windcli.filters.v_ukf",
    "va-ukf": "windcli.filters.va_ukf",
    "fw-iekf": "windcli.filters.fw_iekf",
    "fw-ekf": "windcli.filters.fw_ekf",
    "fw-ekf-euler": "windcli.filters.fw_ekf_euler",
    "triangle": "windcli.filters.triangle",
}

__all__ = ["FILTERS"]
