"""Fuzzing the scene loaders (`load_scene`, and `load_mock_scene` with its [faults] table) on
garbage, byte-mutated TOML and structurally mutated scenes (values of the wrong type or range,
keys removed or added): the only error that escapes is SceneError (a UserError naming the file),
and a scene that loads also runs (the Simulator accepts what the loader accepts)."""
from __future__ import annotations

import datetime
import json
import math
import tomllib
from pathlib import Path

import pytest
import tomli_w
from hypothesis import given, strategies as st

from fuzz_support import fuzz_settings
from mock_hw.model import Simulator, load_scene
from mock_hw.scenes import load_mock_scene
from mock_support import scene_table
from rigcore.errors import SceneError, UserError

pytestmark = pytest.mark.timeout(90)
FUZZ = fuzz_settings(120)

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted((REPO / "scenes").glob("*.toml"))


def _with_faults() -> dict:
    d = scene_table(odr_hz=1000.0, duration_s=2.0)
    d["faults"] = {"bit_error_rate": 1e-4, "drop_rate": 0.01, "duplicate_rate": 0.01, "stall_at_s": 0.5,
                   "stall_ms": 100.0, "reboot_at_s": 1.0, "reboot_to": "streaming", "seed": 3}
    return d


SEED_TABLES = [tomllib.loads(p.read_text()) for p in SHIPPED] + [_with_faults()]
SEED_TEXTS = [p.read_text() for p in SHIPPED] + [tomli_w.dumps(_with_faults())]


def load_checked(path: Path) -> None:
    """Both loaders: a scene or SceneError (UserError for the mock's [faults]); a loaded scene runs."""
    try:
        scene = load_scene(path)
    except SceneError as exc:
        assert str(path) in str(exc)
        scene = None
    try:
        load_mock_scene(path)
    except UserError as exc:
        assert str(path) in str(exc)
    if scene is not None:
        # a bounded look at the first rows: anything the loader accepts, the model can run
        sim = Simulator(scene)
        sim.next_block(8)


@FUZZ
@given(st.binary(max_size=400))
def test_garbage_files(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("garbage") / "scene.toml"
    path.write_bytes(data)
    load_checked(path)


TOKENS = [b"=", b"[", b"]", b"[[", b'"', b"\n", b"#", b"-", b"1e999", b"nan", b"inf", b"true", b"{}", b"[rig]",
          b"[motion]", b"kind = ", b'"replay"', b"duration_s = ", b"0", b"-1", b"\x00", b"\xff", b"."]


@FUZZ
@given(st.integers(0, len(SEED_TEXTS) - 1),
       st.lists(st.tuples(st.sampled_from(["flip", "delete", "insert", "token"]), st.integers(0, 10**6),
                          st.integers(0, 255)), min_size=1, max_size=6))
def test_byte_mutated_scenes(tmp_path_factory, which, ops):
    data = bytearray(SEED_TEXTS[which].encode())
    for kind, pos, value in ops:
        pos %= len(data) + 1
        if kind == "flip" and pos < len(data):
            data[pos] ^= 1 << (value % 8)
        elif kind == "delete":
            del data[pos:pos + 1 + value % 12]
        elif kind == "insert":
            data[pos:pos] = bytes([value])
        else:
            data[pos:pos] = TOKENS[value % len(TOKENS)]
    path = tmp_path_factory.mktemp("mutated") / "scene.toml"
    path.write_bytes(bytes(data))
    load_checked(path)


toml_values = st.recursive(
    st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(), st.booleans(), st.text(max_size=12),
              st.sampled_from([0, -1, 1, 0.0, -0.0, 1e-300, 1e300, "quarter-turn", "replay", "xyz", "streaming",
                               "sines", "rate-table", "static", "quadcopter", "constant"]),
              st.dates(), st.datetimes(max_value=datetime.datetime(9999, 1, 1))),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(min_size=1, max_size=8), inner, max_size=3),
    max_leaves=8)


def _paths(d: dict, prefix=()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out += _paths(v, prefix + (k,))
    return out


@FUZZ
@given(st.integers(0, len(SEED_TABLES) - 1),
       st.lists(st.tuples(st.sampled_from(["replace", "delete", "add"]), st.integers(0, 10**6), toml_values,
                          st.text(min_size=1, max_size=10)), min_size=1, max_size=4))
def test_structurally_mutated_scenes(tmp_path_factory, which, ops):
    data = json.loads(json.dumps(SEED_TABLES[which], default=str))
    for kind, pos, value, name in ops:
        paths = _paths(data)
        if not paths:
            break
        path = paths[pos % len(paths)]
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        if kind == "replace":
            parent[path[-1]] = value
        elif kind == "delete":
            del parent[path[-1]]
        else:
            target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else parent
            target[name] = value
    try:
        text = tomli_w.dumps(data)
    except (TypeError, ValueError):
        return  # not representable in TOML (e.g. a list of mixed tables and values)
    path = tmp_path_factory.mktemp("structural") / "scene.toml"
    path.write_text(text)
    load_checked(path)


def test_the_mutations_reach_the_checks(tmp_path):
    """The seeds load, and typical mutations are refused with the key named (the fuzzers
    above explore around files that do load)."""
    for p in SHIPPED:
        try:
            load_scene(p)
        except SceneError as exc:  # a replay of the shared flight record, where shared/ is absent
            assert "real_flights" in str(exc) and "no such file" in str(exc), exc
            assert not (REPO.parent / "shared" / "data" / "real_flights").is_dir()
    base = scene_table(odr_hz=1000.0)
    for key, value, named in [(("rig", "sampling"), math.inf, "sampling"), (("duration_s",), "10", "duration_s"),
                              (("rig", "radius_m"), [1.0, 2.0], "radius_m"), (("motion", "kind"), "warp", "kind")]:
        d = json.loads(json.dumps(base))
        parent = d
        for k in key[:-1]:
            parent = parent[k]
        parent[key[-1]] = value
        path = tmp_path / "s.toml"
        path.write_text(tomli_w.dumps(d))
        with pytest.raises(SceneError, match=named):
            load_scene(path)
