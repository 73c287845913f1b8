"""Triangles as surfaces: points and normals from barycentrics, areas, uniform sampling.

A surface point is described by the triangle index and the barycentrics ``(b1, b2)`` of
its second and third vertex (the first has ``1 - b1 - b2``), exactly what the ray
intersector returns. ``n_g`` follows the winding (counter-clockwise seen from the front);
``n_s`` interpolates the vertex normals. Functions take the mesh arrays of
:class:`renderer.scene.model.Mesh` directly.
"""

from __future__ import annotations

import math

from . import vec
from .jit import jit_inline, jit_noalloc


@jit_noalloc
def triangle_vertices(positions, triangles, tri):
    """The three corner positions of triangle ``tri``."""
    i0, i1, i2 = triangles[tri, 0], triangles[tri, 1], triangles[tri, 2]
    return vec.row(positions, i0), vec.row(positions, i1), vec.row(positions, i2)


@jit_noalloc
def triangle_area(positions, triangles, tri):
    """Area of triangle ``tri``."""
    p0, p1, p2 = triangle_vertices(positions, triangles, tri)
    return 0.5 * vec.length(vec.cross(vec.sub(p1, p0), vec.sub(p2, p0)))


@jit_inline
def surface_point(positions, normals, triangles, tri, b1, b2):
    """Position, geometric normal ``n_g`` and shading normal ``n_s`` at barycentrics (b1, b2).

    The shading normal is the normalised barycentric blend of the vertex normals; when it
    degenerates (opposite vertex normals) the geometric normal stands in.
    """
    i0, i1, i2 = triangles[tri, 0], triangles[tri, 1], triangles[tri, 2]
    return corner_blend(vec.row(positions, i0), vec.row(positions, i1), vec.row(positions, i2),
                        vec.row(normals, i0), vec.row(normals, i1), vec.row(normals, i2), b1, b2)


@jit_inline
def corner_blend(p0, p1, p2, m0, m1, m2, b1, b2):
    """:func:`surface_point` from the corners' positions ``p0..p2`` and normals ``m0..m2``
    (for callers that have gathered them already, e.g. a batch of hits)."""
    b0 = 1.0 - b1 - b2
    p = (
        b0 * p0[0] + b1 * p1[0] + b2 * p2[0],
        b0 * p0[1] + b1 * p1[1] + b2 * p2[1],
        b0 * p0[2] + b1 * p1[2] + b2 * p2[2],
    )
    n_g = vec.normalize(vec.cross(vec.sub(p1, p0), vec.sub(p2, p0)))
    n_s = vec.normalize(
        (
            b0 * m0[0] + b1 * m1[0] + b2 * m2[0],
            b0 * m0[1] + b1 * m1[1] + b2 * m2[1],
            b0 * m0[2] + b1 * m1[2] + b2 * m2[2],
        )
    )
    if vec.is_black(n_s):
        n_s = n_g
    return p, n_g, n_s


@jit_noalloc
def sample_triangle_barycentrics(u1, u2):
    """Barycentrics (b1, b2) uniform in area over a triangle, from two uniforms."""
    r = math.sqrt(u1)
    return r * (1.0 - u2), r * u2


@jit_noalloc
def offset_origin(p, n_g, w):
    """``p`` pushed off its surface along ``n_g`` to the side ``w`` leaves to.

    The offset scales with the coordinates' magnitude so that a ray spawned at ``p`` does
    not hit its own triangle again through rounding (no self-intersection).
    """
    magnitude = 1.0 + max(abs(p[0]), max(abs(p[1]), abs(p[2])))
    eps = 1e-7 * magnitude
    if vec.dot(w, n_g) < 0.0:
        eps = -eps
    return vec.madd(p, n_g, eps)
