"""Eye rays carried through ideal mirrors: how the ray bundles see a mirror.

Ray bundles draw global directions, so their density of a path that reflects off an ideal
mirror is zero, and their image of a mirror would be black. Where mirrors are the first
thing the eye sees, though, the reflection is deterministic: the eye's ray goes on along the
mirror direction to the first surface that is not a mirror, and the ray bundles gather there,
with the mirrors' reflectance times what they gather (the two-pass split of view-dependent
specular reflection, traced from the eye, and the rest, by the global method). The
combined renderer's BDPT classifies its paths the same way: the leading mirror vertices of a
camera walk (:func:`leading_mirrors`) are left out of its path classes
(:mod:`renderer.kernels.combined`), so that both techniques can make those paths and the
weights apply to them.

A *mirror* here is a surface whose every lobe is an ideal mirror (a ``conductor``) and that
emits nothing; a blend with a mirror lobe is not followed. A chain of more than
:data:`MAX_MIRRORS` mirrors is cut, on both sides of the split alike.
"""

from __future__ import annotations

import numpy as np

from renderer.scene.model import CONDUCTOR

from . import vec
from .bdpt_walk import TRI
from .bsdf import bsdf_sample
from .bvh import closest_hit
from .frame import frame_from_normal, to_local, to_world
from .geometry import offset_origin, surface_point
from .jit import jit_noalloc
from .materials import kind_of

MAX_MIRRORS = 8  # mirror reflections an eye ray is carried through, at most


@jit_noalloc
def is_mirror(scene, tri):
    """Whether triangle ``tri`` is a followed mirror: every lobe an ideal mirror, no emission."""
    return kind_of(scene.materials, scene.mesh.material[tri]) == CONDUCTOR and scene.mesh.emitter[tri] < 0


@jit_noalloc
def through_mirrors(scene, o, d, stack, follow):
    """The closest hit along ``(o, d)``, carried on through mirrors when ``follow``.

    Returns ``(tri, b1, b2, d, throughput)``: the hit triangle (-1 for nothing: the ray left
    the scene, a mirror reflected nothing towards it, or the chain was longer than
    :data:`MAX_MIRRORS`), its barycentrics, the direction that arrived there and the mirrors'
    reflectance product (RGB). The reflection is the BDPT camera walk's own
    (:func:`renderer.kernels.bsdf.bsdf_sample` in the shading frame, the origin offset alike).
    """
    mesh = scene.mesh
    throughput = (1.0, 1.0, 1.0)
    mirrors = 0
    while True:
        tri, _, b1, b2 = closest_hit(scene.bvh, o, d, 0.0, np.inf, stack)
        if tri < 0 or not follow or not is_mirror(scene, tri):
            return tri, b1, b2, d, throughput
        if mirrors == MAX_MIRRORS:
            return -1, 0.0, 0.0, d, throughput
        x, n_g, n_s = surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
        frame = frame_from_normal(n_s)
        wo, weight, _, _ = bsdf_sample(scene.materials, mesh.material[tri], to_local(frame, vec.neg(d)), 0.0, 0.0,
                                       0.0)
        if vec.is_black(weight):
            return -1, 0.0, 0.0, d, throughput
        throughput = vec.mul(throughput, weight)
        mirrors += 1
        d = to_world(frame, wo)
        o = offset_origin(x, n_g, d)


@jit_noalloc
def leading_mirrors(scene, verts, n):
    """How many of camera vertices ``1 .. n - 1`` lead the walk as mirrors (:func:`is_mirror`).

    0 when the run is longer than :data:`MAX_MIRRORS` (the ray bundles' chain is cut there).
    """
    k = 1
    while k < n and is_mirror(scene, int(verts[k, TRI])):
        k += 1
    run = k - 1
    return run if run <= MAX_MIRRORS else 0
