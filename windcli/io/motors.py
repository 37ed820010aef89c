"""The ``motors`` stream, shared by the ArduPilot and PX4 readers: PWM -> normalised command.

``cmd_i = clip((pwm_i - pwm_min) / (pwm_max - pwm_min), 0, 1)``, with the range taken from the
autopilot's parameters:

* ArduPilot (``AP_MotorsMulticopter``): ``MOT_PWM_MIN``/``MOT_PWM_MAX``, where 0 means "use the
  throttle channel's ``RC3_MIN``/``RC3_MAX``"; a quadplane's lift motors use
  ``Q_M_PWM_MIN``/``Q_M_PWM_MAX`` the same way;
* PX4: ``PWM_MAIN_MIN<n>``/``PWM_MAIN_MAX<n>`` per channel, then ``PWM_MAIN_MIN``/``MAX``, then
  the older ``PWM_MIN``/``PWM_MAX``;
* else 1000..2000 us, with a warning.

A PWM of 0 means "no pulse" (output disabled) and becomes NaN; outputs never driven in the
whole log are left out rather than written as columns of zeros.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

import numpy as np

from windcli.flight import Flight

DEFAULT_RANGE = (1000.0, 2000.0, "default 1000/2000")


def _pair(params: Mapping, lo_key: str, hi_key: str) -> tuple[float, float] | None:
    try:
        lo, hi = float(params[lo_key]), float(params[hi_key])
    except (KeyError, TypeError, ValueError):
        return None
    if 0 < lo < hi and math.isfinite(hi):
        return lo, hi
    return None


def pwm_range(
    params: Mapping, autopilot: str = "ardupilot", vtol: bool = False, channel: int | None = None
) -> tuple[float, float, str]:
    """PWM range (us) used to normalise motor outputs, and the parameters it came from.

    Parameters
    ----------
    params
        The flight's parameters.
    autopilot
        ``"ardupilot"`` or ``"px4"``.
    vtol
        ArduPilot quadplane: also try ``Q_M_PWM_MIN``/``MAX`` (also tried when ``Q_ENABLE``).
    channel
        PX4: the output channel (1-based), for the per-channel parameters.
    """
    if autopilot == "px4":
        tries = [("PWM_MAIN_MIN", "PWM_MAIN_MAX"), ("PWM_MIN", "PWM_MAX")]
        if channel is not None:
            tries.insert(0, (f"PWM_MAIN_MIN{channel}", f"PWM_MAIN_MAX{channel}"))
    else:
        tries = [("MOT_PWM_MIN", "MOT_PWM_MAX")]
        q_enable = params.get("Q_ENABLE", 0)
        if vtol or (isinstance(q_enable, int | float) and q_enable > 0):
            tries.append(("Q_M_PWM_MIN", "Q_M_PWM_MAX"))
        tries.append(("RC3_MIN", "RC3_MAX"))
    for lo_key, hi_key in tries:
        r = _pair(params, lo_key, hi_key)
        if r is not None:
            return r[0], r[1], f"{lo_key}/{hi_key}"
    return DEFAULT_RANGE


def ardupilot_motor_channels(params: Mapping) -> tuple[list[int], list[int]]:
    """Output channels driving Motor1..8 (``SERVOn_FUNCTION`` or ``RCn_FUNCTION`` 33..40).

    Returns the channels and their motor numbers, in motor order.
    """
    found: dict[int, int] = {}
    for key, val in params.items():
        m = re.fullmatch(r"(?:SERVO|RC)(\d+)_FUNCTION", key)
        if not m:
            continue
        try:
            fn = int(round(float(val)))
        except (TypeError, ValueError, OverflowError):
            continue
        if 33 <= fn <= 40 and (key.startswith("SERVO") or (fn - 32) not in found):
            found[fn - 32] = int(m.group(1))
    motors = sorted(found)
    return [found[k] for k in motors], motors


def add_motors(
    flight: Flight,
    t: np.ndarray,
    pwm: Mapping[int, np.ndarray],
    source: str,
    autopilot: str = "ardupilot",
    attrs: Mapping | None = None,
    name: str = "motors",
) -> None:
    """Add the ``motors`` stream: ``pwm_<ch>`` (us) and ``cmd_<ch>`` (0..1) per driven channel.

    Parameters
    ----------
    flight
        The flight being read (its parameters give the range; warnings go to it).
    t
        Time (s) of the output records.
    pwm
        Channel number (1-based) -> PWM (us) per record; 0 means no pulse.
    source
        The message or topic the outputs came from (stream attribute).
    autopilot
        ``"ardupilot"`` or ``"px4"`` (which parameters give the range).
    attrs
        Extra stream attributes.
    """
    params = flight.meta.parameters
    cols: dict[str, np.ndarray] = {"t": t}
    cmds: dict[str, np.ndarray] = {}
    ranges: dict[str, str] = {}
    lo1 = hi1 = None
    for ch in sorted(pwm):
        p = np.asarray(pwm[ch], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            p = np.where(p > 0, p, np.nan)  # 0: output disabled
        if not np.isfinite(p).any():
            continue  # never driven in this log
        lo, hi, how = pwm_range(
            params, autopilot, vtol=flight.meta.vehicle_type == "vtol", channel=ch
        )
        if lo1 is None:
            lo1, hi1 = lo, hi
        ranges[str(ch)] = how
        cols[f"pwm_{ch}"] = p
        with np.errstate(invalid="ignore"):
            cmds[f"cmd_{ch}"] = np.clip((p - lo) / (hi - lo), 0.0, 1.0)
    if not cmds:
        return
    used = set(ranges.values())
    if any(h.startswith("default") for h in used):
        flight.warn(
            f"{name}: no usable PWM range parameters; cmd_i assumes {DEFAULT_RANGE[0]:.0f}-"
            f"{DEFAULT_RANGE[1]:.0f} us"
        )
    a = {
        "source": source,
        "pwm_min": lo1,
        "pwm_max": hi1,
        "pwm_range_from": used.pop() if len(used) == 1 else ranges,
    }
    if autopilot == "ardupilot":
        for key in ("MOT_SPIN_MIN", "Q_M_SPIN_MIN"):
            if isinstance(params.get(key), int | float):
                a["spin_min"] = float(params[key])
                break
        channels, motors = ardupilot_motor_channels(params)
        if channels:
            a["motor_channels"] = channels
            a["motor_numbers"] = motors
    a.update(attrs or {})
    flight.add_columns(name, {**cols, **cmds}, attrs=a)
