"""The scene as flat arrays: the one contract between the scene loader and the kernels.

The loader (``renderer.scene.loader``) turns a Mitsuba XML file into a :class:`Scene`;
every numba kernel reads only these arrays. Units and frames are world space; all
floating arrays are ``float64`` and contiguous, integer arrays ``int32``.

Vocabulary used across the renderer:

* ``n_g`` geometric normal (from the triangle winding, counter-clockwise seen from the
  front), ``n_s`` shading normal (interpolated vertex normals, normalised). BSDFs and
  emitters are evaluated in the shading frame.
* ``pdf_w`` a density per unit solid angle, ``pdf_a`` per unit area.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Material tags: the closed list the BSDF kernels dispatch over.
DIFFUSE = 0
CONDUCTOR = 1  # ideal mirror (delta lobe)
ROUGH_CONDUCTOR = 2  # GGX, Fresnel = 1
BLEND = 3  # (1 - weight) * first + weight * second, children are leaves

MATERIAL_NAMES = {DIFFUSE: "diffuse", CONDUCTOR: "conductor", ROUGH_CONDUCTOR: "roughconductor", BLEND: "blendbsdf"}


class Mesh(NamedTuple):
    """All triangles of the scene, merged into one indexed mesh."""

    positions: np.ndarray  # [V, 3] float64
    normals: np.ndarray  # [V, 3] float64, unit shading normals per vertex
    triangles: np.ndarray  # [T, 3] int32 vertex indices, CCW seen from the front
    material: np.ndarray  # [T] int32 index into Materials
    emitter: np.ndarray  # [T] int32 index into Emitters, -1 for none
    shape: np.ndarray  # [T] int32 index of the XML shape the triangle came from


class Materials(NamedTuple):
    """Flattened BSDF table; ``BLEND`` rows point at two leaf rows (never at a blend)."""

    kind: np.ndarray  # [M] int32, one of the tags above
    reflectance: np.ndarray  # [M, 3] float64: diffuse reflectance or specular_reflectance
    alpha: np.ndarray  # [M] float64 GGX alpha (used as is), 0 otherwise
    weight: np.ndarray  # [M] float64 blend weight of the second child, 0 otherwise
    children: np.ndarray  # [M, 2] int32 leaf rows of a blend, -1 otherwise
    twosided: np.ndarray  # [M] int32, 1 when wrapped in ``twosided``


class Emitters(NamedTuple):
    """One-sided area emitters with constant radiance."""

    radiance: np.ndarray  # [E, 3] float64, W / (m^2 sr)


class Camera(NamedTuple):
    """Perspective pinhole camera, Mitsuba's ``lookat`` frame (see docs/conventions.md)."""

    origin: np.ndarray  # [3]
    left: np.ndarray  # [3] unit, cross(up, dir): image column 0 side
    up: np.ndarray  # [3] unit, up' = cross(dir, left)
    direction: np.ndarray  # [3] unit view direction
    fov_x: float  # full horizontal field of view, radians
    width: int
    height: int
    near_clip: float


class Scene(NamedTuple):
    """A loaded scene: geometry, materials, emitters, camera and integrator settings."""

    mesh: Mesh
    materials: Materials
    emitters: Emitters
    camera: Camera
    max_depth: int  # -1 for unbounded
    rr_depth: int  # Russian roulette starts at this depth (Mitsuba: 5)
    name: str  # the file or built-in name, for messages
    material_names: tuple[str, ...]  # the XML id (or a generated label) of each material row
    shape_names: tuple[str, ...]  # the XML id (or a generated label) of each shape
