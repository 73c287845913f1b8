"""Bounding volume hierarchy over triangles: binned SAH build and three traversals.

Build (Wald 2007, "On fast construction of SAH-based BVHs"): a node's triangles are
binned by centroid into ``N_BINS`` slabs along each axis; the split minimising the surface
area heuristic ``C = C_trav + sum_side A_side / A_node * n_side`` wins, unless keeping a
leaf is cheaper. Nodes are stored flat: children of a node are allocated as a pair, so an
interior node stores only its first child ``child`` (the second is ``child + 1``); a leaf
stores the first of its ``count`` triangles in BVH order. Triangles are re-stored in that
order as ``(v0, e1 = v1 - v0, e2 = v2 - v0)`` for the Moller-Trumbore test, and
``tri_index`` maps back to the mesh's triangle index.

Traversals take a scratch ``stack`` (int32, length >= ``STACK_SIZE``) so a caller can
allocate it once per pixel instead of once per ray:

* :func:`closest_hit` -- first hit on (t_min, t_max): ``(tri, t, b1, b2)``, tri = -1 if none;
* :func:`any_hit` -- whether anything blocks the open segment (shadow rays);
* :func:`all_hits` -- every hit along the line on (t_min, t_max), sorted by t.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import jit, jit_noalloc

N_BINS = 16
MAX_LEAF_SIZE = 8
STACK_SIZE = 128
_C_TRAVERSAL = 1.0  # cost of one node visit, in units of a triangle test


class BVH(NamedTuple):
    """Flattened BVH (see the module docstring for the layout)."""

    node_min: np.ndarray  # [N, 3] float64 box corners
    node_max: np.ndarray  # [N, 3]
    node_child: np.ndarray  # [N] int32: first child (interior) or first triangle (leaf)
    node_count: np.ndarray  # [N] int32: 0 for interior nodes, else the leaf's triangle count
    tri_v0: np.ndarray  # [T, 3] float64 in BVH order
    tri_e1: np.ndarray  # [T, 3]
    tri_e2: np.ndarray  # [T, 3]
    tri_index: np.ndarray  # [T] int32 mesh triangle index of BVH slot i


def build_bvh(positions: np.ndarray, triangles: np.ndarray) -> BVH:
    """Build the BVH of a triangle mesh (``positions`` [V, 3], ``triangles`` [T, 3])."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    triangles = np.ascontiguousarray(triangles, dtype=np.int32)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions: expected an array of shape [V, 3], got {positions.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise ValueError(f"triangles: expected a non-empty array of shape [T, 3], got {triangles.shape}")
    if triangles.min() < 0 or triangles.max() >= len(positions):
        raise ValueError("triangles: vertex index out of range of positions")
    return BVH(*_build(positions, triangles))


@jit
def _build(positions, triangles):
    n_tris = triangles.shape[0]
    v0 = np.empty((n_tris, 3))
    e1 = np.empty((n_tris, 3))
    e2 = np.empty((n_tris, 3))
    lo = np.empty((n_tris, 3))
    hi = np.empty((n_tris, 3))
    centroid = np.empty((n_tris, 3))
    for i in range(n_tris):
        for k in range(3):
            a = positions[triangles[i, 0], k]
            b = positions[triangles[i, 1], k]
            c = positions[triangles[i, 2], k]
            v0[i, k] = a
            e1[i, k] = b - a
            e2[i, k] = c - a
            lo[i, k] = min(a, min(b, c))
            hi[i, k] = max(a, max(b, c))
            centroid[i, k] = (a + b + c) / 3.0
    order = np.arange(n_tris).astype(np.int32)
    max_nodes = 2 * n_tris
    node_min = np.empty((max_nodes, 3))
    node_max = np.empty((max_nodes, 3))
    node_child = np.zeros(max_nodes, dtype=np.int32)
    node_count = np.zeros(max_nodes, dtype=np.int32)
    work_node = np.empty(max_nodes, dtype=np.int32)
    work_start = np.empty(max_nodes, dtype=np.int32)
    work_end = np.empty(max_nodes, dtype=np.int32)
    bin_lo = np.empty((N_BINS, 3))
    bin_hi = np.empty((N_BINS, 3))
    bin_n = np.empty(N_BINS, dtype=np.int64)
    right_area = np.empty(N_BINS)
    right_n = np.empty(N_BINS, dtype=np.int64)
    n_nodes = 1
    top = 0
    work_node[0], work_start[0], work_end[0] = 0, 0, n_tris
    while top >= 0:
        node, start, end = work_node[top], work_start[top], work_end[top]
        top -= 1
        count = end - start
        cmin = np.full(3, np.inf)
        cmax = np.full(3, -np.inf)
        for k in range(3):
            node_min[node, k] = np.inf
            node_max[node, k] = -np.inf
        for j in range(start, end):
            i = order[j]
            for k in range(3):
                node_min[node, k] = min(node_min[node, k], lo[i, k])
                node_max[node, k] = max(node_max[node, k], hi[i, k])
                cmin[k] = min(cmin[k], centroid[i, k])
                cmax[k] = max(cmax[k], centroid[i, k])
        best_cost, best_axis, best_bin = np.inf, -1, -1
        if count > 1:
            node_area = _half_area(node_min[node, 0], node_min[node, 1], node_min[node, 2],
                                   node_max[node, 0], node_max[node, 1], node_max[node, 2])
            for axis in range(3):
                extent = cmax[axis] - cmin[axis]
                if extent <= 0.0:
                    continue
                for b in range(N_BINS):
                    bin_n[b] = 0
                    for k in range(3):
                        bin_lo[b, k] = np.inf
                        bin_hi[b, k] = -np.inf
                for j in range(start, end):
                    i = order[j]
                    b = _bin_of(centroid[i, axis], cmin[axis], extent)
                    bin_n[b] += 1
                    for k in range(3):
                        bin_lo[b, k] = min(bin_lo[b, k], lo[i, k])
                        bin_hi[b, k] = max(bin_hi[b, k], hi[i, k])
                # sweep from the right: area and count of bins b..N_BINS-1
                rlo = np.full(3, np.inf)
                rhi = np.full(3, -np.inf)
                rn = 0
                for b in range(N_BINS - 1, 0, -1):
                    rn += bin_n[b]
                    for k in range(3):
                        rlo[k] = min(rlo[k], bin_lo[b, k])
                        rhi[k] = max(rhi[k], bin_hi[b, k])
                    right_n[b] = rn
                    right_area[b] = _half_area(rlo[0], rlo[1], rlo[2], rhi[0], rhi[1], rhi[2]) if rn > 0 else 0.0
                llo = np.full(3, np.inf)
                lhi = np.full(3, -np.inf)
                ln = 0
                for b in range(N_BINS - 1):  # split between bin b and b + 1
                    ln += bin_n[b]
                    for k in range(3):
                        llo[k] = min(llo[k], bin_lo[b, k])
                        lhi[k] = max(lhi[k], bin_hi[b, k])
                    if ln == 0 or right_n[b + 1] == 0:
                        continue
                    left_area = _half_area(llo[0], llo[1], llo[2], lhi[0], lhi[1], lhi[2])
                    cost = _C_TRAVERSAL + (left_area * ln + right_area[b + 1] * right_n[b + 1]) / node_area
                    if cost < best_cost:
                        best_cost, best_axis, best_bin = cost, axis, b
        make_leaf = best_axis < 0 or (count <= MAX_LEAF_SIZE and best_cost >= count)
        if make_leaf and count <= MAX_LEAF_SIZE:
            node_child[node] = start
            node_count[node] = count
            continue
        if best_axis < 0:
            mid = (start + end) // 2  # identical centroids: any split is as good
        else:
            extent = cmax[best_axis] - cmin[best_axis]
            i_lo, i_hi = start, end - 1
            while i_lo <= i_hi:
                if _bin_of(centroid[order[i_lo], best_axis], cmin[best_axis], extent) <= best_bin:
                    i_lo += 1
                else:
                    order[i_lo], order[i_hi] = order[i_hi], order[i_lo]
                    i_hi -= 1
            mid = i_lo
        left = n_nodes
        n_nodes += 2
        node_child[node] = left
        node_count[node] = 0
        top += 1
        work_node[top], work_start[top], work_end[top] = left + 1, mid, end
        top += 1
        work_node[top], work_start[top], work_end[top] = left, start, mid
    tri_v0 = np.empty((n_tris, 3))
    tri_e1 = np.empty((n_tris, 3))
    tri_e2 = np.empty((n_tris, 3))
    for j in range(n_tris):
        i = order[j]
        for k in range(3):
            tri_v0[j, k] = v0[i, k]
            tri_e1[j, k] = e1[i, k]
            tri_e2[j, k] = e2[i, k]
    return (node_min[:n_nodes].copy(), node_max[:n_nodes].copy(), node_child[:n_nodes].copy(),
            node_count[:n_nodes].copy(), tri_v0, tri_e1, tri_e2, order)


@jit_noalloc
def _half_area(x0, y0, z0, x1, y1, z1):
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
    return dx * dy + dy * dz + dz * dx


@jit_noalloc
def _bin_of(c, c_min, extent):
    b = int(N_BINS * (c - c_min) / extent)
    return min(max(b, 0), N_BINS - 1)


@jit_noalloc
def _hit_box(bvh, node, o, inv_d, t_min, t_max):
    """Entry distance of the ray into the node's box, or inf when it misses (slab test)."""
    t0, t1 = t_min, t_max
    for k in range(3):
        ta = (bvh.node_min[node, k] - o[k]) * inv_d[k]
        tb = (bvh.node_max[node, k] - o[k]) * inv_d[k]
        if ta > tb:
            ta, tb = tb, ta
        t0 = max(t0, ta)
        t1 = min(t1, tb)
        if t0 > t1:
            return np.inf
    return t0


@jit_noalloc
def _hit_triangle(bvh, j, o, d, t_min, t_max):
    """Moller-Trumbore test of BVH slot ``j``: ``(t, b1, b2)`` with t = inf on a miss."""
    e1x, e1y, e1z = bvh.tri_e1[j, 0], bvh.tri_e1[j, 1], bvh.tri_e1[j, 2]
    e2x, e2y, e2z = bvh.tri_e2[j, 0], bvh.tri_e2[j, 1], bvh.tri_e2[j, 2]
    px = d[1] * e2z - d[2] * e2y
    py = d[2] * e2x - d[0] * e2z
    pz = d[0] * e2y - d[1] * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return np.inf, 0.0, 0.0
    inv_det = 1.0 / det
    sx, sy, sz = o[0] - bvh.tri_v0[j, 0], o[1] - bvh.tri_v0[j, 1], o[2] - bvh.tri_v0[j, 2]
    b1 = (sx * px + sy * py + sz * pz) * inv_det
    if b1 < 0.0 or b1 > 1.0:
        return np.inf, 0.0, 0.0
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    b2 = (d[0] * qx + d[1] * qy + d[2] * qz) * inv_det
    if b2 < 0.0 or b1 + b2 > 1.0:
        return np.inf, 0.0, 0.0
    t = (e2x * qx + e2y * qy + e2z * qz) * inv_det
    if t <= t_min or t >= t_max:
        return np.inf, 0.0, 0.0
    return t, b1, b2


@jit_noalloc
def _inverse(d):
    return (1.0 / d[0], 1.0 / d[1], 1.0 / d[2])


@jit_noalloc
def closest_hit(bvh, o, d, t_min, t_max, stack):
    """First hit of the ray ``o + t d`` with t in (t_min, t_max): ``(tri, t, b1, b2)``.

    ``tri`` is the mesh triangle index, -1 when nothing is hit (then t = inf).
    """
    inv_d = _inverse(d)
    best_t, best_j, best_b1, best_b2 = t_max, -1, 0.0, 0.0
    if _hit_box(bvh, 0, o, inv_d, t_min, best_t) == np.inf:
        return -1, np.inf, 0.0, 0.0
    top = 0
    stack[0] = 0
    while top >= 0:
        node = stack[top]
        top -= 1
        count = bvh.node_count[node]
        if count > 0:
            first = bvh.node_child[node]
            for j in range(first, first + count):
                t, b1, b2 = _hit_triangle(bvh, j, o, d, t_min, best_t)
                if t < best_t:
                    best_t, best_j, best_b1, best_b2 = t, j, b1, b2
            continue
        left = bvh.node_child[node]
        t_left = _hit_box(bvh, left, o, inv_d, t_min, best_t)
        t_right = _hit_box(bvh, left + 1, o, inv_d, t_min, best_t)
        # push the farther child first so the nearer one is visited next
        if t_left <= t_right:
            if t_right != np.inf:
                top += 1
                stack[top] = left + 1
            if t_left != np.inf:
                top += 1
                stack[top] = left
        else:
            if t_left != np.inf:
                top += 1
                stack[top] = left
            top += 1
            stack[top] = left + 1
    if best_j < 0:
        return -1, np.inf, 0.0, 0.0
    return bvh.tri_index[best_j], best_t, best_b1, best_b2


@jit_noalloc
def any_hit(bvh, o, d, t_min, t_max, stack):
    """True when some triangle is hit at a t in (t_min, t_max) (shadow rays)."""
    inv_d = _inverse(d)
    if _hit_box(bvh, 0, o, inv_d, t_min, t_max) == np.inf:
        return False
    top = 0
    stack[0] = 0
    while top >= 0:
        node = stack[top]
        top -= 1
        count = bvh.node_count[node]
        if count > 0:
            first = bvh.node_child[node]
            for j in range(first, first + count):
                t, _, _ = _hit_triangle(bvh, j, o, d, t_min, t_max)
                if t < t_max:
                    return True
            continue
        left = bvh.node_child[node]
        if _hit_box(bvh, left, o, inv_d, t_min, t_max) != np.inf:
            top += 1
            stack[top] = left
        if _hit_box(bvh, left + 1, o, inv_d, t_min, t_max) != np.inf:
            top += 1
            stack[top] = left + 1
    return False


@jit_noalloc
def all_hits(bvh, o, d, t_min, t_max, stack, out_t, out_tri, out_b1, out_b2):
    """Every hit of the line ``o + t d`` on (t_min, t_max), sorted by increasing t.

    Writes up to ``len(out_t)`` hits into the output arrays and returns the total number
    of hits found. When that number exceeds the capacity the stored hits are not the
    nearest ones: call again with larger arrays.
    """
    capacity = out_t.shape[0]
    inv_d = _inverse(d)
    n_found = 0
    if _hit_box(bvh, 0, o, inv_d, t_min, t_max) == np.inf:
        return 0
    top = 0
    stack[0] = 0
    while top >= 0:
        node = stack[top]
        top -= 1
        count = bvh.node_count[node]
        if count > 0:
            first = bvh.node_child[node]
            for j in range(first, first + count):
                t, b1, b2 = _hit_triangle(bvh, j, o, d, t_min, t_max)
                if t < t_max:
                    if n_found < capacity:
                        out_t[n_found] = t
                        out_tri[n_found] = bvh.tri_index[j]
                        out_b1[n_found] = b1
                        out_b2[n_found] = b2
                    n_found += 1
            continue
        left = bvh.node_child[node]
        if _hit_box(bvh, left, o, inv_d, t_min, t_max) != np.inf:
            top += 1
            stack[top] = left
        if _hit_box(bvh, left + 1, o, inv_d, t_min, t_max) != np.inf:
            top += 1
            stack[top] = left + 1
    n_stored = min(n_found, capacity)
    for a in range(1, n_stored):  # insertion sort: lines cross few triangles
        t, tri, b1, b2 = out_t[a], out_tri[a], out_b1[a], out_b2[a]
        b = a - 1
        while b >= 0 and out_t[b] > t:
            out_t[b + 1], out_tri[b + 1], out_b1[b + 1], out_b2[b + 1] = out_t[b], out_tri[b], out_b1[b], out_b2[b]
            b -= 1
        out_t[b + 1], out_tri[b + 1], out_b1[b + 1], out_b2[b + 1] = t, tri, b1, b2
    return n_found


@jit
def new_stack():
    """A traversal stack for one thread."""
    return np.empty(STACK_SIZE, dtype=np.int32)
