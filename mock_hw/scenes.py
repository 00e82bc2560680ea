"""A scene for the emulator: the model's scene plus an optional `[faults]` table, which the
emulator reads itself (the model's loader knows nothing of links)."""
from __future__ import annotations

import tomllib
from pathlib import Path

from mock_hw.model.scene import Scene
from mock_hw.model.scene_loader import scene_from_dict
from rigcore.errors import SceneError

from .faults import FaultConfig

FAULTS_TABLE = "faults"


def load_mock_scene(path) -> tuple[Scene, FaultConfig]:
    """The scene and its `[faults]` (defaults if absent); SceneError/UserError name the file and key."""
    file = str(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise SceneError(f"{file}: cannot read scene: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{file}: invalid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise SceneError(f"{file}: invalid TOML: not UTF-8 text ({e.reason} at byte {e.start})") from None
    table = data.pop(FAULTS_TABLE, {})
    if not isinstance(table, dict):
        raise SceneError(f"{file}: {FAULTS_TABLE}: expected a table, got {type(table).__name__}")
    faults = FaultConfig.from_table(table, file)
    return scene_from_dict(data, file, Path(path).resolve().parent), faults
