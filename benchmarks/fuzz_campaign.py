"""Seeded mutational fuzz campaign over every reader (issue 17): the engine and its script.

    python benchmarks/fuzz_campaign.py [-n 1000] [--seed 0] [--source NAME ...]
                                       [--case K --keep DIR] [--list]

Each *source* is one log (or Paparazzi pair, or bag folder) a reader takes: the bundled
``sample_logs/``, files the reader tests build (``tests/test_io_*.py``: flight-csv exports, ROS
bags and ``rostopic echo`` folders, a Paparazzi CSV export) and the real logs of
``../shared/real_logs`` (skipped when absent). Each *case* takes one file of a source, damages
it with one seeded mutation (:func:`mutate`), reads the result through
:func:`windcli.io.read` and passes only when

* a :class:`LogError` comes back (a clean error), or
* a Flight comes back whose every stream has strictly increasing ``t`` and whose metadata
  is JSON,

and the case took under :data:`TIMEOUT_S` seconds and its resident memory grew by less than
:data:`MEMORY_LIMIT`. A :class:`ReaderBug`, any other exception, a hang or a memory blow-up is
a failure. One read in :data:`ESTIMATE_EVERY` (at most :data:`ESTIMATE_CAP` per source, or
one per 50 cases in a longer campaign) also runs :func:`windcli.estimate.estimate` with its
default filter set (the sample calibration ``calibration/sk8_paper.toml`` for a multirotor,
none otherwise), which may only succeed or raise a :class:`WindcliError`.

Case ``k`` of a source is reproducible alone: its generator is seeded with (seed, the source's
name, k), whatever ran before it. ``--case K --keep DIR`` writes that case's files to DIR.
tests/test_corruption_all.py runs this engine (50 cases a source; ``-m slow``: 1000).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "tests") not in sys.path:  # the reader tests' file builders
    sys.path.insert(0, str(ROOT / "tests"))

from conftest import REAL_LOGS  # noqa: E402
from windcli import io  # noqa: E402
from windcli.errors import LogError, WindcliError  # noqa: E402

TIMEOUT_S = 10.0  #: a read slower than this is a hang
#: an estimate runs several filters over the whole flight, and the first one of a vehicle kind
#: compiles their numba kernels when the cache is cold (minutes): a hang only past this
ESTIMATE_TIMEOUT_S = 900.0
MEMORY_LIMIT = 1 << 30  #: resident memory growth of one case that fails it (bytes)
ESTIMATE_EVERY = 10  #: one read in this many is also estimated
ESTIMATE_CAP = 2  #: at most this many estimates per source, or one per 50 cases if more
SAMPLE_CALIBRATION = ROOT / "calibration" / "sk8_paper.toml"
SAMPLES = ROOT / "sample_logs"
TEST_DATA = ROOT / "tests" / "data"


# ------------------------------------------------------------------------------ sources
@dataclass
class Template:
    """The files of one undamaged source, written afresh in each case's folder.

    ``files`` maps a path relative to the case folder to its bytes; ``entry`` is what
    :func:`windcli.io.read` is given (a file or a folder); each case damages one of
    ``mutable``.
    """

    files: dict[str, bytes]
    entry: str
    mutable: tuple[str, ...]
    options: dict = field(default_factory=dict)


class Missing(Exception):
    """A source whose input is not on this machine (the real logs are optional)."""


@dataclass(frozen=True)
class Source:
    name: str
    fmt: str
    build: Callable[[], Template]


def _real(rel: str) -> Path:
    p = REAL_LOGS / rel
    if not p.exists():
        raise Missing(f"real log {rel} not found under {REAL_LOGS} (set WINDCLI_REAL_LOGS)")
    return p


def _one(path: Path, limit: int = 0, **options) -> Template:
    """A single file, its first ``limit`` bytes (all when 0): a short base keeps cases fast."""
    data, name = path.read_bytes(), path.name
    return Template({name: data[:limit] if limit else data}, name, (name,), options)


def _pair(data: Path, log: Path, data_limit: int, mutate: str) -> Template:
    """A Paparazzi ``.log`` + ``.data`` (its first ``data_limit`` bytes, all when 0); the
    file damaged (``mutate``: "data" or "log") is the one given to the reader."""
    d = data.read_bytes()
    files = {data.name: d[:data_limit] if data_limit else d, log.name: log.read_bytes()}
    entry = data.name if mutate == "data" else log.name
    return Template(files, entry, (entry,))


def _paparazzi_csv() -> Template:
    from test_io_paparazzi_csv import export_csv

    out = Path(tempfile.mkdtemp(prefix="fuzz-pcsv-"))
    try:
        data = out / "survey.data"
        data.write_bytes(
            b"\n".join((SAMPLES / "fixedwing_survey.data").read_bytes().split(b"\n")[:6000])
        )
        fields = {
            "GPS": "mode utm_east utm_north course alt speed climb week itow utm_zone".split(),
            "ATTITUDE": ["phi", "psi", "theta"],
            "AIR_DATA": ["pressure", "diff_p", "temp", "airspeed"],
        }
        export_csv(data, out / "survey.csv", fields, log_date=1496741760.0)
        return _one(out / "survey.csv", 60_000)
    finally:
        shutil.rmtree(out)


def _ulog_synthetic() -> Template:
    import test_io_ulog

    out = Path(tempfile.mkdtemp(prefix="fuzz-ulog-"))
    try:
        return _one(test_io_ulog.synthetic(out / "synthetic.ulg", n=60))
    finally:
        shutil.rmtree(out)


@functools.cache
def _flight_csv_source() -> dict:
    import test_io_flight_csv

    return test_io_flight_csv.source.__wrapped__()


def _flight_csv(kind: str) -> Template:
    import test_io_flight_csv as t

    out = Path(tempfile.mkdtemp(prefix="fuzz-fcsv-"))
    try:
        s = {
            k: (v[:300] if isinstance(v, np.ndarray) else v)
            for k, v in _flight_csv_source().items()
        }
        p = t._airdata(out / "airdata.csv", s) if kind == "airdata" else t._dji(out / "dji.csv", s)
        return _one(p)
    finally:
        shutil.rmtree(out)


@functools.cache
def _ros_messages():
    """The bundled sample hover's 40-41 s as mavros messages (tests/test_io_rosbag.py)."""
    import test_io_rosbag as t

    f = io.read(t.SAMPLE)
    for s in list(f.streams.values()):
        f.add(s.select((s.t >= 40.0) & (s.t < 41.0)))
    msgs, _ = t.sample_messages(f)
    msgs.items = [x for x in msgs.items if x[2] < t._ns(41.0)[()]]
    return msgs


def _folder(path: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(path.parent)): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def _ros(kind: str) -> Template:
    try:
        import test_io_rosbag as t
    except BaseException as e:  # pytest.importorskip's Skipped: rosbags is not installed
        raise Missing(f"the ROS writers need rosbags ({e})") from None
    out = Path(tempfile.mkdtemp(prefix="fuzz-ros-"))
    try:
        msgs = _ros_messages()
        if kind == "ros1":
            return _one(t.write_ros1(out / "flight.bag", msgs))
        if kind == "csv":
            path = t.write_csv(out / "flight_csv", msgs)
        else:
            plugin = t.StoragePlugin.MCAP if kind == "mcap" else t.StoragePlugin.SQLITE3
            path = t.write_ros2(out / f"flight_{kind}", msgs, plugin)
        files = _folder(path)
        return Template(files, path.name, tuple(files))
    finally:
        shutil.rmtree(out)


_PPZ = "paparazzi/"
_LYB = _PPZ + "2009_longyearbyen/09_05_13__14_38_13"
SOURCES: list[Source] = [
    Source("dataflash-quad_hover", "dataflash", lambda: _one(SAMPLES / "quad_hover.bin", 200_000)),
    Source(
        "dataflash-plane_ground",
        "dataflash",
        lambda: _one(_real("ardupilot/plane_3.8.2_ground.BIN")),
    ),
    Source(
        "dataflash-copter_log171",
        "dataflash",
        lambda: _one(_real("ardupilot/copter_3.3_loiter_log171.bin"), 150_000),
    ),
    Source("tlog-quadplane", "tlog", lambda: _one(_real("mavlink/quadplane_sitl.tlog"), 60_000)),
    Source("ulog-auav_x21", "ulog", lambda: _one(_real("px4/quad_auav_x21.ulg"), 150_000)),
    Source("ulog-synthetic", "ulog", _ulog_synthetic),
    Source(
        "paparazzi-survey-data",
        "paparazzi",
        lambda: _pair(
            SAMPLES / "fixedwing_survey.data", SAMPLES / "fixedwing_survey.log", 80_000, "data"
        ),
    ),
    Source(
        "paparazzi-survey-log",
        "paparazzi",
        lambda: _pair(
            SAMPLES / "fixedwing_survey.data", SAMPLES / "fixedwing_survey.log", 60_000, "log"
        ),
    ),
    Source(
        "paparazzi-survey-data-alone",
        "paparazzi",
        lambda: _one(SAMPLES / "fixedwing_survey.data", 60_000),
    ),
    Source(
        "paparazzi-longyearbyen-data",
        "paparazzi",
        lambda: _pair(_real(_LYB + ".data"), _real(_LYB + ".log"), 0, "data"),
    ),
    Source(
        "paparazzi-longyearbyen-log",
        "paparazzi",
        lambda: _pair(_real(_LYB + ".data"), _real(_LYB + ".log"), 0, "log"),
    ),
    Source(
        "paparazzi-muret-log",
        "paparazzi",
        lambda: _pair(
            _real(_PPZ + "2005_muret/test.data"), _real(_PPZ + "2005_muret/test.log"), 60_000, "log"
        ),
    ),
    Source(
        "paparazzi-delft-data-alone",
        "paparazzi",
        lambda: _one(_real(_PPZ + "tudelft_2020/20_06_02__14_19_30.data"), 60_000),
    ),
    Source("paparazzi-csv-survey", "paparazzi-csv", _paparazzi_csv),
    Source(
        "trisonica-quad_hover",
        "trisonica",
        lambda: _one(SAMPLES / "quad_hover_trisonica.txt", 20_000),
    ),
    Source(
        "trisonica-line_samples",
        "trisonica",
        lambda: _one(_real("trisonica/line_samples.txt"), rate=10.0),
    ),
    Source(
        "trisonica-capture_iso", "trisonica", lambda: _one(TEST_DATA / "trisonica_capture_iso.txt")
    ),
    Source(
        "tower-survey_csv", "tower", lambda: _one(SAMPLES / "fixedwing_survey_tower.csv", 30_000)
    ),
    Source(
        "tower-toa5",
        "tower",
        lambda: _one(TEST_DATA / "tower_toa5_csat3.dat", columns=TEST_DATA / "tower_columns.toml"),
    ),
    Source("flight-csv-airdata", "flight-csv", lambda: _flight_csv("airdata")),
    Source("flight-csv-dji", "flight-csv", lambda: _flight_csv("dji")),
    Source("rostopic-csv-mavros", "rostopic-csv", lambda: _ros("csv")),
    Source("rosbag-ros1", "rosbag", lambda: _ros("ros1")),
    Source("rosbag-ros2-sqlite3", "rosbag", lambda: _ros("sqlite3")),
    Source("rosbag-ros2-mcap", "rosbag", lambda: _ros("mcap")),
]
BY_NAME = {s.name: s for s in SOURCES}


@functools.cache
def template(name: str) -> Template:
    """The source's undamaged files, built once per process (:class:`Missing` if absent)."""
    return BY_NAME[name].build()


# ---------------------------------------------------------------------------- mutations
#: attribute values the structure-aware mutation writes into a Paparazzi ``.log``
XML_VALUES = (
    "1e308", "-1e308", "1e12", "9" * 400, "nan", "NaN", "inf", "-inf", "-1", "-2147483649",
    "0", "", " ", "abc", "A" * 100_000, "é" * 2000, "..", "../../etc/passwd", ".", "/",
    "x.data", "&amp;&lt;&gt;", "&e5;", "&undefined;", "\x01", "1,5", "0x1F", "1 2 3",
)  # fmt: skip
#: attributes a mutation prefers (the ones the reader turns into numbers, names, files)
XML_KEYS = (
    "time_of_day", "data_file", "ac_id", "name", "id", "type", "format", "unit",
    "alt_unit_coef", "lat0", "lon0", "alt", "ground_alt", "value", "TIME_OF_DAY", "DATA_FILE",
)  # fmt: skip
#: nested entities declared before the root by the entity mutations: &e0; is 10 a's, each
#: next one 10 of the one before, &e5; a million
ENTITIES = (
    "<!DOCTYPE configuration [\n"
    '<!ENTITY e0 "aaaaaaaaaa">\n'
    + "".join(f'<!ENTITY e{i} "{f"&e{i - 1};" * 10}">\n' for i in range(1, 6))
    + "]>\n"
)
_ATTR = re.compile(rb'([A-Za-z_][\w.-]*)\s*=\s*"([^"<]*)"')


def _xml_mutation(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """Replace 1 to 4 attribute values of a ``.log`` (preferring :data:`XML_KEYS`)."""
    attrs = list(_ATTR.finditer(data[:2_000_000]))
    if not attrs:
        return data, "xml: no attribute"
    keyed = [m for m in attrs if m.group(1).decode() in XML_KEYS]
    picks = []
    for _ in range(int(rng.integers(1, 5))):
        pool = keyed if keyed and rng.random() < 0.6 else attrs
        picks.append(
            (pool[int(rng.integers(len(pool)))], XML_VALUES[int(rng.integers(len(XML_VALUES)))])
        )
    out, done, last = bytearray(), [], 0
    for m, value in sorted(
        {m.start(): (m, v) for m, v in picks}.values(), key=lambda x: x[0].start()
    ):
        out += data[last : m.start(2)] + value.encode("utf-8")
        last = m.end(2)
        done.append(f"{m.group(1).decode()}={value[:12]!r}{'...' if len(value) > 12 else ''}")
    out += data[last:]
    out = bytes(out)
    if any("&e5;" in v for _, v in picks):  # declared before the root, so that it expands
        i = out.index(b"?>") + 2 if out.startswith(b"<?xml") and b"?>" in out else 0
        out = out[:i] + ENTITIES.encode() + out[i:]
    return out, "xml " + ", ".join(done)


def mutate(data: bytes, rng: np.random.Generator, xml: bool = False) -> tuple[bytes, str]:
    """One seeded damage of a file's bytes; its description (kind and where) as well.

    Byte-level damage (every file): truncation, flipped bits, a run of random bytes written
    over the data, random bytes inserted, lines deleted, a line duplicated and another cut,
    a chunk of the file repeated elsewhere. ``xml`` (a Paparazzi ``.log``): half the cases are
    :func:`_xml_mutation` instead.
    """
    n = len(data)
    if n == 0:
        return data, "empty"
    if xml and rng.random() < 0.5:
        return _xml_mutation(data, rng)
    b = bytearray(data)
    kind = int(rng.integers(7))
    if kind == 0:
        i = int(rng.integers(0, n))
        return bytes(b[:i]), f"truncated at {i}"
    if kind == 1:
        where = rng.integers(0, n, int(rng.integers(1, 40)))
        for i in where:
            b[i] ^= 1 << int(rng.integers(8))
        return bytes(b), f"{len(where)} bits flipped from {where.min()}"
    if kind == 2:
        i = int(rng.integers(0, n))
        run = rng.integers(0, 256, int(rng.integers(1, 500)), dtype=np.uint8).tobytes()
        return bytes(b[:i] + run + b[i + len(run) :]), f"{len(run)} random bytes over {i}"
    if kind == 3:
        i = int(rng.integers(0, n))
        ins = rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()
        return bytes(b[:i] + ins + b[i:]), f"{len(ins)} random bytes inserted at {i}"
    if kind == 6:
        size = int(rng.integers(1, max(2, min(n, 20_000))))
        i, j = int(rng.integers(0, n - size + 1)), int(rng.integers(0, n + 1))
        times = int(rng.integers(1, 4))
        out = bytes(b[:j] + b[i : i + size] * times + b[j:])
        return out, f"chunk {i}:{i + size} x{times} inserted at {j}"
    lines = data.split(b"\n")
    if kind == 4:
        keep = rng.random(len(lines)) > rng.choice((0.01, 0.1, 0.5))
        kept = b"\n".join(x for x, k in zip(lines, keep, strict=True) if k)
        return kept, f"{int((~keep).sum())} of {len(lines)} lines deleted"
    i, j = int(rng.integers(0, len(lines))), int(rng.integers(0, len(lines) + 1))
    lines.insert(i, lines[i])
    j = min(j, len(lines) - 1)
    lines[j] = lines[j][: len(lines[j]) // 2]
    return b"\n".join(lines), f"line {i} duplicated, line {j} cut in half"


def case_rng(seed: int, source: str, k: int) -> np.random.Generator:
    """The generator of case ``k`` of ``source``: independent of the cases run before."""
    return np.random.default_rng([seed, zlib.crc32(source.encode()), k])


# ------------------------------------------------------------------------- the watchdog
class Interrupted(BaseException):
    """Raised into a case that ran too long or grew too large. A BaseException, so that a
    reader's ``except Exception`` cannot turn it into a LogError."""


def _rss() -> int:
    """Resident memory of this process, bytes (0 where /proc is not there)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


class Watchdog:
    """A time limit (SIGALRM) and a memory watch (a thread sampling the RSS every 5 ms).

    Over the memory limit the thread interrupts the main thread as the alarm does; either
    way :attr:`fired` records why, even if the reader swallowed the exception.
    """

    def __init__(self, memory_limit: int = MEMORY_LIMIT):
        self.memory_limit = memory_limit
        self.base = self.peak = 0
        self.fired: str | None = None
        self._watching = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self):
        self._old = signal.signal(signal.SIGALRM, self._alarm)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self._old)
        self._stop.set()
        self._thread.join()

    def _alarm(self, signum, frame):
        if not self._watching:  # a late alarm, after the case ended
            return
        if self.fired is None:
            self.fired = "hang"
        raise Interrupted(self.fired)

    def _sample(self):
        import _thread

        while not self._stop.wait(0.005):
            if not self._watching:
                continue
            rss = _rss()
            self.peak = max(self.peak, rss)
            if rss - self.base > self.memory_limit and self.fired is None:
                self.fired = "memory"
                _thread.interrupt_main(signal.SIGALRM)

    def start(self, timeout: float) -> None:
        self.fired = None
        self.base = self.peak = _rss()
        self._watching = True
        signal.setitimer(signal.ITIMER_REAL, timeout)

    def stop(self) -> None:
        self._watching = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        self.peak = max(self.peak, _rss())
        # the thread cannot sample while a C call holds the GIL: what is still held counts
        if self.peak - self.base > self.memory_limit and self.fired is None:
            self.fired = "memory"


# ------------------------------------------------------------------------------- a case
@dataclass
class Outcome:
    source: str
    k: int
    mutation: str
    result: str  #: "read", "error" (a LogError) or "failure"
    problem: str = ""  #: what failed, or the LogError's text
    seconds: float = 0.0
    peak_rss: int = 0  #: the process's resident memory at its highest in the case, bytes
    rss_growth: int = 0  #: how far that is above the memory at the case's start, bytes
    estimate: str = ""  #: "", "ok", "error: ..." (a WindcliError) or "failure: ..."
    estimate_seconds: float = 0.0

    def __str__(self) -> str:
        return f"{self.source} case {self.k} ({self.mutation}): {self.result} {self.problem}"


def check_flight(flight) -> str:
    """What is wrong with a Flight a reader returned ('' when nothing)."""
    for s in flight.streams.values():
        t = np.asarray(s.t, dtype=np.float64)
        if len(t) > 1 and not np.all(np.diff(t) > 0):
            return f"stream {s.name}: time not strictly increasing"
    try:
        json.loads(flight.meta.to_json())
    except (TypeError, ValueError) as e:
        return f"metadata is not JSON ({type(e).__name__}: {e})"
    return ""


def _estimate(flight, dog: Watchdog) -> str:
    from windcli.estimate import estimate

    cal = SAMPLE_CALIBRATION if flight.meta.vehicle_type == "multirotor" else None
    dog.start(ESTIMATE_TIMEOUT_S)
    try:
        estimate(flight, cal)
        return "ok"
    except WindcliError as e:
        return f"error: {e}"
    except Interrupted:
        return f"failure: {dog.fired} in estimate"
    except Exception as e:
        return f"failure: estimate raised {type(e).__name__}: {e}"
    finally:
        dog.stop()


def run_case(
    name: str,
    k: int,
    folder: Path,
    dog: Watchdog,
    seed: int = 0,
    with_estimate: bool = False,
    timeout: float = TIMEOUT_S,
) -> Outcome:
    """Write case ``k`` of source ``name`` into ``folder`` (emptied first), read it, judge
    (``timeout`` in s)."""
    src, tpl = BY_NAME[name], template(name)
    rng = case_rng(seed, name, k)
    target = tpl.mutable[int(rng.integers(len(tpl.mutable)))]
    data, what = mutate(tpl.files[target], rng, xml=target.endswith(".log"))
    what = f"{target}: {what}" if len(tpl.mutable) > 1 else what
    shutil.rmtree(folder, ignore_errors=True)
    for rel, content in tpl.files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data if rel == target else content)
    out = Outcome(name, k, what, "failure")
    t0 = time.perf_counter()
    dog.start(timeout)
    try:
        flight = io.read(folder / tpl.entry, format=src.fmt, **tpl.options)
        dog.stop()
        out.problem = check_flight(flight)
        out.result = "failure" if out.problem else "read"
    except LogError as e:
        out.result, out.problem = "error", str(e)
    except Interrupted:
        out.problem = dog.fired or "interrupted"
    except Exception as e:  # ReaderBug and anything else the dispatcher let through
        out.problem = f"{type(e).__name__}: {e}"
    finally:
        dog.stop()
        out.seconds = time.perf_counter() - t0
        out.peak_rss, out.rss_growth = dog.peak, dog.peak - dog.base
    if dog.fired and out.result != "failure":  # the reader swallowed the interruption
        out.result, out.problem = "failure", f"{dog.fired} (the reader caught the interruption)"
    if out.result == "read" and with_estimate:
        t0 = time.perf_counter()
        out.estimate = _estimate(flight, dog)
        out.estimate_seconds = time.perf_counter() - t0
        if out.estimate.startswith("failure"):
            out.result, out.problem = "failure", out.estimate
    return out


def campaign(
    name: str,
    n: int,
    folder: Path,
    seed: int = 0,
    estimate_every: int = ESTIMATE_EVERY,
    estimate_cap: int | None = None,
    dog: Watchdog | None = None,
) -> list[Outcome]:
    """Cases 0..n-1 of one source; one read in ``estimate_every`` is
    estimated, at most ``estimate_cap`` times (default: :data:`ESTIMATE_CAP` or n / 50).
    :class:`Missing` when the source is absent."""
    template(name)
    if estimate_cap is None:
        estimate_cap = max(ESTIMATE_CAP, n // 50)
    outs: list[Outcome] = []
    reads = estimated = 0
    with contextlib.nullcontext(dog) if dog else Watchdog() as d:
        for k in range(n):
            want = estimated < estimate_cap and reads % estimate_every == estimate_every - 1
            o = run_case(name, k, folder, d, seed, with_estimate=want)
            reads += o.result == "read" or bool(o.estimate)
            estimated += bool(o.estimate)
            outs.append(o)
    shutil.rmtree(folder, ignore_errors=True)
    return outs


# ------------------------------------------------------------------------------ script
COLUMNS = (
    f"{'source or reader':30s} {'cases':>6s} {'LogError':>8s} {'reads':>6s} {'fail':>5s} "
    f"{'est ok/run':>10s} {'max s':>6s} {'est s':>6s} {'RSS MiB':>8s} {'+MiB':>6s} {'seed':>5s}"
)


def summary_row(label: str, outs: list[Outcome], seed: int) -> str:
    """One line of the table: counts, the slowest read and estimate, the memory peaks."""
    res = [o.result for o in outs]
    est = [o for o in outs if o.estimate]
    mib = 1 << 20
    return (
        f"{label:30s} {len(outs):6d} {res.count('error'):8d} {res.count('read'):6d} "
        f"{res.count('failure'):5d} {sum(o.estimate == 'ok' for o in est):5d}/{len(est):<4d} "
        f"{max((o.seconds for o in outs), default=math.nan):6.2f} "
        f"{max((o.estimate_seconds for o in est), default=0.0):6.2f} "
        f"{max((o.peak_rss for o in outs), default=0) / mib:8.0f} "
        f"{max((o.rss_growth for o in outs), default=0) / mib:6.0f} {seed:5d}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=1000, help="cases per source (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    ap.add_argument("--source", action="append", help="only these sources (repeatable)")
    ap.add_argument("--case", type=int, help="run only this case (with --keep: keep its files)")
    ap.add_argument("--keep", type=Path, help="folder to leave the --case files in")
    ap.add_argument("--list", action="store_true", help="list the sources and exit")
    a = ap.parse_args(argv)
    if a.list:
        for s in SOURCES:
            print(f"{s.name:30s} {s.fmt}")
        return 0
    names = a.source or [s.name for s in SOURCES]
    unknown = [x for x in names if x not in BY_NAME]
    if unknown:
        ap.error(f"unknown source(s) {', '.join(unknown)}; see --list")
    if a.case is not None:
        folder = a.keep or Path(tempfile.mkdtemp(prefix="fuzz-case-"))
        with Watchdog() as dog:
            for name in names:
                o = run_case(name, a.case, folder / name, dog, a.seed, with_estimate=True)
                print(f"{o} [{o.seconds:.2f} s; estimate: {o.estimate or '-'}]")
        return 0
    print(COLUMNS)
    failures: list[Outcome] = []
    by_reader: dict[str, list[Outcome]] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp, Watchdog() as dog:
        for name in names:
            try:
                outs = campaign(name, a.n, Path(tmp) / "case", a.seed, dog=dog)
            except Missing as e:
                print(f"{name:30s} skipped: {e}")
                continue
            print(summary_row(name, outs, a.seed), flush=True)
            by_reader.setdefault(BY_NAME[name].fmt, []).extend(outs)
            failures += [o for o in outs if o.result == "failure"]
    print("\nper reader:")
    for fmt, outs in by_reader.items():
        print(summary_row(fmt, outs, a.seed))
    print(f"\n{time.perf_counter() - t0:.0f} s; {len(failures)} failure(s)")
    for o in failures:
        print(f"  {o}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
