"""Ray batches for the speed benchmark: incoherent test rays and parallel closest-hit loops."""

from __future__ import annotations

import numpy as np
from numba import prange

from renderer.kernels.bvh import closest_hit, new_stack
from renderer.kernels.jit import jit_noalloc, parallel_jit
from renderer.kernels.packet import LANES, clear_lane, new_packet, packet_closest_hit, set_ray


def random_rays(low: np.ndarray, high: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` rays from uniform points of the box [low, high], uniform directions on the sphere."""
    rng = np.random.default_rng(seed)
    origins = low + (high - low) * rng.random((count, 3))
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return np.ascontiguousarray(origins), np.ascontiguousarray(directions)


@parallel_jit
def trace_closest(bvh, origins, directions, out_tri, out_t):
    """Closest hit of every ray (t in (0, inf)); writes triangle index (-1: miss) and distance."""
    n = origins.shape[0]
    n_chunks = 64
    for chunk in prange(n_chunks):
        stack = new_stack()
        for i in range(chunk * n // n_chunks, (chunk + 1) * n // n_chunks):
            o = (origins[i, 0], origins[i, 1], origins[i, 2])
            d = (directions[i, 0], directions[i, 1], directions[i, 2])
            tri, t, b1, b2 = closest_hit(bvh, o, d, 0.0, np.inf, stack)
            out_tri[i] = tri
            out_t[i] = t



@parallel_jit
def trace_closest_packets(bvh, origins, directions, out_tri, out_t):
    """:func:`trace_closest` with consecutive rays traced ``LANES`` at a time as packets."""
    n = origins.shape[0]
    n_chunks = 64
    for chunk in prange(n_chunks):
        _trace_packets(bvh, origins, directions, chunk * n // n_chunks, (chunk + 1) * n // n_chunks, out_tri, out_t,
                       new_packet(), new_stack())


@jit_noalloc
def _trace_packets(bvh, origins, directions, start, end, out_tri, out_t, packet, stack):
    # a kernel of its own: with this loop written straight into the prange body, every ray came
    # back as a miss (numba 0.68; the inlined set_ray writes were lost)
    for first in range(start, end, LANES):
        for k in range(LANES):
            i = first + k
            if i < end:
                set_ray(packet, k, (origins[i, 0], origins[i, 1], origins[i, 2]),
                        (directions[i, 0], directions[i, 1], directions[i, 2]), np.inf)
            else:
                clear_lane(packet, k)
        packet_closest_hit(bvh, packet, stack)
        for k in range(min(LANES, end - first)):
            j = packet.best_j[k]
            out_tri[first + k] = bvh.tri_index[j] if j >= 0 else -1
            out_t[first + k] = packet.best_t[k] if j >= 0 else np.inf
