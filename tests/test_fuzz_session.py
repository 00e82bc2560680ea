"""Fuzzing `rig acquire`'s session files (`--config`, daq.session.options): garbage, byte-mutated
and structurally mutated files give typed settings or a SessionError (a UserError naming the
file), never another exception; and calibration files (`--cal`, daq.calfile) on garbage."""
from __future__ import annotations

import tomllib

import pytest
import tomli_w
from hypothesis import given, strategies as st

from daq.calfile import read_calibration
from daq.session.options import load_settings
from fuzz_support import fuzz_settings
from rigcore.errors import UserError

pytestmark = pytest.mark.timeout(60)
FUZZ = fuzz_settings(150)

SEED = tomli_w.dumps({
    "port": "/dev/ttyACM0", "speeds": [100.0, -100.0, 100.0], "duration": 600.0, "output": "runs/t.h5",
    "method": ["quarter-turn", "kalman"], "reversal_period": 30.0, "reconnect_s": 20.0, "progress": True,
    "tolerance": 0.02, "param": {"calibration_s": 5.0},
})
KEYS = list(tomllib.loads(SEED))


def load(path) -> None:
    try:
        load_settings({"config": path})
    except UserError as exc:
        assert str(path) in str(exc) or "missing" in str(exc)


@FUZZ
@given(st.binary(max_size=300))
def test_garbage_session_files(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("session") / "s.toml"
    path.write_bytes(data)
    load(path)


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255), st.booleans()), min_size=1, max_size=6))
def test_byte_mutated_session_files(tmp_path_factory, ops):
    data = bytearray(SEED.encode())
    for pos, value, insert in ops:
        pos %= len(data)
        if insert:
            data[pos:pos] = bytes([value])
        else:
            data[pos] = value
    path = tmp_path_factory.mktemp("session") / "s.toml"
    path.write_bytes(bytes(data))
    load(path)


values = st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(), st.booleans(), st.text(max_size=10),
                   st.lists(st.one_of(st.floats(), st.text(max_size=5), st.integers()), max_size=4),
                   st.dictionaries(st.text(min_size=1, max_size=5), st.one_of(st.integers(), st.text(max_size=5),
                                                                               st.lists(st.integers(), max_size=2)),
                                   max_size=3))


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(KEYS + ["nonsense", "speed", "can", "bitrate", "can_log"]), values),
                min_size=1, max_size=4))
def test_structurally_mutated_session_files(tmp_path_factory, changes):
    data = tomllib.loads(SEED)
    for key, value in changes:
        data[key] = value
    path = tmp_path_factory.mktemp("session") / "s.toml"
    path.write_text(tomli_w.dumps(data))
    load(path)


@FUZZ
@given(st.binary(max_size=300))
def test_garbage_calibration_files(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("cal") / "cal.toml"
    path.write_bytes(data)
    try:
        read_calibration(path)
    except UserError as exc:
        assert str(path) in str(exc)
