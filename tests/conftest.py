"""Shared fixtures: the real logs of ../shared/real_logs (skipped with a reason when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REAL_LOGS = Path(os.environ.get("WINDCLI_REAL_LOGS", ROOT.parent / "shared" / "real_logs"))


def real_log(relpath: str) -> Path:
    """Path of a real log, or skip the test saying where it was looked for."""
    p = REAL_LOGS / relpath
    if not p.exists():
        pytest.skip(f"real log {relpath} not found under {REAL_LOGS} (set WINDCLI_REAL_LOGS)")
    return p


@pytest.fixture
def real_logs_dir() -> Path:
    if not REAL_LOGS.is_dir():
        pytest.skip(f"real logs folder {REAL_LOGS} not found (set WINDCLI_REAL_LOGS)")
    return REAL_LOGS


# ----------------------------------------------------------------------------- kernels
#: the filters whose numba kernels a cold run compiles, in two groups of about the same first-
#: compile time on the 2-core machine (one group alone: 44 s for v-ukf, iekf/ekf, tekf; 78 s
#: for va-ukf, mekf, fw-iekf/fw-ekf, fw-ekf-euler, so mekf moved to the first)
KERNEL_GROUPS = (("v-ukf", "iekf", "tekf", "mekf"), ("va-ukf", "fw-iekf", "fw-ekf-euler"))
#: a session with at least this many tests compiles the kernels first, on every core
PRECOMPILE_ITEMS = 300


def _compile_group(filters) -> float:
    """Run ``filters`` once on the sample logs (the quad's after a calibration, as the demo
    does), which compiles their kernels into numba's on-disk cache (loads them when there);
    the seconds it took."""
    import time

    from windcli.calibrate import calibrate
    from windcli.demo import MASS, TRISONICA_CLOCK_AHEAD, _survey_configs, fixedwing_filters
    from windcli.estimate import estimate

    t = time.perf_counter()
    S = ROOT / "sample_logs"
    fw = [f for f in filters if f in fixedwing_filters()]
    quad = [f for f in filters if f not in fw]
    if quad:
        cal = calibrate(S / "quad_calibration.bin", S / "quad_calibration_trisonica.txt", MASS,
                        clock_offset=TRISONICA_CLOCK_AHEAD)  # fmt: skip
        for f in quad:
            estimate(S / "quad_hover.bin", cal, filters=[f])
    for f in fw:
        estimate(S / "fixedwing_survey.data", None, filters=[f], configs=_survey_configs([f]))
    return time.perf_counter() - t


def pytest_collection_finish(session):
    """On a cold machine a third of a full run is numba compiling the filter kernels, one after
    the other as tests first call them. A session of :data:`PRECOMPILE_ITEMS` tests or more
    compiles them first, :data:`KERNEL_GROUPS` in parallel processes (about 70 s on 2 cores
    instead of 135 s serially; the full cold run went from 362 to 314 s); the tests then load
    them from the cache. Warm, this costs about 4 s. ``WINDCLI_PRECOMPILE=0`` turns it off,
    ``1`` forces it for a smaller selection."""
    want = os.environ.get("WINDCLI_PRECOMPILE")
    if want == "0" or (want != "1" and len(session.items) < PRECOMPILE_ITEMS):
        return
    if hasattr(session.config, "workerinput"):  # a pytest-xdist worker: the controller did it
        return
    import time
    from concurrent.futures import ProcessPoolExecutor

    t = time.perf_counter()
    workers = min(len(KERNEL_GROUPS), os.cpu_count() or 1)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    try:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            each = list(pool.map(_compile_group, KERNEL_GROUPS))
    except Exception as e:  # the tests that run these filters will fail and say why
        if reporter is not None:
            reporter.write_line(f"compiling the filter kernels first failed: {e!r}")
        return
    if reporter is not None:
        reporter.write_line(
            f"filter kernels compiled or loaded in {time.perf_counter() - t:.1f} s "
            f"({workers} processes: {', '.join(f'{s:.1f}' for s in each)} s; "
            "WINDCLI_PRECOMPILE=0 skips this)"
        )
