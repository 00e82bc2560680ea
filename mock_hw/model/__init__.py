"""Physics model of the rig: motion sources, discs and encoders, accelerometer errors, rigid-body
kinematics, sampling, scenes (TOML) and the `Simulator` that ties them together."""
from .scene import Scene
from .scene_loader import load_scene
from .simulator import SimBlock, Simulator

__all__ = ["Scene", "SimBlock", "Simulator", "load_scene"]
