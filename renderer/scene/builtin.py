"""The scenes shipped inside the package, with their Mitsuba 3 reference images.

Each lives in ``renderer/scenes/<name>/`` as ``scene.xml`` (plus ``meshes/``),
``reference.npy`` (float32 [H, W, 3] linear RGB, row 0 at the top) and ``meta.json`` (how
the reference was rendered). ``cornell-box`` is the default scene of ``renderer render``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .loader import load_scene
from .model import Scene

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
NAMES = ("cornell-box", "cornell-glossy", "cornell-caustic", "room")
DEFAULT = "cornell-box"


def _folder(name: str) -> Path:
    if name not in NAMES:
        raise ValueError(f"unknown built-in scene '{name}'; the built-in scenes are {', '.join(NAMES)}")
    return SCENES_DIR / name


def scene_path(name: str = DEFAULT) -> Path:
    """The ``scene.xml`` of a built-in scene."""
    return _folder(name) / "scene.xml"


def load_builtin(name: str = DEFAULT) -> Scene:
    """A built-in scene, loaded."""
    return load_scene(scene_path(name))


def reference(name: str = DEFAULT) -> np.ndarray:
    """Mitsuba 3's reference image of a built-in scene, float32 [H, W, 3]."""
    return np.load(_folder(name) / "reference.npy")


def meta(name: str = DEFAULT) -> dict:
    """How the reference was rendered (spp, seconds, noise estimate, ...)."""
    return json.loads((_folder(name) / "meta.json").read_text())
