"""Scenes: the Mitsuba XML subset, meshes (OBJ, PLY, built-in shapes) and the flat arrays.

``load_scene(path)`` returns a :class:`Scene` (see :mod:`renderer.scene.model`);
``renderer.scene.builtin`` locates the scenes shipped with the package.
"""

from .errors import SceneError
from .loader import load_scene, parse_scene
from .model import Scene

__all__ = ["Scene", "SceneError", "load_scene", "parse_scene"]
