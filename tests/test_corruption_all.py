"""The fuzz campaign over every reader (issue 17): benchmarks/fuzz_campaign.py's engine.

Each source (a bundled sample, a file a reader test builds, or a real log of
``../shared/real_logs``, skipped when absent) gets 50 seeded mutations by default and 1000
under ``-m slow``: truncation, flipped bits, random runs and insertions, deleted and
duplicated lines, repeated chunks, and for Paparazzi ``.log`` files attribute values
replaced by huge numbers, NaN, negatives, empty or very long strings, paths and nested
entities. A case passes with a :class:`LogError` or a Flight whose streams have strictly
increasing time and whose metadata is JSON, within 10 s and 1 GB of memory growth; a sample of
the reads is estimated, which may only succeed or raise a :class:`WindcliError`. The other
tests here check that the engine itself notices each kind of failure.
"""

from __future__ import annotations

import gc
import struct
import sys
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import ROOT
from windcli import io
from windcli.errors import LogError, ReaderBug, WindcliError
from windcli.flight import Flight, FlightMeta, Stream

sys.path.insert(0, str(ROOT / "benchmarks"))
import fuzz_campaign as fz  # noqa: E402

NAMES = [s.name for s in fz.SOURCES]
FAST, SLOW = 50, 1000


def _campaign(name: str, n: int, tmp_path) -> list[fz.Outcome]:
    try:
        outs = fz.campaign(name, n, tmp_path / "case")
    except fz.Missing as e:
        pytest.skip(str(e))
    assert len(outs) == n
    failures = [str(o) for o in outs if o.result == "failure"]
    assert not failures, f"{len(failures)} of {n} cases failed:\n" + "\n".join(failures)
    return outs


@pytest.mark.parametrize("name", NAMES)
def test_fuzz(name, tmp_path):
    _campaign(name, FAST, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_fuzz_long(name, tmp_path):
    outs = _campaign(name, SLOW, tmp_path)
    assert any(o.estimate for o in outs) or not any(o.result == "read" for o in outs)


# ------------------------------------------------------------------- the sources themselves
@pytest.mark.parametrize("name", NAMES)
def test_every_source_reads_undamaged(name, tmp_path):
    """A source that does not read undamaged would only ever test the error paths."""
    try:
        tpl = fz.template(name)
    except fz.Missing as e:
        pytest.skip(str(e))
    for rel, data in tpl.files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(data)
    f = io.read(tmp_path / tpl.entry, format=fz.BY_NAME[name].fmt, **tpl.options)
    assert f.streams and fz.check_flight(f) == ""


def test_every_reader_is_fuzzed():
    assert {s.fmt for s in fz.SOURCES} == set(io.READERS)
    assert len(NAMES) == len(set(NAMES))


# ------------------------------------------------------------------------------- mutations
def test_mutations_are_seeded_and_cover_every_kind():
    data = bytes(range(256)) * 40 + b"\n".join(b"line %d" % i for i in range(500))
    a = [fz.mutate(data, fz.case_rng(0, "src", k)) for k in range(300)]
    b = [fz.mutate(data, fz.case_rng(0, "src", k)) for k in range(300)]
    assert a == b  # case k alone gives the same bytes
    assert fz.mutate(data, fz.case_rng(1, "src", 0)) != a[0]  # the campaign seed changes it
    words = ("truncated", "bits flipped", "random bytes over", "inserted at", "deleted")
    for word in (*words, "duplicated", "chunk"):
        assert any(word in what for _, what in a), word
    assert sum(out != data for out, _ in a) > 290  # (a deletion of 1 % may delete nothing)
    for out, what in a:
        if what.startswith("chunk"):  # "chunk I:J xN inserted at K"
            span, times = what.split()[1], int(what.split()[2][1:])
            i, j = map(int, span.split(":"))
            assert len(out) == len(data) + (j - i) * times
            k = int(what.split()[-1])
            assert out[k : k + (j - i)] == data[i:j]
        if what.startswith("truncated at"):
            assert data.startswith(out) and len(out) == int(what.split()[-1])


def test_xml_mutations_replace_attribute_values():
    log = (ROOT / "sample_logs" / "fixedwing_survey.log").read_bytes()
    seen, expanded = set(), 0
    for k in range(400):
        out, what = fz.mutate(log, fz.case_rng(0, "log", k), xml=True)
        if not what.startswith("xml"):
            continue
        seen.update(v for v in fz.XML_VALUES if repr(v[:12]) in what)
        other_bad = ("&undefined;", "&amp;", "\\x01")
        if "'&e5;'" in what and not any(x in what for x in other_bad):
            # the nested entities are declared before the root, so that they expand
            assert out.startswith(b"<!DOCTYPE configuration [")
            values = [v for el in ET.fromstring(out).iter() for v in el.attrib.values()]
            assert "a" * 10**6 in values
            expanded += 1
        if b"&" in out.replace(b"&amp;", b"") or b"\x01" in out:
            continue
        root = ET.fromstring(out)  # still well-formed XML: only values changed
        n_changed = len(what[4:].split(", "))
        assert root.tag == "configuration" and 1 <= n_changed <= 4
        if "time_of_day=" in what:
            value = what.split("time_of_day=")[1].split(", ")[0]
            assert repr(root.get("time_of_day")[:12]) == value.removesuffix("...")
    # every hostile value is drawn: huge, NaN, negative, empty, long, paths, entities
    assert seen >= {"1e308", "nan", "-1", "", "A" * 100_000, "..", "&e5;", "/"}
    assert expanded > 0


# ---------------------------------------------------------- the engine notices each failure
SMALL = "trisonica-capture_iso"  # tests/data: always present, reads in milliseconds


def _fake_reader(monkeypatch, body):
    def read(path, *, progress=None, **options):
        return body(path)

    monkeypatch.setattr(io.reader_module("trisonica"), "read", read)


def _one_case(tmp_path, dog=None, **kw) -> fz.Outcome:
    with dog or fz.Watchdog() as d:
        return fz.run_case(SMALL, 0, tmp_path / "case", d, **kw)


def test_a_clean_error_and_a_good_flight_pass(monkeypatch, tmp_path):
    assert _one_case(tmp_path).result == "read"

    def refuse(path):
        raise LogError(path, "damaged")

    _fake_reader(monkeypatch, refuse)
    o = _one_case(tmp_path)
    assert o.result == "error" and o.problem.endswith(": damaged")


def test_a_reader_bug_fails_the_case(monkeypatch, tmp_path):
    def broken(path):
        return {}["missing"]

    _fake_reader(monkeypatch, broken)
    o = _one_case(tmp_path)
    assert o.result == "failure" and o.problem.startswith("ReaderBug: ") and "KeyError" in o.problem


def test_repeated_time_or_bad_metadata_fails_the_case(monkeypatch, tmp_path):
    def repeated(path):
        return Flight({"imu": Stream("imu", {"t": [0.0, 1.0, 1.0, 2.0]})})

    _fake_reader(monkeypatch, repeated)
    o = _one_case(tmp_path)
    assert o.result == "failure" and "imu: time not strictly increasing" in o.problem

    def unjsonable(path):
        meta = FlightMeta()
        meta.info["x"] = object()
        return Flight({"imu": Stream("imu", {"t": [0.0, 1.0]})}, meta)

    _fake_reader(monkeypatch, unjsonable)
    o = _one_case(tmp_path)
    assert o.result == "failure" and o.problem.startswith("metadata is not JSON")


def test_a_hang_is_stopped_and_fails_the_case(monkeypatch, tmp_path):
    def hang(path):
        while True:
            try:
                time.sleep(0.01)
            except Exception:  # a reader's catch-all must not hide the hang
                pass

    _fake_reader(monkeypatch, hang)
    t0 = time.perf_counter()
    o = _one_case(tmp_path, timeout=0.3)
    assert o.result == "failure" and o.problem == "hang"
    assert 0.3 <= time.perf_counter() - t0 < 3.0 and 0.3 <= o.seconds < 3.0


needs_rss = pytest.mark.skipif(fz._rss() == 0, reason="no /proc/self/statm to read the RSS")


@needs_rss
def test_memory_growth_is_stopped_and_fails_the_case(monkeypatch, tmp_path):
    held = []

    def grow(path):
        for _ in range(64):  # 1 GiB in 16 MiB blocks, touched so that they are resident
            held.append(np.ones(1 << 21))
            time.sleep(0.002)
        return Flight({"imu": Stream("imu", {"t": [0.0, 1.0]})})

    _fake_reader(monkeypatch, grow)
    o = _one_case(tmp_path, dog=fz.Watchdog(memory_limit=128 << 20))
    assert o.result == "failure" and o.problem == "memory"
    assert len(held) < 32  # interrupted well before the reader was done
    assert o.peak_rss > 128 << 20
    held.clear()


@needs_rss
def test_memory_held_by_one_long_call_is_still_counted(monkeypatch, tmp_path):
    """The sampling thread cannot run while a C call holds the GIL; what is resident when
    the read ends still counts."""
    keep = []

    def one_block(path):
        keep.append(np.ones(96 << 20 >> 3))  # one 96 MiB allocation
        return Flight({"imu": Stream("imu", {"t": [0.0, 1.0]})})

    _fake_reader(monkeypatch, one_block)
    # earlier tests' garbage freed now, not by a collection the allocation triggers inside
    # the case (which lowered the RSS growth below the limit in a full run)
    gc.collect()
    o = _one_case(tmp_path, dog=fz.Watchdog(memory_limit=32 << 20))
    assert o.result == "failure" and o.problem.startswith("memory")
    keep.clear()


def test_estimate_may_only_succeed_or_raise_a_windcli_error(monkeypatch, tmp_path):
    import windcli.estimate

    calls = []

    def clean(flight, cal, **kw):
        calls.append((flight, cal))
        raise WindcliError("no filter can run on this flight")

    monkeypatch.setattr(windcli.estimate, "estimate", clean)
    o = _one_case(tmp_path, with_estimate=True)
    assert o.result == "read" and o.estimate == "error: no filter can run on this flight"
    assert calls[0][1] is None  # a TriSonica file is no multirotor: no calibration

    def broken(flight, cal, **kw):
        raise IndexError("index 0 is out of bounds")

    monkeypatch.setattr(windcli.estimate, "estimate", broken)
    o = _one_case(tmp_path, with_estimate=True)
    assert o.result == "failure" and "estimate raised IndexError" in o.problem


def test_multirotor_reads_are_estimated_with_the_sample_calibration(monkeypatch, tmp_path):
    import windcli.estimate

    cals = []
    monkeypatch.setattr(windcli.estimate, "estimate", lambda flight, cal, **kw: cals.append(cal))

    def quad(path):
        f = Flight({"imu": Stream("imu", {"t": [0.0, 1.0]})})
        f.meta.vehicle_type = "multirotor"
        return f

    _fake_reader(monkeypatch, quad)
    o = _one_case(tmp_path, with_estimate=True)
    assert o.estimate == "ok" and cals == [fz.SAMPLE_CALIBRATION]
    assert fz.SAMPLE_CALIBRATION.exists()


def test_estimates_are_sampled_and_capped(monkeypatch, tmp_path):
    import windcli.estimate

    monkeypatch.setattr(windcli.estimate, "estimate", lambda flight, cal, **kw: None)
    outs = fz.campaign(SMALL, 60, tmp_path / "c", estimate_every=5, estimate_cap=4)
    reads = [o for o in outs if o.result == "read"]
    assert len(reads) >= 40
    assert sum(bool(o.estimate) for o in outs) == 4
    first = next(i for i, o in enumerate(reads) if o.estimate)
    assert first == 4  # the fifth read is the first estimated


# -------------------------------------------------------------------- ULog lets a bug show
ULOG_DAMAGED = [
    struct.error("unpack requires a buffer of 8 bytes"),
    ValueError("invalid array size: -3"),
    UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"),
]


@pytest.mark.parametrize("exc", ULOG_DAMAGED, ids=lambda e: type(e).__name__)
def test_ulog_damaged_bytes_are_a_log_error(monkeypatch, tmp_path, exc):
    import pyulog

    from windcli.io import ulog

    def damaged(*args, **kwargs):
        raise exc

    monkeypatch.setattr(pyulog, "ULog", damaged)
    p = tmp_path / "x.ulg"
    p.write_bytes(ulog.MAGIC + bytes(9))  # a whole header: what follows is pyulog's
    with pytest.raises(
        LogError, match=f"x.ulg: is not a readable ULog file \\({type(exc).__name__}"
    ):
        io.read(p)


def test_ulog_unexpected_exceptions_are_reader_bugs(monkeypatch, tmp_path):
    """A bug inside the ULog reader (here: in pyulog's call, then in windcli's conversion)
    is reported as a ReaderBug, not hidden as a damaged file."""
    import pyulog

    from windcli.io import ulog

    p = tmp_path / "x.ulg"
    p.write_bytes(ulog.MAGIC + bytes(9))

    def typo(*args, **kwargs):
        raise AttributeError("'_Reader' object has no attribute 'peek'")

    monkeypatch.setattr(pyulog, "ULog", typo)
    with pytest.raises(ReaderBug, match="could not be read as ulog \\(AttributeError: '_Reader'"):
        io.read(p)
    monkeypatch.undo()

    def bad_build(path, log, truncated, printed):
        raise TypeError("unsupported operand type(s) for *: 'NoneType' and 'float'")

    monkeypatch.setattr(ulog, "_build", bad_build)
    good = tmp_path / "good.ulg"  # a readable ULog: the synthetic one of the fuzz sources
    good.write_bytes(fz.template("ulog-synthetic").files["synthetic.ulg"])
    with pytest.raises(ReaderBug, match="\\(TypeError: unsupported operand"):
        io.read(good)
