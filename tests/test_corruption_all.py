"""One corruption campaign over every reader, on real logs and the bundled samples.

Each reader's own test file has a campaign tuned to its format; this one applies the same
damage to all of them through the dispatcher: truncation, flipped bytes, random runs,
deleted and duplicated lines. Only a Flight (with strictly increasing time in every stream)
or a :class:`LogError` may come back: a :class:`ReaderBug` (an exception the reader did not
foresee) fails the test. ``-m slow`` runs ten times as many cases.
"""

from __future__ import annotations

import json
import zlib

import numpy as np
import pytest

from conftest import REAL_LOGS, ROOT
from windcli import io
from windcli.errors import LogError

SOURCES = [
    ("dataflash", ROOT / "sample_logs" / "quad_hover.bin", 200_000),
    ("dataflash", REAL_LOGS / "ardupilot" / "plane_3.8.2_ground.BIN", 65_536),
    ("tlog", REAL_LOGS / "mavlink" / "quadplane_sitl.tlog", 120_000),
    ("ulog", REAL_LOGS / "px4" / "quad_auav_x21.ulg", 150_000),
    ("paparazzi", REAL_LOGS / "paparazzi" / "2009_longyearbyen" / "09_05_13__14_38_13.data", 0),
    ("paparazzi", REAL_LOGS / "paparazzi" / "tudelft_2020" / "20_06_02__14_19_30.data", 60_000),
    ("trisonica", ROOT / "sample_logs" / "quad_hover_trisonica.txt", 20_000),
    ("trisonica", REAL_LOGS / "trisonica" / "line_samples.txt", 0),
]


def corrupt(data: bytes, rng: np.random.Generator) -> bytes:
    """One seeded damage of the bytes of a log."""
    b = bytearray(data)
    kind = rng.integers(6)
    n = len(b)
    if kind == 0:  # truncation anywhere
        return bytes(b[: rng.integers(0, n)])
    if kind == 1:  # flipped bytes
        for i in rng.integers(0, n, rng.integers(1, 40)):
            b[i] ^= 1 << int(rng.integers(8))
        return bytes(b)
    if kind == 2:  # a run of random bytes written over the data
        i = int(rng.integers(0, n))
        run = rng.integers(0, 256, int(rng.integers(1, 500)), dtype=np.uint8).tobytes()
        return bytes(b[:i] + run + b[i + len(run) :])
    if kind == 3:  # random bytes inserted
        i = int(rng.integers(0, n))
        return bytes(b[:i] + rng.integers(0, 256, 64, dtype=np.uint8).tobytes() + b[i:])
    lines = bytes(b).split(b"\n")
    if kind == 4:  # lines (or newline-separated chunks) deleted
        keep = rng.random(len(lines)) > 0.1
        return b"\n".join(x for x, k in zip(lines, keep, strict=True) if k)
    i = int(rng.integers(0, len(lines)))  # a line duplicated and one cut in half
    lines.insert(i, lines[i])
    j = int(rng.integers(0, len(lines)))
    lines[j] = lines[j][: len(lines[j]) // 2]
    return b"\n".join(lines)


def check(path, fmt):
    try:
        f = io.read(path, format=fmt)
    except LogError:
        return
    for s in f.streams.values():
        assert np.all(np.diff(s.t) > 0), f"{s.name}: time not strictly increasing"
    json.loads(f.meta.to_json())


def campaign(fmt, src, limit, n_cases, tmp_path):
    if not src.exists():
        pytest.skip(f"{src} not found")
    data = src.read_bytes()
    data = data[:limit] if limit else data
    suffix = src.suffix
    rng = np.random.default_rng(zlib.crc32(f"{fmt}/{src.name}".encode()))
    for k in range(n_cases):
        p = tmp_path / f"case{k}{suffix}"
        p.write_bytes(corrupt(data, rng))
        check(p, fmt)
        p.unlink()


@pytest.mark.parametrize("fmt,src,limit", SOURCES, ids=[f"{f}-{s.name}" for f, s, _ in SOURCES])
def test_corruption(fmt, src, limit, tmp_path):
    campaign(fmt, src, limit, 30, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("fmt,src,limit", SOURCES, ids=[f"{f}-{s.name}" for f, s, _ in SOURCES])
def test_corruption_long(fmt, src, limit, tmp_path):
    campaign(fmt, src, limit, 300, tmp_path)
