"""The settings validation layer (windcli.validate): calibration TOML values and filter
configs end in one line naming the file, the key, the value and the expected form, exit 2
(issue 17 item 4, issue 18's calibration mistakes), never a wind of hundreds of m/s or an
internal error."""

from __future__ import annotations

import dataclasses
import importlib
import os
from dataclasses import dataclass
from typing import ClassVar

import pytest
from click.testing import CliRunner

from conftest import ROOT
from windcli import validate
from windcli.calibrate import CalibrationError, read_toml
from windcli.cli import main
from windcli.errors import WindcliError
from windcli.estimate import read_configs
from windcli.filters import FILTERS, runner, tekf
from windcli.filters.health import Settings

CAL = ROOT / "calibration" / "sk8_paper.toml"
HOVER = ROOT / "sample_logs" / "quad_hover.bin"


def cli(*args):
    return CliRunner().invoke(main, [os.fspath(a) for a in args])


def one_error_line(result, *fragments):
    """Exit 2 and exactly one 'windcli: error:' line containing the fragments."""
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("windcli: error: "), result.output
    for frag in fragments:
        assert frag in lines[0], result.output
    assert "Traceback" not in result.output and "internal error" not in result.output


def _calibration(tmp_path, old: str, new: str):
    """The sample calibration with one line replaced, as a file."""
    text = CAL.read_text()
    assert old in text
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new))
    return p


# ----------------------------------------------------------------------------- calibration
D2 = "D2 = [0.36, 0.28, 0.35]"

BAD_CALIBRATIONS = [
    # (line replaced, by, fragments of the error): each read without complaint before, and
    # gave winds of 85-1840 m/s (or an IndexError, exit 3) in the filters
    ("mass = 7.910", "mass = inf", ["[vehicle] mass = inf", "in (0, 1000) kg"]),
    ("mass = 7.910", "mass = -7.9", ["[vehicle] mass = -7.9", "in (0, 1000) kg"]),
    ("mass = 7.910", 'mass = "7.9"', ['[vehicle] mass = "7.9"', "a finite number"]),
    (D2, "D2 = [0.0, 0.0, 0.0]", ["[drag] D2 = [0.0, 0.0, 0.0]", "no drag on body x"]),
    (D2, "D2 = [-0.36, -0.28, -0.35]", ["[drag] D2_xx = -0.36", "does not oppose", ">= 0"]),
    (D2, "D2 = [0.36]", ["[drag] D2 = [0.36]", "3 finite numbers"]),
    (D2, "D2 = [0.36, nan, 0.35]", ["[drag] D2 = [0.36, nan, 0.35]", "finite"]),
    (D2, "D2 = [0.36, 0.0, 0.35]", ["no drag on body y"]),
    (
        "coefficients = [78.2270",
        "coefficients = [nan",
        ["[thrust] coefficients = [nan, 1.0525", "a list of 5 finite numbers"],
    ),
    ("pwm_std = 30.0", "pwm_std = 0.0", ["[thrust.normalisation] pwm_std = 0.0", "> 0 us"]),
    ('kind = "polynomial"', 'kind = "poly"', ['[thrust] kind = "poly"', '"polynomial" or']),
]


@pytest.mark.parametrize("old,new,fragments", BAD_CALIBRATIONS)
def test_bad_calibration_values_are_one_line(tmp_path, old, new, fragments):
    p = _calibration(tmp_path, old, new)
    with pytest.raises(CalibrationError) as e:
        read_toml(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: ") and "\n" not in msg
    for frag in fragments:
        assert frag in msg


@pytest.mark.parametrize(
    "old,new,fragments",
    [BAD_CALIBRATIONS[0], BAD_CALIBRATIONS[3], BAD_CALIBRATIONS[5], BAD_CALIBRATIONS[9]],
)
def test_estimate_with_a_bad_calibration_exits_2(tmp_path, old, new, fragments):
    # mass = inf gave 887 m/s from ekf with exit 0; pwm_std = 0 an IndexError (exit 3)
    p = _calibration(tmp_path, old, new)
    r = cli("estimate", HOVER, "--calibration", p, "-o", tmp_path / "est")
    one_error_line(r, str(p), *fragments)
    assert not (tmp_path / "est").exists()


def test_calibration_file_mistakes_are_one_line(tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text(CAL.read_text() + "\nthis is = = broken\n")
    one_error_line(
        cli("estimate", HOVER, "--calibration", broken, "-o", tmp_path / "e1"),
        str(broken),
        "not a valid TOML file",
        "line",
    )
    # a folder (IsADirectoryError, exit 3, before): the line lists the TOMLs in it
    one_error_line(
        cli("estimate", HOVER, "--calibration", CAL.parent, "-o", tmp_path / "e2"),
        "is a folder",
        "sk8_paper.toml",
    )
    with pytest.raises(CalibrationError, match="calibration file not found"):
        read_toml(tmp_path / "nope.toml")


def test_valid_calibrations_still_read():
    cal = read_toml(CAL)
    assert cal.mass == pytest.approx(7.91) and cal.drag.D2[0, 0] == pytest.approx(0.36)


def test_drag_matrix_forms(tmp_path):
    # a full 3x3 matrix with a negative off-diagonal (a cross-coupling) is fine; a negative
    # diagonal entry of it is not
    ok = _calibration(tmp_path, D2, "D2 = [[0.36, -0.05, 0.0], [0.0, 0.28, 0.0], [0, 0, 0.35]]")
    assert read_toml(ok).drag.D2[0, 1] == pytest.approx(-0.05)
    bad = _calibration(tmp_path, D2, "D2 = [[0.36, 0, 0], [0, -0.28, 0], [0, 0, 0.35]]")
    with pytest.raises(CalibrationError, match=r"\[drag\] D2_yy = -0.28: the drag on body y"):
        read_toml(bad)
    two_rows = _calibration(tmp_path, D2, "D2 = [[0.36, 0, 0], [0, 0.28, 0]]")
    with pytest.raises(CalibrationError, match="3 x 3 matrix"):
        read_toml(two_rows)


# ----------------------------------------------------------------------------- configs
BAD_CONFIGS = [
    # (the line, the expected form): exit 3 before for "abc" and [1, 2]; the others were
    # accepted silently (a bool taken as 1.0, a negative noise, a one-element vector)
    ('q_wind = "abc"', "a finite number >= 0"),
    ("q_wind = [1, 2]", "a finite number >= 0"),
    ("q_wind = -1", "a finite number >= 0"),
    ("q_wind = true", "a finite number >= 0"),
    ("q_wind = nan", "a finite number >= 0"),
    ("accel_std = [0.3]", "a list of 3 finite numbers > 0"),
    ("accel_std = [0.3, -0.3, 0.3]", "a list of 3 finite numbers > 0"),
    ("accel_every = 1.5", "an integer >= 1"),
    ('use_mag = "yes"', "true or false"),
    ("A = [0.0, 0.0]", "a list of 9 finite numbers"),
    ("gate_probability = 1.5", "a finite number in [0, 1)"),
]


@pytest.mark.parametrize("line,form", BAD_CONFIGS)
def test_bad_filter_config_is_one_line(tmp_path, line, form):
    p = tmp_path / "cfg.toml"
    p.write_text(f"[iekf]\n{line}\n")
    with pytest.raises(WindcliError) as e:
        read_configs(p)
    assert str(e.value) == f"{p}: [iekf] {line}: expected {form}"


def test_estimate_with_a_bad_config_exits_2(tmp_path):
    p = tmp_path / "cfg.toml"
    p.write_text('[iekf]\nq_wind = "abc"\n')
    r = cli("estimate", HOVER, "--calibration", CAL, "--config", p, "-o", tmp_path / "e")
    one_error_line(r, f'{p}: [iekf] q_wind = "abc": expected a finite number >= 0')


def test_good_config_values_are_converted(tmp_path):
    p = tmp_path / "cfg.toml"
    p.write_text(
        '[iekf]\nq_wind = 2\naccel_std = [1, 1, 2]\nconsider = []\nmodel = "paper"\n'
        '[mekf]\ngps_latency = "auto"\n[fw-iekf]\nattitude_std = [0.01, 0.01, 0.02]\n'
    )
    cfg = read_configs(p)
    c = cfg["iekf"]
    assert c.q_wind == 2.0 and type(c.q_wind) is float
    assert c.accel_std == (1.0, 1.0, 2.0) and all(type(x) is float for x in c.accel_std)
    assert c.consider == () and c.freeze_biases is True  # the paper preset still fills
    assert cfg["mekf"].gps_latency == "auto"
    assert cfg["fw-iekf"].attitude_std == (0.01, 0.01, 0.02)
    # beside a number, the only string is "auto"
    p.write_text('[mekf]\ngps_latency = "soon"\n')
    with pytest.raises(WindcliError, match='gps_latency = "soon": expected a finite number or'):
        read_configs(p)


def test_every_filter_default_and_preset_passes():
    """No false alarm: the shipped defaults and model presets satisfy their own schema."""
    for name, path in FILTERS.items():
        mod = importlib.import_module(path)
        src = importlib.import_module(mod.Config.__module__)
        models = [
            m
            for attr in ("QUAD_PRESETS", "PRESETS", "SE3_PRESETS", "UKF_PRESETS")
            for m in getattr(src, attr, {})
        ]
        fields = {f.name for f in dataclasses.fields(mod.Config)}
        for model in [None, *models] if "model" in fields else [None]:
            cfg = mod.Config() if model is None else mod.Config(model=model)
            validate.check_config(cfg, f"{name} {model}: ")
    validate.check_config(Settings())


def test_runner_checks_a_config_built_in_python():
    from test_filters_runner import _projection_cal, _tiny_flight

    cfg = tekf.Config(q_wind=-1.0)  # construction itself does not check: the runner does
    with pytest.raises(runner.FilterError, match=r"^filter 'tekf': setting q_wind = -1.0: exp"):
        runner.run("tekf", _tiny_flight(), _projection_cal(), cfg)


# ----------------------------------------------------------------------------- the schema
@dataclass
class Toy:
    """A Config with one field of each kind the layer derives a schema for."""

    RANGES: ClassVar[dict] = {"offset": validate.POSITIVE}

    q_x: float = 1.0
    noise_std: tuple[float, float, float] = (0.1, 0.1, 0.1)
    gains: tuple[float, ...] = (1.0, 2.0)
    names: tuple[str, ...] = ("a",)
    count: int = 1
    flag: bool = True
    scale: float | str | None = None
    offset: float = 1.0
    mode: str = "x"


def test_schema_from_annotations_and_defaults():
    forms = {s.name: s.expected for s in validate.schema(Toy)}
    assert forms == {
        "q_x": "a finite number >= 0",
        "noise_std": "a list of 3 finite numbers > 0",
        "gains": "a list of 2 finite numbers",
        "names": "a list of strings",
        "count": "an integer",
        "flag": "true or false",
        "scale": 'a finite number or "auto"',
        "offset": "a finite number > 0",  # the class's RANGES before the name conventions
        "mode": "a string",
    }
    good = validate.config_values(
        Toy, {"q_x": 0, "gains": [3, 4], "names": [], "scale": "auto", "flag": False}
    )
    assert good == {"q_x": 0.0, "gains": (3.0, 4.0), "names": (), "scale": "auto", "flag": False}
    for key, value in [
        ("q_x", float("inf")),
        ("q_x", False),
        ("gains", [1.0]),
        ("count", True),
        ("flag", 1),
        ("offset", 0.0),
        ("scale", "later"),
        ("mode", 3),
    ]:
        with pytest.raises(validate.SettingsError, match=rf"^t: {key} = "):
            validate.config_values(Toy, {key: value}, "t: ")


def test_health_settings_are_checked():
    with pytest.raises(ValueError, match="window = 0.0: expected a finite number > 0"):
        Settings(window=0.0)
    with pytest.raises(ValueError, match="max_wind_speed = -1.0"):
        Settings(max_wind_speed=-1.0)
    with pytest.raises(ValueError, match="max_rejected = 1.0: expected a finite number in"):
        Settings(max_rejected=1.0)


def test_a_slightly_negative_linear_term_beside_the_quadratic_is_physical(tmp_path):
    """calibrate --drag both fits D1 a little below zero on the sample (-0.13 on y, -0.52 on
    z beside D2 0.29 / 0.37): the drag still opposes v_r from 2 m/s (1.4 m/s on z); the
    calibration windcli writes must read back."""
    text = CAL.read_text().replace('form = "quadratic"', 'form = "both"')
    text = text.replace(D2, D2 + "\nD1 = [-0.0013, -0.128, -0.520]")
    p = tmp_path / "both.toml"
    p.write_text(text)
    assert read_toml(p).drag.D1[2, 2] == pytest.approx(-0.52)
    p.write_text(text.replace("-0.520]", "-4.09]"))  # issue 18's fit on the wrong clock
    with pytest.raises(CalibrationError, match="D1_zz = -4.09, D2_zz = .*body z does not oppose"):
        read_toml(p)


def test_calibrate_refuses_a_fit_that_is_not_physical(monkeypatch):
    from windcli import calibrate as cm

    real = cm.DragModel

    def flipped(form, D1, D2, d0, diagonal=True):  # the fit of a truth on the wrong clock
        return real(form, D1, None if D2 is None else -D2, d0, diagonal=diagonal)

    monkeypatch.setattr(cm, "DragModel", flipped)
    samples = ROOT / "sample_logs"
    with pytest.raises(CalibrationError, match="not physical .*--clock-offset"):
        cm.calibrate(samples / "quad_calibration.bin", samples / "quad_calibration_truth.parquet",
                     7.91)  # fmt: skip
