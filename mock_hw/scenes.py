"""A scene for the emulator: the model's scene plus an optional `[faults]` table, which the
emulator reads itself (the model's loader knows nothing of links)."""
from __future__ import annotations

from pathlib import Path

from mock_hw.model.scene import Scene
from mock_hw.model.scene_loader import read_scene_toml, scene_from_dict

from .faults import FaultConfig

FAULTS_TABLE = "faults"


def load_mock_scene(path) -> tuple[Scene, FaultConfig]:
    """The scene and its `[faults]` (defaults if absent); SceneError/UserError name the file and key."""
    file = str(path)
    data = read_scene_toml(path)
    table = data.pop(FAULTS_TABLE, {})
    faults = FaultConfig.from_table(table, file)
    return scene_from_dict(data, file, Path(path).resolve().parent), faults
