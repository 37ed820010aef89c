"""PWM range look-up and the motors stream shared by the ArduPilot and PX4 readers."""

from __future__ import annotations

import numpy as np
import pytest

from windcli.flight import Flight
from windcli.io.motors import add_motors, ardupilot_motor_channels, pwm_range


@pytest.mark.parametrize(
    "params,kw,expected",
    [
        ({"MOT_PWM_MIN": 1100, "MOT_PWM_MAX": 1900}, {}, (1100, 1900, "MOT_PWM_MIN/MOT_PWM_MAX")),
        ({"MOT_PWM_MIN": 0, "MOT_PWM_MAX": 0, "RC3_MIN": 1050, "RC3_MAX": 1950}, {},
         (1050, 1950, "RC3_MIN/RC3_MAX")),
        ({"MOT_PWM_MIN": 0, "Q_M_PWM_MIN": 1000, "Q_M_PWM_MAX": 1950, "RC3_MIN": 1100,
          "RC3_MAX": 1900}, {"vtol": True}, (1000, 1950, "Q_M_PWM_MIN/Q_M_PWM_MAX")),
        ({"Q_ENABLE": 1, "Q_M_PWM_MIN": 1000, "Q_M_PWM_MAX": 1950}, {},
         (1000, 1950, "Q_M_PWM_MIN/Q_M_PWM_MAX")),
        ({"Q_M_PWM_MIN": 1000, "Q_M_PWM_MAX": 1950}, {}, (1000, 2000, "default 1000/2000")),
        ({"PWM_MAIN_MIN": 1075, "PWM_MAIN_MAX": 1950, "PWM_MAIN_MIN3": 1200,
          "PWM_MAIN_MAX3": 1800}, {"autopilot": "px4", "channel": 3},
         (1200, 1800, "PWM_MAIN_MIN3/PWM_MAIN_MAX3")),
        ({"PWM_MIN": 1000, "PWM_MAX": 2000}, {"autopilot": "px4", "channel": 1},
         (1000, 2000, "PWM_MIN/PWM_MAX")),
        ({"MOT_PWM_MIN": "x", "MOT_PWM_MAX": 1900}, {}, (1000, 2000, "default 1000/2000")),
    ],
)  # fmt: skip
def test_pwm_range(params, kw, expected):
    assert pwm_range(params, **kw) == expected


def test_motor_channels_from_servo_functions():
    params = {
        "SERVO5_FUNCTION": 33,
        "SERVO6_FUNCTION": 34,
        "SERVO1_FUNCTION": 4,
        "RC7_FUNCTION": 35,
    }
    assert ardupilot_motor_channels(params) == ([5, 6, 7], [1, 2, 3])


def test_add_motors_normalises_and_leaves_out_undriven_channels():
    f = Flight()
    f.meta.parameters = {"MOT_PWM_MIN": 1000, "MOT_PWM_MAX": 2000, "MOT_SPIN_MIN": 0.15}
    t = np.arange(4.0)
    add_motors(f, t, {1: [1000, 1500, 2100, 0], 2: [0, 0, 0, 0]}, source="RCOU")
    m = f["motors"]
    assert list(m.columns) == ["t", "pwm_1", "cmd_1"]
    assert np.allclose(m["cmd_1"][:3], [0.0, 0.5, 1.0]) and np.isnan(m["cmd_1"][3])
    assert np.isnan(m["pwm_1"][3])  # 0 us is "no pulse", not a command of 0
    assert m.attrs["spin_min"] == 0.15 and m.attrs["pwm_range_from"] == "MOT_PWM_MIN/MOT_PWM_MAX"
    g = Flight()
    add_motors(g, t, {1: [1200, 1300, 1400, 1500]}, source="RCOU")
    assert any("no usable PWM range" in w for w in g.meta.warnings)
