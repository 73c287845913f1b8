"""Area lights: pick an emitting triangle by power, a point on it by area.

A triangle of emitter ``e`` with area ``A_k`` is chosen with probability proportional to
its power ``A_k * pi * mean(radiance_e)`` (what a diffuse emitter radiates), then a point
uniformly on it, so the area density of a light sample at a point of triangle ``k`` is
``pdf_a = P(k) / A_k`` -- stored per mesh triangle in :attr:`Lights.tri_pdf_a` so that an
emitter hit by a BSDF-sampled ray looks up the density NEE would have had (for MIS).

Emission is one-sided: ``Le(x, w) = radiance`` if ``dot(n_s, w) > 0`` else 0, with ``n_s``
the shading normal (the face normal for ``rectangle`` and ``cube``). Conversions between
area and solid angle use the geometric normal ``n_g``.

:func:`first_light_hit` asks whether a ray's first hit is on a light. A scene of a few
emitting triangles answers it without a closest-hit traversal: the ray is tested against
those triangles alone, and only when it meets one does a shadow ray check the way there.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import geometry, vec
from .bsdf import cosine_hemisphere
from .bvh import _hit_triangle, any_hit, closest_hit
from .frame import frame_from_normal, to_world
from .jit import jit_inline, jit_noalloc

FEW_LIGHT_TRIANGLES = 16  # up to this many emitting triangles, first_light_hit tests them alone


class Lights(NamedTuple):
    """The light-sampling tables of a scene."""

    tri: np.ndarray  # [K] int32 emitting triangles
    cdf: np.ndarray  # [K] float64 cumulative selection probabilities, cdf[-1] = 1
    tri_pdf_a: np.ndarray  # [T] float64 area density of light sampling on each mesh triangle
    total_power: float  # sum of triangle powers (W, RGB mean), 0 without emitters
    tri_vertex: np.ndarray  # [K, 9] float64 rows (v0, e1 = v1 - v0, e2 = v2 - v0) of ``tri``, as the BVH's


def build_lights(positions, triangles, emitter, radiance) -> Lights:
    """Tables for sampling the emitting triangles of a mesh by power."""
    emitting = np.flatnonzero(emitter >= 0).astype(np.int32)
    p0 = positions[triangles[emitting, 0]]
    area = 0.5 * np.linalg.norm(np.cross(positions[triangles[emitting, 1]] - p0,
                                         positions[triangles[emitting, 2]] - p0), axis=1)
    power = area * math.pi * radiance[emitter[emitting]].mean(axis=1) if len(emitting) else np.zeros(0)
    keep = power > 0.0
    emitting, area, power = emitting[keep], area[keep], power[keep]
    total = float(power.sum())
    tri_pdf_a = np.zeros(len(triangles))
    if total > 0.0:
        probability = power / total
        cdf = np.cumsum(probability)
        cdf[-1] = 1.0
        tri_pdf_a[emitting] = probability / area
    else:
        cdf = np.zeros(0)
    corners = positions[triangles[emitting]]  # [K, 3 corners, 3]
    tri_vertex = np.concatenate([corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]], axis=1)
    return Lights(np.ascontiguousarray(emitting, dtype=np.int32), np.ascontiguousarray(cdf), tri_pdf_a, total,
                  np.ascontiguousarray(tri_vertex, dtype=np.float64).reshape(len(emitting), 9))


@jit_inline
def _select(cdf, u):
    lo, hi = 0, cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[mid] > u:
            hi = mid
        else:
            lo = mid + 1
    return lo


@jit_inline
def emitted(radiance, emitter_index, n_s, w):
    """Radiance leaving an emitter point towards ``w`` (one-sided about ``n_s``)."""
    if emitter_index < 0 or vec.dot(n_s, w) <= 0.0:
        return (0.0, 0.0, 0.0)
    return vec.row(radiance, emitter_index)


@jit_inline
def sample_light_point(scene, u_select, u1, u2):
    """A point on the lights: ``(tri, p, n_g, n_s, pdf_a)``; tri = -1 when the scene has none."""
    lights = scene.lights
    if lights.tri.shape[0] == 0:
        zero = (0.0, 0.0, 0.0)
        return -1, zero, zero, zero, 0.0
    tri = lights.tri[_select(lights.cdf, u_select)]
    b1, b2 = geometry.sample_triangle_barycentrics(u1, u2)
    mesh = scene.mesh
    p, n_g, n_s = geometry.surface_point(mesh.positions, mesh.normals, mesh.triangles, tri, b1, b2)
    return tri, p, n_g, n_s, lights.tri_pdf_a[tri]


@jit_noalloc
def first_light_hit(scene, o, d, stack):
    """The first hit of the ray ``o + t d`` (t > 0) if it lies on a light, ``(tri, t, b1, b2)``; else tri = -1.

    A light is a triangle of ``scene.lights.tri``. With at most :data:`FEW_LIGHT_TRIANGLES`
    of them the ray is tested against them alone (the BVH's triangle test, so ``t`` and the
    barycentrics are the closest hit's), and a shadow ray up to the nearest one decides
    whether anything comes first; a ray that meets no light then costs no traversal. With
    more, it is the closest hit, kept when it lies on a light.
    """
    lights = scene.lights
    if lights.tri.shape[0] > FEW_LIGHT_TRIANGLES:
        tri, t, b1, b2 = closest_hit(scene.bvh, o, d, 0.0, np.inf, stack)
        if tri < 0 or lights.tri_pdf_a[tri] <= 0.0:
            return -1, np.inf, 0.0, 0.0
        return tri, t, b1, b2
    nearest, best_t, best_b1, best_b2 = -1, np.inf, 0.0, 0.0
    for k in range(lights.tri.shape[0]):
        t, b1, b2 = _hit_triangle(lights.tri_vertex, k, o, d, 0.0, best_t)
        if t < best_t:
            nearest, best_t, best_b1, best_b2 = k, t, b1, b2
    if nearest < 0 or any_hit(scene.bvh, o, d, 0.0, best_t, stack):
        return -1, np.inf, 0.0, 0.0
    return lights.tri[nearest], best_t, best_b1, best_b2


@jit_inline
def light_pdf_a(scene, tri):
    """Area density with which :func:`sample_light_point` picks a point of triangle ``tri``."""
    return scene.lights.tri_pdf_a[tri]


@jit_noalloc
def sample_emission(scene, u_select, u1, u2, u3, u4):
    """Start of a light path: ``(tri, p, n_g, n_s, w, Le, pdf_a, pdf_w)``.

    The point is chosen as in :func:`sample_light_point`, the direction ``w``
    cosine-weighted about ``n_s`` (``pdf_w = cos / pi``), so ``Le cos / (pdf_a pdf_w)`` is
    the power carried. tri = -1 when the scene has no lights.
    """
    tri, p, n_g, n_s, pdf_a = sample_light_point(scene, u_select, u1, u2)
    if tri < 0:
        zero = (0.0, 0.0, 0.0)
        return -1, zero, zero, zero, zero, zero, 0.0, 0.0
    local = cosine_hemisphere(u3, u4)
    w = to_world(frame_from_normal(n_s), local)
    le = emitted(scene.emitters.radiance, scene.mesh.emitter[tri], n_s, w)
    return tri, p, n_g, n_s, w, le, pdf_a, local[2] / math.pi


@jit_noalloc
def emission_pdf_w(n_s, w):
    """Solid-angle density of :func:`sample_emission`'s direction ``w`` at a point with ``n_s``."""
    c = vec.dot(n_s, w)
    return c / math.pi if c > 0.0 else 0.0
