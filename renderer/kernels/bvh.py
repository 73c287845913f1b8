"""Bounding volume hierarchy over triangles: binned SAH build, four-wide nodes, three traversals.

Build (Wald 2007, "On fast construction of SAH-based BVHs"): a node's triangles are
binned by centroid into ``N_BINS`` slabs along each axis; the split minimising the surface
area heuristic ``C = C_trav + sum_side A_side / A_node * n_side`` wins, unless keeping a
leaf is cheaper. The binary tree is then collapsed into a four-wide one (each wide node
holds up to four binary subtrees, as in Embree's BVH4): a ray then visits about half as
many nodes, and the four box tests of a node are independent work the processor overlaps
instead of one long chain of dependent loads and comparisons per binary node.

Layout. A wide node is one 128-byte row of ``nodes`` [N, 32] float32, rows aligned to cache
lines: the boxes of its four children as ``min x, min y, min z, max x, max y, max z``, four
lanes each (words 0-23), then a reference per lane as int32 bits (words 24-27, read through
``children``, the same memory as int32): a node index (>= 0), or for a leaf ``~(first << 4 |
count)`` with ``first`` the first of its ``count`` triangles in BVH order. The boxes are
the float64 boxes rounded outward to float32, so they still contain their triangles and a
ray misses no hit; a traversal widens them to double and tests them in double. Half the
bytes of float64 boxes, and the references in the same two cache lines: on a million
triangles, whose nodes do not stay in the cache, the path tracer became 1.1x faster.
Unused lanes have the box [+inf, +inf], which no ray enters. Triangles are re-stored in BVH
order as rows ``(v0, e1 = v1 - v0, e2 = v2 - v0)`` of ``tri_vertex`` for the Moller-Trumbore test,
and ``tri_index`` maps back to the mesh's triangle index; ``tri_lanes`` holds the same
numbers transposed (nine rows of one coordinate each, zero-padded by ``MAX_LEAF_SIZE``), so
that a leaf's triangles are eight consecutive doubles in each row.

Vector lanes (:mod:`renderer.kernels.simd`). :func:`closest_hit` and :func:`any_hit` test
a node's four child boxes as the lanes of one ``<4 x double>`` computation and a leaf's
triangles as the lanes of one ``<8 x double>`` Moller-Trumbore test (lanes past the leaf's
count masked), in the scalar test's arithmetic and order, so a hit is the one the scalar
loop over the leaf finds (between equal distances the lower slot). On AVX-512 a leaf is one
instruction per operation, on AVX2 two.

Traversals take a scratch ``stack`` from :func:`new_stack` (``STACK_SIZE`` pairs of child
reference and entry distance) so a caller can allocate it once per pixel instead of once
per ray:

* :func:`closest_hit` -- first hit on (t_min, t_max): ``(tri, t, b1, b2)``, tri = -1 if none;
* :func:`any_hit` -- whether anything blocks the open segment (shadow rays);
* :func:`all_hits` -- every hit along the line on (t_min, t_max), sorted by t.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from . import simd
from .jit import jit, jit_inline, jit_noalloc

N_BINS = 16
MAX_LEAF_SIZE = 8  # below 2**COUNT_BITS
STACK_SIZE = 256
COUNT_BITS = 4  # a leaf reference holds its triangle count in the low bits
_COUNT_MASK = (1 << COUNT_BITS) - 1
NODE_ROW = 32  # float32 words per wide node: 24 box coordinates, 4 references, 4 unused (128 bytes)
NODE_REFS = 24  # word of the first child reference in a node row
_MAX_TRIANGLES = 1 << (31 - COUNT_BITS)
_C_TRAVERSAL = 1.0  # cost of one node visit, in units of a triangle test


class BVH(NamedTuple):
    """Four-wide BVH (see the module docstring for the layout)."""

    nodes: np.ndarray  # [N, 32] float32 rows: child boxes (min x, y, z then max x, y, z, four lanes each), refs
    children: np.ndarray  # [N, 32] int32 view of nodes: words 24-27 are the child references, node index
    #                       (>= 0) or ~(first << 4 | count)
    tri_vertex: np.ndarray  # [T, 9] float64 in BVH order: v0 (0-2), e1 = v1 - v0 (3-5), e2 = v2 - v0 (6-8)
    tri_index: np.ndarray  # [T] int32 mesh triangle index of BVH slot i
    tri_lanes: np.ndarray  # [9, T + MAX_LEAF_SIZE] float64: tri_vertex transposed, zero-padded (vector leaf tests)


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
    if len(triangles) >= _MAX_TRIANGLES:
        raise ValueError(f"triangles: at most {_MAX_TRIANGLES - 1} triangles fit the BVH's int32 leaf references, "
                         f"got {len(triangles)}")
    node_min, node_max, node_child, node_count, tri_vertex, tri_lanes, order = _build(positions, triangles)
    nodes = _aligned_rows(_collapse(node_min, node_max, node_child, node_count))
    return BVH(nodes, nodes.view(np.int32), tri_vertex, order, tri_lanes)


def _aligned_rows(rows):
    """A copy of ``rows`` whose rows start on cache-line (64-byte) boundaries."""
    n, width = rows.shape
    buffer = np.empty(n * width + 16, dtype=rows.dtype)
    start = (-buffer.ctypes.data % 64) // rows.itemsize
    aligned = buffer[start:start + n * width].reshape(n, width)
    aligned[:] = rows
    return aligned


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
    tri_vertex = np.empty((n_tris, 9))
    tri_lanes = np.zeros((9, n_tris + MAX_LEAF_SIZE))
    for j in range(n_tris):
        i = order[j]
        for k in range(3):
            tri_vertex[j, k] = v0[i, k]
            tri_vertex[j, 3 + k] = e1[i, k]
            tri_vertex[j, 6 + k] = e2[i, k]
        for k in range(9):
            tri_lanes[k, j] = tri_vertex[j, k]
    return (node_min[:n_nodes].copy(), node_max[:n_nodes].copy(), node_child[:n_nodes].copy(),
            node_count[:n_nodes].copy(), tri_vertex, tri_lanes, order)


@jit
def _collapse(node_min, node_max, node_child, node_count):
    """The node rows of the four-wide BVH of a binary one: each wide node takes up to four binary subtrees.

    Starting from a binary node's two children, the interior child of largest surface
    area is replaced by its own two children until there are four or only leaves. Unused
    lanes get the empty box [+inf, +inf], which every ray misses. Boxes are rounded outward
    to float32 (:func:`_float32_below`, :func:`_float32_above`).
    """
    n_binary = node_count.shape[0]
    nodes = np.zeros((n_binary, NODE_ROW), dtype=np.float32)
    children = nodes.view(np.int32)
    work_binary = np.empty(n_binary, dtype=np.int64)
    work_wide = np.empty(n_binary, dtype=np.int64)
    lanes = np.empty(4, dtype=np.int64)
    n_wide, top = 1, 0
    work_binary[0], work_wide[0] = 0, 0
    while top >= 0:
        node, wide = work_binary[top], work_wide[top]
        top -= 1
        if node_count[node] > 0:  # a root that is a leaf: one lane
            lanes[0], n_lanes = node, 1
        else:
            lanes[0], lanes[1], n_lanes = node_child[node], node_child[node] + 1, 2
        while n_lanes < 4:
            widest, widest_area = -1, -1.0
            for lane in range(n_lanes):
                c = lanes[lane]
                if node_count[c] == 0:
                    area = _half_area(node_min[c, 0], node_min[c, 1], node_min[c, 2],
                                      node_max[c, 0], node_max[c, 1], node_max[c, 2])
                    if area > widest_area:
                        widest, widest_area = lane, area
            if widest < 0:
                break
            c = lanes[widest]
            lanes[widest], lanes[n_lanes] = node_child[c], node_child[c] + 1
            n_lanes += 1
        for lane in range(4):
            if lane >= n_lanes:
                for k in range(6):
                    nodes[wide, 4 * k + lane] = np.inf
                children[wide, NODE_REFS + lane] = ~0
                continue
            c = lanes[lane]
            for k in range(3):
                nodes[wide, 4 * k + lane] = _float32_below(node_min[c, k])
                nodes[wide, 12 + 4 * k + lane] = _float32_above(node_max[c, k])
            if node_count[c] > 0:
                children[wide, NODE_REFS + lane] = ~((node_child[c] << COUNT_BITS) | node_count[c])
            else:
                children[wide, NODE_REFS + lane] = n_wide
                top += 1
                work_binary[top], work_wide[top] = c, n_wide
                n_wide += 1
    return nodes[:n_wide]


@jit_noalloc
def _float32_below(x):
    """The largest float32 at or below ``x``."""
    f = np.float32(x)
    return np.nextafter(f, np.float32(-np.inf)) if np.float64(f) > x else f


@jit_noalloc
def _float32_above(x):
    """The smallest float32 at or above ``x``."""
    f = np.float32(x)
    return np.nextafter(f, np.float32(np.inf)) if np.float64(f) < x else f


@jit_noalloc
def _half_area(x0, y0, z0, x1, y1, z1):
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
    return dx * dy + dy * dz + dz * dx


@jit_noalloc
def _bin_of(c, c_min, extent):
    b = int(N_BINS * (c - c_min) / extent)
    return min(max(b, 0), N_BINS - 1)


_V4 = simd.vector_type(4)
_V8 = simd.vector_type(MAX_LEAF_SIZE)


def vector_slab_entry(builder, lower, upper, origin, inv_d, t_min, t_max):
    """The slab test of boxes against rays, lane by lane: entry distance, inf where the ray misses.

    ``lower`` / ``upper`` are the box corners and ``origin`` / ``inv_d`` the rays' origins and
    inverse directions, three LLVM vectors each (x, y, z); ``t_min`` and ``t_max`` vectors bound
    the ray. Branch-free, all three slabs before one comparison: with incoherent rays an early
    exit per axis is a branch the processor mispredicts. (Shared with the packets.)
    """
    near, far = [], []
    for axis in range(3):
        ta = builder.fmul(builder.fsub(lower[axis], origin[axis]), inv_d[axis])
        tb = builder.fmul(builder.fsub(upper[axis], origin[axis]), inv_d[axis])
        near.append(simd.vmin(builder, ta, tb))
        far.append(simd.vmax(builder, ta, tb))
    t0 = simd.vmax(builder, simd.vmax(builder, t_min, near[0]), simd.vmax(builder, near[1], near[2]))
    t1 = simd.vmin(builder, simd.vmin(builder, t_max, far[0]), simd.vmin(builder, far[1], far[2]))
    return builder.select(builder.fcmp_ordered("<=", t0, t1), t0, simd.constant(t0.type, np.inf))


def vector_moller_trumbore(builder, v0, e1, e2, o, d, t_min, t_max):
    """:func:`_hit_triangle`'s arithmetic lane by lane: ``(hit, t, b1, b2)`` as LLVM vectors.

    Each argument but the bounds is three vectors (x, y, z); a lane hits when det != 0, b1, b2
    and b1 + b2 lie in [0, 1] and t_min < t < t_max (a NaN fails every test). (Shared with the
    packets.)
    """
    mul, sub, add = builder.fmul, builder.fsub, builder.fadd

    def dot(a, b):
        return add(add(mul(a[0], b[0]), mul(a[1], b[1])), mul(a[2], b[2]))

    p = (sub(mul(d[1], e2[2]), mul(d[2], e2[1])), sub(mul(d[2], e2[0]), mul(d[0], e2[2])),
         sub(mul(d[0], e2[1]), mul(d[1], e2[0])))
    det = dot(e1, p)
    one, zero = simd.constant(det.type, 1.0), simd.constant(det.type, 0.0)
    inv_det = builder.fdiv(one, det)
    s_ = (sub(o[0], v0[0]), sub(o[1], v0[1]), sub(o[2], v0[2]))
    b1 = mul(dot(s_, p), inv_det)
    q = (sub(mul(s_[1], e1[2]), mul(s_[2], e1[1])), sub(mul(s_[2], e1[0]), mul(s_[0], e1[2])),
         sub(mul(s_[0], e1[1]), mul(s_[1], e1[0])))
    b2 = mul(dot(d, q), inv_det)
    t = mul(dot(e2, q), inv_det)
    test = builder.fcmp_ordered
    hit = builder.and_(test("!=", det, zero), test(">=", b1, zero))
    for condition in (test("<=", b1, one), test(">=", b2, zero), test("<=", add(b1, b2), one),
                      test(">", t, t_min), test("<", t, t_max)):
        hit = builder.and_(hit, condition)
    return hit, t, b1, b2


@intrinsic
def _child_entries(typingctx, box, o, inv_d, t_min, t_max):
    """Entry distances of the ray into the four child boxes of a wide node, inf where it misses.

    The four boxes as the lanes of one ``<4 x double>`` :func:`vector_slab_entry`.
    """
    signature = types.UniTuple(types.float64, 4)(box, o, inv_d, t_min, t_max)

    def codegen(context, builder, sig, args):
        box_data = simd.array_data(context, builder, sig.args[0], args[0])
        lower = [simd.load_widened(builder, box_data, 4 * axis, 4) for axis in range(3)]
        upper = [simd.load_widened(builder, box_data, 12 + 4 * axis, 4) for axis in range(3)]
        origin = [simd.splat(builder, builder.extract_value(args[1], axis), _V4) for axis in range(3)]
        inv_d = [simd.splat(builder, builder.extract_value(args[2], axis), _V4) for axis in range(3)]
        entry = vector_slab_entry(builder, lower, upper, origin, inv_d, simd.splat(builder, args[3], _V4),
                                  simd.splat(builder, args[4], _V4))
        return context.make_tuple(builder, sig.return_type, simd.lanes_of(builder, entry))

    return signature, codegen


def _leaf_test(builder, data, stride, first, count, o, d, t_min, t_max):
    """:func:`vector_moller_trumbore` of a leaf's (up to eight) triangles against one ray, as ``<8 x double>``.

    Returns the hit mask and t, b1, b2. Lanes at or past ``count`` belong to the next leaf (or
    the zero padding) and are masked.
    """
    def field(k):
        offset = builder.add(builder.mul(ir.Constant(simd.I64, k), stride), first)
        return simd.load(builder, data, offset, _V8)

    rows = [field(k) for k in range(9)]
    ray_o = [simd.splat(builder, builder.extract_value(o, k), _V8) for k in range(3)]
    ray_d = [simd.splat(builder, builder.extract_value(d, k), _V8) for k in range(3)]
    hit, t, b1, b2 = vector_moller_trumbore(builder, rows[0:3], rows[3:6], rows[6:9], ray_o, ray_d,
                                            simd.splat(builder, t_min, _V8), simd.splat(builder, t_max, _V8))
    lane_type = simd.vector_type(MAX_LEAF_SIZE, simd.I64)
    lane_index = ir.Constant(lane_type, list(range(MAX_LEAF_SIZE)))
    in_leaf = builder.icmp_signed("<", lane_index, simd.splat(builder, count, lane_type))
    return builder.and_(hit, in_leaf), t, b1, b2


def _leaf_arguments(context, builder, sig, args):
    lanes_type = sig.args[0]
    lanes = context.make_array(lanes_type)(context, builder, args[0])
    stride = builder.extract_value(lanes.shape, 1)
    first = builder.sext(args[1], simd.I64) if args[1].type.width < 64 else args[1]
    count = builder.sext(args[2], simd.I64) if args[2].type.width < 64 else args[2]
    return lanes.data, stride, first, count


@intrinsic
def _leaf_nearest(typingctx, tri_lanes, first, count, o, d, t_min, t_max):
    """Nearest hit on (t_min, t_max) among BVH slots ``first .. first + count - 1``: ``(k, t, b1, b2)``.

    ``k`` is the slot's offset from ``first``, -1 when none is hit. Between hits at the same
    distance the lower slot wins, as in the scalar loop over the leaf.
    """
    signature = types.Tuple((types.int64, types.float64, types.float64, types.float64))(
        tri_lanes, first, count, o, d, t_min, t_max)

    def codegen(context, builder, sig, args):
        data, stride, first_, count_ = _leaf_arguments(context, builder, sig, args)
        hit, t, b1, b2 = _leaf_test(builder, data, stride, first_, count_, args[3], args[4], args[5], args[6])
        inf = simd.constant(_V8, np.inf)
        candidates = builder.select(hit, t, inf)
        nearest = simd.horizontal_min(builder, candidates)
        at_nearest = builder.and_(hit, builder.fcmp_ordered("==", candidates, simd.splat(builder, nearest, _V8)))
        lane = simd.first_set_lane(builder, at_nearest)
        found = builder.icmp_signed("<", lane, ir.Constant(simd.I64, MAX_LEAF_SIZE))
        safe_lane = builder.select(found, lane, ir.Constant(simd.I64, 0))
        values = [builder.select(found, lane, ir.Constant(simd.I64, -1)), nearest,  # nearest is inf when none is hit
                  builder.extract_element(b1, safe_lane), builder.extract_element(b2, safe_lane)]
        return context.make_tuple(builder, sig.return_type, values)

    return signature, codegen


@intrinsic
def _leaf_blocked(typingctx, tri_lanes, first, count, o, d, t_min, t_max):
    """Whether any of BVH slots ``first .. first + count - 1`` is hit on (t_min, t_max)."""
    signature = types.boolean(tri_lanes, first, count, o, d, t_min, t_max)

    def codegen(context, builder, sig, args):
        data, stride, first_, count_ = _leaf_arguments(context, builder, sig, args)
        hit, _, _, _ = _leaf_test(builder, data, stride, first_, count_, args[3], args[4], args[5], args[6])
        bits = builder.bitcast(hit, ir.IntType(MAX_LEAF_SIZE))
        return builder.icmp_unsigned("!=", bits, ir.Constant(ir.IntType(MAX_LEAF_SIZE), 0))

    return signature, codegen


@jit_inline
def _hit_triangle(tris, j, o, d, t_min, t_max):
    """Moller-Trumbore test of BVH slot ``j``: ``(t, b1, b2)`` with t = inf on a miss."""
    tri = tris[j]
    e1x, e1y, e1z = tri[3], tri[4], tri[5]
    e2x, e2y, e2z = tri[6], tri[7], tri[8]
    px = d[1] * e2z - d[2] * e2y
    py = d[2] * e2x - d[0] * e2z
    pz = d[0] * e2y - d[1] * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return np.inf, 0.0, 0.0
    inv_det = 1.0 / det
    sx, sy, sz = o[0] - tri[0], o[1] - tri[1], o[2] - tri[2]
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


@jit_inline
def _inverse(d):
    return (1.0 / d[0], 1.0 / d[1], 1.0 / d[2])


@jit_inline
def child_refs(children, ref):
    """The four child references of wide node ``ref`` (int32)."""
    return children[ref, NODE_REFS:NODE_REFS + 4]


@jit_inline
def _leaf_range(ref):
    """First BVH slot and triangle count of the leaf reference ``ref`` (< 0)."""
    code = ~ref
    return code >> COUNT_BITS, code & _COUNT_MASK


@jit_inline
def _ordered(ta, ra, tb, rb):
    """The two (distance, reference) pairs in increasing distance."""
    if tb < ta:
        return tb, rb, ta, ra
    return ta, ra, tb, rb


@jit_inline
def _push_if(stack, top, ref, t):
    """Write (ref, t) on top of the stack; keep it (size + 1) only when t is finite."""
    stack[2 * top] = ref
    stack[2 * top + 1] = t
    return top + 1 if t != np.inf else top


@jit_inline
def _push_nearest_first(stack, top, t0, r0, t1, r1, t2, r2, t3, r3):
    """Sort four (entry distance, reference) pairs and push the three farther ones.

    Returns the new stack top and the nearest pair, which the caller visits next (when
    its distance is finite; misses sort last, and entries at inf are not kept).
    """
    t0, r0, t1, r1 = _ordered(t0, r0, t1, r1)  # a sorting network of five comparisons
    t2, r2, t3, r3 = _ordered(t2, r2, t3, r3)
    t0, r0, t2, r2 = _ordered(t0, r0, t2, r2)
    t1, r1, t3, r3 = _ordered(t1, r1, t3, r3)
    t1, r1, t2, r2 = _ordered(t1, r1, t2, r2)
    top = _push_if(stack, top, r3, t3)
    top = _push_if(stack, top, r2, t2)
    top = _push_if(stack, top, r1, t1)
    return top, t0, r0


@jit_inline
def _push_entered(stack, top, box, refs, o, inv_d, t_min, t_max):
    """Push every child of a wide node whose box the ray enters, in the tree's order; the new stack size."""
    t0, t1, t2, t3 = _child_entries(box, o, inv_d, t_min, t_max)
    top = _push_if(stack, top, refs[3], t3)
    top = _push_if(stack, top, refs[2], t2)
    top = _push_if(stack, top, refs[1], t1)
    return _push_if(stack, top, refs[0], t0)


@jit_noalloc
def closest_hit(bvh, o, d, t_min, t_max, stack):
    """First hit of the ray ``o + t d`` with t in (t_min, t_max): ``(tri, t, b1, b2)``.

    ``tri`` is the mesh triangle index, -1 when nothing is hit (then t = inf).
    Front to back: the children a ray enters are sorted by entry distance, the nearest
    is visited at once and the others are pushed with their distance; a popped entry
    farther than the nearest hit found since is skipped.
    """
    nodes, children, tri_lanes = bvh.nodes, bvh.children, bvh.tri_lanes
    inv_d = _inverse(d)
    best_t, best_j, best_b1, best_b2 = t_max, -1, 0.0, 0.0
    ref = 0
    top = 0  # number of (reference, distance) pairs on the stack
    while True:
        if ref >= 0:
            refs = child_refs(children, ref)
            t0, t1, t2, t3 = _child_entries(nodes[ref], o, inv_d, t_min, best_t)
            top, t0, r0 = _push_nearest_first(stack, top, t0, refs[0], t1, refs[1], t2, refs[2], t3, refs[3])
            if t0 != np.inf:
                ref = r0
                continue
        else:
            first, count = _leaf_range(ref)
            k, t, b1, b2 = _leaf_nearest(tri_lanes, first, count, o, d, t_min, best_t)
            if k >= 0:
                best_t, best_j, best_b1, best_b2 = t, first + k, b1, b2
        # pop the nearest pending entry that can still hold a nearer hit
        pending = False
        while top > 0 and not pending:
            top -= 1
            pending = stack[2 * top + 1] < best_t
        if not pending:
            break
        ref = int(stack[2 * top])
    if best_j < 0:
        return -1, np.inf, 0.0, 0.0
    return bvh.tri_index[best_j], best_t, best_b1, best_b2


@jit_noalloc
def any_hit(bvh, o, d, t_min, t_max, stack):
    """True when some triangle is hit at a t in (t_min, t_max) (shadow rays)."""
    nodes, children, tri_lanes = bvh.nodes, bvh.children, bvh.tri_lanes
    inv_d = _inverse(d)
    ref, top = 0, 0
    while True:
        if ref >= 0:
            top = _push_entered(stack, top, nodes[ref], child_refs(children, ref), o, inv_d, t_min, t_max)
        else:
            first, count = _leaf_range(ref)
            if _leaf_blocked(tri_lanes, first, count, o, d, t_min, t_max):
                return True
        if top == 0:
            return False
        top -= 1
        ref = int(stack[2 * top])


@jit_noalloc
def all_hits(bvh, o, d, t_min, t_max, stack, out_t, out_tri, out_b1, out_b2):
    """Every hit of the line ``o + t d`` on (t_min, t_max), sorted by increasing t.

    Writes up to ``len(out_t)`` hits into the output arrays and returns the total number
    of hits found. When that number exceeds the capacity the stored hits are not the
    nearest ones: call again with larger arrays.
    """
    nodes, children, tris = bvh.nodes, bvh.children, bvh.tri_vertex
    capacity = out_t.shape[0]
    inv_d = _inverse(d)
    n_found = 0
    ref, top = 0, 0
    while True:
        if ref >= 0:
            top = _push_entered(stack, top, nodes[ref], child_refs(children, ref), o, inv_d, t_min, t_max)
        else:
            first, count = _leaf_range(ref)
            for j in range(first, first + count):
                t, b1, b2 = _hit_triangle(tris, j, o, d, t_min, t_max)
                if t < t_max:
                    if n_found < capacity:
                        out_t[n_found] = t
                        out_tri[n_found] = bvh.tri_index[j]
                        out_b1[n_found] = b1
                        out_b2[n_found] = b2
                    n_found += 1
        if top == 0:
            break
        top -= 1
        ref = int(stack[2 * top])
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
    """A traversal stack for one thread: ``STACK_SIZE`` (node, entry distance) pairs."""
    return np.empty(2 * STACK_SIZE)
