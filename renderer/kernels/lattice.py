"""The regular lattice that splits one triangle into ``n * n`` congruent patches.

Cutting each edge of a triangle into ``n`` equal parts and joining the cut points by
lines parallel to the edges gives a lattice of ``(n + 1)(n + 2) / 2`` vertices and
``n^2`` sub-triangles, all similar to the parent and of area ``area / n^2``. A point
with barycentrics ``(b1, b2)`` (the weights of the second and third corner, as the ray
intersector returns them) lies in cell ``(i, j) = (floor(n b1), floor(n b2))``; the cell
is split by its diagonal into an *up* triangle (fractional parts ``f1 + f2 < 1``) and a
*down* one. So a hit on the parent finds its patch in O(1): the ray-bundle lines are
traced against the scene's own triangles, never against the patches.

Numbering (local to one parent triangle):

* lattice vertex ``(i, j)``, ``i + j <= n``, is ``i (n + 1) - i (i - 1) / 2 + j``;
* cell row ``i`` holds ``n - i`` up and ``n - i - 1`` down triangles; up ``(i, j)`` is
  ``2 n i - i^2 + 2 j`` and down ``(i, j)`` is that plus one.
"""

from __future__ import annotations

import math

from .jit import jit


@jit
def lattice_vertex(n, i, j):
    """Local index of lattice vertex ``(i, j)`` of an ``n``-lattice."""
    return i * (n + 1) - (i * (i - 1)) // 2 + j


@jit
def lattice_patch(n, i, j, down):
    """Local index of the up (``down = 0``) or down (``down = 1``) patch of cell ``(i, j)``."""
    return 2 * n * i - i * i + 2 * j + down


@jit
def patch_corners(n, i, j, down):
    """Local lattice-vertex indices of the three corners of a patch, counter-clockwise."""
    if down == 0:
        return lattice_vertex(n, i, j), lattice_vertex(n, i + 1, j), lattice_vertex(n, i, j + 1)
    return lattice_vertex(n, i + 1, j + 1), lattice_vertex(n, i, j + 1), lattice_vertex(n, i + 1, j)


@jit
def locate(n, b1, b2):
    """Patch of the point with barycentrics ``(b1, b2)`` and its weights on the patch corners.

    Returns ``(local_patch, c0, c1, c2, w0, w1, w2)``: the corners as in
    :func:`patch_corners` and the point's barycentric weights on them (they sum to one),
    which is what Gouraud interpolation over the patch needs.
    """
    x = min(max(b1, 0.0), 1.0) * n
    y = min(max(b2, 0.0), 1.0) * n
    i = min(int(math.floor(x)), n - 1)
    j = min(int(math.floor(y)), n - 1 - i)
    f1 = x - i
    f2 = y - j
    down = 0
    if f1 + f2 > 1.0 and i + j <= n - 2:
        down = 1
    c0, c1, c2 = patch_corners(n, i, j, down)
    if down == 0:
        return lattice_patch(n, i, j, 0), c0, c1, c2, 1.0 - f1 - f2, f1, f2
    return lattice_patch(n, i, j, 1), c0, c1, c2, f1 + f2 - 1.0, 1.0 - f1, 1.0 - f2
