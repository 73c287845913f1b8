"""The scene as the kernels see it: one nested NamedTuple of arrays.

:func:`prepare_scene` turns a :class:`renderer.scene.model.Scene` into a
:class:`KernelScene` (building the BVH and the light tables) once; every kernel takes that
tuple as its first argument, so adding a field does not change kernel signatures.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from renderer.scene.model import BLEND, CONDUCTOR, DIFFUSE, ROUGH_CONDUCTOR, Mesh, Scene

from .bvh import BVH, build_bvh
from .camera import CameraData, camera_data
from .lights import Lights, build_lights
from .materials import material_table


class EmitterData(NamedTuple):
    """Emitter table (a NamedTuple of arrays, like the model's, for numba)."""

    radiance: np.ndarray  # [E, 3]


class KernelScene(NamedTuple):
    """Everything a kernel reads: mesh, materials, emitters, BVH, light tables, camera."""

    mesh: Mesh
    materials: np.ndarray  # [M, 9] material table (renderer.kernels.materials)
    emitters: EmitterData
    bvh: BVH
    lights: Lights
    camera: CameraData
    max_depth: int  # maximum number of path segments, -1 for unbounded
    rr_depth: int  # Russian roulette from this depth on


def _check_scene(scene: Scene) -> None:
    mesh, mats = scene.mesh, scene.materials
    n_tris, n_mats = len(mesh.triangles), len(mats.kind)
    n_emitters = len(scene.emitters.radiance)
    where = f"scene {scene.name!r}"
    if n_tris == 0:
        raise ValueError(f"{where}: the mesh has no triangles")
    if mesh.normals.shape != mesh.positions.shape:
        raise ValueError(f"{where}: mesh.normals must have the shape of mesh.positions {mesh.positions.shape}")
    for field in ("material", "emitter", "shape"):
        if getattr(mesh, field).shape != (n_tris,):
            raise ValueError(f"{where}: mesh.{field} must have shape ({n_tris},)")
    if mesh.material.min() < 0 or mesh.material.max() >= n_mats:
        raise ValueError(f"{where}: mesh.material holds an index outside 0..{n_mats - 1}")
    if mesh.emitter.max() >= n_emitters or mesh.emitter.min() < -1:
        raise ValueError(f"{where}: mesh.emitter holds an index outside -1..{n_emitters - 1}")
    radiance = np.asarray(scene.emitters.radiance, dtype=np.float64)
    if not np.isfinite(radiance).all() or (radiance < 0).any():
        raise ValueError(f"{where}: emitter radiance must be finite and non-negative")
    reflectance = np.asarray(mats.reflectance, dtype=np.float64)
    if not np.isfinite(reflectance).all() or (reflectance < 0).any():
        raise ValueError(f"{where}: material reflectance must be finite and non-negative")
    known = (DIFFUSE, CONDUCTOR, ROUGH_CONDUCTOR, BLEND)
    for m in range(n_mats):
        if mats.kind[m] not in known:
            raise ValueError(f"{where}: material {m} has unknown kind tag {mats.kind[m]}")
        if mats.kind[m] == ROUGH_CONDUCTOR and not 0.0 < mats.alpha[m] < np.inf:
            raise ValueError(f"{where}: roughconductor material {m} needs alpha > 0, got {mats.alpha[m]}")
        if mats.kind[m] == BLEND:
            for c in mats.children[m]:
                if not 0 <= c < n_mats or mats.kind[c] == BLEND:
                    raise ValueError(f"{where}: blend material {m} must point at two leaf materials")
            if not 0.0 <= mats.weight[m] <= 1.0:
                raise ValueError(f"{where}: blend material {m} weight must lie in [0, 1]")


def prepare_scene(scene: Scene) -> tuple[KernelScene, float]:
    """Kernel tables of ``scene`` and the seconds spent building the BVH.

    The BVH builder is compiled (or loaded from numba's cache) on a one-triangle mesh
    first, so the seconds reported are those of the build alone.
    """
    _check_scene(scene)
    mesh = Mesh(
        np.ascontiguousarray(scene.mesh.positions, dtype=np.float64),
        np.ascontiguousarray(scene.mesh.normals, dtype=np.float64),
        np.ascontiguousarray(scene.mesh.triangles, dtype=np.int32),
        np.ascontiguousarray(scene.mesh.material, dtype=np.int32),
        np.ascontiguousarray(scene.mesh.emitter, dtype=np.int32),
        np.ascontiguousarray(scene.mesh.shape, dtype=np.int32),
    )
    materials = material_table(scene.materials)
    radiance = np.ascontiguousarray(scene.emitters.radiance, dtype=np.float64).reshape(-1, 3)
    build_bvh(mesh.positions[:3], np.zeros((1, 3), dtype=np.int32))
    start = time.perf_counter()
    bvh = build_bvh(mesh.positions, mesh.triangles)
    build_seconds = time.perf_counter() - start
    lights = build_lights(mesh.positions, mesh.triangles, mesh.emitter, radiance)
    kernel_scene = KernelScene(mesh, materials, EmitterData(radiance), bvh, lights, camera_data(scene.camera),
                               int(scene.max_depth), int(scene.rr_depth))
    return kernel_scene, build_seconds
