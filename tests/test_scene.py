"""Scene files: the documented example loads and runs as written; the shipped scenes load; bad
scenes raise SceneError with a one-line message naming the file and the key."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mock_hw.model import Simulator, load_scene
from rigcore.errors import SceneError, UserError

SCENES = Path(__file__).resolve().parents[1] / "scenes"
SHARED_CSV = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_flights" / "px4_sample_auav_x21_250hz.csv"

EXAMPLE = """\
duration_s = 60.0
seed = 1
[rig]
disc_rate_rad_s = 100.0
radius_m = 0.005
sampling = "quarter-turn"      # or a number: samples per second
[motion]
kind = "quadcopter"            # static | constant | sines | quadcopter | replay
# file = "flight.csv"          # replay only; relative to the scene file
# axes = "FRD"                 # replay only
[sensor.x]                     # the accelerometer on the disc about body X
bias_m_s2 = 0.2
drift_m_s3 = 0.002
noise_var_m2_s4 = 0.01
[sensor.y]
bias_m_s2 = -0.5
drift_m_s3 = 0.005
noise_var_m2_s4 = 0.01
[sensor.z]
bias_m_s2 = 0.5
drift_m_s3 = 0.003
noise_var_m2_s4 = 0.01
"""


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_example_loads_and_runs_to_its_duration(tmp_path):
    scene = load_scene(write(tmp_path, EXAMPLE))
    assert scene.duration_s == 60.0 and scene.seed == 1 and scene.rig.quarter_turn
    assert [s.bias_m_s2 for s in scene.sensors] == [0.2, -0.5, 0.5]
    assert [s.drift_m_s3 for s in scene.sensors] == [0.002, 0.005, 0.003]
    sim = Simulator(scene)
    block = sim.next_block(10**6)
    assert sim.done
    # quarter-turn at 100 rad/s: one sample every pi/200 s, all before the duration
    assert len(block) == int(60.0 / (np.pi / 200)) + 1
    assert block.samples.t_s[-1] < 60.0
    assert sim.rig_info().odr_hz == 0.0
    json.dumps(scene.to_dict())


def test_overrides_change_duration_and_seed_only(tmp_path):
    scene = load_scene(write(tmp_path, EXAMPLE))
    short = scene.with_overrides(duration_s=2.0, seed=9)
    assert (short.duration_s, short.seed) == (2.0, 9)
    assert short.rig == scene.rig and short.sensors == scene.sensors
    assert scene.with_overrides() == scene
    with pytest.raises(SceneError, match="duration_s"):
        scene.with_overrides(duration_s=-1.0)


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenes_load_and_run(path):
    if "replay" in path.read_text() and not SHARED_CSV.is_file():
        pytest.skip(f"shared flight record not present: {SHARED_CSV}")
    scene = load_scene(path).with_overrides(duration_s=0.5)
    block = Simulator(scene).next_until(0.5)
    assert len(block) > 0
    assert np.all(np.isfinite(block.samples.accel_m_s2))
    json.dumps(scene.to_dict())


def bad(tmp_path, text, key, fragment=""):
    p = write(tmp_path, text)
    with pytest.raises(SceneError) as e:
        load_scene(p)
    msg = str(e.value)
    assert isinstance(e.value, UserError)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: "), msg
    assert key in msg, msg
    assert fragment in msg, msg
    return msg


def test_unknown_key_is_named(tmp_path):
    bad(tmp_path, EXAMPLE.replace("bias_m_s2 = -0.5", "bias_m_s2 = -0.5\nbais_m_s2 = 1.0"),
        "[sensor.y] bais_m_s2", "unknown key")
    bad(tmp_path, EXAMPLE + "\n[sensor.w]\nbias_m_s2 = 1.0\n", "[sensor] w", "unknown key")
    bad(tmp_path, "colour = 3\n" + EXAMPLE, "colour", "unknown key")


def test_wrong_type_is_named(tmp_path):
    msg = bad(tmp_path, EXAMPLE.replace("bias_m_s2 = -0.5", 'bias_m_s2 = "abc"'), "[sensor.y] bias_m_s2")
    assert msg.endswith('[sensor.y] bias_m_s2: expected a number, got "abc"')
    bad(tmp_path, EXAMPLE.replace("seed = 1", "seed = 1.5"), "seed", "integer")
    bad(tmp_path, EXAMPLE.replace('sampling = "quarter-turn"', 'sampling = "often"'), "[rig] sampling")


def test_missing_replay_file_is_named(tmp_path):
    text = EXAMPLE.replace('kind = "quadcopter"', 'kind = "replay"\nfile = "nowhere.csv"\naxes = "FRD"')
    bad(tmp_path, text, "[motion] file", "nowhere.csv")


def test_negative_radius_is_named(tmp_path):
    bad(tmp_path, EXAMPLE.replace("radius_m = 0.005", "radius_m = -0.005"), "[rig] radius_m", "> 0")
    bad(tmp_path, EXAMPLE + "\n[disc.z]\nradius_m = -1.0\n", "[disc.z] radius_m", "> 0")


def test_other_mistakes_are_named(tmp_path):
    bad(tmp_path, EXAMPLE.replace("duration_s = 60.0\n", ""), "duration_s", "missing")
    bad(tmp_path, EXAMPLE.replace("disc_rate_rad_s = 100.0", "disc_rate_rad_s = 500.0"),
        "[rig] disc_rate_rad_s", "max_rate_rad_s")
    bad(tmp_path, EXAMPLE.replace("noise_var_m2_s4 = 0.01\n[sensor.y]", "noise_density_m_s2_rthz = 1e-4\n[sensor.y]"),
        "[sensor.x] noise_density_m_s2_rthz")
    bad(tmp_path, EXAMPLE.replace('kind = "quadcopter"', 'kind = "helicopter"'), "[motion] kind")
    bad(tmp_path, EXAMPLE.replace('kind = "quadcopter"', 'kind = "static"\ntilt_rad = 0.1'),
        "[motion] tilt_rad", "unknown key")
    bad(tmp_path, EXAMPLE + "\n[rig]\n", "", "invalid TOML")
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "absent.toml")


def test_replay_csv_problems_and_span(tmp_path):
    csv = tmp_path / "flight.csv"
    csv.write_text("t_s,ax,ay,az,gx,gy,gz\n" + "".join(f"{0.01 * i},0,0,-9.8,0,0,0\n" for i in range(101)))
    replay = EXAMPLE.replace('kind = "quadcopter"', 'kind = "replay"\nfile = "flight.csv"\naxes = "FRD"')
    bad(tmp_path, replay, "[motion] file", "covers 1 s")
    scene = load_scene(write(tmp_path, replay.replace("duration_s = 60.0", "duration_s = 1.0")))
    assert scene.motion.span_s == pytest.approx(1.0)
    with pytest.raises(SceneError, match="covers"):
        scene.with_overrides(duration_s=2.0)
    csv.write_text("time,ax,ay,az,gx,gy,gz\n0,0,0,0,0,0,0\n")
    bad(tmp_path, replay, "[motion] file", "header")
