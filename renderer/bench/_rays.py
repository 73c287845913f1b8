"""Ray batches for the speed benchmark: incoherent test rays and a parallel closest-hit loop."""

from __future__ import annotations

import numpy as np
from numba import prange

from renderer.kernels.bvh import closest_hit, new_stack
from renderer.kernels.jit import parallel_jit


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
