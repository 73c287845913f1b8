"""Four rays at once through the four-wide BVH: closest hits with explicit SIMD lanes.

A path tracer's rays of one pixel (its samples at the same depth) are traced as a packet
of ``LANES`` rays: one traversal visits every node that any lane enters. At a node each ray
tests the four child boxes as one ``<4 x double>`` operation and the rays' entries are folded
box by box into the least (one vector per ray, not one per box: 2-4% fewer seconds per path
sample on room, 1-2% on the Cornell scenes); at a leaf each triangle is tested against the
four rays as one vector operation. The lanes are written with numba intrinsics because numba compiles with LLVM's
SLP vectoriser off and fully unrolls four-trip loops before the loop vectoriser sees them,
so four lanes of ordinary scalar code stay scalar (measured: 2x slower than one ray at a
time). Every vector operation is the scalar one of :mod:`renderer.kernels.bvh` in the same
order, with no fused multiply-add, so each lane finds the hit that
:func:`renderer.kernels.bvh.closest_hit` finds, exactly, but for the choice between two
triangles at the same distance up to rounding (the traversal orders differ: 5 of 2^20 random
rays in the room scene, where boxes touch, met another triangle one unit in the last place
nearer or farther).

In a tree of more than ``PREFETCH_MIN_NODES`` nodes, which does not stay in the cache, a
node visit first asks the cache for the rows of all four children (:func:`_prefetch_children`):
the path tracer on a million triangles became 1.3x faster (node rows and triangles there are
about 100 MB). Smaller trees are left alone: in the shipped scenes the prefetches cost 1-3%.

On the shipped scenes a lane takes part in 40-80 % of the node visits of its packet and
in 15-40 % of its triangle tests; the cheaper arithmetic still makes a packet of four
path-tracer rays 1.5x (room) to 2x (Cornell boxes) faster than four single rays.

The packet is a :class:`Packet` of arrays (from :func:`new_packet`): ``ray`` holds origin,
direction and inverse direction as twelve blocks of four lanes (``o_x[0:4]``,
``o_y[4:8]``, ..., ``d_x[12:16]``, ..., ``1/d_x[24:28]``, ...). A caller writes the rays
with :func:`set_ray` and their far limits into ``best_t`` (-1 for a lane without a ray),
calls :func:`packet_closest_hit`, then reads ``best_j`` (BVH slot, -1 on a miss), ``best_t``,
``best_b1`` and ``best_b2`` per lane.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .bvh import (COUNT_BITS, NODE_REFS, NODE_ROW, _leaf_range, _push_if, _push_nearest_first, child_refs,
                  vector_moller_trumbore, vector_slab_entry)
from .jit import jit, jit_inline, jit_noalloc
from . import simd

LANES = 4
PREFETCH_MIN_NODES = 8192  # 1 MiB of node rows; smaller trees stay in the cache
_RAY_D = 12  # offsets of the direction and inverse-direction blocks in Packet.ray
_RAY_INV_D = 24
_V4 = simd.vector_type(LANES)
_VI4 = simd.vector_type(LANES, simd.I64)


class Packet(NamedTuple):
    """Rays and nearest hits of one packet (see the module docstring)."""

    ray: np.ndarray  # [36] float64: o, d, 1/d, each as x, y, z blocks of LANES
    best_t: np.ndarray  # [LANES] float64: far limit in, nearest hit distance out
    best_j: np.ndarray  # [LANES] int64: BVH slot of the nearest hit, -1 for none
    best_b1: np.ndarray  # [LANES] float64 barycentric coordinates of the nearest hit
    best_b2: np.ndarray


@jit
def new_packet():
    """Scratch arrays of one packet (one per thread or pixel)."""
    return Packet(np.ones(36), np.full(LANES, -1.0), np.full(LANES, -1, dtype=np.int64), np.zeros(LANES),
                  np.zeros(LANES))


@jit_inline
def set_ray(packet, lane, o, d, t_max):
    """Put the ray ``o + t d``, t in (0, t_max), into ``lane``."""
    ray = packet.ray
    for axis in range(3):
        ray[4 * axis + lane] = o[axis]
        ray[_RAY_D + 4 * axis + lane] = d[axis]
    packet.best_t[lane] = t_max


@jit_inline
def packet_direction(packet, lane):
    """Direction of ``lane``'s ray."""
    ray = packet.ray
    return ray[_RAY_D + lane], ray[_RAY_D + 4 + lane], ray[_RAY_D + 8 + lane]


@jit_inline
def clear_lane(packet, lane):
    """Leave ``lane`` without a ray: it enters no box and hits nothing."""
    packet.best_t[lane] = -1.0


@intrinsic
def _nearest_entries(typingctx, box, ray, best_t):
    """Least entry distance of the packet's rays into each child box of a wide node (inf if none enters).

    Per ray the slab test of ``bvh._child_entries`` on (0, best_t), the four boxes as the lanes
    of one vector, then the minimum over the rays, box by box.
    """
    signature = types.UniTuple(types.float64, 4)(box, ray, best_t)

    def codegen(context, builder, sig, args):
        box_data = simd.array_data(context, builder, sig.args[0], args[0])
        ray_data = simd.array_data(context, builder, sig.args[1], args[1])
        best_t_data = simd.array_data(context, builder, sig.args[2], args[2])

        def scalar(data, index):
            return builder.load(builder.gep(data, [simd.I64(index)]))

        lower = [simd.load_widened(builder, box_data, 4 * axis, 4) for axis in range(3)]
        upper = [simd.load_widened(builder, box_data, 12 + 4 * axis, 4) for axis in range(3)]
        zero = simd.constant(_V4, 0.0)
        nearest = None
        for lane in range(LANES):
            origin = [simd.splat(builder, scalar(ray_data, 4 * axis + lane), _V4) for axis in range(3)]
            inv_d = [simd.splat(builder, scalar(ray_data, _RAY_INV_D + 4 * axis + lane), _V4) for axis in range(3)]
            far_limit = simd.splat(builder, scalar(best_t_data, lane), _V4)
            entry = vector_slab_entry(builder, lower, upper, origin, inv_d, zero, far_limit)
            nearest = entry if nearest is None else simd.vmin(builder, nearest, entry)
        return context.make_tuple(builder, sig.return_type, simd.lanes_of(builder, nearest))

    return signature, codegen


@intrinsic
def _hit_triangle(typingctx, tri, slot, ray, best_t, best_j, best_b1, best_b2):
    """Moller-Trumbore of one triangle row against every lane; keeps the nearer hits.

    :func:`renderer.kernels.bvh.vector_moller_trumbore` on (0, best_t), the triangle in every
    lane and one ray per lane.
    """
    signature = types.void(tri, slot, ray, best_t, best_j, best_b1, best_b2)

    def codegen(context, builder, sig, args):
        tri_data = simd.array_data(context, builder, sig.args[0], args[0])
        ray_data = simd.array_data(context, builder, sig.args[2], args[2])
        best_t_data, best_j_data, b1_data, b2_data = (
            simd.array_data(context, builder, sig.args[i], args[i]) for i in (3, 4, 5, 6))
        rows = [simd.splat(builder, builder.load(builder.gep(tri_data, [simd.I64(i)])), _V4) for i in range(9)]
        o = [simd.load(builder, ray_data, 4 * axis, _V4) for axis in range(3)]
        d = [simd.load(builder, ray_data, _RAY_D + 4 * axis, _V4) for axis in range(3)]
        best_t = simd.load(builder, best_t_data, 0, _V4)
        hit, t, b1, b2 = vector_moller_trumbore(builder, rows[0:3], rows[3:6], rows[6:9], o, d,
                                                simd.constant(_V4, 0.0), best_t)
        simd.store(builder, builder.select(hit, t, best_t), best_t_data, 0, _V4)
        slots = simd.splat(builder, args[1], _VI4)
        simd.store(builder, builder.select(hit, slots, simd.load(builder, best_j_data, 0, _VI4)), best_j_data, 0, _VI4)
        simd.store(builder, builder.select(hit, b1, simd.load(builder, b1_data, 0, _V4)), b1_data, 0, _V4)
        simd.store(builder, builder.select(hit, b2, simd.load(builder, b2_data, 0, _V4)), b2_data, 0, _V4)
        return context.get_dummy_value()

    return signature, codegen


@intrinsic
def _prefetch_children(typingctx, nodes, tris, ref):
    """Ask the cache for what each child of wide node ``ref`` will need: a node's row, a leaf's first triangle.

    The references are known before the box tests, so the loads start one node visit
    earlier than the traversal's own; two lines each (a node row is two, a triangle row of
    72 bytes may cross one). Children the rays do not enter cost only the memory traffic.
    """
    signature = types.void(nodes, tris, ref)

    def codegen(context, builder, sig, args):
        node_data = simd.array_data(context, builder, sig.args[0], args[0])
        tri_array = context.make_array(sig.args[1])(context, builder, args[1])
        tri_data, tri_row_bytes = tri_array.data, builder.extract_value(tri_array.strides, 0)
        row = builder.mul(builder.sext(args[2], simd.I64) if args[2].type.width < 64 else args[2], simd.I64(NODE_ROW))
        refs_at = cgutils.gep(builder, node_data, builder.add(row, simd.I64(NODE_REFS)))
        refs = builder.bitcast(refs_at, simd.I32.as_pointer())
        for lane in range(4):
            child = builder.sext(builder.load(cgutils.gep(builder, refs, lane)), simd.I64)
            node_row = simd.byte_pointer(builder, node_data, builder.mul(child, simd.I64(NODE_ROW)))
            first = builder.ashr(builder.not_(child), simd.I64(COUNT_BITS))
            triangle = builder.gep(builder.bitcast(tri_data, ir.IntType(8).as_pointer()),
                                   [builder.mul(first, tri_row_bytes)])
            target = builder.select(builder.icmp_signed(">=", child, simd.I64(0)), node_row, triangle)
            simd.prefetch(builder, target, 0)
            simd.prefetch(builder, target, 64)
        return context.get_dummy_value()

    return signature, codegen


@jit_inline
def _start_traversal(packet):
    """Before a traversal: the lanes' inverse directions, and no hit yet."""
    ray = packet.ray
    for lane in range(LANES):
        for axis in range(3):
            ray[_RAY_INV_D + 4 * axis + lane] = 1.0 / ray[_RAY_D + 4 * axis + lane]
        packet.best_j[lane] = -1


@jit_noalloc
def packet_closest_hit(bvh, packet, stack):
    """Nearest hit of every lane's ray on (0, best_t); lanes with best_t < 0 take no part.

    Front to back like ``bvh.closest_hit``: a node's children are ordered by the least entry
    distance over the lanes, and a pending entry is skipped once it is farther than every
    lane's nearest hit.
    """
    nodes, children, tris = bvh.nodes, bvh.children, bvh.tri_vertex
    ray, best_t, best_j, best_b1, best_b2 = packet.ray, packet.best_t, packet.best_j, packet.best_b1, packet.best_b2
    _start_traversal(packet)
    prefetch = nodes.shape[0] > PREFETCH_MIN_NODES
    ref, top = 0, 0
    while True:
        if ref >= 0:
            if prefetch:
                _prefetch_children(nodes, tris, ref)
            refs = child_refs(children, ref)
            t0, t1, t2, t3 = _nearest_entries(nodes[ref], ray, best_t)
            top, t0, r0 = _push_nearest_first(stack, top, t0, refs[0], t1, refs[1], t2, refs[2], t3, refs[3])
            if t0 != np.inf:
                ref = r0
                continue
        else:
            first, count = _leaf_range(ref)
            for j in range(first, first + count):
                _hit_triangle(tris[j], j, ray, best_t, best_j, best_b1, best_b2)
        farthest = max(max(best_t[0], best_t[1]), max(best_t[2], best_t[3]))
        pending = False
        while top > 0 and not pending:
            top -= 1
            pending = stack[2 * top + 1] < farthest
        if not pending:
            break
        ref = int(stack[2 * top])


@jit_noalloc
def packet_any_hit(bvh, packet, stack):
    """Which lanes' rays hit something on (0, best_t) (shadow rays): ``best_j >= 0`` where one does.

    A lane leaves the traversal at its first hit (its ``best_t`` becomes -1), and the
    traversal ends when no lane is left or no entered node is pending. Children are visited
    in the tree's order, as :func:`renderer.kernels.bvh.any_hit` visits them: nearest first
    made the path tracer's shadow packets 4% slower on room, whose blockers of light from the
    window are mostly far from the ray's origin. Each lane's answer is
    :func:`renderer.kernels.bvh.any_hit`'s for the same ray: the box and triangle tests are
    the same arithmetic, and whether a hit exists does not depend on the order of the visits.
    """
    nodes, children, tris = bvh.nodes, bvh.children, bvh.tri_vertex
    ray, best_t, best_j, best_b1, best_b2 = packet.ray, packet.best_t, packet.best_j, packet.best_b1, packet.best_b2
    _start_traversal(packet)
    prefetch = nodes.shape[0] > PREFETCH_MIN_NODES
    ref, top = 0, 0
    while True:
        if ref >= 0:
            if prefetch:
                _prefetch_children(nodes, tris, ref)
            refs = child_refs(children, ref)
            t0, t1, t2, t3 = _nearest_entries(nodes[ref], ray, best_t)
            top = _push_if(stack, top, refs[3], t3)
            top = _push_if(stack, top, refs[2], t2)
            top = _push_if(stack, top, refs[1], t1)
            top = _push_if(stack, top, refs[0], t0)
        else:
            first, count = _leaf_range(ref)
            for j in range(first, first + count):
                _hit_triangle(tris[j], j, ray, best_t, best_j, best_b1, best_b2)
            open_lanes = 0
            for lane in range(LANES):
                if best_j[lane] >= 0:
                    best_t[lane] = -1.0
                elif best_t[lane] >= 0.0:
                    open_lanes += 1
            if open_lanes == 0:
                break
        if top == 0:
            break
        top -= 1
        ref = int(stack[2 * top])
