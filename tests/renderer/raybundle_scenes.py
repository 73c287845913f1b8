"""Hand-made scenes of the ray-bundle tests: boxes of quads, the known-answer enclosure."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from renderer.scene.model import DIFFUSE, Camera, Emitters, Materials, Mesh, Scene
from tests.renderer.handmade import box_quads

ALBEDO = np.array([0.2, 0.3, 0.4])
LE = np.array([1.0, 0.5, 0.25])


def scene_of_quads(quad_groups, emitting, size=24):
    """A scene of quads; ``emitting[g]`` says whether group g emits LE. One diffuse material."""
    positions, normals, triangles, emitter, shape = [], [], [], [], []
    for g, quads in enumerate(quad_groups):
        for q in quads:
            base = len(positions)
            n = np.cross(q[1] - q[0], q[2] - q[0])
            positions += list(q)
            normals += [n / np.linalg.norm(n)] * 4
            triangles += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
            emitter += [0 if emitting[g] else -1] * 2
            shape += [g] * 2
    t = len(triangles)
    mesh = Mesh(np.array(positions, float), np.array(normals, float), np.array(triangles, np.int32),
                np.zeros(t, np.int32), np.array(emitter, np.int32), np.array(shape, np.int32))
    materials = Materials(np.array([DIFFUSE], np.int32), ALBEDO[None].copy(), np.zeros(1), np.zeros(1),
                          -np.ones((1, 2), np.int32), np.zeros(1, np.int32))
    camera = Camera(np.array([0.1, 0.2, 0.3]), np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0]),
                    math.radians(70.0), size, size, 0.01)
    return Scene(mesh, materials, Emitters(LE[None].copy()), camera, -1, 5, "enclosure", ("white",),
                 tuple(f"shape{g}" for g in range(len(quad_groups))))


def enclosure():
    """Closed box with inward normals, every face emitting: radiance LE / (1 - ALBEDO) everywhere."""
    return scene_of_quads([box_quads(1.0, inward=True)], [True])


def small_eye_enclosure():
    """The enclosure seen by an 8 x 8 camera with a 120-degree field of view (incoming-term tests)."""
    scene = enclosure()
    return scene._replace(camera=scene.camera._replace(width=8, height=8, fov_x=math.radians(120.0)))


# Expected incoming terms at the eye in the enclosure: per bounce E[w I_1] = (albedo / 2pi) I_1 and
# E[2pi w^2 I_2] = (2 albedo^2 / 3pi) I_2 over the uniform hemisphere.
ENCLOSURE_TERMS = np.stack([LE**2 / (1.0 - ALBEDO / (2.0 * math.pi)),
                            2.0 * math.pi * LE**2 / (1.0 - 2.0 * ALBEDO**2 / (3.0 * math.pi))])


@pytest.fixture
def one_thread():
    """Tiny workloads run faster on one thread (no fork-join per kernel); results do not change."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)
