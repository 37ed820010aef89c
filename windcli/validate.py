"""One validation layer for settings: filter configs, health settings and calibration TOML values.

A bad setting is one line naming where it came from, the key, the value and the expected
form, e.g. ``my.toml: [iekf] q_wind = "abc": expected a finite number >= 0``, raised as a
:class:`SettingsError` (a :class:`~windcli.errors.WindcliError`: exit code 2), before any
filter runs, instead of an ``IndexError`` deep in a filter or a wind of 1840 m/s.

**Config dataclasses** (a filter's ``Config``, :class:`windcli.filters.health.Settings`):
the schema is derived from each field's type annotation and default, so a filter does not
keep a list of its own:

=================================  ==========================================================
annotation                          accepted
=================================  ==========================================================
``float``                           a finite number (an int becomes a float; a bool is not a
                                    number); NaN and infinities are refused
``int``                             an integer (not a bool)
``bool``                            true or false (not 0 / 1)
``str``                             any string (the filter checks its choices, e.g. ``model``)
``tuple[float, float, float]``      exactly 3 finite numbers (a list in TOML)
``tuple[float, ...]``               finite numbers, as many as the default has when the
                                    default is a tuple (``A``: 9), else one or more
``tuple[str, ...]``                 a list of strings (any number, none included)
``X | Y``                           either; ``None`` only from Python (TOML has no null); a
                                    ``str`` beside a number is the word ``"auto"`` (resolved
                                    from the log by the filter), the one string the filters
                                    take there
=================================  ==========================================================

The **sign and range** of a number (and of each element of a number tuple) come from its
name, by the first matching pattern of :data:`RANGES` (the conventions every filter's
settings follow: ``*_std`` a measurement noise > 0, ``q_*`` / ``sigma_*`` a process noise
>= 0, ``tau_*`` a time constant > 0 ...). A name no pattern matches may take any finite
value (offsets, initial states, ``A``). A Config whose field breaks a convention declares
``RANGES = {"field": Range(...)}`` as a class attribute, which comes first.

**Calibration TOML** (:func:`calibration`, from :func:`windcli.calibrate.read_toml`): the
``[vehicle]``, ``[thrust]``, ``[drag]`` and ``[tilt_map]`` tables, whose fields are not a
dataclass: mass in (0, 1000) kg; eq. 34's five coefficients finite, its normalisation's
standard deviations > 0; ``D1`` / ``D2`` three values (the diagonal) or a 3 x 3 matrix, finite,
per axis a drag that opposes the air-relative velocity from :data:`DRAG_OPPOSES_FROM` up
(``D2 >= 0`` and ``D1 + D2 V >= 0``: a negative one turns the wind round; a slightly
negative D1 beside D2, as ``calibrate --drag both`` fits, is fine) and, on body x and y,
D1 + D2 > 0 (without drag the horizontal wind is not observable: the filters run away to
hundreds of m/s); ``d0`` three finite values. A tilt map alone (no ``[thrust]``, no
``[drag]``: ``windcli calibrate --tilt-only``) needs ``[tilt_map]`` and no mass. Each Config
field's accepted form in words is :func:`schema` (``Setting.expected``), which
``windcli estimate --list-settings`` prints.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import numbers
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from windcli.errors import WindcliError


class SettingsError(WindcliError, ValueError):
    """A setting with the wrong type, shape, sign or range (one line, exit code 2)."""


@dataclass(frozen=True)
class Range:
    """The interval a number must lie in; ``None`` bounds are unbounded.

    Attributes
    ----------
    lo, hi : float or None
        The bounds.
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        if self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi):
            return False
        return True

    def __str__(self) -> str:
        if self.hi is None:
            return "" if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
        if self.lo is None:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return (
            f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
            f"{')' if self.hi_open else ']'}"
        )


ANY = Range()
POSITIVE = Range(0.0, lo_open=True)
NON_NEGATIVE = Range(0.0)
AT_LEAST_ONE = Range(1.0)
PROBABILITY = Range(0.0, 1.0, hi_open=True)  # a false-alarm or rejection fraction, < 1
MASS = Range(0.0, 1000.0, lo_open=True, hi_open=True)  # kg: a small UAV, not a wrong unit

#: (name pattern, range), first match wins (fnmatch patterns on the field name)
RANGES: tuple[tuple[str, Range], ...] = (
    ("gate_probability", PROBABILITY),  # 0: no gate
    ("max_rejected", PROBABILITY),
    ("mass", MASS),
    ("Ixx", POSITIVE),  # moments of inertia (the product Ixz may have either sign)
    ("Iyy", POSITIVE),
    ("Izz", POSITIVE),
    ("*_scale_std", NON_NEGATIVE),  # a scale's prior std: 0 = not considered
    ("*_std", POSITIVE),  # a noise std of 0 makes an innovation covariance singular
    ("*_std_*", POSITIVE),
    ("std", POSITIVE),
    ("q_*", NON_NEGATIVE),  # process noise densities: 0 = a constant state
    ("sigma_*", NON_NEGATIVE),
    ("airspeed_filter_tau", NON_NEGATIVE),  # 0: no low-pass
    ("tau_*", POSITIVE),  # time constants of Gauss-Markov processes
    ("*_tau", POSITIVE),
    ("max_*", POSITIVE),  # step lengths, health limits
    ("min_*", AT_LEAST_ONE),  # counts of updates / degrees of freedom
    ("accel_every", AT_LEAST_ONE),
    ("*_window", POSITIVE),  # init_window, m_a_window
    ("window", NON_NEGATIVE),  # triangle: 0 = no smoothing (health: > 0, its RANGES)
    ("pitot_scale", POSITIVE),
    ("airspeed_scale0", POSITIVE),
    ("ukf_alpha", POSITIVE),
    ("nis_cap", POSITIVE),
    ("gate_start", NON_NEGATIVE),
    ("gate_recover", NON_NEGATIVE),
    ("extra_states_start", NON_NEGATIVE),
    ("ukf_hold", NON_NEGATIVE),
    ("airspeed_min", NON_NEGATIVE),
    ("m_a_polyorder", NON_NEGATIVE),
    ("merge_gap", NON_NEGATIVE),
)


def range_of(name: str, cls: type | None = None) -> Range:
    """The range of a numeric setting: the class's own ``RANGES`` entry, else the first
    pattern of :data:`RANGES` matching ``name``, else any finite value."""
    own = getattr(cls, "RANGES", None) if cls is not None else None
    if isinstance(own, Mapping) and name in own:
        return own[name]
    for pattern, rng in RANGES:
        if fnmatch.fnmatchcase(name, pattern):
            return rng
    return ANY


class _Mismatch(Exception):
    """A value does not fit an annotation (internal: turned into one SettingsError line)."""


def show(value: Any, limit: int = 80) -> str:
    """A value as TOML would write it (``true``, ``"abc"``, ``[1, 2]``, ``inf``), cut at
    ``limit`` characters."""
    if isinstance(value, bool | np.bool_):
        s = "true" if value else "false"
    elif isinstance(value, str):
        s = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    elif isinstance(value, numbers.Integral):
        s = str(int(value))
    elif isinstance(value, numbers.Real):
        f = float(value)
        if math.isnan(f):
            s = "nan"
        elif math.isinf(f):
            s = "inf" if f > 0 else "-inf"
        else:
            s = repr(f)
    elif isinstance(value, list | tuple | np.ndarray):
        s = "[" + ", ".join(show(v, limit) for v in list(value)) + "]"
    elif isinstance(value, Mapping):
        s = "{" + ", ".join(f"{k} = {show(v, limit)}" for k, v in value.items()) + "}"
    elif value is None:
        s = "none"
    else:
        s = repr(value)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def _number(v, rng: Range) -> float:
    if not _is_number(v):
        raise _Mismatch
    f = float(v)
    if not math.isfinite(f) or f not in rng:
        raise _Mismatch
    return f


def _args(hint) -> tuple:
    return typing.get_args(hint)


def _is_union(hint) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _numeric(hint) -> bool:
    """A number or a tuple of numbers (beside which a ``str`` can only be ``"auto"``)."""
    if hint in (float, int):
        return True
    return typing.get_origin(hint) is tuple and any(a in (float, int) for a in _args(hint))


def _tuple_length(hint, default) -> int | None:
    """How many elements a ``tuple[...]`` setting has (None: any number >= 1)."""
    a = _args(hint)
    if len(a) == 2 and a[1] is Ellipsis:
        # a vector of numbers has its default's length (A: 9); a list of names any
        pinned = a[0] is not str and isinstance(default, tuple) and default
        return len(default) if pinned else None
    return len(a)


def _coerce(hint, value, default, rng: Range, strict_str: bool = False):
    """``value`` converted to ``hint`` (ints to float, lists to tuples), or _Mismatch."""
    if hint is Any:
        return value
    if hint is type(None):
        if value is None:
            return None
        raise _Mismatch
    if _is_union(hint):
        alts = _args(hint)
        numeric = any(_numeric(a) for a in alts)
        for a in alts:
            try:
                return _coerce(a, value, default, rng, strict_str=numeric)
            except _Mismatch:
                continue
        raise _Mismatch
    if hint is float:
        return _number(value, rng)
    if hint is int:
        if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
            raise _Mismatch
        if int(value) not in rng:
            raise _Mismatch
        return int(value)
    if hint is bool:
        if not isinstance(value, bool | np.bool_):
            raise _Mismatch
        return bool(value)
    if hint is str:
        if not isinstance(value, str) or (strict_str and value != "auto"):
            raise _Mismatch
        return value
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list | tuple | np.ndarray):
            raise _Mismatch
        items = list(np.asarray(value).ravel()) if isinstance(value, np.ndarray) else list(value)
        n = _tuple_length(hint, default)
        a = _args(hint)
        elem = a[0] if a[-1] is Ellipsis else None
        # numbers: one or more (a noise vector); strings may be none (consider = [])
        if (n is not None and len(items) != n) or (not items and elem is not str):
            raise _Mismatch
        return tuple(
            _coerce(elem if elem is not None else a[i], x, None, rng) for i, x in enumerate(items)
        )
    return value  # an annotation this layer does not know: the filter checks it


def expected(hint, default=None, rng: Range = ANY) -> str:
    """The accepted form of a setting in words (``a finite number >= 0``, ``3 finite numbers
    > 0`` ...)."""
    r = f" {rng}" if str(rng) else ""
    if _is_union(hint):
        alts = [a for a in _args(hint) if a is not type(None)]
        numeric = any(_numeric(a) for a in alts)
        words = ['"auto"' if (a is str and numeric) else expected(a, default, rng) for a in alts]
        return " or ".join(dict.fromkeys(words))
    if hint is float:
        return f"a finite number{r}"
    if hint is int:
        return f"an integer{r}"
    if hint is bool:
        return "true or false"
    if hint is str:
        return "a string"
    if typing.get_origin(hint) is tuple:
        a = _args(hint)
        elem = a[0]
        n = _tuple_length(hint, default)
        count = f"{n} " if n is not None else "one or more "
        if elem is str:
            return "a list of strings" if n is None else f"a list of {n} strings"
        return f"a list of {count}finite numbers{r}"
    return getattr(hint, "__name__", str(hint))


@dataclass(frozen=True)
class Setting:
    """One field of a Config as this layer sees it: name, annotation, default, range, and
    :func:`expected` in words (for ``--list-settings``)."""

    name: str
    hint: Any
    default: Any
    range: Range
    expected: str


def schema(cls) -> list[Setting]:
    """The settings of a Config dataclass, in field order (see the module docstring)."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            d = f.default
        elif f.default_factory is not dataclasses.MISSING:
            d = f.default_factory()
        else:
            d = None
        rng = range_of(f.name, cls)
        h = hints.get(f.name, Any)
        out.append(Setting(f.name, h, d, rng, expected(h, d, rng)))
    return out


def _fail(where: str, key: str, value, form: str, error) -> typing.NoReturn:
    raise error(f"{where}{key} = {show(value)}: expected {form}")


def config_values(cls, values: Mapping, where: str = "", error=SettingsError) -> dict:
    """Check raw settings (from a TOML table) against a Config's schema; converted values.

    Parameters
    ----------
    cls
        The Config dataclass.
    values
        Field name -> value (lists allowed for tuples, ints for floats). Names that are not
        fields are left for the caller (it names the valid ones).
    where
        Prefix of the error line, e.g. ``"my.toml: [iekf] "``.
    error
        The exception class raised (a :class:`WindcliError`).
    """
    by_name = {s.name: s for s in schema(cls)}
    out = {}
    for k, v in values.items():
        s = by_name.get(k)
        if s is None:
            out[k] = v
            continue
        try:
            out[k] = _coerce(s.hint, v, s.default, s.range)
        except _Mismatch:
            _fail(where, k, v, s.expected, error)
    return out


def check_config(cfg, where: str = "", error=SettingsError) -> None:
    """Check every field of a Config instance (built in Python, or after its presets were
    filled) against its schema; raise ``error`` on the first bad one."""
    for s in schema(type(cfg)):
        v = getattr(cfg, s.name)
        try:
            _coerce(s.hint, v, s.default, s.range)
        except _Mismatch:
            _fail(where, s.name, v, s.expected, error)


# ----------------------------------------------------------------------------- calibration
DRAG_FORMS = ("linear", "quadratic", "both")
#: the drag terms each form needs
DRAG_TERMS = {"linear": ("D1",), "quadratic": ("D2",), "both": ("D1", "D2")}


def _table(d: Mapping, name: str, where: str, error, required: bool = True):
    t = d.get(name)
    if t is None and not required:
        return None
    if not isinstance(t, Mapping):
        raise error(
            f"{where}[{name}] {'is missing' if t is None else 'must be a table'} (a windcli "
            "calibration has [vehicle], [thrust] and [drag] tables, or [vehicle] and "
            "[tilt_map] for a tilt map alone)"
        )
    return t


def _num_key(t: Mapping, table: str, key: str, rng: Range, where: str, error, unit: str = ""):
    if key not in t:
        raise error(f"{where}[{table}] {key} is missing (expected a finite number {rng}{unit})")
    try:
        return _number(t[key], rng)
    except _Mismatch:
        form = f"a finite number{' ' + str(rng) if str(rng) else ''}{unit}"
        _fail(f"{where}[{table}] ", key, t[key], form, error)


def _vector(t: Mapping, table: str, key: str, n: int, where: str, error) -> np.ndarray:
    v = t[key]
    try:
        if not isinstance(v, list | tuple) or len(v) != n:
            raise _Mismatch
        return np.array([_number(x, ANY) for x in v])
    except _Mismatch:
        _fail(f"{where}[{table}] ", key, v, f"a list of {n} finite numbers", error)


def _drag_matrix(v, key: str, where: str, error) -> np.ndarray:
    """A ``D1`` / ``D2`` entry as a 3 x 3 matrix: 3 values (the diagonal), 9, or 3 rows of 3."""
    form = "3 finite numbers (the diagonal) or a 3 x 3 matrix"
    try:
        if not isinstance(v, list | tuple):
            raise _Mismatch
        if len(v) == 3 and all(isinstance(r, list | tuple) for r in v):
            if any(len(r) != 3 for r in v):
                raise _Mismatch
            m = np.array([[_number(x, ANY) for x in r] for r in v])
        elif len(v) in (3, 9):
            flat = np.array([_number(x, ANY) for x in v])
            m = np.diag(flat) if len(v) == 3 else flat.reshape(3, 3)
        else:
            raise _Mismatch
    except _Mismatch:
        _fail(f"{where}[drag] ", key, v, form, error)
    return m


#: the drag must oppose the air-relative velocity from these speeds up (m/s, body x, y, z):
#: a fitted ``D1 v + D2 |v| v`` may dip below zero at a walking pace (a slightly negative D1
#: beside D2 > 0), not where the wind is measured. The vertical fit spans the few m/s of a
#: hover's vertical air speed and is the least determined (paper 001's eq. 33 thrust leaves
#: D1_zz = -2.2 beside D2_zz = 0.56 on the sample): 5 m/s there
DRAG_OPPOSES_FROM = (2.0, 2.0, 5.0)


def calibration(d: Mapping, where: str = "", error=SettingsError) -> None:
    """Check a calibration TOML's model tables (see the module docstring).

    Parameters
    ----------
    d
        The parsed TOML.
    where
        Prefix of the error line, e.g. ``"calibration/x.toml: "``.
    error
        The exception class raised.
    """
    veh = _table(d, "vehicle", where, error)
    if not isinstance(veh.get("name"), str) or not veh["name"]:
        _fail(f"{where}[vehicle] ", "name", veh.get("name"), "a non-empty string", error)
    tilt_only = "thrust" not in d and "drag" not in d  # a tilt map alone (static filter)
    if not tilt_only or "mass" in veh:
        _num_key(veh, "vehicle", "mass", MASS, where, error, " kg")
    _tilt_map(d, where, error, required=tilt_only)
    if tilt_only:
        return

    th = _table(d, "thrust", where, error)
    kind = th.get("kind")
    if kind == "polynomial":
        if "coefficients" not in th:
            raise error(f"{where}[thrust] coefficients is missing (eq. 34's a1..a5, N)")
        _vector(th, "thrust", "coefficients", 5, where, error)
        if not isinstance(th.get("normalisation"), Mapping):
            raise error(
                f"{where}[thrust.normalisation] is missing (pwm_mean, pwm_std, volt_mean, "
                "volt_std of eq. 34's z-scores)"
            )
        nm = th["normalisation"]
        for key, rng, unit in (
            ("pwm_mean", ANY, " us"),
            ("pwm_std", POSITIVE, " us"),
            ("volt_mean", ANY, " V"),
            ("volt_std", POSITIVE, " V"),
        ):
            _num_key(nm, "thrust.normalisation", key, rng, where, error, unit)
    elif kind == "projection":
        _num_key(th, "thrust", "mass", MASS, where, error, " kg")
        if "g" in th:
            _num_key(th, "thrust", "g", POSITIVE, where, error, " m/s^2")
    else:
        _fail(f"{where}[thrust] ", "kind", kind, '"polynomial" or "projection"', error)

    dr = _table(d, "drag", where, error)
    form = dr.get("form")
    if form not in DRAG_FORMS:
        _fail(f"{where}[drag] ", "form", form, " or ".join(f'"{f}"' for f in DRAG_FORMS), error)
    if "diagonal" in dr and not isinstance(dr["diagonal"], bool):
        _fail(f"{where}[drag] ", "diagonal", dr["diagonal"], "true or false", error)
    total = np.zeros(3)
    diag = {"D1": np.zeros(3), "D2": np.zeros(3)}
    for key in ("D1", "D2"):
        if dr.get(key) is None:
            if key in DRAG_TERMS[form]:
                raise error(f"{where}[drag] {key} is missing ({form} drag needs {key})")
            continue
        diag[key] = np.diag(_drag_matrix(dr[key], key, where, error))
        total += diag[key]
    # per axis: D2 >= 0 (else the drag turns round at speed) and D1 + D2 V >= 0 at V =
    # DRAG_OPPOSES_FROM (else it pushes with the air); a sign flip turns the wind round
    v = np.asarray(DRAG_OPPOSES_FROM)
    bad = (diag["D2"] < 0) | (diag["D1"] + diag["D2"] * v < 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        terms = ", ".join(f"{k}_{'xyz'[i] * 2} = {diag[k][i]:.4g}" for k in DRAG_TERMS[form])
        raise error(
            f"{where}[drag] {terms}: the drag on body {'xyz'[i]} does not oppose the "
            f"air-relative velocity (expected D2 >= 0 and D1 + D2 * {v[i]:g} m/s >= 0; "
            "positive coefficients oppose v_r, a negative one turns the wind round)"
        )
    if np.any(total[:2] <= 0):
        terms = " + ".join(DRAG_TERMS[form])
        raise error(
            f"{where}[drag] {', '.join(f'{k} = {show(dr[k])}' for k in DRAG_TERMS[form])}: "
            f"no drag on body {'xy'[int(np.flatnonzero(total[:2] <= 0)[0])]} ({terms} = 0 "
            "there): the horizontal wind is not observable without drag; expected > 0 on "
            "body x and y"
        )
    if "d0" in dr:
        _vector(dr, "drag", "d0", 3, where, error)


def _tilt_map(d: Mapping, where: str, error, required: bool) -> None:
    tm = _table(d, "tilt_map", where, error, required=required)
    if tm is None:
        return
    if not isinstance(tm.get("form"), str):
        _fail(f"{where}[tilt_map] ", "form", tm.get("form"), "a string", error)
    c = tm.get("coefficients")
    try:
        if not isinstance(c, list | tuple) or not c:
            raise _Mismatch
        for x in c:
            _number(x, ANY)
    except _Mismatch:
        _fail(f"{where}[tilt_map] ", "coefficients", c, "a list of finite numbers", error)
