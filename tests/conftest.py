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
