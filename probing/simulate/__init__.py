"""The simulated lab: scenes as data, exact photon generation, detector effects."""

from .deadtime import apply_dead_time
from .generate import simulate
from .scene import Detector, Scene, load_scene, scene_from_dict

__all__ = ["Detector", "Scene", "apply_dead_time", "load_scene", "scene_from_dict", "simulate"]
