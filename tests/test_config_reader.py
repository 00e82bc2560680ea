"""The one config reader (rigcore.config): types from annotations, bounds per field, unknown keys
with a close match, one-line errors naming the file, the key and the bound; and every loader
built on it (scenes, fault settings, session files, calibrations, estimator parameters, a log's
rig description) giving such an error, and its command a non-zero exit with no traceback."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass

import pytest
import tomli_w
from hypothesis import given, strategies as st

from daq.calfile import calibration_from_dict, to_toml_dict
from estimator.calibration.model import Calibration, DiscCalibration, FitSummary
from log_support import one_error_line, rig, write_format1_log
from mock_support import scene_table, write_scene
from rigcore.config import ConfigError, Where, argument, positive, read_config, setting
from rigcore.errors import UserError
from rigcore.riginfo import RigInfo

pytestmark = pytest.mark.timeout(120)


@dataclass(frozen=True)
class Inner:
    gain: float = setting(1.0, gt=0, le=10)


@dataclass(frozen=True)
class Example:
    rate_hz: float = setting(gt=0)
    count: int = setting(3, ge=1)
    name: str = setting("a", choices=("a", "b"))
    limit_s: float | None = setting(None, ge=0)
    point_m: tuple[float, float, float] = setting((0.0, 0.0, 0.0), broadcast=True)
    steps: tuple[float, ...] = ()
    enabled: bool = False
    inner: Inner = setting(default_factory=Inner)


HERE = Where("f.toml", "table")


def error_of(data: dict, **kw) -> str:
    with pytest.raises(ConfigError) as info:
        read_config(Example, data, HERE, **kw)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("f.toml: "), msg
    return msg


def test_an_integer_too_large_for_a_float_is_a_one_line_error():
    """TOML integers have no size limit: one beyond a float's range is refused, not a traceback."""
    huge = 10 ** 400
    assert "rate_hz: expected a number, got an integer of 401 digits" in error_of({"rate_hz": huge})
    assert "count: must be >= 1, got an integer of 401 digits" in error_of({"rate_hz": 1, "count": -huge})


def test_a_table_reads_into_typed_values():
    e = read_config(Example, {"rate_hz": 5, "point_m": 2, "steps": [1, 2.5], "inner": {"gain": 3}}, HERE)
    assert e == Example(rate_hz=5.0, point_m=(2.0, 2.0, 2.0), steps=(1.0, 2.5), inner=Inner(3.0))
    assert isinstance(e.rate_hz, float) and isinstance(e.steps, tuple)


def test_the_messages_name_file_key_and_bound():
    assert error_of({"rate_hz": 0}) == "f.toml: [table] rate_hz: must be > 0, got 0"
    assert error_of({"rate_hz": 1, "count": 0}) == "f.toml: [table] count: must be >= 1, got 0"
    assert error_of({"rate_hz": 1, "inner": {"gain": 11}}) == "f.toml: [table.inner] gain: must be in (0, 10], got 11"
    assert error_of({"rate_hz": 1, "name": "c"}) == 'f.toml: [table] name: must be one of a, b, got "c"'
    assert error_of({"rate_hz": 1, "limit_s": -1}) == "f.toml: [table] limit_s: must be >= 0, got -1"
    assert error_of({}) == "f.toml: [table] rate_hz: missing (required)"
    assert error_of({"rate_hz": "fast"}) == 'f.toml: [table] rate_hz: expected a number, got "fast"'
    assert error_of({"rate_hz": True}) == "f.toml: [table] rate_hz: expected a number, got true"
    assert error_of({"rate_hz": math.inf}) == "f.toml: [table] rate_hz: expected a finite number > 0, got inf"
    assert error_of({"rate_hz": 1, "count": 1.5}) == "f.toml: [table] count: expected an integer, got 1.5"
    assert error_of({"rate_hz": 1, "point_m": [1, 2]}) == (
        "f.toml: [table] point_m: expected a number or a list of 3 numbers, got [1, 2]")
    assert error_of({"rate_hz": 1, "inner": 3}) == "f.toml: [table] inner: expected a table, got 3"


def test_unknown_keys_get_a_close_match_or_the_known_keys():
    assert error_of({"rate_hz": 1, "rate_h": 2}) == "f.toml: [table] rate_h: unknown key (did you mean 'rate_hz'?)"
    msg = error_of({"rate_hz": 1, "zzz": 2})
    assert msg.startswith("f.toml: [table] zzz: unknown key (known: rate_hz, count, name,"), msg


def test_text_mode_parses_command_line_strings():
    e = read_config(Example, {"rate_hz": "2.5", "count": "4", "limit_s": "none", "point_m": "1,2,3",
                              "enabled": "yes"}, HERE, text=True)
    assert (e.rate_hz, e.count, e.limit_s, e.point_m, e.enabled) == (2.5, 4, None, (1.0, 2.0, 3.0), True)
    assert "expected an integer" in error_of({"rate_hz": "1", "count": "four"}, text=True)
    assert "expected a number" in error_of({"rate_hz": "2.5"})  # a file's strings are not numbers


def test_require_all_and_defaults():
    assert "count: missing (required)" in error_of({"rate_hz": 1}, require_all=True)
    assert read_config(Example, {"rate_hz": 1}, HERE, defaults={"count": 7}).count == 7


def test_argparse_types_say_what_is_wrong_and_the_bound():
    assert positive("2.5") == 2.5
    for text, what in (("0", "must be > 0, got 0"), ("nan", "expected a finite number"),
                       ("x", "expected a number, got 'x'")):
        with pytest.raises(argparse.ArgumentTypeError, match=what):
            positive(text)
    assert argument(int, ge=1)("3") == 3
    with pytest.raises(argparse.ArgumentTypeError, match=r"must be in \[0, 1\], got 2"):
        argument(float, ge=0, le=1)("2")


bounds = st.tuples(st.floats(-1e6, 1e6), st.floats(0, 1e6)).map(lambda lw: (lw[0], lw[0] + lw[1]))


@given(bounds, st.floats(allow_nan=False, allow_infinity=False, width=32), st.booleans())
def test_a_number_is_accepted_exactly_when_inside_its_bounds(lohi, value, closed):
    lo, hi = lohi
    spec = dict(ge=lo, le=hi) if closed else dict(gt=lo, lt=hi)
    cls = dataclasses.make_dataclass("C", [("x", float, setting(**spec))], frozen=True)
    inside = lo <= value <= hi if closed else lo < value < hi
    try:
        c = read_config(cls, {"x": value}, Where("g.toml"))
    except ConfigError as exc:
        assert not inside
        brackets = ("[", "]") if closed else ("(", ")")
        assert str(exc) == f"g.toml: x: must be in {brackets[0]}{lo:g}, {hi:g}{brackets[1]}, got {float(value):g}"
    else:
        assert inside and c.x == value


key = st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12)


@given(key)
def test_any_unknown_key_is_named(k):
    fields = {f.name for f in dataclasses.fields(Example)}
    data = {"rate_hz": 1.0, k: 1}
    if k in fields:
        return
    msg = error_of(data)
    assert msg.startswith(f"f.toml: [table] {k}: unknown key ("), msg


finite = st.floats(1e-9, 1e6)


@given(st.builds(RigInfo, serial_number=st.text(max_size=8), protocol_version=st.integers(0, 9),
                 disc_count=st.integers(1, 3), radius_m=st.tuples(finite, finite, finite),
                 accel_lsb_m_s2=finite, encoder_cpr=st.integers(1, 2**20), odr_hz=st.floats(0, 1e5),
                 max_rate_rad_s=finite, extra=st.dictionaries(key, st.integers(), max_size=2)))
def test_a_rig_description_reads_back_through_json(info):
    assert RigInfo.from_dict(json.loads(json.dumps(info.to_dict()))) == info


@pytest.mark.parametrize("key, value, words", [
    ("radius_m", [0.005, -1.0, 0.005], ["radius_m: must be > 0, got -1"]),
    ("encoder_cpr", 0, ["encoder_cpr: must be >= 1, got 0"]),
    ("odr_hz", "fast", ['odr_hz: expected a number, got "fast"']),
    ("colour", 1, ["colour: unknown key"]),
])
def test_a_bad_rig_description_names_the_key_and_bound(key, value, words):
    with pytest.raises(UserError) as info:
        RigInfo.from_dict({**RigInfo().to_dict(), key: value})
    assert "\n" not in str(info.value) and all(w in str(info.value) for w in words)


# --- every loader, through its command ---------------------------------------------------------
def test_a_scene_file(tmp_path):
    table = scene_table()
    table["rig"]["radius_m"] = -0.005
    bad = write_scene(tmp_path / "s.toml", table)
    one_error_line(rig("sim", str(bad), "-o", str(tmp_path / "o.h5")), "sim", str(bad), "[rig] radius_m",
                   "must be > 0, got -0.005")


def test_a_scene_faults_table(tmp_path):
    bad = write_scene(tmp_path / "f.toml", faults={"duplicate_rate": 1.5})
    one_error_line(rig("mock", "--scene", str(bad)), "mock", str(bad), "[faults] duplicate_rate",
                   "must be in [0, 1], got 1.5")


def test_a_session_file(tmp_path):
    bad = tmp_path / "session.toml"
    bad.write_text(tomli_w.dumps({"port": "x", "speed": 10.0, "duration": 5.0, "output": "o.h5",
                                  "spin_up_timeout": -3}))
    one_error_line(rig("acquire", "--config", str(bad)), "acquire", str(bad), "key 'spin_up_timeout'",
                   "must be > 0, got -3")


def test_estimator_parameters(tmp_path):
    run = tmp_path / "run.h5"
    write_format1_log(run, rig=RigInfo().to_dict())
    one_error_line(rig("reprocess", str(run), "--method", "demod", "--param", "window_turns=0",
                       "-o", str(tmp_path / "new.h5")),
                   "reprocess", "estimator 'demod'", "parameter window_turns", "must be in [1, 10000], got 0")


def test_a_calibration_file(tmp_path):
    run = tmp_path / "run.h5"
    write_format1_log(run, rig=RigInfo().to_dict())
    disc = DiscCalibration(0.005, 1e-6, 0.0, 1e-4, 0.0, 1e-3, 0.0, 1e-3, 1e-2)
    fit = FitSummary(9.81, 1, True, (50.0, -50.0), 2, 1000, 1.0, (0.0, 0.0, 0.0), ((0.0, 0.0),), ((0.0, 0.0),))
    data = to_toml_dict(Calibration("SIM-0001", "now", (disc, disc, disc), fit, (0.005, 0.005, 0.005)))
    assert calibration_from_dict(data, "good.toml").discs[0] == disc
    data["disc"]["x"]["scale_error"] = 0.7
    bad = tmp_path / "cal.toml"
    bad.write_text(tomli_w.dumps(data))
    one_error_line(rig("reprocess", str(run), "--cal", str(bad), "-o", str(tmp_path / "new.h5")), "reprocess",
                   str(bad), "[disc.x] scale_error", "must be in [-0.5, 0.5), got 0.7")


def test_a_log_s_rig_description(tmp_path):
    run = tmp_path / "run.h5"
    write_format1_log(run, rig={**RigInfo().to_dict(), "max_rate_rad_s": -1.0})
    one_error_line(rig("reprocess", str(run), "-o", str(tmp_path / "new.h5")), "reprocess", str(run),
                   "attribute 'rig': max_rate_rad_s", "must be > 0, got -1")
